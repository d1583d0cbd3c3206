<!--
  Clearpath Dingo-O-class omnidirectional base, written for coopmanip from primitives.
  Figures (../../../../shared/SPECS.md, from the Clearpath Dingo datasheet):
    about 0.68 x 0.51 x 0.11 m; about 13-16 kg (we use 14 kg); max speed about 1.3 m/s;
    payload about 20 kg (approx.).
  MODELLED AS A PLANAR BASE: the four mecanum wheels are visual only. The chassis rides on
  planar joints x, y (slides in the world frame the robot is placed in) and yaw, each driven by
  a velocity actuator; the controller rotates the commanded body twist into that frame. This is
  the accepted model of an omnidirectional base (mecanum rollers are costly to simulate); it has
  no wheel slip and no floor contact.
-->
<mujoco model="dingo_o">
  <default>
    <default class="dingo">
      <geom contype="1" conaffinity="1" group="2"/>
      <default class="dingo_visual">
        <geom contype="0" conaffinity="0" group="1" mass="0"/>
      </default>
    </default>
  </default>
  <worldbody>
    <!-- body origin on the floor; chassis from 0.025 m to 0.135 m -->
    <body name="base" childclass="dingo">
      <joint name="x" type="slide" axis="1 0 0" damping="0" armature="0"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0" armature="0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="0" armature="0"/>
      <geom name="chassis" type="box" size="0.34 0.205 0.055" pos="0 0 0.08" mass="14"
            rgba="0.92 0.72 0.06 1"/>
      <geom name="deck" class="dingo_visual" type="box" size="0.25 0.19 0.006" pos="0 0 0.14"
            rgba="0.12 0.12 0.12 1"/>
      <geom name="wheel_fl" class="dingo_visual" type="cylinder" size="0.05 0.025"
            zaxis="0 1 0" pos="0.22 0.23 0.05" rgba="0.15 0.15 0.15 1"/>
      <geom name="wheel_fr" class="dingo_visual" type="cylinder" size="0.05 0.025"
            zaxis="0 1 0" pos="0.22 -0.23 0.05" rgba="0.15 0.15 0.15 1"/>
      <geom name="wheel_rl" class="dingo_visual" type="cylinder" size="0.05 0.025"
            zaxis="0 1 0" pos="-0.22 0.23 0.05" rgba="0.15 0.15 0.15 1"/>
      <geom name="wheel_rr" class="dingo_visual" type="cylinder" size="0.05 0.025"
            zaxis="0 1 0" pos="-0.22 -0.23 0.05" rgba="0.15 0.15 0.15 1"/>
      <site name="arm_mount" pos="0.1 0 0.146"/>
      <site name="marker" pos="-0.2 0 0.16" size="0.015" rgba="0.9 0.9 0.9 1"/>
    </body>
  </worldbody>
  <actuator>
    <!-- planar velocity servos [m/s, m/s, rad/s]; world-frame slides -->
    <!-- stiff, as a wheel-speed-controlled base is against the small forces of a held object -->
    <velocity name="x" joint="x" kv="6000" ctrlrange="-1.3 1.3" forcerange="-400 400"/>
    <velocity name="y" joint="y" kv="6000" ctrlrange="-1.3 1.3" forcerange="-400 400"/>
    <!-- yaw kv 300: at the 5 ms physics step a kv of 600 on the base's small yaw inertia rings
         (the implicit step does not damp it when the force clamps) -->
    <velocity name="yaw" joint="yaw" kv="300" ctrlrange="-2 2" forcerange="-200 200"/>
  </actuator>
</mujoco>
