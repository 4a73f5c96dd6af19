"""A team's outputs from the logs its processes left: ``swarmftc collect DIR... --out OUT``.

A run started by hand across machines leaves each process's log on its own host:
``plant.npz`` on the plant's, ``robot-<id>.npz`` on each robot's (``--out`` of
``swarmftc plant`` / ``swarmftc robot``). Copied into one directory per host (or read where
they lie, on a shared disk), :func:`collect` checks that they are of one run (the same
scenario, clock and start time ``t0``; each member once) and assembles the same
:class:`~swarmftc.sim.result.Result` that ``swarmftc launch`` gives, so ``collect`` writes
the same ``summary.json``, ``timeseries.nc`` and figures. A robot process that was killed
left a live record instead of its log: collect writes its log from it first
(:func:`~swarmftc.runtime.robot_record.recover_logs`). A robot whose log is missing (its
host died with it) has NaN rows, as in ``launch``.
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np

from ..design import TeamDesign
from ..errors import SwarmFTCError
from ..scenario import scenario_from_dict
from ..sim.recorder import Recorder
from ..sim.result import Result
from .robot_record import recover_logs


class CollectError(SwarmFTCError):
    """The logs given to :func:`collect` are not one run's (the message names the file)."""


def _logs(dirs) -> tuple[Path, dict[int, Path]]:
    """The plant's log and each robot's, by ID, found in ``dirs``."""
    plants, robots = [], {}
    for d in map(Path, dirs):
        if not d.is_dir():
            raise CollectError(f"{d}: not a directory (give the directories the processes "
                               "wrote their logs to, with --out)")
        recover_logs(d)
        plants += sorted(d.glob("plant.npz"))
        for path in sorted(d.glob("robot-*.npz")):
            tail = path.stem.split("-", 1)[1]
            if not tail.isdigit():
                continue
            rid = int(tail)
            if rid in robots:
                raise CollectError(f"{path}: robot {rid}'s log is also in {robots[rid]}")
            robots[rid] = path
    if len(plants) != 1:
        found = ", ".join(map(str, plants)) or "none"
        raise CollectError(f"{', '.join(map(str, dirs))}: one plant.npz expected, found "
                           f"{found}")
    return plants[0], robots


ROBOT_LOG_KEYS = ("avoidance", "r_norm", "mu", "estimate", "events", "resizes")
PLANT_LOG_KEYS = ("x", "u")
_UNREADABLE = (OSError, ValueError, EOFError, zipfile.BadZipFile)


def _without(path: Path) -> str:
    return "" if path.name == "plant.npz" else (
        "; move it out of the directory to collect the others without it (its robot's "
        "rows stay NaN)")


def _unreadable(path: Path, exc: Exception) -> CollectError:
    why = "not an .npz archive" if not zipfile.is_zipfile(path) \
        else f"{type(exc).__name__}: {exc}"
    return CollectError(f"{path}: not a readable swarmftc log ({why}){_without(path)}")


def read_log(path: Path, need: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Every array of one process's ``.npz`` log, read now; a file that is not such a log
    (truncated, another format) or lacks a key of ``need`` raises :class:`CollectError`
    naming it and how to collect the others without it."""
    try:
        with np.load(path) as z:
            log = {k: z[k] for k in z.files}
    except _UNREADABLE as exc:
        raise _unreadable(path, exc) from None
    absent = [k for k in need if k not in log]
    if absent:
        raise CollectError(f"{path}: a log without {', '.join(absent)} (not a complete log "
                           f"of a swarmftc process){_without(path)}")
    return log


def _identity(path: Path) -> tuple[str, str, float]:
    """(scenario JSON, clock, t0) of one process's log (its small entries only)."""
    try:
        with np.load(path) as log:
            if "scenario_json" not in log:
                raise CollectError(f"{path}: a log without its scenario (written by a "
                                   "swarmftc older than collect)")
            if path.name == "plant.npz" and "x" not in log:
                why = str(log["gave_up"]) if "gave_up" in log else "no positions in it"
                raise CollectError(f"{path}: the plant gave up before the run: {why}")
            t0 = float(log["t0"]) if "t0" in log else math.nan
            return str(log["scenario_json"]), str(log["clock"]), t0
    except _UNREADABLE as exc:
        raise _unreadable(path, exc) from None


def collect(dirs) -> Result:
    """One run's :class:`Result` from the logs in ``dirs`` (module docstring); raises
    :class:`CollectError` naming the log that does not belong."""
    plant, robots = _logs(dirs)
    scenario, clock, t0 = _identity(plant)
    for rid, path in robots.items():
        sc, ck, t = _identity(path)
        if sc != scenario:
            raise CollectError(f"{path}: robot {rid} ran another scenario than {plant}")
        if ck != clock:
            raise CollectError(f"{path}: robot {rid} ran --clock {ck}, the plant {clock}")
        if not math.isnan(t) and t != t0:
            raise CollectError(f"{path}: robot {rid} started at t0 = {t:.6f}, the plant's "
                               f"run at {t0:.6f}: logs of different runs")
    design = TeamDesign(scenario_from_dict(json.loads(scenario), source=str(plant)))
    stray = sorted(set(robots) - set(design.ids))
    if stray:
        raise CollectError(f"{robots[stray[0]]}: robot {stray[0]} is not in the team "
                           f"{list(design.ids)}")
    return assemble_logs(design, plant, robots, clock)


def assemble_logs(design: TeamDesign, plant_path: Path, robot_paths: dict[int, Path],
                  clock: str = "lockstep") -> Result:
    """A Result from the plant's log and the robots' logs (by ID; a missing robot's rows
    stay NaN)."""
    plant = read_log(plant_path, PLANT_LOG_KEYS)
    m, n = design.m, design.dim
    rec = Recorder(design.n_steps, 1, m, n, estimates=True,
                   statistics=design.detectors.active)
    rec.x[:], rec.u[:] = plant["x"], plant["u"]
    for arr in (rec.r_norm, rec.mu, rec.xh, rec.est_err, rec.stat, rec.stat_limit):
        arr[:] = np.nan  # rows of a robot whose process died stay NaN
    events, resizes = [], []
    avoidance = np.zeros((m, 2), dtype=np.int64)   # a robot whose process died counts none
    for p, rid in enumerate(design.ids):
        path = robot_paths.get(rid)
        if path is None:
            continue
        log = read_log(path, ROBOT_LOG_KEYS)
        avoidance[p] = log["avoidance"]
        rec.r_norm[:, p], rec.mu[:, p], rec.xh[:, p] = log["r_norm"], log["mu"], log["estimate"]
        if len(rec.stat) and "statistic" in log:   # (logs of an older swarmftc: NaN)
            rec.stat[:, p], rec.stat_limit[:, p] = log["statistic"], log["statistic_limit"]
        err = np.linalg.norm(log["estimate"] - plant["x"], axis=2)
        ran = ~np.isnan(err).all(axis=1)   # steps the robot ran (none: its process died)
        rec.est_err[ran, p] = np.nanmax(err[ran], axis=1)
        events += [tuple(e) for e in log["events"].tolist()]
        resizes += [tuple(r) for r in log["resizes"].tolist()]
    events.sort(key=lambda e: (e[0], e[3], e[1], e[2]))
    resizes.sort()
    return Result.from_run(design, rec, events, resizes, backend=f"zenoh-{clock}",
                           clipped=plant["clipped"] if "clipped" in plant else None,
                           avoidance=avoidance if design.scenario.safety else None)
