"""The command line, run as a real process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_harness import run_cli as _run

ROOT = Path(__file__).resolve().parents[1]


def test_render_scene_writes_a_png_of_the_team(tmp_path):
    out = tmp_path / "team.png"
    proc = _run("render-scene", "fixed-pair", str(out), "--width", "320", "--height", "240")
    if proc.returncode != 0 and "EGL" in proc.stderr:
        pytest.skip(f"no EGL on this machine: {proc.stderr[-200:]}")
    assert proc.returncode == 0, proc.stderr
    from PIL import Image

    img = np.asarray(Image.open(out))
    assert img.shape == (240, 320, 3)
    # not a blank frame: the orange bar and the robots make a varied picture
    assert img.std() > 10
    orange = (img[..., 0] > 150) & (img[..., 1] < 120) & (img[..., 2] < 80)
    assert orange.sum() > 50, "the object should be in view"


def test_render_scene_rejects_unknown_preset_with_exit_code_2(tmp_path):
    out = tmp_path / "x.png"
    proc = _run("render-scene", "paper-reel", str(out))
    assert proc.returncode == 2
    assert "paper-real" in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


def test_render_scene_rejects_a_non_png_output(tmp_path):
    proc = _run("render-scene", "fixed-pair", str(tmp_path / "x.jpg"))
    assert proc.returncode == 2 and ".png" in proc.stderr


def test_byo_example_runs(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "byo_robot.py")],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "mine/tcp at" in proc.stdout


def test_readme_ppo_example_trains_and_saves(tmp_path):
    pytest.importorskip("stable_baselines3")
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "train_ppo.py"), "--steps",
                           "512", "--out", str(tmp_path / "ppo")], capture_output=True,
                          text=True, timeout=600, cwd=tmp_path,
                          env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "ppo.zip").stat().st_size > 1000


def test_modes_prints_table_1_for_paper_real_and_any_scene():
    proc = _run("modes")
    assert proc.returncode == 0, proc.stderr
    rows = [ln for ln in proc.stdout.splitlines() if ln.startswith("| ") and "---" not in ln]
    assert len(rows) == 1 + 11  # header + Table 1's 11 modes
    assert "11 modes in 6 groups" in proc.stdout
    labels = [r.split("`")[1] for r in rows[1:]]
    assert labels[0] == "1 base r1" and labels[8] == "4 bimanual r1+r2"
    assert labels[10] == "6 bases r1+r2 about fixed object"
    trio = _run("modes", "--scene", "trio")
    assert trio.returncode == 0 and "24 modes" in trio.stdout
    bad = _run("modes", "--scene", "paper-reel")
    assert bad.returncode == 2 and "paper-real" in bad.stderr and "Traceback" not in bad.stderr


def test_replay_of_a_malformed_script_exits_2_as_a_process(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("scene: fixed-pair\nsteps:\n  - {duration: 1.0}\n"
                   "  - {duration: 1.0, mode: 4 bimanual r1+r2, axes: {yawn: 1}}\n")
    proc = _run("replay", str(bad), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "step 2" in proc.stderr and "'axes'" in proc.stderr
    assert "yawn" in proc.stderr and not (tmp_path / "out").exists()


def test_teleop_record_with_a_virtual_gamepad_then_replay_matches(tmp_path):
    events = tmp_path / "pad.yaml"
    events.write_text("end: 1.5\nevents:\n  - {time: 0.1, tap: [a]}\n  - {time: 0.2, tap: [a]}\n"
                      "  - {time: 0.3, tap: [a]}\n  - {time: 0.4, set: {righty: -0.8}}\n"
                      "  - {time: 1.0, set: {righty: 0.0, rightx: 0.5}}\n")
    rec = tmp_path / "session.yaml"
    proc = _run("teleop", "--device", "virtual", "--input", str(events), "--scene", "fixed-pair",
                "--localisation", "ground-truth", "--record", str(rec))
    assert proc.returncode == 0, proc.stderr
    assert "30 control steps" in proc.stdout and rec.exists()
    out = tmp_path / "out"
    proc = _run("replay", str(rec), "--out", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    from coopmanip.experiments.trajectory import max_difference, read_csv

    a = read_csv(tmp_path / "session_trajectory.csv")
    b = read_csv(out / "session_trajectory.csv")
    assert max_difference(a, b) <= 1e-9
    assert a.mode_label[-1] == "4 bimanual r1+r2" and np.ptp(a.object_pos[:, 2]) > 0.02


def test_teleop_keyboard_needs_the_viewer(tmp_path):
    proc = _run("teleop", "--device", "keyboard", "--headless")
    assert proc.returncode == 2 and "viewer" in proc.stderr and "Traceback" not in proc.stderr


def test_replay_scene_flag_supplies_a_missing_scene_and_wins_over_the_scripts(tmp_path):
    import json

    # the README's form: a script without a scene field, the scene on the command line
    script = tmp_path / "noscene.yaml"
    script.write_text("localisation: ground-truth\nsteps:\n"
                      "  - {duration: 0.5, mode: 1 arm r1, axes: {z: 1}, label: up}\n")
    proc = _run("replay", str(script), "--scene", "fixed-pair", "--out", str(tmp_path / "a"),
                "--quiet", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "a" / "noscene_metrics.json").read_text())
    assert doc["scene"] == "fixed-pair" and doc["simulated_s"] == pytest.approx(0.5)
    # without one anywhere: exit 2, naming both ways to give it, and nothing written
    proc = _run("replay", str(script), "--out", str(tmp_path / "b"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "'scene'" in proc.stderr and "--scene" in proc.stderr
    assert not (tmp_path / "b").exists()
    # a script that names its scene: --scene overrides it, and says so
    named = tmp_path / "named.yaml"
    named.write_text("scene: paper-sim\n" + script.read_text())
    proc = _run("replay", str(named), "--scene", "fixed-pair", "--out", str(tmp_path / "c"),
                "--quiet", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    assert "--scene wins" in proc.stdout and "paper-sim" in proc.stdout
    assert json.loads((tmp_path / "c" / "named_metrics.json").read_text())["scene"] == \
        "fixed-pair"


def test_teleop_session_written_as_a_dataset_replays_bit_for_bit(tmp_path):
    """A person's session (a virtual gamepad) with --dataset is a Minari dataset like record's:
    the recovered env, reset with the episode's seed and stepped with the recorded commands,
    gives back the recorded observations bit for bit."""
    import os

    pytest.importorskip("minari")
    events = tmp_path / "pad.yaml"
    events.write_text("end: 1.0\nevents:\n  - {time: 0.1, tap: [a]}\n  - {time: 0.2, tap: [a]}\n"
                      "  - {time: 0.3, set: {righty: -0.8, leftx: 0.6}}\n")
    proc = _run("teleop", "--device", "virtual", "--input", str(events), "--task", "transport",
                "--seed", "5", "--dataset", str(tmp_path / "ds"), "--format", "minari")
    assert proc.returncode == 0, proc.stderr
    did, path = proc.stdout.strip().splitlines()[-1].split()
    assert did == "coopmanip/transport/virtual-gait-v0" and "20 control steps" in proc.stdout
    from coopmanip.learning.datasets import load

    ds = load(path)
    ep = next(ds.iterate_episodes())
    assert len(ep.rewards) == 20
    modes = np.asarray(ep.actions["mode"])
    assert len(set(modes.tolist())) > 1  # the taps switched modes
    env = ds.recover_environment()
    try:
        seed = next(iter(ds.storage.get_episode_metadata([0])))["seed"]
        assert seed == 5
        obs, _ = env.reset(seed=seed)
        for t in range(20):
            for k, v in obs.items():
                assert np.array_equal(np.asarray(ep.observations[k][t]), v), (t, k)
            obs, *_ = env.step({"mode": modes[t], "axes": np.asarray(ep.actions["axes"][t]),
                                "grip": np.asarray(ep.actions["grip"][t])})
    finally:
        env.close()
    assert os.path.isdir(path)
    # a format the session cannot write is refused before the session starts
    bad = _run("teleop", "--device", "virtual", "--input", str(events), "--task", "transport",
               "--dataset", str(tmp_path / "ds2"), "--format", "rlds")
    assert bad.returncode == 2 and "rlds" in bad.stderr and "Traceback" not in bad.stderr


def test_render_modes_draws_one_panel_per_mode_group_with_the_start_translucent(tmp_path):
    """The paper's Figure 3: the CLI writes the grid; each panel's command moved the team; the
    translucent start is drawn over the pose after the command."""
    out = tmp_path / "modes.png"
    proc = _run("render-modes", str(out), "--scene", "paper-sim", "--width", "200",
                "--height", "150")
    if proc.returncode != 0 and "EGL" in proc.stderr:
        pytest.skip(f"no EGL on this machine: {proc.stderr[-200:]}")
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("group ")]
    assert [ln.split()[1] for ln in lines] == ["1", "2", "3", "4", "5", "6"], proc.stdout
    for ln in lines:  # every panel moved the team by 2 cm or more, and no episode ended
        cm = float(ln.split("moved up to ")[1].split(" cm")[0])
        assert cm >= 2.0 and "ended" not in ln, ln
    from PIL import Image

    img = np.asarray(Image.open(out))
    assert img.shape[0] > 2 * 150 and img.shape[1] > 3 * 200  # two rows of three panels
    # the overlay: the start pose drawn translucent changes the picture of the moved team
    import mujoco

    from coopmanip.envs.teleop_env import CoopManipEnv
    from coopmanip.render import offscreen_renderer, render_over

    env = CoopManipEnv(scene="fixed-pair", base_fidelity="ideal", localisation="ground-truth",
                       start="free")
    env.reset(seed=0)
    before = mujoco.MjData(env.model)
    before.qpos[:] = env.data.qpos
    mujoco.mj_forward(env.model, before)
    arm = [m.id for m in env.modes if m.group == 1 and m.arms][0]
    ee = env.model.site(env.layout.robots[0].ee_site).id
    for _ in range(60):
        env.step({"mode": arm, "axes": np.array([0, 0, 1, 0, 0, 0], np.float32),
                  "grip": np.zeros(2, np.int8)})
    assert np.linalg.norm(env.data.site_xpos[ee] - before.site_xpos[ee]) > 0.05
    with offscreen_renderer(env.model, 240, 320) as r:
        plain = render_over(r, env.model, env.data, before, "team", 0.0)
        over = render_over(r, env.model, env.data, before, "team", 0.3)
        same = render_over(r, env.model, before, before, "team", 0.3)
        start = render_over(r, env.model, before, before, "team", 0.0)
    changed = np.abs(over.astype(int) - plain.astype(int)).max(axis=2) > 8
    assert changed.sum() > 200, changed.sum()  # the start's arm shows through
    # drawn over itself the start changes little: the overlay is where the poses differ
    assert (np.abs(same.astype(int) - start.astype(int)).max(axis=2) > 8).sum() \
        < changed.sum() / 2
    from coopmanip.errors import ConfigError
    from coopmanip.render import render_modes

    with pytest.raises(ConfigError, match="render_modes.width"):
        render_modes("paper-sim", tmp_path / "x.png", width=2)


def test_version_and_python_m_coopmanip():
    import coopmanip

    proc = _run("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"coopmanip {coopmanip.__version__}"
    mod = subprocess.run([sys.executable, "-m", "coopmanip", "modes", "--scene", "fixed-pair"],
                         capture_output=True, text=True, timeout=120)
    assert mod.returncode == 0 and "manipulators" in mod.stdout


@pytest.mark.parametrize("scene", ["paper-real", "trio"])
def test_export_xml_writes_a_file_mujoco_loads_as_the_scene(tmp_path, scene):
    """The written MJCF compiles on its own into the scene's model (the same bodies, geoms,
    joints and actuators) and steps."""
    import mujoco

    from coopmanip.models.scene import build_scene

    out = tmp_path / "team.xml"
    proc = _run("export-xml", "--scene", scene, str(out))
    assert proc.returncode == 0, proc.stderr
    assert "python -m mujoco.viewer --mjcf" in proc.stdout
    m, ref = mujoco.MjModel.from_xml_path(str(out)), build_scene(scene)
    assert (m.nbody, m.ngeom, m.njnt, m.nu, m.neq) == (ref.nbody, ref.ngeom, ref.njnt, ref.nu,
                                                        ref.neq)
    assert np.allclose(m.body_mass, ref.body_mass) and m.opt.timestep == ref.opt.timestep
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos))


def test_export_xml_and_render_scene_name_a_missing_scene_or_a_bad_file(tmp_path):
    proc = _run("export-xml", str(tmp_path / "a.xml"))
    assert proc.returncode == 2 and "which scene" in proc.stderr
    proc = _run("export-xml", "fixed-pair", str(tmp_path / "a.txt"))
    assert proc.returncode == 2 and ".xml" in proc.stderr
    proc = _run("render-scene", "fixed-pair", str(tmp_path / "a.png"), "--scene", "trio")
    assert proc.returncode == 2 and "give the scene once" in proc.stderr


def test_one_name_per_option_with_the_old_spelling_kept():
    from coopmanip.cli import _build_parser

    p = _build_parser()
    for flag in ("--base-fidelity", "--fidelity"):
        assert p.parse_args(["replay", "fig9_sequence", flag, "ideal"]).fidelity == "ideal"
        assert p.parse_args(["teleop", flag, "gait"]).fidelity == "gait"
    helps = _run("eval", "--help").stdout
    assert "default: 50" in " ".join(helps.split())  # defaults shown in --help


def test_the_api_reference_builds_from_the_docstrings(tmp_path):
    """``python docs/build_api.py OUT``: a page per public module, with the classes and their
    methods' docstrings in it."""
    pytest.importorskip("pdoc")
    r = subprocess.run([sys.executable, str(ROOT / "docs" / "build_api.py"), str(tmp_path)],
                       capture_output=True, text=True, timeout=600,
                       env={**os.environ, "MUJOCO_GL": "egl"})
    assert r.returncode == 0, r.stderr[-2000:]
    page = (tmp_path / "coopmanip" / "envs" / "teleop_env.html").read_text()
    assert "CoopManipEnv" in page and "step_robots" in page
    for mod in ("markers", "distributed", "pettingzoo", "dm_env"):
        assert (tmp_path / "coopmanip" / f"{mod}.html").is_file(), mod
    assert (tmp_path / "index.html").is_file() and (tmp_path / "search.js").is_file()
