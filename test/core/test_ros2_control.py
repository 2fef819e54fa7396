"""config/ros2_control/ statically: the controller_manager YAML, the ros2_control URDF and our topics agree."""

import importlib.util
import os
import xml.etree.ElementTree as ET

import yaml

from blfanbg_ros.core import schema, topics

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DIR = os.path.join(ROOT, "config", "ros2_control")
CONTROLLERS = os.path.join(DIR, "controllers.yaml")
URDF = os.path.join(DIR, "paper_2dof.ros2_control.urdf")


def tool():
    spec = importlib.util.spec_from_file_location("make_ros2_control", os.path.join(ROOT, "tools",
                                                                                   "make_ros2_control.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_urdf_is_what_the_tool_writes():
    """Generated from urdf/paper_2dof.urdf: the arm itself cannot drift from the package's URDF."""
    assert open(URDF, encoding="utf-8").read() == tool().render(), "run python tools/make_ros2_control.py"


def test_the_arm_is_the_package_urdf_plus_a_ros2_control_block():
    ours, theirs = ET.parse(URDF).getroot(), ET.parse(os.path.join(ROOT, "urdf", "paper_2dof.urdf")).getroot()
    blocks = ours.findall("ros2_control")
    assert len(blocks) == 1 and blocks[0].get("type") == "system"
    ours.remove(blocks[0])

    def shape(e):
        return e.tag, e.attrib, (e.text or "").strip(), [shape(c) for c in e]
    assert shape(ours) == shape(theirs)


def test_controllers_urdf_joints_and_topics_agree():
    cm = yaml.safe_load(open(CONTROLLERS, encoding="utf-8"))
    manager = cm["controller_manager"]["ros__parameters"]
    assert manager["joint_state_broadcaster"]["type"] == "joint_state_broadcaster/JointStateBroadcaster"
    assert manager["effort_controller"]["type"] == "effort_controllers/JointGroupEffortController"
    # JointGroupEffortController listens on <its name>/commands (Float64MultiArray); the broadcaster
    # publishes /joint_states: exactly our contract
    assert topics.COMMANDS == "/effort_controller/commands"
    assert topics.TYPES[topics.COMMANDS] == "std_msgs/msg/Float64MultiArray"
    assert topics.JOINT_STATES == "/joint_states" and topics.TYPES[topics.JOINT_STATES] == "sensor_msgs/msg/JointState"
    ctl = schema.load_params_file(os.path.join(ROOT, "config", "step.yaml"))["controller"]
    ordered = cm["effort_controller"]["ros__parameters"]["joints"]
    assert ordered == list(ctl["joints"])  # commands are in the order of `joints`: the controller's order

    robot = ET.parse(URDF).getroot()
    moving = [j.get("name") for j in robot.findall("joint") if j.get("type") in ("revolute", "continuous")]
    block = robot.find("ros2_control")
    assert moving == ordered == [j.get("name") for j in block.findall("joint")]
    for joint, lo, hi in zip(block.findall("joint"), ctl["torque.min"], ctl["torque.max"]):
        commands = joint.findall("command_interface")
        assert [c.get("name") for c in commands] == ["effort"], joint.get("name")
        limits = {p.get("name"): float(p.text) for p in commands[0].findall("param")}
        assert limits == {"min": lo, "max": hi}, joint.get("name")
        assert {s.get("name") for s in joint.findall("state_interface")} >= {"position", "velocity"}


def test_the_controllers_yaml_names_only_the_two_controllers_it_documents():
    manager = yaml.safe_load(open(CONTROLLERS, encoding="utf-8"))["controller_manager"]["ros__parameters"]
    assert {k for k, v in manager.items() if isinstance(v, dict)} == {"joint_state_broadcaster", "effort_controller"}
