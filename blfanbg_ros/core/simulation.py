"""Offline closed loop: plant + controller at a fixed period, no ROS.

A :class:`Scenario` is what a params file describes (both node blocks);
:class:`ClosedLoop` advances it one period at a time (the ROS lockstep mode
runs the same two calls on two processes), and :func:`simulate` runs it to the
end and returns a :class:`SimResult` of numpy arrays.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import numpy as np

from blfanbg_ros.core.controllers import Controller, make_controller
from blfanbg_ros.core.fastpath import dynamics_function
from blfanbg_ros.core.fastpath_control import fast_plant_advance, make_fast_controller, make_fast_sampler
from blfanbg_ros.core.integrator import rk4_step
from blfanbg_ros.core.plant import Plant, lumped_disturbance, plant_from_params
from blfanbg_ros.core.references import Bounds, SumOfSinusoids, bounds_from_params, reference_from_params
from blfanbg_ros.core.schema import ParameterError, load_params_file


@dataclass
class Scenario:
    name: str
    sim: Dict            # validated blfanbg_sim block
    controller: Dict     # validated blfanbg_controller block
    plant: Plant
    reference: SumOfSinusoids
    bounds: Bounds

    @property
    def joints(self) -> List[str]:
        return list(self.sim["joints"])

    @property
    def dt(self) -> float:
        return self.sim["dt"]


def scenario_from_params(name: str, sim: Dict, controller: Dict) -> Scenario:
    sc = Scenario(name, sim, controller, plant_from_params(sim), reference_from_params(controller),
                  bounds_from_params(controller))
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
    return scenario_from_params(name, blocks["sim"], blocks["controller"])


def planar_chain_scenario(n: int, base_config: str, offset: float = 0.2) -> Scenario:
    """An n-joint ``planar_chain`` scenario: ``base_config`` with every per-joint array set to its
    schema default's first element, Q = 60 I, and a step of ``offset`` rad on every joint."""
    from blfanbg_ros.core import schema
    over = {"joints": [f"j{i}" for i in range(n)], "arm.model": "planar_chain"}
    for node in ("sim", "controller"):
        for k, p in schema.params_for(node).items():
            if p.type == "double_array" and ("size_of_joints<>", ()) in p.validation:
                over[k] = [p.default[0]] * n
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

    def __init__(self, sim_params: Dict, plant: Optional[Plant] = None, fast: bool = True) -> None:
        self.fast = fast
        self.plant = plant or plant_from_params(sim_params)  # the setter builds f and the fused period
        self.n = self.plant.n
        self.dt = sim_params["dt"]  # s
        self.k = 0
        self.x = list(sim_params["initial.position"]) + list(sim_params["initial.velocity"])

    @property
    def plant(self) -> Plant:
        return self._plant

    @plant.setter
    def plant(self, plant: Plant) -> None:
        """Replacing the plant (e.g. a runtime parameter change) rebuilds its dynamics too."""
        self._plant = plant
        self.f = dynamics_function(plant, self.fast)  # fused 2-DOF right-hand side or Plant.dynamics
        # fused saturation + RK4 + f_ext for the 2-DOF arm (fastpath_control); None: readable path
        self._advance = fast_plant_advance(plant) if self.fast else None

    @property
    def t(self) -> float:
        return self.k * self.dt  # s; k*dt, not a running sum, so both nodes agree exactly

    @property
    def q(self) -> List[float]:
        return self.x[:self.n]

    @property
    def dq(self) -> List[float]:
        return self.x[self.n:]

    def advance(self, tau_cmd: Sequence[float]):
        """Apply sat(tau_cmd) (eq. 9) over [t, t + dt] with RK4; return (tau_s, f_ext at t)."""
        if self._advance is not None:
            self.x, tau_s, f_ext = self._advance(self.t, self.x, tau_cmd, self.dt)
            self.k += 1
            return tau_s, f_ext
        n, t = self.n, self.t
        tau_s = self.plant.drive.saturate(tau_cmd)
        x_next, k1 = rk4_step(self.f, t, self.x, tau_s, self.dt)
        f_ext = self.plant.external_disturbance(t, self.x[:n], self.x[n:], k1[n:])
        self.x = x_next
        self.k += 1
        return tau_s, f_ext


class ControllerRunner:
    """The controller's side: reference, bounds and control law at one instant."""

    def __init__(self, controller_params: Dict, controller_name: Optional[str] = None,
                 controller: Optional[Controller] = None, fast: bool = True) -> None:
        self.params = controller_params
        if controller is None and fast:
            controller = make_fast_controller(controller_params, controller_name)  # None: not applicable
        self.controller = controller or make_controller(controller_params, controller_name)
        self.reference = reference_from_params(controller_params)
        self.bounds = bounds_from_params(controller_params)
        self._sample = make_fast_sampler(self.reference, self.bounds) if fast else None

    def compute(self, t: float, q: Sequence[float], dq: Sequence[float]):
        """Return (ref, bounds, ControlOutput) for the state measured at t."""
        if self._sample is not None:
            ref, bnd = self._sample(t)
        else:
            ref = self.reference.sample(t)
            bnd = self.bounds.sample(t)
        return ref, bnd, self.controller.step(t, q, dq, ref, bnd)


class ClosedLoop:
    """One plant, one controller, one period at a time (zero-order hold)."""

    def __init__(self, scenario: Scenario, controller_name: Optional[str] = None) -> None:
        self.sc = scenario
        self.plant = PlantRunner(scenario.sim, scenario.plant)
        self.ctrl = ControllerRunner(scenario.controller, controller_name)
        self.controller = self.ctrl.controller

    def step(self):
        """Control at t_k, integrate to t_{k+1}; return what was measured and applied at t_k."""
        t, q, dq = self.plant.t, self.plant.q, self.plant.dq
        ref, bnd, out = self.ctrl.compute(t, q, dq)
        tau_s, f_ext = self.plant.advance(out.tau_sat)
        return t, q, dq, ref, bnd, out, tau_s, lumped_disturbance(f_ext, out.diag.tau, tau_s)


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


SERIES = ("q", "dq", "q_d", "dq_d", "y_min", "y_max", "tau", "tau_sat", "dk1", "dk2", "zeta", "f_hat", "f_true",
          "e2", "ddq_d", "dy_min", "dy_max")


def simulate(scenario: Scenario, controller_name: Optional[str] = None, duration: float = 10.0,
             progress: bool = False) -> SimResult:
    """Run the closed loop for ``duration`` seconds (steps = round(duration / dt))."""
    if not math.isfinite(duration):
        raise ParameterError(f"duration: {duration} s, rule: must be finite")
    loop = ClosedLoop(scenario, controller_name=controller_name)
    steps = int(round(duration / scenario.dt))
    if steps <= 0:
        raise ParameterError(f"duration: {duration} s is shorter than one period dt = {scenario.dt} s, rule: duration >= dt")
    # flat per-series lists, extended per step and reshaped once: much cheaper than lists of lists
    rec = {k: [] for k in SERIES}
    t_list = []
    (q_l, dq_l, qd_l, dqd_l, ymin_l, ymax_l, tau_l, taus_l, dk1_l, dk2_l, zeta_l, fhat_l, ftrue_l, e2_l, ddqd_l,
     dymin_l, dymax_l) = (rec[k] for k in SERIES)
    show = progress and sys.stderr.isatty()
    chunk = max(1, steps // 50)
    step = loop.step
    for k in range(steps):
        t, q, dq, ref, bnd, out, tau_s, f_true = step()
        d = out.diag
        t_list.append(t)
        q_l.extend(q)
        dq_l.extend(dq)
        qd_l.extend(ref.x_d)
        dqd_l.extend(ref.dx_d)
        ymin_l.extend(bnd.y_min)
        ymax_l.extend(bnd.y_max)
        tau_l.extend(d.tau)
        taus_l.extend(tau_s)
        dk1_l.extend(d.dk1)
        dk2_l.extend(d.dk2)
        zeta_l.extend(d.zeta)
        fhat_l.extend(d.f_hat)
        ftrue_l.extend(f_true)
        e2_l.extend(d.e2)
        ddqd_l.extend(ref.ddx_d)
        dymin_l.extend(bnd.dy_min)
        dymax_l.extend(bnd.dy_max)
        if show and k % chunk == 0:
            sys.stderr.write(f"\r{scenario.name}/{loop.controller.name}: {100 * k // steps:3d}%")
            sys.stderr.flush()
    if show:
        sys.stderr.write("\r" + " " * 60 + "\r")
    n = loop.plant.n
    arrays = {k: np.asarray(v, dtype=float).reshape(steps, n) for k, v in rec.items()}
    drive = scenario.plant.drive
    return SimResult(scenario=scenario.name, controller=loop.controller.name, joints=scenario.joints,
                     dt=scenario.dt, t=np.asarray(t_list), tau_min=np.asarray(drive.tau_min),
                     tau_max=np.asarray(drive.tau_max), **arrays)
