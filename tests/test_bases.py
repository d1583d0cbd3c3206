"""Wheeled and planar base drivers track their twist on real physics."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from coopmanip.controllers.bases import PlanarDriver, SkidSteerDriver, make_driver
from coopmanip.errors import InvalidState
from coopmanip.models.config import RobotConfig, SceneConfig
from coopmanip.models.scene import build_scene, reset_to_start, scene_layout


def _drive(cfg: SceneConfig, twist, seconds: float = 3.0, settle: float = 1.5):
    model = build_scene(cfg)
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    layout = scene_layout(cfg)
    drivers = [make_driver(model, r, rc.base) for r, rc in zip(layout.robots, cfg.robots)]
    for d in drivers:
        d.reset(data)
        d.set_twist(np.array(twist, dtype=float))
    meas = []
    for k in range(int(seconds / model.opt.timestep)):
        for d in drivers:
            d.apply(data)
        mujoco.mj_step(model, data)
        if k * model.opt.timestep > settle:
            meas.append([d.measured_twist(data) for d in drivers])
    return drivers, np.array(meas).mean(axis=0), model, data


@pytest.fixture(scope="module")
def husky_scene():
    # a far-away pedestal puts the free object (between the two EEs) out of the Husky's way
    return SceneConfig((RobotConfig("r1", "husky", "gen3"),
                        RobotConfig("r2", "pedestal", "vx300s", pos=(6.0, 0.0))), start="free")


def test_skid_steer_tracks_forward_speed(husky_scene):
    drivers, mean, *_ = _drive(husky_scene, (0.5, 0.0, 0.0))
    assert isinstance(drivers[0], SkidSteerDriver)
    assert mean[0][0] == pytest.approx(0.5, abs=0.025)
    assert abs(mean[0][2]) < 0.02


def test_skid_steer_turns_in_place_on_real_wheel_contacts(husky_scene):
    _, mean, *_ = _drive(husky_scene, (0.0, 0.0, 0.4), seconds=4.0, settle=2.0)
    assert mean[0][2] == pytest.approx(0.4, rel=0.1)
    assert abs(mean[0][0]) < 0.05


def test_skid_steer_refuses_a_lateral_command_and_says_so(husky_scene):
    drivers, mean, *_ = _drive(husky_scene, (0.0, 0.2, 0.0), seconds=1.5, settle=0.5)
    assert "cannot move sideways" in drivers[0].note
    assert drivers[0].twist[1] == 0.0
    assert abs(mean[0][1]) < 0.02


@pytest.mark.parametrize("base,fidelity", [("dingo_o", "gait"), ("a1", "ideal")])
def test_planar_bases_track_the_twist_exactly(base, fidelity):
    cfg = SceneConfig((RobotConfig("r1", base, "vx300s" if base == "dingo_o" else "coop6",
                                   yaw=0.6),
                       RobotConfig("r2", "pedestal", "vx300s", pos=(6.0, 0.0))),
                      start="free", base_fidelity=fidelity)
    drivers, mean, model, data = _drive(cfg, (0.3, 0.15, 0.4), seconds=2.0, settle=0.5)
    assert isinstance(drivers[0], PlanarDriver)
    assert mean[0] == pytest.approx([0.3, 0.15, 0.4], abs=0.01)


def test_bad_twist_is_a_typed_error(husky_scene):
    model = build_scene(husky_scene)
    d = make_driver(model, scene_layout(husky_scene).robots[0], "husky")
    with pytest.raises(InvalidState, match="twist"):
        d.set_twist(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(InvalidState, match="twist"):
        d.set_twist(np.zeros(2))
