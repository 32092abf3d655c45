"""MuJoCo-native collision world against the FCL reference on the shelf task."""

from dataclasses import replace

import numpy as np
import pytest

from ppc_gym import compiled
from ppc_gym.planning.bounds import BoundsSettings, certify_tube, monte_carlo_box, search_bounds
from ppc_gym.planning.collision import CollisionWorld
from ppc_gym.planning.mj_collision import MujocoCollisionWorld, collision_world
from ppc_gym.planning.pipeline import cache_key
from ppc_gym.planning.planner import PlannerSettings, plan_reproducibly
from ppc_gym.tasks import load_task

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba or the mjData layout probe unavailable")


@pytest.fixture(scope="module")
def shelf():
    task = load_task("case2")
    return task, CollisionWorld.from_task(task), MujocoCollisionWorld.from_task(task)


def _samples(task, world, count=300, spread=0.3, seed=0):
    rng = np.random.default_rng(seed)
    q = task.reference(1e-3).q
    Q = q[rng.integers(0, len(q), count)] + rng.uniform(-spread, spread, (count, task.n))
    return np.clip(Q, world.lower, world.upper)


def test_same_pairs_distances_and_collision_verdicts_as_fcl(shelf):
    task, fcl_world, mj_world = shelf
    assert mj_world.links == fcl_world.links and sorted(mj_world.obstacle_names) == sorted(fcl_world.obstacle_names)
    Q = _samples(task, fcl_world)
    d_fcl, d_mj = fcl_world.min_distances(Q), mj_world.min_distances(Q)
    free = d_fcl > 0
    assert 20 < free.sum() < len(Q)  # both free and colliding samples are compared
    np.testing.assert_allclose(d_mj[free], d_fcl[free], atol=1e-4)  # FCL's negative values are only bounds
    assert np.array_equal(d_mj < 0, d_fcl < 0)
    for margin in (0.0, 0.02):
        assert [mj_world.in_collision(q, margin) for q in Q] == [fcl_world.in_collision(q, margin) for q in Q]
    near = Q[np.argmin(np.abs(d_fcl))]
    assert mj_world.closest(near).distance == pytest.approx(d_mj[np.argmin(np.abs(d_fcl))], abs=1e-12)


def test_compiled_monte_carlo_equals_its_python_loop(shelf):
    """world.shrink_box (one compiled call) draws, judges and shrinks as the per-sample loop."""
    task, _, mj_world = shelf

    class PerSample:  # the same world without shrink_box: bounds.py takes its Python loop
        def __getattr__(self, key):
            if key == "shrink_box":
                raise AttributeError(key)
            return getattr(mj_world, key)

    q_c = np.asarray(task.start, float)
    e_m = np.full(task.n, 0.3)
    s = BoundsSettings(samples=400)
    fast = monte_carlo_box(mj_world, q_c, e_m, s, np.random.default_rng(4))
    slow = monte_carlo_box(PerSample(), q_c, e_m, s, np.random.default_rng(4))
    assert fast.rejections == slow.rejections > 0
    np.testing.assert_array_equal(fast.w, slow.w)
    np.testing.assert_array_equal(fast.rejected, slow.rejected)
    assert [h[1:] for h in fast.history] == [h[1:] for h in slow.history]


def test_both_worlds_plan_the_same_rrtconnect_path_and_give_the_same_boxes(shelf):
    task, fcl_world, mj_world = shelf
    planner_s, bounds_s = task.planner, task.bounds
    assert planner_s.algorithm == "rrtconnect" and planner_s.collision == "fcl"
    args = (task.scene, task.joints, task.start, task.goal)
    plan_fcl = plan_reproducibly(*args, planner_s)
    plan_mj = plan_reproducibly(*args, planner_s.model_copy(update={"collision": "mujoco"}))
    np.testing.assert_array_equal(plan_mj.path, plan_fcl.path)
    assert len(plan_mj.cache) == len(plan_fcl.cache)
    cache_q, cache_d = plan_fcl.cache.arrays()
    reference = task.reference(1e-3)
    boxes = {}
    for name, world in (("fcl", fcl_world), ("mujoco", mj_world)):
        w, _ = search_bounds(world, cache_q, cache_d, plan_fcl.path, bounds_s)
        cert = certify_tube(world, reference.q, w, bounds_s, np.random.default_rng(bounds_s.seed + 1000))
        boxes[name] = (w, cert.w)
    np.testing.assert_allclose(boxes["mujoco"][0], boxes["fcl"][0], rtol=0, atol=1e-5)
    np.testing.assert_allclose(boxes["mujoco"][1], boxes["fcl"][1], rtol=0, atol=1e-5)
    np.testing.assert_allclose(boxes["fcl"][1], task.w1(1e-3), rtol=0, atol=1e-12)  # the shipped w1


def test_collision_setting_is_validated_and_keyed():
    task = load_task("case2")
    explicit_fcl = replace(task, planner=task.planner.model_copy(update={"collision": "fcl"}))
    mujoco = replace(task, planner=task.planner.model_copy(update={"collision": "mujoco"}))
    assert cache_key(explicit_fcl, 1e-3) == cache_key(task, 1e-3)  # shipped entries stay valid
    assert cache_key(mujoco, 1e-3) != cache_key(task, 1e-3)  # other results: another entry
    with pytest.raises(ValueError, match="planner: key 'collision': expected 'fcl' or 'mujoco', given 'bullet'"):
        PlannerSettings.from_dict({"collision": "bullet"}, "planner")
    with pytest.raises(ValueError, match="collision backend must be 'fcl' or 'mujoco', got 'ode'"):
        collision_world("ode", task.scene, task.joints)
