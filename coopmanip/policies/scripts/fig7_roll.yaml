name: fig7_roll
description: >
  Figure 7 of the paper: in the bimanual mode (group 4) the held bar rolls up by 24 degrees and
  back; each EE should stay on the circle whose diameter is the initial EE distance. The
  paper's simulated team (Husky + Kinova Gen3, Dingo-O + ViperX 300 s), bases standing still,
  ground-truth localisation as in the paper's simulation. The first 3 s let the grasps settle
  after reset (as the arm tests' harness does); the checks start after them.
  Replayed with the contact grasp (--grasp contact), the bar may slide at most 5 mm and turn
  at most 2 degrees in the fingers during the roll.
scene: paper-sim
localisation: ground-truth
seed: 0
initial_mode: 4 bimanual r1+r2
steps:
  - {duration: 3.0, label: settle}
  - {duration: 4.0, mode: 4 bimanual r1+r2, axes: {roll: 0.35}, label: roll up}
  - {duration: 1.0, label: hold}
  - {duration: 4.0, axes: {roll: -0.35}, label: roll back}
  - {duration: 1.0, label: hold at the start}
checks:
  - where: {groups: [4], from: 3.0}
    max: {ee_tracking_rms_mm: 3, ee_tracking_max_mm: 8, internal_force_max_N: 20}
  - where: {labels: [roll up, roll back]}
    max: {circle_error_max_mm: 3}
  - where: all
    max: {drops: 0, falls: 0, slips: 0}
  - where: {labels: [roll up, hold, roll back], grasp: [contact]}
    max: {in_hand_shift_max_mm: 5, in_hand_turn_max_deg: 2}
plot: circle
