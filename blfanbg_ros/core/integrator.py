"""Fixed-step integration with zero-order-hold input (no ROS, no numpy).

RK4 is used because the plant is smooth (Coulomb sgn is tanh-smoothed), the
step is fixed by the paper's 1e-4 s sampling, and the torque is held constant
over the step, as a digital controller's DAC would hold it.  Error per step is
O(dt^5); the energy test in test_physics.py checks it.
"""

from __future__ import annotations

from typing import Callable, List, Sequence, Tuple

Dynamics = Callable[[float, Sequence[float], Sequence[float]], List[float]]


def rk4_step(f: Dynamics, t: float, x: Sequence[float], u: Sequence[float], dt: float) -> Tuple[List[float], List[float]]:
    """One classical Runge-Kutta step of dx/dt = f(t, x, u), u held over [t, t + dt].

    Returns ``(x_next, k1)``; ``k1 = f(t, x, u)`` is the derivative at the start
    of the step, which callers reuse (e.g. for the true ddq in eq. 11).
    """
    h2 = 0.5 * dt
    k1 = f(t, x, u)
    k2 = f(t + h2, [a + h2 * b for a, b in zip(x, k1)], u)
    k3 = f(t + h2, [a + h2 * b for a, b in zip(x, k2)], u)
    k4 = f(t + dt, [a + dt * b for a, b in zip(x, k3)], u)
    s = dt / 6.0
    return [a + s * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)], k1
