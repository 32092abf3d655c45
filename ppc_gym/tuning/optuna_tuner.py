"""Black-box tuning of the proposed law's gains with Optuna: in memory, in an embedded SQLite file, or
by many workers on one PostgreSQL study.

Score of a gain set (lower is better), the worst over the payloads:
    mean_j RMSTE_j / w1_j  +  penalty * (max(0, max_j max|e_j|/w1_j - 1) + halted)
Safety is also a constraint, which TPE uses (`Trial.set_constraint`, which replaced the sampler's
`constraints_func` in Optuna 5): a trial is feasible when max |e|/w1 after t_u stayed below the space's
`target_error_ratio` (default 1, the bound itself; less keeps a margin for payloads the search never
ran) and the law never left its domain, in every payload run. CMA-ES has no constraints in Optuna, so
there safety is a penalty only: the fraction of steps outside the domain joins the penalised excess.
(The domain's constraint is that fraction, not how far lambda went past w: past the edge the clipped
tan makes lambda2 jump by thousands of w2, and that swamped the bound's constraint, TPE ranking
infeasible trials by the sum.) The gains returned are the best feasible trial's, else see `best_trial`.

Pruning is exact: the score is a max over payloads and the safety tier (feasible; bounds held but
domain left; bound broken) only worsens, so neither improves as more payloads are run; once a trial's
(tier, score) so far is worse than the best completed trial's, it cannot become the best.

The budget (trials and/or simulated seconds) is the study's, shared by every worker that joins it.
"""

from __future__ import annotations

import contextlib
import logging
import random
import signal
import threading
import time
import warnings
import zlib
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import yaml
from pydantic import AfterValidator, Field

from ppc_gym.atomic import save_figure, write_text
from ppc_gym.config import shipped_yaml
from ppc_gym.experiment import make_plant, run, run_on_plant
from ppc_gym.plant.conditions import RandomisedPlant, options_record, plant_for_run
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.settings import NonNegative, Positive, Settings, SettingsError
from ppc_gym.tasks import Task, load_task
from ppc_gym.control.gain_sets import GainSet, load_gain_set
from ppc_gym.control.law import DEFAULT_T_U

PPC_KEYS = ("a", "c", "w2")
SKIP_CLEARANCE = 10**9  # clearance_every of a run whose clearance nobody reads: sampled at its first step only
SAMPLERS = ("tpe", "cmaes")
PAPER_ATTR = "paper"  # user attribute that marks the trial of the paper's gains
SETTINGS_ATTR = "ppc_gym_search"  # study user attribute: what a joining worker needs to run trials
DEFAULT_HEARTBEAT_S = 10
MAX_RETRY = 3  # a trial whose worker died is rerun at most this often


# What a trial's score measures before the safety penalty: "rmste" (mean RMSTE/w1, accuracy),
# "margin" (that plus the worst max |e|/w1 after t_u: distance from the bounds counts as much as
# accuracy, which keeps room for payloads the search never ran) or "worst" (the worst max |e|/w1 after
# t_u alone: the figure the tuner comparison judges).
OBJECTIVES = ("rmste", "margin", "worst")


def _low_high(bounds: list[float]) -> list[float]:
    if not bounds[0] < bounds[1]:
        raise ValueError("[low, high] with 0 < low < high")
    return bounds


GainRange = Annotated[list[Positive], Field(min_length=2, max_length=2), AfterValidator(_low_high)]


class SearchSpace(Settings):
    """A search-space file of tuning/search/: log-uniform ranges of the law's gains per joint (w1 is
    never searched: it is the safety bound from the geometry) and how a trial is scored."""

    controller: Literal["ppc"]
    base: str  # the gain set whose values seed the first trial (the paper's)
    t_u: Positive | None = None  # default: the base set's
    a: GainRange
    c: GainRange
    w2: GainRange
    payloads: Annotated[list[NonNegative], Field(min_length=1)]  # every trial runs these, heaviest first
    violation_penalty: NonNegative  # per unit of broken bound and per halt (see `score`)
    target_error_ratio: Annotated[float, Field(gt=0, le=1)] = 1.0  # feasible below this max |e|/w1
    objective: Literal[OBJECTIVES] = "rmste"
    saturation_weight: Annotated[float, Field(ge=0, lt=1e6)] = 0.0
    # feasible only while no joint's torque is saturated on more than this fraction of a run (None: no cap);
    # past it, `violation_penalty` per unit of excess fraction too
    max_saturation_fraction: Annotated[float, Field(gt=0, le=1)] | None = None


def load_search_space(name_or_path: str | Path = "ppc_default", task: Task | None = None) -> dict:
    """The space as a mapping (stored with the study, so that joining workers read the same); with a
    task, its payloads are checked against the task's max_payload_kg (the error names file and key)."""
    path, raw = shipped_yaml("search", name_or_path, "search space")
    space = SearchSpace.from_dict(raw, str(path)).model_dump(exclude_none=True)
    if task is not None:
        _check_payloads(task, space["payloads"], str(path))
    return space


def _check_payloads(task: Task, payloads, source: str) -> None:
    """Every payload one the task's arm may carry: a heavier one fails every trial, deep in a worker."""
    for i, p in enumerate(payloads):
        if not 0.0 <= p <= task.max_payload_kg:
            raise SettingsError(
                source, "payloads", f"masses in [0, {task.max_payload_kg:g}] kg (the task's max_payload_kg)", p, [i]
            )


def score(
    results: dict,
    penalty: float,
    domain_excess: float = 0.0,
    objective: str = "rmste",
    saturation_weight: float = 0.0,
    saturation_cap: float | None = None,
) -> float:
    """Mean RMSTE/w1 (plus the worst max |e|/w1 for objective "margin"; the worst max |e|/w1 alone for
    "worst") plus `saturation_weight` times the largest fraction of steps a joint's torque was saturated,
    plus `penalty` per unit of broken bound, per halt, per unit of `domain_excess` (the fraction of
    steps outside the law's domain; added only where the domain is not a constraint) and per unit of
    saturated fraction past `saturation_cap`."""
    worst = max(results["max_error_ratio"])
    saturated = max(results["saturation_fraction"]) if saturation_weight or saturation_cap is not None else 0.0
    if objective == "worst":
        accuracy = worst
    else:
        ratio = np.asarray(results["rmste"]) / np.asarray(results["w1"])
        accuracy = ratio.mean() + (worst if objective == "margin" else 0.0)
    if saturation_weight:
        accuracy += saturation_weight * saturated
    excess = max(0.0, worst - 1.0) + (1.0 if results["halted"] else 0.0) + domain_excess
    if saturation_cap is not None:
        excess += max(0.0, saturated - saturation_cap)
    return float(accuracy + penalty * excess)


def gains_from_params(base: GainSet, params: dict, n: int, t_u: float, name: str) -> GainSet:
    values = {k: [float(params[f"{k}_{j}"]) for j in range(n)] for k in PPC_KEYS}
    return replace(
        base,
        name=name,
        values={**base.values, **values, "t_u": float(t_u)},
        description=f"Tuned by Optuna from {base.name}",
        path=None,
    )


def paper_params(base: GainSet, space: dict, n: int) -> dict:
    """The base (paper's) gains as trial parameters, clipped into the search space."""
    return {f"{k}_{j}": float(np.clip(base.values[k][j], *space[k])) for k in PPC_KEYS for j in range(n)}


def run_payload(task: Task, gains: GainSet, payload: float, plant_options: PlantOptions | None, plant=None):
    """One run: (results, simulated seconds it ran, fraction of its steps outside the law's domain). The
    score never reads the clearance (a contact is MuJoCo's, in `collision`), so the run samples it once
    only: on the shelf the sampling was 80 % of a run's time. `plant` (made by make_plant with these
    options) is reused instead of building one: the same run (tests/test_batch.py), without the model's
    compilation."""
    if plant is None:
        results, trace = run(task, gains, payload, plant_options=plant_options, clearance_every=SKIP_CLEARANCE)
    else:
        results, trace = run_on_plant(task, plant, gains, task.payload(payload), clearance_every=SKIP_CLEARANCE)
    steps = len(trace.t)
    domain = float(trace.domain_violation.any(axis=1).mean()) if steps else 0.0
    return results, steps * results["dt"], domain


# ---- feasibility, best trials ------------------------------------------------------------------


def is_feasible(trial) -> bool:
    return safety_tier(trial.user_attrs) == 0


def safety_tier(attrs: dict) -> int:
    """0: feasible (max |e|/w1 after t_u below the space's `target_error_ratio`, 1 = the bound, and the
    law in its domain); 1: below the target, but the domain was left (in Case 1 every gain set of the
    space leaves it during the start-up); 2: every bound held, but not below a target under 1;
    3: a bound broken, a halt, or nothing run. A trial's tier never improves as more payloads are run."""
    if "worst_error_ratio" not in attrs or attrs.get("halted") or attrs["worst_error_ratio"] >= 1.0:
        return 3
    if not attrs.get("within_target", True) or not attrs.get("within_saturation_cap", True):
        return 2
    return 1 if attrs["domain_fraction"] > 0 else 0


def rank(trial) -> tuple[int, float]:
    """Safety first, then the score: the order in which `best_trial` picks."""
    return safety_tier(trial.user_attrs), trial.value


def _trials(study, *states):
    from optuna.trial import TrialState

    return study.get_trials(deepcopy=False, states=tuple(getattr(TrialState, s) for s in states))


def best_trial(study):
    """(trial, feasible): the best feasible completed trial; if none is feasible, the least-score one
    of those that held every bound, else of all (see `rank`). None while no trial has completed."""
    completed = _trials(study, "COMPLETE")
    if not completed:
        return None, False
    best = min(completed, key=rank)
    return best, is_feasible(best)


def paper_trial(study):
    """The finished (completed or pruned) trial of the paper's gains, found by its user attribute."""
    found = [t for t in _trials(study, "COMPLETE", "PRUNED") if t.user_attrs.get(PAPER_ATTR)]
    return found[0] if found else None


# ---- the budget, shared by every worker ----------------------------------------------------------


class OverBudget(Exception):
    """Raised by a trial that another worker's trial beat to the budget's last place."""


class Budget:
    """Trials (completed + pruned, with running and waiting ones holding a place) and simulated seconds
    (completed + pruned trials), counted over the whole study, so over every worker."""

    def __init__(self, n_trials: int | None, sim_s: float | None):
        if n_trials is None and sim_s is None:
            raise ValueError("give a budget: n_trials or budget_sim_s (or both), got neither")
        if n_trials is not None and (isinstance(n_trials, bool) or int(n_trials) != n_trials or n_trials < 1):
            raise ValueError(f"n_trials must be an integer >= 1 or None, got {n_trials!r}")
        if sim_s is not None and not sim_s > 0:
            raise ValueError(f"budget_sim_s must be > 0 or None, got {sim_s!r}")
        self.n_trials = None if n_trials is None else int(n_trials)
        self.sim_s = None if sim_s is None else float(sim_s)

    def callbacks(self) -> list:
        import optuna

        counted = []
        if self.n_trials is not None:
            states = tuple(getattr(optuna.trial.TrialState, s) for s in ("COMPLETE", "PRUNED", "RUNNING", "WAITING"))
            counted.append(optuna.study.MaxTrialsCallback(self.n_trials, states=states))
        if self.sim_s is not None:
            counted.append(self._stop_when_sim_spent)
        return counted

    def _stop_when_sim_spent(self, study, trial) -> None:
        if spent_sim_s(study) >= self.sim_s:
            study.stop()

    def reached(self, study) -> bool:
        placed = _trials(study, "COMPLETE", "PRUNED", "RUNNING", "WAITING")
        if self.n_trials is not None and len(placed) >= self.n_trials:
            return True
        return self.sim_s is not None and spent_sim_s(study) >= self.sim_s

    def is_surplus(self, study, number: int) -> bool:
        """Trial `number` would go past the budget (two workers took the last place at once)."""
        if self.n_trials is not None:
            ahead = [t for t in _trials(study, "COMPLETE", "PRUNED", "RUNNING", "WAITING") if t.number < number]
            if len(ahead) >= self.n_trials:
                return True
        return self.sim_s is not None and spent_sim_s(study) >= self.sim_s


def spent_sim_s(study) -> float:
    return float(sum(t.user_attrs.get("sim_s", 0.0) for t in _trials(study, "COMPLETE", "PRUNED")))


# ---- the objective -------------------------------------------------------------------------------


class Objective:
    """One trial: the payloads one at a time (heaviest first: it breaks a bound first, so pruning comes
    early), reporting the partial score after each; user attributes say what the trial cost and risked."""

    def __init__(
        self,
        task: Task,
        space: dict,
        payloads,
        plant_options,
        budget: Budget,
        worker: str,
        constrained: bool,
        prune: bool,
        seed: int = 0,
    ):
        self.task, self.space, self.plant_options, self.budget, self.worker = task, space, plant_options, budget, worker
        self.seed = int(seed)  # with the trial's number, it draws the trial's plant from a RandomisedPlant
        self._plants = {}  # PlantOptions -> a plant for its runs, made once
        self.payloads = sorted((float(p) for p in payloads), reverse=True)
        checked = SearchSpace.from_dict(space, "search space")
        self.base = load_gain_set(checked.base)
        self.t_u = checked.t_u if checked.t_u is not None else float(self.base.values.get("t_u", DEFAULT_T_U))
        self.penalty, self.target = checked.violation_penalty, checked.target_error_ratio
        self.objective, self.saturation_weight = checked.objective, checked.saturation_weight
        self.saturation_cap = checked.max_saturation_fraction
        self.constrained, self.prune = constrained, prune

    def _plant(self, options: PlantOptions | None):
        """The plant of these options, made on first use (a randomised search keeps only the last)."""
        key = options or PlantOptions()
        if key not in self._plants:
            self._plants = {key: make_plant(self.task, options, 0)}  # seed 0: run()'s default, for the noise
        return self._plants[key]

    def _within_cap(self, saturated: float) -> bool:
        return self.saturation_cap is None or saturated <= self.saturation_cap

    def _cannot_win(self, best, worst: float, domain: float, halted: bool, value: float, saturated: float) -> bool:
        """Exact pruning: (tier, score) so far only grows with more payloads; past the best's, it lost."""
        if best is None:
            return False
        so_far = {
            "worst_error_ratio": worst,
            "within_target": worst < self.target,
            "within_saturation_cap": self._within_cap(saturated),
            "domain_fraction": domain,
            "halted": halted,
        }
        return (safety_tier(so_far), value) > rank(best)

    def __call__(self, trial) -> float:
        import optuna

        if self.budget.is_surplus(trial.study, trial.number):
            trial.set_user_attr("over_budget", True)
            trial.study.stop()
            raise OverBudget(f"trial {trial.number} is past the study's budget")
        params = {
            f"{k}_{j}": trial.suggest_float(f"{k}_{j}", *self.space[k], log=True)
            for k in PPC_KEYS
            for j in range(self.task.n)
        }
        trial.set_user_attr("worker", self.worker)  # from here on the trial simulates
        # the best completed trial as this one starts (read once: one that completes meanwhile only
        # makes pruning later, never wrong)
        best = best_trial(trial.study)[0] if self.prune else None
        gains = gains_from_params(self.base, params, self.task.n, self.t_u, "trial")
        plant = plant_for_run(self.plant_options, self.seed, trial.number)  # one plant for the trial's payloads
        value, sim_s, worst, domain, halted, saturated = -np.inf, 0.0, 0.0, 0.0, False, 0.0
        try:
            for step, payload in enumerate(self.payloads):
                results, seconds, fraction = run_payload(self.task, gains, payload, plant, self._plant(plant))
                sim_s += seconds
                worst, domain = max(worst, max(results["max_error_ratio"])), max(domain, fraction)
                halted |= bool(results["halted"])
                saturated = max(saturated, max(results["saturation_fraction"]))
                excess = 0.0 if self.constrained else fraction
                cap = None if self.constrained else self.saturation_cap  # a constraint where TPE takes one
                value = max(value, score(results, self.penalty, excess, self.objective, self.saturation_weight, cap))
                trial.report(value, step)
                if self.prune and self._cannot_win(best, worst, domain, halted, value, saturated):
                    raise optuna.TrialPruned(f"worse than the best completed trial after {payload:g} kg")
            return value
        finally:  # a pruned trial records what it ran too
            if sim_s:
                if self.constrained:  # Optuna's convention, <= 0 is feasible (CMA-ES would ignore them)
                    trial.set_constraint("bound", worst - self.target)  # worst max|e|/w1 after t_u, less the target
                    trial.set_constraint("domain", domain)  # fraction of steps outside the law's domain
                    if self.saturation_cap is not None:  # the largest saturated fraction, less the cap
                        trial.set_constraint("saturation", saturated - self.saturation_cap)
                for key, attr in (
                    ("sim_s", sim_s),
                    ("worst_error_ratio", worst),
                    ("domain_fraction", domain),
                    ("unsafe", bool(worst >= 1.0 or domain > 0.0)),
                    ("halted", halted),
                    ("within_target", bool(worst < self.target)),
                    ("within_saturation_cap", self._within_cap(saturated)),
                    ("saturation_fraction", saturated),
                    ("score", float(value)),
                ):
                    trial.set_user_attr(key, attr)


# ---- storage, sampler, the search ----------------------------------------------------------------


SCHEMA_RETRIES = 5  # a fresh database's tables made by several processes at once: tries, with a short backoff
RECONNECT_RETRIES = 10  # a database restart during a search: retries of the trial loop, with a backoff up to 10 s


def open_storage(url: str | None, heartbeat_s: int | None = DEFAULT_HEARTBEAT_S):
    """None: in memory; 'journal:PATH': Optuna's journal file; else an SQLAlchemy URL (sqlite://,
    postgresql://, ...) with heartbeats, so a dead worker's trial is failed and retried.

    Safe to call from many processes at once on a fresh storage: a journal's or an SQLite file's
    creation is serialised by a file lock beside it, and a server's tables made by another process
    meanwhile (a unique violation on alembic_version or pg_type) are retried a few times. Connections
    are checked before use (pool_pre_ping), so one broken by a database restart is replaced."""
    import optuna

    if url is None:
        return None
    if url.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend

        path = url[len("journal:") :]
        with _schema_lock(path):
            return optuna.storages.JournalStorage(JournalFileBackend(path))
    if url.startswith(("postgresql://", "postgres://")):
        url = "postgresql+psycopg://" + url.split("://", 1)[1]  # psycopg 3 (the `postgres` extra)
    kwargs = {}
    if heartbeat_s:
        kwargs = {
            "heartbeat_interval": int(heartbeat_s),
            "grace_period": 3 * int(heartbeat_s),
            "heartbeat_stale_trial_callback": _retry_callback(),
        }
    lock = _schema_lock(_sqlite_file(url)) if url.startswith("sqlite") else contextlib.nullcontext()
    for attempt in range(SCHEMA_RETRIES):
        try:
            with lock, warnings.catch_warnings():  # heartbeats are flagged experimental
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return optuna.storages.RDBStorage(url, engine_kwargs={"pool_pre_ping": True}, **kwargs)
        except ModuleNotFoundError as exc:
            raise ValueError(
                f"storage {url!r} needs a database driver: {exc} (pip install 'ppc_gym[postgres]')"
            ) from None
        except Exception as exc:
            if attempt == SCHEMA_RETRIES - 1 or not _made_meanwhile(exc):
                raise
            time.sleep(0.05 * 2**attempt * (1 + random.random()))


# what a server says when another process created the same table, type or version row first
_SCHEMA_RACES = (
    "UNIQUE constraint failed: alembic_version",
    'duplicate key value violates unique constraint "pg_type_typname_nsp_index"',
    "duplicate key value violates unique constraint",
    "already exists",
    "database is locked",
)


def _made_meanwhile(exc: BaseException) -> bool:
    """Whether opening a fresh storage failed only because another process made its schema at the same time."""
    text = str(exc)
    return any(race in text for race in _SCHEMA_RACES)


def _sqlite_file(url: str) -> str | None:
    from sqlalchemy.engine import make_url

    database = make_url(url).database
    return None if not database or database == ":memory:" else database


def _schema_lock(path: str | None):
    """A file lock beside a storage file (its folder made first), held while the storage is opened."""
    if path is None:
        return contextlib.nullcontext()
    from filelock import FileLock

    Path(path).resolve().parent.mkdir(parents=True, exist_ok=True)
    return FileLock(f"{Path(path).resolve()}.open.lock")


def _retry_callback():
    """Optuna's retry of a trial failed by a stale heartbeat (RetryFailedTrialCallback before 4.9)."""
    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY)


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
    import copy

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
    from ppc_gym import interrupts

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
    import subprocess
    import sys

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
