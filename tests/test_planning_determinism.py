"""Issue 23 item 1 and issue 27 item 2: a planned task's result is a function of its inputs and seed.

The planner stops on a count of states checked and simplifies by a fixed number of steps, so the shelf's
path, reference, bounds and certificate are the same bit for bit with both cores held busy as idle; the
planning cache stores no wall-clock figure, records a digest of what its key gave first, and refuses a
rebuild that gives anything else."""

import json
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ppc_gym.planning import pipeline

HERE = Path(__file__).resolve().parent
ARM = HERE / "assets" / "three_link_arm.xml"
PLAN = {
    "start": [0.3, 0.3, 0.2],
    "goal": [-0.8, -0.5, -0.3],
    "planner": {"algorithm": "rrtconnect"},
    "bounds": {"samples": 200, "configurations": 1, "certify_points": 8, "certify_samples": 8},
}
HOGS = 2  # busy-loop processes: both cores of a small CI runner (and of the machine the issue was seen on)


def assert_same_result(a: dict, b: dict) -> None:
    np.testing.assert_array_equal(a["report"]["planner"]["waypoints"], b["report"]["planner"]["waypoints"])
    for field in ("t", "q", "dq"):
        np.testing.assert_array_equal(getattr(a["reference"], field), getattr(b["reference"], field))
    np.testing.assert_array_equal(a["w1"], b["w1"])
    assert a["report"]["bounds"]["certificate"] == b["report"]["bounds"]["certificate"]
    assert a["report"] == b["report"]
    assert pipeline.result_digest(a) == pipeline.result_digest(b)


def test_the_shelf_plans_the_same_bit_for_bit_with_the_cores_held_busy():
    """The shipped shelf planner (FCL, RRTConnect, its seed) with a small bound budget, idle and beside
    CPU hogs: under load the old wall-clock planner timed out or simplified less (issue 27)."""
    from ppc_gym.tasks import load_task

    task = load_task("case2")
    bounds = task.bounds.model_copy(
        update={"samples": 200, "certify_points": 10, "certify_samples": 10, "configurations": 2}
    )
    task = replace(task, bounds=bounds)
    idle = pipeline.compute(task, 1e-3)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(HOGS)]
    try:
        busy = pipeline.compute(task, 1e-3)
        assert all(h.poll() is None for h in hogs)  # the cores were busy all along
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert_same_result(idle, busy)
    assert len(idle["report"]["planner"]["waypoints"]) >= 2


@pytest.fixture()
def arm_task(tmp_path, monkeypatch):
    from ppc_gym.envs.generic import generic_task

    monkeypatch.setenv("PPC_GYM_CACHE", str(tmp_path / "cache"))
    return generic_task(ARM, PLAN, speed_limit=2.0)


def entry_of(task) -> Path:
    return pipeline.cache_dir() / f"{task.id}_{pipeline.cache_key(task, 1e-3)}"


def test_an_entry_holds_no_wall_clock_figure_and_records_its_digest(arm_task):
    first = pipeline.plan_task(arm_task, 1e-3)
    entry = entry_of(arm_task)
    text = entry.with_suffix(".json").read_text()
    assert "planning_time_s" not in text and "elapsed_s" not in text
    record = json.loads(Path(f"{entry}.digest").read_text())
    assert record["result_sha256"] == pipeline.result_digest(first)
    # what is read back is what was built, digest and all; a fresh rebuild (another process) is the same
    assert pipeline.result_digest(pipeline.plan_task(arm_task, 1e-3)) == record["result_sha256"]
    assert_same_result(pipeline.compute(arm_task, 1e-3), first)


def test_a_rebuild_that_differs_from_what_the_key_gave_is_refused(arm_task, monkeypatch):
    first = pipeline.plan_task(arm_task, 1e-3)
    entry = entry_of(arm_task)
    entry.with_suffix(".npz").write_bytes(b"damaged")  # the entry must be rebuilt
    other = {**first, "w1": first["w1"] * 1.5}  # what a load-dependent planner stored once (issue 27)
    monkeypatch.setattr(pipeline, "compute", lambda *args, **kwargs: other)
    with pytest.warns(pipeline.CacheWarning, match="rebuilding"):
        with pytest.raises(pipeline.CacheMismatch, match=r"differs from the one first built.*not stored"):
            pipeline.plan_task(arm_task, 1e-3)
    assert entry.with_suffix(".npz").read_bytes() == b"damaged"  # nothing stored
    monkeypatch.setattr(pipeline, "compute", lambda *args, **kwargs: first)  # a rebuild as promised
    with pytest.warns(pipeline.CacheWarning, match="rebuilding"):
        np.testing.assert_array_equal(pipeline.plan_task(arm_task, 1e-3)["w1"], first["w1"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", pipeline.CacheWarning)  # healed
        np.testing.assert_array_equal(pipeline.plan_task(arm_task, 1e-3)["w1"], first["w1"])


def test_an_entry_rewritten_whole_with_another_result_is_caught_by_its_digest(arm_task, monkeypatch):
    """Both checksums of an entry can be remade; the key's digest record cannot be fooled that way."""
    first = pipeline.plan_task(arm_task, 1e-3)
    entry = entry_of(arm_task)
    pipeline._save(entry, pipeline.cache_key(arm_task, 1e-3), {**first, "w1": first["w1"] * 1.5})
    calls = []
    monkeypatch.setattr(pipeline, "compute", lambda *args, **kwargs: calls.append(1) or first)
    with pytest.warns(pipeline.CacheWarning, match="does not match the digest"):
        np.testing.assert_array_equal(pipeline.plan_task(arm_task, 1e-3)["w1"], first["w1"])
    assert calls == [1]


def test_a_wall_time_bound_budget_is_never_cached(arm_task, monkeypatch):
    task = replace(arm_task, bounds=arm_task.bounds.model_copy(update={"samples": None, "time_s": 0.05}))
    monkeypatch.setattr(pipeline, "compute", lambda *args, **kwargs: {"w1": np.ones(3)})
    with pytest.warns(pipeline.CacheWarning, match="bounds.samples is None.*not cached"):
        pipeline.plan_task(task, 1e-3)
    assert not pipeline.cache_dir().exists() or not list(pipeline.cache_dir().iterdir())
