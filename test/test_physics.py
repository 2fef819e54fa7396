"""Physics of the plant: energy, skew symmetry, eq. 51 vs the general chain, eqs 8-11."""

import math

import numpy as np
import pytest

from conftest import config

from blfanbg_ros.core.fastpath import dynamics_function
from blfanbg_ros.core.integrator import rk4_step
from blfanbg_ros.core.models import PlanarChain, TwoLinkArm, mat_vec, solve
from blfanbg_ros.core.plant import Disturbances, Drive, Plant, lumped_disturbance, unexecuted_torque
from blfanbg_ros.core.schema import validate_params
from blfanbg_ros.core.simulation import load_scenario, scenario_from_params, simulate
from blfanbg_ros.core.plant import plant_from_params

RNG = np.random.default_rng(1)


def arms():
    yield TwoLinkArm([0.5, 0.5], [1.0, 1.0], 9.81)
    yield PlanarChain([0.5, 0.5], [1.0, 1.0], 9.81)
    yield PlanarChain([0.5, 0.4, 0.3], [1.0, 0.8, 0.5], 9.81)
    yield PlanarChain([1.0, 0.8, 0.6, 0.4, 0.3, 0.2], [0.5, 0.4, 0.4, 0.3, 0.2, 0.1], 9.81)


def free_plant(arm):
    n = arm.n
    drive = Drive(arm, (1.0,) * n, (0.0,) * n, (0.0,) * n, "joint_side_damping", (0.0,) * n, (0.0,) * n, 0.0,
                  (-1.0,) * n, (1.0,) * n)
    return Plant(drive, Disturbances())


def test_energy_refuses_unequal_gear_ratios():
    arm = PlanarChain([0.5, 0.4, 0.3], [1.0, 0.8, 0.5], 9.81)
    drive = Drive(arm, (1.0, 0.5, 1.0), (0.0,) * 3, (0.0,) * 3, "joint_side_damping", (0.0,) * 3, (0.0,) * 3, 0.0,
                  (-1.0,) * 3, (1.0,) * 3)
    with pytest.raises(ValueError, match=r"drive.gear_ratio: \[1.0, 0.5, 1.0\], rule: energy\(\) needs one"):
        Plant(drive, Disturbances()).energy([0.0] * 3, [0.0] * 3)


@pytest.mark.parametrize("arm", list(arms()), ids=lambda a: f"{type(a).__name__}{a.n}")
def test_free_arm_conserves_energy(arm):
    plant = free_plant(arm)
    n = arm.n
    x = list(RNG.uniform(-1, 1, n)) + list(RNG.uniform(-1, 1, n))
    e0 = plant.energy(x[:n], x[n:])
    u = [0.0] * n
    for k in range(2000):  # 2 s at 1 ms
        x, _ = rk4_step(plant.dynamics, k * 1e-3, x, u, 1e-3)
    e1 = plant.energy(x[:n], x[n:])
    assert abs(e1 - e0) <= 1e-7 * max(1.0, abs(e0))
    assert max(abs(v) for v in x[n:]) > 0.1  # it really moved


@pytest.mark.parametrize("arm", list(arms()), ids=lambda a: f"{type(a).__name__}{a.n}")
def test_mdot_minus_2c_is_skew_symmetric(arm):
    n = arm.n
    for _ in range(5):
        q = RNG.uniform(-math.pi, math.pi, n)
        dq = RNG.uniform(-2, 2, n)
        h = 1e-6
        mdot = (np.array(arm.mass_matrix(q + h * dq)) - np.array(arm.mass_matrix(q - h * dq))) / (2 * h)
        nmat = mdot - 2 * np.array(arm.coriolis_matrix(q, dq))
        assert np.max(np.abs(nmat + nmat.T)) < 1e-6
        assert np.max(np.abs(nmat)) > 1e-3  # not trivially zero


@pytest.mark.parametrize("arm", list(arms()), ids=lambda a: f"{type(a).__name__}{a.n}")
def test_gravity_is_potential_gradient_and_mass_matrix_spd(arm):
    n = arm.n
    q = RNG.uniform(-math.pi, math.pi, n)
    h = 1e-6
    grad = [(arm.potential_energy(q + h * np.eye(n)[i]) - arm.potential_energy(q - h * np.eye(n)[i])) / (2 * h)
            for i in range(n)]
    assert arm.gravity(q) == pytest.approx(grad, rel=1e-6, abs=1e-8)
    m = np.array(arm.mass_matrix(q))
    assert np.allclose(m, m.T) and np.all(np.linalg.eigvalsh(m) > 0)


@pytest.mark.parametrize("arm", list(arms()), ids=lambda a: f"{type(a).__name__}{a.n}")
def test_mass_matrix_derivatives_match_finite_differences(arm):
    if not hasattr(arm, "mass_matrix_derivatives"):
        pytest.skip("closed-form arm")
    n, h = arm.n, 1e-6
    for _ in range(3):
        q = RNG.uniform(-math.pi, math.pi, n)
        dm = np.array(arm.mass_matrix_derivatives(q))
        for k in range(n):
            e = h * np.eye(n)[k]
            fd = (np.array(arm.mass_matrix(q + e)) - np.array(arm.mass_matrix(q - e))) / (2 * h)
            assert np.max(np.abs(dm[k] - fd)) < 1e-7, k


def test_planar_chain_equals_eq51():
    a, b = TwoLinkArm([0.5, 0.7], [1.0, 0.6], 9.81), PlanarChain([0.5, 0.7], [1.0, 0.6], 9.81)
    for _ in range(10):
        q, dq = RNG.uniform(-3, 3, 2), RNG.uniform(-3, 3, 2)
        assert np.allclose(a.mass_matrix(q), b.mass_matrix(q), rtol=1e-13, atol=1e-13)
        assert np.allclose(a.coriolis_matrix(q, dq), b.coriolis_matrix(q, dq), rtol=1e-13, atol=1e-13)
        assert np.allclose(a.gravity(q), b.gravity(q), rtol=1e-13, atol=1e-13)


def test_eq51_hand_value():
    arm = TwoLinkArm([0.5, 0.5], [1.0, 1.0], 9.81)
    m = arm.mass_matrix([0.0, 0.0])
    assert m == [[2.5, 1.0], [1.0, 0.5]]  # m1 l1^2 + m2 (l1^2 + l2^2 + 2 l1 l2), m2 (l2^2 + l1 l2), m2 l2^2
    assert arm.gravity([0.0, 0.0]) == pytest.approx([1.5 * 9.81, 0.5 * 9.81])


def test_solve_matches_numpy():
    for n in (2, 3, 6):
        a = RNG.normal(size=(n, n))
        a = a @ a.T + n * np.eye(n)
        b = RNG.normal(size=n)
        assert solve(a.tolist(), b.tolist()) == pytest.approx(np.linalg.solve(a, b).tolist(), rel=1e-10)


def drive(reading):
    p = validate_params("sim", {"drive.reading": reading})
    return plant_from_params(p).drive


def test_drive_matrices_eq8_readings():
    q, dq = [0.3, -0.2], [0.0, 0.0]
    arm = TwoLinkArm([0.5, 0.5], [1.0, 1.0], 9.81)
    m = arm.mass_matrix(q)
    for reading, damping in (("joint_side_damping", 0.01 * 6.0), ("literal", 6.0 / 0.01)):
        m_bar, c_bar, g_bar = drive(reading).matrices(q, dq)
        assert m_bar[0][0] == pytest.approx(0.01 * m[0][0] + 0.0025 / 0.01)
        assert m_bar[0][1] == pytest.approx(0.01 * m[0][1])
        assert c_bar[0][0] == pytest.approx(damping)  # C(q, 0) = 0, only R_m is left
        assert g_bar == pytest.approx([0.01 * g for g in arm.gravity(q)])


def test_saturation_and_unexecuted_torque_eq9_eq10():
    d = drive("joint_side_damping")
    assert d.saturate([25.0, -3.0]) == [20.0, -3.0]
    assert d.saturate([-20.0, -1e9]) == [-20.0, -20.0]
    assert unexecuted_torque([25.0, -3.0], d.saturate([25.0, -3.0])) == [5.0, 0.0]


def test_friction_eq2_sign_smoothing():
    d = drive("joint_side_damping")
    assert d.friction([0.0, 1.0]) == pytest.approx([0.0, 5.0 + 3.0 * math.tanh(1.0 / 1e-3)])
    exact = validate_params("sim", {"friction.sign_smoothing": 0.0})
    assert plant_from_params(exact).drive.friction([-0.5, 0.0]) == [-2.5 - 3.0, 0.0]


def test_eq11_identity_with_table5_and_saturation():
    """M_bar ddq + C_bar dq + G_bar = tau - mu tau_f + f for the command tau (our sign of tau_n)."""
    sc = load_scenario(config("step_table5.yaml"))
    plant = sc.plant
    q, dq, t = [0.4, -0.3], [1.2, -0.7], 1.3
    tau = [35.0, -4.0]  # joint 1 is beyond +20
    tau_s = plant.drive.saturate(tau)
    ddq = plant.acceleration(t, q, dq, tau_s)
    f = lumped_disturbance(plant.external_disturbance(t, q, dq, ddq), tau, tau_s)
    m_bar, c_bar, g_bar = plant.drive.matrices(q, dq)
    tau_f = plant.drive.friction(dq)
    lhs = np.array(mat_vec(m_bar, ddq)) + np.array(mat_vec(c_bar, dq)) + np.array(g_bar)
    rhs = np.array(tau) - 0.01 * np.array(tau_f) + np.array(f)
    assert lhs == pytest.approx(rhs, rel=1e-10, abs=1e-12)
    assert f[0] < -14.0  # carries -tau_n = -15


def test_table5_gravity_readings_differ():
    base = validate_params("sim", {"errors.gravity_scale": 0.2})
    lit = validate_params("sim", {"errors.gravity_scale": 0.2, "errors.gravity_reading": "literal_inertia"})
    q, dq = [0.3, 0.2], [0.0, 0.0]
    fa = plant_from_params(base).external_disturbance(0.0, q, dq, [0.0, 0.0])
    fb = plant_from_params(lit).external_disturbance(0.0, q, dq, [0.0, 0.0])
    arm = TwoLinkArm([0.5, 0.5], [1.0, 1.0], 9.81)
    assert fa == pytest.approx([-0.01 * 0.2 * g for g in arm.gravity(q)])
    assert fb == pytest.approx([-0.01 * 0.2 * sum(r) for r in arm.mass_matrix(q)])


def test_literal_reading_cannot_move_the_arm():
    """eq. 8 as printed: R_m/mu = 600 N*m*s/rad; +-20 N*m moves the arm at most 20/600 rad/s."""
    sc = load_scenario(config("step.yaml"), {"sim": {"drive.reading": "literal"},
                                             "controller": {"drive.reading": "literal"}})
    r = simulate(sc, "blf_anbg", duration=1.0)
    assert np.max(np.abs(r.dq)) <= 20.0 / 600.0 + 1e-9
    assert np.max(r.q) < 0.05  # the unit step is nowhere near reached
    ok = simulate(load_scenario(config("step.yaml")), "blf_anbg", duration=1.0)
    assert np.max(ok.q) > 0.9  # the default reading reaches it


@pytest.mark.parametrize("cfg", ["step.yaml", "step_table5.yaml", "periodic_table5.yaml"])
def test_fast_path_matches_readable_path(cfg):
    for reading in ("gravity", "literal_inertia"):
        sc = load_scenario(config(cfg), {"sim": {"errors.gravity_reading": reading, "friction.sign_smoothing": 0.01}})
        fast, slow = dynamics_function(sc.plant, True), dynamics_function(sc.plant, False)
        assert fast is not slow
        for _ in range(50):
            x = list(RNG.uniform(-2, 2, 4))
            u = list(RNG.uniform(-20, 20, 2))
            t = float(RNG.uniform(0, 10))
            assert fast(t, x, u) == pytest.approx(slow(t, x, u), rel=1e-12, abs=1e-12)
