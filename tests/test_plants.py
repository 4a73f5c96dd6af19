"""The plant interface: a plant stepped from Python plugs into every backend unchanged.

``SteppedSingleIntegrator`` is the paper's single integrator written in numpy, outside
numba, the way a physics engine would be driven: the loops stop after each period and
call its ``step``. Driven through it, every backend must give the compiled loop's numbers.
"""

from __future__ import annotations

import numpy as np
import pytest

import swarmftc
from conftest import base_dict
from swarmftc import Trial, simulate_batch
from swarmftc.design import TeamDesign
from swarmftc.errors import ScenarioError
from swarmftc.plants import Plant, SingleIntegrator, integrate, is_compiled, make_plant


class SteppedSingleIntegrator(Plant):
    """eq. 1 in numpy: ``x += dt (gain u + bias)`` for B trials."""

    def __init__(self, design, x0, seeds=None):
        super().__init__(design, x0, seeds)
        self.x = np.array(x0, dtype=float)
        self.calls = 0

    @property
    def positions(self):
        return self.x.copy()   # a copy, as an engine's state readout would be

    def step(self, u, gain, bias, active=None):
        self.calls += 1
        dx = self.dt * (gain[..., None] * u + bias)
        if active is not None:
            dx = np.where(active[..., None], dx, 0.0)
        self.x += dx


def _scenario(**sections):
    return swarmftc.scenario_from_dict(base_dict(sim={"duration": 30.0}, **sections))


def _close(a: swarmftc.Result, b: swarmftc.Result) -> None:
    for field in ("x", "u", "r_norm", "mu", "est_err"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=0, atol=1e-12,
                                   equal_nan=True, err_msg=field)
    assert a.isolations == b.isolations
    assert a.resizes == b.resizes
    assert a.summary()["exclusions"] == b.summary()["exclusions"]


def test_python_plant_drives_the_team_loop_to_the_compiled_result():
    sc = _scenario()
    compiled = swarmftc.simulate(sc)
    stepped = swarmftc.simulate(sc, plant=SteppedSingleIntegrator)
    _close(stepped, compiled)
    assert compiled.summary()["exclusions"], "the fault must be isolated and excluded"


def test_python_plant_in_a_batch_with_faults_lost_messages_and_grace():
    sc = _scenario(links={"loss": 0.1}, recovery={"strategy": "grace", "grace": 0.5})
    trials = [Trial(seed=7 + b, faults=None if b % 2 else (
        {"robot": 3, "start": 10.0 + b, "kind": "constant", "value": [-0.4, 0.2]},))
        for b in range(4)]
    compiled = simulate_batch(sc, trials)          # SIMD lanes, plant inline
    stepped = simulate_batch(sc, trials, plant=SteppedSingleIntegrator)
    for a, b in zip(stepped, compiled):
        _close(a, b)


def test_python_plant_under_the_nodes_backend():
    sc = _scenario()
    _close(swarmftc.simulate(sc, backend="nodes", plant=SteppedSingleIntegrator),
           swarmftc.simulate(sc))


def test_the_batch_steps_the_python_plant_once_per_period():
    design = TeamDesign(_scenario())
    from swarmftc.sim.engine import TeamRunner

    runner = TeamRunner(design, plant=SteppedSingleIntegrator)
    runner.run(until=250)
    assert runner.plant.calls == 250
    np.testing.assert_array_equal(runner.state.x, runner.plant.positions)


def test_single_integrator_steps_only_the_active_robots(rng):
    design = TeamDesign(_scenario())
    x0 = rng.normal(size=(2, design.m, 2))
    u, bias = rng.normal(size=(2, design.m, 2)), rng.normal(size=(2, design.m, 2))
    gain = rng.uniform(0.2, 1.0, size=(2, design.m))
    active = np.zeros((2, design.m), dtype=bool)
    active[0, 1] = active[1, 3] = True
    plant = make_plant(design, x0)
    assert isinstance(plant, SingleIntegrator) and is_compiled(None)
    plant.step(u, gain, bias, active)
    want = x0.copy()
    for b in range(2):
        integrate(want[b], u[b], gain[b], bias[b], design.dt)
    np.testing.assert_array_equal(plant.positions[active], want[active])
    np.testing.assert_array_equal(plant.positions[~active], x0[~active])
    reference = SteppedSingleIntegrator(design, x0)
    reference.step(u, gain, bias, active)
    np.testing.assert_allclose(plant.positions, reference.positions, rtol=0, atol=1e-15)


def test_unknown_plant_is_a_clear_error_and_lanes_need_the_inline_single_integrator():
    sc = _scenario()
    with pytest.raises(ScenarioError, match="single_integrator"):
        swarmftc.simulate(sc, plant="mujoco-typo")
    with pytest.raises(ValueError, match="single integrator"):
        simulate_batch(sc, [Trial(1), Trial(2)], plant=SteppedSingleIntegrator, lanes=True)
