"""A search space of the PPC gains (tuning/search/*.yaml, read through the one settings layer) and the gain set
a trial's parameters make."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Annotated, Literal
import numpy as np
from pydantic import AfterValidator, Field
from ppc_gym.config import shipped_yaml
from ppc_gym.settings import NonNegative, Positive, Settings, SettingsError
from ppc_gym.tasks import Task
from ppc_gym.control.gain_sets import GainSet


PPC_KEYS = ("a", "c", "w2")


# What a trial's score measures before the safety penalty: "rmste" (mean RMSTE/w1, accuracy),
# "margin" (that plus the worst max |e|/w1 after t_u: distance from the bounds counts as much as
# accuracy, which keeps room for payloads the search never ran) or "worst" (the worst max |e|/w1 after
# t_u alone: the figure the tuner comparison judges).
OBJECTIVES = ("rmste", "margin", "worst")


def _low_high(bounds: list[float]) -> list[float]:
    if not bounds[0] < bounds[1]:
        raise ValueError("[low, high] with 0 < low < high")
    return bounds


GainRange = Annotated[list[Positive], Field(min_length=2, max_length=2), AfterValidator(_low_high)]


class SearchSpace(Settings):
    """A search-space file of tuning/search/: log-uniform ranges of the law's gains per joint (w1 is
    never searched: it is the safety bound from the geometry) and how a trial is scored."""

    controller: Literal["ppc"]
    base: str  # the gain set whose values seed the first trial (the paper's)
    t_u: Positive | None = None  # default: the base set's
    a: GainRange
    c: GainRange
    w2: GainRange
    payloads: Annotated[list[NonNegative], Field(min_length=1)]  # every trial runs these, heaviest first
    violation_penalty: NonNegative  # per unit of broken bound and per halt (see `score`)
    target_error_ratio: Annotated[float, Field(gt=0, le=1)] = 1.0  # feasible below this max |e|/w1
    objective: Literal[OBJECTIVES] = "rmste"
    saturation_weight: Annotated[float, Field(ge=0, lt=1e6)] = 0.0
    # feasible only while no joint's torque is saturated on more than this fraction of a run (None: no cap);
    # past it, `violation_penalty` per unit of excess fraction too
    max_saturation_fraction: Annotated[float, Field(gt=0, le=1)] | None = None


def load_search_space(name_or_path: str | Path = "ppc_default", task: Task | None = None) -> dict:
    """The space as a mapping (stored with the study, so that joining workers read the same); with a
    task, its payloads are checked against the task's max_payload_kg (the error names file and key)."""
    path, raw = shipped_yaml("search", name_or_path, "search space")
    space = SearchSpace.from_dict(raw, str(path)).model_dump(exclude_none=True)
    if task is not None:
        _check_payloads(task, space["payloads"], str(path))
    return space


def _check_payloads(task: Task, payloads, source: str) -> None:
    """Every payload one the task's arm may carry: a heavier one fails every trial, deep in a worker."""
    for i, p in enumerate(payloads):
        if not 0.0 <= p <= task.max_payload_kg:
            raise SettingsError(
                source, "payloads", f"masses in [0, {task.max_payload_kg:g}] kg (the task's max_payload_kg)", p, [i]
            )


def gains_from_params(base: GainSet, params: dict, n: int, t_u: float, name: str) -> GainSet:
    values = {k: [float(params[f"{k}_{j}"]) for j in range(n)] for k in PPC_KEYS}
    return replace(
        base,
        name=name,
        values={**base.values, **values, "t_u": float(t_u)},
        description=f"Tuned by Optuna from {base.name}",
        path=None,
    )


def paper_params(base: GainSet, space: dict, n: int) -> dict:
    """The base (paper's) gains as trial parameters, clipped into the search space."""
    return {f"{k}_{j}": float(np.clip(base.values[k][j], *space[k])) for k in PPC_KEYS for j in range(n)}
