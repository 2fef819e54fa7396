"""Figures fit for a paper (matplotlib, Agg, no pyplot state; imported only when plotting).

Every figure is drawn at its final size, 7 in wide (a double column; 3.5 in, a single column, when it has
one column of panels), with text of 8 pt or more, so it goes into a paper unscaled.  Panels are one
column per joint and one row per quantity; every y axis names its quantity and unit.  The legend is a
row of its own above the panels, never on the data.  Curves that coincide stay visible: the first run
(BLF-ANBG) is a narrow solid line drawn on top, the others wider, dashed, in the Okabe-Ito colour-blind
safe palette, with a few markers.  An axis whose data span more than ``SYMLOG_RANGE`` (the torque of an
unsaturated run reaches 1e5 N*m, its steady state tens) is symlog, and its title gives the linear
threshold.  A panel with nothing to show (the gains of SMC or PD, which have none) is left out.

``*_figure`` build and return the :class:`matplotlib.figure.Figure`; ``plot_*`` build, save and return
the path.  ``save`` writes PNG (at ``dpi``, 300 by default) or PDF (vector, fonts embedded as TrueType).
"""

from __future__ import annotations

import math
import os
import functools
from typing import Optional, Sequence, Tuple

import numpy as np

FORMATS = ("png", "pdf")
DPI = 300
DOUBLE_COLUMN = 7.0   # in
SINGLE_COLUMN = 3.5   # in
ROW_HEIGHT = 1.55     # in per row of panels
PNG_COMPRESS_LEVEL = 1  # zlib level of the PNGs: the same pixels as the default 6, files ~18 % larger, and the
#                         encoding, 0.19 s of a 1.1 s figure at 300 dpi, ~4x faster (blfanbg paper draws nine)
SYMLOG_RANGE = 100.0  # symlog when max |y| exceeds this many times the typical |y| (median of |y|)

# Okabe & Ito (2008), without yellow (too pale on white): the first colour is BLF-ANBG's
COLORS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000"]
DASHES = ["-", (0, (4.0, 1.6)), (0, (1.2, 1.2)), (0, (6.0, 1.5, 1.2, 1.5)), (0, (8.0, 2.5)), (0, (2.5, 1.0))]
MARKERS = [None, "o", "s", "^", "D", "v"]
REFERENCE = dict(color="#AAAAAA", lw=2.6, solid_capstyle="butt", zorder=2)
BOUND = dict(color="0.35", lw=0.8, zorder=2.5)
FORBIDDEN = "0.9"

RC = {"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "xtick.labelsize": 8, "ytick.labelsize": 8,
      "legend.fontsize": 8, "figure.titlesize": 9, "axes.linewidth": 0.6, "xtick.major.width": 0.6,
      "ytick.major.width": 0.6, "grid.linewidth": 0.4, "grid.alpha": 0.35, "axes.grid": True,
      "legend.frameon": False, "pdf.fonttype": 42, "savefig.dpi": DPI, "axes.titlelocation": "left"}


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    return matplotlib


def paper_style(build):
    """Run a figure builder under the paper's rcParams (sizes are read when each artist is made)."""
    @functools.wraps(build)
    def wrapped(*args, **kwargs):
        with _mpl().rc_context(RC):
            return build(*args, **kwargs)
    return wrapped


def new_figure(rows: int, cols: int, legend_rows: int = 1):
    """A Figure at final size with a rows x cols grid of axes (a list of rows), constrained layout."""
    _mpl()
    from matplotlib.figure import Figure
    width = DOUBLE_COLUMN if cols > 1 else SINGLE_COLUMN
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    fig = Figure(figsize=(width, ROW_HEIGHT * rows + 0.25 * legend_rows + 0.35), layout="constrained")
    FigureCanvasAgg(fig)  # a renderer for callers that measure the figure
    axes = fig.subplots(rows, cols, squeeze=False)
    fig.get_layout_engine().set(h_pad=0.02, w_pad=0.02, hspace=0.03, wspace=0.03)
    return fig, [list(r) for r in axes]


def _nice_up(x: float) -> float:
    """The smallest of 1, 2, 5 x 10^k that is >= x."""
    k = math.floor(math.log10(x))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0 ** k >= x * (1 - 1e-12):
            return m * 10.0 ** k
    return 10.0 ** (k + 1)


def axis_scale(arrays: Sequence[np.ndarray], floor: float = 0.0) -> Tuple[str, Optional[float]]:
    """``("linear", None)``, or ``("symlog", linthresh)`` when the peak |y| of the data is more than
    ``SYMLOG_RANGE`` times its typical |y| (the median); linthresh is that typical |y| rounded up to 1, 2 or 5
    times a power of ten (at least ``floor``)."""
    a = np.abs(np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in arrays]))
    a = a[np.isfinite(a)]
    if a.size == 0:
        return "linear", None
    peak, typical = float(np.max(a)), float(np.median(a))
    if peak == 0.0 or peak <= SYMLOG_RANGE * max(typical, floor):
        return "linear", None
    return "symlog", _nice_up(max(typical, floor, peak * 1e-12))


def _apply_scale(axes, arrays, unit: str, floor: float = 0.0) -> str:
    """Set the scale :func:`axis_scale` chooses for all of ``arrays`` on every axes of ``axes`` (a row of
    panels shares its scale); returns a note for the titles ("" when linear)."""
    scale, lin = axis_scale(arrays, floor)
    if scale == "linear":
        return ""
    from matplotlib.ticker import FixedLocator, NullLocator
    peak = max(float(np.nanmax(np.abs(a))) for a in arrays if np.size(a))
    decades = list(range(math.ceil(math.log10(lin)), math.ceil(math.log10(peak)) + 1))
    step = max(1, math.ceil(len(decades) / 3))
    ticks = [10.0 ** d for d in decades[::-1][::step]]
    for ax in axes:
        ax.set_yscale("symlog", linthresh=lin, linscale=1.0)
        ax.yaxis.set_major_locator(FixedLocator(sorted([-t for t in ticks] + [0.0] + ticks)))
        ax.yaxis.set_minor_locator(NullLocator())
    return f", symlog (linear ±{lin:g} {unit})"


def has_data(arrays) -> bool:
    """Anything to draw: some finite value that is not zero."""
    return any(np.any(np.isfinite(a) & (np.asarray(a) != 0)) for a in arrays)


def _style(k: int, marks: bool = True) -> dict:
    """Line style of run k; run 0 (BLF-ANBG) narrow, solid and on top of the others."""
    s = dict(color=COLORS[k % len(COLORS)], linestyle=DASHES[k % len(DASHES)],
             lw=1.0 if k == 0 else 1.5, zorder=4 if k == 0 else 3)
    if marks and MARKERS[k % len(MARKERS)]:
        s.update(marker=MARKERS[k % len(MARKERS)], markersize=3.2, markevery=(0.03 + 0.035 * k, 0.22),
                 markerfacecolor="white", markeredgewidth=0.8)
    return s


def shown(t: np.ndarray, xmax: Optional[float]) -> slice:
    """The samples of ``t`` (ascending) a panel ending at ``xmax`` shows: up to the first one past its edge, so the
    line still reaches the edge.  The zoomed panels draw a tenth of each run instead of the whole run clipped."""
    if xmax is None:
        return slice(None)
    return slice(0, int(np.searchsorted(t, xmax, side="right")) + 1)


def _constraint_band(ax, r, j, lo, hi, upto=slice(None)):
    t = r.t[upto]
    ax.plot(t, r.y_min[upto, j], label="constraints", **BOUND)
    ax.plot(t, r.y_max[upto, j], **BOUND)
    ax.fill_between(t, r.y_max[upto, j], hi, color=FORBIDDEN, lw=0, zorder=1)
    ax.fill_between(t, lo, r.y_min[upto, j], color=FORBIDDEN, lw=0, zorder=1)


def _tracking(ax, ref, runs, j, xmax=None):
    lo = min(np.min(ref.y_min[:, j]), min(np.min(r.q[:, j]) for r in runs))
    hi = max(np.max(ref.y_max[:, j]), max(np.max(r.q[:, j]) for r in runs))
    pad = 0.08 * (hi - lo) + 1e-9
    upto = shown(ref.t, xmax)
    _constraint_band(ax, ref, j, lo - 2 * pad, hi + 2 * pad, upto)
    ax.plot(ref.t[upto], ref.q_d[upto, j], label="reference q_d", **REFERENCE)
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlim(0.0, xmax if xmax else ref.t[-1])
    ax.set_ylabel("q (rad)")


def _legend(fig, axes, first: Sequence[str] = (), ncol=None):
    """One legend row below all panels, from the labelled lines of every panel (each label once), the
    labels in ``first`` (the runs, in their order) leading."""
    seen = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    labels = [lab for lab in first if lab in seen] + [lab for lab in seen if lab not in first]
    per_row = 3 if fig.get_figwidth() < 5 else 5
    ncol = ncol or (len(labels) if len(labels) <= per_row else math.ceil(len(labels) / 2))
    fig.legend([seen[lab] for lab in labels], labels, loc="outside lower center", ncol=ncol, handlelength=3.2,
               columnspacing=1.5)


def _bottom_xlabel(axes):
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")


@paper_style
def compare_figure(results: Sequence, title: str, labels: Sequence[str] = None, zoom: float = None):
    """Tracking with constraints, its first ``zoom`` s, error and applied torque; a column per joint."""
    labels = list(labels or [r.controller for r in results])
    ref = results[0]
    zoom = zoom or min(1.0, ref.duration or ref.t[-1])
    fig, axes = new_figure(4, len(ref.joints))
    joints = range(len(ref.joints))
    errors = [[r.q[:, j] - r.q_d[:, j] for r in results] for j in joints]
    e_note = _apply_scale(axes[2], sum(errors, []), "rad", floor=1e-6)
    u_note = _apply_scale(axes[3], [r.tau_sat[:, j] for r in results for j in joints], "N·m")
    for j, name in enumerate(ref.joints):
        ax_t, ax_z, ax_e, ax_u = (axes[i][j] for i in range(4))
        _tracking(ax_t, ref, results, j)
        _tracking(ax_z, ref, results, j, xmax=zoom)
        for k in reversed(range(len(results))):  # run 0 last: on top
            r = results[k]
            ax_t.plot(r.t, r.q[:, j], label=labels[k], **_style(k))
            z = shown(r.t, zoom)
            ax_z.plot(r.t[z], r.q[z, j], **_style(k))
            ax_e.plot(r.t, errors[j][k], **_style(k))
            ax_u.plot(r.t, r.tau_sat[:, j], **_style(k, marks=False))
        ax_t.set_title(f"{name}: tracking within the constraints")
        ax_z.set_title(f"{name}: first {zoom:g} s")
        ax_z.set_xlabel("t (s)")
        ax_e.set_title(f"{name}: error{e_note}")
        ax_e.set_ylabel("e = q - q_d (rad)")
        ax_e.axhline(0.0, color="k", lw=0.5, zorder=2)
        ax_u.set_title(f"{name}: applied torque{u_note}")
        ax_u.set_ylabel("τ_s (N·m)")
        for ax in (ax_e, ax_u):
            ax.set_xlim(0.0, ref.t[-1])
    _bottom_xlabel(axes)
    _legend(fig, [axes[0][0]], first=labels)
    fig.suptitle(title)
    return fig


@paper_style
def network_figure(results: Sequence, title: str, labels: Sequence[str] = None):
    """Fig. 9: the network estimate f_hat against the true lumped f of eq. 11; a row per joint."""
    labels = list(labels or [r.scenario for r in results])
    n = len(results[0].joints)
    fig, axes = new_figure(n, len(results))
    for k, (r, lab) in enumerate(zip(results, labels)):
        for j, name in enumerate(r.joints):
            ax = axes[j][k]
            f = r.f_true[:, j]
            f_ext = f + (r.tau[:, j] - r.tau_sat[:, j])  # eq. 11's f without the -tau_n term
            ax.plot(r.t, f, color="0.75", lw=0.8, zorder=2, label="true f with -τ_n (off scale while saturated)")
            ax.plot(r.t, f_ext, color="k", lw=1.6, zorder=3, label="true f: modelling error and load")
            ax.plot(r.t, r.f_hat[:, j], label="network estimate f_hat", **{**_style(1), "lw": 1.1, "zorder": 4})
            span = np.concatenate([f_ext, r.f_hat[:, j]])
            span = span[np.isfinite(span)]
            lo, hi = (np.min(span), np.max(span)) if span.size else (-1.0, 1.0)
            pad = 0.1 * (hi - lo) + 1e-3
            ax.set_ylim(lo - pad, hi + pad)
            ax.set_xlim(0.0, r.t[-1])
            ax.set_title(f"{lab}, {name}")
            ax.set_ylabel("f (N·m)")
    _bottom_xlabel(axes)
    _legend(fig, [axes[0][0]], ncol=2 if len(results) > 1 else 1)
    fig.suptitle(title)
    return fig


@paper_style
def run_figure(result):
    """One run: tracking with constraints, error, torque (command and applied), and the gains if it has any."""
    r = result
    joints = range(len(r.joints))
    gains = has_data([r.dk1, r.dk2])
    fig, axes = new_figure(4 if gains else 3, len(r.joints))
    errors = [r.q[:, j] - r.q_d[:, j] for j in joints]
    e_note = _apply_scale(axes[1], errors, "rad", floor=1e-6)
    u_note = _apply_scale(axes[2], [r.tau[:, j] for j in joints] + [r.tau_sat[:, j] for j in joints], "N·m")
    k_note = _apply_scale(axes[3], [r.dk1[:, j] for j in joints] + [r.dk2[:, j] for j in joints], "1/s") \
        if gains else ""
    for j, name in enumerate(r.joints):
        ax_t, ax_e, ax_u = axes[0][j], axes[1][j], axes[2][j]
        _tracking(ax_t, r, [r], j)
        ax_t.plot(r.t, r.q[:, j], label="q", **_style(0))
        ax_t.set_title(f"{name}: tracking within the constraints")
        ax_e.plot(r.t, errors[j], **_style(0))
        ax_e.set_title(f"{name}: error{e_note}")
        ax_e.set_ylabel("e = q - q_d (rad)")
        ax_e.axhline(0.0, color="k", lw=0.5, zorder=2)
        cmd, label = r.tau[:, j], "command τ"
        limit = float(max(abs(r.tau_min[j]), abs(r.tau_max[j]))) if len(r.tau_max) > j else math.inf
        if not u_note and math.isfinite(limit) and 0 < 3 * limit < np.max(np.abs(cmd)):
            cmd, label = np.clip(cmd, -3 * limit, 3 * limit), "command τ (clipped to 3x limit)"
        ax_u.plot(r.t, cmd, label=label, **_style(1, marks=False))
        ax_u.plot(r.t, r.tau_sat[:, j], label="applied τ_s", **_style(0, marks=False))
        ax_u.set_title(f"{name}: torque{u_note}")
        ax_u.set_ylabel("τ (N·m)")
        if gains:
            ax_k = axes[3][j]
            ax_k.plot(r.t, r.dk1[:, j], label="gain Δk1", **_style(2, marks=False))
            ax_k.plot(r.t, r.dk2[:, j], label="gain Δk2", **_style(3, marks=False))
            ax_k.set_title(f"{name}: switching gains{k_note}")
            ax_k.set_ylabel("Δk (1/s)")
        for row in axes:
            row[j].set_xlim(0.0, r.t[-1])
    _bottom_xlabel(axes)
    _legend(fig, [row[0] for row in axes], first=["q"])
    fig.suptitle(f"{r.scenario} / {r.controller}")
    return fig


def figure_format(path: str, fmt: Optional[str] = None) -> str:
    """The format to write: ``fmt`` if given, else the path's extension if it is one of FORMATS, else png."""
    if fmt:
        if fmt not in FORMATS:
            raise ValueError(f"format {fmt!r}: must be one of {', '.join(FORMATS)}")
        return fmt
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    return ext if ext in FORMATS else "png"


def save(fig, path: str, fmt: Optional[str] = None, dpi: int = DPI) -> str:
    """Write ``fig`` to ``path`` as PNG at ``dpi`` or as PDF (format from ``fmt`` or the extension)."""
    fmt = figure_format(path, fmt)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    meta = {"CreationDate": None} if fmt == "pdf" else {}
    extra = {"pil_kwargs": {"compress_level": PNG_COMPRESS_LEVEL}} if fmt == "png" else {}
    with _mpl().rc_context(RC):
        fig.savefig(path, format=fmt, dpi=dpi, metadata=meta, **extra)
    return path


def plot_compare(results: Sequence, path: str, title: str, labels: Sequence[str] = None, zoom: float = None,
                 fmt: Optional[str] = None, dpi: int = DPI) -> str:
    return save(compare_figure(results, title, labels, zoom), path, fmt, dpi)


def plot_network(results: Sequence, path: str, title: str, labels: Sequence[str] = None,
                 fmt: Optional[str] = None, dpi: int = DPI) -> str:
    return save(network_figure(results, title, labels), path, fmt, dpi)


def plot_run(result, path: str, fmt: Optional[str] = None, dpi: int = DPI) -> str:
    return save(run_figure(result), path, fmt, dpi)
