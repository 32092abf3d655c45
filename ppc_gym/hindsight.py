"""Hindsight rows of the tuner comparison: the best constant gain set for a payload that is known.

No tuner may see a held-out payload; this row may. For each payload and plant variant it searches the
law's 21 gains (a_j, c_j, w2_j; w1 and t_u fixed, as for every tuner) with CMA-ES (the `cmaes`
package: ask/tell over the log of the gains, inside the comparison's search space, started at the
hand-tuned set), restarted with a doubled population (IPOP) until a restart no longer improves the best
by HINDSIGHT_TOL or the simulated-seconds budget is spent. Its score is the judged figure under the
rules the judged-scored tuners are held to: the worst max |e|/w1 after t_u of the one payload's run,
plus VIOLATION_PENALTY per unit of the largest saturated fraction past 10 % of the run, per unit of
broken bound and per halt (the law's domain is not a rule: on Case 1 every gain set leaves it in the
start-up). Populations run on threads through `batch.evaluate_many`; results are cached on disk under
a key of everything they depend on, like the oracle's.

The gap a leaderboard then reads per payload: paper -> best tuner -> hindsight constant -> torque limit.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ppc_gym.atomic import write_text
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.tasks import Task, load_task
from ppc_gym.tuning.optuna_tuner import score
from ppc_gym.tuning.tuners import JUDGED

HINDSIGHT_FORMAT = 1
BUDGET_SIM_S = 16000.0  # per payload and variant: five times a tuner's budget over both its payloads
HINDSIGHT_TOL = 1e-3  # a restart must improve the best by this much, else the search stops
SIGMA0 = 0.3  # initial step in log-gain units (a factor of about 1.35)
MAX_RESTARTS = 4
SATURATION_CAP = JUDGED["max_saturation_fraction"]  # the judged-scored tuners' cap
VIOLATION_PENALTY = 10.0  # as the search space's


def judged_score(results: dict) -> float:
    """The judged figure with the tuners' rules as penalties (lower is better): the search's own
    `score`, objective "worst", with the saturation cap as a penalty (as CMA-ES takes it)."""
    return score(results, VIOLATION_PENALTY, objective="worst", saturation_cap=SATURATION_CAP)


def best_constant(
    task: Task,
    payload_kg: float,
    options: PlantOptions | None = None,
    budget_sim_s: float = BUDGET_SIM_S,
    seed: int = 0,
    workers: int = 2,
) -> dict:
    """The best constant gain set for this payload (CMA-ES with IPOP restarts); returns its worst
    |e|/w1 after t_u, saturated fraction, gains, simulated seconds, evaluations and the best after
    each restart (the evidence that it stopped improving)."""
    import cmaes

    from ppc_gym.batch import evaluate_many
    from ppc_gym.tuning.optuna_tuner import PPC_KEYS, SKIP_CLEARANCE, gains_from_params, load_search_space
    from ppc_gym.tuning.tuners import HAND_GAINS, SEARCH_SPACES
    from ppc_gym.control.gain_sets import load_gain_set

    space = load_search_space(SEARCH_SPACES.get(task.name, "ppc_default"))
    hand = load_gain_set(HAND_GAINS[task.name])
    n = task.n
    bounds = np.log([space[k] for k in PPC_KEYS for _ in range(n)])
    start = np.clip(np.log([hand.values[k][j] for k in PPC_KEYS for j in range(n)]), bounds[:, 0], bounds[:, 1])
    t_u = float(hand.values.get("t_u", space.get("t_u", 0.1)))

    def gains_of(x):
        params = {f"{k}_{j}": float(np.exp(x[i * n + j])) for i, k in enumerate(PPC_KEYS) for j in range(n)}
        return gains_from_params(hand, params, n, t_u, "hindsight")

    def evaluate(xs) -> list[dict]:
        gain_sets = [gains_of(x) for x in xs]
        batch = evaluate_many(task, gain_sets, [payload_kg], options, workers=workers, clearance_every=SKIP_CLEARANCE)
        return [row[0] for row in batch]

    first = evaluate([start])[0]  # the hand set itself: the search never reports worse than its start
    best = {"score": judged_score(first), "x": start, "results": first}
    spent, evaluations, restarts, popsize = first["duration_s"], 1, [], None
    rng = np.random.default_rng(seed)
    for restart in range(MAX_RESTARTS + 1):
        mean = start if restart == 0 else rng.uniform(bounds[:, 0], bounds[:, 1])
        es = cmaes.CMA(mean=mean, sigma=SIGMA0, bounds=bounds, seed=int(rng.integers(2**31)), population_size=popsize)
        before = best["score"]
        while not es.should_stop() and spent < budget_sim_s:
            xs = [es.ask() for _ in range(es.population_size)]
            runs = evaluate(xs)
            spent += sum(r["duration_s"] for r in runs)
            evaluations += len(runs)
            scores = [judged_score(r) for r in runs]
            es.tell(list(zip(xs, scores)))
            i = int(np.argmin(scores))
            if scores[i] < best["score"]:
                best = {"score": scores[i], "x": xs[i], "results": runs[i]}
        restarts.append({"restart": restart, "population": es.population_size, "best": best["score"], "sim_s": spent})
        if spent >= budget_sim_s or (restart > 0 and before - best["score"] < HINDSIGHT_TOL):
            break
        popsize = 2 * es.population_size
    results = best["results"]
    return {
        "worst": max(results["max_error_ratio"]),
        "score": best["score"],
        "saturated_fraction": max(results["saturation_fraction"]),
        "held": bool(max(results["max_error_ratio"]) < 1.0 and not results["halted"]),
        "gains": {k: v for k, v in gains_of(best["x"]).values.items() if k in PPC_KEYS},
        "sim_s": spent,
        "evaluations": evaluations,
        "restarts": restarts,
        "converged": spent < budget_sim_s,
    }


def cache_key(task: Task, payload_kg: float, options: PlantOptions, budget_sim_s: float, seed: int) -> str:
    from ppc_gym.planning.pipeline import scene_files

    blob = {
        "format": HINDSIGHT_FORMAT,
        "model_sha256": [hashlib.sha256(f.read_bytes()).hexdigest() for f in scene_files(task.model)],
        "task": task.name,
        "payload_kg": float(payload_kg),
        "options": asdict(options),
        "budget_sim_s": float(budget_sim_s),
        "seed": int(seed),
        "rules": [BUDGET_SIM_S, HINDSIGHT_TOL, SIGMA0, MAX_RESTARTS, SATURATION_CAP, VIOLATION_PENALTY],
    }
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:20]


def cached_best_constant(task: Task, payload_kg: float, options: PlantOptions, **kwargs) -> dict:
    """best_constant, cached on disk under its key. The entry is computed and written (atomically) under
    a file lock of its own, so that processes asking for the same entry at once compute it once and the
    others read it, never a half-written or replaced one."""
    from filelock import FileLock

    from ppc_gym.planning.pipeline import cache_dir

    key = cache_key(task, payload_kg, options, kwargs.get("budget_sim_s", BUDGET_SIM_S), kwargs.get("seed", 0))
    path = Path(cache_dir()) / "hindsight" / f"{key}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(f"{path}.lock"):
        if path.exists():
            try:
                return json.loads(path.read_text())
            except (OSError, ValueError):
                pass  # a damaged entry is recomputed
        row = best_constant(task, payload_kg, options, **kwargs)
        write_text(path, json.dumps(row, indent=2, default=float))
        return row


def hindsight_rows(task_name: str, payloads, conditions: dict[str, PlantOptions]) -> list[dict]:
    """One row per condition (name: plant options) x payload: the best constant gain set for that
    payload, known."""
    task = load_task(task_name)
    rows = []
    for variant, options in conditions.items():
        for payload in payloads:
            row = cached_best_constant(task, float(payload), options)
            rows.append({"variant": variant, "payload_kg": float(payload), **row})
    return rows
