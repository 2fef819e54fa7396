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

import math
from typing import NamedTuple, Optional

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


# ---------------------------------------------------------------- the time base (timing.time_source)

STEPS, STAMPS, CLOCK = "steps", "stamps", "clock"
TIME_SOURCES = (STEPS, STAMPS, CLOCK)
NS_PER_S = 1_000_000_000
GAP_FACTOR = 5  # timing.max_dt = 0: a gap is a spacing beyond this many nominal periods


class Tick(NamedTuple):
    """What one control step runs on: its control time, its period, and whether it follows a gap."""
    t: float        # s, the control time the reference and bounds are evaluated at
    dt: float       # s, the period handed to the kernel (backward differences, the network's Euler step)
    spacing: float  # s, the measured control-time spacing from the previous step (0.0 for a run's first)
    gap: bool       # spacing not in (0, max_dt]: rates restart, dt is the nominal period


def stamp_ns(sec: int, nanosec: int) -> int:
    return sec * NS_PER_S + nanosec


def ns_of_step(k: int, dt: float) -> int:
    """The stamp of step k in integer ns: t_k = k * dt rounded to the nanosecond (what the simulator stamps)."""
    return int(round(k * dt * 1e9))


def step_of_ns(ns: int, dt: float) -> int:
    """The step index k whose stamp (in integer ns) this is: round(stamp / dt)."""
    return int(round(ns / (dt * 1e9)))


class TimeBase:
    """The controller's time base (``timing.time_source``), as plain arithmetic on integer keys (no ROS).

    :meth:`key` turns a state's stamp (or the node clock at its arrival) into the
    integer that orders the states; :class:`StampTimeline` decides on it
    (repeats, stale states, new runs), and for a state that makes a control step
    :meth:`tick` gives its control time and period:

    * ``steps``: key = k = round(stamp / dt), t = k * dt (the lockstep labels;
      bit for bit the offline loop), period = (k - k_prev) * dt;
    * ``stamps``: key = the stamp in ns; t = stamp - the run's first stamp and
      period = stamp - previous stamp, both from integer ns (wall-clock stamps
      ~1.8e9 s lose nothing);
    * ``clock``: the same on the node clock at arrival (stamps are ignored).

    A period outside (0, max_dt] (a gap: drops, a paused or restarted
    publisher, a re-based time line going back) is counted; its step gets the
    nominal dt and ``gap`` set, so the node restarts the difference quotients.
    A period within is handed on as measured, so jitter and single drops
    change the backward differences and the Euler step by the real spacing.
    """

    def __init__(self, source: str, dt: float, max_dt: float = 0.0) -> None:
        if source not in TIME_SOURCES:
            raise ValueError(f"timing.time_source: {source!r}, rule: one of {list(TIME_SOURCES)}")
        self.source = source
        self.dt = dt                                        # s, nominal
        self.max_dt = max_dt if max_dt > 0.0 else GAP_FACTOR * dt
        self.first: Optional[int] = None                    # key of the run's first step
        self.last: Optional[int] = None                     # key of the previous step
        self.gaps = 0                                       # steps that followed a gap (this run)
        self.longest_gap = 0.0                              # s
        self.last_gap = 0.0                                 # s, the latest
        self.min_spacing = math.inf                         # s, over the run's regular steps
        self.max_spacing = 0.0

    def key(self, sec: int, nanosec: int, clock_ns: int = 0) -> int:
        if self.source == STEPS:
            return step_of_ns(stamp_ns(sec, nanosec), self.dt)
        if self.source == STAMPS:
            return stamp_ns(sec, nanosec)
        return clock_ns

    def describe(self, key: int) -> str:
        """A key as log lines name it: ``step 12`` (steps), ``stamp 1798107553.187000000 s`` (stamps), ``receive
        time 1798107553.187000000 s`` (clock); a robot's stamps are not our simulator's steps."""
        if key is None:
            return "no state yet"
        if self.source == STEPS:
            return f"step {key}"
        sec, nsec = divmod(abs(key), NS_PER_S)  # of the magnitude: divmod floors, so -1 ns read -1.999999999 s
        return f"{'stamp' if self.source == STAMPS else 'receive time'} {'-' if key < 0 else ''}{sec}.{nsec:09d} s"

    def seconds(self, keys: int) -> float:
        """A difference of keys in s."""
        return keys * self.dt if self.source == STEPS else keys / NS_PER_S

    def tick(self, key: int) -> Tick:
        """The control step of the state with ``key`` (after the timeline said STEP, REBASE or NEW_RUN)."""
        if self.first is None:
            self.first = 0 if self.source == STEPS else key
        t = self.seconds(key - self.first)
        if self.last is None:
            self.last = key
            return Tick(t, self.dt, 0.0, False)
        spacing = self.seconds(key - self.last)
        self.last = key
        if 0.0 < spacing <= self.max_dt:
            self.min_spacing = min(self.min_spacing, spacing)
            self.max_spacing = max(self.max_spacing, spacing)
            return Tick(t, spacing, spacing, False)
        self.gaps += 1
        self.last_gap = spacing
        self.longest_gap = max(self.longest_gap, abs(spacing))
        return Tick(t, self.dt, spacing, True)

    def new_run(self) -> None:
        """Time starts again (a new run): the next step is a first one."""
        self.first = self.last = None
        self.gaps, self.longest_gap, self.last_gap = 0, 0.0, 0.0
        self.min_spacing, self.max_spacing = math.inf, 0.0

    def status(self) -> dict:
        return {"time_source": self.source, "max_dt": repr(self.max_dt), "gaps": str(self.gaps),
                "longest_gap_s": repr(self.longest_gap), "last_gap_s": repr(self.last_gap),
                "min_spacing_s": repr(self.min_spacing) if self.max_spacing else "0",
                "max_spacing_s": repr(self.max_spacing)}


class StampAge:
    """``timing.max_state_age``: how far a state's stamp may be from the node clock when it arrives (no ROS).

    With ``timing.time_source: stamps`` the time line orders states by their stamps and sees gaps, but not
    lateness: a backlog delivered seconds late, or a driver that stalled and then sent what it had, would be
    controlled as if it were current.  The age is the node clock at arrival minus the stamp, both in integer
    ns, so it needs the publisher's clock and this node's to agree (one machine, or PTP / chrony between
    two).  A stamp ahead of the node clock by more than the limit is refused as well: then the two clocks
    disagree and no age means anything.  A refused state is dropped like any bad input (never a command);
    the state watchdog acts when no state passes for ``state_timeout``.
    """

    def __init__(self, max_age: float) -> None:
        self.max_age = max_age   # s, 0 = off
        self.largest = 0.0       # s, the largest |age| seen this run, refused or not (/diagnostics)

    @property
    def on(self) -> bool:
        return self.max_age > 0.0

    def problem(self, stamp: int, now: int) -> Optional[str]:
        """None if the state stamped ``stamp`` (ns) may be used at node clock ``now`` (ns); else why not."""
        age = (now - stamp) / NS_PER_S
        self.largest = max(self.largest, abs(age))
        if abs(age) <= self.max_age:
            return None
        where = f"{age:.3f} s old" if age > 0 else f"{-age:.3f} s ahead of this node's clock"
        return (f"{where} when it arrived, rule: |node clock - stamp| <= timing.max_state_age = {self.max_age:g} s "
                "(the publisher's clock and this node's must agree)")

    def new_run(self) -> None:
        self.largest = 0.0

    def status(self) -> dict:
        return {"max_state_age": repr(self.max_age), "largest_state_age_s": repr(self.largest) if self.on else "off"}


def one_command_in_flight(mode: str, time_source: str) -> bool:
    """True when the controller runs against this package's simulator in lockstep (``timing.mode: lockstep``
    with ``timing.time_source: steps``): each command answers the one pending state, so the command topic can
    keep a deep history for a recorder that falls behind.  Against anything else (realtime, a robot's
    wall-clock stamps, the node clock) a reader that falls behind must skip to the newest command instead."""
    return mode == "lockstep" and time_source == "steps"
