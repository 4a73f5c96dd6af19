"""What a resize carries over into the residuals, for any team size (``design.switch``):
the bound on the noise part (``errordynamics.switch_excess_bound``) against its exact
definition, the initial error as the old roster left it
(``errordynamics.switched_initial_response``) against the dense recursion, and the
100-robot swarm whose healthy robot 81 was excluded after robot 2 before these existed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import solve_discrete_lyapunov

import swarmftc
from swarmftc.core.errordynamics import (
    LapCSR,
    OnesPowers,
    _advance_ones,
    _csr,
    _difference_rest,
    _difference_variance,
    a_matrix,
    changed_rows,
    nonnegative_steps,
    switch_excess_bound,
    switched_initial_response,
)

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def _exact_excess(lap_old, lap_new, keep, ko, dt, std, process, steps):
    """``Var r[i, k](t) - S[i, k]`` for t < steps after the switch (steps, m_n, m_n), and
    ``S`` (m_n, m_n), from the definition: dense Lyapunov solutions of both rosters, the
    old one's restricted to ``keep``, then ``P <- F P F^T + Q`` under the new one."""
    m = lap_new.shape[0]
    h = dt * ko
    out = np.zeros((steps, m, m))
    steady = np.zeros((m, m))
    for k in range(m):
        def model(lap, kk):
            a = a_matrix(lap, kk)
            q = np.full(a.shape, process ** 2)
            q[kk, kk] += (h * std) ** 2
            return a, np.eye(len(a)) - h * a, q

        _, f_old, q_old = model(lap_old, int(keep[k]))
        a, f, q = model(lap_new, k)
        p_inf = solve_discrete_lyapunov(f, q)
        steady[:, k] = np.diag(a @ p_inf @ a.T) + (std ** 2) * (np.arange(m) == k)
        p = solve_discrete_lyapunov(f_old, q_old)[np.ix_(keep, keep)]
        for t in range(steps):
            out[t, :, k] = np.diag(a @ (p - p_inf) @ a.T)
            p = f @ p @ f.T + q
    return out, steady


def _strong(adj):
    import networkx as nx

    return nx.is_strongly_connected(nx.from_numpy_array(adj.T, create_using=nx.DiGraph))


@st.composite
def switches(draw):
    """A random strongly connected digraph of 4-8 robots, one or two of them removed
    (the rest still strongly connected), and a noise model."""
    m = draw(st.integers(4, 8))
    adj = np.zeros((m, m))
    for i in range(m):
        adj[i, (i - 1) % m] = 1.0   # a ring keeps it strongly connected
    for _ in range(draw(st.integers(0, m))):
        i, j = draw(st.integers(0, m - 1)), draw(st.integers(0, m - 1))
        if i != j:
            adj[i, j] = 1.0
    gone = sorted(set(draw(st.lists(st.integers(0, m - 1), min_size=1, max_size=2))))
    keep = np.array([i for i in range(m) if i not in gone])
    if not _strong(adj[np.ix_(keep, keep)]):
        adj[np.ix_(keep, keep)] += np.roll(np.eye(len(keep)), -1, axis=1)
        adj = np.minimum(adj, 1.0)
        np.fill_diagonal(adj, 0.0)
    lap_old = np.diag(adj.sum(axis=1)) - adj
    sub = adj[np.ix_(keep, keep)]
    lap_new = np.diag(sub.sum(axis=1)) - sub
    dt = draw(st.sampled_from([0.01, 0.03]))    # 0.03: F has negative entries (no tail)
    process = draw(st.sampled_from([0.0, 2e-4]))
    return lap_old, lap_new, keep, dt, process


@settings(max_examples=25, deadline=None)
@given(switches())
def test_the_switch_bound_covers_the_exact_variance_at_every_step(case):
    """``(sqrt(S) + b_0)^2`` bounds the variance at every step after the switch, and from
    the steps it is held, ``sqrt(S) + rest`` bounds the deviation (the steady thresholds
    after the hold add the quantile times ``rest``)."""
    lap_old, lap_new, keep, dt, process = case
    ko, std = 5.0, 0.03
    excess, steady = _exact_excess(lap_old, lap_new, keep, ko, dt, std, process, 1)
    var, steps, rest = switch_excess_bound(lap_old, lap_new, keep, ko, dt, std, steady,
                                           process=process)
    horizon = steps + 400
    excess, _ = _exact_excess(lap_old, lap_new, keep, ko, dt, std, process, horizon)
    total = steady[None] + excess
    assert np.all(var[None] >= total * (1 - 1e-9) - 1e-300)
    after = np.sqrt(np.maximum(total[steps:], 0.0))
    allowed = np.sqrt(steady * (1 + 1e-3)) + rest
    assert np.all(after <= allowed[None] * (1 + 1e-9))


@settings(max_examples=25, deadline=None)
@given(switches())
def test_the_switch_bound_holds_where_its_sums_stop_on_negligible_terms(case):
    """With every ``F`` nonnegative (dt = 0.01), a column whose terms become negligible
    before its telescoped sum is certified still has its rest bounded
    (``errordynamics._rest_factors``): a tolerance of 1e30 makes every column that is not
    certified by then stop so, ``m + 1`` steps in, and ``(sqrt(S) + b_0)^2`` still covers
    the exact variance at every step (the rest was dropped before: this failed)."""
    lap_old, lap_new, keep, _, process = case
    ko, std, dt = 5.0, 0.03, 0.01
    assert nonnegative_steps(lap_new, ko, dt) and nonnegative_steps(lap_old, ko, dt)
    _, steady = _exact_excess(lap_old, lap_new, keep, ko, dt, std, process, 1)
    var, steps, _ = switch_excess_bound(lap_old, lap_new, keep, ko, dt, std, steady,
                                        process=process, rtol=1e30)
    assert steps <= len(keep) + 2   # stopped on negligible terms, not by the certificate
    excess, _ = _exact_excess(lap_old, lap_new, keep, ko, dt, std, process, 2000)
    assert np.all(var[None] >= (steady[None] + excess) * (1 - 1e-9) - 1e-300)


@settings(max_examples=25, deadline=None)
@given(switches())
def test_the_old_rosters_deviation_is_bounded_where_its_sums_stop_on_negligible_terms(case):
    """``Var(c_j . z_k)`` of the old roster (``errordynamics._difference_variance``, the
    ``sigma`` of the switch bound) where its columns stop on negligible terms once their
    sums are not 0 (a tolerance of 1e30, dt = 0.01: every ``F`` nonnegative), plus the rest
    ``_difference_rest`` bounds, covers its definition summed over 20,000 steps (the rest
    was dropped before: this failed)."""
    lap_old, _, keep, _, process = case
    ko, std, dt = 5.0, 0.03, 0.01
    h, m = dt * ko, lap_old.shape[0]
    changed = changed_rows(lap_old, keep)
    if not len(changed.rows):
        return
    acc, top, ok = _difference_variance(LapCSR(*_csr(lap_old)), changed, h, std, process,
                                        1e30, 1e-8, True, 20000)
    assert ok and top.any()   # columns stopped so (one whose sum is still 0 goes on)
    bound = acc + _difference_rest(lap_old, changed, top, h, (process / std) ** 2)
    cs = np.zeros((len(changed.rows), m))   # the c_j, dense
    for jj, j in enumerate(changed.rows):
        for l in changed.idx[changed.ptr[jj]:changed.ptr[jj + 1]]:
            cs[jj, j] += 1.0
            cs[jj, l] -= 1.0
    exact = np.zeros_like(acc)
    for k in range(m):
        f = np.eye(m) - h * a_matrix(lap_old, k)
        v, ones = np.zeros(m), np.ones(m)
        v[k] = h * std
        for _ in range(20000):   # z_k = sum_s F^s (b w + process 1 e)
            exact[:, k] += (cs @ v) ** 2 + process ** 2 * (cs @ ones) ** 2
            v, ones = f @ v, f @ ones
    assert np.all(bound >= exact * (1 - 1e-9))


def test_the_switch_bound_at_100_robots_is_within_four_times_the_exact_deviation():
    """The 100-robot swarm's switch without robot 2 (dense exact path: 67 s here, so one
    column's worth of it): the bound holds and is within 4x of the exact deviation
    (measured: 3.81 x at worst, 1.04 x median over all pairs)."""
    d = swarmftc.TeamDesign(_swarm(100))
    a_old, a_new = d.analysis(frozenset()), d.analysis(frozenset({1}))
    keep = np.array([i for i in range(d.m) if i != 1])
    std = d.scenario.noise.std
    var, _, _ = switch_excess_bound(a_old["lap"], a_new["lap"], keep, d.ko, d.dt, std,
                                    a_new["variance"])
    lap_old, lap_new = a_old["lap"], a_new["lap"]
    h = d.dt * d.ko
    for k in (0, 4, 87):   # the first robot, a neighbour of robot 2's and a far one
        a = a_matrix(lap_new, k)
        f = np.eye(len(a)) - h * a
        f_old = np.eye(d.m) - h * a_matrix(lap_old, int(keep[k]))
        q_old = np.zeros((d.m, d.m))
        q_old[keep[k], keep[k]] = (h * std) ** 2
        q = np.zeros_like(f)
        q[k, k] = (h * std) ** 2
        p_inf = solve_discrete_lyapunov(f, q)
        p = solve_discrete_lyapunov(f_old, q_old)[np.ix_(keep, keep)]
        top = np.zeros(len(a))
        for _ in range(3000):
            top = np.maximum(top, np.diag(a @ (p - p_inf) @ a.T))
            p = f @ p @ f.T + q
        exact = a_new["variance"][:, k] + top
        assert np.all(var[:, k] >= exact * (1 - 1e-9))
        assert np.sqrt(var[:, k] / exact).max() < 4.0


@settings(max_examples=20, deadline=None)
@given(switches(), st.integers(0, 400))
def test_the_switched_initial_error_is_the_dense_recursion(case, step):
    """``A_new F_new^t (F_old^step 1)[keep]``: equal to the dense recursion on its exact
    rows, and the envelope above it at every step (gap rows and tail) down to its
    tolerance 1e-8."""
    lap_old, lap_new, keep, dt, _ = case
    ko = 5.0
    dec = switched_initial_response(lap_old, lap_new, keep, ko, dt, step)
    h = dt * ko
    m = len(keep)
    top = np.zeros((m, m))
    for k in range(m):
        f_old = np.eye(len(lap_old)) - h * a_matrix(lap_old, int(keep[k]))
        u = np.linalg.matrix_power(f_old, step) @ np.ones(len(lap_old))
        v = u[keep]
        a = a_matrix(lap_new, k)
        f = np.eye(m) - h * a
        for t in range(1500):
            w = a @ v
            got = np.abs(dec.at(t)[:, k])
            # zero once under tol = 1e-8 (as the roster's own term)
            assert np.all(got >= np.abs(w) * (1 - 1e-9) - 1e-8), (k, t)
            if t < min(len(dec.table), dec.start) and not (t == len(dec.table) - 1
                                                             and dec.start > len(dec.table)):
                np.testing.assert_allclose(dec.table[t][:, k], w, rtol=1e-9, atol=1e-14)
            top[:, k] = np.maximum(top[:, k], np.abs(w))
            v = f @ v
    assert np.all(dec.peak() >= top * (1 - 1e-9))


@settings(max_examples=25, deadline=None)
@given(switches(), st.lists(st.integers(0, 60), min_size=1, max_size=12),
       st.sampled_from([4, 7, 256]), st.integers(0, 6))
def test_powers_from_checkpoints_are_those_from_one(case, steps, every, room):
    """``OnesPowers.at(t)``, in any order of calls and whatever checkpoints earlier calls
    left (every ``every`` steps, at most ``room`` of them), is bit for bit the ``t`` steps
    from 1; what it returns is the caller's (changing it changes no later answer); it
    keeps checkpoints where it has room."""
    lap_old = case[0]
    m, h = len(lap_old), 0.01 * 5.0
    powers = type("Powers", (OnesPowers,), {"EVERY": every})(lap_old, h,
                                                             budget=8 * m * m * room)
    for t in steps:
        got = powers.at(t)
        want = np.ones((m, m))
        _advance_ones(LapCSR(*_csr(lap_old)), h, want, t)
        assert np.array_equal(got, want), t
        got[...] = np.nan
        assert len(powers._saved) <= room + 1
    assert all(t % every == 0 for t in powers._saved)
    if room and max(steps) >= every:   # (it does keep them: later calls start there)
        assert len(powers._saved) > 1


def _swarm(size, delay=3.0, duration=60.0):
    with open(SCENARIOS / "swarm_1000.toml", "rb") as fh:
        data = tomllib.load(fh)
    data["team"]["size"] = size
    data["fdi"]["max_detection_delay"] = delay
    data["sim"].update(duration=duration, seed=3141116543)
    return swarmftc.scenario_from_dict(data)


def test_a_100_robot_swarm_excludes_only_the_faulty_robot():
    """Before the switch was derived for large teams, observers 47, 88 and 56 (which hear
    robot 2) isolated healthy robot 81 in the step robot 2 was excluded (their residuals
    about 81 lost robot 2's term, which held the old roster's slow initial error), and
    the team excluded it too."""
    res = swarmftc.simulate(_swarm(100))
    s = res.summary()
    assert [e["robot"] for e in s["exclusions"]] == [2]
    assert s["false_alarms"] == []
    # the switch's thresholds were held for the transient only, then the new roster's
    # steady thresholds (a little above, where the bound is loose) apply
    d = res.design
    held, settle, steady = d.switch(frozenset(), frozenset({1}), res.resizes[0][0])
    assert settle * d.dt < 10.0
    live = np.flatnonzero(d.plan(frozenset({1})).live)
    ratio = steady / d.plan(frozenset({1})).steady[np.ix_(live, live)]
    assert ratio.min() >= 1.0 and np.median(ratio) < 1.05


def test_a_switch_out_of_a_split_roster_is_held_not_derived():
    """On the paper's ring with chords, the roster of robots 4 and 5 alone is not strongly
    connected (its observers make no decisions: infinite thresholds) and that of robot 5
    alone is; the switch from the first to the second takes the hold rule (the split
    roster's error has no stationary variance to carry over), where deriving it stopped a
    run with a singular Lyapunov equation (a team on clipped unicycles that excluded
    robots one after another)."""
    from swarmftc.design import TeamDesign

    d = TeamDesign(swarmftc.load_scenario(SCENARIOS / "paper.toml"))
    split, alone = frozenset({0, 1, 2}), frozenset({0, 1, 2, 3})
    assert np.all(np.isinf(d.plan(split).steady[3:, 3:]))
    assert d.switch(split, alone, 500) is None
    held, until, steady = d.transition(split, alone, 500, 4)
    assert np.isinf(held[4]) and until == 500 + d.plan(alone).hold_steps
    np.testing.assert_array_equal(steady, d.plan(alone).steady[4])
