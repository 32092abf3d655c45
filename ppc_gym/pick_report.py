"""Figures of a pick task's tuner comparison (docs/pick.md): |e|/w1 against time around the grasp and the
release per tuner, from the comparison's run folders, and the gains the RL tuner chose during a run.

    python -m ppc_gym.pick_report OUT [--mass KG] [--variant delay] [--rl-seed 0]

writes OUT/pick_errors.png, prints where each tuner's runs have their worst (within 0.3 s after the grasp or
the release, or elsewhere on the way out or back) and, where OUT/tuners/rl-train_seedK/best_model.zip exists, OUT/pick_rl_gains.png
(the trained policy rerun on the held-out mass through the env it was evaluated in, its gains recorded at
every decision).
"""

from __future__ import annotations

import argparse
import functools
import json
from pathlib import Path

import numpy as np

BEFORE_S, AFTER_S = 0.2, 1.0  # s shown before and after each step


def _runs_at(folder: Path, variant: str, mass: float) -> dict[str, list[tuple[dict, dict]]]:
    """tuner -> [(results, arrays)] of every seed's run at the mass on the variant."""
    from ppc_gym.results import read_run

    out: dict[str, list] = {}
    for run in sorted((folder / "runs").glob(f"*/{variant}/{mass:g}kg")):
        results, arrays = read_run(run)
        out.setdefault(results["tuner"], []).append((results, arrays))
    return out


def _ratio(results: dict, arrays: dict) -> np.ndarray:
    """max over joints of |e_j|/w1_j per step."""
    return (np.abs(arrays["e"]) / np.asarray(results["w1"])).max(axis=1)


def _median_seed(runs: list[tuple[dict, dict]]) -> tuple[dict, dict]:
    """The seed whose worst |e|/w1 of the run is the median's (the lower middle one of an even count)."""
    order = sorted(runs, key=lambda r: max(r[0]["max_error_ratio"]))
    return order[(len(order) - 1) // 2]


def error_figure(folder: str | Path, mass: float, variants=("ideal", "delay")) -> Path:
    """OUT/pick_errors.png: per variant (rows) and step (grasp, release: columns), each tuner's max_j |e_j|/w1_j
    against time around the step, its median seed's run at `mass` (the seed named in the legend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ppc_gym.atomic import save_figure

    folder = Path(folder)
    fig, axes = plt.subplots(len(variants), 2, figsize=(11, 3.3 * len(variants)), squeeze=False, sharey="row")
    for row, variant in zip(axes, variants):
        runs = _runs_at(folder, variant, mass)
        if not runs:
            raise ValueError(f"{folder}: no runs at {mass:g} kg on the {variant} plant")
        for i, (tuner, mine) in enumerate(sorted(runs.items())):
            results, arrays = _median_seed(mine)
            t, ratio, pick = np.asarray(arrays["t"]), _ratio(results, arrays), results["pick"]
            for ax, event in zip(row, ("grasp", "release")):
                t0 = pick[f"{event}_s"]
                near = (t >= t0 - BEFORE_S) & (t <= t0 + AFTER_S)
                label = f"{tuner} (seed {results['tuner_seed']})"
                ax.plot(t[near] - t0, ratio[near], color=plt.cm.tab10(i % 10), lw=1.2, label=label)
        for ax, event in zip(row, ("grasp", "release")):
            ax.axvline(0.0, color="0.5", lw=3, alpha=0.4)
            ax.axhline(1.0, color="k", ls="--", lw=1)
            ax.set_yscale("log")
            verb = "grasped" if event == "grasp" else "released"
            ax.set_title(f"{variant} plant: {mass:g} kg {verb} at t = 0", fontsize=10)
            ax.set_xlabel(f"t - t_{event} (s)")
        row[0].set_ylabel("max_j |e_j| / w1_j")
    axes[0][1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle(f"{folder.name}: errors around the grasp and the release (median seed per tuner)", fontsize=11)
    fig.tight_layout()
    path = save_figure(fig, folder / "pick_errors.png", dpi=110)
    plt.close(fig)
    return path


def rl_gains(folder: str | Path, mass: float, variant: str = "delay", seed: int = 0) -> dict:
    """The trained rl-train policy of `seed` (OUT/tuners/rl-train_seedK/best_model.zip) rerun on the pick at
    `mass` on `variant`, through the env the comparison evaluates it in: the time of every decision, the
    gains a, c, w2 it set there (n each), the trace's max_j |e_j|/w1_j and its pick."""
    from ppc_gym.comparison import VARIANTS
    from ppc_gym.tuning.rl import _algorithm, evaluation_env, load_rl_config, policy_for

    folder = Path(folder)
    record = json.loads((folder / "tuners" / f"rl-train_seed{seed}" / "tuning.json").read_text())
    settings = json.loads((folder / "settings.json").read_text())
    config = load_rl_config(record.get("settings") or "ppo_lag_pick")
    config["env_kwargs"]["plant_options"] = VARIANTS[variant]
    model = _algorithm(config["algo"]).load(folder / "tuners" / f"rl-train_seed{seed}" / "best_model.zip", device="cpu")
    env = evaluation_env(config, mass, record_trace=True)
    policy, core = policy_for(model, config, env), env.unwrapped
    obs, _ = env.reset(seed=0)
    times, gains, done = [], [], False
    while not done:
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        times.append(float(core.loop.k * core.plant.dt))
        gains.append(np.concatenate([core.law.a, core.law.c, core.law.w2]))
        done = terminated or truncated
    trace, n = core.trace(), core.n
    env.close()
    g = np.asarray(gains)
    return {
        "t": np.asarray(times),
        "a": g[:, :n],
        "c": g[:, n : 2 * n],
        "w2": g[:, 2 * n :],
        "trace_t": trace.t,
        "ratio": (np.abs(trace.e) / core.w1).max(axis=1),
        "pick": core.task.pick_of(mass, core.plant.dt).summary(),
        "labels": list(core.task.labels),
        "task": settings["task"],
    }


def rl_gains_figure(folder: str | Path, mass: float, variant: str = "delay", seed: int = 0) -> Path:
    """OUT/pick_rl_gains.png: the gains a_j, c_j, w2_j the RL policy chose during the run (one line per
    joint), with max_j |e_j|/w1_j beneath; the grasp and the release marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ppc_gym.atomic import save_figure

    folder = Path(folder)
    g = rl_gains(folder, mass, variant, seed)
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    for ax, name in zip(axes, ("a", "c", "w2")):
        for j, label in enumerate(g["labels"]):
            ax.step(g["t"], g[name][:, j], where="pre", color=plt.cm.tab10(j), lw=1.1, label=label)
        ax.set_yscale("log")
        ax.set_ylabel(name)
    axes[0].legend(fontsize=7, ncol=7, loc="lower left", bbox_to_anchor=(0.0, 1.0))
    axes[3].plot(g["trace_t"], g["ratio"], "k", lw=0.8)
    axes[3].axhline(1.0, color="k", ls="--", lw=1)
    axes[3].set_yscale("log")
    axes[3].set_ylabel("max_j |e_j|/w1_j")
    axes[3].set_xlabel("t (s)")
    for ax in axes:
        for event, color in (("grasp", "tab:green"), ("release", "tab:red")):
            ax.axvline(g["pick"][f"{event}_s"], color=color, lw=2, alpha=0.5)
    fig.suptitle(
        f"{g['task']}: the gains rl-train seed {seed} chose at {mass:g} kg, {variant} plant "
        "(green: grasp, red: release)",
        fontsize=10,
    )
    fig.tight_layout()
    path = save_figure(fig, folder / "pick_rl_gains.png", dpi=100)
    plt.close(fig)
    return path


PHASES = ("grasp", "release", "out", "back")


def worst_phase(results: dict, arrays: dict, window_s: float = 0.3) -> str:
    """Where a pick run's worst |e|/w1 after t_u lies: within `window_s` after the grasp or the release, else
    on the way out or back (before or after the moment the return leaves the goal)."""
    t = np.asarray(arrays["t"])
    ratio = _ratio(results, arrays)
    ratio[t < (results["t_u"] or 0.0)] = 0.0
    at, pick = float(t[int(ratio.argmax())]), results["pick"]
    for event in ("grasp", "release"):
        if 0.0 <= at - pick[f"{event}_s"] <= window_s:
            return event
    return "out" if at < _return_start(results["task"], results["dt"]) else "back"


@functools.lru_cache(maxsize=8)
def _return_start(task: str, dt: float) -> float:
    """When the pick task's return leaves the goal (s)."""
    from ppc_gym.tasks import load_task

    return load_task(task).resolve(dt).trip.back[0]


def worst_phases(folder: str | Path) -> dict[tuple[str, str], dict[str, int]]:
    """(variant, tuner) -> how many of its runs (every seed and mass) have their worst in each of PHASES."""
    from ppc_gym.results import read_run

    counts: dict[tuple[str, str], dict[str, int]] = {}
    for path in sorted(Path(folder).glob("runs/*/*/*/results.json")):
        results, arrays = read_run(path.parent)
        mine = counts.setdefault((results["variant"], results["tuner"]), dict.fromkeys(PHASES, 0))
        mine[worst_phase(results, arrays)] += 1
    return counts


def merge(sources, out: str | Path, make_figures: bool = True) -> list[dict]:
    """One comparison folder from several runs of compare-tuners with the same settings but for their
    tuners and seeds (no TUNER_seedK twice): their run and tuner folders side by side in `out` (the trained
    RL models kept, their checkpoints and logs not), settings.json with the union of tuners and seeds, the
    limit rows (compare-tuners --limit's) and every report from the run folders alone; the leaderboard."""
    import shutil

    from ppc_gym import comparison

    sources, out = [Path(s) for s in sources], Path(out)
    first = json.loads((sources[0] / "settings.json").read_text())
    tuners, seeds = [], set()
    for source in sources:
        raw = json.loads((source / "settings.json").read_text())
        differ = [k for k in first if k not in ("tuners", "seeds", "jobs", "limit", "hindsight") and raw[k] != first[k]]
        if differ:
            raise ValueError(f"{source}: settings {differ} differ from those of {sources[0]}; merge like runs only")
        tuners += [t for t in raw["tuners"] if t not in tuners]
        seeds |= set(raw["seeds"])
    if out.exists():
        raise ValueError(f"{out} exists: merge into a new folder")
    for source in sources:
        for item in sorted(p for sub in ("runs", "tuners") for p in (source / sub).iterdir()):
            target = out / item.parent.name / item.name
            if target.exists():
                raise ValueError(f"{item.parent.name}/{item.name} is in more than one of {[str(s) for s in sources]}")
            shutil.copytree(
                item, target, ignore=shutil.ignore_patterns("model.zip", "checkpoints", "monitor", "tensorboard")
            )
    names = ("train_payloads", "held_out_payloads", "variants")
    settings = comparison.Settings(
        task=first["task"],
        tuners=tuple(tuners),
        budget_sim_s=first["budget_sim_s"],
        seeds=tuple(sorted(seeds)),
        tune_variant=first["tune_variant"],
        limit=True,
        **{k: tuple(first[k]) for k in names},
    )
    record = {**comparison.asdict(settings), "merged_from": [str(s) for s in sources]}
    (out / "settings.json").write_text(json.dumps(record, indent=2))
    comparison.write_limit(settings, out)
    return comparison.write_reports(out, settings, make_figures)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m ppc_gym.pick_report", description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", help="a pick task's compare-tuners output folder")
    parser.add_argument("--mass", type=float, default=2.2, help="kg, a mass the comparison ran (default 2.2)")
    parser.add_argument("--variant", default="delay", help="the plant of the RL gains figure (default delay)")
    parser.add_argument("--rl-seed", type=int, default=0, help="the rl-train seed whose gains are drawn")
    parser.add_argument("--merge", nargs="+", metavar="FOLDER", help="first merge these comparison folders into folder")
    args = parser.parse_args(argv)
    folder = Path(args.folder)
    if args.merge:
        from ppc_gym.comparison import aims

        print(aims(merge(args.merge, folder), ("ideal", "delay")))
    settings = json.loads((folder / "settings.json").read_text())
    print(error_figure(folder, args.mass, tuple(settings["variants"])))
    for (variant, tuner), counts in sorted(worst_phases(folder).items()):
        print(f"{variant:6} {tuner:13} runs whose worst lies " + ", ".join(f"{k}: {v}" for k, v in counts.items()))
    if (folder / "tuners" / f"rl-train_seed{args.rl_seed}" / "best_model.zip").exists():
        print(rl_gains_figure(folder, args.mass, args.variant, args.rl_seed))


if __name__ == "__main__":
    main()
