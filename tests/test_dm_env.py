"""The team as a dm_env environment: dm_env's own test mixin, dm_control's Physics over the
env's state, and a coopmanip operator as the policy."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("dm_env")
pytest.importorskip("dm_control")

from absl.testing import absltest  # noqa: E402
from dm_env import test_utils  # noqa: E402

from coopmanip import dm_env as coop_dm  # noqa: E402
from coopmanip.errors import ConfigError  # noqa: E402


class CarryDmEnvTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's checks (specs, time steps, random actions in the spec, resets after LAST)."""

    def make_object_under_test(self):
        env = coop_dm.load("carry", scene="paper-sim", base_fidelity="ideal",
                           max_episode_steps=25)
        env.seed(0)
        return env


def test_physics_is_the_envs_own_state_and_renders():
    env = coop_dm.load("carry", scene="paper-sim", base_fidelity="ideal", max_episode_steps=40)
    ts = env.reset()
    assert ts.first() and ts.reward is None
    physics = env.physics
    base = env.gym_env.unwrapped
    assert physics.data.ptr is base.data  # the same MjData, not a copy
    pi = coop_dm.policy(env, "scripted")
    for _ in range(5):
        ts = env.step(pi(ts))
    assert np.array_equal(physics.data.qpos, base.data.qpos) and physics.data.time > 0.2
    img = physics.render(height=60, width=80, camera_id=0)
    assert img.shape == (60, 80, 3) and img.std() > 1.0
    env.close()


def test_an_operator_as_the_policy_runs_episodes_to_their_end():
    """The scripted Carry operator through policy(time_step): a whole episode, then a new one
    from its FIRST step (the operator reset there)."""
    env = coop_dm.load("carry", scene="paper-real", base_fidelity="ideal", max_episode_steps=30)
    env.seed(3)
    pi = coop_dm.policy(env, "scripted")
    ts = env.reset()
    steps = 0
    while not ts.last():
        ts = env.step(pi(ts))
        steps += 1
    assert steps == 30 and ts.discount == 1.0  # the time limit: not a termination
    ts = env.step(pi(ts))
    assert ts.first()
    env.close()
    with pytest.raises(ConfigError, match="unknown task"):
        coop_dm.load("swim")
