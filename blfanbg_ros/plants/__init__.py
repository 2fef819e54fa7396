"""Plant backends other than the builtin one of :mod:`blfanbg_ros.core.plant`.

Nothing here is imported by the core.  :func:`plant_runner` picks the runner that
``plant.backend`` names; a backend's own dependency (``mujoco``) is imported only
when that backend is chosen, so the package runs without it.
"""

from __future__ import annotations

from typing import Dict


def plant_runner(sim_params: Dict, plant=None):
    """The runner ``plant.backend`` names: core PlantRunner (builtin) or MujocoPlantRunner (mujoco).

    Both have ``advance(tau_cmd) -> (tau_s, f_ext)``, ``state``, ``x``, ``t``, ``q``, ``dq``, ``k``,
    ``n`` and ``dt``.  A backend that cannot be had raises a one-line ParameterError naming the field.
    """
    backend = sim_params.get("plant.backend", "builtin")
    if backend == "mujoco":
        from blfanbg_ros.plants.mujoco_plant import MujocoPlantRunner
        return MujocoPlantRunner(sim_params, plant)
    from blfanbg_ros.core.simulation import PlantRunner
    return PlantRunner(sim_params, plant)

