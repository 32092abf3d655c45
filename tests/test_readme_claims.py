"""The documentation's numbers, recomputed: each test reruns what docs/case1.md, docs/shelf.md and
docs/envs.md quote (the README links there) and checks the figures they print, to the digits printed.
A change that moves them must update those pages too."""

import numpy as np
import pytest

from ppc_gym.cli import compare
from ppc_gym.experiment import resolve_gains, run
from ppc_gym.tasks import load_task


def rows_by(rows):
    return {(r["controller"], r["payload_kg"]): r for r in rows}


def test_case1_table(tmp_path):
    rows = rows_by(compare("case1", ["ppc", "pid", "funnel"], [0.0, 1.8], tmp_path, figures=False))
    assert round(max(rows["ppc", 0.0]["max_error_ratio"]), 3) == 0.668
    assert round(rows["ppc", 0.0]["rmste"][0], 4) == 0.0046
    assert round(max(rows["pid", 0.0]["max_error_ratio"]), 3) == 1.089
    assert rows["funnel", 0.0]["halted"] and rows["funnel", 1.8]["halted"]
    assert round(max(rows["ppc", 1.8]["max_error_ratio"]), 3) == 1.292


def test_case1_payload_threshold():
    task = load_task("case1")
    gains = resolve_gains(task, "ppc")
    ratios = {p: max(run(task, gains, payload_kg=p)[0]["max_error_ratio"]) for p in (0.8, 1.0)}
    assert round(ratios[0.8], 3) == 0.951 and round(ratios[1.0], 3) == 1.004


@pytest.mark.parametrize(
    "case, payload, ppc_s0, ppc_e0", [("case2", 0.0, 0.0009, 0.0005), ("case3", 1.8, 0.0010, 0.0008)]
)
def test_shelf_tables(tmp_path, case, payload, ppc_s0, ppc_e0):
    rows = rows_by(compare(case, ["ppc", "pid", "funnel"], [payload], tmp_path, figures=False))
    ppc = rows["ppc", payload]
    assert (round(ppc["rmste"][0], 4), round(ppc["rmste"][2], 4)) == (ppc_s0, ppc_e0)
    assert not ppc["collision"] and max(ppc["max_error_ratio"]) < 1
    assert rows["funnel", payload]["collision"] == (case == "case3")


def test_shelf_with_command_delay_tells_the_papers_pid_story(tmp_path):
    from ppc_gym.plant.sim import PlantOptions

    rows = rows_by(
        compare("case2", ["ppc", "pid"], [0.0], tmp_path, figures=False, options=PlantOptions(command_delay=True))
    )
    ppc, pid = rows["ppc", 0.0], rows["pid", 0.0]
    # since the deterministic planner's path (issue 23), the proposed law leaves S1's bound too
    assert round(max(ppc["max_error_ratio"]), 3) == 2.229 and not ppc["collision"]
    assert round(max(pid["max_error_ratio"]), 3) == 5.783
    assert (round(pid["rmste"][0], 4), round(pid["rmste"][2], 4)) == (0.0196, 0.0259)


def test_shelf_bounds():
    w1 = load_task("case2").w1()
    np.testing.assert_allclose(np.round(w1, 4)[[0, 1, 2]], [0.051, 0.009, 0.0137])


@pytest.mark.slow
def test_rl_run_as_reported(tmp_path):
    """`ppc-gym train-rl` with the shipped settings (about 4 minutes): the 0 kg policy completes the shelf."""
    pytest.importorskip("stable_baselines3")
    from ppc_gym.tuning.rl import evaluate, load_rl_config, train

    config = load_rl_config("ppo_shelf")
    model = train(config, tmp_path, progress=False)
    at_zero = evaluate(model, config, 0.0, tmp_path / "eval0")
    assert at_zero["completed"] and max(at_zero["max_error_ratio"]) < 1


def test_readme_env_example_prints_what_the_readme_says(capsys):
    """The example of docs/envs.md (the RL practitioner's start from the README) prints what the page says."""
    import re
    from pathlib import Path

    page = (Path(__file__).parents[1] / "docs" / "envs.md").read_text()
    code = re.search(r"```python\n(.*?)```", page, re.S).group(1)
    claimed = re.search(r"prints `([^`]+)`", page[page.index(code) :]).group(1)
    exec(compile(code, "docs/envs.md", "exec"), {})
    assert capsys.readouterr().out.strip() == claimed
