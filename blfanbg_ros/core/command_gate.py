"""Who may command the plant: the start handshake's peer and the session it binds (no ROS).

rclpy 7.1 (Jazzy) gives a subscription callback a message info without the
publisher's identity (``publisher_gid`` reached rclpy only after Jazzy,
ros2/rclpy#1465), so the simulator cannot tell two command publishers apart by
the message.  Instead:

* :func:`handshake_refusal`: the simulator starts only when the one command
  publisher on the topic belongs to a node that also subscribes its
  ``/joint_states`` (the controller's half of the handshake); a command
  publisher of one node plus a state subscriber of another does not start it;
* :class:`CommandGate`: the controller draws a random session token at start
  and sends it with every command (``layout.dim[1].label = "session:<token>"``);
  it also holds it in a read-only parameter, ``command_session``.  Once the
  graph handshake holds, the simulator reads that parameter of the handshake's
  node (:class:`SessionLookup`) and binds the token before it publishes state 0,
  so whichever command arrives first does not decide it; a peer without the
  parameter (a third-party or rclcpp controller, a test probe) binds the
  token of the first command the simulator accepts, as before.  Every command
  with another token, or none, is then ignored and counted.

This is a guard against a second command source (a stray tool, another
controller, a process racing the controller with ``step:<k>`` labels read off
``/joint_states``), not authentication: a process that reads the command topic,
or the parameter, can copy the token.  docs/safety.md, "Trust model".
"""

from __future__ import annotations

import secrets
from typing import Iterable, Optional, Sequence, Tuple

from blfanbg_ros.core.pacing import Resend

SESSION_PREFIX = "session:"
TOKEN_BYTES = 8  # a session label's random part: 16 hex digits
SESSION_PARAMETER = "command_session"  # the controller node's read-only parameter holding its session label
SESSION_WAIT = 3.0   # s (wall): how long the peer may offer no parameter service before the first-command rule
SESSION_RETRY = 0.5  # s (wall): a request unanswered this long is sent again
ACCEPT, FOREIGN = "accept", "foreign"

Endpoint = Tuple[str, str]  # (node namespace, node name)
# what rmw reports for an endpoint whose node the graph does not know yet (_NODE_NAME_UNKNOWN_): two such
# endpoints are not the same node
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def new_session() -> str:
    """A fresh session label, ``session:<16 hex digits>``."""
    return SESSION_PREFIX + secrets.token_hex(TOKEN_BYTES)


def session_of(labels: Sequence[str]) -> str:
    """The session label among a command's layout labels (``""`` if it has none)."""
    for label in labels[1:]:
        if label.startswith(SESSION_PREFIX):
            return label
    return ""


def node_text(endpoint: Endpoint) -> str:
    namespace, name = endpoint
    return f"{namespace.rstrip('/')}/{name}"


def handshake_refusal(command_publishers: Sequence[Endpoint], state_subscribers: Iterable[Endpoint]) -> Optional[str]:
    """Why the start handshake is not satisfied yet (None: it is).

    ``command_publishers``: the nodes of the publishers matched by our command
    subscription; ``state_subscribers``: the nodes of the subscriptions matched by
    our ``/joint_states`` publisher.  One command publisher, and its node also
    subscribes the states; an endpoint whose node the graph does not name yet matches nothing.
    """
    if not command_publishers:
        return "no command publisher"
    if len(command_publishers) > 1:
        return (f"{len(command_publishers)} command publishers "
                f"({', '.join(sorted(node_text(e) for e in command_publishers))}); rule: exactly one, the controller's")
    peer = command_publishers[0]
    if UNKNOWN_NODE in peer[1]:
        return "the command publisher's node is not known yet (graph)"
    if peer not in {e for e in state_subscribers if UNKNOWN_NODE not in e[1]}:
        return (f"the command publisher's node {node_text(peer)} does not subscribe the joint states; rule: the "
                "controller both subscribes the states and publishes the commands")
    return None


def is_session(label: str) -> bool:
    """A session label as :func:`new_session` makes them."""
    token = label[len(SESSION_PREFIX):]
    return (label.startswith(SESSION_PREFIX) and len(token) == 2 * TOKEN_BYTES
            and all(c in "0123456789abcdef" for c in token))


class SessionLookup:
    """The session to bind at the start: the handshake peer's ``command_session`` parameter.

    Before, the simulator bound the session of the first command it accepted; in realtime (and in lockstep, when
    the controller was slower than another process answering state 0) a second command source that answered
    first was bound, and the controller's own commands were all refused as foreign.  The node asks the peer
    while the graph handshake holds (:meth:`request_due`: at once, and again every ``retry`` s while no answer
    came, since a request sent as the service appears can be lost) and starts when :attr:`outcome` is set: a
    session label (bind it now), or ``""`` (the first accepted command binds, as before), with :attr:`reason`
    saying why.  ``peer`` is whatever identifies the peer's endpoint (the node's name and its publisher's GID):
    another endpoint, or :meth:`forget` when the handshake stops holding, starts over.
    """

    def __init__(self, wait: float = SESSION_WAIT, retry: float = SESSION_RETRY) -> None:
        self.wait = wait                       # s, from the first ask to giving up on a peer with no service
        self.retry = retry                     # s between requests that got no answer
        self.forget()

    def forget(self) -> None:
        self.peer = None
        self.asked_at = 0.0                    # s (monotonic), when this peer was first asked
        self.resend = Resend(self.retry)       # the request, sent again while unanswered
        self.outcome: Optional[str] = None     # None: waiting for the answer
        self.reason = ""                       # with outcome "": why there is no session to bind
        self.timed_out = False

    def ask(self, peer, now: float) -> bool:
        """Start asking ``peer`` (True: a new lookup, the node makes a new client) or go on asking it."""
        if peer == self.peer:
            return False
        self.forget()
        self.peer, self.asked_at = peer, now
        return True

    def request_due(self, now: float) -> bool:
        """Send a request now: none sent yet, or the last one unanswered for ``retry`` s."""
        return self.outcome is None and self.resend.due(now)

    def sent(self, now: float) -> None:
        self.resend.sent(now)

    def answer(self, value) -> None:
        """The peer's parameter value: a str, or None when the parameter is not set or not a string."""
        if self.outcome is not None:
            return
        if value is not None and is_session(value):
            self.outcome = value
        else:
            self.outcome = ""
            self.reason = (f"has no {SESSION_PARAMETER} parameter" if value is None
                           else f"has a {SESSION_PARAMETER} parameter that is not a session label ({value!r})")

    def expire(self, now: float) -> bool:
        """Give up after ``wait`` s if the peer offered no parameter service in that time (a node that runs none):
        True when the lookup ended now by timing out.  A peer that offers the service is asked until it answers,
        however long that takes: giving up on elapsed time would hand the start back to the first-command race
        on exactly the loaded machine where answers are slow."""
        if self.outcome is None and self.resend.sent_at is None and now - self.asked_at >= self.wait:
            self.outcome, self.timed_out = "", True
            self.reason = f"offered no parameter service within {self.wait:g} s"
            return True
        return False


class CommandGate:
    """Binds the session of the first accepted command; afterwards counts and refuses any other."""

    def __init__(self) -> None:
        self.bound: Optional[str] = None   # the session label bound ("" for a controller that sends none)
        self.foreign = 0                   # commands refused: another session, or none
        self.warned = False

    def admit(self, session: str) -> str:
        """ACCEPT or FOREIGN for a command carrying ``session`` (before binding: ACCEPT)."""
        if self.bound is None or session == self.bound:
            return ACCEPT
        self.foreign += 1
        return FOREIGN

    def bind(self, session: str) -> None:
        if self.bound is None:
            self.bound = session

    def warn_once(self) -> bool:
        """True the first time a foreign command is refused (the node then logs one warning)."""
        if self.foreign and not self.warned:
            self.warned = True
            return True
        return False

    def reset(self) -> None:
        self.bound = None
