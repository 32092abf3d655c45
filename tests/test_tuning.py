"""Optuna tuning in one process: the paper's trial, resume (also after an interrupt in it), the budget,
the recorded cost and safety, constraints, exact pruning, CMA-ES; many workers: test_distributed_tuning."""

import os
import signal

import numpy as np
import optuna
import pytest
import yaml

from ppc_gym.cli import main
from ppc_gym.data import data_file
from ppc_gym.control.gain_sets import load_gain_set
from ppc_gym.tasks import load_task
from ppc_gym.tuning.optuna_tuner import (
    Budget,
    Objective,
    best_trial,
    load_search_space,
    rank,
    safety_tier,
    score,
    search,
    trial_counts,
    worker_seed,
)


def test_score_penalises_a_broken_bound_and_a_halt():
    inside = {"rmste": [0.01, 0.02], "w1": [0.05, 0.05], "max_error_ratio": [0.5, 0.9], "halted": False}
    broken = {**inside, "max_error_ratio": [0.5, 1.5]}
    halted = {**inside, "halted": True}
    assert score(inside, 10) == pytest.approx(0.3)
    assert score(broken, 10) == pytest.approx(0.3 + 5.0)
    assert score(halted, 10) == pytest.approx(0.3 + 10.0)


def test_search_space_errors_name_the_key(tmp_path):
    bad = tmp_path / "space.yaml"
    bad.write_text("controller: ppc\nbase: ppc_paper_case1\na: [5, 1]\nc: [1, 2]\nw2: [1, 2]\npayloads: [0]\n")
    with pytest.raises(ValueError, match="'a'"):
        load_search_space(bad)
    good = "controller: ppc\nbase: ppc_paper_case1\na: [1, 5]\nc: [1, 2]\nw2: [1, 2]\npayloads: [0]\n"
    bad.write_text(good)
    with pytest.raises(ValueError, match="space.yaml: missing key 'violation_penalty'"):
        load_search_space(bad)
    bad.write_text(good + "violation_penalty: 10\ntarget_error_ratio: 1.5\n")
    with pytest.raises(
        ValueError, match="space.yaml: key 'target_error_ratio': expected a number less than or equal to 1, given 1.5"
    ):
        load_search_space(bad)
    bad.write_text(good + "violation_penalty: 10\nsampler: tpe\n")
    with pytest.raises(ValueError, match="space.yaml: unknown key 'sampler'; known: .*'violation_penalty'"):
        load_search_space(bad)
    assert load_search_space("ppc_default")["payloads"] == [0.0, 1.8]


def small_space(tmp_path, payloads=(0.0,)):
    space = tmp_path / "space.yaml"
    body = yaml.safe_load(data_file("tuning", "search/ppc_default.yaml").read_text())
    body["payloads"] = list(payloads)
    space.write_text(yaml.safe_dump(body))
    return space


def param_sets(study):
    return [tuple(sorted(t.params.items())) for t in study.trials if t.params]


def test_tune_starts_from_the_paper_and_resumes(tmp_path, capsys):
    args = ["tune", "case1", "--space", str(small_space(tmp_path)), "--out", str(tmp_path / "t")]
    assert main(args + ["--trials", "2"]) == 0
    assert main(args + ["--trials", "4"]) == 0  # same SQLite study: resumed up to the study's budget of 4
    import optuna

    study = optuna.load_study(study_name="case1_space", storage=f"sqlite:///{tmp_path / 't' / 'optuna.db'}")
    assert trial_counts(study).get("COMPLETE", 0) + trial_counts(study).get("PRUNED", 0) == 4
    assert len(set(param_sets(study))) == len(param_sets(study))  # the resumed sampler repeated nothing
    paper = load_gain_set("ppc_paper_case1").values
    paper_trials = [t for t in study.trials if t.user_attrs.get("paper")]
    assert len(paper_trials) == 1 and [paper_trials[0].params[f"a_{j}"] for j in range(7)] == paper["a"]
    best = load_gain_set(tmp_path / "t" / "best_gains.yaml")
    chosen, _ = best_trial(study)
    assert best.controller == "ppc"
    assert np.allclose(best.values["c"], [chosen.params[f"c_{j}"] for j in range(7)])
    assert (tmp_path / "t" / "tuning_curve.png").exists()
    assert (tmp_path / "t" / "evaluation" / "summary.csv").exists()
    # the tuned set is judged on payloads the search never ran (it ran 0 kg only), up to 2.2 kg
    evaluated = {p.name for p in (tmp_path / "t" / "evaluation").iterdir() if p.is_dir()}
    assert {"best_gains_0kg", "best_gains_0.3kg", "best_gains_2.2kg", "ppc_2.2kg"} <= evaluated
    printed = capsys.readouterr().out
    assert "paper's gains: 0." in printed and "held out (never run while tuning)" in printed


def test_resume_after_an_interrupt_in_the_papers_trial(tmp_path, monkeypatch, capsys):
    import ppc_gym.tuning.optuna.objective as tuner  # where the Objective calls run_payload

    real, calls = tuner.run_payload, []

    def interrupted_once(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(tuner, "run_payload", interrupted_once)
    args = ["tune", "case1", "--space", str(small_space(tmp_path)), "--trials", "3", "--out", str(tmp_path / "t")]
    assert main(args) == 130  # interrupted, as by Ctrl-C
    assert main(args) == 0
    import optuna

    study = optuna.load_study(study_name="case1_space", storage=f"sqlite:///{tmp_path / 't' / 'optuna.db'}")
    paper = [t for t in study.trials if t.user_attrs.get("paper")]
    assert [t.state.name for t in paper] == ["FAIL", "COMPLETE"]  # enqueued again once, after the failure
    assert trial_counts(study).get("FAIL") == 1
    assert trial_counts(study).get("COMPLETE", 0) + trial_counts(study).get("PRUNED", 0) == 3
    assert f"paper's gains: {paper[1].value:.4f}" in capsys.readouterr().out
    assert (tmp_path / "t" / "evaluation" / "summary.csv").exists()


def test_search_records_cost_and_safety_and_stops_at_the_sim_budget():
    space = load_search_space("ppc_default")
    study, best = search(load_task("case1"), space, budget_sim_s=200.0, seed=1)
    finished = [t for t in study.trials if t.state.name in ("COMPLETE", "PRUNED")]
    spent = [t.user_attrs["sim_s"] for t in finished]
    assert sum(spent[:-1]) < 200.0 <= sum(spent)  # stopped by the trial that reached the budget
    for t in finished:
        attrs = t.user_attrs
        runs = 2 if t.state.name == "COMPLETE" else len(t.intermediate_values)
        assert attrs["sim_s"] == pytest.approx(10.0 * runs, abs=0.01)  # pruned trials count what they ran
        assert attrs["unsafe"] == (attrs["worst_error_ratio"] >= 1 or attrs["domain_fraction"] > 0)
        assert t.constraints == pytest.approx(
            {"bound": attrs["worst_error_ratio"] - 1, "domain": attrs["domain_fraction"]}
        )
        if t.state.name == "COMPLETE":
            assert attrs["score"] == pytest.approx(t.value)
    chosen, _ = best_trial(study)
    assert min(rank(t) for t in study.trials if t.state.name == "COMPLETE") == rank(chosen)
    assert np.allclose(best.values["a"], [chosen.params[f"a_{j}"] for j in range(7)])


def test_pruning_loses_nothing_a_pruned_trial_run_in_full_is_no_better():
    task, space = load_task("case1"), load_search_space("ppc_default")
    study, _ = search(task, space, n_trials=10, seed=2)
    pruned = [t for t in study.trials if t.state.name == "PRUNED"]
    assert pruned and all(len(t.intermediate_values) < 2 for t in pruned)
    best = rank(best_trial(study)[0])
    objective = Objective(task, space, space["payloads"], None, Budget(1, None), "check", True, prune=False)
    for t in pruned[:3]:
        full = optuna.create_study()
        full.enqueue_trial(t.params)
        full.optimize(objective, n_trials=1)
        assert rank(full.trials[0]) > best


@pytest.mark.parametrize("kind", [{"sampler": "cmaes"}, {"sampler": "tpe", "constrained": False}])
def test_cmaes_and_plain_tpe_penalise_what_constrained_tpe_constrains(kind):
    task, space = load_task("case1"), load_search_space("ppc_default")
    tpe, _ = search(task, space, n_trials=1, payloads=[0.0], sampler="tpe")
    other, _ = search(task, space, n_trials=2, payloads=[0.0], **kind)
    paper_tpe, paper_other = (next(t for t in s.trials if t.user_attrs.get("paper")) for s in (tpe, other))
    assert paper_tpe.user_attrs["domain_fraction"] > 0  # the paper's gains leave the domain in the start-up
    assert paper_other.value - paper_tpe.value == pytest.approx(
        float(space["violation_penalty"]) * paper_tpe.user_attrs["domain_fraction"]
    )
    assert paper_tpe.constraints and not paper_other.constraints
    expected = optuna.samplers.CmaEsSampler if kind["sampler"] == "cmaes" else optuna.samplers.TPESampler
    assert isinstance(other.sampler, expected)


def test_a_target_error_ratio_below_one_keeps_a_margin():
    space = {**load_search_space("ppc_default"), "target_error_ratio": 0.5}
    study, _ = search(load_task("case1"), space, n_trials=3, payloads=[0.0], seed=3)
    for t in study.trials:
        worst = t.user_attrs["worst_error_ratio"]
        assert t.constraints["bound"] == pytest.approx(worst - 0.5)
        assert t.user_attrs["within_target"] == (worst < 0.5)
        assert t.user_attrs["unsafe"] == (worst >= 1 or t.user_attrs["domain_fraction"] > 0)  # the bound is still 1


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({}, "n_trials or budget_sim_s"),
        ({"n_trials": 0}, "n_trials"),
        ({"budget_sim_s": -1.0}, "budget_sim_s"),
        ({"n_trials": 2, "sampler": "random"}, "sampler must be one of"),
        ({"n_trials": 2, "payloads": []}, "payloads"),
    ],
)
def test_search_rejects_bad_arguments_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        search(load_task("case1"), load_search_space("ppc_default"), **kwargs)


def test_sampler_seeds_differ_per_worker_and_per_resume():
    seeds = {worker_seed(0, w, before) for w in ("0", "1", "host:12") for before in (0, 5)}
    assert len(seeds) == 6 and worker_seed(0, "1", 5) == worker_seed(0, "1", 5)


def test_safety_tiers_put_the_bound_first_then_the_target_then_the_domain():
    def attrs(worst, domain=0.0, target=1.0, halted=False):
        return {
            "worst_error_ratio": worst,
            "domain_fraction": domain,
            "within_target": worst < target,
            "halted": halted,
        }

    assert safety_tier(attrs(0.5)) == 0
    assert safety_tier(attrs(0.5, domain=0.01)) == 1
    assert safety_tier(attrs(0.7, target=0.6)) == safety_tier(attrs(0.7, 0.01, target=0.6)) == 2
    assert safety_tier(attrs(1.0)) == safety_tier(attrs(0.5, halted=True)) == safety_tier({}) == 3


def test_margin_objective_adds_the_worst_ratio_and_unknown_objectives_are_named(tmp_path):
    from ppc_gym.tuning.optuna_tuner import load_search_space, score

    results = {"rmste": [0.01, 0.02], "w1": [0.05, 0.05], "max_error_ratio": [0.4, 0.7], "halted": False}
    assert score(results, 10.0) == pytest.approx(0.3)
    assert score(results, 10.0, objective="margin") == pytest.approx(0.3 + 0.7)
    assert score(results, 10.0, objective="worst") == pytest.approx(0.7)  # the judged figure alone
    saturated = {**results, "saturation_fraction": [0.05, 0.3]}
    assert score(saturated, 10.0, objective="worst", saturation_cap=0.1) == pytest.approx(0.7 + 10.0 * 0.2)
    assert score(saturated, 10.0, objective="worst", saturation_cap=0.5) == pytest.approx(0.7)
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        data_file("tuning", "search/ppc_default.yaml").read_text().replace("objective: rmste", "objective: speed")
    )
    with pytest.raises(
        ValueError, match=r"bad.yaml: key 'objective': expected 'rmste', 'margin' or 'worst', given 'speed'"
    ):
        load_search_space(bad)


class _InterruptInAsk(optuna.samplers.RandomSampler):
    """Ctrl-C arrives inside study.ask(), after the trial was created: where Optuna's own handling of
    the objective's exceptions cannot reach it."""

    def before_trial(self, study, trial):
        if trial.number == 1:
            os.kill(os.getpid(), signal.SIGINT)
        super().before_trial(study, trial)


def test_ctrl_c_inside_the_sampler_leaves_no_trial_running():
    from ppc_gym.tuning.optuna_tuner import Budget, _work

    study = optuna.create_study(sampler=_InterruptInAsk(seed=0))
    ran = []

    def objective(trial):
        ran.append(trial.number)
        return trial.suggest_float("x", 0.0, 1.0)

    with pytest.raises(KeyboardInterrupt):
        _work(study, objective, Budget(n_trials=5, sim_s=None), None)
    states = [t.state.name for t in study.get_trials(deepcopy=False)]
    assert states == ["COMPLETE", "FAIL"] and ran == [0]  # trial 1 never ran its objective, and ended FAIL


def test_the_cmaes_sampler_that_keeps_pruned_copies_samples_what_optunas_does():
    """optuna_tuner's CMA-ES copies each pruned trial once; the search is Optuna's, trial for trial."""
    import optuna

    from ppc_gym.tuning.optuna_tuner import make_sampler

    def objective(trial):
        x = [trial.suggest_float(f"x{i}", 1e-2, 1e2, log=True) for i in range(4)]
        value = 0.0
        for step, xi in enumerate(x):
            value += (np.log(xi) - step) ** 2
            trial.report(value, step)
            if value > 4.0 and trial.number > 3:
                raise optuna.TrialPruned()  # most trials end here, as in the tuners' exact pruning
        return value

    x0 = {f"x{i}": 1.0 for i in range(4)}
    searches = []
    for sampler in (
        make_sampler("cmaes", 7, x0),
        optuna.samplers.CmaEsSampler(x0=x0, seed=7, consider_pruned_trials=True),
    ):
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        study = optuna.create_study(sampler=sampler)
        study.optimize(objective, n_trials=60)
        searches.append([(t.state, t.params) for t in study.trials])
    assert type(make_sampler("cmaes", 7, x0)) is not optuna.samplers.CmaEsSampler
    assert sum(state == optuna.trial.TrialState.PRUNED for state, _ in searches[0]) > 20
    assert searches[0] == searches[1]
