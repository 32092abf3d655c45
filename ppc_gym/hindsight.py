"""Hindsight rows of the tuner comparison: the best constant gain set, and the best gain schedule over the
start-up, for a payload that is known.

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

The schedule (`best_schedule`) frees the gains to change at SCHEDULE_ENDS_S: one gain set per piece of the
start-up, the last one held to the end of the run (piecewise constant, as a gain-setting policy's decisions
are). Its search is the same CMA-ES over the log of every piece's gains, started at the best constant set
(every piece equal: the schedule is never worse than the constant row), its restarts IPOP around the best so
far (a random start in 105 dimensions would spend the budget finding the start-up again).

The gap a leaderboard then reads per payload: paper -> best tuner -> hindsight constant -> hindsight schedule
-> torque limit.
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


def _ipop(evaluate, start, bounds, budget_sim_s: float, seed: int, restart_at):
    """CMA-ES (the `cmaes` package) with IPOP restarts on the judged score: `start` evaluated first, then runs
    from restart_at(restart, best x so far, rng), the population doubled per restart, until a restart improves
    the best by less than HINDSIGHT_TOL or the simulated seconds reach the budget (a population under way
    finishes). Returns (best {"score", "x", "results"}, simulated s, evaluations, the best after each restart)."""
    import cmaes

    first = evaluate([start])[0]
    best = {"score": judged_score(first), "x": start, "results": first}
    spent, evaluations, restarts, popsize = first["duration_s"], 1, [], None
    rng = np.random.default_rng(seed)
    for restart in range(MAX_RESTARTS + 1):
        mean = restart_at(restart, best["x"], rng)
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
    return best, spent, evaluations, restarts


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

    def restart_at(restart: int, best_x, rng):  # the hand set first, then anywhere in the space
        return start if restart == 0 else rng.uniform(bounds[:, 0], bounds[:, 1])

    # the hand set itself is run first: the search never reports worse than its start
    best, spent, evaluations, restarts = _ipop(evaluate, start, bounds, budget_sim_s, seed, restart_at)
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


SCHEDULE_FORMAT = 1
SCHEDULE_ENDS_S = (0.05, 0.1, 0.2, 0.4)  # s: where each piece of the start-up ends; the last piece holds to the end


def run_schedule(task: Task, plant, pieces: list, payload_kg: float, seed: int = 0) -> dict:
    """One run on `plant` (reset here) whose gains are pieces[i] (GainSets) in the i-th piece of the start-up
    (SCHEDULE_ENDS_S) and the last piece's to the end; the results dict of `experiment.run`. With every
    piece equal it is that run, bit for bit (the compiled loop runs in chunks as in one)."""
    from ppc_gym.control.gain_sets import build_controller
    from ppc_gym.experiment import clearance_along, results_from_trace
    from ppc_gym.rollout import ClosedLoop
    from ppc_gym.tuning.optuna_tuner import SKIP_CLEARANCE

    if len(pieces) != len(SCHEDULE_ENDS_S) + 1:
        raise ValueError(f"pieces must hold {len(SCHEDULE_ENDS_S) + 1} gain sets, got {len(pieces)}")
    payload = task.payload(payload_kg, "payload mass")
    reference, w1 = task.reference(plant.dt), task.checked_w1(plant)
    controller = build_controller(pieces[0], plant.n, w1, plant.dt, effort_limit=plant.effort_limit)
    start_kg, changes = task.payload_schedule(payload, plant.dt)
    loop = ClosedLoop(plant, controller, reference)
    loop.reset(None, payload_kg=start_kg, seed=seed, payload_steps=changes)
    ends = [int(round(t / plant.dt)) for t in SCHEDULE_ENDS_S] + [loop.steps]
    for gains, end in zip(pieces, ends):
        controller.set_gains(a=gains.values["a"], c=gains.values["c"], w2=gains.values["w2"])
        loop.run(max(0, end - loop.k))
    trace = loop.trace()
    trace.clearance = clearance_along(task, trace, SKIP_CLEARANCE)
    return results_from_trace(task, trace, plant, controller, w1, "hindsight-schedule", payload, seed)


def best_schedule(
    task: Task,
    payload_kg: float,
    options: PlantOptions | None = None,
    budget_sim_s: float = BUDGET_SIM_S,
    seed: int = 0,
    workers: int = 2,
    constant_budget_sim_s: float = BUDGET_SIM_S,
) -> dict:
    """The best gain schedule over the start-up for this payload, started at the best constant set
    (`cached_best_constant` at `constant_budget_sim_s`); returns what `best_constant` returns, the gains per
    piece under "pieces"."""

    from ppc_gym.control.gain_sets import load_gain_set
    from ppc_gym.experiment import make_plant
    from ppc_gym.tuning.optuna_tuner import PPC_KEYS, gains_from_params, load_search_space
    from ppc_gym.tuning.tuners import HAND_GAINS, SEARCH_SPACES

    options = options or PlantOptions()
    constant = cached_best_constant(task, payload_kg, options, budget_sim_s=constant_budget_sim_s, seed=seed)
    space = load_search_space(SEARCH_SPACES.get(task.name, "ppc_default"))
    hand = load_gain_set(HAND_GAINS[task.name])
    n, count = task.n, len(SCHEDULE_ENDS_S) + 1
    t_u = float(hand.values.get("t_u", space.get("t_u", 0.1)))
    piece_bounds = np.log([space[k] for k in PPC_KEYS for _ in range(n)])
    bounds = np.tile(piece_bounds, (count, 1))
    piece = np.log([constant["gains"][k][j] for k in PPC_KEYS for j in range(n)])
    start = np.clip(np.tile(piece, count), bounds[:, 0], bounds[:, 1])
    size = len(piece)

    def pieces_of(x) -> list:
        return [
            gains_from_params(
                hand,
                {f"{k}_{j}": float(np.exp(x[p * size + i * n + j])) for i, k in enumerate(PPC_KEYS) for j in range(n)},
                n,
                t_u,
                "hindsight-schedule",
            )
            for p in range(count)
        ]

    plants = [make_plant(task, options, seed) for _ in range(workers)]  # one per thread: a run edits its model

    def evaluate(xs) -> list[dict]:
        def share(w: int) -> list[tuple[int, dict]]:
            return [
                (i, run_schedule(task, plants[w], pieces_of(xs[i]), payload_kg, seed))
                for i in range(w, len(xs), workers)
            ]

        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(workers) as pool:  # each run is its own: the order of the threads changes nothing
            done = dict(pair for part in pool.map(share, range(workers)) for pair in part)
        return [done[i] for i in range(len(xs))]

    # the constant set as a schedule is run first: the search never reports worse than it; restarts around the best
    best, spent, evaluations, restarts = _ipop(evaluate, start, bounds, budget_sim_s, seed, lambda r, x, rng: x)
    results = best["results"]
    pieces = pieces_of(best["x"])
    return {
        "worst": max(results["max_error_ratio"]),
        "score": best["score"],
        "constant_worst": constant["worst"],
        "saturated_fraction": max(results["saturation_fraction"]),
        "held": bool(max(results["max_error_ratio"]) < 1.0 and not results["halted"]),
        "ends_s": list(SCHEDULE_ENDS_S),
        "pieces": [{k: v for k, v in g.values.items() if k in PPC_KEYS} for g in pieces],
        "sim_s": spent,
        "evaluations": evaluations,
        "restarts": restarts,
        "converged": spent < budget_sim_s,
    }


def cache_key(
    task: Task,
    payload_kg: float,
    options: PlantOptions,
    budget_sim_s: float,
    seed: int,
    kind: str = "constant",
    constant_budget_sim_s: float = BUDGET_SIM_S,
) -> str:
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
    if kind == "schedule":  # the constant entries keep their keys
        blob["schedule"] = [SCHEDULE_FORMAT, list(SCHEDULE_ENDS_S), float(constant_budget_sim_s)]
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:20]


def cached_best_constant(task: Task, payload_kg: float, options: PlantOptions, **kwargs) -> dict:
    """best_constant, cached on disk under its key (see `_cached`)."""
    return _cached("constant", best_constant, task, payload_kg, options, **kwargs)


def cached_best_schedule(task: Task, payload_kg: float, options: PlantOptions, **kwargs) -> dict:
    """best_schedule, cached on disk under its key (see `_cached`)."""
    return _cached("schedule", best_schedule, task, payload_kg, options, **kwargs)


def _cached(kind: str, compute, task: Task, payload_kg: float, options: PlantOptions, **kwargs) -> dict:
    """compute(task, payload_kg, options, **kwargs), cached on disk under its key. The entry is computed and
    written (atomically) under a file lock of its own, so that processes asking for the same entry at once
    compute it once and the others read it, never a half-written or replaced one."""
    from filelock import FileLock

    from ppc_gym.planning.pipeline import cache_dir

    budget, seed = kwargs.get("budget_sim_s", BUDGET_SIM_S), kwargs.get("seed", 0)
    key = cache_key(task, payload_kg, options, budget, seed, kind, kwargs.get("constant_budget_sim_s", BUDGET_SIM_S))
    folder = "hindsight" if kind == "constant" else f"hindsight_{kind}"
    path = Path(cache_dir()) / folder / f"{key}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(f"{path}.lock"):
        if path.exists():
            try:
                return json.loads(path.read_text())
            except (OSError, ValueError):
                pass  # a damaged entry is recomputed
        row = compute(task, payload_kg, options, **kwargs)
        write_text(path, json.dumps(row, indent=2, default=float))
        return row


def hindsight_rows(task_name: str, payloads, conditions: dict[str, PlantOptions], kind: str = "constant") -> list[dict]:
    """One row per condition (name: plant options) x payload: the best constant gain set (kind "constant")
    or the best start-up schedule ("schedule") for that payload, known."""
    kinds = {"constant": cached_best_constant, "schedule": cached_best_schedule}
    if kind not in kinds:
        raise ValueError(f"kind must be one of {sorted(kinds)}, got {kind!r}")
    task = load_task(task_name)
    rows = []
    for variant, options in conditions.items():
        for payload in payloads:
            row = kinds[kind](task, float(payload), options)
            rows.append({"variant": variant, "payload_kg": float(payload), **row})
    return rows
