"""The examples a user starts from, each run as written (smaller where it has a size)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_gymnasium_loop_writes_an_mp4(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v3 as iio

    res = _load("gym_loop_video").main(steps=30, out=str(tmp_path / "carry.mp4"), width=160,
                                       height=120)
    frames = iio.imread(res["path"], plugin="pyav") if importlib.util.find_spec("av") else \
        iio.imread(res["path"])
    assert len(frames) == res["frames"] == res["steps"] + 1 == 31
    assert frames[0].shape[:2] == (120, 160) and frames[-1].std() > 1.0


def test_a_replay_from_python_reads_its_metrics_and_trajectory(tmp_path):
    res = _load("replay_from_python").main(str(tmp_path / "fig7"))
    assert res["passed"] and res["checks"] >= 3 and res["steps"] > 100
    assert res["lift"] > 0.0 and 0.0 < res["peak_force"] < 60.0
    assert {p.name for p in res["files"]} >= {"fig7_roll.yaml", "fig7_roll_metrics.json"}


def test_train_evaluate_and_plot_the_learning_curve(tmp_path):
    pytest.importorskip("stable_baselines3")
    res = _load("train_eval_plot").main(steps=2048, out=str(tmp_path / "run"), episodes=2,
                                        episode_steps=60)
    assert res["timesteps"] >= 2048 and 0.0 <= res["success"] <= 1.0
    assert res["plot"].read_bytes()[:4] == b"\x89PNG"
