"""The sequential tests (``fdi.test = "cusum" | "glr"``) in the SIMD lanes' layout.

:func:`sequential_lanes` is :func:`~swarmftc.core.sequential.sequential_row` for one
observer of a block of lanes (:mod:`swarmftc.sim.lanes`), the trial axis innermost: the
same operations in the same order per lane, so that each lane's statistics are those of its
trial run alone (``tests/test_batch.py`` holds them equal, bit for bit). Where the
per-trial code skips work (a robot off the roster, a test not armed, its first sample) the
lanes compute and keep the old value instead (a subtraction of 0.0 where it skips one: the
same bits). The prefix sums' slots and the lags due go by the step's block (``fdi.block``
periods), which every lane of a block shares, not by each test's sample count (which
restarts differ), so every loop runs over contiguous lanes; a lag longer than a lane's
samples is masked.

Layout, per block (lane last): the :class:`~swarmftc.core.records.Schedule`'s ``seq_zh``
(m, m, m, n, L) [observer, robot, state, axis]; ``seq_total``, ``seq_acc`` (m, m, n, L);
``seq_power``
(m, m, 2, L); ``seq_count``, ``seq_stat``, ``seq_limit`` (m, m, L); ``seq_sums`` (m, m,
levels, ring, 3, n, L); ``seq_arm_at`` (m, L); ``seq_held`` (m, m, levels, L). The roster
plans' constants each lane uses (its observer's plan) are gathered once per call into a
:class:`LaneDetector`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..core.sequential import lag_axis_term, lag_log_ratio


class LaneDetector(NamedTuple):
    """The :class:`~swarmftc.core.records.Detector` rows of each lane's plan, lane last:
    deg (m, m, L) [observer, state]: in-degrees; out, gain (m, m, m, L) [observer, robot,
    state]; inv_std, mode (m, m, L) [observer,
    robot]; fit (m, m, 2, L); gate (m, m, G, L); energy (m, m, Q, L) (per lag group).
    Zero-size for the threshold test. (``F_k^b``, the same for every observer of a roster,
    is read from the plans: :func:`sequential_lanes`.)"""

    deg: np.ndarray
    out: np.ndarray
    gain: np.ndarray
    inv_std: np.ndarray
    mode: np.ndarray
    fit: np.ndarray
    gate: np.ndarray
    energy: np.ndarray


@njit(cache=True)
def lane_detector(plans, pid):  # pragma: no cover - compiled
    """The :class:`LaneDetector` of a block whose observers use the plans ``pid`` (m, L)
    (zero-size arrays for the threshold test, ``plans.det_kind == 0``)."""
    m, L = pid.shape
    if plans.det_kind == 0:
        m = 0
    G = plans.det_lags.shape[0] if m else 0
    Q = plans.det_groups.shape[0] if m else 0
    det = LaneDetector(np.empty((m, m, L)), np.empty((m, m, m, L)), np.empty((m, m, m, L)),
                       np.empty((m, m, L)),
                       np.empty((m, m, L)), np.empty((m, m, 2, L)), np.empty((m, m, G, L)),
                       np.empty((m, m, Q, L)))
    for i in range(m):
        for l in range(L):
            p = pid[i, l]
            for k in range(m):
                det.deg[i, k, l] = plans.det_deg[p, k]
                det.inv_std[i, k, l] = plans.det_inv_std[p, i, k]
                det.mode[i, k, l] = plans.det_mode[p, i, k]
                det.fit[i, k, 0, l] = plans.det_fit[p, i, k, 0]
                det.fit[i, k, 1, l] = plans.det_fit[p, i, k, 1]
                for j in range(m):
                    det.out[i, k, j, l] = plans.det_out[p, i, k, j]
                    det.gain[i, k, j, l] = plans.det_gain[p, i, k, j]
                for g in range(G):
                    det.gate[i, k, g, l] = plans.det_gate[p, i, k, g]
                for h in range(Q):
                    det.energy[i, k, h, l] = plans.det_energy[p, i, k, h]
    return det


class LaneScratch(NamedTuple):
    """Scratch of :func:`sequential_lanes` for one block: tmp (m, n, L); e, x, sxx, coef,
    norm, best, dd, en, f (L,) floats; u (L,) int64 and uf (L,) the same counts as floats;
    armed, live, skip (L,) bool."""

    tmp: np.ndarray
    e: np.ndarray
    x: np.ndarray
    sxx: np.ndarray
    coef: np.ndarray
    norm: np.ndarray
    best: np.ndarray
    dd: np.ndarray
    u: np.ndarray
    uf: np.ndarray
    armed: np.ndarray
    live: np.ndarray
    en: np.ndarray
    skip: np.ndarray
    f: np.ndarray


@njit(cache=True)
def lane_scratch(m, n, L):  # pragma: no cover - compiled
    """A :class:`LaneScratch` for a block of ``L`` lanes of ``m`` robots in ``n`` axes."""
    return LaneScratch(np.empty((m, n, L)), np.empty(L), np.empty(L), np.empty(L), np.empty(L),
                       np.empty(L), np.empty(L), np.empty(L), np.empty(L, dtype=np.int64),
                       np.empty(L), np.empty(L, dtype=np.bool_),
                       np.empty(L, dtype=np.bool_), np.empty(L), np.empty(L, dtype=np.bool_),
                       np.empty(L))


@njit(cache=True, inline="always")
def _axis_term(c0, o0, c1, o1, p, q, uf, lagf, a, l):  # pragma: no cover - compiled
    """:func:`~swarmftc.core.sequential.lag_axis_term` of axis ``a`` in lane ``l`` for the
    lag ``lagf``, from the prefix sums now (``c0``, ``c1``) and ``lagf`` samples ago
    (``o0``, ``o1``); ``uf``: the lanes' sample counts ``u`` as floats (``start = u -
    lag``, exact)."""
    return lag_axis_term(c0[a, l] - o0[a, l], c1[a, l] - o1[a, l], p[l], q[l], uf[l] - lagf)


@njit(cache=True, inline="always")
def _graph_product_lanes(src, dst, k, track, deg, ptr, idx,
                         dtko):  # pragma: no cover - compiled
    """:func:`~swarmftc.core.sequential.graph_product` in every lane: ``dst = F_k src``
    (m, n, L) on each lane's roster ``track`` (m, L) (``deg`` (m, L)); a neighbour off a
    lane's roster subtracts 0.0, and rows off it (or lanes without ``k``) keep their
    values."""
    m, n, L = src.shape
    for i2 in range(m):
        one = 1.0 if i2 == k else 0.0
        for a in range(n):
            for l in range(L):
                t = (deg[i2, l] + one) * src[i2, a, l]
                for jj in range(ptr[i2], ptr[i2 + 1]):
                    j = idx[jj]
                    t -= src[j, a, l] if track[j, l] else 0.0
                t = src[i2, a, l] - dtko * t
                dst[i2, a, l] = t if track[i2, l] & track[k, l] else dst[i2, a, l]


@njit(cache=True, inline="always")   # (in the period loop: a call cost 5-20 %, 2026-12-24)
def sequential_lanes(s, i, own, nxt, track, fdi, plans, det, pid, team,
                     scr):  # pragma: no cover - compiled
    """Observer ``i``'s sequential tests at step ``s`` in every lane of a block (module
    docstring): :func:`~swarmftc.core.sequential.sequential_row` lane by lane. own, nxt
    (m, n, L) m: its estimate row before and after this period's update; track (m, L): its
    roster; fdi: the block's :class:`~swarmftc.core.records.Schedule`; plans: the shared
    :class:`~swarmftc.core.records.Plans`; det: the block's :class:`LaneDetector`; pid
    (L,): its plan per lane; team: the gains; scr: a :class:`LaneScratch`.
    Writes ``fdi.seq_stat[i]`` and, per lane, whether the tests decide (armed) into
    ``scr.armed``."""
    zh, total, counts, sums = fdi.seq_zh[i], fdi.seq_total[i], fdi.seq_count[i], \
        fdi.seq_sums[i]
    power, stat, limit, acc = fdi.seq_power[i], fdi.seq_stat[i], fdi.seq_limit[i], \
        fdi.seq_acc[i]
    held = fdi.seq_held[i]
    out, gain, inv, mode = det.out[i], det.gain[i], det.inv_std[i], det.mode[i]
    fit, gate, energy, deg = det.fit[i], det.gate[i], det.energy[i], det.deg[i]
    dtko = team.dt * team.ko
    inv_dtko = 1.0 / dtko
    lags, stride, groups = plans.det_lags, plans.det_stride, plans.det_groups
    tmp, e, xs, sxxs, coefs, norms, best = scr.tmp, scr.e, scr.x, scr.sxx, scr.coef, \
        scr.norm, scr.best
    us, uf, armed, live, dd = scr.u, scr.uf, scr.armed, scr.live, scr.dd
    en, skip, fl = scr.en, scr.skip, scr.f
    m, n, L = own.shape
    G = lags.shape[0]
    levels = sums.shape[1]
    mask = sums.shape[2] - 1   # RING slots per level, a power of two
    block = plans.det_block
    ends = (s + 1) % block == 0   # this step ends a block: a sample (every lane's)
    bs = s // block
    same = True   # every lane's observer on one plan: F_k^b read once, not per lane
    for l in range(L):
        armed[l] = s >= fdi.seq_arm_at[i, l]
        same &= pid[l] == pid[0]
    cur, prev = bs & mask, (bs - 1) & mask   # the slots by block: every lane's
    top_s = 0   # the lags whose stride divides bs (a prefix of the grid)
    while top_s < G and (bs & (stride[top_s] - 1)) == 0:
        top_s += 1
    for k in range(m):
        for a in range(n):
            for l in range(L):
                t = acc[k, a, l] + (nxt[k, a, l] - own[k, a, l])
                acc[k, a, l] = t if track[k, l] else acc[k, a, l]
        if ends:   # a sample in every lane: innovations, prefix sums, the lags due
            # which lanes test k, and how many samples each has (a lag needs L <= u)
            u_max = 0   # the most samples of a lane that tests k: the lags it reaches
            for l in range(L):
                u = counts[k, l]
                us[l] = u
                uf[l] = float(u)
                live[l] = track[k, l] & armed[l] & (u > 0)
                u_max = max(u_max, u if live[l] else 0)
            top_max = 0
            while top_max < top_s and lags[top_max] <= u_max:
                top_max += 1
            for l in range(L):   # the slow mode's regressor mode^u, less what came before
                u = us[l]
                x = power[k, 0, l] * mode[k, l] if u > 0 else 1.0
                sxx = power[k, 1, l]
                coef = x / sxx if u > 0 else 0.0
                xs[l] = x
                sxxs[l] = sxx
                coefs[l] = coef
                norms[l] = inv[k, l] / math.sqrt(1.0 + x * coef) if u > 0 else 0.0
            for a in range(n):   # the innovation (kept in acc until the update below)
                for l in range(L):   # the predicted sample
                    e[l] = 0.0
                for j in range(m):
                    for l in range(L):
                        e[l] += out[k, j, l] * zh[k, j, a, l]
                for l in range(L):
                    t = acc[k, a, l] * inv_dtko - e[l]
                    acc[k, a, l] = t if track[k, l] else acc[k, a, l]
            zk = zh[k]
            nxt_zh = tmp   # F_k^b zh: a dense product, or block products through the graph
            if plans.det_sparse:
                for r in range(block):   # alternately into tmp and zk: the last is nxt_zh
                    src, nxt_zh = (zk, tmp) if r % 2 == 0 else (tmp, zk)
                    _graph_product_lanes(src, nxt_zh, k, track, deg, team.ptr, team.idx,
                                         dtko)
            else:   # (zero off each lane's roster)
                for i2 in range(m):
                    for a in range(n):
                        for l in range(L):
                            tmp[i2, a, l] = 0.0
                    for j in range(m):
                        if same:
                            f = plans.det_lift[pid[0], k, i2, j]
                            for a in range(n):
                                for l in range(L):
                                    tmp[i2, a, l] += f * zh[k, j, a, l]
                        else:
                            for l in range(L):
                                fl[l] = plans.det_lift[pid[l], k, i2, j]
                            for a in range(n):
                                for l in range(L):
                                    tmp[i2, a, l] += fl[l] * zh[k, j, a, l]
            for a in range(n):
                for l in range(L):
                    e[l] = acc[k, a, l]
                    acc[k, a, l] = 0.0 if track[k, l] else acc[k, a, l]
                for i2 in range(m):
                    for l in range(L):
                        upd = nxt_zh[i2, a, l] + gain[k, i2, l] * e[l]
                        zh[k, i2, a, l] = upd if track[i2, l] & track[k, l] else zh[k, i2, a, l]
                for l in range(L):   # (lanes that do not test k keep their sums)
                    w = (e[l] - total[k, a, l] * coefs[l]) * norms[l]
                    s0 = sums[k, 0, prev, 0, a, l] + w
                    s1 = sums[k, 0, prev, 1, a, l] + (us[l] - 1) * w
                    s2 = sums[k, 0, prev, 2, a, l] + w * w
                    sums[k, 0, cur, 0, a, l] = s0 if live[l] else sums[k, 0, cur, 0, a, l]
                    sums[k, 0, cur, 1, a, l] = s1 if live[l] else sums[k, 0, cur, 1, a, l]
                    sums[k, 0, cur, 2, a, l] = s2 if live[l] else sums[k, 0, cur, 2, a, l]
                for l in range(L):
                    t = total[k, a, l] + xs[l] * e[l]
                    total[k, a, l] = t if track[k, l] & armed[l] else total[k, a, l]
            r = 1   # level r keeps P at every 2^r-th block: at slot (bs >> r) & mask
            while r < levels and (bs & ((1 << r) - 1)) == 0:
                slot_r = (bs >> r) & mask
                for c in range(sums.shape[3]):
                    for a in range(n):
                        for l in range(L):
                            sums[k, r, slot_r, c, a, l] = (sums[k, 0, cur, c, a, l] if live[l]
                                                           else sums[k, r, slot_r, c, a, l])
                r += 1
            for l in range(L):
                if track[k, l] & armed[l]:
                    power[k, 0, l] = xs[l]
                    power[k, 1, l] = sxxs[l] + xs[l] * xs[l]
                    counts[k, l] = us[l] + 1
            r = 0   # the levels tested now start again (in the lanes that test k)
            while r < levels and (bs & ((1 << r) - 1)) == 0:
                for l in range(L):
                    held[k, r, l] = -np.inf if live[l] else held[k, r, l]
                r += 1
            r = 0
            h = 0          # the next lag group
            gated = 0      # lags before this are in a group whose bound skips them in the
            g = 0          # lanes where skip is set (not in every lane: they are looked at)
            while g < top_max:   # lag g in every lane (masked where not due)
                lag = lags[g]
                lagf = float(lag)
                while (1 << r) < stride[g]:
                    r += 1
                if h < groups.shape[0] and groups[h, 0] == g:   # a group's energy bound
                    end = groups[h, 1]
                    old = ((bs - lags[end - 1]) >> r) & mask
                    e2c, e2o = sums[k, 0, cur, 2], sums[k, r, old, 2]
                    for l in range(L):
                        en[l] = 0.0
                    for a in range(n):
                        for l in range(L):
                            en[l] += e2c[a, l] - e2o[a, l]
                    bk, hk, lk = energy[k, h], held[k, r], limit[k]
                    h += 1
                    every = True   # the bound skips the group in every lane that tests it
                    for l in range(L):
                        val = lk[l] * en[l] * bk[l]
                        due = live[l] & (lagf <= uf[l])
                        sk = val < lk[l]
                        skip[l] = sk
                        every &= sk | ~due
                        hk[l] = val if due & sk & (val > hk[l]) else hk[l]
                    if every:
                        g = end
                        continue
                    gated = end
                inside = g < gated
                old = ((bs - lag) >> r) & mask   # P(v - lag) at level r (bs - lag: a multiple
                c0, c1 = sums[k, 0, cur, 0], sums[k, 0, cur, 1]   # of 2^r, as lag and bs are)
                o0, o1 = sums[k, r, old, 0], sums[k, r, old, 1]
                p, q = fit[k, 0], fit[k, 1]
                if n == 2:   # |D|^2 over the axes in one pass (the plane: most teams)
                    for l in range(L):
                        da = _axis_term(c0, o0, c1, o1, p, q, uf, lagf, 0, l)
                        db = _axis_term(c0, o0, c1, o1, p, q, uf, lagf, 1, l)
                        dd[l] = da * da + db * db
                else:
                    for l in range(L):
                        da = _axis_term(c0, o0, c1, o1, p, q, uf, lagf, 0, l)
                        dd[l] = da * da
                    for a in range(1, n):
                        for l in range(L):
                            da = _axis_term(c0, o0, c1, o1, p, q, uf, lagf, a, l)
                            dd[l] += da * da
                hit = False   # held: the bound where it is under the threshold, and lanes
                gk, hk, lk = gate[k, g], held[k, r], limit[k]   # where the lag is not due keep
                for l in range(L):                              # theirs
                    val = lk[l] * dd[l] * gk[l]
                    due = live[l] & (lagf <= uf[l]) & ~(inside & skip[l])
                    hit |= due & (val >= lk[l])
                    hk[l] = val if due & (val > hk[l]) & (val < lk[l]) else hk[l]
                if hit:   # the simple bound reaches the threshold: the statistic (rare)
                    for l in range(L):
                        val = lk[l] * dd[l] * gk[l]
                        due = live[l] & (lagf <= uf[l]) & ~(inside & skip[l])
                        if due & (val >= lk[l]):
                            val = lag_log_ratio(plans, pid[l], i, k, g, dd[l], n)
                            hk[l] = val if val > hk[l] else hk[l]
                g += 1
        if ends:   # each lag at its last test
            for l in range(L):
                best[l] = -np.inf
            for r in range(levels):
                for l in range(L):
                    best[l] = held[k, r, l] if held[k, r, l] > best[l] else best[l]
            for l in range(L):
                stat[k, l] = best[l] if track[k, l] else -np.inf
        else:   # held changes at a block's end, or at a restart (which zeroes the count)
            for l in range(L):
                stat[k, l] = stat[k, l] if track[k, l] & (counts[k, l] > 0) else -np.inf


@njit(cache=True)
def restart_lane(fdi, i, k, l):  # pragma: no cover - compiled
    """:func:`~swarmftc.core.sequential.restart_test` in lane ``l``: observer ``i``'s test
    of robot ``k`` starts again (its statistic stays this period's)."""
    fdi.seq_count[i, k, l] = 0
    for a in range(fdi.seq_total.shape[2]):
        fdi.seq_total[i, k, a, l] = 0.0
    fdi.seq_power[i, k, 0, l] = 0.0
    fdi.seq_power[i, k, 1, l] = 0.0
    for r in range(fdi.seq_held.shape[2]):
        fdi.seq_held[i, k, r, l] = -np.inf
    sums = fdi.seq_sums[i, k]
    for r in range(sums.shape[0]):
        for c in range(sums.shape[1]):
            for b in range(sums.shape[2]):
                for a in range(sums.shape[3]):
                    sums[r, c, b, a, l] = 0.0


__all__ = ["LaneDetector", "LaneScratch", "lane_detector", "lane_scratch", "restart_lane",
           "sequential_lanes"]
