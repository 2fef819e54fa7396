"""Who may command the plant (core.command_gate) and realtime deadline accounting (core.pacing.DeadlineMonitor)."""

from __future__ import annotations

import pytest

from blfanbg_ros.core.command_gate import (ACCEPT, FOREIGN, SESSION_PREFIX, CommandGate, SessionLookup,
                                           handshake_refusal, is_session, new_session, session_of)
from blfanbg_ros.core.pacing import DeadlineMonitor, Resend

CTL = ("/", "blfanbg_controller")
OTHER = ("/", "intruder")
REC = ("/", "blfanbg_recorder")


def test_sessions_are_random_labels_found_after_the_step_label():
    a, b = new_session(), new_session()
    assert a != b and a.startswith(SESSION_PREFIX) and len(a) == len(SESSION_PREFIX) + 16
    assert session_of(["step:3", a]) == a
    assert session_of(["step:3"]) == "" and session_of([]) == ""
    assert session_of([a]) == ""  # dim[0] is the step label, never the session


def test_the_gate_binds_the_first_session_and_counts_every_other_command():
    gate = CommandGate()
    ours, theirs = new_session(), new_session()
    assert gate.admit(theirs) == ACCEPT  # unbound: the handshake decided who may be first
    gate.bind(ours)
    gate.bind(theirs)  # a second bind does not move it
    assert [gate.admit(s) for s in (ours, theirs, "", ours, theirs)] == [ACCEPT, FOREIGN, FOREIGN, ACCEPT, FOREIGN]
    assert gate.foreign == 3
    assert gate.warn_once() and not gate.warn_once()  # one warning, the count goes on


def test_a_controller_without_a_session_binds_the_empty_one():
    gate = CommandGate()
    gate.bind("")
    assert gate.admit("") == ACCEPT and gate.admit(new_session()) == FOREIGN


def test_session_labels_are_what_new_session_makes():
    assert is_session(new_session())
    for bad in ("", "session:", "session:0123", "session:0123456789ABCDEF", "x" + new_session(),
                new_session() + "0", "step:3"):
        assert not is_session(bad), bad


def test_a_request_is_due_at_once_and_again_after_each_unanswered_period():
    r = Resend(0.5)
    assert r.due(100.0)                      # never sent
    r.sent(100.0)
    assert not r.due(100.49) and r.due(100.5)
    r.sent(100.7)                            # the period counts from the last send
    assert not r.due(101.1) and r.due(101.2)


def test_the_lookup_binds_the_peers_parameter_before_any_command():
    """The race of the realtime hijacker test: whoever answered state 0 first was bound.  With the peer's
    parameter read at the handshake, a faster foreign command is refused from the first one on."""
    ours, theirs = new_session(), new_session()
    lookup, gate = SessionLookup(wait=3.0, retry=0.5), CommandGate()
    assert lookup.ask(CTL, now=10.0) and lookup.outcome is None
    assert not lookup.ask(CTL, now=10.5)           # the same peer: the same lookup goes on
    assert lookup.request_due(10.5)
    lookup.sent(10.5)
    assert not lookup.request_due(10.9) and lookup.request_due(11.0)  # unanswered for retry s: ask again
    lookup.sent(11.0)
    assert not lookup.expire(12.9) and lookup.outcome is None
    lookup.answer(ours)
    lookup.answer(theirs)                            # a later answer does not move it
    assert lookup.outcome == ours and not lookup.timed_out and not lookup.request_due(20.0)
    gate.bind(lookup.outcome)                        # at the start, before state 0
    assert gate.admit(theirs) == FOREIGN and gate.admit("") == FOREIGN and gate.admit(ours) == ACCEPT


def test_a_peer_without_a_session_or_silent_falls_back_to_the_first_command():
    for value, reason in ((None, "has no command_session parameter"),
                          ("", "has a command_session parameter that is not a session label ('')"),
                          ("session:xyz", "has a command_session parameter that is not a session label ('session:xyz')")):
        lookup = SessionLookup()
        lookup.ask(CTL, 0.0)
        lookup.answer(value)
        assert (lookup.outcome, lookup.reason, lookup.timed_out) == ("", reason, False), value
    slow = SessionLookup(wait=3.0, retry=0.5)        # a peer whose service is there but slow: asked until it answers
    slow.ask(CTL, 5.0)
    slow.sent(5.0)
    assert not slow.expire(60.0) and slow.outcome is None and slow.request_due(60.0)
    ours = new_session()
    slow.answer(ours)
    assert slow.outcome == ours and not slow.timed_out
    no_service = SessionLookup(wait=3.0)
    no_service.ask(CTL, 0.0)
    assert not no_service.expire(2.99)
    assert no_service.expire(3.0) and no_service.outcome == "" and no_service.timed_out
    assert no_service.reason == "offered no parameter service within 3 s"
    assert not no_service.expire(9.0)                # ended once
    no_service.answer(new_session())                 # too late: the outcome stays
    assert no_service.outcome == ""


def test_a_new_peer_or_a_broken_handshake_starts_a_new_lookup():
    """Keyed by the peer's endpoint (name and publisher GID): a controller restarted under the same name, or a
    handshake that stopped holding, is asked again, never answered from the last lookup."""
    first, restarted = (CTL, (1, 2)), (CTL, (3, 4))
    lookup = SessionLookup(wait=3.0)
    lookup.ask(first, 0.0)
    lookup.answer(new_session())
    assert lookup.ask(restarted, 4.0) and lookup.outcome is None and lookup.request_due(4.0)
    assert not lookup.expire(5.0)
    lookup.forget()                                  # the handshake broke for longer than wait
    assert lookup.peer is None and lookup.resend.sent_at is None
    assert lookup.ask(restarted, 100.0) and not lookup.expire(101.0)  # the clock starts again
    assert lookup.expire(103.0)


def test_the_handshake_needs_one_command_publisher_that_also_subscribes_the_states():
    assert handshake_refusal([CTL], [CTL]) is None
    assert handshake_refusal([CTL], [REC, CTL]) is None           # a recorder beside the controller
    assert handshake_refusal([], [CTL]) == "no command publisher"
    spoof = handshake_refusal([OTHER], [CTL])                     # a publisher + somebody else's subscription
    assert spoof.startswith("the command publisher's node /intruder does not subscribe the joint states; rule:")
    two = handshake_refusal([CTL, OTHER], [CTL, OTHER])
    assert two.startswith("2 command publishers (/blfanbg_controller, /intruder); rule: exactly one")
    assert handshake_refusal([("/arm", "blfanbg_controller")], [CTL]) is not None  # same name, other namespace
    unknown = ("_NODE_NAMESPACE_UNKNOWN_", "_NODE_NAME_UNKNOWN_")  # rmw, before the graph names the node
    assert handshake_refusal([unknown], [unknown]) == "the command publisher's node is not known yet (graph)"


DT = 1e-4


def test_deadline_monitor_counts_late_and_missed_commands_and_lag_percentiles():
    m = DeadlineMonitor(DT, max_lag=0.0, late_after=10 * DT)
    k = 0
    for lag in [0, 0, 1, 2, 5, 11, 30, 0, 0, 0]:  # one command per 10 steps, answering the state `lag` back
        m.command(k, k - lag if k - lag >= 0 else 0)
        for _ in range(10):
            assert not m.step(k)
            k += 1
    assert m.commands == 10 and m.missed == 90  # 9 of every 10 steps ran on the held torque
    # lags: the first command (k = 0) can only answer step 0
    assert m.late == 2                          # 11 and 30 steps > 10 steps
    assert m.percentile(50) == pytest.approx(0 * DT) and m.percentile(90) == pytest.approx(11 * DT)
    assert m.percentile(100) == pytest.approx(30 * DT) and m.summary()["lag_max_s"] == pytest.approx(30 * DT)
    assert m.summary()["max_lag_tripped"] is False


def test_max_lag_trips_once_when_the_applied_torque_gets_too_old():
    m = DeadlineMonitor(DT, max_lag=50 * DT, late_after=10 * DT)
    m.command(0, 0)
    tripped = [k for k in range(200) if m.step(k)]
    assert tripped == [51]  # age 51 steps > 50: once
    assert m.tripped.startswith("timing.max_lag: the torque applied at t = 0.0051 s answers the state of t = 0 s,")
    assert m.tripped.endswith("rule: <= 0.005 s")
    fresh = DeadlineMonitor(DT, max_lag=50 * DT, late_after=10 * DT)
    for k in range(200):  # a command every 20 steps keeps the age under the limit
        if k % 20 == 0:
            fresh.command(k, k - 5 if k >= 5 else 0)
        assert not fresh.step(k)
    assert fresh.max_age == 24 and fresh.tripped is None


def test_max_lag_zero_never_trips_and_unlabelled_commands_answer_their_arrival_step():
    m = DeadlineMonitor(DT, max_lag=0.0, late_after=0.0)
    assert not any(m.step(k) for k in range(10_000))
    waiting = DeadlineMonitor(DT, max_lag=DT, late_after=0.0)
    assert not any(waiting.step(k) for k in range(1000)) and waiting.max_age == 0  # no command yet: nothing ages
    m.command(500, None)
    m.command(600, 700)  # a label from the future (a stray): taken as its arrival step
    assert m.late == 0 and m.lags == {0: 2} and m.answered == 600


def test_loop_latency_times_each_state_to_its_answer_once():
    """core.pacing.LoopLatency: the wall time from a state's publication to the command labelled with its step;
    a second answer, an answer to a step out of the window or to no step is not timed; nearest-rank percentiles."""
    from blfanbg_ros.core.pacing import LoopLatency
    lat = LoopLatency(window=8)
    for k in range(10):
        lat.published(k, 10.0 + k * 1e-3)
    for k, delay in ((9, 200e-6), (8, 300e-6), (7, 900e-6), (6, 250e-6)):
        lat.answered(k, 10.0 + k * 1e-3 + delay)
    lat.answered(9, 11.0)     # a second answer to step 9
    lat.answered(1, 11.0)     # step 1's slot now holds step 9: out of the window
    lat.answered(None, 11.0)  # an unlabelled command
    s = lat.summary()
    assert s["latency_answers"] == 4 and s["latency_unmatched"] == 3
    assert (s["latency_p50_us"], s["latency_p99_us"], s["latency_max_us"]) == (250.0, 900.0, 900.0)
