"""Many runs in one call: every gain set at every payload, on one plant per worker thread.

Tuners (Optuna's ask/tell batches), sweeps and comparisons evaluate many gain sets on the same
task; `evaluate_many` gives each the results dict `experiment.run` gives, without rebuilding the
model per run. The proposed PPC law runs in the compiled loop, which releases the GIL, so
`workers` threads step separate MjData in parallel (other laws run the Python loop, serialised).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

from ppc_gym.experiment import make_plant, run_on_plant
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.tasks import Task
from ppc_gym.control.gain_sets import GainSet


def evaluate_many(
    task: Task,
    gain_sets,
    payloads,
    plant_options: PlantOptions | None = None,
    seed: int = 0,
    *,
    traces: bool = False,
    workers: int = 1,
    clearance_every: int = 10,
) -> list[list[dict]]:
    """Many runs on threads: every gain set on every payload, the figures of `experiment.run` each.

    Parameters
    ----------
    task : Task
        The task (`tasks.load_task`).
    gain_sets : sequence of GainSet
        The gain sets run.
    payloads : sequence of float
        Payloads, kg.
    plant_options : PlantOptions, optional
        The plant's fidelity (default: the ideal plant).
    seed : int
        Seed of the plant's noise, the same for every run.
    traces : bool
        Also keep each run's Trace, under "trace".
    workers : int
        Threads (the compiled loop releases the GIL).
    clearance_every : int
        Control steps between two clearance measurements.

    Returns
    -------
    list of list of dict
        results[i][j]: the results dict of `experiment.run(task, gain_sets[i], payloads[j], seed,
        plant_options)`, the same numbers (tests/test_batch.py).
    """
    gain_sets, payloads = list(gain_sets), [float(p) for p in payloads]
    bad = [type(g).__name__ for g in gain_sets if not isinstance(g, GainSet)]
    if not gain_sets or bad:
        raise ValueError(f"gain_sets must be a non-empty sequence of GainSet, got {len(gain_sets)} entries {bad}")
    if not payloads:
        raise ValueError("payloads must be a non-empty sequence of masses in kg, got none")
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a whole number >= 1, got {workers}")
    payloads = [task.payload(p, "payloads entry") for p in payloads]
    probe = make_plant(task, plant_options, seed)
    task.reference(probe.dt), task.w1(probe.dt)  # plan once, before threads share the task

    def share(index: int) -> list[tuple[int, list[dict]]]:
        plant = probe if index == 0 else make_plant(task, plant_options, seed)  # set_payload edits the model
        out = []
        for i in range(index, len(gain_sets), workers):
            row = []
            for payload in payloads:
                results, trace = run_on_plant(task, plant, gain_sets[i], payload, seed, clearance_every=clearance_every)
                if traces:
                    results["trace"] = trace
                row.append(results)
            out.append((i, row))
        return out

    workers = min(int(workers), len(gain_sets))
    if workers == 1:
        parts = [share(0)]
    else:
        with ThreadPoolExecutor(workers) as pool:
            parts = list(pool.map(share, range(workers)))
    rows = dict(pair for part in parts for pair in part)
    return [rows[i] for i in range(len(gain_sets))]
