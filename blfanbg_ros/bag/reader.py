"""Reading a bag: its files, raw and decoded messages, the manifest, and the run rebuilt as a SimResult."""

from __future__ import annotations

import os
import struct
from typing import Dict, Iterable, Iterator, List, Optional, Tuple

import numpy as np

from blfanbg_ros.bag.cdr import _decode_joint_states
from blfanbg_ros.bag.errors import BagError
from blfanbg_ros.bag.integrity import (OP_CHUNK, OP_MESSAGE, FileCheck, RecordOverrun, check_bag, iter_records,
                                      open_chunk, parse_chunk_head)
from blfanbg_ros.bag.manifest import CUSTOM_DATA_NAME, MANIFEST_NAME, _params_from_manifest, custom_data_of
from blfanbg_ros.bag.metadata import read_metadata_yaml
from blfanbg_ros.core import topics as T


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


def _iter_chunks_fast(stream, summary, want_ids):
    """Messages of an indexed file, chunk by chunk in file order, parsed with struct (no per-record objects)."""
    hdr = struct.Struct("<HIQQ")
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if want_ids is not None and ci.message_index_offsets and not (set(ci.message_index_offsets) & want_ids):
            continue
        stream.seek(ci.chunk_start_offset)
        rec = stream.read(ci.chunk_length)
        if len(rec) != ci.chunk_length or rec[0] != OP_CHUNK:
            raise BagError("chunk index points at no chunk; the file is damaged (try `blfanbg bag recover`)")
        try:
            buf = open_chunk(rec, parse_chunk_head(rec, 9, len(rec)))
            for op, body, stop in iter_records(buf, 0, len(buf)):
                if op == OP_MESSAGE:
                    cid, seq, log, pub = hdr.unpack_from(buf, body)
                    if want_ids is None or cid in want_ids:
                        yield cid, log, pub, buf[body + 22:stop]
        except (ValueError, struct.error, RecordOverrun) as exc:
            raise BagError(f"the chunk at byte {ci.chunk_start_offset} is damaged ({exc or type(exc).__name__}); "
                           "run `blfanbg bag recover`") from None


def verify_bag(path: str) -> List[FileCheck]:
    """:func:`~blfanbg_ros.bag.integrity.check_bag` on the bag's files: BagDamagedError on any damage."""
    return check_bag(path, find_mcap_files(path))


def iter_raw(path: str, topics: Optional[Iterable[str]] = None,
             verify: bool = True) -> Iterator[Tuple[str, str, int, int, bytes]]:
    """(topic, type, log_time, publish_time, cdr bytes) in file order.

    With ``verify`` (the default) the bag is checked first (:func:`verify_bag`): a damaged bag raises
    BagDamagedError before any message is yielded, never a raw ``mcap`` exception.
    """
    want = set(topics) if topics else None
    if verify:
        verify_bag(path)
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
            for schema, channel, message in _library_messages(stream, f, want, log_time_order=False):
                yield channel.topic, schema.name if schema else "", message.log_time, message.publish_time, message.data


def _library_messages(stream, file_path: str, topics: Optional[Iterable[str]], log_time_order: bool):
    """(schema, channel, message) from the mcap library's reader; its exceptions become one-line BagErrors."""
    from mcap.exceptions import McapError
    try:
        yield from _reader(stream).iter_messages(topics=list(topics) if topics else None,
                                                 log_time_order=log_time_order)
    except (McapError, ValueError, struct.error, EOFError, OverflowError, KeyError, IndexError) as exc:
        raise BagError(f"{file_path}: cannot read messages ({type(exc).__name__}); the bag is damaged: "
                       f"run `blfanbg bag recover {os.path.dirname(file_path) or '.'}`") from None


def iter_in_log_time_order(path: str, topics: Optional[Iterable[str]] = None) -> Iterator[Tuple[str, int, bytes]]:
    """(topic, log_time, cdr bytes) of each file of a bag in log_time order (check it first: verify_bag)."""
    for f in find_mcap_files(path):
        with open(f, "rb") as stream:
            for _, channel, message in _library_messages(stream, f, topics, log_time_order=True):
                yield channel.topic, message.log_time, message.data


def read_bag(path: str, topics: Optional[Iterable[str]] = None) -> Dict[str, List[Tuple[int, object]]]:
    """{topic: [(log_time, decoded message), ...]} decoded by mcap_ros2 from the bag's own schemas.

    An independent decoder for checking our own CDR, so it needs the test requirements (mcap-ros2-support).
    """
    try:
        from mcap_ros2.decoder import DecoderFactory
    except ImportError:
        raise BagError("read_bag: needs mcap-ros2-support (requirements-dev.txt), rule: an independent "
                       "decoder is a test dependency; the package's own readers are iter_raw and "
                       "result_from_bag") from None
    want = list(topics) if topics else None
    out: Dict[str, List[Tuple[int, object]]] = {}
    verify_bag(path)
    for f in find_mcap_files(path):
        with open(f, "rb") as stream:
            from mcap.reader import make_reader
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for schema, channel, message, decoded in reader.iter_decoded_messages(topics=want, log_time_order=True):
                out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def bag_custom_data(path: str) -> Dict[str, str]:
    """A bag's custom_data: metadata.yaml's when the bag (a directory) has a readable one, else what its file
    records hold (the rosbag2 record of a closed file, else its newest ``CUSTOM_DATA_NAME`` record; {} if none)."""
    if os.path.isdir(path) and os.path.isfile(os.path.join(path, "metadata.yaml")):
        return dict(read_metadata_yaml(path).get("custom_data") or {})
    newest: Dict[str, str] = {}
    for f in find_mcap_files(path):
        with open(f, "rb") as stream:
            try:
                for rec in _reader(stream).iter_metadata():
                    if rec.name == "rosbag2":
                        return custom_data_of(rec) or {}
                    if rec.name == CUSTOM_DATA_NAME:
                        newest = custom_data_of(rec)
            except Exception as exc:  # noqa: BLE001 - a bag without a summary: scan it
                raise BagError(f"{f}: cannot read metadata ({exc}); run `blfanbg bag recover {path}`") from None
    return newest


def decimation_of(custom: Dict[str, str]) -> int:
    """``blfanbg.decimation`` of a bag's custom_data (1 when absent), refused in one line when it is no count."""
    text = custom.get("blfanbg.decimation", "1") or "1"
    try:
        every = int(text)
    except ValueError:
        every = 0
    if every < 1:
        raise BagError(f"custom_data blfanbg.decimation is {text!r}, rule: a whole number of periods >= 1")
    return every


def result_from_bag(path: str):
    """A :class:`~blfanbg_ros.core.simulation.SimResult` rebuilt from a bag, so ``metrics.run_metrics`` works on it.

    Rows are the sim instants present on every needed topic (by header
    stamp).  f_true = f_ext - (tau - tau_s) from the disturbance and torque
    topics; dt, scenario, controller and torque limits come from the
    manifest (dt falls back to the median stamp step, limits to +-inf); the
    result's dt is the series' spacing, dt times ``blfanbg.decimation``.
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
    dt_from_manifest = bool(dt)
    if not dt:
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    elif len(common):
        # the nodes stamp t_k = k*dt; rebuild exactly that float when the stamps sit on the grid
        k = np.rint(common / (dt * 1e9))
        if np.all(np.abs(k * dt * 1e9 - common) <= 1.0):
            t = k * dt
    # the series' spacing: a decimated offline bag (simulate --bag-every N) holds every N-th period, and the
    # metrics' windows (the jitter's moving average) and the run's duration count samples of this spacing; a dt
    # from the stamps (no manifest) is that spacing already
    if dt_from_manifest:
        dt = float(dt) * decimation_of(bag_custom_data(path))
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
