"""Obstacles from a point cloud (the paper's Kinect-to-octree path): the scene's depth camera is
rendered headless, the pixels that see obstacles are back-projected to world points, and the
points become FCL obstacles, either an fcl.OcTree (via octomap) or occupied voxels as boxes."""

from __future__ import annotations

import fcl
import mujoco
import numpy as np

from ppc_gym.planning.collision import CollisionWorld
from ppc_gym.plant.model import load_model, robot_bodies
from ppc_gym.plant.render import offscreen_renderer


def depth_points(
    scene, joints, q=None, camera: str = "depth", width: int = 320, height: int = 240, max_depth: float = 4.0
) -> np.ndarray:
    """World points (N, 3) seen by `camera` on obstacle geoms, with the arm at q (default: all
    joints at 0). Pixels on the arm and on planes (the floor) are dropped."""
    model = load_model(scene)
    data = mujoco.MjData(model)
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cam < 0:
        raise ValueError(f"scene has no camera named {camera!r}")
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints]
    if q is not None:
        data.qpos[model.jnt_qposadr[jids]] = q
    mujoco.mj_forward(model, data)
    renderer = offscreen_renderer(model, height, width)
    renderer.update_scene(data, camera=cam)
    renderer.enable_depth_rendering()
    depth = renderer.render().copy()
    renderer.disable_depth_rendering()
    renderer.enable_segmentation_rendering()
    seg = renderer.render().copy()
    renderer.close()
    arm = robot_bodies(model, jids)[model.geom_bodyid]
    geom = seg[..., 0]
    is_geom = seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM
    keep = is_geom & (geom >= 0) & (depth < max_depth)
    # a robot's self-filter drops the arm; ground-plane removal drops the floor
    keep[keep] &= ~arm[geom[keep]] & (model.geom_type[geom[keep]] != mujoco.mjtGeom.mjGEOM_PLANE)
    return _back_project(model, data, cam, depth, keep)


def _back_project(model, data, cam, depth, mask) -> np.ndarray:
    """Pixels to world points: MuJoCo cameras look along -z with y up; fovy is vertical."""
    h, w = depth.shape
    f = 0.5 * h / np.tan(np.radians(model.cam_fovy[cam]) / 2)
    v, u = np.nonzero(mask)
    z = depth[v, u]
    local = np.stack([(u + 0.5 - w / 2) / f * z, -(v + 0.5 - h / 2) / f * z, -z], axis=1)
    R = data.cam_xmat[cam].reshape(3, 3)
    return data.cam_xpos[cam] + local @ R.T


def voxel_centres(points: np.ndarray, resolution: float) -> np.ndarray:
    """Centres of the voxels (edge `resolution`) that contain at least one point."""
    keys = np.unique(np.floor(np.asarray(points) / resolution).astype(np.int64), axis=0)
    return (keys + 0.5) * resolution


def box_obstacles(points, resolution: float) -> list:
    """Occupied voxels as FCL boxes (the simple, exact-per-voxel fallback)."""
    shape = fcl.Box(resolution, resolution, resolution)  # one shape, shared by every voxel
    return [(f"voxel{i}", shape, fcl.Transform(np.eye(3), c)) for i, c in enumerate(voxel_centres(points, resolution))]


def octree_obstacle(points, resolution: float) -> list:
    """One fcl.OcTree from the points (octomap's binary stream, passed as signed chars)."""
    import octomap

    tree = octomap.OcTree(resolution)
    # mark the occupied voxels directly: insertPointCloud would also ray-cast free space from
    # `origin` and clear voxels that other rays hit (it needs the true sensor origin)
    tree.updateNodes(voxel_centres(points, resolution), True)
    tree.updateInnerOccupancy()
    data = tree.writeBinary()
    signed = np.frombuffer(data, dtype=np.int8).tolist()  # python-fcl converts to vector<char>
    return [("octree", fcl.OcTree(resolution, data=signed), fcl.Transform())]


def point_cloud_world(
    scene, joints, points, resolution: float = 0.02, kind: str = "boxes", margin: float = 0.0
) -> CollisionWorld:
    """A CollisionWorld whose obstacles come from the point cloud (kind: boxes or octree)."""
    if kind == "boxes":
        obstacles = box_obstacles(points, resolution)
    elif kind == "octree":
        obstacles = octree_obstacle(points, resolution)
    else:
        raise ValueError(f"point-cloud obstacles are 'boxes' or 'octree', got {kind!r}")
    if len(points) == 0:
        raise ValueError("the point cloud is empty: does the camera see the obstacles?")
    return CollisionWorld(scene, joints, obstacles=obstacles, margin=margin)
