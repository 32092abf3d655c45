"""After a Case 1 training run: its unsafe training episodes by several rules, and every checkpoint's held-out
worst |e|/w1 (the comparison's held-out payloads, through the evaluation guard) against the wall time of
training. The held-out payloads are looked at only here, after training; nothing in training sees them.

    python -m ppc_gym.tuning.rl_report RUN_DIR/seedK SETTINGS [--out report.json]

(RUN_DIR from `ppc-gym train-rl --config SETTINGS --out RUN_DIR`, which keeps a checkpoint every
`checkpoint_freq` decisions.)
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from ppc_gym.design import HELD_OUT_PAYLOADS
from ppc_gym.tuning.lagrangian import VecCostPenalty
from ppc_gym.tuning.rl import _algorithm, _class_specs, load_rl_config, score_payloads

COST_RULES = (10, 100, 150, 200, 300)  # physics steps per episode outside the domain or past a bound


def unsafe_counts(costs, bound_steps, budget: float) -> dict:
    """Training episodes that were unsafe, by rule: any unsafe step, more than the budget or a broken bound,
    more than each of COST_RULES steps."""
    costs, bound_steps = np.asarray(costs, float), np.asarray(bound_steps, float)
    return {
        "episodes": int(costs.size),
        "any_step": int((costs > 0).sum()),
        "over_budget_or_bound": int(((costs > budget) | (bound_steps > 0)).sum()),
        "bound": int((bound_steps > 0).sum()),
        "mean_cost": float(costs.mean()) if costs.size else 0.0,
        **{f"over_{n}": int((costs > n).sum()) for n in COST_RULES},
    }


def episode_ends(monitor_dir: Path) -> tuple[float, np.ndarray]:
    """(start of training as a Unix time, sorted end times of all envs' episodes in s since that start)."""
    starts, ends = [], []
    for path in sorted(monitor_dir.glob("*.monitor.csv")):
        with open(path) as fh:
            starts.append(float(json.loads(fh.readline()[1:])["t_start"]))
            ends += [float(row["t"]) for row in csv.DictReader(fh)]
    return min(starts), np.sort(ends)


def checkpoint_curve(seed_dir: Path, config: dict, payloads=HELD_OUT_PAYLOADS) -> list[dict]:
    """Each checkpoint: decisions, wall s since the start (its file time), episodes finished by then, the
    unsafe ones among them (over the budget or a bound) and its held-out worst |e|/w1 and cost."""
    record = json.loads((seed_dir / "training.json").read_text())
    costs, bounds = np.array(record["episode_costs"]), np.array(record["episode_bound_steps"])
    budget = _budget(config)
    start, ends = episode_ends(seed_dir / "monitor")
    algo, rows = _algorithm(config["algo"]), []
    for path in sorted((seed_dir / "checkpoints").glob("model_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1])):
        wall = path.stat().st_mtime - start
        done = int((ends <= wall).sum())
        scored = score_payloads(algo.load(path, device="cpu"), config, payloads)
        rows.append(
            {
                "decisions": int(path.stem.split("_")[1]),
                "wall_s": round(wall, 1),
                "episodes": done,
                "unsafe_over_budget_or_bound": unsafe_counts(costs[:done], bounds[:done], budget)[
                    "over_budget_or_bound"
                ],
                "held_out_worst": scored["worst_error_ratio"],
                "held_out_cost": scored["episode_cost"],
            }
        )
    return rows


def _budget(config: dict) -> float:
    for cls, kwargs in _class_specs(config["vec_env_wrapper"]):
        if issubclass(cls, VecCostPenalty):
            return float(kwargs.get("budget", 0.0))
    return 0.0


def report(seed_dir: Path, settings: str) -> dict:
    config = load_rl_config(settings)
    record = json.loads((seed_dir / "training.json").read_text())
    best = score_payloads(
        _algorithm(config["algo"]).load(seed_dir / "best_model.zip", device="cpu"), config, HELD_OUT_PAYLOADS
    )
    return {
        "settings": settings,
        "seed": record["seed"],
        "sim_s": record["sim_s"],
        "wall_s": record["wall_s"],
        "lagrange_multiplier_final": (record["lagrange_multiplier"] or [0.0])[-1],
        "unsafe": unsafe_counts(record["episode_costs"], record["episode_bound_steps"], _budget(config)),
        "best_model_held_out_worst": best["worst_error_ratio"],
        "best_model_held_out_cost": best["episode_cost"],
        "checkpoints": checkpoint_curve(seed_dir, config),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppc_gym.tuning.rl_report", description=__doc__.split("\n\n")[0])
    parser.add_argument("seed_dir", type=Path, help="a seed's folder of a train-rl run (training.json, checkpoints/)")
    parser.add_argument("settings", help="the RL settings it was trained with (name or YAML)")
    parser.add_argument("--out", type=Path, help="write the report as JSON here")
    args = parser.parse_args(argv)
    if not (args.seed_dir / "training.json").exists():
        raise SystemExit(f"seed_dir must hold training.json, got {args.seed_dir}")
    result = report(args.seed_dir, args.settings)
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
