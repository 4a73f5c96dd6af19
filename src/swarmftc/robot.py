"""One robot as it runs on its own computer: local state, local inputs, messages by ID.

A :class:`RobotNode` sees only its own position measurement and the latest
:class:`EstimateMessage` of each in-neighbour. It runs the same compiled kernels as the
team simulator (:mod:`swarmftc.core.observer`, :mod:`swarmftc.core.fdi`) on its own row.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .core.agreement import take_drops
from .core.period import desired_positions, observer_period, observer_schedule
from .core.records import (
    NO_STEP,
    CompiledEntry,
    Heard,
    Observers,
    Rosters,
    new_schedule,
    new_scratch,
    stack_plans,
    team_record,
)
from .core.safety import count_avoidance, filter_own_command
from .core.sequential import record_statistics
from .design import TeamDesign

CHECK_ENTRY_TYPES = False  # tests: verify every period's argument types (slow)


# _nrt=False: no reference counting in the period (see sim.engine.run_team)
@njit(cache=True, _nrt=False)
def _node_period(s, col, heard, obs, ros, fdi, plans, team, scr,
                 decide):  # pragma: no cover - compiled
    """One robot's period: its roster's desired positions, then
    :func:`~swarmftc.core.period.observer_period` on its own row (slot 0 of records that
    hold one observer), exactly as the team simulator runs it for every row, then its
    safety filter (``[safety]``) on what it senses (``scr.sensed``, ``scr.present``).
    Returns the filter's flags (:func:`~swarmftc.core.safety.filter_own_command`)."""
    due = fdi.due  # a grace decision is due this period if one falls on it
    due[1] = NO_STEP
    for k in range(fdi.decide_at.shape[1]):
        if fdi.decide_at[0, k] == s:
            due[1] = s
    desired_positions(s, team, plans, scr)
    slot = np.int64(0)   # not a literal: observer_schedule's types are the team loop's
    if observer_period(s, slot, col, heard, obs, ros, fdi, plans, team, scr, slot, decide):
        observer_schedule(s, slot, col, obs, fdi, scr, team, slot, decide)
    if team.safety[0] > 0.0 and not ros.out[0]:
        return filter_own_command(0, col, obs, ros.track[0], fdi.suspect[0], team, scr)
    return 0


@dataclass(frozen=True)
class EstimateMessage:
    """What robot ``sender`` sends its out-neighbours after period ``step``.

    ``roster``: the IDs it still tracks, in formation order; ``estimates`` (len(roster), n):
    its ``yh`` for each of them, m. A receiver maps components by ID, never by position.
    ``excluded``: the sender's exclusions with their step and reason (``"isolated"``,
    ``"silent"``). ``drops``: the drops it has scheduled, (robot ID, step), which receivers
    take (:mod:`swarmftc.core.agreement`).
    """

    sender: int
    seq: int
    step: int
    roster: tuple[int, ...]
    estimates: np.ndarray
    excluded: tuple[tuple[int, int, str], ...] = ()   # (robot ID, step, reason)
    sent: float = float("nan")   # sender's wall clock at sending (s since the epoch), if known
    drops: tuple[tuple[int, int], ...] = ()   # (robot ID, step of its scheduled drop)


@dataclass
class NodeStep:
    """Outputs of one period: the command to apply (n,) m/s and what the robot logs."""

    command: np.ndarray
    message: EstimateMessage
    estimate: np.ndarray            # (m, n) xh before the update, NaN off the roster
    residual_norm: np.ndarray       # (m,) m
    threshold: np.ndarray           # (m,) m
    # (m,) the sequential test's statistic and threshold (log-likelihood ratios), NaN while
    # the thresholds decide or for fdi.test = "threshold" (core.sequential.record_statistics)
    statistic: np.ndarray
    statistic_limit: np.ndarray
    isolated: list[int] = field(default_factory=list)   # robot IDs isolated this period
    resized: list[int] = field(default_factory=list)    # robot IDs dropped this period
    recovered: list[int] = field(default_factory=list)  # robot IDs cleared after a grace time
    adopted: list[int] = field(default_factory=list)    # drops taken from teammates' messages


class RobotNode:
    """The scheme at one robot (MATH.md, "One control period")."""

    def __init__(self, design: TeamDesign, robot_id: int):
        self.design = design
        self.id = robot_id
        self.col = design.topology.position(robot_id)
        m, n = design.m, design.dim
        self.yh = design.initial_estimate_row().copy()
        # its own observer row as records of one slot (:mod:`swarmftc.core.records`)
        self._team = team_record(design)
        self._ros = Rosters(np.ones((1, m), dtype=np.bool_), np.ones((1, m), dtype=np.bool_),
                            np.full((0, 2), -1, dtype=np.int64), np.zeros(1, dtype=np.bool_),
                            np.zeros(1, dtype=np.int64), np.empty((1, m)), np.zeros((1, m)),
                            np.zeros(1, dtype=np.int64))
        self._fdi = new_schedule((1, m), (), seq=design.detectors.state((1,)))
        self._scr = new_scratch(design, 1)
        self._period: CompiledEntry | None = None   # _node_period for this node's records
        self._ui, self._U = np.zeros((1, m, n)), np.zeros((1, n))
        self.ui, self.U = self._ui[0], self._U[0]
        self.track = self._ros.track[0]
        self.suspect, self.cond_prev = self._fdi.suspect[0], self._fdi.cond_prev[0]
        self.resize_at, self.decide_at = self._fdi.resize_at[0], self._fdi.decide_at[0]
        self.excluded: frozenset[int] = frozenset()
        self._use_plan(design.plan(self.excluded))
        self.in_neighbours = design.topology.in_neighbour_ids(robot_id)
        self.seq = 0
        self.exclusions: list[tuple[int, int, str]] = []
        self._nbr_pos = {rid: design.topology.position(rid) for rid in self.in_neighbours}
        self._roster_pos: dict[tuple[int, ...], np.ndarray] = {}
        degree = len(self.in_neighbours)
        self._rows = np.zeros((degree + 1, m, n))
        self._sends = np.zeros((degree + 1, m), dtype=np.bool_)
        self._nbr_rows = np.arange(1, degree + 1, dtype=np.int64)
        self._nbr_cols = np.zeros(degree, dtype=np.int64)
        self._ptr = np.zeros(2, dtype=np.int64)   # its in-neighbour rows 1..q, as CSR
        self._columns = np.arange(m, dtype=np.int64)   # every robot's statistic, recorded
        self._no_statistic = np.full(m, np.nan)   # the threshold test's (shared, read-only)
        self._no_statistic.flags.writeable = False
        self._track_version = 0
        self._roster: tuple | None = None   # (track version, IDs, positions)
        self._resize_hold, self._resize_until = np.zeros(m), -1   # a resize's hold
        # periods its safety filter changed the command, and with no safe command
        self.avoidance = np.zeros(2, dtype=np.int64)

    def _sense(self, proximity: Mapping[int, np.ndarray]) -> None:
        """The proximity reading into the scratch the safety filter reads."""
        scr, pos = self._scr, self.design.topology.position
        scr.present[:] = False
        for rid, reading in proximity.items():
            p = pos(rid)
            scr.sensed[:, p] = reading
            scr.present[p] = True

    @property
    def out(self) -> bool:
        """Excluded by the team: applies no input any more."""
        return bool(self._ros.out[0])

    def _use_plan(self, plan) -> None:
        """Run on ``plan`` (a :class:`~swarmftc.design.RosterPlan`) from now on."""
        self.plan = plan
        self._plans = stack_plans([plan.offsets], [plan.decay],
                                  self.design.detectors.stacked([self.excluded]))
        self._ros.steady[0] = plan.steady[self.col]

    def _hold_from(self, step: int, before: frozenset[int], agreed: bool) -> None:
        """Switch from the plan without ``before`` to the plan of ``self.excluded`` at
        ``step``, holding the thresholds of the switch where they are larger
        (:meth:`~swarmftc.design.TeamDesign.transition` if the team switched at this step
        together, ``agreed``; else, as for a silent robot, which each robot judges on its
        own, the old plan's thresholds at ``step`` for the new plan's hold time)."""
        steady = None
        if agreed:
            held, until, steady = self.design.transition(before, self.excluded, step,
                                                         self.col)
            self._ros.hold[0] = np.nan_to_num(held, nan=0.0)
        else:
            self._ros.hold[0] = np.nan_to_num(self.plan.thresholds_at(step, self.col), nan=0.0)
        self._use_plan(self.design.plan(self.excluded))
        if steady is not None:   # the switch's steady row (the new roster's, or above)
            self._ros.steady[0] = steady
        self._ros.hold_until[0] = until if agreed else step + self.plan.hold_steps
        self.design.detectors.restart(self._fdi, 0, self.excluded, step,
                                      int(self._ros.hold_until[0]))
        self._resize_hold = self._ros.hold[0].copy()
        self._resize_until = int(self._ros.hold_until[0])

    def hold_thresholds(self, step: int, now: int) -> None:
        """In period ``now``, use the thresholds of the earlier ``step`` where they are
        larger (a realtime robot whose inputs were stale in ``now - step`` periods: its
        initial error has had only ``step`` full periods to decay). A resize's hold stays
        in force with it."""
        ros = self._ros
        held = np.nan_to_num(self.plan.thresholds_at(step, self.col), nan=0.0)
        until = now + 1
        if self._resize_until > now:
            held, until = np.maximum(held, self._resize_hold), self._resize_until
        ros.hold[0], ros.hold_until[0] = held, until

    @property
    def roster(self) -> tuple[int, ...]:
        """IDs this robot still tracks, in formation order."""
        if self._roster is None or self._roster[0] != self._track_version:
            ids = tuple(rid for rid, on in zip(self.design.ids, self.track) if on)
            self._roster = (self._track_version, ids, np.flatnonzero(self.track))
        return self._roster[1]

    def _dropped(self, l: int) -> None:
        """Stop tracking roster position ``l``."""
        self.track[l] = False
        self.resize_at[l] = -1
        self.excluded = self.excluded | {int(l)}
        self._track_version += 1

    def message(self, step: int) -> EstimateMessage:
        """The estimate message for the current state (sent after period ``step``)."""
        roster = self.roster
        pos = self._roster[2]
        # yh is replaced, never changed in place, after a period: the whole row can be shared
        est = self.yh if len(pos) == self.design.m else self.yh[pos]
        ids = self.design.ids
        drops = tuple((ids[k], int(self.resize_at[k])) for k in np.flatnonzero(self.resize_at >= 0))
        return EstimateMessage(self.id, self.seq, step, roster, est, tuple(self.exclusions),
                               drops=drops)

    def _take_drops(self, step: int, inbox: Mapping[int, EstimateMessage]) -> list[int]:
        """The drops the heard messages carry (:mod:`swarmftc.core.agreement`); returns the
        IDs whose drop step this changed."""
        pos, before = self.design.topology.position, self.resize_at.copy()
        offer = np.empty(self.design.m, dtype=np.int64)
        for rid, msg in inbox.items():
            if not msg.drops or not self.track[self._nbr_pos[rid]]:
                continue
            offer[:] = -1
            for k_id, at in msg.drops:
                offer[pos(k_id)] = at
            take_drops(self.resize_at, self.track, self.col, offer, step)
        return [self.design.ids[k] for k in np.flatnonzero(self.resize_at != before)]

    def exclude(self, robot_id: int, step: int, reason: str) -> bool:
        """Drop a robot now (e.g. ``"silent"``: nothing heard from it); False if already
        dropped or if it is this robot."""
        l = self.design.topology.position(robot_id)
        if not self.track[l] or l == self.col:
            return False
        before = self.excluded
        self._dropped(l)
        self._hold_from(step, before, agreed=False)
        self.exclusions.append((robot_id, step, reason))
        return True

    def _stack(self, inbox: Mapping[int, EstimateMessage]):
        """Own row plus one full-size row per heard in-neighbour, with component masks
        (views of buffers reused every period)."""
        rows, sends, cols = self._rows, self._sends, self._nbr_cols
        rows[0] = self.yh
        sends[0] = self.track
        q = 0
        for rid in self.in_neighbours:
            msg = inbox.get(rid)
            if msg is None or not self.track[self._nbr_pos[rid]]:
                continue
            q += 1
            pos = self._roster_pos.get(msg.roster)
            if pos is None:
                pos = self._roster_pos[msg.roster] = self.design.topology.positions(msg.roster)
            if len(pos) == self.design.m:   # the whole team, in roster order
                rows[q][pos] = msg.estimates
                sends[q] = True
            else:
                rows[q] = 0.0
                rows[q][pos] = msg.estimates
                sends[q] = False
                sends[q][pos] = True
            cols[q - 1] = self._nbr_pos[rid]
        return rows[: q + 1], sends[: q + 1], self._nbr_rows[:q], cols[:q]

    def step(self, step: int, measurement: np.ndarray,
             inbox: Mapping[int, EstimateMessage], decide: bool = True,
             proximity: Mapping[int, np.ndarray] | None = None) -> NodeStep:
        """Run period ``step`` (t = step dt) with this robot's measurement (n,) and the
        latest message of each in-neighbour (by sender ID). ``decide=False``: update the
        estimates and the command but make no FDI decision this period (a realtime robot
        whose inputs are stale: :mod:`swarmftc.runtime.robot_proc`). ``proximity``: what
        its proximity sensor reads for the safety filter (``[safety]``), by robot ID (its
        own included) the position (m) and velocity over the last period (m/s) as (2, n);
        robots not in it are not seen."""
        d = self.design
        if d.scenario.safety is not None:
            self._sense(proximity or {})
        resized, before = [], self.excluded
        for l in np.flatnonzero(self.resize_at == step):
            self._dropped(int(l))
            resized.append(d.ids[l])
            self.exclusions.append((d.ids[l], step, "isolated"))
        if resized:
            self._hold_from(step, before, agreed=True)
        for msg in inbox.values():  # a silent robot's exclusion travels with the rosters
            for rid, _, reason in msg.excluded:
                if reason == "silent" and self.exclude(rid, step, "silent"):
                    resized.append(rid)
        adopted = self._take_drops(step, inbox)
        estimate = np.where(self.track[:, None], self.yh + self.ui, np.nan)
        stack, sends, nbr_rows, nbr_cols = self._stack(inbox)
        yh_out = np.empty((1, d.m, d.dim))
        r_norm = np.empty((1, d.m))
        u = np.zeros((1, d.dim))
        meas = np.ascontiguousarray(measurement, dtype=np.float64).reshape(1, d.dim)
        obs = Observers(self.yh[None], yh_out, self._ui, self._U, u, meas, r_norm)
        self._ptr[1] = len(nbr_rows)
        args = (step, self.col, Heard(stack, sends, self._ptr, nbr_rows, nbr_cols), obs,
                self._ros, self._fdi, self._plans, self._team, self._scr, bool(decide))
        if self._period is None:
            self._period = CompiledEntry(_node_period, args, check=CHECK_ENTRY_TYPES)
        count_avoidance(self.avoidance, self._period(*args))
        scr = self._scr
        isolated = [d.ids[l] for l in scr.iso[0, : scr.n_iso[0]]]
        recovered = [d.ids[l] for l in scr.clr[0, : scr.n_clr[0]]]
        self.yh = yh_out[0]
        self.seq += 1
        stat = limit = self._no_statistic
        if d.detectors.active:
            fdi = self._fdi
            stat, limit = np.empty(d.m), np.empty(d.m)
            record_statistics(fdi.seq_stat[0], fdi.seq_limit[0], step >= fdi.seq_arm_at[0],
                              self.track, self._columns, stat, limit)
        return NodeStep(u[0], self.message(step), estimate, r_norm[0], scr.mu[0].copy(),
                        stat, limit, isolated, resized, recovered, adopted)
