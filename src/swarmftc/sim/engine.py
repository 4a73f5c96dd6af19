"""Vectorised team simulator: every robot's period in one compiled loop.

The loop runs the period of :mod:`swarmftc.core.period` over observer rows, exactly as
:class:`~swarmftc.robot.RobotNode` runs it for its own row, on the named records of
:mod:`swarmftc.core.records`. Messages are the estimate rows of the previous step, exactly
what each robot would have received. It stops only for a resize (handled here, in Python,
like a robot re-planning its roster), a full event buffer, or, with a plant that is not
compiled inline (:mod:`swarmftc.plants`), after every period for the plant's step.
"""

from __future__ import annotations

import os
import types
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np
from numba import get_num_threads, get_thread_id, njit, prange

from ..core.agreement import agree
from ..core.links import delivered
from ..core.observer import robot_step_in_passes
from ..core.period import desired_positions, observer_period, observer_schedule
from ..core.records import (
    NO_STEP,
    CompiledEntry,
    Events,
    Heard,
    Inputs,
    Observers,
    PlantState,
    Recording,
    Rosters,
    Schedule,
    Scratch,
    new_schedule,
    new_scratch,
    stack_plans,
    take,
    team_record,
)
from ..core.safety import safety_period
from ..core.sequential import record_statistics
from ..design import TeamDesign
from ..faults import has_wheel_faults
from ..plants import inline_model, make_plant
from ..plants.inline import SINGLE_INTEGRATOR, UNICYCLE, plant_period
from ..plants.unicycle import start_headings
from .events import (
    CLEARED,
    ISOLATED,
    next_decision,
    record_event,
    release_rosters,
    sample_row,
)
from .lanes import Effects, LaneState, lanes_for, run_blocks
from .plant import CHUNK, PlantInputs
from .recorder import Recorder
from .result import Result


def _run_team(s, s_end, plant, obs, ros, fdi, plans, team, inputs, rec, events,
              scr):  # pragma: no cover - compiled
    """Advance one trial from step ``s`` until ``s_end``, a due resize (``fdi.due[0]``)
    or a full event buffer; returns the next step to run.

    Records as in :mod:`swarmftc.core.records`, one trial's; state is updated in place
    (``obs.yh_next`` is the swap buffer). The period is :mod:`swarmftc.core.period`'s, over
    observer rows: measure, desired positions, each observer's period (its in-neighbours'
    messages of the previous period, less those the links lose), events and schedule,
    the plant (inline if ``team.integrate``: :mod:`swarmftc.plants.inline`), rosters
    reaching the messages. Inputs (noise, fault effects) start at step ``inputs.first``.
    """
    # record fields once, here (see core.period.observer_period on reference counts)
    x = plant.x
    m, n = x.shape
    ptr, idx, lossy, integrating = team.ptr, team.idx, team.lossy, team.integrate
    ev, n_ev, due = events.rows, events.count, fdi.due
    ui, U, u, meas, rn = obs.ui, obs.U, obs.u, obs.meas, obs.rn
    track, sent, pending = ros.track, ros.sent, ros.pending
    first, noise, seed = inputs.first, inputs.noise, inputs.seed
    every, last, samples = rec.every, rec.last, rec.x.shape[0]
    heard, heard_ptr, mu = scr.heard, scr.heard_ptr, scr.mu
    safe = team.safety[0] > 0.0   # the safety filter on every command ([safety])
    for e in range(idx.shape[0]):  # every in-link delivers (lossy links: redrawn each period)
        heard[e] = idx[e]
    for e in range(ptr.shape[0]):
        heard_ptr[e] = ptr[e]
    cur = obs.yh
    nxt = obs.yh_next
    swapped = False
    while s < s_end:
        if s == due[0] or n_ev[0] + 2 * m * m > ev.shape[0]:
            break
        j = s - first
        now = Observers(cur, nxt, ui, U, u, meas, rn)
        for i in range(m):
            for a in range(n):
                meas[i, a] = x[i, a] + noise[j, i, a]
        desired_positions(s, team, plans, scr)
        r = sample_row(s, every, last, samples)
        if r >= 0:
            _record_estimates(r, now, plant, track, rec)
        if lossy:  # this period's messages that arrived
            _delivered_links(s, team, seed, heard, heard_ptr)
        links = Heard(cur, sent, heard_ptr, heard, heard)
        for i in prange(m):
            t = thread_id()
            # int64 and a bool, in both builds and in the robot's (prange's index is
            # uint64, constants are literals): the called kernels compile once
            slot, decide = np.int64(i), np.bool_(True)
            if observer_period(s, slot, slot, links, now, ros, fdi, plans, team, scr, t,
                               decide):
                observer_schedule(s, slot, slot, now, fdi, scr, team, t, decide)
            if r >= 0:
                _record_observer(r, s, slot, now, mu[t], fdi, track[slot], rec)
        _bookkeeping(s, fdi, scr, events)
        if safe:
            safety_period(plant, now, ros, fdi, team, scr)
        if r >= 0:  # the commands as applied
            for i in range(m):
                for a in range(n):
                    rec.u[r, i, a] = u[i, a]
        if integrating:
            plant_period(plant, u, inputs, j, team)
        release_rosters(pending, sent)
        cur, nxt = nxt, cur
        swapped = not swapped
        s += 1
    if swapped:
        _copy_into(obs.yh, cur)
    return s


@njit(cache=True)
def _copy_into(dst, src):  # pragma: no cover - compiled
    """``dst[...] = src`` for (m, m, n) arrays that do not overlap (no temporary)."""
    for i in range(dst.shape[0]):
        for k in range(dst.shape[1]):
            for a in range(dst.shape[2]):
                dst[i, k, a] = src[i, k, a]


@njit(cache=True, inline="always")
def _bookkeeping(s, fdi, scr, events):  # pragma: no cover - compiled
    """After every observer's period: its events in order (isolations, then clearances)
    and the trial's next resize and grace decision (``fdi.due``)."""
    due, decide_at, ev, n_ev = fdi.due, fdi.decide_at, events.rows, events.count
    n_iso, iso, n_clr, clr, scheduled = scr.n_iso, scr.iso, scr.n_clr, scr.clr, scr.due
    m = n_iso.shape[0]
    grace_due = s == due[1]
    for i in range(m):
        for c in range(n_iso[i]):
            l = iso[i, c]
            n_ev[0] = record_event(ev, n_ev[0], s, i, l, ISOLATED)
            if decide_at[i, l] >= 0:
                due[1] = min(due[1], decide_at[i, l])
        if scheduled[i] >= 0:   # a drop scheduled: its step goes out with the messages,
            due[0] = min(due[0], s + 1)   # which Python lets teammates take next period
    for i in range(m):
        for c in range(n_clr[i]):
            n_ev[0] = record_event(ev, n_ev[0], s, i, clr[i, c], CLEARED)
    if grace_due:  # decided: find the next one
        due[1] = next_decision(decide_at, s)


@njit(cache=True)
def _delivered_links(s, team, seed, idx, ptr):  # pragma: no cover - compiled
    """The in-links whose messages of period ``s`` arrived
    (:func:`~swarmftc.core.links.delivered`), as CSR into ``idx`` (E,) and ``ptr`` (m + 1,)."""
    c = 0
    ptr[0] = 0
    for i in range(team.ptr.shape[0] - 1):
        for e in range(team.ptr[i], team.ptr[i + 1]):
            if delivered(seed, team.idx[e], i, s, team.edge_loss[e]):
                idx[c] = team.idx[e]
                c += 1
        ptr[i + 1] = c


@njit(cache=True)
def _record_observer(r, s, i, obs, mu, fdi, track, rec):  # pragma: no cover - compiled
    """Observer i's residual norms and thresholds ``mu`` (m,) at sample ``r`` of step
    ``s``, and its sequential tests' statistics if recorded (its roster ``track`` (m,)); a
    function of its own: written in a parallel loop's body, numba dropped the stores."""
    if rec.rn.shape[0] > 0:
        cols = rec.cols
        for c in range(cols.shape[0]):
            rec.mu[r, i, c] = mu[cols[c]]
            rec.rn[r, i, c] = obs.rn[i, cols[c]]
    if rec.stat.shape[0] > 0:
        record_statistics(fdi.seq_stat[i], fdi.seq_limit[i], s >= fdi.seq_arm_at[i], track,
                          rec.cols, rec.stat[r, i], rec.stat_limit[r, i])


@njit(cache=True)
def _record_estimates(r, obs, plant, track, rec):  # pragma: no cover - compiled
    """Positions (and headings), estimates and each observer's worst estimation error at
    sample ``r``."""
    x = plant.x
    m, n = x.shape
    if rec.heading.shape[0] > 0:
        for i in range(m):
            rec.heading[r, i] = plant.heading[i]
    yh, ui = obs.yh, obs.ui
    for i in range(m):
        worst = 0.0
        for k in range(m):
            if not track[i, k]:
                if rec.xh.shape[0] > 0:
                    for a in range(n):
                        rec.xh[r, i, k, a] = np.nan
                continue
            sq = 0.0
            for a in range(n):
                e = yh[i, k, a] + ui[i, k, a] - x[k, a]
                sq += e * e
                if rec.xh.shape[0] > 0:
                    rec.xh[r, i, k, a] = yh[i, k, a] + ui[i, k, a]
            worst = max(worst, np.sqrt(sq))
        rec.est[r, i] = worst
        for a in range(n):
            rec.x[r, i, a] = x[i, a]


@njit(cache=True)
def thread_id():  # pragma: no cover - compiled
    """Scratch row of the serial build (the threaded build calls numba's get_thread_id);
    int64, not a literal 0, so that the kernels it is passed to compile once for both."""
    return np.int64(0)


# One code object, two compilations: serial for small teams, the period inlined; threads
# over observer rows for large ones, with numba's thread id and the observer's period
# called (inlined there the kernels ran about 40% slower at N = 1000, and without reference
# counts the lossy 256-robot golden case lost events). Both cached: the threaded copies
# carry names of their own (numba names a cache file by the function's qualified name,
# and the same name would load the other build).
#
# _nrt=False: the loop allocates nothing, and every array it touches belongs to the records
# its caller holds for the whole call, so it needs no reference counts. With them, numba
# counts a reference for each record field and row view an inlined kernel takes (pairs its
# pruning pass leaves in place across the kernels' branches): 73 counter calls per robot
# and period at N = 5 (callgrind), almost half the period's time (1.75 -> 0.92 us).
run_team = njit(cache=True, _nrt=False)(_run_team)


def _renamed(fn, name: str, namespace: dict | None = None):
    """A copy of the function ``fn`` named ``name`` (its cache files are its own), with
    its globals and ``namespace`` over them."""
    copy = types.FunctionType(fn.__code__, {**fn.__globals__, **(namespace or {})}, name)
    copy.__qualname__ = name
    return copy


# the threaded build (large teams) runs each observer's robots in passes over its row
_CALLED = {"observer_period": njit(cache=True, _nrt=False)(
    _renamed(observer_period.py_func, "observer_period_called",
             {"robot_step": robot_step_in_passes}))}
run_team_parallel = njit(cache=True, parallel=True, _nrt=False)(_renamed(
    _run_team, "_run_team_parallel", {**_CALLED, "thread_id": get_thread_id}))
PARALLEL_FROM = 256  # team size from which the threaded loop pays for its overhead
DRAW_THREADS = os.cpu_count() or 1   # threads drawing a batch's noise
CHUNK_VALUES = 2**23  # largest batch noise chunk, values (64 MiB; bias the same, gain less)


class BatchState:
    """Mutable state of B trials of one team as records, batch first (positions by roster
    position): ``plant``, ``obs``, ``ros``, ``fdi`` (:mod:`swarmftc.core.records`)."""

    def __init__(self, design: TeamDesign, x0: np.ndarray, model: int = 0, seeds=None):
        """model: the inline plant (:mod:`swarmftc.plants.inline`); seeds (B,): the trials'
        seeds (a unicycle's random start headings)."""
        b, m, n = len(x0), design.m, design.dim
        heading = start_headings(design, b, seeds) if model == UNICYCLE else np.zeros((b, m))
        safe = design.scenario.safety is not None
        x = np.array(x0, dtype=float)
        self.plant = PlantState(x, heading, np.zeros((b, m), dtype=np.int64),
                                x.copy() if safe else np.zeros((b, m, 0)),
                                np.zeros((b, m, 2), dtype=np.int64))
        yh = np.broadcast_to(design.initial_estimate_row(), (b, m, m, n)).copy()
        self.obs = Observers(yh, np.empty_like(yh), np.zeros((b, m, m, n)),
                             np.zeros((b, m, n)), np.zeros((b, m, n)), np.zeros((b, m, n)),
                             np.zeros((b, m, m)))
        self.ros = Rosters(np.ones((b, m, m), dtype=np.bool_), np.ones((b, m, m), dtype=np.bool_),
                           np.full((b, m * m, 2), -1, dtype=np.int64),
                           np.zeros((b, m), dtype=np.bool_), np.zeros((b, m), dtype=np.int64),
                           np.broadcast_to(design.plan().steady, (b, m, m)).copy(),
                           np.zeros((b, m, m)), np.zeros((b, m), dtype=np.int64))
        self.fdi = new_schedule((b, m, m), seq=design.detectors.state((b, m)))
        self.excluded = [[frozenset() for _ in range(m)] for _ in range(b)]

    @property
    def x(self) -> np.ndarray:
        """(B, m, n) m: the positions the loops integrate (and measure)."""
        return self.plant.x

    @property
    def clipped(self) -> np.ndarray:
        """(B, m) int64: each trial's periods with a unicycle's wheel clipped, per robot
        (as :attr:`~swarmftc.sim.lanes.LaneState.clipped`)."""
        return self.plant.clipped

    def scheduled(self) -> np.ndarray:
        """(B,) bool: the trials with a drop scheduled (their messages carry it)."""
        return (self.fdi.resize_at >= 0).any(axis=(1, 2))

    def requested(self, steps: np.ndarray) -> np.ndarray:
        """(B,) bool: the trials whose loop stopped at their step ``steps`` (B,) for them
        (a resize due, a drop just scheduled or still spreading)."""
        return self.fdi.due[:, 0] == steps

    def resizing(self, steps: np.ndarray) -> np.ndarray:
        """(B,) bool: the trials that may have a resize due at their step ``steps`` (B,),
        those whose earliest scheduled resize (``fdi.due[:, 0]``, kept by the loops) is
        now. (The loops stop at it, so no resize at ``steps`` is missed; one cancelled
        since is found absent by ``_apply_resizes``.)"""
        return self.fdi.due[:, 0] == steps

    def trial(self, b: int) -> TrialView:
        """Trial b's roster state (views)."""
        return TrialView(take(self.ros, b), self.fdi.resize_at[b])

    def trial_schedule(self, b: int) -> Schedule:
        """Trial b's FDI schedule (views; its resizes restart the sequential tests)."""
        return take(self.fdi, b)


class PlanTable:
    """The rosters in use (shared by every trial of a batch), stacked for the compiled loop
    as :class:`~swarmftc.core.records.Plans` by plan id."""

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
        self.tables = stack_plans([p.offsets for p in plans], [p.decay for p in plans],
                                  d.detectors.stacked(self.keys))


def _run_batch(steps, s_end, plant, obs, ros, fdi, plans, team, inputs, rec, events,
               scr):  # pragma: no cover - compiled
    """:func:`_run_team` for each trial b (records batch first), trials over threads.
    (No variable here may be called ``sched``: numba's parallel loops use that name.)"""
    for b in prange(steps.shape[0]):
        if steps[b] < s_end:
            steps[b] = run_team(steps[b], s_end, take(plant, b), take(obs, b), take(ros, b),
                                take(fdi, b), plans, team, take(inputs, b), take(rec, b),
                                take(events, b), take(scr, b))


run_batch = njit(cache=True, parallel=True)(_run_batch)
CHECK_ENTRY_TYPES = False  # tests: verify the argument types of every run_batch call (slow)


@njit(cache=True)
def _due_steps(resize_at, decide_at, steps, due):  # pragma: no cover - compiled
    """Each trial's next resize (``due[b, l, 0]``: the earliest ``resize_at[b, :, :, l] >=
    0``) and next grace decision (``due[b, l, 1]``: the earliest ``decide_at[b, :, :, l] >=
    steps[b]``), NO_STEP if none. resize_at, decide_at (B, m, m, L) int64, steps (B,), due
    (B, L, 2): L lanes of each block at its step (per-trial loops: L = 1)."""
    for b in range(resize_at.shape[0]):
        for l in range(resize_at.shape[3]):
            resize, decide = NO_STEP, NO_STEP
            for i in range(resize_at.shape[1]):
                for k in range(resize_at.shape[2]):
                    r, d = resize_at[b, i, k, l], decide_at[b, i, k, l]
                    if 0 <= r < resize:
                        resize = r
                    if steps[b] <= d < decide:
                        decide = d
            due[b, l, 0] = resize
            due[b, l, 1] = decide


class BatchRunner:
    """B trials of one team (per-trial noise, start and faults), resumable.

    Trials share the design (graph, gains, thresholds, ``Delta_d_max``); each has its own
    :class:`~swarmftc.sim.plant.PlantInputs`. One trial runs the per-trial loop directly
    (threads over observer rows for large teams); several run it in threads over trials.
    A trial of a batch gives the same numbers as the same trial run alone. ``plant``: the
    robot model (:func:`~swarmftc.plants.plant_factory`); one that is not compiled inline
    steps every trial from Python after each period.
    """

    def __init__(self, design: TeamDesign, inputs: list[PlantInputs], *,
                 record_every: int | None = None, residuals: bool = True,
                 estimates: bool | None = None, lanes: bool | None = None, plant=None):
        """lanes: run the trials as SIMD lanes (:mod:`swarmftc.sim.lanes`); default for
        two or more trials of a team under ``PARALLEL_FROM`` robots with a plant stepped
        inline (single integrators or unicycles) and no ``[safety]``, whatever the test."""
        sc = design.scenario
        m, n = design.m, design.dim
        self.design = design
        self.n_trials = len(inputs)
        self.model = inline_model(plant, design)   # -1: a plant outside the loops
        compiled = self.model >= 0
        plain = self.model in (SINGLE_INTEGRATOR, UNICYCLE) and sc.safety is None
        if lanes and not plain:  # what the lanes implement
            raise ValueError("lanes need a plant stepped inline (single integrators or "
                             "unicycles) and no [safety]; others run the trials in "
                             "per-trial loops")
        self.lanes = (len(inputs) >= 2 and m < PARALLEL_FROM and plain) if lanes is None \
            else lanes
        if self.lanes:  # whole blocks: padded with copies of the last trial, not reported
            self.lane_count = lanes_for(len(inputs), get_num_threads())
            inputs = list(inputs) + [inputs[-1]] * (-len(inputs) % self.lane_count)
        trials = len(inputs)
        self.inputs = inputs
        self.plans = PlanTable(design)
        x0 = np.stack([p.x0 for p in inputs])
        self.plant = None if compiled else make_plant(design, x0, plant,
                                                      [p.seed for p in inputs])
        seeds = [p.seed for p in inputs]
        self.state = (LaneState(design, x0, self.lane_count, self.model, seeds) if self.lanes
                      else BatchState(design, x0, self.model, seeds))
        self.team = team_record(design, integrate=compiled, model=max(self.model, 0))
        if self.plant is not None:
            self._plant_state()
        self.total = design.n_steps + 1
        every = sc.sim.record_every if record_every is None else record_every
        estimates = sc.sim.estimates_recorded(m) if estimates is None else estimates
        headings = self.model == UNICYCLE or hasattr(self.plant, "heading")
        columns = (sc.sim.residual_columns(m, design.fault_positions) if trials == 1
                   else None)   # a batch's trials have faults of their own
        statistics = design.detectors.active
        self.rec = [Recorder(design.n_steps, every, m, n, estimates, residuals, headings,
                             columns, statistics) for _ in range(trials)]
        fields = ("x", "u", "r_norm", "mu", "est_err", "xh", "heading", "stat", "stat_limit")
        arrays = [np.stack([getattr(r, f) for r in self.rec]) for f in fields]
        for b, r in enumerate(self.rec):  # each trial's recorder views the stacked arrays
            for f, a in zip(fields, arrays):
                setattr(r, f, a[b])
        self.recording = Recording(every, design.n_steps, *arrays,
                                   np.stack([r.columns for r in self.rec]))
        threaded = trials == 1 and m >= PARALLEL_FROM
        # one trial runs the team loop itself: run_batch's parallel build of the same
        # loop costs a fresh install about 55 s more to compile (benchmarks/bench_cold.py)
        self.loop = (run_team_parallel if threaded else run_team) if trials == 1 else run_batch
        self.threads = get_num_threads() if threaded else 1
        self.events_rec = Events(np.zeros((trials, max(4 * m * m, 1024), 4), dtype=np.int64),
                                 np.zeros((trials, 1), dtype=np.int64))
        if self.lanes:
            self._block_steps = np.zeros(trials // self.lane_count, dtype=np.int64)
            self._fpos = _fault_positions(inputs)
            self._egrp, self._erep = _effect_groups(inputs)
        self._seeds = np.array([p.seed for p in inputs], dtype=np.int64)
        self.events: list[list[tuple[int, ...]]] = [[] for _ in range(trials)]
        self.resizes: list[list[tuple[int, int, int]]] = [[] for _ in range(trials)]
        self.steps = np.zeros(trials, dtype=np.int64)
        self._agreeing = np.zeros(trials, dtype=bool)   # a drop still spreading (agreement)
        self._agreed_at = np.full(trials, -1, dtype=np.int64)   # step of the last pass
        self._chunk = None
        self._entry: CompiledEntry | None = None   # the loop's (run_team or run_batch)
        self._one: tuple[tuple, list] | None = None   # one trial's records and their views
        self._wheels = None
        self._wheel_faults = any(has_wheel_faults(p.faults) for p in inputs)
        self._buffers = None
        self._scr: Scratch | None = None
        # steps per chunk: CHUNK, or fewer so that a batch's inputs stay under CHUNK_VALUES
        rows, width = (len(self._erep), self._fpos.shape[1] * n) if self.lanes else (trials,
                                                                                    m * n)
        values = rows * width   # per step; the lanes' wheel effects are every trial's
        if self.lanes and self._wheel_faults:
            values = max(values, trials * m * 2)
        self._chunk_len = max(16, min(CHUNK, CHUNK_VALUES // values))

    @property
    def step(self) -> int:
        return int(self.steps.min())

    def run(self, until: int | None = None,
            progress: Callable[[int, int], None] | None = None) -> None:
        """Advance every trial to step ``until`` (exclusive; default: the end)."""
        until = self.total if until is None else min(until, self.total)
        while self.step < until:
            first, count, noise, gain, bias = self._current_chunk()
            wheel_gain, wheel_bias = self._wheel_chunk(first, count)
            end = min(first + count, until)
            chunk = Inputs(first, noise, gain, bias, self._seeds, wheel_gain, wheel_bias)
            if self.lanes:
                self._advance_lanes(end, first, gain, bias, wheel_gain, wheel_bias)
            elif self.plant is None:
                self._advance(end, chunk)
            else:  # a plant outside the loop: one period, then the plant's step
                for s in range(self.step, end):
                    self._advance(s + 1, chunk)
                    j = s - first
                    wheels = ({"wheels": (wheel_gain[:, j], wheel_bias[:, j])}
                              if self._wheel_faults else {})
                    self.plant.step(self.state.obs.u, gain[:, j], bias[:, j], **wheels)
                    self._plant_state()
            if progress is not None:
                progress(self.step, self.total)

    def _plant_state(self) -> None:
        """The Python plant's positions (and headings) into the loops' plant state."""
        self.state.x[...] = self.plant.positions
        if hasattr(self.plant, "heading"):
            self.state.plant.heading[...] = self.plant.heading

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

    def _wheel_chunk(self, first: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        """The wheels' fault effects (B, K, m, 2) of the chunk from ``first``: drawn for
        trials with wheel faults, healthy (filled once) for unicycles without (K = 1 in
        lanes: the same every step), and (B, 0, m, 2) for plants without wheels."""
        d, b = self.design, len(self.inputs)
        if self._wheels is None:
            if self._wheel_faults or (self.model == UNICYCLE and not self.lanes):
                k = self._chunk_len
            elif self.model == UNICYCLE:
                k = 1      # healthy wheels, the same every step
            else:
                k = 0
            self._wheels = (np.ones((b, k, d.m, 2)), np.zeros((b, k, d.m, 2)))
        wheel_gain, wheel_bias = self._wheels
        if self._wheel_faults:
            for t, inp in enumerate(self.inputs):
                inp.wheels_into(first, wheel_gain[t, :count], wheel_bias[t, :count])
        return wheel_gain, wheel_bias

    def _advance(self, end: int, inputs: Inputs) -> None:
        st, plans = self.state, self.plans
        while np.any(self.steps < end):
            sc = st.fdi
            _due_steps(sc.resize_at[..., None], sc.decide_at[..., None], self.steps,
                       sc.due[:, None])
            spreading = self._agreeing
            sc.due[spreading, 0] = np.minimum(sc.due[spreading, 0], self.steps[spreading] + 1)
            if self._scr is None or self._scr.xd.shape[1] != len(plans.keys):
                self._scr = new_scratch(self.design, len(plans.keys), self.threads,
                                        (len(self.steps),))
            scr = self._scr
            records = (st.plant, st.obs, st.ros, st.fdi, plans.tables, self.team, inputs,
                       self.recording, self.events_rec, scr)
            if self.loop is run_team_parallel:  # one large team: threads over observers
                self.steps[0] = self.loop(int(self.steps[0]), end, *self._one_trial(records))
            else:  # at the compiled entry: a Python plant calls this every period
                one = self.loop is run_team   # one trial: its step comes back
                args = ((int(self.steps[0]), end, *self._one_trial(records)) if one
                        else (self.steps, end, *records))
                if self._entry is None:
                    self._entry = CompiledEntry(self.loop, args, check=CHECK_ENTRY_TYPES)
                step = self._entry(*args)
                if one:
                    self.steps[0] = step
            self._collect()

    def _one_trial(self, records: tuple) -> list:
        """The records of the batch's one trial as the team loop takes them (trial 0's
        views; the plans and the team as they are), made again only when a record is."""
        if self._one is None or any(a is not b for a, b in zip(self._one[0], records)):
            tables, team = self.plans.tables, self.team
            self._one = (records, [r if r is tables or r is team else take(r, 0)
                                   for r in records])
        return self._one[1]

    def _advance_lanes(self, end: int, first: int, gain, bias, wheel_gain, wheel_bias) -> None:
        st, L = self.state, self.lane_count
        effects = Effects(first, self.design.scenario.noise.std, gain, bias)
        inputs = st.lane_inputs(self._seeds, self._fpos, self._egrp, wheel_gain, wheel_bias)
        while np.any(self._block_steps < end):
            sc = st.fdi
            _due_steps(sc.resize_at, sc.decide_at, self._block_steps, sc.due)
            spreading = self._agreeing.reshape(-1, L)
            sc.due[..., 0] = np.where(spreading, np.minimum(sc.due[..., 0],
                                                            self._block_steps[:, None] + 1),
                                      sc.due[..., 0])
            run_blocks(self._block_steps, end, st.plant, st.obs, st.ros, sc, self.plans.tables,
                       self.team, inputs, effects, st.lane_view(self.recording),
                       st.lane_view(self.events_rec))
            self.steps[:] = np.repeat(self._block_steps, L)
            self._collect()

    def _collect(self) -> None:
        """Events the loops wrote, the scheduled drops the messages carry
        (:func:`~swarmftc.core.agreement.agree`, once per period, before the resizes of the
        period, as a robot's message of the period before carried them) and the resizes due
        now (applied here, in Python)."""
        n_ev = self.events_rec.count[:, 0]
        for b in np.flatnonzero(n_ev) if n_ev.any() else ():
            self.events[b].extend(map(tuple, self.events_rec.rows[b, : n_ev[b]].tolist()))
            n_ev[b] = 0
        d = self.design
        asked = self.state.requested(self.steps) & (self._agreed_at != self.steps)
        for b in np.flatnonzero(asked & self.state.scheduled()) if asked.any() else ():
            v, s = self.state.trial(b), int(self.steps[b])
            self._agreeing[b] = agree(v.resize_at, v.rosters.track, d.nbr_ptr, d.nbr_idx,
                                      d.edge_loss, int(self._seeds[b]), s)
            self._agreed_at[b] = s
        for b in np.flatnonzero(self.state.resizing(self.steps)):
            self._apply_resizes(b)

    def _apply_resizes(self, b: int) -> None:
        st, s, d = self.state, int(self.steps[b]), self.design
        v = st.trial(b)
        rows, cols = np.nonzero(v.resize_at == s)
        if not len(rows):
            return
        rows, cols = rows.tolist(), cols.tolist()
        ros = v.rosters
        for i in sorted(set(rows)):  # thresholds held through the switch (design.transition)
            before = st.excluded[b][i]
            key = before.union(c for r, c in zip(rows, cols) if r == i)
            held, until, steady = d.transition(before, key, s, i)
            if d.detectors.active:
                d.detectors.restart(st.trial_schedule(b), i, key, s, until)
            ros.hold[i] = _finite(held)
            ros.hold_until[i] = until
            st.excluded[b][i] = key
            ros.pid[i] = self.plans.id(key)
            ros.steady[i] = steady
        for q, (i, l) in enumerate(zip(rows, cols)):
            ros.track[i, l] = False
            ros.pending[q] = (i, l)
            v.resize_at[i, l] = -1
            self.resizes[b].append((s, i, l))

    def result(self, trial: int = 0) -> Result:
        if self.model == UNICYCLE:
            clipped = self.state.clipped
        else:
            clipped = getattr(self.plant, "clipped", None)
        return Result.from_run(self.design, self.rec[trial], self.events[trial],
                               self.resizes[trial], backend="vectorized",
                               faults=self.inputs[trial].faults,
                               clipped=None if clipped is None else clipped[trial],
                               avoidance=self.state.plant.avoidance[trial]
                               if self.design.scenario.safety is not None else None)


class TrialView(NamedTuple):
    """One trial's roster state and resize schedule (views into its batch's arrays)."""

    rosters: Rosters
    resize_at: np.ndarray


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
                  inputs: PlantInputs | None = None, plant=None) -> Result:
    """Run the scenario of ``design`` with the vectorised simulator (``plant``: the robot
    model, :func:`~swarmftc.plants.plant_factory`)."""
    runner = TeamRunner(design, inputs, plant=plant)
    runner.run(progress=progress)
    return runner.result()


class TeamRunner(BatchRunner):
    """One run of a scenario: a batch of one trial (its seed and faults are the scenario's)."""

    def __init__(self, design: TeamDesign, inputs: PlantInputs | None = None, **options):
        super().__init__(design, [inputs if inputs is not None else PlantInputs(design)],
                         **options)
