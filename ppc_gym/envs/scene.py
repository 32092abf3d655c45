"""What the env needs from the scene besides the plant: arm-to-scene clearance and a renderer."""
from __future__ import annotations

import mujoco
import numpy as np

from ppc_gym.plant import Plant

RENDER_CAMERA = "render"
CLEARANCE_MAX_M = 1.0  # distances are searched up to this far; a farther scene reads as 1 m


class Clearance:
    """Smallest distance between the arm's geoms and the scene's, from MuJoCo's own geometry.

    The pairs are those MuJoCo could put in contact: compatible contype/conaffinity, not excluded
    in the MJCF, not a parent and child body (MuJoCo's parent filter). No pairs: None.
    """

    def __init__(self, plant: Plant):
        self.model, self.data = plant.model, plant.data
        self.pairs = _candidate_pairs(plant.model, plant._robot_geom)
        self._fromto = np.zeros(6)

    def min_distance(self) -> float | None:
        if not self.pairs:
            return None
        m, d = self.model, self.data
        return float(min(mujoco.mj_geomDistance(m, d, g1, g2, CLEARANCE_MAX_M, self._fromto)
                         for g1, g2 in self.pairs))


def _candidate_pairs(m: mujoco.MjModel, robot_geom: np.ndarray) -> list[tuple[int, int]]:
    excluded = {int(s) for s in m.exclude_signature}
    weld, parent_weld = m.body_weldid, m.body_weldid[m.body_parentid]
    robot = [g for g in np.flatnonzero(robot_geom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    scene = [g for g in np.flatnonzero(~robot_geom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    pairs = []
    for g1 in robot:
        for g2 in scene:
            if not (m.geom_contype[g1] & m.geom_conaffinity[g2] or m.geom_contype[g2] & m.geom_conaffinity[g1]):
                continue
            b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
            if (b1 << 16) + b2 in excluded or (b2 << 16) + b1 in excluded:
                continue
            w1, w2 = weld[b1], weld[b2]
            if w1 and w2 and (w1 == parent_weld[w2] or w2 == parent_weld[w1]):
                continue
            pairs.append((int(g1), int(g2)))
    return pairs


class _Renderer:
    """MuJoCo's offscreen renderer ("rgb_array") or passive viewer ("human"). The scene's camera
    named "render" when it has one, else a free camera framing the arm, so that any model renders."""

    def __init__(self, model, data, plant: Plant, width: int, height: int):
        self.model, self.data = model, data
        self.camera = _framing_camera(model, data, plant)
        named = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, RENDER_CAMERA)
        self._offscreen_camera = named if named >= 0 else self.camera
        self._offscreen = None
        self._viewer = None
        self._size = (int(height), int(width))

    def render(self, mode: str):
        if mode == "human":
            if self._viewer is None:
                from mujoco import viewer

                self._viewer = viewer.launch_passive(self.model, self.data)
                self._viewer.cam.lookat[:], self._viewer.cam.distance = self.camera.lookat, self.camera.distance
            self._viewer.sync()
            return None
        if self._offscreen is None:
            height, width = self._size
            self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
            self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
            self._offscreen = mujoco.Renderer(self.model, height=height, width=width)
        self._offscreen.update_scene(self.data, camera=self._offscreen_camera)
        return self._offscreen.render()

    def close(self):
        if self._offscreen is not None:
            self._offscreen.close()
        if self._viewer is not None:
            self._viewer.close()


def _framing_camera(model, data, plant: Plant) -> mujoco.MjvCamera:
    bodies = np.flatnonzero(plant._robot_bodies())
    mujoco.mj_kinematics(model, data)
    base = data.xpos[bodies[0]].copy()
    reach = float(np.linalg.norm(data.xpos[bodies] - base, axis=1).max()) + 0.1
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = base + np.array([0.0, 0.0, 0.25 * reach])
    camera.distance, camera.azimuth, camera.elevation = 2.2 * reach, 150.0, -20.0
    return camera


def make_renderer(model, data, plant: Plant, width: int, height: int) -> _Renderer:
    return _Renderer(model, data, plant, width, height)
