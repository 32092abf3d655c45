"""Tasks: the declarative definitions in envs/ (one YAML file per env id) turned into objects.

Data flows one way: scene -> plan -> bounds -> controller -> results. A task knows its model,
joints, reference, error bounds w1 and default gain sets; `ppc_gym.experiment` runs it.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ppc_gym.checks import number, vector
from ppc_gym.config import read_yaml
from ppc_gym.data import data_dir
from ppc_gym.planning.trajectory import Reference, from_arrays, sinusoid
from ppc_gym.plant.model import MAX_PAYLOAD_KG

W1_MIN = 1e-6  # rad: a tighter error bound is no bound a simulation can keep (and (e/w1)^2 overflows)
CASES = {"case1": ("BaxterFreeSinePPC-v0", 0.0), "case2": ("BaxterShelfPPC-v0", 0.0),
         "case3": ("BaxterShelfPPC-v0", 1.8)}


@dataclass(frozen=True)
class Task:
    id: str
    model: str
    joints: list
    labels: list
    duration_s: float | None  # None: "auto", the planned reference's duration (set once planned)
    reference_spec: dict
    w1_spec: object  # list of floats, or "search" (Monte Carlo bounds from the scene)
    payload_kg: float = 0.0
    gains: dict = field(default_factory=dict)
    speed_limit: list | None = None
    description: str = ""
    case: str | None = None
    extra: dict = field(default_factory=dict)  # planner / bounds / trajectory settings, start / goal
    case_gains: dict = field(default_factory=dict)  # case -> {controller: gain set}, over `gains`

    @property
    def name(self) -> str:
        return self.case or self.id

    @property
    def n(self) -> int:
        return len(self.joints)

    def reference(self, dt: float) -> Reference:
        return self._plan(dt)["reference"]

    def w1(self, dt: float = 1e-3) -> np.ndarray:
        if isinstance(self.w1_spec, str):
            return self._plan(dt)["w1"]
        return np.asarray(self.w1_spec, dtype=float)

    def planning_report(self, dt: float = 1e-3) -> dict | None:
        return self._plan(dt).get("report")

    def _plan(self, dt: float) -> dict:
        cache = self.__dict__.setdefault("_plans", {})
        if dt not in cache:
            cache[dt] = self._build(dt)
            if self.duration_s is None:  # "auto": the task lasts as long as its reference
                object.__setattr__(self, "duration_s", cache[dt]["reference"].duration)
        return cache[dt]

    def _build(self, dt: float) -> dict:
        spec = self.reference_spec
        kind = spec.get("kind")
        if kind == "sinusoid":
            if self.duration_s is None:
                raise ValueError(f"task {self.id}: duration_s 'auto' needs a planned reference")
            ref = sinusoid(spec["amplitude"], spec["period_s"], spec["offset"], self.duration_s, dt)
            return {"reference": ref}
        if kind == "arrays":
            return {"reference": from_arrays(spec["t"], spec["q_d"], dt)}
        if kind == "planned":
            from ppc_gym.planning.pipeline import plan_task

            return plan_task(self, dt)
        raise ValueError(f"task {self.id}: reference kind must be sinusoid, arrays or planned, got {kind!r}")



REQUIRED = ("id", "model", "joints", "duration_s", "reference", "w1")
KNOWN = set(REQUIRED) | {"labels", "payload_kg", "gains", "speed_limit", "description", "case",
                         "start", "goal", "planner", "bounds", "scene", "trajectory"}
CASE_GAINS = re.compile(r"gains_(case\d+)$")  # e.g. gains_case3: per-case gain sets over `gains`


def task_from_dict(raw: dict, source: str = "<dict>") -> Task:
    missing = [k for k in REQUIRED if k not in raw]
    if missing:
        raise ValueError(f"{source}: missing key(s) {missing}")
    unknown = sorted(k for k in set(raw) - KNOWN if not CASE_GAINS.match(k))
    if unknown:
        raise ValueError(f"{source}: unknown key(s) {unknown}; known: {sorted(KNOWN)}")
    joints = list(raw["joints"])
    labels = list(raw.get("labels", joints))
    if len(labels) != len(joints):
        raise ValueError(f"{source}: 'labels' has {len(labels)} entries, 'joints' {len(joints)}")
    w1 = raw["w1"]
    if not isinstance(w1, str):
        w1 = _checked(vector, source, w1, "'w1' (rad, one per joint)", len(joints), low=W1_MIN).tolist()
    elif w1 != "search":
        raise ValueError(f"{source}: 'w1' must be a list or 'search', got {w1!r}")
    extra = {k: raw[k] for k in ("start", "goal", "planner", "bounds", "scene", "trajectory") if k in raw}
    case_gains = {CASE_GAINS.match(k).group(1): dict(v) for k, v in raw.items() if CASE_GAINS.match(k)}
    if not isinstance(raw["reference"], dict):
        raise ValueError(f"{source}: 'reference' must be a mapping with a 'kind', got {raw['reference']!r}")
    duration = raw["duration_s"]
    if duration == "auto":
        if raw["reference"].get("kind") != "planned":
            raise ValueError(f"{source}: duration_s 'auto' needs reference kind 'planned'")
        duration = None
    else:
        duration = _checked(number, source, duration, "'duration_s' (s, or 'auto')", low=0.0, low_open=True)
    _check_reference(raw["reference"], len(joints), source)
    for key in ("start", "goal"):  # before any collision check: NaN in FCL is a segmentation fault
        if key in extra:
            extra[key] = _checked(vector, source, extra[key], f"{key!r} (rad, one per joint)", len(joints)).tolist()
    speed_limit = raw.get("speed_limit")
    if speed_limit is not None:
        speed_limit = _checked(vector, source, speed_limit, "'speed_limit' (rad/s, one per joint)", len(joints),
                               low=0.0, low_open=True).tolist()
    payload = _checked(number, source, raw.get("payload_kg", 0.0), "'payload_kg' (kg)", low=0.0, high=MAX_PAYLOAD_KG)
    return Task(id=raw["id"], model=raw["model"], joints=joints, labels=labels,
                duration_s=duration, reference_spec=dict(raw["reference"]), w1_spec=w1,
                payload_kg=payload, gains=dict(raw.get("gains", {})),
                speed_limit=speed_limit, description=raw.get("description", ""),
                case=raw.get("case"), extra=extra, case_gains=case_gains)


def _checked(check, source: str, value, name: str, *args, **kwargs):
    """check(value, name, ...), its error prefixed with the file or kwargs it came from."""
    try:
        return check(value, name, *args, **kwargs)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


def _check_reference(spec: dict, n: int, source: str) -> None:
    """The numbers of a sinusoid or arrays reference (a planned one is checked by the planner)."""
    kind = spec.get("kind")
    if kind == "sinusoid":
        for key in ("amplitude", "period_s", "offset"):
            if key not in spec:
                raise ValueError(f"{source}: a sinusoid reference needs {key!r}")
        _checked(vector, source, spec["amplitude"], "reference 'amplitude' (rad)", n, broadcast=True)
        _checked(vector, source, spec["period_s"], "reference 'period_s' (s)", n, low=0.0, low_open=True,
                 broadcast=True)
        _checked(vector, source, spec["offset"], "reference 'offset' (rad)", n, broadcast=True)
    elif kind == "arrays":
        t = _checked(vector, source, spec.get("t"), "reference 't' (s)")
        q_d = np.asarray(spec.get("q_d"), dtype=object)
        if q_d.ndim != 2 or q_d.shape != (t.size, n):
            raise ValueError(f"{source}: reference 'q_d' must have shape ({t.size}, {n}), got {q_d.shape}")
        for j in range(n):
            _checked(vector, source, q_d[:, j].tolist(), f"reference 'q_d' column {j} (rad)", t.size)
        if t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError(f"{source}: reference 't' must hold at least 2 strictly increasing times, "
                             f"got {t.tolist()[:10]}{'...' if t.size > 10 else ''}")
    elif kind != "planned":
        raise ValueError(f"{source}: reference kind must be sinusoid, arrays or planned, got {kind!r}")


def task_files() -> dict[str, Path]:
    return {p.stem: p for p in sorted(data_dir("envs").glob("*.yaml"))}


def load_task(name: str) -> Task:
    """A task by case name (case1..case3), env id, or path to a YAML file."""
    payload = None
    if name in CASES:
        name, payload = CASES[name]
        case = [k for k, v in CASES.items() if v == (name, payload)][0]
    files = task_files()
    path = Path(name) if Path(name).suffix in (".yaml", ".yml") else files.get(name)
    if path is None or not path.exists():
        raise ValueError(f"unknown task {name!r}; expected one of {sorted(CASES)} or {sorted(files)}")
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: a task file is a mapping")
    if raw.get("generic"):
        raise ValueError(f"{raw.get('id', name)} is the generic env and has no task of its own: use "
                         f"gym.make({raw.get('id', name)!r}, model_xml=..., reference=..., w1=...)")
    task = task_from_dict(raw, str(path))
    if payload is not None:
        task = replace(task, payload_kg=payload, case=case)
    if task.case in task.case_gains:
        task = replace(task, gains={**task.gains, **task.case_gains[task.case]})
    return task
