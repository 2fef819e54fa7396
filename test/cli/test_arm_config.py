"""``blfanbg arm-config``: a params file for a URDF arm by the gain rule (core/gain_rule.py), as the shipped
arm configs are written, refused in one line when it cannot be."""

import os

import numpy as np
import pytest
import yaml

from blfanbg_ros.cli import main as cli
from blfanbg_ros.core.gain_rule import GEAR_RATIO, effort_limits
from blfanbg_ros.core.simulation import load_scenario, simulate
from blfanbg_ros.core.urdf import load_chain

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
UR5_Q0 = ["0", "-1", "1", "0", "0", "0"]  # tools/make_arm_configs.py ARMS


def params(path):
    with open(path, encoding="utf-8") as f:
        return yaml.safe_load(f)


@pytest.mark.parametrize("dt, shipped", [([], "ur5_step.yaml"), (["--dt", "0.001"], "ur5_step_1khz.yaml")])
def test_the_shipped_ur5_files_are_what_the_command_writes(tmp_path, capsys, dt, shipped):
    out = tmp_path / "ur5.yaml"
    assert cli.main(["arm-config", "ur5", "--q0", *UR5_Q0, "--size", "0.2", *dt, "--out", str(out)]) == 0
    assert params(out) == params(os.path.join(ROOT, "config", shipped))
    assert f"blfanbg simulate {out}" in capsys.readouterr().out
    assert "blfanbg arm-config ur5 --q0 0 -1 1 0 0 0" in out.read_text()  # the header says how it was made


def test_an_arm_not_shipped_gets_a_file_the_nodes_accept_and_blf_anbg_keeps_its_bounds(tmp_path):
    out = tmp_path / "xarm7.yaml"
    assert cli.main(["arm-config", "xarm7", "--kind", "periodic", "--out", str(out)]) == 0
    sc = load_scenario(str(out))
    chain, joints = load_chain("xarm7")
    assert sc.joints == list(joints) and sc.sim["initial.position"] == [0.0] * 7
    np.testing.assert_allclose(sc.sim["torque.max"], GEAR_RATIO * np.asarray(effort_limits("xarm7", joints)))
    r = simulate(sc, "blf_anbg", duration=0.5)
    assert np.minimum(r.q - r.y_min, r.y_max - r.q).min() > 0.0


@pytest.mark.parametrize("args, needle", [
    (["nope"], "arm.urdf: 'nope' is not a URDF source"),
    (["ur5", "--q0", "0", "1"], "--q0: 2 angles, rule: one per joint of the chain (6: shoulder_pan_joint"),
    (["ur5", "--size", "0"], "--size: 0.0, rule: an angle in (0, 1) rad"),
    (["ur5", "--size", "3"], "--size: 3.0, rule: an angle in (0, 1) rad"),
    (["ur5", "--q0", "nan", "0", "0", "0", "0", "0"], "--q0: [nan, 0.0, 0.0, 0.0, 0.0, 0.0], rule: finite angles"),
    (["ur5", "--dt", "nan"], "--dt: nan, rule: a finite period > 0"),

    (["double_pendulum"], "arm.urdf: joints ['joint1', 'joint2'] have <limit effort> [0.0, 0.0], rule:")])
def test_what_cannot_be_written_is_one_line_and_leaves_no_file(tmp_path, capsys, args, needle):
    assert cli.main(["arm-config", *args, "--out", str(tmp_path / "c.yaml")]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert os.listdir(tmp_path) == []


def test_a_rule_the_written_file_breaks_names_out_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    """The file is checked under a temporary name before it takes --out's: the error names --out's path."""
    from blfanbg_ros.core import simulation
    from blfanbg_ros.core.schema import ParameterError

    def refuse(path, overrides=None):
        raise ParameterError(f"{path}: blfanbg_sim: dt: a rule the file breaks")

    # every subcommand module imported first: cli.main builds its whole parser, and a module imported for the
    # first time under the patch (bringup, simulate: `from ...simulation import load_scenario`) kept `refuse`
    # for the rest of the worker, failing later tests there (seen: bringup and simulate refusing step.yaml)
    cli.build_parser()
    monkeypatch.setattr(simulation, "load_scenario", refuse)
    out = tmp_path / "c.yaml"
    assert cli.main(["arm-config", "ur5", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"blfanbg arm-config: error: {out}: blfanbg_sim: dt: a rule the file breaks", err
    assert os.listdir(tmp_path) == []


def test_the_file_is_readable_as_any_file_and_a_relative_urdf_path_is_made_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    out = tmp_path / "paper.yaml"
    old = os.umask(0o022)
    try:
        assert cli.main(["arm-config", "urdf/paper_2dof.urdf", "--out", str(out)]) == 0
    finally:
        os.umask(old)
    assert os.stat(out).st_mode & 0o777 == 0o644  # not mkstemp's 0600: nodes under another user read it
    assert params(out)["/**"]["ros__parameters"]["arm"]["urdf"] == os.path.join(ROOT, "urdf", "paper_2dof.urdf")


def test_a_start_or_bounds_outside_the_urdf_position_limits_is_warned_of_joint_by_joint(tmp_path, capsys):
    """The Panda's joint 4 lives in [-3.0718, -0.0698] rad and joint 6 in [-0.0175, 3.7525] (its URDF): the
    default q0 = 0 is outside both.  Nothing reads those limits at run time, so the file is still written."""
    out = tmp_path / "panda.yaml"
    assert cli.main(["arm-config", "panda", "--out", str(out)]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    advice = "fine in simulation, not on the arm; choose --q0 and --size so that the start and the bounds lie inside"
    assert warnings == [
        "blfanbg arm-config: warning: panda_joint4: start 0 rad and bounds [-0.1, 0.35] rad outside the URDF's "
        f"position limits [-3.0718, -0.0698] rad: {advice} the limits",
        "blfanbg arm-config: warning: panda_joint6: bounds [-0.1, 0.35] rad outside the URDF's "  # 0 itself is inside
        f"position limits [-0.0175, 3.7525] rad: {advice} the limits"]
    assert out.is_file()
    # a start inside whose step's bounds (q0 - 0.5 s, q0 + 1.75 s) are not: the bounds alone are named
    assert cli.main(["arm-config", "panda", "--q0", "0", "0", "0", "-0.1", "0", "1.5", "0", "--out", str(out)]) == 0
    assert [line for line in capsys.readouterr().err.splitlines() if "warning" in line] == [
        "blfanbg arm-config: warning: panda_joint4: bounds [-0.2, 0.25] rad outside the URDF's position limits "
        f"[-3.0718, -0.0698] rad: {advice} the limits"]
    assert cli.main(["arm-config", "panda", "--q0", "0", "0", "0", "-1.5", "0", "1.5", "0", "--out", str(out)]) == 0
    assert "warning" not in capsys.readouterr().err


def test_position_limits_are_the_revolute_joints_own(tmp_path):
    """A continuous joint has none; a <transmission>'s <joint> reference (the UR5's URDF has them) is no joint
    and does not hide the real one's limits."""
    from blfanbg_ros.core.gain_rule import position_limits
    urdf = tmp_path / "arm.urdf"
    urdf.write_text("""<robot name="a">
      <link name="base"/><link name="l1"/><link name="l2"/>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
        <limit lower="-1.5" upper="2.0" effort="10" velocity="1"/></joint>
      <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/><limit effort="5" velocity="1"/></joint>
      <transmission name="t1"><joint name="j1"><hardwareInterface>x</hardwareInterface></joint></transmission>
    </robot>""")
    assert position_limits(str(urdf), ["j1", "j2"]) == {"j1": (-1.5, 2.0)}
    assert effort_limits(str(urdf), ["j1", "j2"]) == [10.0, 5.0]
