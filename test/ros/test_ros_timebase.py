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
from rosgraph_msgs.msg import Clock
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
        # the probe is a counted listener (timing.listeners, as bringup --record's recorder), so the run waits for
        # it: a run of ~3 s could otherwise end before a loaded machine's discovery matched the probe at all
        commands = probe.collect(Float64MultiArray, topics.COMMANDS, qos=1000)
        for name in topics.FIELDS:  # every topic a listener must be matched on, both nodes' (topics.FIELDS)
            if name != topics.COMMANDS:
                probe.collect(JointState, name)
        probe.collect(Clock, topics.CLOCK)
        ctl = ros_env.python(CONTROLLER, *ros_args(cfg, output__series=ctrl_file, timing__listeners=1))
        sim = ros_env.python(SIM, *ros_args(cfg, timing__duration=duration, output__series=sim_file,
                                            timing__listeners=1))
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



def controller_summary(err: str) -> dict:
    """The counts in the controller's last 'stopped:' line (ros/controller_node.py close())."""
    import re
    line = [l for l in err.splitlines() if "stopped:" in l][-1]
    numbers = re.search(r"stopped: (\d+) commands .* (\d+) states dropped, (\d+) non-finite torques withheld.* "
                        r"(\d+) states lost before", line)
    assert numbers, line
    return dict(zip(("computed", "dropped", "non_finite", "lost"), map(int, numbers.groups())))


@pytest.mark.serial
def test_a_wall_clock_paced_1khz_robot_through_a_bridge_keeps_the_constraints(ros_env):
    """Issue 10's done-when with the robot paced by the wall clock, as a ros2_control loop is: nothing waits
    for the controller.  Sample i leaves when the wall clock reaches its stamp (spacing 0.8 .. 1.2 ms, 1 %
    dropped, 1 % sent after the next one, stamps ~1.8e9 s, best effort, joints reversed); each period the
    plant (builtin, 1e-4 s steps) integrates on the newest command that has arrived by the period's end, so a
    late answer costs a period on the previous command, as on a robot.  step_1khz.yaml with time_source
    stamps keeps the constraints, and every command is finite and within the torque limits.

    Like a ros2_control effort controller's realtime buffer, the bridge takes every command that has arrived
    at each period's end, also when it is behind its schedule.  (A first version read its inbox only while
    waiting for the next period, so once it fell behind under load it read nothing; the 100-deep reader
    overwrote answers the controller had sent: 1196 of 1475 arrived in one CI run, 1373 of 1475 here with one
    busy core beside it.)  So every command the controller computed reaches the bridge, and every sample
    sent is either answered, dropped by the controller as stale (the reordered ones) or counted as lost."""
    import random
    import time
    from blfanbg_ros.core.simulation import PlantRunner

    rng = random.Random(11)
    cfg = config("step_1khz.yaml")
    blocks = schema.load_params_file(cfg)
    sim_block, ctl_block = dict(blocks["sim"]), dict(blocks["controller"])
    scenario = load_scenario(cfg)
    plant = PlantRunner(dict(sim_block, dt=1e-4), scenario.plant)
    sub = plant.dt                        # s, the plant's step
    # load the compiled plant and bounds before the clock starts: their first calls took ~60 ms, and the
    # bridge then sent that backlog in one burst, which the controller's 16-deep input queue partly dropped
    PlantRunner(dict(sim_block, dt=1e-4), scenario.plant).advance([0.0] * len(ctl_block["joints"]))
    scenario.bounds.sample(0.0)
    names = list(ctl_block["joints"])[::-1]
    lo, hi = np.array(ctl_block["torque.min"]), np.array(ctl_block["torque.max"])
    samples = 1500                        # 1.5 s: the step's rise and its approach to the upper bound
    latest = {"tau": [0.0] * len(lo)}
    values = []

    def on_command(msg):
        latest["tau"] = list(msg.data)
        values.append(list(msg.data))

    with Probe() as probe:
        # deeper than the run: the return link is reliable, a command can be lost only if this reader's history
        # overflows, and it cannot
        probe.node.create_subscription(Float64MultiArray, topics.COMMANDS, on_command, samples + 100)
        pub = probe.node.create_publisher(JointState, topics.JOINT_STATES, qos_profile_sensor_data)
        proc = ros_env.python(CONTROLLER, *ros_args(cfg, joint_states__reliability="best_effort",
                                                    timing__time_source="stamps", state_timeout=0.0))
        probe.wait_matched(pub, procs=[proc])
        assert probe.spin_until(lambda: probe.node.count_publishers(topics.COMMANDS) > 0, 20, [proc])

        def message(q, dq):
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(WALL_NS + round(plant.k * sub * 1e9), 1_000_000_000)
            m.name, m.position, m.velocity = names, q[::-1], dq[::-1]
            return m

        def take_arrived():
            """Run every callback that is ready now (spin_once runs one; a non-command callback ends it early,
            the next period takes the rest)."""
            for _ in range(samples):
                seen = len(values)
                probe.executor.spin_once(timeout_sec=0.0)
                if len(values) == seen:
                    return

        first_error = np.abs(np.array(plant.q) - np.array(scenario.reference.sample(0.0).x_d))  # rad
        margins, held_back, sent, dropped, reordered, late, behind = [], None, 0, 0, 0, 0, 0.0
        start = time.monotonic() + 0.05   # s (wall): sample 0 leaves then
        for i in range(samples):
            if i > 0:
                period = rng.randint(8, 12)                   # plant steps: 1 ms +-20 %
                due = start + (plant.k + period) * sub
                seen = len(values)
                while (now := time.monotonic()) < due:
                    probe.executor.spin_once(timeout_sec=min(2e-4, due - now))
                take_arrived()
                behind = max(behind, time.monotonic() - due)
                late += len(values) == seen                   # no answer arrived within the period
                for _ in range(period):
                    plant.advance(latest["tau"])
            q, dq = plant.q, plant.dq
            b = scenario.bounds.sample(plant.t)
            margins.append([min(qi - a, c - qi) for qi, a, c in zip(q, b.y_min, b.y_max)])
            if i > 0 and rng.random() < 0.01:
                dropped += 1
            elif i > 0 and held_back is None and rng.random() < 0.01:
                held_back = message(q, dq)
                reordered += 1
            else:
                pub.publish(message(q, dq))
                sent += 1
                if held_back is not None:
                    pub.publish(held_back)
                    sent += 1
                    held_back = None
        error = np.abs(np.array(plant.q) - np.array(scenario.reference.sample(plant.t).x_d))
        done = controller_summary  # the controller's own count, once it has stopped
        assert probe.spin_until(lambda: False, 0.3) is False  # the last answers arrive
        rc, _, err = stop(proc)
    assert rc == 0, err
    counts = done(err)
    print(f"wall-clock bridge: {len(values)} commands for {sent} samples sent ({dropped} not sent, {reordered} "
          f"reordered), controller {counts}, {late} periods without a new answer, the loop at most "
          f"{behind * 1e3:.2f} ms behind; error {first_error} rad at the start, {error} rad at the end, min margin {np.array(margins).min(axis=0)} rad")
    assert dropped and reordered
    assert len(values) == counts["computed"]  # every command computed reached the robot
    # every sample sent was answered, dropped by the controller (the stale reordered ones) or lost; the 16-deep
    # best-effort input queue may overwrite samples unreported when the controller falls behind: at most
    assert counts["computed"] + counts["dropped"] + counts["lost"] <= sent
    assert counts["dropped"] <= reordered
    commands = np.array(values)
    assert np.isfinite(commands).all() and counts["non_finite"] == 0
    assert (commands >= lo).all() and (commands <= hi).all()
    margin = np.array(margins).min(axis=0)
    assert (margin > 0.0).all(), margin  # the constraints kept, every joint, every sample
    assert (error < 0.1 * first_error).all(), (error, first_error)  # and it tracked: the step has risen
    assert "produced a non-finite torque" not in err
