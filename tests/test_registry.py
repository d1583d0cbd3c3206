"""Registries: a new task is one class and one decorator, usable through gymnasium.make."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import coopmanip
from coopmanip.envs.tasks import TASKS, StepView, Task, register_task
from coopmanip.errors import ConfigError, UnknownNameError


def test_builtin_tasks_and_env_ids_agree():
    from gymnasium.envs.registration import registry

    assert set(TASKS) == {"teleop", "carry", "reorient"}
    for env_id, (task, steps) in coopmanip.ENV_IDS.items():
        spec = registry[env_id]
        assert spec.kwargs["task"] == task and spec.max_episode_steps == steps
        assert TASKS[task].name == task


def test_a_user_task_is_one_decorated_class():
    @register_task("test-lift", env_id="coopmanip-tests/Lift-v0", max_episode_steps=7)
    class Lift(Task):
        """Raise the object 5 cm."""

        ends_on_success = True

        def reset(self, view: StepView, rng, options) -> None:
            self.z0 = float(view.object_pos[2])

        def reward_terms(self, view: StepView) -> dict[str, float]:
            return {"height": float(view.object_pos[2]) - self.z0}

        def success(self, view: StepView) -> bool:
            return float(view.object_pos[2]) - self.z0 > 0.05

    env = gym.make("coopmanip-tests/Lift-v0", scene="fixed-pair", localisation="ground-truth")
    assert env.unwrapped.task.name == "test-lift" and isinstance(env.unwrapped.task, Lift)
    env.reset(seed=0)
    bimanual = next(m.id for m in env.unwrapped.modes if m.group == 4)
    up = {"mode": bimanual, "axes": np.array([0, 0, 1, 0, 0, 0], np.float32),
          "grip": np.ones(2, np.int8)}
    rewards, ended = [], None
    for k in range(7):
        _, r, term, trunc, info = env.step(up)
        rewards.append(r)
        if term or trunc:
            ended = (k, term, trunc)
            break
    # the object rises (it sags for the first steps as the arms take its weight): the task's
    # reward says so; 7 steps at 0.1 m/s is 3.5 cm, not yet a success, so the time limit ends it
    assert rewards[-1] == max(rewards) and rewards[-1] > 0.02
    assert ended == (6, False, True)
    env.close()


def test_registering_twice_or_a_non_task_is_refused():
    with pytest.raises(ConfigError, match="already registered"):
        register_task("carry")(type("Other", (Task,), {}))
    with pytest.raises(ConfigError, match="Task subclass"):
        register_task("nothing")(int)
    with pytest.raises(UnknownNameError, match="carry"):
        gym.make("coopmanip/Teleop-v0", task="no-such-task")
