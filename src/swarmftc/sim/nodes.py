"""Backend that steps one :class:`~swarmftc.robot.RobotNode` per robot.

Each period every node gets its measurement and the latest message of each in-neighbour
(the ones sent after the previous period, less those its links lose), exactly what the
distributed runtime delivers with a lock-step clock. Slow (Python per robot), and the
reference the vectorised simulator is held to.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.links import delivered
from ..design import TeamDesign
from ..plants import make_plant
from ..robot import RobotNode
from .plant import CHUNK, PlantInputs, ProximitySensor
from .recorder import Recorder
from .result import Result


def simulate_nodes(design: TeamDesign, progress: Callable[[int, int], None] | None = None,
                   inputs: PlantInputs | None = None, plant=None) -> Result:
    """Run the scenario of ``design`` as one :class:`RobotNode` per robot (``plant``: the
    robot model, :func:`~swarmftc.plants.plant_factory`)."""
    sc = design.scenario
    m, n = design.m, design.dim
    inputs = inputs if inputs is not None else PlantInputs(design)
    nodes = [RobotNode(design, rid) for rid in design.ids]
    bodies = make_plant(design, inputs.x0, plant, [inputs.seed])
    x = bodies.positions[0]
    outbox = {node.id: node.message(-1) for node in nodes}
    rec = Recorder(design.n_steps, sc.sim.record_every, m, n, sc.sim.estimates_recorded(m),
                   headings=hasattr(bodies, "heading"),
                   columns=sc.sim.residual_columns(m, design.fault_positions),
                   statistics=design.detectors.active)
    row_of = {int(s): r for r, s in enumerate(rec.steps)}
    isolations, resizes = [], []
    u = np.zeros((m, n))
    pos = design.topology.position
    loss = design.link_loss
    total = design.n_steps + 1
    sensing = sc.safety is not None
    sensor = ProximitySensor(design, x)   # every robot senses every other, by ID
    for s, noise, gain, bias in inputs.steps():
        meas = x + noise
        near = sensor.read(x) if sensing else None
        outs = []
        for p, node in enumerate(nodes):
            inbox = {rid: outbox[rid] for rid in node.in_neighbours
                     if delivered(inputs.seed, pos(rid), p, s, loss[p, pos(rid)])}
            outs.append(node.step(s, meas[p], inbox, proximity=near))
        for p, out in enumerate(outs):
            u[p] = out.command
            resizes += [(s, p, design.topology.position(l)) for l in out.resized]
        for p, out in enumerate(outs):
            isolations += [(s, p, design.topology.position(l), 0) for l in out.isolated]
            isolations += [(s, p, design.topology.position(l), 1) for l in out.recovered]
        r = row_of.get(s)
        if r is not None:
            rec.x[r] = x
            if len(rec.heading):
                rec.heading[r] = bodies.heading[0]
            rec.u[r] = u
            for p, out in enumerate(outs):
                rec.r_norm[r, p] = out.residual_norm[rec.columns]
                rec.mu[r, p] = out.threshold[rec.columns]
                if len(rec.stat):
                    rec.stat[r, p] = out.statistic[rec.columns]
                    rec.stat_limit[r, p] = out.statistic_limit[rec.columns]
                err = np.linalg.norm(out.estimate - x, axis=1)
                rec.est_err[r, p] = np.nanmax(err)
                if len(rec.xh):
                    rec.xh[r, p] = out.estimate
        bodies.step(u[None], gain[None], bias[None], **inputs.wheels_at(s))
        x = bodies.positions[0]
        outbox = {out.message.sender: out.message for out in outs}
        if progress is not None and (s % CHUNK == 0 or s == total - 1):
            progress(s + 1, total)
    clipped = getattr(bodies, "clipped", None)
    return Result.from_run(design, rec, isolations, resizes, backend="nodes",
                           clipped=None if clipped is None else clipped[0],
                           avoidance=[node.avoidance for node in nodes] if sensing else None)
