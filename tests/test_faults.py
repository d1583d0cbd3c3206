"""Fault injection: what the env does when a base is lost, a follower falls, a grasp slips or an
arm is pinned at its joint limits.

Each fault either *ends* the episode (``terminated`` with the reason in ``info['termination']``)
or is *recovered* from (the episode runs on; ``info`` says what happened). What each test
asserts is the documented behaviour (README, Limits, "Faults and what they do"):

| fault | outcome | where it is said |
|---|---|---|
| a base unseen < ``max_loss_s`` | recovers: bridged, then tracked; walks on | ``tracking_status`` |
| a base unseen > ``max_loss_s`` | ends at ``start + max_loss_s``; then refused | 'tracking lost' |
| a base unseen at reset | ``reset`` raises ``TrackingLost`` naming the body | the exception |
| a 100 N, 0.1 s push on a walking follower | recovers its place | (ground truth) |
| a 400 N, 0.3 s push (gait) | ends | 'fall: r2 fell' |
| the same push (ideal bases) | shoves the base; ends on the grasp | 'force limit: ...' |
| a grasp over its force limit (the bar pulled) | ends (default) | 'force limit: ...' |
| the same, ``Limits(stop_on_slip=False)`` | recovers on one hand | ``grasp_events`` |
| an arm driven past its reach | held at the boundary; moves back at once | ``notes`` |
| one arm moved alone (group 1) while both hold | held: nothing is pulled apart | ``notes`` |

(quoted reasons are ``info['termination']``; names are other ``info`` keys)

Claims about the world (a base moved, stopped, kept its formation place) are checked on the
ground truth, the base bodies' poses in MjData (``team_harness.TruePoses``), never on
``info['formation_error']``, which comes from the estimates the controller itself uses.
"""

from __future__ import annotations

import numpy as np
import pytest
from team_harness import TrueFormation, TruePoses

from coopmanip.controllers.grasp import GraspConfig
from coopmanip.envs.teleop_env import CoopManipEnv, Limits
from coopmanip.errors import TrackingLost
from coopmanip.localisation import Dropout, TrackerConfig

# a volume that holds a 3 s walk (the paper's 4.5 m x 3 m is the default)
VOLUME = ((-3.5, 3.5), (-3.0, 3.0), (0.0, 2.5))


def _mode(env: CoopManipEnv, label: str | None = None, group: int | None = None) -> int:
    return next(m.id for m in env.modes
                if (label is None or m.label == label) and (group is None or m.group == group))


def _act(env: CoopManipEnv, mode: int, axes=(0.0,) * 6, grip=None) -> dict:
    n = len(env.layout.robots)
    return {"mode": mode, "axes": np.asarray(axes, np.float32),
            "grip": np.ones(n, np.int8) if grip is None else np.asarray(grip, np.int8)}


def _finite(obs: dict) -> bool:
    return all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in obs.values())


class _Truth:
    """Ground truth after each step of a walk: time ``t`` (k,) [s], the bases' planar poses
    ``pose[name]`` (k, 3) and r2's formation error ``err`` (k, 2) [m, rad] against the
    relative pose at the mode's entry (the walk's first step)."""

    def __init__(self, env: CoopManipEnv) -> None:
        self._bodies = {r.name: r.base_body for r in env.layout.robots}
        self._poses = TruePoses(env.model, list(self._bodies.values()))
        self._formation = TrueFormation(env)
        self._formation.capture(env.data)
        self.t: list[float] = []
        self.err: list[tuple[float, float]] = []
        self.pose: dict[str, list[np.ndarray]] = {n: [] for n in self._bodies}

    def record(self, env: CoopManipEnv) -> None:
        p = self._poses.planar(env.data)
        self.t.append(float(env.data.time))
        self.err.append(self._formation.error(env.data))
        for n, b in self._bodies.items():
            self.pose[n].append(p[b])

    def arrays(self) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        return (np.array(self.t), np.array(self.err).reshape(-1, 2),
                {n: np.array(v).reshape(-1, 3) for n, v in self.pose.items()})


def _speed(t: np.ndarray, pose: np.ndarray, t0: float, t1: float) -> float:
    """Mean planar speed of a base between times t0 and t1 (ground truth) [m/s]."""
    i0, i1 = int(np.argmin(abs(t - t0))), int(np.argmin(abs(t - t1)))
    return float(np.linalg.norm(pose[i1, :2] - pose[i0, :2]) / (t[i1] - t[i0]))


def _walk(env: CoopManipEnv, seconds: float, vx_stick: float = 0.5, push=None):
    """Group 5 (both bases with the object) walking forward; ``push(t)`` may set forces.

    Returns the infos, the last observation, the step at which the episode ended (or None)
    and the ground truth (:class:`_Truth`) after every step.
    """
    g5 = _mode(env, group=5)
    infos, obs, ended = [], None, None
    truth = _Truth(env)
    for k in range(int(round(seconds / env.control_dt))):
        if push is not None:
            push(env.data.time)
        obs, _, terminated, _, info = env.step(_act(env, g5, (vx_stick, 0, 0, 0, 0, 0)))
        assert _finite(obs)
        infos.append(info)
        truth.record(env)
        if terminated:
            ended = k
            break
    return infos, obs, ended, truth


# ================================================================= tracking loss on one base

def test_a_short_loss_at_gait_is_bridged_then_tracked_again_and_the_walk_goes_on():
    tracker = TrackerConfig(volume=VOLUME, max_loss_s=1.0,
                            dropouts=(Dropout("r2/trunk", 1.0, 0.4),))
    env = CoopManipEnv(scene="paper-real", base_fidelity="gait", localisation=tracker)
    env.reset(seed=0)
    infos, obs, ended, truth = _walk(env, 3.0)
    assert ended is None, infos[-1]["termination"]
    status = [i["tracking_status"] for i in infos]
    t, err, pose = truth.arrays()
    bridged = t[np.array(status) == "bridged"]
    # unseen from 1.0 s for 0.4 s, delivered 5 ms late: bridged over about that window only
    assert bridged.size and 1.0 <= bridged.min() < 1.1 and 1.35 < bridged.max() <= 1.5, bridged
    assert all(s == "tracked" for s, tt in zip(status, t) if tt > 1.5)
    assert obs["grasped"].all()
    # the walk goes on (ground truth): both bases keep the leader's 0.15 m/s (0.5 of the stick)
    # through the loss and after it (measured 0.145-0.173 m/s)
    for name in ("r1", "r2"):
        for t0, t1 in ((1.0, 1.4), (1.5, 3.0)):
            assert 0.12 < _speed(t, pose[name], t0, t1) < 0.2, (name, t0, t1)
    # and r2 keeps its place (ground truth): within 2.5 cm all along (README: a 0.5 s loss of
    # the walking follower stays within 2.5 cm; measured max 1.6 cm, 1.1 cm while unseen)
    assert err[:, 0].max() < 0.025, err[:, 0].max()
    env.close()


def test_a_loss_longer_than_max_loss_ends_the_episode_when_the_limit_runs_out():
    tracker = TrackerConfig(volume=VOLUME, max_loss_s=0.5,
                            dropouts=(Dropout("r2/trunk", 1.0, 4.0),))
    env = CoopManipEnv(scene="paper-real", base_fidelity="gait", localisation=tracker)
    env.reset(seed=0)
    infos, obs, ended, _ = _walk(env, 3.0)
    assert ended is not None
    last = infos[-1]
    assert last["termination"].startswith("tracking lost"), last["termination"]
    assert last["tracking_status"] == "lost"
    # unseen from 1.0 s, lost after max_loss_s: ends in the control step that crosses 1.5 s
    assert 1.5 - 1e-9 <= env.data.time <= 1.5 + env.control_dt + 1e-9
    assert obs["grasped"].all()  # it ended before anything else went wrong
    # steps taken anyway (the operator still pushing the stick, 2 s) are refused: the bases
    # get no twist while a pose is lost, and they stop (ground truth)
    g5 = _mode(env, group=5)
    poses = TruePoses(env.model, [r.base_body for r in env.layout.robots])
    at = []
    for k in range(40):
        obs, _, terminated, _, info = env.step(_act(env, g5, (0.5, 0, 0, 0, 0, 0)))
        assert terminated and "tracking lost" in info["mode_refused"]
        assert all(not np.any(drv.twist) for drv in env.drivers)
        # README (faults, after the table): the grasps held (measured peak 38 N)
        assert obs["grasped"].all(), (env.data.time, info["grasp_events"])
        assert not info["termination"].startswith("fall")
        if k in (9, 39):
            at.append(poses.planar(env.data))
    # at a stand from 0.5 s after the end: walking on at 0.15 m/s would have gone 22 cm in
    # those 1.5 s; measured 0.8-0.9 cm (the gait's sway while standing)
    for body in at[0]:
        assert np.linalg.norm(at[1][body][:2] - at[0][body][:2]) < 0.03, body
    env.close()


@pytest.mark.parametrize("tracker", [
    TrackerConfig(dropouts=(Dropout("r2/trunk", 0.0, 2.0),)),
    TrackerConfig(volume=((-0.5, 3.0), (-1.0, 1.0), (0.0, 2.5))),  # r1 starts at x = -0.72
], ids=["dropout", "outside-volume"])
def test_a_base_unseen_at_reset_raises_tracking_lost(tracker):
    # no frame of the base has ever been delivered, so there is no pose to start from
    env = CoopManipEnv(scene="paper-real", base_fidelity="ideal", localisation=tracker)
    with pytest.raises(TrackingLost, match="not seen by the tracker at reset"):
        env.reset(seed=0)
    env.close()


# ================================================================= a follower that falls

def _pusher(env: CoopManipEnv, force_n: float, start_s: float, duration_s: float):
    trunk = env.model.body(env.layout.robot("r2").base_body).id

    def push(t: float) -> None:
        on = start_s - 1e-9 <= t < start_s + duration_s - 1e-9
        env.data.xfrc_applied[trunk, :3] = (0.0, force_n, 0.0) if on else (0.0, 0.0, 0.0)

    return push


def test_a_follower_pushed_over_ends_the_episode_with_fall_and_its_name():
    env = CoopManipEnv(scene="paper-real", base_fidelity="gait",
                       localisation=TrackerConfig(volume=VOLUME))
    env.reset(seed=0)
    infos, obs, ended, _ = _walk(env, 2.5, push=_pusher(env, 400.0, 1.0, 0.3))
    assert ended is not None
    assert infos[-1]["termination"] == "fall: r2 fell"
    # ground truth agrees: r2's trunk is tilted past 45 deg or down at half height
    trunk = env.model.body("r2/trunk").id
    tilted = env.data.xmat[trunk, 8] < np.cos(np.radians(45.0))
    low = env.data.xpos[trunk, 2] < 0.5 * env.layout.robot("r2").height
    assert tilted or low
    assert 1.0 < env.data.time <= 1.6  # within 0.6 s of the push's start
    env.close()


def test_a_follower_pushed_moderately_recovers_its_place_in_the_formation():
    env = CoopManipEnv(scene="paper-real", base_fidelity="gait",
                       localisation=TrackerConfig(volume=VOLUME))
    env.reset(seed=0)
    infos, obs, ended, truth = _walk(env, 4.0, push=_pusher(env, 100.0, 1.0, 0.1))
    assert ended is None, infos[-1]["termination"]
    t, err, _ = truth.arrays()
    # ground truth: walking, r2 keeps within 1.6 cm of its place before the push (measured);
    # the push moved it 4.4 cm
    assert err[(t > 1.0) & (t < 1.6), 0].max() > 0.03
    # and it came back: within 1.5 cm over the last 0.5 s (README; measured max 0.75 cm)
    assert err[t > 3.5, 0].max() < 0.015, err[t > 3.5, 0]
    assert obs["grasped"].all()
    env.close()


def test_an_ideal_base_cannot_fall_the_same_push_tears_the_grasp_instead():
    env = CoopManipEnv(scene="paper-real", base_fidelity="ideal",
                       localisation=TrackerConfig(volume=VOLUME))
    env.reset(seed=0)
    y0 = env.data.xpos[env.model.body("r2/trunk").id, 1]
    infos, obs, ended, truth = _walk(env, 2.5, push=_pusher(env, 400.0, 1.0, 0.3))
    assert ended is not None
    assert not any(i["termination"].startswith("fall") for i in infos)
    last = infos[-1]
    assert last["termination"].startswith("force limit"), last["termination"]
    # the push moves the planar base instead of toppling it: r2 shoved 0.6 m along the push
    # (+y, ground truth; measured 0.62 m by the end) until its grasp tears, during the push
    t, _, pose = truth.arrays()
    assert pose["r2"][-1, 1] - y0 > 0.3, pose["r2"][-1, 1] - y0
    assert abs(pose["r1"][-1, 1]) < 0.05  # the leader, not pushed, stays on its line
    assert 1.0 < t[-1] <= 1.35 + 1e-9, t[-1]  # measured: in the push's last step, at 1.30 s
    # one hand lets go: the two hands carry the same pull, equal and opposite, and which one
    # passes its limit first is down to the torques they carry as well (measured: r1's)
    slipped = [e for e in last["grasp_events"] if e.kind == "slipped"]
    assert len(slipped) == 1, slipped
    held = [r.name for r, g in zip(env.layout.robots, obs["grasped"]) if g]
    assert held == [r for r in ("r1", "r2") if r != slipped[0].robot], (held, slipped)
    env.close()


# ================================================================= a grasp that slips

def _pull_apart(env: CoopManipEnv, steps: int, force_n: float = 40.0):
    """Someone pulls the held bar sideways (+y) by r1's end with ``force_n`` while the team
    holds still (group 4, zero axes), and lets go of it once a hand has slipped (r1's, which
    takes the pull). The operator lets go of the grip button of a hand that slipped (else it
    would grasp again)."""
    m = _mode(env, group=4)
    obj = env.model.body(env.layout.object_body).id
    d = env.data
    ee1 = d.site_xpos[env.model.site(env.layout.robot("r1").ee_site).id]
    out = []
    grip = np.ones(len(env.layout.robots), np.int8)
    pulling = True
    for _ in range(steps):
        env.data.xfrc_applied[obj, :] = 0.0
        if pulling:  # the force at r1's hand, as a force and a moment at the bar's centre
            arm = ee1 - d.xpos[obj]
            d.xfrc_applied[obj, :3] = (0.0, force_n, 0.0)
            d.xfrc_applied[obj, 3:] = np.cross(arm, (0.0, force_n, 0.0))
        obs, _, terminated, _, info = env.step(_act(env, m, grip=grip))
        assert _finite(obs)
        out.append((obs, terminated, info))
        for e in info["grasp_events"]:
            if e.kind == "slipped":
                grip[env.layout.robots.index(env.layout.robot(e.robot))] = 0
                pulling = False
        if terminated:
            break
    env.data.xfrc_applied[obj, :] = 0.0
    return out


def test_a_grasp_over_its_force_limit_slips_and_ends_the_episode_with_the_reason():
    env = CoopManipEnv(scene="fixed-pair", base_fidelity="ideal",
                       grasp=GraspConfig(force_limit=20.0))
    env.reset(seed=0)
    run = _pull_apart(env, 40)
    obs, terminated, info = run[-1]
    assert terminated
    assert info["termination"].startswith("force limit: grasp force")
    assert "exceeded the limit 20 N" in info["termination"]
    # the pulled hand goes (the episode ends on it) and the other still holds
    slipped = [e for e in info["grasp_events"] if e.kind == "slipped"]
    assert [e.robot for e in slipped] == ["r1"], slipped
    assert obs["grasped"].tolist() == [0, 1]
    assert info["internal_force"] > 20.0
    # the slip needs the limit exceeded for slip_after_s (0.1 s): not in the first step
    assert len(run) >= 2
    env.close()


def test_with_stop_on_slip_off_the_team_runs_on_one_hand_and_says_so():
    env = CoopManipEnv(scene="fixed-pair", base_fidelity="ideal",
                       grasp=GraspConfig(force_limit=20.0), limits=Limits(stop_on_slip=False))
    env.reset(seed=0)
    run = _pull_apart(env, 40)  # 2 s
    assert not any(t for _, t, _ in run)
    events = [e for _, _, info in run for e in info["grasp_events"]]
    assert len(events) == 1 and events[0].kind == "slipped"
    gone = events[0].robot
    assert "exceeded the limit 20 N" in events[0].reason
    obs = run[-1][0]
    assert obs["grasped"].tolist() == ([0, 1] if gone == "r1" else [1, 0])
    # the other hand alone holds the 1 kg bar: a one-handed hold of its end swings down (its
    # wrist cannot hold the bar level: from 0.80 m to 0.38 m over 2 s, measured), and stays
    # above the drop height
    assert env.limits.drop_height + 0.1 < obs["object_pos"][2] < 0.8
    # a mode that needs both hands is now refused, with the reason, and nothing raises
    bimanual = _mode(env, group=4)
    obs, _, terminated, _, info = env.step(_act(env, bimanual, (0, 0, 0.5, 0, 0, 0)))
    assert not terminated and gone in info["mode_refused"]
    env.close()


# ================================================================= an arm pinned at its limits

def test_an_arm_driven_past_its_reach_is_held_at_the_boundary_and_moves_back_at_once():
    env = CoopManipEnv(scene="fixed-pair", base_fidelity="ideal", start="free")
    env.reset(seed=0)
    m = env.model
    rl = env.layout.robot("r1")
    joints = [m.joint(j) for j in rl.arm_joints]
    lo = np.array([j.range[0] for j in joints])
    hi = np.array([j.range[1] for j in joints])
    arm1 = _mode(env, label="1 arm r1")
    open_grip = np.zeros(2, np.int8)
    residual, held, last_held = [], 0, []
    for _ in range(100):  # 5 s at full stick backwards: 0.5 m, far behind r1's reach
        obs, _, terminated, _, info = env.step(_act(env, arm1, (-1.0, 0, 0, 0, 0, 0), open_grip))
        assert not terminated, info["termination"]
        assert _finite(obs)
        residual.append(info["tracking_residual"]["r1"])
        h = any(n.startswith("command held at r1's reach") for n in info["notes"])
        held += h
        last_held = (last_held + [h])[-10:]
    q = np.array([env.data.qpos[j.qposadr[0]] for j in joints])
    at_limit = {j.name.rsplit("/", 1)[-1]: ("lo" if abs(v - a) < 0.02 else "hi")
                for j, v, a, b in zip(joints, q, lo, hi) if min(abs(v - a), abs(v - b)) < 0.02}
    assert at_limit.get("shoulder") == "lo", at_limit  # folded back as far as it goes
    assert np.all(q >= lo - 0.01) and np.all(q <= hi + 0.01)  # held at, not through, them
    # the target stops at the boundary instead of running away: the arm stays within the
    # reach margin (1 cm) of it all along, and the command is held for most of the 5 s
    assert max(residual) <= 0.011, max(residual)
    assert held >= 20 and all(h for h in last_held), (held, last_held)
    notes = [n for n in info["notes"] if n.startswith("command held at r1's reach")]
    assert len(notes) == 1 and "joints at their limits" in notes[0] and "shoulder" in notes[0]
    # the stick forward moves the arm off its limits at once (no mode change needed)
    ee0 = env.data.site_xpos[m.site(rl.ee_site).id].copy()
    for _ in range(10):
        obs, _, _, _, info = env.step(_act(env, arm1, (1.0, 0, 0, 0, 0, 0), open_grip))
        assert not any(n.startswith("command held") for n in info["notes"])
    assert info["tracking_residual"]["r1"] < 5e-3
    # 0.5 s at 0.1 m/s along r1's forward axis (+x): the EE moved about 5 cm (ground truth)
    assert 0.035 < env.data.site_xpos[m.site(rl.ee_site).id][0] - ee0[0] < 0.06
    env.close()


def test_one_arm_moved_alone_while_both_hold_the_object_is_held_and_says_so():
    env = CoopManipEnv(scene="fixed-pair", base_fidelity="ideal")
    env.reset(seed=0)
    arm1 = _mode(env, label="1 arm r1")
    for _ in range(40):  # 2 s of a full stick backwards on r1's arm
        obs, _, terminated, _, info = env.step(_act(env, arm1, (-1.0, 0, 0, 0, 0, 0)))
        assert not terminated, info["termination"]
    notes = [n for n in info["notes"] if n.startswith("command held: r1 holds the object")]
    assert len(notes) == 1 and "r2" in notes[0] and "cooperative mode" in notes[0]
    # nothing was pulled apart: both still hold and the grasps carry only the bar (ground
    # truth from the constraint forces: measured under 10 N)
    assert obs["grasped"].tolist() == [1, 1]
    assert info["internal_force"] < 20.0
    env.close()
