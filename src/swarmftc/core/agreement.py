"""The resize step the team agrees on through its messages (eq. 29: ``t_r = min t_d +
Delta_d_max``).

Every estimate message carries its sender's scheduled drops (its ``resize_at`` row: the
step at which it will drop each robot, -1 for none). At the start of each period, after the
resizes due then, an observer takes from each in-neighbour message it heard (of the previous
period) the earliest drop step for every robot it still tracks other than itself, never
before the next step; its own isolations keep the earlier of their own step and the one
taken (:func:`~swarmftc.core.fdi.register_isolation`). The first isolation of a robot
schedules its drop ``Delta_d_max`` later, and that step crosses one link per period, so
every teammate it reaches within ``Delta_d_max - 1`` periods drops the robot at the same
step: no period in which neighbours run different rosters, and the error dynamics switch
once, for everyone, from one roster's to the other's. (A link that loses messages only
delays the step's spread; a teammate it does not reach in time drops the robot a period
after it hears, and one cut off entirely, on its own schedule.)

:func:`take_drops` is the rule for one observer and one message; the team simulators run
it over every heard link (:func:`agree`), a :class:`~swarmftc.robot.RobotNode` over the
messages in its inbox, the same way.
"""

from __future__ import annotations

import numpy as np

from .links import delivered


def take_drops(mine: np.ndarray, track: np.ndarray, self_col: int, offer: np.ndarray,
               step: int, apply: bool = True) -> bool:
    """One heard message's drops ``offer`` (m,) int64 into an observer's schedule ``mine``
    (m,) int64 (in place if ``apply``) at the start of period ``step``: for every robot it
    tracks (``track`` (m,) bool) other than itself (``self_col``), the earlier of its own
    step and the offered one, never before ``step + 1``. Returns True if that changes (or
    would change) something."""
    want = (offer >= 0) & track
    want[self_col] = False
    if not want.any():
        return False
    at = np.maximum(offer, step + 1)
    better = want & ((mine < 0) | (at < mine))
    if apply:
        mine[better] = at[better]
    return bool(better.any())


def agree(resize_at: np.ndarray, track: np.ndarray, ptr: np.ndarray, idx: np.ndarray,
          loss: np.ndarray, seed: int, step: int) -> bool:
    """Every observer of one trial takes the drops its heard in-neighbours' messages of
    the previous period carry (:func:`take_drops`): ``resize_at`` (m, m) int64 [observer,
    robot] as it stood at the end of that period (updated in place), ``track`` (m, m) bool;
    in-links as CSR ``ptr``, ``idx`` (positions) with each link's loss probability ``loss``
    (E,) and the trial's ``seed`` (:func:`~swarmftc.core.links.delivered`). Returns True if
    a message still carries a drop that would change a schedule (the simulators then stop
    at the next period to take it)."""
    offers = resize_at.copy()   # what the messages carry, before anyone takes anything
    proposing = (offers >= 0).any(axis=1)
    if not proposing.any():
        return False
    pending = False
    for i in range(len(resize_at)):
        for e in range(ptr[i], ptr[i + 1]):
            j = idx[e]
            if not proposing[j] or not track[i, j]:
                continue
            if not take_drops(resize_at[i], track[i], i, offers[j], step, apply=False):
                continue
            if delivered(seed, j, i, step, loss[e]):
                take_drops(resize_at[i], track[i], i, offers[j], step)
            pending = True   # (what was taken goes out in this period's messages)
    return pending
