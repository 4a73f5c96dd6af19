"""Differential-drive robots in a physics engine (MuJoCo): chassis, two velocity-driven
wheels and two frictionless casters on a floor, stepped in sub-steps of each period.

Each robot is a free body (a cylinder chassis) whose wheel axle sits at height ``r``, with
two hinge wheels of radius ``r`` at ``+-l/2`` along the axle, each driven by a velocity
actuator (torque ``kv (command - speed)``), and a caster sphere at the front and the back
whose contacts carry no friction. Every period the robot turns the control point's
velocity ``u`` (with the fault effects on it, ``gain u + bias``) into wheel speeds through
the near-identity map at its current heading (MATH.md, "Unicycles"), clips each at
``max_wheel_speed``, applies its wheel faults (``gain * command + bias``) and the engine
integrates ``SUBSTEPS`` sub-steps of ``dt / SUBSTEPS`` (``implicitfast``: a stiff actuator
is stable). The controlled point is ``d`` ahead of the axle along the chassis' heading.

The engine's robots are not the kinematic model: the wheels take time to reach their
speed, roll with some slip, and the body pitches on its casters. What the scheme measures
is the true control point, so that mismatch reaches the residuals (``swarmftc calibrate``
measures it). Deterministic: the same inputs give the same bits.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit

from ..core.records import wheel_geometry
from .base import Plant
from .unicycle import start_headings

# headless rendering (the physics view of --animate): MuJoCo reads this when first imported;
# a user's own setting wins, and without libEGL only rendering is unavailable
os.environ.setdefault("MUJOCO_GL", "egl")

SUBSTEPS = 5            # engine steps per control period
WHEEL_KV = 0.02         # N m s / rad: the wheel actuators' velocity gain
CHASSIS_MASS = 0.2      # kg
WHEEL_MASS = 0.01       # kg
CASTER_RADIUS = 0.006   # m
SOLREF = "0.004 1"      # contacts' time constant (s) and damping ratio: 2 sub-steps (the
                        # default 0.02 s lets a wheel slip for about 20 ms after each change)


def robot_xml(name: str, geometry: np.ndarray, w_max: float) -> tuple[str, str]:
    """One robot's MJCF body (a chassis with a free joint) and its two actuators."""
    r, base = geometry[1], geometry[2]
    half = 0.5 * base
    body = min(half - 0.006, 0.06)        # chassis radius, inside the wheels
    caster_x = 0.75 * body
    caster_z = CASTER_RADIUS - r          # caster bottoms on the floor with the wheels
    # a wheel touches the floor in one point: a sphere of its radius (a thin wheel)
    wheel = (f'<geom type="sphere" size="{r}" mass="{WHEEL_MASS}" friction="1.2 0.01 0.001" '
             f'condim="3" solref="{SOLREF}"/>')
    caster = (f'<geom type="sphere" size="{CASTER_RADIUS}" mass="0.001" condim="1" '
              f'priority="1" friction="0 0 0"')
    return (
        f'<body name="{name}" pos="0 0 {r}">'
        f'<freejoint name="{name}_free"/>'
        f'<geom type="cylinder" size="{body} 0.012" pos="0 0 0.014" mass="{CHASSIS_MASS}"/>'
        f'{caster} pos="{caster_x} 0 {caster_z}"/>'
        f'{caster} pos="{-caster_x} 0 {caster_z}"/>'
        f'<body name="{name}_left" pos="0 {half} 0"><joint name="{name}_L" type="hinge" '
        f'axis="0 1 0" damping="0"/>{wheel}</body>'
        f'<body name="{name}_right" pos="0 {-half} 0"><joint name="{name}_R" type="hinge" '
        f'axis="0 1 0" damping="0"/>{wheel}</body>'
        f'</body>',
        # hinge axis +y: a positive joint speed rolls the wheel forward (+x)
        f'<velocity joint="{name}_L" kv="{WHEEL_KV}" ctrllimited="true" '
        f'ctrlrange="{-w_max} {w_max}"/>'
        f'<velocity joint="{name}_R" kv="{WHEEL_KV}" ctrllimited="true" '
        f'ctrlrange="{-w_max} {w_max}"/>')


def team_xml(m: int, geometry: np.ndarray, dt: float) -> str:
    """The MJCF model of one trial's m robots on a floor."""
    w_max = geometry[3]
    bodies, actuators = zip(*(robot_xml(f"r{i}", geometry, w_max) for i in range(m)))
    return (
        f'<mujoco model="swarmftc">'
        f'<option timestep="{dt / SUBSTEPS!r}" integrator="implicitfast"/>'
        f'<worldbody><geom name="floor" type="plane" size="0 0 1" friction="1 0.01 0.001" '
        f'solref="{SOLREF}"/>'
        f'{"".join(bodies)}</worldbody>'
        f'<actuator>{"".join(actuators)}</actuator>'
        f'</mujoco>')


class MujocoUnicycle(Plant):
    """B trials of m differential-drive robots in MuJoCo, one ``MjData`` per trial of one
    shared model. ``positions`` (B, m, 2) m: the control points; ``heading`` (B, m) rad;
    ``clipped`` (B, m): periods with a wheel command clipped. Stepped from Python after
    every period (:class:`~swarmftc.plants.base.Plant`)."""

    def __init__(self, design, x0: np.ndarray, seeds=None):
        import mujoco

        super().__init__(design, x0, seeds)
        self._mj = mujoco
        x0 = np.asarray(x0, dtype=float)
        b, m = x0.shape[:2]
        self.geometry = wheel_geometry(design.scenario.robot)
        self.model = mujoco.MjModel.from_xml_string(team_xml(m, self.geometry, self.dt))
        self.data = [mujoco.MjData(self.model) for _ in range(b)]
        self.heading = start_headings(design, b, seeds)
        self.clipped = np.zeros((b, m), dtype=np.int64)
        self._x = np.empty((b, m, 2))
        self._all = np.ones((b, m), dtype=np.bool_)
        self._healthy = (np.ones((b, m, 2)), np.zeros((b, m, 2)))
        d, r = self.geometry[0], self.geometry[1]
        for t, data in enumerate(self.data):
            q = data.qpos.reshape(m, 9)   # per robot: free joint (7), left, right hinge
            th = self.heading[t]
            q[:, 0] = x0[t, :, 0] - d * np.cos(th)
            q[:, 1] = x0[t, :, 1] - d * np.sin(th)
            q[:, 2] = r
            q[:, 3], q[:, 4], q[:, 5], q[:, 6] = np.cos(th / 2), 0.0, 0.0, np.sin(th / 2)
            q[:, 7:] = 0.0
            mujoco.mj_forward(self.model, data)
            self._read(t)

    def _read(self, t: int) -> None:
        """Trial t's headings and control points from its engine state."""
        control_points(self.data[t].qpos, self.geometry, self._x[t], self.heading[t])

    @property
    def positions(self) -> np.ndarray:
        return self._x

    def step(self, u, gain, bias, active=None, wheels=None) -> None:
        """:meth:`Plant.step`; ``wheels``: the wheel faults' gain and bias (B, m, 2) each
        (None: healthy). A robot not ``active`` gets zero wheel commands this period (the
        engine steps every robot of a trial together)."""
        mj = self._mj
        u = np.ascontiguousarray(u, dtype=float)
        gain = np.ascontiguousarray(gain, dtype=float)
        bias = np.ascontiguousarray(bias, dtype=float)
        wg, wb = self._healthy if wheels is None else wheels
        act = self._all if active is None else active
        for t, data in enumerate(self.data):
            wheel_commands(u[t], gain[t], bias[t], wg[t], wb[t], act[t], self.heading[t],
                           self.geometry, data.ctrl, self.clipped[t])
            mj.mj_step(self.model, data, nstep=SUBSTEPS)
            self._read(t)


@njit(cache=True)
def wheel_commands(u, gain, bias, wheel_gain, wheel_bias, active, heading, geometry, ctrl,
                   clipped):  # pragma: no cover - compiled
    """One trial's wheel speed commands into ``ctrl`` (2 m,) rad/s, (left, right) per
    robot: the control points' applied velocities ``gain u + bias`` (u, bias (m, 2) m/s,
    gain (m,)) through the near-identity map at ``heading`` (m,) rad, each clipped at the
    max wheel speed (``clipped`` (m,) counts), then the wheel faults (wheel_gain,
    wheel_bias (m, 2)); zero for robots not ``active``."""
    d, r, base, w_max = geometry[0], geometry[1], geometry[2], geometry[3]
    for i in range(u.shape[0]):
        if not active[i]:
            ctrl[2 * i] = 0.0
            ctrl[2 * i + 1] = 0.0
            continue
        ux = gain[i] * u[i, 0] + bias[i, 0]
        uy = gain[i] * u[i, 1] + bias[i, 1]
        c, s = math.cos(heading[i]), math.sin(heading[i])
        v = c * ux + s * uy
        w = (-s * ux + c * uy) / d
        left = (v - 0.5 * base * w) / r
        right = (v + 0.5 * base * w) / r
        if abs(left) > w_max or abs(right) > w_max:
            clipped[i] += 1
        left = min(max(left, -w_max), w_max)
        right = min(max(right, -w_max), w_max)
        ctrl[2 * i] = left * wheel_gain[i, 0] + wheel_bias[i, 0]
        ctrl[2 * i + 1] = right * wheel_gain[i, 1] + wheel_bias[i, 1]


@njit(cache=True)
def control_points(qpos, geometry, x, heading):  # pragma: no cover - compiled
    """Each robot's heading (m,) rad (the chassis' yaw) and control point x (m, 2) m,
    ``d`` ahead of its axle, from an engine state ``qpos`` (9 m,): per robot its free
    joint (position, quaternion w x y z) and two wheel angles."""
    d = geometry[0]
    for i in range(x.shape[0]):
        q = 9 * i
        w, qx, qy, qz = qpos[q + 3], qpos[q + 4], qpos[q + 5], qpos[q + 6]
        th = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        heading[i] = th
        x[i, 0] = qpos[q] + d * math.cos(th)
        x[i, 1] = qpos[q + 1] + d * math.sin(th)


def physics_available() -> bool:
    """True if the ``mujoco`` package can be imported."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


__all__ = ["SUBSTEPS", "MujocoUnicycle", "physics_available", "team_xml"]
