<!--
  Clearpath Husky A200-class skid-steer base, written for coopmanip from primitives.
  Figures (../../../../shared/SPECS.md, from the Clearpath Husky datasheet):
    overall about 0.99 x 0.67 x 0.39 m; 50 kg; four 0.33 m diameter wheels (r = 0.165 m);
    wheelbase about 0.51 m; track about 0.55 m; max speed 1.0 m/s; payload 75 kg (approx.).
  Drive: four wheels on real floor contacts, each with a velocity actuator (the two wheels on a
  side get the same command: skid-steer). It cannot move sideways.
  Mass split: chassis 40 kg + four 2.5 kg wheels = 50 kg.
-->
<mujoco model="husky">
  <default>
    <default class="husky">
      <geom contype="1" conaffinity="1" group="2"/>
      <default class="husky_wheel">
        <joint type="hinge" axis="0 1 0" damping="0.5" armature="0.05" actuatorfrcrange="-60 60"/>
        <geom type="cylinder" size="0.165 0.05" zaxis="0 1 0" friction="0.9 0.01 0.001"
              condim="3" rgba="0.1 0.1 0.1 1" mass="2.5"/>
      </default>
      <default class="husky_visual">
        <geom contype="0" conaffinity="0" group="1" mass="0"/>
      </default>
    </default>
  </default>
  <worldbody>
    <!-- body origin at axle height (0.165 m above the floor at rest) -->
    <body name="base" childclass="husky">
      <freejoint name="root"/>
      <geom name="chassis" type="box" size="0.42 0.22 0.09" pos="0 0 0.07" mass="40"
            rgba="0.95 0.75 0.05 1"/>
      <geom name="deck" class="husky_visual" type="box" size="0.3 0.2 0.012" pos="0 0 0.172"
            rgba="0.15 0.15 0.15 1"/>
      <geom name="bumper_front" class="husky_visual" type="box" size="0.035 0.3 0.03"
            pos="0.46 0 0.03" rgba="0.1 0.1 0.1 1"/>
      <geom name="bumper_rear" class="husky_visual" type="box" size="0.035 0.3 0.03"
            pos="-0.46 0 0.03" rgba="0.1 0.1 0.1 1"/>
      <geom name="top_rail_l" class="husky_visual" type="capsule" size="0.012"
            fromto="-0.3 0.2 0.2 0.3 0.2 0.2" rgba="0.2 0.2 0.2 1"/>
      <geom name="top_rail_r" class="husky_visual" type="capsule" size="0.012"
            fromto="-0.3 -0.2 0.2 0.3 -0.2 0.2" rgba="0.2 0.2 0.2 1"/>
      <site name="arm_mount" pos="0.15 0 0.184"/>
      <site name="marker" pos="-0.2 0 0.2" size="0.015" rgba="0.9 0.9 0.9 1"/>
      <body name="front_left_wheel_link" pos="0.256 0.2854 0">
        <joint name="front_left_wheel" class="husky_wheel"/>
        <geom name="front_left_wheel" class="husky_wheel"/>
      </body>
      <body name="front_right_wheel_link" pos="0.256 -0.2854 0">
        <joint name="front_right_wheel" class="husky_wheel"/>
        <geom name="front_right_wheel" class="husky_wheel"/>
      </body>
      <body name="rear_left_wheel_link" pos="-0.256 0.2854 0">
        <joint name="rear_left_wheel" class="husky_wheel"/>
        <geom name="rear_left_wheel" class="husky_wheel"/>
      </body>
      <body name="rear_right_wheel_link" pos="-0.256 -0.2854 0">
        <joint name="rear_right_wheel" class="husky_wheel"/>
        <geom name="rear_right_wheel" class="husky_wheel"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- wheel speed servos [rad/s]: 1.0 m/s / 0.165 m = 6.06 rad/s -->
    <velocity name="front_left_wheel" joint="front_left_wheel" kv="150" ctrlrange="-6.1 6.1"
              forcerange="-60 60"/>
    <velocity name="front_right_wheel" joint="front_right_wheel" kv="150" ctrlrange="-6.1 6.1"
              forcerange="-60 60"/>
    <velocity name="rear_left_wheel" joint="rear_left_wheel" kv="150" ctrlrange="-6.1 6.1"
              forcerange="-60 60"/>
    <velocity name="rear_right_wheel" joint="rear_right_wheel" kv="150" ctrlrange="-6.1 6.1"
              forcerange="-60 60"/>
  </actuator>
</mujoco>
