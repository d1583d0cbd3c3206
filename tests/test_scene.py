"""The scene builder: every preset and part compiles, names are prefixed, the start is sane."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

import coopmanip
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.models.config import (
    PRESETS,
    CustomRobot,
    ObjectConfig,
    RobotConfig,
    SceneConfig,
    scene_preset,
)
from coopmanip.models.robots import ARMS, BASES, arm_spec, base_spec
from coopmanip.models.scene import build_scene, reset_to_start, scene_layout
from coopmanip.render import hold_pose

PKG = Path(coopmanip.__file__).parent


def _names(model: mujoco.MjModel, objtype: mujoco.mjtObj, count: int) -> list[str]:
    return [mujoco.mj_id2name(model, objtype, i) or "" for i in range(count)]


@pytest.fixture(scope="module", params=sorted(PRESETS))
def preset(request):
    name = request.param
    return name, build_scene(name)


def test_every_preset_compiles_with_unique_prefixed_names(preset):
    name, model = preset
    cfg = scene_preset(name)
    prefixes = tuple(f"{r.name}/" for r in cfg.robots)
    for objtype, count in (
        (mujoco.mjtObj.mjOBJ_BODY, model.nbody),
        (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu),
        (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
    ):
        names = [n for n in _names(model, objtype, count) if n]
        assert len(names) == len(set(names)), f"{name}: duplicate {objtype} names"
    # every actuator and joint belongs to a robot or the object
    for n in _names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu):
        assert n.startswith(prefixes), n
    for n in _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt):
        assert n.startswith((*prefixes, "object/")), n
    layout = scene_layout(cfg)
    for rl in layout.robots:
        model.site(rl.ee_site)
        model.body(rl.base_body)
        for j in (*rl.arm_joints, *rl.leg_joints, *rl.base_joints):
            model.joint(j)
        for a in (*rl.arm_actuators, *rl.leg_actuators, *rl.base_actuators):
            model.actuator(a)
    assert model.opt.timestep == pytest.approx(cfg.timestep)


def test_grasped_start_puts_each_ee_on_its_grasp_site(preset):
    name, model = preset
    layout = scene_layout(name)
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    for i, rl in enumerate(layout.robots):
        ee = data.site_xpos[model.site(rl.ee_site).id]
        gs = data.site_xpos[model.site(layout.grasp_sites[i]).id]
        assert np.linalg.norm(ee - gs) < 0.01, (name, rl.name, ee, gs)
        # the weld between robot i and grasp site i is on; every other pairing is off
        for k, wname in enumerate(layout.welds[i]):
            assert bool(model.eq_active0[model.equality(wname).id]) == (k == i)


def test_grasped_start_holds_the_object_for_one_second(preset):
    name, model = preset
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    z0 = data.body("object").xpos[2]
    for _ in range(int(1.0 / model.opt.timestep)):
        hold_pose(model, data, name)
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos))
    assert abs(data.body("object").xpos[2] - z0) < 0.03


def test_free_start_rests_the_object_on_its_stand():
    cfg = dataclasses.replace(scene_preset("fixed-pair"), start="free")
    model = build_scene(cfg)
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    layout = scene_layout(cfg)
    assert layout.stand_body == "stand"
    assert not any(model.eq_active0[model.equality(w).id] for row in layout.welds for w in row)
    z0 = data.body("object").xpos[2]
    for _ in range(int(1.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    # it settles on the stand: it neither falls to the floor nor floats
    assert abs(data.body("object").xpos[2] - z0) < 0.005
    assert z0 > 0.2


@pytest.mark.parametrize("base", sorted(BASES))
def test_every_base_with_every_arm_compiles(base):
    for arm in sorted(ARMS):
        cfg = SceneConfig((RobotConfig("r1", base, arm),), start="free")
        model = build_scene(cfg)
        assert model.nu >= len(arm_spec(arm).joints)


def test_wheeled_base_masses_match_specs():
    for name in ("husky", "dingo_o"):
        spec = base_spec(name)
        cfg = SceneConfig((RobotConfig("r1", name, "vx300s"),), start="free")
        model = build_scene(cfg)
        arm_root = model.body("r1/arm/base_link").id
        total = sum(
            model.body_mass[b]
            for b in range(model.nbody)
            if model.body_rootid[b] == model.body("r1/base").id
            and not _descends(model, b, arm_root)
        )
        lo, hi = spec.mass_range
        assert 0.9 * lo <= total <= 1.1 * hi, (name, total)


def _descends(model: mujoco.MjModel, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = int(model.body_parentid[body])
    return False


def test_husky_geometry_matches_specs():
    model = build_scene(SceneConfig((RobotConfig("r1", "husky", "vx300s"),), start="free"))
    fl = model.body("r1/front_left_wheel_link").pos
    rr = model.body("r1/rear_right_wheel_link").pos
    assert fl[0] - rr[0] == pytest.approx(0.51, abs=0.02)  # wheelbase
    assert fl[1] - rr[1] == pytest.approx(0.55, abs=0.03)  # track
    radius = model.geom("r1/front_left_wheel").size[0]
    assert 2 * radius == pytest.approx(0.33, abs=0.005)


def test_planar_bases_start_where_the_config_puts_them():
    robots = (
        RobotConfig("r1", "dingo_o", "vx300s", pos=(0.4, -1.2), yaw=0.7),
        RobotConfig("r2", "a1", "coop6", pos=(-1.0, 0.5), yaw=-2.0),
    )
    cfg = SceneConfig(robots, start="free", base_fidelity="ideal")
    model = build_scene(cfg)
    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)  # qpos0 alone must already place them
    mujoco.mj_forward(model, data)
    for r in robots:
        rl = scene_layout(cfg).robot(r.name)
        assert rl.planar
        xpos = data.body(rl.base_body).xpos
        assert xpos[:2] == pytest.approx(r.pos, abs=1e-9)
        mat = data.body(rl.base_body).xmat.reshape(3, 3)
        assert math.atan2(mat[1, 0], mat[0, 0]) == pytest.approx(r.yaw, abs=1e-9)
        # joint values read as the world pose, and the slides move along world axes
        for j, v in zip(rl.base_joints, (*r.pos, r.yaw)):
            assert data.qpos[model.joint(j).qposadr[0]] == pytest.approx(v)
        data.qpos[model.joint(rl.base_joints[0]).qposadr[0]] += 0.3
        mujoco.mj_kinematics(model, data)
        assert data.body(rl.base_body).xpos[:2] == pytest.approx(
            (r.pos[0] + 0.3, r.pos[1]), abs=1e-9
        )


def test_ideal_fidelity_freezes_legs_in_their_standing_pose():
    gait = build_scene(SceneConfig((RobotConfig("r1", "a1", "coop6"),), start="free"))
    ideal = build_scene(
        SceneConfig((RobotConfig("r1", "a1", "coop6"),), start="free", base_fidelity="ideal")
    )
    assert gait.nu - ideal.nu == 12 - 3  # 12 leg motors out, 3 planar velocity servos in
    dg, di = mujoco.MjData(gait), mujoco.MjData(ideal)
    reset_to_start(gait, dg)
    reset_to_start(ideal, di)
    # the feet are where the standing pose puts them, relative to the trunk
    for foot in BASES["a1"].feet:
        pg = dg.geom(f"r1/{foot}").xpos - dg.body("r1/trunk").xpos
        pi = di.geom(f"r1/{foot}").xpos - di.body("r1/trunk").xpos
        assert pg == pytest.approx(pi, abs=1e-6)


def test_object_config_sets_size_and_mass():
    cfg = dataclasses.replace(scene_preset("fixed-pair"),
                              object=ObjectConfig(length=0.7, mass=2.5), start="free")
    model = build_scene(cfg)
    body = model.body("object")
    assert body.mass[0] == pytest.approx(2.5)
    g = model.geom("object/geom")
    assert 2 * g.size[0] == pytest.approx(0.7)
    s0 = model.site("object/grasp_0").pos
    s1 = model.site("object/grasp_1").pos
    assert np.linalg.norm(s1 - s0) == pytest.approx(0.7 - 2 * 0.03)


def test_unknown_names_raise_typed_errors_listing_the_valid_ones():
    with pytest.raises(UnknownNameError, match="paper-real"):
        scene_preset("paper-reel")
    with pytest.raises(UnknownNameError, match="aliengo"):
        RobotConfig("r1", base="spot")
    with pytest.raises(UnknownNameError, match="vx300s"):
        RobotConfig("r1", arm="ur5")
    with pytest.raises(UnknownNameError, match="ideal"):
        SceneConfig((RobotConfig("r1"),), base_fidelity="perfect")
    with pytest.raises(ConfigError, match="1 to 6"):
        SceneConfig(tuple(RobotConfig(f"r{i}") for i in range(7)))
    with pytest.raises(ConfigError, match="unique"):
        SceneConfig((RobotConfig("r1"), RobotConfig("r1")))
    with pytest.raises(ConfigError, match="disc"):
        SceneConfig(tuple(RobotConfig(f"r{i}") for i in range(3)))
    with pytest.raises(ConfigError, match="mass"):
        ObjectConfig(mass=-1.0)
    with pytest.raises(ConfigError):
        build_scene(42)  # type: ignore[arg-type]


def test_six_robot_scene_of_mixed_kinds_builds():
    kinds = [("a1", "coop6"), ("aliengo", "vx300s"), ("husky", "gen3"),
             ("dingo_o", "vx300s"), ("pedestal", "vx300s"), ("a1", "coop6")]
    robots = []
    for i, (b, a) in enumerate(kinds):
        ang = 2 * math.pi * i / 6
        robots.append(RobotConfig(f"r{i + 1}", b, a, pos=(1.6 * math.cos(ang), 1.6 * math.sin(ang)),
                                  yaw=ang + math.pi))
    cfg = SceneConfig(tuple(robots), object=ObjectConfig(shape="disc", length=1.0), start="free")
    model = build_scene(cfg)
    assert len([model.site(f"object/grasp_{k}") for k in range(6)]) == 6
    assert model.neq >= 36  # one weld per EE and grasp site


def test_custom_robot_loads_our_own_file_through_the_byo_path():
    arm = arm_spec("vx300s")
    custom = CustomRobot(
        path=arm.path,
        base_body=arm.root_body,
        ee_site=arm.ee_site,
        arm_joints=arm.joints,
        home=arm.home,
        gripper_actuator=arm.gripper_actuator,
        kind="fixed",
    )
    cfg = SceneConfig((RobotConfig("mine", custom=custom, pos=(-0.6, 0.0)),), start="free")
    model = build_scene(cfg)
    model.site("mine/tcp")
    model.actuator("mine/shoulder")
    with pytest.raises(UnknownNameError, match="tcp"):
        build_scene(SceneConfig((RobotConfig(
            "mine", custom=dataclasses.replace(custom, ee_site="nope")),), start="free"))
    with pytest.raises(ConfigError, match="does not exist"):
        build_scene(SceneConfig((RobotConfig(
            "mine", custom=dataclasses.replace(custom, path="/no/such.xml")),), start="free"))


def test_no_literal_index_slices_into_mujoco_state_in_the_package():
    pattern = re.compile(r"\b(qpos|qvel|qacc|ctrl|qfrc_\w+|act|xpos|xquat)\[\s*-?\d+\s*[:\],]")
    offenders = []
    for path in PKG.rglob("*.py"):
        for lineno, line in enumerate(path.read_text().splitlines(), 1):
            if pattern.search(line):
                offenders.append(f"{path.relative_to(PKG)}:{lineno}: {line.strip()}")
    assert not offenders, "\n".join(offenders)
