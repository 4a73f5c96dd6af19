"""Collision avoidance: barrier certificates on each robot's command (MATH.md, "Barrier
certificates"), for planar teams (n = 2).

Robot ``i`` at ``p_i`` keeps ``h_ij = ||p_i - p_j||^2 - R^2 >= 0`` to every robot ``j`` it
senses by filtering its nominal command ``u0`` (eq. 12, limited):
``u = argmin ||u - u0||^2`` subject to, for each ``j``, ``-2 e^T u <= b`` with
``e = p_i - p_j`` and

- ``b = alpha(h) / 2`` for a teammate it trusts (in its roster, not isolated: the
  decentralized split, each robot of a pair takes half), or
- ``b = alpha(h) - 2 e^T v_j`` for one it does not (isolated or excluded by it, or
  sensed faster than ``FAST_FACTOR`` times the command limit, which no healthy robot
  exceeds: the whole constraint, with that robot's sensed velocity ``v_j``),

with the extended class-K function ``alpha(h) = gamma h^3 + min(h, 0) / dt``. Outside the
boundary it is the Robotarium's cubic. Inside, the cubic alone is flat (``alpha'(0) = 0``)
and would leave a violation almost uncorrected, however it arose: a physics plant that lags
its command, a robot's own fault. The linear part asks that a violation be undone within
one period (a rate ``1/dt``, the fastest a period-sampled filter can ask without
overshooting), which bounds the violation that a lag leaves (in MuJoCo, 0.7 mm where the
cubic alone left 11 mm). Where the robots never cross the boundary it changes nothing.

The QP in the plane has a closed form (:func:`project_halfplanes`): the nearest point of
an intersection of half-planes is ``u0`` itself, its projection on one boundary line, or a
vertex where two meet; the nearest feasible candidate is the optimum. A test holds it to
a maintained QP solver (qpsolvers with Clarabel).

Why the filter raises no false alarm: every residual (eq. 14) reads the estimates ``yh``
and a robot's own ``x_meas - U``, where ``U`` integrates the command the robot *applied*;
without a fault ``x - U`` is constant whatever the command was. So the observers need not
replicate the filter: a robot applies the filtered command and integrates it into ``U``
and into its own ``ui`` (its position estimate), and its residuals are the same as
without the filter, to rounding (a test checks this on a run full of avoidance).

What a robot senses is modelled as exact: every robot's position and its velocity over the
last period, by ID, excluded robots included (they are still there). ``gamma`` (default
1e4, ``[safety] gamma``): with R = 0.15 m and speeds up to 0.13 m/s robots stand off about
0.2 m apart; the Robotarium's 100 keeps them about 0.3 m apart and deadlocks the paper's
random start. Limit: a faulty robot faster than the command limit a healthy one may flee
at can close in on it where fleeing needs more than that limit along the line of approach
(the min-norm correction flees along it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FEASIBLE_TOL = 1e-12  # m^2/s: slack a candidate may violate a constraint by (rounding)
CHANGED, INFEASIBLE = 1, 2   # flags of one period's filter
FAST_FACTOR = 1.1     # a robot sensed faster than this times the command limit is not
                      # under its controller's command: it is not trusted


@njit(cache=True, inline="always")
def _violation(px, py, a, b, k):  # pragma: no cover - compiled
    """Largest ``a[j] . p - b[j]`` over the first k constraints (<= 0: feasible)."""
    worst = -math.inf
    for j in range(k):
        worst = max(worst, a[j, 0] * px + a[j, 1] * py - b[j])
    return worst


@njit(cache=True)
def project_halfplanes(u0x, u0y, a, b, k):  # pragma: no cover - compiled
    """The point of ``{u : a[j] . u <= b[j], j < k}`` (a (K, 2), b (K,)) nearest to
    ``(u0x, u0y)``: returns ``(ux, uy, feasible)``. If the half-planes have no common
    point, the candidate (u0, a projection or a vertex) that violates them least, and
    ``feasible`` False."""
    tol = FEASIBLE_TOL
    if _violation(u0x, u0y, a, b, k) <= tol:
        return u0x, u0y, True
    best = (u0x, u0y, math.inf)                           # nearest feasible: x, y, dist^2
    least = (u0x, u0y, _violation(u0x, u0y, a, b, k))     # least violating: x, y, violation
    for j in range(k):  # projections on each boundary line
        nn = a[j, 0] * a[j, 0] + a[j, 1] * a[j, 1]
        if nn == 0.0:
            continue
        c = (a[j, 0] * u0x + a[j, 1] * u0y - b[j]) / nn
        best, least = _consider(u0x - c * a[j, 0], u0y - c * a[j, 1], u0x, u0y, a, b, k,
                                best, least)
    for j in range(k):  # vertices where two boundary lines meet
        for q in range(j + 1, k):
            det = a[j, 0] * a[q, 1] - a[j, 1] * a[q, 0]
            scale = (abs(a[j, 0]) + abs(a[j, 1])) * (abs(a[q, 0]) + abs(a[q, 1]))
            if abs(det) <= 1e-14 * scale:
                continue
            best, least = _consider((b[j] * a[q, 1] - a[j, 1] * b[q]) / det,
                                    (a[j, 0] * b[q] - b[j] * a[q, 0]) / det, u0x, u0y, a, b,
                                    k, best, least)
    if best[2] < math.inf:
        return best[0], best[1], True
    return least[0], least[1], False


@njit(cache=True, inline="always")
def _consider(px, py, u0x, u0y, a, b, k, best, least):  # pragma: no cover - compiled
    """A candidate point: the new (nearest feasible, least violating) pair of tuples."""
    viol = _violation(px, py, a, b, k)
    dist = (px - u0x) ** 2 + (py - u0y) ** 2
    if viol <= FEASIBLE_TOL:
        if dist < best[2]:
            best = (px, py, dist)
    elif viol < least[2]:
        least = (px, py, viol)
    return best, least


@njit(cache=True, inline="always")
def safe_command(i, u, x, v, trusted, present, safety, u_max, dt, a, b):  # pragma: no cover
    """Filter robot ``i``'s command u (2,) m/s in place; returns False if its constraints
    had no common point (the least-violating command is applied).

    x, v (m, 2): the robots' sensed positions (m) and velocities over the last period
    (m/s); trusted (m,) bool: robot i's teammates it trusts (:mod:`module docstring
    <swarmftc.core.safety>`); present (m,) bool: the robots it senses; safety (2,): the
    distance ``R`` (m) and ``gamma`` (1/(m^4 s)); u_max: the command limit (m/s, inf for
    none), applied again after the filter; dt (s): the control period (the recovery
    rate is ``1/dt``). a (m, 2), b (m,): scratch. When the zero command is feasible (every
    ``b >= 0``), the optimum is no faster than ``u`` (a projection on a convex set holding
    0), so constraints that no such command can violate are dropped first; the rest's
    nearest point is the whole set's."""
    radius, gamma = safety[0], safety[1]
    recovery = 1.0 / dt   # 1/s: inside the boundary, h is to be restored within a period
    speed = math.sqrt(u[0] * u[0] + u[1] * u[1])
    k = 0
    slack = True  # every b >= 0: the zero command is feasible
    for j in range(x.shape[0]):
        if j == i or not present[j]:
            continue
        ex, ey = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
        h = ex * ex + ey * ey - radius * radius
        alpha = gamma * h * h * h + min(h, 0.0) * recovery   # the extended class-K function
        if trusted[j]:
            bound = 0.5 * alpha
        else:
            bound = alpha - 2.0 * (ex * v[j, 0] + ey * v[j, 1])
        a[k, 0], a[k, 1], b[k] = -2.0 * ex, -2.0 * ey, bound
        slack = slack and bound >= 0.0
        k += 1
    if slack:  # the optimum is no faster than u: drop what cannot bind such a command
        kept = 0
        for j in range(k):
            if b[j] < math.sqrt(a[j, 0] ** 2 + a[j, 1] ** 2) * speed * (1.0 + 1e-9):
                a[kept, 0], a[kept, 1], b[kept] = a[j, 0], a[j, 1], b[j]
                kept += 1
        k = kept
    if k == 0:
        return True
    # int64: numba may type k as the literal 0 on one path and compile twice
    ux, uy, feasible = project_halfplanes(u[0], u[1], a, b, np.int64(k))
    norm = math.sqrt(ux * ux + uy * uy)
    f = u_max / norm if norm > u_max else 1.0
    u[0], u[1] = f * ux, f * uy
    return feasible


@njit(cache=True, inline="always")
def filter_own_command(slot, col, obs, track, suspect, team, scr):  # pragma: no cover
    """The observer at ``slot`` (roster position ``col``) filters the command it applies,
    ``obs.u[slot]`` (:class:`~swarmftc.core.records.Observers`), and integrates the change
    into its ``U`` and its own ``ui`` (so that ``x - U`` and its own position estimate stay
    exact). track, suspect (m,) bool: its roster and the robots it has isolated (neither is
    trusted); ``scr`` (:class:`~swarmftc.core.records.Scratch`): ``sensed`` (2, m, 2), what
    its proximity sensor reads, every robot's position (m) and velocity over the last
    period (m/s) by roster position, and ``present`` (m,) the robots it sees; ``trusted``,
    ``ca``, ``cb`` scratch. team: ``safety``, ``u_max`` and ``dt``. Returns the
    :data:`CHANGED` and :data:`INFEASIBLE` flags of this period (0: the command stood)."""
    u, U, ui = obs.u[slot], obs.U[slot], obs.ui[slot]
    safety, u_max, dt = team.safety, team.u_max, team.dt
    sensed, present, trusted = scr.sensed, scr.present, scr.trusted
    fast = (FAST_FACTOR * u_max) ** 2   # inf without a command limit
    for j in range(track.shape[0]):
        vx, vy = sensed[1, j, 0], sensed[1, j, 1]
        trusted[j] = track[j] and not suspect[j] and vx * vx + vy * vy <= fast
    ux, uy = u[0], u[1]
    ok = safe_command(col, u, sensed[0], sensed[1], trusted, present, safety, u_max, dt,
                      scr.ca, scr.cb)
    dx, dy = u[0] - ux, u[1] - uy
    U[0] += dt * dx
    U[1] += dt * dy
    ui[col, 0] += dt * dx
    ui[col, 1] += dt * dy
    return (CHANGED if dx != 0.0 or dy != 0.0 else 0) | (0 if ok else INFEASIBLE)


@njit(cache=True)
def safety_period(plant, obs, ros, fdi, team, scr):  # pragma: no cover - compiled
    """Every robot of one trial filters its command (:func:`filter_own_command`), sensing
    every other robot, excluded ones too (they are still there), at the true positions
    ``plant.x`` (m, 2) and the velocities since ``plant.last`` (updated here)
    (:class:`~swarmftc.core.records.PlantState`); excluded robots (``ros.out``) apply no
    input and filter nothing. ``plant.avoidance`` (m, 2) counts each robot's periods in
    which the filter changed its command and those whose constraints had no common
    point."""
    x, last, counts = plant.x, plant.last, plant.avoidance
    sensed, present, out = scr.sensed, scr.present, ros.out
    m = x.shape[0]
    inv_dt = 1.0 / team.dt
    for j in range(m):
        present[j] = True
        for c in range(2):
            sensed[0, j, c] = x[j, c]
            sensed[1, j, c] = (x[j, c] - last[j, c]) * inv_dt
            last[j, c] = x[j, c]
    for i in range(m):
        if out[i]:
            continue
        count_avoidance(counts[i], filter_own_command(i, i, obs, ros.track[i],
                                                      fdi.suspect[i], team, scr))


@njit(cache=True, inline="always")
def count_avoidance(counts, flags):  # pragma: no cover - compiled
    """Add one period's :func:`filter_own_command` flags to a robot's counts (2,):
    periods with its command changed, periods with no safe command."""
    if flags & CHANGED:
        counts[0] += 1
    if flags & INFEASIBLE:
        counts[1] += 1
