"""Batches of trials: each trial of a batch is the same trial run alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

import swarmftc
from swarmftc import Trial, simulate_batch

TRIALS = [
    Trial(seed=3),
    Trial(seed=4, faults=({"robot": 4, "start": 70.0, "kind": "constant", "value": [-0.4, 0.3]},)),
    Trial(seed=5, faults=()),
    Trial(seed=6, faults=({"robot": 1, "start": 65.0, "end": 66.0, "kind": "stuck",
                           "value": [0.0, 0.5]},
                          {"robot": 3, "start": 90.0, "kind": "ramp", "rate": [0.1, 0.0]})),
]


def _alone(scenario, trial):
    faults = scenario.model_dump()["faults"] if trial.faults is None else list(trial.faults)
    return swarmftc.simulate(scenario.replace(faults=faults, sim={"seed": trial.seed}))


def test_each_trial_of_a_batch_equals_the_trial_alone(paper_scenario):
    batch = simulate_batch(paper_scenario, TRIALS, record_every=1, estimates=True)
    assert len(batch) == len(TRIALS)
    for trial, res in zip(TRIALS, batch):
        alone = _alone(paper_scenario, trial)
        for name in ["x", "u", "r_norm", "mu", "est_err", "xh"]:
            np.testing.assert_allclose(getattr(res, name), getattr(alone, name), atol=1e-9,
                                       rtol=0, err_msg=name)
        assert res.isolations == alone.isolations and res.resizes == alone.resizes
        assert res.summary()["detections"] == alone.summary()["detections"]
        assert res.summary()["final"]["team"] == alone.summary()["final"]["team"]
    # the trials did differ: their rosters changed at different times, as data
    teams = [r.summary()["final"]["team"] for r in batch]
    assert teams == [[1, 3, 4, 5], [1, 2, 3, 5], [1, 2, 3, 4, 5], [2, 4, 5]]


def test_batch_without_residuals_records_positions_only(paper_scenario):
    res = simulate_batch(paper_scenario, TRIALS[:2], record_every=100, residuals=False)
    assert res[0].r_norm.shape[0] == 0 and res[0].x.shape[0] == 121
    assert res[0].summary()["exclusions"][0]["robot"] == 2


def test_bad_trial_faults_are_named(paper_scenario):
    with pytest.raises(swarmftc.ScenarioError) as info:
        simulate_batch(paper_scenario, [Trial(seed=1, faults=({"robot": 9, "start": 1.0,
                                                               "kind": "dead"},))])
    assert info.value.key == "faults[0].robot"
    with pytest.raises(swarmftc.ScenarioError) as info:
        simulate_batch(paper_scenario, [Trial(seed=1, faults=({"robot": 2, "start": 1.0,
                                                               "kind": "constant",
                                                               "value": [1.0]},))])
    assert info.value.key == "faults[0].value"


def _mixed_trials(count):
    kinds = [None, (), ({"robot": 3, "start": 40.0, "end": 41.0, "kind": "constant",
                         "value": [0.5, 0.5]},),
             ({"robot": 1, "start": 35.0, "kind": "stuck", "value": [0.0, 0.4]},
              {"robot": 4, "start": 45.0, "kind": "loss_of_effectiveness", "loss": 1.0})]
    return [Trial(seed=100 + b, faults=kinds[b % len(kinds)]) for b in range(count)]


@pytest.mark.parametrize("recovery,loss", [({"strategy": "exclude"}, 0.0),
                                           ({"strategy": "grace", "grace": 5.0}, 0.0),
                                           ({"strategy": "exclude"}, 0.15)])
def test_lanes_equal_the_per_trial_loops(paper_scenario, recovery, loss):
    """The SIMD-lane kernel (two blocks of 32, the last padded) against each trial in its
    own loop: every recorded number, event and resize, under exclusion, grace (faults that
    clear are cleared) and lost messages."""
    data = paper_scenario.model_dump()
    data["faults"] = [{"robot": 2, "start": 30.0, "kind": "constant", "value": [0.5, 0.5]}]
    sc = paper_scenario.replace(faults=data["faults"], recovery=recovery,
                                links={"loss": loss}, sim={"duration": 60.0})
    trials = _mixed_trials(41)
    lanes = simulate_batch(sc, trials, record_every=7, estimates=True, lanes=True)
    loops = simulate_batch(sc, trials, record_every=7, estimates=True, lanes=False)
    for a, b in zip(lanes, loops):
        for name in ["x", "u", "r_norm", "mu", "est_err", "xh"]:
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-9, rtol=0,
                                       err_msg=name)
        assert a.isolations == b.isolations and a.resizes == b.resizes
        assert a.summary()["final"]["team"] == b.summary()["final"]["team"]
    finals = {tuple(r.summary()["final"]["team"]) for r in lanes}
    assert len(finals) >= 3  # the lanes did diverge: rosters are per-lane data
    if recovery["strategy"] == "grace":  # the fault of 1 s is cleared: the team whole
        assert all(r.summary()["final"]["team"] == [1, 2, 3, 4, 5] for r in lanes[2::4])
        assert all(r.summary()["recoveries"] for r in lanes[2::4])


@pytest.mark.parametrize("test,recovery,block,sparse", [
    ("cusum", {"strategy": "exclude"}, 3, False),
    ("glr", {"strategy": "grace", "grace": 5.0}, 1, False),
    ("cusum", {"strategy": "exclude"}, 2, True)])
def test_sequential_tests_in_lanes_equal_the_per_trial_loops(paper_scenario, test, recovery,
                                                             block, sparse, monkeypatch):
    """The sequential tests in SIMD lanes (``sim.lanes_sequential``: lanes at one sample
    count, then apart once a test restarts after an isolation or a resize, and on different
    roster plans) against each trial in its own loop: every recorded number (the tests'
    statistics among them), isolation and resize, with small faults (found by the
    sequential test only), the paper's, and one that stops (under grace: cleared in some);
    on samples of one residual and on sums of two or three (``fdi.block``), the
    predictors' ``F_k^b`` dense or as products through the graph."""
    from swarmftc import detectors

    monkeypatch.setattr(detectors, "DENSE_COST", math.inf if sparse else 0.0)
    sc = paper_scenario.replace(
        fdi={"test": test, "design_fault": 0.014, "block": block}, recovery=recovery,
        sim={"duration": 50.0},
        faults=[{"robot": 2, "start": 30.0, "kind": "constant", "value": [0.02, 0.02]}])
    kinds = [None, (), ({"robot": 3, "start": 31.0, "end": 32.0, "kind": "constant",
                         "value": [0.5, 0.5]},),
             ({"robot": 1, "start": 30.5, "kind": "constant", "value": [0.01, -0.01]},
              {"robot": 4, "start": 36.0, "kind": "constant", "value": [0.5, 0.0]})]
    trials = [Trial(seed=300 + b, faults=kinds[b % len(kinds)]) for b in range(19)]
    lanes = simulate_batch(sc, trials, record_every=5, lanes=True)
    loops = simulate_batch(sc, trials, record_every=5, lanes=False)
    for a, b in zip(lanes, loops):
        for name in ["x", "u", "r_norm", "mu", "est_err", "statistic", "statistic_limit"]:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert a.isolations == b.isolations and a.resizes == b.resizes
    tested = np.isfinite(lanes[0].statistic) & np.isfinite(lanes[0].statistic_limit)
    assert tested.mean() > 0.3   # the statistics themselves are compared, not NaN alone
    finals = {tuple(r.summary()["final"]["team"]) for r in lanes}
    assert len(finals) >= 3  # the lanes' rosters (and tests' sample counts) did diverge
    if recovery["strategy"] == "grace":   # the fault of 1 s was cleared (at least once:
        assert any(r.summary()["recoveries"] for r in lanes[2::4])   # see test_sequential)
