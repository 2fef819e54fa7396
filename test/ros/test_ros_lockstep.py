"""Lockstep over real DDS equals the offline closed loop (simulation.simulate)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import config
from ros_probe import ros_args, stop, wait_exit

from blfanbg_ros.core.metrics import run_metrics
from blfanbg_ros.core.run_series import load_series, merge_series
from blfanbg_ros.core.simulation import load_scenario, simulate

DURATION = 0.2  # s of sim time: 2000 steps at dt = 1e-4 s


def run_lockstep(ros_env, tmp_path, name, duration, sim_extra=None, **extra):
    cfg = config(name)
    sim_file, ctrl_file = str(tmp_path / "sim.npz"), str(tmp_path / "ctrl.npz")
    controller = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(cfg, output__series=ctrl_file, **extra))
    sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(cfg, timing__duration=duration, output__series=sim_file,
                                                               **(sim_extra or {})))
    rc, _, err = wait_exit(sim, timeout=120)
    assert rc == 0, err
    assert "finished: " in err
    rc, _, cerr = stop(controller)
    assert rc == 0, cerr
    return load_series(sim_file), load_series(ctrl_file), err


@pytest.mark.parametrize("name", ["step.yaml", "periodic_table5.yaml", "planar3_step.yaml"])
def test_lockstep_trajectory_equals_simulate(ros_env, tmp_path, name):
    """The paper's step, the periodic reference with every Table 5 effect (time-varying bounds, loads,
    model errors, measurement disturbance), and a 3-link chain (the readable, n-joint path)."""
    sim, ctrl, log = run_lockstep(ros_env, tmp_path, name, DURATION)
    scenario = load_scenario(config(name))
    offline = simulate(scenario, duration=DURATION)
    steps = len(offline.t)
    assert list(sim["k"]) == list(range(steps))
    np.testing.assert_allclose(sim["q"], offline.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sim["dq"], offline.dq, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sim["tau_s"], offline.tau_sat, rtol=0, atol=1e-9)
    # the controller saw the same states: one more row for the final state, the rest equal
    assert list(ctrl["k"][:steps]) == list(range(steps))
    result = merge_series(sim, ctrl, scenario.name)
    for name in ("q_d", "y_min", "y_max", "tau", "dk1", "dk2", "zeta", "f_hat", "f_true"):
        np.testing.assert_allclose(getattr(result, name), getattr(offline, name), rtol=0, atol=1e-9, err_msg=name)
    assert result.extra["exact_join"]


SENSOR = {"sensor.encoder_counts": [4096.0], "sensor.velocity": "differenced", "sensor.position_noise": [2e-5, 1e-5],
          "sensor.velocity_noise": [1e-2], "sensor.seed": 11}


def test_lockstep_with_sensor_noise_equals_simulate_bit_for_bit(ros_env, tmp_path):
    """Encoder quantisation, differenced velocity and Gaussian noise on: the sim node measures, and so the
    controller computes, exactly what the offline loop does for the same seed; the series hold the true state."""
    sim, ctrl, _ = run_lockstep(ros_env, tmp_path, "step.yaml", 0.05,
                                sim_extra={k.replace(".", "__"): v for k, v in SENSOR.items()})
    scenario = load_scenario(config("step.yaml"), {"sim": SENSOR})
    offline = simulate(scenario, duration=0.05)
    assert np.array_equal(sim["q"], offline.q) and np.array_equal(sim["dq"], offline.dq)
    result = merge_series(sim, ctrl, scenario.name)
    for name in ("tau", "tau_sat", "dk1", "dk2", "zeta", "f_hat"):
        assert np.array_equal(getattr(result, name), getattr(offline, name)), name
    plain = simulate(load_scenario(config("step.yaml")), duration=0.05)
    assert not np.array_equal(plain.tau, offline.tau)  # the sensor changed what the controller saw


def test_bringup_metrics_equal_simulate(ros_env, tmp_path):
    out_json = tmp_path / "metrics.json"
    proc = ros_env.python("blfanbg_ros.cli.main", "bringup", config("step.yaml"), "--duration", "0.1",
                          "--json", str(out_json))
    rc, out, err = wait_exit(proc, timeout=120)
    assert rc == 0, err
    scenario = load_scenario(config("step.yaml"))
    c = scenario.controller
    offline = run_metrics(simulate(scenario, duration=0.1), c["metrics.steady_start"], c["metrics.jitter_window"])
    assert json.loads(out_json.read_text()) == json.loads(json.dumps(offline.as_dict()))
    assert "lockstep: 1000 steps" in out


@pytest.mark.parametrize("controller", ["backstepping", "smc"])
def test_lockstep_baselines_equal_simulate(ros_env, tmp_path, controller):
    sim, ctrl, _ = run_lockstep(ros_env, tmp_path, "step.yaml", 0.05, controller__type=controller)
    scenario = load_scenario(config("step.yaml"), {"controller": {"controller.type": controller}})
    offline = simulate(scenario, duration=0.05)
    np.testing.assert_allclose(sim["q"], offline.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sim["dq"], offline.dq, rtol=0, atol=1e-9)


def test_a_second_run_against_the_same_controller_is_identical(ros_env, tmp_path):
    """The controller resets its adaptive state when time starts again at 0 (a new simulator)."""
    cfg = config("step.yaml")
    controller = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(cfg))
    runs = []
    for i in range(2):
        path = str(tmp_path / f"sim{i}.npz")
        sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(cfg, timing__duration=0.05, output__series=path))
        rc, _, err = wait_exit(sim, timeout=120)
        assert rc == 0, err
        runs.append(load_series(path))
    rc, _, err = stop(controller)
    assert rc == 0, err
    assert "time went back from step 500 to 0" in err
    offline = simulate(load_scenario(cfg), duration=0.05)
    for run in runs:
        np.testing.assert_allclose(run["q"], offline.q, rtol=0, atol=1e-9)
        np.testing.assert_allclose(run["dq"], offline.dq, rtol=0, atol=1e-9)
