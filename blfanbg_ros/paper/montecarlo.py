"""The report's Monte Carlo section: the first draws of config/sweeps/montecarlo_table5.yaml, run by the sweep.

``blfanbg paper`` runs :data:`DEFAULT_DRAWS` draws of the shipped spec (x 4 controllers) so that the report
always has the section and its figure.  The sweep draws point by point from one seeded generator, so these
draws are the first ones of the full 1,000-draw study: the same points, the same keys, the same rows.  The
full study is ``blfanbg sweep config/sweeps/montecarlo_table5.yaml`` and ``blfanbg paper --montecarlo
RESULTS`` (docs/montecarlo.md); the section says which of the two it shows.
"""

from __future__ import annotations

import os
import shutil
from typing import Optional

from blfanbg_ros.paper import report

SPEC = os.path.join(report.CONFIG_DIR, "sweeps", "montecarlo_table5.yaml")
# 50 draws x 4 controllers x 4 s at 1e-4 s: about 8 s on 2 cores, within the report's 60 s; enough for the
# paired count (does the network help, draw by draw) and the median, coarse for the 5 % / 95 % quantiles
DEFAULT_DRAWS = 50
RESULTS_DIR = "montecarlo_results"   # under the report's --out


def run_montecarlo(draws: int, jobs: int, out_dir: str, progress: Optional[bool] = None):
    """Sweep the first ``draws`` draws on ``jobs`` local processes into ``out_dir``/montecarlo_results (made
    afresh: the report reruns everything) and return its ``study.summary.Summary``."""
    from blfanbg_ros.study.backends import LocalBackend
    from blfanbg_ros.study.summary import summarize
    from blfanbg_ros.study.sweep import run_sweep
    os.makedirs(out_dir, exist_ok=True)
    results = os.path.join(out_dir, RESULTS_DIR)
    shutil.rmtree(results, ignore_errors=True)
    from blfanbg_ros.study.spec import write_variant
    summary = run_sweep(write_variant(SPEC, out_dir, draws=draws), results, LocalBackend(jobs), progress=progress)
    if summary.errors:  # a run that raises is a defect; one that goes non-finite is a result the summary counts
        from blfanbg_ros.study.errors import SweepError
        raise SweepError(f"--montecarlo-draws: {summary.errors} point(s) raised (their errors are in {results}), "
                         "rule: every Monte Carlo point runs")
    return summarize(results)
