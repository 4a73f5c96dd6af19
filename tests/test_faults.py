"""Fault kinds: their effect on the applied input, and what the scheme does with each."""

from __future__ import annotations

import numpy as np
import pytest

import swarmftc
from conftest import base_dict
from swarmftc.faults import fault_effect
from swarmftc.scenario import scenario_from_dict


def _faults(*faults):
    data = base_dict()
    data["faults"] = list(faults)
    return scenario_from_dict(data).faults


def test_affine_effect_closed_forms():
    dt = 0.1
    steps = np.arange(0, 100)
    t = steps * dt
    cases = [
        ({"robot": 1, "start": 2.0, "kind": "constant", "value": [0.5, -0.5]},
         lambda a: (1.0, np.array([0.5, -0.5]) * a)),
        ({"robot": 1, "start": 2.0, "kind": "ramp", "rate": [0.1, 0.0]},
         lambda a: (1.0, np.array([0.1, 0.0]) * a * (t - 2.0)[:, None])),
        ({"robot": 1, "start": 2.0, "kind": "stuck", "value": [0.3, 0.2]},
         lambda a: (1.0 - a, np.array([0.3, 0.2]) * a)),
        ({"robot": 1, "start": 2.0, "kind": "loss_of_effectiveness", "loss": 0.25},
         lambda a: (1.0 - 0.25 * a, 0.0 * a)),
        ({"robot": 1, "start": 2.0, "kind": "dead"}, lambda a: (1.0 - a, 0.0 * a)),
        ({"robot": 1, "start": 2.0, "kind": "runaway", "value": [0.01, 0.0],
          "time_constant": 2.0},
         lambda a: (1.0, np.array([0.01, 0.0]) * a * np.exp((t - 2.0) / 2.0)[:, None])),
    ]
    for spec, expected in cases:
        gain, bias = fault_effect(_faults(spec), [0], steps, dt, 3, 2)
        on = (t >= 2.0 - 1e-9).astype(float)[:, None]
        g, b = expected(on)
        np.testing.assert_allclose(gain[:, 0], np.broadcast_to(g, on.shape)[:, 0],
                                   err_msg=spec["kind"])
        np.testing.assert_allclose(bias[:, 0], np.broadcast_to(b, (len(t), 2)) * 1.0,
                                   atol=1e-12, err_msg=spec["kind"])
        np.testing.assert_allclose(gain[:, 1:], 1.0)
        np.testing.assert_allclose(bias[:, 1:], 0.0)


def test_intermittent_end_and_combination():
    dt = 0.1
    steps = np.arange(0, 200)
    t = steps * dt
    spec = {"robot": 1, "start": 1.0, "end": 11.0, "kind": "intermittent", "value": [1.0, 0.0],
            "period": 2.0, "duty": 0.25}
    _, bias = fault_effect(_faults(spec), [0], steps, dt, 3, 2)
    age = t - 1.0
    on = (age >= -1e-9) & (t < 11.0 - 1e-9) & (np.mod(np.round(age, 9), 2.0) < 0.5 - 1e-9)
    np.testing.assert_array_equal(bias[:, 0, 0] == 1.0, on)
    both = _faults({"robot": 1, "start": 0.0, "kind": "loss_of_effectiveness", "loss": 0.5},
                   {"robot": 1, "start": 0.0, "kind": "constant", "value": [0.2, 0.0]})
    gain, bias = fault_effect(both, [0, 0], steps, dt, 3, 2)
    np.testing.assert_allclose(gain[:, 0], 0.5)
    np.testing.assert_allclose(bias[:, 0, 0], 0.2)
    # runaway growth is capped instead of overflowing
    runaway = _faults({"robot": 1, "start": 0.0, "kind": "runaway", "value": [1e-30, 0.0],
                       "time_constant": 0.01})
    _, bias = fault_effect(runaway, [0], steps, dt, 3, 2)
    assert np.all(np.isfinite(bias))


def _run(fault, duration=40.0, centroid_speed=0.02, **sections):
    data = base_dict(**sections)
    data["faults"] = [fault] if isinstance(fault, dict) else fault
    data["mission"]["centroid"]["velocity"] = [centroid_speed, 0.0]
    data["sim"]["duration"] = duration
    return swarmftc.simulate(swarmftc.scenario_from_dict(data))


def _isolated_by(res, robot):
    return {d["observer"] for d in res.summary()["detections"] if d["robot"] == robot}


@pytest.mark.parametrize("fault", [
    {"robot": 2, "start": 20.0, "kind": "ramp", "rate": [0.2, 0.0]},
    {"robot": 2, "start": 20.0, "kind": "stuck", "value": [0.4, 0.0]},
    {"robot": 2, "start": 20.0, "kind": "intermittent", "value": [0.0, 0.6], "period": 4.0,
     "duty": 0.5},
    {"robot": 2, "start": 20.0, "kind": "runaway", "value": [0.05, 0.0], "time_constant": 1.0},
], ids=lambda f: f["kind"])
def test_detectable_kinds_are_isolated_and_excluded(fault):
    res = _run(fault)
    s = res.summary()
    assert _isolated_by(res, 2) >= {1, 3, 4, 5}
    assert s["false_alarms"] == []
    assert s["exclusions"][0]["robot"] == 2 and s["final"]["team"] == [1, 3, 4, 5]
    assert s["final"]["formation_error"] < 0.02


def test_dead_robot_is_isolated_once_its_command_grows():
    """phi = -u for a dead robot. It falls behind the moving formation, so its command grows
    as u = v + k_c v age and crosses the smallest guaranteed-detectable fault after about
    (mdf - v) / (k_c v): slowly at the paper's 0.02 m/s, almost at once at 0.5 m/s."""
    delays = {}
    for v in (0.02, 0.5):
        res = _run({"robot": 2, "start": 20.0, "kind": "dead"}, centroid_speed=v)
        s = res.summary()
        found = [d["time"] - 20.0 for d in s["detections"]
                 if d["robot"] == 2 and d["observer"] != 2]
        assert len(found) == 4 and s["false_alarms"] == []
        assert s["final"]["team"] == [1, 3, 4, 5]
        age = (res.design.min_detectable_fault - v) / (3.0 * v)
        assert 0.5 * age < min(found) and max(found) < max(age, 0.0) + 4.0
        delays[v] = max(found)
    assert delays[0.02] > 5 * delays[0.5]


def test_total_loss_of_effectiveness_is_a_dead_robot():
    dead = _run({"robot": 2, "start": 20.0, "kind": "dead"}, centroid_speed=0.5)
    loss = _run({"robot": 2, "start": 20.0, "kind": "loss_of_effectiveness", "loss": 1.0},
                centroid_speed=0.5)
    np.testing.assert_array_equal(dead.x, loss.x)
    assert dead.isolations == loss.isolations


def test_two_faulty_robots_isolated_and_excluded_one_by_one():
    """Remark 3.1: residuals about each robot depend only on its own fault."""
    data = base_dict(m=6)
    data["faults"] = [{"robot": 2, "start": 20.0, "kind": "constant", "value": [0.5, 0.5]},
                      {"robot": 5, "start": 30.0, "kind": "stuck", "value": [-0.4, 0.0]}]
    data["sim"]["duration"] = 60.0
    res = swarmftc.simulate(swarmftc.scenario_from_dict(data))
    s = res.summary()
    assert _isolated_by(res, 2) >= {1, 3, 4, 6}
    assert _isolated_by(res, 5) >= {1, 3, 4, 6}
    assert [e["robot"] for e in s["exclusions"]] == [2, 5]
    assert s["false_alarms"] == []
    assert s["final"]["team"] == [1, 3, 4, 6]
    assert s["final"]["formation_error"] < 0.02  # the four re-form a square


def test_fault_that_clears_is_still_excluded_by_the_exclude_strategy():
    res = _run({"robot": 2, "start": 20.0, "end": 21.0, "kind": "constant",
                "value": [0.5, 0.5]})
    s = res.summary()
    assert _isolated_by(res, 2) >= {1, 3, 4, 5}
    assert s["exclusions"][0]["robot"] == 2


def _grace(fault, grace=5.0, backend="vectorized", duration=40.0):
    data = base_dict(recovery={"strategy": "grace", "grace": grace})
    data["faults"] = [fault]
    data["sim"]["duration"] = duration
    return swarmftc.simulate(swarmftc.scenario_from_dict(data), backend=backend)


def test_grace_keeps_the_team_whole_when_the_fault_clears():
    res = _grace({"robot": 2, "start": 20.0, "end": 21.0, "kind": "constant",
                  "value": [0.5, 0.5]})
    s = res.summary()
    assert _isolated_by(res, 2) >= {1, 3, 4, 5}
    cleared = {r["observer"] for r in s["recoveries"] if r["robot"] == 2}
    assert cleared >= {1, 3, 4, 5}
    t_d = {d["observer"]: d["time"] for d in s["detections"]}
    for r in s["recoveries"]:
        assert r["time"] == pytest.approx(t_d[r["observer"]] + 5.0)
    assert s["exclusions"] == [] and s["resizes"] == []
    assert s["final"]["team"] == [1, 2, 3, 4, 5]
    assert s["final"]["formation_error"] < 0.02


def test_grace_then_exclusion_when_the_fault_persists():
    res = _grace({"robot": 2, "start": 20.0, "kind": "constant", "value": [0.5, 0.5]})
    s = res.summary()
    assert s["recoveries"] == []
    first = min(d["time"] for d in s["detections"] if d["observer"] != 2)
    assert s["exclusions"] == [{"robot": 2, "time": pytest.approx(first + 5.0 + 3.0)}]
    assert s["final"]["team"] == [1, 3, 4, 5]


def test_grace_nodes_backend_equals_vectorised():
    fault = {"robot": 2, "start": 20.0, "end": 21.0, "kind": "constant", "value": [0.5, 0.5]}
    a = _grace(fault, duration=30.0)
    b = _grace(fault, duration=30.0, backend="nodes")
    np.testing.assert_allclose(a.x, b.x, atol=1e-9, rtol=0)
    assert a.isolations == b.isolations and a.recoveries == b.recoveries
    assert a.resizes == b.resizes
