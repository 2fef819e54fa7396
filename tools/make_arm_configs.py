"""Write config/ur5_step.yaml and config/panda_periodic.yaml from config/step.yaml and the gain rule, and the
1 kHz sets (config/*_1khz.yaml) from those and the paper's files by the rate rule.

``python tools/make_arm_configs.py [--out DIR]`` (needs example-robot-data; DIR defaults to config/, and a 1 kHz
set whose source this run wrote is made from that copy).  The rules are
blfanbg_ros/core/gain_rule.py (the rate rule: docs/rate_study.md); test/core/test_arm_configs.py checks that
the shipped files are what this script writes, so nobody edits a gain by hand.
"""

import os
import sys

import numpy as np
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "config")  # where the files go (--out)
sys.path.insert(0, ROOT)

from blfanbg_ros.core import schema  # noqa: E402
from blfanbg_ros.core.gain_rule import GEAR_RATIO, ROTOR_INERTIA, apply_rate_rule, k_bar_max, rule_gains  # noqa: E402
from blfanbg_ros.core.plant import drive_from_params, drive_terms, substeps_for  # noqa: E402
from blfanbg_ros.core.simulation import load_scenario  # noqa: E402

ARMS = {
    # file: (robot, start pose q0 = reference offset, design error s, step or periodic)
    "ur5_step.yaml": ("ur5", [0.0, -1.0, 1.0, 0.0, 0.0, 0.0], 0.2, "step"),
    "panda_periodic.yaml": ("panda", [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785], 0.2, "periodic"),
}

RATES = {
    # file: (source file in config/, control period dt in s, drive.reading: None keeps the source file's)
    # The paper arm's 1 kHz sets pin rm_joint_side: under it the paper arm keeps its constraints (the README's
    # torque-saturation finding: under joint_side_damping BLF-ANBG overshoots through the bound at every rate),
    # and it is the default the lead is moving to; pinned here so the sets do not change meaning with the default.
    "step_1khz.yaml": ("step.yaml", 1e-3, "rm_joint_side"),
    "periodic_1khz.yaml": ("periodic.yaml", 1e-3, "rm_joint_side"),
    "ur5_step_1khz.yaml": ("ur5_step.yaml", 1e-3, None),
    "panda_periodic_1khz.yaml": ("panda_periodic.yaml", 1e-3, None),
}
K_BAR_HORIZON = 30.0  # s: eq. 32's k_bar is sampled over it (the slowest bound of the paper's files, 0.5 rad/s,
#                       has a 12.6 s period)


def nest(flat):
    out = {}
    for key, value in flat.items():
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def build(robot, q0, s, kind):
    base = schema.read_params_file(os.path.join(ROOT, "config", "step.yaml"))  # what each node gets from it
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


def split_shared(flats):
    """{node: flat} as a params file: what both nodes declare and hold alike goes into ``/**`` (first, so
    each node's own block, written after it, overrides it as rcl applies blocks in file order)."""
    sim, controller = flats["blfanbg_sim"], flats["blfanbg_controller"]
    both = set(schema.params_for("sim")) & set(schema.params_for("controller"))
    shared = [k for k in sim if k in both and k in controller and controller[k] == sim[k]]
    out = {"/**": {"ros__parameters": nest({k: sim[k] for k in shared})}}
    for node, flat in flats.items():
        out[node] = {"ros__parameters": nest({k: v for k, v in flat.items() if k not in shared})}
    return out


class NoAliases(yaml.SafeDumper):
    """rcl's params-file parser refuses YAML anchors and aliases: write every list out."""

    def ignore_aliases(self, data):
        return True


def rate_file(source, dt, reading=None):
    """The params file ``config/<source>`` for the period dt: dt set, BLF-ANBG's gains and network.psi by the rate
    rule (gain_rule.apply_rate_rule with the nominal M_bar at the start pose, docs/rate_study.md), the plant's RK4 sub-steps by plant.substeps_for (the
    stiffest velocity mode at the start pose, under the file's drive reading), drive.reading set if given
    (else the source's), everything else as it is."""
    path = os.path.join(OUT, source)
    if not os.path.exists(path):  # a paper config, which this script does not write
        path = os.path.join(ROOT, "config", source)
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


def write(name, doc, header):
    """OUT/<name>: the header comment, then the params file (every list written out, keys in order)."""
    text = yaml.dump(doc, Dumper=NoAliases, sort_keys=False, default_flow_style=None, width=120)
    with open(os.path.join(OUT, name), "w", encoding="utf-8") as f:
        f.write(header + text)
    print("wrote", name)


def main():
    global OUT
    import argparse
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=OUT, help="directory to write the files into (default: config/)")
    OUT = os.path.abspath(p.parse_args().out)
    for name, (robot, q0, s, kind) in ARMS.items():
        write(name, build(robot, q0, s, kind),
              f"# {robot} from example-robot-data, BLF-ANBG on a {kind} of {s} rad; gains and drive by the rule of\n"
              "# blfanbg_ros/core/gain_rule.py (README: 'Gains for another arm').  Generated by\n"
              "# tools/make_arm_configs.py: do not edit by hand.  /** holds what both nodes share; a node's\n"
              "# own block, after it, overrides it (rcl applies the blocks in file order).\n")
    for name, (source, dt, reading) in RATES.items():
        write(name, rate_file(source, dt, reading),
              f"# config/{source} at dt = {dt:g} s: BLF-ANBG's gains (alpha, delta, xi of both surfaces) scaled\n"
              "# by the rate rule of blfanbg_ros/core/gain_rule.py (docs/rate_study.md): max(k1) + max(k2) <= c / dt,\n"
              "# c = 1, half the sampled loop's stability limit 2; plant.substeps by the rule of core/plant.py\n"
              "# substeps_for (RK4 within half its limit on the stiffest mode); network.psi capped by the network\n"
              "# rule (gain_rule.network_rate_cap: half the Euler update's sampled limit).\n"
              + (f"# drive.reading {reading} is pinned (tools/make_arm_configs.py RATES).\n" if reading else "")
              + "# Generated by tools/make_arm_configs.py: do not edit by hand.  /** holds what both nodes share; a\n"
              "# node's own block, after it, overrides it.\n")


if __name__ == "__main__":
    main()
