"""``blfanbg bench``: the hot paths, each against a ceiling measured in the same run.

The machine is small and shared, so no figure stands alone: every row carries
a ceiling and the ratio to it.

* Offline (no ROS): microseconds per step of each controller as the node
  calls it, the plant period, and the compiled closed loop for the paper arm
  (n = 2), a planar chain (n = 6), UR5 (n = 6) and Panda (n = 7).  The ceiling
  is the paper's sampling period, 100 us; ratio = period / time, > 1 keeps up
  with real time.  Beside each loop, its libm calls alone (``bench.libm_floor``: the
  sin/cos/tanh/atan/exp the step's equations make, counted with the compiler
  off and timed compiled on the same arguments): the loop's floor on this
  machine, and ratio = loop / floor.  For the URDF arms, our compiled M + RNEA + forward dynamics
  sit beside Pinocchio's crba + rnea + aba for the same arm and states (both
  called from Python; ratio = ours / Pinocchio).
* Compile: the kernel's cold compile (empty cache) and cached load in a fresh
  process, beside a bare ``import numba``.
* ROS lockstep: steps/s of blfanbg_sim + blfanbg_controller beside a raw rclpy
  ping-pong with the same message types (JointState one way,
  Float64MultiArray back), the same QoS (ros_runtime.LATEST_RELIABLE) and the
  same executor, two processes and one process; ratio = lockstep / ping-pong.
* Realtime: the simulator in realtime mode at 1 kHz (config/step_1khz.yaml) over DDS with wall-clock
  stamps, the controller on ``timing.time_source: stamps`` and best-effort /joint_states: deadline misses,
  late commands and the p50/p99/max loop latency (state out to its command back), from the simulator's
  own accounting (core/pacing.py).
* Recorder: messages/s of bag.BagWriter beside a raw ``mcap`` writer of the
  same bytes with the same compression and chunk size.
* ``blfanbg paper`` wall time beside the time its closed loops alone need
  (runs x steps x the closed-loop time per step measured above / jobs).

Timing: each measurement is repeated in interleaved rounds and the best round
is reported (the least disturbed by the other processes on the machine), with
the median beside it in the JSON.

ROS children get a private environment (localhost discovery, a ROS_DOMAIN_ID
of 201 + pid % 31, which the test fixture never uses, ROS_LOG_DIR in a temporary directory), run in their own
process group, are stopped with SIGINT then SIGKILL, and Fast DDS
shared-memory files they leave behind (not mapped or open by any process) are
removed.  This module is also the children's entry point
(``python -m blfanbg_ros.bench.bench ping|pong|pingpong|lockstep ...``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from blfanbg_ros.core.schema import shipped_config_dir
from blfanbg_ros.ros.shm import remove_stale_shm, shm_files

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIG = shipped_config_dir()
PERIOD_US = 100.0  # the paper's sampling period, 1e-4 s


@dataclass
class Row:
    section: str
    name: str
    value: Optional[float]      # the figure (None: not available)
    unit: str
    ceiling: Optional[float]
    ceiling_name: str
    ratio: Optional[float]      # see ratio_meaning
    ratio_meaning: str
    path: str = ""              # readable | fast | shipped | raw | ...
    executor: str = ""
    note: str = ""
    extra: Dict = field(default_factory=dict)


def _sig(x: float, digits: int = 4) -> float:
    """x rounded to ``digits`` significant digits."""
    return float(f"{x:.{digits}g}")


class Progress:
    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.t0 = time.monotonic()

    def __call__(self, text: str) -> None:
        if self.enabled:
            sys.stderr.write(f"\r\033[K[{time.monotonic() - self.t0:5.1f} s] {text}")
            sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()


# =========================================================================== offline

def scenario_2dof(name: str = "step"):
    from blfanbg_ros.core.simulation import load_scenario
    return load_scenario(os.path.join(CONFIG, f"{name}.yaml"))


def scenario_chain(n: int = 6):
    """An n-joint planar_chain from the schema defaults (simulation.planar_chain_scenario)."""
    from blfanbg_ros.core.simulation import planar_chain_scenario
    return planar_chain_scenario(n, os.path.join(CONFIG, "step.yaml"))


def scenario_urdf(config: str):
    """A URDF arm's shipped config, or None where its robot data is not installed."""
    from blfanbg_ros.core.schema import ParameterError
    from blfanbg_ros.core.simulation import load_scenario
    try:
        return load_scenario(os.path.join(CONFIG, config))
    except (ParameterError, ValueError, OSError):
        return None


def _best_us(fn, count: int, rounds: int) -> Tuple[float, float]:
    """(min, median) microseconds per call of fn() run count times, over interleaving-free rounds."""
    samples = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn(count)
        samples.append((time.perf_counter() - t0) / count * 1e6)
    return min(samples), statistics.median(samples)


def _controller_calls(sc, name: str):
    """ControllerRunner.compute as the controller node calls it, on states along the arm's own closed loop."""
    from blfanbg_ros.core.simulation import ClosedLoop, ControllerRunner
    loop = ClosedLoop(sc, name)
    record = loop.run(200)
    q, dq = record[0], record[1]
    runner = ControllerRunner(sc.controller, name)
    dt = sc.dt

    def fn(count):
        compute = runner.compute
        for k in range(count):
            j = k % 200
            compute(j * dt, q[j], dq[j])
    return fn


def _loop_calls(sc, name: str):
    from blfanbg_ros.core.simulation import ClosedLoop

    def fn(count):
        ClosedLoop(sc, name).run(count)
    return fn


def _dynamics_pair(sc, rounds: int, count: int):
    """Our compiled M + (C dq + G) + forward dynamics against Pinocchio's crba + rnea + aba, same arm and states,
    both called from Python once per state.  None for Pinocchio when it is not installed."""
    import numpy as np
    from blfanbg_ros.core import rigid_body as rb
    chain = sc.plant.drive.arm.chain
    n = chain.mass.shape[0]
    rng = np.random.default_rng(0)
    states = [(rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-5, 5, n)) for _ in range(64)]

    def ours(c):
        for k in range(c):
            q, dq, tau = states[k % 64]
            rb.mass_matrix(chain, q)
            rb.rnea(chain, q, dq, dq, 1.0)
            rb.forward_dynamics(chain, q, dq, tau)
    ours(10)
    mine = _best_us(ours, count, rounds)
    try:
        import pinocchio as pin
    except ImportError:
        return mine, None, "not available: pin (Pinocchio) is not installed"
    from blfanbg_ros.core.urdf import resolve_source
    model = pin.buildModelFromUrdf(resolve_source(sc.sim["arm.urdf"])[1])
    names = list(sc.joints)
    keep = {model.getJointId(nm) for nm in names}
    lock = [i for i in range(1, model.njoints) if i not in keep]
    if lock:
        model = pin.buildReducedModel(model, lock, pin.neutral(model))
    data = model.createData()

    def theirs(c):
        for k in range(c):
            q, dq, tau = states[k % 64]
            pin.crba(model, data, q)
            pin.rnea(model, data, q, dq, dq)
            pin.aba(model, data, q, dq, tau)
    theirs(10)
    return mine, _best_us(theirs, count, rounds), ""


def _libm_row(sc, spec, label: str, loop_best: float, quick: bool, rounds: int) -> Row:
    """The closed loop's libm calls alone (bench.libm_floor): counted over the scenario's first steps with the
    compiler off, then timed compiled on the same arguments.  The loop row above cannot beat it without other
    math, so it sits beside that row as a raw figure does beside its lockstep row."""
    from blfanbg_ros.bench import libm_floor as L
    name = f"libm calls of closed loop blf_anbg {label}"
    counted = (500 if quick else 2000) if sc.plant.drive.arm.kind == 0 else (50 if quick else 200)
    try:
        args, steps = L.counted_in_child(spec, "blf_anbg", counted)
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
        return Row("loop", name, None, "us/step", None, "", None, "", "raw", "", f"failed: {exc}", {})
    best, median = L.floor_us(args, steps, rounds=rounds)
    calls = L.per_step(args, steps)
    return Row("loop", name, _sig(best), "us/step", None, "the floor of the closed-loop row above", _sig(loop_best / best),
               "loop / its libm calls alone (1 = nothing but libm)", "raw", "",
               f"{sc.name}: " + ", ".join(f"{v:g} {k}" for k, v in calls.items() if v) + f" a step (first {steps} steps)",
               {"median_us": round(median, 4), "calls_per_step": calls, "counted_steps": steps})


def offline_rows(quick: bool, progress) -> List[Row]:
    from blfanbg_ros.core.controllers import CONTROLLERS

    rounds = 3 if quick else 7
    ctl_steps = 2000 if quick else 20000
    loop_steps = 5000 if quick else 100000
    rows: List[Row] = []

    def row(section, name, best_median, path, note=""):
        best, median = best_median
        rows.append(Row(section, name, _sig(best), "us/step", PERIOD_US, "paper sampling period",
                        _sig(PERIOD_US / best), "period / time (> 1 keeps up with real time)", path, "", note,
                        {"median_us": round(median, 3), "rounds": rounds}))

    progress("offline: loading the arms")
    # (label, scenario, the spec a child process builds the same scenario from: bench.libm_floor.scenario_of)
    arms = [("paper n=2", scenario_2dof("step"), ("config", os.path.join(CONFIG, "step.yaml"))),
            ("planar_chain n=6", scenario_chain(6), ("planar_chain", "6", os.path.join(CONFIG, "step.yaml")))]
    for label, config in (("ur5 n=6", "ur5_step.yaml"), ("panda n=7", "panda_periodic.yaml")):
        sc = scenario_urdf(config)
        if sc is not None:
            arms.append((label, sc, ("config", os.path.join(CONFIG, config))))
        else:
            rows.append(Row("loop", f"closed loop blf_anbg {label}", None, "us/step", PERIOD_US, "", None, "",
                            "kernel", "", f"not available: {config} could not be loaded (example-robot-data?)", {}))
    paper = arms[0][1]
    for name in CONTROLLERS:
        progress(f"offline: controller {name}")
        fn = _controller_calls(paper, name)
        fn(10)
        row("controller", f"{name} n=2", _best_us(fn, ctl_steps, rounds), "kernel",
            "ControllerRunner.compute (the node's call): sample + control step + diagnostics")
    for label, sc, spec in arms:
        progress(f"offline: closed loop {label}")
        fn = _loop_calls(sc, "blf_anbg")
        fn(10)
        steps = loop_steps if sc.plant.drive.arm.kind == 0 else max(1000, loop_steps // 5)
        loop_us = _best_us(fn, steps, rounds)
        row("loop", f"closed loop blf_anbg {label}", loop_us, "kernel",
            f"{sc.name}: compiled controller + RK4 plant + recording")
        progress(f"offline: libm calls of the closed loop {label}")
        rows.append(_libm_row(sc, spec, label, loop_us[0], quick, rounds))
        if sc.plant.drive.arm.kind == 1 and "urdf" == sc.sim["arm.model"]:
            progress(f"offline: dynamics vs Pinocchio {label}")
            mine, theirs, note = _dynamics_pair(sc, rounds, 2000 if quick else 20000)
            ratio = _sig(mine[0] / theirs[0]) if theirs else None
            rows.append(Row("plant", f"dynamics M + RNEA + FD {label}", _sig(mine[0]), "us/call",
                            _sig(theirs[0]) if theirs else None, "Pinocchio crba + rnea + aba", ratio,
                            "ours / Pinocchio (<= 3 is the target)", "kernel", "", note,
                            {"median_us": round(mine[1], 3), "pinocchio_median_us": round(theirs[1], 3) if theirs else None}))
    progress("offline: plant period")
    from blfanbg_ros.core.simulation import PlantRunner
    runner = PlantRunner(paper.sim, paper.plant)

    def period(count):
        adv = runner.advance
        for _ in range(count):
            adv([1.0, -1.0])
    period(10)
    row("plant", "plant period (saturate, RK4, f_ext) step", _best_us(period, ctl_steps, rounds), "kernel",
        "PlantRunner.advance (the sim node's call)")
    rows += compile_rows(quick)
    return rows


def compile_rows(quick: bool) -> List[Row]:
    """Cold compile (empty cache) and cached load of the kernel in a fresh process: what a node pays at start."""
    code = ("import time; t0 = time.perf_counter(); from blfanbg_ros.core.warmup import warm_up; warm_up(); "
            "print(time.perf_counter() - t0)")
    bare = subprocess.run([sys.executable, "-c", "import time; t0 = time.perf_counter(); import numba, numpy; "
                           "print(time.perf_counter() - t0)"], capture_output=True, text=True, timeout=120)
    try:
        floor = float(bare.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        floor = None
    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        kinds = (("cached load", dict(os.environ)),) if quick else (("cold compile", env), ("cached load", env))
        for what, e in kinds:
            p = subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True, timeout=900,
                               cwd=ROOT)
            try:
                seconds = float(p.stdout.strip().splitlines()[-1])
            except (ValueError, IndexError):
                out.append(Row("compile", f"kernel {what}", None, "s", None, "", None, "", "kernel", "",
                               f"not available: {p.stderr.strip()[-200:]}", {}))
                continue
            out.append(Row("compile", f"kernel {what}", _sig(seconds), "s", _sig(floor) if floor else None,
                           "import numba, numpy alone", _sig(seconds / floor) if floor else None,
                           "time / bare import", "kernel", "",
                           "import + warm_up() in a fresh process" + ("" if what == "cached load" or quick
                                                                      else " with an empty NUMBA_CACHE_DIR"), {}))
    return out


def domain_id() -> int:
    """81 + pid % 21: above the 1..80 that test/conftest.py hands out, and at most 101, above which Fast DDS's
    ports (7400 + 250 * id + ...) fall in Linux's ephemeral port range."""
    return 81 + os.getpid() % 21


def ros_env(log_dir: str) -> Dict[str, str]:
    env = dict(os.environ)
    env.update({
        "ROS_DOMAIN_ID": str(domain_id()),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_LOG_DIR": log_dir,
        "RMW_IMPLEMENTATION": env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
        "PYTHONUNBUFFERED": "1",
    })
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    return env


class Children:
    """Child processes in their own process groups; stop() sends SIGINT, then SIGKILL."""

    def __init__(self, env: Dict[str, str]) -> None:
        self.env = env
        self.procs: List[subprocess.Popen] = []

    def start(self, argv: Sequence[str]) -> subprocess.Popen:
        p = subprocess.Popen(list(argv), env=self.env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)
        self.procs.append(p)
        return p

    def stop(self, grace: float = 5.0) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
        for p in self.procs:
            for stream in (p.stdout, p.stderr):
                if stream:
                    stream.close()


def _communicate(p: subprocess.Popen, timeout: float):
    """(stdout, stderr, timed_out); on a timeout the child's group gets SIGINT and its output is still read."""
    try:
        out, err = p.communicate(timeout=timeout)
        return out, err, False
    except subprocess.TimeoutExpired:
        try:
            os.killpg(p.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        try:
            out, err = p.communicate(timeout=5.0)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            out, err = p.communicate()
        return out, err, True


def _last_json(text: Optional[str]) -> Optional[Dict]:
    for line in reversed((text or "").splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except ValueError:
                continue
    return None


EXECUTOR_LABEL = {"events": "rclpy.experimental.EventsExecutor", "single_threaded": "SingleThreadedExecutor"}


def ros_rows(quick: bool, progress, executors: Sequence[str]) -> List[Row]:
    try:
        import rclpy  # noqa: F401 - only to know it is there
    except ImportError as exc:
        return [Row("ros", "ROS lockstep", None, "steps/s", None, "", None, "", note=f"not available: {exc}")]
    rows: List[Row] = []
    have_nodes = all(os.path.exists(os.path.join(ROOT, "blfanbg_ros", "ros", f)) for f in ("sim_node.py", "controller_node.py"))
    count = 1500 if quick else 10000
    duration = 0.15 if quick else 1.0
    log_dir = tempfile.mkdtemp(prefix="blfanbg_bench_ros_")
    env = ros_env(log_dir)
    before = shm_files()
    params = os.path.join(CONFIG, "step.yaml")
    try:
        for ex in executors:
            label = EXECUTOR_LABEL[ex]
            ceilings = {}
            for where in ("two processes", "one process"):
                progress(f"ros: ping-pong, {where}, {ex}")
                rate, note = _pingpong(env, ex, count, where == "two processes")
                ceilings[where] = rate
                rows.append(Row("ros", f"raw ping-pong, {where}", rate, "round trips/s", None, "", None,
                                "the ceiling of the lockstep row below", "raw", label, note,
                                {"messages": count}))
                progress(f"ros: lockstep, {where}, {ex}")
                if have_nodes:
                    rate, note, extra = _lockstep(env, ex, duration, where == "two processes", params)
                else:
                    rate, note, extra = None, "not available: sim_node.py / controller_node.py not in this tree", {}
                ceiling = ceilings[where]
                rows.append(Row("ros", f"lockstep sim + controller, {where}", rate, "steps/s", ceiling,
                                f"raw ping-pong, {where}", round(rate / ceiling, 3) if rate and ceiling else None,
                                "lockstep / ping-pong", "nodes", label,
                                note or "config/step.yaml, blf_anbg, diagnostic topics on",
                                dict(extra, duration_s=duration)))
    finally:
        remove_stale_shm(before)
        shutil.rmtree(log_dir, ignore_errors=True)
    return rows


REALTIME_CONFIG = "step_1khz.yaml"  # the rate rule's 1 kHz set (drive.reading pinned in the file)


def realtime_rows(quick: bool, progress) -> List[Row]:
    """Realtime mode at 1 kHz over DDS, two processes: blfanbg_sim (timing.mode realtime, timing.stamps wall:
    wall-clock stamps ~1.8e9 s) and blfanbg_controller (timing.time_source stamps, joint_states.reliability
    best_effort), on config/step_1khz.yaml.  The simulator's own accounting (core/pacing.py DeadlineMonitor
    and LoopLatency, written to its series file) gives the deadline misses (steps run on a held torque, no
    fresh command since the step before), the late commands (lag > one timer period) and the loop latency
    (wall time from publishing a state to the arrival of the command that answers it).  timing.max_lag is 0, so
    a loaded machine is measured, not stopped."""
    try:
        import rclpy  # noqa: F401 - only to know it is there
    except ImportError as exc:
        return [Row("realtime", "realtime 1 kHz over DDS", None, "steps", None, "", None, "",
                    note=f"not available: {exc}")]
    duration = 1.0 if quick else 10.0
    params = os.path.join(CONFIG, REALTIME_CONFIG)
    log_dir = tempfile.mkdtemp(prefix="blfanbg_bench_rt_")
    env = ros_env(log_dir)
    before = shm_files()
    progress(f"realtime: 1 kHz sim + controller over DDS, {duration:g} s")
    try:
        meta, note = _realtime(env, params, duration, os.path.join(log_dir, "sim.npz"))
    finally:
        remove_stale_shm(before)
        shutil.rmtree(log_dir, ignore_errors=True)
    names = ("deadline misses", "late commands", "loop latency p50", "loop latency p99", "loop latency max")
    if meta is None:
        return [Row("realtime", f"{n}, 1 kHz over DDS", None, "", None, "", None, "", note=note) for n in names]
    d, lat, steps = meta["deadlines"], meta["latency"], meta["steps"]
    period_us = 1e6 * meta["dt"]
    common = (f"config/{REALTIME_CONFIG}, timing.stamps {meta['stamps']}, time_source stamps, best effort, "
              f"{steps} steps")
    extra = {"steps": steps, "duration_s": duration, "commands": d["commands"],
             "lag_p50_s": round(d["lag_p50_s"], 6), "lag_p99_s": round(d["lag_p99_s"], 6),
             "lag_max_s": round(d["lag_max_s"], 6), "answers_timed": lat["latency_answers"],
             "answers_unmatched": lat["latency_unmatched"]}
    rows = [Row("realtime", "deadline misses, 1 kHz over DDS", d["missed_command_steps"], "steps", steps, "steps run",
                round(d["missed_command_steps"] / steps, 4) if steps else None, "misses / steps", "nodes", "",
                common, extra),
            Row("realtime", "late commands, 1 kHz over DDS", d["late_commands"], "commands", d["commands"],
                "commands", round(d["late_commands"] / d["commands"], 4) if d["commands"] else None,
                "late / commands (lag > one timer period)", "nodes", "", common, extra)]
    for which in ("p50", "p99", "max"):
        # no answer timed (a loaded machine can keep the controller's first answer past a short run): no figure
        us = lat[f"latency_{which}_us"] if lat["latency_answers"] else None
        rows.append(Row("realtime", f"loop latency {which}, 1 kHz over DDS", us, "us", period_us, "the period",
                        round(period_us / us, 3) if us else None, "period / latency (> 1: answered within it)",
                        "nodes", "", common if us is not None else
                        f"not available: no command answered during the run ({d['commands']} commands); " + common,
                        extra))
    return rows


def _realtime(env, params: str, duration: float, series: str):
    """(the simulator's series meta, "") or (None, why)."""
    py = sys.executable
    kids = Children(env)
    timeout = 60.0 + 2.0 * duration
    try:
        kids.start([py, "-m", "blfanbg_ros.ros.controller_node", "--ros-args", "--params-file", params,
                    "-p", "timing.time_source:=stamps", "-p", "joint_states.reliability:=best_effort"])
        sim = kids.start([py, "-m", "blfanbg_ros.ros.sim_node", "--ros-args", "--params-file", params,
                          "-p", "timing.mode:=realtime", "-p", "timing.stamps:=wall", "-p", f"timing.duration:={duration}",
                          "-p", "timing.max_lag:=0.0", "-p", "timing.progress_period:=0.0",
                          "-p", f"output.series:={series}"])
        out, err, timed_out = _communicate(sim, timeout)
        if sim.returncode != 0 or not os.path.exists(series):
            why = f"timed out after {timeout:.0f} s" if timed_out else f"failed (status {sim.returncode})"
            return None, f"not available: {why}: " + _tail((err or "") + (out or "") or "no output")
        import numpy as np
        with np.load(series) as f:
            return json.loads(str(f["meta"])), ""
    finally:
        kids.stop()


def _retrying(measure, attempts: int = 2):
    """Run ``measure() -> (value, note, extra)`` up to ``attempts`` times; say so when a retry was needed."""
    notes = []
    for attempt in range(attempts):
        value, note, extra = measure()
        if value is not None:
            if notes:
                note = (note + "; " if note else "") + f"attempt {attempt + 1}: earlier: " + " | ".join(notes)
            return value, note, extra
        notes.append(note)
    return None, "not available: " + " | ".join(notes), {}


def _pingpong(env, executor: str, count: int, two_processes: bool):
    def measure():
        py = sys.executable
        kids = Children(env)
        try:
            timeout = 30.0 + count / 200.0
            if two_processes:
                kids.start([py, "-m", "blfanbg_ros.bench.bench", "pong", "--executor", executor])
                ping = kids.start([py, "-m", "blfanbg_ros.bench.bench", "ping", "--executor", executor, "--count", str(count)])
            else:
                ping = kids.start([py, "-m", "blfanbg_ros.bench.bench", "pingpong", "--executor", executor,
                                   "--count", str(count)])
            out, err, timed_out = _communicate(ping, timeout)
            result = _last_json(out)
            if not result or "rate" not in result:
                why = f"timed out after {timeout:.0f} s" if timed_out else "failed"
                return None, f"{why}: " + _tail((result or {}).get("error", "") or err or out or "no output"), {}
            note = f"{result['resent']} message(s) re-sent after a 0.5 s stall" if result.get("resent") else ""
            return round(result["rate"], 1), note, {"resent": result.get("resent", 0)}
        finally:
            kids.stop()
    value, note, extra = _retrying(measure)
    return value, note


def _lockstep(env, executor: str, duration: float, two_processes: bool, params: str):
    timeout = 30.0 + (duration / 1e-4) * 2e-3  # start-up plus 2 ms per step (0.3-1 ms is what runs take)

    def measure():
        py = sys.executable
        kids = Children(env)
        try:
            if two_processes:
                kids.start([py, "-m", "blfanbg_ros.ros.controller_node", "--ros-args", "--params-file", params,
                            "-p", f"executor:={executor}"])
                sim = kids.start([py, "-m", "blfanbg_ros.ros.sim_node", "--ros-args", "--params-file", params,
                                  "-p", f"executor:={executor}", "-p", f"timing.duration:={duration}",
                                  "-p", "timing.progress_period:=0.0"])
                out, err, timed_out = _communicate(sim, timeout)
                text = (out or "") + (err or "")
                m = re.search(r"finished: (\d+) steps, .*? in ([0-9.]+) s wall \(([0-9.]+) steps/s\)", text)
                if not m:
                    why = f"timed out after {timeout:.0f} s" if timed_out else "failed"
                    return None, f"{why}: " + _tail(text or "no output"), {}
                return float(m.group(3)), "", {"steps": int(m.group(1)), "wall_s": float(m.group(2))}
            p = kids.start([py, "-m", "blfanbg_ros.bench.bench", "lockstep", "--executor", executor, "--duration",
                            str(duration), "--params", params, "--timeout", str(timeout - 10.0)])
            out, err, timed_out = _communicate(p, timeout)
            result = _last_json(out)
            if not result or not result.get("rate") or not result.get("finished"):
                why = f"timed out after {timeout:.0f} s" if timed_out or (result and not result.get("finished")) \
                    else "failed"
                return None, f"{why}: " + _tail(json.dumps(result) if result else (err or out or "no output")), {}
            return round(result["rate"], 1), "", {"steps": result.get("steps"), "wall_s": result.get("wall_s")}
        finally:
            kids.stop()
    return _retrying(measure)


def _tail(text: str, n: int = 160) -> str:
    text = " ".join(text.strip().split())
    return text[-n:]


# --------------------------------------------------------------------------- ROS children

def _qos():
    try:
        from blfanbg_ros.ros.runtime import LATEST_RELIABLE
        return LATEST_RELIABLE
    except ImportError:  # the nodes' profile, if ros_runtime is not there
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)


def _shutdown_executor(executor) -> None:
    try:
        from blfanbg_ros.ros.runtime import shutdown_executor
    except ImportError:
        return
    shutdown_executor(executor)


def _executor(kind: str):
    try:
        from blfanbg_ros.ros.runtime import make_executor
        return make_executor(kind)
    except ImportError:
        from rclpy.executors import SingleThreadedExecutor
        if kind == "events":
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        return SingleThreadedExecutor()


STATE_TOPIC = "/blfanbg_bench/joint_states"
COMMAND_TOPIC = "/blfanbg_bench/commands"
WARMUP = 100


def _ping_node(count: int):
    """Publishes a JointState, waits for the Float64MultiArray reply, repeats; times the round trips.

    The reply carries the message's index, so a reply to a re-sent message is counted once.  With
    reliable, volatile QoS a message published before the other side's reader has matched this
    writer is lost, and a ping-pong (like lockstep) would then wait forever: after a 0.5 s stall the
    current message is sent again and the re-send is counted and reported.
    """
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    node = Node("blfanbg_bench_ping")
    pub = node.create_publisher(JointState, STATE_TOPIC, _qos())
    msg = JointState()
    msg.name = ["joint1", "joint2"]
    state = {"k": 0, "t0": None, "t1": None, "started": False, "sent_at": 0.0, "resent": 0}

    def send():
        k = state["k"]
        msg.header.stamp.sec = k // 10000
        msg.header.stamp.nanosec = (k % 10000) * 100000
        msg.position = [float(k), 0.0]
        msg.velocity = [0.0, 0.0]
        msg.effort = [0.0, 0.0]
        state["sent_at"] = time.monotonic()
        pub.publish(msg)

    def on_reply(reply):
        if int(reply.data[0]) != state["k"]:
            return  # the answer to an earlier copy
        state["k"] += 1
        k = state["k"]
        if k == WARMUP:
            state["t0"] = time.perf_counter()
        if k == WARMUP + count:
            state["t1"] = time.perf_counter()
            return
        send()

    sub = node.create_subscription(Float64MultiArray, COMMAND_TOPIC, on_reply, _qos())

    def idle():
        if not state["started"]:
            if pub.get_subscription_count() >= 1 and sub.get_publisher_count() >= 1:
                state["started"] = True
                time.sleep(0.2)  # let the other side's matching settle
                send()
        elif state["t1"] is None and time.monotonic() - state["sent_at"] > 0.5:
            state["resent"] += 1
            send()
    return node, state, idle


def _pong_node():
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    node = Node("blfanbg_bench_pong")
    pub = node.create_publisher(Float64MultiArray, COMMAND_TOPIC, _qos())
    reply = Float64MultiArray()
    dim = MultiArrayDimension(label="", size=2, stride=2)  # labelled like the controller's commands: same bytes
    reply.layout.dim = [dim]

    def on_state(msg):
        reply.data = [msg.position[0], msg.position[1]]
        dim.label = f"step:{int(msg.position[0])}"
        pub.publish(reply)

    node.create_subscription(JointState, STATE_TOPIC, on_state, _qos())
    return node


def _spin_until(executor, done: Callable[[], bool], timeout: float, idle: Callable[[], None] = lambda: None) -> None:
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
        idle()


def child_main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m blfanbg_ros.bench.bench")
    ap.add_argument("role", choices=["ping", "pong", "pingpong", "lockstep"])
    ap.add_argument("--executor", default="events", choices=sorted(EXECUTOR_LABEL))
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--duration", type=float, default=0.2)
    ap.add_argument("--params", default=os.path.join(CONFIG, "step.yaml"))
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds before giving up")
    a = ap.parse_args(argv)
    import rclpy
    if a.role == "lockstep":
        return _lockstep_child(a)
    rclpy.init()
    executor = _executor(a.executor)
    nodes = []
    try:
        if a.role in ("ping", "pingpong"):
            ping, pstate, idle = _ping_node(a.count)
            nodes.append(ping)
            executor.add_node(ping)
        if a.role in ("pong", "pingpong"):
            pong = _pong_node()
            nodes.append(pong)
            executor.add_node(pong)
        if a.role == "pong":
            _spin_until(executor, lambda: False, a.timeout)  # until the parent's SIGINT
            return 0
        _spin_until(executor, lambda: pstate["t1"] is not None, a.timeout, idle)
        if pstate["t1"] is None:
            print(json.dumps({"error": f"timeout after {pstate['k']} round trips, {pstate['resent']} re-sent"}))
            return 1
        print(json.dumps({"rate": a.count / (pstate["t1"] - pstate["t0"]), "count": a.count,
                          "resent": pstate["resent"]}))
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        for n in nodes:
            try:
                executor.remove_node(n)
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
        _shutdown_executor(executor)
        executor = None
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()


def _lockstep_child(a) -> int:
    """blfanbg_sim and blfanbg_controller in this one process, on one executor."""
    import rclpy
    from rclpy.parameter import Parameter
    from blfanbg_ros.ros.controller_node import ControllerNode
    from blfanbg_ros.ros.sim_node import SimNode
    rclpy.init(args=["--ros-args", "--params-file", a.params])
    executor = _executor(a.executor)
    sim = ctl = None
    try:
        ctl = ControllerNode(parameter_overrides=[Parameter("executor", value=a.executor)])
        sim = SimNode(parameter_overrides=[Parameter("executor", value=a.executor),
                                           Parameter("timing.duration", value=float(a.duration)),
                                           Parameter("timing.progress_period", value=0.0)])
        executor.add_node(ctl)
        executor.add_node(sim)
        context = sim.context
        deadline = time.monotonic() + 120.0
        from rclpy.executors import ExternalShutdownException
        while context.ok() and not sim.finished and time.monotonic() < deadline:
            try:
                executor.spin_once(timeout_sec=0.05)
            except ExternalShutdownException:  # SimNode.finish shuts the context down
                break
        s = sim.status()
        print(json.dumps({"rate": float(s["steps_per_second"]), "steps": int(s["step"]),
                          "wall_s": float(s["wall_time_s"]), "finished": sim.finished}))
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        for node in (sim, ctl):
            if node is not None:
                try:
                    executor.remove_node(node)
                except Exception:  # noqa: BLE001
                    pass
                try:
                    node.close()
                except Exception:  # noqa: BLE001
                    pass
        _shutdown_executor(executor)
        executor = None
        for node in (sim, ctl):
            if node is not None:
                node.destroy_node()
        rclpy.try_shutdown()


# =========================================================================== recorder

def recorder_rows(quick: bool, progress) -> List[Row]:
    try:
        from blfanbg_ros.bag import BagWriter, encode_joint_state
    except ImportError as exc:
        return [Row("recorder", "BagWriter", None, "messages/s", None, "", None, "", note=f"not available: {exc}")]
    from mcap.writer import CompressionType, Writer
    from blfanbg_ros.core import topics as T
    from blfanbg_ros.bag import DEFAULT_CHUNK_SIZE, message_definition
    count = 20000 if quick else 100000
    rounds = 3 if quick else 5
    msgs = [encode_joint_state(k * 100000, ["joint1", "joint2"], [1e-4 * k, 0.5], [0.1, -0.1], [1.0, 2.0])
            for k in range(count)]
    definition = message_definition("sensor_msgs/msg/JointState").encode()
    rows = []
    tmp = tempfile.mkdtemp(prefix="blfanbg_bench_bag_")
    try:
        for compression, ctype in (("zstd", CompressionType.ZSTD), ("none", CompressionType.NONE)):
            bag_t, raw_t = [], []
            for r in range(rounds):
                progress(f"recorder: {compression}, round {r + 1}/{rounds}")
                d = os.path.join(tmp, f"bag_{compression}_{r}")
                t0 = time.perf_counter()
                w = BagWriter(d, compression=compression, chunk_size=DEFAULT_CHUNK_SIZE)
                ch = w.add_topic(T.JOINT_STATES, "sensor_msgs/msg/JointState")
                write = w.write
                for k, data in enumerate(msgs):
                    write(ch, data, k * 100000)
                w.close()
                bag_t.append(time.perf_counter() - t0)
                shutil.rmtree(d, ignore_errors=True)
                path = os.path.join(tmp, f"raw_{compression}_{r}.mcap")
                t0 = time.perf_counter()
                with open(path, "wb") as f:
                    mw = Writer(f, chunk_size=DEFAULT_CHUNK_SIZE, compression=ctype)
                    mw.start(profile="ros2", library="bench")
                    sid = mw.register_schema("sensor_msgs/msg/JointState", "ros2msg", definition)
                    cid = mw.register_channel(T.JOINT_STATES, "cdr", sid)
                    add = mw.add_message
                    for k, data in enumerate(msgs):
                        add(cid, k * 100000, data, k * 100000, k)
                    mw.finish()
                raw_t.append(time.perf_counter() - t0)
                os.unlink(path)
            raw_rate, bag_rate = count / min(raw_t), count / min(bag_t)
            rows.append(Row("recorder", f"raw mcap.Writer, {compression}", round(raw_rate), "messages/s", None, "",
                            None, "the ceiling of the BagWriter row below", "raw", "",
                            f"{count} JointState messages ({len(msgs[0])} B)",
                            {"median_messages_per_s": round(count / statistics.median(raw_t))}))
            rows.append(Row("recorder", f"bag.BagWriter, {compression}", round(bag_rate), "messages/s", round(raw_rate),
                            f"raw mcap.Writer, {compression}", round(bag_rate / raw_rate, 3), "BagWriter / raw",
                            "BagWriter", "", "same bytes, chunk size and compression; metadata.yaml included",
                            {"median_messages_per_s": round(count / statistics.median(bag_t))}))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return rows


# =========================================================================== paper

PAPER_RUNS_ONLY = ("--sensitivity", "off", "--noise", "off", "--montecarlo-draws", "0")


def _paper_wall(duration: float, jobs: int, extra: Sequence[str]):
    """(wall s, completed process) of one ``blfanbg paper`` into a temporary directory."""
    out = tempfile.mkdtemp(prefix="blfanbg_bench_paper_")
    try:
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "blfanbg_ros.cli.main", "paper", "--out", out, "--duration",
                            str(duration), "--jobs", str(jobs), *extra], cwd=ROOT, capture_output=True, text=True,
                           timeout=1800)
        return time.perf_counter() - t0, p
    finally:
        shutil.rmtree(out, ignore_errors=True)


def _failed_paper_row(name: str, p: subprocess.CompletedProcess) -> Row:
    return Row("paper", name, None, "s", None, "", None, "", note="failed: " + _tail(p.stderr or p.stdout))


def paper_rows(quick: bool, progress, loop_us: Optional[float]) -> List[Row]:
    """``blfanbg paper``'s 24 runs alone (issue 9's target, beside the closed loops' own time), and, without
    --quick, the whole default report with its sensitivity, noise and Monte Carlo sections (issue 11's)."""
    from blfanbg_ros.paper.report import all_specs
    duration = 0.3 if quick else 10.0
    jobs = os.cpu_count() or 1
    specs = all_specs()
    rows: List[Row] = []
    progress(f"paper: --duration {duration:g} --jobs {jobs} " + " ".join(PAPER_RUNS_ONLY))
    wall, p = _paper_wall(duration, jobs, PAPER_RUNS_ONLY)
    name = f"blfanbg paper --duration {duration:g} " + " ".join(PAPER_RUNS_ONLY)
    if p.returncode != 0:
        rows.append(_failed_paper_row(name, p))
    else:
        steps = int(round(duration / 1e-4))
        ceiling = len(specs) * steps * loop_us * 1e-6 / jobs if loop_us else None
        rows.append(Row("paper", name, round(wall, 2), "s wall", round(ceiling, 2) if ceiling else None,
                        "closed loops alone: runs x steps x compiled closed-loop time / jobs",
                        round(ceiling / wall, 3) if ceiling else None,
                        "ceiling / wall (1 = nothing but the closed loops)", "kernel", "",
                        ("--quick: 0.3 s per run instead of the paper's 10 s; " if quick else "")
                        + f"{len(specs)} runs, {jobs} jobs, includes process start, metrics and figures; "
                        "target <= 10 s at 10 s per run",
                        {"runs": len(specs), "steps_per_run": steps, "jobs": jobs}))
    if quick:
        return rows
    progress(f"paper: --duration {duration:g} --jobs {jobs}, every section")
    wall, p = _paper_wall(duration, jobs, ())
    name = f"blfanbg paper --duration {duration:g} (defaults: sensitivity, noise, Monte Carlo)"
    if p.returncode != 0:
        rows.append(_failed_paper_row(name, p))
    else:
        rows.append(Row("paper", name, round(wall, 2), "s wall", None, "", None, "", "kernel", "",
                        f"{jobs} jobs; target <= 60 s", {"jobs": jobs}))
    return rows


# =========================================================================== report

def run_bench(quick: bool, sections: Sequence[str], executors: Sequence[str], progress: Progress) -> Dict:
    t0 = time.perf_counter()
    rows: List[Row] = []
    if "offline" in sections:
        rows += offline_rows(quick, progress)
    if "ros" in sections:
        rows += ros_rows(quick, progress, executors)
    if "realtime" in sections:
        rows += realtime_rows(quick, progress)
    if "recorder" in sections:
        rows += recorder_rows(quick, progress)
    if "paper" in sections:
        loop = next((r.value for r in rows if r.section == "loop" and r.name == "closed loop blf_anbg paper n=2"
                     and r.value), None)
        if loop is None:
            fn = _loop_calls(scenario_2dof("step"), "blf_anbg")
            fn(10)
            loop = _best_us(fn, 20000, 3)[0]
        rows += paper_rows(quick, progress, loop)
    progress.done()
    import platform
    return {
        "quick": quick,
        "wall_s": round(time.perf_counter() - t0, 2),
        "python": platform.python_version(),
        "machine": {"cpus": os.cpu_count(), "load_average": list(os.getloadavg())},
        "period_us": PERIOD_US,
        "rows": [asdict(r) for r in rows],
    }


def format_table(report: Dict) -> str:
    lines = []
    section = None
    for r in report["rows"]:
        if r["section"] != section:
            section = r["section"]
            lines.append("")
            lines.append(f"== {section}")
            lines.append(f"{'what':52} {'path':9} {'value':>12} {'unit':14} {'ceiling':>10} {'ratio':>8}  note")
        value = "n/a" if r["value"] is None else f"{r['value']:.3f}".rstrip("0").rstrip(".") if isinstance(
            r["value"], float) and r["value"] < 1000 else f"{r['value']:.0f}"
        ceiling = "" if r["ceiling"] is None else f"{r['ceiling']:g}"
        ratio = "" if r["ratio"] is None else f"{r['ratio']:g}"
        note = r["note"]
        if r.get("executor"):
            note = f"[{r['executor']}] " + note
        x = r.get("extra", {}).get("x_interface_floor")
        if x is not None:
            note = f"{x:g}x floor" + (f"; {note}" if note else "")
        lines.append(f"{r['name'][:52]:52} {r['path'][:9]:9} {value:>12} {r['unit'][:14]:14} {ceiling:>10} "
                     f"{ratio:>8}  {note}")
    lines.append("")
    lines.append(f"ratios: offline = 100 us period / time (> 1 keeps up with real time), libm = loop / its libm calls; "
                 f"ros = lockstep / raw "
                 f"ping-pong; realtime = misses / steps, late / commands, 1 ms period / latency; recorder = BagWriter / raw mcap; paper = closed-loop time / wall.  "
                 f"{'--quick. ' if report['quick'] else ''}bench took {report['wall_s']:.1f} s, load average "
                 f"{report['machine']['load_average'][0]:.2f} on {report['machine']['cpus']} cpus.")
    return "\n".join(lines).lstrip("\n")


if __name__ == "__main__":
    sys.exit(child_main())
