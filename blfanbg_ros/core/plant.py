"""The arm driven by PMSMs through a gearbox (paper Section 2), and its dynamics, compiled.

All torques here are electromagnetic motor torques (N*m at the motor shaft), the
units of eq. 8, eq. 9 and the controller output; joint angles are in rad.

Readings of the paper chosen here (README, "Paper notes"):

* eq. 8's drive terms: ``M_bar = mu*M + J_m/mu`` always (it follows from
  eqs 5-6 and Property 1); ``C_bar = mu*C + mu*R_m`` by default
  (``joint_side_damping``: Table 1's R_m is read as already reflected to the
  joint, R_m_motor = mu^2 R_m), or ``mu*C + R_m/mu`` as printed (``literal``).
* eq. 2's sgn is smoothed to tanh(dq / v_s) (``friction.sign_smoothing``).
* Table 5's Delta_G = 0.2 M(q) is read as 0.2 G(q) by default.
* eq. 11: the plant applies the saturated torque, so the lumped f written
  against the *command* tau carries -tau_n (see :func:`lumped_disturbance`).

Models are immutable NamedTuples of arrays (:class:`Drive`, :class:`Table5`,
:class:`PlantModel`); the dynamics are ``f(t, x, u, plant)`` in the manner of
python-control (:func:`plant_dynamics`), integrated by :func:`rk4_step`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from blfanbg_ros.core import arm as arms
from blfanbg_ros.core.arm import Arm
from blfanbg_ros.core.jit import njit
from blfanbg_ros.core.linalg import solve

READINGS = {"joint_side_damping": 0, "literal": 1}


class Drive(NamedTuple):
    """Nominal arm + PMSM drive + friction: everything a model-based controller knows."""
    arm: Arm
    gear_ratio: np.ndarray      # (n,) mu, 1
    rotor_inertia: np.ndarray   # (n,) J_m, kg*m^2
    motor_damping: np.ndarray   # (n,) R_m, N*m*s/rad
    damping_gain: np.ndarray    # (n,) coefficient on R_m in C_bar: mu (joint_side_damping) or 1/mu (literal)
    viscous: np.ndarray         # (n,) R_f, N*m*s/rad
    coulomb: np.ndarray         # (n,) F_c, N*m
    sign_smoothing: float       # v_s, rad/s (0: the exact sign)
    tau_min: np.ndarray         # (n,) N*m
    tau_max: np.ndarray         # (n,) N*m


class Table5(NamedTuple):
    """Table 5: modelling errors, unknown load and measurement disturbance. All off by default."""
    active: bool                # any of the below is non-zero
    inertia_scale: float        # Delta_M = s M
    coriolis_scale: float       # Delta_C = s C
    gravity_scale: float        # Delta_G = s G  (or s M 1, literal_inertia)
    gravity_literal: bool       # Delta_G read as printed, 0.2 M(q) 1
    rotor_inertia_scale: float  # Delta_J_m = s J_m
    load: np.ndarray            # (3, n) amplitude N*m, frequency rad/s, phase rad: tau_L = A sin(w t + phi)
    measurement: np.ndarray     # (3, n) the same for Delta_E = A cos(w t + phi)


class PlantModel(NamedTuple):
    """The "true" system the simulator integrates: nominal drive plus Table 5 effects."""
    drive: Drive
    errors: Table5


# ---------------------------------------------------------------- eqs 2, 8, 9, 10

@njit
def friction(drive, dq):
    """tau_f = R_f dq + F_c sgn(dq) of eq. 2 (joint side, N*m), sgn smoothed by tanh."""
    vs = drive.sign_smoothing
    out = np.empty(dq.shape[0])
    for i in range(dq.shape[0]):
        v = dq[i]
        if vs > 0.0:
            sgn = math.tanh(v / vs)
        else:
            sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        out[i] = drive.viscous[i] * v + drive.coulomb[i] * sgn
    return out


@njit
def saturate(drive, tau):
    """tau_s of eq. 9.  A NaN entry (no comparison holds) becomes 0 clipped into the limits."""
    out = np.empty(tau.shape[0])
    for i in range(tau.shape[0]):
        t, lo, hi = tau[i], drive.tau_min[i], drive.tau_max[i]
        out[i] = hi if t >= hi else (lo if t <= lo else (t if t == t else min(max(0.0, lo), hi)))
    return out


@njit
def safe_torque(drive):
    """The fallback command: 0 clipped into [tau_min, tau_max] (N*m)."""
    out = np.empty(drive.tau_min.shape[0])
    for i in range(out.shape[0]):
        out[i] = min(max(0.0, drive.tau_min[i]), drive.tau_max[i])
    return out


@njit
def drive_mass_matrix(drive, q):
    """M_bar(q) = mu M(q) + J_m / mu of eq. 8 (row i scaled by mu_i)."""
    m = arms.mass_matrix(drive.arm, q)
    mu = drive.gear_ratio
    n = q.shape[0]
    out = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            out[i, j] = mu[i] * m[i, j]
        out[i, i] += drive.rotor_inertia[i] / mu[i]
    return out


@njit
def two_link_damping_matrix(drive, q, dq):
    """C_bar(q, dq) = mu C + damping_gain R_m of eq. 8 as a matrix, for the closed-form arm."""
    mu = drive.gear_ratio
    c = arms.two_link_coriolis_matrix(drive.arm.closed_form, q, dq)
    for i in range(2):
        for j in range(2):
            c[i, j] = mu[i] * c[i, j]
        c[i, i] += drive.damping_gain[i] * drive.motor_damping[i]
    return c


@njit
def drive_damping_torque(drive, q, dq):
    """C_bar(q, dq) dq of eq. 8: mu C dq plus the motor damping (damping_gain R_m) dq."""
    mu = drive.gear_ratio
    n = q.shape[0]
    out = np.empty(n)
    if drive.arm.kind == arms.TWO_LINK:  # through the matrix, row by row, as eq. 8 reads
        c_bar = two_link_damping_matrix(drive, q, dq)
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += c_bar[i, j] * dq[j]
            out[i] = acc
        return out
    cdq = arms.coriolis_torque(drive.arm, q, dq)
    for i in range(n):
        out[i] = mu[i] * cdq[i] + drive.damping_gain[i] * drive.motor_damping[i] * dq[i]
    return out


@njit
def drive_gravity(drive, q):
    """G_bar(q) = mu G(q) of eq. 8."""
    g = arms.gravity(drive.arm, q)
    out = np.empty(q.shape[0])
    for i in range(q.shape[0]):
        out[i] = drive.gear_ratio[i] * g[i]
    return out


@njit
def model_torque(drive, q, dq, v):
    """M_bar v + C_bar dq + G_bar + mu tau_f: the model part of eq. 34 (and of SMC's feedforward)."""
    m_bar = drive_mass_matrix(drive, q)
    g_bar = drive_gravity(drive, q)
    tau_f = friction(drive, dq)
    n = q.shape[0]
    out = np.empty(n)
    if drive.arm.kind == arms.TWO_LINK:  # row i of M_bar v + C_bar dq, term by term
        c_bar = two_link_damping_matrix(drive, q, dq)
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += m_bar[i, j] * v[j] + c_bar[i, j] * dq[j]
            out[i] = acc + g_bar[i] + drive.gear_ratio[i] * tau_f[i]
        return out
    c_dq = drive_damping_torque(drive, q, dq)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += m_bar[i, j] * v[j]
        out[i] = acc + c_dq[i] + g_bar[i] + drive.gear_ratio[i] * tau_f[i]
    return out


@njit
def drive_acceleration(drive, q, dq, tau):
    """ddq of eq. 8 for the nominal model and torque tau: M_bar^-1 (tau - G_bar - mu tau_f - C_bar dq)."""
    m_bar = drive_mass_matrix(drive, q)
    c_dq = drive_damping_torque(drive, q, dq)
    g_bar = drive_gravity(drive, q)
    tau_f = friction(drive, dq)
    n = q.shape[0]
    rhs = np.empty(n)
    for i in range(n):
        rhs[i] = tau[i] - g_bar[i] - drive.gear_ratio[i] * tau_f[i] - c_dq[i]
    return solve(m_bar, rhs)


@njit
def unexecuted_torque(tau, tau_s):
    """tau_n = tau - tau_s of eq. 10."""
    return tau - tau_s


@njit
def lumped_disturbance(f_ext, tau, tau_s):
    """The true f of eq. 11 for the command tau, which the network f_hat estimates.

    With the command tau on the right of eq. 11,
    ``M_bar ddq + C_bar dq + G_bar = tau - mu tau_f + f`` holds for
    ``f = -tau_n + f_ext`` (f_ext from :func:`external_disturbance`).
    The paper prints +tau_n, which would make the plant apply the unsaturated
    torque; the minus sign is the one consistent with eq. 9.
    """
    return f_ext - unexecuted_torque(tau, tau_s)


# ---------------------------------------------------------------- Table 5

@njit
def error_terms(plant, t, q, dq):
    """Delta terms of eq. 8: the extra inertia (n, n), and the force mu (tau_L + Delta_E) + mu (Delta_C dq + Delta_G)."""
    d = plant.errors
    dr = plant.drive
    mu = dr.gear_ratio
    n = q.shape[0]
    extra_m = np.zeros((n, n))
    force = np.zeros(n)
    if d.inertia_scale != 0.0 or d.rotor_inertia_scale != 0.0 or (d.gravity_scale != 0.0 and d.gravity_literal):
        m = arms.mass_matrix(dr.arm, q)
    else:
        m = extra_m
    if d.inertia_scale != 0.0:
        for i in range(n):
            for j in range(n):
                extra_m[i, j] += mu[i] * d.inertia_scale * m[i, j]
    if d.rotor_inertia_scale != 0.0:
        for i in range(n):
            extra_m[i, i] += d.rotor_inertia_scale * dr.rotor_inertia[i] / mu[i]
    if d.coriolis_scale != 0.0:
        cdq = arms.coriolis_torque(dr.arm, q, dq)
        for i in range(n):
            force[i] += mu[i] * d.coriolis_scale * cdq[i]
    if d.gravity_scale != 0.0:
        if d.gravity_literal:
            dg = np.empty(n)
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += m[i, j]
                dg[i] = d.gravity_scale * acc
        else:
            g = arms.gravity(dr.arm, q)
            dg = np.empty(n)
            for i in range(n):
                dg[i] = d.gravity_scale * g[i]
        for i in range(n):
            force[i] += mu[i] * dg[i]
    for i in range(n):
        a = d.load[0, i]
        if a != 0.0:
            force[i] += mu[i] * (a * math.sin(d.load[1, i] * t + d.load[2, i]))
    for i in range(n):
        a = d.measurement[0, i]
        if a != 0.0:
            force[i] += mu[i] * (a * math.cos(d.measurement[1, i] * t + d.measurement[2, i]))
    return extra_m, force


@njit
def plant_acceleration(plant, t, q, dq, tau_s):
    """ddq from eq. 8 with the applied (saturated) torque tau_s, Table 5 effects included."""
    dr = plant.drive
    m_bar = drive_mass_matrix(dr, q)
    c_dq = drive_damping_torque(dr, q, dq)
    g_bar = drive_gravity(dr, q)
    tau_f = friction(dr, dq)
    n = q.shape[0]
    rhs = np.empty(n)
    for i in range(n):
        rhs[i] = tau_s[i] - g_bar[i] - dr.gear_ratio[i] * tau_f[i] - c_dq[i]
    if plant.errors.active:
        extra_m, force = error_terms(plant, t, q, dq)
        for i in range(n):
            rhs[i] -= force[i]
            for j in range(n):
                m_bar[i, j] += extra_m[i, j]
    return solve(m_bar, rhs)


@njit
def external_disturbance(plant, t, q, dq, ddq):
    """The part of eq. 11's f that the plant owns (everything but tau_n).

    ``-mu (tau_L + Delta_E) - mu (Delta_M ddq + Delta_C dq + Delta_G) - Delta_J_m ddq / mu``;
    zero without Table 5 effects.  The simulator publishes this; see
    :func:`lumped_disturbance` for the full f.
    """
    n = q.shape[0]
    f = np.zeros(n)
    if plant.errors.active:
        extra_m, force = error_terms(plant, t, q, dq)
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += extra_m[i, j] * ddq[j]
            f[i] = -force[i] - acc
    return f


@njit
def plant_dynamics(t, x, u, plant):
    """dx/dt = f(t, x, u) with x = [q; dq] and u = tau_s (eqs 12-13)."""
    n = x.shape[0] // 2
    out = np.empty(2 * n)
    out[:n] = x[n:]
    out[n:] = plant_acceleration(plant, t, x[:n], x[n:], u)
    return out


@njit
def rk4_step(plant, t, x, u, dt):
    """One classical Runge-Kutta step of :func:`plant_dynamics`, u held over [t, t + dt] (zero-order hold).

    RK4 because the plant is smooth (Coulomb sgn is tanh-smoothed), the step is
    fixed by the paper's 1e-4 s sampling, and the torque is held as a digital
    controller's DAC holds it.  Error per step is O(dt^5).  Returns
    ``(x_next, k1)``; k1 = f(t, x, u) gives the true ddq for eq. 11.
    """
    h2 = 0.5 * dt
    k1 = plant_dynamics(t, x, u, plant)
    k2 = plant_dynamics(t + h2, x + h2 * k1, u, plant)
    k3 = plant_dynamics(t + h2, x + h2 * k2, u, plant)
    k4 = plant_dynamics(t + dt, x + dt * k3, u, plant)
    s = dt / 6.0
    return x + s * (k1 + 2.0 * k2 + 2.0 * k3 + k4), k1


@njit
def plant_period(plant, t, x, tau_cmd, dt):
    """One sampling period: apply sat(tau_cmd) (eq. 9) over [t, t + dt]; return (x_next, tau_s, f_ext at t)."""
    n = x.shape[0] // 2
    tau_s = saturate(plant.drive, tau_cmd)
    x_next, k1 = rk4_step(plant, t, x, tau_s, dt)
    f_ext = external_disturbance(plant, t, x[:n], x[n:], k1[n:])
    return x_next, tau_s, f_ext


@njit
def energy(plant, q, dq):
    """Total mechanical energy in motor units, 1/2 dq' M_bar dq + mu U(q) (one gear ratio on every joint)."""
    m_bar = drive_mass_matrix(plant.drive, q)
    kinetic = 0.0
    for i in range(q.shape[0]):
        for j in range(q.shape[0]):
            kinetic += dq[i] * m_bar[i, j] * dq[j]
    return 0.5 * kinetic + plant.drive.gear_ratio[0] * arms.potential_energy(plant.drive.arm, q)


# ---------------------------------------------------------------- construction

def _vec(v) -> np.ndarray:
    a = np.array(v, dtype=np.float64)
    a.setflags(write=False)
    return a


def drive_from_params(p, arm: Arm = None) -> Drive:
    """The nominal drive of a validated parameter block (either node)."""
    arm = arm if arm is not None else arms.arm_from_params(p)
    mu = _vec(p["drive.gear_ratio"])
    gain = 1.0 / mu if p["drive.reading"] == "literal" else mu
    return Drive(arm, mu, _vec(p["drive.rotor_inertia"]), _vec(p["drive.motor_damping"]), _vec(gain),
                 _vec(p["friction.viscous"]), _vec(p["friction.coulomb"]), float(p["friction.sign_smoothing"]),
                 _vec(p["torque.min"]), _vec(p["torque.max"]))


def table5_from_params(p) -> Table5:
    load = _vec([p["load.amplitude"], p["load.frequency"], p["load.phase"]])
    meas = _vec([p["measurement.amplitude"], p["measurement.frequency"], p["measurement.phase"]])
    scales = (p["errors.inertia_scale"], p["errors.coriolis_scale"], p["errors.gravity_scale"],
              p["errors.rotor_inertia_scale"])
    active = bool(any(scales) or np.any(load[0]) or np.any(meas[0]))
    return Table5(active, float(scales[0]), float(scales[1]), float(scales[2]),
                  p["errors.gravity_reading"] == "literal_inertia", float(scales[3]), load, meas)


def plant_from_params(p, arm: Arm = None) -> PlantModel:
    """The true plant from the validated ``blfanbg_sim`` block."""
    return PlantModel(drive_from_params(p, arm), table5_from_params(p))
