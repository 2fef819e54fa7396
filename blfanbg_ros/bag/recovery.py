"""Crash recovery: an unfinished MCAP (a killed recorder) rebuilt into an indexed bag."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Dict, Optional

import yaml

from blfanbg_ros.bag.errors import BagError
from blfanbg_ros.bag.manifest import MANIFEST_NAME
from blfanbg_ros.bag.metadata import read_metadata_yaml, write_metadata_yaml
from blfanbg_ros.bag.reader import find_mcap_files
from blfanbg_ros.bag.writer import MCAP_MAGIC, BagWriter


@dataclass
class RecoverReport:
    file: str
    messages: int
    chunks: int
    lost_bytes: int
    had_summary: bool
    backup: Optional[str]
    note: str = ""


def _has_footer(file_path: str) -> bool:
    size = os.path.getsize(file_path)
    if size < len(MCAP_MAGIC) * 2 + 29:
        return False
    with open(file_path, "rb") as stream:
        stream.seek(-len(MCAP_MAGIC), os.SEEK_END)
        return stream.read() == MCAP_MAGIC


def recover(path: str, keep_backup: bool = True, compression: Optional[str] = None) -> RecoverReport:
    """Rebuild an indexed, summarised MCAP from an unfinished one and regenerate metadata.yaml.

    Reads records front to back without seeking (schemas, channels,
    metadata records, every chunk whose bytes are complete and whose CRC
    matches, loose messages) and stops at the first truncated or corrupt
    record: only what was being written when the process died is lost.  The
    original file is kept as ``<file>.orig`` unless ``keep_backup=False``.
    Works on finished bags too (it then rewrites them unchanged in content).
    """
    from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    files = find_mcap_files(path)
    bag_dir = path if os.path.isdir(path) else os.path.dirname(os.path.abspath(path))
    src = files[0]
    had_summary = _has_footer(src)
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
    w: Optional[BagWriter] = None
    schemas: Dict[int, Schema] = {}
    id_map: Dict[int, int] = {}
    chunks = messages = 0
    good_bytes = 0
    note = ""

    def writer(comp: str) -> BagWriter:
        nonlocal w
        if w is None:
            w = BagWriter(tmp_dir, name=name, compression=compression or comp, custom_data=custom)
        return w

    def on_record(r, comp: str) -> None:
        nonlocal messages
        if isinstance(r, Schema):
            schemas.setdefault(r.id, r)
        elif isinstance(r, Channel):
            if r.id in id_map:
                return
            schema = schemas.get(r.schema_id)
            qos = yaml.safe_load(r.metadata.get("offered_qos_profiles", "") or "[]") or []
            id_map[r.id] = writer(comp).add_topic(
                r.topic, schema.name if schema else "", offered_qos=qos,
                type_hash=r.metadata.get("topic_type_hash", ""),
                definition=schema.data.decode("utf-8") if schema else "")
        elif isinstance(r, Message):
            if r.channel_id in id_map:
                w.write(id_map[r.channel_id], r.data, r.log_time, r.publish_time, r.sequence)
                messages += 1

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
                        on_record(r, rec.compression or "none")
                elif isinstance(rec, Metadata):
                    if rec.name == "rosbag2":
                        pass  # regenerated below
                    else:
                        if rec.name == MANIFEST_NAME and not custom:
                            custom.update({"blfanbg.version": rec.metadata.get("version", ""),
                                           "blfanbg.controller": rec.metadata.get("controller", ""),
                                           "blfanbg.scenario": rec.metadata.get("scenario", ""),
                                           "blfanbg.params_sha256": rec.metadata.get("params_sha256", "")})
                        writer("zstd").add_metadata(rec.name, dict(rec.metadata))
                elif isinstance(rec, (DataEnd, Footer)):
                    good_bytes = stream.tell()
                    break
                else:
                    on_record(rec, "zstd")
                good_bytes = stream.tell()
        except Exception as exc:  # noqa: BLE001 - the mcap reader raises assorted errors on a torn tail
            note = note or f"stopped at a truncated record ({type(exc).__name__})"
    if w is None:
        raise BagError(f"{src}: no MCAP records could be read; nothing to recover")
    w.custom_data = dict(custom)
    w.custom_data["blfanbg.recovered"] = "true"
    meta = w.close()
    if w.error:
        raise BagError(w.error)
    total = os.path.getsize(src)
    lost = 0 if had_summary else max(0, total - good_bytes)
    backup = None
    if keep_backup:
        backup = src + ".orig"
        os.replace(src, backup)
    new_name = os.path.join(bag_dir, f"{name}_0.mcap")
    os.replace(w.file_path, new_name)
    if not keep_backup and src != new_name and os.path.exists(src):
        os.unlink(src)
    write_metadata_yaml(bag_dir, meta)
    os.unlink(os.path.join(tmp_dir, "metadata.yaml"))
    os.rmdir(tmp_dir)
    return RecoverReport(file=new_name, messages=messages, chunks=chunks, lost_bytes=lost,
                         had_summary=had_summary, backup=backup, note=note)
