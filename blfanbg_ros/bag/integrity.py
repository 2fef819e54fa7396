"""Integrity of a bag: every byte of its MCAP files checked before a command trusts them.

:func:`check_file` walks one file with bounds-checked ``struct`` reads (never
the ``mcap`` library, whose errors are raw): the leading and trailing magic,
the footer, the summary CRC, every record of the data section up to DataEnd,
the data-section CRC, every chunk (decompressed, its size and CRC), and the
summary's channels, chunk indexes and statistics against what the data holds.
:func:`check_bag` does that for each file of a bag and compares the message
counts per topic, and the topic types, with ``metadata.yaml``.  Any damage is
one :class:`~blfanbg_ros.bag.errors.BagDamagedError` line naming the file, the
byte offset and the rule, ending in the ``blfanbg bag recover`` hint.

:func:`read_summary` gives the summary of a file whose footer and summary are
intact even when the data section is not, for recovery from the index.
"""

from __future__ import annotations

import mmap
import os
import struct
import zlib
from dataclasses import dataclass, field
from typing import Dict, Iterator, List, Optional, Tuple

from blfanbg_ros.bag.errors import BagDamagedError, BagError
from blfanbg_ros.bag.metadata import read_metadata_yaml

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 0x07, 0x08, 0x0B, 0x0C, 0x0D
OP_DATA_END = 0x0F
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length of the body
_FOOTER_LEN = 9 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc
_DATA_END_LEN = 9 + 4


class RecordOverrun(Exception):
    """A record or field runs past the end of what holds it (turned into a BagDamagedError with the offset)."""


class _Fields:
    """Bounds-checked little-endian reads from ``buf[pos:end]``."""

    def __init__(self, buf, pos: int, end: int) -> None:
        self.buf, self.pos, self.end = buf, pos, end

    def take(self, fmt: str):
        n = struct.calcsize(fmt)
        if self.pos + n > self.end:
            raise RecordOverrun()
        values = struct.unpack_from(fmt, self.buf, self.pos)
        self.pos += n
        return values if len(values) > 1 else values[0]

    def blob(self, len_fmt: str = "<I") -> bytes:
        n = self.take(len_fmt)
        if self.pos + n > self.end:
            raise RecordOverrun()
        out = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return out

    def text(self) -> str:
        try:
            return self.blob().decode("utf-8")
        except UnicodeDecodeError:
            raise RecordOverrun() from None


def decompress(kind: str, data, size: int) -> bytes:
    """A chunk's records: ``data`` decompressed with ``kind`` ("", "zstd" or "lz4") to at most ``size`` bytes."""
    if kind == "":
        return bytes(data)
    if kind == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if kind == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    raise BagError(f"unsupported chunk compression {kind!r}")


@dataclass
class ChunkHead:
    """A Chunk record's fields, and where its compressed records lie in the file."""
    start_time: int
    end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    data_start: int
    data_end: int


def parse_chunk_head(buf, pos: int, end: int) -> ChunkHead:
    """The Chunk record whose body is ``buf[pos:end]`` (raises RecordOverrun if a field overruns)."""
    f = _Fields(buf, pos, end)
    start, stop, usize, crc = f.take("<QQQI")
    comp = f.text()
    n = f.take("<Q")
    if f.pos + n > end:
        raise RecordOverrun()
    return ChunkHead(start, stop, usize, crc, comp, f.pos, f.pos + n)


def open_chunk(buf, head: ChunkHead, verify: bool = True) -> bytes:
    """The chunk's records, decompressed; with ``verify`` its size and CRC are checked (ValueError if not)."""
    try:
        records = decompress(head.compression, buf[head.data_start:head.data_end], head.uncompressed_size)
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - zstd/lz4 raise their own types on corrupt input
        raise ValueError(f"does not decompress ({type(exc).__name__})") from None
    if verify:
        if len(records) != head.uncompressed_size:
            raise ValueError(f"decompresses to {len(records)} bytes, not the {head.uncompressed_size} it declares")
        if head.uncompressed_crc and zlib.crc32(records) != head.uncompressed_crc:
            raise ValueError("CRC mismatch (the chunk's data is corrupt)")
    return records


def iter_records(buf, pos: int, end: int) -> Iterator[Tuple[int, int, int]]:
    """(opcode, body start, body end) of each record in ``buf[pos:end]``; RecordOverrun if one overruns."""
    while pos < end:
        if pos + 9 > end:
            raise RecordOverrun(pos)
        op, length = _RECORD_HEAD.unpack_from(buf, pos)
        body = pos + 9
        if length > end - body:
            raise RecordOverrun(pos)
        yield op, body, body + length
        pos = body + length


def _channel(buf, pos: int, end: int) -> Tuple[int, int, str]:
    f = _Fields(buf, pos, end)
    cid, schema_id = f.take("<HH")
    return cid, schema_id, f.text()


def _schema(buf, pos: int, end: int) -> Tuple[int, str]:
    f = _Fields(buf, pos, end)
    sid = f.take("<H")
    return sid, f.text()


@dataclass
class Summary:
    """What a file's summary section says (channels, schemas, chunk indexes, statistics, metadata index)."""
    schemas: Dict[int, str] = field(default_factory=dict)  # schema id -> type name
    channels: Dict[int, Tuple[int, str]] = field(default_factory=dict)  # channel id -> (schema id, topic)
    chunks: List[Tuple[int, int]] = field(default_factory=list)  # (chunk_start_offset, chunk_length)
    metadata: List[Tuple[int, int, str]] = field(default_factory=list)  # (offset, length, name)
    message_count: Optional[int] = None
    channel_counts: Dict[int, int] = field(default_factory=dict)
    start: int = 0  # the summary's records lie in file bytes [start, end)
    end: int = 0

    def topic_type(self, cid: int) -> Tuple[str, str]:
        schema_id, topic = self.channels[cid]
        return topic, self.schemas.get(schema_id, "")


@dataclass
class FileCheck:
    """A file that passed :func:`check_file`: its size, chunks and messages per topic (with types)."""
    file: str
    size: int
    chunks: int
    counts: Dict[str, int]
    types: Dict[str, str]
    summary: Summary


class _Damage(Exception):
    """(offset, what is wrong) inside check_file; the caller adds the file name and the hint."""

    def __init__(self, offset: Optional[int], what: str) -> None:
        super().__init__(what)
        self.offset, self.what = offset, what


def _footer(buf, size: int) -> Tuple[int, int, int, int]:
    """(footer offset, summary_start, summary_offset_start, summary_crc), checked against the file's size."""
    if size < len(MAGIC) * 2 + _DATA_END_LEN + _FOOTER_LEN or buf[size - len(MAGIC):size] != MAGIC:
        raise _Damage(None, "no MCAP footer: the file is truncated, its end is damaged, or the recording did not "
                            "finish")
    pos = size - len(MAGIC) - _FOOTER_LEN
    op, length = _RECORD_HEAD.unpack_from(buf, pos)
    if op != OP_FOOTER or length != 20:
        raise _Damage(pos, "the footer record is damaged")
    summary_start, summary_offset_start, summary_crc = struct.unpack_from("<QQI", buf, pos + 9)
    if summary_start and not len(MAGIC) + _DATA_END_LEN <= summary_start <= pos:
        raise _Damage(pos, f"the footer's summary_start {summary_start} lies outside the file")
    if summary_offset_start and not (summary_start or 0) <= summary_offset_start <= pos:
        raise _Damage(pos, f"the footer's summary_offset_start {summary_offset_start} lies outside the summary")
    if summary_crc:
        first = summary_start or pos
        crc = zlib.crc32(buf[first:pos + 9 + 16])
        if crc != summary_crc:
            raise _Damage(first, "summary CRC mismatch (the summary or the footer is corrupt)")
    return pos, summary_start, summary_offset_start, summary_crc


def _parse_summary(buf, start: int, end: int) -> Summary:
    s = Summary(start=start, end=end)
    try:
        for op, body, stop in iter_records(buf, start, end):
            if op == OP_SCHEMA:
                sid, name = _schema(buf, body, stop)
                s.schemas[sid] = name
            elif op == OP_CHANNEL:
                cid, schema_id, topic = _channel(buf, body, stop)
                s.channels[cid] = (schema_id, topic)
            elif op == OP_CHUNK_INDEX:
                f = _Fields(buf, body, stop)
                _, _, offset, length = f.take("<QQQQ")
                s.chunks.append((offset, length))
            elif op == OP_METADATA_INDEX:
                f = _Fields(buf, body, stop)
                offset, length = f.take("<QQ")
                s.metadata.append((offset, length, f.text()))
            elif op == OP_STATISTICS:
                f = _Fields(buf, body, stop)
                s.message_count = f.take("<Q")
                f.take("<HIIII")  # schema, channel, attachment, metadata and chunk counts
                f.take("<QQ")  # message start and end time
                n = f.take("<I")
                counts = _Fields(buf, f.pos, f.pos + n)
                if f.pos + n > stop:
                    raise RecordOverrun()
                while counts.pos < counts.end:
                    cid, count = counts.take("<HQ")
                    s.channel_counts[cid] = count
    except RecordOverrun as cut:
        raise _Damage(cut.args[0] if cut.args else start, "a summary record is cut short or malformed") from None
    return s


def read_summary(file_path: str) -> Optional[Summary]:
    """The summary of a file whose footer is intact and summary CRC matches, else None (no exception)."""
    try:
        with open(file_path, "rb") as stream, mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            footer_pos, summary_start, summary_offset_start, _ = _footer(buf, len(buf))
            if not summary_start:
                return None
            return _parse_summary(buf, summary_start, summary_offset_start or footer_pos)
    except (_Damage, OSError, ValueError):
        return None


def _tally(buf, op: int, body: int, stop: int, counts: Dict[int, int], schemas: Dict[int, str],
           channels: Dict[int, Tuple[int, str]]) -> None:
    """Count a Message, note a Schema or Channel (other records are skipped)."""
    if op == OP_MESSAGE:
        if stop - body < 2:
            raise RecordOverrun()
        (cid,) = struct.unpack_from("<H", buf, body)
        counts[cid] = counts.get(cid, 0) + 1
    elif op == OP_SCHEMA:
        sid, name = _schema(buf, body, stop)
        schemas[sid] = name
    elif op == OP_CHANNEL:
        cid, schema_id, topic = _channel(buf, body, stop)
        channels[cid] = (schema_id, topic)


_MESSAGE_HEAD = struct.Struct("<BQH")  # opcode, length, channel id


def _tally_chunk(records: bytes, counts: Dict[int, int], schemas: Dict[int, str],
                 channels: Dict[int, Tuple[int, str]]) -> None:
    """:func:`_tally` over a chunk's records, with messages (nearly all of them) counted inline for speed."""
    pos, end = 0, len(records)
    unpack = _MESSAGE_HEAD.unpack_from
    while pos < end:
        if pos + 11 > end:  # a record too short to be a message: the general path
            for op, body, stop in iter_records(records, pos, end):
                _tally(records, op, body, stop, counts, schemas, channels)
            return
        op, length, cid = unpack(records, pos)
        stop = pos + 9 + length
        if stop > end:
            raise RecordOverrun(pos)
        if op == OP_MESSAGE:
            if length < 22:
                raise RecordOverrun(pos)
            counts[cid] = counts.get(cid, 0) + 1
        else:
            _tally(records, op, pos + 9, stop, counts, schemas, channels)
        pos = stop


def _indexed_counts(records: bytes, index: Dict[int, bytes]) -> Optional[Dict[int, int]]:
    """Messages per channel of a chunk from its MessageIndex records, if they account for every record.

    Vectorised: the indexed offsets, sorted, must chain record to record from byte 0 to the chunk's end,
    each a Message record of its index's channel.  Returns None when they do not (then the chunk is walked).
    """
    import numpy as np
    parts, cids = [], []
    for cid, body in index.items():
        if len(body) % 16:
            return None
        entries = np.frombuffer(body, dtype="<u8").reshape(-1, 2)[:, 1]
        parts.append(entries)
        cids.append(np.full(len(entries), cid, dtype=np.int64))
    if not parts:
        return {} if not records else None
    offsets = np.concatenate(parts)
    owner = np.concatenate(cids)
    order = np.argsort(offsets, kind="stable")
    offsets, owner = offsets[order], owner[order]
    n = len(records)
    if int(offsets[0]) != 0 or int(offsets[-1]) + 9 + 22 > n:  # checked as uint64, before the cast
        return None
    offsets = offsets.astype(np.int64)
    raw = np.frombuffer(records, dtype=np.uint8)
    lengths = raw[offsets[:, None] + np.arange(1, 9)].copy().view("<u8").ravel().astype(np.int64)
    channel = raw[offsets + 9].astype(np.int64) | (raw[offsets + 10].astype(np.int64) << 8)
    ends = offsets + 9 + lengths
    if not (np.all(raw[offsets] == OP_MESSAGE) and np.all(lengths >= 22) and np.all(channel == owner)
            and np.all(ends[:-1] == offsets[1:]) and ends[-1] == n):
        return None
    ids, counts = np.unique(owner, return_counts=True)
    return {int(c): int(k) for c, k in zip(ids, counts)}


def _message_index(buf, body: int, stop: int) -> Tuple[int, bytes]:
    f = _Fields(buf, body, stop)
    cid = f.take("<H")
    return cid, f.blob()


class _DataWalk:
    """What the data section holds: messages per channel, schemas, channels, and chunks (offset -> length)."""

    def __init__(self) -> None:
        self.counts: Dict[int, int] = {}
        self.schemas: Dict[int, str] = {}
        self.channels: Dict[int, Tuple[int, str]] = {}
        self.chunks: Dict[int, int] = {}
        self._open: Optional[Tuple[int, bytes]] = None  # the last chunk (offset, records), until its indexes end
        self._index: Dict[int, bytes] = {}

    def chunk(self, pos: int, length: int, records: bytes) -> None:
        self.settle()
        self.chunks[pos] = length
        self._open = (pos, records)

    def index(self, cid: int, body: bytes) -> None:
        if self._open is not None:
            self._index[cid] = body

    def settle(self) -> None:
        """Count the open chunk's messages: from its indexes when they cover it, else by walking it."""
        if self._open is None:
            return
        pos, records = self._open
        self._open, index = None, self._index
        self._index = {}
        counted = _indexed_counts(records, index) if index else None
        if counted is None:
            try:
                _tally_chunk(records, self.counts, self.schemas, self.channels)
            except RecordOverrun:
                raise _Damage(pos, f"chunk {len(self.chunks)} holds a record that is cut short or "
                                   "malformed") from None
            return
        for cid, k in counted.items():
            self.counts[cid] = self.counts.get(cid, 0) + k


def _walk_data(buf, first: int, end: int) -> Tuple[int, _DataWalk]:
    """Walk the data section ``buf[first:end]``, each chunk decompressed and its CRC checked.

    Returns the offset of the DataEnd record and what the section holds.
    """
    walk = _DataWalk()
    pos = first
    try:
        for op, body, stop in iter_records(buf, first, end):
            pos = body - 9
            if pos == first and op != OP_HEADER:
                raise _Damage(pos, "no Header record after the magic")
            if op == OP_MESSAGE_INDEX:
                walk.index(*_message_index(buf, body, stop))
                continue
            walk.settle()
            if op == OP_DATA_END:
                return pos, walk
            if op != OP_CHUNK:
                _tally(buf, op, body, stop, walk.counts, walk.schemas, walk.channels)
                continue
            try:
                records = open_chunk(buf, parse_chunk_head(buf, body, stop))
            except ValueError as exc:
                raise _Damage(pos, f"chunk {len(walk.chunks) + 1} {exc}") from None
            walk.chunk(pos, stop - pos, records)
    except RecordOverrun as cut:
        at = cut.args[0] if cut.args else pos
        raise _Damage(at, "a record is cut short or runs past the data section") from None
    raise _Damage(end, "the data section has no DataEnd record where the summary begins")


def check_file(file_path: str) -> FileCheck:
    """Check every byte of one MCAP file (see the module doc); raises BagDamagedError naming the first fault."""
    try:
        size = os.path.getsize(file_path)
    except OSError as exc:
        raise BagError(f"cannot read {file_path}: {exc.strerror or exc}") from None
    if size == 0:
        raise BagDamagedError(file_path, None, "the file is empty (0 bytes)")
    try:
        with open(file_path, "rb") as stream, mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            return _check(file_path, buf, size)
    except OSError as exc:
        raise BagError(f"cannot read {file_path}: {exc.strerror or exc}") from None
    except _Damage as d:
        raise BagDamagedError(file_path, d.offset, d.what) from None


def _check(file_path: str, buf, size: int) -> FileCheck:
    if buf[:len(MAGIC)] != MAGIC:
        raise _Damage(0, "not an MCAP file (no MCAP magic at the start)")
    footer_pos, summary_start, summary_offset_start, _ = _footer(buf, size)
    data_stop = summary_start or footer_pos
    data_end_pos, walk = _walk_data(buf, len(MAGIC), data_stop)
    counts, data_channels, chunk_offsets = walk.counts, walk.channels, walk.chunks
    if data_end_pos + _DATA_END_LEN != data_stop:
        raise _Damage(data_end_pos, "the DataEnd record does not end where the summary begins")
    (data_crc,) = struct.unpack_from("<I", buf, data_end_pos + 9)
    if data_crc and zlib.crc32(buf[:data_end_pos]) != data_crc:
        raise _Damage(len(MAGIC), "data section CRC mismatch (schemas, channels, metadata or indexes are corrupt)")
    summary = _parse_summary(buf, summary_start, summary_offset_start or footer_pos) if summary_start else Summary()
    if not summary_start:
        summary.schemas, summary.channels = walk.schemas, walk.channels
    for cid, (schema_id, topic) in summary.channels.items():
        if data_channels.get(cid, (schema_id, topic))[1] != topic:
            raise _Damage(summary_start, f"channel {cid} is {topic} in the summary but "
                                         f"{data_channels[cid][1]} in the data section")
    for offset, length in summary.chunks:
        if chunk_offsets.get(offset) != length:
            raise _Damage(summary_start, f"a chunk index points at byte {offset}, where no chunk of "
                                         f"{length} bytes starts")
    if summary.chunks and len(summary.chunks) != len(chunk_offsets):
        raise _Damage(summary_start, f"the summary indexes {len(summary.chunks)} chunks, the data section "
                                     f"holds {len(chunk_offsets)}")
    unknown = sorted(set(counts) - set(summary.channels))
    if unknown:
        raise _Damage(None, f"messages on channel {unknown[0]}, which no Channel record defines")
    if summary.message_count is not None:
        total = sum(counts.values())
        if total != summary.message_count:
            raise _Damage(summary_start, f"the statistics count {summary.message_count} messages, the chunks "
                                         f"hold {total}")
        for cid in summary.channels:
            if summary.channel_counts.get(cid, 0) != counts.get(cid, 0):
                topic = summary.channels[cid][1]
                raise _Damage(summary_start, f"the statistics count {summary.channel_counts.get(cid, 0)} messages "
                                             f"on {topic}, the chunks hold {counts.get(cid, 0)}")
    by_topic: Dict[str, int] = {}
    types: Dict[str, str] = {}
    for cid in summary.channels:
        topic, msgtype = summary.topic_type(cid)
        by_topic[topic] = by_topic.get(topic, 0) + counts.get(cid, 0)
        types[topic] = msgtype
    return FileCheck(file_path, size, len(chunk_offsets), by_topic, types, summary)


def check_bag(path: str, files: List[str]) -> List[FileCheck]:
    """:func:`check_file` on each file, then the counts and types per topic against ``metadata.yaml``."""
    checks = [check_file(f) for f in files]
    meta_path = os.path.join(path, "metadata.yaml")
    if not (os.path.isdir(path) and os.path.isfile(meta_path)):
        return checks
    meta = read_metadata_yaml(path)
    listed = [str(f) for f in meta.get("relative_file_paths") or []]
    present = {os.path.basename(f) for f in files}
    for name in listed:
        if name not in present:
            raise BagDamagedError(meta_path, None, f"relative_file_paths lists {name}, which is not in {path}")
    counts: Dict[str, int] = {}
    types: Dict[str, str] = {}
    for c in checks:
        for topic, n in c.counts.items():
            counts[topic] = counts.get(topic, 0) + n
        types.update(c.types)
    try:
        entries = [(t["topic_metadata"]["name"], t["topic_metadata"]["type"], int(t["message_count"]))
                   for t in meta.get("topics_with_message_count") or []]
        total = int(meta.get("message_count", 0))
    except (KeyError, TypeError, ValueError):
        raise BagDamagedError(meta_path, None, "topics_with_message_count is malformed") from None
    for name, msgtype, n in entries:
        if name not in counts:
            raise BagDamagedError(meta_path, None, f"topic {name} is not in the data file")
        if n != counts[name]:
            raise BagDamagedError(meta_path, None, f"topic {name}: message_count {n}, the data file holds "
                                                   f"{counts[name]}")
        if types.get(name) and msgtype != types[name]:
            raise BagDamagedError(meta_path, None, f"topic {name}: type {msgtype}, the data file's schema is "
                                                   f"{types[name]}")
    if total != sum(counts.values()):
        raise BagDamagedError(meta_path, None, f"message_count {total}, the data file holds {sum(counts.values())}")
    return checks
