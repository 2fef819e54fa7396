"""Adaptive RBF network, eqs 15-17, with P from the closed loop of eq. 37, compiled.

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

import numpy as np

from blfanbg_ros.core.jit import filled, njit


@njit(inline="always")
def activations_into(z, centers, widths, out):
    """Eq. 15: h_k = exp(-||z - c_k||^2 / b_k^2), c_k = centers[k] in every component."""
    for k in range(centers.shape[0]):
        c, b = centers[k], widths[k]
        d2 = 0.0
        for v in z:
            d = v - c
            d2 += d * d
        out[k] = math.exp(-d2 / (b * b))


@njit(inline="always")
def estimate_into(weights, h, out):
    """Eq. 16: f_hat = w_hat^T h (one entry per joint)."""
    for j in range(weights.shape[1]):
        acc = 0.0
        for k in range(h.shape[0]):
            acc += weights[k, j] * h[k]
        out[j] = acc


@njit(inline="always")
def weight_rate_entry(h, zpb, psi, k, j):
    """Eq. 17: (d w_hat / dt)_kj = psi h_k (z^T P B)_j."""
    return psi * h[k] * zpb[j]


@njit(inline="always")
def lyapunov_2x2(a, b, q1, q2):
    """Solve P A + A^T P = -diag(q1, q2) for A = [[0, 1], [-a, -b]], a, b > 0.

    Returns (p11, p12, p22) of the symmetric positive-definite P.
    """
    p12 = q1 / (2.0 * a)
    p22 = (p12 + 0.5 * q2) / b
    p11 = b * p12 + a * p22
    return p11, p12, p22


def activations(z, centers, widths):
    """Eq. 15's h (K,), a new array."""
    return filled(activations_into, centers.shape[0], z, centers, widths)


def estimate(weights, h):
    """Eq. 16's f_hat (n,) in N*m, a new array."""
    return filled(estimate_into, weights.shape[1], weights, h)


@njit
def weight_rate(h, zpb, psi):
    """Eq. 17 as the whole K x n matrix."""
    out = np.empty((h.shape[0], zpb.shape[0]))
    for k in range(h.shape[0]):
        for j in range(zpb.shape[0]):
            out[k, j] = weight_rate_entry(h, zpb, psi, k, j)
    return out
