"""``run_sweep``: expand and validate a spec, skip what the results directory holds, run the rest, record."""

from __future__ import annotations

import os
import sys
import uuid
from dataclasses import dataclass
from typing import Optional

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


def run_sweep(spec_path: str, out: str, backend, progress: Optional[bool] = None) -> SweepSummary:
    """Run every point of the spec that ``out`` does not hold yet; each finished batch is written at once.

    ``progress``: a tqdm bar with rate and ETA on stderr; None shows it only on a terminal.
    """
    spec = load_spec(spec_path)
    store.check_results_dir("--out", out)
    points = expand(spec)  # every point validated before anything runs
    done = set()
    if os.path.isdir(out):
        store.remove_temporaries(out)
        done = store.done_keys(out)
    todo = [p for p in points if p.key not in done]
    ctx = store.RowContext(spec, store.results_schema(spec, points), uuid.uuid4().hex)
    by_key = {p.key: p for p in todo}
    tasks = [PointTask(p.key, p.sim, p.ctl, p.duration, spec.metrics) for p in todo]
    print(f"sweep: {len(points)} points, {len(points) - len(todo)} already in {out}, {len(todo)} to run on "
          f"{backend.describe()}", file=sys.stderr)
    errors = nonfinite = 0
    if tasks:
        from blfanbg_ros.core.warmup import warm_up
        warm_up()  # fill the kernel cache once, so local workers load it instead of each compiling
        from tqdm import tqdm
        show = sys.stderr.isatty() if progress is None else progress
        with tqdm(total=len(tasks), unit="pt", desc="sweep", disable=not show, file=sys.stderr,
                  dynamic_ncols=True) as bar:
            for batch in backend.run(tasks):
                rows = [r for o in batch for r in store.rows_for(ctx, by_key[o.key], o)]
                store.write_part(out, rows, ctx.schema)
                errors += sum(o.status == ERROR for o in batch)
                nonfinite += sum(o.status == NONFINITE for o in batch)
                bar.update(len(batch))
    if os.path.isdir(out):
        store.compact(out)
    return SweepSummary(len(points), len(points) - len(todo), len(tasks), errors, nonfinite, out)

