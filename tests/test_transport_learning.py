"""Transport as a learning task: the mode-choosing hybrid action for RL, the observation it
reads, and what an evaluation records about the modes an operator used in each phase."""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.envs.session import Session
from coopmanip.errors import ConfigError
from coopmanip.learning.rl import make_env, run_episodes
from coopmanip.policies.agents import (
    PolicyWrapper,
    decode_action,
    encode_observation,
    make_spec,
)
from coopmanip.policies.baselines import scripted_operator
from coopmanip.policies.features import encode, observation_layout


@pytest.fixture(scope="module")
def env():
    e = Session(task="transport", base_fidelity="ideal").make_env(wrap=True)
    yield e
    e.close()


def test_the_transport_policy_chooses_mode_axes_and_grips(env):
    spec = make_spec(env, "transport")
    assert spec.action == "hybrid" and spec.observation == "features"
    base = env.unwrapped
    T, n = len(base.modes), base.n_robots
    assert spec.action_space().shape == (T + 6 + n,)
    obs, _ = env.reset(seed=3)
    x = encode_observation(spec, obs)
    assert x.shape == (spec.obs_size,)
    assert np.array_equal(x, np.clip(encode(observation_layout(base.observation_space), obs),
                                     -10, 10))
    # the largest of the first T numbers picks the mode; grips close above 0
    a = -np.ones(T + 6 + n, np.float32)
    a[T - 1] = 0.5
    a[T:T + 6] = np.linspace(-1, 1, 6)
    a[T + 6] = 0.2
    act = decode_action(spec, a, 0, obs)
    assert act["mode"] == T - 1 and np.allclose(act["axes"], np.linspace(-1, 1, 6))
    assert act["grip"].tolist() == [1] + [0] * (n - 1)
    assert env.action_space.contains(act)
    with pytest.raises(ConfigError, match="hybrid action must have shape"):
        decode_action(spec, np.zeros(3), 0, obs)
    # an agent that could not grip or choose modes cannot do the task: refused
    with pytest.raises(ConfigError, match="action 'hybrid'"):
        make_spec(env, "transport", action="object")


def test_the_wrapped_env_is_what_an_rl_library_trains_on(env):
    spec = make_spec(env, "transport")
    w = PolicyWrapper(Session(task="transport", base_fidelity="ideal").make_env(wrap=True), spec)
    try:
        obs, _ = w.reset(seed=0)
        assert w.observation_space.contains(obs) and obs.dtype == np.float32
        assert w.action_space.contains(w.action_space.sample())
        # full stick on every axis in r1's arm mode, both grippers open
        labels = [m.label for m in w.unwrapped.modes]
        a = np.ones(w.action_space.shape, np.float32)
        a[:len(labels)] = -1.0
        a[labels.index("1 arm r1")] = 1.0
        a[-w.unwrapped.n_robots:] = -1.0
        for _ in range(5):
            obs, r, term, trunc, info = w.step(a)
            assert w.observation_space.contains(obs) and np.isfinite(r)
        assert info["phase"] == "reach" and not term and info["mode_label"] == "1 arm r1"
    finally:
        w.close()


def test_an_evaluation_records_the_modes_used_in_each_phase():
    env = make_env("transport", "ideal")
    try:
        res = run_episodes(env, scripted_operator(env), 1, seed=11)
    finally:
        env.close()
    rec = res.episodes[0]
    assert rec.success
    assert sum(sum(per.values()) for per in rec.modes.values()) == rec.steps
    # the expert reaches with the single-arm modes and carries in the bases' formation
    assert all(label.startswith("1 arm") for label in rec.modes["reach"])
    carry = rec.modes["carry"]
    assert max(carry, key=carry.get) == "5 bases r1+r2 with object"
    s = res.summary()
    assert s["modes"] == rec.modes and s["drops"] == 0
