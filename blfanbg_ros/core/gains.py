"""Smooth-switching backstepping gains, eqs 18-21 (Section 3.2), compiled.

Readings: ``arctan(x/beta)^2`` is read as ``arctan((x/beta)^2)``, so that the
``2/pi`` factor bounds the error gain to ``[delta, delta + alpha)`` and the
rate gain to ``(delta - xi, delta]``.  Eq. 19 is used as printed in the
formula, with xi the magnification and zeta the scale; the prose after it
swaps the two names, and its condition "delta > zeta" is read as delta > xi,
the condition Section 5 states and the one that keeps eq. 19 positive.

A surface's parameters are one (6, n) array, rows ``ALPHA .. SIGMA`` (Table 2:
index i = surface, j = joint); see :func:`surface_from_params`.
"""

from __future__ import annotations

import math

import numpy as np

from blfanbg_ros.core.jit import njit

TWO_OVER_PI = 2.0 / math.pi

# rows of a surface's (6, n) parameter array
ALPHA, BETA, DELTA, XI, ZETA, SIGMA = range(6)
SURFACE_ROWS = ("alpha", "beta", "delta", "xi", "zeta", "sigma")

# gain schedules (controller variants of Section 5.1)
SWITCHING, ERROR, RATE = 0, 1, 2
SCHEDULES = {"switching": SWITCHING, "error": ERROR, "rate": RATE}


@njit(inline="always")
def error_gain(e, alpha, beta, delta):
    """Eq. 18: dk(e) = 2 alpha / pi * arctan((e / beta)^2) + delta, in [delta, delta + alpha)."""
    u = e / beta
    return TWO_OVER_PI * alpha * math.atan(u * u) + delta


@njit(inline="always")
def rate_gain(de, xi, zeta, delta):
    """Eq. 19: dk(de) = delta - 2 xi / pi * arctan((de / zeta)^2), in (delta - xi, delta]."""
    u = de / zeta
    return delta - TWO_OVER_PI * xi * math.atan(u * u)


@njit(inline="always")
def switching(e, sigma):
    """Eq. 20: f(e) = 1 - exp(-(e / sigma)^2); 0 at e = 0, -> 1 for |e| >> sigma."""
    u = e / sigma
    return 1.0 - math.exp(-u * u)


@njit(inline="always")
def smooth_switching_gain(e, de, surface, j):
    """Eq. 21: dk = f(e) dk(e) + (1 - f(e)) dk(de) for joint j of a (6, n) surface array."""
    f = switching(e, surface[SIGMA, j])
    return (f * error_gain(e, surface[ALPHA, j], surface[BETA, j], surface[DELTA, j])
            + (1.0 - f) * rate_gain(de, surface[XI, j], surface[ZETA, j], surface[DELTA, j]))


@njit(inline="always")
def scheduled_gain(schedule, e, de, surface, j):
    """The gain of one surface under a schedule: SWITCHING (eq. 21), ERROR (eq. 18) or RATE (eq. 19)."""
    if schedule == SWITCHING:
        return smooth_switching_gain(e, de, surface, j)
    if schedule == ERROR:
        return error_gain(e, surface[ALPHA, j], surface[BETA, j], surface[DELTA, j])
    return rate_gain(de, surface[XI, j], surface[ZETA, j], surface[DELTA, j])


def surface_from_params(p, surface: int) -> np.ndarray:
    """The (6, n) array of ``gains.surface<surface>.*`` (rows alpha, beta, delta, xi, zeta, sigma)."""
    k = f"gains.surface{surface}."
    return np.array([p[k + name] for name in SURFACE_ROWS], dtype=np.float64)
