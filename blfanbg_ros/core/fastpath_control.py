"""Fast path: the 2-DOF controllers and the 2-DOF RK4 plant step fused into scalar code.

The readable path (controllers.py, plant.py, integrator.py) stays the
reference.  What this module adds, for ``arm.model == two_link`` only:

* :func:`make_fast_controller` -- the BLF family (``blf_anbg``, ``blf_gss``,
  ``blf_error_gain``, ``blf_rate_gain``) and the baselines (``backstepping``,
  ``smc``, ``pd_gravity``) as one closure per controller: every constant bound
  once, eqs 18-21, 22-33, 30, 34-35, 15-17 and 51 written out for two joints,
  no intermediate lists, dataclasses or generator expressions.  Same interface
  as :class:`controllers.Controller` (``step``, ``reset``, ``reset_network``,
  ``weights``, ``name``, ``n``, ``drive``, ``params``), same
  :class:`controllers.Diagnostics`, same guards (non-finite input, numeric
  error, non-finite command), same state updates.
* :func:`fast_rk4_two_link` -- ``integrator.rk4_step`` over
  ``fastpath.two_link_dynamics`` as one function: the four stages of eq. 8
  with eq. 51 written out, no lists between the stages.

Equality, not closeness, is the design rule: every floating-point operation
of the readable path is performed on the same operands in the same order
(constants are folded only where Python's left-to-right evaluation makes the
fold exact, e.g. ``2/pi * alpha`` in eq. 18, never ``x / b`` -> ``x * (1/b)``),
and every operation that can raise in the readable path (``cos``/``sin`` of
an overflowed angle, a division by an exact zero) is performed here too, so a
run takes the same branch and the same fault.  test/test_fastpath_control.py
checks the closed loops on every shipped 2-DOF config and every controller for
exact equality of every recorded series.  The only representational
difference is the sign of a zero weight in one corner (eq. 17 without leakage
and with the projection on drops ``- 0.0 * w``); signed zeros compare equal
and no operation on this path depends on the sign of a zero.  Even the
``0.0 +`` that ``sum()`` starts from is kept.

Anything the fast path does not know (another arm, another controller name, an
option value added to the schema later) gives ``None``, and callers use the
readable path.
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional

from blfanbg_ros.core.barrier import WIDTH_FLOOR
from blfanbg_ros.core.controllers import Controller, ControlOutput, Diagnostics, _finite, _margins
from blfanbg_ros.core.gains import TWO_OVER_PI, surface_from_params
from blfanbg_ros.core.models import TwoLinkArm
from blfanbg_ros.core.plant import Drive, drive_from_params

BLF_NAMES = {  # name -> (gain schedule, network)
    "blf_anbg": ("switching", True),
    "blf_gss": ("switching", False),
    "blf_error_gain": ("error", True),
    "blf_rate_gain": ("rate", True),
}
BASELINE_NAMES = ("backstepping", "smc", "pd_gravity")
SUPPORTED = tuple(BLF_NAMES) + BASELINE_NAMES
_E2_RATES = ("backward_difference", "model")
_X2D_RATES = ("frozen_gain", "backward_difference")
_PRESETS = ("big", "small", "custom")


class FastController(Controller):
    """A :class:`controllers.Controller` whose ``step`` is a fused 2-DOF closure.

    ``step``, ``reset`` and ``reset_network`` are instance attributes set by the
    builder; ``weights`` reads (and, on assignment, replaces) the closure's
    K x 2 weight matrix, the same list-of-lists the readable controller keeps.
    """

    fast = True

    def __init__(self, params: Dict, drive: Drive, name: str, build) -> None:
        self.name = name
        self._get_weights = lambda: []
        self._set_weights = None
        self.params = params
        self.drive = drive
        self.n = drive.n
        self.dt = params["dt"]  # s
        build(self)  # installs step / reset / reset_network and the weight accessors
        self.reset()

    _stateful = False  # the BLF family keeps state (weights, previous e2, x2d and tau_sat)

    @property
    def state_attributes(self):
        return ("weights", "_e2_prev", "_x2d_prev", "_tau_prev") if self._stateful else ()

    @property
    def weights(self) -> List[List[float]]:
        return self._get_weights()

    @weights.setter
    def weights(self, value) -> None:
        if self._set_weights is None:
            raise AttributeError(f"{self.name} has no network weights")
        self._set_weights(value)

    # The readable BlfController's memories, under its attribute names (lists or None), so
    # state_dict() / load_state() (a retuned controller keeps its state) work on this class too.
    _e2_prev = property(lambda self: self._get_memory("e2"), lambda self, v: self._set_memory("e2", v))
    _x2d_prev = property(lambda self: self._get_memory("x2d"), lambda self, v: self._set_memory("x2d", v))
    _tau_prev = property(lambda self: self._get_memory("tau"), lambda self, v: self._set_memory("tau", v))

    def reset(self) -> None:  # replaced per instance by the builder's closure
        pass

    def reset_network(self) -> None:  # replaced per instance for the BLF family
        pass

    def command(self, t, q, dq, ref, bounds):  # pragma: no cover - the fused step does not use it
        raise NotImplementedError("the fast controller computes in step()")


def applicable(params: Dict, name: Optional[str] = None, drive: Optional[Drive] = None) -> bool:
    """True when :func:`make_fast_controller` would build a fast controller for these params."""
    name = name or params.get("controller.type")
    if params.get("arm.model") != "two_link" or len(params.get("joints", ())) != 2:
        return False
    if drive is not None and not isinstance(drive.arm, TwoLinkArm):
        return False
    if name in BLF_NAMES:
        if params.get("controller.e2_rate") not in _E2_RATES or params.get("controller.x2d_rate") not in _X2D_RATES:
            return False
        # the fused network update needs every b_k^2 finite and > 0 (then h_k is in [0, 1] for any
        # finite input and eq. 15 cannot raise) and finite initial weights
        widths_ok = all(0.0 < b * b < math.inf for b in params.get("network.widths", ()))
        return widths_ok and math.isfinite(params.get("network.initial_weight", math.nan))
    if name == "backstepping":
        return params.get("backstepping.preset") in _PRESETS
    return name in BASELINE_NAMES


def make_fast_controller(params: Dict, name: Optional[str] = None,
                         drive: Optional[Drive] = None) -> Optional[Controller]:
    """The fused controller ``name`` (default ``controller.type``) for a validated block, or None.

    None means "not applicable" (not a two_link arm, a controller or option this
    module does not implement); callers then use ``controllers.make_controller``.
    """
    name = name or params.get("controller.type")
    if not applicable(params, name, drive):
        return None
    drive = drive if drive is not None else drive_from_params(params)
    if name in BLF_NAMES:
        schedule, network = BLF_NAMES[name]
        return FastController(params, drive, name, lambda c: _build_blf(c, schedule, network))
    if name == "backstepping":
        return FastController(params, drive, f"backstepping_{params['backstepping.preset']}", _build_backstepping)
    if name == "smc":
        return FastController(params, drive, "smc", _build_smc)
    return FastController(params, drive, "pd_gravity", _build_pd)


# ----------------------------------------------------------------------------- shared pieces

def _model_constants(drive: Drive):
    """Constants of drive.matrices / drive.friction for the two-link arm, folded exactly.

    ``TwoLinkArm.mass_matrix`` evaluates ``m1*l1*l1 + m2*l1*l1 + m2*l2*l2 + 2.0*m2*l1*l2*c2``
    left to right, so the first three products and their sum are constants, and so on.
    """
    arm = drive.arm
    m1, m2, l1, l2, g = arm.m1, arm.m2, arm.l1, arm.l2, arm.g
    mu1, mu2 = drive.gear_ratio
    jm1, jm2 = drive.rotor_inertia
    rd = drive.damping_gain()
    return dict(
        a11=m1 * l1 * l1 + m2 * l1 * l1 + m2 * l2 * l2,  # M11 without the cos term
        b2=2.0 * m2 * l1 * l2,                           # M11 cos coefficient
        a22=m2 * l2 * l2,                                # M22, and M12 without the cos term
        b=m2 * l1 * l2,                                  # M12 cos coefficient, h = b sin(q2)
        k1=m1 * l1 * g, k2=m2 * l1 * g, k3=m2 * l2 * g,  # G1 = k1 c1 + k2 c1 + k3 c12, G2 = k3 c12
        mu1=mu1, mu2=mu2,
        j1=jm1 / mu1, j2=jm2 / mu2,                      # J_m / mu
        r1=rd[0] * drive.motor_damping[0],               # added to C_bar[0][0]
        c11=mu2 * 0.0 + rd[1] * drive.motor_damping[1],  # C_bar[1][1] = mu2 * 0.0 + r2
        rf1=drive.viscous[0], rf2=drive.viscous[1],
        fc1=drive.coulomb[0], fc2=drive.coulomb[1],
        vs=drive.sign_smoothing,
        lo1=drive.tau_min[0], lo2=drive.tau_min[1], hi1=drive.tau_max[0], hi2=drive.tau_max[1],
    )


def _safe_value(lo: float, hi: float) -> float:
    return min(max(0.0, lo), hi)


def _slow_input_check(t, q, dq, ref, bounds) -> bool:
    """The readable Controller.step input test, for the rare case the quick sum test fails."""
    return (math.isfinite(t) and _finite(q) and _finite(dq) and _finite(ref.x_d) and _finite(ref.dx_d)
            and _finite(ref.ddx_d) and _finite(bounds.y_min) and _finite(bounds.y_max)
            and _finite(bounds.dy_min) and _finite(bounds.dy_max))


def _make_safe_output(safe1: float, safe2: float):
    def safe_output(q, bounds, fault: str) -> ControlOutput:
        """Controller._safe_output for n = 2."""
        tau = [safe1, safe2]
        zeros = [0.0, 0.0]
        margins = [m if math.isfinite(m) else 0.0 for m in _margins(q, bounds)]
        return ControlOutput(tau, Diagnostics(list(tau), zeros, zeros, zeros, zeros, zeros, zeros, zeros,
                                              margins, zeros, False, fault))
    return safe_output


def _make_replace(lo1, hi1, lo2, hi2, safe1, safe2):
    def replace(tau1: float, tau2: float):
        """Controller.step's entry-by-entry replacement of a non-finite command."""
        isfinite = math.isfinite
        if not isfinite(tau1):
            tau1 = hi1 if tau1 > 0 else (lo1 if tau1 < 0 else safe1)
        if not isfinite(tau2):
            tau2 = hi2 if tau2 > 0 else (lo2 if tau2 < 0 else safe2)
        return tau1, tau2
    return replace


# ----------------------------------------------------------------------------- BLF family

def _build_blf(ctl: FastController, schedule: str, use_network: bool) -> None:
    p, drive = ctl.params, ctl.drive
    if schedule not in ("switching", "error", "rate"):
        raise ValueError(f"unknown gain schedule {schedule!r}")
    sw_sched, err_sched = schedule == "switching", schedule == "error"
    mc = _model_constants(drive)
    a11, b2, a22, bc = mc["a11"], mc["b2"], mc["a22"], mc["b"]
    gk1, gk2, gk3 = mc["k1"], mc["k2"], mc["k3"]
    mu1, mu2, j1, j2, r1, c11 = mc["mu1"], mc["mu2"], mc["j1"], mc["j2"], mc["r1"], mc["c11"]
    mb11 = mu2 * a22 + j2  # M_bar[1][1] does not depend on q
    rf1, rf2, fc1, fc2, vs = mc["rf1"], mc["rf2"], mc["fc1"], mc["fc2"], mc["vs"]
    smooth = vs > 0.0
    lo1, lo2, hi1, hi2 = mc["lo1"], mc["lo2"], mc["hi1"], mc["hi2"]
    safe1, safe2 = _safe_value(lo1, hi1), _safe_value(lo2, hi2)
    safe_output = _make_safe_output(safe1, safe2)
    replace = _make_replace(lo1, hi1, lo2, hi2, safe1, safe2)

    s1, s2 = surface_from_params(p, 1), surface_from_params(p, 2)
    # eq. 18: 2/pi * alpha * atan(u^2) + delta (2/pi * alpha folded); eq. 19: delta - 2/pi * xi * atan(u^2)
    A1a, A1b = TWO_OVER_PI * s1.alpha[0], TWO_OVER_PI * s1.alpha[1]
    B1a, B1b = s1.beta
    D1a, D1b = s1.delta
    X1a, X1b = TWO_OVER_PI * s1.xi[0], TWO_OVER_PI * s1.xi[1]
    Z1a, Z1b = s1.zeta
    S1a, S1b = s1.sigma
    A2a, A2b = TWO_OVER_PI * s2.alpha[0], TWO_OVER_PI * s2.alpha[1]
    B2a, B2b = s2.beta
    D2a, D2b = s2.delta
    X2a, X2b = TWO_OVER_PI * s2.xi[0], TWO_OVER_PI * s2.xi[1]
    Z2a, Z2b = s2.zeta
    S2a, S2b = s2.sigma

    a_bar = p["blf.a"]
    floor = p["blf.barrier_floor"]
    WF = WIDTH_FLOOR
    dt = p["dt"]
    model_rate = p["controller.e2_rate"] == "model"
    x2d_bd = p["controller.x2d_rate"] == "backward_difference"
    psi = p["network.psi"]
    qd = tuple(p["network.q_diag"])
    q1a, q1b = qd[0], qd[1]                 # weights on e1 (joints 1, 2)
    hq2a, hq2b = 0.5 * qd[2], 0.5 * qd[3]   # 0.5 * weight on de1, as in rbf.lyapunov_2x2
    centers = tuple(p["network.centers"])
    bbs = tuple(b * b for b in p["network.widths"])
    neurons = tuple(zip(centers, bbs))
    K = len(centers)
    leak = p["network.leakage"] * psi
    limit = p["network.weight_limit"]
    clip = limit > 0.0
    # eq. 17 without the leakage term when it is 0: w + dt (r - 0.0 w) == w + dt r for finite w (up to
    # the sign of a zero), and the weights stay finite when they are projected onto the box
    leaky = leak != 0.0 or not clip
    nlimit = -limit
    exp, atan, sqrt, cos, sin, tanh = math.exp, math.atan, math.sqrt, math.cos, math.sin, math.tanh

    # state: previous e2, x2d and tau_sat (None = first step), network weights (K x 2)
    e2p1 = e2p2 = x2dp1 = x2dp2 = tp1 = tp2 = 0.0
    have_e2 = have_x2d = have_tau = False
    W: List[List[float]] = []

    def reset_network() -> None:
        """Set w_hat back to network.initial_weight."""
        nonlocal W
        w0 = ctl.params["network.initial_weight"]
        W = [[w0] * 2 for _ in centers]

    def reset() -> None:
        nonlocal have_e2, have_x2d, have_tau
        reset_network()
        have_e2 = have_x2d = have_tau = False

    def get_weights():
        return W

    def set_weights(value) -> None:
        """Replace w_hat (K x 2, finite: the fast update relies on finite weights)."""
        nonlocal W
        rows = [[float(v) for v in row] for row in value]
        if len(rows) != K or any(len(r) != 2 for r in rows):
            raise ValueError(f"weights: expected {K} x 2, got {len(rows)} rows")
        if not all(math.isfinite(v) for r in rows for v in r):
            raise ValueError("weights: every entry must be finite")
        W = rows

    def step(t, q, dq, ref, bounds) -> ControlOutput:
        nonlocal e2p1, e2p2, x2dp1, x2dp2, tp1, tp2, have_e2, have_x2d, have_tau
        qa, qb = q
        dqa, dqb = dq
        xda, xdb = ref.x_d
        dxda, dxdb = ref.dx_d
        ddxa, ddxb = ref.ddx_d
        lwa, lwb = bounds.y_min
        dlwa, dlwb = bounds.dy_min
        upa, upb = bounds.y_max
        dupa, dupb = bounds.dy_max
        # Controller.step's input guard: one sum is finite iff every term is (or it overflowed)
        chk = (t + qa + qb + dqa + dqb + xda + xdb + dxda + dxdb + ddxa + ddxb + lwa + lwb + dlwa + dlwb
               + upa + upb + dupa + dupb)
        if chk - chk != 0.0 and not _slow_input_check(t, q, dq, ref, bounds):
            return safe_output(q, bounds, "non-finite input")
        try:
            e1a = qa - xda
            e1b = qb - xdb
            de1a = dqa - dxda
            de1b = dqb - dxdb
            # ---- joint 1: barrier (eqs 22-33, barrier.barrier_state) and surface-1 gain
            y_a = xda - lwa
            dy_a = dxda - dlwa
            y_b = upa - xda
            dy_b = dupa - dxda
            breached = y_a <= 0.0 or y_b <= 0.0 or not (-y_a < e1a < y_b)
            ya = WF if WF > y_a else y_a
            yb = WF if WF > y_b else y_b
            if e1a > 0.0:
                zta = e1a / yb
                y = yb
            else:
                zta = e1a / ya
                y = ya
            den = y * y - e1a * e1a
            fl = floor * y * y
            etaa = 1.0 / (fl if fl > den else den)
            ra = dy_a / ya
            rb = dy_b / yb
            kba = sqrt(ra * ra + rb * rb) + a_bar
            # ---- joint 2
            y_a = xdb - lwb
            dy_a = dxdb - dlwb
            y_b = upb - xdb
            dy_b = dupb - dxdb
            breached = breached or y_a <= 0.0 or y_b <= 0.0 or not (-y_a < e1b < y_b)
            ya = WF if WF > y_a else y_a
            yb = WF if WF > y_b else y_b
            if e1b > 0.0:
                ztb = e1b / yb
                y = yb
            else:
                ztb = e1b / ya
                y = ya
            den = y * y - e1b * e1b
            fl = floor * y * y
            etab = 1.0 / (fl if fl > den else den)
            ra = dy_a / ya
            rb = dy_b / yb
            kbb = sqrt(ra * ra + rb * rb) + a_bar
            # ---- surface-1 gains (eqs 18-21)
            if sw_sched:
                u = e1a / S1a
                f = 1.0 - exp(-u * u)
                u = e1a / B1a
                ue = de1a / Z1a
                dk1a = f * (A1a * atan(u * u) + D1a) + (1.0 - f) * (D1a - X1a * atan(ue * ue))
                u = e1b / S1b
                f = 1.0 - exp(-u * u)
                u = e1b / B1b
                ue = de1b / Z1b
                dk1b = f * (A1b * atan(u * u) + D1b) + (1.0 - f) * (D1b - X1b * atan(ue * ue))
            elif err_sched:
                u = e1a / B1a
                dk1a = A1a * atan(u * u) + D1a
                u = e1b / B1b
                dk1b = A1b * atan(u * u) + D1b
            else:
                u = de1a / Z1a
                dk1a = D1a - X1a * atan(u * u)
                u = de1b / Z1b
                dk1b = D1b - X1b * atan(u * u)
            # ---- eq. 30, e2, dx2d (eq. 35 or a backward difference)
            ga = dk1a + kba
            gb = dk1b + kbb
            x2da = -ga * e1a + dxda
            x2db = -gb * e1b + dxdb
            e2a = dqa - x2da
            e2b = dqb - x2db
            if x2d_bd and have_x2d:
                dx2da = (x2da - x2dp1) / dt
                dx2db = (x2db - x2dp2) / dt
            else:
                dx2da = ddxa - ga * de1a
                dx2db = ddxb - gb * de1b
            # ---- nominal model (drive.matrices, drive.friction), eq. 51
            c2 = cos(qb)
            m12 = a22 + bc * c2
            mb00 = mu1 * (a11 + b2 * c2) + j1
            mb01 = mu1 * m12
            mb10 = mu2 * m12
            h = bc * sin(qb)
            cb00 = mu1 * (-h * dqb) + r1
            cb01 = mu1 * (-h * dqa - h * dqb)
            cb10 = mu2 * (h * dqa)
            c1 = cos(qa)
            c12 = cos(qa + qb)
            gba = mu1 * (gk1 * c1 + gk2 * c1 + gk3 * c12)
            gbb = mu2 * (gk3 * c12)
            if smooth:
                tfa = rf1 * dqa + fc1 * tanh(dqa / vs)
                tfb = rf2 * dqb + fc2 * tanh(dqb / vs)
            else:
                tfa = rf1 * dqa + fc1 * (1.0 if dqa > 0.0 else (-1.0 if dqa < 0.0 else 0.0))
                tfb = rf2 * dqb + fc2 * (1.0 if dqb > 0.0 else (-1.0 if dqb < 0.0 else 0.0))
            # ---- de2 (controller.e2_rate)
            if model_rate and have_tau:
                rha = tp1 - gba - mu1 * tfa - (0.0 + cb00 * dqa + cb01 * dqb)
                rhb = tp2 - gbb - mu2 * tfb - (0.0 + cb10 * dqa + c11 * dqb)
                det = mb00 * mb11 - mb01 * mb10
                de2a = (mb11 * rha - mb01 * rhb) / det - dx2da
                de2b = (mb00 * rhb - mb10 * rha) / det - dx2db
            elif have_e2:
                de2a = (e2a - e2p1) / dt
                de2b = (e2b - e2p2) / dt
            else:
                de2a = de2b = 0.0
            # ---- surface-2 gains and the bracket of eq. 34
            if sw_sched:
                u = e2a / S2a
                f = 1.0 - exp(-u * u)
                u = e2a / B2a
                ue = de2a / Z2a
                dk2a = f * (A2a * atan(u * u) + D2a) + (1.0 - f) * (D2a - X2a * atan(ue * ue))
                u = e2b / S2b
                f = 1.0 - exp(-u * u)
                u = e2b / B2b
                ue = de2b / Z2b
                dk2b = f * (A2b * atan(u * u) + D2b) + (1.0 - f) * (D2b - X2b * atan(ue * ue))
            elif err_sched:
                u = e2a / B2a
                dk2a = A2a * atan(u * u) + D2a
                u = e2b / B2b
                dk2b = A2b * atan(u * u) + D2b
            else:
                u = de2a / Z2a
                dk2a = D2a - X2a * atan(u * u)
                u = de2b / Z2b
                dk2b = D2b - X2b * atan(u * u)
            va = -dk2a * e2a + dx2da - etaa * e1a
            vb = -dk2b * e2b + dx2db - etab * e1b
            # ---- eq. 34: M_bar v + C_bar dq + G_bar + mu tau_f - f_hat
            # sum() over j starts from 0.0: kept, so that even the sign of a zero is the readable one
            taua = 0.0 + (mb00 * va + cb00 * dqa) + (mb01 * vb + cb01 * dqb) + gba + mu1 * tfa
            taub = 0.0 + (mb10 * va + cb10 * dqa) + (mb11 * vb + c11 * dqb) + gbb + mu2 * tfb
            if use_network:
                # eq. 37's P per joint (rbf.lyapunov_2x2) and z^T P B; first, so that nothing
                # can raise once the weights start to move
                p12 = q1a / (2.0 * (dk2a * ga + etaa))
                zpba = p12 * e1a + (p12 + hq2a) / (dk1a + dk2a + kba) * de1a
                p12 = q1b / (2.0 * (dk2b * gb + etab))
                zpbb = p12 * e1b + (p12 + hq2b) / (dk1b + dk2b + kbb) * de1b
                # eq. 15 on z = [e1; de1] and eq. 16 with the old weights, then eq. 17 by forward
                # Euler.  The inputs are finite here, so each d2 is finite or +inf and each h_k is
                # in [0, 1] (widths are checked finite at build time): the readable path's
                # "h finite" test always passes and only z^T P B can stop the update.
                fha = fhb = 0.0
                if zpba - zpba == 0.0 and zpbb - zpbb == 0.0:
                    for (c, bb), row in zip(neurons, W):
                        d = e1a - c
                        d2 = d * d
                        d = e1b - c
                        d2 += d * d
                        d = de1a - c
                        d2 += d * d
                        d = de1b - c
                        d2 += d * d
                        hk = exp(-d2 / bb)
                        ph = psi * hk
                        w = row[0]
                        fha += w * hk
                        if leaky:
                            w = w + dt * (ph * zpba - leak * w)
                        else:
                            w = w + dt * (ph * zpba)
                        if clip:
                            w = limit if w > limit else (nlimit if w < nlimit else w)
                        row[0] = w
                        w = row[1]
                        fhb += w * hk
                        if leaky:
                            w = w + dt * (ph * zpbb - leak * w)
                        else:
                            w = w + dt * (ph * zpbb)
                        if clip:
                            w = limit if w > limit else (nlimit if w < nlimit else w)
                        row[1] = w
                else:  # never let a bad sample corrupt the weights
                    for (c, bb), row in zip(neurons, W):
                        d = e1a - c
                        d2 = d * d
                        d = e1b - c
                        d2 += d * d
                        d = de1a - c
                        d2 += d * d
                        d = de1b - c
                        d2 += d * d
                        hk = exp(-d2 / bb)
                        fha += row[0] * hk
                        fhb += row[1] * hk
                taua = taua - fha
                taub = taub - fhb
                fhat = [fha, fhb]
            else:
                fhat = [0.0, 0.0]
        except (ArithmeticError, ValueError):  # e.g. cos(inf) from finite but absurd angles
            return safe_output(q, bounds, "numeric error")
        e2p1, e2p2, x2dp1, x2dp2 = e2a, e2b, x2da, x2db
        have_e2 = have_x2d = True
        ma = qa - lwa
        mb = upa - qa
        marg1 = mb if mb < ma else ma
        ma = qb - lwb
        mb = upb - qb
        marg2 = mb if mb < ma else ma
        diag = Diagnostics([taua, taub], [e1a, e1b], [de1a, de1b], [e2a, e2b], [dk1a, dk1b], [dk2a, dk2b],
                           [kba, kbb], [zta, ztb], [marg1, marg2], fhat, breached)
        if taua - taua != 0.0 or taub - taub != 0.0:
            taua, taub = replace(taua, taub)
            diag.tau = [taua, taub]
            diag.fault = "non-finite command replaced"
        # eq. 9 (Drive.saturate)
        tp1 = hi1 if taua >= hi1 else (lo1 if taua <= lo1 else (taua if taua == taua else safe1))
        tp2 = hi2 if taub >= hi2 else (lo2 if taub <= lo2 else (taub if taub == taub else safe2))
        have_tau = True
        return ControlOutput([tp1, tp2], diag)

    def get_memory(which):
        if which == "e2":
            return [e2p1, e2p2] if have_e2 else None
        if which == "x2d":
            return [x2dp1, x2dp2] if have_x2d else None
        return [tp1, tp2] if have_tau else None

    def set_memory(which, value) -> None:
        nonlocal e2p1, e2p2, x2dp1, x2dp2, tp1, tp2, have_e2, have_x2d, have_tau
        if value is not None:
            a, b = (float(v) for v in value)
        if which == "e2":
            have_e2 = value is not None
            if have_e2:
                e2p1, e2p2 = a, b
        elif which == "x2d":
            have_x2d = value is not None
            if have_x2d:
                x2dp1, x2dp2 = a, b
        else:
            have_tau = value is not None
            if have_tau:
                tp1, tp2 = a, b

    ctl.step = step
    ctl.reset = reset
    ctl.reset_network = reset_network
    ctl._get_weights = get_weights  # blf_gss keeps (unused) weights too, like the readable one
    ctl._set_weights = set_weights
    ctl._get_memory = get_memory
    ctl._set_memory = set_memory
    ctl._stateful = True


# ----------------------------------------------------------------------------- baselines

def _feedforward_fn(drive: Drive):
    """(q, dq, v) -> M_bar v + C_bar dq + G_bar + mu tau_f for two joints (Controller._feedforward)."""
    mc = _model_constants(drive)
    a11, b2, a22, bc = mc["a11"], mc["b2"], mc["a22"], mc["b"]
    gk1, gk2, gk3 = mc["k1"], mc["k2"], mc["k3"]
    mu1, mu2, j1, j2, r1, c11 = mc["mu1"], mc["mu2"], mc["j1"], mc["j2"], mc["r1"], mc["c11"]
    mb11 = mu2 * a22 + j2
    rf1, rf2, fc1, fc2, vs = mc["rf1"], mc["rf2"], mc["fc1"], mc["fc2"], mc["vs"]
    smooth = vs > 0.0
    cos, sin, tanh = math.cos, math.sin, math.tanh

    def ff(qa, qb, dqa, dqb, va, vb):
        c2 = cos(qb)
        m12 = a22 + bc * c2
        h = bc * sin(qb)
        c1 = cos(qa)
        c12 = cos(qa + qb)
        if smooth:
            tfa = rf1 * dqa + fc1 * tanh(dqa / vs)
            tfb = rf2 * dqb + fc2 * tanh(dqb / vs)
        else:
            tfa = rf1 * dqa + fc1 * (1.0 if dqa > 0.0 else (-1.0 if dqa < 0.0 else 0.0))
            tfb = rf2 * dqb + fc2 * (1.0 if dqb > 0.0 else (-1.0 if dqb < 0.0 else 0.0))
        return (0.0 + ((mu1 * (a11 + b2 * c2) + j1) * va + (mu1 * (-h * dqb) + r1) * dqa)
                + (mu1 * m12 * vb + mu1 * (-h * dqa - h * dqb) * dqb)
                + mu1 * (gk1 * c1 + gk2 * c1 + gk3 * c12) + mu1 * tfa,
                0.0 + (mu2 * m12 * va + mu2 * (h * dqa) * dqa) + (mb11 * vb + c11 * dqb)
                + mu2 * (gk3 * c12) + mu2 * tfb)
    return ff


def _wrap_stateless(ctl: FastController, core) -> None:
    """Controller.step around ``core(q.., dq.., ref.., bounds..) -> (tau1, tau2, diag)`` (no state)."""
    mc = _model_constants(ctl.drive)
    lo1, lo2, hi1, hi2 = mc["lo1"], mc["lo2"], mc["hi1"], mc["hi2"]
    safe1, safe2 = _safe_value(lo1, hi1), _safe_value(lo2, hi2)
    safe_output = _make_safe_output(safe1, safe2)
    replace = _make_replace(lo1, hi1, lo2, hi2, safe1, safe2)

    def step(t, q, dq, ref, bounds) -> ControlOutput:
        qa, qb = q
        dqa, dqb = dq
        xda, xdb = ref.x_d
        dxda, dxdb = ref.dx_d
        ddxa, ddxb = ref.ddx_d
        lwa, lwb = bounds.y_min
        dlwa, dlwb = bounds.dy_min
        upa, upb = bounds.y_max
        dupa, dupb = bounds.dy_max
        chk = (t + qa + qb + dqa + dqb + xda + xdb + dxda + dxdb + ddxa + ddxb + lwa + lwb + dlwa + dlwb
               + upa + upb + dupa + dupb)
        if chk - chk != 0.0 and not _slow_input_check(t, q, dq, ref, bounds):
            return safe_output(q, bounds, "non-finite input")
        try:
            taua, taub, diag = core(qa, qb, dqa, dqb, xda, xdb, dxda, dxdb, ddxa, ddxb, lwa, lwb, upa, upb)
        except (ArithmeticError, ValueError):
            return safe_output(q, bounds, "numeric error")
        if taua - taua != 0.0 or taub - taub != 0.0:
            taua, taub = replace(taua, taub)
            diag.tau = [taua, taub]
            diag.fault = "non-finite command replaced"
        return ControlOutput([hi1 if taua >= hi1 else (lo1 if taua <= lo1 else (taua if taua == taua else safe1)),
                              hi2 if taub >= hi2 else (lo2 if taub <= lo2 else (taub if taub == taub else safe2))],
                             diag)

    ctl.step = step


def _margins2(qa, qb, lwa, lwb, upa, upb):
    ma, mb = qa - lwa, upa - qa
    mc, md = qb - lwb, upb - qb
    return [mb if mb < ma else ma, md if md < mc else mc]


def _build_backstepping(ctl: FastController) -> None:
    p = ctl.params
    preset = p["backstepping.preset"]
    s1, s2 = surface_from_params(p, 1), surface_from_params(p, 2)
    if preset == "big":
        k1 = [d + a for d, a in zip(s1.delta, s1.alpha)]
        k2 = [d + a for d, a in zip(s2.delta, s2.alpha)]
    elif preset == "small":
        k1 = [d - x for d, x in zip(s1.delta, s1.xi)]
        k2 = [d - x for d, x in zip(s2.delta, s2.xi)]
    else:
        k1, k2 = list(p["backstepping.k1"]), list(p["backstepping.k2"])
    ctl.k1, ctl.k2 = k1, k2
    k1a, k1b = k1
    k2a, k2b = k2
    ff = _feedforward_fn(ctl.drive)

    def core(qa, qb, dqa, dqb, xda, xdb, dxda, dxdb, ddxa, ddxb, lwa, lwb, upa, upb):
        e1a, e1b = qa - xda, qb - xdb
        de1a, de1b = dqa - dxda, dqb - dxdb
        e2a = dqa - (-k1a * e1a + dxda)
        e2b = dqb - (-k1b * e1b + dxdb)
        taua, taub = ff(qa, qb, dqa, dqb, -k2a * e2a + ddxa - k1a * de1a - e1a, -k2b * e2b + ddxb - k1b * de1b - e1b)
        zeros = [0.0, 0.0]
        return taua, taub, Diagnostics([taua, taub], [e1a, e1b], [de1a, de1b], [e2a, e2b], [k1a, k1b], [k2a, k2b],
                                       zeros, zeros, _margins2(qa, qb, lwa, lwb, upa, upb), zeros, False)
    _wrap_stateless(ctl, core)


def _build_smc(ctl: FastController) -> None:
    p = ctl.params
    lam_a, lam_b = p["smc.lambda"]
    k_a, k_b = p["smc.k"]
    rho_a, rho_b = p["smc.rho"]
    phi = p["smc.boundary_layer"]
    layer = phi > 0.0
    ff = _feedforward_fn(ctl.drive)

    def core(qa, qb, dqa, dqb, xda, xdb, dxda, dxdb, ddxa, ddxb, lwa, lwb, upa, upb):
        e1a, e1b = qa - xda, qb - xdb
        de1a, de1b = dqa - dxda, dqb - dxdb
        sa = de1a + lam_a * e1a
        sb = de1b + lam_b * e1b
        if layer:
            u = sa / phi
            u = u if u < 1.0 else 1.0   # min(1.0, u)
            wa = u if u > -1.0 else -1.0  # max(-1.0, .)
            u = sb / phi
            u = u if u < 1.0 else 1.0
            wb = u if u > -1.0 else -1.0
        else:
            wa = 1.0 if sa > 0.0 else (-1.0 if sa < 0.0 else 0.0)
            wb = 1.0 if sb > 0.0 else (-1.0 if sb < 0.0 else 0.0)
        taua, taub = ff(qa, qb, dqa, dqb, ddxa - lam_a * de1a - k_a * sa - rho_a * wa,
                        ddxb - lam_b * de1b - k_b * sb - rho_b * wb)
        zeros = [0.0, 0.0]
        return taua, taub, Diagnostics([taua, taub], [e1a, e1b], [de1a, de1b], [sa, sb], zeros, zeros, zeros, zeros,
                                       _margins2(qa, qb, lwa, lwb, upa, upb), zeros, False)
    _wrap_stateless(ctl, core)


def _build_pd(ctl: FastController) -> None:
    p, drive = ctl.params, ctl.drive
    kp_a, kp_b = p["pd.kp"]
    kd_a, kd_b = p["pd.kd"]
    mc = _model_constants(drive)
    mu1, mu2, gk1, gk2, gk3 = mc["mu1"], mc["mu2"], mc["k1"], mc["k2"], mc["k3"]
    cos = math.cos

    def core(qa, qb, dqa, dqb, xda, xdb, dxda, dxdb, ddxa, ddxb, lwa, lwb, upa, upb):
        e1a, e1b = qa - xda, qb - xdb
        de1a, de1b = dqa - dxda, dqb - dxdb
        c1 = cos(qa)
        c12 = cos(qa + qb)
        taua = -kp_a * e1a - kd_a * de1a + mu1 * (gk1 * c1 + gk2 * c1 + gk3 * c12)
        taub = -kp_b * e1b - kd_b * de1b + mu2 * (gk3 * c12)
        zeros = [0.0, 0.0]
        return taua, taub, Diagnostics([taua, taub], [e1a, e1b], [de1a, de1b], zeros, zeros, zeros, zeros, zeros,
                                       _margins2(qa, qb, lwa, lwb, upa, upb), zeros, False)
    _wrap_stateless(ctl, core)


# ----------------------------------------------------------------------------- plant: fused RK4

def fast_rk4_two_link(plant):
    """``rk4(t, x, u, dt) -> (x_next, k1)``, equal to ``rk4_step(two_link_dynamics(plant), t, x, u, dt)``.

    ``integrator.rk4_step`` over ``fastpath.two_link_dynamics`` (eq. 8 with eq. 51
    and Table 5's effects), with the four stages written out: no stage lists,
    no calls between stages, the same operations on the same operands in the
    same order, so the result is bitwise the same.  Two exact identities remove
    the option branches from the stages: Table 5's scale factors are applied as
    multiplications by ``1 + s`` even when s = 0 (``1.0 * x == x``), and the
    load and measurement torques are subtracted as 0.0 when absent
    (``x - 0.0 == x``, also for x = -0.0).  They depend on t only, so the two
    mid-point stages share one evaluation.  The exact-sign friction
    (``friction.sign_smoothing`` = 0) and the literal_inertia gravity reading
    use :func:`_rk4_two_link_staged`, the same arithmetic one stage at a time.
    Returns None when the arm is not a TwoLinkArm.
    """
    if not isinstance(plant.drive.arm, TwoLinkArm):
        return None
    d = plant.dist
    if plant.drive.sign_smoothing <= 0.0 or (d.gravity_scale and d.gravity_reading == "literal_inertia"):
        return _rk4_two_link_staged(plant)
    k = _plant_constants(plant)
    a11, a22, b, b2, g1, g2 = k["a11"], k["a22"], k["b"], k["b2"], k["g1"], k["g2"]
    mus1, mus2, jm1_eff, M22 = k["mus1"], k["mus2"], k["jm1_eff"], k["M22"]
    mu1, mu2, sc, gs = k["mu1"], k["mu2"], k["sc"], k["gs"]
    rf1, rf2, fc1, fc2, vs, rm1, rm2 = k["rf1"], k["rf2"], k["fc1"], k["fc2"], k["vs"], k["rm1"], k["rm2"]
    forcing = k["forcing"]
    tanh, cos, sin = math.tanh, math.cos, math.sin

    def rk4(t, x, u, dt):
        q1, q2, w1, w2 = x
        u1, u2 = u
        h2 = 0.5 * dt
        if forcing is None:
            p1 = p2 = m1 = m2 = e1 = e2 = 0.0  # load: p (t), m (t + dt/2), e (t + dt); minus the measurement
            l1 = l2 = n1 = n2 = o1 = o2 = 0.0
        else:
            p1, p2, l1, l2 = forcing(t)
            m1, m2, n1, n2 = forcing(t + h2)
            e1, e2, o1, o2 = forcing(t + dt)
        # stage 1 at (t, x)
        c2 = cos(q2)
        m12 = a22 + b * c2
        M11 = mus1 * (a11 + b2 * c2) + jm1_eff
        M12 = mus1 * m12
        M21 = mus2 * m12
        h = b * sin(q2)
        c12 = cos(q1 + q2)
        r1 = (u1 - mu1 * (sc * (-h * w2 * w1 + (-h * w1 - h * w2) * w2) + (g1 * cos(q1) + g2 * c12) * gs
                          + (rf1 * w1 + fc1 * tanh(w1 / vs))) - rm1 * w1) - p1 - l1
        r2 = (u2 - mu2 * (sc * (h * w1 * w1) + g2 * c12 * gs + (rf2 * w2 + fc2 * tanh(w2 / vs))) - rm2 * w2) - p2 - l2
        det = M11 * M22 - M12 * M21
        a1 = (M22 * r1 - M12 * r2) / det
        a2 = (M11 * r2 - M21 * r1) / det
        # stage 2 at (t + dt/2, x + dt/2 k1)
        sq1 = q1 + h2 * w1
        sq2 = q2 + h2 * w2
        sw1 = w1 + h2 * a1
        sw2 = w2 + h2 * a2
        c2 = cos(sq2)
        m12 = a22 + b * c2
        M11 = mus1 * (a11 + b2 * c2) + jm1_eff
        M12 = mus1 * m12
        M21 = mus2 * m12
        h = b * sin(sq2)
        c12 = cos(sq1 + sq2)
        r1 = (u1 - mu1 * (sc * (-h * sw2 * sw1 + (-h * sw1 - h * sw2) * sw2) + (g1 * cos(sq1) + g2 * c12) * gs
                          + (rf1 * sw1 + fc1 * tanh(sw1 / vs))) - rm1 * sw1) - m1 - n1
        r2 = (u2 - mu2 * (sc * (h * sw1 * sw1) + g2 * c12 * gs + (rf2 * sw2 + fc2 * tanh(sw2 / vs)))
              - rm2 * sw2) - m2 - n2
        det = M11 * M22 - M12 * M21
        b1 = (M22 * r1 - M12 * r2) / det
        b2_ = (M11 * r2 - M21 * r1) / det
        # stage 3 at (t + dt/2, x + dt/2 k2)
        tq1 = q1 + h2 * sw1
        tq2 = q2 + h2 * sw2
        tw1 = w1 + h2 * b1
        tw2 = w2 + h2 * b2_
        c2 = cos(tq2)
        m12 = a22 + b * c2
        M11 = mus1 * (a11 + b2 * c2) + jm1_eff
        M12 = mus1 * m12
        M21 = mus2 * m12
        h = b * sin(tq2)
        c12 = cos(tq1 + tq2)
        r1 = (u1 - mu1 * (sc * (-h * tw2 * tw1 + (-h * tw1 - h * tw2) * tw2) + (g1 * cos(tq1) + g2 * c12) * gs
                          + (rf1 * tw1 + fc1 * tanh(tw1 / vs))) - rm1 * tw1) - m1 - n1
        r2 = (u2 - mu2 * (sc * (h * tw1 * tw1) + g2 * c12 * gs + (rf2 * tw2 + fc2 * tanh(tw2 / vs)))
              - rm2 * tw2) - m2 - n2
        det = M11 * M22 - M12 * M21
        c1 = (M22 * r1 - M12 * r2) / det
        c2 = (M11 * r2 - M21 * r1) / det
        # stage 4 at (t + dt, x + dt k3)
        vq1 = q1 + dt * tw1
        vq2 = q2 + dt * tw2
        vw1 = w1 + dt * c1
        vw2 = w2 + dt * c2
        cc = cos(vq2)
        m12 = a22 + b * cc
        M11 = mus1 * (a11 + b2 * cc) + jm1_eff
        M12 = mus1 * m12
        M21 = mus2 * m12
        h = b * sin(vq2)
        c12 = cos(vq1 + vq2)
        r1 = (u1 - mu1 * (sc * (-h * vw2 * vw1 + (-h * vw1 - h * vw2) * vw2) + (g1 * cos(vq1) + g2 * c12) * gs
                          + (rf1 * vw1 + fc1 * tanh(vw1 / vs))) - rm1 * vw1) - e1 - o1
        r2 = (u2 - mu2 * (sc * (h * vw1 * vw1) + g2 * c12 * gs + (rf2 * vw2 + fc2 * tanh(vw2 / vs)))
              - rm2 * vw2) - e2 - o2
        det = M11 * M22 - M12 * M21
        d1 = (M22 * r1 - M12 * r2) / det
        d2 = (M11 * r2 - M21 * r1) / det
        s = dt / 6.0
        return ([q1 + s * (w1 + 2.0 * sw1 + 2.0 * tw1 + vw1),
                 q2 + s * (w2 + 2.0 * sw2 + 2.0 * tw2 + vw2),
                 w1 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
                 w2 + s * (a2 + 2.0 * b2_ + 2.0 * c2 + d2)],
                [w1, w2, a1, a2])

    return rk4


def _plant_constants(plant):
    """The constants of fastpath.two_link_dynamics, folded the same way, plus the t-only forcing."""
    arm, dr, d = plant.drive.arm, plant.drive, plant.dist
    m1, m2, l1, l2, g = arm.m1, arm.m2, arm.l1, arm.l2, arm.g
    mu1, mu2 = dr.gear_ratio
    jm1, jm2 = dr.rotor_inertia
    rd1, rd2 = dr.damping_gain()
    sm = 1.0 + d.inertia_scale
    b = m2 * l1 * l2
    jm2_eff = (1.0 + d.rotor_inertia_scale) * jm2 / mu2
    load = d.load if d.load_amplitude else None
    meas = d.measurement if d.meas_amplitude else None

    sin, cos = math.sin, math.cos
    two = all(len(v) == 2 for v in (d.load_amplitude, d.load_frequency, d.load_phase)) and \
        all(len(v) == 2 for v in (d.meas_amplitude, d.meas_frequency, d.meas_phase))
    if load is not None and meas is not None and two:
        (la1, la2), (lw1, lw2), (lp1, lp2) = d.load_amplitude, d.load_frequency, d.load_phase
        (ea1, ea2), (ew1, ew2), (ep1, ep2) = d.meas_amplitude, d.meas_frequency, d.meas_phase

        def forcing(t):
            """(mu1 tau_L1, mu2 tau_L2, mu1 Delta_E1, mu2 Delta_E2) at t (Disturbances.load, .measurement)."""
            return (mu1 * (la1 * sin(lw1 * t + lp1)), mu2 * (la2 * sin(lw2 * t + lp2)),
                    mu1 * (ea1 * cos(ew1 * t + ep1)), mu2 * (ea2 * cos(ew2 * t + ep2)))
    else:
        def forcing(t):
            """(mu1 tau_L1, mu2 tau_L2, mu1 Delta_E1, mu2 Delta_E2) at t; 0.0 for an absent term."""
            p1 = p2 = l1_ = l2_ = 0.0
            if load is not None:
                tl = load(t)
                p1, p2 = mu1 * tl[0], mu2 * tl[1]
            if meas is not None:
                de = meas(t)
                l1_, l2_ = mu1 * de[0], mu2 * de[1]
            return p1, p2, l1_, l2_

    return dict(
        a11=m1 * l1 * l1 + m2 * l1 * l1 + m2 * l2 * l2, a22=m2 * l2 * l2, b=b,
        b2=2.0 * b,  # 2.0 * b * c2 == (2.0 * b) * c2
        g1=(m1 + m2) * l1 * g, g2=m2 * l2 * g,
        mus1=mu1 * sm, mus2=mu2 * sm,  # mu * sm * m == (mu * sm) * m
        jm1_eff=(1.0 + d.rotor_inertia_scale) * jm1 / mu1, jm2_eff=jm2_eff,
        M22=mu2 * sm * (m2 * l2 * l2) + jm2_eff,
        mu1=mu1, mu2=mu2,
        sc=1.0 + d.coriolis_scale,
        sg=d.gravity_scale, gs=1.0 + d.gravity_scale,
        literal_g=d.gravity_reading == "literal_inertia",
        rf1=dr.viscous[0], rf2=dr.viscous[1], fc1=dr.coulomb[0], fc2=dr.coulomb[1],
        vs=dr.sign_smoothing,
        rm1=rd1 * dr.motor_damping[0], rm2=rd2 * dr.motor_damping[1],
        forcing=forcing if (load is not None or meas is not None) else None,
    )


def _rk4_two_link_staged(plant):
    """fast_rk4_two_link for any option (exact sign friction, literal_inertia gravity), one call per stage."""
    k = _plant_constants(plant)
    a11, a22, b, b2, g1, g2 = k["a11"], k["a22"], k["b"], k["b2"], k["g1"], k["g2"]
    mus1, mus2, jm1_eff, M22 = k["mus1"], k["mus2"], k["jm1_eff"], k["M22"]
    mu1, mu2, sc, sg, literal_g = k["mu1"], k["mu2"], k["sc"], k["sg"], k["literal_g"]
    rf1, rf2, fc1, fc2, vs, rm1, rm2 = k["rf1"], k["rf2"], k["fc1"], k["fc2"], k["vs"], k["rm1"], k["rm2"]
    smooth = vs > 0.0
    gs = 1.0 + sg
    forcing = k["forcing"]
    tanh, cos, sin = math.tanh, math.cos, math.sin
    zero = (0.0, 0.0, 0.0, 0.0)

    def acc(q1, q2, dq1, dq2, u1, u2, p1, p2, l1, l2):
        c2 = cos(q2)
        m12 = a22 + b * c2
        m11 = a11 + b2 * c2
        M11 = mus1 * m11 + jm1_eff
        M12 = mus1 * m12
        M21 = mus2 * m12
        h = b * sin(q2)
        cdq1 = -h * dq2 * dq1 + (-h * dq1 - h * dq2) * dq2
        cdq2 = h * dq1 * dq1
        c12 = cos(q1 + q2)
        G1 = g1 * cos(q1) + g2 * c12
        G2 = g2 * c12
        if sg:
            if literal_g:
                G1 += sg * (m11 + m12)
                G2 += sg * (m12 + a22)
            else:
                G1 *= gs
                G2 *= gs
        if smooth:
            tf1 = rf1 * dq1 + fc1 * tanh(dq1 / vs)
            tf2 = rf2 * dq2 + fc2 * tanh(dq2 / vs)
        else:
            tf1 = rf1 * dq1 + fc1 * ((dq1 > 0.0) - (dq1 < 0.0))
            tf2 = rf2 * dq2 + fc2 * ((dq2 > 0.0) - (dq2 < 0.0))
        r1 = (u1 - mu1 * (sc * cdq1 + G1 + tf1) - rm1 * dq1) - p1 - l1
        r2 = (u2 - mu2 * (sc * cdq2 + G2 + tf2) - rm2 * dq2) - p2 - l2
        det = M11 * M22 - M12 * M21
        return (M22 * r1 - M12 * r2) / det, (M11 * r2 - M21 * r1) / det

    def rk4(t, x, u, dt):
        q1, q2, w1, w2 = x
        u1, u2 = u
        h2 = 0.5 * dt
        if forcing is None:
            f0 = fm = f1 = zero
        else:
            f0, fm, f1 = forcing(t), forcing(t + h2), forcing(t + dt)
        a1, a2 = acc(q1, q2, w1, w2, u1, u2, *f0)
        sq1, sq2, sw1, sw2 = q1 + h2 * w1, q2 + h2 * w2, w1 + h2 * a1, w2 + h2 * a2
        b1, b2_ = acc(sq1, sq2, sw1, sw2, u1, u2, *fm)
        tq1, tq2, tw1, tw2 = q1 + h2 * sw1, q2 + h2 * sw2, w1 + h2 * b1, w2 + h2 * b2_
        c1, c2 = acc(tq1, tq2, tw1, tw2, u1, u2, *fm)
        vq1, vq2, vw1, vw2 = q1 + dt * tw1, q2 + dt * tw2, w1 + dt * c1, w2 + dt * c2
        d1, d2 = acc(vq1, vq2, vw1, vw2, u1, u2, *f1)
        s = dt / 6.0
        return ([q1 + s * (w1 + 2.0 * sw1 + 2.0 * tw1 + vw1),
                 q2 + s * (w2 + 2.0 * sw2 + 2.0 * tw2 + vw2),
                 w1 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
                 w2 + s * (a2 + 2.0 * b2_ + 2.0 * c2 + d2)],
                [w1, w2, a1, a2])

    return rk4


# ----------------------------------------------------------------------------- reference and bounds

def _sinusoid_terms(sos, j):
    """Active components of joint j of a SumOfSinusoids: (a, w, p, a*w, a*w*w) for every a != 0."""
    return tuple((a, w, p, a * w, a * w * w) for a, w, p in zip(sos.amplitude[j], sos.frequency[j], sos.phase[j])
                 if a)


def _joint_sampler(c, terms):
    """t -> (x, dx, ddx) of one joint, as SumOfSinusoids.sample computes it."""
    sin, cos = math.sin, math.cos
    if not terms:
        return None  # constant: (c, 0.0, 0.0)
    if len(terms) == 1:
        ((a, w, p, aw, aww),) = terms

        def one(t):
            arg = w * t + p
            s = sin(arg)
            return c + a * s, 0.0 + aw * cos(arg), 0.0 - aww * s
        return one

    def many(t):
        v, d, dd = c, 0.0, 0.0
        for a, w, p, aw, aww in terms:
            arg = w * t + p
            s = sin(arg)
            v += a * s
            d += aw * cos(arg)
            dd -= aww * s
        return v, d, dd
    return many


def make_fast_sampler(reference, bounds):
    """``sample(t) -> (RefSample, BoundsSample)``, equal to ``(reference.sample(t), bounds.sample(t))``.

    ``reference`` is a references.SumOfSinusoids and ``bounds`` a references.Bounds
    (ControllerRunner's ``reference`` and ``bounds``).  Zero-amplitude components
    are skipped as the readable sampler skips them; ``a*w`` and ``a*w*w`` are
    folded (exact: Python evaluates ``a * w * co`` as ``(a * w) * co``).  Works
    for any joint count; returns None if the three samplers disagree on it.
    """
    from blfanbg_ros.core.references import BoundsSample, RefSample
    n = len(reference.offset)
    if len(bounds.lower.offset) != n or len(bounds.upper.offset) != n:
        return None
    signals = (reference, bounds.lower, bounds.upper)
    if n == 2 and all(len(_sinusoid_terms(sos, j)) <= 1 for sos in signals for j in range(n)):
        return _sampler_2(reference, bounds, RefSample, BoundsSample)
    ref_parts, lo_parts, hi_parts = ([(sos.offset[j], _joint_sampler(sos.offset[j], _sinusoid_terms(sos, j)))
                                      for j in range(n)] for sos in signals)

    def side(joint_parts, with_dd):
        fns = [f for _, f in joint_parts]
        consts = [c for c, _ in joint_parts]
        if all(f is None for f in fns):
            if with_dd:
                return lambda t: (list(consts), [0.0] * n, [0.0] * n)
            return lambda t: (list(consts), [0.0] * n)

        def sample_side(t):
            x, dx, ddx = [], [], []
            for c, f in joint_parts:
                if f is None:
                    x.append(c)
                    dx.append(0.0)
                    ddx.append(0.0)
                else:
                    v, d, dd = f(t)
                    x.append(v)
                    dx.append(d)
                    ddx.append(dd)
            return (x, dx, ddx) if with_dd else (x, dx)
        return sample_side

    ref_side, lo_side, hi_side = side(ref_parts, True), side(lo_parts, False), side(hi_parts, False)

    def sample(t):
        x, dx, ddx = ref_side(t)
        lo, dlo = lo_side(t)
        hi, dhi = hi_side(t)
        return RefSample(x, dx, ddx), BoundsSample(lo, dlo, hi, dhi)
    return sample


def _sampler_2(reference, bounds, RefSample, BoundsSample):
    """Two joints, at most one active sinusoid per joint and signal (every shipped config): straight-line code."""
    sin, cos = math.sin, math.cos

    def comp(sos, j):
        terms = _sinusoid_terms(sos, j)
        if not terms:
            return False, sos.offset[j], 0.0, 0.0, 0.0, 0.0, 0.0
        a, w, p, aw, aww = terms[0]
        return True, sos.offset[j], a, w, p, aw, aww

    (ra_on, rca, raa, rwa, rpa, rawa, rawwa), (rb_on, rcb, rab, rwb, rpb, rawb, rawwb) = comp(reference, 0), comp(reference, 1)
    (la_on, lca, laa, lwa, lpa, lawa, _), (lb_on, lcb, lab, lwb, lpb, lawb, _) = comp(bounds.lower, 0), comp(bounds.lower, 1)
    (ua_on, uca, uaa, uwa, upa, uawa, _), (ub_on, ucb, uab, uwb, upb, uawb, _) = comp(bounds.upper, 0), comp(bounds.upper, 1)
    ref_on = ra_on or rb_on

    def sample(t):
        if ref_on:
            if ra_on:
                arg = rwa * t + rpa
                s = sin(arg)
                xa, da, dda = rca + raa * s, 0.0 + rawa * cos(arg), 0.0 - rawwa * s
            else:
                xa, da, dda = rca, 0.0, 0.0
            if rb_on:
                arg = rwb * t + rpb
                s = sin(arg)
                xb, db, ddb = rcb + rab * s, 0.0 + rawb * cos(arg), 0.0 - rawwb * s
            else:
                xb, db, ddb = rcb, 0.0, 0.0
            ref = RefSample([xa, xb], [da, db], [dda, ddb])
        else:
            ref = RefSample([rca, rcb], [0.0, 0.0], [0.0, 0.0])
        if la_on:
            arg = lwa * t + lpa
            loa, dloa = lca + laa * sin(arg), 0.0 + lawa * cos(arg)
        else:
            loa, dloa = lca, 0.0
        if lb_on:
            arg = lwb * t + lpb
            lob, dlob = lcb + lab * sin(arg), 0.0 + lawb * cos(arg)
        else:
            lob, dlob = lcb, 0.0
        if ua_on:
            arg = uwa * t + upa
            hia, dhia = uca + uaa * sin(arg), 0.0 + uawa * cos(arg)
        else:
            hia, dhia = uca, 0.0
        if ub_on:
            arg = uwb * t + upb
            hib, dhib = ucb + uab * sin(arg), 0.0 + uawb * cos(arg)
        else:
            hib, dhib = ucb, 0.0
        return ref, BoundsSample([loa, lob], [dloa, dlob], [hia, hib], [dhia, dhib])
    return sample


# ----------------------------------------------------------------------------- plant: one period

def fast_plant_advance(plant):
    """``advance(t, x, tau_cmd, dt) -> (x_next, tau_s, f_ext)``: PlantRunner.advance's arithmetic, fused.

    Equal to ``tau_s = drive.saturate(tau_cmd)``, ``x_next, k1 = rk4_step(two_link_dynamics(plant), t, x,
    tau_s, dt)``, ``f_ext = plant.external_disturbance(t, x[:2], x[2:], k1[2:])``.  Returns None when the
    arm is not a TwoLinkArm.
    """
    rk4 = fast_rk4_two_link(plant)
    if rk4 is None:
        return None
    dr, d = plant.drive, plant.dist
    lo1, lo2 = dr.tau_min
    hi1, hi2 = dr.tau_max
    safe1, safe2 = _safe_value(lo1, hi1), _safe_value(lo2, hi2)
    ext = _external_disturbance_fn(plant) if d.any() else None

    def advance(t, x, tau_cmd, dt):
        u1, u2 = tau_cmd
        tau_s = [hi1 if u1 >= hi1 else (lo1 if u1 <= lo1 else (u1 if u1 == u1 else safe1)),
                 hi2 if u2 >= hi2 else (lo2 if u2 <= lo2 else (u2 if u2 == u2 else safe2))]
        x_next, k1 = rk4(t, x, tau_s, dt)
        if ext is None:
            return x_next, tau_s, [0.0, 0.0]
        return x_next, tau_s, ext(t, x[0], x[1], x[2], x[3], k1[2], k1[3])

    return advance


def _external_disturbance_fn(plant):
    """Plant.external_disturbance for the two-link arm: (t, q1, q2, dq1, dq2, ddq1, ddq2) -> f_ext."""
    dr, d = plant.drive, plant.dist
    mc = _model_constants(dr)
    a11, b2, a22, bc = mc["a11"], mc["b2"], mc["a22"], mc["b"]
    gk1, gk2, gk3 = mc["k1"], mc["k2"], mc["k3"]
    mu1, mu2 = dr.gear_ratio
    si, rs, cs, gsc = d.inertia_scale, d.rotor_inertia_scale, d.coriolis_scale, d.gravity_scale
    literal = d.gravity_reading == "literal_inertia"
    need_m = bool(si or rs or (gsc and literal))
    musi1, musi2 = mu1 * si, mu2 * si                  # mu[i] * inertia_scale * m[i][j]
    er1 = rs * dr.rotor_inertia[0] / mu1               # rotor_inertia_scale * J_m / mu
    er2 = rs * dr.rotor_inertia[1] / mu2
    mucs1, mucs2 = mu1 * cs, mu2 * cs                  # mu[i] * coriolis_scale * cdq[i]
    load = d.load if d.load_amplitude else None
    meas = d.measurement if d.meas_amplitude else None
    cos, sin = math.cos, math.sin

    def ext(t, q1, q2, dq1, dq2, ddq1, ddq2):
        e00 = e01 = e10 = e11 = 0.0
        f1 = f2 = 0.0
        if need_m:
            c2 = cos(q2)
            m12 = a22 + bc * c2
            m00 = a11 + b2 * c2
            if si:
                e00 += musi1 * m00
                e01 += musi1 * m12
                e10 += musi2 * m12
                e11 += musi2 * a22
            if rs:
                e00 += er1
                e11 += er2
        if cs:
            h = bc * sin(q2)
            f1 += mucs1 * (0.0 + (-h * dq2) * dq1 + (-h * dq1 - h * dq2) * dq2)  # mat_vec's sum()
            f2 += mucs2 * (0.0 + h * dq1 * dq1 + 0.0 * dq2)
        if gsc:
            if literal:
                f1 += mu1 * (gsc * (m00 + m12))
                f2 += mu2 * (gsc * (m12 + a22))
            else:
                c1 = cos(q1)
                c12 = cos(q1 + q2)
                f1 += mu1 * (gsc * (gk1 * c1 + gk2 * c1 + gk3 * c12))
                f2 += mu2 * (gsc * (gk3 * c12))
        if load is not None:
            v = load(t)
            f1 += mu1 * v[0]
            f2 += mu2 * v[1]
        if meas is not None:
            v = meas(t)
            f1 += mu1 * v[0]
            f2 += mu2 * v[1]
        return [-f1 - (0.0 + e00 * ddq1 + e01 * ddq2), -f2 - (0.0 + e10 * ddq1 + e11 * ddq2)]

    return ext
