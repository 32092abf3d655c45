"""Tasks: the declarative definitions in envs/ (one YAML file per env id) turned into objects.

Data flows one way: scene -> plan -> bounds -> controller -> results. A `Task` is what its file
declares (model, joints, reference, error bounds w1, default gain sets); `Task.resolve(dt)` gives
the `ResolvedTask` at one control period: the reference and w1, planned and searched for a
planned task (ppc_gym.planning.pipeline). `ppc_gym.experiment` runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from ppc_gym.checks import number
from ppc_gym.config import read_yaml
from ppc_gym.data import data_dir
from ppc_gym.planning.pick import Pick, PickSettings, RoundTrip, moments, round_trip
from ppc_gym.planning.pipeline import plan_task
from ppc_gym.planning.settings import BoundsSettings, PlannerSettings, TrajectorySettings
from ppc_gym.planning.trajectory import Reference, from_arrays, sinusoid
from ppc_gym.settings import Described, NonNegative, PerJoint, Positive, PositivePerJoint, Settings, SettingsError

W1_MIN = 1e-6  # rad: a tighter error bound is no bound a simulation can keep (and (e/w1)^2 overflows)
CASES = {
    "case1": ("BaxterFreeSinePPC-v0", 0.0),
    "case2": ("BaxterShelfPPC-v0", 0.0),
    "case3": ("BaxterShelfPPC-v0", 1.8),
    "pick": ("BaxterShelfPickPPC-v0", 1.8),  # pick and place in the shelf (docs/pick.md)
    "pick_fast": ("BaxterShelfPickFastPPC-v0", 1.8),
}


@dataclass(frozen=True)
class Task:
    id: str
    model: str
    joints: list
    labels: list
    duration_s: float | None  # None: "auto", the planned reference's duration (see ResolvedTask)
    reference_spec: dict
    w1_spec: object  # list of floats, or "search" (Monte Carlo bounds from the scene)
    payload_kg: float = 0.0
    gains: dict = field(default_factory=dict)
    speed_limit: list | None = None
    description: str = ""
    case: str | None = None
    scene: str | None = None  # the MJCF scene a planned reference avoids (its model, else)
    start: list | None = None  # joint configuration where the planned path starts, rad
    goal: list | None = None  # ... and where it ends
    case_gains: dict = field(default_factory=dict)  # case -> {controller: gain set}, over `gains`
    max_payload_kg: float = math.inf  # the arm's rated payload (Baxter's is in its task files)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    bounds: BoundsSettings = field(default_factory=BoundsSettings)
    trajectory: TrajectorySettings = field(default_factory=TrajectorySettings)
    pick: PickSettings | None = None  # a pick task: a round trip, the payload grasped and released (docs/pick.md)
    # dt -> ResolvedTask: planning takes seconds, so a task resolves once per control period
    _resolved: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def name(self) -> str:
        return self.case or self.id

    @property
    def n(self) -> int:
        return len(self.joints)

    def payload(self, mass_kg, name: str = "payload_kg") -> float:
        """A payload mass this task's arm may carry, in [0, max_payload_kg] kg; a ValueError names `name`."""
        return number(
            mass_kg, f"{name} (kg, the task's max_payload_kg is {self.max_payload_kg:g})", 0.0, self.max_payload_kg
        )

    def resolve(self, dt: float = 1e-3) -> ResolvedTask:
        """The task at control period dt (planned and bounded once, then cached)."""
        if dt not in self._resolved:
            self._resolved[dt] = _resolve(self, dt)
        return self._resolved[dt]

    def reference(self, dt: float) -> Reference:
        return self.resolve(dt).reference

    def w1(self, dt: float = 1e-3) -> np.ndarray:
        return self.resolve(dt).w1

    def duration(self, dt: float = 1e-3) -> float:
        """The declared duration, or the planned reference's for duration_s 'auto'."""
        return self.resolve(dt).duration_s

    def planning_report(self, dt: float = 1e-3) -> dict | None:
        return self.resolve(dt).report

    def pick_of(self, mass_kg, dt: float = 1e-3) -> Pick | None:
        """A pick task's run at a payload mass: the moments it is grasped and released (None for a task
        whose payload stays on the hand for the whole run)."""
        if self.pick is None:
            return None
        return moments(self.pick, self.resolve(dt).trip, self.payload(mass_kg))

    def payload_schedule(self, mass_kg, dt: float = 1e-3) -> tuple[float, tuple]:
        """(the payload at the start of a run, the (control step, mass) changes during it) at a payload
        mass: the mass for the whole run, or for a pick task nothing at first, then the grasp and release."""
        pick = self.pick_of(mass_kg, dt)
        if pick is None:
            return self.payload(mass_kg), ()
        return 0.0, pick.payload_steps(dt)

    def checked_w1(self, plant) -> np.ndarray:
        """w1 at the plant's control period, each bound no wider than its joint's range (a wider one
        can never be broken: the run would judge nothing); the ValueError names the joint."""
        w1 = np.asarray(self.w1(plant.dt), dtype=float)
        limited = plant.model.jnt_limited[plant.joint_ids].astype(bool)
        span = plant.q_upper - plant.q_lower
        for j in np.flatnonzero(limited & (w1 > span)):
            raise ValueError(
                f"{self.name}: w1 must be at most each joint's range, got w1 {w1[j]:g} rad for joint "
                f"{plant.joint_names[j]!r} (range [{plant.q_lower[j]:g}, {plant.q_upper[j]:g}], {span[j]:g} rad)"
            )
        return w1


@dataclass(frozen=True)
class ResolvedTask:
    """A task at one control period: what planning (or the declared reference) produced."""

    task: Task
    dt: float
    reference: Reference
    w1: np.ndarray
    report: dict | None = None  # the planning report of a planned task
    trip: RoundTrip | None = None  # a pick task's round trip (its reference is trip.reference)

    @property
    def duration_s(self) -> float:
        return self.reference.duration if self.task.duration_s is None else self.task.duration_s


def _resolve(task: Task, dt: float) -> ResolvedTask:
    spec = task.reference_spec
    if spec["kind"] == "planned":
        plan = plan_task(task, dt)
        w1 = plan["w1"] if task.w1_spec == "search" else np.asarray(task.w1_spec, dtype=float)
        if task.pick is not None:  # out and back: the return's configurations are the path's own
            trip = round_trip(plan["reference"], task.pick.hold_s)
            return ResolvedTask(task, dt, trip.reference, w1, plan["report"], trip)
        return ResolvedTask(task, dt, plan["reference"], w1, plan["report"])
    if task.pick is not None:
        raise ValueError(f"task {task.id}: pick needs a planned reference (a path to go out and back along)")
    if task.w1_spec == "search":
        raise ValueError(f"task {task.id}: w1 'search' needs a planned reference (a scene to search in)")
    if spec["kind"] == "sinusoid":
        ref = sinusoid(spec["amplitude"], spec["period_s"], spec["offset"], task.duration_s, dt)
    else:
        ref = from_arrays(spec["t"], spec["q_d"], dt)
    return ResolvedTask(task, dt, ref, np.asarray(task.w1_spec, dtype=float))


# ----- the task file ------------------------------------------------------------------------------


class SinusoidReference(Settings):
    kind: Literal["sinusoid"]
    amplitude: PerJoint  # rad
    period_s: PositivePerJoint
    offset: PerJoint  # rad


class ArraysReference(Settings):
    kind: Literal["arrays"]
    t: list[float]  # s, strictly increasing
    q_d: list[list[float]]  # rad, one row per time, one column per joint


class PlannedReference(Settings):
    kind: Literal["planned"]  # scene, start, goal, planner, bounds, trajectory are keys of the task


class TaskFile(Settings):
    """A task file of envs/ (or the generic env's kwargs): the keys and their types."""

    id: str
    model: str  # MJCF file, in assets/ or a path
    joints: Annotated[list[str], Field(min_length=1)]
    labels: list[str] | None = None  # the joints' names in tables and figures
    duration_s: Positive | Literal["auto"]  # auto: the planned reference's duration
    reference: Annotated[SinusoidReference | ArraysReference | PlannedReference, Field(discriminator="kind")]
    w1: list[Annotated[float, Field(ge=W1_MIN)]] | Literal["search"]  # rad, per joint
    payload_kg: NonNegative = 0.0
    max_payload_kg: NonNegative | None = None  # the arm's rated payload; none: no limit but >= 0
    gains: dict[str, str] = {}  # controller -> gain set (name or file)
    gains_case1: dict[str, str] = {}  # per case (CASES) of this task, gain sets over `gains`
    gains_case2: dict[str, str] = {}
    gains_case3: dict[str, str] = {}
    speed_limit: list[Positive] | None = None  # rad/s per joint
    description: str = ""
    case: str | None = None
    scene: str | None = None  # MJCF file of the obstacles, for planning and clearance
    start: list[float] | None = None  # rad per joint, a planned reference's ends
    goal: list[float] | None = None
    planner: PlannerSettings = PlannerSettings()
    bounds: BoundsSettings = BoundsSettings()
    trajectory: TrajectorySettings = TrajectorySettings()
    pick: PickSettings | None = None  # pick and place: a round trip, the payload grasped and released


class GenericEnvFile(Settings):
    """The generic env's file in envs/ (`generic: true`): no task of its own, only gym.make's defaults."""

    id: str
    generic: Literal[True]
    description: str = ""
    kwargs: dict = {}  # keyword defaults of gym.make (the env checks them)


def env_file(path: Path) -> TaskFile | GenericEnvFile:
    """A file of envs/, checked: the generic env's, or a task's."""
    raw = read_yaml(path)
    if isinstance(raw, dict) and raw.get("generic"):
        return GenericEnvFile.from_dict(raw, str(path))
    return task_from_dict(raw, str(path))


def task_from_dict(raw: dict, source: str = "<dict>") -> Task:
    f = TaskFile.from_dict(raw, source)
    case_gains = {case: getattr(f, f"gains_{case}") for case in CASES if getattr(f, f"gains_{case}", None)}
    _check_shapes(f, source)
    payload_limit = math.inf if f.max_payload_kg is None else f.max_payload_kg
    if f.payload_kg > payload_limit:
        raise SettingsError(source, "payload_kg", f"a mass in [0, {payload_limit:g}] kg (max_payload_kg)", f.payload_kg)
    return Task(
        id=f.id,
        model=f.model,
        joints=list(f.joints),
        labels=list(f.labels or f.joints),
        duration_s=None if f.duration_s == "auto" else f.duration_s,
        reference_spec=f.reference.model_dump(),
        w1_spec=f.w1,
        payload_kg=f.payload_kg,
        gains=dict(f.gains),
        speed_limit=f.speed_limit,
        description=f.description,
        case=f.case,
        scene=f.scene,
        start=f.start,
        goal=f.goal,
        case_gains=case_gains,
        max_payload_kg=payload_limit,
        planner=f.planner,
        bounds=f.bounds,
        trajectory=f.trajectory,
        pick=f.pick,
    )


def _check_shapes(f: TaskFile, source: str) -> None:
    """What the types alone do not say: one entry per joint, times that increase, 'auto' and 'search'
    only where a reference is planned."""
    n = len(f.joints)
    per_joint = {
        "labels": f.labels,
        "w1": None if f.w1 == "search" else f.w1,
        "speed_limit": f.speed_limit,
        "start": f.start,
        "goal": f.goal,
    }
    ref = f.reference
    if ref.kind == "sinusoid":
        per_joint.update({f"reference.{k}": getattr(ref, k) for k in ("amplitude", "period_s", "offset")})
    for key, value in per_joint.items():
        if isinstance(value, list) and len(value) != n:
            raise SettingsError(source, key, f"{n} entries (one per joint: {list(f.joints)})", value)
    planned = ref.kind == "planned"
    if f.pick is not None and not planned:
        raise SettingsError(source, "pick", "no pick block (a pick needs reference kind 'planned')", "a pick block")
    if f.duration_s == "auto" and not planned:
        raise SettingsError(source, "duration_s", "a duration in s ('auto' needs reference kind 'planned')", "auto")
    if f.w1 == "search" and not planned:
        raise SettingsError(source, "w1", "a list of bounds ('search' needs reference kind 'planned')", "search")
    if planned:
        for key in ("scene", "start", "goal"):
            if getattr(f, key) is None:
                raise SettingsError(source, key, f"a value: a planned reference needs {key!r}", None)
    if ref.kind == "arrays":
        t = np.asarray(ref.t)
        if t.size < 2 or np.any(np.diff(t) <= 0):
            raise SettingsError(source, "reference.t", "at least 2 strictly increasing times", ref.t[:10])
        rows = sorted({len(row) for row in ref.q_d})
        if len(ref.q_d) != t.size or rows != [n]:
            raise SettingsError(
                source,
                "reference.q_d",
                f"{t.size} rows (one per time) of {n} entries (one per joint)",
                Described(f"{len(ref.q_d)} rows of {rows[0] if len(rows) == 1 else rows} entries"),
            )


def task_files() -> dict[str, Path]:
    return {p.stem: p for p in sorted(data_dir("envs").glob("*.yaml"))}


def load_task(name: str) -> Task:
    """A task by case name, env id, or path to a YAML file.

    Parameters
    ----------
    name : str
        case1, case2, case3 (and the other shipped names of envs/), an env id such as
        BaxterFreeSinePPC-v0, or a task YAML file (docs/envs.md).

    Returns
    -------
    Task
        The arm, reference, bounds w1, payload and its limit; a planned task's path is planned (cached).
    """
    payload = None
    if name in CASES:
        case = name
        name, payload = CASES[case]
    files = task_files()
    path = Path(name) if Path(name).suffix in (".yaml", ".yml") else files.get(name)
    if path is not None and not path.is_file():
        raise FileNotFoundError(f"task file {name!r} not found (a task is a case, an env id or a YAML file)")
    if path is None:
        raise ValueError(f"unknown task {name!r}; expected one of {sorted(CASES)} or {sorted(files)} or a YAML file")
    task = env_file(path)
    if isinstance(task, GenericEnvFile):
        raise ValueError(
            f"{task.id} is the generic env and has no task of its own: use "
            f"gym.make({task.id!r}, model_xml=..., reference=..., w1=...)"
        )
    if payload is not None:
        task = replace(task, payload_kg=payload, case=case)
    if task.case in task.case_gains:
        task = replace(task, gains={**task.gains, **task.case_gains[task.case]})
    return task
