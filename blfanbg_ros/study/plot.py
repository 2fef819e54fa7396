"""``blfanbg sweep plot``: a metric over one axis (a line per controller) or two (a heat map), with the
boundary where the constraints stop holding (``point_constraint_kept`` flips) drawn on it.

Sized for a paper column (3.5 in wide, 8 pt text, 300 dpi).  Matplotlib, Agg backend.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np

from blfanbg_ros.study.errors import ResultsError
from blfanbg_ros.study.store import read_results

REDUCE = {"max": np.max, "min": np.min, "mean": np.mean}
CURVE_STYLES = ("--", ":", "-.")
WIDTH_IN = 3.5  # a paper column, inch


@dataclass(frozen=True)
class PlotResult:
    """What was drawn: the file, the kind, and the constraint-holds boundary in axis units."""
    path: str
    kind: str        # line or heatmap
    boundary: Dict[str, list]  # line: controller -> x of each flip; heatmap: "contour" -> [(x, y) vertices]


def _axes_of(table) -> List[str]:
    return [c[len("axis."):] for c in table.column_names if c.startswith("axis.")]


def _column(table, name: str) -> list:
    return table.column(name).to_pylist()


def _select(table, x: str, y: Optional[str], metric: str, controller: Optional[str], joint: Optional[str],
            where: Dict[str, str]):
    """Rows of one slice: the named controller and joint, every axis but x and y held at one value."""
    axes = _axes_of(table)
    for opt, name in (("--x", x), ("--y", y)) + tuple(("--where", w) for w in where):
        if name is not None and name not in axes:
            raise ResultsError(f"{opt}: {name!r} is not a swept axis, rule: one of {', '.join(axes) or '(none)'}")
    if metric not in table.column_names or str(table.schema.field(metric).type) != "double" or metric.startswith("axis."):
        metrics = [f.name for f in table.schema if str(f.type) == "double" and "." not in f.name
                   and f.name != "duration_s"]
        raise ResultsError(f"--metric: {metric!r} is not a recorded metric, rule: one of {', '.join(metrics)}")
    keep = np.ones(table.num_rows, dtype=bool)
    controllers = sorted(set(_column(table, "controller")))
    if controller is not None:
        if controller not in controllers:
            raise ResultsError(f"--controller: {controller!r} is not in the results, rule: one of "
                               f"{', '.join(controllers)}")
        keep &= np.array(_column(table, "controller")) == controller
    if joint is not None:
        joints = sorted(set(_column(table, "joint")))
        if joint not in joints:
            raise ResultsError(f"--joint: {joint!r} is not in the results, rule: one of {', '.join(joints)}")
        keep &= np.array(_column(table, "joint")) == joint
    for name, text in where.items():
        values = _column(table, f"axis.{name}")
        numeric = str(table.schema.field(f"axis.{name}").type) == "double"
        try:
            target = float(text) if numeric else text
        except ValueError:
            raise ResultsError(f"--where: {name}={text}, rule: {name} is a number") from None
        hit = np.array([v is not None and (math.isclose(v, target, rel_tol=1e-9) if numeric else v == target)
                        for v in values])
        if not (hit & keep).any():
            raise ResultsError(f"--where: {name}={text} matches no point, rule: one of "
                               f"{', '.join(sorted({str(v) for v in values}))}")
        keep &= hit
    idx = np.flatnonzero(keep)
    sub = table.take(idx)
    for name in axes:
        if name in (x, y) or name in where:
            continue
        distinct = set(_column(sub, f"axis.{name}"))
        if len(distinct) > 1:
            raise ResultsError(f"--where: axis {name} takes {len(distinct)} values here, rule: hold it at one "
                               f"with --where {name}=VALUE")
    return sub


def _points(sub, x: str, y: Optional[str], metric: str, reduce: str, joint: Optional[str]):
    """Per (controller, point): x, y, the joints' metric reduced to one value, and whether the constraints held."""
    groups: Dict[str, dict] = {}
    kept_col = "constraint_kept" if joint else "point_constraint_kept"
    for row in sub.select(["key", "controller", f"axis.{x}", metric, kept_col] + ([f"axis.{y}"] if y else [])).to_pylist():
        g = groups.setdefault(row["key"], {"controller": row["controller"], "x": row[f"axis.{x}"],
                                           "y": row[f"axis.{y}"] if y else None, "values": [], "kept": row[kept_col]})
        g["values"].append(np.nan if row[metric] is None else row[metric])
    for g in groups.values():
        g["value"] = float(REDUCE[reduce](g["values"]))
    return list(groups.values())


def _log_axis(values: np.ndarray) -> bool:
    """A grid made with scale: log (positive, three or more values, a constant ratio)."""
    v = np.unique(values)
    if len(v) < 3 or np.any(v <= 0):
        return False
    r = v[1:] / v[:-1]
    return bool(np.allclose(r, r[0], rtol=1e-6) and r[0] > 1.5)


def _edges(c: np.ndarray, log: bool) -> np.ndarray:
    """Cell edges around sorted centres (midpoints; geometric on a log axis)."""
    if len(c) == 1:
        return np.array([c[0] * 0.5, c[0] * 1.5]) if log else np.array([c[0] - 0.5, c[0] + 0.5])
    t = np.log(c) if log else c
    mid = (t[1:] + t[:-1]) / 2
    e = np.concatenate([[t[0] - (mid[0] - t[0])], mid, [t[-1] + (t[-1] - mid[-1])]])
    return np.exp(e) if log else e


def _numeric(values, opt: str, name: str) -> np.ndarray:
    if any(isinstance(v, str) for v in values):
        raise ResultsError(f"{opt}: axis {name} is not numeric, rule: plot a numeric axis (hold others with --where)")
    return np.asarray(values, dtype=float)


def plot_results(results: str, x: str, metric: str, out: str, y: Optional[str] = None,
                 controller: Optional[str] = None, joint: Optional[str] = None, reduce: str = "max",
                 where: Optional[Dict[str, str]] = None,
                 curves: Optional[Dict[str, List[Tuple[float, float]]]] = None, title: Optional[str] = None,
                 labels: Optional[Dict[str, str]] = None) -> PlotResult:
    """Draw ``metric`` over axis ``x`` (and ``y``) of a results directory into ``out``.

    ``curves`` (label -> (x, y) vertices in axis units, e.g. a predicted limit) are drawn over it as
    labelled black lines; ``title`` replaces the default title (the controller); ``labels`` maps an axis
    or metric name to the text its axis shows (default: the name itself)."""
    table = read_results(results)
    sub = _select(table, x, y, metric, controller, joint, where or {})
    pts = _points(sub, x, y, metric, reduce, joint)
    controllers = sorted({p["controller"] for p in pts})
    if y is not None and len(controllers) > 1:
        raise ResultsError(f"--controller: the results hold {', '.join(controllers)}, rule: a heat map draws one "
                           "(name it with --controller)")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with plt.rc_context({"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7,
                         "xtick.labelsize": 7, "ytick.labelsize": 7}):
        fig, ax = plt.subplots(figsize=(WIDTH_IN, 2.8), layout="constrained")
        names = labels or {}
        label = names.get(metric, metric) + ("" if joint else f" ({reduce} over joints)")
        if y is None:
            boundary = _line(ax, pts, controllers, x, label)
            for k, (name, xy) in enumerate((curves or {}).items()):
                ax.plot(*zip(*xy), color="black", ls=CURVE_STYLES[k % len(CURVE_STYLES)], lw=1.0, label=name)
            if curves:
                ax.legend(loc="best", frameon=False)
        else:
            boundary = _heat(fig, ax, pts, x, y, label, curves or {})
        ax.set_xlabel(names.get(x, x))
        if y is not None:
            ax.set_ylabel(names.get(y, y))
        ax.set_title(title if title is not None else
                     f"{controllers[0] if len(controllers) == 1 else ', '.join(controllers)}"
                     + (f", {joint}" if joint else ""))
        fig.savefig(out, dpi=300)
        plt.close(fig)
    return PlotResult(out, "line" if y is None else "heatmap", boundary)


def _flips(xs: np.ndarray, kept: List, log: bool) -> List[float]:
    """Where the constraints' verdict changes between neighbouring x (midpoints; geometric on a log axis)."""
    out = []
    for i in range(len(xs) - 1):
        if kept[i] is not None and kept[i + 1] is not None and kept[i] != kept[i + 1]:
            out.append(math.sqrt(xs[i] * xs[i + 1]) if log else (xs[i] + xs[i + 1]) / 2)
    return out


def _line(ax, pts, controllers, x: str, label: str) -> Dict[str, list]:
    boundary = {}
    log = _log_axis(_numeric([p["x"] for p in pts], "--x", x))
    for k, c in enumerate(controllers):
        mine = sorted((p for p in pts if p["controller"] == c), key=lambda p: p["x"])
        xs = np.array([p["x"] for p in mine], dtype=float)
        vs = np.array([p["value"] for p in mine])
        kept = [p["kept"] for p in mine]
        line, = ax.plot(xs, vs, "-", lw=1.0, label=c)
        bad = np.array([kk is False for kk in kept])
        ax.plot(xs[~bad], vs[~bad], "o", ms=3, color=line.get_color())
        ax.plot(xs[bad], vs[bad], "x", ms=4, color=line.get_color())
        boundary[c] = _flips(xs, kept, log)
        for j, f in enumerate(boundary[c]):
            ax.axvline(f, color=line.get_color(), ls="--", lw=0.8,
                       label="constraint boundary" if k == 0 and j == 0 else None)
    ax.plot([], [], "kx", ms=4, label="constraint violated")
    _scale(ax.xaxis, ax.set_xscale, log, np.unique([p["x"] for p in pts]))
    ax.set_xlabel(x)
    ax.set_ylabel(label)
    ax.legend(loc="best", frameon=False)
    return boundary


def _heat(fig, ax, pts, x: str, y: str, label: str, curves: Dict[str, list]) -> Dict[str, list]:
    xv = _numeric([p["x"] for p in pts], "--x", x)
    yv = _numeric([p["y"] for p in pts], "--y", y)
    xs, ys = np.unique(xv), np.unique(yv)
    z = np.full((len(ys), len(xs)), np.nan)
    kept = np.full((len(ys), len(xs)), np.nan)
    seen = set()
    for p, px, py in zip(pts, xv, yv):
        i, j = int(np.searchsorted(ys, py)), int(np.searchsorted(xs, px))
        if (i, j) in seen:
            raise ResultsError(f"--x/--y: two points at {x}={px:g}, {y}={py:g}, rule: one point per cell "
                               "(hold the other axes with --where)")
        seen.add((i, j))
        z[i, j] = p["value"]
        kept[i, j] = np.nan if p["kept"] is None else float(p["kept"])
    xlog, ylog = _log_axis(xs), _log_axis(ys)
    mesh = ax.pcolormesh(_edges(xs, xlog), _edges(ys, ylog), np.ma.masked_invalid(z), cmap="viridis",
                         shading="flat")
    fig.colorbar(mesh, ax=ax, label=label)
    bad = kept == 0.0
    gx, gy = np.meshgrid(xs, ys)
    ax.plot(gx[bad], gy[bad], "x", color="white", ms=4, mew=1.0)
    handles = [ax.plot([], [], "x", color="black", ms=4, mew=1.0, label="constraint violated")[0]]
    vertices = []
    if len(xs) > 1 and len(ys) > 1 and np.nanmin(kept) < 0.5 < np.nanmax(kept):
        cs = ax.contour(xs, ys, np.ma.masked_invalid(kept), levels=[0.5], colors="red", linewidths=1.2)
        vertices = [tuple(map(float, v)) for seg in cs.allsegs[0] for v in seg]
        handles += ax.plot([], [], "-", color="red", lw=1.2, label="constraint boundary")
    lim = ax.get_xlim(), ax.get_ylim()
    for k, (name, xy) in enumerate(curves.items()):
        handles += ax.plot(*zip(*xy), color="black", ls=CURVE_STYLES[k % len(CURVE_STYLES)], lw=1.0, label=name)
    ax.set_xlim(*lim[0])
    ax.set_ylim(*lim[1])
    _scale(ax.xaxis, ax.set_xscale, xlog, xs)
    _scale(ax.yaxis, ax.set_yscale, ylog, ys)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    fig.legend(handles=handles, loc="outside lower center", ncol=2, frameon=False)
    return {"contour": vertices}


def _scale(axis, set_scale, log: bool, values: np.ndarray) -> None:
    """A log axis ticked at the grid's values (up to 8) in plain numbers, legible at 7 pt."""
    if not log:
        return
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter, NullLocator
    set_scale("log")
    if len(values) <= 8:
        axis.set_major_locator(FixedLocator(values))
        axis.set_minor_locator(NullLocator())
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
    axis.set_minor_formatter(NullFormatter())
