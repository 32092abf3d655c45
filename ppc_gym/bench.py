"""Speed benchmark (prints figures; not a timed test): `python -m ppc_gym.bench [--quick]`.

Every figure of issue 10 as a ratio measured in this run, with its aim beside it:

  1. closed loop / bare mj_step stepping in C (same model, same torques replayed);
  2. env (default decision interval) / bare;
  3. batched physics steps/s per core (evaluate_many, N gain sets), and 2 threads / 1;
  4. an Optuna-like trial on Case 1 (two payloads x 10 s) through evaluate_many;
  5. bound search + certificate on the shelf task, MuJoCo world against FCL, same box;
  6. RRTConnect on the shelf, MuJoCo validity (median over seeds) against FCL, same path;
  7. the vector env (PPCVecEnv) against SB3's DummyVecEnv and SubprocVecEnv, and bare.

Best of `--repeat` for the short figures; times vary with the machine's load, ratios much less.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import mujoco
import numpy as np


def _best(fn, repeat: int) -> float:
    return _interleaved({"fn": fn}, repeat)["fn"]


# The clock of the one-thread figures (1 and 2): "cpu", the process's CPU time, counts no time the
# process waits for a core, so that their ratios hold on a loaded machine; "wall" as the others.
CLOCKS = {"cpu": time.process_time, "wall": time.perf_counter}
_single_thread_clock = CLOCKS["cpu"]


def _interleaved(fns: dict, repeat: int, clock=time.perf_counter) -> dict:
    """Best time of each function, run in turns (A, B, A, B, ...) so that a burst of load from
    other processes hits all of them alike."""
    times = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            start = clock()
            fn()
            times[name].append(clock() - start)
    return {name: min(t) for name, t in times.items()}


def _loop(task, compiled: bool, options=None):
    from ppc_gym.experiment import make_plant, resolve_gains
    from ppc_gym.rollout import ClosedLoop
    from ppc_gym.control.gain_sets import build_controller

    plant = make_plant(task, options, 0)
    law = build_controller(resolve_gains(task, "ppc"), plant.n, task.w1(plant.dt), plant.dt, plant.effort_limit)
    return ClosedLoop(plant, law, task.reference(plant.dt), compiled=compiled)


def closed_loop(task, repeat: int) -> dict:
    """Figure 1: the compiled and the Python closed loop against bare stepping (C and Python)."""
    from ppc_gym import compiled

    fast, slow = _loop(task, True), _loop(task, False)

    def run(loop):
        loop.reset(seed=0)
        loop.run()

    run(fast)
    plant = fast.plant
    tau = fast.arrays(keys=("tau",))["tau"] / plant.torque_per_ctrl  # as ctrl (joint torque / gear)
    m, d, adr = plant.model, plant.data, plant.actuators.astype(np.int64)

    def bare_c():
        plant.reset(fast.reference.q[0])
        compiled.replay(m._address, d._address, d.ctrl, adr, tau)

    def bare_py():
        plant.reset(fast.reference.q[0])
        ctrl = d.ctrl
        for row in tau:
            ctrl[adr] = row
            mujoco.mj_step(m, d)

    best = _interleaved(
        {"loop": lambda: run(fast), "bare_c": bare_c, "loop_py": lambda: run(slow), "bare_py": bare_py},
        repeat,
        _single_thread_clock,
    )
    return {"steps": len(tau), **best}


def env_figures(env_id: str, seconds: float, repeat: int, clock=None) -> dict:
    """Figure 2: an env episode at the default decision interval, and the same episode as compiled
    chunks of that interval alone (ClosedLoop.run_chunk, the env's inner loop)."""
    import gymnasium as gym

    import ppc_gym  # noqa: F401
    from ppc_gym import compiled
    from ppc_gym.rollout import ClosedLoop, EventRule

    env = gym.make(env_id, duration_s=seconds, terminate_on_domain_violation=False).unwrapped
    action = env.gains_to_action(**env.initial_gains)

    def episode():
        env.reset(seed=0)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated

    loop = ClosedLoop(env.plant, env.law, env.reference, record_lambda=False)
    rule = EventRule(t_u=env.t_u, stop_on_domain=False)

    def chunks():
        loop.reset(seed=0)
        while loop.k < loop.steps:
            loop.run_chunk(env.decision_interval, rule)

    chunks()
    p = env.plant
    tau = loop.arrays(keys=("tau",))["tau"] / p.torque_per_ctrl  # as ctrl (joint torque / gear)

    def bare_c():
        p.reset(env.reference.q[0])
        compiled.replay(p.model._address, p.data._address, p.data.ctrl, p.actuators.astype(np.int64), tau)

    best = _interleaved({"env": episode, "chunks": chunks, "bare_c": bare_c}, repeat, clock or _single_thread_clock)
    return {"steps": len(tau), "decision_interval": env.decision_interval, **best}


def batch_figures(task, n: int, seconds: float) -> dict:
    """Figure 3: evaluate_many over n gain sets (c scaled 0.8..1.2) on one and on two threads."""
    from ppc_gym.batch import evaluate_many
    from ppc_gym.experiment import resolve_gains

    short = replace(task, duration_s=seconds)
    base = resolve_gains(task, "ppc")
    gains = [
        replace(
            base,
            name=f"{base.name}_{i}",
            values={**base.values, "c": (np.asarray(base.values["c"], float) * f).tolist()},
        )
        for i, f in enumerate(np.linspace(0.8, 1.2, n))
    ]
    evaluate_many(short, gains[:1], [0.0])  # plan and compile outside the timing
    steps = n * short.reference(1e-3).steps
    out = {"n": n, "steps": steps}
    for workers in (1, 2):
        start = time.perf_counter()
        evaluate_many(short, gains, [0.0], workers=workers)
        out[workers] = time.perf_counter() - start
    return out


def thread_figures(task, n: int, seconds: float, repeat: int) -> dict:
    """Figure 3b: n compiled closed loops (one plant each, the whole run in one compiled call) on one
    thread and on two: what the GIL leaves of the physics' parallelism, with no Python per run."""
    from concurrent.futures import ThreadPoolExecutor

    short = replace(task, duration_s=seconds)
    loops = [_loop(short, True) for _ in range(n)]

    def run(share):
        for loop in share:
            loop.reset(seed=0)
            loop.run()

    pool = ThreadPoolExecutor(2)

    def two():
        list(pool.map(run, (loops[0::2], loops[1::2])))

    run(loops)  # compile outside the timing
    best = _interleaved({1: lambda: run(loops), 2: two}, repeat)
    cpu = {}  # CPU seconds the process got per wall second: above 1 only where two cores were free to it
    for threads, fn in ((1, lambda: run(loops)), (2, two)):
        wall, clock = time.perf_counter(), time.process_time()
        fn()
        cpu[threads] = (time.process_time() - clock) / (time.perf_counter() - wall)
    pool.shutdown()
    return {"n": n, "steps": sum(loop.steps for loop in loops), "cpu": cpu, **best}


def vector_figures(env_id: str, n_envs: int, steps: int, repeat: int) -> dict:
    """Figure 7: env steps/s of n_envs copies as PPCVecEnv (1 and 2 worker threads), SB3's DummyVecEnv
    and SubprocVecEnv (one process per env), the same actions (the task's gains), auto-reset; and
    the time of the same physics steps bare, in C."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    import ppc_gym  # noqa: F401
    from ppc_gym.envs.vector import PPCVecEnv

    kwargs = {"terminate_on_domain_violation": False}
    fns = [lambda: gym.make(f"ppc_gym:{env_id}", **kwargs) for _ in range(n_envs)]  # a subprocess imports ppc_gym
    probe = gym.make(env_id, **kwargs).unwrapped
    actions = np.tile(probe.gains_to_action(**probe.initial_gains), (n_envs, 1))
    venvs = {
        "ppc_1": PPCVecEnv(fns, workers=1),
        "ppc_2": PPCVecEnv(fns, workers=2),
        "dummy": DummyVecEnv(fns),
        "subproc": SubprocVecEnv(fns),
    }

    def stepping(venv):
        def go():
            venv.reset()
            for _ in range(steps):
                venv.step(actions)

        return go

    for venv in venvs.values():
        stepping(venv)()  # compile and warm up outside the timing
    best = _interleaved({name: stepping(venv) for name, venv in venvs.items()}, repeat)
    for venv in venvs.values():
        venv.close()
    e = env_figures(env_id, steps * probe.dt, repeat, time.perf_counter)  # bare stepping of one env's steps, in C
    return {
        "n_envs": n_envs,
        "steps": steps,
        "bare": e["bare_c"] * n_envs * steps * probe.frame_skip / e["steps"],
        **best,
    }


def trial_figures(task, repeat: int) -> dict:
    """Figure 4: an Optuna trial's evaluation on Case 1: the paper's gains at 0 and 1.8 kg, 10 s
    each, through evaluate_many; and the same two runs through the Python loop."""
    from ppc_gym.batch import evaluate_many
    from ppc_gym.experiment import resolve_gains

    gains = resolve_gains(task, "ppc")
    t_trial = _best(lambda: evaluate_many(task, [gains], [0.0, 1.8]), repeat)
    slow = _loop(task, False)

    def python_trial():
        for payload in (0.0, 1.8):
            slow.reset(payload_kg=payload, seed=0)
            slow.run()

    return {"trial": t_trial, "python_loops": _best(python_trial, 1)}


def bounds_figures(task, with_fcl: bool) -> dict:
    """Figure 5: search_bounds + certify_tube with the task's settings, on the path planned with
    MuJoCo validity (the same path as FCL's, tests/test_mj_collision.py)."""
    from ppc_gym.planning.bounds import certify_tube, search_bounds
    from ppc_gym.planning.mj_collision import collision_world
    from ppc_gym.planning.planner import plan_reproducibly

    bounds_s = task.bounds
    plan = plan_reproducibly(
        task.scene, task.joints, task.start, task.goal, task.planner.model_copy(update={"collision": "mujoco"})
    )
    cache_q, cache_d = plan.cache.arrays()
    reference = task.reference(1e-3)
    out = {}
    for backend in ("mujoco", "fcl") if with_fcl else ("mujoco",):
        world = collision_world(backend, task.scene, task.joints)
        world.min_distance(reference.q[0])  # load and compile outside the timing
        start = time.perf_counter()
        w, _ = search_bounds(world, cache_q, cache_d, plan.path, bounds_s)
        cert = certify_tube(world, reference.q, w, bounds_s, np.random.default_rng(bounds_s.seed + 1000))
        out[backend] = (time.perf_counter() - start, cert.w)
    return out


def _plan_in_fresh_process(task, settings):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from ppc_gym.planning.planner import plan_in_process

    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        return pool.submit(plan_in_process, task.scene, task.joints, task.start, task.goal, settings).result()


def planning_figures(task, seeds: int, with_fcl: bool) -> dict:
    """Figure 6: RRTConnect planning times with MuJoCo validity over seeds (each in a fresh
    process, so that OMPL's seed holds), and FCL's for seed 0 with its path."""
    settings = task.planner.model_copy(update={"algorithm": "rrtconnect"})
    mj = [
        _plan_in_fresh_process(task, settings.model_copy(update={"collision": "mujoco", "seed": s}))
        for s in range(seeds)
    ]
    out = {"mujoco": [p.planning_time_s for p in mj], "states": [len(p.cache) for p in mj]}
    if with_fcl:
        ref = _plan_in_fresh_process(task, settings.model_copy(update={"collision": "fcl", "seed": 0}))
        out["fcl0"] = ref.planning_time_s
        out["same_path"] = ref.path.shape == mj[0].path.shape and bool(np.array_equal(ref.path, mj[0].path))
    return out


def main(argv=None) -> int:
    from ppc_gym.tasks import load_task

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--batch", type=int, default=64, help="gain sets of the batched figure")
    p.add_argument("--batch-seconds", type=float, default=2.0, help="simulated seconds per batched run")
    p.add_argument("--seeds", type=int, default=3, help="planning seeds (MuJoCo validity)")
    p.add_argument("--vec-envs", type=int, default=8, help="env copies of the vector-env figure")
    p.add_argument("--quick", action="store_true", help="skip the FCL references (bounds, planning)")
    p.add_argument(
        "--clock",
        choices=sorted(CLOCKS),
        default="cpu",
        help="clock of the one-thread figures 1 and 2 (default cpu: holds under load); the others use wall",
    )
    args = p.parse_args(argv)
    global _single_thread_clock
    _single_thread_clock = CLOCKS[args.clock]
    case1, shelf = load_task("case1"), load_task("case2")
    with_fcl = not args.quick

    r = closed_loop(case1, args.repeat)
    us = 1e6 / r["steps"]
    print(f"1. closed loop, Case 1, {r['steps']} steps (best of {args.repeat}, {args.clock} time):")
    print(f"   bare mj_step in C {r['bare_c'] * us:5.1f} us/step, in a Python loop {r['bare_py'] * us:5.1f}")
    print(
        f"   compiled loop     {r['loop'] * us:5.1f} us/step  {r['loop'] / r['bare_c']:5.2f}x bare in C"
        "    (aim <= 1.1x)"
    )
    print(
        f"   Python loop       {r['loop_py'] * us:5.1f} us/step  {r['loop_py'] / r['bare_py']:5.2f}x bare in Python "
        f"({r['loop_py'] / r['loop']:.1f}x the compiled loop)"
    )

    e = env_figures("BaxterFreeSinePPC-v0", 10.0, args.repeat)
    print(f"2. env, decision interval {e['decision_interval']} steps, {e['steps']} steps ({args.clock} time):")
    print(f"   env episode       {e['env'] / e['bare_c']:5.2f}x bare in C    (aim <= 1.3x)")
    print(
        f"   compiled chunks   {e['chunks'] / e['bare_c']:5.2f}x bare in C"
        "    (ClosedLoop.run_chunk per decision alone: the env's inner loop)"
    )

    b = batch_figures(case1, args.batch, args.batch_seconds)
    one, two = b["steps"] / b[1], b["steps"] / b[2]
    print(
        f"3. evaluate_many, N = {b['n']} gain sets x {args.batch_seconds:g} s: {one:,.0f} physics steps/s "
        f"on 1 thread (aim >= 100k per core); 2 threads {two:,.0f}/s = {two / one:.2f}x of 1 "
        "(aim >= 1.8x; cores shared)"
    )

    th = thread_figures(case1, 8, args.batch_seconds, args.repeat)
    print(
        f"   compiled loops alone, {th['n']} runs x {args.batch_seconds:g} s: 1 thread {th['steps'] / th[1]:,.0f} "
        f"physics steps/s, 2 threads {th[1] / th[2]:.2f}x of 1 (aim >= 1.8x); CPU s per wall s the process got: "
        f"{th['cpu'][1]:.2f} on 1 thread, {th['cpu'][2]:.2f} on 2 (2.0 = two free cores)"
    )

    t = trial_figures(case1, args.repeat)
    print(
        f"4. Case 1 trial (2 payloads x 10 s) through evaluate_many: {t['trial']:.3f} s (aim <= 0.25 s); "
        f"the Python loop's two runs alone {t['python_loops']:.3f} s ({t['python_loops'] / t['trial']:.1f}x)"
    )

    bf = bounds_figures(shelf, with_fcl)
    line = f"5. bound search + certificate, shelf: MuJoCo world {bf['mujoco'][0]:.3f} s (aim <= 0.4 s)"
    if with_fcl:
        diff = np.abs(bf["mujoco"][1] - bf["fcl"][1]).max()
        line += f", FCL {bf['fcl'][0]:.2f} s ({bf['fcl'][0] / bf['mujoco'][0]:.0f}x); boxes differ by {diff:.1e} rad"
    print(line)

    pl = planning_figures(shelf, args.seeds, with_fcl)
    line = (
        f"6. RRTConnect, shelf, MuJoCo validity: median {np.median(pl['mujoco']):.3f} s over {args.seeds} seeds "
        f"(aim <= 0.2 s; states checked {pl['states']})"
    )
    if with_fcl:
        line += (
            f"; FCL seed 0 {pl['fcl0']:.2f} s ({pl['fcl0'] / pl['mujoco'][0]:.0f}x of MuJoCo's), "
            f"same path: {pl['same_path']}"
        )
    print(line)

    v = vector_figures("BaxterFreeSinePPC-v0", args.vec_envs, 100, max(2, args.repeat // 2))
    print(
        f"7. vector env, {v['n_envs']} copies x {v['steps']} steps: PPCVecEnv {v['ppc_1'] / v['bare']:.2f}x bare in C "
        f"on 1 thread, {v['ppc_2'] / v['bare']:.2f}x on 2; DummyVecEnv {v['dummy'] / v['bare']:.2f}x, "
        f"SubprocVecEnv {v['subproc'] / v['bare']:.2f}x; PPCVecEnv (2 threads) is {v['dummy'] / v['ppc_2']:.2f}x as "
        f"fast as DummyVecEnv, {v['subproc'] / v['ppc_2']:.2f}x as SubprocVecEnv"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
