"""Message definitions (schemas): the concatenated ``ros2msg`` text and type hash rosbag2 stores."""

from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from typing import Dict, Iterable, List, Optional, Tuple

from blfanbg_ros.bag.errors import BagError, MessageTypeError
from blfanbg_ros.core import topics as T

# rosbag2_cpp LocalMessageDefinitionSource: field types in a .msg ("foo_msgs/Bar" in "foo_msgs/Bar[] bar")
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
               "uint32", "int64", "uint64", "string"}
_DELIMITER = "=" * 80 + "\n"


def share_dirs() -> List[str]:
    """``<prefix>/share`` for each prefix of AMENT_PREFIX_PATH, then this interpreter's prefix."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    out = []
    for p in prefixes:
        d = os.path.join(p, "share")
        if d not in out and os.path.isdir(d):
            out.append(d)
    return out


def _split_type(msgtype: str) -> Tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise BagError(f"message type {msgtype!r} is not pkg/msg/Type")


def _interface_file(msgtype: str, ext: str) -> str:
    pkg, ns, name = _split_type(msgtype)
    for share in share_dirs():
        path = os.path.join(share, pkg, ns, name + ext)
        if os.path.isfile(path):
            return path
    raise BagError(f"no {ns}/{name}{ext} for {msgtype} under any of {share_dirs()} "
                   "(install the message package, or set AMENT_PREFIX_PATH)")


@lru_cache(maxsize=None)
def _msg_text(msgtype: str) -> str:
    with open(_interface_file(msgtype, ".msg"), "r", encoding="utf-8") as stream:
        return stream.read()


def _msg_dependencies(text: str, package: str) -> List[str]:
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)  # std::set order


@lru_cache(maxsize=None)
def message_definition(msgtype: str) -> str:
    """The complete ``ros2msg`` definition rosbag2 stores for ``msgtype``.

    The type's .msg text, then each dependency (depth first, in sorted order,
    each once) after a line of 80 ``=`` and ``MSG: <name as written>``, as
    rosbag2_cpp's LocalMessageDefinitionSource::get_full_text builds it.
    """
    seen = set()

    def rec(t: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message definition of {msgtype} nests too deep")
        text = _msg_text(t)
        out = text
        for dep in _msg_dependencies(text, _split_type(t)[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + _DELIMITER + "MSG: " + dep + "\n" + rec(dep, depth - 1)
        return out

    return rec(msgtype, 50)


@lru_cache(maxsize=None)
def type_description_hash(msgtype: str) -> str:
    """``RIHS01_...`` of ``msgtype`` from the type-description JSON beside its .msg ("" if none)."""
    try:
        path = _interface_file(msgtype, ".json")
        with open(path, "r", encoding="utf-8") as stream:
            doc = json.load(stream)
    except (BagError, OSError, ValueError):
        return ""
    for entry in doc.get("type_hashes", []):
        if entry.get("type_name") == msgtype:
            return entry.get("hash_string", "")
    return ""


# Message packages replay may import: those of the package's topics (topics.TYPES) and what they build on.
REPLAY_PACKAGES = frozenset({t.split("/")[0] for t in T.TYPES.values()} | {"builtin_interfaces", "geometry_msgs"})
_MESSAGE_TYPE = re.compile(r"([a-z][a-z0-9_]*)/msg/([A-Z][A-Za-z0-9]*)")


def replayable_type(msgtype: str) -> str:
    """``msgtype`` if replay may import it, else MessageTypeError.

    It must be ``pkg/msg/Type`` with ``pkg`` in :data:`REPLAY_PACKAGES`, and the
    ROS index (``share/ament_index/resource_index/rosidl_interfaces/<pkg>``)
    must list ``msg/Type.msg``: a type named by a bag is never a module path.
    """
    m = _MESSAGE_TYPE.fullmatch(msgtype) if isinstance(msgtype, str) else None
    if m is None:
        raise MessageTypeError(f"message type {msgtype!r}: not pkg/msg/Type")
    pkg, name = m.groups()
    if pkg not in REPLAY_PACKAGES:
        raise MessageTypeError(f"message type {msgtype}: package {pkg} is not one replay uses "
                               f"({', '.join(sorted(REPLAY_PACKAGES))})")
    for share in share_dirs():
        index = os.path.join(share, "ament_index", "resource_index", "rosidl_interfaces", pkg)
        try:
            with open(index, "r", encoding="utf-8") as stream:
                if f"msg/{name}.msg" in stream.read().split():
                    return msgtype
        except OSError:
            continue
    raise MessageTypeError(f"message type {msgtype}: not in the ROS index (rosidl_interfaces/{pkg} under "
                           f"{', '.join(share_dirs())})")


def check_replay_types(meta: Dict, topics: Optional[Iterable[str]] = None) -> Dict[str, str]:
    """{topic: type} of the bag's topics (only ``topics`` if given), each passed through :func:`replayable_type`."""
    want = set(topics) if topics else None
    out = {}
    for t in meta.get("topics_with_message_count") or []:
        md = t["topic_metadata"]
        if want is None or md["name"] in want:
            out[md["name"]] = replayable_type(md["type"])
    return out
