"""Exact little-endian CDR for the recorded types: encode, batch-encode, parse, trim, decode.

Padding only where the next element needs alignment, zero padding bytes, no
trailing bytes; :class:`CdrTrimmer` cuts rclpy's over-long serialized bytes
to their CDR end (see :func:`cdr_end`).
"""

from __future__ import annotations

import struct
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from blfanbg_ros.bag.errors import BagError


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


def first_label_of(data) -> Optional[str]:
    """``layout.dim[0].label`` of a little-endian CDR ``std_msgs/msg/Float64MultiArray`` (None without one).

    The controller labels each command ``step:<k>``, the step of the state it answers (core/command_gate.py)."""
    if len(data) < 12 or data[1] != 1:
        return None
    n_dim, length = struct.unpack_from("<II", data, 4)
    if n_dim < 1 or length < 1 or 12 + length > len(data):
        return None
    return bytes(data[12:12 + length - 1]).decode("utf-8", "replace")


def command_step_of(data) -> Optional[int]:
    """The step k of a command labelled ``step:<k>`` (None for an unlabelled one)."""
    label = first_label_of(data)
    if label and label.startswith("step:") and label[5:].isdigit():
        return int(label[5:])
    return None


def frame_id_of(data) -> str:
    """``header.frame_id`` of a little-endian CDR message that starts with a std_msgs/Header ("" if unreadable)."""
    if len(data) < 16 or data[1] != 1:
        return ""
    (length,) = struct.unpack_from("<I", data, 12)
    if length < 1 or 16 + length > len(data):
        return ""
    return bytes(data[16:16 + length - 1]).decode("utf-8", "replace")


# types whose first field is a Header or a builtin_interfaces/Time
_STAMPED = {"sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock", "diagnostic_msgs/msg/DiagnosticArray"}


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
