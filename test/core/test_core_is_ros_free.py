"""Every module under blfanbg_ros/core/ imports no ROS.

Each module is imported in a fresh interpreter with rclpy and every ROS message
package made unimportable; the import must still work, and no ROS module may
end up in sys.modules.
"""

import os
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
PKG = os.path.join(os.path.dirname(os.path.dirname(HERE)), "blfanbg_ros")


def modules_under(layer):
    """Dotted names (below blfanbg_ros) of every module in one layer's folder, walked, not listed."""
    out = []
    for folder, _, files in os.walk(os.path.join(PKG, layer)):
        rel = os.path.relpath(folder, PKG).replace(os.sep, ".")
        out += [f"{rel}.{f[:-3]}" for f in files if f.endswith(".py") and f != "__init__.py"]
    return sorted(out)


# the ROS-free layers: core (and the paper report built on it)
CORE = modules_under("core") + modules_under("paper")
ROS = ["rclpy", "rosidl_runtime_py", "sensor_msgs", "std_msgs", "rosgraph_msgs", "diagnostic_msgs",
       "builtin_interfaces", "rcl_interfaces", "trajectory_msgs", "std_srvs"]

PROBE = """
import importlib.abc, sys
ROS = set(%r)
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ROS:
            raise ImportError("ROS module imported by the core: " + name)
        return None
sys.meta_path.insert(0, Block())
import blfanbg_ros.%s
leaked = sorted(m for m in sys.modules if m.split(".")[0] in ROS)
assert not leaked, leaked
"""


@pytest.mark.parametrize("module", CORE)
def test_core_module_imports_without_ros(module):
    p = subprocess.run([sys.executable, "-c", PROBE % (ROS, module)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]


def test_the_probe_catches_a_ros_import():
    """The same probe on a node module must fail, or the test above proves nothing."""
    p = subprocess.run([sys.executable, "-c", PROBE % (ROS, "ros.controller_node")], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode != 0 and "ROS module imported by the core" in p.stderr
