"""One entry point for every backend: ``simulate(scenario) -> Result``."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

from .design import TeamDesign
from .errors import ScenarioError
from .scenario import Scenario
from .sim.result import Result

BACKENDS = ("vectorized", "nodes")


def simulate(scenario: Scenario | str | Path | Mapping, backend: str = "vectorized",
             progress: Callable[[int, int], None] | None = None, plant=None) -> Result:
    """Run a scenario (object, TOML path or mapping of sections) and return its :class:`Result`.

    backend: ``"vectorized"`` (the team in one compiled loop) or ``"nodes"`` (one
    :class:`~swarmftc.robot.RobotNode` per robot exchanging messages; slow, a reference).
    progress: called as ``progress(steps_done, steps_total)``. plant: the robot model, a
    name in :data:`swarmftc.plants.PLANTS` or a :class:`~swarmftc.plants.Plant` subclass
    (default: the single integrator, compiled into the loop).
    """
    design = TeamDesign(scenario)
    design.max_detection_delay  # noqa: B018 - raise design errors before running
    if backend == "vectorized":
        from .sim.engine import simulate_team

        return simulate_team(design, progress, plant=plant)
    if backend == "nodes":
        from .sim.nodes import simulate_nodes

        return simulate_nodes(design, progress, plant=plant)
    raise ScenarioError("<call>", "backend", backend, f"one of {list(BACKENDS)}")
