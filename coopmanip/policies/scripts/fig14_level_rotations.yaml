name: fig14_level_rotations
description: >
  Figure 14 of the paper: the real team (A1-class + coop6 arm as r1, Aliengo-class + ViperX
  300 s as r2) holds the bar in the bimanual mode (group 4) with the model-based gait standing
  and the simulated OptiTrack of cameras and markers (its EE marker plates record the EE
  paths, as the paper's did); roll, pitch and yaw references are sent one at a time while the
  arms are level, each followed by the opposite reference that brings the EEs back to where
  they started. The paper plots one EE's Cartesian position against the controller input: a
  roll or a yaw moves the EE on the sphere of the grasp, so on two axes (the roll: down and
  along the bar; the yaw: sideways and along the bar); the pitch turns the bar about its own
  diameter and leaves the EEs where they are. The first 3 s let the grasps settle after reset.
scene: paper-real
base_fidelity: gait
localisation: optitrack-markers
seed: 0
initial_mode: 4 bimanual r1+r2
steps:
  - {duration: 3.0, label: settle}
  - {duration: 2.0, mode: 4 bimanual r1+r2, axes: {roll: -0.4}, label: roll down}
  - {duration: 1.0, label: hold}
  - {duration: 2.0, axes: {roll: 0.4}, label: roll back}
  - {duration: 1.5, label: level}
  - {duration: 2.0, axes: {pitch: 0.4}, label: pitch up}
  - {duration: 1.0, label: hold}
  - {duration: 2.0, axes: {pitch: -0.4}, label: pitch back}
  - {duration: 1.5, label: level}
  - {duration: 2.0, axes: {yaw: 0.4}, label: yaw left}
  - {duration: 1.0, label: hold}
  - {duration: 2.0, axes: {yaw: -0.4}, label: yaw back}
  - {duration: 1.5, label: level}
checks:
  - where: {groups: [4], from: 3.0}
    max: {ee_tracking_rms_mm: 3, ee_tracking_max_mm: 8, internal_force_max_N: 20}
  - where: all
    max: {drops: 0, falls: 0, slips: 0}
plot: ee_axes
