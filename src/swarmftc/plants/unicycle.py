"""Differential-drive robots driven through their control point (MATH.md, "Unicycles").

A robot at axle position ``c`` with heading ``th`` is controlled at the point
``p = c + d [cos th, sin th]``, ``d`` the control offset. A velocity ``u`` asked of that
point gives the inputs ``v = cos th u_x + sin th u_y`` and ``w = (-sin th u_x + cos th u_y) / d``
(the near-identity diffeomorphism), and the wheel speeds ``(v -/+ (l/2) w) / r`` (left,
right). Each wheel is clipped at ``max_wheel_speed`` on its own, which changes the direction
of the applied velocity, not only its size. The state is ``(p, th)``, integrated by explicit
Euler per period: ``p += dt (v [cos th, sin th] + d w [-sin th, cos th])``,
``th += dt w``. Unclipped, ``p' = u`` exactly, so the control point is a single integrator
and the scheme runs on it unchanged.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .base import Plant


@njit(cache=True)
def unicycle_step(p, th, u, gain, bias, active, geometry, dt, clipped):  # pragma: no cover
    """One period of B x m unicycles. p (B, m, 2) m and th (B, m) rad are updated; u, bias
    (B, m, 2) m/s and gain (B, m): the control point's velocity command and its fault
    effects (applied: ``gain u + bias``); active (B, m) bool: the robots that advance;
    geometry: (control offset d m, wheel radius r m, wheel base l m, max wheel speed rad/s).
    clipped (B, m) int64 counts the periods where a wheel was clipped."""
    d, r, base, w_max = geometry
    half = 0.5 * base
    for b in range(p.shape[0]):
        for i in range(p.shape[1]):
            if not active[b, i]:
                continue
            ux = gain[b, i] * u[b, i, 0] + bias[b, i, 0]
            uy = gain[b, i] * u[b, i, 1] + bias[b, i, 1]
            c, s = math.cos(th[b, i]), math.sin(th[b, i])
            v = c * ux + s * uy
            w = (-s * ux + c * uy) / d
            left = (v - half * w) / r
            right = (v + half * w) / r
            if abs(left) > w_max or abs(right) > w_max:
                clipped[b, i] += 1
                left = min(max(left, -w_max), w_max)
                right = min(max(right, -w_max), w_max)
                v = 0.5 * r * (left + right)
                w = r * (right - left) / base
            p[b, i, 0] += dt * (c * v - d * s * w)
            p[b, i, 1] += dt * (s * v + d * c * w)
            th[b, i] += dt * w


def clipping_free_speed(robot) -> float:
    """The largest ``||u||`` (m/s) that clips no wheel at any heading (MATH.md):
    ``r w_max / sqrt(1 + (l / 2d)^2)``."""
    ratio = robot.wheel_base / (2.0 * robot.control_offset)
    return robot.wheel_radius * robot.max_wheel_speed / math.sqrt(1.0 + ratio * ratio)


class Unicycle(Plant):
    """Kinematic differential-drive robots, B trials: control points ``x`` (B, m, 2) m,
    headings ``heading`` (B, m) rad, and ``clipped`` (B, m): periods with a wheel clipped.

    Start headings are ``robot.heading`` for every robot, or with ``"random"`` uniform in
    [-pi, pi), drawn from each trial's seed (a stream of its own: the start positions and
    the noise are those of the same trial on single integrators)."""

    def __init__(self, design, x0: np.ndarray, seeds=None):
        super().__init__(design, x0, seeds)
        robot = design.scenario.robot
        self.x = np.array(x0, dtype=float)
        b, m = self.x.shape[:2]
        if robot.heading == "random":
            seeds = [design.scenario.sim.seed] * b if seeds is None else list(seeds)
            self.heading = np.stack([np.random.default_rng([int(q), 1]).uniform(-np.pi, np.pi, m)
                                     for q in seeds])
        else:
            self.heading = np.full((b, m), float(robot.heading))
        self.geometry = (robot.control_offset, robot.wheel_radius, robot.wheel_base,
                         robot.max_wheel_speed)
        self.clipped = np.zeros((b, m), dtype=np.int64)
        self._all = np.ones((b, m), dtype=np.bool_)

    @property
    def positions(self) -> np.ndarray:
        return self.x

    @property
    def axles(self) -> np.ndarray:
        """(B, m, 2) m: the wheel axles' midpoints."""
        d = self.geometry[0]
        return self.x - d * np.stack([np.cos(self.heading), np.sin(self.heading)], axis=-1)

    def step(self, u, gain, bias, active=None) -> None:
        unicycle_step(self.x, self.heading, np.ascontiguousarray(u, dtype=float),
                      np.ascontiguousarray(gain, dtype=float),
                      np.ascontiguousarray(bias, dtype=float),
                      self._all if active is None else active, self.geometry, self.dt,
                      self.clipped)
