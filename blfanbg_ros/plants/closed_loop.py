"""The offline closed loop, one period at a time, with any plant runner (builtin or MuJoCo).

The builtin plant's :func:`core.simulation.simulate` runs plant and controller in
one compiled loop; a plant that is not compiled (MuJoCo) cannot go in it.
:func:`simulate_stepwise` runs the same sequence as :class:`core.simulation.ClosedLoop`,
control at t_k on the state measured at t_k (through the sensor stage), then the plant over [t_k, t_k+1] under
the held torque, through the runners' Python interface (the sim node's calls), and
records the series of :data:`core.simulation.SERIES` into a :class:`SimResult`.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from blfanbg_ros.core import controllers as C
from blfanbg_ros.core import plant as P
from blfanbg_ros.core.sensor import SensorStage, sensor_from_params
from blfanbg_ros.core.schema import ParameterError
from blfanbg_ros.core.simulation import (SERIES, ControllerRunner, Scenario, SimResult, _DIAG_SERIES,
                                         _SAMPLE_SERIES, result_of_record)
from blfanbg_ros.plants import plant_runner

_ROW = {name: i for i, name in enumerate(SERIES)}


def simulate_stepwise(scenario: Scenario, controller_name: Optional[str] = None, duration: float = 1.0,
                      runner=None) -> SimResult:
    """Run ``round(duration / dt)`` periods with ``runner`` (default: the one ``plant.backend`` names)."""
    if not math.isfinite(duration) or duration < scenario.dt:
        raise ParameterError(f"duration: {duration} s, rule: finite and >= dt = {scenario.dt} s")
    steps = int(round(duration / scenario.dt))
    plant = runner if runner is not None else plant_runner(scenario.sim, scenario.plant)
    ctrl = ControllerRunner(scenario.controller, controller_name)
    n = plant.n
    record = np.empty((len(SERIES), steps, n))
    diag = ctrl.controller._diag  # the rows control_step writes, as the compiled loop reads them
    sensor = SensorStage(sensor_from_params(scenario.sim), n, scenario.dt)
    for j in range(steps):
        x = plant.state
        t = plant.t
        _, _, out = ctrl.compute(t, *sensor.measure(plant.k, x))
        tau = diag[C.TAU].copy()
        tau_s, f_ext = plant.advance(out.tau_sat)
        tau_s = np.asarray(tau_s)
        record[_ROW["q"], j] = x[:n]
        record[_ROW["dq"], j] = x[n:]
        for s, r in _SAMPLE_SERIES:
            record[s, j] = ctrl.sample[r]
        for s, r in _DIAG_SERIES:
            record[s, j] = diag[r]
        record[_ROW["tau_sat"], j] = tau_s
        record[_ROW["f_true"], j] = P.lumped_disturbance(np.asarray(f_ext), tau, tau_s)
    return result_of_record(scenario, ctrl.controller.name, record, {"plant.backend": type(plant).__name__})
