"""The sensitivity section of ``blfanbg paper`` (issue 11, item 2): readings table, flip bracket, maps.

Runs are short (2.2 s for the readings, 0.5 s for the map points) and grids coarse; what is asserted is
what the physics fixes at any duration: at the default reading's 0.06 N*m*s/rad of joint-side damping
BLF-ANBG overshoots through y_max on the step (README, *What reproduces*), at 6 N*m*s/rad it does not.
"""

import argparse
import os

import pytest

from blfanbg_ros.core.metrics import run_metrics
from blfanbg_ros.core.simulation import load_scenario, simulate
from blfanbg_ros.paper import report
from blfanbg_ros.paper import sensitivity as S

TEST_LEVEL = S.Level("test", 2.2, 0.5, (0.06, 6.0, 3), (1.0, 2.0, 2), 0.5)
VERDICTS = {"holds", "holds only in part", "holds only under stated conditions", "does not hold"}


@pytest.fixture(scope="module")
def sens():
    return S.run_sensitivity(TEST_LEVEL, 10.0, jobs=1, maps=False)


def test_the_readings_table_has_one_row_per_claim_and_reading(sens):
    names = [r.name for r in sens.readings]
    assert names[:3] == ["literal", "joint_side_damping", "rm_joint_side"]
    assert len(names) == 3 + 2 * len(sens.bracket.intervals) and len(set(names)) == len(names)
    rows = sens.rows()
    assert len(rows) == len(S.CLAIM_IDS) * len(names)
    assert {(c, n) for c, n, _, _ in rows} == {(c, n) for c in S.CLAIM_IDS for n in names}
    assert all(v in VERDICTS for _, _, _, v in rows)
    damping = {n: d for _, n, d, _ in rows}
    assert damping["literal"] == pytest.approx(600.0) and damping["rm_joint_side"] == pytest.approx(6.0)
    assert damping["joint_side_damping"] == pytest.approx(0.06)
    md = "\n".join(S.markdown(sens))
    assert md.count("\n| 4.2 constraints | ") == len(names)


def test_the_constraint_verdict_flips_with_the_reading_as_the_physics_requires(sens):
    verdict = {r.name: sens.table[r.name][S.CONSTRAINT_CLAIM][1] for r in sens.readings}
    # 0.06 N*m*s/rad: saturated BLF-ANBG leaves y_max, kept only unsaturated; 6 N*m*s/rad: kept
    assert verdict["joint_side_damping"] == "holds only under stated conditions"
    assert verdict["rm_joint_side"] == "holds"
    # the literal reading "keeps" them only because the arm hardly moves: it is marked infeasible
    assert sens.feasible == {**{r.name: True for r in sens.readings}, "literal": False}
    assert sens.table["literal"][S.DRIVE_CLAIM][1] == "does not hold"
    assert sens.table["rm_joint_side"][S.DRIVE_CLAIM][1] == "holds"
    changes, per = sens.across(S.CONSTRAINT_CLAIM)
    assert changes and "literal" not in per


def _kept_by_simulate(damping, duration):
    over = {"drive.reading": "rm_joint_side", "drive.motor_damping": [damping, damping]}
    sc = load_scenario(os.path.join(report.CONFIG_DIR, "step.yaml"),
                       {"sim": over, "controller": {**over, "controller.type": "blf_anbg"}})
    r = simulate(sc, duration=duration)
    return not run_metrics(r, sc.controller["metrics.steady_start"], sc.controller["metrics.jitter_window"]
                           ).constraint_violated


def test_the_flip_bracket_holds_a_kept_and_a_violated_damping_by_direct_simulate_runs(sens):
    b = sens.bracket
    assert len(b.intervals) == 1, b
    lo, hi, kept_lo = b.intervals[0]
    assert 0.06 <= lo < hi <= 6.0 and hi / lo <= 1.0 + TEST_LEVEL.resolution
    assert _kept_by_simulate(lo, b.duration) == kept_lo
    assert _kept_by_simulate(hi, b.duration) == (not kept_lo)
    assert not kept_lo   # more damping keeps them: violated below, kept above


def _fake(table, feasible):
    readings = [S.Reading(n, "rm_joint_side") for n in table]
    return S.Sensitivity(TEST_LEVEL, 2.2, readings, feasible, table, S.Bracket([], [], [], 0.5, 2.2))


def test_a_headline_note_names_the_reading_and_says_whether_feasible_readings_agree():
    n = len(S.CLAIM_IDS)
    same = {"a": [("c", "holds", "")] * n, "b": [("c", "holds", "")] * n, "x": [("c", "does not hold", "")] * n}
    note = S.headline_note(_fake(same, {"a": True, "b": True, "x": False}), 0)
    assert "Reading: joint_side_damping" in note and "does not change" in note and "infeasible" in note
    differ = dict(same, b=[("c", "does not hold", "")] * n)
    note = S.headline_note(_fake(differ, {"a": True, "b": True, "x": False}), 0)
    assert "CHANGES" in note and "b: does not hold" in note and "x: " not in note.split("infeasible")[0]
    fixed = S.headline_note(_fake(differ, {"a": True, "b": True, "x": False}), S.CLAIM_IDS.index("numbers"))
    assert "not computed" in fixed


def test_the_maps_mark_where_each_controller_keeps_the_constraints(tmp_path):
    maps = S.run_maps(str(tmp_path), TEST_LEVEL, jobs=1, fmt="png")
    assert [m.label for m in maps] == [label for _, _, label in S.MAP_CONTROLLERS]
    for m in maps:
        assert os.path.getsize(tmp_path / m.figure) > 10_000
        assert len(m.kept) == 3 * 2
    blf = maps[0].kept
    assert blf[(0.06, 1.0)] is False and blf[(6.0, 1.0)] is True


def test_the_cli_option_defaults_to_quick_and_refuses_other_levels():
    from blfanbg_ros.cli.paper import add_arguments
    p = argparse.ArgumentParser()
    add_arguments(p)
    assert p.parse_args([]).sensitivity == "quick"
    assert p.parse_args(["--sensitivity", "off"]).sensitivity == "off"
    with pytest.raises(SystemExit):
        p.parse_args(["--sensitivity", "most"])
    assert set(S.LEVELS) == {"quick", "full"}
