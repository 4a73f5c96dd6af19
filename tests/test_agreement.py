"""The resize step the team agrees on through its messages (``swarmftc.core.agreement``)."""

from __future__ import annotations

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

import swarmftc
from conftest import base_dict, lossy_grace_dict
from swarmftc.core.agreement import agree, take_drops
from swarmftc.design import TeamDesign
from swarmftc.scenario import scenario_from_dict

steps = st.integers(-1, 40)


@given(mine=st.lists(steps, min_size=6, max_size=6),
       offer=st.lists(steps, min_size=6, max_size=6),
       track=st.lists(st.booleans(), min_size=6, max_size=6),
       me=st.integers(0, 5), step=st.integers(0, 30))
def test_a_message_brings_the_earlier_drop_never_before_the_next_step(mine, offer, track,
                                                                    me, step):
    """For every robot it tracks other than itself, the observer keeps the earlier of its
    own drop step and the offered one, floored at ``step + 1``; nothing else changes."""
    mine, offer, track = np.array(mine), np.array(offer), np.array(track)
    before = mine.copy()
    changed = take_drops(mine, track, me, offer, step)
    for k in range(6):
        if offer[k] < 0 or not track[k] or k == me:
            assert mine[k] == before[k]
            continue
        at = max(offer[k], step + 1)
        assert mine[k] == (at if before[k] < 0 else min(before[k], at))
    assert changed == bool((mine != before).any())


def _ring_design(m: int = 6, loss: float = 0.0) -> TeamDesign:
    d = base_dict(team={"ids": list(range(1, m + 1)), "dim": 2})
    d["graph"] = {"kind": "ring_chords", "chords": []}   # a directed ring j -> j+1
    d["faults"] = []
    d["links"] = {"loss": loss}
    return TeamDesign(scenario_from_dict(d))


def test_a_drop_crosses_one_link_per_period_and_all_agree_on_its_step():
    """On a directed ring of 6 (i hears i - 1), observer 0 schedules robot 3's drop at step
    100 after period 9: at the start of period 10 observer 1 has it, of period 11 observer
    2, at the same step 100; robot 3 never takes its own drop, so it passes nothing on and
    nothing is left to spread."""
    d = _ring_design()
    m = d.m
    R = np.full((m, m), -1, dtype=np.int64)
    track = np.ones((m, m), dtype=bool)
    R[0, 3] = 100
    seen = []
    for h in range(4):
        spreading = agree(R, track, d.nbr_ptr, d.nbr_idx, d.edge_loss, 0, 10 + h)
        have = {i for i in range(m) if R[i, 3] >= 0}
        assert set(R[list(have), 3]) == {100}
        seen.append((have, spreading))
    assert seen == [({0, 1}, True), ({0, 1, 2}, True), ({0, 1, 2}, False),
                    ({0, 1, 2}, False)]


def test_a_lost_message_delays_the_drop_by_a_period_and_no_more():
    """With lossy links the drop reaches a robot at the first period its link delivers
    (:func:`~swarmftc.core.links.delivered`, the draws every backend makes)."""
    from swarmftc.core.links import delivered

    d = _ring_design(loss=0.5)
    R = np.full((d.m, d.m), -1, dtype=np.int64)
    R[0, 3] = 500
    first = next(s for s in range(10, 200) if delivered(7, 0, 1, s, 0.5))
    for s in range(10, first + 1):
        agree(R, np.ones((d.m, d.m), dtype=bool), d.nbr_ptr, d.nbr_idx, d.edge_loss, 7, s)
        assert (R[1, 3] == 500) == (s == first), s


def test_a_drop_that_reaches_a_robot_late_is_taken_for_the_next_step():
    d = _ring_design()
    R = np.full((d.m, d.m), -1, dtype=np.int64)
    R[0, 4] = 12
    agree(R, np.ones((d.m, d.m), dtype=bool), d.nbr_ptr, d.nbr_idx, d.edge_loss, 0, 20)
    assert R[1, 4] == 21


def test_every_teammate_drops_the_faulty_robot_at_one_step():
    """The paper scenario and a lossy ring with the grace strategy: every observer that
    drops the faulty robot drops it at one step (in the paper's, the earliest isolation
    plus Delta_d_max), though their isolations came at different steps."""
    for data in (base_dict(), lossy_grace_dict()):
        res = swarmftc.simulate(scenario_from_dict(data))
        s = res.summary()
        drops = {r["time"] for r in s["resizes"] if r["robot"] == 2}
        isolations = {e["time"] for e in s["detections"] if e["robot"] == 2}
        assert len(drops) == 1 and len(isolations) > 1, s["resizes"]
        if data.get("recovery", {}).get("strategy", "exclude") == "exclude":
            assert abs(drops.pop() - (min(isolations) + res.design.delay_steps *
                                      res.design.dt)) < 1e-9


def _oracle_excess(lap_old, lap_new, keep, ko, dt, std, steps):
    """E_t[i, k], t < steps: the variance the switch carries over, straight from its
    definition (dense matrices, scipy's Lyapunov solver)."""
    from scipy.linalg import solve_discrete_lyapunov

    from swarmftc.core.errordynamics import a_matrix

    m = lap_new.shape[0]
    out = np.zeros((steps, m, m))
    for k in range(m):
        ko_ = int(keep[k])
        f_old = np.eye(len(lap_old)) - dt * ko * a_matrix(lap_old, ko_)
        q_old = np.zeros_like(f_old)
        q_old[ko_, ko_] = (dt * ko * std) ** 2
        a = a_matrix(lap_new, k)
        f = np.eye(m) - dt * ko * a
        q = np.zeros_like(f)
        q[k, k] = (dt * ko * std) ** 2
        p = solve_discrete_lyapunov(f_old, q_old)[np.ix_(keep, keep)]
        p_inf = solve_discrete_lyapunov(f, q)
        for t in range(steps):
            out[t, :, k] = np.diag(a @ (p - p_inf) @ a.T)
            p = f @ p @ f.T + q
    return out


def _sub_laplacian(edges: list[tuple[int, int]], live: np.ndarray) -> np.ndarray:
    """The Laplacian of the live robots' subgraph (``(j, i)``: i hears j)."""
    pos = np.flatnonzero(live)
    at = {int(p): q for q, p in enumerate(pos)}
    lap = np.zeros((len(pos), len(pos)))
    for j, i in set(edges):
        if j in at and i in at:
            lap[at[i], at[j]] -= 1.0
            lap[at[i], at[i]] += 1.0
    return lap


def _strongly_connected(lap: np.ndarray) -> bool:
    reach = (np.abs(lap) > 0) | np.eye(len(lap), dtype=bool)
    for _ in range(len(lap)):
        reach = reach | ((reach.astype(int) @ reach.astype(int)) > 0)
    return bool(reach.all())


@settings(deadline=None, max_examples=40)
@given(m=st.integers(3, 7), gone=st.integers(0, 6),
       extra=st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), max_size=10),
       ko=st.sampled_from([2.0, 5.0, 10.0]))
@example(m=4, gone=2, extra=[(0, 2), (1, 0), (1, 3)], ko=2.0)
def test_what_a_switch_carries_over_is_its_definition_on_any_graph(m, gone, extra, ko):
    """``transition_excess`` (a compiled scan through the graph) against its definition
    (dense matrices, scipy's Lyapunov solver: ``_oracle_excess``) on directed graphs a
    ring and random edges make, any robot dropped, over a horizon well past the switch's
    settling: the largest carried-over variance, to within the ``rtol`` of the new
    variance that the settling allows; and the settling itself, the step after the last
    at which a residual's excess is over ``rtol`` of its new variance (to one step:
    rounding at the boundary). An excess can pass under that and rise again: the scan
    stopped at the first step where a robot's were all under it until 2026-12-24, and in
    the example (found by hypothesis) took robot 0's largest excess on observer 2 as
    1.8e-11 m^2 instead of 7.1e-10 (2 % of its new variance; that roster's thresholds 1 %
    too low)."""
    from hypothesis import assume

    from swarmftc.core.errordynamics import residual_variance, transition_excess

    gone %= m
    edges = [(j, (j + 1) % m) for j in range(m)] + [(j % m, i % m) for j, i in extra
                                                    if j % m != i % m]
    live = np.arange(m) != gone
    lap_old, lap_new = _sub_laplacian(edges, np.ones(m, bool)), _sub_laplacian(edges, live)
    assume(_strongly_connected(lap_new))
    dt, std, rtol = 0.01, 0.01, 1e-3
    assume(dt * ko * (lap_old.diagonal().max() + 1.0) <= 1.0)
    keep = np.flatnonzero(live)
    excess, settle = transition_excess(lap_old, lap_new, keep, ko, dt, std, rtol=rtol)
    series = _oracle_excess(lap_old, lap_new, keep, ko, dt, std, 3 * settle + 2000)
    steady = residual_variance(lap_new, ko, dt, std)
    limit = rtol * steady
    want = np.maximum(series.max(axis=0), 0.0)
    assert np.all(excess <= want + 1e-9 * steady.max())
    assert np.all(excess >= want - limit - 1e-9 * steady.max())
    over = np.flatnonzero(np.any(np.abs(series) > limit, axis=(1, 2)))
    want_settle = int(over[-1]) + 1 if len(over) else 0
    assert abs(settle - want_settle) <= 1


def test_the_thresholds_of_the_switch_follow_its_exact_variance():
    """When the team drops robot 2 at one step, the residuals' variance right after the
    switch is the new roster's stationary one plus what the old roster's error carries over
    (``errordynamics.transition_excess``), checked three ways: against its definition, by
    400 simulated trials (Monte Carlo, over the 50 periods after each trial's switch), and
    against the old roster's variance, which the switch does not carry over where the
    residual's graph changed (before, observers held the old thresholds, up to 2.7 times
    the new ones, for 14 s)."""
    from swarmftc import Trial, simulate_batch
    from swarmftc.core.errordynamics import transition_excess

    data = base_dict(fdi={"thresholds": "statistical", "max_detection_delay": 1.0},
                     sim={"duration": 24.0, "dt": 0.01, "seed": 1})
    sc = scenario_from_dict(data)
    d = TeamDesign(sc)
    old, new = d.analysis(frozenset()), d.analysis(frozenset({1}))
    keep = np.array([0, 2, 3, 4])
    std = sc.noise.std
    excess, settle = transition_excess(old["lap"], new["lap"], keep, d.ko, d.dt, std)
    series = _oracle_excess(old["lap"], new["lap"], keep, d.ko, d.dt, std, settle + 50)
    # the largest carried-over variance, to within what is left once it has settled
    tol = 1e-3 * new["variance"]
    assert np.all(np.abs(excess - np.maximum(series.max(axis=0), 0.0)) <= tol)
    assert np.all(np.abs(series[settle + 1:]) <= tol)
    results = simulate_batch(sc, [Trial(seed=s) for s in range(400)])
    window = 50
    got = np.zeros((4, 4))
    for res in results:
        at = {round(r["time"] / d.dt) for r in res.summary()["resizes"]}
        assert len(at) == 1   # the agreed step
        s0 = at.pop()
        r = res.r_norm[s0:s0 + window][:, keep][:, :, keep]   # [t, observer, robot]
        got += (r ** 2).mean(axis=0) / 2.0   # per axis
    got /= len(results)
    want = (new["variance"] + series[:window]).mean(axis=0)
    np.testing.assert_allclose(got, want, rtol=0.1)   # measured: within 5 %
    ratio = old["variance"][np.ix_(keep, keep)] / new["variance"]
    big = np.unravel_index(np.argmax(ratio), ratio.shape)
    assert ratio[big] > 5 and got[big] < 0.5 * old["variance"][keep[big[0]], keep[big[1]]]
