"""``blfanbg report DIR [--out OUT]``: the metrics table (and figures) recomputed from a bag alone."""

from __future__ import annotations

import importlib
import json
import os
import sys


def add_arguments(p) -> None:
    p.add_argument("bag", help="bag directory (recorded by blfanbg bringup --record or simulate --bag)")
    p.add_argument("--out", metavar="DIR", help="write DIR/metrics.json and the figure there")
    p.add_argument("--steady-start", type=float, help="override metrics.steady_start (s)")
    p.add_argument("--jitter-window", type=float, help="override metrics.jitter_window (s)")


def run(args) -> int:
    from blfanbg_ros import bag as B
    from blfanbg_ros.core.metrics import format_table, run_metrics
    try:
        result = B.result_from_bag(args.bag)
    except B.BagError as exc:
        print(f"blfanbg report: error: {exc}", file=sys.stderr)
        return 2
    ctrl = result.extra.get("params", {}).get("blfanbg_controller", {})
    steady = args.steady_start if args.steady_start is not None else ctrl.get("metrics.steady_start", 2.0)
    window = args.jitter_window if args.jitter_window is not None else ctrl.get("metrics.jitter_window", 0.05)
    if not result.extra.get("manifest"):
        print("blfanbg report: note: the bag has no run manifest; dt from the stamps, no torque limits "
              "(saturated fraction is 0)", file=sys.stderr)
    metrics = run_metrics(result, steady, window)
    print(format_table(metrics))
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        path = os.path.join(args.out, "metrics.json")
        with open(path, "w", encoding="utf-8") as stream:
            json.dump(metrics.as_dict(), stream, indent=2)
        print(f"wrote {path}", file=sys.stderr)
        try:
            plotting = importlib.import_module("blfanbg_ros.paper.plotting")
        except ModuleNotFoundError as exc:
            if exc.name != "blfanbg_ros.paper.plotting":
                raise
            print("blfanbg report: note: figures skipped (blfanbg_ros.paper.plotting is not available yet)",
                  file=sys.stderr)
        else:
            png = os.path.join(args.out, f"{result.scenario}_{result.controller}.png")
            plotting.plot_run(result, png)
            print(f"wrote {png}", file=sys.stderr)
    return 0
