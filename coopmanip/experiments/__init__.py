"""Experiment tooling: running an operator on a session and measuring what the team did.

- :mod:`~coopmanip.experiments.teleop`: the teleoperation loop (any operator, in the viewer or
  headless) and the session recorder.
- :mod:`~coopmanip.experiments.replay`: headless replays of scripts with trajectory, metrics,
  checks and plots.
- :mod:`~coopmanip.experiments.trajectory`, :mod:`~coopmanip.experiments.metrics`,
  :mod:`~coopmanip.experiments.plots`: what a run records, measures and draws.

Nothing is imported here: each module loads on first use.
"""
