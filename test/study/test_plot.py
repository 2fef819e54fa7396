"""blfanbg sweep plot: heat map and line plot, with the boundary where the constraints stop holding."""

import pytest

from blfanbg_ros.study import store
from blfanbg_ros.study.errors import ResultsError
from blfanbg_ros.study.plot import plot_results
from blfanbg_ros.study.points import expand
from blfanbg_ros.study.run import OK, PointOutcome
from blfanbg_ros.study.spec import load_spec

from conftest import config

PNG = b"\x89PNG\r\n\x1a\n"


def made_up_results(tmp_path, kept_if):
    """A results directory of a 4 x 3 spec whose outcomes are made up (no run): the margin is
    +0.1 where kept_if(damping, scale) and -0.1 elsewhere, the overshoot 1/damping."""
    path = tmp_path / "grid.yaml"
    path.write_text(f"""base: {config("step.yaml")}
controllers: [blf_anbg]
duration: 0.1
metrics: [overshoot_rad, min_margin_rad]
axes:
  - param: drive.motor_damping
    values: [0.1, 1.0, 10.0, 100.0]
  - name: torque_scale
    param: [torque.min, torque.max]
    mode: scale
    values: [1.0, 2.0, 4.0]
""")
    spec = load_spec(str(path))
    points = expand(spec)
    ctx = store.RowContext(spec, store.results_schema(spec, points), "test")
    out = str(tmp_path / "res")
    for p in points:
        d, s = p.axes["drive.motor_damping"], p.axes["torque_scale"]
        margin = 0.1 if kept_if(d, s) else -0.1
        joints = [{"overshoot_rad": 1.0 / d, "min_margin_rad": margin}] * 2
        store.write_part(out, store.rows_for(ctx, p, PointOutcome(p.key, OK, None, joints)), ctx.schema)
    return out


def test_line_plot_draws_the_flip_between_the_last_violated_and_the_first_kept_value(tmp_path):
    out = made_up_results(tmp_path, lambda d, s: d >= 10.0)
    drawn = plot_results(out, "drive.motor_damping", "overshoot_rad", str(tmp_path / "l.png"),
                         where={"torque_scale": "2.0"})
    assert drawn.kind == "line" and open(drawn.path, "rb").read(8) == PNG
    assert drawn.boundary["blf_anbg"] == pytest.approx([(1.0 * 10.0) ** 0.5])  # geometric midpoint (log grid)


def test_heat_map_contour_separates_kept_from_violated_cells(tmp_path):
    kept = lambda d, s: d * s >= 10.0  # noqa: E731 - the boundary moves with the torque scale
    out = made_up_results(tmp_path, kept)
    drawn = plot_results(out, "drive.motor_damping", "overshoot_rad", str(tmp_path / "h.png"), y="torque_scale")
    assert drawn.kind == "heatmap" and open(drawn.path, "rb").read(8) == PNG
    vertices = drawn.boundary["contour"]
    assert vertices
    for x, y in vertices:  # on each row, between the last violated and the first kept damping
        if y in (1.0, 2.0, 4.0):
            lo = max(d for d in (0.1, 1.0, 10.0, 100.0) if not kept(d, y))
            hi = min(d for d in (0.1, 1.0, 10.0, 100.0) if kept(d, y))
            assert lo < x < hi


def test_no_boundary_where_the_verdict_never_changes(tmp_path):
    out = made_up_results(tmp_path, lambda d, s: True)
    drawn = plot_results(out, "drive.motor_damping", "min_margin_rad", str(tmp_path / "h.png"), y="torque_scale")
    assert drawn.boundary == {"contour": []}


@pytest.mark.parametrize("kwargs,needle", [
    ({"x": "torque.max"}, "--x: 'torque.max' is not a swept axis, rule: one of drive.motor_damping, torque_scale"),
    ({"metric": "rise"}, "--metric: 'rise' is not a recorded metric, rule: one of overshoot_rad, min_margin_rad"),
    ({}, "--where: axis torque_scale takes 3 values here, rule: hold it at one with --where torque_scale=VALUE"),
    ({"where": {"torque_scale": "3.0"}}, "--where: torque_scale=3.0 matches no point"),
    ({"controller": "smc"}, "--controller: 'smc' is not in the results, rule: one of blf_anbg"),
])
def test_plot_errors_name_the_option_and_the_rule(tmp_path, kwargs, needle):
    out = made_up_results(tmp_path, lambda d, s: d > 1.0)
    args = {"x": "drive.motor_damping", "metric": "overshoot_rad", **kwargs}
    with pytest.raises(ResultsError) as info:
        plot_results(out, args.pop("x"), args.pop("metric"), str(tmp_path / "p.png"), **args)
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_curves_are_drawn_over_both_kinds_and_a_bad_curve_is_refused(tmp_path):
    """--curve LABEL=X:Y,...: a labelled line in axis units (docs/rate_study.md draws the predicted limit)."""
    from blfanbg_ros.cli.sweep import plot, plot_parser
    out = made_up_results(tmp_path, lambda d, s: d * s >= 10.0)
    curve = {"limit": [(0.1, 4.0), (100.0, 1.0)]}
    for y in (None, "torque_scale"):
        where = {} if y else {"torque_scale": "1.0"}
        plain = plot_results(out, "drive.motor_damping", "overshoot_rad", str(tmp_path / "a.png"), y=y, where=where)
        drawn = plot_results(out, "drive.motor_damping", "overshoot_rad", str(tmp_path / "b.png"), y=y, where=where,
                             curves=curve)
        assert open(drawn.path, "rb").read() != open(plain.path, "rb").read()
        assert drawn.boundary == plain.boundary
    for bad in ("limit", "limit=1:2", "limit=1:2,3", "=1:2,3:4", "limit=a:b,c:d"):
        a = plot_parser().parse_args([out, "--x", "drive.motor_damping", "--y", "torque_scale", "--metric",
                                      "overshoot_rad", "--out", str(tmp_path / "c.png"), "--curve", bad])
        with pytest.raises(ResultsError, match="--curve"):
            plot(a)
    a = plot_parser().parse_args([out, "--x", "drive.motor_damping", "--y", "torque_scale", "--metric", "overshoot_rad",
                                  "--out", str(tmp_path / "d.png"), "--curve", "c = 1=0.1:4,100:1"])
    assert plot(a) == 0 and (tmp_path / "d.png").read_bytes()[:8] == PNG
