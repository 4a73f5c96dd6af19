"""The compiled per-robot kernels against the equations written densely in numpy."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmftc.core.fdi import grace_decisions, isolation_events, register_isolation
from swarmftc.core.observer import robot_step, robot_step_in_passes
from swarmftc.core.records import Heard, Observers, Team


def test_robot_step_is_eqs_14_12_6(rng):
    m, n = 6, 3
    ko, kc, dt = 5.0, 3.0, 0.01
    yh = rng.normal(size=(m, m, n))
    ui = rng.normal(size=(m, m, n))
    U = rng.normal(size=n)
    meas = rng.normal(size=n)
    c, cd = rng.normal(size=n), rng.normal(size=n)
    off = rng.normal(size=(m, n))
    i = 2
    nbrs = np.array([0, 4, 5])
    track = np.ones(m, bool)
    track[3] = False                 # robot 3 excluded by this observer
    sends = np.ones((m, m), bool)
    sends[5, 1] = False              # neighbour 5 no longer carries robot 1
    ui0, U0 = ui[i].copy(), U.copy()
    acc, cnt = np.empty((m, n)), np.empty(m)
    xd_dot = np.broadcast_to(cd, (m, n)).copy()
    team = Team(np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros(0), False,
                np.zeros((1, n)), np.zeros((1, n)), ko, kc, dt, 1, -1, True, np.inf, 0,
                np.zeros(4), np.zeros(2))
    ptr = np.zeros(m + 1, dtype=np.int64)
    ptr[i + 1:] = len(nbrs)                  # observer i's in-neighbours: rows nbrs
    heard = Heard(yh, sends, ptr, nbrs, nbrs)
    obs = Observers(yh, np.empty((m, m, n)), ui, np.broadcast_to(U, (m, n)).copy(),
                    np.empty((m, n)), np.broadcast_to(meas, (m, n)).copy(), np.empty((m, m)))
    robot_step(heard, i, i, track, True, obs, c + off, xd_dot, team, acc, cnt,
               np.ones(m))
    yh_out, rn, u = obs.yh_next[i], obs.rn[i], obs.u[i]
    for k in range(m):
        if not track[k]:
            assert np.isnan(rn[k])
            continue
        r = sum(yh[j, k] - yh[i, k] for j in nbrs if sends[j, k])
        if k == i:
            r = r + meas - U0 - yh[i, i]
        uh = cd + kc * (c + off[k] - (yh[i, k] + ui0[k]))
        np.testing.assert_allclose(rn[k], np.linalg.norm(r), rtol=1e-13)
        np.testing.assert_allclose(yh_out[k], yh[i, k] + dt * ko * r, rtol=1e-13)
        np.testing.assert_allclose(ui[i, k], ui0[k] + dt * uh, rtol=1e-13)
        if k == i:
            np.testing.assert_allclose(u, uh, rtol=1e-13)
    np.testing.assert_allclose(obs.U[i], U0 + dt * u)
    # an excluded robot computes but applies no input
    robot_step(heard, i, i, track, False, obs, c + off, xd_dot, team, acc, cnt,
               np.ones(m))
    np.testing.assert_array_equal(obs.u[i], 0.0)


@settings(max_examples=120, deadline=None)
@given(m=st.integers(1, 40), n=st.integers(1, 3), seed=st.integers(0, 2**32 - 1),
       lost=st.booleans(), limited=st.booleans(), measured=st.booleans(),
       active=st.booleans())
def test_robot_step_in_passes_has_the_bits_of_robot_step(m, n, seed, lost, limited,
                                                         measured, active):
    """The threaded build's loop order computes what robot_step does, bit for bit: every
    row and scalar it writes, with messages that leave robots out (``lost``: some, between
    messages that carry every robot, which it adds up to three at a time), a command
    limit that binds for some robots, a missing measurement and an excluded robot."""
    rng = np.random.default_rng(seed)
    i = int(rng.integers(m))
    yh = rng.normal(size=(m, m, n))
    nbrs = rng.permutation(m)[:int(rng.integers(0, min(m, 8) + 1))].astype(np.int64)
    sends = np.ones((m, m), bool)
    if lost:   # about half the messages leave robots out: rows that carry every component
        part = rng.random(m) < 0.5   # (added as streams) between rows that do not
        sends[part] &= rng.random((int(part.sum()), m)) > 0.3
    track = rng.random(m) > 0.2
    track[i] = True
    ptr = np.zeros(m + 1, np.int64)
    ptr[i + 1:] = len(nbrs)
    xd, xd_dot = rng.normal(size=(m, n)), np.broadcast_to(rng.normal(size=n), (m, n)).copy()
    u_max = 1.5 if limited else np.inf
    team = Team(np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros(0), False,
                np.zeros((1, n)), np.zeros((1, n)), 5.0, 3.0, 0.01, 1, -1, True, u_max, 0,
                np.zeros(4), np.zeros(2))
    meas = rng.normal(size=(m, n)) if measured else np.full((m, n), np.nan)
    ui, U = rng.normal(size=(m, m, n)), rng.normal(size=(m, n))
    outs = []
    for kernel in (robot_step, robot_step_in_passes):
        obs = Observers(yh, np.full((m, m, n), 7.0), ui.copy(), U.copy(), np.full((m, n), 7.0),
                        meas, np.full((m, m), 7.0))
        scale = np.ones(m)
        kernel(Heard(yh, sends, ptr, nbrs, nbrs), i, i, track, active, obs, xd, xd_dot, team,
               np.empty((m, n)), np.empty(m), scale)
        outs.append((obs.yh_next[i], obs.rn[i], obs.ui[i], obs.U[i], obs.u[i], scale))
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)   # NaN where NaN; -0.0 == 0.0 aside, the bits
        assert a.tobytes() == b.tobytes()


def test_isolation_is_eq_25():
    m = 4
    track = np.ones(m, bool)
    suspect = np.zeros(m, bool)
    prev = np.zeros(m, bool)
    out = np.zeros(m, np.int64)
    mu = np.full(m, 1.0)
    # one residual over: isolated once (rising edge), not again while it stays over
    assert isolation_events(np.array([0.5, 2.0, 0.5, 0.1]), mu, track, suspect, prev, out) == 1
    assert out[0] == 1
    assert isolation_events(np.array([0.5, 2.0, 0.5, 0.1]), mu, track, suspect, prev, out) == 0
    # two over at once: not isolable under eq. 25
    prev[:] = False
    assert isolation_events(np.array([2.0, 2.0, 0.5, 0.1]), mu, track, suspect, prev, out) == 0
    # once robot 1 is suspected, a second fault on robot 0 is isolated (Remark 3.1)
    suspect[1] = True
    assert isolation_events(np.array([2.0, 2.0, 0.5, 0.1]), mu, track, suspect, prev, out) == 1
    assert out[0] == 0
    # robots off the roster are ignored
    prev[:] = False
    track[2] = False
    suspect[:] = False
    assert isolation_events(np.array([0.5, 0.5, 9.0, 3.0]), mu, track, suspect, prev, out) == 1
    assert out[0] == 3


def test_register_isolation_schedules_resize_once():
    suspect = np.zeros(3, bool)
    resize = np.full(3, -1, np.int64)
    decide = np.full(3, -1, np.int64)
    assert register_isolation(0, 2, 100, suspect, resize, 600, decide, -1) == 700
    assert resize.tolist() == [-1, -1, 700] and suspect[2]
    assert register_isolation(0, 2, 150, suspect, resize, 600, decide, -1) == -1  # first only
    assert register_isolation(0, 0, 150, suspect, resize, 600, decide, -1) == -1  # not itself
    assert suspect[0] and resize[0] == -1
    # with a grace time the decision waits
    suspect[:] = False
    resize[:] = -1
    assert register_isolation(0, 1, 100, suspect, resize, 600, decide, 500) == -1
    assert decide.tolist() == [-1, 600, -1] and resize.tolist() == [-1, -1, -1]


def test_grace_decisions_clear_or_exclude():
    suspect = np.array([False, True, True])
    decide = np.array([-1, 600, 600])
    resize = np.full(3, -1, np.int64)
    out = np.zeros(3, np.int64)
    r_norm = np.array([0.1, 0.5, 2.0])
    mu = np.ones(3)
    cleared, due = grace_decisions(600, r_norm, mu, suspect, decide, resize, 100, out)
    assert cleared == 1 and out[0] == 1 and not suspect[1]    # back under: cleared
    assert due == 700 and resize.tolist() == [-1, -1, 700]    # still over: excluded
    assert decide.tolist() == [-1, -1, -1] and suspect[2]
    assert grace_decisions(601, r_norm, mu, suspect, decide, resize, 100, out) == (0, -1)
