"""The plants the compiled loops step inline, by ``Team.model``: no plant object, no Python
between periods (:attr:`Plant.compiled <swarmftc.plants.base.Plant.compiled>` marks their
classes, :attr:`inline_model` their code here)."""

from __future__ import annotations

from numba import njit

from .single_integrator import integrate
from .unicycle import unicycle_period

SINGLE_INTEGRATOR = 0
UNICYCLE = 1


@njit(cache=True, inline="always")
def plant_period(plant, u, inputs, j, team):  # pragma: no cover - compiled
    """One period of one trial's inline plant (records :class:`PlantState`,
    :class:`Inputs` and :class:`Team` of :mod:`swarmftc.core.records`): commands u (m, n)
    m/s with the fault effects of the chunk's step ``j``."""
    if team.model == UNICYCLE:
        unicycle_period(plant.x, plant.heading, u, inputs.gain[j], inputs.bias[j],
                        inputs.wheel_gain[j], inputs.wheel_bias[j], team.geometry, team.dt,
                        plant.clipped)
    else:
        integrate(plant.x, u, inputs.gain[j], inputs.bias[j], team.dt)
