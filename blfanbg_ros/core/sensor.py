"""The sensor: what the controller sees of the plant's state (issue 11, "Sensor noise and quantisation").

A stage between the true state x = [q; dq] and the controller, in this order:

1. encoder quantisation: the motor shaft turns theta = q / mu (Property 1,
   q = mu theta, ``drive.gear_ratio``); an encoder of N counts per motor
   revolution reports floor(theta N / 2 pi) counts, so the joint angle is seen
   in steps of ``joint_resolution`` = 2 pi mu / N rad, as floor(q / step) * step;
2. Gaussian angle noise of std ``sensor.position_noise`` (rad);
3. velocity: the true dq, or (``sensor.velocity: differenced``) the backward
   difference (q_m[k] - q_m[k-1]) / dt of the measured angles, 0 at the first
   step; plus Gaussian noise of std ``sensor.velocity_noise`` (rad/s).

Table 5's "measurement disturbance" Delta_E is a torque in eq. 8 (plant.py,
``error_terms_into``); it is not this stage and is kept as the paper writes it.

All off by default: the stage is then skipped and the controller sees the true
state, bit for bit as before.  The noise of step k is row k mod BLOCK of block
k // BLOCK, drawn by numpy's PCG64 from ``SeedSequence(seed, spawn_key=(block,))``
(:func:`noise_rows`): it depends on the seed and k only, so the offline loop
(simulation.closed_loop, which takes a chunk of rows) and the sim node
(:class:`SensorStage`, one row per step) measure the same numbers.
"""

from __future__ import annotations

import math
from typing import Dict, NamedTuple, Tuple

import numpy as np

from blfanbg_ros.core.jit import njit, njit_noalloc

BLOCK = 4096  # steps per block of noise draws
CHANNELS = 2  # rows of one step's draws: 0 angle, 1 velocity


class Sensor(NamedTuple):
    """The measurement model of ``sensor.*`` (see the module docstring)."""
    active: bool               # any effect on: otherwise the controller sees the true state
    noisy: bool                # any std > 0: the stage reads noise draws
    differenced: bool          # velocity from differenced measured angles
    position_std: np.ndarray   # (n,) rad
    velocity_std: np.ndarray   # (n,) rad/s
    resolution: np.ndarray     # (n,) joint-side quantum, rad (0: exact)
    seed: int


def joint_resolution(counts, gear_ratio) -> np.ndarray:
    """The joint-side angle step 2 pi mu / N of an N-count motor encoder behind a mu gear (q = mu theta); 0 where
    N = 0 (no quantisation)."""
    counts = np.asarray(counts, dtype=np.float64)
    mu = np.asarray(gear_ratio, dtype=np.float64)
    out = np.zeros_like(counts)
    on = counts > 0.0
    out[on] = 2.0 * math.pi * mu[on] / counts[on]
    return out


def _vec(v) -> np.ndarray:
    a = np.array(v, dtype=np.float64)
    a.setflags(write=False)
    return a


def per_joint(values, n: int) -> np.ndarray:
    """A ``size_of_joints_or_one`` array as n values (one value: the same on every joint), read-only."""
    return _vec(np.broadcast_to(np.asarray(values, dtype=np.float64), (n,)))


def sensor_from_params(p: Dict) -> Sensor:
    """The sensor of a validated ``blfanbg_sim`` block."""
    n = len(p["joints"])
    pos, vel = per_joint(p["sensor.position_noise"], n), per_joint(p["sensor.velocity_noise"], n)
    res = _vec(joint_resolution(per_joint(p["sensor.encoder_counts"], n), p["drive.gear_ratio"]))
    differenced = p["sensor.velocity"] == "differenced"
    noisy = bool(np.any(pos > 0.0) or np.any(vel > 0.0))
    active = bool(noisy or differenced or np.any(res > 0.0))
    return Sensor(active, noisy, differenced, pos, vel, res, int(p["sensor.seed"]))


def noise_block(seed: int, block: int, n: int) -> np.ndarray:
    """The (BLOCK, CHANNELS, n) standard normal draws of steps block*BLOCK .. (block+1)*BLOCK - 1."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(block,))))
    return rng.standard_normal((BLOCK, CHANNELS, n))


def noise_rows(sensor: Sensor, n: int, k0: int, count: int) -> np.ndarray:
    """The draws of steps k0 .. k0 + count - 1, (count, CHANNELS, n): zeros for a sensor without noise, and one
    unread row for a sensor that is off (the loop then never measures)."""
    if not sensor.active:
        return np.zeros((1, CHANNELS, n))
    if not sensor.noisy:
        return np.zeros((count, CHANNELS, n))
    out = np.empty((count, CHANNELS, n))
    k = k0
    while k < k0 + count:
        b, r = divmod(k, BLOCK)
        take = min(BLOCK - r, k0 + count - k)
        out[k - k0:k - k0 + take] = noise_block(sensor.seed, b, n)[r:r + take]
        k += take
    return out


def new_memory(n: int) -> np.ndarray:
    """The stage's state: the previous measured angles (n) and, last, 1.0 once there is one."""
    return np.zeros(n + 1)


@njit_noalloc   # a call, not inline="always": inlined, it slowed the 2-DOF closed loop from 1.55 to 2.6 us/step
def measure_into(sensor, dt, x, noise, memory, q_out, dq_out):
    """What the controller sees of x = [q; dq] at this step, into q_out, dq_out (rad, rad/s).

    ``noise`` is this step's (CHANNELS, n) draws (read only if sensor.noisy); ``memory`` (n + 1,) is updated.
    """
    n = q_out.shape[0]
    res, pos_std, vel_std = sensor.resolution, sensor.position_std, sensor.velocity_std
    have_previous = memory[n] != 0.0
    for i in range(n):
        q = x[i]
        step = res[i]
        if step > 0.0:
            q = math.floor(q / step) * step
        if sensor.noisy:
            q += pos_std[i] * noise[0, i]
        q_out[i] = q
        if sensor.differenced:
            v = (q - memory[i]) / dt if have_previous else 0.0
        else:
            v = x[n + i]
        if sensor.noisy:
            v += vel_std[i] * noise[1, i]
        dq_out[i] = v
        memory[i] = q
    memory[n] = 1.0


@njit
def measure(sensor, dt, x, noise, memory):
    """:func:`measure_into` into new arrays: (q_m, dq_m)."""
    n = x.shape[0] // 2
    q_out, dq_out = np.empty(n), np.empty(n)
    measure_into(sensor, dt, x, noise, memory, q_out, dq_out)
    return q_out, dq_out


class SensorStage:
    """The sensor for a stepwise caller (the sim node, the stepwise offline loop): one measurement per step k,
    in order, each step's noise row the one the compiled loop reads for the same k."""

    def __init__(self, sensor: Sensor, n: int, dt: float) -> None:
        self.sensor, self.n, self.dt = sensor, n, dt
        self.memory = new_memory(n)
        self._block = (-1, None)  # (block index, its draws)
        self._quiet = np.zeros((CHANNELS, n))

    def _noise(self, k: int) -> np.ndarray:
        if not self.sensor.noisy:
            return self._quiet
        b, r = divmod(k, BLOCK)
        if self._block[0] != b:
            self._block = (b, noise_block(self.sensor.seed, b, self.n))
        return self._block[1][r]

    def measure(self, k: int, state: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(q_m, dq_m) of step k for the true state [q; dq]; call once per step (it advances the memory)."""
        state = np.asarray(state, dtype=np.float64)
        if not self.sensor.active:
            return state[:self.n].copy(), state[self.n:].copy()
        return measure(self.sensor, self.dt, state, self._noise(k), self.memory)

    def measured_lists(self, k: int, state: np.ndarray) -> Tuple[list, list]:
        """:meth:`measure` as two lists of floats (what a message field takes)."""
        q, dq = self.measure(k, state)
        return q.tolist(), dq.tolist()
