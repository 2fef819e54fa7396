"""Issue 12, item 8, the nodes' side: --help, a joint mismatch, counters across runs, torques after the run.

(The repeated-stamp time line is a core policy: test/core/test_policies.py.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from conftest import config, freeze
from ros_probe import Probe, ros_args, stop, wait_exit

from blfanbg_ros.core import topics
from blfanbg_ros.core.run_series import load_series
from blfanbg_ros.core.simulation import load_scenario, simulate


@pytest.mark.parametrize("module", ["sim_node", "controller_node", "recorder_node"])
def test_help_prints_usage_and_starts_nothing(ros_env, module):
    proc = ros_env.python(f"blfanbg_ros.ros.{module}", "--help")
    rc, out, err = wait_exit(proc, timeout=60)  # the old nodes started and waited for a peer: a timeout
    assert rc == 0, err
    assert out.startswith(f"usage: {module} [-h] [--ros-args")
    assert "waiting for" not in err and "recording" not in err


def test_a_joint_mismatch_ends_the_controller_with_one_line(ros_env):
    """A simulator started with other joints than the controller's: the old pair waited for ever
    (every state dropped, so no command, so no step).  The controller logs the mismatch as an error
    and after joint_mismatch_timeout exits with status 1 and one line naming the field and the rule."""
    cfg = config("step.yaml")
    sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(cfg, joints="[a, b]"))
    controller = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(cfg, joint_mismatch_timeout=1.0))
    rc, _, err = wait_exit(controller, timeout=90)
    stop(sim)
    assert rc == 1, err
    assert "no command can be sent; exiting after joint_mismatch_timeout = 1 s" in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("blfanbg_controller: error: joints: /joint_states names ['a', 'b'], this controller "
                           "controls ['joint1', 'joint2'] (missing ['joint1', 'joint2']) for "), last
    assert last.endswith("rule: the simulator's and the controller's joints must match; stopped after "
                         "joint_mismatch_timeout = 1 s"), last


def breached_steps(zeta) -> int:
    return int(np.sum(np.any(np.abs(np.asarray(zeta)) >= 1.0, axis=1)))


def test_a_new_run_starts_the_controllers_counters_at_zero(ros_env, tmp_path):
    """Two runs against one controller: its summary counts the second run only (the old one said
    "barrier breached at" both runs' steps, and both runs' commands)."""
    cfg = config("step.yaml")
    # joint_side_damping (0.06 N*m*s/rad): the step overshoots through y_max from 0.226 s on, so each run breaches
    reading = {"drive.reading": "joint_side_damping"}
    duration = 0.3
    offline = simulate(load_scenario(cfg, {"sim": reading, "controller": reading}), duration=duration)
    per_run = breached_steps(offline.zeta)
    assert per_run > 0
    controller = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(cfg, drive__reading="joint_side_damping"))
    for i in range(2):
        sim = ros_env.python("blfanbg_ros.ros.sim_node",
                             *ros_args(cfg, drive__reading="joint_side_damping", timing__duration=duration,
                                       output__series=str(tmp_path / f"s{i}.npz")))
        rc, _, err = wait_exit(sim, timeout=120)
        assert rc == 0, err
    rc, _, err = stop(controller)
    assert rc == 0, err
    assert "time went back from step 3000 to 0" in err
    summary = next(line for line in err.splitlines() if "stopped: " in line)
    steps = len(offline.t)
    assert f"stopped: {steps + 1} commands" in summary, summary  # states 0..3000 of the second run
    # the final state (step 3000) is answered too; offline has no row for it, so allow its one breach
    assert any(f"barrier breached at {n} steps" in summary for n in (per_run, per_run + 1)), (per_run, summary)
    assert "0 states dropped" in summary


def test_no_watchdog_torque_after_the_simulator_left(ros_env):
    """After the run, a recorder (here the probe, counted by timing.listeners as bringup --record does)
    still subscribes to the commands: the old state watchdog took it for the simulator and its zero
    torques went into the bag.  They must not: nothing labelled 'watchdog' after the simulator left."""
    cfg = config("step.yaml")
    with Probe() as probe:
        commands = probe.collect(Float64MultiArray, topics.COMMANDS, qos=1000)
        for name in topics.FIELDS:  # the controller's outputs, so it holds no first command for want of them
            if name not in (topics.JOINT_STATES, topics.DISTURBANCE):
                probe.collect(JointState, name)
        controller = ros_env.python("blfanbg_ros.ros.controller_node",
                                    *ros_args(cfg, timing__listeners=1, state_timeout=0.5))
        sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(cfg, timing__duration=0.05))
        assert probe.spin_until(lambda: sim.poll() is not None, 120, [controller]), "the run did not end"
        rc, _, err = wait_exit(sim, timeout=10)
        assert rc == 0, err
        probe.spin_until(lambda: False, 2.5)  # five state timeouts after the run
        rc, _, cerr = stop(controller)
    assert rc == 0, cerr
    labels = [c.layout.dim[0].label for c in commands if c.layout.dim]
    # after the answer to the final state, nothing (a 0.5 s stall of a loaded machine in the middle of the run
    # is a real state timeout, and its watchdog command there is right)
    last = max((i for i, label in enumerate(labels) if label.startswith("step:")), default=-1)
    assert last >= 0 and labels[last + 1:] == [], labels[last + 1:]
    assert labels[last] == "step:500"  # the final state's step (0.05 s at 1e-4 s)
    if "watchdog" not in labels:
        assert "publishing zero torque" not in cerr


def test_sigusr1_prints_the_python_stacks_and_the_node_runs_on(ros_env, tmp_path):
    """``kill -USR1`` on a node that looks hung (the lockstep stall seen once, docs/ros.md) shows where its
    threads wait; without the handler SIGUSR1 would kill the node.  The controller alone waits for states:
    its main thread is in the executor's wait, inside ``spin``."""
    log = tmp_path / "controller.log"
    with open(log, "w", encoding="utf-8") as stream:
        controller = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(config("step.yaml")),
                                    stdout=stream, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60
    while "waiting for /joint_states" not in log.read_text() and controller.poll() is None \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    assert controller.poll() is None, log.read_text()
    # the line is logged just before the node starts to spin: ask again until a dump shows it there
    deadline = time.monotonic() + 20
    while " in spin\n" not in log.read_text() and controller.poll() is None and time.monotonic() < deadline:
        os.kill(controller.pid, signal.SIGUSR1)
        time.sleep(0.5)
    text = log.read_text()
    assert "Current thread" in text and ", line " in text and " in spin\n" in text and " in run_node\n" in text, text
    assert controller.poll() is None, text  # it runs on
    rc, _, _ = stop(controller)
    assert rc == 0, log.read_text()
    assert "stopped: 0 commands" in log.read_text()


def _wait_line(proc, prefix, timeout=60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if line.startswith(prefix):
            return line
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f"no {prefix!r} from {proc.args}: rc={proc.poll()}")


@pytest.mark.serial
def test_states_lost_before_the_controller_took_them_are_counted(ros_env):
    """Issue 12 item 4: a burst of 3000 states while the controller cannot take them (SIGSTOP), from a writer
    whose history of 10 is overwritten before the controller can ask for what it missed.  The old controller
    counted nothing; now Fast DDS's sample-lost events reach its summary and /diagnostics.  They count what the
    writer's history lost, not what the controller's own queue of 16 overwrote once the burst arrived, so taken
    (answered or dropped) + lost is at most the 3000 sent (measured: 2521 and 3000 in two runs)."""
    import re
    import sys
    pub_script = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bagtool_pub.py")
    controller = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(config("step.yaml")))
    pub = ros_env.spawn([sys.executable, pub_script, "--topics", topics.JOINT_STATES, "--count", "3000",
                         "--rate", "1e9", "--depth", "10", "--dt", "0.0001", "--go-on-stdin",
                         "--linger", "4.0"], stdin=subprocess.PIPE)  # linger > Fast DDS's 3 s heartbeat
    _wait_line(pub, "MATCHED")
    freeze(controller.pid)   # stopped before the burst starts (a burst read before the stop landed loses nothing)
    try:
        pub.stdin.write("go\n")
        pub.stdin.flush()
        _wait_line(pub, "PUBLISHED")
    finally:
        os.kill(controller.pid, signal.SIGCONT)
    assert pub.wait(timeout=30) == 0, pub.stderr.read()
    rc, _, err = stop(controller)
    assert rc == 0, err
    summary = next(line for line in err.splitlines() if "stopped: " in line)
    m = re.search(r"stopped: (\d+) commands .*?, (\d+) states dropped, .*, (\d+) states lost before", summary)
    assert m, summary
    answered, dropped, lost = (int(g) for g in m.groups())
    assert lost > 0, summary
    assert answered + dropped + lost <= 3000, summary
