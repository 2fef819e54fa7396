"""``blfanbg arm-config ROBOT --q0 ... --size S --out FILE``: a params file for a URDF arm, by the gain rule.

The gains, drive and torque limits come from ``core/gain_rule.py`` (README, *Gains for another arm*): nothing
here looks at a simulation result.  The rest of the file is ``config/step.yaml`` with every per-joint list
resized, the reference (a step of S rad from q0, or a sinusoid of amplitude S about it) and constant bounds
around it.  ``--dt`` other than the paper's 1e-4 s scales the gains by the rate rule (docs/rate_study.md), as
the shipped ``*_1khz.yaml`` sets are.  ``tools/make_arm_configs.py`` writes the shipped arm files with the
same functions.
"""

from __future__ import annotations

import os
from typing import Dict, Optional, Sequence

import numpy as np
import yaml

from blfanbg_ros.core import schema
from blfanbg_ros.core.gain_rule import GEAR_RATIO, ROTOR_INERTIA, apply_rate_rule, k_bar_max, rule_gains
from blfanbg_ros.core.schema import ParameterError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIG_DIR = os.path.join(ROOT, "config")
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




# ---------------------------------------------------------------- the command

def add_arguments(p) -> None:
    p.add_argument("robot", metavar="URDF", help="the arm: an example-robot-data name (ur5, panda, xarm7, ...; "
                   "docs/parameters.md lists them), a URDF file or a package:// URI")
    p.add_argument("--q0", type=float, nargs="+", metavar="RAD",
                   help="start pose, one angle per joint of the chain (default: every joint at 0)")
    p.add_argument("--size", type=float, default=0.2, metavar="RAD",
                   help="the step's size, or the periodic reference's amplitude, on every joint (default 0.2): "
                        "the rule's design error s")
    p.add_argument("--kind", choices=("step", "periodic"), default="step",
                   help="a step of --size from q0, or q0 + size sin(t) (default step)")
    p.add_argument("--dt", type=float, default=PAPER_DT, metavar="S",
                   help="control period (default 1e-4, the paper's); another scales the gains by the rate rule, "
                        "as the shipped *_1khz.yaml sets (docs/rate_study.md)")
    p.add_argument("--out", required=True, metavar="FILE.yaml", help="the params file to write")


def run(args) -> int:
    import math
    import tempfile

    from blfanbg_ros.core.schema import check_output_file
    from blfanbg_ros.core.simulation import load_scenario
    check_output_file("--out", args.out)
    if not (math.isfinite(args.size) and 0.0 < args.size < 1.0):  # it is the scale beta of eq. 18, in (0, 1)
        raise ParameterError(f"--size: {args.size}, rule: an angle in (0, 1) rad (the rule's design error s is the "
                             "gains' scale beta, which eq. 18 needs below 1)")
    if args.q0 is not None and not all(math.isfinite(v) for v in args.q0):
        raise ParameterError(f"--q0: {args.q0}, rule: finite angles (rad)")
    if not (math.isfinite(args.dt) and args.dt > 0.0):
        raise ParameterError(f"--dt: {args.dt}, rule: a finite period > 0 (s)")
    try:
        from blfanbg_ros.core.urdf import load_chain, resolve_source
        joints = load_chain(args.robot)[1]
        kind, value, _ = resolve_source(args.robot)
        if kind == "file" and value == args.robot.strip():  # a path (not a name or package:// URI): made absolute,
            args.robot = os.path.abspath(value)               # so the file works from any directory
        q0 = list(args.q0) if args.q0 is not None else [0.0] * len(joints)
        if len(q0) != len(joints):
            raise ParameterError(f"--q0: {len(q0)} angles, rule: one per joint of the chain ({len(joints)}: "
                                 f"{', '.join(joints)})")
        doc = build(args.robot, q0, args.size, args.kind)
    except ParameterError:
        raise
    except ValueError as exc:  # the URDF or its limits (core.urdf, core.gain_rule): one line naming the field
        raise ParameterError(str(exc)) from None
    command = (f"blfanbg arm-config {args.robot} --q0 {' '.join(f'{v:g}' for v in q0)} --size {args.size:g} "
               f"--kind {args.kind} --dt {args.dt:g} --out {args.out}")
    header = (f"# {args.robot}: BLF-ANBG on a {args.kind} of {args.size:g} rad, gains and drive by the rule of\n"
              "# blfanbg_ros/core/gain_rule.py (README: 'Gains for another arm'), written by\n"
              f"#   {command}\n"
              + (f"# dt = {args.dt:g} s: BLF-ANBG's gains and network.psi by the rate rule, plant.substeps by\n"
                 "# core/plant.py substeps_for (docs/rate_study.md).\n" if args.dt != PAPER_DT else "")
              + "# /** holds what both nodes share; a node's own block, after it, overrides it (rcl applies the\n"
              "# blocks in file order).\n")
    # written beside --out and checked as the nodes check it (load_scenario) before it takes --out's name, so a
    # file the schema refuses is never left behind
    fd, tmp = tempfile.mkstemp(prefix=".arm-config-", suffix=".yaml", dir=os.path.dirname(os.path.abspath(args.out)))
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # a params file as open() would make it (mkstemp's are private)
    try:
        write_params(tmp, doc, header)
        if args.dt != PAPER_DT:
            write_params(tmp, rate_doc(tmp, args.dt), header)
        sc = load_scenario(tmp)
        os.replace(tmp, args.out)
    except ParameterError as exc:  # a rule the written file breaks: named by --out, not by the temporary name
        raise ParameterError(str(exc).replace(tmp, args.out)) from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    print(f"wrote {args.out}: {sc.sim['arm.urdf']}, {len(sc.joints)} joints ({', '.join(sc.joints)}), dt = "
          f"{sc.dt:g} s; run it with: blfanbg simulate {args.out}")
    return 0
