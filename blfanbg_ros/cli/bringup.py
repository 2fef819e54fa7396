"""``blfanbg bringup CONFIG.yaml``: both nodes as processes, one run, a metrics table.

What a launch file would do, without ``launch``: start ``blfanbg_controller``
and ``blfanbg_sim`` as two processes with ``--ros-args --params-file CONFIG``
(plus ``blfanbg_ros.ros.recorder_node`` first with ``--record DIR``), wait until
the simulator has run ``--duration`` seconds of sim time and exited, stop the
others (SIGINT; SIGTERM after a grace period; SIGKILL last; the recorder
last of all), then print the metrics table of the run.  With ``--record`` the bag is then checked
against the simulator's step count (``bag/completeness.py``): a topic that lacks a step is one error
line and exit status 1; the recorder's log (its per-topic summary) is kept as ``DIR/recorder.log``.

The metrics come from per-step series the two nodes write at exit
(``output.series``, see :mod:`blfanbg_ros.core.run_series`): exactly the values
they exchanged and computed.  In lockstep mode the table is identical to
``blfanbg simulate CONFIG --duration D``.

``--namespace NS`` starts every node with ``-r __ns:=NS``: their topics
move to ``NS/joint_states`` and so on (``/clock`` and ``/diagnostics`` stay
global), so several bringups can share one ROS domain.

``--foxglove`` also starts ``blfanbg_ros.ros.foxglove_bridge_node`` (first, so it sees the run from
its start), a live Foxglove WebSocket view on ``ws://127.0.0.1:PORT`` (``--foxglove-port``, default 8765;
0 picks a free port); the nodes start once it serves, and bringup prints its address
(``blfanbg bringup: Foxglove view on ws://127.0.0.1:PORT``; on a terminal the bridge's own log line says it).
It needs foxglove-sdk, and without it bringup refuses with one line before anything starts.  A lockstep
run may end before Foxglove connects: ``--mode realtime --duration 0`` runs until Ctrl-C at wall speed.

On a terminal the nodes' log lines (including the simulator's progress line
every simulated second) stream to stderr; otherwise they go to log files that
are printed only when something fails.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional

from blfanbg_ros.core.processes import set_parent_death_signal
from blfanbg_ros.core.metrics import run_metrics, table_and_note
from blfanbg_ros.core.run_series import SeriesError, load_series, merge_series
from blfanbg_ros.cli.simulate import check_bag_dir
from blfanbg_ros.core.schema import ParameterError, check_output_file, write_overrides_file
from blfanbg_ros.core.simulation import load_scenario
from blfanbg_ros.core.topics import check_namespace, resolve

GRACE_S = 5.0        # s, after SIGINT before SIGTERM
TERM_GRACE_S = 2.0   # s, after SIGTERM before SIGKILL
RECORDER_READY_S = 15.0  # s, how long to wait for the recorder's subscriptions
FOXGLOVE_READY_S = 30.0  # s, how long to wait for the Foxglove bridge to serve
_SERVING = re.compile(r"Foxglove WebSocket on (ws://[^\s]+:\d+)")  # the bridge's log line once it serves


class BringupError(RuntimeError):
    """A node failed to start or ended badly; the message says which and why."""


def add_arguments(p) -> None:
    p.add_argument("config", help="ROS 2 params file (config/*.yaml)")
    p.add_argument("--duration", type=float, default=10.0,
                   help="simulated seconds (default 10); 0 runs until Ctrl-C")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep (deterministic, as fast as the nodes go; default) or realtime (wall-clock paced)")
    p.add_argument("--controller", help="override controller.type for this run")
    p.add_argument("--record", metavar="DIR", help="also record the run's topics into DIR (blfanbg_ros.ros.recorder_node)")
    p.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    p.add_argument("--namespace", metavar="NS", default="/",
                   help="run the nodes in namespace NS (-r __ns:=NS; default /), e.g. /arm1 beside /arm2")
    p.add_argument("--foxglove", action="store_true",
                   help="also serve a live Foxglove WebSocket view (needs foxglove-sdk; README: Live view)")
    p.add_argument("--foxglove-port", type=int, default=8765, metavar="PORT",
                   help="the view's port (default 8765; 0: any free port; bringup prints the address)")


class NodeProcess:
    """One child process, its console log, and an orderly stop."""

    def __init__(self, label: str, argv: List[str], log_path: Optional[str], env: Dict[str, str]) -> None:
        self.label = label
        self.argv = argv
        self.log_path = log_path
        out = open(log_path, "w", encoding="utf-8") if log_path else None
        self._log = out
        self.proc = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL,
                                     stdout=out if out else None, stderr=subprocess.STDOUT if out else None,
                                     start_new_session=True, preexec_fn=set_parent_death_signal)

    def running(self) -> bool:
        return self.proc.poll() is None

    @property
    def returncode(self) -> Optional[int]:
        return self.proc.poll()

    def stop(self) -> Optional[int]:
        """SIGINT, then SIGTERM after GRACE_S, then SIGKILL; return the exit status."""
        for sig, grace in ((signal.SIGINT, GRACE_S), (signal.SIGTERM, TERM_GRACE_S), (signal.SIGKILL, None)):
            if self.proc.poll() is not None:
                break
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                continue
        rc = self.proc.wait()
        if self._log:
            self._log.close()
            self._log = None
        return rc

    def log_tail(self, lines: int = 20) -> str:
        if not self.log_path or not os.path.exists(self.log_path):
            return ""
        with open(self.log_path, "r", encoding="utf-8", errors="replace") as stream:
            return "".join(stream.readlines()[-lines:])


def _wait_for_recorder(recorder: NodeProcess, topics_to_record, namespace: str = "/") -> None:
    """Block until the recorder subscribes to every recorded topic (graph check), or give up."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C stays ours
    try:
        node = rclpy.create_node("blfanbg_bringup_probe", context=context, start_parameter_services=False,
                                 enable_rosout=False)
        deadline = time.monotonic() + RECORDER_READY_S
        while time.monotonic() < deadline and recorder.running():
            if all(node.count_subscribers(resolve(t, namespace)) > 0 for t in topics_to_record):
                break
            time.sleep(0.05)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    if not recorder.running():
        raise BringupError(f"recorder exited with status {recorder.returncode} before the run started")


def _wait_for_foxglove(bridge: NodeProcess) -> Optional[str]:
    """The bridge's address once it serves, from its log; None when its log goes to the terminal (its own line
    says it there).  A bridge that exits first, or stays silent for FOXGLOVE_READY_S, is a BringupError."""
    if not bridge.log_path:
        return None
    deadline = time.monotonic() + FOXGLOVE_READY_S
    while True:
        with open(bridge.log_path, encoding="utf-8", errors="replace") as stream:
            found = _SERVING.search(stream.read())
        if found:
            return found.group(1)
        if not bridge.running():
            raise BringupError(f"the Foxglove bridge exited with status {bridge.returncode} before it served")
        if time.monotonic() > deadline:
            raise BringupError(f"the Foxglove bridge did not serve within {FOXGLOVE_READY_S:g} s")
        time.sleep(0.05)


RECORDER_LOG = "recorder.log"  # the recorder's log, kept in the bag directory (its per-topic summary)


def keep_recorder_log(recorder: NodeProcess, record: str) -> None:
    """Copy the recorder's log (written when stderr is not a terminal) into the bag directory."""
    if recorder.log_path and os.path.exists(recorder.log_path) and os.path.isdir(record):
        shutil.copyfile(recorder.log_path, os.path.join(record, RECORDER_LOG))


def print_recording_gaps(record: str, steps: int) -> bool:
    """Check the bag against the run's ``steps`` (bag.completeness); print one error line per topic with a
    gap (and where the recorder's summary is); True if there was any."""
    from blfanbg_ros.bag import BagError
    from blfanbg_ros.bag.completeness import recording_gaps
    try:
        gaps = recording_gaps(record, last_step=steps)
    except BagError as exc:
        gaps = [str(exc)]
    for gap in gaps:
        print(f"blfanbg bringup: error: {record}: {gap}", file=sys.stderr)
    if gaps and os.path.exists(os.path.join(record, RECORDER_LOG)):
        print(f"(the recorder's summary: {os.path.join(record, RECORDER_LOG)})", file=sys.stderr)
    return bool(gaps)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def run(args) -> int:
    # SIGINT (even if the shell started us with it ignored) and SIGTERM both stop the run in order
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    overrides = {"controller": {"controller.type": args.controller}} if args.controller else None
    scenario = load_scenario(args.config, overrides)  # validates both blocks before anything starts
    try:
        namespace = check_namespace(args.namespace, "--namespace")
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    if args.duration < 0 or (0 < args.duration < scenario.dt):
        raise ParameterError(f"--duration: {args.duration} s, rule: 0 (until Ctrl-C) or >= dt = {scenario.dt} s")
    check_output_file("--json", args.json)  # the outputs, before any node starts (not found out after the run)
    if args.record is not None:  # given: "" is refused, not dropped
        check_bag_dir("--record", args.record)
    if args.foxglove:
        from blfanbg_ros.ros.foxglove_bridge_node import foxglove_available
        if not foxglove_available():
            raise ParameterError("--foxglove: foxglove-sdk is not installed (pip install foxglove-sdk)")
        if not 0 <= args.foxglove_port <= 65535:
            raise ParameterError(f"--foxglove-port: {args.foxglove_port}, rule: an integer in 0..65535")
    config = os.path.abspath(args.config)
    show = sys.stderr.isatty()
    workdir = tempfile.mkdtemp(prefix="blfanbg_bringup_")
    sim_series = os.path.join(workdir, "sim.npz")
    controller_series = os.path.join(workdir, "controller.npz")
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.setdefault("PYTHONUNBUFFERED", "1")

    def log_file(name: str) -> Optional[str]:
        return None if show else os.path.join(workdir, f"{name}.log")

    def python(module: str, *ros_args: str) -> List[str]:
        ns = [] if namespace == "/" else ["-r", f"__ns:={namespace}"]
        return [sys.executable, "-m", module, "--ros-args", *ns, *ros_args]

    record = None
    if args.record:
        if importlib.util.find_spec("blfanbg_ros.ros.recorder_node") is None:
            print("blfanbg bringup: warning: --record ignored: blfanbg_ros.ros.recorder_node is not installed",
                  file=sys.stderr)
        else:
            record = os.path.abspath(args.record)

    sim_over = {"timing.mode": args.mode, "timing.duration": float(args.duration), "output.series": sim_series}
    if show and args.duration > 0:  # about ten progress lines per run on a terminal
        sim_over["timing.progress_period"] = max(scenario.dt, args.duration / 10.0)
    # the simulator publishes /clock: the controller's clock (diagnostic stamps; the control time only with
    # timing.time_source clock) follows it; without this it is false, the ROS convention
    controller_over = {"output.series": controller_series, "use_sim_time": True, "timing.mode": args.mode}
    if args.mode == "lockstep":
        # the simulator ignores the state watchdog's fallback commands in lockstep; after the run they would
        # only reach a recorder (the simulator leaves before the controller is stopped)
        controller_over["state_timeout"] = 0.0
    if record:  # every recorded topic must reach the recorder from the first message on
        sim_over["timing.listeners"] = 1
        controller_over["timing.listeners"] = 1
    if args.controller:
        controller_over["controller.type"] = args.controller
    # overrides as node blocks in a second params file: a -p would lose to the config's own node block
    overrides = write_overrides_file(os.path.join(workdir, "overrides.yaml"),
                                     {"sim": sim_over, "controller": controller_over})
    sim_args = ["--params-file", config, "--params-file", overrides]
    controller_args = ["--params-file", config, "--params-file", overrides]

    processes: Dict[str, NodeProcess] = {}
    interrupted = False
    failure: Optional[str] = None
    try:
        if record:
            from blfanbg_ros.core.topics import RECORDED
            # the run's resolved scenario (the config with --controller applied), so the bag's manifest and
            # custom_data name what ran, as an offline bag of the same run does
            run_params = write_overrides_file(os.path.join(workdir, "run_params.yaml"),
                                              {"sim": scenario.sim, "controller": scenario.controller})
            processes["recorder"] = NodeProcess(
                "recorder", python("blfanbg_ros.ros.recorder_node", "-p", f"output:={record}", "-p", f"scenario:={scenario.name}",
                       "-p", f"params_file:={run_params}", "-p", f"timing_mode:={args.mode}"), log_file("recorder"), env)
            _wait_for_recorder(processes["recorder"], RECORDED, namespace)
        if args.foxglove:
            processes["foxglove"] = NodeProcess(
                "foxglove", python("blfanbg_ros.ros.foxglove_bridge_node", "-p", f"port:={args.foxglove_port}"),
                log_file("foxglove"), env)
            address = _wait_for_foxglove(processes["foxglove"])   # a viewer can connect before the run starts
            if address:
                print(f"blfanbg bringup: Foxglove view on {address}", file=sys.stderr, flush=True)
        processes["controller"] = NodeProcess("controller", python("blfanbg_ros.ros.controller_node", *controller_args),
                                              log_file("controller"), env)
        processes["sim"] = NodeProcess("sim", python("blfanbg_ros.ros.sim_node", *sim_args), log_file("sim"), env)
        while processes["sim"].running():
            if not processes["controller"].running():
                failure = f"blfanbg_controller exited with status {processes['controller'].returncode} during the run"
                break
            if "foxglove" in processes and not processes["foxglove"].running():
                failure = f"the Foxglove bridge exited with status {processes['foxglove'].returncode} during the run"
                break
            if "recorder" in processes and not processes["recorder"].running():
                # A failing disk does not end the recorder (it drops, reports and exits 1 at the end), so this
                # is a crash; both nodes may be waiting for it as a listener (timing.listeners), so stop.
                failure = f"the recorder exited with status {processes['recorder'].returncode} during the run"
                break
            time.sleep(0.05)
    except KeyboardInterrupt:
        interrupted = True
    except BringupError as exc:
        failure = str(exc)
    finally:
        # the simulator first (it stops the loop), then the controller, the recorder last
        codes = {}
        for name in ("sim", "controller", "foxglove", "recorder"):
            if name in processes:
                try:
                    codes[name] = processes[name].stop()
                except KeyboardInterrupt:  # a second Ctrl-C: stop the rest harder
                    processes[name].proc.kill()
                    codes[name] = processes[name].proc.wait()
    sim_rc = codes.get("sim")
    if failure is None and not interrupted and sim_rc not in (0, None):
        failure = f"blfanbg_sim exited with status {sim_rc}"
    for name, rc in codes.items():
        if name not in ("recorder", "foxglove") and failure is None and not interrupted and rc not in (0, -signal.SIGINT):
            failure = f"{name} exited with status {rc}"
    record_failure = None
    if failure is None and codes.get("recorder") not in (None, 0, -signal.SIGINT):
        record_failure = f"recording to {record} failed: the recorder exited with status {codes['recorder']}"

    def report_record_failure() -> None:
        print(f"blfanbg bringup: error: {record_failure}", file=sys.stderr)
        tail = processes["recorder"].log_tail()
        if tail:
            print(f"--- recorder log (last lines) ---\n{tail}", file=sys.stderr, end="")

    if failure:
        print(f"blfanbg bringup: error: {failure}", file=sys.stderr)
        for name, proc in processes.items():
            tail = proc.log_tail()
            if tail:
                print(f"--- {name} log (last lines) ---\n{tail}", file=sys.stderr, end="")
        print(f"(node logs kept in {workdir})", file=sys.stderr)
        return 1
    try:
        result = merge_series(load_series(sim_series), load_series(controller_series), scenario.name)
    except SeriesError as exc:
        print(f"blfanbg bringup: error: {exc}", file=sys.stderr)
        if record_failure:
            report_record_failure()
        print(f"(node logs kept in {workdir})", file=sys.stderr)
        return 130 if interrupted else 1
    c = scenario.controller
    metrics = run_metrics(result, c["metrics.steady_start"], c["metrics.jitter_window"])
    print(table_and_note(metrics, result.t, c["metrics.steady_start"]))
    meta = result.extra["sim_meta"]
    line = f"{args.mode}: {meta['steps']} steps"
    if args.mode == "realtime":
        line += f", {meta['missed_command_steps']} ran without a fresh command"
    elif meta.get("resent_states"):
        line += f", {meta['resent_states']} states re-sent (an answer was overdue; the run is unchanged)"
    print(line)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as stream:
            json.dump(metrics.as_dict(), stream, indent=2)
    if record_failure:  # the run itself completed (the table above); its bag did not
        report_record_failure()
        print(f"(node logs kept in {workdir})", file=sys.stderr)
        return 130 if interrupted else 1
    if record:
        keep_recorder_log(processes["recorder"], record)
        if print_recording_gaps(record, meta["steps"]):
            shutil.rmtree(workdir, ignore_errors=True)
            return 130 if interrupted else 1
        print(f"recorded to {record}")
    shutil.rmtree(workdir, ignore_errors=True)
    return 130 if interrupted else 0
