"""Sweep specs: expansion into validated points, and one-line errors naming the field and the rule."""

import os

import pytest

from conftest import config

from blfanbg_ros.core.schema import load_params_file
from blfanbg_ros.study.errors import SpecError
from blfanbg_ros.study.points import expand
from blfanbg_ros.study.spec import load_spec

STEP = config("step.yaml")


def spec_file(tmp_path, body, name="s.yaml"):
    path = tmp_path / name
    path.write_text(f"base: {STEP}\n" + body)
    return str(path)


def test_grid_list_and_scale_axes_expand_into_validated_points(tmp_path):
    path = spec_file(tmp_path, """
controllers: [blf_anbg, smc]
duration: 0.5
axes:
  - param: drive.motor_damping
    grid: {start: 1.0, stop: 100.0, num: 3, scale: log}
  - name: torque_scale
    param: [torque.min, torque.max]
    mode: scale
    values: [2, 0.5]
  - param: errors.inertia_scale
    node: sim
    values: [0.1]
""")
    points = expand(load_spec(path))
    base = load_params_file(STEP)
    assert len(points) == 2 * 3 * 2
    assert [p.controller for p in points[:6]] == ["blf_anbg"] * 6 and points[6].controller == "smc"
    p = points[1]  # blf_anbg, damping 1.0, torque scale 0.5
    assert p.axes == {"drive.motor_damping": 1.0, "torque_scale": 0.5, "errors.inertia_scale": 0.1}
    for block in (p.sim, p.ctl):  # node both: plant and nominal model alike, broadcast over the joints
        assert block["drive.motor_damping"] == [1.0, 1.0]
        assert block["torque.max"] == [0.5 * v for v in base["sim"]["torque.max"]]
        assert block["torque.min"] == [0.5 * v for v in base["sim"]["torque.min"]]
    assert points[2].sim["drive.motor_damping"] == pytest.approx([10.0, 10.0])
    assert p.sim["errors.inertia_scale"] == 0.1  # node: sim only (the controller block does not carry it)
    assert p.ctl["controller.type"] == "blf_anbg" and points[7].ctl["controller.type"] == "smc"
    assert p.duration == 0.5
    keys = [q.key for q in points]
    assert len(set(keys)) == len(keys)
    assert keys == [q.key for q in expand(load_spec(path))]  # a point's key is a function of what it runs


def test_node_sim_leaves_the_controller_model_at_the_base(tmp_path):
    path = spec_file(tmp_path, "duration: 0.1\naxes:\n  - param: drive.motor_damping\n    node: sim\n"
                               "    values: [3.0]\n")
    (p,) = expand(load_spec(path))
    assert p.sim["drive.motor_damping"] == [3.0, 3.0] and p.ctl["drive.motor_damping"] == [6.0, 6.0]
    assert p.controller == "blf_anbg"  # no controllers: the base file's controller.type


def test_random_draws_are_reproducible_by_seed(tmp_path):
    body = """duration: 0.1
axes:
  - param: drive.motor_damping
    values: [1.0, 2.0]
random:
  draws: 4
  seed: {seed}
  axes:
    - param: errors.inertia_scale
      node: sim
      uniform: [0.0, 0.2]
    - param: load.amplitude
      per_joint: true
      normal: [0.0, 1.0]
"""
    a = expand(load_spec(spec_file(tmp_path, body.format(seed=5), "a.yaml")))
    b = expand(load_spec(spec_file(tmp_path, body.format(seed=5), "b.yaml")))
    c = expand(load_spec(spec_file(tmp_path, body.format(seed=6), "c.yaml")))
    assert len(a) == 8 and [p.key for p in a] == [p.key for p in b] and [p.key for p in a] != [p.key for p in c]
    draws = [p.sim["errors.inertia_scale"] for p in a]
    assert all(0.0 <= d <= 0.2 for d in draws) and len(set(draws[:4])) == 4
    assert draws[:4] == draws[4:]  # the same draws at every grid point
    amplitude = a[0].sim["load.amplitude"]
    assert len(amplitude) == 2 and amplitude[0] != amplitude[1]  # per_joint: one draw per joint


BAD = [
    ("duration: 0.1\nspeed: 3\n", "speed: unknown key, rule: one of base, controllers"),
    ("duration: -1\n", "duration: value is -1, rule: must be > 0"),
    ("duration: 0.1\naxes:\n  - param: drive.motor_damping\n    grid: {start: 1.0, stop: 2.0, num: 0}\n",
     "axes[0].grid.num: value is 0, rule: an integer >= 1"),
    ("duration: 0.1\naxes:\n  - param: drive.damping\n    values: [1.0]\n",
     "axes[0].param: 'drive.damping' is not a parameter, rule: a name from core/params_schema.yaml"),
    ("duration: 0.1\naxes:\n  - param: errors.inertia_scale\n    node: controller\n    values: [0.1]\n",
     "axes[0].node: errors.inertia_scale is not a controller parameter, rule: a node block that carries it"),
    ("duration: 0.1\naxes:\n  - param: drive.motor_damping\n    grid: {start: 0.0, stop: 2.0, num: 3, scale: log}\n",
     "axes[0].grid.start: start 0.0, stop 2.0, rule: a log grid needs start > 0"),
    ("duration: 0.1\naxes:\n  - param: drive.motor_damping\n    uniform: [0.0, 1.0]\n",
     "axes[0]: has uniform, rule: exactly one of values, grid"),
    ("duration: 0.1\naxes:\n  - param: drive.motor_damping\n    values: [1.0]\n    grid: {start: 1.0, stop: 2.0, num: 2}\n",
     "axes[0]: has values and grid, rule: exactly one of values, grid"),
    ("duration: 0.1\naxes:\n  - param: drive.motor_damping\n", "axes[0]: has none of values, grid, rule: exactly one"),

    ("duration: 0.1\ncontrollers: [blf_anbg, spline]\n",
     "point 1 (controller=spline): blfanbg_controller: controller.type: value is 'spline', rule one_of<>"),
    ("duration: 0.1\naxes:\n  - param: drive.motor_damping\n    values: [6.0, -1.0]\n",
     "point 1 (drive.motor_damping=-1.0): blfanbg_sim: drive.motor_damping: element 0 is -1.0, "
     "rule element_gt_eq<>: must be >= 0.0"),
    ("duration: 0.1\naxes:\n  - param: dt\n    node: sim\n    values: [0.001]\n",
     "point 0 (dt=0.001): dt: blfanbg_sim has 0.001 but blfanbg_controller has 0.0001, rule: both nodes must agree"),
    ("duration: 0.1\naxes:\n  - param: drive.motor_damping\n    values: [6.0, 6.0]\n",
     "point 1 (drive.motor_damping=6.0): is the same run as point 0, rule: every point of a sweep is a different run"),
    ("duration: 0.1\naxes:\n  - param: initial.position\n    values: [2.0]\n",
     "point 0 (initial.position=2.0): initial.position: element 0 is 2.0 but the constraint at t = 0"),
    # simulate's own rule on a run's length (simulation.run_steps): every point was recorded as an error and
    # the sweep exited 0
    ("duration: 1.0e+9\n", "point 0: duration: 1000000000.0 s is 10000000000000 steps, whose series need"),
    ("duration: 0.00001\n", "point 0: duration: 1e-05 s is shorter than one period dt = 0.0001 s"),
]


@pytest.mark.parametrize("body,needle", BAD)
def test_a_bad_spec_is_one_line_naming_the_field_and_the_rule(tmp_path, body, needle):
    path = spec_file(tmp_path, body)
    with pytest.raises(SpecError) as info:
        expand(load_spec(path))
    text = str(info.value)
    assert needle in text and "\n" not in text and text.startswith(path + ": ")
    assert isinstance(info.value, ValueError)


def test_a_missing_base_is_named(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("base: nowhere.yaml\nduration: 0.1\n")
    with pytest.raises(SpecError, match=r"base: .*nowhere.yaml does not exist, rule: a params file"):
        load_spec(str(path))


def test_the_shipped_example_spec_expands(tmp_path):
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    spec = load_spec(os.path.join(root, "config", "sweeps", "damping_torque.yaml"))
    points = expand(spec)
    assert len(points) == spec.grid_size() == 2 * 8 * 4
    assert {p.sim["drive.reading"] for p in points} == {"rm_joint_side"}


def test_a_variant_with_fewer_draws_is_a_prefix_of_the_full_study(tmp_path):
    """write_variant (the report's Monte Carlo section, tools/sweep_throughput.py): base made absolute, fields
    replaced, and the first draws of the seed kept, so a smaller study's points are a larger one's first."""
    from blfanbg_ros.study.spec import write_variant
    shipped = config("sweeps/montecarlo_table5.yaml")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    small = load_spec(write_variant(shipped, str(tmp_path / "a"), draws=3, duration=0.5, controllers=["smc"]))
    large = load_spec(write_variant(shipped, str(tmp_path / "b"), draws=5, duration=0.5, controllers=["smc"]))
    full = load_spec(shipped)
    assert os.path.isabs(small.base) and small.base == full.base
    assert (small.duration, small.controllers, small.random.draws, large.random.draws) == (0.5, ("smc",), 3, 5)
    assert small.random.seed == full.random.seed and small.axes == full.axes
    a, b = expand(small), expand(large)
    assert [p.key for p in a] == [p.key for p in b][:3] and len(set(p.key for p in b)) == 5
    with pytest.raises(SpecError, match=r"random: missing, rule: a spec with random draws"):
        write_variant(spec_file(tmp_path, "duration: 1.0\n"), str(tmp_path / "a"), draws=2)


@pytest.mark.parametrize("text, needle", [("", "spec: is empty, rule: a mapping of base, controllers"),
                                          ("- 1\n- 2\n", "spec: is [1, 2], rule: a mapping of base, controllers")])
def test_a_spec_that_is_no_mapping_is_named_as_the_spec(tmp_path, text, needle):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    with pytest.raises(SpecError) as info:
        load_spec(str(path))
    assert str(info.value).startswith(f"{path}: {needle}"), str(info.value)
