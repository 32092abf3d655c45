"""Gain sets: controller parameters stored as YAML files in tuning/gains/ (or any path)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ppc_gym.checks import number, vector
from ppc_gym.config import shipped_yaml
from ppc_gym.control import Controller, make_controller
from ppc_gym.data import data_dir

# Per-joint keys (lists, or a scalar for every joint) and scalar options of each controller.
SCHEMA = {
    "ppc": {"per_joint": ("w2", "a", "c"), "options": {"t_u": float}},
    "pid": {"per_joint": ("P", "I", "D"), "options": {"anti_windup": bool}},
    "funnel": {"per_joint": ("K_q", "K_y", "rho_q", "rho_y"),
               "optional_per_joint": ("rho_q_inf", "l_q", "halt_limit"), "options": {"scaled": bool}},
}
COMMON = ("controller", "description")
# How a set was found, kept with it (hand-tuned sets record their procedure and the runs it took).
PROVENANCE = {"procedure": str, "runs": int, "unsafe_runs": int, "bound_broken_runs": int}


@dataclass(frozen=True)
class GainSet:
    name: str
    controller: str
    values: dict  # key -> list/scalar/str as in the file
    description: str = ""
    path: str | None = None
    provenance: dict = field(default_factory=dict)


def list_gain_sets() -> list[str]:
    return sorted(p.stem for p in (data_dir("tuning") / "gains").glob("*.yaml"))


def load_gain_set(name_or_path: str | Path) -> GainSet:
    """Read and validate a gain set; errors name the file and the offending key."""
    path, raw = shipped_yaml("gains", name_or_path, "gain set")
    kind = raw.get("controller")
    if kind not in SCHEMA:
        raise ValueError(f"{path}: key 'controller' must be one of {sorted(SCHEMA)}, got {kind!r}")
    schema = SCHEMA[kind]
    allowed = set(COMMON) | set(PROVENANCE) | set(schema["per_joint"]) | set(schema.get("optional_per_joint", ())) | set(schema["options"])
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown} for controller {kind!r}; allowed: {sorted(allowed)}")
    missing = [k for k in schema["per_joint"] if k not in raw]
    if missing:
        raise ValueError(f"{path}: missing key(s) {missing} for controller {kind!r}")
    for key, typ in schema["options"].items():
        if key in raw and typ is float:  # t_u: true is no time (YAML booleans are ints in Python)
            try:
                number(raw[key], f"key {key!r}", low=0.0, low_open=True)
            except ValueError as exc:
                raise ValueError(f"{path}: {exc}") from None
        elif key in raw and not isinstance(raw[key], typ):
            raise ValueError(f"{path}: key {key!r} must be a {typ.__name__}, got {raw[key]!r}")
    for key, typ in PROVENANCE.items():
        if key in raw and (not isinstance(raw[key], typ) or isinstance(raw[key], bool)):
            raise ValueError(f"{path}: key {key!r} must be a {typ.__name__}, got {raw[key]!r}")
    values = {k: v for k, v in raw.items() if k not in COMMON and k not in PROVENANCE}
    return GainSet(name=path.stem, controller=kind, values=values, description=str(raw.get("description", "")),
                   path=str(path), provenance={k: raw[k] for k in PROVENANCE if k in raw})


def _per_joint_value(gains: GainSet, key: str, n: int, w1) -> np.ndarray:
    value = gains.values[key]
    if value == "w1":
        value = w1
    if np.ndim(value) == 1 and len(value) != n:
        raise ValueError(f"gain set {gains.name}: key {key!r} needs {n} entries (one per joint), got {len(value)}")
    try:
        return vector(value, f"key {key!r}", n, broadcast=True)
    except ValueError as exc:
        raise ValueError(f"gain set {gains.name}: {exc}") from None


def build_controller(gains: GainSet, n: int, w1, dt: float, effort_limit=None) -> Controller:
    """A controller of the set's kind for n joints; the PPC law gets the task's w1."""
    schema = SCHEMA[gains.controller]
    keys = list(schema["per_joint"]) + [k for k in schema.get("optional_per_joint", ()) if k in gains.values]
    params = {k: _per_joint_value(gains, k, n, w1) for k in keys}
    params.update({k: gains.values[k] for k in schema["options"] if k in gains.values})
    try:
        if gains.controller == "ppc":
            return make_controller("ppc", w1=np.asarray(w1, dtype=float), **params)
        if gains.controller == "pid":
            return make_controller("pid", dt=dt, tau_limit=effort_limit, **params)
        return make_controller("funnel", **params)
    except ValueError as exc:
        raise ValueError(f"gain set {gains.name}: {exc}") from None
