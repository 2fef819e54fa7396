"""``blfanbg sweep summary RESULTS``: per controller, the distribution over a sweep's points of the steady
error band and of the barrier margin (a table of quantiles and a box-plot figure), and, when the results
hold BLF-ANBG and BLF-GSS over the same draws, whether the network helps on average.

Made for the Monte Carlo spec (config/sweeps/montecarlo_table5.yaml, docs/montecarlo.md) but reads any
results directory.  Each point is reduced to its worst joint (the largest band, the smallest margin);
points that raised or went non-finite are counted, not measured.  Draws are paired across controllers by
their swept values (every ``axis.*`` column): the spec's draws are the same for every controller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from blfanbg_ros.study.errors import ResultsError
from blfanbg_ros.study.run import OK
from blfanbg_ros.study.store import read_results

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
# metric -> how a point's joints combine (its worst joint) and what the figure calls it
METRICS = {"error_band_rad": (np.max, "steady error band, ±rad"),
           "min_margin_rad": (np.min, "barrier margin, rad")}
WITH_NETWORK, WITHOUT_NETWORK = "blf_anbg", "blf_gss"   # the same controller with and without the network


@dataclass(frozen=True)
class Distribution:
    """One controller's values of one metric over the points that ran to the end."""
    controller: str
    metric: str
    values: np.ndarray          # one per point, sorted
    failed: int                 # points recorded with an error or as non-finite
    quantiles: Tuple[float, ...]  # at QUANTILES
    mean: float
    kept_fraction: float        # of the measured points, those whose every joint kept its constraints


@dataclass(frozen=True)
class Paired:
    """BLF-ANBG against BLF-GSS on the same draws, error band."""
    pairs: int
    anbg_smaller: int           # draws where BLF-ANBG's band is the smaller
    median_ratio: float         # median over draws of band(ANBG) / band(GSS)


@dataclass(frozen=True)
class Summary:
    results: str
    points: int
    controllers: Tuple[str, ...]
    reading: Tuple[str, ...]    # the drive.reading values of the points
    dists: Dict[Tuple[str, str], Distribution]
    paired: Optional[Paired]

    def answer(self) -> str:
        """Does the network help on average?  From the band's mean and median with and without it."""
        a, g = (self.dists.get((c, "error_band_rad")) for c in (WITH_NETWORK, WITHOUT_NETWORK))
        if a is None or g is None or not len(a.values) or not len(g.values):
            return "The results hold no measured BLF-ANBG and BLF-GSS pair: nothing to say about the network."
        mean, median = a.mean < g.mean, a.quantiles[2] < g.quantiles[2]
        verdict = ("Yes" if mean and median else "No" if not mean and not median else "Mixed")
        text = (f"{verdict}: BLF-ANBG's steady error band has median {a.quantiles[2]:.3g} rad and mean {a.mean:.3g} "
                f"rad against BLF-GSS's {g.quantiles[2]:.3g} and {g.mean:.3g} rad")
        if self.paired is not None and self.paired.pairs:
            p = self.paired
            text += (f"; on the same draws it is the smaller in {p.anbg_smaller} of {p.pairs} "
                     f"({100 * p.anbg_smaller / p.pairs:.1f} %), median ratio {p.median_ratio:.3g}")
        ma, mg = (self.dists.get((c, "min_margin_rad")) for c in (WITH_NETWORK, WITHOUT_NETWORK))
        if ma is not None and mg is not None:
            text += (f". Constraints kept in {100 * ma.kept_fraction:.1f} % of draws with the network, "
                     f"{100 * mg.kept_fraction:.1f} % without")
        return text + f" (drive.reading {', '.join(self.reading)})."


def _worst(table, metric: str) -> Dict[str, Dict[tuple, float]]:
    """controller -> draw (the swept values) -> the point's worst joint; failed points as NaN."""
    reduce = METRICS[metric][0]
    axes = [c for c in table.column_names if c.startswith("axis.")]
    cols = {c: table.column(c).to_pylist() for c in ["key", "controller", "status", metric] + axes}
    by_key: Dict[str, Tuple[str, tuple, list]] = {}
    for i, key in enumerate(cols["key"]):
        point = by_key.setdefault(key, (cols["controller"][i], tuple(cols[a][i] for a in axes), []))
        point[2].append(cols[metric][i] if cols["status"][i] == OK else None)
    out: Dict[str, Dict[tuple, float]] = {}
    for c, draw, values in by_key.values():
        ok = None not in values and all(np.isfinite(values))
        out.setdefault(c, {})[draw] = float(reduce(values)) if ok else float("nan")
    return out


def summarize(results: str, keys: Optional[Sequence[str]] = None) -> Summary:
    """The summary of a results directory (``blfanbg sweep`` output), or of the points of it whose key is in
    ``keys`` (one spec's, where the directory holds more); a missing metric is one line."""
    table = read_results(results)
    if keys is not None:
        import pyarrow as pa
        import pyarrow.compute as pc
        table = table.filter(pc.is_in(table.column("key"), value_set=pa.array(list(keys), pa.string())))
        if not table.num_rows:
            raise ResultsError(f"--spec: {results} holds none of the spec's points, rule: the spec the results "
                               "were swept with")
    for m in METRICS:
        if m not in table.column_names:
            raise ResultsError(f"RESULTS: {results} has no {m} column, rule: a sweep whose spec keeps "
                               f"{' and '.join(METRICS)} (metrics:)")
    kept_by_key = dict(zip(table.column("key").to_pylist(), table.column("point_constraint_kept").to_pylist()))
    ctl_by_key = dict(zip(table.column("key").to_pylist(), table.column("controller").to_pylist()))
    dists = {}
    worst = {m: _worst(table, m) for m in METRICS}
    for m, per in worst.items():
        for c, draws in per.items():
            v = np.array(list(draws.values()))
            ok = np.sort(v[np.isfinite(v)])
            kept = [kept_by_key[k] for k in kept_by_key if ctl_by_key[k] == c and kept_by_key[k] is not None]
            dists[(c, m)] = Distribution(
                c, m, ok, int(np.sum(~np.isfinite(v))),
                tuple(float(q) for q in np.quantile(ok, QUANTILES)) if len(ok) else (float("nan"),) * len(QUANTILES),
                float(np.mean(ok)) if len(ok) else float("nan"), float(np.mean(kept)) if kept else float("nan"))
    paired = None
    band = worst["error_band_rad"]
    if WITH_NETWORK in band and WITHOUT_NETWORK in band:
        common = [d for d in band[WITH_NETWORK] if d in band[WITHOUT_NETWORK]]
        a = np.array([band[WITH_NETWORK][d] for d in common])
        g = np.array([band[WITHOUT_NETWORK][d] for d in common])
        both = np.isfinite(a) & np.isfinite(g)
        a, g = a[both], g[both]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = float(np.median(a / g)) if len(a) else float("nan")
        paired = Paired(len(a), int(np.sum(a < g)), ratio)
    controllers = tuple(dict.fromkeys(table.column("controller").to_pylist()))
    return Summary(results, len(kept_by_key), controllers, tuple(sorted(set(table.column("reading").to_pylist()))),
                   dists, paired)


def markdown(s: Summary, labels: Optional[Dict[str, str]] = None) -> List[str]:
    """The table of medians and quantiles per controller and metric, and the answer."""
    name = (labels or {}).get
    head = "| controller | metric | points | failed | q05 | q25 | median | q75 | q95 | mean | constraints kept |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for c in s.controllers:
        for m in METRICS:
            d = s.dists[(c, m)]
            lines.append(f"| {name(c, c)} | {m} | {len(d.values)} | {d.failed} | "
                         + " | ".join(f"{q:.4g}" for q in d.quantiles)
                         + f" | {d.mean:.4g} | {100 * d.kept_fraction:.1f} % |")
    return lines + ["", f"**Does the network help on average?** {s.answer()}"]


def plot_summary(s: Summary, path: str, labels: Optional[Dict[str, str]] = None, dpi: int = 300) -> str:
    """Box plots per controller (box 25-75 %, line the median, whiskers 5-95 %), band above, margin below with
    the constraint (margin 0) drawn; sized for a paper column."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    name = (labels or {}).get
    with matplotlib.rc_context({"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "xtick.labelsize": 8,
                                "ytick.labelsize": 8, "axes.grid": True, "grid.alpha": 0.35,
                                "grid.linewidth": 0.4, "axes.linewidth": 0.6}):
        fig = Figure(figsize=(3.5, 3.6), layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(2, 1, sharex=True)
        ticks = [name(c, c) for c in s.controllers]
        for ax, m in zip(axes, METRICS):
            data = [s.dists[(c, m)].values for c in s.controllers]
            ax.boxplot([d if len(d) else [np.nan] for d in data], whis=(5, 95), widths=0.55,
                       flierprops=dict(marker=".", markersize=2, alpha=0.4), medianprops=dict(color="#D55E00"))
            ax.set_ylabel(METRICS[m][1])
            if m == "error_band_rad" and all(len(d) and np.all(d > 0) for d in data):
                ax.set_yscale("log")
            if m == "min_margin_rad":
                ax.axhline(0.0, color="0.35", lw=0.8, ls="--")
        axes[-1].set_xticks(range(1, len(ticks) + 1), ticks)
        fig.suptitle(f"{s.points} points, worst joint of each; drive.reading {', '.join(s.reading)}", fontsize=8)
        fig.savefig(path, dpi=dpi)
    return path
