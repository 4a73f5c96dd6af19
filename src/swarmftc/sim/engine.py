"""Vectorised team simulator: every robot's period in one compiled loop.

The loop calls the same kernels as :class:`~swarmftc.robot.RobotNode`
(:func:`~swarmftc.core.observer.robot_step` per observer row,
:func:`~swarmftc.core.fdi.isolation_events` and
:func:`~swarmftc.core.fdi.register_isolation`). Messages are the estimate rows of the
previous step, exactly what each robot would have received. It stops only for a resize
(handled here, in Python, like a robot re-planning its roster) or a full event buffer.
"""

from __future__ import annotations

import os
import types
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import get_num_threads, get_thread_id, njit, prange

from ..core.fdi import grace_decisions, isolation_events, register_isolation, threshold_row
from ..core.links import delivered
from ..core.observer import apply_input, excluded_by_neighbours, robot_step
from ..design import TeamDesign
from .events import (
    CLEARED,
    ISOLATED,
    next_decision,
    record_event,
    release_rosters,
    sample_row,
)
from .lanes import LaneState, TrialView, lanes_for, run_blocks
from .plant import CHUNK, PlantInputs
from .recorder import Recorder
from .result import Result

NO_STEP = np.iinfo(np.int64).max
NO_DECISION = np.iinfo(np.int64).max


def _run_team(s, s_end, first, x, yh, yh_next, ui, U, u, meas, track, sent, sent_pending, out,
              pid, hold, hold_until, off_tab, steady, decay_tab, ptr, idx, edge_loss, lossy,
              link_seed, heard, noise, gain, bias, cen, cen_rate, ko, kc, dt, suspect,
              cond_prev, resize_at, next_resize, delay_steps, decide_at, next_decide,
              grace_steps, ev, n_ev, every, last, rec_x, rec_u, rec_rn, rec_mu, rec_est,
              rec_xh, rn, mu_buf, n_iso, out_l, xd_tab, xd_dot, acc, cnt):  # pragma: no cover
    """Advance the team from step ``s`` until ``s_end``, a due resize or a full event buffer.

    State arrays (x, yh, ui, U, track, suspect, cond_prev, resize_at, out) are updated in
    place; ``yh_next`` is scratch. ``pid`` (m,): each observer's plan (roster) in the shared
    tables off_tab (P, m, n) and decay_tab (P, S, m, m); ``steady`` (m, m): each observer's
    own row of steady thresholds. In-neighbours are CSR (ptr, idx); with ``lossy`` a message
    on in-link e is lost with probability ``edge_loss[e]`` (:func:`delivered` with
    ``link_seed``) and the neighbours heard are gathered in ``heard`` (threads, max degree).
    ``sent`` (m, m) bool is each robot's roster as carried by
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
        r = sample_row(s, every, last, rec_x.shape[0])
        if r >= 0:
            _record_estimates(r, cur, ui, x, track, rec_x, rec_est, rec_xh)
        for i in prange(m):
            t = thread_id()
            nb = idx[ptr[i]:ptr[i + 1]]
            if lossy:  # this period's messages that arrived
                c = 0
                for e in range(ptr[i], ptr[i + 1]):
                    if delivered(link_seed, idx[e], i, s, edge_loss[e]):
                        heard[t, c] = idx[e]
                        c += 1
                nb = heard[t, :c]
            if not out[i] and excluded_by_neighbours(nb, nb, sent, track[i], i):
                out[i] = True
            robot_step(cur, i, nb, nb, sent, track[i], i, not out[i], meas[i], U[i], ui[i],
                       xd_tab[pid[i]], xd_dot, ko, kc, dt, nxt[i], rn[i], u[i], acc[t], cnt[t])
            mu_row = mu_buf[t]
            threshold_row(steady, decay_tab[pid[i]], s, i, hold[i], hold_until[i], mu_row)
            n_iso[i] = 0
            if not out[i]:  # a robot that has left the team makes no more decisions
                n_iso[i] = isolation_events(rn[i], mu_row, track[i], suspect[i], cond_prev[i],
                                            out_l[i])
            if r >= 0:
                if rec_rn.shape[0] > 0:
                    for k in range(m):
                        rec_mu[r, i, k] = mu_row[k]
                        rec_rn[r, i, k] = rn[i, k]
                for a in range(n):
                    rec_u[r, i, a] = u[i, a]
        for i in range(m):
            for c in range(n_iso[i]):
                l = out_l[i, c]
                n_ev[0] = record_event(ev, n_ev[0], s, i, l, ISOLATED)
                due = register_isolation(i, l, s, suspect[i], resize_at[i], delay_steps,
                                         decide_at[i], grace_steps)
                if due >= 0 and due < next_resize:
                    next_resize = due
                if due < 0 and grace_steps >= 0 and decide_at[i, l] >= 0:
                    next_decide = min(next_decide, decide_at[i, l])
        if s == next_decide:  # end of grace times (rare): decide, then find the next one
            mu_row = mu_buf[0]
            for i in range(m):
                threshold_row(steady, decay_tab[pid[i]], s, i, hold[i], hold_until[i],
                              mu_row)
                cleared, due = grace_decisions(s, rn[i], mu_row, suspect[i], decide_at[i],
                                               resize_at[i], delay_steps, out_l[i])
                for c in range(cleared):
                    n_ev[0] = record_event(ev, n_ev[0], s, i, out_l[i, c], CLEARED)
                if due >= 0 and due < next_resize:
                    next_resize = due
            next_decide = next_decision(decide_at, s)
        apply_input(x, u, gain[j], bias[j], dt)
        release_rosters(sent_pending, sent)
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


# One code object, two compilations: serial (cached) for small teams, the kernels inlined;
# threads over observer rows for large ones, with numba's thread id, the kernels called
# (inlined there they ran about 40% slower at N = 1000) and no on-disk cache (it would
# collide).
run_team = njit(cache=True)(_run_team)
_CALLED = {name: njit(cache=False)(fn.py_func) for name, fn in [
    ("robot_step", robot_step), ("threshold_row", threshold_row),
    ("isolation_events", isolation_events), ("excluded_by_neighbours", excluded_by_neighbours),
    ("delivered", delivered)]}
run_team_parallel = njit(cache=False, parallel=True)(types.FunctionType(
    _run_team.__code__, {**globals(), **_CALLED, "thread_id": get_thread_id},
    "_run_team_parallel"))
PARALLEL_FROM = 256  # team size from which the threaded loop pays for its overhead
DRAW_THREADS = os.cpu_count() or 1   # threads drawing a batch's noise
CHUNK_VALUES = 2**23  # largest batch noise chunk, values (64 MiB; bias the same, gain less)


class BatchState:
    """Mutable state of B trials of one team, batch first (positions by roster position)."""

    def __init__(self, design: TeamDesign, x0: np.ndarray):
        b, m, n = len(x0), design.m, design.dim
        self.x = np.array(x0, dtype=float)
        self.yh = np.broadcast_to(design.initial_estimate_row(), (b, m, m, n)).copy()
        self.yh_next = np.empty_like(self.yh)
        self.ui = np.zeros((b, m, m, n))
        self.U = np.zeros((b, m, n))
        self.u = np.zeros((b, m, n))
        self.meas = np.zeros((b, m, n))
        self.track = np.ones((b, m, m), dtype=np.bool_)
        self.sent = np.ones((b, m, m), dtype=np.bool_)
        self.sent_pending = np.full((b, m * m, 2), -1, dtype=np.int64)
        self.out = np.zeros((b, m), dtype=np.bool_)
        self.pid = np.zeros((b, m), dtype=np.int64)
        self.steady = np.broadcast_to(design.plan().steady, (b, m, m)).copy()
        self.hold = np.zeros((b, m, m))
        self.hold_until = np.zeros((b, m), dtype=np.int64)
        self.suspect = np.zeros((b, m, m), dtype=np.bool_)
        self.cond_prev = np.zeros((b, m, m), dtype=np.bool_)
        self.resize_at = np.full((b, m, m), -1, dtype=np.int64)
        self.decide_at = np.full((b, m, m), -1, dtype=np.int64)
        self.excluded = [[frozenset() for _ in range(m)] for _ in range(b)]

    def resizing(self, steps: np.ndarray) -> np.ndarray:
        """(B,) bool: the trials with a resize due at their step ``steps`` (B,)."""
        return (self.resize_at == steps[:, None, None]).any(axis=(1, 2))

    def trial(self, b: int) -> TrialView:
        """Trial b's roster state (views)."""
        return TrialView(self.resize_at[b], self.track[b], self.hold[b], self.steady[b],
                         self.pid[b], self.hold_until[b], self.sent_pending[b])


class PlanTable:
    """The rosters in use (shared by every trial of a batch), stacked for the compiled loop:
    formation offsets (P, m, n) and decaying thresholds (P, S, m, m), by plan id."""

    def __init__(self, design: TeamDesign):
        self.design = design
        self.keys: list[frozenset[int]] = []
        self.index: dict[frozenset[int], int] = {}
        self.id(frozenset())

    def id(self, excluded: frozenset[int]) -> int:
        """Plan id of the roster without ``excluded`` positions (added when first needed)."""
        if excluded not in self.index:
            self.index[excluded] = len(self.keys)
            self.keys.append(excluded)
            self._stack()
        return self.index[excluded]

    def _stack(self) -> None:
        d = self.design
        plans = [d.plan(k) for k in self.keys]
        self.off = np.stack([p.offsets for p in plans])
        self.decay = np.zeros((len(plans), max(len(p.decay) for p in plans), d.m, d.m))
        for v, p in enumerate(plans):
            self.decay[v, : len(p.decay)] = p.decay


def _run_batch(steps, s_end, first, x, yh, yh_next, ui, U, u, meas, track, sent, sent_pending,
               out, pid, hold, hold_until, off_tab, steady, decay_tab, ptr, idx, edge_loss,
               lossy, link_seed, heard, noise, gain, bias, cen, cen_rate, ko, kc, dt, suspect,
               cond_prev, resize_at, next_resize, delay_steps, decide_at, next_decide,
               grace_steps, ev, n_ev, every, last, rec_x, rec_u, rec_rn, rec_mu, rec_est,
               rec_xh, rn, mu_buf, n_iso, out_l, xd_tab, xd_dot, acc,
               cnt):  # pragma: no cover - compiled
    """:func:`_run_team` for each trial b (arrays batch first), trials spread over threads."""
    for b in prange(steps.shape[0]):
        if steps[b] < s_end:
            steps[b] = run_team(
                steps[b], s_end, first, x[b], yh[b], yh_next[b], ui[b], U[b], u[b], meas[b],
                track[b], sent[b], sent_pending[b], out[b], pid[b], hold[b], hold_until[b],
                off_tab, steady[b], decay_tab, ptr, idx, edge_loss, lossy, link_seed[b],
                heard[b], noise[b], gain[b], bias[b], cen,
                cen_rate, ko, kc, dt, suspect[b], cond_prev[b], resize_at[b], next_resize[b],
                delay_steps, decide_at[b], next_decide[b], grace_steps, ev[b], n_ev[b], every,
                last, rec_x[b], rec_u[b], rec_rn[b], rec_mu[b], rec_est[b], rec_xh[b], rn[b],
                mu_buf[b], n_iso[b], out_l[b], xd_tab[b], xd_dot[b], acc[b], cnt[b])


run_batch = njit(cache=True, parallel=True)(_run_batch)


class BatchRunner:
    """B trials of one team (per-trial noise, start and faults), resumable.

    Trials share the design (graph, gains, thresholds, ``Delta_d_max``); each has its own
    :class:`~swarmftc.sim.plant.PlantInputs`. One trial runs the per-trial loop directly
    (threads over observer rows for large teams); several run it in threads over trials.
    A trial of a batch gives the same numbers as the same trial run alone.
    """

    def __init__(self, design: TeamDesign, inputs: list[PlantInputs], *,
                 record_every: int | None = None, residuals: bool = True,
                 estimates: bool | None = None, lanes: bool | None = None):
        """lanes: run the trials as SIMD lanes (:mod:`swarmftc.sim.lanes`); default for
        two or more trials of a team under ``PARALLEL_FROM`` robots."""
        sc = design.scenario
        m, n = design.m, design.dim
        self.design = design
        self.n_trials = len(inputs)
        self.lanes = (len(inputs) >= 2 and m < PARALLEL_FROM) if lanes is None else lanes
        if self.lanes:  # whole blocks: padded with copies of the last trial, not reported
            self.lane_count = lanes_for(len(inputs), get_num_threads())
            inputs = list(inputs) + [inputs[-1]] * (-len(inputs) % self.lane_count)
        trials = len(inputs)
        self.inputs = inputs
        self.plans = PlanTable(design)
        x0 = np.stack([p.x0 for p in inputs])
        self.state = (LaneState(design, x0, self.lane_count) if self.lanes
                      else BatchState(design, x0))
        self.total = design.n_steps + 1
        every = sc.sim.record_every if record_every is None else record_every
        estimates = sc.sim.record_estimates if estimates is None else estimates
        self.rec = [Recorder(design.n_steps, every, m, n, estimates, residuals)
                    for _ in range(trials)]
        self._rec_arrays = tuple(np.stack([getattr(r, f) for r in self.rec])
                                 for f in ("x", "u", "r_norm", "mu", "est_err", "xh"))
        for b, r in enumerate(self.rec):  # each trial's recorder views the stacked arrays
            r.x, r.u, r.r_norm, r.mu, r.est_err, r.xh = (a[b] for a in self._rec_arrays)
        threaded = trials == 1 and m >= PARALLEL_FROM
        self.loop = run_team_parallel if threaded else run_batch
        threads = get_num_threads() if threaded else 1
        degree = int(np.diff(design.nbr_ptr).max(initial=1))
        if self.lanes:
            self._block_steps = np.zeros(trials // self.lane_count, dtype=np.int64)
            self._fpos = _fault_positions(inputs)
            self._egrp, self._erep = _effect_groups(inputs)
        else:
            self._scratch = (np.empty((trials, threads, m)),
                             np.zeros((trials, m), dtype=np.int64),
                             np.empty((trials, m, m), dtype=np.int64))
            self._rows = (np.empty((trials, m, n)), np.empty((trials, threads, m, n)),
                          np.empty((trials, threads, m)))
            self._rn = np.zeros((trials, m, m))
            self._heard = np.zeros((trials, threads, degree), dtype=np.int64)
        self._ev = np.zeros((trials, max(4 * m * m, 1024), 4), dtype=np.int64)
        self._n_ev = np.zeros((trials, 1), dtype=np.int64)
        self._lossy = bool(np.any(design.edge_loss > 0))
        self._link_seed = np.array([p.seed for p in inputs], dtype=np.int64)
        self.events: list[list[tuple[int, ...]]] = [[] for _ in range(trials)]
        self.resizes: list[list[tuple[int, int, int]]] = [[] for _ in range(trials)]
        self.steps = np.zeros(trials, dtype=np.int64)
        self._chunk = None
        self._buffers = None
        # steps per chunk: CHUNK, or fewer so that a batch's inputs stay under CHUNK_VALUES
        rows, width = (len(self._erep), self._fpos.shape[1] * n) if self.lanes else (trials,
                                                                                    m * n)
        self._chunk_len = max(16, min(CHUNK, CHUNK_VALUES // (rows * width)))

    @property
    def step(self) -> int:
        return int(self.steps.min())

    def run(self, until: int | None = None,
            progress: Callable[[int, int], None] | None = None) -> None:
        """Advance every trial to step ``until`` (exclusive; default: the end)."""
        until = self.total if until is None else min(until, self.total)
        while self.step < until:
            first, count, noise, gain, bias = self._current_chunk()
            self._advance(min(first + count, until), first, noise, gain, bias)
            if progress is not None:
                progress(self.step, self.total)

    def _current_chunk(self):
        """Inputs of the chunk holding the slowest trial's step, drawn straight into the
        batch's arrays (allocated once): noise, gain and bias of every robot, or, for
        lanes (which draw their noise in the loop), gain and bias of the robots with
        faults."""
        if self._chunk is None or self.step >= self._chunk[0] + self._chunk[1]:
            first = self.step
            count = min(self._chunk_len, self.total - first)
            d, b, size = self.design, len(self.inputs), self._chunk_len
            if self._buffers is None and self.lanes:  # one row per set of faults
                e, f = len(self._erep), self._fpos.shape[1]
                self._buffers = (None, np.empty((e, size, f)), np.empty((e, size, f, d.dim)))
            elif self._buffers is None:
                self._buffers = (np.empty((b, size, d.m, d.dim)), np.empty((b, size, d.m)),
                                 np.empty((b, size, d.m, d.dim)))
            noise, gain, bias = self._buffers

            def draw(b: int) -> None:
                self.inputs[b].chunk_into(first, noise[b, :count], gain[b, :count],
                                          bias[b, :count])

            if self.lanes:
                for e, b in enumerate(self._erep):
                    self.inputs[b].effects_into(first, gain[e, :count], bias[e, :count],
                                                self._fpos[b])
            elif len(self.inputs) < 2 * DRAW_THREADS:
                for b in range(len(self.inputs)):
                    draw(b)
            else:  # numpy draws normals without the GIL: trials in threads
                with ThreadPoolExecutor(DRAW_THREADS) as pool:
                    list(pool.map(draw, range(len(self.inputs))))
            self._chunk = (first, count, noise, gain, bias)
        return self._chunk

    def _advance(self, end: int, first: int, noise, gain, bias) -> None:
        if self.lanes:
            self._advance_lanes(end, first, gain, bias)
            return
        d, st, plans = self.design, self.state, self.plans
        mu_buf, n_iso, out_l = self._scratch
        xd_dot, acc, cnt = self._rows
        rx, ru, rrn, rmu, rest, rxh = self._rec_arrays
        while np.any(self.steps < end):
            next_resize = np.where(st.resize_at >= 0, st.resize_at, NO_STEP).min(axis=(1, 2))
            ahead = st.decide_at >= self.steps[:, None, None]
            next_decide = np.where(ahead, st.decide_at, NO_DECISION).min(axis=(1, 2))
            xd_tab = np.empty((len(self.steps), len(plans.keys), d.m, d.dim))
            args = (st.x, st.yh, st.yh_next, st.ui, st.U, st.u, st.meas, st.track, st.sent,
                    st.sent_pending, st.out, st.pid, st.hold, st.hold_until, plans.off,
                    st.steady, plans.decay, d.nbr_ptr, d.nbr_idx, d.edge_loss, self._lossy,
                    self._link_seed, self._heard, noise, gain, bias,
                    d.centroid, d.centroid_rate, d.ko, d.kc, d.dt, st.suspect, st.cond_prev,
                    st.resize_at, next_resize, d.delay_steps, st.decide_at, next_decide,
                    d.grace_steps, self._ev, self._n_ev, self.rec[0].every, d.n_steps, rx, ru,
                    rrn, rmu, rest, rxh, self._rn, mu_buf, n_iso, out_l, xd_tab, xd_dot, acc,
                    cnt)
            if self.loop is run_team_parallel:  # one large team: threads over observers
                shared = {id(a) for a in (plans.off, plans.decay, d.nbr_ptr, d.nbr_idx,
                                          d.edge_loss, d.centroid, d.centroid_rate)}
                one = [a[0] if isinstance(a, np.ndarray) and id(a) not in shared else a
                       for a in args]
                self.steps[0] = self.loop(int(self.steps[0]), end, first, *one)
            else:
                run_batch(self.steps, end, first, *args)
            for b in np.flatnonzero(self._n_ev[:, 0]):
                self.events[b].extend(map(tuple, self._ev[b, : self._n_ev[b, 0]].tolist()))
                self._n_ev[b, 0] = 0
            for b in np.flatnonzero(st.resizing(self.steps)):
                self._apply_resizes(b)

    def _advance_lanes(self, end: int, first: int, gain, bias) -> None:
        d, st, plans, L = self.design, self.state, self.plans, self.lane_count
        rx, ru, rrn, rmu, rest, rxh = self._rec_arrays
        n_ev = self._n_ev.reshape(-1)
        while np.any(self._block_steps < end):
            next_resize = np.where(st.resize_at >= 0, st.resize_at, NO_STEP).min(axis=(1, 2))
            ahead = st.decide_at >= self._block_steps[:, None, None, None]
            next_decide = np.where(ahead, st.decide_at, NO_DECISION).min(axis=(1, 2))
            run_blocks(self._block_steps, end, first, st.x, st.yh, st.yh_next, st.ui, st.U,
                       st.u, st.track, st.sent, st.sent_pending, st.out, st.pid, st.hold,
                       st.hold_until, plans.off, st.steady, plans.decay, d.nbr_ptr, d.nbr_idx,
                       d.edge_loss, self._lossy, self._link_seed, d.scenario.noise.std,
                       self._fpos, self._egrp, gain, bias, d.centroid, d.centroid_rate, d.ko,
                       d.kc, d.dt, st.suspect, st.cond_prev, st.resize_at, next_resize.reshape(-1),
                       d.delay_steps, st.decide_at, next_decide.reshape(-1), d.grace_steps,
                       self._ev, n_ev, self.rec[0].every, d.n_steps, rx, ru, rrn, rmu, rest,
                       rxh)
            self.steps[:] = np.repeat(self._block_steps, L)
            for b in np.flatnonzero(n_ev):
                self.events[b].extend(map(tuple, self._ev[b, : n_ev[b]].tolist()))
                n_ev[b] = 0
            for b in np.flatnonzero(st.resizing(self.steps)):
                self._apply_resizes(b)

    def _apply_resizes(self, b: int) -> None:
        st, s, d = self.state, int(self.steps[b]), self.design
        v = st.trial(b)
        rows, cols = np.nonzero(v.resize_at == s)
        if not len(rows):
            return
        rows, cols = rows.tolist(), cols.tolist()
        for i in sorted(set(rows)):  # thresholds held through the transition
            old = d.plan(st.excluded[b][i])
            key = st.excluded[b][i].union(c for r, c in zip(rows, cols) if r == i)
            new = d.plan(key)
            v.hold[i] = _finite(old.thresholds_at(s, i))
            v.hold_until[i] = s + new.hold_steps
            st.excluded[b][i] = key
            v.pid[i] = self.plans.id(key)
            v.steady[i] = new.steady[i]
        for q, (i, l) in enumerate(zip(rows, cols)):
            v.track[i, l] = False
            v.sent_pending[q] = (i, l)
            v.resize_at[i, l] = -1
            self.resizes[b].append((s, i, l))

    def result(self, trial: int = 0) -> Result:
        return Result.from_run(self.design, self.rec[trial], self.events[trial],
                               self.resizes[trial], backend="vectorized",
                               faults=self.inputs[trial].faults)


_FMAX = np.finfo(float).max


def _finite(h: np.ndarray) -> np.ndarray:
    """``np.nan_to_num(h, nan=0.0)`` (NaN -> 0, +-inf -> +-max float), in half the time."""
    out = np.clip(h, -_FMAX, _FMAX)
    out[np.isnan(out)] = 0.0
    return out


def _fault_positions(inputs: list[PlantInputs]) -> np.ndarray:
    """(B, F) roster positions each trial's faults touch, -1 padded (F >= 1)."""
    sets = [sorted(set(p.fault_positions)) for p in inputs]
    out = np.full((len(inputs), max([1] + [len(s) for s in sets])), -1, dtype=np.int64)
    for b, pos in enumerate(sets):
        out[b, : len(pos)] = pos
    return out


def _effect_groups(inputs: list[PlantInputs]) -> tuple[np.ndarray, list[int]]:
    """Trials with the very same fault objects share one row of fault effects: each
    trial's row (B,) and one trial per row."""
    rows: dict[tuple[int, ...], int] = {}
    rep: list[int] = []
    grp = np.empty(len(inputs), dtype=np.int64)
    for b, p in enumerate(inputs):
        key = tuple(map(id, p.faults))
        if key not in rows:
            rows[key] = len(rep)
            rep.append(b)
        grp[b] = rows[key]
    return grp, rep


def simulate_team(design: TeamDesign, progress: Callable[[int, int], None] | None = None,
                  inputs: PlantInputs | None = None) -> Result:
    """Run the scenario of ``design`` with the vectorised simulator."""
    runner = TeamRunner(design, inputs)
    runner.run(progress=progress)
    return runner.result()


class TeamRunner(BatchRunner):
    """One run of a scenario: a batch of one trial (its seed and faults are the scenario's)."""

    def __init__(self, design: TeamDesign, inputs: PlantInputs | None = None, **record):
        super().__init__(design, [inputs if inputs is not None else PlantInputs(design)],
                         **record)
