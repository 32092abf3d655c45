"""ppc_gym.batch.evaluate_many gives what experiment.run gives, run by run."""

import dataclasses

import numpy as np
import pytest

from ppc_gym.batch import evaluate_many
from ppc_gym.experiment import resolve_gains, run
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.tasks import load_task


def _scaled(gains, factor):
    values = {**gains.values, "c": (np.asarray(gains.values["c"], float) * factor).tolist()}
    return dataclasses.replace(gains, name=f"{gains.name}_x{factor}", values=values)


@pytest.mark.parametrize("workers", [1, 2])
def test_evaluate_many_equals_experiment_run_for_every_gain_set_and_payload(workers):
    task = load_task("case1")
    ppc = resolve_gains(task, "ppc")
    gain_sets = [ppc, _scaled(ppc, 0.5), resolve_gains(task, "pid")]
    payloads = [0.0, 1.8]
    options = PlantOptions(command_delay=True)
    batch = evaluate_many(task, gain_sets, payloads, plant_options=options, seed=2, workers=workers)
    assert [len(row) for row in batch] == [2, 2, 2]
    for gains, row in zip(gain_sets, batch):
        for payload, results in zip(payloads, row):
            expected, _ = run(task, gains, payload, seed=2, plant_options=options)
            assert results == expected
    assert batch[0][0]["rmste"] != batch[1][0]["rmste"]  # different gains gave different runs


def test_evaluate_many_on_the_shelf_task_keeps_clearance_and_traces():
    task = load_task("case2")
    gains = resolve_gains(task, "ppc")
    [[results]] = evaluate_many(task, [gains], [0.0], traces=True)
    trace = results.pop("trace")
    expected, expected_trace = run(task, gains, 0.0)
    assert results == expected and results["min_clearance_m"] is not None
    np.testing.assert_array_equal(trace.tau, expected_trace.tau)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"gain_sets": []}, "gain_sets must be a non-empty sequence of GainSet"),
        ({"gain_sets": ["ppc"]}, "gain_sets must be a non-empty sequence of GainSet"),
        ({"payloads": []}, "payloads must be a non-empty"),
        (
            {"payloads": [3.0]},
            r"payloads entry \(kg, the task's max_payload_kg is 2.2\) must be a finite number in \[0, 2.2\], got 3.0",
        ),
        ({"workers": 0}, "workers must be a whole number"),
    ],
)
def test_evaluate_many_rejects_bad_input(kwargs, match):
    task = load_task("case1")
    args = {"gain_sets": [resolve_gains(task, "ppc")], "payloads": [0.0], **kwargs}
    with pytest.raises(ValueError, match=match):
        evaluate_many(task, **args)
