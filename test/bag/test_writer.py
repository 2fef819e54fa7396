"""BagWriter: MCAP records, summary and CRCs, errors on open, a full disk, QoS learned by discovery."""

from __future__ import annotations

import pytest
import yaml

from blfanbg_ros import bag as B
from blfanbg_ros.core import topics as T

from .conftest import mcap_path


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
        assert names == [B.CUSTOM_DATA_NAME, B.MANIFEST_NAME, "rosbag2"]
        custom = [m for m in reader.iter_metadata() if m.name == B.CUSTOM_DATA_NAME][0]
        assert dict(custom.metadata) == meta["custom_data"]
        rosbag2 = [m for m in reader.iter_metadata() if m.name == "rosbag2"][0]
        assert yaml.safe_load(rosbag2.metadata["serialized_metadata"]) == meta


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
