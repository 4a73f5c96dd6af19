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
from .unicycle import Unicycle, clipping_free_speed

PlantFactory = Callable[..., Plant]

def _mujoco(design, x0, seeds=None) -> Plant:
    """:class:`~swarmftc.plants.physics.MujocoUnicycle` (imported when first used)."""
    from .physics import MujocoUnicycle

    return MujocoUnicycle(design, x0, seeds)


PLANTS: dict[str, PlantFactory] = {"single_integrator": SingleIntegrator,
                                   "unicycle": Unicycle, "mujoco": _mujoco}
DEFAULT = "single_integrator"


def plant_factory(plant: str | PlantFactory | None = None, design=None) -> PlantFactory:
    """The factory of ``plant``: a name in :data:`PLANTS`, a :class:`Plant` subclass (or
    any ``(design, x0, seeds) -> Plant``), or None for the scenario's ``[robot] model``
    (that of ``design``; the single integrator without one)."""
    if plant is None:
        if design is None:
            return PLANTS[DEFAULT]
        robot = design.scenario.robot
        return PLANTS["mujoco" if robot.plant == "mujoco" else robot.model]
    if isinstance(plant, str):
        if plant not in PLANTS:
            from ..errors import ScenarioError

            raise ScenarioError("<call>", "plant", plant, f"one of {sorted(PLANTS)}")
        return PLANTS[plant]
    return plant


def inline_model(plant: str | PlantFactory | None, design=None) -> int:
    """The ``Team.model`` code of a plant the loops step inline
    (:mod:`swarmftc.plants.inline`); -1 for one they do not."""
    factory = plant_factory(plant, design)
    return int(getattr(factory, "inline_model", -1)) if getattr(factory, "compiled", False) \
        else -1


def is_compiled(plant: str | PlantFactory | None, design=None) -> bool:
    """True if the loops step this plant inline (no plant object, no Python per step)."""
    return inline_model(plant, design) >= 0


def make_plant(design, x0: np.ndarray, plant: str | PlantFactory | None = None,
               seeds=None) -> Plant:
    """A plant for start positions x0 (B, m, n) (or (m, n): one trial, B = 1) and the
    trials' seeds (B,) (default: the scenario's)."""
    x0 = np.asarray(x0, dtype=float)
    return plant_factory(plant, design)(design, x0[None] if x0.ndim == 2 else x0, seeds)


__all__ = ["PLANTS", "Plant", "PlantFactory", "SingleIntegrator", "Unicycle",
           "clipping_free_speed", "inline_model", "integrate", "is_compiled", "make_plant",
           "plant_factory"]
