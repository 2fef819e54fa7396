"""``blfanbg report DIR [--out OUT]``: the metrics table (and figures) recomputed from a bag alone.

The output directory is created and proven writable before the bag is read; the bag is checked
(CRCs, counts) before it is used; the figure's name, taken from the bag's manifest, is made safe and
kept inside ``--out`` (``bag/outputs.py``).  A bag that lacks steps of its run (``bag/completeness.py``)
is refused with one line per topic and exit status 1, before any metric is printed.
"""

from __future__ import annotations

import importlib
import json
import os
import sys


def add_arguments(p) -> None:
    p.add_argument("bag", help="bag directory (recorded by blfanbg bringup --record or simulate --bag)")
    p.add_argument("--out", metavar="DIR", help="write DIR/metrics.json and the figure there")
    p.add_argument("--format", choices=("png", "pdf"), default="png", dest="fig_format",
                   help="with --out: figure format, png (at --dpi) or pdf (default png)")
    p.add_argument("--dpi", type=int, default=300, help="with --out: PNG resolution (default 300)")
    p.add_argument("--steady-start", type=float, help="override metrics.steady_start (s)")
    p.add_argument("--jitter-window", type=float, help="override metrics.jitter_window (s)")


def figure_name(result, fmt: str = "png") -> str:
    """``<scenario>_<controller>.<fmt>``, each part reduced to a safe file name (they come from the bag)."""
    from blfanbg_ros.bag.outputs import safe_name
    return f"{safe_name(result.scenario, 'run')}_{safe_name(result.controller, 'controller')}.{fmt}"


def run(args) -> int:
    from blfanbg_ros import bag as B
    from blfanbg_ros.bag.outputs import confined_path
    from blfanbg_ros.core.metrics import run_metrics, table_and_note
    from blfanbg_ros.core.schema import ParameterError, check_output_dir, validate_value
    if not 10 <= args.dpi <= 2400:
        print(f"blfanbg report: error: --dpi: {args.dpi}, rule: must be in [10, 2400]", file=sys.stderr)
        return 2
    for option, name in (("--steady-start", "metrics.steady_start"), ("--jitter-window", "metrics.jitter_window")):
        value = getattr(args, name.split(".")[1])
        if value is not None:
            try:  # the parameter's own rules, from the one schema
                validate_value(name, value, None)
            except ParameterError as exc:
                print(f"blfanbg report: error: {option}: {exc}", file=sys.stderr)
                return 2
    if args.out is not None:
        try:  # before the bag is read; the directory is made when the first file is written
            check_output_dir("--out", args.out)
        except ParameterError as exc:
            print(f"blfanbg report: error: {exc}", file=sys.stderr)
            return 2
    try:
        result = B.result_from_bag(args.bag)
    except B.BagError as exc:
        print(f"blfanbg report: error: {exc}", file=sys.stderr)
        return 2
    from blfanbg_ros.bag.completeness import recording_gaps
    try:
        gaps = recording_gaps(args.bag, verify=False)  # verified just now by result_from_bag
    except B.BagError as exc:  # no metadata.yaml (a file whose recorder died): recover rebuilds it
        print(f"blfanbg report: error: {exc}; `blfanbg bag recover {args.bag}` rebuilds it", file=sys.stderr)
        return 2
    if gaps:  # metrics over a bag that lacks steps would differ from the run's own, silently
        for gap in gaps:
            print(f"blfanbg report: error: {args.bag}: {gap}", file=sys.stderr)
        return 1
    ctrl = result.extra.get("params", {}).get("blfanbg_controller", {})
    steady = args.steady_start if args.steady_start is not None else ctrl.get("metrics.steady_start", 2.0)
    window = args.jitter_window if args.jitter_window is not None else ctrl.get("metrics.jitter_window", 0.05)
    if not result.extra.get("manifest"):
        print("blfanbg report: note: the bag has no run manifest; dt from the stamps, no torque limits "
              "(saturated fraction is 0)", file=sys.stderr)
    metrics = run_metrics(result, steady, window)
    print(table_and_note(metrics, result.t, steady))
    if args.out is None:
        return 0
    try:
        os.makedirs(args.out, exist_ok=True)
        path = confined_path(args.out, "metrics.json")
        png = confined_path(args.out, figure_name(result, args.fig_format))
        with open(path, "w", encoding="utf-8") as stream:
            json.dump(metrics.as_dict(), stream, indent=2)
    except (B.BagError, OSError) as exc:
        print(f"blfanbg report: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}", file=sys.stderr)
    try:
        plotting = importlib.import_module("blfanbg_ros.paper.plotting")
    except ModuleNotFoundError as exc:
        if exc.name != "blfanbg_ros.paper.plotting":
            raise
        print("blfanbg report: note: figures skipped (blfanbg_ros.paper.plotting is not available yet)",
              file=sys.stderr)
        return 0
    plotting.plot_run(result, png, fmt=args.fig_format, dpi=args.dpi)
    print(f"wrote {png}", file=sys.stderr)
    return 0
