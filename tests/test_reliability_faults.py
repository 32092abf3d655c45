"""Interruptions at any moment leave nothing that later reads as complete: an interrupted comparison
over earlier results keeps no summary of runs it has begun to replace."""

import csv
import json

import pytest

from ppc_gym import runs
from ppc_gym.plant.sim import PlantOptions


def test_an_interrupted_compare_over_earlier_results_leaves_no_stale_summary(tmp_path, monkeypatch):
    out = tmp_path / "compare"
    runs.compare("case1", ["ppc", "pid"], [0.0], out, figures=True)
    assert (out / "summary.csv").exists() and (out / "errors_0kg.png").exists()
    real_run_one, started = runs.run_one, []

    def run_then_interrupt(task, controller, gains, payload, seed, run_dir, **kwargs):
        if started:  # the second run of the new comparison: Ctrl-C
            raise KeyboardInterrupt
        started.append(run_dir)
        return real_run_one(task, controller, gains, payload, seed, run_dir, **kwargs)

    monkeypatch.setattr(runs, "run_one", run_then_interrupt)
    with pytest.raises(KeyboardInterrupt):  # the same folder again, now with encoder noise (other results)
        runs.compare("case1", ["ppc", "pid"], [0.0], out, options=PlantOptions(q_noise_std=0.002))
    replaced = json.loads((out / "ppc_0kg" / "results.json").read_text())
    assert replaced["params"]["plant"]["q_noise_std"] > 0  # the first run folder is the new one
    summary = out / "summary.csv"
    if summary.exists():  # a summary that stayed must describe the folders as they are now
        rows = {r["controller"]: r for r in csv.DictReader(summary.open()) if r["joint"] == "S0"}
        assert float(rows["ppc"]["rmste"]) == pytest.approx(replaced["rmste"][0])
    assert not (out / "errors_0kg.png").exists()  # the old overlay figure is no longer the runs'


def test_compare_over_earlier_results_keeps_only_its_own_runs(tmp_path):
    """`compare --overwrite` with fewer controllers or payloads: the earlier comparison's other run folders
    go too, so the folder and its summary.csv describe the same runs."""
    out = tmp_path / "compare"
    runs.compare("case1", ["ppc", "pid"], [0.0, 1.8], out, figures=False)
    runs.compare("case1", ["ppc"], [0.0], out, figures=False)
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["ppc_0kg"]
    with open(out / "summary.csv") as fh:
        assert {(r["controller"], r["payload_kg"]) for r in csv.DictReader(fh)} == {("ppc", "0.0")}
