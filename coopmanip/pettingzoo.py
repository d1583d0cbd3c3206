"""The team as a PettingZoo ``ParallelEnv``: one agent per robot (extra ``pettingzoo``).

::

    from coopmanip.pettingzoo import parallel_env

    env = parallel_env(task="carry", scene="paper-real", base_fidelity="ideal")
    obs, infos = env.reset(seed=0)
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)

Each agent is one robot (``r1``, ``r2``, ...). Its action is its own command, with no mode to
couple the robots (:meth:`~coopmanip.envs.teleop_env.CoopManipEnv.step_robots`): ``base``, its
base's (vx, vy, yaw) in [-1, 1] of the rate limits (a fixed base ignores it), ``ee``, its EE's
linear and angular rates in its base's frame, and ``grip``, 0 open or 1 closed. Its
observation is the team's (:class:`~coopmanip.envs.teleop_env.CoopManipEnv`'s Dict: every base,
every EE, the shared object, the grasps, the task's own keys such as Carry's goal) without the
mode, and ``agent``, its own index. The task's reward is the team's: every agent gets it. The
episode ends for every agent at once (a termination of the task, or the time limit).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from coopmanip.envs.tasks import env_ids, task_env_id
from coopmanip.errors import ConfigError

try:
    from pettingzoo import ParallelEnv
except ImportError:  # pragma: no cover - the extra is missing
    ParallelEnv = object  # type: ignore[assignment,misc]
    _PETTINGZOO = False
else:
    _PETTINGZOO = True

#: the Gymnasium id of each built-in task (the task registry's, as it was at import; the env
#: reads the registry itself, so a task registered later with an ``env_id`` is offered too)
TASK_IDS = env_ids()


class CoopParallelEnv(ParallelEnv):  # type: ignore[misc,valid-type]
    """One agent per robot over a coopmanip task env (see the module docstring).

    Args:
        task: ``carry`` (default), ``reorient`` or ``teleop``.
        max_episode_steps: the time limit [control steps] (default: the task id's).
        render_mode: ``None`` or ``"rgb_array"``.
        **env_kwargs: the env's keyword arguments (``scene``, ``base_fidelity``, ...).
    """

    metadata = {"name": "coopmanip_team_v0", "render_modes": ["rgb_array"],
                "is_parallelizable": True}

    def __init__(self, task: str = "carry", max_episode_steps: int | None = None,
                 render_mode: str | None = None, **env_kwargs: Any) -> None:
        if not _PETTINGZOO:
            raise ConfigError("coopmanip.pettingzoo needs PettingZoo: pip install "
                              "'coopmanip[pettingzoo]'")
        env_id = task_env_id(task)

        kw: dict[str, Any] = dict(env_kwargs, disable_env_checker=True)
        if max_episode_steps is not None:
            kw["max_episode_steps"] = max_episode_steps
        if render_mode is not None:
            kw["render_mode"] = render_mode
        self._env = gym.make(env_id, **kw)
        self.render_mode = render_mode
        from coopmanip.envs.teleop_env import coop_env

        base = coop_env(self._env)
        self._base = base
        self.possible_agents = [r.name for r in base.layout.robots]
        self.agents: list[str] = []
        space = base.observation_space
        assert isinstance(space, gym.spaces.Dict)
        team = {k: v for k, v in space.spaces.items() if k != "mode"}
        n = len(self.possible_agents)
        self._obs_space = gym.spaces.Dict({**team, "agent": gym.spaces.Discrete(n)})
        self._act_space = gym.spaces.Dict({
            "base": gym.spaces.Box(-1.0, 1.0, (3,), np.float32),
            "ee": gym.spaces.Box(-1.0, 1.0, (6,), np.float32),
            "grip": gym.spaces.Discrete(2)})
        self._steps = 0
        self._limit = getattr(self._env.spec, "max_episode_steps", None) if \
            max_episode_steps is None else max_episode_steps

    def observation_space(self, agent: str) -> gym.spaces.Space:
        self._index(agent)
        return self._obs_space

    def action_space(self, agent: str) -> gym.spaces.Space:
        self._index(agent)
        return self._act_space

    def _index(self, agent: str) -> int:
        try:
            return self.possible_agents.index(agent)
        except ValueError:
            raise ConfigError(f"unknown agent {agent!r}; agents: "
                              f"{', '.join(self.possible_agents)}") from None

    def _split(self, obs: dict[str, Any]) -> dict[str, dict[str, Any]]:
        team = {k: v for k, v in obs.items() if k != "mode"}
        return {a: {**team, "agent": np.int64(i)} for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, Any]]]:
        obs, info = self._env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self._steps = 0
        return self._split(obs), {a: dict(info) for a in self.agents}

    def step(self, actions: dict[str, dict[str, Any]]):
        if not self.agents:
            raise ConfigError("step() after the episode ended: call reset()")
        n = len(self.possible_agents)
        base, ee, grip = np.zeros((n, 3)), np.zeros((n, 6)), np.ones(n)
        unknown = [a for a in actions if a not in self.possible_agents]
        if unknown:
            raise ConfigError(f"actions for unknown agents {unknown}; agents: "
                              f"{', '.join(self.possible_agents)}")
        for a, act in actions.items():
            i = self._index(a)
            if not isinstance(act, dict) or set(act) != {"base", "ee", "grip"}:
                raise ConfigError(f"agent {a!r}: the action must be a dict with 'base' (3), "
                                  f"'ee' (6) and 'grip' (0 or 1), got {act!r}")
            base[i], ee[i], grip[i] = act["base"], act["ee"], int(act["grip"])
        # an agent without an action this step keeps its grip and sends no motion
        for a in self.possible_agents:
            if a not in actions:
                grip[self._index(a)] = float(self._base.team._grip[self._index(a)])
        obs, r, term, trunc, info = self._base.step_robots(base, ee, grip)
        self._steps += 1
        if self._limit is not None and self._steps >= self._limit and not term:
            trunc = True
        agents = list(self.agents)
        rewards = {a: float(r) for a in agents}
        terms = {a: bool(term) for a in agents}
        truncs = {a: bool(trunc) for a in agents}
        infos = {a: dict(info) for a in agents}
        out = self._split(obs)
        if term or trunc:
            self.agents = []
        return out, rewards, terms, truncs, infos

    def render(self) -> Any:
        return self._env.render()

    def close(self) -> None:
        self._env.close()
def parallel_env(task: str = "carry", **kwargs: Any) -> CoopParallelEnv:
    """A :class:`CoopParallelEnv` (PettingZoo's usual constructor name)."""
    return CoopParallelEnv(task, **kwargs)


__all__ = ["TASK_IDS", "CoopParallelEnv", "parallel_env"]
