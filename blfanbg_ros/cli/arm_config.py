"""``blfanbg arm-config URDF --q0 ... --size S --out FILE``: a params file for a URDF arm, by the gain rule.

The file is what :mod:`blfanbg_ros.core.arm_config` builds (tools/make_arm_configs.py writes the shipped arm
files with the same functions); ``--dt`` other than the paper's 1e-4 s scales the gains by the rate rule
(docs/rate_study.md), as the shipped ``*_1khz.yaml`` sets are.
"""

from __future__ import annotations

import os
import sys

from blfanbg_ros.core.arm_config import PAPER_DT, build, outside_position_limits, rate_doc, write_params
from blfanbg_ros.core.schema import ParameterError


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
          f"{sc.dt:g} s; run it with: blfanbg simulate {args.out}; on a robot, with controller_node and "
          "-p timing.time_source:=stamps (docs/ros.md, Against a ros2_control robot)")
    c = sc.controller
    for line in outside_position_limits(sc.sim["arm.urdf"], sc.joints, sc.sim["initial.position"],
                                        c["bounds.lower.offset"], c["bounds.upper.offset"]):
        print(f"blfanbg arm-config: warning: {line}: fine in simulation, not on the arm; choose --q0 and --size so "
              "that the start and the bounds lie inside the limits", file=sys.stderr)
    return 0
