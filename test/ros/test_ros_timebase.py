"""The controller's time base over real DDS: a paused lockstep simulator changes nothing (issue 12, item 7);
best-effort, wall-clock-stamped, reordered joint states with time_source stamps (issue 10, items 1 and 2)."""

from __future__ import annotations

import pytest
import os
import signal

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from conftest import config
from ros_probe import Probe, ros_args, stop, wait_exit

from blfanbg_ros.core import schema
from blfanbg_ros.core import topics
from blfanbg_ros.core.run_series import load_series, merge_series
from blfanbg_ros.core.simulation import ControllerRunner, load_scenario, simulate

CONTROLLER = "blfanbg_ros.ros.controller_node"
SIM = "blfanbg_ros.ros.sim_node"


def is_watchdog(cmd):
    return bool(cmd.layout.dim) and cmd.layout.dim[0].label == "watchdog"


def test_a_sigstopped_lockstep_simulator_resumes_bit_for_bit(ros_env, tmp_path):
    """SIGSTOP the sim mid-run until the controller's state watchdog (default state_timeout 0.5 s) has acted,
    SIGCONT it: the run equals the offline loop exactly (on main the difference quotients were dropped).

    blf_rate_gain schedules the surface-2 gain on the backward difference de2, so a dropped quotient changes
    the torque wherever the pause falls (with blf_anbg's switching gain only in some windows: the issue saw
    150 N*m at step 4392).  The controller's series (tau, dk2, e2, f_hat) are compared too.  The type is set
    in a params file: a ``-p`` override cannot beat the file's node block (rcl: node-specific wins)."""
    raw = yaml.safe_load(open(config("step.yaml"), encoding="utf-8"))
    raw["blfanbg_controller"]["ros__parameters"]["controller"]["type"] = "blf_rate_gain"
    cfg_file = tmp_path / "rate_gain.yaml"
    cfg_file.write_text(yaml.safe_dump(raw))
    cfg, duration = str(cfg_file), 1.0  # 10000 steps: the pause falls early, far from the end
    sim_file, ctrl_file = str(tmp_path / "sim.npz"), str(tmp_path / "ctrl.npz")
    assert schema.load_params_file(cfg)["controller"].get("state_timeout", 0.5) == 0.5
    with Probe() as probe:
        commands = probe.collect(Float64MultiArray, topics.COMMANDS)  # not /joint_states: the sim's only reader
        ctl = ros_env.python(CONTROLLER, *ros_args(cfg, output__series=ctrl_file))
        sim = ros_env.python(SIM, *ros_args(cfg, timing__duration=duration, output__series=sim_file))
        assert probe.spin_until(lambda: len(commands) > 200, 120, [ctl, sim]), "the loop did not run"
        os.killpg(sim.pid, signal.SIGSTOP)
        try:
            stopped_at = len(commands)
            assert probe.spin_until(lambda: any(is_watchdog(c) for c in commands[stopped_at:]), 20, [ctl]), \
                "the watchdog never acted"
        finally:
            os.killpg(sim.pid, signal.SIGCONT)
        rc, _, err = wait_exit(sim, timeout=120)
        assert rc == 0, err
        rc, _, cerr = stop(ctl)
    assert rc == 0, cerr
    assert "no valid /joint_states for" in cerr and "control resumed" in cerr  # the outage did happen
    offline = simulate(load_scenario(cfg), duration=duration)
    got = load_series(sim_file)
    steps = len(offline.t)
    assert list(got["k"]) == list(range(steps))
    assert stopped_at < steps
    np.testing.assert_array_equal(got["tau_s"], offline.tau_sat)  # bit for bit
    np.testing.assert_array_equal(got["q"], offline.q)
    np.testing.assert_array_equal(got["dq"], offline.dq)
    # and what the controller computed, unsaturated torque and rate gain included (a saturated torque would
    # hide a changed difference quotient from the plant)
    result = merge_series(got, load_series(ctrl_file), "step")
    for name in ("tau", "dk2", "e2", "f_hat"):
        np.testing.assert_array_equal(getattr(result, name), getattr(offline, name), err_msg=name)


WALL_NS = 1_800_000_000 * 1_000_000_000 + 123_456  # a wall-clock stamp


def test_best_effort_wall_clock_stamps_in_any_order_with_time_source_stamps(ros_env):
    """A sensor-data (best effort) publisher, joints in the broadcaster's order, stamps ~1.8e9 s, jittered and
    with a drop: each command equals the controller at t = stamp - first stamp over the measured period."""
    block = schema.load_params_file(config("step.yaml"))["controller"]
    offline = ControllerRunner(block)
    names = list(block["joints"])[::-1]  # another order: matched by name, quietly
    spacing_ns = [0, 100_000, 120_000, 85_000, 200_000, 100_000, 2_000_000, 100_000]  # a drop, then a gap
    with Probe() as probe:
        commands = probe.collect(Float64MultiArray, topics.COMMANDS)
        diagnostics = probe.collect(DiagnosticArray, topics.DIAGNOSTICS)
        pub = probe.node.create_publisher(JointState, topics.JOINT_STATES, qos_profile_sensor_data)
        proc = ros_env.python(CONTROLLER, *ros_args(config("step.yaml"), joint_states__reliability="best_effort",
                                                    timing__time_source="stamps", state_timeout=0.0))
        probe.wait_matched(pub, procs=[proc])
        assert probe.spin_until(lambda: probe.node.count_publishers(topics.COMMANDS) > 0 and
                                probe.node.count_subscribers(topics.COMMANDS) > 0 and len(diagnostics) > 0,
                                20, [proc]), "no discovery"
        stamp, expected = WALL_NS, []
        for i, gap in enumerate(spacing_ns):
            stamp += gap
            q, dq = [0.001 * i, -0.002 * i], [0.1, -0.1 * i]
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            m.name, m.position, m.velocity = names, q[::-1], dq[::-1]
            before = len(commands)
            pub.publish(m)
            assert probe.spin_until(lambda: len(commands) > before, 10, [proc]), f"no command for state {i}"
            if gap > 5 * 100_000:  # timing.max_dt = 0: 5 dt; the node restarts the quotients
                offline.controller.forget_rates()
            dt = gap / 1e9 if 0 < gap <= 5 * 100_000 else block["dt"]
            expected.append(offline.compute((stamp - WALL_NS) / 1e9, q, dq, dt)[2].tau_sat)
            assert list(commands[-1].data) == expected[-1], i
        assert probe.spin_until(lambda: any(s.name.endswith(": timing") and s.message.startswith("1 gaps")
                                            for a in diagnostics for s in a.status), 5, [proc])
        rc, _, err = stop(proc)
    assert rc == 0, err
    lines = err.splitlines()
    matched = [line for line in lines if "matched by name" in line]
    assert len(matched) == 1 and "[INFO]" in matched[0], matched  # said once, quietly
    warnings = [line for line in lines if "[WARN]" in line or "[ERROR]" in line]
    assert len(warnings) == 1 and "difference quotients restarted" in warnings[0], warnings  # the gap, only


@pytest.mark.serial
def test_a_1khz_jittered_dropping_reordering_best_effort_robot_through_a_bridge(ros_env):
    """Issue 10's done-when: config/step_1khz.yaml (the rate rule's 1 kHz gain set) keeps the constraints.

    The bridge (this test) is the robot: the builtin plant integrated at 1e-4 s, sampled at 1 kHz with
    +-20 % jitter (spacing 0.8 .. 1.2 ms in 0.1 ms steps), 1 % of the samples dropped, 1 % published after
    the next one (reordered), stamped with wall-clock time ~1.8e9 s, best effort, joints in reverse order;
    each sample is sent when the plant reaches it and the command that answers it is held until the next.
    The controller runs time_source stamps.  Every command is finite and within the torque limits, and every
    sample the bridge took lies strictly inside the bounds.

    The verdict depends on the drive reading: under joint_side_damping BLF-ANBG overshoots through the bound
    at every rate, the paper's 1e-4 s included (README, docs/rate_study.md), so no gain set can keep it;
    under rm_joint_side (the default-to-be) the paper arm keeps its constraints.  step_1khz.yaml pins
    rm_joint_side for both nodes (tools/make_arm_configs.py RATES); the test checks that it does."""
    import random
    from blfanbg_ros.core.simulation import PlantRunner

    rng = random.Random(10)
    cfg = config("step_1khz.yaml")
    blocks = schema.load_params_file(cfg)
    sim_block, ctl_block = dict(blocks["sim"]), dict(blocks["controller"])
    assert sim_block["drive.reading"] == ctl_block["drive.reading"] == "rm_joint_side"  # pinned, not the default
    assert ctl_block["dt"] == 1e-3
    scenario = load_scenario(cfg)
    plant = PlantRunner(dict(sim_block, dt=1e-4), scenario.plant)  # dt = 1e-4: the bridge's integration step
    sub = plant.dt
    names = list(ctl_block["joints"])[::-1]
    lo, hi = ctl_block["torque.min"], ctl_block["torque.max"]
    samples = 1500  # 1.5 s of control time: the step's rise (0.25 s) and its approach to the upper bound
    with Probe() as probe:
        commands = probe.collect(Float64MultiArray, topics.COMMANDS)
        pub = probe.node.create_publisher(JointState, topics.JOINT_STATES, qos_profile_sensor_data)
        proc = ros_env.python(CONTROLLER, *ros_args(cfg, joint_states__reliability="best_effort",
                                                    timing__time_source="stamps", state_timeout=0.0))
        probe.wait_matched(pub, procs=[proc])
        assert probe.spin_until(lambda: probe.node.count_publishers(topics.COMMANDS) > 0, 20, [proc])

        def message(ns, q, dq):
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(WALL_NS + ns, 1_000_000_000)
            m.name, m.position, m.velocity = names, q[::-1], dq[::-1]
            return m

        tau, held_back, margins, lost, answered = [0.0] * len(lo), None, [], 0, 0
        dropped = reordered = 0
        for i in range(samples):
            ns = round(plant.k * sub * 1e9)
            q, dq = plant.q, plant.dq
            b = scenario.bounds.sample(plant.t)
            margins.append([min(qi - a, c - qi) for qi, a, c in zip(q, b.y_min, b.y_max)])
            before = len(commands)
            if i > 0 and rng.random() < 0.01:
                dropped += 1                              # never sent
            elif i > 0 and held_back is None and rng.random() < 0.01:
                held_back = message(ns, q, dq)            # sent after the next one: it arrives late
                reordered += 1
            else:
                pub.publish(message(ns, q, dq))
                if held_back is not None:
                    pub.publish(held_back)                # older than the one just sent: dropped as stale
                    held_back = None
                if probe.spin_until(lambda: len(commands) > before, 5, [proc]):
                    answered += 1
                    tau = list(commands[-1].data)
                else:
                    lost += 1                             # best effort: the bridge holds the last command
            for _ in range(rng.randint(8, 12)):           # 1 ms +-20 %, in plant steps
                plant.advance(tau)
        rc, _, err = stop(proc)
    assert rc == 0, err
    assert dropped and reordered and lost <= samples // 100, (dropped, reordered, lost)
    values = np.array([c.data for c in commands])
    assert len(values) == answered and np.isfinite(values).all()
    assert (values >= np.array(lo)).all() and (values <= np.array(hi)).all()
    margin = np.array(margins).min(axis=0)
    assert (margin > 0.0).all(), margin  # the constraints kept, every joint, every sample
    assert "0 non-finite torques withheld" in err and "produced a non-finite torque" not in err
    print(f"bridge: {answered} commands, {dropped} dropped, {reordered} reordered, {lost} lost; min margin {margin} rad")

