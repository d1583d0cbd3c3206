"""The command line, run as a real process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), OPENBLAS_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "coopmanip.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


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
