"""Batches as SIMD lanes: blocks of up to :data:`LANES` trials, the trial axis innermost.

:func:`run_blocks` is a second compiled path for batches of trials of one (small) team.
Per trial it performs the operations of :func:`~swarmftc.sim.engine.run_team` (that is,
of :func:`~swarmftc.core.observer.robot_step`, :func:`~swarmftc.core.fdi.threshold_row`
and :func:`~swarmftc.core.observer.apply_input`) in the same order, on arrays whose last
axis is the trial's lane, so the compiler runs several trials per vector instruction and
each trial's numbers are those of the trial run alone (``tests/test_batch.py`` holds them
equal). Detection, isolation, grace decisions and resize scheduling are rare and
branchy: they call the very kernels of :mod:`swarmftc.core.fdi` on one lane's views.

Measurement noise is drawn inside the loop (:func:`~swarmftc.core.normals.normal`, the
draws :class:`~swarmftc.sim.plant.PlantInputs` makes); fault effects come in per chunk for
the few robots a trial's faults touch. Every block of lanes is at one step; a block stops
when one of its lanes has a resize due (applied in Python, as for single trials) or a
full event buffer.

Layout of a block (lane last): x, U, u (m, n, L); yh, yh_next, ui (m, m, n, L); track,
sent, suspect, cond_prev, resize_at, decide_at (m, m, L) as [observer, robot]; steady and
hold (m, m, L); out, pid, hold_until (m, L).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..core.fdi import grace_decisions, isolation_events, register_isolation
from ..core.links import delivered
from ..core.normals import fill_lane_normals, step_key
from .events import (
    CLEARED,
    ISOLATED,
    next_decision,
    record_event,
    release_rosters,
    sample_row,
)

LANES = 64  # trials per block, at most: longer lane loops, fewer of them (a multiple of 8)


def lanes_for(trials: int, threads: int) -> int:
    """Lanes per block for a batch: blocks of at most :data:`LANES` trials, at least one
    per thread while the batch allows, in multiples of 8, with the least padding."""
    blocks = max(-(-trials // LANES), min(threads, -(-trials // 8)))
    return 8 * -(-trials // (8 * blocks))


@njit(cache=True)
def _run_block(s, s_end, first, x, yh, yh_next, ui, U, u, track, sent, sent_pending, out,
               pid, hold, hold_until, off_tab, steady, decay_tab, ptr, idx, edge_loss, lossy,
               seeds, std, fpos, egrp, fgain, fbias, cen, cen_rate, ko, kc, dt, suspect,
               cond_prev,
               resize_at, next_resize, delay_steps, decide_at, next_decide, grace_steps, ev,
               n_ev, every, last, rec_x, rec_u, rec_rn, rec_mu, rec_est,
               rec_xh):  # pragma: no cover - compiled
    """Advance one block of lanes from step ``s`` until ``s_end``, a due resize of any lane
    or a full event buffer; returns the next step to run.

    Block arrays as in the module docstring (updated in place; ``yh_next`` is scratch).
    seeds (L,): each lane's trial seed (noise, lost messages); fpos (L, F): robot positions
    with faults (-1: none); egrp (L,): the lane's row of fault effects, gain (E, K, F) and
    bias (E, K, F, n) from step ``first`` (trials with the same faults share a row);
    sent_pending (L, P, 2), next_resize, next_decide (L,), ev (L, E, 4), n_ev (L,) and the
    recordings (L, R, ...) are per lane, trial first. Shared: the plan tables off_tab
    (P, m, n) and decay_tab (P, S, m, m), the CSR in-neighbours (ptr, idx) with their
    ``edge_loss``, the centroid ``cen``/``cen_rate`` (steps, n). Scratch is allocated here,
    one set per block (so per thread: no false sharing between blocks).
    """
    m = x.shape[0]
    n = x.shape[1]
    L = x.shape[2]  # not a constant: a constant 8 or 32 is unrolled before vectorising
    S = decay_tab.shape[1]
    dtko = dt * ko
    cur = yh
    nxt = yh_next
    swapped = False
    meas = np.empty((m, n, L))  # measurements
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
                    offsets[i, k, a, l] = off_tab[pid[i, l], k, a]
    rn = np.empty((m, m, L))  # residual norms and thresholds, [observer, robot]
    mu = np.empty((m, m, L))
    gain = np.ones((m, L))  # fault effects of the step
    bias = np.zeros((m, n, L))
    n_iso = np.zeros((m, L), dtype=np.int64)  # isolations of the step
    out_l = np.zeros((m, m, L), dtype=np.int64)
    dec = np.empty(L)
    flag = np.zeros(L, dtype=np.bool_)
    while s < s_end:
        stop = False
        for l in range(L):
            if s == next_resize[l] or n_ev[l] + 2 * m * m > ev.shape[1]:
                stop = True
        if stop:
            break
        j = s - first
        for l in range(L):  # measurements: the plant's noise draws (PlantInputs order)
            keys[l] = step_key(seeds[l], s)
        fill_lane_normals(keys, std, noise, words, outside)
        for i in range(m):
            for a in range(n):
                for l in range(L):
                    meas[i, a, l] = x[i, a, l] + noise[i * n + a, l]
        r = sample_row(s, every, last, rec_x.shape[1])
        if r >= 0:
            _record_lanes(r, cur, ui, x, track, rec_x, rec_est, rec_xh)
        for i in range(m):
            # in-neighbours heard this period (on the roster; not lost on the link)
            deg = ptr[i + 1] - ptr[i]
            for jj in range(deg):
                jn = idx[ptr[i] + jj]
                if lossy:
                    for l in range(L):
                        h = track[i, jn, l]
                        if h:
                            h = delivered(seeds[l], jn, i, s, edge_loss[ptr[i] + jj])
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
            for a in range(n):  # the command (eq. 12, own component) and its integral
                for l in range(L):
                    xd = cen[s, a] + offsets[i, i, a, l]  # desired position (J^-1 sigma_d)
                    uh = cen_rate[s, a] + kc * (xd - (cur[i, i, a, l] + ui[i, i, a, l]))
                    u[i, a, l] = uh if not out[i, l] else 0.0
                    U[i, a, l] += dt * u[i, a, l]
            for k in range(m):  # eq. 6 (y coordinates, Euler) and eq. 12 for every k
                for a in range(n):
                    for l in range(L):
                        nxt[i, k, a, l] = cur[i, k, a, l] + dtko * acc[k, a, l]
                    for l in range(L):
                        xd = cen[s, a] + offsets[i, k, a, l]
                        uh = cen_rate[s, a] + kc * (xd - (cur[i, k, a, l] + ui[i, k, a, l]))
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
                if s < S and same:
                    d0 = decay_tab[p0, s, i, k]
                    for l in range(L):
                        dec[l] = d0
                elif s < S:
                    for l in range(L):
                        dec[l] = decay_tab[pid[i, l], s, i, k]
                else:
                    for l in range(L):
                        dec[l] = 0.0
                for l in range(L):  # (branch-free loops over few arrays: they vectorise)
                    v = steady[i, k, l] + dec[l]
                    h = hold[i, k, l]
                    mu[i, k, l] = h if (s < hold_until[i, l]) & (h > v) else v
                for l in range(L):
                    flag[l] |= (track[i, k, l] & (rn[i, k, l] > mu[i, k, l])) | cond_prev[i, k, l]
            for l in range(L):
                n_iso[i, l] = 0
                if flag[l] and not out[i, l]:  # a robot that has left makes no decisions
                    n_iso[i, l] = isolation_events(rn[i, :, l], mu[i, :, l], track[i, :, l],
                                                   suspect[i, :, l], cond_prev[i, :, l],
                                                   out_l[i, :, l])
            if r >= 0:
                for l in range(L):
                    if rec_rn.shape[1] > 0:
                        for k in range(m):
                            rec_mu[l, r, i, k] = mu[i, k, l]
                            rec_rn[l, r, i, k] = rn[i, k, l]
                    for a in range(n):
                        rec_u[l, r, i, a] = u[i, a, l]
        for l in range(L):
            for i in range(m):
                for c in range(n_iso[i, l]):
                    lk = out_l[i, c, l]
                    n_ev[l] = record_event(ev[l], n_ev[l], s, i, lk, ISOLATED)
                    due = register_isolation(i, lk, s, suspect[i, :, l], resize_at[i, :, l],
                                             delay_steps, decide_at[i, :, l], grace_steps)
                    if due >= 0 and due < next_resize[l]:
                        next_resize[l] = due
                    if due < 0 and grace_steps >= 0 and decide_at[i, lk, l] >= 0:
                        next_decide[l] = min(next_decide[l], decide_at[i, lk, l])
        for l in range(L):
            if s == next_decide[l]:  # end of grace times (rare): decide, find the next one
                for i in range(m):
                    _grace_lane(s, i, l, rn, mu, suspect, decide_at, resize_at, delay_steps,
                                next_resize, ev, n_ev, out_l)
                next_decide[l] = next_decision(decide_at[:, :, l], s)
        # the plant (eq. 1): x += dt (gain u + bias), fault effects of this step
        for l in range(L):
            for f in range(fpos.shape[1]):
                p = fpos[l, f]
                if p >= 0:
                    gain[p, l] = fgain[egrp[l], j, f]
                    for a in range(n):
                        bias[p, a, l] = fbias[egrp[l], j, f, a]
        for i in range(m):
            for a in range(n):
                for l in range(L):
                    x[i, a, l] += dt * (gain[i, l] * u[i, a, l] + bias[i, a, l])
        for l in range(L):
            release_rosters(sent_pending[l], sent[:, :, l])
        cur, nxt = nxt, cur
        swapped = not swapped
        s += 1
    if swapped:
        yh[:] = cur
    return s


@njit(cache=True)
def _grace_lane(s, i, l, rn, mu, suspect, decide_at, resize_at, delay_steps, next_resize, ev,
                n_ev, out_l):  # pragma: no cover - compiled
    """Observer ``i``'s grace decisions in lane ``l`` at step ``s``
    (:func:`~swarmftc.core.fdi.grace_decisions`; events of kind 1 are clearances)."""
    cleared, due = grace_decisions(s, rn[i, :, l], mu[i, :, l], suspect[i, :, l],
                                   decide_at[i, :, l], resize_at[i, :, l], delay_steps,
                                   out_l[i, :, l])
    for c in range(cleared):
        n_ev[l] = record_event(ev[l], n_ev[l], s, i, out_l[i, c, l], CLEARED)
    if due >= 0 and due < next_resize[l]:
        next_resize[l] = due


@njit(cache=True)
def _record_lanes(r, yh, ui, x, track, rec_x, rec_est, rec_xh):  # pragma: no cover
    """:func:`~swarmftc.sim.engine._record_estimates` of every lane at sample ``r``."""
    m, n, L = x.shape
    for l in range(L):
        for i in range(m):
            worst = 0.0
            for k in range(m):
                if not track[i, k, l]:
                    if rec_xh.shape[1] > 0:
                        for a in range(n):
                            rec_xh[l, r, i, k, a] = np.nan
                    continue
                sq = 0.0
                for a in range(n):
                    e = yh[i, k, a, l] + ui[i, k, a, l] - x[k, a, l]
                    sq += e * e
                    if rec_xh.shape[1] > 0:
                        rec_xh[l, r, i, k, a] = yh[i, k, a, l] + ui[i, k, a, l]
                worst = max(worst, np.sqrt(sq))
            rec_est[l, r, i] = worst
            for a in range(n):
                rec_x[l, r, i, a] = x[i, a, l]


@njit(cache=True, parallel=True)
def run_blocks(steps, s_end, first, x, yh, yh_next, ui, U, u, track, sent, sent_pending,
               out, pid, hold, hold_until, off_tab, steady, decay_tab, ptr, idx, edge_loss,
               lossy, seeds, std, fpos, egrp, fgain, fbias, cen, cen_rate, ko, kc, dt, suspect,
               cond_prev, resize_at, next_resize, delay_steps, decide_at, next_decide,
               grace_steps, ev, n_ev, every, last, rec_x, rec_u, rec_rn, rec_mu, rec_est,
               rec_xh):  # pragma: no cover - compiled
    """:func:`_run_block` for every block g (arrays block first; per-lane arrays
    (G * L, ...) trial first), blocks spread over threads; ``steps`` (G,) is updated."""
    L = x.shape[-1]
    for g in prange(steps.shape[0]):
        if steps[g] < s_end:
            t = slice(g * L, (g + 1) * L)
            steps[g] = _run_block(
                steps[g], s_end, first, x[g], yh[g], yh_next[g], ui[g], U[g], u[g], track[g],
                sent[g], sent_pending[t], out[g], pid[g], hold[g], hold_until[g], off_tab,
                steady[g], decay_tab, ptr, idx, edge_loss, lossy, seeds[t], std, fpos[t],
                egrp[t], fgain, fbias, cen, cen_rate, ko, kc, dt, suspect[g], cond_prev[g],
                resize_at[g], next_resize[t], delay_steps, decide_at[g], next_decide[t],
                grace_steps, ev[t], n_ev[t], every, last, rec_x[t], rec_u[t], rec_rn[t],
                rec_mu[t], rec_est[t], rec_xh[t])


class LaneState:
    """Mutable state of B trials of one team in blocks of ``lanes`` (block first, lane
    last; see the module docstring). ``trial(b)`` gives trial b's arrays as views laid out
    as :class:`~swarmftc.sim.engine.BatchState` has them, for the resizes done in Python.
    B must be a multiple of ``lanes``."""

    def __init__(self, design, x0: np.ndarray, lanes: int):
        b, m, n, L = len(x0), design.m, design.dim, lanes
        g = b // L
        self.lanes = L
        self.x = np.ascontiguousarray(np.asarray(x0, float).reshape(g, L, m, n)
                                      .transpose(0, 2, 3, 1))
        row = design.initial_estimate_row()  # (m, n)
        self.yh = np.ascontiguousarray(np.broadcast_to(row[None, :, :, None], (g, m, m, n, L)))
        self.yh_next = np.empty_like(self.yh)
        self.ui = np.zeros((g, m, m, n, L))
        self.U = np.zeros((g, m, n, L))
        self.u = np.zeros((g, m, n, L))
        self.track = np.ones((g, m, m, L), dtype=np.bool_)
        self.sent = np.ones((g, m, m, L), dtype=np.bool_)
        self.sent_pending = np.full((b, m * m, 2), -1, dtype=np.int64)
        self.out = np.zeros((g, m, L), dtype=np.bool_)
        self.pid = np.zeros((g, m, L), dtype=np.int64)
        steady = design.plan().steady  # (m, m)
        self.steady = np.ascontiguousarray(np.broadcast_to(steady[None, :, :, None],
                                                           (g, m, m, L)))
        self.hold = np.zeros((g, m, m, L))
        self.hold_until = np.zeros((g, m, L), dtype=np.int64)
        self.suspect = np.zeros((g, m, m, L), dtype=np.bool_)
        self.cond_prev = np.zeros((g, m, m, L), dtype=np.bool_)
        self.resize_at = np.full((g, m, m, L), -1, dtype=np.int64)
        self.decide_at = np.full((g, m, m, L), -1, dtype=np.int64)
        self.excluded = [[frozenset() for _ in range(m)] for _ in range(b)]

    def resizing(self, steps: np.ndarray) -> np.ndarray:
        """(B,) bool: the trials with a resize due at their step ``steps`` (B,)."""
        at = steps.reshape(len(self.resize_at), self.lanes)  # each block is at one step
        return (self.resize_at == at[:, None, None, :]).any(axis=(1, 2)).reshape(-1)

    def trial(self, b: int):
        """Trial b's roster state as views: resize_at, track (m, m), hold (m, m), steady
        (m, m), pid, hold_until (m,), sent_pending (m*m, 2)."""
        g, l = divmod(b, self.lanes)
        return TrialView(self.resize_at[g, ..., l], self.track[g, ..., l],
                         self.hold[g, ..., l], self.steady[g, ..., l], self.pid[g, :, l],
                         self.hold_until[g, :, l], self.sent_pending[b])


class TrialView:
    """One trial's roster state (views into its batch's arrays)."""

    __slots__ = ("hold", "hold_until", "pid", "resize_at", "sent_pending", "steady", "track")

    def __init__(self, resize_at, track, hold, steady, pid, hold_until, sent_pending):
        self.resize_at, self.track, self.hold, self.steady = resize_at, track, hold, steady
        self.pid, self.hold_until, self.sent_pending = pid, hold_until, sent_pending
