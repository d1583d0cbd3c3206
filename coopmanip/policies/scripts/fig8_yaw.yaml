name: fig8_yaw
description: >
  Figure 8 of the paper: in the bimanual mode (group 4) the held bar yaws 26 degrees left,
  52 degrees right and back to the start; each EE should stay on the circle whose diameter is
  the initial EE distance. The paper's simulated team (Husky + Kinova Gen3, Dingo-O + ViperX
  300 s), bases standing still, ground-truth localisation. The first 3 s let the grasps settle
  after reset; the checks start after them.
  Replayed with the contact grasp (--grasp contact), the bar may slide at most 5 mm and turn
  at most 2 degrees in the fingers during the yaw.
scene: paper-sim
localisation: ground-truth
seed: 0
initial_mode: 4 bimanual r1+r2
steps:
  - {duration: 3.0, label: settle}
  - {duration: 3.0, mode: 4 bimanual r1+r2, axes: {yaw: 0.5}, label: yaw left}
  - {duration: 6.0, axes: {yaw: -0.5}, label: yaw right}
  - {duration: 3.0, axes: {yaw: 0.5}, label: yaw back}
  - {duration: 1.0, label: hold at the start}
checks:
  - where: {groups: [4], from: 3.0}
    max: {ee_tracking_rms_mm: 3, ee_tracking_max_mm: 8, internal_force_max_N: 20}
  - where: {labels: [yaw left, yaw right, yaw back]}
    max: {circle_error_max_mm: 3}
  - where: all
    max: {drops: 0, falls: 0, slips: 0}
  - where: {labels: [yaw left, yaw right, yaw back], grasp: [contact]}
    max: {in_hand_shift_max_mm: 5, in_hand_turn_max_deg: 2}
plot: circle
