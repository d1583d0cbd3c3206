"""Operators: everything that sends the team its ``{"mode", "axes", "grip"}`` command, through one
interface (:class:`~coopmanip.policies.operator.Operator`).

- :mod:`~coopmanip.policies.operator`: the interface and the :class:`Command` it returns.
- :mod:`~coopmanip.policies.devices`: a person's gamepad (SDL2 through pygame), the keyboard
  (MuJoCo viewer), their mapping files, and a headless virtual gamepad.
- :mod:`~coopmanip.policies.script`: the YAML timeline format and the scripted operator that
  plays it (the paper's experiments ship as scripts).
- :mod:`~coopmanip.policies.agents`: learned policies (stable-baselines3 models) as operators.
- :mod:`~coopmanip.policies.baselines`: scripted policies (each task's rule) and random actions.

Running operators and measuring what they did is :mod:`coopmanip.experiments`; learning them is
:mod:`coopmanip.learning`. Nothing is imported here: each module loads on first use.
"""
