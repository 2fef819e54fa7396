"""Realtime (free-running) mode: wall-clock paced, held torque, missed-command steps reported."""

from __future__ import annotations

import re

import pytest

from conftest import config
from ros_probe import ros_args, stop, wait_exit

pytestmark = pytest.mark.serial  # wall-clock timing: run alone (conftest, make test)


def test_realtime_run_reports_missed_commands(ros_env, tmp_path):
    cfg = config("step.yaml")
    controller = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(cfg, timing__mode="realtime"))
    sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(cfg, timing__mode="realtime", timing__duration=0.3))
    rc, _, err = wait_exit(sim, timeout=60)
    assert rc == 0, err
    line = next(l for l in err.splitlines() if "finished: " in l)
    assert "realtime" in line
    m = re.search(r"(\d+) of (\d+) steps ran without a fresh command", line)
    assert m, line
    missed, steps = int(m.group(1)), int(m.group(2))
    assert steps == 3000
    # a 1 ms timer runs batches of 10 steps at dt = 1e-4 s: at most one step per batch has a fresh command
    assert missed >= steps * 0.5
    rc, _, cerr = stop(controller)
    assert rc == 0, cerr
    computed = int(re.search(r"stopped: (\d+) commands", cerr).group(1))
    # at most one per state published (steps 0 .. 3000, the final one included); a machine fast enough answers
    # every one (this session's clean-clone CI: 3000), where the old bound "< steps" assumed some were dropped
    assert 0 < computed <= steps + 1
    # each step with a fresh command used one the controller sent, and some steps had one
    assert 0 < steps - missed <= computed


def test_realtime_paces_sim_time_to_wall_time(ros_env):
    cfg = config("step.yaml")
    controller = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(cfg, timing__mode="realtime"))
    sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(cfg, timing__mode="realtime", timing__duration=0.2,
                                                          timing__real_time_factor=0.25))
    rc, _, err = wait_exit(sim, timeout=60)
    assert rc == 0, err
    wall = float(re.search(r"in ([0-9.]+) s wall", err).group(1))
    assert 0.75 <= wall <= 1.6  # 0.2 s of sim time at a quarter of real time
    stop(controller)


def test_bringup_realtime(ros_env):
    proc = ros_env.python("blfanbg_ros.cli.main", "bringup", config("step.yaml"), "--duration", "0.1", "--mode", "realtime")
    rc, out, err = wait_exit(proc, timeout=60)
    assert rc == 0, err
    assert re.search(r"realtime: 1000 steps, \d+ ran without a fresh command", out), out


def test_the_simulators_wall_stamps_pass_max_state_age(ros_env):
    """The simulator stamping wall-clock due times (timing.stamps wall) and the controller checking their age
    (time_source stamps, max_state_age) read one clock: the run is controlled and no state is called old.  The
    limit is generous (2 s) because a loaded machine may run the simulator late, and a late state is old."""
    cfg = config("step.yaml")
    controller = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(
        cfg, timing__mode="realtime", timing__time_source="stamps", timing__max_state_age=2.0))
    sim = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(cfg, timing__mode="realtime", timing__stamps="wall",
                                                              timing__duration=0.3))
    rc, _, err = wait_exit(sim, timeout=60)
    assert rc == 0, err
    rc, _, cerr = stop(controller)
    assert rc == 0, cerr
    assert int(re.search(r"stopped: (\d+) commands", cerr).group(1)) > 0, cerr
    assert "old_stamp" not in cerr, cerr
