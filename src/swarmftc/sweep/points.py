"""Expanding a sweep: grid points (validated scenarios) and per-trial draws."""

from __future__ import annotations

import copy
import itertools
import re
from typing import Any

import numpy as np

from ..errors import ScenarioError
from ..scenario import Scenario, scenario_from_dict
from ..sim.batch import Trial
from .spec import FAULT_KEY, Choice, SweepSpec

_PART = re.compile(r"(\w+)|\[(\d+)\]")


def set_key(data: dict, key: str, value: Any) -> None:
    """Set a dotted key (``gains.observer``, ``faults[0].value``) in a scenario dict."""
    if key == "team.size":
        n = int(value)
        data["team"]["ids"] = list(range(1, n + 1))
        return
    parts = [int(i) if i else name for name, i in _PART.findall(key)]
    node = data
    for part in parts[:-1]:
        node = node[part]
    node[parts[-1]] = value


def grid(spec: SweepSpec) -> list[dict[str, Any]]:
    """Every combination of the axes' values, as {key: value} per point."""
    if not spec.axes:
        return [{}]
    keys = [a.key for a in spec.axes]
    return [dict(zip(keys, combo)) for combo in itertools.product(*(a.values for a in spec.axes))]


def point_scenario(base: Scenario, overrides: dict[str, Any], where: str) -> Scenario:
    data = base.model_dump()
    try:
        for key, value in overrides.items():
            set_key(data, key, value)
    except (KeyError, IndexError, TypeError) as exc:
        key = next(iter(overrides), "?")
        raise ScenarioError(where, f"axes.{key}", overrides, "a key the base scenario has",
                            f"no such key ({exc})") from None
    return scenario_from_dict(data, source=f"{where} (point {overrides})")


def trial_seed(spec: SweepSpec, point: int, trial: int) -> int:
    """Seed of a trial: a function of (sweep seed, point, trial) only."""
    return int(np.random.SeedSequence([spec.seed, point, trial]).generate_state(1)[0])


def trials(spec: SweepSpec, scenario: Scenario, point: int, first: int, count: int
           ) -> list[Trial]:
    """Trials ``first .. first+count-1`` of a point, with their per-trial draws."""
    out = []
    for t in range(first, first + count):
        seed = trial_seed(spec, point, t)
        if not spec.random:
            out.append(Trial(seed=seed))
            continue
        rng = np.random.default_rng([seed, 1])
        faults = copy.deepcopy(scenario.model_dump()["faults"])
        for key, draw in sorted(spec.random.items()):
            idx, field = FAULT_KEY.match(key).groups()
            if isinstance(draw, Choice):
                value = draw.choice[int(rng.integers(len(draw.choice)))]
            else:
                value = float(rng.uniform(*draw.uniform))
            faults[int(idx)][field] = value
        out.append(Trial(seed=seed, faults=tuple(faults)))
    return out
