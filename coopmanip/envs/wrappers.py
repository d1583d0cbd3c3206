"""Wrappers that give RL libraries the action and observation spaces they expect.

- :class:`SingleMode`: one fixed mode; the action is the six axes alone (``Box(-1, 1, (6,))``),
  grips held closed (or as given).
- :class:`DiscreteCommands`: ``MultiDiscrete([T, 7, 2])`` = (mode, axis, sign): push one axis
  (or none: axis 6) full stick in one direction, the gamepad's d-pad as an action space.
- :class:`FlatObservation`: Gymnasium's ``FlattenObservation`` (one float32 vector for
  algorithms without Dict support, bounds kept); the layout is in :attr:`FlatObservation.keys`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import FlattenObservation

from coopmanip.envs.teleop_env import coop_env
from coopmanip.errors import ConfigError, InvalidAction
from coopmanip.validate import check_real


def _mode_id(env: gym.Env, mode: int | str) -> int:
    modes = coop_env(env).modes
    if isinstance(mode, str):
        for m in modes:
            if m.label == mode:
                return m.id
        raise ConfigError(f"unknown mode label {mode!r}; valid labels: "
                          + ", ".join(repr(m.label) for m in modes))
    if not (isinstance(mode, (int, np.integer)) and 0 <= int(mode) < len(modes)):
        raise ConfigError(f"mode must be an id in 0..{len(modes) - 1} or a label")
    return int(mode)


class SingleMode(gym.ActionWrapper):
    """Fix the mode (an id or a label); the agent sends the six axes.

    Args:
        env: a coopmanip environment.
        mode: the mode id or label, e.g. ``'5 bases r1+r2 with object'``.
        grip: grip command held every step, one 0/1 per arm (default: all closed).
    """

    def __init__(self, env: gym.Env, mode: int | str, grip: np.ndarray | None = None) -> None:
        super().__init__(env)
        self.mode = _mode_id(env, mode)
        n = coop_env(env).n_robots
        self.grip = np.ones(n, np.int8) if grip is None else np.asarray(grip, np.int8)
        if self.grip.shape != (n,):
            raise ConfigError(f"grip must have shape ({n},), got {self.grip.shape}")
        self.action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)

    def action(self, action: np.ndarray) -> dict:
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (6,):
            raise InvalidAction(f"SingleMode action must have shape (6,), got {a.shape}")
        return {"mode": self.mode, "axes": np.clip(a, -1.0, 1.0), "grip": self.grip}


class DiscreteCommands(gym.ActionWrapper):
    """``MultiDiscrete([T, 7, 2])``: mode id, axis (0-5, or 6 for none), sign (0: -, 1: +).

    Args:
        env: a coopmanip environment.
        modes: restrict to these mode ids or labels (default: every mode).
        magnitude: stick deflection applied to the chosen axis, in (0, 1].
        grip: grip command held every step (default: all closed).
    """

    def __init__(self, env: gym.Env, modes: list[int | str] | None = None,
                 magnitude: float = 1.0, grip: np.ndarray | None = None) -> None:
        super().__init__(env)
        all_modes = coop_env(env).modes
        self.modes = ([_mode_id(env, m) for m in modes] if modes is not None
                      else [m.id for m in all_modes])
        if not self.modes:
            raise ConfigError("DiscreteCommands needs at least one mode")
        self.magnitude = check_real("DiscreteCommands", "magnitude", magnitude, 0.0, 1.0,
                                    lo_open=True)
        n = coop_env(env).n_robots
        self.grip = np.ones(n, np.int8) if grip is None else np.asarray(grip, np.int8)
        self._space = gym.spaces.MultiDiscrete([len(self.modes), 7, 2])
        self.action_space = self._space

    #: the keys :meth:`get_keys_to_action` pushes each axis with: (+, -)
    AXIS_KEYS = (("w", "s"), ("a", "d"), ("r", "f"), ("l", "j"), ("i", "k"), ("q", "e"))

    def get_keys_to_action(self) -> dict[tuple[str, ...], np.ndarray]:
        """Keys for :func:`gymnasium.utils.play.play` (``noop`` = :attr:`noop`): ``w``/``s``
        push x +/-, ``a``/``d`` y, ``r``/``f`` z, ``l``/``j`` roll, ``i``/``k`` pitch,
        ``q``/``e`` yaw, in the first mode; a digit ``1``-``9`` held with them picks the
        wrapper's first nine modes (alone: that mode, no axis)."""
        out: dict[tuple[str, ...], np.ndarray] = {}
        for m in range(min(len(self.modes), 9)):
            digit = () if m == 0 else (str(m + 1),)
            if digit:
                out[digit] = np.array([m, 6, 0])
            for axis, (plus, minus) in enumerate(self.AXIS_KEYS):
                out[tuple(sorted((*digit, plus)))] = np.array([m, axis, 1])
                out[tuple(sorted((*digit, minus)))] = np.array([m, axis, 0])
        return out

    @property
    def noop(self) -> np.ndarray:
        """The action of no key: the first mode, no axis."""
        return np.array([0, 6, 0])

    def action(self, action: np.ndarray) -> dict:
        a = np.asarray(action).astype(int)
        if a.shape != (3,) or not self.action_space.contains(a.astype(np.int64)):
            raise InvalidAction(f"DiscreteCommands action must be (mode, axis, sign) within "
                                f"{self._space.nvec.tolist()}, got {action!r}")
        axes = np.zeros(6, np.float32)
        if a[1] < 6:
            axes[a[1]] = self.magnitude if a[2] == 1 else -self.magnitude
        return {"mode": self.modes[a[0]], "axes": axes, "grip": self.grip}


class FlatObservation(FlattenObservation):
    """Gymnasium's :class:`~gymnasium.wrappers.FlattenObservation` (one float32 vector, a
    one-hot for the mode, the Dict's bounds kept), with the layout named: :attr:`keys` are
    the Dict's keys in the order they are laid out."""

    def __init__(self, env: gym.Env) -> None:
        space = env.observation_space
        if not isinstance(space, gym.spaces.Dict):
            raise ConfigError(f"FlatObservation flattens a Dict observation, got {space!r}")
        super().__init__(env)
        self.keys = tuple(space.spaces)
        box = self.observation_space
        assert isinstance(box, gym.spaces.Box)
        self.observation_space = gym.spaces.Box(box.low.astype(np.float32),
                                                box.high.astype(np.float32), dtype=np.float32)

    def observation(self, obs: dict) -> np.ndarray:
        return np.asarray(super().observation(obs), dtype=np.float32)
