"""A decaying term over steps, kept compact: exact rows, then a certified geometric tail.

``d[s]`` (m, m) for integer steps ``s >= 0`` is held as

- ``table`` (R, m, m): ``d[s] = table[min(s, R - 1)]`` for ``s < start`` (rows ``0..R-2``
  are exact; the last row is exact too when ``R == start``, otherwise it is the elementwise
  largest of the steps ``R - 1 .. start - 1``, which were computed but not stored);
- ``base`` (m, m) and ``rate`` in [0, 1): ``d[s] = base * rate ** (s - start)`` for
  ``start <= s < end`` (an upper bound: see :func:`~swarmftc.core.errordynamics.initial_response`);
- ``d[s] = 0`` from ``end`` on (the term has fallen below the table's tolerance).

A run reads ``d`` at its own step through :func:`decay_at` (compiled), the Python side
through :meth:`Decay.at` and :meth:`Decay.series`: one lookup rule, written twice (a test
holds them equal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit


class Term(NamedTuple):
    """A :class:`Decay` as the compiled loops take it (one record, not five arguments)."""

    table: np.ndarray
    base: np.ndarray
    rate: float
    start: int
    end: int


@dataclass(frozen=True)
class Decay:
    """A decaying term (module docstring): ``table`` (R, m, m), ``base`` (m, m), ``rate``,
    ``start`` and ``end`` (steps)."""

    table: np.ndarray
    base: np.ndarray
    rate: float
    start: int
    end: int

    @classmethod
    def exact(cls, table: np.ndarray) -> Decay:
        """Every row stored: ``d[s] = table[s]`` for ``s < len(table)``, 0 after."""
        table = np.asarray(table, dtype=float)
        return cls(table, np.zeros(table.shape[1:]), 0.0, len(table), len(table))

    @classmethod
    def none(cls, m: int) -> Decay:
        """No decaying term (m robots)."""
        return cls.exact(np.zeros((0, m, m)))

    @property
    def shape(self) -> tuple[int, int]:
        return self.base.shape

    @property
    def is_exact(self) -> bool:
        """True when every step the term covers is a stored, exact row."""
        return self.start == self.end == len(self.table)

    def at(self, step: int) -> np.ndarray:
        """``d[step]`` (m, m)."""
        if step < self.start:
            return self.table[min(step, len(self.table) - 1)].copy()
        if step < self.end:
            return self.base * math.pow(self.rate, step - self.start)
        return np.zeros(self.shape)

    def row(self, step: int, row: int) -> np.ndarray:
        """``d[step, row]`` (m,)."""
        if step < self.start:
            return self.table[min(step, len(self.table) - 1), row].copy()
        if step < self.end:
            return self.base[row] * math.pow(self.rate, step - self.start)
        return np.zeros(self.shape[1])

    def series(self, steps: np.ndarray) -> np.ndarray:
        """``d`` (K, m, m) at integer steps (K,)."""
        steps = np.asarray(steps, dtype=np.int64)
        out = np.zeros((len(steps), *self.shape))
        head = steps < self.start
        if head.any():
            out[head] = self.table[np.minimum(steps[head], len(self.table) - 1)]
        tail = (steps >= self.start) & (steps < self.end)
        if tail.any():
            factor = [math.pow(self.rate, t) for t in (steps[tail] - self.start).tolist()]
            out[tail] = self.base[None] * np.array(factor)[:, None, None]
        return out

    def scaled(self, factor: float | np.ndarray) -> Decay:
        """``factor * d`` (a number, or (m, m) elementwise)."""
        return Decay(self.table * factor, self.base * factor, self.rate, self.start, self.end)

    def until(self, horizon: int) -> Decay:
        """The same term read no further than step ``horizon - 1`` (what a run of that many
        steps can use; stored rows past it dropped)."""
        horizon = max(int(horizon), 0)
        if horizon >= self.end:
            return self
        if horizon < len(self.table) and horizon <= self.start:
            return Decay.exact(self.table[:horizon])   # rows before the last are exact
        if horizon <= self.start:
            return Decay(self.table, self.base, self.rate, horizon, horizon)
        return Decay(self.table, self.base, self.rate, self.start, horizon)

    def embedded(self, pos: np.ndarray, m: int) -> Decay:
        """The term of a roster placed at positions ``pos`` of a team of ``m`` (zeros
        elsewhere)."""
        ix = np.ix_(pos, pos)
        table = np.zeros((len(self.table), m, m))
        table[:, ix[0], ix[1]] = self.table
        base = np.zeros((m, m))
        base[ix] = self.base
        return Decay(table, base, self.rate, self.start, self.end)

    def settles(self, limit: np.ndarray) -> int:
        """First step from which ``|d[s]| <= limit`` (m, m) at every later step."""
        step = 0
        if len(self.table):
            over = np.any(np.abs(self.table) > limit, axis=(1, 2))
            idx = np.flatnonzero(over)
            if len(idx):
                step = int(idx[-1]) + 1
                if idx[-1] == len(self.table) - 1 and self.start > len(self.table):
                    step = self.start   # the last row stands for every step up to start
        if self.end > self.start and np.any(np.abs(self.base) > limit):
            with np.errstate(divide="ignore", invalid="ignore"):
                need = np.log(limit / np.abs(self.base)) / np.log(self.rate)
            t = float(np.nanmax(np.where(np.abs(self.base) > limit, need, 0.0)))
            step = max(step, min(self.start + int(np.ceil(t)), self.end))
        return step

    def peak(self) -> np.ndarray:
        """``max_s |d[s]|`` (m, m)."""
        top = np.abs(self.base) if self.end > self.start else np.zeros(self.shape)
        if len(self.table):
            top = np.maximum(top, np.abs(self.table).max(axis=0))
        return top

    def term(self) -> Term:
        """This term as the compiled loops' record."""
        return Term(self.table, self.base, float(self.rate), int(self.start), int(self.end))

    @property
    def nbytes(self) -> int:
        return int(self.table.nbytes + self.base.nbytes)


@njit(cache=True, inline="always")
def tail_factor(rate, start, end, step):  # pragma: no cover - compiled
    """``rate ** (step - start)`` inside the tail, 0 outside it (see :func:`decay_at`)."""
    if step >= end or step < start:
        return 0.0
    return math.pow(rate, float(step - start))   # libm's pow, as Decay.at


@njit(cache=True, inline="always")
def decay_at(table, base, start, factor, step, row, k):  # pragma: no cover - compiled
    """``d[step, row, k]`` (module docstring); ``factor`` is :func:`tail_factor`'s value for
    this step (computed once per step, not once per entry)."""
    if step < start:
        r = step if step < table.shape[0] else table.shape[0] - 1
        return table[r, row, k]
    return base[row, k] * factor


@njit(cache=True, inline="always")
def add_decay_row(table, base, start, factor, step, row, steady, out):  # pragma: no cover
    """``out[k] = steady[k] + d[step, row, k]`` for every k (:func:`decay_at`'s rule with
    its branch taken once per row, not once per entry: the same sums). Past the tail
    (``factor`` 0) the term is 0 and ``base`` is not read: ``steady`` alone (the same
    values: ``x + 0 * base`` is ``x``, up to the sign of a zero)."""
    m = out.shape[0]
    if step < start:
        r = step if step < table.shape[0] else table.shape[0] - 1
        for k in range(m):
            out[k] = steady[k] + table[r, row, k]
    elif factor == 0.0:
        for k in range(m):
            out[k] = steady[k]
    else:
        for k in range(m):
            out[k] = steady[k] + base[row, k] * factor
