"""The simulator's time policies (no ROS): realtime pacing and the command timeout.

* :class:`RealtimePacer`: how many periods are due at a wall time, so sim time
  follows (scaled) wall time, at most ``max_batch`` periods per tick, never past
  the run's length.
* :class:`CommandTimeout`: realtime mode applies zero torque once no command
  came for ``timeout`` s (wall), until one comes again.
"""

from __future__ import annotations

from typing import Optional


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
