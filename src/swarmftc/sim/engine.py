"""Vectorised team simulator: every robot's period in one compiled loop.

The loop calls the same kernels as :class:`~swarmftc.robot.RobotNode`
(:func:`~swarmftc.core.observer.robot_step` per observer row,
:func:`~swarmftc.core.fdi.isolation_events` and
:func:`~swarmftc.core.fdi.register_isolation`). Messages are the estimate rows of the
previous step, exactly what each robot would have received. It stops only for a resize
(handled here, in Python, like a robot re-planning its roster) or a full event buffer.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit

from ..core.fdi import isolation_events, register_isolation, threshold_row
from ..core.observer import apply_input, excluded_by_neighbours, robot_step
from ..design import TeamDesign
from .plant import CHUNK, PlantInputs
from .recorder import Recorder
from .result import Result

NO_STEP = np.iinfo(np.int64).max


@njit(cache=True)
def run_team(s, s_end, first, x, yh, yh_next, ui, U, u, meas, track, sent, sent_pending, out,
             ver, hold, hold_until, off_tab, steady_tab,
             decay_tab, ptr, idx, noise, gain, bias, cen, cen_rate, ko, kc, dt, suspect,
             cond_prev, resize_at, next_resize, delay_steps, ev, n_ev, every, last,
             rec_x, rec_u, rec_rn, rec_mu, rec_est, rec_xh, rn, mu_row, out_l, acc,
             cnt):  # pragma: no cover
    """Advance the team from step ``s`` until ``s_end``, a due resize or a full event buffer.

    State arrays (x, yh, ui, U, track, suspect, cond_prev, resize_at, out) are updated in place;
    ``yh_next`` is scratch. ``sent`` (m, m) bool is each robot's roster as carried by the
    messages of the previous step; rows of ``sent_pending`` ((P, 2) observer, robot; -1 for
    unused) are copied from ``track`` after the first step run, when the reduced messages go
    out. Chunk inputs (noise, gain, bias) start at step ``first``.
    Returns the next step to run.
    """
    m = x.shape[0]
    n = x.shape[1]
    cur = yh
    nxt = yh_next
    swapped = False
    while s < s_end:
        if s == next_resize or n_ev[0] + m * m > ev.shape[0]:
            break
        j = s - first
        for i in range(m):
            for a in range(n):
                meas[i, a] = x[i, a] + noise[j, i, a]
        r = -1
        if s % every == 0:
            r = s // every
        elif s == last:
            r = rec_x.shape[0] - 1
        if r >= 0:
            for i in range(m):
                worst = 0.0
                for k in range(m):
                    if not track[i, k]:
                        if rec_xh.shape[0] > 0:
                            for a in range(n):
                                rec_xh[r, i, k, a] = np.nan
                        continue
                    sq = 0.0
                    for a in range(n):
                        e = cur[i, k, a] + ui[i, k, a] - x[k, a]
                        sq += e * e
                        if rec_xh.shape[0] > 0:
                            rec_xh[r, i, k, a] = cur[i, k, a] + ui[i, k, a]
                    worst = max(worst, np.sqrt(sq))
                rec_est[r, i] = worst
                for a in range(n):
                    rec_x[r, i, a] = x[i, a]
        for i in range(m):
            nb = idx[ptr[i]:ptr[i + 1]]
            if not out[i] and excluded_by_neighbours(nb, nb, sent, track[i], i):
                out[i] = True
            robot_step(cur, i, nb, nb, sent, track[i], i, not out[i], meas[i], U[i], ui[i], cen[s],
                       cen_rate[s], off_tab[ver[i]], ko, kc, dt, nxt[i], rn[i], u[i], acc, cnt)
        for i in range(m):
            threshold_row(steady_tab[ver[i]], decay_tab[ver[i]], s, i, hold[i], hold_until[i],
                          mu_row)
            count = 0
            if not out[i]:  # a robot that has left the team makes no more decisions
                count = isolation_events(rn[i], mu_row, track[i], suspect[i], cond_prev[i],
                                         out_l)
            for c in range(count):
                l = out_l[c]
                ev[n_ev[0], 0] = s
                ev[n_ev[0], 1] = i
                ev[n_ev[0], 2] = l
                n_ev[0] += 1
                due = register_isolation(i, l, s, suspect[i], resize_at[i], delay_steps)
                if due >= 0 and due < next_resize:
                    next_resize = due
            if r >= 0:
                for k in range(m):
                    rec_mu[r, i, k] = mu_row[k]
                    rec_rn[r, i, k] = rn[i, k]
                for a in range(n):
                    rec_u[r, i, a] = u[i, a]
        apply_input(x, u, gain[j], bias[j], dt)
        for p in range(sent_pending.shape[0]):
            if sent_pending[p, 0] >= 0:
                sent[sent_pending[p, 0], sent_pending[p, 1]] = False
                sent_pending[p, 0] = -1
        cur, nxt = nxt, cur
        swapped = not swapped
        s += 1
    if swapped:
        yh[:] = cur
    return s


class TeamState:
    """Mutable state of the whole team (positions by roster position)."""

    def __init__(self, design: TeamDesign, x0: np.ndarray):
        m, n = design.m, design.dim
        self.x = x0.copy()
        self.yh = np.broadcast_to(design.initial_estimate_row(), (m, m, n)).copy()
        self.yh_next = np.empty_like(self.yh)
        self.ui = np.zeros((m, m, n))
        self.U = np.zeros((m, n))
        self.u = np.zeros((m, n))
        self.meas = np.zeros((m, n))
        self.track = np.ones((m, m), dtype=np.bool_)
        self.sent = np.ones((m, m), dtype=np.bool_)
        self.sent_pending = np.full((m * m, 2), -1, dtype=np.int64)
        self.out = np.zeros(m, dtype=np.bool_)
        self.hold = np.zeros((m, m))
        self.hold_until = np.zeros(m, dtype=np.int64)
        self.suspect = np.zeros((m, m), dtype=np.bool_)
        self.cond_prev = np.zeros((m, m), dtype=np.bool_)
        self.resize_at = np.full((m, m), -1, dtype=np.int64)
        self.excluded: list[frozenset[int]] = [frozenset() for _ in range(m)]


class _Versions:
    """Stacked per-roster tables (offsets, thresholds) and each observer's entry."""

    def __init__(self, design: TeamDesign):
        self.design = design
        self.keys: list[frozenset[int]] = []
        self.ver = np.zeros(design.m, dtype=np.int64)

    def update(self, excluded: list[frozenset[int]]) -> None:
        known = len(self.keys)
        for i, key in enumerate(excluded):
            if key not in self.keys:
                self.keys.append(key)
            self.ver[i] = self.keys.index(key)
        if known == len(self.keys) and known > 0:
            return
        plans = [self.design.plan(k) for k in self.keys]
        d = self.design
        s_max = max(len(p.decay) for p in plans)
        self.off = np.stack([p.offsets for p in plans])
        self.steady = np.stack([p.steady for p in plans])
        self.decay = np.zeros((len(plans), s_max, d.m, d.m))
        for v, p in enumerate(plans):
            self.decay[v, : len(p.decay)] = p.decay


def simulate_team(design: TeamDesign, progress: Callable[[int, int], None] | None = None,
                  inputs: PlantInputs | None = None) -> Result:
    """Run the scenario of ``design`` with the vectorised simulator."""
    sc = design.scenario
    m, n = design.m, design.dim
    inputs = inputs if inputs is not None else PlantInputs(design)
    st = TeamState(design, inputs.x0)
    versions = _Versions(design)
    versions.update(st.excluded)
    total = design.n_steps + 1
    rec = Recorder(design.n_steps, sc.sim.record_every, m, n, sc.sim.record_estimates)
    ev = np.zeros((max(4 * m * m, 1024), 3), dtype=np.int64)
    n_ev = np.zeros(1, dtype=np.int64)
    rn = np.zeros((m, m))
    mu_row = np.zeros(m)
    out_l = np.zeros(m, dtype=np.int64)
    events: list[tuple[int, int, int]] = []
    resizes: list[tuple[int, int, int]] = []
    s = 0
    while s < total:
        first, count = s, min(CHUNK, total - s)
        noise, gain, bias = inputs.chunk(first, count)
        while s < first + count:
            pending = st.resize_at[st.resize_at >= 0]
            next_resize = int(pending.min()) if len(pending) else NO_STEP
            s = run_team(s, first + count, first, st.x, st.yh, st.yh_next, st.ui, st.U, st.u,
                         st.meas, st.track, st.sent, st.sent_pending, st.out, versions.ver,
                         st.hold, st.hold_until,
                         versions.off, versions.steady,
                         versions.decay, design.nbr_ptr, design.nbr_idx, noise, gain, bias,
                         design.centroid, design.centroid_rate, design.ko, design.kc,
                         design.dt, st.suspect, st.cond_prev, st.resize_at, next_resize,
                         design.delay_steps, ev, n_ev, rec.every, design.n_steps, rec.x, rec.u,
                         rec.r_norm, rec.mu, rec.est_err, rec.xh, rn, mu_row, out_l,
                         np.empty((m, n)), np.empty(m))
            events.extend(map(tuple, ev[: n_ev[0]].tolist()))
            n_ev[0] = 0
            due = np.argwhere(st.resize_at == s)
            if len(due):
                for i in np.unique(due[:, 0]):  # thresholds held through the transition
                    old = design.plan(st.excluded[i])
                    new = design.plan(st.excluded[i] | set(due[due[:, 0] == i, 1].tolist()))
                    st.hold[i] = np.nan_to_num(old.thresholds_at(s, i), nan=0.0)
                    st.hold_until[i] = s + new.hold_steps
                for q, (i, l) in enumerate(due):
                    st.track[i, l] = False
                    st.sent_pending[q] = (i, l)
                    st.resize_at[i, l] = -1
                    st.excluded[i] = st.excluded[i] | {int(l)}
                    resizes.append((s, int(i), int(l)))
                versions.update(st.excluded)
        if progress is not None:
            progress(s, total)
    return Result.from_run(design, rec, events, resizes, backend="vectorized")
