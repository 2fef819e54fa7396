"""Core guards: any state in, a finite saturated torque out; weights stay bounded; barrier stays finite."""

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from blfanbg_ros.core import barrier
from blfanbg_ros.core.controllers import CONTROLLERS, make_controller
from blfanbg_ros.core.references import BoundsSample, RefSample
from blfanbg_ros.core.schema import load_params_file, validate_params
from blfanbg_ros.core.simulation import load_scenario, simulate

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PARAMS = validate_params("controller", {})
anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                     st.floats(min_value=-1e3, max_value=1e3))
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


PARAMS_BY_N = {2: PARAMS,
               3: load_params_file(os.path.join(ROOT, "config", "planar3_step.yaml"))["controller"]}


@pytest.mark.parametrize("n", sorted(PARAMS_BY_N))
@pytest.mark.parametrize("name", sorted(CONTROLLERS))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_state_gives_finite_saturated_torque(name, n, data):
    """n = 2 (the paper's arm, closed form) and n = 3 (a planar chain, recursive dynamics)."""
    def joints(elem):
        return data.draw(st.lists(elem, min_size=n, max_size=n))
    t, q, dq, xd, lo = data.draw(anything), joints(anything), joints(anything), joints(finite), joints(finite)
    ctl = make_controller(PARAMS_BY_N[n], name)
    ref = RefSample(xd, [0.0] * n, [0.0] * n)
    bnd = BoundsSample(lo, [0.0] * n, [v + 1.0 for v in lo], [0.0] * n)
    weights_before = [list(r) for r in (ctl.weights or [])]
    for _ in range(3):
        out = ctl.step(t, q, dq, ref, bnd)
        assert len(out.tau_sat) == n
        assert all(math.isfinite(v) for v in out.tau_sat)
        assert all(-20.0 <= v <= 20.0 for v in out.tau_sat)
        assert all(math.isfinite(v) for v in out.diag.f_hat)
    inputs_ok = all(math.isfinite(v) for v in [t] + q + dq)
    if not inputs_ok:
        assert out.diag.fault == "non-finite input"
    if out.diag.fault in ("non-finite input", "numeric error"):
        assert (ctl.weights or []) == weights_before  # a bad sample never touches the weights
    for row in (ctl.weights or []):
        assert all(math.isfinite(w) and abs(w) <= 100.0 for w in row)


def test_weight_projection_and_leakage():
    ref = RefSample([0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    bnd = BoundsSample([-1.0, -1.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0])
    base = {"reference.offset": [0.0, 0.0], "network.psi": 1e9, "network.centers": [0.0], "network.widths": [5.0]}
    limited = make_controller(validate_params("controller", dict(base, **{"network.weight_limit": 3.0})), "blf_anbg")
    free = make_controller(validate_params("controller", dict(base, **{"network.weight_limit": 0.0})), "blf_anbg")
    for k in range(50):
        limited.step(k * 1e-4, [0.5, -0.5], [2.0, -2.0], ref, bnd)
        free.step(k * 1e-4, [0.5, -0.5], [2.0, -2.0], ref, bnd)
    assert limited.weights[0] == [3.0, -3.0]        # projected onto the box
    assert abs(free.weights[0][0]) > 3.0            # without the guard it leaves it
    leaky = make_controller(validate_params("controller", dict(base, **{"network.psi": 10.0, "network.leakage": 50.0,
                                                                      "network.initial_weight": 1.0})), "blf_anbg")
    for k in range(200):
        leaky.step(k * 1e-4, [0.0, 0.0], [0.0, 0.0], ref, bnd)  # z = 0: only leakage acts
    assert 0.0 < leaky.weights[0][0] < math.exp(-10 * 50 * 0.02) * 1.01
    leaky.reset_network()
    assert leaky.weights == [[1.0, 1.0]]


def test_weight_limit_never_binds_in_paper_runs():
    r = simulate(load_scenario(os.path.join(ROOT, "config", "step_table5.yaml")), "blf_anbg", duration=1.0)
    assert np.max(np.abs(r.f_hat)) < 1.0


@pytest.mark.parametrize("e", [0.4999999, 0.5, 0.5000001, 3.0, -1.3, -50.0])
def test_barrier_terms_finite_at_and_beyond_the_bound(e):
    s = barrier.barrier_state(e, 1.0, 0.0, -0.3, 0.0, 1.5, 0.0, 1.0, 1e-6)
    assert math.isfinite(s.eta) and s.eta <= 1.0 / (1e-6 * min(s.y_a, s.y_b) ** 2) + 1e-9
    assert s.breached == (not -s.y_a < e < s.y_b)


def test_controller_near_bound_is_finite_and_reports_breach():
    ctl = make_controller(PARAMS, "blf_anbg")
    ref = RefSample([1.0, 1.0], [0.0, 0.0], [0.0, 0.0])
    bnd = BoundsSample([-0.3, -0.3], [0.0, 0.0], [1.5, 1.5], [0.0, 0.0])
    out = ctl.step(0.0, [1.5, 1.7], [0.0, 0.0], ref, bnd)  # joint 1 at y_max, joint 2 beyond it
    assert out.diag.breached and all(math.isfinite(v) for v in out.tau_sat)
    assert out.tau_sat == [-20.0, -20.0]
