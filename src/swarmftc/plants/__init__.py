"""Robot models behind one interface (:class:`Plant`), chosen by name.

The simulators (``swarmftc run``, :func:`~swarmftc.simulate_batch`, the nodes backend) and
the plant process (``swarmftc plant``) build their plant with :func:`make_plant`; a model
registered in :data:`PLANTS`, or a :class:`Plant` subclass passed as ``plant=``, plugs into
all of them without touching the loops.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .base import Plant
from .single_integrator import SingleIntegrator, integrate

PlantFactory = Callable[..., Plant]

PLANTS: dict[str, PlantFactory] = {"single_integrator": SingleIntegrator}
DEFAULT = "single_integrator"


def plant_factory(plant: str | PlantFactory | None = None) -> PlantFactory:
    """The factory of ``plant``: a name in :data:`PLANTS`, a :class:`Plant` subclass (or
    any ``(design, x0) -> Plant``), or None for the default (the single integrator)."""
    if plant is None:
        return PLANTS[DEFAULT]
    if isinstance(plant, str):
        if plant not in PLANTS:
            from ..errors import ScenarioError

            raise ScenarioError("<call>", "plant", plant, f"one of {sorted(PLANTS)}")
        return PLANTS[plant]
    return plant


def is_compiled(plant: str | PlantFactory | None) -> bool:
    """True if the loops integrate this plant inline (no plant object, no Python per step)."""
    return bool(getattr(plant_factory(plant), "compiled", False))


def make_plant(design, x0: np.ndarray, plant: str | PlantFactory | None = None) -> Plant:
    """A plant for start positions x0 (B, m, n) (or (m, n): one trial, B = 1)."""
    x0 = np.asarray(x0, dtype=float)
    return plant_factory(plant)(design, x0[None] if x0.ndim == 2 else x0)


__all__ = ["PLANTS", "Plant", "PlantFactory", "SingleIntegrator", "integrate",
           "is_compiled", "make_plant", "plant_factory"]
