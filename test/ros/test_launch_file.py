"""launch/bringup.launch.py, checked without ``launch``/``launch_ros`` (not installable here).

The file is read as Python source: every Node it starts must name an installed executable and the
node's own name, and every parameter it sets must exist in the schema (or the recorder) for that node.
It was not run under ``ros2 launch``; docs/ros.md says so.
"""

from __future__ import annotations

import ast
import os
import re

from conftest import ROOT

from blfanbg_ros.core import schema

LAUNCH = os.path.join(ROOT, "launch", "bringup.launch.py")
NODE_NAMES = {"sim_node": "blfanbg_sim", "controller_node": "blfanbg_controller", "recorder_node": "blfanbg_recorder"}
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
    assert {exe for _, exe, _, _ in launched} == {"sim_node", "controller_node", "recorder_node"}
    for package, exe, name, _ in launched:
        assert package == "blfanbg_ros" and exe in scripts, exe
        assert name == NODE_NAMES[exe]
    from blfanbg_ros.ros.controller_node import NODE_NAME as CONTROLLER
    from blfanbg_ros.ros.sim_node import NODE_NAME as SIM
    assert (NODE_NAMES["sim_node"], NODE_NAMES["controller_node"]) == (SIM, CONTROLLER)


def test_launch_parameters_exist_for_their_node():
    recorder = open(os.path.join(ROOT, "blfanbg_ros", "ros", "recorder_node.py"), encoding="utf-8").read()
    recorder_params = set(re.findall(r'declare_parameter\("(\w+)"', recorder))
    for _, exe, _, params in nodes():
        known = recorder_params if exe == "recorder_node" else set(schema.params_for(BLOCK[exe]))
        assert params and set(params) <= known, (exe, set(params) - known)


def test_launch_file_is_installed_and_default_config_ships():
    setup = open(os.path.join(ROOT, "setup.py"), encoding="utf-8").read()
    assert "glob('launch/*.launch.py')" in setup
    assert os.path.exists(os.path.join(ROOT, "config", "step.yaml"))
    assert "'config', 'step.yaml'" in open(LAUNCH, encoding="utf-8").read()
