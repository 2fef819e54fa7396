"""Tests for rigid_body / urdf against independent oracles.

Oracles: Pinocchio (test-only dependency) built from the same URDF, the
closed-form 2-link dynamics (eq. 51 of the paper), physics (energy
conservation, skew symmetry of dM/dt - 2C) and a no-JIT run of the same code.
Nothing here compares against numbers produced earlier by our own code.

Run: python -m pytest -q test/core/test_rigid_body.py
"""
import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

HERE = os.path.dirname(os.path.abspath(__file__))

from blfanbg_ros.core import rigid_body as rb  # noqa: E402
from blfanbg_ros.core.urdf import EXAMPLE_ROBOTS, load_chain, resolve_source  # noqa: E402

import pinocchio as pin  # noqa: E402  (the oracle, a test dependency: missing, the test fails, not skips)

ARMS = ["ur5", "panda", "kinova", "xarm7"]  # 6, 7, 6 (3 continuous), 7 revolute joints
TOL = 1e-9
SETTINGS = settings(max_examples=40, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


def rel_err(a, ref):
    return np.linalg.norm(np.asarray(a) - np.asarray(ref)) / max(1.0, np.linalg.norm(ref))


def pin_reduced(path, names, allow_full=False):
    """Pinocchio model of the same URDF with every joint not in `names` locked at 0.

    With allow_full, fall back to the full model when Pinocchio cannot reduce
    it (so100 has a link and a joint both named "gripper"); the other joints
    are then held at q = 0, dq = ddq = 0, which gives the same M, rnea and C
    restricted to our joints (not aba).
    """
    full = pin.buildModelFromUrdf(path)
    lock = [full.getJointId(nm) for nm in full.names[1:] if nm not in names]
    try:
        model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    except ValueError:
        if not allow_full:
            raise
        model = full
    model.gravity.linear[:] = [0.0, 0.0, -9.81]
    return model


class Pair:
    """Our model and the Pinocchio model, with the joint maps by name."""

    def __init__(self, source, tip_link=None, allow_full=False):
        self.model, self.names = load_chain(source, tip_link=tip_link)
        self.n = len(self.names)
        self.path = resolve_source(source)[1]
        self.pm = pin_reduced(self.path, self.names, allow_full)
        self.pd = self.pm.createData()
        self.reduced = self.pm.nv == self.n
        if self.reduced:
            assert sorted(self.pm.names[1:]) == sorted(self.names)
        else:
            assert allow_full and set(self.names) < set(self.pm.names[1:])
        self.iv = np.empty(self.n, dtype=int)  # our joint i -> pinocchio velocity index
        self.iq = []  # (idx_q, nq) per our joint
        for i, nm in enumerate(self.names):
            j = self.pm.joints[self.pm.getJointId(nm)]
            assert j.nv == 1
            self.iv[i] = j.idx_v
            self.iq.append((j.idx_q, j.nq))

    def q(self, q):
        qp = pin.neutral(self.pm)
        for (iq, nq), qi in zip(self.iq, q):
            if nq == 2:  # continuous joint: (cos, sin)
                qp[iq:iq + 2] = (math.cos(qi), math.sin(qi))
            else:
                qp[iq] = qi
        return qp

    def v(self, v):
        vp = np.zeros(self.pm.nv)
        vp[self.iv] = v
        return vp

    def vec(self, vp):  # pinocchio velocity-space vector -> our order
        return np.asarray(vp)[self.iv]

    def mat(self, Mp):
        return np.asarray(Mp)[np.ix_(self.iv, self.iv)]


_PAIRS = {}


def pair(source, tip_link=None, allow_full=False):
    key = (source, tip_link, allow_full)
    if key not in _PAIRS:
        _PAIRS[key] = Pair(source, tip_link, allow_full)
    return _PAIRS[key]


vec7 = lambda lim: arrays(np.float64, 7, elements=st.floats(-lim, lim, allow_nan=False,  # noqa: E731
                                                             allow_infinity=False))


# ---------------------------------------------------------------------------
# Pinocchio oracle


@pytest.mark.parametrize("robot", ARMS)
def test_arm_joint_counts(robot):
    p = pair(robot)
    assert p.n in (6, 7)
    assert list(p.pm.names[1:]) == p.names  # same chain order


@pytest.mark.parametrize("robot", ARMS)
@SETTINGS
@given(q=vec7(np.pi))
def test_mass_matrix_vs_crba(robot, q):
    p = pair(robot)
    q = q[:p.n]
    Mp = pin.crba(p.pm, p.pd, p.q(q))
    Mp = np.triu(Mp) + np.triu(Mp, 1).T  # pinocchio fills the upper triangle only
    M = rb.mass_matrix(p.model, q)
    assert rel_err(M, p.mat(Mp)) <= TOL
    assert np.array_equal(M, M.T)


@pytest.mark.parametrize("robot", ARMS)
@SETTINGS
@given(q=vec7(np.pi), dq=vec7(3.0), ddq=vec7(10.0), gs=st.sampled_from([0.0, 1.0]))
def test_rnea_vs_pinocchio(robot, q, dq, ddq, gs):
    p = pair(robot)
    q, dq, ddq = q[:p.n], dq[:p.n], ddq[:p.n]
    p.pm.gravity.linear[:] = [0.0, 0.0, -9.81 * gs]
    try:
        ref = p.vec(pin.rnea(p.pm, p.pd, p.q(q), p.v(dq), p.v(ddq)))
    finally:
        p.pm.gravity.linear[:] = [0.0, 0.0, -9.81]
    assert rel_err(rb.rnea(p.model, q, dq, ddq, gs), ref) <= TOL


@pytest.mark.parametrize("robot", ARMS)
@SETTINGS
@given(q=vec7(np.pi), dq=vec7(3.0))
def test_gravity_bias_vs_pinocchio(robot, q, dq):
    p = pair(robot)
    q, dq = q[:p.n], dq[:p.n]
    G = p.vec(pin.computeGeneralizedGravity(p.pm, p.pd, p.q(q)))
    nle = p.vec(pin.nonLinearEffects(p.pm, p.pd, p.q(q), p.v(dq)))
    assert rel_err(rb.gravity_torque(p.model, q), G) <= TOL
    assert rel_err(rb.bias_torque(p.model, q, dq), nle) <= TOL
    M, b = rb.mass_matrix_and_bias(p.model, q, dq)
    assert rel_err(b, nle) <= TOL


@pytest.mark.parametrize("robot", ARMS)
@SETTINGS
@given(q=vec7(np.pi), dq=vec7(3.0))
def test_coriolis_vs_pinocchio(robot, q, dq):
    p = pair(robot)
    q, dq = q[:p.n], dq[:p.n]
    Cp = p.mat(pin.computeCoriolisMatrix(p.pm, p.pd, p.q(q), p.v(dq)))
    C = rb.coriolis_matrix(p.model, q, dq)
    assert rel_err(C, Cp) <= TOL


@pytest.mark.parametrize("robot", ARMS)
@SETTINGS
@given(q=vec7(np.pi), dq=vec7(3.0), tau=vec7(50.0))
def test_forward_dynamics_vs_aba(robot, q, dq, tau):
    p = pair(robot)
    q, dq, tau = q[:p.n], dq[:p.n], tau[:p.n]
    ref = p.vec(pin.aba(p.pm, p.pd, p.q(q), p.v(dq), p.v(tau)))
    assert rel_err(rb.forward_dynamics(p.model, q, dq, tau), ref) <= TOL
    W, M, out = rb.workspace(p.n), np.empty((p.n, p.n)), np.empty(p.n)
    rb.forward_dynamics_into(p.model, q, dq, tau, W, M, out)
    assert rel_err(out, ref) <= TOL


@pytest.mark.parametrize("robot", ARMS)
@settings(max_examples=15, deadline=None, database=None)
@given(q=vec7(np.pi), dq=vec7(3.0))
def test_energies_vs_pinocchio(robot, q, dq):
    p = pair(robot)
    q, dq = q[:p.n], dq[:p.n]
    V = pin.computePotentialEnergy(p.pm, p.pd, p.q(q))
    T = pin.computeKineticEnergy(p.pm, p.pd, p.q(q), p.v(dq))
    assert abs(rb.potential_energy(p.model, q) - V) <= TOL * max(1.0, abs(V))
    assert abs(rb.kinetic_energy(p.model, q, dq) - T) <= TOL * max(1.0, abs(T))


# explicit tips: through branches on the last body (panda fingers), beyond and
# before the default (everything below the tip folded with joints locked at 0)
TIPS = [("ur5", "tool0"), ("panda", "panda_hand_tcp"), ("panda", "panda_link5"),
        ("kinova", "j2s6s200_end_effector"), ("xarm7", "link_eef"), ("xarm7", "link3")]


@pytest.mark.parametrize("robot,tip", TIPS)
@settings(max_examples=10, deadline=None, database=None)
@given(q=vec7(np.pi), dq=vec7(3.0), tau=vec7(50.0))
def test_explicit_tip_vs_pinocchio(robot, tip, q, dq, tau):
    p = pair(robot, tip)
    q, dq, tau = q[:p.n], dq[:p.n], tau[:p.n]
    qp = p.q(q)
    Mp = pin.crba(p.pm, p.pd, qp)
    Mp = np.triu(Mp) + np.triu(Mp, 1).T
    assert rel_err(rb.mass_matrix(p.model, q), p.mat(Mp)) <= TOL
    assert rel_err(rb.bias_torque(p.model, q, dq), p.vec(pin.nonLinearEffects(p.pm, p.pd, qp, p.v(dq)))) <= TOL
    assert rel_err(rb.forward_dynamics(p.model, q, dq, tau), p.vec(pin.aba(p.pm, p.pd, qp, p.v(dq), p.v(tau)))) <= TOL
    # poses of the joint frames and of the tip link
    pin.framesForwardKinematics(p.pm, p.pd, qp)
    T = rb.link_poses(p.model, q)
    for i, nm in enumerate(p.names):
        ref = p.pd.oMi[p.pm.getJointId(nm)].homogeneous
        assert rel_err(T[i], ref) <= TOL
    ref_tip = p.pd.oMf[p.pm.getFrameId(tip)].homogeneous
    assert rel_err(T[-1], ref_tip) <= TOL


@pytest.mark.parametrize("robot", sorted(EXAMPLE_ROBOTS))
def test_every_listed_robot_vs_pinocchio(robot):
    p = pair(robot, allow_full=True)
    rng = np.random.default_rng(abs(hash(robot)) % 2**32)
    q, dq, ddq = rng.uniform(-3, 3, (3, p.n))
    qp = p.q(q)
    Mp = pin.crba(p.pm, p.pd, qp)
    Mp = np.triu(Mp) + np.triu(Mp, 1).T
    assert rel_err(rb.mass_matrix(p.model, q), p.mat(Mp)) <= TOL
    assert rel_err(rb.rnea(p.model, q, dq, ddq, 1.0), p.vec(pin.rnea(p.pm, p.pd, qp, p.v(dq), p.v(ddq)))) <= TOL
    assert rel_err(rb.coriolis_matrix(p.model, q, dq),
                   p.mat(pin.computeCoriolisMatrix(p.pm, p.pd, qp, p.v(dq)))) <= TOL


# ---------------------------------------------------------------------------
# physics


@pytest.mark.parametrize("robot", ARMS)
@SETTINGS
@given(q=vec7(np.pi), dq=vec7(3.0))
def test_mdot_minus_2c_skew(robot, q, dq):
    model = pair(robot).model
    n = model.mass.shape[0]
    q, dq = q[:n], dq[:n]
    # Mdot by central difference along dq: M(q(t)) with q(t) = q + t dq.
    # Truncation error h²/6 |d³M/dt³| ~ 1e-11 |M| |dq|³ and rounding
    # eps |M| / h ~ 2e-11 |M| for h = 1e-5, so 1e-8 (|M| (1 + |dq|)³) leaves a
    # wide margin, while a non-Christoffel C (or a wrong C) gives O(|M||dq|).
    h = 1e-5
    Md = (rb.mass_matrix(model, q + h * dq) - rb.mass_matrix(model, q - h * dq)) / (2 * h)
    C = rb.coriolis_matrix(model, q, dq)
    N = Md - 2.0 * C
    M = rb.mass_matrix(model, q)
    scale = np.linalg.norm(M) * (1.0 + np.linalg.norm(dq)) ** 3
    assert np.linalg.norm(N + N.T) <= 1e-8 * max(1.0, scale)
    # and C dq is the velocity part of the bias
    b = rb.bias_torque(model, q, dq) - rb.gravity_torque(model, q)
    assert rel_err(C @ dq, b) <= TOL


def _christoffel_fd(model, q, dq, h=1e-6):
    """C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) dq_k with central differences."""
    n = q.shape[0]
    dM = np.empty((n, n, n))  # dM[k] = dM/dq_k
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        dM[k] = (rb.mass_matrix(model, q + e) - rb.mass_matrix(model, q - e)) / (2 * h)
    C = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            for k in range(n):
                C[i, j] += 0.5 * (dM[k, i, j] + dM[j, i, k] - dM[i, j, k]) * dq[k]
    return C


@pytest.mark.parametrize("robot", ["panda", "kinova"])
@settings(max_examples=10, deadline=None, database=None)
@given(q=vec7(np.pi), dq=vec7(3.0))
def test_coriolis_is_christoffel(robot, q, dq):
    model = pair(robot).model
    n = model.mass.shape[0]
    q, dq = q[:n], dq[:n]
    C = rb.coriolis_matrix(model, q, dq)
    # central differences with h = 1e-6: error ~ h² |M'''| + eps |M| / h ~ 1e-10 |M|
    Cfd = _christoffel_fd(model, q, dq)
    assert np.linalg.norm(C - Cfd) <= 1e-6 * max(1.0, np.linalg.norm(rb.mass_matrix(model, q))) * (
        1 + np.linalg.norm(dq))


def _rk4_energy_drift(model, q, dq, dt, T_end):
    n = q.shape[0]
    tau = np.zeros(n)
    fd = rb.forward_dynamics

    def energy(q, dq):
        return rb.kinetic_energy(model, q, dq) + rb.potential_energy(model, q)

    E0 = energy(q, dq)
    drift, ke_max = 0.0, rb.kinetic_energy(model, q, dq)
    for _ in range(int(round(T_end / dt))):
        k1v = fd(model, q, dq, tau)
        k1q = dq
        k2q = dq + 0.5 * dt * k1v
        k2v = fd(model, q + 0.5 * dt * k1q, k2q, tau)
        k3q = dq + 0.5 * dt * k2v
        k3v = fd(model, q + 0.5 * dt * k2q, k3q, tau)
        k4q = dq + dt * k3v
        k4v = fd(model, q + dt * k3q, k4q, tau)
        q = q + dt / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
        dq = dq + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        drift = max(drift, abs(energy(q, dq) - E0))
        ke_max = max(ke_max, rb.kinetic_energy(model, q, dq))
    return drift / ke_max


@pytest.mark.parametrize("robot", ARMS + ["two_link"])
def test_energy_conservation_rk4(robot, tmp_path):
    if robot == "two_link":
        f = tmp_path / "two.urdf"
        f.write_text(rb.two_link_urdf([1.0, 1.0], [1.0, 1.0]))
        model, _ = load_chain(str(f))
    else:
        model = pair(robot).model
    n = model.mass.shape[0]
    rng = np.random.default_rng(12345)
    q0 = rng.uniform(-np.pi, np.pi, n)
    dq0 = rng.uniform(-1.0, 1.0, n)
    # Free arm (tau = 0, no friction) falling under gravity for 1 s from rest-ish
    # (|dq0| <= 1).  Drift = max |E(t) - E(0)| relative to the largest kinetic
    # energy reached (the energy actually exchanged with gravity).  RK4's
    # global error is O(dt^4): halving dt must cut the drift by ~16 (we require
    # > 12); a modelling error (C inconsistent with M, G not the gradient of V,
    # a wrong inertia in one of them) gives a drift that does not shrink with
    # dt.  Observed at dt = 0.5 ms: 5e-10 (ur5) .. 4e-7 (kinova, whose light
    # wrist spins fastest); 1e-5 bounds that with a 25x margin, while even a
    # 1e-3 relative error in one force term shows up as >= 1e-4.
    d1 = _rk4_energy_drift(model, q0, dq0, 0.5e-3, 1.0)
    d2 = _rk4_energy_drift(model, q0, dq0, 0.25e-3, 1.0)
    assert d1 <= 1e-5, d1
    assert d2 <= d1 / 12.0 or d2 <= 1e-12, (d1, d2)


# ---------------------------------------------------------------------------
# closed form of the paper's 2-link arm (eq. 51)


def closed_form(m1, m2, l1, l2, g, q, dq):
    c1, c2, c12 = math.cos(q[0]), math.cos(q[1]), math.cos(q[0] + q[1])
    h = m2 * l1 * l2 * math.sin(q[1])
    M = np.array([[m1 * l1**2 + m2 * (l1**2 + l2**2 + 2 * l1 * l2 * c2), m2 * (l2**2 + l1 * l2 * c2)],
                  [m2 * (l2**2 + l1 * l2 * c2), m2 * l2**2]])
    C = np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])
    G = np.array([(m1 + m2) * l1 * g * c1 + m2 * l2 * g * c12, m2 * l2 * g * c12])
    return M, C, G


def _two_link_check(m, l, g, q, dq, tmp):
    f = os.path.join(tmp, "two_link.urdf")
    with open(f, "w") as fh:
        fh.write(rb.two_link_urdf(m, l))
    model, names = load_chain(f, gravity=g)
    assert names == ["joint1", "joint2"]
    M, C, G = closed_form(m[0], m[1], l[0], l[1], g, q, dq)
    assert rel_err(rb.mass_matrix(model, q), M) <= 1e-12
    assert rel_err(rb.coriolis_matrix(model, q, dq), C) <= 1e-12
    assert rel_err(rb.gravity_torque(model, q), G) <= 1e-12
    assert rel_err(rb.bias_torque(model, q, dq), C @ dq + G) <= 1e-12
    return model


def test_two_link_table1(tmp_path):
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)
        model = _two_link_check([1.0, 1.0], [1.0, 1.0], 9.81, q, dq, str(tmp_path))
    # positive q raises the link: G > 0 at the horizontal (torque needed to hold it)
    assert np.all(rb.gravity_torque(model, np.zeros(2)) > 0)
    T = rb.link_poses(model, np.array([0.3, 0.0]))
    assert T[-1][2, 3] > 0 and abs(T[-1][2, 3] - 2.0 * math.sin(0.3)) < 1e-12


@settings(max_examples=40, deadline=None, database=None)
@given(m=st.lists(st.floats(0.05, 20.0), min_size=2, max_size=2),
       l=st.lists(st.floats(0.05, 3.0), min_size=2, max_size=2),
       g=st.floats(0.0, 20.0),
       q=arrays(np.float64, 2, elements=st.floats(-np.pi, np.pi)),
       dq=arrays(np.float64, 2, elements=st.floats(-3.0, 3.0)))
def test_two_link_closed_form(m, l, g, q, dq, tmp_path_factory):
    _two_link_check(m, l, g, q, dq, str(tmp_path_factory.getbasetemp()))


def test_two_link_pinocchio_accepts_zero_inertia():
    pm = pin.buildModelFromXML(rb.two_link_urdf([1.0, 2.0], [0.5, 0.7]))
    pd = pm.createData()
    q = np.array([0.4, -1.1])
    M, _, G = closed_form(1.0, 2.0, 0.5, 0.7, 9.81, q, np.zeros(2))
    Mp = pin.crba(pm, pd, q)
    assert rel_err(np.triu(Mp) + np.triu(Mp, 1).T, M) <= 1e-12
    assert rel_err(pin.computeGeneralizedGravity(pm, pd, q), G) <= 1e-12


# ---------------------------------------------------------------------------
# loader errors and sources

BAD_PRISMATIC = """<robot name="bad">
  <link name="base"/><link name="l1"><inertial><mass value="1"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <link name="l2"/><link name="l3"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/></joint>
  <joint name="slider" type="prismatic"><parent link="l1"/><child link="l2"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/></joint>
</robot>"""

BAD_BRANCH = """<robot name="tree">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="side"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/></joint>
  <joint name="side_joint" type="continuous"><parent link="l1"/><child link="side"/></joint>
</robot>"""


def _one_line_error(excinfo):
    msg = str(excinfo.value)
    assert "\n" not in msg and msg.strip() == msg and msg
    return msg


def test_error_prismatic_on_path(tmp_path):
    f = tmp_path / "bad.urdf"
    f.write_text(BAD_PRISMATIC)
    with pytest.raises(ValueError) as ei:
        load_chain(str(f))
    msg = _one_line_error(ei)
    assert "slider" in msg and "prismatic" in msg


def test_error_movable_branch(tmp_path):
    f = tmp_path / "tree.urdf"
    f.write_text(BAD_BRANCH)
    with pytest.raises(ValueError) as ei:
        load_chain(str(f), tip_link="l2")
    msg = _one_line_error(ei)
    assert "side_joint" in msg and "tree" in msg
    # default tip is ambiguous here: both branches are named
    with pytest.raises(ValueError) as ei:
        load_chain(BAD_BRANCH)
    msg = _one_line_error(ei)
    assert "j2" in msg and "side_joint" in msg


def test_error_mimic_on_path():
    xml = BAD_BRANCH.replace('<joint name="j2" type="revolute"><parent link="l1"/>',
                             '<joint name="j2" type="revolute"><mimic joint="j1"/><parent link="l1"/>')
    with pytest.raises(ValueError) as ei:
        load_chain(xml, tip_link="l2")
    msg = _one_line_error(ei)
    assert "j2" in msg and "mimic" in msg


@pytest.mark.parametrize("src", ["no_such_robot", "/nonexistent/arm.urdf", "package://no_such_pkg/x.urdf"])
def test_error_unknown_source(src):
    with pytest.raises(ValueError) as ei:
        load_chain(src)
    msg = _one_line_error(ei)
    assert src in msg or repr(src) in msg or "no_such_pkg" in msg


@pytest.mark.parametrize("args, start", [
    (("/nonexistent/arm.urdf",), "arm.urdf: '/nonexistent/arm.urdf': no such file (a relative path is taken from"),
    (("arms/mine.urdf",), "arm.urdf: 'arms/mine.urdf': no such file"),
    (("no_such_robot",), "arm.urdf: 'no_such_robot' is not a URDF source, rule: a URDF file path"),
    (("ur5", "no_such_link"), "arm.base_link: 'no_such_link' is not a link of URDF "),
    (("ur5", None, "no_such_link"), "arm.tip_link: 'no_such_link' is not a link of URDF "),
    (("ur5", "wrist_3_link", "base_link"), "arm.tip_link: 'base_link' is not below arm.base_link 'wrist_3_link'"),
    (("ur5", None, None, "down"), "arm.gravity: 'down', rule: a number")])
def test_errors_name_the_parameter_to_change(args, start):
    """Each refusal starts with the arm parameter it is about (the file, the base or tip link, gravity)."""
    with pytest.raises(ValueError) as ei:
        load_chain(*args)
    msg = _one_line_error(ei)
    assert msg.startswith(start) and "rule:" in msg, msg


def test_error_prismatic_names_the_urdf_and_the_way_out(tmp_path):
    f = tmp_path / "bad.urdf"
    f.write_text(BAD_PRISMATIC)
    with pytest.raises(ValueError) as ei:
        load_chain(str(f))
    assert _one_line_error(ei).startswith("arm.urdf: joint 'slider' on the chain") and "arm.tip_link" in str(ei.value)


def test_error_unknown_robot_lists_names():
    with pytest.raises(ValueError) as ei:
        load_chain("no_such_robot")
    msg = _one_line_error(ei)
    assert "'no_such_robot'" in msg and "panda" in msg and "ur5" in msg


def test_package_uri_and_ament(tmp_path, monkeypatch):
    ref, names = load_chain("ur5")
    m2, n2 = load_chain("package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf")
    m3, n3 = load_chain("package://ur_description/urdf/ur5_robot.urdf")
    share = tmp_path / "prefix" / "share" / "my_arm" / "urdf"
    share.mkdir(parents=True)
    (share / "two.urdf").write_text(rb.two_link_urdf([2.0, 3.0], [0.4, 0.6]))
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "nothing") + os.pathsep + str(tmp_path / "prefix"))
    m4, n4 = load_chain("package://my_arm/urdf/two.urdf")
    assert names == n2 == n3
    for a, b, c in zip(ref, m2, m3):
        assert np.array_equal(a, b) and np.array_equal(a, c)
    assert n4 == ["joint1", "joint2"] and np.allclose(m4.mass, [2.0, 3.0])


def test_serial_chain_validation():
    n = 2
    good = dict(origin_R=np.tile(np.eye(3), (n, 1, 1)), origin_p=np.zeros((n, 3)), axis=[[0, 0, 2.0]] * n,
                mass=np.ones(n), com=np.zeros((n, 3)), inertia=np.tile(np.eye(3), (n, 1, 1)))
    m = rb.serial_chain(**good)
    assert np.allclose(m.axis, [[0, 0, 1]] * n)
    assert all(a.flags.c_contiguous and not a.flags.writeable and a.dtype == np.float64 for a in m)
    for key, bad in (("mass", [-1.0, 1.0]), ("axis", np.zeros((n, 3))), ("com", np.zeros((n, 2))),
                     ("origin_R", np.tile(2 * np.eye(3), (n, 1, 1)))):
        with pytest.raises(ValueError) as ei:
            rb.serial_chain(**{**good, key: bad})
        assert key in _one_line_error(ei)


# ---------------------------------------------------------------------------
# no-JIT run and cache reuse (subprocesses)

_SUB = textwrap.dedent("""
    import json, sys
    import numpy as np
    from blfanbg_ros.core import rigid_body as rb
    from blfanbg_ros.core.urdf import load_chain
    st = np.load({inp!r})
    out = {{}}
    for robot in {robots!r}:
        model, _ = load_chain(robot)
        n = model.mass.shape[0]
        q, dq, ddq, tau = (st[k][:n] for k in ("q", "dq", "ddq", "tau"))
        out[robot + "/M"] = rb.mass_matrix(model, q)
        out[robot + "/rnea"] = rb.rnea(model, q, dq, ddq, 1.0)
        out[robot + "/G"] = rb.gravity_torque(model, q)
        out[robot + "/b"] = rb.bias_torque(model, q, dq)
        out[robot + "/C"] = rb.coriolis_matrix(model, q, dq)
        out[robot + "/fd"] = rb.forward_dynamics(model, q, dq, tau)
        out[robot + "/V"] = np.array([rb.potential_energy(model, q)])
        out[robot + "/T"] = rb.link_poses(model, q)
    np.savez({outp!r}, **out)
    stats = {{}}
    for name in ("mass_matrix", "rnea", "gravity_torque", "bias_torque", "coriolis_matrix",
                 "forward_dynamics", "potential_energy", "link_poses"):
        f = getattr(rb, name)
        s = getattr(f, "stats", None)
        stats[name] = None if s is None else [sum(s.cache_hits.values()), sum(s.cache_misses.values())]
    print(json.dumps(stats))
""")

SUB_ROBOTS = ["panda", "kinova", "ur5"]


def _run_sub(tmp_path, disable_jit, tag):
    rng = np.random.default_rng(99)
    inp = tmp_path / "state.npz"
    np.savez(inp, q=rng.uniform(-3, 3, 7), dq=rng.uniform(-3, 3, 7), ddq=rng.uniform(-3, 3, 7),
             tau=rng.uniform(-50, 50, 7))
    outp = tmp_path / f"out_{tag}.npz"
    code = _SUB.format(here=HERE, inp=str(inp), robots=SUB_ROBOTS, outp=str(outp))
    env = dict(os.environ)
    env.pop("NUMBA_DISABLE_JIT", None)
    if disable_jit:
        env["NUMBA_DISABLE_JIT"] = "1"
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return np.load(inp), dict(np.load(outp)), json.loads(r.stdout.strip().splitlines()[-1])


def _compiled_results(state):
    out = {}
    for robot in SUB_ROBOTS:
        model, _ = load_chain(robot)
        n = model.mass.shape[0]
        q, dq, ddq, tau = (state[k][:n] for k in ("q", "dq", "ddq", "tau"))
        out[robot + "/M"] = rb.mass_matrix(model, q)
        out[robot + "/rnea"] = rb.rnea(model, q, dq, ddq, 1.0)
        out[robot + "/G"] = rb.gravity_torque(model, q)
        out[robot + "/b"] = rb.bias_torque(model, q, dq)
        out[robot + "/C"] = rb.coriolis_matrix(model, q, dq)
        out[robot + "/fd"] = rb.forward_dynamics(model, q, dq, tau)
        out[robot + "/V"] = np.array([rb.potential_energy(model, q)])
        out[robot + "/T"] = rb.link_poses(model, q)
    return out


def test_no_jit_matches_compiled(tmp_path):
    assert hasattr(rb.mass_matrix, "signatures"), "this process must run the compiled module"
    state, plain, stats = _run_sub(tmp_path, True, "nojit")
    assert all(v is None for v in stats.values())  # really ran as plain Python
    compiled = _compiled_results(state)
    assert set(plain) == set(compiled)
    for k in compiled:
        assert rel_err(plain[k], compiled[k]) <= 1e-12, k


def test_numba_cache_reused_across_processes(tmp_path):
    # make sure this process compiled (or loaded) and therefore cached every signature used below
    rng = np.random.default_rng(0)
    _compiled_results({k: rng.uniform(-1, 1, 7) for k in ("q", "dq", "ddq", "tau")})
    _, _, stats = _run_sub(tmp_path, False, "cache")
    for name, (hits, misses) in stats.items():
        assert misses == 0 and hits >= 1, (name, hits, misses)


def test_a_planar_chain_is_built_once_per_set_of_numbers_and_cannot_be_changed():
    """arm.planar_chain shares one SerialChain between the same numbers (a sweep's points), so none may change it."""
    from blfanbg_ros.core.arm import planar_chain
    a = planar_chain([2.0, 0.85], [0.35, 0.31], 9.81)
    assert planar_chain((2.0, 0.85), np.array([0.35, 0.31]), 9.81) is a
    assert planar_chain([2.0, 0.85], [0.35, 0.31], 9.8) is not a
    assert planar_chain([2.0, 0.0], [0.35, 0.31], 9.81) is not planar_chain([2.0, -0.0], [0.35, 0.31], 9.81)
    for name, value in a._asdict().items():
        if isinstance(value, np.ndarray):
            with pytest.raises(ValueError, match="read-only"):
                value.flat[0] = 1.0
