"""Compiled rigid-body dynamics for serial chains of revolute joints.

Self-contained: imports numpy, numba, math and the standard library only.

Model
-----
:class:`SerialChain` is an immutable NamedTuple of float64 C-contiguous
(read-only, when built by :func:`serial_chain`) arrays, so the whole model is a
single argument to the ``@njit`` functions below.

Joint ``i`` rotates body ``i`` about ``axis[i]`` (a unit vector in joint ``i``'s
frame).  The pose of joint ``i``'s frame in its parent frame (joint ``i-1``'s
frame, the base frame for ``i = 0``) is ``(origin_R[i] @ Rot(axis[i], q[i]),
origin_p[i])`` -- the URDF convention.

Conventions of the equations of motion::

    M(q) ddq + C(q, dq) dq + G(q) = tau
    bias_torque(q, dq) = C(q, dq) dq + G(q)

Algorithms: all spatial quantities are expressed in the base frame, about the
base origin (Featherstone's "ground coordinates" form).  This makes the
backward recursions plain sums (no per-body 6x6 transforms):

* forward pass: world rotation/position of each joint (3x3 products), world
  joint twist S_i = (s_i, p_i x s_i), world spatial inertia of each body;
* RNEA: v_i = v_{i-1} + S_i dq_i, a_i = a_{i-1} + (v_i x S_i) dq_i + S_i ddq_i,
  f_i = I_i a_i + v_i x* I_i v_i, tau_i = S_i . sum_{b>=i} f_b;
* CRBA: composite inertia I^c_i = sum_{b>=i} I_b, M_ij = S_j . (I^c_i S_i);
* G(q) from the composite inertias alone (a_0 = -g).

Spatial inertia about the base origin is stored as (m, h = m c, Io) with Io
the rotational inertia about the origin (6 unique entries xx yy zz xy xz yz).
Momentum of motion (w, v): n = Io w + h x v, f = m v - h x w.

Per call, the public functions allocate one (n, NW) workspace plus their
outputs; the ``*_into`` functions allocate nothing (for numba-compiled loops).

All functions also run as plain Python with ``NUMBA_DISABLE_JIT=1``.
"""

import math
import typing

import numpy as np
from blfanbg_ros.core.jit import njit, njit_noalloc

__all__ = [
    "SerialChain",
    "serial_chain",
    "NW",
    "workspace",
    "mass_matrix",
    "rnea",
    "gravity_torque",
    "bias_torque",
    "mass_matrix_and_bias",
    "dynamics_terms_into",
    "coriolis_matrix",
    "forward_dynamics",
    "forward_dynamics_into",
    "mass_matrix_and_bias_into",
    "cholesky_solve_into",
    "potential_energy",
    "kinetic_energy",
    "link_poses",
    "two_link_urdf",
]


class SerialChain(typing.NamedTuple):
    """Immutable model of an n-joint serial chain of revolute joints.

    All fields are float64 C-contiguous numpy arrays.  Build it with
    :func:`serial_chain` (validates, copies, makes arrays read-only).
    """

    origin_R: np.ndarray  # (n,3,3) [-]      rotation of joint i's frame in its parent frame at q=0
    origin_p: np.ndarray  # (n,3)   m        translation of joint i's frame in its parent frame
    axis: np.ndarray  # (n,3)     [-]        unit joint axis, in joint i's frame
    mass: np.ndarray  # (n,)      kg         mass of body i (link of joint i + all fixed to it)
    com: np.ndarray  # (n,3)      m          centre of mass of body i, in joint i's frame
    inertia: np.ndarray  # (n,3,3) kg·m²     rotational inertia of body i about its COM, joint i's frame
    gravity: np.ndarray  # (3,)    m/s²      gravity acceleration in the base frame, e.g. [0, 0, -9.81]
    tip_R: np.ndarray  # (3,3)     [-]       rotation of the tip link in the last joint's frame
    tip_p: np.ndarray  # (3,)      m         position of the tip link in the last joint's frame


def _f64(name, x, shape):
    try:
        a = np.array(x, dtype=np.float64, order="C", copy=True)
    except (TypeError, ValueError) as e:
        raise ValueError(f"serial_chain: {name} is not a float array ({e})".replace("\n", " ")) from None
    if a.shape != shape:
        raise ValueError(f"serial_chain: {name} has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"serial_chain: {name} contains non-finite values")
    return a


def serial_chain(origin_R, origin_p, axis, mass, com, inertia, gravity=(0.0, 0.0, -9.81),
                 tip_R=None, tip_p=None, rot_tol=1e-9):
    """Validated :class:`SerialChain`.

    Copies every input to a float64 C-contiguous array, normalises the axes,
    symmetrises the inertias, checks rotations (orthonormal, det +1 within
    ``rot_tol``), masses >= 0, and marks all arrays read-only.  Raises a
    one-line ValueError on bad input.
    """
    oR = np.asarray(origin_R, dtype=np.float64)
    if oR.ndim != 3 or oR.shape[1:] != (3, 3) or oR.shape[0] < 1:
        raise ValueError(f"serial_chain: origin_R has shape {oR.shape}, expected (n,3,3) with n >= 1")
    n = oR.shape[0]
    oR = _f64("origin_R", oR, (n, 3, 3))
    op = _f64("origin_p", origin_p, (n, 3))
    ax = _f64("axis", axis, (n, 3))
    m = _f64("mass", mass, (n,))
    c = _f64("com", com, (n, 3))
    inr = _f64("inertia", inertia, (n, 3, 3))
    g = _f64("gravity", gravity, (3,))
    tR = _f64("tip_R", np.eye(3) if tip_R is None else tip_R, (3, 3))
    tp = _f64("tip_p", np.zeros(3) if tip_p is None else tip_p, (3,))

    nrm = np.linalg.norm(ax, axis=1)
    if np.any(nrm < 1e-12):
        raise ValueError(f"serial_chain: axis of joint {int(np.argmin(nrm))} is zero")
    ax = np.ascontiguousarray(ax / nrm[:, None])
    for name, Rs in (("origin_R", oR), ("tip_R", tR[None])):
        for k in range(Rs.shape[0]):
            Rk = Rs[k]
            if (np.max(np.abs(Rk @ Rk.T - np.eye(3))) > rot_tol) or (np.linalg.det(Rk) < 0.0):
                raise ValueError(f"serial_chain: {name}[{k}] is not a rotation matrix")
    if np.any(m < 0.0):
        raise ValueError(f"serial_chain: mass of body {int(np.argmin(m))} is negative")
    if np.max(np.abs(inr - inr.transpose(0, 2, 1)), initial=0.0) > 1e-9 * max(1.0, np.max(np.abs(inr))):
        raise ValueError("serial_chain: inertia is not symmetric")
    inr = np.ascontiguousarray(0.5 * (inr + inr.transpose(0, 2, 1)))

    arrs = [oR, op, ax, m, c, inr, g, tR, tp]
    for a in arrs:
        a.setflags(write=False)
    return SerialChain(*arrs)


# ---------------------------------------------------------------------------
# Workspace layout: one row of NW float64 per body.
_R = 0  # 9: world rotation of joint frame i (row-major)
_P = 9  # 3: world position of joint frame i, m
_S = 12  # 3: world joint axis s_i
_U = 15  # 3: p_i x s_i (linear part of the joint twist about the base origin), m
_M = 18  # 1: mass (body, then composite after _composite), kg
_H = 19  # 3: first moment m c about the base origin, kg·m
_I = 22  # 6: rotational inertia about base origin xx yy zz xy xz yz, kg·m²
_F = 28  # 6: spatial force (n, f) of body i, then sum over b >= i
NW = 34


def workspace(n):
    """Scratch array for the ``*_into`` functions."""
    return np.empty((n, NW), dtype=np.float64)


@njit(inline="always")
def _row3(W, i, col):
    """The 3-vector in columns col .. col + 2 of row i of a 2-D array W, as three scalars."""
    return W[i, col], W[i, col + 1], W[i, col + 2]


@njit_noalloc
def _imul(W, i, wx, wy, wz, vx, vy, vz):
    """Spatial inertia in row i of W times motion (w, v) -> momentum (n, f)."""
    m = W[i, _M]
    hx, hy, hz = _row3(W, i, _H)
    ixx, iyy, izz = _row3(W, i, _I)
    ixy = W[i, _I + 3]
    ixz = W[i, _I + 4]
    iyz = W[i, _I + 5]
    nx = ixx * wx + ixy * wy + ixz * wz + (hy * vz - hz * vy)
    ny = ixy * wx + iyy * wy + iyz * wz + (hz * vx - hx * vz)
    nz = ixz * wx + iyz * wy + izz * wz + (hx * vy - hy * vx)
    fx = m * vx - (hy * wz - hz * wy)
    fy = m * vy - (hz * wx - hx * wz)
    fz = m * vz - (hx * wy - hy * wx)
    return nx, ny, nz, fx, fy, fz


@njit_noalloc
def _forward_kinematics(model, q, W):
    """Fill rows of W with world pose, twist and world spatial inertia of each body."""
    n = q.shape[0]
    oR = model.origin_R
    op = model.origin_p
    ax = model.axis
    cm = model.com
    Ic = model.inertia
    ms = model.mass
    for i in range(n):
        c = math.cos(q[i])
        s = math.sin(q[i])
        v = 1.0 - c
        a0 = ax[i, 0]
        a1 = ax[i, 1]
        a2 = ax[i, 2]
        # Rodrigues' rotation about the joint axis
        k00 = c + v * a0 * a0
        k01 = v * a0 * a1 - s * a2
        k02 = v * a0 * a2 + s * a1
        k10 = v * a0 * a1 + s * a2
        k11 = c + v * a1 * a1
        k12 = v * a1 * a2 - s * a0
        k20 = v * a0 * a2 - s * a1
        k21 = v * a1 * a2 + s * a0
        k22 = c + v * a2 * a2
        for r in range(3):
            if i == 0:
                A0 = oR[i, r, 0]
                A1 = oR[i, r, 1]
                A2 = oR[i, r, 2]
                pr = op[i, r]
            else:
                p0 = W[i - 1, _R + 3 * r]
                p1 = W[i - 1, _R + 3 * r + 1]
                p2 = W[i - 1, _R + 3 * r + 2]
                A0 = p0 * oR[i, 0, 0] + p1 * oR[i, 1, 0] + p2 * oR[i, 2, 0]
                A1 = p0 * oR[i, 0, 1] + p1 * oR[i, 1, 1] + p2 * oR[i, 2, 1]
                A2 = p0 * oR[i, 0, 2] + p1 * oR[i, 1, 2] + p2 * oR[i, 2, 2]
                pr = W[i - 1, _P + r] + p0 * op[i, 0] + p1 * op[i, 1] + p2 * op[i, 2]
            W[i, _R + 3 * r] = A0 * k00 + A1 * k10 + A2 * k20
            W[i, _R + 3 * r + 1] = A0 * k01 + A1 * k11 + A2 * k21
            W[i, _R + 3 * r + 2] = A0 * k02 + A1 * k12 + A2 * k22
            W[i, _S + r] = A0 * a0 + A1 * a1 + A2 * a2
            W[i, _P + r] = pr
        px, py, pz = _row3(W, i, _P)
        sx, sy, sz = _row3(W, i, _S)
        W[i, _U] = py * sz - pz * sy
        W[i, _U + 1] = pz * sx - px * sz
        W[i, _U + 2] = px * sy - py * sx
        # world spatial inertia of body i about the base origin
        m = ms[i]
        c0 = cm[i, 0]
        c1 = cm[i, 1]
        c2 = cm[i, 2]
        # T = R @ Ic (rows), then Icw = T @ R^T (6 unique entries)
        R00, R01, R02 = _row3(W, i, _R)
        R10 = W[i, _R + 3]
        R11 = W[i, _R + 4]
        R12 = W[i, _R + 5]
        R20 = W[i, _R + 6]
        R21 = W[i, _R + 7]
        R22 = W[i, _R + 8]
        cx = px + R00 * c0 + R01 * c1 + R02 * c2
        cy = py + R10 * c0 + R11 * c1 + R12 * c2
        cz = pz + R20 * c0 + R21 * c1 + R22 * c2
        J00 = Ic[i, 0, 0]
        J01 = Ic[i, 0, 1]
        J02 = Ic[i, 0, 2]
        J11 = Ic[i, 1, 1]
        J12 = Ic[i, 1, 2]
        J22 = Ic[i, 2, 2]
        T00 = R00 * J00 + R01 * J01 + R02 * J02
        T01 = R00 * J01 + R01 * J11 + R02 * J12
        T02 = R00 * J02 + R01 * J12 + R02 * J22
        T10 = R10 * J00 + R11 * J01 + R12 * J02
        T11 = R10 * J01 + R11 * J11 + R12 * J12
        T12 = R10 * J02 + R11 * J12 + R12 * J22
        T20 = R20 * J00 + R21 * J01 + R22 * J02
        T21 = R20 * J01 + R21 * J11 + R22 * J12
        T22 = R20 * J02 + R21 * J12 + R22 * J22
        cc = cx * cx + cy * cy + cz * cz
        W[i, _M] = m
        W[i, _H] = m * cx
        W[i, _H + 1] = m * cy
        W[i, _H + 2] = m * cz
        W[i, _I] = T00 * R00 + T01 * R01 + T02 * R02 + m * (cc - cx * cx)
        W[i, _I + 1] = T10 * R10 + T11 * R11 + T12 * R12 + m * (cc - cy * cy)
        W[i, _I + 2] = T20 * R20 + T21 * R21 + T22 * R22 + m * (cc - cz * cz)
        W[i, _I + 3] = T00 * R10 + T01 * R11 + T02 * R12 - m * cx * cy
        W[i, _I + 4] = T00 * R20 + T01 * R21 + T02 * R22 - m * cx * cz
        W[i, _I + 5] = T10 * R20 + T11 * R21 + T12 * R22 - m * cy * cz


@njit(inline="always")
def _cross_motion(wx, wy, wz, vx, vy, vz, sx, sy, sz, ux, uy, uz):
    """(w, v) x (s, u) = (w x s, w x u + v x s): the spatial cross product of two motions."""
    return (wy * sz - wz * sy, wz * sx - wx * sz, wx * sy - wy * sx,
            wy * uz - wz * uy + vy * sz - vz * sy, wz * ux - wx * uz + vz * sx - vx * sz,
            wx * uy - wy * ux + vx * sy - vy * sx)


@njit(inline="always")
def _cross_force(wx, wy, wz, vx, vy, vz, nx, ny, nz, fx, fy, fz):
    """(w, v) x* (n, f) = (w x n + v x f, w x f): a motion's spatial cross product with a force."""
    return ((wy * nz - wz * ny) + (vy * fz - vz * fy), (wz * nx - wx * nz) + (vz * fx - vx * fz),
            (wx * ny - wy * nx) + (vx * fy - vy * fx), wy * fz - wz * fy, wz * fx - wx * fz, wx * fy - wy * fx)


@njit(inline="always")
def _axis_rate(W, i, wx, wy, wz, vx, vy, vz):
    """v x S_i: the rate of joint i's axis S_i = (s, u) (row i of W) carried by the body velocity v = (w, v);
    times dq_i it is the velocity-product acceleration."""
    return _cross_motion(wx, wy, wz, vx, vy, vz, W[i, _S], W[i, _S + 1], W[i, _S + 2],
                         W[i, _U], W[i, _U + 1], W[i, _U + 2])


@njit(inline="always")
def _add_joint_velocity(W, i, d, wx, wy, wz, vx, vy, vz):
    """v + S_i dq_i: the velocity of body i from its parent's (w, v) and joint i's rate d (rad/s)."""
    return (wx + W[i, _S] * d, wy + W[i, _S + 1] * d, wz + W[i, _S + 2] * d,
            vx + W[i, _U] * d, vy + W[i, _U + 1] * d, vz + W[i, _U + 2] * d)


@njit_noalloc
def _rnea_pass(model, dq, ddq, use_ddq, gscale, W, tau):
    """RNEA on body inertias in W (call before _composite). Writes tau."""
    n = W.shape[0]
    g = model.gravity
    wx = wy = wz = vx = vy = vz = 0.0  # the base is at rest (rad/s, m/s)
    aw0 = 0.0
    aw1 = 0.0
    aw2 = 0.0
    av0 = -gscale * g[0]
    av1 = -gscale * g[1]
    av2 = -gscale * g[2]
    for i in range(n):
        d = dq[i]
        # velocity-product acceleration (v_{i-1} x S_i) dq_i  (= v_i x S_i dq_i)
        c0, c1, c2, c3, c4, c5 = _axis_rate(W, i, wx, wy, wz, vx, vy, vz)
        aw0 += c0 * d
        aw1 += c1 * d
        aw2 += c2 * d
        av0 += c3 * d
        av1 += c4 * d
        av2 += c5 * d
        if use_ddq:
            dd = ddq[i]
            aw0 += W[i, _S] * dd
            aw1 += W[i, _S + 1] * dd
            aw2 += W[i, _S + 2] * dd
            av0 += W[i, _U] * dd
            av1 += W[i, _U + 1] * dd
            av2 += W[i, _U + 2] * dd
        wx, wy, wz, vx, vy, vz = _add_joint_velocity(W, i, d, wx, wy, wz, vx, vy, vz)
        n0, n1, n2, f0, f1, f2 = _imul(W, i, aw0, aw1, aw2, av0, av1, av2)
        hn0, hn1, hn2, hf0, hf1, hf2 = _imul(W, i, wx, wy, wz, vx, vy, vz)
        # + v x* h = (w x hn + v x hf, w x hf)
        W[i, _F] = n0 + (wy * hn2 - wz * hn1) + (vy * hf2 - vz * hf1)
        W[i, _F + 1] = n1 + (wz * hn0 - wx * hn2) + (vz * hf0 - vx * hf2)
        W[i, _F + 2] = n2 + (wx * hn1 - wy * hn0) + (vx * hf1 - vy * hf0)
        W[i, _F + 3] = f0 + (wy * hf2 - wz * hf1)
        W[i, _F + 4] = f1 + (wz * hf0 - wx * hf2)
        W[i, _F + 5] = f2 + (wx * hf1 - wy * hf0)
    for i in range(n - 1, -1, -1):
        if i < n - 1:
            for k in range(6):
                W[i, _F + k] += W[i + 1, _F + k]
        tau[i] = (W[i, _S] * W[i, _F] + W[i, _S + 1] * W[i, _F + 1] + W[i, _S + 2] * W[i, _F + 2]
                  + W[i, _U] * W[i, _F + 3] + W[i, _U + 1] * W[i, _F + 4] + W[i, _U + 2] * W[i, _F + 5])


@njit_noalloc
def _composite(W):
    """Turn body inertias into composite inertias (sum over b >= i), in place."""
    n = W.shape[0]
    for i in range(n - 2, -1, -1):
        for k in range(_M, _M + 10):
            W[i, k] += W[i + 1, k]


@njit_noalloc
def _crba_fill(W, M):
    """Joint-space inertia matrix from composite inertias in W."""
    n = W.shape[0]
    for i in range(n):
        sx, sy, sz = _row3(W, i, _S)
        n0, n1, n2, f0, f1, f2 = _imul(W, i, sx, sy, sz, W[i, _U], W[i, _U + 1], W[i, _U + 2])
        for j in range(i + 1):
            val = (W[j, _S] * n0 + W[j, _S + 1] * n1 + W[j, _S + 2] * n2
                   + W[j, _U] * f0 + W[j, _U + 1] * f1 + W[j, _U + 2] * f2)
            M[i, j] = val
            M[j, i] = val


@njit_noalloc
def _gravity_fill(model, W, tau):
    """G(q) from composite inertias in W: G_i = S_i . (I^c_i (0, -g))."""
    n = W.shape[0]
    g = model.gravity
    a0 = -g[0]
    a1 = -g[1]
    a2 = -g[2]
    for i in range(n):
        m = W[i, _M]
        hx, hy, hz = _row3(W, i, _H)
        # n = h x a, f = m a
        nx = hy * a2 - hz * a1
        ny = hz * a0 - hx * a2
        nz = hx * a1 - hy * a0
        tau[i] = (W[i, _S] * nx + W[i, _S + 1] * ny + W[i, _S + 2] * nz
                  + m * (W[i, _U] * a0 + W[i, _U + 1] * a1 + W[i, _U + 2] * a2))


@njit_noalloc
def cholesky_solve_into(M, b, out):
    """Solve M x = b for symmetric positive definite M; M is overwritten by its
    Cholesky factor (lower triangle). Raises ValueError if M is not SPD."""
    n = M.shape[0]
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d -= M[j, k] * M[j, k]
        if not d > 0.0:
            raise ValueError("cholesky_solve_into: matrix is not positive definite")
        d = math.sqrt(d)
        M[j, j] = d
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= M[i, k] * M[j, k]
            M[i, j] = s / d
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= M[i, k] * out[k]
        out[i] = s / M[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= M[k, i] * out[k]
        out[i] = s / M[i, i]


@njit
def _check(model, x):
    if x.shape[0] != model.mass.shape[0]:
        raise ValueError("joint vector length does not match the model's number of joints")


# ---------------------------------------------------------------------------
# Public API


@njit
def _kinematics(model, q):
    """Row-per-body scratch W after forward kinematics at q (q's length checked): where each allocating form starts."""
    _check(model, q)
    W = np.empty((q.shape[0], NW))
    _forward_kinematics(model, q, W)
    return W


@njit
def mass_matrix(model, q):
    """Joint-space inertia matrix M(q), (n,n), kg·m², by CRBA."""
    n = q.shape[0]
    W = _kinematics(model, q)
    M = np.empty((n, n))
    _composite(W)
    _crba_fill(W, M)
    return M


@njit
def rnea(model, q, dq, ddq, gravity_scale):
    """Inverse dynamics tau = M ddq + C dq + gravity_scale * G (N·m), by RNEA."""
    _check(model, dq)
    _check(model, ddq)
    n = q.shape[0]
    W = _kinematics(model, q)
    tau = np.empty(n)
    _rnea_pass(model, dq, ddq, True, gravity_scale, W, tau)
    return tau


@njit
def gravity_torque(model, q):
    """G(q), N·m."""
    n = q.shape[0]
    W = _kinematics(model, q)
    tau = np.empty(n)
    _composite(W)
    _gravity_fill(model, W, tau)
    return tau


@njit
def bias_torque(model, q, dq):
    """C(q,dq) dq + G(q), N·m."""
    _check(model, dq)
    n = q.shape[0]
    W = _kinematics(model, q)
    tau = np.empty(n)
    _rnea_pass(model, dq, dq, False, 1.0, W, tau)
    return tau


@njit_noalloc
def mass_matrix_and_bias_into(model, q, dq, W, M, b):
    """M(q) into M and C dq + G into b, sharing one kinematics pass; no allocation."""
    _forward_kinematics(model, q, W)
    _rnea_pass(model, dq, dq, False, 1.0, W, b)
    _composite(W)
    _crba_fill(W, M)


@njit_noalloc
def dynamics_terms_into(model, q, dq, W, M, cdq, g):
    """M(q) into M, C(q,dq) dq into cdq and G(q) into g, sharing one kinematics pass; no allocation."""
    _forward_kinematics(model, q, W)
    _rnea_pass(model, dq, dq, False, 0.0, W, cdq)
    _composite(W)
    _crba_fill(W, M)
    _gravity_fill(model, W, g)


@njit
def _scratch(n):
    """Scratch for an allocating form of an n-joint chain: rows W (n, NW), a matrix (n, n) and a vector (n,)."""
    return np.empty((n, NW)), np.empty((n, n)), np.empty(n)


@njit
def mass_matrix_and_bias(model, q, dq):
    """(M(q), C(q,dq) dq + G(q)) in one pass."""
    _check(model, q)
    _check(model, dq)
    W, M, b = _scratch(q.shape[0])
    mass_matrix_and_bias_into(model, q, dq, W, M, b)
    return M, b


@njit_noalloc
def forward_dynamics_into(model, q, dq, tau, W, M, out):
    """ddq = M^-1 (tau - C dq - G) into out (rad/s²); W, M are scratch; no allocation."""
    mass_matrix_and_bias_into(model, q, dq, W, M, out)
    n = q.shape[0]
    for i in range(n):
        out[i] = tau[i] - out[i]
    # solve in place: out is both rhs and solution (forward/back substitution
    # reads b[i] before writing out[i])
    cholesky_solve_into(M, out, out)


@njit
def forward_dynamics(model, q, dq, tau):
    """ddq = M(q)^-1 (tau - C(q,dq) dq - G(q)), rad/s² (Cholesky solve)."""
    _check(model, q)
    _check(model, dq)
    _check(model, tau)
    W, M, out = _scratch(q.shape[0])
    forward_dynamics_into(model, q, dq, tau, W, M, out)
    return out


@njit
def coriolis_matrix(model, q, dq):
    """Christoffel-consistent Coriolis matrix C(q,dq), (n,n), N·m·s.

    C dq = bias - G and dM/dt - 2C is skew-symmetric.  Uses the body-level
    factorisation C = sum_b J_b^T (I_b dJ_b + B_b J_b),
    B_b = 1/2 [(v_b x*) I_b - I_b (v_b x) + (I_b v_b) x-bar*]
    (Echeandia & Wensing 2021, as in Pinocchio's computeCoriolisMatrix),
    evaluated in O(n^3).
    """
    _check(model, dq)
    n = q.shape[0]
    W = _kinematics(model, q)
    V = np.empty((n, 6))  # body velocities (w, v) about base origin
    SD = np.empty((n, 6))  # dS_j/dt = v_j x S_j
    S = np.empty((n, 6))
    wx = wy = wz = vx = vy = vz = 0.0  # the base is at rest (rad/s, m/s)
    for i in range(n):
        for k in range(3):
            S[i, k] = W[i, _S + k]
            S[i, 3 + k] = W[i, _U + k]
        SD[i, 0], SD[i, 1], SD[i, 2], SD[i, 3], SD[i, 4], SD[i, 5] = _axis_rate(W, i, wx, wy, wz, vx, vy, vz)
        wx, wy, wz, vx, vy, vz = _add_joint_velocity(W, i, dq[i], wx, wy, wz, vx, vy, vz)
        V[i, 0] = wx
        V[i, 1] = wy
        V[i, 2] = wz
        V[i, 3] = vx
        V[i, 4] = vy
        V[i, 5] = vz
    C = np.zeros((n, n))
    w = np.empty(6)
    for b in range(n):
        bw0, bw1, bw2 = _row3(V, b, 0)  # body b's velocity (w, v)
        bv0, bv1, bv2 = _row3(V, b, 3)
        in0, in1, in2, if0, if1, if2 = _imul(W, b, bw0, bw1, bw2, bv0, bv1, bv2)  # I_b v_b
        for j in range(b + 1):
            s0, s1, s2 = _row3(S, j, 0)  # joint j's axis (s, u)
            s3, s4, s5 = _row3(S, j, 3)
            # t1 = I_b dS_j
            t0, t1, t2, t3, t4, t5 = _imul(W, b, SD[j, 0], SD[j, 1], SD[j, 2], SD[j, 3], SD[j, 4], SD[j, 5])
            # IS = I_b S_j ; x1 = v_b x* IS
            n0, n1, n2, f0, f1, f2 = _imul(W, b, s0, s1, s2, s3, s4, s5)
            x0, x1, x2, x3, x4, x5 = _cross_force(bw0, bw1, bw2, bv0, bv1, bv2, n0, n1, n2, f0, f1, f2)
            # y = I_b (v_b x S_j)
            m0, m1, m2, m3, m4, m5 = _cross_motion(bw0, bw1, bw2, bv0, bv1, bv2, s0, s1, s2, s3, s4, s5)
            y0, y1, y2, y3, y4, y5 = _imul(W, b, m0, m1, m2, m3, m4, m5)
            # z = S_j x* (I_b v_b)
            z0, z1, z2, z3, z4, z5 = _cross_force(s0, s1, s2, s3, s4, s5, in0, in1, in2, if0, if1, if2)
            w[0] = t0 + 0.5 * (x0 - y0 + z0)
            w[1] = t1 + 0.5 * (x1 - y1 + z1)
            w[2] = t2 + 0.5 * (x2 - y2 + z2)
            w[3] = t3 + 0.5 * (x3 - y3 + z3)
            w[4] = t4 + 0.5 * (x4 - y4 + z4)
            w[5] = t5 + 0.5 * (x5 - y5 + z5)
            for i in range(b + 1):
                C[i, j] += (S[i, 0] * w[0] + S[i, 1] * w[1] + S[i, 2] * w[2]
                            + S[i, 3] * w[3] + S[i, 4] * w[4] + S[i, 5] * w[5])
    return C


@njit
def potential_energy(model, q):
    """Gravitational potential energy V(q) = -sum_b m_b g . c_b (J), zero at the base origin."""
    n = q.shape[0]
    W = _kinematics(model, q)
    g = model.gravity
    V = 0.0
    for i in range(n):
        V -= g[0] * W[i, _H] + g[1] * W[i, _H + 1] + g[2] * W[i, _H + 2]
    return V


@njit
def kinetic_energy(model, q, dq):
    """Kinetic energy 1/2 dq^T M(q) dq, J."""
    M = mass_matrix(model, q)
    _check(model, dq)
    n = q.shape[0]
    T = 0.0
    for i in range(n):
        for j in range(n):
            T += dq[i] * M[i, j] * dq[j]
    return 0.5 * T


@njit
def link_poses(model, q):
    """(n+1, 4, 4) homogeneous transforms of joint frames 0..n-1 and the tip, in the base frame (m)."""
    n = q.shape[0]
    W = _kinematics(model, q)
    T = np.zeros((n + 1, 4, 4))
    for i in range(n):
        for r in range(3):
            for c in range(3):
                T[i, r, c] = W[i, _R + 3 * r + c]
            T[i, r, 3] = W[i, _P + r]
        T[i, 3, 3] = 1.0
    tR = model.tip_R
    tp = model.tip_p
    for r in range(3):
        for c in range(3):
            s = 0.0
            for k in range(3):
                s += T[n - 1, r, k] * tR[k, c]
            T[n, r, c] = s
        s = T[n - 1, r, 3]
        for k in range(3):
            s += T[n - 1, r, k] * tp[k]
        T[n, r, 3] = s
    T[n, 3, 3] = 1.0
    return T


# ---------------------------------------------------------------------------


def two_link_urdf(masses=(1.0, 1.0), lengths=(1.0, 1.0)):
    """URDF text of the planar 2-DOF arm with point masses (eq. 51 of the paper).

    Links lie along +y of their joint frames, both joints rotate about +x, so
    with gravity [0, 0, -g] the joint angles are measured from the horizontal
    and positive q raises the link.  Point mass m_k sits at the far end of
    link k (inertial origin ``0 l_k 0``) with zero rotational inertia (Pinocchio
    accepts zeros).  Links: base_link, link1, link2, tip; joints: joint1,
    joint2 (revolute), tip_joint (fixed, at the end of link 2).
    """
    m1, m2 = (float(x) for x in masses)
    l1, l2 = (float(x) for x in lengths)
    for name, x in (("m1", m1), ("m2", m2), ("l1", l1), ("l2", l2)):
        if not (math.isfinite(x) and x > 0.0):
            raise ValueError(f"two_link_urdf: {name} must be positive and finite, got {x!r}")

    def f(x):
        return repr(float(x))

    def link(name, m, l):
        return (f'  <link name="{name}">\n'
                f'    <inertial>\n'
                f'      <origin xyz="0 {f(l)} 0" rpy="0 0 0"/>\n'
                f'      <mass value="{f(m)}"/>\n'
                f'      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>\n'
                f'    </inertial>\n'
                f'  </link>\n')

    lim = '    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="100"/>\n'
    return ('<?xml version="1.0"?>\n'
            '<robot name="two_link_planar">\n'
            '  <link name="base_link"/>\n'
            + link("link1", m1, l1) + link("link2", m2, l2) +
            '  <link name="tip"/>\n'
            '  <joint name="joint1" type="revolute">\n'
            '    <parent link="base_link"/>\n    <child link="link1"/>\n'
            '    <origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="1 0 0"/>\n' + lim +
            '  </joint>\n'
            '  <joint name="joint2" type="revolute">\n'
            '    <parent link="link1"/>\n    <child link="link2"/>\n'
            f'    <origin xyz="0 {f(l1)} 0" rpy="0 0 0"/>\n    <axis xyz="1 0 0"/>\n' + lim +
            '  </joint>\n'
            '  <joint name="tip_joint" type="fixed">\n'
            '    <parent link="link2"/>\n    <child link="tip"/>\n'
            f'    <origin xyz="0 {f(l2)} 0" rpy="0 0 0"/>\n'
            '  </joint>\n'
            '</robot>\n')
