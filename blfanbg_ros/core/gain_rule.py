"""The documented rule that sets BLF-ANBG's gains and the drive for a URDF arm (config/ur5_step.yaml, ...).

The paper's gains (Table 2, up to ~2850 1/s) were designed for its 1 kg arm at
+-20 N*m.  On another arm they saturate the drive, and our finding is that the
constraint guarantee of Section 4.2 holds only while eq. 9 does not clip.  The
rule therefore picks, per joint i, the largest gain k_i whose command for the
design error s (a step's size, or a periodic reference's amplitude) stays
within the torque left after gravity at the start pose:

    k_i^2 (M_ii(q0) + J_m / mu^2) s  <=  effort_i - |G_i(q0)|        (joint side, N*m)

and places BLF-ANBG's gain ranges inside [0.3 k_i, k_i]: delta = 0.6 k,
alpha = 0.4 k (error gain up to k), xi = 0.3 k (rate gain down to 0.3 k), for
both surfaces.  beta, zeta, sigma (the scales of eqs 18-20) are the design
error s.  The drive is a PMSM through mu = 0.01 (Table 1) with J_m = 1e-5
kg*m^2 (0.1 kg*m^2 at the joint), the torque limit mu * effort (motor side).
Nothing here looks at a simulation result: the rule is fixed before any run.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from typing import Dict, List, Sequence

import numpy as np

from blfanbg_ros.core import rigid_body as rb
from blfanbg_ros.core.urdf import load_chain, resolve_source

GEAR_RATIO = 0.01        # 1, Table 1
ROTOR_INERTIA = 1e-5     # kg*m^2 (motor side)


def joint_limits(source: str) -> Dict[str, Dict[str, str]]:
    """Every URDF joint's ``<limit>`` attributes (effort N*m, velocity rad/s, lower and upper rad, as written)
    and its ``type``, by joint name."""
    kind, value, _ = resolve_source(source)
    root = ET.fromstring(value) if kind == "xml" else ET.parse(value).getroot()
    found: Dict[str, Dict[str, str]] = {}
    for joint in root.iter("joint"):
        if joint.get("type") is None:  # a <transmission>'s <joint> reference, not a joint
            continue
        limit = joint.find("limit")
        found[joint.get("name")] = dict(limit.attrib if limit is not None else {}, type=joint.get("type"))
    return found


def position_limits(source: str, joints: Sequence[str]) -> Dict[str, tuple]:
    """(lower, upper) in rad of each of ``joints`` that has them: a continuous joint has none, and URDF reads a
    revolute joint's missing bound as 0."""
    out = {}
    for name, limit in joint_limits(source).items():
        if name in joints and limit["type"] == "revolute":
            out[name] = (float(limit.get("lower", 0.0)), float(limit.get("upper", 0.0)))
    return out


def effort_limits(source: str, joints: Sequence[str]) -> List[float]:
    """The URDF's <limit effort> of each joint (N*m, joint side)."""
    found = {name: float(limit["effort"]) for name, limit in joint_limits(source).items() if "effort" in limit}
    missing = [j for j in joints if j not in found]
    if missing:
        raise ValueError(f"arm.urdf: joints {missing} have no <limit effort>, rule: the gain rule needs them")
    unusable = [j for j in joints if not found[j] > 0.0]
    if unusable:
        raise ValueError(f"arm.urdf: joints {unusable} have <limit effort> {[found[j] for j in unusable]}, rule: the "
                         "gain rule needs a positive effort limit on every joint of the chain")
    return [found[j] for j in joints]


def rule_gains(source: str, q0: Sequence[float], s: float, gravity: float = 9.81) -> Dict[str, List[float]]:
    """The drive, torque limits and Table 2 gains of the rule above, per joint, as params-file values."""
    chain, joints = load_chain(source, gravity=gravity)
    q0 = np.asarray(q0, dtype=np.float64)
    m = rb.mass_matrix(chain, q0)
    g = rb.gravity_torque(chain, q0)
    effort = effort_limits(source, joints)
    reflected = ROTOR_INERTIA / GEAR_RATIO ** 2
    k = [math.sqrt(max(e - abs(gi), 0.1 * e) / ((m[i, i] + reflected) * s)) for i, (e, gi) in enumerate(zip(effort, g))]
    k = [float(f"{v:.3g}") for v in k]
    n = len(joints)
    out = {"joints": joints, "torque.max": [round(GEAR_RATIO * e, 6) for e in effort],
           "torque.min": [-round(GEAR_RATIO * e, 6) for e in effort]}
    for surface in ("1", "2"):
        p = f"gains.surface{surface}."
        out[p + "delta"] = [round(0.6 * v, 4) for v in k]
        out[p + "alpha"] = [round(0.4 * v, 4) for v in k]
        out[p + "xi"] = [round(0.3 * v, 4) for v in k]
        out[p + "beta"] = out[p + "zeta"] = out[p + "sigma"] = [s] * n
    return out


# ---------------------------------------------------------------- the rate rule (docs/rate_study.md)
#
# Under computed torque with an exact nominal model and no clipping, eq. 34 makes ddq = v, held over one
# period (zero-order hold).  For a joint, with k1 = dk1 + k_bar (eq. 30) and k2 = dk2 frozen over the
# period, and dx2d from eq. 35, v = -(k1 k2 + eta) e1 - (k1 + k2) de1 + (reference terms), a sampled double
# integrator under state feedback: x = [e1, de1], x+ = Phi x with
#     Phi = [[1 - Kp h^2/2, h - Kd h^2/2], [-Kp h, 1 - Kd h]],  Kp = k1 k2 + eta, Kd = k1 + k2, h = dt.
# trace = 2 - Kd h - Kp h^2/2, det = 1 - Kd h + Kp h^2/2; Jury's test (|det| < 1, 1 -+ trace + det > 0)
# reduces to  (k1 + k2) h < 2  (and Kp h < 2 Kd, implied by it while eta << k1 k2): the continuous poles
# -k1, -k2 of the design, each sampled by a forward-Euler-like step 1 - k h.

STABILITY_LIMIT = 2.0   # (k1 + k2) * dt below this: the sampled fast loop is stable (derivation above)
RATE_MARGIN = 1.0       # c of the rule: (k1_max + k2_max) * dt <= c, a gain margin of 2 (6 dB) on the limit
GAIN_ROWS = ("alpha", "delta", "xi")   # the rows of Table 2 that are gains (1/s); beta, zeta, sigma are scales


def sampled_loop_matrix(k1: float, k2: float, dt: float, eta: float = 0.0) -> np.ndarray:
    """Phi of the sampled fast loop above (x = [e1, de1], ZOH acceleration command)."""
    kp, kd = k1 * k2 + eta, k1 + k2
    return np.array([[1.0 - 0.5 * kp * dt * dt, dt - 0.5 * kd * dt * dt], [-kp * dt, 1.0 - kd * dt]])


def spectral_radius(k1: float, k2: float, dt: float, eta: float = 0.0) -> float:
    """max |eig(Phi)|: < 1 is a stable sampled loop."""
    return float(np.max(np.abs(np.linalg.eigvals(sampled_loop_matrix(k1, k2, dt, eta)))))


def max_surface_gain(surface: Dict[str, Sequence[float]]) -> np.ndarray:
    """Per joint, the largest gain eq. 21 can schedule: delta + alpha (eq. 18's top; eq. 19 stays <= delta)."""
    return np.asarray(surface["delta"], dtype=np.float64) + np.asarray(surface["alpha"], dtype=np.float64)


def loop_gain_sum(flat: Dict, k_bar_max: float = 0.0) -> np.ndarray:
    """Per joint, k1_max + k2_max (1/s) of a controller block: (delta1 + alpha1 + k_bar_max) + (delta2 + alpha2)."""
    s = [{r: flat[f"gains.surface{i}.{r}"] for r in ("alpha", "delta")} for i in (1, 2)]
    return max_surface_gain(s[0]) + k_bar_max + max_surface_gain(s[1])


def rate_scale(flat: Dict, dt: float, k_bar_max: float = 0.0, c: float = RATE_MARGIN) -> float:
    """The rule's factor lambda on every gain row: the largest lambda <= 1 with
    max_j (lambda (k1_max + k2_max)_j + k_bar_max) * dt <= c (k_bar, eq. 32, is not a gain of Table 2: it stays)."""
    worst = float(np.max(loop_gain_sum(flat)))
    lam = (c / dt - k_bar_max) / worst
    if lam <= 0.0:
        raise ValueError(f"dt: {dt} s, rule: k_bar alone ({k_bar_max:.3g} 1/s) must be below c / dt = {c / dt:.3g} 1/s")
    return min(1.0, lam)


def apply_rate_rule(flat: Dict, dt: float, k_bar_max: float = 0.0, c: float = RATE_MARGIN,
                    m_bar: Sequence[float] = None) -> Dict:
    """A copy of a controller block's gains for the period dt: ``dt`` set, every gain row (alpha, delta, xi of
    both surfaces) times :func:`rate_scale` (rounded to 4 significant digits, down, so the bound still holds),
    the scales beta, zeta, sigma kept (the schedule keeps its shape; delta > xi still holds).  Given the nominal
    M_bar's diagonal (motor side, kg*m^2), also ``network.psi`` capped by :func:`network_rate_cap` for the
    scaled gains (kept if it fits)."""
    lam = rate_scale(flat, dt, k_bar_max, c)
    out = {"dt": dt}
    for i in (1, 2):
        for r in GAIN_ROWS:
            key = f"gains.surface{i}.{r}"
            out[key] = [_round_down(lam * v) if lam < 1.0 else v for v in flat[key]]
    if m_bar is not None:
        cap = network_rate_cap(dict(flat, **out), dt, m_bar, k_bar_max)
        psi = float(flat["network.psi"])
        if cap <= 0.0:
            raise ValueError(f"dt: {dt} s, rule: the sampled fast loop must be stable before the network's rate is "
                             "chosen (a gain corner has (k1 + k2) dt >= 2)")
        out["network.psi"] = psi if psi <= cap else _round_down(cap)
    return out


# ---------------------------------------------------------------- the network's rate (eq. 17, forward Euler)
#
# Near the equilibrium, with the fast loop above and the network's estimate f_hat = w_hat^T h entering eq. 34 as
# tau = ... - f_hat, write f_til = f_hat - f* (f* the value that cancels the lumped f, constant over a few
# periods).  Then ddq - ddx_d = v - f_til / M_bar (motor side), held over the period, and eq. 17 by forward
# Euler is  f_til+ = f_til + dt psi |h|^2 (p12 e1 + p22 de1)  (P of eq. 37, rbf.lyapunov_2x2).  The sampled
# loop in [e1, de1, f_til] is
#     [[Phi,                          -[h^2/2, h]^T / M_bar],
#      [dt psi |h|^2 [p12, p22],       1                   ]]
# stable for psi below a limit psi*(dt) that falls with dt, with M_bar and with the gains (P ~ Q / k);
# :func:`network_rate_limit` finds it.  |h|^2 is bounded by its maximum over z (:func:`max_h2`).

NETWORK_MARGIN = 0.5   # the rule keeps psi <= psi* / 2: the same gain margin of 2 as the rate rule


def network_loop_matrix(k1: float, k2: float, dt: float, psi: float, m_bar: float, q1: float, q2: float,
                        h2: float) -> np.ndarray:
    """The sampled loop in [e1, de1, f_til] above (one joint, gains frozen over the period)."""
    from blfanbg_ros.core.rbf import lyapunov_2x2
    _, p12, p22 = lyapunov_2x2(k1 * k2, k1 + k2, q1, q2)
    a = np.zeros((3, 3))
    a[:2, :2] = sampled_loop_matrix(k1, k2, dt)
    a[0, 2], a[1, 2] = -0.5 * dt * dt / m_bar, -dt / m_bar
    a[2, 0], a[2, 1], a[2, 2] = dt * psi * h2 * p12, dt * psi * h2 * p22, 1.0
    return a


def network_rate_limit(k1: float, k2: float, dt: float, m_bar: float, q1: float, q2: float, h2: float) -> float:
    """psi*: the psi at which :func:`network_loop_matrix` leaves the unit circle (bisection in log psi to 1e-9
    relative; inf if it does not up to 1e12, 0 if the fast loop alone is unstable).  For a small psi the network's
    eigenvalue is 1 - O(psi), within rounding of 1, so "unstable" is a spectral radius above 1 + 1e-9."""
    def unstable(psi):
        a = network_loop_matrix(k1, k2, dt, psi, m_bar, q1, q2, h2)
        return float(np.max(np.abs(np.linalg.eigvals(a)))) > 1.0 + 1e-9
    lo, hi = 1e-9, 1e12
    if not unstable(hi):
        return math.inf
    if unstable(lo):
        return 0.0
    while hi / lo > 1.0 + 1e-9:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return lo


def max_h2(centers: Sequence[float], widths: Sequence[float], dim: int = 2) -> float:
    """max over z of |h(z)|^2 for eq. 15's network (z = [e1, de1], every centre in every component): on the
    diagonal z = s 1 (which maximises every h_k for its mean s), sampled on a fine grid of s."""
    c, b = np.asarray(centers, dtype=np.float64), np.asarray(widths, dtype=np.float64)
    s = np.linspace(c.min() - 3.0 * b.max(), c.max() + 3.0 * b.max(), 20001)
    h2 = np.exp(-2.0 * dim * (s[:, None] - c[None, :]) ** 2 / b[None, :] ** 2).sum(axis=1)
    return float(h2.max())


def network_rate_cap(flat: Dict, dt: float, m_bar: Sequence[float], k_bar_max: float = 0.0,
                     margin: float = NETWORK_MARGIN) -> float:
    """The rule's largest psi: margin * min over the joints and the corners of the gain schedule (k1 in
    [delta1 - xi1, delta1 + alpha1] + k_bar, k2 in [delta2 - xi2, delta2 + alpha2]) of psi*, with M_bar's diagonal
    at the start pose and |h|^2 at its maximum."""
    n = len(m_bar)
    g = {(i, r): np.asarray(flat[f"gains.surface{i}.{r}"], dtype=np.float64) for i in (1, 2) for r in GAIN_ROWS}
    q = np.asarray(flat["network.q_diag"], dtype=np.float64)
    h2 = max_h2(flat["network.centers"], flat["network.widths"])
    worst = math.inf
    for j in range(n):
        for k1 in (g[1, "delta"][j] - g[1, "xi"][j] + k_bar_max, g[1, "delta"][j] + g[1, "alpha"][j] + k_bar_max):
            for k2 in (g[2, "delta"][j] - g[2, "xi"][j], g[2, "delta"][j] + g[2, "alpha"][j]):
                worst = min(worst, network_rate_limit(k1, k2, dt, float(m_bar[j]), q[j], q[n + j], h2))
    return margin * worst


def _round_down(v: float, digits: int = 4) -> float:
    """v > 0 rounded down to ``digits`` significant digits."""
    e = math.floor(math.log10(v)) - digits + 1
    return round(math.floor(v / 10.0 ** e) * 10.0 ** e, max(0, -e))


def k_bar_max(trajectory, a: float, horizon: float, step: float = 1e-3) -> float:
    """max over t in [0, horizon] (sampled every ``step``) and the joints of eq. 32's k_bar (1/s), for a core
    Trajectory and blf.a."""
    from blfanbg_ros.core import references as R
    from blfanbg_ros.core.barrier import barrier_widths, k_bar
    n = trajectory.reference.offset.shape[0]
    out = np.empty((R.SAMPLE_ROWS, n))
    worst = 0.0
    for t in np.arange(0.0, horizon + step, step):
        R.sample_trajectory(trajectory, float(t), out)
        for i in range(n):
            y_a, dy_a, y_b, dy_b = barrier_widths(out[R.X_D, i], out[R.DX_D, i], out[R.Y_MIN, i],
                                                  out[R.DY_MIN, i], out[R.Y_MAX, i], out[R.DY_MAX, i])
            worst = max(worst, k_bar(y_a, dy_a, y_b, dy_b, a))
    return worst
