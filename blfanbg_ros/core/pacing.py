"""The simulator's time policies (no ROS): realtime pacing and the command timeout.

* :class:`RealtimePacer`: how many periods are due at a wall time, so sim time
  follows (scaled) wall time, at most ``max_batch`` periods per tick, never past
  the run's length.
* :class:`CommandTimeout`: realtime mode applies zero torque once no command
  came for ``timeout`` s (wall), until one comes again.
* :class:`Resend`: when to send a service request again that got no answer (the
  simulator's session lookup, the recorder's parameter requests).
"""

from __future__ import annotations

from typing import Optional


def histogram_percentile(hist: dict, count: int, p: float) -> int:
    """The p-th percentile (0..100, nearest rank) of ``count`` values kept as {value: occurrences}; 0 if none."""
    if not count:
        return 0
    rank, seen = max(1, int(-(-p * count // 100))), 0  # ceil(p/100 * n)
    for value in sorted(hist):
        seen += hist[value]
        if seen >= rank:
            return value
    return max(hist)


class RealtimePacer:
    def __init__(self, dt: float, real_time_factor: float, max_batch: int, total_steps: Optional[int]) -> None:
        self.dt = dt                              # s
        self.real_time_factor = real_time_factor  # sim s per wall s
        self.max_batch = max_batch                # periods per tick at most
        self.total_steps = total_steps            # None: run until stopped

    def due(self, elapsed_wall: float) -> float:
        """Sim time (s) due after ``elapsed_wall`` wall seconds."""
        return elapsed_wall * self.real_time_factor

    def steps_due(self, elapsed_wall: float, k: int) -> int:
        """Periods to run now, from step k, to bring sim time up to the due time."""
        target = int(self.due(elapsed_wall) / self.dt)
        if self.total_steps is not None:
            target = min(target, self.total_steps)
        return max(0, min(target - k, self.max_batch))


class Resend:
    """A service request to send again while unanswered: due at once, then ``period`` s after each send.  A request
    sent just as the service appears can be lost (the server's reader has not matched ours yet, and it is
    volatile), and nothing else would ever send it again."""

    def __init__(self, period: float) -> None:
        self.period = period                  # s (wall)
        self.sent_at: Optional[float] = None  # monotonic s of the last send; None: never sent

    def due(self, now: float) -> bool:
        return self.sent_at is None or now - self.sent_at >= self.period

    def sent(self, now: float) -> None:
        self.sent_at = now


class CommandTimeout:
    def __init__(self, timeout: float) -> None:
        self.timeout = timeout     # s (wall), 0 = off
        self.last: float = 0.0     # monotonic s of the last command
        self.timed_out = False
        self.timeouts = 0

    def command(self, now: float) -> bool:
        """A command arrived; True if it ends a timeout (commands are back)."""
        self.last = now
        was, self.timed_out = self.timed_out, False
        return was

    def expires(self, now: float) -> bool:
        """True once, when the timeout passes (the caller switches to zero torque)."""
        if self.timeout > 0.0 and not self.timed_out and now - self.last >= self.timeout:
            self.timed_out = True
            self.timeouts += 1
            return True
        return False

    def silent_for(self, now: float) -> float:
        return now - self.last


class DeadlineMonitor:
    """Realtime deadline accounting and the ``timing.max_lag`` policy (no ROS).

    Sim time is counted in steps.  Each accepted command says which state it
    answers (``step:<j>``; an unlabelled one is taken to answer the state of the
    step it arrived at).  Then:

    * a command's *lag* is the sim time between the state it answers and the
      step at which it arrives: ``(k - j) * dt``;
    * a command is *late* when its lag exceeds ``late_after`` (s, sim time:
      one timer period's worth of steps, the best a batch can do);
    * a step is *missed* when it runs with no command arrived since the step
      before (the held torque);
    * the *age* of the torque applied at step k is ``(k - j) * dt`` for the
      last accepted command (before the first one the plant runs on zero torque and
      nothing ages); once it exceeds ``max_lag`` (s, 0 = off) the
      monitor trips: the node applies the safe action (zero torque, and the
      run stops with an error).  Sim time is what the plant integrates, so a
      starved simulator (batches of held steps) and a stopped controller both
      show here.

    Lags are kept as a histogram of whole steps, so memory stays bounded by the
    largest lag, not the run's length.
    """

    def __init__(self, dt: float, max_lag: float, late_after: float) -> None:
        self.dt = dt
        self.max_lag = max_lag          # s of sim time, 0 = off
        self.late_after = late_after    # s of sim time
        self.commands = 0
        self.late = 0
        self.missed = 0
        self.lags: dict = {}            # lag in steps -> commands
        self.answered: Optional[int] = None   # step the applied torque answers
        self.fresh = False
        self.max_age = 0                # steps
        self.tripped: Optional[str] = None    # why the policy acted (one line), once it did

    def command(self, k: int, answered: Optional[int]) -> None:
        """A command arrived while the plant is at step ``k``, answering the state of step ``answered``."""
        j = k if answered is None or answered > k else answered
        lag = k - j
        self.commands += 1
        self.lags[lag] = self.lags.get(lag, 0) + 1
        if lag * self.dt > self.late_after:
            self.late += 1
        self.answered = j
        self.fresh = True

    def step(self, k: int) -> bool:
        """The plant is about to integrate step ``k`` on the held torque; True if this trips ``max_lag``."""
        if self.fresh:
            self.fresh = False
        else:
            self.missed += 1
        if self.answered is None:  # no command yet: the plant runs on zero torque, no command ages
            return False
        age = k - self.answered
        if age > self.max_age:
            self.max_age = age
        if self.max_lag > 0.0 and self.tripped is None and age * self.dt > self.max_lag:
            self.tripped = (f"timing.max_lag: the torque applied at t = {k * self.dt:.6g} s answers the state of "
                            f"t = {(k - age) * self.dt:.6g} s, {age * self.dt:.4g} s old; rule: <= {self.max_lag:g} s")
            return True
        return False

    def percentile(self, p: float) -> float:
        """The p-th percentile (0..100) of command lags, s of sim time (0 without commands)."""
        return histogram_percentile(self.lags, self.commands, p) * self.dt

    def summary(self) -> dict:
        return {
            "commands": self.commands,
            "late_commands": self.late,
            "missed_command_steps": self.missed,
            "lag_p50_s": self.percentile(50),
            "lag_p95_s": self.percentile(95),
            "lag_p99_s": self.percentile(99),
            "lag_max_s": (max(self.lags) * self.dt) if self.lags else 0.0,
            "max_torque_age_s": self.max_age * self.dt,
            "max_lag_tripped": self.tripped is not None,
        }


class LoopLatency:
    """Realtime: the wall-clock round trip of the loop (no ROS).

    :meth:`published` notes the monotonic time at which the state of step k went out, :meth:`answered` the
    arrival of the command that answers it (its ``step:<k>`` label): the difference is one loop latency
    (publish, DDS, the controller's step, DDS back).  Only the latest ``window`` published steps are kept, so
    memory is bounded; an answer to an older or unknown step is not counted (:attr:`unmatched`), nor a second
    answer to one step.  Latencies are kept as a histogram of microseconds (rounded).
    """

    def __init__(self, window: int = 4096) -> None:
        self.window = window
        self.sent_k = [-1] * window         # the step whose publish time each slot holds
        self.sent_at = [0.0] * window       # monotonic s
        self.us: dict = {}                  # latency in whole us -> answers
        self.count = 0
        self.unmatched = 0

    def published(self, k: int, now: float) -> None:
        slot = k % self.window
        self.sent_k[slot], self.sent_at[slot] = k, now

    def answered(self, k: Optional[int], now: float) -> None:
        slot = -1 if k is None or k < 0 else k % self.window
        if slot < 0 or self.sent_k[slot] != k:
            self.unmatched += 1
            return
        self.sent_k[slot] = -1  # one answer per state
        us = round((now - self.sent_at[slot]) * 1e6)
        self.us[us] = self.us.get(us, 0) + 1
        self.count += 1

    def percentile_us(self, p: float) -> float:
        """The p-th percentile (0..100) of the latencies, us (nearest rank; 0 without answers)."""
        return float(histogram_percentile(self.us, self.count, p))

    def summary(self) -> dict:
        return {"latency_answers": self.count, "latency_unmatched": self.unmatched,
                "latency_p50_us": self.percentile_us(50), "latency_p99_us": self.percentile_us(99),
                "latency_max_us": float(max(self.us)) if self.us else 0.0}
