"""``ros2 bag info`` for a bag: the summary (from metadata.yaml or the MCAP summary) and its text."""

from __future__ import annotations

import os
import time
from typing import Dict

import yaml

from blfanbg_ros.bag.errors import BagError
from blfanbg_ros.bag.integrity import check_bag
from blfanbg_ros.bag.metadata import bag_metadata, read_metadata_yaml
from blfanbg_ros.bag.reader import _reader, find_mcap_files


def bag_info(path: str, verify: bool = True) -> Dict:
    """Summary like ``ros2 bag info``: metadata.yaml when present, else the MCAP summary.

    With ``verify`` (the default) every file is checked first (magic, footer, summary and data CRCs, every
    chunk's CRC, message counts against the statistics and metadata.yaml): BagDamagedError names the fault.
    """
    files = find_mcap_files(path)
    if verify:
        check_bag(path, files)
    size = sum(os.path.getsize(f) for f in files)
    if os.path.isdir(path) and os.path.isfile(os.path.join(path, "metadata.yaml")):
        meta = read_metadata_yaml(path)
    else:
        meta = _metadata_from_mcap(files[0])
    meta = dict(meta)
    meta["bag_size"] = size
    meta["files_found"] = [os.path.basename(f) for f in files]
    return meta


def _metadata_from_mcap(file_path: str) -> Dict:
    with open(file_path, "rb") as stream:
        try:
            summary = _reader(stream).get_summary()
        except Exception as exc:  # noqa: BLE001 - the mcap library raises assorted types on a damaged file
            raise BagError(f"{file_path}: no readable summary ({type(exc).__name__}); "
                           "run `blfanbg bag recover`") from None
    if summary is None or summary.statistics is None:
        raise BagError(f"{file_path}: no summary (recording was not finished); run `blfanbg bag recover`")
    st = summary.statistics
    topics_info = []
    for cid, ch in summary.channels.items():
        schema = summary.schemas.get(ch.schema_id)
        qos = yaml.safe_load(ch.metadata.get("offered_qos_profiles", "") or "[]") or []
        topics_info.append((ch.topic, schema.name if schema else "", qos, ch.metadata.get("topic_type_hash", ""),
                            st.channel_message_counts.get(cid, 0)))
    return bag_metadata(os.path.basename(file_path), st.message_start_time,
                        st.message_end_time - st.message_start_time, topics_info)


def format_info(meta: Dict, path: str = "") -> str:
    """Text like ``ros2 bag info``."""
    def ts(ns):
        return f"{time.strftime('%b %d %Y %H:%M:%S', time.gmtime(ns // 1_000_000_000))}.{ns % 1_000_000_000:09d} ({ns / 1e9:.9f})"
    start = meta["starting_time"]["nanoseconds_since_epoch"]
    dur = meta["duration"]["nanoseconds"]
    size = meta.get("bag_size", 0)
    lines = [
        f"Files:             {'  '.join(meta.get('relative_file_paths', []))}",
        f"Bag size:          {size / 1024 / 1024:.1f} MiB",
        f"Storage id:        {meta.get('storage_identifier', '')}",
        f"ROS Distro:        {meta.get('ros_distro', '')}",
        f"Duration:          {dur / 1e9:.9f}s",
        f"Start:             {ts(start)}",
        f"End:               {ts(start + dur)}",
        f"Messages:          {meta.get('message_count', 0)}",
    ]
    tw = meta.get("topics_with_message_count", [])
    width = max((len(t["topic_metadata"]["name"]) for t in tw), default=0)
    for i, t in enumerate(tw):
        md = t["topic_metadata"]
        head = "Topic information: " if i == 0 else " " * 19
        lines.append(f"{head}Topic: {md['name'].ljust(width)} | Type: {md['type']} | Count: {t['message_count']} "
                     f"| Serialization Format: {md.get('serialization_format', '')}")
    custom = meta.get("custom_data") or {}
    for k in sorted(custom):
        lines.append(f"{'Custom data:       ' if k == sorted(custom)[0] else ' ' * 19}{k}: {custom[k]}")
    return "\n".join(lines)
