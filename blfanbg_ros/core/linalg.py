"""Small dense solves for the kernel (no LAPACK call, so numba needs no SciPy)."""

from __future__ import annotations

import numpy as np

from blfanbg_ros.core.jit import njit


@njit(inline="always")
def solve_into(a, b, aug, x):
    """Solve a x = b for a small non-singular a: Cramer's rule for n = 2, else Gauss with partial pivoting.

    ``a`` is M_bar, which is diagonally row-scaled SPD (not symmetric when the
    gear ratios differ), so no Cholesky.  ``aug`` is (n, n + 1) scratch.
    """
    n = b.shape[0]
    if n == 2:
        det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
        x0 = (a[1, 1] * b[0] - a[0, 1] * b[1]) / det
        x1 = (a[0, 0] * b[1] - a[1, 0] * b[0]) / det
        x[0] = x0
        x[1] = x1
        return
    m = aug
    for r in range(n):
        for c in range(n):
            m[r, c] = a[r, c]
        m[r, n] = b[r]
    for col in range(n):
        piv = col
        for r in range(col + 1, n):
            if abs(m[r, col]) > abs(m[piv, col]):
                piv = r
        if piv != col:
            for c in range(n + 1):
                tmp = m[col, c]
                m[col, c] = m[piv, c]
                m[piv, c] = tmp
        inv = 1.0 / m[col, col]
        for r in range(col + 1, n):
            f = m[r, col] * inv
            if f != 0.0:
                for c in range(col, n + 1):
                    m[r, c] -= f * m[col, c]
    for r in range(n - 1, -1, -1):
        acc = m[r, n]
        for c in range(r + 1, n):
            acc -= m[r, c] * x[c]
        x[r] = acc / m[r, r]


@njit
def solve(a, b):
    """:func:`solve_into` with its own output and scratch."""
    n = b.shape[0]
    x = np.empty(n)
    solve_into(a, b, np.empty((n, n + 1)), x)
    return x
