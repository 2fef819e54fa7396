"""The controller's time line: which joint state starts a control step (no ROS, no clock of its own).

The control step k of a state is recovered from its stamp (``step_of_stamp``).
:class:`StampTimeline` decides what a state of step k means, given the wall
time ``now`` (monotonic s) and whether it repeats the state answered last:

* ``STEP``: a new control step (k after the last one, or the first state);
* ``REPEAT``: the simulator re-sent the state we answered (our answer was
  lost): answer again with the same command, no new step;
* ``NEW_RUN``: step 0 again after the simulator left: a new run (reset);
* ``REBASE_NEW_RUN``: every state for ``rebase_timeout`` s was older than the
  last one, from step 0 on: a restarted simulator (reset);
* ``REBASE``: the same from another step (a stray future stamp had moved the
  time line): follow the states' time line again, state kept;
* ``STALE``: a repeated or backwards stamp within a run: dropped, never a
  command (in lockstep a second command for one state would step the
  simulator twice).

"Unbroken" stream of stale states: no gap longer than half the timeout
between two of them, so two stray messages far apart never add up to a re-base.
A state of the last step itself that is not the one answered (a repeated
stamp with other values: a second publisher, or a stray state that took
the real one's step) re-bases at most once per step: the stream must last
the timeout, it is then answered once (so a simulator whose real state lost
its step to a stray one is not stalled for good), and every later copy is
``STALE`` until time moves on, so a repeated stamp cannot buy a control step
every ``rebase_timeout``.
"""

from __future__ import annotations

from typing import Optional

STEP, REPEAT, NEW_RUN, REBASE_NEW_RUN, REBASE, STALE = ("step", "repeat", "new_run", "rebase_new_run", "rebase",
                                                         "stale")


class StampTimeline:
    def __init__(self, rebase_timeout: float) -> None:
        self.rebase_timeout = rebase_timeout   # s (wall), 0 = never re-base
        self.last_k: Optional[int] = None      # the step of the last state that made a control step
        self.simulator_left = False            # set by the node's poll: no publisher or no command subscriber
        self.stale_since: Optional[float] = None  # monotonic s of the first of the current run of stale states
        self.stale_last = 0.0                  # monotonic s of the latest of them
        self.stale_first_k = 0                 # the step of the first of them
        self.followed_repeat = False           # the last step was taken on a repeat of its stamp (re-based)

    def stale_lasted(self, now: float) -> float:
        """Seconds the current unbroken run of stale states has lasted (0 without one)."""
        return 0.0 if self.stale_since is None else now - self.stale_since

    def _stale_for_too_long(self, k: int, now: float) -> bool:
        timeout = self.rebase_timeout
        if self.stale_since is None or now - self.stale_last > 0.5 * timeout:
            self.stale_since, self.stale_first_k = now, k
        self.stale_last = now
        return timeout > 0 and now - self.stale_since >= timeout

    def decide(self, k: int, now: float, repeats_answered: bool) -> str:
        """What the state of step k means (one of the constants above); updates the time line."""
        if self.last_k is not None and k <= self.last_k:
            if repeats_answered:
                return REPEAT
            if k == 0 and self.simulator_left:
                decision = NEW_RUN
            elif k == self.last_k and self.followed_repeat:
                return STALE  # this step was already followed once
            elif self._stale_for_too_long(k, now):
                decision = REBASE_NEW_RUN if self.stale_first_k == 0 else REBASE
            else:
                return STALE
        else:
            decision = STEP
        self.followed_repeat = decision in (REBASE, REBASE_NEW_RUN) and k == self.last_k
        self.stale_since = None
        self.simulator_left = False
        self.last_k = k
        return decision
