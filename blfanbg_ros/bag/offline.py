"""Result bags of an offline run: a SimResult written as the bag a ROS run of it records."""

from __future__ import annotations

from typing import Dict, List, Tuple

import numpy as np

from blfanbg_ros.bag.cdr import _Block, _joint_state_layout, encode_clock, encode_float64_multi_array
from blfanbg_ros.bag.errors import BagError
from blfanbg_ros.bag.manifest import build_manifest, manifest_custom_data
from blfanbg_ros.bag.writer import BagWriter
from blfanbg_ros.core import topics as T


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
    custom = manifest_custom_data({**manifest, "controller": result.controller, "scenario": result.scenario})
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
