"""The MuJoCo view of a recorded run on the physics plant (``--animate --physics-view``):
the engine's own team model (:func:`~swarmftc.plants.physics.team_xml`) posed at each
recorded sample, rendered offscreen (``MUJOCO_GL=egl``) by a camera that follows the
desired centroid; each chassis coloured by its robot's state.

Posed from what the run records (each robot's control point and heading): the chassis
and its wheels sit where they were, the wheels' spin angles are not recorded (drawn at
zero) and the floor contact is not re-solved.
"""

from __future__ import annotations

import os

import numpy as np

from ..core.records import wheel_geometry
from ..extras import import_from

os.environ.setdefault("MUJOCO_GL", "egl")   # headless; read when mujoco is first imported

RGBA = {"healthy": (0.12, 0.47, 0.71, 1.0), "faulty": (0.84, 0.15, 0.16, 1.0),
        "excluded": (0.6, 0.6, 0.6, 1.0)}


class PhysicsView:
    """Renders ``result`` (a run with ``robot.plant = "mujoco"``) at ``size`` (w, h) px."""

    def __init__(self, result, size: tuple[int, int]):
        mujoco = import_from("physics", "mujoco", "--physics-view")
        from ..plants.physics import team_xml

        d = result.design
        if d.scenario.robot.plant != "mujoco":
            from ..errors import ScenarioError

            raise ScenarioError("<command line>", "--physics-view", True,
                                "a scenario with robot.plant = 'mujoco'",
                                f"{d.scenario.source} has robot.plant = "
                                f"'{d.scenario.robot.plant}'")
        self._mj, self.result = mujoco, result
        self.geometry = wheel_geometry(d.scenario.robot)
        self.model = mujoco.MjModel.from_xml_string(team_xml(d.m, self.geometry, d.dt))
        self.data = mujoco.MjData(self.model)
        self.chassis = [int(self.model.body_geomadr[self.model.body(f"r{p}").id])
                        for p in range(d.m)]
        self.model.vis.headlight.ambient[:] = 0.45   # the plant's model has no lights
        self.model.vis.headlight.diffuse[:] = 0.6
        w, h = size
        self.model.vis.global_.offwidth = max(w, self.model.vis.global_.offwidth)
        self.model.vis.global_.offheight = max(h, self.model.vis.global_.offheight)
        try:
            self.renderer = mujoco.Renderer(self.model, height=h, width=w)
        except Exception as exc:   # no offscreen GL context (mujoco.FatalError, ...)
            from ..errors import ScenarioError

            raise ScenarioError("<command line>", "--physics-view", True,
                                "an offscreen OpenGL context: MUJOCO_GL=egl set before "
                                "mujoco is first imported, and libEGL (Debian: libegl1)",
                                str(exc).splitlines()[0]) from None
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        offsets = d.plan(frozenset()).offsets
        extent = float(np.max(np.linalg.norm(offsets, axis=1))) if len(offsets) else 0.3
        self.camera.distance = max(4.0 * extent, 0.8)
        self.camera.elevation = -55.0
        self.camera.azimuth = 90.0
        self.heading = (result.heading if result.heading is not None
                        else np.zeros(result.x.shape[:2]))

    def render(self, row: int, states: list[str]) -> np.ndarray:
        """The engine's picture (h, w, 3) uint8 of recorded sample ``row``."""
        mj, r = self._mj, self.result
        dist, radius = self.geometry[0], self.geometry[1]
        q = self.data.qpos.reshape(r.m, 9)
        th = self.heading[row]
        q[:, 0] = r.x[row, :, 0] - dist * np.cos(th)
        q[:, 1] = r.x[row, :, 1] - dist * np.sin(th)
        q[:, 2] = radius
        q[:, 3], q[:, 4], q[:, 5], q[:, 6] = np.cos(th / 2), 0.0, 0.0, np.sin(th / 2)
        q[:, 7:] = 0.0
        for p, s in enumerate(states):
            self.model.geom_rgba[self.chassis[p]] = RGBA[s]
        mj.mj_kinematics(self.model, self.data)
        cen = r.design.centroid[r.steps[row]]
        self.camera.lookat[:] = (float(cen[0]), float(cen[1]) if len(cen) > 1 else 0.0, 0.0)
        self.renderer.update_scene(self.data, self.camera)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


__all__ = ["PhysicsView"]
