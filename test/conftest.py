"""Shared test fixtures.

ROS tests run real DDS across processes, confined to this machine:
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a fresh ``ROS_DOMAIN_ID`` per
test and ``ROS_LOG_DIR`` in the test's temp dir.  ``ros_env`` yields that
environment; processes started with ``ros_env.spawn`` are stopped (SIGINT,
then SIGKILL) after the test, and Fast DDS shared-memory files the test left
in /dev/shm are removed: those that appeared during the test and that no live
process uses (``ros.shm.remove_stale_shm``; unlinking the live files of another
run on the machine stalled it for good).  That clean-up is a safety net for tests that kill
with SIGKILL on purpose; test_ros_bringup's
``test_bringup_leaves_no_process_and_no_shm_file_behind`` checks without it
that a normal run leaves neither processes nor files.
"""

from __future__ import annotations

import fcntl
import itertools
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from blfanbg_ros.ros.shm import remove_stale_shm, shm_files, tracing_wait_files  # noqa: F401 - shm_files: test_ros_bringup

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config")
# 1..80 (and blfanbg bench 81..101): above 101 Fast DDS's ports (7400 + 250 * id + ...) fall in Linux's
# ephemeral range (32768-60999), where any socket of the machine may already hold one (the ROS 2 docs' advice
# for Linux); these went up to 200 before
MAX_DOMAIN_ID = 80
_domain_ids = itertools.count(1 + (os.getpid() % 16) * 5)
_LOCK_DIR = os.path.join("/tmp", "blfanbg_ros_domains")


def _claim_domain_id():
    """A ROS_DOMAIN_ID in 1..MAX_DOMAIN_ID that no other test on this machine holds (flock'd file per id).

    Two test runs at once (a developer's and CI's, or parallel helpers) would otherwise share a
    domain and see each other's messages.
    """
    os.makedirs(_LOCK_DIR, exist_ok=True)
    for _ in range(MAX_DOMAIN_ID):
        candidate = next(_domain_ids) % MAX_DOMAIN_ID + 1
        handle = open(os.path.join(_LOCK_DIR, f"{candidate}.lock"), "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return candidate, handle
    raise RuntimeError(f"no free ROS_DOMAIN_ID in 1..{MAX_DOMAIN_ID}")




class RosEnv(dict):
    """An environment dict for child processes, plus process bookkeeping."""

    def __init__(self, tmp_path):
        super().__init__(os.environ)
        self.domain_id, self._domain_lock = _claim_domain_id()
        self.log_dir = str(tmp_path / "ros_log")
        os.makedirs(self.log_dir, exist_ok=True)
        # the children's temporary files (bringup keeps its work folder, node logs and series, when a run fails,
        # as tests make it fail on purpose) go into the test's folder, not /tmp, where they stayed for good
        tmp_dir = str(tmp_path / "tmp")
        os.makedirs(tmp_dir, exist_ok=True)
        self.update({
            "TMPDIR": tmp_dir,
            "ROS_DOMAIN_ID": str(self.domain_id),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "ROS_LOG_DIR": self.log_dir,
            "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
            "PYTHONUNBUFFERED": "1",
        })
        self.update({"AMENT_PREFIX_PATH": self.get("AMENT_PREFIX_PATH", sys.prefix)})
        self.procs = []

    def spawn(self, argv, **kwargs):
        """Start a child process in this environment (own process group)."""
        kwargs.setdefault("stdout", subprocess.PIPE)
        kwargs.setdefault("stderr", subprocess.PIPE)
        kwargs.setdefault("text", True)
        proc = subprocess.Popen(argv, env=dict(self), start_new_session=True, **kwargs)
        self.procs.append(proc)
        return proc

    def python(self, module, *args, **kwargs):
        return self.spawn([sys.executable, "-m", module, *args], **kwargs)

    def stop_all(self, grace=5.0):
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace
        for proc in self.procs:
            remaining = max(0.1, deadline - time.monotonic())
            try:
                proc.wait(timeout=remaining)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait()


@pytest.fixture
def ros_env(tmp_path, monkeypatch):
    """Environment for multi-process DDS tests; also applied to this process."""
    before = shm_files()
    env = RosEnv(tmp_path)
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR", "RMW_IMPLEMENTATION",
                "AMENT_PREFIX_PATH"):
        monkeypatch.setenv(key, env[key])
    yield env
    env.stop_all()
    env._domain_lock.close()  # releases the flock
    # A process killed with SIGKILL cannot remove its Fast DDS segments; remove what this test left, and only
    # that: a file that appeared meanwhile and that a live process maps or holds open belongs to someone else's
    # run on this machine (another test, `make run`), and unlinking it stalls that run for good (docs/safety.md,
    # Known problems: the lockstep stall).
    remove_stale_shm(before)


def catches(pid: int, sig: int) -> bool:
    """True if process ``pid`` has a handler for ``sig`` (the SigCgt mask of /proc/PID/status)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as stream:
            mask = next(int(line.split()[1], 16) for line in stream if line.startswith("SigCgt:"))
    except (OSError, StopIteration, ValueError):
        return False
    return bool(mask >> (sig - 1) & 1)


def hung_process_report(proc, what: str) -> str:
    """Why ``proc`` (started with ``ros_env.spawn``) did not exit: its native stacks (gdb, when installed and
    allowed to attach) and its Python stacks (SIGUSR1, if the process handles it: our commands and nodes
    register faulthandler for it, and to any other process it would be fatal), then its group is SIGKILLed and
    its stderr returned with both.  For the failure message of a test that waited in vain: a hang once seen in
    CI can then be read, not guessed."""
    native = "(gdb is not installed)"
    if shutil.which("gdb"):
        try:
            done = subprocess.run(["gdb", "-p", str(proc.pid), "-batch", "-ex", "thread apply all bt 30"],
                                  capture_output=True, text=True, timeout=120)
            native = done.stdout + ("\n(gdb's stderr) " + done.stderr if done.stderr.strip() else "")
        except subprocess.TimeoutExpired:
            native = "(gdb did not answer within 120 s)"
    python = "the Python stacks last"
    try:
        if catches(proc.pid, signal.SIGUSR1):
            os.kill(proc.pid, signal.SIGUSR1)
            time.sleep(1.0)  # faulthandler writes from the handler; give the pipe a moment
        else:
            python = "no Python stacks: the process has no SIGUSR1 handler"
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:  # a child outside the group still holds the pipes
        err = "(its stderr stayed open 30 s after the SIGKILL: a process outside its group holds it)"
    return (f"{what}; pid {proc.pid} was SIGKILLed.\n--- its stderr ({python}) ---\n{(err or '')[-12000:]}"
            f"\n--- native stacks ---\n{native[-20000:]}")


def config(name):
    return os.path.join(CONFIG, name)


def process_state(pid):
    """The kernel's one-letter state of ``pid`` (R, S, T, Z, ...; /proc/PID/stat), or None once it is gone.  The
    name before it is in parentheses and may hold spaces, so the state is the first field after the last ')'."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as stream:
            return stream.read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return None


def freeze(pid, timeout=10.0):
    """SIGSTOP ``pid`` and return once the kernel shows it stopped (/proc state T): kill() only queues the
    signal, and a process running on the other core goes on until it next enters the kernel."""
    os.kill(pid, signal.SIGSTOP)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process_state(pid) in ("T", "t"):
            return
        time.sleep(0.001)
    raise AssertionError(f"process {pid} did not stop within {timeout:g} s of SIGSTOP")


_SHM_AT_START: set = set()
_TRACING_AT_START: set = set()


def pytest_sessionstart(session):
    """Fill the kernel's compile cache once, before any test starts node processes that would each compile:
    every entry point (core.warmup) of the 2-DOF closed form, which the chains share (one numba type,
    test_jit), then the 3-joint planar chain's (a cache load that checks it).  Cold, the parts take ~40 s
    (controller), ~80 s (plant) and ~85 s (the offline loop, which inlines the control law) on one core: the
    plant warms in a second process while the controller does, and the offline loop after both, on their
    cached callees (session 9: 144 s instead of 201 s one after the other).  Warming the chain with a
    ``simulate`` run once left the node's controller_compute out, and its compile fell into test_safety_core:
    59 s."""
    _SHM_AT_START.update(shm_files())
    _TRACING_AT_START.update(tracing_wait_files())
    if hasattr(session.config, "workerinput"):
        return  # a pytest-xdist worker: the controller process warmed up before it started the workers

    def warm(*args):
        return [sys.executable, "-m", "blfanbg_ros.core.warmup", *args]
    plant = subprocess.Popen(warm("--parts", "plant"))
    steps = [subprocess.run(warm("--parts", "controller"), timeout=900)]
    steps.append(subprocess.CompletedProcess(plant.args, plant.wait(timeout=900)))
    for args in ([], [os.path.join(CONFIG, "planar3_step.yaml")]):
        steps.append(subprocess.run(warm(*args), timeout=900))
    for step in steps:
        if step.returncode != 0:
            raise RuntimeError(f"kernel warm-up failed: {step.args} exited {step.returncode}")


def pytest_sessionfinish(session, exitstatus):
    """The per-test clean-up keeps a file that some process still used when that test ended (a node still
    exiting, the test process's own probe); three such files were left after a clean-clone CI run.  Once the
    session is over, what appeared during it and no live process uses goes too (the same rule), and so do
    LTTng-UST's wait files that the node processes' rclpy created (``ros.shm.tracing_wait_files``; two were
    left after the clean-clone CI of session 11)."""
    remove_stale_shm(_SHM_AT_START)
    remove_stale_shm(_TRACING_AT_START, tracing_wait_files, exiting_pid=os.getpid())


def pytest_configure(config):
    config.addinivalue_line("markers", "ros: starts ROS 2 processes over real DDS")
    config.addinivalue_line("markers", "slow: takes more than a few seconds")
    config.addinivalue_line("markers", "serial: measures wall-clock timing, deadlines or DDS losses, or runs two "
                                       "arms at once; make test runs these alone, after the parallel part")


ROS_FOLDERS = ("ros", "bench")  # test/ros/ and test/bench/ start ROS 2 processes over DDS


def pytest_collection_modifyitems(config, items):
    """Mark the tests that start node processes ``ros`` and ``slow`` (``make test-fast`` leaves them out)."""
    for item in items:
        if os.path.relpath(str(item.fspath), os.path.dirname(__file__)).split(os.sep)[0] in ROS_FOLDERS:
            item.add_marker(pytest.mark.ros)
            item.add_marker(pytest.mark.slow)
