"""Figures fit for a paper (issue 12, item 11), on small synthetic runs: no simulation, a few seconds.

Each property has a checker, and each checker is first shown to fail on a figure that breaks it."""

import re
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from blfanbg_ros.paper import plotting as P

N = 400
UNIT = re.compile(r"[(\[][^()\[\]]+[)\]]")


def synthetic(controller="blf_anbg", torque_peak=20.0, gains=True, shift=0.0, joints=("joint1", "joint2")):
    """A SimResult-like run: a step response, torque +-20 N*m (or a spike to torque_peak at t = 0)."""
    t = np.linspace(0.0, 1.0, N)
    n = len(joints)
    q_d = np.ones((N, n))
    q = (1.0 - np.exp(-(t + shift) * 8.0))[:, None] * np.ones(n)
    tau = np.clip(100.0 * (1.0 - q), -20.0, 20.0)
    tau[0] = torque_peak
    dk = (300.0 * np.exp(-t * 5.0))[:, None] * np.ones(n) if gains else np.zeros((N, n))
    f = np.sin(t)[:, None] * np.ones(n)
    return SimpleNamespace(scenario="step", controller=controller, joints=list(joints), t=t, duration=1.0,
                           q=q, q_d=q_d, y_min=-0.2 + 0 * q, y_max=1.5 + 0 * q, tau=tau, tau_sat=tau.copy(),
                           tau_min=-1e6 * np.ones(n), tau_max=1e6 * np.ones(n), dk1=dk, dk2=0.5 * dk,
                           f_true=f, f_hat=0.9 * f)


def compare(**kw):
    runs = [synthetic(**kw), synthetic("blf_gss", shift=0.0), synthetic("smc", shift=0.05)]
    return P.compare_figure(runs, "test", ["BLF-ANBG", "BLF-GSS", "SMC"], zoom=0.5)


def figures():
    return {"compare": compare(), "run": P.run_figure(synthetic()), "run_smc": P.run_figure(synthetic("smc", gains=False)),
            "network": P.network_figure([synthetic(), synthetic()], "test", ["step", "periodic"]),
            "run_three_joints": P.run_figure(synthetic(joints=("a", "b", "c")))}


# -- the checkers


def empty_axes(fig):
    """Axes without any line or patch collection holding finite data."""
    def has(ax):
        lines = any(np.size(l.get_ydata()) and np.isfinite(np.asarray(l.get_ydata(), float)).any()
                    for l in ax.lines if l.get_visible())
        fills = any(len(c.get_paths()) for c in ax.collections)
        return lines or fills
    return [ax for ax in fig.axes if not has(ax)]


def unlabelled_y(fig):
    """Axes whose y label is empty or has no unit in brackets or parentheses."""
    return [ax for ax in fig.axes if not UNIT.search(ax.get_ylabel())]


def legend_overlaps(fig):
    """(legend, axes) pairs where a legend's box overlaps an axes' data region, measured with the renderer."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    return [(lg, ax) for lg in legends for ax in fig.axes
            if lg.get_window_extent(renderer).overlaps(ax.get_window_extent(renderer))]


def small_text(fig, points=8.0):
    fig.canvas.draw()
    return [t.get_text() for t in fig.findobj(lambda a: hasattr(a, "get_fontsize") and hasattr(a, "get_text"))
            if t.get_text() and t.get_visible() and t.get_fontsize() < points]


def test_the_checkers_catch_what_they_check():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(7, 3))
    FigureCanvasAgg(fig)
    a, b = fig.subplots(1, 2)
    a.plot([0, 1], [0, 1], label="x")
    a.set_ylabel("q")            # no unit
    a.legend(loc="upper left")  # on the data
    b.set_ylabel("tau (N·m)")    # an empty panel
    b.text(0.5, 0.5, "tiny", fontsize=6)
    assert empty_axes(fig) == [b]
    assert unlabelled_y(fig) == [a]
    assert [ax for _, ax in legend_overlaps(fig)] == [a]
    assert small_text(fig) == ["tiny"]


# -- the figures


@pytest.fixture(scope="module")
def figs():
    return figures()


def test_no_empty_panels_and_smc_has_no_gains_row(figs):
    for name, fig in figs.items():
        assert not empty_axes(fig), name
    assert len(figs["run"].axes) == 4 * 2 and len(figs["run_smc"].axes) == 3 * 2
    assert not any("gain" in ax.get_title('left') for ax in figs["run_smc"].axes)
    assert sum("gain" in ax.get_title('left') for ax in figs["run"].axes) == 2


def test_every_y_axis_names_quantity_and_unit(figs):
    for name, fig in figs.items():
        assert not unlabelled_y(fig), (name, [ax.get_ylabel() for ax in unlabelled_y(fig)])


def test_legend_is_outside_every_panel(figs):
    for name, fig in figs.items():
        assert len(fig.legends) == 1 and not any(ax.get_legend() for ax in fig.axes), name
        assert not legend_overlaps(fig), name


def test_paper_size_and_legible_text(figs):
    for name, fig in figs.items():
        w, h = fig.get_size_inches()
        assert w <= P.DOUBLE_COLUMN + 1e-9 and h <= 9.0, (name, w, h)
        assert not small_text(fig), (name, small_text(fig))
    assert P.run_figure(synthetic(joints=("a",))).get_size_inches()[0] == P.SINGLE_COLUMN


def test_coinciding_runs_stay_apart_and_blf_anbg_is_on_top(figs):
    ax = figs["compare"].axes[0]
    runs = {l.get_label(): l for l in ax.lines if l.get_label() in ("BLF-ANBG", "BLF-GSS", "SMC")}
    assert len(runs) == 3
    assert len({l.get_color() for l in runs.values()}) == 3
    assert len({repr(l._dash_pattern) for l in runs.values()}) == 3  # three dash patterns (one solid)
    top = runs["BLF-ANBG"]
    assert all(top.get_zorder() > l.get_zorder() for k, l in runs.items() if k != "BLF-ANBG")
    assert all(top.get_linewidth() < l.get_linewidth() for k, l in runs.items() if k != "BLF-ANBG")


# -- symlog by dynamic range


def test_axis_scale_by_dynamic_range():
    steady = np.full(100, 15.0)
    assert P.axis_scale([steady]) == ("linear", None)
    assert P.axis_scale([np.r_[steady, 20.0 * P.SYMLOG_RANGE * 0.7]]) == ("linear", None)   # 93x: linear
    scale, lin = P.axis_scale([np.r_[steady, 1e5]])
    assert scale == "symlog" and lin == 20.0        # 15 N*m typical, rounded up to 20
    assert P.axis_scale([np.zeros(10)]) == ("linear", None)
    assert P.axis_scale([np.array([np.nan, np.inf])]) == ("linear", None)
    assert P.axis_scale([np.r_[np.full(100, 1e-9), 1.0]], floor=1e-6) == ("symlog", 1e-6)


def torque_axes(fig):
    return [ax for ax in fig.axes if ax.get_ylabel().startswith("τ")]


def test_torque_axis_is_symlog_only_when_commands_reach_1e5():
    for fig in (compare(torque_peak=1e5), P.run_figure(synthetic(torque_peak=1e5))):
        axes = torque_axes(fig)
        assert axes and all(ax.get_yscale() == "symlog" for ax in axes)
        assert all("linear ±" in ax.get_title('left') and "N·m" in ax.get_title('left') for ax in axes)
        lin = axes[0].yaxis.get_transform().linthresh
        assert f"±{lin:g} N·m" in axes[0].get_title('left')
    for fig in (compare(), P.run_figure(synthetic())):
        axes = torque_axes(fig)
        assert axes and all(ax.get_yscale() == "linear" and "symlog" not in ax.get_title('left') for ax in axes)


# -- files


def png_chunks(data):
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, out = 8, {}
    while pos < len(data):
        (length,), kind = struct.unpack(">I", data[pos:pos + 4]), data[pos + 4:pos + 8]
        out.setdefault(kind, data[pos + 8:pos + 8 + length])
        pos += 12 + length
    return out


def png_size_and_dpi(path):
    chunks = png_chunks(path.read_bytes())
    w, h = struct.unpack(">II", chunks[b"IHDR"][:8])
    px, py, unit = struct.unpack(">IIB", chunks[b"pHYs"])
    assert unit == 1  # per metre
    return w, h, px * 0.0254, py * 0.0254


@pytest.mark.parametrize("dpi", [300, 150])
def test_png_has_the_requested_dpi_and_final_size(tmp_path, dpi):
    path = tmp_path / "run.png"
    fig = P.run_figure(synthetic())
    P.save(fig, str(path), "png", dpi)
    w, h, dx, dy = png_size_and_dpi(path)
    fw, fh = fig.get_size_inches()
    assert round(dx) == round(dy) == dpi
    assert (w, h) == (round(fw * dpi), round(fh * dpi))


def test_pdf_from_format_or_extension(tmp_path):
    P.plot_run(synthetic(), str(tmp_path / "a.pdf"))
    P.plot_compare([synthetic(), synthetic("smc")], str(tmp_path / "b"), "t", fmt="pdf")
    for name in ("a.pdf", "b"):
        data = (tmp_path / name).read_bytes()
        assert data[:5] == b"%PDF-" and b"%%EOF" in data[-64:]
    assert P.figure_format("x.png") == "png" and P.figure_format("x") == "png" and P.figure_format("x.PDF") == "pdf"
    with pytest.raises(ValueError):
        P.figure_format("x.png", "svg")


def test_png_chunk_reader_sees_a_wrong_dpi(tmp_path):
    """The dpi check can fail: a 72 dpi file reads as 72."""
    path = tmp_path / "low.png"
    P.save(P.run_figure(synthetic()), str(path), "png", 72)
    assert round(png_size_and_dpi(path)[2]) == 72


def test_a_zoomed_panel_draws_its_window_and_the_first_sample_past_its_edge():
    t = np.linspace(0.0, 1.0, 11)
    assert P.shown(t, None) == slice(None)
    assert t[P.shown(t, 0.5)].tolist() == t[:7].tolist()     # 0 .. 0.5 and 0.6, so the line reaches the edge
    assert t[P.shown(t, 0.55)].tolist() == t[:7].tolist()
    assert t[P.shown(t, 2.0)].tolist() == t.tolist()
    fig = compare()   # zoom=0.5 of 400 samples over 1 s: the zoom row plots 201 + 1 of them
    zoomed = fig.axes[2:4]   # row 2 (the first 0.5 s) of the 2-column grid
    for ax in zoomed:
        assert ax.get_xlim() == (0.0, 0.5)
        assert {len(line.get_xdata()) for line in ax.lines} == {P.shown(synthetic().t, 0.5).stop}
        assert all(line.get_xdata()[-1] > 0.5 >= line.get_xdata()[-2] for line in ax.lines)
