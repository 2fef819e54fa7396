#!/usr/bin/env python3
"""Hunt the rare lockstep stall: many short sim_node + controller_node runs under a CPU hog.

Not a test (it runs for minutes and proves nothing when it finds nothing); a documented command::

    .venv/bin/python tools/lockstep_stress.py --runs 50 --duration 1.0 --hogs 2 --out /tmp/stall

Each run starts both nodes as ``blfanbg bringup`` does (config/step.yaml, lockstep, the controller's
state watchdog off, use_sim_time), in ROS_DOMAIN_ID 232, 231 or 230 (flock'd, one run per id; the tests
use 1..200; blfanbg bench picks 201..231 without a lock, so 230 and 231 can meet a bench), LOCALHOST discovery, with ``timing.progress_period`` small so the simulator logs its step
often.  A run has *stalled* when the simulator has logged no progress for ``--stall`` s and has re-sent
its pending state meanwhile (its "no answer to the state of step K" warning).  Then, before anything is
stopped, the script collects for both nodes the Python stacks of every thread (``kill -USR1``: the
nodes dump them into their log, runtime.install_stack_dump), the /dev/shm files each maps,
/proc/PID/task/*/{stat,wchan}, /proc/PID/status and the CPU time; then it waits ``--after`` s to see whether the run recovers by itself,
and if it does not, collects the same again plus ``gdb -batch -ex 'thread apply all bt'`` (if gdb is
installed; gdb stops the process while it reads, so only for a stall that stays).  Everything lands in
``--out``/run_NNN.

The hogs are busy/sleep loops under ``nice`` (``--nice``, default 5): they preempt the nodes at random
points without starving the other users of a shared machine.  All processes the script starts are
stopped at the end (or on Ctrl-C).

``--intrude`` disturbs each run half-way: the controller frozen (SIGSTOP) for ``--freeze`` s while a new
participant subscribes its commands (``--no-intruder``: frozen only), or with ``--unlink`` the pair's
/dev/shm participant segments unlinked, as the old test fixture's clean-up did to any run started during a
test: that stalls a run for good every time (docs/safety.md, Known problems: the lockstep stall).

``--executor`` sets the ``executor`` parameter of both nodes (events, the default, or single_threaded).
``--drive-reading`` is pinned (rm_joint_side by default): the stall does not depend on the model, but a
run whose verdict might should never depend on the default.
"""

from __future__ import annotations

import argparse
import fcntl
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import List, Optional

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config", "step.yaml")
LOCK_DIR = os.path.join("/tmp", "blfanbg_ros_domains")
DOMAINS = (232, 231, 230)  # the tests take 1..200 (test/conftest.py), blfanbg bench 201..231 (201 + pid % 31)

HOG = ("import os, random, time\n"
       "r = random.Random(os.getpid())\n"
       "while True:\n"
       "    end = time.perf_counter() + r.uniform(0.001, 0.005)\n"
       "    while time.perf_counter() < end: pass\n"
       "    time.sleep(r.uniform(0.0, 0.002))\n")

PROGRESS = re.compile(r": t = ([0-9.]+) s, ")
RESEND = re.compile(r"no answer to the state of step (\d+) for [0-9.]+ s .*published it again \((\d+) so far\)")
# --intrude: a third participant that subscribes the controller's commands (reliable: it sends its
# acknowledgements to the controller's participant, so it opens the controller's shared-memory port),
# as a recorder, `ros2 topic echo` or a second bringup in the same domain would
INTRUDER = ("import sys, time, rclpy; from std_msgs.msg import Float64MultiArray; rclpy.init(); "
            "n = rclpy.create_node('blfanbg_stress_intruder'); "
            "n.create_subscription(Float64MultiArray, '/effort_controller/commands', lambda m: None, 10); "
            "end = time.monotonic() + float(sys.argv[1]); "
            "[rclpy.spin_once(n, timeout_sec=0.05) for _ in iter(lambda: time.monotonic() > end, True)]; "
            "n.destroy_node(); rclpy.try_shutdown()")
CAME_AGAIN = re.compile(r"state of step (\d+) came again")
LOGGED_AT_CAME_AGAIN = re.compile(r"\[([0-9]+\.[0-9]+)\] \[blfanbg_controller\]: \S+ state of step \d+ came again")


def try_lock(handle) -> bool:
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def claim_domain():
    """A ROS_DOMAIN_ID of DOMAINS no other lockstep_stress holds (the lock file the test fixture uses)."""
    os.makedirs(LOCK_DIR, exist_ok=True)
    handles = ((domain, open(os.path.join(LOCK_DIR, f"{domain}.lock"), "w")) for domain in DOMAINS)
    for domain, handle in handles:
        if try_lock(handle):
            return domain, handle
        handle.close()
    raise SystemExit(f"lockstep_stress: error: ROS_DOMAIN_ID {DOMAINS} taken (another lockstep_stress?)")


def read(path: str) -> str:
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as stream:
            return stream.read()
    except OSError:
        return ""


def cpu_seconds(pid: int) -> Optional[float]:
    """utime + stime of a process (all threads), s."""
    fields = read(f"/proc/{pid}/stat").rsplit(")", 1)[-1].split()
    if len(fields) < 13:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def thread_states(pid: int) -> str:
    lines = []
    try:
        tids = sorted(os.listdir(f"/proc/{pid}/task"), key=int)
    except OSError:
        return ""
    for tid in tids:
        stat = read(f"/proc/{pid}/task/{tid}/stat")
        name = stat[stat.find("(") + 1:stat.rfind(")")]
        rest = stat.rsplit(")", 1)[-1].split()
        wchan = read(f"/proc/{pid}/task/{tid}/wchan")
        if rest:
            lines.append(f"{tid:>8} {name:<16} state {rest[0]} utime {rest[11]} stime {rest[12]} wchan {wchan}")
    return "\n".join(lines)


def evidence(run_dir: str, label: str, proc: subprocess.Popen, tag: str) -> None:
    """What a process is doing, without stopping it: its threads' states and kernel wait channels, and
    the Python stacks of all threads (faulthandler, into the node's log)."""
    pid = proc.pid
    with open(os.path.join(run_dir, f"{label}.{tag}.txt"), "w", encoding="utf-8") as out:
        out.write(f"pid {pid}, cpu {cpu_seconds(pid)} s\n--- threads\n{thread_states(pid)}\n")
        out.write(f"--- status\n{read(f'/proc/{pid}/status')}\n")
        # the Fast DDS shared-memory segments it maps: "(deleted)" is a port or segment another process
        # removed (a failed health check regenerates a port), which this process may still be listening on
        maps = sorted({line.split(None, 5)[-1] for line in read(f"/proc/{pid}/maps").splitlines()
                       if "/dev/shm/" in line})
        out.write("--- /dev/shm mappings\n" + "\n".join(maps) + "\n")
        out.write("--- /dev/shm now\n" + "\n".join(sorted(os.listdir("/dev/shm"))) + "\n")
    try:
        os.kill(pid, signal.SIGUSR1)
    except ProcessLookupError:
        pass


def native_stacks(run_dir: str, label: str, proc: subprocess.Popen, gdb: str) -> None:
    """Every thread's native stack (gdb stops the process while it reads them: only for a stall that stays)."""
    with open(os.path.join(run_dir, f"{label}.gdb.txt"), "w", encoding="utf-8") as out:
        subprocess.run([gdb, "-p", str(proc.pid), "-batch", "-ex", "info threads", "-ex", "thread apply all bt"],
                       stdout=out, stderr=subprocess.STDOUT, timeout=120, check=False)


def stop(proc: subprocess.Popen, grace: float = 5.0) -> None:
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGKILL, None)):
        if proc.poll() is not None:
            return
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            continue


def shm_files_of(pids) -> List[str]:
    """The Fast DDS participant segments (/dev/shm/fastrtps_<id>, not the ports) the processes map."""
    paths = set()
    for pid in pids:
        for line in read(f"/proc/{pid}/maps").splitlines():
            path = line.split(None, 5)[-1]
            if path.startswith("/dev/shm/fastrtps_") and "_port" not in path and not path.endswith("(deleted)"):
                paths.add(path)
    return sorted(paths)


def intrude(procs, env, run_dir, args) -> float:
    """Freeze the controller (SIGSTOP: a starved process) for --freeze s while a new participant appears
    (none with --no-intruder); return the monotonic time of the SIGCONT."""
    controller = procs["controller"]
    if args.unlink:
        for path in shm_files_of([procs["sim"].pid, controller.pid]):
            for name in (path, path + "_el"):
                try:
                    os.unlink(name)
                except OSError:
                    pass
        procs["thawed_wall"] = time.time()
        return time.monotonic()
    os.kill(controller.pid, signal.SIGSTOP)
    try:
        if not args.no_intruder:
            with open(os.path.join(run_dir, "intruder.log"), "w", encoding="utf-8") as log:
                procs["intruder"] = subprocess.Popen([sys.executable, "-c", INTRUDER, str(args.freeze + 5.0)],
                                                     env=env, stdin=subprocess.DEVNULL, stdout=log,
                                                     stderr=subprocess.STDOUT, start_new_session=True)
        time.sleep(args.freeze)
    finally:
        os.kill(controller.pid, signal.SIGCONT)
        procs["thawed_wall"] = time.time()
    return time.monotonic()


def one_run(index: int, args, gdb: Optional[str]) -> dict:
    from blfanbg_ros.core.schema import write_overrides_file

    run_dir = os.path.join(args.out, f"run_{index:03d}")
    os.makedirs(run_dir, exist_ok=True)
    domain, lock = claim_domain()
    ros_log = tempfile.mkdtemp(prefix="ros_log_", dir=run_dir)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=ros_log, RMW_IMPLEMENTATION="rmw_fastrtps_cpp", PYTHONUNBUFFERED="1")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    overrides = write_overrides_file(os.path.join(run_dir, "overrides.yaml"), {
        "sim": {"timing.mode": "lockstep", "timing.duration": args.duration,
                "timing.progress_period": args.progress, "executor": args.executor,
                "drive.reading": args.drive_reading},
        "controller": {"state_timeout": 0.0, "use_sim_time": True, "executor": args.executor,
                       "drive.reading": args.drive_reading}})
    ros_args = ["--ros-args", "--params-file", CONFIG, "--params-file", overrides]
    procs = {}
    for label, module in (("controller", "controller_node"), ("sim", "sim_node")):
        log = open(os.path.join(run_dir, f"{label}.log"), "w", encoding="utf-8")
        procs[label] = subprocess.Popen([sys.executable, "-m", f"blfanbg_ros.ros.{module}", *ros_args],
                                        env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                        start_new_session=True)
        log.close()
    sim_log = os.path.join(run_dir, "sim.log")
    result = {"run": index, "domain": domain, "stalled": False, "rc": None, "resends": 0, "stall_step": None}
    start = time.monotonic()
    last_progress_text = ""
    last_progress_at = None
    intruded = False
    thawed = None
    try:
        while procs["sim"].poll() is None:
            time.sleep(0.2)
            text = read(sim_log)
            if "starting at t = 0" not in text:
                if time.monotonic() - start > args.startup:
                    result["error"] = f"no start within {args.startup} s"
                    break
                continue
            progress = PROGRESS.findall(text)
            mark = progress[-1] if progress else "start"
            now = time.monotonic()
            if mark != last_progress_text:
                last_progress_text, last_progress_at = mark, now
                if thawed is not None and "thaw_to_progress_s" not in result:
                    result["thaw_to_progress_s"] = round(now - thawed, 2)  # within the 0.2 s poll
                if args.intrude and not intruded and progress and float(mark) >= args.duration / 2:
                    intruded = True
                    thawed = last_progress_at = intrude(procs, env, run_dir, args)
                continue
            resends = RESEND.findall(text[text.rfind(f"t = {mark} s"):] if progress else text)
            if now - last_progress_at > args.stall and (resends or now - last_progress_at > args.hang):
                result["stalled"] = True
                result["stall_step"] = int(resends[-1][0]) if resends else None
                result["stalled_after_s"] = round(now - start, 2)
                for label in ("sim", "controller"):
                    result[f"{label}_cpu_s"] = cpu_seconds(procs[label].pid)
                    evidence(run_dir, label, procs[label], "evidence")
                time.sleep(args.after)  # does it recover by itself?
                after = PROGRESS.findall(read(sim_log))
                result["recovered"] = bool(after) and after[-1] != mark
                for label in ("sim", "controller"):
                    result[f"{label}_cpu_after_s"] = cpu_seconds(procs[label].pid)
                if not result["recovered"]:
                    for label in ("sim", "controller"):
                        evidence(run_dir, label, procs[label], "evidence_after")
                        if gdb:
                            native_stacks(run_dir, label, procs[label], gdb)
                break
    finally:
        for label in ("sim", "controller", "intruder"):
            if label in procs:
                stop(procs[label])
        thawed_wall = procs.pop("thawed_wall", None)
        lock.close()
    result["rc"] = procs["sim"].returncode
    text = read(sim_log)
    result["resends"] = len(RESEND.findall(text))
    summary = re.search(r"(\d+) states re-sent for want of an answer", text)
    result["resent_states"] = int(summary.group(1)) if summary else 0
    rate = re.search(r"\(([0-9.]+) steps/s\)", text)
    result["steps_per_s"] = float(rate.group(1)) if rate else None
    controller_log = read(os.path.join(run_dir, "controller.log"))
    result["came_again"] = len(CAME_AGAIN.findall(controller_log))
    if thawed_wall is not None:  # the controller's first answer to a state re-sent while it was frozen
        answers = [float(t) for t in LOGGED_AT_CAME_AGAIN.findall(controller_log) if float(t) >= thawed_wall]
        result["thaw_to_repeat_answered_s"] = round(answers[0] - thawed_wall, 2) if answers else None
    result["wall_s"] = round(time.monotonic() - start, 2)
    if not result["stalled"] and result["rc"] == 0 and not args.keep:
        shutil.rmtree(run_dir, ignore_errors=True)
    return result


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--duration", type=float, default=1.0, help="sim s per run (10,000 steps per s)")
    p.add_argument("--progress", type=float, default=0.01, help="timing.progress_period, sim s")
    p.add_argument("--stall", type=float, default=2.0, help="s without progress, with a re-send, that count as a stall")
    p.add_argument("--hang", type=float, default=30.0, help="s without progress (re-send or not) that count as a stall")
    p.add_argument("--after", type=float, default=5.0, help="s to watch a stalled run for recovery")
    p.add_argument("--startup", type=float, default=240.0, help="s allowed for the handshake (first compile)")
    p.add_argument("--hogs", type=int, default=2, help="CPU hog processes")
    p.add_argument("--nice", type=int, default=5, help="niceness of the hogs")
    p.add_argument("--executor", choices=("events", "single_threaded"), default="events")
    p.add_argument("--drive-reading", default="rm_joint_side")
    p.add_argument("--out", default=os.path.join(tempfile.gettempdir(), "blfanbg_stall"))
    p.add_argument("--keep", action="store_true", help="keep the logs of runs that did not stall")
    p.add_argument("--stop-on-stall", action="store_true")
    p.add_argument("--intrude", action="store_true",
                   help="half-way through each run, freeze the controller (SIGSTOP) for --freeze s while a new "
                        "participant subscribes its commands")
    p.add_argument("--no-intruder", action="store_true", help="with --intrude: only freeze the controller")
    p.add_argument("--unlink", action="store_true",
                   help="with --intrude: instead, unlink the pair's /dev/shm participant segments (and their _el "
                        "lock files) half-way, as a clean-up of 'every fastrtps_* file created since' does")
    p.add_argument("--freeze", type=float, default=2.0, help="s the controller stays frozen with --intrude")
    args = p.parse_args(argv)
    # Ctrl-C and SIGTERM end the loop in order (a shell that starts us in the background ignores SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    os.makedirs(args.out, exist_ok=True)
    gdb = shutil.which("gdb")
    hogs = [subprocess.Popen(["nice", "-n", str(args.nice), sys.executable, "-c", HOG], start_new_session=True)
            for _ in range(args.hogs)]
    stalls = 0
    try:
        from tqdm import tqdm
        bar = tqdm(range(args.runs), disable=not sys.stderr.isatty(), unit="run")
        for i in bar:
            r = one_run(i, args, gdb)
            stalls += r["stalled"]
            print(" ".join(f"{k}={v}" for k, v in r.items()), flush=True)
            bar.set_postfix(stalls=stalls)
            if r["stalled"] and args.stop_on_stall:
                break
    except KeyboardInterrupt:
        pass
    finally:
        for hog in hogs:
            stop(hog, grace=1.0)
    print(f"lockstep_stress: {stalls} stall(s); evidence in {args.out}", flush=True)
    return 1 if stalls else 0


if __name__ == "__main__":
    sys.exit(main())
