<!-- Case 2/3 scene: Baxter's right arm in front of a bookshelf (the paper's Figure 6).
     The shelf body sits on the S0 axis, turned like the arm mount (yaw -45 deg), so that its
     local x runs straight out from the shoulder: the front edge is 0.495 m out, the back 0.925 m.
     Four boards make three layers 0.35 m apart (0.326 m clear, boards at z = -0.05, 0.30, 0.65, 1.00 m); the hand moves from the
     middle layer to the lower one, which forces upper and lower arm to fold back out of the
     shelf and in again.  Every board, side and back is a box of class "obstacle": the planner's
     FCL world is built from these geoms (ppc_gym.planning.collision), never from a copy. -->
<mujoco model="shelf">
  <include file="baxter_right_arm.xml"/>
  <visual><global offwidth="960" offheight="720"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".85 .85 .85" rgb2=".75 .75 .75" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="0.5 -0.5 2.5" dir="0 0 -1" directional="true"/>
    <light pos="-0.5 -0.2 1.5" dir="1 -1 -0.6"/>
    <geom name="floor" class="obstacle" type="plane" pos="0 0 -0.93" size="3 3 0.05" material="grid"/>
    <body name="shelf" pos="0.064 -0.259 0" euler="0 0 -0.7854">
      <geom name="board_0" class="obstacle" type="box" pos="0.71 0 -0.05" size="0.215 0.30 0.012" rgba="0.62 0.45 0.28 1"/>
      <geom name="board_1" class="obstacle" type="box" pos="0.71 0 0.30" size="0.215 0.30 0.012" rgba="0.62 0.45 0.28 1"/>
      <geom name="board_2" class="obstacle" type="box" pos="0.71 0 0.65" size="0.215 0.30 0.012" rgba="0.62 0.45 0.28 1"/>
      <geom name="board_3" class="obstacle" type="box" pos="0.71 0 1.00" size="0.215 0.30 0.012" rgba="0.62 0.45 0.28 1"/>
      <geom name="side_left" class="obstacle" type="box" pos="0.71 0.312 0.475" size="0.215 0.012 0.537" rgba="0.62 0.45 0.28 1"/>
      <geom name="side_right" class="obstacle" type="box" pos="0.71 -0.312 0.475" size="0.215 0.012 0.537" rgba="0.62 0.45 0.28 1"/>
      <geom name="back" class="obstacle" type="box" pos="0.935 0 0.475" size="0.01 0.324 0.537" rgba="0.62 0.45 0.28 1"/>
      <!-- the base of the shelf: down to the floor under the lowest board -->
      <geom name="plinth" class="obstacle" type="box" pos="0.71 0 -0.497" size="0.215 0.324 0.421" rgba="0.62 0.45 0.28 1"/>
    </body>
    <!-- Depth camera where the robot's head (Kinect) would be, looking at the shelf: the
         point-cloud path (ppc_gym.planning.pointcloud) renders it and builds an octree. -->
    <camera name="depth" mode="fixed" pos="0.15 -0.05 0.95" xyaxes="-0.707 -0.707 0 0.34 -0.34 0.877" fovy="70"/>
    <!-- View of the arm for rgb_array frames (ppc_gym.envs.scene uses a camera named "render"). -->
    <camera name="render" mode="fixed" pos="-1.162 -0.186 1.397" xyaxes="-0.259 -0.966 0 0.554 -0.148 0.819" fovy="45"/>
  </worldbody>
</mujoco>
