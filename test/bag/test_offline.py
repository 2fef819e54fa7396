"""The bag of an offline run (write_result_bag): layout, metadata.yaml, manifest, other readers, decimation."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import yaml

from blfanbg_ros import __version__
from blfanbg_ros import bag as B
from blfanbg_ros.core import topics as T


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


def test_decimation_keeps_every_nth_step(run, tmp_path):
    sc, result = run
    meta = B.write_result_bag(result, sc, str(tmp_path / "dec"), every=10, compression="lz4")
    assert meta["message_count"] == len(range(0, len(result.t), 10)) * len(T.RECORDED)
    r2 = B.result_from_bag(str(tmp_path / "dec"))
    np.testing.assert_array_equal(r2.q, result.q[::10])
    assert r2.dt == 10 * result.dt  # the series' spacing, which the metrics' windows and the duration count in
    assert r2.duration == result.duration
    # the .mcap file itself (no metadata.yaml beside it to read): the decimation from the file's own records
    mcap = os.path.join(str(tmp_path / "dec"), "dec_0.mcap")
    assert B.result_from_bag(mcap).dt == 10 * result.dt
    # no manifest: dt from the stamps, which is the spacing already (not decimated twice)
    B.write_result_bag(result, None, str(tmp_path / "bare"), every=10)
    assert B.result_from_bag(str(tmp_path / "bare")).dt == pytest.approx(10 * result.dt)
