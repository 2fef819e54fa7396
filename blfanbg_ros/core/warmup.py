"""Compile (or load from the cache) every kernel entry point once, before any step is timed or awaited.

The nodes call :func:`warm_up` before their start handshake, so no control
period pays for compilation; ``python -m blfanbg_ros.core.warmup`` fills the
cache ahead of a test run (a cold compile takes tens of seconds, a cached load
well under one).
"""

from __future__ import annotations

import sys
import time
from typing import Optional

from blfanbg_ros.core.schema import validate_params


def warm_up(parts: str = "all", config: Optional[str] = None) -> float:
    """Run compiled entry points once on the default 2-DOF scenario; return the seconds it took.

    ``parts``: ``controller`` (what the controller node calls), ``plant`` (the
    sim node), or ``all`` (also the offline loop and the Python-facing step).
    ``config``: with ``all``, a params file whose arm to warm up instead (a serial chain's kernels are other
    specialisations than the 2-DOF closed form's).
    """
    import numpy as np
    from blfanbg_ros.core.sensor import CHANNELS, measure, new_memory, sensor_from_params
    from blfanbg_ros.core.simulation import (ClosedLoop, ControllerRunner, PlantRunner, load_scenario,
                                             scenario_from_params)
    t0 = time.perf_counter()
    sim, ctl = validate_params("sim", {}), validate_params("controller", {})
    if parts == "plant":
        PlantRunner(sim).advance([0.0, 0.0])                       # plant.plant_period
        sensor = sensor_from_params(sim)
        measure(sensor, sim["dt"], np.zeros(4), np.zeros((CHANNELS, 2)), new_memory(2))  # sensor.measure
        return time.perf_counter() - t0
    if parts == "controller":
        ControllerRunner(ctl).compute(0.0, [0.0, 0.0], [0.0, 0.0])  # controllers.controller_compute
        return time.perf_counter() - t0
    sc = load_scenario(config) if config else scenario_from_params("warmup", sim, ctl)
    zeros = [0.0] * len(sc.joints)
    loop = ClosedLoop(sc)
    loop.step()      # controllers.controller_compute and plant.plant_period, as the nodes call them
    loop.run(1)      # simulation.closed_loop, as simulate runs it
    loop.controller.step(0.0, zeros, zeros, sc.reference.sample(0.0), sc.bounds.sample(0.0))
    return time.perf_counter() - t0


def main(argv=None) -> int:
    """``python -m blfanbg_ros.core.warmup [--parts controller|plant|all] [PARAMS_FILE]``: fill the cache (every
    entry point by default, on the default arm or that file's).  Separate processes may warm separate parts at
    once: numba writes each cache entry by an atomic rename."""
    import argparse
    p = argparse.ArgumentParser(prog="python -m blfanbg_ros.core.warmup", description=main.__doc__.split("\n")[0])
    p.add_argument("--parts", choices=("controller", "plant", "all"), default="all")
    p.add_argument("params_file", nargs="?", help="a params file whose arm to warm up (with --parts all)")
    args = p.parse_args(argv)
    if args.params_file and args.parts != "all":
        p.error("PARAMS_FILE: goes with --parts all")
    seconds = warm_up(args.parts, args.params_file)
    print(f"blfanbg_ros kernel ({args.parts}) ready in {seconds:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
