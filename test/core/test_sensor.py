"""The sensor stage (core/sensor.py): quantiser, differenced velocity and noise against hand computations; off
by default the controller sees the true state; a seed reproduces a run, offline in one loop or step by step."""

import math
import os

import numpy as np
import pytest

from blfanbg_ros.core import sensor as S
from blfanbg_ros.core.schema import ParameterError, validate_params
from blfanbg_ros.core.simulation import ClosedLoop, ControllerRunner, load_scenario, simulate

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
STEP = os.path.join(ROOT, "config", "step.yaml")


def sensor(**values):
    return S.sensor_from_params(validate_params("sim", {f"sensor.{k}": v for k, v in values.items()}))


def test_joint_resolution_is_two_pi_mu_over_the_motor_counts():
    # 2^17 counts on the motor, q = mu theta with mu = 0.01: 2 pi 0.01 / 131072 = 4.7936899e-7 rad
    res = S.joint_resolution([131072.0, 0.0], [0.01, 0.01])
    assert res[0] == pytest.approx(4.7936899e-7, rel=1e-7)
    assert res[1] == 0.0
    assert sensor(encoder_counts=[4096.0, 131072.0]).resolution[0] == pytest.approx(2 * math.pi * 0.01 / 4096)
    one = sensor(encoder_counts=[4096.0], position_noise=[1e-3])  # one value: every joint
    assert list(one.resolution) == [2 * math.pi * 0.01 / 4096] * 2 and list(one.position_std) == [1e-3] * 2


def test_the_quantiser_floors_to_whole_counts_and_differences_the_quantised_angle():
    s = sensor(encoder_counts=[4096.0, 4096.0], velocity="differenced")
    step = 2 * math.pi * 0.01 / 4096
    dt = 1e-4
    memory = S.new_memory(2)
    noise = np.zeros((S.CHANNELS, 2))
    # angles 3.7 and -0.2 counts, velocities never read (differenced)
    q, dq = S.measure(s, dt, np.array([3.7 * step, -0.2 * step, 5.0, 5.0]), noise, memory)
    assert q[0] == pytest.approx(3 * step, rel=1e-12) and q[1] == pytest.approx(-step, rel=1e-12)
    assert list(dq) == [0.0, 0.0]  # no earlier sample
    q2, dq2 = S.measure(s, dt, np.array([5.2 * step, -0.9 * step, 5.0, 5.0]), noise, memory)
    assert q2[0] == pytest.approx(5 * step, rel=1e-12) and q2[1] == pytest.approx(-step, rel=1e-12)
    assert dq2[0] == pytest.approx(2 * step / dt, rel=1e-9) and dq2[1] == 0.0
    # a true velocity passes untouched without noise
    t = sensor(encoder_counts=[4096.0, 0.0])
    q3, dq3 = S.measure(t, dt, np.array([0.3, 0.4, -1.25, 2.5]), noise, S.new_memory(2))
    assert list(dq3) == [-1.25, 2.5] and q3[1] == 0.4


def test_noise_has_the_stated_spread_and_blocks_join_seamlessly():
    s = sensor(position_noise=[1e-3, 0.0], velocity_noise=[0.0, 2e-2], seed=7)
    count = 20000
    draws = S.noise_rows(s, 2, 0, count)
    assert draws.shape == (count, S.CHANNELS, 2)
    q_m, dq_m = np.empty((count, 2)), np.empty((count, 2))
    memory = S.new_memory(2)
    x = np.array([0.5, -0.5, 1.0, -1.0])
    for k in range(count):
        q_m[k], dq_m[k] = S.measure(s, 1e-4, x, draws[k], memory)
    err_q, err_v = q_m[:, 0] - 0.5, dq_m[:, 1] + 1.0
    # N(0, s^2) sample of 20000: mean within 4 s / sqrt(N), std within 4 s / sqrt(2N)
    for e, sd in ((err_q, 1e-3), (err_v, 2e-2)):
        assert abs(e.mean()) < 4 * sd / math.sqrt(count)
        assert abs(e.std() - sd) < 4 * sd / math.sqrt(2 * count)
    assert np.all(q_m[:, 1] == -0.5) and np.all(dq_m[:, 0] == 1.0)  # zero std: untouched
    assert abs(np.corrcoef(draws[:, 0, 0], draws[:, 1, 1])[0, 1]) < 4 / math.sqrt(count)
    # any chunking reads the same draws: a chunk across a block boundary equals the long draw's rows
    k0 = S.BLOCK - 100
    assert np.array_equal(S.noise_rows(s, 2, k0, 300), S.noise_rows(s, 2, 0, k0 + 300)[k0:])
    assert not np.array_equal(S.noise_rows(sensor(position_noise=[1e-3, 0.0], seed=8), 2, 0, 10)[:, 0, 0],
                              draws[:10, 0, 0])


def test_off_by_default_and_bad_values_are_refused_in_one_line():
    s = S.sensor_from_params(validate_params("sim", {}))
    assert not s.active and not s.noisy and not s.differenced
    for name, value, rule in (("sensor.position_noise", [-1.0, 0.0], "element 0 is -1.0"),
                              ("sensor.encoder_counts", [1.0, 2.0, 3.0], "size_of_joints_or_one"),
                              ("sensor.velocity", "estimated", "one_of")):
        with pytest.raises(ParameterError) as err:
            validate_params("sim", {name: value})
        assert name in str(err.value) and rule in str(err.value) and "\n" not in str(err.value)


def controller_replay(sc, r, steps):
    """tau of a fresh controller fed the recorded true state of each step."""
    ctrl = ControllerRunner(sc.controller)
    return np.array([ctrl.compute(r.t[k], r.q[k], r.dq[k])[2].diag.tau for k in range(steps)])


ENCODER = {"sensor.encoder_counts": [4096.0, 4096.0], "sensor.velocity": "differenced",
           "sensor.position_noise": [2e-5, 2e-5], "sensor.velocity_noise": [1e-2, 1e-2], "sensor.seed": 3}


def test_off_the_controller_sees_the_true_state_and_on_it_does_not():
    plain = load_scenario(STEP)
    r = simulate(plain, duration=0.02)
    assert np.array_equal(controller_replay(plain, r, 200), r.tau)
    noisy = load_scenario(STEP, {"sim": ENCODER})
    rn = simulate(noisy, duration=0.02)
    assert not np.array_equal(controller_replay(noisy, rn, 200), rn.tau)


def test_a_seed_reproduces_a_run_in_chunks_and_step_by_step():
    sc = load_scenario(STEP, {"sim": ENCODER})
    a = simulate(sc, duration=0.02)
    loop = ClosedLoop(load_scenario(STEP, {"sim": ENCODER}))
    record = np.concatenate([loop.run(137, chunk=50), loop.run(63, chunk=4096)], axis=1)  # steps 0..199
    assert np.array_equal(record[0], a.q) and np.array_equal(record[6], a.tau)
    stepwise = ClosedLoop(load_scenario(STEP, {"sim": ENCODER}))
    taus = np.array([stepwise.step()[5].diag.tau for _ in range(200)])
    assert np.array_equal(taus, a.tau)
    other = simulate(load_scenario(STEP, {"sim": dict(ENCODER, **{"sensor.seed": 4})}), duration=0.02)
    assert not np.array_equal(other.tau, a.tau)
