"""blfanbg sweep as a user runs it: one-line errors, plot, and a SIGKILL halfway that a rerun completes."""

import os
import signal
import subprocess
import sys
import time

from blfanbg_ros.study.store import BOOKKEEPING, done_keys, read_results

from conftest import config, process_state

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BLFANBG = [sys.executable, "-m", "blfanbg_ros.cli.main"]


def data_columns(table):
    return table.drop_columns(list(BOOKKEEPING))


def run(*args):
    return subprocess.run(BLFANBG + list(args), cwd=ROOT, capture_output=True, text=True, timeout=600)


def spec(tmp_path, values, duration):
    path = tmp_path / "s.yaml"
    path.write_text(f"base: {config('step.yaml')}\ncontrollers: [blf_anbg]\nduration: {duration}\n"
                    f"axes:\n  - param: drive.motor_damping\n    values: [{', '.join(map(str, values))}]\n")
    return str(path)


def test_a_bad_spec_is_one_line_and_exit_2(tmp_path):
    p = run("sweep", spec(tmp_path, [6.0, -1.0], 0.05), "--out", str(tmp_path / "r"))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines() == [
        f"blfanbg sweep: error: {tmp_path / 's.yaml'}: point 1 (controller=blf_anbg, drive.motor_damping=-1.0): "
        "blfanbg_sim: drive.motor_damping: element 0 is -1.0, rule element_gt_eq<>: must be >= 0.0"]
    p = run("sweep", spec(tmp_path, [6.0], 0.05), "--out", str(tmp_path / "r"), "--backend", "dask")
    assert p.returncode == 2 and "--scheduler: missing, rule: --backend dask needs" in p.stderr
    for extra, said in ((["--backend", "dask", "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0"],
                         "--connect-timeout: 0.0, rule: a finite number of seconds > 0"),
                        (["--connect-timeout", "5"], "--connect-timeout: goes with --backend dask")):
        p = run("sweep", spec(tmp_path, [6.0], 0.05), "--out", str(tmp_path / "r"), *extra)
        assert p.returncode == 2 and "Traceback" not in p.stderr and said in p.stderr, p.stderr
    assert not (tmp_path / "r").exists()


def test_sweep_then_plot(tmp_path):
    out = str(tmp_path / "r")
    p = run("sweep", spec(tmp_path, [6.0, 0.5], 0.05), "--out", out, "--workers", "1")
    assert p.returncode == 0, p.stderr
    assert "2 points (0 were there, 2 run now: 0 with an error, 0 non-finite)" in p.stdout
    assert "sweep:" in p.stderr and "it/s" not in p.stderr and "pt/s" not in p.stderr  # no bar without a terminal
    png = tmp_path / "p.png"
    p = run("sweep", "plot", out, "--x", "drive.motor_damping", "--metric", "overshoot_rad", "--out", str(png))
    assert p.returncode == 0, p.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def kill_all_but_the_tracker(proc) -> None:
    """SIGKILL the sweep and its workers (its session) but multiprocessing's resource tracker, which then
    unlinks the pool's semaphores in /dev/shm as it does for any killed parent, and exits; killing it too
    left five sem.mp-* files behind per run."""
    pgid = proc.pid
    # freeze the session first (one signal, no /proc walk before it), so no point finishes after the caller
    # decided to kill; the tracker is let go again once the rest are dead
    try:
        os.killpg(pgid, signal.SIGSTOP)
    except ProcessLookupError:  # the whole session already ended (the assertions after it say why)
        pass
    tracker = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            if os.getpgid(int(pid)) != pgid:
                continue
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read()
        except (OSError, ProcessLookupError):
            continue
        if b"resource_tracker" in cmd:
            tracker.append(int(pid))
        else:
            os.kill(int(pid), signal.SIGKILL)
    proc.wait()
    for pid in tracker:
        os.kill(pid, signal.SIGCONT)
    deadline = time.monotonic() + 30
    while tracker and time.monotonic() < deadline:  # it leaves when the pipes of its clients close
        tracker = [pid for pid in tracker if process_state(pid) not in (None, "Z")]
        time.sleep(0.05)
    assert not tracker, "the resource tracker did not exit"


def test_sigkill_halfway_then_rerun_loses_nothing_and_repeats_nothing(tmp_path):
    # points of 2 s (~40 ms each): the 9 after the third take ~0.4 s, far more than the poll below needs to see
    # the third and freeze the sweep (with 0.5 s points a stalled test process could see all 12 finished)
    values = [round(0.5 + 0.25 * i, 2) for i in range(12)]
    path, out, whole = spec(tmp_path, values, 2.0), str(tmp_path / "killed"), str(tmp_path / "whole")
    proc = subprocess.Popen(BLFANBG + ["sweep", path, "--out", out, "--workers", "1"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while len(done_keys(out)) < 3 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        kill_all_but_the_tracker(proc)
    survived = read_results(out)
    held = len(set(survived.column("key").to_pylist()))
    assert 3 <= held < len(values), held  # killed halfway: some points recorded, not all
    p = run("sweep", path, "--out", out, "--workers", "1")
    assert p.returncode == 0, p.stderr
    assert f"{len(values)} points ({held} were there, {len(values) - held} run now" in p.stdout
    assert run("sweep", path, "--out", whole, "--workers", "2").returncode == 0
    resumed, uninterrupted = read_results(out), read_results(whole)
    assert resumed.num_rows == uninterrupted.num_rows == 2 * len(values)
    assert data_columns(resumed).equals(data_columns(uninterrupted))
    before = {(r["key"], r["joint"]): r["sweep_run"] for r in survived.to_pylist()}
    assert all(r["sweep_run"] == before[(r["key"], r["joint"])]
               for r in resumed.to_pylist() if (r["key"], r["joint"]) in before)  # finished points not run again


def test_a_sweeps_options_may_come_before_its_spec():
    """``blfanbg sweep --workers 1 SPEC --out DIR`` was refused as unrecognized arguments (a REMAINDER
    positional): the sweep's own parser takes every word after ``sweep``."""
    from blfanbg_ros.cli import main as cli
    from blfanbg_ros.cli.sweep import run_parser
    for argv in (["--workers", "1", "s.yaml", "--out", "o"], ["--out", "o", "s.yaml", "--workers", "1"],
                 ["s.yaml", "--out", "o", "--workers", "1"]):
        args = cli.parse(["sweep", *argv])
        assert args.command == "sweep" and args.args == argv
        a = run_parser().parse_args(args.args)
        assert (a.spec, a.out, a.workers) == ("s.yaml", "o", 1)
    assert cli.parse(["sweep", "plot", "r", "--x", "a"]).args == ["plot", "r", "--x", "a"]
