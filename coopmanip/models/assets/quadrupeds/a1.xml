<!--
  A1-class quadruped (stand-in for the Unitree A1), written by us from primitives.

  Sources of the figures (see /work/shared/SPECS.md):
  - Trunk collision box 0.267 x 0.194 x 0.114 m; hip joints at (+-0.1805, +-0.047) m from the trunk
    centre; thigh joint lateral offset 0.0838 m; thigh 0.20 m; calf 0.20 m; foot sphere radius
    0.02 m: Unitree A1 public robot description (unitree_ros a1_description, const.xacro).
  - Masses: trunk 6.0 kg (public description; another public model uses 4.71 kg); hip 0.595 kg,
    thigh 0.888 kg, calf 0.151 kg, foot 0.06 kg (public description). Total 12.78 kg, inside the
    published 12.5-13.9 kg.
  - Trunk inertia diag(0.132, 0.3475, 0.3775) kg m^2: the value a public model-based A1 controller
    uses (SPECS.md). It is larger than a uniform 6 kg box (about diag(0.025, 0.042, 0.054)); we
    keep the SPECS figure as agreed. Leg link inertias: our estimates for rods/cylinders of the
    link sizes and masses above, close to the public description.
  - Joint ranges: hip abduction +-46 deg (+-0.803 rad); thigh -60..240 deg; calf
    -154.5..-52.5 deg. Every joint 33.5 N m peak torque, 21 rad/s (Unitree A1 datasheet).
  - Armature 0.01 kg m^2: rotor inertia (about 1.2e-4 kg m^2) times the 9.1:1 gear ratio squared.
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
<mujoco model="a1">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="a1">
      <joint damping="0.05" armature="0.01" actuatorfrcrange="-33.5 33.5"/>
      <motor ctrlrange="-33.5 33.5"/>
      <geom contype="1" conaffinity="0" condim="1" friction="0.6" rgba="0.25 0.25 0.28 1"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-0.803 0.803"/>
      </default>
      <default class="hip">
        <joint axis="0 1 0" range="-1.0472 4.1888"/>
      </default>
      <default class="knee">
        <joint axis="0 1 0" range="-2.6966 -0.9163"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.02" condim="3" priority="1" friction="0.8 0.02 0.01"
              rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" childclass="a1">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="6.0" diaginertia="0.132 0.3475 0.3775"/>
      <geom name="trunk" type="box" size="0.1335 0.097 0.057" rgba="0.75 0.75 0.78 1"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <site name="arm_mount" pos="0 0 0.057" size="0.01"/>

      <body name="FR_hip" pos="0.1805 -0.047 0">
        <inertial pos="-0.0033 -0.0008 0" mass="0.595" diaginertia="0.00047 0.00081 0.00055"/>
        <joint name="FR_hip" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 -0.045 0" zaxis="0 1 0"/>
        <body name="FR_thigh" pos="0 -0.0838 0">
          <inertial pos="-0.0033 0.0220 -0.0273" mass="0.888"
                    diaginertia="0.0055 0.0052 0.0010"/>
          <joint name="FR_thigh" class="hip"/>
          <geom type="capsule" size="0.018" fromto="0 0 0 0 0 -0.2"/>
          <body name="FR_calf" pos="0 0 -0.2">
            <inertial pos="0.0047 0 -0.1335" mass="0.211" diaginertia="0.00121 0.00122 0.00003"/>
            <joint name="FR_calf" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0 0 0 0 0 -0.17"/>
            <geom name="FR_foot" class="foot" pos="0 0 -0.2"/>
            <site name="FR_foot_touch" pos="0 0 -0.2" size="0.0260" group="4" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>

      <body name="FL_hip" pos="0.1805 0.047 0">
        <inertial pos="-0.0033 0.0008 0" mass="0.595" diaginertia="0.00047 0.00081 0.00055"/>
        <joint name="FL_hip" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 0.045 0" zaxis="0 1 0"/>
        <body name="FL_thigh" pos="0 0.0838 0">
          <inertial pos="-0.0033 -0.0220 -0.0273" mass="0.888"
                    diaginertia="0.0055 0.0052 0.0010"/>
          <joint name="FL_thigh" class="hip"/>
          <geom type="capsule" size="0.018" fromto="0 0 0 0 0 -0.2"/>
          <body name="FL_calf" pos="0 0 -0.2">
            <inertial pos="0.0047 0 -0.1335" mass="0.211" diaginertia="0.00121 0.00122 0.00003"/>
            <joint name="FL_calf" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0 0 0 0 0 -0.17"/>
            <geom name="FL_foot" class="foot" pos="0 0 -0.2"/>
            <site name="FL_foot_touch" pos="0 0 -0.2" size="0.0260" group="4" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.1805 -0.047 0">
        <inertial pos="0.0033 -0.0008 0" mass="0.595" diaginertia="0.00047 0.00081 0.00055"/>
        <joint name="RR_hip" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 -0.045 0" zaxis="0 1 0"/>
        <body name="RR_thigh" pos="0 -0.0838 0">
          <inertial pos="-0.0033 0.0220 -0.0273" mass="0.888"
                    diaginertia="0.0055 0.0052 0.0010"/>
          <joint name="RR_thigh" class="hip"/>
          <geom type="capsule" size="0.018" fromto="0 0 0 0 0 -0.2"/>
          <body name="RR_calf" pos="0 0 -0.2">
            <inertial pos="0.0047 0 -0.1335" mass="0.211" diaginertia="0.00121 0.00122 0.00003"/>
            <joint name="RR_calf" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0 0 0 0 0 -0.17"/>
            <geom name="RR_foot" class="foot" pos="0 0 -0.2"/>
            <site name="RR_foot_touch" pos="0 0 -0.2" size="0.0260" group="4" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.1805 0.047 0">
        <inertial pos="0.0033 0.0008 0" mass="0.595" diaginertia="0.00047 0.00081 0.00055"/>
        <joint name="RL_hip" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 0.045 0" zaxis="0 1 0"/>
        <body name="RL_thigh" pos="0 0.0838 0">
          <inertial pos="-0.0033 -0.0220 -0.0273" mass="0.888"
                    diaginertia="0.0055 0.0052 0.0010"/>
          <joint name="RL_thigh" class="hip"/>
          <geom type="capsule" size="0.018" fromto="0 0 0 0 0 -0.2"/>
          <body name="RL_calf" pos="0 0 -0.2">
            <inertial pos="0.0047 0 -0.1335" mass="0.211" diaginertia="0.00121 0.00122 0.00003"/>
            <joint name="RL_calf" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0 0 0 0 0 -0.17"/>
            <geom name="RL_foot" class="foot" pos="0 0 -0.2"/>
            <site name="RL_foot_touch" pos="0 0 -0.2" size="0.0260" group="4" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="FR_hip" joint="FR_hip" class="a1"/>
    <motor name="FR_thigh" joint="FR_thigh" class="a1"/>
    <motor name="FR_calf" joint="FR_calf" class="a1"/>
    <motor name="FL_hip" joint="FL_hip" class="a1"/>
    <motor name="FL_thigh" joint="FL_thigh" class="a1"/>
    <motor name="FL_calf" joint="FL_calf" class="a1"/>
    <motor name="RR_hip" joint="RR_hip" class="a1"/>
    <motor name="RR_thigh" joint="RR_thigh" class="a1"/>
    <motor name="RR_calf" joint="RR_calf" class="a1"/>
    <motor name="RL_hip" joint="RL_hip" class="a1"/>
    <motor name="RL_thigh" joint="RL_thigh" class="a1"/>
    <motor name="RL_calf" joint="RL_calf" class="a1"/>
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
