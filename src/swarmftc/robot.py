"""One robot as it runs on its own computer: local state, local inputs, messages by ID.

A :class:`RobotNode` sees only its own position measurement and the latest
:class:`EstimateMessage` of each in-neighbour. It runs the same compiled kernels as the
team simulator (:mod:`swarmftc.core.observer`, :mod:`swarmftc.core.fdi`) on its own row.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .core.fdi import grace_decisions, isolation_events, register_isolation, threshold_row
from .core.observer import excluded_by_neighbours, robot_step
from .design import TeamDesign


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

    @property
    def roster(self) -> tuple[int, ...]:
        """IDs this robot still tracks, in formation order."""
        return tuple(rid for rid, on in zip(self.design.ids, self.track) if on)

    def message(self, step: int) -> EstimateMessage:
        """The estimate message for the current state (sent after period ``step``)."""
        pos = np.flatnonzero(self.track)
        return EstimateMessage(self.id, self.seq, step, self.roster, self.yh[pos].copy(),
                               tuple(self.exclusions))

    def exclude(self, robot_id: int, step: int, reason: str) -> bool:
        """Drop a robot now (e.g. ``"silent"``: nothing heard from it); False if already
        dropped or if it is this robot."""
        l = self.design.topology.position(robot_id)
        if not self.track[l] or l == self.col:
            return False
        self.track[l] = False
        self.resize_at[l] = -1
        self.excluded = self.excluded | {l}
        self._hold = np.nan_to_num(self.plan.thresholds_at(step, self.col), nan=0.0)
        self.plan = self.design.plan(self.excluded)
        self._hold_until = step + self.plan.hold_steps
        self.exclusions.append((robot_id, step, reason))
        return True

    def _stack(self, inbox: Mapping[int, EstimateMessage]):
        """Own row plus one full-size row per heard in-neighbour, with component masks."""
        d = self.design
        rows, sends, cols = [self.yh], [self.track.copy()], []
        for rid in self.in_neighbours:
            col = d.topology.position(rid)
            msg = inbox.get(rid)
            if msg is None or not self.track[col]:
                continue
            row = np.zeros((d.m, d.dim))
            mask = np.zeros(d.m, dtype=np.bool_)
            pos = d.topology.positions(msg.roster)
            row[pos] = msg.estimates
            mask[pos] = True
            rows.append(row)
            sends.append(mask)
            cols.append(col)
        return (np.ascontiguousarray(np.stack(rows)), np.stack(sends),
                np.arange(1, len(rows), dtype=np.int64), np.array(cols, dtype=np.int64))

    def step(self, step: int, measurement: np.ndarray,
             inbox: Mapping[int, EstimateMessage], decide: bool = True) -> NodeStep:
        """Run period ``step`` (t = step dt) with this robot's measurement (n,) and the
        latest message of each in-neighbour (by sender ID). ``decide=False``: update the
        estimates and the command but make no FDI decision this period (a realtime robot
        whose inputs are stale: :mod:`swarmftc.runtime.robot_proc`)."""
        d = self.design
        resized = []
        for l in np.flatnonzero(self.resize_at == step):
            self.track[l] = False
            self.resize_at[l] = -1
            self.excluded = self.excluded | {int(l)}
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
        if not self.out and excluded_by_neighbours(nbr_rows, nbr_cols, sends, self.track,
                                                   self.col):
            self.out = True
        yh_out = np.empty_like(self.yh)
        r_norm = np.empty(d.m)
        u = np.zeros(d.dim)
        robot_step(stack, 0, nbr_rows, nbr_cols, sends, self.track, self.col, not self.out,
                   np.ascontiguousarray(measurement, dtype=np.float64), self.U, self.ui,
                   d.centroid[step] + self.plan.offsets,
                   np.broadcast_to(d.centroid_rate[step], (d.m, d.dim)).copy(), d.ko, d.kc,
                   d.dt, yh_out, r_norm, u, self._acc, self._cnt)
        mu = np.empty(d.m)
        threshold_row(self.plan.steady, self.plan.decay, step, self.col, self._hold,
                      self._hold_until, mu)
        count = 0
        if decide and not self.out:  # a robot that has left the team makes no decisions
            count = isolation_events(r_norm, mu, self.track, self.suspect, self.cond_prev,
                                     self._out_l)
        isolated = []
        for l in self._out_l[:count]:
            register_isolation(self.col, int(l), step, self.suspect, self.resize_at,
                               d.delay_steps, self.decide_at, d.grace_steps)
            isolated.append(d.ids[l])
        cleared = 0
        if decide:
            cleared, _ = grace_decisions(step, r_norm, mu, self.suspect, self.decide_at,
                                         self.resize_at, d.delay_steps, self._out_l)
        else:  # a grace decision due now waits for the next period that decides
            self.decide_at[self.decide_at == step] = step + 1
        recovered = [d.ids[l] for l in self._out_l[:cleared]]
        self.yh = yh_out
        self.seq += 1
        return NodeStep(u, self.message(step), estimate, r_norm, mu, isolated, resized,
                        recovered)
