<!--
  Kinova Gen3 7-DoF-class arm with a Robotiq 2F-85-class parallel gripper, written by us from
  primitives (cylinders, capsules, boxes).

  Sources of the figures (see /work/shared/SPECS.md):
  - Reach 902 mm; mass about 8.2 kg; payload 4 kg mid-range continuous (Kinova Gen3 user
    guide).
  - Link offsets along the chain (Kinova's published kinematics): base to joint 2 0.2848 m
    (0.15643 + 0.12838); joint 2 to joint 4 0.4208 m (2 x 0.21038); joint 4 to joint 6
    0.3144 m (0.20843 + 0.10593); joint 6 to flange 0.1675 m (0.10593 + 0.06153), with the
    small lateral offsets (5.4 mm, 6.4 mm, 0.2 mm) and the joint frames of the public Gen3
    description (Kinova ros_kortex gen3 URDF: every joint about its frame's z, frames turned by
    +-90 deg about x), so joint angles mean what they mean on the real arm: all zeros is the
    arm straight up ("candle").
  - Joint ranges: joints 1, 3, 5, 7 are continuous (we give them +-2 pi); joint 2 +-128.9 deg,
    joint 4 +-147.8 deg, joint 6 +-120.3 deg (SPECS.md, approx.).
  - Link masses (kg), from the public description: base 1.697, shoulder 1.3773, half arm 1
    1.1636, half arm 2 1.1636, forearm 0.9302, spherical wrist 1 0.6781, spherical wrist 2
    0.6781, bracelet 0.5: 8.19 kg bare. Inertias follow from the primitives carrying them.
  - Torque limits: Gen3 actuators, large 39 N m (joints 1-4), small 9 N m (joints 5-7)
    (Kinova Gen3 user guide, peak torque).
  - Armature: our estimate of the rotor inertia through the 100:1 harmonic drive (0.1 kg m^2
    large, 0.05 small); joint damping gives the position servos a damping ratio of about 0.5.
  - Gripper: Robotiq 2F-85-class, 0.925 kg (Robotiq datasheet), 85 mm stroke (we use 80 mm
    open, 30 mm at ctrl 1); tcp 0.14 m beyond the flange (our sizing of the primitives).

  Naming contract (coopmanip.models.robots): root body `base_link` (no joint); joints joint_1 ..
  joint_7, each with a position actuator of the same name; gripper slide joints left_finger /
  right_finger (0 = open, 80 mm gap; positive closes), kept equal by an equality constraint and
  driven through the fixed tendon `gripper` by ONE position actuator `gripper` (ctrl 0 open,
  1 closed = 30 mm gap); site `tcp` between the fingertips, x approach (out of the flange),
  y finger closing direction, z up at the home pose of coopmanip.models.robots.

  Collisions: like the other robot parts, arm geoms have contype 1 and conaffinity 0: they touch
  the floor and the world's objects (the held bar), not each other nor other robots.
-->
<mujoco model="gen3">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="gen3">
      <joint type="hinge" axis="0 0 1"/>
      <geom type="cylinder" contype="1" conaffinity="0" condim="3" density="0"
            friction="0.8 0.005 0.0001" rgba="0.82 0.84 0.87 1" group="2"/>
      <site group="4" rgba="1 0.2 0.2 1" size="0.005"/>
      <default class="gen3_ring">
        <!-- actuator housings: cylinders about a joint axis, so they look the same at any angle -->
        <geom rgba="0.52 0.62 0.76 1"/>
      </default>
      <default class="gen3_large">
        <joint armature="0.1" damping="50" actuatorfrcrange="-39 39"/>
        <position kp="3000" forcerange="-39 39"/>
      </default>
      <default class="gen3_small">
        <joint armature="0.05" damping="10" actuatorfrcrange="-9 9"/>
        <position kp="800" forcerange="-9 9"/>
      </default>
      <default class="gen3_gripper">
        <geom type="box" rgba="0.15 0.15 0.16 1"/>
      </default>
      <default class="gen3_finger">
        <!-- slide range 0..35 mm per finger: gap 80 mm open .. 10 mm at the stop -->
        <joint type="slide" range="0 0.035" armature="0.1" damping="25"
               actuatorfrcrange="-50 50"/>
        <geom type="box" size="0.03 0.006 0.012" mass="0.04" condim="4" priority="1"
              friction="1.5 0.02 0.0001" rgba="0.25 0.25 0.27 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="gen3">
      <geom name="base" size="0.05 0.078" pos="0 0 0.078" mass="1.697"/>
      <geom name="base_ring" class="gen3_ring" size="0.052 0.012" pos="0 0 0.142" mass="0"
            contype="0"/>

      <!-- joint-1 frame: z points down, as in the Gen3 description -->
      <body name="shoulder_link" pos="0 0 0.15643" quat="0 1 0 0">
        <joint name="joint_1" class="gen3_large" range="-6.28319 6.28319"/>
        <geom name="shoulder" size="0.045 0.045" pos="0 0.003 -0.045" mass="1.3773"/>

        <body name="half_arm_1_link" pos="0 0.005375 -0.12838" quat="0.70710678 0.70710678 0 0">
          <joint name="joint_2" class="gen3_large" range="-2.24973 2.24973"/>
          <geom name="joint_2_housing" class="gen3_ring" size="0.046 0.048" mass="0.5"/>
          <geom name="half_arm_1" type="capsule" size="0.04"
                fromto="0 -0.05 -0.003 0 -0.18 -0.006" mass="0.6636"/>

          <body name="half_arm_2_link" pos="0 -0.21038 -0.006375"
                quat="0.70710678 -0.70710678 0 0">
            <joint name="joint_3" class="gen3_large" range="-6.28319 6.28319"/>
            <geom name="half_arm_2" type="capsule" size="0.04"
                  fromto="0 0 0 0 0.005 -0.17" mass="1.1636"/>

            <body name="forearm_link" pos="0 0.006375 -0.21038" quat="0.70710678 0.70710678 0 0">
              <joint name="joint_4" class="gen3_large" range="-2.57960 2.57960"/>
              <geom name="joint_4_housing" class="gen3_ring" size="0.042 0.045" mass="0.4"/>
              <geom name="forearm" type="capsule" size="0.035"
                    fromto="0 -0.045 -0.003 0 -0.18 -0.006" mass="0.5302"/>

              <body name="spherical_wrist_1_link" pos="0 -0.20843 -0.006375"
                    quat="0.70710678 -0.70710678 0 0">
                <joint name="joint_5" class="gen3_small" range="-6.28319 6.28319"/>
                <geom name="wrist_1" type="capsule" size="0.035" fromto="0 0 0 0 0 -0.065"
                      mass="0.6781"/>

                <body name="spherical_wrist_2_link" pos="0 0.00017505 -0.10593"
                      quat="0.70710678 0.70710678 0 0">
                  <joint name="joint_6" class="gen3_small" range="-2.09963 2.09963"/>
                  <geom name="joint_6_housing" class="gen3_ring" size="0.036 0.04" mass="0.3"/>
                  <geom name="wrist_2" type="capsule" size="0.033"
                        fromto="0 -0.04 0 0 -0.075 0" mass="0.3781"/>

                  <body name="bracelet_link" pos="0 -0.10593 -0.00017505"
                        quat="0.70710678 -0.70710678 0 0">
                    <joint name="joint_7" class="gen3_small" range="-6.28319 6.28319"/>
                    <geom name="bracelet" size="0.035 0.028" pos="0 0 -0.032" mass="0.5"/>
                    <geom name="bracelet_ring" class="gen3_ring" size="0.036 0.006"
                          pos="0 0 -0.054" mass="0" contype="0"/>

                    <!-- the gripper on the flange: its x (approach) is the flange normal -->
                    <body name="gripper_link" pos="0 0 -0.06153" quat="0.70710678 0 0.70710678 0">
                      <geom name="coupling" class="gen3_gripper" type="cylinder" size="0.038 0.025"
                            pos="0.025 0 0" zaxis="1 0 0" mass="0.5"/>
                      <geom name="palm" class="gen3_gripper" size="0.0225 0.05 0.022"
                            pos="0.0725 0 0" mass="0.345"/>
                      <site name="tcp" pos="0.14 0 0"/>

                      <body name="left_finger_link" pos="0.125 0.046 0">
                        <joint name="left_finger" class="gen3_finger" axis="0 -1 0"/>
                        <geom name="left_pad" class="gen3_finger"/>
                      </body>
                      <body name="right_finger_link" pos="0.125 -0.046 0">
                        <joint name="right_finger" class="gen3_finger" axis="0 1 0"/>
                        <geom name="right_pad" class="gen3_finger"/>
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

  <tendon>
    <!-- length = 20 (q_left + q_right): ctrl 1 puts each finger 25 mm in, a 30 mm gap -->
    <fixed name="gripper">
      <joint joint="left_finger" coef="20"/>
      <joint joint="right_finger" coef="20"/>
    </fixed>
  </tendon>

  <equality>
    <joint name="finger_coupling" joint1="right_finger" joint2="left_finger"
           polycoef="0 1 0 0 0" solref="0.005 1"/>
  </equality>

  <actuator>
    <position name="joint_1" joint="joint_1" class="gen3_large" ctrlrange="-6.28319 6.28319"/>
    <position name="joint_2" joint="joint_2" class="gen3_large" ctrlrange="-2.24973 2.24973"/>
    <position name="joint_3" joint="joint_3" class="gen3_large" ctrlrange="-6.28319 6.28319"/>
    <position name="joint_4" joint="joint_4" class="gen3_large" ctrlrange="-2.57960 2.57960"/>
    <position name="joint_5" joint="joint_5" class="gen3_small" ctrlrange="-6.28319 6.28319"/>
    <position name="joint_6" joint="joint_6" class="gen3_small" ctrlrange="-2.09963 2.09963"/>
    <position name="joint_7" joint="joint_7" class="gen3_small" ctrlrange="-6.28319 6.28319"/>
    <!-- finger stiffness 20 * 20 * 2 * kp = 3000 N/m each; force capped at 50 N per finger -->
    <position name="gripper" tendon="gripper" kp="3.75" ctrlrange="0 1" forcerange="-2.5 2.5"/>
  </actuator>
</mujoco>
