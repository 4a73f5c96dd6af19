"""What the plant is given from outside: start positions, measurement noise, fault effects.

(The plant itself, the robots' dynamics, is :mod:`swarmftc.plants`.)

Start offsets come from a ``numpy.random.Generator`` seeded by ``sim.seed``. Measurement
noise and lost messages are hashes of the same seed and the step
(:mod:`swarmftc.core.normals`, :mod:`swarmftc.core.links`): no stream, so any chunking
and any batch layout read the same numbers. Every backend draws through
:class:`PlantInputs` (or the same kernels), so the same scenario and seed give the same
noise and the same lost messages everywhere.
"""

from __future__ import annotations

import numpy as np

from ..core.normals import fill_normals
from ..design import TeamDesign
from ..faults import fault_effect, has_wheel_faults, wheel_effect

CHUNK = 2048


def proximity(ids, x: np.ndarray, vel: np.ndarray) -> dict[int, np.ndarray]:
    """What every robot's proximity sensor reads (``[safety]``): by robot ID, its position
    x (m) and velocity vel (m/s) as (2, n) (:meth:`RobotNode.step
    <swarmftc.robot.RobotNode.step>`'s ``proximity``)."""
    return {rid: np.stack([x[p], vel[p]]) for p, rid in enumerate(ids)}


class ProximitySensor:
    """Proximity readings of a team stepped one period at a time: velocities over the last
    period, ``(x - last) / dt``, as the team loops sense them
    (:func:`~swarmftc.core.safety.safety_period`); zero at the start."""

    def __init__(self, design: TeamDesign, x0: np.ndarray):
        self.ids, self.inv_dt = design.ids, 1.0 / design.dt
        self.last = np.array(x0, dtype=float)

    def read(self, x: np.ndarray) -> dict[int, np.ndarray]:
        """The reading at positions x (m, n), which become the next period's last."""
        reading = proximity(self.ids, x, (x - self.last) * self.inv_dt)
        self.last = np.array(x, dtype=float)
        return reading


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
        self.wheel_faults = has_wheel_faults(self.faults)

    def steps(self):
        """Every step in order: ``(step, noise (m, n), gain (m,), bias (m, n))``."""
        total = self.design.n_steps + 1
        for first in range(0, total, CHUNK):
            noise, gain, bias = self.chunk(first, min(CHUNK, total - first))
            for j in range(len(noise)):
                yield first + j, noise[j], gain[j], bias[j]

    def chunk(self, first: int, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise (K, m, n) in m, fault gain (K, m) and bias (K, m, n) in m/s for steps
        ``first .. first+count-1``, in any order (each step's draws depend on its index only)."""
        d = self.design
        out = (np.empty((count, d.m, d.dim)), np.empty((count, d.m)),
               np.empty((count, d.m, d.dim)))
        self.chunk_into(first, *out)
        return out

    def chunk_into(self, first: int, noise: np.ndarray, gain: np.ndarray,
                   bias: np.ndarray) -> None:
        """:meth:`chunk` of ``len(noise)`` steps written into C-contiguous ``noise``
        (K, m, n), ``gain`` (K, m) and ``bias`` (K, m, n): the same numbers, no copy."""
        fill_normals(self.seed, first, self.std, noise.reshape(len(noise), -1))
        gain[...], bias[...] = self._effects(first, len(noise))

    def effects_into(self, first: int, gain: np.ndarray, bias: np.ndarray,
                     positions: np.ndarray) -> None:
        """Fault gain (K, F) and bias (K, F, n) of ``len(gain)`` steps from ``first`` for
        the robot positions (F,) given (-1: none, gain 1 and bias 0)."""
        g, b = self._effects(first, len(gain))
        for f, p in enumerate(positions):
            gain[:, f] = g[:, p] if p >= 0 else 1.0
            bias[:, f] = b[:, p] if p >= 0 else 0.0

    def wheels_into(self, first: int, gain: np.ndarray, bias: np.ndarray) -> None:
        """A unicycle's wheel fault effects, gain (K, m, 2) and bias (K, m, 2) rad/s, of
        ``len(gain)`` steps from ``first`` (:func:`~swarmftc.faults.wheel_effect`)."""
        d = self.design
        gain[...], bias[...] = wheel_effect(self.faults, self.fault_positions,
                                            np.arange(first, first + len(gain)), d.dt, d.m)

    def wheels_at(self, step: int) -> dict:
        """``{"wheels": (gain (1, m, 2), bias (1, m, 2))}`` at ``step`` for a plant's
        :meth:`~swarmftc.plants.Plant.step` if this trial has wheel faults, else ``{}``."""
        if not self.wheel_faults:
            return {}
        d = self.design
        gain, bias = wheel_effect(self.faults, self.fault_positions, [step], d.dt, d.m)
        return {"wheels": (gain, bias)}

    def _effects(self, first: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        d = self.design
        return fault_effect(self.faults, self.fault_positions,
                            np.arange(first, first + count), d.dt, d.m, d.dim)
