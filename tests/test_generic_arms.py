"""PPCTracking-v0 on arms that are not Baxter: geared actuators, the MuJoCo-env conventions
(model, data, dt, frame_skip) and named errors for the generic env's inputs."""

from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import ppc_gym  # noqa: F401  (registers the envs)
from ppc_gym.plant.sim import PlantOptions

ASSETS = Path(__file__).parent / "assets"
GEARED = str(ASSETS / "geared_two_link.xml")
THREE_LINK = str(ASSETS / "three_link_arm.xml")
T = np.linspace(0.0, 2.0, 21)
Q_GEARED = np.stack([0.3 + 0.3 * np.sin(np.pi * T), -0.4 + 0.2 * np.sin(np.pi * T)], axis=1)
Q_THREE = np.stack([0.2 * np.sin(np.pi * T), 0.1 * np.sin(np.pi * T), np.zeros_like(T)], axis=1)


def _make(model_xml=GEARED, reference=None, w1=(0.1, 0.1), **kwargs):
    reference = {"t": T, "q_d": Q_GEARED} if reference is None else reference
    return gym.make("PPCTracking-v0", model_xml=model_xml, reference=reference, w1=w1, **kwargs)


def _run_zero_action(env):
    env.reset(seed=0)
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        if terminated or truncated:
            return terminated, info


def test_geared_arm_tracks_with_the_zero_action_in_joint_torque():
    env = _make(record_trace=True)
    terminated, info = _run_zero_action(env)
    assert not terminated and max(info["max_error_ratio"]) < 1.0
    trace, plant = env.unwrapped.trace(), env.unwrapped.plant
    np.testing.assert_array_equal(plant.effort_limit, [50.0, 30.0])
    # the shoulder swings its links with a few N m: joint torque, past its ctrl range of +-1
    assert 2.0 < np.abs(trace.tau[:, 0]).max() <= 50.0
    np.testing.assert_allclose(plant.data.qfrc_actuator[plant.dof_adr], trace.tau[-1], rtol=1e-12, atol=1e-12)


def test_mujoco_env_conventions_model_data_dt_frame_skip():
    env = _make(decision_interval=20)
    u = env.unwrapped
    assert isinstance(u.model, mujoco.MjModel) and isinstance(u.data, mujoco.MjData)
    assert u.model is u.plant.model and u.data is u.plant.data
    assert u.frame_skip == 20 and u.dt == pytest.approx(0.02)
    env.reset(seed=0)
    env.step(np.zeros(6))
    assert u.data.time == pytest.approx(u.dt)  # one env step advances the simulation by dt


def test_dt_and_frame_skip_count_physics_substeps():
    env = _make(decision_interval=10, plant_options=PlantOptions(control_period_s=0.004))
    u = env.unwrapped
    assert (u.frame_skip, u.plant.substeps) == (40, 4)
    assert u.dt == pytest.approx(0.04) == pytest.approx(u.model.opt.timestep * u.frame_skip)
    env.reset(seed=0)
    env.step(np.zeros(6))
    assert u.data.time == pytest.approx(u.dt)


def test_episode_decisions_have_the_whole_reference_as_dt():
    u = _make(decision="episode").unwrapped
    assert u.frame_skip == u.loop.steps - 1 == 2000 and u.dt == pytest.approx(2.0)  # 2001 samples: 2 s


def test_w1_as_a_numpy_array_is_the_same_as_a_list():
    as_array = _make(w1=np.array([0.1, 0.15])).unwrapped
    as_list = _make(w1=[0.1, 0.15]).unwrapped
    np.testing.assert_array_equal(as_array.w1, as_list.w1)
    np.testing.assert_array_equal(_make(w1=np.float64(0.1)).unwrapped.w1, [0.1, 0.1])


def _nan_q_d():
    q_d = Q_GEARED.copy()
    q_d[4, 1] = np.nan
    return q_d


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"w1": [0.1, 0.1, 0.1]}, r"w1 \(rad\) must be a number or a list of 2 finite numbers.*shape \(3,\)"),
        (
            {"reference": {"t": T, "q_d": _nan_q_d()}},
            r"PPCTracking-v0 kwargs: key 'reference.q_d' entry \(4, 1\): expected a finite number, given nan",
        ),
        ({"reference": {"t": T[::-1], "q_d": Q_GEARED}}, r"reference 't' must increase strictly, got \[2.0, 1.9"),
        ({"reference": {"t": T + 0.5, "q_d": Q_GEARED}}, r"reference 't' must start at 0 s.*got t\[0\] = 0.5"),
        (
            {"joints": ["shoulder", "shoulder"], "reference": {"t": T, "q_d": Q_GEARED}},
            r"joints must name each joint once, got \['shoulder'\]",
        ),
        (
            {"reference": {"t": T, "q_d": Q_GEARED + [0.0, 3.0]}},
            r"reference q_d leaves the range of joint 'elbow': it spans \[2.4, 2.8\] rad, the joint allows "
            r"\[-2.5, 2.5\] rad",
        ),
    ],
)
def test_bad_generic_inputs_name_the_argument_what_is_accepted_and_what_was_given(kwargs, match):
    with pytest.raises(ValueError, match=match):
        _make(**kwargs)


def test_planned_start_or_goal_outside_the_joint_range_is_named():
    with pytest.raises(ValueError, match=r"reference goal leaves the range of joint 'wrist'.*\[2.7, 2.7\]"):
        gym.make(
            "PPCTracking-v0", model_xml=THREE_LINK, reference={"start": [0, 0, 0], "goal": [0, 0, 2.7]}, speed_limit=1.0
        )


def test_a_position_servo_arm_is_rejected_by_the_env_naming_the_actuator():
    with pytest.raises(ValueError, match="actuator 'elbow_servo' on joint 'elbow' is not a torque motor"):
        _make(model_xml=str(ASSETS / "servo_two_link.xml"))
    env = _make(
        model_xml=str(ASSETS / "servo_two_link.xml"),
        joints=["shoulder"],
        w1=0.1,
        reference={"t": T, "q_d": Q_GEARED[:, :1]},
    )
    assert env.unwrapped.plant.joint_names == ["shoulder"]


def _mujoco_clearance(model, qpos_adr, q, links, obstacles) -> float:
    data = mujoco.MjData(model)
    data.qpos[qpos_adr] = q
    mujoco.mj_kinematics(model, data)
    return min(mujoco.mj_geomDistance(model, data, a, b, 10.0, None) for a in links for b in obstacles)


def test_mesh_link_arm_tracks_with_the_zero_action_and_its_clearance_is_mujocos():
    t = np.linspace(0.0, 2.0, 21)
    q_d = np.stack([1.0 + 0.3 * np.sin(np.pi * t), 0.6 + 0.3 * np.sin(np.pi * t)], axis=1)
    env = gym.make(
        "PPCTracking-v0", model_xml=str(ASSETS / "mesh_link_arm.xml"), reference={"t": t, "q_d": q_d}, w1=0.1
    )
    u = env.unwrapped
    model = u.model
    links = [g for g in range(model.ngeom) if model.geom_bodyid[g] >= 2]  # upper arm and the mesh forearm
    obstacles = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) for name in ("table", "block")]
    assert model.geom_type[links[-1]] == mujoco.mjtGeom.mjGEOM_MESH
    _, info = env.reset(seed=0)
    assert info["min_clearance_m"] == pytest.approx(
        _mujoco_clearance(model, u.plant.qpos_adr, q_d[0], links, obstacles), abs=1e-9
    )
    terminated, info = _run_zero_action(env)
    assert not terminated and max(info["max_error_ratio"]) < 1.0
    q_end = u.data.qpos[u.plant.qpos_adr]
    assert u.clearance.min_distance() == pytest.approx(
        _mujoco_clearance(model, u.plant.qpos_adr, q_end, links, obstacles), abs=1e-9
    )
    assert 0.0 < info["min_clearance_m"] < 0.3


def test_mesh_link_arm_tracks_a_planned_reference_with_mujocos_distances():
    reference = {"start": [0.6, 0.8], "goal": [1.0, 0.4], "planner": {"collision": "mujoco"}}
    env = gym.make("PPCTracking-v0", model_xml=str(ASSETS / "mesh_link_arm.xml"), reference=reference, speed_limit=1.0)
    ref = env.unwrapped.reference
    np.testing.assert_allclose(ref.q[0], [0.6, 0.8], atol=1e-9)
    np.testing.assert_allclose(ref.q[-1], [1.0, 0.4], atol=1e-6)
    terminated, info = _run_zero_action(env)
    assert not terminated and max(info["max_error_ratio"]) < 1.0 and info["min_clearance_m"] > 0.0


def test_the_fcl_world_models_a_mesh_link_as_mujoco_does_its_convex_hull():
    from ppc_gym.planning.collision import CollisionWorld

    world = CollisionWorld(str(ASSETS / "mesh_link_arm.xml"), ["shoulder", "elbow"])
    model = world.model
    forearm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "forearm")
    obstacles = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) for name in ("table", "block")]
    qpos_adr = world.qpos_adr
    rng = np.random.default_rng(0)
    gaps = []
    for q in rng.uniform(-2.5, 2.5, (400, 2)):
        expected = _mujoco_clearance(model, qpos_adr, q, [forearm], obstacles)
        got = world.link_distances(q)["forearm"]
        assert (got < 0) == (expected < 0)  # touching or not, as MuJoCo says
        if expected > 0:  # separated: the distance itself (a penetration depth is only bounded by FCL)
            gaps.append(abs(got - expected))
    assert len(gaps) > 300 and max(gaps) < 1e-5


def test_the_bound_search_lever_of_a_mesh_link_reaches_its_farthest_vertex():
    # the ray steps of the bound search are clearance / lever: a short lever could step over an obstacle
    from ppc_gym.planning.bounds import lever_arms
    from ppc_gym.planning.collision import CollisionWorld, geom_vertices

    world = CollisionWorld(str(ASSETS / "mesh_link_arm.xml"), ["shoulder", "elbow"])
    levers = lever_arms(world, [0.6, 0.8])
    model, data = world.model, world.data
    forearm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "forearm")
    points = data.geom_xpos[forearm] + geom_vertices(model, forearm) @ data.geom_xmat[forearm].reshape(3, 3).T
    for j, joint in enumerate(world.joint_ids):
        r = points - data.xanchor[joint]
        farthest = np.linalg.norm(r - np.outer(r @ data.xaxis[joint], data.xaxis[joint]), axis=1).max()
        assert levers[j] >= farthest


# ----- arms we do not ship: links left out of the joints, joints without limits, unsupported models ---------
def _write(tmp_path, name: str, xml: str) -> str:
    path = tmp_path / name
    path.write_text(xml)
    return str(path)


# A passive slide carries the arm; its link A touches the controlled link B at their joint (the capsules
# are collinear and share an end point) and a box stands nearby. MuJoCo never collides a body with its
# parent, so A is no obstacle of B: only the box is.
LEFT_OUT_LINK = """<mujoco><compiler angle="radian"/><worldbody>
  <geom name="box" type="box" size="0.05 0.05 0.05" pos="0.45 0 -0.2"/>
  <body name="A"><joint name="slide" type="slide" axis="0 1 0" range="-0.1 0.1"/>
    <geom name="a" type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
    <body name="B" pos="0.3 0 0"><joint name="j2" axis="0 1 0" range="-1 1"/>
      <geom name="b" type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
      <body name="C" pos="0.3 0 0"><joint name="j3" axis="0 1 0" range="-1 1"/>
        <geom name="c" type="capsule" fromto="0 0 0 0.2 0 0" size="0.03" mass="0.5"/></body></body></body>
</worldbody><actuator><motor joint="j2" ctrlrange="-20 20"/><motor joint="j3" ctrlrange="-10 10"/></actuator></mujoco>"""


@pytest.mark.parametrize("backend", ["fcl", "mujoco"])
def test_a_link_left_out_of_the_joints_is_no_obstacle_of_its_child_link(tmp_path, backend):
    from ppc_gym.planning.mj_collision import collision_world

    path = _write(tmp_path, "left_out.xml", LEFT_OUT_LINK)
    world = collision_world(backend, path, ["j2", "j3"])
    model, data = world.model, mujoco.MjData(world.model)
    box = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "box")
    links = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ("b", "c")]
    for q in ([0.0, 0.0], [0.4, -0.3], [-0.5, 0.8]):  # q = 0: A and B collinear, touching (FCL never returned)
        expected = _mujoco_clearance(model, world.qpos_adr, q, links, [box])
        assert world.min_distance(q) == pytest.approx(expected, abs=1e-4)  # FCL GJK: some 1e-5 m
    mujoco.mj_forward(model, data)  # and MuJoCo's own contacts agree: A and B touch, yet make no contact
    assert data.ncon == 0


def test_the_env_runs_an_arm_whose_parent_link_is_left_out(tmp_path):
    path = _write(tmp_path, "left_out.xml", LEFT_OUT_LINK)
    q_d = np.stack([0.3 * np.sin(np.pi * T), np.zeros_like(T)], axis=1)
    kwargs = {"model_xml": path, "joints": ["j2", "j3"], "reference": {"t": T, "q_d": q_d}, "w1": 0.1}
    with pytest.raises(ValueError, match="'slide'.*passive_joints=True"):  # A's slide has no actuator
        gym.make("PPCTracking-v0", **kwargs)
    env = gym.make("PPCTracking-v0", passive_joints=True, **kwargs)
    _, info = env.reset(seed=0)
    assert info["min_clearance_m"] > 0.0  # the box, not the touching parent link
    terminated, info = _run_zero_action(env)
    assert not terminated and info["min_clearance_m"] > 0.0


UNLIMITED_ELBOW = """<mujoco><compiler angle="radian"/><option timestep="0.001"/><worldbody>
  <geom name="floor" type="plane" size="2 2 0.1" pos="0 0 -0.6"/>
  <body name="upper"><joint name="shoulder" axis="0 1 0" range="-1.5 1.5"/>
    <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
    <body name="fore" pos="0.3 0 0"><joint name="elbow" axis="0 1 0"/>
      <geom type="capsule" fromto="0.05 0 0 0.25 0 0" size="0.03" mass="0.5"/></body></body>
</worldbody><actuator><motor joint="shoulder" ctrlrange="-30 30"/><motor joint="elbow" ctrlrange="-15 15"/></actuator></mujoco>"""


def test_a_joint_without_limits_is_planned_and_bounded_on_its_whole_turn(tmp_path):
    # MuJoCo stores range 0 0 for a joint without limits: read as a range it pinned the elbow at 0
    path = _write(tmp_path, "unlimited.xml", UNLIMITED_ELBOW)
    reference = {"start": [0.0, 0.3], "goal": [0.5, -0.7]}
    env = gym.make("PPCTracking-v0", model_xml=path, reference=reference, speed_limit=0.5)
    u = env.unwrapped
    np.testing.assert_allclose(u.reference.q[[0, -1]], [[0.0, 0.3], [0.5, -0.7]], atol=1e-6)
    assert u.w1[1] > 0.1  # the elbow's bound comes from the floor and w_max, not from a zero range
    terminated, info = _run_zero_action(env)
    assert not terminated and max(info["max_error_ratio"]) < 1.0


TWO_LINK = """<mujoco><compiler angle="radian"/><worldbody>{base}<body name="l1"><joint name="j1" type="{kind}" {axis}/>
  <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
  <body name="l2" pos="0.3 0 0"><joint name="j2" axis="0 1 0" range="-1 1"/>
    <geom type="capsule" fromto="0.05 0 0 0.3 0 0" size="0.03" mass="1"/></body></body>{end}
</worldbody>{tendon}<actuator>{actuator}<motor name="m2" joint="j2" ctrlrange="-5 5"/></actuator></mujoco>"""


def _two_link(tmp_path, kind="hinge", actuator="", tendon="", floating=False) -> str:
    axis = 'axis="0 1 0"' if kind in ("hinge", "slide") else ""
    base, end = ('<body name="base"><freejoint name="float"/><geom type="sphere" size="0.05" mass="1"/>', "</body>")
    xml = TWO_LINK.format(
        kind=kind,
        axis=axis,
        actuator=actuator,
        tendon=tendon,
        base=base if floating else "",
        end=end if floating else "",
    )
    return _write(tmp_path, f"{kind}.xml", xml)


@pytest.mark.parametrize(
    "kind,actuator,tendon,said",
    [
        (
            "ball",
            '<motor name="mb" joint="j1" gear="1 0 0 0 0 0" ctrlrange="-1 1"/>',
            "",
            "'mb' drives the ball joint 'j1'",
        ),
        ("slide", '<motor name="ms" joint="j1" ctrlrange="-1 1"/>', "", "'ms' drives the slide joint 'j1'"),
        (
            "hinge",
            '<motor name="mt" tendon="t" ctrlrange="-1 1"/>',
            '<tendon><fixed name="t"><joint joint="j1" coef="1"/><joint joint="j2" coef="1"/></fixed></tendon>',
            "'mt' has a tendon transmission",
        ),
    ],
)
def test_an_actuator_the_law_cannot_drive_is_named_unless_its_joints_are_chosen(tmp_path, kind, actuator, tendon, said):
    from ppc_gym.plant.sim import Plant

    path = _two_link(tmp_path, kind, actuator, tendon)
    with pytest.raises(ValueError, match="drives hinge joints only") as err:
        Plant(path)  # all actuators by default: this one was silently left out, its joint limp
    assert said in str(err.value) and "joints=[...]" in str(err.value) and "['j2']" in str(err.value)
    assert Plant(path, joints=["j2"]).joint_names == ["j2"]


def test_a_joint_that_cannot_be_controlled_says_why(tmp_path):
    from ppc_gym.plant.sim import Plant

    path = _two_link(tmp_path, "ball", '<motor name="mb" joint="j1" gear="1 0 0 0 0 0" ctrlrange="-1 1"/>')
    with pytest.raises(ValueError, match=r"not actuated hinge joints \('j1' is a ball joint; 'knee' is not a joint"):
        Plant(path, joints=["j1", "knee", "j2"])
    with pytest.raises(ValueError, match="model has no actuators"):
        Plant(
            _write(
                tmp_path, "bare.xml", "<mujoco><worldbody><body><joint/><geom size='0.1'/></body></worldbody></mujoco>"
            )
        )


def test_a_floating_base_is_rejected_by_name(tmp_path):
    from ppc_gym.plant.sim import Plant

    path = _two_link(tmp_path, actuator='<motor joint="j1" ctrlrange="-5 5"/>', floating=True)
    with pytest.raises(ValueError, match=r"joint 'j1' sits on a floating base \(free joint 'float' above it\)"):
        Plant(path)


def test_a_muscle_is_not_called_a_position_servo(tmp_path):
    from ppc_gym.plant.sim import Plant

    path = _two_link(tmp_path, actuator='<muscle name="mu" joint="j1" lengthrange="-1 1"/>')
    with pytest.raises(ValueError, match="actuator 'mu' on joint 'j1' is not a torque motor") as err:
        Plant(path)
    assert "dyntype 'muscle'" in str(err.value) and "servo" not in str(err.value)


CAPSULE_PEDESTAL = """<mujoco><compiler angle="radian"/><worldbody>
  <geom name="pedestal" type="capsule" fromto="0 0 -0.3 0 0 0" size="0.05"/>
  <geom name="post" type="capsule" fromto="0.3 0.2 -0.3 0.3 0.2 0.3" size="0.02"/>
  <body name="l1"><joint name="yaw" axis="0 0 1" range="-2 2"/>
    <geom name="c1" type="capsule" fromto="0 0 0 0 0 0.3" size="0.04" mass="1"/>
    <body name="l2" pos="0 0 0.3"><joint name="pitch" axis="0 1 0" range="-1 1"/>
      <geom name="c2" type="capsule" fromto="0.05 0 0 0.3 0 0" size="0.03" mass="1"/></body></body>
</worldbody><actuator><motor joint="yaw" ctrlrange="-10 10"/><motor joint="pitch" ctrlrange="-10 10"/></actuator></mujoco>"""


def test_a_capsule_link_standing_on_a_capsule_pedestal_is_measured_not_hung(tmp_path):
    """The first link stands end to end on a world capsule (MuJoCo does not filter the pair): FCL's signed
    distance never returned there, so reset hung. Capsule pairs are measured in closed form, as MuJoCo does."""
    import subprocess
    import sys

    path = _write(tmp_path, "pedestal.xml", CAPSULE_PEDESTAL)
    code = (
        "import numpy as np, gymnasium as gym, ppc_gym\n"
        "t = np.linspace(0, 1, 11); q = np.stack([0.5 * t, 0.3 * t], axis=1)\n"
        f"env = gym.make('PPCTracking-v0', model_xml={path!r}, reference={{'t': t, 'q_d': q}}, w1=0.05)\n"
        "print(env.reset(seed=0)[1]['min_clearance_m'])\n"
        "u = env.unwrapped; u.clearance.world.pose([0.4, 0.8])\n"
        "print(min(d for d in u.clearance.world.link_distances([0.4, 0.8]).values()))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-1500:]
    at_start, posed = (float(v) for v in out.stdout.split())
    model = mujoco.MjModel.from_xml_path(path)
    links = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("c1", "c2")]
    obstacles = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("pedestal", "post")]
    assert at_start == pytest.approx(-0.09, abs=1e-12)  # touching axes: both radii deep
    assert at_start == pytest.approx(_mujoco_clearance(model, [0, 1], [0.0, 0.0], links, obstacles), abs=1e-9)
    assert posed == pytest.approx(_mujoco_clearance(model, [0, 1], [0.4, 0.8], links, obstacles), abs=1e-9)


TWO_CAPSULES_AT_ONE_POSE = """<mujoco><compiler angle="radian"/><worldbody>
  <geom name="thin" type="capsule" pos="0.3 0 0.3" size="0.02 0.3"/>
  <geom name="fat" type="capsule" pos="0.3 0 0.3" size="0.07 0.1"/>
  <geom name="box" type="box" pos="-0.3 0 0.3" size="0.05 0.05 0.05"/>
  <body name="l1"><joint name="yaw" axis="0 0 1" range="-3 3"/>
    <geom name="c1" type="capsule" fromto="0 0 0.1 0 0 0.3" size="0.04" mass="1"/>
    <body name="l2" pos="0 0 0.3"><joint name="pitch" axis="0 1 0" range="-1.5 1.5"/>
      <geom name="c2" type="capsule" fromto="0.05 0 0 0.3 0 0" size="0.03" mass="1"/>
      <geom name="s2" type="sphere" pos="0.33 0 0" size="0.03" mass="0.1"/></body></body>
</worldbody></mujoco>"""


def test_capsule_obstacles_at_one_pose_are_each_measured_as_mujoco_does(tmp_path):
    """Two capsule obstacles share a pose (and a box stands apart): the distances of capsule and sphere
    links equal MuJoCo's, exactly where the nearest obstacle is round (depths too), and contact is told by
    their sign."""
    from ppc_gym.planning.collision import CollisionWorld

    path = _write(tmp_path, "two_capsules.xml", TWO_CAPSULES_AT_ONE_POSE)
    world = CollisionWorld(path, ["yaw", "pitch"])
    model = world.model
    ids = {n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("thin", "fat", "box", "c1", "c2", "s2")}
    touched = 0
    for q in np.random.default_rng(0).uniform([-3, -1.5], [3, 1.5], (200, 2)):
        distances = world.link_distances(q)
        for link in ("c1", "c2", "s2"):
            truth = {
                o: _mujoco_clearance(model, world.qpos_adr, q, [ids[link]], [ids[o]]) for o in ("thin", "fat", "box")
            }
            nearest = min(truth, key=truth.get)
            if nearest != "box":  # a sphere or capsule pair, in closed form: depth included
                assert distances[link] == pytest.approx(truth[nearest], abs=1e-9), (q, link)
            elif truth[nearest] >= 0:  # FCL's GJK, to its tolerance (a depth is only a lower bound there)
                assert distances[link] == pytest.approx(truth[nearest], abs=1e-5), (q, link)
            else:
                assert distances[link] < 0, (q, link)
        nearest = min(distances.values())
        touched += nearest < 0
        assert world.in_collision(q) == (nearest < 0) or abs(nearest) < 1e-9
    assert 0 < touched < 200  # both sides of contact were seen


# ----- issue 24: inputs as a user gives them, passive joints, one warning -------------------------------
def test_start_and_goal_may_be_numpy_arrays_or_tuples_and_one_joint_a_string():
    import battery

    base = {"bounds": {"samples": 50, "configurations": 1, "certify_points": 3, "certify_samples": 3}}
    for start, goal in ((np.array([0.3, 0.3, 0.2]), np.array([0.1, 0.0, 0.1])), ((0.3, 0.3, 0.2), (0.1, 0.0, 0.1))):
        reference = {**base, "start": start, "goal": goal}
        u = gym.make("PPCTracking-v0", model_xml=THREE_LINK, reference=reference, speed_limit=1.0).unwrapped
        np.testing.assert_allclose(u.reference.q[0], start, atol=1e-9)
    t = np.linspace(0.0, 1.0, 11)
    one = gym.make(
        "PPCTracking-v0",
        model_xml=str(battery.ARM),
        joints="elbow",
        reference={"t": t, "q_d": 0.1 * t[:, None]},
        w1=0.1,
    ).unwrapped
    assert one.plant.joint_names == ["elbow"]


def test_passive_joints_kept_on_request_are_simulated_and_clearance_is_mujocos():
    import battery

    passive = battery.two_link(
        "passive_floor",
        base_open='<geom name="floor" type="plane" size="2 2 0.1" contype="1" conaffinity="1"/>'
        '<body name="mount" pos="0 0 0.2"><joint name="free_swing" axis="1 0 0"/>'
        '<geom fromto="0 0 0 0 0 0.3" mass="0.5" contype="1" conaffinity="1"/>',
        base_close="</body>",
    )
    t = np.linspace(0.0, 1.0, 11)
    reference = {"t": t, "q_d": np.stack([0.2 * t, -0.1 * t], axis=1)}
    with pytest.raises(ValueError, match="free_swing"):
        gym.make("PPCTracking-v0", model_xml=passive, reference=reference, w1=0.1)
    env = gym.make("PPCTracking-v0", model_xml=passive, reference=reference, w1=0.1, passive_joints=True)
    u = env.unwrapped
    env.reset(seed=0)
    u.data.qpos[0] = 0.8  # the passive joint swings: the clearance follows the simulated state
    data = mujoco.MjData(u.model)
    data.qpos[:] = u.data.qpos
    mujoco.mj_kinematics(u.model, data)
    floor = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    moving = [g for g in range(u.model.ngeom) if g != floor]
    expected = min(mujoco.mj_geomDistance(u.model, data, floor, g, 10.0, None) for g in moving)
    assert u.clearance.min_distance() == pytest.approx(expected, abs=1e-9)


def test_the_coarse_timestep_warning_comes_once_per_make_and_not_with_timestep_s(tmp_path):
    import warnings

    xml = Path(GEARED).read_text().replace('timestep="0.001"', 'timestep="0.01"')
    assert 'timestep="0.01"' in xml
    coarse = tmp_path / "coarse.xml"
    coarse.write_text(xml)
    for options, count in ((None, 1), (PlantOptions(timestep_s=0.001), 0)):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            _make(model_xml=str(coarse), plant_options=options)
        assert sum("physics timestep" in str(w.message) for w in caught) == count
