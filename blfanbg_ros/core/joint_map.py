"""Joint states matched by name: which message index holds each of our joints (no ROS).

A ``sensor_msgs/JointState`` may list its joints in any order, carry joints
we do not control, or be malformed.  :class:`JointMap` turns one message's
``name``/``position``/``velocity`` into our ``q``/``dq`` or raises
:class:`JointStateRejected` with a ``kind`` the controller counts
(ros2_controllers' convention: joints indexed by name, finite-or-drop).
"""

from __future__ import annotations

import math
from typing import Dict, Sequence, Tuple

# the kinds of rejected (or remapped) states the controller counts on /diagnostics
INPUT_FAULTS = ("non_finite", "size_mismatch", "unknown_joint", "missing_joint", "duplicate_joint", "reordered",
                "stale_stamp", "old_stamp")


class JointStateRejected(ValueError):
    """A joint state the controller cannot use; the message says why, ``kind`` counts it."""

    def __init__(self, kind: str, text: str) -> None:
        super().__init__(text)
        self.kind = kind


class JointMap:
    """Our joints, in our order; maps any message order onto it (the last 16 orders are cached)."""

    CACHE = 16

    def __init__(self, joints: Sequence[str]) -> None:
        self.joints = list(joints)
        self._known = set(self.joints)
        self._orders: Dict[Tuple[str, ...], Tuple[int, ...]] = {}

    def order(self, names: Sequence[str]) -> Tuple[int, ...]:
        """Index into the message's arrays for each of our joints, by name."""
        key = tuple(names)
        order = self._orders.get(key)
        if order is None:
            where = {name: i for i, name in enumerate(key)}
            missing = [j for j in self.joints if j not in where]
            if missing:
                raise JointStateRejected("missing_joint", f"names {list(key)} lack joint(s) {missing}")
            if len(where) != len(key):
                raise JointStateRejected("duplicate_joint", f"names {list(key)} repeat a joint")
            order = tuple(where[j] for j in self.joints)
            if len(self._orders) < self.CACHE:
                self._orders[key] = order
        return order

    def measure(self, names: Sequence[str], position: Sequence[float], velocity: Sequence[float]):
        """(q, dq, unknown, reordered) in our joint order, or JointStateRejected.

        ``unknown``: names in the message that are not ours (ignored);
        ``reordered``: our joints came in another order (remapped).
        """
        if len(position) != len(names) or len(velocity) != len(names):
            raise JointStateRejected("size_mismatch", f"{len(names)} names but {len(position)} positions and "
                                     f"{len(velocity)} velocities")
        same = list(names) == self.joints
        if same:
            q, dq = list(position), list(velocity)
        else:
            order = self.order(names)
            q = [position[i] for i in order]
            dq = [velocity[i] for i in order]
        if not (all(map(math.isfinite, q)) and all(map(math.isfinite, dq))):
            raise JointStateRejected("non_finite", f"non-finite value in q = {q} or dq = {dq}")
        if same:
            return q, dq, [], False
        unknown = [j for j in names if j not in self._known]
        reordered = [j for j in names if j in self._known] != self.joints
        return q, dq, unknown, reordered


class NameReport:
    """Which joint orders to mention: each distinct list of names once (a bounded set), so a
    joint_state_broadcaster that lists the joints in its own order, or the robot's other joints too, is
    said once at INFO and never warned about (it is normal, and remapped by name)."""

    LIMIT = 64

    def __init__(self) -> None:
        self.seen: set = set()

    def first_time(self, names: Sequence[str]) -> bool:
        key = tuple(names)
        if key in self.seen or len(self.seen) >= self.LIMIT:
            return False
        self.seen.add(key)
        return True


class JointMismatch:
    """How long the states have named other joints than ours, and when to give up (no ROS).

    A simulator and a controller started with different ``joints`` would wait
    for each other for ever: every state is dropped (``missing_joint``), so no
    command goes out, so the simulator never steps.  :meth:`rejected` is fed
    each such state and says what to do; any valid state (:meth:`valid`) ends
    the mismatch, so a stray publisher of other joints beside a working
    simulator never trips it.  ``timeout`` 0 waits for ever.
    """

    def __init__(self, joints: Sequence[str], timeout: float) -> None:
        self.joints = list(joints)
        self.timeout = timeout               # s (wall), 0 = never give up
        self.since = None                    # monotonic s of the first mismatched state since a valid one
        self.names: list = []                # the joints the latest mismatched state named

    def valid(self) -> None:
        self.since = None

    def lasted(self, now: float) -> float:
        return 0.0 if self.since is None else now - self.since

    def rejected(self, names: Sequence[str], now: float) -> bool:
        """A state lacking our joints arrived at ``now``; True once the mismatch has lasted ``timeout``."""
        if self.since is None:
            self.since = now
        self.names = list(names)
        return self.timeout > 0.0 and now - self.since >= self.timeout

    def describe(self, topic: str, now: float) -> str:
        missing = [j for j in self.joints if j not in self.names]
        return (f"joints: {topic} names {self.names}, this controller controls {self.joints} "
                f"(missing {missing}) for {self.lasted(now):.1f} s; rule: the simulator's and the controller's "
                "joints must match")
