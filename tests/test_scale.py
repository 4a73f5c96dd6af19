"""Designs whose cost follows what they produce (issue 14): compact decaying terms with a
certified geometric tail, variance sums with a closed-form rest, streamed delay bounds,
connectivity checks in O(m (m + E)), random graphs that stay sparse, and recordings that
keep what a large team can use."""

from __future__ import annotations

import math
from types import SimpleNamespace

import networkx as nx
import numpy as np
import pytest
import scipy.linalg as sl
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

import swarmftc
from conftest import base_dict
from swarmftc import graphs
from swarmftc.connectivity import splitting_positions, strongly_connected
from swarmftc.core import errordynamics as ed
from swarmftc.core import thresholds as th
from swarmftc.core.envelope import Decay, add_decay_row, decay_at, tail_factor
from swarmftc.design import TeamDesign


def ring_chords_lap(m: int, chords=(1, 2)) -> np.ndarray:
    """Laplacian of a directed ring with chords ``p -> p + c``: a slow, nonnegative team."""
    lap = np.zeros((m, m))
    for c in chords:
        for p in range(m):
            lap[(p + c) % m, p] -= 1.0
            lap[(p + c) % m, (p + c) % m] += 1.0
    return lap


@njit(cache=True)
def _compiled_series(table, base, rate, start, end, steps, out):
    for q in range(steps.shape[0]):
        f = tail_factor(rate, start, end, steps[q])
        for i in range(out.shape[1]):
            for k in range(out.shape[2]):
                out[q, i, k] = decay_at(table, base, start, f, steps[q], i, k)


@njit(cache=True)
def _compiled_rows(table, base, rate, start, end, steps, steady, out):
    for q in range(steps.shape[0]):
        f = tail_factor(rate, start, end, steps[q])
        for i in range(out.shape[1]):
            add_decay_row(table, base, start, f, steps[q], i, steady[i], out[q, i])


@settings(max_examples=40, deadline=None)
@given(rows=st.integers(1, 6), gap=st.integers(0, 5), tail=st.integers(0, 30),
       rate=st.floats(0.0, 0.999), seed=st.integers(0, 10_000))
def test_compiled_lookup_equals_the_python_one(rows, gap, tail, rate, seed):
    """decay_at and add_decay_row (the loops') and Decay.at/series/row (Python) read the
    same term, bit for bit."""
    rng = np.random.default_rng(seed)
    start = rows + gap if gap else rows
    d = Decay(rng.random((rows, 3, 3)), rng.random((3, 3)), rate, start, start + tail)
    steps = np.arange(start + tail + 5)
    out = np.empty((len(steps), 3, 3))
    _compiled_series(d.table, d.base, d.rate, d.start, d.end, steps, out)
    np.testing.assert_array_equal(out, d.series(steps))
    steady = rng.random((3, 3))
    rows_out = np.empty_like(out)
    _compiled_rows(d.table, d.base, d.rate, d.start, d.end, steps, steady, rows_out)
    np.testing.assert_array_equal(rows_out, steady[None] + out)
    for s in steps:
        np.testing.assert_array_equal(d.at(int(s)), out[s])
        np.testing.assert_array_equal(d.row(int(s), 1), out[s, 1])
    cut = d.until(start + tail // 2)
    np.testing.assert_array_equal(cut.series(steps[: start + tail // 2]),
                                  out[: start + tail // 2])
    assert not cut.series(steps[start + tail // 2:]).any()


def test_a_tail_bounds_the_exact_response_and_stays_close_over_its_span():
    """Past a tiny budget the term is the last exact rows, one row for the steps not stored,
    then W[s-1] r^t: above the exact W at every step, and within TAIL_TIGHTNESS of it over
    the span it was made for."""
    lap = ring_chords_lap(12)
    ko, dt, span = 5.0, 0.01, 3000
    exact = ed.initial_response(lap, ko, dt)
    assert exact.is_exact and len(exact.table) > 1000
    small = ed.initial_response(lap, ko, dt, budget_bytes=30 * 8 * 12 * 12, span=span)
    assert not small.is_exact and len(small.table) <= 30 and 0 < small.rate < 1
    steps = np.arange(len(exact.table))
    w, bound = exact.series(steps), small.series(steps)
    assert np.all(bound >= w - 1e-15)
    np.testing.assert_array_equal(bound[: len(small.table) - 1], w[: len(small.table) - 1])
    tail = steps[(steps >= small.start) & (steps < small.start + span)]
    excess = bound[tail] / w[tail] - 1.0
    assert excess.max() <= ed.TAIL_TIGHTNESS * 1.01
    assert small.nbytes < exact.nbytes / 30


def test_a_table_cut_at_the_horizon_still_covers_every_step_to_it():
    """A reduced roster's term stops at the run's end: rows past the budget are one row
    (their largest) that covers every step up to the horizon, never zero before it."""
    lap = ring_chords_lap(12)
    exact = ed.initial_response(lap, 5.0, 0.01, horizon=800)
    cut = ed.initial_response(lap, 5.0, 0.01, horizon=800, budget_bytes=30 * 8 * 12 * 12,
                              span=10**9)
    steps = np.arange(800)
    assert not cut.is_exact and cut.end == 800
    assert np.all(cut.series(steps) >= exact.series(steps) - 1e-15)


def test_an_uncertified_tail_is_refused_with_the_limit():
    """dt k_o (d_max + 1) > 1: F_k has negative entries, no tail; over budget -> the size
    and the dt that would work."""
    lap = ring_chords_lap(12)
    with pytest.raises(swarmftc.DesignError, match=r"dt <= 0\.0666"):
        ed.initial_response(lap, 5.0, 0.1, budget_bytes=10 * 8 * 12 * 12)


@pytest.mark.parametrize("m", [12, 40])
def test_variance_with_a_closed_form_rest_bounds_the_lyapunov_solution(m):
    """Every column takes the geometric rest (tail_after = 0): at least the series summed
    on to 1e-15, within 1e-6 of the dense discrete Lyapunov solution, with model error too."""
    lap = ring_chords_lap(m)
    ko, dt, std, q = 5.0, 0.01, 0.03, 2e-4
    for process in (0.0, q):
        _, ok, steps, tails = ed._variance_sum(*ed._csr(lap), dt * ko, std, process, 1e-12,
                                               ed.VARIANCE_TIGHTNESS, True, 0.0, 10**7)
        assert ok and tails == m
        var = ed.residual_variance(lap, ko, dt, std, process=process, tail_after=0)
        summed = ed.residual_variance(lap, ko, dt, std, process=process, rtol=1e-15,
                                      tail_after=10**9)
        assert np.all(var >= summed * (1 - 1e-13))
        for k in range(0, m, max(1, m // 6)):
            a = ed.a_matrix(lap, k)
            f = np.eye(m) - dt * ko * a
            b = np.zeros(m)
            b[k] = dt * ko * std
            p = sl.solve_discrete_lyapunov(f, np.outer(b, b) + process**2 * np.ones((m, m)))
            s = np.diag(a @ p @ a.T).copy()
            s[k] += std**2
            np.testing.assert_allclose(var[:, k], s, rtol=1e-6)


def test_the_slowest_mode_of_a_large_team_is_a_certified_lower_bound(monkeypatch):
    """Above DENSE_EIGEN_LIMIT the Perron bound: at most the dense value, within 1 %."""
    lap = ring_chords_lap(40)
    dense = ed.spectral_abscissa(lap)
    monkeypatch.setattr(ed, "DENSE_EIGEN_LIMIT", 10)
    bound = ed.spectral_abscissa(lap)
    assert bound <= dense and bound >= dense * (1 - ed.PERRON_TIGHTNESS)


def _table_delay(thr, g, size, start):
    """The delay bound as a table computation: the first q with |G[q]| size > 2 mu."""
    q = np.arange(len(g))
    ok = np.abs(g) * size > 2.0 * thr.series(start + q)
    return np.where(ok.any(axis=0), ok.argmax(axis=0), np.inf)


@pytest.mark.parametrize("start", [0, 6000])
def test_the_streamed_delay_bound_equals_the_table(paper_scenario, start):
    d = TeamDesign(paper_scenario)
    thr, initial = d.threshold_set(), d.analysis()["initial"]
    g = ed.fault_response(initial, d.dt)
    size = math.hypot(0.5, 0.5)
    streamed = d.delay_bound_steps(size, start)
    np.testing.assert_array_equal(streamed, _table_delay(thr, g, size, start))
    small = d.delay_bound_steps(0.02, start)     # partly never: 2 mu above 0.02 / k_o
    np.testing.assert_array_equal(small, _table_delay(thr, g, 0.02, start))
    col = d.delay_bound_steps(size, start, robots=np.array([1]))
    np.testing.assert_array_equal(col[:, 0], streamed[:, 1])


@pytest.mark.parametrize("m, chords, over", [(20, (1, 2), 5e-4), (30, (1, 3), 1.5e-3)])
def test_a_delay_finished_in_closed_form_bounds_the_streamed_one(m, chords, over):
    """Pairs still open after FINISH_AFTER steps, in the thresholds' geometric tail, are
    solved in closed form (``errordynamics._finish``, from ``v[q + t] <= r^t v[q]``): never
    before the step the recursion streamed to its end finds, and at most a step later
    here; ``_finish`` itself, given the streamed state at step 3000, takes every open pair
    and agrees the same way."""
    lap = ring_chords_lap(m, chords)
    ko, dt = 5.0, 0.01
    rng = np.random.default_rng(m)
    steady = rng.uniform(0.0199, 0.02, (m, m))
    size = 2.0 * ko * 0.02 * (1.0 + over)   # size / k_o just above 2 steady: slow crossings
    decay = ed.initial_response(lap, ko, dt, budget_bytes=30 * 8 * m * m).scaled(0.05)
    assert not decay.is_exact and decay.start < 3000
    cols, never = np.arange(m), np.zeros((m, m), dtype=bool)
    csr, term = ed.LapCSR(*ed._csr(lap)), decay.term()

    def crossing(finish):
        return ed._fault_crossing(csr, cols, dt * ko, ko, size, steady, term, 0, 10**6,
                                  never, finish)

    streamed, finished = crossing(False), crossing(True)
    assert np.isfinite(streamed).all() and (streamed > 3000).sum() >= m
    assert np.all(finished >= streamed) and np.all(finished <= streamed + 1)
    v, w = np.ones((m, m)), np.empty((m, m))   # the kernel's own recursion to step 3000
    for _ in range(3000):
        prev = v.copy()
        ed._a_times_cols(csr.deg, csr.ptr, csr.idx, cols, v, w)
        v -= dt * ko * w
    out = np.where(streamed < 3000, streamed, np.inf)
    assert ed._finish(cols, ko, size, steady, term, 0, 3000, 10**6, never, v, prev, out)
    assert np.all(out >= streamed) and np.all(out <= streamed + 1)


def test_paper_thresholds_in_closed_form_equal_the_table(paper_scenario):
    d = TeamDesign(paper_scenario)
    lap = d.analysis()["lap"]
    table = th.paper(lap, d.ko, d.dt, 0.0015, 3.0)
    closed = th.paper(lap, d.ko, d.dt, 0.0015, 3.0, budget_bytes=0)
    assert table.decay.is_exact and not closed.decay.is_exact
    steps = np.arange(table.decay.end + 3)
    np.testing.assert_allclose(closed.series(steps), table.series(steps), rtol=1e-12,
                               atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(m=st.integers(1, 9), p=st.floats(0.05, 0.6), seed=st.integers(0, 10_000))
def test_connectivity_checks_equal_networkx(m, p, seed):
    rng = np.random.default_rng(seed)
    pairs = [(j, i) for j in range(m) for i in range(m) if j != i and rng.random() < p]
    src = np.array([j for j, _ in pairs], dtype=np.int64)
    dst = np.array([i for _, i in pairs], dtype=np.int64)
    g = nx.DiGraph(pairs)
    g.add_nodes_from(range(m))
    assert strongly_connected(m, src, dst) == nx.is_strongly_connected(g)
    brute = [r for r in range(m)
             if m > 1 and not nx.is_strongly_connected(g.subgraph(set(range(m)) - {r}))]
    assert splitting_positions(m, src, dst) == brute
    first = splitting_positions(m, src, dst, first=True)
    assert first == brute[:1]


@pytest.mark.parametrize("m", [3, 7, 45, 300, 1000])
def test_random_survivable_graphs_add_only_the_edges_exclusions_need(m):
    """mean_in_degree = 3 stays about 3 at any size: survivability adds an edge only where
    an exclusion splits the team; every single exclusion then keeps it strongly connected."""
    for seed in range(2):
        spec = SimpleNamespace(seed=seed, mean_in_degree=3.0, survivable=True)
        ids = list(range(10, 10 + m))
        edges = graphs._random(spec, ids)
        assert edges == graphs._random(spec, ids)                     # seeded
        src = np.array([j - 10 for j, _ in edges])
        dst = np.array([i - 10 for _, i in edges])
        assert strongly_connected(m, src, dst) and splitting_positions(m, src, dst) == []
        assert len(edges) >= min(3 * m, m * (m - 1))
        if m >= 45:
            assert len(edges) <= 3.4 * m


def test_a_tail_design_runs_the_same_in_every_backend(paper_scenario, monkeypatch):
    """With a table budget so small that every roster takes a tail, the team loop, the
    SIMD lanes and one RobotNode per robot still agree exactly."""
    from swarmftc.sim.batch import Trial, simulate_batch
    from swarmftc.sim.engine import simulate_team
    from swarmftc.sim.nodes import simulate_nodes

    monkeypatch.setattr(ed, "TABLE_BUDGET_BYTES", 40 * 8 * 25)
    sc = swarmftc.scenario_from_dict(base_dict(sim={"duration": 30.0, "dt": 0.01, "seed": 3}))
    d = TeamDesign(sc)
    assert not d.plan().decay.is_exact and len(d.plan().decay.table) <= 40
    team = simulate_team(d)
    nodes = simulate_nodes(TeamDesign(sc))
    assert team.isolations and team.isolations == nodes.isolations
    assert team.resizes == nodes.resizes
    np.testing.assert_allclose(nodes.mu, team.mu, rtol=1e-12)
    np.testing.assert_allclose(nodes.r_norm, team.r_norm, rtol=1e-9, atol=1e-12)
    trials = [Trial(seed=3), Trial(seed=3, faults=())]
    lanes = simulate_batch(sc, trials, residuals=True, lanes=True)
    loops = simulate_batch(sc, trials, residuals=True, lanes=False)
    assert lanes[0].isolations == loops[0].isolations == team.isolations
    for a, b in zip(lanes, loops):
        np.testing.assert_allclose(a.mu, b.mu, rtol=1e-12)
        np.testing.assert_allclose(a.r_norm, b.r_norm, atol=1e-9, rtol=0)
    np.testing.assert_allclose(loops[0].mu, team.mu, rtol=1e-12)


def test_recording_the_faulty_columns_keeps_the_run_and_its_outputs(tmp_path):
    """sim.record_residuals = "faulty": the recorded columns equal the full recording's,
    nothing else about the run changes, and every output is written."""
    from swarmftc.outputs import write_outputs

    full = swarmftc.simulate(swarmftc.scenario_from_dict(base_dict(sim={"duration": 25.0})))
    sc = swarmftc.scenario_from_dict(base_dict(sim={"duration": 25.0,
                                                    "record_residuals": "faulty",
                                                    "record_estimates": "auto"}))
    some = swarmftc.simulate(sc)
    assert list(some.residual_robots) == [1] and some.r_norm.shape[2] == 1
    np.testing.assert_array_equal(some.r_norm[:, :, 0], full.r_norm[:, :, 1])
    np.testing.assert_array_equal(some.mu[:, :, 0], full.mu[:, :, 1])
    assert some.isolations == full.isolations and some.summary() == full.summary()
    ds = some.to_dataset()
    assert ds["residual_norm"].dims == ("time", "observer", "residual_robot")
    assert list(ds["residual_robot"].values) == [2]
    write_outputs(some, tmp_path, figures=True)
    assert (tmp_path / "fig1_residuals.png").exists() and (tmp_path / "timeseries.nc").exists()
