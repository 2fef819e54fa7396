"""``blfanbg_recorder``: record the run's topics into a rosbag2 (MCAP) bag.

Parameters

* ``output`` (string): bag directory (default ``blfanbg_YYYY_MM_DD-HH_MM_SS``
  in the working directory, like ``ros2 bag record``); it must not hold a bag.
* ``topics`` (string array): what to record, default ``topics.RECORDED``.
* ``compression`` (string): MCAP chunk compression, ``zstd`` (default),
  ``lz4`` or ``none``.
* ``log_time`` (string): ``sim`` (default) stores each message at its sim
  time (header stamp or Clock value; a command the sim time of the step its
  ``step:<k>`` label names, once dt is known; other header-less messages get the
  latest sim time seen), ``receive`` at the wall-clock receive time as rosbag2 does.
  publish_time is always the publisher's DDS source timestamp (wall clock).
* ``depth`` (integer): keep-last depth of every subscription (default 20000:
  seconds of buffering at lockstep rates, so a busy disk never drops).
* ``chunk_size`` (integer): bytes per MCAP chunk (default 1 MiB); a chunk
  also closes after 1 s, so a SIGKILL loses at most about a second.
* ``scenario`` (string): scenario name for the manifest (bringup: the params
  file's base name); ``blfanbg report`` titles its table with it.
* ``params_file`` (string): a params file whose two node blocks go into the
  manifest at once; without it the recorder asks ``/blfanbg_sim`` and
  ``/blfanbg_controller`` for their parameters when they appear.
* ``timing_mode`` (string): ``lockstep`` or ``realtime`` for custom_data
  (``blfanbg.timing.mode``), which ``blfanbg report``'s gap check uses.

Losses are counted per topic (docs/recording.md, "Guarantees"): Fast DDS's
sample-lost events and gaps in each writer's sequence numbers, in the summary,
on ``/diagnostics`` once a wall second and in custom_data (``blfanbg.recorder.*``).

Namespaces: the recorder subscribes to the contract's topics in its own
namespace (``-r __ns:=/arm``: ``/arm/joint_states``, ``/arm/blfanbg_sim/...``;
``/clock`` and ``/diagnostics`` are global) and stores them under their
contract names (``/joint_states``, ...), so ``blfanbg report`` reads any
run's bag alike; the namespace is kept in the bag's custom data
(``blfanbg.namespace``) and ``blfanbg replay`` puts the topics back into it.
The manifest parameters are asked of the nodes in the same namespace.

Subscriptions are raw (serialized CDR is written unchanged) and made at start
for every topic, whether or not it is published yet; the types come from
``topics.TYPES``.  The bag writer runs on its own thread behind a queue, so a
DDS callback never waits on the disk.  SIGINT or SIGTERM stops spinning,
takes what is still queued in the subscriptions, drains the writer and
finalises the bag (summary, metadata.yaml); the per-topic counts are logged.
"""

from __future__ import annotations

import importlib
import os
import signal
import struct
import threading
import time
from typing import Dict, List, Optional

import rclpy
import rclpy.signals
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from blfanbg_ros import bag as B
from blfanbg_ros.core import topics as T
from blfanbg_ros.core.pacing import Resend
from blfanbg_ros.core.timeline import ns_of_step

NODE_NAME = "blfanbg_recorder"
PARAM_NODES = ("blfanbg_sim", "blfanbg_controller")
PARAM_RETRY_S = 1.0  # s: a parameter request unanswered this long is sent again


class _ParamRequest:
    """One step of reading a node's parameters ("list", then "get" of ``names``), sent again while unanswered."""

    def __init__(self, kind: str, ask, now: float, names: Optional[List[str]] = None) -> None:
        self.kind, self.ask, self.names = kind, ask, names
        self.resend = Resend(PARAM_RETRY_S)
        self.send(now)

    def send(self, now: float) -> None:
        self.future = self.ask()  # an earlier, lost request stays a pending future of the client: a few at most
        self.resend.sent(now)


def message_class(msgtype: str):
    pkg, ns, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


def subscription_qos(depth: int, reliable: bool = True) -> QoSProfile:
    """Keep-last ``depth``, volatile; reliable unless a publisher offers only best effort."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        default_out = time.strftime("blfanbg_%Y_%m_%d-%H_%M_%S")
        self.declare_parameter("output", default_out)
        self.declare_parameter("topics", list(T.RECORDED))
        self.declare_parameter("compression", "zstd")
        self.declare_parameter("log_time", "sim")
        self.declare_parameter("depth", 20000)
        self.declare_parameter("params_file", "")
        self.declare_parameter("chunk_size", B.DEFAULT_CHUNK_SIZE)
        self.declare_parameter("scenario", "")
        self.declare_parameter("timing_mode", "")
        self.scenario = self.get_parameter("scenario").value
        self.output = self.get_parameter("output").value or default_out
        self.topic_names: List[str] = list(self.get_parameter("topics").value or T.RECORDED)
        compression = self.get_parameter("compression").value or "zstd"
        self.log_time_mode = self.get_parameter("log_time").value
        if self.log_time_mode not in ("sim", "receive"):
            raise B.BagError(f"log_time: {self.log_time_mode!r} is not 'sim' or 'receive'")
        depth = int(self.get_parameter("depth").value)
        unknown = [t for t in self.topic_names if t not in T.TYPES]
        if unknown:
            raise B.BagError(f"topics: {', '.join(unknown)} not in the topic contract (topics.TYPES)")

        self.namespace = self.get_namespace()
        # contract name (what the bag stores) -> full name subscribed here (what the nodes in our namespace use)
        self.full_name = {t: T.resolve(t, self.namespace) for t in self.topic_names}
        self._manifest: Optional[Dict[str, str]] = None
        self._dt: Optional[float] = None  # s, the simulator's period: a command's step label -> its sim time
        custom = {"blfanbg.version": B.__version__, "blfanbg.log_time": self.log_time_mode,
                  "blfanbg.namespace": self.namespace}
        timing_mode = self.get_parameter("timing_mode").value
        if timing_mode not in ("", "lockstep", "realtime"):
            raise B.BagError(f"timing_mode: {timing_mode!r} is not 'lockstep', 'realtime' or '' (unknown)")
        if timing_mode:
            custom["blfanbg.timing.mode"] = timing_mode
        params_file = self.get_parameter("params_file").value
        if params_file:
            from blfanbg_ros.core.schema import load_params_file
            blocks = load_params_file(params_file)
            self._manifest = B.build_manifest(blocks["sim"], blocks["controller"],
                                              scenario=self.scenario or os.path.splitext(os.path.basename(params_file))[0],
                                              source="blfanbg_recorder (params_file)")
            self._dt = float(blocks["sim"]["dt"])
            custom.update(B.manifest_custom_data(self._manifest))
        self._error_logged = False
        writer = B.BagWriter(self.output, compression=compression, chunk_interval=1.0,
                             chunk_size=int(self.get_parameter("chunk_size").value),
                             manifest=self._manifest, on_error=self._on_writer_error,
                             custom_data=custom)
        self.bag_dir = writer.path
        self.received: Dict[str, int] = {t: 0 for t in self.topic_names}
        # what DDS lets us know of samples that never reached us: the reader's sample-lost events
        # (Fast DDS: a sample the writer no longer had to repair) and gaps in each writer's sequence numbers
        self.lost: Dict[str, int] = {t: 0 for t in self.topic_names}
        self.seq_gaps: Dict[str, int] = {t: 0 for t in self.topic_names}
        self._last_seq: Dict[str, int] = {}
        self._qos_known = set()
        self._last_sim = 0
        self._stamped = {}
        channels = {}
        for topic in self.topic_names:
            # the Channel record waits for the first message, so discovery can still set the offered QoS
            channels[topic] = writer.add_topic(topic, T.TYPES[topic], trim=True, announce=False)
        self.writer = B.ThreadedBagWriter(writer)
        put = self.writer.put
        receive_mode = self.log_time_mode == "receive"
        unpack = struct.Struct("<iI").unpack_from
        self._subs = []
        self._sub_of: Dict[str, object] = {}
        self._callbacks = {}
        self._depth = depth
        for topic in self.topic_names:
            msgtype = T.TYPES[topic]
            ch = channels[topic]
            stamped = msgtype in B._STAMPED
            labelled = topic == T.COMMANDS
            counts = self.received
            gaps, last_seq = self.seq_gaps, self._last_seq

            def cb(data, info, ch=ch, stamped=stamped, labelled=labelled, topic=topic):
                if receive_mode:
                    lt = info["received_timestamp"]
                elif stamped and len(data) >= 12:
                    sec, nsec = unpack(data, 4)
                    lt = sec * 1_000_000_000 + nsec
                    if lt > self._last_sim:
                        self._last_sim = lt
                else:
                    # a command's time is the step it answers ("step:<k>"), not the latest state seen: in
                    # lockstep that is the next state's, and in realtime any later one (issue 12 item 5)
                    k = B.command_step_of(data) if labelled and self._dt is not None else None
                    lt = ns_of_step(k, self._dt) if k is not None else self._last_sim
                seq = info["publication_sequence_number"]
                last = last_seq.get(topic)
                if last is not None and seq > last + 1:
                    gaps[topic] += seq - last - 1
                last_seq[topic] = seq  # lower than before: another writer (or a new one); counted from here
                put((ch, data, lt, info["source_timestamp"], seq & 0xFFFFFFFF))
                counts[topic] += 1

            self._callbacks[topic] = cb
            sub = self.create_subscription(message_class(msgtype), self.full_name[topic], cb, subscription_qos(depth),
                                           raw=True, event_callbacks=self._events(topic))
            self._subs.append(sub)
            self._sub_of[topic] = sub
        self._param_clients = {}
        self._param_results: Dict[str, Dict] = {}
        self._pending: Dict[str, _ParamRequest] = {}
        self._discovery = self.create_timer(0.5, self._discover)
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, 10)
        self._diagnostics_timer = self.create_timer(1.0, self.publish_diagnostics,
                                                    clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._discover()  # publishers already there (a recorder started late) give their QoS before any message
        where = "" if self.namespace == "/" else f" of namespace {self.namespace}"
        self.get_logger().info(f"recording {len(self.topic_names)} topics{where} to {self.bag_dir} "
                               f"({compression}, log_time={self.log_time_mode})")

    def _events(self, topic: str) -> SubscriptionEventCallbacks:
        def on_lost(status, topic=topic):
            self.lost[topic] += status.total_count_change
        return SubscriptionEventCallbacks(message_lost=on_lost)

    # -- discovery: offered QoS for metadata, parameters for the manifest

    def _discover(self) -> None:
        for topic in self.topic_names:
            if topic in self._qos_known:
                continue
            infos = [i for i in self.get_publishers_info_by_topic(self.full_name[topic]) if i.node_name != NODE_NAME]
            if infos:
                profiles = [B.qos_from_rclpy(i.qos_profile) for i in infos]
                self.writer.call(self._set_offered_qos, topic, profiles)
                self._qos_known.add(topic)
                if any(p["reliability"] == "best_effort" for p in profiles):
                    self._resubscribe(topic, reliable=False)
        if self._manifest is None:
            self._fetch_params()

    def _set_offered_qos(self, writer, topic: str, profiles) -> None:
        """On the writer thread, in order with the messages."""
        if not writer.set_offered_qos(topic, profiles):
            self.get_logger().info(f"{topic}: the publishers' QoS was found after the topic's first message; the "
                                   "bag keeps the default profile for it (MCAP channel records are final)")

    def _resubscribe(self, topic: str, reliable: bool) -> None:
        """Like rosbag2: a reliable reader would not match a best-effort writer, so read best effort."""
        old = self._sub_of[topic]
        self.drain()
        new = self.create_subscription(message_class(T.TYPES[topic]), self.full_name[topic], self._callbacks[topic],
                                       subscription_qos(self._depth, reliable), raw=True,
                                       event_callbacks=self._events(topic))
        self._subs[self._subs.index(old)] = new
        self._sub_of[topic] = new
        self.destroy_subscription(old)
        self.get_logger().info(f"{topic}: a publisher offers best effort; subscribed best effort")

    def _fetch_params(self) -> None:
        from rclpy.parameter import parameter_value_to_python
        from rclpy.parameter_client import AsyncParameterClient
        names = {n for n, ns in self.get_node_names_and_namespaces() if ns == self.namespace}  # the nodes beside us
        for node in PARAM_NODES:
            if node in self._param_results or node not in names:
                continue
            client = self._param_clients.get(node)
            if client is None:
                client = self._param_clients[node] = AsyncParameterClient(self, node)
            state = self._pending.get(node)
            now = time.monotonic()
            if state is not None and not state.future.done() and state.resend.due(now):
                state.send(now)  # unanswered: a request sent just as the service appeared can be lost
            if state is None:
                if client.services_are_ready():
                    self._pending[node] = _ParamRequest("list", lambda c=client: c.list_parameters([], 0), now)
            elif state.kind == "list" and state.future.done():
                res = state.future.result()
                # the node's own parameters (the schema's, both scopes), not rclpy's use_sim_time & co.
                from blfanbg_ros.core.schema import params_for
                known = set(params_for("sim" if node == "blfanbg_sim" else "controller"))
                pnames = [n for n in res.result.names if n in known] if res else []
                self._pending[node] = _ParamRequest("get", lambda c=client, names=pnames: c.get_parameters(names),
                                                    now, pnames)
            elif state.kind == "get" and state.future.done():
                res = state.future.result()
                values = {}
                if res is not None:
                    for n, v in zip(state.names, res.values):
                        values[n] = parameter_value_to_python(v)
                self._param_results[node] = values
        if all(n in self._param_results for n in PARAM_NODES):
            from blfanbg_ros.core.schema import params_for
            split = {}
            for node, values in self._param_results.items():
                defs = params_for("sim" if node == "blfanbg_sim" else "controller")
                split[node] = ({k: v for k, v in values.items() if defs[k].scope == "scenario"},
                               {k: v for k, v in values.items() if defs[k].scope == "node"})
            sim, ctrl = split["blfanbg_sim"][0], split["blfanbg_controller"][0]
            self._manifest = B.build_manifest(sim, ctrl, scenario=self.scenario,
                                              source="blfanbg_recorder (node parameters)",
                                              options={node: parts[1] for node, parts in split.items()})
            if "dt" in sim:
                self._dt = float(sim["dt"])
            self.writer.call(lambda w, m: w.add_metadata(B.MANIFEST_NAME, m), self._manifest)
            custom = B.manifest_custom_data(self._manifest)
            mode = split["blfanbg_sim"][1].get("timing.mode")
            if mode:
                custom["blfanbg.timing.mode"] = str(mode)
            self.writer.call(lambda w, c: w.update_custom_data(c), custom)
            self.get_logger().info(f"manifest: parameters of {', '.join(PARAM_NODES)} "
                                   f"(sha256 {self._manifest['params_sha256'][:12]})")

    def missed(self) -> Dict[str, int]:
        """Per topic, the samples DDS says never reached us: the larger of the sample-lost events and the
        sequence gaps (two views of one loss; either may see what the other does not)."""
        return {t: max(self.lost[t], self.seq_gaps[t]) for t in self.topic_names}

    def loss_record(self) -> Dict[str, str]:
        """The counters for metadata.yaml's custom_data (canonical JSON, {topic: count})."""
        return {"blfanbg.recorder.received": B.canonical_json(self.received),
                "blfanbg.recorder.lost": B.canonical_json(self.lost),
                "blfanbg.recorder.sequence_gaps": B.canonical_json(self.seq_gaps)}

    def publish_diagnostics(self) -> None:
        """/diagnostics, once a wall second: per topic received, lost (DDS events), sequence gaps."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        missed = self.missed()
        total = sum(missed.values())
        status = DiagnosticStatus(name=f"{self.get_fully_qualified_name().lstrip('/')}: recording",
                                  hardware_id=self.bag_dir)
        status.level = DiagnosticStatus.WARN if total else DiagnosticStatus.OK
        status.message = (f"{total} messages never reached the recorder" if total else
                          f"{sum(self.received.values())} messages, none missed")
        status.values = [KeyValue(key=t, value=f"{self.received[t]} received, {self.lost[t]} lost, "
                                               f"{self.seq_gaps[t]} sequence gaps") for t in self.topic_names]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)

    def _on_writer_error(self, message: str) -> None:
        if not self._error_logged:
            self._error_logged = True
            self.get_logger().error(message)

    # -- shutdown

    def drain(self) -> int:
        """Take every message the subscriptions hold now, without the executor."""
        taken = 0
        for sub in self._subs:
            cb = sub.callback
            handle = sub.handle
            take = handle.take_message
            msg_type = sub.msg_type
            try:
                with handle:
                    while True:
                        r = take(msg_type, True)
                        if r is None:
                            break
                        cb(r[0], r[1])
                        taken += 1
            except Exception:  # noqa: BLE001 - a handle already gone has nothing to give
                continue
        return taken

    def finish(self) -> Dict:
        """Drain, close the bag, log per-topic counts; returns the bag metadata."""
        self._discovery.cancel()
        self._diagnostics_timer.cancel()
        self.drain()
        self.writer.call(lambda w, c: w.update_custom_data(c), self.loss_record())
        meta = self.writer.close()
        w = self.writer.writer
        written = w.counts()
        lines = [f"  {t}: {written.get(t, 0)} written / {self.received[t]} received, {self.lost[t]} lost (DDS), "
                 f"{self.seq_gaps[t]} missing (sequence gaps)" for t in self.topic_names]
        status = f" FAILED: {w.error} ({w.dropped} dropped)" if w.error else ""
        missed = sum(self.missed().values())
        if missed:
            status += f"; {missed} messages never reached the recorder (DDS lost them)"
        self.get_logger().info(f"bag {self.bag_dir}: {meta['message_count']} messages{status}\n" + "\n".join(lines)
                               + f"\n  writer backlog peak: {self.writer.max_backlog}")
        try:
            self.publish_diagnostics()
        except Exception:  # noqa: BLE001 - the context may be shutting down; the log line above has it all
            pass
        return meta


def main(args=None) -> int:
    """Exit status: 0, 2 for a start-up error (one line), 1 if the bag could not be written in full."""
    from blfanbg_ros.core.processes import install_stack_dump
    from blfanbg_ros.ros.runtime import init_rclpy, print_usage_if_asked, shutdown_executor
    from blfanbg_ros.core.schema import ConfigFileError, ParameterError
    if print_usage_if_asked(NODE_NAME, __doc__, args):
        return 0
    if not init_rclpy(NODE_NAME, args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO):
        return 2
    install_stack_dump()
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = executor = None
    exit_code = 0
    try:
        try:
            node = RecorderNode()
        except (B.BagError, ParameterError, ConfigFileError) as exc:
            rclpy.logging.get_logger(NODE_NAME).error(str(exc))
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # Spin in slices so a signal (which only sets `stop`) is seen within 0.1 s.  Each wake-up
        # then takes everything the subscriptions hold directly: the executor's per-callback cost
        # (a wait set rebuilt per message) would cap recording far below lockstep rates.
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
            node.drain()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                node.finish()
                if node.writer.writer.error:
                    exit_code = 1
            except Exception as exc:  # noqa: BLE001 - report, and still destroy the node and shut down
                node.get_logger().error(f"closing the bag failed: {exc}")
                exit_code = 1
        shutdown_executor(executor)
        executor = None
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return exit_code


if __name__ == "__main__":
    raise SystemExit(main())
