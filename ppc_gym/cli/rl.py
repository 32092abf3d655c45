"""`ppc-gym train-rl`: PPO(-Lagrangian) or SAC agents that set the PPC gains online, several seeds, evaluated
against the paper's gains (`ppc_gym.tuning.rl`, imported when the command runs: it needs the [rl] extra,
torch, whose import takes seconds)."""

from __future__ import annotations

import sys
from pathlib import Path

from ppc_gym.atomic import atomic_dir
from ppc_gym.cli.args import _add_common_flags, _at_least, _floats, _nonempty, _seeds, _whole
from ppc_gym.cli.output import compare_table, output_dir
from ppc_gym.design import HELD_OUT_PAYLOADS
from ppc_gym.runs import compare
from ppc_gym.tuning.env_workers import env_workers


def cmd_train_rl(args) -> int:
    from ppc_gym.tuning.rl import load_rl_config

    config = load_rl_config(args.config)
    for key, value in (
        ("total_timesteps", args.timesteps),
        ("wall_budget_s", args.wall_budget),
        ("sim_budget_s", args.sim_budget),
        ("seeds", args.seeds),
    ):
        if value is not None:
            config[key] = value
    with output_dir(args, Path("runs") / f"rl_{Path(args.config).stem}") as out:
        return _train_rl(args, config, out)


def _train_rl(args, config: dict, out: Path) -> int:
    from ppc_gym.tuning.rl import evaluate_seeds, ship_policy, train_seeds

    with atomic_dir(out) as tmp, env_workers():  # every seed trained, or no folder: an interrupted one leaves none
        summary = train_seeds(config, tmp)
    payloads, rl_rows = evaluate_seeds(config, out, seed=args.seed)
    rows = compare(config["env_id"], ["ppc"], payloads, out / "evaluation", seed=args.seed, extra_rows=rl_rows)
    print(compare_table(rows))
    picked = config["eval_payloads"] if summary["picked_on"] == "heldout" else "training"
    spread = summary["worst_error_ratio_spread"]
    print(
        f"worst |e|/w1 on the {picked} payloads (kg) that picked the best models, over seeds {config['seeds']}: "
        f"median {spread['median']:.3f} [{spread['min']:.3f}-{spread['max']:.3f}]; unsafe training episodes "
        f"{summary['unsafe_episodes']} of {summary['episodes']}"
    )
    held = summary["heldout_worst_error_ratio_spread"]
    if held is not None and summary["picked_on"] == "train":  # scores of payloads no training step or pick saw
        print(
            f"the same models on the held-out payloads {config['eval_payloads']} kg: median {held['median']:.3f} "
            f"[{held['min']:.3f}-{held['max']:.3f}]"
        )
    if args.ship:
        argv = (
            sys.argv[sys.argv.index("train-rl") :] if "train-rl" in sys.argv else ["train-rl", "--config", args.config]
        )
        command = "ppc-gym " + " ".join(argv)
        for seed in config["seeds"]:
            print(f"shipped {ship_policy(out / f'seed{seed}', config, command, args.ship_payloads)}")
    print(
        f"wrote {out}/seedK/ (model.zip, best_model.zip, checkpoints/, tensorboard/, training.json, "
        f"learning_curve.png), summary.json, learning_curve.png and evaluation/ (paper's gains vs the policies)"
    )
    return 0


def add(sub) -> None:
    p = sub.add_parser(
        "train-rl",
        help="train PPO(-Lagrangian) or SAC agents that set the PPC gains online, "
        "several seeds, evaluated on held-out payloads (stable-baselines3)",
    )
    p.add_argument(
        "--config",
        type=_nonempty,
        default="ppo_lag_case1",
        help="RL settings YAML or a name in tuning/rl/ "
        "(ppo_lag_case1, ppo_case1 (unconstrained), sac_lag_case1, ppo_shelf)",
    )
    p.add_argument("--timesteps", type=_whole(1), help="override n_timesteps (decisions per seed)")
    p.add_argument("--seeds", type=_seeds, help="comma-separated training seeds (default: the settings', 0,1,2)")
    p.add_argument(
        "--wall-budget", type=_at_least(0, strict=True), help="wall-clock seconds per seed (default: the settings')"
    )
    p.add_argument(
        "--sim-budget",
        type=_at_least(0, strict=True),
        help="simulated seconds of training per seed (default: the settings')",
    )
    p.add_argument(
        "--ship", action="store_true", help="copy each seed's best model to tuning/rl/policies/ with its record"
    )
    p.add_argument(
        "--ship-payloads",
        type=_floats,
        default=list(HELD_OUT_PAYLOADS),
        help="held-out payloads measured into the shipped record (default: the comparison's)",
    )
    _add_common_flags(
        p, "output folder (default: runs/rl_CONFIG)", plant=False, seed_help="seed of the evaluation episodes"
    )
    p.set_defaults(func=cmd_train_rl)
