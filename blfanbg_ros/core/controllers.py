"""BLF-ANBG (eqs 30-37) and the paper's baselines, behind one interface.

Every controller is built from a validated ``blfanbg_controller`` parameter
block and has ``step(t, q, dq, ref, bounds) -> ControlOutput``: the saturated
torque (eq. 9) plus a :class:`Diagnostics` record.  Controllers keep their own
state (network weights, previous e2); ``reset()`` clears it.  Torques are motor
electromagnetic torques in N*m, like eq. 34.

Names (``CONTROLLERS``):

* ``blf_anbg``: smooth-switching gains (eq. 21), BLF (eqs 22-33), control law
  (eq. 34), adaptive RBF network (eqs 15-17, 37).
* ``blf_gss``: the same without the network (f_hat = 0).
* ``blf_error_gain`` / ``blf_rate_gain``: the network kept, the gain schedule
  replaced by eq. 18 / eq. 19 alone (Section 5.1 isolates the schedule).
* ``backstepping``: fixed gains, no barrier, no network; presets ``big`` and
  ``small`` are the top and bottom of BLF-ANBG's gain range.
* ``smc``: sliding mode on s = de1 + lambda e1 with model feedforward.
* ``pd_gravity``: PD with gravity compensation.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from blfanbg_ros.core import barrier
from blfanbg_ros.core import rbf
from blfanbg_ros.core.gains import scheduled_gain, surface_from_params
from blfanbg_ros.core.models import solve
from blfanbg_ros.core.plant import Drive, drive_from_params
from blfanbg_ros.core.references import BoundsSample, RefSample


@dataclass
class Diagnostics:
    """Everything a paper figure needs about one control step (per-joint lists)."""
    tau: List[float]            # N*m, unsaturated command
    e1: List[float]             # rad, q - x_d
    de1: List[float]            # rad/s
    e2: List[float]             # rad/s, dq - x2d (eq. 34's second surface)
    dk1: List[float]            # 1/s, surface-1 gain (eq. 21 or fixed)
    dk2: List[float]            # 1/s, surface-2 gain
    k_bar: List[float]          # 1/s, eq. 32 (0 without a barrier)
    zeta: List[float]           # 1, eq. 27 (0 without a barrier)
    barrier_margin: List[float]  # rad, min(q - y_min, y_max - q); < 0 is a violation
    f_hat: List[float]          # N*m, network estimate (0 without one)
    breached: bool              # some |zeta| >= 1 (the barrier terms were floored, see barrier.py)
    fault: str = ""             # non-empty when the step fell back to a safe torque (see Controller.step)


@dataclass
class ControlOutput:
    tau_sat: List[float]        # N*m, eq. 9, what is sent to the drive
    diag: Diagnostics


def _margins(q: Sequence[float], bounds: BoundsSample) -> List[float]:
    return [min(qi - lo, hi - qi) for qi, lo, hi in zip(q, bounds.y_min, bounds.y_max)]


def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def _finite(values) -> bool:
    isfinite = math.isfinite
    return all(isfinite(v) for v in values)


class Controller:
    """Common interface; subclasses implement :meth:`command`."""

    name = "controller"

    def __init__(self, params: Dict, drive: Optional[Drive] = None) -> None:
        self.params = params
        self.drive = drive if drive is not None else drive_from_params(params)
        self.n = self.drive.n
        self.dt = params["dt"]  # s
        self.reset()

    # attributes that make up the adaptive state (what reset() sets back); see state_dict()
    state_attributes: Tuple[str, ...] = ()

    def reset(self) -> None:
        pass

    def state_dict(self) -> Dict[str, Any]:
        """A copy of the adaptive state (network weights, previous e2 / x2d / torque), by attribute name."""
        return {name: copy.deepcopy(getattr(self, name)) for name in self.state_attributes}

    def load_state(self, state: Mapping[str, Any]) -> None:
        """Continue from ``state_dict()`` of a controller of the same kind (a retuned one keeps its state)."""
        unknown = set(state) - set(self.state_attributes)
        if unknown:
            raise ValueError(f"load_state: {self.name} has no state {sorted(unknown)}")
        for name, value in state.items():
            setattr(self, name, copy.deepcopy(value))

    def step(self, t: float, q: Sequence[float], dq: Sequence[float], ref: RefSample,
             bounds: BoundsSample) -> ControlOutput:
        """One control period.  The output is always finite and inside [tau_min, tau_max].

        Non-finite inputs (or a math error on absurd ones) leave the controller's
        state (network weights, memories) untouched and return the safe torque
        (0 clipped into the limits); a
        non-finite command from finite but extreme inputs is replaced entry by
        entry (+inf -> tau_max, -inf -> tau_min, nan -> safe).  ``diag.fault``
        says which happened.
        """
        if not (math.isfinite(t) and _finite(q) and _finite(dq) and _finite(ref.x_d) and _finite(ref.dx_d)
                and _finite(ref.ddx_d) and _finite(bounds.y_min) and _finite(bounds.y_max)
                and _finite(bounds.dy_min) and _finite(bounds.dy_max)):
            return self._safe_output(q, bounds, "non-finite input")
        try:
            tau, diag = self.command(t, q, dq, ref, bounds)
        except (ArithmeticError, ValueError):  # e.g. cos(inf) from finite but absurd angles
            return self._safe_output(q, bounds, "numeric error")
        if not _finite(tau):
            lo, hi = self.drive.tau_min, self.drive.tau_max
            tau = [v if math.isfinite(v) else (hi[i] if v > 0 else (lo[i] if v < 0 else self._safe(i)))
                   for i, v in enumerate(tau)]
            diag.tau = tau
            diag.fault = "non-finite command replaced"
        tau_sat = self.drive.saturate(tau)
        self.after_step(tau_sat)
        return ControlOutput(tau_sat, diag)

    def _safe(self, i: int) -> float:
        return min(max(0.0, self.drive.tau_min[i]), self.drive.tau_max[i])

    def _safe_output(self, q, bounds, fault: str) -> ControlOutput:
        n = self.n
        tau = [self._safe(i) for i in range(n)]
        zeros = [0.0] * n
        margins = [m if math.isfinite(m) else 0.0 for m in _margins(q, bounds)]
        diag = Diagnostics(list(tau), zeros, zeros, zeros, zeros, zeros, zeros, zeros, margins, zeros, False, fault)
        return ControlOutput(tau, diag)

    def command(self, t, q, dq, ref, bounds):  # pragma: no cover - abstract
        raise NotImplementedError

    def after_step(self, tau_sat: List[float]) -> None:
        pass

    def _feedforward(self, q, dq, v):
        """M_bar v + C_bar dq + G_bar + mu tau_f: the model part of eq. 34."""
        n = self.n
        m_bar, c_bar, g_bar = self.drive.matrices(q, dq)
        tau_f = self.drive.friction(dq)
        mu = self.drive.gear_ratio
        return [sum(m_bar[i][j] * v[j] + c_bar[i][j] * dq[j] for j in range(n)) + g_bar[i] + mu[i] * tau_f[i]
                for i in range(n)]


class BlfController(Controller):
    """BLF-ANBG and its ablations (eqs 15-37)."""

    def __init__(self, params: Dict, drive: Optional[Drive] = None, schedule: str = "switching",
                 network: bool = True, name: str = "blf_anbg") -> None:
        self.schedule = schedule
        self.use_network = network
        self.name = name
        self.s1 = surface_from_params(params, 1)
        self.s2 = surface_from_params(params, 2)
        self.a = params["blf.a"]
        self.psi = params["network.psi"]
        self.q_diag = tuple(params["network.q_diag"])
        self.centers = tuple(params["network.centers"])
        self.widths = tuple(params["network.widths"])
        self.e2_rate = params["controller.e2_rate"]
        self.x2d_rate = params["controller.x2d_rate"]
        self.weight_limit = params["network.weight_limit"]  # N*m, 0 = no projection
        self.leakage = params["network.leakage"]            # 1/s, sigma-modification, 0 = paper's eq. 17
        self.barrier_floor = params["blf.barrier_floor"]
        super().__init__(params, drive)

    state_attributes = ("weights", "_e2_prev", "_x2d_prev", "_tau_prev")

    def reset(self) -> None:
        self.reset_network()
        self._e2_prev: Optional[List[float]] = None
        self._x2d_prev: Optional[List[float]] = None
        self._tau_prev: Optional[List[float]] = None

    def load_state(self, state: Mapping[str, Any]) -> None:
        weights = state.get("weights")
        if weights is not None and (len(weights) != len(self.centers) or any(len(row) != self.n for row in weights)):
            raise ValueError(f"load_state: weights must be {len(self.centers)} x {self.n} (neurons x joints)")
        super().load_state(state)

    def reset_network(self) -> None:
        """Set w_hat back to network.initial_weight (the nodes expose this as a service)."""
        w0 = self.params["network.initial_weight"]
        self.weights = [[w0] * self.n for _ in self.centers]  # N*m, K x n

    def network_estimate(self, e1: Sequence[float], de1: Sequence[float]) -> List[float]:
        if not self.use_network:
            return [0.0] * self.n
        return rbf.estimate(self.weights, rbf.activations(list(e1) + list(de1), self.centers, self.widths))

    def command(self, t, q, dq, ref: RefSample, bounds: BoundsSample):
        n, dt = self.n, self.dt
        e1 = [q[i] - ref.x_d[i] for i in range(n)]
        de1 = [dq[i] - ref.dx_d[i] for i in range(n)]
        dk1, dk2, kb, zeta, eta, x2d, dx2d, e2 = ([0.0] * n for _ in range(8))
        breached = False
        for i in range(n):
            b = barrier.barrier_state(e1[i], ref.x_d[i], ref.dx_d[i], bounds.y_min[i], bounds.dy_min[i],
                                      bounds.y_max[i], bounds.dy_max[i], self.a, self.barrier_floor)
            breached |= b.breached
            kb[i], zeta[i], eta[i] = b.k_bar, b.zeta, b.eta
            dk1[i] = scheduled_gain(self.schedule, e1[i], de1[i], self.s1, i)
            x2d[i] = -(dk1[i] + kb[i]) * e1[i] + ref.dx_d[i]           # eq. 30
            e2[i] = dq[i] - x2d[i]
            if self.x2d_rate == "backward_difference" and self._x2d_prev is not None:
                dx2d[i] = (x2d[i] - self._x2d_prev[i]) / dt
            else:
                dx2d[i] = ref.ddx_d[i] - (dk1[i] + kb[i]) * de1[i]      # eq. 35, gains frozen
        de2 = self._e2_rate(q, dq, e2, dx2d)
        v = [0.0] * n
        for i in range(n):
            dk2[i] = scheduled_gain(self.schedule, e2[i], de2[i], self.s2, i)
            v[i] = -dk2[i] * e2[i] + dx2d[i] - eta[i] * e1[i]           # bracket of eq. 34
        z = e1 + de1
        h = rbf.activations(z, self.centers, self.widths) if self.use_network else None
        f_hat = rbf.estimate(self.weights, h) if self.use_network else [0.0] * n
        ff = self._feedforward(q, dq, v)
        tau = [ff[i] - f_hat[i] for i in range(n)]                       # eq. 34
        if self.use_network:
            self._adapt(h, e1, de1, dk1, dk2, kb, eta)
        self._e2_prev, self._x2d_prev = e2, x2d
        diag = Diagnostics(tau=tau, e1=e1, de1=de1, e2=e2, dk1=dk1, dk2=dk2, k_bar=kb, zeta=zeta,
                           barrier_margin=_margins(q, bounds), f_hat=f_hat, breached=breached)
        return tau, diag

    def _e2_rate(self, q, dq, e2, dx2d) -> List[float]:
        n = self.n
        if self.e2_rate == "model" and self._tau_prev is not None:
            m_bar, c_bar, g_bar = self.drive.matrices(q, dq)
            tau_f = self.drive.friction(dq)
            mu = self.drive.gear_ratio
            rhs = [self._tau_prev[i] - g_bar[i] - mu[i] * tau_f[i] - sum(c_bar[i][j] * dq[j] for j in range(n))
                   for i in range(n)]
            ddq = solve(m_bar, rhs)
            return [ddq[i] - dx2d[i] for i in range(n)]
        if self._e2_prev is None:
            return [0.0] * n
        return [(e2[i] - self._e2_prev[i]) / self.dt for i in range(n)]

    def _adapt(self, h, e1, de1, dk1, dk2, kb, eta) -> None:
        """Eq. 17 by forward Euler over one period, P from eq. 37's closed-loop A."""
        n, q = self.n, self.q_diag
        zpb = [0.0] * n
        for j in range(n):
            a = dk2[j] * (dk1[j] + kb[j]) + eta[j]
            b = dk1[j] + dk2[j] + kb[j]
            _, p12, p22 = rbf.lyapunov_2x2(a, b, q[j], q[n + j])
            zpb[j] = p12 * e1[j] + p22 * de1[j]
        rate = rbf.weight_rate(h, zpb, self.psi)
        if not (_finite(zpb) and _finite(h)):
            return  # never let a bad sample corrupt the weights
        dt, leak, limit = self.dt, self.leakage * self.psi, self.weight_limit
        for k, row in enumerate(self.weights):
            rk = rate[k]
            for j in range(n):
                w = row[j] + dt * (rk[j] - leak * row[j])
                if limit > 0.0:
                    w = limit if w > limit else (-limit if w < -limit else w)  # projection onto the box
                row[j] = w

    def after_step(self, tau_sat):
        self._tau_prev = tau_sat


class Backstepping(Controller):
    """Conventional backstepping with fixed gains k1, k2 (no barrier, no network)."""

    name = "backstepping"

    def __init__(self, params: Dict, drive: Optional[Drive] = None) -> None:
        preset = params["backstepping.preset"]
        s1, s2 = surface_from_params(params, 1), surface_from_params(params, 2)
        if preset == "big":
            self.k1 = [d + a for d, a in zip(s1.delta, s1.alpha)]
            self.k2 = [d + a for d, a in zip(s2.delta, s2.alpha)]
        elif preset == "small":
            self.k1 = [d - x for d, x in zip(s1.delta, s1.xi)]
            self.k2 = [d - x for d, x in zip(s2.delta, s2.xi)]
        else:
            self.k1, self.k2 = list(params["backstepping.k1"]), list(params["backstepping.k2"])
        self.name = f"backstepping_{preset}"
        super().__init__(params, drive)

    def command(self, t, q, dq, ref, bounds):
        n = self.n
        e1 = [q[i] - ref.x_d[i] for i in range(n)]
        de1 = [dq[i] - ref.dx_d[i] for i in range(n)]
        x2d = [-self.k1[i] * e1[i] + ref.dx_d[i] for i in range(n)]
        e2 = [dq[i] - x2d[i] for i in range(n)]
        v = [-self.k2[i] * e2[i] + ref.ddx_d[i] - self.k1[i] * de1[i] - e1[i] for i in range(n)]
        tau = self._feedforward(q, dq, v)
        zeros = [0.0] * n
        return tau, Diagnostics(tau, e1, de1, e2, list(self.k1), list(self.k2), zeros, zeros,
                                _margins(q, bounds), zeros, False)


class SlidingMode(Controller):
    """SMC: s = de1 + lambda e1, v = ddx_d - lambda de1 - k s - rho sgn(s), model feedforward."""

    name = "smc"

    def __init__(self, params: Dict, drive: Optional[Drive] = None) -> None:
        self.lam = params["smc.lambda"]
        self.k = params["smc.k"]
        self.rho = params["smc.rho"]
        self.phi = params["smc.boundary_layer"]
        super().__init__(params, drive)

    def command(self, t, q, dq, ref, bounds):
        n = self.n
        e1 = [q[i] - ref.x_d[i] for i in range(n)]
        de1 = [dq[i] - ref.dx_d[i] for i in range(n)]
        s = [de1[i] + self.lam[i] * e1[i] for i in range(n)]
        if self.phi > 0.0:
            sw = [max(-1.0, min(1.0, si / self.phi)) for si in s]
        else:
            sw = [_sign(si) for si in s]
        v = [ref.ddx_d[i] - self.lam[i] * de1[i] - self.k[i] * s[i] - self.rho[i] * sw[i] for i in range(n)]
        tau = self._feedforward(q, dq, v)
        zeros = [0.0] * n
        return tau, Diagnostics(tau, e1, de1, s, zeros, zeros, zeros, zeros, _margins(q, bounds), zeros, False)


class PdGravity(Controller):
    """PD with gravity compensation: tau = -kp e1 - kd de1 + G_bar(q)."""

    name = "pd_gravity"

    def __init__(self, params: Dict, drive: Optional[Drive] = None) -> None:
        self.kp = params["pd.kp"]
        self.kd = params["pd.kd"]
        super().__init__(params, drive)

    def command(self, t, q, dq, ref, bounds):
        n = self.n
        e1 = [q[i] - ref.x_d[i] for i in range(n)]
        de1 = [dq[i] - ref.dx_d[i] for i in range(n)]
        mu = self.drive.gear_ratio
        g = self.drive.arm.gravity(q)
        tau = [-self.kp[i] * e1[i] - self.kd[i] * de1[i] + mu[i] * g[i] for i in range(n)]
        zeros = [0.0] * n
        return tau, Diagnostics(tau, e1, de1, zeros, zeros, zeros, zeros, zeros, _margins(q, bounds), zeros, False)


CONTROLLERS = {
    "blf_anbg": lambda p, d=None: BlfController(p, d, "switching", True, "blf_anbg"),
    "blf_gss": lambda p, d=None: BlfController(p, d, "switching", False, "blf_gss"),
    "blf_error_gain": lambda p, d=None: BlfController(p, d, "error", True, "blf_error_gain"),
    "blf_rate_gain": lambda p, d=None: BlfController(p, d, "rate", True, "blf_rate_gain"),
    "backstepping": Backstepping,
    "smc": SlidingMode,
    "pd_gravity": PdGravity,
}


def make_controller(params: Dict, name: Optional[str] = None, drive: Optional[Drive] = None) -> Controller:
    """Build the controller ``name`` (default ``controller.type``) from a validated block."""
    name = name or params["controller.type"]
    if name not in CONTROLLERS:
        raise ValueError(f"controller.type: {name!r} is not one of {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name](params, drive)
