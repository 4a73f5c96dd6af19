"""One robot's control period: residual (eq. 14), control (eq. 12), observer (eq. 6).

:func:`robot_step` is the only implementation of these equations. It updates one
observer row; the team simulator calls it for every row and :class:`~swarmftc.robot.RobotNode`
for its own, so one robot, a team and a batch run the same compiled code.

Coordinates (MATH.md): robot i keeps ``yh[i, k]`` (estimate of ``y_k = x_k - int u_k``),
``ui[i, k]`` (integral of its estimate of ``u_k``) and ``U_i`` (integral of its applied
input); its position estimate is ``xh[i, k] = yh[i, k] + ui[i, k]``. Units: m, s, m/s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def robot_step(yh, row, nbr_rows, nbr_cols, sends, track, self_col, active, meas, U, ui, xd,
               xd_dot, ko, kc, dt, yh_out, r_norm, u, acc, cnt):  # pragma: no cover
    """Advance observer ``row`` of the stack ``yh`` by one period ``dt``.

    yh (P, m, n): estimate rows available to this robot (its own is ``row``; in-neighbour
        messages are ``nbr_rows``). sends (P, m) bool: which components each row carries.
    nbr_cols (d,): roster position of each in-neighbour; it is heard only if ``track`` has it.
    track (m,) bool: the robot's roster. self_col: its own roster position. active: False
    once the robot has been excluded (it then applies no input).
    meas (n,): its position measurement. U (n,): integral of its applied input (updated).
    ui (m, n): integral of its input estimates (updated). xd, xd_dot (m, n): desired
    positions ``J^-1 sigma_d`` of its roster and their rates (m, m/s).
    Outputs: yh_out (m, n) the next estimate row; r_norm (m,) ``||r[row, k]||`` (NaN off the
    roster); u (n,) the command to apply, ``u_hat[row, self_col]`` (zero if not active).
    acc (m, n) and cnt (m,) are scratch. Components off the roster are computed but unused.
    """
    m = yh.shape[1]
    n = yh.shape[2]
    # eq. 14, neighbour part: sum_j yh[j, k] and the count of heard in-neighbours carrying k
    first = True
    for jj in range(nbr_rows.shape[0]):
        if not track[nbr_cols[jj]]:
            continue
        j = nbr_rows[jj]
        if first:
            for k in range(m):
                w = 1.0 if sends[j, k] else 0.0
                cnt[k] = w
                for a in range(n):
                    acc[k, a] = w * yh[j, k, a]
            first = False
            continue
        for k in range(m):
            w = 1.0 if sends[j, k] else 0.0
            cnt[k] += w
            for a in range(n):
                acc[k, a] += w * yh[j, k, a]
    if first:  # no heard in-neighbour
        acc[:, :] = 0.0
        cnt[:] = 0.0
    dtko = dt * ko
    # own component first: eq. 14's measurement term delta_ik (x_meas_i - U_i - yh[i,i])
    sq = 0.0
    for a in range(n):
        own = yh[row, self_col, a]
        r = acc[self_col, a] - cnt[self_col] * own + (meas[a] - U[a] - own)
        uh = xd_dot[self_col, a] + kc * (xd[self_col, a] - (own + ui[self_col, a]))
        yh_out[self_col, a] = own + dtko * r
        ui[self_col, a] += dt * uh
        sq += r * r
        u[a] = uh if active else 0.0
        U[a] += dt * u[a]
    r_norm[self_col] = math.sqrt(sq)
    for k in range(m):
        if k == self_col:
            continue
        sq = 0.0
        for a in range(n):
            own = yh[row, k, a]
            r = acc[k, a] - cnt[k] * own                   # eq. 14: sum_j (yh[j,k] - yh[i,k])
            uh = xd_dot[k, a] + kc * (xd[k, a] - (own + ui[k, a]))  # eq. 12
            yh_out[k, a] = own + dtko * r                  # eq. 6 (y coordinates, Euler)
            ui[k, a] += dt * uh
            sq += r * r
        r_norm[k] = math.sqrt(sq) if track[k] else np.nan


@njit(cache=True, inline="always")
def apply_input(x, u, gain, bias, dt):  # pragma: no cover - compiled
    """Plant (eq. 1): ``x += dt * (gain u + bias)``; x, u, bias (m, n), gain (m,)."""
    m, n = x.shape
    for i in range(m):
        for a in range(n):
            x[i, a] += dt * (gain[i] * u[i, a] + bias[i, a])


@njit(cache=True, inline="always")
def excluded_by_neighbours(nbr_rows, nbr_cols, sends, track, self_col):  # pragma: no cover
    """True if a heard in-neighbour's message no longer carries this robot: the team has
    excluded it (it then leaves: no input, its fault alone moves it)."""
    for jj in range(nbr_rows.shape[0]):
        if track[nbr_cols[jj]] and not sends[nbr_rows[jj], self_col]:
            return True
    return False
