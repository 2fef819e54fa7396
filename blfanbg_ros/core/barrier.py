"""Time-varying asymmetric barrier Lyapunov function, eqs 22-33 (Section 3.3), compiled.

Guards: eqs 28 and 33 blow up as |zeta| -> 1.  Where the error reaches or
passes a barrier (or the reference itself leaves the bounds, y_a <= 0 or
y_b <= 0), the denominator y^2 - e^2 is floored at ``floor * y^2``
(parameter ``blf.barrier_floor``, default 1e-6, so eta <= 1e6 / y^2) and y at
``WIDTH_FLOOR``; everything stays finite, and :func:`barrier_terms` reports
the breach so callers can log it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from blfanbg_ros.core.jit import njit

BARRIER_FLOOR = 1e-6   # 1, default relative floor on 1 - zeta^2 (blf.barrier_floor)
WIDTH_FLOOR = 1e-9     # rad, floor on y_a, y_b


@njit(inline="always")
def barrier_widths(x_d, dx_d, y_min, dy_min, y_max, dy_max):
    """Eqs 22-23 and their time derivatives: y_a = x_d - y_min, y_b = y_max - x_d."""
    return x_d - y_min, dx_d - dy_min, y_max - x_d, dy_max - dx_d


@njit(inline="always")
def transform(e1, y_a, y_b):
    """Eqs 25-27: zeta = e1 / y_b if e1 > 0 (lambda = 1), else e1 / y_a."""
    return e1 / y_b if e1 > 0.0 else e1 / y_a


@njit
def blf_value(zeta):
    """Eq. 28: V_1i = 1/2 log(1 / (1 - zeta^2)), for |zeta| < 1."""
    return 0.5 * math.log(1.0 / (1.0 - zeta * zeta))


@njit(inline="always")
def eta_coefficient(e1, y_a, y_b, floor=BARRIER_FLOOR):
    """The eq. 33 cross-term coefficient used as eta in eq. 34.

    ``(1 - lambda) / (y_a^2 - e1^2) + lambda / (y_b^2 - e1^2)``, the partial
    derivative of V_1i with respect to e1 divided by e1.
    """
    y = y_b if e1 > 0.0 else y_a
    y = max(y, WIDTH_FLOOR)
    return 1.0 / max(y * y - e1 * e1, floor * y * y)


@njit(inline="always")
def k_bar(y_a, dy_a, y_b, dy_b, a):
    """Eq. 32: k_bar_1i(t) = sqrt((dy_a / y_a)^2 + (dy_b / y_b)^2) + a."""
    ra = dy_a / max(y_a, WIDTH_FLOOR)
    rb = dy_b / max(y_b, WIDTH_FLOOR)
    return math.sqrt(ra * ra + rb * rb) + a


@njit(inline="always")
def barrier_terms(e1, x_d, dx_d, y_min, dy_min, y_max, dy_max, a, floor):
    """Eqs 22-33 for one joint: ``(y_a, y_b, zeta, eta, k_bar, breached)``.

    breached: |zeta| >= 1 or a barrier width <= 0 (the terms were floored).
    """
    y_a, dy_a, y_b, dy_b = barrier_widths(x_d, dx_d, y_min, dy_min, y_max, dy_max)
    breached = y_a <= 0.0 or y_b <= 0.0 or not (-y_a < e1 < y_b)
    zeta = transform(e1, max(y_a, WIDTH_FLOOR), max(y_b, WIDTH_FLOOR))
    return y_a, y_b, zeta, eta_coefficient(e1, y_a, y_b, floor), k_bar(y_a, dy_a, y_b, dy_b, a), breached


@dataclass(frozen=True)
class BarrierState:
    y_a: float      # rad, eq. 22
    y_b: float      # rad, eq. 23
    zeta: float     # 1, eq. 27
    eta: float      # 1/rad^2, the eq. 33/34 coefficient
    k_bar: float    # 1/s, eq. 32
    breached: bool  # |zeta| >= 1 or a barrier width <= 0


def barrier_state(e1, x_d, dx_d, y_min, dy_min, y_max, dy_max, a, floor=BARRIER_FLOOR) -> BarrierState:
    """:func:`barrier_terms` as a named record (for callers outside the kernel)."""
    return BarrierState(*barrier_terms(float(e1), float(x_d), float(dx_d), float(y_min), float(dy_min),
                                       float(y_max), float(dy_max), float(a), float(floor)))
