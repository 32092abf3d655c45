<!-- A planar 2-link arm (not Baxter) whose forearm is a mesh (a tapered bar, collided by MuJoCo
     as its convex hull), geared motors (gear 10), over a table plane with a box on it. -->
<mujoco model="mesh_link_arm">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <asset>
    <mesh name="tapered_bar" vertex="-0.03 -0.03 0  0.03 -0.03 0  0.03 0.03 0  -0.03 0.03 0
                                     -0.015 -0.015 0.3  0.015 -0.015 0.3  0.015 0.015 0.3  -0.015 0.015 0.3"/>
  </asset>
  <default>
    <joint type="hinge" axis="0 1 0" damping="0.2" armature="0.01" range="-2.5 2.5"/>
    <geom contype="1" conaffinity="2" rgba="0.7 0.5 0.2 1"/>
    <motor gear="10" ctrlrange="-3 3"/>
  </default>
  <worldbody>
    <light pos="0 -1 2" dir="0 1 -1"/>
    <geom name="table" type="plane" size="0.5 0.5 0.05" rgba="0.8 0.8 0.8 1" contype="2" conaffinity="1"/>
    <geom name="block" type="box" size="0.05 0.1 0.05" pos="0.45 0 0.05" contype="2" conaffinity="1"/>
    <body name="base" pos="0 0 0.45">
      <body name="upper">
        <joint name="shoulder"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.3" size="0.03" mass="1.2"/>
        <body name="fore" pos="0 0 0.3">
          <joint name="elbow"/>
          <geom name="forearm" type="mesh" mesh="tapered_bar" mass="0.6"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder"/>
    <motor name="elbow" joint="elbow"/>
  </actuator>
</mujoco>
