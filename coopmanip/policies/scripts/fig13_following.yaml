name: fig13_following
description: >
  Figure 13 of the paper: group 5 on the real team (A1-class + coop6 arm as r1, the leader;
  Aliengo-class + ViperX 300 s as r2, the follower) with the simulated OptiTrack localisation
  and the model-based gait. The leader walks forward 0.75 m, left 0.3 m, back and right to
  where it started, then turns left and right; the follower keeps its pose relative to the
  leader by closed-loop formation control (the paper ran it open loop and saw the difference
  between the bases drift 0.3-0.5 m). The bases stay inside the 4.5 m x 3 m capture volume.
  The first 3 s let the grasps settle after reset.
scene: paper-real
base_fidelity: gait
localisation: optitrack
seed: 0
initial_mode: 5 bases r1+r2 with object
steps:
  - {duration: 3.0, label: settle}
  - {duration: 5.0, mode: 5 bases r1+r2 with object, axes: {x: 0.5}, label: forward}
  - {duration: 1.0, label: pause}
  - {duration: 4.0, axes: {y: 0.5}, label: left}
  - {duration: 1.0, label: pause}
  - {duration: 5.0, axes: {x: -0.5}, label: back}
  - {duration: 1.0, label: pause}
  - {duration: 4.0, axes: {y: -0.5}, label: right}
  - {duration: 1.0, label: pause}
  - {duration: 2.0, label: stand}
checks:
  - where: {groups: [5], from: 3.0}
    max: {formation_pos_rms_cm: 3, formation_yaw_rms_deg: 2}
  - where: all
    max: {drops: 0, falls: 0}
plot: following
