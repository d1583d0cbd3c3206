"""Transport-v0: grasp, lift, carry, lower, release, back off; judged on ground truth."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import coopmanip
from coopmanip.envs.teleop_env import INFO_KEYS
from coopmanip.envs.transport import PHASES, TransportParams
from coopmanip.errors import ConfigError
from coopmanip.models.scene import GOAL_STAND_BODY, OBJECT_BODY
from coopmanip.policies.baselines import scripted_operator
from coopmanip.policies.transport_expert import TransportExpert


def _make(**kw):
    kw.setdefault("base_fidelity", "ideal")
    return gym.make("coopmanip/Transport-v0", **kw)


def _welds_on(u) -> np.ndarray:
    """Which grasp welds are active (ground truth)."""
    return np.array([u.data.eq_active[u.model.equality(w).id] for ws in u.layout.welds
                     for w in ws])


def _yaw(xmat) -> float:
    return math.atan2(xmat[3], xmat[0])


def test_transport_scene_has_the_heavy_object_and_the_goal_stand():
    env = _make()
    u = env.unwrapped
    obs, info = env.reset(seed=0)
    m, d = u.model, u.data
    assert m.body(OBJECT_BODY).mass[0] == pytest.approx(TransportParams().mass)
    # free start: the object on its stand, nothing held, every gripper open
    assert not obs["grasped"].any() and not _welds_on(u).any()
    assert info["phase"] == "reach" and PHASES[int(obs["phase"])] == "reach"
    assert tuple(info) == (*INFO_KEYS, "phase")
    # the goal stand stands at the task's goal offset, its top at the start stand's
    goal, stand = d.xpos[m.body(GOAL_STAND_BODY).id], d.xpos[m.body("stand").id]
    dx, dy, dyaw = TransportParams().goal
    start = d.xpos[m.body(OBJECT_BODY).id]
    assert goal[:2] == pytest.approx(start[:2] + [dx, dy], abs=1e-9)
    top = [m.geom(f"{b}/column").size[2] * 2 for b in (GOAL_STAND_BODY, "stand")]
    assert top[0] == pytest.approx(top[1]) and stand[2] == goal[2] == 0.0
    assert obs["goal"][:2] == pytest.approx(goal[:2], abs=0.01)
    # the other tasks' scenes have no goal stand (their presets are unchanged)
    carry = gym.make("coopmanip/Carry-v0", base_fidelity="ideal").unwrapped
    with pytest.raises(KeyError):
        carry.model.body(GOAL_STAND_BODY)


def test_transport_refuses_a_grasped_start_and_a_bad_goal():
    with pytest.raises(ConfigError, match="start must be 'free'"):
        _make(start="grasped")
    with pytest.raises(ConfigError, match="goal_stand"):
        coopmanip.ObjectConfig(goal_stand=(0.1, 0.0, 0.0))


def _solo_lift(k: int, mass: float) -> tuple[bool, float]:
    """Robot k alone grips its end and pulls up at full stick for 3 s (group 1): whether its
    grasp held, and the object's largest rise [m] (ground truth)."""
    env = _make(task_params=TransportParams(mass=mass))
    u = env.unwrapped
    obj = u.model.body(OBJECT_BODY).id
    obs, info = env.reset(seed=0)
    expert = TransportExpert(env)
    expert.reset(obs, info)
    expert.arm = k  # its reach for this arm only
    z0 = float(u.data.xpos[obj][2])
    for _ in range(200):
        if obs["grasped"][k]:
            break
        obs, *_ = env.step(expert.act(obs).action)
    held = bool(obs["grasped"][k])
    grip = np.zeros(u.n_robots, np.int8)
    grip[k] = 1
    rise = 0.0
    for _ in range(60):
        axes = np.array([0, 0, 1, 0, 0, 0], np.float32)
        obs, _, term, _, _ = env.step({"mode": expert.arm_mode[k], "axes": axes, "grip": grip})
        rise = max(rise, float(u.data.xpos[obj][2]) - z0)
        if term:
            break
    return held, rise


@pytest.mark.parametrize("k", [0, 1])
def test_one_robot_alone_cannot_lift_the_transport_object(k):
    held, rise = _solo_lift(k, TransportParams().mass)
    assert held
    # it tips its end up a little at most; lifting needs TransportParams.lift_height (10 cm)
    assert rise < 0.035, rise


def test_the_solo_lift_check_can_fail():
    # the ViperX alone lifts a 1 kg bar well clear of its stand
    held, rise = _solo_lift(1, 1.0)
    assert held and rise > 0.15, rise


def test_the_expert_transports_the_object_at_ideal():
    env = _make()
    u = env.unwrapped
    assert isinstance(scripted_operator(env), TransportExpert)
    obs, info = env.reset(seed=3)
    expert = TransportExpert(env)
    expert.reset(obs, info)
    m, d = u.model, u.data
    seen = [info["phase"]]
    for _ in range(1200):
        obs, reward, term, trunc, info = env.step(expert.act(obs).action)
        assert tuple(info) == (*INFO_KEYS, "phase")
        assert sum(info["reward_terms"].values()) == pytest.approx(reward, abs=1e-12)
        assert env.observation_space.contains(obs)
        if info["phase"] != seen[-1]:
            seen.append(info["phase"])
        if term or trunc:
            break
    assert info["is_success"] and info["termination"] == "", (info["termination"], seen)
    # every phase in order (grasp may be brief but is passed through)
    it = iter(seen)
    assert all(p in it for p in ("reach", "lift", "carry", "lower", "release", "retreat",
                                 "done")), seen
    # ground truth: on the goal stand, within 5 cm and 0.1 rad of it, at rest, released
    obj, goal = m.body(OBJECT_BODY).id, m.body(GOAL_STAND_BODY).id
    start_yaw = _yaw(d.xmat[m.body("stand").id])  # the object's start yaw
    want_yaw = start_yaw + TransportParams().goal[2]
    assert np.linalg.norm(d.xpos[obj][:2] - d.xpos[goal][:2]) < 0.05
    assert abs(math.remainder(_yaw(d.xmat[obj]) - want_yaw, 2 * math.pi)) < 0.1
    assert abs(_yaw(d.xmat[goal]) - want_yaw) < 1e-9
    top = 2 * m.geom(f"{GOAL_STAND_BODY}/column").size[2]
    assert d.xpos[obj][2] - m.geom(f"{OBJECT_BODY}/geom").size[2] == pytest.approx(top,
                                                                                    abs=0.003)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, obj, vel, 0)
    assert np.linalg.norm(vel[3:]) < 0.03
    assert not _welds_on(u).any()
    layout = u.layout
    for rl, site in zip(layout.robots, layout.grasp_sites):
        gap = d.site_xpos[m.site(rl.ee_site).id] - d.site_xpos[m.site(site).id]
        # the task ends the episode on the step its estimates put the last EE past the backoff
        # distance: the truth may lie a few millimetres (the tracker's error) short of it
        assert np.linalg.norm(gap) > TransportParams().backoff - 0.005
