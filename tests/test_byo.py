"""Bring-your-own robots: composed files, grippers on their control range, legged robots' gait
derived from their models, and the errors that name what is wrong."""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import coopmanip
from coopmanip.controllers.locomotion import LeggedController, derive_gait, gait_config
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.models.config import CustomRobot, RobotConfig, SceneConfig, load_scene_file
from coopmanip.models.robots import base_spec
from coopmanip.models.scene import build_scene, compile_scene, reset_to_start

FILES = Path(__file__).resolve().parents[1] / "examples" / "menagerie_style"
TEAM = FILES / "team.yaml"
ARM = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")


def _menagerie_arm(**kw) -> CustomRobot:
    """The ViperX-like arm file alone, on a fixed mount."""
    args = dict(path=FILES / "vx300s_like.xml", base_body="base_link", ee_site="pinch",
                arm_joints=ARM, gripper_actuator="gripper", gripper_closed="low",
                finger_joints=("left_finger", "right_finger"), kind="fixed")
    args.update(kw)
    return CustomRobot(**args)


def _pair(custom: CustomRobot, other: CustomRobot | None = None) -> SceneConfig:
    """``custom`` and a second robot (``other``, else the same) facing it across a bar."""
    return SceneConfig((RobotConfig("mine", custom=custom, pos=(-0.82, 0.0)),
                        RobotConfig("r2", custom=other or custom, pos=(0.82, 0.0),
                                    yaw=math.pi)), start="free")


def test_a_gripper_closing_at_the_low_end_of_its_range_opens_and_closes_the_right_way():
    env = gym.make("coopmanip/Teleop-v0", scene=_pair(_menagerie_arm()),
                   localisation="ground-truth", disable_env_checker=True)
    env.reset(seed=0)
    u = env.unwrapped
    m, d = u.model, u.data
    act = m.actuator("mine/gripper").id
    left = m.joint("mine/left_finger").qposadr[0]
    assert u.grasp.grip_ctrl["mine"] == (0.057, 0.021)
    # the start: open, the fingers where the servo holds them (inside their 0.021-0.057 range)
    assert d.ctrl[act] == pytest.approx(0.057) and d.qpos[left] == pytest.approx(0.057)
    grip = np.array([1, 0], np.int8)
    for _ in range(10):
        obs, *_, info = env.step({"mode": 0, "axes": np.zeros(6, np.float32), "grip": grip})
    assert obs["grasped"][0] == 1
    # held: the fingers closed onto the bar's faces, short of the closed end
    width = u.cfg.object.width
    assert 0.021 < d.ctrl[act] < 0.057
    assert 2 * (d.qpos[left] - 0.0125) == pytest.approx(width, abs=1.5e-3)
    for _ in range(10):
        obs, *_ = env.step({"mode": 0, "axes": np.zeros(6, np.float32),
                            "grip": np.zeros(2, np.int8)})
    assert obs["grasped"][0] == 0
    assert d.ctrl[act] == pytest.approx(0.057) and d.qpos[left] > 0.05  # open again
    env.close()


def test_an_arm_file_is_composed_onto_a_base_file_at_its_mount_site():
    cs = compile_scene(load_scene_file(TEAM))
    m = cs.model
    d = mujoco.MjData(m)
    reset_to_start(m, d)
    for r in ("r1", "r2"):
        # the arm's root body sits on the base's mount site, its names under arm/
        assert np.allclose(d.xpos[m.body(f"{r}/arm/base_link").id],
                           d.site_xpos[m.site(f"{r}/arm_mount").id], atol=1e-9)
        assert m.body(f"{r}/arm/base_link").parentid[0] == m.body(f"{r}/base").id
        assert m.actuator(f"{r}/FR_hip").trnid[0] == m.joint(f"{r}/FR_hip_joint").id
        # the trunk stands on its feet: the file's own z = 0.445 gave way to the legs' height
        feet = [m.geom(f"{r}/{leg}").id for leg in ("FR", "FL", "RR", "RL")]
        low = d.geom_xpos[feet, 2] - m.geom_size[feet, 0]
        assert np.allclose(low, 0.0, atol=2e-3)
    # the IMU the file lacks was added, and the scene's physics options are kept
    assert {m.sensor(i).name for i in range(m.nsensor)} >= {"r1/imu_gyro", "r1/imu_acc"}
    assert m.opt.impratio == 10.0


def test_the_homes_come_from_the_files_keyframes():
    cfg = load_scene_file(TEAM)
    rl = coopmanip.scene_layout(cfg).robots[0]
    assert rl.leg_home == (0.0, 0.9, -1.8) * 4  # go2_like.xml's keyframe 'home'
    assert rl.arm_home == pytest.approx((0.0, -0.18, 0.64, 0.0, -0.46, 0.0))
    given = dataclasses.replace(cfg.robots[0].custom, home=(0.0, -0.3, 0.7, 0.0, -0.4, 0.0))
    cfg2 = dataclasses.replace(cfg, robots=(dataclasses.replace(cfg.robots[0], custom=given),
                                            cfg.robots[1]))
    assert coopmanip.scene_layout(cfg2).robots[0].arm_home == given.home


def test_the_derived_gait_gives_our_quadrupeds_their_tuned_figures():
    """derive_gait's rules, applied to our A1 and Aliengo models, against their presets."""
    m = build_scene("paper-real")
    for prefix, name in (("r1/", "a1"), ("r2/", "aliengo")):
        ctrl = LeggedController(m, prefix, base_spec(name))
        got, tuned = derive_gait(ctrl), gait_config(name)
        assert got.step_height == pytest.approx(tuned.step_height, abs=1e-6)
        assert got.max_step == pytest.approx(tuned.max_step, abs=1e-6)
        assert got.swing_kp == pytest.approx(tuned.swing_kp, rel=0.01)
        assert got.swing_kd == pytest.approx(tuned.swing_kd, rel=0.1)
        # the knee's torque over its lever at the standing pose (the figures derive_gait's
        # docstring gives), within 15% of the tuned bound
        assert got.fz_max == pytest.approx({"a1": 223.0, "aliengo": 261.0}[name], abs=1.0)
        assert abs(got.fz_max - tuned.fz_max) < 0.15 * tuned.fz_max
        assert derive_gait(ctrl, period=0.4).period == 0.4
    with pytest.raises(ConfigError, match="not GaitConfig fields.*allowed"):
        derive_gait(ctrl, perod=0.4)


def test_gait_overrides_from_a_scene_file_reach_the_gait(tmp_path):
    shutil.copytree(FILES, tmp_path / "files")
    f = tmp_path / "files" / "team.yaml"
    text = f.read_text().replace("      gripper_closed: low\n",
                                 "      gripper_closed: low\n      gait: {period: 0.36, "
                                 "max_step: [0.1, 0.07]}\n")
    f.write_text(text)
    env = gym.make("coopmanip/Teleop-v0", scene=str(f), disable_env_checker=True)
    env.reset(seed=0)
    c = env.unwrapped.team.drivers[0].controller.config
    assert c.period == 0.36 and c.max_step == (0.1, 0.07) and c.step_height < 0.08
    env.close()


def test_bad_byo_settings_name_what_is_wrong_and_what_is_allowed(tmp_path):
    with pytest.raises(ConfigError, match="gripper_closed 'shut'.*'high', 'low'"):
        _menagerie_arm(gripper_closed="shut")
    with pytest.raises(ConfigError, match="arm_path needs mount_site"):
        CustomRobot(path=FILES / "go2_like.xml", base_body="base", ee_site="pinch",
                    arm_joints=ARM, arm_path=FILES / "vx300s_like.xml")
    legged = load_scene_file(TEAM).robots[0].custom
    with pytest.raises(ConfigError, match="12 leg_joints"):
        dataclasses.replace(legged, leg_joints=legged.leg_joints[:9])
    with pytest.raises(ConfigError, match=r"gait: unknown field\(s\) \['stride'\]"):
        dataclasses.replace(legged, gait={"stride": 0.3})
    with pytest.raises(UnknownNameError, match="arm_mount"):  # the list names the real one
        build_scene(_pair(dataclasses.replace(legged, mount_site="top")))
    # legs named out of order: the message says which order
    order = legged.leg_joints[3:6] + legged.leg_joints[:3] + legged.leg_joints[6:]
    env_cfg = _pair(dataclasses.replace(legged, leg_joints=order))
    with pytest.raises(ConfigError, match="order FR, FL, RR, RL"):
        gym.make("coopmanip/Teleop-v0", scene=_pair(env_cfg.robots[0].custom, legged),
                 disable_env_checker=True)
    # no standing pose: no leg_home and no keyframe 'home'
    spec = mujoco.MjSpec.from_file(str(FILES / "go2_like.xml"))
    spec.delete(spec.key("home"))
    bare = tmp_path / "go2_no_home.xml"
    bare.write_text(spec.to_xml())
    shutil.copy(FILES / "vx300s_like.xml", tmp_path)
    with pytest.raises(ConfigError, match="needs leg_home"):
        coopmanip.scene_layout(_pair(dataclasses.replace(
            legged, path=bare, arm_path=tmp_path / "vx300s_like.xml")))
    # a gripper actuator without a control range cannot be mapped
    spec = mujoco.MjSpec.from_file(str(FILES / "vx300s_like.xml"))
    act = next(a for a in spec.actuators if a.name == "gripper")
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    free = tmp_path / "arm_free_gripper.xml"
    free.write_text(spec.to_xml())
    with pytest.raises(ConfigError, match="'mine/gripper' has no ctrlrange"):
        gym.make("coopmanip/Teleop-v0", scene=_pair(_menagerie_arm(path=free)),
                 disable_env_checker=True)


def test_a_jittered_start_never_puts_a_finger_into_the_bar(monkeypatch):
    """Transport jitters the bases at reset; at seed 0 the first draw puts the Menagerie-style
    team's open finger 2 cm into the bar, and the draw is made again."""
    import coopmanip.envs.teleop_env as te

    env = gym.make("coopmanip/Transport-v0", scene=str(TEAM), base_fidelity="ideal",
                   disable_env_checker=True)
    u = env.unwrapped
    monkeypatch.setattr(te, "JITTER_TRIES", 1)
    env.reset(seed=0)
    assert u._start_overlaps()  # the first draw alone
    monkeypatch.setattr(te, "JITTER_TRIES", 20)
    for seed in range(4):
        env.reset(seed=seed)
        assert not u._start_overlaps(), seed
        m, d = u.model, u.data
        obj = m.body("object").id
        deepest = min((d.contact[i].dist for i in range(d.ncon)
                       if obj in (m.geom_bodyid[d.contact[i].geom1],
                                  m.geom_bodyid[d.contact[i].geom2])
                       and "arm" in m.body(m.geom_bodyid[d.contact[i].geom1]).name
                       + m.body(m.geom_bodyid[d.contact[i].geom2]).name), default=0.0)
        assert deepest > -1e-3, (seed, deepest)
    env.close()


def test_the_baselines_are_evaluated_on_a_users_team_and_a_model_only_on_its_shape():
    from cli_harness import run_cli

    from coopmanip.learning.rl import _check_model_team, evaluate

    res = evaluate("scripted", task="carry", episodes=2, base_fidelity="ideal", scene=TEAM)
    assert res.success_rate == 1.0 and len(res.episodes) == 2
    proc = run_cli("eval", "scripted", "--task", "carry", "--episodes", "1", "--scene",
                   str(TEAM))
    assert proc.returncode == 0 and "| scripted | carry | ideal | 1 | 100% |" in proc.stdout
    # two legged robots, as paper-real's: a model trained there may drive them
    _check_model_team("m.zip", "carry", "ideal", load_scene_file(TEAM))
    for other in ("trio", "fixed-pair"):  # three robots; two on fixed mounts
        with pytest.raises(ConfigError, match="trained on paper-real.*same shape"):
            _check_model_team("m.zip", "carry", "ideal", other)


def test_the_arm_ik_sees_the_fingers_where_they_are_and_transport_is_done():
    """The IK's kinematic model drops the finger joints: it keeps each finger where the scene
    starts it (open), not at the joint's zero, which the Menagerie finger's range leaves out
    and which would put its pads inside the bar, so that the IK pushed the hands off the
    grasp sites. With it, the scripted expert does the whole Transport with this team."""
    from coopmanip.policies.baselines import scripted_operator

    env = gym.make("coopmanip/Transport-v0", scene=str(TEAM), base_fidelity="ideal",
                   disable_env_checker=True)
    obs, _ = env.reset(seed=1)
    u = env.unwrapped
    ik = u.team.ik
    mujoco.mj_forward(ik.model, ik.configuration.data)
    for limit in ik._hand_limits.values():  # each hand against the object, from its start
        for g1, g2 in limit.reference.geom_id_pairs:
            dist = mujoco.mj_geomDistance(ik.model, ik.configuration.data, g1, g2, 0.05,
                                          np.zeros(6))
            assert dist > 0.01, (ik.model.geom(g1).name, dist)
    op = scripted_operator(env)
    phases, info = [], {}
    for _ in range(600):
        obs, _, terminated, truncated, info = env.step(op.action(obs))
        if not phases or phases[-1] != info["phase"]:
            phases.append(info["phase"])
        if terminated or truncated:
            break
    assert info["is_success"] and phases[-1] == "done"
    assert {"grasp", "lift", "carry", "lower", "release", "retreat"} <= set(phases)
    env.close()


def test_a_contact_grasp_starts_with_coupled_fingers_mirrored_and_holds():
    """grasp='contact' starts each hand's fingers on the bar's faces: the driven finger at its
    hold position and the coupled one where its equality puts it (mirrored), not at the same
    value, which is outside its range and let the bar fall."""
    env = gym.make("coopmanip/Teleop-v0", scene=str(TEAM), grasp="contact",
                   base_fidelity="ideal", disable_env_checker=True)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    m, d = u.model, u.data
    for r in ("r1", "r2"):
        left = d.qpos[m.joint(f"{r}/arm/left_finger").qposadr[0]]
        right = d.qpos[m.joint(f"{r}/arm/right_finger").qposadr[0]]
        assert 0.021 < left < 0.057 and right == pytest.approx(-left, abs=1e-9)
    for _ in range(40):  # 2 s, gripping
        obs, _, terminated, _, info = env.step({"mode": 0, "axes": np.zeros(6, np.float32),
                                                "grip": np.ones(2, np.int8)})
        assert not terminated, info["termination"]
    assert list(obs["grasped"]) == [1, 1]
    env.close()
