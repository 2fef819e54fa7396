"""The URDF arms' shipped configs: written by the gain rule, every controller runs, BLF-ANBG keeps the constraints."""

import os
import subprocess
import sys

import numpy as np
import pytest

from blfanbg_ros.core.controllers import CONTROLLERS
from blfanbg_ros.core.simulation import load_scenario, simulate

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIGS = ["ur5_step.yaml", "panda_periodic.yaml", "step_1khz.yaml", "periodic_1khz.yaml", "ur5_step_1khz.yaml",
           "panda_periodic_1khz.yaml"]
URDF_CONFIGS = ["ur5_step.yaml", "panda_periodic.yaml"]


def cfg(name):
    return os.path.join(ROOT, "config", name)


@pytest.mark.slow  # ~10 s: writes every shipped config again from the rule
def test_shipped_configs_are_what_the_rule_writes(tmp_path):
    """The generator writes into a temporary folder, never over the shipped files: the tests that read them run
    beside this one (make test's parallel pass), and a rewrite in place once handed one a half-written file."""
    p = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "make_arm_configs.py"), "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert sorted(os.listdir(tmp_path)) == sorted(CONFIGS)
    for name in CONFIGS:
        with open(cfg(name), encoding="utf-8") as shipped, open(tmp_path / name, encoding="utf-8") as written:
            assert written.read() == shipped.read(), f"{name} differs from tools/make_arm_configs.py's output: regenerate it"


@pytest.mark.parametrize("name", URDF_CONFIGS)
def test_blf_anbg_keeps_the_constraints_on_the_urdf_arm(name):
    sc = load_scenario(cfg(name))
    assert sc.sim["arm.model"] == "urdf" and len(sc.joints) in (6, 7)
    r = simulate(sc, "blf_anbg", duration=1.0)
    margin = np.minimum(r.q - r.y_min, r.y_max - r.q)
    assert margin.min() > 0.0
    assert np.all(np.isfinite(r.tau_sat)) and np.all(np.abs(r.tau_sat) <= r.tau_max + 1e-12)
    moved = np.abs(r.q[-1] - r.q[0])
    assert moved.max() > 0.05  # it really followed the reference somewhere


@pytest.mark.parametrize("name", URDF_CONFIGS)
@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
def test_every_controller_runs_on_the_urdf_arm(name, controller):
    r = simulate(load_scenario(cfg(name)), controller, duration=0.05)
    assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.tau_sat))
    assert np.all(r.tau_sat <= r.tau_max + 1e-12) and np.all(r.tau_sat >= r.tau_min - 1e-12)


def test_the_shipped_paper_urdf_is_eq51_with_table1():
    """urdf/paper_2dof.urdf is what rigid_body.two_link_urdf writes from Table 1, and as a chain it is eq. 51."""
    from blfanbg_ros.core import arm as A
    from blfanbg_ros.core.rigid_body import two_link_urdf
    from blfanbg_ros.core.urdf import load_chain
    path = os.path.join(ROOT, "urdf", "paper_2dof.urdf")
    with open(path, encoding="utf-8") as f:
        assert f.read() == two_link_urdf([0.5, 0.5], [1.0, 1.0])
    chain, names = load_chain(path)
    assert names == ["joint1", "joint2"]
    closed, urdf_arm = A.two_link_arm([0.5, 0.5], [1.0, 1.0], 9.81), A.chain_arm(chain)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, dq = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)
        np.testing.assert_allclose(A.mass_matrix(urdf_arm, q), A.mass_matrix(closed, q), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(A.coriolis_matrix(urdf_arm, q, dq), A.coriolis_matrix(closed, q, dq),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(A.gravity(urdf_arm, q), A.gravity(closed, q), rtol=1e-12, atol=1e-12)
