"""Issue 12, items 1 and 6: only the controller of the start handshake drives the plant, floods cost
bounded time per message, and realtime runs account for their deadlines (timing.max_lag)."""

from __future__ import annotations

import pytest
import math
import os
import re
import signal
import time

import numpy as np
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from conftest import config
from ros_probe import Probe, command, ros_args, stop, wait_exit

from blfanbg_ros.core import topics
from blfanbg_ros.core.run_series import load_series
from blfanbg_ros.core.simulation import load_scenario, simulate
from blfanbg_ros.ros.runtime import INPUT_DEPTH, step_of_stamp

DT = 1e-4
SIM, CONTROLLER = "blfanbg_ros.ros.sim_node", "blfanbg_ros.ros.controller_node"


def sim_status(diagnostics):
    values = [{kv.key: kv.value for kv in s.values} for a in diagnostics for s in a.status
              if s.name == "blfanbg_sim: timing"]
    assert values, "no blfanbg_sim diagnostics"
    return values[-1]


def listen_to_the_rest(probe) -> None:
    """Subscribe the simulator's other listener topics too (timing.listeners counts a listener on each)."""
    from rosgraph_msgs.msg import Clock
    probe.collect(JointState, topics.DISTURBANCE, qos=100)
    probe.collect(Clock, topics.CLOCK, qos=100)


def run_with_a_hijacker(ros_env, cfg, torque, dt, sim_params, controller_params, poll=0.01):
    """Run cfg's simulator and controller while a second publisher (the probe) answers every state at once
    with ``torque``, labelled step:<k> as read off the state's stamp (period dt).  Both nodes exit 0; returns
    the simulator's stderr and the /diagnostics it published."""
    controller = ros_env.python(CONTROLLER, *ros_args(cfg, state_timeout=0.0, **controller_params))
    # timing.listeners: the simulator starts once the probe is matched, so the probe sees the run from state 0
    sim = ros_env.python(SIM, *ros_args(cfg, timing__listeners=1, **sim_params))
    hijacked = 0
    with Probe("hijacker") as probe:
        states = probe.collect(JointState, topics.JOINT_STATES, qos=100)
        listen_to_the_rest(probe)
        diagnostics = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos=100)
        assert probe.spin_until(lambda: len(states) > 0, 120, [sim, controller]), "the run did not start"
        pub = probe.node.create_publisher(Float64MultiArray, topics.COMMANDS, 100)  # after the handshake
        answer = Float64MultiArray(data=list(torque))
        dim = MultiArrayDimension(label="", size=len(torque), stride=len(torque))
        answer.layout.dim = [dim]
        seen = 0
        while sim.poll() is None:
            probe.executor.spin_once(timeout_sec=poll)
            if len(states) > seen:
                seen = len(states)
                last = states[-1].header.stamp
                dim.label = f"step:{step_of_stamp(last.sec, last.nanosec, dt)}"
                pub.publish(answer)
                hijacked += 1
        rc, _, err = wait_exit(sim)
        probe.spin_until(lambda: False, 0.3)
    assert rc == 0, err
    rc, _, cerr = stop(controller)
    assert rc == 0, cerr
    assert hijacked > 100, hijacked
    # bound before state 0, from the controller's own parameter: before, the first command to arrive was bound,
    # and in one clean-clone CI run the hijacker's answer to state 0 came first and drove 999 of 1,000 steps
    assert "bound the session of /blfanbg_controller at the start handshake (its command_session parameter)" in err
    return err, diagnostics


def assert_foreign_counted(err, diagnostics) -> None:
    """The hijacker's commands were counted in the summary and on /diagnostics (its final status, published at
    the end), and one warning named them."""
    foreign = int(re.search(r"; (\d+) foreign commands ignored \(not the session of the start handshake\)", err).group(1))
    assert foreign > 0
    assert sim_status(diagnostics)["foreign_commands"] == str(foreign)
    assert err.count("ignored a command from another source than the controller") == 1  # warned once


def test_a_hijacker_answering_step_labels_is_ignored_and_counted(ros_env, tmp_path):
    """A second publisher answers every state first with a full-scale torque, labelled step:<k> as read off
    /joint_states.  Before: it won the lockstep race.  Now: ignored, counted, the run equals the offline one."""
    cfg = config("step.yaml")
    duration = 0.2
    series = str(tmp_path / "sim.npz")
    err, diagnostics = run_with_a_hijacker(ros_env, cfg, [20.0, -20.0], DT,
                                           dict(timing__duration=duration, output__series=series), {})
    assert_foreign_counted(err, diagnostics)
    offline = simulate(load_scenario(cfg), duration=duration)
    run = load_series(series)
    assert list(run["k"]) == list(range(int(round(duration / DT))))
    np.testing.assert_allclose(run["q"], offline.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run["dq"], offline.dq, rtol=0, atol=1e-9)


HIJACK_TORQUE = [13.375, -7.625]  # N*m: inside the limits, a value no controller of the run would command


@pytest.mark.serial
def test_a_hijacker_in_realtime_never_reaches_the_plant_and_is_warned_about(ros_env, tmp_path):
    """Realtime (1 kHz, step_1khz.yaml): a second publisher answers every state at once with a constant torque
    labelled step:<k>.  Before: the sim applied whatever command came last, 677 steps were the hijacker's and
    nothing was said.  Now: no applied torque is the hijacker's, its commands are counted on /diagnostics and in
    the summary, and one warning names them."""
    series = str(tmp_path / "sim.npz")
    err, diagnostics = run_with_a_hijacker(
        ros_env, config("step_1khz.yaml"), HIJACK_TORQUE, 1e-3,
        dict(timing__mode="realtime", timing__duration=1.0, output__series=series), dict(timing__mode="realtime"),
        poll=0.001)
    assert_foreign_counted(err, diagnostics)
    applied = load_series(series)["tau_s"]
    assert len(applied) > 100 and np.any(applied != 0.0)
    assert not np.any(np.all(applied == np.array(HIJACK_TORQUE), axis=1))  # not one step on the hijacker's torque


def test_a_foreign_answer_to_state_0_that_arrives_first_is_refused(ros_env, tmp_path):
    """Deterministic form of the race: the handshake's peer (a probe with a command_session parameter) answers
    every state, but state 0 is answered first, 0.3 s earlier, by another node with no session.  Before, the
    first accepted command bound its session: the plant took the foreign torque at step 0 and then refused the
    controller's answers for good (the run stalled).  Now the peer's session is bound before state 0."""
    from blfanbg_ros.core.command_gate import new_session
    ours, foreign, steps_ = [1.5, -0.5], [13.375, -7.625], 5
    session = new_session()
    series = str(tmp_path / "sim.npz")
    with Probe("stand_in_controller") as probe:
        probe.node.declare_parameter("command_session", session)
        states = probe.collect(JointState, topics.JOINT_STATES, qos=100)
        pub = probe.node.create_publisher(Float64MultiArray, topics.COMMANDS, 10)
        sim = ros_env.python(SIM, *ros_args(config("step.yaml"), timing__duration=steps_ * DT,
                                            timing__resend_period=0.0, output__series=series))
        assert probe.spin_until(lambda: len(states) > 0, 120, [sim]), "the run did not start"
        other = rclpy.create_node("first_answer", context=probe.context)
        probe.executor.add_node(other)
        first = other.create_publisher(Float64MultiArray, topics.COMMANDS, 10)
        assert probe.spin_until(lambda: first.get_subscription_count() > 0, 20, [sim])
        first.publish(command("step:0", foreign))          # state 0's first answer, from a node with no session
        probe.spin_until(lambda: False, 0.3, [sim])
        answered, deadline = 0, time.monotonic() + 30
        while sim.poll() is None and answered < steps_ and time.monotonic() < deadline:
            if answered < len(states):  # lockstep: state k comes after the answer to state k - 1 was taken
                m = states[answered].header.stamp
                pub.publish(command(f"step:{step_of_stamp(m.sec, m.nanosec, DT)}", ours, session))
                answered += 1
            else:
                probe.executor.spin_once(timeout_sec=0.01)
        probe.spin_until(lambda: sim.poll() is not None, 10)
        rc, _, err = stop(sim)
        other.destroy_node()
    assert rc == 0, err
    assert "bound the session of /stand_in_controller at the start handshake (its command_session parameter)" in err
    assert "; 1 foreign commands ignored (not the session of the start handshake)" in err
    run = load_series(series)
    assert list(run["k"]) == list(range(steps_))
    np.testing.assert_array_equal(run["tau_s"], np.array([ours] * steps_))


def test_the_handshake_is_not_satisfied_by_a_publisher_and_another_nodes_subscriber(ros_env):
    """A command publisher of one node and a /joint_states subscriber of another do not start the sim."""
    with Probe("spoof_publisher") as probe:
        listener = rclpy.create_node("spoof_listener", context=probe.context)
        probe.executor.add_node(listener)
        states = []
        sub = listener.create_subscription(JointState, topics.JOINT_STATES, states.append, 10)
        pub = probe.node.create_publisher(Float64MultiArray, topics.COMMANDS, 10)
        sim = ros_env.python(SIM, *ros_args(config("step.yaml")))
        assert probe.spin_until(lambda: pub.get_subscription_count() > 0 and sub.get_publisher_count() > 0, 120, [sim])
        probe.spin_until(lambda: bool(states), 2.0, [sim])  # before: state 0 came here within 0.02 s of the match
        got = list(states)
        rc, _, err = stop(sim)
        listener.destroy_node()
    assert rc == 0, err
    assert got == []
    assert ("not starting: the command publisher's node /spoof_publisher does not subscribe the joint states; rule: "
            "the controller both subscribes the states and publishes the commands") in err
    assert "stopped before the controller was matched" in err


FLOOD = 4  # NaN states published on /joint_states per new state seen (a burst well inside INPUT_DEPTH)


@pytest.mark.serial
def test_a_nan_flood_costs_each_message_its_own_check_not_a_lost_state(ros_env, tmp_path):
    """A flood of NaN joint states into the controller.  Before: each flood message could evict the real
    state from the controller's depth-1 queue, and each eviction cost a re-send (timing.resend_period);
    flood messages evicted one another uncounted.  Now the burst fits the controller's input queue
    (runtime.INPUT_DEPTH): the flood messages reach the controller's check, each counted as dropped."""
    assert 3 * FLOOD + 1 < INPUT_DEPTH
    cfg = config("step.yaml")
    duration = 0.2
    series = str(tmp_path / "sim.npz")
    controller = ros_env.python(CONTROLLER, *ros_args(cfg, state_timeout=0.0))
    sent = 0
    with Probe("flooder") as probe:
        states = []  # the simulator's, not our own NaN states
        probe.node.create_subscription(JointState, topics.JOINT_STATES,
                                       lambda m: math.isfinite(m.position[0]) and states.append(m), 100)
        flood = probe.node.create_publisher(JointState, topics.JOINT_STATES, 100)
        assert probe.spin_until(lambda: flood.get_subscription_count() >= 2, 60, [controller])  # ours + controller's
        listen_to_the_rest(probe)
        sim = ros_env.python(SIM, *ros_args(cfg, timing__duration=duration, timing__resend_period=0.05,
                                            output__series=series, timing__listeners=1))
        assert probe.spin_until(lambda: len(states) > 0, 120, [sim, controller]), "the run did not start"
        nan = JointState(name=["joint1", "joint2"], position=[math.nan, 0.0], velocity=[0.0, 0.0])
        seen = len(states)
        while sim.poll() is None:
            probe.executor.spin_once(timeout_sec=0.01)
            for _ in range(20):  # take every state already here first: one burst per catch-up, not per state
                probe.executor.spin_once(timeout_sec=0.0)
            if len(states) > seen:  # one burst per batch of new states: the flood follows the run's pace
                seen = len(states)
                for _ in range(FLOOD):
                    flood.publish(nan)
                    sent += 1
        rc, _, err = wait_exit(sim)
        probe.spin_until(lambda: False, 1.0)  # the controller takes the last bursts
    assert rc == 0, err
    rc, _, cerr = stop(controller)
    assert rc == 0, cerr
    assert sent > 100
    dropped = int(re.search(r", (\d+) states dropped", cerr).group(1))
    # Counted, not timed.  Before (a depth-1 queue): about half the flood evicted itself or a real state
    # (measured: 397 of 692 lost).  Now each flood message is taken and checked (counted in `dropped`); a
    # few per thousand can still be lost when the controller is descheduled on a loaded machine (not
    # explained yet: docs/safety.md), so the bound is 5 %, an order of magnitude from either figure.
    lost = sent - dropped
    assert 0 <= lost <= sent // 20, f"{lost} of {sent} flood messages never reached the controller's check"
    offline = simulate(load_scenario(cfg), duration=duration)
    run = load_series(series)
    np.testing.assert_allclose(run["q"], offline.q, rtol=0, atol=1e-9)


def with_sim_options(tmp_path, **options):
    """config/step.yaml with extra blfanbg_sim parameters."""
    with open(config("step.yaml"), encoding="utf-8") as stream:
        doc = yaml.safe_load(stream)
    doc["blfanbg_sim"]["ros__parameters"].setdefault("timing", {}).update(options)
    path = tmp_path / "step_options.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return str(path)


@pytest.mark.serial
def test_a_stopped_controller_trips_max_lag_in_realtime(ros_env, tmp_path):
    """Realtime, the controller SIGSTOPped mid-run: once the applied torque is older than timing.max_lag the
    sim runs the step on zero torque, stops, and exits 1 naming the rule.

    The 1 kHz config and a 1 s max_lag keep the trip caused by the stop alone: at 10 kHz with 0.2 s, three Python
    processes on a loaded 2-core CI machine let the running controller fall 0.2 s behind before any stop (the
    clean-clone CI of 4fc8a34: 381 of 557 commands late, loop latency p99 49 ms, tripped at t = 1.65 s)."""
    cfg = config("step_1khz.yaml")
    series = str(tmp_path / "sim.npz")
    controller = ros_env.python(CONTROLLER, *ros_args(cfg, state_timeout=0.0, timing__mode="realtime"))
    sim = ros_env.python(SIM, *ros_args(cfg, timing__mode="realtime", timing__duration=60.0, timing__max_lag=1.0,
                                        output__series=series))
    with Probe() as probe:
        states = probe.collect(JointState, topics.JOINT_STATES, qos=100)
        def sim_time(msg):
            return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec   # s
        assert probe.spin_until(lambda: len(states) > 0 and sim_time(states[-1]) > 0.5, 120, [sim, controller])
        os.kill(controller.pid, signal.SIGSTOP)
        stopped_at = sim_time(states[-1])    # s of sim time the probe had seen when the controller stopped
        try:
            rc, _, err = wait_exit(sim, timeout=60)
        finally:
            os.kill(controller.pid, signal.SIGCONT)
    stop(controller)
    assert rc == 1, err
    line = re.search(r"timing\.max_lag: the torque applied at t = ([\d.]+) s answers the state of t = ([\d.]+) s, "
                     r"([\d.]+) s old; rule: <= 1 s; applied zero torque and stopped the run", err)
    assert line, err[-2000:]
    assert float(line.group(3)) > 1.0
    assert float(line.group(1)) > stopped_at + 1.0 - 0.1   # tripped by the stop, not by lag before it
    assert "blfanbg_sim: error: timing.max_lag:" in err  # the last line, as run_node prints a fatal end
    assert "EXCEEDED" in err and "commands late, command lag p50" in err
    run = load_series(series)
    assert list(run["tau_s"][-1]) == [0.0, 0.0]            # the safe action's step
    assert np.any(run["tau_s"][:-1] != 0.0)


@pytest.mark.serial
def test_bringup_exits_non_zero_when_max_lag_is_exceeded(ros_env, tmp_path):
    """max_lag of one period: a realtime batch of more than one step on one command exceeds it at once."""
    cfg = with_sim_options(tmp_path, max_lag=DT)
    proc = ros_env.python("blfanbg_ros.cli.main", "bringup", cfg, "--duration", "1.0", "--mode", "realtime")
    rc, out, err = wait_exit(proc, timeout=180)
    assert rc == 1, out + err
    assert "blfanbg bringup: error: blfanbg_sim exited with status 1" in err
    assert "timing.max_lag: the torque applied at" in err
