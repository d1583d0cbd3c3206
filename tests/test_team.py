"""The whole team in the env: formations on the tracker, tracking loss, base fidelity labels."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import coopmanip  # noqa: F401
from coopmanip.localisation import Dropout, TrackerConfig

# the paper's volume is 4.5 m x 3 m; a formation that walks 2 m needs a longer one
VOLUME = ((-3.5, 3.5), (-3.0, 3.0), (0.0, 2.5))


def _run_group5(fidelity: str, forward_s: float, turn_s: float, tracker: TrackerConfig,
                vx: float = 0.2, yaw_rate: float = 0.08):
    # the follower stands 1.54 m from the leader: turning at yaw_rate asks it to side-step at
    # 1.54 * yaw_rate m/s, and the gait's lateral range is 0.15 m/s
    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", base_fidelity=fidelity,
                   localisation=tracker)
    env.reset(seed=0)
    u = env.unwrapped
    g5 = next(m.id for m in u.modes if m.group == 5)
    lim = u.rate_limits
    errs, infos = [], []
    steps = int(round((forward_s + turn_s) / u.control_dt))
    for k in range(steps):
        axes = np.zeros(6, np.float32)
        if k * u.control_dt < forward_s:
            axes[0] = vx / lim.base_vx
        else:
            axes[0] = 0.5 * vx / lim.base_vx
            axes[5] = yaw_rate / lim.base_yaw_rate
        obs, _, term, _, info = env.step({"mode": g5, "axes": axes,
                                          "grip": np.ones(2, np.int8)})
        infos.append(info)
        if info["formation_error"]:
            errs.append(info["formation_error"]["r2"])
        if term:
            break
    env.close()
    return np.array(errs), infos, obs


@pytest.mark.parametrize("fidelity", ["ideal", "gait"])
def test_group5_formation_holds_on_the_tracker(fidelity):
    errs, infos, obs = _run_group5(fidelity, 4.0, 4.0, TrackerConfig(volume=VOLUME))
    assert not infos[-1]["termination"], infos[-1]["termination"]
    assert obs["grasped"].all()
    rms = np.sqrt((errs ** 2).mean(axis=0))
    assert rms[0] <= 0.03 and math.degrees(rms[1]) <= 2.0, rms
    # the team really moved
    assert np.linalg.norm(obs["base_pose"][0, :2] - np.array([-0.72, 0.0])) > 0.5


@pytest.mark.parametrize("fidelity", ["ideal", "gait"])
def test_a_short_tracking_loss_is_bridged(fidelity):
    # lost while turning: at gait the bridge reckons on the commanded twist (a twist fitted to
    # the swaying trunk's last frames overloads the grasps here)
    tracker = TrackerConfig(volume=VOLUME, dropouts=(Dropout("r2/trunk", 3.0, 0.5),))
    errs, infos, obs = _run_group5(fidelity, 1.0, 4.0, tracker)
    assert any(i["tracking_status"] == "bridged" for i in infos)
    assert not infos[-1]["termination"]
    assert obs["grasped"].all()
    assert errs[:, 0].max() <= 0.05


def test_a_long_tracking_loss_stops_the_bases_and_says_why():
    tracker = TrackerConfig(volume=VOLUME, max_loss_s=0.5,
                            dropouts=(Dropout("r2/trunk", 1.0, 3.0),))
    errs, infos, obs = _run_group5("ideal", 3.0, 0.0, tracker)
    last = infos[-1]
    assert last["termination"].startswith("tracking lost")
    assert "tracking lost" in last.get("mode_refused", "") or last["termination"]
    # it ended within a step or two of the limit, not at the end of the script
    assert len(infos) * 0.05 < 1.0 + 0.5 + 0.3
