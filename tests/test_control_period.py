"""The control period (law updates) apart from the physics timestep: substeps, zero-order hold,
the coarse-timestep warning, both periods in results.json, compiled and Python loops equal."""

import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

from ppc_gym import compiled
from ppc_gym.control import ProposedPPC
from ppc_gym.envs.generic import generic_task
from ppc_gym.experiment import run
from ppc_gym.planning.trajectory import from_arrays
from ppc_gym.plant import Plant
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.rollout import ClosedLoop
from ppc_gym.control.gain_sets import GainSet

GEARED = str(Path(__file__).parent / "assets" / "geared_two_link.xml")


def _coarse_model(timestep: float) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(f"""<mujoco><option timestep="{timestep}"/><worldbody><body pos="0 0 1" gravcomp="1">
      <joint name="j" type="hinge" axis="0 1 0" range="-2 2" damping="0.1"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.3" size="0.03" mass="1"/></body></worldbody>
      <actuator><motor joint="j" ctrlrange="-5 5"/></actuator></mujoco>""")


def test_one_plant_step_holds_the_command_over_its_physics_substeps():
    plant = Plant(GEARED, options=PlantOptions(control_period_s=0.005))
    assert (plant.substeps, plant.dt, plant.physics_dt) == (5, 0.005, 0.001)
    plant.reset([0.3, -0.4])
    plant.step([10.0, -4.0])
    # the same by hand: five mj_steps with the ctrl that gives those joint torques
    spec = mujoco.MjSpec.from_file(GEARED)  # gravcomp set before compiling: MuJoCo ignores it set later
    for body, gravcomp in zip(spec.bodies, plant.model.body_gravcomp):
        body.gravcomp = gravcomp
    model = spec.compile()
    assert model.ngravcomp == 2
    data = mujoco.MjData(model)
    data.qpos[:] = [0.3, -0.4]
    data.ctrl[:] = [10.0 / 50, -4.0 / 20]
    for _ in range(5):
        mujoco.mj_step(model, data)
    assert plant.time == pytest.approx(0.005, abs=1e-15)
    np.testing.assert_array_equal(plant.data.qpos, data.qpos)
    np.testing.assert_array_equal(plant.data.qvel, data.qvel)


@pytest.mark.parametrize("period", [0.0025, 0.0, -0.001, float("nan")])
def test_control_period_must_be_a_whole_multiple_of_the_physics_step(period):
    with pytest.raises(ValueError, match="control_period_s"):
        Plant(GEARED, options=PlantOptions(control_period_s=period))


def test_a_coarse_model_timestep_warns_and_a_finer_physics_step_can_be_chosen():
    with pytest.warns(UserWarning, match="physics timestep is 10 ms, coarser than 2 ms"):
        plant = Plant(_coarse_model(0.01))
    assert plant.dt == plant.physics_dt == 0.01 and plant.substeps == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plant = Plant(_coarse_model(0.01), options=PlantOptions(timestep_s=0.001, control_period_s=0.01))
        Plant(_coarse_model(0.002))  # 2 ms itself is fine
    assert (plant.physics_dt, plant.substeps, plant.dt) == (0.001, 10, 0.01)
    assert plant.model.opt.timestep == 0.001


def _loop(compiled_loop: bool, options: PlantOptions) -> ClosedLoop:
    plant = Plant(GEARED, options=options)
    t = np.arange(0.0, 1.0 + plant.dt / 2, plant.dt)
    q_d = np.stack([0.3 + 0.5 * np.sin(2 * np.pi * t), -0.4 + 0.4 * np.sin(4 * np.pi * t)], axis=1)
    law = ProposedPPC(w1=[0.2, 0.2], w2=[4.0, 4.0], a=[10.0, 10.0], c=[20.0, 20.0], t_u=0.1)
    return ClosedLoop(plant, law, from_arrays(t, q_d, plant.dt), compiled=compiled_loop)


@pytest.mark.skipif(not compiled.available(), reason="numba or the mjData layout probe unavailable")
@pytest.mark.parametrize(
    "options", [PlantOptions(control_period_s=0.004), PlantOptions(control_period_s=0.004, command_delay=True)]
)
def test_compiled_loop_with_substeps_equals_python_loop_bit_for_bit(options):
    records = []
    for compiled_loop in (False, True):
        loop = _loop(compiled_loop, options)
        loop.reset(q0=[0.4, -0.3], seed=0)
        loop.run()
        assert loop.k == loop.steps == 251
        assert loop.plant.time == pytest.approx(1.0, abs=1e-9)  # 251 samples: 250 periods of 4 physics steps
        records.append(loop.arrays())
    for key in records[0]:
        assert np.array_equal(records[0][key], records[1][key]), key
    assert np.abs(records[0]["tau"]).max() > 1.0


def test_substeps_track_and_results_json_carry_both_periods(tmp_path):
    t = np.linspace(0.0, 1.0, 11)
    q_d = np.stack([0.3 + 0.2 * t, -0.4 + 0.1 * t], axis=1)
    task = generic_task(GEARED, {"t": t, "q_d": q_d}, w1=[0.2, 0.2])
    gains = GainSet("test", "ppc", {"a": 10.0, "c": 20.0, "w2": 4.0, "t_u": 0.1})
    results, trace = run(task, gains, plant_options=PlantOptions(control_period_s=0.002))
    plant = results["params"]["plant"]
    assert (plant["timestep_s"], plant["control_period_s"], plant["substeps"]) == (0.001, 0.002, 2)
    assert results["dt"] == 0.002 and np.allclose(np.diff(trace.t), 0.002)
    assert np.abs(trace.q - trace.qd)[trace.t >= 0.1].max() < 0.2
