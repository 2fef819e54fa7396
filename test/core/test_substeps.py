"""plant.substeps: k RK4 steps of dt / k under one held torque (core/plant.py plant_period_into), and the rule
that picks k from the plant's stiffest velocity mode (docs/rate_study.md, "Plant sub-steps")."""

import os

import numpy as np

from blfanbg_ros.core import plant as P
from blfanbg_ros.core.simulation import PlantRunner, load_scenario

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TABLE5 = {"errors.inertia_scale": 0.2, "load.amplitude": [0.5, 0.5]}  # f_ext is non-zero: its time point shows


def cfg(name):
    return os.path.join(ROOT, "config", name)


def test_one_substep_is_one_rk4_step_and_k_substeps_are_k_steps_of_dt_over_k():
    """substeps 1 is the single RK4 step of dt, bit for bit (the default changes nothing); substeps 3 is three
    RK4 steps of dt / 3 under the same saturated torque, f_ext taken at t (the state the period starts from)."""
    sc = load_scenario(cfg("step_table5.yaml"))
    x, t, dt = np.array([0.3, -0.2, 1.5, -0.7]), 0.37, 1e-3
    tau = np.array([25.0, -3.0])  # the first above the limit: the plant applies sat(tau)
    tau_s = P.saturate(sc.plant.drive, tau)
    assert P.plant_period(sc.plant, t, x, tau, dt)[0].tolist() == P.rk4_step(sc.plant, t, x, tau_s, dt)[0].tolist()
    three = sc.plant._replace(substeps=3)
    x_next, got_tau_s, f_ext = P.plant_period(three, t, x, tau, dt)
    want = x.copy()
    for j in range(3):
        want, _ = P.rk4_step(sc.plant, t + j * (dt / 3), want, tau_s, dt / 3)
    assert x_next.tolist() == want.tolist()
    assert got_tau_s.tolist() == tau_s.tolist()
    ddq = P.rk4_step(sc.plant, t, x, tau_s, dt)[1][2:]
    np.testing.assert_array_equal(f_ext, P.external_disturbance(sc.plant, t, x[:2], x[2:], ddq))
    assert np.any(f_ext != 0.0)
    # and the parameter reaches the plant the node and the offline loop integrate
    assert load_scenario(cfg("step.yaml"), {"sim": {"plant.substeps": 4}}).plant.substeps == 4
    assert PlantRunner(load_scenario(cfg("step.yaml")).sim).plant.substeps == 1


def test_the_rule_sub_steps_a_urdf_arm_at_1khz_and_leaves_the_paper_arm_alone():
    """The UR5's friction mode (~2.6e4 1/s) is 9x past RK4's limit at 1 kHz.  Gravity held (tau = G_bar), a nudge
    of 0.01 rad/s that the Coulomb friction should stop: with one RK4 step per period the joints are still
    moving at 4x the smoothing speed v_s after 0.2 s (measured 4.4e-3 rad/s); with the rule's count they are down
    to the viscous creep (1.1e-6 rad/s) and agree with twice as many sub-steps.  The paper arm's mode (120 1/s)
    needs none."""
    paper = load_scenario(cfg("step.yaml"))
    assert P.substeps_for(paper.plant, paper.sim["initial.position"], 1e-3) == 1
    sc = load_scenario(cfg("ur5_step.yaml"))
    q0 = np.asarray(sc.sim["initial.position"], dtype=np.float64)
    lam = P.velocity_mode(sc.plant, q0)
    k = P.substeps_for(sc.plant, q0, 1e-3)
    assert lam * 1e-3 > P.RK4_REAL_LIMIT and k * P.SUBSTEP_MARGIN * P.RK4_REAL_LIMIT >= lam * 1e-3 > \
        (k - 1) * P.SUBSTEP_MARGIN * P.RK4_REAL_LIMIT
    tau = np.asarray(P.drive_terms(sc.plant.drive, q0, np.zeros(6))[2])  # G_bar: gravity held, the pose is at rest
    assert np.all(P.saturate(sc.plant.drive, tau) == tau)

    def speed(plant):
        """max |dq| over the last 0.1 s of 0.2 s at 1 kHz, from the nudge"""
        x = np.concatenate([q0, np.full(6, 0.01)])
        top = 0.0
        for i in range(200):
            x = P.plant_period(plant, i * 1e-3, x, tau, 1e-3)[0]
            if i >= 100:
                top = max(top, float(np.abs(x[6:]).max()))
        return top

    v_s = sc.plant.drive.sign_smoothing
    assert speed(sc.plant) > v_s                                    # friction never stops it: RK4 past its limit
    ruled = speed(sc.plant._replace(substeps=k))
    assert ruled < 1e-2 * v_s                                       # stopped, as the friction should
    assert abs(ruled - speed(sc.plant._replace(substeps=2 * k))) < 1e-3 * ruled  # converged in the step
