"""Detection and isolation (eq. 25) and the resize schedule it starts (eq. 29).

Observer i *isolates* robot l at a step where ``||r[i, l]|| > mu[i, l]`` while every other
residual of i is at or under its threshold; robots i already suspects are left out of that
"every other", so several faults are isolated one by one (Remark 3.1). An isolation event
is the first step of such a run. The first isolation of l makes i suspect l and, for
``l != i``, schedules i's resize (dropping l) ``Delta_d_max`` later, unless a teammate's
message has already brought an earlier one (:mod:`swarmftc.core.agreement`); with the ``grace``
strategy it first waits the grace time and clears l if its residual is back under the
threshold. A robot never drops
itself: it mostly learns of its own fault from the others. A robot that hears a roster
without itself has been excluded: it leaves (no input, no more FDI decisions) but keeps
sending, since teammates that have not resized yet still listen to it.
"""

from __future__ import annotations

from numba import njit

from .envelope import add_decay_row


@njit(cache=True, inline="always")
def isolation_events(r_norm, mu, track, suspect, cond_prev, out):  # pragma: no cover
    """Isolation events of one observer at one step.

    r_norm, mu (m,): residual norms and thresholds; track, suspect, cond_prev (m,) bool
    (cond_prev is updated). Writes the isolated roster positions to ``out`` and returns
    how many.
    """
    m = r_norm.shape[0]
    exceeding = 0
    anything = False  # a residual over its threshold now, or a condition that held before
    for k in range(m):   # without branches (it vectorises)
        over = track[k] & (r_norm[k] > mu[k])
        exceeding += over & (not suspect[k])
        anything |= over | cond_prev[k]
    if not anything:  # the common case: every condition stays false
        return 0
    count = 0
    for l in range(m):
        cond = False
        if track[l] and r_norm[l] > mu[l]:
            others = exceeding if suspect[l] else exceeding - 1
            cond = others == 0
        if cond and not cond_prev[l]:
            out[count] = l
            count += 1
        cond_prev[l] = cond
    return count


@njit(cache=True, inline="always")
def threshold_row(steady, table, base, start, factor, step, row, hold, hold_until,
                  out):  # pragma: no cover
    """Thresholds (m,) of the observer at roster position ``row`` at ``step`` into ``out``.

    steady (m,) is its own row of its roster's steady thresholds; table, base, start and
    factor its roster's decaying term (:func:`~swarmftc.core.envelope.decay_at`, factor the
    tail's value at this step). After a resize the observer keeps the larger of these and
    its previous thresholds ``hold`` (m,) until ``hold_until``, while its residuals still
    carry the previous graph's covariance.
    """
    add_decay_row(table, base, start, factor, step, row, steady, out)
    if step < hold_until:
        for k in range(out.shape[0]):
            if hold[k] > out[k]:
                out[k] = hold[k]


@njit(cache=True, inline="always")
def register_isolation(self_col, l, step, suspect, resize_at, delay_steps, decide_at,
                       grace_steps):  # pragma: no cover
    """Record an isolation of ``l`` at ``step``; returns the resize step it schedules or -1.

    With a grace time (``grace_steps >= 0``) the resize is not scheduled yet: the decision
    is taken ``grace_steps`` later by :func:`grace_decisions`.
    """
    if suspect[l]:
        return -1
    suspect[l] = True
    if l == self_col:
        return -1
    if grace_steps >= 0:
        decide_at[l] = step + grace_steps
        return -1
    return _schedule_drop(resize_at, l, step + delay_steps)


@njit(cache=True, inline="always")
def _schedule_drop(resize_at, l, at):  # pragma: no cover
    """Schedule the drop of ``l`` at step ``at`` unless an earlier one is scheduled (one a
    teammate's message brought: :mod:`swarmftc.core.agreement`); returns the step."""
    if resize_at[l] < 0 or at < resize_at[l]:
        resize_at[l] = at
    return resize_at[l]


@njit(cache=True, inline="always")
def grace_decisions(step, r_norm, mu, suspect, decide_at, resize_at, delay_steps,
                    out):  # pragma: no cover
    """End of a grace time (Section 4): a robot whose residual is back under its threshold
    is cleared (written to ``out``); one still over it is excluded ``Delta_d_max`` later.
    Returns (number cleared, earliest resize scheduled or -1)."""
    cleared = 0
    earliest = -1
    for l in range(r_norm.shape[0]):
        if decide_at[l] != step:
            continue
        decide_at[l] = -1
        if r_norm[l] > mu[l]:
            at = _schedule_drop(resize_at, l, step + delay_steps)
            if earliest < 0 or at < earliest:
                earliest = at
        else:
            suspect[l] = False
            out[cleared] = l
            cleared += 1
    return cleared, earliest
