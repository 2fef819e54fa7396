"""What both nodes share at run time: executors, QoS, stamps and reusable messages.

Stamps carry the step index exactly: the simulator stamps state k with
t_k = k * dt rounded to the nanosecond, and the controller recovers
k = round(t_stamp / dt) and uses k * dt, so both sides evaluate the same
float t_k (dt is far above 1 ns).
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence, Tuple

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

EXECUTORS = ("events", "single_threaded")

# Subscriptions of the loop (states in the controller, commands in the simulator) keep
# only the newest sample: lockstep has one message in flight per direction, and a
# free-running consumer wants the latest.  Reliable, because a lost state or
# command would stall lockstep.
LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
# Publishers keep a deep history, so a slower reliable reader (a recorder, an echo)
# is repaired from it instead of losing samples the writer already replaced.
PUBLISHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

_NS_PER_S = 1_000_000_000


def make_executor(kind: str):
    """``events`` (rclpy.experimental.EventsExecutor, faster) or ``single_threaded``."""
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # pragma: no cover - rclpy older than 7.1.4
            return SingleThreadedExecutor()
        return EventsExecutor()
    return SingleThreadedExecutor()


def spin(node, executor) -> None:
    """Spin ``node`` until the context shuts down (SIGINT, SIGTERM or the node's own request).

    The EventsExecutor of rclpy 7.1 does not return from ``spin()`` or an
    untimed ``spin_once()`` on shutdown (and runs no timers there), so it is
    driven with a timed ``spin_once``; any other executor gets ``rclpy.spin``.
    Raises ``ExternalShutdownException`` or ``KeyboardInterrupt`` like rclpy does.
    """
    if type(executor).__name__ != "EventsExecutor":
        rclpy.spin(node, executor)
        return
    executor.add_node(node)
    try:
        context = node.context
        while context.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        try:
            executor.remove_node(node)
        except Exception:  # noqa: BLE001 - the executor may already be gone at shutdown
            pass


def stamp_of_step(k: int, dt: float) -> Tuple[int, int]:
    """(sec, nanosec) of t_k = k * dt, rounded to the nanosecond."""
    ns = int(round(k * dt * 1e9))
    return ns // _NS_PER_S, ns % _NS_PER_S


def step_of_stamp(sec: int, nanosec: int, dt: float) -> int:
    """The step index k whose stamp this is."""
    return int(round((sec * _NS_PER_S + nanosec) / (dt * 1e9)))


def all_finite(values: Iterable[float]) -> bool:
    return all(map(math.isfinite, values))


class StampedJointState:
    """One pre-allocated JointState per topic; only the stamp and arrays change per message."""

    def __init__(self, publisher, joints: Sequence[str]) -> None:
        self.publisher = publisher
        self.msg = JointState()
        self.msg.name = list(joints)

    def publish(self, sec: int, nanosec: int, position: Sequence[float] = (), velocity: Sequence[float] = (),
                effort: Sequence[float] = ()) -> None:
        msg = self.msg
        stamp = msg.header.stamp
        stamp.sec = sec
        stamp.nanosec = nanosec
        msg.position = position
        msg.velocity = velocity
        msg.effort = effort
        self.publisher.publish(msg)
