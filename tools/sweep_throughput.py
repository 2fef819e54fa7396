"""The sweep throughput targets of issue 11 (docs/performance.md, *Sweep throughput*).

``python tools/sweep_throughput.py [--draws 10000] [--workers 2] [--backend local,dask,dask,local]`` runs
config/sweeps/throughput.yaml (runs of 2 s at dt = 1e-4 s, 2-DOF, BLF-ANBG) with ``--draws`` points into a
fresh temporary directory, on the local pool and on a Dask LocalCluster of ``--workers`` worker processes
(one thread each, started without MALLOC_TRIM_THRESHOLD_: study.backends.local_cluster) on this machine, one after the other, and prints each sweep's own throughput line and
the load average before and after.  Nothing is asserted: the figures are to be read, beside the load.
"""

import argparse
import os
import shutil
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from blfanbg_ros.study.backends import POINTS_PER_TASK, DaskBackend, LocalBackend, local_cluster  # noqa: E402
from blfanbg_ros.study.spec import write_variant  # noqa: E402
from blfanbg_ros.study.sweep import run_sweep  # noqa: E402

SPEC = os.path.join(ROOT, "config", "sweeps", "throughput.yaml")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--draws", type=int, default=10000, help="points (default 10000)")
    p.add_argument("--workers", type=int, default=2, help="local pool processes and Dask workers (default 2)")
    p.add_argument("--backend", default="local,dask",
                   help="comma-separated legs, each a fresh sweep: local, dask, dask1 (one point a task) "
                        "(default local,dask; local,dask,dask,local pairs them against drift)")
    a = p.parse_args()
    folder = tempfile.mkdtemp(prefix="blfanbg-throughput-")
    try:
        spec = write_variant(SPEC, folder, draws=a.draws)
        for leg, name in enumerate(a.backend.split(",")):
            print(f"{name}: load average before {os.getloadavg()}", flush=True)
            out = os.path.join(folder, f"{leg}-{name}")  # its own table: local,dask,dask,local runs four sweeps
            if name == "local":
                s = run_sweep(spec, out, LocalBackend(a.workers))
            else:
                most = 1 if name == "dask1" else POINTS_PER_TASK  # dask1: one point a task, as before session 10
                with local_cluster(a.workers) as cluster:
                    s = run_sweep(spec, out, DaskBackend(cluster.scheduler_address, max_points_per_task=most))
            print(f"{name}: throughput: {s.throughput()}", flush=True)
            print(f"{name}: load average after {os.getloadavg()}", flush=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
