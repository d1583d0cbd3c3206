<!--
  coop6: OUR STAND-IN for the paper's bespoke 6-DoF arm on the Unitree A1. The paper does not
  publish that arm, so this is a plausible light servo arm that an A1 can carry while walking,
  written by us from primitives (capsules, cylinders, boxes).

  Sources of the figures:
  - Brief (SPECS.md, "Bespoke 6-DoF arm"): about 2 kg, about 0.55 m reach, six revolute joints
    (yaw, pitch, pitch, roll, pitch, roll), servo-class torques.
  - Our design: shoulder axis 0.09 m above the mount; upper arm 0.23 m up plus 0.03 m forward;
    elbow to wrist 0.20 m (elbow to forearm roll 0.12 m, roll to wrist 0.08 m); wrist to tcp
    0.12 m. Stretched, the tcp is 0.552 m from the shoulder axis; at the zero pose it sits at
    (0.35, 0, 0.32) m from the mount.
  - Servos (ROBOTIS e-manual, 12 V): waist, shoulder, elbow XM540-W270 (0.165 kg, 10.6 N m
    stall: we allow 6 / 10 / 8 N m, the shoulder and elbow a little under stall to leave a
    continuous margin); forearm roll and wrist angle XM430-W350 (0.082 kg, 4.1 N m: we allow
    3 N m); wrist rotate and gripper XL430-W250 (0.057 kg, 1.5 N m stall).
  - Masses (kg): base 0.30, shoulder 0.35, upper arm 0.40, upper forearm 0.25, lower forearm
    0.20, wrist 0.15, gripper 0.25, fingers 2 x 0.025: 1.95 kg in all (servos 0.77 kg plus
    aluminium tube, brackets and the gripper; our estimate).
  - Joint limits (our choice, inside the servos' 360 deg): waist +-172 deg, shoulder +-103 deg,
    elbow -103..97 deg, forearm roll +-180 deg, wrist angle -103..115 deg, wrist rotate
    +-180 deg.
  - Armature: our estimate of the servo rotor inertia through its gear (0.04 kg m^2 for the
    XM540s, 0.02 for the XM430s, 0.01 for the XL430); joint damping gives the position servos a
    damping ratio of about 0.5-0.7.

  Naming contract (coopmanip.models.robots): root body `base_link` (no joint); joints waist,
  shoulder, elbow, forearm_roll, wrist_angle, wrist_rotate, each with a position actuator of the
  same name; gripper slide joints left_finger / right_finger (0 = open, 80 mm gap; positive
  closes), kept equal by an equality constraint and driven through the fixed tendon `gripper` by
  ONE position actuator `gripper` (ctrl 0 open, 1 closed = 30 mm gap); site `tcp` between the
  fingertips, x approach, y finger closing direction, z up at the zero pose.

  Axes: waist about z; shoulder, elbow, wrist angle about y (positive tilts the distal links
  down/forward); forearm roll and wrist rotate about the forearm's x.

  Collisions: like the other robot parts, arm geoms have contype 1 and conaffinity 0: they touch
  the floor and the world's objects (the held bar), not each other nor other robots.
-->
<mujoco model="coop6">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="coop6">
      <joint type="hinge" axis="0 1 0"/>
      <geom type="capsule" contype="1" conaffinity="0" condim="3" density="0"
            friction="0.8 0.005 0.0001" rgba="0.72 0.74 0.76 1" group="2"/>
      <site group="4" rgba="1 0.2 0.2 1" size="0.005"/>
      <default class="coop6_servo">
        <geom type="box" rgba="0.12 0.12 0.13 1"/>
      </default>
      <default class="coop6_waist">
        <joint axis="0 0 1" range="-3.0 3.0" armature="0.04" damping="4" actuatorfrcrange="-6 6"/>
        <position kp="200" ctrlrange="-3.0 3.0" forcerange="-6 6"/>
      </default>
      <default class="coop6_shoulder">
        <joint range="-1.8 1.8" armature="0.04" damping="7" actuatorfrcrange="-10 10"/>
        <position kp="400" ctrlrange="-1.8 1.8" forcerange="-10 10"/>
      </default>
      <default class="coop6_elbow">
        <joint range="-1.8 1.7" armature="0.04" damping="4.5" actuatorfrcrange="-8 8"/>
        <position kp="300" ctrlrange="-1.8 1.7" forcerange="-8 8"/>
      </default>
      <default class="coop6_forearm_roll">
        <joint axis="1 0 0" range="-3.14159 3.14159" armature="0.02" damping="1"
               actuatorfrcrange="-3 3"/>
        <position kp="60" ctrlrange="-3.14159 3.14159" forcerange="-3 3"/>
      </default>
      <default class="coop6_wrist_angle">
        <joint range="-1.8 2.0" armature="0.02" damping="1" actuatorfrcrange="-3 3"/>
        <position kp="60" ctrlrange="-1.8 2.0" forcerange="-3 3"/>
      </default>
      <default class="coop6_wrist_rotate">
        <joint axis="1 0 0" range="-3.14159 3.14159" armature="0.01" damping="0.4"
               actuatorfrcrange="-1.5 1.5"/>
        <position kp="20" ctrlrange="-3.14159 3.14159" forcerange="-1.5 1.5"/>
      </default>
      <default class="coop6_finger">
        <!-- slide range 0..35 mm per finger: gap 80 mm open .. 10 mm at the stop -->
        <joint type="slide" range="0 0.035" armature="0.05" damping="10"
               actuatorfrcrange="-10 10"/>
        <geom type="box" size="0.03 0.005 0.01" mass="0.025" condim="4" priority="1"
              friction="1.5 0.02 0.0001" rgba="0.2 0.35 0.6 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="coop6">
      <geom name="base" type="cylinder" size="0.045 0.025" pos="0 0 0.025" mass="0.3"/>

      <body name="shoulder_link" pos="0 0 0.05">
        <joint name="waist" class="coop6_waist"/>
        <geom name="turntable" type="cylinder" size="0.04 0.008" pos="0 0 0.008" mass="0.1"/>
        <geom name="shoulder_servo" class="coop6_servo" size="0.022 0.034 0.025"
              pos="0 0 0.04" mass="0.25"/>

        <body name="upper_arm_link" pos="0 0 0.04">
          <joint name="shoulder" class="coop6_shoulder"/>
          <geom name="upper_arm" size="0.016" fromto="0 0 0.035 0.03 0 0.2" mass="0.2"/>
          <geom name="elbow_servo" class="coop6_servo" size="0.022 0.034 0.025"
                pos="0.03 0 0.23" mass="0.2"/>

          <body name="upper_forearm_link" pos="0.03 0 0.23">
            <joint name="elbow" class="coop6_elbow"/>
            <geom name="upper_forearm" size="0.015" fromto="0.03 0 0 0.1 0 0" mass="0.15"/>
            <geom name="roll_servo" class="coop6_servo" size="0.014 0.018 0.024"
                  pos="0.105 0 0" zaxis="1 0 0" mass="0.1"/>

            <body name="lower_forearm_link" pos="0.12 0 0">
              <joint name="forearm_roll" class="coop6_forearm_roll"/>
              <geom name="lower_forearm" size="0.014" fromto="0.005 0 0 0.055 0 0" mass="0.1"/>
              <geom name="wrist_servo" class="coop6_servo" size="0.017 0.024 0.014"
                    pos="0.08 0 0" mass="0.1"/>

              <body name="wrist_link" pos="0.08 0 0">
                <joint name="wrist_angle" class="coop6_wrist_angle"/>
                <geom name="wrist" size="0.014" fromto="0.02 0 0 0.03 0 0" mass="0.09"/>
                <geom name="rotate_servo" class="coop6_servo" size="0.008 0.014 0.017"
                      pos="0.032 0 0" mass="0.06"/>

                <body name="gripper_link" pos="0.04 0 0">
                  <joint name="wrist_rotate" class="coop6_wrist_rotate"/>
                  <geom name="palm" type="box" size="0.013 0.048 0.014" pos="0.022 0 0"
                        mass="0.25"/>
                  <site name="tcp" pos="0.08 0 0"/>

                  <body name="left_finger_link" pos="0.065 0.045 0">
                    <joint name="left_finger" class="coop6_finger" axis="0 -1 0"/>
                    <geom name="left_pad" class="coop6_finger"/>
                  </body>
                  <body name="right_finger_link" pos="0.065 -0.045 0">
                    <joint name="right_finger" class="coop6_finger" axis="0 1 0"/>
                    <geom name="right_pad" class="coop6_finger"/>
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
    <position name="waist" joint="waist" class="coop6_waist"/>
    <position name="shoulder" joint="shoulder" class="coop6_shoulder"/>
    <position name="elbow" joint="elbow" class="coop6_elbow"/>
    <position name="forearm_roll" joint="forearm_roll" class="coop6_forearm_roll"/>
    <position name="wrist_angle" joint="wrist_angle" class="coop6_wrist_angle"/>
    <position name="wrist_rotate" joint="wrist_rotate" class="coop6_wrist_rotate"/>
    <!-- finger stiffness 20 * 20 * 2 * kp = 1000 N/m each; force capped at 10 N per finger -->
    <position name="gripper" tendon="gripper" kp="1.25" ctrlrange="0 1" forcerange="-0.5 0.5"/>
  </actuator>
</mujoco>
