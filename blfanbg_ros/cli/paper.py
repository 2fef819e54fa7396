"""``blfanbg paper [--out DIR]``: rerun Section 5, write report.md, results.json and figures."""

from __future__ import annotations

import os
import time


def add_arguments(p) -> None:
    p.add_argument("--out", default="paper_out", help="output directory (default paper_out)")
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default 10)")
    p.add_argument("--format", choices=("png", "pdf"), default="png", dest="fig_format",
                   help="figure format: png (raster at --dpi) or pdf (vector); default png")
    p.add_argument("--dpi", type=int, default=300, help="PNG resolution in dots per inch (default 300)")
    p.add_argument("--sensitivity", choices=("off", "quick", "full"), default="quick",
                   help="the drive-reading sensitivity section (readings table, flip bracket, damping x torque "
                        "maps): off, quick (short runs, coarse grids; default) or full (runs of --duration, "
                        "finer grids); docs/sensitivity.md")
    p.add_argument("--noise", choices=("on", "off"), default="on",
                   help="the sensor-noise section: Table 3's jitter runs again with motor encoders and a differenced "
                        "velocity, under both feasible drive readings (default on)")
    p.add_argument("--montecarlo", metavar="RESULTS", help="the Monte Carlo robustness section from a results "
                   "directory of blfanbg sweep config/sweeps/montecarlo_table5.yaml (the full 1,000 draws; "
                   "docs/montecarlo.md) instead of the report's own first --montecarlo-draws draws")
    p.add_argument("--montecarlo-draws", type=int, default=None, metavar="N",
                   help="without --montecarlo: run the first N draws of config/sweeps/montecarlo_table5.yaml "
                        "(x 4 controllers) for the section, into OUT/montecarlo_results (default 50; 0 leaves "
                        "the section out)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: all cores)")


def run(args) -> int:
    from blfanbg_ros.core.schema import ParameterError, check_output_dir
    from blfanbg_ros.paper.report import FigurePlan, run_all, write_report
    if not 10 <= args.dpi <= 2400:
        raise ParameterError(f"--dpi: {args.dpi}, rule: must be in [10, 2400]")
    if args.jobs < 1:
        raise ParameterError(f"--jobs: {args.jobs}, rule: >= 1")
    check_output_dir("--out", args.out)
    from blfanbg_ros.paper.montecarlo import DEFAULT_DRAWS, run_montecarlo
    draws = DEFAULT_DRAWS if args.montecarlo_draws is None else args.montecarlo_draws
    if draws < 0:
        raise ParameterError(f"--montecarlo-draws: {draws}, rule: >= 0 (0 leaves the section out)")
    if args.montecarlo and args.montecarlo_draws is not None:
        raise ParameterError("--montecarlo-draws: goes without --montecarlo, rule: the section shows either the "
                             "report's own draws or a results directory")
    montecarlo = None
    if args.montecarlo:  # read (and refused if unusable) before any run starts
        from blfanbg_ros.study.summary import summarize
        montecarlo = summarize(args.montecarlo)
    t0 = time.perf_counter()
    # the figures are drawn on the run workers as their runs finish (the wall below includes them)
    specs, metrics, series, walls = run_all(args.duration, args.jobs, progress=True,
                                            figures=FigurePlan(args.out, args.fig_format, args.dpi))
    wall = time.perf_counter() - t0
    sens, extra = None, ""
    if args.sensitivity != "off":
        from blfanbg_ros.paper.sensitivity import run_sensitivity
        t1 = time.perf_counter()
        sens = run_sensitivity(args.sensitivity, args.duration, args.jobs, out_dir=args.out, fmt=args.fig_format)
        extra = f"; sensitivity {args.sensitivity}: {sens.runs} runs, {time.perf_counter() - t1:.1f} s wall"
    noise = None
    if args.noise == "on":
        from blfanbg_ros.paper.noise_study import run_noise_study
        noise = run_noise_study(args.duration, args.jobs, progress=True)
        extra += f"; noise: {len(noise.runs)} runs, {noise.wall:.1f} s wall"
    if montecarlo is None and draws:
        t1 = time.perf_counter()
        montecarlo = run_montecarlo(draws, args.jobs, args.out)
        extra += f"; Monte Carlo: {montecarlo.points} points, {time.perf_counter() - t1:.1f} s wall"
    path = write_report(args.out, args.duration, metrics, series, walls, wall, args.jobs,
                        fmt=args.fig_format, dpi=args.dpi, sensitivity=sens, noise=noise,
                        montecarlo=montecarlo)
    print(f"wrote {path} ({len(specs)} runs and their figures, {wall:.1f} s wall on {args.jobs} process(es){extra})")
    return 0
