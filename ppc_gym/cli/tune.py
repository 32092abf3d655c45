"""`ppc-gym tune` and `tune-worker`: an Optuna search of the PPC gains on a study that workers on several
machines may share (`ppc_gym.tuning.optuna_tuner`; the study's edges: `ppc_gym.tuning.tune_study`)."""

from __future__ import annotations

import os
import socket
from pathlib import Path

from ppc_gym.atomic import claim
from ppc_gym.cli.args import _add_common_flags, _at_least, _nonempty, _storage_url, _whole, plant_options
from ppc_gym.cli.output import compare_table
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.tasks import load_task
from ppc_gym.tuning.optuna import (
    finished_last,
    join,
    load_search_space,
    open_study,
    run_workers,
    search,
    study_settings,
)
from ppc_gym.tuning.tune_study import evaluate, finish, named_storage_errors, quiet_interrupted_trials


def cmd_tune(args) -> int:
    quiet_interrupted_trials()
    task = load_task(args.task)
    space = load_search_space(args.space, task)
    out = Path(args.out or Path("runs") / f"tune_{task.name}")
    storage = args.storage or f"sqlite:///{(out / 'optuna.db').resolve()}"
    if args.workers > 1 and storage.startswith("sqlite"):
        raise ValueError(
            f"--workers {args.workers} needs a database server (--storage postgresql://...) or a "
            f"journal file (--storage journal:PATH); SQLite is single-process, got {storage}"
        )
    with claim(out):  # one `tune` at a time on a folder (and its SQLite study); workers join by --storage
        return _tune(args, task, space, out, storage)


def _tune(args, task, space, out: Path, storage: str) -> int:
    out.mkdir(parents=True, exist_ok=True)
    trials = args.trials if args.trials is not None or args.budget_sim_s is not None else 30
    settings = dict(
        budget_sim_s=args.budget_sim_s,
        n_trials=trials,
        plant_options=plant_options(args),
        sampler=args.sampler,
        seed=args.seed,
        storage=storage,
        study_name=args.study or f"{task.name}_{Path(args.space).stem}",
        heartbeat_s=args.heartbeat,
    )
    with named_storage_errors(storage):
        if args.workers == 1:
            study, best = search(task, space, **settings)
        else:  # the study and the paper's trial are made here, once, before the workers start
            study, objective, _ = open_study(task, space, worker="main", **settings)
            study, best = run_workers(args.workers, study, objective, storage, args.heartbeat)
        _tune_outputs(study, best, settings["plant_options"], out, args.seed)
    return 0


def _tune_outputs(study, best, options, out: Path, seed: int) -> None:
    """A finished study's files and its evaluation (`tune_study.finish`, `evaluate`), said."""
    done = finish(study, best, out)
    trial, counts, paper = done["trial"], done["counts"], done["paper"]
    paper_text = "not finished" if paper is None else "pruned" if paper.value is None else f"{paper.value:.4f}"
    print(
        f"best score {trial.value:.4f} ({'feasible' if done['feasible'] else 'no trial feasible'}; worst |e|/w1 "
        f"{trial.user_attrs['worst_error_ratio']:.3f}) after {counts.get('COMPLETE', 0)} completed and "
        f"{counts.get('PRUNED', 0)} pruned trials ({counts.get('FAIL', 0)} failed), "
        f"{done['spent_sim_s']:.0f} simulated s; paper's gains: {paper_text}; gains in {done['best_path']}"
    )
    trained, held_out, rows = evaluate(study, done["best_path"], options, out, seed)
    print(compare_table(rows))
    print(f"evaluated on the training payloads {trained} kg and on {held_out} kg, held out (never run while tuning)")
    print(f"wrote {out}/best_gains.yaml, tuning_curve.png and evaluation/")


def cmd_tune_worker(args) -> int:
    quiet_interrupted_trials()
    worker = args.worker_id or f"{socket.gethostname()}:{os.getpid()}"
    with named_storage_errors(args.storage):
        study, best = join(args.storage, args.study, worker, args.heartbeat)
        if args.out and finished_last(study, worker):  # whoever finishes the budget writes the summary
            options = study_settings(study)["plant_options"]
            _tune_outputs(study, best, None if options is None else PlantOptions(**options), Path(args.out), 0)
        else:
            print(f"worker {worker}: study {args.study} is done")
    return 0


def add(sub) -> None:
    p = sub.add_parser(
        "tune", help="Optuna search of the PPC gains (SQLite study by default, resumable; PostgreSQL for many workers)"
    )
    p.add_argument("task", type=_nonempty)
    p.add_argument(
        "--space", type=_nonempty, default="ppc_default", help="search-space YAML or a name in tuning/search/"
    )
    p.add_argument(
        "--trials",
        type=_whole(1),
        help="the study's budget of finished trials, over every worker and "
        "every resume (default 30 unless --budget-sim-s is given)",
    )
    p.add_argument(
        "--budget-sim-s", type=_at_least(0, strict=True), help="stop once the trials have simulated this many seconds"
    )
    p.add_argument(
        "--sampler",
        choices=("tpe", "cmaes"),
        default="tpe",
        help="tpe: safety as constraints; cmaes: safety as a penalty only",
    )
    p.add_argument("--workers", type=_whole(1), default=1, help="local worker processes on the study (needs a server)")
    p.add_argument(
        "--storage",
        type=_storage_url,
        help="Optuna storage: sqlite:///F.db (default OUT/optuna.db), postgresql://USER@HOST:PORT/DB, or journal:PATH",
    )
    p.add_argument("--study", type=_nonempty, help="study name (default: TASK_SPACE); an existing study is resumed")
    p.add_argument(
        "--heartbeat",
        type=_whole(1),
        default=10,
        help="seconds between a trial's heartbeats; a trial silent for 3 of them is failed and retried",
    )
    _add_common_flags(
        p,
        "output folder (default: runs/tune_TASK); an existing study there is resumed",
        seed_help="the study's sampler seed (each worker and resume derives its own from it)",
        overwrite=False,
    )
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("tune-worker", help="join a running `tune` study from this machine (PostgreSQL URL)")
    p.add_argument(
        "--storage", type=_storage_url, required=True, help="the study's storage URL (postgresql://... or journal:PATH)"
    )
    p.add_argument("--study", type=_nonempty, required=True, help="the study's name")
    p.add_argument("--worker-id", type=_nonempty, help="this worker's name in the study (default: HOST:PID)")
    p.add_argument("--heartbeat", type=_whole(1), default=10, help="seconds between a trial's heartbeats")
    p.add_argument("--out", type=_nonempty, help="if this worker finishes the study's budget, write the summary here")
    p.set_defaults(func=cmd_tune_worker)
