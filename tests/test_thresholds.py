"""Thresholds: eq. 22 / 36 / 37 as published, and the statistical design's stated facts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

import swarmftc
from conftest import base_dict
from swarmftc.core import thresholds as th
from swarmftc.design import TeamDesign


@pytest.fixture(scope="module")
def design(paper_scenario):
    return TeamDesign(paper_scenario)


def test_paper_eq22_by_hand(design):
    lap = design.analysis()["lap"]
    eta, y0, ko, m, dt = 0.0015, 3.0, 5.0, 5, 0.01
    thr = th.paper(lap, ko, dt, eta, y0)
    lam = th.paper_lambda(lap, ko)
    for i, k, step in [(0, 0, 0), (0, 1, 0), (2, 4, 150), (3, 3, 1000)]:
        t = step * dt
        g = 2 * lap[i, i] + (i == k)
        mu = (g * y0 * math.exp(-lam * t)
              + (g * math.sqrt(m) * ko / lam * (1 - math.exp(-lam * t)) + (i == k)) * eta)
        assert thr.at(step)[i, k] == pytest.approx(mu, rel=1e-12)


def test_paper_eq36_and_eq37(design):
    """MATH.md: eq. 36 gives about 6 s only for eta_bar near 1.5e-3 (lambda = 0.778)."""
    lam = design.paper_lambda
    delay = th.paper_eq36(5, 5.0, lam, 0.0015, 3.0, math.hypot(0.5, 0.5))
    # eq. 36 by hand
    beta = 2 * math.sqrt(5) * 5 / lam * 0.0015
    alpha = 2 * 3.0 - 2 * math.sqrt(5) * 5 * 0.0015 / lam
    sig = 6 / 25 * math.hypot(0.5, 0.5)
    assert delay == pytest.approx(-math.log((sig - 2 * beta) / (2 * alpha + sig)) / lam)
    assert 5.5 < delay < 7.0
    # with a noise bound that holds for sigma = 0.03 (3 sigma sqrt(n)) eq. 36 has no solution
    assert math.isnan(th.paper_eq36(5, 5.0, lam, 3 * 0.03 * math.sqrt(2), 3.0, 0.7071))
    mdf = th.paper_eq37(5, 5.0, lam, 0.0015)
    assert mdf == pytest.approx(2 * 5 * 5 / 6 * beta)
    assert th.paper_eq37(5, 5.0, lam, 0.127) > 10  # several units of floor: undetectable


def test_statistical_thresholds_match_math_md(design):
    thr = design.threshold_set()
    others = thr.steady[~np.eye(5, dtype=bool)]
    assert 0.005 < others.min() and others.max() < 0.017   # "near 0.006-0.016"
    assert np.all(np.diag(thr.steady) > 10 * others.max())
    # the per-test probability gives exactly the design rate at the stationary variance
    var = design.analysis()["variance"]
    rate = th.expected_exceedances(thr, var, 0.01, 2)
    np.testing.assert_allclose(rate, 1e-3, rtol=1e-9)
    q2 = (thr.steady / np.sqrt(var)) ** 2
    np.testing.assert_allclose(stats.chi2.sf(q2, 2), 1e-3 * 0.01 / 3600 / 5, rtol=1e-9)
    # decaying term: exact initial-error bound, |W| Y0 / sqrt(m), zero past its table
    w = design.analysis()["initial"]
    np.testing.assert_allclose(thr.decay.table, np.abs(w.table) * 3.0 / math.sqrt(5))
    np.testing.assert_allclose(thr.at(thr.decay.end + 5), thr.steady)


def test_fault_detectable_well_under_a_second(design):
    """MATH.md: every healthy robot can isolate the fault well under a second."""
    bound = design.delay_bound_steps(math.hypot(0.5, 0.5), 6000)[:, 1]
    assert np.all(np.delete(bound, 1) * 0.01 < 1.0)
    assert design.min_detectable_fault < math.hypot(0.5, 0.5)


def test_thresholds_grow_with_noise():
    lows = TeamDesign(swarmftc.scenario_from_dict(base_dict(noise={"std": 0.01})))
    highs = TeamDesign(swarmftc.scenario_from_dict(base_dict(noise={"std": 0.05})))
    np.testing.assert_allclose(highs.threshold_set().steady, 5 * lows.threshold_set().steady)
    assert highs.min_detectable_fault > lows.min_detectable_fault


def test_auto_delay_sources():
    sc = swarmftc.scenario_from_dict(base_dict(fdi={"max_detection_delay": "auto"}))
    delay, source = TeamDesign(sc).max_detection_delay
    assert source.startswith("bound") and 0 < delay < 20
    sc = swarmftc.scenario_from_dict(base_dict(fdi={"max_detection_delay": "auto",
                                                    "thresholds": "paper",
                                                    "initial_error_bound": 3.0}))
    d = TeamDesign(sc)
    delay, source = d.max_detection_delay
    assert source == "eq. 36"
    assert delay == pytest.approx(th.paper_eq36(5, 5.0, d.paper_lambda, 0.0015, 3.0,
                                                math.hypot(0.5, 0.5)))
    bad = swarmftc.scenario_from_dict(base_dict(noise={"std": 0.03}, fdi={
        "max_detection_delay": "auto", "thresholds": "paper", "noise_bound": 0.127}))
    with pytest.raises(swarmftc.ScenarioError, match=r"eq\. 36 has no solution"):
        TeamDesign(bad).max_detection_delay  # noqa: B018


@pytest.mark.parametrize("duration, design_fault, says", [
    (40.0, 0.001, r"0\.001 m/s is not guaranteed detectable .* more than 0\.1598 m/s"),
    (0.1, None, r"0\.7071 m/s is guaranteed detectable \(above 0\.1598 m/s\), but .* longer "
                r"than the 1\.1 s this bound searches"),
])
def test_an_auto_delay_without_a_bound_says_which_limit(duration, design_fault, says):
    """A fault too small for the thresholds, or one whose bound from t = 0 (1.53 s here)
    lies past the steps searched (10 x a 0.1 s run: 1.1 s), each refused for its own reason
    (the second said "not guaranteed detectable ... (needs 0.1598 m/s)" of 0.7071 m/s)."""
    fdi = {"max_detection_delay": "auto"}
    if design_fault is not None:
        fdi["design_fault"] = design_fault
    data = base_dict(fdi=fdi, sim={"duration": duration})
    data["faults"][0]["start"] = duration / 2
    d = TeamDesign(swarmftc.scenario_from_dict(data))
    with pytest.raises(swarmftc.ScenarioError, match=says) as info:
        d.max_detection_delay  # noqa: B018
    assert info.value.key == "fdi.max_detection_delay"


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_the_chi_square_tails_are_scipy_stats_own(dim):
    """The design takes chi-square quantiles and tails from ``scipy.special`` (importing
    ``scipy.stats`` cost a robot's process 0.3 s): the same numbers as ``scipy.stats``."""
    rates = np.logspace(-6, 4, 200)
    for rate in rates:
        p = rate * 0.01 / (3600 * 5)
        assert th.chi_quantile(rate, 0.01, 5, dim) == float(np.sqrt(stats.chi2.isf(p, dim)))
    thr = th.constant(5, 0.05)
    var = np.logspace(-8, 0, 25).reshape(5, 5)
    want = stats.chi2.sf(thr.steady**2 / var, dim).sum(axis=1) * 3600 / 0.01
    np.testing.assert_array_equal(th.expected_exceedances(thr, var, 0.01, dim), want)
