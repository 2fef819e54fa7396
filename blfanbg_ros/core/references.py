"""Desired trajectories x_d(t) and time-varying output constraints (Section 5), compiled.

Both are sums of sinusoids with analytic derivatives, so nothing is
differentiated numerically.  Per joint i:

* ``x_d,i(t) = offset_i + sum_k A_ik sin(w_ik t + phi_ik)``; a unit step is
  offset 1 with zero amplitude (it holds from t = 0, q(0) = 0 gives the step).
* ``y_min,i(t) = a_i + b_i sin(w_i t + phi_i)`` and likewise ``y_max,i(t)``
  (Assumption 3, eqs 22-23).

A :class:`Trajectory` is sampled into one (7, n) array, rows ``X_D .. DY_MAX``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, NamedTuple, Sequence

import math

import numpy as np

from blfanbg_ros.core.jit import njit

# rows of a trajectory sample
X_D, DX_D, DDX_D, Y_MIN, DY_MIN, Y_MAX, DY_MAX = range(7)
SAMPLE_ROWS = 7


class Sinusoids(NamedTuple):
    """offset_i + sum_k A_ik sin(w_ik t + phi_ik), per joint i."""
    offset: np.ndarray     # (n,) rad
    amplitude: np.ndarray  # (n, K) rad
    frequency: np.ndarray  # (n, K) rad/s
    phase: np.ndarray      # (n, K) rad


class Trajectory(NamedTuple):
    """The reference x_d(t) and the constraints y_min(t), y_max(t)."""
    reference: Sinusoids
    lower: Sinusoids
    upper: Sinusoids


@njit(inline="always")
def sample_sinusoids(s, t, out, value, rate, accel):
    """Write x(t), dx/dt and (if accel >= 0) d^2x/dt^2 of every joint into rows value, rate, accel of out."""
    offset, amplitude, frequency, phase = s.offset, s.amplitude, s.frequency, s.phase
    for i in range(offset.shape[0]):
        v, d, dd = offset[i], 0.0, 0.0
        for k in range(amplitude.shape[1]):
            a = amplitude[i, k]
            if a:
                w = frequency[i, k]
                arg = w * t + phase[i, k]
                sn, co = math.sin(arg), math.cos(arg)
                v += a * sn
                d += a * w * co
                dd -= a * w * w * sn
        out[value, i] = v
        out[rate, i] = d
        if accel >= 0:
            out[accel, i] = dd


@njit(inline="always")
def sample_trajectory(traj, t, out):
    """Fill the (7, n) sample ``out`` at time t (s): x_d, dx_d, ddx_d, y_min, dy_min, y_max, dy_max."""
    sample_sinusoids(traj.reference, t, out, X_D, DX_D, DDX_D)
    sample_sinusoids(traj.lower, t, out, Y_MIN, DY_MIN, -1)
    sample_sinusoids(traj.upper, t, out, Y_MAX, DY_MAX, -1)


def sinusoids(offset: Sequence[float], amplitude: Sequence[float], frequency: Sequence[float],
              phase: Sequence[float]) -> Sinusoids:
    """From the params file's joint-major flat lists (K components per joint)."""
    n = len(offset)
    k = len(amplitude) // n

    def grid(v):
        return np.ascontiguousarray(np.asarray(v, dtype=np.float64).reshape(n, k))
    return Sinusoids(np.asarray(offset, dtype=np.float64), grid(amplitude), grid(frequency), grid(phase))


def trajectory_from_params(p) -> Trajectory:
    def side(name):
        return sinusoids(p[f"bounds.{name}.offset"], p[f"bounds.{name}.amplitude"], p[f"bounds.{name}.frequency"],
                         p[f"bounds.{name}.phase"])
    ref = sinusoids(p["reference.offset"], p["reference.amplitude"], p["reference.frequency"], p["reference.phase"])
    return Trajectory(ref, side("lower"), side("upper"))


@dataclass(frozen=True)
class RefSample:
    """x_d, dx_d, ddx_d at one instant (rad, rad/s, rad/s^2)."""
    x_d: List[float]
    dx_d: List[float]
    ddx_d: List[float]


@dataclass(frozen=True)
class BoundsSample:
    """y_min, dy_min, y_max, dy_max at one instant (rad, rad/s)."""
    y_min: List[float]
    dy_min: List[float]
    y_max: List[float]
    dy_max: List[float]


def split_sample(sample: np.ndarray):
    """A (7, n) sample as (RefSample, BoundsSample) of lists, for messages and callers outside the kernel."""
    rows = sample.tolist()
    return (RefSample(rows[X_D], rows[DX_D], rows[DDX_D]),
            BoundsSample(rows[Y_MIN], rows[DY_MIN], rows[Y_MAX], rows[DY_MAX]))


def join_sample(ref: RefSample, bounds: BoundsSample) -> np.ndarray:
    """The (7, n) sample array of a RefSample and a BoundsSample."""
    return np.array([ref.x_d, ref.dx_d, ref.ddx_d, bounds.y_min, bounds.dy_min, bounds.y_max, bounds.dy_max],
                     dtype=np.float64)
