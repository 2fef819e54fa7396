"""Crash recovery: an unfinished MCAP (a killed recorder) rebuilt into an indexed bag."""

from __future__ import annotations

import io
import mmap
import os
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import yaml

from blfanbg_ros.bag.errors import BagError
from blfanbg_ros.bag.integrity import Summary, read_summary
from blfanbg_ros.bag.manifest import CUSTOM_DATA_NAME, MANIFEST_NAME, custom_data_of
from blfanbg_ros.bag.metadata import read_metadata_yaml, write_metadata_yaml
from blfanbg_ros.bag.reader import find_mcap_files
from blfanbg_ros.bag.writer import BagWriter


@dataclass
class RecoverReport:
    file: str
    messages: int
    chunks: int
    lost_bytes: int
    had_summary: bool
    backup: Optional[str]
    note: str = ""


# where a recovered bag's custom_data comes from, by trust: the manifest's run identity, the file's custom-data
# records (the whole of it, at open and at each change), its rosbag2 record (written at close); metadata.yaml,
# when there is one, outranks them all.  They are merged in that order, each more trusted one over the last.
_CUSTOM_RANK = {MANIFEST_NAME: 0, CUSTOM_DATA_NAME: 1, "rosbag2": 2}


class _Rebuild:
    """The new, indexed file being written from the records read out of a damaged one."""

    def __init__(self, tmp_dir: str, name: str, compression: Optional[str], custom: Dict[str, str]) -> None:
        self.tmp_dir, self.name, self.compression = tmp_dir, name, compression
        self.from_yaml = dict(custom)
        self.found: Dict[int, Dict[str, str]] = {}  # rank -> the newest custom_data of that rank's records
        self.w: Optional[BagWriter] = None
        self.schemas: Dict[int, object] = {}
        self.id_map: Dict[int, int] = {}
        self.messages = 0

    def writer(self, comp: str) -> BagWriter:
        if self.w is None:
            self.w = BagWriter(self.tmp_dir, name=self.name, compression=self.compression or comp)
        return self.w

    def record(self, r, comp: str) -> None:
        """A Schema, Channel or Message record (others are ignored)."""
        from mcap.records import Channel, Message, Schema
        if isinstance(r, Schema):
            self.schemas.setdefault(r.id, r)
        elif isinstance(r, Channel):
            if r.id in self.id_map:
                return
            schema = self.schemas.get(r.schema_id)
            qos = yaml.safe_load(r.metadata.get("offered_qos_profiles", "") or "[]") or []
            self.id_map[r.id] = self.writer(comp).add_topic(
                r.topic, schema.name if schema else "", offered_qos=qos,
                type_hash=r.metadata.get("topic_type_hash", ""),
                definition=schema.data.decode("utf-8") if schema else "")
        elif isinstance(r, Message):
            if r.channel_id in self.id_map:
                self.w.write(self.id_map[r.channel_id], r.data, r.log_time, r.publish_time, r.sequence)
                self.messages += 1

    def metadata(self, rec) -> None:
        """A Metadata record, copied (rosbag2's is rebuilt at close); the custom_data it carries is kept by its
        rank (``_CUSTOM_RANK``; a later record of the same rank is newer), for :attr:`custom` to merge."""
        found = custom_data_of(rec)
        if found is not None:
            self.found[_CUSTOM_RANK[rec.name]] = found
        if rec.name in ("rosbag2", CUSTOM_DATA_NAME):
            return  # rebuilt: the rosbag2 record at close, one custom-data record of the recovered whole
        self.writer("zstd").add_metadata(rec.name, dict(rec.metadata))

    @property
    def custom(self) -> Dict[str, str]:
        """custom_data merged in order of trust (``_CUSTOM_RANK``, then metadata.yaml)."""
        merged: Dict[str, str] = {}
        for rank in sorted(self.found):
            merged.update(self.found[rank])
        merged.update(self.from_yaml)
        return merged


def _records_at(buf, start: int, end: int) -> List:
    """The MCAP records in ``buf[start:end]`` (no magic), parsed by the mcap library."""
    from mcap.stream_reader import StreamReader
    stream = io.BytesIO(bytes(buf[start:end]))
    records = []
    for rec in StreamReader(stream, skip_magic=True, emit_chunks=True).records:
        records.append(rec)
        if stream.tell() >= end - start:  # the reader would ask for a Footer next: stop at the region's end
            break
    return records


def _from_stream(src: str, out: _Rebuild) -> Tuple[int, int, str]:
    """Records front to back, up to the first torn or corrupt one: (chunks kept, bytes read, note)."""
    from mcap.records import Chunk, DataEnd, Footer, Metadata
    from mcap.stream_reader import StreamReader, breakup_chunk
    chunks = good_bytes = 0
    note = ""
    with open(src, "rb") as stream:
        reader = StreamReader(stream, emit_chunks=True, validate_crcs=False)
        try:
            for rec in reader.records:
                if isinstance(rec, Chunk):
                    try:
                        inner = breakup_chunk(rec, validate_crc=bool(rec.uncompressed_crc))
                    except Exception as exc:  # noqa: BLE001 - a torn or corrupt chunk ends the good part
                        note = f"chunk {chunks + 1} is incomplete or corrupt ({type(exc).__name__}); stopped there"
                        break
                    chunks += 1
                    for r in inner:
                        out.record(r, rec.compression or "none")
                elif isinstance(rec, Metadata):
                    out.metadata(rec)
                elif isinstance(rec, (DataEnd, Footer)):
                    good_bytes = stream.tell()
                    break
                else:
                    out.record(rec, "zstd")
                good_bytes = stream.tell()
        except Exception as exc:  # noqa: BLE001 - the mcap reader raises assorted errors on a torn tail
            note = note or f"stopped at a truncated record ({type(exc).__name__})"
    return chunks, good_bytes, note


def _from_index(src: str, summary: Summary, out: _Rebuild) -> Tuple[int, str]:
    """Records reached through an intact summary: every chunk and metadata record it indexes that still
    reads and whose CRC matches, whatever the damage elsewhere (the head, a chunk): (chunks kept, note)."""
    from mcap.records import Chunk, Metadata
    from mcap.stream_reader import breakup_chunk
    lost: List[str] = []
    chunks = 0
    with open(src, "rb") as stream, mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        for r in _records_at(buf, summary.start, summary.end):
            out.record(r, "zstd")
        for offset, length, name in summary.metadata:
            try:
                (rec,) = [r for r in _records_at(buf, offset, offset + length) if isinstance(r, Metadata)]
            except Exception:  # noqa: BLE001 - a damaged record: lose it, keep the rest
                lost.append(f"metadata record {name}")
                continue
            out.metadata(rec)
        for number, (offset, length) in enumerate(sorted(summary.chunks), start=1):
            try:
                (rec,) = [r for r in _records_at(buf, offset, offset + length) if isinstance(r, Chunk)]
                inner = breakup_chunk(rec, validate_crc=bool(rec.uncompressed_crc))
            except Exception:  # noqa: BLE001 - a damaged chunk: lose it, keep the rest
                lost.append(f"chunk {number}")
                continue
            chunks += 1
            for r in inner:
                out.record(r, rec.compression or "none")
    note = "read through the summary's index"
    if lost:
        note += f"; lost (damaged): {', '.join(lost)}"
    return chunks, note


def backup_name(src: str) -> str:
    """``<src>.orig``, or ``<src>.orig.1``, ``.orig.2``, ... if taken: the damaged original of a first recover
    stays, whatever later recovers keep (a second recover replaced it with the first one's output)."""
    name, k = src + ".orig", 0
    while os.path.exists(name):
        k += 1
        name = f"{src}.orig.{k}"
    return name


def recover(path: str, keep_backup: bool = True, compression: Optional[str] = None) -> RecoverReport:
    """Rebuild an indexed, summarised MCAP from an unfinished or damaged one and regenerate metadata.yaml.

    A file whose footer and summary are intact (summary CRC matches) is read
    through its index: every chunk and metadata record that still reads and
    whose CRC matches is kept, so damage to the head or to one chunk loses
    only that.  Otherwise records are read front to back without seeking
    (schemas, channels, metadata records, every complete chunk whose CRC
    matches, loose messages) up to the first truncated or corrupt record:
    only what was being written when the process died is lost.  The original
    file is kept as ``<file>.orig`` unless ``keep_backup=False`` (:func:`backup_name`: a second recover
    never overwrites the first one's original).  A healthy bag is rewritten unchanged in content.
    """
    files = find_mcap_files(path)
    bag_dir = path if os.path.isdir(path) else os.path.dirname(os.path.abspath(path))
    src = files[0]
    summary = read_summary(src)
    had_summary = summary is not None
    if summary is not None and not summary.chunks:
        summary = None  # an unchunked file: its messages are reached front to back only
    base = os.path.basename(src)
    name = base[:-len("_0.mcap")] if base.endswith("_0.mcap") else os.path.splitext(base)[0]
    tmp_dir = os.path.join(bag_dir, ".recover.tmp")
    if os.path.isdir(tmp_dir):
        for f in os.listdir(tmp_dir):
            os.unlink(os.path.join(tmp_dir, f))
        os.rmdir(tmp_dir)
    custom: Dict[str, str] = {}
    if os.path.isfile(os.path.join(bag_dir, "metadata.yaml")):
        try:
            custom = dict(read_metadata_yaml(bag_dir).get("custom_data") or {})
        except BagError:
            custom = {}
    out = _Rebuild(tmp_dir, name, compression, custom)
    good_bytes = 0
    if summary is not None:
        chunks, note = _from_index(src, summary, out)
    else:
        chunks, good_bytes, note = _from_stream(src, out)
    w = out.w
    if w is None:
        raise BagError(f"{src}: no MCAP records could be read; nothing to recover")
    # recovered_cut: the file ended before its summary, so its last step may be torn (bag/completeness.py)
    w.update_custom_data({**out.custom, "blfanbg.recovered": "true",
                          **({"blfanbg.recovered_cut": "true"} if not had_summary else {})})
    meta = w.close()
    if w.error:
        raise BagError(w.error)
    total = os.path.getsize(src)
    lost = 0 if had_summary else max(0, total - good_bytes)
    backup = None
    if keep_backup:
        backup = backup_name(src)
        os.replace(src, backup)
    new_name = os.path.join(bag_dir, f"{name}_0.mcap")
    os.replace(w.file_path, new_name)
    if not keep_backup and src != new_name and os.path.exists(src):
        os.unlink(src)
    write_metadata_yaml(bag_dir, meta)
    os.unlink(os.path.join(tmp_dir, "metadata.yaml"))
    os.rmdir(tmp_dir)
    return RecoverReport(file=new_name, messages=out.messages, chunks=chunks, lost_bytes=lost,
                         had_summary=had_summary, backup=backup, note=note)
