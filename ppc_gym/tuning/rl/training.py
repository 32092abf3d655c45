"""Training one seed and several (PPO(-Lagrangian) or SAC, stable-baselines3): the callbacks (held-out
evaluation with best-model saving, budgets), the training record and the learning curves."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

from ppc_gym.atomic import save_figure, write_text
from ppc_gym.progress import shown as bars_shown
from ppc_gym.tuning.lagrangian import SafetyLogger, find_cost_penalty
from ppc_gym.tuning.rl.envs import evaluation_env, make_vec_env, score_payloads
from ppc_gym.tuning.rl.settings import (
    _class_specs,
    _domain_guard,
    check_held_out,
    env_kwargs_to_file,
    guard_kwargs,
    schedule_kwargs,
    training_payload_choices,
    training_payload_range,
)


def _callbacks():
    class HeldOutEvalCallback(BaseCallback):
        """EvalCallback on held-out payloads: every eval_freq decisions one deterministic full episode per
        payload; the model with the lowest (unsafe, worst |e|/w1) is saved as best_model.zip. Also scores
        `progress_payloads` (the training ones) for a held-out-free progress curve. Logged as heldout/*."""

        def __init__(self, config: dict, out: Path, eval_payloads, progress_payloads=()):
            super().__init__()
            self.config, self.out, self.eval_freq = config, out, max(1, int(config["eval_freq"]) // config["n_envs"])
            self.eval_payloads, self.progress_payloads = list(eval_payloads), list(progress_payloads)
            self.select = self.config.get("select_on", "train") if self.eval_payloads else "train"
            self.eval_sim_s = self.selection_sim_s = 0.0  # all evaluations; those that pick the best model
            self.curve, self.best_key = [], None

        def _on_step(self) -> bool:
            if self.n_calls % self.eval_freq == 0:
                self.evaluate()
            return True

        def _on_training_end(self) -> None:
            if not self.curve or self.curve[-1]["timesteps"] != self.num_timesteps:
                self.evaluate()

        def evaluate(self) -> None:
            penalty = find_cost_penalty(self.training_env)
            row = {
                "timesteps": int(self.num_timesteps),
                "train_sim_s": penalty.sim_s,
                "episodes": penalty.episodes,
                "unsafe_episodes": penalty.unsafe_episodes,
                "lagrange_multiplier": penalty.multiplier.value,
                "wall_s": time.perf_counter() - self.start,
            }
            for name, payloads in (("heldout", self.eval_payloads), ("train", self.progress_payloads)):
                if payloads:
                    scored = score_payloads(self.model, self.config, payloads)
                    row[f"{name}_worst_error_ratio"], row[f"{name}_episode_cost"] = (
                        scored["worst_error_ratio"],
                        scored["episode_cost"],
                    )
                    self.eval_sim_s += scored["sim_s"]
                    self.selection_sim_s += scored["sim_s"] if name == self.select else 0.0
                    self.logger.record(f"{name}/worst_error_ratio", scored["worst_error_ratio"])
                    self.logger.record(f"{name}/episode_cost", scored["episode_cost"])
            row["eval_sim_s"], row["selection_sim_s"] = self.eval_sim_s, self.selection_sim_s
            self.curve.append(row)
            key = (row[f"{self.select}_episode_cost"] > 0, row[f"{self.select}_worst_error_ratio"])
            if self.best_key is None or key < self.best_key:
                self.best_key, self.best_row = key, row
                self.model.save(self.out / "best_model.zip")

        def _on_training_start(self) -> None:
            self.start = time.perf_counter()

    class StopAtBudget(BaseCallback):
        """Ends training once the wall-clock or the simulated-seconds budget is spent; `reserve_s` of the
        simulated budget is kept for what may still run after a step (the last evaluation, the step)."""

        def __init__(self, wall_s: float | None, sim_s: float | None, evaluation=None, reserve_s: float = 0.0):
            super().__init__()
            self.wall_s, self.sim_s, self.evaluation, self.reason = wall_s, sim_s, evaluation, None
            self.reserve_s = float(reserve_s)

        def _on_training_start(self) -> None:
            self.start = time.perf_counter()

        def spent_sim_s(self) -> float:
            counted = self.evaluation is not None and self.evaluation.config["sim_budget_counts_selection"]
            extra = self.evaluation.selection_sim_s if counted else 0.0
            return find_cost_penalty(self.training_env).sim_s + extra

        def _on_step(self) -> bool:
            if self.wall_s is not None and time.perf_counter() - self.start >= self.wall_s:
                self.reason = f"wall-clock budget {self.wall_s:g} s"
            elif self.sim_s is not None and self.spent_sim_s() + self.reserve_s >= self.sim_s:
                self.reason = f"simulated-seconds budget {self.sim_s:g} s"
            return self.reason is None

    return HeldOutEvalCallback, StopAtBudget


def _algorithm(name: str):
    return {"ppo": PPO, "sac": SAC}[name]


def train(config: dict, out: Path, progress: bool = True, seed: int | None = None):
    """Train one seed. Writes out/model.zip (final), best_model.zip (best held-out score),
    checkpoints/, tensorboard/, monitor/, training.json (seed, budgets spent, episodes, unsafe
    episodes, the held-out curve) and learning_curve.png; returns the final model."""
    seed = config["seed"] if seed is None else int(seed)
    check_held_out(config)
    out.mkdir(parents=True, exist_ok=True)
    envs = make_vec_env(config, seed, monitor_dir=out / "monitor")
    model = _algorithm(config["algo"])(
        config["policy"],
        envs,
        seed=seed,
        verbose=0,
        device="cpu",
        tensorboard_log=str(out / "tensorboard"),
        **config["hyperparams"],
    )
    HeldOutEval, StopAtBudget = _callbacks()
    low, high = training_payload_range(config)
    progress_payloads = config["progress_payloads"]
    if progress_payloads is None:
        progress_payloads = training_payload_choices(config) or sorted({low, high})
    evaluation = HeldOutEval(config, out, config["eval_payloads"], progress_payloads)
    budget = StopAtBudget(
        config["wall_budget_s"],
        config["sim_budget_s"],
        evaluation,
        _sim_reserve(config, progress_payloads) if config["sim_budget_counts_selection"] else 0.0,
    )
    extra = [cls(**kwargs) for cls, kwargs in _class_specs(config["callback"]) if cls is not SafetyLogger]
    checkpoints = CheckpointCallback(
        max(1, int(config["checkpoint_freq"]) // config["n_envs"]), str(out / "checkpoints"), name_prefix="model"
    )
    start = time.perf_counter()
    try:
        model.learn(
            total_timesteps=config["total_timesteps"],
            progress_bar=progress and bars_shown(),
            tb_log_name="run",
            callback=CallbackList([SafetyLogger(), checkpoints, evaluation, budget, *extra]),
        )
    finally:  # also on Ctrl-C: the env workers (which leave Ctrl-C to this process) end here
        wall = time.perf_counter() - start
        penalty = find_cost_penalty(envs)
        envs.close()
    model.save(out / "model.zip")
    record = {
        "config": config["path"],
        "algo": config["algo"],
        "seed": seed,
        "env_id": config["env_id"],
        "payload_range": list(training_payload_range(config)),
        "payload_choices": training_payload_choices(config),
        "eval_payloads": config["eval_payloads"],
        "progress_payloads": progress_payloads,
        "timesteps": int(model.num_timesteps),
        "wall_s": wall,
        "sim_s": penalty.sim_s,
        "eval_sim_s": evaluation.eval_sim_s,
        "selection_sim_s": evaluation.selection_sim_s,
        "sim_budget_counts_selection": config["sim_budget_counts_selection"],
        "episodes": penalty.episodes,
        "unsafe_episodes": penalty.unsafe_episodes,
        "bound_episodes": penalty.bound_episodes,
        "episode_costs": penalty.episode_costs,
        "episode_bound_steps": penalty.episode_bound_steps,
        "stopped_by": budget.reason or "n_timesteps",
        "lagrange_multiplier": penalty.multiplier.history,
        # the kept model's score on the payloads that picked it, and on the held-out ones (None without any)
        "best": {
            **dict(zip(("unsafe", "worst_error_ratio"), evaluation.best_key)),
            "heldout_worst_error_ratio": evaluation.best_row.get("heldout_worst_error_ratio"),
        },
        "curve": evaluation.curve,
        "schedule": schedule_kwargs(config),
        "guard": guard_kwargs(config),
        "guard_in_training": any(issubclass(cls, _domain_guard()) for cls, _ in _class_specs(config["env_wrapper"])),
        "select_on": config.get("select_on", "train") if config["eval_payloads"] else "train",
        "env_kwargs": env_kwargs_to_file(config["env_kwargs"]),
    }
    write_text(out / "training.json", json.dumps(record, indent=2, default=_json_value))
    learning_curve([(seed, evaluation.curve, episode_log(out / "monitor"))], out / "learning_curve.png")
    return model


def _json_value(value):
    return float(value) if isinstance(value, (np.floating, np.integer, np.bool_)) else str(value)


def _sim_reserve(config: dict, progress_payloads) -> float:
    """Simulated seconds that may still run once the budget check passes: one evaluation (a full run
    per payload) and one step of every env (at most a whole training episode each)."""
    env = evaluation_env(config, 0.0)
    full = float(env.unwrapped.reference.duration)
    env.close()
    train_s = float(config["env_kwargs"].get("duration_s") or full)
    reserve = len(set(progress_payloads) | set(config["eval_payloads"])) * full + config["n_envs"] * train_s
    if config["sim_budget_s"] is not None and config["sim_budget_s"] <= reserve:
        raise ValueError(
            f"sim_budget_s must exceed {reserve:g} simulated s (one evaluation and one step of "
            f"every env), got {config['sim_budget_s']:g}"
        )
    return reserve


def train_seeds(config: dict, out: Path, progress: bool = True) -> dict:
    """Train every seed of the settings (one after another, each on n_envs cores) into out/seedK/;
    writes out/summary.json with the median and spread over seeds of the kept models' worst |e|/w1 on the
    payloads that picked them (`picked_on`) and on the held-out ones, and out/learning_curve.png with every
    seed's curve.

    Parameters
    ----------
    config : dict
        The RL settings (`load_rl_config`).
    out : Path
        The folder written.
    progress : bool
        Show SB3's progress bar.

    Returns
    -------
    dict
        The summary written to out/summary.json.
    """
    rows = []
    for seed in config["seeds"]:
        train(config, out / f"seed{seed}", progress=progress, seed=seed)
        rows.append(json.loads((out / f"seed{seed}" / "training.json").read_text()))
    summary = {"seeds": config["seeds"], "picked_on": rows[0]["select_on"]}
    for scores in ("worst_error_ratio", "heldout_worst_error_ratio"):
        values = [r["best"][scores] for r in rows]
        summary[scores] = values if None not in values else None
        summary[f"{scores}_spread"] = None if None in values else _spread(values)
    summary.update(
        {
            "unsafe_best": [r["best"]["unsafe"] for r in rows],
            "wall_s": [r["wall_s"] for r in rows],
            "sim_s": [r["sim_s"] for r in rows],
            "episodes": [r["episodes"] for r in rows],
            "unsafe_episodes": [r["unsafe_episodes"] for r in rows],
            "eval_payloads": config["eval_payloads"],
        }
    )
    write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
    learning_curve(
        [(r["seed"], r["curve"], episode_log(out / f"seed{r['seed']}" / "monitor")) for r in rows],
        out / "learning_curve.png",
    )
    return summary


def _spread(values) -> dict[str, float]:
    return {"median": float(np.median(values)), "min": float(np.min(values)), "max": float(np.max(values))}


def episode_log(monitor_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(returns, lengths) of all envs' episodes in the order they ended, from SB3's monitor files
    (a '#' JSON line, then columns r, l, t)."""
    tables = [
        np.atleast_1d(np.genfromtxt(f, delimiter=",", skip_header=1, names=True))
        for f in sorted(monitor_dir.glob("*.monitor.csv"))
    ]
    tables = [t for t in tables if t.size]
    if not tables:
        return np.zeros(0), np.zeros(0)
    table = np.concatenate(tables)
    order = np.argsort(table["t"], kind="stable")
    return table["r"][order], table["l"][order]


def learning_curve(seeds: list[tuple[int, list[dict], tuple]], path: Path) -> Path:
    """Per seed: training episode return against episode, and the held-out worst |e|/w1 (bound at 1)
    against the simulated seconds of training."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(6.5, 6))
    for index, (seed, curve, (returns, _)) in enumerate(seeds):
        color = f"C{index}"  # one colour per seed in both panels
        if returns.size:
            window = max(1, len(returns) // 20)
            axes[0].plot(
                np.arange(window - 1, len(returns)),
                np.convolve(returns, np.ones(window) / window, "valid"),
                color=color,
                label=f"seed {seed} (mean of {window})",
            )
        for name, style in (("heldout", "-o"), ("train", ":x")):
            key = f"{name}_worst_error_ratio"
            points = [(row["train_sim_s"], row[key]) for row in curve if key in row]
            if points:
                axes[1].plot(*zip(*points), style, color=color, ms=3, label=f"seed {seed}, {name} payloads")
    axes[0].set(xlabel="training episode", ylabel="episode return")
    axes[1].axhline(1.0, color="r", lw=0.8)
    axes[1].set(xlabel="simulated seconds of training", ylabel="worst |e|/w1 (deterministic)")
    for ax in axes:
        ax.legend(fontsize=7)
    axes[0].set_title("RL tuning the PPC gains")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path
