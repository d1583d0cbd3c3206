<!--
  ViperX 300 s-class 6-DoF arm with a parallel-jaw gripper (stand-in for the Trossen ViperX
  300 s), written by us from primitives (capsules, cylinders, boxes).

  Sources of the figures (see /work/shared/SPECS.md):
  - Geometry at the zero pose ("upright L": upper arm up, forearm forward): shoulder axis
    0.127 m above the mount; upper arm 0.300 m up plus 0.0596 m forward; elbow to wrist
    0.300 m; wrist to EE point (our `tcp`) 0.177 m; so the tcp sits at (0.5366, 0, 0.4271) m
    from the mount with every joint at 0 (SPECS.md, Trossen ViperX 300 s). How those totals
    split between link frames (base 0.079 + shoulder 0.04805 m up; elbow to forearm roll 0.2 m,
    roll to wrist 0.1 m; wrist to gripper link 0.069744 m) follows the public Interbotix
    vx300s description.
  - Reach 750 mm (datasheet); the chain above gives 0.783 m from the shoulder axis, stretched.
  - Joint limits (deg): waist +-180; shoulder +-101; elbow -101..92; forearm roll +-180;
    wrist angle -107..130; wrist rotate +-180 (SPECS.md).
  - Link masses (kg): base 0.969, shoulder 0.799, upper arm 0.793, upper forearm 0.322,
    lower forearm 0.415, wrist 0.115, gripper 0.252 (SPECS.md; 3.665 kg in all, inside the
    published 3.6-3.7 kg); plus two 0.03 kg fingers (our estimate for the finger plates).
    Inertias follow from the primitives carrying those masses.
  - Torque limits: the arm's Dynamixel servos at their 12 V stall torque (ROBOTIS e-manual):
    waist, forearm roll and wrist angle one XM540-W270 (10 N m), shoulder and elbow two each
    (20 N m), wrist rotate one XM430-W350 (4.1 N m), gripper one XM430-W350 (we cap the finger
    force at 20 N).
  - Armature: our estimate of the servo rotor inertia reflected through its 272.5:1 gear
    (about 0.05 kg m^2 per XM540, doubled for the paired joints); joint damping gives the
    position servos a damping ratio of about 0.5-0.7.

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
<mujoco model="vx300s">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="vx300s">
      <joint type="hinge" axis="0 1 0"/>
      <geom type="capsule" contype="1" conaffinity="0" condim="3" density="0"
            friction="0.8 0.005 0.0001" rgba="0.1 0.1 0.1 1" group="2"/>
      <site group="4" rgba="1 0.2 0.2 1" size="0.005"/>
      <default class="vx300s_trim">
        <geom contype="0" conaffinity="0" mass="0" rgba="0.3 0.3 0.32 1"/>
      </default>
      <default class="vx300s_waist">
        <joint axis="0 0 1" range="-3.14159 3.14159" armature="0.05" damping="12"
               actuatorfrcrange="-10 10"/>
        <position kp="600" ctrlrange="-3.14159 3.14159" forcerange="-10 10"/>
      </default>
      <default class="vx300s_shoulder">
        <joint range="-1.76278 1.76278" armature="0.1" damping="20" actuatorfrcrange="-20 20"/>
        <position kp="1000" ctrlrange="-1.76278 1.76278" forcerange="-20 20"/>
      </default>
      <default class="vx300s_elbow">
        <joint range="-1.76278 1.60570" armature="0.1" damping="14" actuatorfrcrange="-20 20"/>
        <position kp="800" ctrlrange="-1.76278 1.60570" forcerange="-20 20"/>
      </default>
      <default class="vx300s_forearm_roll">
        <joint axis="1 0 0" range="-3.14159 3.14159" armature="0.05" damping="3"
               actuatorfrcrange="-10 10"/>
        <position kp="200" ctrlrange="-3.14159 3.14159" forcerange="-10 10"/>
      </default>
      <default class="vx300s_wrist_angle">
        <joint range="-1.86750 2.26893" armature="0.05" damping="3" actuatorfrcrange="-10 10"/>
        <position kp="200" ctrlrange="-1.86750 2.26893" forcerange="-10 10"/>
      </default>
      <default class="vx300s_wrist_rotate">
        <joint axis="1 0 0" range="-3.14159 3.14159" armature="0.03" damping="1.2"
               actuatorfrcrange="-4.1 4.1"/>
        <position kp="60" ctrlrange="-3.14159 3.14159" forcerange="-4.1 4.1"/>
      </default>
      <default class="vx300s_finger">
        <!-- slide range 0..35 mm per finger: gap 80 mm open .. 10 mm at the stop -->
        <joint type="slide" range="0 0.035" armature="0.1" damping="20"
               actuatorfrcrange="-20 20"/>
        <geom type="box" size="0.035 0.005 0.012" mass="0.03" condim="4" priority="1"
              friction="1.5 0.02 0.0001" rgba="0.18 0.18 0.18 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="vx300s">
      <geom name="base" type="cylinder" size="0.055 0.0395" pos="0 0 0.0395" mass="0.969"/>
      <geom name="base_plate" class="vx300s_trim" type="box" size="0.07 0.07 0.004"
            pos="0 0 0.004"/>

      <body name="shoulder_link" pos="0 0 0.079">
        <joint name="waist" class="vx300s_waist"/>
        <geom name="turntable" type="cylinder" size="0.05 0.01" pos="0 0 0.01" mass="0.2"/>
        <!-- the two shoulder servos either side of the shoulder axis -->
        <geom name="shoulder_servos" type="cylinder" size="0.032 0.055" pos="0 0 0.04805"
              zaxis="0 1 0" mass="0.599"/>

        <body name="upper_arm_link" pos="0 0 0.04805">
          <joint name="shoulder" class="vx300s_shoulder"/>
          <geom name="upper_arm" size="0.024" fromto="0 0 0.045 0 0 0.27" mass="0.55"/>
          <geom name="upper_arm_bend" size="0.024" fromto="0 0 0.27 0.05955 0 0.3"
                mass="0.093"/>
          <!-- the two elbow servos sit on the upper arm, on the elbow axis -->
          <geom name="elbow_servos" type="cylinder" size="0.03 0.045" pos="0.05955 0 0.3"
                zaxis="0 1 0" mass="0.15"/>
          <geom name="upper_arm_stripe" class="vx300s_trim" size="0.0245"
                fromto="0 0 0.14 0 0 0.16"/>

          <body name="upper_forearm_link" pos="0.05955 0 0.3">
            <joint name="elbow" class="vx300s_elbow"/>
            <geom name="upper_forearm" size="0.025" fromto="0.045 0 0 0.2 0 0" mass="0.322"/>

            <body name="lower_forearm_link" pos="0.2 0 0">
              <joint name="forearm_roll" class="vx300s_forearm_roll"/>
              <geom name="lower_forearm" size="0.022" fromto="0.005 0 0 0.07 0 0" mass="0.2"/>
              <!-- the wrist-angle servo rides on the lower forearm, on the wrist axis -->
              <geom name="wrist_servo" type="cylinder" size="0.027 0.032" pos="0.1 0 0"
                    zaxis="0 1 0" mass="0.215"/>

              <body name="wrist_link" pos="0.1 0 0">
                <joint name="wrist_angle" class="vx300s_wrist_angle"/>
                <geom name="wrist" size="0.02" fromto="0.03 0 0 0.055 0 0" mass="0.115"/>

                <body name="gripper_link" pos="0.069744 0 0">
                  <joint name="wrist_rotate" class="vx300s_wrist_rotate"/>
                  <geom name="gripper_servo" type="box" size="0.012 0.022 0.018"
                        pos="0.014 0 0" mass="0.1"/>
                  <!-- the rail the two fingers slide on -->
                  <geom name="palm" type="box" size="0.015 0.052 0.016" pos="0.041 0 0"
                        mass="0.152"/>
                  <site name="tcp" pos="0.107256 0 0"/>

                  <body name="left_finger_link" pos="0.092256 0.045 0">
                    <joint name="left_finger" class="vx300s_finger" axis="0 -1 0"/>
                    <geom name="left_pad" class="vx300s_finger"/>
                  </body>
                  <body name="right_finger_link" pos="0.092256 -0.045 0">
                    <joint name="right_finger" class="vx300s_finger" axis="0 1 0"/>
                    <geom name="right_pad" class="vx300s_finger"/>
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
    <position name="waist" joint="waist" class="vx300s_waist"/>
    <position name="shoulder" joint="shoulder" class="vx300s_shoulder"/>
    <position name="elbow" joint="elbow" class="vx300s_elbow"/>
    <position name="forearm_roll" joint="forearm_roll" class="vx300s_forearm_roll"/>
    <position name="wrist_angle" joint="wrist_angle" class="vx300s_wrist_angle"/>
    <position name="wrist_rotate" joint="wrist_rotate" class="vx300s_wrist_rotate"/>
    <!-- finger stiffness 20 * 20 * 2 * kp = 2000 N/m each; force capped at 20 N per finger -->
    <position name="gripper" tendon="gripper" kp="2.5" ctrlrange="0 1" forcerange="-1 1"/>
  </actuator>
</mujoco>
