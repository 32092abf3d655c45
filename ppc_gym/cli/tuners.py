"""`ppc-gym compare-tuners`: the paper's gains against hand, Optuna and RL tuning, on held-out payloads and
plant variants (`ppc_gym.comparison`)."""

from __future__ import annotations

import sys
from pathlib import Path

from ppc_gym import comparison
from ppc_gym.atomic import atomic_dir
from ppc_gym.cli.args import _at_least, _floats, _names, _names_from, _nonempty, _seeds, _whole
from ppc_gym.cli.output import output_dir
from ppc_gym.design import (
    BUDGET_SIM_S,
    DEFAULT_SEEDS,
    DEFAULT_TUNERS,
    HELD_OUT_PAYLOADS,
    TRAIN_PAYLOADS,
    TUNE_VARIANTS,
    VARIANTS,
)
from ppc_gym.tasks import load_task
from ppc_gym.tuning.env_workers import env_workers
from ppc_gym.tuning.tune_study import quiet_interrupted_trials


def cmd_compare_tuners(args) -> int:
    from ppc_gym.tuning.rl import shipped_name  # torch: only where RL is asked for

    task = load_task(args.task)
    for flag, payloads in (("--train-payloads", args.train_payloads), ("--held-out", args.held_out)):
        for payload in payloads:  # named by its flag, before any tuning
            task.payload(payload, flag)
    both = sorted(set(args.train_payloads) & set(args.held_out))
    if both:  # named by the flags here; Settings would name its fields
        raise ValueError(f"--held-out must differ from every --train-payloads entry; both hold {both} kg")
    quiet_interrupted_trials()
    tuners = list(DEFAULT_TUNERS) if args.tuners is None else list(args.tuners)
    if args.tuners is None and "rl" in tuners and shipped_name(task.name, TUNE_VARIANTS[args.tune_variant]) is None:
        tuners.remove("rl")  # said, not silently dropped
        print(
            f"note: no RL policy is shipped for {args.task} tuned on the {args.tune_variant} plant; the default "
            "tuners leave 'rl' out (--tuners ...,rl-train trains one within the budget)",
            file=sys.stderr,
        )
    settings = comparison.Settings(
        task=args.task,
        tuners=tuple(tuners),
        budget_sim_s=args.budget,
        train_payloads=tuple(args.train_payloads),
        held_out_payloads=tuple(args.held_out),
        seeds=tuple(args.seeds),
        variants=tuple(args.variants),
        tune_variant=args.tune_variant,
        jobs=args.jobs,
        limit=args.limit,
        hindsight=args.hindsight,
    )
    with output_dir(args, Path("runs") / f"tuners_{task.name}") as out:
        with atomic_dir(out) as tmp, env_workers():  # the folder appears whole, or not at all (rl-train's workers)
            board = comparison.compare_tuners(settings, tmp, make_figures=not args.no_figures)
    print(comparison.markdown(board, settings))
    print(comparison.aims(board, [v for v in ("ideal", "delay") if v in settings.variants]))
    print(f"wrote {out}: leaderboard.csv, leaderboard.md, per_seed.csv, figures, tuners/ and runs/")
    return 0


def add(sub) -> None:
    p = sub.add_parser("compare-tuners", help="the paper's gains vs hand, Optuna and RL tuning, on held-out payloads")
    p.add_argument("task", type=_nonempty, help="case1, case2, an env id or a task YAML file")
    p.add_argument(
        "--tuners",
        type=_names,
        default=None,
        help=f"comma-separated tuners (default: {','.join(DEFAULT_TUNERS)}; or module:Class)",
    )
    p.add_argument(
        "--budget",
        type=_at_least(0, strict=True),
        default=BUDGET_SIM_S,
        help=f"simulated seconds each tuner may spend on the training payloads (default: {BUDGET_SIM_S:g})",
    )
    p.add_argument("--train-payloads", type=_floats, default=list(TRAIN_PAYLOADS), help="kg, the tuners' only payloads")
    p.add_argument("--held-out", type=_floats, default=list(HELD_OUT_PAYLOADS), help="kg, never a training payload")
    p.add_argument("--seeds", type=_seeds, default=list(DEFAULT_SEEDS), help="seeds of the stochastic tuners")
    p.add_argument(
        "--variants",
        type=_names_from(list(VARIANTS)),
        default=list(VARIANTS),
        help=f"plant variants evaluated ({','.join(VARIANTS)})",
    )
    p.add_argument(
        "--tune-variant",
        choices=list(TUNE_VARIANTS),
        default="ideal",
        help="plant the tuners simulate: a variant, or 'randomised' (drawn per trial: tuning for robustness; "
        "default: ideal)",
    )
    p.add_argument("--jobs", type=_whole(1), default=2, help="processes for the evaluation runs (default: 2)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument(
        "--limit",
        action="store_true",
        help="add the physical limit (ppc-gym oracle) as a 'limit' row and "
        "in the figure; minutes per payload until cached",
    )
    p.add_argument(
        "--hindsight",
        action="store_true",
        help="add the best constant gains and the best start-up gain schedule for each payload, known (ideal and "
        "delay plants), as 'hindsight' and 'hindsight-schedule' rows and in the figure; about two minutes each "
        "per payload and plant until cached",
    )
    p.add_argument("--out", type=_nonempty, help="output folder (default: runs/tuners_TASK)")
    p.add_argument("--overwrite", action="store_true", help="replace the results already in --out")
    p.set_defaults(func=cmd_compare_tuners)
