"""The team as a ``dm_env`` environment, with a dm_control ``Physics`` (extra ``dm``).

::

    from dm_control import viewer
    from coopmanip import dm_env as coop_dm

    env = coop_dm.load("carry", scene="paper-real", base_fidelity="ideal")
    viewer.launch(env, policy=coop_dm.policy(env, "scripted"))   # any coopmanip operator

:func:`load` wraps the same env as ``gymnasium.make`` (the task's id, its keyword arguments):
``reset()`` gives a ``FIRST`` time step, ``step(action)`` a ``MID`` one, or a ``LAST`` one
with discount 0 at a termination and 1 at the time limit. The action is the env's dict (``mode``,
``axes``, ``grip``) and the observation its dict, with specs from its Gymnasium spaces.
``env.physics`` is a ``dm_control.mujoco.Physics`` over the env's own ``MjData``, so
dm_control's viewer and renderers see the simulation as it runs. :func:`policy` turns a
coopmanip operator (``scripted``, ``random``, a model file, or an
:class:`~coopmanip.policies.operator.Operator`) into the ``policy(time_step) -> action`` the
viewer and dm_env agents call.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from coopmanip.envs.tasks import env_ids, task_env_id
from coopmanip.errors import ConfigError

try:
    import dm_env
    from dm_env import specs
except ImportError:  # pragma: no cover - the extra is missing
    dm_env = None  # type: ignore[assignment]

#: the Gymnasium id of each built-in task (the task registry's, as it was at import; the env
#: reads the registry itself, so a task registered later with an ``env_id`` is offered too)
TASK_IDS = env_ids()


def _spec(space: gym.spaces.Space, name: str) -> Any:
    """The dm_env spec of a Gymnasium space."""
    if isinstance(space, gym.spaces.Dict):
        return {k: _spec(s, k) for k, s in space.spaces.items()}
    if isinstance(space, gym.spaces.Discrete):
        return specs.DiscreteArray(int(space.n), dtype=space.dtype, name=name)
    if isinstance(space, gym.spaces.MultiBinary):
        return specs.BoundedArray(space.shape, space.dtype, 0, 1, name=name)
    if isinstance(space, gym.spaces.Box):
        if np.all(np.isinf(space.low)) and np.all(np.isinf(space.high)):
            return specs.Array(space.shape, space.dtype, name=name)
        return specs.BoundedArray(space.shape, space.dtype, space.low, space.high, name=name)
    raise ConfigError(f"no dm_env spec for the space {space!r} of {name!r}")


class CoopDmEnv(dm_env.Environment if dm_env is not None else object):  # type: ignore[misc]
    """A coopmanip task env as a ``dm_env.Environment`` (see the module docstring)."""

    def __init__(self, task: str = "carry", **env_kwargs: Any) -> None:
        if dm_env is None:
            raise ConfigError("coopmanip.dm_env needs dm-env and dm-control: pip install "
                              "'coopmanip[dm]'")
        env_id = task_env_id(task)
        from coopmanip.envs.teleop_env import coop_env

        self._env = gym.make(env_id, disable_env_checker=True, **env_kwargs)
        self.gym_env = self._env
        self._base = coop_env(self._env)
        self._obs_spec = _spec(self._base.observation_space, "observation")
        self._act_spec = _spec(self._base.action_space, "action")
        self._reset_next = True
        self._physics: Any = None
        self._seed: int | None = None

    @property
    def physics(self) -> Any:
        """A ``dm_control.mujoco.Physics`` over the env's own ``MjData`` (made on first use)."""
        if self._physics is None:
            # dm_control sets up offscreen GL on import: torch's triton must load first
            from coopmanip._gl import load_llvm_packages

            load_llvm_packages()
            from dm_control.mujoco import Physics
            from dm_control.mujoco.wrapper import MjData

            self._physics = Physics(MjData(self._base.data))
        return self._physics

    def seed(self, seed: int) -> None:
        """The reset seed of the next episode (later episodes count up from it)."""
        self._seed = int(seed)

    def reset(self) -> Any:
        obs, _ = self._env.reset(seed=self._seed)
        if self._seed is not None:
            self._seed += 1
        self._reset_next = False
        return dm_env.restart(obs)

    def step(self, action: Any) -> Any:
        if self._reset_next:
            return self.reset()
        obs, reward, term, trunc, _ = self._env.step(action)
        if term or trunc:
            self._reset_next = True
            return dm_env.termination(float(reward), obs) if term else \
                dm_env.truncation(float(reward), obs)
        return dm_env.transition(float(reward), obs)

    def observation_spec(self) -> Any:
        return self._obs_spec

    def action_spec(self) -> Any:
        return self._act_spec

    def close(self) -> None:
        self._env.close()


def load(task: str = "carry", **env_kwargs: Any) -> CoopDmEnv:
    """The coopmanip task ``task`` as a dm_env environment (``env_kwargs``: as
    ``gymnasium.make``'s, e.g. ``scene``, ``base_fidelity``, ``max_episode_steps``)."""
    return CoopDmEnv(task, **env_kwargs)


def policy(env: CoopDmEnv, operator: Any = "scripted", seed: int = 0) -> Any:
    """A coopmanip operator as ``policy(time_step) -> action`` for dm_control's viewer or a
    dm_env agent: the operator is reset at every ``FIRST`` time step."""
    from coopmanip.distributed import reseed

    if isinstance(operator, str) or hasattr(operator, "__fspath__"):
        from coopmanip.learning.rl import make_operator

        op = make_operator(operator, env.gym_env, seed=seed)
    else:
        op = operator
    episode = [seed - 1]

    def act(time_step: Any) -> Any:
        obs = time_step.observation
        if time_step.first():
            episode[0] += 1
            reseed(op, episode[0])
            op.reset(obs, {})
        return op.act(obs).action

    return act


__all__ = ["TASK_IDS", "CoopDmEnv", "load", "policy"]
