"""Recorder and replay over real DDS (separate processes, see conftest.ros_env).

The recorder runs as ``python -m blfanbg_ros.ros.recorder_node``; a helper
process publishes known counts; signals are real (SIGINT, SIGTERM, SIGKILL).
"""

from __future__ import annotations

import json
import re
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import freeze
from ros_probe import stop as probe_stop, wait_exit

from blfanbg_ros import bag as B
from blfanbg_ros.core import topics as T

HERE = os.path.dirname(os.path.abspath(__file__))
PUB = os.path.join(os.path.dirname(HERE), "bagtool_pub.py")  # helpers stay in test/
LISTEN = os.path.join(os.path.dirname(HERE), "bagtool_listen.py")

FIVE = [T.JOINT_STATES, T.COMMANDS, T.REFERENCE, T.BOUNDS_LOWER, T.TORQUE]


def start_recorder(ros_env, out, topics=None, extra=()):
    args = ["--ros-args", "-p", f"output:={out}"]
    if topics:
        args += ["-p", "topics:=[" + ",".join(f"'{t}'" for t in topics) + "]"]
    for kv in extra:
        args += ["-p", kv]
    return ros_env.python("blfanbg_ros.ros.recorder_node", *args)


def wait_line(proc, prefix, timeout=20.0):
    """Read proc's stdout until a line starting with prefix; return it."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            if proc.poll() is not None:
                break
            continue
        if line.startswith(prefix):
            return line
    raise AssertionError(f"no {prefix!r} from {proc.args}: rc={proc.poll()} stderr={proc.stderr.read()[-2000:]}")


def publish(ros_env, topics, count, rate, dt=1e-3, linger=1.0, extra=()):
    pub = ros_env.spawn([sys.executable, PUB, "--topics", *topics, "--count", str(count), "--rate", str(rate),
                         "--dt", str(dt), "--depth", "5000", "--linger", str(linger), *extra])
    line = wait_line(pub, "PUBLISHED", timeout=60)
    rc = pub.wait(timeout=30)
    assert rc == 0, f"publisher exited {rc}: {pub.stderr.read()[-2000:]}"
    return int(line.split()[1]), float(line.split()[3])


def stop(proc, sig, timeout=30.0):
    """ros_probe.stop with the signal first and 30 s: a recorder finishes its bag before it exits."""
    return probe_stop(proc, timeout, sig)


def counts(meta):
    return {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}


@pytest.mark.serial  # asserts the publisher kept its 1 kHz pace (elapsed), which another test's load can break
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_finalises_a_complete_bag_without_drops(ros_env, tmp_path, sig):
    """5 topics x 1000 Hz for 2 s (5000 messages/s): every published message is in the bag."""
    out = str(tmp_path / "run")
    rec = start_recorder(ros_env, out, FIVE)
    total, elapsed = publish(ros_env, FIVE, count=2000, rate=1000.0)
    assert total == 10000 and elapsed < 4.0
    rc, _, err = stop(rec, sig)
    assert rc == 0, err
    meta = B.read_metadata_yaml(out)
    assert meta["message_count"] == total, err
    assert counts(meta) == {t: 2000 for t in FIVE}
    # a finished file: footer, summary, statistics; the recorder logged the counts
    from mcap.reader import make_reader
    with open(os.path.join(out, "run_0.mcap"), "rb") as f:
        st = make_reader(f).get_summary().statistics
    assert st.message_count == total
    assert "2000 written / 2000 received" in err
    # log_time is the sim stamp: message i at i*dt
    stamps = [lt for topic, _, lt, _, _ in B.iter_raw(out, [T.JOINT_STATES])]
    assert stamps == [i * 1_000_000 for i in range(2000)]
    # every message decodes in rosbags (trailing-padding fix), including the ones ending in empty arrays
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(out) as reader:
        n = sum(1 for c, t, raw in reader.messages() if store.deserialize_cdr(raw, c.msgtype) is not None)
    assert n == total
    # offered QoS of the publishers was discovered and stored
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in meta["topics_with_message_count"]}
    assert qos[T.JOINT_STATES][0]["reliability"] == "reliable"


def test_sigkill_leaves_a_file_that_recover_makes_valid(ros_env, tmp_path):
    out = str(tmp_path / "killed")
    rec = start_recorder(ros_env, out, FIVE, extra=["chunk_size:=65536"])
    total, _ = publish(ros_env, FIVE, count=1500, rate=1000.0, linger=0.5)
    time.sleep(0.5)
    os.killpg(rec.pid, signal.SIGKILL)
    rec.wait(timeout=10)
    assert not os.path.exists(os.path.join(out, "metadata.yaml"))
    with pytest.raises(B.BagError):
        B.bag_info(out)
    from blfanbg_ros.cli import main as cli
    assert cli.main(["bag", "recover", out]) == 0
    meta = B.read_metadata_yaml(out)
    from mcap.reader import make_reader
    with open(os.path.join(out, "killed_0.mcap"), "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == meta["message_count"]
    assert all(ci.message_index_length > 0 for ci in summary.chunk_indexes)
    # at most the chunk being filled is lost: a 64 KiB chunk holds < 1000 of these messages
    assert total - 1000 <= meta["message_count"] <= total
    assert set(counts(meta)) == set(FIVE)
    # the recorder's custom_data is back (from the file's own record), so the gap check reads a ROS bag, and
    # recover says that it cut the file
    custom = meta["custom_data"]
    assert {"blfanbg.version", "blfanbg.log_time", "blfanbg.namespace"} <= set(custom), custom
    assert custom["blfanbg.log_time"] in ("sim", "receive") and custom["blfanbg.namespace"] == "/", custom
    assert custom["blfanbg.recovered"] == "true" and custom["blfanbg.recovered_cut"] == "true", custom


def test_manifest_from_the_nodes_parameters(ros_env, tmp_path):
    """Without params_file the recorder asks /blfanbg_sim and /blfanbg_controller for their parameters."""
    from blfanbg_ros.core.schema import load_params_file
    from conftest import config
    out = str(tmp_path / "man")
    rec = start_recorder(ros_env, out, [T.JOINT_STATES])
    publish(ros_env, [T.JOINT_STATES], count=200, rate=100.0, linger=2.0, extra=["--fake-nodes", config("step.yaml")])
    rc, _, err = stop(rec, signal.SIGINT)
    assert rc == 0, err
    man = B.read_manifest(out)
    blocks = load_params_file(config("step.yaml"))
    assert json.loads(man["params.blfanbg_sim"]) == json.loads(json.dumps(blocks["sim"]))
    assert json.loads(man["params.blfanbg_controller"]) == json.loads(json.dumps(blocks["controller"]))
    assert man["params_sha256"] == B.params_hash(blocks["sim"], blocks["controller"])
    assert man["controller"] == "blf_anbg"
    # node options are recorded beside the scenario, outside its hash
    assert json.loads(man["options.blfanbg_sim"])["timing.mode"] == "lockstep"
    assert json.loads(man["options.blfanbg_controller"])["state_timeout"] == 0.5
    assert "timing.mode" not in json.loads(man["params.blfanbg_sim"])
    assert B.read_metadata_yaml(out)["custom_data"]["blfanbg.params_sha256"] == man["params_sha256"]


def test_unwritable_output_is_a_clear_error(ros_env, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rec = start_recorder(ros_env, str(blocker / "bag"), FIVE)
    out, err = rec.communicate(timeout=30)
    assert rec.returncode == 2
    assert "cannot create bag directory" in err and "file/bag" in err
    assert "Traceback" not in err


def test_bad_params_file_is_a_clear_error(ros_env, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("blfanbg_sim:\n  ros__parameters:\n    dt: -1.0\n", encoding="utf-8")
    rec = start_recorder(ros_env, str(tmp_path / "bag"), FIVE, extra=[f"params_file:={bad}"])
    out, err = rec.communicate(timeout=30)
    assert rec.returncode == 2, err
    assert "dt: value is -1.0, rule gt<>" in err and str(bad) in err
    assert "Traceback" not in err


def small_bag(path, n=40, spacing_ns=20_000_000):
    w = B.BagWriter(path)
    ch = w.add_topic(T.JOINT_STATES, T.TYPES[T.JOINT_STATES])
    clk = w.add_topic(T.CLOCK, T.TYPES[T.CLOCK])
    for i in range(n):
        t = 1_000_000_000 + i * spacing_ns
        w.write(ch, B.encode_joint_state(t, ["joint1"], [float(i)]), t)
        w.write(clk, B.encode_clock(t), t)
    w.close()


@pytest.mark.serial  # wall-clock pacing, measured at arrival: a delayed listener beside another test breaks it
def test_replay_scales_timing_by_rate_and_publishes_clock(ros_env, tmp_path):
    d = str(tmp_path / "small")
    small_bag(d)
    listen = ros_env.spawn([sys.executable, LISTEN, "--topics", T.JOINT_STATES, T.CLOCK, "--count", "40",
                            "--timeout", "30"])
    wait_line(listen, "READY")
    rep = ros_env.python("blfanbg_ros.cli.main", "replay", d, "--rate", "2", "--clock", "50", "--delay", "0.5",
                         "--wait-for-subscribers", "1")
    got = json.loads(wait_line(listen, "{", timeout=40))
    assert rep.wait(timeout=30) == 0
    err = rep.stderr.read()
    js = np.array(got[T.JOINT_STATES])
    assert len(js) == 40
    # the stop line counts the bag's messages and, apart, the /clock messages the replay made
    made = re.search(r"published 40 messages and (\d+) /clock", err)
    assert made and int(made.group(1)) >= len(got[T.CLOCK]), err
    assert list(js[:, 1].astype(np.int64)) == [1_000_000_000 + i * 20_000_000 for i in range(40)]
    gaps = np.diff(js[:, 0])
    assert abs(np.median(gaps) - 0.010) < 0.003, gaps          # 20 ms in the bag, played at rate 2
    assert abs((js[-1, 0] - js[0, 0]) - 0.39) < 0.06
    clock = np.array(got[T.CLOCK])
    assert len(clock) >= 10                                   # ~50 Hz for ~0.4 s, not the bag's 40 /clock
    values = clock[:, 1]
    assert np.all(np.diff(values) >= 0)
    assert 1_000_000_000 <= values[0] and values[-1] <= 1_000_000_000 + 39 * 20_000_000 + 50_000_000


@pytest.mark.serial
def test_replay_waits_until_subscribers_have_the_tail(ros_env, tmp_path):
    """A burst of large messages: without the final wait_for_all_acked the replay process exits with
    samples unacknowledged and the subscriber misses the tail (seen: 29-327 of 800 arrived)."""
    d = str(tmp_path / "burst")
    w = B.BagWriter(d)
    ch = w.add_topic(T.JOINT_STATES, T.TYPES[T.JOINT_STATES])
    names = [f"j{i}" for i in range(2000)]
    for i in range(800):
        t = 1_000_000_000 + i * 1_000_000
        w.write(ch, B.encode_joint_state(t, names, [float(i)] * 2000), t)
    w.close()
    listen = ros_env.spawn([sys.executable, LISTEN, "--topics", T.JOINT_STATES, "--count", "800", "--timeout", "30"])
    wait_line(listen, "READY")
    rep = ros_env.python("blfanbg_ros.cli.main", "replay", d, "--rate", "1000", "--wait-for-subscribers", "1",
                         "--wait-for-all-acked", "30")  # the mechanism, with room for a loaded machine
    got = json.loads(wait_line(listen, "{", timeout=60))
    assert rep.wait(timeout=30) == 0, rep.stderr.read()
    assert [v for _, v in got[T.JOINT_STATES]] == [1_000_000_000 + i * 1_000_000 for i in range(800)]


def test_replay_without_clock_republishes_the_bags_clock(ros_env, tmp_path):
    d = str(tmp_path / "small")
    small_bag(d, n=10)
    listen = ros_env.spawn([sys.executable, LISTEN, "--topics", T.CLOCK, "--count", "10", "--timeout", "20"])
    wait_line(listen, "READY")
    rep = ros_env.python("blfanbg_ros.cli.main", "replay", d, "--rate", "4", "--delay", "0.5", "--topics", T.CLOCK,
                         "--wait-for-subscribers", "1")
    got = json.loads(wait_line(listen, "{", timeout=30))
    assert rep.wait(timeout=30) == 0
    assert [v for _, v in got[T.CLOCK]] == [1_000_000_000 + i * 20_000_000 for i in range(10)]


def test_replay_loop_starts_again_at_the_end(ros_env, tmp_path):
    d = str(tmp_path / "small")
    small_bag(d, n=5)
    listen = ros_env.spawn([sys.executable, LISTEN, "--topics", T.JOINT_STATES, "--count", "15", "--timeout", "30"])
    wait_line(listen, "READY")
    rep = ros_env.python("blfanbg_ros.cli.main", "replay", d, "--loop", "--topics", T.JOINT_STATES,
                         "--wait-for-subscribers", "1")
    got = json.loads(wait_line(listen, "{", timeout=40))
    rc, _, err = stop(rep, signal.SIGINT)
    # the signal asks the loop to stop: it ends before the next message and says what it published
    assert rc == 130 and re.search(r"published \d+ messages; interrupted", err), err
    once = [1_000_000_000 + i * 20_000_000 for i in range(5)]
    assert [v for _, v in got[T.JOINT_STATES]][:15] == once * 3


@pytest.mark.parametrize("entry", ["cli", "node"])
def test_replay_stops_on_a_signal_in_a_long_gap_between_messages(ros_env, tmp_path, entry):
    """A bag whose second message comes 600 s after the first: SIGINT (CLI) or SIGTERM (node) during that gap
    ends the replay, with its count (a stop request is seen within 0.1 s, not at the next message).  The
    parent here ignores SIGINT, as a shell without job control does, and the child inherits it: the replay
    installs its own handler, so the signal still stops it."""
    d = str(tmp_path / "sparse")
    small_bag(d, n=2, spacing_ns=600_000_000_000)
    listen = ros_env.spawn([sys.executable, LISTEN, "--topics", T.JOINT_STATES, "--count", "1", "--timeout", "30"])
    wait_line(listen, "READY")
    if entry == "cli":
        argv = [sys.executable, "-m", "blfanbg_ros.cli.main", "replay", d, "--topics", T.JOINT_STATES,
                "--wait-for-subscribers", "1"]
        sig = signal.SIGINT
    else:
        argv = [sys.executable, "-m", "blfanbg_ros.ros.replay_node", "--ros-args", "-p", f"bag:={d}",
                "-p", f"topics:=[{T.JOINT_STATES}]", "-p", "wait_subscribers:=1"]
        sig = signal.SIGTERM
    # SIGINT ignored, then exec (an ignored signal stays ignored across exec; no preexec_fn in a threaded parent)
    ignoring = "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); os.execv(sys.argv[1], sys.argv[1:])"
    rep = ros_env.spawn([sys.executable, "-c", ignoring, *argv])
    got = json.loads(wait_line(listen, "{", timeout=40))
    assert [v for _, v in got[T.JOINT_STATES]] == [1_000_000_000]
    rc, _, err = stop(rep, sig)
    if entry == "cli":
        assert rc == 130 and "published 1 message; interrupted" in err, err
    else:
        assert rc == 0 and "published 1 message" in err, err


def test_replay_loop_over_one_instant_plays_it_once(ros_env, tmp_path):
    """--loop over messages that all share one log time would publish them again at once, for ever (a busy
    loop): the replay says so and ends after one pass."""
    d = str(tmp_path / "one")
    small_bag(d, n=1)
    rep = ros_env.python("blfanbg_ros.cli.main", "replay", d, "--loop", "--topics", T.JOINT_STATES,
                         "--wait-for-all-acked", "0")
    rc, _, err = wait_exit(rep, timeout=60)
    assert rc == 0 and "hold 1 message at one instant; --loop played them once" in err and "published 1 message" in err, err


def test_replay_interrupted_while_waiting_for_subscribers_and_its_stacks_on_sigusr1(ros_env, tmp_path):
    """Stopped before anything was played: no "playing anyway" warning, 0 published, exit 130.  Before that, kill
    -USR1 prints the Python stacks (every blfanbg command registers it) and the replay goes on waiting."""
    d = str(tmp_path / "small")
    small_bag(d, n=5)
    rep = ros_env.python("blfanbg_ros.cli.main", "replay", d, "--wait-for-subscribers", "1")
    line = rep.stderr.readline()
    assert "replaying" in line, line
    os.kill(rep.pid, signal.SIGUSR1)
    dump = [rep.stderr.readline() for _ in range(3)]
    assert any("Thread 0x" in x or "Current thread" in x for x in dump), dump
    assert rep.poll() is None
    rc, _, err = stop(rep, signal.SIGINT)
    assert rc == 130 and "published 0 messages; interrupted" in err and "playing anyway" not in err, err


def test_a_controller_node_follows_a_replayed_run(ros_env, tmp_path):
    """Issue 4: a controller driven from a replayed /joint_states (and /clock) answers every state with
    the torque of the original run, step for step: the controller is deterministic in its input."""
    from std_msgs.msg import Float64MultiArray

    from blfanbg_ros.cli import main as cli
    from conftest import config
    from ros_probe import Probe, ros_args

    d = str(tmp_path / "offline")
    assert cli.main(["simulate", config("step.yaml"), "--duration", "0.005", "--bag", d]) == 0
    recorded = B.read_bag(d, [T.JOINT_STATES, T.COMMANDS])
    states = recorded[T.JOINT_STATES]
    original = [list(m.data) for _, m in recorded[T.COMMANDS]]
    assert len(original) == 50 and len(states) >= 50
    with Probe() as probe:
        from sensor_msgs.msg import JointState
        commands = probe.collect(Float64MultiArray, T.COMMANDS, qos=1000)
        # use_sim_time: the replayed /clock is this run's clock (false unless set, the ROS convention; without it
        # the controller has no /clock subscription and --wait-for-subscribers would wait for ever)
        ctl = ros_env.python("blfanbg_ros.ros.controller_node", *ros_args(config("step.yaml"), state_timeout=0.0,
                                                                          use_sim_time=True))
        # The controller advertises its commands once it sees a /joint_states publisher: show it one (silent)
        # and wait until our command subscription has matched, so no answer is lost to discovery under load.
        placeholder = probe.node.create_publisher(JointState, T.JOINT_STATES, 10)
        subscription = next(s for s in probe.node.subscriptions if s.topic_name == T.COMMANDS)
        assert probe.spin_until(lambda: subscription.get_publisher_count() > 0, 60, [ctl]), "no command publisher"
        probe.node.destroy_publisher(placeholder)
        # --wait-for-subscribers: replay starts once the controller subscribes to /joint_states and /clock.
        # 20 Hz: the controller keeps only the newest state (depth 1); a slow feed leaves room for a loaded machine.
        rep = ros_env.python("blfanbg_ros.cli.main", "replay", d, "--rate", "0.002", "--topics", T.JOINT_STATES, T.CLOCK,
                             "--wait-for-subscribers", "1", "--delay", "0.5")
        assert probe.spin_until(lambda: len(commands) >= 50, 60, [ctl]), f"{len(commands)} commands"
        assert rep.wait(timeout=30) == 0, rep.stderr.read()
        stop(ctl, signal.SIGINT)
    got = {c.layout.dim[0].label: list(c.data) for c in commands}
    assert [got.get(f"step:{k}") for k in range(50)] == original


@pytest.mark.serial
def test_overwritten_samples_are_counted(ros_env, tmp_path):
    """Issue 12 item 4: a queue overflowed on purpose.  The recorder is stopped (SIGSTOP) while 3000 states are
    published into a writer history of 10, so most of them are overwritten before it can take them; the
    recorder counts what never reached it (sequence gaps, Fast DDS's sample-lost events) in its summary and the
    bag, and received + missing is exactly what was published."""
    out = str(tmp_path / "lossy")
    rec = start_recorder(ros_env, out, [T.JOINT_STATES])
    pub = ros_env.spawn([sys.executable, PUB, "--topics", T.JOINT_STATES, "--count", "3000", "--rate", "1e9",
                         "--depth", "10", "--linger", "4.0", "--go-on-stdin"],  # linger > the 3 s heartbeat
                        stdin=subprocess.PIPE)
    wait_line(pub, "MATCHED", timeout=60)
    freeze(rec.pid)   # stopped before the burst starts (a burst read before the stop landed loses nothing)
    try:
        pub.stdin.write("go\n")
        pub.stdin.flush()
        wait_line(pub, "PUBLISHED", timeout=60)
    finally:
        os.kill(rec.pid, signal.SIGCONT)
    assert pub.wait(timeout=30) == 0, pub.stderr.read()
    rc, _, err = stop(rec, signal.SIGINT)
    assert rc == 0, err
    custom = B.read_metadata_yaml(out)["custom_data"]
    received = json.loads(custom["blfanbg.recorder.received"])[T.JOINT_STATES]
    gaps = json.loads(custom["blfanbg.recorder.sequence_gaps"])[T.JOINT_STATES]
    lost = json.loads(custom["blfanbg.recorder.lost"])[T.JOINT_STATES]
    # both counters move; the sample-lost events also count a lost first sample, which no gap can show
    assert gaps > 0 and lost > 0, (received, gaps, lost)
    assert received + max(gaps, lost) == 3000, (received, gaps, lost)
    assert f"{3000 - received} messages never reached the recorder" in err
    assert f"{received} written / {received} received, {lost} lost (DDS), {gaps} missing (sequence gaps)" in err
    assert counts(B.read_metadata_yaml(out)) == {T.JOINT_STATES: received}
