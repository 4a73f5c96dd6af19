"""Running a sweep: work units (a point's chunk of trials, one batch each) on a local
process pool, every finished unit written at once so that nothing is lost and
``resume`` continues where a sweep stopped. The same seeds give the same rows whatever
the number of workers and the chunking.
"""

from __future__ import annotations

import json
import logging
import math
import numbers
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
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
    from .spec import SweepSpec as _Spec

    spec = _Spec.model_validate_json(spec_json)
    scenario = scenario_from_dict(json.loads(scenario_json), source=spec.source)
    batch = trials(spec, scenario, point, first, count)
    base = [{"point": point, "trial": first + k, "seed": t.seed,
             **{f"axis:{key}": json.dumps(value) for key, value in overrides.items()}}
            for k, t in enumerate(batch)]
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
    units = [(p, first, min(spec.chunk, spec.trials - first)) for p in range(len(points))
             for first in range(0, spec.trials, spec.chunk)]
    todo = [u for u in units if not _unit_path(parts, u[0], u[1]).exists()]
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
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(run_unit, *job, 1): job for job in jobs}
            for fut in as_completed(futures):
                _write(parts, futures[fut], fut.result())
                done += 1
                if progress:
                    progress(done, len(units))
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
            _write(parts, futures[fut], fut.result())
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
