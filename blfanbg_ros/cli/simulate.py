"""``blfanbg simulate CONFIG.yaml``: one offline run, a metrics table, optional JSON/plot/bag."""

from __future__ import annotations

import json
import os
import time

from blfanbg_ros.core.metrics import run_metrics, table_and_note
from blfanbg_ros.core.schema import ParameterError, check_output_dir, check_output_file
from blfanbg_ros.core.simulation import load_scenario, simulate


def add_arguments(p) -> None:
    p.add_argument("config", help="ROS 2 params file (config/*.yaml)")
    p.add_argument("--controller", help="override controller.type (blf_anbg, blf_gss, blf_error_gain, "
                                        "blf_rate_gain, backstepping, smc, pd_gravity)")
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    p.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    p.add_argument("--plot", metavar="FILE", help="write the run's figure: tracking, error, gains and torque per joint (.png or .pdf)")
    p.add_argument("--format", choices=("png", "pdf"), dest="fig_format",
                   help="with --plot: figure format (default: from FILE's extension, else png)")
    p.add_argument("--dpi", type=int, default=None, help="with --plot: PNG resolution (default 300)")
    p.add_argument("--bag", metavar="DIR", help="write the run as a rosbag2 MCAP bag (same topics as a ROS run)")
    p.add_argument("--bag-every", type=int, default=None, metavar="N",
                   help="with --bag: record every N-th period (default 1, every period)")
    p.add_argument("--bag-compression", choices=("zstd", "lz4", "none"), default=None,
                   help="with --bag: chunk compression (default zstd)")


def check_bag_dir(name: str, path: str) -> None:
    """A bag directory the run will create or fill (``--bag``, bringup's ``--record``): checked before the run,
    not found out after it."""
    rule = "must be a new or empty directory that can be created"
    check_output_dir(name, path, rule)  # first: it refuses "", which abspath would make the current directory
    path = os.path.abspath(path)
    from blfanbg_ros.bag.outputs import holds_bag
    if holds_bag(path):
        raise ParameterError(f"{name}: {path} already holds a bag, rule: {rule}")


def check_figure_options(path, fmt, dpi) -> None:
    """--format agrees with the figure file's extension, and --dpi is sane: one line, before the run."""
    ext = os.path.splitext(path or "")[1].lower().lstrip(".")
    if path and ext and ext not in ("png", "pdf"):  # the figure would be a PNG or a PDF under another name
        raise ParameterError(f"--plot: {path} is .{ext}, rule: a .png or .pdf file (or no extension, with --format)")
    if path and fmt and ext in ("png", "pdf") and ext != fmt:
        raise ParameterError(f"--format: {fmt} but --plot {path} is .{ext}, rule: must agree with the extension")
    if not 10 <= dpi <= 2400:
        raise ParameterError(f"--dpi: {dpi}, rule: must be in [10, 2400]")


def check_outputs(args) -> None:
    """Every output the run writes can be written: one line naming the option, before anything runs."""
    for name, path in (("--json", args.json), ("--plot", args.plot)):
        check_output_file(name, path)
    check_figure_options(args.plot, args.fig_format, args.dpi)
    if args.bag is not None:  # given: "" is refused, not dropped
        check_bag_dir("--bag", args.bag)


def check_option_pairs(args) -> None:
    """An option that only shapes another output (--bag-every of --bag, --format of --plot) is refused without it:
    it would do nothing, silently."""
    for option, value, needs, given in (("--bag-every", args.bag_every, "--bag", args.bag is not None),
                                        ("--bag-compression", args.bag_compression, "--bag", args.bag is not None),
                                        ("--format", args.fig_format, "--plot", args.plot),
                                        ("--dpi", args.dpi, "--plot", args.plot)):
        if value is not None and not given:
            raise ParameterError(f"{option}: {value} without {needs}, rule: goes with {needs}")
    if args.bag_every is not None and args.bag_every < 1:
        raise ParameterError(f"--bag-every: {args.bag_every}, rule: must be >= 1")
    args.bag_every = 1 if args.bag_every is None else args.bag_every
    args.bag_compression = args.bag_compression or "zstd"
    args.dpi = 300 if args.dpi is None else args.dpi


def run(args) -> int:
    check_option_pairs(args)
    check_outputs(args)
    overrides = {"controller": {"controller.type": args.controller}} if args.controller else None
    scenario = load_scenario(args.config, overrides)
    t0 = time.perf_counter()
    if scenario.sim["plant.backend"] == "builtin":
        result = simulate(scenario, duration=args.duration, progress=True)
    else:  # a plant outside the compiled loop (MuJoCo): the same closed loop, one period at a time
        from blfanbg_ros.plants.closed_loop import simulate_stepwise
        result = simulate_stepwise(scenario, duration=args.duration)
    wall = time.perf_counter() - t0
    c = scenario.controller
    metrics = run_metrics(result, c["metrics.steady_start"], c["metrics.jitter_window"])
    print(table_and_note(metrics, result.t, c["metrics.steady_start"]))
    steps = len(result.t)
    print(f"{steps} steps in {wall:.2f} s wall ({1e6 * wall / steps:.1f} us/step; the paper's period is "
          f"{1e6 * result.dt:g} us)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as stream:
            json.dump(metrics.as_dict(), stream, indent=2)
    if args.plot:
        from blfanbg_ros.paper.plotting import plot_run
        plot_run(result, args.plot, fmt=args.fig_format, dpi=args.dpi)
    if args.bag is not None:
        from blfanbg_ros.bag import write_result_bag
        write_result_bag(result, scenario, args.bag, compression=args.bag_compression, every=args.bag_every)
    return 0
