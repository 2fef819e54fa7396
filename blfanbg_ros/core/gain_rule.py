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
