"""What the env needs from the scene besides the plant: arm-to-scene clearance and a renderer."""
from __future__ import annotations

import warnings

import mujoco
import numpy as np

from ppc_gym.plant import Plant

RENDER_CAMERA = "render"


class Clearance:
    """Smallest arm-to-scene distance of the plant's current state, from the FCL collision world of
    the planner and the run results (one definition of clearance), or from MuJoCo's own distances
    where the scene has geoms FCL's world does not model (meshes, height fields). None for a scene
    without obstacles."""

    def __init__(self, plant: Plant, model_file):
        from ppc_gym.planning.collision import CollisionWorld, UnsupportedGeom

        self.plant = plant
        try:
            self.world = CollisionWorld(model_file, plant.joint_names)
        except UnsupportedGeom as exc:  # meshes, height fields: MuJoCo's own distances model them
            self.world = _mujoco_world(model_file, plant.joint_names, exc)
        except ValueError as exc:  # a model with nothing but the arm
            if "no obstacles" not in str(exc):
                raise
            self.world = None

    def min_distance(self) -> float | None:
        if self.world is None:
            return None
        p = self.plant
        return self.world.min_distance(p.data.qpos[p.qpos_adr])


def _mujoco_world(model_file, joints, reason: Exception):
    """The MuJoCo-distance world (mj_geomDistance: meshes as their convex hulls, height fields), or
    None with a warning where it is not available: a run needs no clearance, so it does not fail."""
    from ppc_gym.planning.mj_collision import MujocoCollisionWorld

    try:
        return MujocoCollisionWorld(model_file, joints)
    except (RuntimeError, ValueError) as exc:
        warnings.warn(f"min_clearance_m is None for this scene: {reason} ({exc})", UserWarning, stacklevel=4)
        return None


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
