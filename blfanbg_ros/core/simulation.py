"""Offline closed loop: plant + controller at a fixed period, no ROS.

A :class:`Scenario` is what a params file describes (both node blocks).
:class:`PlantRunner` (the simulator's side) and :class:`ControllerRunner` (the
controller's side) each call one compiled kernel per period; the ROS lockstep
mode runs exactly these two calls on two processes.  :func:`simulate` runs the
same kernels in one compiled loop (:func:`closed_loop`) and returns a
:class:`SimResult` of numpy arrays; it is the same arithmetic, so a lockstep
run equals it bit for bit.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from blfanbg_ros.core import controllers as C
from blfanbg_ros.core import plant as P
from blfanbg_ros.core import references as R
from blfanbg_ros.core import sensor as S
from blfanbg_ros.core.controllers import Controller, make_controller
from blfanbg_ros.core.jit import bind, njit, njit_noalloc
from blfanbg_ros.core.plant import PlantModel, plant_from_params
from blfanbg_ros.core.references import Trajectory, split_sample, trajectory_from_params
from blfanbg_ros.core.schema import ParameterError, load_params_file


@dataclass
class Scenario:
    name: str
    sim: Dict            # validated blfanbg_sim block
    controller: Dict     # validated blfanbg_controller block
    plant: PlantModel
    trajectory: Trajectory

    @property
    def joints(self) -> List[str]:
        return list(self.sim["joints"])

    @property
    def dt(self) -> float:
        return self.sim["dt"]

    @property
    def reference(self) -> "TrajectoryView":
        return TrajectoryView(self.trajectory)

    @property
    def bounds(self) -> "TrajectoryView":
        return TrajectoryView(self.trajectory, bounds=True)


class TrajectoryView:
    """``sample(t)`` of a trajectory as a RefSample (or, with bounds=True, a BoundsSample)."""

    def __init__(self, trajectory: Trajectory, bounds: bool = False) -> None:
        self.trajectory, self.bounds = trajectory, bounds

    def sample(self, t: float):
        out = np.empty((R.SAMPLE_ROWS, self.trajectory.reference.offset.shape[0]))
        R.sample_trajectory(self.trajectory, float(t), out)
        return split_sample(out)[1 if self.bounds else 0]


def scenario_from_params(name: str, sim: Dict, controller: Dict) -> Scenario:
    try:
        plant = plant_from_params(sim)
    except ParameterError:
        raise
    except ValueError as exc:  # an arm the URDF loader refuses: one line naming the field
        raise ParameterError(str(exc)) from None
    sc = Scenario(name, sim, controller, plant, trajectory_from_params(controller))
    check_initial_state(sc)
    return sc


def load_scenario(path: str, overrides: Optional[Dict[str, Dict]] = None) -> Scenario:
    """Load and validate a params file (plus optional per-block overrides)."""
    blocks = load_params_file(path)
    if overrides:
        from blfanbg_ros.core.schema import validate_params
        for node, values in overrides.items():
            raw = dict(blocks[node])
            raw.update(values)
            blocks[node] = validate_params(node, raw)
    name = os.path.splitext(os.path.basename(path))[0]
    try:
        return scenario_from_params(name, blocks["sim"], blocks["controller"])
    except ParameterError as exc:  # a rule across fields (the start inside the bounds, the URDF's joints): the file
        raise ParameterError(f"{path}: {exc}") from None


def planar_chain_scenario(n: int, base_config: str, offset: float = 0.2) -> Scenario:
    """An n-joint ``planar_chain`` scenario: ``base_config`` with every per-joint array set to its
    schema default's first element, Q = 60 I, and a step of ``offset`` rad on every joint."""
    from blfanbg_ros.core import schema
    over = {"joints": [f"j{i}" for i in range(n)], "arm.model": "planar_chain"}
    for node in ("sim", "controller"):
        for k, p in schema.params_for(node).items():
            if p.type == "double_array" and ("size_of_joints<>", ()) in p.validation:
                over[k] = [p.default[0]] * n
    for k in ("arm.link_masses", "arm.link_lengths"):
        over[k] = [schema.params_for("sim")[k].default[0]] * n
    over["network.q_diag"] = [60.0] * (2 * n)
    over["reference.amplitude"] = [0.0] * n
    over["reference.frequency"] = [0.0] * n
    over["reference.phase"] = [0.0] * n
    over["reference.offset"] = [offset] * n
    blocks = {node: {k: v for k, v in over.items() if k in schema.params_for(node)} for node in ("sim", "controller")}
    sc = load_scenario(base_config, blocks)
    sc.name = f"planar_chain{n}"
    return sc


def check_initial_state(sc: Scenario) -> None:
    """A start outside the output constraints is rejected: the BLF (eq. 28) is undefined there."""
    b = sc.bounds.sample(0.0)
    for i, q0 in enumerate(sc.sim["initial.position"]):
        if not b.y_min[i] < q0 < b.y_max[i]:
            raise ParameterError(
                f"initial.position: element {i} is {q0} but the constraint at t = 0 is "
                f"({b.y_min[i]:.6g}, {b.y_max[i]:.6g}), rule: the start must lie strictly inside [y_min(0), y_max(0)]")
    r = sc.reference.sample(0.0)
    for i, xd in enumerate(r.x_d):
        if not b.y_min[i] < xd < b.y_max[i]:
            raise ParameterError(
                f"reference.offset: x_d({i}) at t = 0 is {xd:.6g}, outside ({b.y_min[i]:.6g}, {b.y_max[i]:.6g}), "
                "rule: the reference must lie inside the constraints (Assumption 4)")


class PlantRunner:
    """The simulator's side: holds x = [q; dq] and integrates one period per command."""

    def __init__(self, sim_params: Dict, plant: Optional[PlantModel] = None) -> None:
        self.plant = plant if plant is not None else plant_from_params(sim_params)
        self.n = int(self.plant.drive.gear_ratio.shape[0])
        self.dt = sim_params["dt"]  # s
        self.k = 0
        self.state = np.array(list(sim_params["initial.position"]) + list(sim_params["initial.velocity"]),
                              dtype=np.float64)
        self._bound = None  # (plant, entry point of plant_period for this plant's types)

    @property
    def x(self) -> List[float]:
        return self.state.tolist()

    @x.setter
    def x(self, value: Sequence[float]) -> None:
        self.state = np.array(value, dtype=np.float64)

    @property
    def t(self) -> float:
        return self.k * self.dt  # s; k*dt, not a running sum, so both nodes agree exactly

    @property
    def q(self) -> List[float]:
        return self.state[:self.n].tolist()

    @property
    def dq(self) -> List[float]:
        return self.state[self.n:].tolist()

    def advance(self, tau_cmd: Sequence[float]):
        """Apply sat(tau_cmd) (eq. 9) over [t, t + dt] with RK4; return (tau_s, f_ext at t) as lists."""
        tau = np.asarray(tau_cmd, dtype=np.float64)
        if self._bound is None or self._bound[0] is not self.plant:  # a new plant (a parameter change) rebinds
            self._bound = (self.plant, bind(P.plant_period, self.plant, self.t, self.state, tau, self.dt))
        self.state, tau_s, f_ext = self._bound[1](self.plant, self.t, self.state, tau, self.dt)
        self.k += 1
        return tau_s.tolist(), f_ext.tolist()


class ControllerRunner:
    """The controller's side: reference, bounds and control law at one instant."""

    def __init__(self, controller_params: Dict, controller_name: Optional[str] = None,
                 controller: Optional[Controller] = None, bind_now: bool = True) -> None:
        self.params = controller_params
        self.controller = controller or make_controller(controller_params, controller_name)
        self.trajectory = trajectory_from_params(controller_params)
        self.sample = np.zeros((R.SAMPLE_ROWS, self.controller.n))
        self._bound_compute = None
        if bind_now:  # the node's runner: nothing is left to do at its first step
            self._bind()

    def _bind(self):
        """controller_compute's entry point for this controller's argument types, called without numba's
        per-call dispatch.  Bound at construction unless ``bind_now`` is false (the offline loop's runner,
        which never calls it: binding types every argument, ~4.6 ms a run, measured in a sweep's point)."""
        if self._bound_compute is None:
            ctl, zeros = self.controller, np.zeros(self.controller.n)
            self._bound_compute = bind(C.controller_compute, ctl.kernel, C.initial_state(ctl.kernel), self.trajectory,
                                       0.0, 0.0, zeros, zeros, np.zeros_like(self.sample), np.zeros_like(ctl._diag))
        return self._bound_compute

    def compute(self, t: float, q: Sequence[float], dq: Sequence[float], dt: Optional[float] = None):
        """Return (ref, bounds, ControlOutput) for the state measured at t, dt s after the previous one (default:
        the nominal period ``dt``; every rate-dependent quantity of the step uses it)."""
        ctl = self.controller
        qa = np.asarray(q, dtype=np.float64)
        dqa = np.asarray(dq, dtype=np.float64)
        try:
            step = self._bound_compute or self._bind()
            fault, breached = step(ctl.kernel, ctl.state, self.trajectory, float(t), ctl.dt if dt is None else float(dt),
                                   qa, dqa, self.sample, ctl._diag)
            out = C.diagnostics_of(ctl._diag, fault, breached)
        except (ArithmeticError, ValueError):  # only without the compiler (NUMBA_DISABLE_JIT=1)
            out = ctl._numeric_error(qa, self.sample)
        ref, bnd = split_sample(self.sample)
        return ref, bnd, out


# rows of the closed loop's record, in SimResult's field names
SERIES = ("q", "dq", "q_d", "dq_d", "y_min", "y_max", "tau", "tau_sat", "dk1", "dk2", "zeta", "f_hat", "f_true",
          "e2", "ddq_d", "dy_min", "dy_max")
_DIAG_SERIES = ((6, C.TAU), (8, C.DK1), (9, C.DK2), (10, C.ZETA), (11, C.F_HAT), (13, C.E2))
_SAMPLE_SERIES = ((2, R.X_D), (3, R.DX_D), (4, R.Y_MIN), (5, R.Y_MAX), (14, R.DDX_D), (15, R.DY_MIN),
                  (16, R.DY_MAX))


# rows of the closed loop's scratch after the diagnostics and the trajectory sample
_Q, _DQ, _TAU_CMD, _TAU_S, _F_EXT, _F_TRUE, _TAU = range(7)


@njit
def closed_loop(plant, sensor, ctrl, state, traj, x, k0, dt, record, plant_work, ctrl_work, noise, memory):
    """Run record.shape[1] periods from step k0 and state x (updated in place): measure x_k through the sensor
    (sensor.measure_into; noise[j] is step k0 + j's draws, memory the sensor's state, both from
    core.sensor), control at t_k on the measurement, then the plant over [t_k, t_k+1].  record[s, j] gets
    series SERIES[s] at step j (q and dq: the true state).  Returns the faults seen."""
    n = x.shape[0] // 2
    scratch = np.empty((C.DIAG_ROWS + R.SAMPLE_ROWS + 7, n))
    return closed_loop_into(plant, sensor, ctrl, state, traj, x, k0, dt, record, plant_work, ctrl_work, noise,
                            memory, scratch, np.empty(2 * n))


@njit_noalloc
def closed_loop_into(plant, sensor, ctrl, state, traj, x, k0, dt, record, plant_work, ctrl_work, noise, memory,
                     scratch, x_next):
    """:func:`closed_loop` with its scratch passed in: (DIAG_ROWS + SAMPLE_ROWS + 7, n) rows and x_next (2n,)."""
    n = x.shape[0] // 2
    diag = scratch[:C.DIAG_ROWS]
    sample = scratch[C.DIAG_ROWS:C.DIAG_ROWS + R.SAMPLE_ROWS]
    rows = scratch[C.DIAG_ROWS + R.SAMPLE_ROWS:]
    q, dq, tau_cmd, tau_s = rows[_Q], rows[_DQ], rows[_TAU_CMD], rows[_TAU_S]
    f_ext, f_true, tau = rows[_F_EXT], rows[_F_TRUE], rows[_TAU]
    faults = 0
    for j in range(record.shape[1]):
        t = (k0 + j) * dt
        if sensor.active:
            S.measure_into(sensor, dt, x, noise[j], memory, q, dq)
        else:
            for i in range(n):
                q[i] = x[i]
                dq[i] = x[n + i]
        R.sample_trajectory(traj, t, sample)
        fault, _ = C.control_step_inlined(ctrl, state, t, ctrl.dt, q, dq, sample, diag, ctrl_work)  # fixed period
        if fault != C.OK:
            faults += 1
        for i in range(n):
            tau_cmd[i] = diag[C.TAU_SAT, i]
            tau[i] = diag[C.TAU, i]
        P.plant_period_inlined(plant, t, x, tau_cmd, dt, plant_work, x_next, tau_s, f_ext)  # compiled in
        P.lumped_disturbance_into(f_ext, tau, tau_s, f_true)
        for i in range(n):
            record[0, j, i] = x[i]
            record[1, j, i] = x[n + i]
            for s, r in _SAMPLE_SERIES:
                record[s, j, i] = sample[r, i]
            for s, r in _DIAG_SERIES:
                record[s, j, i] = diag[r, i]
            record[7, j, i] = tau_s[i]
            record[12, j, i] = f_true[i]
        for i in range(2 * n):
            x[i] = x_next[i]
    return faults


def record_buffer(steps: int, n: int, out: Optional[np.ndarray] = None) -> np.ndarray:
    """A (len(SERIES), steps, n) record to fill: ``out`` after checking it, or a new array.

    A caller that runs many short runs one after another (a sweep's worker) passes the same ``out`` each
    time: a new record is fresh memory the kernel must zero on first touch, ~10 % of a 2 s run (perf).
    """
    shape = (len(SERIES), steps, n)
    if out is None:
        return np.empty(shape)
    if out.shape != shape or out.dtype != np.float64 or not out.flags.c_contiguous or not out.flags.writeable:
        raise ValueError(f"out: a {out.dtype} array of shape {out.shape}, rule: a writeable C-contiguous float64 "
                         f"array of shape {shape} (series, steps, joints)")
    return out


class ClosedLoop:
    """One plant, one controller, one period at a time (zero-order hold)."""

    def __init__(self, scenario: Scenario, controller_name: Optional[str] = None) -> None:
        self.sc = scenario
        self.plant = PlantRunner(scenario.sim, scenario.plant)
        self.ctrl = ControllerRunner(scenario.controller, controller_name, bind_now=False)
        self.controller = self.ctrl.controller
        self.sensor = S.SensorStage(S.sensor_from_params(scenario.sim), self.plant.n, self.plant.dt)

    def step(self):
        """Measure, control at t_k, integrate to t_{k+1}; return what was measured and applied at t_k."""
        t = self.plant.t
        q, dq = self.sensor.measured_lists(self.plant.k, self.plant.state)
        ref, bnd, out = self.ctrl.compute(t, q, dq)
        tau_s, f_ext = self.plant.advance(out.tau_sat)
        f_true = P.lumped_disturbance(np.asarray(f_ext), np.asarray(out.diag.tau), np.asarray(tau_s)).tolist()
        return t, q, dq, ref, bnd, out, tau_s, f_true

    def run(self, steps: int, progress: Optional[Callable[[int], None]] = None,
            chunk: int = 20000, out: Optional[np.ndarray] = None) -> np.ndarray:
        """``steps`` periods in the compiled loop; returns the (len(SERIES), steps, n) record: ``out`` if given
        (a C-contiguous float64 array of that shape, overwritten), else a new array.

        Without ``progress`` the loop writes the record in one call; with it, ``chunk`` steps at a time
        through one reused block (the compiled loop takes C-contiguous arrays only, and a slice of the
        record along its steps is not).  Either way the same steps run on the same state: chunking
        changes no value (every piece of the loop's state lives in x, the controller state, the
        workspace and the sensor memory, all carried from chunk to chunk).
        """
        n = self.plant.n
        record = record_buffer(steps, n, out)
        ctl = self.controller
        sensor = self.sensor.sensor
        work = P.workspace(n)
        todo = steps if progress is None else min(chunk, steps)
        block = record if todo == steps else np.empty((len(SERIES), todo, n))
        done = 0
        while done < steps:
            todo = min(todo, steps - done)
            part = block if todo == block.shape[1] else block[:, :todo].copy()  # the last, shorter chunk
            closed_loop(self.plant.plant, sensor, ctl.kernel, ctl.state, self.ctrl.trajectory, self.plant.state,
                        self.plant.k, self.plant.dt, part, work, ctl.work,
                        S.noise_rows(sensor, n, self.plant.k, todo), self.sensor.memory)
            if part is not record:
                record[:, done:done + todo] = part
            self.plant.k += todo
            done += todo
            if progress is not None:
                progress(done)
        return record


@dataclass
class SimResult:
    """Time series of one run; arrays are (steps,) or (steps, n)."""
    scenario: str
    controller: str
    joints: List[str]
    dt: float
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    y_min: np.ndarray
    y_max: np.ndarray
    tau: np.ndarray        # unsaturated command
    tau_sat: np.ndarray    # applied
    dk1: np.ndarray
    dk2: np.ndarray
    zeta: np.ndarray
    f_hat: np.ndarray
    f_true: np.ndarray
    tau_min: np.ndarray
    tau_max: np.ndarray
    e2: Optional[np.ndarray] = None      # rad/s, second error surface
    ddq_d: Optional[np.ndarray] = None   # rad/s^2
    dy_min: Optional[np.ndarray] = None  # rad/s
    dy_max: Optional[np.ndarray] = None  # rad/s
    extra: Dict = field(default_factory=dict)

    @property
    def e(self) -> np.ndarray:
        return self.q - self.q_d

    @property
    def duration(self) -> float:
        return float(self.t[-1] + self.dt) if len(self.t) else 0.0


MAX_SERIES_BYTES = 8 * 2 ** 30  # a run whose series would not fit in this is refused before it starts


def run_steps(scenario: Scenario, duration: float) -> int:
    """The periods of a run of ``duration`` s, round(duration / dt), refused in one line when the duration is
    not finite, shorter than one period, or so long that the run's series would exceed MAX_SERIES_BYTES: what
    :func:`simulate` runs, and what a caller that allocates the record itself must size it for."""
    if not math.isfinite(duration):
        raise ParameterError(f"duration: {duration} s, rule: must be finite")
    steps = int(round(duration / scenario.dt))
    if steps <= 0:
        raise ParameterError(f"duration: {duration} s is shorter than one period dt = {scenario.dt} s, rule: duration >= dt")
    n = len(scenario.joints)
    if steps * n * len(SERIES) * 8 > MAX_SERIES_BYTES:
        raise ParameterError(f"duration: {duration} s is {steps} steps, whose series need "
                             f"{steps * n * len(SERIES) * 8 / 2 ** 30:.1f} GiB, rule: at most "
                             f"{MAX_SERIES_BYTES / 2 ** 30:.0f} GiB of series per run")
    return steps


def simulate(scenario: Scenario, controller_name: Optional[str] = None, duration: float = 10.0,
             progress: bool = False, out: Optional[np.ndarray] = None) -> SimResult:
    """Run the closed loop for ``duration`` seconds (steps = round(duration / dt)) in the compiled loop.

    ``out``: a record to reuse (see :func:`record_buffer`); the result's series are then views of it, valid
    until the next run writes it.
    """
    steps = run_steps(scenario, duration)
    loop = ClosedLoop(scenario, controller_name=controller_name)
    show = progress and sys.stderr.isatty()
    label = f"{scenario.name}/{loop.controller.name}"

    def report(done: int) -> None:
        sys.stderr.write(f"\r{label}: {100 * done // steps:3d}%")
        sys.stderr.flush()
    record = loop.run(steps, report if show else None, out=out)
    if show:
        sys.stderr.write("\r" + " " * 60 + "\r")
    return result_of_record(scenario, loop.controller.name, record)


def result_of_record(scenario: Scenario, controller: str, record: np.ndarray, extra: Optional[Dict] = None) -> SimResult:
    """The SimResult of a (len(SERIES), steps, n) record of ``scenario`` run by ``controller``."""
    drive = scenario.plant.drive
    return SimResult(scenario=scenario.name, controller=controller, joints=scenario.joints, dt=scenario.dt,
                     t=np.arange(record.shape[1]) * scenario.dt, tau_min=np.asarray(drive.tau_min),
                     tau_max=np.asarray(drive.tau_max), extra=dict(extra or {}),
                     **{k: record[i] for i, k in enumerate(SERIES)})
