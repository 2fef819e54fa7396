"""Desired trajectories x_d(t) and time-varying output constraints (Section 5).

Both are sums of sinusoids with analytic derivatives, so nothing is
differentiated numerically.  Per joint i:

* ``x_d,i(t) = offset_i + sum_k A_ik sin(w_ik t + phi_ik)``; a unit step is
  offset 1 with zero amplitude (it holds from t = 0, q(0) = 0 gives the step).
* ``y_min,i(t) = a_i + b_i sin(w_i t + phi_i)`` and likewise ``y_max,i(t)``
  (Assumption 3, eqs 22-23).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Sequence, Tuple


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


@dataclass(frozen=True)
class SumOfSinusoids:
    offset: Tuple[float, ...]
    amplitude: Tuple[Tuple[float, ...], ...]  # [joint][component]
    frequency: Tuple[Tuple[float, ...], ...]
    phase: Tuple[Tuple[float, ...], ...]

    @classmethod
    def joint_major(cls, offset: Sequence[float], amplitude: Sequence[float], frequency: Sequence[float],
                    phase: Sequence[float]) -> "SumOfSinusoids":
        n = len(offset)
        k = len(amplitude) // n

        def split(v):
            return tuple(tuple(v[i * k:(i + 1) * k]) for i in range(n))
        return cls(tuple(offset), split(amplitude), split(frequency), split(phase))

    def sample(self, t: float) -> RefSample:
        x, dx, ddx = [], [], []
        for i, c in enumerate(self.offset):
            v, d, dd = c, 0.0, 0.0
            for a, w, p in zip(self.amplitude[i], self.frequency[i], self.phase[i]):
                if a:
                    s, co = math.sin(w * t + p), math.cos(w * t + p)
                    v += a * s
                    d += a * w * co
                    dd -= a * w * w * s
            x.append(v)
            dx.append(d)
            ddx.append(dd)
        return RefSample(x, dx, ddx)


@dataclass(frozen=True)
class Bounds:
    lower: SumOfSinusoids
    upper: SumOfSinusoids

    def sample(self, t: float) -> BoundsSample:
        lo, hi = self.lower.sample(t), self.upper.sample(t)
        return BoundsSample(lo.x_d, lo.dx_d, hi.x_d, hi.dx_d)


def reference_from_params(p) -> SumOfSinusoids:
    return SumOfSinusoids.joint_major(p["reference.offset"], p["reference.amplitude"], p["reference.frequency"],
                                      p["reference.phase"])


def bounds_from_params(p) -> Bounds:
    def side(name):
        return SumOfSinusoids.joint_major(p[f"bounds.{name}.offset"], p[f"bounds.{name}.amplitude"],
                                          p[f"bounds.{name}.frequency"], p[f"bounds.{name}.phase"])
    return Bounds(side("lower"), side("upper"))
