"""Formation commands the followers can follow: group 5 at full stick on every axis.

The leader's command is scaled so that every follower's feed-forward twist stays within the
rate limits (a follower 1.5 m from the leader must side-step at 1.5 times the turn rate); the
checks read the bases' true poses from the physics."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from coopmanip.envs.session import Session
from coopmanip.envs.teleop_env import coop_env

HALL = {"volume": ((-8.0, 8.0), (-8.0, 8.0), (0.0, 2.5))}  # nothing leaves the tracker


def _true_planar(e, name: str) -> tuple[float, float, float]:
    rl = next(r for r in e.layout.robots if r.name == name)
    bid = mujoco.mj_name2id(e.model, mujoco.mjtObj.mjOBJ_BODY, rl.base_body)
    p, R = e.data.xpos[bid], e.data.xmat[bid].reshape(3, 3)
    return float(p[0]), float(p[1]), math.atan2(R[1, 0], R[0, 0])


def _relative(a, b) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, b[2] - a[2]])


@pytest.mark.parametrize("group", [5, 6])
@pytest.mark.parametrize("scene", ["paper-real", "paper-sim"])
def test_groups_5_and_6_hold_the_formation_at_full_stick(scene, group):
    """Groups 5 (the bases with the object) and 6 (the bases about the fixed object) at full
    stick: 10 s forward, 10 s turning, 10 s random; the bases' relative pose (ground truth)
    stays within 3 cm / 2 deg RMS, 6 cm at most, with no fall, drop or force limit."""
    env = Session(scene=scene, base_fidelity="gait", task="teleop", localisation=HALL,
                  seed=0).make_env()
    try:
        e = coop_env(env)
        mode = next(i for i, m in enumerate(e.modes)
                    if m.group == group and len(m.bases) == 2)
        leader, follower = e.modes[mode].bases
        env.reset(seed=0, options={"mode": mode})
        r0 = _relative(_true_planar(e, leader), _true_planar(e, follower))
        rng = np.random.default_rng(0)
        grip = np.ones(e.n_robots, np.int8)
        errors, notes = [], []
        for phase in ("forward", "turn", "random"):
            for k in range(200):  # 10 s each
                axes = np.zeros(6, np.float32)
                if phase == "forward":
                    axes[0] = 1.0
                elif phase == "turn":
                    axes[5] = 1.0
                else:
                    if k % 10 == 0:
                        stick = rng.uniform(-1.0, 1.0, 6).astype(np.float32)
                    axes = stick
                _, _, term, trunc, info = env.step({"mode": mode, "axes": axes, "grip": grip})
                assert not term, info["termination"]  # no fall, drop or force limit
                notes += [n for n in info["notes"] if n.startswith("formation command")]
                d = _relative(_true_planar(e, leader), _true_planar(e, follower)) - r0
                errors.append((math.hypot(d[0], d[1]), abs(math.remainder(d[2], 2 * math.pi))))
        err = np.array(errors)
        assert np.sqrt(np.mean(err[:, 0] ** 2)) <= 0.03
        assert math.degrees(np.sqrt(np.mean(err[:, 1] ** 2))) <= 2.0
        assert err[:, 0].max() <= 0.06
        # full yaw stick was scaled, and the note says by how much and why
        assert any("would need" in n and "sideways" in n for n in notes)
    finally:
        env.close()


def _fence_run(limits):
    from coopmanip.envs.teleop_env import CoopManipEnv

    env = CoopManipEnv(scene="paper-real", base_fidelity="gait", limits=limits)
    try:
        e = coop_env(env)
        mode = next(i for i, m in enumerate(e.modes) if m.group == 5 and len(m.bases) == 2)
        env.reset(seed=0, options={"mode": mode})
        volume = e.team.localiser.config.volume
        xs, notes, term = [], [], ""
        for _ in range(300):  # 15 s at full forward stick: the team walks 4.5 m at 0.3 m/s
            axes = np.array([1.0, 0, 0, 0, 0, 0], np.float32)
            _, _, terminated, _, info = env.step({"mode": mode, "axes": axes,
                                                  "grip": np.ones(2, np.int8)})
            xs.append(max(_true_planar(e, n)[0] for n in ("r1", "r2")))
            notes += info["notes"]
            if terminated:
                term = info["termination"]
                break
        return volume, xs, notes, term
    finally:
        env.close()


def test_the_tracking_fence_stops_the_team_inside_the_capture_volume():
    from coopmanip.envs.tasks import Limits
    from coopmanip.errors import ConfigError

    volume, xs, notes, term = _fence_run(Limits())
    edge = volume[0][1]
    assert term == "" and len(xs) == 300  # no tracking loss at full stick
    assert max(xs) <= edge - Limits().fence_margin + 0.05  # true trunk origins, from physics
    assert xs[-1] >= edge - Limits().fence_margin - 0.1  # it got there, and stopped there
    assert any("tracking fence" in n for n in notes)
    # with the fence off, the same stick walks the team out of the volume
    _, xs_off, _, term_off = _fence_run(Limits(fence_margin=None))
    assert term_off.startswith("tracking lost") and max(xs_off) > edge
    with pytest.raises(ConfigError, match="fence_margin"):
        Limits(fence_margin=-1.0)
