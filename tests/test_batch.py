"""Batches of trials: each trial of a batch is the same trial run alone."""

from __future__ import annotations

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
