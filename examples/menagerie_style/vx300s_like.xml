<!--
  A ViperX 300 s-like arm written in MuJoCo Menagerie's conventions (trossen_vx300s/vx300s.xml),
  from primitives instead of meshes, for the bring-your-own-robot example.

  Menagerie's names, as a user's copy of its file has them: root body `base_link` (no joint);
  links shoulder_link, upper_arm_link, upper_forearm_link, lower_forearm_link, wrist_link,
  gripper_link, left_finger_link, right_finger_link; joints waist, shoulder, elbow, forearm_roll,
  wrist_angle, wrist_rotate, each with a position actuator of its name; slide joints
  left_finger (0.021 to 0.057 m) and right_finger (-0.057 to -0.021 m) held mirror images of
  each other by a joint equality; ONE position actuator `gripper` on left_finger with control
  range 0.021 to 0.057 m, where 0.021 closes the fingers (CustomRobot.gripper_closed = 'low');
  the site `pinch` between the fingertips (x approach, y closing, z up); a keyframe `home`.

  Figures: the link frames are Menagerie's (base 0.079 + 0.04805 m up to the shoulder; upper
  arm 0.3 m up and 0.05955 m forward; 0.2 + 0.1 m to the wrist; 0.069744 m to the gripper
  link; pinch 0.1 m beyond it); link masses are Menagerie's (3.65 kg without the fingers).
  The joint limits are Menagerie's. The gains are ours: Menagerie's kp (25 to 106) follow
  its real servos' position loop, stiffer here (kp 200 to 1000, as our vx300s part) so that the
  arm holds a shared bar on a walking base; forces within its servos' stall torques.
-->
<mujoco model="vx300s_like">
  <compiler angle="radian" autolimits="true"/>

  <option cone="elliptic" impratio="10"/>

  <default>
    <default class="vx300s">
      <joint axis="0 1 0"/>
      <!-- group 0: the primitives are the visuals too (no meshes) -->
      <geom type="capsule" rgba="0.12 0.12 0.13 1"/>
      <position forcerange="-10 10"/>
      <default class="waist">
        <joint axis="0 0 1" range="-3.14158 3.14158" damping="12" armature="0.05"/>
        <position ctrlrange="-3.14158 3.14158" kp="600"/>
      </default>
      <default class="shoulder">
        <joint range="-1.85005 1.25664" damping="20" armature="0.1"/>
        <position ctrlrange="-1.85005 1.25664" kp="1000" forcerange="-20 20"/>
      </default>
      <default class="elbow">
        <joint range="-1.76278 1.6057" damping="14" armature="0.1"/>
        <position ctrlrange="-1.76278 1.6057" kp="800" forcerange="-20 20"/>
      </default>
      <default class="forearm_roll">
        <joint axis="1 0 0" range="-3.14158 3.14158" damping="3" armature="0.05"/>
        <position ctrlrange="-3.14158 3.14158" kp="200"/>
      </default>
      <default class="wrist_angle">
        <joint range="-1.8675 2.23402" damping="3" armature="0.05"/>
        <position ctrlrange="-1.8675 2.23402" kp="200"/>
      </default>
      <default class="wrist_rotate">
        <joint axis="1 0 0" range="-3.14158 3.14158" damping="1.2" armature="0.03"/>
        <position ctrlrange="-3.14158 3.14158" kp="60" forcerange="-4.1 4.1"/>
      </default>
      <default class="finger">
        <joint type="slide" armature="0.1" damping="10"/>
        <position ctrlrange="0.021 0.057" kp="300" forcerange="-20 20"/>
        <default class="left_finger">
          <joint range="0.021 0.057"/>
        </default>
        <default class="right_finger">
          <joint range="-0.057 -0.021"/>
        </default>
      </default>
      <default class="finger_collision">
        <geom type="box" condim="4" friction="1 0.005 0.0001" rgba="0.2 0.2 0.2 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="vx300s">
      <geom type="cylinder" size="0.055 0.0395" pos="0 0 0.0395" mass="0.969"/>
      <body name="shoulder_link" pos="0 0 0.079">
        <joint name="waist" class="waist"/>
        <geom type="cylinder" size="0.045 0.03" pos="0 0 0.02" mass="0.799"/>
        <body name="upper_arm_link" pos="0 0 0.04805">
          <joint name="shoulder" class="shoulder"/>
          <geom size="0.024" fromto="0 0 0.04 0 0 0.27" mass="0.6"/>
          <geom size="0.024" fromto="0 0 0.27 0.05955 0 0.3" mass="0.193"/>
          <body name="upper_forearm_link" pos="0.05955 0 0.3">
            <joint name="elbow" class="elbow"/>
            <geom size="0.025" fromto="0.04 0 0 0.2 0 0" mass="0.322"/>
            <body name="lower_forearm_link" pos="0.2 0 0">
              <joint name="forearm_roll" class="forearm_roll"/>
              <geom size="0.022" fromto="0.005 0 0 0.075 0 0" mass="0.415"/>
              <body name="wrist_link" pos="0.1 0 0">
                <joint name="wrist_angle" class="wrist_angle"/>
                <geom size="0.02" fromto="0.025 0 0 0.05 0 0" mass="0.115"/>
                <body name="gripper_link" pos="0.069744 0 0">
                  <joint name="wrist_rotate" class="wrist_rotate"/>
                  <geom type="box" size="0.02 0.045 0.016" pos="0.025 0 0" mass="0.252"/>
                  <site name="pinch" pos="0.1 0 0" size="0.005" rgba="0.6 0.3 0.3 1" group="5"/>
                  <body name="left_finger_link" pos="0.0687 0 0">
                    <joint name="left_finger" class="left_finger"/>
                    <geom name="left_finger_pad" class="finger_collision" size="0.025 0.004 0.012"
                          pos="0.035 -0.0085 0" mass="0.035"/>
                  </body>
                  <body name="right_finger_link" pos="0.0687 0 0">
                    <joint name="right_finger" class="right_finger"/>
                    <geom name="right_finger_pad" class="finger_collision" size="0.025 0.004 0.012"
                          pos="0.035 0.0085 0" mass="0.035"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <joint joint1="left_finger" joint2="right_finger" polycoef="0 -1 0 0 0"/>
  </equality>

  <actuator>
    <position class="waist" name="waist" joint="waist"/>
    <position class="shoulder" name="shoulder" joint="shoulder"/>
    <position class="elbow" name="elbow" joint="elbow"/>
    <position class="forearm_roll" name="forearm_roll" joint="forearm_roll"/>
    <position class="wrist_angle" name="wrist_angle" joint="wrist_angle"/>
    <position class="wrist_rotate" name="wrist_rotate" joint="wrist_rotate"/>
    <position class="finger" name="gripper" joint="left_finger"/>
  </actuator>

  <contact>
    <exclude body1="base_link" body2="shoulder_link"/>
  </contact>

  <keyframe>
    <key name="home" qpos="0 -0.18 0.64 0 -0.46 0 0.057 -0.057"/>
  </keyframe>
</mujoco>
