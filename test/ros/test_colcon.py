"""The package builds with colcon (ament_python) and its installed executables run.

What a Jazzy user does: ``colcon build``, ``source install/setup.bash``,
``ros2 run blfanbg_ros sim_node --ros-args --params-file ...``.  ``ros2 run``
executes ``install/blfanbg_ros/lib/blfanbg_ros/<name>``, so the test runs those
files directly (this machine has no ros2 CLI).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT
from ros_probe import stop, wait_exit

COLCON = os.path.join(os.path.dirname(sys.executable), "colcon")
PACKAGE_FILES = ("blfanbg_ros", "config", "launch", "urdf", "resource", "package.xml", "setup.py", "setup.cfg", "README.md")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    # colcon-common-extensions is a test dependency (requirements-dev.txt): missing, the test fails, not skips
    assert os.path.exists(COLCON), f"{COLCON} not found: pip install -r requirements-dev.txt"
    ws = tmp_path_factory.mktemp("colcon_ws")
    src = ws / "src" / "blfanbg_ros"
    src.mkdir(parents=True)
    for name in PACKAGE_FILES:
        path = os.path.join(ROOT, name)
        if os.path.isdir(path):
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        elif os.path.exists(path):
            shutil.copy2(path, src / name)
    env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    proc = subprocess.run([COLCON, "build", "--base-paths", "src", "--build-base", "build", "--install-base",
                           "install", "--event-handlers", "console_cohesion+"],
                          cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    # the installed copy has the checkout's sources at another path: it loads the code the test session's
    # warm-up compiled (core.jit.PackageCacheLocator) instead of compiling it all again.  numba's own cache log
    # of that one process says so (a snapshot of the shared cache folder would also see another test compiling)
    warm = subprocess.run(sourced(ws, f"{sys.executable} -m blfanbg_ros.core.warmup"), cwd=ws,
                          capture_output=True, text=True, timeout=900, env=dict(env, NUMBA_DEBUG_CACHE="1"))
    assert warm.returncode == 0, warm.stderr[-4000:]
    log = warm.stdout + warm.stderr
    assert "[cache] data loaded from" in log, log[-4000:]
    assert "[cache] data saved to" not in log, "the installed copy compiled instead of loading the cached kernel"
    where = subprocess.run(sourced(ws, f"{sys.executable} -c 'import blfanbg_ros.core.jit as j; print(j.__file__)'"),
                           cwd=ws, capture_output=True, text=True, timeout=120, env=env)
    assert str(ws / "install") in where.stdout, where.stdout + where.stderr
    return ws


def test_install_layout(workspace):
    install = workspace / "install"
    prefix = install / "blfanbg_ros"
    for rel in ("lib/blfanbg_ros/sim_node", "lib/blfanbg_ros/controller_node", "share/blfanbg_ros/package.xml",
                "share/blfanbg_ros/config/step.yaml", "share/blfanbg_ros/launch/bringup.launch.py",
                "share/blfanbg_ros/urdf/paper_2dof.urdf",
                "share/ament_index/resource_index/packages/blfanbg_ros",
                f"lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages/blfanbg_ros/core/"
                "params_schema.yaml"):
        assert (prefix / rel).exists(), rel
    for name in ("sim_node", "controller_node"):
        assert os.access(prefix / "lib" / "blfanbg_ros" / name, os.X_OK)
    assert (install / "setup.bash").exists()


def sourced(workspace, command):
    """``bash -c 'source install/setup.bash && exec COMMAND'`` in the workspace."""
    return ["bash", "-c", f"source {workspace / 'install' / 'setup.bash'} && exec {command}"]


def test_installed_nodes_run_a_lockstep_loop(workspace, ros_env):
    lib = workspace / "install" / "blfanbg_ros" / "lib" / "blfanbg_ros"
    cfg = workspace / "install" / "blfanbg_ros" / "share" / "blfanbg_ros" / "config" / "step.yaml"
    which = subprocess.run(sourced(workspace, f"{sys.executable} -c 'import blfanbg_ros; print(blfanbg_ros.__file__)'"),
                           capture_output=True, text=True, env=dict(ros_env), timeout=60, cwd=workspace)
    assert str(workspace / "install") in which.stdout, which.stdout + which.stderr
    # cwd = the workspace, so the source tree is not on sys.path: the installed package runs
    controller = ros_env.spawn(sourced(workspace, f"{lib / 'controller_node'} --ros-args --params-file {cfg}"),
                               cwd=workspace)
    sim = ros_env.spawn(sourced(workspace, f"{lib / 'sim_node'} --ros-args --params-file {cfg} "
                                           "-p timing.duration:=0.05"), cwd=workspace)
    rc, _, err = wait_exit(sim, timeout=120)
    assert rc == 0, err
    assert "finished: 500 steps" in err
    rc, _, err = stop(controller)
    assert rc == 0, err
    assert "stopped: 501 commands" in err
