"""One control period, in the order every backend runs it (MATH.md, "One control period").

A period of the team is: measure (the plant's positions plus noise), desired positions of
every roster in use (:func:`desired_positions`), then for each observer
:func:`observer_period` (leave if excluded; eq. 14/12/6; thresholds; eq. 25 isolation and
its schedule; grace decisions), then the events, the plant step and the rosters that reach
the messages. The team simulator (:func:`~swarmftc.sim.engine.run_team`) runs it over
observer rows, :class:`~swarmftc.robot.RobotNode` for its own row (a team of one slot),
each with the same functions below; the SIMD lanes (:mod:`swarmftc.sim.lanes`) are the one
second copy, kept for speed and held equal by tests.
"""

from __future__ import annotations

from numba import njit

from .envelope import tail_factor
from .fdi import grace_decisions, isolation_events, register_isolation, threshold_row
from .observer import excluded_by_neighbours, robot_step
from .sequential import restart_test, sequential_row


@njit(cache=True, inline="always")
def desired_positions(s, team, plans, scr):  # pragma: no cover - compiled
    """Desired positions ``xd = J^-1 sigma_d`` of every plan's roster at step ``s`` into
    ``scr.xd`` (P, m, n) and their rate into ``scr.xd_dot`` (m, n) (eq. 10-12)."""
    off, xd, xd_dot = plans.offsets, scr.xd, scr.xd_dot  # fields first (observer_period)
    cen, rate = team.centroid, team.centroid_rate
    for v in range(off.shape[0]):
        for k in range(off.shape[1]):
            for a in range(off.shape[2]):
                xd[v, k, a] = cen[s, a] + off[v, k, a]
    for k in range(off.shape[1]):
        for a in range(off.shape[2]):
            xd_dot[k, a] = rate[s, a]


@njit(cache=True, inline="always")
def observer_period(s, slot, col, heard, obs, ros, fdi, plans, team, scr, t,
                    decide):  # pragma: no cover - compiled
    """Observer ``slot`` (roster position ``col``) runs period ``s`` on what it heard;
    returns True if its FDI schedule has something to do this period, which the caller
    then does at once with :func:`observer_schedule` (the same arguments less ``heard``).

    Records as in :mod:`swarmftc.core.records`, each observer's rows at ``slot``; ``t``:
    the scratch row of this thread. In order: a heard roster without this robot means the
    team has excluded it (``ros.out``); eq. 14, 12 and 6 (:func:`robot_step`); thresholds
    into ``scr.mu[t]``; and, if ``decide``, the isolation test (eq. 25): ``scr.n_iso[slot]``
    isolated robots in ``scr.iso[slot]``. There is a schedule to change after an isolation,
    when a grace decision may be due (``fdi.due[1] == s``) or in a period that does not
    decide.
    """
    # Every record field is read here, before the first branch: numba counts references to
    # each array of a record passed into an inlined function, and cancels those counts only
    # within one straight block (read after a branch, they cost two atomic operations per
    # array and call: about 0.5 us per observer and period). The rare schedule work is
    # therefore the caller's second call, not a branch here.
    track, out, pid = ros.track[slot], ros.out, ros.pid[slot]
    steady, hold, hold_until = ros.steady[slot], ros.hold[slot], ros.hold_until[slot]
    suspect, cond_prev = fdi.suspect[slot], fdi.cond_prev[slot]
    grace_due = fdi.due[1] == s
    first, count = plans.table_rows[pid, 0], plans.table_rows[pid, 1]
    table, base, rate, span = (plans.decay[first:first + count], plans.tail_base[pid],
                               plans.tail_rate[pid], plans.tail_span[pid])
    rn, mu = obs.rn[slot], scr.mu[t]
    iso, n_iso, n_clr, due_out = scr.iso[slot], scr.n_iso, scr.n_clr, scr.due
    sequential = plans.det_kind > 0
    stat, limit = fdi.seq_stat[slot], fdi.seq_limit[slot]
    gone = out[slot] | excluded_by_neighbours(heard, slot, track, col)
    out[slot] = gone
    robot_step(heard, slot, col, track, not gone, obs, scr.xd[pid], scr.xd_dot, team,
               scr.acc[t], scr.cnt[t], scr.scale[t])
    start = span[0]
    factor = tail_factor(rate, start, span[1], s)
    threshold_row(steady, table, base, start, factor, s, col, hold, hold_until, mu)
    armed = False
    if sequential:  # the sequential tests (core.sequential), thresholds until armed
        armed = sequential_row(s, slot, col, heard.yh[slot], obs.yh_next[slot], track, fdi,
                               plans, pid, team, scr.acc[t])
    count = 0
    if decide and not gone:  # a robot that has left the team makes no decisions
        value, bound = (stat, limit) if armed else (rn, mu)
        count = isolation_events(value, bound, track, suspect, cond_prev, iso)
    n_iso[slot] = count
    n_clr[slot] = 0
    due_out[slot] = -1
    return count > 0 or grace_due or not decide


@njit(cache=True)
def observer_schedule(s, slot, col, obs, fdi, scr, team, t,
                      decide):  # pragma: no cover - compiled
    """The rest of :func:`observer_period` when it returned True: register this period's
    isolations (eq. 29: a resize ``Delta_d_max`` later, or first a grace time), take the
    grace decisions due (Section 4) or, in a period that does not decide, postpone them by
    a period. Writes ``scr.n_clr[slot]`` cleared robots in ``scr.clr[slot]`` and
    ``scr.due[slot]``, the earliest resize scheduled (-1: none)."""
    suspect, resize_at, decide_at = fdi.suspect[slot], fdi.resize_at[slot], fdi.decide_at[slot]
    rn, mu, iso, clr = obs.rn[slot], scr.mu[t], scr.iso[slot], scr.clr[slot]
    delay_steps, grace_steps = team.delay_steps, team.grace_steps
    earliest = -1
    testing = fdi.seq_stat.shape[1] > 0 and s >= fdi.seq_arm_at[slot]
    for c in range(scr.n_iso[slot]):
        if testing and not suspect[iso[c]]:   # a first isolation by a sequential test:
            restart_test(fdi, slot, iso[c])    # it starts again (for grace decisions)
        due = register_isolation(col, iso[c], s, suspect, resize_at, delay_steps, decide_at,
                                 grace_steps)
        if due >= 0 and (earliest < 0 or due < earliest):
            earliest = due
    if not decide:
        for k in range(decide_at.shape[0]):
            if decide_at[k] == s:
                decide_at[k] = s + 1
    elif grace_steps >= 0:
        if testing:   # a sequential test decides, on its short lags (tested every period:
            rn, mu = fdi.seq_held[slot, :, 0], fdi.seq_limit[slot]   # is it still there?)
        cleared, due = grace_decisions(s, rn, mu, suspect, decide_at, resize_at, delay_steps,
                                       clr)
        if testing:   # a cleared robot's test starts again: the fault that stopped left a
            for c in range(cleared):   # step in its innovations, not a change to come
                restart_test(fdi, slot, clr[c])
        scr.n_clr[slot] = cleared
        if due >= 0 and (earliest < 0 or due < earliest):
            earliest = due
    scr.due[slot] = earliest
