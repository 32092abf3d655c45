"""The test set of torque-driven arms for the default gains (docs/arms.md, "Default gains"): MJCF written
here as a new user's arms would come from other packages, with joint damping, frictionloss and armature as
they set them. `write(name, folder)` writes one as a file; `ARM_SET` maps each name to (start pose, extra
PPCTracking-v0 kwargs)."""

from __future__ import annotations

from pathlib import Path

# A link: (joint axis, body offset from its parent, capsule end point, radius, mass, effort N m, joint attributes)
HEADER = """<mujoco model="{name}">
  <compiler angle="radian"/>
  <option timestep="{timestep}" integrator="{integrator}"/>
  <default>
    <joint type="hinge" {joint_defaults}/>
    <geom type="capsule" contype="0" conaffinity="0" rgba="0.8 0.8 0.85 1"/>
  </default>
  <worldbody>
    <light pos="0 -1 2" dir="0 1 -1"/>
"""


def chain(name: str, links, joint_defaults: str = "", timestep: float = 0.001, integrator: str = "implicitfast") -> str:
    """A serial arm from the world: each link a body with one hinge and one capsule, driven by a motor."""
    text = HEADER.format(name=name, timestep=timestep, integrator=integrator, joint_defaults=joint_defaults)
    indent = "    "
    for i, (axis, offset, tip, radius, mass, _, attrs) in enumerate(links, start=1):
        text += f'{indent}<body name="link{i}" pos="{offset}">\n'
        text += f'{indent}  <joint name="joint{i}" axis="{axis}" {attrs}/>\n'
        text += f'{indent}  <geom fromto="0 0 0 {tip}" size="{radius}" mass="{mass}"/>\n'
        indent += "  "
    for _ in links:
        indent = indent[:-2]
        text += f"{indent}</body>\n"
    text += "  </worldbody>\n  <actuator>\n"
    for i, link in enumerate(links, start=1):
        effort = link[5]
        text += f'    <motor name="motor{i}" joint="joint{i}" ctrlrange="-{effort} {effort}"/>\n'
    return text + "  </actuator>\n</mujoco>\n"


Y, Z, X = "0 1 0", "0 0 1", "1 0 0"
ARMS_XML = {
    # a planar 4-link arm in the vertical plane, damping 5 N m s/rad on every joint (as dm_control-style arms)
    "damped_four_link": chain(
        "damped_four_link",
        [
            (Y, "0 0 0.1", "0.3 0 0", 0.04, 1.5, 40, 'range="-2.5 2.5"'),
            (Y, "0.3 0 0", "0.3 0 0", 0.035, 1.0, 25, 'range="-2.5 2.5"'),
            (Y, "0.3 0 0", "0.25 0 0", 0.03, 0.6, 12, 'range="-2.5 2.5"'),
            (Y, "0.25 0 0", "0.15 0 0", 0.025, 0.3, 5, 'range="-2.5 2.5"'),
        ],
        joint_defaults='damping="5" armature="0.005"',
    ),
    # a spatial 6-DoF arm with dry friction on its joints (frictionloss 3 to 1.5 N m on the wrist, 15 to 19 % of its effort limits)
    "friction_six_dof": chain(
        "friction_six_dof",
        [
            (Z, "0 0 0.1", "0 0 0.2", 0.06, 4.0, 150, 'frictionloss="2"'),
            (Y, "0 0 0.2", "0 0 0.4", 0.05, 3.0, 150, 'frictionloss="2" range="-1.8 1.8"'),
            (Y, "0 0 0.4", "0 0 0.35", 0.04, 2.0, 80, 'frictionloss="1" range="-2.5 2.5"'),
            (Z, "0 0 0.35", "0 0 0.1", 0.035, 1.0, 20, 'frictionloss="3"'),
            (Y, "0 0 0.1", "0 0 0.08", 0.03, 0.6, 20, 'frictionloss="3" range="-2 2"'),
            (Z, "0 0 0.08", "0 0 0.06", 0.025, 0.3, 8, 'frictionloss="1.5"'),
        ],
        joint_defaults='damping="0.1" armature="0.02"',
    ),
    # a 7-DoF arm with a Panda's joint axes, effort limits (87, 12 N m), armature 0.1 and damping 1
    "seven_dof_panda_like": chain(
        "seven_dof_panda_like",
        [
            (Z, "0 0 0.1", "0 0 0.33", 0.06, 4.0, 87, 'range="-2.9 2.9"'),
            (Y, "0 0 0.33", "0 0 0.1", 0.06, 4.0, 87, 'range="-1.76 1.76"'),
            (Z, "0 0 0.1", "0 0 0.216", 0.05, 3.0, 87, 'range="-2.9 2.9"'),
            (Y, "0 0 0.216", "0.08 0 0.1", 0.05, 2.5, 87, 'range="-3.0 0.0"'),
            (Z, "0.08 0 0.1", "0 0 0.28", 0.045, 2.5, 12, 'range="-2.9 2.9"'),
            (Y, "0 0 0.28", "0.088 0 0", 0.04, 1.5, 12, 'range="-0.01 3.75"'),
            (Z, "0.088 0 0", "0 0 -0.1", 0.04, 0.7, 12, 'range="-2.9 2.9"'),
        ],
        joint_defaults='damping="1" armature="0.1"',
    ),
    # a 7-DoF arm with an iiwa's axes and torques (320 .. 40 N m), light damping and frictionloss
    "seven_dof_iiwa_like": chain(
        "seven_dof_iiwa_like",
        [
            (Z, "0 0 0.15", "0 0 0.19", 0.07, 4.0, 320, 'range="-2.96 2.96"'),
            (Y, "0 0 0.19", "0 0 0.21", 0.07, 4.0, 320, 'range="-2.09 2.09"'),
            (Z, "0 0 0.21", "0 0 0.19", 0.06, 3.0, 176, 'range="-2.96 2.96"'),
            (Y, "0 0 0.19", "0 0 0.21", 0.06, 2.7, 176, 'range="-2.09 2.09"'),
            (Z, "0 0 0.21", "0 0 0.19", 0.05, 1.7, 110, 'range="-2.96 2.96"'),
            (Y, "0 0 0.19", "0 0 0.08", 0.05, 1.8, 40, 'range="-2.09 2.09"'),
            (Z, "0 0 0.08", "0 0 0.05", 0.04, 0.3, 40, 'range="-3.05 3.05"'),
        ],
        joint_defaults='damping="0.5" frictionloss="0.1" armature="0.05"',
    ),
    # a 7-DoF arm with Baxter-like links and limits, damping 0.7 and armature 0.01, a 2 ms physics step
    "seven_dof_baxter_like": chain(
        "seven_dof_baxter_like",
        [
            (Z, "0 0 0.1", "0.07 0 0.27", 0.06, 5.7, 50, 'range="-1.7 1.7"'),
            (Y, "0.07 0 0.27", "0.1 0 0", 0.06, 3.2, 50, 'range="-2.1 1.0"'),
            (X, "0.1 0 0", "0.27 0 0", 0.05, 4.3, 50, 'range="-3.0 3.0"'),
            (Y, "0.27 0 0", "0.1 0 0", 0.05, 2.1, 50, 'range="-0.05 2.6"'),
            (X, "0.1 0 0", "0.27 0 0", 0.045, 2.3, 15, 'range="-3.0 3.0"'),
            (Y, "0.27 0 0", "0.1 0 0", 0.04, 1.6, 15, 'range="-1.5 2.0"'),
            (X, "0.1 0 0", "0.1 0 0", 0.04, 0.35, 15, 'range="-3.0 3.0"'),
        ],
        joint_defaults='damping="0.7" armature="0.01"',
        timestep=0.002,
    ),
    # a SCARA-like horizontal 4-DoF arm with heavy damping on the light wrist and frictionloss
    "damped_scara": chain(
        "damped_scara",
        [
            (Z, "0 0 0.3", "0.35 0 0", 0.05, 3.0, 60, 'range="-2.6 2.6" damping="5" frictionloss="1"'),
            (Z, "0.35 0 0", "0.3 0 0", 0.04, 2.0, 30, 'range="-2.6 2.6" damping="3" frictionloss="0.5"'),
            (Z, "0.3 0 0", "0 0 -0.1", 0.03, 0.5, 5, 'damping="1" frictionloss="0.2"'),
            (Z, "0 0 -0.1", "0.05 0 0", 0.02, 0.1, 2, 'damping="0.5" frictionloss="0.05"'),
        ],
        joint_defaults='armature="0.001"',
    ),
    # a vertical 3-link arm whose gravity is not compensated (gravity_compensation=False)
    "uncompensated_three_link": chain(
        "uncompensated_three_link",
        [
            (Y, "0 0 0.1", "0.3 0 0", 0.04, 1.5, 40, 'range="-2.5 2.5"'),
            (Y, "0.3 0 0", "0.25 0 0", 0.035, 1.0, 20, 'range="-2.5 2.5"'),
            (Y, "0.25 0 0", "0.15 0 0", 0.03, 0.4, 8, 'range="-2.5 2.5"'),
        ],
        joint_defaults='damping="0.3" frictionloss="0.1" armature="0.01"',
    ),
    # a reacher-like planar 2-link: tiny links, armature 1 and damping 1 as in Gymnasium's Reacher
    "reacher_like": chain(
        "reacher_like",
        [
            (Z, "0 0 0.01", "0.1 0 0", 0.01, 0.035, 2, ""),
            (Z, "0.1 0 0", "0.11 0 0", 0.01, 0.035, 2, 'range="-3.0 3.0"'),
        ],
        joint_defaults='damping="1" armature="1"',
        integrator="Euler",
    ),
}

# name -> (start pose, extra PPCTracking-v0 kwargs)
ARM_SET = {
    "damped_four_link": ([0.3, -0.5, 0.4, 0.2], {}),
    "friction_six_dof": ([0.0, 0.5, 0.8, 0.0, 0.4, 0.0], {}),
    "seven_dof_panda_like": ([0.0, -0.3, 0.0, -1.8, 0.0, 1.5, 0.8], {}),
    "seven_dof_iiwa_like": ([0.0, 0.4, 0.0, -1.0, 0.0, 0.6, 0.0], {}),
    "seven_dof_baxter_like": ([-0.27, -1.05, 0.0, 0.49, -0.08, -0.06, 0.03], {}),
    "damped_scara": ([0.3, -0.6, 0.0, 0.0], {}),
    "uncompensated_three_link": ([0.2, -0.3, 0.2], {"gravity_compensation": False}),
    "reacher_like": ([0.0, 0.5], {}),
}


def write(name: str, folder) -> str:
    path = Path(folder) / f"{name}.xml"
    path.write_text(ARMS_XML[name])
    return str(path)
