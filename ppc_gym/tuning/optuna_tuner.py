"""Black-box tuning of the proposed law's gains with Optuna (embedded SQLite by default).

Score of a gain set (lower is better), worst over the payloads of the search file:
    mean_j RMSTE_j / w1_j  +  penalty * max(0, max_j max|e_j|/w1_j - 1)  (+ penalty if halted)
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from ppc_gym.atomic import save_figure, write_text
from ppc_gym.config import shipped_yaml
from ppc_gym.experiment import run
from ppc_gym.tasks import Task
from ppc_gym.tuning.gains import GainSet, load_gain_set

PPC_KEYS = ("a", "c", "w2")


def load_search_space(name_or_path: str | Path = "ppc_default") -> dict:
    path, space = shipped_yaml("search", name_or_path, "search space")
    for key in (*PPC_KEYS, "base", "payloads"):
        if key not in space:
            raise ValueError(f"{path}: missing key {key!r}")
    for key in PPC_KEYS:
        low, high = space[key]
        if not 0 < low < high:
            raise ValueError(f"{path}: {key!r} must be [low, high] with 0 < low < high, got {space[key]}")
    return space


def score(results: dict, penalty: float) -> float:
    ratio = np.asarray(results["rmste"]) / np.asarray(results["w1"])
    excess = max(0.0, max(results["max_error_ratio"]) - 1.0)
    return float(ratio.mean() + penalty * (excess + (1.0 if results["halted"] else 0.0)))


def evaluate(task: Task, gains: GainSet, payloads, penalty: float) -> tuple[float, list[dict]]:
    runs = [run(task, gains, payload_kg=p)[0] for p in payloads]
    return max(score(r, penalty) for r in runs), runs


def gains_from_params(base: GainSet, params: dict, n: int, t_u: float, name: str) -> GainSet:
    values = {k: [float(params[f"{k}_{j}"]) for j in range(n)] for k in PPC_KEYS}
    return replace(base, name=name, values={**base.values, **values, "t_u": float(t_u)},
                   description=f"Tuned by Optuna from {base.name}", path=None)


def tune(task: Task, space: dict, trials: int, storage: str, study_name: str, seed: int = 0):
    """Run (or resume) a study; returns (study, best GainSet)."""
    import optuna

    base = load_gain_set(space["base"])
    n, t_u, penalty = task.n, float(space.get("t_u", base.values.get("t_u", 0.1))), float(space["violation_penalty"])

    def objective(trial):
        params = {f"{k}_{j}": trial.suggest_float(f"{k}_{j}", *space[k], log=True) for k in PPC_KEYS for j in range(n)}
        value, runs = evaluate(task, gains_from_params(base, params, n, t_u, "trial"), space["payloads"], penalty)
        trial.set_user_attr("worst_error_ratio", max(max(r["max_error_ratio"]) for r in runs))
        return value

    study = optuna.create_study(study_name=study_name, storage=storage, load_if_exists=True, direction="minimize",
                                sampler=optuna.samplers.TPESampler(seed=seed))
    if not study.trials:  # seed the search with the paper's gains so the tuner can only do better
        paper = {f"{k}_{j}": float(np.clip(base.values[k][j], *space[k])) for k in PPC_KEYS for j in range(n)}
        study.enqueue_trial(paper)
    study.optimize(objective, n_trials=trials, show_progress_bar=True)
    best = gains_from_params(base, study.best_params, n, t_u, f"optuna_{study_name}")
    return study, best


def save_gain_set(gains: GainSet, path: Path) -> Path:
    body = {"controller": gains.controller, "description": gains.description, **gains.values}
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, yaml.safe_dump(body, sort_keys=False))
    return path


def tuning_curve(study, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = [t.value for t in study.trials if t.value is not None]
    fig, ax = plt.subplots(figsize=(6.5, 3.5))
    ax.plot(values, ".", color="0.6", label="trial")
    ax.plot(np.minimum.accumulate(values), "b-", label="best so far")
    ax.axhline(values[0], color="k", ls="--", lw=0.8, label="paper's gains (trial 0)")
    ax.set_xlabel("trial")
    ax.set_ylabel("score (lower is better)")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title(f"Optuna study {study.study_name}")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path
