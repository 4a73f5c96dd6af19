"""Sweep files (TOML) -> validated :class:`SweepSpec`.

    base = "paper.toml"        # scenario, relative to the sweep file
    trials = 100               # per point
    seed = 0                   # trial seeds derive from (seed, point, trial)
    chunk = 50                 # trials per work unit (one batch in one process)
    record_every = 100         # samples of the trajectories kept per trial (steps)

    [[axes]]                   # grid: every combination of the axes' values
    key = "faults[0].value"    # a dotted scenario key ("team.size" sets ids 1..N)
    values = [[0.05, 0.05], [0.2, 0.2]]

    [random]                   # per-trial draws, for fault keys only
    "faults[0].robot" = { choice = [1, 2, 3, 4, 5] }
    "faults[0].start" = { uniform = [40.0, 80.0] }
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Any, Union

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ..errors import ScenarioError, did_you_mean
from ..scenario import plain_values
from ..tomlfile import read_toml

FAULT_KEY = re.compile(r"^faults\[(\d+)\]\.(\w+)$")


class _Model(BaseModel):
    # strict, as scenarios are: ``trials = "100"`` is refused, not converted
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class Axis(_Model):
    key: str = Field(min_length=1)
    values: list[Any] = Field(min_length=1)


class Choice(_Model):
    choice: list[Any] = Field(min_length=1)


class Uniform(_Model):
    uniform: Annotated[list[Annotated[float, Field(allow_inf_nan=False)]],
                       Field(min_length=2, max_length=2)]

    @field_validator("uniform")
    @classmethod
    def _ordered(cls, bounds: list[float]) -> list[float]:
        if bounds[0] > bounds[1]:
            raise ValueError("uniform = [low, high] needs low <= high")
        return bounds


Draw = Union[Choice, Uniform]


class SweepSpec(_Model):
    base: str
    trials: Annotated[int, Field(ge=1)]
    seed: Annotated[int, Field(ge=0)] = 0
    chunk: Annotated[int, Field(ge=1)] = 50
    record_every: Annotated[int, Field(ge=1)] = 100
    axes: list[Axis] = []
    random: dict[str, Draw] = {}
    source: str = Field(default="<dict>", exclude=True)

    @property
    def base_path(self) -> Path:
        base = Path(self.base)
        return base if base.is_absolute() else Path(self.source).parent / base


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (same error style as scenarios)."""
    source = str(path)
    data = read_toml(path, "sweep TOML file")
    return sweep_from_dict(data, source)


def _known_keys(parent: list) -> list[str]:
    """The keys a sweep file's table at ``parent`` (a validation location) may have."""
    if not parent:
        return [name for name in SweepSpec.model_fields if name != "source"]
    if parent[0] == "axes":
        return list(Axis.model_fields)
    return [*Choice.model_fields, *Uniform.model_fields]   # a [random] draw


AXES_FORM = ("[[axes]] tables, each with key = \"a dotted scenario key\" and values = "
             "[...], e.g. [[axes]] key = \"noise.std\" values = [0.01, 0.03]")


def _draw_at(data: dict, loc) -> Any:
    """The [random] draw an error location ``('random', key, ...)`` points into, as
    written; None for any other location."""
    table = data.get("random")
    if len(loc) < 2 or loc[0] != "random" or not isinstance(table, dict):
        return None
    return table.get(loc[1])


def _draw_branch(errors: list[dict], data: dict) -> list[dict]:
    """A [random] draw's errors from the form it is written in (``choice`` or
    ``uniform``), not from the other form's failed match; other errors unchanged."""
    kept = []
    for e in errors:
        branch = next((p for p in e["loc"] if p in ("Choice", "Uniform")), None)
        draw = _draw_at(data, e["loc"])
        written = {"choice", "uniform"} & set(draw) if isinstance(draw, dict) else set()
        if branch is None or len(written) != 1 or branch.lower() in written:
            kept.append(e)
    return kept or errors


def sweep_from_dict(data: dict, source: str = "<dict>") -> SweepSpec:
    try:
        spec = SweepSpec.model_validate({**plain_values(data), "source": source})
    except ValidationError as exc:
        errors = _draw_branch(exc.errors(include_url=False), data)
        # an unknown key (a typo) first
        err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
        loc = [p for p in err["loc"] if p not in ("Choice", "Uniform")]
        key = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc).lstrip(".")
        draw = _draw_at(data, loc)
        if isinstance(draw, dict) and {"choice", "uniform"} <= set(draw):
            raise ScenarioError(source, f"random.{loc[1]}", draw, "one form: { choice = "
                                "[...] } or { uniform = [low, high] }", "both forms given"
                                ) from None
        if loc == ["axes"] and err["type"] == "list_type":
            raise ScenarioError(source, key, err.get("input"), AXES_FORM) from None
        if err["type"] == "missing":
            raise ScenarioError(source, key, "<missing>", "this key is required",
                                "missing") from None
        if err["type"] == "extra_forbidden":
            known = _known_keys(loc[:-1])
            raise ScenarioError(source, key, err.get("input"),
                                f"a known key ({', '.join(known)})"
                                f"{did_you_mean(loc[-1], known)}", "unknown key") from None
        raise ScenarioError(source, key, err.get("input"), err["msg"]) from None
    for key in spec.random:
        if not FAULT_KEY.match(key):
            raise ScenarioError(source, f"random.{key}", key, "a per-trial fault key "
                                "'faults[i].field' (vary anything else with [[axes]])")
    if not spec.base_path.exists():
        raise ScenarioError(source, "base", spec.base, "an existing scenario file (relative "
                            "to the sweep file)", "no such file")
    return spec
