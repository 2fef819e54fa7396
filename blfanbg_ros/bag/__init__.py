"""rosbag2-compatible MCAP bags: write, read, recover (no rclpy import).

A bag is a rosbag2 directory, exactly what ``ros2 bag record -s mcap`` on
Jazzy leaves behind, so ``ros2 bag play``/``info``, Foxglove, ``rosbags`` and
the ``mcap`` tools open it::

    DIR/metadata.yaml     rosbag2_bagfile_information, version 9
    DIR/<name>_0.mcap     profile ros2; schemas pkg/msg/Type in ros2msg with
                          the full concatenated definition; channels in cdr
                          with offered_qos_profiles and topic_type_hash; a
                          ``rosbag2`` metadata record (serialized_metadata);
                          our run manifest as the ``blfanbg_manifest``
                          metadata record; chunked, indexed, with statistics
                          and a summary.

:class:`BagWriter` writes one.  It never raises into its caller once open: a
failing write (a full disk) marks the writer failed, reports once through
``on_error`` and drops what follows, so a recorder cannot stall a control
loop.  Opening an unusable directory raises :class:`BagError` with the reason.

Schema and channel records go to the file at once (not into a chunk) and each
chunk is flushed to the OS as soon as it closes, so a process killed with
SIGKILL leaves a file whose complete chunks :func:`recover` turns back into an
indexed bag: at most the chunk being filled is lost.

CDR here is exact: padding only where the next element needs alignment, zero
padding bytes, no trailing bytes.  (``rclpy.serialization.serialize_message``
returns Fast CDR's size *estimate* as the length, which for a message ending in
empty float64 arrays leaves up to 8 trailing bytes of uninitialised memory;
``rosbags`` rejects that, see :func:`cdr_end`.)
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import struct
import sys
import threading
import time
import zlib
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

import numpy as np
import yaml

from blfanbg_ros import __version__
from blfanbg_ros.core import topics as T

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
MANIFEST_NAME = "blfanbg_manifest"
LIBRARY = f"blfanbg_ros/{__version__} bag.py (rosbag2_storage_mcap layout, jazzy)"
DEFAULT_CHUNK_SIZE = 1024 * 1024        # bytes of uncompressed records per chunk
COMPRESSIONS = ("zstd", "lz4", "none")

# RMW_DURATION_INFINITE as rmw reports it in Jazzy
INFINITE = {"sec": 9223372036, "nsec": 854775807}


class BagError(ValueError):
    """A bag cannot be opened, read or written; the message says why (a ValueError, like ParameterError)."""


# --------------------------------------------------------------------------- QoS


def qos_profile(reliability: str = "reliable", durability: str = "volatile", history: str = "keep_last",
                depth: int = 10, liveliness: str = "automatic") -> Dict:
    """One offered QoS profile in rosbag2's version-9 form (policy names as strings)."""
    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(INFINITE),
        "lifespan": dict(INFINITE),
        "liveliness": liveliness,
        "liveliness_lease_duration": dict(INFINITE),
        "avoid_ros_namespace_conventions": False,
    }


def default_offered_qos(topic: str) -> List[Dict]:
    """What the package's publishers offer (used for offline bags and when discovery gave nothing)."""
    return [qos_profile()]


def _duration_dict(d) -> Dict:
    if isinstance(d, dict):
        return {"sec": int(d["sec"]), "nsec": int(d["nsec"])}
    ns = int(getattr(d, "nanoseconds", 0))
    if ns >= 9223372036854775807 or ns < 0:
        return dict(INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_from_rclpy(profile) -> Dict:
    """An rclpy QoSProfile (from TopicEndpointInfo) as a rosbag2 v9 profile dict."""
    def name(policy) -> str:
        s = getattr(policy, "name", str(policy)).lower()
        return "best_effort" if s == "best_effort" else s

    return {
        "history": name(profile.history),
        "depth": int(profile.depth),
        "reliability": name(profile.reliability),
        "durability": name(profile.durability),
        "deadline": _duration_dict(profile.deadline),
        "lifespan": _duration_dict(profile.lifespan),
        "liveliness": name(profile.liveliness),
        "liveliness_lease_duration": _duration_dict(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def _dump_qos_string(profiles: List[Dict]) -> str:
    """The channel-metadata form: rosbag2's YAML::Dump of the profile sequence."""
    if not profiles:
        return ""
    return yaml.safe_dump(profiles, sort_keys=False, default_flow_style=False).rstrip("\n")


# ----------------------------------------------------------- message definitions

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


# ------------------------------------------------------------------------- CDR


class CdrBuilder:
    """Little-endian plain CDR (XCDR1) with exact alignment; offsets count from after the 4-byte header."""

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def align(self, n: int) -> None:
        pad = (-(len(self.buf) - 4)) % n
        if pad:
            self.buf += bytes(pad)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack("<I", v)

    def i32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack("<i", v)

    def string(self, s: str) -> None:
        b = s.encode("utf-8")
        self.u32(len(b) + 1)
        self.buf += b + b"\x00"

    def f64_seq(self, values: Sequence[float]) -> int:
        """Return the byte offset of the first element (or -1 for an empty sequence)."""
        self.u32(len(values))
        if not len(values):
            return -1
        self.align(8)
        off = len(self.buf)
        self.buf += np.asarray(values, dtype="<f8").tobytes()
        return off

    def bytes(self) -> bytes:
        return bytes(self.buf)


def _split_ns(ns: int) -> Tuple[int, int]:
    return ns // 1_000_000_000, ns % 1_000_000_000


def encode_joint_state(stamp_ns: int, names: Sequence[str], position: Sequence[float] = (),
                       velocity: Sequence[float] = (), effort: Sequence[float] = (),
                       frame_id: str = "") -> bytes:
    c = CdrBuilder()
    sec, nsec = _split_ns(stamp_ns)
    c.i32(sec)
    c.u32(nsec)
    c.string(frame_id)
    c.u32(len(names))
    for n in names:
        c.string(n)
    for arr in (position, velocity, effort):
        c.f64_seq(arr)
    return c.bytes()


def encode_clock(stamp_ns: int) -> bytes:
    sec, nsec = _split_ns(stamp_ns)
    return struct.pack("<4siI", b"\x00\x01\x00\x00", sec, nsec)


def encode_float64_multi_array(data: Sequence[float]) -> bytes:
    c = CdrBuilder()
    c.u32(0)          # layout.dim: empty
    c.u32(0)          # layout.data_offset
    c.f64_seq(data)
    return c.bytes()


class _Block:
    """N messages of one fixed layout as an (N, size) uint8 array filled column-wise."""

    def __init__(self, template: bytes, n: int) -> None:
        self.rows = np.tile(np.frombuffer(template, dtype=np.uint8), (n, 1))
        self.n = n

    def put_stamp(self, ns: np.ndarray, offset: int = 4) -> None:
        sec = (ns // 1_000_000_000).astype("<i4")
        nsec = (ns % 1_000_000_000).astype("<u4")
        self.rows[:, offset:offset + 4] = sec.view(np.uint8).reshape(self.n, 4)
        self.rows[:, offset + 4:offset + 8] = nsec.view(np.uint8).reshape(self.n, 4)

    def put_f64(self, offset: int, values: np.ndarray) -> None:
        v = np.ascontiguousarray(values, dtype="<f8").reshape(self.n, -1)
        self.rows[:, offset:offset + 8 * v.shape[1]] = v.view(np.uint8).reshape(self.n, -1)


def _joint_state_layout(names: Sequence[str], sizes: Sequence[int]) -> Tuple[bytes, List[int]]:
    c = CdrBuilder()
    c.i32(0)
    c.u32(0)
    c.string("")
    c.u32(len(names))
    for n in names:
        c.string(n)
    offs = [c.f64_seq(np.zeros(s)) for s in sizes]
    return c.bytes(), offs


def cdr_end(data: bytes, msgtype: str) -> int:
    """The byte length a message actually occupies (its CDR end), for the types the package records.

    Used to trim rclpy-serialized bytes, whose length is Fast CDR's estimate
    (8 bytes too many after empty float64 sequences).  Raises BagError for a
    type it does not know.
    """
    if msgtype == "sensor_msgs/msg/JointState":
        return _parse_joint_state(data)[-1]
    if msgtype == "rosgraph_msgs/msg/Clock":
        return 12
    if msgtype == "std_msgs/msg/Float64MultiArray":
        return _parse_f64_multi_array(data)[-1]
    raise BagError(f"cdr_end: unsupported type {msgtype}")


class CdrTrimmer:
    """Cut a serialized message to its CDR end (see :func:`cdr_end`), cached per message length.

    Messages of one topic from one publisher share a layout, so the end
    found for a length is reused while the structural bytes (sequence and
    string lengths) match; anything else is parsed again.  Types it does not
    know pass through unchanged.
    """

    def __init__(self, msgtype: str) -> None:
        self.msgtype = msgtype
        self.known = msgtype in ("sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock",
                                 "std_msgs/msg/Float64MultiArray")
        self._cache: Dict[int, Tuple[int, List[Tuple[int, int]], List[bytes]]] = {}
        self.trimmed = 0

    def __call__(self, data):
        if not self.known:
            return data
        n = len(data)
        hit = self._cache.get(n)
        if hit is not None:
            end, ranges, expect = hit
            if all(data[a:b] == e for (a, b), e in zip(ranges, expect)):
                if end < n:
                    self.trimmed += 1
                    return data[:end]
                return data
        try:
            end, ranges = self._layout(data)
        except (BagError, struct.error, ValueError):
            return data  # not ours to judge: keep the bytes as received
        self._cache[n] = (end, ranges, [bytes(data[a:b]) for a, b in ranges])
        if end < n:
            self.trimmed += 1
            return data[:end]
        return data

    def _layout(self, data):
        if self.msgtype == "rosgraph_msgs/msg/Clock":
            _check_le(data)
            return 12, []
        if self.msgtype == "std_msgs/msg/Float64MultiArray":
            return _parse_f64_multi_array(data)[-1], [(4, 8)]
        marks: List[Tuple[int, int]] = []
        end = _parse_joint_state(data, marks)[-1]
        return end, marks


def _rd_u32(data, pos, marks=None):
    pos += (-(pos - 4)) % 4
    if marks is not None:
        marks.append((pos, pos + 4))
    return struct.unpack_from("<I", data, pos)[0], pos + 4


def _rd_string(data, pos, marks=None):
    n, pos = _rd_u32(data, pos, marks)
    if n == 0 or pos + n > len(data):
        raise BagError("malformed CDR string")
    if marks is not None:
        marks.append((pos, pos + n))
    return bytes(data[pos:pos + n - 1]).decode("utf-8"), pos + n


def _rd_f64_seq(data, pos, marks=None):
    n, pos = _rd_u32(data, pos, marks)
    if n == 0:
        return np.zeros(0), -1, pos
    pos += (-(pos - 4)) % 8
    if pos + 8 * n > len(data):
        raise BagError("malformed CDR float64 sequence")
    arr = np.frombuffer(data, dtype="<f8", count=n, offset=pos)
    return arr, pos, pos + 8 * n


def _check_le(data) -> None:
    if len(data) < 4 or data[0] != 0 or data[1] != 1:
        raise BagError("only little-endian plain CDR is supported")


def _parse_joint_state(data, marks=None):
    """(sec, nsec, frame_id, names, [arrays], [offsets], end); ``marks`` collects the structural byte ranges."""
    _check_le(data)
    if len(data) < 12:
        raise BagError("malformed JointState")
    sec, nsec = struct.unpack_from("<iI", data, 4)
    frame_id, pos = _rd_string(data, 12, marks)
    count, pos = _rd_u32(data, pos, marks)
    names = []
    for _ in range(count):
        s, pos = _rd_string(data, pos, marks)
        names.append(s)
    arrays, offs = [], []
    for _ in range(3):
        arr, off, pos = _rd_f64_seq(data, pos, marks)
        arrays.append(arr)
        offs.append(off)
    return sec, nsec, frame_id, names, arrays, offs, pos


def _parse_f64_multi_array(data):
    _check_le(data)
    ndim, pos = _rd_u32(data, 4)
    for _ in range(ndim):
        _, pos = _rd_string(data, pos)
        _, pos = _rd_u32(data, pos)
        _, pos = _rd_u32(data, pos)
    _, pos = _rd_u32(data, pos)  # data_offset
    arr, off, pos = _rd_f64_seq(data, pos)
    return arr, off, pos


def stamp_ns_of(data, msgtype: str) -> Optional[int]:
    """The header stamp (or Clock value) of a CDR message, in ns; None for types without one."""
    if msgtype in _STAMPED and len(data) >= 12 and data[1] == 1:
        sec, nsec = struct.unpack_from("<iI", data, 4)
        return sec * 1_000_000_000 + nsec
    return None


# types whose first field is a Header or a builtin_interfaces/Time
_STAMPED = {"sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock", "diagnostic_msgs/msg/DiagnosticArray"}


# ---------------------------------------------------------------------- manifest


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def params_hash(sim_params: Dict, controller_params: Dict) -> str:
    """sha256 of the canonical JSON of both nodes' resolved parameters."""
    doc = {"blfanbg_sim": sim_params, "blfanbg_controller": controller_params}
    return hashlib.sha256(canonical_json(doc).encode("utf-8")).hexdigest()


def _jsonable(v):
    import array
    if isinstance(v, array.array):
        return v.tolist()
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def build_manifest(sim_params: Optional[Dict], controller_params: Optional[Dict], controller: str = "",
                   scenario: str = "", source: str = "",
                   options: Optional[Dict[str, Dict]] = None) -> Dict[str, str]:
    """The ``blfanbg_manifest`` metadata record (string values, as MCAP metadata requires).

    ``sim_params`` / ``controller_params`` are the scenario (schema scope
    ``scenario``), which ``params_sha256`` covers; ``options`` maps a node name to
    its node-scope values (timing mode, timeouts), recorded as
    ``options.<node>`` beside them but not hashed, so a ROS run and a
    ``blfanbg simulate`` run of one scenario share a hash.
    """
    sim = _jsonable(dict(sim_params or {}))
    ctrl = _jsonable(dict(controller_params or {}))
    if not controller:
        controller = str(ctrl.get("controller.type", ""))
    extra = {f"options.{node}": canonical_json(_jsonable(dict(values))) for node, values in (options or {}).items()}
    return {**extra, 
        "package": "blfanbg_ros",
        "version": __version__,
        "source": source,
        "scenario": scenario,
        "controller": controller,
        "params.blfanbg_sim": canonical_json(sim),
        "params.blfanbg_controller": canonical_json(ctrl),
        "params_sha256": params_hash(sim, ctrl),
    }


# ------------------------------------------------------------------------ writer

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
        if manifest:
            self.add_metadata(MANIFEST_NAME, manifest)
            self.flush()
            if self.error:
                raise BagError(self.error)

    # -- setup

    def _prepare_dir(self, overwrite: bool) -> None:
        p = self.path
        if os.path.exists(p) and not os.path.isdir(p):
            raise BagError(f"bag directory {p} exists and is not a directory")
        if os.path.isdir(p):
            existing = [f for f in os.listdir(p) if f == "metadata.yaml" or f.endswith(".mcap")]
            if existing and not overwrite:
                raise BagError(f"bag directory {p} already holds a bag ({', '.join(sorted(existing))}); "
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


# ------------------------------------------------------------------ offline bag


def _series(result, name: str, n: int, steps: int) -> np.ndarray:
    v = getattr(result, name, None)
    if v is None:
        v = (getattr(result, "extra", None) or {}).get(name)
    if v is None:
        return np.zeros((steps, n))
    return np.asarray(v, dtype=float).reshape(steps, n)


def _reference_extras(result, scenario, steps: int, n: int):
    """ddq_d, dy_min, dy_max at each t_k (SimResult does not keep them); sampled from the scenario."""
    ddq = np.zeros((steps, n))
    dlo = np.zeros((steps, n))
    dhi = np.zeros((steps, n))
    given = [(_series(result, k, n, steps) if getattr(result, k, None) is not None
              or k in (getattr(result, "extra", None) or {}) else None) for k in ("ddq_d", "dy_min", "dy_max")]
    if all(g is not None for g in given):
        return given
    if scenario is None:
        return [g if g is not None else z for g, z in zip(given, (ddq, dlo, dhi))]
    ref, bnd = scenario.reference, scenario.bounds
    for k, t in enumerate(result.t.tolist()):
        r = ref.sample(t)
        b = bnd.sample(t)
        ddq[k] = r.ddx_d
        dlo[k] = b.dy_min
        dhi[k] = b.dy_max
    return [g if g is not None else z for g, z in zip(given, (ddq, dlo, dhi))]


def result_messages(result, scenario=None, every: int = 1) -> Tuple[List[Tuple[str, str]], np.ndarray, List[np.ndarray]]:
    """The CDR messages a ROS run of ``result`` records: (topics, log_times, per-topic (N, size) rows)."""
    every = max(1, int(every))
    sel = np.arange(0, len(result.t), every)
    steps_all = len(result.t)
    n = len(result.joints)
    names = list(result.joints)
    ns = np.rint(np.asarray(result.t, dtype=float) * 1e9).astype(np.int64)[sel]
    N = len(sel)

    def S(name):
        return _series(result, name, n, steps_all)[sel]

    ddq_d, dy_min, dy_max = [a[sel] for a in _reference_extras(result, scenario, steps_all, n)]
    q, dq, q_d, dq_d = S("q"), S("dq"), S("q_d"), S("dq_d")
    tau, tau_sat = S("tau"), S("tau_sat")
    f_true = S("f_true")
    f_ext = f_true + (tau - tau_sat)            # f = f_ext - tau_n  (plant.lumped_disturbance)
    e2 = S("e2")
    joint_fields = {
        T.JOINT_STATES: (q, dq, tau_sat),
        T.DISTURBANCE: (None, None, f_ext),
        T.REFERENCE: (q_d, dq_d, ddq_d),
        T.BOUNDS_LOWER: (S("y_min"), dy_min, None),
        T.BOUNDS_UPPER: (S("y_max"), dy_max, None),
        T.ERROR: (q - q_d, dq - dq_d, e2),
        T.GAINS: (S("dk1"), S("dk2"), S("zeta")),
        T.NETWORK: (None, None, S("f_hat")),
        T.TORQUE: (tau, None, tau_sat),
    }
    topic_list, blocks = [], []
    for topic in T.RECORDED:
        msgtype = T.TYPES[topic]
        if topic == T.CLOCK:
            blk = _Block(encode_clock(0), N)
            blk.put_stamp(ns)
        elif topic == T.COMMANDS:
            tmpl = encode_float64_multi_array(np.zeros(n))
            blk = _Block(tmpl, N)
            blk.put_f64(len(tmpl) - 8 * n, tau_sat)
        else:
            fields = joint_fields[topic]
            tmpl, offs = _joint_state_layout(names, [0 if f is None else n for f in fields])
            blk = _Block(tmpl, N)
            blk.put_stamp(ns)
            for f, off in zip(fields, offs):
                if f is not None:
                    blk.put_f64(off, f)
        topic_list.append((topic, msgtype))
        blocks.append(blk.rows)
    return topic_list, ns, blocks


def manifest_for(scenario, controller: str = "", source: str = "blfanbg simulate") -> Dict[str, str]:
    return build_manifest(scenario.sim, scenario.controller, controller=controller, scenario=scenario.name,
                          source=source)


def write_result_bag(result, scenario, path: str, compression: str = "zstd", every: int = 1,
                     overwrite: bool = True) -> Dict:
    """Write a :class:`~blfanbg_ros.core.simulation.SimResult` as the bag a ROS run of it records.

    Same topics, types and fields as ``topics.RECORDED``; stamps and log_time
    are sim time t_k = k*dt in ns; every step by default (``every`` keeps one
    step in ``every``).  Returns the metadata written to metadata.yaml.
    """
    topic_list, ns, blocks = result_messages(result, scenario, every)
    manifest = manifest_for(scenario, result.controller) if scenario is not None else \
        build_manifest({}, {}, controller=result.controller, scenario=result.scenario, source="blfanbg simulate")
    custom = {"blfanbg.version": __version__, "blfanbg.controller": result.controller,
              "blfanbg.scenario": result.scenario, "blfanbg.params_sha256": manifest["params_sha256"]}
    if every > 1:
        custom["blfanbg.decimation"] = str(every)
    w = BagWriter(path, compression=compression, manifest=manifest, custom_data=custom, overwrite=overwrite)
    chans = [w.add_topic(topic, msgtype) for topic, msgtype in topic_list]
    write = w.write
    logt = ns.tolist()
    views = []
    for rows in blocks:
        mv = memoryview(rows.tobytes())
        size = rows.shape[1]
        views.append([mv[i:i + size] for i in range(0, len(mv), size)])
    for k, t in enumerate(logt):
        for c, rows in zip(chans, views):
            write(c, rows[k], t, t)
    meta = w.close()
    if w.error:
        raise BagError(w.error)
    return meta


# ------------------------------------------------------------------------ reading


def find_mcap_files(path: str) -> List[str]:
    """The .mcap files of a bag directory (from metadata.yaml when present) or of a single .mcap path."""
    if os.path.isfile(path):
        return [path]
    if not os.path.isdir(path):
        raise BagError(f"no bag at {path}")
    meta_path = os.path.join(path, "metadata.yaml")
    if os.path.isfile(meta_path):
        meta = read_metadata_yaml(path)
        files = [os.path.join(path, f) for f in meta.get("relative_file_paths", [])]
        if files and all(os.path.isfile(f) for f in files):
            return files
    files = sorted(os.path.join(path, f) for f in os.listdir(path) if f.endswith(".mcap"))
    if not files:
        raise BagError(f"{path} holds no .mcap file")
    return files


def read_metadata_yaml(path: str) -> Dict:
    meta_path = os.path.join(path, "metadata.yaml")
    try:
        with open(meta_path, "r", encoding="utf-8") as stream:
            doc = yaml.safe_load(stream)
    except OSError as exc:
        raise BagError(f"cannot read {meta_path}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise BagError(f"{meta_path} is not valid YAML: {exc}") from None
    if not isinstance(doc, dict) or "rosbag2_bagfile_information" not in doc:
        raise BagError(f"{meta_path} has no rosbag2_bagfile_information")
    return doc["rosbag2_bagfile_information"]


def _reader(stream):
    from mcap.reader import make_reader
    return make_reader(stream)


def read_manifest(path: str) -> Dict[str, str]:
    """The ``blfanbg_manifest`` record of a bag ({} if it has none)."""
    for f in find_mcap_files(path):
        with open(f, "rb") as stream:
            try:
                for rec in _reader(stream).iter_metadata():
                    if rec.name == MANIFEST_NAME:
                        return dict(rec.metadata)
            except Exception as exc:  # noqa: BLE001 - a bag without a summary: scan it
                raise BagError(f"{f}: cannot read metadata ({exc}); run `blfanbg bag recover {path}`") from None
    return {}


def _decompress(kind: str, data: bytes, size: int) -> bytes:
    if kind == "":
        return data
    if kind == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if kind == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    raise BagError(f"unsupported chunk compression {kind!r}")


def _iter_chunks_fast(stream, summary, want_ids):
    """Messages of an indexed file, chunk by chunk in file order, parsed with struct (no per-record objects)."""
    hdr = struct.Struct("<HIQQ")
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if want_ids is not None and ci.message_index_offsets and not (set(ci.message_index_offsets) & want_ids):
            continue
        stream.seek(ci.chunk_start_offset)
        rec = stream.read(ci.chunk_length)
        if len(rec) != ci.chunk_length or rec[0] != 0x06:
            raise BagError("chunk index points at no chunk; the file is damaged (try `blfanbg bag recover`)")
        pos = 9 + 8 + 8
        usize, _crc, clen = struct.unpack_from("<QII", rec, pos)
        pos += 16
        comp = rec[pos:pos + clen].decode()
        pos += clen
        (rlen,) = struct.unpack_from("<Q", rec, pos)
        pos += 8
        buf = _decompress(comp, rec[pos:pos + rlen], usize)
        p, end = 0, len(buf)
        unpack_q = struct.Struct("<BQ").unpack_from
        while p < end:
            op, length = unpack_q(buf, p)
            if op == 0x05:
                cid, seq, log, pub = hdr.unpack_from(buf, p + 9)
                if want_ids is None or cid in want_ids:
                    yield cid, log, pub, buf[p + 31:p + 9 + length]
            p += 9 + length


def iter_raw(path: str, topics: Optional[Iterable[str]] = None) -> Iterator[Tuple[str, str, int, int, bytes]]:
    """(topic, type, log_time, publish_time, cdr bytes) in file order."""
    want = set(topics) if topics else None
    for f in find_mcap_files(path):
        with open(f, "rb") as stream:
            reader = _reader(stream)
            try:
                summary = reader.get_summary()
            except Exception:  # noqa: BLE001 - no summary: the library's scan below
                summary = None
            if summary is not None and summary.chunk_indexes:
                ids = None if want is None else {cid for cid, ch in summary.channels.items() if ch.topic in want}
                info = {cid: (ch.topic, summary.schemas[ch.schema_id].name if ch.schema_id in summary.schemas else "")
                        for cid, ch in summary.channels.items()}
                for cid, log, pub, data in _iter_chunks_fast(stream, summary, ids):
                    topic, typ = info[cid]
                    yield topic, typ, log, pub, data
                continue
            stream.seek(0)
            reader = _reader(stream)
            for schema, channel, message in reader.iter_messages(topics=list(want) if want else None,
                                                                 log_time_order=False):
                yield channel.topic, schema.name if schema else "", message.log_time, message.publish_time, message.data


def read_bag(path: str, topics: Optional[Iterable[str]] = None) -> Dict[str, List[Tuple[int, object]]]:
    """{topic: [(log_time, decoded message), ...]} decoded by mcap_ros2 from the bag's own schemas."""
    from mcap_ros2.decoder import DecoderFactory
    want = list(topics) if topics else None
    out: Dict[str, List[Tuple[int, object]]] = {}
    for f in find_mcap_files(path):
        with open(f, "rb") as stream:
            from mcap.reader import make_reader
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for schema, channel, message, decoded in reader.iter_decoded_messages(topics=want, log_time_order=True):
                out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def _decode_joint_states(datas: List[bytes]):
    """Vectorised decode of JointState messages: (stamps ns, names, [position, velocity, effort] arrays).

    Messages of one length whose structural bytes (string and sequence
    lengths, names) equal the first one's share its layout and are sliced as
    columns; anything else is parsed one by one.
    """
    if not datas:
        return np.zeros(0, np.int64), [], [np.zeros((0, 0))] * 3
    marks: List[Tuple[int, int]] = []
    first = _parse_joint_state(datas[0], marks)
    names = first[3]
    L = len(datas[0])
    uniform = all(len(d) == L for d in datas)
    if uniform:
        rows = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(len(datas), L)
        idx = np.concatenate([np.arange(a, b) for a, b in marks])
        uniform = bool(np.all(rows[:, idx] == rows[0, idx]))
    if uniform:
        sec = rows[:, 4:8].copy().view("<i4").reshape(-1).astype(np.int64)
        nsec = rows[:, 8:12].copy().view("<u4").reshape(-1).astype(np.int64)
        arrays = []
        for arr, off in zip(first[4], first[5]):
            m = len(arr)
            if off < 0:
                arrays.append(np.zeros((len(datas), 0)))
            else:
                arrays.append(rows[:, off:off + 8 * m].copy().view("<f8").reshape(len(datas), m))
        return sec * 1_000_000_000 + nsec, names, arrays
    stamps, cols = [], [[], [], []]
    for d in datas:
        sec, nsec, _, nm, arrs, _, _ = _parse_joint_state(d)
        if nm != names:
            raise BagError("JointState messages on one topic carry different joint names")
        stamps.append(sec * 1_000_000_000 + nsec)
        for c, a in zip(cols, arrs):
            c.append(np.array(a))
    arrays = []
    for c in cols:
        width = max((len(a) for a in c), default=0)
        arrays.append(np.array([a if len(a) == width else np.full(width, np.nan) for a in c]).reshape(len(c), width))
    return np.asarray(stamps, np.int64), names, arrays


def _params_from_manifest(manifest: Dict[str, str]) -> Tuple[Dict, Dict]:
    def load(key):
        try:
            return json.loads(manifest.get(key, "{}") or "{}")
        except ValueError:
            return {}
    return load("params.blfanbg_sim"), load("params.blfanbg_controller")


def result_from_bag(path: str):
    """A :class:`~blfanbg_ros.core.simulation.SimResult` rebuilt from a bag, so ``metrics.run_metrics`` works on it.

    Rows are the sim instants present on every needed topic (by header
    stamp).  f_true = f_ext - (tau - tau_s) from the disturbance and torque
    topics; dt, scenario, controller and torque limits come from the
    manifest (dt falls back to the median stamp step, limits to +-inf).
    ``extra`` holds ddq_d, dy_min, dy_max, e2, the parameters and the manifest.
    """
    from blfanbg_ros.core.simulation import SimResult
    needed = [T.JOINT_STATES, T.DISTURBANCE, T.REFERENCE, T.BOUNDS_LOWER, T.BOUNDS_UPPER, T.ERROR, T.GAINS,
              T.NETWORK, T.TORQUE]
    raw: Dict[str, List[bytes]] = {t: [] for t in needed}
    for topic, msgtype, _, _, data in iter_raw(path, needed):
        raw[topic].append(data)
    missing = [t for t in needed if not raw[t]]
    if missing:
        raise BagError(f"{path}: no messages on {', '.join(missing)}; cannot rebuild the run")
    dec = {}
    joints = None
    for t in needed:
        stamps, names, arrays = _decode_joint_states(raw[t])
        raw[t] = []
        if joints is None:
            joints = names
        elif names != joints:
            raise BagError(f"{path}: {t} names joints {names}, {T.JOINT_STATES} names {joints}")
        _, first = np.unique(stamps, return_index=True)
        dec[t] = (stamps[first], [a[first] if a.size else a for a in arrays])
    common = dec[needed[0]][0]
    for t in needed[1:]:
        common = np.intersect1d(common, dec[t][0], assume_unique=True)
    n = len(joints)

    def col(topic, i):
        stamps, arrays = dec[topic]
        a = arrays[i]
        if a.shape[1] == 0:
            return np.zeros((len(common), n))
        return a[np.searchsorted(stamps, common)]

    manifest = read_manifest(path)
    sim_p, ctrl_p = _params_from_manifest(manifest)
    t = common.astype(np.float64) / 1e9
    dt = sim_p.get("dt") or ctrl_p.get("dt")
    if not dt:
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    elif len(common):
        # the nodes stamp t_k = k*dt; rebuild exactly that float when the stamps sit on the grid
        k = np.rint(common / (dt * 1e9))
        if np.all(np.abs(k * dt * 1e9 - common) <= 1.0):
            t = k * dt
    tau_min = np.asarray(sim_p.get("torque.min") or ctrl_p.get("torque.min") or [-np.inf] * n, dtype=float)
    tau_max = np.asarray(sim_p.get("torque.max") or ctrl_p.get("torque.max") or [np.inf] * n, dtype=float)
    tau, tau_sat = col(T.TORQUE, 0), col(T.TORQUE, 2)
    f_ext = col(T.DISTURBANCE, 2)
    extra = {"ddq_d": col(T.REFERENCE, 2), "dy_min": col(T.BOUNDS_LOWER, 1), "dy_max": col(T.BOUNDS_UPPER, 1),
             "e2": col(T.ERROR, 2), "f_ext": f_ext, "params": {"blfanbg_sim": sim_p, "blfanbg_controller": ctrl_p},
             "manifest": manifest, "bag": os.path.abspath(path)}
    scenario = manifest.get("scenario") or os.path.basename(os.path.abspath(path).rstrip(os.sep))
    controller = manifest.get("controller") or str(ctrl_p.get("controller.type", "unknown"))
    return SimResult(
        scenario=scenario, controller=controller, joints=list(joints), dt=float(dt), t=t,
        q=col(T.JOINT_STATES, 0), dq=col(T.JOINT_STATES, 1), q_d=col(T.REFERENCE, 0), dq_d=col(T.REFERENCE, 1),
        y_min=col(T.BOUNDS_LOWER, 0), y_max=col(T.BOUNDS_UPPER, 0), tau=tau, tau_sat=tau_sat,
        dk1=col(T.GAINS, 0), dk2=col(T.GAINS, 1), zeta=col(T.GAINS, 2), f_hat=col(T.NETWORK, 2),
        f_true=f_ext - (tau - tau_sat), tau_min=tau_min, tau_max=tau_max, extra=extra)


# ------------------------------------------------------------------------ info


def bag_info(path: str) -> Dict:
    """Summary like ``ros2 bag info``: metadata.yaml when present, else the MCAP summary."""
    files = find_mcap_files(path)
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
        except Exception as exc:  # noqa: BLE001
            raise BagError(f"{file_path}: no readable summary ({exc}); run `blfanbg bag recover`") from None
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


# ---------------------------------------------------------------------- recover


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
