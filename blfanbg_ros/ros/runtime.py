"""What both nodes share at run time: executors, QoS, stamps and reusable messages.

Stamps carry the step index exactly: the simulator stamps state k with
t_k = k * dt rounded to the nanosecond, and the controller recovers
k = round(t_stamp / dt) and uses k * dt, so both sides evaluate the same
float t_k (dt is far above 1 ns).
"""

from __future__ import annotations

import math
import re
import signal
import time
from typing import Dict, Iterable, Sequence, Tuple

from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from blfanbg_ros.core import topics
from blfanbg_ros.core.processes import install_stack_dump
from blfanbg_ros.core.schema import namespaced_key
from blfanbg_ros.core.timeline import ns_of_step, step_of_ns

EXECUTORS = ("events", "single_threaded")

# Subscriptions of the loop (states in the controller, commands in the simulator) keep
# only the newest sample: lockstep has one message in flight per direction, and a
# free-running consumer wants the latest.  Reliable, because a lost state or
# command would stall lockstep.
LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
LATEST_RELIABLE = LATEST  # the name blfanbg_ros.bench.bench imports

# The loop's inputs as the nodes subscribe them: like LATEST, but a queue of INPUT_DEPTH, so that a
# burst of other messages on the topic (a flood of bad joint states, a second command source) cannot
# push the one sample the loop waits for out of a depth-1 queue before it is taken.  A lost lockstep
# sample costs a re-send (timing.resend_period, 0.25 s), a rejected one a few microseconds; a burst
# shorter than INPUT_DEPTH now costs only the latter.  In realtime a consumer slower than its input
# answers at most INPUT_DEPTH - 1 samples behind the newest (the simulator's deadline accounting shows it).
INPUT_DEPTH = 16
INPUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=INPUT_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE)


def state_qos(reliability: str) -> QoSProfile:
    """The controller's /joint_states subscription QoS (``joint_states.reliability``): INPUT, or INPUT best
    effort, which also matches the sensor-data QoS many drivers publish with (a reliable reader does not)."""
    if reliability == "best_effort":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=INPUT_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)
    return INPUT

# Publishers keep a history, so a slower reliable reader (a recorder, an echo) is repaired from it instead of
# losing samples the writer already replaced.  A sample a reader missed (Fast DDS's shared-memory port full
# while the reader's process waited for a CPU) is re-sent only after the reader NACKs it, on the writer's next
# heartbeat (Fast DDS default: every 3 s).  At lockstep rates a history of 1000 (< 0.5 s) was replaced before
# that under load: the recorder's residual loss (1-27 % of a flood at load 12-18; docs/recording.md,
# "Guarantees").  A history of RECORDED_DEPTH (~2 s of the fastest topic) lost nothing, but on a loop topic in
# realtime it lets a slow reader be repaired with states up to 2 s old (a controller answered 0.2 s old states
# and tripped timing.max_lag).  So: RECORDED for what only recorders read (the controller's outputs) and for
# every topic in lockstep, where one sample is in flight; PUBLISHED for the loop's topics in realtime, where a
# reader that falls behind should skip to the newest rather than be repaired.
PUBLISHED_DEPTH = 1000
RECORDED_DEPTH = 20000
PUBLISHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=PUBLISHED_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
RECORDED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RECORDED_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def loop_topic_qos(lockstep: bool) -> QoSProfile:
    """The history of a topic the control loop reads (states, commands): deep in lockstep, shallow in realtime."""
    return RECORDED if lockstep else PUBLISHED
# How long a node leaving after its run waits, in all, for its readers to acknowledge what it published: the
# last samples a reader missed are repaired only at the next heartbeat (3 s, see above).
ACK_BUDGET_S = 3.5


def wait_for_acks(publishers, budget_s: float = ACK_BUDGET_S) -> bool:
    """Wait until every reliable reader of each publisher has acknowledged all it was sent, at most ``budget_s``
    in all; True if all did.  Without it, a process that exits right after a burst takes the samples a reader
    still lacks with it (the tail of a recording)."""
    from rclpy.duration import Duration
    deadline = time.monotonic() + budget_s
    acked = True
    for publisher in publishers:
        left = deadline - time.monotonic()
        if left <= 0 or not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            acked = False
    return acked

# Latched state (robot_description): the last message, kept for any subscriber that joins later.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

_NS_PER_S = 1_000_000_000


def contract_names(node) -> Dict[str, str]:
    """{contract topic: the full name ``node`` uses for it}, namespace and remaps applied (for log lines)."""
    return {name: node.resolve_topic_name(topics.relative(name)) for name in topics.TYPES}


def node_label(node) -> str:
    """The node's name for /diagnostics (a global topic): ``blfanbg_sim`` in the root namespace,
    ``arm/blfanbg_sim`` in ``/arm``, so the statuses of two arms can be told apart."""
    return node.get_fully_qualified_name().lstrip("/")


def make_executor(kind: str):
    """``events`` (rclpy.experimental.EventsExecutor, faster) or ``single_threaded``."""
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # pragma: no cover - rclpy older than 7.1.4
            return SingleThreadedExecutor()
        return EventsExecutor()
    return SingleThreadedExecutor()


def shutdown_executor(executor) -> None:
    """Shut an executor down while the context and its nodes still exist.

    rclpy 7.1's EventsExecutor keeps its entities' event handlers entered until
    it is torn down; torn down only by garbage collection after
    ``rclpy.try_shutdown()``, it once segfaulted at exit in
    ``event_handler.__exit__``.  Call this after ``remove_node`` and before
    ``destroy_node``.  It does not cure every teardown crash after a SIGKILLed
    peer (one was seen later inside ``Node.destroy_node``; docs/safety.md,
    "Known problems").
    """
    if executor is None:
        return
    try:
        executor.shutdown(timeout_sec=1.0)
    except Exception:  # noqa: BLE001 - already shut down, or the context is gone
        pass


class StopSignal:
    """SIGINT / SIGTERM as a flag the spin loop checks, instead of a shut-down context.

    With rclpy's own handlers a signal shuts the context down at once, so the
    node's last log line and its last messages would meet a dead context.  Here
    the first signal only sets :attr:`requested`; the loop ends after the
    callback in progress, and the node closes, logs and is destroyed while the
    context is still valid.  A second signal raises KeyboardInterrupt.
    """

    def __init__(self) -> None:
        self.requested = False

    def install(self) -> "StopSignal":
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True


def spin(node, executor, stop: StopSignal) -> None:
    """Run ``node``'s callbacks until a signal arrives, the node sets ``done`` or the context ends.

    A timed ``spin_once`` loop for every executor: the EventsExecutor of rclpy
    7.1 neither returns from ``spin()`` nor runs timers in an untimed
    ``spin_once()``, and the loop must see :class:`StopSignal` within 0.1 s.
    """
    executor.add_node(node)
    context = node.context
    try:
        while not stop.requested and not node.done and context.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        try:
            executor.remove_node(node)
        except Exception:  # noqa: BLE001 - the executor may already be gone at shutdown
            pass


def run_node(node_class, node_name: str, args=None) -> int:
    """The nodes' main(): the ros2/examples (jazzy) shape, plus a signal flag and a clean close.

    SIGUSR1 dumps the Python stacks (:func:`blfanbg_ros.core.processes.install_stack_dump`).  ``rclpy.init``; build the node (a :class:`~blfanbg_ros.core.schema.ParameterError` at start-up ends
    with its one-line message and exit 2); spin until SIGINT/SIGTERM; then ``node.close()`` (logged),
    ``destroy_node`` and ``rclpy.try_shutdown()``.  Returns the node's exit code.
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from blfanbg_ros.core.schema import ParameterError

    if print_usage_if_asked(node_name, sys.modules[node_class.__module__].__doc__, args):
        return 0
    if not init_rclpy(node_name, args, signal_handler_options=SignalHandlerOptions.NO):
        return 2
    install_stack_dump()
    stop = StopSignal().install()
    node = executor = None
    exit_code = 0
    try:
        node = node_class()
        executor = make_executor(node.executor_kind)
        spin(node, executor, stop)
    except ParameterError as exc:
        print(f"{node_name}: error: {exc}", file=sys.stderr)
        exit_code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                summary = node.close()
                if summary:
                    node.get_logger().info(summary)
            except Exception as exc:  # noqa: BLE001 - a failed close must not skip destroy and shutdown
                node.get_logger().error(f"closing failed: {exc}")
                exit_code = exit_code or 1
        shutdown_executor(executor)
        executor = None  # collected now, while the context is valid
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if getattr(node, "fatal", None):  # the node ended itself on an error it explains in one line, the last
        print(f"{node_name}: error: {node.fatal}", file=sys.stderr)
    if exit_code:
        return exit_code
    return node.exit_code if node is not None else 0


def print_usage_if_asked(node_name: str, doc: str, args=None) -> bool:
    """``-h`` / ``--help`` before any ``--ros-args``: print the node's usage to stdout and return True
    (the caller exits 0 without starting anything); False otherwise.  rcl would ignore the flag and run."""
    import os
    import sys

    argv = list(sys.argv if args is None else args)
    user_args = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if not any(a in ("-h", "--help") for a in user_args):
        return False
    program = os.path.splitext(os.path.basename(argv[0]))[0] if argv else node_name
    summary = (doc or "").strip().split("\n\n")[0]
    text = (f"usage: {program} [-h] [--ros-args [--params-file FILE] [-p NAME:=VALUE ...] [-r __ns:=/NAMESPACE] ...]\n\n"
          f"{summary}\n\n"
          "Parameters: docs/parameters.md (blfanbg docs); topics, namespaces and timing: docs/ros.md.\n"
          "-h, --help  print this and exit")
    try:
        print(text)
        sys.stdout.flush()
    except BrokenPipeError:  # `sim_node --help | head`
        pass
    return True


def init_rclpy(node_name: str, args=None, **init_kwargs) -> bool:
    """``rclpy.init`` after :func:`check_params_files`; False (and one line on stderr) if either refuses.

    In a namespace (``-r __ns:=/arm``) the params files are first given to rcl
    with their node blocks keyed in that namespace (:func:`namespaced_params_args`).
    """
    import sys

    import rclpy

    from blfanbg_ros.core.schema import ConfigFileError
    argv = list(sys.argv if args is None else args)
    try:
        check_params_files(argv)
        rclpy.init(args=namespaced_params_args(argv), **init_kwargs)
    except (ConfigFileError, RuntimeError) as exc:  # rclpy's RCLError is a RuntimeError
        print(f"{node_name}: error: {rcl_error_line(exc)}", file=sys.stderr)
        return False
    return True


def check_params_files(argv: Sequence[str]) -> None:
    """Each ``--params-file PATH`` after ``--ros-args`` exists, is well-formed YAML and has one type per array.

    rcl parses these inside ``rclpy.init`` and fails with a traceback-shaped
    RCLError; checking first gives the same one-line message the offline CLI
    gives (schema.read_yaml_file).  What the file holds is validated later,
    per node, against the schema.
    """
    from blfanbg_ros.core.schema import check_uniform_arrays, read_yaml_file
    for _, path in ros_arg_values(argv, ("--params-file",)):
        check_uniform_arrays(path, read_yaml_file(path))


def ros_arg_values(argv: Sequence[str], flags: Sequence[str]):
    """(index of the value, value) of every ``FLAG VALUE`` inside ``--ros-args`` ... (``--``) in ``argv``."""
    argv = list(argv)
    in_ros_args = False
    for i, arg in enumerate(argv):
        if arg == "--ros-args":
            in_ros_args = True
        elif arg == "--":
            in_ros_args = False
        elif in_ros_args and arg in flags and i + 1 < len(argv):
            yield i + 1, argv[i + 1]


def namespace_of_args(argv: Sequence[str]) -> str:
    """The namespace a ``-r __ns:=NS`` (or ``--remap``, or ``<node>:__ns:=NS``) after ``--ros-args`` sets; "/" without."""
    namespace = "/"
    for _, rule in ros_arg_values(argv, ("-r", "--remap")):
        head, sep, value = rule.partition("__ns:=")
        if sep and (head == "" or (head.endswith(":") and "/" not in head)):
            namespace = value
    return namespace


def namespaced_block_keys(document, namespace: str):
    """A params document whose bare node keys (``blfanbg_sim``) are put in ``namespace`` (``/arm/blfanbg_sim``).

    rcl matches a block's key against the node's fully qualified name, so the
    ``blfanbg_sim:`` block of ``config/*.yaml`` would not reach ``/arm/blfanbg_sim``
    and the node would run on defaults.  Keys that already say where they
    apply (``/...``, wildcards such as ``/**``, ``ns/node``) are kept.
    """
    ns = topics.check_namespace(namespace)
    if ns == "/" or not isinstance(document, dict):
        return document
    return {namespaced_key(key, ns): value for key, value in document.items()}


def namespaced_params_args(argv: Sequence[str]) -> list:
    """``argv`` with each ``--params-file PATH`` replaced, in a namespace, by a copy keyed by
    :func:`namespaced_block_keys` (a temporary file removed at exit); unchanged in the root namespace."""
    import atexit
    import os
    import shutil
    import tempfile

    import yaml

    from blfanbg_ros.core.schema import read_yaml_file
    argv = list(argv)
    namespace = namespace_of_args(argv)
    try:
        if topics.check_namespace(namespace) == "/":
            return argv
    except ValueError:
        return argv  # rcl refuses the namespace itself, with its own message
    tmpdir = None
    for i, original in list(ros_arg_values(argv, ("--params-file",))):
        if tmpdir is None:
            tmpdir = tempfile.mkdtemp(prefix="blfanbg_params_")
            atexit.register(shutil.rmtree, tmpdir, True)
        path = os.path.join(tmpdir, f"{i}_{os.path.basename(original)}")
        with open(path, "w", encoding="utf-8") as stream:
            yaml.safe_dump(namespaced_block_keys(read_yaml_file(original), namespace), stream, sort_keys=False)
        argv[i] = path
    return argv


def rcl_error_line(exc: BaseException) -> str:
    """The first line of an exception's text, without rcl's ``, at /path/file.c:NN`` trail."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return re.sub(r"(, at [^,]+\.c:\d+)+$", "", text)


class LogThrottle:
    """A per-key time check to make before logging on a per-step path.

    rclpy's ``throttle_duration_sec`` is applied only after the logger has
    inspected the caller's frame: a suppressed warning still costs about
    0.7 ms here (measured), seven control periods.  Checked first, the same
    throttling costs well under a microsecond::

        if self.log_throttle.due("breach", 1.0):
            self.get_logger().warning(...)
    """

    def __init__(self) -> None:
        self._last = {}

    def due(self, key: str, period: float) -> bool:
        """True (and restart the period) if ``key`` was last let through ``period`` s ago or never."""
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= period:
            self._last[key] = now
            return True
        return False


def stamp_of_step(k: int, dt: float) -> Tuple[int, int]:
    """(sec, nanosec) of t_k = k * dt, rounded to the nanosecond."""
    return divmod(ns_of_step(k, dt), _NS_PER_S)


def step_of_stamp(sec: int, nanosec: int, dt: float) -> int:
    """The step index k whose stamp this is (core.timeline.step_of_ns)."""
    return step_of_ns(sec * _NS_PER_S + nanosec, dt)


def all_finite(values: Iterable[float]) -> bool:
    return all(map(math.isfinite, values))


class StampedJointState:
    """One pre-allocated JointState per topic; only the stamp and arrays change per message.

    :meth:`publish` skips the conversion and the write while no subscription is
    matched (a node's diagnostics often have no listener; checking costs about
    1 us, converting and writing about 5 us).
    """

    def __init__(self, publisher, joints: Sequence[str]) -> None:
        self.publisher = publisher
        self.matched = publisher.get_subscription_count
        self.msg = JointState()
        self.msg.name = list(joints)

    def publish(self, sec: int, nanosec: int, position: Sequence[float] = (), velocity: Sequence[float] = (),
                effort: Sequence[float] = ()) -> None:
        if not self.matched():
            return
        msg = self.msg
        stamp = msg.header.stamp
        stamp.sec = sec
        stamp.nanosec = nanosec
        msg.position = position
        msg.velocity = velocity
        msg.effort = effort
        self.publisher.publish(msg)
