"""The simulated Baxter arm: geometry, gravity compensation, payload, saturation, encoder options."""

import math

import mujoco
import numpy as np
import pytest

from ppc_gym.plant import Plant, load_model, payload_inertia, set_payload
from ppc_gym.plant.sim import PlantOptions

Q_INIT = np.array([-0.27, -1.05, -0.001, 0.49, -0.08, -0.06, 0.03])


@pytest.fixture
def plant():
    return Plant("free_space.xml")


def test_forward_kinematics_at_zero_matches_the_description():
    model = load_model("free_space.xml")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    hand = data.site("hand").xpos
    # baxter_base.urdf.xacro: the stretched arm puts the hand ~0.80 m ahead and ~1.0 m right of the base
    assert hand[0] == pytest.approx(0.80, abs=0.01)
    assert hand[1] == pytest.approx(-0.99, abs=0.01)
    assert hand[2] == pytest.approx(0.32, abs=0.01)


def test_model_carries_the_descriptions_limits_and_masses(plant):
    assert plant.joint_names == ["right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1", "right_w2"]
    np.testing.assert_allclose(plant.effort_limit, [50, 50, 50, 50, 15, 15, 15])
    np.testing.assert_allclose(plant.q_lower, [-1.70168, -2.147, -3.05418, -0.05, -3.059, -1.5708, -3.059])
    np.testing.assert_allclose(plant.q_upper, [1.70168, 1.047, 3.05418, 2.618, 3.059, 2.094, 3.059])
    m = plant.model
    assert m.body("right_upper_shoulder").mass[0] == pytest.approx(5.70044)
    assert m.body("right_hand").mass[0] == pytest.approx(0.19125)
    np.testing.assert_allclose(m.dof_damping[plant.dof_adr], 0.7)
    assert m.opt.timestep == pytest.approx(1e-3)


def test_stretched_arm_needs_more_than_s1_effort_without_compensation():
    plant = Plant("free_space.xml", options=PlantOptions(gravity_compensation=False))
    plant.reset(np.zeros(7))
    s1_gravity = plant.data.qfrc_bias[plant.dof_adr[1]]
    assert abs(s1_gravity) > 50.0  # docs/method.md, "The plant": about 53 N m, beyond the 50 N m limit


def test_zero_command_holds_a_pose(plant):
    plant.reset(Q_INIT)
    for _ in range(1000):
        plant.step(np.zeros(7))
    q, dq = plant.measure()
    assert np.abs(q - Q_INIT).max() < 1e-3


def test_without_gravity_compensation_the_arm_falls():
    plant = Plant("free_space.xml", options=PlantOptions(gravity_compensation=False))
    plant.reset(Q_INIT)
    for _ in range(300):
        plant.step(np.zeros(7))
    assert np.abs(plant.measure()[0] - Q_INIT).max() > 0.05


def test_payload_is_not_compensated_and_the_arm_sags(plant):
    plant.reset(Q_INIT, payload_kg=1.8)
    assert plant.model.body("payload").mass[0] == pytest.approx(1.8)
    np.testing.assert_allclose(plant.model.body("payload").inertia, payload_inertia(1.8))
    for _ in range(1000):
        plant.step(np.zeros(7))
    assert np.abs(plant.measure()[0] - Q_INIT).max() > 0.05
    plant.reset(Q_INIT, payload_kg=0.0)  # back to no payload: holds again
    for _ in range(1000):
        plant.step(np.zeros(7))
    assert np.abs(plant.measure()[0] - Q_INIT).max() < 1e-3


@pytest.mark.parametrize("mass, max_kg", [(-0.1, math.inf), (2.5, 2.2), (float("nan"), math.inf)])
def test_payload_out_of_range_is_refused(mass, max_kg):
    """The rated payload is the caller's (a task's max_payload_kg); none by default."""
    model = load_model("free_space.xml")
    with pytest.raises(ValueError, match="payload mass"):
        set_payload(model, mujoco.MjData(model), mass, max_kg=max_kg)


def test_saturation_clips_and_is_reported(plant):
    plant.reset(Q_INIT)
    tau = plant.step(np.array([100.0, -60.0, 10.0, 0.0, 20.0, 0.0, -15.0]))
    np.testing.assert_allclose(tau, [50, -50, 10, 0, 15, 0, -15])
    assert plant.saturated.tolist() == [True, True, False, False, True, False, False]
    np.testing.assert_allclose(plant.data.ctrl, tau)


def test_non_finite_command_is_an_error(plant):
    plant.reset(Q_INIT)
    with pytest.raises(ValueError, match="finite"):
        plant.step(np.array([np.nan] + [0.0] * 6))


def test_encoder_noise_is_seeded_and_off_by_default():
    clean = Plant("free_space.xml")
    clean.reset(Q_INIT)
    q, dq = clean.measure()
    np.testing.assert_array_equal(q, Q_INIT)
    noisy = [
        Plant("free_space.xml", options=PlantOptions(q_noise_std=1e-3, dq_noise_std=1e-2), seed=3) for _ in range(2)
    ]
    for p in noisy:
        p.reset(Q_INIT)
    a, b = noisy[0].measure(), noisy[1].measure()
    np.testing.assert_array_equal(a[0], b[0])
    assert 0 < np.abs(a[0] - Q_INIT).max() < 1e-2


def test_command_delay_applies_the_previous_command():
    plant = Plant("free_space.xml", options=PlantOptions(command_delay=True))
    plant.reset(Q_INIT)
    first = plant.step(np.full(7, 1.0))
    second = plant.step(np.full(7, 2.0))
    np.testing.assert_array_equal(first, 0.0)
    np.testing.assert_array_equal(second, 1.0)


def test_unknown_joint_is_named():
    with pytest.raises(ValueError, match="right_x9"):
        Plant("free_space.xml", joints=["right_s0", "right_x9"])


def test_q0_shape_is_checked(plant):
    with pytest.raises(ValueError, match="7 entries"):
        plant.reset(np.zeros(6))
