"""The live Foxglove view of a run, as JSON messages (no ROS, no foxglove import).

``blfanbg_ros.ros.foxglove_bridge_node`` subscribes to the package's topics and hands each message's fields
to the functions here; what they return is what the Foxglove WebSocket channels carry, JSON-encoded:

* every JointState topic of the contract (``topics.FIELDS``) becomes a channel of the same name with schema
  ``blfanbg.JointSignals``: ``timestamp`` (the message's stamp), ``name`` and the arrays the topic uses
  (``position`` / ``velocity`` / ``effort``, with the meanings ``topics.FIELDS`` gives); so
  ``/joint_states.position[0]`` is q_1 and ``/blfanbg_controller/bounds/upper.position[0]`` its bound;
* ``/robot_description`` (schema ``std_msgs/msg/String``, ``{"data": urdf}``): what the 3D panel's URDF
  layer loads;
* ``/tf`` (schema ``foxglove.FrameTransforms``): every link frame of the URDF, for the 3D panel.  The chain's
  link poses are ``rigid_body.link_poses`` of the measured q, the sim's own kinematics (no second FK);
  each frame is sent in its URDF parent link, as robot_state_publisher does, so the panel's lines between
  frames draw the arm; fixed joints and joints off the chain are their URDF origins (``urdf.frame_tree``).

A message with a non-finite value is not sent (JSON has no NaN, and nothing non-finite is published): the
functions return None and the bridge counts it.
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Sequence

import numpy as np

from blfanbg_ros.core import topics
from blfanbg_ros.core.rigid_body import link_poses
from blfanbg_ros.core.urdf import frame_tree

DESCRIPTION_TOPIC = topics.ROBOT_DESCRIPTION
TF_TOPIC = "/tf"
JOINT_SIGNALS = "blfanbg.JointSignals"
FRAME_TRANSFORMS = "foxglove.FrameTransforms"
STRING = "std_msgs/msg/String"

# The JointState topics the view forwards (everything per-joint the sim and the controller publish).
JOINT_TOPICS = tuple(t for t in topics.FIELDS)

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_NUMBERS = {"type": "array", "items": {"type": "number"}}
_VECTOR3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUATERNION = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}

# schema name -> JSON schema (its "title" is the name Foxglove matches: foxglove.FrameTransforms is its own)
SCHEMAS: Dict[str, dict] = {name: {"title": name, **schema} for name, schema in {
    JOINT_SIGNALS: {"type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "name": {"type": "array", "items": {"type": "string"}},
        "position": _NUMBERS, "velocity": _NUMBERS, "effort": _NUMBERS}},
    STRING: {"type": "object", "properties": {"data": {"type": "string"}}},
    FRAME_TRANSFORMS: {"type": "object", "properties": {"transforms": {"type": "array", "items": {
        "type": "object", "properties": {
            "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
            "translation": _VECTOR3, "rotation": _QUATERNION}}}}},
}.items()}


def channels() -> Dict[str, str]:
    """Foxglove topic -> schema name of every channel the view serves."""
    return {**{t: JOINT_SIGNALS for t in JOINT_TOPICS}, DESCRIPTION_TOPIC: STRING, TF_TOPIC: FRAME_TRANSFORMS}


def _time(sec: int, nanosec: int) -> dict:
    return {"sec": int(sec), "nsec": int(nanosec)}


def _finite(values: Sequence[float]) -> Optional[List[float]]:
    out = [float(v) for v in values]
    return out if all(map(math.isfinite, out)) else None


def joint_signals(topic: str, sec: int, nanosec: int, frame_id: str, names: Sequence[str],
                  position: Sequence[float], velocity: Sequence[float], effort: Sequence[float]) -> Optional[dict]:
    """The ``blfanbg.JointSignals`` message of a JointState on ``topic``: the arrays ``topics.FIELDS`` says
    the topic uses (the others are left out), or None if one holds a non-finite value."""
    used = topics.FIELDS[topic]
    msg = {"timestamp": _time(sec, nanosec), "frame_id": frame_id, "name": list(names)}
    for field, values in (("position", position), ("velocity", velocity), ("effort", effort)):
        if field in used:
            checked = _finite(values)
            if checked is None:
                return None
            msg[field] = checked
    return msg


def description(text: str) -> dict:
    return {"data": text}


def quaternion(R: np.ndarray) -> Dict[str, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method: the largest of the four first)."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > max(R[0, 0], R[1, 1], R[2, 2]):
        s = 2.0 * math.sqrt(1.0 + t)
        q = ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s)
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = (0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s)
    elif R[1, 1] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = ((R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = ((R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s)
    return dict(zip("xyzw", (float(v) for v in q)))


def _transform(stamp: dict, parent: str, child: str, R: np.ndarray, p: np.ndarray) -> dict:
    return {"timestamp": stamp, "parent_frame_id": parent, "child_frame_id": child,
            "translation": dict(zip("xyz", (float(v) for v in p))), "rotation": quaternion(R)}


class ArmView:
    """The frame transforms of one URDF arm (the text the sim publishes on robot_description)."""

    def __init__(self, urdf_text: str) -> None:
        self.tree = frame_tree(urdf_text)

    def transforms(self, sec: int, nanosec: int, names: Sequence[str], q: Sequence[float]) -> Optional[dict]:
        """``foxglove.FrameTransforms`` of every link at the joint angles ``q`` (matched to the chain by
        ``names``, in any order), or None if q is not finite.  A ValueError names a missing chain joint."""
        tree = self.tree
        where = {name: i for i, name in enumerate(names)}
        missing = [j for j in tree.joints if j not in where]
        if missing:
            raise ValueError(f"joint_states: no position for the URDF chain joint(s) {missing} (names {list(names)})")
        angles = _finite([q[where[j]] for j in tree.joints])
        if angles is None:
            return None
        stamp = _time(sec, nanosec)
        T = link_poses(tree.chain, np.array(angles))  # moving frames in base
        out = []
        for i, child in enumerate(tree.moving):
            parent_in_base = (T[i - 1] if i else np.eye(4)) @ tree.leads[i]
            rel = np.linalg.solve(parent_in_base, T[i])  # the child in its URDF parent link
            out.append(_transform(stamp, tree.parents[i], child, rel[:3, :3], rel[:3, 3]))
        out += [_transform(stamp, parent, child, R, p) for parent, child, R, p in tree.fixed]
        return {"transforms": out}
