"""Whole classes of teams (hypothesis): random survivable graphs, sizes 3-10, n = 2 and 3,
random faulty robot and fault direction, relabelled robots."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import swarmftc
from conftest import base_dict, ring_with_chords
from swarmftc.design import TeamDesign


@st.composite
def teams(draw):
    m = draw(st.integers(3, 10))
    dim = draw(st.sampled_from([2, 3]))
    ids = draw(st.lists(st.integers(1, 500), min_size=m, max_size=m, unique=True))
    ring = draw(st.permutations(ids))
    edges = ring_with_chords(list(ring))
    extra = draw(st.lists(st.tuples(st.sampled_from(ids), st.sampled_from(ids)), max_size=m))
    edges += [[j, i] for j, i in extra if j != i]
    faulty = draw(st.sampled_from(ids))
    direction = draw(st.lists(st.floats(-1, 1), min_size=dim, max_size=dim)
                     .filter(lambda v: np.linalg.norm(v) > 0.2))
    seed = draw(st.integers(0, 2**16))
    return ids, dim, edges, faulty, direction, seed


def _scenario(ids, dim, edges, faulty, direction, seed):
    """A scenario whose fault starts once the thresholds have settled, with Delta_d_max from
    the guaranteed isolation delay, long enough for the team to re-form."""
    value = list(0.7 * np.asarray(direction) / np.linalg.norm(direction))
    data = base_dict(m=len(ids), dim=dim)
    data["team"]["ids"] = ids
    data["graph"]["edges"] = edges
    data["faults"] = [{"robot": faulty, "start": 1.0, "kind": "constant", "value": value}]
    data["sim"] = {"duration": 5.0, "dt": 0.01, "seed": seed, "record_estimates": False}
    probe = TeamDesign(swarmftc.scenario_from_dict(data))
    t_f = round(probe.report()["thresholds"]["settle_time"] + 2.0, 2)
    data["faults"][0]["start"] = t_f
    data["sim"]["duration"] = t_f + 40.0
    design = TeamDesign(swarmftc.scenario_from_dict(data))
    bound = design.report()["faults"][0]["guaranteed_isolation_delay"]
    data["fdi"]["max_detection_delay"] = round(bound + 0.5, 2)
    return swarmftc.scenario_from_dict(data), bound


@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(teams())
def test_any_survivable_team_isolates_excludes_and_reforms(team):
    ids, dim, edges, faulty, direction, seed = team
    sc, bound = _scenario(*team)
    res = swarmftc.simulate(sc)
    s = res.summary()
    t_f = sc.faults[0].start
    healthy = [i for i in ids if i != faulty]
    found = {d["observer"]: d["time"] for d in s["detections"] if d["robot"] == faulty}
    assert set(healthy) <= set(found), s["detections"]
    for obs in healthy:  # the stated guarantee holds
        assert found[obs] - t_f <= bound + 1e-9
    assert s["false_alarms"] == []
    assert s["exclusions"][0]["robot"] == faulty
    first = min(found[o] for o in healthy)
    assert math.isclose(s["exclusions"][0]["time"], first + sc.fdi.max_detection_delay,
                        abs_tol=1e-9)
    assert s["final"]["team"] == healthy
    assert s["final"]["formation_error"] < 0.05
    assert s["final"]["centroid_error"] < 0.05


@settings(deadline=None)
@given(teams(), st.randoms(use_true_random=False))
def test_relabelling_robots_relabels_the_results(team, rnd):
    ids, dim, edges, faulty, direction, seed = team
    sc, _ = _scenario(*team)
    new_ids = rnd.sample(range(1000, 2000), len(ids))
    label = dict(zip(ids, new_ids))
    data = sc.model_dump()
    data["team"]["ids"] = new_ids
    data["graph"]["edges"] = [[label[j], label[i]] for j, i in data["graph"]["edges"]]
    data["faults"][0]["robot"] = label[faulty]
    a = swarmftc.simulate(sc)
    b = swarmftc.simulate(swarmftc.scenario_from_dict(data))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.r_norm, b.r_norm)
    sa, sb = a.summary(), b.summary()
    assert [{**d, "observer": label[d["observer"]], "robot": label[d["robot"]]}
            for d in sa["detections"]] == sb["detections"]
    assert [label[r] for r in sa["final"]["team"]] == sb["final"]["team"]


@settings(deadline=None)
@given(st.integers(3, 10), st.integers(0, 2**16))
def test_random_strongly_connected_graphs_converge_without_faults(m, seed):
    """No fault: estimates converge and no robot is ever isolated."""
    rng = np.random.default_rng(seed)
    ids = list(range(1, m + 1))
    order = list(rng.permutation(ids))
    edges = [[int(order[p]), int(order[(p + 1) % m])] for p in range(m)]  # a ring: any graph
    edges += [[int(a), int(b)] for a, b in rng.integers(1, m + 1, size=(m, 2)) if a != b]
    data = base_dict(m=m, faults=[], fdi={"max_detection_delay": 1.0},
                     sim={"duration": 5.0, "dt": 0.01, "seed": seed})
    data["graph"]["edges"] = edges
    probe = TeamDesign(swarmftc.scenario_from_dict(data))
    data["sim"]["duration"] = round(probe.report()["thresholds"]["settle_time"] * 2 + 10, 2)
    res = swarmftc.simulate(swarmftc.scenario_from_dict(data))
    s = res.summary()
    assert s["false_alarms"] == [] and s["exclusions"] == []
    assert s["final"]["estimation_error"] < 0.05
    assert s["final"]["formation_error"] < 0.05
