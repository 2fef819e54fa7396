"""The libm floor of a closed loop: its transcendental calls alone, with the run's own arguments, compiled.

A closed-loop step calls libm for the paper's equations: eq. 51's cos and sin (or a chain's joint
rotations) at each RK4 stage and in the nominal model, eq. 2's tanh, eqs 18-20's atan and exp, eq. 15's
exp, the bounds' sinusoids.  No arithmetic of ours around them can make the step faster than those calls,
so their cost is the loop's measured floor, a ceiling in the sense of ``blfanbg bench``: the loop beside
it shows how much of the step is the generic array code (the rest) and how much the equations' math, on
whatever machine the bench runs.

Counted, not assumed: a child process runs the same kernel source as plain Python (``NUMBA_DISABLE_JIT=1``)
for a few hundred steps of the scenario, with ``math.sin`` ... ``math.log`` wrapped to record every
argument (:func:`count_calls`).  The parent times a compiled loop that calls each function once on each
recorded argument (:func:`floor_us`).  The floor is optimistic by construction: the calls are independent
there, while in the step each waits for the arithmetic before it, and LLVM fuses some sin/cos pairs of
one angle into one ``sincos`` in the step (the references' and bounds' sinusoids) that the floor calls
apart.  ``sqrt``, ``floor`` and ``ceil`` are instructions, not calls, and are not counted.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from typing import Dict, Sequence, Tuple

import numpy as np

LIBM = ("sin", "cos", "tanh", "atan", "exp", "log")  # every libm function the kernel calls (test_libm_floor)
# libm functions the kernel does not call today: a call to one would leave the floor short, so it is refused
UNCOUNTED = ("tan", "asin", "acos", "atan2", "sinh", "cosh", "asinh", "acosh", "atanh", "expm1", "log1p", "log2",
             "log10", "pow", "hypot", "erf", "erfc", "gamma", "lgamma")


class UncountedCall(RuntimeError):
    """The kernel called a libm function the floor does not time."""


def scenario_of(spec: Sequence[str]):
    """The scenario a spec names: ``("config", path)`` or ``("planar_chain", n, base_config)`` (as the bench
    builds its arms), so that a child process builds the same one."""
    from blfanbg_ros.core.simulation import load_scenario, planar_chain_scenario
    if spec[0] == "config" and len(spec) == 2:
        return load_scenario(spec[1])
    if spec[0] == "planar_chain" and len(spec) == 3:
        return planar_chain_scenario(int(spec[1]), spec[2])
    raise ValueError(f"scenario spec {list(spec)!r}: must be ('config', path) or ('planar_chain', n, base_config)")


def count_calls(spec: Sequence[str], controller: str, steps: int) -> Tuple[Dict[str, np.ndarray], int]:
    """Every libm argument of ``steps`` closed-loop steps of the scenario ``spec`` names (:func:`scenario_of`)
    under ``controller``, by function.

    Must run with the compiler off (``NUMBA_DISABLE_JIT=1`` before numba is imported), so that the kernel's
    ``math.<name>`` calls are Python calls this can see.
    """
    from blfanbg_ros.core.jit import JIT_DISABLED
    if not JIT_DISABLED:
        raise RuntimeError("count_calls needs NUMBA_DISABLE_JIT=1: compiled code calls libm directly")
    from blfanbg_ros.core.simulation import ClosedLoop
    loop = ClosedLoop(scenario_of(spec), controller)
    seen: Dict[str, list] = {name: [] for name in LIBM}
    originals = {name: getattr(math, name) for name in LIBM + UNCOUNTED if hasattr(math, name)}

    def recording(name, fn):
        args = seen[name]

        def wrapper(x):
            args.append(x)
            return fn(x)
        return wrapper

    def refusing(name):
        def wrapper(*args):
            raise UncountedCall(f"math.{name}: the kernel calls it and the libm floor does not time it "
                                f"(add it to bench.libm_floor.LIBM)")
        return wrapper

    try:
        for name in LIBM:
            setattr(math, name, recording(name, originals[name]))
        for name in UNCOUNTED:
            if name in originals:
                setattr(math, name, refusing(name))
        loop.run(steps)
    finally:
        for name, fn in originals.items():
            setattr(math, name, fn)
    return {name: np.asarray(seen[name], dtype=np.float64) for name in LIBM}, steps


def _floor_kernel():
    from blfanbg_ros.core.jit import njit

    @njit(cache=False)
    def calls(sin_a, cos_a, tanh_a, atan_a, exp_a, log_a):
        acc = 0.0  # every result is summed, so that no call is dropped as dead code
        for x in sin_a:
            acc += math.sin(x)
        for x in cos_a:
            acc += math.cos(x)
        for x in tanh_a:
            acc += math.tanh(x)
        for x in atan_a:
            acc += math.atan(x)
        for x in exp_a:
            acc += math.exp(x)
        for x in log_a:
            acc += math.log(x)
        return acc
    return calls


def floor_us(args: Dict[str, np.ndarray], steps: int, rounds: int = 7, repeat: int = 20) -> Tuple[float, float]:
    """(best, median) microseconds per step of the recorded calls, compiled, over ``rounds`` rounds of
    ``repeat`` passes."""
    calls = _floor_kernel()
    arrays = tuple(np.ascontiguousarray(args[name]) for name in LIBM)
    calls(*arrays)  # compile
    samples = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(repeat):
            calls(*arrays)
        samples.append((time.perf_counter() - t0) / (repeat * steps) * 1e6)
    samples.sort()
    return samples[0], samples[len(samples) // 2]


def counted_in_child(spec: Sequence[str], controller: str, steps: int,
                     timeout: float = 600.0) -> Tuple[Dict[str, np.ndarray], int]:
    """:func:`count_calls` in a fresh process with the compiler off (this one has it on)."""
    with tempfile.TemporaryDirectory(prefix="blfanbg_libm_") as tmp:
        out = os.path.join(tmp, "calls.npz")
        env = dict(os.environ, NUMBA_DISABLE_JIT="1")
        p = subprocess.run([sys.executable, "-m", "blfanbg_ros.bench.libm_floor", controller, str(steps), out, *spec],
                           env=env, capture_output=True, text=True, timeout=timeout)
        if p.returncode != 0:
            raise RuntimeError(f"libm count of {' '.join(spec)} failed: {p.stderr.strip()[-500:]}")
        with np.load(out) as data:
            return {name: data[name] for name in LIBM}, int(data["steps"])


def per_step(args: Dict[str, np.ndarray], steps: int) -> Dict[str, float]:
    """Calls per step of each function (what the JSON row carries)."""
    return {name: round(len(a) / steps, 3) for name, a in args.items()}


def main(argv=None) -> int:
    controller, steps, out, *spec = (argv if argv is not None else sys.argv[1:])
    args, n = count_calls(spec, controller, int(steps))
    np.savez(out, steps=n, **args)
    print(json.dumps(per_step(args, n)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
