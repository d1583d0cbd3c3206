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

    assert set(TASKS) == {"teleop", "carry", "reorient", "transport"}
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
    from coopmanip.envs.session import Session

    assert Lift.env_id == "coopmanip-tests/Lift-v0"
    wrapped = Session(scene="fixed-pair", task="test-lift").make_env(wrap=True)
    assert wrapped.spec.id == "coopmanip-tests/Lift-v0" and wrapped.spec.max_episode_steps == 7
    wrapped.close()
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


def test_a_registered_part_builds_and_drives():
    """A new arm part and a new base part are one spec and one call each."""
    import dataclasses

    from coopmanip import ArmSpec, BaseSpec, RobotConfig, SceneConfig, register_arm, register_base
    from coopmanip.models.robots import ARMS, BASES

    arm = register_arm(dataclasses.replace(ARMS["vx300s"], name="test-arm"))
    base = register_base(dataclasses.replace(BASES["pedestal"], name="test-column"))
    assert isinstance(arm, ArmSpec) and isinstance(base, BaseSpec)
    scene = SceneConfig((RobotConfig("r1", base="test-column", arm="test-arm", pos=(-0.82, 0.0)),
                         RobotConfig("r2", base="pedestal", arm="vx300s", pos=(0.82, 0.0),
                                     yaw=3.14159)))
    env = gym.make("coopmanip/Teleop-v0", scene=scene, localisation="ground-truth")
    env.reset(seed=0)
    m = env.unwrapped.model
    assert m.body("r1/arm/base_link").id > 0
    bimanual = next(md.id for md in env.unwrapped.modes if md.group == 4)
    z0 = float(env.unwrapped.data.xpos[m.body(env.unwrapped.layout.object_body).id][2])
    for _ in range(10):
        env.step({"mode": bimanual, "axes": np.array([0, 0, 1, 0, 0, 0], np.float32),
                  "grip": np.ones(2, np.int8)})
    z1 = float(env.unwrapped.data.xpos[m.body(env.unwrapped.layout.object_body).id][2])
    assert z1 - z0 > 0.03  # the new arm lifts the object with the other one
    env.close()


def test_parts_that_cannot_work_are_refused():
    import dataclasses

    from coopmanip import register_base
    from coopmanip.models.robots import BASES

    with pytest.raises(ConfigError, match="needs a tuned gait"):
        register_base(dataclasses.replace(BASES["a1"], name="test-dog"))
    with pytest.raises(ConfigError, match="has no driver"):
        register_base(dataclasses.replace(BASES["pedestal"], name="test-x", kind="hover"))
    with pytest.raises(ConfigError, match="already registered"):
        register_base(dataclasses.replace(BASES["pedestal"], height=1.0))


def test_a_registered_legged_part_walks_with_its_gait():
    import dataclasses

    from coopmanip import register_base, scene_preset
    from coopmanip.controllers.locomotion import gait_config
    from coopmanip.models.robots import BASES

    register_base(dataclasses.replace(BASES["a1"], name="test-dog2"), gait=gait_config("a1"))
    cfg = scene_preset("paper-real")
    r1 = dataclasses.replace(cfg.robots[0], base="test-dog2")
    scene = dataclasses.replace(cfg, robots=(r1, *cfg.robots[1:]), start="free")
    env = gym.make("coopmanip/Teleop-v0", scene=scene, base_fidelity="gait",
                   localisation="ground-truth")
    env.reset(seed=0)
    base = env.unwrapped
    trunk = base.model.body("r1/trunk").id
    x0 = float(base.data.xpos[trunk][0])
    walk = next(m.id for m in base.modes if m.label == "1 base r1")
    # 2 s at half stick backwards, away from the bar on its stand (forward, its open hand
    # would meet the bar within 0.14 m and the command is held there)
    for _ in range(40):
        _, _, term, _, info = env.step({"mode": walk, "axes": np.array([-0.5, 0, 0, 0, 0, 0],
                                                                      np.float32),
                                        "grip": np.zeros(2, np.int8)})
        assert not term, info["termination"]
    heading = np.sign(np.cos(cfg.robots[0].yaw))
    assert heading * (x0 - float(base.data.xpos[trunk][0])) > 0.15  # it walked back
    assert float(base.data.xpos[trunk][2]) > 0.2  # and stands
    env.close()


def test_a_user_task_registered_after_import_is_offered_as_agents_and_as_dm_env():
    """The PettingZoo and dm_env wrappers read the task registry when they are made, so a task
    registered after coopmanip was imported runs in them (real physics, a few steps)."""
    pytest.importorskip("pettingzoo")
    pytest.importorskip("dm_env")
    pytest.importorskip("dm_control")
    from coopmanip import dm_env as coop_dm
    from coopmanip.pettingzoo import parallel_env

    @register_task("test-hold", env_id="coopmanip-tests/Hold-v0", max_episode_steps=4)
    class Hold(Task):
        """Hold the object where it is."""

    assert "test-hold" not in coop_dm.TASK_IDS  # the snapshot taken at import
    agents = parallel_env("test-hold", scene="fixed-pair", localisation="ground-truth")
    agents.reset(seed=0)
    still = {"base": np.zeros(3), "ee": np.zeros(6), "grip": 1}
    steps = 0
    while agents.agents:
        agents.step({a: still for a in agents.agents})
        steps += 1
    assert steps == 4 and agents._base.task.name == "test-hold"
    agents.close()
    env = coop_dm.load("test-hold", scene="fixed-pair", localisation="ground-truth")
    ts = env.reset()
    assert ts.first() and env.gym_env.unwrapped.task.name == "test-hold"
    env.close()
