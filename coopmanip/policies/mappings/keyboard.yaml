# coopmanip keyboard mapping for the MuJoCo viewer (`coopmanip teleop --device keyboard`).
# The viewer reports key presses only, so axes are latched: each press moves an axis by
# `step` (clipped to [-1, 1]) and it stays there until another press, a stop key or a mode
# change. Letters and 0-5 are avoided: the viewer uses them for its own toggles.
# Key names: up, down, left, right, page_up, page_down, home, end, insert, delete, enter,
# kp_enter, space, tab, backspace, escape, f1..f12, kp_0..kp_9, or one printable character.
step: 0.5
axes:              # [increase, decrease]
  x: [up, down]
  y: [left, right]
  z: [page_up, page_down]
  yaw: [home, end]
  roll: [insert, delete]
  pitch: ["9", "8"]
stop: [enter, kp_enter]   # every axis to 0
buttons:
  next_group: f8
  next_target: f9
  toggle_grip: f10
  reset: f11
  prev_group: "6"
  prev_target: "7"
