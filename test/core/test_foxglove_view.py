"""The live view's mapping (core.foxglove_view) without ROS or a server: JointState fields to JSON, the URDF
the sim publishes, the link frames of the paper arm and of UR5, and the shipped Foxglove layout."""

import importlib.util
import math
import os
import re

import numpy as np
import pytest

from blfanbg_ros.core import foxglove_view as view
from blfanbg_ros.core import topics
from blfanbg_ros.core.rigid_body import link_poses
from blfanbg_ros.core.simulation import load_scenario
from blfanbg_ros.core.urdf import load_chain, resolve_package_uri, resolve_source, robot_description

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PAPER_URDF = os.path.join(ROOT, "urdf", "paper_2dof.urdf")


def _matrix(qt):
    """Rotation matrix of a unit quaternion (x, y, z, w): the inverse of view.quaternion, written out."""
    x, y, z, w = (qt[k] for k in "xyzw")
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _pose(t):
    T = np.eye(4)
    T[:3, :3] = _matrix(t["rotation"])
    T[:3, 3] = [t["translation"][k] for k in "xyz"]
    return T


def _world(transforms, frame, base):
    """A frame's pose in ``base`` by walking the parent links of a FrameTransforms message."""
    by_child = {t["child_frame_id"]: t for t in transforms["transforms"]}
    T = np.eye(4)
    while frame != base:
        t = by_child[frame]
        T = _pose(t) @ T
        frame = t["parent_frame_id"]
    return T


def test_quaternion_inverts_to_the_rotation_for_every_branch():
    rng = np.random.default_rng(7)
    cases = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    for _ in range(50):
        Q, _r = np.linalg.qr(rng.normal(size=(3, 3)))
        cases.append(Q * np.sign(np.linalg.det(Q)))
    for R in cases:
        qt = view.quaternion(R)
        assert sum(v * v for v in qt.values()) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(_matrix(qt), R, atol=1e-12)


def test_joint_signals_carry_the_fields_the_topic_uses_and_drop_non_finite():
    msg = view.joint_signals(topics.ERROR, 3, 7, "", ["joint1", "joint2"], [0.1, -0.2], [1.0, 2.0], [5.0, 6.0])
    assert msg == {"timestamp": {"sec": 3, "nsec": 7}, "frame_id": "", "name": ["joint1", "joint2"],
                   "position": [0.1, -0.2], "velocity": [1.0, 2.0], "effort": [5.0, 6.0]}
    bounds = view.joint_signals(topics.BOUNDS_UPPER, 0, 0, "", ["joint1"], [1.0], [0.0], [])
    assert set(bounds) == {"timestamp", "frame_id", "name", "position", "velocity"}  # FIELDS: no effort
    assert view.joint_signals(topics.TORQUE, 0, 0, "", ["joint1"], [math.inf], [], [1.0]) is None
    assert view.joint_signals(topics.JOINT_STATES, 0, 0, "", ["joint1"], [0.0], [math.nan], [0.0]) is None
    assert set(view.channels()) == set(topics.FIELDS) | {"/robot_description", "/tf"}
    assert all(view.SCHEMAS[s]["title"] == s for s in view.channels().values())


def test_the_sim_publishes_the_shipped_paper_urdf_and_a_urdf_arms_file():
    with open(PAPER_URDF, encoding="utf-8") as stream:
        assert robot_description(load_scenario(os.path.join(ROOT, "config", "step.yaml")).sim) == stream.read()
    sim = load_scenario(os.path.join(ROOT, "config", "ur5_step.yaml")).sim
    _kind, path, _tip = resolve_source(sim["arm.urdf"])
    with open(path, encoding="utf-8") as stream:
        assert robot_description(sim) == stream.read()
    assert robot_description({**sim, "arm.model": "planar_chain"}) is None


def test_paper_arm_frames_match_the_closed_form_in_any_joint_order():
    with open(PAPER_URDF, encoding="utf-8") as stream:
        arm = view.ArmView(stream.read())
    q1, q2 = 0.7, -1.1
    tf = arm.transforms(1, 2, ["joint2", "joint1"], [q2, q1])
    # links along +y of their frames, joints about +x, 1 m each (Table 1): the tip at the planar closed form
    tip = _world(tf, "tip", "base_link")[:3, 3]
    np.testing.assert_allclose(tip, [0.0, math.cos(q1) + math.cos(q1 + q2), math.sin(q1) + math.sin(q1 + q2)],
                               atol=1e-12)
    assert all(t["timestamp"] == {"sec": 1, "nsec": 2} for t in tf["transforms"])
    parents = {t["child_frame_id"]: t["parent_frame_id"] for t in tf["transforms"]}
    assert parents == {"link1": "base_link", "link2": "link1", "tip": "link2"}  # the URDF's tree
    assert arm.transforms(0, 0, ["joint1", "joint2"], [math.nan, 0.0]) is None
    with pytest.raises(ValueError, match="joint2"):
        arm.transforms(0, 0, ["joint1"], [0.0])


def test_ur5_frames_are_the_sims_kinematics_and_every_link_has_one_parent():
    sim = load_scenario(os.path.join(ROOT, "config", "ur5_step.yaml")).sim
    text = robot_description(sim)
    arm = view.ArmView(text)
    chain, names = load_chain(text)
    q = np.linspace(-1.0, 1.2, len(names))
    tf = arm.transforms(0, 0, names, q)
    children = [t["child_frame_id"] for t in tf["transforms"]]
    assert len(children) == len(set(children))
    T = link_poses(chain, q)
    tip = _world(tf, arm.tree.moving[-1], arm.tree.base)
    np.testing.assert_allclose(tip, T[len(names) - 1], atol=1e-12)
    meshes = re.findall(r'filename="(package://[^"]+)"', text)  # what the 3D panel asks the bridge for
    assert meshes and all(os.path.isfile(resolve_package_uri(uri) or "") for uri in meshes)
    assert resolve_package_uri("package://no_such_package/x.stl") is None


def test_the_shipped_layout_is_what_the_tool_writes():
    spec = importlib.util.spec_from_file_location("make_foxglove_layout",
                                                  os.path.join(ROOT, "tools", "make_foxglove_layout.py"))
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    with open(tool.TARGET, encoding="utf-8") as stream:
        assert stream.read() == tool.text(), "run python tools/make_foxglove_layout.py"

