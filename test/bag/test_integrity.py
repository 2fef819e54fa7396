"""Damaged bags are found, never read as healthy (issue 12, item 3): truncations, smashed bytes, empty and
random files, and a metadata.yaml that disagrees with its data file."""

from __future__ import annotations

import os
import random
import shutil
import struct
import zlib

import pytest
import yaml

from blfanbg_ros import bag as B

from .conftest import mcap_path

SEED = 12  # the number: the offsets below are random but the same on every run


@pytest.fixture
def damaged(offline, tmp_path):
    """A copy of the offline bag and a function that replaces its data file with given bytes."""
    d, _ = offline
    bag = tmp_path / "step"
    shutil.copytree(d, bag)
    path = mcap_path(str(bag))
    with open(path, "rb") as f:
        original = f.read()

    def write(data: bytes) -> str:
        with open(path, "wb") as f:
            f.write(data)
        return str(bag)

    return original, write


def assert_refused(bag: str) -> str:
    with pytest.raises(B.BagError) as info:  # a BagDamagedError; named by its base so old code fails here
        B.bag_info(bag)
    msg = str(info.value)
    assert "\n" not in msg and "blfanbg bag recover" in msg and "_0.mcap" in msg, msg
    return msg


def test_a_healthy_bag_passes_and_its_counts_are_the_metadata(offline):
    d, meta = offline
    (check,) = B.verify_bag(d)
    assert check.chunks >= 3  # the damage tests below need several chunks
    assert check.counts == {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert sum(check.counts.values()) == meta["message_count"] > 0


def test_truncation_at_any_offset_is_refused(damaged):
    original, write = damaged
    n = len(original)
    rng = random.Random(SEED)
    offsets = sorted(rng.sample(range(n), 60)) + [0, 1, 8, 9, n // 2, n - 37, n - 9, n - 8, n - 1]
    for cut in offsets:
        assert_refused(write(original[:cut]))


def test_every_smashed_byte_is_found(damaged):
    """One byte flipped anywhere (head, chunks, indexes, DataEnd, summary, footer, magic) is never 'healthy'."""
    original, write = damaged
    n = len(original)
    rng = random.Random(SEED)
    offsets = sorted(set(rng.sample(range(n), 150)) | set(range(0, 96)) | set(range(n - 160, n)))
    for at in offsets:
        data = bytearray(original)
        data[at] ^= rng.randrange(1, 256)
        assert_refused(write(bytes(data)))


def test_an_empty_and_a_random_file_are_refused(damaged):
    original, write = damaged
    assert "empty (0 bytes)" in assert_refused(write(b""))
    rng = random.Random(SEED)
    assert "not an MCAP file" in assert_refused(write(rng.randbytes(len(original))))
    # random bytes between a valid magic and a valid end magic
    assert_refused(write(original[:8] + rng.randbytes(100_000) + original[-8:]))


def test_a_chunk_crc_is_checked_even_when_the_data_section_crc_is_made_to_match(run, tmp_path):
    """A flipped bit inside an uncompressed chunk still parses as messages; only its CRC can tell."""
    sc, result = run
    d = str(tmp_path / "plain")
    B.write_result_bag(result, sc, d, compression="none")
    path = mcap_path(d)
    with open(path, "rb") as f:
        data = bytearray(f.read())
    (check,) = B.verify_bag(d)
    offset, length = sorted(check.summary.chunks)[1]
    data[offset + length // 2] ^= 0x10  # inside chunk 2's messages
    data_end = check.summary.start - 13
    struct.pack_into("<I", data, data_end + 9, zlib.crc32(data[:data_end]))  # the data-section CRC agrees again
    with open(path, "wb") as f:
        f.write(data)
    assert "chunk 2 CRC mismatch" in assert_refused(d)
    with pytest.raises(B.BagDamagedError):
        B.result_from_bag(d)


def _edit_metadata(bag: str, edit) -> None:
    path = os.path.join(bag, "metadata.yaml")
    with open(path, encoding="utf-8") as f:
        doc = yaml.safe_load(f)
    edit(doc["rosbag2_bagfile_information"])
    with open(path, "w", encoding="utf-8") as f:
        yaml.safe_dump(doc, f, sort_keys=False)


@pytest.mark.parametrize("edit, words", [
    (lambda m: m["topics_with_message_count"][0].__setitem__("message_count", 100352), "message_count 100352"),
    (lambda m: m.__setitem__("message_count", m["message_count"] + 1), "message_count"),
    (lambda m: m["topics_with_message_count"][0]["topic_metadata"].__setitem__("type", "std_msgs/msg/String"),
     "type std_msgs/msg/String"),
    (lambda m: m["topics_with_message_count"][0]["topic_metadata"].__setitem__("name", "/nowhere"),
     "/nowhere is not in the data file"),
    (lambda m: m.__setitem__("relative_file_paths", ["other_0.mcap"]), "lists other_0.mcap"),
])
def test_metadata_yaml_must_agree_with_the_data_file(offline, tmp_path, edit, words):
    d, _ = offline
    bag = tmp_path / "step"
    shutil.copytree(d, bag)
    _edit_metadata(str(bag), edit)
    with pytest.raises(B.BagDamagedError) as info:
        B.bag_info(str(bag))
    assert "metadata.yaml" in str(info.value) and words in str(info.value)
