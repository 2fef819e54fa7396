"""Parameters of both nodes: params file in, services out, runtime validation, start-up errors."""

from __future__ import annotations

import math

import pytest
from rcl_interfaces.msg import ParameterType

from conftest import config
from ros_probe import Probe, ros_args, stop, wait_exit

from blfanbg_ros.core import schema


@pytest.fixture
def probe(ros_env):
    with Probe() as p:
        yield p


def start(ros_env, module, cfg, **params):
    return ros_env.python(module, *ros_args(cfg, **params))


def close(a, b):
    if isinstance(a, list):
        return len(a) == len(b) and all(close(x, y) for x, y in zip(a, b))
    return a == b


@pytest.mark.parametrize("cfg", ["step_table5.yaml", "planar3_step.yaml"])
@pytest.mark.parametrize("block,module,node_name", [("controller", "blfanbg_ros.ros.controller_node", "blfanbg_controller"),
                                                    ("sim", "blfanbg_ros.ros.sim_node", "blfanbg_sim")])
def test_params_file_reads_back(ros_env, probe, cfg, block, module, node_name):
    # one node at a time: alone it waits for its partner, idle, and answers at once
    expected = schema.load_params_file(config(cfg))[block]
    proc = start(ros_env, module, config(cfg))
    client = probe.parameter_client(node_name, procs=[proc])
    got = probe.get_parameters(client, list(expected))
    for name, value in expected.items():
        assert close(got[name], value), (node_name, name, got[name], value)
    if block == "controller":
        # the ROS convention: false unless set (bringup and the launch file set it; a robot has no /clock)
        assert probe.get_parameters(client, ["use_sim_time"]) == {"use_sim_time": False}
    rc, _, err = stop(proc)
    assert rc == 0, err


def test_the_controllers_session_parameter_is_its_own_and_a_dumped_value_is_ignored(ros_env, probe):
    """command_session (read-only, drawn at start) is what the simulator binds at the handshake; a params file
    that carries one, such as a `ros2 param dump` of an earlier run, starts the node and is not taken."""
    from blfanbg_ros.core.command_gate import is_session, new_session
    dumped = new_session()
    proc = start(ros_env, "blfanbg_ros.ros.controller_node", config("step.yaml"), command_session=dumped)
    client = probe.parameter_client("blfanbg_controller", procs=[proc])
    session = probe.get_parameters(client, ["command_session"])["command_session"]
    assert is_session(session) and session != dumped
    refused = probe.set_parameters(client, {"command_session": new_session()})
    assert not refused.successful and "read-only" in refused.reason, refused.reason
    assert probe.get_parameters(client, ["command_session"])["command_session"] == session
    rc, _, err = stop(proc)
    assert rc == 0, err


NODE_OPTIONS = {
    "sim": {"timing": {"command_timeout": 3.5, "resend_period": 0.5, "realtime_period": 0.002,
                       "real_time_factor": 0.5, "max_batch": 7, "clock_period": 0.002, "progress_period": 2.0,
                       "max_lag": 2.5},
            "executor": "single_threaded"},
    "controller": {"state_timeout": 0.75, "stamp_rebase_timeout": 2.5, "state_timeout_action": "hold",
                   "output": {"diagnostic_topics": False}, "executor": "single_threaded",
                   "timing": {"time_source": "stamps", "max_dt": 0.0005, "max_state_age": 0.25}, "joint_states": {"reliability": "best_effort"},
                   "joint_mismatch_timeout": 4.0},
}


@pytest.mark.parametrize("block,module,node_name", [("controller", "blfanbg_ros.ros.controller_node", "blfanbg_controller"),
                                                    ("sim", "blfanbg_ros.ros.sim_node", "blfanbg_sim")])
def test_node_options_from_a_params_file_read_back(ros_env, probe, tmp_path, block, module, node_name):
    """The node-scope values (timing, watchdogs, executor, outputs), not the defaults, set in a params file."""
    import yaml

    doc = yaml.safe_load(open(config("step.yaml"), encoding="utf-8"))
    doc[node_name]["ros__parameters"].update(NODE_OPTIONS[block])
    path = tmp_path / "options.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    _, expected = schema.validate_block(block, schema.read_params_file(str(path))[block])
    assert all(expected[k] != v for k, v in schema.defaults(block, scope="node").items()
               if k not in ("timing.mode", "timing.duration", "timing.listeners", "output.series",
                            "timing.stamps"))  # stamps wall needs timing.mode realtime, which this run does not use
    proc = start(ros_env, module, str(path))
    client = probe.parameter_client(node_name, procs=[proc])
    got = probe.get_parameters(client, list(expected))
    assert got == expected
    rc, _, err = stop(proc)
    assert rc == 0, err


def test_descriptors_carry_schema(ros_env, probe):
    proc = start(ros_env, "blfanbg_ros.ros.controller_node", config("step.yaml"))
    client = probe.parameter_client("blfanbg_controller", procs=[proc])
    names = ["joints", "dt", "gains.surface1.beta", "blf.a", "metrics.jitter_window", "output.series"]
    d = dict(zip(names, probe.describe(client, names)))
    assert d["joints"].read_only and d["joints"].type == ParameterType.PARAMETER_STRING_ARRAY
    assert d["dt"].read_only and "[s]" in d["dt"].description
    assert d["dt"].floating_point_range[0].from_value == 0.0 and d["dt"].floating_point_range[0].to_value == 0.1
    assert "> 0.0" in d["dt"].additional_constraints and "<= 0.1" in d["dt"].additional_constraints
    assert not d["gains.surface1.beta"].read_only
    assert "each element in (0.0, 1.0)" in d["gains.surface1.beta"].additional_constraints
    assert d["blf.a"].floating_point_range[0].from_value == 0.0
    assert math.isinf(d["blf.a"].floating_point_range[0].to_value)
    assert d["output.series"].read_only
    stop(proc)


def test_runtime_changes_are_validated(ros_env, probe):
    proc = start(ros_env, "blfanbg_ros.ros.controller_node", config("step.yaml"))
    client = probe.parameter_client("blfanbg_controller", procs=[proc])

    result = probe.set_parameters(client, {"gains.surface1.beta": [1.5, 0.5]})
    assert not result.successful
    assert "gains.surface1.beta" in result.reason and "(0, 1)" in result.reason

    result = probe.set_parameters(client, {"gains.surface1.delta": [1000.0, 2000.0]})  # xi is 1800
    assert not result.successful
    assert "delta > xi" in result.reason

    result = probe.set_parameters(client, {"gains.surface1.delta": [1700.0, 1700.0]})
    assert not result.successful and "delta > xi" in result.reason
    result = probe.set_parameters(client, {"gains.surface1.delta": [1700.0, 1700.0],
                                           "gains.surface1.xi": [1500.0, 1500.0]})  # atomically consistent
    assert result.successful, result.reason

    result = probe.set_parameters(client, {"gains.surface1.alpha": [900.0, 800.0]})
    assert result.successful, result.reason
    got = probe.get_parameters(client, ["gains.surface1.alpha", "gains.surface1.delta"])
    assert got == {"gains.surface1.alpha": [900.0, 800.0], "gains.surface1.delta": [1700.0, 1700.0]}

    result = probe.set_parameters(client, {"gains.surface1.alpha": [900.0]})
    assert not result.successful and "one per joint" in result.reason

    result = probe.set_parameters(client, {"joints": ["a", "b"]})
    assert not result.successful and "read-only" in result.reason

    result = probe.set_parameters(client, {"blf.a": 1})
    assert not result.successful  # an integer for a double: rclpy's type check

    rc, _, err = stop(proc)
    assert rc == 0
    assert "parameters applied" in err and "gains.surface1.alpha = [900.0, 800.0]" in err


def test_sim_runtime_change(ros_env, probe):
    proc = start(ros_env, "blfanbg_ros.ros.sim_node", config("step.yaml"))
    client = probe.parameter_client("blfanbg_sim", procs=[proc])
    assert probe.set_parameters(client, {"torque.max": [15.0, 15.0]}).successful
    bad = probe.set_parameters(client, {"torque.max": [-30.0, 15.0]})
    assert not bad.successful and "torque.min < torque.max" in bad.reason
    assert not probe.set_parameters(client, {"timing.mode": "realtime"}).successful  # read-only
    assert probe.set_parameters(client, {"timing.command_timeout": 5.0}).successful
    assert not probe.set_parameters(client, {"timing.command_timeout": -1.0}).successful
    stop(proc)


def bad_config(tmp_path, old, new):
    text = open(config("step.yaml"), encoding="utf-8").read()
    assert old in text
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return str(path)


@pytest.mark.parametrize("module,old,new,expected", [
    ("blfanbg_ros.ros.controller_node", "beta: [0.5, 0.5]", "beta: [1.5, 0.5]", "gains.surface1.beta: element 0 is 1.5"),
    ("blfanbg_ros.ros.controller_node", "xi: [1800.0, 1800.0]", "xi: [2500.0, 1800.0]", "delta > xi"),
    ("blfanbg_ros.ros.sim_node", "dt: 0.0001", "dt: 1", "dt: expected double, got integer 1"),
    ("blfanbg_ros.ros.sim_node", "gravity: 9.81", "gravity: 9.81\n      gravityy: 9.81", "arm.gravityy: unknown parameter"),
])
def test_bad_params_file_exits_naming_the_parameter(ros_env, tmp_path, module, old, new, expected):
    proc = ros_env.python(module, *ros_args(bad_config(tmp_path, old, new)))
    rc, _, err = wait_exit(proc, timeout=60)
    assert rc == 2, err
    assert expected in err
    assert len([line for line in err.splitlines() if "error" in line]) == 1, err


@pytest.mark.parametrize("module", ["blfanbg_ros.ros.controller_node", "blfanbg_ros.ros.sim_node"])
@pytest.mark.parametrize("text,expected", [
    (None, "no such file"),
    ("blfanbg_sim:\n  ros__parameters:\n    dt: [1.0, 2\n", "malformed YAML at line 4, column 1"),
    ("blfanbg_sim:\n  ros__parameters:\n    torque:\n      max: [20.0, 20]\n",
     "torque.max: [20.0, 20] mixes double and integer, rule: an array holds one type"),
    ("blfanbg_sim:\n  ros__parameters: 5\n", "Cannot have a value before ros__parameters"),  # rcl's own words
])
def test_unreadable_params_file_is_one_line_not_a_traceback(ros_env, tmp_path, module, text, expected):
    """rcl parses --params-file inside rclpy.init; its failure is reported like any other start-up error."""
    path = tmp_path / "file.yaml"
    if text is not None:
        path.write_text(text, encoding="utf-8")
    proc = ros_env.python(module, "--ros-args", "--params-file", str(path))
    rc, _, err = wait_exit(proc, timeout=60)
    assert rc == 2, err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if ": error: " in line]
    assert len(lines) == 1 and expected in lines[0] and str(path) in lines[0], err


@pytest.mark.parametrize("module,node_name,text", [
    ("blfanbg_ros.ros.controller_node", "blfanbg_controller", "blfanbg_sim:\n  ros__parameters:\n    dt: 0.0001\n"),
    ("blfanbg_ros.ros.sim_node", "blfanbg_sim", "/**:\n  ros__parameters:\n    dt: 0.0001\n"),
    ("blfanbg_ros.ros.sim_node", "blfanbg_sim", ""),
])
def test_a_params_file_without_the_nodes_block_is_refused(ros_env, tmp_path, module, node_name, text):
    """rclpy would start the node on the defaults; the node exits 2 with one line instead."""
    path = tmp_path / "other.yaml"
    path.write_text(text, encoding="utf-8")
    proc = ros_env.python(module, "--ros-args", "--params-file", str(path))
    rc, _, err = wait_exit(proc, timeout=60)
    assert rc == 2, err
    lines = [line for line in err.splitlines() if ": error: " in line]
    assert len(lines) == 1 and f"no {node_name} block, rule: a params file names each node" in lines[0], err
    assert "Traceback" not in err


@pytest.mark.parametrize("module", ["blfanbg_ros.ros.controller_node", "blfanbg_ros.ros.sim_node"])
def test_an_output_file_that_cannot_be_written_is_refused_at_start(ros_env, module):
    proc = ros_env.python(module, *ros_args(config("step.yaml"), output__series="/nonexistent_blfanbg_dir/x.npz"))
    rc, _, err = wait_exit(proc, timeout=60)
    assert rc == 2, err
    assert "output.series: directory /nonexistent_blfanbg_dir does not exist" in err and "Traceback" not in err


def test_bad_node_only_value_exits(ros_env):
    proc = ros_env.python("blfanbg_ros.ros.sim_node", *ros_args(config("step.yaml"), timing__mode="fast"))
    rc, _, err = wait_exit(proc, timeout=60)
    assert rc == 2
    assert "timing.mode" in err and "lockstep" in err


def test_node_options_are_in_the_schema_and_its_docs():
    """timing.*, output.*, executor and the watchdogs come from params_schema.yaml like the rest."""
    docs = open(config("../docs/parameters.md"), encoding="utf-8").read()
    for block in ("sim", "controller"):
        options = schema.params_for(block, "node")
        assert options, block
        for p in options.values():
            assert p.description and f"| `{p.name}` |" in docs, p.name
    assert {"timing.mode", "timing.command_timeout", "executor"} <= set(schema.params_for("sim", "node"))
    assert {"state_timeout", "state_timeout_action", "output.diagnostic_topics"} <= set(
        schema.params_for("controller", "node"))


def test_offline_tools_validate_node_options_and_leave_them_out_of_the_scenario(tmp_path):
    good = bad_config(tmp_path, "    initial:\n", "    timing:\n      mode: realtime\n    initial:\n")  # sim block
    blocks = schema.load_params_file(good)
    assert "timing.mode" not in blocks["sim"]
    assert schema.validate_block("sim", schema.read_params_file(good)["sim"])[1]["timing.mode"] == "realtime"
    wrong = bad_config(tmp_path, "    initial:\n", "    timing:\n      mode: fast\n    initial:\n")
    with pytest.raises(schema.ParameterError, match="timing.mode: value is 'fast', rule one_of"):
        schema.load_params_file(wrong)
