"""FCL's capsule-box and capsule-cylinder distances depend on the argument order (its GJK stops early
in one order or the other); the collision world must give the true distance whatever order its
manager calls. Truth: MuJoCo's mj_geomDistance, and for a capsule its axis densely sampled, each
point's distance to the box or cylinder exact.

Both tests fail today and are marked so: the fix (each candidate pair measured in both orders, the
smaller kept; ~5-8 % slower min_distance) moves a pinned shelf figure in a fresh planning cache, which
the lead is to decide on (docs/arms.md, "FCL distances and argument order")."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from ppc_gym.planning.collision import CollisionWorld
from ppc_gym.tasks import load_task

MESH_ARM = str(Path(__file__).parent / "assets" / "mesh_link_arm.xml")
# poses where FCL's default manager callback was off (found by scanning random poses):
# the mesh arm's upper-arm capsule to the block, 0.5132 m for a true 0.5015 m
MESH_ARM_WRONG = [[-1.3642120323331013, 0.6159357234302121]]
# Baxter's lower_shoulder capsule to the torso cylinder, 0.0689 m for a true 0.0659 m
SHELF_WRONG = [
    [
        0.29169965699270034,
        -1.2339498996326463,
        0.24228513115451153,
        1.9446271913792343,
        -0.16459282009069365,
        -0.5765913386126751,
        -0.01410806009883439,
    ],
    [
        0.29172812407055954,
        -1.2309322283089426,
        0.2685288057511926,
        2.310381223975569,
        0.04216566545072842,
        -0.5892731431581397,
        -0.16016218752392392,
    ],
]


def _sampled_capsule_distance(model, data, capsule: int, other: int) -> float:
    """Distance of a capsule to a box or cylinder: its axis at 20001 points, each point's exact distance."""
    radius, half_length = model.geom_size[capsule][:2]
    axis = data.geom_xmat[capsule].reshape(3, 3)[:, 2]
    points = data.geom_xpos[capsule] + np.outer(np.linspace(-half_length, half_length, 20001), axis)
    local = (points - data.geom_xpos[other]) @ data.geom_xmat[other].reshape(3, 3)
    size = model.geom_size[other]
    if model.geom_type[other] == mujoco.mjtGeom.mjGEOM_BOX:
        gap = np.linalg.norm(np.maximum(np.abs(local) - size, 0.0), axis=1)
    else:  # cylinder: radial and axial gaps
        gap = np.hypot(
            np.maximum(np.hypot(local[:, 0], local[:, 1]) - size[0], 0.0),
            np.maximum(np.abs(local[:, 2]) - size[1], 0.0),
        )
    return float(gap.min() - radius)


def _mujoco_distances(world):
    """Per link at the posed configuration: MuJoCo's distance to its nearest obstacle (planes left out)."""
    m, d = world.model, world.data
    obstacles = {name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name) for name in world.obstacle_names}
    return {
        link: min(
            mujoco.mj_geomDistance(m, d, link_g, g, 10.0, None)
            for name, g in obstacles.items()
            if (link, name) not in world._skip and m.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE
        )
        for link_g, link in zip(world.link_geoms, world.links)
    }


def _assert_true_distances(world, Q):
    """FCL's distance of every link (the FCL part of link_distance: planes are closed-form half-spaces)
    equals MuJoCo's and, for a capsule, the sampled one to the obstacle it names; returns how many
    were compared."""
    m = world.model
    compared = 0
    for q in Q:
        world.pose(q)
        for i, (link, mj) in enumerate(_mujoco_distances(world).items()):
            d, nearest = world._fcl_link_distance(i)
            if mj <= 1e-4:  # penetrations: FCL bounds their depth only
                continue
            assert d == pytest.approx(mj, abs=2e-4), (list(q), link, nearest)
            link_g = world.link_geoms[i]
            if m.geom_type[link_g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
                other = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, nearest)
                assert d == pytest.approx(_sampled_capsule_distance(m, world.data, link_g, other), abs=2e-4)
            compared += 1
    return compared


def test_mesh_arm_distances_are_the_true_ones_whatever_the_argument_order():
    world = CollisionWorld(MESH_ARM, ["shoulder", "elbow"])
    Q = np.vstack([MESH_ARM_WRONG, np.random.default_rng(0).uniform(-2.5, 2.5, (300, 2))])
    assert _assert_true_distances(world, Q) > 500


def test_shelf_distances_are_the_true_ones_whatever_the_argument_order():
    task = load_task("case2")
    world = CollisionWorld.from_task(task)
    rng = np.random.default_rng(1)
    q = task.reference(1e-3).q
    Q = np.clip(q[rng.integers(0, len(q), 60)] + rng.uniform(-0.3, 0.3, (60, task.n)), world.lower, world.upper)
    assert _assert_true_distances(world, np.vstack([SHELF_WRONG, Q])) > 300
    world.pose(SHELF_WRONG[0])  # the obstacle named is the nearest one, at its true distance
    assert world.link_distance(world.links.index("lower_shoulder")) == pytest.approx((0.0659, "torso"), abs=1e-4)
