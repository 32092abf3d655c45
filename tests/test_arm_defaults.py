"""Default gains that fit the arm (docs/arms.md, "Default gains"): on arms nobody tuned for, the zero
action of PPCTracking-v0 tracks a gentle reference inside its bounds, from arrays and from start/goal
planning, and the clearance the env reports is MuJoCo's own distance (mj_geomDistance)."""

import warnings
from pathlib import Path

import gymnasium
import gymnasium as gym
import mujoco
import numpy as np
import pytest

import ppc_gym  # noqa: F401  (registers the envs)
from ppc_gym.envs.gains import DEFAULT_RANGES
from ppc_gym.envs.generic import (
    DAMPING_RATIO,
    DAMPING_SHARE,
    STEP_FRACTION,
    STEP_FRACTION_MAX,
    TORQUE_FRACTION,
    arm_gains,
    joint_inertia,
    joint_losses,
)
from ppc_gym.plant import Plant
from ppc_gym.plant.model import robot_bodies

ASSETS = Path(__file__).parent / "assets"
PUSHER = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "pusher_v5.xml"
W1 = 0.05
# (model, start pose, planned goal): a planar geared 2-link without obstacles, a planar 3-link by a wall,
# a mesh-link arm on a table, a spatial geared 6-DoF arm on a table, and Gymnasium's Pusher (a 7-DoF
# arm with 2 N m motors and a 10 ms physics step, written by others)
ARMS = {
    "geared_two_link": (ASSETS / "geared_two_link.xml", [0.3, -0.4], [0.7, -0.1]),
    "three_link": (ASSETS / "three_link_arm.xml", [0.0, 0.2, 0.1], [0.4, -0.2, 0.3]),
    "mesh_link": (ASSETS / "mesh_link_arm.xml", [0.6, 0.8], [1.0, 0.4]),
    "six_dof": (ASSETS / "six_dof_arm.xml", [0.0, 0.5, 0.8, 0.0, 0.4, 0.0], [0.6, 0.3, 1.0, 0.3, 0.2, 0.5]),
    "pusher": (PUSHER, [0.0, 0.3, 0.0, -1.0, 0.0, -0.5, 0.0], [0.5, 0.1, 0.3, -0.6, 0.3, -0.3, 0.4]),
}


@pytest.fixture(autouse=True)
def _quiet(monkeypatch, tmp_path):
    monkeypatch.setenv("PPC_GYM_CACHE", str(tmp_path))  # plan afresh, leave no cache behind
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Pusher's 10 ms physics step; the arm without obstacles
        yield


def _fitted(name):
    path, start, _ = ARMS[name]
    plant = Plant(str(path))
    return plant, arm_gains(plant, np.full(plant.n, W1), np.asarray(start, float))


def _gentle_arrays(name, duration=6.0, period=4.0):
    """Sinusoids about the start pose whose peak speed is half the fitted a of each joint."""
    _, start, _ = ARMS[name]
    a = _fitted(name)[1]["a"]
    t = np.linspace(0.0, duration, int(duration * 50) + 1)
    phase = 0.7 * np.arange(len(start))
    amplitude = 0.5 * a * period / (2 * np.pi)
    q_d = np.asarray(start) + amplitude * (np.sin(2 * np.pi * t[:, None] / period + phase) - np.sin(phase))
    return {"t": t, "q_d": q_d}


def _run_zero_action(env):
    env.reset(seed=0)
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        if terminated or truncated:
            return terminated, info


def _mujoco_clearance(model, joint_ids, qpos_adr, q) -> float | None:
    """Smallest mj_geomDistance between a collidable geom the arm moves and a static geom that MuJoCo
    would collide it with (contype/conaffinity), at q; None when there is no such pair."""
    data = mujoco.MjData(model)
    data.qpos[qpos_adr] = q
    mujoco.mj_kinematics(model, data)
    moving = robot_bodies(model, joint_ids)[model.geom_bodyid]
    collidable = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    pairs = [
        (a, b)
        for a in np.flatnonzero(moving & collidable)
        for b in np.flatnonzero(~moving & collidable)
        if (model.geom_contype[a] & model.geom_conaffinity[b]) or (model.geom_contype[b] & model.geom_conaffinity[a])
    ]
    if not pairs:
        return None
    return min(mujoco.mj_geomDistance(model, data, int(a), int(b), 10.0, None) for a, b in pairs)


def _check_clearance(env):
    u = env.unwrapped
    q = u.data.qpos[u.plant.qpos_adr].copy()
    expected = _mujoco_clearance(u.model, u.plant.joint_ids, u.plant.qpos_adr, q)
    got = u.clearance.min_distance()
    if expected is None:
        assert got is None
    else:
        assert got == pytest.approx(expected, abs=1e-5)


def test_the_fitted_gains_follow_the_rule():
    plant, gains = _fitted("six_dof")
    held, free = joint_inertia(plant, ARMS["six_dof"][1])
    damping, _ = joint_losses(plant, ARMS["six_dof"][1])  # 0.5 N m s/rad on every joint, no friction
    k_d = np.pi * gains["c"] / (2 * gains["w2"] ** 2)  # the law linearised: tau = -K_d (dq + a' e)
    k_p = k_d * np.pi * gains["a"] / (2 * W1)
    omega = np.sqrt(k_p / held)
    raised = k_d > 2 * DAMPING_RATIO * np.sqrt(k_p * held) * (1 + 1e-9)  # the joint's damping asked for more K_d
    np.testing.assert_array_equal(raised, [False] * 5 + [True])  # the 8 N m wrist: b / K_d would be 0.3
    capped = ~raised & (omega * plant.dt >= STEP_FRACTION * free / held - 1e-12)
    assert capped.any() and not capped[:5].all()  # the wrist joints hit the sampled-loop cap, the shoulder does not
    rest = ~capped & ~raised
    np.testing.assert_allclose(k_p[rest], TORQUE_FRACTION * plant.effort_limit[rest] / W1, rtol=1e-9)
    np.testing.assert_allclose(k_d[~raised], 2 * DAMPING_RATIO * np.sqrt(k_p * held)[~raised], rtol=1e-9)
    np.testing.assert_array_less(k_d[~raised] * plant.dt / free[~raised], 2 * DAMPING_RATIO * STEP_FRACTION + 1e-12)
    # a damped joint: K_d = b / DAMPING_SHARE, or the looser cap K_d h <= 2 zeta kappa_max (M~ + b h)
    cap = 2 * DAMPING_RATIO * STEP_FRACTION_MAX * (free + damping * plant.dt) / plant.dt
    np.testing.assert_allclose(k_d[raised], np.minimum(damping / DAMPING_SHARE, cap)[raised], rtol=1e-9)
    np.testing.assert_array_less(k_p, TORQUE_FRACTION * plant.effort_limit / W1 * (1 + 1e-9))
    # the law's torque is the effort limit at |lambda2| = w2 / 2
    np.testing.assert_allclose(2 * gains["c"] / gains["w2"], plant.effort_limit, rtol=1e-9)


def test_the_zero_action_sets_the_fitted_gains_and_the_ranges_are_centred_on_them():
    name = "six_dof"
    env = gym.make("PPCTracking-v0", model_xml=str(ARMS[name][0]), reference=_gentle_arrays(name), w1=W1)
    u = env.unwrapped
    fitted = _fitted(name)[1]
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape))
    for g in ("a", "c", "w2"):
        np.testing.assert_allclose(info["gains"][g], fitted[g], rtol=1e-9)
        np.testing.assert_allclose(u.initial_gains[g], fitted[g], rtol=1e-9)
        low, high = DEFAULT_RANGES[g]
        np.testing.assert_allclose(u.gain_space.ranges[g][:, 1] / u.gain_space.ranges[g][:, 0], high / low)


def test_baxter_tasks_keep_the_papers_gains_and_ranges():
    u = gym.make("BaxterFreeSinePPC-v0").unwrapped
    paper = {
        "a": [15, 15, 15, 10, 10, 15, 10],
        "c": [35, 35, 35, 30, 30, 30, 15],  # the paper's Table 2
        "w2": [3.0, 3.5, 3.5, 3.5, 3.5, 3.5, 3.5],
    }
    for g in ("a", "c", "w2"):
        np.testing.assert_array_equal(u.initial_gains[g], paper[g])
        np.testing.assert_array_equal(u.gain_space.ranges[g], np.tile(DEFAULT_RANGES[g], (7, 1)))


def test_the_fitted_gains_differ_with_the_arm():
    a = {name: _fitted(name)[1]["a"] for name in ARMS}
    # the 2 N m Pusher at 10 ms must move far slower than the 150 N m shoulder of the six-DoF arm
    assert a["pusher"].max() < 0.5 * a["six_dof"].min()


@pytest.mark.parametrize("name", list(ARMS))
def test_the_zero_action_tracks_a_gentle_reference_from_arrays_inside_its_bounds(name):
    env = gym.make("PPCTracking-v0", model_xml=str(ARMS[name][0]), reference=_gentle_arrays(name), w1=W1)
    terminated, info = _run_zero_action(env)
    assert not terminated, info["terminated_by"]
    assert info["t"] == pytest.approx(6.0, abs=0.01)
    assert max(info["max_error_ratio"]) < 0.7  # half-speed lag ~0.3 w1, plus the coupling between joints
    _check_clearance(env)


@pytest.mark.parametrize("name", list(ARMS))
def test_the_zero_action_tracks_a_planned_reference_inside_its_bounds(name):
    path, start, goal = ARMS[name]
    a = _fitted(name)[1]["a"]
    reference = {"start": start, "goal": goal, "bounds": {"samples": 300}}
    env = gym.make("PPCTracking-v0", model_xml=str(path), reference=reference, speed_limit=0.5 * a)
    u = env.unwrapped
    np.testing.assert_allclose(u.reference.q[0], start, atol=1e-9)
    np.testing.assert_allclose(u.reference.q[-1], goal, atol=1e-6)
    terminated, info = _run_zero_action(env)
    assert not terminated, info["terminated_by"]
    assert max(info["max_error_ratio"]) < 1.0
    _check_clearance(env)


def test_gravity_compensation_acts_on_an_arm_whose_mjcf_has_no_gravcomp():
    # MuJoCo applies body_gravcomp only in a model compiled with some gravcomp body
    from ppc_gym.plant.sim import PlantOptions

    held = {}
    for compensated in (True, False):
        plant = Plant(str(ARMS["three_link"][0]), options=PlantOptions(gravity_compensation=compensated))
        plant.reset([0.0, 0.2, 0.1])
        for _ in range(200):
            plant.step(np.zeros(3))
        held[compensated] = np.abs(plant.data.qpos[plant.qpos_adr] - [0.0, 0.2, 0.1]).max()
    assert held[True] < 1e-9 and held[False] > 0.1
    with pytest.warns(UserWarning, match="compiled without gravcomp bodies"):  # no MJCF to recompile
        Plant(mujoco.MjModel.from_xml_path(str(ARMS["three_link"][0])))


def test_an_arm_without_obstacles_plans_on_its_joint_limits_with_a_note():
    from ppc_gym.planning.mj_collision import NO_OBSTACLES_NOTE

    path, start, goal = ARMS["geared_two_link"]
    with pytest.warns(UserWarning, match="no obstacle that the arm may touch"):
        env = gym.make("PPCTracking-v0", model_xml=str(path), reference={"start": start, "goal": goal}, speed_limit=0.3)
    u = env.unwrapped
    report = u.task.planning_report(u.plant.dt)
    assert report["note"] == NO_OBSTACLES_NOTE
    assert report["planner"]["path_min_clearance_m"] is None and report["clearance"] is None
    np.testing.assert_array_equal(u.w1, [0.5, 0.5])  # bounds.w_max: both joints have 2 rad of room or more
    _, info = env.reset(seed=0)
    assert info["min_clearance_m"] is None


# ----- the arm set: damped, frictional, uncompensated and 7-DoF arms (tests/arm_set.py) -------------------
from arm_set import ARM_SET, write  # noqa: E402

GENTLE_LIMIT = 0.5  # issue 24: worst |e| / w1 on the gentle reference with the default gains


@pytest.mark.parametrize("name", list(ARM_SET))
def test_the_default_gains_hold_the_gentle_reference_on_the_arm_set(name, tmp_path):
    start, kwargs = ARM_SET[name]
    path = write(name, tmp_path)
    still = {"t": [0.0, 6.0], "q_d": [start, start]}  # the gains are fitted at the start pose
    a = gym.make("PPCTracking-v0", model_xml=path, reference=still, w1=W1, **kwargs).unwrapped.initial_gains["a"]
    t = np.linspace(0.0, 6.0, 301)
    phase = 0.7 * np.arange(len(start))
    amplitude = 0.5 * a * 4.0 / (2 * np.pi)  # peak speed a / 2, period 4 s
    q_d = np.asarray(start) + amplitude * (np.sin(2 * np.pi * t[:, None] / 4.0 + phase) - np.sin(phase))
    env = gym.make(
        "PPCTracking-v0", model_xml=path, reference={"t": t, "q_d": q_d}, w1=W1, decision_interval=500, **kwargs
    )
    terminated, info = _run_zero_action(env)
    assert not terminated, info["terminated_by"]
    assert info["t"] == pytest.approx(6.0, abs=0.01)
    assert max(info["max_error_ratio"]) <= GENTLE_LIMIT, info["max_error_ratio"]
