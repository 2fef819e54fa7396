"""The arm driven by PMSMs through a gearbox (paper Section 2), and its dynamics.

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Sequence, Tuple

from blfanbg_ros.core.models import Matrix, Vector, make_arm, mat_vec, solve


@dataclass(frozen=True)
class Drive:
    """Nominal arm + PMSM drive + friction: everything a model-based controller knows."""

    arm: object                      # TwoLinkArm or PlanarChain
    gear_ratio: Tuple[float, ...]    # mu, 1
    rotor_inertia: Tuple[float, ...]  # J_m, kg*m^2
    motor_damping: Tuple[float, ...]  # R_m, N*m*s/rad
    reading: str                     # joint_side_damping | literal
    viscous: Tuple[float, ...]       # R_f, N*m*s/rad
    coulomb: Tuple[float, ...]       # F_c, N*m
    sign_smoothing: float            # v_s, rad/s
    tau_min: Tuple[float, ...]       # N*m
    tau_max: Tuple[float, ...]       # N*m

    @property
    def n(self) -> int:
        return self.arm.n

    def damping_gain(self) -> Tuple[float, ...]:
        """Coefficient on R_m in C_bar (eq. 8): mu (default reading) or 1/mu (literal)."""
        if self.reading == "literal":
            return tuple(1.0 / mu for mu in self.gear_ratio)
        return tuple(self.gear_ratio)

    def matrices(self, q: Sequence[float], dq: Sequence[float]) -> Tuple[Matrix, Matrix, Vector]:
        """M_bar(q), C_bar(q, dq), G_bar(q) of eq. 8."""
        n = self.arm.n
        mu = self.gear_ratio
        m = self.arm.mass_matrix(q)
        c = self.arm.coriolis_matrix(q, dq)
        g = self.arm.gravity(q)
        rd = self.damping_gain()
        m_bar = [[mu[i] * m[i][j] for j in range(n)] for i in range(n)]
        c_bar = [[mu[i] * c[i][j] for j in range(n)] for i in range(n)]
        for i in range(n):
            m_bar[i][i] += self.rotor_inertia[i] / mu[i]
            c_bar[i][i] += rd[i] * self.motor_damping[i]
        g_bar = [mu[i] * g[i] for i in range(n)]
        return m_bar, c_bar, g_bar

    def friction(self, dq: Sequence[float]) -> Vector:
        """tau_f = R_f dq + F_c sgn(dq) of eq. 2 (joint side, N*m), sgn smoothed by tanh."""
        vs = self.sign_smoothing
        out = []
        for i, v in enumerate(dq):
            if vs > 0.0:
                sgn = math.tanh(v / vs)
            else:
                sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
            out.append(self.viscous[i] * v + self.coulomb[i] * sgn)
        return out

    def saturate(self, tau: Sequence[float]) -> Vector:
        """tau_s of eq. 9.  A NaN entry (no comparison holds) becomes 0 clipped into the limits."""
        lo, hi = self.tau_min, self.tau_max
        return [hi[i] if t >= hi[i] else (lo[i] if t <= lo[i] else
                (t if t == t else min(max(0.0, lo[i]), hi[i]))) for i, t in enumerate(tau)]


def unexecuted_torque(tau: Sequence[float], tau_s: Sequence[float]) -> Vector:
    """tau_n = tau - tau_s of eq. 10."""
    return [a - b for a, b in zip(tau, tau_s)]


def lumped_disturbance(f_ext: Sequence[float], tau: Sequence[float], tau_s: Sequence[float]) -> Vector:
    """The true f of eq. 11 for the command tau, which the network f_hat estimates.

    With the command tau on the right of eq. 11,
    ``M_bar ddq + C_bar dq + G_bar = tau - mu tau_f + f`` holds for
    ``f = -tau_n + f_ext`` (f_ext from :meth:`Plant.external_disturbance`).
    The paper prints +tau_n, which would make the plant apply the unsaturated
    torque; the minus sign is the one consistent with eq. 9.
    """
    return [fe - tn for fe, tn in zip(f_ext, unexecuted_torque(tau, tau_s))]


@dataclass(frozen=True)
class Disturbances:
    """Table 5: modelling errors, unknown load and measurement disturbance. All off by default."""

    inertia_scale: float = 0.0        # Delta_M = s M
    coriolis_scale: float = 0.0       # Delta_C = s C
    gravity_scale: float = 0.0        # Delta_G = s G  (or s M 1, literal)
    gravity_reading: str = "gravity"
    rotor_inertia_scale: float = 0.0  # Delta_J_m = s J_m
    load_amplitude: Tuple[float, ...] = ()     # N*m
    load_frequency: Tuple[float, ...] = ()     # rad/s
    load_phase: Tuple[float, ...] = ()         # rad
    meas_amplitude: Tuple[float, ...] = ()     # N*m
    meas_frequency: Tuple[float, ...] = ()     # rad/s
    meas_phase: Tuple[float, ...] = ()         # rad

    def load(self, t: float) -> Vector:
        """tau_L(t) = A sin(w t + phi) (Table 5)."""
        return [a * math.sin(w * t + p) for a, w, p in zip(self.load_amplitude, self.load_frequency, self.load_phase)]

    def measurement(self, t: float) -> Vector:
        """Delta_E(t) = A cos(w t + phi) (Table 5)."""
        return [a * math.cos(w * t + p) for a, w, p in zip(self.meas_amplitude, self.meas_frequency, self.meas_phase)]

    def any(self) -> bool:
        return bool(self.inertia_scale or self.coriolis_scale or self.gravity_scale or self.rotor_inertia_scale
                    or any(self.load_amplitude) or any(self.meas_amplitude))


@dataclass(frozen=True)
class Plant:
    """The "true" system the simulator integrates: nominal drive plus Table 5 effects."""

    drive: Drive
    dist: Disturbances

    @property
    def n(self) -> int:
        return self.drive.arm.n

    def _error_terms(self, t: float, q: Sequence[float], dq: Sequence[float]):
        """Delta terms of eq. 8: extra inertia (matrix), and the velocity/position force vector."""
        d, dr = self.dist, self.drive
        n = dr.arm.n
        mu = dr.gear_ratio
        extra_m = [[0.0] * n for _ in range(n)]
        force = [0.0] * n  # mu (tau_L + Delta_E) + mu (Delta_C dq + Delta_G)
        if d.inertia_scale or d.rotor_inertia_scale or (d.gravity_scale and d.gravity_reading == "literal_inertia"):
            m = dr.arm.mass_matrix(q)
        if d.inertia_scale:
            for i in range(n):
                for j in range(n):
                    extra_m[i][j] += mu[i] * d.inertia_scale * m[i][j]
        if d.rotor_inertia_scale:
            for i in range(n):
                extra_m[i][i] += d.rotor_inertia_scale * dr.rotor_inertia[i] / mu[i]
        if d.coriolis_scale:
            cdq = mat_vec(dr.arm.coriolis_matrix(q, dq), dq)
            for i in range(n):
                force[i] += mu[i] * d.coriolis_scale * cdq[i]
        if d.gravity_scale:
            if d.gravity_reading == "literal_inertia":
                dg = [d.gravity_scale * sum(row) for row in m]
            else:
                dg = [d.gravity_scale * g for g in dr.arm.gravity(q)]
            for i in range(n):
                force[i] += mu[i] * dg[i]
        if d.load_amplitude:
            for i, v in enumerate(d.load(t)):
                force[i] += mu[i] * v
        if d.meas_amplitude:
            for i, v in enumerate(d.measurement(t)):
                force[i] += mu[i] * v
        return extra_m, force

    def acceleration(self, t: float, q: Sequence[float], dq: Sequence[float], tau_s: Sequence[float]) -> Vector:
        """ddq from eq. 8 with the applied (saturated) torque tau_s."""
        dr = self.drive
        n = dr.arm.n
        m_bar, c_bar, g_bar = dr.matrices(q, dq)
        tau_f = dr.friction(dq)
        mu = dr.gear_ratio
        rhs = [tau_s[i] - g_bar[i] - mu[i] * tau_f[i] - sum(c_bar[i][j] * dq[j] for j in range(n)) for i in range(n)]
        if self.dist.any():
            extra_m, force = self._error_terms(t, q, dq)
            for i in range(n):
                rhs[i] -= force[i]
                for j in range(n):
                    m_bar[i][j] += extra_m[i][j]
        return solve(m_bar, rhs)

    def external_disturbance(self, t: float, q: Sequence[float], dq: Sequence[float], ddq: Sequence[float]) -> Vector:
        """The part of eq. 11's f that the plant owns (everything but tau_n).

        ``-mu (tau_L + Delta_E) - mu (Delta_M ddq + Delta_C dq + Delta_G) - Delta_J_m ddq / mu``;
        zero without Table 5 effects.  The simulator publishes this; see
        :func:`lumped_disturbance` for the full f.
        """
        n = self.n
        f = [0.0] * n
        if self.dist.any():
            extra_m, force = self._error_terms(t, q, dq)
            for i in range(n):
                f[i] = -force[i] - sum(extra_m[i][j] * ddq[j] for j in range(n))
        return f

    def dynamics(self, t: float, x: Sequence[float], u: Sequence[float]) -> Vector:
        """dx/dt = f(t, x, u) with x = [q; dq] and u = tau_s (eqs 12-13)."""
        n = self.n
        q, dq = x[:n], x[n:]
        return list(dq) + self.acceleration(t, q, dq, u)

    def energy(self, q: Sequence[float], dq: Sequence[float]) -> float:
        """Total mechanical energy in motor units: 1/2 dq' M_bar dq + mu U(q).

        Defined for one gear ratio on every joint only: with unequal mu_i the
        drive's gravity mu_i G_i(q) is not the gradient of any potential.
        """
        mu = self.drive.gear_ratio
        if any(m != mu[0] for m in mu):
            raise ValueError(f"drive.gear_ratio: {list(mu)}, rule: energy() needs one gear ratio on every joint")
        m_bar, _, _ = self.drive.matrices(q, dq)
        n = self.n
        kinetic = 0.5 * sum(dq[i] * m_bar[i][j] * dq[j] for i in range(n) for j in range(n))
        return kinetic + self.drive.gear_ratio[0] * self.drive.arm.potential_energy(q)


def drive_from_params(p) -> Drive:
    """Build the nominal drive from a validated parameter dict (either node block)."""
    arm = make_arm(p["arm.model"], p["arm.link_masses"], p["arm.link_lengths"], p["arm.gravity"])
    return Drive(
        arm=arm,
        gear_ratio=tuple(p["drive.gear_ratio"]),
        rotor_inertia=tuple(p["drive.rotor_inertia"]),
        motor_damping=tuple(p["drive.motor_damping"]),
        reading=p["drive.reading"],
        viscous=tuple(p["friction.viscous"]),
        coulomb=tuple(p["friction.coulomb"]),
        sign_smoothing=p["friction.sign_smoothing"],
        tau_min=tuple(p["torque.min"]),
        tau_max=tuple(p["torque.max"]),
    )


def plant_from_params(p) -> Plant:
    """Build the true plant from the validated ``blfanbg_sim`` block."""
    dist = Disturbances(
        inertia_scale=p["errors.inertia_scale"],
        coriolis_scale=p["errors.coriolis_scale"],
        gravity_scale=p["errors.gravity_scale"],
        gravity_reading=p["errors.gravity_reading"],
        rotor_inertia_scale=p["errors.rotor_inertia_scale"],
        load_amplitude=tuple(p["load.amplitude"]) if any(p["load.amplitude"]) else (),
        load_frequency=tuple(p["load.frequency"]),
        load_phase=tuple(p["load.phase"]),
        meas_amplitude=tuple(p["measurement.amplitude"]) if any(p["measurement.amplitude"]) else (),
        meas_frequency=tuple(p["measurement.frequency"]),
        meas_phase=tuple(p["measurement.phase"]),
    )
    return Plant(drive=drive_from_params(p), dist=dist)
