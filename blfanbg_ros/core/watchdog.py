"""The controller's state watchdog: no valid joint state for ``state_timeout`` s -> a safe command (no ROS).

Fed by every valid state (and every re-sent one), checked by a wall timer
(:attr:`period`).  :meth:`check` says what the node does now:

* ``QUIET``: nothing (off, no state yet, within the timeout, or waiting for a new run);
* ``IDLE``: nothing but the listeners takes the commands any more (a simulator exited: its run ended): stop
  acting until the next state.  Judged by :func:`command_consumer_present`, the command topic alone: a robot
  whose state publisher died while its effort controller still applies our last command is not idle, it
  gets the fallback;
* ``START``: the timeout just passed: report the outage, publish the fallback;
* ``CONTINUE``: still out: publish the fallback again.
"""

from __future__ import annotations

from typing import Optional

QUIET, IDLE, START, CONTINUE = "quiet", "idle", "start", "continue"


class StateWatchdog:
    def __init__(self, timeout: float) -> None:
        self.timeout = timeout                 # s (wall), 0 = off
        self.last_state: Optional[float] = None  # monotonic s of the last valid state
        self.timed_out = False
        self.timeouts = 0                      # outages acted on
        self.awaiting_new_run = False          # the command subscriber left during an outage

    @property
    def period(self) -> float:
        """How often the node's timer calls :meth:`check` (s)."""
        return self.timeout / 2.0 if self.timeout > 0.0 else 0.5

    def silent_for(self, now: float) -> float:
        return now - (self.last_state or 0.0)

    def feed(self, now: float) -> bool:
        """A valid state arrived at ``now``; returns True if it ends an outage (the node then resumes)."""
        self.last_state = now
        self.awaiting_new_run = False
        was_out, self.timed_out = self.timed_out, False
        return was_out

    def run_ended(self) -> None:
        """The simulator said its run ended (its final state): no fallback until the next state."""
        self.awaiting_new_run = True
        self.timed_out = False

    def check(self, now: float, subscriber_present: bool) -> str:
        if self.timeout <= 0.0 or self.last_state is None or self.awaiting_new_run:
            return QUIET
        if now - self.last_state < self.timeout:
            return QUIET
        if not subscriber_present:
            self.awaiting_new_run = True
            return IDLE
        if not self.timed_out:
            self.timed_out = True
            self.timeouts += 1
            return START
        return CONTINUE


def command_consumer_present(command_subscriptions: int, listeners: int) -> bool:
    """Does anything besides the ``timing.listeners`` (a recorder) subscribe the commands: a simulator, a
    robot's effort controller?  What the watchdog asks before it sends a fallback: while anything applies our
    commands, a silent state topic must not leave it holding the last torque."""
    return command_subscriptions > listeners


def simulator_present(state_publishers: int, command_subscriptions: int, listeners: int) -> bool:
    """Is a simulator there to act on, judged from the graph?

    It publishes the joint states and subscribes the commands, beside the
    ``timing.listeners`` (a recorder) that subscribe the commands too: a
    recorder alone is no simulator, so once the simulator has left, the
    watchdog's fallback torques would only end up in the bag.
    """
    return state_publishers > 0 and command_consumer_present(command_subscriptions, listeners)
