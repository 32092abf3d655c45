"""Scene -> plan -> trajectory -> bounds for a task with `reference: {kind: planned}` (docs/method.md, "The pipeline").

`plan_task(task, dt)` returns {"reference": Reference, "w1": array, "report": dict} and caches
it on disk (npz + json) under ~/.cache/ppc_gym or $PPC_GYM_CACHE, keyed by a hash of everything
that decides the result: scene files, joints, start/goal, planner/bounds/trajectory settings,
speed limits, dt. The same inputs give the same result, bit for bit, on an idle or a busy machine:
OMPL and numpy are seeded, the planner and the bound search stop on counts, never on the clock, and
no wall-clock figure enters an entry. The first build of a key records a digest of its result
(`<entry>.digest`); a later rebuild of that key that gives anything else is refused
(`CacheMismatch`), since an entry must be a function of its key.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import warnings
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ppc_gym._version import __version__
from ppc_gym.data import data_file
from ppc_gym.planning.settings import TrajectorySettings
from ppc_gym.planning.trajectory import Reference, time_parameterise

CACHE_VERSION = 3  # bump when the pipeline's algorithm changes what it returns


def cache_dir() -> Path:
    return Path(os.environ.get("PPC_GYM_CACHE") or Path.home() / ".cache" / "ppc_gym")


def scene_files(scene: str | Path) -> list[Path]:
    """The scene file and every file it includes (recursively): all of them decide the geometry."""
    root = data_file("assets", scene)
    files, todo = [], [root]
    while todo:
        f = todo.pop()
        if f in files:
            continue
        files.append(f)
        for inc in re.findall(r'<include\s+file="([^"]+)"', f.read_text()):
            todo.append((f.parent / inc).resolve())
    return files


def _speed_limit(task) -> np.ndarray:
    if task.speed_limit is None:
        raise ValueError(f"task {task.id}: a planned reference needs 'speed_limit' (rad/s per joint)")
    v = np.asarray(task.speed_limit, dtype=float)
    if v.shape != (task.n,):
        raise ValueError(f"task {task.id}: speed_limit needs {task.n} entries, got {v.tolist()}")
    return v


def cache_key(task, dt: float) -> str:
    planner, bounds, traj = task.planner, task.bounds, task.trajectory
    blob = {
        "version": CACHE_VERSION,
        "scene": [hashlib.sha256(f.read_bytes()).hexdigest() for f in scene_files(task.scene)],
        "joints": list(task.joints),
        "start": np.asarray(task.start, float).tolist(),
        "goal": np.asarray(task.goal, float).tolist(),
        "planner": _planner_key(planner),
        "bounds": bounds.model_dump(),
        "trajectory": traj.model_dump(),
        "speed_limit": _speed_limit(task).tolist(),
        "dt": float(dt),
    }
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:20]


def _planner_key(planner) -> dict:
    """The planner settings in the key; the default FCL world is left out so that the keys (and
    the cached results) of entries made before the setting existed stay valid."""
    key = planner.model_dump()
    if key.get("collision") == "fcl":
        del key["collision"]
    return key


class CacheWarning(UserWarning):
    """A planning cache entry was corrupt, stale or tampered with, and is being rebuilt."""


class CacheMismatch(RuntimeError):
    """A rebuilt planning result differs from the one its cache key recorded: refused, not stored."""


def plan_task(task, dt: float, use_cache: bool = True) -> dict:
    """Plan, parameterise and bound a task (cached on disk). Parallel workers plan a task once:
    the first holds the entry's lock while it plans, the others wait and then read its entry."""
    from filelock import FileLock

    key = cache_key(task, dt)
    if task.bounds.samples is None:  # a wall-time Monte Carlo budget: the result depends on the machine
        if use_cache:
            warnings.warn(
                f"task {task.id}: bounds.samples is None (a wall-time budget of bounds.time_s), so the "
                "bounds depend on the machine's speed and load: planned afresh, not cached",
                CacheWarning,
                stacklevel=2,
            )
        return compute(task, dt)
    if not use_cache:
        return compute(task, dt)
    path = cache_dir() / f"{task.id}_{key}"
    path.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(f"{path}.lock"):
        cached = _load(path, key)
        if cached is not None and not _matches_digest(path, key, cached):
            warnings.warn(
                f"planning cache entry {path.with_suffix('.json')} / {path.name}.npz does not match the digest "
                f"its key recorded in {_digest_file(path).name}; rebuilding it",
                CacheWarning,
                stacklevel=2,
            )
            cached = None
        if cached is None:
            cached = compute(task, dt)
            _check_digest(path, key, cached)  # before anything is written: a refused result leaves no entry
            _save(path, key, cached)
            _record_digest(path, key, cached)
    return cached


def result_digest(result: dict) -> str:
    """sha256 of what a planning result is: the reference's t, q, dq, w1 (dtype, shape and bytes)
    and its report (canonical JSON)."""
    h = hashlib.sha256()
    ref = result["reference"]
    for name, a in (("t", ref.t), ("q", ref.q), ("dq", ref.dq), ("w1", result["w1"])):
        a = np.ascontiguousarray(a)
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    h.update(json.dumps(result["report"], sort_keys=True, allow_nan=False).encode())
    return h.hexdigest()


def _digest_file(path: Path) -> Path:
    return path.with_name(path.name + ".digest")


def _promised(path: Path, key: str) -> dict | None:
    """The digest record of this key made by this package, or None (none yet, or unreadable)."""
    try:
        promised = json.loads(_digest_file(path).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(promised, dict) or promised.get("key") != key or promised.get("package_version") != __version__:
        return None
    return promised


def _matches_digest(path: Path, key: str, result: dict) -> bool:
    promised = _promised(path, key)
    return promised is None or promised.get("result_sha256") == result_digest(result)


def _check_digest(path: Path, key: str, result: dict) -> None:
    """Refuse a rebuilt result that differs from the one first built under this key (same package)."""
    promised, ledger = _promised(path, key), _digest_file(path)
    if promised is None:
        return
    got = result_digest(result)
    if promised.get("result_sha256") != got:
        raise CacheMismatch(
            f"planning cache: the rebuilt result for {path.name} (digest {got[:16]}) differs from the one "
            f"first built for these inputs (digest {str(promised.get('result_sha256'))[:16]}, recorded in "
            f"{ledger}); an entry must be a function of its key, so it is not stored. Something outside the "
            "key changed the result (the machine's libraries, a numerical difference); delete the .digest "
            "file to accept the new result"
        )


def _record_digest(path: Path, key: str, result: dict) -> None:
    from ppc_gym.atomic import write_text

    if _promised(path, key) is not None:
        return  # checked by _check_digest: the promise stands
    record = {"key": key, "package_version": __version__, "result_sha256": result_digest(result)}
    write_text(_digest_file(path), json.dumps(record, indent=1))


def compute(task, dt: float) -> dict:
    from ppc_gym import progress
    from ppc_gym.planning.bounds import certify_tube, search_bounds
    from ppc_gym.planning.mj_collision import NO_OBSTACLES_NOTE, collision_world
    from ppc_gym.planning.planner import plan_reproducibly

    planner_s, bounds_s, traj_s = task.planner, task.bounds, task.trajectory
    world = collision_world(planner_s.collision, task.scene, task.joints)
    # the first use of a task takes tens of seconds; later ones read the cache
    stages = progress.bar(total=4, desc=f"planning {task.id} (cached afterwards)", unit="stage")
    stages.set_postfix_str("OMPL")
    plan = plan_reproducibly(task.scene, task.joints, task.start, task.goal, planner_s)
    stages.update()
    stages.set_postfix_str("trajectory")
    reference, waypoints, traj_clearance = certified_reference(
        world, plan.path, _speed_limit(task) * traj_s.speed_scale, traj_s, planner_s.margin, dt
    )
    stages.update()
    stages.set_postfix_str("Monte Carlo bounds")
    cache_q, cache_d = plan.cache.arrays()
    w_search, searches = search_bounds(world, cache_q, cache_d, plan.path, bounds_s)
    stages.update()
    stages.set_postfix_str("tube certificate")
    rng = np.random.default_rng(bounds_s.seed + 1000)
    cert = certify_tube(world, reference.q, w_search, bounds_s, rng)
    stages.update()
    stages.close()
    w1 = cert.w if bounds_s.certify_shrink else w_search
    report = {
        "planner": {
            **planner_s.model_dump(),
            "states_checked": len(plan.cache),
            "raw_waypoints": plan.raw_waypoints,
            "waypoints": plan.path.tolist(),
            "path_min_clearance_m": plan.path_clearance(world),
        },
        "trajectory": {
            **traj_s.model_dump(),
            "duration_s": reference.duration,
            "spline_waypoints": len(waypoints),
            "min_clearance_m": traj_clearance,
            "max_abs_dq": np.abs(reference.dq).max(axis=0).tolist(),
        },
        "bounds": {
            **bounds_s.model_dump(),
            "w_search": w_search.tolist(),
            "w1": w1.tolist(),
            "configurations": [_search_report(b) for b in searches],
            "certificate": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(cert).items()},
        },
        "q_c": searches[0].q_c.tolist(),
        "clearance": searches[0].clearance,
        "e_m": searches[0].e_m.tolist(),
        "samples": int(sum(b.samples for b in searches)),
        "rejections": int(sum(b.rejections for b in searches)),
    }
    if not world.obstacle_names:  # every clearance is inf, which JSON has no number for: None, and why
        report = {**_finite_or_none(report), "note": NO_OBSTACLES_NOTE}
    # wall-clock figures: returned, never cached (they depend on the machine's load)
    timing = {"planning_s": plan.planning_time_s, "bounds_s": [b.elapsed_s for b in searches]}
    return {"reference": reference, "w1": w1, "report": report, "timing": timing}


def _finite_or_none(value):
    """The report with every non-finite number replaced by None."""
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _search_report(b) -> dict:
    return {
        "q_c": b.q_c.tolist(),
        "clearance": b.clearance,
        "e_m": b.e_m.tolist(),
        "w": b.w.tolist(),
        "samples": b.samples,
        "rejections": b.rejections,
        "history": [[n, w] for _, n, w in b.history],  # (samples so far, w); the times are not kept
    }


def certified_reference(world, path, speed_limit, s: TrajectorySettings, planner_margin: float, dt: float):
    """A time-parameterised spline through the path whose samples keep the clearance
    `check_margin`: the spline may cut corners of the checked polyline, so where it comes too
    close, the polyline is densified (more knots pull the spline onto it) and refitted."""
    from ppc_gym.planning.planner import interpolate

    margin = planner_margin / 2 if s.check_margin is None else s.check_margin
    waypoints = np.asarray(path, float)
    for _ in range(s.max_refinements + 1):
        ref = time_parameterise(waypoints, speed_limit, s.accel_limit, dt, hold_s=s.hold_s)
        stride = max(1, int(round(0.01 / dt)))  # check q_d every 10 ms
        clearance = float(world.min_distances(ref.q[::stride]).min())
        if clearance >= margin:
            return ref, waypoints, clearance
        step = np.abs(np.diff(waypoints, axis=0)).max() / 2
        waypoints = interpolate(waypoints, step)
    raise RuntimeError(
        f"the time-parameterised path keeps only {clearance:.4f} m clearance (< {margin} m) "
        f"after {s.max_refinements} refinements"
    )


def _entry_meta(key: str, npz_bytes: bytes, report: dict) -> dict:
    """What made an entry and checksums of both of its files' contents."""
    return {
        "format": CACHE_VERSION,
        "key": key,
        "package_version": __version__,
        "npz_sha256": hashlib.sha256(npz_bytes).hexdigest(),
        "report_sha256": _report_sha(report),
    }


def _report_sha(report) -> str:
    return hashlib.sha256(json.dumps(report, sort_keys=True, allow_nan=False).encode()).hexdigest()


def _save(path: Path, key: str, result: dict) -> None:
    """trace arrays (.npz), then the report with what made it (.json) last, each atomically."""
    from ppc_gym.atomic import atomic_write, write_text

    ref = result["reference"]
    buffer = io.BytesIO()
    np.savez_compressed(buffer, t=ref.t, q=ref.q, dq=ref.dq, w1=result["w1"])
    with atomic_write(path.with_suffix(".npz"), "wb") as fh:
        fh.write(buffer.getvalue())
    entry = {**_entry_meta(key, buffer.getvalue(), result["report"]), "report": result["report"]}
    write_text(path.with_suffix(".json"), json.dumps(entry, indent=1, allow_nan=False))


def _load(path: Path, key: str) -> dict | None:
    """The entry at path, or None when there is none or it cannot be trusted (then a CacheWarning
    names the files and why, and the caller rebuilds it)."""
    npz, js = path.with_suffix(".npz"), path.with_suffix(".json")
    if not (npz.exists() or js.exists()):
        return None
    try:
        return _read_entry(npz, js, key)
    except _BadEntry as exc:
        warnings.warn(f"planning cache entry {js} / {npz.name} is {exc}; rebuilding it", CacheWarning, stacklevel=3)
        return None


class _BadEntry(Exception):
    pass


def _read_entry(npz: Path, js: Path, key: str) -> dict:
    for part in (npz, js):
        if part.is_dir():  # an empty one is removed and the entry rebuilt; one with files in it is the user's
            try:
                part.rmdir()
            except OSError:
                raise ValueError(
                    f"planning cache entry {part} is a folder with files in it, not a cache file: move it "
                    "away (or set PPC_GYM_CACHE to another cache folder)"
                ) from None
            raise _BadEntry(f"damaged ({part.name} was a folder, an empty one, now removed)")
    try:
        entry = json.loads(js.read_text())
        blob = npz.read_bytes()
    except FileNotFoundError as exc:
        raise _BadEntry(f"incomplete ({Path(exc.filename).name} is missing)") from None
    except (OSError, ValueError) as exc:
        raise _BadEntry(f"unreadable ({exc})") from None
    if not isinstance(entry, dict) or entry.get("format") != CACHE_VERSION or "report" not in entry:
        raise _BadEntry("stale (written in another cache format)")
    if entry.get("package_version") != __version__:
        raise _BadEntry(f"stale (made by ppc_gym {entry.get('package_version')}, this is {__version__})")
    if entry.get("key") != key:
        raise _BadEntry(f"stale (made for inputs {entry.get('key')}, these are {key})")
    if entry.get("npz_sha256") != hashlib.sha256(blob).hexdigest() or entry.get("report_sha256") != _report_sha(
        entry["report"]
    ):
        raise _BadEntry("corrupt or tampered with (its checksum does not match its contents)")
    with np.load(io.BytesIO(blob)) as a:
        ref, w1 = Reference(t=a["t"], q=a["q"], dq=a["dq"]), a["w1"]
    return {"reference": ref, "w1": w1, "report": entry["report"]}
