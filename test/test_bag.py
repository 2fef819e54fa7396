"""Offline bags (blfanbg_ros.bag, no ROS graph): format, readers, report, crash recovery, errors."""

from __future__ import annotations

import json
import os
import shutil
import struct

import numpy as np
import pytest
import yaml

from blfanbg_ros import __version__
from blfanbg_ros import bag as B
from blfanbg_ros.core import topics as T
from blfanbg_ros.core.metrics import run_metrics
from blfanbg_ros.core.simulation import load_scenario, simulate

from conftest import config

DURATION = 0.3  # s: 3000 steps at dt = 1e-4, 33000 messages


@pytest.fixture(scope="module")
def run():
    sc = load_scenario(config("step.yaml"))
    return sc, simulate(sc, duration=DURATION)


@pytest.fixture(scope="module")
def offline(run, tmp_path_factory):
    sc, result = run
    d = str(tmp_path_factory.mktemp("bags") / "step")
    meta = B.write_result_bag(result, sc, d)
    return d, meta


def mcap_path(d):
    return os.path.join(d, os.path.basename(d) + "_0.mcap")


def test_layout_and_metadata_yaml(run, offline):
    sc, result = run
    d, meta = offline
    assert sorted(os.listdir(d)) == ["metadata.yaml", "step_0.mcap"]
    with open(os.path.join(d, "metadata.yaml")) as f:
        info = yaml.safe_load(f)["rosbag2_bagfile_information"]
    assert info == meta
    steps = len(result.t)
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["step_0.mcap"]
    assert info["ros_distro"] == "jazzy"
    assert info["compression_format"] == "" and info["compression_mode"] == ""  # MCAP chunk compression only
    assert info["message_count"] == steps * len(T.RECORDED)
    assert info["starting_time"] == {"nanoseconds_since_epoch": 0}
    assert info["duration"] == {"nanoseconds": int(round(result.t[-1] * 1e9))}
    assert info["files"] == [{"path": "step_0.mcap", "starting_time": {"nanoseconds_since_epoch": 0},
                              "duration": info["duration"], "message_count": info["message_count"]}]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert list(topics) == list(T.RECORDED)
    for name, t in topics.items():
        md = t["topic_metadata"]
        assert t["message_count"] == steps
        assert md["type"] == T.TYPES[name]
        assert md["serialization_format"] == "cdr"
        assert md["type_description_hash"].startswith("RIHS01_") and len(md["type_description_hash"]) == 71
        (q,) = md["offered_qos_profiles"]
        assert q["reliability"] == "reliable" and q["durability"] == "volatile" and q["history"] == "keep_last"
        assert q["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert info["custom_data"]["blfanbg.params_sha256"] == B.params_hash(sc.sim, sc.controller)


def test_mcap_records_summary_and_crcs(offline):
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader
    d, meta = offline
    with open(mcap_path(d), "rb") as f:
        n = sum(1 for r in StreamReader(f, validate_crcs=True).records if type(r).__name__ == "Message")
    assert n == meta["message_count"]
    with open(mcap_path(d), "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == "ros2" and "blfanbg_ros" in header.library
        st = summary.statistics
        assert st.message_count == meta["message_count"] and st.chunk_count == len(summary.chunk_indexes) > 1
        assert st.channel_count == len(T.RECORDED) and st.schema_count == 3
        assert all(ci.compression == "zstd" and ci.message_index_length > 0 for ci in summary.chunk_indexes)
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["reliability"] == "reliable"
        seq = [m.sequence for _, c, m in reader.iter_messages(topics=[T.JOINT_STATES])]
        assert seq == list(range(len(seq)))
        names = [m.name for m in reader.iter_metadata()]
        assert names == [B.MANIFEST_NAME, "rosbag2"]
        rosbag2 = [m for m in reader.iter_metadata() if m.name == "rosbag2"][0]
        assert yaml.safe_load(rosbag2.metadata["serialized_metadata"]) == meta


def test_schemas_hold_the_concatenated_definitions(offline):
    from mcap.reader import make_reader
    d, _ = offline
    with open(mcap_path(d), "rb") as f:
        schemas = {s.name: s for s in make_reader(f).get_summary().schemas.values()}
    assert set(schemas) == {"sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock", "std_msgs/msg/Float64MultiArray"}
    js = schemas["sensor_msgs/msg/JointState"]
    assert js.encoding == "ros2msg"
    text = js.data.decode()
    sep = "\n" + "=" * 80 + "\n"
    parts = text.split(sep)
    assert parts[0] == B._msg_text("sensor_msgs/msg/JointState")
    assert [p.split("\n", 1)[0] for p in parts[1:]] == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert parts[1].split("\n", 1)[1] == B._msg_text("std_msgs/msg/Header")
    f64 = schemas["std_msgs/msg/Float64MultiArray"].data.decode()
    assert [p.split("\n", 1)[0] for p in f64.split(sep)[1:]] == ["MSG: std_msgs/MultiArrayLayout",
                                                                  "MSG: std_msgs/MultiArrayDimension"]


def test_manifest(run, offline):
    sc, result = run
    d, _ = offline
    man = B.read_manifest(d)
    assert man["version"] == __version__ and man["controller"] == result.controller == "blf_anbg"
    assert man["scenario"] == "step"
    sim, ctrl = json.loads(man["params.blfanbg_sim"]), json.loads(man["params.blfanbg_controller"])
    assert sim == json.loads(json.dumps(sc.sim)) and ctrl == json.loads(json.dumps(sc.controller))
    assert man["params_sha256"] == B.params_hash(sim, ctrl)


def test_rosbags_reads_and_deserializes_with_the_bags_own_definitions(offline):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    d, meta = offline
    store = get_typestore(Stores.EMPTY)
    with Reader(d) as reader:
        assert reader.message_count == meta["message_count"]
        for c in reader.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        n = 0
        last = {}
        for conn, t, raw in reader.messages():
            last[conn.topic] = (t, store.deserialize_cdr(raw, conn.msgtype))
            n += 1
    assert n == meta["message_count"]
    t, js = last[T.JOINT_STATES]
    assert list(js.name) == ["joint1", "joint2"] and js.header.stamp.sec * 10**9 + js.header.stamp.nanosec == t
    assert last[T.BOUNDS_LOWER][1].effort.size == 0   # trailing empty array: read cleanly


def test_rclpy_and_mcap_ros2_decode_the_same_values(run, offline):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    sc, result = run
    d, _ = offline
    k = 1234
    raw = [x for x in B.iter_raw(d, [T.JOINT_STATES, T.COMMANDS, T.TORQUE])]
    by_topic = {}
    for topic, typ, lt, pt, data in raw:
        by_topic.setdefault(topic, []).append((lt, data))
    lt, data = by_topic[T.JOINT_STATES][k]
    m = deserialize_message(data, JointState)
    assert lt == int(round(result.t[k] * 1e9))
    assert list(m.position) == list(result.q[k]) and list(m.velocity) == list(result.dq[k])
    assert list(m.effort) == list(result.tau_sat[k])
    cmd = deserialize_message(by_topic[T.COMMANDS][k][1], Float64MultiArray)
    assert list(cmd.data) == list(result.tau_sat[k])
    tq = deserialize_message(by_topic[T.TORQUE][k][1], JointState)
    assert list(tq.position) == list(result.tau[k]) and len(tq.velocity) == 0
    decoded = B.read_bag(d, [T.TORQUE, T.CLOCK])
    assert len(decoded[T.TORQUE]) == len(result.t)
    assert list(decoded[T.TORQUE][k][1].effort) == list(result.tau_sat[k])
    c = decoded[T.CLOCK][k][1].clock
    assert c.sec * 10**9 + c.nanosec == decoded[T.CLOCK][k][0] == lt


def test_result_from_bag_and_report_equal_the_simulation(run, offline, tmp_path):
    from blfanbg_ros.cli import main as cli
    sc, result = run
    d, _ = offline
    r2 = B.result_from_bag(d)
    for name in ("t", "q", "dq", "q_d", "dq_d", "y_min", "y_max", "tau", "tau_sat", "dk1", "dk2", "zeta", "f_hat",
                 "tau_min", "tau_max"):
        np.testing.assert_array_equal(getattr(r2, name), getattr(result, name), err_msg=name)
    np.testing.assert_allclose(r2.f_true, result.f_true, rtol=0, atol=1e-9)
    assert (r2.scenario, r2.controller, r2.joints, r2.dt) == (result.scenario, result.controller, result.joints,
                                                               result.dt)
    c = sc.controller
    expected = run_metrics(result, c["metrics.steady_start"], c["metrics.jitter_window"]).as_dict()
    out = tmp_path / "report"
    assert cli.main(["report", d, "--out", str(out)]) == 0
    got = json.loads((out / "metrics.json").read_text())
    assert got == json.loads(json.dumps(expected))


def test_decimation_keeps_every_nth_step(run, tmp_path):
    sc, result = run
    meta = B.write_result_bag(result, sc, str(tmp_path / "dec"), every=10, compression="lz4")
    assert meta["message_count"] == len(range(0, len(result.t), 10)) * len(T.RECORDED)
    r2 = B.result_from_bag(str(tmp_path / "dec"))
    np.testing.assert_array_equal(r2.q, result.q[::10])
    assert r2.dt == result.dt


def test_rclpy_serialized_bytes_carry_padding_rosbags_rejects_and_trimming_fixes_it():
    """The known problem: serialize_message's length is Fast CDR's estimate, not the CDR end."""
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.serde import SerdeError
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import JointState
    m = JointState()
    m.name = ["joint1", "joint2"]
    m.position = [1.0, 2.0]            # velocity and effort empty, as on the bounds topics
    raw = serialize_message(m)
    exact = B.encode_joint_state(0, m.name, m.position)
    end = B.cdr_end(raw, "sensor_msgs/msg/JointState")
    assert end == len(exact) < len(raw)  # 8 trailing bytes beyond the last sequence length
    store = get_typestore(Stores.ROS2_JAZZY)
    with pytest.raises(SerdeError, match="size mismatch"):
        store.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
    trimmed = B.CdrTrimmer("sensor_msgs/msg/JointState")(raw)
    assert len(trimmed) == end
    assert list(store.deserialize_cdr(trimmed, "sensor_msgs/msg/JointState").position) == [1.0, 2.0]
    assert deserialize_message(trimmed, JointState) == m
    # our encoder: zero padding, and the same message rclpy decodes
    assert deserialize_message(exact, JointState) == m
    assert store.deserialize_cdr(exact, "sensor_msgs/msg/JointState").effort.size == 0


def test_trimmer_only_cuts_what_is_beyond_the_end():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    tr = B.CdrTrimmer("sensor_msgs/msg/JointState")
    for pos, vel, eff in [([1.0], [2.0], [3.0]), ([], [], [4.0]), ([], [], []), ([1.0, 2.0], [], [])]:
        m = JointState(name=["a"], position=pos, velocity=vel, effort=eff)
        raw = serialize_message(m)
        for _ in range(2):   # second time from the cache
            out = tr(raw)
            assert out == raw[:len(B.encode_joint_state(0, ["a"], pos, vel, eff))]
    f = serialize_message(Float64MultiArray(data=[1.0, 2.0]))   # already exact (padding bytes are arbitrary)
    assert len(B.CdrTrimmer("std_msgs/msg/Float64MultiArray")(f)) == len(B.encode_float64_multi_array([1.0, 2.0]))
    assert B.CdrTrimmer("diagnostic_msgs/msg/DiagnosticArray")(b"\x00\x01\x00\x00xyz") == b"\x00\x01\x00\x00xyz"


def test_unwritable_or_occupied_directory_gives_a_clear_error(tmp_path, offline):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(B.BagError, match="cannot create bag directory .*file/bag"):
        B.BagWriter(str(blocker / "bag"))
    d, _ = offline
    with pytest.raises(B.BagError, match="already holds a bag"):
        B.BagWriter(d)


def test_a_full_disk_marks_the_writer_failed_once_and_never_raises(tmp_path):
    errors = []
    w = B.BagWriter(str(tmp_path / "full"), chunk_size=4096, on_error=errors.append)
    ch = w.add_topic(T.JOINT_STATES, T.TYPES[T.JOINT_STATES])
    w._f.close()
    w._f = open("/dev/full", "wb", buffering=0)   # the kernel answers every write with ENOSPC
    data = B.encode_joint_state(0, ["joint1"], [1.0])
    results = [w.write(ch, data, k) for k in range(2000)]
    w.close()
    assert w.failed and len(errors) == 1 and "disk full" in errors[0]
    assert results[0] is True and results[-1] is False and w.dropped > 0


def test_recover_a_truncated_bag(run, offline, tmp_path):
    """A file cut mid-way (no summary, no footer) is rebuilt: every complete chunk survives."""
    from mcap.reader import make_reader
    d, meta = offline
    bad = tmp_path / "step"
    shutil.copytree(d, bad)
    os.unlink(bad / "metadata.yaml")
    path = bad / "step_0.mcap"
    with open(mcap_path(d), "rb") as f:
        summary = make_reader(f).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    cut = chunks[-2].chunk_start_offset + chunks[-2].chunk_length // 2  # inside the second-to-last chunk
    with open(path, "r+b") as f:
        f.truncate(cut)
    with pytest.raises(B.BagError):
        B.bag_info(str(bad))
    # messages in the chunks before the torn one
    from mcap.stream_reader import StreamReader, breakup_chunk
    per_chunk = []
    with open(mcap_path(d), "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if type(rec).__name__ == "Chunk":
                per_chunk.append(sum(1 for r in breakup_chunk(rec) if type(r).__name__ == "Message"))
    rep = B.recover(str(bad))
    assert rep.chunks == len(chunks) - 2 and not rep.had_summary and rep.lost_bytes > 0
    assert rep.messages == sum(per_chunk[:-2])
    info = B.read_metadata_yaml(str(bad))
    with open(path, "rb") as f:
        s2 = make_reader(f).get_summary()
    assert s2.statistics.message_count == info["message_count"] == rep.messages
    assert info["custom_data"]["blfanbg.recovered"] == "true"
    assert B.read_manifest(str(bad))["controller"] == "blf_anbg"
    assert os.path.exists(str(path) + ".orig")
    r = B.result_from_bag(str(bad))
    assert len(r.t) > 0 and r.t[0] == 0.0


def test_cli_bag_info_and_recover(offline, tmp_path, capsys):
    from blfanbg_ros.cli import main as cli
    d, meta = offline
    assert cli.main(["bag", "info", d]) == 0
    out = capsys.readouterr().out
    assert f"Messages:          {meta['message_count']}" in out
    assert "Topic: /joint_states" in out and "sensor_msgs/msg/JointState" in out
    copy = tmp_path / "copy"
    shutil.copytree(d, copy)
    assert cli.main(["bag", "recover", str(copy), "--no-backup"]) == 0
    assert B.read_metadata_yaml(str(copy))["message_count"] == meta["message_count"]
    assert cli.main(["bag", "info", str(tmp_path / "nothing")]) == 2


def _channel_records(path):
    """Every Channel record in the file (data section and summary), in file order."""
    from mcap.stream_reader import StreamReader
    with open(path, "rb") as f:
        return [r for r in StreamReader(f, validate_crcs=True).records if type(r).__name__ == "Channel"]


def test_discovered_qos_goes_into_the_one_channel_record_and_survives_recover(tmp_path):
    """MCAP: every record of one channel id is identical. A recorder's topic is announced at its first
    message, so QoS learned by discovery before it lands in the record, metadata.yaml and a recovery."""
    best_effort = B.qos_profile(reliability="best_effort", durability="transient_local", depth=5)
    d = str(tmp_path / "q")
    w = B.BagWriter(d)
    late = w.add_topic(T.JOINT_STATES, T.TYPES[T.JOINT_STATES], announce=False)
    silent = w.add_topic(T.CLOCK, T.TYPES[T.CLOCK], announce=False)   # never gets a message
    assert w.set_offered_qos(T.JOINT_STATES, [best_effort])
    for i in range(5):
        t = 1_000_000_000 + i * 1_000_000
        w.write(late, B.encode_joint_state(t, ["joint1"], [float(i)]), t)
    assert not w.set_offered_qos(T.JOINT_STATES, [B.qos_profile()])  # too late: the record is final
    w.close()
    path = mcap_path(d)
    records = _channel_records(path)
    by_id = {}
    for r in records:
        by_id.setdefault(r.id, []).append(r)
    assert set(by_id) == {late, silent}
    for same in by_id.values():
        assert len(same) == 2 and same[0] == same[1]  # data section + summary, identical
    (q,) = yaml.safe_load(by_id[late][0].metadata["offered_qos_profiles"])
    assert (q["reliability"], q["durability"], q["depth"]) == ("best_effort", "transient_local", 5)
    meta = B.read_metadata_yaml(d)
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
           for t in meta["topics_with_message_count"]}
    assert qos[T.JOINT_STATES]["reliability"] == "best_effort" and qos[T.CLOCK]["reliability"] == "reliable"
    B.recover(d)
    again = B.read_metadata_yaml(d)
    assert again["topics_with_message_count"] == meta["topics_with_message_count"]
