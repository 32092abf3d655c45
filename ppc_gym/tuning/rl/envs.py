"""The envs an RL settings file trains and evaluates on: vectorised (SB3's, or ppc_gym's SubprocVecEnv whose
worker errors are raised here), wrapped as the settings say, and one deterministic episode of a policy."""

from __future__ import annotations

import signal
from pathlib import Path

import gymnasium as gym
from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from ppc_gym.envs.vector import SubprocVecEnv  # SB3's, but an env worker's error is raised here
from ppc_gym.tuning.lagrangian import VecCostPenalty, find_cost_penalty
from ppc_gym.tuning.rl.settings import PAYLOAD_KWARGS, _class_specs, _env_id, guarded, schedule_kwargs
from ppc_gym.tuning.rl_schedule import ScheduledPolicy, schedule_settings


def _wrap(env: gym.Env, config: dict) -> gym.Env:
    for cls, kwargs in _class_specs(config["env_wrapper"]):
        env = cls(env, **kwargs)
    return env


def make_vec_env(config: dict, seed: int | None = None, monitor_dir: Path | None = None):
    """n_envs monitored copies of the training env in subprocesses (one per core), seeded, wrapped as
    the settings say, and wrapped in VecCostPenalty (the Lagrangian, or lambda = 0 bookkeeping)."""
    vec_cls = SubprocVecEnv if config["n_envs"] > 1 else DummyVecEnv
    specs = _class_specs(config["env_wrapper"])

    def wrapper(env):
        if vec_cls is SubprocVecEnv:  # runs in the env worker: Ctrl-C reaches the whole terminal's process
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # group, and it is the trainer's to handle
        for cls, kwargs in specs:
            env = cls(env, **kwargs)
        return env

    envs = sb3_make_vec_env(
        _env_id(config),
        n_envs=config["n_envs"],
        seed=config["seed"] if seed is None else seed,
        env_kwargs=config["env_kwargs"],
        vec_env_cls=vec_cls,
        wrapper_class=wrapper,
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
    )
    for cls, kwargs in _class_specs(config["vec_env_wrapper"]):
        envs = cls(envs, **kwargs)
    if find_cost_penalty(envs) is None:
        envs = VecCostPenalty(envs, lagrangian=False)
    return envs


def _evaluation_kwargs(config: dict) -> dict:
    """The settings' env_kwargs for an evaluation: no training payload, the whole reference."""
    return {k: v for k, v in config["env_kwargs"].items() if k not in (*PAYLOAD_KWARGS, "duration_s")}


def evaluation_env(config: dict, payload_kg: float, record_trace: bool = False, **overrides) -> gym.Env:
    """The plain env (no wrapper) at a fixed payload over the whole reference, as `compare-tuners` runs it."""
    kwargs = _evaluation_kwargs(config)
    return guarded(
        gym.make(_env_id(config), payload_kg=payload_kg, record_trace=record_trace, **{**kwargs, **overrides}), config
    )


def policy_for(model, config: dict, env: gym.Env):
    """obs -> action of the plain env `env` for a trained model (through the start-up schedule if any)."""
    kwargs = schedule_kwargs(config)
    if kwargs is None:
        return lambda obs: model.predict(obs, deterministic=True)[0]
    return ScheduledPolicy(model, schedule_settings(env, **kwargs))


def run_episode(policy, env: gym.Env, seed: int = 0) -> dict:
    """One episode of a policy on a plain env: worst |e|/w1 (after t_u), episode cost and its parts."""
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        done = terminated or truncated
    return {
        "worst_error_ratio": float(max(info["max_error_ratio"])),
        "episode_cost": info["episode_cost"],
        "cost_parts": info["episode_cost_parts"],
        "terminated_by": info["terminated_by"],
        "sim_s": info["t"],
    }


def score_payloads(model, config: dict, payloads, seed: int = 0) -> dict:
    """Worst |e|/w1 over the payloads and their summed cost, one deterministic full episode each."""
    runs = {}
    for p in payloads:
        env = evaluation_env(config, float(p), terminate_on_bound=False, terminate_on_domain_violation=False)
        runs[float(p)] = run_episode(policy_for(model, config, env), env, seed)
        env.close()
    return {
        "worst_error_ratio": max(r["worst_error_ratio"] for r in runs.values()),
        "episode_cost": sum(r["episode_cost"] for r in runs.values()),
        "sim_s": sum(r["sim_s"] for r in runs.values()),
        "runs": runs,
    }
