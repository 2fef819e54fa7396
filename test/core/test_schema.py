"""The parameter schema: configs load, every rule names the parameter and the rule."""

import glob
import math
import os
import re
import sys

import pytest
import yaml

from blfanbg_ros.core import schema
from blfanbg_ros.core.schema import ConfigFileError, ParameterError, load_params_file, validate_params
from blfanbg_ros.core.simulation import load_scenario

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIGS = sorted(glob.glob(os.path.join(ROOT, "config", "*.yaml")))


def test_shipped_configs_exist_and_load():
    names = {os.path.basename(p) for p in CONFIGS}
    assert {"step.yaml", "periodic.yaml", "step_table5.yaml", "periodic_table5.yaml"} <= names
    for path in CONFIGS:
        blocks = load_params_file(path)
        raw = yaml.safe_load(open(path))
        assert set(raw) == {"/**", "blfanbg_sim", "blfanbg_controller"}
        assert blocks["sim"]["joints"] == blocks["controller"]["joints"]


def test_shipped_configs_spell_out_every_scenario_parameter():
    """A user reads a config to see every choice of a run; a new schema entry must be added to each."""
    for path in CONFIGS:
        raw = schema.read_params_file(path)
        for block in ("sim", "controller"):
            missing = sorted(set(schema.params_for(block, "scenario")) - set(raw[block]))
            assert not missing, f"{os.path.basename(path)}: {block} lacks {missing}"


def test_paper_values_in_configs():
    s = load_params_file(os.path.join(ROOT, "config", "step_table5.yaml"))
    assert s["sim"]["errors.inertia_scale"] == 0.15 and s["sim"]["errors.coriolis_scale"] == 0.25
    assert s["sim"]["load.amplitude"] == [10.0, 10.0]
    c = load_params_file(os.path.join(ROOT, "config", "periodic.yaml"))["controller"]
    assert c["reference.amplitude"] == [0.8, 0.9] and c["bounds.lower.offset"] == [-1.1, -1.1]
    assert c["gains.surface1.delta"] == [2000.0, 2000.0] and c["network.q_diag"] == [60.0] * 4


@pytest.mark.parametrize("node,name,value,needle", [
    ("controller", "gains.surface1.beta", [1.5, 0.5], "gains.surface1.beta: element 0 is 1.5, rule element_open_bounds<>: must be in (0, 1)"),
    ("controller", "gains.surface2.zeta", [0.05, 0.0], "gains.surface2.zeta: element 1 is 0.0"),
    ("controller", "gains.surface1.xi", [2500.0, 1800.0], "gains.surface1.delta: element 0 is 2000.0 and gains.surface1.xi is 2500.0, rule: delta > xi"),
    ("controller", "gains.surface1.alpha", [0.0, 1.0], "gains.surface1.alpha: element 0 is 0.0, rule element_gt<>"),
    ("controller", "network.psi", -1.0, "network.psi: value is -1.0, rule gt<>: must be > 0.0"),
    ("controller", "network.q_diag", [60.0, 60.0, -1.0, 60.0], "network.q_diag: element 2 is -1.0"),
    ("controller", "network.q_diag", [60.0, 60.0], "network.q_diag: has 2 elements, rule size_of_twice_joints<>"),
    ("controller", "bounds.lower.offset", [1.5, -0.3], "rule: y_min(t) < y_max(t) for all t"),
    ("sim", "torque.min", [30.0, -20.0], "torque.min: element 0 is 30.0 and torque.max is 20.0, rule: torque.min < torque.max"),
    ("sim", "dt", 0.0, "dt: value is 0.0, rule gt<>: must be > 0.0"),
    ("sim", "dt", 1, "dt: expected double, got integer 1 (write 1.0 for a double)"),
    ("sim", "arm.link_masses", [0.5, 0.5, 0.5], "arm.link_masses: has 3 elements, rule: two_link needs one per joint (2)"),
    ("sim", "joints", ["a", "a"], "joints: 'a' appears twice, rule unique<>"),
    ("sim", "joints", ["a", "b", "c"], "drive.gear_ratio: has 2 elements"),
    ("sim", "drive.reading", "sideways", "drive.reading: value is 'sideways', rule one_of<>"),
    ("sim", "friction.viscous", [float("nan"), 1.0], "friction.viscous: element 0 is nan, rule finite"),
    ("controller", "gains.surface1.zeta", "0.5", "gains.surface1.zeta: expected double_array, got string '0.5'"),
])
def test_bad_values_name_parameter_and_rule(node, name, value, needle):
    with pytest.raises(ParameterError) as exc:
        validate_params(node, {name: value})
    assert needle in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_unknown_and_misplaced_parameters():
    with pytest.raises(ParameterError, match="gains.surface9.alpha: unknown parameter for blfanbg_controller"):
        validate_params("controller", {"gains.surface9.alpha": [1.0, 1.0]})
    with pytest.raises(ParameterError, match="belongs to the blfanbg_controller block"):
        validate_params("sim", {"pd.kp": [1.0, 1.0]})


def test_two_link_needs_two_joints():
    over = {"joints": ["a", "b", "c"], "arm.link_masses": [1.0] * 3, "arm.link_lengths": [1.0] * 3}
    for k, p in schema.params_for("sim").items():
        if p.type == "double_array" and ("size_of_joints<>", ()) in p.validation and k not in over:
            over[k] = [p.default[0]] * 3
    with pytest.raises(ParameterError, match="two_link .eq. 51. has exactly 2 joints"):
        validate_params("sim", over)
    over["arm.model"] = "planar_chain"
    assert validate_params("sim", over)["arm.model"] == "planar_chain"


def test_max_state_age_needs_time_source_stamps():
    with pytest.raises(ParameterError) as exc:
        validate_params("controller", {"timing.max_state_age": 0.5})  # time_source steps, the default
    assert str(exc.value).startswith("timing.max_state_age: is 0.5 s with timing.time_source steps, rule: a state's "
                                     "age needs timing.time_source stamps")
    assert validate_params("controller", {"timing.max_state_age": 0.5, "timing.time_source": "stamps"}) is not None
    with pytest.raises(ParameterError, match="timing.max_state_age: value is -1"):
        validate_params("controller", {"timing.max_state_age": -1.0, "timing.time_source": "stamps"})


def write(tmp_path, text):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return str(p)


def test_bad_files_give_one_line_errors(tmp_path):
    with pytest.raises(ConfigFileError, match="no such file"):
        load_params_file(str(tmp_path / "missing.yaml"))
    with pytest.raises(ConfigFileError, match=r"malformed YAML at line 3, column 1"):
        load_params_file(write(tmp_path, "blfanbg_sim:\n  ros__parameters: [\n"))
    with pytest.raises(ConfigFileError, match="not a ROS 2 params file"):
        load_params_file(write(tmp_path, "- 1\n- 2\n"))
    with pytest.raises(ConfigFileError, match="has no ros__parameters"):
        load_params_file(write(tmp_path, "blfanbg_sim:\n  dt: 0.1\n"))
    with pytest.raises(ConfigFileError, match="unknown node block 'other'"):
        load_params_file(write(tmp_path, "other:\n  ros__parameters: {}\n"))
    with pytest.raises(ConfigFileError, match="ros__parameters is 5, rule: a mapping of parameter names"):
        load_params_file(write(tmp_path, "blfanbg_sim:\n  ros__parameters: 5\n"))
    with pytest.raises(ConfigFileError, match=r"blfanbg_controller: pd.kp: \[5.0, 5\] mixes double and integer"):
        load_params_file(write(tmp_path, "blfanbg_controller:\n  ros__parameters:\n    pd:\n      kp: [5.0, 5]\n"))
    with pytest.raises(ConfigFileError, match=r": /\*\*: friction.viscous: \[5.0, 5\] mixes"):  # the block as written
        load_params_file(write(tmp_path, "/**:\n  ros__parameters:\n    friction:\n      viscous: [5.0, 5]\n"))


def test_numbers_are_read_as_rcl_reads_them(tmp_path):
    """1e3 is a double for rcl (strtod) but a string for YAML 1.1; the offline tools read it as rcl does."""
    path = write(tmp_path, "blfanbg_sim:\n  ros__parameters:\n    torque:\n      max: [2e1, 20.0]\n"
                           "      min: [-2.0e1, -20.0]\nblfanbg_controller:\n  ros__parameters: {}\n")
    sim = load_params_file(path)["sim"]
    assert sim["torque.max"] == [20.0, 20.0] and sim["torque.min"] == [-20.0, -20.0]
    assert all(type(v) is float for v in sim["torque.max"])


def test_libyaml_reads_every_shipped_file_as_the_pure_python_loader_does():
    """The schema and every config are parsed by libyaml where PyYAML has it (speed); the documents, rcl's
    number rule included, must be exactly the pure-Python SafeLoader's."""
    class PurePython(yaml.SafeLoader):
        pass
    PurePython.yaml_implicit_resolvers = {k: list(v) for k, v in schema._RclLoader.yaml_implicit_resolvers.items()}
    files = [schema.SCHEMA_PATH] + sorted(glob.glob(os.path.join(ROOT, "config", "**", "*.yaml"), recursive=True))
    assert len(files) > 10
    for path in files:
        text = open(path, encoding="utf-8").read()
        assert yaml.load(text, Loader=schema._RclLoader) == yaml.load(text, Loader=PurePython), path  # noqa: S506
    assert schema.load_schema() == schema.load_schema.__wrapped__()
    doc = "a: 1e3\nb: [2.0e-1, 3]\nc: 'x'\nd: .5E+2\n"
    assert yaml.load(doc, Loader=schema._RclLoader) == {"a": 1000.0, "b": [0.2, 3], "c": "x", "d": 50.0}  # noqa: S506
    if getattr(yaml, "__with_libyaml__", False):
        assert issubclass(schema._RclLoader, yaml.CSafeLoader)


def test_output_file_must_be_creatable(tmp_path):
    """Checked by the nodes at start-up only (the offline tools never write it): validate_params accepts it."""
    assert validate_params("sim", {"output.series": "/nonexistent_blfanbg_dir/run.npz"})  # offline: ignored
    with pytest.raises(ParameterError, match=r"output.series: directory /nonexistent_blfanbg_dir does not exist, "
                                             r"rule: must be empty or a file in an existing, writable directory"):
        schema.check_output_file("output.series", "/nonexistent_blfanbg_dir/run.npz")
    schema.check_output_file("output.series", str(tmp_path / "run.npz"))  # fine
    schema.check_output_file("output.series", "")                         # off
    assert not list(tmp_path.iterdir())                                     # the probe file is gone
    with pytest.raises(ParameterError, match=rf"output.series: {tmp_path} is a directory, rule: must be empty or"):
        schema.check_output_file("output.series", str(tmp_path))
    with pytest.raises(ParameterError, match=r"--json: nothere/ is a directory"):  # would be made one by open()
        schema.check_output_file("--json", "nothere/")
    with pytest.raises(ParameterError, match=r"--json: directory /nonexistent_blfanbg_dir does not exist, "
                                             r"rule: must be a file in an existing, writable directory$"):
        schema.check_output_file("--json", "/nonexistent_blfanbg_dir/m.json")  # a command's option names a file


def test_output_dir_must_be_a_directory_that_can_be_made_and_written(tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for path, needle in ((a_file, f"--out: {a_file} exists and is not a directory"),
                         (a_file / "sub" / "deeper", f"--out: {a_file} is not a directory"),
                         ("/proc/blfanbg_out", "--out: directory /proc is not writable"),
                         ("", "--out: '' is not a directory name"), ("a\0b", "--out: 'a\\x00b' is not a directory name")):
        with pytest.raises(ParameterError, match="^" + re.escape(needle) + ".*, rule: must be a directory that"):
            schema.check_output_dir("--out", str(path))
    schema.check_output_dir("--out", str(tmp_path / "new" / "deeper"))  # creatable: fine, and not created
    schema.check_output_dir("--out", str(tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_blocks_must_agree_on_joints_and_dt(tmp_path):
    path = write(tmp_path, "blfanbg_sim:\n  ros__parameters:\n    dt: 0.001\nblfanbg_controller:\n  ros__parameters: {}\n")
    with pytest.raises(ParameterError, match="dt: blfanbg_sim has 0.001 but blfanbg_controller has 0.0001"):
        load_params_file(path)


def test_start_outside_bounds_rejected():
    path = os.path.join(ROOT, "config", "step.yaml")
    with pytest.raises(ParameterError, match=r"^" + re.escape(path) + r": initial.position: element 0 is -0.5 .* "
                                             r"rule: the start must lie strictly inside"):  # the file, as for any rule
        load_scenario(path, {"sim": {"initial.position": [-0.5, 0.0]}})


def test_schema_entries_are_complete():
    for name, p in schema.load_schema().items():
        assert p.description and p.nodes, name
        schema.validate_value(name, p.default, len(schema.load_schema()["joints"].default))


def test_generated_docs_are_current():
    with open(os.path.join(ROOT, "docs", "parameters.md"), encoding="utf-8") as stream:
        assert stream.read() == schema.render_docs(), "run `make docs` (blfanbg docs --out docs/parameters.md)"


def test_a_value_checked_once_is_answered_the_same_way_again():
    """validate_value remembers the values that passed (a sweep checks the same base values at every point):
    a repeat gets the same canonical value, a fresh list each time, and what == confuses stays apart."""
    first = schema.validate_value("torque.max", [20.0, 20.0], 2)
    again = schema.validate_value("torque.max", [20.0, 20.0], 2)
    assert first == again == [20.0, 20.0] and first is not again
    again.append(1.0)   # a caller's change to its copy reaches no one else
    assert schema.validate_value("torque.max", [20.0, 20.0], 2) == [20.0, 20.0]
    for _ in range(2):  # 20 == 20.0 and hashes alike, but rclpy refuses an integer for a double
        with pytest.raises(ParameterError, match="torque.max: expected double_array"):
            schema.validate_value("torque.max", [20, 20], 2)
    for _ in range(2):  # a failure is not remembered as a pass
        with pytest.raises(ParameterError, match="dt: value is -0.001"):
            schema.validate_value("dt", -1e-3, 2)
    with pytest.raises(ParameterError, match="has 2 elements"):   # the joint count is part of the question
        schema.validate_value("torque.max", [20.0, 20.0], 3)
    signs = [math.copysign(1.0, schema.validate_value("reference.offset", [z, 1.0], 2)[0]) for z in (0.0, -0.0)]
    assert signs == [1.0, -1.0]   # 0.0 == -0.0 too


def test_the_shipped_config_folder_is_the_checkouts_or_an_installs(tmp_path, monkeypatch):
    """paper, bench and arm-config read config/ through schema.shipped_config_dir: the checkout's here; an
    install (colcon, pip with data_files) has it under <prefix>/share/blfanbg_ros/config."""
    assert schema.shipped_config_dir() == os.path.join(ROOT, "config")
    package = tmp_path / "site-packages" / "blfanbg_ros"   # an installed package: no config/ beside it
    package.mkdir(parents=True)
    share = tmp_path / "prefix" / "share" / "blfanbg_ros" / "config"
    share.mkdir(parents=True)
    (share / "step.yaml").write_text("x")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "nothing") + os.pathsep + str(tmp_path / "prefix"))
    assert schema.shipped_config_dir(str(package)) == str(share)
    monkeypatch.setenv("AMENT_PREFIX_PATH", "")
    monkeypatch.setattr(sys, "prefix", str(tmp_path / "empty_prefix"))
    assert schema.shipped_config_dir(str(package)) == str(tmp_path / "site-packages" / "config")  # none: named
