"""The simulator node on the MuJoCo plant (plant.backend: mujoco) in lockstep with the controller node."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import config
from ros_probe import Probe, ros_args, stop, wait_exit

from blfanbg_ros.core.run_series import load_series
from blfanbg_ros.core.simulation import load_scenario, simulate

DURATION = 0.05  # s, 500 lockstep steps


@pytest.fixture
def probe(ros_env):
    with Probe() as p:
        yield p


def test_sim_node_on_mujoco_equals_the_builtin_plant(ros_env, tmp_path):
    """MuJoCo integrates the same eq. 8 with the same RK4 step (test/plants/test_mujoco_plant.py derives the
    1e-10 rad bound: rounding only), so the node's run equals blfanbg simulate on the builtin plant to it."""
    cfg = config("step.yaml")
    sim_file = str(tmp_path / "sim.npz")
    controller = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(cfg))
    sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(cfg, timing__duration=DURATION, output__series=sim_file,
                                                               plant__backend="mujoco"))
    rc, _, err = wait_exit(sim, timeout=120)
    assert rc == 0, err
    rc, _, cerr = stop(controller)
    assert rc == 0, cerr
    run = load_series(sim_file)
    offline = simulate(load_scenario(cfg), duration=DURATION)
    assert len(run["q"]) == len(offline.t)
    np.testing.assert_allclose(run["q"], offline.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(run["dq"], offline.dq, rtol=0, atol=1e-8)


def test_sim_node_on_mujoco_refuses_table5_at_run_time(ros_env, probe):
    """A Table 5 effect switched on while the MuJoCo backend runs is refused by the pre-set check, one line."""
    sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(config("step.yaml"), plant__backend="mujoco"))
    try:
        client = probe.parameter_client("blfanbg_sim", procs=[sim])
        result = probe.set_parameters(client, {"errors.inertia_scale": 0.2})
        assert not result.successful
        assert result.reason.startswith("plant.backend: mujoco does not model Table 5") and "\n" not in result.reason
        assert probe.set_parameters(client, {"torque.max": [15.0, 15.0]}).successful  # the rest still applies
    finally:
        stop(sim)
