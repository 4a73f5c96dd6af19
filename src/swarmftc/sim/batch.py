"""Batches of trials of one team: per-trial seeds (noise, start positions) and faults.

``simulate_batch(scenario, trials)`` runs every trial in one set of batch-first arrays
(:class:`~swarmftc.sim.engine.BatchRunner`); rosters change per trial, as data. The design
(graph, gains, thresholds, ``Delta_d_max``) is the base scenario's and is shared.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import TypeAdapter, ValidationError

from ..design import TeamDesign
from ..errors import ScenarioError
from ..scenario import FAULT_KINDS, Fault, Scenario
from .engine import BatchRunner
from .plant import PlantInputs
from .result import Result

_FAULTS = TypeAdapter(list[Fault])


@dataclass(frozen=True)
class Trial:
    """One trial: its seed and its faults (``None``: the scenario's)."""

    seed: int
    faults: tuple[Any, ...] | None = field(default=None)


def trial_faults(scenario: Scenario, faults, where: str) -> list:
    """Validated faults of a trial (same checks and errors as a scenario's [[faults]])."""
    from ..validation import check_fault_union, check_faults

    try:
        parsed = _FAULTS.validate_python([f.model_dump() if hasattr(f, "model_dump") else f
                                          for f in faults])
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        key = where + "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err["loc"]
                              if p not in FAULT_KINDS)
        raise ScenarioError(scenario.source, key, err.get("input"), err["msg"]) from None
    from ..topology import Topology

    copy = scenario.model_copy(update={"faults": parsed})
    topo = Topology(tuple(scenario.team.ids), scenario.edges)
    check_faults(copy, topo, scenario.team.dim)
    check_fault_union(copy, topo)
    return parsed


def _check_batch(trials, record_every) -> None:
    """:class:`ScenarioError` (source ``<call>``) for what :func:`simulate_batch` cannot
    run: no trials, an entry that is not a :class:`Trial`, a seed that is not an integer
    >= 0, a ``record_every`` that is not an integer >= 1."""
    def integer(x) -> bool:
        return isinstance(x, numbers.Integral) and not isinstance(x, bool)

    if isinstance(trials, (str, bytes)) or not isinstance(trials, Sequence) or not trials:
        raise ScenarioError("<call>", "trials", trials, "a non-empty sequence of Trial "
                            "(e.g. [Trial(seed=s) for s in range(100)])")
    for t, trial in enumerate(trials):
        if not isinstance(trial, Trial):
            raise ScenarioError("<call>", f"trials[{t}]", trial, "a Trial(seed, faults=None)")
        if not integer(trial.seed) or trial.seed < 0:
            raise ScenarioError("<call>", f"trials[{t}].seed", trial.seed,
                                "an integer >= 0 (numpy's SeedSequence entropy)")
    if record_every is not None and (not integer(record_every) or record_every < 1):
        raise ScenarioError("<call>", "record_every", record_every,
                            "an integer >= 1 (steps between samples), or None for "
                            "sim.record_every")


def simulate_batch(scenario: Scenario | str | Path | Mapping, trials: Sequence[Trial], *,
                   record_every: int | None = None, residuals: bool = True,
                   estimates: bool = False,
                   progress: Callable[[int, int], None] | None = None,
                   lanes: bool | None = None, plant=None) -> list[Result]:
    """Run ``trials`` of ``scenario`` (a Scenario, a TOML path or a mapping of sections)
    together; one :class:`Result` per trial, in order.

    record_every: sample spacing in steps (default ``sim.record_every``); residuals and
    estimates: whether to record residual norms/thresholds and every observer's estimates;
    lanes: trials as SIMD lanes (:mod:`swarmftc.sim.lanes`; default for 2+ trials of a
    small team on single integrators or unicycles, without ``[safety]``, any
    ``fdi.test``) or each trial in its own loop (the same numbers, slower); plant: the robot
    model (:func:`~swarmftc.plants.plant_factory`; one that is not compiled into the loop
    steps every trial from Python each period, in per-trial loops).
    """
    design = TeamDesign(scenario)
    design.max_detection_delay  # noqa: B018 - raise design errors before running
    scenario = design.scenario
    _check_batch(trials, record_every)
    inputs = []
    for t, trial in enumerate(trials):
        faults = None if trial.faults is None else trial_faults(scenario, trial.faults,
                                                                f"trials[{t}].faults")
        inputs.append(PlantInputs(design, seed=trial.seed, faults=faults))
    runner = BatchRunner(design, inputs, record_every=record_every, residuals=residuals,
                         estimates=estimates, lanes=lanes, plant=plant)
    runner.run(progress=progress)
    return [runner.result(b) for b in range(len(trials))]
