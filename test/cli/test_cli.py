"""The offline command line, run as a user runs it (subprocess, installed console script)."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BLFANBG = [sys.executable, "-m", "blfanbg_ros.cli.main"]


def run(*args, **kwargs):
    kwargs.setdefault("timeout", 600)
    return subprocess.run(BLFANBG + list(args), cwd=ROOT, capture_output=True, text=True, **kwargs)


def test_simulate_prints_table_and_writes_json_and_plot(tmp_path):
    out_json, out_png = tmp_path / "m.json", tmp_path / "p.png"
    p = run("simulate", "config/step.yaml", "--duration", "0.5", "--json", str(out_json), "--plot", str(out_png))
    assert p.returncode == 0, p.stderr
    assert "joint1" in p.stdout and "rise s" in p.stdout
    m = json.loads(out_json.read_text())
    assert m["scenario"] == "step" and m["controller"] == "blf_anbg"
    assert m["duration_s"] == 0.5 and m["dt_s"] == 0.0001 and isinstance(m["constraint_violated"], bool)
    keys = {"name", "rise_time_s", "error_band_rad", "jitter_rad", "overshoot_rad", "min_margin_rad",
            "saturated_fraction", "peak_torque_nm"}
    assert all(keys <= set(j) for j in m["joints"]) and len(m["joints"]) == 2
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_controller_override_and_three_joints(tmp_path):
    p = run("simulate", "config/planar3_step.yaml", "--controller", "smc", "--duration", "0.2")
    assert p.returncode == 0, p.stderr
    assert "planar3_step / smc" in p.stdout and "joint3" in p.stdout


def test_bad_input_is_one_line_not_a_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("blfanbg_controller:\n  ros__parameters:\n    gains:\n      surface1:\n        beta: [1.5, 0.5]\n")
    for args, needle in ((["simulate", str(bad)], "gains.surface1.beta: element 0 is 1.5"),
                         (["simulate", "nope.yaml"], "nope.yaml: no such file"),
                         (["simulate", "config/step.yaml", "--controller", "pid"], "controller.type: value is 'pid'"),
                         (["simulate", "config/step.yaml", "--duration", "nan"], "duration: nan s, rule: must be finite")):
        p = run(*args)
        assert p.returncode == 2
        assert "Traceback" not in p.stderr
        assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1


@pytest.mark.slow  # ~20 s: the whole report, every section, a dozen figures
def test_paper_writes_report_results_and_figures(tmp_path):
    out = tmp_path / "paper"
    p = run("paper", "--out", str(out), "--duration", "0.6", "--jobs", "2", "--montecarlo-draws", "2")
    assert p.returncode == 0, p.stderr
    report = (out / "report.md").read_text()
    for needle in ("Table 3", "Table 4", "Table 6", "## Verdicts", "Reading used",
                   "## Sensor noise and quantisation", "| rm_joint_side | 2^17-count absolute encoder",
                   "## Monte Carlo robustness", "(8 points in `montecarlo_results/` beside this report; the first 2 "
                   "draws of config/sweeps/montecarlo_table5.yaml", "Does the network help on average?"):
        assert needle in report
    mc = json.loads((out / "results.json").read_text())["montecarlo"]
    assert "the 5 % and 95 % quantiles rest on about 1 draw(s) each" in report
    assert mc["points"] == 8 and mc["controllers"] == ["blf_anbg", "blf_gss", "smc", "pd_gravity"]
    assert mc["paired"]["pairs"] == 2 and len(mc["distributions"]) == 4 * 2   # 4 controllers x (band, margin)
    from blfanbg_ros.study.store import read_results
    assert read_results(str(out / "montecarlo_results")).num_rows == 8 * 2   # a row per point and joint
    noise = json.loads((out / "results.json").read_text())["noise"]
    assert len(noise["rows"]) == 6 and {r["reading"] for r in noise["rows"]} == {"joint_side_damping", "rm_joint_side"}
    verdicts = json.loads((out / "results.json").read_text())["verdicts"]
    assert len(verdicts) >= 7
    assert all(v["verdict"] in ("holds", "does not hold", "holds only under stated conditions", "holds only in part")
               for v in verdicts)
    for name in ("fig4_switching_step.png", "fig5_step_backstepping.png", "fig6_periodic_backstepping.png",
                 "fig7_step_smc_pd.png", "fig8_periodic_smc_pd.png", "fig9_network.png", "fig10_step_table5.png",
                 "fig11_periodic_table5.png", "noise_jitter.png", "montecarlo.png"):
        data = (out / name).read_bytes()
        assert data[:4] == b"\x89PNG", name
        assert data[data.index(b"pHYs") + 4:][:9] == b"\x00\x00\x2e\x23" * 2 + b"\x01", name  # 300 dpi
        assert f"]({name})" in report


def test_simulate_writes_pdf_figures_and_refuses_a_format_its_file_name_contradicts(tmp_path):
    for args, name in ((["--plot", str(tmp_path / "a.pdf")], "a.pdf"),
                       (["--plot", str(tmp_path / "b"), "--format", "pdf"], "b")):
        p = run("simulate", "config/step.yaml", "--controller", "smc", "--duration", "0.2", *args)
        assert p.returncode == 0, p.stderr
        assert (tmp_path / name).read_bytes()[:5] == b"%PDF-"
    p = run("simulate", "config/step.yaml", "--duration", "1e6", "--plot", str(tmp_path / "c.png"), "--format", "pdf")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().endswith(f"--format: pdf but --plot {tmp_path / 'c.png'} is .png, rule: must agree with the extension")
    p = run("simulate", "config/step.yaml", "--duration", "1e6", "--plot", str(tmp_path / "d.jpg"))
    assert p.returncode == 2 and p.stderr.strip().endswith(f"--plot: {tmp_path / 'd.jpg'} is .jpg, rule: a .png or "
                                                           ".pdf file (or no extension, with --format)"), p.stderr


def test_docs_command_matches_committed_reference():
    p = run("docs")
    assert p.returncode == 0
    with open(os.path.join(ROOT, "docs", "parameters.md"), encoding="utf-8") as stream:
        assert p.stdout == stream.read()


def test_unwritable_outputs_fail_in_one_line_before_the_run(tmp_path):
    """Checked before anything runs: --duration 1e6 is refused by the series limit, so only a check made first names the output."""
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    old_bag = tmp_path / "old"
    old_bag.mkdir()
    (old_bag / "metadata.yaml").write_text("x")
    for args, needle in (
            (["--json", "/nonexistent_blfanbg_dir/m.json"], "--json: directory /nonexistent_blfanbg_dir does not exist"),
            (["--json", str(tmp_path)], f"--json: {tmp_path} is a directory"),
            (["--plot", "/proc/run.png"], "--plot: directory /proc is not writable"),
            (["--bag", str(a_file / "bag")], f"--bag: {a_file} is not a directory"),
            (["--bag", str(a_file)], f"--bag: {a_file} exists and is not a directory"),
            (["--bag", str(old_bag)], f"--bag: {old_bag} already holds a bag"),
            (["--bag", "/proc/blfanbg_bag"], "--bag: directory /proc is not writable")):
        p = run("simulate", "config/step.yaml", "--duration", "1e6", *args, timeout=60)
        assert p.returncode == 2, (args, p.stderr)
        assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, (args, p.stderr)
        assert "Traceback" not in p.stderr


def test_a_duration_whose_series_cannot_fit_is_refused():
    p = run("simulate", "config/step.yaml", "--duration", "1e300", timeout=60)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "rule: at most 8 GiB of series per run" in p.stderr


def test_a_run_shorter_than_the_steady_window_prints_no_warning_and_no_nan():
    p = run("simulate", "config/step.yaml", "--duration", "0.001", env={**os.environ, "PYTHONWARNINGS": "error"})
    assert p.returncode == 0, p.stderr
    assert "nan" not in p.stdout.lower() and "Warning" not in p.stderr, (p.stdout, p.stderr)
    # and says so: its band, jitter and f err are over its second half, not a steady window
    assert ("note: the run ends before metrics.steady_start = 2 s, so band, jitter and f err are over its second "
            "half (t >= 0.0005 s)") in p.stdout.splitlines(), p.stdout
    p = run("simulate", "config/step.yaml", "--duration", "2.5")
    assert p.returncode == 0 and "note:" not in p.stdout, p.stdout


def test_docs_prints_or_writes_and_says_which(tmp_path):
    from blfanbg_ros.core.schema import render_docs
    out = tmp_path / "parameters.md"
    p = run("docs", "--out", str(out))
    assert p.returncode == 0 and p.stdout.strip() == f"wrote {out}", p.stdout
    assert out.read_text(encoding="utf-8") == render_docs()
    p = run("docs")
    assert p.returncode == 0 and p.stdout.startswith("# Parameters")
    help_text = " ".join(run("--help").stdout.split())  # argparse wraps the line
    assert "docs print the parameter reference generated from the schema (--out FILE writes it)" in help_text
    assert "blfanbg docs --out docs/parameters.md" in open(os.path.join(ROOT, "Makefile"), encoding="utf-8").read()


def test_every_command_checks_its_outputs_before_any_work(tmp_path, monkeypatch, capsys):
    """bringup, bench, paper, sweep and docs refuse an output they could not write in one line, exit 2, before
    their work starts (each work entry point is replaced by one that fails the test); they used to find out at
    the end, with a traceback, after a full ROS run or the paper's runs."""
    from blfanbg_ros.bench import bench
    from blfanbg_ros.cli import bringup, docs
    from blfanbg_ros.cli import main as cli
    from blfanbg_ros.paper import report
    from blfanbg_ros.study import sweep

    def must_not_run(*args, **kwargs):
        raise AssertionError("work started before the outputs were checked")

    monkeypatch.setattr(bringup.tempfile, "mkdtemp", must_not_run)  # bringup's first step of a run
    monkeypatch.setattr(bench, "run_bench", must_not_run)
    monkeypatch.setattr(report, "run_all", must_not_run)
    monkeypatch.setattr(sweep, "expand", must_not_run)
    monkeypatch.setattr(docs, "render_docs", must_not_run)
    a_file = tmp_path / "file"
    a_file.write_text("x")
    old_bag = tmp_path / "old"
    old_bag.mkdir()
    (old_bag / "metadata.yaml").write_text("x")
    gone = "/nonexistent_blfanbg_dir"
    for args, needle in (
            (["bringup", ROOT + "/config/step.yaml", "--json", f"{gone}/m.json"], f"--json: directory {gone} does not exist"),
            (["bringup", ROOT + "/config/step.yaml", "--record", str(old_bag)], f"--record: {old_bag} already holds a bag"),
            (["bringup", ROOT + "/config/step.yaml", "--record", str(a_file / "bag")], f"--record: {a_file} is not a dir"),
            (["bench", "--json", str(tmp_path)], f"--json: {tmp_path} is a directory"),
            (["paper", "--out", str(a_file / "out")], f"--out: {a_file} is not a directory"),
            (["paper", "--jobs", "0"], "--jobs: 0, rule: >= 1"),
            (["sweep", ROOT + "/config/sweeps/damping_torque.yaml", "--out", str(a_file / "r")],
             f"--out: {a_file} is not a directory"),
            (["sweep", ROOT + "/config/sweeps/damping_torque.yaml", "--out", str(old_bag)], f"--out: {old_bag} holds a bag"),
            (["sweep", "summary", str(tmp_path), "--markdown", f"{gone}/s.md"], f"--markdown: directory {gone} does"),
            (["sweep", "plot", str(tmp_path), "--x", "a", "--metric", "m", "--out", f"{gone}/p.png"],
             f"--out: directory {gone} does not exist"),
            (["docs", "--out", f"{gone}/p.md"], f"--out: directory {gone} does not exist"),
            # a figure is a .png or a .pdf (matplotlib refused the rest after the work), and "" is no file name
            (["sweep", "plot", str(tmp_path), "--x", "a", "--metric", "m", "--out", "x.txt"],
             "--out: x.txt is .txt, rule: a .png or .pdf file"),
            (["sweep", "summary", str(tmp_path), "--out", "p.svgx"], "--out: p.svgx is .svgx, rule: a .png or .pdf"),
            (["sweep", "summary", str(tmp_path), "--out", "p"], "--out: p is without an extension, rule: a .png"),
            (["sweep", "plot", str(tmp_path), "--x", "a", "--metric", "m", "--out", ""], "--out: '' is not a file name"),
            (["sweep", "summary", str(tmp_path), "--markdown", ""], "--markdown: '' is not a file name"),
            (["docs", "--out", ""], "--out: '' is not a file name"),
            (["simulate", ROOT + "/config/step.yaml", "--json", ""], "--json: '' is not a file name"),
            (["bench", "--json", ""], "--json: '' is not a file name"),
            (["simulate", ROOT + "/config/step.yaml", "--bag", ""], "--bag: '' is not a directory name"),
            (["simulate", ROOT + "/config/step.yaml", "--bag", "", "--bag-every", "2"],
             "--bag: '' is not a directory name"),  # not "--bag-every: 2 without --bag"
            (["bringup", ROOT + "/config/step.yaml", "--record", ""], "--record: '' is not a directory name")):
        assert cli.main(args) == 2, args
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1 and "rule:" in err, (args, err)


def test_an_option_that_shapes_an_output_not_asked_for_is_refused():
    """--bag-every without --bag (and the like) would do nothing: one line, before the run, instead of silence."""
    for args, line in ((["--bag-every", "10"], "--bag-every: 10 without --bag, rule: goes with --bag"),
                       (["--bag-compression", "lz4"], "--bag-compression: lz4 without --bag, rule: goes with --bag"),
                       (["--format", "pdf"], "--format: pdf without --plot, rule: goes with --plot"),
                       (["--dpi", "100"], "--dpi: 100 without --plot, rule: goes with --plot")):
        p = run("simulate", "config/step.yaml", "--duration", "1e6", *args, timeout=60)
        assert p.returncode == 2 and p.stderr.strip().endswith(line), (args, p.stderr)
