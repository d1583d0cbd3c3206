<!--
  A fixed pedestal for a stationary arm, written for coopmanip: a rigid 0.5 m column on a
  base plate. It has no joints; the arm's base_link is attached at arm_mount on its top.
-->
<mujoco model="pedestal">
  <worldbody>
    <body name="pedestal">
      <geom name="plate" type="box" size="0.2 0.2 0.01" pos="0 0 0.01" rgba="0.3 0.3 0.32 1"
            group="2"/>
      <geom name="column" type="box" size="0.08 0.08 0.245" pos="0 0 0.265"
            rgba="0.45 0.45 0.48 1" group="2"/>
      <geom name="top" type="box" size="0.1 0.1 0.005" pos="0 0 0.505" rgba="0.3 0.3 0.32 1"
            group="2"/>
      <site name="arm_mount" pos="0 0 0.51"/>
    </body>
  </worldbody>
</mujoco>
