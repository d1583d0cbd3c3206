"""Uneven ground: the rough height field and the slope, and the team carrying on them.

Real physics: the ground is the scene's collision geometry, the gait walks on it and the
formation is held against the simulator's poses (``benchmarks/terrain.py`` is the long
version: 20 episodes each).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from coopmanip.controllers.bases import LeggedDriver
from coopmanip.envs.teleop_env import CoopManipEnv
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.models.config import TerrainConfig, scene_preset
from coopmanip.models.scene import build_scene, ground_height

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import terrain as terrain_bench  # noqa: E402


def _ray_down(model, data, x, y):
    """The height of the first thing under (x, y) along -z, from 2 m up (the ground)."""
    mujoco.mj_forward(model, data)
    gid = np.array([-1], dtype=np.int32)
    dist = mujoco.mj_ray(model, data, np.array([x, y, 2.0]), np.array([0.0, 0.0, -1.0]),
                         None, 1, -1, gid)
    return 2.0 - dist, model.geom(int(gid[0])).name


@pytest.mark.parametrize("kind", ["rough", "slope"])
def test_the_ground_is_where_ground_height_says(kind):
    t = TerrainConfig(kind)
    cfg = scene_preset("paper-real")
    import dataclasses

    model = build_scene(dataclasses.replace(cfg, terrain=t))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for x, y in rng.uniform(-4.0, 4.0, (40, 2)):
        if abs(y) < 0.4 and abs(x) < 1.2:  # the robots and the stand stand there
            continue
        z, name = _ray_down(model, data, x, y)
        assert name in ("rough_ground", "slope", "floor")
        assert z == pytest.approx(ground_height(t, x, y), abs=2e-3), (x, y, name)
    if kind == "slope":
        assert ground_height(t, 3.2, 0.0) == pytest.approx(2.0 * math.tan(math.radians(5.0)))
    else:
        hs = [ground_height(t, x, y) for x, y in rng.uniform(-4.0, 4.0, (400, 2))]
        assert -0.02 <= min(hs) < -0.015 and -0.005 < max(hs) <= 0.0


def test_the_terrain_option():
    env = CoopManipEnv(scene="paper-real", terrain="slope")
    assert env.cfg.terrain.kind == "slope"
    assert all(d.controller.config.terrain_adapt for d in env.drivers
               if isinstance(d, LeggedDriver))
    env.close()
    env = CoopManipEnv(scene="paper-real")
    assert env.cfg.terrain.kind == "flat"
    assert not any(d.controller.config.terrain_adapt for d in env.drivers
                   if isinstance(d, LeggedDriver))
    env.close()
    with pytest.raises(UnknownNameError, match="rough"):
        CoopManipEnv(terrain="gravel")
    with pytest.raises(ConfigError, match="TerrainConfig"):
        CoopManipEnv(terrain=5)
    with pytest.raises(ConfigError, match="slope_deg"):
        TerrainConfig("slope", slope_deg=45.0)
    # planar bases hold their height: refused, saying what is allowed
    with pytest.raises(ConfigError, match="planar joints at a fixed height"):
        CoopManipEnv(scene="paper-real", base_fidelity="ideal", terrain="rough")
    with pytest.raises(ConfigError, match="r2"):
        CoopManipEnv(scene="paper-sim", terrain="slope")


@pytest.mark.parametrize("kind", ["rough", "slope"])
def test_group5_carries_the_object_over_uneven_ground(kind):
    c = terrain_bench.case(TerrainConfig(kind), episodes=2, seconds=10.0)
    assert c["falls"] == 0 and c["drops"] == 0 and not c["other_ends"], c
    assert c["formation_rms_m"] <= terrain_bench.TARGET_RMS_M
    if kind == "slope":  # the team did walk up the slope
        assert c["climb_m_max"] > 0.05


def test_the_gait_fits_the_slope_it_stands_on():
    env = CoopManipEnv(scene="paper-real", terrain=TerrainConfig("slope", slope_deg=5.0),
                       localisation={"volume": terrain_bench.VOLUME})
    env.reset(seed=0)
    g5 = max((m for m in env.modes if m.group == 5), key=lambda m: len(m.bases)).id
    grip = np.ones(2, np.int8)
    for _ in range(200):  # 10 s forward: r2 walks backwards up the slope
        env.step({"mode": g5, "axes": np.array([1.0, 0, 0, 0, 0, 0], np.float32),
                  "grip": grip})
    r2 = next(d for d in env.drivers if d.robot == "r2").controller
    gx, gy = r2._plane[3], r2._plane[4]
    env.close()
    assert gx == pytest.approx(math.tan(math.radians(5.0)), abs=0.03)
    assert abs(gy) < 0.03


def test_the_feet_contact_sensors_carry_the_robots_weight():
    env = CoopManipEnv(scene="paper-real", terrain="rough")
    env.reset(seed=0)
    for _ in range(20):  # 1 s standing
        env.step({"mode": 0, "axes": np.zeros(6, np.float32), "grip": np.ones(2, np.int8)})
    m, d = env.model, env.data
    for drv in env.drivers:
        c = drv.controller
        load = sum(float(d.sensordata[a]) for a in c._touch_adr)
        root = m.body(drv.layout.base_body).id
        weight = float(m.body_subtreemass[root]) * 9.81
        # the feet carry the robot and its share of the held object (4 kg bar, 2 robots)
        assert weight < load < weight + 25.0, (drv.robot, load, weight)
    env.close()


def test_on_uneven_ground_a_foot_joins_the_stance_only_once_it_touches():
    env = CoopManipEnv(scene="paper-real", terrain="rough",
                       localisation={"volume": terrain_bench.VOLUME})
    env.reset(seed=1)
    ctrls = [d.controller for d in env.drivers if isinstance(d, LeggedDriver)]
    cls = type(ctrls[0])
    orig = cls._touch_adjust
    seen = {"late": 0, "stance_in_air": 0}

    def adjust(self, sched, phases, touch):
        out = orig(self, sched, phases, touch)
        duty = self.config.duty
        for i in range(4):
            seen["late"] += sched[i] and not out[i]
            # a foot put down at the start of its stance is on the ground (its sensor)
            if out[i] and not self._stance[i] and phases[i] < self.config.late_window * duty:
                seen["stance_in_air"] += not touch[i]
        return out

    g5 = max((m for m in env.modes if m.group == 5), key=lambda m: len(m.bases)).id
    cls._touch_adjust = adjust
    try:
        for _ in range(100):  # 5 s forward over the bumps
            _, _, term, _, info = env.step(
                {"mode": g5, "axes": np.array([0.8, 0, 0, 0, 0, 0], np.float32),
                 "grip": np.ones(2, np.int8)})
            assert not term, info["termination"]
    finally:
        cls._touch_adjust = orig
        env.close()
    assert seen["late"] > 0  # feet do arrive after the schedule on bumps, and wait
    assert seen["stance_in_air"] == 0
