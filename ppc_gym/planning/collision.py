"""The collision world of the planner and the bounds: FCL objects built from the scene's MJCF.

One source of truth: the obstacles are the scene's geoms whose body is not moved by the arm
joints, the arm's links are its capsules, posed by MuJoCo forward kinematics (mj_kinematics on a
private MjData). Obstacles may instead come from a point cloud (see `ppc_gym.planning.pointcloud`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import fcl
import mujoco
import numpy as np

from ppc_gym.plant.model import load_model, robot_bodies

_GEOM = mujoco.mjtGeom
PLANE_THICKNESS = 0.1  # m: a plane becomes a slab this thick below its surface (FCL planes lack distances)


SUPPORTED_GEOMS = "box, capsule, cylinder, sphere, ellipsoid, plane and mesh"


class UnsupportedGeom(ValueError):
    """A collidable geom the collision world cannot model; the message names it."""


@dataclass(frozen=True)
class Contact:
    """The closest (or penetrating) pair of a configuration: arm link, obstacle, signed distance."""

    link: str
    obstacle: str
    distance: float


def mesh_hull(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, triangles) of the convex hull of a mesh's vertices: MuJoCo collides a mesh geom as
    its convex hull, so FCL must see the hull too (a concave mesh would give other distances)."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(vertices)
    used = np.unique(hull.simplices)
    renumber = np.full(len(vertices), -1)
    renumber[used] = np.arange(used.size)
    return np.asarray(vertices[used], dtype=float), renumber[hull.simplices].astype(np.int32)


def geom_vertices(model, g: int) -> np.ndarray | None:
    """The vertices of a mesh geom in its own frame (MuJoCo stores them so), else None."""
    if model.geom_type[g] != _GEOM.mjGEOM_MESH:
        return None
    mesh = model.geom_dataid[g]
    start = model.mesh_vertadr[mesh]
    return np.asarray(model.mesh_vert[start : start + model.mesh_vertnum[mesh]], dtype=float)


def fcl_geometry(gtype: int, size: np.ndarray, vertices: np.ndarray | None = None):
    """The FCL shape of a MuJoCo geom (MuJoCo sizes are half-lengths; FCL takes full lengths); a mesh
    (given its vertices) is a BVH of its convex hull's triangles."""
    if gtype == _GEOM.mjGEOM_MESH and vertices is not None:
        points, triangles = mesh_hull(vertices)
        model = fcl.BVHModel()
        model.beginModel(len(points), len(triangles))
        model.addSubModel(points, triangles)
        model.endModel()
        return model
    if gtype == _GEOM.mjGEOM_BOX:
        return fcl.Box(*(2.0 * size[:3]))
    if gtype == _GEOM.mjGEOM_CAPSULE:
        return fcl.Capsule(size[0], 2.0 * size[1])
    if gtype == _GEOM.mjGEOM_CYLINDER:
        return fcl.Cylinder(size[0], 2.0 * size[1])
    if gtype == _GEOM.mjGEOM_SPHERE:
        return fcl.Sphere(size[0])
    if gtype == _GEOM.mjGEOM_ELLIPSOID:
        return fcl.Ellipsoid(*size[:3])
    if gtype == _GEOM.mjGEOM_PLANE:
        # MuJoCo planes are infinite; a zero size means "infinite" there too. A finite slab keeps
        # distance queries (which FCL does not support for half-spaces with every shape) exact above it.
        half = [s if s > 0 else 10.0 for s in size[:2]]
        return fcl.Box(2 * half[0], 2 * half[1], PLANE_THICKNESS)
    raise ValueError(f"geom type {mujoco.mjtGeom(gtype).name} is not supported by the collision world")


def support_extent(gtype: int, size: np.ndarray, u_local: np.ndarray, vertices: np.ndarray | None = None) -> float:
    """max over the shape of u . x (x from its centre, u a unit vector in the geom's frame): with
    it the signed distance of a convex link to a half-space is exact and closed-form. A mesh (its
    convex hull, given the vertices) reaches furthest at a vertex."""
    if gtype == _GEOM.mjGEOM_MESH and vertices is not None:
        return float(np.max(vertices @ u_local))
    if gtype == _GEOM.mjGEOM_SPHERE:
        return float(size[0])
    if gtype == _GEOM.mjGEOM_CAPSULE:
        return float(size[0] + size[1] * abs(u_local[2]))
    if gtype == _GEOM.mjGEOM_CYLINDER:
        return float(size[1] * abs(u_local[2]) + size[0] * np.sqrt(max(0.0, 1.0 - u_local[2] ** 2)))
    if gtype == _GEOM.mjGEOM_BOX:
        return float(np.abs(u_local) @ size[:3])
    if gtype == _GEOM.mjGEOM_ELLIPSOID:
        return float(np.linalg.norm(size[:3] * u_local))
    raise ValueError(f"geom type {mujoco.mjtGeom(gtype).name} is not supported against a plane")


def geom_transform(gtype: int, pos: np.ndarray, mat: np.ndarray) -> fcl.Transform:
    R = np.asarray(mat, dtype=float).reshape(3, 3)
    p = np.asarray(pos, dtype=float)
    if gtype == _GEOM.mjGEOM_PLANE:
        p = p - R[:, 2] * (PLANE_THICKNESS / 2)  # the slab's top face is the plane
    return fcl.Transform(R, p)


def _manager(objects) -> fcl.DynamicAABBTreeCollisionManager:
    manager = fcl.DynamicAABBTreeCollisionManager()
    manager.registerObjects(objects)
    manager.setup()
    return manager


def _distance_both_orders(o1, o2, cdata) -> tuple[bool, float]:
    """fcl.defaultDistanceCallback, but each candidate pair is measured in both argument orders and
    the smaller kept. FCL's GJK (libccd) stops early on some capsule-box and capsule-cylinder pairs
    in one order or the other: up to 4 cm too far on the Baxter shelf, 1.2 cm on the mesh-link arm
    (tests/test_fcl_distance_order.py). Each result is the length of a point of the Minkowski
    difference, so never below the true distance: the smaller of the two is the right one."""
    result = cdata.result
    if cdata.done:
        return True, result.min_distance
    fcl.distance(o1, o2, cdata.request, result)  # result keeps the smaller distance and its pair
    fcl.distance(o2, o1, cdata.request, result)
    return result.min_distance <= 0 or cdata.done, result.min_distance


def _half_length(shape) -> float | None:
    """Half the axis of a round shape (a sphere's is 0), None for any other shape."""
    if isinstance(shape, fcl.Capsule):
        return shape.lz / 2
    return 0.0 if isinstance(shape, fcl.Sphere) else None


def _axis(centre, R, half_length: float) -> tuple[np.ndarray, np.ndarray]:
    """The end points of a posed round shape's axis (MuJoCo's and FCL's capsules lie along local z)."""
    half = half_length * np.asarray(R, dtype=float).reshape(3, 3)[:, 2]
    return centre - half, centre + half


def _segment_distance(p1, q1, p2, q2) -> float:
    """Distance between the segments p1-q1 and p2-q2 (closest points by clamped parameters)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    tiny = 1e-18
    if a <= tiny and e <= tiny:
        return float(np.linalg.norm(r))
    if a <= tiny:
        s, t = 0.0, float(np.clip(f / e, 0.0, 1.0))
    else:
        c = d1 @ r
        if e <= tiny:
            s, t = float(np.clip(-c / a, 0.0, 1.0)), 0.0
        else:
            b = d1 @ d2
            denom = a * e - b * b
            s = float(np.clip((b * f - c * e) / denom, 0.0, 1.0)) if denom > tiny else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = float(np.clip(-c / a, 0.0, 1.0)), 0.0
            elif t > 1.0:
                s, t = float(np.clip((b - c) / a, 0.0, 1.0)), 1.0
    return float(np.linalg.norm(p1 + s * d1 - (p2 + t * d2)))


def _collides_with(model, g1: int, g2: int) -> bool:
    """MuJoCo's contype/conaffinity rule, so FCL checks the pairs that MuJoCo checks."""
    return bool(
        (model.geom_contype[g1] & model.geom_conaffinity[g2]) or (model.geom_contype[g2] & model.geom_conaffinity[g1])
    )


def _excluded_body_pairs(model) -> set[tuple[int, int]]:
    """Body pairs in <contact><exclude> (e.g. torso and upper shoulder, which touch at the mount)."""
    pairs = set()
    for sig in model.exclude_signature:
        b1, b2 = int(sig) >> 16, int(sig) & 0xFFFF
        pairs |= {(b1, b2), (b2, b1)}
    return pairs


def _parent_filtered(model, b1: int, b2: int) -> bool:
    """MuJoCo's own filter: bodies welded together never collide, nor (filterparent) a body and its
    parent, each taken with what is welded to it, unless the parent is the world. A link left out of
    the controlled joints is an obstacle to its child link, which it touches at their joint."""
    weld = model.body_weldid
    w1, w2 = int(weld[b1]), int(weld[b2])
    if w1 == w2:
        return True
    if model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT:
        return False
    parent1, parent2 = int(weld[model.body_parentid[w1]]), int(weld[model.body_parentid[w2]])
    return bool(w1 and w2 and (w1 == parent2 or w2 == parent1))


def never_collide(model, excluded: set[tuple[int, int]], b1: int, b2: int) -> bool:
    """Whether MuJoCo skips every geom pair of bodies b1 and b2 (<exclude>, weld or parent filter)."""
    return (b1, b2) in excluded or _parent_filtered(model, b1, b2)


def contacts_disabled(model) -> bool:
    """`<flag contact="disable"/>` or `<flag constraint="disable"/>`: MuJoCo collides no pair at all."""
    off = mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    return bool(model.opt.disableflags & off)


class MujocoPairs:
    """Which geom pairs MuJoCo itself collides, the one filter of both collision worlds and the env's
    clearance: none with contacts disabled (`<flag contact="disable"/>`); every explicit `<pair>`;
    otherwise a pair whose contype/conaffinity masks match, that is not in a `<contact><exclude>` body
    pair, and whose bodies are neither welded together nor (filterparent) parent and child. A pair
    MuJoCo never collides is no clearance either."""

    def __init__(self, model):
        self.model = model
        self.disabled = contacts_disabled(model)
        self.excluded = _excluded_body_pairs(model)
        self.explicit = {
            (int(a), int(b)) for g1, g2 in zip(model.pair_geom1, model.pair_geom2) for a, b in ((g1, g2), (g2, g1))
        }

    def collide(self, g1: int, g2: int) -> bool:
        if self.disabled:
            return False
        if (int(g1), int(g2)) in self.explicit:
            return True
        m = self.model
        return _collides_with(m, g1, g2) and not never_collide(m, self.excluded, m.geom_bodyid[g1], m.geom_bodyid[g2])

    def in_some_pair(self, g: int) -> bool:
        """Whether geom g is in an explicit pair (it collides there whatever its masks)."""
        return not self.disabled and any(a == g for a, _ in self.explicit)


def joint_limits(model, joint_ids) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of each joint's range; -inf, inf for a joint without limits (MuJoCo stores
    range 0 0 for it, which would pin it at 0)."""
    joint_ids = np.asarray(joint_ids, dtype=int)
    limited = model.jnt_limited[joint_ids].astype(bool)
    lower, upper = model.jnt_range[joint_ids].T.copy()
    return np.where(limited, lower, -np.inf), np.where(limited, upper, np.inf)


class SceneWorld:
    """What both collision worlds (FCL here, MuJoCo's in mj_collision) read of a scene the same way:
    joints and geoms by name, collidable geoms, and the configuration checks. Needs `model`,
    `joints`, `lower`, `upper`."""

    @classmethod
    def from_task(cls, task, margin: float = 0.0):
        """The world of a task's scene (task.scene, else its model) in its joints."""
        scene = task.scene or task.model
        return cls(scene, task.joints, margin=margin)

    def _joint_id(self, name: str) -> int:
        j = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j < 0:
            raise ValueError(f"joint {name!r} is not in the model")
        return j

    def _geom_name(self, g: int) -> str:
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"

    def _collidable(self, geoms) -> np.ndarray:
        """The geoms that may collide with something: a contype or conaffinity bit, or an explicit pair."""
        m, pairs = self.model, MujocoPairs(self.model)
        return np.array(
            [g for g in geoms if m.geom_contype[g] or m.geom_conaffinity[g] or pairs.in_some_pair(g)], dtype=int
        )

    def check_limits(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (len(self.joints),):
            raise ValueError(f"configuration needs {len(self.joints)} entries ({self.joints}), got shape {q.shape}")
        # FCL ends the process (segmentation fault) on a NaN pose; math.isfinite is cheaper than numpy at n ~ 7
        if not all(map(math.isfinite, q.tolist())):
            raise ValueError(f"configuration must be finite, got {q.tolist()} ({self.joints})")
        return q

    def out_of_limits(self, q, tol: float = 1e-9) -> list[str]:
        """Names of the joints of q outside their range."""
        q = self.check_limits(q)
        bad = (q < self.lower - tol) | (q > self.upper + tol)
        return [
            f"{self.joints[j]}={q[j]:.4f} not in [{self.lower[j]:.4f}, {self.upper[j]:.4f}]"
            for j in np.flatnonzero(bad)
        ]


class CollisionWorld(SceneWorld):
    """Arm capsules against obstacles, in the joint coordinates of a task (`joints`)."""

    def __init__(
        self,
        model,
        joints: list[str],
        obstacles: list[tuple[str, object, fcl.Transform]] | None = None,
        margin: float = 0.0,
        allow_empty: bool = False,
    ):
        self.model = load_model(model) if not isinstance(model, mujoco.MjModel) else model
        self.data = mujoco.MjData(self.model)
        self.joints = list(joints)
        self.joint_ids = np.array([self._joint_id(j) for j in self.joints])
        self.qpos_adr = self.model.jnt_qposadr[self.joint_ids]
        self.lower, self.upper = joint_limits(self.model, self.joint_ids)
        self.margin = float(margin)
        moving = robot_bodies(self.model, self.joint_ids)
        self.link_geoms = self._collidable(np.flatnonzero(moving[self.model.geom_bodyid]))
        self.links = [self._geom_name(g) for g in self.link_geoms]
        self._link_shapes = [self._fcl_shape(g) for g in self.link_geoms]
        self._link_vertices = [geom_vertices(self.model, g) for g in self.link_geoms]  # meshes, for planes
        self._links = [fcl.CollisionObject(shape, fcl.Transform()) for shape in self._link_shapes]
        # MuJoCo planes collide everywhere: exact half-spaces (name, geom, normal, offset), not FCL shapes
        self._planes: list[tuple[str, int, np.ndarray, float]] = []
        self._obstacle_geom: dict[str, int] = {}  # MJCF obstacle name -> geom id (unnamed geoms too)
        if obstacles is None:
            obstacles = self._mjcf_obstacles(np.flatnonzero(~moving[self.model.geom_bodyid]))
        if not obstacles and not self._planes and not allow_empty:  # allow_empty: every distance is inf
            raise ValueError("collision world has no obstacles")
        self.obstacle_names = [name for name, _, _ in obstacles] + [p[0] for p in self._planes]
        # FCL results name the geometries, not the objects: keep geometry -> name
        self._obstacle_of = {id(shape): name for name, shape, _ in obstacles}
        self._obstacle_objects = [fcl.CollisionObject(shape, tf) for _, shape, tf in obstacles]
        # round shapes (spheres and capsules: a segment and a radius) against each other are a segment
        # distance: measured here, not by FCL, whose signed distance never returns on collinear touching
        # capsules (a link standing on a pedestal) and whose GJK is 3e-5 m off on sphere-capsule pairs
        self._round_obstacles = {
            name: (*_axis(tf.getTranslation(), tf.getRotation(), _half_length(shape)), shape.radius)
            for name, shape, tf in obstacles
            if _half_length(shape) is not None
        }
        self._skip = self._skipped_pairs()
        self.manager = _manager(self._obstacle_objects)
        self._link_manager, self._pairwise_links = self._split_links()
        self._link_rows = None  # link_clearance's per-link constants, made on first use
        self._poses = (self.data.geom_xpos, self.data.geom_xmat)  # views of the MjData, made once

    # --- building -------------------------------------------------------------------------------
    def _fcl_shape(self, g: int):
        try:
            return fcl_geometry(int(self.model.geom_type[g]), self.model.geom_size[g], geom_vertices(self.model, g))
        except ValueError:
            kind = mujoco.mjtGeom(int(self.model.geom_type[g])).name[7:].lower()
            raise UnsupportedGeom(
                f"geom {self._geom_name(g)!r} is a {kind}, which the collision world does not model "
                f"(it models {SUPPORTED_GEOMS}); clearance and planning need every collidable "
                "arm and scene geom modelled"
            ) from None

    def _mjcf_obstacles(self, geoms) -> list[tuple[str, object, fcl.Transform]]:
        mujoco.mj_kinematics(self.model, self.data)  # obstacles are static: pose them once
        obstacles = []
        pairs = MujocoPairs(self.model)
        for g in self._collidable(geoms):
            if not any(pairs.collide(link, g) for link in self.link_geoms):
                continue  # MuJoCo never checks this geom against the arm: neither do we
            self._obstacle_geom[self._geom_name(g)] = int(g)
            if self.model.geom_type[g] == _GEOM.mjGEOM_PLANE:
                normal = self.data.geom_xmat[g].reshape(3, 3)[:, 2].copy()
                self._planes.append((self._geom_name(g), int(g), normal, float(normal @ self.data.geom_xpos[g])))
                continue
            tf = geom_transform(int(self.model.geom_type[g]), self.data.geom_xpos[g], self.data.geom_xmat[g])
            obstacles.append((self._geom_name(g), self._fcl_shape(g), tf))
        return obstacles

    def _skipped_pairs(self) -> set[tuple[str, str]]:
        """(link, obstacle) pairs MuJoCo never collides (MujocoPairs); only MJCF obstacles can be
        excluded by name (a point cloud's are obstacles to every link)."""
        pairs, skip = MujocoPairs(self.model), set()
        for link_g, link in zip(self.link_geoms, self.links):
            for name in self.obstacle_names:
                g = self._obstacle_geom.get(name, -1)
                if g >= 0 and not pairs.collide(link_g, g):
                    skip.add((link, name))
        return skip

    def _is_round(self, i: int) -> bool:
        return _half_length(self._link_shapes[i]) is not None

    def _split_links(self):
        """Links with an excluded pair, and round links where there are round obstacles, get a
        manager of the obstacles FCL measures for them (None: none); the other links go into one
        manager, checked against all obstacles in a single call."""
        pairwise = sorted(
            {self.links.index(link) for link, _ in self._skip}
            | {i for i in range(len(self.links)) if self._round_obstacles and self._is_round(i)}
        )
        managed = [obj for i, obj in enumerate(self._links) if i not in pairwise]
        self._obstacles_of_link = [self.manager if self._obstacle_objects else None] * len(self.links)
        for i in pairwise:
            allowed = [
                obj
                for name, obj in zip(self.obstacle_names, self._obstacle_objects)
                if (self.links[i], name) not in self._skip and not (self._is_round(i) and name in self._round_obstacles)
            ]
            self._obstacles_of_link[i] = _manager(allowed) if allowed else None
        self._round_rows = [self._round_obstacles_of(i) for i in range(len(self.links))]
        return _manager(managed), pairwise

    def _round_obstacles_of(self, i: int) -> list[tuple]:
        """(name, axis end points, radius) of each round obstacle that round link i may touch."""
        if not self._is_round(i):
            return []
        return [(name, *row) for name, row in self._round_obstacles.items() if (self.links[i], name) not in self._skip]

    # --- posing ---------------------------------------------------------------------------------
    def pose(self, q) -> None:
        """Move the arm capsules to configuration q (forward kinematics only)."""
        self.data.qpos[self.qpos_adr] = self.check_limits(q)
        mujoco.mj_kinematics(self.model, self.data)
        rotations = self.data.geom_xmat[self.link_geoms].reshape(-1, 3, 3)
        positions = self.data.geom_xpos[self.link_geoms]
        for obj, R, p in zip(self._links, rotations, positions):  # cheaper than a new fcl.Transform each
            obj.setRotation(R)
            obj.setTranslation(p)

    # --- queries --------------------------------------------------------------------------------
    def link_distance(self, i: int) -> tuple[float, str]:
        """Signed distance of link i to the nearest obstacle it may touch (negative: penetration depth)."""
        fcl_distance = self._fcl_link_distance(i) if self._obstacles_of_link[i] is not None else (np.inf, "?")
        return min(fcl_distance, self._plane_distance(i), self._round_distance(i))

    def _round_distance(self, i: int) -> tuple[float, str]:
        """Signed distance of round link i to the nearest round obstacle it may touch (closed form: the
        distance of the axes less the radii, as MuJoCo measures sphere and capsule pairs)."""
        best = (np.inf, "?")
        if not self._round_rows[i]:
            return best
        g = self.link_geoms[i]
        a, b = _axis(self._poses[0][g], self._poses[1][g], _half_length(self._link_shapes[i]))
        radius = self._link_shapes[i].radius
        for name, p, q, r in self._round_rows[i]:
            best = min(best, (_segment_distance(a, b, p, q) - radius - r, name))
        return best

    def _plane_distance(self, i: int) -> tuple[float, str]:
        """Signed distance of link i to the nearest half-space it may touch (exact, closed form)."""
        best = (np.inf, "?")
        if not self._planes:
            return best
        g = self.link_geoms[i]
        R = self.data.geom_xmat[g].reshape(3, 3)
        gtype, size, centre = int(self.model.geom_type[g]), self.model.geom_size[g], self.data.geom_xpos[g]
        vertices = self._link_vertices[i]
        for name, _, normal, offset in self._planes:
            if (self.links[i], name) in self._skip:
                continue
            # the shape's point deepest toward the plane is the furthest along -normal
            d = float(normal @ centre) - offset - support_extent(gtype, size, -(R.T @ normal), vertices)
            best = min(best, (d, name))
        return best

    def link_clearance(self, i: int) -> float:
        """link_distance(i)[0] (the link as posed): the same FCL query and plane arithmetic without the
        names, the link's planes and shape looked up once, for a caller that asks at every env step."""
        if self._link_rows is None:
            self._link_rows = [self._plane_rows(j) for j in range(len(self.links))]
            self._request = fcl.DistanceRequest(enable_signed_distance=True)
        if self._obstacles_of_link[i] is not None:
            data = fcl.DistanceData(request=self._request)
            self._obstacles_of_link[i].distance(self._links[i], data, _distance_both_orders)
            fcl_distance = float(data.result.min_distance)
        else:
            fcl_distance = np.inf
        if self._round_rows[i]:
            fcl_distance = min(fcl_distance, self._round_distance(i)[0])
        g, gtype, size, vertices, planes, reach = self._link_rows[i]
        best, R = np.inf, None
        for normal, offset in planes:  # as _plane_distance
            height = float(normal @ self._poses[0][g]) - offset
            if height - reach > min(fcl_distance, best):  # the link lies within reach of its centre: this
                continue  # plane is farther than the minimum so far, which it cannot lower
            R = self._poses[1][g].reshape(3, 3) if R is None else R
            best = min(best, height - support_extent(gtype, size, -(R.T @ normal), vertices))
        return min(fcl_distance, best)

    def _plane_rows(self, i: int) -> tuple:
        """(geom, type, size, vertices, [(normal, offset) of each plane link i may touch], reach) for
        link_clearance; reach: the largest support_extent over directions (the farthest point of the link
        from its centre), with a margin for the rounding of a direction's length."""
        g = self.link_geoms[i]
        planes = [
            (normal, offset) for name, _, normal, offset in self._planes if (self.links[i], name) not in self._skip
        ]
        gtype, size, vertices = int(self.model.geom_type[g]), self.model.geom_size[g], self._link_vertices[i]
        if gtype == _GEOM.mjGEOM_MESH and vertices is not None:
            reach = float(np.linalg.norm(vertices, axis=1).max())
        else:
            reach = {
                _GEOM.mjGEOM_SPHERE: size[0],
                _GEOM.mjGEOM_CAPSULE: size[0] + size[1],
                _GEOM.mjGEOM_CYLINDER: np.hypot(size[0], size[1]),
                _GEOM.mjGEOM_BOX: np.linalg.norm(size[:3]),
                _GEOM.mjGEOM_ELLIPSOID: np.max(size[:3]),
            }.get(gtype, np.inf)  # any other shape: never skipped
        return g, gtype, size, vertices, planes, float(reach) * (1.0 + 1e-9) + 1e-12

    def _fcl_link_distance(self, i: int) -> tuple[float, str]:
        data = fcl.DistanceData(request=fcl.DistanceRequest(enable_signed_distance=True))
        self._obstacles_of_link[i].distance(self._links[i], data, _distance_both_orders)
        res = data.result
        other = res.o2 if res.o1 is self._link_shapes[i] else res.o1
        return float(res.min_distance), self._obstacle_of.get(id(other), "?")

    def link_distances(self, q) -> dict[str, float]:
        """Signed distance of every arm link to the nearest obstacle, m."""
        self.pose(q)
        return {link: self.link_distance(i)[0] for i, link in enumerate(self.links)}

    def closest(self, q) -> Contact:
        """The link and obstacle that come closest at q, and their signed distance."""
        self.pose(q)
        d, i, name = self._closest_pair()
        return Contact(self.links[i], name, d)

    def _closest_pair(self):
        best = (np.inf, -1, "?")
        for i in range(len(self.links)):
            d, name = self.link_distance(i)
            if d < best[0]:
                best = (d, i, name)
        return best

    def min_distance(self, q) -> float:
        """Smallest signed arm-obstacle distance at q, m.

        Exact (to FCL's GJK tolerance) where the arm is free; a negative value means contact, and
        its size is only a lower bound of the penetration (FCL stops at the first overlap).
        Each link is queried on its own: a manager-against-manager query was up to 1 mm off.
        """
        self.pose(q)
        return float(min(self.link_distance(i)[0] for i in range(len(self.links))))

    def min_distances(self, Q) -> np.ndarray:
        """min_distance for every row of Q, shape (N, n) -> (N,)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        return np.array([self.min_distance(q) for q in Q])

    def in_collision(self, q, margin: float | None = None) -> bool:
        """True where the arm comes closer than the clearance margin (default: the world's)."""
        margin = self.margin if margin is None else margin
        if margin > 0:
            return self.min_distance(q) < margin
        return self._touching(q)  # a boolean test is about twice as fast as a distance

    def _touching(self, q) -> bool:
        self.pose(q)
        if any(min(self._plane_distance(i), self._round_distance(i))[0] < 0.0 for i in range(len(self.links))):
            return True
        self._link_manager.update()
        data = fcl.CollisionData()
        self._link_manager.collide(self.manager, data, fcl.defaultCollisionCallback)
        if data.result.is_collision:
            return True
        for i in self._pairwise_links:
            if self._obstacles_of_link[i] is None:
                continue
            data = fcl.CollisionData()
            self._obstacles_of_link[i].collide(self._links[i], data, fcl.defaultCollisionCallback)
            if data.result.is_collision:
                return True
        return False

    def is_free(self, q, margin: float | None = None) -> bool:
        return not self.in_collision(q, margin)
