"""Compile (or load from the cache) every kernel entry point once, before any step is timed or awaited.

The nodes call :func:`warm_up` before their start handshake, so no control
period pays for compilation; ``python -m blfanbg_ros.core.warmup`` fills the
cache ahead of a test run (a cold compile takes tens of seconds, a cached load
well under one).
"""

from __future__ import annotations

import sys
import time

from blfanbg_ros.core.schema import validate_params


def warm_up(parts: str = "all") -> float:
    """Run compiled entry points once on the default 2-DOF scenario; return the seconds it took.

    ``parts``: ``controller`` (what the controller node calls), ``plant`` (the
    sim node), or ``all`` (also the offline loop and the Python-facing step).
    """
    import numpy as np
    from blfanbg_ros.core.sensor import CHANNELS, measure, new_memory, sensor_from_params
    from blfanbg_ros.core.simulation import ClosedLoop, ControllerRunner, PlantRunner, scenario_from_params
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
    sc = scenario_from_params("warmup", sim, ctl)
    loop = ClosedLoop(sc)
    loop.step()      # controllers.controller_compute and plant.plant_period, as the nodes call them
    loop.run(1)      # simulation.closed_loop, as simulate runs it
    loop.controller.step(0.0, [0.0, 0.0], [0.0, 0.0], sc.reference.sample(0.0), sc.bounds.sample(0.0))
    return time.perf_counter() - t0


if __name__ == "__main__":
    seconds = warm_up()
    print(f"blfanbg_ros kernel ready in {seconds:.1f} s", file=sys.stderr)
