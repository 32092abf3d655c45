"""The physical limit of a load step on a planned reference: the pick task's grasp and release.

`ppc_gym.oracle` bounds the start-up (the arm at rest at q_d(0) while the reference already moves). A
pick task adds two more moments where every controller may lag: the grasp, where a payload the robot's
gravity compensation does not know appears at the hand, and the release, where it goes. This module asks
the oracle's question of each: starting **on the reference** at the step (q_d and its discrete velocity;
with a command delay, the commands under way are those that held the reference at the old mass), what is
the smallest worst |e|/w1 over the window after the step (`window_s`, default 0.3 s) that any torque
sequence within the effort limits reaches, with the new mass from the step on? The same collocation
(exact discrete dynamics, mj_inverse), IPOPT from the reference itself and the SLP that certifies a
local optimum; the optimal commands are replayed through the project's Plant from that state, and the
replayed value is the reported upper bound. The lower bound is the oracle's: 0 on Baxter (nonlinear
dynamics, docs/oracle.md).

What it bounds: controllers that are on the reference when the load arrives. One that knew the moment
and the mass could lean into the load beforehand, which this window does not allow, so the value is the
limit of a controller surprised by the step, as every tuner here is (the mass and the moment are never
observed). Results are cached under `$PPC_GYM_CACHE/oracle/` per task, mass, event, plant and window.
"""

from __future__ import annotations

import copy
import hashlib
import json
import time
from dataclasses import asdict, replace
from pathlib import Path

import mujoco
import numpy as np

from ppc_gym.oracle import IPOPT_TOL, StartupProblem, _optimise, lower_bound
from ppc_gym.plant.sim import Plant, PlantOptions

WINDOW_S = 0.3  # s judged after the step
PICK_ORACLE_FORMAT = 1  # bump when the computation changes, so that cached limits are recomputed
EVENTS = ("grasp", "release")


class LoadStepProblem(StartupProblem):
    """StartupProblem on the window after a payload step: x_0 = 0 and q_{-1} the reference one step
    before (the arm moves with the reference), every step after the step judged; with a command delay,
    the first `delay` applied torques are fixed to the commands under way (`tau_under_way`)."""

    def __init__(self, plant: Plant, t, q_d, w1, window_s: float, q_before, tau_under_way):
        super().__init__(plant, t, q_d, w1, 0.0, window_s)
        self.q_before = np.asarray(q_before, float)
        self.tau_under_way = np.asarray(tau_under_way, float).reshape(self.delay, self.n)

    def positions(self, x: np.ndarray) -> np.ndarray:
        q = self.q_d[1:] + self.w1 * np.reshape(x, (self.N, self.n))
        return np.vstack([self.q_before[None], self.q_d[:1], q])

    def torque_box(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = super().torque_box()
        fixed = (self.tau_under_way / self.tau_max).ravel()
        lo[: fixed.size] = hi[: fixed.size] = fixed
        return lo, hi


def _check(event: str, window_s: float) -> None:
    if event not in EVENTS:
        raise ValueError(f"event must be one of {list(EVENTS)}, got {event!r}")
    if not (np.isfinite(window_s) and 0.0 < window_s <= 2.0):
        raise ValueError(f"window_s must be a time in (0, 2] s after the step, got {window_s!r}")


def _inverse_on_reference(model, plant: Plant, q: np.ndarray, k: int, dt: float) -> np.ndarray:
    """The torque that moves the arm along the reference rows q at step k (discrete dynamics)."""
    model = copy.deepcopy(model)
    model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_INVDISCRETE
    data = mujoco.MjData(model)
    data.qpos[plant.qpos_adr] = q[k]
    data.qvel[plant.dof_adr] = (q[k] - q[k - 1]) / dt
    data.qacc[plant.dof_adr] = (q[k + 1] - 2.0 * q[k] + q[k - 1]) / dt**2
    mujoco.mj_inverse(model, data)
    return data.qfrc_inverse[plant.dof_adr].copy()


def reference_effort(task, mass_kg: float, options: PlantOptions | None = None) -> np.ndarray:
    """Per joint, the largest |torque| / effort limit that keeps the arm exactly on a pick's reference for
    the whole run, the payload grasped and released at its moments (the discrete inverse dynamics at every
    step): below 1, exact tracking is within the actuators everywhere but at the steps themselves."""
    from ppc_gym.experiment import make_plant
    from ppc_gym.plant.model import set_payload

    plant = make_plant(task, replace(options or PlantOptions(), q_noise_std=0.0, dq_noise_std=0.0))
    dt, q = plant.dt, task.reference(plant.dt).q
    start_kg, changes = task.payload_schedule(mass_kg, dt)
    model = copy.deepcopy(plant.model)
    model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_INVDISCRETE
    data, scratch = mujoco.MjData(model), mujoco.MjData(model)
    set_payload(model, scratch, start_kg)
    pending, worst = list(changes), np.zeros(plant.n)
    for k in range(1, q.shape[0] - 1):
        while pending and pending[0][0] <= k:
            set_payload(model, scratch, pending.pop(0)[1])
        data.qpos[plant.qpos_adr] = q[k]
        data.qvel[plant.dof_adr] = (q[k] - q[k - 1]) / dt
        data.qacc[plant.dof_adr] = (q[k + 1] - 2.0 * q[k] + q[k - 1]) / dt**2
        mujoco.mj_inverse(model, data)
        worst = np.maximum(worst, np.abs(data.qfrc_inverse[plant.dof_adr]) / plant.effort_limit)
    return worst


def _step_of(task, mass_kg: float, event: str, dt: float) -> tuple[int, float, float]:
    """(control step of the event, mass before it, mass after it)."""
    pick = task.pick_of(mass_kg, dt)
    (k_grasp, m), (k_release, _) = pick.payload_steps(dt)
    return (k_grasp, 0.0, m) if event == "grasp" else (k_release, m, 0.0)


def load_step_limit(task, mass_kg: float, event: str, options: PlantOptions | None = None, window_s=WINDOW_S):
    """The bracketed limit of one load step (a dict: upper, lower, solver value, convergence, the step's
    time, per-joint upper bounds); see the module's docstring."""
    from ppc_gym.experiment import make_plant

    _check(event, window_s)
    options = replace(options or PlantOptions(), q_noise_std=0.0, dq_noise_std=0.0)
    plant = make_plant(task, options)
    dt, ref, w1 = plant.dt, task.reference(plant.dt), task.w1(plant.dt)
    k, before, after = _step_of(task, mass_kg, event, dt)
    steps = int(round(window_s / dt))
    if k < 1 or k + steps + 1 >= ref.steps:
        raise ValueError(f"the {event} at step {k} leaves no {window_s:g} s window within the reference")
    plant.reset(ref.q[0], payload_kg=before)
    old = copy.deepcopy(plant.model)  # the mass before the step, for the commands under way
    delay = plant.options.command_delay
    under_way = [_inverse_on_reference(old, plant, ref.q, k + i, dt) for i in range(delay)]
    plant.reset(ref.q[k], payload_kg=after)
    window = slice(k, k + steps + 1)
    problem = LoadStepProblem(plant, ref.t[window] - ref.t[k], ref.q[window], w1, window_s, ref.q[k - 1], under_way)
    start = time.perf_counter()
    best = _optimise(problem, IPOPT_TOL, np.zeros(problem.nx), start="on the reference", cold=True)
    commands = problem.commands(problem.torques(best["x"]))
    replayed = np.abs(_replay(task, options, ref.q, k, after, under_way, commands, w1)[1:]).max(axis=0)
    lower, method = lower_bound(problem, best["x"])
    return {
        "event": event,
        "mass_kg": float(mass_kg),
        "step_s": float(ref.t[k]),
        "window_s": [float(ref.t[k]), float(ref.t[k]) + window_s],
        "upper": float(replayed.max()),
        "lower": float(lower),
        "lower_method": method,
        "solver_value": float(best["chi"]),
        "converged": bool(best["converged"]),
        "status": best["summary"],
        "upper_per_joint": replayed.tolist(),
        "wall_s": time.perf_counter() - start,
    }


def _replay(task, options, q_ref, k, mass_kg, under_way, commands, w1) -> np.ndarray:
    """(steps + 1, n) signed e/w1 when the commands run from the reference's state at step k."""
    from ppc_gym.experiment import make_plant

    plant = make_plant(task, options)
    plant.reset(q_ref[k], payload_kg=mass_kg)
    plant.data.qvel[plant.dof_adr] = (q_ref[k] - q_ref[k - 1]) / plant.dt
    mujoco.mj_forward(plant.model, plant.data)
    if plant.options.command_delay:
        plant._tau_prev[:] = np.clip(under_way, -plant.effort_limit, plant.effort_limit)
    q = [plant.data.qpos[plant.qpos_adr].copy()]
    for cmd in commands:
        plant.step(cmd)
        q.append(plant.data.qpos[plant.qpos_adr].copy())
    return (np.asarray(q) - q_ref[k : k + len(q)]) / w1


def _oracle_dir() -> Path:
    """Where the load-step limits are kept: the oracle's folder of the planning cache."""
    from ppc_gym.planning.pipeline import cache_dir

    return cache_dir() / "oracle"


def cached_load_step_limit(task, mass_kg: float, event: str, options: PlantOptions | None = None, window_s=WINDOW_S):
    """load_step_limit, kept on disk under $PPC_GYM_CACHE/oracle/ (the key: the task's reference, w1 and
    pick, the mass, the event, the plant options and the window)."""
    options = replace(options or PlantOptions(), q_noise_std=0.0, dq_noise_std=0.0)
    ref, w1 = task.reference(1e-3), task.w1(1e-3)
    h = hashlib.sha256()
    for part in (ref.q, w1):
        h.update(np.ascontiguousarray(part).tobytes())
    h.update(json.dumps([PICK_ORACLE_FORMAT, task.id, task.model, float(mass_kg), event, window_s]).encode())
    h.update(json.dumps(asdict(options), sort_keys=True, default=str).encode())
    h.update(json.dumps(task.pick.model_dump(), sort_keys=True).encode())
    path = _oracle_dir() / f"{task.id}_{event}_{h.hexdigest()[:20]}.json"
    if path.exists():
        return json.loads(path.read_text())
    result = load_step_limit(task, mass_kg, event, options, window_s)
    from ppc_gym.atomic import write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps(result, indent=2))
    return result


def limit_rows(task_name: str, payloads, conditions: dict, window_s: float = WINDOW_S) -> list[dict]:
    """The comparison's limit rows for a pick task (as ppc_gym.oracle.limit_rows gives them), one per plant
    variant x mass (`conditions`: variant name -> PlantOptions): the worse of the grasp's and the release's
    load-step limits (the start from rest at q_d(0), where the planned reference is at rest too, costs
    nothing: the arm is on it)."""
    from ppc_gym.tasks import load_task

    task = load_task(task_name)
    if task.pick is None:
        raise ValueError(f"task {task_name!r} has no pick block: its limit is ppc_gym.oracle's start-up limit")
    rows = []
    for variant, options in conditions.items():
        for mass in payloads:
            steps = [cached_load_step_limit(task, mass, e, options, window_s) for e in EVENTS]
            worst = max(steps, key=lambda s: s["upper"])
            rows.append(
                {
                    "tuner": "limit",
                    "variant": variant,
                    "payload_kg": float(mass),
                    "worst_error_ratio": worst["upper"],
                    "lower": max(s["lower"] for s in steps),
                    "upper": worst["upper"],
                    "gap": worst["upper"] - max(s["lower"] for s in steps),
                    "converged": all(s["converged"] for s in steps),
                    "window_s": [0.0, window_s],  # after each step
                    "noise_ignored": False,
                    "steps": steps,
                }
            )
    return rows
