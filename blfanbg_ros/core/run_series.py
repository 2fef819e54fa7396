"""Per-step series the nodes write at exit, and their merge into a SimResult (no ROS).

``blfanbg bringup`` gives each node ``output.series:=FILE.npz``.  The
simulator writes what it applied and measured per step k (q, dq, tau_s,
f_ext); the controller what it computed for the state of step k (q_d, ...,
f_hat).  :func:`merge_series` joins them on k into the
:class:`~blfanbg_ros.core.simulation.SimResult` ``blfanbg simulate`` would have
returned, so :func:`~blfanbg_ros.core.metrics.run_metrics` gives the same table.

In lockstep every simulator step has the controller row of the same k, and
the result is identical to ``simulate``.  In realtime mode a step may run on a
held torque; it is joined with the latest controller row at or before it
(zero-order hold of the controller's diagnostics), so the metrics are those of
the run that happened, with that approximation for q_d, bounds and f_hat.
"""

from __future__ import annotations

import json
import os
from array import array
from typing import Dict, Optional, Sequence

import numpy as np

from blfanbg_ros.core.simulation import SimResult

SIM_COLUMNS = ("q", "dq", "tau_s", "f_ext")
CONTROLLER_COLUMNS = ("q_d", "dq_d", "ddq_d", "y_min", "dy_min", "y_max", "dy_max", "tau", "tau_sat", "e2", "dk1", "dk2",
                      "zeta", "f_hat")


class SeriesError(ValueError):
    """A series file is missing, unreadable or does not fit the other one."""


class SeriesBuffer:
    """Append-only per-step columns of n floats each, plus the step index k."""

    def __init__(self, columns: Sequence[str], n: int) -> None:
        self.n = n
        self.k = array("q")
        self.columns: Dict[str, array] = {name: array("d") for name in columns}

    def __len__(self) -> int:
        return len(self.k)

    def save(self, path: str, meta: Dict) -> None:
        """Write ``path`` (.npz) atomically: a reader never sees half a file."""
        arrays = {name: np.frombuffer(col, dtype=float).reshape(-1, self.n) if len(col) else np.zeros((0, self.n))
                  for name, col in self.columns.items()}
        arrays["k"] = np.frombuffer(self.k, dtype=np.int64) if len(self.k) else np.zeros(0, dtype=np.int64)
        arrays["meta"] = np.array(json.dumps(meta))
        tmp = path + ".part.npz"
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        np.savez(tmp, **arrays)
        os.replace(tmp, path)


def load_series(path: str) -> Dict:
    """Read a file :meth:`SeriesBuffer.save` wrote; ``meta`` comes back as a dict."""
    if not os.path.exists(path):
        raise SeriesError(f"{path}: no series file (did the node exit cleanly?)")
    try:
        with np.load(path) as data:
            out = {name: data[name] for name in data.files}
    except (OSError, ValueError) as exc:
        raise SeriesError(f"{path}: unreadable series file: {exc}") from None
    out["meta"] = json.loads(str(out["meta"]))
    return out


def merge_series(sim: Dict, controller: Dict, scenario: str, dt: Optional[float] = None) -> SimResult:
    """Join the two nodes' series on the step index into a SimResult."""
    ks = sim["k"]
    kc = controller["k"]
    if len(ks) == 0:
        raise SeriesError("the simulator recorded no step")
    if len(kc) == 0:
        raise SeriesError("the controller recorded no step")
    sim_meta, ctrl_meta = sim["meta"], controller["meta"]
    joints = list(sim_meta["joints"])
    if list(ctrl_meta["joints"]) != joints:
        raise SeriesError(f"joints differ: blfanbg_sim has {joints}, blfanbg_controller {ctrl_meta['joints']}")
    dt = float(sim_meta["dt"]) if dt is None else dt
    order = np.argsort(kc, kind="stable")
    kc_sorted = kc[order]
    # latest controller row at or before each simulator step (exact match in lockstep)
    idx = np.searchsorted(kc_sorted, ks, side="right") - 1
    idx = order[np.clip(idx, 0, len(kc) - 1)]
    c = {name: controller[name][idx] for name in CONTROLLER_COLUMNS}
    tau_s = sim["tau_s"]
    f_true = sim["f_ext"] - (c["tau"] - tau_s)   # plant.lumped_disturbance, elementwise
    t = ks.astype(float) * dt
    return SimResult(
        scenario=scenario, controller=str(ctrl_meta["controller"]), joints=joints, dt=dt, t=t,
        q=sim["q"], dq=sim["dq"], q_d=c["q_d"], dq_d=c["dq_d"], y_min=c["y_min"], y_max=c["y_max"],
        tau=c["tau"], tau_sat=tau_s, dk1=c["dk1"], dk2=c["dk2"], zeta=c["zeta"], f_hat=c["f_hat"], f_true=f_true,
        e2=c["e2"], ddq_d=c["ddq_d"], dy_min=c["dy_min"], dy_max=c["dy_max"],
        tau_min=np.asarray(sim_meta["tau_min"], dtype=float), tau_max=np.asarray(sim_meta["tau_max"], dtype=float),
        extra={"exact_join": bool(np.array_equal(kc[idx], ks)), "sim_meta": sim_meta, "controller_meta": ctrl_meta})
