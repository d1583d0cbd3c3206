"""The whole team in the env: formations on the tracker, tracking loss, base fidelity labels."""

from __future__ import annotations

import math

import numpy as np
import pytest
from team_harness import VOLUME
from team_harness import run_group5 as _run_group5

import coopmanip  # noqa: F401
from coopmanip.localisation import Dropout, TrackerConfig


@pytest.mark.parametrize("fidelity", ["ideal", "gait"])
def test_group5_formation_holds_on_the_tracker(fidelity):
    errs, infos, obs = _run_group5(fidelity, 4.0, 4.0, TrackerConfig(volume=VOLUME))
    assert not infos[-1]["termination"], infos[-1]["termination"]
    assert obs["grasped"].all()
    rms = np.sqrt((errs ** 2).mean(axis=0))
    assert rms[0] <= 0.03 and math.degrees(rms[1]) <= 2.0, rms
    # the team really moved
    assert np.linalg.norm(obs["base_pose"][0, :2] - np.array([-0.72, 0.0])) > 0.5


@pytest.mark.parametrize("fidelity", ["ideal", "gait"])
def test_a_short_tracking_loss_is_bridged(fidelity):
    # lost while turning: at gait the bridge reckons on the commanded twist (a twist fitted to
    # the swaying trunk's last frames overloads the grasps here)
    tracker = TrackerConfig(volume=VOLUME, dropouts=(Dropout("r2/trunk", 3.0, 0.5),))
    errs, infos, obs = _run_group5(fidelity, 1.0, 4.0, tracker)
    assert any(i["tracking_status"] == "bridged" for i in infos)
    assert not infos[-1]["termination"]
    assert obs["grasped"].all()
    assert errs[:, 0].max() <= 0.05


def test_a_long_tracking_loss_stops_the_bases_and_says_why():
    tracker = TrackerConfig(volume=VOLUME, max_loss_s=0.5,
                            dropouts=(Dropout("r2/trunk", 1.0, 3.0),))
    errs, infos, obs = _run_group5("ideal", 3.0, 0.0, tracker)
    last = infos[-1]
    assert last["termination"].startswith("tracking lost")
    assert "tracking lost" in last.get("mode_refused", "") or last["termination"]
    # it ended within a step or two of the limit, not at the end of the script
    assert len(infos) * 0.05 < 1.0 + 0.5 + 0.3
