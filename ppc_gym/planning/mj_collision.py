"""The collision world of `ppc_gym.planning.collision` with MuJoCo's own distance (mj_geomDistance)
in place of FCL: the same link/obstacle pairs, the same queries, about 10x cheaper per check.

FCL stays the exact reference (and the only world for point clouds). The two agree to ~1e-5 m
(MuJoCo's convex distance tolerance); tests/test_mj_collision.py shows that they give the same
Monte Carlo boxes and the same planned path on the shelf task. The pair loop is compiled with
numba and calls libmujoco (mj_kinematics, mj_geomDistance) directly; each pair's distance is asked
only up to the smallest one found so far (`distmax`), so far pairs cost a bounding-volume test.
"""

from __future__ import annotations

import math
import warnings

import mujoco
import numpy as np

from ppc_gym import compiled
from ppc_gym.planning.collision import Contact, MujocoPairs, SceneWorld, joint_limits
from ppc_gym.plant.model import load_model, robot_bodies

FAR = 100.0  # m: distmax of the first pair; every scene here is far smaller

if compiled.kernels() is not None:  # numba imported and libmujoco's symbols loaded
    from numba import njit, types

    _mj_kinematics = types.ExternalFunction("mj_kinematics", types.void(types.intp, types.intp))
    # fromto (the last argument) is NULL: only the distance is needed
    _mj_geom_distance = types.ExternalFunction(
        "mj_geomDistance", types.float64(types.intp, types.intp, types.intc, types.intc, types.float64, types.intp)
    )

    @njit(cache=True, inline="always")
    def _gap(xpos, rbound, lo, hi, link, obstacle) -> float:
        """A lower bound of a link-obstacle distance: the link's bounding sphere against the
        obstacle's world box (obstacles are static; thin shelf boards have large spheres)."""
        total = 0.0
        for axis in range(3):
            x = xpos[link, axis]
            out = lo[obstacle, axis] - x if x < lo[obstacle, axis] else x - hi[obstacle, axis]
            if out > 0:
                total += out * out
        return math.sqrt(total) - rbound[link]

    @njit(cache=True, nogil=True)
    def _first_below(m_addr, d_addr, xpos, rbound, lo, hi, geom1, geom2, below, closest) -> float:
        """The first pair distance found < below, or below itself when no pair comes that close
        (each pair asked only up to below). Starts at the pair that collided last time."""
        first = closest[0]
        for k in range(geom1.size):
            p = (first + k) % geom1.size
            if _gap(xpos, rbound, lo, hi, geom1[p], geom2[p]) >= below:
                continue
            dist = _mj_geom_distance(m_addr, d_addr, geom1[p], geom2[p], below, 0)
            if dist < below:
                closest[0] = p
                return dist
        return below

    @njit(cache=True, nogil=True)
    def _smallest(m_addr, d_addr, xpos, rbound, lo, hi, geom1, geom2, closest) -> float:
        """The smallest pair distance; starts at the closest pair of the last call."""
        first = closest[0]
        best = _mj_geom_distance(m_addr, d_addr, geom1[first], geom2[first], FAR, 0)
        for p in range(geom1.size):
            if p != first and _gap(xpos, rbound, lo, hi, geom1[p], geom2[p]) < best:
                dist = _mj_geom_distance(m_addr, d_addr, geom1[p], geom2[p], best, 0)
                if dist < best:
                    best = dist
                    closest[0] = p
        return best

    @njit(cache=True, nogil=True)
    def _min_distances(m_addr, d_addr, qpos, qpos_adr, xpos, rbound, lo, hi, Q, geom1, geom2, below, out, closest):
        """Per row of Q: with below = -inf the smallest pair distance, else _first_below."""
        for i in range(Q.shape[0]):
            for j in range(qpos_adr.size):
                qpos[qpos_adr[j]] = Q[i, j]
            _mj_kinematics(m_addr, d_addr)
            if below > -np.inf:
                out[i] = _first_below(m_addr, d_addr, xpos, rbound, lo, hi, geom1, geom2, below, closest)
            else:
                out[i] = _smallest(m_addr, d_addr, xpos, rbound, lo, hi, geom1, geom2, closest)

    @njit(cache=True, nogil=True)
    def _shrink_box(
        m_addr,
        d_addr,
        qpos,
        qpos_adr,
        xpos,
        rbound,
        lo,
        hi,
        geom1,
        geom2,
        closest,
        centers,
        U,
        w,
        lower,
        upper,
        d_min,
        shrink,
        hit,
    ):
        """bounds.monte_carlo_box / certify_tube for samples drawn ahead: sample i is
        dq = -w + (w - -w) * U[i] (Generator.uniform(-w, w) from the same doubles) around
        centers[i], clipped to the joint limits; a sample closer than d_min is a hit, and with
        `shrink` sets w_j = |dq_j| for the j of largest |dq_j| / w_j (first such j, as np.argmax).
        hit[i] says which samples hit; w is updated in place."""
        n = w.size
        dq = np.empty(n)
        hits = 0
        for i in range(U.shape[0]):
            for j in range(n):
                dq[j] = -w[j] + (w[j] - -w[j]) * U[i, j]
                x = centers[i, j] + dq[j]
                x = lower[j] if x < lower[j] else x  # np.clip: maximum, then minimum
                x = upper[j] if x > upper[j] else x
                qpos[qpos_adr[j]] = x
            _mj_kinematics(m_addr, d_addr)
            hit[i] = _first_below(m_addr, d_addr, xpos, rbound, lo, hi, geom1, geom2, d_min, closest) < d_min
            if hit[i]:
                hits += 1
                if shrink:
                    best, arg = -1.0, 0
                    for j in range(n):
                        ratio = abs(dq[j]) / w[j]
                        if ratio > best:
                            best, arg = ratio, j
                    w[arg] = abs(dq[arg])
        return hits


class MujocoCollisionWorld(SceneWorld):
    """Arm geoms against obstacle geoms of a scene, in the joint coordinates `joints`, distances by
    MuJoCo. Pairs are those of CollisionWorld: the arm-obstacle geom pairs MuJoCo itself collides
    (collision.MujocoPairs: masks, <exclude>, parent-child and weld filters, <pair>, contacts disabled)."""

    def __init__(self, model, joints: list[str], margin: float = 0.0, allow_empty: bool = False):
        if not compiled.available():
            raise RuntimeError("MujocoCollisionWorld needs numba (the compiled pair loop)")
        self.model = load_model(model) if not isinstance(model, mujoco.MjModel) else model
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.joints = list(joints)
        self.joint_ids = np.array([self._joint_id(j) for j in self.joints])
        self.qpos_adr = m.jnt_qposadr[self.joint_ids].astype(np.int64)
        self.lower, self.upper = joint_limits(m, self.joint_ids)
        self.margin = float(margin)
        moving = robot_bodies(m, self.joint_ids)
        self.link_geoms = self._collidable(np.flatnonzero(moving[m.geom_bodyid]))
        self.links = [self._geom_name(g) for g in self.link_geoms]
        collide = MujocoPairs(m).collide  # the pairs MuJoCo itself collides, as CollisionWorld's
        obstacles = [
            g
            for g in self._collidable(np.flatnonzero(~moving[m.geom_bodyid]))
            if any(collide(link, g) for link in self.link_geoms)
        ]
        if not obstacles and not allow_empty:  # allow_empty: no pair, every distance is inf
            raise ValueError("collision world has no obstacles")
        self._obstacle_geoms = np.array(obstacles, dtype=int)
        self.obstacle_names = [self._geom_name(g) for g in obstacles]
        pairs = [(link, g) for link in self.link_geoms for g in obstacles if collide(link, g)]
        self._geom1 = np.array([p[0] for p in pairs], dtype=np.intc)
        self._geom2 = np.array([p[1] for p in pairs], dtype=np.intc)
        self._closest = np.zeros(1, dtype=np.int64)
        self._rbound = m.geom_rbound.copy()
        self._lo, self._hi = self._obstacle_boxes()
        self._out = np.zeros(1)
        q0 = np.clip(self.data.qpos[self.qpos_adr], self.lower, self.upper)
        self.min_distance(q0)  # load (or compile) the compiled loops now, not inside a timed search
        self.shrink_box(q0, np.zeros((0, len(q0))), np.ones(len(q0)), 0.0)

    def _obstacle_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """World-aligned boxes around the (static) obstacle geoms; unbounded for planes."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        lo, hi = np.full((m.ngeom, 3), -np.inf), np.full((m.ngeom, 3), np.inf)
        for g in self._obstacle_geoms:
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
                continue
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                half = np.abs(d.geom_xmat[g].reshape(3, 3)) @ m.geom_size[g]  # box corners' extent
            else:
                half = np.full(3, m.geom_rbound[g])
            lo[g], hi[g] = d.geom_xpos[g] - half, d.geom_xpos[g] + half
        return lo, hi

    # --- the CollisionWorld interface --------------------------------------------------------------
    def pose(self, q) -> None:
        """Arm at configuration q (forward kinematics only)."""
        self.data.qpos[self.qpos_adr] = self.check_limits(q)
        mujoco.mj_kinematics(self.model, self.data)

    def _run(self, Q: np.ndarray, below: float) -> np.ndarray:
        Q = np.ascontiguousarray(Q, dtype=float)
        if not self._geom1.size:  # no obstacle: the compiled loops would index an empty pair list
            return np.full(len(Q), np.inf)
        out = self._out if len(Q) == 1 else np.empty(len(Q))
        _min_distances(
            self.model._address,
            self.data._address,
            self.data.qpos,
            self.qpos_adr,
            self.data.geom_xpos,
            self._rbound,
            self._lo,
            self._hi,
            Q,
            self._geom1,
            self._geom2,
            below,
            out,
            self._closest,
        )
        return out

    def min_distance(self, q) -> float:
        """Smallest signed arm-obstacle distance at q, m (negative: penetration)."""
        return float(self._run(self.check_limits(q)[None], -np.inf)[0])

    def min_distances(self, Q) -> np.ndarray:
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        for q in Q:
            self.check_limits(q)
        return self._run(Q, -np.inf).copy()

    def in_collision(self, q, margin: float | None = None) -> bool:
        """True where the arm comes closer than the margin (default: the world's); stops at the
        first pair that does."""
        margin = self.margin if margin is None else margin
        return bool(self._run(self.check_limits(q)[None], margin)[0] < margin)

    def is_free(self, q, margin: float | None = None) -> bool:
        return not self.in_collision(q, margin)

    def shrink_box(self, centers, U, w, d_min: float, shrink: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Monte Carlo samples in one compiled call (see _shrink_box): `U` holds the uniform doubles
        Generator.uniform would use (rng.random((k, n))), `centers` the configuration of each.
        Returns (w after the samples, hit mask); w_k after the k-th hit is recoverable from the hits."""
        U = np.ascontiguousarray(U, dtype=float)
        centers = np.ascontiguousarray(np.broadcast_to(np.asarray(centers, float), U.shape))
        w = np.array(w, dtype=float)
        hit = np.zeros(len(U), dtype=np.bool_)
        _shrink_box(
            self.model._address,
            self.data._address,
            self.data.qpos,
            self.qpos_adr,
            self.data.geom_xpos,
            self._rbound,
            self._lo,
            self._hi,
            self._geom1,
            self._geom2,
            self._closest,
            centers,
            U,
            w,
            np.ascontiguousarray(self.lower),
            np.ascontiguousarray(self.upper),
            float(d_min),
            bool(shrink),
            hit,
        )
        return w, hit

    def link_distances(self, q) -> dict[str, float]:
        self.pose(q)
        out = {link: np.inf for link in self.links}
        for g1, g2 in zip(self._geom1, self._geom2):
            name = self._geom_name(int(g1))
            out[name] = min(out[name], mujoco.mj_geomDistance(self.model, self.data, int(g1), int(g2), FAR, None))
        return out

    def closest(self, q) -> Contact:
        """The link and obstacle that come closest at q, and their signed distance."""
        self.pose(q)
        dists = [
            mujoco.mj_geomDistance(self.model, self.data, int(g1), int(g2), FAR, None)
            for g1, g2 in zip(self._geom1, self._geom2)
        ]
        if not dists:
            return Contact(self.links[0] if self.links else "?", "?", np.inf)
        p = int(np.argmin(dists))
        return Contact(self._geom_name(int(self._geom1[p])), self._geom_name(int(self._geom2[p])), float(dists[p]))


NO_OBSTACLES_NOTE = (
    "the scene has no obstacle that the arm may touch: planning checks the joint limits only "
    "(the collision world holds arm-scene pairs, not self-collision), every clearance is inf, and "
    "the searched w1 is each joint's room to its limits, capped at bounds.w_max"
)


def collision_world(backend: str, scene, joints, margin: float = 0.0):
    """The collision world of a backend: "fcl" (exact reference) or "mujoco". A scene without
    obstacles gives a world whose distances are all inf, with a warning (NO_OBSTACLES_NOTE)."""
    if backend == "fcl":
        from ppc_gym.planning.collision import CollisionWorld

        world = CollisionWorld(scene, joints, margin=margin, allow_empty=True)
    elif backend == "mujoco":
        world = MujocoCollisionWorld(scene, joints, margin=margin, allow_empty=True)
    else:
        raise ValueError(f"collision backend must be 'fcl' or 'mujoco', got {backend!r}")
    if not world.obstacle_names:
        warnings.warn(f"{scene}: {NO_OBSTACLES_NOTE}", stacklevel=2)
    return world
