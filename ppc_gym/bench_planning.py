"""Planning benchmark (prints figures; not a timed test): `python -m ppc_gym.bench_planning`.

1. median planning time on the shelf (Case 2 settings, several seeds, each in a fresh process
   so that OMPL's seed holds);
2. how soon the Monte Carlo search with the paper's 5 s budget reaches the box it ends with;
3. bounds at q_c from the depth camera's point cloud (voxels as boxes) against exact geometry.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ppc_gym.planning.bounds import (
    BoundsSettings,
    closest_configurations,
    monte_carlo_box,
    per_joint_limits,
)
from ppc_gym.planning.collision import CollisionWorld
from ppc_gym.planning.planner import plan_in_process
from ppc_gym.tasks import load_task


def planning_times(task, seeds: int, algorithm: str | None) -> list[float]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    settings = task.planner
    if algorithm:
        settings = settings.model_copy(update={"algorithm": algorithm})
    times = []
    for seed in range(seeds):
        s = settings.model_copy(update={"seed": seed})
        with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
            result = pool.submit(plan_in_process, task.scene, task.joints, task.start, task.goal, s).result()
        times.append(result.planning_time_s)
        print(
            f"  seed {seed}: {result.planning_time_s:.2f} s, {len(result.cache)} states checked, "
            f"{len(result.path)} waypoints"
        )
    return times


def convergence(world, q_c, e_m, budget_s: float, seed: int):
    """Time at which the 5 s search last shrank its box, and when each joint got within 1 %."""
    box = monte_carlo_box(world, q_c, e_m, BoundsSettings(samples=None, time_s=budget_s), np.random.default_rng(seed))
    hist_t = np.array([h[0] for h in box.history])
    hist_w = np.array([h[2] for h in box.history])
    within = np.all(hist_w <= box.w * 1.01, axis=1)
    return box, float(hist_t[-1]), float(hist_t[np.argmax(within)])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="case2")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--algorithm", help="rrt, rrtconnect or rrtstar (default: the task's)")
    p.add_argument("--budget", type=float, default=5.0, help="Monte Carlo wall-time budget, s")
    p.add_argument("--no-pointcloud", action="store_true")
    args = p.parse_args(argv)
    task = load_task(args.task)

    print(f"1. planning on {task.scene} ({args.algorithm or task.planner.algorithm}):")
    times = planning_times(task, args.seeds, args.algorithm)
    print(f"   median {np.median(times):.2f} s, min {min(times):.2f}, max {max(times):.2f} over {len(times)} seeds")

    plan = plan_in_process(task.scene, task.joints, task.start, task.goal, task.planner)
    world = CollisionWorld.from_task(task)
    cq, cd = plan.cache.arrays()
    q_c, d_c = closest_configurations(cq, cd, plan.path, 1, 0.05)[0]
    t0 = time.perf_counter()
    e_m, checks = per_joint_limits(world, q_c, BoundsSettings())
    print(f"2. q_c clearance {d_c:.4f} m; per-joint search: {checks} checks in {time.perf_counter() - t0:.2f} s")
    print(f"   e_m = {np.round(e_m, 4).tolist()}")
    box, last, close = convergence(world, q_c, e_m, args.budget, seed=0)
    print(
        f"   {args.budget:.0f} s Monte Carlo: {box.samples} samples, {box.rejections} rejections; "
        f"final box reached at {last:.2f} s, every joint within 1 % of it at {close:.2f} s"
    )
    print(f"   w = {np.round(box.w, 4).tolist()}")

    if not args.no_pointcloud:
        from ppc_gym.planning.pointcloud import depth_points, point_cloud_world

        points = depth_points(task.scene, task.joints, q=task.start)
        for res in (0.02, 0.01):
            cloud = point_cloud_world(task.scene, task.joints, points, res, kind="boxes")
            s = BoundsSettings(samples=300)
            e_pc, _ = per_joint_limits(cloud, q_c, s)
            w_pc = monte_carlo_box(cloud, q_c, e_pc, s, np.random.default_rng(0)).w
            w_ex = monte_carlo_box(world, q_c, e_m, s, np.random.default_rng(0)).w
            print(
                f"3. point cloud, {len(points)} points, {res * 1000:.0f} mm voxels ({len(cloud.obstacle_names)} boxes): "
                f"clearance at q_c {cloud.min_distance(q_c):.4f} m (exact {world.min_distance(q_c):.4f})"
            )
            print(
                f"   e_m cloud {np.round(e_pc, 4).tolist()}\n   w   cloud {np.round(w_pc, 4).tolist()}"
                f"\n   w   exact {np.round(w_ex, 4).tolist()} (300 samples each)"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
