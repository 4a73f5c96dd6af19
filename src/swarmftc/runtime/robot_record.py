"""A robot process's log while it runs, kept so that a killed process loses nothing.

A robot writes its log ``robot-<id>.npz`` when it ends (or gives up). So that a process
killed outright (SIGKILL, a crash, its computer's power) still leaves its log, every
period is written as it happens into a memory-mapped record in its ``--out`` directory
(``robot-<id>.live-<pid>.npy``: one row per step, the per-step fields of the log; the
operating system keeps what a killed process wrote), and the rest of the log (events,
resizes, counters, the run's identity) into ``robot-<id>.live-<pid>.json``, rewritten
atomically whenever an event or resize happens and at most every :data:`EVERY` s
otherwise. A process that ends writes its ``.npz`` and removes both files.

:func:`recover_logs` turns what a dead process left into its ``robot-<id>.npz`` (its
``gave_up`` says so, with the last step it ran); a restarted robot calls it before it
starts, and so do ``collect`` and ``launch`` before they assemble the team's outputs. Not
kept for a killed process: the per-message ``latency`` list (what is in the record is per
period).
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

EVERY = 0.25   # s between rewrites of the live JSON when nothing else asks for one

# per-step fields: name, shape per row ("m": team size, "n": dimension), dtype, fill
_STEP_FIELDS = (("r_norm", ("m",), np.float64, np.nan), ("mu", ("m",), np.float64, np.nan),
                ("statistic", ("m",), np.float64, np.nan),   # the sequential tests' (NaN:
                ("statistic_limit", ("m",), np.float64, np.nan),   # thresholds decide)
                ("estimate", ("m", "n"), np.float64, np.nan),
                ("command", ("n",), np.float64, 0.0), ("age", ("m",), np.float64, np.nan),
                ("meas_age", (), np.float64, np.nan), ("meas_used", ("n",), np.float64, np.nan),
                ("meas_step", (), np.int64, -1), ("lag", (), np.float64, np.nan),
                ("cpu_period", (3,), np.float64, 0.0))
STEP_FIELDS = tuple(f[0] for f in _STEP_FIELDS)


def step_dtype(m: int, n: int) -> np.dtype:
    """The record's row: one field per per-step log entry (module docstring)."""
    size = {"m": m, "n": n}
    return np.dtype([(name, dtype, tuple(size.get(d, d) for d in shape))
                     for name, shape, dtype, _ in _STEP_FIELDS])


def new_steps(steps: int, m: int, n: int, path: Path | None) -> np.ndarray:
    """``steps`` rows of :func:`step_dtype`, filled with each field's empty value;
    memory-mapped at ``path`` (a new ``.npy``) unless it is None. The file is filled under
    another name (``<path>.part``) and then renamed, so that a reader that finds it (the
    live view) never takes its zero-filled rows for rows written at step 0."""
    dtype = step_dtype(m, n)
    part = None if path is None else Path(f"{path}.part")
    rows = (np.zeros(steps, dtype) if part is None
            else np.lib.format.open_memmap(part, mode="w+", dtype=dtype, shape=(steps,)))
    for name, _, _, fill in _STEP_FIELDS:
        rows[name] = fill
    if part is not None:
        rows.flush()
        os.replace(part, path)   # (the mapping follows the file)
    return rows


def live_paths(out_dir: str | Path, robot_id: int, pid: int | None = None) -> tuple[Path, Path]:
    """(record, JSON) of process ``pid`` (this one) of robot ``robot_id`` in ``out_dir``."""
    stem = f"robot-{robot_id}.live-{os.getpid() if pid is None else pid}"
    return Path(out_dir) / f"{stem}.npy", Path(out_dir) / f"{stem}.json"


class LiveJSON:
    """The live JSON of one process (module docstring): :meth:`write` when ``urgent`` (an
    event) or :data:`EVERY` s after the last write."""

    def __init__(self, path: Path):
        self.path, self._at = path, -float("inf")

    def write(self, fields, urgent: bool = False) -> None:
        """``fields``: the dict, or a function that gives it, called only when a write is
        due (a robot asks every period). A write that fails, e.g. on a full disk, is logged
        once; the robot runs on."""
        now = time.monotonic()
        if self.path is None or (not urgent and now - self._at < EVERY):
            return
        self._at = now
        tmp = self.path.with_suffix(".tmp")
        try:
            tmp.write_text(json.dumps(fields() if callable(fields) else fields))
            os.replace(tmp, self.path)
        except OSError as exc:
            log.warning("%s: not written (%s); no more live JSON from this process",
                        self.path, exc)
            self.path = None


def npz_fields(small: dict) -> dict:
    """The log's non-per-step fields as ``np.savez`` takes them (events and resizes as
    integer arrays of 4 and 3 columns)."""
    out = dict(small)
    out["events"] = np.array(small["events"], dtype=np.int64).reshape(-1, 4)
    out["resizes"] = np.array(small["resizes"], dtype=np.int64).reshape(-1, 3)
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _gone(pid: str) -> bool:
    """Whether ``pid`` (a record name's process id) names another process, now dead."""
    return pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid))


def recover_logs(out_dir: str | Path, robot_id: int | None = None) -> list[Path]:
    """Write the log of every dead process whose live record is in ``out_dir`` (of robot
    ``robot_id``, or of every robot) and remove its live files; returns the logs written.
    The log is ``robot-<id>.npz``, or ``robot-<id>.killed-<pid>.npz`` if that exists
    already; a record without its JSON (killed before its first period), or still being
    created (``.part``, :func:`new_steps`), is removed."""
    written = []
    for rec in sorted(Path(out_dir).glob(f"robot-{'*' if robot_id is None else robot_id}"
                                         ".live-*.npy")):
        rid, pid = rec.name[len("robot-"):-len(".npy")].split(".live-")
        if not (rid.isdigit() and _gone(pid)):
            continue
        side = rec.with_suffix(".json")
        try:
            small = json.loads(side.read_text())
            rows = np.load(rec, mmap_mode="r")
        except (OSError, ValueError):
            rec.unlink(missing_ok=True)
            side.unlink(missing_ok=True)
            continue
        ran = np.flatnonzero(np.isfinite(rows["estimate"]).any(axis=(1, 2)))
        last = int(ran[-1]) if ran.size else -1
        small["gave_up"] = (f"robot {rid}: process {pid} ended without writing its log "
                            f"(killed or crashed) after step {last}; recovered from its "
                            "live record")
        path = Path(out_dir) / f"robot-{rid}.npz"
        if path.exists():
            path = path.with_name(f"robot-{rid}.killed-{pid}.npz")
        np.savez(path, **{name: np.asarray(rows[name]) for name in STEP_FIELDS},
                 latency=np.zeros(0), max_rss=np.nan, **npz_fields(small))
        del rows
        rec.unlink()
        side.unlink()
        written.append(path)
    for part in Path(out_dir).glob(f"robot-{'*' if robot_id is None else robot_id}"
                                   ".live-*.npy.part"):   # killed while creating its record
        if _gone(part.name[:-len(".npy.part")].rsplit(".live-", 1)[-1]):
            part.unlink(missing_ok=True)
    return written
