"""``blfanbg bench``: the hot paths, each against a ceiling measured in the same run.

The machine is small and shared, so no figure stands alone: every row carries
a ceiling and the ratio to it.

* Offline (no ROS): microseconds per step of the controller, the plant RK4
  step, the plant period and the whole closed loop, readable path and fast path
  (fastpath_control.py) side by side.  The ceiling is the paper's sampling
  period, 100 us; ratio = period / time, > 1 keeps up with real time.  Each row
  also gives the time as a multiple of ``interface floor``: a step() that only
  unpacks its inputs and builds the ControlOutput and Diagnostics, measured in
  the same run, the least any controller behind this interface can cost here.
* ROS lockstep: steps/s of blfanbg_sim + blfanbg_controller beside a raw rclpy
  ping-pong with the same message types (JointState one way,
  Float64MultiArray back), the same QoS (ros_runtime.LATEST_RELIABLE) and the
  same executor, two processes and one process; ratio = lockstep / ping-pong.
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
import glob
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
from typing import Callable, Dict, List, Optional, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIG = os.path.join(ROOT, "config")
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


def record_inputs(sc, name: str, steps: int):
    """(t, q, dq, ref, bounds) and (t, x, tau_sat) along the readable closed loop of controller ``name``."""
    from blfanbg_ros.core.controllers import make_controller
    from blfanbg_ros.core.integrator import rk4_step
    ctl = make_controller(sc.controller, name)
    x = list(sc.sim["initial.position"]) + list(sc.sim["initial.velocity"])
    n, dt = len(sc.sim["joints"]), sc.dt
    inputs, plant_inputs = [], []
    for k in range(steps):
        t = k * dt
        ref, bnd = sc.reference.sample(t), sc.bounds.sample(t)
        out = ctl.step(t, x[:n], x[n:], ref, bnd)
        inputs.append((t, x[:n], x[n:], ref, bnd))
        tau_s = sc.plant.drive.saturate(out.tau_sat)
        plant_inputs.append((t, list(x), tau_s))
        x, _ = rk4_step(sc.plant.dynamics, t, x, tau_s, dt)
    return inputs, plant_inputs


def interface_floor(n: int):
    """The least a step() behind the Controller interface does: unpack, build ControlOutput + Diagnostics."""
    from blfanbg_ros.core.controllers import ControlOutput, Diagnostics

    def step(t, q, dq, ref, bounds):
        qq, dd = list(q), list(dq)
        x = ref.x_d
        return ControlOutput(list(qq), Diagnostics(list(dd), list(x), list(x), list(x), list(x), list(x),
                                                   list(x), list(x), list(x), list(x), False))
    return step


class Timer:
    """Interleaved rounds: ``add(key, make_round)``; make_round() returns (fn, count), fn() runs count steps."""

    def __init__(self, rounds: int) -> None:
        self.rounds = rounds
        self.items: List = []

    def add(self, key, make_round: Callable) -> None:
        self.items.append((key, make_round))

    def run(self, progress: Callable[[str], None] = lambda s: None) -> Dict:
        samples: Dict = {key: [] for key, _ in self.items}
        for r in range(self.rounds):
            for key, make_round in self.items:
                progress(f"offline: round {r + 1}/{self.rounds}, {key}")
                fn, count = make_round()
                t0 = time.perf_counter()
                fn()
                samples[key].append((time.perf_counter() - t0) / count * 1e6)
        return {key: (min(v), statistics.median(v)) for key, v in samples.items()}


def _controller_round(factory, inputs):
    def make():
        ctl = factory()
        step = ctl.step

        def fn():
            for t, q, dq, ref, bnd in inputs:
                step(t, q, dq, ref, bnd)
        return fn, len(inputs)
    return make


def _rk4_round(rk4, plant_inputs, dt):
    def make():
        def fn():
            for t, x, u in plant_inputs:
                rk4(t, x, u, dt)
        return fn, len(plant_inputs)
    return make


def _advance_round(advance, plant_inputs, dt):
    def make():
        def fn():
            for t, x, u in plant_inputs:
                advance(t, x, u, dt)
        return fn, len(plant_inputs)
    return make


def _loop_round(make_step, steps):
    def make():
        step = make_step()

        def fn():
            for _ in range(steps):
                step()
        return fn, steps
    return make


def _simulate_round(sc, name, steps):
    from blfanbg_ros.core.simulation import simulate

    def make():
        return (lambda: simulate(sc, name, duration=steps * sc.dt)), steps
    return make


def readable_loop(sc, name):
    """ClosedLoop.step's arithmetic on the readable path only: readable controller and samplers, Plant.dynamics."""
    from blfanbg_ros.core.controllers import make_controller
    from blfanbg_ros.core.integrator import rk4_step
    from blfanbg_ros.core.plant import lumped_disturbance
    ctl = make_controller(sc.controller, name)
    plant, ref_s, bnd_s, dt = sc.plant, sc.reference.sample, sc.bounds.sample, sc.dt
    n = plant.n
    state = {"k": 0, "x": list(sc.sim["initial.position"]) + list(sc.sim["initial.velocity"])}

    def step():
        k, x = state["k"], state["x"]
        t = k * dt
        q, dq = x[:n], x[n:]
        ref, bnd = ref_s(t), bnd_s(t)
        out = ctl.step(t, q, dq, ref, bnd)
        tau_s = plant.drive.saturate(out.tau_sat)
        x_next, k1 = rk4_step(plant.dynamics, t, x, tau_s, dt)
        f_ext = plant.external_disturbance(t, q, dq, k1[n:])
        state["x"], state["k"] = x_next, k + 1
        return t, q, dq, ref, bnd, out, tau_s, lumped_disturbance(f_ext, out.diag.tau, tau_s)
    return step


def shipped_loop(sc, name):
    """simulation.ClosedLoop as simulation.py builds it (whatever it wires in)."""
    from blfanbg_ros.core.simulation import ClosedLoop

    def make():
        return ClosedLoop(sc, controller_name=name).step
    return make


def fast_loop(sc, name):
    """ClosedLoop.step with the fastpath_control pieces: sampler, fused controller, fused plant period."""
    from blfanbg_ros.core.fastpath_control import fast_plant_advance, make_fast_controller, make_fast_sampler
    from blfanbg_ros.core.plant import lumped_disturbance
    ctl = make_fast_controller(sc.controller, name)
    advance = fast_plant_advance(sc.plant)
    if ctl is None or advance is None:
        return None
    sample = make_fast_sampler(sc.reference, sc.bounds)
    cstep, dt = ctl.step, sc.dt
    state = {"k": 0, "x": list(sc.sim["initial.position"]) + list(sc.sim["initial.velocity"])}

    def step():
        k, x = state["k"], state["x"]
        t = k * dt
        q, dq = x[:2], x[2:]
        ref, bnd = sample(t)
        out = cstep(t, q, dq, ref, bnd)
        x_next, tau_s, f_ext = advance(t, x, out.tau_sat, dt)
        state["x"], state["k"] = x_next, k + 1
        return t, q, dq, ref, bnd, out, tau_s, lumped_disturbance(f_ext, out.diag.tau, tau_s)
    return step


def offline_rows(quick: bool, progress) -> List[Row]:
    from blfanbg_ros.core.controllers import CONTROLLERS, make_controller
    from blfanbg_ros.core.fastpath import dynamics_function
    from blfanbg_ros.core.fastpath_control import fast_plant_advance, fast_rk4_two_link, make_fast_controller
    from blfanbg_ros.core.integrator import rk4_step
    from blfanbg_ros.core.simulation import PlantRunner

    rounds = 4 if quick else 9
    steps2 = 800 if quick else 4000    # 2-DOF steps per round
    steps6 = 100 if quick else 600     # 6-joint steps per round
    timer = Timer(rounds)
    meta: Dict = {}

    progress("offline: recording inputs")
    sc2 = {"step": scenario_2dof("step"), "periodic_table5": scenario_2dof("periodic_table5")}
    sc6 = scenario_chain(6)
    names = list(CONTROLLERS)
    for n_joints, sc, steps in ((2, sc2["step"], steps2), (6, sc6, steps6)):
        timer.add(("floor", n_joints, "", ""), _controller_round(lambda n=n_joints: _Floor(n),
                                                                 record_inputs(sc, "pd_gravity", steps)[0]))
        for name in names:
            inputs, _ = record_inputs(sc, name, steps)
            timer.add(("controller", n_joints, name, "readable"),
                      _controller_round(lambda sc=sc, name=name: make_controller(sc.controller, name), inputs))
            if make_fast_controller(sc.controller, name) is not None:
                timer.add(("controller", n_joints, name, "fast"),
                          _controller_round(lambda sc=sc, name=name: make_fast_controller(sc.controller, name),
                                            inputs))
    # plant
    for label, sc, steps in (("step", sc2["step"], steps2), ("periodic_table5", sc2["periodic_table5"], steps2),
                             ("planar_chain6", sc6, steps6)):
        _, plant_inputs = record_inputs(sc, "blf_anbg", steps)
        dt = sc.dt
        timer.add(("rk4", label, "readable"), _rk4_round(lambda t, x, u, h, p=sc.plant: rk4_step(p.dynamics, t, x, u, h),
                                                         plant_inputs, dt))
        f = dynamics_function(sc.plant, True)
        if f != sc.plant.dynamics:
            timer.add(("rk4", label, "shipped"), _rk4_round(lambda t, x, u, h, f=f: rk4_step(f, t, x, u, h),
                                                            plant_inputs, dt))
        fused = fast_rk4_two_link(sc.plant)
        if fused is not None:
            timer.add(("rk4", label, "fast"), _rk4_round(fused, plant_inputs, dt))
        runner = PlantRunner(sc.sim, sc.plant)

        def shipped_advance(t, x, u, h, runner=runner):
            runner.x = x
            return runner.advance(u)
        timer.add(("period", label, "shipped"), _advance_round(shipped_advance, plant_inputs, dt))
        adv = fast_plant_advance(sc.plant)
        if adv is not None:
            timer.add(("period", label, "fast"), _advance_round(adv, plant_inputs, dt))
    # closed loop
    for label, sc, steps in (("step", sc2["step"], steps2), ("periodic_table5", sc2["periodic_table5"], steps2),
                             ("planar_chain6", sc6, steps6)):
        timer.add(("loop", label, "readable"), _loop_round(lambda sc=sc: readable_loop(sc, "blf_anbg"), steps))
        timer.add(("loop", label, "shipped"), _loop_round(shipped_loop(sc, "blf_anbg"), steps))
        if fast_loop(sc, "blf_anbg") is not None:
            timer.add(("loop", label, "fast"), _loop_round(lambda sc=sc: fast_loop(sc, "blf_anbg"), steps))
        timer.add(("simulate", label, "shipped"), _simulate_round(sc, "blf_anbg", steps))

    res = timer.run(progress)
    rows: List[Row] = []
    floors = {n: res[("floor", n, "", "")][0] for n in (2, 6)}

    def row(section, name, key, path, n_joints, note=""):
        best, median = res[key]
        floor = floors[n_joints]
        rows.append(Row(section, name, _sig(best), "us/step", PERIOD_US, "paper sampling period",
                        _sig(PERIOD_US / best), "period / time (> 1 keeps up with real time)", path, "", note,
                        {"median_us": round(median, 3), "x_interface_floor": round(best / floor, 2),
                         "rounds": rounds}))

    for n_joints in (2, 6):
        best, median = res[("floor", n_joints, "", "")]
        rows.append(Row("controller", f"interface floor n={n_joints}", _sig(best), "us/step", PERIOD_US,
                        "paper sampling period", _sig(PERIOD_US / best), "period / time", "floor", "",
                        "a step() that only builds ControlOutput + Diagnostics", {"median_us": round(median, 3)}))
        for name in names:
            for path in ("readable", "fast"):
                key = ("controller", n_joints, name, path)
                if key in res:
                    row("controller", f"{name} n={n_joints}", key, path, n_joints,
                        "config/step.yaml" if n_joints == 2 else "planar_chain, schema defaults")
    for section, what in (("rk4", "plant RK4 step"), ("period", "plant period (saturate, RK4, f_ext)"),
                          ("loop", "closed loop blf_anbg"), ("simulate", "simulate() blf_anbg, recording")):
        for label in ("step", "periodic_table5", "planar_chain6"):
            for path in ("readable", "shipped", "fast"):
                key = (section, label, path)
                if key in res:
                    row("loop" if section in ("loop", "simulate") else "plant", f"{what} {label}", key, path,
                        6 if label == "planar_chain6" else 2)
    meta["rounds"] = rounds
    return rows


class _Floor:
    def __init__(self, n: int) -> None:
        self.step = interface_floor(n)


# =========================================================================== ROS

def domain_id() -> int:
    """201 + pid % 31: above the 1..200 that test/conftest.py hands out, below Fast DDS's limit of 232."""
    return 201 + os.getpid() % 31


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


def shm_files() -> set:
    return set(glob.glob("/dev/shm/fastrtps_*") + glob.glob("/dev/shm/sem.fastrtps_*")
               + glob.glob("/dev/shm/fast_datasharing*"))


def _referenced_shm() -> set:
    """Paths under /dev/shm that some live process maps or has open."""
    used = set()
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/maps", "r", encoding="utf-8", errors="replace") as f:
                for line in f:
                    i = line.find("/dev/shm/")
                    if i >= 0:
                        used.add(line[i:].strip().replace(" (deleted)", ""))
        except OSError:
            pass
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                try:
                    target = os.readlink(f"/proc/{pid}/fd/{fd}")
                except OSError:
                    continue
                if target.startswith("/dev/shm/"):
                    used.add(target)
        except OSError:
            pass
    return used


def remove_stale_shm(before: set) -> int:
    """Remove Fast DDS files that appeared since ``before`` and that no live process uses."""
    new = shm_files() - before
    if not new:
        return 0
    used = _referenced_shm()
    removed = 0
    for path in new - used:
        try:
            os.unlink(path)
            removed += 1
        except OSError:
            pass
    return removed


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

def paper_rows(quick: bool, progress, loop_us: Optional[float]) -> List[Row]:
    from blfanbg_ros.paper.report import all_specs
    duration = 0.3 if quick else 10.0
    jobs = os.cpu_count() or 1
    specs = all_specs()
    out = tempfile.mkdtemp(prefix="blfanbg_bench_paper_")
    progress(f"paper: --duration {duration:g} --jobs {jobs}")
    try:
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "blfanbg_ros.cli.main", "paper", "--out", out, "--duration",
                            str(duration), "--jobs", str(jobs)], cwd=ROOT, capture_output=True, text=True,
                           timeout=1800)
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(out, ignore_errors=True)
    if p.returncode != 0:
        return [Row("paper", "blfanbg paper", None, "s", None, "", None, "",
                    note="failed: " + _tail(p.stderr or p.stdout))]
    steps = int(round(duration / 1e-4))
    ceiling = len(specs) * steps * loop_us * 1e-6 / jobs if loop_us else None
    return [Row("paper", f"blfanbg paper --duration {duration:g}", round(wall, 2), "s wall",
                round(ceiling, 2) if ceiling else None,
                "closed loops alone: runs x steps x shipped closed-loop time / jobs",
                round(ceiling / wall, 3) if ceiling else None, "ceiling / wall (1 = nothing but the closed loops)",
                "shipped", "", ("--quick: 0.3 s per run instead of the paper's 10 s; " if quick else "")
                + f"{len(specs)} runs, {jobs} jobs, includes process start, metrics and figures",
                {"runs": len(specs), "steps_per_run": steps, "jobs": jobs})]


# =========================================================================== report

def run_bench(quick: bool, sections: Sequence[str], executors: Sequence[str], progress: Progress) -> Dict:
    t0 = time.perf_counter()
    rows: List[Row] = []
    if "offline" in sections:
        rows += offline_rows(quick, progress)
    if "ros" in sections:
        rows += ros_rows(quick, progress, executors)
    if "recorder" in sections:
        rows += recorder_rows(quick, progress)
    if "paper" in sections:
        loop = next((r.value for r in rows if r.section == "loop" and r.name == "closed loop blf_anbg step"
                     and r.path == "shipped"), None)
        if loop is None:
            from blfanbg_ros.core.simulation import ClosedLoop
            sc = scenario_2dof("step")
            step = ClosedLoop(sc).step
            t1 = time.perf_counter()
            for _ in range(1000):
                step()
            loop = (time.perf_counter() - t1) * 1e3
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
    lines.append(f"ratios: offline = 100 us period / time (> 1 keeps up with real time); ros = lockstep / raw "
                 f"ping-pong; recorder = BagWriter / raw mcap; paper = closed-loop time / wall.  "
                 f"{'--quick. ' if report['quick'] else ''}bench took {report['wall_s']:.1f} s, load average "
                 f"{report['machine']['load_average'][0]:.2f} on {report['machine']['cpus']} cpus.")
    return "\n".join(lines).lstrip("\n")


if __name__ == "__main__":
    sys.exit(child_main())
