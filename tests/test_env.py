"""The Gymnasium environments: conformance, determinism, bad actions, standing still."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import coopmanip
from coopmanip.envs.teleop_env import INFO_KEYS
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
    check_env(env.unwrapped)  # with its render check: headless too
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
        # the same keys whatever happened (refusal, termination, grasp events)
        assert set(info) == set(INFO_KEYS)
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


# ---------------------------------------------------------------- info keys, tracker volume


def test_info_has_the_same_keys_at_reset_and_every_step_refused_or_not():
    env = gym.make("coopmanip/Teleop-v0", scene="fixed-pair", base_fidelity="ideal",
                   start="free")
    _, info0 = env.reset(seed=0)
    bimanual = [m.id for m in env.unwrapped.modes if m.group == 4][0]
    arm = [m.id for m in env.unwrapped.modes if m.group == 1][0]
    infos = [info0]
    # open grippers: the bimanual mode has no grasps to hold and is refused; an arm mode is not
    for mode in (arm, bimanual, bimanual, arm, arm):
        infos.append(env.step(_action(env, mode=mode, axes=[0.3, 0, 0, 0, 0, 0],
                                      grip=np.zeros(2, np.int8)))[4])
    env.close()
    for i, info in enumerate(infos):
        assert tuple(info) == INFO_KEYS, (i, sorted(set(info) ^ set(INFO_KEYS)))
        assert isinstance(info["mode_refused"], str) and isinstance(info["termination"], str)
    refused = [bool(i["mode_refused"]) for i in infos]
    assert refused == [False, False, True, True, False, False], refused
    assert "hold" in infos[2]["mode_refused"]


def _volume(env):
    return env.unwrapped.localiser.config.volume


def test_carry_tracks_in_its_own_hall_whatever_the_localisation_string():
    from coopmanip.envs.tasks import CARRY_VOLUME
    from coopmanip.localisation import TrackerConfig

    kw = {"scene": "fixed-mobile", "base_fidelity": "ideal"}
    default = gym.make("coopmanip/Carry-v0", **kw)
    named = gym.make("coopmanip/Carry-v0", localisation="optitrack", **kw)
    fields = gym.make("coopmanip/Carry-v0", localisation={"pos_noise_m": 0.001}, **kw)
    assert _volume(default) == _volume(named) == _volume(fields) == CARRY_VOLUME
    assert fields.unwrapped.localiser.config.pos_noise_m == 0.001
    # the hall is wider than the paper's volume, and the other tasks keep the paper's
    paper = TrackerConfig().volume
    assert CARRY_VOLUME[0][1] - CARRY_VOLUME[0][0] > paper[0][1] - paper[0][0]
    teleop = gym.make("coopmanip/Teleop-v0", localisation="optitrack", **kw)
    assert _volume(teleop) == paper
    # a TrackerConfig of the user's is used as given
    mine = TrackerConfig(volume=((-3.0, 3.0), (-2.0, 2.0), (0.0, 2.0)))
    explicit = gym.make("coopmanip/Carry-v0", localisation=mine, **kw)
    assert explicit.unwrapped.localiser.config is mine
    # the hall really tracks: a base carried 3 m along x (outside the paper's 2.25 m) is seen
    for env, status in ((named, "tracked"), (teleop, "lost")):
        u = env.unwrapped
        env.reset(seed=0)
        body = u.layout.robots[1].base_body  # the A1-class base, planar at 'ideal'
        u.data.qpos[u.model.joint(u.layout.robots[1].base_joints[0]).qposadr[0]] += 3.0
        mujoco.mj_forward(u.model, u.data)
        assert u.data.body(body).xpos[0] > paper[0][1]
        u.localiser.reset(u.data, 0)
        assert u.localiser.estimate(body).status == status
    for env in (default, named, fields, teleop, explicit):
        env.close()


# ---------------------------------------------------------------- bring-your-own legged robot


def _byo_legged_scene(tmp_path):
    """A legged robot of the user's own: our A1-class file with the coop6 arm attached, written
    out as one MJCF file and loaded through CustomRobot(kind='legged')."""
    from coopmanip.models.robots import arm_spec, base_spec

    b, a = base_spec("a1"), arm_spec("coop6")
    spec = mujoco.MjSpec.from_file(str(b.path))
    spec.site(b.mount_site).attach_body(mujoco.MjSpec.from_file(str(a.path)).body(a.root_body),
                                        "arm_", "")
    spec.compile()
    path = tmp_path / "my_quadruped.xml"
    path.write_text(spec.to_xml())
    mine = coopmanip.CustomRobot(
        path=path, base_body="trunk", ee_site="arm_tcp",
        arm_joints=tuple("arm_" + j for j in a.joints), home=a.home, leg_joints=b.joints,
        leg_home=b.home, gripper_actuator="arm_gripper", height=b.height, kind="legged")
    return coopmanip.SceneConfig((
        coopmanip.RobotConfig("mine", custom=mine, pos=(-0.72, 0.0)),
        coopmanip.RobotConfig("r2", base="pedestal", arm="vx300s", pos=(0.82, 0.0),
                              yaw=math.pi)), start="free")


def test_a_users_legged_robot_gets_the_derived_gait_and_walks(tmp_path):
    """Our A1-class file with the coop6 arm, written out as one file and loaded as the user's:
    the env builds its gait from the model (the A1 preset's figures, near enough), and at full
    backward stick (away from the stand) it walks at the base rate limit, at gait and at ideal
    fidelity, without falling."""
    from coopmanip.controllers.locomotion import gait_config

    cfg = _byo_legged_scene(tmp_path)
    for fidelity in ("gait", "ideal"):
        env = gym.make("coopmanip/Teleop-v0", scene=cfg, base_fidelity=fidelity,
                       localisation="ground-truth", disable_env_checker=True)
        env.reset(seed=0)
        u = env.unwrapped
        if fidelity == "gait":
            got, a1 = u.team.drivers[0].controller.config, gait_config("a1")
            assert got.step_height == pytest.approx(a1.step_height, abs=1e-6)
            assert got.max_step == pytest.approx(a1.max_step, abs=1e-6)
            assert got.swing_kp == pytest.approx(a1.swing_kp, rel=0.01)
            assert 0.8 * a1.fz_max < got.fz_max < 1.3 * a1.fz_max
        base = [m.id for m in u.modes if m.label == "1 base mine"][0]
        xs = []
        for _ in range(80):  # 4 s at full backward stick
            *_, info = env.step(_action(env, mode=base, axes=[-1, 0, 0, 0, 0, 0],
                                        grip=np.zeros(2, np.int8)))
            assert not info["termination"], (fidelity, info["termination"])
            xs.append(float(u.data.body("mine/trunk").xpos[0]))
        speed = (xs[19] - xs[79]) / 3.0  # from 1 s to 4 s, the ramp done
        assert speed == pytest.approx(u.rate_limits.base_vx, rel=0.1), (fidelity, speed)
        assert u.data.body("mine/trunk").xpos[2] > 0.2
        env.close()


def test_a_users_wheeled_base_is_refused_with_what_is_allowed(tmp_path):
    from coopmanip.controllers.bases import make_driver

    cfg = _byo_legged_scene(tmp_path)
    mine = dataclasses.replace(cfg.robots[0].custom, kind="skid_steer", leg_joints=(),
                               leg_home=())
    cfg = dataclasses.replace(cfg, robots=(dataclasses.replace(cfg.robots[0], custom=mine),
                                           cfg.robots[1]))
    for make in (lambda: coopmanip.CoopManipEnv(scene=cfg),
                 lambda: gym.make("coopmanip/Teleop-v0", scene=cfg)):
        with pytest.raises(ConfigError) as exc:
            make()
        msg = str(exc.value)
        assert "'mine'" in msg and "no wheel driver" in msg
        assert "kind='fixed'" in msg and "'husky'" in msg and "kind='legged'" in msg
    model = coopmanip.build_scene(cfg)  # the bare model still builds
    with pytest.raises(ConfigError, match="no wheel driver"):
        make_driver(model, coopmanip.scene_layout(cfg).robots[0], mine)


def test_custom_fixed_robot_still_runs_in_the_env():
    from coopmanip.models.robots import arm_spec

    ours = arm_spec("vx300s")
    mine = coopmanip.CustomRobot(path=ours.path, base_body=ours.root_body, ee_site=ours.ee_site,
                                 arm_joints=ours.joints, home=ours.home,
                                 gripper_actuator=ours.gripper_actuator, kind="fixed")
    cfg = coopmanip.SceneConfig((
        coopmanip.RobotConfig("mine", custom=mine, pos=(-0.82, 0.0)),
        coopmanip.RobotConfig("r2", base="pedestal", arm="vx300s", pos=(0.82, 0.0),
                              yaw=math.pi)), start="free")
    env = gym.make("coopmanip/Teleop-v0", scene=cfg, localisation="ground-truth")
    env.reset(seed=0)
    u = env.unwrapped
    arm = [m.id for m in u.modes if m.label == "1 arm mine"][0]
    p0 = u.data.site("mine/tcp").xpos.copy()
    for _ in range(20):  # 1 s at +z: the EE rises about 0.1 m
        *_, info = env.step(_action(env, mode=arm, axes=[0, 0, 1, 0, 0, 0],
                                    grip=np.zeros(2, np.int8)))
    assert not info["termination"] and not info["mode_refused"]
    assert u.data.site("mine/tcp").xpos[2] - p0[2] > 0.05
    env.close()


def test_limits_documents_exactly_its_fields():
    import dataclasses
    import re

    from coopmanip.envs.teleop_env import Limits

    doc = Limits.__doc__ or ""
    attrs = doc.split("Attributes:")[1].split("\n\n")[0]
    documented = re.findall(r"^\s{8}(\w+):", attrs, flags=re.M)
    assert documented == [f.name for f in dataclasses.fields(Limits)], documented
