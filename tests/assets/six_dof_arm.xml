<!-- A spatial 6-DoF arm written for the generic env's tests (not Baxter, nobody tuned gains for it):
     a z-y-y-z-y-z joint chain as on common industrial and research arms, links from 4 kg down to
     0.3 kg, geared motors (gear 100 .. 10, ctrlrange +-1 .. +-2: 150 .. 8 N m at the joints), rotor
     armature, a table plane under it and a box beside it. -->
<mujoco model="six_dof_arm">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <joint type="hinge" damping="0.5" armature="0.02" range="-2.8 2.8"/>
    <geom type="capsule" rgba="0.85 0.85 0.9 1" contype="1" conaffinity="2"/>
  </default>
  <worldbody>
    <light pos="0 -1 2" dir="0 1 -1"/>
    <geom name="table" type="plane" size="1 1 0.05" rgba="0.7 0.7 0.7 1" contype="2" conaffinity="1"/>
    <geom name="box" type="box" size="0.08 0.08 0.12" pos="0.45 0.3 0.12" rgba="0.6 0.3 0.2 1" contype="2" conaffinity="1"/>
    <body name="base" pos="0 0 0.05">
      <geom type="cylinder" size="0.08 0.05" contype="0" conaffinity="0"/>
      <body name="link1" pos="0 0 0.05">
        <joint name="j1" axis="0 0 1"/>
        <geom fromto="0 0 0 0 0 0.2" size="0.06" mass="4.0"/>
        <body name="link2" pos="0 0 0.2">
          <joint name="j2" axis="0 1 0" range="-1.8 1.8"/>
          <geom fromto="0 0 0 0 0 0.4" size="0.05" mass="3.0"/>
          <body name="link3" pos="0 0 0.4">
            <joint name="j3" axis="0 1 0" range="-2.5 2.5"/>
            <geom fromto="0 0 0 0 0 0.35" size="0.04" mass="2.0"/>
            <body name="link4" pos="0 0 0.35">
              <joint name="j4" axis="0 0 1"/>
              <geom fromto="0 0 0 0 0 0.1" size="0.035" mass="1.0"/>
              <body name="link5" pos="0 0 0.1">
                <joint name="j5" axis="0 1 0" range="-2.0 2.0"/>
                <geom fromto="0 0 0 0 0 0.08" size="0.03" mass="0.6"/>
                <body name="link6" pos="0 0 0.08">
                  <joint name="j6" axis="0 0 1" armature="0.005"/>
                  <geom type="box" size="0.04 0.02 0.02" pos="0 0 0.03" mass="0.3"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m1" joint="j1" gear="100" ctrlrange="-1.5 1.5"/>
    <motor name="m2" joint="j2" gear="100" ctrlrange="-1.5 1.5"/>
    <motor name="m3" joint="j3" gear="50" ctrlrange="-1.6 1.6"/>
    <motor name="m4" joint="j4" gear="20" ctrlrange="-1 1"/>
    <motor name="m5" joint="j5" gear="20" ctrlrange="-1 1"/>
    <motor name="m6" joint="j6" gear="10" ctrlrange="-0.8 0.8"/>
  </actuator>
</mujoco>
