"""core.jit: the compile cache is shared by every copy of the same kernel sources, and only by those."""

import json
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np

from blfanbg_ros.core import jit
from blfanbg_ros.core import rigid_body as rb

from conftest import ROOT

_PROBE = textwrap.dedent("""
    import json, sys
    import numpy as np
    import blfanbg_ros.core.jit as jit
    from blfanbg_ros.core import rigid_body as rb
    from blfanbg_ros.core.arm import planar_chain
    rb.mass_matrix(planar_chain([2.0, 0.85], [0.35, 0.31], 9.81), np.array([0.3, -0.2]))
    s = rb.mass_matrix.stats
    print(json.dumps({"file": jit.__file__, "cache_dir": jit.cache_dir(),
                      "hits": sum(s.cache_hits.values()), "misses": sum(s.cache_misses.values())}))
""")


def _probe(package_parent: str, cwd: str) -> dict:
    env = dict(os.environ, PYTHONPATH=package_parent)
    env.pop("NUMBA_DISABLE_JIT", None)
    r = subprocess.run([sys.executable, "-c", _PROBE], env=env, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_copy_of_the_sources_elsewhere_loads_the_same_compiled_code(tmp_path):
    """A colcon install/ or a worktree is another absolute path: numba's own locator compiled it all again."""
    from blfanbg_ros.core.arm import planar_chain
    rb.mass_matrix(planar_chain([2.0, 0.85], [0.35, 0.31], 9.81), np.array([0.3, -0.2]))  # compiled and cached here
    copy = tmp_path / "elsewhere"
    shutil.copytree(os.path.join(ROOT, "blfanbg_ros"), copy / "blfanbg_ros",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    got = _probe(str(copy), str(tmp_path))
    assert got["file"].startswith(str(copy)), got  # the copy ran, not the checkout
    assert got["cache_dir"] == jit.cache_dir()
    assert (got["hits"], got["misses"]) == (1, 0), got


def test_changed_sources_get_their_own_cache(tmp_path):
    copy = tmp_path / "edited"
    shutil.copytree(os.path.join(ROOT, "blfanbg_ros"), copy / "blfanbg_ros",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    with open(copy / "blfanbg_ros" / "core" / "rbf.py", "a", encoding="utf-8") as f:
        f.write("\n# an edit\n")
    env = dict(os.environ, PYTHONPATH=str(copy))
    r = subprocess.run([sys.executable, "-c", "import blfanbg_ros.core.jit as j; print(j.cache_dir())"], env=env,
                       cwd=str(tmp_path), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() != jit.cache_dir()


def test_only_this_packages_functions_take_the_package_locator(tmp_path):
    inside = os.path.join(os.path.dirname(jit.__file__), "rbf.py")
    assert jit.PackageCacheLocator.from_function(rb.mass_matrix.py_func, inside) is not None
    outside = tmp_path / "user_module.py"
    outside.write_text("def f():\n    return 1\n")
    assert jit.PackageCacheLocator.from_function(rb.mass_matrix.py_func, str(outside)) is None
    import numba
    assert numba.config.CACHE_LOCATOR_CLASSES.split(",")[0] == "blfanbg_ros.core.jit.PackageCacheLocator"


def test_the_paper_arm_and_a_serial_chain_are_one_numba_type():
    """One specialisation of every kernel serves the closed form and the chains (URDF and planar arms): their
    Arm, PlantModel and ControllerParams type alike.  A writable closed-form slot on the chain arm made each
    kernel compile twice (about 3 min of cold compile each)."""
    import numba
    from blfanbg_ros.core.simulation import load_scenario
    paper, *chains = (load_scenario(os.path.join(ROOT, "config", c))
                      for c in ("step.yaml", "planar3_step.yaml", "ur5_step.yaml"))
    for chain in chains:
        assert numba.typeof(paper.plant.drive.arm) == numba.typeof(chain.plant.drive.arm)
        assert numba.typeof(paper.plant) == numba.typeof(chain.plant)
