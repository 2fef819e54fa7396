"""Rigid-arm models: M(q), C(q, dq) and G(q) of eq. 1, compiled.

An :class:`Arm` is immutable and of one of two kinds:

* ``TWO_LINK``: the paper's 2-DOF arm, eq. 51 with Table 1's masses and
  lengths, written out term by term (point masses at the link tips, angles from
  the horizontal).
* ``CHAIN``: any serial chain of revolute joints (a URDF arm, or the planar
  point-mass chain), by the recursive algorithms of :mod:`rigid_body`
  (CRBA for M, RNEA for C dq, composite masses for G).

Every function takes the arm first and dispatches on ``arm.kind`` inside the
compiled code.  ``C`` is available as a matrix (:func:`coriolis_matrix`, the
Christoffel form, so that dM/dt - 2C is skew); the hot paths need only the
product ``C dq``, which :func:`coriolis_torque` gets from RNEA in O(n).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple, Sequence, Tuple

import numpy as np

from blfanbg_ros.core import rigid_body as rb
from blfanbg_ros.core.jit import njit

TWO_LINK, CHAIN = 0, 1
ARM_MODELS = ("two_link", "planar_chain", "urdf")

# rows of the closed form's parameter vector
M1, M2, L1, L2, GRAV = range(5)


class Arm(NamedTuple):
    kind: int                 # TWO_LINK or CHAIN
    closed_form: np.ndarray   # (5,) m1 kg, m2 kg, l1 m, l2 m, g m/s^2 (TWO_LINK)
    chain: rb.SerialChain     # the same arm as a chain (CHAIN; also built for TWO_LINK)


# ---------------------------------------------------------------- eq. 51, closed form

@njit(inline="always")
def two_link_terms_into(p, q, dq, m, c, g):
    """Eq. 51: M(q) into m, C(q, dq) into c (matrices), G(q) into g.  kg*m^2, N*m*s/rad, N*m."""
    m1, m2, l1, l2, grav = p[M1], p[M2], p[L1], p[L2], p[GRAV]
    c2 = math.cos(q[1])
    m12 = m2 * l2 * l2 + m2 * l1 * l2 * c2
    m[0, 0] = m1 * l1 * l1 + m2 * l1 * l1 + m2 * l2 * l2 + 2.0 * m2 * l1 * l2 * c2
    m[0, 1] = m12
    m[1, 0] = m12
    m[1, 1] = m2 * l2 * l2
    h = m2 * l1 * l2 * math.sin(q[1])
    c[0, 0] = -h * dq[1]
    c[0, 1] = -h * dq[0] - h * dq[1]
    c[1, 0] = h * dq[0]
    c[1, 1] = 0.0
    c1 = math.cos(q[0])
    c12 = math.cos(q[0] + q[1])
    g[0] = m1 * l1 * grav * c1 + m2 * l1 * grav * c1 + m2 * l2 * grav * c12
    g[1] = m2 * l2 * grav * c12


@njit
def two_link_potential_energy(p, q):  # J, zero at the shoulder height
    y1 = p[L1] * math.sin(q[0])
    y2 = y1 + p[L2] * math.sin(q[0] + q[1])
    return p[GRAV] * (p[M1] * y1 + p[M2] * y2)


# ---------------------------------------------------------------- any arm

@njit(inline="always")
def arm_terms_into(arm, q, dq, m, c, cdq, g, work):
    """M(q), C(q, dq) dq and G(q) of eq. 1 into m, cdq, g (and, for the closed form, C itself into c).

    ``work`` is the chain's (n, rigid_body.NW) scratch; nothing is allocated.
    """
    n = q.shape[0]
    if arm.kind == TWO_LINK:
        two_link_terms_into(arm.closed_form, q, dq, m, c, g)
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += c[i, j] * dq[j]
            cdq[i] = acc
    else:
        rb.dynamics_terms_into(arm.chain, q, dq, work, m, cdq, g)


@njit
def arm_terms(arm, q, dq):
    """(M(q), C(q, dq) dq, G(q)) of eq. 1, freshly allocated (kg*m^2, N*m, N*m)."""
    n = q.shape[0]
    m, c, cdq, g, w = np.empty((n, n)), np.empty((n, n)), np.empty(n), np.empty(n), np.empty((n, rb.NW))
    arm_terms_into(arm, q, dq, m, c, cdq, g, w)
    return m, cdq, g


@njit
def mass_matrix(arm, q):
    """M(q) of eq. 1 (kg*m^2)."""
    return arm_terms(arm, q, np.zeros(q.shape[0]))[0]


@njit
def coriolis_matrix(arm, q, dq):
    """C(q, dq) of eq. 1 as a matrix (N*m*s/rad); the Christoffel form, so dM/dt - 2C is skew."""
    if arm.kind == TWO_LINK:
        n = q.shape[0]
        m, c, g = np.empty((n, n)), np.empty((n, n)), np.empty(n)
        two_link_terms_into(arm.closed_form, q, dq, m, c, g)
        return c
    return rb.coriolis_matrix(arm.chain, q, dq)


@njit
def gravity(arm, q):
    """G(q) of eq. 1 (N*m)."""
    return arm_terms(arm, q, np.zeros(q.shape[0]))[2]


@njit
def coriolis_torque(arm, q, dq):
    """C(q, dq) dq (N*m): the closed form's matrix times dq, or RNEA without gravity for a chain."""
    return arm_terms(arm, q, dq)[1]


@njit
def potential_energy(arm, q):
    """U(q) (J), with G = dU/dq."""
    if arm.kind == TWO_LINK:
        return two_link_potential_energy(arm.closed_form, q)
    return rb.potential_energy(arm.chain, q)


# ---------------------------------------------------------------- construction

def two_link_arm(masses: Sequence[float], lengths: Sequence[float], gravity_: float) -> Arm:
    """The paper's arm (eq. 51); its chain twin is built from the same numbers (``paper_2dof.urdf``)."""
    if len(masses) != 2 or len(lengths) != 2:
        raise ValueError("arm.link_masses: the two_link arm needs exactly 2 masses and 2 lengths")
    p = np.array([masses[0], masses[1], lengths[0], lengths[1], gravity_], dtype=np.float64)
    p.setflags(write=False)
    return Arm(TWO_LINK, p, planar_chain(masses, lengths, gravity_))


def planar_chain(masses: Sequence[float], lengths: Sequence[float], gravity_: float) -> rb.SerialChain:
    """n-link planar arm, point mass m_k at the tip of link k, joint angles relative, from the horizontal.

    Joint k turns about the base's -y axis, links lie along x, gravity is -z:
    a positive angle raises the link, as in eq. 51.  Built once per set of numbers (a SerialChain is read-only):
    a sweep's points share their arm, and building it was a quarter of validating a point.
    """
    m, l, g = tuple(float(x) for x in masses), tuple(float(x) for x in lengths), float(gravity_)
    return _planar_chain(repr((m, l, g)), m, l, g)   # repr: -0.0 is not 0.0 here


@lru_cache(maxsize=256)
def _planar_chain(key: str, masses: Tuple[float, ...], lengths: Tuple[float, ...], gravity_: float) -> rb.SerialChain:
    n = len(masses)
    if n == 0 or len(lengths) != n:
        raise ValueError("arm.link_lengths: one length per link mass, rule: size_of arm.link_masses")
    eye = np.eye(3)
    origin_R = np.stack([eye] * n)
    origin_p = np.zeros((n, 3))
    for k in range(1, n):
        origin_p[k, 0] = lengths[k - 1]
    axis = np.tile([0.0, -1.0, 0.0], (n, 1))
    com = np.zeros((n, 3))
    com[:, 0] = lengths
    return rb.serial_chain(origin_R=origin_R, origin_p=origin_p, axis=axis, mass=np.asarray(masses, float),
                           com=com, inertia=np.zeros((n, 3, 3)), gravity=np.array([0.0, 0.0, -gravity_]),
                           tip_R=eye, tip_p=np.array([lengths[-1], 0.0, 0.0]))


def chain_arm(chain: rb.SerialChain) -> Arm:
    # the closed form's slot, unused by a chain, read-only like the paper arm's: the two arms are then one numba
    # type, so one compile of each kernel serves both (a writable slot made every kernel compile twice)
    unused = np.zeros(5)
    unused.setflags(write=False)
    return Arm(CHAIN, unused, chain)


def arm_from_params(p) -> Arm:
    """The arm of a validated parameter block (either node): ``arm.model`` two_link | planar_chain | urdf."""
    model = p["arm.model"]
    if model == "two_link":
        return two_link_arm(p["arm.link_masses"], p["arm.link_lengths"], p["arm.gravity"])
    if model == "planar_chain":
        return chain_arm(planar_chain(p["arm.link_masses"], p["arm.link_lengths"], p["arm.gravity"]))
    if model == "urdf":
        from blfanbg_ros.core.urdf import load_chain
        chain, names = load_chain(p["arm.urdf"], p["arm.base_link"] or None, p["arm.tip_link"] or None,
                                  p["arm.gravity"])
        if list(names) != list(p["joints"]):
            raise ValueError(f"joints: {list(p['joints'])}, rule: must be the URDF chain's revolute joints in order "
                             f"from arm.base_link to arm.tip_link, {list(names)}")
        return chain_arm(chain)
    raise ValueError(f"arm.model: {model!r}, rule: one of {', '.join(ARM_MODELS)}")
