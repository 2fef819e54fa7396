"""MuJoCo as an independent plant (blfanbg_ros/plants/mujoco_plant.py): the oracle and the closed loop.

MuJoCo computes M, C dq and G from the URDF with its own compiler and algorithms, so agreement with the
builtin plant (core/plant.py, core/rigid_body.py, eq. 51) checks our dynamics against code they share
nothing with.  mujoco is pinned in requirements-dev.txt; these tests import it and fail without it.
"""

import os
import sys

import numpy as np
import pytest

import mujoco

from blfanbg_ros.core import plant as P
from blfanbg_ros.core.simulation import PlantRunner, load_scenario, simulate
from blfanbg_ros.plants import plant_runner
from blfanbg_ros.plants import mujoco_plant as MP
from blfanbg_ros.plants.closed_loop import simulate_stepwise

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIG = os.path.join(ROOT, "config")

PAPER, UR5, PANDA, PLANAR3 = (f"{CONFIG}/{c}.yaml" for c in ("step", "ur5_step", "panda_periodic", "planar3_step"))

# ---------------------------------------------------------------- (1) open loop: ddq against ddq

ACC_RTOL = 1e-9  # |ddq_mj - ddq_ours|_inf / |ddq_ours|_inf; measured <= 1e-13 on every case below


def bare(plant):
    """The arm alone: mu = 1, J_m ~ 0, no damping or friction, so M, C dq and G are all that act."""
    n = plant.drive.gear_ratio.shape[0]
    z = np.zeros(n)
    return plant._replace(drive=plant.drive._replace(gear_ratio=np.ones(n), rotor_inertia=np.full(n, 1e-300),
                                                     motor_damping=z, damping_gain=np.ones(n), viscous=z,
                                                     coulomb=z))


def cases():
    out = []
    for cfg in (PAPER, UR5, PANDA, PLANAR3):
        sc = load_scenario(cfg)
        name = cfg.rsplit("/", 1)[1]
        out.append(pytest.param(sc, sc.plant, id=name))
        out.append(pytest.param(sc, bare(sc.plant), id=name + "-arm-alone"))
    sc = load_scenario(PAPER, {"sim": {"drive.reading": "literal", "friction.sign_smoothing": 0.0}})
    out.append(pytest.param(sc, sc.plant, id="step.yaml-literal-exact-sign"))
    return out


@pytest.mark.parametrize("sc,plant", cases())
def test_mujoco_acceleration_equals_eq8(sc, plant):
    """mj_forward's qacc equals plant_acceleration (eq. 8 solved for ddq) at random states and torques.

    Random q over a full turn, dq up to 3 rad/s (well past v_s, and some near 0 for the tanh), torques
    across twice the saturation range (plant_acceleration takes the applied torque as given).  The
    arm-alone cases make M, C dq and G the whole answer, so a wrong inertia, axis or gravity in either
    model shows at O(1), not diluted by the rotor inertia J_m/mu^2 that dominates M_bar on the paper arm.
    """
    arm = MP.build_arm(sc.sim, plant.drive)
    data = mujoco.MjData(arm.model)
    rng = np.random.default_rng(10)
    n = len(sc.joints)
    lim = np.asarray(plant.drive.tau_max)
    for trial in range(40):
        q = rng.uniform(-np.pi, np.pi, n)
        dq = rng.uniform(-3.0, 3.0, n) * (1e-3 if trial % 4 == 0 else 1.0)
        tau = rng.uniform(-2.0, 2.0, n) * lim
        ours = P.plant_acceleration(plant, 0.0, q, dq, tau)
        theirs = MP.forward_acceleration(arm, data, q, dq, tau)
        assert np.max(np.abs(theirs - ours)) <= ACC_RTOL * np.max(np.abs(ours)), (trial, theirs, ours)


def test_mujoco_model_has_only_our_terms():
    """Nothing of MuJoCo's own acts: armature and damping are eq. 8's, no friction loss, springs, limits,
    actuators, geoms or constraints; RK4 at dt / substeps; and the bodies carry the URDF's mass."""
    sc = load_scenario(UR5)
    arm = MP.build_arm(sc.sim, sc.plant.drive, substeps=3)
    m, d = arm.model, sc.plant.drive
    mu = np.asarray(d.gear_ratio)
    np.testing.assert_array_equal(m.dof_armature[arm.dof], np.asarray(d.rotor_inertia) / mu ** 2)
    np.testing.assert_array_equal(m.dof_damping[arm.dof], np.asarray(d.viscous) + np.asarray(d.motor_damping))
    assert not m.dof_frictionloss.any() and not m.jnt_stiffness.any() and not m.jnt_limited.any()
    assert m.nu == 0 and m.ngeom == 0 and m.neq == 0 and m.nv == 6
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and m.opt.timestep == sc.dt / 3
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -9.81])
    assert m.body_mass.sum() == pytest.approx(np.sum(sc.plant.drive.arm.chain.mass) + m.body_mass[1], rel=1e-12)
    assert arm.floored == ()  # UR5's links have inertia: nothing was added


def test_paper_arm_urdf_file_is_the_generated_one():
    """urdf/paper_2dof.urdf (Table 1) and the URDF built from the params compile to the same MuJoCo model."""
    sc = load_scenario(PAPER)
    built = MP.build_arm(sc.sim, sc.plant.drive).model
    text = open(f"{ROOT}/urdf/paper_2dof.urdf", encoding="utf-8").read()
    shipped = mujoco.MjModel.from_xml_string(MP.mujoco_urdf(text, sc.joints)[0])
    for field in ("body_mass", "body_inertia", "body_ipos", "body_pos", "jnt_axis"):
        np.testing.assert_array_equal(getattr(built, field), getattr(shipped, field), err_msg=field)


# ---------------------------------------------------------------- (2) closed loop: BLF-ANBG on MuJoCo

# Trajectory tolerance, the same-scheme bound.  With plant.mujoco_substeps = 1 both plants take one
# classical RK4 step of dt per period (same tableau, same zero-order-held tau_s, the RHS re-evaluated at
# each stage), so their truncation errors are the same function of (x, dt) and cancel: they differ only
# by rounding.  Per step that is eps |x| from the update plus dt |d ddq| from the right-hand side, where
# the open-loop test bounds |d ddq| <= 1e-13 |ddq| (measured); with eps = 2.2e-16, |x| ~ 1 rad and
# |ddq| <~ 1e3 rad/s^2 that is ~3e-16 rad a step.  A stable closed loop accumulates it at most about
# linearly: N = 5000 steps (0.5 s) give ~2e-12 rad.  Q_TOL = 1e-10 rad is 50 times that; the velocity
# gets the same per-step rounding divided by dt once more in the worst case, DQ_TOL = 1e-8 rad/s.
# A different scheme is far outside it: MuJoCo with 4 substeps differs from the builtin plant by the
# builtin's RK4 truncation error, 6e-9..1e-5 rad after 0.2 s (test_tolerance_separates_rounding_from_
# truncation), and a 1e-6 relative change of J_m shows (test_closed_loop_tolerance_sees_a_model_change).
Q_TOL, DQ_TOL = 1e-10, 1e-8  # rad, rad/s
DURATION = 0.5  # s, 5000 periods at dt = 1e-4


def run_both(cfg, overrides=None, **mujoco_kw):
    sc = load_scenario(cfg, overrides)
    builtin = simulate(sc, duration=DURATION)
    mj = simulate_stepwise(sc, duration=DURATION, runner=MP.MujocoPlantRunner(sc.sim, sc.plant, **mujoco_kw))
    return sc, builtin, mj


def inside(r):
    return (r.q >= r.y_min) & (r.q <= r.y_max)


@pytest.mark.slow
@pytest.mark.parametrize("cfg", [PAPER, UR5, PANDA], ids=["step", "ur5_step", "panda_periodic"])
def test_blf_anbg_on_mujoco_keeps_constraints_and_follows_the_builtin_plant(cfg):
    """BLF-ANBG against MuJoCo on the paper arm (config/step.yaml, its shipped reading rm_joint_side: the
    step's rise and overshoot fall inside the 0.5 s) and on a 6- and a 7-DOF arm: q in [y_min, y_max] at
    every step, and the trajectory equal to the builtin plant's to Q_TOL / DQ_TOL (derivation above)."""
    _, builtin, mj = run_both(cfg)
    assert inside(mj).all(), np.argwhere(~inside(mj))[:5]
    assert np.max(np.abs(mj.q - builtin.q)) <= Q_TOL
    assert np.max(np.abs(mj.dq - builtin.dq)) <= DQ_TOL
    assert np.abs(mj.tau_sat).max() > 0.0 and np.isfinite(mj.tau_sat).all()
    assert mj.extra["plant.backend"] == "MujocoPlantRunner"


@pytest.mark.slow
def test_blf_anbg_on_mujoco_paper_arm_reproduces_the_builtin_run_violation_included():
    """The paper arm (config/step.yaml) under MuJoCo follows the builtin trajectory to Q_TOL / DQ_TOL.

    Under drive.reading joint_side_damping the paper's step overshoots the upper bound with this package's
    plant (README, *What reproduces*: min margin about -0.27 rad); gains are not tuned to hide it.  So here
    the constraint check is that MuJoCo keeps the constraints at exactly the steps the builtin plant does,
    with the same minimum margin: the finding is reproduced by an independent plant.
    """
    reading = {"drive.reading": "joint_side_damping"}
    _, builtin, mj = run_both(PAPER, {"sim": reading, "controller": reading})
    assert np.max(np.abs(mj.q - builtin.q)) <= Q_TOL
    assert np.max(np.abs(mj.dq - builtin.dq)) <= DQ_TOL
    np.testing.assert_array_equal(inside(mj), inside(builtin))
    margin = lambda r: np.minimum(r.q - r.y_min, r.y_max - r.q).min()
    assert margin(mj) == pytest.approx(margin(builtin), abs=Q_TOL) and margin(mj) < 0.0


@pytest.mark.slow
def test_closed_loop_tolerance_sees_a_model_change():
    """The tolerance is not loose: MuJoCo's plant with J_m one part in 1e6 larger leaves it."""
    sc = load_scenario(PAPER)
    builtin = simulate(sc, duration=DURATION)
    drive = sc.plant.drive._replace(rotor_inertia=np.asarray(sc.plant.drive.rotor_inertia) * (1.0 + 1e-6))
    runner = MP.MujocoPlantRunner(sc.sim, sc.plant._replace(drive=drive))
    mj = simulate_stepwise(sc, duration=DURATION, runner=runner)
    assert np.max(np.abs(mj.q - builtin.q)) > 10 * Q_TOL


@pytest.mark.parametrize("cfg", [PAPER, UR5], ids=["step", "ur5_step"])
def test_tolerance_separates_rounding_from_truncation(cfg):
    """Open loop, half the torque limit held for 0.2 s: one substep agrees with the builtin RK4 to
    rounding; four substeps (a different truncation error, 1/256 of it) differ by far more than Q_TOL."""
    sc = load_scenario(cfg)
    tau = 0.5 * np.asarray(sc.plant.drive.tau_max)

    def run(runner):
        for _ in range(2000):
            runner.advance(tau)
        return runner.state
    ours = run(PlantRunner(sc.sim, sc.plant))
    assert np.max(np.abs(run(MP.MujocoPlantRunner(sc.sim, sc.plant))[:len(tau)] - ours[:len(tau)])) <= Q_TOL
    # truncation, not rounding: at least 10x the tolerance (measured: 6.5e-9 rad on the paper arm under the
    # default rm_joint_side, whose 6 N*m*s/rad damp the motion; ~1e-7 under joint_side_damping)
    assert np.max(np.abs(run(MP.MujocoPlantRunner(sc.sim, sc.plant, substeps=4)) - ours)) > 10 * Q_TOL


def test_stepwise_loop_equals_the_compiled_loop_with_the_builtin_plant():
    """simulate_stepwise is the compiled closed loop's sequence: with the builtin runner, bit for bit."""
    sc = load_scenario(PAPER)
    a, b = simulate(sc, duration=0.05), simulate_stepwise(sc, duration=0.05)
    for name in ("q", "dq", "q_d", "y_min", "y_max", "tau", "tau_sat", "dk1", "f_hat", "f_true", "e2"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_runner_is_a_drop_in_for_plant_runner():
    """Same interface and the same numbers for one period; assigning .plant recompiles and keeps x."""
    sc = load_scenario(PAPER, {"sim": {"plant.backend": "mujoco", "initial.position": [0.1, -0.2]}})
    mj, ours = plant_runner(sc.sim), PlantRunner(sc.sim)
    assert isinstance(mj, MP.MujocoPlantRunner)
    assert (mj.n, mj.dt, mj.k, mj.t, mj.q, mj.dq) == (ours.n, ours.dt, ours.k, ours.t, ours.q, ours.dq)
    tau = [25.0, -3.0]  # joint 1 beyond tau_max: eq. 9 saturates it
    (ts_mj, f_mj), (ts, f) = mj.advance(tau), ours.advance(tau)
    assert ts_mj == ts == [20.0, -3.0] and f_mj == f == [0.0, 0.0]
    assert (mj.k, mj.t) == (1, sc.dt)
    np.testing.assert_allclose(mj.x, ours.x, rtol=0, atol=1e-15)
    x = mj.x
    mj.plant = P.plant_from_params(sc.sim)
    assert mj.x == x


def test_table5_is_refused_in_one_line():
    sc = load_scenario(f"{CONFIG}/step_table5.yaml")
    with pytest.raises(MP.ParameterError) as exc:
        MP.MujocoPlantRunner(sc.sim, sc.plant)
    assert str(exc.value).startswith("plant.backend: mujoco does not model Table 5") and "\n" not in str(exc.value)


# ---------------------------------------------------------------- (3) without mujoco

def test_without_mujoco_the_backend_is_refused_in_one_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    sc = load_scenario(PAPER, {"sim": {"plant.backend": "mujoco"}})
    with pytest.raises(MP.ParameterError) as exc:
        plant_runner(sc.sim)
    msg = str(exc.value)
    assert msg.startswith("plant.backend: mujoco, rule: needs the optional mujoco package") and "\n" not in msg
    with pytest.raises(MP.ParameterError):
        simulate_stepwise(sc, duration=0.01)
    assert isinstance(plant_runner(load_scenario(PAPER).sim), PlantRunner)  # builtin needs nothing


def test_backend_parameter_is_validated():
    assert load_scenario(PAPER).sim["plant.backend"] == "builtin"
    with pytest.raises(MP.ParameterError, match=r"^plant\.backend: .*one of"):
        load_scenario(PAPER, {"sim": {"plant.backend": "gazebo"}})
    with pytest.raises(MP.ParameterError, match=r"^plant\.mujoco_substeps"):
        load_scenario(PAPER, {"sim": {"plant.mujoco_substeps": 0}})


def _mujoco_config(tmp_path):
    text = open(PAPER, encoding="utf-8").read().replace("plant: {backend: builtin,", "plant: {backend: mujoco,")
    assert "backend: mujoco" in text
    path = tmp_path / "step_mujoco.yaml"
    path.write_text(text)
    return str(path)


def test_cli_simulate_runs_the_mujoco_backend_and_refuses_it_in_one_line_without_mujoco(tmp_path):
    import subprocess
    cmd = [sys.executable, "-m", "blfanbg_ros.cli.main", "simulate", _mujoco_config(tmp_path), "--duration", "0.05"]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "joint1" in p.stdout and "500 steps" in p.stdout
    blocker = tmp_path / "no_mujoco"
    blocker.mkdir()
    (blocker / "mujoco.py").write_text("raise ImportError('mujoco blocked by the test')\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(blocker), os.environ.get("PYTHONPATH")])))
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    lines = [line for line in p.stderr.splitlines() if "kernel ready" not in line]
    assert p.returncode != 0 and len(lines) == 1, p.stderr
    assert lines[0].startswith("blfanbg simulate: error: plant.backend: mujoco, rule: needs the optional mujoco")


def test_core_never_imports_mujoco():
    """core/ is numpy + numba only: the MuJoCo backend lives in plants/ and is imported lazily."""
    import re
    core = os.path.join(ROOT, "blfanbg_ros", "core")
    for name in os.listdir(core):
        if name.endswith(".py"):
            text = open(os.path.join(core, name), encoding="utf-8").read()
            assert not re.search(r"^\s*(import|from)\s+(mujoco|blfanbg_ros\.plants)\b", text, re.M), name
