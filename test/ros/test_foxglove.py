"""The live Foxglove view over real DDS: sim_node latches robot_description, the bridge serves it, the joint
signals and the link transforms on a Foxglove WebSocket (``foxglove.sdk.v1``, the Foxglove WebSocket
protocol), and a plain WebSocket client decodes what arrives and checks it against what was published."""

from __future__ import annotations

import asyncio
import json
import math
import os
import re
import shutil
import socket
import struct
import sys
import time

import pytest

from conftest import ROOT, config

import foxglove  # noqa: F401  (a test dependency, requirements-dev.txt: missing, the test fails, not skips)
import websockets

# foxglove-sdk 0.30 speaks the Foxglove WebSocket protocol as "foxglove.sdk.v1" (it refuses a handshake that
# offers only the older name "foxglove.websocket.v1"); the frames are the same: JSON text ops, binary data
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01  # server binary opcode: u8 op, u32 subscription id, u64 log time, payload
Q = [0.3, 0.4]       # rad, published on /joint_states in the order (joint2, joint1): the bridge matches by name
UPPER = [1.25, -0.5]  # rad, on /blfanbg_controller/bounds/upper
WANTED = ("/joint_states", "/blfanbg_controller/bounds/upper", "/robot_description", "/tf")


def _port_of(proc, deadline, line_pattern=r".*ws://127\.0\.0\.1:(\d+).*"):
    """The port in the first line of ``proc``'s stderr that matches ``line_pattern`` (the bridge's log line once it
    serves; port 0: the OS picked a free one)."""
    seen = []
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        seen.append(line)
        m = re.fullmatch(line_pattern, line.rstrip("\n"))
        if m:
            return int(m.group(1))
    raise AssertionError("never said where the view is served:\n" + "".join(seen))


async def _view(port, publish, deadline):
    """Subscribe to WANTED, publishing with ``publish()`` meanwhile; return topic -> decoded JSON message."""
    got = {}
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, max_size=None,
                                  proxy=None) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        subscribed = {}  # subscription id -> topic
        while len(got) < len(WANTED) and time.monotonic() < deadline:
            publish()
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.1)
            except asyncio.TimeoutError:
                continue
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    subs = []
                    for ch in op["channels"]:
                        if ch["topic"] in WANTED and ch["topic"] not in subscribed.values():
                            assert ch["encoding"] == "json", ch
                            sid = len(subscribed) + 1
                            subscribed[sid] = ch["topic"]
                            subs.append({"id": sid, "channelId": ch["id"]})
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            assert frame[0] == MESSAGE_DATA
            sid, _log_time = struct.unpack_from("<IQ", frame, 1)
            msg = json.loads(frame[13:])
            topic = subscribed[sid]
            if topic == "/tf" and "link2" not in {t["child_frame_id"] for t in msg["transforms"]}:
                continue
            got.setdefault(topic, msg)
    return got


def test_foxglove_view_serves_what_was_published(ros_env):
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    deadline = time.monotonic() + 60.0
    bridge = ros_env.python("blfanbg_ros.ros.foxglove_bridge_node", "--ros-args", "-p", "port:=0", "-p", "rate:=100.0")
    # the sim only latches the URDF here (no controller, so it never steps): nothing checked depends on the
    # drive model, so drive.reading is left as the config has it
    ros_env.python("blfanbg_ros.ros.sim_node", "--ros-args", "--params-file", config("step.yaml"))
    port = _port_of(bridge, deadline)

    rclpy.init()
    node = rclpy.create_node("foxglove_test_publisher")
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        states = node.create_publisher(JointState, "/joint_states", qos)
        upper = node.create_publisher(JointState, "/blfanbg_controller/bounds/upper", qos)

        def msg(names, position, velocity=()):
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = 2, 500
            m.name, m.position, m.velocity = list(names), list(position), list(velocity)
            return m

        last = [0.0]

        def publish():
            if time.monotonic() - last[0] >= 0.05:  # slower than the bridge's rate: each one is forwarded
                last[0] = time.monotonic()
                states.publish(msg(["joint2", "joint1"], [Q[1], Q[0]], [0.0, 0.0]))
                upper.publish(msg(["joint1", "joint2"], UPPER, [0.0, 0.0]))

        got = asyncio.run(_view(port, publish, deadline))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    assert set(got) == set(WANTED), f"received only {sorted(got)}"

    js = got["/joint_states"]
    assert js["timestamp"] == {"sec": 2, "nsec": 500}
    assert js["name"] == ["joint2", "joint1"] and js["position"] == [Q[1], Q[0]]
    assert got["/blfanbg_controller/bounds/upper"]["position"] == UPPER
    assert "effort" not in got["/blfanbg_controller/bounds/upper"]  # topics.FIELDS: bounds carry no effort
    with open(os.path.join(ROOT, "urdf", "paper_2dof.urdf"), encoding="utf-8") as stream:
        assert got["/robot_description"]["data"] == stream.read()  # what sim_node latched, byte for byte

    # the paper arm (links along +y, joints about +x, 1 m each), each frame in its URDF parent: link1 turned by
    # q1 about x at the base, link2 at the end of link 1 turned by q2, the tip 1 m further along link 2's y
    tf = {t["child_frame_id"]: t for t in got["/tf"]["transforms"]}
    assert {c: t["parent_frame_id"] for c, t in tf.items()} == {"link1": "base_link", "link2": "link1", "tip": "link2"}
    for child, angle, y in (("link1", Q[0], 0.0), ("link2", Q[1], 1.0), ("tip", 0.0, 1.0)):
        t = tf[child]
        assert [t["translation"][k] for k in "xyz"] == pytest.approx([0.0, y, 0.0], abs=1e-12), child
        assert [t["rotation"][k] for k in "xyzw"] == pytest.approx(
            [math.sin(angle / 2), 0.0, 0.0, math.cos(angle / 2)], abs=1e-12), child


def test_bringup_foxglove_serves_the_running_arm(ros_env):
    """``blfanbg bringup --foxglove``: while the run goes, a WebSocket client gets the sim's joint states, the
    controller's bounds, the latched URDF and the link frames of the running arm; bringup ends with rc 0.

    Port 0: the bridge picks a free port, and bringup prints the address once the bridge serves, before it
    starts the nodes, so the client connects before the run begins (a port probed here and bound later by the
    bridge could be taken in between, and a client that connected late could miss a short run)."""
    deadline = time.monotonic() + 90.0
    bringup = ros_env.spawn([sys.executable, "-m", "blfanbg_ros.cli.main", "bringup", config("step.yaml"),
                             "--duration", "2.0", "--foxglove", "--foxglove-port", "0"])
    port = _port_of(bringup, deadline, r"blfanbg bringup: Foxglove view on ws://127\.0\.0\.1:(\d+)")
    got = asyncio.run(_view(port, lambda: None, deadline))
    out, err = bringup.communicate(timeout=120)
    assert bringup.returncode == 0, err[-3000:]
    assert set(got) == set(WANTED), f"received only {sorted(got)}"
    assert sorted(got["/joint_states"]["name"]) == ["joint1", "joint2"]
    with open(os.path.join(ROOT, "urdf", "paper_2dof.urdf"), encoding="utf-8") as stream:
        assert got["/robot_description"]["data"] == stream.read()
    assert "link2" in {t["child_frame_id"] for t in got["/tf"]["transforms"]}
    assert "step / blf_anbg" in out  # the run's metrics table, as without --foxglove


def test_bringup_stops_before_the_run_when_the_bridge_cannot_serve(ros_env):
    """A port already taken: the bridge exits with its one-line reason, bringup says so and starts no node."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        bringup = ros_env.spawn([sys.executable, "-m", "blfanbg_ros.cli.main", "bringup", config("step.yaml"),
                                 "--duration", "0.5", "--foxglove", "--foxglove-port", str(port)])
        out, err = bringup.communicate(timeout=120)
    assert bringup.returncode == 1, err[-3000:]
    assert "blfanbg bringup: error: the Foxglove bridge exited with status" in err and "before it served" in err
    assert f"port: cannot serve on 127.0.0.1:{port}" in err   # the bridge's own line, from its log
    kept = re.search(r"\(node logs kept in (\S+)\)", err).group(1)
    try:
        assert sorted(os.listdir(kept)) == ["foxglove.log", "overrides.yaml"]   # neither node was started
    finally:
        shutil.rmtree(kept)
    assert "step / blf_anbg" not in out
