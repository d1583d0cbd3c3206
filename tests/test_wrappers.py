"""RL wrappers, vectorised envs and video, with the libraries that use them."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import coopmanip
from coopmanip import DiscreteCommands, FlatObservation, SingleMode
from coopmanip.errors import ConfigError, InvalidAction


def _carry(**kw):
    return gym.make("coopmanip/Carry-v0", scene="fixed-mobile", base_fidelity="ideal",
                    max_episode_steps=40, **kw)


def test_single_mode_fixes_the_mode_and_takes_six_axes():
    env = SingleMode(_carry(), mode="1 arm r1")
    assert env.action_space.shape == (6,)
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.zeros(6, np.float32))
    assert info["mode_label"] == "1 arm r1"
    with pytest.raises(ConfigError, match="valid labels"):
        SingleMode(_carry(), mode="9 nothing")
    with pytest.raises(InvalidAction, match="shape"):
        env.step(np.zeros(5))


def test_discrete_commands_push_one_axis():
    env = DiscreteCommands(_carry(), magnitude=0.5)
    assert env.action_space.nvec.tolist() == [len(env.unwrapped.modes), 7, 2]
    a = env.action(np.array([1, 2, 0]))
    assert a["mode"] == 1 and a["axes"].tolist() == [0, 0, -0.5, 0, 0, 0]
    assert env.action(np.array([0, 6, 1]))["axes"].tolist() == [0] * 6
    with pytest.raises(InvalidAction):
        env.action(np.array([0, 9, 1]))


def test_stable_baselines3_env_checker_accepts_the_wrapped_envs():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    assert sb3.__version__
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any SB3 warning about our spaces fails the test
        check_env(FlatObservation(SingleMode(_carry(), mode=0)), warn=True)
        check_env(FlatObservation(DiscreteCommands(_carry())), warn=True)


def test_gymnasium_sync_and_async_vector_envs_step_in_lockstep():
    fns = [lambda: SingleMode(_carry(), mode=0) for _ in range(2)]
    sync = gym.vector.SyncVectorEnv(fns)
    asyn = gym.vector.AsyncVectorEnv(fns, context="fork")
    try:
        o1, _ = sync.reset(seed=[3, 4])
        o2, _ = asyn.reset(seed=[3, 4])
        a = np.zeros((2, 6), np.float32)
        a[:, 0] = 0.5
        for _ in range(3):
            o1, r1, *_ = sync.step(a)
            o2, r2, *_ = asyn.step(a)
        for k in o1:
            np.testing.assert_array_equal(o1[k], o2[k], err_msg=k)
        np.testing.assert_array_equal(r1, r2)
    finally:
        sync.close()
        asyn.close()


def test_sb3_subproc_vec_env_runs_the_env_in_processes():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([lambda: FlatObservation(SingleMode(_carry(), mode=0))] * 2,
                         start_method="fork")
    try:
        obs = venv.reset()
        assert obs.shape[0] == 2 and obs.dtype == np.float32
        obs, rew, done, infos = venv.step(np.zeros((2, 6), np.float32))
        assert np.all(np.isfinite(obs)) and rew.shape == (2,)
        assert all("reward_terms" in i for i in infos)
    finally:
        venv.close()


def test_an_episode_written_to_mp4(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    env = gym.make("coopmanip/Teleop-v0", scene="fixed-pair", base_fidelity="ideal",
                   render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frames = []
    try:
        for _ in range(10):
            env.step({"mode": 2, "axes": np.array([0, 0, 0, 1, 0, 0], np.float32),
                      "grip": np.ones(2, np.int8)})
            frames.append(env.render())
    except Exception as exc:
        if "gl" not in str(exc).lower():
            raise
        pytest.skip(f"no EGL: {exc}")
    out = coopmanip.write_mp4(frames, tmp_path / "ep.mp4", fps=20)
    import imageio.v2 as imageio

    back = imageio.mimread(out)
    assert len(back) == 10 and back[0].shape[:2] == (120, 160)
    assert not list(tmp_path.glob("*.partial.mp4"))
    with pytest.raises(ConfigError, match="mp4"):
        coopmanip.write_mp4(frames, tmp_path / "ep.avi")


def test_flat_observation_is_gymnasiums_flatten_with_the_bounds_kept():
    env = SingleMode(_carry(), mode=0)
    flat = FlatObservation(env)
    want = gym.spaces.flatten_space(env.observation_space)
    assert isinstance(flat, gym.wrappers.FlattenObservation)
    assert flat.observation_space.shape == want.shape
    assert np.array_equal(flat.observation_space.low, want.low.astype(np.float32))
    assert np.array_equal(flat.observation_space.high, want.high.astype(np.float32))
    assert np.isfinite(flat.observation_space.low).any()  # real bounds, not -inf everywhere
    obs, _ = flat.reset(seed=0)
    raw, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and flat.observation_space.contains(obs)
    assert np.allclose(obs, gym.spaces.flatten(env.observation_space, raw))
    assert flat.keys == tuple(env.observation_space.spaces)
    with pytest.raises(ConfigError, match="Dict observation"):
        FlatObservation(flat)


def test_discrete_commands_give_gymnasium_play_its_keys():
    """Every key combination maps to a valid, distinct command: one axis pushed in one mode
    (a digit picks the mode), and no key is the noop."""
    env = DiscreteCommands(_carry())
    keys = env.get_keys_to_action()
    assert all(env.action_space.contains(a.astype(np.int64)) for a in keys.values())
    assert len({tuple(a) for a in keys.values()}) == len(keys)
    assert keys[("w",)].tolist() == [0, 0, 1] and keys[("e",)].tolist() == [0, 5, 0]
    assert keys[("2", "a")].tolist() == [1, 1, 1] and keys[("2",)].tolist() == [1, 6, 0]
    assert env.action_space.contains(env.noop.astype(np.int64))
    assert env.action(env.noop)["axes"].tolist() == [0.0] * 6
    # gymnasium's play finds them on the env it is given, wrapped or not
    pytest.importorskip("pygame")
    from gymnasium.utils.play import PlayableGame

    game = PlayableGame.__new__(PlayableGame)
    game.env = gym.wrappers.RecordEpisodeStatistics(env)
    assert game._get_relevant_keys(None) == {c for k in keys for c in k}


def test_gymnasium_make_with_the_module_prefix_in_a_fresh_process():
    """``gym.make("coopmanip:coopmanip/Carry-v0")`` imports coopmanip itself."""
    import subprocess
    import sys

    code = ("import gymnasium as gym\n"
            "env = gym.make('coopmanip:coopmanip/Carry-v0', scene='fixed-mobile', "
            "base_fidelity='ideal')\n"
            "obs, info = env.reset(seed=0)\n"
            "print(type(env.unwrapped).__name__, sorted(obs)[:2])\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-1500:]
    assert r.stdout.startswith("CoopManipEnv")
