"""Scenario files: TOML -> validated, frozen :class:`Scenario`.

The schema (every key is documented in README.md) is the public contract. Unknown keys
are rejected, every value is checked, and each problem is raised as one
:class:`~swarmftc.errors.ScenarioError` naming the file, the key, the value and what
would be valid. Checks that need the graph or the scheme's maths (strong connectivity,
stability of ``dt``, bounds) run in :func:`validate_scenario` once the shape is right.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from .errors import ScenarioError, did_you_mean
from .faults import WHEEL_FAULT_KINDS
from .tomlfile import read_toml

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Vector = list[FiniteFloat]


class _Model(BaseModel):
    # strict: a number given as text ("120") or as a boolean is refused, not converted
    # (scenario_from_dict first turns numpy scalars and arrays, and tuples, into plain
    # Python values, which is all a scenario built in code needs)
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class Team(_Model):
    """``ids`` (formation order), or ``size`` for the IDs 1..size (read as ``ids``)."""

    ids: list[int] = Field(min_length=2)
    dim: Literal[2, 3]

    @model_validator(mode="before")
    @classmethod
    def _size_names_the_ids(cls, data: Any) -> Any:
        if isinstance(data, dict) and "size" in data:
            if "ids" in data:
                raise ValueError("give team.ids or team.size, not both")
            size = data["size"]
            if isinstance(size, bool) or not isinstance(size, int) or size < 2:
                raise ValueError(f"team.size must be an integer >= 2, not {size!r}")
            data = {k: v for k, v in data.items() if k != "size"}
            data["ids"] = list(range(1, size + 1))
        return data


class EdgesGraph(_Model):
    kind: Literal["edges"] = "edges"
    edges: list[Annotated[list[int], Field(min_length=2, max_length=2)]] = Field(min_length=1)


class RingGraph(_Model):
    kind: Literal["ring"]


class RingChordsGraph(_Model):
    kind: Literal["ring_chords"]
    chords: list[Annotated[int, Field(ge=1)]] = [2]


class CompleteGraph(_Model):
    kind: Literal["complete"]


class RandomGraph(_Model):
    kind: Literal["random"]
    mean_in_degree: Annotated[float, Field(ge=1, allow_inf_nan=False)]
    seed: Annotated[int, Field(ge=0)] = 0
    survivable: bool = False


class FileGraph(_Model):
    kind: Literal["file"]
    path: str = Field(min_length=1)


Graph = Annotated[
    Union[EdgesGraph, RingGraph, RingChordsGraph, CompleteGraph, RandomGraph, FileGraph],
    Field(discriminator="kind"),
]
GRAPH_KINDS = ("edges", "ring", "ring_chords", "complete", "random", "file")


class Gains(_Model):
    observer: Positive
    control: Positive


class Noise(_Model):
    std: NonNegative


class LineCentroid(_Model):
    kind: Literal["line"]
    start: Vector
    velocity: Vector


class CircleCentroid(_Model):
    kind: Literal["circle"]
    center: Vector
    radius: Positive
    period: Positive
    phase: FiniteFloat = 0.0


class WaypointCentroid(_Model):
    kind: Literal["waypoints"]
    times: list[FiniteFloat] = Field(min_length=2)
    points: list[Vector] = Field(min_length=2)


Centroid = Annotated[
    Union[LineCentroid, CircleCentroid, WaypointCentroid], Field(discriminator="kind")
]


class PolygonFormation(_Model):
    kind: Literal["polygon"]
    radius: Positive
    phase: FiniteFloat = 0.0


class OffsetsFormation(_Model):
    kind: Literal["offsets"]
    points: list[Vector] = Field(min_length=2)


Formation = Annotated[Union[PolygonFormation, OffsetsFormation], Field(discriminator="kind")]


class Mission(_Model):
    centroid: Centroid
    formation: Formation


class Initial(_Model):
    spread: NonNegative = 0.0


class _FaultBase(_Model):
    robot: int
    start: NonNegative
    end: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = None


class ConstantFault(_FaultBase):
    """Additive bias ``value`` (m/s) on the applied input (eq. 38)."""

    kind: Literal["constant"]
    value: Vector


class RampFault(_FaultBase):
    """Bias growing at ``rate`` (m/s^2) from the start."""

    kind: Literal["ramp"]
    rate: Vector


class IntermittentFault(_FaultBase):
    """Bias ``value`` (m/s) during the first ``duty`` fraction of every ``period`` (s)."""

    kind: Literal["intermittent"]
    value: Vector
    period: Positive
    duty: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)]


class StuckFault(_FaultBase):
    """The actuator holds ``value`` (m/s) whatever the command."""

    kind: Literal["stuck"]
    value: Vector


class LossOfEffectivenessFault(_FaultBase):
    """The robot applies ``(1 - loss) u``."""

    kind: Literal["loss_of_effectiveness"]
    loss: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)]


class RunawayFault(_FaultBase):
    """Bias ``value exp((t - start) / time_constant)`` (m/s), growing without bound."""

    kind: Literal["runaway"]
    value: Vector
    time_constant: Positive


class DeadFault(_FaultBase):
    """The robot stops moving (applies nothing)."""

    kind: Literal["dead"]


class WheelLossFault(_FaultBase):
    """A unicycle's ``wheel`` turns at ``(1 - loss)`` of its (clipped) command
    (``loss = 1``: a dead motor)."""

    kind: Literal["wheel_loss"]
    wheel: Literal["left", "right"]
    loss: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)]


class WheelStuckFault(_FaultBase):
    """A unicycle's ``wheel`` turns at ``value`` (rad/s) whatever it is told."""

    kind: Literal["wheel_stuck"]
    wheel: Literal["left", "right"]
    value: Annotated[float, Field(allow_inf_nan=False)]


Fault = Annotated[
    Union[ConstantFault, RampFault, IntermittentFault, StuckFault, LossOfEffectivenessFault,
          RunawayFault, DeadFault, WheelLossFault, WheelStuckFault],
    Field(discriminator="kind"),
]
FAULT_KINDS = ("constant", "ramp", "intermittent", "stuck", "loss_of_effectiveness", "runaway",
               "dead", *WHEEL_FAULT_KINDS)


class FDI(_Model):
    thresholds: Literal["statistical", "paper", "constant"] = "statistical"
    false_alarm_rate: Positive = 1e-3
    noise_bound: Positive = 0.0015
    initial_error_bound: Positive | Literal["auto"] = "auto"
    max_detection_delay: NonNegative | Literal["auto"] = "auto"
    design_fault: Positive | None = None
    constant: Positive | None = None
    # m/s per axis, the plant's velocity mismatch the statistical thresholds allow for, or
    # the path (relative to the scenario file) of a `swarmftc calibrate` output
    model_error: NonNegative | str = 0.0
    # the test on the residuals: eq. 25 with the thresholds, or a sequential test on each
    # residual's innovations (CUSUM for a fault of norm design_fault, or GLR)
    test: Literal["threshold", "cusum", "glr"] = "threshold"
    window: Positive = 20.0   # s, the longest a sequential test looks back for a change
    # steps per sample of a sequential test: it tests the sums of `block` residuals
    block: Annotated[int, Field(ge=1, le=64)] = 1

    @model_validator(mode="after")
    def _constant_needs_value(self) -> FDI:
        if self.thresholds == "constant" and self.constant is None:
            raise ValueError("thresholds = 'constant' needs fdi.constant (the threshold, m)")
        return self


class Recovery(_Model):
    strategy: Literal["exclude", "grace"] = "exclude"
    grace: NonNegative = 5.0


Probability = Annotated[float, Field(ge=0.0, lt=1.0, allow_inf_nan=False)]


class LossyLink(_Model):
    """One link with its own loss rate: ``link = [j, i]`` (an edge: i hears j)."""

    link: Annotated[list[int], Field(min_length=2, max_length=2)]
    loss: Probability


class Links(_Model):
    """Message loss on the communication links (every backend, and ``launch``)."""

    loss: Probability = 0.0            # fraction of estimate messages lost on every link
    lossy: list[LossyLink] = []        # links with their own rate (override ``loss``)


class Runtime(_Model):
    """Distributed runtime settings (``swarmftc launch``)."""

    silence_timeout: Positive = 1.0   # s of hearing nothing from an in-neighbour -> excluded


class Robot(_Model):
    """The robots' model, the same for every robot (``[robot]``).

    ``single_integrator``: ideal points, ``x' = u`` (the paper). ``unicycle``: differential
    drive robots; the scheme runs on the control point ``control_offset`` ahead of the wheel
    axle (MATH.md), each wheel's speed is clipped at ``max_wheel_speed`` on its own.
    """

    model: Literal["single_integrator", "unicycle"] = "single_integrator"
    plant: Literal["kinematic", "mujoco"] = "kinematic"   # mujoco: the physics engine
    control_offset: Positive = 0.05     # m, control point ahead of the axle
    wheel_radius: Positive = 0.016      # m
    wheel_base: Positive = 0.11         # m, between the wheels
    max_wheel_speed: Positive = 12.5    # rad/s, per wheel
    heading: Any = 0.0   # rad, every robot's start heading, or "random"
    limit_commands: bool = True   # limit ||u|| so that no heading clips a wheel (unicycle)

    @field_validator("heading", mode="before")
    @classmethod
    def _heading(cls, value: Any) -> float | str:
        if value == "random":
            return value
        if isinstance(value, (int, float)) and not isinstance(value, bool) \
                and math.isfinite(value):
            return float(value)
        raise ValueError("a start heading in rad (a finite number) or 'random'")


class Safety(_Model):
    """Collision avoidance between robots (``[safety]``): barrier certificates on every
    robot's command (:mod:`swarmftc.core.safety`), planar teams."""

    min_distance: Positive              # m, between any two robots' control points
    gamma: Positive = 1.0e4             # 1/(m^4 s), the barrier's gain (see core.safety)


RECORD_ALL_UP_TO = 50   # robots up to which "auto" records every residual and estimate


class Sim(_Model):
    duration: Positive
    dt: Positive
    seed: Annotated[int, Field(ge=0)] = 0
    record_every: Annotated[int, Field(ge=1)] = 1
    record_estimates: bool | Literal["auto"] = "auto"
    record_residuals: Literal["auto", "all", "faulty"] = "auto"

    def estimates_recorded(self, m: int) -> bool:
        """Whether every observer's estimates (m x m x n per sample) are recorded."""
        if self.record_estimates == "auto":
            return m <= RECORD_ALL_UP_TO
        return bool(self.record_estimates)

    def residual_columns(self, m: int, faulty: list[int]):
        """Roster positions (c,) whose residuals and thresholds (m x c per sample) are
        recorded: every robot's, or the faulty robots' (``faulty``)."""
        import numpy as np

        every = self.record_residuals == "all" or (self.record_residuals == "auto"
                                                   and m <= RECORD_ALL_UP_TO)
        return np.arange(m) if every else np.array(sorted(set(faulty)), dtype=np.int64)


class Scenario(_Model):
    """A whole scenario: team, graph, gains, noise, mission, faults, FDI and run settings."""

    name: str = Field(min_length=1)
    team: Team
    graph: Graph
    gains: Gains
    noise: Noise
    mission: Mission
    initial: Initial = Initial()
    faults: list[Fault] = []
    fdi: FDI = FDI()
    recovery: Recovery = Recovery()
    links: Links = Links()
    runtime: Runtime = Runtime()
    robot: Robot = Robot()
    safety: Safety | None = None
    sim: Sim
    source: str = Field(default="<dict>", exclude=True)
    _edges: tuple[tuple[int, int], ...] = PrivateAttr(default=())

    @model_validator(mode="before")
    @classmethod
    def _graph_kind_defaults_to_edges(cls, data: Any) -> Any:
        graph = data.get("graph") if isinstance(data, dict) else None
        if isinstance(graph, dict) and "kind" not in graph:
            data = {**data, "graph": {"kind": "edges", **graph}}
        return data

    @property
    def edges(self) -> tuple[tuple[int, int], ...]:
        """The communication graph as directed edges ``(j, i)`` by ID (generated if needed)."""
        return self._edges

    def with_graph(self, graph) -> Scenario:
        """A validated copy whose graph is a ``networkx.DiGraph`` on robot IDs (j->i: i hears j)."""
        from .graphs import edges_of_digraph

        return self.replace(graph={"kind": "edges", "edges": edges_of_digraph(graph)})

    @property
    def n_steps(self) -> int:
        """Number of control periods; steps ``0..n_steps`` are simulated (t = step * dt)."""
        return round(self.sim.duration / self.sim.dt)

    def replace(self, **changes: Any) -> Scenario:
        """A validated copy with top-level sections replaced (dicts are merged in)."""
        data = self.model_dump()
        for key, value in changes.items():
            if key == "graph" and "kind" in value and value["kind"] != data["graph"]["kind"]:
                data[key] = value
            elif isinstance(value, dict) and isinstance(data.get(key), dict):
                data[key] = {**data[key], **value}
            else:
                data[key] = value
        return scenario_from_dict(data, source=self.source)


def load_scenario(path: str | Path) -> Scenario:
    """Read, validate and freeze a scenario TOML file."""
    path = Path(path)
    source = str(path)
    data = read_toml(path, "scenario TOML file")
    fdi = data.get("fdi")
    if isinstance(fdi, dict) and isinstance(fdi.get("model_error"), str) \
            and not Path(fdi["model_error"]).is_absolute():
        # a calibration file beside the scenario, wherever the scenario is used from
        data["fdi"] = {**fdi, "model_error": str(path.resolve().parent / fdi["model_error"])}
    return scenario_from_dict(data, source=source)


def as_scenario(scenario: Scenario | str | Path | Mapping[str, Any],
                key: str = "scenario") -> Scenario:
    """A :class:`Scenario` from one, from the path of a scenario TOML file or from a
    mapping of its sections (:func:`scenario_from_dict`); anything else raises
    :class:`ScenarioError` naming ``key`` (the argument it came as)."""
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, (str, Path)):
        return load_scenario(scenario)
    if isinstance(scenario, Mapping):
        return scenario_from_dict(dict(scenario))
    raise ScenarioError("<call>", key, scenario, "a Scenario, the path of a scenario TOML "
                        "file, or a mapping of scenario sections")


def scenario_from_dict(data: dict[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a mapping with the scenario schema (same errors as :func:`load_scenario`)."""
    if not isinstance(data, dict):
        raise ScenarioError(source, "<root>", data, "a table of scenario sections")
    data = {k: plain_values(v) for k, v in data.items() if k != "source"}
    try:
        scenario = Scenario.model_validate({**data, "source": source})
    except ValidationError as exc:
        raise _first_error(exc, source, data) from None
    from .validation import validate_scenario  # maths-level checks

    validate_scenario(scenario)
    return scenario


def plain_values(value: Any) -> Any:
    """``value`` with numpy scalars and arrays as Python numbers and lists, and tuples as
    lists (what TOML gives; the schema is strict)."""
    if isinstance(value, dict):
        return {k: plain_values(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_values(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain_values(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def _first_error(exc: ValidationError, source: str, data: dict[str, Any]) -> ScenarioError:
    """The error a user should fix first: an unknown key (a typo, which also causes the
    "missing" error of the key it misspells) before anything else."""
    errors = exc.errors(include_url=False)
    err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    loc = [p for p in err["loc"] if not (isinstance(p, str) and p in _UNION_TAGS)]
    key = _dotted(loc)
    kind = err["type"]
    if kind == "missing":
        return ScenarioError(source, key, "<missing>", "this key is required", "missing")
    if kind == "extra_forbidden":
        parent = _dotted(loc[:-1]) or "<root>"
        allowed = _allowed_keys(loc[:-1], data)
        hint = did_you_mean(loc[-1], allowed.split(", "))
        return ScenarioError(source, key, err.get("input"),
                             f"known keys of '{parent}': {allowed}{hint}", "unknown key")
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        tags = err.get("ctx", {}).get("expected_tags", "")
        given = err.get("input", {})
        value = given.get("kind", "<missing>") if isinstance(given, dict) else given
        return ScenarioError(source, f"{key}.kind", value, f"kind = one of {tags}",
                             "unknown kind" if value != "<missing>" else "missing")
    value = err.get("input", _lookup(data, loc))
    return ScenarioError(source, key, value, err["msg"])


_UNION_TAGS = {"line", "circle", "waypoints", "polygon", "offsets", *FAULT_KINDS,
               *GRAPH_KINDS}


def _dotted(loc: list[Any] | tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _lookup(data: Any, loc: list[Any]) -> Any:
    for part in loc:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return "<missing>"
    return data


def _allowed_keys(loc: list[Any], data: dict[str, Any]) -> str:
    model: Any = Scenario
    node: Any = data
    for pos, part in enumerate(loc):
        node = _lookup(node, [part])
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        if field is None:
            return "?"
        # a list's entry (faults[2]) picks its own kind's model, not the list's first one
        nxt = loc[pos + 1] if pos + 1 < len(loc) else None
        model = _model_of(field.annotation, _lookup(node, [nxt]) if isinstance(nxt, int)
                          else node)
    names = [n for n in model.model_fields if n != "source"]
    return ", ".join(names)


def _model_of(annotation: Any, node: Any) -> Any:
    import typing

    args = typing.get_args(annotation)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in args:
        found = _model_of(arg, node)
        if found is None:
            continue
        kind = found.model_fields.get("kind")
        if kind is None or not isinstance(node, dict):
            return found
        if node.get("kind") in typing.get_args(kind.annotation):
            return found
    return None

