"""The two RL tuners of `ppc-gym compare-tuners`: "rl" (a shipped policy) and "rl-train" (trained within the
comparison's budget)."""

from __future__ import annotations

import json
import time
from pathlib import Path
import numpy as np
from ppc_gym.control.gain_sets import load_gain_set
from ppc_gym.tuning.tuners import Tuned, TuningProblem, found_by_hand, register, with_cost_of
from ppc_gym.tuning.rl.settings import PAYLOAD_KWARGS, load_rl_config, schedule_kwargs
from ppc_gym.tuning.rl.envs import evaluation_env, policy_for
from ppc_gym.tuning.rl.training import _algorithm, train
from ppc_gym.tuning.rl.shipping import (
    SHIPPED,
    ShippedPolicy,
    _guard_of,
    _policy_env_kwargs,
    plant_variant,
    policies_dir,
    progress_of,
    shipped_name,
)


def _check_task(problem: TuningProblem, config: dict) -> None:
    if problem.task.id != config["env_id"]:
        raise ValueError(
            f"RL settings {config['path']} train {config['env_id']}, the problem's task is {problem.task.id}"
        )


@register("rl")
class ShippedRL:
    """The policy shipped for the task and seed (trained before the comparison; its training cost is
    the one recorded next to it). Refuses a problem whose training payloads differ from its own."""

    stochastic = True

    def tune(self, problem: TuningProblem) -> Tuned:
        name = shipped_name(problem.task.name, problem.plant_options)
        if name is None:
            raise ValueError(
                f"no RL policy is shipped for task {problem.task.name} tuned on the "
                f"{plant_variant(problem.plant_options)} plant; shipped for (task, plant) {sorted(SHIPPED)}"
            )
        seeds = sorted(int(p.stem.rsplit("_seed", 1)[1]) for p in policies_dir().glob(f"{name}_seed*.json"))
        if problem.seed not in seeds:
            raise ValueError(
                f"the {name} policy is shipped for seeds {seeds}, not seed {problem.seed}; "
                f"run the comparison with --seeds {','.join(map(str, seeds))}"
            )
        shipped = ShippedPolicy(name, problem.seed)
        record = shipped.record
        wanted = sorted(set(map(float, problem.train_payloads)))
        trained_on = record.get("payload_choices")  # None: drawn from a range, which no constant tuner had
        if trained_on is None or not np.array_equal(wanted, trained_on):
            seen = trained_on or f"{record['payload_range'][0]:g}-{record['payload_range'][1]:g} (a range)"
            raise ValueError(
                f"the shipped policy {name} seed {problem.seed} was trained on payloads {seen} kg, the "
                f"problem's training payloads are {wanted} kg; train one with the rl-train tuner"
            )
        config = shipped.config()
        _check_task(problem, config)
        return _with_base_cost(
            Tuned(
                policy=shipped.policy(config),
                env_kwargs=_policy_env_kwargs(config),
                wrap_env=_guard_of(config),
                sim_s=record["sim_s"] + record["selection_sim_s"],
                wall_s=record["wall_s"],
                evaluations=record["episodes"],
                unsafe_evaluations=record["unsafe_episodes"],
                bound_evaluations=record.get("bound_episodes"),
                progress=[tuple(p) for p in record["progress"]],
                notes=f"shipped {record['algo'].upper()} policy {name} seed {problem.seed} "
                f"({record['command']}); cost of its training, not spent in this comparison",
            ),
            config,
            problem,
        )


def base_cost(config: dict, problem: TuningProblem) -> Tuned | None:
    """The cost of the gain set the policy's corrections start from (the runs its file records), or None."""
    schedule = schedule_kwargs(config) or {}
    name = schedule.get("base_gains")
    return None if name is None else found_by_hand(load_gain_set(name), problem.task)


def _with_base_cost(tuned: Tuned, config: dict, problem: TuningProblem) -> Tuned:
    """Training's cost plus its base gain set's: the policy's budget is the two together."""
    base = base_cost(config, problem)
    return tuned if base is None else with_cost_of(base, tuned)


@register("rl-train")
class TrainRL:
    """Train within the problem's simulated-seconds budget on its training payloads only (the payload
    drawn per episode from their range); the evaluation that picks the best model runs on the
    training payloads too and counts towards the budget."""

    stochastic = True
    settings = "ppo_lag_case1"
    task_settings = {"pick": "ppo_lag_pick"}  # tasks with settings of their own and no shipped policy

    def tune(self, problem: TuningProblem) -> Tuned:
        if plant_variant(problem.plant_options) == "randomised":  # the env holds one plant for all its episodes
            raise ValueError(
                "rl-train tunes on one plant variant; the randomised plant (--tune-variant randomised) is drawn "
                "per trial by the gain searches (optuna, optuna-plain, optuna-cmaes, ...): leave rl-train out"
            )
        name = shipped_name(problem.task.name, problem.plant_options)
        config = load_rl_config(name or self.task_settings.get(problem.task.name, self.settings))
        _check_task(problem, config)
        if problem.plant_options is not None:
            config["env_kwargs"]["plant_options"] = problem.plant_options
        for key in PAYLOAD_KWARGS:
            config["env_kwargs"].pop(key, None)
        config["env_kwargs"]["payload_choices"] = sorted(set(problem.train_payloads))  # those payloads alone
        base = base_cost(config, problem)
        budget = float(problem.budget_sim_s) - (0.0 if base is None else base.sim_s)
        if not budget > 0:
            raise ValueError(
                f"budget_sim_s must exceed the {base.sim_s:g} simulated s its base gain set "
                f"{base.gains.name} cost, got {problem.budget_sim_s:g}"
            )
        config.update(
            eval_payloads=[],
            progress_payloads=sorted(set(problem.train_payloads)),
            sim_budget_s=budget,
            sim_budget_counts_selection=True,
            seed=problem.seed,
        )
        out = Path(problem.out_dir or Path("runs") / f"rl_train_seed{problem.seed}")
        start = time.perf_counter()
        train(config, out, progress=False, seed=problem.seed)
        record = json.loads((out / "training.json").read_text())
        best = _algorithm(config["algo"]).load(out / "best_model.zip", device="cpu")
        env = evaluation_env(config, 0.0)
        policy = policy_for(best, config, env)
        env.close()
        trained = Tuned(
            policy=policy,
            env_kwargs=_policy_env_kwargs(config),
            wrap_env=_guard_of(config),
            sim_s=record["sim_s"] + record["selection_sim_s"],
            wall_s=time.perf_counter() - start,
            evaluations=record["episodes"],
            unsafe_evaluations=record["unsafe_episodes"],
            bound_evaluations=record["bound_episodes"],
            progress=progress_of(record),
            notes=f"{config['algo'].upper()} trained here, stopped by {record['stopped_by']}",
        )
        return _with_base_cost(trained, config, problem)
