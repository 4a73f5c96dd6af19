"""The safety filter (barrier certificates, MATH.md): its closed-form QP held to a
maintained solver, and the constraints it builds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmftc
from conftest import ROOT, base_dict
from swarmftc.core.safety import project_halfplanes, safe_command
from swarmftc.errors import ScenarioError

qpsolvers = pytest.importorskip("qpsolvers")


def _solver(u0, a, b):
    """The same QP by Clarabel: min ||u - u0||^2 s.t. a u <= b (None if infeasible)."""
    from scipy import sparse

    return qpsolvers.solve_qp(sparse.csc_matrix(2 * np.eye(2)), -2 * np.asarray(u0),
                              sparse.csc_matrix(a), b, solver="clarabel",
                              tol_feas=1e-10, tol_gap_abs=1e-10, tol_gap_rel=1e-10)


coord = st.floats(-2.0, 2.0, allow_nan=False)


@pytest.mark.filterwarnings("ignore:Clarabel")
@settings(max_examples=400, deadline=None)
@given(u0=st.tuples(coord, coord),
       rows=st.lists(st.tuples(coord, coord, st.floats(-1.0, 1.0)), min_size=1, max_size=7))
def test_projection_is_the_qp_optimum(u0, rows):
    a = np.array([r[:2] for r in rows], dtype=float)
    b = np.array([r[2] for r in rows], dtype=float)
    keep = np.linalg.norm(a, axis=1) > 1e-3
    a, b = a[keep], b[keep]
    if not len(a):
        return
    ux, uy, feasible = project_halfplanes(u0[0], u0[1], a, b, len(a))
    ref = _solver(u0, a, b)
    if ref is None:  # Clarabel finds no point: neither may the closed form (or only one
        assert not feasible or np.max(a @ [ux, uy] - b) <= 1e-9  # on a sliver's edge)
        return
    assert feasible
    assert np.max(a @ [ux, uy] - b) <= 1e-9
    d_ref = np.sum((ref - u0) ** 2)
    d = (ux - u0[0]) ** 2 + (uy - u0[1]) ** 2
    assert d == pytest.approx(d_ref, rel=1e-6, abs=1e-9)
    assert np.hypot(ux - ref[0], uy - ref[1]) <= 1e-4 * (1 + np.sqrt(d_ref))


def test_feasible_command_is_kept_bit_for_bit():
    a, b = np.array([[1.0, 0.0]]), np.array([1.0])
    assert project_halfplanes(0.3, -0.7, a, b, 1) == (0.3, -0.7, True)


def test_projection_on_one_line_and_on_a_vertex():
    a, b = np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([0.5, 0.25])
    assert project_halfplanes(1.0, 0.0, a, b, 2) == pytest.approx((0.5, 0.0, True))
    assert project_halfplanes(1.0, 1.0, a, b, 2) == pytest.approx((0.5, 0.25, True))


def _pair(xi, xj, vj=(0.0, 0.0), trusted=True):
    x = np.array([xi, xj], dtype=float)
    v = np.array([[0.0, 0.0], vj])
    return x, v, np.array([True, trusted]), np.array([True, True])


def test_trusted_pair_takes_half_the_barrier_constraint():
    # robots 0.2 m apart on the x axis, R = 0.15, gamma = 100: h = 0.0175 m^2,
    # robot 0 may approach at most at 0.5 gamma h^3 / (2 * 0.2) m/s
    x, v, trusted, present = _pair((0.0, 0.0), (0.2, 0.0))
    u = np.array([0.1, 0.05])
    ok = safe_command(0, u, x, v, trusted, present, np.array([0.15, 100.0]), np.inf, 0.01,
                      np.empty((2, 2)), np.empty(2))
    h = 0.2**2 - 0.15**2
    assert ok
    assert u == pytest.approx([0.5 * 100 * h**3 / 0.4, 0.05])


def test_untrusted_robot_is_avoided_with_its_velocity():
    # an untrusted robot closing in at 0.05 m/s: robot 0 takes the whole constraint
    x, v, trusted, present = _pair((0.0, 0.0), (0.2, 0.0), vj=(-0.05, 0.0), trusted=False)
    u = np.zeros(2)
    safe_command(0, u, x, v, trusted, present, np.array([0.15, 100.0]), np.inf, 0.01,
                 np.empty((2, 2)), np.empty(2))
    h = 0.2**2 - 0.15**2
    # -2 e . u <= gamma h^3 - 2 e . v_j, e = (-0.2, 0): 0.4 u_x <= gamma h^3 - 0.02
    assert u[0] == pytest.approx((100 * h**3 - 0.02) / 0.4)
    assert u[1] == 0.0


def test_far_robots_change_nothing_and_limit_holds():
    x, v, trusted, present = _pair((0.0, 0.0), (3.0, 0.0))
    u = np.array([0.1, 0.0])
    safe_command(0, u, x, v, trusted, present, np.array([0.15, 100.0]), 0.05, 0.01,
                 np.empty((2, 2)), np.empty(2))
    assert u.tolist() == [0.1, 0.0]  # no constraint binds: unchanged, not rescaled


def test_a_violation_is_to_be_undone_within_one_period():
    # robots 0.14 m apart, R = 0.15: h < 0, and alpha(h) = gamma h^3 + h / dt. A trusted
    # teammate asks for half of it, an untrusted one (closing at 0.05 m/s) for all of it
    h, dt = 0.14**2 - 0.15**2, 0.01
    alpha = 100 * h**3 + h / dt
    for trusted, vj, need in ((True, 0.0, 0.5 * alpha), (False, -0.05, alpha - 0.014)):
        x, v, tr, present = _pair((0.0, 0.0), (0.14, 0.0), vj=(vj, 0.0), trusted=trusted)
        u = np.zeros(2)
        safe_command(0, u, x, v, tr, present, np.array([0.15, 100.0]), np.inf, dt,
                     np.empty((2, 2)), np.empty(2))
        # -2 e . u <= b with e = (-0.14, 0): 0.28 u_x <= b
        assert u[0] == pytest.approx(need / 0.28) and u[1] == 0.0
        # h' = 2 e . (u_i - u_j): a trusted teammate mirrors the command (u_j = -u_i), an
        # untrusted one moves at v_j; either way h' = -alpha, and one period takes h from
        # below zero to -dt gamma h^3 (~ 0): the violation is undone
        u_j = -u[0] if trusted else vj
        h_dot = 2 * -0.14 * (u[0] - u_j)
        assert h + dt * h_dot == pytest.approx(-dt * 100 * h**3, abs=1e-15)


RUN_THROUGH = ROOT / "scenarios" / "unicycle_run_through.toml"


@pytest.fixture(scope="module")
def run_through():
    return swarmftc.simulate(swarmftc.load_scenario(RUN_THROUGH))


def test_run_through_keeps_every_pair_apart_without_false_alarm(run_through):
    """Robot 2's bias carries it through the formation after its exclusion: every teammate
    isolates it, no false alarm, no two robots (robot 2 included) come closer than
    min_distance - 1 mm, and the four others re-form. Without [safety] robot 2 passes
    within 0.12 m of robot 4."""
    s = run_through.summary()
    assert not s["false_alarms"], s["false_alarms"]
    assert {d["observer"] for d in s["detections"]} == {1, 3, 4, 5}
    assert all(60.0 < d["time"] <= 61.5 for d in s["detections"]), s["detections"]
    assert s["final"]["team"] == [1, 3, 4, 5] and s["final"]["formation_error"] < 0.02
    safety = s["safety"]
    assert safety["closest_any"] >= 0.15 - 1e-3 and safety["collisions"] == []
    assert safety["infeasible_periods"] == 0 and safety["filtered_periods"] > 100
    assert s["robot"]["clipped_periods"] == 0
    unsafe = swarmftc.simulate(swarmftc.load_scenario(RUN_THROUGH).replace(safety=None))
    distance, _, pair = unsafe.closest_approach(live_only=False)
    assert distance < 0.13 and pair == (1, 3)   # robots 2 and 4 by roster position


@pytest.mark.parametrize("chunk", [None, 1, 7])
def test_collisions_are_the_intervals_below_a_distance(chunk, monkeypatch):
    """Result.collisions on a run without the filter: every listed interval is below the
    distance, every sample below it is in one (brute force over all pairs); the same when
    the samples are read in chunks of 1 or 7 (runs carried across chunks)."""
    res = swarmftc.simulate(_through(False))
    if chunk is not None:
        import swarmftc.sim.result as result

        monkeypatch.setattr(result, "PAIR_VALUES", chunk * res.m * (res.m - 1) // 2)
    hits = res.collisions(0.2)
    assert hits and res.collisions() == []   # no [safety]: no default distance
    dist = np.linalg.norm(res.x[:, :, None] - res.x[:, None], axis=-1)
    below = np.zeros_like(dist, dtype=bool)
    for i, j, a, b, closest in hits:
        rows = (res.steps >= a) & (res.steps <= b)
        assert np.all(dist[rows, i, j] < 0.2)
        assert closest == pytest.approx(dist[rows, i, j].min())
        below[rows, i, j] = True
    iu = np.triu(np.ones(res.m, bool), 1)
    assert np.array_equal(below[:, iu], (dist < 0.2)[:, iu])


def _through(safety: bool):
    """Single integrators; robot 2's bias carries it towards robot 4 from t = 20 s."""
    data = base_dict(sim={"duration": 40.0}, initial={"spread": 0.05},
                     faults=[{"robot": 2, "start": 20.0, "kind": "constant",
                              "value": [-0.0588, -0.0809]}])
    data["mission"]["formation"] = {"kind": "polygon", "radius": 0.3}
    if safety:
        data["safety"] = {"min_distance": 0.15}
    return swarmftc.scenario_from_dict(data)


def test_residuals_do_not_see_the_filtered_commands():
    """x - U does not depend on the commands: with the safety filter steering the robots
    centimetres away from the unfiltered run, every residual is the same to rounding, so
    are the decisions."""
    safe, plain = swarmftc.simulate(_through(True)), swarmftc.simulate(_through(False))
    np.testing.assert_array_equal(safe.x[0], plain.x[0])
    assert np.max(np.abs(safe.x - plain.x)) > 0.02           # the filter acted
    np.testing.assert_allclose(safe.r_norm, plain.r_norm, rtol=0, atol=1e-12, equal_nan=True)
    assert safe.isolations == plain.isolations and safe.resizes == plain.resizes
    assert safe.summary()["safety"]["closest_any"] >= 0.15 - 1e-3
    assert plain.closest_approach(live_only=False)[0] < 0.14


def test_nodes_backend_equals_the_team_loops_with_safety():
    """One RobotNode per robot, each filtering its own command on its proximity reading,
    gives the team loops' run."""
    sc = _through(True)
    a, b = swarmftc.simulate(sc), swarmftc.simulate(sc, backend="nodes")
    for name in ("x", "u", "r_norm"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9,
                                   equal_nan=True, err_msg=name)
    assert a.isolations == b.isolations and a.resizes == b.resizes
    assert a.summary()["safety"] == b.summary()["safety"]


@pytest.mark.parametrize(("safety", "dim", "key"), [
    ({"min_distance": 0.4}, 2, "safety.min_distance"),   # the pentagon's side is 0.35 m
    ({"min_distance": 0.1}, 3, "safety"),                # the filter works in the plane
    ({"min_distance": 0.15, "gamma": 0.0}, 2, "safety.gamma"),
])
def test_safety_keys_are_validated(safety, dim, key):
    data = base_dict(dim=dim, safety=safety)
    if dim == 2:
        data["mission"]["formation"] = {"kind": "polygon", "radius": 0.3}
    with pytest.raises(ScenarioError) as err:
        swarmftc.scenario_from_dict(data)
    assert err.value.key == key


class _SteppedUnicycle(swarmftc.plants.Unicycle):
    compiled = False   # stepped from Python between periods, as a physics engine is


def test_python_plant_path_filters_the_same(run_through):
    """A plant stepped from Python between periods gets the same filtered commands."""
    sc = swarmftc.load_scenario(RUN_THROUGH).replace(sim={"duration": 72.0})
    inline, stepped = swarmftc.simulate(sc), swarmftc.simulate(sc, plant=_SteppedUnicycle)
    np.testing.assert_array_equal(inline.x, stepped.x)
    assert inline.summary() == stepped.summary()


def test_a_robot_faster_than_any_healthy_one_is_not_trusted():
    """Robot 1 closing in at 0.2 m/s (more than 1.1x the 0.1345 m/s command limit) is
    avoided with the whole constraint and its velocity, although robot 0 has not isolated
    it; at 0.1 m/s it is trusted with half."""
    from swarmftc.core.records import Observers, new_scratch, team_record
    from swarmftc.core.safety import CHANGED, filter_own_command
    from swarmftc.design import TeamDesign

    data = base_dict(m=2, safety={"min_distance": 0.15}, robot={"model": "unicycle"})
    data["graph"] = {"kind": "complete"}
    data["mission"]["formation"] = {"kind": "polygon", "radius": 0.3}
    design = TeamDesign(swarmftc.scenario_from_dict(data))
    team, h = team_record(design), 0.2**2 - 0.15**2
    assert team.u_max == pytest.approx(0.1345, abs=1e-4)
    # e = p_0 - p_1 = (-0.2, 0); robot 1's velocity (-speed, 0): -2 e . v_1 = -0.4 speed
    for speed, bound in [(0.2, 1e4 * h**3 - 0.4 * 0.2), (0.1, 0.5 * 1e4 * h**3)]:
        scr = new_scratch(design, 1)
        scr.sensed[0] = [[0.0, 0.0], [0.2, 0.0]]
        scr.sensed[1] = [[0.0, 0.0], [-speed, 0.0]]
        scr.present[:] = True
        obs = Observers(np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), np.zeros((1, 2, 2)),
                        np.zeros((1, 2)), np.array([[0.1, 0.0]]), np.zeros((1, 2)),
                        np.zeros((1, 2)))
        track, suspect = np.ones(2, dtype=np.bool_), np.zeros(2, dtype=np.bool_)
        assert filter_own_command(0, 0, obs, track, suspect, team, scr) == CHANGED
        # 0.4 u_x <= bound: the filtered command, and U and ui moved by the same change
        assert obs.u[0, 0] == pytest.approx(bound / 0.4)
        assert obs.U[0, 0] == pytest.approx(design.dt * (bound / 0.4 - 0.1))
        assert obs.ui[0, 0, 0] == pytest.approx(design.dt * (bound / 0.4 - 0.1))
