"""The rate rule (docs/rate_study.md): the derived limit of the sampled fast loop, the kernel against it, and the
shipped 1 kHz gain sets (config/*_1khz.yaml) against the bound and in closed loop."""

import os

import numpy as np
import pytest

from blfanbg_ros.core import gain_rule as GR
from blfanbg_ros.core.simulation import load_scenario, simulate

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
KHZ = ["step_1khz.yaml", "periodic_1khz.yaml", "ur5_step_1khz.yaml", "panda_periodic_1khz.yaml"]
RM = {"sim": {"drive.reading": "rm_joint_side"}, "controller": {"drive.reading": "rm_joint_side"}}
JSD = {"sim": {"drive.reading": "joint_side_damping"}, "controller": {"drive.reading": "joint_side_damping"}}


def cfg(name):
    return os.path.join(ROOT, "config", name)


def steady_chatter(r, start):
    """max |tau_sat[k+1] - tau_sat[k]| for t >= start, as a fraction of the torque limit (tools/rate_study.py)."""
    d = np.abs(np.diff(r.tau_sat[r.t >= start], axis=0)).max(axis=0)
    return float(np.max(d / np.maximum(np.abs(r.tau_max), np.abs(r.tau_min))))


@pytest.mark.parametrize("k1,k2", [(2000.0, 270.0), (3000.0, 275.0), (200.0, 20.0), (50.0, 50.0)])
def test_the_sampled_loop_is_stable_exactly_below_k_sum_dt_2(k1, k2):
    """The eigenvalues of Phi (computed, not the closed form) cross the unit circle at (k1 + k2) dt = 2."""
    limit = GR.STABILITY_LIMIT / (k1 + k2)
    assert GR.spectral_radius(k1, k2, 0.99 * limit) < 1.0
    assert GR.spectral_radius(k1, k2, 1.01 * limit) > 1.0
    # and Phi is the exact ZOH discretisation of ddq = u, u = -Kp e - Kd de held: exp of the augmented system
    dt = 0.5 * limit
    a = np.zeros((3, 3))
    a[0, 1], a[1, 2] = dt, dt                        # [e, de, u]: de/dt = u held; a^3 = 0, so exp is exact
    ad = np.eye(3) + a + a @ a / 2.0
    zoh = ad[:2, :2] - ad[:2, 2:3] @ np.array([[k1 * k2, k1 + k2]])
    np.testing.assert_allclose(GR.sampled_loop_matrix(k1, k2, dt), zoh, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("k_dt,stable", [(1.8, True), (2.2, False)])
def test_the_kernel_loses_stability_where_the_derivation_says(k_dt, stable):
    """Fixed-gain backstepping on the paper arm at 500 Hz (the compiled kernel, plant and all), its gains in Table 2's
    ratio set so that (k1 + k2) dt is just below or just above 2: below, the command settles; above, it chatters
    period to period.  (500 Hz keeps the gains below the size at which the torque limit alone makes big-gain
    backstepping ring at any rate, docs/rate_study.md.)"""
    dt = 2e-3
    k1 = k_dt / dt * 2000.0 / 2270.0
    k2 = k_dt / dt - k1
    ov = {"sim": {"dt": dt}, "controller": {"dt": dt, "backstepping.preset": "custom", "backstepping.k1": [k1, k1],
                                           "backstepping.k2": [k2, k2]}}
    r = simulate(load_scenario(cfg("step.yaml"), ov), "backstepping", duration=2.0)
    assert np.all(np.isfinite(r.tau_sat))
    assert (steady_chatter(r, 1.5) < 0.01) == stable


@pytest.mark.parametrize("name", KHZ)
def test_the_1khz_gains_satisfy_the_rule_bound(name):
    sc = load_scenario(cfg(name))
    c = sc.controller
    assert sc.dt == pytest.approx(1e-3)
    kb = GR.k_bar_max(sc.trajectory, c["blf.a"], 30.0)
    worst = float(np.max(GR.loop_gain_sum(c, kb)))
    assert worst * sc.dt <= GR.RATE_MARGIN < GR.STABILITY_LIMIT
    # every gain the schedule can reach is inside the limit, with the margin: the worst corner of eqs 18-21
    k1 = np.asarray(c["gains.surface1.delta"]) + np.asarray(c["gains.surface1.alpha"]) + kb
    k2 = np.asarray(c["gains.surface2.delta"]) + np.asarray(c["gains.surface2.alpha"])
    for a, b in zip(k1, k2):
        assert GR.spectral_radius(a, b, 1.9 * sc.dt) < 1.0   # c = 1 is half the limit: stable to ~2x the period
    # and network.psi within the network rule's cap for these gains (M_bar at the start pose): kept at Table 2's
    # 10 on the paper arm (psi* ~ 1e4 there), lowered on the URDF arms, whose wrists' M_bar is ~1e-3 kg*m^2
    from blfanbg_ros.core import plant as P
    q0 = np.asarray(sc.sim["initial.position"], dtype=np.float64)
    m_bar = np.diag(P.drive_terms(P.drive_from_params(c), q0, np.zeros_like(q0))[0])
    assert c["network.psi"] <= GR.network_rate_cap(c, sc.dt, m_bar, kb)
    assert (c["network.psi"] == 10.0) == name.startswith(("step", "periodic"))


@pytest.mark.parametrize("name", ["ur5_step_1khz.yaml", "panda_periodic_1khz.yaml"])
def test_blf_anbg_at_1khz_keeps_the_constraints_on_the_urdf_arms(name):
    r = simulate(load_scenario(cfg(name)), "blf_anbg", duration=1.0)
    assert np.all(np.isfinite(r.tau)) and np.all(np.isfinite(r.tau_sat))
    assert np.min(np.minimum(r.q - r.y_min, r.y_max - r.q)) > 0.0


@pytest.mark.parametrize("name", ["step_1khz.yaml", "periodic_1khz.yaml"])
def test_blf_anbg_at_1khz_on_the_paper_arm(name):
    """The file pins rm_joint_side (R_m as the joint-side damping, where the paper's claims hold), and under it the
    1 kHz set keeps the constraints.  Under joint_side_damping (pinned here: the verdict depends on the reading)
    no gain set of the paper's range keeps them at any rate, 1e-4 s included (README; a torque-limit effect):
    there the 1 kHz set must converge and lose no margin against the paper's gains at the paper's 1e-4 s."""
    assert load_scenario(cfg(name)).sim["drive.reading"] == "rm_joint_side"
    r = simulate(load_scenario(cfg(name), RM), "blf_anbg", duration=2.0)
    assert np.all(np.isfinite(r.tau)) and np.all(np.isfinite(r.tau_sat))
    assert np.min(np.minimum(r.q - r.y_min, r.y_max - r.q)) > 0.0
    r = simulate(load_scenario(cfg(name), JSD), "blf_anbg", duration=2.0)
    assert np.all(np.isfinite(r.tau)) and np.all(np.isfinite(r.tau_sat))
    assert np.max(np.abs(r.q - r.q_d)[r.t >= 1.5]) < 1e-3
    paper = simulate(load_scenario(cfg(name.replace("_1khz", "")), JSD), "blf_anbg", duration=2.0)
    margin = lambda x: float(np.min(np.minimum(x.q - x.y_min, x.y_max - x.q)))  # noqa: E731
    assert margin(r) >= margin(paper)


def test_the_rule_leaves_gains_that_already_fit_and_scales_the_paper_s():
    sc = load_scenario(cfg("step.yaml"))
    assert GR.rate_scale(sc.controller, 1e-4) == 1.0                  # the paper's own rate: nothing to do
    lam = GR.rate_scale(sc.controller, 1e-3)
    assert lam == pytest.approx(1.0 / 3.275)                          # (3000 + 275) 1/s at 1 kHz, c = 1
    out = GR.apply_rate_rule(sc.controller, 1e-3)
    for key in ("gains.surface1.delta", "gains.surface2.xi"):
        assert all(v <= lam * w for v, w in zip(out[key], sc.controller[key]))
    assert "gains.surface1.beta" not in out                           # the scales of eqs 18-20 are kept


def test_the_rate_sweep_spec_scales_exactly_the_gain_rows():
    """config/sweeps/rate_gain.yaml (the map of docs/rate_study.md): dt in both blocks, lambda on alpha, delta, xi
    of both surfaces and nothing else, and big-gain backstepping's k1 + k2 moving with it."""
    from blfanbg_ros.core.controllers import controller_params
    from blfanbg_ros.study.points import expand
    from blfanbg_ros.study.spec import load_spec
    spec = load_spec(os.path.join(ROOT, "config", "sweeps", "rate_gain.yaml"))
    points = expand(spec)
    assert len(points) == 2 * 5 * 7
    base = load_scenario(cfg("step.yaml")).controller
    for p in points:
        assert p.sim["dt"] == p.ctl["dt"]
        changed = {k for k in base if k not in ("dt", "controller.type") and p.ctl[k] != base[k]}
        lam = p.ctl["gains.surface1.delta"][0] / base["gains.surface1.delta"][0]
        assert changed == (set() if lam == pytest.approx(1.0) else
                           {f"gains.surface{i}.{r}" for i in (1, 2) for r in GR.GAIN_ROWS})
        if p.controller == "backstepping":
            kp = controller_params(p.ctl, "backstepping")
            assert kp.k1[0] + kp.k2[0] == pytest.approx(lam * 3275.0)


def test_the_network_rate_limit_is_where_the_sampled_loop_leaves_the_unit_circle():
    """eq. 17's forward-Euler update in the sampled loop (gain_rule.network_loop_matrix): stable just below psi*,
    unstable just above; psi* falls as dt grows and as M_bar shrinks (a URDF wrist against the paper arm)."""
    args = (30.0, 20.0, 1e-3, 0.002, 60.0, 60.0, 3.3)   # k1, k2, dt, M_bar, q1, q2, |h|^2
    star = GR.network_rate_limit(*args)
    radius = lambda psi: np.max(np.abs(np.linalg.eigvals(GR.network_loop_matrix(30.0, 20.0, 1e-3, psi, 0.002, 60.0,  # noqa: E731
                                                                                  60.0, 3.3))))
    assert 0.0 < star < np.inf and radius(0.99 * star) < 1.0 < radius(1.01 * star)
    assert GR.network_rate_limit(30.0, 20.0, 2e-3, 0.002, 60.0, 60.0, 3.3) < star
    assert GR.network_rate_limit(30.0, 20.0, 1e-3, 0.25, 60.0, 60.0, 3.3) > 100.0 * star
    # |h|^2's bound: the diagonal search against a brute-force grid over z = [e1, de1]
    centers, widths = [-1.0, -0.5, 0.0, 0.5, 1.0], [2.0] * 5
    e = np.linspace(-4.0, 4.0, 401)
    z1, z2 = np.meshgrid(e, e)
    brute = sum(np.exp(-2.0 * ((z1 - c) ** 2 + (z2 - c) ** 2) / b ** 2) for c, b in zip(centers, widths)).max()
    assert brute <= GR.max_h2(centers, widths) <= brute + 1e-6
