"""Adaptive RBF network, eqs 15-17, with P from the closed loop of eq. 37.

z = [e1; de1] (2n inputs), K hidden neurons (paper: 5), weights w_hat (K x n).

Because every gain in A (eq. 37) is diagonal, A is n decoupled 2x2 blocks
``[[0, 1], [-a_j, -b_j]]`` with ``a_j = dk2 (dk1 + k_bar) + eta`` and
``b_j = dk1 + dk2 + k_bar``; with diagonal Q, P is block-diagonal too and
:func:`lyapunov_2x2` solves each block in closed form.  ``z^T P B`` is then
``p12_j e1_j + p22_j de1_j`` for joint j.

Sign of the update (eq. 17, derived in eqs 39-41): w_hat' = +psi h z^T P B.
A positive unmodelled torque f makes e1 and de1 positive, so w_hat grows
and f_hat = w_hat^T h follows f; test_equations.py checks this direction.
"""

from __future__ import annotations

import math
from typing import List, Sequence, Tuple


def activations(z: Sequence[float], centers: Sequence[float], widths: Sequence[float]) -> List[float]:
    """Eq. 15: h_k = exp(-||z - c_k||^2 / b_k^2), c_k = centers[k] in every component."""
    out = []
    for c, b in zip(centers, widths):
        d2 = 0.0
        for v in z:
            d = v - c
            d2 += d * d
        out.append(math.exp(-d2 / (b * b)))
    return out


def lyapunov_2x2(a: float, b: float, q1: float, q2: float) -> Tuple[float, float, float]:
    """Solve P A + A^T P = -diag(q1, q2) for A = [[0, 1], [-a, -b]], a, b > 0.

    Returns (p11, p12, p22) of the symmetric positive-definite P.
    """
    p12 = q1 / (2.0 * a)
    p22 = (p12 + 0.5 * q2) / b
    p11 = b * p12 + a * p22
    return p11, p12, p22


def estimate(weights: Sequence[Sequence[float]], h: Sequence[float]) -> List[float]:
    """Eq. 16: f_hat = w_hat^T h (one entry per joint)."""
    n = len(weights[0])
    return [sum(weights[k][j] * h[k] for k in range(len(h))) for j in range(n)]


def weight_rate(h: Sequence[float], zpb: Sequence[float], psi: float) -> List[List[float]]:
    """Eq. 17: d w_hat / dt = psi h (z^T P B), a K x n matrix."""
    return [[psi * hk * v for v in zpb] for hk in h]
