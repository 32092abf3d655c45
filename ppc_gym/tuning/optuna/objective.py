"""A trial's score and safety: a gain set run on every payload, heaviest first, pruned once it cannot become the
best; the study's budget in trials and simulated seconds; the best trial and the paper's."""

from __future__ import annotations

import numpy as np
from ppc_gym.experiment import make_plant, run, run_on_plant
from ppc_gym.plant.conditions import plant_for_run
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.tasks import Task
from ppc_gym.control.gain_sets import GainSet, load_gain_set
from ppc_gym.control.law import DEFAULT_T_U
from ppc_gym.tuning.optuna.space import PPC_KEYS, SearchSpace, gains_from_params


SKIP_CLEARANCE = 10**9  # clearance_every of a run whose clearance nobody reads: sampled at its first step only


PAPER_ATTR = "paper"  # user attribute that marks the trial of the paper's gains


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
