"""Figures from run folders' data: errors inside their bounds, reference vs actual, sweeps."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ppc_gym.atomic import save_figure  # noqa: E402
from ppc_gym.control.law import alpha_curve  # noqa: E402

COLORS = {"ppc": "tab:blue", "pid": "tab:red", "funnel": "tab:green"}


def _grid(n: int):
    cols = 1 if n <= 2 else 2
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(6.5 * cols, 1.9 * rows + 0.6), sharex=True, squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes.flat


def errors_with_bounds(
    runs: list[tuple[dict, dict]], path: str | Path, joints: list[int] | None = None, title: str = ""
) -> Path:
    """Each joint's error e_j(t) with its band +-w1_j (and +-w1_j/alpha before t_u), one line per run."""
    results0 = runs[0][0]
    joints = list(range(len(results0["joints"]))) if joints is None else joints
    fig, axes = _grid(len(joints))
    for ax, j in zip(axes, joints):
        w1 = results0["w1"][j]
        ax.axhspan(-w1, w1, color="0.9", zorder=0)
        ax.axhline(w1, color="k", lw=0.8, ls="--")
        ax.axhline(-w1, color="k", lw=0.8, ls="--")
        t_u = max((r["t_u"] or 0.0) for r, _ in runs)
        if t_u > 0:  # before t_u the law bounds alpha*e, so the raw error may reach w1/alpha
            t = np.linspace(1e-3, t_u, 100)
            loose = np.minimum(w1 / alpha_curve(t, t_u), 10 * w1)
            ax.fill_between(
                t, -loose, loose, color="0.95", zorder=0, label="±w1/α (t < t_u)" if j == joints[0] else None
            )
        for results, a in runs:
            kind = results.get("controller_kind", results["controller"])
            label = f"{results['controller']}" + (f" {results['payload_kg']:g} kg" if len(runs) > 1 else "")
            ax.plot(a["t"], a["e"][:, j], lw=1.0, color=COLORS.get(kind) if len(runs) <= 3 else None, label=label)
        # Zoom on the band: a run far outside it leaves the axes rather than squashing the others.
        worst = max(np.abs(a["e"][a["t"] >= (r["t_u"] or 0), j]).max(initial=0) for r, a in runs)
        ylim = min(max(2.5 * w1, 1.2 * worst), 5 * w1)
        ax.set_ylim(-ylim, ylim)
        ax.set_ylabel(f"e {results0['joints'][j]} (rad)")
    axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    for ax in list(axes)[-2:]:
        ax.set_xlabel("t (s)")
    fig.suptitle(title or f"{results0['task']}: tracking errors inside ±w1 (grey band)")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)


def reference_vs_actual(results: dict, a: dict, path: str | Path) -> Path:
    fig, axes = _grid(len(results["joints"]))
    for j, ax in enumerate(axes):
        if j >= len(results["joints"]):
            break
        ax.plot(a["t"], a["qd"][:, j], "k--", lw=1.0, label="q_d")
        ax.plot(a["t"], a["q"][:, j], lw=1.0, label="q")
        ax.set_ylabel(f"{results['joints'][j]} (rad)")
    axes[0].legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{results['task']} / {results['controller']}: reference and actual joint angles")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)


def sweep_figure(rows: list[dict], path: str | Path, joints: list[str]) -> Path:
    """max |e|/w1 (worst joint, and per joint) against payload, one line per controller."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for name in sorted({r["controller"] for r in rows}):
        mine = sorted((r for r in rows if r["controller"] == name), key=lambda r: r["payload_kg"])
        x = [r["payload_kg"] for r in mine]
        y = [max(r["max_error_ratio"]) for r in mine]
        ax.plot(x, y, "o-", label=name, color=COLORS.get(mine[0].get("controller_kind", name)))
        for r in mine:
            if r["halted"]:
                ax.plot(r["payload_kg"], max(r["max_error_ratio"]), "kx", ms=10)
    ax.axhline(1.0, color="k", ls="--", lw=0.8)
    ax.set_xlabel("payload (kg)")
    ax.set_ylabel("max over joints of max |e|/w1")
    ax.set_yscale("log")
    ax.set_title("Where each controller leaves its bounds (≥ 1; x = safety halt)")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)
