"""RL tuner: PPO (stable-baselines3) learns to set the PPC gains a_j, c_j, w2_j while the arm tracks.

Reads top to bottom: settings -> vectorised envs -> PPO -> training -> learning curve -> evaluation
run folders in the one result format (so `ppc-gym compare` tables and figures read them too).
"""
from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from ppc_gym.atomic import save_figure
from ppc_gym.config import shipped_yaml
from ppc_gym.experiment import clearance_along, results_from_trace
from ppc_gym.results import write_run

REQUIRED = ("env_id", "total_timesteps", "n_envs", "seed", "ppo", "eval_payloads")


def load_rl_config(name_or_path: str | Path = "ppo_shelf") -> dict:
    path, config = shipped_yaml("rl", name_or_path, "RL settings")
    missing = [k for k in REQUIRED if k not in config]
    if missing:
        raise ValueError(f"{path}: missing key(s) {missing}")
    return {"env_kwargs": {}, **config}


def make_vec_env(config: dict, monitor_dir: Path | None = None):
    """n_envs monitored copies of the env in subprocesses (one per core), seeded from config."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    vec_cls = SubprocVecEnv if config["n_envs"] > 1 else DummyVecEnv
    # "ppc_gym:ID" makes gym.make import ppc_gym (and register the ids) in each subprocess too
    env_id = config["env_id"] if ":" in config["env_id"] else f"ppc_gym:{config['env_id']}"
    return sb3_make_vec_env(env_id, n_envs=config["n_envs"], seed=config["seed"],
                            env_kwargs=config["env_kwargs"], vec_env_cls=vec_cls,
                            monitor_dir=None if monitor_dir is None else str(monitor_dir))


def train(config: dict, out: Path, progress: bool = True):
    """Train PPO; saves out/model.zip and out/learning_curve.png; returns the model."""
    from stable_baselines3 import PPO

    out.mkdir(parents=True, exist_ok=True)
    envs = make_vec_env(config, monitor_dir=out / "monitor")
    model = PPO("MlpPolicy", envs, seed=config["seed"], verbose=0, device="cpu", **config["ppo"])
    model.learn(total_timesteps=int(config["total_timesteps"]), progress_bar=progress)
    envs.close()
    model.save(out / "model.zip")
    learning_curve(episode_log(out / "monitor"), out / "learning_curve.png")
    return model


def episode_log(monitor_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(returns, lengths) of all envs' episodes in the order they ended, from SB3's monitor files
    (a '#' JSON line, then columns r, l, t)."""
    tables = [np.atleast_1d(np.genfromtxt(f, delimiter=",", skip_header=1, names=True))
              for f in sorted(monitor_dir.glob("*.monitor.csv"))]
    table = np.concatenate([t for t in tables if t.size])
    order = np.argsort(table["t"], kind="stable")
    return table["r"][order], table["l"][order]


def learning_curve(log: tuple[np.ndarray, np.ndarray], path: Path) -> Path:
    """Episode return and length (decisions before the episode ended) against episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(6.5, 5), sharex=True)
    for ax, values, label in zip(axes, log, ("return", "length (decisions)")):
        ax.plot(values, ".", color="0.6", ms=3)
        window = max(1, len(values) // 20)
        ax.plot(np.arange(window - 1, len(values)), np.convolve(values, np.ones(window) / window, "valid"),
                "b-", label=f"mean of {window}")
        ax.set_ylabel(label)
        ax.legend(loc="lower right")
    axes[1].set_xlabel("episode")
    axes[0].set_title("PPO tuning the PPC gains")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def evaluate(model, config: dict, payload_kg: float, out: Path, seed: int = 0, label: str = "rl_ppo") -> dict:
    """One deterministic episode of the policy at a fixed payload, written as a run folder."""
    kwargs = {k: v for k, v in config["env_kwargs"].items() if k != "payload_range"}
    env = gym.make(config["env_id"], payload_kg=payload_kg, record_trace=True, **kwargs)
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    core = env.unwrapped
    trace = core.trace()
    trace.clearance = clearance_along(core.task, trace)
    results = results_from_trace(core.task, trace, core.plant, core.law, core.w1, label, payload_kg, seed,
                                 duration_s=core.reference.duration)
    results["terminated_by"] = info["terminated_by"]
    results["params"]["policy"] = {"algorithm": "PPO", "config": config}
    env.close()
    write_run(out, results, trace.arrays())
    return results
