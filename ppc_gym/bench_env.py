"""Benchmark: the closed loop (plant + PPC law) and the env against bare mujoco.mj_step.

    python -m ppc_gym.bench_env [--env BaxterFreeSinePPC-v0] [--seconds 10] [--repeat 3]

Bare stepping replays the torques the closed loop applied, from the same start, so that both
visit the same states (MuJoCo's cost depends on the contacts and the configuration). Prints the
best of `repeat` runs for each.
"""
from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np


def _best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def bench(env_id: str = "BaxterFreeSinePPC-v0", seconds: float = 10.0, repeat: int = 3) -> dict:
    import gymnasium as gym

    import ppc_gym  # noqa: F401

    env = gym.make(env_id, duration_s=seconds, terminate_on_domain_violation=False).unwrapped
    action = env.gains_to_action(**env.initial_gains)

    def episode():
        env.reset(seed=0)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated

    t_env = _best(episode, repeat)
    steps, decisions = env.loop.k, int(np.ceil(env.loop.k / env.decision_interval))
    loop = env.loop

    def closed_loop():
        loop.reset(seed=0)
        loop.run()

    t_loop = _best(closed_loop, repeat)
    plant, model, data = env.plant, env.plant.model, env.plant.data
    tau = loop.arrays(keys=("tau",))["tau"] / plant.torque_per_ctrl  # as ctrl (joint torque / gear)

    def bare():
        plant.reset(env.reference.q[0])
        ctrl, idx = data.ctrl, plant.actuators
        for row in tau:
            ctrl[idx] = row
            mujoco.mj_step(model, data)

    t_bare = _best(bare, repeat)
    return {"env": env_id, "physics_steps": steps, "env_steps": decisions,
            "bare_us_per_step": 1e6 * t_bare / steps, "loop_us_per_step": 1e6 * t_loop / steps,
            "env_us_per_physics_step": 1e6 * t_env / steps, "env_steps_per_s": decisions / t_env,
            "env_physics_steps_per_s": steps / t_env, "bare_steps_per_s": steps / t_bare,
            "loop_over_bare": t_loop / t_bare, "env_over_bare": t_env / t_bare}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="BaxterFreeSinePPC-v0")
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    r = bench(args.env, args.seconds, args.repeat)
    print(f"{r['env']}: {r['physics_steps']} physics steps, {r['env_steps']} env steps (best of {args.repeat})")
    print(f"  bare mj_step (replayed torques) {r['bare_us_per_step']:7.1f} us/step  {r['bare_steps_per_s']:9.0f} steps/s")
    print(f"  closed loop (plant + law)       {r['loop_us_per_step']:7.1f} us/step  ratio {r['loop_over_bare']:.2f}x")
    print(f"  env (loop + decisions)          {r['env_us_per_physics_step']:7.1f} us/step  ratio {r['env_over_bare']:.2f}x"
          f"  {r['env_steps_per_s']:.0f} env steps/s, {r['env_physics_steps_per_s']:.0f} physics steps/s")


if __name__ == "__main__":
    main()
