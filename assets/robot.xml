<!--
  BallSort mobile manipulator: a TurtleBot-2-like round base carrying a PhantomX-Pincher-like
  4-joint arm (shoulder yaw, shoulder pitch, elbow, wrist) with a two-finger parallel gripper.

  The base is planar: slides along world x and y plus a yaw hinge (as stanford_tidybot).  Its
  three velocity actuators are driven by the env as a unicycle (differential drive: forward
  speed along the heading and a turn rate, never sideways), so it moves like the TurtleBot
  without wheel/floor contact (robust and cheap).  The arm and fingers have position actuators.

  Collision bits (contype/conaffinity), set per robot by sortenv.mujoco.world after attaching:
  1 world (floor, table, bins), 2 balls, 4 fingers, 8/16 robot links of the first/second robot.
-->
<mujoco model="ballsort_robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast"/>

  <default>
    <default class="robot">
      <joint damping="1" armature="0.01"/>
      <position kp="40" kv="4" forcerange="-20 20"/>
      <default class="visual">
        <geom type="capsule" contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom type="capsule" contype="8" conaffinity="16" group="3" rgba="0.5 0.5 0.5 0.3"/>
        <default class="finger">
          <geom type="box" contype="12" conaffinity="16" condim="4" friction="2 0.05 0.001"
                solref="0.01 1" solimp="0.95 0.99 0.001" mass="0.02"/>
        </default>
      </default>
      <default class="base_slide">
        <joint type="slide" damping="0" armature="0"/>
      </default>
      <default class="finger_joint">
        <joint type="slide" damping="2" armature="0.001" range="-0.035 0"/>
        <position kp="150" kv="3" ctrlrange="-0.035 0" forcerange="-6 6"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="base_dark" rgba="0.15 0.15 0.17 1"/>
    <material name="deck" rgba="0.55 0.45 0.35 1"/>
    <material name="arm" rgba="0.12 0.12 0.12 1"/>
    <material name="servo" rgba="0.3 0.3 0.32 1"/>
    <!-- the markers a watching camera segments (sortenv.mujoco.camera): the top deck and the hand; their colors
         are set per robot after loading (sortenv.mujoco.scene.MARKER_RGB, SceneConfig.marker_rgb) -->
    <material name="marker_base" rgba="0.2 0.35 0.86 1"/>
    <material name="marker_hand" rgba="0.82 0.2 0.63 1"/>
    <material name="finger" rgba="0.85 0.85 0.85 1"/>
  </asset>

  <worldbody>
    <body name="base" childclass="robot">
      <joint name="base_x" class="base_slide" axis="1 0 0"/>
      <joint name="base_y" class="base_slide" axis="0 1 0"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1" damping="0" armature="0"/>
      <inertial pos="0 0 0.12" mass="6.3" diaginertia="0.08 0.08 0.1"/>
      <geom name="base_visual" class="visual" type="cylinder" size="0.17 0.05" pos="0 0 0.06" material="base_dark"/>
      <geom name="deck_low" class="visual" type="cylinder" size="0.16 0.005" pos="0 0 0.16" material="deck"/>
      <geom name="deck_high" class="visual" type="cylinder" size="0.16 0.005" pos="0 0 0.29" material="marker_base"/>
      <geom name="post_1" class="visual" type="cylinder" size="0.008 0.07" pos="0.1 0.1 0.225" material="arm"/>
      <geom name="post_2" class="visual" type="cylinder" size="0.008 0.07" pos="0.1 -0.1 0.225" material="arm"/>
      <geom name="post_3" class="visual" type="cylinder" size="0.008 0.07" pos="-0.1 0.1 0.225" material="arm"/>
      <geom name="post_4" class="visual" type="cylinder" size="0.008 0.07" pos="-0.1 -0.1 0.225" material="arm"/>
      <geom name="bumper" class="visual" type="box" size="0.02 0.06 0.02" pos="0.16 0 0.04" material="servo"/>
      <!-- collision body clears balls lying on the floor (they pass under), so a driving base never crushes one -->
      <geom name="base_collision" class="collision" type="cylinder" size="0.17 0.115" pos="0 0 0.185"/>
      <camera name="ego" pos="-0.05 0 0.55" xyaxes="0 -1 0 0.6 0 0.8" fovy="70"/>
      <!-- the watching camera on a head mast: high and wide, so from any parking place it sees the table and the
           other robot (its pose is SceneConfig.head_pos / head_pitch / head_fovy) -->
      <camera name="head" pos="-0.1 0 1.0" xyaxes="0 -1 0 0.6 0 0.8" fovy="100"/>
      <!-- two more on the same mast, turned 120 degrees left and right (sortenv.mujoco.camera watches through all
           three: with the head's, their 115-degree horizontal fields cover the whole turn, so a robot behind or
           beside the watcher, or a watcher driving with its back to it, is still seen); cameras only, no physics -->
      <camera name="head_left" pos="-0.1 0 1.0" xyaxes="0.866 0.5 0 -0.3 0.5196 0.8" fovy="100"/>
      <camera name="head_right" pos="-0.1 0 1.0" xyaxes="-0.866 0.5 0 -0.3 -0.5196 0.8" fovy="100"/>
      <site name="base_site" pos="0 0 0.3" size="0.01"/>

      <body name="arm_base" pos="0.08 0 0.32">
        <joint name="shoulder_yaw" axis="0 0 1" range="-2.6 2.6"/>
        <inertial pos="0 0 0.02" mass="0.15" diaginertia="1e-4 1e-4 1e-4"/>
        <geom name="turret_visual" class="visual" type="box" size="0.025 0.02 0.025" pos="0 0 0.02" material="servo"/>
        <body name="upper_arm" pos="0 0 0.05" gravcomp="1">
          <joint name="shoulder_pitch" axis="0 1 0" range="-1.6 1.9"/>
          <inertial pos="0 0 0.12" mass="0.12" diaginertia="6e-4 6e-4 2e-5"/>
          <geom name="upper_arm_visual" class="visual" fromto="0 0 0 0 0 0.25" size="0.015" material="arm"/>
          <geom name="upper_arm_collision" class="collision" fromto="0 0 0.02 0 0 0.23" size="0.018"/>
          <body name="forearm" pos="0 0 0.25" gravcomp="1">
            <joint name="elbow" axis="0 1 0" range="-0.5 2.7"/>
            <inertial pos="0 0 0.12" mass="0.1" diaginertia="5e-4 5e-4 2e-5"/>
            <geom name="elbow_visual" class="visual" type="box" size="0.02 0.025 0.02" material="servo"/>
            <geom name="forearm_visual" class="visual" fromto="0 0 0 0 0 0.25" size="0.013" material="arm"/>
            <geom name="forearm_collision" class="collision" fromto="0 0 0.02 0 0 0.23" size="0.016"/>
            <body name="hand" pos="0 0 0.25" gravcomp="1">
              <joint name="wrist" axis="0 1 0" range="-0.8 3.0"/>
              <inertial pos="0 0 0.04" mass="0.08" diaginertia="5e-5 5e-5 3e-5"/>
              <geom name="wrist_visual" class="visual" type="box" size="0.02 0.025 0.02" material="marker_hand"/>
              <geom name="palm_visual" class="visual" type="box" size="0.018 0.055 0.01" pos="0 0 0.045" material="marker_hand"/>
              <geom name="palm_collision" class="collision" type="box" size="0.018 0.055 0.01" pos="0 0 0.045"/>
              <site name="grasp" pos="0 0 0.1" size="0.008" rgba="1 1 0 0.5" group="4"/>
              <body name="finger_left" pos="0 0.046 0.08" gravcomp="1">
                <joint name="finger_left" class="finger_joint" axis="0 1 0"/>
                <geom name="finger_left_visual" class="visual" type="box" size="0.016 0.006 0.028" pos="0 0 0.02" material="finger"/>
                <geom name="finger_left_collision" class="finger" size="0.016 0.006 0.028" pos="0 0 0.02"/>
              </body>
              <body name="finger_right" pos="0 -0.046 0.08" gravcomp="1">
                <joint name="finger_right" class="finger_joint" axis="0 -1 0"/>
                <geom name="finger_right_visual" class="visual" type="box" size="0.016 0.006 0.028" pos="0 0 0.02" material="finger"/>
                <geom name="finger_right_collision" class="finger" size="0.016 0.006 0.028" pos="0 0 0.02"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="base" body2="upper_arm"/>
  </contact>

  <actuator>
    <!-- base: world-frame velocity servos, commanded as a unicycle by the env -->
    <velocity name="base_x" joint="base_x" kv="400" ctrlrange="-0.6 0.6" forcerange="-200 200"/>
    <velocity name="base_y" joint="base_y" kv="400" ctrlrange="-0.6 0.6" forcerange="-200 200"/>
    <velocity name="base_yaw" joint="base_yaw" kv="60" ctrlrange="-2.5 2.5" forcerange="-60 60"/>
    <position name="shoulder_yaw" class="robot" joint="shoulder_yaw" ctrlrange="-2.6 2.6"/>
    <position name="shoulder_pitch" class="robot" joint="shoulder_pitch" ctrlrange="-1.6 1.9" kp="60" kv="6"/>
    <position name="elbow" class="robot" joint="elbow" ctrlrange="-0.5 2.7"/>
    <position name="wrist" class="robot" joint="wrist" ctrlrange="-0.8 3.0" kp="20" kv="1.5"/>
    <position name="finger_left" class="finger_joint" joint="finger_left"/>
    <position name="finger_right" class="finger_joint" joint="finger_right"/>
  </actuator>

  <sensor>
    <jointpos name="shoulder_yaw_pos" joint="shoulder_yaw"/>
    <framepos name="grasp_pos" objtype="site" objname="grasp"/>
  </sensor>

  <keyframe>
    <!-- arm retracted (carrying pose), gripper open -->
    <key name="home" qpos="0 0 0  0 -0.283 2.135 1.29  0 0"
         ctrl="0 0 0  0 -0.283 2.135 1.29  0 0"/>
  </keyframe>
</mujoco>
