<!-- A small planar 3-link arm (not Baxter) for the generic env's tests: hinge joints about y,
     motors in torque, a wall to the side that the arm only reaches if it swings far. -->
<mujoco model="three_link_arm">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <joint type="hinge" axis="0 1 0" damping="0.1" range="-2.5 2.5"/>
    <geom type="capsule" size="0.03" rgba="0.2 0.4 0.8 1" contype="1" conaffinity="2"/>
    <motor ctrlrange="-30 30"/>
  </default>
  <worldbody>
    <light pos="0 -1 2" dir="0 1 -1"/>
    <geom name="floor" type="plane" size="2 2 0.05" pos="0 0 -0.2" rgba="0.8 0.8 0.8 1" contype="2" conaffinity="1"/>
    <geom name="wall" type="box" size="0.05 0.3 0.4" pos="0.55 0 0.5" rgba="0.6 0.4 0.2 1" contype="2" conaffinity="1"/>
    <body name="base" pos="0 0 0.5">
      <geom type="cylinder" size="0.05 0.05" euler="1.5707963 0 0" contype="0" conaffinity="0"/>
      <body name="link1">
        <joint name="shoulder"/>
        <geom fromto="0 0 0 0 0 0.3" mass="1.0"/>
        <body name="link2" pos="0 0 0.3">
          <joint name="elbow"/>
          <geom fromto="0 0 0 0 0 0.25" mass="0.7"/>
          <body name="link3" pos="0 0 0.25">
            <joint name="wrist"/>
            <geom fromto="0 0 0 0 0 0.15" mass="0.3"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder"/>
    <motor name="elbow" joint="elbow"/>
    <motor name="wrist" joint="wrist"/>
  </actuator>
</mujoco>
