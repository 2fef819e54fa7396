"""The controller node's policies as plain objects: joint mapping, the stamp time line, the state watchdog."""

import math

import pytest

from blfanbg_ros.core import timeline as TL
from blfanbg_ros.core import watchdog as WD
from blfanbg_ros.core.joint_map import JointMap, JointStateRejected
from blfanbg_ros.core.timeline import StampTimeline
from blfanbg_ros.core.watchdog import StateWatchdog

J = ["shoulder", "elbow"]


# ---------------------------------------------------------------- joint map

def test_same_order_passes_through():
    assert JointMap(J).measure(J, [0.1, 0.2], [1.0, 2.0]) == ([0.1, 0.2], [1.0, 2.0], [], False)


def test_any_order_and_extra_joints_are_matched_by_name():
    q, dq, unknown, reordered = JointMap(J).measure(["gripper", "elbow", "shoulder"], [9.0, 0.2, 0.1],
                                                    [9.0, 2.0, 1.0])
    assert (q, dq, unknown, reordered) == ([0.1, 0.2], [1.0, 2.0], ["gripper"], True)
    # an extra joint alone, our joints in our order: ignored, not reordered
    assert JointMap(J).measure(["shoulder", "x", "elbow"], [0.1, 5.0, 0.2], [1.0, 5.0, 2.0])[2:] == (["x"], False)


@pytest.mark.parametrize("names,pos,vel,kind", [
    (["shoulder"], [0.1], [1.0], "missing_joint"),
    (["shoulder", "elbow", "elbow"], [0.1, 0.2, 0.3], [1.0, 2.0, 3.0], "duplicate_joint"),
    (J, [0.1], [1.0, 2.0], "size_mismatch"),
    (J, [0.1, math.nan], [1.0, 2.0], "non_finite"),
    (["elbow", "shoulder"], [0.1, 0.2], [math.inf, 2.0], "non_finite"),
])
def test_bad_states_are_rejected_with_their_kind(names, pos, vel, kind):
    with pytest.raises(JointStateRejected) as e:
        JointMap(J).measure(names, pos, vel)
    assert e.value.kind == kind and isinstance(e.value, ValueError)


def test_orders_are_cached_but_bounded():
    m = JointMap(J)
    for i in range(40):
        m.measure(["elbow", "shoulder"] + [f"x{i}"], [0.2, 0.1, 0.0], [2.0, 1.0, 0.0])
    assert len(m._orders) == JointMap.CACHE


# ---------------------------------------------------------------- time line

def test_steps_advance_and_repeats_are_answered_again():
    tl = StampTimeline(rebase_timeout=1.0)
    assert [tl.decide(k, 0.0, False) for k in (0, 1, 2)] == [TL.STEP] * 3
    assert tl.decide(2, 0.1, True) == TL.REPEAT
    assert tl.decide(2, 0.1, False) == TL.STALE and tl.decide(1, 0.1, False) == TL.STALE
    assert tl.last_k == 2
    assert tl.decide(5, 0.2, False) == TL.STEP  # a gap is a step (the sim is ahead)


def test_step_zero_is_a_new_run_only_after_the_simulator_left():
    tl = StampTimeline(rebase_timeout=1.0)
    for k in range(5):
        tl.decide(k, 0.0, False)
    assert tl.decide(0, 0.0, False) == TL.STALE  # a stray stamp 0 from a simulator that is still there
    tl.simulator_left = True
    assert tl.decide(0, 0.1, False) == TL.NEW_RUN and tl.last_k == 0 and not tl.simulator_left


def test_an_unbroken_stream_of_old_stamps_is_followed_after_the_timeout():
    tl = StampTimeline(rebase_timeout=1.0)
    tl.decide(0, 0.0, False)
    tl.decide(10 ** 9, 0.0, False)  # one far-future stamp
    decisions = [tl.decide(k, 0.1 * k, False) for k in range(1, 13)]  # the real stream, 0.1 s apart
    assert decisions[:10] == [TL.STALE] * 10  # from t = 0.1 s to 1.0 s: less than the timeout
    assert decisions[10] == TL.REBASE  # t = 1.1 s: 1 s of old stamps
    assert decisions[11] == TL.STEP and tl.last_k == 12


def test_a_restart_seen_as_old_stamps_from_step_zero_is_a_new_run():
    tl = StampTimeline(rebase_timeout=1.0)
    for k in range(100):
        tl.decide(k, 0.0, False)
    out = [tl.decide(k, 0.2 * k, False) for k in range(7)]  # a new simulator from 0, never seen to leave
    assert out[:5] == [TL.STALE] * 5 and out[5] == TL.REBASE_NEW_RUN


def test_two_stray_stamps_far_apart_never_add_up_to_a_rebase():
    tl = StampTimeline(rebase_timeout=1.0)
    for k in range(100):
        tl.decide(k, 0.0, False)
    assert tl.decide(3, 0.0, False) == TL.STALE
    assert tl.decide(4, 2.0, False) == TL.STALE  # 2 s later: the first one does not count any more
    assert tl.stale_lasted(2.0) == 0.0
    assert StampTimeline(0.0).decide(0, 0.0, False) == TL.STEP


# ---------------------------------------------------------------- watchdog

def test_watchdog_acts_after_the_timeout_and_resumes():
    wd = StateWatchdog(timeout=0.5)
    assert wd.period == 0.25
    assert wd.check(10.0, True) == WD.QUIET  # no state yet
    assert not wd.feed(10.0)
    assert wd.check(10.4, True) == WD.QUIET
    assert wd.check(10.5, True) == WD.START and wd.timeouts == 1
    assert wd.check(10.75, True) == WD.CONTINUE and wd.timeouts == 1
    assert wd.feed(11.0) is True and not wd.timed_out  # the outage ends: the node resumes
    assert wd.check(11.6, True) == WD.START and wd.timeouts == 2


def test_watchdog_goes_idle_when_the_subscriber_left():
    wd = StateWatchdog(timeout=0.5)
    wd.feed(0.0)
    assert wd.check(1.0, False) == WD.IDLE
    assert wd.check(5.0, True) == WD.QUIET  # waits for the next state, then watches again
    wd.feed(6.0)
    assert wd.check(6.6, True) == WD.START


def test_watchdog_off():
    wd = StateWatchdog(timeout=0.0)
    wd.feed(0.0)
    assert wd.check(100.0, True) == WD.QUIET and wd.period == 0.5


# ---------------------------------------------------------------- the simulator's pacing

from blfanbg_ros.core.pacing import CommandTimeout, RealtimePacer  # noqa: E402


def test_pacer_follows_scaled_wall_time_in_bounded_batches():
    pacer = RealtimePacer(dt=1e-3, real_time_factor=2.0, max_batch=50, total_steps=300)
    assert pacer.steps_due(0.0105, 0) == 21          # 21 ms of sim time is due after 10.5 ms at 2x
    assert pacer.steps_due(1.0, 0) == 50             # never more than a batch per tick
    assert pacer.steps_due(1.0, 290) == 10           # never past the run's length
    assert pacer.steps_due(0.001, 10) == 0           # ahead of wall time: nothing (not negative)
    assert RealtimePacer(1e-3, 1.0, 10 ** 6, None).steps_due(5.0, 0) == 5000


def test_command_timeout_fires_once_and_clears_on_a_command():
    ct = CommandTimeout(timeout=0.3)
    ct.command(1.0)
    assert not ct.expires(1.2)
    assert ct.expires(1.3) and ct.timeouts == 1
    assert not ct.expires(2.0)  # once per outage
    assert ct.command(2.1) is True and not ct.timed_out
    assert not CommandTimeout(0.0).expires(1e9)


# ---------------------------------------------------------------- issue 12: repeated stamps, joint mismatch, presence

def test_a_repeated_stamp_buys_at_most_one_control_step():
    """A stamp of the last step with other values, repeated for 5 s: the old time line took a new
    control step every rebase_timeout (about every 1.06 s); it may be followed once, never again."""
    tl = StampTimeline(rebase_timeout=1.0)
    for k in range(6):
        assert tl.decide(k, 0.0, False) == TL.STEP
    out = [tl.decide(5, 0.01 * i, False) for i in range(1, 501)]  # 5 s of step 5, every 10 ms
    assert out.count(TL.REBASE) == 1 and out.count(TL.STEP) == 0
    assert set(out) == {TL.STALE, TL.REBASE}
    assert tl.decide(6, 5.1, False) == TL.STEP  # time moves on: the next step is a step
    assert [tl.decide(6, 5.1 + 0.01 * i, False) for i in range(1, 200)].count(TL.REBASE) == 1


def test_an_old_stamp_stream_still_rebases_after_a_repeated_one_was_followed():
    tl = StampTimeline(rebase_timeout=1.0)
    for k in range(6):
        tl.decide(k, 0.0, False)
    assert [tl.decide(5, 0.1 * i, False) for i in range(1, 12)][-1] == TL.REBASE
    tl.decide(10 ** 9, 2.0, False)  # a far-future stamp, then the real stream: followed again
    assert TL.REBASE in [tl.decide(6 + i, 2.0 + 0.1 * i, False) for i in range(1, 13)]


from blfanbg_ros.core.joint_map import JointMismatch  # noqa: E402


def test_joint_mismatch_gives_up_after_its_timeout_and_a_valid_state_ends_it():
    jm = JointMismatch(J, timeout=2.0)
    assert not jm.rejected(["a", "b"], 10.0)
    assert not jm.rejected(["a", "b"], 11.9)
    text = jm.describe("/arm/joint_states", 11.9)
    assert text.startswith("joints: /arm/joint_states names ['a', 'b'], this controller controls "
                           "['shoulder', 'elbow'] (missing ['shoulder', 'elbow']) for 1.9 s")
    jm.valid()  # a valid state between: the count starts again
    assert not jm.rejected(["a", "b"], 12.0) and not jm.rejected(["a", "b"], 13.9)
    assert jm.rejected(["a", "b"], 14.0)
    never = JointMismatch(J, timeout=0.0)
    assert not never.rejected(["a"], 0.0) and not never.rejected(["a"], 1e9)


def test_a_recorder_alone_is_no_simulator():
    assert WD.simulator_present(state_publishers=1, command_subscriptions=1, listeners=0)
    assert WD.simulator_present(1, 2, 1)
    assert not WD.simulator_present(1, 1, 1)   # only the recorder subscribes the commands: the simulator left
    assert not WD.simulator_present(0, 2, 1)   # nobody publishes the states
    assert not WD.simulator_present(1, 0, 0)


def test_the_watchdog_acts_while_anything_but_the_listeners_takes_the_commands():
    """The state publisher's presence does not matter: an effort controller whose broadcaster died still
    applies our last command (the watchdog's question, core.watchdog.command_consumer_present)."""
    assert WD.command_consumer_present(command_subscriptions=1, listeners=0)
    assert WD.command_consumer_present(2, 1)
    assert not WD.command_consumer_present(1, 1)  # the recorder alone
    assert not WD.command_consumer_present(0, 0)


# ---------------------------------------------------------------- topic names in a namespace

from blfanbg_ros.core import topics as T  # noqa: E402


def test_contract_topics_are_relative_except_clock_and_diagnostics():
    assert T.relative(T.JOINT_STATES) == "joint_states"
    assert T.relative(T.COMMANDS) == "effort_controller/commands"
    assert T.relative(T.DISTURBANCE) == "blfanbg_sim/disturbance"
    assert T.relative(T.CLOCK) == "/clock" and T.relative(T.DIAGNOSTICS) == "/diagnostics"
    assert all(not T.relative(t).startswith("/") for t in T.TYPES if t not in T.GLOBAL)


@pytest.mark.parametrize("ns", ["", "/", "arm", "/arm", "/robots/arm_2"])
def test_resolve_and_unresolve_are_inverse(ns):
    prefix = "" if ns in ("", "/") else "/" + ns.lstrip("/")
    for t in T.TYPES:
        full = T.resolve(t, ns)
        assert full == (t if t in T.GLOBAL else prefix + t)
        assert T.unresolve(full, ns) == t


@pytest.mark.parametrize("bad", ["/arm/", "//arm", "/1arm", "/arm-1", "a//b", "/a b"])
def test_bad_namespaces_are_refused_with_the_rule(bad):
    with pytest.raises(ValueError) as e:
        T.check_namespace(bad, "--namespace")
    assert str(e.value).startswith(f"--namespace: {bad!r}, rule: /name[/name...]")


def test_watchdog_is_idle_after_the_run_ended_until_the_next_state():
    wd = StateWatchdog(timeout=0.5)
    wd.feed(0.0)
    wd.run_ended()  # the simulator's final state
    assert wd.check(5.0, True) == WD.QUIET  # a recorder still on the topic is no reason to act
    wd.feed(6.0)
    assert wd.check(6.6, True) == WD.START


def test_each_joint_order_is_mentioned_once_and_the_set_is_bounded():
    from blfanbg_ros.core.joint_map import NameReport
    report = NameReport()
    assert report.first_time(["elbow", "shoulder"]) and not report.first_time(["elbow", "shoulder"])
    assert report.first_time(["elbow", "shoulder", "gripper"])  # another list: said once too
    for i in range(2 * NameReport.LIMIT):
        report.first_time([f"j{i}"])
    assert len(report.seen) == NameReport.LIMIT and not report.first_time(["new"])  # a flood costs nothing
