"""The robots' physics as the simulators see it: start positions, noise and fault effects.

Randomness comes from one ``numpy.random.Generator`` seeded by ``sim.seed``: first the
start offsets, then measurement noise in chunks of :data:`CHUNK` steps (the stream is the
same however it is cut). Lost messages are a hash of the same seed (no stream). Every
backend draws through :class:`PlantInputs`, so the same scenario and seed give the same
noise and the same lost messages everywhere.
"""

from __future__ import annotations

import numpy as np

from ..design import TeamDesign
from ..faults import fault_effect

CHUNK = 2048


class PlantInputs:
    """Per-step exogenous inputs of the plant, produced chunk by chunk."""

    def __init__(self, design: TeamDesign, *, seed: int | None = None, faults=None):
        """``seed`` (default ``sim.seed``) seeds the noise, the start offsets and which
        messages the links lose (:mod:`swarmftc.core.links`); ``faults`` (default the
        scenario's) are this trial's faults."""
        self.design = design
        self.seed = design.scenario.sim.seed if seed is None else int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.faults = list(design.scenario.faults if faults is None else faults)
        self.fault_positions = [design.topology.position(f.robot) for f in self.faults]
        self.x0 = design.initial_positions(self.rng)
        self.std = design.scenario.noise.std

    def steps(self):
        """Every step in order: ``(step, noise (m, n), gain (m,), bias (m, n))``."""
        total = self.design.n_steps + 1
        for first in range(0, total, CHUNK):
            noise, gain, bias = self.chunk(first, min(CHUNK, total - first))
            for j in range(len(noise)):
                yield first + j, noise[j], gain[j], bias[j]

    def chunk(self, first: int, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise (K, m, n) in m, fault gain (K, m) and bias (K, m, n) in m/s for steps
        ``first .. first+count-1``. Must be called for consecutive chunks."""
        d = self.design
        out = (np.empty((count, d.m, d.dim)), np.empty((count, d.m)),
               np.empty((count, d.m, d.dim)))
        self.chunk_into(first, *out)
        return out

    def chunk_into(self, first: int, noise: np.ndarray, gain: np.ndarray,
                   bias: np.ndarray) -> None:
        """:meth:`chunk` of ``len(noise)`` steps written into C-contiguous ``noise``
        (K, m, n), ``gain`` (K, m) and ``bias`` (K, m, n): the same numbers, no copy."""
        d = self.design
        self.rng.standard_normal(out=noise)
        noise *= self.std
        steps = np.arange(first, first + len(noise))
        gain[...], bias[...] = fault_effect(self.faults, self.fault_positions, steps, d.dt,
                                            d.m, d.dim)
