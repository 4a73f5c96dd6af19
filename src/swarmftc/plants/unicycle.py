"""Differential-drive robots driven through their control point (MATH.md, "Unicycles").

A robot at axle position ``c`` with heading ``th`` is controlled at the point
``p = c + d [cos th, sin th]``, ``d`` the control offset. A velocity ``u`` asked of that
point gives the inputs ``v = cos th u_x + sin th u_y`` and ``w = (-sin th u_x + cos th u_y) / d``
(the near-identity diffeomorphism), and the wheel speeds ``(v -/+ (l/2) w) / r`` (left,
right). Each wheel is clipped at ``max_wheel_speed`` on its own, which changes the direction
of the applied velocity, not only its size. The state is ``(p, th)``, integrated by explicit
Euler per period: ``p += dt (v [cos th, sin th] + d w [-sin th, cos th])``,
``th += dt w``. Unclipped, ``p' = u`` exactly, so the control point is a single integrator
and the scheme runs on it unchanged. Wheel faults (:func:`~swarmftc.faults.wheel_effect`)
change a wheel's speed after its clipping.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..core.records import wheel_geometry
from .base import Plant


@njit(cache=True, inline="always")
def advance_unicycle(p, th, ux, uy, wheel_gain, wheel_bias, geometry,
                     dt):  # pragma: no cover - compiled
    """One period of one unicycle: control point p (2,) m and heading th (1,) rad are
    updated for the control point's applied velocity (ux, uy) m/s; wheel_gain and
    wheel_bias (2,) (rad/s): the wheels' fault effects (left, right), each wheel turning at
    ``gain * command + bias`` after its command is clipped; geometry: (control offset d m,
    wheel radius r m, wheel base l m, max wheel speed rad/s). Returns True if a wheel's
    command was clipped. The one implementation of the unicycle's equations (module
    docstring): the compiled loops call it inline, :class:`Unicycle` through
    :func:`unicycle_step`."""
    d, r, base, w_max = geometry[0], geometry[1], geometry[2], geometry[3]
    c, s = math.cos(th[0]), math.sin(th[0])
    v = c * ux + s * uy
    w = (-s * ux + c * uy) / d
    left = (v - 0.5 * base * w) / r
    right = (v + 0.5 * base * w) / r
    clipped = abs(left) > w_max or abs(right) > w_max
    faulty = (wheel_gain[0] != 1.0 or wheel_gain[1] != 1.0 or wheel_bias[0] != 0.0
              or wheel_bias[1] != 0.0)
    if clipped or faulty:  # the wheels' speeds, then the motion they give
        left = min(max(left, -w_max), w_max) * wheel_gain[0] + wheel_bias[0]
        right = min(max(right, -w_max), w_max) * wheel_gain[1] + wheel_bias[1]
        v = 0.5 * r * (left + right)
        w = r * (right - left) / base
    p[0] += dt * (c * v - d * s * w)
    p[1] += dt * (s * v + d * c * w)
    th[0] += dt * w
    return clipped


@njit(cache=True, inline="always")
def unicycle_period(p, th, u, gain, bias, wheel_gain, wheel_bias, geometry, dt,
                    clipped):  # pragma: no cover - compiled
    """One period of one trial's m unicycles: p (m, 2) m, th (m,) rad and clipped (m,)
    int64 (periods with a wheel clipped) updated; u, bias (m, 2) m/s and gain (m,): the
    control points' commands and their fault effects (applied: ``gain u + bias``);
    wheel_gain, wheel_bias (m, 2): the wheels' fault effects."""
    for i in range(p.shape[0]):
        if advance_unicycle(p[i], th[i:i + 1], gain[i] * u[i, 0] + bias[i, 0],
                            gain[i] * u[i, 1] + bias[i, 1], wheel_gain[i], wheel_bias[i],
                            geometry, dt):
            clipped[i] += 1


@njit(cache=True)
def unicycle_step(p, th, u, gain, bias, wheel_gain, wheel_bias, active, geometry, dt,
                  clipped):  # pragma: no cover - compiled
    """:func:`advance_unicycle` for B x m unicycles: p (B, m, 2), th (B, m), u, bias
    (B, m, 2), gain (B, m), wheel_gain, wheel_bias (B, m, 2); only the robots ``active``
    (B, m) bool advance."""
    for b in range(p.shape[0]):
        for i in range(p.shape[1]):
            if active[b, i] and advance_unicycle(
                    p[b, i], th[b, i:i + 1], gain[b, i] * u[b, i, 0] + bias[b, i, 0],
                    gain[b, i] * u[b, i, 1] + bias[b, i, 1], wheel_gain[b, i],
                    wheel_bias[b, i], geometry, dt):
                clipped[b, i] += 1


def start_headings(design, trials: int, seeds=None) -> np.ndarray:
    """(B, m) rad: each robot's start heading, ``robot.heading``, or with ``"random"``
    uniform in [-pi, pi) from each trial's seed (a stream of its own: the start positions
    and the noise are those of the same trial on single integrators)."""
    robot, m = design.scenario.robot, design.m
    if robot.heading == "random":
        seeds = [design.scenario.sim.seed] * trials if seeds is None else list(seeds)
        return np.stack([np.random.default_rng([int(q), 1]).uniform(-np.pi, np.pi, m)
                         for q in seeds])
    return np.full((trials, m), float(robot.heading))


def clipping_free_speed(robot) -> float:
    """The largest ``||u||`` (m/s) that clips no wheel at any heading (MATH.md):
    ``r w_max / sqrt(1 + (l / 2d)^2)``."""
    ratio = robot.wheel_base / (2.0 * robot.control_offset)
    return robot.wheel_radius * robot.max_wheel_speed / math.sqrt(1.0 + ratio * ratio)


class Unicycle(Plant):
    """Kinematic differential-drive robots, B trials: control points ``x`` (B, m, 2) m,
    headings ``heading`` (B, m) rad (:func:`start_headings`), and ``clipped`` (B, m):
    periods with a wheel clipped. ``compiled``: the simulators' loops step it inline
    (:func:`unicycle_period`, with their own state arrays); this object steps it from
    Python (the plant process, the nodes backend)."""

    compiled = True
    STATE = ("x", "heading", "clipped")
    inline_model = 1   # plants.inline.UNICYCLE

    def __init__(self, design, x0: np.ndarray, seeds=None):
        super().__init__(design, x0, seeds)
        self.x = np.array(x0, dtype=float)
        b, m = self.x.shape[:2]
        self.heading = start_headings(design, b, seeds)
        self.geometry = wheel_geometry(design.scenario.robot)
        self.clipped = np.zeros((b, m), dtype=np.int64)
        self._all = np.ones((b, m), dtype=np.bool_)
        self._healthy = (np.ones((b, m, 2)), np.zeros((b, m, 2)))

    @property
    def positions(self) -> np.ndarray:
        return self.x

    @property
    def axles(self) -> np.ndarray:
        """(B, m, 2) m: the wheel axles' midpoints."""
        d = self.geometry[0]
        return self.x - d * np.stack([np.cos(self.heading), np.sin(self.heading)], axis=-1)

    def step(self, u, gain, bias, active=None, wheels=None) -> None:
        """:meth:`Plant.step`; ``wheels``: the wheels' fault effects, gain and bias
        (B, m, 2) each (:func:`~swarmftc.faults.wheel_effect`; None: healthy wheels)."""
        if wheels is None:
            wheels = self._healthy
        unicycle_step(self.x, self.heading, np.ascontiguousarray(u, dtype=float),
                      np.ascontiguousarray(gain, dtype=float),
                      np.ascontiguousarray(bias, dtype=float),
                      np.ascontiguousarray(wheels[0], dtype=float),
                      np.ascontiguousarray(wheels[1], dtype=float),
                      self._all if active is None else active, self.geometry, self.dt,
                      self.clipped)
