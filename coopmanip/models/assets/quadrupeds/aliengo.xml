<!--
  Aliengo-class quadruped (stand-in for the Unitree Aliengo), written by us from primitives.

  Sources of the figures (see /work/shared/SPECS.md):
  - Trunk collision box 0.647 x 0.150 x 0.112 m; hip joints at (+-0.2407, +-0.051) m; thigh joint
    lateral offset 0.0868 m (the hip rotor sits 0.083 m out); thigh 0.25 m; calf 0.25 m; foot
    sphere radius 0.0265 m: Unitree Aliengo public robot description (aliengo_description).
  - Masses: hip 1.993 kg, thigh 0.639 kg, calf 0.207 kg, foot 0.06 kg (public description). The
    description's 11.041 kg trunk makes the robot 22.6 kg, above the published 21-22 kg whole-robot
    mass, so we use 10.3 kg for the trunk: total 21.9 kg.
  - Trunk inertia diag(0.0509, 0.640, 0.657) kg m^2 (public description, SPECS.md). Leg link
    inertias: our estimates for rods/cylinders of the link sizes and masses above.
  - Joint ranges: hip abduction +-70 deg; thigh -120..240 deg; calf -159..-37 deg. Torque limits
    35.28 / 35.28 / 44.4 N m (hip / thigh / calf); 20 / 20 / 15.89 rad/s (Unitree Aliengo).
  - Armature 0.015 kg m^2: reflected rotor inertia of the geared joint motors (our estimate).
  - Foot friction 0.8; the scene sets an elliptic cone with high impratio.

  Naming contract (coopmanip.models.robots): root body `trunk` with free joint `root`; legs FR, FL,
  RR, RL; joints <leg>_hip (abduction, about x), <leg>_thigh (about y), <leg>_calf (about y);
  foot sphere geoms <leg>_foot; torque motors named like their joints; site `arm_mount` on top of
  the trunk (x forward, z up); site `imu` at the trunk centre with gyro, velocimeter and
  accelerometer; a foot contact sensor per foot (`<leg>_touch` on the hidden site
  `<leg>_foot_touch`: the normal force on the foot, as the robot's foot force sensors read it).
  The accelerometer also makes mj_step compute cfrc_int (mj_rnePostConstraint),
  which the legged controller reads as the arm's wrench on the trunk.

  Collisions: robot geoms have conaffinity 0, so they touch the floor and the world's other
  objects but not each other (no self-collision between legs; none between two robots either).
-->
<mujoco model="aliengo">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="aliengo">
      <joint damping="0.08" armature="0.015" actuatorfrcrange="-35.28 35.28"/>
      <motor ctrlrange="-35.28 35.28"/>
      <geom contype="1" conaffinity="0" condim="1" friction="0.6" rgba="0.25 0.25 0.28 1"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-1.2217 1.2217"/>
      </default>
      <default class="hip">
        <joint axis="0 1 0" range="-2.0944 4.1888"/>
      </default>
      <default class="knee">
        <joint axis="0 1 0" range="-2.7751 -0.6458" actuatorfrcrange="-44.4 44.4"/>
        <motor ctrlrange="-44.4 44.4"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.0265" condim="3" priority="1" friction="0.8 0.02 0.01"
              rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" childclass="aliengo">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="10.3" diaginertia="0.0509 0.640 0.657"/>
      <geom name="trunk" type="box" size="0.3235 0.075 0.056" rgba="0.75 0.75 0.78 1"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <site name="arm_mount" pos="0 0 0.056" size="0.01"/>

      <body name="FR_hip" pos="0.2407 -0.051 0">
        <inertial pos="-0.0220 -0.0045 0" mass="1.993" diaginertia="0.0029 0.0056 0.0031"/>
        <joint name="FR_hip" class="abduction"/>
        <geom type="cylinder" size="0.046 0.025" pos="0 -0.083 0" zaxis="0 1 0"/>
        <body name="FR_thigh" pos="0 -0.0868 0">
          <inertial pos="-0.0033 0.0180 -0.0400" mass="0.639"
                    diaginertia="0.0047 0.0046 0.0006"/>
          <joint name="FR_thigh" class="hip"/>
          <geom type="capsule" size="0.022" fromto="0 0 0 0 0 -0.25"/>
          <body name="FR_calf" pos="0 0 -0.25">
            <inertial pos="0.0040 0 -0.1650" mass="0.267" diaginertia="0.00210 0.00212 0.00005"/>
            <joint name="FR_calf" class="knee"/>
            <geom type="capsule" size="0.014" fromto="0 0 0 0 0 -0.22"/>
            <geom name="FR_foot" class="foot" pos="0 0 -0.25"/>
            <site name="FR_foot_touch" pos="0 0 -0.25" size="0.0325" group="4" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>

      <body name="FL_hip" pos="0.2407 0.051 0">
        <inertial pos="-0.0220 0.0045 0" mass="1.993" diaginertia="0.0029 0.0056 0.0031"/>
        <joint name="FL_hip" class="abduction"/>
        <geom type="cylinder" size="0.046 0.025" pos="0 0.083 0" zaxis="0 1 0"/>
        <body name="FL_thigh" pos="0 0.0868 0">
          <inertial pos="-0.0033 -0.0180 -0.0400" mass="0.639"
                    diaginertia="0.0047 0.0046 0.0006"/>
          <joint name="FL_thigh" class="hip"/>
          <geom type="capsule" size="0.022" fromto="0 0 0 0 0 -0.25"/>
          <body name="FL_calf" pos="0 0 -0.25">
            <inertial pos="0.0040 0 -0.1650" mass="0.267" diaginertia="0.00210 0.00212 0.00005"/>
            <joint name="FL_calf" class="knee"/>
            <geom type="capsule" size="0.014" fromto="0 0 0 0 0 -0.22"/>
            <geom name="FL_foot" class="foot" pos="0 0 -0.25"/>
            <site name="FL_foot_touch" pos="0 0 -0.25" size="0.0325" group="4" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.2407 -0.051 0">
        <inertial pos="0.0220 -0.0045 0" mass="1.993" diaginertia="0.0029 0.0056 0.0031"/>
        <joint name="RR_hip" class="abduction"/>
        <geom type="cylinder" size="0.046 0.025" pos="0 -0.083 0" zaxis="0 1 0"/>
        <body name="RR_thigh" pos="0 -0.0868 0">
          <inertial pos="-0.0033 0.0180 -0.0400" mass="0.639"
                    diaginertia="0.0047 0.0046 0.0006"/>
          <joint name="RR_thigh" class="hip"/>
          <geom type="capsule" size="0.022" fromto="0 0 0 0 0 -0.25"/>
          <body name="RR_calf" pos="0 0 -0.25">
            <inertial pos="0.0040 0 -0.1650" mass="0.267" diaginertia="0.00210 0.00212 0.00005"/>
            <joint name="RR_calf" class="knee"/>
            <geom type="capsule" size="0.014" fromto="0 0 0 0 0 -0.22"/>
            <geom name="RR_foot" class="foot" pos="0 0 -0.25"/>
            <site name="RR_foot_touch" pos="0 0 -0.25" size="0.0325" group="4" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.2407 0.051 0">
        <inertial pos="0.0220 0.0045 0" mass="1.993" diaginertia="0.0029 0.0056 0.0031"/>
        <joint name="RL_hip" class="abduction"/>
        <geom type="cylinder" size="0.046 0.025" pos="0 0.083 0" zaxis="0 1 0"/>
        <body name="RL_thigh" pos="0 0.0868 0">
          <inertial pos="-0.0033 -0.0180 -0.0400" mass="0.639"
                    diaginertia="0.0047 0.0046 0.0006"/>
          <joint name="RL_thigh" class="hip"/>
          <geom type="capsule" size="0.022" fromto="0 0 0 0 0 -0.25"/>
          <body name="RL_calf" pos="0 0 -0.25">
            <inertial pos="0.0040 0 -0.1650" mass="0.267" diaginertia="0.00210 0.00212 0.00005"/>
            <joint name="RL_calf" class="knee"/>
            <geom type="capsule" size="0.014" fromto="0 0 0 0 0 -0.22"/>
            <geom name="RL_foot" class="foot" pos="0 0 -0.25"/>
            <site name="RL_foot_touch" pos="0 0 -0.25" size="0.0325" group="4" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="FR_hip" joint="FR_hip" class="aliengo"/>
    <motor name="FR_thigh" joint="FR_thigh" class="aliengo"/>
    <motor name="FR_calf" joint="FR_calf" class="knee"/>
    <motor name="FL_hip" joint="FL_hip" class="aliengo"/>
    <motor name="FL_thigh" joint="FL_thigh" class="aliengo"/>
    <motor name="FL_calf" joint="FL_calf" class="knee"/>
    <motor name="RR_hip" joint="RR_hip" class="aliengo"/>
    <motor name="RR_thigh" joint="RR_thigh" class="aliengo"/>
    <motor name="RR_calf" joint="RR_calf" class="knee"/>
    <motor name="RL_hip" joint="RL_hip" class="aliengo"/>
    <motor name="RL_thigh" joint="RL_thigh" class="aliengo"/>
    <motor name="RL_calf" joint="RL_calf" class="knee"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <velocimeter name="imu_vel" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
    <touch name="FR_touch" site="FR_foot_touch"/>
    <touch name="FL_touch" site="FL_foot_touch"/>
    <touch name="RR_touch" site="RR_foot_touch"/>
    <touch name="RL_touch" site="RL_foot_touch"/>
  </sensor>
</mujoco>
