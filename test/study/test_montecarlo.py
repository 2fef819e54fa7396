"""The Monte Carlo spec (config/sweeps/montecarlo_table5.yaml), `blfanbg sweep summary`, and the sweep's own
throughput figures (computed from the measured run times; no test asserts a time)."""

import dataclasses

import numpy as np
import pytest
import yaml

from blfanbg_ros.cli.main import main
from blfanbg_ros.core.schema import load_params_file
from blfanbg_ros.study import run as run_mod
from blfanbg_ros.study.errors import ResultsError
from blfanbg_ros.study.points import expand
from blfanbg_ros.study.spec import load_spec, write_variant
from blfanbg_ros.study.store import read_results
from blfanbg_ros.study.summary import QUANTILES, summarize
from blfanbg_ros.study.sweep import run_sweep

from conftest import config

from .test_sweep import InProcess

SPEC = config("sweeps/montecarlo_table5.yaml")
# Table 5's values (paper) -> the spec draws each on [0, 2x]
TABLE5 = {"errors.inertia_scale": 0.15, "errors.coriolis_scale": 0.25, "errors.gravity_scale": 0.2,
          "errors.rotor_inertia_scale": 0.1, "load.amplitude": 10.0}


def few(spec, draws, seed=None):
    r = dataclasses.replace(spec.random, draws=draws, seed=spec.random.seed if seed is None else seed)
    return dataclasses.replace(spec, random=r)


def test_the_shipped_spec_draws_table5_reproducibly_and_pairs_the_controllers():
    spec = load_spec(SPEC)
    assert spec.random.draws == 1000 and spec.controllers == ("blf_anbg", "blf_gss", "smc", "pd_gravity")
    base = load_params_file(spec.base)["sim"]
    for a in spec.random.axes:  # uniform on [0, 2x] the base file's (= Table 5's) value
        (name,) = a.params
        paper = np.atleast_1d(base[name])
        assert np.all(paper == TABLE5[name]) and a.distribution == ("uniform", (0.0, 2 * TABLE5[name]))
    points = expand(few(spec, 6))  # every point validated by the schema; the full 4,000 cost ~5 s
    assert len(points) == 4 * 6 and [p.key for p in points] == [p.key for p in expand(few(spec, 6))]
    assert [p.key for p in points] != [p.key for p in expand(few(spec, 6, seed=2))]
    for p in points:
        assert p.sim["drive.reading"] == p.ctl["drive.reading"] == "rm_joint_side"  # pinned, not the default
        for name, paper in TABLE5.items():
            assert np.all((0.0 <= np.asarray(p.sim[name])) & (np.asarray(p.sim[name]) <= 2 * paper))
    draws = [[p.axes for p in points if p.controller == c] for c in spec.controllers]
    assert all(d == draws[0] for d in draws)  # the same draws for every controller: a paired comparison
    assert len({str(d) for d in draws[0]}) == 6
    assert points[0].sim["load.amplitude"][0] != points[0].sim["load.amplitude"][1]  # one draw per joint


def tiny_montecarlo(tmp_path, draws=4):
    """The shipped spec with 4 draws of 0.2 s for BLF-ANBG and BLF-GSS (the summary's pair)."""
    return write_variant(SPEC, str(tmp_path), draws=draws, duration=0.2, controllers=["blf_anbg", "blf_gss"])


def test_a_tiny_montecarlo_gives_the_summary_table_figure_and_throughput(tmp_path, monkeypatch, capsys):
    path, out = tiny_montecarlo(tmp_path), str(tmp_path / "mc")
    measured = []
    real = run_mod.run_point

    def timed(task):
        o = real(task)
        measured.append(o.run_s)
        return o
    monkeypatch.setattr(run_mod, "run_point", timed)
    s = run_sweep(path, out, InProcess(), progress=False)
    assert (s.points, s.ran, s.errors, s.nonfinite) == (8, 8, 0, 0)
    # the throughput figures are the measured times, consistently combined
    assert len(measured) == 8 and all(t > 0 for t in measured) and s.run_s == pytest.approx(sum(measured))
    assert s.workers == 1 and 0 < s.run_s <= s.wall_s and s.validate_s > 0 and s.record_s > 0
    assert s.points_per_s() == pytest.approx(8 / s.wall_s)
    assert s.parent_overhead_ms() == pytest.approx(1e3 * (s.validate_s + s.record_s) / 8)
    assert s.idle_ms() == pytest.approx(1e3 * (s.wall_s - s.run_s) / 8)
    line = s.throughput()
    assert f"{s.points_per_s():.1f} points/s" in line and f"{s.parent_overhead_ms():.3f} ms in the parent" in line

    summ = summarize(out)
    assert summ.controllers == ("blf_anbg", "blf_gss") and summ.points == 8 and summ.reading == ("rm_joint_side",)
    rows = read_results(out).to_pylist()
    for c in summ.controllers:  # each point's worst joint, quantiles over the draws
        band = [max(r["error_band_rad"] for r in rows if r["key"] == k)
                for k in dict.fromkeys(r["key"] for r in rows if r["controller"] == c)]
        d = summ.dists[(c, "error_band_rad")]
        assert len(d.values) == 4 and d.quantiles == tuple(np.quantile(band, QUANTILES))
        margin = summ.dists[(c, "min_margin_rad")]
        kept = [all(r["min_margin_rad"] >= 0 for r in rows if r["key"] == k)
                for k in dict.fromkeys(r["key"] for r in rows if r["controller"] == c)]
        assert margin.kept_fraction == np.mean(kept) and margin.values.min() == min(
            r["min_margin_rad"] for r in rows if r["controller"] == c)
    a, g = (np.array(summ.dists[(c, "error_band_rad")].values) for c in summ.controllers)
    assert summ.paired.pairs == 4
    verdict = "Yes" if (a.mean() < g.mean() and np.median(a) < np.median(g)) else \
        "No" if (a.mean() >= g.mean() and np.median(a) >= np.median(g)) else "Mixed"
    assert summ.answer().startswith(verdict + ": ") and "drive.reading rm_joint_side" in summ.answer()

    first = {r["key"] for r in rows if r["point"] in (0, 4)}  # draw 0 of each: a subset, as of a smaller spec
    assert summarize(out, first).points == 2 and summarize(out, first).paired.pairs == 1
    png, md = tmp_path / "mc.png", tmp_path / "mc.md"
    assert main(["sweep", "summary", out, "--out", str(png), "--markdown", str(md), "--spec", path]) == 0
    printed = capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| BLF-ANBG | error_band_rad | 4 | 0 |" in printed and "Does the network help on average?" in printed
    assert md.read_text().strip() in printed


def test_a_results_directory_without_the_metrics_is_one_line(tmp_path):
    path, out = tiny_montecarlo(tmp_path, draws=1), str(tmp_path / "mc")
    with open(path) as stream:
        doc = yaml.safe_load(stream)
    doc["metrics"].remove("error_band_rad")
    with open(path, "w") as stream:
        yaml.safe_dump(doc, stream)
    run_sweep(path, out, InProcess(), progress=False)
    with pytest.raises(ResultsError, match=r"has no error_band_rad column, rule: a sweep whose spec keeps"):
        summarize(out)


def test_paper_refuses_unusable_montecarlo_results_before_any_run(tmp_path, capsys):
    assert main(["paper", "--montecarlo", str(tmp_path / "none"), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"blfanbg paper: error: RESULTS: {tmp_path / 'none'} does not exist, rule: a directory "
                   "written by blfanbg sweep"]
    (tmp_path / "empty").mkdir()
    assert main(["paper", "--montecarlo", str(tmp_path / "empty"), "--out", str(tmp_path / "p")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"blfanbg paper: error: RESULTS: {tmp_path / 'empty'} holds no part-*.parquet, rule: a directory written by "
        "blfanbg sweep"]
    assert not (tmp_path / "p").exists()
