"""The fused 2-DOF fast paths (fastpath_control.py) against the readable path.

The fast path is written to perform the readable path's floating-point
operations in the same order, so the checks here ask for equal bits, not
merely close values: every closed loop below is compared series by series
bit for bit after first checking the documented contract (1e-12 relative and
absolute).  A failure of the exact check with the contract still holding means
an operation was reordered in one of the two paths; mirror the change.
"""

import copy
import math
import os
import random
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from blfanbg_ros.core.controllers import ControlOutput, Diagnostics, make_controller
from blfanbg_ros.core.fastpath import two_link_dynamics
from blfanbg_ros.core.fastpath_control import (SUPPORTED, FastController, fast_plant_advance, fast_rk4_two_link,
                                          make_fast_controller, make_fast_sampler)
from blfanbg_ros.core.integrator import rk4_step
from blfanbg_ros.core.plant import plant_from_params
from blfanbg_ros.core.references import BoundsSample, RefSample
from blfanbg_ros.core.schema import validate_params
from blfanbg_ros.core.simulation import ControllerRunner, PlantRunner, load_scenario

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = ["step", "periodic", "step_table5", "periodic_table5"]
STEPS = 3000  # 0.3 s at dt = 1e-4
DIAG_FIELDS = ("tau", "e1", "de1", "e2", "dk1", "dk2", "k_bar", "zeta", "barrier_margin", "f_hat")


def scenario(name, sim=None, controller=None):
    over = None
    if sim or controller:
        over = {"sim": dict(sim or {}), "controller": dict(controller or {})}
    return load_scenario(os.path.join(ROOT, "config", f"{name}.yaml"), over)


def same(a, b):
    """Bitwise-equal floats (so 0.0 and -0.0 differ), with any nan equal to any nan."""
    if a != a or b != b:
        return a != a and b != b
    return struct.pack("<d", a) == struct.pack("<d", b)


def same_list(a, b):
    return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))


def assert_same_output(o1: ControlOutput, o2: ControlOutput, where=""):
    assert type(o2) is ControlOutput and type(o2.diag) is Diagnostics
    assert same_list(o1.tau_sat, o2.tau_sat), (where, "tau_sat", o1.tau_sat, o2.tau_sat)
    for f in DIAG_FIELDS:
        assert same_list(getattr(o1.diag, f), getattr(o2.diag, f)), (where, f, getattr(o1.diag, f), getattr(o2.diag, f))
    assert o1.diag.breached == o2.diag.breached, (where, "breached")
    assert o1.diag.fault == o2.diag.fault, (where, "fault", o1.diag.fault, o2.diag.fault)


class ReadablePlant:
    """PlantRunner.advance on the shipped readable-controller path: saturate, rk4_step over
    fastpath.two_link_dynamics, Plant.external_disturbance; independent of how simulation.py is wired."""

    def __init__(self, sc):
        self.plant, self.dt = sc.plant, sc.dt
        self.f = two_link_dynamics(sc.plant)
        self.x = list(sc.sim["initial.position"]) + list(sc.sim["initial.velocity"])
        self.k = 0

    def advance(self, tau_cmd):
        t, x = self.k * self.dt, self.x
        tau_s = self.plant.drive.saturate(tau_cmd)
        self.x, k1 = rk4_step(self.f, t, x, tau_s, self.dt)
        self.k += 1
        return tau_s, self.plant.external_disturbance(t, x[:2], x[2:], k1[2:])


def run_pair(sc, name, steps=STEPS, fast_plant=False):
    """The readable controller, samplers and plant against the fast controller on simulation's runners.

    ``fast_plant`` replaces the runners' sampler and plant period by fastpath_control's, whatever
    simulation.py wires in.  Returns both recordings and both controllers.
    """
    read = make_controller(sc.controller, name)
    fast = make_fast_controller(sc.controller, name)
    assert isinstance(fast, FastController)
    plant_r = ReadablePlant(sc)
    c_fast = ControllerRunner(sc.controller, name, controller=fast)
    p_fast = PlantRunner(sc.sim, sc.plant)
    sample = make_fast_sampler(c_fast.reference, c_fast.bounds) if fast_plant else None
    advance = fast_plant_advance(sc.plant) if fast_plant else None
    keys = ("x", "tau_sat", "tau_s", "f_ext", "f_hat", "dk1", "dk2", "tau", "e2", "zeta")
    rec = {"read": {k: [] for k in keys}, "fast": {k: [] for k in keys}}
    for _ in range(steps):
        t = plant_r.k * plant_r.dt
        o1 = read.step(t, plant_r.x[:2], plant_r.x[2:], sc.reference.sample(t), sc.bounds.sample(t))
        if fast_plant:
            ref, bnd = sample(p_fast.t)
            o2 = fast.step(p_fast.t, p_fast.q, p_fast.dq, ref, bnd)
        else:
            _, _, o2 = c_fast.compute(p_fast.t, p_fast.q, p_fast.dq)
        assert o1.diag.fault == o2.diag.fault
        ts1, fe1 = plant_r.advance(o1.tau_sat)
        if fast_plant:
            p_fast.x, ts2, fe2 = advance(p_fast.t, p_fast.x, o2.tau_sat, p_fast.dt)
            p_fast.k += 1
        else:
            ts2, fe2 = p_fast.advance(o2.tau_sat)
        for key, pr, o, ts, fe in (("read", plant_r, o1, ts1, fe1), ("fast", p_fast, o2, ts2, fe2)):
            r = rec[key]
            r["x"].append(list(pr.x))
            r["tau_sat"].append(o.tau_sat)
            r["tau_s"].append(ts)
            r["f_ext"].append(fe)
            for f in ("f_hat", "dk1", "dk2", "tau", "e2", "zeta"):
                r[f].append(getattr(o.diag, f))
    return rec, read, fast


def assert_same_recordings(rec, where):
    for key in rec["read"]:
        a = np.asarray(rec["read"][key], dtype=float)
        b = np.asarray(rec["fast"][key], dtype=float)
        assert a.shape == b.shape
        assert np.all(np.isfinite(a)), (where, key)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12, err_msg=f"{where}: {key} (contract)")
        assert np.array_equal(a, b), (where, key, "equal within 1e-12 but not exactly: an operation was reordered",
                                      float(np.max(np.abs(a - b))))
        assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), (where, key, "a zero differs in sign")


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("name", SUPPORTED)
def test_closed_loop_matches_readable_path(config, name):
    sc = scenario(config)
    rec, read, fast = run_pair(sc, name)
    assert_same_recordings(rec, f"{config}/{name}")
    assert fast.name == read.name and fast.n == read.n == 2
    if hasattr(read, "weights"):
        assert fast.weights == read.weights


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("name", ["blf_anbg", "smc"])
def test_all_fast_closed_loop_matches_readable_path(config, name):
    """Fast controller + fast sampler + fused RK4 against the readable controller + PlantRunner."""
    rec, read, fast = run_pair(scenario(config), name, fast_plant=True)
    assert_same_recordings(rec, f"{config}/{name} all fast")


VARIANTS = [
    ({}, {"controller.e2_rate": "model"}),
    ({}, {"controller.x2d_rate": "backward_difference"}),
    ({}, {"controller.e2_rate": "model", "controller.x2d_rate": "backward_difference"}),
    ({}, {"network.weight_limit": 5e-4}),            # the projection binds within 0.3 s
    ({}, {"network.weight_limit": 0.0, "network.psi": 1e4}),  # no projection
    ({}, {"network.leakage": 20.0}),
    ({}, {"network.leakage": 5.0, "network.weight_limit": 0.0}),
    ({}, {"network.centers": [0.0, 0.4, 1.0], "network.widths": [0.5, 1.0, 3.0], "network.initial_weight": 0.3}),
    ({}, {"blf.barrier_floor": 0.3, "blf.a": 5.0}),
    ({"friction.sign_smoothing": 0.0}, {"friction.sign_smoothing": 0.0}),
    ({"drive.reading": "literal"}, {"drive.reading": "literal"}),
    ({}, {"torque.min": [-1e6, -1e6], "torque.max": [1e6, 1e6]}),
    ({}, {"backstepping.preset": "small", "smc.boundary_layer": 0.05}),
    ({}, {"backstepping.preset": "custom"}),
]


@pytest.mark.parametrize("sim,ctl", VARIANTS, ids=[",".join(f"{k}={v}" for k, v in {**s, **c}.items())[:60]
                                                    for s, c in VARIANTS])
@pytest.mark.parametrize("name", SUPPORTED)
def test_option_variants_match_readable_path(sim, ctl, name):
    sc = scenario("periodic_table5", sim, ctl)
    rec, read, fast = run_pair(sc, name, steps=1500)
    assert_same_recordings(rec, f"{name} {sim} {ctl}")
    if hasattr(read, "weights"):
        assert fast.weights == read.weights


def test_projection_binds_in_the_weight_limit_variant():
    """Make sure the weight_limit variant above exercises the projection."""
    sc = scenario("periodic_table5", None, {"network.weight_limit": 5e-4})
    _, read, fast = run_pair(sc, "blf_anbg", steps=1500)
    assert max(abs(w) for row in fast.weights for w in row) == 5e-4
    assert fast.weights == read.weights


def test_literal_gravity_reading_plant():
    sc = scenario("step_table5", {"errors.gravity_reading": "literal_inertia"})
    rec, _, _ = run_pair(sc, "blf_anbg", steps=1000, fast_plant=True)
    assert_same_recordings(rec, "literal_inertia plant")


# --------------------------------------------------------------------- random inputs, faults

PARAMS = validate_params("controller", {})
anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(min_value=-1e3, max_value=1e3),
                     st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324]))
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


def pair(elem):
    return st.lists(elem, min_size=2, max_size=2)


@pytest.mark.parametrize("name", SUPPORTED)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(t=anything, q=pair(anything), dq=pair(anything), xd=pair(anything), dxd=pair(anything), ddxd=pair(anything),
       lo=pair(anything), dlo=pair(anything), hi=pair(anything), dhi=pair(anything), steps=st.integers(1, 3))
def test_random_inputs_give_the_readable_outputs_and_faults(name, t, q, dq, xd, dxd, ddxd, lo, dlo, hi, dhi, steps):
    read = make_controller(PARAMS, name)
    fast = make_fast_controller(PARAMS, name)
    ref = RefSample(xd, dxd, ddxd)
    bnd = BoundsSample(lo, dlo, hi, dhi)
    good_ref = RefSample([0.2, -0.1], [0.0, 0.1], [0.0, 0.0])
    good_bnd = BoundsSample([-1.0, -1.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0])
    for k in range(steps):  # a good sample first and between, so the memories (e2, x2d, tau) are live
        o1 = read.step(0.0, [0.1, 0.05], [0.3, -0.2], good_ref, good_bnd)
        o2 = fast.step(0.0, [0.1, 0.05], [0.3, -0.2], good_ref, good_bnd)
        assert_same_output(o1, o2, "good")
        o1 = read.step(t, list(q), list(dq), ref, bnd)
        o2 = fast.step(t, list(q), list(dq), ref, bnd)
        assert_same_output(o1, o2, f"random step {k}")
        assert all(math.isfinite(v) and -20.0 <= v <= 20.0 for v in o2.tau_sat)
    if hasattr(read, "weights"):
        assert len(fast.weights) == len(read.weights)
        assert all(same_list(a, b) for a, b in zip(read.weights, fast.weights))
    if not all(math.isfinite(v) for v in [t] + q + dq + xd + dxd + ddxd + lo + dlo + hi + dhi):
        assert o2.diag.fault == "non-finite input"


@pytest.mark.parametrize("name", SUPPORTED)
@settings(max_examples=100, deadline=None)
@given(t=anything, q=pair(anything), dq=pair(anything), xd=pair(finite), lo=pair(finite))
def test_any_state_gives_finite_saturated_torque(name, t, q, dq, xd, lo):
    ctl = make_fast_controller(PARAMS, name)
    ref = RefSample(xd, [0.0, 0.0], [0.0, 0.0])
    bnd = BoundsSample(lo, [0.0, 0.0], [v + 1.0 for v in lo], [0.0, 0.0])
    before = copy.deepcopy(ctl.weights)
    for _ in range(3):
        out = ctl.step(t, q, dq, ref, bnd)
        assert all(math.isfinite(v) and -20.0 <= v <= 20.0 for v in out.tau_sat)
        assert all(math.isfinite(v) for v in out.diag.f_hat)
    if out.diag.fault in ("non-finite input", "numeric error"):
        assert ctl.weights == before
    for row in ctl.weights:
        assert all(math.isfinite(w) and abs(w) <= 100.0 for w in row)


@pytest.mark.parametrize("name", SUPPORTED)
def test_fault_paths_match(name):
    read, fast = make_controller(PARAMS, name), make_fast_controller(PARAMS, name)
    ref = RefSample([1.0, 1.0], [0.0, 0.0], [0.0, 0.0])
    bnd = BoundsSample([-0.3, -0.3], [0.0, 0.0], [1.5, 1.5], [0.0, 0.0])
    cases = [
        (0.0, [math.nan, 0.0], [0.0, 0.0], ref, bnd),                       # non-finite input
        (math.inf, [0.0, 0.0], [0.0, 0.0], ref, bnd),
        (0.0, [0.0, 0.0], [0.0, 0.0], ref, BoundsSample([-0.3, -0.3], [0.0, math.nan], [1.5, 1.5], [0.0, 0.0])),
        (0.0, [1e308, 1e308], [0.0, 0.0], ref, bnd),                        # cos(inf): numeric error
        (0.0, [1e300, -1e300], [1e300, 1e300], ref, bnd),                   # overflowed command
        (0.0, [1.5, 1.7], [0.0, 0.0], ref, bnd),                            # at / beyond the barrier
        (0.0, [1e308, 0.0], [0.0, 0.0], RefSample([-1e308, 0.0], [0.0, 0.0], [0.0, 0.0]), bnd),  # e1 = inf
        (1e308, [0.1, 0.1], [1e308, -1e308], ref, bnd),                     # the input sum overflows
    ]
    faults = set()
    for k, (t, q, dq, r, b) in enumerate(cases):
        o1, o2 = read.step(t, q, dq, r, b), fast.step(t, q, dq, r, b)
        assert_same_output(o1, o2, f"case {k}")
        faults.add(o2.diag.fault)
        o1 = read.step(0.0, [0.1, 0.2], [0.0, 0.0], ref, bnd)  # and the memories agree afterwards
        o2 = fast.step(0.0, [0.1, 0.2], [0.0, 0.0], ref, bnd)
        assert_same_output(o1, o2, f"after case {k}")
    assert {"non-finite input", "numeric error"} <= faults


def test_zero_division_is_a_numeric_error_in_both():
    """A barrier floor that underflows to 0 makes eq. 33 divide by zero on a breach."""
    p = validate_params("controller", {"blf.barrier_floor": 1e-310})
    read, fast = make_controller(p, "blf_anbg"), make_fast_controller(p, "blf_anbg")
    ref = RefSample([0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    bnd = BoundsSample([-1e-10, -1.0], [0.0, 0.0], [1e-10, 1.0], [0.0, 0.0])
    o1 = read.step(0.0, [1e-3, 0.0], [0.0, 0.0], ref, bnd)
    o2 = fast.step(0.0, [1e-3, 0.0], [0.0, 0.0], ref, bnd)
    assert o1.diag.fault == "numeric error"
    assert_same_output(o1, o2)


# --------------------------------------------------------------------- interface

def test_reset_network_and_reset():
    sc = scenario("periodic_table5", None, {"network.initial_weight": 0.25})
    rec, read, fast = run_pair(sc, "blf_anbg", steps=500)
    assert fast.weights == read.weights and fast.weights != [[0.25, 0.25]] * 5
    read.reset_network()
    fast.reset_network()
    assert fast.weights == read.weights == [[0.25, 0.25]] * 5
    # the memories (e2, x2d, tau) survive reset_network but not reset
    ref = RefSample([0.5, 0.5], [0.1, 0.0], [0.0, 0.0])
    bnd = BoundsSample([-1.0, -1.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0])
    assert_same_output(read.step(0.1, [0.2, 0.1], [0.0, 0.3], ref, bnd), fast.step(0.1, [0.2, 0.1], [0.0, 0.3], ref, bnd))
    read.reset()
    fast.reset()
    assert fast.weights == read.weights == [[0.25, 0.25]] * 5
    for k in range(5):
        assert_same_output(read.step(0.1, [0.2, 0.1], [0.0, 0.3], ref, bnd),
                           fast.step(0.1, [0.2, 0.1], [0.0, 0.3], ref, bnd), f"after reset {k}")


def test_interface_and_weight_assignment():
    fast = make_fast_controller(PARAMS, "blf_anbg")
    read = make_controller(PARAMS, "blf_anbg")
    assert fast.name == "blf_anbg" and fast.n == 2 and fast.params is PARAMS
    assert fast.drive.tau_max == read.drive.tau_max and type(fast.drive.arm) is type(read.drive.arm)
    assert fast.weights == read.weights
    w = [[0.1 * k, -0.1 * k] for k in range(5)]
    fast.weights = w
    read.weights = [list(r) for r in w]
    ref = RefSample([0.5, 0.5], [0.1, 0.0], [0.0, 0.0])
    bnd = BoundsSample([-1.0, -1.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0])
    assert_same_output(read.step(0.0, [0.2, 0.1], [0.0, 0.3], ref, bnd), fast.step(0.0, [0.2, 0.1], [0.0, 0.3], ref, bnd))
    assert fast.weights == read.weights
    with pytest.raises(ValueError):
        fast.weights = [[0.0, 0.0]]
    with pytest.raises(ValueError):
        fast.weights = [[math.inf, 0.0]] * 5
    assert make_fast_controller(PARAMS, "backstepping").name == "backstepping_big"
    assert make_fast_controller(PARAMS, "pd_gravity").weights == []


def test_not_applicable_gives_none():
    chain = validate_params("controller", {"arm.model": "planar_chain"})
    assert make_fast_controller(chain, "blf_anbg") is None
    assert make_fast_controller(PARAMS, "no_such_controller") is None
    odd = dict(PARAMS, **{"controller.e2_rate": "some_future_option"})
    assert make_fast_controller(odd, "blf_anbg") is None
    assert make_fast_controller(dict(PARAMS, **{"network.widths": [1e200] * 5}), "blf_anbg") is None
    assert make_fast_controller(PARAMS).name == PARAMS["controller.type"]


# --------------------------------------------------------------------- plant and reference

def random_states(rng, k):
    return [[rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-20, 20), rng.uniform(-20, 20)] for _ in range(k)]


PLANT_VARIANTS = [("step", {}), ("step_table5", {}), ("periodic_table5", {}),
                  ("step_table5", {"errors.gravity_reading": "literal_inertia"}),
                  ("step_table5", {"friction.sign_smoothing": 0.0}),
                  ("step", {"drive.reading": "literal", "friction.sign_smoothing": 0.0}),
                  ("step", {"load.amplitude": [3.0, 0.0]}),
                  ("step", {"measurement.amplitude": [0.0, 0.2]})]


@pytest.mark.parametrize("config,sim", PLANT_VARIANTS)
def test_fused_rk4_equals_rk4_over_the_fused_dynamics(config, sim):
    sc = scenario(config, sim)
    plant = sc.plant
    fast = fast_rk4_two_link(plant)
    f = two_link_dynamics(plant)
    rng = random.Random(7)
    for x in random_states(rng, 300):
        t = rng.uniform(0.0, 20.0)
        u = [rng.uniform(-25, 25), rng.uniform(-25, 25)]
        dt = rng.choice([1e-4, 1e-3, 5e-5])
        x1, k1 = rk4_step(f, t, x, u, dt)
        x2, k2 = fast(t, x, u, dt)
        assert same_list(x1, x2) and same_list(k1, k2)
        x3, k3 = rk4_step(plant.dynamics, t, x, u, dt)   # the readable Plant.dynamics: close, not equal
        np.testing.assert_allclose(x2, x3, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(k2, k3, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("config,sim", PLANT_VARIANTS + [("step_table5", {"errors.inertia_scale": 0.0}),
                                                        ("step_table5", {"errors.rotor_inertia_scale": 0.0,
                                                                         "errors.coriolis_scale": 0.0})])
def test_fast_plant_advance_equals_plant_runner(config, sim):
    """Saturation, RK4 and the plant's part of eq. 11's f, as PlantRunner.advance computes them."""
    sc = scenario(config, sim)
    runner = PlantRunner(sc.sim, sc.plant)
    advance = fast_plant_advance(sc.plant)
    rng = random.Random(11)
    for k, x in enumerate(random_states(rng, 300)):
        u = [rng.uniform(-30, 30), rng.choice([rng.uniform(-30, 30), math.nan, math.inf])]
        runner.x, runner.k = list(x), k
        tau_s, f_ext = runner.advance(u)
        x2, tau_s2, f_ext2 = advance(k * runner.dt, x, u, runner.dt)
        assert same_list(x2, runner.x) and same_list(tau_s2, tau_s) and same_list(f_ext2, f_ext)


def test_fused_rk4_not_for_a_chain():
    chain = plant_from_params(validate_params("sim", {"arm.model": "planar_chain"}))
    assert fast_rk4_two_link(chain) is None and fast_plant_advance(chain) is None


@pytest.mark.parametrize("config", CONFIGS + ["planar3_step"])
def test_fast_sampler_equals_the_readable_samplers(config):
    sc = scenario(config)
    sample = make_fast_sampler(sc.reference, sc.bounds)
    rng = random.Random(3)
    for t in [k * 1e-4 for k in range(2000)] + [rng.uniform(-1e3, 1e3) for _ in range(500)]:
        assert_same_samples(sample(t), (sc.reference.sample(t), sc.bounds.sample(t)))


def test_fast_sampler_several_components():
    sc = scenario("periodic", None, {"reference.amplitude": [0.5, 0.0, 0.2, 0.3], "reference.frequency": [1.0, 2.0, 3.0, 4.0],
                                      "reference.phase": [0.1, 0.2, 0.3, 0.4], "bounds.lower.amplitude": [0.0, 0.1]})
    sample = make_fast_sampler(sc.reference, sc.bounds)
    for k in range(3000):
        t = k * 3.7e-3
        assert_same_samples(sample(t), (sc.reference.sample(t), sc.bounds.sample(t)))


@pytest.mark.parametrize("name", SUPPORTED)
def test_adaptive_state_can_be_carried_to_a_rebuilt_controller(name):
    """The readable attribute names (weights, _e2_prev, _x2d_prev, _tau_prev) read and write the fast state."""
    sc = scenario("periodic_table5", None, {"controller.e2_rate": "model", "controller.x2d_rate": "backward_difference"})
    rec, read, fast = run_pair(sc, name, steps=300)
    attrs = fast.state_attributes
    assert attrs == (("weights", "_e2_prev", "_x2d_prev", "_tau_prev") if name.startswith("blf") else ())
    assert read.state_attributes == attrs
    assert fast.state_dict() == read.state_dict()
    retuned = make_fast_controller(sc.controller, name)
    readable_retuned = make_controller(sc.controller, name)
    retuned.load_state(fast.state_dict())
    readable_retuned.load_state(read.state_dict())
    ref = RefSample([0.5, 0.5], [0.1, 0.0], [0.0, 0.0])
    bnd = BoundsSample([-1.0, -1.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0])
    for k in range(3):
        o_fast = fast.step(0.1, [0.2, 0.1], [0.0, 0.3], ref, bnd)
        assert_same_output(o_fast, retuned.step(0.1, [0.2, 0.1], [0.0, 0.3], ref, bnd), f"carried {k}")
        assert_same_output(readable_retuned.step(0.1, [0.2, 0.1], [0.0, 0.3], ref, bnd), o_fast, f"readable {k}")
    if attrs:
        retuned._e2_prev = None
        assert retuned._e2_prev is None and retuned._x2d_prev is not None


def assert_same_samples(a, b):
    (ra, ba), (rb, bb) = a, b
    assert type(ra) is RefSample and type(ba) is BoundsSample
    for f in ("x_d", "dx_d", "ddx_d"):
        assert same_list(getattr(ra, f), getattr(rb, f)), f
    for f in ("y_min", "dy_min", "y_max", "dy_max"):
        assert same_list(getattr(ba, f), getattr(bb, f)), f
