"""``RobotNode.step(..., decide=False)``: a period that updates the estimates but decides
nothing (what a realtime robot does when its inputs are late). Decisions resume at the
first deciding period; a grace decision that falls due meanwhile waits for it."""

from __future__ import annotations

import numpy as np

import swarmftc
from conftest import base_dict
from swarmftc.design import TeamDesign
from swarmftc.plants import integrate
from swarmftc.robot import RobotNode
from swarmftc.sim.plant import PlantInputs


def _run(data: dict, quiet: range = range(0)):
    """The team of RobotNodes stepped as ``backend="nodes"`` does, deciding nothing in the
    periods ``quiet``; returns isolations and recoveries as {(observer, robot): step}."""
    design = TeamDesign(swarmftc.scenario_from_dict(data))
    inputs = PlantInputs(design)
    nodes = [RobotNode(design, rid) for rid in design.ids]
    x = inputs.x0.copy()
    outbox = {node.id: node.message(-1) for node in nodes}
    isolated, recovered = {}, {}
    for s, noise, gain, bias in inputs.steps():
        outs = [node.step(s, x[p] + noise[p], {j: outbox[j] for j in node.in_neighbours},
                          decide=s not in quiet) for p, node in enumerate(nodes)]
        for node, out in zip(nodes, outs):
            isolated.update({(node.id, r): s for r in out.isolated})
            recovered.update({(node.id, r): s for r in out.recovered})
        integrate(x, np.array([out.command for out in outs]), gain, bias, design.dt)
        outbox = {out.message.sender: out.message for out in outs}
    return isolated, recovered


def test_deciding_every_period_is_the_nodes_backend():
    data = base_dict(sim={"duration": 24.0})
    isolated, _ = _run(data)
    res = swarmftc.simulate(swarmftc.scenario_from_dict(data), backend="nodes")
    ids = res.design.ids
    assert isolated == {(ids[i], ids[l]): s for s, i, l in res.isolations}
    assert {r for _, r in isolated} == {2}


def test_no_decision_while_quiet_then_isolation_at_once():
    data = base_dict(sim={"duration": 24.0})
    normal, _ = _run(data)
    quiet = range(2000, 2300)   # 20 s (fault start) to 23 s, past every normal isolation
    assert all(s < quiet.stop for s in normal.values())
    isolated, _ = _run(data, quiet)
    teammates = {key: s for key, s in isolated.items() if key[0] != 2}
    assert set(teammates) == {(i, 2) for i in (1, 3, 4, 5)} <= set(normal)
    assert set(teammates.values()) == {quiet.stop}


def test_grace_decision_due_while_quiet_waits_for_the_next_deciding_period():
    data = base_dict(recovery={"strategy": "grace", "grace": 5.0}, sim={"duration": 30.0})
    data["faults"][0]["end"] = 21.0   # clears well within the grace time
    normal, cleared = _run(data)
    assert cleared and set(cleared) == set(normal)
    due = sorted(cleared.values())
    quiet = range(due[0] - 10, due[-1] + 50)   # every grace decision falls inside
    isolated, late = _run(data, quiet)
    assert isolated == normal
    assert set(late) == set(cleared) and set(late.values()) == {quiet.stop}


def test_a_period_without_a_measurement_uses_none():
    """A NaN measurement is none this period (a realtime robot whose plant's message has
    not come): the own component takes only its neighbours' part of eq. 14, so a robot
    that hears nobody either keeps its own estimate of ``y`` unchanged, while its position
    estimate ``yh + ui`` still moves by its commands (eq. 12, 6)."""
    design = TeamDesign(swarmftc.scenario_from_dict(base_dict(faults=[])))
    node = RobotNode(design, 3)
    for s in range(50):   # converge a little on measurements at (0.3, -0.2)
        node.step(s, np.array([0.3, -0.2]), {})
    own = design.topology.position(3)
    y, ui = node.yh[own].copy(), node.ui[own].copy()
    out = node.step(50, np.full(2, np.nan), {})
    assert np.array_equal(node.yh[own], y)                     # no measurement term
    np.testing.assert_allclose(node.ui[own] - ui, design.dt * out.command, rtol=0, atol=1e-15)
    assert np.isfinite(out.residual_norm[own]) and out.residual_norm[own] == 0.0
    moved = node.step(51, np.array([0.3, -0.2]), {})           # measured again: it updates
    assert not np.array_equal(node.yh[own], y) and np.isfinite(moved.command).all()
