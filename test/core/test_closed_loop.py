"""Closed-loop behaviour with the default reading (shipped configs, nothing tuned)."""

import glob
import math
import os

import numpy as np
import pytest

from blfanbg_ros.core.controllers import CONTROLLERS
from blfanbg_ros.core.metrics import run_metrics
from blfanbg_ros.core.simulation import load_scenario, planar_chain_scenario, simulate

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PAPER = ["step", "periodic", "step_table5", "periodic_table5"]
UNSAT = {"torque.min": [-1e6, -1e6], "torque.max": [1e6, 1e6]}


def scenario(name, both=None, controller=None):
    over = None
    if both or controller:
        over = {"sim": dict(both or {}), "controller": dict(both or {}, **(controller or {}))}
    return load_scenario(os.path.join(ROOT, "config", f"{name}.yaml"), over)


@pytest.mark.parametrize("name", PAPER)
def test_blf_keeps_outputs_inside_constraints_when_unsaturated(name):
    """Section 4.2's guarantee, under its own assumption: the control law is applied in full."""
    r = simulate(scenario(name, UNSAT), "blf_anbg", duration=2.0)
    margin = np.minimum(r.q - r.y_min, r.y_max - r.q)
    assert np.all(margin > 0.0)
    assert np.all(np.abs(r.zeta) < 1.0)


SHIPPED = sorted(os.path.basename(p)[:-len(".yaml")] for p in glob.glob(os.path.join(ROOT, "config", "*.yaml")))


@pytest.mark.parametrize("name", SHIPPED)
def test_blf_anbg_keeps_the_constraints_on_every_shipped_config(name):
    """What a user runs first: every shipped config, as shipped, keeps BLF-ANBG inside its bounds (1 s; the
    planar chain left them at 0.24 s while it still read Table 1's R_m as joint_side_damping)."""
    sc = scenario(name)
    r = simulate(sc, "blf_anbg", duration=1.0)
    assert np.minimum(r.q - r.y_min, r.y_max - r.q).min() > 0.0, name


@pytest.mark.parametrize("name", PAPER)
@pytest.mark.parametrize("controller", ["smc", "pd_gravity", "blf_rate_gain"])
def test_baselines_stay_inside_constraints_at_20nm(name, controller):
    r = simulate(scenario(name), controller, duration=2.0)
    assert np.all(np.minimum(r.q - r.y_min, r.y_max - r.q) > 0.0)


@pytest.mark.parametrize("name", PAPER)
def test_saturation_breaks_the_barrier_guarantee_under_joint_side_damping(name):
    """The finding the report states under joint_side_damping (0.06 N*m*s/rad): at +-20 N*m, BLF-ANBG with Table 2
    gains overshoots through y_max.  If this starts failing, the report's Section 4.2 evidence must be revisited.
    """
    reading = {"drive.reading": "joint_side_damping"}
    r = simulate(scenario(name, reading), "blf_anbg", duration=1.0)
    assert np.min(r.y_max - r.q) < 0.0
    assert np.max(np.abs(r.tau_sat)) <= 20.0


@pytest.mark.parametrize("name", PAPER)
def test_blf_anbg_keeps_the_constraints_at_20nm_under_the_default_reading(name):
    """Under rm_joint_side (the default, 6 N*m*s/rad) the same saturated runs stay inside: the verdict the report
    prints with its reading."""
    r = simulate(scenario(name), "blf_anbg", duration=1.0)
    assert np.min(np.minimum(r.q - r.y_min, r.y_max - r.q)) > 0.0
    assert np.max(np.abs(r.tau_sat)) == pytest.approx(20.0)   # saturated all the same


def test_blf_anbg_rise_vs_big_gain_backstepping():
    sc = scenario("step")
    blf = run_metrics(simulate(sc, "blf_anbg", duration=2.0))
    big = run_metrics(simulate(scenario("step", controller={"backstepping.preset": "big"}), "backstepping",
                               duration=2.0))
    for a, b in zip(blf.joints, big.joints):
        assert a.rise_time_s == pytest.approx(b.rise_time_s, rel=0.05)
        assert a.overshoot_rad < b.overshoot_rad


def test_blf_anbg_settles_on_the_step():
    r = simulate(scenario("step"), "blf_anbg", duration=3.0)
    assert np.max(np.abs(r.e[r.t >= 2.0])) < 1e-4


@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
def test_three_link_chain_runs_every_controller(controller):
    sc = load_scenario(os.path.join(ROOT, "config", "planar3_step.yaml"))
    r = simulate(sc, controller, duration=0.3)
    assert r.q.shape == (3000, 3)
    for arr in (r.q, r.dq, r.tau, r.tau_sat, r.f_hat):
        assert np.all(np.isfinite(arr))
    assert np.all(np.abs(r.tau_sat) <= 20.0)
    assert np.max(np.abs(r.q[-1] - r.q[0])) > 0.05  # the arm moved toward the step
    m = run_metrics(r)
    assert len(m.joints) == 3


def test_six_link_chain_runs_blf_anbg():
    n = 6
    sc = planar_chain_scenario(n, os.path.join(ROOT, "config", "step.yaml"))
    r = simulate(sc, "blf_anbg", duration=0.05)
    assert r.q.shape[1] == n and np.all(np.isfinite(r.q))


def test_simulation_is_deterministic():
    a = simulate(scenario("periodic_table5"), "blf_anbg", duration=0.2)
    b = simulate(scenario("periodic_table5"), "blf_anbg", duration=0.2)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.f_hat, b.f_hat)


def test_simulate_into_a_reused_record_gives_the_same_run():
    """A sweep worker passes one record to run after run; each run must still be exactly its own."""
    from blfanbg_ros.core.simulation import SERIES
    steps = 2000
    out = np.full((len(SERIES), steps, 2), np.nan)
    for name in ("periodic_table5", "step"):  # the second overwrites the first's record
        fresh = simulate(scenario(name), "blf_anbg", duration=0.2)
        again = simulate(scenario(name), "blf_anbg", duration=0.2, out=out)
        assert np.shares_memory(again.q, out)
        for k in SERIES:
            assert np.array_equal(getattr(fresh, k), getattr(again, k)), k
    for bad in (np.empty((len(SERIES), steps + 1, 2)), np.empty((len(SERIES), steps, 2), dtype=np.float32),
                np.empty((len(SERIES), 2, steps)).transpose(0, 2, 1)):
        with pytest.raises(ValueError, match=r"^out: .*rule: a writeable C-contiguous float64 array of shape"):
            simulate(scenario("step"), "blf_anbg", duration=0.2, out=bad)


def test_a_run_in_chunks_for_progress_equals_one_call():
    """With a progress callback the loop runs chunk by chunk through one reused block (a shorter last one);
    the record must be the one-call record bit for bit, sensor noise and Table 5 effects included."""
    from blfanbg_ros.core.simulation import ClosedLoop
    noisy = {"sensor.position_noise": [1e-4, 1e-4], "sensor.encoder_counts": [4096.0, 4096.0],
             "sensor.velocity": "differenced", "sensor.seed": 3}
    sc = load_scenario(os.path.join(ROOT, "config", "periodic_table5.yaml"), {"sim": noisy})
    whole = ClosedLoop(sc, "blf_anbg").run(2500)
    seen = []
    chunked = ClosedLoop(sc, "blf_anbg").run(2500, progress=seen.append, chunk=700)
    assert seen == [700, 1400, 2100, 2500]
    assert np.array_equal(whole, chunked)
