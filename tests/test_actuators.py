"""Actuators as MuJoCo defines them: joint torque = gear x gain x ctrl, effort limits from
ctrlrange/forcerange/actuatorfrcrange, servo actuators rejected; Python and compiled loops agree."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from ppc_gym import compiled
from ppc_gym.control import ProposedPPC
from ppc_gym.planning.trajectory import from_arrays
from ppc_gym.plant import Plant
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.rollout import ClosedLoop

ASSETS = Path(__file__).parent / "assets"
GEARED = str(ASSETS / "geared_two_link.xml")
SERVO = str(ASSETS / "servo_two_link.xml")


def _arm(actuators: str, joint_attrs: str = "") -> mujoco.MjModel:
    """A one-joint pendulum with the given <actuator> body."""
    return mujoco.MjModel.from_xml_string(f"""<mujoco><worldbody><body pos="0 0 1">
      <joint name="j" type="hinge" axis="0 1 0" range="-2 2" {joint_attrs}/>
      <geom type="capsule" fromto="0 0 0 0 0 0.3" size="0.03" mass="1"/></body></worldbody>
      <actuator>{actuators}</actuator></mujoco>""")


def test_geared_arm_limits_are_joint_torques_from_ctrlrange_forcerange_and_gear():
    plant = Plant(GEARED)
    np.testing.assert_array_equal(plant.torque_per_ctrl, [50.0, 20.0])
    # shoulder: 50 x ctrl in [-1, 1]; elbow: min(20 x 2 from ctrlrange, 20 x 1.5 from forcerange)
    np.testing.assert_array_equal(plant.effort_limit, [50.0, 30.0])


def test_joint_actuatorfrcrange_and_general_gain_enter_the_limit():
    plant = Plant(_arm('<general joint="j" gear="10" gainprm="2" ctrlrange="-5 5"/>', 'actuatorfrcrange="-70 70"'))
    assert plant.torque_per_ctrl[0] == 20.0
    assert plant.effort_limit[0] == 70.0  # 10 x 2 x 5 = 100 from ctrl, 70 from the joint


def test_negative_gear_gives_a_symmetric_limit_and_the_right_sign():
    plant = Plant(_arm('<motor joint="j" gear="-4" ctrlrange="-1 3"/>'))
    assert plant.effort_limit[0] == 4.0  # joint torque range [-12, 4]
    plant.reset([0.0])
    plant.step([3.0])
    assert plant.data.qfrc_actuator[0] == pytest.approx(3.0, rel=1e-12)


def test_step_applies_the_commanded_joint_torque_and_saturates_at_the_joint_limit():
    plant = Plant(GEARED)
    plant.reset([0.3, -0.4])
    applied = plant.step([12.5, -7.0])
    np.testing.assert_allclose(plant.data.ctrl, [12.5 / 50, -7.0 / 20], rtol=1e-15)
    np.testing.assert_allclose(plant.data.qfrc_actuator[plant.dof_adr], [12.5, -7.0], rtol=1e-12)
    np.testing.assert_array_equal(applied, [12.5, -7.0])
    assert not plant.saturated.any()
    applied = plant.step([80.0, -45.0])
    np.testing.assert_array_equal(applied, [50.0, -30.0])
    assert plant.saturated.all()
    np.testing.assert_allclose(plant.data.qfrc_actuator[plant.dof_adr], [50.0, -30.0], rtol=1e-12)


def _geared_loop(compiled_loop: bool, options=None) -> ClosedLoop:
    plant = Plant(GEARED, options=options)
    dt = plant.dt
    t = np.arange(0.0, 1.5 + dt / 2, dt)
    q_d = np.stack([0.3 + 0.8 * np.sin(2 * np.pi * t / 1.5), -0.4 + 0.6 * np.sin(2 * np.pi * t / 0.75)], axis=1)
    # c large enough that the start-up transient saturates the elbow: clipping is compared too
    law = ProposedPPC(w1=[0.2, 0.2], w2=[4.0, 4.0], a=[10.0, 10.0], c=[30.0, 30.0], t_u=0.1)
    return ClosedLoop(plant, law, from_arrays(t, q_d, dt), compiled=compiled_loop)


@pytest.mark.skipif(not compiled.available(), reason="numba or the mjData layout probe unavailable")
@pytest.mark.parametrize("options", [None, PlantOptions(command_delay=True)])
def test_geared_arm_compiled_loop_equals_python_loop_bit_for_bit(options):
    records = []
    for compiled_loop in (False, True):
        loop = _geared_loop(compiled_loop, options)
        loop.reset(q0=[0.5, -0.2], seed=0)
        loop.run()
        assert loop.k == loop.steps
        records.append(loop.arrays())
        # the last step's torque is what the joints received (qfrc_actuator), not ctrl
        np.testing.assert_allclose(
            loop.plant.data.qfrc_actuator[loop.plant.dof_adr], records[-1]["tau"][-1], rtol=1e-12, atol=1e-12
        )
    python, fast = records
    for key in python:
        assert np.array_equal(python[key], fast[key]), f"{key} differs by {np.abs(python[key] - fast[key]).max()}"
    assert python["saturated"].any() and np.abs(python["tau"]).max() > 20.0  # joint torques, past ctrl's +-2


def test_geared_arm_tracks_with_torques_in_joint_units():
    loop = _geared_loop(False)
    loop.reset(seed=0)
    loop.run()
    rec = loop.arrays()
    e = rec["q"] - loop.reference.q
    assert np.abs(e[loop.reference.t >= 0.1]).max() < 0.2  # inside w1 after t_u: the law works in N m


@pytest.mark.parametrize(
    "actuator,what",
    [
        ('<position name="servo" joint="j" kp="50"/>', "position servo"),
        ('<velocity name="servo" joint="j" kv="5"/>', "velocity servo"),
        ('<intvelocity name="servo" joint="j" kp="50" actrange="-1 1"/>', "dyntype 'integrator'"),
        ('<general name="servo" joint="j" dyntype="filter" dynprm="0.05" ctrlrange="-1 1"/>', "dyntype 'filter'"),
        ('<general name="servo" joint="j" gaintype="affine" gainprm="1 2" ctrlrange="-1 1"/>', "gaintype 'affine'"),
        ('<general name="servo" joint="j" biastype="affine" biasprm="0.5" ctrlrange="-1 1"/>', "a bias force"),
    ],
)
def test_actuators_other_than_torque_motors_are_rejected_by_name(actuator, what):
    with pytest.raises(ValueError, match="actuator 'servo' on joint 'j' is not a torque motor") as err:
        Plant(_arm(actuator))
    assert what in str(err.value) and "accepted: <motor>" in str(err.value)


def test_servo_file_is_rejected_unless_its_joint_is_left_out():
    with pytest.raises(ValueError, match="'elbow_servo'.*position servo"):
        Plant(SERVO)
    plant = Plant(SERVO, joints=["shoulder"])
    assert plant.joint_names == ["shoulder"] and plant.effort_limit.tolist() == [20.0]


@pytest.mark.parametrize(
    "actuator,match",
    [
        ('<motor name="m" joint="j"/>', "actuator 'm' has no effort limit"),
        ('<motor name="m" joint="j" ctrlrange="0.5 1"/>', "cannot apply torque of both signs"),
        (
            '<motor name="m" joint="j" ctrlrange="-1 1"/><motor name="m2" joint="j" ctrlrange="-1 1"/>',
            r"driven by several: \{'j': \['m', 'm2'\]\}",
        ),
    ],
)
def test_actuators_without_a_usable_limit_or_sharing_a_joint_are_rejected(actuator, match):
    with pytest.raises(ValueError, match=match):
        Plant(_arm(actuator))


def test_joints_named_twice_are_rejected():
    with pytest.raises(ValueError, match=r"joints must name each joint once, got \['elbow'\]"):
        Plant(GEARED, joints=["elbow", "shoulder", "elbow"])
