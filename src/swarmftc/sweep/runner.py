"""Running a sweep: work units (a point's chunk of trials, one batch each) on a local
process pool, every finished unit written at once so that nothing is lost and
``resume`` continues where a sweep stopped. The same seeds give the same rows whatever
the number of workers and the chunking.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import numbers
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import ScenarioError
from ..extras import require
from ..outputs import writable_dir
from ..scenario import load_scenario, scenario_from_dict
from .points import grid, point_scenario, trials
from .spec import SweepSpec
from .summary import summarize

log = logging.getLogger(__name__)


def _unit_path(parts: Path, point: int, first: int) -> Path:
    return parts / f"point{point:05d}-trial{first:07d}.parquet"


MANIFEST = "manifest.json"


def manifest(spec: SweepSpec, points: list[dict], scenarios) -> dict:
    """What decides a sweep's rows, point by point: the seed, the sampling, the per-trial
    draws and each point's scenario (SHA-256 of its JSON, the file's path left out). The
    number of trials and the chunking are not in it: rows depend on neither."""
    return {"format": 1, "seed": spec.seed, "record_every": spec.record_every,
            "random": {k: v.model_dump() for k, v in sorted(spec.random.items())},
            "points": [{"overrides": points[i],
                        "scenario": hashlib.sha256(sc.model_dump_json(
                            exclude={"source"}).encode()).hexdigest()}
                       for i, sc in enumerate(scenarios)]}


def _claim(parts: Path, current: dict, source: str, base: str) -> None:
    """Refuse to add to ``parts`` the rows of another sweep: the same seed, sampling and
    draws, and each point already there with the same scenario (more points or trials are
    fine). Writes the manifest, keeping earlier points beyond the current ones."""
    path = parts / MANIFEST
    out = parts.parent
    old = None
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ScenarioError(str(path), "<file>", str(path), "the manifest a sweep "
                                "wrote", f"not readable: {exc}") from None
    elif any(parts.glob("point*.parquet")):
        log.warning("%s: parts of a sweep without a manifest (an older swarmftc): they are "
                    "reused as they are, unchecked", out)
    if old is not None:
        for key in ("seed", "record_every", "random"):
            if old.get(key) != current[key]:
                raise ScenarioError(source, key, current[key], f"{old.get(key)!r}, as in the "
                                    f"sweep in {out} (or another --out)",
                                    "--resume of a sweep run with another value")
        for i, (was, now) in enumerate(zip(old.get("points", []), current["points"])):
            if was == now:
                continue
            before = was.get("overrides") or {}
            moved = [k for k in now["overrides"] if before.get(k) != now["overrides"][k]]
            if moved:
                raise ScenarioError(
                    source, moved[0], now["overrides"][moved[0]],
                    f"{before.get(moved[0], '<not an axis>')!r} at point {i}, as in the sweep "
                    f"in {out} (or another --out)",
                    f"--resume where point {i}'s axis value changed")
            raise ScenarioError(
                source, "base", base, f"the base scenario the sweep in {out} ran (or another "
                "--out)", f"--resume where point {i}'s scenario changed "
                f"({', '.join(f'{k} = {v!r}' for k, v in now['overrides'].items()) or 'no axes'}"
                "): the base scenario was edited")
        current = {**current, "points": [*current["points"],
                                         *old.get("points", [])[len(current["points"]):]]}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(current, indent=1) + "\n")
    tmp.replace(path)


def _reusable(path: Path, count: int) -> bool:
    """A finished unit's part holds its ``count`` rows (a part of another chunking, or
    that cannot be read, is run again)."""
    if not path.exists():
        return False
    try:
        return pq.read_metadata(path).num_rows == count
    except (OSError, pa.ArrowException):
        log.warning("%s: unreadable, run again", path)
        return False


def _base_rows(point: int, overrides: dict, first: int, batch) -> list[dict]:
    """Each trial's identifying columns: point, trial, seed and the axes' values."""
    return [{"point": point, "trial": first + k, "seed": t.seed,
             **{f"axis:{key}": json.dumps(value) for key, value in overrides.items()}}
            for k, t in enumerate(batch)]


def _unit_trials(spec_json: str, scenario_json: str, point: int, first: int, count: int):
    """``(spec, scenario, trials)`` of one unit, from the JSON a job carries."""
    from .spec import SweepSpec as _Spec

    spec = _Spec.model_validate_json(spec_json)
    scenario = scenario_from_dict(json.loads(scenario_json), source=spec.source)
    return spec, scenario, trials(spec, scenario, point, first, count)


def lost_unit_rows(job, reason: str) -> list[dict]:
    """The rows of a unit whose worker process died running it (killed, out of memory, a
    crash in compiled code): its trials with ``status`` the reason, as a failed unit's."""
    spec_json, scenario_json, point, overrides, first, count = job
    log.warning("sweep unit point %d trials %d+%d lost: %s", point, first, count, reason)
    batch = _unit_trials(spec_json, scenario_json, point, first, count)[2]
    return [{**b, "status": reason} for b in _base_rows(point, overrides, first, batch)]


LOST_AFTER = 2   # a unit pending in this many broken pools runs alone next
ALONE_TRIES = 2  # a unit that dies alone this many times is lost (once may be the OOM killer)


def _run_pool(jobs, workers: int, finished: Callable,
              unit: Callable | None = None) -> None:
    """Run ``jobs`` on ``workers`` spawned processes, ``finished(job, rows)`` as each ends
    (``unit``: the function a worker runs, :func:`run_unit` unless a test gives another).

    A worker that dies (SIGKILL, the OOM killer, a segfault) breaks the pool and fails
    every unit still in it: those run again in a new pool. A unit caught in
    :data:`LOST_AFTER` broken pools runs alone in a process of its own, where a death is
    its own; one that dies alone :data:`ALONE_TRIES` times is recorded as lost
    (:func:`lost_unit_rows`), and the other units never pay for it. (A unit can be caught
    in broken pools before it ever ran, and a single death alone may be the OOM killer's
    pick: with one try alone, a unit killed once, as its first run, was lost.)"""
    pending = list(jobs)
    broken = {(job[2], job[4]): 0 for job in pending}   # by (point, first trial)
    alone = dict.fromkeys(broken, 0)   # deaths alone
    while pending:
        suspects = [job for job in pending if broken[job[2], job[4]] >= LOST_AFTER]
        batch, width = ([suspects[0]], 1) if suspects else (list(pending), workers)
        failed = []
        with ProcessPoolExecutor(max_workers=width, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(unit or run_unit, *job, 1): job for job in batch}
            for fut in as_completed(futures):
                job = futures[fut]
                try:
                    rows = fut.result()
                except BrokenProcessPool:
                    failed.append(job)
                    continue
                pending.remove(job)
                finished(job, rows)
        if not failed:
            continue
        log.warning("sweep: a worker process died; %d unit(s) run again", len(failed))
        for job in failed:
            broken[job[2], job[4]] += 1
        key = failed[0][2], failed[0][4]
        if width == 1:   # it died alone: this unit killed it
            alone[key] += 1
        if width == 1 and alone[key] >= ALONE_TRIES:
            pending.remove(failed[0])
            finished(failed[0], lost_unit_rows(
                failed[0], "error: its worker process died running it (killed, out of "
                           f"memory or crashed), {ALONE_TRIES} times alone and in "
                           f"{LOST_AFTER} pools"))


def run_unit(spec_json: str, scenario_json: str, point: int, overrides: dict, first: int,
             count: int, threads: int | None = None) -> list[dict]:
    """Rows of trials ``first..first+count-1`` of one point (runs in a worker process).

    ``threads``: numba threads for this unit (1 in a pool or cluster worker, whose
    parallelism is the pool's)."""
    if threads is not None:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    from ..analysis.trial_metrics import trial_row
    from ..sim.batch import simulate_batch

    spec, scenario, batch = _unit_trials(spec_json, scenario_json, point, first, count)
    base = _base_rows(point, overrides, first, batch)
    try:
        results = simulate_batch(scenario, batch, record_every=spec.record_every,
                                 residuals=False)
        return [{**b, **trial_row(r)} for b, r in zip(base, results)]
    except Exception as exc:  # a failed unit is rows with the reason, not a lost sweep
        reason = f"error: {type(exc).__name__}: {exc}"
        log.warning("sweep unit point %d trials %d+%d failed: %s\n%s", point, first, count,
                    reason, traceback.format_exc())
        return [{**b, "status": reason} for b in base]


def run_sweep(spec: SweepSpec, out: str | Path, workers: int = 1, resume: bool = False,
              progress: Callable[[int, int], None] | None = None,
              scheduler: str | None = None, connect_timeout: float = 30.0) -> dict:
    """Run a sweep into ``out``: ``parts/``, ``trials.parquet``, ``summary.json``, figures.

    workers: local processes (1: in this process); scheduler: the address of a Dask
    distributed scheduler (``tcp://host:port``) whose workers run the units instead.
    """
    if scheduler is not None:
        require("dask", "swarmftc sweep --scheduler")
    elif isinstance(workers, bool) or not isinstance(workers, numbers.Integral) \
            or workers < 1:
        raise ScenarioError("<command line>", "--workers", workers,
                            "an integer >= 1 (1: in this process)")
    out = writable_dir(out)
    parts = out / "parts"
    if parts.exists() and any(parts.iterdir()) and not resume:
        raise ScenarioError(str(out), "--out", str(out), "an empty output directory, or "
                            "--resume to continue the sweep there", "it holds a sweep already")
    parts.mkdir(exist_ok=True)
    base = load_scenario(spec.base_path)
    points = grid(spec)
    scenarios = [point_scenario(base, p, spec.source) for p in points]  # fail fast
    _claim(parts, manifest(spec, points, scenarios), spec.source, spec.base)
    units = [(p, first, min(spec.chunk, spec.trials - first)) for p in range(len(points))
             for first in range(0, spec.trials, spec.chunk)]
    todo = [u for u in units if not _reusable(_unit_path(parts, u[0], u[1]), u[2])]
    done = len(units) - len(todo)
    spec_json = spec.model_dump_json()
    jobs = [(spec_json, scenarios[p].model_dump_json(), p, points[p], first, count)
            for p, first, count in todo]
    if progress:
        progress(done, len(units))
    if scheduler is not None:
        _run_dask(scheduler, jobs, parts, done, len(units), progress, connect_timeout)
    elif workers <= 1:
        for job in jobs:
            _write(parts, job, run_unit(*job))
            done += 1
            if progress:
                progress(done, len(units))
    else:
        def finished(job, rows) -> None:
            nonlocal done
            _write(parts, job, rows)
            done += 1
            if progress:
                progress(done, len(units))

        _run_pool(jobs, workers, finished)
    table = _merge(parts, units)
    pq.write_table(table, out / "trials.parquet")
    summary = summarize(spec, points, scenarios, table.to_pylist())
    (out / "summary.json").write_text(json.dumps(_finite(summary), indent=2,
                                                 allow_nan=False) + "\n")
    from .figures import sweep_figures

    sweep_figures(summary, table.to_pylist(), out)
    return summary


def _run_dask(address: str, jobs, parts: Path, done: int, total: int, progress,
              timeout: float) -> None:
    from dask.distributed import Client
    from dask.distributed import as_completed as completed
    from distributed.scheduler import KilledWorker

    try:
        client = Client(address, timeout=f"{timeout}s")
    except (OSError, ValueError, TypeError) as exc:
        raise ScenarioError("<command line>", "--scheduler", address, "the address of a "
                            "running Dask scheduler, e.g. tcp://127.0.0.1:8786",
                            str(exc)) from None
    with client:
        futures = {client.submit(run_unit, *job, 1, pure=False,
                                 key=f"swarmftc-unit-{job[2]}-{job[4]}"): job for job in jobs}
        for fut in completed(list(futures)):
            try:
                rows = fut.result()
            except KilledWorker as exc:   # Dask ran it on workers that all died
                rows = lost_unit_rows(futures[fut], f"error: its Dask workers died running "
                                                    f"it ({exc})")
            _write(parts, futures[fut], rows)
            done += 1
            if progress:
                progress(done, total)


def _write(parts: Path, job, rows: list[dict]) -> None:
    path = _unit_path(parts, job[2], job[4])
    tmp = path.with_suffix(".tmp")
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    tmp.replace(path)  # atomic: a part is either whole or absent


def _merge(parts: Path, units) -> pa.Table:
    tables = [pq.read_table(_unit_path(parts, p, first)) for p, first, _ in units]
    return pa.concat_tables(tables, promote_options="default")


def _finite(x):
    """The summary with NaN and infinities as null (valid JSON)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
