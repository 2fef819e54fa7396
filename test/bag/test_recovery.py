"""Crash recovery of a truncated bag, and ``blfanbg bag info`` / ``bag recover``."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from blfanbg_ros import bag as B

from .conftest import mcap_path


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


def test_a_second_recover_keeps_the_first_ones_damaged_original(offline, tmp_path, capsys):
    """Recovering twice replaced <file>.orig, the damaged original, with the first recovery's output."""
    import hashlib
    from blfanbg_ros.cli import main as cli
    d, _ = offline
    bad = tmp_path / "step"
    shutil.copytree(d, bad)
    path = bad / "step_0.mcap"
    with open(path, "r+b") as f:
        f.truncate(os.path.getsize(path) * 2 // 3)
    damaged = hashlib.sha256(path.read_bytes()).hexdigest()
    assert cli.main(["bag", "recover", str(bad)]) == 0
    first = hashlib.sha256(path.read_bytes()).hexdigest()
    assert cli.main(["bag", "recover", str(bad)]) == 0
    out = capsys.readouterr().out
    assert hashlib.sha256((bad / "step_0.mcap.orig").read_bytes()).hexdigest() == damaged
    assert hashlib.sha256((bad / "step_0.mcap.orig.1").read_bytes()).hexdigest() == first
    assert "step_0.mcap.orig.1" in out  # the line names the backup this recover made
    assert B.bag_info(str(bad))["message_count"] > 0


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


def _chunk_messages(path):
    """Messages per chunk, in file order, read with the mcap library from an intact file."""
    from mcap.stream_reader import StreamReader, breakup_chunk
    with open(path, "rb") as f:
        return [sum(1 for r in breakup_chunk(rec) if type(r).__name__ == "Message")
                for rec in StreamReader(f, emit_chunks=True).records if type(rec).__name__ == "Chunk"]


def test_recover_reads_through_the_index_when_the_head_is_damaged(run, offline, tmp_path):
    """64 bytes after the magic smashed: the summary still reaches every chunk and the manifest."""
    sc, result = run
    d, meta = offline
    bad = tmp_path / "step"
    shutil.copytree(d, bad)
    path = mcap_path(str(bad))
    with open(path, "r+b") as f:
        f.seek(8)
        f.write(b"\xa5" * 64)
    with pytest.raises(B.BagDamagedError):
        B.bag_info(str(bad))
    rep = B.recover(str(bad))
    assert rep.had_summary and rep.messages == meta["message_count"] and "index" in rep.note, rep
    B.verify_bag(str(bad))  # healthy now
    assert B.read_manifest(str(bad))["controller"] == "blf_anbg"
    r2 = B.result_from_bag(str(bad))
    np.testing.assert_array_equal(r2.q, result.q)
    np.testing.assert_array_equal(r2.tau, result.tau)


def test_recover_through_the_index_skips_only_the_damaged_chunk(offline, tmp_path):
    d, meta = offline
    per_chunk = _chunk_messages(mcap_path(d))
    assert len(per_chunk) >= 3
    bad = tmp_path / "step"
    shutil.copytree(d, bad)
    (check,) = B.verify_bag(str(bad))
    offset, length = sorted(check.summary.chunks)[1]
    path = mcap_path(str(bad))
    with open(path, "r+b") as f:
        f.seek(offset + length // 2)
        f.write(b"\x00" * 16)
    rep = B.recover(str(bad))
    assert rep.messages == meta["message_count"] - per_chunk[1], rep
    assert rep.chunks == len(per_chunk) - 1 and "chunk 2" in rep.note
    B.verify_bag(str(bad))
    assert B.read_metadata_yaml(str(bad))["message_count"] == rep.messages


def _truncate_without_metadata(src, dst):
    """A copy of bag ``src`` as a killed writer leaves it: no metadata.yaml, the file cut inside its last chunk."""
    from mcap.reader import make_reader
    shutil.copytree(src, dst)
    os.unlink(os.path.join(dst, "metadata.yaml"))
    path = mcap_path(str(dst))
    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 2
    with open(path, "r+b") as f:
        f.truncate(chunks[-1].chunk_start_offset + chunks[-1].chunk_length // 2)


def test_recover_restores_custom_data_so_a_decimated_bag_reports(run, tmp_path):
    """custom_data lives in the file too (CUSTOM_DATA_NAME), so a bag that lost metadata.yaml gets back what the
    gap check and the report read from it; before, recover rebuilt only the manifest's identity, and the gap
    check then took every other step of a decimated bag for a gap."""
    from blfanbg_ros.bag.completeness import recording_gaps
    sc, result = run
    whole = tmp_path / "dec"
    meta = B.write_result_bag(result, sc, str(whole), every=2)
    bad = tmp_path / "killed" / "dec"
    _truncate_without_metadata(whole, bad)
    B.recover(str(bad))
    custom = B.read_metadata_yaml(str(bad))["custom_data"]
    assert custom == {**meta["custom_data"], "blfanbg.recovered": "true", "blfanbg.recovered_cut": "true"}
    assert custom["blfanbg.decimation"] == "2"
    assert recording_gaps(str(bad)) == []
    r2 = B.result_from_bag(str(bad))
    assert r2.dt == 2 * result.dt
    assert 0 < len(r2.t) < len(result.t[::2])
    np.testing.assert_array_equal(r2.q, result.q[::2][:len(r2.t)])


def test_recover_takes_the_newest_custom_data_record(tmp_path):
    """A recorder's custom_data (log_time, timing mode at open; the manifest's identity later) survives a kill,
    the later record winning; without metadata.yaml the gap check would read the bag as an offline one."""
    from blfanbg_ros.core import topics as T
    d = tmp_path / "rec"
    w = B.BagWriter(str(d), chunk_size=4096, custom_data={"blfanbg.log_time": "receive",
                                                           "blfanbg.timing.mode": "lockstep"})
    ch = w.add_topic(T.CLOCK, "rosgraph_msgs/msg/Clock")
    for k in range(2000):
        w.write(ch, B.encode_clock(k * 100_000), k * 100_000)
        if k == 500:
            w.update_custom_data({"blfanbg.controller": "blf_anbg", "blfanbg.timing.mode": "realtime"})
    w.flush()  # no close: the process dies here
    assert not os.path.exists(d / "metadata.yaml")
    B.recover(str(d))
    assert B.read_metadata_yaml(str(d))["custom_data"] == {
        "blfanbg.log_time": "receive", "blfanbg.timing.mode": "realtime", "blfanbg.controller": "blf_anbg",
        "blfanbg.recovered": "true", "blfanbg.recovered_cut": "true"}


def test_recover_of_a_whole_file_takes_custom_data_from_its_rosbag2_record(offline, tmp_path):
    """A closed file whose metadata.yaml alone is lost: the rosbag2 record (written at close) has it all."""
    d, meta = offline
    bag = tmp_path / "lost_yaml" / os.path.basename(d)
    shutil.copytree(d, bag)
    os.unlink(bag / "metadata.yaml")
    B.recover(str(bag))
    assert B.read_metadata_yaml(str(bag))["custom_data"] == {**meta["custom_data"], "blfanbg.recovered": "true"}


def test_recover_of_a_file_without_a_custom_data_record_takes_the_manifests_identity(offline, tmp_path):
    """A bag written before the custom-data record existed (here: a writer given none) still gets the run's
    identity back from its manifest."""
    from blfanbg_ros.core import topics as T
    d, meta = offline
    old = tmp_path / "old"
    w = B.BagWriter(str(old), manifest=B.read_manifest(d))
    ch = w.add_topic(T.CLOCK, "rosgraph_msgs/msg/Clock")
    for k in range(100):
        w.write(ch, B.encode_clock(k * 100_000), k * 100_000)
    w.flush()
    B.recover(str(old))
    custom = B.read_metadata_yaml(str(old))["custom_data"]
    assert custom == {"blfanbg.version": B.read_manifest(d)["version"], "blfanbg.controller": "blf_anbg",
                      "blfanbg.scenario": "step", "blfanbg.params_sha256": meta["custom_data"]["blfanbg.params_sha256"],
                      "blfanbg.recovered": "true", "blfanbg.recovered_cut": "true"}


def test_recover_merges_custom_data_with_metadata_yaml_on_top(tmp_path):
    """The old metadata.yaml outranks the file's records, key by key; keys only a record has are kept."""
    from blfanbg_ros.core import topics as T
    d = tmp_path / "rec"
    w = B.BagWriter(str(d), chunk_size=4096, custom_data={"blfanbg.log_time": "receive", "blfanbg.namespace": "/"})
    ch = w.add_topic(T.CLOCK, "rosgraph_msgs/msg/Clock")
    for k in range(500):
        w.write(ch, B.encode_clock(k * 100_000), k * 100_000)
    w.close()
    meta = B.read_metadata_yaml(str(d))
    meta["custom_data"] = {"blfanbg.namespace": "/arm1", "blfanbg.note": "from the yaml"}
    B.write_metadata_yaml(str(d), meta)
    B.recover(str(d))
    assert B.read_metadata_yaml(str(d))["custom_data"] == {
        "blfanbg.log_time": "receive", "blfanbg.namespace": "/arm1", "blfanbg.note": "from the yaml",
        "blfanbg.recovered": "true"}
