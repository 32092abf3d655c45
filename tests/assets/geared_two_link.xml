<!-- A planar 2-link arm driven through gearboxes (not Baxter): gear="50" on the shoulder with
     ctrl in [-1, 1] (50 N m at the joint), gear="20" on the elbow whose forcerange (1.5) is
     tighter than its ctrlrange (2): 30 N m at the joint. For the actuator-unit tests. -->
<mujoco model="geared_two_link">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <joint type="hinge" axis="0 1 0" damping="0.2" armature="0.01" range="-2.5 2.5"/>
    <geom type="capsule" size="0.03" rgba="0.3 0.6 0.3 1" contype="1" conaffinity="2"/>
  </default>
  <worldbody>
    <light pos="0 -1 2" dir="0 1 -1"/>
    <body name="base" pos="0 0 0.6">
      <geom type="cylinder" size="0.05 0.05" euler="1.5707963 0 0" contype="0" conaffinity="0"/>
      <body name="upper">
        <joint name="shoulder"/>
        <geom fromto="0 0 0 0 0 0.35" mass="1.5"/>
        <body name="fore" pos="0 0 0.35">
          <joint name="elbow"/>
          <geom fromto="0 0 0 0 0 0.3" mass="0.8"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder_motor" joint="shoulder" gear="50" ctrlrange="-1 1"/>
    <motor name="elbow_motor" joint="elbow" gear="20" ctrlrange="-2 2" forcerange="-1.5 1.5"/>
  </actuator>
</mujoco>
