"""The whole team in the env: formations on the tracker, tracking loss, base fidelity labels.

Formation claims are checked on the ground truth (the bases' poses in MjData, via
``team_harness.TruthRecorder``), not on ``info['formation_error']``, which comes from the same
estimates the controller uses and so agrees with it by construction during a tracking loss.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from team_harness import VOLUME, TruePoses, TruthRecorder
from team_harness import run_group5 as _run_group5

import coopmanip  # noqa: F401
from coopmanip.localisation import Dropout, TrackerConfig


# max ground-truth formation error over the 8 s walk: measured 0.55 cm (ideal), 1.7 cm (gait)
@pytest.mark.parametrize(("fidelity", "max_m"), [("ideal", 0.01), ("gait", 0.03)])
def test_group5_formation_holds_on_the_tracker(fidelity, max_m):
    truth = TruthRecorder()
    errs, infos, obs = _run_group5(fidelity, 4.0, 4.0, TrackerConfig(volume=VOLUME),
                                   each_step=truth)
    assert not infos[-1]["termination"], infos[-1]["termination"]
    assert obs["grasped"].all()
    assert len(truth.err) == len(infos) == 160
    # the formation targets, on the ground truth: RMS <= 3 cm and <= 2 deg
    rms = np.sqrt((truth.err ** 2).mean(axis=0))
    assert rms[0] <= 0.03 and math.degrees(rms[1]) <= 2.0, rms
    assert truth.err[:, 0].max() <= max_m, truth.err[:, 0].max()
    # the team really moved (ground truth, measured): the leader walked 1.2 m and turned
    # 0.33 rad, and the follower went with it
    for base, start in ((truth.leader, (-0.72, 0.0)), (truth.follower, (0.82, 0.0))):
        assert np.linalg.norm(base[-1, :2] - np.array(start)) > 1.0
    turned = math.remainder(truth.leader[-1, 2] - truth.leader[0, 2], 2 * math.pi)
    assert 0.2 < turned < 0.4, turned


# ground truth: measured max 0.49 cm (ideal), 2.2 cm (gait); inside the loss and the 0.5 s
# after it 0.12 cm (ideal), 1.5 cm (gait)
@pytest.mark.parametrize(("fidelity", "max_m"), [("ideal", 0.01), ("gait", 0.03)])
def test_a_short_tracking_loss_is_bridged(fidelity, max_m):
    # lost while turning: at gait the bridge reckons on the commanded twist (a twist fitted to
    # the swaying trunk's last frames overloads the grasps here)
    tracker = TrackerConfig(volume=VOLUME, dropouts=(Dropout("r2/trunk", 3.0, 0.5),))
    truth = TruthRecorder()
    errs, infos, obs = _run_group5(fidelity, 1.0, 4.0, tracker, each_step=truth)
    status = np.array([i["tracking_status"] for i in infos])
    bridged = truth.t[status == "bridged"]
    assert bridged.size and 3.0 <= bridged.min() and bridged.max() <= 3.55, bridged
    assert not infos[-1]["termination"]
    assert obs["grasped"].all()
    assert truth.err[:, 0].max() <= max_m, truth.err[:, 0].max()
    # README: a 0.5 s loss of the walking follower stays within 2.5 cm
    around = (truth.t >= 3.0) & (truth.t <= 4.0)
    assert truth.err[around, 0].max() <= min(max_m, 0.025)
    # the unseen follower kept walking with the leader through the loss (ground truth: 7 cm
    # in those 0.45 s, measured at both fidelities)
    lost = (truth.t > 3.0) & (truth.t <= 3.5)
    i0, i1 = np.flatnonzero(lost)[[0, -1]]
    assert np.linalg.norm(truth.follower[i1, :2] - truth.follower[i0, :2]) > 0.05


def test_a_long_tracking_loss_stops_the_bases_and_says_why():
    tracker = TrackerConfig(volume=VOLUME, max_loss_s=0.5,
                            dropouts=(Dropout("r2/trunk", 1.0, 3.0),))
    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", base_fidelity="ideal",
                   localisation=tracker)
    try:
        env.reset(seed=0)
        u = env.unwrapped
        g5 = next(m.id for m in u.modes if m.group == 5)
        walk = {"mode": g5, "axes": np.array([0.5, 0, 0, 0, 0, 0], np.float32),
                "grip": np.ones(2, np.int8)}
        poses = TruePoses(u.model, [r.base_body for r in u.layout.robots])
        for _ in range(60):
            _, _, term, _, info = env.step(walk)
            if term:
                break
        assert info["termination"].startswith("tracking lost"), info["termination"]
        # unseen from 1.0 s, lost after max_loss_s: ends in the step that crosses 1.5 s
        assert 1.5 - 1e-9 <= u.data.time <= 1.5 + u.control_dt + 1e-9, u.data.time
        # the operator keeps pushing the stick: every step is refused and the bases get no
        # twist, and (ground truth) they stop
        for k in range(10):
            _, _, term, _, info = env.step(walk)
            assert term and "tracking lost" in info["mode_refused"], info
            assert all(not np.any(d.twist) for d in u.drivers)
            if k == 5:
                before = poses.planar(u.data)
        after = poses.planar(u.data)
        for body in after:  # walking at 0.15 m/s it would have gone 6 cm in these 0.2 s
            assert np.linalg.norm(after[body][:2] - before[body][:2]) < 0.005, body
    finally:
        env.close()
