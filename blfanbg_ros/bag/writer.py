"""Writing a bag: :class:`BagWriter` (MCAP, chunked and indexed) and :class:`ThreadedBagWriter`.

:class:`BagWriter` never raises into its caller once open: a failing write
(a full disk) marks the writer failed, reports once through ``on_error``
and drops what follows.  Schema and channel records go to the file at once
and each chunk is flushed as soon as it closes, so a killed process leaves
a file that :func:`blfanbg_ros.bag.recovery.recover` can rebuild.
"""

from __future__ import annotations

import errno
import os
import struct
import sys
import threading
import time
import zlib
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
import yaml

from blfanbg_ros import __version__
from blfanbg_ros.bag.cdr import CdrTrimmer
from blfanbg_ros.bag.errors import BagError
from blfanbg_ros.bag.manifest import CUSTOM_DATA_NAME, MANIFEST_NAME
from blfanbg_ros.bag.metadata import bag_metadata, write_metadata_yaml
from blfanbg_ros.bag.outputs import bag_files
from blfanbg_ros.bag.msgdefs import message_definition, type_description_hash
from blfanbg_ros.bag.qos import _dump_qos_string, default_offered_qos

MCAP_MAGIC = b"\x89MCAP0\r\n"
LIBRARY = f"blfanbg_ros/{__version__} bag.py (rosbag2_storage_mcap layout, jazzy)"
DEFAULT_CHUNK_SIZE = 1024 * 1024        # bytes of uncompressed records per chunk
COMPRESSIONS = ("zstd", "lz4", "none")

_MSG_HDR = struct.Struct("<BQHIQQ")      # opcode, record length, channel, sequence, log_time, publish_time


@dataclass
class _Channel:
    id: int
    topic: str
    msgtype: str
    schema_id: int
    qos: List[Dict]
    type_hash: str
    count: int = 0
    seq: int = 0
    index: List[int] = field(default_factory=list)   # flat (log_time, offset) pairs of the open chunk
    trim: Optional[Callable] = None
    announced: bool = False  # its Channel record is in the file; the record (and so the QoS) is final


def _compressor(kind: str) -> Callable[[bytes], bytes]:
    if kind == "zstd":
        import zstandard
        c = zstandard.ZstdCompressor(level=3)
        return c.compress
    if kind == "lz4":
        import lz4.frame
        return lz4.frame.compress
    if kind in ("none", ""):
        return lambda b: b
    raise BagError(f"compression: {kind!r} is not one of {', '.join(COMPRESSIONS)}")


def _rb():
    from mcap.data_stream import RecordBuilder
    return RecordBuilder()


class BagWriter:
    """Write a rosbag2 (MCAP, Jazzy) bag directory.

    ``BagWriter(dir)`` creates ``dir`` (which must not hold a bag already;
    ``overwrite=True`` replaces one) and ``dir/<name>_0.mcap`` (name: the
    directory's base name, as rosbag2 does).  Register topics with
    :meth:`add_topic`, write serialized CDR with :meth:`write`, finish with
    :meth:`close` (summary, statistics, ``rosbag2`` record, metadata.yaml).

    Not thread-safe: use it from one thread (the recorder gives it its own).
    """

    def __init__(self, path: str, name: Optional[str] = None, compression: str = "zstd",
                 chunk_size: int = DEFAULT_CHUNK_SIZE, chunk_interval: Optional[float] = None,
                 manifest: Optional[Dict[str, str]] = None, custom_data: Optional[Dict[str, str]] = None,
                 overwrite: bool = False, on_error: Optional[Callable[[str], None]] = None) -> None:
        self.path = os.path.abspath(path)
        self.name = name or os.path.basename(self.path.rstrip(os.sep)) or "bag"
        self.compression = "none" if compression in ("", None) else compression
        self._compress = _compressor(self.compression)
        self.chunk_size = int(chunk_size)
        self.chunk_interval = chunk_interval
        self.custom_data = dict(custom_data or {})
        self.on_error = on_error
        self.error: Optional[str] = None
        self.dropped = 0
        self.closed = False
        self.file_name = f"{self.name}_0.mcap"
        self.file_path = os.path.join(self.path, self.file_name)
        self._prepare_dir(overwrite)
        try:
            self._f = open(self.file_path, "wb")
        except OSError as exc:
            raise BagError(f"cannot create {self.file_path}: {exc.strerror or exc}") from None
        self._offset = 0
        self._crc = 0
        self._channels: Dict[int, _Channel] = {}
        self._by_topic: Dict[str, _Channel] = {}
        self._schemas: Dict[str, int] = {}
        self._schema_records: List[Tuple[int, str, str, bytes]] = []
        self._chunk = bytearray()
        self._chunk_start = self._chunk_end = None
        self._chunk_opened = 0.0
        self._chunk_indexes = []
        self._metadata_indexes = []
        self._metadata_count = 0
        self.message_count = 0
        self.start_time: Optional[int] = None
        self.end_time: Optional[int] = None
        self._guard(self._start)
        if self.error:
            raise BagError(self.error)
        if self.custom_data:
            self.add_metadata(CUSTOM_DATA_NAME, self.custom_data)
        if manifest:
            self.add_metadata(MANIFEST_NAME, manifest)
        if self.custom_data or manifest:
            self.flush()
            if self.error:
                raise BagError(self.error)

    # -- setup

    def _prepare_dir(self, overwrite: bool) -> None:
        p = self.path
        if os.path.exists(p) and not os.path.isdir(p):
            raise BagError(f"bag directory {p} exists and is not a directory")
        if os.path.isdir(p):
            existing = bag_files(p)
            if existing and not overwrite:
                raise BagError(f"bag directory {p} already holds a bag ({', '.join(existing)}); "
                               "choose another directory or remove it")
            for f in existing:
                try:
                    os.unlink(os.path.join(p, f))
                except OSError as exc:
                    raise BagError(f"cannot replace {os.path.join(p, f)}: {exc.strerror or exc}") from None
        try:
            os.makedirs(p, exist_ok=True)
        except OSError as exc:
            raise BagError(f"cannot create bag directory {p}: {exc.strerror or exc}") from None
        if not os.access(p, os.W_OK | os.X_OK):
            raise BagError(f"bag directory {p} is not writable")

    def _raw_write(self, data) -> None:
        self._f.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._offset += len(data)

    def _start(self) -> None:
        from mcap.records import Header
        self._raw_write(MCAP_MAGIC)
        rb = _rb()
        Header(profile="ros2", library=LIBRARY).write(rb)
        self._raw_write(rb.end())
        self._f.flush()

    def _guard(self, fn, *args) -> bool:
        """Run a file operation; on OSError mark the writer failed and report once."""
        if self.error:
            return False
        try:
            fn(*args)
            return True
        except OSError as exc:
            reason = "disk full" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
            self.error = f"bag {self.file_path}: write failed ({reason}); recording stopped, later messages dropped"
            if self.on_error:
                try:
                    self.on_error(self.error)
                except Exception:  # noqa: BLE001 - a reporting hook must not break the writer
                    pass
            else:
                sys.stderr.write(self.error + "\n")
            return False

    @property
    def failed(self) -> bool:
        return self.error is not None

    # -- topics and records

    def add_topic(self, topic: str, msgtype: str, offered_qos: Optional[List[Dict]] = None,
                  type_hash: Optional[str] = None, definition: Optional[str] = None, trim: bool = False,
                  announce: bool = True) -> int:
        """Register a topic (channel + schema); returns the channel id. Idempotent per topic.

        ``trim=True`` cuts each message to its CDR end before writing (for
        bytes from rclpy or DDS, which may carry Fast CDR's over-estimate).
        ``announce=False`` defers the Channel record to the topic's first
        message (or the close), so :meth:`set_offered_qos` can still set the QoS
        a recorder learns by discovery: MCAP requires every record of one
        channel id to be identical, so the record is written once, final.
        """
        if topic in self._by_topic:
            return self._by_topic[topic].id
        from mcap.records import Channel, Schema
        if msgtype not in self._schemas:
            sid = len(self._schemas) + 1
            text = definition if definition is not None else message_definition(msgtype)
            self._schemas[msgtype] = sid
            rec = (sid, msgtype, "ros2msg", text.encode("utf-8"))
            self._schema_records.append(rec)
            rb = _rb()
            Schema(id=sid, name=msgtype, encoding="ros2msg", data=rec[3]).write(rb)
            self._guard(self._raw_write, rb.end())
        qos = list(offered_qos) if offered_qos is not None else default_offered_qos(topic)
        th = type_hash if type_hash is not None else type_description_hash(msgtype)
        ch = _Channel(len(self._channels) + 1, topic, msgtype, self._schemas[msgtype], qos, th,
                      trim=CdrTrimmer(msgtype) if trim else None)
        self._channels[ch.id] = ch
        self._by_topic[topic] = ch
        if announce:
            self._announce(ch)
        return ch.id

    def _announce(self, ch: _Channel) -> None:
        rb = _rb()
        self._channel_record(ch).write(rb)
        self._guard(self._raw_write, rb.end())
        self._guard(self._f.flush)
        ch.announced = True

    @staticmethod
    def _channel_record(ch: _Channel):
        from mcap.records import Channel
        return Channel(id=ch.id, topic=ch.topic, message_encoding="cdr", schema_id=ch.schema_id,
                       metadata={"offered_qos_profiles": _dump_qos_string(ch.qos), "topic_type_hash": ch.type_hash})

    def set_offered_qos(self, topic: str, offered_qos: List[Dict]) -> bool:
        """Set a topic's offered QoS (after discovery) for its Channel record and metadata.yaml.

        Only before the record is written (``add_topic(..., announce=False)``
        and no message yet); afterwards the QoS stays as recorded, so the MCAP
        records and metadata.yaml agree, and False is returned.
        """
        ch = self._by_topic[topic]
        if ch.announced:
            return False
        ch.qos = list(offered_qos)
        return True

    def channel_id(self, topic: str) -> int:
        return self._by_topic[topic].id

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        from mcap.records import Metadata, MetadataIndex
        self._finish_chunk()
        rb = _rb()
        Metadata(name=name, metadata={str(k): str(v) for k, v in data.items()}).write(rb)
        rec = rb.end()
        offset = self._offset
        if self._guard(self._raw_write, rec):
            self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(rec), name=name))
            self._metadata_count += 1

    def update_custom_data(self, values: Dict[str, str]) -> None:
        """Add ``values`` to metadata.yaml's custom_data, and record the whole of it in the file
        (``CUSTOM_DATA_NAME``), where ``bag recover`` finds it if the process dies before :meth:`close`."""
        self.custom_data.update({str(k): str(v) for k, v in values.items()})
        self.add_metadata(CUSTOM_DATA_NAME, self.custom_data)

    def write(self, channel: int, data, log_time: int, publish_time: Optional[int] = None,
              sequence: Optional[int] = None) -> bool:
        """Append one serialized message; False (and nothing raised) if the writer has failed."""
        if self.error or self.closed:
            self.dropped += 1
            return False
        ch = self._channels[channel]
        if not ch.announced:
            self._announce(ch)  # before the chunk that will hold this message
        if ch.trim is not None:
            data = ch.trim(data)
        buf = self._chunk
        if not buf:
            self._chunk_start = self._chunk_end = log_time
            self._chunk_opened = time.monotonic()
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        ch.index.append(log_time)
        ch.index.append(len(buf))
        if sequence is None:
            sequence = ch.seq
        ch.seq = (ch.seq + 1) & 0xFFFFFFFF
        buf += _MSG_HDR.pack(5, 22 + len(data), channel, sequence & 0xFFFFFFFF, log_time,
                             log_time if publish_time is None else publish_time)
        buf += data
        ch.count += 1
        self.message_count += 1
        if len(buf) >= self.chunk_size:
            self._finish_chunk()
        return True

    def poll(self) -> None:
        """Close the open chunk if it is older than ``chunk_interval`` (call when idle)."""
        if self._chunk and self.chunk_interval is not None and \
                time.monotonic() - self._chunk_opened >= self.chunk_interval:
            self._finish_chunk()

    def flush(self) -> None:
        self._finish_chunk()
        self._guard(self._f.flush)

    def _finish_chunk(self) -> None:
        if not self._chunk:
            return
        from mcap.records import Chunk, ChunkIndex
        data = bytes(self._chunk)
        self._chunk = bytearray()
        start, end = self._chunk_start, self._chunk_end
        self.start_time = start if self.start_time is None else min(self.start_time, start)
        self.end_time = end if self.end_time is None else max(self.end_time, end)
        if self.error:
            for ch in self._channels.values():
                ch.index.clear()
            return
        compressed = self._compress(data)
        comp_name = "" if self.compression == "none" else self.compression
        rb = _rb()
        Chunk(compression=comp_name, data=compressed, message_start_time=start, message_end_time=end,
              uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data)).write(rb)
        chunk_rec = rb.end()
        chunk_offset = self._offset
        idx_parts = []
        offsets = {}
        pos = chunk_offset + len(chunk_rec)
        for ch in self._channels.values():
            if not ch.index:
                continue
            pairs = np.asarray(ch.index, dtype="<u8").reshape(-1, 2)
            ch.index.clear()
            if len(pairs) > 1 and np.any(np.diff(pairs[:, 0].astype(np.int64)) < 0):
                pairs = pairs[np.argsort(pairs[:, 0], kind="stable")]
            body = pairs.tobytes()
            rec = struct.pack("<BQHI", 7, 2 + 4 + len(body), ch.id, len(body)) + body
            offsets[ch.id] = pos
            pos += len(rec)
            idx_parts.append(rec)
        index_bytes = b"".join(idx_parts)

        def out():
            self._raw_write(chunk_rec)
            self._raw_write(index_bytes)
            self._f.flush()

        if self._guard(out):
            self._chunk_indexes.append(ChunkIndex(
                message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
                chunk_length=len(chunk_rec), message_index_offsets=offsets, message_index_length=len(index_bytes),
                compression=comp_name, compressed_size=len(compressed), uncompressed_size=len(data)))

    # -- closing

    def counts(self) -> Dict[str, int]:
        return {ch.topic: ch.count for ch in self._channels.values()}

    def metadata(self) -> Dict:
        """The ``rosbag2_bagfile_information`` mapping for what has been written so far."""
        start = self.start_time if self.start_time is not None else 0
        end = self.end_time if self.end_time is not None else start
        if self._chunk:
            start = min(start, self._chunk_start) if self.start_time is not None else self._chunk_start
            end = max(end, self._chunk_end)
        return bag_metadata(self.file_name, start, end - start,
                            [(ch.topic, ch.msgtype, ch.qos, ch.type_hash, ch.count) for ch in self._channels.values()],
                            self.custom_data)

    def close(self) -> Dict:
        """Finish the file (summary, footer) and write metadata.yaml; returns the metadata."""
        if self.closed:
            return self.metadata()
        self._finish_chunk()
        for ch in self._channels.values():
            if not ch.announced:  # a topic that got no message: still a channel of the bag
                self._announce(ch)
        meta = self.metadata()
        self._guard(self._finish_file, meta)
        self.closed = True
        try:
            self._f.close()
        except OSError:
            pass
        if not self.error:
            self._guard(write_metadata_yaml, self.path, meta)
        return meta

    def _finish_file(self, meta: Dict) -> None:
        from mcap.opcode import Opcode
        from mcap.records import Channel, DataEnd, Footer, Metadata, MetadataIndex, Schema, Statistics, SummaryOffset
        # the rosbag2 record, as rosbag2_storage_mcap's update_metadata writes it at close
        serialized = yaml.safe_dump(meta, sort_keys=False, default_flow_style=False)
        rb = _rb()
        Metadata(name="rosbag2", metadata={"serialized_metadata": serialized}).write(rb)
        rec = rb.end()
        self._metadata_indexes.append(MetadataIndex(offset=self._offset, length=len(rec), name="rosbag2"))
        self._metadata_count += 1
        self._raw_write(rec)
        rb = _rb()
        DataEnd(data_section_crc=self._crc).write(rb)
        self._raw_write(rb.end())

        summary_start = self._offset
        sb = _rb()
        offsets = []

        def group(opcode, records):
            start = sb.count
            for r in records:
                r.write(sb)
            if sb.count > start:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                             group_length=sb.count - start))

        group(Opcode.SCHEMA, [Schema(id=s, name=n, encoding=e, data=d) for s, n, e, d in self._schema_records])
        group(Opcode.CHANNEL, [self._channel_record(ch) for ch in self._channels.values()])
        group(Opcode.STATISTICS, [Statistics(
            message_count=self.message_count, schema_count=len(self._schemas), channel_count=len(self._channels),
            attachment_count=0, metadata_count=self._metadata_count, chunk_count=len(self._chunk_indexes),
            message_start_time=self.start_time or 0, message_end_time=self.end_time or 0,
            channel_message_counts={ch.id: ch.count for ch in self._channels.values() if ch.count})])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + sb.count
        for o in offsets:
            o.write(sb)
        summary = sb.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc)
        self._f.write(summary)
        rb = _rb()
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc).write(rb)
        self._f.write(rb.end())
        self._f.write(MCAP_MAGIC)
        self._f.flush()
        os.fsync(self._f.fileno())

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


# ------------------------------------------------------------- threaded writer


class ThreadedBagWriter:
    """A :class:`BagWriter` on its own thread behind a queue: :meth:`put` never blocks on disk.

    Items are (channel, data, log_time, publish_time, sequence).  The queue is
    unbounded (memory, not the caller, absorbs a slow disk); :meth:`close`
    drains it, then finalises the bag.
    """

    def __init__(self, writer: BagWriter, idle_poll: float = 0.2) -> None:
        import queue
        self.writer = writer
        self.q: "queue.SimpleQueue" = queue.SimpleQueue()
        self._idle = idle_poll
        self._stop = object()
        self.max_backlog = 0
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()

    def put(self, item) -> None:
        self.q.put(item)

    def call(self, fn, *args) -> None:
        """Run ``fn(writer, *args)`` on the writer thread, in order with the messages."""
        self.q.put((fn, args))

    def _run(self) -> None:
        import queue
        w = self.writer
        get = self.q.get
        while True:
            try:
                item = get(timeout=self._idle)
            except queue.Empty:
                w.poll()
                continue
            if item is self._stop:
                break
            if len(item) == 2:
                fn, args = item
                try:
                    fn(w, *args)
                except Exception as exc:  # noqa: BLE001 - never kill the writer thread
                    sys.stderr.write(f"bag writer: {exc}\n")
                continue
            w.write(*item)
            if w.message_count & 1023 == 0:
                size = self.q.qsize()
                if size > self.max_backlog:
                    self.max_backlog = size
                w.poll()

    def close(self, timeout: Optional[float] = None) -> Dict:
        self.q.put(self._stop)
        self._thread.join(timeout)
        return self.writer.close()
