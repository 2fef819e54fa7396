"""bench.libm_floor: the libm calls a closed-loop step makes, counted with the compiler off, against hand counts.

No test times anything: the floor's figure is the bench's to print."""

import os
import subprocess
import sys

import pytest

from blfanbg_ros.bench import libm_floor as L
from blfanbg_ros.core.jit import JIT_DISABLED

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
STEP = ("config", os.path.join(ROOT, "config", "step.yaml"))

# One step of config/step.yaml (the paper arm, eq. 51), counted by hand.  Eq. 51 is evaluated five times a step:
# at RK4's four stages and once in the controller's nominal model (eq. 34's M_bar v + C_bar dq + G_bar); each
# evaluation takes cos q2 (M), sin q2 (C), cos q1 and cos(q1 + q2) (G).  Eq. 2's tanh is per joint at each of
# those five.  The reference is a constant step (zero amplitude: no call) and each of the 2 x 2 bounds is one
# sinusoid, sin and cos of one angle.
EVALS, JOINTS, BOUNDS = 5, 2, 4
DYNAMICS = {"sin": EVALS * 1 + BOUNDS, "cos": EVALS * 3 + BOUNDS, "tanh": EVALS * JOINTS}
HAND_COUNTS = {
    # eqs 18-19: an atan per gain, error and rate, per surface and joint; eq. 20's exp per surface and joint,
    # and eq. 15's exp per neuron (Table 3's 5)
    "blf_anbg": dict(DYNAMICS, atan=2 * 2 * JOINTS, exp=2 * JOINTS + 5, log=0),
    "blf_gss": dict(DYNAMICS, atan=2 * 2 * JOINTS, exp=2 * JOINTS, log=0),          # no network
    "backstepping": dict(DYNAMICS, atan=0, exp=0, log=0),                           # fixed gains, no network
    "pd_gravity": dict(DYNAMICS, atan=0, exp=0, log=0),  # G_bar only, but drive_terms_into makes M, C and tau_f too
}


@pytest.mark.parametrize("controller", sorted(HAND_COUNTS))
def test_a_paper_step_makes_the_libm_calls_counted_by_hand(controller):
    args, steps = L.counted_in_child(STEP, controller, 20)
    assert steps == 20
    assert L.per_step(args, steps) == HAND_COUNTS[controller]
    assert all(len(a) % steps == 0 for a in args.values())  # the same calls every step, the first included


def test_the_chain_arm_counts_one_rotation_per_joint_and_evaluation():
    """A 6-joint planar chain on step.yaml's bounds: each joint's rotation is one sin and one cos per dynamics
    evaluation (rigid_body's joint transform), the bounds add a sinusoid per joint and side."""
    args, steps = L.counted_in_child(("planar_chain", "6", STEP[1]), "blf_anbg", 5)
    calls = L.per_step(args, steps)
    assert calls["sin"] == calls["cos"] == EVALS * 6 + 2 * 6
    assert calls["tanh"] == EVALS * 6 and calls["atan"] == 2 * 2 * 6 and calls["exp"] == 2 * 6 + 5


def test_a_libm_function_the_floor_does_not_time_is_refused():
    """A kernel that called math.tan would leave the floor short: the count stops with a line naming it."""
    code = ("import math\n"
            "from blfanbg_ros.bench import libm_floor as L\n"
            "from blfanbg_ros.core import simulation\n"
            "simulation.ClosedLoop.run = lambda self, steps: math.tan(0.5)\n"
            "tan, cos = math.tan, math.cos\n"
            "try:\n"
            f"    L.count_calls({list(STEP)!r}, 'blf_anbg', 1)\n"
            "except L.UncountedCall as exc:\n"
            "    print(exc)\n"
            "print(math.tan is tan and math.cos is cos)\n")  # the wrappers are undone
    p = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, NUMBA_DISABLE_JIT="1"),
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.splitlines() == ["math.tan: the kernel calls it and the libm floor does not time it "
                                     "(add it to bench.libm_floor.LIBM)", "True"]


@pytest.mark.skipif(JIT_DISABLED, reason="the refusal is of a compiled process")
def test_counting_needs_the_compiler_off():
    with pytest.raises(RuntimeError, match="NUMBA_DISABLE_JIT=1"):
        L.count_calls(STEP, "blf_anbg", 1)


def test_the_floor_times_every_recorded_call():
    args, steps = L.counted_in_child(STEP, "blf_anbg", 10)
    best, median = L.floor_us(args, steps, rounds=3, repeat=2)
    assert 0 < best <= median


def test_a_bad_spec_is_refused_in_one_line():
    with pytest.raises(ValueError, match=r"scenario spec \['nope'\]: must be"):
        L.scenario_of(["nope"])
