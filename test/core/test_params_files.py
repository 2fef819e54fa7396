"""Params files as rcl reads them: the /** wildcard, file order, own blocks; the shipped configs' layout.

rclpy (Jazzy) applies every block whose key matches the node's fully qualified
name, in file order, a later value replacing an earlier one;
test/ros/test_params_merge.py checks this loader against rclpy itself.
"""

import glob
import json
import os

import pytest
import yaml

from blfanbg_ros.core import schema
from blfanbg_ros.core.schema import ConfigFileError, ParameterError, load_params_file, read_params_file

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIGS = sorted(glob.glob(os.path.join(ROOT, "config", "*.yaml")))
# What each node got from each config when every config still repeated the shared blocks in both node
# blocks (commit b3d3160, before the /** layout), frozen as data: the /** layout must not change a value.
BEFORE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "config_params_b3d3160.json")
SHARED = ("joints", "dt", "arm.", "drive.", "friction.", "torque.")
# Values changed on purpose since the snapshot: the drive reading of the configs with Table 1's drive (the four
# paper configs and, later, the planar chain that uses the same drive), chosen by the default-reading criterion
# (README, *Paper notes* 2; test_sensitivity checks the criterion picks it)
CHANGED_SINCE = {name: {"drive.reading": "rm_joint_side"}
                 for name in ("step.yaml", "periodic.yaml", "step_table5.yaml", "periodic_table5.yaml",
                              "planar3_step.yaml")}


def write(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_shipped_configs_give_each_node_what_its_own_block_gave_before():
    with open(BEFORE, encoding="utf-8") as stream:
        before = json.load(stream)
    # every file of the snapshot is still shipped; files added after it (the generated *_1khz.yaml sets, checked
    # against their generator in test_arm_configs.py) have no "before"
    assert set(before) <= {os.path.basename(p) for p in CONFIGS}
    for name, changes in CHANGED_SINCE.items():
        for node in before[name].values():
            assert set(changes) <= set(node)
            node.update(changes)
    for path in [p for p in CONFIGS if os.path.basename(p) in before]:
        raw = read_params_file(path)
        got = {schema.NODE_NAMES[n]: raw[n] for n in ("sim", "controller")}
        # a parameter added to the schema after the snapshot (plant.substeps) is spelled out at its default
        for block, node in schema.NODE_NAMES.items():
            defaults = schema.defaults(block)
            for name in set(got[node]) - set(before[os.path.basename(path)][node]):
                assert got[node].pop(name) == defaults[name], (path, node, name)
        assert got == before[os.path.basename(path)], os.path.basename(path)
        # the same values with the same types (20.0 stays a double, a count stays an integer)
        for node, values in got.items():
            for name, value in values.items():
                assert type(value) is type(before[os.path.basename(path)][node][name]), (path, node, name)


def test_shipped_configs_state_the_shared_model_once():
    """The arm, drive, friction and torque blocks live in /** only: an edit cannot leave one node stale."""
    for path in CONFIGS:
        with open(path, encoding="utf-8") as stream:
            doc = yaml.safe_load(stream)
        assert list(doc) == ["/**", "blfanbg_sim", "blfanbg_controller"], path
        for node in ("blfanbg_sim", "blfanbg_controller"):
            flat = {}
            schema._flatten("", doc[node]["ros__parameters"], flat)
            assert not [k for k in flat if k.startswith(SHARED)], (path, node)
        shared = {}
        schema._flatten("", doc["/**"]["ros__parameters"], shared)
        assert all(k.startswith(SHARED) for k in shared), path


def test_blocks_apply_in_file_order_as_rclpy_does(tmp_path):
    """A node block written before /** is overridden by it; after it, it overrides it."""
    node_first = write(tmp_path, "blfanbg_sim:\n  ros__parameters:\n    dt: 0.001\n"
                                 "/**:\n  ros__parameters:\n    dt: 0.002\n"
                                 "blfanbg_controller:\n  ros__parameters: {}\n")
    raw = read_params_file(node_first)
    assert raw["sim"]["dt"] == 0.002 and raw["controller"]["dt"] == 0.002
    node_last = write(tmp_path, "/**:\n  ros__parameters:\n    dt: 0.002\n"
                                "blfanbg_sim:\n  ros__parameters:\n    dt: 0.001\n", "last.yaml")
    raw = read_params_file(node_last)
    assert raw["sim"]["dt"] == 0.001 and raw["controller"]["dt"] == 0.002


def test_wildcard_patterns_match_as_rcl_matches_them(tmp_path):
    path = write(tmp_path, "/*:\n  ros__parameters:\n    dt: 0.002\n"
                           "/**/blfanbg_sim:\n  ros__parameters:\n    initial:\n      position: [0.1, 0.0]\n"
                           "/blfanbg_controller:\n  ros__parameters:\n    pd:\n      kp: [7.0, 7.0]\n")
    b = load_params_file(path)
    assert b["sim"]["dt"] == b["controller"]["dt"] == 0.002
    assert b["sim"]["initial.position"] == [0.1, 0.0] and b["controller"]["pd.kp"] == [7.0, 7.0]
    assert schema.block_matches("/**", "/arm/blfanbg_sim") and not schema.block_matches("/*", "/arm/blfanbg_sim")
    assert schema.block_matches("/**/blfanbg_sim", "/arm/blfanbg_sim")
    assert not schema.block_matches("/**/blfanbg_sim", "/blfanbg_controller")
    other_ns = write(tmp_path, "/arm/blfanbg_sim:\n  ros__parameters:\n    dt: 0.002\n", "ns.yaml")
    assert read_params_file(other_ns)["sim"] == {}  # another namespace's block: rclpy leaves it out too
    with pytest.raises(ConfigFileError, match=r"unknown node block '/arm/other'"):
        read_params_file(write(tmp_path, "/arm/other:\n  ros__parameters: {}\n", "typo.yaml"))
    assert read_params_file(other_ns, namespace="/arm")["sim"] == {"dt": 0.002}


def test_a_wildcard_holds_only_what_both_nodes_declare(tmp_path):
    """The controller node refuses initial.position at start-up, so the offline loader refuses it too."""
    path = write(tmp_path, "/**:\n  ros__parameters:\n    initial:\n      position: [0.1, 0.0]\n"
                           "blfanbg_sim:\n  ros__parameters: {}\nblfanbg_controller:\n  ros__parameters: {}\n")
    with pytest.raises(ParameterError) as err:
        load_params_file(path)
    assert str(err.value) == (f"{path}: /**: initial.position: unknown parameter for blfanbg_controller (it belongs "
                              "to the blfanbg_sim block), rule: a block that matches both nodes holds only what both "
                              "declare")


@pytest.mark.parametrize("text,needle", [
    ("", "empty file, rule: a ROS 2 params file has a block for each node"),
    ("# nothing but a comment\n", "empty file, rule"),
    ("blfanbg_sim:\n  ros__parameters:\n    dt: 0.0001\n", "no blfanbg_controller block, rule: a params file names "
                                                            "each node"),
    ("/**:\n  ros__parameters:\n    dt: 0.0001\nblfanbg_controller:\n  ros__parameters: {}\n",
     "no blfanbg_sim block"),
    ("blfanbg_sim:\n  ros__parameters:\nblfanbg_controller:\n  ros__parameters: {}\n",
     "block 'blfanbg_sim': ros__parameters is empty"),
    ("blfanbg-sim:\n  ros__parameters: {}\n", "block 'blfanbg-sim' is not a node name"),
])
def test_files_that_would_run_a_node_on_defaults_are_refused(tmp_path, text, needle):
    with pytest.raises(ConfigFileError) as err:
        load_params_file(write(tmp_path, text))
    assert needle in str(err.value) and len(str(err.value).splitlines()) == 1


def test_a_broken_value_is_named_before_a_missing_block(tmp_path):
    path = write(tmp_path, "blfanbg_sim:\n  ros__parameters:\n    dt: -1.0\n")
    with pytest.raises(ParameterError, match="dt: value is -1.0, rule gt<>"):
        load_params_file(path)


def test_overrides_file_holds_node_blocks_with_checked_values(tmp_path):
    """bringup's overrides: each node's own block (what beats the config's block), values in canonical type."""
    import yaml
    from blfanbg_ros.core import schema
    path = schema.write_overrides_file(str(tmp_path / "o.yaml"), {
        "sim": {"timing.duration": 2.0, "timing.mode": "lockstep"},
        "controller": {"controller.type": "smc", "use_sim_time": True}})
    doc = yaml.safe_load(open(path))
    assert doc == {"blfanbg_sim": {"ros__parameters": {"timing.duration": 2.0, "timing.mode": "lockstep"}},
                   "blfanbg_controller": {"ros__parameters": {"controller.type": "smc", "use_sim_time": True}}}
    assert isinstance(doc["blfanbg_sim"]["ros__parameters"]["timing.duration"], float)  # rcl: a double
    with pytest.raises(schema.ParameterError, match=r"^timing\.duration: expected double, got integer"):
        schema.write_overrides_file(str(tmp_path / "i.yaml"), {"sim": {"timing.duration": 2}})
    with pytest.raises(schema.ParameterError, match=r"^controller\.type: unknown parameter for blfanbg_sim"):
        schema.write_overrides_file(str(tmp_path / "p.yaml"), {"sim": {"controller.type": "smc"}})
    with pytest.raises(schema.ParameterError, match=r"^controller\.type"):
        schema.write_overrides_file(str(tmp_path / "q.yaml"), {"controller": {"controller.type": "nope"}})
