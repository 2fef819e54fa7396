"""Where points run: a local process pool (default, every core) or a Dask distributed cluster.

Both take the same :class:`~blfanbg_ros.study.run.PointTask` objects to the same
:func:`~blfanbg_ros.study.run.run_point`, so a point's result does not depend on the backend.
Dask rather than Ray: it is pure Python (pip installs it on any machine the package runs on), and a
``LocalCluster`` is a few ordinary processes, with no object store in /dev/shm to size or clean up.
Each backend's :meth:`run` yields the outcomes in batches as they finish, in any order.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import multiprocessing
import os
import re
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, BrokenExecutor, ProcessPoolExecutor, wait
from typing import Iterator, List, Optional, Sequence

from blfanbg_ros.core.processes import set_parent_death_signal
from blfanbg_ros.study.errors import BackendError, SweepError
from blfanbg_ros.study.run import PointOutcome, PointTask, run_point, run_points

IN_FLIGHT_PER_WORKER = 4   # tasks submitted ahead per worker: each worker always has its next task queued
# Points in one Dask task, at most.  Each task costs the scheduler and client (in the sweep's process)
# ~6 ms of CPU beyond the point itself: 7.1-9.4 s of the parent's CPU for 1,000 single-point tasks, 3.2-4.8 s
# with 8 points a task, and the sweep 0.78-0.86x the wall (paired 1,000-point runs, session 10).  A sweep
# too small to give every worker TASKS_PER_WORKER tasks of that size gets smaller ones, down to one point.
POINTS_PER_TASK = 8
TASKS_PER_WORKER = 16


def points_per_task(points: int, workers: int, most: int = POINTS_PER_TASK) -> int:
    """Points in each Dask task: up to ``most``, while every worker still gets TASKS_PER_WORKER tasks."""
    return max(1, min(most, points // (TASKS_PER_WORKER * max(1, workers))))
RERUN = "rule: points that did not finish are run by the next sweep with the same spec and --out"


class _Backend:
    workers = 0

    def slots(self, tasks: int) -> int:
        """How many workers ran ``tasks`` points (the sweep's overhead figure)."""
        return min(self.workers, max(1, tasks))


class LocalBackend(_Backend):
    """A pool of ``workers`` processes (default: every core), started by spawn (no inherited threads)."""
    name = "local"

    def __init__(self, workers: Optional[int] = None) -> None:
        self.workers = workers or os.cpu_count() or 1

    def describe(self) -> str:
        return f"local process pool, {self.workers} worker{'s' * (self.workers != 1)}"

    def run(self, tasks: Sequence[PointTask]) -> Iterator[List[PointOutcome]]:
        ctx = multiprocessing.get_context("spawn")
        workers = min(self.workers, max(1, len(tasks)))
        # a bounded window of points in flight: wait() installs a waiter on every pending future, so with all
        # of a 10,000-point sweep submitted at once the parent spent ~20 ms a point in it (O(n^2) in all)
        window = IN_FLIGHT_PER_WORKER * workers
        queue = iter(tasks)
        # a worker ends with the sweep even when the sweep cannot stop it (SIGKILL): no orphan keeps computing
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=set_parent_death_signal,
                                   initargs=(signal.SIGTERM, os.getpid()))
        pending = set()
        try:
            with _workers_ignore_sigint():  # each of the first submits starts a worker (none is idle yet)
                pending = {pool.submit(run_point, t) for t in itertools.islice(queue, workers)}
            pending |= {pool.submit(run_point, t) for t in itertools.islice(queue, window - workers)}
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                pending |= {pool.submit(run_point, t) for t in itertools.islice(queue, len(done))}
                yield [_result(f) for f in done]
        except BrokenExecutor as exc:  # a worker died (killed, out of memory): submit() says so, not a result
            raise BackendError(f"backend lost a worker process ({type(exc).__name__}: {' '.join(str(exc).split())}),"
                               f" {RERUN}") from None
        except BaseException:  # KeyboardInterrupt (Ctrl-C, or SIGTERM: cli/sweep.py), a failed journal write
            _stop_now(pool)
            raise
        finally:
            for f in pending:
                f.cancel()
            pool.shutdown(wait=True, cancel_futures=True)


@contextlib.contextmanager
def _workers_ignore_sigint():
    """Ctrl-C is the sweep's, not each worker's: a terminal sends SIGINT to the whole process group, and workers
    interrupted while they started (in site's imports) or waited on their queue printed tracebacks.  While the
    pool starts its workers, SIGINT is ignored here: an ignored signal stays ignored across exec, and Python then
    installs no handler for it, so the workers ignore it from their first instruction.  (A Ctrl-C in those
    milliseconds, one fork and exec per worker, is lost; the next one stops the sweep.)  Only the main thread can
    set a handler."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _stop_now(pool: ProcessPoolExecutor) -> None:
    """End a local pool at once: the points in flight are lost (the next sweep with the same spec and --out runs
    them).  A plain shutdown after an interrupt could hang for good: in 3 of 13 Ctrl-C's the parent waited in
    the executor's join at exit while both workers waited on their call queue.  (run's finally cancels what is
    pending.)"""
    for process in list(getattr(pool, "_processes", {}).values()):  # the executor's own map (CPython 3.8-3.13)
        if process.is_alive():
            process.terminate()


CONNECT_TIMEOUT = 10.0  # s, distributed's own default for Client(timeout=)
WORKER_TIMEOUT = 60.0   # s a Dask sweep waits with no worker in the cluster before it stops (--worker-timeout)


class DaskBackend(_Backend):
    """The workers of a Dask distributed scheduler at ``address`` (tcp://host:port); they need this package."""
    name = "dask"

    def __init__(self, address: str, max_points_per_task: int = POINTS_PER_TASK,
                 connect_timeout: float = CONNECT_TIMEOUT, worker_timeout: float = WORKER_TIMEOUT) -> None:
        self.address = address
        self.max_points_per_task = max_points_per_task
        self.connect_timeout = connect_timeout  # s, how long to wait for the scheduler before giving up
        self.worker_timeout = worker_timeout    # s with no worker at all before the sweep stops
        self.workers = 0   # the cluster's worker threads, counted at the start of run

    def describe(self) -> str:
        return f"dask scheduler {self.address}"

    def run(self, tasks: Sequence[PointTask]) -> Iterator[List[PointOutcome]]:
        from distributed import Client, as_completed
        try:
            client = Client(self.address, timeout=self.connect_timeout)
        except (OSError, TimeoutError) as exc:
            raise BackendError(f"--scheduler: cannot reach {self.address} within {self.connect_timeout:g} s "
                               f"({' '.join(str(exc).split())}), rule: the address of a running Dask scheduler, "
                               "tcp://host:port (--connect-timeout to wait longer)") from None
        with client:
            self.workers = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())

            def submit(chunk: List[PointTask]):
                return client.submit(run_points, chunk, key=f"blfanbg-points-{chunk[0].key}", pure=False)
            # the same bounded window as the local pool: client.map of a 10,000-point sweep sent every task's
            # parameters in one graph (distributed warned "Sending large graph of size ..."), held them all on
            # the scheduler, and a cancelled sweep had all of them to cancel
            size = points_per_task(len(tasks), self.workers, self.max_points_per_task)
            queue = (list(tasks[i:i + size]) for i in range(0, len(tasks), size))
            live = {submit(c) for c in itertools.islice(queue, IN_FLIGHT_PER_WORKER * max(1, self.workers))}
            finished = as_completed(list(live))
            # distributed hands a lost worker's tasks to the others; with none left the sweep waited silently
            # for good, so a watcher cancels what is in flight once the cluster has had no worker for a while
            watcher = _NoWorkerWatch(client, self.worker_timeout, lambda: list(live))
            try:
                for batch in finished.batches():
                    if watcher.reason:
                        raise BackendError(f"--scheduler {self.address}: {watcher.reason}, {RERUN}")
                    live.difference_update(batch)
                    for c in itertools.islice(queue, len(batch)):
                        f = submit(c)
                        live.add(f)
                        finished.add(f)
                    yield [o for f in batch for o in _result(f)]
            finally:
                watcher.stop()
                client.cancel([f for f in live if not f.done()])


class _NoWorkerWatch:
    """A thread that asks the scheduler for its workers every second; once it has had none for ``timeout`` s it
    sets :attr:`reason` and cancels the futures ``in_flight()`` returns (so the sweep's wait for them ends)."""

    def __init__(self, client, timeout: float, in_flight) -> None:
        self.client, self.timeout, self.in_flight = client, timeout, in_flight
        self.reason = ""
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="blfanbg-no-worker-watch", daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        since = None
        while not self._done.wait(1.0):
            try:
                workers = len(self.client.nthreads())
            except Exception:  # noqa: BLE001 - the scheduler is gone: the sweep's own calls say so
                continue
            now = time.monotonic()
            since = None if workers else (since if since is not None else now)
            if since is not None and now - since >= self.timeout:
                self.reason = (f"the cluster has had no worker for {self.timeout:g} s (--worker-timeout to wait "
                               "longer)")
                while True:
                    try:
                        futures = self.in_flight()
                        break
                    except RuntimeError:  # the set changed while it was copied: copy again
                        continue
                try:
                    self.client.cancel(futures)
                except Exception:  # noqa: BLE001 - the scheduler went too: the sweep's own wait says so
                    pass
                return

    def stop(self) -> None:
        self._done.set()
        self._thread.join(timeout=5.0)


# Dask's nanny starts each worker with MALLOC_TRIM_THRESHOLD_=65536 (distributed's default
# ``distributed.nanny.pre-spawn-environ``).  Setting it fixes glibc's mmap threshold at 128 KiB, so every array
# of a point's metrics (a 2 s run: 20,000 x 2 doubles, 320 KB) is mapped, faulted in page by page and unmapped
# again: ~1,040 minor page faults a point inside a Dask worker against none in the local pool, whose glibc
# raises the threshold after the first such array (measured with getrusage around run_point, session 10).
# Sweep workers start better without it; the other variables stay as distributed sets them.
UNTRIMMED = "MALLOC_TRIM_THRESHOLD_"


def sweep_worker_environ() -> dict:
    """distributed's pre-spawn environment for worker processes, without MALLOC_TRIM_THRESHOLD_."""
    import dask
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
    environ.pop(UNTRIMMED, None)
    return environ


def local_cluster(workers: int):
    """A Dask LocalCluster of ``workers`` single-threaded worker processes on 127.0.0.1, no dashboard, whose
    workers start with :func:`sweep_worker_environ` (a context manager, like LocalCluster itself)."""
    import dask
    from distributed import LocalCluster
    with dask.config.set({"distributed.nanny.pre-spawn-environ": sweep_worker_environ()}):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                            host="127.0.0.1")


def _result(future) -> PointOutcome:
    try:
        return future.result()
    except Exception as exc:  # noqa: BLE001 - the backend's failure, not the point's (run_point catches those)
        raise BackendError(f"backend lost a point ({type(exc).__name__}: {' '.join(str(exc).split())}), "
                           f"{RERUN}") from None


SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")  # distributed's network transports (inproc: one process)
SCHEDULER_ADDRESS = re.compile(r"^(?:([a-z]+)://)?(\[[0-9A-Fa-f:.]+\]|[^\s/:\[\]]+):([0-9]{1,5})$")


def check_scheduler_address(address: str) -> None:
    """``[scheme://]host:port``, a scheme distributed takes (tcp when none is given), the port in 1-65535:
    refused in one line before any work (distributed raised a ValueError traceback for a missing port or an
    unknown scheme)."""
    match = SCHEDULER_ADDRESS.match(address)
    if (not match or (match.group(1) is not None and match.group(1) not in SCHEDULER_SCHEMES)
            or not 1 <= int(match.group(3)) <= 65535):
        raise SweepError(f"--scheduler: {address!r}, rule: [scheme://]host:port of a running Dask scheduler, the "
                         f"scheme one of {', '.join(SCHEDULER_SCHEMES)} (tcp if none), the port in 1-65535")


def make_backend(name: str, scheduler: Optional[str] = None, workers: Optional[int] = None,
                 connect_timeout: Optional[float] = None, worker_timeout: Optional[float] = None):
    for option, value in (("--connect-timeout", connect_timeout), ("--worker-timeout", worker_timeout)):
        if value is not None and not (math.isfinite(value) and value > 0.0):
            raise SweepError(f"{option}: {value}, rule: a finite number of seconds > 0")
    if name == "local":
        if scheduler:
            raise SweepError("--scheduler: goes with --backend dask, rule: the local backend has no scheduler")
        if connect_timeout is not None:
            raise SweepError("--connect-timeout: goes with --backend dask, rule: the local backend connects to nothing")
        if worker_timeout is not None:
            raise SweepError("--worker-timeout: goes with --backend dask, rule: the local backend owns its workers")
        if workers is not None and workers < 1:
            raise SweepError(f"--workers: {workers}, rule: >= 1")
        return LocalBackend(workers)
    if name == "dask":
        if not scheduler:
            raise SweepError("--scheduler: missing, rule: --backend dask needs the scheduler's address (tcp://host:port)")
        if workers is not None:
            raise SweepError("--workers: goes with --backend local, rule: a Dask cluster has its own workers")
        check_scheduler_address(scheduler)
        return DaskBackend(scheduler, connect_timeout=CONNECT_TIMEOUT if connect_timeout is None else connect_timeout,
                           worker_timeout=WORKER_TIMEOUT if worker_timeout is None else worker_timeout)
    raise SweepError(f"--backend: {name!r}, rule: one of local, dask")
