"""The team at rest and under random commands: the grasped start without internal force,
holding still on the tracker, a standing base that keeps its place when pushed, and walking
robots that hold one object without rocking each other over (ground truth from the physics)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from coopmanip.bench import ring_scene
from coopmanip.envs.teleop_env import CoopManipEnv, Limits
from coopmanip.localisation import TrackerConfig
from coopmanip.models.config import PRESETS

#: every preset at both fidelities, and rings of four to six robots around a disc
CASES = [(p, f) for p in PRESETS for f in ("ideal", "gait")] + [
    (f"ring-{n}", "ideal") for n in (4, 5, 6)]


@pytest.mark.parametrize(("scene", "fidelity"), CASES)
def test_the_grasped_start_and_holding_still_stay_under_20_n(scene, fidelity):
    """The welds engage on the start pose (no pad pressed into the object), and the tracker's
    noise on a resting base does not move its arm (the base pose is the mean of its
    measurements while it rests). Measured: under 4 N at the first step, under 10 N over 2 s,
    on the default OptiTrack model."""
    cfg = ring_scene(int(scene[5:]), fidelity) if scene.startswith("ring-") else scene
    env = CoopManipEnv(scene=cfg, base_fidelity=fidelity, start="grasped",
                       limits=Limits(stop_on_slip=False))
    mode = max((m for m in env.modes if m.group == 4), key=lambda m: len(m.arms))
    env.reset(seed=0, options={"mode": mode.id})
    at_reset = env.grasp.internal_force(env.grasp.wrenches(env.data))
    n = len(env.layout.robots)
    act = {"mode": mode.id, "axes": np.zeros(6, np.float32), "grip": np.ones(n, np.int8)}
    forces = []
    for _ in range(40):
        obs, _, terminated, _, info = env.step(act)
        assert not terminated, info["termination"]
        forces.append(info["internal_force"])
    assert obs["grasped"].all()
    assert at_reset < 20.0 and forces[0] < 20.0, (at_reset, forces[0])
    assert max(forces) < 20.0, max(forces)
    env.close()


@pytest.mark.parametrize("comply", [True, False])
def test_hands_that_disagree_about_the_object_give_way_to_the_internal_force(
        comply, monkeypatch):
    """``fixed-pair`` holding the bar in group 4: one hand's grasp in the mode's plan is moved
    6 mm along the world's x axis, as a hand misplaced by that much would be, so the two
    arms' targets strain the bar. The hands give way to the internal force their wrists
    measure, and it falls under the compliance's dead band within a second (measured
    52 N at the first step, 8 N after 1 s, 6 N after 3 s). Without the compliance the arms
    hold it stretched (measured 58 N, just under the grasp limit)."""
    import dataclasses
    from types import MappingProxyType

    import coopmanip.controllers.team as team

    if not comply:
        monkeypatch.setattr(team, "COMPLY_GAIN", 0.0)
    env = CoopManipEnv(scene="fixed-pair", base_fidelity="ideal", start="grasped")
    g4 = next(x for x in env.modes if x.group == 4)
    env.reset(seed=0, options={"mode": g4.id})
    act = {"mode": g4.id, "axes": np.zeros(6, np.float32), "grip": np.ones(2, np.int8)}
    for _ in range(5):
        env.step(act)
    c = env.team._captured
    T = np.array(c.grasps["r2"])
    T[:3, 3] += c.object_pose[:3, :3].T @ np.array([0.006, 0.0, 0.0])
    env.team._captured = dataclasses.replace(
        c, grasps=MappingProxyType({**c.grasps, "r2": T}))
    forces = []
    for _ in range(60):
        obs, _, terminated, _, info = env.step(act)
        assert not terminated, info["termination"]
        forces.append(info["internal_force"])
    assert forces[0] > 40.0, forces[0]  # the stretch is there
    assert obs["grasped"].all()
    if comply:
        assert max(forces[20:]) < team.COMPLY_N, max(forces[20:])
    else:
        assert min(forces[20:]) > 40.0, min(forces[20:])
    env.close()


@pytest.mark.parametrize("fidelity", ["ideal", "gait"])
def test_a_standing_base_pushed_away_steps_back_to_its_place(fidelity):
    """Group 4 moves no base: r2 (the Aliengo) is shoved 80 N sideways for 0.3 s while both
    hands hold the bar; it is pushed 14-15 cm away and walks (or drives) back to within
    1.5 cm of where it stood (measured 1.0 cm at gait, 0.3 cm ideal; without station
    keeping a planar base stays 15 cm away)."""
    env = CoopManipEnv(scene="paper-real", base_fidelity=fidelity)
    env.reset(seed=0)
    m, d = env.model, env.data
    g4 = next(x for x in env.modes if x.group == 4)
    b = m.body(env.layout.robot("r2").base_body).id
    p0 = d.xpos[b][:2].copy()
    act = {"mode": g4.id, "axes": np.zeros(6, np.float32), "grip": np.ones(2, np.int8)}
    away = []
    for k in range(100):
        d.xfrc_applied[b, :] = 0.0
        if 20 <= k < 26:
            d.xfrc_applied[b, 1] = 80.0
        obs, _, terminated, _, info = env.step(act)
        assert not terminated, info["termination"]
        away.append(float(np.linalg.norm(d.xpos[b][:2] - p0)))
    d.xfrc_applied[b, :] = 0.0
    assert max(away) > 0.08, max(away)
    assert away[-1] < 0.015, away[-1]
    assert obs["grasped"].all()
    env.close()


@pytest.mark.parametrize("fidelity", ["ideal", "gait"])
def test_two_bases_driven_into_each_other_touch_and_stop(fidelity):
    """Group 1 on paper-real, free start: the Aliengo (r2) side-steps out of line, walks
    past the bar to beside the A1 (r1), then side-steps into it. The two robots' geoms touch
    (contacts in the physics, no deeper than 1 cm), the driven base stops against the other
    instead of passing through it, and the note says so (measured: the trunks stay 0.29 m apart
    ideal, 0.33 m at gait, the deepest contact 1 mm / 6 mm)."""
    from coopmanip.localisation import TrackerConfig

    env = CoopManipEnv(scene="paper-real", base_fidelity=fidelity, start="free",
                       localisation=TrackerConfig(volume=((-5, 5), (-5, 5), (0, 2.5))))
    env.reset(seed=0)
    m, d = env.model, env.data
    mode = next(x for x in env.modes if x.group == 1 and x.bases == ("r2",) and not x.arms)
    owner = env.team._geom_robot
    t1, t2 = m.body("r1/trunk").id, m.body("r2/trunk").id
    contacts, deepest, notes = 0, 0.0, 0
    # r2 faces -x: its own -y is the world's +y
    for axes, seconds in (((0, -1, 0, 0, 0, 0), 6.0), ((1, 0, 0, 0, 0, 0), 5.2),
                          ((0, 1, 0, 0, 0, 0), 6.0)):
        act = {"mode": mode.id, "axes": np.asarray(axes, np.float32),
               "grip": np.zeros(2, np.int8)}
        for _ in range(int(round(seconds / env.control_dt))):
            _, _, terminated, _, info = env.step(act)
            assert not terminated, info["termination"]
            notes += any(n.startswith("base stopped against another robot") for n in
                         info["notes"])
            for c in d.contact[:d.ncon]:
                if {int(owner[c.geom1]), int(owner[c.geom2])} == {0, 1}:
                    contacts += 1
                    deepest = min(deepest, float(c.dist))
    assert contacts > 0 and notes > 0, (contacts, notes)
    assert deepest > -0.01, deepest
    # r2 came in from +y and stopped on that side of r1
    assert d.xpos[t2][1] - d.xpos[t1][1] > 0.2, (d.xpos[t2][1], d.xpos[t1][1])
    env.close()


def test_an_arm_driven_into_the_other_robots_base_is_stopped_not_passed_through():
    """paper-real, free start, ``ideal``: the Aliengo (r2) walks to beside the A1 (r1), as in
    the test above; then group 1 drives r1's open hand sideways at full stick towards the
    Aliengo's trunk for 15 s (lowered, level, raised). The hand stops at the trunk's side:
    the IK's collision limit holds the arm off it (the note names r1's reach), nothing of one
    robot is ever more than 1 cm inside the other (the physics' contacts), and the hand ends
    short of the trunk's centre line (measured: it stops 9 cm short, with no contact)."""
    from coopmanip.localisation import TrackerConfig

    env = CoopManipEnv(scene="paper-real", base_fidelity="ideal", start="free",
                       localisation=TrackerConfig(volume=((-5, 5), (-5, 5), (0, 2.5))))
    env.reset(seed=0)
    m, d = env.model, env.data
    owner = env.team._geom_robot
    walk = next(x for x in env.modes if x.group == 1 and x.bases == ("r2",) and not x.arms)
    for axes, seconds in (((0, -1, 0, 0, 0, 0), 6.0), ((1, 0, 0, 0, 0, 0), 5.2),
                          ((0, 1, 0, 0, 0, 0), 6.0)):
        act = {"mode": walk.id, "axes": np.asarray(axes, np.float32),
               "grip": np.zeros(2, np.int8)}
        for _ in range(int(round(seconds / env.control_dt))):
            env.step(act)
    t2 = m.body("r2/trunk").id
    ee = m.site(env.layout.robot("r1").ee_site).id
    y0 = float(d.site_xpos[ee][1])
    arm = next(x for x in env.modes if x.group == 1 and x.arms == ("r1",))
    deepest, held = 0.0, 0
    for axes in ((0, 1, -0.5, 0, 0, 0), (0, 1, 0, 0, 0, 0), (0, 1, 0.5, 0, 0, 0)):
        act = {"mode": arm.id, "axes": np.asarray(axes, np.float32),
               "grip": np.zeros(2, np.int8)}
        for _ in range(100):
            _, _, terminated, _, info = env.step(act)
            assert not terminated, info["termination"]
            held += any(n.startswith("command held at r1's reach") for n in info["notes"])
            for c in d.contact[:d.ncon]:
                if {int(owner[c.geom1]), int(owner[c.geom2])} == {0, 1}:
                    deepest = min(deepest, float(c.dist))
    y = float(d.site_xpos[ee][1])
    assert y > y0 + 0.02, (y0, y)  # it moved towards the trunk
    assert y < float(d.xpos[t2][1]) - 0.05, (y, d.xpos[t2][1])  # and stopped short of it
    assert deepest > -0.01, deepest
    assert held > 0
    env.close()


ROCKING = Path(__file__).parent / "data" / "paper_real_rocking.npz"


def _replay_tilts(episode: str, shift_filter: float | None = None,
                  estimator: str = "kalman") -> tuple[dict[str, float], str]:
    """Replay a recorded random-command episode on ``paper-real`` at ``gait`` (the soak's
    operator and tracker; ``shift_filter``: replaces both robots' tuned one): the largest
    trunk tilt of each robot [deg] and the termination, if any."""
    rec = np.load(ROCKING)
    env = CoopManipEnv(scene="paper-real", base_fidelity="gait", estimator=estimator,
                       localisation=TrackerConfig(volume=((-20.0, 20.0), (-20.0, 20.0),
                                                          (0.0, 2.5))))
    if shift_filter is not None:
        for drv in env.team.drivers:
            c = drv.controller
            c.config = dataclasses.replace(c.config, shift_filter=shift_filter)
    env.reset(seed=int(rec[f"{episode}_seed"]))
    m, d = env.model, env.data
    trunks = {r.name: m.body(r.base_body).id for r in env.layout.robots}
    tilt = dict.fromkeys(trunks, 0.0)
    term = ""
    for mode, axes, grip in zip(rec[f"{episode}_mode"], rec[f"{episode}_axes"],
                                rec[f"{episode}_grip"]):
        _, _, terminated, _, info = env.step({"mode": int(mode), "axes": axes, "grip": grip})
        for r, b in trunks.items():
            tilt[r] = max(tilt[r], math.degrees(math.acos(min(1.0, float(d.xmat[b, 8])))))
        if terminated:
            term = info["termination"]
            break
    env.close()
    return tilt, term


@pytest.mark.parametrize("episode", ["e500002", "e500011", "e600007", "e600026"])
def test_two_walking_robots_holding_one_object_do_not_rock_each_other_over(episode):
    """Random commands within the rate limits (four episodes of the soak in which a robot
    fell: 11 s, 20 s, 12 s and 30 s of groups 2 to 6): each robot's footholds shift for the arm's
    wrench, and through the object the other robot's steps make that wrench swing at the
    gait's frequency. Footholds that chased it rocked the trunks until one fell; the shift
    follows the wrench's slow part only (``GaitConfig.shift_filter``). Measured with it:
    under 7 deg of tilt."""
    tilt, term = _replay_tilts(episode)
    assert not term.startswith("fall"), term
    assert max(tilt.values()) < 12.0, tilt


def test_footholds_that_chase_the_internal_force_rock_the_trunks(monkeypatch):
    """The cause, shown: one of those soak episodes (20 s) with the shift filtered over one
    control period (as the arm's wrench itself is) rocks a trunk over within 12 s (measured
    46 deg; under 5 deg with the default filter). The hands' compliance is off here: it
    relieves the internal force the footholds chase (with it, the same run tilts a trunk
    44 deg and does not fall). Shown on the exact trunk state (the episode was recorded
    so): on the Kalman estimate the same run drops the object first, at 7 deg of tilt."""
    import coopmanip.controllers.team as team

    monkeypatch.setattr(team, "COMPLY_GAIN", 0.0)
    tilt, term = _replay_tilts("e500011", shift_filter=0.01, estimator="ground-truth")
    assert term.startswith("fall"), (term, tilt)
    assert max(tilt.values()) > 45.0, tilt
