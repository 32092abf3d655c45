"""What the env needs from the scene besides the plant: arm-to-scene clearance and a renderer."""

from __future__ import annotations

import warnings

import mujoco
import numpy as np

from ppc_gym.plant import Plant
from ppc_gym.plant.model import robot_bodies
from ppc_gym.plant.render import offscreen_renderer

RENDER_CAMERA = "render"
# m: running_min skips a link only when its bound clears the minimum by this much, well above FCL's
# distance error (FCL and MuJoCo's distances agree to 8e-6 m on the shelf)
SKIP_MARGIN_M = 1e-4
# m: a link MuJoCo's mj_geomDistance puts this much above the minimum is skipped too; FCL and MuJoCo agree
# to 8e-6 m on the shelf, and MuJoCo's contact distance is within 0.8 mm (docs/speed.md)
MUJOCO_MARGIN_M = 1e-3


class Clearance:
    """Smallest arm-to-scene distance of the plant's current state, from the FCL collision world of
    the planner and the run results (one definition of clearance), or from MuJoCo's own distances
    where the scene has geoms FCL's world does not model (meshes, height fields). None for a scene
    without obstacles."""

    def __init__(self, plant: Plant, model_file, live: bool = False):
        from ppc_gym.planning.collision import CollisionWorld, UnsupportedGeom

        self.plant = plant
        self._last_min = (None, None)  # (configuration, min_distance there): an env resets to the same one
        if live:  # passive joints kept: MuJoCo's distances of the whole simulated state
            self.world = _LiveDistances(plant)
            self.world = self.world if self.world.pairs else None
            self._reach = self._pairs = None
            self._ref_q = self._ref_d = self._ref_x = self._ref_r = None
            self._skip_args = None
            return
        try:
            self.world = CollisionWorld(model_file, plant.joint_names)
        except UnsupportedGeom as exc:  # meshes, height fields: MuJoCo's own distances model them
            self.world = _mujoco_world(model_file, plant.joint_names, exc)
        except ValueError as exc:  # a model with nothing but the arm
            if "no obstacles" not in str(exc):
                raise
            self.world = None
        self._reach = _reach_bounds(self.world)
        self._pairs = _mujoco_pairs(self.world) if self._reach is not None else None
        self._ref_q = self._ref_d = self._ref_x = self._ref_r = None  # per link: its last FCL query
        self._skip_args = None  # compiled_skip's arguments, made once
        self._last_min = (None, None)  # (configuration, min_distance there): an env resets to the same one

    def min_distance(self) -> float | None:
        """The clearance now (FCL's, as the world's min_distance); the last configuration's value is kept,
        for an env's reset to the same start (FCL's distances depend on the configuration alone)."""
        if self.world is None:
            return None
        p = self.plant
        if isinstance(self.world, _LiveDistances):
            return self.world.min_distance()
        q = p.data.qpos[p.qpos_adr]
        key = q.tobytes()
        if key != self._last_min[0]:
            self._last_min = (key, self.world.min_distance(q))
        return self._last_min[1]

    def running_min(self, current: float | None) -> float | None:
        """min(current, the clearance now), the same number as with min_distance(), with FCL asked
        only about the links that may come closer than `current`. A link's distance falls at most as
        far as its points move (distances are 1-Lipschitz in motion), so link i is skipped when
        d_i(q_i) less that motion since q_i, its last FCL configuration, stays above current: first
        with reach[i] . |q - q_i| (reach: a point's largest distance from each joint's axis), then
        with the motion forward kinematics gives (_moved). A link still in doubt is skipped when
        MuJoCo's mj_geomDistance puts it MUJOCO_MARGIN_M above current; FCL answers the rest."""
        if self.world is None or self._reach is None:
            now = self.min_distance()
            return now if current is None or now is None else min(current, now)
        q, world = self.plant.data.qpos[self.plant.qpos_adr], self.world
        if self._ref_q is None or current is None or not current > 0.0:
            ask = np.ones(len(world.links), dtype=bool)
        elif self._pairs is not None:  # the three skip tests in one compiled call
            args, floor, mj_floor = self.compiled_skip(current)
            ask = args[16]
            if not self._pairs[0].links_in_doubt(*args[:4], q, *args[4:16], floor, mj_floor, *args[16:]):
                return current
        else:  # the two motion bounds in numpy (where numba is missing)
            floor = current + SKIP_MARGIN_M  # "not above" rather than "below": NaN asks FCL (which rejects it)
            ask = ~(self._ref_d - (self._reach * np.abs(q - self._ref_q)).sum(axis=1) > floor)
            if ask.any():
                ask &= ~(self._ref_d - self._moved(q) > floor)
            if not ask.any():
                return current
        return self.asked_min(current, ask)

    def compiled_skip(self, current: float | None):
        """(arguments, floor, MuJoCo floor) of running_min's compiled skip test at `current`, for a
        caller that runs `_accounting.links_in_doubt` inside its own compiled call (the arguments in
        order with q, the floors and the scratch left out: (m, d, qpos, qpos_adr, ref_q, .., geom2,
        ask, near)) and then asked_min(current, ask) where it finds doubt; None where running_min
        would not run that test (call it instead)."""
        if self._pairs is None or self._ref_q is None or current is None or not current > 0.0:
            return None
        if self._skip_args is None:  # the same arrays every call (the references are updated in place)
            kernels, pair_link, geom1, geom2, near, ask, qpos_adr = self._pairs
            world = self.world
            d, m = world.data, world.model
            self._skip_args = (
                m._address,
                d._address,
                d.qpos,
                qpos_adr,
                self._ref_q,
                self._ref_d,
                self._reach,
                world.link_geoms,
                d.geom_xpos,
                d.geom_xmat,
                self._ref_x,
                self._ref_r,
                m.geom_rbound,
                pair_link,
                geom1,
                geom2,
                ask,
                near,
            )
        return self._skip_args, current + SKIP_MARGIN_M, current + MUJOCO_MARGIN_M

    def asked_min(self, current: float | None, ask: np.ndarray, posed: bool = False) -> float:
        """min(current, FCL's distance of the links with ask[i] at the plant's configuration now), each
        asked link's query kept as its reference for the skip tests: running_min's last part. posed: the
        world's kinematics are at that configuration already (the compiled skip test ran them when it
        found doubt), so only the asked links' FCL objects are moved."""
        q, world = self.plant.data.qpos[self.plant.qpos_adr], self.world
        links = ask.nonzero()[0].tolist()
        if self._ref_q is None:
            world.pose(q)
            n_links = len(world.links)
            self._ref_q, self._ref_d = np.zeros((n_links, q.size)), np.zeros(n_links)
            self._ref_x, self._ref_r = np.zeros((n_links, 3)), np.zeros((n_links, 9))
        else:
            _pose_links(world, q, links, kinematics=not posed)
        now = np.inf
        xpos, xmat = world._poses
        for i in links:
            d = world.link_clearance(i)
            now = min(now, d)
            g = world.link_geoms[i]
            self._ref_q[i], self._ref_x[i], self._ref_r[i] = q, xpos[g], xmat[g]
            self._ref_d[i] = d if d >= 0.0 else -np.inf  # a penetration depth is only a lower bound: no skip
        now = float(now)  # with every link asked, as world.min_distance(q)
        return now if current is None else min(current, now)

    def _moved(self, q) -> np.ndarray:
        """Per link, the farthest any of its points moved since its last FCL configuration: a point
        c + R u (|u| <= rbound) moves at most |dc| + ||R - R_ref||_2 rbound, and for rotations
        ||R - R_ref||_2 = 2 sin(theta / 2) = sqrt(3 - trace(R_ref^T R)), theta the angle between them."""
        world, links = self.world, self.world.link_geoms
        world.data.qpos[world.qpos_adr] = q
        mujoco.mj_kinematics(world.model, world.data)
        x, r = world.data.geom_xpos[links], world.data.geom_xmat[links]
        turn = np.sqrt(np.maximum(3.0 - np.einsum("ij,ij->i", r, self._ref_r), 0.0))
        return np.linalg.norm(x - self._ref_x, axis=1) + turn * world.model.geom_rbound[links]


def _pose_links(world, q, links: list[int], kinematics: bool = True) -> None:
    """world.pose(q) for these links of a CollisionWorld only (8-15 us less for a link or two of a
    Baxter arm): the FCL distance of a link reads its own object's pose alone, and every query of the
    world's own poses the whole arm first. kinematics=False: the world's MjData is at q already (q is
    still checked: FCL ends the process on a NaN pose)."""
    q = world.check_limits(q)
    if kinematics:
        world.data.qpos[world.qpos_adr] = q
        mujoco.mj_kinematics(world.model, world.data)
    xpos, xmat = world._poses
    for i in links:
        g = world.link_geoms[i]
        world._links[i].setRotation(xmat[g].reshape(3, 3))
        world._links[i].setTranslation(xpos[g])


def _mujoco_pairs(world):
    """(kernels, link index, link geom, obstacle geom, scratch, scratch, qpos addresses) per pair FCL
    measures (the scratch arrays and int64 addresses made once, not at every decision): every link
    against every obstacle geom but the excluded pairs; None where numba is missing or an obstacle
    is not a geom of the model (a point cloud)."""
    try:
        from ppc_gym.envs import _accounting
    except ImportError:
        return None
    m, rows = world.model, []
    for i, (link, g) in enumerate(zip(world.links, world.link_geoms)):
        for name in world.obstacle_names:
            obstacle = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
            if obstacle < 0:
                return None
            if (link, name) not in world._skip:
                rows.append((i, g, obstacle))
    if not rows:
        return None
    pair_link, geom1, geom2 = (np.array(column) for column in zip(*rows))
    return (
        _accounting,
        pair_link.astype(np.int64),
        geom1.astype(np.int32),
        geom2.astype(np.int32),
        np.zeros(len(world.links), dtype=bool),
        np.zeros(len(world.links), dtype=bool),
        world.qpos_adr.astype(np.int64),
    )


def _reach_bounds(world) -> np.ndarray | None:
    """reach[i, j]: an upper bound, over every configuration, of the distance of link geom i's points
    from joint j's axis (0 where joint j does not move it): the sum of the distances between the
    hinge anchors down the chain, then to the geom's centre, plus its bounding radius. None where the
    bound is not derived (not an FCL world, or a chain with a joint other than a hinge)."""
    from ppc_gym.planning.collision import CollisionWorld

    if not isinstance(world, CollisionWorld):
        return None
    m = world.model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)  # distances between rigidly joined points are the same in every pose
    column = {int(j): c for c, j in enumerate(world.joint_ids)}
    reach = np.zeros((len(world.link_geoms), len(world.joint_ids)))
    for i, g in enumerate(world.link_geoms):
        hinges, body = [], int(m.geom_bodyid[g])
        while body > 0:  # the joints above the geom, nearest first
            for jnt in range(m.body_jntadr[body] + m.body_jntnum[body] - 1, m.body_jntadr[body] - 1, -1):
                if m.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_HINGE:
                    return None
                hinges.append(jnt)
            body = int(m.body_parentid[body])
        length, point = float(m.geom_rbound[g]), d.geom_xpos[g]
        for jnt in hinges:
            length += float(np.linalg.norm(point - d.xanchor[jnt]))
            point = d.xanchor[jnt]
            if jnt in column:
                reach[i, column[jnt]] = length
    return reach


class _LiveDistances:
    """The smallest mj_geomDistance between a collidable geom that the controlled or the passive joints
    move and a geom they do not move that MuJoCo would collide it with (contype/conaffinity), at the
    plant's whole simulated state (every joint, passive ones included)."""

    def __init__(self, plant: Plant):
        from ppc_gym.envs.generic import passive_joint_names

        m = self.model = plant.model
        self.plant, self.data = plant, mujoco.MjData(m)
        passive = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in passive_joint_names(plant)]
        moving = robot_bodies(m, list(plant.joint_ids) + passive)[m.geom_bodyid]
        collidable = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        self.pairs = [
            (int(a), int(b))
            for a in np.flatnonzero(moving & collidable)
            for b in np.flatnonzero(~moving & collidable)
            if (m.geom_contype[a] & m.geom_conaffinity[b]) or (m.geom_contype[b] & m.geom_conaffinity[a])
        ]

    def min_distance(self, q=None) -> float:
        d = self.data
        d.qpos[:] = self.plant.data.qpos
        mujoco.mj_kinematics(self.model, d)
        return float(min(mujoco.mj_geomDistance(self.model, d, a, b, 10.0, None) for a, b in self.pairs))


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
            self._offscreen = offscreen_renderer(self.model, height, width)
        self._offscreen.update_scene(self.data, camera=self._offscreen_camera)
        return self._offscreen.render()

    def close(self):
        if self._offscreen is not None:
            self._offscreen.close()
        if self._viewer is not None:
            self._viewer.close()


def _framing_camera(model, data, plant: Plant) -> mujoco.MjvCamera:
    bodies = np.flatnonzero(robot_bodies(plant.model, plant.joint_ids))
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
