"""One point, run where a backend puts it: an offline run (core.simulation) and its metrics (core.metrics).

:func:`run_point` never raises for the point's own failure: an exception, or a run whose state or
torque goes non-finite, comes back as a :class:`PointOutcome` with its status and error, so the
sweep records it and goes on.
"""

from __future__ import annotations

from dataclasses import dataclass
import threading
import time
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

OK, ERROR, NONFINITE = "ok", "error", "nonfinite"
# Per-joint figures a task may ask for besides the JointMetrics fields (the paper report's Fig. 9 claim)
EXTRA_METRICS = ("network_f_rms_nm",)   # RMS of the true f (eq. 11) over the steady window, N*m


@dataclass(frozen=True)
class PointTask:
    """What a worker needs to run one point (picklable, small)."""
    key: str
    sim: Dict[str, Any]
    ctl: Dict[str, Any]
    duration: float               # s
    metrics: Tuple[str, ...]      # JointMetrics fields to return


@dataclass(frozen=True)
class PointOutcome:
    key: str
    status: str                   # ok, error or nonfinite
    error: Optional[str]          # one line; None when ok
    joints: List[Dict[str, Any]]  # per joint: the kept metrics (empty when the run raised)
    run_s: float = 0.0            # measured seconds of simulate + metrics in the worker (the sweep's overhead figure)


def _first_nonfinite(result) -> Optional[str]:
    for name in ("q", "dq", "tau_sat"):
        bad = ~np.isfinite(getattr(result, name))
        if bad.any():
            step = int(np.flatnonzero(bad.any(axis=1))[0])
            return f"{name} is non-finite from t = {result.t[step]:.6g} s"
    return None


# each worker thread's record, reused from point to point (simulation.record_buffer: fresh memory costs the
# kernel's zeroing, ~10 % of a 2 s run); per thread, because a Dask worker may run points in several threads
_records = threading.local()


def _record_for(sc, duration: float) -> np.ndarray:
    from blfanbg_ros.core.simulation import SERIES, run_steps
    shape = (len(SERIES), run_steps(sc, duration), len(sc.joints))  # simulate's count and its memory refusal
    buf = getattr(_records, "buffer", None)
    if buf is None or buf.shape != shape:
        buf = _records.buffer = np.empty(shape)
    return buf


def run_point(task: PointTask) -> PointOutcome:
    """Simulate one point and measure it; failures are returned, not raised.  Nothing returned refers to the
    run's record, which the thread's next point overwrites."""
    from blfanbg_ros.core.metrics import run_metrics
    from blfanbg_ros.core.simulation import scenario_from_params, simulate
    start = time.perf_counter()
    try:
        sc = scenario_from_params("sweep", task.sim, task.ctl)
        result = simulate(sc, duration=task.duration, out=_record_for(sc, task.duration))
        with np.errstate(all="ignore"):  # a non-finite run gives NaN metrics; it is reported as such
            m = run_metrics(result, task.ctl["metrics.steady_start"], task.ctl["metrics.jitter_window"],
                            with_jitter="jitter_rad" in task.metrics)  # the one costly metric, only when kept
    except Exception as exc:  # noqa: BLE001 - any failure of the point is the point's result
        text = " ".join(str(exc).split()) or "(no message)"
        return PointOutcome(task.key, ERROR, f"{type(exc).__name__}: {text}", [], time.perf_counter() - start)
    run_s = time.perf_counter() - start
    joints = [{k: getattr(j, k) for k in task.metrics if k not in EXTRA_METRICS} | {"min_margin_rad": j.min_margin_rad}
              for j in m.joints]
    if "network_f_rms_nm" in task.metrics:
        from blfanbg_ros.core.metrics import steady_window
        steady = steady_window(result.t, task.ctl["metrics.steady_start"])
        for i, row in enumerate(joints):
            row["network_f_rms_nm"] = float(np.sqrt(np.mean(result.f_true[steady, i] ** 2)))
    bad = _first_nonfinite(result)
    return PointOutcome(task.key, NONFINITE if bad else OK, bad, joints, run_s)


def run_points(tasks: List[PointTask]) -> List[PointOutcome]:
    """:func:`run_point` of each task in turn (one Dask task of several points: fewer tasks to schedule)."""
    return [run_point(t) for t in tasks]
