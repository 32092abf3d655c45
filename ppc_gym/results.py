"""One result format for every run (docs/method.md, "The run format"): DIR/results.json and DIR/trace.npz."""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path

import numpy as np

from ppc_gym._version import __version__
from ppc_gym.atomic import is_leftover, save_npz, write_text

TRACE_KEYS = ("t", "q", "qd", "dq", "dqd", "e", "tau")


class RunningFigures:
    """RMSTE, max |e|/w1 after t_u, saturated fraction and least clearance of a run, added chunk by chunk:
    the env adds each decision's steps (PPCTrackingEnv, whose compiled accounting adds into the same
    arrays), `metrics` a whole trace at once."""

    def __init__(self, n: int, clearance: float | None = None):
        self.sum_sq, self.count = np.zeros(n), 0
        self.max_ratio = np.zeros(n)
        self.saturated_steps = np.zeros(n)
        self.saturated_last = False  # any saturated step in the last chunk added
        self.min_clearance = clearance

    def add(self, e: np.ndarray, judged_ratio: np.ndarray, saturated: np.ndarray, clearance: float | None) -> None:
        """Steps (rows) of errors e, the ratios e/w1 of those judged (t >= t_u), their saturation flags."""
        self.sum_sq += np.sum(e * e, axis=0)
        self.count += e.shape[0]
        if judged_ratio.size:
            self.max_ratio = np.maximum(self.max_ratio, np.abs(judged_ratio).max(axis=0))
        self.saturated_steps += saturated.sum(axis=0)
        self.saturated_last = bool(saturated.any())
        if clearance is not None:
            self.min_clearance = clearance if self.min_clearance is None else min(self.min_clearance, clearance)

    def rmste(self) -> list[float]:
        return (np.sqrt(self.sum_sq / self.count) if self.count else np.zeros_like(self.sum_sq)).tolist()

    def saturation_fraction(self) -> list[float]:
        return (self.saturated_steps / self.count if self.count else self.saturated_steps).tolist()


def metrics(
    t, e, w1, saturated, contact, t_u: float | None, duration_s: float, clearance=None, halted: bool = False
) -> dict:
    """Per-joint figures of a run, computed from its trace arrays alone."""
    t, e, w1 = np.asarray(t), np.asarray(e), np.asarray(w1, dtype=float)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    judged = t >= (t_u or 0.0)
    abs_e = np.abs(e)
    clearance = None if clearance is None else np.asarray(clearance, dtype=float)
    finite = None if clearance is None else clearance[np.isfinite(clearance)]
    figures = RunningFigures(w1.size)
    figures.add(
        e,
        e[judged] / w1,
        np.asarray(saturated, dtype=bool),
        float(finite.min()) if finite is not None and finite.size else None,
    )
    return {
        "rmste": figures.rmste(),
        "max_abs_error": abs_e.max(axis=0).tolist(),
        "max_error_ratio": figures.max_ratio.tolist(),
        "time_outside_bounds_s": (((abs_e >= w1) & judged[:, None]).sum(axis=0) * dt).tolist(),
        "saturation_fraction": figures.saturation_fraction(),
        "collision": bool(np.any(contact)),
        "min_clearance_m": figures.min_clearance,
        "halted": bool(halted),
        "completed": bool(not halted and t.size and t[-1] >= duration_s - 0.5 * dt),
        "duration_s": float(t[-1]) if t.size else 0.0,
    }


def outcome(results: dict) -> str:
    """One word for how a run went, the worst first: halted, collision, out-of-bounds, incomplete,
    domain-left (inside the bounds, but the law left its domain on the way, so its guarantee did
    not hold throughout) or ok. Always derived from the run's figures: the word stored in results.json
    is never read back, so a stale or edited one cannot be reported (recompute() derives it from the trace)."""
    if results["halted"]:
        return "halted"
    if results["collision"]:
        return "collision"
    if max(results["max_error_ratio"]) >= 1:
        return "out-of-bounds"
    if not results["completed"]:
        return "incomplete"
    return "domain-left" if any(results.get("domain_violation", [])) else "ok"


def trace_metrics(trace, w1, t_u, duration_s) -> dict:
    return metrics(
        trace.t,
        trace.e,
        w1,
        trace.saturated,
        trace.contact,
        t_u,
        duration_s,
        clearance=trace.clearance,
        halted=trace.halted,
    )


# What a run's figures are computed from (run_metrics): the trace of runs kept many at a time, such
# as the tuner comparison's thousands, where the states and the law's internals would take 4x the disk.
FIGURE_KEYS = ("t", "e", "tau", "saturated", "domain_violation", "contact", "clearance")


def write_run(out_dir: str | Path, results: dict, arrays: dict, keys: tuple[str, ...] | None = None) -> Path:
    """Write trace.npz, then results.json (with the trace's checksum) into out_dir, each atomically:
    results.json comes last, so a folder that has it is complete. `keys` (e.g. FIGURE_KEYS) keeps only
    those arrays of the trace; None keeps all."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    required = [k for k in TRACE_KEYS if keys is None or k in keys]
    if keys is not None:
        arrays = {k: v for k, v in arrays.items() if k in keys}
    missing = [k for k in required if k not in arrays]
    if missing:
        raise ValueError(f"trace lacks arrays {missing}")
    bad = [k for k in required if not np.all(np.isfinite(arrays[k]))]
    if bad:  # results computed from such a trace would be NaN
        raise ValueError(f"trace arrays {bad} hold NaN or inf: the run is not written")
    json.dumps(results, allow_nan=False)  # a non-finite figure fails here, before any write
    save_npz(out / "trace.npz", **arrays)
    results = {**results, "version": __version__, "trace_sha256": _sha256(out / "trace.npz")}
    write_text(out / "results.json", json.dumps(results, indent=2, allow_nan=False))
    return out


class IncompleteRun(ValueError):
    """A run folder without a valid results.json or whose trace does not match it."""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _results(run: Path) -> dict:
    try:
        results = json.loads((run / "results.json").read_text())
    except FileNotFoundError:
        raise IncompleteRun(f"run folder {run} is incomplete: it has no results.json") from None
    except (OSError, ValueError) as exc:
        raise IncompleteRun(f"run folder {run} is incomplete: results.json is unreadable ({exc})") from None
    if not isinstance(results, dict):
        raise IncompleteRun(f"run folder {run} is incomplete: results.json is not a mapping")
    return results


def check_run(run_dir: str | Path) -> dict:
    """The results of a complete run folder; IncompleteRun (naming the folder) otherwise. Its outcome is
    the one its figures give, whatever word the file stores (files older than the word have none)."""
    run = Path(run_dir)
    results = _results(run)
    trace = run / "trace.npz"
    if not trace.exists():
        raise IncompleteRun(f"run folder {run} is incomplete: it has no trace.npz")
    expected = results.get("trace_sha256")
    if expected is not None and _sha256(trace) != expected:
        raise IncompleteRun(f"run folder {run}: trace.npz does not match the checksum in results.json")
    try:
        return {**results, "outcome": outcome(results)}
    except (KeyError, TypeError, ValueError) as exc:
        raise IncompleteRun(f"run folder {run}: results.json lacks a run's figures ({exc!r})") from None


def is_complete(run_dir: str | Path) -> bool:
    try:
        check_run(run_dir)
    except IncompleteRun:
        return False
    return True


def run_folders(root: str | Path) -> list[Path]:
    """The complete run folders at or below root; interrupted writes and incomplete folders are skipped."""
    root = Path(root)
    found = [p.parent for p in sorted(root.rglob("results.json"))]
    return [p for p in found if not any(is_leftover(part) for part in p.relative_to(root).parts) and is_complete(p)]


def read_run(run_dir: str | Path) -> tuple[dict, dict]:
    run = Path(run_dir)
    results = check_run(run)
    try:
        with np.load(run / "trace.npz") as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise IncompleteRun(f"run folder {run}: trace.npz is unreadable ({exc})") from None
    return results, arrays


def recompute(run_dir: str | Path) -> dict:
    """The metrics of a run folder recomputed from its trace.npz (to check results.json)."""
    return run_metrics(*read_run(run_dir))


def run_metrics(results: dict, arrays: dict) -> dict:
    """The metrics of a run from its results.json mapping and its trace arrays, with the outcome they give
    (and domain_violation, from the trace where it has the array)."""
    figures = metrics(
        arrays["t"],
        arrays["e"],
        results["w1"],
        arrays["saturated"],
        arrays["contact"],
        results["t_u"],
        results["duration_requested_s"],
        clearance=arrays.get("clearance"),
        halted=results["halted"],
    )
    if "domain_violation" in arrays:
        figures["domain_violation"] = np.asarray(arrays["domain_violation"], dtype=bool).any(axis=0).tolist()
    figures["outcome"] = outcome({**results, **figures})
    return figures
