"""Issue 23 item 3: a pair MuJoCo itself never collides (parent and child, `<contact><exclude>`,
contype/conaffinity masks that do not match, `<flag contact="disable"/>`) is no clearance either, in
the FCL world, the MuJoCo world and the env's `min_clearance_m`; an explicit `<pair>` is one whatever
its masks. Small MJCF models written here: a planar two-link arm and one obstacle of each kind."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from ppc_gym.planning.collision import CollisionWorld
from ppc_gym.planning.mj_collision import MujocoCollisionWorld

ARM = """<mujoco model="pairs">
  <compiler angle="radian"/>
  <option timestep="0.001">{flag}</option>
  <default>
    <joint type="hinge" axis="0 1 0" damping="0.1" range="-2.5 2.5"/>
    <geom contype="1" conaffinity="2"/>
    <motor ctrlrange="-30 30"/>
  </default>
  <worldbody>
    <!-- the one ordinary obstacle: 0.32 m from either link at q = 0 -->
    <geom name="wall" type="box" size="0.05 0.3 0.1" pos="0.4 0 0.7" contype="2" conaffinity="1"/>
    <!-- masks that match no link's (contype 4 & conaffinity 2, contype 1 & conaffinity 4): 0.07 m -->
    <geom name="ghost" type="box" size="0.05 0.3 0.05" pos="-0.15 0 0.6" contype="4" conaffinity="4"/>
    <!-- no mask bit at all, but an explicit pair with link2: 0.17 m from it -->
    <geom name="paired" type="box" size="0.05 0.3 0.05" pos="0.25 0 0.95" contype="0" conaffinity="0"/>
    <body name="post">
      <!-- excluded from both links: 0.12 m from link1 -->
      <geom name="excluded" type="box" size="0.05 0.3 0.05" pos="0.2 0 0.65" contype="2" conaffinity="1"/>
    </body>
    <body name="base" pos="0 0 0.5">
      <!-- a joint the task does not control: the base is an obstacle, to link2 (0.22 m) but not to
           link1, its child, which overlaps it at their joint (MuJoCo's parent filter) -->
      <joint name="turn" axis="0 0 1" damping="10"/>
      <geom name="base" type="cylinder" size="0.05 0.05" euler="1.5707963 0 0" contype="2" conaffinity="1"/>
      <body name="link1">
        <joint name="shoulder"/>
        <geom name="link1" type="capsule" size="0.03" fromto="0 0 0 0 0 0.3" mass="1.0"/>
        <body name="link2" pos="0 0 0.3">
          <joint name="elbow"/>
          <geom name="link2" type="capsule" size="0.03" fromto="0 0 0 0 0 0.25" mass="0.7"/>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="post" body2="link1"/>
    <exclude body1="post" body2="link2"/>
    <pair geom1="link2" geom2="paired"/>
  </contact>
  <actuator>
    <motor name="shoulder" joint="shoulder"/>
    <motor name="elbow" joint="elbow"/>
    <motor name="turn" joint="turn"/>
  </actuator>
</mujoco>
"""
JOINTS = ["shoulder", "elbow"]
ARM_ONLY = {"link1", "link2"}


@pytest.fixture()
def arm(tmp_path):
    path = tmp_path / "pairs.xml"
    path.write_text(ARM.format(flag=""))
    return path


@pytest.fixture()
def no_contacts(tmp_path):
    path = tmp_path / "no_contacts.xml"
    path.write_text(ARM.format(flag='<flag contact="disable"/>'))
    return path


def mujoco_contact_pairs(path) -> set[tuple[str, str]]:
    """(link, obstacle) pairs MuJoCo's own collision detection reports, with every geom's margin
    raised so far that each pair it checks gives a contact."""
    m = mujoco.MjModel.from_xml_path(str(path))
    m.geom_margin[:] = 10.0
    m.pair_margin[:] = 10.0  # an explicit pair has its own margin
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    names = {g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)}
    pairs = set()
    for c in d.contact[: d.ncon]:
        a, b = names[c.geom1], names[c.geom2]
        if (a in ARM_ONLY) != (b in ARM_ONLY):  # arm against scene (self-collision is no clearance)
            pairs.add((a, b) if a in ARM_ONLY else (b, a))
    return pairs


def distance(path, link: str, obstacle: str, q) -> float:
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    d.qpos[[m.joint(j).qposadr[0] for j in JOINTS]] = q
    mujoco.mj_kinematics(m, d)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in (link, obstacle)]
    return mujoco.mj_geomDistance(m, d, *ids, 10.0, None)


def world_pairs(world) -> set[tuple[str, str]]:
    if isinstance(world, CollisionWorld):
        return {(lk, ob) for lk in world.links for ob in world.obstacle_names if (lk, ob) not in world._skip}
    name = world._geom_name
    return {(name(int(a)), name(int(b))) for a, b in zip(world._geom1, world._geom2)}


@pytest.mark.parametrize("backend", [CollisionWorld, MujocoCollisionWorld])
def test_clearance_pairs_are_those_mujoco_collides(arm, backend):
    mujoco_pairs = mujoco_contact_pairs(arm)
    # the model is as meant: the wall, the explicit pair, and the base for link2 (not its child link1)
    assert mujoco_pairs == {("link1", "wall"), ("link2", "wall"), ("link2", "paired"), ("link2", "base")}
    world = backend(arm, JOINTS)
    assert world_pairs(world) == mujoco_pairs
    assert "ghost" not in world.obstacle_names and "excluded" not in world.obstacle_names
    assert ("link1", "base") not in world_pairs(world)  # a child and its parent
    q = np.zeros(2)
    contact = world.closest(q)
    assert (contact.link, contact.obstacle) == ("link2", "paired")
    # 0.17 m (the explicit pair), not 0.07 (ghost), 0.12 (excluded) or a penetration of the parent
    assert world.min_distance(q) == pytest.approx(distance(arm, "link2", "paired", q), abs=1e-5)
    assert world.min_distance(q) == pytest.approx(0.17, abs=1e-4)
    rng = np.random.default_rng(0)
    for q in rng.uniform(-1.0, 1.0, (20, 2)):
        expected = min(distance(arm, lk, ob, q) for lk, ob in mujoco_pairs)
        assert world.min_distance(q) == pytest.approx(expected, abs=1e-4)


@pytest.mark.parametrize("backend", [CollisionWorld, MujocoCollisionWorld])
def test_contacts_disabled_leave_no_obstacle(no_contacts, backend):
    assert mujoco_contact_pairs(no_contacts) == set()
    with pytest.raises(ValueError, match="no obstacles"):
        backend(no_contacts, JOINTS)
    world = backend(no_contacts, JOINTS, allow_empty=True)
    assert world.obstacle_names == [] and world.min_distance(np.zeros(2)) == np.inf


def env_clearance(path) -> float | None:
    t = np.linspace(0.0, 0.5, 11)
    env = gym.make(
        "PPCTracking-v0",
        model_xml=str(path),
        joints=JOINTS,
        w1=0.05,
        duration_s=0.3,
        reference={"t": t, "q_d": np.zeros((len(t), 2))},
    )
    try:
        _, info = env.reset(seed=0)
        return info["min_clearance_m"]
    finally:
        env.close()


def test_the_envs_clearance_leaves_out_the_pairs_mujoco_never_collides(arm, no_contacts):
    assert env_clearance(arm) == pytest.approx(distance(arm, "link2", "paired", np.zeros(2)), abs=1e-5)
    assert env_clearance(no_contacts) is None
