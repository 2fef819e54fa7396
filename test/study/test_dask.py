"""The Dask backend on a LocalCluster of 2 worker processes: the same table as the local pool, bit for bit."""

import re

import psutil
import pytest

from blfanbg_ros.study.backends import DaskBackend, LocalBackend, local_cluster, points_per_task
from blfanbg_ros.study.errors import BackendError
from blfanbg_ros.study.store import read_results
from blfanbg_ros.study.sweep import run_sweep

from .helpers import data_columns, tiny_spec


def assert_no_process_left(before):
    """Wait up to 10 s for the descendants started since ``before`` to exit, then none may be left.  A process
    can exit between listing it and reading it (a worker ending as the cluster shuts down): that one is gone."""
    procs = []
    for pid in children() - before:
        try:
            procs.append(psutil.Process(pid))
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(procs, timeout=10)
    left = []
    for pid in children() - before:  # listed again: one started meanwhile counts too
        try:
            left.append(psutil.Process(pid).cmdline())
        except psutil.NoSuchProcess:
            pass
    assert left == [], left


def children():
    """This process's descendants, less multiprocessing's resource tracker (one per interpreter, started by the
    first spawn context and ended with its parent: not something a sweep leaves behind)."""
    out = set()
    for p in psutil.Process().children(recursive=True):
        try:
            if "multiprocessing.resource_tracker" not in " ".join(p.cmdline()):
                out.add(p.pid)
        except psutil.NoSuchProcess:
            pass
    return out


def worker_environ(name):
    import os
    return os.environ.get(name)


def test_dask_local_cluster_equals_the_local_backend_and_leaves_no_process(tmp_path):
    """On study.backends.local_cluster, whose workers start without distributed's MALLOC_TRIM_THRESHOLD_
    (and keep its other variables)."""
    from distributed import Client
    path = tiny_spec(tmp_path)
    before = children()
    run_sweep(path, str(tmp_path / "local"), LocalBackend(2), progress=False)
    with local_cluster(2) as cluster:
        assert len(cluster.workers) == 2
        with Client(cluster) as client:
            assert set(client.run(worker_environ, "MALLOC_TRIM_THRESHOLD_").values()) == {None}
            assert set(client.run(worker_environ, "OMP_NUM_THREADS").values()) == {"1"}
        s = run_sweep(path, str(tmp_path / "dask"), DaskBackend(cluster.scheduler_address), progress=False)
    assert (s.points, s.ran, s.errors) == (4, 4, 0)
    local, dask = read_results(str(tmp_path / "local")), read_results(str(tmp_path / "dask"))
    assert local.num_rows == 8 and data_columns(local).equals(data_columns(dask))
    assert_no_process_left(before)


def test_an_unreachable_scheduler_is_one_line(tmp_path):
    with pytest.raises(BackendError, match=r"--scheduler: cannot reach tcp://127.0.0.1:9 within 1 s .*rule: the "
                                           r"address of a running Dask scheduler"):
        run_sweep(tiny_spec(tmp_path), str(tmp_path / "r"), DaskBackend("tcp://127.0.0.1:9", connect_timeout=1.0),
                  progress=False)
    assert not (tmp_path / "r").exists()


def test_the_dask_backend_keeps_a_bounded_window_of_points_in_flight(tmp_path, monkeypatch):
    """client.map of a whole sweep sent every point's parameters in one graph (a "large graph" warning at
    10,000 points); the backend submits IN_FLIGHT_PER_WORKER points per worker thread, and more as they finish."""
    import distributed
    from distributed import LocalCluster
    from blfanbg_ros.study.backends import IN_FLIGHT_PER_WORKER
    submitted, live, most = [], set(), [0]
    real = distributed.Client.submit

    def counting(self, *args, **kwargs):
        f = real(self, *args, **kwargs)
        live.difference_update({g for g in live if g.done()})
        live.add(f)
        submitted.append(f.key)
        most[0] = max(most[0], len(live))
        return f
    monkeypatch.setattr(distributed.Client, "submit", counting)
    path = tiny_spec(tmp_path, damping=(6.0, 3.0, 1.0, 0.5, 0.3, 0.2, 0.1), duration=0.02)  # 14 points
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      host="127.0.0.1") as cluster:
        s = run_sweep(path, str(tmp_path / "dask"), DaskBackend(cluster.scheduler_address), progress=False)
    assert (s.points, s.ran, s.errors) == (14, 14, 0)
    assert len(submitted) == len(set(submitted)) == 14
    assert 1 <= most[0] <= IN_FLIGHT_PER_WORKER
    assert read_results(str(tmp_path / "dask")).num_rows == 14 * 2


def test_points_per_task_batches_only_sweeps_big_enough_for_every_worker():
    assert points_per_task(10000, 2) == 8          # the most
    assert points_per_task(64, 1) == 4             # every worker still gets 16 tasks
    assert points_per_task(14, 1) == points_per_task(31, 2) == 1
    assert points_per_task(10000, 2, most=1) == 1


def test_a_batched_dask_sweep_equals_the_local_backend(tmp_path, monkeypatch):
    """64 points on one worker: 16 Dask tasks of 4 points (points_per_task), the table bit for bit the local
    backend's, no point run twice."""
    import distributed
    keys, tasks = [], []
    real = distributed.Client.submit

    def counting(self, fn, chunk, *args, **kwargs):
        tasks.append(len(chunk))
        keys.extend(t.key for t in chunk)
        return real(self, fn, chunk, *args, **kwargs)
    path = tiny_spec(tmp_path, damping=tuple(0.1 * (k + 1) for k in range(32)), duration=0.02)
    run_sweep(path, str(tmp_path / "local"), LocalBackend(2), progress=False)
    monkeypatch.setattr(distributed.Client, "submit", counting)
    with local_cluster(1) as cluster:
        s = run_sweep(path, str(tmp_path / "dask"), DaskBackend(cluster.scheduler_address), progress=False)
    assert (s.points, s.ran, s.errors) == (64, 64, 0)
    assert tasks == [4] * 16 and len(keys) == len(set(keys)) == 64
    local, dask = read_results(str(tmp_path / "local")), read_results(str(tmp_path / "dask"))
    assert dask.num_rows == 128 and data_columns(local.sort_by("key")).equals(data_columns(dask.sort_by("key")))


def test_a_cluster_without_workers_stops_the_sweep_in_one_line(tmp_path):
    """A sweep whose cluster has no worker (none started, or the last one lost: distributed hands a lost worker's
    tasks to the others, and with none left they wait) waited silently for good; after --worker-timeout s with no
    worker it stops with one line.  Run in a thread, so that a sweep that hangs fails the test."""
    import threading
    raised = []

    def sweep():
        try:
            run_sweep(tiny_spec(tmp_path), str(tmp_path / "r"), backend, progress=False)
        except BackendError as exc:
            raised.append(str(exc))
    before = children()
    with local_cluster(0) as cluster:
        backend = DaskBackend(cluster.scheduler_address, worker_timeout=2.0)
        runner = threading.Thread(target=sweep, daemon=True)
        runner.start()
        runner.join(timeout=120)
        assert not runner.is_alive(), "the sweep still waits for a cluster without workers"
    assert len(raised) == 1 and re.match(r"^--scheduler tcp://127\.0\.0\.1:\d+: the cluster has had no worker for 2 s "
                                         r"\(--worker-timeout to wait longer\), rule: points that did", raised[0]), raised
    assert_no_process_left(before)


def test_the_no_worker_watch_waits_for_workers_that_come_back():
    """The watch counts only an unbroken stretch without workers: a worker joining resets it."""
    import time
    from blfanbg_ros.study.backends import _NoWorkerWatch

    class Client:
        def __init__(self):
            self.answers, self.cancelled = [{}, {}, {"w": 1}, {}, {}, {}, {}], None

        def nthreads(self):
            return self.answers.pop(0) if len(self.answers) > 1 else self.answers[0]

        def cancel(self, futures):
            self.cancelled = futures
    client = Client()
    watch = _NoWorkerWatch(client, 2.5, lambda: ["f1", "f2"])
    t0 = time.monotonic()
    while not watch.reason and time.monotonic() - t0 < 20:
        time.sleep(0.1)
    watch.stop()
    assert watch.reason.startswith("the cluster has had no worker for 2.5 s") and client.cancelled == ["f1", "f2"]
    assert time.monotonic() - t0 >= 2.5 + 2  # not the first two empty answers: the worker at the third reset it


def test_worker_timeout_is_a_dask_option_of_finite_seconds():
    from blfanbg_ros.study.backends import make_backend
    from blfanbg_ros.study.errors import SweepError
    for value in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(SweepError, match=r"^--worker-timeout: .*, rule: a finite number of seconds > 0"):
            make_backend("dask", "tcp://127.0.0.1:8786", worker_timeout=value)
    with pytest.raises(SweepError, match=r"^--worker-timeout: goes with --backend dask"):
        make_backend("local", worker_timeout=5.0)
    assert make_backend("dask", "tcp://127.0.0.1:8786", worker_timeout=5.0).worker_timeout == 5.0
