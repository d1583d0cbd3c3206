"""The Gymnasium environments: conformance, determinism, bad actions, standing still."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import coopmanip
from coopmanip.errors import ConfigError, InvalidAction, UnknownNameError


def _action(env, mode=0, axes=None, grip=None):
    n = env.unwrapped.action_space["grip"].n
    return {"mode": mode, "axes": np.zeros(6, np.float32) if axes is None else
            np.asarray(axes, np.float32), "grip": np.ones(n, np.int8) if grip is None else grip}


@pytest.mark.parametrize("env_id", sorted(coopmanip.ENV_IDS))
@pytest.mark.parametrize("fidelity", ["ideal", "gait"])
def test_gymnasium_env_checker_passes(env_id, fidelity):
    scene = "paper-real" if env_id.endswith("Teleop-v0") else "fixed-mobile"
    env = gym.make(env_id, scene=scene, base_fidelity=fidelity)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_spaces_follow_the_scene_and_enumerate_modes():
    env = gym.make("coopmanip/Teleop-v0")
    modes = coopmanip.enumerate_modes("paper-real")
    assert env.action_space["mode"].n == len(modes) == coopmanip.count_modes(2, 2) == 11
    assert env.action_space["axes"].shape == (6,)
    assert env.action_space["grip"].n == 2
    obs, info = env.reset(seed=1)
    assert obs["base_pose"].shape == (2, 3) and obs["ee_quat"].shape == (2, 4)
    assert info["mode_label"] == modes[0].label
    assert isinstance(env.unwrapped.model, coopmanip.build_scene("fixed-pair").__class__)
    assert env.unwrapped.data.qpos.shape == (env.unwrapped.model.nq,)


def _rollout(seed: int, steps: int, scene: str = "fixed-mobile", fidelity: str = "ideal"):
    env = gym.make("coopmanip/Carry-v0", scene=scene, base_fidelity=fidelity)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    infos = []
    for _ in range(steps):
        a = env.action_space.sample()
        obs, r, term, trunc, info = env.step(a)
        assert env.observation_space.contains(obs), {k: v for k, v in obs.items()}
        for k, v in obs.items():
            assert np.all(np.isfinite(np.asarray(v, dtype=float))), k
        assert sum(info["reward_terms"].values()) == pytest.approx(r, abs=1e-12)
        out.append(obs)
        infos.append(info)
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    env.close()
    return out, infos


def test_seeded_random_actions_reproduce_bit_for_bit():
    a, infos = _rollout(7, 200)
    b, _ = _rollout(7, 200)
    assert len(a) == len(b)
    for oa, ob in zip(a, b):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k], err_msg=k)
    c, _ = _rollout(8, 30)
    assert any(not np.array_equal(x["base_pose"], y["base_pose"]) for x, y in zip(a, c))
    # random actions exercise refusals and terminations without exceptions
    assert any(i["termination"] or i.get("mode_refused") or i["grasp_events"] for i in infos)


@pytest.fixture(scope="module")
def teleop():
    env = gym.make("coopmanip/Teleop-v0", scene="fixed-pair", base_fidelity="ideal")
    env.reset(seed=0)
    yield env
    env.close()


@pytest.mark.parametrize(
    "action,field",
    [
        ({"mode": 99, "axes": np.zeros(6), "grip": np.ones(2)}, "mode"),
        ({"mode": -1, "axes": np.zeros(6), "grip": np.ones(2)}, "mode"),
        ({"mode": 1.5, "axes": np.zeros(6), "grip": np.ones(2)}, "mode"),
        ({"mode": 0, "axes": np.full(6, np.nan), "grip": np.ones(2)}, "axes"),
        ({"mode": 0, "axes": np.zeros(5), "grip": np.ones(2)}, "axes"),
        ({"mode": 0, "axes": np.full(6, 2.0), "grip": np.ones(2)}, "axes"),
        ({"mode": 0, "axes": np.zeros(6), "grip": np.ones(3)}, "grip"),
        ({"mode": 0, "axes": np.zeros(6), "grip": np.array([0, 2])}, "grip"),
        ({"mode": 0, "axes": np.zeros(6)}, "grip"),
        ([0, 0, 0], "dict"),
    ],
)
def test_bad_actions_raise_invalid_action_naming_the_field(teleop, action, field):
    qpos = teleop.unwrapped.data.qpos.copy()
    with pytest.raises(InvalidAction, match=field):
        teleop.step(action)
    # nothing was lost: the state did not move
    np.testing.assert_array_equal(teleop.unwrapped.data.qpos, qpos)


def test_bad_options_raise_typed_errors():
    with pytest.raises(UnknownNameError, match="ideal"):
        gym.make("coopmanip/Teleop-v0", base_fidelity="perfect")
    with pytest.raises(UnknownNameError, match="optitrack"):
        gym.make("coopmanip/Teleop-v0", localisation="gps")
    with pytest.raises(ConfigError, match="divide"):
        gym.make("coopmanip/Teleop-v0", control_hz=33)
    with pytest.raises(UnknownNameError, match="paper-real"):
        gym.make("coopmanip/Teleop-v0", scene="nope")


def test_teleop_zero_commands_for_ten_seconds_nothing_moves_nothing_falls():
    env = gym.make("coopmanip/Teleop-v0")  # paper-real, gait, optitrack
    obs0, _ = env.reset(seed=3)
    env.unwrapped.data  # noqa: B018
    u = env.unwrapped
    start = {b: u.data.body(b).xpos.copy() for b in
             [r.base_body for r in u.layout.robots] + ["object"]}
    ee0 = [u.data.site(r.ee_site).xpos.copy() for r in u.layout.robots]
    for _ in range(int(10.0 / u.control_dt)):
        obs, r, term, trunc, info = env.step(_action(env, mode=8))
        assert not term, info["termination"]
    for b, p in start.items():
        assert np.linalg.norm(u.data.body(b).xpos - p) < 0.01, b
    for r, p in zip(u.layout.robots, ee0):
        assert np.linalg.norm(u.data.site(r.ee_site).xpos - p) < 0.01, r.name
    assert obs["grasped"].all()
    env.close()


def test_mode_needing_a_missing_grasp_is_refused_not_raised():
    env = gym.make("coopmanip/Teleop-v0", scene="fixed-pair", base_fidelity="ideal",
                   start="free")
    env.reset(seed=0)
    bimanual = [m.id for m in env.unwrapped.modes if m.group == 4][0]
    obs, r, term, trunc, info = env.step(_action(env, mode=bimanual, axes=[0, 0, 1, 0, 0, 0],
                                                 grip=np.zeros(2, np.int8)))
    assert "mode_refused" in info and "hold" in info["mode_refused"]
    env.close()


def test_rgb_array_render_frames_the_team():
    env = gym.make("coopmanip/Teleop-v0", scene="fixed-pair", base_fidelity="ideal",
                   render_mode="rgb_array", width=320, height=240)
    env.reset(seed=0)
    try:
        img = env.render()
    except Exception as exc:
        if "gl" not in str(exc).lower():
            raise
        pytest.skip(f"offscreen rendering unavailable (no EGL): {exc}")
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    orange = (img[..., 0] > 150) & (img[..., 1] < 120) & (img[..., 2] < 80)
    assert orange.sum() > 50
    env.close()
