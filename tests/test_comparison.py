"""The tuner comparison: held-out split, budget accounting, a user's own tuner, and the leaderboard
recomputed from the run folders alone."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import numpy as np
import pytest

from ppc_gym.comparison import HELD_OUT_PAYLOADS, TRAIN_PAYLOADS, Settings, compare_tuners
from ppc_gym.results import read_run
from ppc_gym.tuning.tuners import Tuned, make_tuner, paper_gains, register

SEEN: list[tuple[float, ...]] = []  # training payloads each spy tuner was handed


@register("test-spy")
class Spy:
    """A user's tuner in a few lines: double the paper's c, and note what it was shown."""

    stochastic = True

    def tune(self, problem):
        SEEN.append(problem.train_payloads)
        paper = paper_gains(problem.task)
        c = [2.0 * v for v in paper.values["c"]]
        return Tuned(
            gains=replace(paper, name="spy", values={**paper.values, "c": c}),
            sim_s=problem.budget_sim_s,
            evaluations=1,
            progress=[(problem.budget_sim_s, 1.0)],
        )


@register("test-greedy")
class Greedy:
    stochastic = False

    def tune(self, problem):
        return Tuned(gains=paper_gains(problem.task), sim_s=2 * problem.budget_sim_s)


def test_default_held_out_payloads_never_equal_a_training_one_and_cover_the_range():
    assert not set(HELD_OUT_PAYLOADS) & set(TRAIN_PAYLOADS)
    assert min(HELD_OUT_PAYLOADS) > 0 and max(HELD_OUT_PAYLOADS) == 2.2  # beyond anything tuned on


@pytest.mark.parametrize(
    "bad, message",
    [
        ({"held_out_payloads": (0.3, 1.8)}, "differ from every training payload"),
        ({"train_payloads": (0.0, 9.0)}, r"train_payloads entry \(kg, the task's max_payload_kg is 2.2\) .*got 9.0"),
        ({"held_out_payloads": (float("nan"),)}, r"held_out_payloads entry \(kg, .* must be a finite number .*got nan"),
        ({"variants": ("ideal", "wobbly")}, "plant variant must be one of"),
        ({"budget_sim_s": 0.0}, "budget_sim_s must be a positive"),
        ({"seeds": ()}, "at least one seed"),
    ],
)
def test_settings_reject_bad_input_naming_it(bad, message):
    with pytest.raises(ValueError, match=message):
        Settings(task="case1", **bad)


def test_unknown_tuner_is_named_with_the_choices():
    with pytest.raises(ValueError, match=r"unknown tuner 'nope'.*paper"):
        make_tuner("nope")
    with pytest.raises(ValueError, match="cannot load"):
        make_tuner("ppc_gym.comparison:NoSuchTuner")


def test_a_tuner_over_its_budget_is_refused(tmp_path):
    settings = Settings(
        task="case1",
        tuners=("test-greedy",),
        seeds=(0,),
        variants=("ideal",),
        held_out_payloads=(1.2,),
        budget_sim_s=30.0,
        jobs=1,
    )  # it spends 60 s: past a trial
    with pytest.raises(ValueError, match="over the budget"):
        compare_tuners(settings, tmp_path / "out", make_figures=False)


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    out = tmp_path_factory.mktemp("tuners") / "case1"
    SEEN.clear()
    settings = Settings(
        task="case1",
        tuners=("paper", "hand", "test-spy"),
        seeds=(0, 1),
        variants=("ideal", "delay"),
        train_payloads=(0.0, 1.8),
        held_out_payloads=(1.2, 2.2),
        budget_sim_s=40.0,
        jobs=2,
    )
    board = compare_tuners(settings, out)
    return settings, board, out


def test_stochastic_tuners_run_per_seed_and_see_only_the_training_payloads(comparison):
    settings, board, out = comparison
    assert SEEN == [(0.0, 1.8), (0.0, 1.8)]  # one call per seed, never a held-out payload
    assert sorted(p.name for p in (out / "tuners").iterdir()) == [
        "hand_seed0",
        "paper_seed0",
        "test-spy_seed0",
        "test-spy_seed1",
    ]
    for run in (out / "runs").glob("*/*/*"):
        results = json.loads((run / "results.json").read_text())
        assert results["held_out"] == (results["payload_kg"] not in settings.train_payloads)
    assert len(list((out / "runs").glob("*/*/*/results.json"))) == 4 * 2 * 4  # results x variants x payloads


def _recomputed(out, tuner: str, variant: str) -> dict:
    """Leaderboard figures of one tuner x variant straight from the traces, per seed then median; the
    worst-case condition is, per seed, the largest figure over the conditions (held runs summed)."""
    if variant == "worst-case":
        conditions = sorted({p.name for p in (out / "runs").glob(f"{tuner}_seed*/*")})
        per_condition = [_per_seed(out, tuner, v) for v in conditions]
        rows = [
            {k: (sum if k == "held_payloads" else max)(c[seed][k] for c in per_condition) for k in per_condition[0][0]}
            for seed in range(len(per_condition[0]))
        ]
    else:
        rows = _per_seed(out, tuner, variant)
    return {k: float(np.median([r[k] for r in rows])) for k in rows[0]}


def _per_seed(out, tuner: str, variant: str) -> list[dict]:
    per_seed = {}
    for run in sorted((out / "runs").glob(f"{tuner}_seed*/{variant}/*")):
        results, a = read_run(run)
        judged = a["t"] >= results["t_u"]
        ratio = np.abs(a["e"][judged]) / np.asarray(results["w1"])
        effort = a["tau"] / np.asarray(results["params"]["plant"]["effort_limit"])
        dt = a["t"][1] - a["t"][0]
        per_seed.setdefault(results["tuner_seed"], []).append(
            {
                "held_out": results["held_out"],
                "worst": ratio.max(),
                "rmste": np.mean(np.sqrt(np.mean(a["e"] ** 2, axis=0)) / results["w1"]),
                "effort": np.sqrt(np.mean(effort**2)),
                "domain": a["domain_violation"].any(axis=1).sum() * dt,
            }
        )
    rows = [
        {
            "worst_held_out": max(r["worst"] for r in runs if r["held_out"]),
            "worst_train": max(r["worst"] for r in runs if not r["held_out"]),
            "held_payloads": sum(r["worst"] < 1 for r in runs),
            "rmste_over_w1": np.mean([r["rmste"] for r in runs]),
            "rms_effort": np.mean([r["effort"] for r in runs]),
            "outside_domain_s": np.mean([r["domain"] for r in runs]),
        }
        for _, runs in sorted(per_seed.items())
    ]
    return rows


def test_leaderboard_csv_recomputes_from_the_run_folders(comparison):
    settings, board, out = comparison
    with open(out / "leaderboard.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {(r["tuner"], r["variant"]) for r in rows} == {
        (t, v) for t in ("paper", "hand", "test-spy") for v in ("ideal", "delay", "worst-case")
    }
    for row in rows:
        expected = _recomputed(out, row["tuner"], row["variant"])
        for key, value in expected.items():
            assert float(row[key]) == pytest.approx(value, rel=1e-9, abs=1e-12), (row["tuner"], row["variant"], key)
    spy = next(r for r in rows if r["tuner"] == "test-spy" and r["variant"] == "ideal")
    assert int(spy["seeds"]) == 2 and float(spy["tuning_sim_s"]) == 40.0
    # the figures each results.json stores (what the report reads) are those of its trace, exactly
    from ppc_gym.comparison import per_seed_rows

    def nan_as_none(rows):
        return [{k: None if isinstance(v, float) and v != v else v for k, v in r.items()} for r in rows]

    assert nan_as_none(per_seed_rows(out)) == nan_as_none(per_seed_rows(out, recompute=True))


def test_leaderboard_tells_the_tuners_apart(comparison):
    """On Case 1 the paper's gains break their bounds at held-out 2.2 kg; the shipped hand set does not."""
    settings, board, out = comparison
    ideal = {r["tuner"]: r for r in board if r["variant"] == "ideal"}
    assert ideal["paper"]["worst_held_out"] > 1.0 > ideal["hand"]["worst_held_out"]
    assert board[0]["variant"] == "ideal" and board[0]["worst_held_out"] == min(
        r["worst_held_out"] for r in ideal.values()
    )
    assert (out / "leaderboard.md").read_text().count("\n| ") == len(board) + 1  # header + a row per entry
    for name in ("worst_error_vs_payload.png", "tuning_progress.png", "accuracy_vs_effort.png"):
        assert (out / name).stat().st_size > 10_000


def test_hand_tuner_reports_the_runs_its_file_records():
    from ppc_gym.tasks import load_task
    from ppc_gym.tuning.tuners import TuningProblem

    tuned = make_tuner("hand").tune(TuningProblem(task=load_task("case1"), train_payloads=(0.0, 1.8), budget_sim_s=1.0))
    assert tuned.evaluations == tuned.gains.provenance["runs"] > 0
    assert tuned.sim_s == tuned.evaluations * 10.0 and "paper" in tuned.notes


def test_optuna_spends_its_budget_on_the_training_payloads_only(tmp_path, monkeypatch):
    """Budget accounting: the search's simulated seconds are the sum of its runs, within the budget, and
    every run it made was at a training payload."""
    import ppc_gym.tuning.optuna.objective as optuna_tuner  # where the Objective calls run_payload

    ran = []
    real = optuna_tuner.run_payload

    def spy(task, gains, payload, plant_options, plant=None):
        ran.append(payload)
        return real(task, gains, payload, plant_options, plant)

    monkeypatch.setattr(optuna_tuner, "run_payload", spy)
    settings = Settings(
        task="case1",
        tuners=("optuna",),
        seeds=(0,),
        variants=("ideal",),
        held_out_payloads=(2.2,),
        budget_sim_s=60.0,
        jobs=1,
    )
    compare_tuners(settings, tmp_path / "out", make_figures=False)
    record = json.loads((tmp_path / "out" / "tuners" / "optuna_seed0" / "tuning.json").read_text())
    assert set(ran) <= {0.0, 1.8} and len(ran) >= 3
    assert record["sim_s"] == pytest.approx(10.0 * len(ran), rel=1e-3) and record["sim_s"] <= 60.0 + 2 * 10.01
    assert record["evaluations"] >= 2 and record["progress"][-1][0] == pytest.approx(record["sim_s"])


@pytest.mark.slow
def test_readme_leaderboard_reruns_as_shipped(tmp_path):
    """`ppc-gym compare-tuners case1` with the shipped settings (several minutes) gives the leaderboard the
    docs/tuners.md quotes, docs/results/tuners_case1/leaderboard.csv, figure for figure (wall times aside)."""
    from ppc_gym.data import data_dir

    shipped_dir = data_dir("tuning").parent / "docs" / "results" / "tuners_case1"
    settings = json.loads((shipped_dir / "settings.json").read_text())
    settings = Settings(**{k: tuple(v) if isinstance(v, list) else v for k, v in settings.items()})
    compare_tuners(settings, tmp_path / "out", make_figures=False)
    with open(shipped_dir / "leaderboard.csv") as fh:
        shipped = {(r["tuner"], r["variant"]): r for r in csv.DictReader(fh)}
    with open(tmp_path / "out" / "leaderboard.csv") as fh:
        rerun = {(r["tuner"], r["variant"]): r for r in csv.DictReader(fh)}
    assert rerun.keys() == shipped.keys()
    for key, row in shipped.items():
        for field, value in row.items():
            if field in ("tuning_wall_s", "tuner", "variant"):
                continue
            if field in ("contact", "tied_with"):
                assert rerun[key][field] == value, (key, field)
                continue
            assert float(rerun[key][field]) == pytest.approx(float(value), rel=1e-9, nan_ok=True), (key, field)
