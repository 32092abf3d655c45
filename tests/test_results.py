"""The run format read back: a run's outcome comes from its figures (never from the word results.json stores),
the control period is stored once, and folders written before these rules still read."""

import json
from pathlib import Path

import pytest

from ppc_gym.cli import compare_table
from ppc_gym.experiment import resolve_gains, run_and_write
from ppc_gym.results import check_run, outcome, read_run, recompute, run_metrics
from ppc_gym.tasks import load_task

FIGURES = {
    "halted": False,
    "collision": False,
    "max_error_ratio": [0.5, 0.2],
    "completed": True,
    "domain_violation": [False, False],
}


def _copy(run_dir: Path, to: Path) -> Path:
    """A copy of a run folder (results.json and trace.npz) to edit."""
    to.mkdir()
    for name in ("results.json", "trace.npz"):
        (to / name).write_bytes((run_dir / name).read_bytes())
    return to


@pytest.mark.parametrize(
    "change, expected",
    [
        ({}, "ok"),
        ({"domain_violation": [True, False]}, "domain-left"),
        ({"completed": False}, "incomplete"),
        ({"max_error_ratio": [1.0, 0.2]}, "out-of-bounds"),
        ({"collision": True, "max_error_ratio": [3.0, 0.2]}, "collision"),
        ({"halted": True, "collision": True}, "halted"),
    ],
)
@pytest.mark.parametrize("stored", [None, "ok", "halted", "nonsense"])
def test_the_outcome_follows_the_figures_whatever_word_is_stored(change, expected, stored):
    results = {**FIGURES, **change} | ({} if stored is None else {"outcome": stored})
    assert outcome(results) == expected


@pytest.fixture(scope="module")
def pid_run(tmp_path_factory):
    """Case 1 under PID: its bounds are broken (out-of-bounds), the run writes its folder."""
    task = load_task("case1")
    out = tmp_path_factory.mktemp("pid") / "run"
    results, _ = run_and_write(task, resolve_gains(task, "pid"), out, label="pid")
    assert results["outcome"] == "out-of-bounds"
    return out


def _edit(run, **changes):
    path = run / "results.json"
    saved = json.loads(path.read_text())
    path.write_text(json.dumps({**saved, **changes}))


def test_a_stale_or_edited_outcome_in_results_json_is_not_reported(tmp_path, pid_run):
    run = _copy(pid_run, tmp_path / "run")
    _edit(run, outcome="ok")
    saved = read_run(run)[0]
    assert saved["outcome"] == outcome(saved) == "out-of-bounds"  # what its figures say
    assert compare_table([saved]).endswith("out-of-bounds")  # the CLI's status column


def test_an_edited_figure_is_caught_by_the_outcome_recomputed_from_the_trace(tmp_path, pid_run):
    """Edit the figures consistently with a made-up 'ok': only the trace can tell, and recompute() does."""
    run = _copy(pid_run, tmp_path / "run")
    saved = json.loads((run / "results.json").read_text())
    _edit(run, outcome="ok", max_error_ratio=[0.5] * len(saved["joints"]))
    assert outcome(read_run(run)[0]) == "ok"
    fresh = recompute(run)
    assert fresh["outcome"] == "out-of-bounds" and max(fresh["max_error_ratio"]) >= 1


def test_recompute_gives_every_stored_figure_and_the_outcome(pid_run):
    saved = json.loads((pid_run / "results.json").read_text())
    fresh = recompute(pid_run)
    assert {"outcome", "domain_violation"} <= set(fresh)
    assert {k: saved[k] for k in fresh} == fresh


def test_the_control_period_is_stored_once(pid_run):
    saved = json.loads((pid_run / "results.json").read_text())
    plant = saved["params"]["plant"]
    assert "dt" not in plant  # it was a third copy of the control period
    assert saved["dt"] == plant["control_period_s"] == plant["timestep_s"] * plant["substeps"] == 0.001


def test_a_folder_written_before_these_rules_still_reads(tmp_path, pid_run):
    """Old folders: params.plant.dt present, no outcome word (files older than it) or a stale one."""
    for stale in (None, "ok"):
        run = _copy(pid_run, tmp_path / f"old_{stale}")
        saved = json.loads((run / "results.json").read_text())
        saved["params"]["plant"]["dt"] = saved["dt"]
        saved.pop("outcome")
        if stale:
            saved["outcome"] = stale
        (run / "results.json").write_text(json.dumps(saved))
        results, arrays = read_run(run)
        assert check_run(run)["outcome"] == results["outcome"] == "out-of-bounds"
        assert run_metrics(results, arrays)["outcome"] == "out-of-bounds"
        assert recompute(run)["rmste"] == saved["rmste"]


def test_a_results_json_without_the_figures_is_an_incomplete_run(tmp_path, pid_run):
    from ppc_gym.results import IncompleteRun

    run = _copy(pid_run, tmp_path / "run")
    saved = json.loads((run / "results.json").read_text())
    saved.pop("halted")
    (run / "results.json").write_text(json.dumps(saved))
    with pytest.raises(IncompleteRun, match="halted"):
        check_run(run)


def test_save_npz_reads_back_equal_stores_floats_deflates_flags_and_writes_the_same_bytes_twice(tmp_path):
    import zipfile

    import numpy as np

    from ppc_gym.atomic import save_npz

    rng = np.random.default_rng(0)
    arrays = {"e": rng.normal(size=(500, 7)), "saturated": rng.random((500, 7)) < 0.1, "k": np.arange(9)}
    first, second = save_npz(tmp_path / "a.npz", **arrays), save_npz(tmp_path / "b.npz", **arrays)
    with np.load(first) as back:
        assert set(back.files) == set(arrays) and all(np.array_equal(back[k], v) for k, v in arrays.items())
        assert back["saturated"].dtype == bool
    kinds = {i.filename: i.compress_type for i in zipfile.ZipFile(first).infolist()}
    assert kinds == {"e.npy": zipfile.ZIP_STORED, "saturated.npy": zipfile.ZIP_DEFLATED, "k.npy": zipfile.ZIP_DEFLATED}
    assert first.read_bytes() == second.read_bytes()  # no time stamp: a trace's checksum is its content's
