"""``blfanbg sweep SPEC.yaml --out RESULTS`` runs a parameter sweep; ``blfanbg sweep plot RESULTS ...`` draws one;
``blfanbg sweep summary RESULTS`` tabulates (and draws) each controller's distribution of error band and margin.

docs/sweep.md has the spec format, the backends, what a rerun does and the results' columns.
"""

from __future__ import annotations

import argparse
import sys

from blfanbg_ros.study.errors import ResultsError


def run_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="blfanbg sweep", description="run every point of a sweep spec offline; a "
                                "rerun with the same spec and --out runs only the points not recorded yet")
    p.add_argument("spec", metavar="SPEC.yaml", help="sweep spec (config/sweeps/*.yaml, docs/sweep.md)")
    p.add_argument("--out", required=True, metavar="RESULTS", help="results directory (Parquet parts)")
    p.add_argument("--backend", choices=("local", "dask"), default="local",
                   help="local process pool (default) or a Dask distributed scheduler")
    p.add_argument("--workers", type=int, metavar="N", help="local: worker processes (default: every core)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="dask: the scheduler's address, [tcp://]host:port")
    p.add_argument("--connect-timeout", type=float, metavar="SECONDS",
                   help="dask: how long to wait for the scheduler before giving up (default 10)")
    p.add_argument("--worker-timeout", type=float, metavar="SECONDS",
                   help="dask: how long the cluster may have no worker at all before the sweep stops (default 60)")
    return p


def plot_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="blfanbg sweep plot", description="heat map (--x and --y) or line plot "
                                "(--x) of a metric, with the boundary where the constraints stop holding")
    p.add_argument("results", metavar="RESULTS", help="a directory written by blfanbg sweep")
    p.add_argument("--x", required=True, metavar="AXIS", help="axis on x (axis label, e.g. drive.motor_damping)")
    p.add_argument("--y", metavar="AXIS", help="axis on y: a heat map (without: a line per controller)")
    p.add_argument("--metric", required=True, metavar="M", help="metric column, e.g. overshoot_rad")
    p.add_argument("--out", required=True, metavar="FILE.png", help="figure file (.png or .pdf)")
    p.add_argument("--controller", help="the controller to draw (needed for a heat map of several)")
    p.add_argument("--joint", help="one joint (default: all joints, reduced by --reduce)")
    p.add_argument("--reduce", choices=("max", "min", "mean"), default="max",
                   help="how joints combine into one value per point (default max)")
    p.add_argument("--where", action="append", default=[], metavar="AXIS=VALUE",
                   help="hold another swept axis at one value (repeatable)")
    p.add_argument("--curve", action="append", default=[], metavar="LABEL=X:Y,X:Y,...",
                   help="draw a labelled line through these points in axis units, e.g. a predicted limit (repeatable)")
    return p


def summary_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="blfanbg sweep summary", description="per controller, quantiles of the steady "
                                "error band and the barrier margin over a sweep's points (worst joint each), and "
                                "whether the network helps on average (BLF-ANBG vs BLF-GSS on the same draws); "
                                "docs/montecarlo.md")
    p.add_argument("results", metavar="RESULTS", help="a directory written by blfanbg sweep")
    p.add_argument("--out", metavar="FILE.png", help="also draw the box plots to this figure (.png or .pdf)")
    p.add_argument("--markdown", metavar="FILE.md", help="also write the table and the answer as Markdown")
    p.add_argument("--spec", metavar="SPEC.yaml", help="only the points of this spec (a directory a larger or "
                   "another spec also wrote into holds more)")
    return p


def add_arguments(p) -> None:
    p.add_argument("args", nargs=argparse.REMAINDER,
                   metavar="SPEC.yaml --out RESULTS | plot RESULTS ... | summary RESULTS ...",
                   help="a sweep (see blfanbg sweep SPEC -h), plot (see blfanbg sweep plot -h) or summary "
                        "(see blfanbg sweep summary -h)")
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = "\n".join(f.format_help() for f in (run_parser(), plot_parser(), summary_parser()))


def run(args) -> int:
    argv = list(args.args)
    if argv[:1] == ["plot"]:
        return plot(plot_parser().parse_args(argv[1:]))
    if argv[:1] == ["summary"]:
        return summary(summary_parser().parse_args(argv[1:]))
    return sweep(run_parser().parse_args(argv))


def summary(a) -> int:
    from blfanbg_ros.core.schema import check_figure_file, check_output_file
    from blfanbg_ros.paper.report import LABELS
    check_output_file("--markdown", a.markdown)
    check_figure_file("--out", a.out)
    from blfanbg_ros.study.summary import markdown, plot_summary, summarize
    keys = None
    if a.spec:
        from blfanbg_ros.study.points import expand
        from blfanbg_ros.study.spec import load_spec
        keys = [p.key for p in expand(load_spec(a.spec))]
    s = summarize(a.results, keys)
    lines = markdown(s, LABELS)
    print(f"{s.results}: {s.points} points, controllers {', '.join(s.controllers)}")
    print("\n".join(lines))
    if a.markdown:
        with open(a.markdown, "w", encoding="utf-8") as stream:
            stream.write("\n".join(lines) + "\n")
    if a.out:
        print(f"wrote {plot_summary(s, a.out, LABELS)}", file=sys.stderr)
    return 0


def sweep(a) -> int:
    from blfanbg_ros.study.backends import make_backend
    from blfanbg_ros.study.sweep import run_sweep
    import signal
    backend = make_backend(a.backend, a.scheduler, a.workers, a.connect_timeout, a.worker_timeout)

    def on_sigterm(signum, frame):  # timeout's, systemd's, CI's stop: the same clean stop as Ctrl-C
        raise KeyboardInterrupt
    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        s = run_sweep(a.spec, a.out, backend)
    except KeyboardInterrupt:  # the workers are stopped (study.backends); what finished is in the journal
        print(f"blfanbg sweep: interrupted; the points that finished are in {a.out}: the same command runs the rest",
              file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f"{s.out}: {s.points} points ({s.skipped} were there, {s.ran} run now: {s.errors} with an error, "
          f"{s.nonfinite} non-finite)")
    print(f"throughput: {s.throughput()}")
    return 0


def plot(a) -> int:
    from blfanbg_ros.core.schema import check_figure_file
    from blfanbg_ros.study.plot import plot_results
    check_figure_file("--out", a.out)
    where = {}
    for item in a.where:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ResultsError(f"--where: {item!r}, rule: AXIS=VALUE")
        where[name] = value
    curves = {}
    for item in a.curve:
        name, sep, points = item.rpartition("=")  # the label may hold "="
        try:
            xy = [tuple(float(v) for v in pt.split(":")) for pt in points.split(",")]
        except ValueError:
            xy = []
        if not sep or not name or len(xy) < 2 or any(len(pt) != 2 for pt in xy):
            raise ResultsError(f"--curve: {item!r}, rule: LABEL=X:Y,X:Y,... with two or more points")
        curves[name] = xy
    drawn = plot_results(a.results, a.x, a.metric, a.out, y=a.y, controller=a.controller, joint=a.joint,
                        reduce=a.reduce, where=where, curves=curves)
    print(f"wrote {drawn.path}", file=sys.stderr)
    return 0
