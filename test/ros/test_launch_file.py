"""launch/bringup.launch.py, checked without ``launch``/``launch_ros`` (not installable here).

The file is read as Python source: every Node it starts must name an installed executable and the
node's own name, and every parameter it sets must exist in the schema (or the recorder) for that node.
``generate_launch_description`` is also run against small stand-ins for the launch classes it uses, to
see the values a launch argument becomes (launch_ros reads a substituted parameter value as YAML).
"""

from __future__ import annotations

import ast
import os
import re
import sys
import types

import pytest
import yaml

from conftest import ROOT

from blfanbg_ros.core import schema

LAUNCH = os.path.join(ROOT, "launch", "bringup.launch.py")
NODE_NAMES = {"sim_node": "blfanbg_sim", "controller_node": "blfanbg_controller", "recorder_node": "blfanbg_recorder",
              "foxglove_bridge_node": "blfanbg_foxglove"}
BLOCK = {"sim_node": "sim", "controller_node": "controller"}


def nodes():
    tree = ast.parse(open(LAUNCH, encoding="utf-8").read(), LAUNCH)
    found = []
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, "id", None) == "Node":
            kw = {k.arg: k.value for k in call.keywords}
            params = []
            for item in kw["parameters"].elts:
                if isinstance(item, ast.Dict):
                    params += [ast.literal_eval(k) for k in item.keys]
            found.append((ast.literal_eval(kw["package"]), ast.literal_eval(kw["executable"]),
                          ast.literal_eval(kw["name"]), params))
    return found


def test_launch_nodes_are_installed_executables_with_their_own_names():
    setup = open(os.path.join(ROOT, "setup.py"), encoding="utf-8").read()
    scripts = set(re.findall(r"'(\w+) = blfanbg_ros\.[\w.]+:main'", setup))
    launched = nodes()
    assert {exe for _, exe, _, _ in launched} == {"sim_node", "controller_node", "recorder_node", "foxglove_bridge_node"}
    for package, exe, name, _ in launched:
        assert package == "blfanbg_ros" and exe in scripts, exe
        assert name == NODE_NAMES[exe]
    from blfanbg_ros.ros.controller_node import NODE_NAME as CONTROLLER
    from blfanbg_ros.ros.foxglove_bridge_node import NODE_NAME as FOXGLOVE
    from blfanbg_ros.ros.sim_node import NODE_NAME as SIM
    assert (NODE_NAMES["sim_node"], NODE_NAMES["controller_node"]) == (SIM, CONTROLLER)
    assert NODE_NAMES["foxglove_bridge_node"] == FOXGLOVE


def test_launch_parameters_exist_for_their_node():
    recorder = open(os.path.join(ROOT, "blfanbg_ros", "ros", "recorder_node.py"), encoding="utf-8").read()
    recorder_params = set(re.findall(r'declare_parameter\("(\w+)"', recorder))
    bridge = open(os.path.join(ROOT, "blfanbg_ros", "ros", "foxglove_bridge_node.py"), encoding="utf-8").read()
    own = {"recorder_node": recorder_params, "foxglove_bridge_node": set(re.findall(r'declare_parameter\("(\w+)"', bridge))}
    for _, exe, _, params in nodes():
        known = own[exe] if exe in own else set(schema.params_for(BLOCK[exe])) | {"use_sim_time"}
        assert params and set(params) <= known, (exe, set(params) - known)


def test_the_controller_follows_the_simulators_clock_in_launch_and_bringup():
    """use_sim_time is false unless set (the ROS convention); where our simulator provides /clock, both set it."""
    assert [p for _, exe, _, p in nodes() if exe == "controller_node"][0].count("use_sim_time") == 1
    launch = open(LAUNCH, encoding="utf-8").read()
    assert "'use_sim_time': True" in launch
    bringup = open(os.path.join(ROOT, "blfanbg_ros", "cli", "bringup.py"), encoding="utf-8").read()
    assert '"use_sim_time": True' in bringup  # in the controller's block of bringup's overrides file


def test_launch_file_is_installed_and_default_config_ships():
    setup = open(os.path.join(ROOT, "setup.py"), encoding="utf-8").read()
    assert "glob('launch/*.launch.py')" in setup
    assert os.path.exists(os.path.join(ROOT, "config", "step.yaml"))
    assert "'config', 'step.yaml'" in open(LAUNCH, encoding="utf-8").read()


class _Recorded:
    """A stand-in launch class: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stand_ins(monkeypatch):
    names = {"launch": ["LaunchDescription"], "launch.actions": ["DeclareLaunchArgument", "Shutdown"],
             "launch.conditions": ["IfCondition"],
             "launch.substitutions": ["LaunchConfiguration", "PathJoinSubstitution", "PythonExpression"],
             "launch_ros.actions": ["Node"], "launch_ros.substitutions": ["FindPackageShare"]}
    for module, classes in names.items():
        m = types.ModuleType(module)
        for c in classes:
            setattr(m, c, type(c, (_Recorded,), {}))
        monkeypatch.setitem(sys.modules, module, m)
    monkeypatch.setitem(sys.modules, "launch_ros", types.ModuleType("launch_ros"))


def _perform(value, arguments):
    """What launch makes of a substitution, given the launch arguments (strings, as on the command line)."""
    if isinstance(value, str):
        return value
    if isinstance(value, list):
        return "".join(_perform(v, arguments) for v in value)
    kind = type(value).__name__
    if kind == "LaunchConfiguration":
        return arguments[value.args[0]]
    if kind == "PythonExpression":
        return str(eval(_perform(value.args[0], arguments)))  # noqa: S307 - what launch's PythonExpression does
    raise AssertionError(f"no stand-in for {kind}")


@pytest.mark.parametrize("duration", ["2", "2.0", "0", "1e1"])
def test_duration_reaches_the_simulator_as_a_double(monkeypatch, duration):
    """launch_ros YAML-reads a substituted value, so duration:=2 would be the integer 2 the schema refuses."""
    _stand_ins(monkeypatch)
    namespace = {}
    exec(compile(open(LAUNCH, encoding="utf-8").read(), LAUNCH, "exec"), namespace)  # noqa: S102
    description = namespace["generate_launch_description"]()
    arguments = {"mode": "lockstep", "record": "", "duration": duration, "params_file": "step.yaml"}
    sim = [a for a in description.args[0] if type(a).__name__ == "Node" and a.kwargs["name"] == "blfanbg_sim"][0]
    given = {k: yaml.safe_load(_perform(v, arguments)) for d in sim.kwargs["parameters"] if isinstance(d, dict)
             for k, v in d.items()}
    assert type(given["timing.duration"]) is float and given["timing.duration"] == float(duration)
    for name, value in given.items():
        schema.validate_value(name, value, 2)


def test_namespace_puts_every_node_under_it(monkeypatch):
    """namespace:=/arm1 reaches every Node (issue 12 item 9's launch argument), and it defaults to none."""
    _stand_ins(monkeypatch)
    namespace = {}
    exec(compile(open(LAUNCH, encoding="utf-8").read(), LAUNCH, "exec"), namespace)  # noqa: S102
    description = namespace["generate_launch_description"]()
    declared = {a.args[0]: a.kwargs.get("default_value") for a in description.args[0]
                if type(a).__name__ == "DeclareLaunchArgument"}
    assert declared["namespace"] == ""
    launched = [a for a in description.args[0] if type(a).__name__ == "Node"]
    assert {a.kwargs["name"] for a in launched} == set(NODE_NAMES.values())
    for node in launched:
        assert _perform(node.kwargs["namespace"], {"namespace": "/arm1"}) == "/arm1", node.kwargs["name"]
