"""Differential-drive robots in the MuJoCo physics engine (robot.plant = "mujoco")."""

from __future__ import annotations

import math

import numpy as np
import pytest

import swarmftc
from conftest import ROOT
from swarmftc.design import TeamDesign
from swarmftc.plants import Unicycle, make_plant

pytest.importorskip("mujoco")

PAPER_MUJOCO = ROOT / "scenarios" / "paper_mujoco.toml"


def _paper(**changes):
    return swarmftc.load_scenario(PAPER_MUJOCO).replace(**changes)


@pytest.fixture(scope="module")
def paper_run():
    return swarmftc.simulate(swarmftc.load_scenario(PAPER_MUJOCO))


def test_paper_scenario_on_physics(paper_run):
    """Section 5 in the engine: every healthy robot isolates robot 2 within 1 s, no false
    alarm, the four others re-form (formation error < 0.05 m). Robot 2's fault drives it
    at its wheels' top speed (0.2 m/s) after robot 3, whose engine lags its filtered
    command: the distance dips under min_distance, by less than 1 mm (the barrier's
    recovery term; 11 mm without it), and only between robots 2 and 3."""
    s = paper_run.summary()
    assert not s["false_alarms"], s["false_alarms"]
    assert {d["observer"] for d in s["detections"]} == {1, 3, 4, 5}
    assert all(60.0 < d["time"] <= 61.0 for d in s["detections"]), s["detections"]
    assert s["final"]["team"] == [1, 3, 4, 5] and s["final"]["formation_error"] < 0.05
    assert s["robot"]["plant"] == "mujoco"
    assert [s["robot"]["clipped_periods_by_robot"][i] for i in (1, 3, 4, 5)] == [0, 0, 0, 0]
    assert s["safety"]["closest_any"] >= 0.2 - 1e-3 and s["safety"]["infeasible_periods"] == 0
    assert {tuple(c["robots"]) for c in s["safety"]["collisions"]} == {(2, 3)}


def test_control_point_follows_the_kinematic_model():
    """Driven through the near-identity map with smooth commands, the engine's control
    points follow the kinematic unicycle's (p' = u) to millimetres, one period at a time
    to hundredths of a millimetre."""
    design = TeamDesign(_paper(faults=[], robot={"heading": 0.3}))
    x0 = np.array([[[0.0, 0.0], [0.6, 0.0], [1.2, 0.0], [1.8, 0.0], [2.4, 0.0]]])
    phys, kin = make_plant(design, x0), Unicycle(design, x0)
    ones, zeros = np.ones((1, 5)), np.zeros((1, 5, 2))
    err, step = [], []
    for s in range(1000):
        t = s * design.dt
        phase = 0.2 * t + np.arange(5)
        u = 0.05 * np.stack([np.cos(phase), np.sin(phase)], axis=-1)[None]
        before = phys.positions.copy()
        phys.step(u, ones, zeros)
        kin.step(u, ones, zeros)
        step.append(np.linalg.norm(phys.positions - before - design.dt * u, axis=-1))
        err.append(np.linalg.norm(phys.positions - kin.positions, axis=-1))
    assert np.sqrt(np.mean(np.square(err))) < 0.008   # measured: 5.2 mm
    assert np.sqrt(np.mean(np.square(step[100:]))) < 5e-5
    turn = np.angle(np.exp(1j * (phys.heading - kin.heading)))   # wrapped difference
    assert np.max(np.abs(turn)) < 0.01


def test_deterministic_and_batched_as_alone():
    """The same seed gives the same bits; a batch's trial is that seed's run alone; the
    nodes backend steps the engine to the same bits."""
    sc = _paper(sim={"duration": 3.0}, faults=[])
    a, b = swarmftc.simulate(sc), swarmftc.simulate(sc)
    np.testing.assert_array_equal(a.x, b.x)
    batch = swarmftc.simulate_batch(sc, [swarmftc.Trial(0), swarmftc.Trial(7)])
    np.testing.assert_array_equal(batch[0].x, a.x)
    alone = swarmftc.simulate(sc.replace(sim={"seed": 7}))
    np.testing.assert_array_equal(batch[1].x, alone.x)
    assert not np.array_equal(batch[1].x, a.x)
    nodes = swarmftc.simulate(sc, backend="nodes")   # one RobotNode per robot
    for name in ("x", "u", "r_norm"):
        np.testing.assert_array_equal(getattr(nodes, name), getattr(a, name), err_msg=name)


def _circle(fault, duration=80.0):
    return _paper(mission={"centroid": {"kind": "circle", "center": [0.0, 0.0], "radius": 1.0,
                                        "period": 2 * math.pi / 0.1},
                           "formation": {"kind": "polygon", "radius": 0.3}},
                  faults=[fault], sim={"duration": duration})


@pytest.mark.parametrize("fault", [
    {"robot": 2, "start": 60.0, "kind": "wheel_loss", "wheel": "left", "loss": 1.0},
    {"robot": 2, "start": 60.0, "kind": "wheel_stuck", "wheel": "right", "value": 6.0},
])
def test_wheel_faults_in_the_engine_are_isolated_by_every_teammate(fault):
    """A dead left motor, or a right wheel stuck at 6 rad/s, on robot 2 while the team
    circles at 0.1 m/s, on the engine's actuators: every teammate isolates robot 2, no
    false alarm, and the safety filter keeps every pair within 1 mm of min_distance."""
    s = swarmftc.simulate(_circle(fault)).summary()
    assert not s["false_alarms"], s["false_alarms"]
    assert s["safety"]["closest_any"] >= 0.2 - 1e-3, s["safety"]
    assert {d["observer"] for d in s["detections"]} == {1, 3, 4, 5}
    assert all(60.0 < d["time"] <= 70.0 for d in s["detections"]), s["detections"]
    assert s["final"]["team"] == [1, 3, 4, 5]


def test_realtime_plant_process_refuses_the_engine(tmp_path):
    from swarmftc.runtime.launch import RuntimeFailure, start_team

    with pytest.raises(RuntimeFailure, match="lockstep"):
        start_team(PAPER_MUJOCO, tmp_path, clock="realtime")


def test_engine_needs_unicycles():
    from swarmftc.errors import ScenarioError

    with pytest.raises(ScenarioError) as err:
        _paper(robot={"model": "single_integrator"}, safety=None)
    assert err.value.key == "robot.plant"
