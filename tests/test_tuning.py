"""Optuna tuning: seeded with the paper's gains, resumable SQLite study, gain set round trip."""
import numpy as np
import pytest
import yaml

from ppc_gym.cli import main
from ppc_gym.data import data_file
from ppc_gym.tuning.gains import load_gain_set
from ppc_gym.tuning.optuna_tuner import load_search_space, score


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
    assert load_search_space("ppc_default")["payloads"] == [0.0, 1.8]


def test_tune_starts_from_the_paper_and_resumes(tmp_path, capsys):
    space = tmp_path / "space.yaml"
    body = yaml.safe_load(data_file("tuning", "search/ppc_default.yaml").read_text())
    body["payloads"] = [0.0]
    space.write_text(yaml.safe_dump(body))
    args = ["tune", "case1", "--space", str(space), "--trials", "2", "--out", str(tmp_path / "t")]
    assert main(args) == 0
    assert main(args) == 0  # same SQLite study: resumed, not restarted
    import optuna

    study = optuna.load_study(study_name="case1_space", storage=f"sqlite:///{tmp_path / 't' / 'optuna.db'}")
    assert len(study.trials) == 4
    paper = load_gain_set("ppc_paper_case1").values
    assert [study.trials[0].params[f"a_{j}"] for j in range(7)] == paper["a"]
    best = load_gain_set(tmp_path / "t" / "best_gains.yaml")
    assert best.controller == "ppc"
    assert np.allclose([best.values["c"][j] for j in range(7)], [study.best_params[f"c_{j}"] for j in range(7)])
    assert (tmp_path / "t" / "tuning_curve.png").exists()
    assert (tmp_path / "t" / "evaluation" / "summary.csv").exists()
