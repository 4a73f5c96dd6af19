"""Mission: desired centroid trajectory, formation, and desired positions ``xd = J^-1 sigma_d``.

Tasks (eqs. 9-11): ``sigma_1 = mean(x)`` (centroid) and ``sigma_2 = [x_2-x_1, ..., x_m-x_{m-1}]``
(formation, in roster order). ``J = [J_1; J_2]`` is square and invertible; its inverse is
applied with prefix sums in O(m n), never as a dense matrix.
"""

from __future__ import annotations

import math

import numpy as np

from .scenario import (
    CircleCentroid,
    LineCentroid,
    OffsetsFormation,
    PolygonFormation,
    WaypointCentroid,
)


def centroid_table(spec, times: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Desired centroid ``sigma_1d`` and its rate at ``times`` (S,): two arrays (S, dim), m, m/s."""
    t = np.asarray(times, dtype=float)[:, None]
    if isinstance(spec, LineCentroid):
        start, vel = np.asarray(spec.start, float), np.asarray(spec.velocity, float)
        return start + vel * t, np.broadcast_to(vel, (len(t), dim)).copy()
    if isinstance(spec, CircleCentroid):
        w = 2.0 * np.pi / spec.period
        ang = w * t[:, 0] + spec.phase
        c = np.broadcast_to(np.asarray(spec.center, float), (len(t), dim)).copy()
        cd = np.zeros((len(t), dim))
        c[:, 0] += spec.radius * np.cos(ang)
        c[:, 1] += spec.radius * np.sin(ang)
        cd[:, 0] = -spec.radius * w * np.sin(ang)
        cd[:, 1] = spec.radius * w * np.cos(ang)
        return c, cd
    if isinstance(spec, WaypointCentroid):
        knots = np.asarray(spec.times, float)
        pts = np.asarray(spec.points, float)
        c = np.stack([np.interp(t[:, 0], knots, pts[:, a]) for a in range(dim)], axis=1)
        slopes = np.diff(pts, axis=0) / np.diff(knots)[:, None]
        seg = np.searchsorted(knots, t[:, 0], side="right") - 1
        inside = (seg >= 0) & (seg < len(knots) - 1)
        cd = np.zeros((len(t), dim))
        cd[inside] = slopes[seg[inside]]
        return c, cd
    raise TypeError(f"unknown centroid spec {spec!r}")


def task_functions(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``sigma_1`` (..., n), ``sigma_2`` (..., m-1, n) of positions ``x`` (..., m, n), eqs. 9-10."""
    return x.mean(axis=-2), np.diff(x, axis=-2)


def positions_from_tasks(sigma1: np.ndarray, sigma2: np.ndarray) -> np.ndarray:
    """``J^-1 [sigma_1; sigma_2]``: positions (m, n) with that centroid and those differences."""
    rel = np.concatenate([np.zeros((1, sigma2.shape[1])), np.cumsum(sigma2, axis=0)])
    return sigma1 + rel - rel.mean(axis=0)


def jacobian(m: int, n: int) -> np.ndarray:
    """Dense ``J`` (m n, m n) of eq. 11, for tests and small teams only."""
    j1 = np.kron(np.ones((1, m)) / m, np.eye(n))
    d = np.zeros((m - 1, m))
    d[np.arange(m - 1), np.arange(m - 1)] = -1.0
    d[np.arange(m - 1), np.arange(1, m)] = 1.0
    return np.vstack([j1, np.kron(d, np.eye(n))])


def formation_slots(spec, live: np.ndarray, dim: int) -> np.ndarray:
    """Desired formation of the live robots as slots (m, dim) around the origin.

    Rows of robots that are not live are NaN. A polygon is regular with the live robots in
    roster (cyclic) order; explicit offsets keep each robot's point.
    """
    live = np.asarray(live, bool)
    m_live = int(live.sum())
    slots = np.full((len(live), dim), np.nan)
    if isinstance(spec, PolygonFormation):
        ang = spec.phase + 2.0 * np.pi * np.arange(m_live) / m_live
        pts = np.zeros((m_live, dim))
        pts[:, 0] = spec.radius * np.cos(ang)
        pts[:, 1] = spec.radius * np.sin(ang)
    elif isinstance(spec, OffsetsFormation):
        pts = np.asarray(spec.points, float)[live]
    else:
        raise TypeError(f"unknown formation spec {spec!r}")
    slots[live] = pts
    return slots


def closest_slots(spec, live: np.ndarray, dim: int) -> float:
    """The smallest distance (m) between two slots of the live team's formation (inf for
    fewer than two robots)."""
    off = formation_offsets(spec, live, dim)[np.asarray(live, bool)]
    if len(off) < 2:
        return math.inf
    dist = np.linalg.norm(off[:, None] - off[None], axis=-1)
    return float(np.min(dist[~np.eye(len(off), dtype=bool)]))


def formation_offsets(spec, live: np.ndarray, dim: int) -> np.ndarray:
    """Offsets (m, dim) with ``xd = sigma_1d + offsets``: ``J^-1 [0; sigma_2d]`` of the live team.

    Rows of robots that are not live are zero (they are never used).
    """
    live = np.asarray(live, bool)
    slots = formation_slots(spec, live, dim)
    out = np.zeros((len(live), dim))
    sigma2d = np.diff(slots[live], axis=0)
    out[live] = positions_from_tasks(np.zeros(dim), sigma2d)
    return out


def task_errors(x: np.ndarray, centroid: np.ndarray,
                offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid error ``||sigma_1d - sigma_1(x)||``, formation error ``||sigma_2d - sigma_2(x)||``.

    ``x`` (..., m_live, n) positions of the live team in roster order, ``centroid`` (..., n)
    the desired centroid, ``offsets`` (m_live, n) its formation offsets. Returns (...,) m.
    """
    s1, s2 = task_functions(x)
    ce = np.linalg.norm(centroid - s1, axis=-1)
    fe = np.sqrt(np.sum((np.diff(offsets, axis=0) - s2) ** 2, axis=(-2, -1)))
    return ce, fe
