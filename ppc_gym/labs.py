"""The teaching labs' library: hand tuning (a run, its figure, ipywidgets sliders that rerun and
replot), the self-check helpers, the lighter settings the tests use, and the script that executes the
notebooks and stores them with their outputs.

    python -m ppc_gym.labs --execute            # every lab and solution, outputs stored in place
    python -m ppc_gym.labs --execute --quick    # lighter settings (as the tests run them)

Lighter settings: with the environment variable PPC_GYM_LAB_QUICK=1, `pick(full, light)` returns
`light` (the labs use it for Optuna trials, held-out payloads, Monte Carlo budgets, the comparison) and
`task("case1")` is Case 1 cut to its first QUICK_DURATION_S seconds, the start-up.
"""

from __future__ import annotations

import argparse
import io
import math
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ppc_gym.control.gain_sets import GainSet
from ppc_gym.envs.gains import DEFAULT_RANGES, GAINS
from ppc_gym.experiment import resolve_gains, run
from ppc_gym.tasks import Task, load_task

QUICK_ENV = "PPC_GYM_LAB_QUICK"
QUICK_DURATION_S = 3.0  # quick settings cut timed tasks to their start, where the labs' questions live
NOTEBOOKS_DIR = Path(__file__).resolve().parents[1] / "notebooks"
FIGURE_DPI = 72  # the stored notebooks carry PNGs: a modest resolution keeps them small
PENDING = "not answered yet"  # printed by a self-check whose exercise still holds `...`
PASSED = "passed"


# ----- lighter settings and self-checks -------------------------------------------------------------
def quick() -> bool:
    """True when the labs run with lighter settings (PPC_GYM_LAB_QUICK set to anything but 0)."""
    return os.environ.get(QUICK_ENV, "0").strip() not in ("", "0")


def pick(full, light):
    """`full` normally, `light` under PPC_GYM_LAB_QUICK=1 (the tests)."""
    return light if quick() else full


def task(name: str) -> Task:
    """`load_task(name)`; under the quick settings a task of fixed duration (Case 1) is cut to its
    first QUICK_DURATION_S seconds. Planned tasks (the shelf) keep their reference."""
    loaded = load_task(name)
    if quick() and loaded.duration_s is not None and loaded.reference_spec.get("kind") == "sinusoid":
        return replace(loaded, duration_s=min(loaded.duration_s, QUICK_DURATION_S))
    return loaded


def setup(dpi: int = FIGURE_DPI) -> None:
    """Small, readable figures for the stored notebooks (call once at the top of a lab)."""
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {
            "figure.dpi": dpi,
            "savefig.dpi": dpi,
            "figure.figsize": (8, 3),
            "axes.grid": True,
            "grid.alpha": 0.3,
            "font.size": 9,
        }
    )


def answered(exercise: str, *answers) -> bool:
    """False (and says so) while any answer of the exercise is still `...`; a self-check runs
    its asserts only once the student has answered."""
    if any(a is Ellipsis for a in answers):
        print(f"{exercise}: {PENDING} (replace the `...` in the cell above)")
        return False
    return True


def passed(exercise: str) -> None:
    print(f"{exercise}: {PASSED} ✓")


# ----- hand tuning --------------------------------------------------------------------------------
def _task(task: Task | str) -> Task:
    return load_task(task) if isinstance(task, str) else task


def _per_joint(value, n: int, name: str) -> list[float]:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be a positive number or {n} positive numbers (one per joint), got {value!r}")
    return arr.tolist()


def ppc_gain_set(
    task: Task | str, a, c, w2, t_u: float | None = None, base: GainSet | None = None, name: str = "hand"
) -> GainSet:
    """The proposed law's gains a_j, c_j, w2_j (t_u from the base set unless given) as a GainSet."""
    task = _task(task)
    base = base or resolve_gains(task, "ppc")
    if base.controller != "ppc":
        raise ValueError(f"base must be a gain set of the proposed law (controller 'ppc'), got {base.controller!r}")
    values = {
        **base.values,
        "a": _per_joint(a, task.n, "a"),
        "c": _per_joint(c, task.n, "c"),
        "w2": _per_joint(w2, task.n, "w2"),
    }
    if t_u is not None:
        if not (math.isfinite(t_u) and t_u > 0):
            raise ValueError(f"t_u must be a positive number of seconds, got {t_u!r}")
        values["t_u"] = float(t_u)
    return replace(base, name=name, values=values, description=f"hand-tuned from {base.name}", path=None)


def hand_tuning_run(
    task: Task | str,
    a,
    c,
    w2,
    payload_kg: float,
    plant_options=None,
    t_u: float | None = None,
    base: GainSet | None = None,
):
    """One run of the proposed law with the gains given by hand: (results dict, trace), the
    format of `ppc_gym.experiment.run`."""
    task = _task(task)
    payload = task.payload(payload_kg)
    gains = ppc_gain_set(task, a, c, w2, t_u=t_u, base=base)
    return run(task, gains, payload_kg=payload, plant_options=plant_options, label="hand")


def summary(results: dict) -> str:
    """One line: payload, worst |e|/w1 after t_u and its joint, mean RMSTE/w1, saturation, domain."""
    ratio = np.asarray(results["max_error_ratio"])
    j = int(np.argmax(ratio))
    left = [name for name, v in zip(results["joints"], results.get("domain_violation", [])) if v]
    verdict = "every bound held" if ratio.max() < 1 else f"bound broken on {results['joints'][j]}"
    return (
        f"{results['payload_kg']:.2f} kg: worst |e|/w1 = {ratio.max():.3f} ({results['joints'][j]}), "
        f"{verdict}; mean RMSTE/w1 = {np.mean(np.asarray(results['rmste']) / results['w1']):.3f}; "
        f"most saturated {max(results['saturation_fraction']):.1%} of steps; "
        f"law left its domain on {', '.join(left) if left else 'no joint'}"
    )


def window_max(t, x, points: int = 1000):
    """(t, x) cut into about `points` windows, each drawn as its first time and its largest value:
    the peaks stay visible and a stored figure stays small (a 10 s run has 10,000 steps)."""
    k = max(1, len(t) // points)
    m = (len(t) // k) * k
    head = np.abs(x[:m]).reshape(m // k, k, *x.shape[1:]).max(axis=1)
    return t[:m:k], head


def hand_tuning_figure(results: dict, trace, fig=None):
    """|e_j|/w1_j (bound at 1) and |lambda2_j|/w2_j (domain edge at 1) against time, every joint, as
    the largest value of short windows (`window_max`). Draws into `fig` when given (a
    matplotlib Figure), else a new pyplot figure."""
    if fig is None:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(8, 4.2))
    axes = fig.subplots(2, 1, sharex=True)
    w1 = np.asarray(results["w1"])
    w2 = np.asarray(results["params"]["controller"]["w2"])
    t_u = results["t_u"] or 0.0
    t, e_ratio = window_max(trace.t, trace.e / w1)
    for j, name in enumerate(results["joints"]):
        axes[0].plot(t, e_ratio[:, j], lw=0.9, label=name)
    if trace.lambda2 is not None:
        axes[1].plot(*window_max(trace.t, trace.lambda2 / w2), lw=0.9)
    for ax in axes:
        ax.axhline(1.0, color="k", ls="--", lw=0.8)
        ax.axvspan(0, t_u, color="0.85", lw=0)  # before t_u the law bounds alpha*e, not e
    axes[0].set_ylim(0, max(1.3, min(3.0, 1.1 * float(np.max(results["max_error_ratio"])))))
    axes[0].set_ylabel("|e| / w1")
    axes[0].legend(ncol=7, fontsize=7, loc="upper right", framealpha=0.9)
    axes[1].set_yscale("log")
    axes[1].set_ylim(1e-3, 2)
    axes[1].set_ylabel("|λ2| / w2")
    axes[1].set_xlabel("t (s)   (grey: t < t_u)")
    axes[0].set_title(summary(results).replace("; mean", "\nmean"), fontsize=8)
    fig.tight_layout()
    return fig


def _png(results: dict, trace) -> bytes:
    """The figure as PNG bytes, drawn without pyplot (no backend: works in any frontend)."""
    from matplotlib.figure import Figure

    fig = hand_tuning_figure(results, trace, fig=Figure(figsize=(8, 4.2)))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=FIGURE_DPI)
    return buf.getvalue()


class HandTuningLab:
    """Sliders for a_j, c_j, w2_j of every joint and for the payload; each change reruns the task and
    replots. `update()` is the callback (the tests call it); `history` keeps every run it made, so a
    student can count what hand tuning cost."""

    def __init__(
        self,
        task: Task | str,
        base: GainSet | None = None,
        payload_kg: float = 0.0,
        plant_options=None,
        ranges: dict | None = None,
    ):
        try:
            import ipywidgets as widgets
        except ImportError as exc:  # the labs' extra
            raise ImportError("the hand-tuning sliders need ipywidgets: pip install -e '.[labs]'") from exc
        self.task = _task(task)
        self.base = base or resolve_gains(self.task, "ppc")
        self.plant_options = plant_options
        self.ranges = {**DEFAULT_RANGES, **(ranges or {})}
        self.history: list[dict] = []
        self.results, self.trace = None, None
        self.sliders = {g: [self._slider(widgets, g, j) for j in range(self.task.n)] for g in GAINS}
        self.payload = widgets.FloatSlider(
            value=payload_kg,
            min=0.0,
            max=self.task.max_payload_kg,
            step=0.1,
            description="payload kg",
            continuous_update=False,
        )
        self.image = widgets.Image(format="png")
        self.text = widgets.HTML()
        reset = widgets.Button(description="paper's gains")
        reset.on_click(lambda _: self.set_gains(**self._base_gains()))
        rows = [
            widgets.HBox(
                [widgets.Label(name, layout=widgets.Layout(width="30px"))] + [self.sliders[g][j] for g in GAINS]
            )
            for j, name in enumerate(self.task.labels)
        ]
        self.widget = widgets.VBox([widgets.HBox([self.payload, reset]), *rows, self.text, self.image])
        self._paused = False
        for s in [self.payload, *(s for g in GAINS for s in self.sliders[g])]:
            s.observe(self.update, names="value")
        self.update()

    def _base_gains(self) -> dict:
        return {g: _per_joint(self.base.values[g], self.task.n, g) for g in GAINS}

    def _slider(self, widgets, g: str, j: int):
        low, high = self.ranges[g]
        value = float(np.clip(self._base_gains()[g][j], low, high))
        return widgets.FloatLogSlider(
            value=value,
            base=10,
            min=math.log10(low),
            max=math.log10(high),
            step=0.01,
            description=g,
            readout_format=".3g",
            continuous_update=False,
            layout=widgets.Layout(width="260px"),
        )

    def gains(self) -> dict[str, list[float]]:
        """The gains the sliders show now: {"a": [...], "c": [...], "w2": [...]}."""
        return {g: [s.value for s in self.sliders[g]] for g in GAINS}

    def set_gains(self, a=None, c=None, w2=None, payload_kg: float | None = None):
        """Move several sliders at once (one rerun, not one per slider); returns (results, trace)."""
        self._paused = True
        try:
            for g, value in (("a", a), ("c", c), ("w2", w2)):
                if value is not None:
                    for s, v in zip(self.sliders[g], _per_joint(value, self.task.n, g)):
                        s.value = v
            if payload_kg is not None:
                self.payload.value = float(payload_kg)
        finally:
            self._paused = False
        return self.update()

    def update(self, change=None):
        """Rerun with the sliders' values and replot; returns (results, trace)."""
        if self._paused:
            return self.results, self.trace
        gains = self.gains()
        self.results, self.trace = hand_tuning_run(
            self.task, payload_kg=self.payload.value, plant_options=self.plant_options, base=self.base, **gains
        )
        self.history.append(
            {**gains, "payload_kg": self.payload.value, "worst_error_ratio": max(self.results["max_error_ratio"])}
        )
        self.text.value = f"run {len(self.history)}: {summary(self.results)}"
        self.image.value = _png(self.results, self.trace)
        return self.results, self.trace


def hand_tuning_widget(
    task: Task | str = "case1", base: GainSet | None = None, payload_kg: float = 0.0, plant_options=None
) -> HandTuningLab:
    """The hand-tuning lab: display `.widget` in Jupyter; `.update()` reruns and replots."""
    return HandTuningLab(task, base=base, payload_kg=payload_kg, plant_options=plant_options)


# ----- executing and storing the notebooks ------------------------------------------------------
def notebook_paths(root: Path = NOTEBOOKS_DIR) -> list[Path]:
    """Every lab, then every solution notebook."""
    return sorted(root.glob("*.ipynb")) + sorted((root / "solutions").glob("*.ipynb"))


def execute_notebook(path: Path, timeout: int = 600, store: bool = True, quick_settings: bool | None = None):
    """Run a notebook top to bottom in a fresh kernel (its own folder as working directory);
    `quick_settings` True/False sets PPC_GYM_LAB_QUICK for that kernel only (None: inherit). With
    `store`, write it back with its outputs. A failing cell raises nbclient's CellExecutionError."""
    import nbclient
    import nbformat

    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    env = dict(os.environ)
    if quick_settings is not None:
        env[QUICK_ENV] = "1" if quick_settings else "0"
    client = nbclient.NotebookClient(
        nb,
        timeout=timeout,
        kernel_name="python3",
        record_timing=False,
        store_widget_state=False,
        resources={"metadata": {"path": str(path.parent)}},
    )
    client.execute(env=env)
    nb.metadata.pop("widgets", None)  # widget state would store every PNG the sliders drew
    if store:
        nbformat.write(nb, path)
    return nb


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m ppc_gym.labs", description=__doc__.split("\n\n")[0])
    parser.add_argument("--execute", action="store_true", help="execute the notebooks and store their outputs")
    parser.add_argument("--quick", action="store_true", help=f"lighter settings ({QUICK_ENV}=1)")
    parser.add_argument("notebooks", nargs="*", type=Path, help="notebooks to run (default: every lab and solution)")
    args = parser.parse_args(argv)
    if not args.execute:
        parser.error("nothing to do: give --execute")
    paths = args.notebooks or notebook_paths()
    if not paths:  # an installed wheel carries the labs' library, not the notebooks (a checkout's notebooks/)
        parser.error(
            f"no notebooks in {NOTEBOOKS_DIR}: the labs are the notebooks/ folder of a checkout of ppc_gym, "
            "not part of an installed package; give their paths (python -m ppc_gym.labs --execute notebooks/*.ipynb)"
        )
    missing = [str(p) for p in paths if not Path(p).is_file()]
    if missing:
        parser.error(f"no such notebook: {', '.join(missing)}")

    for path in paths:
        t0 = time.perf_counter()
        execute_notebook(path, quick_settings=True if args.quick else None)
        print(
            f"{path}: executed and stored in {time.perf_counter() - t0:.1f} s ({Path(path).stat().st_size / 1024:.0f} KiB)"
        )


if __name__ == "__main__":
    main()
