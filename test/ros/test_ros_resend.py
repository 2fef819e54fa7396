"""Lockstep survives a lost command: the simulator re-sends the pending state, the controller
answers a repeated state with its earlier command, and the run stays exactly the offline one."""

from __future__ import annotations

import re
import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from conftest import config
from ros_probe import Probe, command, ros_args, steps, stop, wait_exit

from blfanbg_ros.core import topics
from blfanbg_ros.core.run_series import load_series
from blfanbg_ros.ros.runtime import step_of_stamp
from blfanbg_ros.core.schema import load_params_file
from blfanbg_ros.core.simulation import PlantRunner

DT = 1e-4
STEPS = 10
LOST = 3        # the first answer to this state is "lost" (never sent)
RESEND = 0.2    # s, timing.resend_period


def answer(k):
    return command(f"step:{k}", [0.5 + 0.1 * k, -0.5])


def test_a_lost_answer_costs_a_resend_not_the_run(ros_env, tmp_path):
    series = str(tmp_path / "sim.npz")
    with Probe() as probe:
        states = []
        arrivals = []
        probe.node.create_subscription(JointState, topics.JOINT_STATES,
                                       lambda m: (states.append(m), arrivals.append(time.monotonic())), 10)
        pub = probe.node.create_publisher(Float64MultiArray, topics.COMMANDS, 10)
        sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(
            config("step.yaml"), timing__duration=STEPS * DT, timing__resend_period=RESEND, output__series=series))
        probe.wait_matched(pub, procs=[sim])
        seen, skipped = 0, False
        answered_at = {}  # k -> monotonic s of our first answer to state k
        while sim.poll() is None:
            if not probe.spin_until(lambda: len(states) > seen or sim.poll() is not None, 20, []) \
                    or len(states) <= seen:
                break
            m = states[seen]
            seen += 1
            k = step_of_stamp(m.header.stamp.sec, m.header.stamp.nanosec, DT)
            if k == STEPS:
                continue  # the final state: the simulator exits
            if k == LOST and not skipped:
                skipped = True        # no answer: the simulator must publish state LOST again
                continue
            pub.publish(answer(k))    # (a state re-sent for another reason, e.g. a start-up loss, gets it again)
            answered_at.setdefault(k, time.monotonic())
            if k == LOST:
                # the simulator's command subscription keeps the latest message only: space these out
                for extra in (answer(k), answer(k - 2)):  # a second answer to the re-sent state, an old one
                    probe.spin_until(lambda: False, 0.05, [])
                    pub.publish(extra)
                probe.spin_until(lambda: False, 0.05, [])
        rc, _, err = wait_exit(sim, timeout=30)
    assert rc == 0, err
    assert steps(states) == list(range(STEPS + 1))
    lost = [arrivals[i] for i, m in enumerate(states) if steps([m]) == [LOST]]
    # state LOST was first sent after our answer to the state before it, and sent again RESEND s after that;
    # measured from our own answer, so a late take of the first copy here does not shrink the gap
    assert len(lost) >= 2 and lost[1] - answered_at[LOST - 1] >= RESEND
    assert "no answer to the state of step 3 for 0.2 s (timing.resend_period); published it again" in err
    # a probe for a controller has no command_session parameter: the first command it sends binds (its empty) session
    assert "has no command_session parameter: the first command accepted binds its session" in err
    resent, ignored = map(int, re.search(r"; (\d+) states re-sent for want of an answer, (\d+) repeated answers "
                                         r"ignored", err).groups())
    assert resent >= 1 and ignored >= 2
    # exactly the offline plant driven by the answers, each applied once
    run = load_series(series)
    assert list(run["k"]) == list(range(STEPS))
    plant = PlantRunner(load_params_file(config("step.yaml"))["sim"])
    for k in range(STEPS):
        np.testing.assert_array_equal(run["q"][k], plant.x[:2])
        np.testing.assert_array_equal(run["dq"][k], plant.x[2:])
        plant.advance(list(answer(k).data))
    final = states[-1]
    np.testing.assert_array_equal(list(final.position), plant.x[:2])


def test_lockstep_with_the_controller_node_survives_a_resend(ros_env, tmp_path):
    """The real controller answers the re-sent state with its earlier command and takes no extra step.

    A re-send is forced by a resend period shorter than a step takes, so most states go out twice;
    the trajectory must still equal ``blfanbg simulate``.
    """
    from blfanbg_ros.core.simulation import load_scenario, simulate
    cfg = config("step.yaml")
    series = str(tmp_path / "sim.npz")
    controller = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(cfg))
    sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(
        cfg, timing__duration=0.02, timing__resend_period=1e-4, output__series=series))
    rc, _, err = wait_exit(sim, timeout=120)
    assert rc == 0, err
    rc, _, cerr = stop(controller)
    assert rc == 0, cerr
    offline = simulate(load_scenario(cfg), duration=0.02)
    run = load_series(series)
    assert list(run["k"]) == list(range(200))
    np.testing.assert_allclose(run["q"], offline.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run["dq"], offline.dq, rtol=0, atol=1e-9)
    assert "states re-sent for want of an answer" in err
    # whichever state came again first (not always step 0), named as a step of the simulator's time line
    assert re.search(r"state of step \d+ came again \(the simulator did not get our command, or the publisher "
                     r"stamps every state alike: timing.time_source: clock for one that does not stamp\); sending it "
                     r"again", cerr), cerr[-3000:]
