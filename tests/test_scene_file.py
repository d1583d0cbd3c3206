"""Scene files: a YAML file wherever a preset name is taken (gym.make, the CLI, scripts)."""

from __future__ import annotations

import math
import shutil

import gymnasium as gym
import numpy as np
import pytest
from cli_harness import run_cli

import coopmanip  # noqa: F401 - registers the envs
from coopmanip.errors import ConfigError
from coopmanip.models.config import PRESETS, load_scene_file, scene_preset
from coopmanip.models.robots import arm_spec
from coopmanip.models.scene import build_scene

PAPER_REAL = f"""
name: paper-real
robots:
  - {{name: r1, base: a1, arm: coop6, pos: [-0.72, 0.0], yaw: 0.0}}
  - {{name: r2, base: aliengo, arm: vx300s, pos: [0.82, 0.0], yaw: {math.pi!r}}}
"""


def test_a_file_with_the_presets_fields_is_the_preset(tmp_path):
    """The same fields as the preset give the same config and, compiled, the same model."""
    f = tmp_path / "team.yaml"
    f.write_text(PAPER_REAL)
    cfg = scene_preset(str(f))
    assert cfg == PRESETS["paper-real"]
    a, b = build_scene(cfg), build_scene("paper-real")
    assert (a.nbody, a.ngeom, a.nu, a.neq) == (b.nbody, b.ngeom, b.nu, b.neq)
    assert np.array_equal(a.body_mass, b.body_mass) and np.array_equal(a.qpos0, b.qpos0)


def test_gym_make_the_cli_and_a_custom_robot_path_take_a_scene_file(tmp_path):
    # a bring-your-own arm from a file beside the scene file, named relative to it
    shutil.copytree(arm_spec("vx300s").path.parent, tmp_path / "arm")
    rel = (tmp_path / "arm" / arm_spec("vx300s").path.name).relative_to(tmp_path)
    joints = "[waist, shoulder, elbow, forearm_roll, wrist_angle, wrist_rotate]"
    f = tmp_path / "mine.yaml"
    f.write_text(f"""
start: free
robots:
  - name: mine
    pos: [-0.82, 0.0]
    custom: {{path: {rel}, base_body: base_link, ee_site: tcp, arm_joints: {joints},
              home: {list(arm_spec("vx300s").home)}, gripper_actuator: gripper}}
  - {{name: r2, base: pedestal, arm: vx300s, pos: [0.82, 0.0], yaw: 3.14159}}
object: {{shape: bar, mass: 0.4}}
""")
    cfg = load_scene_file(f)
    assert cfg.name == "mine" and cfg.robots[0].custom.path == str(tmp_path / rel)
    env = gym.make("coopmanip/Teleop-v0", scene=str(f), disable_env_checker=True)
    obs, _ = env.reset(seed=0)
    assert env.unwrapped.cfg.object.mass == 0.4 and np.all(np.isfinite(obs["ee_pos"]))
    env.close()
    proc = run_cli("modes", "--scene", str(f))
    assert proc.returncode == 0 and "scene mine: n = 2 manipulators" in proc.stdout


def test_a_bad_scene_file_names_what_is_wrong(tmp_path):
    f = tmp_path / "bad.yaml"
    with pytest.raises(ConfigError, match="does not exist"):
        scene_preset(str(f))
    f.write_text("robots: [{name: r1, bse: a1}]")
    with pytest.raises(ConfigError, match=r"robots\[0\]: unknown field\(s\) \['bse'\]"):
        scene_preset(str(f))
    f.write_text("robots: []")
    with pytest.raises(ConfigError, match="one or more robots"):
        scene_preset(str(f))
    f.write_text("robots: [{name: r1}]\ncolour: red")
    with pytest.raises(ConfigError, match="unknown field.*colour.*allowed"):
        scene_preset(str(f))
    f.write_text("robots: [{name: r1\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        scene_preset(str(f))
    proc = run_cli("modes", "--scene", str(tmp_path / "none.yaml"))
    assert proc.returncode == 2 and "does not exist" in proc.stderr


def test_a_robot_whose_actuators_are_not_named_after_its_joints_is_mapped(tmp_path):
    """A copy of our arm file with every actuator renamed (``<joint>_act``), as Menagerie
    files name them: without a map the joint's missing actuator is named; with the map from
    a scene file, an arm-only command moves the hand up as with the original file."""
    import re

    src = arm_spec("vx300s").path
    shutil.copytree(src.parent, tmp_path / "arm")
    xml = tmp_path / "arm" / src.name
    joints = ["waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate"]
    text = xml.read_text()
    for j in joints:  # the actuators' names only (their joint= attributes stay)
        text, n = re.subn(rf'(<position[^>]*name="){j}"', rf'\g<1>{j}_act"', text)
        assert n == 1, j
    xml.write_text(text)
    rel = xml.relative_to(tmp_path)
    common = (f"start: free\nrobots:\n  - name: mine\n    pos: [-0.82, 0.0]\n"
              f"    custom:\n      path: {rel}\n      base_body: base_link\n      ee_site: tcp\n"
              f"      arm_joints: [{', '.join(joints)}]\n"
              f"      home: {list(arm_spec('vx300s').home)}\n      gripper_actuator: gripper\n")
    other = "  - {name: r2, base: pedestal, arm: vx300s, pos: [0.82, 0.0], yaw: 3.14159}\n"
    bare, mapped = tmp_path / "bare.yaml", tmp_path / "mapped.yaml"
    bare.write_text(common + other)
    mapped.write_text(common + "      actuators: {" + ", ".join(f"{j}: {j}_act" for j in joints)
                      + "}\n" + other)
    with pytest.raises(ConfigError, match="'waist' needs an actuator named 'waist'.*actuators"):
        build_scene(scene_preset(str(bare)))
    env = gym.make("coopmanip/Teleop-v0", scene=str(mapped), disable_env_checker=True)
    obs0, _ = env.reset(seed=0)
    u = env.unwrapped
    mode = [m.id for m in u.modes if m.label == "1 arm mine"][0]
    for _ in range(20):  # 1 s of full stick up at 0.1 m/s
        obs, *_ = env.step({"mode": mode, "axes": np.array([0, 0, 1.0, 0, 0, 0], np.float32),
                            "grip": np.zeros(2, np.int8)})
    rise = obs["ee_pos"][0, 2] - obs0["ee_pos"][0, 2]
    assert 0.07 < rise < 0.11, rise
    assert abs(obs["ee_pos"][1, 2] - obs0["ee_pos"][1, 2]) < 0.005
    env.close()
    from coopmanip.models.config import CustomRobot

    with pytest.raises(ConfigError, match="not in arm_joints or leg_joints"):
        CustomRobot(path=xml, base_body="base_link", ee_site="tcp", arm_joints=("waist",),
                    actuators={"elbow": "elbow_act"})
