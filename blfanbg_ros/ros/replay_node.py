"""``blfanbg_replay``: republish a recorded bag with its original timing.

Messages go out as the serialized bytes stored in the bag (raw publishers:
``Publisher.publish(bytes)`` is rclpy's raw publish), in log_time order,
message k at ``start + (log_time_k - log_time_0) / rate`` on the wall clock.
With ``clock`` > 0, /clock is published at that many Hz (wall time) carrying
the playback position in bag time, like ``ros2 bag play --clock``, and the
bag's own /clock messages are not republished.  A publisher that cannot keep
up (Python publishes some 30k messages/s) falls behind rather than dropping.

Parameters (``replay_node --ros-args -p bag:=DIR ...``): ``bag`` (string),
``rate`` (double, 1.0), ``clock`` (double Hz, 0 = off), ``loop`` (bool),
``topics`` (string array, empty = all), ``delay`` (double s before playing,
so subscribers can match first), ``wait_subscribers`` (integer: first wait,
up to 60 s, until every publisher has this many subscriptions),
``wait_acked`` (double s, 2.0: at the end, wait up to this long until every
reliable subscriber has acknowledged what was published; 0 = do not wait),
``namespace`` (string, "" = where the bag was recorded: its custom data
``blfanbg.namespace``, the root for a bag without it).  The contract's
topics go back into that namespace (``/joint_states`` of a bag recorded in
``/arm`` is published on ``/arm/joint_states``; ``/clock`` and
``/diagnostics`` stay global); ``-r __ns:=/other`` on the node, or
``namespace``, moves them elsewhere.  Other topics keep their recorded name.

Signals: the first SIGINT or SIGTERM asks the playback to stop; it ends within 0.1 s, before the next
message, and the node logs what it published, in one thread and with the context still valid (rclpy's
own handlers are not installed, as for the other nodes: ``runtime.StopSignal``).  A second signal
interrupts at once.  SIGUSR1 prints every thread's Python stack (``core.processes.install_stack_dump``).

Why ``wait_acked``: a process that exits right after its last publish can
take unsent samples with it, so a subscriber would miss the bag's tail.
``ros2 bag play --wait-for-all-acked`` does the same, but is off by default.
"""

from __future__ import annotations

import time
from typing import Dict, List, Optional, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from blfanbg_ros import bag as B
from blfanbg_ros.core import topics as T
from blfanbg_ros.core.replay_options import replay_option_problem
from blfanbg_ros.ros.recorder_node import message_class

NODE_NAME = "blfanbg_replay"


def publisher_qos(offered: List[Dict]) -> QoSProfile:
    """The recorded offer (reliability, durability), keep-last 1000 so a burst is not cut."""
    p = offered[0] if offered else {}
    reliable = p.get("reliability", "reliable") != "best_effort"
    transient = p.get("durability") == "transient_local"
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


class ReplayNode(Node):
    def __init__(self, bag: Optional[str] = None, rate: Optional[float] = None, clock: Optional[float] = None,
                 loop: Optional[bool] = None, topics: Optional[Sequence[str]] = None, delay: Optional[float] = None,
                 wait_subscribers: Optional[int] = None, wait_acked: Optional[float] = None,
                 namespace: Optional[str] = None, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.declare_parameter("bag", bag or "")
        self.declare_parameter("rate", 1.0 if rate is None else float(rate))
        self.declare_parameter("clock", 0.0 if clock is None else float(clock))
        self.declare_parameter("loop", bool(loop))
        self.declare_parameter("topics", list(topics) if topics else [""])
        self.declare_parameter("delay", 0.0 if delay is None else float(delay))
        self.delay = float(self.get_parameter("delay").value)
        self.declare_parameter("wait_subscribers", int(wait_subscribers or 0))
        self.wait_subscribers = int(self.get_parameter("wait_subscribers").value)
        self.declare_parameter("wait_acked", 2.0 if wait_acked is None else float(wait_acked))
        self.wait_acked = float(self.get_parameter("wait_acked").value)
        self.declare_parameter("namespace", namespace or "")
        self.bag = self.get_parameter("bag").value
        self.rate = float(self.get_parameter("rate").value)
        self.clock_hz = float(self.get_parameter("clock").value)
        self.loop = bool(self.get_parameter("loop").value)
        want = [t for t in (self.get_parameter("topics").value or []) if t]
        if not self.bag:
            raise B.BagError("bag: no bag directory given")
        problem = replay_option_problem({"rate": self.rate, "clock": self.clock_hz, "delay": self.delay,
                                         "wait_subscribers": self.wait_subscribers, "wait_acked": self.wait_acked})
        if problem:
            raise B.BagError(problem)
        meta = B.bag_info(self.bag)  # checks the whole bag: a damaged one is refused here, before playing
        types = B.check_replay_types(meta, want)  # only message types of the ROS index are ever imported
        self.namespace = self.target_namespace(meta)
        self.topics: Dict[str, str] = {}
        self.pubs = {}
        for t in meta["topics_with_message_count"]:
            md = t["topic_metadata"]
            name = md["name"]
            if name not in types or (self.clock_hz > 0 and name == T.CLOCK):
                continue
            self.topics[name] = types[name]
            self.pubs[name] = self.create_publisher(message_class(types[name]), self.published_name(name),
                                                    publisher_qos(md.get("offered_qos_profiles") or []))
        missing = [t for t in want if t not in self.topics and not (t == T.CLOCK and self.clock_hz > 0)]
        if missing:
            raise B.BagError(f"topics: {', '.join(missing)} not in {self.bag}")
        if not self.topics:  # (an empty list would read as "every topic" below)
            raise B.BagError(f"topics: {want} leave nothing to replay with clock = {self.clock_hz:g} Hz, rule: a "
                             "recorded topic besides /clock (the clock is made from the replayed messages' times)")
        self.clock_pub = None
        if self.clock_hz > 0:
            from rosgraph_msgs.msg import Clock
            self._Clock = Clock
            self.clock_pub = self.create_publisher(Clock, T.CLOCK, QoSProfile(depth=10))
        self.published = {t: 0 for t in self.topics}
        self.clock_published = 0  # /clock messages made here (--clock), not from the bag
        self.last_span_ns = 0     # ns of bag time the last full pass covered (play_once)
        self.get_logger().info(f"replaying {self.bag} ({len(self.topics)} topic{'' if len(self.topics) == 1 else 's'}) "
                               f"at rate {self.rate:g}"
                               + (f", /clock at {self.clock_hz:g} Hz" if self.clock_pub else "")
                               + (", looping" if self.loop else "")
                               + ("" if self.namespace == "/" else f", into namespace {self.namespace}"))

    def target_namespace(self, meta: Dict) -> str:
        """The ``namespace`` parameter, else the node's own (``-r __ns:=``), else the bag's (see the module doc)."""
        chosen = self.get_parameter("namespace").value or ""
        if not chosen and self.get_namespace() != "/":
            chosen = self.get_namespace()
        if not chosen:
            chosen = (meta.get("custom_data") or {}).get("blfanbg.namespace", "/")
        try:
            return T.check_namespace(chosen)
        except ValueError as exc:
            raise B.BagError(str(exc)) from None

    def published_name(self, name: str) -> str:
        """Where a recorded topic goes: a contract topic into our namespace, any other as recorded."""
        return T.resolve(name, self.namespace) if name in T.TYPES else name

    def _publish_clock(self, bag_ns: int) -> None:
        m = self._Clock()
        m.clock.sec, m.clock.nanosec = divmod(int(bag_ns), 1_000_000_000)
        self.clock_pub.publish(m)
        self.clock_published += 1

    def summary(self, messages: int) -> str:
        """The stop line: the bag's messages published, and the /clock messages made beside them."""
        return (f"published {messages} message{'' if messages == 1 else 's'}"
                + (f" and {self.clock_published} /clock" if self.clock_pub else ""))

    def play_once(self, should_stop=lambda: False) -> int:
        """Play the bag once; returns the number of messages published."""
        names = list(self.topics)
        start_wall = None
        first = None
        next_clock = 0.0
        period = 1.0 / self.clock_hz if self.clock_hz > 0 else None
        count = 0
        for topic, log_time, data in B.iter_in_log_time_order(self.bag, names):
            if first is None:
                first = log_time
                start_wall = time.monotonic()
            target = start_wall + (log_time - first) / 1e9 / self.rate
            while True:
                if should_stop() or not rclpy.ok():
                    return count
                now = time.monotonic()
                if period is not None and now >= next_clock:
                    pos = first + int((now - start_wall) * self.rate * 1e9)
                    self._publish_clock(min(pos, log_time))
                    next_clock = now + period
                if now >= target:
                    break
                wait = target - now
                if period is not None:
                    wait = min(wait, max(0.0, next_clock - now))
                if wait > 0:
                    time.sleep(min(wait, 0.1))  # a stop request is seen within 0.1 s, however sparse the bag
            self.pubs[topic].publish(bytes(data))
            self.published[topic] += 1
            count += 1
        self.last_span_ns = 0 if first is None else log_time - first  # bag time from the pass's first to its last
        if self.clock_pub is not None and first is not None:
            self._publish_clock(first + int((time.monotonic() - start_wall) * self.rate * 1e9))
        return count

    def play(self, should_stop=lambda: False) -> int:
        total = 0
        if self.wait_subscribers > 0:
            pubs = list(self.pubs.values()) + ([self.clock_pub] if self.clock_pub else [])
            deadline = time.monotonic() + 60.0
            while any(p.get_subscription_count() < self.wait_subscribers for p in pubs):
                if should_stop() or not rclpy.ok():
                    return 0
                if time.monotonic() > deadline:
                    self.get_logger().warn("replay: not every topic has a subscriber after 60 s; playing anyway")
                    break
                time.sleep(0.05)
        end = time.monotonic() + self.delay
        while time.monotonic() < end and rclpy.ok() and not should_stop():
            time.sleep(min(0.05, max(0.0, end - time.monotonic())))
        while True:
            played = self.play_once(should_stop)
            total += played
            if not self.loop or should_stop() or not rclpy.ok():
                break
            if self.last_span_ns == 0:
                # nothing, or one instant, to loop over (no message or one spans no time): another pass would
                # publish at once, a busy loop
                held = "no message" if played == 0 else f"{played} message{'' if played == 1 else 's'} at one instant"
                self.get_logger().warn(f"replay: the replayed topics hold {held}; --loop played them once")
                break
        if self.wait_acked > 0 and rclpy.ok() and not should_stop():
            self.wait_for_acks(self.wait_acked, should_stop)
        return total

    def wait_for_acks(self, timeout: float, should_stop=lambda: False) -> bool:
        """Wait up to ``timeout`` s in all until every reliable publisher's samples are acknowledged.

        In 0.1 s slices, so a signal (``should_stop``, Ctrl-C) ends the wait at once.
        """
        deadline = time.monotonic() + timeout
        pubs = list(self.pubs.items()) + ([(T.CLOCK, self.clock_pub)] if self.clock_pub else [])
        late = []
        for name, pub in pubs:
            while True:
                left = deadline - time.monotonic()
                if pub.wait_for_all_acked(Duration(nanoseconds=int(max(0.0, min(0.1, left)) * 1e9))):
                    break
                if left <= 0.1 or should_stop() or not rclpy.ok():
                    late.append(name)
                    break
        if late:
            self.get_logger().warn(f"replay: {', '.join(late)}: not every subscriber acknowledged the last "
                                   f"messages within {timeout:g} s")
        return not late


def main(args=None) -> None:
    from rclpy.signals import SignalHandlerOptions

    from blfanbg_ros.core.processes import install_stack_dump
    from blfanbg_ros.ros.runtime import StopSignal, init_rclpy, print_usage_if_asked
    if print_usage_if_asked(NODE_NAME, __doc__, args):
        return
    if not init_rclpy(NODE_NAME, args, signal_handler_options=SignalHandlerOptions.NO):
        raise SystemExit(2)
    install_stack_dump()
    stop = StopSignal().install()
    node = None
    try:
        try:
            node = ReplayNode()
        except B.BagError as exc:
            rclpy.logging.get_logger(NODE_NAME).error(str(exc))
            raise SystemExit(2)
        n = node.play(lambda: stop.requested)
        node.get_logger().info(node.summary(n) + ("; interrupted" if stop.requested else ""))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
