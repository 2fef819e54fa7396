"""``blfanbg bench``: it runs and reports every figure with its ceiling (no test asserts a time)."""

import json
import os
import subprocess
import sys
import time

import pytest

from blfanbg_ros.bench import bench
from blfanbg_ros.ros import shm

pytestmark = pytest.mark.serial  # wall-clock timing: run alone (conftest, make test)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ROW_KEYS = {"section", "name", "value", "unit", "ceiling", "ceiling_name", "ratio", "ratio_meaning", "path",
            "executor", "note", "extra"}
COUNTS = ("steps", "commands")  # the realtime rows' counts of misses and late commands


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    before = shm.shm_files()
    p = subprocess.run([sys.executable, "-m", "blfanbg_ros.cli.main", "bench", "--quick", "--json", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "\033[K" not in p.stderr  # no progress line when stderr is not a terminal
    with open(out, encoding="utf-8") as f:
        report = json.load(f)
    return report, p.stdout, before


def test_quick_bench_json_has_every_figure(quick_report):
    report, _, _ = quick_report
    assert report["quick"] is True and report["period_us"] == 100.0
    rows = report["rows"]
    assert all(set(r) == ROW_KEYS for r in rows)
    assert {r["section"] for r in rows} == {"controller", "plant", "loop", "compile", "ros", "realtime", "recorder",
                                            "paper"}
    names = {(r["name"], r["path"]) for r in rows}
    for name in ("blf_anbg", "blf_gss", "blf_error_gain", "blf_rate_gain", "backstepping", "smc", "pd_gravity"):
        assert (f"{name} n=2", "kernel") in names
    for arm in ("paper n=2", "planar_chain n=6", "ur5 n=6", "panda n=7"):
        assert (f"closed loop blf_anbg {arm}", "kernel") in names
    assert ("kernel cached load", "kernel") in names
    for r in rows:
        if r["value"] is None:  # only a library that is not installed excuses a missing figure, never a failure
            assert r["note"].startswith("not available"), r
            continue
        assert r["value"] > 0 or (r["value"] == 0 and r["unit"] in COUNTS), r  # a count of misses may be 0
        if r["ceiling"] is not None and r["ratio"] is not None:  # a count's ratio (misses / steps) may be 0 too
            assert r["ratio"] > 0 or (r["value"] == 0 and r["unit"] in COUNTS), r
    offline = [r for r in rows if r["section"] in ("controller", "plant", "loop") and r["value"] is not None]
    periods = [r for r in offline if r["unit"] == "us/step" and r["path"] == "kernel"]
    assert periods and all(r["ceiling"] == 100.0 and r["ratio"] == pytest.approx(100.0 / r["value"], rel=1e-2)
                           for r in periods)
    loops = {r["name"]: r for r in rows if r["section"] == "loop"}
    for arm in ("paper n=2", "planar_chain n=6", "ur5 n=6", "panda n=7"):  # each loop beside its libm calls alone
        loop, libm = loops[f"closed loop blf_anbg {arm}"], loops[f"libm calls of closed loop blf_anbg {arm}"]
        assert libm["path"] == "raw" and libm["value"] is not None, libm
        assert libm["ratio"] == pytest.approx(loop["value"] / libm["value"], rel=1e-2)
        calls = libm["extra"]["calls_per_step"]
        assert calls["cos"] > 0 and calls["tanh"] > 0 and calls["atan"] > 0 and calls["exp"] > 0, calls
    dynamics = [r for r in offline if r["unit"] == "us/call"]  # our dynamics beside Pinocchio's, same arm
    assert {r["name"] for r in dynamics} == {"dynamics M + RNEA + FD ur5 n=6", "dynamics M + RNEA + FD panda n=7"}
    assert all(r["ceiling_name"].startswith("Pinocchio") and r["ratio"] == pytest.approx(r["value"] / r["ceiling"],
               rel=1e-2) for r in dynamics)


def test_quick_bench_ros_rows_name_their_executor(quick_report):
    report, _, _ = quick_report
    ros = [r for r in report["rows"] if r["section"] == "ros"]
    assert {r["name"] for r in ros} >= {"raw ping-pong, two processes", "raw ping-pong, one process",
                                        "lockstep sim + controller, two processes",
                                        "lockstep sim + controller, one process"}
    assert all(r["executor"] in ("rclpy.experimental.EventsExecutor", "SingleThreadedExecutor") for r in ros)
    for r in ros:
        if r["name"].startswith("lockstep") and r["value"] is not None:
            assert r["ceiling_name"].startswith("raw ping-pong") and r["ratio"] is not None


def test_quick_bench_reports_realtime_1khz_over_dds_with_wall_clock_stamps(quick_report):
    """Issue 10 item 4: deadline misses, late commands and the p50/p99/max loop latency, each a figure of a run
    that happened (the steps and commands it counts), none asserted against a time."""
    report, stdout, _ = quick_report
    rt = {r["name"]: r for r in report["rows"] if r["section"] == "realtime"}
    assert set(rt) == {f"{n}, 1 kHz over DDS" for n in ("deadline misses", "late commands", "loop latency p50",
                                                        "loop latency p99", "loop latency max")}
    for r in rt.values():
        assert "timing.stamps wall, time_source stamps" in r["note"]
    misses, late = rt["deadline misses, 1 kHz over DDS"], rt["late commands, 1 kHz over DDS"]
    assert misses["value"] is not None and late["value"] is not None  # ROS is there: the run itself must happen
    steps, extra = misses["ceiling"], misses["extra"]
    assert steps == extra["steps"] == round(extra["duration_s"] / 1e-3)
    assert 0 <= misses["value"] <= steps and 0 <= late["value"] <= extra["commands"]
    latency = [rt[f"loop latency {w}, 1 kHz over DDS"] for w in ("p50", "p99", "max")]
    if extra["commands"]:
        # every command answers a state of the run: its label, minus the wall-clock base, finds it
        assert extra["answers_timed"] == extra["commands"] and extra["answers_unmatched"] == 0
        p50, p99, top = (r["value"] for r in latency)
        assert 0 < p50 <= p99 <= top
    else:  # a machine so loaded that no answer came within the run: said, not a figure of 0
        assert all(r["value"] is None and r["note"].startswith("not available: no command answered") for r in latency)
    assert "== realtime" in stdout and "loop latency p99, 1 kHz over DDS" in stdout


def test_quick_bench_prints_a_table_and_leaves_nothing_behind(quick_report):
    report, stdout, before = quick_report
    assert "== controller" in stdout and "== ros" in stdout and "ratio" in stdout
    assert "--quick" in stdout
    stale = (shm.shm_files() - before) - shm.referenced_shm()
    if stale and not other_dds_users():
        # other sessions' ROS tests come and go on this machine: only judge when none is running
        time.sleep(3.0)
        stale = {f for f in stale if os.path.exists(f)} - shm.referenced_shm()
        assert not stale or other_dds_users(), f"stale Fast DDS files left behind: {sorted(stale)}"
    assert not [cmd for cmd in command_lines() if "blfanbg_ros.bench.bench" in cmd and "-m" in cmd], "bench child left"


def other_dds_users():
    """True if some live process maps a Fast DDS file (another session's ROS test, say)."""
    return any("fastrtps" in path for path in shm.referenced_shm())


def command_lines():
    out = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    out.append(f.read().replace(b"\0", b" ").decode(errors="replace"))
            except OSError:
                pass
    return out


def test_paper_row_says_it_is_short():
    row = bench.Row("paper", "blfanbg paper --duration 0.3", 1.0, "s wall", 0.5, "", 0.5, "", note="--quick: 0.3 s")
    text = bench.format_table({"rows": [vars(row)], "quick": True, "wall_s": 1.0,
                               "machine": {"load_average": [0.0], "cpus": 2}})
    assert "0.3" in text and "n/a" not in text


def test_domain_id_is_outside_the_test_fixture_range():
    from conftest import MAX_DOMAIN_ID
    assert MAX_DOMAIN_ID < bench.domain_id() <= 101
