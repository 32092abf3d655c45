"""Teaching labs: every lab and every solution notebook runs top to bottom in a fresh kernel (with the
labs' light settings), the solutions pass every self-check, the stored notebooks show their figures,
and the hand-tuning sliders' callback reruns and replots."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

from ppc_gym import labs  # noqa: E402
from ppc_gym.tasks import load_task  # noqa: E402

ROOT = Path(__file__).parents[1] / "notebooks"
LABS = sorted(ROOT.glob("lab*.ipynb"))
SOLUTIONS = sorted((ROOT / "solutions").glob("*.ipynb"))
MAX_STORED_BYTES = 3 * 1024 * 1024


def tagged(nb, tag: str) -> list:
    return [c for c in nb.cells if c.cell_type == "code" and tag in c.get("metadata", {}).get("tags", [])]


def printed(cell) -> str:
    return "".join(o.get("text", "") for o in cell.get("outputs", []) if o.get("output_type") == "stream")


def execute(path: Path):
    return labs.execute_notebook(path, store=False, quick_settings=True)  # a failing cell raises CellExecutionError


@pytest.mark.parametrize("path", LABS, ids=[p.stem for p in LABS])
def test_lab_runs_top_to_bottom(path):
    nb = execute(path)
    checks = tagged(nb, "self-check")
    assert 2 <= len(checks) <= 4, f"{path.name}: a lab has 2-4 exercises with self-checks, found {len(checks)}"
    for cell in checks:  # unanswered exercises say so instead of failing
        assert labs.PENDING in printed(cell), f"{path.name}: a self-check ran on an unanswered exercise"


@pytest.mark.parametrize("path", SOLUTIONS, ids=[p.stem for p in SOLUTIONS])
def test_solution_passes_every_self_check(path):
    nb = execute(path)
    for cell in tagged(nb, "self-check"):
        text = printed(cell)
        assert labs.PENDING not in text and labs.PASSED in text, f"{path.name}: self-check printed {text!r}"


def test_five_labs_each_with_a_solution_that_shares_its_self_checks():
    assert len(LABS) == 5, [p.name for p in LABS]
    for lab in LABS:
        solution = ROOT / "solutions" / f"{lab.stem}_solutions.ipynb"
        assert solution.is_file(), f"no solutions for {lab.name}"
        a, b = (nbformat.read(p, as_version=4) for p in (lab, solution))
        assert [c.source for c in tagged(a, "self-check")] == [c.source for c in tagged(b, "self-check")], (
            f"{lab.name} and its solutions must run the same self-checks"
        )
        stubs, answers = tagged(a, "exercise"), tagged(b, "exercise")
        assert len(stubs) == len(answers) == len(tagged(a, "self-check"))
        assert all("..." in c.source for c in stubs), f"{lab.name}: an exercise cell gives its answer away"
        assert all(s.source != t.source for s, t in zip(stubs, answers))


def test_stored_notebooks_are_executed_with_figures_and_small():
    total = 0
    for path in LABS + SOLUTIONS:
        nb = nbformat.read(path, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert all(c.execution_count for c in code), (
            f"{path.name} is stored unexecuted: python -m ppc_gym.labs --execute"
        )
        outputs = [o for c in code for o in c.outputs]
        assert not [o for o in outputs if o.output_type == "error"], f"{path.name} is stored with an error"
        assert any("image/png" in o.get("data", {}) for o in outputs), f"{path.name} shows no figure"
        text = " ".join(c.source for c in nb.cells if c.cell_type == "markdown")
        assert "SPEC" not in text, f"{path.name} cites a SPEC the reader does not have"
        total += path.stat().st_size
    assert total < MAX_STORED_BYTES, f"stored notebooks take {total / 2**20:.1f} MiB"


def test_a_self_check_fails_on_a_wrong_answer():
    """Lab 1's first self-check, run on the lab's own cells with a wrong torque: it must fail, saying why."""
    nb = nbformat.read(ROOT / "lab1_prescribed_performance.ipynb", as_version=4)
    check = tagged(nb, "self-check")[0]
    namespace: dict = {}
    for cell in nb.cells[: nb.cells.index(check)]:
        if cell.cell_type == "code" and "exercise" not in cell.get("metadata", {}).get("tags", []):
            exec(cell.source, namespace)
    namespace["tau_mine"] = np.zeros(2)
    with pytest.raises(AssertionError, match="differs from the law"):
        exec(check.source, namespace)
    import matplotlib.pyplot as plt

    plt.close("all")


@pytest.fixture(scope="module")
def short_case1():
    return replace(load_task("case1"), duration_s=2.0)  # the start-up, where the bounds are at stake


def test_hand_tuning_sliders_rerun_and_replot(short_case1):
    pytest.importorskip("ipywidgets")
    lab = labs.hand_tuning_widget(short_case1)
    first_png, first = bytes(lab.image.value), lab.results
    assert first_png.startswith(b"\x89PNG") and first["payload_kg"] == 0.0
    assert first["params"]["controller"]["c"] == [35.0, 35.0, 35.0, 30.0, 30.0, 30.0, 15.0]  # the paper's
    lab.payload.value = 1.8  # the slider's observer is the callback
    assert lab.results["payload_kg"] == 1.8 and len(lab.history) == 2
    assert bytes(lab.image.value) != first_png
    assert max(lab.results["max_error_ratio"]) > 1 > max(first["max_error_ratio"])  # the paper's gains break at 1.8 kg
    lab.sliders["c"][1].value = 100.0
    assert lab.results["params"]["controller"]["c"][1] == pytest.approx(100.0)
    # S0 and S1 stiffer (k = pi c / (2 w2^2) ~ 30x): one rerun for several sliders, and the bounds hold
    results, trace = lab.set_gains(c=[200, 200, 35, 30, 30, 30, 15], w2=[1.5, 1.5, 3.5, 3.5, 3.5, 3.5, 3.5])
    assert len(lab.history) == 4 and lab.history[-1]["worst_error_ratio"] == max(results["max_error_ratio"])
    assert max(results["max_error_ratio"]) < 1
    assert "every bound held" in lab.text.value


def test_hand_tuning_run_matches_the_experiment_and_rejects_bad_input(short_case1):
    from ppc_gym.experiment import resolve_gains, run

    paper = resolve_gains(short_case1, "ppc")
    mine, _ = labs.hand_tuning_run(short_case1, paper.values["a"], paper.values["c"], paper.values["w2"], 1.8)
    theirs, _ = run(short_case1, paper, payload_kg=1.8)
    assert mine["max_error_ratio"] == theirs["max_error_ratio"] and mine["rmste"] == theirs["rmste"]
    with pytest.raises(ValueError, match="a must be .* 7 positive"):
        labs.hand_tuning_run(short_case1, [1, 2, 3], 35, 3.5, 0.0)
    with pytest.raises(ValueError, match="c must be"):
        labs.hand_tuning_run(short_case1, 15, -1, 3.5, 0.0)
    with pytest.raises(ValueError, match=r"payload_kg .*max_payload_kg is 2.2.* in \[0, 2.2\], got 3"):
        labs.hand_tuning_run(short_case1, 15, 35, 3.5, 3)


def test_quick_settings_and_the_script_that_stores_outputs(tmp_path, monkeypatch):
    monkeypatch.delenv(labs.QUICK_ENV, raising=False)
    assert labs.pick("full", "light") == "full" and labs.task("case1").duration_s == 10.0
    monkeypatch.setenv(labs.QUICK_ENV, "1")
    assert labs.pick("full", "light") == "light" and labs.task("case1").duration_s == labs.QUICK_DURATION_S
    monkeypatch.delenv(labs.QUICK_ENV)
    path = tmp_path / "tiny.ipynb"
    nbformat.write(
        nbformat.v4.new_notebook(
            cells=[nbformat.v4.new_code_cell("from ppc_gym import labs\nprint('quick:', labs.quick())")]
        ),
        path,
    )
    labs.main(["--execute", "--quick", str(path)])
    stored = json.loads(path.read_text())
    assert "quick: True" in "".join(stored["cells"][0]["outputs"][0]["text"])
    with pytest.raises(SystemExit):
        labs.main([str(path)])  # nothing to do without --execute
