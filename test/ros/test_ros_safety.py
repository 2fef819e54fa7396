"""The nodes' safety guards over real DDS (docs/safety.md): bad joint states counted and dropped,
the controller's state watchdog, the simulator's command watchdog, barrier and start reports,
the network reset service, and parameter validation of the issue's examples."""

from __future__ import annotations

import math
import os
import signal
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from conftest import config
from ros_probe import Probe, command, ros_args, steps, stop, wait_exit

from blfanbg_ros.core import schema
from blfanbg_ros.core import topics
from blfanbg_ros.ros.runtime import stamp_of_step
from blfanbg_ros.core.simulation import ControllerRunner

DT = 1e-4
J = ["joint1", "joint2"]
CONTROLLER = "blfanbg_ros.ros.controller_node"
SIM = "blfanbg_ros.ros.sim_node"


def state(k, names, q, dq):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = stamp_of_step(k, DT)
    m.name, m.position, m.velocity = list(names), list(q), list(dq)
    return m


def latest_status(diagnostics, name):
    for array in reversed(diagnostics):
        for s in array.status:
            if s.name == name:
                return s
    return None


def values(status):
    return {kv.key: kv.value for kv in status.values}


def is_watchdog(cmd):
    return bool(cmd.layout.dim) and cmd.layout.dim[0].label == "watchdog"


def controller_block():
    return schema.load_params_file(config("step.yaml"))["controller"]


def saturated(cmd, block):
    return all(math.isfinite(v) and lo <= v <= hi
               for v, lo, hi in zip(cmd.data, block["torque.min"], block["torque.max"]))


class Harness:
    """A controller process fed by the probe's /joint_states publisher."""

    def __init__(self, ros_env, probe, **params):
        self.probe = probe
        self.commands = probe.collect(Float64MultiArray, topics.COMMANDS)
        self.diagnostics = probe.collect(DiagnosticArray, topics.DIAGNOSTICS)
        self.pub = probe.node.create_publisher(JointState, topics.JOINT_STATES, 10)
        self.proc = ros_env.python(CONTROLLER, *ros_args(config("step.yaml"), **params))
        probe.wait_matched(self.pub, procs=[self.proc])
        probe.spin_until(lambda: probe.node.count_publishers(topics.COMMANDS) > 0, 20, [self.proc])
        # its 1 Hz diagnostics reached us: discovery is complete both ways
        assert probe.spin_until(lambda: len(self.diagnostics) > 0, 20, [self.proc]), "no diagnostics"

    def send(self, msg, expect=True, wait=0.15):
        before = len(self.commands)
        self.pub.publish(msg)
        if expect:
            assert self.probe.spin_until(lambda: len(self.commands) > before, 10, [self.proc]), "no command"
            return self.commands[-1]
        self.probe.spin_until(lambda: False, wait, [self.proc])
        assert len(self.commands) == before, "a bad state produced a command"
        return None

    def wait_status(self, name, condition, timeout=5.0):
        def ok():
            s = latest_status(self.diagnostics, name)
            return s is not None and condition(s)
        assert self.probe.spin_until(ok, timeout, [self.proc]), latest_status(self.diagnostics, name)
        return latest_status(self.diagnostics, name)


def test_bad_joint_states_are_counted_per_kind(ros_env):
    block = controller_block()
    offline = ControllerRunner(block)
    with Probe() as probe:
        h = Harness(ros_env, probe, state_timeout=0.0)
        q0, dq0 = [0.1, 0.2], [0.3, -0.4]
        c0 = h.send(state(0, J, q0, dq0))
        assert list(c0.data) == offline.compute(0.0, q0, dq0)[2].tau_sat
        q1, dq1 = [0.11, 0.21], [0.2, -0.3]
        c1 = h.send(state(1, J[::-1], q1[::-1], dq1[::-1]))                       # reordered: remapped
        assert list(c1.data) == offline.compute(DT, q1, dq1)[2].tau_sat
        c2 = h.send(state(2, J + ["gripper"], [0.12, 0.22, 9.0], [0.1, -0.2, 9.0]))  # unknown joint: ignored
        offline.compute(2 * DT, [0.12, 0.22], [0.1, -0.2])
        h.send(state(2, J, [0.125, 0.22], [0.1, -0.2]), expect=False)            # duplicated stamp
        again = h.send(state(2, J, [0.12, 0.22], [0.1, -0.2]))                   # a re-sent state: same answer,
        assert list(again.data) == list(c2.data) and again.layout.dim[0].label == "step:2"  # no new step
        h.send(state(1, J, [0.12, 0.22], [0.1, -0.2]), expect=False)             # backwards stamp
        h.send(state(3, J, [math.nan, 0.2], [0.0, 0.0]), expect=False)           # non-finite
        h.send(state(3, J, [0.1, 0.2], [math.inf, 0.0]), expect=False)
        h.send(state(3, J, [0.1], [0.0, 0.0]), expect=False)                     # wrong array length
        h.send(state(3, ["joint1"], [0.1], [0.0]), expect=False)                 # missing joint
        h.send(state(3, J + ["joint1"], [0.1, 0.2, 0.1], [0.0, 0.0, 0.0]), expect=False)  # repeated joint
        c3 = h.send(state(3, J, [0.13, 0.23], [0.1, -0.2]))                       # still controlling
        assert list(c3.data) == offline.compute(3 * DT, [0.13, 0.23], [0.1, -0.2])[2].tau_sat
        assert all(saturated(c, block) for c in h.commands)
        expected = {"non_finite": "2", "size_mismatch": "1", "unknown_joint": "1", "missing_joint": "1",
                    "duplicate_joint": "1", "reordered": "1", "stale_stamp": "2", "repeated_states": "1"}
        s = h.wait_status("blfanbg_controller: input",
                          lambda s: {k: values(s).get(k) for k in expected} == expected)
        assert s.level == DiagnosticStatus.WARN
        rc, _, err = stop(h.proc)
    assert rc == 0, err
    assert "dropped a state (non_finite)" in err and "dropped a state (stale_stamp)" in err


UNSATURATED = {"torque.min": [-1e6, -1e6], "torque.max": [1e6, 1e6]}  # N*m: a controller reset would show


def qdq(k):
    """A state near the step's target for step k (rad, rad/s), different at every step."""
    return [0.95 + 0.001 * k, 0.97 - 0.001 * k], [0.01 * k, -0.02 * k]


def test_a_stray_old_stamp_is_dropped_and_a_future_one_does_not_lock_out(ros_env):
    """Issue 5, backwards stamps: a stamp-0 state from a simulator that is still there is dropped (the
    network weights are not reset), and after one far-future stamp the states' own time line is
    followed again once stamp_rebase_timeout has passed (lockstep would otherwise stall for good)."""
    unsat = UNSATURATED
    offline = ControllerRunner(dict(controller_block(), **unsat))

    with Probe() as probe:
        h = Harness(ros_env, probe, state_timeout=0.0, stamp_rebase_timeout=0.5, torque__min=unsat["torque.min"],
                    torque__max=unsat["torque.max"])
        for k in range(4):
            q, dq = qdq(k)
            assert list(h.send(state(k, J, q, dq)).data) == offline.compute(k * DT, q, dq)[2].tau_sat, k
        h.send(state(0, J, [0.0, 0.0], [0.0, 0.0]), expect=False)  # stray: the simulator (we) is still there
        h.wait_status("blfanbg_controller: input", lambda s: values(s).get("stale_stamp") == "1")
        assert len(h.commands) == 4                                  # the controller saw it and sent nothing
        q, dq = qdq(4)
        assert list(h.send(state(4, J, q, dq)).data) == offline.compute(4 * DT, q, dq)[2].tau_sat  # not reset

        h.send(state(10**7, J, q, dq))                               # accepted: it is newer
        q, dq = qdq(5)
        before, t0 = len(h.commands), time.monotonic()
        while len(h.commands) == before and time.monotonic() - t0 < 10.0:  # the simulator re-sending its state
            h.pub.publish(state(5, J, q, dq))
            probe.spin_until(lambda: len(h.commands) > before, 0.1, [h.proc])
        assert len(h.commands) > before, "locked out by one future stamp"
        assert h.commands[-1].layout.dim[0].label == "step:5"
        assert time.monotonic() - t0 >= 0.4                          # only after the timeout
        h.wait_status("blfanbg_controller: control", lambda s: values(s).get("stamp_rebases") == "1")
        rc, _, err = stop(h.proc)
    assert rc == 0, err
    assert "(stale_stamp): stamp of step 0 after step 3" in err
    assert "a stray future stamp?" in err and "following the states' time line from step 5" in err


def test_a_publisher_that_stamps_every_state_alike_is_told_of_time_source_clock(ros_env):
    """A driver that stamps 0: in stamps mode its second state (other values, the same stamp) is a stale
    stamp, and the line says so in the stamps' own terms, with the way out."""
    with Probe() as probe:
        h = Harness(ros_env, probe, timing__time_source="stamps", state_timeout=0.0)
        for k, m in enumerate((state(0, J, [0.0, 0.0], [0.0, 0.0]), state(0, J, [0.001, 0.0], [0.1, 0.0]))):
            m.header.stamp.sec, m.header.stamp.nanosec = 0, 0
            h.send(m, expect=(k == 0))
        rc, _, err = stop(h.proc)
    assert rc == 0, err
    assert ("(stale_stamp): stamp 0.000000000 s again, with other values than the state answered (a publisher "
            "that stamps every state alike, e.g. 0, needs timing.time_source: clock)") in err


def test_a_late_or_early_stamp_is_dropped_with_max_state_age(ros_env):
    """timing.max_state_age with wall-clock stamps (time_source stamps): a state stamped 5 s before it is sent,
    or 3 s ahead, is dropped as old_stamp and never answered; one stamped as it is sent is controlled.  The
    probe and the controller read the same clock (this machine's), as the parameter requires."""
    def stamped(ns):
        m = state(0, J, [0.1, 0.2], [0.0, 0.0])
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        return m

    with Probe() as probe:
        h = Harness(ros_env, probe, timing__time_source="stamps", timing__max_state_age=1.5, state_timeout=0.0)
        h.send(stamped(time.time_ns() - 5_000_000_000), expect=False)
        h.send(stamped(time.time_ns() + 3_000_000_000), expect=False)
        assert h.send(stamped(time.time_ns())) is not None
        h.wait_status("blfanbg_controller: input", lambda s: values(s).get("old_stamp") == "2")
        timing = h.wait_status("blfanbg_controller: timing",
                               lambda s: float(values(s).get("largest_state_age_s", "0")) >= 4.9)
        assert values(timing)["max_state_age"] == "1.5"
        rc, _, err = stop(h.proc)
    assert rc == 0, err
    assert "dropped a state (old_stamp): stamp " in err and " s old when it arrived, rule: |node clock - stamp| <= " \
        "timing.max_state_age = 1.5 s" in err


def test_a_restart_the_poll_missed_is_a_new_run_after_the_rebase_timeout(ros_env):
    """States that start again at step 0 from a publisher that never left (a restart the 10 Hz poll did not
    see): after stamp_rebase_timeout of them the controller starts a new run, with a fresh state."""
    unsat = UNSATURATED
    block = dict(controller_block(), **unsat)
    first = ControllerRunner(block)

    with Probe() as probe:
        h = Harness(ros_env, probe, state_timeout=0.0, stamp_rebase_timeout=0.5, torque__min=unsat["torque.min"],
                    torque__max=unsat["torque.max"])
        for k in range(100, 104):                                   # the first run, at steps 100..103
            q, dq = qdq(k)
            assert list(h.send(state(k, J, q, dq)).data) == first.compute(k * DT, q, dq)[2].tau_sat
        before, t0, k = len(h.commands), time.monotonic(), 0
        while len(h.commands) == before and time.monotonic() - t0 < 10.0:  # the new run: 0, 1, 2, ...
            q, dq = qdq(k)
            h.pub.publish(state(k, J, q, dq))
            probe.spin_until(lambda: len(h.commands) > before, 0.05, [h.proc])
            k += 1
        assert len(h.commands) > before, "the restarted simulator was never followed"
        answered = h.commands[-1]
        m = int(answered.layout.dim[0].label.split(":")[1])
        assert 0 < m < 100 and time.monotonic() - t0 >= 0.4
        q, dq = qdq(m)
        assert list(answered.data) == ControllerRunner(block).compute(m * DT, q, dq)[2].tau_sat  # a fresh state
        rc, _, err = stop(h.proc)
    assert rc == 0, err
    assert "from step 0 on (stamp_rebase_timeout); a new run" in err


def test_start_outside_the_bounds_and_breach_are_reported(ros_env):
    block = controller_block()
    with Probe() as probe:
        h = Harness(ros_env, probe, state_timeout=0.0)
        c = h.send(state(0, J, [2.0, -1.0], [0.0, 0.0]))  # y_max(0) = 1.5 for joint1, y_min(0) = -0.2134 for joint2
        assert saturated(c, block)
        s = h.wait_status("blfanbg_controller: barrier",
                          lambda s: s.level == DiagnosticStatus.ERROR and values(s)["breached_steps"] != "0")
        assert values(s)["start_outside_bounds"] == "true"
        assert "joint1" in s.message
        rc, _, err = stop(h.proc)
    assert rc == 0, err
    assert ("the first state is outside the bounds: joint1 q = 2 rad, bounds (-0.213397, 1.5) rad; "
            "joint2 q = -1 rad, bounds (-0.213397, 1.5) rad; the barrier is undefined there") in err  # every joint out
    assert "barrier breached" in err


@pytest.mark.serial
def test_state_watchdog_holds_and_resumes_without_touching_the_weights(ros_env):
    block = controller_block()
    offline = ControllerRunner(block)
    with Probe() as probe:
        h = Harness(ros_env, probe, state_timeout=0.3, state_timeout_action="hold")
        for k in range(20):
            q, dq = [0.001 * k, 0.0], [0.1, 0.0]
            last = h.send(state(k, J, q, dq))
            offline.compute(k * DT, q, dq)
        start = time.monotonic()
        assert probe.spin_until(lambda: any(is_watchdog(c) for c in h.commands), 2.0, [h.proc])
        assert time.monotonic() - start < 2 * 0.3
        fallback = [c for c in h.commands if is_watchdog(c)]
        assert all(list(c.data) == list(last.data) for c in fallback)  # hold: the last torque
        s = h.wait_status("blfanbg_controller: watchdog", lambda s: values(s)["timed_out"] == "true")
        assert s.level == DiagnosticStatus.ERROR
        weights = offline.controller.weights
        assert float(values(s)["weights_norm"]) == math.sqrt(sum(w * w for row in weights for w in row)) > 0
        # states are back with the next step: control resumes from the same state, difference quotients
        # included (the watchdog acts on wall time; only a control-time gap beyond timing.max_dt restarts them)
        c = h.send(state(20, J, [0.02, 0.0], [0.1, 0.0]))
        assert not is_watchdog(c)
        assert list(c.data) == offline.compute(20 * DT, [0.02, 0.0], [0.1, 0.0])[2].tau_sat
        # (0.3 s after this last state the watchdog acts again: a second outage)
        h.wait_status("blfanbg_controller: watchdog", lambda s: values(s)["timeouts"] == "2")
        rc, _, err = stop(h.proc)
    assert rc == 0, err
    assert "no valid /joint_states for" in err and "control resumed" in err


def test_the_watchdog_acts_when_only_the_state_publisher_goes_away(ros_env):
    """A robot whose joint_state_broadcaster dies while its effort controller stays: the command subscriber is
    still there and applies our last torque, so the silence gets the fallback as any other would (before, the
    watchdog took a missing state publisher for a run that ended and went idle, the last torque held)."""
    with Probe() as probe:
        h = Harness(ros_env, probe, state_timeout=0.3)
        for k in range(20):
            h.send(state(k, J, [0.001 * k, 0.0], [0.1, 0.0]))
        probe.node.destroy_publisher(h.pub)  # the commands' subscription (the probe's) stays
        assert probe.spin_until(lambda: any(is_watchdog(c) for c in h.commands), 2.0, [h.proc])
        assert all(list(c.data) == [0.0, 0.0] for c in h.commands if is_watchdog(c))  # zero torque
        rc, _, err = stop(h.proc)
    assert rc == 0, err
    assert "publishing zero torque [0.0, 0.0]" in err and "state watchdog idle" not in err


@pytest.mark.parametrize("action", ["zero", "hold"])
def test_a_controller_stopped_mid_run_publishes_its_fallback_once(ros_env, action):
    """SIGINT in the middle of a run: the last command out is the state_timeout_action torque, labelled
    'watchdog', so a forward-command effort controller does not hold our last live torque after we are gone."""
    with Probe() as probe:
        h = Harness(ros_env, probe, state_timeout=5.0, state_timeout_action=action)
        for k in range(20):
            last = h.send(state(k, J, [0.001 * k, 0.0], [0.1, 0.0]))
        rc, _, err = stop(h.proc)
        assert probe.spin_until(lambda: is_watchdog(h.commands[-1]), 5.0), [list(c.data) for c in h.commands[-3:]]
    assert rc == 0, err
    fallback = [c for c in h.commands if is_watchdog(c)]
    assert len(fallback) == 1 and h.commands[-1] is fallback[0]
    assert list(fallback[0].data) == ([0.0, 0.0] if action == "zero" else list(last.data))
    assert f"exiting mid-run: published {action} torque" in err


@pytest.mark.serial
def test_controller_watchdog_acts_when_the_sim_is_killed(ros_env):
    block = controller_block()
    with Probe() as probe:
        commands = probe.collect(Float64MultiArray, topics.COMMANDS)  # not /joint_states: the sim's only reader
        ctl = ros_env.python(CONTROLLER, *ros_args(config("step.yaml"), state_timeout=0.3))
        sim = ros_env.python(SIM, *ros_args(config("step.yaml")))
        assert probe.spin_until(lambda: len(commands) > 200, 30, [ctl, sim]), "the loop did not run"
        os.killpg(sim.pid, signal.SIGKILL)
        sim.wait()
        killed = time.monotonic()
        assert probe.spin_until(lambda: any(is_watchdog(c) for c in commands), 2.0, [ctl])
        assert time.monotonic() - killed < 2 * 0.3
        fallback = [c for c in commands if is_watchdog(c)]
        assert all(list(c.data) == [0.0, 0.0] for c in fallback)  # zero torque
        assert all(saturated(c, block) for c in commands)
        rc, _, err = stop(ctl)
    assert "publishing zero torque [0.0, 0.0]" in err
    if (rc == -signal.SIGSEGV and "Fatal Python error: Segmentation fault" in err
            and ("in destroy_node" in err or "event_handler.py" in err)):
        # Seen in about one full-suite run in three on 2026-12-16, never in this test alone (35 runs): the
        # controller crashed inside rclpy while tearing down (Node.destroy_node, or an EventsExecutor event
        # handler's __exit__) after its peer had been SIGKILLed.  Its work was done and logged; the crash is
        # upstream, not fixed here, and reported rather than hidden (docs/safety.md, "Known problems").  A core
        # file of 2026-12-24 puts it in Fast DDS 2.14.5: deleting the participant closes a shared-memory input
        # channel whose port segment the clean-up after the killed peer had already unmapped.
        pytest.xfail("known rclpy/Fast DDS teardown crash after a SIGKILLed peer: " + err[-300:])
    assert rc == 0, err


@pytest.mark.serial
def test_sim_command_watchdog_applies_zero_torque_in_realtime(ros_env):
    # real_time_factor 0.1: 1,000 states per wall second, which the probe reads without a backlog even on a
    # loaded machine, so arrival times measure the simulator (the timeout is in wall time either way)
    with Probe() as probe:
        states, arrived = [], []
        probe.node.create_subscription(JointState, topics.JOINT_STATES,
                                       lambda m: (states.append(m), arrived.append(time.monotonic())), 1000)
        ctl = ros_env.python(CONTROLLER, *ros_args(config("step.yaml"), timing__mode="realtime"))
        sim = ros_env.python(SIM, *ros_args(config("step.yaml"), timing__mode="realtime",
                                            timing__real_time_factor=0.1, timing__command_timeout=0.3))
        assert probe.spin_until(lambda: len(states) > 100 and any(e != 0.0 for e in states[-1].effort), 30,
                                [ctl, sim]), "the loop did not run"
        os.killpg(ctl.pid, signal.SIGKILL)
        ctl.wait()
        killed = time.monotonic()
        assert probe.spin_until(lambda: list(states[-1].effort) == [0.0, 0.0], 10.0, [sim])
        first_zero = next(i for i in range(len(states)) if arrived[i] >= killed and not any(states[i].effort))
        # command_timeout + one watchdog tick of the stepping timer, plus slack for a loaded machine
        assert arrived[first_zero] - killed < 0.3 + 1.5
        n = len(states)
        assert probe.spin_until(lambda: len(states) > n + 100, 5.0, [sim])  # it keeps stepping
        assert list(states[-1].effort) == [0.0, 0.0]
        rc, _, err = stop(sim)
    assert rc == 0, err
    assert "applying zero torque" in err


def test_lockstep_sim_waits_without_commands_and_ignores_watchdog_ones(ros_env):
    with Probe() as probe:
        states = probe.collect(JointState, topics.JOINT_STATES)
        pub = probe.node.create_publisher(Float64MultiArray, topics.COMMANDS, 10)
        sim = ros_env.python(SIM, *ros_args(config("step.yaml"), timing__command_timeout=0.3))
        probe.wait_matched(pub, procs=[sim])
        assert probe.spin_until(lambda: len(states) == 1, 20, [sim])
        fallback = command("watchdog", [0.0, 0.0])
        diagnostics = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos=10)
        pub.publish(fallback)

        def ignored():  # the simulator's own count: the fallback has been taken, and was not an answer
            return any(values(st).get("watchdog_commands_ignored") == "1" for a in diagnostics for st in a.status
                       if st.name == "blfanbg_sim: timing")
        assert probe.spin_until(ignored, 20, [sim]), "the watchdog command was not counted as ignored"
        seen = len(states)
        assert probe.spin_until(lambda: len(states) >= seen + 2, 20, [sim])  # re-sent meanwhile, not stepped
        # lockstep waits: nothing is integrated without the answer to state 0, which is re-sent meanwhile
        assert {(s.header.stamp.sec, s.header.stamp.nanosec) for s in states} == {(0, 0)}
        pub.publish(Float64MultiArray(data=[1.0, -1.0]))  # unlabelled: advances, but later states are not re-sent
        assert probe.spin_until(lambda: steps(states) == [0, 1], 10, [sim])
        probe.spin_until(lambda: False, 0.6, [sim])
        assert steps(states) == [0, 1] and sum(1 for s in states if steps([s]) == [1]) == 1
        rc, _, err = stop(sim)
    assert rc == 0, err
    assert "waiting for the command for t = 0 s" in err
    assert "unlabelled commands after state 0 was re-sent" in err


def test_reset_network_service(ros_env):
    with Probe() as probe:
        h = Harness(ros_env, probe, state_timeout=0.0)
        for k in range(20):
            h.send(state(k, J, [0.001 * k, 0.0], [0.1, 0.0]))
        s = h.wait_status("blfanbg_controller: watchdog", lambda s: float(values(s)["weights_norm"]) > 0)
        client = probe.node.create_client(Trigger, "/blfanbg_controller/reset_network")
        assert probe.spin_until(client.service_is_ready, 20, [h.proc])
        # Probe.call sends again while unanswered: a request sent as the service appears can be lost.  A second
        # reset of weights already at zero gives the same answer, so a repeat cannot change what is checked
        response = probe.call(lambda: client.call_async(Trigger.Request()))
        assert response.success, response.message
        assert response.message.endswith("-> 0)")  # network.initial_weight is 0 in step.yaml
        s = h.wait_status("blfanbg_controller: watchdog", lambda s: int(values(s)["network_resets"]) >= 1)
        assert float(values(s)["weights_norm"]) == 0.0
        assert saturated(h.send(state(20, J, [0.02, 0.0], [0.1, 0.0])), controller_block())
        rc, _, err = stop(h.proc)
    assert rc == 0, err
    assert "network weights reset" in err


ISSUE_EXAMPLES = [
    ({"gains.surface1.beta": [0.5, 1.0]}, "(0, 1)"),
    ({"gains.surface2.zeta": [0.0, 0.05]}, "(0, 1)"),
    ({"gains.surface1.delta": [1800.0, 1800.0]}, "delta > xi"),
    ({"network.psi": 0.0}, "network.psi"),
    ({"network.q_diag": [60.0, 0.0, 60.0, 60.0]}, "network.q_diag"),
    ({"bounds.lower.offset": [1.4, -0.3]}, "y_min"),
    ({"torque.min": [20.0, -20.0]}, "torque.min < torque.max"),
]


def test_runtime_validation_of_the_issue_examples(ros_env):
    with Probe() as probe:
        proc = ros_env.python(CONTROLLER, *ros_args(config("step.yaml")))
        client = probe.parameter_client("blfanbg_controller", procs=[proc])
        for values, rule in ISSUE_EXAMPLES:
            result = probe.set_parameters(client, values)
            assert not result.successful and rule in result.reason, (values, result.reason)
            assert next(iter(values)).split(".")[0] in result.reason, result.reason
        rc, _, err = stop(proc)
    assert rc == 0, err


@pytest.mark.parametrize("old,new,expected", [
    ("psi: 10.0", "psi: -1.0", "network.psi"),
    ("min: [-20.0, -20.0]", "min: [30.0, -20.0]", "torque.min < torque.max"),
])
def test_bad_params_file_exits_naming_parameter_and_rule(ros_env, tmp_path, old, new, expected):
    text = open(config("step.yaml"), encoding="utf-8").read()
    assert text.count(old) == 1  # in the controller's block (psi) or in the /** block both nodes read (torque)
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    proc = ros_env.python(CONTROLLER, "--ros-args", "--params-file", str(path))
    rc, _, err = wait_exit(proc, timeout=60)
    assert rc == 2, err
    assert expected in err and "rule" in err, err
