"""A study: its sampler (TPE with safety as constraints, or CMA-ES), opened or resumed, searched by one process
or by workers on several machines until its budget is spent, and its best gains."""

from __future__ import annotations

import copy
import logging
import signal
import subprocess
import sys
import threading
import time
import warnings
import zlib
from contextlib import contextmanager
from dataclasses import replace

import numpy as np

from ppc_gym import interrupts
from ppc_gym.control.gain_sets import GainSet
from ppc_gym.plant.conditions import RandomisedPlant, options_record
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.tasks import Task, load_task
from ppc_gym.tuning.optuna.objective import PAPER_ATTR, Budget, Objective, OverBudget, _trials, best_trial, safety_tier
from ppc_gym.tuning.optuna.space import _check_payloads, gains_from_params, paper_params
from ppc_gym.tuning.optuna.storage import DEFAULT_HEARTBEAT_S, RECONNECT_RETRIES, open_storage

SAMPLERS = ("tpe", "cmaes")


SETTINGS_ATTR = "ppc_gym_search"  # study user attribute: what a joining worker needs to run trials


def worker_seed(seed: int, worker: str, trials_before: int) -> int:
    """A sampler seed of its own for each worker and each (re)start, reproducible from the three."""
    return int(
        np.random.SeedSequence([int(seed), zlib.crc32(str(worker).encode()), int(trials_before)]).generate_state(1)[0]
    )


def make_sampler(kind: str, seed: int, x0: dict | None = None):
    """The sampler of a study; CMA-ES starts its search distribution at `x0` (the base gain set's
    parameters; None: the middle of the space)."""
    import optuna

    if kind == "tpe":
        with warnings.catch_warnings():  # multivariate and constant_liar are flagged experimental
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            # constant_liar: a running trial of another worker repels the next suggestion
            return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True)
    if kind == "cmaes":
        # no constraints_func in Optuna's CMA-ES: safety enters as a penalty in the score
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            # x0 is deprecated since Optuna 4.9 and goes in 6.0 (pyproject caps optuna below 6): said once here,
            # not once per seed of every comparison
            warnings.filterwarnings("ignore", message=".*`x0`.*", category=FutureWarning)
            return _cmaes_with_pruned_copies_kept()(x0=x0, seed=seed, consider_pruned_trials=True)
    raise ValueError(f"sampler must be one of {list(SAMPLERS)}, got {kind!r}")


def _cmaes_with_pruned_copies_kept():
    """Optuna's CmaEsSampler, but each pruned trial is copied once, not on every call.

    With `consider_pruned_trials` Optuna's `_get_trials` deep-copies every pruned trial (to give it its last
    intermediate value) each time it is called, several times per trial: the copies grow with the square of
    the trials and cost more than the simulations (29 of a 51 s Case 1 search). A finished trial never
    changes, so its copy is kept by number; the sampler sees equal trials and samples what Optuna's would
    (tests/test_tuning.py compares the two searches)."""
    import optuna
    from optuna.trial import TrialState

    class CmaEsSampler(optuna.samplers.CmaEsSampler):
        def _get_trials(self, study):
            copies = self.__dict__.setdefault("_pruned_copies", {})
            trials = []
            for t in study._get_trials(deepcopy=False, use_cache=True):
                if t.state == TrialState.COMPLETE:
                    trials.append(t)
                elif t.state == TrialState.PRUNED and t.intermediate_values and self._consider_pruned_trials:
                    key = (study._study_id, t.number)
                    if key not in copies:
                        _, value = max(t.intermediate_values.items())
                        copies[key] = None if value is None else copy.deepcopy(t)
                        if value is not None:
                            copies[key].value = value
                    if copies[key] is not None:
                        trials.append(copies[key])
            return trials

    return CmaEsSampler


def _settings(
    task: Task,
    space: dict,
    payloads,
    plant_options,
    sampler: str,
    seed: int,
    budget: Budget,
    prune: bool,
    constrained: bool,
) -> dict:
    return {
        "task": task.name,
        "prune": bool(prune),
        "constrained": bool(constrained),
        "space": space,
        "payloads": [float(p) for p in payloads],
        "plant_options": options_record(plant_options),
        "sampler": sampler,
        "seed": int(seed),
        "n_trials": budget.n_trials,
        "budget_sim_s": budget.sim_s,
    }


def _enqueue_paper_once(study, base: GainSet, space: dict, n: int) -> None:
    """The paper's gains as a trial, once per study: skipped while a paper trial is waiting, running or
    finished; enqueued again only if the earlier one failed (an interrupt during it)."""
    marked = [t for t in study.get_trials(deepcopy=False) if t.user_attrs.get(PAPER_ATTR)]
    if any(t.state.name != "FAIL" for t in marked):
        return
    study.enqueue_trial(paper_params(base, space, n), user_attrs={PAPER_ATTR: True}, skip_if_exists=not marked)


def open_study(
    task: Task,
    space: dict,
    *,
    budget_sim_s: float | None = None,
    n_trials: int | None = None,
    payloads=None,
    plant_options: PlantOptions | RandomisedPlant | None = None,
    sampler: str = "tpe",
    seed: int = 0,
    storage: str | None = None,
    study_name: str | None = None,
    worker: str = "0",
    heartbeat_s: int | None = DEFAULT_HEARTBEAT_S,
    prune: bool = True,
    constrained: bool = True,
) -> tuple:
    """Create or load the study, record its settings (so workers can join it), enqueue the paper's
    trial once; returns (study, objective, budget). `search` and `tune --workers` start here."""
    import optuna

    budget = Budget(n_trials, budget_sim_s)
    payloads = list(space["payloads"] if payloads is None else payloads)
    if not payloads:
        raise ValueError("payloads must name at least one payload mass (kg), got []")
    _check_payloads(task, [float(p) for p in payloads], "search space")
    study_name = study_name or f"{task.name}_search"
    sampler_now = make_sampler(sampler, seed)  # checks the name before any storage is touched
    study = optuna.create_study(
        study_name=study_name,
        storage=open_storage(storage, heartbeat_s),
        load_if_exists=True,
        direction="minimize",
        sampler=sampler_now,
    )
    study.set_user_attr(
        SETTINGS_ATTR, _settings(task, space, payloads, plant_options, sampler, seed, budget, prune, constrained)
    )
    objective = Objective(
        task,
        space,
        payloads,
        plant_options,
        budget,
        worker,
        constrained=constrained and sampler == "tpe",
        prune=prune,
        seed=seed,
    )
    x0 = paper_params(objective.base, space, task.n)  # where CMA-ES starts: the base set (TPE ignores it)
    study.sampler = make_sampler(sampler, worker_seed(seed, worker, len(study.trials)), x0)
    _enqueue_paper_once(study, objective.base, space, task.n)
    return study, objective, budget


def search(
    task: Task,
    space: dict,
    *,
    budget_sim_s: float | None = None,
    n_trials: int | None = None,
    payloads=None,
    plant_options: PlantOptions | RandomisedPlant | None = None,
    sampler: str = "tpe",
    seed: int = 0,
    storage: str | None = None,
    study_name: str | None = None,
    worker: str = "0",
    heartbeat_s: int | None = DEFAULT_HEARTBEAT_S,
    prune: bool = True,
    constrained: bool = True,
) -> tuple:
    """Run (or join, or resume) a study until its budget is spent; returns (study, best GainSet).

    The budget is the study's, whichever worker spends it: `n_trials` finished (completed or pruned)
    trials and/or `budget_sim_s` simulated seconds. `storage` None is in memory, else a URL for
    `open_storage`; `payloads` None takes the space's. The gains returned are the best feasible
    completed trial's (see `best_trial` for the fallback when none is feasible, said in the gain set's
    description). `worker` names this process in the study (its sampler seed, the trials' `worker`
    attribute); `prune` False runs every payload of every trial; `constrained` False makes TPE's safety
    a penalty only, as CMA-ES's always is (plain TPE, a baseline for the constrained one).

    Parameters
    ----------
    task : Task
        The task tuned (`tasks.load_task`).
    space : dict
        The search space (`load_search_space`): the gains' ranges, payloads, score's penalty and target.
    budget_sim_s : float, optional
        Stop once the trials have simulated this many seconds.
    n_trials : int, optional
        Stop after this many finished trials (give it, `budget_sim_s`, or both).
    payloads : sequence of float, optional
        The payloads every trial runs, kg (default: the space's).
    plant_options : PlantOptions or RandomisedPlant, optional
        The plant tuned on (default: the ideal one).
    sampler : str
        tpe (safety as constraints) or cmaes (safety as a penalty), started at the base gain set.
    seed : int
        The sampler's seed (each worker and resume derives its own).
    storage : str, optional
        None (in memory), sqlite:///FILE, postgresql://..., or journal:PATH.
    study_name : str, optional
        The study's name; an existing study of that name is resumed.
    worker : str
        This process's name in the study.
    heartbeat_s : int, optional
        Seconds between a trial's heartbeats (a stale trial is failed and retried).
    prune : bool
        Stop a trial once it cannot become the best.
    constrained : bool
        Give TPE safety as constraints.

    Returns
    -------
    study : optuna.Study
        The study.
    best : GainSet
        The best feasible completed trial's gains.
    """
    study, objective, budget = open_study(
        task,
        space,
        budget_sim_s=budget_sim_s,
        n_trials=n_trials,
        payloads=payloads,
        plant_options=plant_options,
        sampler=sampler,
        seed=seed,
        storage=storage,
        study_name=study_name,
        worker=worker,
        heartbeat_s=heartbeat_s,
        prune=prune,
        constrained=constrained,
    )
    beating = heartbeat_s if storage is not None and not storage.startswith("journal:") else None
    _work(study, objective, budget, beating)
    return study, best_gains(study, objective.base, task.n, objective.t_u)


def best_gains(study, base: GainSet, n: int, t_u: float) -> GainSet:
    trial, feasible = best_trial(study)
    if trial is None:
        raise ValueError(f"study {study.study_name!r} has no completed trial: every trial failed or was cut")
    gains = gains_from_params(base, trial.params, n, t_u, f"optuna_{study.study_name}")
    if not feasible:
        held = {
            1: "stayed below the target max |e|/w1 but left the law's domain",
            2: "held every bound but not the target max |e|/w1",
            3: "broke a bound",
        }[safety_tier(trial.user_attrs)]
        gains = replace(gains, description=f"{gains.description}; no trial was feasible: this one {held}")
    return gains


@contextmanager
def _ctrl_c_inside_trials():
    """Ctrl-C (and SIGTERM, where it raises as Ctrl-C does: under `ppc-gym`) is held back until the
    objective runs, where Optuna ends the trial FAIL. Raised inside `study.ask()` (the sampler runs there,
    after the trial was created and before its first heartbeat), it would leave a RUNNING trial that no
    stale-trial check ever fails. Yields (wrap, check): `wrap` makes an objective that raises a held
    signal, `check` raises it between trials (and one a library swallowed, see ppc_gym.interrupts)."""
    state = {"inside": False, "held": False}

    def handler(signum, frame):
        interrupts.record(signum)
        if state["inside"]:
            raise KeyboardInterrupt(signal.Signals(signum).name)
        state["held"] = True

    def check():
        if state["held"]:
            raise KeyboardInterrupt
        interrupts.check()

    def wrap(objective):
        def guarded(trial):
            state["inside"] = True
            try:
                check()
                return objective(trial)
            finally:
                state["inside"] = False

        return guarded

    in_main_thread = threading.current_thread() is threading.main_thread()  # handlers can only be set there
    raising = [sig for sig in interrupts.SIGNALS if in_main_thread and interrupts.is_raising(signal.getsignal(sig))]
    if not raising:
        yield (lambda objective: objective), (lambda: None)  # Ctrl-C ignored or handled by the caller
        return
    previous = {sig: signal.signal(sig, handler) for sig in raising}
    try:
        yield wrap, check
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
    check()


def _work(study, objective: Objective, budget: Budget, heartbeat_s: int | None) -> None:
    with _ctrl_c_inside_trials() as (wrap, check):
        for attempt in range(RECONNECT_RETRIES + 1):
            try:
                return _work_until_done(study, wrap(objective), budget, heartbeat_s, check)
            except Exception as exc:
                if attempt == RECONNECT_RETRIES or not _connection_lost(exc):
                    raise
                wait_s = min(10.0, 0.5 * 2**attempt)
                logging.getLogger(__name__).warning(
                    "study %r: the database connection was lost (%s); retrying in %.1f s (%d of %d)",
                    study.study_name,
                    str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__,
                    wait_s,
                    attempt + 1,
                    RECONNECT_RETRIES,
                )
                time.sleep(wait_s)  # a trial cut by the loss stays RUNNING until its heartbeat goes stale: retried


def _connection_lost(exc: BaseException) -> bool:
    """A storage error from a lost or refused database connection (a server restart), not a bad query."""
    import optuna

    try:
        from sqlalchemy.exc import DBAPIError, OperationalError
    except ImportError:  # pragma: no cover - optuna's RDB storage needs SQLAlchemy
        return False
    seen = exc
    while seen is not None:
        if isinstance(seen, OperationalError) or (isinstance(seen, DBAPIError) and seen.connection_invalidated):
            return True
        seen = seen.__cause__ or seen.__context__
    return isinstance(exc, optuna.exceptions.StorageInternalError) and any(
        word in str(exc).lower() for word in ("connection", "server closed", "terminating")
    )


def _work_until_done(study, objective, budget: Budget, heartbeat_s: int | None, check) -> None:
    """Trials until the budget is spent and no trial is waiting; with heartbeats, also until every
    running trial (of any worker) has finished or been failed as stale, and its retry run."""
    while True:
        check()
        if _trials(study, "WAITING") or not budget.reached(study):
            study.optimize(objective, callbacks=budget.callbacks(), catch=(OverBudget,))
            continue
        if not heartbeat_s:
            return
        import optuna

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)  # a dead worker's trial: FAIL, retried as WAITING
        if _trials(study, "WAITING") or not budget.reached(study):
            continue
        if not _trials(study, "RUNNING"):
            return
        time.sleep(min(heartbeat_s, 2))


def study_settings(study) -> dict:
    settings = study.user_attrs.get(SETTINGS_ATTR)
    if settings is None:
        raise ValueError(f"study {study.study_name!r} was not started by ppc-gym tune (no {SETTINGS_ATTR!r})")
    return settings


def join(storage: str, study_name: str, worker: str, heartbeat_s: int | None = DEFAULT_HEARTBEAT_S) -> tuple:
    """A worker on another machine: the task, space, payloads and budget come from the study itself."""
    import optuna

    if storage.startswith("sqlite"):
        raise ValueError(
            "SQLite is single-process; a worker joins a study on a server "
            f"(postgresql://...) or a journal file (journal:PATH), got {storage!r}"
        )
    store = open_storage(storage, None)
    names = sorted(summary.study_name for summary in optuna.get_all_study_summaries(store, include_best_trial=False))
    if study_name not in names:
        raise ValueError(
            f"no study {study_name!r} on that storage (start it with `ppc-gym tune ... --storage "
            f"URL --study {study_name}`); studies there: {names}"
        )
    s = study_settings(optuna.load_study(study_name=study_name, storage=store))
    options = RandomisedPlant.from_record(s["plant_options"])
    return search(
        load_task(s["task"]),
        s["space"],
        budget_sim_s=s["budget_sim_s"],
        n_trials=s["n_trials"],
        payloads=s["payloads"],
        plant_options=options,
        sampler=s["sampler"],
        seed=s["seed"],
        storage=storage,
        study_name=study_name,
        worker=worker,
        heartbeat_s=heartbeat_s,
        prune=s.get("prune", True),
        constrained=s.get("constrained", True),
    )


def run_workers(n: int, study, objective: Objective, storage: str, heartbeat_s: int | None = DEFAULT_HEARTBEAT_S):
    """`n` local worker processes (`ppc-gym tune-worker`) on a study made by `open_study`; whatever
    they leave (a worker that died) this process finishes. Returns (study, best GainSet)."""
    command = [
        sys.executable,
        "-m",
        "ppc_gym.cli",
        "tune-worker",
        "--storage",
        storage,
        "--study",
        study.study_name,
        "--heartbeat",
        str(heartbeat_s or DEFAULT_HEARTBEAT_S),
    ]
    # Each worker in a session of its own: Linux's autogroup scheduling gives all processes of one session
    # one share of the CPU together, so workers in the caller's session would only split its share.
    workers = [subprocess.Popen([*command, "--worker-id", f"w{i}"], start_new_session=True) for i in range(n)]
    try:
        failed = [i for i, w in enumerate(workers) if w.wait() != 0]
    except BaseException:  # Ctrl-C reaches only this session: pass it on, so the workers' trials end FAIL
        for w in workers:
            w.send_signal(signal.SIGINT)
        for w in workers:  # each ends its trial FAIL (Ctrl-C is held until its objective runs: _work)
            w.wait(timeout=60)
        raise
    if failed:
        print(f"workers {failed} ended with an error; finishing the study here", file=sys.stderr)
    _work(study, objective, objective.budget, heartbeat_s)
    return study, best_gains(study, objective.base, objective.task.n, objective.t_u)


def finished_last(study, worker: str) -> bool:
    """This worker finished the study's last trial (the one that writes the summary)."""
    finished = [t for t in _trials(study, "COMPLETE", "PRUNED") if t.datetime_complete is not None]
    return bool(finished) and max(finished, key=lambda t: t.datetime_complete).user_attrs.get("worker") == worker
