"""Run a controller on a task and write the run folder: the one path behind `ppc-gym run`,
`ppc-gym compare` and every tuner's final evaluation."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from ppc_gym.plant import Plant
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.results import outcome, trace_metrics, write_run
from ppc_gym.rollout import Trace, rollout
from ppc_gym.tasks import Task
from ppc_gym.control.gain_sets import GainSet, build_controller, load_gain_set
from ppc_gym.settings import SettingsError


def resolve_gains(task: Task, controller: str | None = None, gains: str | Path | None = None) -> GainSet:
    """A gain set from a file/name, or the task's default set for controller (ppc, pid, funnel)."""
    if gains is not None:
        gain_set = load_gain_set(gains)
        if controller is not None and controller != gain_set.controller:
            raise ValueError(f"gain set {gain_set.name} is for controller {gain_set.controller!r}, not {controller!r}")
        return gain_set
    controller = controller or "ppc"
    if controller in task.gains:
        return load_gain_set(task.gains[controller])
    try:
        return load_gain_set(controller)  # a gain set's name used as controller name
    except FileNotFoundError:
        raise ValueError(
            f"task {task.name} has no default gains for {controller!r}; "
            f"choose one of {sorted(task.gains)} or give --gains FILE"
        ) from None


def make_plant(task: Task, options: PlantOptions | None = None, seed: int | None = None) -> Plant:
    return Plant(task.model, joints=task.joints, options=options, seed=seed)


def run(
    task: Task,
    gains: GainSet,
    payload_kg: float | None = None,
    seed: int = 0,
    plant_options: PlantOptions | None = None,
    progress: bool = False,
    clearance_every: int = 10,
    label: str | None = None,
) -> tuple[dict, Trace]:
    """Simulate one run of a gain set on a task.

    Parameters
    ----------
    task : Task
        The task (`tasks.load_task`): arm, reference, bounds w1, payload limit.
    gains : GainSet
        The controller and its gains (`control.gain_sets.load_gain_set`, `resolve_gains`).
    payload_kg : float, optional
        Payload at the hand, kg (default: the task's); checked against the task's `max_payload_kg`.
    seed : int
        Seed of the plant's noise (encoder noise, if `plant_options` has any).
    plant_options : PlantOptions, optional
        Command delay, encoder noise, model mismatches (default: the ideal plant).
    progress : bool
        Show a progress bar.
    clearance_every : int
        Control steps between two clearance measurements (a planned task's obstacles).
    label : str, optional
        The controller's name in the results (default: the gain set's name).

    Returns
    -------
    results : dict
        The run in docs/method.md's run format (per-joint RMSTE, max |e|/w1, ..., the outcome).
    trace : Trace
        Every control step's time, state, reference, errors and torques.
    """
    payload = task.payload_kg if payload_kg is None else float(payload_kg)
    return run_on_plant(
        task, make_plant(task, plant_options, seed), gains, payload, seed, progress, clearance_every, label
    )


def run_on_plant(
    task: Task,
    plant: Plant,
    gains: GainSet,
    payload_kg: float,
    seed: int = 0,
    progress: bool = False,
    clearance_every: int = 10,
    label: str | None = None,
) -> tuple[dict, Trace]:
    """`run` on a plant made by make_plant (reset here), so that batches reuse one plant."""
    payload = task.payload(payload_kg, "payload mass")
    reference = task.reference(plant.dt)
    w1 = task.checked_w1(plant)
    controller = build_controller(gains, plant.n, w1, plant.dt, effort_limit=plant.effort_limit)
    _check_t_u(controller, gains, float(reference.t[-1]))
    start_kg, changes = task.payload_schedule(payload, plant.dt)  # a pick task grasps and releases it
    trace = rollout(
        plant, controller, reference, payload_kg=start_kg, seed=seed, progress=progress, payload_steps=changes
    )
    trace.clearance = clearance_along(task, trace, clearance_every)
    results = results_from_trace(task, trace, plant, controller, w1, label or gains.name, payload, seed)
    results["gain_set"] = gains.name
    results["clearance_sample_s"] = clearance_every * plant.dt  # min_clearance_m is sampled this often
    return results, trace


def _check_t_u(controller, gains: GainSet, duration: float) -> None:
    """A t_u at or past the run's end leaves no step judged (the run would be "inside bounds" of nothing)."""
    t_u = controller.t_u
    if t_u is not None and t_u >= duration:
        raise SettingsError(
            gains.path or f"gain set {gains.name}",
            "t_u",
            f"a time (s) below the run's duration, {duration:g} s (no step after t_u would be judged)",
            t_u,
        )


def results_from_trace(
    task: Task,
    trace: Trace,
    plant: Plant,
    controller,
    w1,
    label: str,
    payload_kg: float,
    seed: int,
    duration_s: float | None = None,
) -> dict:
    """The results dict (docs/method.md, "The run format") for a finished trace (also used by the env-based tuners);
    `duration_s` is the reference's length when it differs from the task's (an env's cut one)."""
    duration = task.duration(plant.dt) if duration_s is None else float(duration_s)
    results = {
        "task": task.name,
        "env_id": task.id,
        "controller": label,
        "controller_kind": controller.name,
        "payload_kg": float(payload_kg),
        "seed": int(seed),
        "dt": plant.dt,
        "duration_requested_s": duration,
        "t_u": controller.t_u,
        "joints": task.labels,
        "w1": np.asarray(w1).tolist(),
        **trace_metrics(trace, w1, controller.t_u, duration),
        "domain_violation": trace.domain_violation.any(axis=0).tolist(),
        "params": {
            "controller": controller.params(),
            "plant": {
                **asdict(plant.options),
                "timestep_s": plant.physics_dt,
                "control_period_s": plant.dt,  # also the run's top-level dt; not stored a third time
                "substeps": plant.substeps,
                "model": task.model,
                "effort_limit": plant.effort_limit.tolist(),
                "armature": plant.model.dof_armature[plant.dof_adr].tolist(),
            },
        },
    }
    pick = task.pick_of(payload_kg, plant.dt)
    if pick is not None:  # the moments the payload was grasped and released (s)
        results["pick"] = pick.summary()
    results["outcome"] = outcome(results)
    return results


def clearance_along(task: Task, trace: Trace, every: int = 10) -> np.ndarray | None:
    """Arm-obstacle distance along the run (every `every` steps, NaN between), for scenes with obstacles."""
    if not task.scene:
        return None
    from ppc_gym.planning.collision import CollisionWorld

    world = CollisionWorld.from_task(task)
    clearance = np.full(trace.t.shape, np.nan)
    idx = np.arange(0, trace.t.size, every)
    clearance[idx] = world.min_distances(trace.q[idx])
    return clearance


def run_and_write(task: Task, gains: GainSet, out_dir: str | Path, **kwargs) -> tuple[dict, Trace]:
    results, trace = run(task, gains, **kwargs)
    write_run(out_dir, results, trace.arrays())
    return results, trace
