"""Tuners behind one small interface, so that `ppc-gym compare-tuners` can judge them alike.

A tuner gets a `TuningProblem` (the task, the *training* payloads, a budget in simulated seconds,
the plant variant and a seed) and returns a `Tuned`: either a constant gain set or a policy that
sets the gains during the run, with what the tuning cost (simulated seconds, evaluations, unsafe
evaluations, progress). A user adds a tuner in a few lines:

    from ppc_gym.tuning.tuners import Tuned, register

    @register("double-c")
    class DoubleC:
        stochastic = False
        def tune(self, problem):
            paper = paper_gains(problem.task)
            return Tuned(gains=replace(paper, values={**paper.values, "c": [2 * c for c in paper.values["c"]]}))

and names it: `ppc-gym compare-tuners case1 --tuners paper,double-c` (or `module:Class` for a class
defined elsewhere).
"""

from __future__ import annotations

import functools
import importlib
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Protocol

import gymnasium as gym
import numpy as np

from ppc_gym.control.gain_sets import GainSet, load_gain_set
from ppc_gym.plant.conditions import RandomisedPlant
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.tasks import Task
from ppc_gym.tuning.optuna import load_search_space, search
from ppc_gym.tuning.rl_schedule import DomainGuard


@dataclass(frozen=True)
class TuningProblem:
    """What a tuner is given: the task, the only payloads it may simulate, and its budget.

    Parameters
    ----------
    task : Task
        The task tuned (`tasks.load_task`).
    train_payloads : tuple of float
        The only payloads, kg, a tuner may simulate; the comparison judges it on others too.
    budget_sim_s : float
        Simulated seconds of the task the tuner may spend.
    plant_options : PlantOptions or RandomisedPlant, optional
        The plant tuned on (None: the ideal one; randomised: drawn per trial).
    seed : int
        The tuner's seed (a stochastic tuner runs once per seed of the comparison).
    out_dir : Path, optional
        Where a tuner may keep its artefacts (a study, a model).
    """

    task: Task
    train_payloads: tuple[float, ...]  # the only payloads a tuner may simulate
    budget_sim_s: float  # simulated seconds of the task a tuner may spend
    plant_options: PlantOptions | RandomisedPlant | None = None  # tuned on (None: ideal; randomised: per trial)
    seed: int = 0
    out_dir: Path | None = None  # where a tuner may keep its artefacts (study, model)


@dataclass
class Tuned:
    """A tuner's result: a constant gain set or a gain-setting policy (exactly one), and the cost of finding it.

    Parameters
    ----------
    gains : GainSet, optional
        A constant gain set.
    policy : callable, optional
        obs -> action of the task's env, called at every decision.
    env_kwargs : dict
        Env settings the policy expects (decision_interval, ...).
    wrap_env : callable, optional
        env -> env the policy acts through (e.g. RL's start-up DomainGuard).
    sim_s, wall_s : float
        Simulated and wall-clock seconds spent tuning (on the training payloads).
    evaluations : int
        Trials or episodes run while tuning.
    unsafe_evaluations : int
        Of those, the ones that broke a bound, left the law's domain or touched an obstacle.
    bound_evaluations : int, optional
        Of those, the ones that broke a bound (None: not recorded).
    progress : list of (float, float)
        (simulated seconds so far, best score so far): the tuning curve.
    notes : str
        Free text for the leaderboard's records.
    """

    gains: GainSet | None = None
    policy: Callable | None = None  # obs -> action of the task's env, called at every decision
    env_kwargs: dict = field(default_factory=dict)  # env settings the policy expects (decision_interval, ...)
    wrap_env: Callable | None = None  # env -> env the policy acts through (e.g. RL's start-up DomainGuard)
    sim_s: float = 0.0  # simulated seconds spent tuning (on the training payloads)
    wall_s: float = 0.0
    evaluations: int = 0  # trials or episodes run while tuning
    unsafe_evaluations: int = 0  # of those, the ones that broke a bound, left the law's domain or touched
    bound_evaluations: int | None = None  # of those, the ones that broke a bound (None: not recorded)
    progress: list[tuple[float, float]] = field(default_factory=list)  # (sim_s so far, best score so far)
    notes: str = ""

    def __post_init__(self):
        if (self.gains is None) == (self.policy is None):
            raise ValueError("a Tuned result holds exactly one of gains= (a constant gain set) or policy=")


class Tuner(Protocol):
    stochastic: bool  # True: the comparison runs it with several seeds

    def tune(self, problem: TuningProblem) -> Tuned: ...


TUNERS: dict[str, Callable[[], Tuner]] = {}
OPTIONAL = {"rl": "ppc_gym.tuning.rl", "rl-train": "ppc_gym.tuning.rl"}  # registered on first use (heavy imports)


def register(name: str):
    """Class decorator: make a tuner available to the comparison under `name`.

    Parameters
    ----------
    name : str
        The tuner's name in `--tuners` and on the leaderboard.

    Returns
    -------
    callable
        The decorator; the class it decorates (made without arguments, with `tune(problem) -> Tuned` and a
        `stochastic` attribute) is returned unchanged.
    """

    def add(cls):
        TUNERS[name] = cls
        return cls

    return add


def make_tuner(name: str) -> Tuner:
    """A registered tuner by name, or `package.module:Class` for one defined elsewhere.

    Parameters
    ----------
    name : str
        paper, hand, hand-guard, optuna, optuna-plain, optuna-cmaes, optuna-margin, optuna-rmste, rl, rl-train
        (the last two need the [rl] extra), or module:Class.

    Returns
    -------
    Tuner
        A new instance.

    Raises
    ------
    ValueError
        An unknown name, a module:Class that is no tuner class, or a missing extra (one line, naming it).
    """
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            cls = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError, ValueError) as exc:  # ValueError: an empty module name
            raise ValueError(f"tuner {name!r}: cannot load {attr!r} from module {module!r} ({exc})") from None
        if not isinstance(cls, type) or not callable(getattr(cls, "tune", None)):
            raise ValueError(
                f"tuner {name!r}: expected module:Class naming a class with a tune(problem) method, "
                f"got {type(cls).__name__} {cls!r}"[:300]
            )
        try:
            return cls()
        except TypeError as exc:
            raise ValueError(f"tuner {name!r}: cannot make {attr!r} without arguments ({exc})") from None
    if name not in TUNERS and name in OPTIONAL:
        try:
            importlib.import_module(OPTIONAL[name])  # registers the tuner
        except ImportError as exc:
            raise ValueError(f"tuner {name!r} needs the 'rl' extra (pip install 'ppc_gym[rl]'): {exc}") from None
    if name not in TUNERS:
        raise ValueError(
            f"unknown tuner {name!r}; expected one of {sorted(set(TUNERS) | set(OPTIONAL))} or module:Class"
        )
    return TUNERS[name]()


def paper_gains(task: Task) -> GainSet:
    """The paper's gain set of the task (its default PPC gains)."""
    if "ppc" not in task.gains:
        raise ValueError(f"task {task.name} names no paper PPC gains (key 'gains: ppc:' in its task file)")
    return load_gain_set(task.gains["ppc"])


@register("paper")
class Paper:
    """The paper's fixed gains: no tuning at all."""

    stochastic = False

    def tune(self, problem: TuningProblem) -> Tuned:
        return Tuned(gains=paper_gains(problem.task), notes="the paper's gains, unchanged")


# Hand-tuned sets shipped in tuning/gain_sets/, per task name; each file says how it was found.
HAND_GAINS = {
    "case1": "ppc_hand_case1",
    "case2": "ppc_hand_case2",
    "case3": "ppc_hand_case2",
    "shelf_fast": "ppc_hand_case2",
    "pick": "ppc_hand_case2",  # the shelf's hand set: the pick task runs the shelf's path out and back
    "pick_fast": "ppc_hand_case2",
}


@register("hand")
class Hand:
    """A gain set found by hand (shipped; its file records the procedure and the runs it took)."""

    stochastic = False

    def tune(self, problem: TuningProblem) -> Tuned:
        name = HAND_GAINS.get(problem.task.name)
        if name is None:
            raise ValueError(
                f"no hand-tuned gain set is shipped for task {problem.task.name}; shipped for {sorted(HAND_GAINS)}"
            )
        return found_by_hand(load_gain_set(name), problem.task)


def with_cost_of(base: Tuned, tuned: Tuned) -> Tuned:
    """`tuned` with the cost of the `base` result it started from added (its budget is the two together)."""
    bound = (
        None
        if None in (tuned.bound_evaluations, base.bound_evaluations)
        else tuned.bound_evaluations + base.bound_evaluations
    )
    return replace(
        tuned,
        sim_s=tuned.sim_s + base.sim_s,
        evaluations=tuned.evaluations + base.evaluations,
        unsafe_evaluations=tuned.unsafe_evaluations + base.unsafe_evaluations,
        bound_evaluations=bound,
        progress=[(s + base.sim_s, v) for s, v in tuned.progress],
        notes=f"{tuned.notes}; with the {base.evaluations} runs that found its base gain set {base.gains.name}",
    )


def found_by_hand(gains: GainSet, task: Task) -> Tuned:
    """A gain set with the cost its file records (the runs of the task it took to find it)."""
    runs = gains.provenance.get("runs", 0)
    return Tuned(
        gains=gains,
        evaluations=runs,
        unsafe_evaluations=gains.provenance.get("unsafe_runs", 0),
        bound_evaluations=gains.provenance.get("bound_broken_runs"),
        sim_s=runs * task.duration(),
        notes=gains.provenance.get("procedure", ""),
    )


@register("hand-guard")
class HandGuarded:
    """The hand-tuned set through the env's projection at every control step of the run (the RL policies'
    DomainGuard, ppc_gym.tuning.rl_schedule): what the guard alone buys, with no learning. Its cost is the
    hand set's."""

    stochastic = False
    # seconds guarded per task, as for the RL policies (eval_guard_s): on Case 1's training payloads the hand
    # set's last step outside the domain is at 0.345 s (0 kg) and 0.701 s (1.8 kg), so 0.8 s with a margin;
    # elsewhere the whole run
    guard_s = {"case1": 0.8}

    def tune(self, problem: TuningProblem) -> Tuned:
        hand = Hand().tune(problem)
        env = gym.make(f"ppc_gym:{problem.task.id}")
        action = env.unwrapped.gain_space.to_action({g: hand.gains.values[g] for g in ("a", "c", "w2")})
        guard_s = self.guard_s.get(problem.task.name, float(env.unwrapped.reference.duration))
        env.close()
        return Tuned(
            policy=lambda obs: np.array(action),
            env_kwargs={"decision_interval": 20},
            wrap_env=functools.partial(DomainGuard, guard_s=guard_s),
            sim_s=hand.sim_s,
            evaluations=hand.evaluations,
            unsafe_evaluations=hand.unsafe_evaluations,
            bound_evaluations=hand.bound_evaluations,
            notes=f"{hand.gains.name} held, projected into the law's domain at every control step",
        )


# The figure the comparison judges, as a score: the worst max |e|/w1 after t_u over the training
# payloads, feasible only while no joint's torque is saturated on more than 10 % of a run.
JUDGED = {"objective": "worst", "saturation_weight": 0.0, "max_saturation_fraction": 0.1}


@register("optuna")
class OptunaTPE:
    """Optuna's TPE, constrained (a broken bound, a left domain or torque saturated past 10 % of a run is
    infeasible), per-payload pruning, scored on the judged figure (the worst max |e|/w1 after t_u)."""

    stochastic = True
    parallel = True  # the result is a plain gain set: the comparison may tune seeds in parallel processes
    sampler = "tpe"
    constrained = True
    space_overrides: dict = JUDGED  # {}: the search space's own score (mean RMSTE/w1)
    from_hand = False  # start from the task's hand-tuned set (its cost counted) instead of the paper's

    def tune(self, problem: TuningProblem) -> Tuned:
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)  # a line per trial drowns the comparison's output
        space = load_search_space(SEARCH_SPACES.get(problem.task.name, "ppc_default"))
        space = {**space, **self.space_overrides}
        hand = Hand().tune(problem) if self.from_hand else None
        if hand is not None:  # its first trial and CMA-ES's start; the runs that found it are spent budget
            if not problem.budget_sim_s > hand.sim_s:
                raise ValueError(
                    f"budget_sim_s must exceed the {hand.sim_s:g} simulated s the hand set {hand.gains.name} it "
                    f"starts from cost, got {problem.budget_sim_s:g}"
                )
            space["base"] = hand.gains.name
        start = time.perf_counter()
        study, best = search(
            problem.task,
            space,
            budget_sim_s=problem.budget_sim_s - (hand.sim_s if hand else 0.0),
            payloads=list(problem.train_payloads),
            plant_options=problem.plant_options,
            sampler=self.sampler,
            seed=problem.seed,
            constrained=self.constrained,
        )
        tuned = Tuned(
            gains=best,
            wall_s=time.perf_counter() - start,
            **study_cost(study),
            notes=f"Optuna {self.sampler}{'' if self.constrained else ' (unconstrained)'}, {len(study.trials)} trials"
            + (f", started from {hand.gains.name}" if hand else ""),
        )
        return with_cost_of(hand, tuned) if hand else tuned


@register("optuna-plain")
class OptunaPlainTPE(OptunaTPE):
    """Plain TPE on the judged figure: safety only as a penalty in the score (the baseline the constrained
    search is judged against)."""

    constrained = False


@register("optuna-margin")
class OptunaMarginTPE(OptunaTPE):
    """Constrained TPE whose score adds the worst max |e|/w1 to the mean RMSTE/w1 (plus 0.1 x the largest
    saturated fraction, the search space's): it buys distance from the bounds with some accuracy."""

    space_overrides = {"objective": "margin"}


@register("optuna-rmste")
class OptunaRmsteTPE(OptunaTPE):
    """Constrained TPE on the search space's own score, mean RMSTE/w1 + 0.1 x the largest saturated
    fraction: accuracy rather than the judged figure (the comparison's `optuna` before it was judged-scored)."""

    space_overrides: dict = {}


@register("optuna-cmaes")
class OptunaCMAES(OptunaTPE):
    """Optuna's CMA-ES on the judged figure, started at the hand-tuned set (no constraint support in
    Optuna's CMA-ES: a broken bound, a left domain and saturation past the cap are penalties)."""

    sampler = "cmaes"
    from_hand = True


SEARCH_SPACES = {
    "case1": "ppc_default",
    "case2": "ppc_shelf",
    "case3": "ppc_shelf",
    "shelf_fast": "ppc_shelf",
    "pick": "ppc_shelf",
    "pick_fast": "ppc_shelf",
}


def study_cost(study) -> dict:
    """Simulated seconds, evaluations, unsafe evaluations and the best-so-far score curve of a study's
    trials (from the user attributes `sim_s`, `unsafe`, `worst_error_ratio`, `halted`, `score` the search
    records on every trial)."""
    sim, best, progress, unsafe, broke, count = 0.0, float("inf"), [], 0, 0, 0
    for trial in sorted(study.trials, key=lambda t: t.number):
        attrs = trial.user_attrs
        if "sim_s" not in attrs:
            continue
        count += 1
        sim += float(attrs["sim_s"])
        unsafe += bool(attrs.get("unsafe", False))
        broke += bool(attrs.get("worst_error_ratio", 0.0) >= 1.0 or attrs.get("halted", False))
        if trial.state.name == "COMPLETE":  # the search's own score (an unsafe trial's carries its penalty)
            best = min(best, float(attrs.get("score", trial.value)))
        progress.append((sim, best))
    return {
        "sim_s": sim,
        "evaluations": count,
        "unsafe_evaluations": unsafe,
        "bound_evaluations": broke,
        "progress": progress,
    }
