"""Is every step of a run in its bag?  Per-topic step sets against the run's step count (issue 12 item 4).

A run of N steps (states 0..N, the last one marked ``topics.END_OF_RUN``) publishes, per step:

* ``/joint_states``: states 0..N (a re-sent state repeats a step, which is not a gap);
* ``/blfanbg_sim/disturbance``: steps 0..N-1 (the disturbance of each integrated period);
* ``/clock``: every ``timing.clock_period`` (its stride, found from the bag), from step 0;
* the controller's topics and ``/effort_controller/commands``: every state it answered, which in lockstep
  (and in an offline bag) is every state 0..N.  In realtime the controller may skip states (its input queue
  keeps the newest), so there the expected set is every step answered on *any* of these topics: a
  message that reached the recorder on one topic and not on another is a gap.

An offline bag (``blfanbg simulate --bag``) has every topic at every step 0..N (every ``blfanbg.decimation``
steps).  Steps come from the messages themselves (header stamp, Clock value, the command's ``step:<k>``
label; an unlabelled command's log_time), so the check holds whatever the bag's log_time mode.
"""

from __future__ import annotations

import json
from typing import Dict, Iterable, List, Optional, Set

import numpy as np

from blfanbg_ros.bag.cdr import command_step_of, frame_id_of, stamp_ns_of
from blfanbg_ros.bag.metadata import read_metadata_yaml
from blfanbg_ros.bag.reader import decimation_of, iter_raw, read_manifest
from blfanbg_ros.core import topics as T
from blfanbg_ros.core.timeline import step_of_ns

SIM_TOPICS = (T.JOINT_STATES, T.DISTURBANCE, T.CLOCK)
CONTROLLER_TOPICS = (T.COMMANDS, T.REFERENCE, T.BOUNDS_LOWER, T.BOUNDS_UPPER, T.ERROR, T.GAINS, T.NETWORK, T.TORQUE)


def ranges_text(steps: Iterable[int], limit: int = 5) -> str:
    """``6135-6144, 7000`` for the sorted steps; at most ``limit`` ranges, then ``...``."""
    runs: List[List[int]] = []
    for k in sorted(steps):
        if runs and k == runs[-1][1] + 1:
            runs[-1][1] = k
        else:
            runs.append([k, k])
    text = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs[:limit])
    return text + (", ..." if len(runs) > limit else "")


def _dt_of(path: str, stamps: List[int]) -> float:
    try:
        dt = json.loads(read_manifest(path).get("params.blfanbg_sim", "{}") or "{}").get("dt")
    except ValueError:
        dt = None
    if dt:
        return float(dt)
    diffs = np.diff(np.unique(np.asarray(stamps, dtype=np.int64)))
    return float(np.median(diffs)) * 1e-9 if diffs.size else 1.0


def steps_by_topic(path: str, verify: bool = True):
    """({topic: set of steps}, end_of_run step or None, dt) of a bag's recorded topics."""
    stamps: Dict[str, List[int]] = {t: [] for t in T.RECORDED}
    labelled: List[int] = []
    end_ns: Optional[int] = None
    for topic, msgtype, log_time, _, data in iter_raw(path, T.RECORDED, verify=verify):
        if topic == T.COMMANDS:
            k = command_step_of(data)
            if k is not None:
                labelled.append(k)
                continue
            stamps[topic].append(log_time)  # an unlabelled command (an offline bag's): its log_time is its step
            continue
        ns = stamp_ns_of(data, msgtype)
        if ns is None:
            continue
        stamps[topic].append(ns)
        if topic == T.JOINT_STATES and frame_id_of(data) == T.END_OF_RUN:
            end_ns = ns
    dt = _dt_of(path, stamps[T.JOINT_STATES])
    steps = {t: {step_of_ns(ns, dt) for ns in v} for t, v in stamps.items()}
    steps[T.COMMANDS] |= set(labelled)
    end = step_of_ns(end_ns, dt) if end_ns is not None else None
    return steps, end, dt


def _stride(steps: Set[int]) -> int:
    diffs = np.diff(np.asarray(sorted(steps)))
    return int(diffs.min()) if diffs.size else 1


def expected_steps(steps: Dict[str, Set[int]], last: int, offline: bool, lockstep: bool,
                   decimation: int = 1, torn: bool = False) -> Dict[str, Set[int]]:
    """{topic: the steps it must hold} for a run whose last state is step ``last`` (module docstring); ``torn``:
    the newest step the controller answered may be on some of its topics only (a recovered, cut file)."""
    if offline:
        every = set(range(0, last + 1, max(1, decimation)))
        return {t: every for t in steps}
    out = {T.JOINT_STATES: set(range(last + 1)), T.DISTURBANCE: set(range(last))}
    if steps.get(T.CLOCK):
        out[T.CLOCK] = set(range(0, last + 1, _stride(steps[T.CLOCK])))
    answered = set(range(last + 1)) if lockstep else set().union(*(steps.get(t, set()) for t in CONTROLLER_TOPICS))
    if torn and answered:
        answered = answered - {max(answered)}
    for t in CONTROLLER_TOPICS:
        out[t] = answered
    return {t: v for t, v in out.items() if t in steps}


def recording_gaps(path: str, last_step: Optional[int] = None, verify: bool = True) -> List[str]:
    """One line per recorded topic that lacks steps of the run (empty: the bag holds every step).

    ``last_step``: the run's last state (bringup: the simulator's step count); by default the bag's
    end-of-run state, else the last state in the bag (then a loss at the very end cannot be seen).
    """
    meta = read_metadata_yaml(path)
    custom = meta.get("custom_data") or {}
    offline = "blfanbg.log_time" not in custom  # the recorder writes it; blfanbg simulate --bag does not
    lockstep = custom.get("blfanbg.timing.mode") == "lockstep"
    recorded = {t["topic_metadata"]["name"] for t in meta.get("topics_with_message_count", [])}
    steps, end, _ = steps_by_topic(path, verify=verify)
    steps = {t: v for t, v in steps.items() if t in recorded}
    # bag recover kept a cut file up to the cut (it says so: blfanbg.recovered_cut): the step being written there
    # is torn (some of its topics in the file, some not), on the simulator's topics and on the controller's alike,
    # and a cut tears no earlier step; recover counted the loss itself (its lost bytes)
    torn = 1 if end is None and custom.get("blfanbg.recovered_cut") == "true" else 0
    if last_step is None:
        last_step = end
    if last_step is None:
        seen = steps.get(T.JOINT_STATES) or set().union(*steps.values())
        if not seen:
            return []
        last_step = max(seen) - torn
    expected = expected_steps(steps, last_step, offline, lockstep, decimation_of(custom), bool(torn))
    if lockstep and end is None:  # an interrupted run: the controller may not have answered the last state yet
        answered = set().union(*(steps.get(t, set()) for t in CONTROLLER_TOPICS))
        for t in CONTROLLER_TOPICS:
            if t in expected:
                expected[t] = set(range(max(answered) + 1 - torn)) if answered else set()
    lines = []
    for topic in T.RECORDED:
        if topic not in expected:
            continue
        missing = expected[topic] - steps[topic]
        if missing:
            lines.append(f"{topic}: {len(missing)} of {len(expected[topic])} steps missing "
                         f"(steps {ranges_text(missing)}); the recording has a gap")
    return lines
