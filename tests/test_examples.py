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


def test_a_menagerie_style_team_grasps_walks_and_carries():
    """Two Go2-like quadrupeds with ViperX-like arms, each composed from a base file and an
    arm file in Menagerie's naming (motors not named like their joints, a gripper that closes
    at the low end of its range): the grippers close on the bar's faces, and the group-5
    formation walks it to the Carry goal on the gait derived from the quadruped's model."""
    from coopmanip.models.config import load_scene_file

    res = _load("menagerie_team").main(seed=0)
    g, c = res["grasp"], res["carry"]
    assert sorted(g["events"]) == [("r1", "attached"), ("r2", "attached")]
    assert g["grasped"] == [True, True]
    width = load_scene_file(EXAMPLES / "menagerie_style" / "team.yaml").object.width
    for r, (opened, closed) in g["open_closed"].items():
        assert (opened, closed) == (0.057, 0.021)  # the range's high end opens it
        # held between closed and open, the pads (12.5 mm inside each finger) on the faces
        assert closed < g["gripper_ctrl"][r] < opened
        left, right = g["fingers"][r]
        assert left == pytest.approx(-right, abs=1e-4)
        assert 2 * (left - 0.0125) == pytest.approx(width, abs=1.5e-3)
    assert c["success"] and not c["termination"] and c["mode"].startswith("5 bases")
    assert min(c["walked_m"]) > 0.8 and c["peak_internal_force_N"] < 60.0
    assert c["lowest_trunk_m"] > 0.2
    gait = c["gait"]  # derived from the Go2-like model: 0.426 m legs, 45.4 N m knees
    assert gait.step_height == pytest.approx(0.0726, abs=1e-3)
    assert gait.max_step == pytest.approx((0.1278, 0.0852), abs=1e-3)
    assert 250.0 < gait.fz_max < 300.0
