name: fig15_rotated_rotations
description: >
  Figure 15 of the paper: as Figure 14 (the real team in the bimanual mode, gait standing,
  the simulated OptiTrack of cameras and markers), but the bar is first yawed and left there, so that the references that
  follow turn it from a pose that is no longer the level start: the roll, which on the level
  bar moves the EE down and along the bar (two axes), now moves it on all three, the along-bar
  part now split between x and y. The pitch turns the bar about its own diameter, through
  both grasps, and moves the EEs' positions on no axis, here as on the level bar. The bar is
  yawed back at the end. The first 3 s let the grasps settle after reset.
scene: paper-real
base_fidelity: gait
localisation: optitrack-markers
seed: 0
initial_mode: 4 bimanual r1+r2
steps:
  - {duration: 3.0, label: settle}
  - {duration: 3.0, mode: 4 bimanual r1+r2, axes: {yaw: 0.5}, label: yaw left}
  - {duration: 1.5, label: yawed}
  - {duration: 2.0, axes: {roll: -0.4}, label: roll down}
  - {duration: 1.0, label: hold}
  - {duration: 2.0, axes: {roll: 0.4}, label: roll back}
  - {duration: 1.5, label: yawed}
  - {duration: 2.0, axes: {pitch: 0.4}, label: pitch up}
  - {duration: 1.0, label: hold}
  - {duration: 2.0, axes: {pitch: -0.4}, label: pitch back}
  - {duration: 1.5, label: yawed}
  - {duration: 3.0, axes: {yaw: -0.5}, label: yaw back}
  - {duration: 1.5, label: level}
checks:
  - where: {groups: [4], from: 3.0}
    max: {ee_tracking_rms_mm: 3, ee_tracking_max_mm: 8, internal_force_max_N: 20}
  - where: all
    max: {drops: 0, falls: 0, slips: 0}
plot: ee_axes
