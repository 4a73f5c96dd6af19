"""Batches as SIMD lanes: blocks of up to :data:`LANES` trials, the trial axis innermost.

:func:`run_blocks` is a second compiled path for batches of trials of one (small) team.
Per trial it performs the operations of :func:`~swarmftc.sim.engine.run_team` (that is,
of :func:`~swarmftc.core.observer.robot_step`, :func:`~swarmftc.core.fdi.threshold_row`,
for ``fdi.test = "cusum" | "glr"`` :func:`~swarmftc.core.sequential.sequential_row`
(:mod:`swarmftc.sim.lanes_sequential`), and
:func:`~swarmftc.core.observer.apply_input`) in the same order, on arrays whose last
axis is the trial's lane, so the compiler runs several trials per vector instruction and
each trial's numbers are those of the trial run alone (``tests/test_batch.py`` holds them
equal). Detection, isolation, grace decisions and resize scheduling are rare and
branchy: they call the very kernels of :mod:`swarmftc.core.fdi` on one lane's views.

Measurement noise is drawn inside the loop (:func:`~swarmftc.core.normals.normal`, the
draws :class:`~swarmftc.sim.plant.PlantInputs` makes); fault effects come in per chunk for
the few robots a trial's faults touch (a unicycle's wheel effects, per robot). The plant is
the one stepped inline (``Team.model``): single integrators, vectorised over the lanes, or
unicycles through :func:`~swarmftc.plants.unicycle.advance_unicycle`, lane by lane, under
the command limit that keeps their wheels unclipped (each command's factor, as in
:func:`~swarmftc.core.observer.robot_step`). Every block of lanes is at one step; a block stops
when one of its lanes has a resize due (applied in Python, as for single trials) or a
full event buffer.

Layout of a block: the records of :mod:`swarmftc.core.records` with the lane axis last
for the per-robot state, x, U, u, meas (m, n, L); heading, clipped (m, L); yh, yh_next, ui
(m, m, n, L); rn, track, sent, steady, hold, suspect, cond_prev, resize_at, decide_at
(m, m, L) as [observer, robot]; out, pid, hold_until (m, L); the sequential tests' state
as :mod:`~swarmftc.sim.lanes_sequential` lays it out; and lane first for each
trial's own rows,
``Rosters.pending`` (L, P, 2), ``Schedule.due`` (L, 2), the recording (L, R, ...) and the
events (L, E, 4), (L, 1). A batch holds G blocks, block first.

Why a second copy of the period: the per-trial loop runs one observer at a time over a
trial's arrays, which cannot be vectorised across trials; here every arithmetic loop runs
innermost over the lanes (about 10x the trials per second of the per-trial loop for the
paper's 5 robots). ``tests/test_batch.py`` and ``tests/test_golden.py`` hold the two equal,
bit for bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from ..core.envelope import tail_factor
from ..core.fdi import grace_decisions, isolation_events, register_isolation
from ..core.links import delivered
from ..core.normals import fill_lane_normals, step_key
from ..core.observer import command, limit_factor
from ..core.records import (
    Observers,
    PlantState,
    Rosters,
    Schedule,
    Sequential,
    new_schedule,
    take,
)
from ..core.sequential import record_statistics
from ..plants.inline import UNICYCLE
from ..plants.unicycle import advance_unicycle, start_headings
from .events import (
    CLEARED,
    ISOLATED,
    next_decision,
    record_event,
    release_rosters,
    sample_row,
)
from .lanes_sequential import lane_detector, lane_scratch, restart_lane, sequential_lanes

LANES = 64  # trials per block, at most: longer lane loops, fewer of them (a multiple of 8)


def lanes_for(trials: int, threads: int) -> int:
    """Lanes per block for a batch: blocks of at most :data:`LANES` trials, at least one
    per thread while the batch allows, in multiples of 8, with the least padding."""
    blocks = max(-(-trials // LANES), min(threads, -(-trials // 8)))
    return 8 * -(-trials // (8 * blocks))


class LaneInputs(NamedTuple):
    """Each lane's own inputs, (G, L, ...) blocks first: seeds (G, L) (noise, lost
    messages); fpos (G, L, F) roster positions with faults (-1: none); egrp (G, L): the
    lane's row of :class:`Effects`; wheel_gain, wheel_bias (G, L, K, m, 2): a unicycle's
    wheels' fault effects at each step of the chunk (K = 1: healthy wheels, the same every
    step; K = 0 for single integrators)."""

    seeds: np.ndarray
    fpos: np.ndarray
    egrp: np.ndarray
    wheel_gain: np.ndarray
    wheel_bias: np.ndarray


class Effects(NamedTuple):
    """Inputs the lanes share for the chunk from step ``first``: the noise ``std`` (m) and
    the fault effects of each set of faults, gain (E, K, F) and bias (E, K, F, n) m/s
    (trials with the same faults share a row)."""

    first: int
    std: float
    gain: np.ndarray
    bias: np.ndarray


@njit(cache=True)
def _run_block(s, s_end, plant, obs, ros, fdi, plans, team, inputs, effects, rec,
               events):  # pragma: no cover - compiled
    """Advance one block of lanes from step ``s`` until ``s_end``, a due resize of any lane
    or a full event buffer; returns the next step to run.

    Records of one block as in the module docstring (updated in place; ``obs.yh_next`` is
    scratch); ``plans`` and ``team`` are shared, ``inputs`` the block's lanes'
    (:class:`LaneInputs`), ``effects`` the chunk's (:class:`Effects`). Scratch is allocated
    here, one set per block (so per thread: no false sharing between blocks). The period is
    :func:`~swarmftc.core.period.observer_period`'s, lane by lane, written out over the
    lane axis (see the module docstring).
    """
    x, heading, clipped = plant.x, plant.heading, plant.clipped
    m = x.shape[0]
    n = x.shape[1]
    L = x.shape[2]  # not a constant: a constant 8 or 32 is unrolled before vectorising
    unicycle, geometry = team.model == UNICYCLE, team.geometry
    u_max = team.u_max
    limiting = u_max < np.inf   # every observer scales every robot's command (robot_step)
    ptr, idx, cen, cen_rate = team.ptr, team.idx, team.centroid, team.centroid_rate
    kc, dt, decay_tab = team.kc, team.dt, plans.decay
    tail_base, tail_rate, tail_span = plans.tail_base, plans.tail_rate, plans.tail_span
    table_rows = plans.table_rows
    track, sent, out, pid = ros.track, ros.sent, ros.out, ros.pid
    steady, hold, hold_until = ros.steady, ros.hold, ros.hold_until
    suspect, cond_prev, due = fdi.suspect, fdi.cond_prev, fdi.due
    ui, U, u, meas, rn = obs.ui, obs.U, obs.u, obs.meas, obs.rn
    seeds, ev, n_ev = inputs.seeds, events.rows, events.count
    fac = np.empty(tail_rate.shape[0])   # each plan's tail factor at the step
    dtko = dt * team.ko
    cur = obs.yh
    nxt = obs.yh_next
    swapped = False
    keys = np.empty(L, dtype=np.uint64)  # the step's hash keys, and scratch of the draws
    words = np.empty(L, dtype=np.uint64)
    outside = np.empty(L, dtype=np.bool_)
    noise = np.empty((m * n, L))
    acc = np.empty((m, n, L))  # neighbour sums, then residuals, of one observer
    cnt = np.empty((m, L))  # heard in-neighbours carrying each component
    degree = 1
    for i in range(m):
        degree = max(degree, ptr[i + 1] - ptr[i])
    heard = np.zeros((degree, L), dtype=np.bool_)  # in-neighbours heard, of one observer
    # each observer's formation offsets and whether all lanes share its plan (roster):
    # plans change only between calls (resizes are applied in Python)
    offsets = np.empty((m, m, n, L))
    same_plan = np.empty(m, dtype=np.bool_)
    for i in range(m):
        same_plan[i] = True
        for l in range(L):
            same_plan[i] &= pid[i, l] == pid[i, 0]
            for k in range(m):
                for a in range(n):
                    offsets[i, k, a, l] = plans.offsets[pid[i, l], k, a]
    mu = np.empty((m, m, L))  # thresholds, [observer, robot]
    scale = np.ones((m, L))  # each robot's command factor, of one observer (under a limit)
    sq = np.empty(L)
    p_one, th_one = np.empty(n), np.empty(1)   # one unicycle's state, for its plant step
    gain = np.ones((m, L))  # fault effects of the step
    bias = np.zeros((m, n, L))
    n_iso = np.zeros((m, L), dtype=np.int64)  # isolations of the step
    out_l = np.zeros((m, m, L), dtype=np.int64)
    dec = np.empty(L)
    flag = np.zeros(L, dtype=np.bool_)
    sequential = plans.det_kind > 0   # the sequential tests (lanes_sequential)
    det = lane_detector(plans, pid)
    seq_scr = lane_scratch(m if sequential else 0, n, L)
    armed = np.zeros((m, L), dtype=np.bool_)   # whose sequential tests decide, per lane
    while s < s_end:
        stop = False
        for l in range(L):
            if s == due[l, 0] or n_ev[l, 0] + 2 * m * m > ev.shape[1]:
                stop = True
        if stop:
            break
        j = s - effects.first
        for v in range(fac.shape[0]):
            fac[v] = tail_factor(tail_rate[v], tail_span[v, 0], tail_span[v, 1], s)
        for l in range(L):  # measurements: the plant's noise draws (PlantInputs order)
            keys[l] = step_key(seeds[l], s)
        fill_lane_normals(keys, effects.std, noise, words, outside)
        for i in range(m):
            for a in range(n):
                for l in range(L):
                    meas[i, a, l] = x[i, a, l] + noise[i * n + a, l]
        r = sample_row(s, rec.every, rec.last, rec.x.shape[1])
        if r >= 0:
            _record_lanes(r, cur, ui, x, heading, track, rec)
        for i in range(m):
            # in-neighbours heard this period (on the roster; not lost on the link)
            deg = ptr[i + 1] - ptr[i]
            for jj in range(deg):
                jn = idx[ptr[i] + jj]
                if team.lossy:
                    for l in range(L):
                        h = track[i, jn, l]
                        if h:
                            h = delivered(seeds[l], jn, i, s, team.edge_loss[ptr[i] + jj])
                        heard[jj, l] = h
                else:
                    for l in range(L):
                        heard[jj, l] = track[i, jn, l]
            for jj in range(deg):  # a heard roster without this robot: it was excluded
                jn = idx[ptr[i] + jj]
                for l in range(L):
                    out[i, l] |= heard[jj, l] & ~sent[jn, i, l]
            # eq. 14, neighbour part (robot_step's sums, in its order). Each loop below
            # touches few arrays, so that the compiler can vectorise it over the lanes.
            acc[:, :, :] = 0.0
            cnt[:, :] = 0.0
            for jj in range(deg):
                jn = idx[ptr[i] + jj]
                for k in range(m):
                    for l in range(L):
                        w = 1.0 if sent[jn, k, l] else 0.0
                        cnt[k, l] += w if heard[jj, l] else 0.0
                    for a in range(n):
                        for l in range(L):
                            t = (1.0 if sent[jn, k, l] else 0.0) * cur[jn, k, a, l]
                            acc[k, a, l] += t if heard[jj, l] else 0.0
            p0 = pid[i, 0]
            same = same_plan[i]
            # residuals r[i, k] (eq. 14) in acc: sum_j (yh[j, k] - yh[i, k]), plus the
            # measurement term delta_ik (x_meas_i - U_i - yh[i, i]) for the own component
            for k in range(m):
                for a in range(n):
                    for l in range(L):
                        acc[k, a, l] = acc[k, a, l] - cnt[k, l] * cur[i, k, a, l]
            for a in range(n):
                for l in range(L):
                    acc[i, a, l] = acc[i, a, l] + (meas[i, a, l] - U[i, a, l] - cur[i, i, a, l])
            if limiting:  # each command's factor from the estimates before the update
                for k in range(m):
                    for l in range(L):
                        sq[l] = 0.0
                    for a in range(n):
                        for l in range(L):
                            xd = cen[s, a] + offsets[i, k, a, l]
                            uh = command(cen_rate[s, a], kc, xd, cur[i, k, a, l] + ui[i, k, a, l])
                            sq[l] += uh * uh
                    for l in range(L):
                        scale[k, l] = limit_factor(sq[l], u_max)
            for a in range(n):  # the command (eq. 12, own component) and its integral
                for l in range(L):
                    xd = cen[s, a] + offsets[i, i, a, l]  # desired position (J^-1 sigma_d)
                    uh = command(cen_rate[s, a], kc, xd, cur[i, i, a, l] + ui[i, i, a, l])
                    if limiting:   # (loop-invariant: the compiler takes it out of the loop)
                        uh *= scale[i, l]
                    u[i, a, l] = uh if not out[i, l] else 0.0
                    U[i, a, l] += dt * u[i, a, l]
            for k in range(m):  # eq. 6 (y coordinates, Euler) and eq. 12 for every k
                for a in range(n):
                    for l in range(L):
                        nxt[i, k, a, l] = cur[i, k, a, l] + dtko * acc[k, a, l]
                    for l in range(L):
                        xd = cen[s, a] + offsets[i, k, a, l]
                        uh = command(cen_rate[s, a], kc, xd, cur[i, k, a, l] + ui[i, k, a, l])
                        if limiting:
                            uh *= scale[k, l]
                        ui[i, k, a, l] += dt * uh
            for k in range(m):  # ||r[i, k]||, NaN off the roster (never the own one)
                for l in range(L):
                    rn[i, k, l] = 0.0
                for a in range(n):
                    for l in range(L):
                        rn[i, k, l] += acc[k, a, l] * acc[k, a, l]
                own = k == i
                for l in range(L):  # (branch-free, so that it vectorises)
                    v = math.sqrt(rn[i, k, l])
                    rn[i, k, l] = v if track[i, k, l] | own else np.nan
            # thresholds (threshold_row; adding no decay is adding 0.0) and the isolation
            # test's common case: no residual over its threshold, no condition held before
            for l in range(L):
                flag[l] = False
            for k in range(m):
                if same:   # decay_at, written out (no array views in the inner loop)
                    d0 = (decay_tab[table_rows[p0, 0] + min(s, table_rows[p0, 1] - 1), i, k]
                          if s < tail_span[p0, 0] else tail_base[p0, i, k] * fac[p0])
                    for l in range(L):
                        dec[l] = d0
                else:
                    for l in range(L):
                        p = pid[i, l]
                        dec[l] = (decay_tab[table_rows[p, 0] + min(s, table_rows[p, 1] - 1),
                                            i, k]
                                  if s < tail_span[p, 0] else tail_base[p, i, k] * fac[p])
                for l in range(L):  # (branch-free loops over few arrays: they vectorise)
                    v = steady[i, k, l] + dec[l]
                    h = hold[i, k, l]
                    mu[i, k, l] = h if (s < hold_until[i, l]) & (h > v) else v
                for l in range(L):
                    flag[l] |= (track[i, k, l] & (rn[i, k, l] > mu[i, k, l])) | cond_prev[i, k, l]
            if sequential:  # thresholds until armed, then the sequential tests decide
                sequential_lanes(s, i, cur[i], nxt[i], track[i], fdi, plans, det, pid[i], team,
                                 seq_scr)
                stat, limit = fdi.seq_stat, fdi.seq_limit
                for l in range(L):
                    armed[i, l] = seq_scr.armed[l]
                    if armed[i, l]:
                        flag[l] = False
                        for k in range(m):
                            flag[l] |= ((track[i, k, l] & (stat[i, k, l] > limit[i, k, l]))
                                        | cond_prev[i, k, l])
            for l in range(L):
                n_iso[i, l] = 0
                if flag[l] and not out[i, l]:  # a robot that has left makes no decisions
                    if armed[i, l]:
                        n_iso[i, l] = isolation_events(fdi.seq_stat[i, :, l],
                                                       fdi.seq_limit[i, :, l], track[i, :, l],
                                                       suspect[i, :, l], cond_prev[i, :, l],
                                                       out_l[i, :, l])
                    else:
                        n_iso[i, l] = isolation_events(rn[i, :, l], mu[i, :, l],
                                                       track[i, :, l], suspect[i, :, l],
                                                       cond_prev[i, :, l], out_l[i, :, l])
            if r >= 0:
                for l in range(L):
                    if rec.rn.shape[1] > 0:
                        for c in range(rec.cols.shape[1]):
                            rec.mu[l, r, i, c] = mu[i, rec.cols[l, c], l]
                            rec.rn[l, r, i, c] = rn[i, rec.cols[l, c], l]
                    if rec.stat.shape[1] > 0:
                        record_statistics(fdi.seq_stat[i, :, l], fdi.seq_limit[i, :, l],
                                          armed[i, l], track[i, :, l], rec.cols[l],
                                          rec.stat[l, r, i], rec.stat_limit[l, r, i])
                    for a in range(n):
                        rec.u[l, r, i, a] = u[i, a, l]
        for l in range(L):
            for i in range(m):
                for c in range(n_iso[i, l]):
                    lk = out_l[i, c, l]
                    n_ev[l, 0] = record_event(ev[l], n_ev[l, 0], s, i, lk, ISOLATED)
                    if (sequential and s >= fdi.seq_arm_at[i, l]
                            and not suspect[i, lk, l]):   # a first isolation by a
                        restart_lane(fdi, i, lk, l)      # sequential test: it starts again
                    d = register_isolation(i, lk, s, suspect[i, :, l], fdi.resize_at[i, :, l],
                                           team.delay_steps, fdi.decide_at[i, :, l],
                                           team.grace_steps)
                    if d >= 0:   # its step goes out with the messages (as in run_team)
                        due[l, 0] = min(due[l, 0], s + 1)
                    if d < 0 and team.grace_steps >= 0 and fdi.decide_at[i, lk, l] >= 0:
                        due[l, 1] = min(due[l, 1], fdi.decide_at[i, lk, l])
        for l in range(L):
            if s == due[l, 1]:  # end of grace times (rare): decide, find the next one
                for i in range(m):
                    _grace_lane(s, i, l, rn, mu, fdi, team, events, out_l, sequential)
                due[l, 1] = next_decision(fdi.decide_at[:, :, l], s)
        # the plant, fault effects of this step: single integrators (eq. 1,
        # :func:`~swarmftc.plants.integrate` lane last: x += dt (gain u + bias)) or unicycles
        # (:func:`~swarmftc.plants.unicycle.advance_unicycle` per robot and lane)
        for l in range(L):
            for f in range(inputs.fpos.shape[1]):
                p = inputs.fpos[l, f]
                if p >= 0:
                    gain[p, l] = effects.gain[inputs.egrp[l], j, f]
                    for a in range(n):
                        bias[p, a, l] = effects.bias[inputs.egrp[l], j, f, a]
        if unicycle:
            jw = min(j, inputs.wheel_gain.shape[1] - 1)   # (one step: healthy wheels)
            for i in range(m):
                for l in range(L):
                    for a in range(n):
                        p_one[a] = x[i, a, l]
                    th_one[0] = heading[i, l]
                    if advance_unicycle(p_one, th_one, gain[i, l] * u[i, 0, l] + bias[i, 0, l],
                                        gain[i, l] * u[i, 1, l] + bias[i, 1, l],
                                        inputs.wheel_gain[l, jw, i], inputs.wheel_bias[l, jw, i],
                                        geometry, dt):
                        clipped[i, l] += 1
                    for a in range(n):
                        x[i, a, l] = p_one[a]
                    heading[i, l] = th_one[0]
        else:
            for i in range(m):
                for a in range(n):
                    for l in range(L):
                        x[i, a, l] += dt * (gain[i, l] * u[i, a, l] + bias[i, a, l])
        for l in range(L):
            release_rosters(ros.pending[l], sent[:, :, l])
        cur, nxt = nxt, cur
        swapped = not swapped
        s += 1
    if swapped:
        obs.yh[:] = cur
    return s


@njit(cache=True)
def _grace_lane(s, i, l, rn, mu, fdi, team, events, out_l,
                sequential):  # pragma: no cover - compiled
    """Observer ``i``'s grace decisions in lane ``l`` at step ``s``
    (:func:`~swarmftc.core.fdi.grace_decisions`; once armed, on the sequential tests' short
    lags, and a cleared robot's test starts again, as in
    :func:`~swarmftc.core.period.observer_schedule`), their events and the next resize."""
    testing = sequential and s >= fdi.seq_arm_at[i, l]
    if testing:   # on the short lags, as observer_schedule
        value, bound = fdi.seq_held[i, :, 0, l], fdi.seq_limit[i, :, l]
    else:
        value, bound = rn[i, :, l], mu[i, :, l]
    cleared, due = grace_decisions(s, value, bound, fdi.suspect[i, :, l],
                                   fdi.decide_at[i, :, l], fdi.resize_at[i, :, l],
                                   team.delay_steps, out_l[i, :, l])
    if testing:
        for c in range(cleared):
            restart_lane(fdi, i, out_l[i, c, l], l)
    for c in range(cleared):
        events.count[l, 0] = record_event(events.rows[l], events.count[l, 0], s, i,
                                          out_l[i, c, l], CLEARED)
    if due >= 0:   # its step goes out with the messages (as in run_team)
        fdi.due[l, 0] = min(fdi.due[l, 0], s + 1)


@njit(cache=True)
def _record_lanes(r, yh, ui, x, heading, track, rec):  # pragma: no cover - compiled
    """:func:`~swarmftc.sim.engine._record_estimates` of every lane at sample ``r``."""
    m, n, L = x.shape
    for l in range(L):
        if rec.heading.shape[1] > 0:
            for i in range(m):
                rec.heading[l, r, i] = heading[i, l]
        for i in range(m):
            worst = 0.0
            for k in range(m):
                if not track[i, k, l]:
                    if rec.xh.shape[1] > 0:
                        for a in range(n):
                            rec.xh[l, r, i, k, a] = np.nan
                    continue
                sq = 0.0
                for a in range(n):
                    e = yh[i, k, a, l] + ui[i, k, a, l] - x[k, a, l]
                    sq += e * e
                    if rec.xh.shape[1] > 0:
                        rec.xh[l, r, i, k, a] = yh[i, k, a, l] + ui[i, k, a, l]
                worst = max(worst, np.sqrt(sq))
            rec.est[l, r, i] = worst
            for a in range(n):
                rec.x[l, r, i, a] = x[i, a, l]


@njit(cache=True, parallel=True)
def run_blocks(steps, s_end, plant, obs, ros, fdi, plans, team, inputs, effects, rec,
               events):  # pragma: no cover - compiled
    """:func:`_run_block` for every block g (records block first), blocks spread over
    threads; ``steps`` (G,) is updated."""
    for g in prange(steps.shape[0]):
        if steps[g] < s_end:
            steps[g] = _run_block(steps[g], s_end, take(plant, g), take(obs, g), take(ros, g),
                                  take(fdi, g), plans, team, take(inputs, g), effects,
                                  take(rec, g), take(events, g))


class LaneState:
    """Mutable state of B trials of one team in blocks of ``lanes`` as records (block
    first, lane last; see the module docstring): ``plant``, ``obs``, ``ros``, ``fdi``.
    ``trial(b)`` gives trial b's roster state as views laid out as
    :class:`~swarmftc.sim.engine.BatchState` has them, for the resizes done in Python.
    B must be a multiple of ``lanes``. model: the inline plant (:mod:`swarmftc.plants.inline`);
    seeds (B,): the trials' seeds (a unicycle's random start headings)."""

    def __init__(self, design, x0: np.ndarray, lanes: int, model: int = 0, seeds=None):
        b, m, n, L = len(x0), design.m, design.dim, lanes
        g = b // L
        self.lanes = L
        x = np.ascontiguousarray(np.asarray(x0, float).reshape(g, L, m, n).transpose(0, 2, 3, 1))
        heading = (start_headings(design, b, seeds) if model == UNICYCLE
                   else np.zeros((b, m)))
        self.plant = PlantState(x, self._lanes_last(heading),
                                np.zeros((g, m, L), dtype=np.int64), np.zeros((g, 0, 0)),
                                np.zeros((g, 0, 2), dtype=np.int64))
        row = design.initial_estimate_row()  # (m, n)
        yh = np.ascontiguousarray(np.broadcast_to(row[None, :, :, None], (g, m, m, n, L)))
        self.obs = Observers(yh, np.empty_like(yh), np.zeros((g, m, m, n, L)),
                             np.zeros((g, m, n, L)), np.zeros((g, m, n, L)),
                             np.zeros((g, m, n, L)), np.zeros((g, m, m, L)))
        steady = design.plan().steady  # (m, m)
        self.ros = Rosters(np.ones((g, m, m, L), dtype=np.bool_),
                           np.ones((g, m, m, L), dtype=np.bool_),
                           np.full((g, L, m * m, 2), -1, dtype=np.int64),
                           np.zeros((g, m, L), dtype=np.bool_), np.zeros((g, m, L), dtype=np.int64),
                           np.ascontiguousarray(np.broadcast_to(steady[None, :, :, None],
                                                                (g, m, m, L))),
                           np.zeros((g, m, m, L)), np.zeros((g, m, L), dtype=np.int64))
        seq = None
        if design.detectors.active:   # each trial's state (B, ...), the lane axis last
            seq = Sequential(*(np.ascontiguousarray(np.moveaxis(
                f.reshape(g, L, *f.shape[1:]), 1, -1))
                for f in design.detectors.state((b, m))))
        self.fdi = new_schedule((g, m, m, L), (g, L), seq=seq)
        self.excluded = [[frozenset() for _ in range(m)] for _ in range(b)]

    @property
    def x(self) -> np.ndarray:
        """(G, m, n, L) m: the positions the lanes integrate (and measure)."""
        return self.plant.x

    @property
    def clipped(self) -> np.ndarray:
        """(B, m) int64: each trial's periods with a unicycle's wheel clipped, per robot."""
        c = self.plant.clipped
        return c.transpose(0, 2, 1).reshape(-1, c.shape[1])

    def _lanes_last(self, a: np.ndarray) -> np.ndarray:
        """A trial-first (B, m) array as blocks of lanes, lane last (G, m, L)."""
        return np.ascontiguousarray(a.reshape(-1, self.lanes, a.shape[1]).transpose(0, 2, 1))

    def lane_view(self, record):
        """A trial-first batch record (B, ...) as blocks of lanes (G, L, ...) (views)."""
        g = len(self.plant.x)
        return type(record)(*(f.reshape((g, self.lanes, *f.shape[1:]))
                              if isinstance(f, np.ndarray) else f for f in record))

    def lane_inputs(self, seeds: np.ndarray, fpos: np.ndarray, egrp: np.ndarray,
                    wheel_gain: np.ndarray, wheel_bias: np.ndarray) -> LaneInputs:
        """Each trial's seed (B,), fault positions (B, F), effect row (B,) and wheel
        effects (B, K, m, 2) by block."""
        return self.lane_view(LaneInputs(seeds, fpos, egrp, wheel_gain, wheel_bias))

    def scheduled(self) -> np.ndarray:
        """(B,) bool: the trials with a drop scheduled (their messages carry it)."""
        return (self.fdi.resize_at >= 0).any(axis=(1, 2)).reshape(-1)

    def requested(self, steps: np.ndarray) -> np.ndarray:
        """(B,) bool: the trials whose lane stopped its block at their step ``steps`` (B,)
        (a resize due, a drop just scheduled or still spreading)."""
        return self.fdi.due[..., 0].reshape(-1) == steps

    def resizing(self, steps: np.ndarray) -> np.ndarray:
        """(B,) bool: the trials with a resize due at their step ``steps`` (B,)."""
        resize_at = self.fdi.resize_at
        at = steps.reshape(len(resize_at), self.lanes)  # each block is at one step
        return (resize_at == at[:, None, None, :]).any(axis=(1, 2)).reshape(-1)

    def trial_schedule(self, b: int) -> Schedule:
        """Trial b's FDI schedule, sequential tests' state included, as views laid out as
        :class:`~swarmftc.sim.engine.BatchState` has them (its resizes restart the tests)."""
        g, l = divmod(b, self.lanes)
        return Schedule(*(f[g, l] if name == "due" else f[g, ..., l]
                          for name, f in zip(Schedule._fields, self.fdi)))

    def trial(self, b: int):
        """Trial b's roster state and resize schedule as views
        (:class:`~swarmftc.sim.engine.TrialView`)."""
        from .engine import TrialView

        g, l = divmod(b, self.lanes)
        ros = self.ros
        return TrialView(Rosters(ros.track[g, ..., l], ros.sent[g, ..., l], ros.pending[g, l],
                                 ros.out[g, :, l], ros.pid[g, :, l], ros.steady[g, ..., l],
                                 ros.hold[g, ..., l], ros.hold_until[g, :, l]),
                         self.fdi.resize_at[g, ..., l])
