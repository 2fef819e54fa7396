"""``blfanbg_foxglove``: a live Foxglove WebSocket view of a run (foxglove-sdk), fed from the package's topics.

Subscribes, with relative names (so ``-r __ns:=/arm`` views the arm in ``/arm``):

* every per-joint JointState topic of the contract (``core.foxglove_view.JOINT_TOPICS``: the states, the
  reference, the bounds, the errors, the gains, the network estimate and the torques), best effort with a
  queue of 1: a viewer takes the newest sample and never slows a reliable writer down.  These subscriptions
  sit on a second node that no executor spins: a ``rate`` Hz timer takes the newest sample of each, so the
  bridge's CPU is set by ``rate``, not by a lockstep run's 10 kHz (on a 2-core machine it would otherwise
  take a core from the run);
* ``robot_description`` (reliable, transient local), the arm's URDF the simulator latches.

Serves a Foxglove WebSocket server (subprotocol ``foxglove.websocket.v1``) on ``host``:``port`` with
JSON channels of the same names (schemas in ``core.foxglove_view``), plus ``/tf``
(``foxglove.FrameTransforms``): the link frames of the URDF at the measured joint angles, for the 3D panel.
Each topic is forwarded at most ``rate`` times per wall second (the newest message then); the description
and the last transforms are sent again once a second, so a client that connects later sees the arm at once.  ``package://`` URIs (a URDF's meshes) are served from
AMENT_PREFIX_PATH and example-robot-data.

Why ``/tf`` is a Foxglove channel and not ROS: tf2_msgs has no wheel on PyPI (``ros-jazzy-tf2-msgs`` is not
there), so this pip-installed package cannot publish tf2_msgs/TFMessage; the transforms go to Foxglove
directly.

Parameters (this node's own, like the recorder's): ``host`` (default 127.0.0.1), ``port`` (8765; 0 picks a
free port, logged), ``rate`` (Hz, default 30).  foxglove-sdk is optional: without it the node exits with
one line.
"""

from __future__ import annotations

import json
import sys
from typing import Dict, Optional

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from blfanbg_ros.core import foxglove_view as view
from blfanbg_ros.core import topics
from blfanbg_ros.core.schema import ParameterError
from blfanbg_ros.core.urdf import resolve_package_uri
from blfanbg_ros.ros.runtime import LATCHED, LogThrottle, run_node

NODE_NAME = "blfanbg_foxglove"
RESEND_PERIOD_S = 1.0  # s (wall): robot_description and the last transforms again, for late clients
NEWEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                    durability=DurabilityPolicy.VOLATILE)
MISSING = "blfanbg_foxglove: error: --foxglove needs foxglove-sdk (pip install foxglove-sdk), which is not installed"


def foxglove_available() -> bool:
    import importlib.util
    return importlib.util.find_spec("foxglove") is not None


class FoxgloveBridgeNode(Node):
    """Our topics in, Foxglove WebSocket channels out (the mapping is core.foxglove_view's)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        import foxglove

        self.declare_parameter("host", "127.0.0.1")
        self.declare_parameter("port", 8765)
        self.declare_parameter("rate", 30.0)
        host = self.get_parameter("host").value
        port = self.get_parameter("port").value
        rate = float(self.get_parameter("rate").value)
        if not isinstance(port, int) or not 0 <= port <= 65535:
            self.destroy_node()
            raise ParameterError(f"port: {port!r}, rule: an integer in 0..65535 (0: any free port)")
        if not rate > 0.0:
            self.destroy_node()
            raise ParameterError(f"rate: {rate!r} Hz, rule: > 0")
        self.executor_kind = "single_threaded"
        self.done = False
        self.exit_code = 0
        self.fatal: Optional[str] = None
        self.period = 1.0 / rate
        self.throttle = LogThrottle()  # error lines
        self.dropped_non_finite = 0
        self.forwarded = 0
        self.arm: Optional[view.ArmView] = None
        self.description: Optional[str] = None
        self.last_tf: Optional[tuple] = None  # (FrameTransforms, log_time ns)

        self.fox_context = foxglove.Context()  # our channels and server only (not the SDK's global one)
        self.channels: Dict[str, object] = {}
        for topic, schema_name in view.channels().items():
            schema = foxglove.Schema(name=schema_name, encoding="jsonschema",
                                     data=json.dumps(view.SCHEMAS[schema_name]).encode())
            self.channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="json", context=self.fox_context)
        try:
            self.server = foxglove.start_server(name=NODE_NAME, host=host, port=port, context=self.fox_context,
                                                asset_handler=self.asset)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types; one line names the cause
            self.destroy_node()
            raise ParameterError(f"port: cannot serve on {host}:{port} ({' '.join(str(exc).split())})") from None
        self.port = self.server.port
        self.get_logger().info(f"Foxglove WebSocket on ws://{host}:{self.port} (open Foxglove, connect to it, "
                               "import config/foxglove/blfanbg_layout.json)")

        # polled, never spun (the module docstring says why); same process, so the same remaps and namespace
        self.taps = rclpy.create_node(NODE_NAME + "_taps", context=self.context, start_parameter_services=False,
                                      enable_rosout=False)
        self.tap_subs = {t: self.taps.create_subscription(JointState, topics.relative(t), _unused, NEWEST)
                         for t in view.JOINT_TOPICS}
        self.description_sub = self.create_subscription(String, topics.relative(topics.ROBOT_DESCRIPTION),
                                                        self.on_description, LATCHED)
        self.poll_timer = self.create_timer(self.period, self.poll)
        self.resend_timer = self.create_timer(RESEND_PERIOD_S, self.resend)

    def asset(self, uri: str) -> Optional[bytes]:
        path = resolve_package_uri(uri)
        if path is None:
            return None
        with open(path, "rb") as stream:
            return stream.read()

    def on_description(self, msg: String) -> None:
        try:
            arm = view.ArmView(msg.data)
        except ValueError as exc:  # the 3D panel still gets the URDF; only the transforms are missing
            self.get_logger().error(f"{topics.ROBOT_DESCRIPTION}: no link transforms: {exc}")
            arm = None
        self.arm, self.description = arm, msg.data
        self.channels[view.DESCRIPTION_TOPIC].log(view.description(msg.data))
        self.get_logger().info(f"robot_description received ({len(msg.data)} characters"
                               + (f", chain {arm.tree.joints})" if arm else ")"))

    def poll(self) -> None:
        """Forward the newest sample of each JointState topic that has one."""
        for topic, sub in self.tap_subs.items():
            msg = _newest(sub)
            if msg is not None:
                self.forward(topic, msg)

    def forward(self, topic: str, msg: JointState) -> None:
        stamp = msg.header.stamp
        out = view.joint_signals(topic, stamp.sec, stamp.nanosec, msg.header.frame_id, msg.name, msg.position,
                                 msg.velocity, msg.effort)
        if out is None:
            self.dropped_non_finite += 1
            return
        log_time = stamp.sec * 1_000_000_000 + stamp.nanosec
        self.channels[topic].log(out, log_time=log_time)
        self.forwarded += 1
        if topic == topics.JOINT_STATES and self.arm is not None:
            self.send_transforms(msg, log_time)

    def send_transforms(self, msg: JointState, log_time: int) -> None:
        try:
            tf = self.arm.transforms(msg.header.stamp.sec, msg.header.stamp.nanosec, msg.name, msg.position)
        except ValueError as exc:
            if self.throttle.due("tf_error", 5.0):
                self.get_logger().error(f"/tf: {exc}")
            return
        if tf is None:
            self.dropped_non_finite += 1
            return
        self.last_tf = (tf, log_time)
        self.channels[view.TF_TOPIC].log(tf, log_time=log_time)

    def resend(self) -> None:
        if self.description is not None:
            self.channels[view.DESCRIPTION_TOPIC].log(view.description(self.description))
        if self.last_tf is not None:
            tf, log_time = self.last_tf
            self.channels[view.TF_TOPIC].log(tf, log_time=log_time)

    def close(self) -> str:
        self.server.stop()
        self.taps.destroy_node()
        return (f"stopped: {self.forwarded} messages forwarded, {self.dropped_non_finite} with a non-finite value "
                "not sent")


def _unused(msg) -> None:  # the taps are never spun: poll() takes their samples
    pass


def _newest(sub) -> Optional[JointState]:
    """The newest sample a (depth-1) subscription holds, taken without an executor, or None."""
    latest = None
    handle = sub.handle
    with handle:
        while True:
            taken = handle.take_message(sub.msg_type, False)
            if taken is None:
                return latest
            latest = taken[0]


def main(args=None) -> int:
    if not foxglove_available():
        print(MISSING, file=sys.stderr)
        return 2
    return run_node(FoxgloveBridgeNode, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
