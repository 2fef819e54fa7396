"""The sensitivity section of ``blfanbg paper`` (issue 11, item 2): readings table, flip bracket, maps.

Runs are short (2.2 s for the readings, 0.5 s for the map points) and grids coarse; what is asserted is
what the physics fixes at any duration: at joint_side_damping's 0.06 N*m*s/rad of joint-side damping
BLF-ANBG overshoots through y_max on the step, at rm_joint_side's 6 N*m*s/rad (the default) it does not.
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


def test_the_configs_use_the_reading_the_criterion_picks(sens):
    # README, Paper notes 2: the default is the feasible named reading closest to the paper's own simulation
    from blfanbg_ros.core.schema import load_schema
    assert set(sens.closeness) == {"joint_side_damping", "rm_joint_side"}   # literal is infeasible
    assert sens.pick == report.configs_reading() == load_schema()["drive.reading"].default
    for config in {s.config for s in report.all_specs()}:   # every config the report runs reads R_m alike
        blocks = S.config_blocks(config)
        assert blocks["sim"]["drive.reading"] == blocks["controller"]["drive.reading"] == sens.pick, config
    scores = sens.closeness
    assert scores["rm_joint_side"].figure_runs_outside == 0 < scores["joint_side_damping"].figure_runs_outside
    md = "\n".join(S.markdown(sens))
    assert f"**Pick: {sens.pick}**, the reading the configs use" in md


def _closeness(name, outside, mean):
    return S.Closeness(name, outside, 10, mean, mean, 36, 0.0)


def test_the_criterion_ranks_leaving_the_bounds_before_rise_times():
    assert S.criterion_pick([_closeness("a", 1, 0.01), _closeness("b", 0, 0.9)]) == "b"
    assert S.criterion_pick([_closeness("a", 0, 0.3), _closeness("b", 0, 0.2), _closeness("c", 2, 0.0)]) == "b"


def _fake_metrics(rise_factor, outside=()):
    """Every report run with every rise time = the paper's x rise_factor (None: never rises)."""
    cells = S.paper_rise_cells()
    keys = {k for k, _ in cells} | set(S.figure_run_keys())
    m = {k: {"constraint_violated": k in outside,
             "joints": [{"rise_time_s": None, "overshoot_rad": 0.25 * (j + 1)} for j in range(2)]} for k in keys}
    for (k, joint), printed in cells.items():
        m[k]["joints"][joint - 1]["rise_time_s"] = None if rise_factor is None else printed * rise_factor
    return m


def test_closeness_measures_against_a_hand_computation():
    c = S.closeness("x", _fake_metrics(2.0, outside=("step/smc", "periodic/pd_gravity")))
    assert c.cells == 36 and c.figure_runs == 10 and c.figure_runs_outside == 2   # 3 tables' cells, 5 x 2 runs
    assert c.mean_log_rise == pytest.approx(0.6931471805599453) == c.median_log_rise   # ln 2
    assert c.blf_anbg_step_overshoot_rad == 0.5
    assert S.closeness("x", _fake_metrics(None)).mean_log_rise == float("inf")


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
    return S.Sensitivity(TEST_LEVEL, 2.2, readings, feasible, table, S.Bracket([], [], [], 0.5, 2.2), {})


def test_a_headline_note_names_the_reading_and_says_whether_feasible_readings_agree():
    n = len(S.CLAIM_IDS)
    same = {"a": [("c", "holds", "")] * n, "b": [("c", "holds", "")] * n, "x": [("c", "does not hold", "")] * n}
    note = S.headline_note(_fake(same, {"a": True, "b": True, "x": False}), 0)
    assert f"Reading: {report.configs_reading()}" in note and "does not change" in note and "infeasible" in note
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
