"""Camera observations (obs_mode 'rgb' and 'rgbd'), the tracking camera and the wrist cameras,
rendered offscreen on the CPU; depth checked against MuJoCo's own ray cast."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import coopmanip  # noqa: F401 - registers the envs
from coopmanip.errors import ConfigError, UnknownNameError


def _env(**kw):
    return gym.make("coopmanip/Teleop-v0", scene="fixed-pair", disable_env_checker=True, **kw)


def test_rgb_observations_pass_gymnasiums_env_checker():
    from gymnasium.utils.env_checker import check_env

    env = _env(obs_mode="rgb", obs_width=64, obs_height=48)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert {"rgb_r1_wrist", "rgb_r2_wrist", "rgb_team_track"} <= set(obs)
    for k in ("rgb_r1_wrist", "rgb_team_track"):
        assert obs[k].shape == (48, 64, 3) and obs[k].dtype == np.uint8
        assert obs[k].std() > 5.0  # a picture, not a blank
    env.close()


def test_depth_is_the_distance_mujoco_measures_along_the_view():
    env = _env(obs_mode="rgbd", obs_cameras=["r1/wrist"], obs_width=81, obs_height=61)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    depth = obs["depth_r1_wrist"]
    assert depth.shape == (61, 81, 1) and depth.dtype == np.float32
    cid = u.model.camera("r1/wrist").id
    pos, view = u.data.cam_xpos[cid].copy(), -u.data.cam_xmat[cid].reshape(3, 3)[:, 2]
    geom = np.zeros(1, np.int32)
    dist = mujoco.mj_ray(u.model, u.data, pos, view, None, 1, -1, geom)
    assert 0.05 < dist < 0.5  # the held object in front of the hand
    assert abs(float(depth[30, 40, 0]) - dist) < 0.01, (depth[30, 40, 0], dist)
    env.close()


def test_a_wrist_image_changes_when_its_arm_moves_and_the_other_does_not():
    env = _env(obs_mode="rgb", obs_cameras=["r1/wrist", "r2/wrist"], obs_width=64,
               obs_height=48, start="free")
    obs0, _ = env.reset(seed=0)
    u = env.unwrapped
    mode = [m.id for m in u.modes if m.label == "1 arm r1"][0]
    for _ in range(15):
        obs, *_ = env.step({"mode": mode, "axes": np.array([0, 0, 1.0, 0, 0, 0], np.float32),
                            "grip": np.zeros(2, np.int8)})
    moved = np.abs(obs["rgb_r1_wrist"].astype(int) - obs0["rgb_r1_wrist"]).mean()
    still = np.abs(obs["rgb_r2_wrist"].astype(int) - obs0["rgb_r2_wrist"]).mean()
    assert moved > 5.0 and still < moved / 3, (moved, still)
    env.close()


def test_the_render_camera_follows_the_team_and_bad_camera_options_are_refused():
    env = _env(render_mode="rgb_array", width=80, height=60)
    env.reset(seed=0)
    assert env.unwrapped.render_camera == "team_track" and env.render().shape == (60, 80, 3)
    env.close()
    with pytest.raises(UnknownNameError, match="obs_mode"):
        _env(obs_mode="video")
    with pytest.raises(UnknownNameError, match="camera"):
        _env(obs_mode="rgb", obs_cameras=["r9/wrist"])
    with pytest.raises(ConfigError, match="obs_width"):
        _env(obs_mode="rgb", obs_width=4)
    with pytest.raises(ConfigError, match="each once"):
        _env(obs_mode="rgb", obs_cameras=["team", "team"])


def test_the_tracking_camera_keeps_its_offset_from_the_team_as_it_walks():
    env = gym.make("coopmanip/Teleop-v0", scene="paper-sim", disable_env_checker=True)
    env.reset(seed=0)
    u = env.unwrapped
    track, fixed = u.model.camera("team_track").id, u.model.camera("team").id
    off0 = u.data.cam_xpos[track] - u.data.subtree_com[0]
    fixed0 = u.data.cam_xpos[fixed].copy()
    mode = [m.id for m in u.modes if m.group == 5][0]
    for _ in range(40):  # 2 s of the team carrying the object forward
        env.step({"mode": mode, "axes": np.array([1.0, 0, 0, 0, 0, 0], np.float32),
                  "grip": np.ones(2, np.int8)})
    moved = np.linalg.norm(u.data.subtree_com[0][:2] - (u.data.cam_xpos[track] - off0)[:2])
    assert moved < 1e-6  # the same offset from the team's centre of mass
    assert np.linalg.norm(u.data.cam_xpos[track] - u.data.cam_xpos[fixed]) > 0.2
    assert np.array_equal(u.data.cam_xpos[fixed], fixed0)  # the 'team' camera stays put
    env.close()
