"""Metric definitions against signals whose answers are known by hand."""

import numpy as np
import pytest

from blfanbg_ros.core.metrics import jitter, overshoot, rise_time, run_metrics, settling_time


def test_rise_time_of_a_ramp():
    t = np.arange(0, 2, 0.001)
    q = np.clip(t, 0, 1)  # ramp from 0 to the unit step in 1 s
    e = q - 1.0
    # |e| <= 0.9 first at t = 0.1, |e| <= 0.1 first at t = 0.9
    assert rise_time(t, e) == pytest.approx(0.8, abs=2e-3)
    assert rise_time(t, np.zeros_like(t)) is None  # no step to rise (test_no_step_or_no_settling_is_no_time)
    assert rise_time(t, np.full_like(t, -1.0)) is None


def test_settling_time_is_last_exit_from_2_percent_band():
    t = np.arange(0, 1, 0.01)
    e = np.where(t < 0.5, -1.0, 0.0)
    e[70] = 0.03  # a late blip outside the 2 % band
    assert settling_time(t, e) == pytest.approx(0.70)
    assert settling_time(t, np.zeros_like(t)) is None  # no step: no band to settle into


def test_overshoot_opposite_side_only():
    e = np.array([-1.0, -0.5, 0.2, 0.3, -0.05, 0.0])
    assert overshoot(e) == pytest.approx(0.3)
    assert overshoot(np.array([-1.0, -0.5, -0.1])) == 0.0
    assert overshoot(np.array([0.5, 0.1, -0.2])) == pytest.approx(0.2)


def test_jitter_removes_slow_trend():
    dt = 1e-4
    t = np.arange(0, 1, dt)
    slow = 0.01 * t                               # slow drift, not jitter
    fast = 0.001 * np.sign(np.cos(2 * np.pi * 500 * t + 0.1))  # 500 Hz, +-1 mrad chatter
    j = jitter(slow + fast, int(0.05 / dt))
    assert j == pytest.approx(0.002, rel=0.05)
    assert jitter(slow, int(0.05 / dt)) < 1e-6


class Fake:
    def __init__(self):
        self.t = np.arange(0, 3, 0.01)
        n = len(self.t)
        self.q_d = np.ones((n, 1))
        self.q = np.minimum(self.t / 0.5, 1.0)[:, None] + 0.002 * (self.t > 2)[:, None]
        self.y_min = np.full((n, 1), -0.2)
        self.y_max = np.full((n, 1), 1.001)
        self.tau = np.where(self.t < 0.5, 30.0, 0.0)[:, None]
        self.tau_sat = np.clip(self.tau, -20, 20)
        self.tau_min, self.tau_max = np.array([-20.0]), np.array([20.0])
        self.f_true = np.ones((n, 1))
        self.f_hat = np.zeros((n, 1))
        self.joints, self.scenario, self.controller, self.dt = ["j"], "fake", "none", 0.01
        self.duration = 3.0


def test_a_run_shorter_than_steady_start_uses_its_second_half():
    m = run_metrics(Fake(), steady_start=10.0, jitter_window=0.05)  # the run is 3 s long
    # second half: t >= 1.5, where e = 0 until t = 2 and 0.002 after
    assert m.joints[0].error_band_rad == pytest.approx(0.002)
    early = Fake()
    early.q = early.q - 0.01 * ((early.t >= 1.0) & (early.t < 1.5))[:, None]  # before the second half: unseen
    assert run_metrics(early, steady_start=10.0, jitter_window=0.05).joints[0].error_band_rad == pytest.approx(0.002)
    early.q[160, 0] -= 0.05  # t = 1.6, inside it
    assert run_metrics(early, steady_start=10.0, jitter_window=0.05).joints[0].error_band_rad == pytest.approx(0.05)


def test_run_metrics_on_known_signal():
    m = run_metrics(Fake(), steady_start=2.0, jitter_window=0.05)
    j = m.joints[0]
    assert j.rise_time_s == pytest.approx(0.4, abs=0.011)
    assert j.error_band_rad == pytest.approx(0.002)
    assert j.settling_time_s == pytest.approx(0.49, abs=0.011)
    assert j.min_margin_rad == pytest.approx(-0.001)  # 1.002 > y_max = 1.001
    assert m.constraint_violated
    assert j.saturated_fraction == pytest.approx(50 / 300, abs=1e-9)
    assert j.peak_torque_nm == 20.0
    assert j.network_error_rms_nm == pytest.approx(1.0)
    d = m.as_dict()
    assert set(d) == {"scenario", "controller", "duration_s", "dt_s", "constraint_violated", "joints"}


def test_steady_window_falls_back_to_the_second_half():
    from blfanbg_ros.core.metrics import steady_window
    t = np.arange(10) * 0.1
    assert steady_window(t, 0.5).tolist() == [False] * 5 + [True] * 5
    assert steady_window(t, 5.0).tolist() == [False] * 5 + [True] * 5  # the run ends before 5 s
    assert steady_window(t[:1], 5.0).tolist() == [True]


def test_without_jitter_the_jitter_is_none_and_every_other_metric_the_same():
    full = run_metrics(Fake(), steady_start=2.0, jitter_window=0.05).joints[0].as_dict()
    lean = run_metrics(Fake(), steady_start=2.0, jitter_window=0.05, with_jitter=False).joints[0].as_dict()
    assert full["jitter_rad"] is not None and lean.pop("jitter_rad") is None
    full.pop("jitter_rad")
    assert lean == full


def test_a_sweep_point_computes_the_jitter_only_when_its_spec_keeps_it(monkeypatch):
    from blfanbg_ros.core import metrics
    from blfanbg_ros.core.schema import validate_params
    from blfanbg_ros.study.run import OK, PointTask, run_point
    calls = []
    real = metrics.jitter
    monkeypatch.setattr(metrics, "jitter", lambda e, w: calls.append(w) or real(e, w))
    sim, ctl = validate_params("sim", {}), validate_params("controller", {})
    lean = run_point(PointTask("a", sim, ctl, 0.05, ("rise_time_s", "overshoot_rad")))
    assert lean.status == OK and calls == []
    kept = run_point(PointTask("b", sim, ctl, 0.05, ("rise_time_s", "jitter_rad")))
    assert kept.status == OK and len(calls) == 2 and all(j["jitter_rad"] >= 0.0 for j in kept.joints)
    assert [j["rise_time_s"] for j in kept.joints] == [j["rise_time_s"] for j in lean.joints]


def test_no_step_or_no_settling_is_no_time():
    """A run that starts on its reference (e(0) = 0: a periodic start, an arm holding its pose) has no rise or
    settling time, and one still outside the 2 % band at its last sample has not settled: each is None (n/a),
    not 0.0 and the run's end, which read as measured times."""
    t = np.arange(100) * 0.01
    on_reference = np.where(t < 0.5, 0.0, 0.01)
    assert rise_time(t, on_reference) is None and settling_time(t, on_reference) is None
    decaying = np.exp(-t / 0.05)                     # inside 2 % from t = 0.05 ln 50 = 0.196 s
    assert settling_time(t, decaying) == pytest.approx(0.19)
    assert settling_time(t, np.exp(-t / 0.5)) is None  # still 14 % at the end
    assert settling_time(t, np.where(t < 0.99, decaying, 0.5)) is None  # out again at the last sample
    assert settling_time(t, np.where(t == 0.0, 1.0, 0.0)) == 0.0  # a jump onto the reference at once
