"""Monte Carlo search of the error bounds w1 (docs/method.md, "The bound search"; the paper's section 3.2), plus a check
of the resulting tube along the whole trajectory (beyond the paper).

  1. q_c: the path configuration with the smallest clearance, from the planner's cache.
  2. e_m: per joint, the largest collision-free perturbation of q_c (both signs, within limits),
     by ray stepping then bisection.
  3. A box prod [-w_j, w_j], w = e_m, shrunk by every colliding Monte Carlo sample just enough to
     exclude it (the joint with the largest |dq_j| / w_j gets w_j = |dq_j|).
  4. Repeated at a few configurations near q_c and intersected.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from ppc_gym.planning.collision import CollisionWorld
from ppc_gym.planning.settings import BoundsSettings
from ppc_gym.plant.model import robot_bodies


# --- 1. closest configurations ---------------------------------------------------------------
def on_path(Q: np.ndarray, path: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Mask of the rows of Q that lie on the polyline `path` (within tol, max-norm)."""
    near = np.zeros(len(Q), dtype=bool)
    for a, b in zip(path[:-1], path[1:]):
        ab = b - a
        s = np.clip((Q - a) @ ab / max(ab @ ab, 1e-300), 0.0, 1.0)
        near |= np.abs(Q - (a + s[:, None] * ab)).max(axis=1) <= tol
    return near


def closest_configurations(cache_q, cache_d, path, count: int, spacing: float) -> list[tuple[np.ndarray, float]]:
    """q_c (the smallest cached clearance on the path) and up to count-1 more low-clearance
    path states, each at least `spacing` rad (max-norm) from those already taken."""
    Q, d = np.asarray(cache_q), np.asarray(cache_d)
    mask = on_path(Q, path) if len(Q) else np.zeros(0, dtype=bool)
    if not mask.any():
        raise ValueError("no cached clearance lies on the path: were the distances cached while planning?")
    Q, d = Q[mask], d[mask]
    chosen: list[tuple[np.ndarray, float]] = []
    for i in np.argsort(d, kind="stable"):
        if all(np.abs(Q[i] - q).max() >= spacing for q, _ in chosen):
            chosen.append((Q[i], float(d[i])))
        if len(chosen) == count:
            break
    return chosen


_SEGMENT_GEOMS = (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_SPHERE)


# --- 2. per-joint limits ---------------------------------------------------------------------
def lever_arms(world: CollisionWorld, q) -> np.ndarray:
    """Per joint, the largest distance from its axis to any point of the links it moves, m.

    A rotation by delta about joint j moves no arm point by more than lever_j * |delta|, and
    rotating about j leaves that distance unchanged: a ray step of clearance / lever_j cannot
    jump over an obstacle, however thin.
    """
    world.pose(q)
    m, d = world.model, world.data
    levers = np.zeros(len(world.joints))
    for j, jid in enumerate(world.joint_ids):
        anchor, axis = d.xanchor[jid], d.xaxis[jid]
        moved = robot_bodies(m, [jid])
        for g in world.link_geoms:
            if not moved[m.geom_bodyid[g]]:
                continue
            if m.geom_type[g] in _SEGMENT_GEOMS:  # a segment along z, swept by a radius
                half, radius = d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g, 1], m.geom_size[g, 0]
            else:  # box, ellipsoid, mesh: every point lies within geom_rbound of the centre
                half, radius = np.zeros(3), m.geom_rbound[g]
            for end in (d.geom_xpos[g] + half, d.geom_xpos[g] - half):
                r = end - anchor
                levers[j] = max(levers[j], np.linalg.norm(r - (r @ axis) * axis) + radius)
    return np.maximum(levers, 1e-3)


def free_along_ray(
    world: CollisionWorld, q_c, j: int, sign: int, lever: float, d_min: float, limit: float, min_step: float, tol: float
) -> tuple[float, int]:
    """Largest e in [0, limit] with q_c + sign*e*u_j free for every perturbation up to e.

    Steps of (clearance - d_min) / lever (at least min_step) to the first colliding point, then
    bisection between the last free and the first colliding perturbation. Returns (e, checks).
    """
    q = np.array(q_c, dtype=float)
    free, checks = 0.0, 0
    while free < limit:
        q[j] = q_c[j] + sign * free
        clearance = world.min_distance(q) - d_min
        checks += 1
        trial = min(limit, free + max(clearance / lever, min_step))
        q[j] = q_c[j] + sign * trial
        checks += 1
        if world.min_distance(q) < d_min:
            return _bisect(world, q_c, j, sign, free, trial, d_min, tol, checks)
        free = trial
    return limit, checks


def _bisect(world, q_c, j, sign, free, hit, d_min, tol, checks):
    q = np.array(q_c, dtype=float)
    while hit - free > tol:
        mid = 0.5 * (free + hit)
        q[j] = q_c[j] + sign * mid
        checks += 1
        if world.min_distance(q) < d_min:
            hit = mid
        else:
            free = mid
    return free, checks


def per_joint_limits(world: CollisionWorld, q_c, s: BoundsSettings) -> tuple[np.ndarray, int]:
    """e_m: per joint the smaller of the two one-sided free perturbations (capped at w_max)."""
    q_c = np.asarray(q_c, dtype=float)
    levers = lever_arms(world, q_c)
    e_m = np.zeros(len(q_c))
    checks = 0
    for j in range(len(q_c)):
        sides = []
        for sign, room in ((+1, world.upper[j] - q_c[j]), (-1, q_c[j] - world.lower[j])):
            e, c = free_along_ray(world, q_c, j, sign, levers[j], s.d_min, min(room, s.w_max), s.min_step, s.tol)
            sides.append(e)
            checks += c
        e_m[j] = min(sides)
    return e_m, checks


# --- 3. Monte Carlo box ----------------------------------------------------------------------
@dataclass
class BoxSearch:
    """Result of the shrinking-box search at one configuration."""

    q_c: np.ndarray
    clearance: float
    e_m: np.ndarray
    w: np.ndarray
    samples: int
    rejections: int
    history: list  # (time since start s, samples so far, w) after every shrink
    rejected: np.ndarray  # the colliding samples dq, shape (rejections, n)
    elapsed_s: float


def shrink_to_exclude(w: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """The box shrunk just enough that dq lies on its boundary (no longer strictly inside)."""
    j = int(np.argmax(np.abs(dq) / w))
    w = w.copy()
    w[j] = abs(dq[j])
    return w


def monte_carlo_box(
    world: CollisionWorld, q_c, e_m, s: BoundsSettings, rng: np.random.Generator, clearance: float = float("nan")
) -> BoxSearch:
    """Sample dq uniformly in the box prod[-w, w], w starting at e_m; every colliding sample
    shrinks the box (docs/method.md, "The bound search", step 3). Budget: s.samples draws, or s.time_s of wall time."""
    q_c, w = np.asarray(q_c, dtype=float), np.asarray(e_m, dtype=float).copy()
    t0 = time.perf_counter()
    history, rejected, samples = [(0.0, 0, w.tolist())], [], 0
    if s.samples is not None and hasattr(world, "shrink_box"):  # the compiled loop, same draws
        w, samples = _shrink_compiled(world, q_c, w, s, rng, history, rejected), s.samples
    while _budget_left(s, samples, t0):
        dq = rng.uniform(-w, w)
        samples += 1
        q = np.clip(q_c + dq, world.lower, world.upper)  # the box never reaches past the joint limits
        if world.in_collision(q, s.d_min):
            w = shrink_to_exclude(w, dq)
            rejected.append(dq)
            history.append((time.perf_counter() - t0, samples, w.tolist()))
    n = len(q_c)
    return BoxSearch(
        q_c=q_c,
        clearance=clearance,
        e_m=np.asarray(e_m, float),
        w=w,
        samples=samples,
        rejections=len(rejected),
        history=history,
        rejected=np.asarray(rejected, float).reshape(-1, n),
        elapsed_s=time.perf_counter() - t0,
    )


def _shrink_compiled(world, q_c, w, s: BoundsSettings, rng, history: list, rejected: list) -> np.ndarray:
    """monte_carlo_box's loop in one call of world.shrink_box (MujocoCollisionWorld): the
    uniform doubles of all s.samples draws are taken at once (the stream rng.uniform(-w, w) would
    use, sample by sample), and the shrinks are replayed here from the hits for the history.
    History times are spread evenly over the call (the compiled loop keeps no clock)."""
    t0 = time.perf_counter()
    U = rng.random((s.samples, len(q_c)))
    w_end, hit = world.shrink_box(q_c, U, w, s.d_min)
    elapsed = time.perf_counter() - t0
    for i in np.flatnonzero(hit):
        dq = -w + (w - -w) * U[i]  # Generator.uniform(-w, w): low + (high - low) * u
        w = shrink_to_exclude(w, dq)
        rejected.append(dq)
        history.append((elapsed * (i + 1) / s.samples, int(i) + 1, w.tolist()))
    if not np.array_equal(w, w_end):
        raise RuntimeError("compiled Monte Carlo loop and its replay disagree")
    return w


def _budget_left(s: BoundsSettings, samples: int, t0: float) -> bool:
    if s.samples is not None:
        return samples < s.samples
    return time.perf_counter() - t0 < s.time_s


# --- 4. intersection over configurations near q_c ---------------------------------------------
def search_bounds(
    world: CollisionWorld, cache_q, cache_d, path, settings: BoundsSettings | None = None
) -> tuple[np.ndarray, list[BoxSearch]]:
    """w1 = elementwise minimum of the boxes found at q_c and its neighbours on the path."""
    s = settings or BoundsSettings()
    rng = np.random.default_rng(s.seed)
    searches = []
    for q, d in closest_configurations(cache_q, cache_d, path, s.configurations, s.neighbour_spacing):
        e_m, _ = per_joint_limits(world, q, s)
        if np.any(e_m <= 0):
            bad = [world.joints[j] for j in np.flatnonzero(e_m <= 0)]
            raise ValueError(
                f"configuration {np.round(q, 4).tolist()} (clearance {d:.4f} m) has no free "
                f"perturbation for {bad}: lower bounds.d_min or plan with a larger margin"
            )
        searches.append(monte_carlo_box(world, q, e_m, s, rng, clearance=d))
    w1 = np.min([b.w for b in searches], axis=0)
    return w1, searches


# --- beyond the paper: the tube along the whole trajectory ------------------------------------
@dataclass
class Certificate:
    w: np.ndarray
    free_fraction: float  # of the samples of the last round
    first_free_fraction: float  # of the box as it came from the search
    rounds: int
    samples: int
    collisions: int
    certified: bool


def certify_tube(world: CollisionWorld, Q, w, s: BoundsSettings, rng: np.random.Generator) -> Certificate:
    """Sample the box around `certify_points` points of the trajectory Q; with certify_shrink,
    every colliding sample shrinks the box (same rule as the search) and the round is repeated
    until one round is collision-free (or certify_rounds is reached)."""
    Q = np.asarray(Q, dtype=float)
    idx = np.unique(np.linspace(0, len(Q) - 1, max(1, s.certify_points)).round().astype(int))
    w = np.asarray(w, dtype=float).copy()
    fractions, total, collisions = [], 0, 0
    for rounds in range(1, s.certify_rounds + 1):  # noqa: B007 (the last round's number is returned)
        hits = 0
        if hasattr(world, "shrink_box"):  # the compiled loop over the round, same draws and order
            U = rng.random((len(idx) * s.certify_samples, len(w)))
            w, hit = world.shrink_box(np.repeat(Q[idx], s.certify_samples, axis=0), U, w, s.d_min, s.certify_shrink)
            hits = int(hit.sum())
        for q_d in Q[idx] if not hasattr(world, "shrink_box") else ():
            for _ in range(s.certify_samples):
                dq = rng.uniform(-w, w)
                if world.in_collision(np.clip(q_d + dq, world.lower, world.upper), s.d_min):
                    hits += 1
                    if s.certify_shrink:
                        w = shrink_to_exclude(w, dq)
        n = len(idx) * s.certify_samples
        total, collisions = total + n, collisions + hits
        fractions.append(1.0 - hits / max(n, 1))
        if hits == 0 or not s.certify_shrink:
            break
    return Certificate(
        w=w,
        free_fraction=fractions[-1],
        first_free_fraction=fractions[0],
        rounds=rounds,
        samples=total,
        collisions=collisions,
        certified=fractions[-1] == 1.0,
    )
