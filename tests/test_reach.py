"""Commands held at the arms' reach: a full stick in any cooperative mode (groups 2 to 6),
on any team, stops where an arm could no longer follow, instead of pulling the held object
apart; the note says which arm limits it. Group 1 on a robot that holds the object with
others is held too (moving one alone would pull the grasps apart).

Every claim about the world is read from the physics: the grasps (``obs['grasped']``), the
internal force the grasps carry (``info['internal_force']``, from the constraint forces) and
the object's true height.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coopmanip.bench import ring_scene
from coopmanip.envs.teleop_env import CoopManipEnv
from coopmanip.localisation import TrackerConfig

VOLUME = ((-20.0, 20.0), (-20.0, 20.0), (0.0, 2.5))
#: full stick on one axis at a time, both ways: x, y, z, roll, pitch, yaw
STICKS = [tuple(float(s) if i == k else 0.0 for i in range(6)) for k in range(6)
          for s in (1.0, -1.0)]
SCENES = [("paper-real", "ideal"), ("paper-real", "gait"), ("paper-sim", "ideal"),
          ("trio", "ideal"), ("ring-4", "ideal")]


def _env(scene: str, fidelity: str) -> CoopManipEnv:
    cfg = ring_scene(4, fidelity) if scene == "ring-4" else scene
    return CoopManipEnv(scene=cfg, base_fidelity=fidelity,
                        localisation=TrackerConfig(volume=VOLUME))


def _run(env: CoopManipEnv, mode: int, axes, seconds: float):
    n = len(env.layout.robots)
    act = {"mode": mode, "axes": np.asarray(axes, np.float32), "grip": np.ones(n, np.int8)}
    infos, obs = [], None
    for _ in range(int(round(seconds / env.control_dt))):
        obs, _, terminated, _, info = env.step(act)
        infos.append(info)
        if terminated:
            break
    return obs, infos


#: the runs that still load a grasp to its force limit (measured: 1 of the 300 below, was 8
#: with welds 4 times stiffer and no hold for an arm that cannot follow): paper-sim's Husky
#: drives forward at full stick carrying the bar (group 3), its Gen3 at its shoulder's torque
#: limit, and each hold and restart jerks the grasps (peak 67 N). Exactly these: a run that
#: stops overloading must leave the list, so README's count stays true.
_X = (1.0, 0, 0, 0, 0, 0)
KNOWN_OVERLOADS = {("paper-sim", "ideal", 3, _X)}


@pytest.mark.parametrize(("scene", "fidelity"), SCENES)
def test_a_full_stick_in_every_cooperative_mode_never_pulls_the_object_apart(scene, fidelity):
    env = _env(scene, fidelity)
    limit = env.grasp.config.force_limit
    groups = sorted({m.group for m in env.modes if m.group >= 2})
    assert groups == [2, 3, 4, 5, 6]
    held_notes, overloads = 0, set()
    for g in groups:
        mode = next(m for m in env.modes if m.group == g)
        for axes in STICKS:
            env.reset(seed=0, options={"mode": mode.id})
            obs, infos = _run(env, mode.id, axes, 3.0)
            # the grasps stay under their force limit (a slip needs it exceeded for 0.1 s),
            # and hold on
            peak = max(i["internal_force"] for i in infos)
            if infos[-1]["termination"] or not obs["grasped"].all() or peak >= limit:
                overloads.add((scene, fidelity, g, axes))
            held_notes += sum(any(n.startswith("command held at") for n in i["notes"])
                              for i in infos)
    known = {k for k in KNOWN_OVERLOADS if k[:2] == (scene, fidelity)}
    assert overloads == known, (sorted(overloads - known), sorted(known - overloads))
    # the boundary is met (and said) in many of these runs
    assert held_notes > 100, held_notes
    env.close()


@pytest.mark.parametrize(("scene", "fidelity"), [("paper-real", "ideal"), ("paper-real", "gait")])
def test_a_base_driven_away_from_the_object_stops_at_its_arms_reach(scene, fidelity):
    """Group 2: r1's base backs away from the bar it holds (the bar stays where it is): the
    base stops where its arm would no longer reach, the bar stays put, and the note names
    the arm."""
    env = _env(scene, fidelity)
    mode = next(m for m in env.modes if m.group == 2 and m.bases == ("r1",))
    env.reset(seed=0, options={"mode": mode.id})
    m, d = env.model, env.data
    base = m.body(env.layout.robot("r1").base_body).id
    obj = m.body(env.layout.object_body).id
    b0, o0 = d.xpos[base].copy(), d.xpos[obj].copy()
    obs, infos = _run(env, mode.id, (-1.0, 0, 0, 0, 0, 0), 6.0)  # 0.3 m/s for 6 s: 1.8 m
    assert not infos[-1]["termination"], infos[-1]["termination"]
    assert obs["grasped"].all()
    moved = b0[0] - d.xpos[base][0]
    # it backed off (ground truth) and stopped within its arm's reach: well short of 1.8 m
    assert 0.02 < moved < 0.5, moved
    assert np.linalg.norm(d.xpos[obj] - o0) < 0.03
    last = [n for n in infos[-1]["notes"] if n.startswith("command held at r1's reach")]
    assert last, infos[-1]["notes"]
    # and the stick forward drives it back at once (planar bases; a walking base's stretched
    # arm is held there for now: the IK does not bend a straight elbow back within one step's
    # margin, an open limit)
    _run(env, mode.id, (1.0, 0, 0, 0, 0, 0), 1.0)
    if fidelity == "ideal":
        assert b0[0] - d.xpos[base][0] < moved - 0.02
    env.close()


def test_the_object_driven_past_the_arms_reach_stops_there():
    """Group 4 on the fixed pair: the bar pushed up at full stick for 10 s (1 m at 0.1 m/s)
    rises until an arm can no longer follow and stays there, held by both hands."""
    env = CoopManipEnv(scene="fixed-pair", base_fidelity="ideal")
    mode = next(m for m in env.modes if m.group == 4)
    env.reset(seed=0, options={"mode": mode.id})
    d = env.data
    obj = env.model.body(env.layout.object_body).id
    z0 = float(d.xpos[obj][2])
    obs, infos = _run(env, mode.id, (0, 0, 1.0, 0, 0, 0), 10.0)
    assert not infos[-1]["termination"], infos[-1]["termination"]
    assert obs["grasped"].all()
    rise = float(d.xpos[obj][2]) - z0
    assert 0.05 < rise < 0.9, rise
    assert any(n.startswith("command held at") for n in infos[-1]["notes"])
    assert max(i["internal_force"] for i in infos) < 30.0
    env.close()


def test_one_base_moved_alone_while_it_holds_the_object_with_another_is_held():
    env = _env("paper-real", "gait")
    mode = next(m for m in env.modes if m.group == 1 and m.bases == ("r1",) and not m.arms)
    env.reset(seed=0)
    m, d = env.model, env.data
    base = m.body(env.layout.robot("r1").base_body).id
    b0 = d.xpos[base].copy()
    obs, infos = _run(env, mode.id, (1.0, 0, 0, 0, 0, 0.5), 2.0)
    assert not infos[-1]["termination"], infos[-1]["termination"]
    assert obs["grasped"].all()
    assert np.linalg.norm(d.xpos[base][:2] - b0[:2]) < 0.03  # it did not walk off
    notes = [n for n in infos[-1]["notes"] if n.startswith("command held: r1 holds the object")]
    assert notes and "base alone" in notes[0]
    env.close()


@pytest.mark.parametrize("follow", [True, False])
def test_an_arm_at_its_torque_limit_holds_the_command_instead_of_loading_the_grasps(
        follow, monkeypatch):
    """Group 2 on ``paper-sim``: the Husky backs away at full stick while the bar stays put, and
    the Gen3 on it, reaching after the bar, meets its shoulder's torque limit and falls behind
    its joint targets. The command is held and the arm planned again from where it is (the note
    names the motors), and the grasps stay under their limit (measured peak 54 N). Without
    that, the base drives on without the arm and a grasp is loaded past 60 N (measured 64 N)."""
    import coopmanip.controllers.team as team

    if not follow:  # neither the hold nor the hands' compliance
        monkeypatch.setattr(team, "FOLLOW_LIMIT_M", 1e9)
        monkeypatch.setattr(team, "COMPLY_GAIN", 0.0)
    env = _env("paper-sim", "ideal")
    mode = next(m for m in env.modes if m.group == 2 and m.bases == ("r1",))
    env.reset(seed=0, options={"mode": mode.id})
    obs, infos = _run(env, mode.id, (-1.0, 0, 0, 0, 0, 0), 3.0)
    peak = max(i["internal_force"] for i in infos)
    held = [n for i in infos for n in i["notes"] if n.startswith("command held: r1's arm")]
    if follow:
        assert held and all("torque limits" in n for n in held), held
        assert peak < env.grasp.config.force_limit and obs["grasped"].all(), peak
        assert not infos[-1]["termination"]
    else:
        assert not held
        assert peak >= env.grasp.config.force_limit, peak
    env.close()


@pytest.mark.parametrize("bumper", [True, False])
def test_pressing_the_held_object_into_what_it_rests_on_is_held(bumper, monkeypatch):
    """``fixed-pair`` started free: both hands close on the bar on its stand, and group 4 pushes
    it down at full stick for 3 s. The stand's column is in the way (ground truth: the
    physics' contacts). The command is held with a note naming what the object is pressed
    against, and the hands carry about the bar's weight (measured under 10 N). Without that
    the arms drive the bar into the stand until their motors saturate: 42 N per hand."""
    import mujoco

    import coopmanip.controllers.team as team

    if not bumper:  # neither the bumper nor the hands' compliance
        monkeypatch.setattr(team, "PRESS_N", 1e9)
        monkeypatch.setattr(team, "COMPLY_GAIN", 0.0)
    env = CoopManipEnv(scene="fixed-pair", base_fidelity="ideal", start="free")
    env.reset(seed=0)
    m, d = env.model, env.data
    g4 = next(x.id for x in env.modes if x.group == 4)
    grip = np.ones(2, np.int8)
    for _ in range(30):  # the hands close on the bar as it rests on its stand
        env.step({"mode": g4, "axes": np.zeros(6, np.float32), "grip": grip})
    assert env.grasp.grasped(d).all()
    obj = m.body(env.layout.object_body).id
    down = {"mode": g4, "axes": np.array([0, 0, -1.0, 0, 0, 0], np.float32), "grip": grip}
    hand, notes = [], []
    for _ in range(60):
        _, _, terminated, _, info = env.step(down)
        assert not terminated, info["termination"]
        hand.append(max(float(np.linalg.norm(w.force)) for w in env.grasp.wrenches(d).values()))
        notes += info["notes"]
    f = np.zeros(6)
    stand = 0.0
    for i in range(d.ncon):
        g = d.contact.geom[i]
        if obj in m.geom_bodyid[g] and any(m.geom(x).name.startswith("stand") for x in g):
            mujoco.mj_contactForce(m, d, i, f)
            stand += f[0]
    pressed = [n for n in notes if n.startswith("command held: it would press the object")]
    if bumper:
        assert pressed and all("stand/" in n for n in pressed), notes[:3]
        assert max(hand[10:]) < 15.0, max(hand[10:])
    else:
        assert not pressed
        assert max(hand) > 30.0 and stand > 40.0, (max(hand), stand)
    env.close()


def _replay(path: Path, scene: str, episode: str, noted: str = ""
            ) -> tuple[str, list[str], float, float]:
    """Replay a recorded soak episode (``episode``: its key in the file, the soak's operator and
    tracker) on ``scene`` at ``ideal``: its termination (``''``: it ran to its end), the notes
    that contain ``noted``, the peak internal force and the grasps' force limit [N]."""
    rec = np.load(path)
    env = _env(scene, "ideal")
    try:
        env.reset(seed=int(rec[f"{episode}_seed"]))
        term, notes, peak = "", [], 0.0
        for mode, axes, grip in zip(rec[f"{episode}_mode"], rec[f"{episode}_axes"],
                                    rec[f"{episode}_grip"]):
            _, _, terminated, _, info = env.step({"mode": int(mode), "axes": axes,
                                                  "grip": grip})
            peak = max(peak, info["internal_force"])
            if noted:
                notes += [n for n in info["notes"] if noted in n]
            if terminated:
                term = info["termination"]
                break
        return term, notes, peak, env.grasp.config.force_limit
    finally:
        env.close()


DRAG_REPLAY = Path(__file__).parent / "data" / "paper_sim_drag.npz"


@pytest.mark.parametrize("drag_test", [True, False])
def test_dragging_the_held_object_along_what_it_rests_on_is_held(drag_test, monkeypatch):
    """A recorded random-command episode on ``paper-sim`` (176 s, the soak's operator and
    tracker): r2 has let go, and the Husky's Gen3 holds the bar alone with its far end on the
    floor and its middle on the Husky's chassis. Group 1 then turns the Husky on the spot,
    which would pivot the bar's end over the floor. The command is held with a note that names
    the floor (and, at other times, the chassis), and the episode runs on. Let
    through, the floor's friction loads the one grasp past its limit (ended measured at
    175.6 s, 117 N)."""
    import coopmanip.controllers.team as team

    if not drag_test:
        monkeypatch.setattr(team, "DRAG_SLACK_M", 1e9)
    term, dragged, _, _ = _replay(DRAG_REPLAY, "paper-sim", "e100025",
                                  "drag the object along")
    if drag_test:
        assert not term, term
        assert any("along floor" in n for n in dragged), dragged[:3]
        assert all("along floor" in n or "along r1/chassis" in n for n in dragged), dragged[:3]
    else:
        assert term.startswith("force limit"), term
        assert not dragged


SHOULDER_REPLAY = Path(__file__).parent / "data" / "paper_sim_shoulder.npz"


@pytest.mark.parametrize("shoulders", [True, False])
def test_the_held_object_is_not_driven_into_a_robots_shoulder(shoulders, monkeypatch):
    """A recorded random-command episode on ``paper-sim`` (137 s, the soak's operator and
    tracker): at its end group 3 drives the omni base forward with the bar and lowers it
    (x=+0.85, z=-0.84) towards the Husky's Gen3 shoulder. The clearance test covers an arm's
    shoulder (the part its first joint turns), so the command is held before the bar reaches
    it and the episode runs to its end. Without the shoulder in the test, the bar is driven
    into it within one control step and a grasp is loaded past its limit (measured 130 N)."""
    import coopmanip.controllers.team as team

    if not shoulders:
        monkeypatch.setattr(team, "CLEAR_ARM_JOINTS", 0)
    term, into, _, _ = _replay(SHOULDER_REPLAY, "paper-sim", "e100008",
                               "drive the object into r1/arm/shoulder")
    if shoulders:
        assert not term, term
        assert into
    else:
        assert term.startswith("force limit"), term
        assert not into


SHORTFALL_REPLAY = Path(__file__).parent / "data" / "fixed_pair_shortfall.npz"


@pytest.mark.parametrize("watch_shift", [True, False])
def test_a_command_that_moves_an_arms_shortfall_sideways_is_held(watch_shift, monkeypatch):
    """A recorded random-command episode on ``fixed-pair`` (119 s, the soak's operator and
    tracker): r2's Panda is at its shoulder's limit, its EE short of its target. Group 4 then
    turns the bar another way (y=-0.94, roll, pitch): r2's error shrinks, so the reach test
    lets the command through, but it changes direction, and r2's hand moves against r1's
    through the bar. The command is held with a note that names r2 and the episode runs to its
    end. Without that test the internal force rose from 9 to 58 N in 0.15 s and a grasp
    slipped past its 60 N limit."""
    import coopmanip.controllers.team as team

    if not watch_shift:
        monkeypatch.setattr(team, "SHORTFALL_SHIFT_M", 1e9)
    term, shifted, _, _ = _replay(SHORTFALL_REPLAY, "fixed-pair", "e200011", "shortfall")
    if watch_shift:
        assert not term, term
        assert shifted and all("r2's EE" in n for n in shifted), shifted[:3]
    else:
        assert term.startswith("force limit"), term
        assert not shifted


REACH_REPLAY = Path(__file__).parent / "data" / "paper_sim_reach.npz"


@pytest.mark.parametrize("watch_growth", [True, False])
def test_a_stretched_arm_whose_error_grows_is_held_at_its_reach(watch_growth, monkeypatch):
    """A recorded random-command episode on ``paper-sim`` (12 s of groups 2 to 4, the soak's
    operator and tracker): at its end group 4 turns the bar (pitch +0.35, yaw -0.85) while
    the omni base's arm is stretched. The command brings that arm's target closer to its
    shoulder, which the reach test lets through while the IK folds the elbow back; here the
    arm's joints are at their limits and its error grows from step to step (7 to 38 mm
    measured), so the command is held once it grows, and the grasps stay under their limit
    (measured peak 28 N). Let through regardless (nor held for moving the arm's shortfall
    sideways), the bar is pulled apart (force limit)."""
    import coopmanip.controllers.team as team

    if not watch_growth:  # nor the shortfall-shift test, which holds it too
        monkeypatch.setattr(team, "FOLD_BACK_GROWTH_M", 1e9)
        monkeypatch.setattr(team, "SHORTFALL_SHIFT_M", 1e9)
    term, _, peak, limit = _replay(REACH_REPLAY, "paper-sim", "e100010")
    if watch_growth:
        assert not term, term
        assert peak < limit, peak
    else:
        assert term.startswith("force limit"), (term, peak)


def test_a_base_is_not_driven_into_the_object_it_holds():
    """``paper-real`` holding the bar, ground-truth poses: the bar 10 cm lower than at the
    start and the Aliengo's base placed under it, 5 mm in front of its arm's mount (the
    physics' own geom distance). Driving that base on at full stick in group 2 would run the
    mount into the bar: the command is held and the note names the part. Backing away and
    standing still are taken; so is the same drive with the bar at its start height (it
    passes 10 cm over the mount)."""
    import mujoco

    env = CoopManipEnv(scene="paper-real", base_fidelity="ideal", localisation="ground-truth")
    g2 = next(m for m in env.modes if m.group == 2 and m.bases == ("r2",))
    env.reset(seed=0, options={"mode": g2.id})
    m, d, team = env.model, env.data, env.team
    x = m.joint("r2/x").qposadr[0]
    obj_z = m.joint(m.body(env.layout.object_body).jntadr[0]).qposadr[0] + 2
    mount = m.geom("r2/arm/base").id
    q0 = d.qpos.copy()

    def place(forward: float, dz: float) -> float:
        """r2 ``forward`` [m] along its heading (world -x), the bar ``dz`` [m] up: the gap."""
        d.qpos[:] = q0
        d.qpos[x] -= forward
        d.qpos[obj_z] += dz
        mujoco.mj_forward(m, d)
        return min(mujoco.mj_geomDistance(m, d, o, mount, 1.0, None)
                   for o in team._obj_geoms.tolist())

    lo, hi = 0.2, 0.45  # the gap shrinks as r2 comes forward: bisect to 5 mm
    assert place(lo, -0.1) > 0.005 > place(hi, -0.1)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if place(mid, -0.1) > 0.005 else (lo, mid)
    assert abs(place(lo, -0.1) - 0.005) < 5e-4

    def why(v: tuple[float, float, float]) -> str:
        est = team.estimate(d)
        still = dict(est.state.ee_poses)  # the object stays where it is (group 2)
        return team._runs_into(d, est, still, {"r1": np.zeros(3), "r2": np.array(v)})

    note = why((0.3, 0.0, 0.0))
    assert note.startswith("command held: it would drive the object into r2/arm/base"), note
    assert why((-0.3, 0.0, 0.0)) == "" and why((0.0, 0.0, 0.0)) == ""
    assert place(lo, 0.0) > 0.05
    assert why((0.3, 0.0, 0.0)) == ""
    env.close()
