"""Section 5 of the paper, end to end, and its facts from MATH.md."""

from __future__ import annotations

import math

import numpy as np
import pytest

import swarmftc
from swarmftc.sim.engine import simulate_team
from swarmftc.sim.nodes import simulate_nodes


def test_every_healthy_robot_isolates_robot_2_within_1s(paper_result):
    s = paper_result.summary()
    healthy = [d for d in s["detections"] if d["observer"] != 2]
    assert sorted(d["observer"] for d in healthy) == [1, 3, 4, 5]
    assert all(d["robot"] == 2 and 60.0 < d["time"] < 61.0 for d in healthy)
    assert s["false_alarms"] == []
    assert s["missed_detections"] == []
    assert s["max_detection_delay"]["used"] == 6.0
    assert 0 < s["max_detection_delay"]["measured"] < 1.0


def test_resize_protocol_eq_29(paper_result):
    s = paper_result.summary()
    t_d = {d["observer"]: d["time"] for d in s["detections"] if d["observer"] != 2}
    assert s["exclusions"] == [{"robot": 2, "time": pytest.approx(min(t_d.values()) + 6.0)}]
    # every robot starts sending the reduced vector at the step the team agreed on through
    # its messages, t_r = min t_d + Delta_d_max (core.agreement), though their own t_d differ
    resizes = {r["observer"]: r["time"] for r in s["resizes"]}
    assert set(resizes) == {1, 3, 4, 5} and len(set(t_d.values())) > 1
    for t in resizes.values():
        assert t == pytest.approx(min(t_d.values()) + 6.0)


def test_team_reforms_a_square(paper_result):
    s = paper_result.summary()
    assert s["final"]["team"] == [1, 3, 4, 5]
    assert s["final"]["centroid_error"] < 0.02
    assert s["final"]["formation_error"] < 0.02
    assert s["final"]["estimation_error"] < 0.05
    x = paper_result.x[-1][[0, 2, 3, 4]]
    c = paper_result.design.centroid[-1]
    np.testing.assert_allclose(np.linalg.norm(x - c, axis=1), 0.3, atol=0.02)
    sides = np.linalg.norm(np.diff(np.vstack([x, x[:1]]), axis=0), axis=1)
    np.testing.assert_allclose(sides, 0.3 * math.sqrt(2), atol=0.03)
    # the excluded robot has left: it applies no input and its fault carries it away
    assert np.all(paper_result.u[-1, 1] == 0)
    assert np.linalg.norm(paper_result.x[-1, 1] - c) > 10.0


def test_steady_fault_residual_is_phi_over_ko(paper_result):
    """MATH.md: ||r[i,2]|| -> 0.7071 / 5 = 0.1414 for every robot i."""
    from swarmftc.core.errordynamics import fault_response

    design = paper_result.design
    g = fault_response(design.analysis()["initial"], design.dt)   # signature per unit fault
    t = paper_result.time
    window = (t > 63.0) & (t < 66.0)
    q = paper_result.steps[window] - 6000
    size = math.hypot(0.5, 0.5)
    for i in [0, 2, 3, 4]:
        expected = np.abs(g[np.minimum(q, len(g) - 1), i, 1]) * size
        measured = paper_result.r_norm[window, i, 1]
        assert measured.mean() == pytest.approx(expected.mean(), rel=0.02)
        assert np.abs(measured - expected).max() < 0.01     # noise on the residual, m
    assert np.abs(g[-1, [0, 2, 3, 4], 1]) * size == pytest.approx(0.1414, abs=1e-4)
    # residuals about healthy robots are insensitive to the fault (isolation)
    others = paper_result.r_norm[window][:, [0, 2, 3, 4]][:, :, [0, 2, 3, 4]]
    mu = paper_result.mu[window][:, [0, 2, 3, 4]][:, :, [0, 2, 3, 4]]
    assert np.all(others <= mu)


def test_paper_thresholds_run_as_published(paper_scenario):
    sc = paper_scenario.replace(fdi={"thresholds": "paper"})
    s = swarmftc.simulate(sc).summary()
    # eq. 22 with eta_bar = 1.5e-3: the fault is isolated, and the own residual, which
    # carries the raw measurement noise (std 0.03 >> eta_bar), raises false alarms
    assert {d["observer"] for d in s["detections"]} >= {1, 3, 4, 5}
    assert len(s["false_alarms"]) > 10
    assert all(fa["observer"] == fa["robot"] for fa in s["false_alarms"])
    notes = " ".join(swarmftc.TeamDesign(sc).report()["notes"])
    assert "does not hold for Gaussian noise" in notes and "false alarms" in notes


def test_nodes_backend_equals_vectorised_simulator(paper_scenario, paper_result):
    """RobotNodes exchanging messages by ID reproduce the team simulator (1e-9)."""
    nodes = simulate_nodes(swarmftc.TeamDesign(paper_scenario))
    for name in ["x", "u", "r_norm", "mu", "est_err", "xh"]:
        a, b = getattr(paper_result, name), getattr(nodes, name)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        np.testing.assert_allclose(a, b, atol=1e-9, rtol=0, equal_nan=True)
    assert nodes.isolations == paper_result.isolations
    assert nodes.resizes == paper_result.resizes
    a, b = nodes.summary(), paper_result.summary()
    assert a["detections"] == b["detections"] and a["final"]["team"] == b["final"]["team"]
    for key in ["centroid_error", "formation_error", "estimation_error"]:
        assert a["final"][key] == pytest.approx(b["final"][key], abs=1e-9)


def test_same_seed_same_result_bit_for_bit(paper_scenario, paper_result):
    again = simulate_team(swarmftc.TeamDesign(paper_scenario))
    np.testing.assert_array_equal(again.x, paper_result.x)
    other = swarmftc.simulate(paper_scenario.replace(sim={"seed": 1}))
    assert not np.array_equal(other.x, paper_result.x)


def test_check_warns_when_the_run_ends_inside_a_faults_guaranteed_delay(paper_scenario):
    """The paper's fault (t = 60 s, guaranteed isolated within its bound) with the run
    cut to end half that bound after it: the report says so, with the duration that covers
    the guarantee; the full paper run does not."""
    full = swarmftc.TeamDesign(paper_scenario).report()
    bound = full["faults"][0]["guaranteed_isolation_delay"]
    start = full["faults"][0]["start"]
    assert not any("before its guaranteed isolation delay" in n for n in full["notes"])
    cut = paper_scenario.replace(sim={"duration": round(start + bound / 2, 2)})
    notes = [n for n in swarmftc.TeamDesign(cut).report()["notes"]
             if "before its guaranteed isolation delay" in n]
    assert len(notes) == 1 and f"sim.duration >= {start + bound:.4g} s" in notes[0]
