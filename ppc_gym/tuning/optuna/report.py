"""What a study leaves: trial counts, the best gain set's file, the tuning curve."""

from __future__ import annotations

from pathlib import Path
import numpy as np
import yaml
from ppc_gym.atomic import save_figure, write_text
from ppc_gym.control.gain_sets import GainSet
from ppc_gym.tuning.optuna.objective import is_feasible, paper_trial


def trial_counts(study) -> dict:
    counts: dict = {}
    for t in study.get_trials(deepcopy=False):
        counts[t.state.name] = counts.get(t.state.name, 0) + 1
    return counts


def save_gain_set(gains: GainSet, path: Path) -> Path:
    body = {"controller": gains.controller, "description": gains.description, **gains.values}
    return write_text(path, yaml.safe_dump(body, sort_keys=False))  # atomic: never a half-written gain set


def tuning_curve(study, path: Path) -> Path:
    """Score of each completed trial against simulated seconds spent, the best feasible so far, the paper's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spent, points, best, curve = 0.0, [], np.inf, []
    for t in sorted(study.get_trials(deepcopy=False), key=lambda t: t.number):
        spent += float(t.user_attrs.get("sim_s", 0.0))
        if t.state.name == "COMPLETE":
            points.append((spent, t.value, is_feasible(t)))
            if is_feasible(t):
                best = min(best, t.value)
        if np.isfinite(best):
            curve.append((spent, best))
    fig, ax = plt.subplots(figsize=(6.5, 3.5))
    for feasible, style, label in ((True, "o", "feasible trial"), (False, "x", "unsafe trial")):
        xy = [(s, v) for s, v, f in points if f == feasible]
        if xy:
            ax.plot(*zip(*xy), style, color="0.55", ms=4, label=label)
    if curve:
        ax.step(*zip(*curve), "b-", where="post", label="best feasible so far")
    paper = paper_trial(study)
    if paper is not None and paper.state.name == "COMPLETE":
        ax.axhline(paper.value, color="k", ls="--", lw=0.8, label="paper's gains")
    ax.set_xlabel("simulated seconds spent")
    ax.set_ylabel("score (lower is better)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.set_title(f"Optuna study {study.study_name}")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path
