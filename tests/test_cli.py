"""`ppc-gym run` and `ppc-gym compare` as a user calls them; summary.csv recomputed from traces."""

import csv
import subprocess
import sys

import numpy as np
import pytest

from ppc_gym.cli import main, outcome
from ppc_gym.results import read_run, recompute


def test_run_prints_the_outcome_compare_reports(tmp_path, capsys):
    """The paper's gains at 0 kg hold the bounds but leave the law's domain in the start-up: the run's
    summary says so in the word compare and results.json use (it printed 'inside bounds: True' alone)."""
    from ppc_gym.results import outcome, read_run

    assert main(["run", "case1", "--out", str(tmp_path / "r")]) == 0
    printed = capsys.readouterr().out.strip().splitlines()[-2]
    word = outcome(read_run(tmp_path / "r")[0])
    assert word == "domain-left" and printed.endswith(f"outcome: {word}"), printed


def test_run_writes_the_folder_figures_and_table(tmp_path, capsys):
    assert main(["run", "case1", "--controller", "pid", "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "RMSTE" in out and "S0" in out and "W2" in out
    for name in ("results.json", "trace.npz", "errors.png", "tracking.png"):
        assert (tmp_path / "r" / name).stat().st_size > 0


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp")
    code = main(["compare", "case1", "--controllers", "ppc,pid,funnel", "--payload", "0,1.8", "--out", str(out)])
    assert code == 0
    return out


def test_compare_writes_one_folder_per_controller_and_payload(comparison):
    runs = sorted(p.name for p in comparison.iterdir() if p.is_dir())
    assert runs == sorted(f"{c}_{p}kg" for c in ("ppc", "pid", "funnel") for p in ("0", "1.8"))
    assert (comparison / "errors_0kg.png").exists() and (comparison / "errors_1.8kg.png").exists()


def test_every_summary_number_equals_the_one_recomputed_from_its_trace(comparison):
    with open(comparison / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 * 7
    recomputed = {}
    for row in rows:
        run_dir = row["run_dir"]
        if run_dir not in recomputed:
            recomputed[run_dir] = (recompute(run_dir), read_run(run_dir)[0])
        fresh, saved = recomputed[run_dir]
        j = saved["joints"].index(row["joint"])
        for key in ("rmste", "max_abs_error", "max_error_ratio", "time_outside_bounds_s", "saturation_fraction"):
            assert float(row[key]) == fresh[key][j], (run_dir, key)
        assert row["halted"] == str(fresh["halted"]) and row["collision"] == str(fresh["collision"])
        assert float(row["payload_kg"]) == saved["payload_kg"]


def test_compare_tells_the_story_of_case1(comparison):
    # Simulated Case 1: the proposed law stays inside its bounds without payload, though its start-up
    # transient takes lambda2 out of the domain (docs/case1.md, "Start-up"): the outcome says so.
    ppc = read_run(comparison / "ppc_0kg")[0]
    assert max(ppc["max_error_ratio"]) < 1 and not ppc["halted"]
    assert outcome(ppc) == "domain-left" and outcome(read_run(comparison / "pid_0kg")[0]) == "out-of-bounds"
    halted = read_run(comparison / "funnel_0kg")[0]
    _, arrays = read_run(comparison / "funnel_0kg")
    assert halted["halted"] == bool(np.abs(arrays["e"]).max() > 0.9)  # the halt is the 0.9 rad limit


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "case9"], "unknown task"),
        (["run", "no_such_task.yaml"], "task file 'no_such_task.yaml' not found"),
        (["run", "case1", "--controller", "lqr"], "no default gains"),
        (["run", "case1", "--payload", "3"], "--payload (kg"),
        (["run", "case1", "--gains", "missing.yaml"], "gain set"),
        (["compare", "case1", "--controllers", "ppc,nope"], "nope"),
        (["run", "case1", "--q-noise", "-1"], "argument --q-noise"),
        (["compare", "case1", "--payload", "0,3"], "--payload (kg"),
        (["sweep", "case1", "--points", "1"], "--points"),
        (["tune", "case1", "--trials", "0"], "--trials"),
    ],
)
def test_bad_input_exits_non_zero_with_a_one_line_reason(tmp_path, capsys, argv, message):
    assert main(argv + ["--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_plant_flags_reach_the_plant_and_the_results(tmp_path):
    assert (
        main(
            [
                "run",
                "case1",
                "--controller",
                "pid",
                "--command-delay",
                "--dq-noise",
                "0.01",
                "--out",
                str(tmp_path / "d"),
            ]
        )
        == 0
    )
    saved, arrays = read_run(tmp_path / "d")
    plant = saved["params"]["plant"]
    assert plant["command_delay"] == 1 and plant["dq_noise_std"] == 0.01
    np.testing.assert_array_equal(arrays["tau"][0], 0.0)  # the first command is applied one step late


def test_earlier_results_are_never_overwritten_silently(tmp_path, monkeypatch, capsys):
    out = tmp_path / "r"
    args = ["run", "case1", "--controller", "pid", "--out", str(out)]
    assert main(args) == 0
    before = (out / "results.json").read_text()
    assert main(args) == 2 and "--overwrite" in capsys.readouterr().err
    assert (out / "results.json").read_text() == before
    assert main(args + ["--overwrite"]) == 0
    monkeypatch.chdir(tmp_path)  # default folders: a second run goes next to the first
    assert main(["run", "case1", "--controller", "pid"]) == 0
    assert main(["run", "case1", "--controller", "pid"]) == 0
    assert (tmp_path / "runs" / "case1" / "pid_0kg_seed0" / "results.json").exists()
    assert (tmp_path / "runs" / "case1" / "pid_0kg_seed0_2" / "results.json").exists()


def test_console_script_help():
    result = subprocess.run([sys.executable, "-m", "ppc_gym.cli", "compare", "--help"], capture_output=True, text=True)
    assert result.returncode == 0 and "--controllers" in result.stdout
