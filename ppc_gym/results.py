"""One result format for every run (SPEC 8): DIR/results.json and DIR/trace.npz."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ppc_gym import __version__

TRACE_KEYS = ("t", "q", "qd", "dq", "dqd", "e", "tau")


def metrics(t, e, w1, saturated, contact, t_u: float | None, duration_s: float,
            clearance=None, halted: bool = False) -> dict:
    """Per-joint figures of a run, computed from its trace arrays alone."""
    t, e, w1 = np.asarray(t), np.asarray(e), np.asarray(w1, dtype=float)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    judged = t >= (t_u or 0.0)
    abs_e = np.abs(e)
    ratio = abs_e[judged] / w1 if judged.any() else np.zeros((0, w1.size))
    clearance = None if clearance is None else np.asarray(clearance, dtype=float)
    finite = None if clearance is None else clearance[np.isfinite(clearance)]
    return {
        "rmste": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "max_abs_error": abs_e.max(axis=0).tolist(),
        "max_error_ratio": (ratio.max(axis=0) if ratio.size else np.zeros(w1.size)).tolist(),
        "time_outside_bounds_s": (((abs_e >= w1) & judged[:, None]).sum(axis=0) * dt).tolist(),
        "saturation_fraction": np.asarray(saturated, dtype=float).mean(axis=0).tolist(),
        "collision": bool(np.any(contact)),
        "min_clearance_m": float(finite.min()) if finite is not None and finite.size else None,
        "halted": bool(halted),
        "completed": bool(not halted and t.size and t[-1] >= duration_s - 0.5 * dt),
        "duration_s": float(t[-1]) if t.size else 0.0,
    }


def trace_metrics(trace, w1, t_u, duration_s) -> dict:
    return metrics(trace.t, trace.e, w1, trace.saturated, trace.contact, t_u, duration_s,
                   clearance=trace.clearance, halted=trace.halted)


def write_run(out_dir: str | Path, results: dict, arrays: dict) -> Path:
    """Write results.json and trace.npz into out_dir (created if needed)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    missing = [k for k in TRACE_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"trace lacks arrays {missing}")
    results = {**results, "version": __version__}
    (out / "results.json").write_text(json.dumps(results, indent=2, allow_nan=False))
    np.savez_compressed(out / "trace.npz", **arrays)
    return out


def read_run(run_dir: str | Path) -> tuple[dict, dict]:
    run = Path(run_dir)
    results = json.loads((run / "results.json").read_text())
    with np.load(run / "trace.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    return results, arrays


def recompute(run_dir: str | Path) -> dict:
    """The metrics of a run folder recomputed from its trace.npz (to check results.json)."""
    results, a = read_run(run_dir)
    return metrics(a["t"], a["e"], results["w1"], a["saturated"], a["contact"], results["t_u"],
                   results["duration_requested_s"], clearance=a.get("clearance"), halted=results["halted"])
