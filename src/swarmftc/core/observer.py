"""One robot's control period: residual (eq. 14), control (eq. 12), observer (eq. 6).

:func:`robot_step` updates one observer row;
:func:`~swarmftc.core.period.observer_period` calls it for every row of the team simulator
and for the own row of a :class:`~swarmftc.robot.RobotNode`, so one robot, a team and a
batch run the same compiled code. The team simulator's threaded build (large teams) runs
:func:`robot_step_in_passes`, the same equations (the same one-line functions) in another
loop order with the same bits, which the golden digests hold; the SIMD lanes,
:mod:`swarmftc.sim.lanes`, are a second copy held equal by tests. The plant (eq. 1) is
:mod:`swarmftc.plants`.

Coordinates (MATH.md): robot i keeps ``yh[i, k]`` (estimate of ``y_k = x_k - int u_k``),
``ui[i, k]`` (integral of its estimate of ``u_k``) and ``U_i`` (integral of its applied
input); its position estimate is ``xh[i, k] = yh[i, k] + ui[i, k]``. Units: m, s, m/s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def robot_step(heard, slot, col, track, active, obs, xd, xd_dot, team, acc, cnt,
               scale):  # pragma: no cover - compiled
    """Advance one observer by one period ``team.dt``: eq. 14, eq. 12 and eq. 6.

    heard: the rows it reads (:class:`~swarmftc.core.records.Heard`). slot: its row there
    and in the observer state ``obs`` (:class:`~swarmftc.core.records.Observers`: reads
    ``meas[slot]``, NaN for no measurement this period; updates ``U[slot]``,
    ``ui[slot]``; writes ``yh_next[slot]``,
    ``rn[slot]`` and ``u[slot]``, the command ``u_hat[slot, col]``, zero if not
    ``active``). col: its roster position. track (m,)
    bool: its roster. xd, xd_dot (m, n): desired positions ``J^-1 sigma_d`` of its roster
    (m) and their rates (m/s). team: gains ``ko``, ``kc``, period ``dt`` and the command
    limit ``u_max`` (m/s; every command, eq. 12, is scaled to at most that norm, the same
    rule for every robot's estimate, so that ``u_hat`` stays exact). acc (m, n) and
    cnt (m,) are scratch; scale (m,): each command's factor, written here under a limit
    and all ones without one (a factor of 1 changes no bit). Components off the roster are
    computed but unused.

    It runs robot by robot (:func:`_robots_one_by_one`: few short loops, for small rows);
    :func:`robot_step_in_passes` computes the same bits in passes (the golden digests and
    ``test_robot_step_in_passes_has_the_bits_of_robot_step`` hold them).
    """
    _sums_and_factors(heard, slot, track, obs, xd, xd_dot, team, acc, cnt, scale, False)
    _robots_one_by_one(heard.yh[slot], slot, col, track, active, obs, xd, xd_dot, team, acc,
                       cnt, scale)


@njit(cache=True, inline="always")
def robot_step_in_passes(heard, slot, col, track, active, obs, xd, xd_dot, team, acc, cnt,
                         scale):  # pragma: no cover - compiled
    """:func:`robot_step` with each equation one pass over the whole row
    (:func:`_robots_in_passes`: loops that vectorise), for large rows (the team
    simulator's threaded build); the same bits."""
    _sums_and_factors(heard, slot, track, obs, xd, xd_dot, team, acc, cnt, scale, True)
    _robots_in_passes(heard.yh[slot], slot, col, track, active, obs, xd, xd_dot, team, acc,
                      cnt, scale)


@njit(cache=True, inline="always")
def _sums_and_factors(heard, slot, track, obs, xd, xd_dot, team, acc, cnt, scale,
                      streams):  # pragma: no cover - compiled
    """Eq. 14's neighbour sums into ``acc`` and their counts into ``cnt``, and under a
    command limit each robot's factor into ``scale`` (as :func:`robot_step`). Messages that
    carry every component are added as whole rows: with ``streams`` (a constant at each
    call site: True for large rows) up to three per pass (:func:`_add_rows`), else one at
    a time (small rows, where the grouping cost more than it saved); the same bits."""
    # record fields first, before any branch (see observer_period on reference counts)
    yh, sends, nbr_rows, nbr_cols = heard.yh, heard.sends, heard.rows, heard.cols
    lo, hi = heard.ptr[slot], heard.ptr[slot + 1]
    row = slot
    kc, u_max = team.kc, team.u_max
    limiting = u_max < np.inf   # a command limit every observer applies to every robot
    ui = obs.ui[slot]
    m = yh.shape[1]
    n = yh.shape[2]
    # eq. 14, neighbour part: sum_j yh[j, k] and the count of heard in-neighbours carrying k
    first = True
    mn = m * n
    acc_flat = acc.reshape(mn)
    ja = jb = -1   # up to two rows that carry every component, not added yet
    for jj in range(lo, hi):
        if not track[nbr_cols[jj]]:
            continue
        j = nbr_rows[jj]
        if carries_all(sends[j]):   # every component: rows as streams, three per pass
            if not streams:   # one at a time (w = 1 for all: the same bits as below)
                row_flat = yh[j].reshape(mn)
                if first:
                    for q in range(mn):
                        acc_flat[q] = row_flat[q]
                    for k in range(m):
                        cnt[k] = 1.0
                    first = False
                else:
                    for q in range(mn):
                        acc_flat[q] += row_flat[q]
                    for k in range(m):
                        cnt[k] += 1.0
            elif ja < 0:
                ja = j
            elif jb < 0:
                jb = j
            else:
                _add_rows(acc_flat, cnt, yh, ja, jb, j, first)
                first = False
                ja = jb = -1
            continue
        if ja >= 0:   # the rows before this one first: the same order of sums
            _add_rows(acc_flat, cnt, yh, ja, jb, -1, first)
            first = False
            ja = jb = -1
        if first:
            for k in range(m):
                w = 1.0 if sends[j, k] else 0.0
                cnt[k] = w
                for a in range(n):
                    acc[k, a] = w * yh[j, k, a]
            first = False
            continue
        for k in range(m):
            w = 1.0 if sends[j, k] else 0.0
            cnt[k] += w
            for a in range(n):
                acc[k, a] += w * yh[j, k, a]
    if ja >= 0:
        _add_rows(acc_flat, cnt, yh, ja, jb, -1, first)
        first = False
    if first:  # no heard in-neighbour
        acc[:, :] = 0.0
        cnt[:] = 0.0
    if limiting:  # each robot's command factor (all ones, never written, without a limit)
        for k in range(m):
            scale[k] = _command_scale(yh[row, k], ui[k], xd[k], xd_dot[k], kc, u_max)


@njit(cache=True, inline="always")
def _add_rows(acc_flat, cnt, yh, ja, jb, jc, first):  # pragma: no cover - compiled
    """Add the messages ``yh[ja]``, ``yh[jb]``, ``yh[jc]`` (rows that carry every
    component; ``jb``, ``jc`` -1 for none) to the neighbour sum ``acc_flat`` (m n,) in one
    pass, or start it with them (``first``), and their number to the counts ``cnt`` (m,):
    ``((acc + y_a) + y_b) + y_c`` per value, the bits of adding them one at a time, read as
    up to three streams at once (more of the memory's parallelism than one)."""
    m, n = yh.shape[1], yh.shape[2]
    mn = m * n
    ya = yh[ja].reshape(mn)
    rows = 1.0
    if jb < 0:
        if first:
            for q in range(mn):
                acc_flat[q] = ya[q]
        else:
            for q in range(mn):
                acc_flat[q] += ya[q]
    elif jc < 0:
        rows = 2.0
        yb = yh[jb].reshape(mn)
        if first:
            for q in range(mn):
                acc_flat[q] = ya[q] + yb[q]
        else:
            for q in range(mn):
                acc_flat[q] = (acc_flat[q] + ya[q]) + yb[q]
    else:
        rows = 3.0
        yb, yc = yh[jb].reshape(mn), yh[jc].reshape(mn)
        if first:
            for q in range(mn):
                acc_flat[q] = (ya[q] + yb[q]) + yc[q]
        else:
            for q in range(mn):
                acc_flat[q] = ((acc_flat[q] + ya[q]) + yb[q]) + yc[q]
    if first:
        for k in range(m):
            cnt[k] = rows
    else:
        for k in range(m):
            cnt[k] += rows


@njit(cache=True, inline="always")
def _residual(acc, c, own):  # pragma: no cover - compiled
    """Eq. 14's neighbour part on one axis: ``sum_j yh[j, k] - c yh[i, k]`` from the sum
    ``acc`` of the ``c`` heard messages carrying k and the own estimate ``own`` (m)."""
    return acc - c * own


@njit(cache=True, inline="always")
def _measured(r, meas, U, own):  # pragma: no cover - compiled
    """Eq. 14's measurement term delta_ik on the own component, one axis: ``r`` plus
    ``x_meas_i - U_i - yh[i, i]`` (m)."""
    return r + (meas - U - own)


@njit(cache=True, inline="always")
def _euler(own, dtko, r):  # pragma: no cover - compiled
    """Eq. 6 on one axis (y coordinates, Euler): the next estimate ``own + dt k_o r`` (m)
    from the estimate ``own`` (m) and its residual ``r`` (m)."""
    return own + dtko * r


@njit(cache=True, inline="always")
def _robots_one_by_one(own, slot, col, track, active, obs, xd, xd_dot, team, acc, cnt,
                       scale):  # pragma: no cover - compiled
    """:func:`robot_step`'s robot pass: each robot with all its work (few short loops).
    own (m, n): the observer's estimate row; the rest as there."""
    meas, U, ui, u = obs.meas[slot], obs.U[slot], obs.ui[slot], obs.u[slot]
    yh_out, r_norm = obs.yh_next[slot], obs.rn[slot]
    kc, dt, dtko = team.kc, team.dt, team.dt * team.ko
    m, n = own.shape
    self_col = col
    # own component first: eq. 14's measurement term; a NaN measurement is none this
    # period (a realtime robot whose plant's message has not come: reusing an old one
    # would reuse its noise, which the residual model takes as independent per period),
    # and the own component then takes its neighbours' part
    measured = meas[0] == meas[0]
    sq = 0.0
    f = scale[self_col]  # a local: ui's stores below could alias scale for the compiler
    for a in range(n):
        y = own[self_col, a]
        r = _residual(acc[self_col, a], cnt[self_col], y)
        if measured:
            r = _measured(r, meas[a], U[a], y)
        uh = f * command(xd_dot[self_col, a], kc, xd[self_col, a], y + ui[self_col, a])
        yh_out[self_col, a] = _euler(y, dtko, r)
        ui[self_col, a] += dt * uh
        sq += r * r
        u[a] = uh if active else 0.0
        U[a] += dt * u[a]
    r_norm[self_col] = math.sqrt(sq)
    for k in range(m):
        if k == self_col:
            continue
        sq = 0.0
        f, c = scale[k], cnt[k]
        for a in range(n):
            y = own[k, a]
            r = _residual(acc[k, a], c, y)
            uh = f * command(xd_dot[k, a], kc, xd[k, a], y + ui[k, a])   # eq. 12
            yh_out[k, a] = _euler(y, dtko, r)
            ui[k, a] += dt * uh
            sq += r * r
        r_norm[k] = math.sqrt(sq) if track[k] else np.nan


@njit(cache=True, inline="always")
def _robots_in_passes(own, slot, col, track, active, obs, xd, xd_dot, team, acc, cnt,
                      scale):  # pragma: no cover - compiled
    """:func:`robot_step`'s robot pass for a large row: each equation one pass over the
    row, without branches where the row allows (a plain loop over ``m n`` values
    vectorises), with the bits of :func:`_robots_one_by_one`. The residuals replace the
    sums in ``acc``, their squared norms the counts in ``cnt``."""
    meas, U, ui, u = obs.meas[slot], obs.U[slot], obs.ui[slot], obs.u[slot]
    yh_out, r_norm = obs.yh_next[slot], obs.rn[slot]
    kc, dt, dtko = team.kc, team.dt, team.dt * team.ko
    limiting = team.u_max < np.inf
    m, n = own.shape
    mn = m * n
    self_col = col
    uniform = True   # one count for every robot (the usual case): one flat pass
    for k in range(m):
        uniform &= cnt[k] == cnt[0]
    own_flat, ui_flat, acc_flat = own.reshape(mn), ui.reshape(mn), acc.reshape(mn)
    xd_flat, rate_flat, out_flat = xd.reshape(mn), xd_dot.reshape(mn), yh_out.reshape(mn)
    if uniform:   # eq. 14
        c = cnt[0]
        for q in range(mn):
            acc_flat[q] = _residual(acc_flat[q], c, own_flat[q])
    else:
        for k in range(m):
            c = cnt[k]
            for a in range(n):
                acc[k, a] = _residual(acc[k, a], c, own[k, a])
    if meas[0] == meas[0]:   # the own component's measurement term (as one by one)
        for a in range(n):
            acc[self_col, a] = _measured(acc[self_col, a], meas[a], U[a], own[self_col, a])
    for q in range(mn):                                    # eq. 6 (y coordinates, Euler)
        out_flat[q] = _euler(own_flat[q], dtko, acc_flat[q])
    # eq. 12: the own robot's command is its input, from the integrals before this period's
    f = scale[self_col]
    for a in range(n):
        uh = f * command(xd_dot[self_col, a], kc, xd[self_col, a],
                         own[self_col, a] + ui[self_col, a])
        u[a] = uh if active else 0.0
        U[a] += dt * u[a]
    if limiting:
        for k in range(m):
            f = scale[k]
            for a in range(n):
                ui[k, a] += dt * (f * command(xd_dot[k, a], kc, xd[k, a], own[k, a]
                                              + ui[k, a]))
    else:   # every factor 1: f * x is x
        for q in range(mn):
            ui_flat[q] += dt * command(rate_flat[q], kc, xd_flat[q], own_flat[q] + ui_flat[q])
    # the residual norms, axis by axis (the same sums: 0 + r0^2 + r1^2 ...); NaN off the
    # roster
    sq = cnt
    for k in range(m):
        sq[k] = 0.0
    for a in range(n):
        for k in range(m):
            sq[k] += acc[k, a] * acc[k, a]
    for k in range(m):
        r_norm[k] = math.sqrt(sq[k]) if track[k] else np.nan


@njit(cache=True, inline="always")
def carries_all(sends):  # pragma: no cover - compiled
    """True if a message's ``sends`` (m,) bool carries every component (a reduction
    without an early exit: it vectorises)."""
    every = True
    for k in range(sends.shape[0]):
        every &= sends[k]
    return every


@njit(cache=True, inline="always")
def _command_scale(yh, ui, xd, xd_dot, kc, u_max):  # pragma: no cover - compiled
    """The factor that brings one robot's eq. 12 command (n,) to norm ``u_max`` if it is
    above (else 1): its estimate ``yh + ui`` (n,) and desired position and rate (n,)."""
    sq = 0.0
    for a in range(yh.shape[0]):
        uh = command(xd_dot[a], kc, xd[a], yh[a] + ui[a])
        sq += uh * uh
    return limit_factor(sq, u_max)


@njit(cache=True, inline="always")
def command(rate, kc, xd, y):  # pragma: no cover - compiled
    """Eq. 12 on one axis, the one spelling every loop uses: ``rate + k_c (xd - y)``
    (m/s) for the desired position ``xd`` (m) and rate ``rate`` (m/s) and the estimate
    with its control integral ``y = yh + ui`` (m)."""
    return rate + kc * (xd - y)


@njit(cache=True, inline="always")
def limit_factor(sq, u_max):  # pragma: no cover - compiled
    """The factor that brings a command of squared norm ``sq`` (m^2/s^2) to norm ``u_max``
    (m/s) if it is above, else 1."""
    norm = math.sqrt(sq)
    return u_max / norm if norm > u_max else 1.0


@njit(cache=True, inline="always")
def excluded_by_neighbours(heard, slot, track, self_col):  # pragma: no cover - compiled
    """True if a heard in-neighbour's message (:class:`~swarmftc.core.records.Heard`) no
    longer carries this robot: the team has excluded it (it then leaves: no input, its
    fault alone moves it)."""
    rows, cols, sends = heard.rows, heard.cols, heard.sends
    for jj in range(heard.ptr[slot], heard.ptr[slot + 1]):
        if track[cols[jj]] and not sends[rows[jj], self_col]:
            return True
    return False
