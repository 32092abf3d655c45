"""The hindsight row: the best constant gain set for a known payload, found by CMA-ES and cached."""

import json

import pytest

from ppc_gym.experiment import run
from ppc_gym.hindsight import cached_best_constant, judged_score
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.tasks import load_task
from ppc_gym.control.gain_sets import load_gain_set
from dataclasses import replace


def test_the_best_constant_set_beats_its_start_reruns_as_reported_and_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("PPC_GYM_CACHE", str(tmp_path))
    task = load_task("case1")
    row = cached_best_constant(task, 2.2, PlantOptions(), budget_sim_s=300.0)
    hand = load_gain_set("ppc_hand_case1")
    start = judged_score(run(task, hand, payload_kg=2.2)[0])
    assert row["score"] <= start and row["sim_s"] <= 300.0 + 13 * 10.0 + 1e-6  # one population may finish
    gains = replace(hand, values={**hand.values, **row["gains"]})
    rerun = run(task, gains, payload_kg=2.2)[0]
    assert max(rerun["max_error_ratio"]) == pytest.approx(row["worst"], rel=1e-12)
    (entry,) = (tmp_path / "hindsight").glob("*.json")
    assert json.loads(entry.read_text())["worst"] == row["worst"]
    entry.write_text(json.dumps({**row, "worst": -1.0}))  # read back, not recomputed
    assert cached_best_constant(task, 2.2, PlantOptions(), budget_sim_s=300.0)["worst"] == -1.0


def test_the_judged_score_penalises_saturation_past_the_cap_and_broken_bounds():
    ok = {"max_error_ratio": [0.5, 0.7], "saturation_fraction": [0.05, 0.1], "halted": False}
    assert judged_score(ok) == pytest.approx(0.7)
    assert judged_score({**ok, "saturation_fraction": [0.3]}) == pytest.approx(0.7 + 10 * 0.2)
    assert judged_score({**ok, "max_error_ratio": [1.2]}) == pytest.approx(1.2 + 10 * 0.2)


def test_shipped_hindsight_rows_are_the_worst_of_the_shipped_hindsight_json_and_rerun_as_reported():
    """docs/results/tuners_case1's hindsight rows are the worst of its hindsight.json per plant, and the
    gains recorded for the heaviest held-out payload give the recorded worst when run again."""
    import csv

    from ppc_gym.comparison import VARIANTS
    from ppc_gym.data import data_dir

    results = data_dir("tuning").parent / "docs" / "results" / "tuners_case1"
    rows = [r for r in csv.DictReader((results / "leaderboard.csv").open()) if r["tuner"] == "hindsight"]
    best = json.loads((results / "hindsight.json").read_text())
    held_out = json.loads((results / "settings.json").read_text())["held_out_payloads"]
    assert {r["variant"] for r in rows} == {b["variant"] for b in best} == {"ideal", "delay"}
    for row in rows:
        mine = [b for b in best if b["variant"] == row["variant"] and b["payload_kg"] in held_out]
        assert float(row["worst_held_out"]) == max(b["worst"] for b in mine)
    task, hand = load_task("case1"), load_gain_set("ppc_hand_case1")
    heaviest = max((b for b in best if b["variant"] == "ideal"), key=lambda b: b["payload_kg"])
    gains = replace(hand, values={**hand.values, **heaviest["gains"]})
    rerun = run(task, gains, payload_kg=heaviest["payload_kg"], plant_options=VARIANTS["ideal"])[0]
    assert max(rerun["max_error_ratio"]) == pytest.approx(heaviest["worst"], rel=1e-9)


def test_a_schedule_of_equal_pieces_is_the_constant_run_bit_for_bit():
    from ppc_gym.experiment import make_plant
    from ppc_gym.hindsight import SCHEDULE_ENDS_S, run_schedule
    from ppc_gym.tuning.optuna_tuner import SKIP_CLEARANCE

    task, hand = load_task("case1"), load_gain_set("ppc_hand_case1")
    options = PlantOptions(command_delay=1)
    constant = run(task, hand, payload_kg=2.2, plant_options=options, clearance_every=SKIP_CLEARANCE)[0]
    plant = make_plant(task, options)
    scheduled = run_schedule(task, plant, [hand] * (len(SCHEDULE_ENDS_S) + 1), 2.2)
    for key in ("max_error_ratio", "rmste", "saturation_fraction", "halted"):
        assert scheduled[key] == constant[key], key
    paper = load_gain_set("ppc_paper_case1")  # the paper's gains in the first piece only: another run
    other = run_schedule(task, plant, [paper] + [hand] * len(SCHEDULE_ENDS_S), 2.2)
    assert other["max_error_ratio"] != constant["max_error_ratio"]


def test_the_best_schedule_starts_at_the_best_constant_set_never_loses_to_it_and_reruns_as_reported(
    tmp_path, monkeypatch
):
    from ppc_gym.experiment import make_plant
    from ppc_gym.hindsight import cached_best_schedule, run_schedule

    monkeypatch.setenv("PPC_GYM_CACHE", str(tmp_path))
    task, hand = load_task("case1"), load_gain_set("ppc_hand_case1")
    row = cached_best_schedule(task, 2.2, PlantOptions(), budget_sim_s=200.0, constant_budget_sim_s=150.0)
    constant = cached_best_constant(task, 2.2, PlantOptions(), budget_sim_s=150.0)  # cached by the schedule's search
    assert row["constant_worst"] == constant["worst"] and row["score"] <= constant["score"]
    pieces = [replace(hand, values={**hand.values, **p}) for p in row["pieces"]]
    rerun = run_schedule(task, make_plant(task, PlantOptions()), pieces, 2.2)
    assert max(rerun["max_error_ratio"]) == row["worst"]
    assert len(list((tmp_path / "hindsight_schedule").glob("*.json"))) == 1


def test_shipped_schedule_rows_are_the_worst_of_their_json_never_above_the_constant_and_rerun_as_reported():
    """docs/results/tuners_case1's hindsight-schedule rows: the worst over held-out payloads of
    hindsight_schedule.json, each payload's schedule no worse than its constant set, and the schedule recorded
    for the heaviest payload on the delayed plant gives its recorded worst when run again."""
    import csv

    from ppc_gym.comparison import VARIANTS
    from ppc_gym.data import data_dir
    from ppc_gym.experiment import make_plant
    from ppc_gym.hindsight import run_schedule

    results = data_dir("tuning").parent / "docs" / "results" / "tuners_case1"
    rows = [r for r in csv.DictReader((results / "leaderboard.csv").open()) if r["tuner"] == "hindsight-schedule"]
    best = json.loads((results / "hindsight_schedule.json").read_text())
    held_out = json.loads((results / "settings.json").read_text())["held_out_payloads"]
    assert {r["variant"] for r in rows} == {b["variant"] for b in best} == {"ideal", "delay"}
    for row in rows:
        mine = [b for b in best if b["variant"] == row["variant"] and b["payload_kg"] in held_out]
        assert float(row["worst_held_out"]) == max(b["worst"] for b in mine)
    assert all(b["worst"] <= b["constant_worst"] for b in best)
    heaviest = max((b for b in best if b["variant"] == "delay"), key=lambda b: b["payload_kg"])
    hand = load_gain_set("ppc_hand_case1")
    pieces = [replace(hand, values={**hand.values, **p}) for p in heaviest["pieces"]]
    task = load_task("case1")
    rerun = run_schedule(task, make_plant(task, VARIANTS["delay"]), pieces, heaviest["payload_kg"])
    assert max(rerun["max_error_ratio"]) == pytest.approx(heaviest["worst"], rel=1e-9)


def test_the_shipped_schedules_for_2_2_kg_serve_every_lighter_payload_and_the_1_8_kg_one_does_not_reach_2_2():
    """docs/tuners.md: the schedule found for 2.2 kg (ideal plant), run unchanged at every payload of the
    comparison, is never worse there than at 2.2 kg (one schedule serves every payload: the law can reach its
    figure without knowing the payload); the one found for 1.8 kg, the heaviest training payload, is worse at
    2.2 kg than the 2.2 kg one by more than 0.1 (fitted to what a tuner may see, it does not extrapolate)."""
    from ppc_gym.comparison import VARIANTS
    from ppc_gym.data import data_dir
    from ppc_gym.experiment import make_plant
    from ppc_gym.hindsight import run_schedule

    results = data_dir("tuning").parent / "docs" / "results" / "tuners_case1"
    best = {
        b["payload_kg"]: b
        for b in json.loads((results / "hindsight_schedule.json").read_text())
        if b["variant"] == "ideal"
    }
    hand, task = load_gain_set("ppc_hand_case1"), load_task("case1")
    plant = make_plant(task, VARIANTS["ideal"])

    def worst(source_kg: float, payload_kg: float) -> float:
        pieces = [replace(hand, values={**hand.values, **p}) for p in best[source_kg]["pieces"]]
        return max(run_schedule(task, plant, pieces, payload_kg)["max_error_ratio"])

    at_heaviest = best[2.2]["worst"]
    assert all(worst(2.2, kg) <= at_heaviest + 1e-9 for kg in best if kg < 2.2)
    assert worst(1.8, 2.2) > at_heaviest + 0.1
