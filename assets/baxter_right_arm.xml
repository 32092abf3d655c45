<!-- Baxter's right arm on its torso and pedestal, from RethinkRobotics baxter_common
     (baxter_base.urdf.xacro): joint frames, limits, inertials, damping 0.7 N m s/rad,
     capsules of the description's collision cylinders.  Angles are radians; euler is the
     URDF's fixed-axis roll-pitch-yaw (eulerseq XYZ).  Arm links carry gravcomp="1": the robot
     compensates its own links; the payload body has none (the robot does not know it).
     Collision groups: arm geoms contype 1 / conaffinity 2, obstacles (torso, shelf)
     contype 2 / conaffinity 1, so the arm collides with the scene but not with itself. -->
<mujoco model="baxter_right_arm">
  <compiler angle="radian" eulerseq="XYZ" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <!-- armature: reflected rotor inertia, absent from the URDF; see README "Plant fidelity".
         Without it W2 (0.0005 kg m^2 about its axis) chatters under any 1 kHz torque feedback. -->
    <joint damping="0.7" armature="0.01"/>
    <geom contype="1" conaffinity="2" condim="3" rgba="0.55 0.12 0.12 1"/>
    <default class="obstacle">
      <geom contype="2" conaffinity="1" rgba="0.25 0.25 0.27 1"/>
    </default>
    <default class="link">
      <geom type="capsule" size="0.06"/>
    </default>
  </default>

  <worldbody>
    <body name="torso" pos="0 0 0">
      <geom name="torso" class="obstacle" type="box" pos="-0.04 0 0.05" size="0.13 0.13 0.36"/>
      <geom name="pedestal" class="obstacle" type="cylinder" pos="-0.04 0 -0.62" size="0.16 0.31"/>
      <body name="right_arm_mount" pos="0.024645 -0.219645 0.118588" euler="0 0 -0.7854">
        <body name="right_upper_shoulder" pos="0.055695 0 0.011038" gravcomp="1">
          <joint name="right_s0" axis="0 0 1" range="-1.70168 1.70168" actuatorfrcrange="-50 50"/>
          <inertial pos="0.01783 0.00086 0.19127" mass="5.70044"
                    fullinertia="0.04709102 0.03766976 0.03595988 0.00012788 0.00614870 0.00078087"/>
          <geom name="upper_shoulder" class="link" fromto="0 0 0 0 0 0.2722"/>
          <body name="right_lower_shoulder" pos="0.069 0 0.27035" euler="-1.5707963267949 0 0" gravcomp="1">
            <joint name="right_s1" axis="0 0 1" range="-2.147 1.047" actuatorfrcrange="-50 50"/>
            <inertial pos="0.06845 0.00269 -0.00529" mass="3.22698"
                      fullinertia="0.01175209 0.02788598 0.02078749 -0.00030096 0.00207676 -0.00018822"/>
            <geom name="lower_shoulder" class="link" fromto="0 0 -0.06 0 0 0.06"/>
            <body name="right_upper_elbow" pos="0.102 0 0" euler="1.5707963267949 0 1.5707963267949" gravcomp="1">
              <joint name="right_e0" axis="0 0 1" range="-3.05418 3.05418" actuatorfrcrange="-50 50"/>
              <inertial pos="-0.00276 0.00132 0.18086" mass="4.31272"
                        fullinertia="0.02661734 0.02844355 0.01248008 0.00029271 0.00392190 0.00108389"/>
              <geom name="upper_elbow" class="link" fromto="0 0 -0.107 0 0 0.273"/>
              <body name="right_lower_elbow" pos="0.069 0 0.26242" euler="-1.5707963267949 -1.5707963267949 0" gravcomp="1">
                <joint name="right_e1" axis="0 0 1" range="-0.05 2.618" actuatorfrcrange="-50 50"/>
                <inertial pos="0.02611 0.00159 -0.01117" mass="2.07206"
                          fullinertia="0.00711583 0.01318228 0.00926852 0.00036036 0.00074595 -0.00019663"/>
                <geom name="lower_elbow" class="link" fromto="0 0 -0.05 0 0 0.05"/>
                <body name="right_upper_forearm" pos="0.10359 0 0" euler="1.5707963267949 0 1.5707963267949" gravcomp="1">
                  <joint name="right_w0" axis="0 0 1" range="-3.059 3.059" actuatorfrcrange="-15 15"/>
                  <inertial pos="-0.00168 0.0046 0.13952" mass="2.24665"
                            fullinertia="0.01667743 0.01675457 0.00374631 0.00018404 0.00018658 -0.00064732"/>
                  <geom name="upper_forearm" class="link" fromto="0 0 -0.088 0 0 0.272"/>
                  <body name="right_lower_forearm" pos="0.01 0 0.2707" euler="-1.5707963267949 -1.5707963267949 0" gravcomp="1">
                    <joint name="right_w1" axis="0 0 1" range="-1.5708 2.094" actuatorfrcrange="-15 15"/>
                    <inertial pos="0.06041 0.00697 0.006" mass="1.60979"
                              fullinertia="0.00387607 0.00700538 0.00552755 -0.00044385 -0.00021115 0.00015348"/>
                    <geom name="lower_forearm" class="link" fromto="0 0 -0.05 0 0 0.05"/>
                    <body name="right_wrist" pos="0.115975 0 0" euler="1.5707963267949 0 1.5707963267949" gravcomp="1">
                      <joint name="right_w2" axis="0 0 1" range="-3.059 3.059" actuatorfrcrange="-15 15"/>
                      <inertial pos="0.00198 0.00125 0.01855" mass="0.35093"
                                fullinertia="0.00025289 0.00026886 0.00030741 0.00000575 -0.00000159 -0.00000520"/>
                      <geom name="wrist" class="link" fromto="0 0 -0.0825 0 0 0.0825"/>
                      <body name="right_hand" pos="0 0 0.11355" gravcomp="1">
                        <inertial pos="0.01093 0.00042 -0.01532" mass="0.19125"
                                  fullinertia="0.00017588 0.00021166 0.00023745 0.00000147 0.00002436 0.00000173"/>
                        <geom name="hand" class="link" size="0.04" fromto="0 0 -0.0464 0 0 0"/>
                        <site name="hand" pos="0 0 0" size="0.01" rgba="0 0.8 0 1"/>
                        <!-- Payload: mass and inertia are set per episode by ppc_gym.plant.set_payload.
                             A small solid sphere; visual only (contype 0) so a zero payload changes nothing. -->
                        <body name="payload" pos="0 0 0.04">
                          <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-12 1e-12 1e-12"/>
                          <geom name="payload" type="sphere" size="0.04" contype="0" conaffinity="0"
                                rgba="0.9 0.7 0.1 1" group="1"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="torso" body2="right_upper_shoulder"/>
  </contact>

  <actuator>
    <motor name="right_s0" joint="right_s0" ctrlrange="-50 50"/>
    <motor name="right_s1" joint="right_s1" ctrlrange="-50 50"/>
    <motor name="right_e0" joint="right_e0" ctrlrange="-50 50"/>
    <motor name="right_e1" joint="right_e1" ctrlrange="-50 50"/>
    <motor name="right_w0" joint="right_w0" ctrlrange="-15 15"/>
    <motor name="right_w1" joint="right_w1" ctrlrange="-15 15"/>
    <motor name="right_w2" joint="right_w2" ctrlrange="-15 15"/>
  </actuator>
</mujoco>
