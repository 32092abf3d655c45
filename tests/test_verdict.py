"""The verdict's statistics (ppc_gym.verdict), the README's conclusions held to the shipped per-seed
data, and the comparison's reproducibility on a loaded machine."""

from __future__ import annotations

import csv
import hashlib
import json
import multiprocessing
import re
from pathlib import Path

import numpy as np
import pytest

from ppc_gym.results import read_run
from ppc_gym.comparison import BOUND_ROWS
from ppc_gym.verdict import ALPHA, median_interval, p_value, pairwise, ranking, supported

ROOT = Path(__file__).parents[1]
SHIPPED = ROOT / "docs" / "results" / "tuners_case1"
# A conclusion the docs state, as a marker beside its sentence: <!-- claim: VARIANT BETTER < WORSE -->, about
# docs/results/tuners_case1, or <!-- claim: FOLDER/VARIANT BETTER < WORSE --> about docs/results/FOLDER
CLAIM = re.compile(r"<!-- claim: (\S+) (\S+) < (\S+) -->")
PAGES = ("README.md", "docs/tuners.md", "docs/rl.md", "docs/shelf.md", "docs/pick.md")


def shipped_rows(folder: Path = SHIPPED) -> list[dict]:
    with open(folder / "per_seed.csv") as fh:
        return list(csv.DictReader(fh))


def stated_claims() -> list[tuple[str, Path, str, str, str]]:
    """(page, results folder, variant, better, worse) for every marked conclusion."""
    claims = []
    for page in PAGES:
        for where, better, worse in (m.groups() for m in CLAIM.finditer((ROOT / page).read_text())):
            folder, _, variant = where.rpartition("/")
            claims.append((page, SHIPPED.parent / folder if folder else SHIPPED, variant, better, worse))
    return claims


def test_the_docs_state_conclusions_and_each_is_supported_by_the_shipped_seeds():
    claims = stated_claims()
    assert len(claims) >= 3, "README.md and docs/tuners.md mark their conclusions with <!-- claim: ... -->"
    assert any(folder != SHIPPED for _, folder, *_ in claims), "the shelf's conclusions are marked too (docs/rl.md)"
    for page, folder, variant, better, worse in claims:
        rows = shipped_rows(folder)
        holds, evidence = supported(rows, variant, better, worse)
        assert holds, (
            f"{page} claims {better} beats {worse} on the {variant} plant; the seeds in {folder.name} say: {evidence}"
        )
        # the same data must refute the claim turned round: the check can fail
        assert not supported(rows, variant, worse, better)[0]


def test_the_shipped_leaderboard_ranks_are_those_of_its_per_seed_data():
    rows = shipped_rows()
    with open(SHIPPED / "leaderboard.csv") as fh:
        board = list(csv.DictReader(fh))
    from ppc_gym.verdict import per_tuner_values

    assert {r["variant"] for r in rows} == {r["variant"] for r in board}
    for variant in {r["variant"] for r in board}:
        ranks = ranking(per_tuner_values(rows, variant))
        for r in (r for r in board if r["variant"] == variant and r["tuner"] not in BOUND_ROWS):
            assert int(float(r["rank"])) == ranks[r["tuner"]]["rank"], (variant, r["tuner"])
            assert float(r["worst_held_out_ci_low"]) == pytest.approx(ranks[r["tuner"]]["ci_low"], rel=1e-12)


def test_stochastic_seeds_get_a_bootstrap_interval_that_is_reproducible():
    x = [0.80, 0.83, 0.79, 0.90, 0.85, 0.81, 0.84, 0.88, 0.82, 0.86]
    m, low, high = median_interval(x)
    assert m == np.median(x) and low < m < high and (low, high) == median_interval(x)[1:]
    assert median_interval([0.9]) == (0.9, 0.9, 0.9)  # a deterministic tuner is its own interval


def test_tests_separate_what_differs_and_tie_what_does_not():
    rng = np.random.default_rng(1)
    low, same, high = rng.normal(0.8, 0.01, 10), rng.normal(0.8, 0.01, 10), rng.normal(0.9, 0.01, 10)
    assert p_value(low, high) < 1e-3 and p_value(low, same) > ALPHA
    assert p_value([0.95], low) == pytest.approx(2 / 2**10)  # all ten seeds below a constant: exact Wilcoxon
    assert p_value([0.95], [0.95]) == 1.0 and p_value([0.9], [0.95]) == 0.0
    ranks = ranking({"a": list(low), "b": list(same), "c": list(high), "d": [1.2]})
    assert ranks["a"]["rank"] == ranks["b"]["rank"] == 1 and ranks["a"]["tied_with"] == ["b"]
    assert ranks["c"]["rank"] == 3 and ranks["d"]["rank"] == 4
    p = pairwise({"a": list(low), "b": list(same), "c": list(high)})
    assert p["a", "c"] == p["c", "a"] >= p_value(low, high)  # Holm only raises p-values


def _hog(stop):
    while not stop.is_set():
        pass


@pytest.fixture
def cpu_hogs():
    """Both cores kept busy while the test runs."""
    stop = multiprocessing.Event()
    procs = [multiprocessing.Process(target=_hog, args=(stop,), daemon=True) for _ in range(2)]
    for p in procs:
        p.start()
    yield
    stop.set()
    for p in procs:
        p.join(5)
        if p.is_alive():
            p.kill()


def _short(out: Path):
    from ppc_gym.comparison import Settings, compare_tuners

    settings = Settings(
        task="case1",
        tuners=("paper", "optuna", "rl"),
        seeds=(0, 1),
        variants=("ideal", "delay2"),
        held_out_payloads=(2.2,),
        budget_sim_s=80.0,
        jobs=2,
    )
    compare_tuners(settings, out, make_figures=False)
    return out


def _fields(out: Path) -> dict:
    """Every field the comparison wrote but wall-clock times."""
    wall = {"tuning_wall_s", "wall_s"}
    tables = {}
    for name in ("per_seed.csv", "leaderboard.csv"):
        with open(out / name) as fh:
            tables[name] = [{k: v for k, v in r.items() if k not in wall} for r in csv.DictReader(fh)]
    for record in sorted((out / "tuners").glob("*/tuning.json")):
        tables[str(record.relative_to(out))] = {
            k: v for k, v in json.loads(record.read_text()).items() if k not in wall
        }
    for run in sorted(p.parent for p in (out / "runs").glob("*/*/*/results.json")):
        results, arrays = read_run(run)
        results.pop("trace_sha256")  # the zip's own timestamps differ; the arrays must not
        digest = hashlib.sha256(b"".join(np.ascontiguousarray(arrays[k]).tobytes() for k in sorted(arrays)))
        tables[str(run.relative_to(out))] = (results, digest.hexdigest())
    return tables


def test_a_comparison_gives_every_field_again_beside_a_cpu_hog(tmp_path, request):
    """Same inputs, same leaderboard: nothing a tuner samples or keeps depends on load or timing."""
    pytest.importorskip("stable_baselines3")
    quiet = _fields(_short(tmp_path / "quiet"))
    request.getfixturevalue("cpu_hogs")
    busy = _fields(_short(tmp_path / "busy"))
    assert quiet.keys() == busy.keys()
    for key in quiet:
        assert quiet[key] == busy[key], key


def test_tuning_on_the_randomised_plant_is_no_better_than_on_the_ideal_one_in_the_shipped_seeds():
    """docs/tuners.md, "Tuning for robustness": the same searches, the same budget and seeds, tuned on the
    randomised plant (docs/results/tuners_case1_randomised) against the ideal one (tuners_case1)."""
    ideal, randomised = shipped_rows(), shipped_rows(SHIPPED.parent / "tuners_case1_randomised")

    def worst(rows, tuner, variant):
        return [float(r["worst_held_out"]) for r in rows if r["tuner"] == tuner and r["variant"] == variant]

    for tuner in ("optuna", "optuna-plain", "optuna-cmaes"):
        for variant in ("worst-case", "heavy-links", "delay2"):
            better = np.median(worst(randomised, tuner, variant)) < np.median(worst(ideal, tuner, variant))
            assert not (better and p_value(worst(randomised, tuner, variant), worst(ideal, tuner, variant)) < ALPHA)
    ranked = worst(ideal, "optuna-cmaes", "ideal"), worst(randomised, "optuna-cmaes", "ideal")
    assert np.median(ranked[0]) < np.median(ranked[1]) and p_value(*ranked) < ALPHA  # the noisy objective costs
