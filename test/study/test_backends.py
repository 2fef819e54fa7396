"""study/backends.py: the local pool keeps a bounded window of points in flight and yields every outcome once."""

import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import psutil
import pytest

from conftest import config
from blfanbg_ros.study import backends
from blfanbg_ros.study.errors import SweepError
from blfanbg_ros.study.run import OK, PointOutcome, PointTask


class CountingPool(ThreadPoolExecutor):
    """A thread pool in the process pool's place that records how many submitted points were unfinished."""
    most_in_flight = 0

    def __init__(self, max_workers, mp_context=None, initializer=None, initargs=()):
        super().__init__(max_workers=max_workers)
        self.lock, self.in_flight = threading.Lock(), 0

    def submit(self, fn, *args):
        with self.lock:
            self.in_flight += 1
            CountingPool.most_in_flight = max(CountingPool.most_in_flight, self.in_flight)
        future = super().submit(fn, *args)
        future.add_done_callback(self._finished)
        return future

    def _finished(self, _):
        with self.lock:
            self.in_flight -= 1


def quick_point(task):
    return PointOutcome(task.key, OK, None, [], 0.0)


def test_the_local_pool_keeps_a_bounded_window_of_points_in_flight(monkeypatch):
    """All 10,000 points submitted at once made each wait() walk every pending future: O(n^2) in the parent,
    ~20 ms a point at 10,000.  The window keeps it to IN_FLIGHT_PER_WORKER per worker, and no point is lost."""
    monkeypatch.setattr(backends, "ProcessPoolExecutor", CountingPool)
    monkeypatch.setattr(backends, "run_point", quick_point)
    CountingPool.most_in_flight = 0
    tasks = [PointTask(f"k{i}", {}, {}, 0.0, ()) for i in range(500)]
    keys = [o.key for batch in backends.LocalBackend(2).run(tasks) for o in batch]
    assert sorted(keys) == sorted(t.key for t in tasks)            # each point once
    assert 0 < CountingPool.most_in_flight <= backends.IN_FLIGHT_PER_WORKER * 2


# ---------------------------------------------------------------- a sweep interrupted, a worker lost


LONG_SPEC = """base: {base}
controllers: [blf_anbg]
duration: 2.0
metrics: [overshoot_rad]
axes:
  - param: drive.motor_damping
    grid: {{start: 0.05, stop: 6.0, num: 400, scale: log}}
"""


def start_sweep(tmp_path):
    spec = tmp_path / "long.yaml"
    spec.write_text(LONG_SPEC.format(base=config("step.yaml")))
    out = tmp_path / "out"
    # Python's own SIGINT handler, set in the child: a test process started in the background (CI's shell
    # without job control) ignores SIGINT, an ignored signal stays ignored across exec, and the sweep would run on
    command = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
               "from blfanbg_ros.cli.main import main; sys.exit(main(sys.argv[1:]))")
    p = subprocess.Popen([sys.executable, "-c", command, "sweep", str(spec), "--out", str(out), "--workers", "2"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    return p, out


def workers_of(pid):
    """The pool's worker processes: the sweep's children running multiprocessing's spawn_main (psutil, as
    test_dask.children walks a process's children)."""
    found = []
    try:
        children = psutil.Process(pid).children()
    except psutil.NoSuchProcess:
        return found
    for child in children:
        try:
            if "spawn_main" in " ".join(child.cmdline()):
                found.append(child.pid)
        except psutil.NoSuchProcess:
            pass
    return found


def wait_for_workers(p, count=2, timeout=60.0):
    """The workers, as soon as ``count`` exist: while they are still starting up (their interpreter's imports),
    the moment a Ctrl-C made them print tracebacks, and once the sweep itself takes SIGINT again (it ignores it
    for the few milliseconds in which it starts them, study.backends._workers_ignore_sigint)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len(workers_of(p.pid)) >= count and p.poll() is None and not ignores_sigint(p.pid):
            return workers_of(p.pid)
        assert p.poll() is None, p.communicate()[1][-2000:]
        time.sleep(0.05)
    raise AssertionError("the pool's workers never started")


def act_and_wait(p, act) -> str:
    """act(), then the sweep's stderr once it has ended (killed with its group if it has not within 60 s)."""
    try:
        act()
        return p.communicate(timeout=60)[1]
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()


def ignores_sigint(pid) -> bool:
    """SIGINT's bit in the process's ignored-signal mask (/proc/PID/status, SigIgn)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            mask = next(int(line.split()[1], 16) for line in f if line.startswith("SigIgn:"))
    except (OSError, StopIteration):
        return True
    return bool(mask & (1 << (signal.SIGINT - 1)))


def group_is_gone(pgid) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.parametrize("how", ["ctrl-c", "sigint to the parent", "sigterm"])
def test_an_interrupted_local_sweep_stops_its_workers_and_says_how_to_go_on(tmp_path, how):
    """Ctrl-C sends SIGINT to the whole group, `timeout -s INT` to the parent only, `timeout` SIGTERM.  Before,
    workers printed KeyboardInterrupt tracebacks, 3 of 13 parent-only interrupts hung for good in the executor's
    join, and a SIGTERM killed the parent alone, its workers left running as orphans."""
    p, out = start_sweep(tmp_path)
    send = {"ctrl-c": lambda: os.killpg(p.pid, signal.SIGINT), "sigint to the parent": lambda: os.kill(p.pid, signal.SIGINT),
            "sigterm": lambda: os.kill(p.pid, signal.SIGTERM)}[how]
    err = act_and_wait(p, lambda: (wait_for_workers(p), send()))
    assert p.returncode == 130, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
    assert err.strip().splitlines()[-1] == (f"blfanbg sweep: interrupted; the points that finished are in {out}: "
                                            "the same command runs the rest")
    deadline = time.monotonic() + 10
    while not group_is_gone(p.pid) and time.monotonic() < deadline:  # the workers end with the parent
        time.sleep(0.05)
    assert group_is_gone(p.pid), "a worker of the interrupted sweep is still running"


def test_a_lost_local_worker_stops_the_sweep_in_one_line(tmp_path):
    p, out = start_sweep(tmp_path)
    err = act_and_wait(p, lambda: os.kill(wait_for_workers(p)[0], signal.SIGKILL))
    assert p.returncode == 2, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith("blfanbg sweep: error: backend lost a ") and "rule: points that did not finish are run " \
        "by the next sweep with the same spec and --out" in last, last


@pytest.mark.parametrize("address", ["notanaddress", "tcp://127.0.0.1", "tcp://h:notaport", "foo://x:1",
                                     "tcp://h:70000", "tcp://:8786", "inproc://x:1"])
def test_a_malformed_scheduler_address_is_one_line_before_any_work(address):
    with pytest.raises(SweepError, match=r"^--scheduler: .*, rule: \[scheme://\]host:port of a running Dask scheduler"):
        backends.make_backend("dask", address)


def test_a_well_formed_scheduler_address_passes():
    for address in ("tcp://127.0.0.1:8786", "tls://scheduler.lab:8786", "tcp://[::1]:8786", "10.0.0.5:8786",
                    "ws://h:8786", "ucx://h:8786"):
        assert backends.make_backend("dask", address).address == address


def test_the_workers_of_a_killed_sweep_end_with_it(tmp_path):
    """SIGKILL gives the sweep no chance to stop its pool: each worker has asked the kernel for SIGTERM when its
    parent dies (core.processes.set_parent_death_signal), so none is left computing."""
    p, out = start_sweep(tmp_path)
    workers = []
    act_and_wait(p, lambda: (workers.extend(wait_for_workers(p)), os.kill(p.pid, signal.SIGKILL)))
    deadline = time.monotonic() + 20
    while any(os.path.exists(f"/proc/{w}") for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [w for w in workers if os.path.exists(f"/proc/{w}")], "a worker outlived its killed sweep"
