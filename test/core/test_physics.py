"""Physics of the kernel's arms and drive: energy, skew symmetry, potential gradient, eq. 8-11 hand checks."""

import math

import numpy as np
import pytest

from conftest import config

from blfanbg_ros.core import arm as A
from blfanbg_ros.core import plant as P
from blfanbg_ros.core.linalg import solve
from blfanbg_ros.core.schema import validate_params
from blfanbg_ros.core.simulation import load_scenario, simulate
from blfanbg_ros.core.plant import plant_from_params

RNG = np.random.default_rng(1)


def arms():
    yield "two_link", A.two_link_arm([0.5, 0.5], [1.0, 1.0], 9.81)
    yield "chain2", A.chain_arm(A.planar_chain([0.5, 0.5], [1.0, 1.0], 9.81))
    yield "chain3", A.chain_arm(A.planar_chain([0.5, 0.4, 0.3], [1.0, 0.8, 0.5], 9.81))
    yield "chain6", A.chain_arm(A.planar_chain([1.0, 0.8, 0.6, 0.4, 0.3, 0.2], [0.5, 0.4, 0.4, 0.3, 0.2, 0.1], 9.81))


ARMS = list(arms())


def n_of(arm):
    return int(arm.chain.mass.shape[0])


def free_plant(arm, mu=None):
    """A drive with no motor, friction or Table 5 effects: the bare arm of eq. 1 (mu = 1)."""
    n = n_of(arm)
    params = validate_params("sim", {"joints": [f"j{i}" for i in range(n)], "arm.model": "planar_chain",
                                     "arm.link_masses": [1.0] * n, "arm.link_lengths": [1.0] * n,
                                     **{k: [0.0] * n for k in ("drive.rotor_inertia", "drive.motor_damping",
                                                               "friction.viscous", "friction.coulomb",
                                                               "initial.position", "initial.velocity",
                                                               "load.amplitude", "load.frequency", "load.phase",
                                                               "measurement.amplitude", "measurement.frequency",
                                                               "measurement.phase")},
                                     "drive.gear_ratio": mu or [1.0] * n, "torque.min": [-1.0] * n,
                                     "torque.max": [1.0] * n})
    return plant_from_params(params, arm)


@pytest.mark.parametrize("name,arm", ARMS, ids=[a for a, _ in ARMS])
def test_free_arm_conserves_energy(name, arm):
    plant = free_plant(arm)
    n = n_of(arm)
    x = np.concatenate([RNG.uniform(-1, 1, n), RNG.uniform(-1, 1, n)])
    e0 = P.energy(plant, x[:n], x[n:])
    u = np.zeros(n)
    for k in range(2000):  # 2 s at 1 ms
        x, _ = P.rk4_step(plant, k * 1e-3, x, u, 1e-3)
    e1 = P.energy(plant, x[:n], x[n:])
    assert abs(e1 - e0) <= 1e-7 * max(1.0, abs(e0))
    assert np.max(np.abs(x[n:])) > 0.1  # it really moved


@pytest.mark.parametrize("name,arm", ARMS, ids=[a for a, _ in ARMS])
def test_mdot_minus_2c_is_skew_symmetric(name, arm):
    n = n_of(arm)
    for _ in range(5):
        q = RNG.uniform(-math.pi, math.pi, n)
        dq = RNG.uniform(-2, 2, n)
        h = 1e-6
        mdot = (A.mass_matrix(arm, q + h * dq) - A.mass_matrix(arm, q - h * dq)) / (2 * h)
        nmat = mdot - 2 * A.coriolis_matrix(arm, q, dq)
        assert np.max(np.abs(nmat + nmat.T)) < 1e-6
        assert np.max(np.abs(nmat)) > 1e-3  # not trivially zero
        # the hot path's C dq (RNEA without gravity) is the matrix times dq
        assert A.coriolis_torque(arm, q, dq) == pytest.approx(A.coriolis_matrix(arm, q, dq) @ dq, rel=1e-10, abs=1e-12)


@pytest.mark.parametrize("name,arm", ARMS, ids=[a for a, _ in ARMS])
def test_gravity_is_potential_gradient_and_mass_matrix_spd(name, arm):
    n = n_of(arm)
    q = RNG.uniform(-math.pi, math.pi, n)
    h = 1e-6
    grad = [(A.potential_energy(arm, q + h * np.eye(n)[i]) - A.potential_energy(arm, q - h * np.eye(n)[i])) / (2 * h)
            for i in range(n)]
    assert A.gravity(arm, q) == pytest.approx(grad, rel=1e-6, abs=1e-8)
    m = A.mass_matrix(arm, q)
    assert np.allclose(m, m.T) and np.all(np.linalg.eigvalsh(m) > 0)


def test_chain_equals_eq51():
    """The recursive algorithms on the planar chain against eq. 51's closed form (an independent oracle)."""
    closed, chain = A.two_link_arm([0.5, 0.7], [1.0, 0.6], 9.81), A.chain_arm(A.planar_chain([0.5, 0.7], [1.0, 0.6], 9.81))
    assert closed.kind == A.TWO_LINK and chain.kind == A.CHAIN
    for _ in range(10):
        q, dq = RNG.uniform(-3, 3, 2), RNG.uniform(-3, 3, 2)
        np.testing.assert_allclose(A.mass_matrix(closed, q), A.mass_matrix(chain, q), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(A.coriolis_matrix(closed, q, dq), A.coriolis_matrix(chain, q, dq), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(A.gravity(closed, q), A.gravity(chain, q), rtol=1e-13, atol=1e-13)


def test_eq51_hand_value():
    arm = A.two_link_arm([0.5, 0.5], [1.0, 1.0], 9.81)
    m = A.mass_matrix(arm, np.zeros(2))
    assert m.tolist() == [[2.5, 1.0], [1.0, 0.5]]  # m1 l1^2 + m2 (l1^2 + l2^2 + 2 l1 l2), m2 (l2^2 + l1 l2), m2 l2^2
    assert A.gravity(arm, np.zeros(2)) == pytest.approx([1.5 * 9.81, 0.5 * 9.81])


def test_solve_matches_numpy():
    for n in (2, 3, 6):
        a = RNG.normal(size=(n, n))
        a = a @ a.T + n * np.eye(n)
        b = RNG.normal(size=n)
        assert solve(a, b) == pytest.approx(np.linalg.solve(a, b), rel=1e-10)


def drive(reading):
    p = validate_params("sim", {"drive.reading": reading})
    return plant_from_params(p).drive


def test_drive_matrices_eq8_readings():
    q = np.array([0.3, -0.2])
    arm = A.two_link_arm([0.5, 0.5], [1.0, 1.0], 9.81)
    m = A.mass_matrix(arm, q)
    for reading, damping in (("joint_side_damping", 0.01 * 6.0), ("literal", 6.0 / 0.01), ("rm_joint_side", 6.0)):
        d = drive(reading)
        m_bar, _, g_bar, _ = P.drive_terms(d, q, np.zeros(2))
        assert m_bar[0][0] == pytest.approx(0.01 * m[0][0] + 0.0025 / 0.01)
        assert m_bar[0][1] == pytest.approx(0.01 * m[0][1])
        # C(q, 0) = 0, only R_m is left: C_bar dq = damping dq
        assert P.drive_terms(d, q, np.array([1.0, 0.0]))[1][0] == pytest.approx(damping, rel=1e-3)
        assert P.two_link_damping_matrix(d, q, np.zeros(2))[0, 0] == pytest.approx(damping)
        assert g_bar == pytest.approx([0.01 * g for g in A.gravity(arm, q)])


def test_saturation_and_unexecuted_torque_eq9_eq10():
    d = drive("joint_side_damping")
    assert P.saturate(d, np.array([25.0, -3.0])).tolist() == [20.0, -3.0]
    assert P.saturate(d, np.array([-20.0, -1e9])).tolist() == [-20.0, -20.0]
    assert P.saturate(d, np.array([np.nan, 5.0])).tolist() == [0.0, 5.0]
    tau = np.array([25.0, -3.0])
    assert P.unexecuted_torque(tau, P.saturate(d, tau)).tolist() == [5.0, 0.0]


def test_friction_eq2_sign_smoothing():
    d = drive("joint_side_damping")
    assert P.friction(d, np.array([0.0, 1.0])) == pytest.approx([0.0, 5.0 + 3.0 * math.tanh(1.0 / 1e-3)])
    exact = validate_params("sim", {"friction.sign_smoothing": 0.0})
    assert P.friction(plant_from_params(exact).drive, np.array([-0.5, 0.0])).tolist() == [-2.5 - 3.0, 0.0]


def test_eq11_identity_with_table5_and_saturation():
    """M_bar ddq + C_bar dq + G_bar = tau - mu tau_f + f for the command tau (our sign of tau_n)."""
    sc = load_scenario(config("step_table5.yaml"))
    plant = sc.plant
    q, dq, t = np.array([0.4, -0.3]), np.array([1.2, -0.7]), 1.3
    tau = np.array([35.0, -4.0])  # joint 1 is beyond +20
    tau_s = P.saturate(plant.drive, tau)
    ddq = P.plant_acceleration(plant, t, q, dq, tau_s)
    f = P.lumped_disturbance(P.external_disturbance(plant, t, q, dq, ddq), tau, tau_s)
    d = plant.drive
    m_bar, c_bar_dq, g_bar, _ = P.drive_terms(d, q, dq)
    lhs = m_bar @ ddq + c_bar_dq + g_bar
    rhs = tau - 0.01 * P.friction(d, dq) + f
    assert lhs == pytest.approx(rhs, rel=1e-10, abs=1e-12)
    assert f[0] < -14.0  # carries -tau_n = -15


def test_table5_gravity_readings_differ():
    base = validate_params("sim", {"errors.gravity_scale": 0.2})
    lit = validate_params("sim", {"errors.gravity_scale": 0.2, "errors.gravity_reading": "literal_inertia"})
    q, dq = np.array([0.3, 0.2]), np.zeros(2)
    fa = P.external_disturbance(plant_from_params(base), 0.0, q, dq, np.zeros(2))
    fb = P.external_disturbance(plant_from_params(lit), 0.0, q, dq, np.zeros(2))
    arm = A.two_link_arm([0.5, 0.5], [1.0, 1.0], 9.81)
    assert fa == pytest.approx([-0.01 * 0.2 * g for g in A.gravity(arm, q)])
    assert fb == pytest.approx([-0.01 * 0.2 * sum(r) for r in A.mass_matrix(arm, q)])


def test_literal_reading_cannot_move_the_arm():
    """eq. 8 as printed: R_m/mu = 600 N*m*s/rad; +-20 N*m moves the arm at most 20/600 rad/s."""
    sc = load_scenario(config("step.yaml"), {"sim": {"drive.reading": "literal"},
                                             "controller": {"drive.reading": "literal"}})
    r = simulate(sc, "blf_anbg", duration=1.0)
    assert np.max(np.abs(r.dq)) <= 20.0 / 600.0 + 1e-9
    assert np.max(r.q) < 0.05  # the unit step is nowhere near reached
    ok = simulate(load_scenario(config("step.yaml")), "blf_anbg", duration=1.0)
    assert np.max(ok.q) > 0.9  # the default reading reaches it


def test_rm_joint_side_reading_equals_the_motor_damping_workaround():
    """drive.reading rm_joint_side (C_bar = mu C + R_m) is joint_side_damping with R_m / mu as motor_damping."""
    named = {"drive.reading": "rm_joint_side"}
    magic = {"drive.reading": "joint_side_damping", "drive.motor_damping": [6.0 / 0.01, 6.0 / 0.01]}
    a, b = drive_of(named), drive_of(magic)
    assert (a.damping_gain * a.motor_damping).tolist() == pytest.approx((b.damping_gain * b.motor_damping).tolist(),
                                                                        rel=1e-15)
    assert (a.damping_gain * a.motor_damping).tolist() == pytest.approx([6.0, 6.0], rel=1e-15)
    runs = [simulate(load_scenario(config("step.yaml"), {"sim": o, "controller": o}), "blf_anbg", duration=0.1)
            for o in (named, magic)]
    for series in ("q", "dq", "tau_sat"):
        np.testing.assert_allclose(getattr(runs[0], series), getattr(runs[1], series), rtol=1e-9, atol=1e-12)
    other = {"drive.reading": "joint_side_damping"}
    default = simulate(load_scenario(config("step.yaml"), {"sim": other, "controller": other}), "blf_anbg",
                       duration=0.1)
    assert not np.allclose(default.q, runs[0].q)  # 100x the damping of joint_side_damping: a different run


def drive_of(values):
    return plant_from_params(validate_params("sim", values)).drive
