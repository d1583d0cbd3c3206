name: fig9_sequence
description: >
  Figure 9 of the paper: one run through every mode of the simulated team (Husky + Kinova Gen3
  as r1, Dingo-O + ViperX 300 s as r2), in the paper's order, with the paper's moves: base 2
  forward then a left turn, arm 1 forward, arm 2 forward and up, then the bimanual mode (a roll
  and back, a short yaw, another roll, coupled up, forward and left translations), both bases
  forward and back as a formation (group 5), then base 1 and base 2 each moving with the object
  fixed in the world (group 2). Our robots face each other across the bar (the paper's stand
  side by side) and start with open grippers beside the bar on its stand, so we add what that
  needs: base 2 turns back and returns, the arms reach down / up to the grasp and close on it,
  and the object is lifted off the stand before it rolls. The modes the paper's run skips come
  last, so that every mode is shown: base 1 alone, each base carrying the object (group 3) and
  the formation with the object fixed in the world (group 6).
scene: paper-sim
localisation: ground-truth
start: free
seed: 0
initial_mode: 1 base r2
steps:
  # individual control (group 1), grippers open, the bar on its stand
  - {time: 0.0, duration: 4.0, mode: 1 base r2, axes: {x: 0.125}, label: base 2 forward}
  - {time: 6.0, duration: 6.0, axes: {yaw: 0.5}, label: base 2 turns left}
  - {time: 12.5, duration: 6.0, axes: {yaw: -0.5}, label: base 2 turns back}
  - {time: 19.0, duration: 4.0, axes: {x: -0.125}, label: base 2 returns}
  - {time: 23.5, duration: 1.0, mode: 1 base r1, axes: {x: 0.2}, label: base 1 forward}
  - {time: 25.0, duration: 1.0, axes: {x: -0.2}, label: base 1 back}
  - {time: 26.5, duration: 1.0, mode: 1 arm r1, axes: {x: 0.5}, label: arm 1 forward}
  - {duration: 1.0, axes: {x: -0.5}, label: arm 1 back}
  - {duration: 2.0, axes: {z: -1.0}, label: arm 1 down to the grasp}
  - {time: 31.0, duration: 1.0, mode: 1 arm r2, axes: {x: 0.5}, label: arm 2 forward}
  - {duration: 1.0, axes: {x: -0.5}, label: arm 2 back}
  - {duration: 2.0, axes: {z: 1.0}, label: arm 2 up to the grasp}
  - {time: 35.5, duration: 0.5, grip: {r1: 1, r2: 1}, label: grip}
  - {duration: 3.0, label: grasp settles}
  # bimanual (group 4)
  - {time: 39.0, duration: 1.0, mode: 4 bimanual r1+r2, axes: {z: 1.0}, label: lift off the stand}
  - {time: 40.5, duration: 2.0, axes: {roll: 0.5}, label: roll}
  - {duration: 2.0, axes: {roll: -0.5}, label: roll back}
  - {time: 45.0, duration: 1.0, axes: {yaw: 0.5}, label: short yaw}
  - {time: 47.0, duration: 1.0, axes: {roll: 0.5}, label: another roll}
  - {time: 49.0, duration: 1.0, axes: {z: 0.5}, label: up}
  - {time: 51.0, duration: 1.0, axes: {x: 0.5}, label: forward}
  - {time: 52.5, duration: 1.0, axes: {y: 0.5}, label: left}
  # formation (group 5), then one base at a time with the object fixed (group 2)
  - {time: 55.0, duration: 2.0, mode: 5 bases r1+r2 with object, axes: {x: 0.25}, label: bases forward}
  - {time: 58.0, duration: 2.0, axes: {x: -0.25}, label: bases back}
  - {time: 62.0, duration: 3.0, mode: 2 base r1 about fixed object, axes: {x: 0.1}, label: "base 1 forward, object fixed"}
  - {duration: 3.0, axes: {x: -0.1}, label: "base 1 back, object fixed"}
  - {time: 69.0, duration: 3.0, mode: 2 base r2 about fixed object, axes: {x: 0.1}, label: "base 2 forward, object fixed"}
  - {duration: 3.0, axes: {x: -0.1}, label: "base 2 back, object fixed"}
  # the modes the paper's run does not show
  - {time: 76.0, duration: 3.0, mode: 3 base r1 with object, axes: {x: 0.1}, label: base 1 forward with the object}
  - {duration: 3.0, axes: {x: -0.1}, label: base 1 back with the object}
  - {time: 83.0, duration: 3.0, mode: 3 base r2 with object, axes: {x: 0.1}, label: base 2 forward with the object}
  - {duration: 3.0, axes: {x: -0.1}, label: base 2 back with the object}
  - {time: 90.0, duration: 2.0, mode: 6 bases r1+r2 about fixed object, axes: {x: -0.1}, label: "bases back, object fixed"}
  - {duration: 2.0, axes: {x: 0.1}, label: "bases forward, object fixed"}
end: 95.0
checks:
  - where: {groups: [4]}
    max: {ee_tracking_rms_mm: 3, ee_tracking_max_mm: 8, internal_force_max_N: 20}
  - where: {groups: [5]}
    max: {formation_pos_rms_cm: 3, formation_yaw_rms_deg: 2}
  - where: all
    max: {drops: 0, falls: 0, slips: 0}
plot: sequence
