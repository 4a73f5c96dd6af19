"""Lossy links: the loss draws, the simulators held equal under loss, the lossy
initial-error envelope, and no false alarms at the loss rates README states."""

from __future__ import annotations

import numpy as np
import pytest

import swarmftc
from swarmftc import Trial, simulate_batch
from swarmftc.core import errordynamics as ed
from swarmftc.core import thresholds as th
from swarmftc.core.links import delivered
from swarmftc.design import TeamDesign


def test_loss_draws_are_deterministic_independent_and_at_the_stated_rate():
    n = 40_000
    for loss in (0.0, 0.05, 0.3):
        got = np.array([delivered(11, 1, 2, s, loss) for s in range(n)])
        lost = n - got.sum()
        assert abs(lost - n * loss) <= 5 * np.sqrt(n * loss * (1 - loss)) + 1e-9
        again = np.array([delivered(11, 1, 2, s, loss) for s in range(n)])
        assert np.array_equal(got, again)
    a = np.array([delivered(11, 1, 2, s, 0.5) for s in range(2000)])
    b = np.array([delivered(11, 2, 1, s, 0.5) for s in range(2000)])  # the other direction
    c = np.array([delivered(12, 1, 2, s, 0.5) for s in range(2000)])  # another seed
    for other in (b, c):
        agree = np.mean(a == other)
        assert 0.45 < agree < 0.55  # independent streams agree half the time


def _lossy(paper_scenario, **links):
    return paper_scenario.replace(links=links, sim={"duration": 70.0},
                                  faults=[{"robot": 2, "start": 62.0, "kind": "constant",
                                           "value": [0.5, 0.5]}])


def test_vectorised_equals_nodes_under_loss(paper_scenario):
    sc = _lossy(paper_scenario, loss=0.2, lossy=[{"link": [1, 2], "loss": 0.6}])
    a = swarmftc.simulate(sc)
    b = swarmftc.simulate(sc, backend="nodes")
    for name in ["x", "u", "r_norm", "mu", "xh"]:
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-9, rtol=0,
                                   equal_nan=True, err_msg=name)
    assert a.isolations == b.isolations and a.resizes == b.resizes
    # the losses did change the run
    clean = swarmftc.simulate(sc.replace(links={"loss": 0.0, "lossy": []}))
    assert not np.allclose(a.r_norm, clean.r_norm, equal_nan=True)


def test_batch_trials_under_loss_equal_the_trials_alone(paper_scenario):
    sc = _lossy(paper_scenario, loss=0.1)
    trials = [Trial(seed=21), Trial(seed=22)]
    batch = simulate_batch(sc, trials, record_every=1)
    for t, res in zip(trials, batch):
        alone = swarmftc.simulate(sc.replace(sim={"seed": t.seed}))
        np.testing.assert_allclose(res.r_norm, alone.r_norm, atol=1e-9, rtol=0,
                                   equal_nan=True)
        assert res.isolations == alone.isolations


def test_lossy_table_without_loss_is_the_exact_table(paper_scenario):
    d = TeamDesign(paper_scenario)
    a = d.analysis()
    deg, ptr, idx = ed._csr(a["lap"])
    w = ed._lossy_initial(deg, ptr, idx, np.zeros(len(idx)), d.dt * d.ko,
                          len(a["initial"].table), 1)
    np.testing.assert_allclose(w, a["initial"].table, atol=1e-12)


def test_lossy_envelope_covers_the_loss_free_response_and_lasts_longer(paper_scenario):
    d = TeamDesign(paper_scenario.replace(links={"loss": 0.1}))
    a = d.analysis()
    env, nominal = a["envelope"].table, a["initial"].table
    assert len(env) >= len(nominal) / 0.9**2 - 1
    assert np.all(env[: len(nominal)] >= np.abs(nominal) - 1e-15)
    plan = d.plan()
    clean = TeamDesign(paper_scenario).plan()
    assert plan.decay.end > clean.decay.end
    np.testing.assert_array_equal(plan.steady, a["lossy_steady"])  # steady: the mixture
    assert 0.99 < np.min(plan.steady / clean.steady) and np.max(plan.steady / clean.steady) < 1.2


@pytest.mark.parametrize("loss", [0.02, 0.05, 0.1])
def test_no_false_alarms_and_every_detection_at_the_stated_loss_rates(paper_scenario, loss):
    """README states: up to 10 % loss on every link, every teammate detects and no false
    alarm (the sweep scenarios/sweeps/link_loss.toml measures it over 200 trials per
    rate)."""
    sc = paper_scenario.replace(links={"loss": loss})
    res = simulate_batch(sc, [Trial(seed=900 + b) for b in range(24)], record_every=100,
                         residuals=False)
    for r in res:
        s = r.summary()
        assert s["false_alarms"] == []
        teammates = [d["observer"] for d in s["detections"] if d["observer"] != 2]
        assert sorted(teammates) == [1, 3, 4, 5]
        assert all(60.0 < d["time"] < 61.0 for d in s["detections"] if d["observer"] != 2)
        assert s["final"]["team"] == [1, 3, 4, 5]


def test_lossy_moments_and_thresholds_without_loss_are_the_loss_free_ones(paper_scenario):
    d = TeamDesign(paper_scenario)
    lap, std, rate = d.analysis()["lap"], 0.03, paper_scenario.fdi.false_alarm_rate
    var, moments = ed.lossy_moments(lap, np.zeros_like(lap), d.ko, d.dt, std)
    np.testing.assert_allclose(var, ed.residual_variance(lap, d.ko, d.dt, std), rtol=1e-9)
    steady = th.lossy_steady(lap, np.zeros_like(lap), moments, std, rate, d.dt, 2)
    np.testing.assert_allclose(steady, d.plan().steady, rtol=1e-9)


def test_lossy_moments_match_monte_carlo(paper_scenario):
    """The exact second moments under i.i.d. loss (20 % on every link, 50 % on one) against
    the error recursion simulated with random link draws, for every k at once."""
    d = TeamDesign(paper_scenario)
    lap, std, c, m = d.analysis()["lap"], 0.03, d.ko * d.dt, d.m
    links = [(i, j) for i in range(m) for j in range(m) if lap[i, j] < 0]
    loss = np.zeros((m, m))
    for i, j in links:
        loss[i, j] = 0.2
    loss[links[3]] = 0.5
    var, moments = ed.lossy_moments(lap, loss, d.ko, d.dt, std)
    rng = np.random.default_rng(7)
    n, burn, steps = 1000, 500, 2500
    z = np.zeros((n, m, m))           # [sample, observer i, robot k]: y_k - yh[i, k]
    r_sq, z_sq = np.zeros((m, m)), np.zeros((m, m, m))
    eye = np.arange(m)
    for s in range(steps):
        heard = rng.random((n, len(links))) >= np.array([loss[e] for e in links])
        r = np.zeros((n, m, m))
        for q, (i, j) in enumerate(links):  # r = A_k(s) z + e_k eta
            r[:, i, :] += heard[:, q, None] * (z[:, i, :] - z[:, j, :])
        eta = rng.standard_normal((n, m)) * std
        r[:, eye, eye] += z[:, eye, eye] + eta
        if s >= burn:
            r_sq += np.mean(r * r, axis=0)
            z_sq += np.einsum("nik,njk->kij", z, z) / n
        z = z - c * r
    r_sq /= steps - burn
    z_sq /= steps - burn
    np.testing.assert_allclose(r_sq, var, rtol=0.03)
    for k in range(m):
        np.testing.assert_allclose(np.diag(z_sq[k]), np.diag(moments[k]), rtol=0.05)
