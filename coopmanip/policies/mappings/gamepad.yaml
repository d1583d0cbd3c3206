# coopmanip gamepad mapping (SDL2 game-controller names: an Xbox layout; PlayStation pads map
# cross = a, circle = b, square = x, triangle = y, share = back, options = start).
# Copy this file, edit it and pass it with `coopmanip teleop --mapping FILE`.
#
# axes: each command axis is the sum of its terms, scale * input, clipped to [-1, 1].
#   analogue inputs: leftx, lefty, rightx, righty (sticks, -1..1, y positive DOWN),
#                    lefttrigger, righttrigger (0..1)
#   buttons read 1 when pressed: a, b, x, y, back, guide, start, leftstick, rightstick,
#                    leftshoulder, rightshoulder, dpup, dpdown, dpleft, dpright
# Axes the current mode does not read are sent as 0 (the viewer shows which it reads).
deadzone: 0.12
axes:
  x:     [{input: lefty, scale: -1}]          # left stick up: forward
  y:     [{input: leftx, scale: -1}]          # left stick left: left
  z:     [{input: righty, scale: -1}]         # right stick up: up
  yaw:   [{input: rightx, scale: -1}]         # right stick left: turn left
  roll:  [{input: righttrigger, scale: 1}, {input: lefttrigger, scale: -1}]
  pitch: [{input: rightshoulder, scale: 1}, {input: leftshoulder, scale: -1}]
# buttons: what each press does (one press, one event)
buttons:
  next_group: a          # next mode group (1 -> 2 -> ... -> 6 -> 1, groups the scene has)
  next_target: b         # next target inside the group (base, arm or subset)
  toggle_grip: x         # open / close the grippers of the robots the mode names
  reset: back            # reset the episode
  prev_group: dpleft
  prev_target: dpdown
  quit: start
