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

from .fdi import grace_decisions, isolation_events, register_isolation, threshold_row
from .observer import excluded_by_neighbours, robot_step


@njit(cache=True, inline="always")
def desired_positions(s, team, plans, scr):  # pragma: no cover - compiled
    """Desired positions ``xd = J^-1 sigma_d`` of every plan's roster at step ``s`` into
    ``scr.xd`` (P, m, n) and their rate into ``scr.xd_dot`` (m, n) (eq. 10-12)."""
    off = plans.offsets
    for v in range(off.shape[0]):
        for k in range(off.shape[1]):
            for a in range(off.shape[2]):
                scr.xd[v, k, a] = team.centroid[s, a] + off[v, k, a]
    for k in range(off.shape[1]):
        for a in range(off.shape[2]):
            scr.xd_dot[k, a] = team.centroid_rate[s, a]


@njit(cache=True, inline="always")
def observer_period(s, slot, col, inbox, obs, ros, fdi, plans, team, scr, t,
                    decide):  # pragma: no cover - compiled
    """Observer ``slot`` (roster position ``col``) runs period ``s`` on what it heard.

    Records as in :mod:`swarmftc.core.records`, each observer's rows at ``slot``; ``t``:
    the scratch row of this thread. In order: a heard roster without this robot means the
    team has excluded it (``ros.out``); eq. 14, 12 and 6 (:func:`robot_step`); thresholds
    into ``scr.mu[t]``; and, if ``decide``, the isolation test (eq. 25) and its schedule
    (eq. 29, grace). Grace decisions run when one may be due (``fdi.due[1] == s``, or an
    isolation this period); a period that does not decide postpones a due one by a period.
    Outputs for the caller's bookkeeping: ``scr.n_iso[slot]`` isolated robots in
    ``scr.iso[slot]``, ``scr.n_clr[slot]`` cleared ones in ``scr.clr[slot]``, and
    ``scr.due[slot]``, the earliest resize this period scheduled (-1: none).
    """
    track = ros.track[slot]
    if not ros.out[slot] and excluded_by_neighbours(inbox, track, col):
        ros.out[slot] = True
    pid = ros.pid[slot]
    robot_step(inbox, slot, col, track, not ros.out[slot], obs, scr.xd[pid], scr.xd_dot, team,
               scr.acc[t], scr.cnt[t])
    mu = scr.mu[t]
    threshold_row(ros.steady[slot], plans.decay[pid], s, col, ros.hold[slot],
                  ros.hold_until[slot], mu)
    suspect, resize_at, decide_at = fdi.suspect[slot], fdi.resize_at[slot], \
        fdi.decide_at[slot]
    count = 0
    if decide and not ros.out[slot]:  # a robot that has left the team makes no decisions
        count = isolation_events(obs.rn[slot], mu, track, suspect, fdi.cond_prev[slot],
                                 scr.iso[slot])
    earliest = -1
    for c in range(count):
        due = register_isolation(col, scr.iso[slot, c], s, suspect, resize_at,
                                 team.delay_steps, decide_at, team.grace_steps)
        if due >= 0 and (earliest < 0 or due < earliest):
            earliest = due
    cleared = 0
    if not decide:
        for k in range(decide_at.shape[0]):
            if decide_at[k] == s:
                decide_at[k] = s + 1
    elif team.grace_steps >= 0 and (count > 0 or fdi.due[1] == s):
        cleared, due = grace_decisions(s, obs.rn[slot], mu, suspect, decide_at, resize_at,
                                       team.delay_steps, scr.clr[slot])
        if due >= 0 and (earliest < 0 or due < earliest):
            earliest = due
    scr.n_iso[slot] = count
    scr.n_clr[slot] = cleared
    scr.due[slot] = earliest
