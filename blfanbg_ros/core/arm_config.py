"""Params files for a URDF arm by the gain rule: what ``blfanbg arm-config`` and tools/make_arm_configs.py write.

The gains, drive and torque limits come from ``core/gain_rule.py`` (README, *Gains for another arm*): nothing
here looks at a simulation result.  The rest of the file is ``config/step.yaml`` with every per-joint list
resized, the reference (a step of s rad from q0, or a sinusoid of amplitude s about it) and constant bounds
around it; :func:`rate_doc` scales a file's gains to another period by the rate rule (docs/rate_study.md).
"""

from __future__ import annotations

import os
from typing import Dict, Optional, Sequence

import numpy as np
import yaml

from blfanbg_ros.core import schema
from blfanbg_ros.core.gain_rule import (GEAR_RATIO, ROTOR_INERTIA, apply_rate_rule, k_bar_max, position_limits,
                                        rule_gains)

CONFIG_DIR = schema.shipped_config_dir()
PAPER_DT = 1e-4            # s, the paper's sampling period (config/step.yaml)
K_BAR_HORIZON = 30.0       # s: eq. 32's k_bar is sampled over it (the slowest bound of the paper's files, 0.5 rad/s,
#                            has a 12.6 s period)


def nest(flat: Dict) -> Dict:
    """``{"a.b": v}`` as ``{"a": {"b": v}}``."""
    out: Dict = {}
    for key, value in flat.items():
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def build(robot: str, q0: Sequence[float], s: float, kind: str) -> Dict:
    """The params file (as a YAML document) of ``robot`` from config/step.yaml and the gain rule: a step of ``s``
    rad from ``q0`` (``kind`` "step") or a sinusoid of amplitude ``s`` about it ("periodic")."""
    base = schema.read_params_file(os.path.join(CONFIG_DIR, "step.yaml"))  # what each node gets from it
    rule = rule_gains(robot, q0, s)
    n = len(rule["joints"])
    flats = {}
    for key, node in schema.NODE_NAMES.items():
        flat = dict(base[key])
        for key, value in list(flat.items()):
            if isinstance(value, list) and len(value) == 2 and key != "joints":
                flat[key] = [value[0]] * n
        flat.update({k: v for k, v in rule.items() if k in flat or k == "joints"})
        flat.update({"arm.model": "urdf", "arm.urdf": robot, "arm.link_masses": [1.0] * n,
                     "arm.link_lengths": [1.0] * n, "drive.gear_ratio": [GEAR_RATIO] * n,
                     "drive.rotor_inertia": [ROTOR_INERTIA] * n,
                     # the arm's own drive (rotor inertia ROTOR_INERTIA, not Table 1's): R_m = 6 read as the motor
                     # damping reflected to the joint, mu^2 R_m = 6e-4 N*m*s/rad at the motor, whatever reading the
                     # paper arm's configs use for Table 1 (README, Paper notes 2)
                     "drive.reading": "joint_side_damping"})
        if "initial.position" in flat:
            flat["initial.position"] = list(q0)
        if node == "blfanbg_controller":
            flat["reference.offset"] = [q + s for q in q0] if kind == "step" else list(q0)
            flat["reference.amplitude"] = [0.0 if kind == "step" else s] * n  # one sinusoid per joint
            flat["reference.frequency"] = [0.0 if kind == "step" else 1.0] * n  # rad/s
            flat["reference.phase"] = [0.0] * n
            # constant bounds: a step may overshoot by 0.75 s and start 0.5 s below; a periodic run has 1.5 s
            for side, sign in (("lower", -1.0), ("upper", 1.0)):
                if kind == "step":
                    offset = [q - 0.5 * s for q in q0] if sign < 0 else [q + 1.75 * s for q in q0]
                else:
                    offset = [q + sign * 1.5 * s for q in q0]
                flat[f"bounds.{side}.offset"] = [round(v, 6) for v in offset]
                flat[f"bounds.{side}.amplitude"] = [0.0] * n
                flat[f"bounds.{side}.frequency"] = [0.0] * n
                flat[f"bounds.{side}.phase"] = [0.0] * n
            flat["network.q_diag"] = [60.0] * (2 * n)
        flats[node] = flat
    return split_shared(flats)


def outside_position_limits(robot: str, joints: Sequence[str], q0: Sequence[float], lower: Sequence[float],
                            upper: Sequence[float]) -> list:
    """One line per joint whose start or constant bounds leave the URDF's position limits (nothing reads those
    limits at run time: the simulator does not enforce them, and the controller keeps the arm inside the
    bounds, not inside the limits).  [] when all are inside."""
    limits = position_limits(robot, joints)
    lines = []
    for j, name in enumerate(joints):
        if name not in limits:
            continue
        lo, hi = limits[name]
        out = ([f"start {q0[j]:g} rad"] * (not lo <= q0[j] <= hi)
               + [f"bounds [{lower[j]:g}, {upper[j]:g}] rad"] * (not (lo <= lower[j] and upper[j] <= hi)))
        if out:
            lines.append(f"{name}: {' and '.join(out)} outside the URDF's position limits [{lo:g}, {hi:g}] rad")
    return lines


def split_shared(flats: Dict[str, Dict]) -> Dict:
    """{node: flat} as a params file: what both nodes declare and hold alike goes into ``/**`` (first, so
    each node's own block, written after it, overrides it as rcl applies blocks in file order)."""
    sim, controller = flats["blfanbg_sim"], flats["blfanbg_controller"]
    both = set(schema.params_for("sim")) & set(schema.params_for("controller"))
    shared = [k for k in sim if k in both and k in controller and controller[k] == sim[k]]
    out = {"/**": {"ros__parameters": nest({k: sim[k] for k in shared})}}
    for node, flat in flats.items():
        out[node] = {"ros__parameters": nest({k: v for k, v in flat.items() if k not in shared})}
    return out


def rate_doc(path: str, dt: float, reading: Optional[str] = None) -> Dict:
    """The params file at ``path`` for the period dt: dt set, BLF-ANBG's gains and network.psi by the rate
    rule (gain_rule.apply_rate_rule with the nominal M_bar at the start pose, docs/rate_study.md), the plant's RK4
    sub-steps by plant.substeps_for (the stiffest velocity mode at the start pose, under the file's drive
    reading), drive.reading set if given (else the file's), everything else as it is."""
    from blfanbg_ros.core.plant import drive_from_params, drive_terms, substeps_for
    from blfanbg_ros.core.simulation import load_scenario
    with open(path, encoding="utf-8") as f:
        doc = yaml.safe_load(f)
    reading = reading or load_scenario(path).sim["drive.reading"]
    sc = load_scenario(path, {"sim": {"drive.reading": reading, "dt": dt}, "controller": {"drive.reading": reading}})
    q0 = sc.sim["initial.position"]
    m_bar = np.diag(drive_terms(drive_from_params(sc.controller), np.asarray(q0, dtype=np.float64),
                                np.zeros(len(q0)))[0])  # the controller's nominal M_bar at the start pose
    rule = apply_rate_rule(sc.controller, dt, k_bar_max(sc.trajectory, sc.controller["blf.a"], K_BAR_HORIZON),
                           m_bar=m_bar)
    substeps = substeps_for(sc.plant, q0, dt)
    for block in doc.values():
        params = block["ros__parameters"]
        if "dt" in params:
            params["dt"] = rule["dt"]
        if isinstance(params.get("drive"), dict) and "reading" in params["drive"]:
            params["drive"]["reading"] = reading
        if isinstance(params.get("plant"), dict):
            params["plant"]["substeps"] = substeps
        for key, value in rule.items():
            node, parts = params, key.split(".")
            for part in parts[:-1]:
                node = node.get(part) if isinstance(node, dict) else None
            if isinstance(node, dict) and parts[-1] in node:
                node[parts[-1]] = value
    return doc


def write_params(path: str, doc: Dict, header: str) -> None:
    """``path``: the header comment, then the params file (every list written out, keys in order)."""
    text = yaml.dump(doc, Dumper=schema.NoAliasDumper, sort_keys=False, default_flow_style=None, width=120)
    with open(path, "w", encoding="utf-8") as f:
        f.write(header + text)
