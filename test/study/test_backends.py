"""study/backends.py: the local pool keeps a bounded window of points in flight and yields every outcome once."""

import threading
from concurrent.futures import ThreadPoolExecutor

from blfanbg_ros.study import backends
from blfanbg_ros.study.run import OK, PointOutcome, PointTask


class CountingPool(ThreadPoolExecutor):
    """A thread pool in the process pool's place that records how many submitted points were unfinished."""
    most_in_flight = 0

    def __init__(self, max_workers, mp_context=None):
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
