"""Gain sets: a controller's parameters stored as a YAML file, by name in tuning/gain_sets/ (the paper's
and the hand-found sets) or at any path, and the controller each one builds."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ppc_gym.config import shipped_yaml
from ppc_gym.control import CONTROLLERS, Controller
from ppc_gym.data import data_dir
from ppc_gym.settings import GainFile, SettingsError

GAIN_SETS_DIR = "gain_sets"  # the shipped sets: tuning/gain_sets/NAME.yaml


@dataclass(frozen=True)
class GainSet:
    name: str
    controller: str
    values: dict  # key -> list/scalar/str as in the file
    description: str = ""
    path: str | None = None
    provenance: dict = field(default_factory=dict)


def list_gain_sets() -> list[str]:
    return sorted(p.stem for p in (data_dir("tuning") / GAIN_SETS_DIR).glob("*.yaml"))


def load_gain_set(name_or_path: str | Path) -> GainSet:
    """Read and validate a gain set against its controller's schema; errors name the file and key."""
    path, raw = shipped_yaml(GAIN_SETS_DIR, name_or_path, "gain set")
    kind = raw.get("controller")
    if kind not in CONTROLLERS:
        raise SettingsError(str(path), "controller", f"one of {sorted(CONTROLLERS)}", kind)
    checked = CONTROLLERS[kind].Gains.from_dict(raw, str(path)).model_dump(exclude_unset=True)
    common = set(GainFile.model_fields)
    return GainSet(
        name=path.stem,
        controller=kind,
        values={k: v for k, v in checked.items() if k not in common},
        description=checked.get("description", ""),
        path=str(path),
        provenance={k: checked[k] for k in GainFile.PROVENANCE if k in checked},
    )


def build_controller(gains: GainSet, n: int, w1, dt: float, effort_limit=None) -> Controller:
    """A controller of the set's kind for n joints; a per-joint list must have n entries, and the
    value "w1" stands for the task's bounds."""
    source = gains.path or f"gain set {gains.name}"
    values = {}
    for key, value in gains.values.items():
        if isinstance(value, str) and value == "w1":
            value = np.asarray(w1, dtype=float)
        elif isinstance(value, (list, tuple, np.ndarray)):
            if len(value) != n:
                raise SettingsError(source, key, f"{n} entries (one per joint)", value)
            value = np.asarray(value, dtype=float)
        values[key] = value
    try:
        return CONTROLLERS[gains.controller].from_gains(
            values, n=n, w1=np.asarray(w1, dtype=float), dt=dt, effort_limit=effort_limit
        )
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
