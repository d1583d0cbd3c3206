"""Learning operators: training and evaluating policies on the tasks.

- :mod:`~coopmanip.learning.rl`: stable-baselines3 training (``coopmanip train``) and the
  evaluation of any operator on a task (``coopmanip eval``).

Nothing is imported here: each module loads on first use.
"""
