"""The disk cache of limits: one entry per task, payload, plant and window, like the planning cache."""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import numpy as np

from ppc_gym.atomic import write_text
from ppc_gym.oracle.bounds import AFFINE_SAMPLES, AFFINE_SPEED, AFFINE_TOL
from ppc_gym.oracle.problem import Limit
from ppc_gym.oracle.solve import IPOPT_TOL, MAX_ITER, RANDOM_START_W1, SLP_MAX_ITER, SLP_RADIUS, SLP_TOL, WARM_MAX_ITER
from ppc_gym.planning.pipeline import cache_dir, scene_files
from ppc_gym.plant.sim import PlantOptions

ORACLE_FORMAT = 3  # bump when the computation changes, so that cached limits are recomputed


def cache_key(
    task,
    payload_kg: float | None,
    options: PlantOptions,
    t_u: float,
    t_end: float,
    q_d: np.ndarray,
    w1: np.ndarray,
    dt: float,
    multistart: bool = False,
    random_starts: int = 0,
) -> str:
    """A hash of everything the limit depends on: model file, joints, reference rows, w1, payload,
    plant options, window, solver settings and this module's format (payload None: the key of the
    group of entries that differ in payload alone, whose optima warm-start each other)."""
    blob = {
        "format": ORACLE_FORMAT,
        # the model and the files it includes (an edit of the arm that a shelf scene includes counts)
        "model_sha256": [hashlib.sha256(f.read_bytes()).hexdigest() for f in scene_files(task.model)],
        "joints": list(task.joints),
        "q_d_sha256": hashlib.sha256(np.ascontiguousarray(q_d).tobytes()).hexdigest(),
        "w1": np.asarray(w1, float).tolist(),
        "payload_kg": None if payload_kg is None else float(payload_kg),
        "options": _key_options(options),
        "multistart": bool(multistart),
        "t_u": float(t_u),
        "t_end": float(t_end),
        "dt": float(dt),
        "tol": [IPOPT_TOL, SLP_TOL, SLP_RADIUS],
        "iterations": [MAX_ITER, WARM_MAX_ITER, SLP_MAX_ITER],
        "affine_check": [AFFINE_SAMPLES, AFFINE_SPEED, AFFINE_TOL],
    }
    if random_starts:  # only then, so that the keys of entries made without random starts stay as they were
        blob["random_starts"] = [int(random_starts), RANDOM_START_W1]
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:20]


def _key_options(options: PlantOptions) -> dict:
    """The plant options as cache keys record them: options added later are left out at their
    defaults and a delay of 0 or 1 period reads as the flag it was, so that earlier keys stay valid."""
    later = {"damping": None, "frictionloss": None, "link_mass_scale": 1.0}
    blob = {k: v for k, v in asdict(options).items() if later.get(k, object()) != v}
    if blob["command_delay"] <= 1:
        blob["command_delay"] = bool(blob["command_delay"])
    return blob


def cache_path(task, key: str) -> Path:
    return cache_dir() / "oracle" / f"{task.id}_{key}.json"


def _cached(path: Path, key: str, compute: Callable[[], Limit], group: str | None = None) -> Limit:
    """The entry at path when it is whole and made for `key`, else computed and written atomically
    (under a lock, so that parallel callers compute it once), with its group key."""
    from filelock import FileLock

    path.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(f"{path}.lock"):
        found = _read_entry(path, key)
        if found is not None:
            return found
        limit = compute()
        entry = {"key": key, "group": group, "summary": limit.summary(), "tau_cmd": limit.tau_cmd.tolist()}
        write_text(path, json.dumps(entry, allow_nan=False))
        return limit


def _read_entry(path: Path, key: str) -> Limit | None:
    if not path.exists():
        return None
    try:
        entry = json.loads(path.read_text())
        if entry.get("key") != key:
            raise ValueError(f"made for inputs {entry.get('key')}, these are {key}")
        summary = dict(entry["summary"])
        summary.pop("gap")
        return Limit(**summary, tau_cmd=np.asarray(entry["tau_cmd"], float))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        warnings.warn(f"oracle cache entry {path} is unusable ({exc}); recomputing it", stacklevel=3)
        return None


def _nearest_cached(task, group: str, payload_kg: float) -> Limit | None:
    """The converged cache entry of the same group (task, plant options, window) nearest in payload."""
    best, distance = None, math.inf
    for path in cache_path(task, "*").parent.glob(f"{task.id}_*.json"):
        try:
            entry = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        summary = entry.get("summary", {})
        gap = abs(summary.get("payload_kg", math.inf) - payload_kg)
        if entry.get("group") == group and summary.get("converged") and 0 < gap < distance:
            found = _read_entry(path, entry.get("key"))
            best, distance = (found, gap) if found is not None else (best, distance)
    return best
