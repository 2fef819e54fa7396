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
    p.add_argument("--montecarlo", metavar="RESULTS", help="add the Monte Carlo robustness section from a results "
                   "directory of blfanbg sweep (config/sweeps/montecarlo_table5.yaml; docs/montecarlo.md). Not run "
                   "by default: 1,000 draws x 4 controllers cost minutes, and a draw count that fits the report's "
                   "60 s is too few for the quantiles it prints")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: all cores)")


def run(args) -> int:
    from blfanbg_ros.core.schema import ParameterError
    from blfanbg_ros.paper.report import run_all, write_report
    if not 10 <= args.dpi <= 2400:
        raise ParameterError(f"--dpi: {args.dpi}, rule: must be in [10, 2400]")
    montecarlo = None
    if args.montecarlo:  # read (and refused if unusable) before any run starts
        from blfanbg_ros.study.summary import summarize
        montecarlo = summarize(args.montecarlo)
    t0 = time.perf_counter()
    specs, metrics, series, walls = run_all(args.duration, args.jobs, progress=True)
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
    path = write_report(args.out, args.duration, metrics, series, walls, wall, args.jobs,
                        fmt=args.fig_format, dpi=args.dpi, sensitivity=sens, noise=noise,
                        montecarlo=montecarlo)
    print(f"wrote {path} ({len(specs)} runs, {wall:.1f} s wall on {args.jobs} process(es){extra})")
    return 0
