"""The core (models, plant, controllers, references, metrics, integrator, simulation, ...) imports no ROS.

Each module is imported in a fresh interpreter with rclpy and every ROS message
package made unimportable; the import must still work, and no ROS module may
end up in sys.modules.
"""

import subprocess
import sys

import pytest

CORE = ["models", "plant", "integrator", "fastpath", "fastpath_control", "references", "gains", "barrier", "rbf",
        "controllers", "simulation", "metrics", "schema", "paper", "plotting", "run_series"]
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
    p = subprocess.run([sys.executable, "-c", PROBE % (ROS, "controller_node")], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode != 0 and "ROS module imported by the core" in p.stderr
