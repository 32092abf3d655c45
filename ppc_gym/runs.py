"""Run folders on disk: one run with its figures, a comparison of controllers x payloads with
summary.csv and overlay figures. The library behind `ppc-gym run / compare / sweep`, the tuners'
final evaluations and the tests (the CLI only parses flags and prints)."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

from ppc_gym.atomic import atomic_dir, atomic_write
from ppc_gym.experiment import resolve_gains, run_and_write
from ppc_gym.results import read_run
from ppc_gym.tasks import load_task

CSV_FIELDS = (
    "task",
    "controller",
    "payload_kg",
    "seed",
    "joint",
    "w1",
    "rmste",
    "max_abs_error",
    "max_error_ratio",
    "time_outside_bounds_s",
    "saturation_fraction",
    "collision",
    "min_clearance_m",
    "halted",
    "completed",
    "run_dir",
)


def run_one(task, controller, gains, payload, seed, out, figures=True, progress=True, options=None) -> dict:
    """One run folder (results.json, trace.npz, figures), written whole or not at all (`ppc-gym run`).

    Parameters
    ----------
    task : Task
        The task (`tasks.load_task`).
    controller : str or None
        ppc, pid, funnel: the task's default gain set for that controller (None: `gains` names it).
    gains : str or None
        A gain-set file or a shipped set's name.
    payload : float
        Payload at the hand, kg.
    seed : int
        Seed of the plant's noise.
    out : Path
        The run folder (replaced whole).
    figures : bool
        Also write the figures.
    progress : bool
        Show a progress bar.
    options : PlantOptions, optional
        The plant's fidelity (default: the ideal plant).

    Returns
    -------
    dict
        The run's results (docs/method.md's run format), as written to out/results.json.
    """
    gain_set = resolve_gains(task, controller, gains)
    label = controller if gains is None and controller in task.gains else gain_set.name
    with atomic_dir(out) as tmp:  # the folder appears complete, figures included, or not at all
        results = _run_into(task, gain_set, tmp, payload, seed, progress, label, options, figures)
    return results


def _run_into(task, gain_set, out, payload, seed, progress, label, options, figures) -> dict:
    from ppc_gym import plots

    results, trace = run_and_write(
        task, gain_set, out, payload_kg=payload, seed=seed, progress=progress, label=label, plant_options=options
    )
    if figures:
        arrays = trace.arrays()
        plots.errors_with_bounds([(results, arrays)], Path(out) / "errors.png")
        plots.reference_vs_actual(results, arrays, Path(out) / "tracking.png")
        if task.scene:  # the arm in the shelf (paper's Figure 10) and the hand path (6c)
            from ppc_gym.planning.figures import shelf_figures

            shelf_figures(task, out, run_q=trace.q)
    return results


def compare(
    task_name: str,
    controllers: list[str],
    payloads: list[float] | None,
    out: Path,
    seed: int = 0,
    figures: bool = True,
    extra_rows: list[tuple[dict, Path]] = (),
    options=None,
) -> list[dict]:
    """One run folder per controller x payload, summary.csv and overlay figures (`ppc-gym compare`, `sweep`).

    Parameters
    ----------
    task_name : str
        case1, case2, case3, an env id or a task YAML file.
    controllers : list of str
        ppc, pid, funnel, or gain-set files or names: one run folder per controller and payload.
    payloads : list of float or None
        Payloads, kg (None: the task's own).
    out : Path
        The folder of the run folders, summary.csv and the figures.
    seed : int
        Seed of the plant's noise.
    figures : bool
        Also write each run's and the overlay figures.
    extra_rows : list of (dict, Path)
        Results and run folders made elsewhere (e.g. an RL policy's episodes) that join the summary.
    options : PlantOptions, optional
        The plant's fidelity (default: the ideal plant).

    Returns
    -------
    list of dict
        Every run's results, `extra_rows`' included, in summary.csv's order.
    """
    from ppc_gym import progress

    task = load_task(task_name)
    payloads = [task.payload_kg] if not payloads else payloads
    for name in controllers:  # fail before any run when a name or a payload is wrong
        resolve_gains(task, name)
    for payload in payloads:
        task.payload(payload, "payload mass")
    drop_summary(out)  # a summary of earlier runs in `out` must not outlive them: see drop_summary
    rows = []
    jobs = [(c, p) for p in payloads for c in controllers]
    for name, payload in progress.bar(jobs, desc=f"compare {task.name}", unit="run"):
        run_dir = out / f"{Path(name).stem}_{payload:g}kg"
        results = run_one(task, name, None, payload, seed, run_dir, figures=False, progress=False, options=options)
        rows.append((results, run_dir))
    rows += list(extra_rows)
    drop_stale_runs(out, [d for _, d in rows])
    summarize(rows, out, task.name, figures)
    return [r for r, _ in rows]


def drop_stale_runs(out: Path, written) -> None:
    """Remove the run folders an earlier comparison left in `out` that this one did not write again
    (a comparison only reaches a folder with results through --overwrite, which replaces them whole):
    `out` then holds this comparison's runs alone, as its summary says."""
    keep = {Path(d).resolve() for d in written}
    for child in Path(out).iterdir():
        if child.is_dir() and (child / "results.json").is_file() and child.resolve() not in keep:
            shutil.rmtree(child)


def drop_summary(out: Path) -> None:
    """Remove what `summarize` wrote in `out` before (summary.csv, the overlay and sweep figures).
    A comparison writes over the run folders one at a time and its summary last: had the old summary
    stayed, an interrupted `compare --overwrite` would leave a summary.csv that describes run folders
    some of which it no longer matches. Without one, the folder reads as an interrupted comparison."""
    out = Path(out)
    for path in [out / "summary.csv", out / "payload_sweep.png", *out.glob("errors_*kg.png")]:
        path.unlink(missing_ok=True)


def summarize(rows: list[tuple[dict, Path]], out: Path, task_name: str, figures: bool = True) -> None:
    """summary.csv over the runs, overlay error figures per payload, and the sweep figure."""
    from ppc_gym import plots

    write_summary(rows, out / "summary.csv")
    if not figures:
        return
    payloads = sorted({r["payload_kg"] for r, _ in rows})
    for payload in payloads:
        runs = [read_run(d) for r, d in rows if r["payload_kg"] == payload]
        plots.errors_with_bounds(
            runs, out / f"errors_{payload:g}kg.png", title=f"{task_name}, payload {payload:g} kg: errors inside ±w1"
        )
    if len(payloads) > 2:
        plots.sweep_figure([r for r, _ in rows], out / "payload_sweep.png", rows[0][0]["joints"])


def write_summary(rows: list[tuple[dict, Path]], path: Path) -> Path:
    """summary.csv: one row per run and joint."""
    with atomic_write(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        writer.writeheader()
        for results, run_dir in rows:
            for j, joint in enumerate(results["joints"]):
                writer.writerow(
                    {
                        "task": results["task"],
                        "controller": results["controller"],
                        "payload_kg": results["payload_kg"],
                        "seed": results["seed"],
                        "joint": joint,
                        "w1": results["w1"][j],
                        "rmste": results["rmste"][j],
                        "max_abs_error": results["max_abs_error"][j],
                        "max_error_ratio": results["max_error_ratio"][j],
                        "time_outside_bounds_s": results["time_outside_bounds_s"][j],
                        "saturation_fraction": results["saturation_fraction"][j],
                        "collision": results["collision"],
                        "min_clearance_m": results["min_clearance_m"],
                        "halted": results["halted"],
                        "completed": results["completed"],
                        "run_dir": str(run_dir),
                    }
                )
    return path
