"""The URDF arms' shipped configs: written by the gain rule, every controller runs, BLF-ANBG keeps the constraints."""

import os
import subprocess
import sys

import numpy as np
import pytest

from blfanbg_ros.core.controllers import CONTROLLERS
from blfanbg_ros.core.simulation import load_scenario, simulate

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIGS = ["ur5_step.yaml", "panda_periodic.yaml"]


def cfg(name):
    return os.path.join(ROOT, "config", name)


def test_shipped_configs_are_what_the_rule_writes(tmp_path):
    before = {name: open(cfg(name), encoding="utf-8").read() for name in CONFIGS}
    p = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "make_arm_configs.py")], capture_output=True,
                       text=True, timeout=300)
    after = {name: open(cfg(name), encoding="utf-8").read() for name in CONFIGS}
    for name, text in before.items():  # put back what was there, whatever the outcome
        with open(cfg(name), "w", encoding="utf-8") as f:
            f.write(text)
    assert p.returncode == 0, p.stderr
    assert after == before, "a config differs from tools/make_arm_configs.py's output: regenerate it"


@pytest.mark.parametrize("name", CONFIGS)
def test_blf_anbg_keeps_the_constraints_on_the_urdf_arm(name):
    sc = load_scenario(cfg(name))
    assert sc.sim["arm.model"] == "urdf" and len(sc.joints) in (6, 7)
    r = simulate(sc, "blf_anbg", duration=1.0)
    margin = np.minimum(r.q - r.y_min, r.y_max - r.q)
    assert margin.min() > 0.0
    assert np.all(np.isfinite(r.tau_sat)) and np.all(np.abs(r.tau_sat) <= r.tau_max + 1e-12)
    moved = np.abs(r.q[-1] - r.q[0])
    assert moved.max() > 0.05  # it really followed the reference somewhere


@pytest.mark.parametrize("name", CONFIGS)
@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
def test_every_controller_runs_on_the_urdf_arm(name, controller):
    r = simulate(load_scenario(cfg(name)), controller, duration=0.05)
    assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.tau_sat))
    assert np.all(r.tau_sat <= r.tau_max + 1e-12) and np.all(r.tau_sat >= r.tau_min - 1e-12)
