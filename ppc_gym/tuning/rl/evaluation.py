"""A trained policy as run folders in the one result format: one deterministic episode per payload over the
whole reference."""

from __future__ import annotations

from pathlib import Path
from ppc_gym.experiment import clearance_along, results_from_trace
from ppc_gym.results import write_run
from ppc_gym.tuning.rl.settings import schedule_kwargs, training_payload_range
from ppc_gym.tuning.rl.envs import evaluation_env, policy_for, run_episode
from ppc_gym.tuning.rl.training import _algorithm


def evaluate(model, config: dict, payload_kg: float, out: Path, seed: int = 0, label: str = "rl_ppo") -> dict:
    """One deterministic episode of the policy at a fixed payload over the whole reference, written as
    a run folder (nothing but a halt or contact ends it early, as for a constant gain set)."""
    env = evaluation_env(
        config, payload_kg, record_trace=True, terminate_on_bound=False, terminate_on_domain_violation=False
    )
    outcome = run_episode(policy_for(model, config, env), env, seed)
    core = env.unwrapped
    trace = core.trace()
    trace.clearance = clearance_along(core.task, trace)
    results = results_from_trace(
        core.task, trace, core.plant, core.law, core.w1, label, payload_kg, seed, duration_s=core.reference.duration
    )
    results["terminated_by"] = outcome["terminated_by"]
    results["episode_cost"] = outcome["cost_parts"]
    results["params"]["policy"] = {
        "algorithm": config["algo"].upper(),
        "config": config["path"],
        "schedule": schedule_kwargs(config),
    }
    env.close()
    write_run(out, results, trace.arrays())
    return results


def evaluate_seeds(config: dict, out: Path, seed: int = 0) -> tuple[list[float], list[tuple[dict, Path]]]:
    """Each trained seed's best model (out/seedK/best_model.zip) on the training range's ends and the held-out
    payloads, one run folder each under out/evaluation/ (`evaluate`).

    Parameters
    ----------
    config : dict
        The RL settings the seeds were trained with (`load_rl_config`).
    out : Path
        The folder `train_seeds` wrote.
    seed : int
        Seed of the evaluation episodes.

    Returns
    -------
    payloads : list of float
        The payloads run, kg, sorted.
    rows : list of (dict, Path)
        Each episode's results and its run folder, as `runs.compare` takes them (`extra_rows`).
    """
    low, high = training_payload_range(config)
    payloads = sorted({low, high, *config["eval_payloads"]})
    algo, rows = _algorithm(config["algo"]), []
    for trained in config["seeds"]:
        model = algo.load(out / f"seed{trained}" / "best_model.zip", device="cpu")
        label = f"rl_{config['algo']}_seed{trained}"
        for p in payloads:
            folder = out / "evaluation" / f"{label}_{p:g}kg"
            rows.append((evaluate(model, config, p, folder, seed=seed, label=label), folder))
    return payloads, rows
