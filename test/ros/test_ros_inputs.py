"""What the nodes do with bad input: joint names remapped or rejected, non-finite values and
wrong sizes dropped, never applied or passed on; and gains retuned without losing the weights."""

from __future__ import annotations

import math
import time

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from conftest import config
from ros_probe import Probe, first_of_step, ros_args, steps, stop

from blfanbg_ros.core import schema
from blfanbg_ros.core import topics
from blfanbg_ros.ros.controller_node import carry_state, retuned_runner
from blfanbg_ros.ros.runtime import stamp_of_step
from blfanbg_ros.core.simulation import ControllerRunner, PlantRunner

DT = 1e-4


def state(k, names, q, dq):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = stamp_of_step(k, DT)
    m.name, m.position, m.velocity = list(names), list(q), list(dq)
    return m


def advertise_commands_when_matched(probe, procs):
    """Play the controller's start handshake: create the command publisher only once our /joint_states
    subscription has matched the simulator (it starts when it sees this publisher)."""
    subscription = next(s for s in probe.node.subscriptions if s.topic_name == topics.JOINT_STATES)
    assert probe.spin_until(lambda: subscription.get_publisher_count() > 0, 20, procs), "no simulator"
    pub = probe.node.create_publisher(Float64MultiArray, topics.COMMANDS, 10)
    probe.wait_matched(pub, procs=procs)
    return pub


def test_controller_remaps_names_and_drops_bad_states(ros_env):
    blocks = schema.load_params_file(config("step.yaml"))
    offline = ControllerRunner(blocks["controller"])
    with Probe() as probe:
        commands = probe.collect(Float64MultiArray, topics.COMMANDS)
        pub = probe.node.create_publisher(JointState, topics.JOINT_STATES, 10)
        proc = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(config("step.yaml"), state_timeout=0.0))
        probe.wait_matched(pub, procs=[proc])
        probe.spin_until(lambda: probe.node.count_publishers(topics.COMMANDS) > 0, 20, [proc])

        def answers(k):
            """The commands answering the state of step k (labelled step:<k>): a copy of state 0 sent again
            is answered again, and that answer may come late, while a later state is being tried."""
            return [c for c in commands if c.layout.dim and c.layout.dim[0].label == f"step:{k}"]

        def send(k, msg, expect, repeat=False):
            before = len(answers(k))
            pub.publish(msg)
            if repeat:  # the first exchange may be lost while discovery completes (the answer, or the state): resend
                for _ in range(40):
                    if probe.spin_until(lambda: len(answers(k)) > before, 0.25, [proc]):
                        break
                    pub.publish(msg)
            if expect:
                assert probe.spin_until(lambda: len(answers(k)) > before, 10, [proc]), "no command"
            else:
                probe.spin_until(lambda: len(answers(k)) > before, 0.4, [proc])
                assert len(answers(k)) == before, "a bad state produced a command"

        q, dq = [0.1, 0.2], [0.3, -0.4]
        send(0, state(0, ["joint2", "joint1"], q[::-1], dq[::-1]), True, repeat=True)  # reversed, remapped by name
        assert list(answers(0)[-1].data) == offline.compute(0.0, q, dq)[2].tau_sat
        send(1, state(1, ["joint1"], [0.1], [0.3]), False)                        # a joint missing
        send(1, state(1, ["joint1", "joint2"], [0.1], [0.3, 0.4]), False)         # wrong length
        send(1, state(1, ["joint1", "joint2"], [math.nan, 0.2], [0.3, 0.4]), False)  # non-finite
        send(1, state(1, ["joint1", "joint2", "extra"], [0.1, 0.2, 9.0], [0.3, 0.4, 9.0]), True)  # extra joint ignored
        assert list(answers(1)[-1].data) == offline.compute(DT, [0.1, 0.2], [0.3, 0.4])[2].tau_sat
        assert all(math.isfinite(v) for c in commands for v in c.data)
        rc, _, err = stop(proc)
    assert rc == 0, err
    assert "3 states dropped" in err
    assert "dropped a state" in err


def test_sim_rejects_bad_commands(ros_env):
    blocks = schema.load_params_file(config("step.yaml"))
    offline = PlantRunner(blocks["sim"])
    with Probe() as probe:
        states = probe.collect(JointState, topics.JOINT_STATES)
        proc = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(config("step.yaml")))
        pub = advertise_commands_when_matched(probe, [proc])
        assert probe.spin_until(lambda: len(states) >= 1, 20, [proc]), "state 0 never came"
        assert list(states[0].effort) == [0.0, 0.0] and list(states[0].position) == offline.q

        for bad in ([math.nan, 1.0], [math.inf, 0.0], [1.0, 2.0, 3.0], [1.0]):
            pub.publish(Float64MultiArray(data=bad))
            probe.spin_until(lambda: len(steps(states)) > 1, 0.3, [proc])
            assert steps(states) == [0], f"{bad} was applied"  # (state 0 may have been re-sent meanwhile)
        pub.publish(Float64MultiArray(data=[1.0, -1.0]))
        assert probe.spin_until(lambda: steps(states) == [0, 1], 10, [proc])
        offline.advance([1.0, -1.0])
        s1 = first_of_step(states, 1)
        assert (s1.header.stamp.sec, s1.header.stamp.nanosec) == stamp_of_step(1, DT)
        assert list(s1.position) == offline.q and list(s1.velocity) == offline.dq
        assert list(s1.effort) == [1.0, -1.0]
        rc, _, err = stop(proc)
    assert rc == 0, err
    assert "2 rejected, 2 non-finite commands dropped" in err
    assert "rejected a command with 3 values" in err


@pytest.mark.parametrize("name", ["blf_anbg", "blf_gss", "backstepping", "smc"])
def test_retune_keeps_the_adaptive_state(name):
    params = schema.load_params_file(config("step.yaml"))["controller"]
    params = dict(params, **{"controller.type": name})
    runner = ControllerRunner(params)
    for k in range(50):
        runner.compute(k * DT, [0.01 * k, 0.0], [0.1, 0.0])
    before = runner.controller.state_dict()
    retuned, carried = retuned_runner(runner, dict(params, **{"gains.surface1.alpha": [900.0, 900.0]}))
    assert carried
    assert retuned.params["gains.surface1.alpha"] == [900.0, 900.0]
    assert retuned.controller.state_dict() == before
    if name.startswith("blf"):
        assert set(before) == {"weights", "e2_prev", "x2d_prev", "tau_prev", "flags"}
        assert before["flags"] == [1, 1, 1]  # e2, x2d and the torque of the last period are held
    if name == "blf_anbg":
        assert any(w != 0.0 for row in before["weights"] for w in row)
    # the state is complete: rebuilt with the same parameters, it continues exactly as the old one
    same, _ = retuned_runner(runner, params)
    for k in range(50, 60):
        old_out = runner.compute(k * DT, [0.01 * k, 0.0], [0.1, 0.0])[2]
        new_out = same.compute(k * DT, [0.01 * k, 0.0], [0.1, 0.0])[2]
        assert new_out.tau_sat == old_out.tau_sat and new_out.diag.f_hat == old_out.diag.f_hat


def test_state_dict_is_a_copy_and_load_state_checks_it():
    params = schema.load_params_file(config("step.yaml"))["controller"]
    runner = ControllerRunner(params)
    for k in range(20):
        runner.compute(k * DT, [0.01 * k, 0.0], [0.1, 0.0])
    state = runner.controller.state_dict()
    runner.compute(20 * DT, [0.2, 0.0], [0.1, 0.0])
    assert runner.controller.state_dict() != state  # the snapshot did not move with the controller
    with pytest.raises(ValueError, match="no state"):
        runner.controller.load_state({"gains": 1})
    with pytest.raises(ValueError, match="weights"):
        runner.controller.load_state({"weights": [[0.0, 0.0]]})


def test_carry_state_refuses_another_controller():
    params = schema.load_params_file(config("step.yaml"))["controller"]
    a = ControllerRunner(params).controller
    b = ControllerRunner(dict(params, **{"controller.type": "smc"})).controller
    assert not carry_state(a, b)


def test_runtime_torque_limit_reaches_the_plant_and_the_controller(ros_env):
    with Probe() as probe:
        states = probe.collect(JointState, topics.JOINT_STATES)
        commands = probe.collect(Float64MultiArray, topics.COMMANDS)
        sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(config("step.yaml")))
        cmd_pub = advertise_commands_when_matched(probe, [sim])
        assert probe.spin_until(lambda: len(states) >= 1, 20, [sim])
        client = probe.parameter_client("blfanbg_sim", procs=[sim])
        assert probe.set_parameters(client, {"torque.max": [1.0, 2.0]}).successful
        cmd_pub.publish(Float64MultiArray(data=[5.0, 5.0]))
        assert probe.spin_until(lambda: steps(states) == [0, 1], 10, [sim])
        assert list(first_of_step(states, 1).effort) == [1.0, 2.0]  # saturated by the new limit (eq. 9)
        stop(sim)

        state_pub = probe.node.create_publisher(JointState, topics.JOINT_STATES, 10)
        ctl = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(config("step.yaml"), state_timeout=0.0))
        probe.wait_matched(state_pub, procs=[ctl])
        probe.spin_until(lambda: probe.node.count_publishers(topics.COMMANDS) > 0, 20, [ctl])
        client = probe.parameter_client("blfanbg_controller", procs=[ctl])
        assert probe.set_parameters(client, {"torque.max": [1.0, 2.0]}).successful
        before = len(commands)
        for _ in range(40):  # resent until answered (see test_controller_remaps_names_and_drops_bad_states)
            state_pub.publish(state(0, ["joint1", "joint2"], [0.0, 0.0], [0.0, 0.0]))
            if probe.spin_until(lambda: len(commands) > before, 0.25, [ctl]):
                break
        assert len(commands) > before
        assert list(commands[-1].data) == [1.0, 2.0]  # the step demands +20 N*m; the new limit clips it
        rc, _, err = stop(ctl)
    assert rc == 0, err


def test_log_throttle_lets_one_through_per_period(monkeypatch):
    from blfanbg_ros.ros import runtime as ros_runtime
    now = [100.0]
    monkeypatch.setattr(ros_runtime.time, "monotonic", lambda: now[0])
    throttle = ros_runtime.LogThrottle()
    assert throttle.due("a", 1.0) and not throttle.due("a", 1.0)
    assert throttle.due("b", 1.0)              # keys are independent
    now[0] += 0.999
    assert not throttle.due("a", 1.0)
    now[0] += 0.001
    assert throttle.due("a", 1.0)


def test_nodes_do_not_use_rclpys_throttle_on_per_step_paths():
    """rclpy inspects the caller's frame before it throttles: ~0.7 ms a suppressed call here, which made
    lockstep ~15 % slower while the barrier was breached (a warning per step).  The nodes use LogThrottle."""
    import pathlib
    pkg = pathlib.Path(__file__).resolve().parent.parent.parent / "blfanbg_ros" / "ros"
    for name in ("controller_node.py", "sim_node.py", "recorder_node.py", "replay_node.py"):
        code = (pkg / name).read_text(encoding="utf-8")
        assert "throttle_duration_sec" not in code, name
