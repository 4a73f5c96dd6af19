"""``CompiledEntry``: a robot's period called at its machine-code entry, without numba's
per-call type resolution. Every period of a node must pass arguments of the types the
first period fixed; a run with the check on (lost messages, resizes, a grace clearance,
partial rosters in messages) shows it for the node's records, with the same numbers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

import swarmftc
import swarmftc.robot as robot
from conftest import PAPER, lossy_grace_dict
from swarmftc.core.records import CompiledEntry


@njit(cache=False)
def _scaled(x, k):  # pragma: no cover - compiled
    return x * k


def test_entry_is_the_dispatchers_result_and_refuses_other_types_when_checking():
    x = np.arange(4.0)
    entry = CompiledEntry(_scaled, (x, 3.0), check=True)
    np.testing.assert_array_equal(entry(x, 3.0), _scaled(x, 3.0))
    with pytest.raises(TypeError, match="argument types changed"):
        entry(x.astype(np.int64), 3.0)
    with pytest.raises(TypeError, match="argument types changed"):
        entry(x.reshape(2, 2), 3.0)


def test_node_period_types_stay_those_of_the_first_period(monkeypatch):
    sc = swarmftc.scenario_from_dict(lossy_grace_dict(20.0, 6.0, 11.0))
    unchecked = swarmftc.simulate(sc, backend="nodes").summary()
    monkeypatch.setattr(robot, "CHECK_ENTRY_TYPES", True)
    checked = swarmftc.simulate(sc, backend="nodes").summary()
    assert checked == unchecked
    assert checked["final"]["team"] == [1, 3, 5, 6]   # robots 2 and 4 excluded: resizes
    assert checked["recoveries"]                      # and a grace clearance


def test_batch_loop_types_stay_those_of_the_first_call(monkeypatch):
    """The per-trial loops (called at their entry by every period of a Python plant) over
    chunks, plan changes (resizes) and grace clearances keep their argument types, for a
    batch (run_batch) and for one trial (the team loop itself)."""
    import swarmftc.sim.engine as engine
    from swarmftc import Trial, simulate_batch
    from test_plants import SteppedSingleIntegrator

    sc = swarmftc.scenario_from_dict(lossy_grace_dict(20.0, 6.0, 11.0))
    trials = [Trial(1), Trial(2)]
    unchecked = [r.summary() for r in simulate_batch(sc, trials, lanes=False)]
    monkeypatch.setattr(engine, "CHECK_ENTRY_TYPES", True)
    checked = [r.summary() for r in simulate_batch(sc, trials, lanes=False)]
    stepped = [r.summary() for r in simulate_batch(sc, trials,
                                                   plant=SteppedSingleIntegrator)]
    # one trial runs the team loop itself (not run_batch): the same numbers, the same types
    alone = [simulate_batch(sc, trials[:1], lanes=False)[0].summary(),
             simulate_batch(sc, trials[:1], plant=SteppedSingleIntegrator)[0].summary()]
    assert checked == unchecked
    assert [s["final"] for s in stepped] == [s["final"] for s in unchecked]
    assert all(s["resizes"] for s in checked)
    assert alone[0] == unchecked[0] and alone[1]["final"] == unchecked[0]["final"]


def test_every_test_on_the_residuals_hands_the_loops_the_same_types():
    """The threshold test, cusum and glr share one compilation of each loop: their
    :class:`~swarmftc.core.records.Detector` records type alike (a non-contiguous lag
    column once made each test compile its own run_team, run_batch and node_period)."""
    from numba import typeof

    from swarmftc.design import TeamDesign

    sc = swarmftc.load_scenario(PAPER)
    types = {}
    for test in ("threshold", "cusum", "glr"):
        design = TeamDesign(sc.replace(fdi={"test": test}))
        for excluded in ([frozenset()], [frozenset(), frozenset({2})]):
            det = design.detectors.stacked(excluded)
            types[test, len(excluded)] = typeof(det)
    assert len(set(types.values())) == 1, types


ONE_PROCESS = r'''
import sys
import numba.core.registry
import swarmftc
from swarmftc import Trial, simulate_batch
from swarmftc.design import TeamDesign
from swarmftc.runtime.robot_proc import load_kernels
from conftest import PAPER, lossy_grace_dict

sc = swarmftc.scenario_from_dict(lossy_grace_dict(20.0, 6.0, 11.0))
paper = swarmftc.load_scenario(PAPER).replace(sim={"duration": 70.0})
swarmftc.simulate(sc)                                       # one trial: the team loop
simulate_batch(sc, [Trial(1), Trial(2)], lanes=False)       # run_batch
simulate_batch(sc, [Trial(1), Trial(2)])                    # the lanes
simulate_batch(paper.replace(fdi={"test": "cusum"}), [Trial(1), Trial(2)])   # lossless
swarmftc.simulate(sc, backend="nodes")                      # the robot's period
load_kernels(TeamDesign(sc), 1)
seen = set()
for name, module in list(sys.modules.items()):
    if not name.startswith("swarmftc"):
        continue
    for attr, value in vars(module).items():
        if isinstance(value, numba.core.registry.CPUDispatcher) and id(value) not in seen:
            seen.add(id(value))
            if len(value.signatures) > 1:
                print(f"{name}.{attr}: {value.signatures}")
'''

# compiled for two layouts on purpose: rows of P and of its transpose (no copy at N = 1,000)
TWO_LAYOUTS = {"swarmftc.core.errordynamics._mean_a_rows"}


def test_each_kernel_compiles_once_in_a_process():
    """One process that runs a trial, a batch in per-trial loops and in lanes, cusum (on the
    paper's scenario: lossless links) and the robot's period (with resizes, lost messages
    and a grace clearance) compiles each kernel for one signature: prange's uint64 index, a
    literal constant, a read-only or F-order array would each make numba compile (and a
    fresh install wait for) another copy."""
    proc = subprocess.run([sys.executable, "-c", ONE_PROCESS], cwd=Path(__file__).parent,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    twice = [ln for ln in proc.stdout.splitlines() if ln.split(":")[0] not in TWO_LAYOUTS]
    assert not twice, "\n".join(twice)
