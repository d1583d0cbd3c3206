"""Operators: the things that send the env its ``{"mode", "axes", "grip"}`` action.

- :mod:`~coopmanip.policies.devices`: a gamepad (SDL2 through pygame), the keyboard (MuJoCo
  viewer), their mapping files, and a headless virtual gamepad.
- :mod:`~coopmanip.policies.script`: the YAML timeline format and the scripted operator.
- :mod:`~coopmanip.policies.replay`: headless replays with trajectory, metrics and plots.
- :mod:`~coopmanip.policies.teleop`: the teleoperation loop and the session recorder.
- :mod:`~coopmanip.policies.metrics`, :mod:`~coopmanip.policies.plots`,
  :mod:`~coopmanip.policies.trajectory`: what a replay measures, draws and writes.

Nothing is imported here: each module loads on first use.
"""
