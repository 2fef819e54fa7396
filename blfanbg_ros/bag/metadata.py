"""metadata.yaml: the ``rosbag2_bagfile_information`` mapping (version 9), written and read."""

from __future__ import annotations

import os
from typing import Dict, Optional

import yaml

from blfanbg_ros.bag.errors import BagError

ROS_DISTRO = "jazzy"
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's: some 10x faster on a bag's metadata
METADATA_VERSION = 9


def bag_metadata(file_name: str, start: int, duration: int, topics_info, custom_data: Optional[Dict] = None) -> Dict:
    """rosbag2_bagfile_information (version 9) in yaml-cpp's field order."""
    total = sum(t[4] for t in topics_info)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(duration)},
        "starting_time": {"nanoseconds_since_epoch": int(start)},
        "message_count": int(total),
        "topics_with_message_count": [
            {"topic_metadata": {"name": name, "type": msgtype, "serialization_format": "cdr",
                                "offered_qos_profiles": list(qos), "type_description_hash": th},
             "message_count": int(count)}
            for name, msgtype, qos, th, count in topics_info],
        # MCAP compresses inside the file (chunks); rosbag2's own compression stays off, as with -s mcap
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": int(start)},
                   "duration": {"nanoseconds": int(duration)}, "message_count": int(total)}],
        "custom_data": {str(k): str(v) for k, v in (custom_data or {}).items()},
        "ros_distro": ROS_DISTRO,
    }


def write_metadata_yaml(bag_dir: str, meta: Dict) -> str:
    path = os.path.join(bag_dir, "metadata.yaml")
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as stream:
        yaml.safe_dump({"rosbag2_bagfile_information": meta}, stream, sort_keys=False, default_flow_style=False)
    os.replace(tmp, path)
    return path


def read_metadata_yaml(path: str) -> Dict:
    meta_path = os.path.join(path, "metadata.yaml")
    try:
        with open(meta_path, "r", encoding="utf-8") as stream:
            doc = yaml.load(stream, Loader=_SAFE_LOADER)
    except OSError as exc:
        raise BagError(f"cannot read {meta_path}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise BagError(f"{meta_path} is not valid YAML: {exc}") from None
    if not isinstance(doc, dict) or "rosbag2_bagfile_information" not in doc:
        raise BagError(f"{meta_path} has no rosbag2_bagfile_information")
    return doc["rosbag2_bagfile_information"]
