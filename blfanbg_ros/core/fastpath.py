"""Fast path: the 2-DOF plant right-hand side fused into scalar code.

Profiling (cProfile, 0.5 s of config/step.yaml) put half the offline step in
``Plant.dynamics``: building M_bar, C_bar and G_bar as lists of lists four
times per RK4 step.  :func:`two_link_dynamics` computes the same eq. 8 with
eq. 51 written out and every constant bound once.  It is used only for the
``two_link`` arm; ``Plant.dynamics`` (the readable path) stays the reference
and test_fastpath.py checks the two agree to 1e-12 relative on random states,
with and without Table 5 effects.
"""

from __future__ import annotations

import math


def two_link_dynamics(plant):
    """Return f(t, x, u) -> dx for a Plant whose arm is a TwoLinkArm."""
    arm, dr, d = plant.drive.arm, plant.drive, plant.dist
    m1, m2, l1, l2, g = arm.m1, arm.m2, arm.l1, arm.l2, arm.g
    mu1, mu2 = dr.gear_ratio
    jm1, jm2 = dr.rotor_inertia
    rd1, rd2 = dr.damping_gain()
    rm1, rm2 = rd1 * dr.motor_damping[0], rd2 * dr.motor_damping[1]  # C_bar diagonal, N*m*s/rad
    rf1, rf2 = dr.viscous
    fc1, fc2 = dr.coulomb
    vs = dr.sign_smoothing
    tanh, cos, sin = math.tanh, math.cos, math.sin
    a11 = m1 * l1 * l1 + m2 * l1 * l1 + m2 * l2 * l2  # M11 without the cos term, kg*m^2
    a22 = m2 * l2 * l2
    b = m2 * l1 * l2
    g1 = (m1 + m2) * l1 * g
    g2 = m2 * l2 * g
    # Table 5 scalings; the inertia error multiplies M by (1 + s) on the arm part
    sm = 1.0 + d.inertia_scale
    sc = 1.0 + d.coriolis_scale
    literal_g = d.gravity_reading == "literal_inertia"
    sg = d.gravity_scale
    jm1_eff = (1.0 + d.rotor_inertia_scale) * jm1 / mu1
    jm2_eff = (1.0 + d.rotor_inertia_scale) * jm2 / mu2
    load = d.load if d.load_amplitude else None
    meas = d.measurement if d.meas_amplitude else None

    def f(t, x, u):
        q1, q2, dq1, dq2 = x
        c2 = cos(q2)
        s2 = sin(q2)
        m12 = a22 + b * c2
        m11 = a11 + 2.0 * b * c2
        # mu * (1 + s_M) * M + (1 + s_J) J_m / mu
        M11 = mu1 * sm * m11 + jm1_eff
        M12 = mu1 * sm * m12
        M21 = mu2 * sm * m12
        M22 = mu2 * sm * a22 + jm2_eff
        h = b * s2
        cdq1 = -h * dq2 * dq1 + (-h * dq1 - h * dq2) * dq2
        cdq2 = h * dq1 * dq1
        c1 = cos(q1)
        c12 = cos(q1 + q2)
        G1 = g1 * c1 + g2 * c12
        G2 = g2 * c12
        if sg:
            if literal_g:
                G1 += sg * (m11 + m12)
                G2 += sg * (m12 + a22)
            else:
                G1 *= 1.0 + sg
                G2 *= 1.0 + sg
        if vs > 0.0:
            tf1 = rf1 * dq1 + fc1 * tanh(dq1 / vs)
            tf2 = rf2 * dq2 + fc2 * tanh(dq2 / vs)
        else:
            tf1 = rf1 * dq1 + fc1 * ((dq1 > 0.0) - (dq1 < 0.0))
            tf2 = rf2 * dq2 + fc2 * ((dq2 > 0.0) - (dq2 < 0.0))
        r1 = u[0] - mu1 * (sc * cdq1 + G1 + tf1) - rm1 * dq1
        r2 = u[1] - mu2 * (sc * cdq2 + G2 + tf2) - rm2 * dq2
        if load is not None:
            tl = load(t)
            r1 -= mu1 * tl[0]
            r2 -= mu2 * tl[1]
        if meas is not None:
            de = meas(t)
            r1 -= mu1 * de[0]
            r2 -= mu2 * de[1]
        det = M11 * M22 - M12 * M21
        return [dq1, dq2, (M22 * r1 - M12 * r2) / det, (M11 * r2 - M21 * r1) / det]

    return f


def dynamics_function(plant, fast: bool = True):
    """The plant's f(t, x, u): the fused 2-DOF code when it applies, else ``plant.dynamics``."""
    from blfanbg_ros.core.models import TwoLinkArm
    if fast and isinstance(plant.drive.arm, TwoLinkArm):
        return two_link_dynamics(plant)
    return plant.dynamics
