"""The arm driven by PMSMs through a gearbox (paper Section 2), and its dynamics, compiled.

All torques here are electromagnetic motor torques (N*m at the motor shaft), the
units of eq. 8, eq. 9 and the controller output; joint angles are in rad.

Readings of the paper chosen here (README, "Paper notes"):

* eq. 8's drive terms: ``M_bar = mu*M + J_m/mu`` always (it follows from
  eqs 5-6 and Property 1); ``C_bar = mu*C + R_m`` by default
  (``rm_joint_side``: Table 1's R_m is the joint-side damping), ``mu*C + mu*R_m``
  (``joint_side_damping``: R_m read as the motor damping reflected to the joint,
  R_m_motor = mu^2 R_m), or ``mu*C + R_m/mu`` as printed (``literal``).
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
from blfanbg_ros.core.jit import filled, inlined, njit, njit_noalloc
from blfanbg_ros.core import rigid_body as rb
from blfanbg_ros.core.linalg import solve_into

# drive.reading -> coefficient on R_m in C_bar (eq. 8), as a function of mu
READINGS = {"joint_side_damping": lambda mu: mu, "literal": lambda mu: 1.0 / mu,
            "rm_joint_side": lambda mu: np.ones_like(mu)}


class Drive(NamedTuple):
    """Nominal arm + PMSM drive + friction: everything a model-based controller knows."""
    arm: Arm
    gear_ratio: np.ndarray      # (n,) mu, 1
    rotor_inertia: np.ndarray   # (n,) J_m, kg*m^2
    motor_damping: np.ndarray   # (n,) R_m, N*m*s/rad
    damping_gain: np.ndarray    # (n,) coefficient on R_m in C_bar: mu, 1/mu or 1 (READINGS)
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
    substeps: int = 1           # RK4 steps per sampling period, the torque held over all of them (plant.substeps)


class Workspace(NamedTuple):
    """Scratch arrays for one arm's dynamics, so that no period allocates (see :func:`workspace`)."""
    m: np.ndarray          # (n, n) M(q), kg*m^2
    c: np.ndarray          # (n, n) C(q, dq), closed form only
    cdq: np.ndarray        # (n,) C dq, N*m
    g: np.ndarray          # (n,) G(q), N*m
    m_bar: np.ndarray      # (n, n) eq. 8
    c_bar_dq: np.ndarray   # (n,) C_bar dq
    g_bar: np.ndarray      # (n,) G_bar
    tau_f: np.ndarray      # (n,) eq. 2
    rhs: np.ndarray        # (n,)
    aug: np.ndarray        # (n, n + 1) the solve's augmented matrix
    extra_m: np.ndarray    # (n, n) Table 5 inertia
    force: np.ndarray      # (n,) Table 5 force
    stages: np.ndarray     # (5, 2n) RK4's k1..k4 and the stage state
    chain: np.ndarray      # (n, rigid_body.NW) the recursive algorithms' scratch
    f_ext: np.ndarray      # (n,) N*m, the plant's part of eq. 11's f at the start of the last RK4 step


@njit
def workspace(n):
    """A Workspace for an n-joint arm (from Python or from compiled code)."""
    return Workspace(np.empty((n, n)), np.zeros((n, n)), np.empty(n), np.empty(n), np.empty((n, n)), np.empty(n),
                     np.empty(n), np.empty(n), np.empty(n), np.empty((n, n + 1)), np.empty((n, n)), np.empty(n),
                     np.empty((5, 2 * n)), np.empty((n, rb.NW)), np.zeros(n))


# ---------------------------------------------------------------- eqs 2, 8, 9, 10
#
# Hot functions read each array out of its NamedTuple once, into a local: every
# attribute access of a tuple-held array costs a reference-count pair, which in
# an inner loop costs more than the arithmetic.

@njit(inline="always")
def friction_into(drive, dq, out):
    """tau_f = R_f dq + F_c sgn(dq) of eq. 2 (joint side, N*m), sgn smoothed by tanh."""
    vs = drive.sign_smoothing
    viscous, coulomb = drive.viscous, drive.coulomb
    for i in range(dq.shape[0]):
        v = dq[i]
        if vs > 0.0:
            sgn = math.tanh(v / vs)
        else:
            sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        out[i] = viscous[i] * v + coulomb[i] * sgn


@njit(inline="always")
def saturate_into(drive, tau, out):
    """tau_s of eq. 9.  A NaN entry (no comparison holds) becomes 0 clipped into the limits."""
    tau_min, tau_max = drive.tau_min, drive.tau_max
    for i in range(tau.shape[0]):
        t, lo, hi = tau[i], tau_min[i], tau_max[i]
        out[i] = hi if t >= hi else (lo if t <= lo else (t if t == t else min(max(0.0, lo), hi)))


@njit(inline="always")
def safe_torque_into(drive, out):
    """The fallback command: 0 clipped into [tau_min, tau_max] (N*m)."""
    tau_min, tau_max = drive.tau_min, drive.tau_max
    for i in range(out.shape[0]):
        out[i] = min(max(0.0, tau_min[i]), tau_max[i])


@njit(inline="always")
def damping_entry(mu, c, gain, r_m, i, j):
    """C_bar_ij of eq. 8 for the closed-form arm: mu_i C_ij, plus damping_gain_i R_m,i on the diagonal."""
    cb = mu[i] * c[i, j]
    if i == j:
        cb += gain[i] * r_m[i]
    return cb


@njit(inline="always")
def drive_terms_into(drive, q, dq, ws):
    """Eq. 8's M_bar = mu M + J_m / mu, C_bar dq = mu C dq + damping_gain R_m dq and G_bar = mu G, and
    eq. 2's tau_f, into ws.m_bar, ws.c_bar_dq, ws.g_bar, ws.tau_f."""
    m, c, cdq, g = ws.m, ws.c, ws.cdq, ws.g
    m_bar, c_bar_dq, g_bar = ws.m_bar, ws.c_bar_dq, ws.g_bar
    arms.arm_terms_into(drive.arm, q, dq, m, c, cdq, g, ws.chain)
    mu, j_m, gain, r_m = drive.gear_ratio, drive.rotor_inertia, drive.damping_gain, drive.motor_damping
    n = q.shape[0]
    for i in range(n):
        for j in range(n):
            m_bar[i, j] = mu[i] * m[i, j]
        m_bar[i, i] += j_m[i] / mu[i]
        g_bar[i] = mu[i] * g[i]
    if drive.arm.kind == arms.TWO_LINK:  # through the matrix, row by row, as eq. 8 reads
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += damping_entry(mu, c, gain, r_m, i, j) * dq[j]
            c_bar_dq[i] = acc
    else:
        for i in range(n):
            c_bar_dq[i] = mu[i] * cdq[i] + gain[i] * r_m[i] * dq[i]
    friction_into(drive, dq, ws.tau_f)


@njit(inline="always")
def model_torque_into(drive, q, dq, v, ws, out):
    """M_bar v + C_bar dq + G_bar + mu tau_f: the model part of eq. 34 (and of SMC's feedforward)."""
    drive_terms_into(drive, q, dq, ws)
    m_bar, c, c_bar_dq, g_bar, tau_f = ws.m_bar, ws.c, ws.c_bar_dq, ws.g_bar, ws.tau_f
    mu, gain, r_m = drive.gear_ratio, drive.damping_gain, drive.motor_damping
    n = q.shape[0]
    if drive.arm.kind == arms.TWO_LINK:  # row i of M_bar v + C_bar dq, term by term
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += m_bar[i, j] * v[j] + damping_entry(mu, c, gain, r_m, i, j) * dq[j]
            out[i] = acc + g_bar[i] + mu[i] * tau_f[i]
    else:
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += m_bar[i, j] * v[j]
            out[i] = acc + c_bar_dq[i] + g_bar[i] + mu[i] * tau_f[i]


@njit(inline="always")
def nominal_rhs(drive, tau, ws):
    """ws.rhs = tau - G_bar - mu tau_f - C_bar dq (eq. 8 solved for M_bar ddq), after drive_terms_into."""
    rhs, g_bar, tau_f, c_bar_dq, mu = ws.rhs, ws.g_bar, ws.tau_f, ws.c_bar_dq, drive.gear_ratio
    for i in range(tau.shape[0]):
        rhs[i] = tau[i] - g_bar[i] - mu[i] * tau_f[i] - c_bar_dq[i]


@njit(inline="always")
def drive_acceleration_into(drive, q, dq, tau, ws, out):
    """ddq of eq. 8 for the nominal model and torque tau."""
    drive_terms_into(drive, q, dq, ws)
    nominal_rhs(drive, tau, ws)
    solve_into(ws.m_bar, ws.rhs, ws.aug, out)


@njit(inline="always")
def lumped_disturbance_into(f_ext, tau, tau_s, out):
    """The true f of eq. 11 for the command tau, which the network f_hat estimates.

    With the command tau on the right of eq. 11,
    ``M_bar ddq + C_bar dq + G_bar = tau - mu tau_f + f`` holds for
    ``f = -tau_n + f_ext``, tau_n = tau - tau_s of eq. 10 (f_ext from
    :func:`external_disturbance_into`).  The paper prints +tau_n, which would
    make the plant apply the unsaturated torque; the minus sign is the one
    consistent with eq. 9.
    """
    for i in range(f_ext.shape[0]):
        out[i] = f_ext[i] - (tau[i] - tau_s[i])


# ---------------------------------------------------------------- Table 5

@njit(inline="always")
def error_terms_into(plant, t, q, dq, ws):
    """Delta terms of eq. 8 into ws.extra_m (inertia) and ws.force (mu (tau_L + Delta_E) + mu (Delta_C dq + Delta_G)).

    Call after :func:`drive_terms_into` for the same (q, dq): it reuses M, C dq and G in ws.
    """
    d = plant.errors
    mu, j_m = plant.drive.gear_ratio, plant.drive.rotor_inertia
    m, cdq, g, extra_m, force = ws.m, ws.cdq, ws.g, ws.extra_m, ws.force
    load, meas = d.load, d.measurement
    n = q.shape[0]
    for i in range(n):
        force[i] = 0.0
        for j in range(n):
            extra_m[i, j] = 0.0
    if d.inertia_scale != 0.0:
        for i in range(n):
            for j in range(n):
                extra_m[i, j] += mu[i] * d.inertia_scale * m[i, j]
    if d.rotor_inertia_scale != 0.0:
        for i in range(n):
            extra_m[i, i] += d.rotor_inertia_scale * j_m[i] / mu[i]
    if d.coriolis_scale != 0.0:
        for i in range(n):
            force[i] += mu[i] * d.coriolis_scale * cdq[i]
    if d.gravity_scale != 0.0:
        for i in range(n):
            if d.gravity_literal:
                acc = 0.0
                for j in range(n):
                    acc += m[i, j]
                dg = d.gravity_scale * acc
            else:
                dg = d.gravity_scale * g[i]
            force[i] += mu[i] * dg
    for i in range(n):
        a = load[0, i]
        if a != 0.0:
            force[i] += mu[i] * (a * math.sin(load[1, i] * t + load[2, i]))
    for i in range(n):
        a = meas[0, i]
        if a != 0.0:
            force[i] += mu[i] * (a * math.cos(meas[1, i] * t + meas[2, i]))


@njit(inline="always")
def plant_acceleration_into(plant, t, q, dq, tau_s, ws, out):
    """ddq from eq. 8 with the applied (saturated) torque tau_s, Table 5 effects included."""
    drive_terms_into(plant.drive, q, dq, ws)
    nominal_rhs(plant.drive, tau_s, ws)
    n = q.shape[0]
    if plant.errors.active:
        error_terms_into(plant, t, q, dq, ws)
        rhs, force, m_bar, extra_m = ws.rhs, ws.force, ws.m_bar, ws.extra_m
        for i in range(n):
            rhs[i] -= force[i]
            for j in range(n):
                m_bar[i, j] += extra_m[i, j]
    solve_into(ws.m_bar, ws.rhs, ws.aug, out)


@njit(inline="always")
def external_disturbance_into(plant, t, q, dq, ddq, ws, out):
    """The part of eq. 11's f that the plant owns (everything but tau_n).

    ``-mu (tau_L + Delta_E) - mu (Delta_M ddq + Delta_C dq + Delta_G) - Delta_J_m ddq / mu``;
    zero without Table 5 effects.  The simulator publishes this; see
    :func:`lumped_disturbance_into` for the full f.
    """
    if plant.errors.active:
        drive_terms_into(plant.drive, q, dq, ws)
        error_terms_into(plant, t, q, dq, ws)
    disturbance_from_terms(plant, ddq, ws, out)


@njit(inline="always")
def disturbance_from_terms(plant, ddq, ws, out):
    """:func:`external_disturbance_into` from the Table 5 terms already in ws.extra_m and ws.force (those of
    :func:`error_terms_into` at the same t, q, dq, as :func:`plant_acceleration_into` leaves them)."""
    n = ddq.shape[0]
    if not plant.errors.active:
        for i in range(n):
            out[i] = 0.0
        return
    extra_m, force = ws.extra_m, ws.force
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += extra_m[i, j] * ddq[j]
        out[i] = -force[i] - acc


@njit(inline="always")
def plant_dynamics_into(t, x, u, plant, ws, out):
    """dx/dt = f(t, x, u) with x = [q; dq] and u = tau_s (eqs 12-13), into out."""
    n = x.shape[0] // 2
    for i in range(n):
        out[i] = x[n + i]  # d(q)/dt = dq (an element loop: an array slice assignment would allocate)
    plant_acceleration_into(plant, t, x[:n], x[n:], u, ws, out[n:])


@njit_noalloc
def rk4_step_into(plant, t, x, u, dt, ws, x_next):
    """One classical Runge-Kutta step of :func:`plant_dynamics_into`, u held over [t, t + dt] (zero-order hold).

    RK4 because the plant is smooth (Coulomb sgn is tanh-smoothed), the step is
    fixed by the paper's 1e-4 s sampling, and the torque is held as a digital
    controller's DAC holds it.  Error per step is O(dt^5).  Leaves k1 = f(t, x, u)
    in ws.stages[0] (the true ddq for eq. 11) and the plant's part of eq. 11's f at
    (t, x) in ws.f_ext: both come from the first stage, whose Table 5 terms the
    later stages overwrite (recomputing them for f_ext cost a fifth of the plant's
    time with Table 5 effects on).
    """
    k1, k2, k3, k4, xs = ws.stages[0], ws.stages[1], ws.stages[2], ws.stages[3], ws.stages[4]
    m = x.shape[0]
    h2 = 0.5 * dt
    plant_dynamics_into(t, x, u, plant, ws, k1)
    disturbance_from_terms(plant, k1[m // 2:], ws, ws.f_ext)
    for i in range(m):
        xs[i] = x[i] + h2 * k1[i]
    plant_dynamics_into(t + h2, xs, u, plant, ws, k2)
    for i in range(m):
        xs[i] = x[i] + h2 * k2[i]
    plant_dynamics_into(t + h2, xs, u, plant, ws, k3)
    for i in range(m):
        xs[i] = x[i] + dt * k3[i]
    plant_dynamics_into(t + dt, xs, u, plant, ws, k4)
    s = dt / 6.0
    for i in range(m):
        x_next[i] = x[i] + s * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit_noalloc
def plant_period_into(plant, t, x, tau_cmd, dt, ws, x_next, tau_s, f_ext):
    """One sampling period: apply sat(tau_cmd) (eq. 9) over [t, t + dt]; x_next, tau_s and f_ext at t.

    The period is integrated by ``plant.substeps`` RK4 steps of h = dt / substeps under the same held torque
    (1, the default, is one step of dt: the arithmetic of a single step, bit for bit).  f_ext is the first
    sub-step's (at t, from its k1), taken before the later sub-steps overwrite it.  One compiled RK4 step
    serves every sub-step: a second, inlined copy of the four stages for the first one doubled the plant's
    cold compile.
    """
    n = x.shape[0] // 2
    sub = plant.substeps
    h = dt / sub
    saturate_into(plant.drive, tau_cmd, tau_s)
    rk4_step_into(plant, t, x, tau_s, h, ws, x_next)
    for i in range(n):
        f_ext[i] = ws.f_ext[i]
    for j in range(1, sub):
        rk4_step_into(plant, t + j * h, x_next, tau_s, h, ws, x_next)  # in place: each entry reads its own old value


# plant_period_into as the offline closed loop calls it, once per step: compiled into the loop (core.jit.inlined),
# as controllers.control_step_inlined is.  A call passes every array of the PlantModel and its Workspace field by
# field; inlined, the 2-DOF loop went from 1.31-1.36 to 1.20-1.22 us/step (best of 7 x 100,000 steps, two rounds,
# step.yaml; periodic.yaml and step_table5.yaml ~10 % too) with the cold compile unchanged (174 s against 180 s)
# and every result bit for bit the same.  RK4's stages stay one called function: inlined as well they gained
# a little more and tripled the cold compile (584 s).  The sim node calls plant_period, which calls it.
plant_period_inlined = inlined(plant_period_into)


# ---------------------------------------------------------------- allocating forms (tests, callers outside loops)

def friction(drive, dq):
    """Eq. 2's tau_f at dq (N*m), a new array."""
    return filled(friction_into, len(dq), drive, np.asarray(dq, dtype=np.float64))


def saturate(drive, tau):
    """Eq. 9's tau_s for tau (N*m), a new array."""
    return filled(saturate_into, len(tau), drive, np.asarray(tau, dtype=np.float64))


def safe_torque(drive):
    """The fallback command (N*m), a new array."""
    return filled(safe_torque_into, drive.tau_min.shape[0], drive)


@njit
def drive_terms(drive, q, dq):
    """(M_bar, C_bar dq, G_bar, tau_f) of eqs 8 and 2 at (q, dq), freshly allocated."""
    ws = workspace(q.shape[0])
    drive_terms_into(drive, q, dq, ws)
    return ws.m_bar, ws.c_bar_dq, ws.g_bar, ws.tau_f


@njit
def two_link_damping_matrix(drive, q, dq):
    """C_bar(q, dq) of eq. 8 as a matrix, for the closed-form arm."""
    ws = workspace(q.shape[0])
    drive_terms_into(drive, q, dq, ws)
    out = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            out[i, j] = damping_entry(drive.gear_ratio, ws.c, drive.damping_gain, drive.motor_damping, i, j)
    return out


@njit
def model_torque(drive, q, dq, v):
    out = np.empty(q.shape[0])
    model_torque_into(drive, q, dq, v, workspace(q.shape[0]), out)
    return out


@njit
def drive_acceleration(drive, q, dq, tau):
    out = np.empty(q.shape[0])
    drive_acceleration_into(drive, q, dq, tau, workspace(q.shape[0]), out)
    return out


@njit
def unexecuted_torque(tau, tau_s):
    """tau_n = tau - tau_s of eq. 10."""
    return tau - tau_s


@njit
def lumped_disturbance(f_ext, tau, tau_s):
    out = np.empty(f_ext.shape[0])
    lumped_disturbance_into(f_ext, tau, tau_s, out)
    return out


@njit
def plant_acceleration(plant, t, q, dq, tau_s):
    out = np.empty(q.shape[0])
    plant_acceleration_into(plant, t, q, dq, tau_s, workspace(q.shape[0]), out)
    return out


@njit
def external_disturbance(plant, t, q, dq, ddq):
    out = np.empty(q.shape[0])
    external_disturbance_into(plant, t, q, dq, ddq, workspace(q.shape[0]), out)
    return out


@njit
def rk4_step(plant, t, x, u, dt):
    """(x_next, k1) of :func:`rk4_step_into`."""
    n = x.shape[0] // 2
    ws = workspace(n)
    x_next = np.empty(2 * n)
    rk4_step_into(plant, t, x, u, dt, ws, x_next)
    return x_next, ws.stages[0].copy()


@njit
def plant_period(plant, t, x, tau_cmd, dt):
    """One sampling period, as the sim node calls it: (x_next, tau_s, f_ext), freshly allocated.

    The workspace is made here, not passed in: allocating its arrays costs less
    than unboxing them from Python on every call.
    """
    n = x.shape[0] // 2
    x_next, tau_s, f_ext = np.empty(2 * n), np.empty(n), np.empty(n)
    plant_period_into(plant, t, x, tau_cmd, dt, workspace(n), x_next, tau_s, f_ext)
    return x_next, tau_s, f_ext


@njit
def energy(plant, q, dq):
    """Total mechanical energy in motor units, 1/2 dq' M_bar dq + mu U(q) (one gear ratio on every joint)."""
    m_bar = drive_terms(plant.drive, q, dq)[0]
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
    gain = READINGS[p["drive.reading"]](mu)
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
    return PlantModel(drive_from_params(p, arm), table5_from_params(p), int(p.get("plant.substeps", 1)))


# ---------------------------------------------------------------- plant sub-steps (docs/rate_study.md)

RK4_REAL_LIMIT = 2.785   # RK4's stability interval on the negative real axis: |R(h lambda)| < 1 for h lambda < 2.785
SUBSTEP_MARGIN = 0.5     # the rule keeps h * lambda within half of it (RK4's R(z) > 0 on the whole real interval,
#                          so no step oscillates; at half the limit R(-1.39) = 0.27 against exp(-1.39) = 0.25)


def velocity_mode(plant, q) -> float:
    """The plant's stiffest velocity mode (1/s) at rest at q: max |eig(d ddq / d dq)| at dq = 0, tau = 0.  The
    tanh-smoothed Coulomb friction (eq. 2) is steepest at dq = 0: friction.coulomb / friction.sign_smoothing
    over the reflected inertia.  Forward differences of 1e-7 rad/s (a tenth of a thousandth of v_s = 1e-3)."""
    q = np.asarray(q, dtype=np.float64)
    n, step = q.shape[0], 1e-7
    dq, tau = np.zeros(n), np.zeros(n)
    a0 = plant_acceleration(plant, 0.0, q, dq, tau)
    jac = np.empty((n, n))
    for j in range(n):
        d = dq.copy()
        d[j] += step
        jac[:, j] = (plant_acceleration(plant, 0.0, q, d, tau) - a0) / step
    return float(np.max(np.abs(np.linalg.eigvals(jac))))


def substeps_for(plant, q, dt: float, margin: float = SUBSTEP_MARGIN) -> int:
    """The rule for plant.substeps: the fewest RK4 sub-steps k with (dt / k) * lambda <= margin * 2.785, lambda
    the stiffest velocity mode at q (:func:`velocity_mode`)."""
    return max(1, math.ceil(velocity_mode(plant, q) * dt / (margin * RK4_REAL_LIMIT)))
