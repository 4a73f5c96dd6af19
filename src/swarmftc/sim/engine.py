"""Vectorised team simulator: every robot's period in one compiled loop.

The loop calls the same kernels as :class:`~swarmftc.robot.RobotNode`
(:func:`~swarmftc.core.observer.robot_step` per observer row,
:func:`~swarmftc.core.fdi.isolation_events` and
:func:`~swarmftc.core.fdi.register_isolation`). Messages are the estimate rows of the
previous step, exactly what each robot would have received. It stops only for a resize
(handled here, in Python, like a robot re-planning its roster) or a full event buffer.
"""

from __future__ import annotations

import types
from collections.abc import Callable

import numpy as np
from numba import get_num_threads, get_thread_id, njit, prange

from ..core.fdi import grace_decisions, isolation_events, register_isolation, threshold_row
from ..core.observer import apply_input, excluded_by_neighbours, robot_step
from ..design import TeamDesign
from .plant import CHUNK, PlantInputs
from .recorder import Recorder
from .result import Result

NO_STEP = np.iinfo(np.int64).max
NO_DECISION = np.iinfo(np.int64).max


def _run_team(s, s_end, first, x, yh, yh_next, ui, U, u, meas, track, sent, sent_pending, out,
              ver, hold, hold_until, off_tab, steady, decay, ptr, idx, noise, gain,
              bias, cen, cen_rate, ko, kc, dt, suspect, cond_prev, resize_at, next_resize,
              delay_steps, decide_at, next_decide, grace_steps, ev, n_ev, every, last, rec_x,
              rec_u, rec_rn, rec_mu, rec_est, rec_xh,
              rn, mu_buf, n_iso, out_l, xd_tab, xd_dot, acc, cnt):  # pragma: no cover
    """Advance the team from step ``s`` until ``s_end``, a due resize or a full event buffer.

    State arrays (x, yh, ui, U, track, suspect, cond_prev, resize_at, out) are updated in
    place; ``yh_next`` is scratch. ``sent`` (m, m) bool is each robot's roster as carried by
    the messages of the previous step; rows of ``sent_pending`` ((P, 2) observer, robot; -1
    for unused) are copied from ``track`` after the first step run, when the reduced
    messages go out. Chunk inputs (noise, gain, bias) start at step ``first``. Scratch:
    xd_tab (V, m, n), xd_dot (m, n); acc (threads, m, n), cnt and mu_buf (threads, m): one
    row per thread; n_iso (m,) and out_l (m, m): each observer's isolations this step.
    Returns the next step to run.
    """
    m = x.shape[0]
    n = x.shape[1]
    cur = yh
    nxt = yh_next
    swapped = False
    while s < s_end:
        if s == next_resize or n_ev[0] + 2 * m * m > ev.shape[0]:
            break
        j = s - first
        for i in range(m):
            for a in range(n):
                meas[i, a] = x[i, a] + noise[j, i, a]
                xd_dot[i, a] = cen_rate[s, a]
        for v in range(off_tab.shape[0]):
            for k in range(m):
                for a in range(n):
                    xd_tab[v, k, a] = cen[s, a] + off_tab[v, k, a]
        r = -1
        if s % every == 0:
            r = s // every
        elif s == last:
            r = rec_x.shape[0] - 1
        if r >= 0:
            _record_estimates(r, cur, ui, x, track, rec_x, rec_est, rec_xh)
        for i in prange(m):
            t = thread_id()
            nb = idx[ptr[i]:ptr[i + 1]]
            if not out[i] and excluded_by_neighbours(nb, nb, sent, track[i], i):
                out[i] = True
            robot_step(cur, i, nb, nb, sent, track[i], i, not out[i], meas[i], U[i], ui[i],
                       xd_tab[ver[i]], xd_dot, ko, kc, dt, nxt[i], rn[i], u[i], acc[t], cnt[t])
            mu_row = mu_buf[t]
            threshold_row(steady, decay, s, i, hold[i], hold_until[i], mu_row)
            n_iso[i] = 0
            if not out[i]:  # a robot that has left the team makes no more decisions
                n_iso[i] = isolation_events(rn[i], mu_row, track[i], suspect[i], cond_prev[i],
                                            out_l[i])
            if r >= 0:
                for k in range(m):
                    rec_mu[r, i, k] = mu_row[k]
                    rec_rn[r, i, k] = rn[i, k]
                for a in range(n):
                    rec_u[r, i, a] = u[i, a]
        for i in range(m):
            for c in range(n_iso[i]):
                l = out_l[i, c]
                ev[n_ev[0], 0] = s
                ev[n_ev[0], 1] = i
                ev[n_ev[0], 2] = l
                ev[n_ev[0], 3] = 0
                n_ev[0] += 1
                due = register_isolation(i, l, s, suspect[i], resize_at[i], delay_steps,
                                         decide_at[i], grace_steps)
                if due >= 0 and due < next_resize:
                    next_resize = due
                if due < 0 and grace_steps >= 0 and decide_at[i, l] >= 0:
                    next_decide = min(next_decide, decide_at[i, l])
        if s == next_decide:  # end of grace times (rare): decide, then find the next one
            mu_row = mu_buf[0]
            for i in range(m):
                threshold_row(steady, decay, s, i, hold[i], hold_until[i], mu_row)
                cleared, due = grace_decisions(s, rn[i], mu_row, suspect[i], decide_at[i],
                                               resize_at[i], delay_steps, out_l[i])
                for c in range(cleared):
                    ev[n_ev[0], 0] = s
                    ev[n_ev[0], 1] = i
                    ev[n_ev[0], 2] = out_l[i, c]
                    ev[n_ev[0], 3] = 1
                    n_ev[0] += 1
                if due >= 0 and due < next_resize:
                    next_resize = due
            next_decide = NO_DECISION
            for i in range(m):
                for k in range(m):
                    if decide_at[i, k] > s and decide_at[i, k] < next_decide:
                        next_decide = decide_at[i, k]
        apply_input(x, u, gain[j], bias[j], dt)
        for p in range(sent_pending.shape[0]):
            if sent_pending[p, 0] < 0:
                break
            sent[sent_pending[p, 0], sent_pending[p, 1]] = False
            sent_pending[p, 0] = -1
        cur, nxt = nxt, cur
        swapped = not swapped
        s += 1
    if swapped:
        yh[:] = cur
    return s


@njit(cache=True)
def _record_estimates(r, yh, ui, x, track, rec_x, rec_est, rec_xh):  # pragma: no cover
    """Positions, estimates and each observer's worst estimation error at sample ``r``."""
    m, n = x.shape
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
                e = yh[i, k, a] + ui[i, k, a] - x[k, a]
                sq += e * e
                if rec_xh.shape[0] > 0:
                    rec_xh[r, i, k, a] = yh[i, k, a] + ui[i, k, a]
            worst = max(worst, np.sqrt(sq))
        rec_est[r, i] = worst
        for a in range(n):
            rec_x[r, i, a] = x[i, a]


@njit(cache=True)
def thread_id():  # pragma: no cover - compiled
    """Scratch row of the serial build (numba's get_thread_id cannot be cached)."""
    return 0


# One code object, two compilations: serial (cached) for small teams; threads over observer
# rows for large ones, with numba's thread id and no on-disk cache (that would collide).
run_team = njit(cache=True)(_run_team)
run_team_parallel = njit(cache=False, parallel=True)(types.FunctionType(
    _run_team.__code__, {**globals(), "thread_id": get_thread_id}, "_run_team_parallel"))
PARALLEL_FROM = 256  # team size from which the threaded loop pays for its overhead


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
        self.decide_at = np.full((m, m), -1, dtype=np.int64)
        self.excluded: list[frozenset[int]] = [frozenset() for _ in range(m)]


class _Versions:
    """Per-observer inputs that depend on its roster: an index into stacked formation offsets
    (one per distinct roster in use) and its own rows of thresholds."""

    def __init__(self, design: TeamDesign):
        self.design = design
        self.keys: list[frozenset[int]] = []
        self.ver = np.zeros(design.m, dtype=np.int64)
        m = design.m
        self.steady = np.empty((m, m))
        self.decay = np.zeros((0, m, m))
        self._rows: list[frozenset[int] | None] = [None] * m

    def update(self, excluded: list[frozenset[int]]) -> None:
        d = self.design
        keys = list(dict.fromkeys(excluded))
        if keys != self.keys:
            self.keys = keys
            self.off = np.stack([d.plan(k).offsets for k in keys])
        self.ver[:] = [keys.index(e) for e in excluded]
        s_max = max(len(d.plan(k).decay) for k in keys)
        if s_max != len(self.decay):
            self.decay = np.zeros((s_max, d.m, d.m))
            self._rows = [None] * d.m
        for i, key in enumerate(excluded):
            if self._rows[i] == key:
                continue
            plan = d.plan(key)
            self.steady[i] = plan.steady[i]
            self.decay[:, i] = 0.0
            self.decay[: len(plan.decay), i] = plan.decay[:, i]
            self._rows[i] = key


class TeamRunner:
    """The vectorised simulation of one scenario, resumable: :meth:`run` advances it to a
    step (or the end), :meth:`result` returns what it recorded."""

    def __init__(self, design: TeamDesign, inputs: PlantInputs | None = None):
        sc = design.scenario
        m, n = design.m, design.dim
        self.design = design
        self.inputs = inputs if inputs is not None else PlantInputs(design)
        self.state = TeamState(design, self.inputs.x0)
        self.versions = _Versions(design)
        self.versions.update(self.state.excluded)
        self.total = design.n_steps + 1
        self.rec = Recorder(design.n_steps, sc.sim.record_every, m, n, sc.sim.record_estimates)
        self.loop = run_team_parallel if m >= PARALLEL_FROM else run_team
        threads = get_num_threads() if m >= PARALLEL_FROM else 1
        self._scratch = (np.empty((threads, m)), np.zeros(m, dtype=np.int64),
                         np.empty((m, m), dtype=np.int64))
        self._rows = (np.empty((m, n)), np.empty((threads, m, n)), np.empty((threads, m)))
        self._ev = np.zeros((max(4 * m * m, 1024), 4), dtype=np.int64)
        self._n_ev = np.zeros(1, dtype=np.int64)
        self._rn = np.zeros((m, m))
        self.events: list[tuple[int, int, int]] = []
        self.resizes: list[tuple[int, int, int]] = []
        self.step = 0
        self._chunk: tuple[int, int, np.ndarray, np.ndarray, np.ndarray] | None = None

    def run(self, until: int | None = None,
            progress: Callable[[int, int], None] | None = None) -> None:
        """Advance to step ``until`` (exclusive; default: the end)."""
        until = self.total if until is None else min(until, self.total)
        while self.step < until:
            first, count, noise, gain, bias = self._current_chunk()
            self._advance(min(first + count, until), first, noise, gain, bias)
            if progress is not None:
                progress(self.step, self.total)

    def _current_chunk(self):
        if self._chunk is None or self.step >= self._chunk[0] + self._chunk[1]:
            first, count = self.step, min(CHUNK, self.total - self.step)
            self._chunk = (first, count, *self.inputs.chunk(first, count))
        return self._chunk

    def _advance(self, end: int, first: int, noise, gain, bias) -> None:
        d, st, v, rec = self.design, self.state, self.versions, self.rec
        mu_buf, n_iso, out_l = self._scratch
        xd_dot, acc, cnt = self._rows
        while self.step < end:
            pending = st.resize_at[st.resize_at >= 0]
            next_resize = int(pending.min()) if len(pending) else NO_STEP
            deciding = st.decide_at[st.decide_at >= self.step]
            next_decide = int(deciding.min()) if len(deciding) else NO_DECISION
            self.step = self.loop(
                self.step, end, first, st.x, st.yh, st.yh_next, st.ui, st.U, st.u, st.meas,
                st.track, st.sent, st.sent_pending, st.out, v.ver, st.hold, st.hold_until,
                v.off, v.steady, v.decay, d.nbr_ptr, d.nbr_idx, noise, gain, bias,
                d.centroid, d.centroid_rate, d.ko, d.kc, d.dt, st.suspect, st.cond_prev,
                st.resize_at, next_resize, d.delay_steps, st.decide_at, next_decide,
                d.grace_steps, self._ev, self._n_ev, rec.every,
                d.n_steps, rec.x, rec.u, rec.r_norm, rec.mu, rec.est_err, rec.xh, self._rn,
                mu_buf, n_iso, out_l, np.empty((len(v.keys), d.m, d.dim)), xd_dot, acc, cnt)
            self.events.extend(map(tuple, self._ev[: self._n_ev[0]].tolist()))
            self._n_ev[0] = 0
            self._apply_resizes()

    def _apply_resizes(self) -> None:
        st, s, d = self.state, self.step, self.design
        due = np.argwhere(st.resize_at == s)
        if not len(due):
            return
        for i in np.unique(due[:, 0]):  # thresholds held through the transition
            old = d.plan(st.excluded[i])
            new = d.plan(st.excluded[i] | set(due[due[:, 0] == i, 1].tolist()))
            st.hold[i] = np.nan_to_num(old.thresholds_at(s, i), nan=0.0)
            st.hold_until[i] = s + new.hold_steps
        for q, (i, l) in enumerate(due):
            st.track[i, l] = False
            st.sent_pending[q] = (i, l)
            st.resize_at[i, l] = -1
            st.excluded[i] = st.excluded[i] | {int(l)}
            self.resizes.append((s, int(i), int(l)))
        self.versions.update(st.excluded)

    def result(self) -> Result:
        return Result.from_run(self.design, self.rec, self.events, self.resizes,
                               backend="vectorized")


def simulate_team(design: TeamDesign, progress: Callable[[int, int], None] | None = None,
                  inputs: PlantInputs | None = None) -> Result:
    """Run the scenario of ``design`` with the vectorised simulator."""
    runner = TeamRunner(design, inputs)
    runner.run(progress=progress)
    return runner.result()
