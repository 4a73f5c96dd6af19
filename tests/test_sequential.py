"""The sequential tests (core.sequential): the predictor against the Kolmogorov-Szego
variance and simulated innovations, the mixtures as likelihood ratios (mean one), and the
tests in the loops: detection, no false alarm, the same numbers on every backend."""

from __future__ import annotations

import math
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.special import i0e
from scipy.stats import chi

import swarmftc
from swarmftc.analysis import plot_residuals, plot_test_statistic
from swarmftc.core import information, sequential
from swarmftc.detectors import sparse_products
from swarmftc.errors import ScenarioError

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


def _lap(m: int, extra: list[tuple[int, int]]) -> np.ndarray:
    lap = np.zeros((m, m))
    edges = {(j, (j + 1) % m) for j in range(m)} | {(j, i) for j, i in extra if j != i}
    for j, i in edges:   # i hears j
        lap[i, j] -= 1.0
        lap[i, i] += 1.0
    return lap


def _szego(lap, ko, dt, std, k, i) -> float:
    """Kolmogorov-Szego: the innovation variance of r_i is sigma^2 exp(mean log |H|^2)."""
    h, _ = information.responses(lap, ko, dt, k, 10, np.array([i]))
    spec = np.abs(np.fft.fft(h[:, 0], 2 ** 20)) ** 2
    return std ** 2 * math.exp(np.mean(np.log(spec + 1e-300)))


@settings(max_examples=12, deadline=None)
@given(m=st.integers(3, 7), data=st.data())
def test_innovation_variance_is_kolmogorov_szego(m, data):
    extra = data.draw(st.lists(st.tuples(st.integers(0, m - 1), st.integers(0, m - 1)),
                               max_size=m))
    lap = _lap(m, extra)
    k, i = data.draw(st.integers(0, m - 1)), data.draw(st.integers(0, m - 1))
    ko, dt, std = 5.0, 0.01, 0.03
    w = sequential.whitening(lap, ko, dt, std, k, i, floor=1e-9)
    assert w.variance == pytest.approx(_szego(lap, ko, dt, std, k, i), rel=2e-3)


def test_simulated_innovations_are_white():
    """The residual simulated from its model (MATH.md's error recursion), through the
    predictor: variance S, no correlation at lags 1-5; the fault's signature a ramp."""
    lap = _lap(5, [(0, 2), (1, 3), (2, 4), (3, 0), (4, 1)])
    ko, dt, std = 5.0, 0.01, 0.03
    rng = np.random.default_rng(7)
    f = np.eye(5) - dt * ko * (lap + np.diag(np.eye(5)[1]))
    for i in (0, 1, 3):
        w = sequential.whitening(lap, ko, dt, std, 1, i)
        a = (np.eye(5) - f) / (dt * ko)
        z, zh = np.zeros(5), np.zeros(5)
        es = []
        for _ in range(40_000):
            eta = rng.normal(0.0, std)
            r = a[i] @ z + (eta if i == 1 else 0.0)
            e = r - a[i] @ zh
            zh = f @ zh + w.gain * e
            z = f @ z - dt * ko * np.eye(5)[1] * eta
            es.append(e)
        e = np.array(es[2000:]) / math.sqrt(w.variance)
        assert np.var(e) == pytest.approx(1.0, abs=0.03)
        for lag in range(1, 6):
            assert abs(np.mean(e[lag:] * e[:-lag])) < 0.03
        # the signature grows as the ramp dt/sigma per step (the fault, in eta's place)
        assert w.fit[1] == pytest.approx(dt / std, rel=1e-3)


def test_lifted_model_of_one_period_is_the_model():
    """Sums over one period are the residuals themselves: the model unchanged, bit for
    bit (so ``fdi.block = 1`` is the test on every residual)."""
    lap = _lap(5, [(0, 2), (1, 3)])
    a = sequential.a_matrix(lap, 1)
    f = np.eye(5) - 0.05 * a
    b = -0.05 * np.eye(5)[1]
    lift, cb, g, h = sequential.lifted_model(f, b, a[3], 0.0, 1)
    np.testing.assert_array_equal(lift, f)
    np.testing.assert_array_equal(cb, a[3])
    np.testing.assert_array_equal(g[:, 0], b)
    np.testing.assert_array_equal(h, [0.0])


@pytest.mark.parametrize("block", [3, 4])
def test_block_sums_innovations_are_white(block):
    """The residual simulated period by period from its model, summed over blocks of
    ``block`` periods, through the block predictor (``F^b``, the lifted noise with its
    cross term): variance S, no correlation at lags 1-5; and a constant fault, simulated
    the same way, leaves exactly the signature ``whitening`` computes in closed form."""
    lap = _lap(5, [(0, 2), (1, 3), (2, 4), (3, 0), (4, 1)])
    ko, dt, std = 5.0, 0.01, 0.03
    rng = np.random.default_rng(11 + block)
    f = np.eye(5) - dt * ko * (lap + np.diag(np.eye(5)[1]))
    a = (np.eye(5) - f) / (dt * ko)
    for i in (0, 1, 3):
        w = sequential.whitening(lap, ko, dt, std, 1, i, block=block)
        np.testing.assert_allclose(w.lift, np.linalg.matrix_power(f, block), rtol=1e-12)
        for fault in (False, True):
            z, zh = np.zeros(5), np.zeros(5)
            es = []
            for _ in range(40 if fault else 20_000):
                y = 0.0
                for _ in range(block):
                    eta = 0.0 if fault else rng.normal(0.0, std)
                    y += a[i] @ z + (eta if i == 1 else 0.0)
                    z = f @ z - dt * ko * np.eye(5)[1] * eta + (dt if fault else 0.0)
                e = y - w.output @ zh
                zh = w.lift @ zh + w.gain * e
                es.append(e)
            e = np.array(es) / math.sqrt(w.variance)
            if fault:
                np.testing.assert_allclose(e, w.signature[:40], rtol=1e-9, atol=1e-12)
                continue
            e = e[1000:]
            assert np.var(e) == pytest.approx(1.0, abs=0.04)
            for lag in range(1, 6):
                assert abs(np.mean(e[lag:] * e[:-lag])) < 0.03


def test_riccati_where_the_doubling_stalls():
    """Sums of two residuals of an observer that does not hear the faulty robot (no noise
    of their own in the sum's last period): the doubling stalls next to the unit circle
    and the QZ method solves the equation; where both converge they agree."""
    design = swarmftc.TeamDesign(_paper("glr"))
    lap, std = design.analysis()["lap"], design.scenario.noise.std
    a = sequential.a_matrix(lap, 1)
    f = np.eye(5) - design.dt * design.ko * a
    b = -design.dt * design.ko * np.eye(5)[1]
    for block, stalls in ((2, True), (4, False)):
        lift, cb, g, h = sequential.lifted_model(f, b, a[0], 0.0, block)
        q, cross = std ** 2 * g @ g.T, std ** 2 * g @ h
        r = std ** 2 * h @ h + block * (sequential.FLOOR_REL * std) ** 2
        p = sequential.riccati(lift, cb, q, r, cross)
        k = lift @ p @ cb + cross
        res = lift @ p @ lift.T - np.outer(k, k) / (cb @ p @ cb + r) + q - p
        assert np.abs(res).max() <= 1e-8 * np.abs(p).max()
        qz = sequential.riccati_qz(lift, cb, q, r, cross)
        if stalls:
            np.testing.assert_array_equal(p, qz)
        else:
            assert cb @ qz @ cb + r == pytest.approx(cb @ p @ cb + r, rel=1e-8)


def test_riccati_where_the_doubling_converges_to_no_solution():
    """30 robots on a ring with chords, observer 10 about robot 7 (far from it, so the
    sums carry only the rounding floor of their own, 1.16e-9 m): the doubling settles on
    a matrix that leaves the equation a residual of order 1 (an innovation variance under
    0); the solution returned solves it, and agrees with the plain recursion."""
    m = 30
    lap = _lap(m, [(j, (j + 2) % m) for j in range(m)])
    ko, dt, std, floor, block = 5.0, 0.01, 0.0015, 1.1637797403188986e-09, 2
    a = sequential.a_matrix(lap, 6)
    f = np.eye(m) - dt * ko * a
    b = -dt * ko * np.eye(m)[6]
    lift, cb, g, h = sequential.lifted_model(f, b, a[9], 0.0, block)
    q, cross = std ** 2 * g @ g.T, std ** 2 * g @ h
    r = std ** 2 * h @ h + block * floor ** 2
    p = sequential.riccati(lift, cb, q, r, cross)
    assert sequential.riccati_residual(lift, cb, q, r, cross, p) <= 1e-8
    it = q.copy()
    for _ in range(2000):
        k = lift @ it @ cb + cross
        it = lift @ it @ lift.T - np.outer(k, k) / (cb @ it @ cb + r) + q
    assert cb @ p @ cb + r > 0
    assert cb @ p @ cb + r == pytest.approx(cb @ it @ cb + r, rel=1e-6)


def test_log_sphere_mean():
    for x in (0.0, 0.3, 2.0, 3.74, 3.76, 10.0, 80.0):
        assert sequential.log_sphere_mean(x, 1) == pytest.approx(math.log(math.cosh(x)),
                                                                 rel=1e-12, abs=1e-12)
        assert sequential.log_sphere_mean(x, 2) == pytest.approx(
            math.log(i0e(x)) + x, rel=1e-6, abs=1e-7)
        three = x * x / 6 if x < 1e-4 else math.log(math.sinh(x) / x)
        assert sequential.log_sphere_mean(x, 3) == pytest.approx(three, rel=1e-10, abs=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_mixtures_are_likelihood_ratios(n):
    """Before a fault ``D ~ N(0, C I_n)``: each mixture's ``Lambda`` has mean one (what
    makes the false-alarm guarantee), integrated over |D| (a chi law of n degrees)."""
    nu = 0.3
    for curv in (0.5, 30.0, 400.0):
        law = chi(n, scale=math.sqrt(curv))

        def mean(log_ratio, law=law):
            return quad(lambda x: math.exp(log_ratio(x) + law.logpdf(x)), 0.0, math.inf,
                        epsrel=1e-9, limit=200)[0]

        assert mean(lambda x, c=curv: sequential.cusum_log_ratio(x * x, c, nu, n)) \
            == pytest.approx(1.0, rel=1e-5)
        alpha, beta = sequential.glr_coefficients(np.array(curv), n)   # one per scale
        for a, b in zip(alpha, beta):
            assert mean(lambda x, a=a, b=b: a * x * x - b) == pytest.approx(1.0, rel=1e-5)
        # log_ratio (check's expected delays) is the kernel's: cusum's, and glr's best scale
        dd = np.array([0.0, curv, 25.0 * curv])
        assert np.allclose(sequential.log_ratio(dd, np.full(3, curv), "cusum", n, nu),
                           [sequential.cusum_log_ratio(v, curv, nu, n) for v in dd])
        assert np.allclose(sequential.log_ratio(dd, np.full(3, curv), "glr", n),
                           [max(alpha * v - beta) for v in dd])


@settings(max_examples=30, deadline=None)
@given(p=st.floats(-3.0, 3.0), q=st.floats(0.0, 0.5), top=st.integers(1, 3000))
def test_signature_curvature_closed_form(p, q, top):
    """C(L) = sum_(j<L) (p + q j)^2 = p^2 L + p q L (L - 1) + q^2 (L - 1) L (2L - 1) / 6."""
    lags = np.unique(np.array([1, top, max(1, top // 3)]))
    got = sequential.signature_curvature(np.array([p, q]), lags)
    x = lags.astype(float)
    want = p * p * x + p * q * x * (x - 1) + q * q * (x - 1) * x * (2 * x - 1) / 6
    assert np.allclose(got, want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("window", [1, 7, 40, 2000, 6000])
def test_lag_grid(window):
    """Every lag up to FINE_LAGS, then ratio about LAG_RATIO, to the window; strides powers
    of two near L / STRIDE_DIVISOR; each lag a multiple of its stride and under RING
    strides (what the ring of prefix sums holds at that stride's level)."""
    lags, stride = sequential.lag_grid(window)
    assert lags[0] == 1 and np.all(np.diff(lags) > 0) and np.all(np.diff(stride) >= 0)
    assert window - stride[-1] < lags[-1] <= window
    assert list(lags[:sequential.FINE_LAGS]) == list(range(1, min(window, 8) + 1))
    assert np.all(np.diff(lags[8:]) / lags[8:-1] <= sequential.LAG_RATIO + 0.2)
    most = np.maximum(1, lags // sequential.STRIDE_DIVISOR)
    assert np.all((stride & (stride - 1)) == 0) and np.all(stride <= most)
    assert np.all(2 * stride > most)
    assert np.all(lags % stride == 0) and np.all(lags // stride < sequential.RING)
    assert sequential.ring_levels(stride) == int(np.log2(stride[-1])) + 1


@settings(max_examples=40, deadline=None)
@given(p=st.floats(-3.0, 3.0), q=st.floats(-0.5, 0.5), seed=st.integers(0, 2**32 - 1),
       window=st.integers(1, 30), dim=st.integers(1, 3))
def test_a_window_energy_bounds_every_shorter_lag(p, q, seed, window, dim):
    """Cauchy-Schwarz, what lets a group's lags go unexamined: for every lag ``L`` up to
    a window ``W``, ``|D(L)|^2 <= C(L) E_W`` with ``E_W`` the energy of the last ``W``
    innovations (any innovations), so ``|D|^2 gate <= E_W B`` (group_bounds)."""
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((window, dim)) * rng.exponential(1.0, (window, 1))
    lags = np.arange(1, window + 1)
    curv = sequential.signature_curvature(np.array([p, q]), lags)
    gate = rng.uniform(0.0, 2.0, window)
    bound = sequential.group_bounds(curv, gate, np.array([[0, window]]))[0]
    energy = float((w * w).sum())
    for lag in lags:
        shape = p + q * np.arange(lag)
        d = shape @ w[window - lag:]
        assert d @ d * gate[lag - 1] <= energy * bound * (1 + 1e-12) + 1e-300


@pytest.mark.parametrize("test", ["glr", "cusum"])
def test_energy_groups_of_the_paper_team(test):
    """glr's simple bound reaches its threshold at ``|D|^2 / C = 2 log A`` whatever the
    lag, so each group's bound is ``1 / (2 log A)`` and groups reach as far as the
    window's mean energy (``n W``) stays under ``2 log A / ENERGY_HEADROOM`` (lag 14 in
    the plane); cusum's far smaller bounds at short lags gate more of the grid. Groups:
    runs of one stride from the first lag, at most ENERGY_GROUP lags each."""
    det = swarmftc.TeamDesign(_paper(test)).detectors
    groups, rows = det.groups, det.rows(frozenset())
    assert groups[0, 0] == 0 and (groups[1:, 0] == groups[:-1, 1]).all()
    sizes = groups[:, 1] - groups[:, 0]
    assert (sizes >= 1).all() and (sizes <= sequential.ENERGY_GROUP).all()
    assert all(len(set(det.stride[a:b])) == 1 for a, b in groups)
    live = rows["inv_std"] > 0
    cut = rows["limit"][0]
    if test == "glr":
        assert det.lags[groups[-1, 1] - 1] == 14
        want = (1 + sequential.ENERGY_MARGIN) / (2 * cut)
        np.testing.assert_allclose(rows["energy"][live], want, rtol=1e-12)
    else:
        assert det.lags[groups[-1, 1] - 1] >= 28
        assert (rows["energy"][live] < 1 / (2 * cut)).all()


@pytest.mark.parametrize("test", ["glr", "cusum"])
def test_energy_gate_changes_no_decision(test, monkeypatch):
    """The same run with and without the groups' energy bounds: the same isolations, the
    same statistic wherever it reaches its threshold, and elsewhere one at least as large
    (a skipped group counts with its bound). The gate skips something: the statistics
    differ under the threshold."""
    sc = _paper(test, value=[0.05, 0.05]).replace(sim={"duration": 64.0, "record_every": 1})
    gated = swarmftc.simulate(sc)
    monkeypatch.setattr(sequential, "ENERGY_HEADROOM", math.inf)
    assert len(swarmftc.TeamDesign(sc).detectors.groups) == 0
    plain = swarmftc.simulate(sc)
    assert gated.isolations == plain.isolations and len(plain.isolations) >= 5
    a, b, limit = gated.statistic, plain.statistic, plain.statistic_limit
    live = np.isfinite(b)
    over = live & (b >= limit)
    assert over.any()
    np.testing.assert_array_equal(a[over], b[over])
    assert (a[live] >= b[live]).all() and (a[live] > b[live]).any()
    np.testing.assert_array_equal(a[live] >= limit[live], over[live])


def _paper(test: str, **fault):
    sc = swarmftc.load_scenario(PAPER)
    faults = [{"robot": 2, "start": 60.0, "kind": "constant", **fault}] if fault else []
    return sc.replace(fdi={"test": test, "design_fault": 0.014}, faults=faults,
                      sim={"record_every": 100, "record_estimates": False})


@pytest.mark.parametrize("test,block", [("glr", 1), ("cusum", 1), ("cusum", 4)])
def test_small_fault_isolated_by_every_robot(test, block):
    """0.01 m/s per axis: the threshold test misses it; the sequential tests isolate it
    at every robot within a few seconds (the information bound is 2.1 s: check), on
    every residual and on sums of four."""
    sc = _paper(test, value=[0.01, 0.01])
    s = swarmftc.simulate(sc.replace(fdi={"block": block})).summary()
    delays = {d["observer"]: d["time"] - 60.0 for d in s["detections"] if d["robot"] == 2}
    assert set(delays) == {1, 2, 3, 4, 5}
    assert all(1.5 < t < 5.0 for t in delays.values()), delays
    assert s["false_alarms"] == [] and [e["robot"] for e in s["exclusions"]] == [2]
    miss = swarmftc.simulate(_paper("threshold", value=[0.01, 0.01])).summary()
    assert miss["detections"] == []


@pytest.mark.parametrize("block", [1, 4])
def test_paper_fault_and_resize(block):
    """The paper's fault: isolated within 0.3 s by every robot, excluded, and no false
    alarm on the four robots left (the tests restart on the new roster). On sums of
    ``b`` periods a test has ``b`` times fewer samples to a false alarm: ``log A`` is
    ``log b`` less."""
    sc = _paper("glr", value=[0.5, 0.5]).replace(fdi={"block": block})
    s = swarmftc.simulate(sc).summary()
    delays = [d["time"] - 60.0 for d in s["detections"] if d["robot"] == 2]
    assert len(delays) == 5 and max(delays) < 0.3
    assert s["false_alarms"] == [] and s["final"]["team"] == [1, 3, 4, 5]
    note = next(n for n in s["notes"] if n.startswith("Sequential test glr"))
    log_a = 23.103 - math.log(block)   # armed once the block predictors have settled
    assert f"log A = {log_a:.3g}" in note and {1: "t = 23.4 s", 4: "t = 23.6 s"}[block] in note
    assert ("samples of 4 periods" in note) == (block == 4)


@pytest.mark.parametrize("test,block", [("glr", 1), ("cusum", 1), ("glr", 4)])
def test_no_false_alarm_in_an_hour(test, block):
    """Five fault-free robot-hours (the design allows 0.005 false alarms in them)."""
    sc = _paper(test).replace(sim={"duration": 3600.0}, fdi={"block": block})
    assert swarmftc.simulate(sc).summary()["false_alarms"] == []


def test_block_statistics_change_only_at_a_blocks_end():
    """On sums of 3 periods a statistic changes at a block's last step only; in between it
    stays, but for a test restarted by an isolation, whose statistic is -inf from the next
    period on (and NaN where the thresholds decide or off the roster)."""
    sc = _paper("glr", value=[0.05, 0.05]).replace(
        sim={"duration": 66.0, "record_every": 1}, fdi={"block": 3})
    r = swarmftc.simulate(sc)
    st, steps = r.statistic, r.steps
    restarted = {(s + 1, i, k) for s, i, k in r.isolations}
    ends = (steps + 1) % 3 == 0
    moved = ~((st[1:] == st[:-1]) | (np.isnan(st[1:]) & np.isnan(st[:-1])))
    assert moved[ends[1:]].any()   # (they do change at the ends)
    for row, i, k in zip(*np.nonzero(moved & ~ends[1:, None, None])):
        new = st[row + 1, i, k]
        assert np.isnan(new) or (new == -np.inf and (steps[row + 1], i, k) in restarted), (
            steps[row + 1], i, k, st[row, i, k], new)
    assert any(st[s, i, k] == -np.inf for s, i, k in restarted if s < len(steps))


@pytest.mark.parametrize("block", [1, 2, 3])
def test_predictors_dense_or_through_the_graph(block, monkeypatch):
    """``F_k^b zh`` as one dense product or ``b`` products through the graph
    (``detectors.sparse_products`` picks the cheaper; both forced here): the same
    isolations and resizes, the statistics equal to rounding."""
    from swarmftc import detectors

    sc = _paper("glr", value=[0.05, 0.05]).replace(
        sim={"duration": 66.0, "record_every": 10}, fdi={"block": block})
    runs = []
    for cost in (0.0, math.inf):   # dense, sparse
        monkeypatch.setattr(detectors, "DENSE_COST", cost)
        assert swarmftc.TeamDesign(sc).detectors.stacked([frozenset()]).sparse == (cost > 0)
        runs.append(swarmftc.simulate(sc))
    dense, sparse = runs
    assert dense.isolations == sparse.isolations and len(dense.isolations) >= 5
    assert dense.resizes == sparse.resizes
    live = np.isfinite(dense.statistic)
    assert live.mean() > 0.3
    np.testing.assert_array_equal(live, np.isfinite(sparse.statistic))
    np.testing.assert_allclose(sparse.statistic[live], dense.statistic[live], rtol=1e-8,
                               atol=1e-9)


def test_sparse_products_where_they_are_cheaper():
    """Dense ``F_k^b`` takes ``m^2`` operations per residual (about half the time each),
    ``b`` graph products ``b (d + 3) m`` (``d`` the mean in-degree): the paper's team
    (m 5, d 2) dense; 30 robots at d 2 sparse up to b = 2."""
    assert not sparse_products(5, 10, 1)
    assert sparse_products(30, 60, 1) and sparse_products(30, 60, 2)
    assert not sparse_products(30, 60, 3)


@pytest.mark.parametrize("block", [1, 3])
def test_nodes_backend_runs_the_same_tests(block):
    """The robot processes' code (one per robot) takes the same decisions on the same
    statistics, on every residual and on block sums."""
    sc = _paper("glr", value=[0.05, 0.05]).replace(sim={"duration": 70.0},
                                                   fdi={"block": block})
    ra, rb = swarmftc.simulate(sc), swarmftc.simulate(sc, backend="nodes")
    a, b = ra.summary(), rb.summary()
    assert a["detections"] == b["detections"] and a["resizes"] == b["resizes"]
    for name in ["statistic", "statistic_limit"]:
        np.testing.assert_allclose(getattr(ra, name), getattr(rb, name), rtol=1e-12, atol=0,
                                   equal_nan=True, err_msg=name)


@pytest.mark.parametrize("test", ["glr", "cusum"])
def test_recorded_statistic_crosses_its_threshold_at_each_isolation(test):
    """The recording shows what decides: NaN until the tests decide (23.4 s), then each
    observer's statistic against ``log A`` of its roster (log_threshold's closed form);
    under it before the fault, over it at each isolation and not the period before (a
    test that isolates restarts, but its period's value is kept)."""
    sc = _paper(test, value=[0.05, 0.05]).replace(sim={"duration": 66.0, "record_every": 1})
    res = swarmftc.simulate(sc)
    stat, limit, t = res.statistic, res.statistic_limit, res.time
    assert stat.shape == limit.shape == res.r_norm.shape
    armed = np.isfinite(limit).all(axis=(1, 2))   # every test at once, from the note's
    assert 23.35 < t[armed][0] < 23.45 and armed[np.flatnonzero(armed)[0]:].all()   # step
    assert np.isnan(stat[~armed]).all() and np.isnan(limit[~armed]).all()
    full = sequential.log_threshold(1e-3, 0.01, 5, test)
    assert full == pytest.approx(23.1 if test == "glr" else 23.1 - math.log(6), abs=0.05)
    before = armed & (t < 60.0)
    np.testing.assert_array_equal(limit[before], full)
    assert (stat[before] < full).all() and (stat[before] > -np.inf).any()
    firsts = {}
    for s, i, l in res.isolations:
        firsts.setdefault((i, l), s)
    assert {l for _, l in firsts} == {1} and len(firsts) == 5   # robot 2 by all five
    for (i, l), s in firsts.items():
        assert stat[s, i, l] > limit[s, i, l] and stat[s - 1, i, l] <= limit[s - 1, i, l]
        assert 60.0 < t[s] < 63.0
    ds = res.to_dataset()
    assert ds["test_statistic"].attrs["test"] == test
    np.testing.assert_array_equal(ds["test_threshold"].values, limit)
    fig = plot_test_statistic(res)   # Fig. 4: observer 1's panel draws its statistic
    drawn, bound = (line.get_ydata() for line in fig.axes[0].get_lines()[:2])
    np.testing.assert_array_equal(drawn, np.where(np.isfinite(stat[:, 0, 1]), stat[:, 0, 1],
                                                  np.nan))
    np.testing.assert_array_equal(bound, limit[:, 0, 1])
    assert "the " + test + " test decides" in plot_residuals(res).axes[0].get_title()
    plain = swarmftc.simulate(_paper("threshold").replace(sim={"duration": 1.0}))
    assert plain.statistic is None and "test_statistic" not in plain.to_dataset()
    assert plot_test_statistic(plain) is None


@pytest.mark.parametrize("update, key", [
    ({"links": {"loss": 0.1}}, "fdi.test"),
    ({"robot": {"model": "unicycle"}}, "fdi.test"),
    ({"fdi": {"test": "glr", "thresholds": "paper"}}, "fdi.test"),
    ({"fdi": {"test": "cusum", "design_fault": None}, "faults": []}, "fdi.design_fault"),
])
def test_refusals_name_the_key(update, key):
    sc = swarmftc.load_scenario(PAPER)
    base = {"fdi": {"test": "glr"}}
    merged = {**base, **update}
    if "fdi" in update:
        merged["fdi"] = {**base["fdi"], **update["fdi"]}
    with pytest.raises(ScenarioError) as err:
        swarmftc.simulate(sc.replace(**merged))
    assert err.value.key == key


def test_large_team_refused():
    g = nx.DiGraph([(j, (j + 1) % 40) for j in range(40)] + [(j, (j + 2) % 40)
                                                             for j in range(40)])
    with pytest.raises(ScenarioError, match="at most 30"):
        swarmftc.load_scenario(PAPER).replace(
            team={"ids": list(range(1, 41))},
            graph={"edges": [[a + 1, b + 1] for a, b in g.edges]}, faults=[],
            fdi={"test": "glr"})


def test_sweep_reports_the_bound_and_draws_it(tmp_path):
    """A sweep of tests and fault sizes: each point carries the information bound for its
    fault (MATH.md's ramp, plus the graph's delay) and the figure draws it."""
    from swarmftc.sweep.figures import information_figure
    from swarmftc.sweep.runner import run_sweep
    from swarmftc.sweep.spec import sweep_from_dict

    text = PAPER.read_text().replace("duration = 120.0", "duration = 30.0").replace(
        "start = 60.0", "start = 26.0")
    (tmp_path / "short.toml").write_text(text)
    spec = sweep_from_dict({"base": "short.toml", "trials": 2, "seed": 5, "axes": [
        {"key": "fdi.test", "values": ["threshold", "glr"]},
        {"key": "faults[0].value", "values": [[0.05, 0.05], [0.5, 0.5]]}]},
        str(tmp_path / "s.toml"))
    run_sweep(spec, tmp_path / "out")
    import json

    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    sigma, dt = 0.03, 0.01
    for p in summary["points"]:
        b = p["information_bound"]
        log_g = b["log_gamma"]
        ramp = information.ramp_delay(sigma, dt, b["norm"], log_g)
        assert ramp <= b["first"] <= b["last"] <= ramp + 3.5 * dt
        assert (b["test_expected"] is None) == (p["overrides"]["fdi.test"] == "threshold")
    assert (tmp_path / "out" / "information_bound.png").exists()
    fig = information_figure(summary, [])
    assert any(line.get_label().startswith("information bound") for line in fig.axes[0].lines)


@pytest.mark.parametrize("end, excluded", [(60.5, []), (None, [2])])
def test_grace_clears_a_fault_that_stopped(end, excluded):
    """The grace strategy with glr: the test starts again at the isolation, so after the
    grace time it weighs only what came since; a fault that stopped is cleared, one that
    goes on is excluded (the grace decision weighs the short lags, tested every period: is
    the fault still there?). A fault that stopped moved its robot: the teammates, whose
    tests restarted at the clearing, do not isolate it again; the robot itself (which never
    clears itself, nor drops itself) does (those isolations count as false alarms), no
    more once no window of its test (``fdi.window``, 20 s) reaches back to the fault's end
    (the transient left by then is 15 time constants old). Each isolation is one event: a
    test's statistic holds each lag's last value between its tests."""
    fault = {"value": [0.5, 0.5]} if end is None else {"value": [0.5, 0.5], "end": end}
    sc = _paper("glr", **fault).replace(recovery={"strategy": "grace", "grace": 5.0})
    s = swarmftc.simulate(sc).summary()
    assert [e["robot"] for e in s["exclusions"]] == excluded
    assert {f["robot"] for f in s["false_alarms"]} <= {2}
    if end is None:
        assert s["false_alarms"] == []
    else:
        cleared = [r["time"] for r in s["recoveries"] if r["robot"] == 2]
        assert len(cleared) == 4   # by each teammate, once
        assert all(f["observer"] == 2 for f in s["false_alarms"])
        own = [f["time"] for f in s["false_alarms"]]
        assert 0 < len(own) < 10 and max(own) <= end + sc.fdi.window
