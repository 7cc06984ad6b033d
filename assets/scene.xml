<!--
  BallSort scene: floor, pick-up table, lights and the overhead camera.  The configured balls,
  one open bin per color and the robots (robot.xml attached twice, prefixes "expert/" and
  "learner/") are added by sortenv.mujoco.world from the TaskConfig.
  Units: metres, kilograms, seconds.  The table top is at z = 0.30.
-->
<mujoco model="ballsort_scene">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" cone="elliptic" impratio="20">
    <!-- resting balls sleep: their contacts cost nothing until something wakes them -->
    <flag sleep="enable"/>
  </option>
  <size memory="8M"/>
  <statistic center="0 0 0.3" extent="1.6"/>

  <!-- fast by default under software OpenGL (benchmarks/render_speed.py): no shadow map, no multisampling, no
       floor reflection; sortenv.mujoco.scene.PRETTY (or any SceneConfig) turns them back on -->
  <visual>
    <headlight diffuse="0.45 0.45 0.45" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global offwidth="640" offheight="480" azimuth="120" elevation="-35"/>
    <quality shadowsize="2048" offsamples="0"/>
  </visual>

  <default>
    <default class="world">
      <geom contype="1" conaffinity="0" friction="0.8 0.01 0.001"/>
      <default class="rolling">
        <!-- rolling resistance (condim 6) where balls roll: the floor and the table top -->
        <geom condim="6" friction="0.8 0.01 0.003"/>
      </default>
      <default class="world_visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
    </default>
  </default>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.75 0.85 0.95" rgb2="0.3 0.4 0.5" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.7 0.7 0.68" rgb2="0.6 0.6 0.58" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0"/>
    <material name="table" rgba="0.62 0.45 0.28 1"/>
    <material name="table_leg" rgba="0.35 0.25 0.15 1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <geom name="floor" class="rolling" type="plane" size="3 3 0.05" material="floor"/>
    <!-- a low fence around the room keeps batted balls on the floor -->
    <geom name="fence_n" class="world" type="box" size="2.8 0.02 0.06" pos="0 2.8 0.06" rgba="0.5 0.5 0.55 1"/>
    <geom name="fence_s" class="world" type="box" size="2.8 0.02 0.06" pos="0 -2.8 0.06" rgba="0.5 0.5 0.55 1"/>
    <geom name="fence_e" class="world" type="box" size="0.02 2.8 0.06" pos="2.8 0 0.06" rgba="0.5 0.5 0.55 1"/>
    <geom name="fence_w" class="world" type="box" size="0.02 2.8 0.06" pos="-2.8 0 0.06" rgba="0.5 0.5 0.55 1"/>
    <camera name="overhead" pos="0 0 3.2" xyaxes="1 0 0 0 1 0" fovy="55"/>
    <!-- the whole room from above one corner: both robots, the table and every bin -->
    <camera name="overview" pos="2.2 -2.2 2.6" mode="targetbody" target="table" fovy="50"/>
    <camera name="perspective" pos="1.45 -1.45 1.45" xyaxes="0.707 0.707 0 -0.43 0.43 0.79" fovy="55"/>
    <body name="table" pos="0 0 0">
      <geom name="table_top" class="rolling" type="box" size="0.18 0.25 0.015" pos="0 0 0.285" material="table"/>
      <geom name="table_leg_1" class="world_visual" type="box" size="0.015 0.015 0.135" pos="0.15 0.22 0.135" material="table_leg"/>
      <geom name="table_leg_2" class="world_visual" type="box" size="0.015 0.015 0.135" pos="-0.15 0.22 0.135" material="table_leg"/>
      <geom name="table_leg_3" class="world_visual" type="box" size="0.015 0.015 0.135" pos="0.15 -0.22 0.135" material="table_leg"/>
      <geom name="table_leg_4" class="world_visual" type="box" size="0.015 0.015 0.135" pos="-0.15 -0.22 0.135" material="table_leg"/>
    </body>
  </worldbody>
</mujoco>
