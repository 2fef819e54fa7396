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


def effort_limits(source: str, joints: Sequence[str]) -> List[float]:
    """The URDF's <limit effort> of each joint (N*m, joint side)."""
    kind, value, _ = resolve_source(source)
    root = ET.fromstring(value) if kind == "xml" else ET.parse(value).getroot()
    found: Dict[str, float] = {}
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if limit is not None and limit.get("effort") is not None:
            found[joint.get("name")] = float(limit.get("effort"))
    missing = [j for j in joints if j not in found]
    if missing:
        raise ValueError(f"arm.urdf: joints {missing} have no <limit effort>, rule: the gain rule needs them")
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


def apply_rate_rule(flat: Dict, dt: float, k_bar_max: float = 0.0, c: float = RATE_MARGIN) -> Dict:
    """A copy of a controller block's gains for the period dt: ``dt`` set, every gain row (alpha, delta, xi of
    both surfaces) times :func:`rate_scale` (rounded to 4 significant digits, down, so the bound still holds),
    the scales beta, zeta, sigma kept (the schedule keeps its shape; delta > xi still holds)."""
    lam = rate_scale(flat, dt, k_bar_max, c)
    out = {"dt": dt}
    for i in (1, 2):
        for r in GAIN_ROWS:
            key = f"gains.surface{i}.{r}"
            out[key] = [_round_down(lam * v) if lam < 1.0 else v for v in flat[key]]
    return out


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
