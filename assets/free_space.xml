<!-- Case 1 scene: Baxter's right arm in free space (floor far below the arm's reach). -->
<mujoco model="free_space">
  <include file="baxter_right_arm.xml"/>
  <visual><global offwidth="960" offheight="720"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".85 .85 .85" rgb2=".75 .75 .75" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="0.5 -0.5 2.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" class="obstacle" type="plane" pos="0 0 -0.93" size="3 3 0.05" material="grid"/>
    <!-- View of the arm for rgb_array frames (ppc_gym.envs.scene uses a camera named "render"). -->
    <camera name="render" mode="fixed" pos="-1.171 -2.211 0.728" xyaxes="0.707 -0.707 0 0.147 0.147 0.978" fovy="60"/>
  </worldbody>
</mujoco>
