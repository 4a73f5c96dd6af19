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


_KINDS = ["constant", "ramp", "intermittent", "stuck", "runaway", "dead",
          "loss_of_effectiveness"]


@st.composite
def faults(draw, robot, dim):
    """One random fault of any kind on ``robot``, possibly one that clears."""
    vec = st.lists(st.floats(-0.8, 0.8), min_size=dim, max_size=dim)
    kind = draw(st.sampled_from(_KINDS))
    start = round(draw(st.floats(3.0, 12.0)), 2)
    f = {"robot": robot, "start": start, "kind": kind}
    if kind in ("constant", "stuck", "intermittent", "runaway"):
        f["value"] = draw(vec)
    if kind == "ramp":
        f["rate"] = draw(vec)
    if kind == "intermittent":
        f["period"], f["duty"] = draw(st.floats(0.5, 3.0)), draw(st.floats(0.1, 0.9))
    if kind == "runaway":
        f["time_constant"] = draw(st.floats(1.0, 5.0))
    if kind == "loss_of_effectiveness":
        f["loss"] = draw(st.floats(0.2, 1.0))
    if draw(st.booleans()):
        f["end"] = round(start + draw(st.floats(0.3, 3.0)), 2)
    return f


@st.composite
def batches(draw):
    """A random survivable team and a batch of 9-20 trials, each with its own seed and
    0-2 random faults on one random robot (several faults on one robot combine)."""
    team = draw(teams())
    ids, dim = team[0], team[1]
    trials = [swarmftc.Trial(seed=draw(st.integers(0, 2**31)), faults=tuple(
        draw(st.lists(faults(draw(st.sampled_from(ids)), dim), max_size=2))))
        for _ in range(draw(st.integers(9, 20)))]
    return team, trials, draw(st.sampled_from(["exclude", "grace"])), draw(
        st.sampled_from([0.0, 0.1]))


@settings(deadline=None, max_examples=15, suppress_health_check=[HealthCheck.too_slow])
@given(batches())
def test_lanes_equal_the_per_trial_loops_for_any_team_and_faults(batch):
    """The SIMD-lane batch kernel against each trial in its own loop, for random graphs,
    sizes, dimensions, relabelled robots, fault kinds, several faults and both recovery
    strategies, with and without lost messages: the same recorded numbers, events and
    resizes."""
    (ids, dim, edges, *_), trials, strategy, loss = batch
    data = base_dict(m=len(ids), dim=dim)
    data["team"]["ids"] = ids
    data["graph"]["edges"] = edges
    data["faults"] = []
    data["recovery"] = {"strategy": strategy, "grace": 1.0}
    data["links"] = {"loss": loss}
    data["sim"] = {"duration": 20.0, "dt": 0.01, "seed": 0, "record_estimates": False}
    sc = swarmftc.scenario_from_dict(data)
    lanes = swarmftc.simulate_batch(sc, trials, record_every=3, lanes=True)
    loops = swarmftc.simulate_batch(sc, trials, record_every=3, lanes=False)
    for a, b in zip(lanes, loops):
        for name in ["x", "u", "r_norm", "mu", "est_err"]:
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-9, rtol=0,
                                       err_msg=name)
        assert a.isolations == b.isolations and a.resizes == b.resizes


@settings(deadline=None, max_examples=8, suppress_health_check=[HealthCheck.too_slow])
@given(teams(), st.sampled_from(["cusum", "glr"]), st.sampled_from(["exclude", "grace"]),
       st.data())
def test_sequential_lanes_equal_the_per_trial_loops_for_any_team(team, test, strategy, data):
    """The sequential tests in SIMD lanes against each trial in its own loop, for random
    graphs, sizes, dimensions and relabelled robots, faults of any kind from just after the
    tests arm (so that they isolate, restart and resize at different steps in each lane):
    the same recorded numbers, events and resizes."""
    ids, dim, edges, *_ = team
    base = base_dict(m=len(ids), dim=dim)
    base["team"]["ids"] = ids
    base["graph"]["edges"] = edges
    base["faults"] = []
    base["fdi"] = {**base.get("fdi", {}), "test": test, "design_fault": 0.05}
    base["recovery"] = {"strategy": strategy, "grace": 1.0}
    base["sim"] = {"duration": 5.0, "dt": 0.01, "seed": 0, "record_estimates": False}
    armed = TeamDesign(swarmftc.scenario_from_dict(base)).detectors.arm_step() * 0.01
    base["sim"]["duration"] = round(armed + 12.0, 2)
    sc = swarmftc.scenario_from_dict(base)
    trials = [swarmftc.Trial(seed=data.draw(st.integers(0, 2**31)), faults=tuple(
        {**f, "start": round(f["start"] + armed - 2.0, 2),
         **({"end": round(f["end"] + armed - 2.0, 2)} if "end" in f else {})}
        for f in data.draw(st.lists(faults(data.draw(st.sampled_from(ids)), dim), max_size=2))))
        for _ in range(data.draw(st.integers(9, 17)))]
    lanes = swarmftc.simulate_batch(sc, trials, record_every=3, lanes=True)
    loops = swarmftc.simulate_batch(sc, trials, record_every=3, lanes=False)
    for a, b in zip(lanes, loops):
        for name in ["x", "u", "r_norm", "mu", "est_err"]:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert a.isolations == b.isolations and a.resizes == b.resizes
