"""Rigid-arm models: M(q), C(q, dq) and G(q) of eq. 1 (no ROS, no numpy).

Each model is immutable and works on plain Python floats and lists, because a
2-DOF step must take microseconds (numpy's per-call overhead on 2x2 arrays is
ten times the arithmetic).  ``C`` is returned as a matrix, so ``C @ alpha``
works for any alpha, not only dq.

* :class:`TwoLinkArm` is the paper's eq. 51, written out term by term.
* :class:`PlanarChain` is any n-link planar arm with point masses at the link
  tips, the same mechanics generalised; for n = 2 it equals eq. 51.
"""

from __future__ import annotations

import math
from typing import List, Sequence

Matrix = List[List[float]]
Vector = List[float]


class TwoLinkArm:
    """The paper's 2-DOF arm, eq. 51 with Table 1's masses and lengths."""

    __slots__ = ("n", "m1", "m2", "l1", "l2", "g")

    def __init__(self, masses: Sequence[float], lengths: Sequence[float], gravity: float) -> None:
        if len(masses) != 2 or len(lengths) != 2:
            raise ValueError("TwoLinkArm needs exactly 2 masses and 2 lengths")
        object.__setattr__(self, "n", 2)
        object.__setattr__(self, "m1", float(masses[0]))  # kg
        object.__setattr__(self, "m2", float(masses[1]))  # kg
        object.__setattr__(self, "l1", float(lengths[0]))  # m
        object.__setattr__(self, "l2", float(lengths[1]))  # m
        object.__setattr__(self, "g", float(gravity))  # m/s^2

    def __setattr__(self, name, value):
        raise AttributeError("arm models are immutable")

    def mass_matrix(self, q: Sequence[float]) -> Matrix:  # kg*m^2
        m1, m2, l1, l2 = self.m1, self.m2, self.l1, self.l2
        c2 = math.cos(q[1])
        m12 = m2 * l2 * l2 + m2 * l1 * l2 * c2
        return [[m1 * l1 * l1 + m2 * l1 * l1 + m2 * l2 * l2 + 2.0 * m2 * l1 * l2 * c2, m12],
                [m12, m2 * l2 * l2]]

    def coriolis_matrix(self, q: Sequence[float], dq: Sequence[float]) -> Matrix:  # N*m*s/rad
        h = self.m2 * self.l1 * self.l2 * math.sin(q[1])
        return [[-h * dq[1], -h * dq[0] - h * dq[1]],
                [h * dq[0], 0.0]]

    def gravity(self, q: Sequence[float]) -> Vector:  # N*m
        m1, m2, l1, l2, g = self.m1, self.m2, self.l1, self.l2, self.g
        c1 = math.cos(q[0])
        c12 = math.cos(q[0] + q[1])
        return [m1 * l1 * g * c1 + m2 * l1 * g * c1 + m2 * l2 * g * c12, m2 * l2 * g * c12]

    def potential_energy(self, q: Sequence[float]) -> float:  # J, zero at the shoulder height
        y1 = self.l1 * math.sin(q[0])
        y2 = y1 + self.l2 * math.sin(q[0] + q[1])
        return self.g * (self.m1 * y1 + self.m2 * y2)


class PlanarChain:
    """n-link planar arm, point mass m_k at the tip of link k, joint angles relative.

    With phi_a = q_1 + ... + q_a the absolute angle of link a and
    Mtail_k = m_k + ... + m_n the mass carried by joint k:

    * M_ij = sum_{a>=i, b>=j} l_a l_b cos(phi_a - phi_b) Mtail_max(a,b)
    * C_ij = sum_k Gamma_ijk dq_k, Christoffel symbols of M
    * G_j  = g sum_{a>=j} l_a cos(phi_a) Mtail_a
    """

    __slots__ = ("n", "masses", "lengths", "g", "_tail")

    def __init__(self, masses: Sequence[float], lengths: Sequence[float], gravity: float) -> None:
        if len(masses) != len(lengths) or not masses:
            raise ValueError("PlanarChain needs one mass per link length")
        n = len(masses)
        tail = [0.0] * n
        acc = 0.0
        for k in range(n - 1, -1, -1):
            acc += float(masses[k])
            tail[k] = acc
        object.__setattr__(self, "n", n)
        object.__setattr__(self, "masses", tuple(float(m) for m in masses))  # kg
        object.__setattr__(self, "lengths", tuple(float(v) for v in lengths))  # m
        object.__setattr__(self, "g", float(gravity))  # m/s^2
        object.__setattr__(self, "_tail", tuple(tail))  # kg

    def __setattr__(self, name, value):
        raise AttributeError("arm models are immutable")

    def _angles(self, q: Sequence[float]) -> Vector:
        phi, acc = [], 0.0
        for v in q:
            acc += v
            phi.append(acc)
        return phi

    def mass_matrix(self, q: Sequence[float]) -> Matrix:
        n, l, tail = self.n, self.lengths, self._tail
        phi = self._angles(q)
        # w[a][b] = l_a l_b cos(phi_a - phi_b) Mtail_max(a,b); M_ij sums w over a>=i, b>=j.
        w = [[l[a] * l[b] * math.cos(phi[a] - phi[b]) * tail[max(a, b)] for b in range(n)] for a in range(n)]
        # suffix sums in both indices
        s = [[0.0] * (n + 1) for _ in range(n + 1)]
        for a in range(n - 1, -1, -1):
            for b in range(n - 1, -1, -1):
                s[a][b] = w[a][b] + s[a + 1][b] + s[a][b + 1] - s[a + 1][b + 1]
        return [[s[i][j] for j in range(n)] for i in range(n)]

    def mass_matrix_derivatives(self, q: Sequence[float]) -> List[Matrix]:
        """dM[k][i][j] = dM_ij / dq_k.

        d cos(phi_a - phi_b)/dq_k = -sin(phi_a - phi_b) ([k<=a] - [k<=b]), so with
        Q_ab = -l_a l_b sin(phi_a - phi_b) Mtail_max(a,b) and its suffix sums
        S(i, j) = sum_{a>=i, b>=j} Q_ab (one table for every k):
        dM_ij/dq_k = S(max(i,k), j) - S(i, max(j,k)).  O(n^2) sines and sums, O(n^3) lookups.
        """
        n, l, tail = self.n, self.lengths, self._tail
        phi = self._angles(q)
        s = [[0.0] * (n + 1) for _ in range(n + 1)]
        for a in range(n - 1, -1, -1):
            for b in range(n - 1, -1, -1):
                qab = -l[a] * l[b] * math.sin(phi[a] - phi[b]) * tail[max(a, b)]
                s[a][b] = qab + s[a + 1][b] + s[a][b + 1] - s[a + 1][b + 1]
        return [[[s[max(i, k)][j] - s[i][max(j, k)] for j in range(n)] for i in range(n)] for k in range(n)]

    def coriolis_matrix(self, q: Sequence[float], dq: Sequence[float]) -> Matrix:
        n = self.n
        dm = self.mass_matrix_derivatives(q)
        return [[sum(0.5 * (dm[k][i][j] + dm[j][i][k] - dm[i][j][k]) * dq[k] for k in range(n))
                 for j in range(n)] for i in range(n)]

    def gravity(self, q: Sequence[float]) -> Vector:
        n, l, tail, g = self.n, self.lengths, self._tail, self.g
        phi = self._angles(q)
        out, acc = [0.0] * n, 0.0
        for j in range(n - 1, -1, -1):
            acc += l[j] * math.cos(phi[j]) * tail[j]
            out[j] = g * acc
        return out

    def potential_energy(self, q: Sequence[float]) -> float:
        phi = self._angles(q)
        y, energy = 0.0, 0.0
        for k in range(self.n):
            y += self.lengths[k] * math.sin(phi[k])
            energy += self.masses[k] * self.g * y
        return energy


def make_arm(model: str, masses: Sequence[float], lengths: Sequence[float], gravity: float):
    if model == "two_link":
        return TwoLinkArm(masses, lengths, gravity)
    if model == "planar_chain":
        return PlanarChain(masses, lengths, gravity)
    raise ValueError(f"arm.model: unknown model {model!r}")


# ----------------------------------------------------------------- small dense algebra

def mat_vec(a: Matrix, x: Sequence[float]) -> Vector:
    return [sum(row[j] * x[j] for j in range(len(x))) for row in a]


def solve(a: Matrix, b: Sequence[float]) -> Vector:
    """Solve a x = b for a small symmetric positive-definite a (Cholesky-free Gauss)."""
    n = len(b)
    if n == 2:
        (a00, a01), (a10, a11) = a
        det = a00 * a11 - a01 * a10
        return [(a11 * b[0] - a01 * b[1]) / det, (a00 * b[1] - a10 * b[0]) / det]
    m = [list(row) + [b[i]] for i, row in enumerate(a)]
    for col in range(n):
        piv = max(range(col, n), key=lambda r: abs(m[r][col]))
        m[col], m[piv] = m[piv], m[col]
        inv = 1.0 / m[col][col]
        for r in range(col + 1, n):
            f = m[r][col] * inv
            if f:
                row_r, row_c = m[r], m[col]
                for c in range(col, n + 1):
                    row_r[c] -= f * row_c[c]
    x = [0.0] * n
    for r in range(n - 1, -1, -1):
        acc = m[r][n]
        for c in range(r + 1, n):
            acc -= m[r][c] * x[c]
        x[r] = acc / m[r][r]
    return x
