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
