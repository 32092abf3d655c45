<!-- A planar 2-link arm whose elbow is driven by a position servo (kp 100) and whose shoulder by a
     plain motor: the plant must reject the servo, which would fight the PPC law, and accept the
     shoulder alone. -->
<mujoco model="servo_two_link">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <joint type="hinge" axis="0 1 0" damping="0.2" range="-2.5 2.5"/>
    <geom type="capsule" size="0.03" contype="1" conaffinity="2"/>
  </default>
  <worldbody>
    <body name="upper" pos="0 0 0.6">
      <joint name="shoulder"/>
      <geom fromto="0 0 0 0 0 0.35" mass="1.5"/>
      <body name="fore" pos="0 0 0.35">
        <joint name="elbow"/>
        <geom fromto="0 0 0 0 0 0.3" mass="0.8"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder_motor" joint="shoulder" ctrlrange="-20 20"/>
    <position name="elbow_servo" joint="elbow" kp="100" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
