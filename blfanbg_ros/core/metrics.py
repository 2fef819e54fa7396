"""Per-joint performance metrics of a run (numpy only).

Definitions (also in the README).  e = q - q_d; the steady window is
t >= ``metrics.steady_start``; a run that ends before it uses its second half
instead (then the "steady" figures describe the transient).

* **rise time** (s): from the first instant |e| <= 0.9 |e(0)| to the first
  instant |e| <= 0.1 |e(0)|; for a unit step from rest this is the usual
  10 %-90 % rise.  0 if e(0) = 0; None if never reached.
* **settling time** (s): the last instant |e| > 2 % of |e(0)| (0 if never);
  how long the transient lasts, overshoot and ringing included.
* **steady tracking-error band** (rad): max |e| over the steady window,
  reported as +-band like the paper's tables.
* **jitter range** (rad): peak-to-peak of e minus its centred moving average
  (``metrics.jitter_window`` long) over the steady window, where the full
  window fits: the fast oscillation around the tracking error, not the error.
* **overshoot** (rad): the largest excursion of e to the side opposite to
  e(0): max(0, max_t -sgn(e(0)) e(t)).
* **minimum barrier margin** (rad): min over t of min(q - y_min, y_max - q);
  negative means the constraint was violated.
* **fraction of time saturated**: share of periods with the command outside
  [tau_min, tau_max] (eq. 9 clipped it).
* **peak torque** (N*m): max |tau_s| applied.
* **network error** (N*m): RMS of f - f_hat over the steady window, f the true
  lumped term of eq. 11 the simulator knows.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import List, Optional

import numpy as np


@dataclass
class JointMetrics:
    name: str
    rise_time_s: Optional[float]
    settling_time_s: Optional[float]
    error_band_rad: float
    jitter_rad: Optional[float]   # None when not asked for (run_metrics(with_jitter=False))
    overshoot_rad: float
    min_margin_rad: float
    saturated_fraction: float
    peak_torque_nm: float
    network_error_rms_nm: float

    def as_dict(self):
        return asdict(self)


@dataclass
class RunMetrics:
    scenario: str
    controller: str
    duration_s: float
    dt_s: float
    joints: List[JointMetrics]

    @property
    def constraint_violated(self) -> bool:
        return any(j.min_margin_rad < 0.0 for j in self.joints)

    def as_dict(self):
        return {"scenario": self.scenario, "controller": self.controller, "duration_s": self.duration_s,
                "dt_s": self.dt_s, "constraint_violated": self.constraint_violated,
                "joints": [j.as_dict() for j in self.joints]}


def rise_time(t: np.ndarray, e: np.ndarray) -> Optional[float]:
    """The time |e| takes from 90 % to 10 % of |e(0)| (s); None when there is no step to rise (e(0) = 0, a run
    that starts on its reference) or |e| never gets there."""
    e0 = abs(e[0])
    if e0 == 0.0:
        return None
    a = np.abs(e)
    hit90 = np.flatnonzero(a <= 0.9 * e0)
    hit10 = np.flatnonzero(a <= 0.1 * e0)
    if len(hit10) == 0 or len(hit90) == 0:
        return None
    return float(t[hit10[0]] - t[hit90[0]])


def settling_time(t: np.ndarray, e: np.ndarray, band: float = 0.02) -> Optional[float]:
    """The last instant |e| > band |e(0)| (s; 0 if none); None when there is no step (e(0) = 0: every error
    would be outside a band of 0) or |e| is outside the band at the run's last sample (it has not settled:
    the end of the run is no settling time)."""
    e0 = abs(e[0])
    if e0 == 0.0:
        return None
    outside = np.flatnonzero(np.abs(e) > band * e0)
    if not len(outside):
        return 0.0
    if outside[-1] == len(e) - 1:
        return None
    return float(t[outside[-1]])


def overshoot(e: np.ndarray) -> float:
    s = np.sign(e[0])
    if s == 0.0:
        return float(np.max(np.abs(e)))
    return float(max(0.0, np.max(-s * e)))


def jitter(e: np.ndarray, window: int) -> float:
    """Peak-to-peak of e minus its centred moving average, where the full window fits."""
    if len(e) == 0:
        return 0.0
    window = max(1, min(window, len(e) // 2 or 1))
    trend = np.convolve(e, np.ones(window) / window, mode="valid")  # trend[k] centres on e[k + window // 2]
    start = window // 2
    fast = e[start:start + len(trend)] - trend
    return float(np.max(fast) - np.min(fast))


def steady_window(t: np.ndarray, steady_start: float) -> np.ndarray:
    """The mask of the steady window, t >= steady_start; a run that ends before it, its second half.

    Every "over the steady window" figure uses this, so none is a mean of nothing (a NaN and
    a numpy RuntimeWarning) for a run shorter than ``steady_start``.
    """
    steady = t >= steady_start
    if not np.any(steady):
        steady = t >= t[len(t) // 2]
    return steady


def joint_metrics(name: str, t, q, q_d, y_min, y_max, tau, tau_sat, tau_min, tau_max, f_true, f_hat,
                  steady_start: float, jitter_window: float, dt: float, with_jitter: bool = True) -> JointMetrics:
    """The metrics of one joint; ``with_jitter=False`` leaves the jitter out (None): its moving average is a
    convolution of the steady window with ``jitter_window / dt`` taps, most of the metrics' cost (a 2 s sweep
    point: ~2 of ~3 ms), and a sweep that does not keep it need not pay it."""
    e = q - q_d
    steady = steady_window(t, steady_start)
    es = e[steady]
    sat = (tau >= tau_max) | (tau <= tau_min)
    err_f = (f_true - f_hat)[steady]
    return JointMetrics(
        name=name,
        rise_time_s=rise_time(t, e),
        settling_time_s=settling_time(t, e),
        error_band_rad=float(np.max(np.abs(es))),
        jitter_rad=jitter(es, int(round(jitter_window / dt))) if with_jitter else None,
        overshoot_rad=overshoot(e),
        min_margin_rad=float(np.min(np.minimum(q - y_min, y_max - q))),
        saturated_fraction=float(np.mean(sat)),
        peak_torque_nm=float(np.max(np.abs(tau_sat))),
        network_error_rms_nm=float(math.sqrt(np.mean(err_f ** 2))),
    )


def run_metrics(result, steady_start: float = 2.0, jitter_window: float = 0.05, with_jitter: bool = True) -> RunMetrics:
    """Metrics of a :class:`~blfanbg_ros.core.simulation.SimResult` (or anything with its arrays); without
    ``with_jitter`` every joint's jitter_rad is None (:func:`joint_metrics`)."""
    joints = []
    for j, name in enumerate(result.joints):
        joints.append(joint_metrics(
            name, result.t, result.q[:, j], result.q_d[:, j], result.y_min[:, j], result.y_max[:, j],
            result.tau[:, j], result.tau_sat[:, j], result.tau_min[j], result.tau_max[j],
            result.f_true[:, j], result.f_hat[:, j], steady_start, jitter_window, result.dt, with_jitter))
    return RunMetrics(result.scenario, result.controller, round(result.duration, 9), result.dt, joints)


def steady_window_note(t: np.ndarray, steady_start: float) -> str:
    """A note for the terminal when :func:`steady_window` fell back to the run's second half ('' otherwise):
    the steady-window figures then describe the transient, which a reader of the table should know."""
    if len(t) == 0 or np.any(t >= steady_start):
        return ""
    return (f"note: the run ends before metrics.steady_start = {steady_start:g} s, so band, jitter and f err are "
            f"over its second half (t >= {t[len(t) // 2]:g} s)")


def table_and_note(m: RunMetrics, t: np.ndarray, steady_start: float) -> str:
    """:func:`format_table`, and under it :func:`steady_window_note` when the run has one: what the commands
    print (the note is part of what the table means)."""
    note = steady_window_note(t, steady_start)
    return format_table(m) + (f"\n{note}" if note else "")


def format_table(m: RunMetrics) -> str:
    """A fixed-width per-joint table for the terminal."""
    cols = [("joint", "name", "{}"), ("rise s", "rise_time_s", "{:.4f}"), ("settle s", "settling_time_s", "{:.4f}"),
            ("band +-rad", "error_band_rad", "{:.2e}"),
            ("jitter rad", "jitter_rad", "{:.2e}"), ("overshoot", "overshoot_rad", "{:.4f}"),
            ("min margin", "min_margin_rad", "{:+.4f}"), ("sat frac", "saturated_fraction", "{:.3f}"),
            ("peak N*m", "peak_torque_nm", "{:.2f}"), ("f err rms", "network_error_rms_nm", "{:.3g}")]
    rows = [[h for h, _, _ in cols]]
    for j in m.joints:
        row = []
        for _, key, fmt in cols:
            v = getattr(j, key)
            row.append("n/a" if v is None else fmt.format(v))
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(cols))]
    lines = [f"{m.scenario} / {m.controller}: {m.duration_s:g} s at dt = {m.dt_s:g} s"
             + ("  CONSTRAINT VIOLATED" if m.constraint_violated else "")]
    for k, r in enumerate(rows):
        lines.append("  ".join(c.rjust(w) for c, w in zip(r, widths)))
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)
