"""BLF-ANBG (eqs 30-37) and the paper's baselines, compiled, behind one interface.

The kernel is :func:`control_step`: one control period of any controller for
any n, from a :class:`ControllerParams` (immutable) and a :class:`ControllerState`
(the adaptive state, arrays updated in place).  It writes the diagnostics into
an (11, n) array (rows ``TAU .. F_HAT``) and returns ``(fault, breached)``.
Torques are motor electromagnetic torques in N*m, like eq. 34; the output is
always finite and inside [tau_min, tau_max] (eq. 9).

:class:`Controller` is the Python face the nodes and tests use:
``step(t, q, dq, ref, bounds) -> ControlOutput``.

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

import math
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, NamedTuple, Optional, Sequence

import numpy as np

from blfanbg_ros.core import gains as G
from blfanbg_ros.core import plant as P
from blfanbg_ros.core import rbf
from blfanbg_ros.core import references as R
from blfanbg_ros.core.barrier import barrier_terms
from blfanbg_ros.core.jit import inlined, njit, njit_noalloc
from blfanbg_ros.core.references import BoundsSample, RefSample

BLF, BACKSTEPPING, SMC, PD = range(4)

# rows of the diagnostics array
TAU, TAU_SAT, E1, DE1, E2, DK1, DK2, K_BAR, ZETA, MARGIN, F_HAT = range(11)
DIAG_ROWS = 11

# faults (Diagnostics.fault)
OK, NON_FINITE_INPUT, NON_FINITE_COMMAND, NUMERIC_ERROR = range(4)
FAULTS = ("", "non-finite input", "non-finite command replaced", "numeric error")

# the adaptive state's flags
HAS_E2, HAS_X2D, HAS_TAU = range(3)


class ControllerParams(NamedTuple):
    kind: int                 # BLF, BACKSTEPPING, SMC or PD
    schedule: int             # gains.SWITCHING | ERROR | RATE (BLF)
    network: bool             # the RBF network on (BLF)
    surface1: np.ndarray      # (6, n) Table 2, surface 1 (gains.ALPHA .. SIGMA)
    surface2: np.ndarray      # (6, n) surface 2
    a: float                  # 1/s, eq. 32's constant
    barrier_floor: float      # 1, see barrier.py
    psi: float                # eq. 17's adaptation rate
    q_diag: np.ndarray        # (2n,) eq. 37's Q
    centers: np.ndarray       # (K,) eq. 15
    widths: np.ndarray        # (K,) eq. 15
    weight_limit: float       # N*m, box projection (0 = none)
    leakage: float            # 1/s, sigma-modification (0 = eq. 17 as printed)
    initial_weight: float     # N*m
    e2_model: bool            # de2 from the model (controller.e2_rate: model) or a backward difference
    x2d_backward: bool        # dx2d by backward difference (controller.x2d_rate) or eq. 35
    k1: np.ndarray            # (n,) 1/s, backstepping
    k2: np.ndarray            # (n,) 1/s
    smc_lambda: np.ndarray    # (n,) 1/s
    smc_k: np.ndarray         # (n,) 1/s
    smc_rho: np.ndarray       # (n,) rad/s^2
    smc_phi: float            # boundary layer (0 = sgn)
    kp: np.ndarray            # (n,) N*m/rad
    kd: np.ndarray            # (n,) N*m*s/rad
    dt: float                 # s, the control period
    drive: P.Drive            # the nominal model


class ControllerState(NamedTuple):
    """The adaptive state; arrays are updated in place by :func:`control_step`."""
    weights: np.ndarray   # (K, n) N*m, w_hat
    e2_prev: np.ndarray   # (n,) rad/s
    x2d_prev: np.ndarray  # (n,) rad/s
    tau_prev: np.ndarray  # (n,) N*m, the last saturated command
    flags: np.ndarray     # (3,) int64: HAS_E2, HAS_X2D, HAS_TAU


class ControllerWorkspace(NamedTuple):
    """Scratch arrays of one controller, so that no period allocates."""
    eta: np.ndarray    # (n,) 1/rad^2
    x2d: np.ndarray    # (n,) rad/s, eq. 30
    dx2d: np.ndarray   # (n,) rad/s^2
    de2: np.ndarray    # (n,) rad/s^2
    v: np.ndarray      # (n,) rad/s^2, the bracket of eq. 34
    ddq: np.ndarray    # (n,) rad/s^2
    ff: np.ndarray     # (n,) N*m
    zpb: np.ndarray    # (n,) z^T P B
    z: np.ndarray      # (2n,) [e1; de1]
    h: np.ndarray      # (K,) eq. 15
    dyn: P.Workspace   # the nominal model's scratch


@njit
def controller_workspace(n, neurons):
    """A ControllerWorkspace for n joints and K neurons (from Python or from compiled code)."""
    return ControllerWorkspace(np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                               np.empty(n), np.empty(n), np.empty(2 * n), np.empty(neurons), P.workspace(n))


@njit(inline="always")
def margins(q, sample, out):
    """barrier margin min(q - y_min, y_max - q) per joint (rad; < 0 is a violation)."""
    for i in range(q.shape[0]):
        out[i] = min(q[i] - sample[R.Y_MIN, i], sample[R.Y_MAX, i] - q[i])


@njit(inline="always")
def _all_finite(a):
    for v in a.flat:
        if not math.isfinite(v):
            return False
    return True


@njit(inline="always")
def blf_command(p, st, dt, q, dq, sample, diag, w):
    """Eqs 30-37: BLF-ANBG and its ablations over a period of dt s (the measured spacing of the states; p.dt is
    only the nominal).  Writes diag rows E1 .. F_HAT and TAU; returns breached."""
    n = q.shape[0]
    x_d, dx_d, ddx_d = sample[R.X_D], sample[R.DX_D], sample[R.DDX_D]
    e1, de1, e2 = diag[E1], diag[DE1], diag[E2]
    dk1, dk2, kb, zeta = diag[DK1], diag[DK2], diag[K_BAR], diag[ZETA]
    eta, x2d, dx2d, de2, v = w.eta, w.x2d, w.dx2d, w.de2, w.v
    y_min, dy_min, y_max, dy_max = sample[R.Y_MIN], sample[R.DY_MIN], sample[R.Y_MAX], sample[R.DY_MAX]
    surface1, surface2, schedule, a, floor = p.surface1, p.surface2, p.schedule, p.a, p.barrier_floor
    x2d_prev, e2_prev, flags = st.x2d_prev, st.e2_prev, st.flags
    breached = False
    for i in range(n):
        e1[i] = q[i] - x_d[i]
        de1[i] = dq[i] - dx_d[i]
    for i in range(n):
        _, _, zeta[i], eta[i], kb[i], b = barrier_terms(e1[i], x_d[i], dx_d[i], y_min[i], dy_min[i], y_max[i],
                                                        dy_max[i], a, floor)
        breached |= b
        dk1[i] = G.scheduled_gain(schedule, e1[i], de1[i], surface1, i)
        x2d[i] = -(dk1[i] + kb[i]) * e1[i] + dx_d[i]              # eq. 30
        e2[i] = dq[i] - x2d[i]
        if p.x2d_backward and flags[HAS_X2D]:
            dx2d[i] = (x2d[i] - x2d_prev[i]) / dt
        else:
            dx2d[i] = ddx_d[i] - (dk1[i] + kb[i]) * de1[i]         # eq. 35, gains frozen
    if p.e2_model and flags[HAS_TAU]:
        ddq = w.ddq
        P.drive_acceleration_into(p.drive, q, dq, st.tau_prev, w.dyn, ddq)
        for i in range(n):
            de2[i] = ddq[i] - dx2d[i]
    elif flags[HAS_E2]:
        for i in range(n):
            de2[i] = (e2[i] - e2_prev[i]) / dt
    else:
        for i in range(n):
            de2[i] = 0.0
    for i in range(n):
        dk2[i] = G.scheduled_gain(schedule, e2[i], de2[i], surface2, i)
        v[i] = -dk2[i] * e2[i] + dx2d[i] - eta[i] * e1[i]          # bracket of eq. 34
    f_hat = diag[F_HAT]
    z, h, ff, tau = w.z, w.h, w.ff, diag[TAU]
    if p.network:
        for i in range(n):
            z[i] = e1[i]
            z[n + i] = de1[i]
        rbf.activations_into(z, p.centers, p.widths, h)
        rbf.estimate_into(st.weights, h, f_hat)
    else:
        for i in range(n):
            f_hat[i] = 0.0
    P.model_torque_into(p.drive, q, dq, v, w.dyn, ff)
    for i in range(n):
        tau[i] = ff[i] - f_hat[i]                                   # eq. 34
    if p.network:
        adapt(p, st, w, dt, e1, de1, dk1, dk2, kb, eta)
    for i in range(n):
        e2_prev[i] = e2[i]
        x2d_prev[i] = x2d[i]
    flags[HAS_E2] = 1
    flags[HAS_X2D] = 1
    return breached


@njit(inline="always")
def adapt(p, st, w, dt, e1, de1, dk1, dk2, kb, eta):
    """Eq. 17 by forward Euler over one period of dt s, P from eq. 37's closed-loop A (per joint, closed form)."""
    n = e1.shape[0]
    zpb, h, q_diag = w.zpb, w.h, p.q_diag
    for j in range(n):
        a = dk2[j] * (dk1[j] + kb[j]) + eta[j]
        b = dk1[j] + dk2[j] + kb[j]
        _, p12, p22 = rbf.lyapunov_2x2(a, b, q_diag[j], q_diag[n + j])
        zpb[j] = p12 * e1[j] + p22 * de1[j]
    if not (_all_finite(zpb) and _all_finite(h)):
        return  # never let a bad sample corrupt the weights
    leak, limit, wt, psi = p.leakage * p.psi, p.weight_limit, st.weights, p.psi
    for k in range(wt.shape[0]):
        for j in range(n):
            x = wt[k, j] + dt * (rbf.weight_rate_entry(h, zpb, psi, k, j) - leak * wt[k, j])
            if limit > 0.0:
                x = limit if x > limit else (-limit if x < -limit else x)  # projection onto the box
            wt[k, j] = x


@njit(inline="always")
def backstepping_command(p, q, dq, sample, diag, w):
    """Conventional backstepping with fixed gains k1, k2 (no barrier, no network)."""
    n = q.shape[0]
    v, k1, k2 = w.v, p.k1, p.k2
    x_d, dx_d, ddx_d = sample[R.X_D], sample[R.DX_D], sample[R.DDX_D]
    for i in range(n):
        e1 = q[i] - x_d[i]
        de1 = dq[i] - dx_d[i]
        x2d = -k1[i] * e1 + dx_d[i]
        e2 = dq[i] - x2d
        v[i] = -k2[i] * e2 + ddx_d[i] - k1[i] * de1 - e1
        diag[E1, i], diag[DE1, i], diag[E2, i] = e1, de1, e2
        diag[DK1, i], diag[DK2, i] = k1[i], k2[i]
    P.model_torque_into(p.drive, q, dq, v, w.dyn, diag[TAU])


@njit(inline="always")
def smc_command(p, q, dq, sample, diag, w):
    """SMC: s = de1 + lambda e1, v = ddx_d - lambda de1 - k s - rho sgn(s), model feedforward."""
    n = q.shape[0]
    v, lam, k, rho, phi = w.v, p.smc_lambda, p.smc_k, p.smc_rho, p.smc_phi
    x_d, dx_d, ddx_d = sample[R.X_D], sample[R.DX_D], sample[R.DDX_D]
    for i in range(n):
        e1 = q[i] - x_d[i]
        de1 = dq[i] - dx_d[i]
        s = de1 + lam[i] * e1
        if phi > 0.0:
            sw = max(-1.0, min(1.0, s / phi))
        else:
            sw = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        v[i] = ddx_d[i] - lam[i] * de1 - k[i] * s - rho[i] * sw
        diag[E1, i], diag[DE1, i], diag[E2, i] = e1, de1, s
    P.model_torque_into(p.drive, q, dq, v, w.dyn, diag[TAU])


@njit(inline="always")
def pd_command(p, q, dq, sample, diag, w):
    """PD with gravity compensation: tau = -kp e1 - kd de1 + G_bar(q)."""
    P.drive_terms_into(p.drive, q, dq, w.dyn)
    g_bar, kp, kd, x_d, dx_d = w.dyn.g_bar, p.kp, p.kd, sample[R.X_D], sample[R.DX_D]
    for i in range(q.shape[0]):
        e1 = q[i] - x_d[i]
        de1 = dq[i] - dx_d[i]
        diag[TAU, i] = -kp[i] * e1 - kd[i] * de1 + g_bar[i]
        diag[E1, i], diag[DE1, i] = e1, de1


@njit_noalloc
def control_step(p, st, t, dt, q, dq, sample, diag, w):
    """One control period of dt s (the spacing of the states; ``p.dt`` for a fixed rate) for the state (q, dq)
    measured at t and the (7, n) trajectory sample.

    Non-finite inputs leave the adaptive state untouched and give the safe
    torque (0 clipped into the limits); a non-finite command from finite but
    extreme inputs is replaced entry by entry (+inf -> tau_max, -inf ->
    tau_min, nan -> safe).  Returns ``(fault, breached)``; diag[TAU_SAT] is
    what goes to the drive (eq. 9).  ``w`` is the controller's scratch.
    """
    diag[:] = 0.0
    margins(q, sample, diag[MARGIN])
    dr = p.drive
    if not (math.isfinite(t) and math.isfinite(dt) and dt > 0.0 and _all_finite(q) and _all_finite(dq)
            and _all_finite(sample)):
        P.safe_torque_into(dr, diag[TAU])
        P.safe_torque_into(dr, diag[TAU_SAT])
        for i in range(q.shape[0]):
            if not math.isfinite(diag[MARGIN, i]):
                diag[MARGIN, i] = 0.0
        return NON_FINITE_INPUT, False
    breached = False
    if p.kind == BLF:
        breached = blf_command(p, st, dt, q, dq, sample, diag, w)
    elif p.kind == BACKSTEPPING:
        backstepping_command(p, q, dq, sample, diag, w)
    elif p.kind == SMC:
        smc_command(p, q, dq, sample, diag, w)
    else:
        pd_command(p, q, dq, sample, diag, w)
    fault = OK
    tau, tau_sat, tau_min, tau_max = diag[TAU], diag[TAU_SAT], dr.tau_min, dr.tau_max
    for i in range(tau.shape[0]):
        v = tau[i]
        if not math.isfinite(v):
            tau[i] = tau_max[i] if v > 0 else (tau_min[i] if v < 0 else min(max(0.0, tau_min[i]), tau_max[i]))
            fault = NON_FINITE_COMMAND
    P.saturate_into(dr, tau, tau_sat)
    if p.kind == BLF:
        tau_prev = st.tau_prev
        for i in range(tau.shape[0]):
            tau_prev[i] = tau_sat[i]
        st.flags[HAS_TAU] = 1
    return fault, breached


# control_step as the offline closed loop calls it, once per step: compiled into the loop (core.jit.inlined)
control_step_inlined = inlined(control_step)


@njit
def controller_compute(p, st, traj, t, dt, q, dq, sample, diag):
    """Sample the reference and bounds at t into ``sample``, then :func:`control_step`, as the controller node
    calls it (its workspace is made here: cheaper than unboxing one from Python on every call)."""
    R.sample_trajectory(traj, t, sample)
    return control_step(p, st, t, dt, q, dq, sample, diag, controller_workspace(q.shape[0], p.centers.shape[0]))


# ---------------------------------------------------------------- the Python face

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
    fault: str = ""             # non-empty when the step fell back to a safe torque (see control_step)


@dataclass
class ControlOutput:
    tau_sat: List[float]        # N*m, eq. 9, what is sent to the drive
    diag: Diagnostics


def diagnostics_of(diag: np.ndarray, fault: int, breached: bool) -> ControlOutput:
    rows = diag.tolist()
    return ControlOutput(rows[TAU_SAT], Diagnostics(rows[TAU], rows[E1], rows[DE1], rows[E2], rows[DK1], rows[DK2],
                                                    rows[K_BAR], rows[ZETA], rows[MARGIN], rows[F_HAT],
                                                    bool(breached), FAULTS[fault]))


# name -> (kind, schedule, network)
CONTROLLERS = {
    "blf_anbg": (BLF, G.SWITCHING, True),
    "blf_gss": (BLF, G.SWITCHING, False),
    "blf_error_gain": (BLF, G.ERROR, True),
    "blf_rate_gain": (BLF, G.RATE, True),
    "backstepping": (BACKSTEPPING, G.SWITCHING, False),
    "smc": (SMC, G.SWITCHING, False),
    "pd_gravity": (PD, G.SWITCHING, False),
}


def _vec(v) -> np.ndarray:
    a = np.array(v, dtype=np.float64)
    a.setflags(write=False)
    return a


def controller_params(params: Dict, name: str, drive: Optional[P.Drive] = None) -> ControllerParams:
    """The compiled controller's parameters from a validated ``blfanbg_controller`` block."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller.type: {name!r} is not one of {', '.join(CONTROLLERS)}")
    kind, schedule, network = CONTROLLERS[name]
    drive = drive if drive is not None else P.drive_from_params(params)
    s1, s2 = G.surface_from_params(params, 1), G.surface_from_params(params, 2)
    preset = params["backstepping.preset"]
    if preset == "big":
        k1, k2 = s1[G.DELTA] + s1[G.ALPHA], s2[G.DELTA] + s2[G.ALPHA]
    elif preset == "small":
        k1, k2 = s1[G.DELTA] - s1[G.XI], s2[G.DELTA] - s2[G.XI]
    else:
        k1, k2 = params["backstepping.k1"], params["backstepping.k2"]
    return ControllerParams(
        kind, schedule, network, _vec(s1), _vec(s2), float(params["blf.a"]), float(params["blf.barrier_floor"]),
        float(params["network.psi"]), _vec(params["network.q_diag"]), _vec(params["network.centers"]),
        _vec(params["network.widths"]), float(params["network.weight_limit"]), float(params["network.leakage"]),
        float(params["network.initial_weight"]), params["controller.e2_rate"] == "model",
        params["controller.x2d_rate"] == "backward_difference", _vec(k1), _vec(k2), _vec(params["smc.lambda"]),
        _vec(params["smc.k"]), _vec(params["smc.rho"]), float(params["smc.boundary_layer"]), _vec(params["pd.kp"]),
        _vec(params["pd.kd"]), float(params["dt"]), drive)


def initial_state(p: ControllerParams) -> ControllerState:
    n, k = p.drive.gear_ratio.shape[0], p.centers.shape[0]
    return ControllerState(np.full((k, n), p.initial_weight), np.zeros(n), np.zeros(n), np.zeros(n),
                           np.zeros(3, dtype=np.int64))


STATE_FIELDS = ("weights", "e2_prev", "x2d_prev", "tau_prev", "flags")


class Controller:
    """One controller: compiled parameters, adaptive state, and the interface the nodes use."""

    def __init__(self, params: Dict, name: Optional[str] = None, drive: Optional[P.Drive] = None) -> None:
        name = name or params["controller.type"]
        self.params = params
        self.kernel = controller_params(params, name, drive)
        self.drive = self.kernel.drive
        self.n = int(self.drive.gear_ratio.shape[0])
        self.dt = float(params["dt"])  # s
        self.name = f"backstepping_{params['backstepping.preset']}" if name == "backstepping" else name
        self.has_network = self.kernel.network
        self._diag = np.zeros((DIAG_ROWS, self.n))
        self.work = controller_workspace(self.n, int(self.kernel.centers.shape[0]))
        self.reset()

    def reset(self) -> None:
        """Back to the initial adaptive state (network weights included)."""
        self.state = initial_state(self.kernel)

    def reset_network(self) -> None:
        """Set w_hat back to network.initial_weight (the nodes expose this as a service)."""
        self.state.weights[:] = self.kernel.initial_weight

    @property
    def weights(self) -> Optional[List[List[float]]]:
        """w_hat (neurons x joints, N*m) as lists, or None for a controller without a network."""
        return self.state.weights.tolist() if self.kernel.kind == BLF else None

    def network_estimate(self, e1: Sequence[float], de1: Sequence[float]) -> List[float]:
        """f_hat of eq. 16 at z = [e1; de1] with the current weights (zeros without the network)."""
        if not self.has_network:
            return [0.0] * self.n
        z = np.concatenate([np.asarray(e1, dtype=np.float64), np.asarray(de1, dtype=np.float64)])
        return rbf.estimate(self.state.weights, rbf.activations(z, self.kernel.centers, self.kernel.widths)).tolist()

    def forget_rates(self) -> None:
        """Drop the previous e2 and x2d (their backward differences restart), keeping the weights."""
        self.state.flags[HAS_E2] = 0
        self.state.flags[HAS_X2D] = 0

    def state_dict(self) -> Dict[str, Any]:
        """A copy of the adaptive state (network weights, previous e2 / x2d / torque, flags) as lists."""
        return {name: getattr(self.state, name).tolist() for name in STATE_FIELDS}

    def load_state(self, state: Mapping[str, Any]) -> None:
        """Continue from ``state_dict()`` of a controller of the same kind and size."""
        unknown = set(state) - set(STATE_FIELDS)
        if unknown:
            raise ValueError(f"load_state: {self.name} has no state {sorted(unknown)}")
        for name, value in state.items():
            target = getattr(self.state, name)
            if np.shape(value) != target.shape:
                raise ValueError(f"load_state: {name} must be {' x '.join(map(str, target.shape))}"
                                 + (" (neurons x joints)" if name == "weights" else ""))
        for name, value in state.items():
            getattr(self.state, name)[...] = np.asarray(value, dtype=getattr(self.state, name).dtype)

    def step_sample(self, t: float, q, dq, sample: np.ndarray, dt: Optional[float] = None) -> ControlOutput:
        """One control period (of dt s, default the nominal ``dt``) on a (7, n) trajectory sample (references.X_D .. DY_MAX)."""
        q = np.asarray(q, dtype=np.float64)
        dq = np.asarray(dq, dtype=np.float64)
        try:
            fault, breached = control_step(self.kernel, self.state, float(t), self.dt if dt is None else float(dt), q, dq,
                                           sample, self._diag, self.work)
        except (ArithmeticError, ValueError):  # only without the compiler: math.cos(inf) raises in Python
            return self._numeric_error(q, sample)
        return diagnostics_of(self._diag, fault, breached)

    def step(self, t: float, q: Sequence[float], dq: Sequence[float], ref: RefSample,
             bounds: BoundsSample) -> ControlOutput:
        """One control period.  The output is always finite and inside [tau_min, tau_max]; see control_step."""
        return self.step_sample(t, q, dq, R.join_sample(ref, bounds))

    def _numeric_error(self, q, sample) -> ControlOutput:
        diag = np.zeros((DIAG_ROWS, self.n))
        safe = P.safe_torque(self.drive)
        diag[TAU] = safe
        diag[TAU_SAT] = safe
        with np.errstate(invalid="ignore"):
            m = np.minimum(q - sample[R.Y_MIN], sample[R.Y_MAX] - q)
        diag[MARGIN] = np.where(np.isfinite(m), m, 0.0)
        return diagnostics_of(diag, NUMERIC_ERROR, False)


def make_controller(params: Dict, name: Optional[str] = None, drive: Optional[P.Drive] = None) -> Controller:
    """Build the controller ``name`` (default ``controller.type``) from a validated block."""
    return Controller(params, name, drive)
