"""The tuner comparison behind `ppc-gym compare-tuners`: which gain-tuning method to trust.

Every tuner gets the same budget, in simulated seconds of the task, spent on the *training*
payloads only; each result (a constant gain set or a gain-setting policy) is then run on held-out
payloads it never saw, and on the training ones, on every plant variant. Each evaluation is a run
folder in the one result format; `leaderboard.csv` is computed from those folders alone (and
`leaderboard_from_folder` recomputes it, which the tests do).

    OUT/tuners/TUNER_seedK/tuning.json            what the tuning cost, the gains or policy it found
    OUT/runs/TUNER_seedK/VARIANT/PAYLOADkg/       results.json, trace.npz
    OUT/leaderboard.csv, leaderboard.md, per_seed.csv, figures
"""

from __future__ import annotations

import contextlib
import functools
import json
import multiprocessing
import signal
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ppc_gym import interrupts, progress
from ppc_gym.atomic import write_text
from ppc_gym.design import (  # noqa: F401  (the design constants, read here by their old names too)
    BUDGET_SIM_S,
    DEFAULT_SEEDS,
    DEFAULT_TUNERS,
    HELD_OUT_PAYLOADS,
    TRAIN_PAYLOADS,
    TUNE_VARIANTS,
    VARIANTS,
)
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.results import FIGURE_KEYS, check_run, read_run, write_run
from ppc_gym.tasks import Task, load_task
from ppc_gym.tuning.tuners import Tuned, TuningProblem, make_tuner

WORST_CASE = "worst-case"  # the leaderboard's condition that takes, per seed, the worst over the others
BOUND_ROWS = ("hindsight", "hindsight-schedule", "limit")  # rows that know the payload: no tuner's rank


@dataclass(frozen=True)
class Settings:
    """What a comparison is run with (written to OUT/settings.json); checked when made.

    Attributes
    ----------
    task : str
        A task name of envs/ (case1, case2, pick, ...).
    tuners : tuple of str
        Registered tuner names (ppc_gym.tuning.tuners: paper, hand, optuna, optuna-cmaes, rl, rl-train, ...).
    budget_sim_s : float
        Simulated seconds of the task each tuner may spend, on the training payloads only.
    train_payloads, held_out_payloads : tuple of float
        kg; the tuners see the first alone, every result is judged on both, none in both.
    seeds : tuple of int
        One tuning per seed for each stochastic tuner (deterministic ones run once).
    variants : tuple of str
        The plant conditions every result is evaluated on (design.VARIANTS).
    tune_variant : str
        The plant the tuners simulate: a variant or "randomised" (design.TUNE_VARIANTS).
    jobs : int
        Processes for the tuning searches and the evaluation runs.
    limit, hindsight : bool
        Add the physical limit's rows, and the hindsight rows (best constant set and start-up schedule with
        the payload known); minutes per payload until cached.
    """

    task: str
    tuners: tuple[str, ...] = DEFAULT_TUNERS
    budget_sim_s: float = BUDGET_SIM_S
    train_payloads: tuple[float, ...] = TRAIN_PAYLOADS
    held_out_payloads: tuple[float, ...] = HELD_OUT_PAYLOADS
    seeds: tuple[int, ...] = DEFAULT_SEEDS
    variants: tuple[str, ...] = tuple(VARIANTS)
    tune_variant: str = "ideal"  # the plant the tuners simulate while tuning
    jobs: int = 2  # processes for the evaluation runs
    limit: bool = False  # add the physical limit (ppc_gym.oracle; minutes per payload, then cached)
    hindsight: bool = False  # add the best constant gains and start-up schedule per known payload (minutes, cached)

    def __post_init__(self):
        task = load_task(self.task)
        for name, values in (("train_payloads", self.train_payloads), ("held_out_payloads", self.held_out_payloads)):
            if not values:
                raise ValueError(f"{name} must name at least one payload (kg), got none")
            for p in values:
                task.payload(p, f"{name} entry")
        seen = sorted(set(self.train_payloads) & set(self.held_out_payloads))
        if seen:
            raise ValueError(f"held_out_payloads must differ from every training payload; both hold {seen} kg")
        for name in self.variants:
            if name not in VARIANTS:
                raise ValueError(f"plant variant must be one of {sorted(VARIANTS)}, got {name!r}")
        if self.tune_variant not in TUNE_VARIANTS:
            raise ValueError(f"tune_variant must be one of {sorted(TUNE_VARIANTS)}, got {self.tune_variant!r}")
        if not (np.isfinite(self.budget_sim_s) and self.budget_sim_s > 0):
            raise ValueError(f"budget_sim_s must be a positive number of simulated seconds, got {self.budget_sim_s}")
        if not self.seeds or not self.tuners:
            raise ValueError(f"give at least one seed and one tuner, got seeds {self.seeds}, tuners {self.tuners}")
        if int(self.jobs) < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs}")


# ----- tuning ------------------------------------------------------------------------------------
def tuning_problems(settings: Settings, task: Task, out: Path) -> dict[str, tuple[str, TuningProblem]]:
    """Each tuner's problem (stochastic ones once per seed) by key TUNER_seedK, in the settings' order."""
    problems = {}
    for name in settings.tuners:
        for seed in settings.seeds if make_tuner(name).stochastic else settings.seeds[:1]:
            problems[f"{name}_seed{seed}"] = (
                name,
                TuningProblem(
                    task=task,
                    train_payloads=tuple(settings.train_payloads),
                    budget_sim_s=float(settings.budget_sim_s),
                    plant_options=TUNE_VARIANTS[settings.tune_variant],
                    seed=int(seed),
                    out_dir=out / "tuners" / f"{name}_seed{seed}",
                ),
            )
    return problems


def tune_all(settings: Settings, task: Task, out: Path, meanwhile=None) -> dict[str, Tuned]:
    """Each tuner on the training payloads (stochastic ones once per seed); key TUNER_seedK. Tuners
    that say `parallel = True` (their result is a plain gain set) run in `jobs` processes; the rest,
    e.g. RL whose policy holds a model, run here, while the processes search; `meanwhile(results)` is then
    called here with those results (the comparison evaluates them before the searches end)."""
    problems = tuning_problems(settings, task, out)
    pooled = [k for k, (name, _) in problems.items() if getattr(make_tuner(name), "parallel", False)]
    results = {}
    with _progress(len(problems), "tuning", "tuner seed") as bar:

        def done(key: str, tuned: Tuned) -> None:
            results[key] = tuned
            spent = sum(t.sim_s for t in results.values())
            bar.set_postfix_str(
                f"{key} on the {settings.tune_variant} plant; {spent:.0f} of {len(problems) * settings.budget_sim_s:.0f}"
                " simulated s",
                refresh=False,
            )
            bar.update()

        def here() -> dict[str, Tuned]:
            for key, job in problems.items():
                if key not in results and key not in pooled:
                    done(key, _tune_one(job))
            return {key: results[key] for key in problems if key not in pooled}

        if settings.jobs > 1 and len(pooled) > 1:
            with _pool(settings.jobs) as pool:
                pending = pool.map(_tune_one, [problems[k] for k in pooled])  # submitted now: they run beside ours
                if meanwhile is not None:
                    meanwhile(here())
                for key, tuned in zip(pooled, pending):
                    done(key, tuned)
        else:
            pooled = []
        here()
    one_trial = task.duration() * len(settings.train_payloads) * 1.001  # a run is duration + dt long
    for key, (name, problem) in problems.items():
        tuned = results[key]
        if tuned.sim_s > settings.budget_sim_s + one_trial and name not in SHIPPED_TUNERS:
            raise ValueError(
                f"tuner {name} spent {tuned.sim_s:.1f} simulated s, over the budget "
                f"{settings.budget_sim_s:g} s and the {one_trial:.1f} s of the trial under way"
            )
        write_tuning_record(problem.out_dir, name, problem.seed, tuned)
    return {key: results[key] for key in problems}  # in the order of the settings


def _tune_one(job: tuple[str, TuningProblem]) -> Tuned:
    name, problem = job
    problem.out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    tuned = make_tuner(name).tune(problem)
    tuned.wall_s = tuned.wall_s or time.perf_counter() - start
    return tuned


# A search may finish the trial under way (one run per training payload) when its budget runs out;
# the leaderboard shows what each tuner spent.
SHIPPED_TUNERS = {"hand", "hand-guard", "rl"}  # report the cost of work done before the comparison, not within it


def write_tuning_record(folder: Path, name: str, seed: int, tuned: Tuned) -> None:
    record = {
        "tuner": name,
        "seed": seed,
        "kind": "gains" if tuned.gains is not None else "policy",
        "sim_s": tuned.sim_s,
        "wall_s": tuned.wall_s,
        "evaluations": tuned.evaluations,
        "unsafe_evaluations": tuned.unsafe_evaluations,
        "bound_evaluations": tuned.bound_evaluations,
        "progress": tuned.progress,
        "notes": tuned.notes,
        "env_kwargs": tuned.env_kwargs,
    }
    if tuned.gains is not None:
        from ppc_gym.tuning.optuna_tuner import save_gain_set

        save_gain_set(tuned.gains, folder / "gains.yaml")
        record["gains"] = tuned.gains.values
    write_text(folder / "tuning.json", json.dumps(record, indent=2, default=float))


# ----- evaluation --------------------------------------------------------------------------------
def evaluate_one(
    task: Task, key: str, tuned: Tuned, variant: str, payload: float, held_out: bool, out: Path, seed: int = 0
) -> dict:
    """One evaluation run of a tuner's result, written as a run folder; returns its results."""
    options = VARIANTS[variant]
    if tuned.gains is not None:
        from ppc_gym.experiment import run

        results, trace = run(task, tuned.gains, payload_kg=payload, seed=seed, plant_options=options, label=key)
    else:
        results, trace = policy_run(task, tuned, payload, options, seed, key)
    results.update(
        {
            "tuner": key.rsplit("_seed", 1)[0],
            "tuner_seed": int(key.rsplit("_seed", 1)[1]),
            "variant": variant,
            "held_out": bool(held_out),
        }
    )
    run_dir = out / "runs" / key / variant / f"{payload:g}kg"
    arrays = {k: v for k, v in trace.arrays().items() if k in FIGURE_KEYS}  # thousands of runs: these only
    # the leaderboard's figures of the run, from the arrays written: the report reads them instead of
    # 3000 traces; leaderboard_from_folder recomputes them from the traces (tests hold the two equal)
    results["leaderboard_figures"] = run_figures(results, arrays)
    write_run(run_dir, results, arrays, keys=FIGURE_KEYS)
    return results


def policy_run(task: Task, tuned: Tuned, payload: float, options: PlantOptions, seed: int, label: str):
    """A gain-setting policy for one whole run in the task's env (nothing terminates it early but a
    halt or a contact, as for a constant gain set), as (results, trace) of the one result format."""
    from ppc_gym.experiment import clearance_along, results_from_trace

    env = _policy_env(task, tuned, options, label)
    core = env.unwrapped
    obs, _ = env.reset(seed=seed, options={"payload": payload})
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(tuned.policy(obs))
        done = terminated or truncated
    trace = core.trace()
    trace.clearance = clearance_along(core.task, trace)
    results = results_from_trace(
        task, trace, core.plant, core.law, core.w1, label, payload, seed, duration_s=core.reference.duration
    )
    return results, trace


_POLICY_ENV: list = []  # (key, env): the last policy's env, reset for each payload (made once per policy
# and plant: a make costs 40 ms, a tenth of a run, and the runs come policy by policy, plant by plant)


def _policy_env(task: Task, tuned: Tuned, options: PlantOptions, label: str):
    import gymnasium as gym

    key = (task.id, label, id(tuned), repr(options))
    if _POLICY_ENV and _POLICY_ENV[0][0] == key:
        return _POLICY_ENV[0][1]
    kwargs = {
        **tuned.env_kwargs,
        "plant_options": options,
        "record_trace": True,
        "terminate_on_domain_violation": False,
        "terminate_on_bound": False,
    }
    for name in ("payload_range", "payload_choices", "payload_kg"):  # each run's payload: a reset option
        kwargs.pop(name, None)
    env = gym.make(f"ppc_gym:{task.id}", **kwargs)
    if tuned.wrap_env is not None:
        env = tuned.wrap_env(env)
    while _POLICY_ENV:
        _POLICY_ENV.pop()[1].close()
    _POLICY_ENV.append((key, env))
    return env


def _evaluate_job(args) -> dict:
    return evaluate_one(*args)


def evaluate_all(
    settings: Settings, task: Task, tuned: dict[str, Tuned], out: Path, processes: int | None = None
) -> list[dict]:
    """Every result on every variant x payload. Constant gain sets run in `processes` (default: the settings'
    jobs; each run is independent and seeded, so the order changes nothing); policies run here, as a trained
    model need not survive pickling (and a fork of a process that ran torch hangs in torch)."""
    processes = settings.jobs if processes is None else processes
    payloads = [(p, False) for p in settings.train_payloads] + [(p, True) for p in settings.held_out_payloads]
    jobs = [
        (task, key, t, v, p, held, out) for key, t in tuned.items() for v in settings.variants for p, held in payloads
    ]
    gain_jobs = [j for j in jobs if j[2].gains is not None]
    policy_jobs = [j for j in jobs if j[2].gains is None]
    with _progress(len(jobs), "evaluating", "run") as bar:
        if processes == 1 or len(gain_jobs) <= 1:
            return [_counted(bar, _evaluate_job(j)) for j in policy_jobs + gain_jobs]
        with _pool(processes) as pool:
            pending = pool.map(_evaluate_job, gain_jobs, chunksize=4)  # submitted now: they run beside the policies
            return [_counted(bar, _evaluate_job(j)) for j in policy_jobs] + [_counted(bar, r) for r in pending]


@contextlib.contextmanager
def _pool(jobs: int, fresh: bool = False):
    """A ProcessPoolExecutor that an interrupt stops at once: on KeyboardInterrupt (Ctrl-C, SIGTERM) the
    runs not yet started are cancelled and the workers are ended (a run under way would otherwise go on
    writing into the folder being removed); otherwise it ends as `with ProcessPoolExecutor(...)` does.
    `fresh`: workers forked from a fresh interpreter (forkserver), not from this process, which may hold
    torch's threads (a policy loaded or trained): a fork of a threaded process can inherit a lock that no
    thread of the child releases."""
    if fresh:
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(["ppc_gym.comparison"])
        raising = signal.getsignal(signal.SIGINT) is interrupts.handler
        pool = ProcessPoolExecutor(jobs, context, initializer=_signals_raise, initargs=(raising,))
    else:
        pool = ProcessPoolExecutor(max_workers=jobs)
    try:
        yield pool
    except KeyboardInterrupt:
        workers = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for worker in workers:
            worker.kill()  # not SIGTERM: a forked worker has the CLI's handler, and would print a traceback
        _wait_ended(workers, timeout_s=10)
        raise
    except BaseException:
        pool.shutdown(wait=True)
        raise
    pool.shutdown(wait=True)


def _signals_raise(raising: bool) -> None:
    """In a fresh worker, the signal handlers a forked one inherits from the CLI (see ppc_gym.interrupts)."""
    if raising:
        for sig in interrupts.SIGNALS:
            signal.signal(sig, interrupts.handler)


def _wait_ended(workers, timeout_s: float) -> None:
    """Join killed workers. The pool's manager thread joins them too, and when both reap one child at once
    the loser's `join` returns with the exit code not yet set (waitpid: no child), so wait for the code."""
    deadline = time.monotonic() + timeout_s
    for worker in workers:
        worker.join(max(0.0, deadline - time.monotonic()))
        while worker.exitcode is None and time.monotonic() < deadline:
            time.sleep(0.01)


def _progress(total: int, stage: str, unit: str):
    """A progress bar on stderr with its ETA, shown only on a terminal (quiet in pipes and logs)."""
    return progress.bar(total=total, desc=f"compare-tuners: {stage}", unit=unit)


def _counted(bar, result: dict) -> dict:
    bar.update()
    return result


# ----- the leaderboard, from run folders alone ---------------------------------------------------
def run_figures(results: dict, arrays: dict) -> dict:
    """The per-run figures of the leaderboard, from a run's results.json and trace.npz."""
    from ppc_gym.results import run_metrics

    m = run_metrics(results, arrays)
    t = np.asarray(arrays["t"])
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    effort = np.asarray(arrays["tau"]) / np.asarray(results["params"]["plant"]["effort_limit"])
    worst = max(m["max_error_ratio"])
    return {
        "worst_error_ratio": worst,
        "held": bool(worst < 1.0 and not m["halted"] and not m["collision"] and m["completed"]),
        "rmste_over_w1": float(np.mean(np.asarray(m["rmste"]) / np.asarray(results["w1"]))),
        "rms_effort": float(np.sqrt(np.mean(effort**2))),
        "saturated_s": float(np.asarray(arrays["saturated"]).any(axis=1).sum() * dt),
        "outside_domain_s": float(np.asarray(arrays["domain_violation"]).any(axis=1).sum() * dt),
        "contact": bool(m["collision"]),
    }


BOARD_ONLY_FIELDS = (  # figures over seeds, not of one seed: in leaderboard.csv, not per_seed.csv
    "worst_held_out_min",
    "worst_held_out_max",
    "worst_held_out_ci_low",
    "worst_held_out_ci_high",
    "rank",
    "tied_with",
)
LEADERBOARD_FIELDS = (
    "tuner",
    "variant",
    "seeds",
    "worst_held_out",
    *BOARD_ONLY_FIELDS,
    "worst_train",
    "held_payloads",
    "payloads",
    "rmste_over_w1",
    "rmste_over_w1_0kg",
    "rms_effort",
    "saturated_s",
    "outside_domain_s",
    "contact",
    "tuning_sim_s",
    "tuning_wall_s",
    "unsafe_evaluations",
    "bound_evaluations",
    "evaluations",
)


def _read_figures(run_dir: Path, recompute: bool = False) -> tuple[dict, dict]:
    if not recompute:
        results = check_run(run_dir)  # its trace's checksum checked, the trace not read
        if "leaderboard_figures" in results:
            return results, results["leaderboard_figures"]
    results, arrays = read_run(run_dir)
    return results, run_figures(results, arrays)


def _figures_stored(run_dir: Path) -> bool:
    return "leaderboard_figures" in json.loads((run_dir / "results.json").read_text())


def per_seed_rows(folder: Path, jobs: int = 1, recompute: bool = False) -> list[dict]:
    """One row per tuner seed x variant: its figures over the payloads, from the run folders: those each
    results.json holds, or recomputed from its trace (`recompute`, and for folders written before the
    figures were stored), then in `jobs` processes. The rows are the same, in the folders' order, either way."""
    groups: dict[tuple[str, int, str], list[tuple[dict, dict]]] = {}
    run_dirs = [f.parent for f in sorted((folder / "runs").glob("*/*/*/results.json"))]
    read_one = functools.partial(_read_figures, recompute=recompute)
    with contextlib.ExitStack() as stack:
        if jobs > 1 and len(run_dirs) > 1 and (recompute or not _figures_stored(run_dirs[0])):
            # fresh workers: this process may hold torch's threads (a policy loaded or trained), and a fork
            # of a threaded process can inherit a lock that no thread of the child will release
            read = stack.enter_context(_pool(jobs, fresh=True)).map(read_one, run_dirs, chunksize=16)
        else:
            read = map(read_one, run_dirs)
        for results, figures_of_run in read:
            key = (results["tuner"], results["tuner_seed"], results["variant"])
            groups.setdefault(key, []).append((results, figures_of_run))
    rows = []
    for (tuner, seed, variant), runs in groups.items():
        record = json.loads((folder / "tuners" / f"{tuner}_seed{seed}" / "tuning.json").read_text())
        held_out = [f for r, f in runs if r["held_out"]]
        train = [f for r, f in runs if not r["held_out"]]
        at_zero = [f for r, f in runs if r["payload_kg"] == 0.0]
        rows.append(
            {
                "tuner": tuner,
                "seed": seed,
                "variant": variant,
                "worst_held_out": max(f["worst_error_ratio"] for f in held_out) if held_out else float("nan"),
                "worst_train": max(f["worst_error_ratio"] for f in train) if train else float("nan"),
                "held_payloads": sum(f["held"] for _, f in runs),
                "payloads": len(runs),
                "rmste_over_w1": float(np.mean([f["rmste_over_w1"] for _, f in runs])),
                "rmste_over_w1_0kg": at_zero[0]["rmste_over_w1"] if at_zero else float("nan"),
                "rms_effort": float(np.mean([f["rms_effort"] for _, f in runs])),
                "saturated_s": float(np.mean([f["saturated_s"] for _, f in runs])),
                "outside_domain_s": float(np.mean([f["outside_domain_s"] for _, f in runs])),
                "contact": any(f["contact"] for _, f in runs),
                "tuning_sim_s": record["sim_s"],
                "tuning_wall_s": record["wall_s"],
                "unsafe_evaluations": record["unsafe_evaluations"],
                "evaluations": record["evaluations"],
                "bound_evaluations": nan_if_none(record.get("bound_evaluations")),
            }
        )
    rows += worst_case_rows(rows)
    return sorted(rows, key=lambda r: (r["variant"], r["tuner"], r["seed"]))


def worst_case_rows(rows: list[dict]) -> list[dict]:
    """Per tuner seed, the worst over the conditions it ran (variant WORST_CASE): the largest worst
    ratios, effort, saturation and time outside the domain, the held runs summed over the conditions."""
    out = []
    for tuner, seed in sorted({(r["tuner"], r["seed"]) for r in rows}):
        mine = [r for r in rows if r["tuner"] == tuner and r["seed"] == seed and r["variant"] != WORST_CASE]
        if len(mine) < 2:
            continue
        row = {**mine[0], "variant": WORST_CASE, "contact": any(r["contact"] for r in mine)}
        for key in ("held_payloads", "payloads"):
            row[key] = sum(r[key] for r in mine)
        for key in (
            "worst_held_out",
            "worst_train",
            "rmste_over_w1",
            "rmste_over_w1_0kg",
            "rms_effort",
            "saturated_s",
            "outside_domain_s",
        ):
            row[key] = max(r[key] for r in mine)
        out.append(row)
    return out


def leaderboard(rows: list[dict]) -> list[dict]:
    """Median over seeds per tuner x variant, the spread and bootstrap interval of the held-out worst
    ratio, and its rank among the condition's tuners (ppc_gym.verdict: 1 + the tuners significantly
    better; `tied_with` those no test separates it from), best first."""
    from ppc_gym.verdict import per_tuner_values, ranking

    ranks = {v: ranking(per_tuner_values(rows, v)) for v in {r["variant"] for r in rows}}
    board = []
    for tuner, variant in sorted({(r["tuner"], r["variant"]) for r in rows}):
        group = [r for r in rows if r["tuner"] == tuner and r["variant"] == variant]
        med = {
            k: float(np.median([r[k] for r in group]))
            for k in (
                "worst_held_out",
                "worst_train",
                "held_payloads",
                "rmste_over_w1",
                "rmste_over_w1_0kg",
                "rms_effort",
                "saturated_s",
                "outside_domain_s",
                "tuning_sim_s",
                "tuning_wall_s",
                "unsafe_evaluations",
                "bound_evaluations",
                "evaluations",
            )
        }
        spread = [r["worst_held_out"] for r in group]
        board.append(
            {
                "tuner": tuner,
                "variant": variant,
                "seeds": len(group),
                **med,
                "worst_held_out_min": min(spread),
                "worst_held_out_max": max(spread),
                "worst_held_out_ci_low": ranks[variant][tuner]["ci_low"],
                "worst_held_out_ci_high": ranks[variant][tuner]["ci_high"],
                "rank": ranks[variant][tuner]["rank"],
                "tied_with": " ".join(ranks[variant][tuner]["tied_with"]),
                "payloads": group[0]["payloads"],
                "contact": any(r["contact"] for r in group),
            }
        )
    order = {v: i for i, v in enumerate(VARIANTS)} | {WORST_CASE: len(VARIANTS)}
    return sorted(board, key=lambda r: (order.get(r["variant"], len(order)), r["variant"], r["worst_held_out"]))


def verdict_text(rows: list[dict], settings: Settings) -> str:
    """verdict.md: what per-seed data decides, per condition (ppc_gym.verdict.conclusions)."""
    from ppc_gym.verdict import ALPHA, conclusions

    conditions = [v for v in (*VARIANTS, WORST_CASE) if any(r["variant"] == v for r in rows)]
    return (
        f"# Verdict: {settings.task}\n\nHeld-out worst |e|/w1 per tuner over seeds {list(settings.seeds)}; a lead is "
        f"stated only where a two-sided test (Holm-corrected over the condition's tuners) gives p < {ALPHA}.\n\n"
        + "\n".join(f"- {line}" for line in conclusions(rows, conditions))
        + "\n"
    )


def nan_if_none(value) -> float:
    return float("nan") if value is None else float(value)


def _count(value: float, spec: str = "g") -> str:
    """A figure as the Markdown shows it: n/a where there is none (NaN: the limit row has no run)."""
    return "n/a" if not np.isfinite(value) else format(value, spec)


def leaderboard_from_folder(folder: str | Path) -> list[dict]:
    """The leaderboard recomputed from the run folders' traces alone."""
    return leaderboard(per_seed_rows(Path(folder), recompute=True))


def write_csv(rows: list[dict], path: Path, fields) -> Path:
    import csv
    import io

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(fields), extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    return write_text(path, buffer.getvalue())


def markdown(board: list[dict], settings: Settings) -> str:
    """The leaderboard as a Markdown table (medians over seeds; spread of the held-out worst in brackets)."""
    lines = [
        f"Task {settings.task}; trained on {list(settings.train_payloads)} kg, held out "
        f"{list(settings.held_out_payloads)} kg; budget {settings.budget_sim_s:g} simulated s; "
        f"medians over seeds {list(settings.seeds)} (stochastic tuners) with the median's bootstrap 95 % "
        "interval and the seeds' spread; rank: 1 + the tuners significantly better (Holm-corrected tests, "
        "ppc_gym.verdict), the tuners it is tied with in brackets.",
        "",
        "| variant | tuner | rank (tied with) | worst \\|e\\|/w1 held-out [95 % CI] (min-max) | worst train | "
        "payloads held | RMSTE/w1 (0 kg) | RMS τ/τmax | saturated s | outside domain s | contact | tuning sim s | "
        "wall s | evals unsafe / broke a bound / all |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in board:
        spread = (
            f" [{r['worst_held_out_ci_low']:.3f}-{r['worst_held_out_ci_high']:.3f}]"
            f" ({r['worst_held_out_min']:.3f}-{r['worst_held_out_max']:.3f})"
            if r["seeds"] > 1
            else ""
        )
        rank = f"{r['rank']:g}" + (f" ({r['tied_with']})" if r["tied_with"] else "")
        if r["tuner"] == "limit":  # the physical limit's bracket: lower bound <= limit <= replayed upper bound
            spread, rank = f" [lower bound {r['worst_held_out_min']:.3f}]", "bound"
        if r["tuner"] in BOUND_ROWS[:2]:  # the best constant set or schedule per payload, known: no tuner's rank
            spread, rank = "", "payload known"
        lines.append(
            f"| {r['variant']} | {r['tuner']} | {rank} | {r['worst_held_out']:.3f}{spread} | {r['worst_train']:.3f} | "
            f"{r['held_payloads']:g}/{r['payloads']} | {_count(r['rmste_over_w1'], '.4f')} "
            f"({_count(r['rmste_over_w1_0kg'], '.4f')}) | {_count(r['rms_effort'], '.3f')} | "
            f"{_count(r['saturated_s'], '.3f')} | {_count(r['outside_domain_s'], '.3f')} | "
            f"{'yes' if r['contact'] else 'no'} | {_count(r['tuning_sim_s'], '.0f')} | "
            f"{_count(r['tuning_wall_s'], '.1f')} | {_count(r['unsafe_evaluations'])} / "
            f"{_count(r['bound_evaluations'])} / {_count(r['evaluations'])} |"
        )
    return "\n".join(lines) + "\n"


def aims(board: list[dict], variants=("ideal", "delay")) -> str:
    """The comparison's aims, measured: on each variant, does some tuner hold every bound at every
    payload with worst |e|/w1 <= 0.6 after t_u, and with mean RMSTE/w1 at 0 kg at most half the
    paper's gains'? Prints the best tuner and its distance from the aim either way, and the physical
    limit where the board has it (a bound on every controller, not a tuner that could meet the aim)."""
    lines = []
    for variant in variants:
        rows = [r for r in board if r["variant"] == variant and r["tuner"] not in BOUND_ROWS]
        limit = next((r for r in board if r["variant"] == variant and r["tuner"] == "limit"), None)
        paper = next((r for r in rows if r["tuner"] == "paper"), None)
        if not rows:
            continue
        for r in rows:  # distance to the aim: how far the worse of the two figures is past its target
            accuracy = r["rmste_over_w1_0kg"] / (0.5 * paper["rmste_over_w1_0kg"]) if paper else 0.0
            r["_gap"] = max(max(r["worst_held_out"], r["worst_train"]) / 0.6, accuracy)
        best = min(rows, key=lambda r: r["_gap"])
        met = best["_gap"] <= 1.0 and best["held_payloads"] == best["payloads"]
        paper_text = (
            (f"; RMSTE/w1 at 0 kg {best['rmste_over_w1_0kg']:.4f} vs paper's {paper['rmste_over_w1_0kg']:.4f}")
            if paper
            else ""
        )
        lines.append(
            f"aim on the {variant} plant (every bound held, worst |e|/w1 <= 0.6, RMSTE/w1 at 0 kg <= half "
            f"the paper's): {'MET' if met else 'not met'} by {best['tuner']}: worst held-out "
            f"{best['worst_held_out']:.3f}, train {best['worst_train']:.3f}, held "
            f"{best['held_payloads']:g}/{best['payloads']}{paper_text}"
            + (
                f"; no torque sequence does better than {limit['worst_held_out']:.3f} held-out over the start-up "
                "(the physical limit)"
                if limit
                else ""
            )
        )
        for r in rows:
            r.pop("_gap")
    return "\n".join(lines)


# ----- figures -------------------------------------------------------------------------------------
def figures(
    folder: Path, settings: Settings, rows: list[dict] | None = None, board: list[dict] | None = None
) -> list[Path]:
    """The comparison's PNGs; `rows` (the folder's per-seed rows) and `board` (their leaderboard) where the
    caller has them: reading thousands of traces again takes a minute, the bootstrap seconds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ppc_gym.atomic import save_figure

    runs = [json.loads(p.read_text()) for p in sorted((folder / "runs").glob("*/*/*/results.json"))]
    tuners = sorted({r["tuner"] for r in runs})
    colors = {t: plt.cm.tab10(i % 10) for i, t in enumerate(tuners)}
    paths = []

    fig, axes = _grid(plt, len(settings.variants), sharey=True)
    for ax, variant in zip(axes.flat, settings.variants):
        for tuner in tuners:
            mine = [r for r in runs if r["tuner"] == tuner and r["variant"] == variant]
            payloads = sorted({r["payload_kg"] for r in mine})
            per_seed = {p: [max(r["max_error_ratio"]) for r in mine if r["payload_kg"] == p] for p in payloads}
            med = [np.median(per_seed[p]) for p in payloads]
            ax.plot(payloads, med, "o-", color=colors[tuner], label=tuner, ms=4)
            if max(len(v) for v in per_seed.values()) > 1:
                ax.fill_between(
                    payloads,
                    [min(per_seed[p]) for p in payloads],
                    [max(per_seed[p]) for p in payloads],
                    color=colors[tuner],
                    alpha=0.15,
                )
        for p in settings.train_payloads:
            ax.axvline(p, color="0.8", lw=4, zorder=0)
        ax.axhline(1.0, color="k", ls="--", lw=1, label="bound (|e| = w1)")
        _draw_hindsight(ax, folder, variant)
        _draw_limit(ax, folder, variant)
        # one scale for the shared axis: a limit reaches 0 (light payloads), which a linear axis shows
        ax.set_yscale("linear" if (folder / "limit.json").exists() else "log")
        ax.set_title(f"{variant} plant")
        ax.set_xlabel("payload (kg); grey: training payloads")
    for ax in axes[:, 0]:
        ax.set_ylabel("worst |e|/w1 after t_u")
    labelled = {}  # every line any condition drew (the limit and hindsight only where computed), once
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            labelled.setdefault(label, handle)
    axes[0][-1].legend(  # beside the curves, not on them
        labelled.values(), labelled.keys(), fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0)
    )
    fig.suptitle(f"{settings.task}: worst error against payload (median over seeds, band: spread)")
    fig.tight_layout()
    paths.append(save_figure(fig, folder / "worst_error_vs_payload.png", dpi=110))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for record_file in sorted((folder / "tuners").glob("*/tuning.json")):
        record = json.loads(record_file.read_text())
        progress = [(s, b) for s, b in record["progress"] if np.isfinite(b)]
        if progress:
            s, b = zip(*progress)
            ax.step(
                s,
                b,
                where="post",
                color=colors.get(record["tuner"], "k"),
                alpha=0.8,
                label=record["tuner"] if record["seed"] == settings.seeds[0] else None,
            )
    ax.set_xlabel("simulated seconds spent tuning")
    ax.set_ylabel("best score so far (tuner's own, lower is better)")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title(f"{settings.task}: tuning progress (one line per seed)")
    fig.tight_layout()
    paths.append(save_figure(fig, folder / "tuning_progress.png", dpi=110))
    plt.close(fig)

    rows = per_seed_rows(folder) if rows is None else rows
    paths.append(per_seed_figure(plt, folder, rows, colors))

    board = leaderboard(rows) if board is None else board
    fig, ax = plt.subplots(figsize=(8.5, 4))
    for r in board:
        marker = {"ideal": "o", "delay": "s", "noise": "^"}.get(r["variant"], "x")
        ax.scatter(
            r["rms_effort"],
            r["rmste_over_w1"],
            color=colors.get(r["tuner"], "k"),
            marker=marker,
            label=f"{r['tuner']} ({r['variant']})",
        )
    ax.set_xlabel("RMS τ/τ_max (effort)")
    ax.set_ylabel("mean RMSTE/w1 (accuracy, lower is better)")
    ax.set_title(f"{settings.task}: accuracy against effort (all payloads)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), title="tuner (plant)", title_fontsize=7)
    fig.tight_layout()
    paths.append(save_figure(fig, folder / "accuracy_vs_effort.png", dpi=110))
    plt.close(fig)
    return paths


def _grid(plt, count: int, sharey: bool = False, columns: int = 4):
    """Subplots for `count` conditions, `columns` a row; the unused ones hidden."""
    rows = -(-count // columns)
    cols = min(count, columns)
    fig, axes = plt.subplots(rows, cols, figsize=(4.4 * cols, 3.6 * rows), sharey=sharey, squeeze=False)
    for ax in axes.flat[count:]:
        ax.set_visible(False)
    return fig, axes


def per_seed_figure(plt, folder: Path, rows: list[dict], colors: dict) -> Path:
    """Every seed's held-out worst |e|/w1 per tuner and condition, with the median and its bootstrap
    95 % interval: the spread the verdict's tests weigh (ranks in the tick labels)."""
    from ppc_gym.atomic import save_figure
    from ppc_gym.verdict import per_tuner_values, ranking

    conditions = [v for v in (*VARIANTS, WORST_CASE) if any(r["variant"] == v for r in rows)]
    fig, axes = _grid(plt, len(conditions))
    for ax, variant in zip(axes.flat, conditions):
        values = per_tuner_values(rows, variant)
        ranks = ranking(values)
        order = sorted(values, key=lambda t: ranks[t]["median"])
        for i, tuner in enumerate(order):
            v = np.asarray(values[tuner])
            jitter = np.linspace(-0.18, 0.18, v.size) if v.size > 1 else np.zeros(1)
            ax.scatter(i + jitter, v, s=12, color=colors.get(tuner, "k"), alpha=0.7, zorder=3)
            r = ranks[tuner]
            ax.errorbar(
                i,
                r["median"],
                yerr=[[r["median"] - r["ci_low"]], [r["ci_high"] - r["median"]]],
                fmt="_",
                ms=18,
                color="k",
                capsize=4,
                zorder=4,
            )
        ax.set_xticks(range(len(order)), [f"{t}\n#{ranks[t]['rank']}" for t in order], fontsize=7, rotation=45)
        ax.axhline(1.0, color="k", ls="--", lw=1)
        ax.set_title(f"{variant}", fontsize=10)
    for ax in axes[:, 0]:
        ax.set_ylabel("held-out worst |e|/w1 per seed")
    fig.suptitle("per-seed held-out worst |e|/w1 (dots), median and its bootstrap 95 % CI (bar); #rank", fontsize=10)
    fig.tight_layout()
    path = save_figure(fig, folder / "per_seed_worst.png", dpi=100)
    plt.close(fig)
    return path


def _draw_hindsight(ax, folder: Path, variant: str) -> None:
    """The best constant gain set and start-up schedule per payload, known (OUT/hindsight.json and
    OUT/hindsight_schedule.json, when run with hindsight on)."""
    for name, style, label in (
        ("hindsight", "k:", "best constant gains, payload known"),
        ("hindsight_schedule", "k-.", "best start-up schedule, payload known"),
    ):
        path = folder / f"{name}.json"
        rows = json.loads(path.read_text()) if path.exists() else []
        rows = sorted((r for r in rows if r["variant"] == variant), key=lambda r: r["payload_kg"])
        if rows:
            p, worst = [r["payload_kg"] for r in rows], [r["worst"] for r in rows]
            ax.plot(p, worst, style, lw=2, marker="d", ms=4, label=label)


def _draw_limit(ax, folder: Path, variant: str) -> bool:
    """The physical limit (OUT/limit.json, when compare-tuners ran with limit on): the replayed
    optimum as a black line, its lower bound dashed, the band between them shaded; whether it drew."""
    path = folder / "limit.json"
    if not path.exists():
        return False
    rows = sorted((r for r in json.loads(path.read_text()) if r["variant"] == variant), key=lambda r: r["payload_kg"])
    if not rows:
        return False
    p, upper, lower = ([r[k] for r in rows] for k in ("payload_kg", "upper", "lower"))
    ax.fill_between(p, lower, upper, color="k", alpha=0.12)
    window = f"t in [{rows[0]['window_s'][0]:g}, {rows[0]['window_s'][1]:g}] s"
    ax.plot(p, upper, "k-", lw=2, label=f"physical limit, {window}")
    proven = "its proven lower bound" + ("" if any(v > 0 for v in lower) else " (none above 0)")
    ax.plot(p, lower, "k--", lw=1, label=proven)
    return True


# ----- the whole comparison -------------------------------------------------------------------------
def compare_tuners(settings: Settings, out: str | Path, make_figures: bool = True) -> list[dict]:
    """Tune every tuner, evaluate every result on every condition and payload, and write the reports.

    Parameters
    ----------
    settings : Settings
        What to compare, on what, with how many seeds.
    out : str or Path
        The folder: tuners/ (each tuning's record), runs/ (a run folder per evaluation), settings.json,
        per_seed.csv, leaderboard.csv and .md, verdict.md and the figures.
    make_figures : bool
        Draw the PNG figures too.

    Returns
    -------
    list of dict
        The leaderboard's rows (one per variant and tuner, the worst-case condition and the bound rows
        included), as leaderboard.csv holds them.
    """
    out = Path(out)
    task = load_task(settings.task)
    for name in settings.tuners:  # fail before any work on a wrong name
        make_tuner(name)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "settings.json", json.dumps(asdict(settings), indent=2))
    from ppc_gym.experiment import make_plant

    task.w1(make_plant(task).dt)  # plan once here (a planned task learns its duration), not in every worker
    evaluated = {}

    def evaluate_here(results: dict[str, Tuned]) -> None:  # the tuners not searched in the pool, meanwhile
        evaluate_all(settings, task, results, out, processes=1)
        evaluated.update(results)

    tuned = tune_all(settings, task, out, meanwhile=evaluate_here)
    evaluate_all(settings, task, {k: t for k, t in tuned.items() if k not in evaluated}, out)
    if settings.hindsight:
        write_hindsight(settings, out)
    if settings.limit:
        write_limit(settings, out)
    return write_reports(out, settings, make_figures)


def write_reports(out: Path, settings: Settings, make_figures: bool = True) -> list[dict]:
    """per_seed.csv, leaderboard.csv and .md, verdict.md and the figures, from the run folders alone
    (and OUT/hindsight.json, OUT/limit.json where present); returns the leaderboard rows."""
    rows = per_seed_rows(out, settings.jobs)
    tuners = leaderboard(rows)
    board = tuners + bound_board(out, settings)
    write_csv(
        rows,
        out / "per_seed.csv",
        ["seed" if f == "seeds" else f for f in LEADERBOARD_FIELDS if f not in BOARD_ONLY_FIELDS],
    )
    write_csv(board, out / "leaderboard.csv", LEADERBOARD_FIELDS)
    write_text(out / "leaderboard.md", markdown(board, settings))
    write_text(out / "verdict.md", verdict_text(rows, settings))
    if make_figures:
        figures(out, settings, rows, tuners)
    return board


# The plants the limit and hindsight rows are computed for (minutes per payload each, then cached): those
# the README's verdict reads. The noise variant's limit is the noise-free one; its hindsight would be a
# search of its own, so it has none.
LIMIT_VARIANTS = ("ideal", "delay", "noise")
HINDSIGHT_VARIANTS = ("ideal", "delay")


def write_limit(settings: Settings, out: Path) -> None:
    """OUT/limit.json: the physical limit per variant x payload (ppc_gym.oracle), which `write_reports`
    makes one leaderboard row per variant of, tuner "limit": the start-up optimum replayed, an
    achievable worst |e|/w1 over the oracle's window, with the lower bound of that worst as
    worst_held_out_min (the Markdown shows the bracket; figures a limit has no value for are NaN)."""
    from ppc_gym.oracle import limit_rows

    payloads = sorted({*settings.train_payloads, *settings.held_out_payloads})
    variants = [v for v in LIMIT_VARIANTS if v in settings.variants]
    if load_task(settings.task).pick is not None:  # a pick task: the limit of its load steps (docs/pick.md)
        from ppc_gym.oracle_pick import limit_rows as load_step_rows

        rows = load_step_rows(settings.task, payloads, {v: VARIANTS[v] for v in variants})
    else:
        rows = limit_rows(settings.task, payloads, variants)
    write_text(out / "limit.json", json.dumps(rows, indent=2))


def write_hindsight(settings: Settings, out: Path) -> None:
    """OUT/hindsight.json and OUT/hindsight_schedule.json: the best constant gain set and the best start-up
    schedule for each payload, known (ppc_gym.hindsight), which `write_reports` makes one row per variant
    of each, tuners "hindsight" and "hindsight-schedule": the worst over payloads of those per-payload bests
    (no single gain set achieves the row: each payload has its own)."""
    from ppc_gym.hindsight import hindsight_rows

    payloads = sorted({*settings.train_payloads, *settings.held_out_payloads})
    conditions = {v: VARIANTS[v] for v in HINDSIGHT_VARIANTS if v in settings.variants}
    for kind, name in (("constant", "hindsight"), ("schedule", "hindsight_schedule")):
        rows = hindsight_rows(settings.task, payloads, conditions, kind)
        write_text(out / f"{name}.json", json.dumps(rows, indent=2, default=float))


def bound_board(out: Path, settings: Settings) -> list[dict]:
    """The hindsight and limit rows of OUT/hindsight.json, OUT/hindsight_schedule.json and OUT/limit.json,
    where present."""
    board = []
    for name, value, lower in zip(BOUND_ROWS, ("worst", "worst", "upper"), ("worst", "worst", "lower")):
        path = out / f"{name.replace('-', '_')}.json"
        if path.exists():
            board += _per_payload_board(name, json.loads(path.read_text()), settings, value, lower)
    return board


def _per_payload_board(name: str, rows: list[dict], settings: Settings, value: str, lower: str) -> list[dict]:
    """A leaderboard row per variant from one figure per payload (`value`, with `lower` <= it): the worst
    over the held-out payloads, and over the training ones; other figures NaN."""
    board = []
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == variant]
        held = [r[value] for r in mine if r["payload_kg"] in settings.held_out_payloads]
        held_lower = [r[lower] for r in mine if r["payload_kg"] in settings.held_out_payloads]
        train = [r[value] for r in mine if r["payload_kg"] in settings.train_payloads]
        row = {f: float("nan") for f in LEADERBOARD_FIELDS}
        # the bracket of the worst held-out figure: max lower <= max true value <= max upper
        row.update(
            {
                "tuner": name,
                "variant": variant,
                "seeds": 1,
                "worst_held_out": max(held),
                "worst_held_out_min": max(held_lower),
                "worst_held_out_max": max(held),
                "worst_train": max(train),
                "held_payloads": float(sum(r[value] < 1.0 for r in mine)),
                "payloads": len(mine),
                "contact": False,
                "tied_with": "",
            }
        )
        board.append(row)
    return board
