"""``blfanbg bag info``, ``report`` and ``replay`` on bags that are damaged or crafted (issue 12, items 2, 3, 8):
one line and a non-zero exit, never a traceback; outputs stay inside ``--out``; only known message types."""

from __future__ import annotations

import dataclasses
import os
import random
import subprocess
import sys

import pytest

from blfanbg_ros import bag as B
from blfanbg_ros.cli import main as cli

from conftest import config

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SEED = 12


@pytest.fixture(scope="module")
def result():
    from blfanbg_ros.core.simulation import load_scenario, simulate
    sc = load_scenario(config("step.yaml"))
    return sc, simulate(sc, duration=0.05)


@pytest.fixture
def bag(result, tmp_path):
    sc, r = result
    d = str(tmp_path / "step")
    B.write_result_bag(r, sc, d)
    return d


def data_file(d):
    return os.path.join(d, os.path.basename(d) + "_0.mcap")


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def damage(d: str, kind: str) -> None:
    path = data_file(d)
    with open(path, "rb") as f:
        data = bytearray(f.read())
    rng = random.Random(f"{SEED}-{kind}")
    if kind == "empty":
        data = bytearray()
    elif kind == "random":
        data = bytearray(rng.randbytes(len(data)))
    elif kind == "truncated":
        data = data[:rng.randrange(9, len(data) - 1)]
    elif kind == "footer":
        data[-20] ^= 0xFF
    elif kind == "head":
        data[8:72] = b"\xff" * 64
    elif kind == "chunk":
        data[len(data) // 3] ^= 0x01
    with open(path, "wb") as f:
        f.write(data)


KINDS = ["empty", "random", "truncated", "footer", "head", "chunk"]


@pytest.mark.parametrize("kind", KINDS)
def test_damaged_bags_get_one_line_and_a_non_zero_exit(bag, kind, capsys, tmp_path):
    damage(bag, kind)
    for argv in (["bag", "info", bag], ["report", bag, "--out", str(tmp_path / "out")], ["replay", bag]):
        rc = cli.main(argv)
        captured = capsys.readouterr()
        assert rc == 2 and "Messages:" not in captured.out, (argv, captured)
        line = one_line(captured.err)
        assert line.startswith(f"blfanbg {argv[0]}") and f"blfanbg bag recover {bag}" in line, line
    assert not os.path.exists(tmp_path / "out" / "metrics.json")


def test_a_damaged_bag_in_a_real_process_prints_no_traceback(bag):
    damage(bag, "truncated")
    p = subprocess.run([sys.executable, "-m", "blfanbg_ros.cli.main", "report", bag], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "bag recover" in one_line(p.stderr), p.stderr


def test_bag_info_into_a_closed_pipe_prints_no_traceback(bag):
    """``blfanbg bag info BAG | head -0``: the reader has gone before the first line is written."""
    p = subprocess.Popen([sys.executable, "-m", "blfanbg_ros.cli.main", "bag", "info", bag, "--manifest"],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # long before the interpreter has started, let alone printed
    err = p.stderr.read().decode()
    rc = p.wait(timeout=300)
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert rc == cli.EXIT_BROKEN_PIPE


# -- item 2: names from bag content


def test_safe_name_keeps_one_plain_file_name():
    for text in ("/etc/passwd", "../../x", "a/b\\c", "x\0y", "", "..", "...", " ", "é" * 300, "step"):
        name = B.safe_name(text)
        assert name and name not in (".", "..") and not name.startswith(".") and len(name) <= 100
        assert all(c.isascii() and (c.isalnum() or c in "._-") for c in name), name
    assert B.safe_name("step_table5") == "step_table5" and B.safe_name("") == "run"


@pytest.fixture
def no_plot(monkeypatch):
    """plot_run replaced by a stub that writes the file at the path it is given (and records it)."""
    import blfanbg_ros.paper.plotting as plotting
    written = []

    def plot_run(result, path, **options):
        with open(path, "wb") as f:
            f.write(b"png")
        written.append(path)
        return path

    monkeypatch.setattr(plotting, "plot_run", plot_run)
    return written


def files_under(root):
    return {os.path.join(dp, f) for dp, _, fs in os.walk(root) for f in fs}


# {tmp} is the test's own directory, so a write that escapes --out lands where the test can see it
CRAFTED = ["{tmp}/escape_abs", "../../escape", "../" * 40 + "{tmp}/escape_up", "a/b/c", "x\0y", "", "..", "." * 5,
           "a" * 400]


@pytest.mark.parametrize("scenario", CRAFTED)
def test_report_keeps_names_from_the_bag_inside_out(result, tmp_path, no_plot, capsys, scenario):
    sc, r = result
    scenario = scenario.replace("{tmp}", str(tmp_path).lstrip("/") if scenario.startswith("..") else str(tmp_path))
    crafted = dataclasses.replace(r, scenario=scenario, controller="../" + scenario)
    d = str(tmp_path / "bags" / "crafted")
    B.write_result_bag(crafted, None, d)
    assert B.read_manifest(d)["scenario"] == scenario  # the crafted value really is in the bag
    out = tmp_path / "deep" / "er" / "out"
    assert cli.main(["report", d, "--out", str(out)]) == 0, capsys.readouterr().err
    (png,) = no_plot
    assert os.path.dirname(os.path.abspath(png)) == str(out) and os.path.basename(png).endswith(".png")
    assert files_under(str(out)) == {str(out / "metrics.json"), png}
    assert files_under(str(tmp_path)) - files_under(d) == files_under(str(out))  # nothing written elsewhere


def test_report_does_not_write_through_a_link_out_of_out(bag, tmp_path, no_plot, capsys):
    out = tmp_path / "out"
    out.mkdir()
    target = tmp_path / "elsewhere.json"
    target.write_text("keep")
    os.symlink(target, out / "metrics.json")
    assert cli.main(["report", bag, "--out", str(out)]) == 2
    assert "resolves outside" in one_line(capsys.readouterr().err)
    assert target.read_text() == "keep" and not no_plot


def test_report_on_a_bag_without_metadata_yaml_is_one_line_pointing_at_recover(bag, capsys):
    os.unlink(os.path.join(bag, "metadata.yaml"))
    assert cli.main(["report", bag]) == 2
    line = one_line(capsys.readouterr().err)
    assert "metadata.yaml" in line and f"blfanbg bag recover {bag}" in line, line


def test_bag_info_prints_the_manifest_cut_short_or_whole(bag, capsys):
    import json
    assert cli.main(["bag", "info", bag, "--manifest"]) == 0
    short = [line for line in capsys.readouterr().out.splitlines() if line.startswith("manifest params.blfanbg_sim: ")]
    assert len(short) == 1 and short[0].endswith("...")
    assert cli.main(["bag", "info", bag, "--manifest", "--full"]) == 0
    whole = [line for line in capsys.readouterr().out.splitlines() if line.startswith("manifest params.blfanbg_sim: ")]
    assert json.loads(whole[0].split(": ", 1)[1]) == json.loads(B.read_manifest(bag)["params.blfanbg_sim"])
    assert cli.main(["bag", "info", bag, "--full"]) == 2
    assert "--full without --manifest" in capsys.readouterr().err


# -- item 8: an unwritable --out fails before any work


def test_report_to_an_unwritable_out_fails_before_reading_the_bag(bag, tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")

    def must_not_run(path):
        raise AssertionError("the bag was read before --out was checked")

    monkeypatch.setattr(B, "result_from_bag", must_not_run)
    for out, problem in ((blocker / "out", f"{blocker} is not a directory"),
                         (blocker, f"{blocker} exists and is not a directory"), ("", "'' is not a directory name")):
        assert cli.main(["report", bag, "--out", str(out)]) == 2
        line = one_line(capsys.readouterr().err)
        # the message every command's output directory gets (core.schema.check_output_dir)
        assert f"--out: {problem}, rule: must be a directory" in line, line


def test_report_makes_its_out_directory_when_it_writes(bag, tmp_path, capsys):
    out = tmp_path / "new" / "reports"
    assert cli.main(["report", bag, "--out", str(out)]) == 0
    assert (out / "metrics.json").is_file()


@pytest.mark.parametrize("option, value, rule", [("--steady-start", "-1", ">= 0.0"), ("--steady-start", "nan", "finite"),
                                                 ("--jitter-window", "0", "> 0.0"), ("--jitter-window", "-5", "> 0.0")])
def test_report_checks_its_metric_options_by_the_schema_before_reading_the_bag(bag, monkeypatch, capsys, option,
                                                                             value, rule):
    def must_not_run(path):
        raise AssertionError("the bag was read before the option was checked")

    monkeypatch.setattr(B, "result_from_bag", must_not_run)
    assert cli.main(["report", bag, option, value]) == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith(f"blfanbg report: error: {option}: metrics.") and rule in line, line


# -- item 2: replay imports only message types of the ROS index


def test_replayable_types():
    from blfanbg_ros.core import topics as T
    for t in set(T.TYPES.values()):
        assert B.replayable_type(t) == t
    for bad, words in (("os/msg/System", "package os is not one replay uses"),
                       ("blfanbg_evil/msg/Boom", "package blfanbg_evil"),
                       ("sensor_msgs/msg/NoSuchType", "not in the ROS index"),
                       ("sensor_msgs/srv/SetCameraInfo", "not pkg/msg/Type"),
                       ("sensor_msgs.msg/JointState", "not pkg/msg/Type"),
                       ("sensor_msgs/msg/../../os", "not pkg/msg/Type"),
                       ("", "not pkg/msg/Type")):
        with pytest.raises(B.MessageTypeError, match=words):
            B.replayable_type(bad)


def test_replay_refuses_a_crafted_type_without_importing_it(tmp_path, monkeypatch, capsys):
    pkg = tmp_path / "site" / "blfanbg_evil" / "msg"
    pkg.mkdir(parents=True)
    marker = tmp_path / "imported"
    (pkg.parent / "__init__.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    (pkg / "__init__.py").write_text("class Boom:\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    d = str(tmp_path / "evil")
    with B.BagWriter(d) as w:
        cid = w.add_topic("/joint_states", "blfanbg_evil/msg/Boom", definition="int32 x\n", type_hash="")
        w.write(cid, b"\x00\x01\x00\x00\x05\x00\x00\x00", 0, 0)
    B.bag_info(d)  # a consistent, undamaged bag: only its type is wrong
    assert cli.main(["replay", d]) == 2
    line = one_line(capsys.readouterr().err)
    assert "blfanbg_evil/msg/Boom" in line and "not one replay uses" in line, line
    assert not marker.exists() and "blfanbg_evil" not in sys.modules


@pytest.mark.parametrize("args, needle", [
    (["--rate", "nan"], "--rate: nan, rule: a finite speed factor > 0"),  # passed a `<= 0` test, then hung
    (["--rate", "0"], "--rate: 0.0, rule: a finite speed factor > 0"),
    (["--clock", "0"], "--clock: 0.0, rule: a finite rate > 0 Hz"),       # was taken silently as no --clock
    (["--clock", "-5"], "--clock: -5.0, rule: a finite rate > 0 Hz"),
    (["--clock", "nan"], "--clock: nan, rule: a finite rate > 0 Hz"),
    (["--delay", "-1"], "--delay: -1.0, rule: a finite wait >= 0 s"),
    (["--delay", "nan"], "--delay: nan, rule: a finite wait >= 0 s"),
    (["--wait-for-subscribers", "-1"], "--wait-for-subscribers: -1, rule: a count >= 0"),
    (["--wait-for-all-acked", "inf"], "--wait-for-all-acked: inf, rule: a finite wait >= 0 s"),
    (["--topics", "/clock", "--clock"], "--topics: only /clock with --clock leaves nothing to replay"),  # a KeyError
])
def test_replay_options_break_their_rules_in_one_line_before_ros_starts(bag, monkeypatch, capsys, args, needle):
    import rclpy

    def must_not_start(*a, **k):
        raise AssertionError("ROS started before the options were checked")
    monkeypatch.setattr(rclpy, "init", must_not_start)
    assert cli.main(["replay", bag, *args]) == 2
    line = one_line(capsys.readouterr().err)
    assert needle in line, line


def test_the_replay_node_checks_its_parameters_by_the_same_rules():
    from blfanbg_ros.core.replay_options import replay_option_problem
    assert replay_option_problem({"rate": 1.0, "clock": 0.0, "delay": 0.0, "wait_subscribers": 0, "wait_acked": 2.0}) \
        is None  # the node's defaults: clock 0 is "no /clock of its own"
    assert replay_option_problem({"rate": 1.0, "clock": float("nan")}) == \
        "clock: nan, rule: 0 (no /clock of its own) or a finite rate > 0 Hz"
