"""MuJoCo planes are half-spaces in the collision world: the clearance of an arm next to a plane
equals MuJoCo's own distance (mj_geomDistance), wherever the arm is and whatever the plane's size."""

import re
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import ppc_gym  # noqa: F401
from ppc_gym.planning.collision import CollisionWorld

ARM = Path(__file__).parent / "assets" / "three_link_arm.xml"
JOINTS = ["shoulder", "elbow", "wrist"]
LINK_SHAPES = {  # the wrist link as each convex shape the world models against a plane
    "capsule": '<geom fromto="0 0 0 0 0 0.15" mass="0.3"/>',
    "box": '<geom type="box" size="0.03 0.04 0.07" pos="0 0 0.07" euler="0.3 0 0.2" mass="0.3"/>',
    "cylinder": '<geom type="cylinder" size="0.03 0.07" pos="0 0 0.07" euler="0 0.4 0" mass="0.3"/>',
    "sphere": '<geom type="sphere" size="0.05" pos="0 0 0.1" mass="0.3"/>',
    "ellipsoid": '<geom type="ellipsoid" size="0.03 0.05 0.08" pos="0 0 0.08" euler="0.5 0.2 0" mass="0.3"/>',
}


def _arm_on_a_small_tilted_plane(wrist: str) -> str:
    """The test arm with only a plane (its drawn size 0.2 m, far smaller than the arm's reach), tilted
    and raised so that some configurations go through it; the wall removed."""
    xml = ARM.read_text()
    xml = xml.replace('size="2 2 0.05" pos="0 0 -0.2"', 'size="0.2 0.2 0.05" pos="0.1 0 0.05" euler="0.2 0.1 0"')
    xml = re.sub(r'<geom name="wall"[^>]*/>', "", xml)
    return xml.replace(LINK_SHAPES["capsule"], LINK_SHAPES[wrist])


def _mujoco_distance(model, data, world, q) -> float:
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    return min(mujoco.mj_geomDistance(model, data, int(g), floor, 10.0, None) for g in world.link_geoms)


@pytest.mark.parametrize("wrist", sorted(LINK_SHAPES))
def test_plane_clearance_equals_mujocos_distance_everywhere(wrist):
    model = mujoco.MjModel.from_xml_string(_arm_on_a_small_tilted_plane(wrist))
    data = mujoco.MjData(model)
    world = CollisionWorld(model, JOINTS)
    assert world.obstacle_names == ["floor"]
    ours, theirs = [], []
    for q in np.random.default_rng(0).uniform(-2.5, 2.5, (150, 3)):
        ours.append(world.min_distance(q))
        theirs.append(_mujoco_distance(model, data, world, q))
        assert world.in_collision(q) == (ours[-1] < 0)
    ours, theirs = np.array(ours), np.array(theirs)
    assert (ours < 0).sum() >= 5 and (ours > 0.3).sum() >= 5  # through the plane and far beyond its drawn size
    np.testing.assert_allclose(ours, theirs, atol=1e-6)


def test_env_clearance_next_to_a_plane_is_mujocos_distance(tmp_path):
    path = tmp_path / "arm.xml"
    path.write_text(_arm_on_a_small_tilted_plane("capsule"))
    t = np.linspace(0.0, 0.5, 6)
    q_d = np.stack([1.0 + 0.2 * t, 0.3 * t, np.zeros_like(t)], axis=1)
    env = gym.make("PPCTracking-v0", model_xml=str(path), reference={"t": t, "q_d": q_d}, w1=0.2)
    _, info = env.reset(seed=0)
    u = env.unwrapped
    world = u.clearance.world
    expected = _mujoco_distance(u.model, mujoco.MjData(u.model), world, q_d[0])
    assert info["min_clearance_m"] == pytest.approx(expected, abs=1e-6)


def _arm_on_a_height_field(tmp_path) -> str:
    xml = ARM.read_text().replace(
        '<geom name="floor" type="plane" size="2 2 0.05" pos="0 0 -0.2" rgba="0.8 0.8 0.8 1" contype="2" '
        'conaffinity="1"/>',
        '<geom name="terrain" type="hfield" hfield="terrain" pos="0 0 -0.2" contype="2" conaffinity="1"/>',
    )
    xml = xml.replace(
        "<worldbody>",
        '<asset><hfield name="terrain" nrow="3" ncol="3" '
        'elevation="0 1 0 1 0 1 0 1 0" size="1 1 0.05 0.1"/></asset><worldbody>',
        1,
    )
    assert 'name="terrain"' in xml
    path = tmp_path / "hfield_arm.xml"
    path.write_text(xml)
    return str(path)


def test_a_height_field_fails_only_where_planning_needs_it(tmp_path):
    """The env's clearance comes from MuJoCo's distances there; FCL's planning world names the geom."""
    path = _arm_on_a_height_field(tmp_path)
    t = np.linspace(0.0, 0.5, 6)
    q_d = np.tile([2.2, 0.9, 0.0], (6, 1))  # the wrist close above the terrain
    env = gym.make("PPCTracking-v0", model_xml=path, reference={"t": t, "q_d": q_d}, w1=0.2)
    _, info = env.reset(seed=0)
    model = env.unwrapped.model
    data = mujoco.MjData(model)
    data.qpos[:] = q_d[0]
    mujoco.mj_kinematics(model, data)
    terrain = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "terrain")
    links = [g for g in range(model.ngeom) if model.geom_bodyid[g] >= 2]
    expected = min(mujoco.mj_geomDistance(model, data, g, terrain, 10.0, None) for g in links)
    assert 0.0 < info["min_clearance_m"] == pytest.approx(expected, abs=1e-9)
    _, _, terminated, _, _ = env.step(np.zeros(9))
    assert not terminated
    with pytest.raises(
        ValueError,
        match=r"geom 'terrain' is a hfield, which the collision world does not model "
        r"\(it models box, capsule",
    ):
        gym.make(
            "PPCTracking-v0", model_xml=path, reference={"start": [0, 0, 0], "goal": [0.3, 0.2, 0.1]}, speed_limit=1.0
        )
