"""Bookkeeping shared by the compiled team loops (per-trial and SIMD lanes)."""

from __future__ import annotations

import numpy as np
from numba import njit

ISOLATED, CLEARED = 0, 1  # kinds of FDI event


@njit(cache=True, inline="always")
def record_event(ev, e, step, observer, robot, kind):  # pragma: no cover - compiled
    """Write event row ``e`` of ``ev`` (E, 4) as (step, observer, robot, kind) (roster
    positions); returns the next free row."""
    ev[e, 0] = step
    ev[e, 1] = observer
    ev[e, 2] = robot
    ev[e, 3] = kind
    return e + 1


@njit(cache=True, inline="always")
def release_rosters(pending, sent):  # pragma: no cover - compiled
    """Resizes scheduled this step reach the messages: ``sent[i, l] = False`` for every
    (observer, robot) row of ``pending`` (P, 2), which is emptied (-1: unused)."""
    for p in range(pending.shape[0]):
        if pending[p, 0] < 0:
            break
        sent[pending[p, 0], pending[p, 1]] = False
        pending[p, 0] = -1


@njit(cache=True, inline="always")
def next_decision(decide_at, step):  # pragma: no cover - compiled
    """The earliest grace decision after ``step`` in ``decide_at`` (m, m), or the largest
    int64 if none is due."""
    due = np.iinfo(np.int64).max
    for i in range(decide_at.shape[0]):
        for k in range(decide_at.shape[1]):
            if step < decide_at[i, k] < due:
                due = decide_at[i, k]
    return due


@njit(cache=True, inline="always")
def sample_row(step, every, last, count):  # pragma: no cover - compiled
    """Recorder row of ``step`` (samples at ``0, every, 2 every, ...`` and the last step;
    ``count`` rows), or -1 if the step is not recorded."""
    if step % every == 0:
        return step // every
    if step == last:
        return count - 1
    return -1
