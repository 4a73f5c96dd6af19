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

from .core.fdi import grace_decisions, isolation_events, register_isolation, threshold_row
from .core.observer import excluded_by_neighbours, robot_step
from .design import TeamDesign


@njit(cache=True)
def _node_period(stack, nbr_rows, nbr_cols, sends, track, col, state, meas, U, ui, xd,
                 xd_dot, ko, kc, dt, yh_out, r_norm, u, acc, cnt, steady, decay, step, hold,
                 hold_until, mu, suspect, cond_prev, resize_at, delay_steps, decide_at,
                 grace_steps, iso, clr):  # pragma: no cover - compiled
    """One robot's period in one call, the same kernels in the same order as the team
    simulator: leave if excluded (``state[0]``: out), eq. 14/12/6, thresholds, isolation
    and, with ``state[1]`` (decide), its schedule and grace decisions; a grace decision due
    in a period that does not decide waits for the next one. Isolated positions go to
    ``iso``, cleared ones to ``clr``; returns (isolated, cleared)."""
    if not state[0] and excluded_by_neighbours(nbr_rows, nbr_cols, sends, track, col):
        state[0] = True
    robot_step(stack, 0, nbr_rows, nbr_cols, sends, track, col, not state[0], meas, U, ui,
               xd, xd_dot, ko, kc, dt, yh_out, r_norm, u, acc, cnt)
    threshold_row(steady, decay, step, col, hold, hold_until, mu)
    count = 0
    if state[1] and not state[0]:  # a robot that has left the team makes no decisions
        count = isolation_events(r_norm, mu, track, suspect, cond_prev, iso)
    for c in range(count):
        register_isolation(col, iso[c], step, suspect, resize_at, delay_steps, decide_at,
                           grace_steps)
    cleared = 0
    if state[1]:
        cleared, _ = grace_decisions(step, r_norm, mu, suspect, decide_at, resize_at,
                                     delay_steps, clr)
    else:
        for k in range(decide_at.shape[0]):
            if decide_at[k] == step:
                decide_at[k] = step + 1
    return count, cleared


@dataclass(frozen=True)
class EstimateMessage:
    """What robot ``sender`` sends its out-neighbours after period ``step``.

    ``roster``: the IDs it still tracks, in formation order; ``estimates`` (len(roster), n):
    its ``yh`` for each of them, m. A receiver maps components by ID, never by position.
    ``excluded``: the sender's exclusions with their step and reason (``"isolated"``,
    ``"silent"``).
    """

    sender: int
    seq: int
    step: int
    roster: tuple[int, ...]
    estimates: np.ndarray
    excluded: tuple[tuple[int, int, str], ...] = ()   # (robot ID, step, reason)
    sent: float = float("nan")   # sender's wall clock at sending (s since the epoch), if known


@dataclass
class NodeStep:
    """Outputs of one period: the command to apply (n,) m/s and what the robot logs."""

    command: np.ndarray
    message: EstimateMessage
    estimate: np.ndarray            # (m, n) xh before the update, NaN off the roster
    residual_norm: np.ndarray       # (m,) m
    threshold: np.ndarray           # (m,) m
    isolated: list[int] = field(default_factory=list)   # robot IDs isolated this period
    resized: list[int] = field(default_factory=list)    # robot IDs dropped this period
    recovered: list[int] = field(default_factory=list)  # robot IDs cleared after a grace time


def _filled(buf: np.ndarray, value) -> np.ndarray:
    buf[...] = value
    return buf


class RobotNode:
    """The scheme at one robot (MATH.md, "One control period")."""

    def __init__(self, design: TeamDesign, robot_id: int):
        self.design = design
        self.id = robot_id
        self.col = design.topology.position(robot_id)
        m, n = design.m, design.dim
        self.yh = design.initial_estimate_row().copy()
        self.ui = np.zeros((m, n))
        self.U = np.zeros(n)
        self.track = np.ones(m, dtype=np.bool_)
        self.suspect = np.zeros(m, dtype=np.bool_)
        self.cond_prev = np.zeros(m, dtype=np.bool_)
        self.resize_at = np.full(m, -1, dtype=np.int64)
        self.decide_at = np.full(m, -1, dtype=np.int64)
        self.excluded: frozenset[int] = frozenset()
        self.plan = design.plan(self.excluded)
        self.in_neighbours = design.topology.in_neighbour_ids(robot_id)
        self.seq = 0
        self.exclusions: list[tuple[int, int, str]] = []
        self.out = False  # excluded by the team: applies no input any more
        self._out_l = np.zeros(m, dtype=np.int64)
        self._hold = np.zeros(m)
        self._hold_until = 0
        self._acc = np.empty((m, n))
        self._cnt = np.empty(m)
        self._clr = np.zeros(m, dtype=np.int64)
        self._state = np.zeros(2, dtype=np.bool_)   # out, decide (for the compiled period)
        self._nbr_pos = {rid: design.topology.position(rid) for rid in self.in_neighbours}
        self._roster_pos: dict[tuple[int, ...], np.ndarray] = {}
        degree = len(self.in_neighbours)
        self._rows = np.zeros((degree + 1, m, n))
        self._sends = np.zeros((degree + 1, m), dtype=np.bool_)
        self._nbr_rows = np.arange(1, degree + 1, dtype=np.int64)
        self._nbr_cols = np.zeros(degree, dtype=np.int64)
        self._xd = np.empty((m, n))
        self._xd_dot = np.empty((m, n))
        self._track_version = 0
        self._roster: tuple | None = None   # (track version, IDs, positions)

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
        return EstimateMessage(self.id, self.seq, step, roster, est, tuple(self.exclusions))

    def exclude(self, robot_id: int, step: int, reason: str) -> bool:
        """Drop a robot now (e.g. ``"silent"``: nothing heard from it); False if already
        dropped or if it is this robot."""
        l = self.design.topology.position(robot_id)
        if not self.track[l] or l == self.col:
            return False
        self._dropped(l)
        self._hold = np.nan_to_num(self.plan.thresholds_at(step, self.col), nan=0.0)
        self.plan = self.design.plan(self.excluded)
        self._hold_until = step + self.plan.hold_steps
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
             inbox: Mapping[int, EstimateMessage], decide: bool = True) -> NodeStep:
        """Run period ``step`` (t = step dt) with this robot's measurement (n,) and the
        latest message of each in-neighbour (by sender ID). ``decide=False``: update the
        estimates and the command but make no FDI decision this period (a realtime robot
        whose inputs are stale: :mod:`swarmftc.runtime.robot_proc`)."""
        d = self.design
        resized = []
        for l in np.flatnonzero(self.resize_at == step):
            self._dropped(int(l))
            resized.append(d.ids[l])
            self.exclusions.append((d.ids[l], step, "isolated"))
        for msg in inbox.values():  # a silent robot's exclusion travels with the rosters
            for rid, _, reason in msg.excluded:
                if reason == "silent" and self.exclude(rid, step, "silent"):
                    resized.append(rid)
        if resized:
            self._hold = np.nan_to_num(self.plan.thresholds_at(step, self.col), nan=0.0)
            self.plan = d.plan(self.excluded)
            self._hold_until = step + self.plan.hold_steps
        estimate = np.where(self.track[:, None], self.yh + self.ui, np.nan)
        stack, sends, nbr_rows, nbr_cols = self._stack(inbox)
        yh_out = np.empty_like(self.yh)
        r_norm = np.empty(d.m)
        u = np.zeros(d.dim)
        mu = np.empty(d.m)
        self._state[0], self._state[1] = self.out, decide
        count, cleared = _node_period(
            stack, nbr_rows, nbr_cols, sends, self.track, self.col, self._state,
            np.ascontiguousarray(measurement, dtype=np.float64), self.U, self.ui,
            np.add(d.centroid[step], self.plan.offsets, out=self._xd),
            _filled(self._xd_dot, d.centroid_rate[step]), d.ko, d.kc, d.dt,
            yh_out, r_norm, u, self._acc, self._cnt, self.plan.steady, self.plan.decay, step,
            self._hold, self._hold_until, mu, self.suspect, self.cond_prev, self.resize_at,
            d.delay_steps, self.decide_at, d.grace_steps, self._out_l, self._clr)
        self.out = bool(self._state[0])
        isolated = [d.ids[l] for l in self._out_l[:count]]
        recovered = [d.ids[l] for l in self._clr[:cleared]]
        self.yh = yh_out
        self.seq += 1
        return NodeStep(u, self.message(step), estimate, r_norm, mu, isolated, resized,
                        recovered)
