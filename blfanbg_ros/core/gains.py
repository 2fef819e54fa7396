"""Smooth-switching backstepping gains, eqs 18-21 (Section 3.2).

Readings: ``arctan(x/beta)^2`` is read as ``arctan((x/beta)^2)``, so that the
``2/pi`` factor bounds the error gain to ``[delta, delta + alpha)`` and the
rate gain to ``(delta - xi, delta]``.  Eq. 19 is used as printed in the
formula, with xi the magnification and zeta the scale; the prose after it
swaps the two names, and its condition "delta > zeta" is read as delta > xi,
the condition Section 5 states and the one that keeps eq. 19 positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

TWO_OVER_PI = 2.0 / math.pi


@dataclass(frozen=True)
class SurfaceGains:
    """Per-joint parameters of one error surface (Table 2: index i = surface, j = joint)."""
    alpha: Tuple[float, ...]
    beta: Tuple[float, ...]
    delta: Tuple[float, ...]
    xi: Tuple[float, ...]
    zeta: Tuple[float, ...]
    sigma: Tuple[float, ...]


def error_gain(e: float, alpha: float, beta: float, delta: float) -> float:
    """Eq. 18: dk(e) = 2 alpha / pi * arctan((e / beta)^2) + delta, in [delta, delta + alpha)."""
    u = e / beta
    return TWO_OVER_PI * alpha * math.atan(u * u) + delta


def rate_gain(de: float, xi: float, zeta: float, delta: float) -> float:
    """Eq. 19: dk(de) = delta - 2 xi / pi * arctan((de / zeta)^2), in (delta - xi, delta]."""
    u = de / zeta
    return delta - TWO_OVER_PI * xi * math.atan(u * u)


def switching(e: float, sigma: float) -> float:
    """Eq. 20: f(e) = 1 - exp(-(e / sigma)^2); 0 at e = 0, -> 1 for |e| >> sigma."""
    u = e / sigma
    return 1.0 - math.exp(-u * u)


def smooth_switching_gain(e: float, de: float, g: SurfaceGains, j: int) -> float:
    """Eq. 21: dk = f(e) dk(e) + (1 - f(e)) dk(de) for joint j."""
    f = switching(e, g.sigma[j])
    return f * error_gain(e, g.alpha[j], g.beta[j], g.delta[j]) + (1.0 - f) * rate_gain(de, g.xi[j], g.zeta[j], g.delta[j])


def scheduled_gain(schedule: str, e: float, de: float, g: SurfaceGains, j: int) -> float:
    """The gain of one surface under a schedule: switching (eq. 21), error (eq. 18) or rate (eq. 19)."""
    if schedule == "switching":
        return smooth_switching_gain(e, de, g, j)
    if schedule == "error":
        return error_gain(e, g.alpha[j], g.beta[j], g.delta[j])
    if schedule == "rate":
        return rate_gain(de, g.xi[j], g.zeta[j], g.delta[j])
    raise ValueError(f"unknown gain schedule {schedule!r}")


def surface_from_params(p, surface: int) -> SurfaceGains:
    k = f"gains.surface{surface}."
    return SurfaceGains(*(tuple(p[k + name]) for name in ("alpha", "beta", "delta", "xi", "zeta", "sigma")))
