"""Group 5 on ``paper-real`` in the env: the loop shared by ``tests/test_team.py`` and
``benchmarks/formation.py`` (which runs the full-length cases)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import coopmanip  # noqa: F401  (registers the envs)
from coopmanip.localisation import TrackerConfig

# the paper's volume is 4.5 m x 3 m; a formation that walks 2 m needs a longer one
VOLUME = ((-3.5, 3.5), (-3.0, 3.0), (0.0, 2.5))


def run_group5(fidelity: str, forward_s: float, turn_s: float, tracker: TrackerConfig,
               vx: float = 0.2, yaw_rate: float = 0.08,
               each_step: Callable[[Any], None] | None = None):
    """``forward_s`` of the leader walking at ``vx``, then ``turn_s`` at half that speed and
    ``yaw_rate``, the follower in formation (group 5), both holding the bar.

    The follower stands 1.54 m from the leader: turning at ``yaw_rate`` asks it to side-step
    at 1.54 * yaw_rate m/s, and the gait's lateral range is 0.15 m/s. ``each_step(env)`` is
    called with the unwrapped env after the reset and after every step. Returns the
    follower's formation errors (k, 2) [m, rad], the infos, and the last observation; the
    episode stops at a termination.
    """
    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", base_fidelity=fidelity,
                   localisation=tracker)
    env.reset(seed=0)
    u = env.unwrapped
    g5 = next(m.id for m in u.modes if m.group == 5)
    lim = u.rate_limits
    errs, infos = [], []
    steps = int(round((forward_s + turn_s) / u.control_dt))
    obs = None
    try:
        if each_step is not None:
            each_step(u)
        for k in range(steps):
            axes = np.zeros(6, np.float32)
            if k * u.control_dt < forward_s:
                axes[0] = vx / lim.base_vx
            else:
                axes[0] = 0.5 * vx / lim.base_vx
                axes[5] = yaw_rate / lim.base_yaw_rate
            obs, _, term, _, info = env.step({"mode": g5, "axes": axes,
                                              "grip": np.ones(2, np.int8)})
            infos.append(info)
            if info["formation_error"]:
                errs.append(info["formation_error"]["r2"])
            if each_step is not None:
                each_step(u)
            if term:
                break
    finally:
        env.close()
    return np.array(errs), infos, obs
