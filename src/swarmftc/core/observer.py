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


@njit(cache=True)
def robot_step(yh, row, nbr_rows, nbr_cols, sends, track, self_col, active, meas, U, ui, c,
               cdot, off, ko, kc, dt, yh_out, r_norm, u, acc, cnt):  # pragma: no cover
    """Advance observer ``row`` of the stack ``yh`` by one period ``dt``.

    yh (P, m, n): estimate rows available to this robot (its own is ``row``; in-neighbour
        messages are ``nbr_rows``). sends (P, m) bool: which components each row carries.
    nbr_cols (d,): roster position of each in-neighbour; it is heard only if ``track`` has it.
    track (m,) bool: the robot's roster. self_col: its own roster position. active: False
    once the robot has been excluded (it then applies no input).
    meas (n,): its position measurement. U (n,): integral of its applied input (updated).
    ui (m, n): integral of its input estimates (updated). c, cdot (n,): desired centroid
    and rate; off (m, n): formation offsets, so ``xd_k = c + off[k]``.
    Outputs: yh_out (m, n) the next estimate row; r_norm (m,) ``||r[row, k]||`` (NaN off the
    roster); u (n,) the command to apply, ``u_hat[row, self_col]`` (zero if not active).
    acc (m, n) and cnt (m,) are scratch.
    """
    m = yh.shape[1]
    n = yh.shape[2]
    # eq. 14, neighbour part: sum_j yh[j, k] over heard in-neighbours j that carry k
    acc[:, :] = 0.0
    cnt[:] = 0.0
    for jj in range(nbr_rows.shape[0]):
        if not track[nbr_cols[jj]]:
            continue
        j = nbr_rows[jj]
        for k in range(m):
            if sends[j, k]:
                cnt[k] += 1.0
                for a in range(n):
                    acc[k, a] += yh[j, k, a]
    for k in range(m):
        if not track[k]:
            for a in range(n):
                yh_out[k, a] = yh[row, k, a]
            r_norm[k] = np.nan
            continue
        sq = 0.0
        for a in range(n):
            own = yh[row, k, a]
            # eq. 14: sum_j (yh[j,k] - yh[i,k]) + delta_ik (x_meas_i - U_i - yh[i,i])
            r = acc[k, a] - cnt[k] * own
            if k == self_col:
                r += meas[a] - U[a] - own
            # eq. 12 with J^-1 applied to sigma_d: u_hat = xd_dot + k_c (xd - xh)
            uh = cdot[a] + kc * (c[a] + off[k, a] - (own + ui[k, a]))
            if k == self_col:
                u[a] = uh if active else 0.0
            # eq. 6 in y coordinates, explicit Euler: dyh/dt = k_o r, dui/dt = u_hat
            yh_out[k, a] = own + dt * ko * r
            ui[k, a] += dt * uh
            sq += r * r
        r_norm[k] = math.sqrt(sq)
    for a in range(n):
        U[a] += dt * u[a]


@njit(cache=True)
def apply_input(x, u, gain, bias, dt):  # pragma: no cover - compiled
    """Plant (eq. 1): ``x += dt * (gain u + bias)``; x, u, bias (m, n), gain (m,)."""
    m, n = x.shape
    for i in range(m):
        for a in range(n):
            x[i, a] += dt * (gain[i] * u[i, a] + bias[i, a])


@njit(cache=True)
def excluded_by_neighbours(nbr_rows, nbr_cols, sends, track, self_col):  # pragma: no cover
    """True if a heard in-neighbour's message no longer carries this robot: the team has
    excluded it (it then leaves: no input, its fault alone moves it)."""
    for jj in range(nbr_rows.shape[0]):
        if track[nbr_cols[jj]] and not sends[nbr_rows[jj], self_col]:
            return True
    return False
