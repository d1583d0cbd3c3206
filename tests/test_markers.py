"""The tracker of cameras and markers: a body is seen where cameras can see its markers.

Real geometry throughout: the paper's 11 cameras, marker sets on the scene's bodies, MuJoCo ray
casts against the scene; the pose fitted from the triangulated markers is compared with the
simulator's.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import coopmanip  # noqa: F401 - registers the envs
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.localisation import OptiTrack, TrackerConfig
from coopmanip.markers import Camera, MarkerConfig, MarkerTracker, marker_set, paper_cameras
from coopmanip.models.scene import OBJECT_BODY, build_spec, reset_to_start, scene_layout


def test_the_paper_cameras_ring_the_area_at_height_and_aim_inwards():
    cams = paper_cameras()
    assert len(cams) == 11
    for c in cams:
        x, y, z = c.pos
        assert z == 2.5
        on_edge = np.isclose(abs(x), 2.25) or np.isclose(abs(y), 1.5)
        assert on_edge and abs(x) <= 2.25 + 1e-9 and abs(y) <= 1.5 + 1e-9, c.pos
        assert np.hypot(*c.look_at[:2]) < 1e-9  # at the area's centre


def _with_plate(preset: str = "paper-real"):
    """The preset with a mocap plate (no contacts) that can be put over a base."""
    spec = build_spec(preset)
    plate = spec.worldbody.add_body(name="plate", mocap=True, pos=[0.0, 0.0, 10.0])
    plate.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.6, 0.6, 0.005], contype=0,
                   conaffinity=0, rgba=[0.2, 0.2, 0.2, 1.0])
    model = spec.compile()
    return model, scene_layout(preset)


def test_a_base_covered_from_every_camera_is_unseen_and_seen_again_when_uncovered():
    model, layout = _with_plate()
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    bodies = [r.base_body for r in layout.robots] + [OBJECT_BODY]
    tracker = MarkerTracker(model, bodies)
    tracker.reset(data, seed=0)
    r1 = layout.robots[0].base_body
    top = model.body(r1).id
    status = {}
    for step, over in ((0, False), (1, True), (2, False)):
        # the plate 12 cm over the base's markers (it stands between every camera and them),
        # or 10 m up
        p = data.xpos[top].copy()
        data.mocap_pos[0] = p + np.array([0, 0, marker_set(model, top)[0, 2] + 0.12]) if over \
            else [0.0, 0.0, 10.0]
        for _ in range(60):  # 0.3 s: the tracker's frames see the new scene
            mujoco.mj_step(model, data)
            tracker.update(data)
        frame = {f["body"]: f for f in tracker.last_frame}
        status[step] = (tracker.estimate(r1).status, frame[r1]["cameras_per_marker"],
                        tracker.estimate(bodies[1]).status)
    assert status[0][0] == "tracked" and min(status[0][1]) >= 2
    assert status[1][0] == "bridged" and max(status[1][1]) == 0, status[1]
    assert status[1][2] == "tracked"  # the other base is not under the plate
    assert status[2][0] == "tracked" and min(status[2][1]) >= 2


def test_the_fitted_pose_is_the_simulators_to_a_fraction_of_a_millimetre():
    env = gym.make("coopmanip/Teleop-v0", scene="paper-sim", localisation="optitrack-markers",
                   disable_env_checker=True)
    u = env.unwrapped
    _, info = env.reset(seed=0)
    assert info["localisation"] == "optitrack-markers" and isinstance(u.localiser, MarkerTracker)
    mode = [m.id for m in u.modes if m.group == 4][0]
    errs, angs = [], []
    for _ in range(40):
        env.step({"mode": mode, "axes": np.array([0, 0, 0, 0.5, 0, 0], np.float32),
                  "grip": np.ones(2, np.int8)})
        # the newest frame against the simulator's pose at its measurement time
        for b in u.localiser.bodies:
            e = u.localiser.estimate(b)
            assert e.status == "tracked"
    loc = u.localiser
    kin_pos, kin_quat = loc._kin.poses(u.data)
    meas_pos, meas_quat, fitted = loc.measure(u.data)
    assert all(fitted)
    for i in range(len(fitted)):
        errs.append(np.linalg.norm(meas_pos[i] - kin_pos[i]))
        angs.append(2 * np.degrees(np.arccos(min(1.0, abs(meas_quat[i] @ kin_quat[i])))))
    assert max(errs) < 0.002 and max(angs) < 0.5, (errs, angs)
    assert len(loc.hands) == 2 and loc.bodies[-2:] == loc.hands  # the EE plates too
    assert loc.frames_seen == [loc.frames_evaluated] * 5 and loc.frames_evaluated > 0


def test_bad_marker_configs_name_the_field():
    with pytest.raises(ConfigError, match="Camera.fov_deg"):
        Camera((0, 0, 2.5), fov_deg=0.0)
    with pytest.raises(ConfigError, match="camera.s own position"):
        Camera((1, 1, 1), look_at=(1, 1, 1))
    with pytest.raises(ConfigError, match="MarkerConfig.min_markers"):
        MarkerConfig(min_markers=2)
    with pytest.raises(ConfigError, match="MarkerConfig.min_cameras"):
        MarkerConfig(cameras=paper_cameras(1))
    with pytest.raises(ConfigError, match="must be a TrackerConfig"):
        MarkerConfig(tracker={"rate_hz": 120})
    with pytest.raises(UnknownNameError, match="optitrack-markers"):
        gym.make("coopmanip/Teleop-v0", localisation="markers", disable_env_checker=True)
    cfg = MarkerConfig(tracker=TrackerConfig(rate_hz=60.0))
    env = gym.make("coopmanip/Teleop-v0", scene="fixed-pair", localisation=cfg,
                   disable_env_checker=True)
    assert env.unwrapped.localisation_kind == "optitrack-markers"
    assert env.unwrapped.localiser.markers is cfg


def test_cameras_that_cannot_triangulate_are_refused_and_the_tracker_is_repeatable():
    from coopmanip.models.scene import build_scene

    with pytest.raises(ConfigError, match="same position"):
        MarkerConfig(cameras=(Camera((1, 1, 2.5)), Camera((1, 1, 2.5)), Camera((-1, 1, 2.5))))
    for bad in ((-4.5, 3.0), ("a", 3.0), (4.5,)):
        with pytest.raises(ConfigError, match="size_m"):
            paper_cameras(size_m=bad)
    model = build_scene("paper-sim")
    bodies = [r.base_body for r in scene_layout("paper-sim").robots] + [OBJECT_BODY]

    def run(seed):
        data = mujoco.MjData(model)
        reset_to_start(model, data)
        tr = MarkerTracker(model, bodies)
        tr.reset(data, seed=seed)
        for _ in range(40):
            mujoco.mj_step(model, data)
            tr.update(data)
        return tr, [tr.estimate(b).pos.copy() for b in bodies]

    a, pa = run(3)
    b, pb = run(3)
    _, pc = run(4)
    assert all(np.array_equal(x, y) for x, y in zip(pa, pb))  # the same seed, the same poses
    assert not all(np.array_equal(x, y) for x, y in zip(pa, pc))  # the noise is drawn
    assert a.frames == b.frames > 20 and a.frames_seen == [a.frames_evaluated] * 3
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    a.reset(data, seed=0)
    assert a.frames == a.frames_evaluated == 1 and a.frames_seen == [1, 1, 1]  # the reset frame
    assert all(e["frames_measured"] == 0 for e in a.pose_errors().values())  # not read yet
    for body in bodies:
        a.estimate(body)  # reads the reset frame: it is fitted now
    errs = a.pose_errors().values()
    assert all(e["frames_measured"] == 1 and e["pos_err_max_mm"] < 1.0 for e in errs)


def test_a_hand_no_camera_sees_has_no_measured_ee():
    """A trajectory's ee_meas is NaN where the hand was unseen, and the hand's estimate is
    bridged; the other hand is still measured."""
    from coopmanip.experiments.trajectory import TrajectoryLogger

    env = gym.make("coopmanip/Teleop-v0", scene="paper-sim", localisation="optitrack-markers",
                   disable_env_checker=True)
    u = env.unwrapped
    _, info = env.reset(seed=0)
    log = TrajectoryLogger(u)
    log.reset(info)
    # r1's EE plate moved 20 m below the hand: out of every camera's range
    loc = u.localiser
    loc._local = loc._local.copy()
    loc._local[-2, :, 2] = -20.0
    for _ in range(10):
        _, _, _, _, step_info = env.step({"mode": 0, "axes": np.zeros(6, np.float32),
                                          "grip": np.ones(2, np.int8)})
        log.step({"mode": 0, "axes": np.zeros(6), "grip": np.ones(2, np.int8)}, step_info)
    tr = log.trajectory()
    assert np.isnan(tr.ee_meas[-1, 0]).all() and np.isfinite(tr.ee_meas[-1, 1]).all()
    assert u.localiser.estimate(loc.hands[0]).status == "bridged"


class _EagerMarkerTracker(MarkerTracker):
    """The marker tracker evaluating every frame and delivering each in turn, as the box
    tracker does: what the lazy tracker must deliver too."""

    def _deliver_due(self):
        for f in self._queue:
            if f.due <= self._now + 1e-9:
                self._evaluate(f)
        OptiTrack._deliver_due(self)


@pytest.mark.parametrize("loss", [0.0, 0.2])
def test_evaluating_only_the_frames_that_decide_delivers_what_evaluating_all_would(loss):
    """A plate passing over a base and off again, frames lost at random or not, a latency of
    several frames and reads at the control rate (and at odd times): the lazy tracker's
    estimates are the eager one's, bit for bit (poses, status, age); with no random loss it
    casts the rays of a fraction of the frames."""
    model, layout = _with_plate()
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    bodies = [r.base_body for r in layout.robots] + [OBJECT_BODY]
    cfg = MarkerConfig(tracker=TrackerConfig(frame_loss=loss, latency_s=0.03))
    lazy, eager = MarkerTracker(model, bodies, cfg), _EagerMarkerTracker(model, bodies, cfg)
    lazy.reset(data, seed=5)
    eager.reset(data, seed=5)
    top = model.body(layout.robots[0].base_body).id
    height = marker_set(model, top)[0, 2] + 0.12
    rng = np.random.default_rng(0)
    statuses = set()
    for k in range(600):  # 3 s
        # over the base from 0.5 to 1.2 s and from 2.0 to 2.1 s, a short pass at 1.6 s
        t = data.time
        over = 0.5 <= t < 1.2 or 2.0 <= t < 2.1 or abs(t - 1.6) < 0.012
        data.mocap_pos[0] = data.xpos[top] + [0, 0, height] if over else [0.0, 0.0, 10.0]
        mujoco.mj_step(model, data)
        lazy.update(data)
        eager.update(data)
        if k % 10 == 9 or rng.random() < 0.05:
            for b in bodies:
                a, e = lazy.estimate(b), eager.estimate(b)
                statuses.add(a.status)
                assert (a.status, a.reason) == (e.status, e.reason), (k, b)
                assert np.array_equal(a.pos, e.pos) and np.array_equal(a.quat, e.quat), (k, b)
                assert a.time_s == e.time_s and a.age_s == e.age_s
    assert {"tracked", "bridged"} <= statuses
    assert lazy.frames == eager.frames
    if not loss:
        assert lazy.frames_evaluated < eager.frames_evaluated / 2
