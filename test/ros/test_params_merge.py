"""The offline loader merges a params file's blocks exactly as rclpy does (checked against rclpy itself)."""

from __future__ import annotations

import glob
import json
import os
import subprocess
import sys

import pytest

from conftest import CONFIG

from blfanbg_ros.core import schema

# Prints, for each node name and namespace given, the overrides rclpy parsed for it from the files in argv.
PROBE = r"""
import json, sys
import rclpy
from rclpy.node import Node
files, nodes = sys.argv[1].split(","), json.loads(sys.argv[2])
args = ["--ros-args"] + [a for f in files for a in ("--params-file", f)]
rclpy.init(args=args)
out = {}
for name, ns in nodes:
    node = Node(name, namespace=ns)
    out[node.get_fully_qualified_name()] = {
        k: (list(p.value) if isinstance(p.value, (list, tuple)) or type(p.value).__name__ == "array" else p.value)
        for k, p in node._parameter_overrides.items()}
    node.destroy_node()
rclpy.shutdown()
print(json.dumps(out))
"""


def rclpy_overrides(ros_env, path, namespace="/"):
    nodes = [[name, namespace] for name in schema.NODE_NAMES.values()]
    p = subprocess.run([sys.executable, "-c", PROBE, path, json.dumps(nodes)], env=dict(ros_env),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout.strip().splitlines()[-1])
    return {n: got[schema.node_fqn(n, namespace)] for n in schema.NODE_NAMES}


ORDERS = {
    "node_block_first": "blfanbg_sim:\n  ros__parameters:\n    dt: 0.001\n    torque:\n      max: [9.0, 9.0]\n"
                        "/**:\n  ros__parameters:\n    dt: 0.002\n"
                        "blfanbg_controller:\n  ros__parameters:\n    dt: 0.003\n",
    "patterns": "/*:\n  ros__parameters:\n    dt: 0.002\n"
                "/**/blfanbg_sim:\n  ros__parameters:\n    dt: 0.004\n"
                "/blfanbg_sim:\n  ros__parameters:\n    torque:\n      min: [-1.0, -1.0]\n"
                "blfanbg_controller:\n  ros__parameters:\n    pd:\n      kp: [1.0, 1.0]\n"
                "/**:\n  ros__parameters:\n    joints: [a, b]\n",
}


@pytest.mark.parametrize("name", sorted(os.path.basename(p) for p in glob.glob(os.path.join(CONFIG, "*.yaml"))))
def test_shipped_configs_merge_as_rclpy_merges_them(ros_env, name):
    path = os.path.join(CONFIG, name)
    assert rclpy_overrides(ros_env, path) == schema.read_params_file(path)


@pytest.mark.parametrize("case", sorted(ORDERS))
def test_block_order_and_patterns_merge_as_rclpy_merges_them(ros_env, tmp_path, case):
    path = tmp_path / f"{case}.yaml"
    path.write_text(ORDERS[case], encoding="utf-8")
    assert rclpy_overrides(ros_env, str(path)) == schema.read_params_file(str(path))
    arm = tmp_path / "arm.yaml"
    arm.write_text(ORDERS["patterns"].replace("/**/blfanbg_sim", "/arm/blfanbg_sim").replace("/*:", "/*/*:"))
    assert rclpy_overrides(ros_env, str(arm), "/arm") == schema.read_params_file(str(arm), namespace="/arm")
