"""``run_sweep``: expand and validate a spec, skip what the results directory holds, run the rest, record."""

from __future__ import annotations

import os
import sys
import time
import uuid
from dataclasses import dataclass
from typing import Optional

from blfanbg_ros.bag.outputs import holds_bag
from blfanbg_ros.core.schema import ParameterError, check_output_dir
from blfanbg_ros.study import store
from blfanbg_ros.study.points import expand
from blfanbg_ros.study.run import ERROR, NONFINITE, PointTask
from blfanbg_ros.study.spec import load_spec


@dataclass(frozen=True)
class SweepSummary:
    points: int        # in the spec
    skipped: int       # already in the results directory
    ran: int           # run by this call
    errors: int        # of those, recorded with an error
    nonfinite: int     # of those, recorded as non-finite
    out: str
    wall_s: float = 0.0      # the whole call, spec to compacted table
    run_s: float = 0.0       # sum over the points run of their measured simulate + metrics time (in the workers)
    validate_s: float = 0.0  # expanding the spec and validating every point
    record_s: float = 0.0    # rows, journal, Parquet parts and the compaction
    workers: int = 0         # worker slots the backend ran on

    def points_per_s(self) -> float:
        return self.ran / self.wall_s if self.wall_s > 0 else 0.0

    def parent_overhead_ms(self) -> float:
        """Per point run: the parent's own work outside the run (validate it, turn its result into rows)."""
        return 1e3 * (self.validate_s + self.record_s) / self.ran if self.ran else 0.0

    def idle_ms(self) -> float:
        """Per point run: worker-slot time not spent running a point (pool start, compile-cache load, transfer,
        the tail where a slot has nothing left), (wall x workers - run) / points."""
        return 1e3 * (self.wall_s * self.workers - self.run_s) / self.ran if self.ran else 0.0

    def throughput(self) -> str:
        """The sweep's own figures: points/s, run time vs the total, overhead per point."""
        if not self.ran:
            return f"{self.wall_s:.2f} s wall, nothing to run"
        share = self.run_s / (self.wall_s * self.workers) if self.workers else 0.0
        return (f"{self.ran} points in {self.wall_s:.2f} s wall on {self.workers} worker(s): "
                f"{self.points_per_s():.1f} points/s; run {1e3 * self.run_s / self.ran:.2f} ms/point "
                f"(sum {self.run_s:.2f} s, {100 * share:.1f} % of the worker time); overhead per point "
                f"{self.parent_overhead_ms():.3f} ms in the parent (validate {1e3 * self.validate_s / self.ran:.3f}, "
                f"record {1e3 * self.record_s / self.ran:.3f}), {self.idle_ms():.2f} ms of worker time not running")


def run_sweep(spec_path: str, out: str, backend, progress: Optional[bool] = None) -> SweepSummary:
    """Run every point of the spec that ``out`` does not hold yet; each finished batch is written at once.

    ``progress``: a tqdm bar with rate and ETA on stderr; None shows it only on a terminal.
    """
    t0 = time.perf_counter()
    spec = load_spec(spec_path)
    check_output_dir("--out", out, "a sweep's results directory, existing or creatable, and writable")
    if holds_bag(out):
        raise ParameterError(f"--out: {out} holds a bag, rule: a sweep's results directory (new, or a sweep's)")
    points = expand(spec)  # every point validated before anything runs
    validate_s = time.perf_counter() - t0
    ctx = store.RowContext(spec, store.results_schema(spec, points), uuid.uuid4().hex)
    done = set()
    if os.path.isdir(out):
        store.remove_temporaries(out)
        store.recover_journals(out, ctx.schema)
        done = store.done_keys(out)
    todo = [p for p in points if p.key not in done]
    by_key = {p.key: p for p in todo}
    tasks = [PointTask(p.key, p.sim, p.ctl, p.duration, spec.metrics) for p in todo]
    print(f"sweep: {len(points)} points, {len(points) - len(todo)} already in {out}, {len(todo)} to run on "
          f"{backend.describe()}", file=sys.stderr)
    errors = nonfinite = 0
    run_s = record_s = 0.0
    workers = 0
    if tasks:
        from blfanbg_ros.core.warmup import warm_up
        warm_up()  # fill the kernel cache once, so local workers load it instead of each compiling
        from tqdm import tqdm
        show = sys.stderr.isatty() if progress is None else progress
        with tqdm(total=len(tasks), unit="pt", desc="sweep", disable=not show, file=sys.stderr,
                  dynamic_ncols=True) as bar:
            journal = store.Journal(out, ctx.schema)
            try:
                for batch in backend.run(tasks):
                    t1 = time.perf_counter()
                    journal.append([r for o in batch for r in store.rows_for(ctx, by_key[o.key], o)], len(batch))
                    record_s += time.perf_counter() - t1
                    run_s += sum(o.run_s for o in batch)
                    errors += sum(o.status == ERROR for o in batch)
                    nonfinite += sum(o.status == NONFINITE for o in batch)
                    bar.update(len(batch))
            finally:
                journal.close()
        workers = backend.slots(len(tasks))
    t1 = time.perf_counter()
    if os.path.isdir(out):
        store.compact(out)
    record_s += time.perf_counter() - t1
    return SweepSummary(len(points), len(points) - len(todo), len(tasks), errors, nonfinite, out,
                        time.perf_counter() - t0, run_s, validate_s, record_s, workers)

