"""`ppc-gym`: run, compare and sweep controllers on the tasks of envs/."""

from __future__ import annotations

import argparse
import contextlib
import itertools
import logging
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from ppc_gym import interrupts
from ppc_gym.atomic import InUse, atomic_dir, check_writable, claim, is_leftover
from ppc_gym.checks import DQ_NOISE_MAX, Q_NOISE_MAX
from ppc_gym.results import outcome
from ppc_gym.runs import compare, run_one


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the usage text is one --help away)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _finite(text: str) -> float:
    """A float flag: NaN and inf are usage errors (they would reach the plant and the results)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _at_least(low: float, strict: bool = False, high: float | None = None):
    """A finite-number flag >= low (> low when strict; <= high when given): noise levels, budgets, times."""
    accepted = f"a finite number {'>' if strict else '>='} {low:g}" + (f" and <= {high:g}" if high is not None else "")

    def check(text: str) -> float:
        try:
            value = _finite(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}") from None
        if value < low or (strict and value == low) or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}")
        return value

    return check


def _whole(low: int):
    """A whole-number flag >= low: counts (trials, workers, points, timesteps), seconds, seeds."""
    accepted = f"a whole number >= {low}"

    def check(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}")
        return value

    return check


_seed = _whole(0)  # NumPy's generators take no negative seed


def _seeds(text: str) -> list[int]:
    """Comma-separated distinct seeds, each a whole number >= 0 (one run folder per seed)."""
    accepted = "comma-separated distinct whole numbers >= 0"
    try:
        values = [_seed(v.strip()) for v in text.split(",") if v.strip()]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}") from None
    if not values or len(set(values)) < len(values):
        raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}")
    return values


def _floats(text: str) -> list[float]:
    """Comma-separated distinct finite numbers (payloads: each names one run folder)."""
    accepted = "comma-separated distinct finite numbers"
    try:
        values = [_finite(v) for v in text.split(",") if v.strip()]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}") from None
    if not values or len(set(values)) < len(values):
        raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}")
    return values


def _storage_url(text: str) -> str:
    """An Optuna storage (journal:PATH or a database URL), checked before any trial: a journal's
    folder must exist; a URL must parse and name a known database kind (SQLAlchemy's own parser)."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import SQLAlchemyError

    if text.startswith("journal:"):
        path = Path(text[len("journal:") :]).expanduser().resolve()
        if not text[len("journal:") :] or not path.parent.is_dir() or path.is_dir():
            raise argparse.ArgumentTypeError(f"journal:PATH needs a file in an existing folder, got {text!r}")
        if not _journal_like(path):
            raise argparse.ArgumentTypeError(f"journal:PATH must be an Optuna journal (JSON lines), got {text!r}")
        return text

    try:
        url = make_url(text)
        url.get_dialect()  # an unknown database kind fails here
    except SQLAlchemyError:
        raise argparse.ArgumentTypeError(f"expected a database URL such as sqlite:///study.db, got {text!r}") from None
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
        path = Path(url.database).expanduser().resolve()
        if not path.parent.is_dir():
            raise argparse.ArgumentTypeError(
                f"the SQLite file's folder {str(path.parent)!r} does not exist (in {text!r})"
            )
        if path.is_dir() or (path.is_file() and path.stat().st_size and not _sqlite_like(path)):
            raise argparse.ArgumentTypeError(f"expected a new or SQLite database file, got {text!r}")
    return text


def _journal_like(path: Path) -> bool:
    """A missing or empty file, or one whose first line is JSON (Optuna's journal is JSON lines)."""
    import json

    if not path.is_file():
        return True
    with open(path, "rb") as fh:
        first = fh.readline(1 << 20).strip()
    try:
        return not first or isinstance(json.loads(first), dict)
    except ValueError:
        return False


def _sqlite_like(path: Path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(16) == b"SQLite format 3\x00"


@contextlib.contextmanager
def _named_storage_errors(storage: str):
    """A study storage that cannot be opened or read (no server there, a broken database file: SQLAlchemy's
    errors, whose text runs over several lines) is a one-line error naming it."""
    from sqlalchemy.exc import SQLAlchemyError

    try:
        yield
    except SQLAlchemyError as exc:
        reason = (str(getattr(exc, "orig", None) or exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ValueError(f"--storage {storage!r} cannot be used: {reason}") from None


def _names_from(choices):
    """Comma-separated names, each one of `choices`."""
    accepted = f"comma-separated distinct names from {','.join(choices)}"

    def check(text: str) -> list[str]:
        try:
            names = _names(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}") from None
        if not set(names) <= set(choices):
            raise argparse.ArgumentTypeError(f"expected {accepted}, got {text!r}")
        return names

    return check


def _nonempty(text: str) -> str:
    """A name or path flag: an empty one would silently mean the default."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a non-empty name or path, got {text!r}")
    return text


def _names(text: str) -> list[str]:
    """Comma-separated distinct names (controllers, tuners: each names one run folder)."""
    names = [v.strip() for v in text.split(",") if v.strip()]
    if not names or len(set(names)) < len(names):
        raise argparse.ArgumentTypeError(f"expected comma-separated distinct names, got {text!r}")
    return names


def table(results: dict) -> str:
    """The per-joint table printed after a run."""
    head = f"{'joint':>6} {'w1':>7} {'RMSTE':>8} {'max|e|':>8} {'max|e|/w1':>10} {'t out(s)':>8} {'sat':>6}"
    lines = [
        f"{results['task']} / {results['controller']} / payload {results['payload_kg']:g} kg / "
        f"t_u {results['t_u']} s / seed {results['seed']}",
        head,
    ]
    for j, name in enumerate(results["joints"]):
        lines.append(
            f"{name:>6} {results['w1'][j]:7.4f} {results['rmste'][j]:8.4f} {results['max_abs_error'][j]:8.4f} "
            f"{results['max_error_ratio'][j]:10.3f} {results['time_outside_bounds_s'][j]:8.3f} "
            f"{results['saturation_fraction'][j]:6.3f}"
        )
    status = {"halted": "HALTED (safety)", "incomplete": "incomplete"}.get(outcome(results), "completed")
    clearance = results["min_clearance_m"]
    lines.append(
        f"{status}; collision: {results['collision']}; "
        f"min clearance: {'n/a' if clearance is None else f'{clearance:.4f} m'}; "
        f"inside bounds: {max(results['max_error_ratio']) < 1}; outcome: {outcome(results)}"
    )
    return "\n".join(lines)


# What each command leaves at the top of its folder: run (results.json), compare and sweep (summary.csv),
# train-rl (summary.json), compare-tuners (leaderboard.csv); an interrupted compare leaves run folders only.
OUTPUT_MARKS = ("results.json", "summary.csv", "summary.json", "leaderboard.csv")


def holds_results(folder: Path) -> bool:
    """Whether a ppc-gym command wrote `folder` (so that --overwrite may replace it whole)."""
    if any((folder / name).is_file() for name in OUTPUT_MARKS):
        return True
    return any((child / "results.json").is_file() for child in folder.iterdir() if child.is_dir())


@contextlib.contextmanager
def output_dir(args, default: Path):
    """Where a command writes, held for the block (`atomic.claim`: a second command on the same folder
    refuses at once, naming this process). Earlier results are never overwritten silently: a default
    folder that already holds results gets a numbered sibling (runs/x_2, ...; one that another command
    holds is skipped), an explicit --out needs --overwrite. A folder no ppc-gym command wrote is never
    replaced, --overwrite or not (it would be deleted whole). The checks run under the lock, so that
    a command finishing meanwhile cannot have its results replaced unasked."""
    out = check_writable(Path(args.out) if args.out else default)
    with claim(out):
        if _may_write(args, out):
            yield out
            return
    for k in itertools.count(2):
        sibling = out.parent / f"{out.name}_{k}"
        if sibling.exists():
            continue
        with contextlib.ExitStack() as stack:
            try:
                stack.enter_context(claim(sibling))
            except InUse:
                continue
            if sibling.exists():  # finished by another command meanwhile
                continue
            yield sibling
            return


def _may_write(args, out: Path) -> bool:
    """Whether `out` itself may take the results (False: a default folder holding results, so a
    numbered sibling); an explicit --out that may not is an error."""
    if not out.exists() or all(is_leftover(p) for p in out.iterdir()):
        return True  # leftovers of an interrupted write are no results
    ours = holds_results(out)
    if args.overwrite and ours:
        return True
    if args.out and not ours:
        raise ValueError(
            f"--out {str(out)!r} holds files no ppc-gym command wrote (no {', '.join(OUTPUT_MARKS)} or run "
            "folders): give a new or empty folder; --overwrite replaces earlier results only"
        )
    if args.out:
        raise ValueError(f"{out} already holds results; pass --overwrite to replace them, or another --out")
    return False


def check_out_file(path: str | Path) -> Path:
    """An --out that names a file (oracle's JSON): not a folder, and in a folder that can be written."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"--out must be a file, got {str(path)!r}, which is an existing folder")
    check_writable(path.parent, what=f"--out {str(path)!r}: its folder")
    return path


def plant_options(args):
    """PlantOptions from the --command-delay / --q-noise / --dq-noise flags (None: the ideal plant); the
    flags' parsers have checked the noise levels (finite, >= 0), and PlantOptions checks them again."""
    from ppc_gym.plant.sim import PlantOptions

    if not (args.command_delay or args.q_noise or args.dq_noise):
        return None
    return PlantOptions(command_delay=args.command_delay, q_noise_std=args.q_noise, dq_noise_std=args.dq_noise)


def _add_common_flags(
    p, out_help: str, plant: bool = True, seed_help: str | None = None, overwrite: bool = True
) -> None:
    """--seed, --out, --overwrite (unless the command resumes what --out holds), and the plant's fidelity flags."""
    p.add_argument("--seed", type=_seed, default=0, help=seed_help)
    p.add_argument("--out", type=_nonempty, help=out_help)
    if overwrite:
        p.add_argument("--overwrite", action="store_true", help="replace the results already in --out")
    if plant:
        _add_delay_flag(p)
        p.add_argument(
            "--q-noise", type=_at_least(0, high=Q_NOISE_MAX), default=0.0, help="encoder position noise, rad (std)"
        )
        p.add_argument(
            "--dq-noise", type=_at_least(0, high=DQ_NOISE_MAX), default=0.0, help="encoder velocity noise, rad/s (std)"
        )


def cmd_run(args) -> int:
    from ppc_gym.tasks import load_task

    task = load_task(args.task)
    payload = task.payload_kg if args.payload is None else task.payload(args.payload, "--payload")
    controller = args.controller or ("ppc" if args.gains is None else None)
    name = controller or Path(args.gains).stem
    with output_dir(args, Path("runs") / task.name / f"{name}_{payload:g}kg_seed{args.seed}") as out:
        results = run_one(task, controller, args.gains, payload, args.seed, out, options=plant_options(args))
    print(table(results))
    print(f"wrote {out}: results.json, trace.npz, " + ", ".join(sorted(p.name for p in out.glob("*.png"))))
    return 0


def compare_table(rows: list[dict]) -> str:
    joints = rows[0]["joints"]
    head = f"{'controller':>22} {'kg':>4} " + " ".join(f"{j:>7}" for j in joints) + "  worst|e|/w1  sat  coll  status"
    lines = ["RMSTE (rad) per joint", head]
    for r in rows:
        lines.append(
            f"{r['controller']:>22} {r['payload_kg']:4g} "
            + " ".join(f"{v:7.4f}" for v in r["rmste"])
            + f"  {max(r['max_error_ratio']):11.3f} {max(r['saturation_fraction']):4.2f}"
            + f"  {'yes' if r['collision'] else 'no':>4}  {outcome(r)}"
        )
    return "\n".join(lines)


def cmd_compare(args) -> int:
    from ppc_gym.tasks import load_task

    task = load_task(args.task)
    for payload in args.payload or ():  # named by its flag, before any run
        task.payload(payload, "--payload")
    with output_dir(args, Path("runs") / f"compare_{task.name}") as out:
        rows = compare(args.task, args.controllers, args.payload, out, seed=args.seed, options=plant_options(args))
    print(compare_table(rows))
    print(f"wrote {len(rows)} run folders, summary.csv and figures under {out}")
    return 0


def cmd_sweep(args) -> int:
    from ppc_gym.tasks import load_task

    task = load_task(args.task)
    heaviest = args.max
    if heaviest is None:  # the arm's rated payload (Baxter's 2.2 kg, from its task file)
        heaviest = task.max_payload_kg
        if not math.isfinite(heaviest):
            raise ValueError(f"task {args.task} declares no max_payload_kg: give the sweep's --max (kg)")
    task.payload(args.min, "--min")
    task.payload(heaviest, "--max")
    if not args.min < heaviest:
        raise ValueError(f"a sweep needs --min < --max (kg), got --min {args.min:g}, --max {heaviest:g}")
    payloads = np.round(np.linspace(args.min, heaviest, args.points), 4).tolist()  # floats, for messages
    with output_dir(args, Path("runs") / f"sweep_{args.task}") as out:
        rows = compare(args.task, args.controllers, payloads, out, seed=args.seed, options=plant_options(args))
    print(compare_table(rows))
    print(f"wrote {out}/payload_sweep.png and summary.csv")
    return 0


def cmd_oracle(args) -> int:
    """The physical limit of a task's start-up, bracketed, per payload (cached on disk)."""
    import json

    from ppc_gym.oracle import format_limit, physical_limits
    from ppc_gym.plant.sim import PlantOptions
    from ppc_gym.tasks import load_task

    if not args.t_end > args.t_u:
        raise ValueError(f"--t-end must exceed --t-u (s), got --t-u {args.t_u:g}, --t-end {args.t_end:g}")
    task = load_task(args.task)
    for payload in args.payload:  # named by its flag, before any solve
        task.payload(payload, "--payload")
    options = PlantOptions(command_delay=args.command_delay)
    print(
        f"{args.task}: smallest worst |e|/w1 over t in [{args.t_u:g}, {args.t_end:g}] s any torques within the "
        f"effort limits can reach from rest at q_d(0){' (command delay)' if args.command_delay else ''}; "
        f"solved from the heaviest payload down, each warm from the last"
    )
    limits = physical_limits(
        args.task,
        args.payload,
        options,
        t_u=args.t_u,
        t_end=args.t_end,
        use_cache=not args.no_cache,
        multistart=args.multistart,
        random_starts=args.random_starts,
        report=lambda limit: print(format_limit(limit), flush=True),
    )
    if args.out:
        from ppc_gym.atomic import write_text

        write_text(args.out, json.dumps([lim.summary() for lim in limits], indent=2))
        print(f"wrote {args.out}")
    return 0 if all(lim.converged for lim in limits) else 1


def cmd_tune(args) -> int:
    from ppc_gym.tasks import load_task
    from ppc_gym.tuning.optuna_tuner import load_search_space

    _no_traceback_for_interrupted_trials()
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
    from ppc_gym.tuning.optuna_tuner import open_study, run_workers, search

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
    with _named_storage_errors(storage):
        if args.workers == 1:
            study, best = search(task, space, **settings)
        else:  # the study and the paper's trial are made here, once, before the workers start
            study, objective, _ = open_study(task, space, worker="main", **settings)
            study, best = run_workers(args.workers, study, objective, storage, args.heartbeat)
        _tune_outputs(study, best, settings["plant_options"], out, args.seed)
    return 0


class _InterruptWithoutTraceback(logging.Filter):
    """Drops the traceback of a log record about a KeyboardInterrupt (the record itself stays)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.exc_info and isinstance(record.exc_info[1], KeyboardInterrupt):
            record.exc_info, record.exc_text = None, None
        return True


def _no_traceback_for_interrupted_trials() -> None:
    """Optuna logs a trial ended by Ctrl-C with the KeyboardInterrupt's traceback, dozens of lines
    for what the one-line 'interrupted' message says; its log handler exists once optuna is imported."""
    import optuna  # noqa: F401

    for handler in logging.getLogger("optuna").handlers:
        if not any(isinstance(f, _InterruptWithoutTraceback) for f in handler.filters):
            handler.addFilter(_InterruptWithoutTraceback())


def _tune_outputs(study, best, options, out: Path, seed: int) -> None:
    """Summary, best_gains.yaml, tuning_curve.png and evaluation/ of a finished study, from its
    completed trials only; the paper's trial is found by its user attribute."""
    from ppc_gym.tuning.optuna_tuner import (
        best_trial,
        paper_trial,
        save_gain_set,
        spent_sim_s,
        study_settings,
        trial_counts,
        tuning_curve,
    )

    settings = study_settings(study)
    trial, feasible = best_trial(study)
    paper = paper_trial(study)
    paper_text = "not finished" if paper is None else "pruned" if paper.value is None else f"{paper.value:.4f}"
    best_path = save_gain_set(best, out / "best_gains.yaml")
    tuning_curve(study, out / "tuning_curve.png")
    counts = trial_counts(study)
    print(
        f"best score {trial.value:.4f} ({'feasible' if feasible else 'no trial feasible'}; worst |e|/w1 "
        f"{trial.user_attrs['worst_error_ratio']:.3f}) after {counts.get('COMPLETE', 0)} completed and "
        f"{counts.get('PRUNED', 0)} pruned trials ({counts.get('FAIL', 0)} failed), "
        f"{spent_sim_s(study):.0f} simulated s; paper's gains: {paper_text}; gains in {best_path}"
    )
    trained, held_out = _evaluation_payloads(settings)
    rows = compare(
        settings["task"], ["ppc", str(best_path)], trained + held_out, out / "evaluation", seed=seed, options=options
    )
    print(compare_table(rows))
    print(f"evaluated on the training payloads {trained} kg and on {held_out} kg, held out (never run while tuning)")
    print(f"wrote {out}/best_gains.yaml, tuning_curve.png and evaluation/")


def _evaluation_payloads(settings: dict) -> tuple[list[float], list[float]]:
    """A study's training payloads, and the comparison's held-out ones that the task's arm may carry: a tuned
    gain set is judged on payloads its search never ran too."""
    from ppc_gym.comparison import HELD_OUT_PAYLOADS
    from ppc_gym.tasks import load_task

    trained = sorted(float(p) for p in settings["payloads"])
    heaviest = load_task(settings["task"]).max_payload_kg
    return trained, [p for p in HELD_OUT_PAYLOADS if p <= heaviest and p not in trained]


def cmd_tune_worker(args) -> int:
    import socket

    from ppc_gym.plant.sim import PlantOptions
    from ppc_gym.tuning.optuna_tuner import finished_last, join, study_settings

    _no_traceback_for_interrupted_trials()
    worker = args.worker_id or f"{socket.gethostname()}:{os.getpid()}"
    with _named_storage_errors(args.storage):
        study, best = join(args.storage, args.study, worker, args.heartbeat)
        if args.out and finished_last(study, worker):  # whoever finishes the budget writes the summary
            options = study_settings(study)["plant_options"]
            _tune_outputs(study, best, None if options is None else PlantOptions(**options), Path(args.out), 0)
        else:
            print(f"worker {worker}: study {args.study} is done")
    return 0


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
    from ppc_gym.tuning.rl import evaluate, ship_policy, train_seeds, training_payload_range

    with atomic_dir(out) as tmp, _env_workers():  # every seed trained, or no folder: an interrupted one leaves none
        summary = train_seeds(config, tmp)
    low, high = training_payload_range(config)
    payloads = sorted({low, high, *config["eval_payloads"]})
    evaluation, rl_rows = out / "evaluation", []
    algo = _algorithm_loader(config)
    for seed in config["seeds"]:
        model = algo.load(out / f"seed{seed}" / "best_model.zip", device="cpu")
        for p in payloads:
            folder = evaluation / f"rl_{config['algo']}_seed{seed}_{p:g}kg"
            rl_rows.append(
                (evaluate(model, config, p, folder, seed=args.seed, label=f"rl_{config['algo']}_seed{seed}"), folder)
            )
    rows = compare(config["env_id"], ["ppc"], payloads, evaluation, seed=args.seed, extra_rows=rl_rows)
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


@contextlib.contextmanager
def _env_workers():
    """Around work that may train RL in env workers: the workers ignore Ctrl-C, and an interrupted work
    ends them before the enclosing atomic_dir removes its folder (a live worker still writes its monitor
    file there)."""
    _env_workers_ignore_ctrl_c()
    try:
        yield
    except BaseException:
        _end_env_workers()
        raise


def _env_workers_ignore_ctrl_c() -> None:
    """Ctrl-C reaches every process of the terminal's group: stable-baselines3's env workers, forked by
    multiprocessing's forkserver, would each print a KeyboardInterrupt traceback. A forkserver started with
    SIGINT ignored forks workers that ignore it too (Python keeps an inherited SIG_IGN); this process still
    gets Ctrl-C and unwinds, and the workers end when their pipes close. (A Ctrl-C in the few milliseconds
    the forkserver takes to start is lost; tuning/rl.py's make_vec_env also makes each worker ignore SIGINT
    once it builds its env, and train() closes them on the way out.)"""
    import multiprocessing.forkserver

    if threading.current_thread() is not threading.main_thread():
        return  # signals can only be set from the main thread
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        multiprocessing.forkserver.ensure_running()
    except ChildProcessError:
        pass  # a forkserver this process did not start (inherited over a fork): its workers ignore Ctrl-C themselves
    finally:
        signal.signal(signal.SIGINT, previous)


def _end_env_workers(wait_s: float = 10.0) -> None:
    """End the env workers an interrupted training left (they ignore Ctrl-C, see above): the processes this
    one started and, where /proc lists processes, any child of the forkserver whose start Ctrl-C cut short
    (no process object knows it, and it would still write its monitor file into the folder being removed)."""
    import multiprocessing
    import multiprocessing.forkserver

    workers = multiprocessing.active_children()
    for worker in workers:
        worker.terminate()
    for worker in workers:
        worker.join(wait_s)
    server = getattr(multiprocessing.forkserver._forkserver, "_forkserver_pid", None)
    strays = _live_children(server) if server else []
    for pid in strays:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + wait_s
    while strays and time.monotonic() < deadline:
        time.sleep(0.02)
        strays = [pid for pid in strays if pid in _live_children(server)]


def _live_children(parent: int) -> list[int]:
    """Pids of `parent`'s children that have not ended (zombies count as ended), from /proc; [] without it."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, IndexError, ValueError):
            state, ppid = stat.read_text().rsplit(")", 1)[1].split()[:2]
            if int(ppid) == parent and state != "Z":
                found.append(int(stat.parent.name))
    return found


def _algorithm_loader(config):
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[config["algo"]]


def cmd_compare_tuners(args) -> int:
    from ppc_gym.comparison import DEFAULT_TUNERS, VARIANTS, Settings, aims, compare_tuners, markdown
    from ppc_gym.tasks import load_task
    from ppc_gym.tuning.rl import shipped_name

    task = load_task(args.task)
    for flag, payloads in (("--train-payloads", args.train_payloads), ("--held-out", args.held_out)):
        for payload in payloads:  # named by its flag, before any tuning
            task.payload(payload, flag)
    both = sorted(set(args.train_payloads) & set(args.held_out))
    if both:  # named by the flags here; Settings would name its fields
        raise ValueError(f"--held-out must differ from every --train-payloads entry; both hold {both} kg")
    _no_traceback_for_interrupted_trials()
    tuners = list(DEFAULT_TUNERS) if args.tuners is None else list(args.tuners)
    if args.tuners is None and "rl" in tuners and shipped_name(task.name, VARIANTS[args.tune_variant]) is None:
        tuners.remove("rl")  # said, not silently dropped
        print(
            f"note: no RL policy is shipped for {args.task} tuned on the {args.tune_variant} plant; the default "
            "tuners leave 'rl' out (--tuners ...,rl-train trains one within the budget)",
            file=sys.stderr,
        )
    settings = Settings(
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
        with atomic_dir(out) as tmp, _env_workers():  # the folder appears whole, or not at all (rl-train's workers)
            board = compare_tuners(settings, tmp, make_figures=not args.no_figures)
    print(markdown(board, settings))
    print(aims(board, [v for v in ("ideal", "delay") if v in settings.variants]))
    print(f"wrote {out}: leaderboard.csv, leaderboard.md, per_seed.csv, figures, tuners/ and runs/")
    return 0


def _add_delay_flag(p) -> None:
    p.add_argument(
        "--command-delay",
        nargs="?",
        const=1,
        default=0,
        type=_delay_steps,
        metavar="STEPS",
        help="apply each torque STEPS control periods late (1 ms each at Baxter's rate; the flag alone: 1)",
    )


def _delay_steps(text: str) -> int:
    from ppc_gym.plant.sim import MAX_COMMAND_DELAY

    if not text.isdigit() or int(text) > MAX_COMMAND_DELAY:
        raise argparse.ArgumentTypeError(
            f"expected a whole number of control periods 0-{MAX_COMMAND_DELAY}, given {text!r}"
        )
    return int(text)


def build_parser() -> argparse.ArgumentParser:
    from ppc_gym import __version__

    parser = _Parser(prog="ppc-gym", description=__doc__)
    parser.add_argument("--version", action="version", version=f"ppc-gym {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run one controller on a task and write its run folder")
    p.add_argument("task", type=_nonempty, help="case1, case2, case3, an env id, or a task YAML file")
    p.add_argument("--controller", type=_nonempty, help="ppc, pid, funnel, or a gain set's name (default: ppc)")
    p.add_argument("--gains", type=_nonempty, help="a gain-set YAML file or a shipped set's name")
    p.add_argument("--payload", type=_finite, help="payload at the hand, kg (default: the task's)")
    _add_common_flags(p, "run folder (default: runs/TASK/CONTROLLER_PAYLOADkg_seedN)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("compare", help="several controllers x payloads on one task, with summary.csv")
    p.add_argument("task", type=_nonempty)
    p.add_argument("--controllers", type=_names, default=["ppc", "pid", "funnel"])
    p.add_argument("--payload", type=_floats, help="comma-separated payloads in kg (default: the task's)")
    _add_common_flags(p, "output folder (default: runs/compare_TASK)")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("sweep", help="payload sweep: max |e|/w1 against payload per controller")
    p.add_argument("task", type=_nonempty)
    p.add_argument("--controllers", type=_names, default=["ppc", "pid", "funnel"])
    p.add_argument("--min", type=_finite, default=0.0)
    p.add_argument("--max", type=_finite, help="heaviest payload, kg (default: the task's max_payload_kg)")
    p.add_argument("--points", type=_whole(2), default=12, help="payloads from --min to --max (default: 12)")
    _add_common_flags(p, "output folder (default: runs/sweep_TASK)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "oracle",
        help="the physical limit: the start-up error no torque sequence within the effort "
        "limits can beat, bracketed (trajectory optimisation; needs the oracle extra)",
    )
    p.add_argument("task", type=_nonempty, help="case1, case2, an env id or a task YAML file")
    p.add_argument("--payload", type=_floats, default=[0.0], help="comma-separated payloads, kg (default: 0)")
    p.add_argument("--t-u", type=_at_least(0), default=0.1, help="errors are judged from this time, s (default: 0.1)")
    p.add_argument("--t-end", type=_at_least(0, strict=True), default=0.4, help="... to this time, s (default: 0.4)")
    _add_delay_flag(p)
    p.add_argument("--no-cache", action="store_true", help="recompute instead of reading the disk cache")
    p.add_argument(
        "--multistart",
        action="store_true",
        help="also solve every payload from the cold start and keep "
        "the better optimum (evidence of a global one; slower)",
    )
    p.add_argument(
        "--random-starts",
        type=_whole(0),
        default=0,
        metavar="K",
        help="also solve every payload cold from K random starts that swing the arm before t_u, "
        "keep the best, and list every start's value (evidence of a global optimum; K times slower)",
    )
    p.add_argument("--out", type=_nonempty, help="also write the limits as JSON to this file")
    p.set_defaults(func=cmd_oracle, out_is_file=True)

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

    from ppc_gym.comparison import DEFAULT_SEEDS, DEFAULT_TUNERS, HELD_OUT_PAYLOADS, TRAIN_PAYLOADS, VARIANTS, Settings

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
        default=Settings.budget_sim_s,
        help=f"simulated seconds each tuner may spend on the training payloads (default: {Settings.budget_sim_s:g})",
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
        choices=list(VARIANTS),
        default="ideal",
        help="plant variant the tuners simulate (default: ideal)",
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
        help="add the best constant gains for each payload, known (ideal and delay plants), as a 'hindsight' "
        "row and in the figure; about two minutes per payload and plant until cached",
    )
    p.add_argument("--out", type=_nonempty, help="output folder (default: runs/tuners_TASK)")
    p.add_argument("--overwrite", action="store_true", help="replace the results already in --out")
    p.set_defaults(func=cmd_compare_tuners)
    return parser


def main(argv: list[str] | None = None) -> int:
    """The CLI: 0 done, 1 a result that failed its own check, 2 a clear error (one line), 130 / 143
    stopped by Ctrl-C / SIGTERM (one line, no traceback; folders being written are removed). SIGTERM
    raises as Ctrl-C does, and both are recorded (`ppc_gym.interrupts`), so that one a library swallowed
    still stops the command before it writes anything that reads as complete."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2, its one line already printed)
        return exc.code
    code = None
    try:
        with interrupts.installed():
            try:
                code = _run_command(args)
            except KeyboardInterrupt:
                code = interrupts.exit_code()
                print(f"ppc-gym: {_how(code)}; folders being written were removed, complete ones kept", file=sys.stderr)
    finally:
        if argv is None:  # the program itself (not a caller in Python): its exit, too, stops at a signal
            _late_signals_end_at_once(code)
    return code


def _how(code: int) -> str:
    return {130: "interrupted", 143: "terminated (SIGTERM)"}.get(code, "interrupted")


def _late_signals_end_at_once(code: int | None) -> None:
    """A Ctrl-C or SIGTERM after the command, while the interpreter exits (atexit handlers, library
    finalizers: up to a second), would end the process by Python's defaults: killed by the signal,
    with no line, or a KeyboardInterrupt traceback. It ends it at once instead, with the status and one
    line that a signal during the command gives (or silently, with the status, after an interrupted
    command); what the command wrote is whole already."""
    if threading.current_thread() is not threading.main_thread():
        return

    def late(signum, frame):
        status = 128 + signum
        if code not in (130, 143):
            print(f"ppc-gym: {_how(status)} as it exited; the command had finished", file=sys.stderr)
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code if code in (130, 143) else status)

    for sig in interrupts.SIGNALS:
        signal.signal(sig, late)


def _run_command(args) -> int:
    import yaml

    from ppc_gym.planning.planner import PlanningError

    try:
        if getattr(args, "out", None):  # before any simulation: a run must be able to keep its results
            check_out_file(args.out) if getattr(args, "out_is_file", False) else check_writable(args.out)
        code = args.func(args)
        interrupts.check()  # a signal that a library swallowed on the way: not a success
        return code
    # ImportError: an extra not installed (rl, oracle, postgres); its message says which
    except (ValueError, FileNotFoundError, KeyError, PlanningError, yaml.YAMLError, ImportError) as exc:
        print(f"ppc-gym: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # permissions, a full disk: name the file
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"ppc-gym: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
