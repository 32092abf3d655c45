"""Case 1 of the paper in simulation, the run format, and determinism."""

import json

import numpy as np
import pytest

from ppc_gym.experiment import resolve_gains, run, run_and_write
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.results import TRACE_KEYS, read_run, recompute
from ppc_gym.tasks import load_task

RUN_FORMAT_KEYS = {
    "task",
    "controller",
    "payload_kg",
    "seed",
    "dt",
    "duration_s",
    "t_u",
    "joints",
    "w1",
    "rmste",
    "max_abs_error",
    "max_error_ratio",
    "time_outside_bounds_s",
    "saturation_fraction",
    "collision",
    "min_clearance_m",
    "halted",
    "completed",
    "params",
    "version",
}


@pytest.fixture(scope="module")
def case1():
    task = load_task("case1")
    results, trace = run(task, resolve_gains(task, "ppc"), label="ppc")
    return task, results, trace


def test_case1_reference_starts_at_q_init(case1):
    task, _, trace = case1
    np.testing.assert_allclose(trace.qd[0], [-0.27, -1.05, -0.001, 0.49, -0.08, -0.06, 0.03])
    assert trace.t[-1] == pytest.approx(10.0)


def test_case1_keeps_every_joint_inside_its_bound_after_t_u(case1):
    task, results, trace = case1
    w1 = task.w1()
    after = trace.t >= results["t_u"]
    assert np.all(np.abs(trace.e[after]) < w1)
    assert max(results["max_error_ratio"]) < 1.0
    assert results["completed"] and not results["collision"]


def test_case1_saturates_only_in_the_start_up_transient(case1):
    # The paper's gains meet a reference that starts at full speed with the arm at rest: S0 and S1
    # hit their effort limits in the first ~0.7 s (docs/case1.md, "Start-up"); after that, never.
    _, results, trace = case1
    assert not trace.saturated[trace.t >= 1.0].any()
    assert not trace.domain_violation[trace.t >= 1.0].any()


def test_same_seed_gives_the_same_trace_bit_for_bit():
    task = load_task("case1")
    gains = resolve_gains(task, "ppc")
    options = PlantOptions(q_noise_std=1e-4, dq_noise_std=1e-3)
    a = run(task, gains, seed=7, plant_options=options)[1]
    b = run(task, gains, seed=7, plant_options=options)[1]
    c = run(task, gains, seed=8, plant_options=options)[1]
    for key in ("q", "dq", "tau"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert not np.array_equal(a.q, c.q)


def test_run_folder_has_the_spec_format_and_its_numbers_recompute(tmp_path, case1):
    task = load_task("case1")
    results, _ = run_and_write(task, resolve_gains(task, "pid"), tmp_path / "pid", label="pid")
    saved, arrays = read_run(tmp_path / "pid")
    assert RUN_FORMAT_KEYS <= set(saved)
    assert set(TRACE_KEYS) <= set(arrays)
    assert saved["controller"] == "pid" and saved["t_u"] is None
    assert len(saved["joints"]) == len(saved["rmste"]) == 7
    np.testing.assert_allclose(np.sqrt(np.mean(arrays["e"] ** 2, axis=0)), saved["rmste"], rtol=0, atol=0)
    again = recompute(tmp_path / "pid")
    for key, value in again.items():
        assert saved[key] == value, key
    json.dumps(saved)  # plain JSON, no NaN
