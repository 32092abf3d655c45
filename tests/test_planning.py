"""Planning layer: FCL world, OMPL planner, trajectory, Monte Carlo bounds, Case 2 pipeline."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # read when mujoco is imported: headless rendering

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("fcl")

from ppc_gym.planning.bounds import (
    BoundsSettings,
    closest_configurations,
    free_along_ray,
    lever_arms,
    monte_carlo_box,
    per_joint_limits,
)
from ppc_gym.planning.collision import CollisionWorld
from ppc_gym.planning.planner import PlanningError, Planner, PlannerSettings, interpolate

# A planar two-link arm about z at the origin: link1 a capsule from x=0.1 to 0.6 (r 0.05), link2
# beyond it. Walls: a box whose lower face is y = 0.2 and one whose upper face is y = -0.35.
TOY = """
<mujoco>
  <compiler angle="radian"/>
  <default><geom contype="1" conaffinity="2"/>
    <default class="obstacle"><geom contype="2" conaffinity="1"/></default></default>
  <worldbody>
    <geom name="wall_up" class="obstacle" type="box" pos="0 0.7 0" size="2 0.5 0.5"/>
    <geom name="wall_down" class="obstacle" type="box" pos="0 -0.85 0" size="2 0.5 0.5"/>
    {extra}
    <body name="link1">
      <joint name="j1" axis="0 0 1" range="-1 1"/>
      <geom name="link1" type="capsule" size="0.05" fromto="0.1 0 0 0.6 0 0"/>
    </body>
  </worldbody>
</mujoco>
"""
H, R, TIP = 0.2, 0.05, 0.6


def toy_world(extra=""):
    return CollisionWorld(mujoco.MjModel.from_xml_string(TOY.format(extra=extra)), ["j1"])


def test_fcl_distance_matches_analytic_capsule_to_box():
    world = toy_world()
    for theta in (0.0, 0.1, 0.2):
        expected = H - TIP * np.sin(theta) - R  # the tip's sphere is the closest point to the wall
        assert world.min_distance([theta]) == pytest.approx(expected, abs=1e-6)
    assert world.min_distance([-0.3]) == pytest.approx(0.35 - TIP * np.sin(0.3) - R, abs=1e-6)
    assert world.in_collision([0.3]) and not world.in_collision([0.0])
    assert world.closest([0.3]).obstacle == "wall_up"


def test_bisection_finds_known_limit():
    world = toy_world()
    s = BoundsSettings()
    e_m, _ = per_joint_limits(world, np.array([0.0]), s)
    assert e_m[0] == pytest.approx(np.arcsin((H - R) / TIP), abs=2 * s.tol)


def test_ray_stepping_does_not_jump_a_thin_obstacle():
    # a 4 mm board across the tip's arc at 0.2 rad, in front of the wall (contact at 0.2527 rad)
    a = 0.15
    c = TIP * np.array([np.cos(a), np.sin(a)]) + np.array([0.0, 0.06])
    world = toy_world(f'<geom name="thin" class="obstacle" type="box" pos="{c[0]} {c[1]} 0" size="0.1 0.002 0.1"/>')
    lever = lever_arms(world, np.array([0.0]))[0]
    assert lever == pytest.approx(TIP + R, abs=1e-9)
    e, _ = free_along_ray(world, np.array([0.0]), 0, +1, lever, 0.0, 1.0, min_step=0.05, tol=1e-5)
    assert e < 0.2 and world.closest([e + 1e-3]).obstacle == "thin"


def test_monte_carlo_box_excludes_every_colliding_sample():
    world = CollisionWorld("shelf.xml", JOINTS)
    rng = np.random.default_rng(3)
    q_c = np.array(START)
    s = BoundsSettings(samples=400)
    box = monte_carlo_box(world, q_c, np.full(7, 0.2), s, rng)
    assert box.rejections > 0 and box.samples == 400
    for dq in box.rejected:
        assert np.any(np.abs(dq) >= box.w - 1e-15), "a colliding sample is strictly inside the final box"
    assert np.all(box.w <= 0.2)


JOINTS = ["right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1", "right_w2"]
START = [0.0, -1.278, 0.0, 2.016, 0.0, -0.737, 0.0]
GOAL = [-0.934, 0.19, 0.979, 1.898, -0.627, -1.175, 0.0]  # envs/BaxterShelfPPC-v0.yaml


def test_fcl_world_agrees_with_mujoco_geometry():
    world = CollisionWorld("shelf.xml", JOINTS)
    m, d = world.model, mujoco.MjData(world.model)
    obstacles = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in world.obstacle_names]
    rng = np.random.default_rng(0)
    checked = 0
    for q in rng.uniform(world.lower, world.upper, (25, 7)):
        d.qpos[world.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        dist = world.link_distances(q)
        for link, g in zip(world.links, world.link_geoms):
            pairs = [
                o
                for o, name in zip(obstacles, world.obstacle_names)
                if (link, name) not in world._skip and m.geom_type[o] != mujoco.mjtGeom.mjGEOM_PLANE
            ]
            ref = min(mujoco.mj_geomDistance(m, d, g, o, 10.0, None) for o in pairs)
            if ref > 0.002 and dist[link] < 1.0:  # free pairs: MuJoCo's distance is exact there
                assert dist[link] == pytest.approx(ref, abs=1e-3), link
                checked += 1
            elif ref < -0.002:
                assert dist[link] < 0, link
    assert checked > 50


def test_endpoint_errors_name_the_cause():
    world = CollisionWorld("shelf.xml", JOINTS)
    planner = Planner(world, PlannerSettings(algorithm="rrtconnect", time_limit_s=1.0))
    with pytest.raises(PlanningError, match="right_s1"):
        planner.plan(np.array(START) + [0, -2, 0, 0, 0, 0, 0], START)
    with pytest.raises(PlanningError, match=r"goal is in collision: link '\w+' .* obstacle 'board_1'"):
        planner.plan(START, np.zeros(7))
    with pytest.raises(ValueError, match="algorithm"):
        PlannerSettings.from_dict({"algorithm": "prm"})
    hurried = Planner(world, PlannerSettings(algorithm="rrt", max_checks=50, simplify_steps=0))
    with pytest.raises(PlanningError, match=r"no path .* in \d+ states checked \(planner.max_checks = 50"):
        hurried.plan(START, GOAL)  # the shelf task needs thousands of states, not 50
    slow = Planner(world, PlannerSettings(algorithm="rrt", time_limit_s=0.01))
    with pytest.raises(PlanningError, match="stopped by the wall-clock safety net planner.time_limit_s = 0.01 s"):
        slow.plan(START, GOAL)  # the clock only ever aborts: an error, never a path cut short
    with pytest.raises(ValueError, match="simplify_s is no longer a setting.*simplify_steps"):
        PlannerSettings.from_dict({"simplify_s": 2.0})


def test_planned_path_is_free_and_cached():
    world = toy_world()
    result = Planner(world, PlannerSettings(algorithm="rrt", time_limit_s=2.0, margin=0.01, seed=7)).plan([-0.3], [0.1])
    assert result.path[0, 0] == -0.3 and result.path[-1, 0] == 0.1
    assert world.min_distances(interpolate(result.path, 0.001)).min() >= 0.01
    q, dist = result.cache.arrays()
    assert len(dist) > 0 and np.allclose(dist, world.min_distances(q))
    q_c, d_c = closest_configurations(q, dist, result.path, 1, 0.05)[0]
    assert d_c == pytest.approx(min(world.min_distance(result.path[0]), world.min_distance(result.path[-1])), abs=0.02)


@pytest.fixture(scope="module")
def case2_small(tmp_path_factory):
    from dataclasses import replace

    from ppc_gym.planning.pipeline import plan_task
    from ppc_gym.tasks import load_task

    with pytest.MonkeyPatch.context() as mp:  # a private cache, for this module only
        mp.setenv("PPC_GYM_CACHE", str(tmp_path_factory.mktemp("cache")))
        task = load_task("case2")
        bounds = task.bounds.model_copy(
            update={"samples": 200, "certify_points": 10, "certify_samples": 10, "configurations": 2}
        )
        task = replace(task, bounds=bounds)
        yield task, plan_task(task, 1e-3)


def test_case2_pipeline_small_budget(case2_small):
    import json

    task, out = case2_small
    ref, w1, report = out["reference"], out["w1"], out["report"]
    json.dumps(report, allow_nan=False)
    assert w1.shape == (7,) and np.all(w1 > 0) and np.all(w1 <= 0.5)
    np.testing.assert_allclose(ref.q[0], task.start, atol=1e-9)
    np.testing.assert_allclose(ref.q[-1], task.goal, atol=1e-6)
    assert np.all(ref.dq[0] == 0) and np.all(np.abs(ref.dq[-1]) < 1e-9)
    assert np.all(np.abs(ref.dq).max(axis=0) <= np.asarray(task.speed_limit) + 1e-6)
    assert np.abs(np.diff(ref.dq, axis=0)).max() / ref.dt <= 2.0 * 1.05  # acceleration limit
    world = CollisionWorld.from_task(task)
    path = np.asarray(report["planner"]["waypoints"])
    assert world.min_distances(interpolate(path, 0.01)).min() >= task.planner.margin
    assert world.min_distances(ref.q[::20]).min() > 0
    assert report["clearance"] == pytest.approx(world.min_distance(report["q_c"]), abs=1e-9)
    assert report["samples"] == 400


def test_case2_pipeline_is_cached_and_deterministic(case2_small):
    from ppc_gym.planning.pipeline import plan_task

    task, first = case2_small
    again = plan_task(task, 1e-3)  # from the disk cache
    np.testing.assert_array_equal(again["w1"], first["w1"])
    np.testing.assert_array_equal(again["reference"].q, first["reference"].q)
    fresh = plan_task(task, 1e-3, use_cache=False)  # recomputed (planner in a fresh process)
    np.testing.assert_allclose(fresh["report"]["planner"]["waypoints"], first["report"]["planner"]["waypoints"])
    np.testing.assert_array_equal(fresh["w1"], first["w1"])


def test_point_cloud_voxels_are_conservative_near_exact_geometry():
    from ppc_gym.planning.pointcloud import depth_points, point_cloud_world

    points = depth_points("shelf.xml", JOINTS, q=START, width=160, height=120)
    assert len(points) > 1000
    exact = CollisionWorld("shelf.xml", JOINTS)
    # every point lies on an obstacle surface (the camera sees nothing else once the floor is dropped)
    probe = points[:: max(1, len(points) // 200)]
    res = 0.03
    cloud = point_cloud_world("shelf.xml", JOINTS, probe, res, kind="boxes")
    rng = np.random.default_rng(1)
    for q in rng.uniform(exact.lower, exact.upper, (10, 7)):
        # a voxel reaches at most res*sqrt(3) beyond the surface point inside it
        assert cloud.min_distance(q) >= exact.min_distance(q) - res * np.sqrt(3) - 1e-6
