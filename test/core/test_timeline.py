"""The time base (timing.time_source) with the stamp time line: jitter, drops, reordering, repeats, wall clock."""

import random

import pytest

from blfanbg_ros.core import timeline as TL
from blfanbg_ros.core.timeline import NS_PER_S, StampTimeline, TimeBase

DT = 1e-3
WALL = 1_800_000_000  # s, a wall-clock stamp of 2027


def run(base, stamps_ns, clock_ns=None):
    """Feed stamps (integer ns) through the time line and the time base as the node does: [(decision, tick)]."""
    line = StampTimeline(rebase_timeout=1.0)
    out = []
    for i, ns in enumerate(stamps_ns):
        key = base.key(ns // NS_PER_S, ns % NS_PER_S, clock_ns[i] if clock_ns else 0)
        decision = line.decide(key, now=0.001 * i, repeats_answered=False)
        out.append((decision, base.tick(key) if decision in (TL.STEP, TL.REBASE, TL.NEW_RUN, TL.REBASE_NEW_RUN)
                    else None))
    return out


def test_steps_is_k_times_dt_bit_for_bit():
    base = TimeBase("steps", 1e-4)
    ticks = [tick for _, tick in run(base, [round(k * 1e-4 * 1e9) for k in range(50)])]
    assert [tick.t for tick in ticks] == [k * 1e-4 for k in range(50)]
    assert all(tick.dt == 1e-4 and not tick.gap for tick in ticks)  # exactly the nominal: the offline loop's


def test_stamps_measure_the_jittered_spacing_from_integer_nanoseconds():
    rng = random.Random(1)
    stamps = [WALL * NS_PER_S + 123]
    for _ in range(2000):
        stamps.append(stamps[-1] + round(1e6 * rng.uniform(0.8, 1.2)))  # 1 kHz, +-20 %
    ticks = [tick for _, tick in run(TimeBase("stamps", DT), stamps)]
    assert ticks[0] == TL.Tick(0.0, DT, 0.0, False)  # the first stamp is t = 0, nominal period
    for i in range(1, len(stamps)):
        assert ticks[i].t == (stamps[i] - stamps[0]) / NS_PER_S      # no rounding at 1.8e9 s
        assert ticks[i].dt == (stamps[i] - stamps[i - 1]) / NS_PER_S  # the measured spacing, in the kernel
        assert 0.8e-3 - 1e-12 <= ticks[i].dt <= 1.2e-3 + 1e-12 and not ticks[i].gap
    assert ticks[-1].t == pytest.approx(2.0, rel=0.05)  # control time from the first stamp, not 1.8e9 s


def test_wall_clock_stamps_in_steps_mode_give_huge_times():
    """Why stamps exists: with steps, a wall-clock stamp is evaluated at t ~ 1.8e9 s."""
    tick = run(TimeBase("steps", DT), [WALL * NS_PER_S])[0][1]
    assert tick.t == pytest.approx(WALL)


def test_a_dropped_sample_is_two_periods_and_a_long_gap_restarts_the_rates():
    base = TimeBase("stamps", DT)  # max_dt = 0: 5 dt
    ms = 1_000_000
    ticks = [tick for _, tick in run(base, [0, ms, 3 * ms, 4 * ms, 10 * ms, 11 * ms])]
    assert [t.dt for t in ticks[1:4]] == [1e-3, 2e-3, 1e-3] and not any(t.gap for t in ticks[:4])
    gap = ticks[4]
    assert gap.gap and gap.dt == DT and gap.spacing == 6e-3 and gap.t == 0.01  # nominal dt, flagged
    assert ticks[5].dt == 1e-3 and not ticks[5].gap
    assert (base.gaps, base.longest_gap, base.last_gap) == (1, 6e-3, 6e-3)
    assert base.status()["gaps"] == "1"


def test_max_dt_is_the_gap_threshold():
    ms = 1_000_000
    assert not run(TimeBase("stamps", DT, max_dt=0.01), [0, 9 * ms])[1][1].gap
    assert run(TimeBase("stamps", DT, max_dt=0.002), [0, 3 * ms])[1][1].gap


def test_reordered_and_repeated_stamps_are_dropped_without_moving_time():
    ms = 1_000_000
    s0 = WALL * NS_PER_S
    out = run(TimeBase("stamps", DT), [s0, s0 + 2 * ms, s0 + ms, s0 + 2 * ms, s0 + 3 * ms])
    assert [d for d, _ in out] == [TL.STEP, TL.STEP, TL.STALE, TL.STALE, TL.STEP]
    assert [tick.dt for _, tick in out if tick] == [DT, 2e-3, 1e-3]  # the late one never makes a step


def test_clock_uses_arrival_time_not_stamps():
    ms = 1_000_000
    clock = [5 * ms, 6 * ms, 8 * ms]
    ticks = [tick for _, tick in run(TimeBase("clock", DT), [0, 0, 0], clock_ns=clock)]  # stamps unusable
    assert [t.t for t in ticks] == [0.0, 1e-3, 3e-3] and [t.dt for t in ticks] == [DT, 1e-3, 2e-3]


def test_a_rebase_backwards_is_a_gap_and_a_new_run_starts_from_its_first_stamp():
    base = TimeBase("stamps", DT)
    base.tick(10 * 1_000_000)
    back = base.tick(5 * 1_000_000)  # a time line followed backwards (StampTimeline REBASE)
    assert back.gap and back.dt == DT and back.spacing < 0
    base.new_run()
    assert base.tick(WALL * NS_PER_S) == TL.Tick(0.0, DT, 0.0, False) and base.gaps == 0


def test_unknown_source_is_refused_in_one_line():
    with pytest.raises(ValueError, match=r"timing.time_source: 'wall', rule: one of"):
        TimeBase("wall", DT)


@pytest.mark.parametrize("mode, source, deep", [("lockstep", "steps", True), ("realtime", "steps", False),
                                                ("lockstep", "stamps", False), ("lockstep", "clock", False),
                                                ("realtime", "stamps", False)])
def test_only_our_lockstep_has_one_command_in_flight(mode, source, deep):
    """The controller's command history (controller_node): deep only against our lockstep simulator."""
    assert TL.one_command_in_flight(mode, source) is deep


def test_log_lines_name_a_key_in_its_own_time_base():
    """A robot's wall-clock stamp is not one of our simulator's steps: the controller's log lines say which."""
    assert TL.TimeBase(TL.STEPS, 1e-4).describe(12) == "step 12"
    assert TL.TimeBase(TL.STAMPS, 1e-3).describe(1_798_107_553_187_000_001) == "stamp 1798107553.187000001 s"
    assert TL.TimeBase(TL.CLOCK, 1e-3).describe(5_000_000) == "receive time 0.005000000 s"
    assert TL.TimeBase(TL.STAMPS, 1e-3).describe(None) == "no state yet"
    assert TL.TimeBase(TL.STAMPS, 1e-3).describe(-1) == "stamp -0.000000001 s"
    assert TL.TimeBase(TL.STAMPS, 1e-3).describe(-1_500_000_000) == "stamp -1.500000000 s"


def test_stamp_age_refuses_a_late_or_an_early_stamp_beyond_max_state_age():
    """timing.max_state_age: |node clock - stamp| up to the limit passes; beyond it, old or ahead, the state is
    refused with the age and the rule; the largest age seen is kept for /diagnostics until a new run."""
    now = WALL * NS_PER_S
    age = TL.StampAge(0.5)
    assert age.on and age.problem(now - 400_000_000, now) is None         # 0.4 s old
    assert age.problem(now - 500_000_000, now) is None                    # the limit itself passes
    late = age.problem(now - 2 * NS_PER_S, now)
    assert late.startswith("2.000 s old when it arrived, rule: |node clock - stamp| <= timing.max_state_age = 0.5 s")
    early = age.problem(now + NS_PER_S, now)
    assert early.startswith("1.000 s ahead of this node's clock")
    assert age.status() == {"max_state_age": "0.5", "largest_state_age_s": "2.0"}
    age.new_run()
    assert age.status()["largest_state_age_s"] == "0.0"
    off = TL.StampAge(0.0)
    assert not off.on and off.status()["largest_state_age_s"] == "off"
