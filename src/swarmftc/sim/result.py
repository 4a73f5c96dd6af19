"""Result of a run: recorded time series, FDI events and resizes, whatever the backend."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..design import TeamDesign
from ..faults import start_step

AXES = ("x", "y", "z")


PAIR_VALUES = 2**22  # pair distances computed at once by Result.collisions


@dataclass
class Result:
    """Everything a run produced.

    Arrays by recorded sample ``r`` (``steps[r] * dt`` s) and roster position:
    x, u (R, m, n); r_norm, mu (R, m, c) as [observer, robot] for the robots at roster
    positions ``residual_robots`` (c,) (every robot: ``sim.record_residuals``;
    :meth:`residual_column`); est_err (R, m);
    xh (R, m, m, n) or empty; statistic, statistic_limit (R, m, c) as r_norm, for the
    sequential tests (``fdi.test`` "cusum" or "glr"; else None): each observer's statistic
    and its threshold ``log A`` (log-likelihood ratios,
    :func:`~swarmftc.core.sequential.record_statistics`), NaN while the thresholds decide.
    ``isolations`` and ``resizes`` are (step, observer, robot) positions, in the order
    they happened.
    """

    design: TeamDesign
    steps: np.ndarray
    x: np.ndarray
    u: np.ndarray
    r_norm: np.ndarray
    mu: np.ndarray
    est_err: np.ndarray
    xh: np.ndarray
    isolations: list[tuple[int, int, int]]
    resizes: list[tuple[int, int, int]]
    backend: str
    recoveries: list[tuple[int, int, int]] = field(default_factory=list)
    trial_faults: list | None = None  # this run's faults, if not the scenario's
    clipped: np.ndarray | None = None  # (m,) periods each robot's wheels were clipped
    heading: np.ndarray | None = None  # (R, m) rad: each unicycle's heading per sample
    # (m, 2) periods a robot's safety filter changed its command / had no safe command
    avoidance: np.ndarray | None = None
    residual_robots: np.ndarray | None = None   # (c,) positions of r_norm's columns
    statistic: np.ndarray | None = None          # (R, m, c): the sequential tests'
    statistic_limit: np.ndarray | None = None    # (R, m, c): their thresholds log A
    _errors: dict[str, np.ndarray] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.residual_robots is None:
            self.residual_robots = np.arange(self.r_norm.shape[2] if self.r_norm.ndim == 3
                                             else self.design.m)

    @property
    def all_residuals(self) -> bool:
        """True if every robot's residual column is recorded."""
        return len(self.residual_robots) == self.design.m

    def residual_column(self, robot_pos: int) -> int | None:
        """Column of ``r_norm`` / ``mu`` holding the residuals about the robot at a roster
        position, or None if they were not recorded."""
        hit = np.flatnonzero(self.residual_robots == robot_pos)
        return int(hit[0]) if len(hit) else None

    @classmethod
    def from_run(cls, design, rec, events, resizes, backend: str, faults=None,
                 clipped=None, avoidance=None) -> Result:
        """``events`` are (step, observer, robot, kind): kind 0 an isolation, 1 a robot
        cleared at the end of its grace time; ``clipped`` (m,): periods in which each
        robot's wheels were clipped (plants with wheels); ``avoidance`` (m, 2): periods in
        which a robot's safety filter changed its command and those in which its
        constraints had no common point (``[safety]``)."""
        iso = [tuple(map(int, e[:3])) for e in events if e[3] == 0]
        rec_ = [tuple(map(int, e[:3])) for e in events if e[3] == 1]
        return cls(design, rec.steps, rec.x, rec.u, rec.r_norm, rec.mu, rec.est_err, rec.xh,
                   iso, [tuple(map(int, e)) for e in resizes], backend, rec_,
                   None if faults is None else list(faults),
                   None if clipped is None else np.asarray(clipped),
                   heading=rec.heading if len(rec.heading) else None,
                   avoidance=None if avoidance is None else np.asarray(avoidance),
                   residual_robots=getattr(rec, "columns", None),
                   statistic=rec.stat if len(rec.stat) else None,
                   statistic_limit=rec.stat_limit if len(rec.stat) else None)

    @property
    def faults(self) -> list:
        """The faults of this run (a batch trial's own, else the scenario's)."""
        return self.design.scenario.faults if self.trial_faults is None else self.trial_faults

    @property
    def fault_positions(self) -> list[int]:
        return [self.design.topology.position(f.robot) for f in self.faults]

    # ----------------------------------------------------------------- basics
    @property
    def m(self) -> int:
        return self.design.m

    @property
    def ids(self) -> tuple[int, ...]:
        return self.design.ids

    @property
    def time(self) -> np.ndarray:
        """Recorded times (R,), s."""
        return self.steps * self.design.dt

    def _fault_start(self, robot_pos: int, step: int) -> float | None:
        """Start (s) of the fault active on a robot at a step, or None if it is healthy."""
        dt = self.design.dt
        best = None
        for f, p in zip(self.faults, self.fault_positions):
            on = step >= start_step(f.start, dt) and (f.end is None
                                                      or step < start_step(f.end, dt))
            if p == robot_pos and on and (best is None or f.start > best):
                best = f.start
        return best

    # ------------------------------------------------------------- FDI events
    @property
    def detections(self) -> list[dict[str, Any]]:
        """Each observer's first isolation of each robot while that robot was faulty."""
        seen, out = set(), []
        for step, i, l in self.isolations:
            if (i, l) in seen or self._fault_start(l, step) is None:
                continue
            seen.add((i, l))
            out.append({"observer": self.ids[i], "robot": self.ids[l],
                        "time": round(step * self.design.dt, 10)})
        return out

    @property
    def false_alarms(self) -> list[dict[str, Any]]:
        """Every isolation of a robot that was healthy at that time."""
        return [{"observer": self.ids[i], "robot": self.ids[l],
                 "time": round(step * self.design.dt, 10)}
                for step, i, l in self.isolations if self._fault_start(l, step) is None]

    @property
    def exclusions_steps(self) -> list[dict[str, int]]:
        """First resize dropping each robot the team excluded (eq. 29's ``t_r``), as steps
        and positions. A robot's resizes speak for the team unless the team excluded that
        robot itself: one cut off from the rest, hearing nobody, drops its in-neighbours
        as silent, and is dropped by all the others (:func:`excluded_by_team`)."""
        gone = excluded_by_team(self.resizes)
        first: dict[int, int] = {}
        for step, i, l in self.resizes:
            if l in gone and i not in gone:
                first.setdefault(l, step)
        return [{"position": l, "step": s} for l, s in first.items()]

    @property
    def exclusions(self) -> list[dict[str, Any]]:
        return [{"robot": self.ids[e["position"]],
                 "time": round(e["step"] * self.design.dt, 10)} for e in self.exclusions_steps]

    def measured_delay(self) -> float | None:
        """Largest ``t_d - t_f`` (s) over teammates' first isolations of faulty robots."""
        delays = []
        for det in self.detections:
            if det["observer"] == det["robot"]:
                continue
            step = round(det["time"] / self.design.dt)
            start = self._fault_start(self.design.topology.position(det["robot"]), step)
            delays.append(det["time"] - start)
        return round(max(delays), 10) if delays else None

    def missed_detections(self) -> list[dict[str, int]]:
        """(observer, robot) pairs where a healthy teammate never isolated a faulty robot."""
        found = {(d["observer"], d["robot"]) for d in self.detections}
        out = []
        for f in self.faults:
            for obs in self.ids:
                faulty_obs = any(g.robot == obs for g in self.faults)
                if obs != f.robot and not faulty_obs and (obs, f.robot) not in found:
                    out.append({"observer": obs, "robot": f.robot})
        return out

    # ----------------------------------------------------------------- errors
    @property
    def errors(self) -> dict[str, np.ndarray]:
        """Centroid, formation and estimation errors over time (see analysis.metrics)."""
        if self._errors is None:
            from ..analysis.metrics import team_errors

            self._errors = team_errors(self)
        return self._errors

    def final_team(self) -> list[int]:
        gone = {e["position"] for e in self.exclusions_steps}
        return [rid for p, rid in enumerate(self.ids) if p not in gone]

    def summary(self) -> dict[str, Any]:
        """The run's summary (the ``summary.json`` contract)."""
        sc = self.design.scenario
        used, source = self.design.max_detection_delay
        err = self.errors
        return {
            "scenario": sc.name,
            "robots": list(self.ids),
            "faults": [{"robot": f.robot, "start": f.start, "kind": f.kind,
                        **({"end": f.end} if f.end is not None else {})} for f in self.faults],
            "detections": self.detections,
            "false_alarms": self.false_alarms,
            "missed_detections": self.missed_detections(),
            "exclusions": self.exclusions,
            "resizes": [{"observer": self.ids[i], "robot": self.ids[l],
                         "time": round(s * self.design.dt, 10)} for s, i, l in self.resizes],
            "recoveries": [{"observer": self.ids[i], "robot": self.ids[l],
                            "time": round(s * self.design.dt, 10)}
                           for s, i, l in self.recoveries],
            "recovery": sc.recovery.strategy,
            "max_detection_delay": {"used": used, "measured": self.measured_delay(),
                                    "source": source},
            "final": {
                "team": self.final_team(),
                "centroid_error": float(err["centroid"][-1]),
                "formation_error": float(err["formation"][-1]),
                "estimation_error": float(err["estimation"][-1]),
            },
            "thresholds": sc.fdi.thresholds,
            "backend": self.backend,
            "warnings": list(self.design.warnings),
            "notes": self.design.notes(),
            **self._robot_summary(),
            **self._safety_summary(),
        }

    def _safety_summary(self) -> dict[str, Any]:
        """``safety`` (runs with ``[safety]``): the distance kept, the closest two robots
        came (excluded ones included: they are still there), every interval in which a
        pair was closer than ``min_distance``, the robot-periods in which the filter
        changed a command and those with no safe command."""
        sf = self.design.scenario.safety
        if sf is None:
            return {}
        distance, step, pair = self.closest_approach(live_only=False)
        dt = self.design.dt
        return {"safety": {
            "min_distance": sf.min_distance,
            "closest_any": distance,
            "closest_any_at": None if pair is None else {
                "time": round(step * dt, 10),
                "robots": [self.ids[pair[0]], self.ids[pair[1]]]},
            "collisions": [{"robots": [self.ids[i], self.ids[j]],
                            "start": round(a * dt, 10), "end": round(b * dt, 10),
                            "closest": d} for i, j, a, b, d in self.collisions()],
            "filtered_periods": None if self.avoidance is None
            else int(self.avoidance[:, 0].sum()),
            "infeasible_periods": None if self.avoidance is None
            else int(self.avoidance[:, 1].sum()),
        }}

    def collisions(self, min_distance: float | None = None
                   ) -> list[tuple[int, int, int, int, float]]:
        """Every interval of recorded samples in which two robots (excluded ones included)
        were closer than ``min_distance`` m (default ``[safety] min_distance``; none without
        either): (position i, position j, first step, last step, smallest distance m), by
        first step."""
        sf = self.design.scenario.safety
        if min_distance is None and sf is not None:
            min_distance = sf.min_distance
        m = self.m
        if min_distance is None or m < 2 or not len(self.steps):
            return []
        out = []
        iu, ju = np.triu_indices(m, 1)
        start = np.full(len(iu), -1)          # sample where each pair's open interval began
        least = np.full(len(iu), np.inf)      # its smallest distance so far
        chunk = max(1, PAIR_VALUES // len(iu))
        n = len(self.steps)
        for lo in range(0, n, chunk):
            dist = np.linalg.norm(self.x[lo:lo + chunk, iu] - self.x[lo:lo + chunk, ju],
                                  axis=-1)                                      # (K, P)
            close = dist < min_distance
            for p in np.flatnonzero(close.any(axis=0) | (start >= 0)):
                c = close[:, p].astype(np.int8)
                carried = start[p] >= 0   # a run open at the end of the previous chunk
                edge = np.diff(np.concatenate([[int(carried)], c, [0]]))
                # runs of close samples here, [a, b) (a = -1: the carried one); the trailing
                # 0 ends every run, b = len(c) marks one that goes on into the next chunk
                starts = np.flatnonzero(edge == 1)
                if carried:
                    starts = np.concatenate([[-1], starts])
                for a, b in zip(starts, np.flatnonzero(edge == -1)):
                    if a >= 0:
                        start[p] = lo + a
                    if b > max(a, 0):
                        least[p] = min(least[p], float(dist[max(a, 0):b, p].min()))
                    if b < len(c):
                        out.append((int(iu[p]), int(ju[p]), int(self.steps[start[p]]),
                                    int(self.steps[lo + b - 1]), float(least[p])))
                        start[p], least[p] = -1, np.inf
        for p in np.flatnonzero(start >= 0):
            out.append((int(iu[p]), int(ju[p]), int(self.steps[start[p]]),
                        int(self.steps[n - 1]), float(least[p])))
        return sorted(out, key=lambda c: c[2])

    def _robot_summary(self) -> dict[str, Any]:
        """``robot``: the model and, for wheeled robots, the periods with a wheel clipped
        (each robot's and the total); nothing for the single integrator (the paper's)."""
        robot = self.design.scenario.robot
        if robot.model == "single_integrator":
            return {}
        out: dict[str, Any] = {"model": robot.model, "plant": robot.plant}
        if self.clipped is not None:
            out["clipped_periods"] = int(self.clipped.sum())
            out["clipped_periods_by_robot"] = dict(zip(self.ids, map(int, self.clipped)))
        distance, step, pair = self.closest_approach()
        out["closest_approach"] = distance
        out["closest_approach_at"] = (None if pair is None else {
            "time": round(step * self.design.dt, 10),
            "robots": [self.ids[pair[0]], self.ids[pair[1]]]})
        return {"robot": out}

    def closest_approach(self, live_only: bool = True
                         ) -> tuple[float | None, int | None, tuple[int, int] | None]:
        """The smallest distance (m) between the controlled points of two robots both
        still in the team (not yet excluded; ``live_only=False``: any two), over the
        recorded samples (every ``sim.record_every`` steps), with its step and the roster
        positions of the pair; (None, None, None) for fewer than two robots."""
        m = self.m
        if m < 2 or not len(self.steps):
            return None, None, None
        gone = np.full(m, np.iinfo(np.int64).max)
        for e in self.exclusions_steps if live_only else ():
            gone[e["position"]] = e["step"]
        upper = np.triu(np.ones((m, m), dtype=bool), 1)
        best, at, pair = np.inf, None, None
        chunk = max(1, 2**22 // (m * m))
        for lo in range(0, len(self.steps), chunk):
            x, steps = self.x[lo:lo + chunk], self.steps[lo:lo + chunk]
            live = steps[:, None] < gone[None, :]                        # (K, m)
            both = live[:, :, None] & live[:, None, :] & upper           # (K, m, m)
            dist = np.linalg.norm(x[:, :, None, :] - x[:, None, :, :], axis=-1)
            dist = np.where(both, dist, np.inf)
            k = int(np.argmin(dist))
            if dist.flat[k] < best:
                r, i, j = np.unravel_index(k, dist.shape)
                best, at, pair = float(dist.flat[k]), int(steps[r]), (int(i), int(j))
        return (best, at, pair) if pair is not None else (None, None, None)

    # ----------------------------------------------------------------- export
    def to_dataset(self):
        """The time series as an ``xarray.Dataset`` (dims time, observer, robot, axis)."""
        import xarray as xr

        d = self.design
        axes = list(AXES[: d.dim])
        err = self.errors
        cols = self.residual_robots
        # residuals of every robot share the "robot" axis; of some, one of their own
        rdim = "robot" if self.all_residuals else "residual_robot"
        roster = np.ones((len(self.steps), d.m, len(cols)), dtype=np.int8)
        for s, i, l in self.resizes:
            c = self.residual_column(l)
            if c is not None:
                roster[self.steps >= s, i, c] = 0
        data = {
            "position": (("time", "robot", "axis"), self.x),
            "command": (("time", "robot", "axis"), self.u),
            "residual_norm": (("time", "observer", rdim), self.r_norm),
            "threshold": (("time", "observer", rdim), self.mu),
            "observer_estimation_error": (("time", "observer"), self.est_err),
            "centroid_error": (("time",), err["centroid"]),
            "formation_error": (("time",), err["formation"]),
            "estimation_error": (("time",), err["estimation"]),
            "desired_centroid": (("time", "axis"), d.centroid[self.steps]),
            "roster": (("time", "observer", rdim), roster),
        }
        if len(self.xh):
            data["estimate"] = (("time", "observer", "robot", "axis"), self.xh)
        if self.heading is not None:
            data["heading"] = (("time", "robot"), self.heading)
        if self.statistic is not None:
            data["test_statistic"] = (("time", "observer", rdim), self.statistic)
            data["test_threshold"] = (("time", "observer", rdim), self.statistic_limit)
        ds = xr.Dataset(
            data,
            coords={"time": self.time, "observer": list(d.ids), "robot": list(d.ids),
                    "axis": axes,
                    **({} if self.all_residuals
                       else {"residual_robot": [d.ids[p] for p in cols]})},
            attrs={"scenario": d.scenario.name,
                   "summary": json.dumps(self.summary()),
                   "scenario_json": d.scenario.model_dump_json()},
        )
        units = {"position": "m", "command": "m/s", "residual_norm": "m", "threshold": "m",
                 "observer_estimation_error": "m", "centroid_error": "m",
                 "formation_error": "m", "estimation_error": "m", "desired_centroid": "m",
                 "estimate": "m"}
        for name, unit in units.items():
            if name in ds:
                ds[name].attrs["units"] = unit
        for name in ("test_statistic", "test_threshold"):
            if name in ds:   # log-likelihood ratios (nats): dimensionless
                ds[name].attrs.update(units="1", test=d.scenario.fdi.test)
        ds["time"].attrs["units"] = "s"
        return ds

    def to_netcdf(self, path: str | Path) -> Path:
        """Write :meth:`to_dataset` as NetCDF (scipy's writer: no extra dependency)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        ds = self.to_dataset()
        ds["axis"] = ds["axis"].astype("S1")
        ds.to_netcdf(path, engine="scipy")
        return path


def excluded_by_team(resizes) -> set[int]:
    """The robots (positions) the team excluded, from every resize ``(step, observer,
    robot)``: the smallest set ``X`` with ``X = f(f(X))``, where ``f(Y)`` is the robots
    dropped by some observer not in ``Y``. A faulty robot's teammates all drop it: ``{2}``.
    A robot cut off from the rest drops its in-neighbours and is dropped by the others:
    only it. Two robots that drop only each other: neither (nothing says which)."""
    pairs = {(int(i), int(l)) for _, i, l in resizes}

    def f(y: set[int]) -> set[int]:
        return {l for i, l in pairs if i not in y}

    x: set[int] = set()
    while (nxt := f(f(x))) != x:
        x = nxt
    return x
