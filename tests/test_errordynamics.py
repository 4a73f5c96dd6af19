"""The error dynamics of MATH.md: covariance, transients, stability, fault signature."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sl

import swarmftc
from conftest import base_dict
from swarmftc.core import errordynamics as ed
from swarmftc.design import TeamDesign


def _paper_lap(paper_scenario):
    return TeamDesign(paper_scenario).analysis()["lap"]


def test_paper_graph_decay_rate(paper_scenario):
    """MATH.md: lambda = k_o min Re eig(A_k) is about 0.78 1/s on the paper's graph."""
    lam = 5.0 * ed.spectral_abscissa(_paper_lap(paper_scenario))
    assert lam == pytest.approx(0.7777, abs=5e-4)


def test_variance_equals_discrete_lyapunov(paper_scenario):
    lap = _paper_lap(paper_scenario)
    ko, dt, std = 5.0, 0.01, 0.03
    var = ed.residual_variance(lap, ko, dt, std)
    for k in range(5):
        a = ed.a_matrix(lap, k)
        f = np.eye(5) - dt * ko * a
        b = np.zeros(5)
        b[k] = dt * ko * std
        p = sl.solve_discrete_lyapunov(f, np.outer(b, b))
        s = a @ p @ a.T
        s[k, k] += std**2
        np.testing.assert_allclose(var[:, k], np.diag(s), rtol=1e-9)


def test_model_error_variance_equals_discrete_lyapunov(paper_scenario):
    """White model error q per step moves y_k: z_k += 1 q e, so P = F P F^T + b b^T +
    q^2 1 1^T, S = A P A^T + std^2 e_k e_k^T."""
    lap = _paper_lap(paper_scenario)
    ko, dt, std, q = 5.0, 0.01, 0.03, 4e-4
    var = ed.residual_variance(lap, ko, dt, std, process=q)
    for k in range(5):
        a = ed.a_matrix(lap, k)
        f = np.eye(5) - dt * ko * a
        b = np.zeros(5)
        b[k] = dt * ko * std
        p = sl.solve_discrete_lyapunov(f, np.outer(b, b) + q**2 * np.ones((5, 5)))
        s = a @ p @ a.T
        s[k, k] += std**2
        np.testing.assert_allclose(var[:, k], np.diag(s), rtol=1e-9)
    assert np.all(var > ed.residual_variance(lap, ko, dt, std))


def test_initial_and_fault_responses(paper_scenario):
    lap = _paper_lap(paper_scenario)
    decay = ed.initial_response(lap, 5.0, 0.01)
    assert decay.is_exact
    w = decay.table
    np.testing.assert_allclose(w[0], np.eye(5))          # A_k 1 = e_k
    assert np.max(np.abs(w[-1])) < 1e-8
    # brute force: iterate one k explicitly
    k = 3
    a = ed.a_matrix(lap, k)
    v = np.ones(5)
    for s in range(200):
        np.testing.assert_allclose(w[s][:, k], a @ v, atol=1e-13)
        v = v - 0.05 * (a @ v)
    g = ed.fault_response(decay, 0.01)
    np.testing.assert_allclose(g[0], 0)
    np.testing.assert_allclose(g[-1], 1 / 5.0, rtol=1e-6)  # steady signature phi/k_o


def test_max_stable_dt_is_the_spectral_radius_boundary(paper_scenario):
    lap = _paper_lap(paper_scenario)
    dt_max = ed.max_stable_dt(lap, 5.0)

    def radius(dt):
        return max(np.abs(np.linalg.eigvals(np.eye(5) - dt * 5.0 * ed.a_matrix(lap, k))).max()
                   for k in range(5))

    assert radius(dt_max * 0.999) < 1 < radius(dt_max * 1.001)
    assert ed.gershgorin_dt(lap, 5.0) <= dt_max
    assert radius(ed.gershgorin_dt(lap, 5.0)) < 1


def test_residual_covariance_matches_monte_carlo():
    """Sample E||r||^2 / n of a long fault-free run against the Lyapunov variance."""
    data = base_dict(faults=[], fdi={"max_detection_delay": 3.0},
                     sim={"duration": 2400.0, "dt": 0.01, "seed": 7, "record_every": 4,
                          "record_estimates": False})
    sc = swarmftc.scenario_from_dict(data)
    res = swarmftc.simulate(sc)
    var = res.design.analysis()["variance"]
    keep = res.time > 30.0
    mc = np.mean(res.r_norm[keep] ** 2, axis=0) / 2.0
    ratio = mc / var
    assert np.all(np.abs(ratio - 1) < 0.10), ratio
    assert abs(ratio.mean() - 1) < 0.03, ratio.mean()
    own = np.diag(var)
    others = var[~np.eye(5, dtype=bool)]
    spread = np.sqrt(own.min() / others.max()), np.sqrt(own.max() / others.min())
    assert 10 <= spread[0] and spread[1] <= 40  # MATH.md: own residual 10-30x the others


def test_reduced_roster_tables_stop_at_the_end_of_the_run():
    """A reduced roster starts mid-run: its tables hold the rows a run can read, exactly."""
    d = TeamDesign(swarmftc.scenario_from_dict(base_dict(sim={"duration": 2.0}, faults=[])))
    gone = frozenset([1])
    cut = d.analysis(gone)["initial"]
    whole = ed.initial_response(d.analysis(gone)["lap"], d.ko, d.dt)
    assert cut.end == d.n_steps + 1 < whole.end
    np.testing.assert_array_equal(cut.table, whole.table[: cut.end])
    assert d.analysis()["initial"].end > d.n_steps + 1   # the full roster's stays whole
    assert d.plan(gone).decay.end == d.plan().decay.end == d.n_steps + 1
    np.testing.assert_array_equal(d.plan().decay.table,
                                  d.threshold_set().decay.table[: d.n_steps + 1])
