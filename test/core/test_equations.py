"""Each paper equation against an independent hand computation."""

import math

import numpy as np
import pytest

from blfanbg_ros.core import barrier
from blfanbg_ros.core import rbf
from blfanbg_ros.core import plant as P
from blfanbg_ros.core.gains import error_gain, rate_gain, smooth_switching_gain, switching
from blfanbg_ros.core.controllers import make_controller
from blfanbg_ros.core.references import BoundsSample, RefSample
from blfanbg_ros.core.schema import validate_params

ALPHA, BETA, DELTA, XI, ZETA, SIGMA = 1000.0, 0.5, 2000.0, 1800.0, 0.5, 0.5
GAINS = np.array([[ALPHA], [BETA], [DELTA], [XI], [ZETA], [SIGMA]])  # rows gains.ALPHA .. SIGMA, one joint


# ---------------------------------------------------------------- eqs 18-21: gain bounds and switching limits

def test_error_gain_hand_values():
    assert error_gain(0.0, ALPHA, BETA, DELTA) == DELTA
    # e = beta: arctan(1) = pi/4, so 2 alpha / pi * pi / 4 = alpha / 2
    assert error_gain(BETA, ALPHA, BETA, DELTA) == pytest.approx(DELTA + ALPHA / 2, rel=1e-15)
    assert error_gain(-BETA, ALPHA, BETA, DELTA) == pytest.approx(DELTA + ALPHA / 2, rel=1e-15)


def test_error_gain_bounds_and_monotone():
    e = np.linspace(-50, 50, 2001)
    k = np.array([error_gain(v, ALPHA, BETA, DELTA) for v in e])
    assert k.min() >= DELTA and k.max() < DELTA + ALPHA
    half = k[e >= 0]
    assert np.all(np.diff(half) >= 0)  # grows with |e|


def test_rate_gain_hand_values_and_bounds():
    assert rate_gain(0.0, XI, ZETA, DELTA) == DELTA
    assert rate_gain(ZETA, XI, ZETA, DELTA) == pytest.approx(DELTA - XI / 2, rel=1e-15)
    de = np.linspace(-1e3, 1e3, 4001)
    k = np.array([rate_gain(v, XI, ZETA, DELTA) for v in de])
    assert k.max() <= DELTA and k.min() > DELTA - XI > 0


def test_switching_function_limits():
    assert switching(0.0, SIGMA) == 0.0
    assert switching(SIGMA, SIGMA) == pytest.approx(1 - math.exp(-1), rel=1e-15)
    assert switching(20 * SIGMA, SIGMA) == pytest.approx(1.0, abs=1e-12)
    # at e = 0 eq. 21 is the rate gain alone; for |e| >> sigma it is the error gain alone
    assert smooth_switching_gain(0.0, 0.3, GAINS, 0) == rate_gain(0.3, XI, ZETA, DELTA)
    assert smooth_switching_gain(30.0, 0.3, GAINS, 0) == pytest.approx(error_gain(30.0, ALPHA, BETA, DELTA), rel=1e-9)


def test_smooth_gain_stays_in_union_of_ranges():
    rng = np.random.default_rng(0)
    for e, de in rng.normal(scale=2.0, size=(500, 2)):
        k = smooth_switching_gain(e, de, GAINS, 0)
        assert DELTA - XI < k < DELTA + ALPHA


# ---------------------------------------------------------------- eqs 22-33: the BLF transform

def test_barrier_widths_and_transform():
    y_a, dy_a, y_b, dy_b = barrier.barrier_widths(1.0, 0.2, -0.3, 0.1, 1.4, -0.05)
    assert (y_a, y_b) == pytest.approx((1.3, 0.4))
    assert (dy_a, dy_b) == pytest.approx((0.1, -0.25))
    assert barrier.transform(0.2, y_a, y_b) == pytest.approx(0.2 / 0.4)     # e > 0: zeta = e / y_b
    assert barrier.transform(-0.65, y_a, y_b) == pytest.approx(-0.5)        # e <= 0: zeta = e / y_a
    assert barrier.transform(0.0, y_a, y_b) == 0.0


def test_blf_value_and_lemma_1():
    for z in (-0.99, -0.5, 0.1, 0.7):
        v = barrier.blf_value(z)
        assert v == pytest.approx(-0.5 * math.log(1 - z * z))
        assert 2 * v < z * z / (1 - z * z)  # Lemma 1


def test_eta_is_blf_gradient_over_e():
    """eta e1 = dV1/de1 for fixed widths: check against a central difference of eq. 28."""
    y_a, y_b = 1.2, 0.5
    for e in (-0.9, -0.3, 0.1, 0.45):
        def v(x):
            return barrier.blf_value(barrier.transform(x, y_a, y_b))
        h = 1e-6
        grad = (v(e + h) - v(e - h)) / (2 * h)
        assert barrier.eta_coefficient(e, y_a, y_b) * e == pytest.approx(grad, rel=1e-6)


def test_k_bar_hand_value():
    assert barrier.k_bar(2.0, 0.6, 0.5, -0.2, 1.0) == pytest.approx(math.sqrt(0.3 ** 2 + 0.4 ** 2) + 1.0)


def test_barrier_guard_stays_finite_outside():
    s = barrier.barrier_state(0.7, 1.0, 0.0, -0.3, 0.0, 1.5, 0.0, 1.0)  # e = 0.7 > y_b = 0.5
    assert s.breached and math.isfinite(s.eta) and math.isfinite(s.zeta)
    s = barrier.barrier_state(0.1, 2.0, 0.0, -0.3, 0.0, 1.5, 0.0, 1.0)  # reference above y_max
    assert s.breached and math.isfinite(s.eta) and math.isfinite(s.k_bar)


# ---------------------------------------------------------------- eq. 37: Lyapunov equation

@pytest.mark.parametrize("a,b,q1,q2", [(5.4e5, 2270.0, 60.0, 60.0), (2.0, 3.0, 1.0, 5.0), (100.0, 0.5, 7.0, 0.1)])
def test_lyapunov_residual_and_kronecker_solution(a, b, q1, q2):
    p11, p12, p22 = rbf.lyapunov_2x2(a, b, q1, q2)
    P = np.array([[p11, p12], [p12, p22]])
    A = np.array([[0.0, 1.0], [-a, -b]])
    Q = np.diag([q1, q2])
    residual = P @ A + A.T @ P + Q
    assert np.max(np.abs(residual)) <= 1e-9 * max(1.0, np.max(np.abs(P)) * max(a, b))
    # independent: vec(PA + A'P) = (A' kron I + I kron A') vec(P)
    K = np.kron(A.T, np.eye(2)) + np.kron(np.eye(2), A.T)
    P_ref = np.linalg.solve(K, -Q.reshape(-1)).reshape(2, 2)
    assert P == pytest.approx(P_ref, rel=1e-8)
    assert np.all(np.linalg.eigvalsh(P) > 0)


# ---------------------------------------------------------------- eqs 15-17: the network

def test_activations_hand_value():
    h = rbf.activations(np.array([0.5, -0.5, 1.0, 0.0]), np.array([0.0, 1.0]), np.array([2.0, 1.0]))
    assert h[0] == pytest.approx(math.exp(-(0.25 + 0.25 + 1.0) / 4.0))
    assert h[1] == pytest.approx(math.exp(-(0.25 + 2.25 + 0.0 + 1.0) / 1.0))


def test_network_update_direction():
    """A positive unmodelled torque gives positive e1, de1, so w_hat (hence f_hat) must grow (eq. 17)."""
    p = validate_params("controller", {"reference.offset": [0.0, 0.0], "network.initial_weight": 0.0})
    ctl = make_controller(p, "blf_anbg")
    ref = RefSample([0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    bnd = BoundsSample([-1.0, -1.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0])
    before = ctl.network_estimate([0.01, 0.01], [0.1, 0.1])
    for k in range(10):
        ctl.step(k * 1e-4, [0.01, -0.01], [0.1, -0.1], ref, bnd)
    after = ctl.network_estimate([0.01, -0.01], [0.1, -0.1])
    assert before == [0.0, 0.0]
    assert after[0] > 0.0 and after[1] < 0.0
    # the no-network ablation never adapts
    gss = make_controller(p, "blf_gss")
    out = gss.step(0.0, [0.01, 0.01], [0.1, 0.1], ref, bnd)
    assert out.diag.f_hat == [0.0, 0.0]


# ---------------------------------------------------------------- eq. 34: the control law

def test_control_law_produces_eq34_acceleration():
    """Unsaturated, on the nominal plant, tau of eq. 34 yields ddq = -dk2 e2 + dx2d - eta e1 + M^-1 (-f_hat)."""
    p = validate_params("controller", {"torque.min": [-1e9, -1e9], "torque.max": [1e9, 1e9]})
    ctl = make_controller(p, "blf_gss")
    q, dq = [0.2, -0.1], [0.5, 0.3]
    ref = RefSample([0.25, 0.0], [0.1, -0.2], [0.05, 0.0])
    bnd = BoundsSample([-0.3, -0.3], [0.02, 0.0], [1.3, 1.3], [0.0, 0.01])
    out = ctl.step(0.0, q, dq, ref, bnd)
    d = out.diag
    qa, dqa = np.array(q), np.array(dq)
    m_bar, _, g_bar, tau_f = P.drive_terms(ctl.drive, qa, dqa)
    c_bar = P.two_link_damping_matrix(ctl.drive, qa, dqa)
    mu = ctl.drive.gear_ratio
    rhs = np.array(out.tau_sat) - c_bar @ dqa - g_bar - mu * tau_f
    ddq = np.linalg.solve(m_bar, rhs)
    expected = []
    for i in range(2):
        y_a = ref.x_d[i] - bnd.y_min[i]
        y_b = bnd.y_max[i] - ref.x_d[i]
        e = d.e1[i]
        eta = 1.0 / ((y_b if e > 0 else y_a) ** 2 - e ** 2)
        x2d = -(d.dk1[i] + d.k_bar[i]) * e + ref.dx_d[i]
        dx2d = ref.ddx_d[i] - (d.dk1[i] + d.k_bar[i]) * d.de1[i]
        expected.append(-d.dk2[i] * (dq[i] - x2d) + dx2d - eta * e)
    assert ddq == pytest.approx(expected, rel=1e-9)
