"""Localisation: ground truth and the simulated optical tracker, on a tiny MuJoCo model of our
own (free bodies in zero gravity, moved by their joint velocities)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from coopmanip.errors import ConfigError, InvalidState, TrackingLost, UnknownNameError
from coopmanip.localisation import (
    KINDS,
    Dropout,
    GroundTruth,
    Localiser,
    OptiTrack,
    TrackerConfig,
    make_localiser,
)

XML = """
<mujoco>
  <option timestep="{dt}" gravity="0 0 0"/>
  <worldbody>
    <body name="a" pos="{ax} 0 0.5"><freejoint name="ja"/>
      <geom size="0.1" mass="1" contype="0" conaffinity="0"/></body>
    <body name="b" pos="0.5 0.5 0.5"><freejoint name="jb"/>
      <geom size="0.1" mass="1" contype="0" conaffinity="0"/></body>
  </worldbody>
</mujoco>
"""

QUIET = TrackerConfig(pos_noise_m=0.0, rot_noise_deg=0.0)


def _scene(dt: float = 0.002, ax: float = 0.0) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(XML.format(dt=dt, ax=ax))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _true_pose(model: mujoco.MjModel, data: mujoco.MjData, joint: str):
    # a free joint's qpos is its body's world pose (the body has no offset from the joint)
    adr = model.joint(joint).qposadr[0]
    return data.qpos[adr:adr + 3].copy(), data.qpos[adr + 3:adr + 7].copy()


def _set_vel(model, data, joint, lin_world, ang_body=(0.0, 0.0, 0.0)):
    adr = model.joint(joint).dofadr[0]
    data.qvel[adr:adr + 3] = lin_world
    data.qvel[adr + 3:adr + 6] = ang_body


def _rot_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(q1, q2)))))


def _yaw_of(q: np.ndarray) -> float:
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


# ---------------------------------------------------------------------------------------------
# configuration and construction


@pytest.mark.parametrize(("field", "value"), [
    ("rate_hz", 0.0), ("rate_hz", -5.0), ("rate_hz", 1e5), ("rate_hz", math.nan),
    ("rate_hz", "fast"), ("latency_s", -0.001), ("latency_s", 2.0),
    ("pos_noise_m", -1e-4), ("pos_noise_m", 1.0), ("rot_noise_deg", -0.1),
    ("rot_noise_deg", 45.0), ("max_loss_s", 0.0), ("max_loss_s", math.inf),
    ("velocity_window_s", 0.001), ("velocity_window_s", 5.0), ("seed", -1), ("seed", 1.5),
    ("volume", ((0.0, 1.0), (0.0, 1.0))), ("volume", ((1.0, 0.0), (0.0, 1.0), (0.0, 1.0))),
    ("volume", [(0.0, 1.0)] * 3), ("dropouts", [Dropout("a", 0.0, 1.0)]),
])
def test_bad_config_is_a_typed_error_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        TrackerConfig(**{field: value})


@pytest.mark.parametrize(("field", "value"), [
    ("start_s", -1.0), ("duration_s", 0.0), ("duration_s", math.nan), ("body", ""),
])
def test_bad_dropout_is_a_typed_error_naming_the_field(field, value):
    kw = {"body": "a", "start_s": 1.0, "duration_s": 0.5, field: value}
    with pytest.raises(ConfigError, match=field):
        Dropout(**kw)


def test_defaults_follow_the_paper():
    c = TrackerConfig()
    assert c.rate_hz == 120.0 and c.latency_s == 0.005
    assert c.pos_noise_m == 0.0003 and c.rot_noise_deg == 0.1
    sides = sorted(hi - lo for lo, hi in c.volume[:2])
    assert sides == [3.0, 4.5]  # the paper's 3 m x 4.5 m area, 2.5 m high
    assert c.volume[2] == (0.0, 2.5)
    for lo, hi in c.volume[:2]:
        assert lo == -hi  # centred on the world origin, where the scene's object sits


def test_factory_kinds_and_unknown_names():
    model, _ = _scene()
    assert isinstance(make_localiser("ground-truth", model, ["a"]), GroundTruth)
    tr = make_localiser("optitrack", model, ["a", "b"], seed=3)
    assert isinstance(tr, OptiTrack) and tr.config == TrackerConfig()
    cfg = TrackerConfig(rate_hz=60.0)
    tr = make_localiser(cfg, model, ("a",))
    assert isinstance(tr, OptiTrack) and tr.config is cfg
    for loc in (tr, make_localiser("ground-truth", model, ["a"])):
        assert isinstance(loc, Localiser)
    with pytest.raises(UnknownNameError, match="'ground-truth', 'optitrack'") as exc:
        make_localiser("vicon", model, ["a"])
    assert exc.value.valid == KINDS
    with pytest.raises(UnknownNameError, match="'a', 'b'"):
        make_localiser("optitrack", model, ["nope"])
    with pytest.raises(ConfigError, match="at least one"):
        make_localiser("optitrack", model, [])
    with pytest.raises(ConfigError, match="distinct"):
        make_localiser("optitrack", model, ["a", "a"])
    with pytest.raises(ConfigError, match="Dropout.body"):
        OptiTrack(model, ["a"], TrackerConfig(dropouts=(Dropout("b", 0.0, 1.0),)))
    with pytest.raises(UnknownNameError, match="tracked body"):
        make_localiser("optitrack", model, ["a"]).estimate("b")


# ---------------------------------------------------------------------------------------------
# ground truth


def test_ground_truth_is_the_pose_now_not_the_stale_xpos():
    model, data = _scene()
    gt = GroundTruth(model, ["a"])
    gt.reset(data)
    _set_vel(model, data, "ja", (0.3, -0.1, 0.0), (0.0, 0.0, 0.5))
    for _ in range(50):
        mujoco.mj_step(model, data)
        gt.update(data)
    est = gt.estimate("a")
    pos, quat = _true_pose(model, data, "ja")
    assert est.status == "tracked" and est.age_s == 0.0 and est.time_s == data.time
    np.testing.assert_allclose(est.pos, pos, atol=1e-12)
    np.testing.assert_allclose(est.quat, quat, atol=1e-12)
    # after mj_step, data.xpos is the previous step's pose: the estimate must not be that
    assert np.linalg.norm(data.xpos[model.body("a").id] - pos) > 1e-4
    assert est.yaw == pytest.approx(_yaw_of(quat))


# ---------------------------------------------------------------------------------------------
# the tracker


def _run(model, data, tr, seconds, each=None):
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        tr.update(data)
        if each is not None:
            each()


def test_noise_statistics_match_the_configuration():
    model, data = _scene()
    cfg = TrackerConfig(pos_noise_m=0.0005, rot_noise_deg=0.2)
    tr = OptiTrack(model, ["a", "b"], cfg, seed=1)
    tr.reset(data)
    truth = {n: _true_pose(model, data, j) for n, j in (("a", "ja"), ("b", "jb"))}
    dpos, angles, rotvec_z = [], [], []
    seen: set[float] = set()

    def grab():
        for name in ("a", "b"):
            est = tr.estimate(name)
            if (name, est.time_s) in seen:
                continue
            seen.add((name, est.time_s))
            p, q = truth[name]
            dpos.append(est.pos - p)
            angles.append(_rot_angle(est.quat, q))
            rotvec_z.append(_yaw_of(est.quat) - _yaw_of(q))

    _run(model, data, tr, 12.0, grab)
    dpos_a = np.array(dpos)
    assert len(dpos_a) > 2800  # 2 bodies x 120 Hz x 12 s
    std = dpos_a.std(axis=0)
    np.testing.assert_allclose(std, 0.0005, rtol=0.08)
    np.testing.assert_allclose(dpos_a.mean(axis=0), 0.0, atol=4 * 0.0005 / math.sqrt(2800))
    # angle ~ N(0, sigma) about a uniform axis: RMS angle = sigma, each axis sigma / sqrt(3)
    sigma = math.radians(0.2)
    assert math.sqrt(np.mean(np.square(angles))) == pytest.approx(sigma, rel=0.08)
    assert np.std(rotvec_z) == pytest.approx(sigma / math.sqrt(3.0), rel=0.1)


@pytest.mark.parametrize(("dt", "latency"), [(0.001, 0.005), (0.002, 0.0), (0.001, 0.0035)])
def test_delivered_pose_is_the_true_pose_latency_ago(dt, latency):
    model, data = _scene(dt=dt)
    cfg = TrackerConfig(pos_noise_m=0.0, rot_noise_deg=0.0, latency_s=latency)
    tr = OptiTrack(model, ["a"], cfg)
    tr.reset(data)
    _set_vel(model, data, "ja", (0.4, 0.2, 0.0), (0.0, 0.0, 1.0))
    history = {round(data.time, 9): _true_pose(model, data, "ja")}
    prev_t = [tr.estimate("a").time_s]
    checked = [0]

    def check():
        history[round(data.time, 9)] = _true_pose(model, data, "ja")
        est = tr.estimate("a")
        assert est.status == "tracked"
        # never from the future (the frame taken at reset is delivered at once, by design)
        assert est.time_s == 0.0 or est.time_s + latency <= data.time + 1e-9
        if est.time_s != prev_t[0]:  # just delivered: exactly `latency` old, up to one step
            prev_t[0] = est.time_s
            assert latency - 1e-9 <= est.age_s < latency + dt
            p, q = history[round(est.time_s, 9)]
            np.testing.assert_allclose(est.pos, p, atol=1e-12)
            np.testing.assert_allclose(est.quat, q, atol=1e-12)
            checked[0] += 1

    _run(model, data, tr, 1.0, check)
    assert checked[0] >= 118


@pytest.mark.parametrize(("rate", "dt"), [(120.0, 0.002), (120.0, 0.001), (60.0, 0.002)])
def test_samples_arrive_at_the_configured_rate(rate, dt):
    model, data = _scene(dt=dt)
    tr = OptiTrack(model, ["a"], TrackerConfig(rate_hz=rate))
    tr.reset(data)
    times = {tr.estimate("a").time_s}
    _run(model, data, tr, 2.0, lambda: times.add(tr.estimate("a").time_s))
    t = np.array(sorted(times))
    assert abs(len(t) - 2.0 * rate) <= 1
    gaps = np.diff(t)
    # each sample is taken at the first physics step at or after its nominal instant
    assert gaps.min() >= 1.0 / rate - dt - 1e-9 and gaps.max() <= 1.0 / rate + dt + 1e-9
    assert gaps.mean() == pytest.approx(1.0 / rate, rel=0.01)


def test_update_does_not_touch_the_callers_data():
    model, data = _scene()
    tr = OptiTrack(model, ["a", "b"])
    tr.reset(data)
    _set_vel(model, data, "ja", (0.5, 0.0, 0.0))
    for _ in range(30):
        mujoco.mj_step(model, data)
        before = (data.xpos.copy(), data.xquat.copy(), data.qpos.copy(), data.time)
        tr.update(data)
        assert np.array_equal(data.xpos, before[0]) and np.array_equal(data.xquat, before[1])
        assert np.array_equal(data.qpos, before[2]) and data.time == before[3]


def test_leaving_the_volume_bridges_then_loses_and_says_why():
    model, data = _scene(ax=1.0)
    cfg = TrackerConfig(volume=((-1.5, 1.5), (-2.0, 2.0), (0.0, 2.5)), max_loss_s=0.4)
    tr = OptiTrack(model, ["a", "b"], cfg, seed=2)
    tr.reset(data)
    _set_vel(model, data, "ja", (0.5, 0.0, 0.0))  # crosses x = 1.5 at t = 1 s
    log = []

    def rec():
        est = tr.estimate("a")
        log.append((data.time, est.status, est.pos.copy(), est.age_s, est.reason))
        assert tr.estimate("b").status == "tracked"  # the other body is unaffected

    _run(model, data, tr, 2.0, rec)
    first = {s: next(t for t, st, *_ in log if st == s) for s in ("bridged", "lost")}
    # the first frame outside is taken within a period (+ a physics step) after t = 1 s and
    # delivered latency_s later (rounded up to a physics step)
    assert 1.0 + cfg.latency_s < first["bridged"] <= 1.0 + 1 / 120 + cfg.latency_s + 2 * 0.002
    # lost once the newest seen frame is older than max_loss_s
    t_seen = next(t - age for t, st, _, age, _ in log if st == "bridged")
    assert cfg.max_loss_s < first["lost"] - t_seen <= cfg.max_loss_s + 0.002 + 1e-9
    for t, st, pos, age, reason in log:
        if st == "tracked":
            assert age <= cfg.latency_s + 1 / 120 + 0.002 + 1e-9 and reason == ""
        else:
            assert reason == "outside capture volume"
            assert (st == "lost") == (age > cfg.max_loss_s + 1e-9)
        if st == "bridged":  # constant-velocity prediction of a constant-velocity body
            assert abs(pos[0] - (1.0 + 0.5 * t)) < 0.002
    # lost: the prediction is held where it stood at max_loss_s, not extrapolated for ever
    lost = [pos for _, st, pos, *_ in log if st == "lost"]
    np.testing.assert_array_equal(lost[0], lost[-1])
    with pytest.raises(TrackingLost, match="outside capture volume"):
        tr.require("a")
    assert tr.require("b").status == "tracked"
    # back inside: tracked again
    _set_vel(model, data, "ja", (-2.0, 0.0, 0.0))
    _run(model, data, tr, 0.5)
    assert tr.estimate("a").status == "tracked"


def test_scripted_dropout_is_bridged_with_small_prediction_error():
    model, data = _scene()
    cfg = TrackerConfig(dropouts=(Dropout("a", 1.0, 0.5),))  # default noise
    tr = OptiTrack(model, ["a", "b"], cfg, seed=4)
    tr.reset(data)
    # constant velocity, not spinning (translating while spinning is not a constant body
    # twist, which is what the bridge assumes; arcs are tested below)
    _set_vel(model, data, "ja", (0.2, -0.1, 0.0))
    statuses, errs, yaw_errs = [], [], []

    def rec():
        est = tr.estimate("a")
        statuses.append(est.status)
        assert tr.estimate("b").status == "tracked"
        if est.status == "bridged":
            assert est.reason == "scripted dropout"
            p, q = _true_pose(model, data, "ja")
            errs.append(np.linalg.norm(est.pos - p))
            yaw_errs.append(abs(math.remainder(est.yaw - _yaw_of(q), 2 * math.pi)))

    _run(model, data, tr, 2.0, rec)
    assert "lost" not in statuses
    assert len(errs) == pytest.approx(0.5 / 0.002, abs=6)  # bridged for the dropout's length
    assert statuses[-1] == "tracked"
    assert max(errs) < 0.005 and math.degrees(max(yaw_errs)) < 0.5


def _drive_arc(model, data, v=0.2, w=0.3):
    # a base driving a circle: constant body twist (world-frame linear velocity turns with it)
    adr = model.joint("ja").qposadr[0]
    yaw = _yaw_of(data.qpos[adr + 3:adr + 7])
    _set_vel(model, data, "ja", (v * math.cos(yaw), v * math.sin(yaw), 0.0), (0.0, 0.0, w))


@pytest.mark.parametrize("odometry", [False, True])
def test_bridging_predicts_arcs_as_arcs(odometry):
    model, data = _scene(dt=0.001)
    cfg = TrackerConfig(pos_noise_m=0.0, rot_noise_deg=0.0,
                        dropouts=(Dropout("a", 1.0, 0.5),))
    tr = OptiTrack(model, ["a"], cfg)
    tr.reset(data)
    if odometry:
        tr.set_odometry("a", (0.2, 0.0, 0.0, 0.0, 0.0, 0.3))
    errs = []

    def rec():
        _drive_arc(model, data)
        est = tr.estimate("a")
        if est.status == "bridged":
            errs.append(np.linalg.norm(est.pos - _true_pose(model, data, "ja")[0]))

    _drive_arc(model, data)
    _run(model, data, tr, 1.6, rec)
    assert len(errs) > 450
    # a straight-line (constant world velocity) prediction would be 0.5 v w t^2 = 7.5 mm off;
    # with odometry what is left is the fitted anchor's chord bias, ~v w window^2 / 12
    assert max(errs) < (1e-4 if odometry else 1e-3)


def test_reset_with_the_same_seed_is_bit_reproducible():
    model, data = _scene()
    cfg = TrackerConfig(dropouts=(Dropout("a", 0.3, 0.2),))
    tr = OptiTrack(model, ["a", "b"], cfg)

    def episode(seed):
        mujoco.mj_resetData(model, data)
        mujoco.mj_forward(model, data)
        tr.reset(data, seed=seed)
        _set_vel(model, data, "ja", (0.3, 0.1, 0.0), (0.0, 0.0, 0.5))
        out = []
        _run(model, data, tr, 0.8, lambda: out.append(
            np.concatenate([tr.estimate("a").pos, tr.estimate("b").quat])))
        return np.array(out)

    first = episode(7)
    assert np.array_equal(first, episode(7))
    assert not np.array_equal(first, episode(8))
    # a fresh tracker with the same seed gives the same stream too
    tr = OptiTrack(model, ["a", "b"], cfg, seed=7)
    assert np.array_equal(first, episode(None))


def test_first_update_resets_and_time_must_not_go_backwards():
    model, data = _scene()
    tr = OptiTrack(model, ["a"], QUIET)
    assert tr.estimate("a").status == "lost"  # nothing measured yet
    with pytest.raises(TrackingLost, match="never measured"):
        tr.require("a")
    mujoco.mj_step(model, data)
    tr.update(data)
    est = tr.estimate("a")
    assert est.status == "tracked" and est.time_s == data.time
    _run(model, data, tr, 0.1)
    data.time = 0.0
    with pytest.raises(InvalidState, match="backwards"):
        tr.update(data)
    tr.reset(data)
    tr.update(data)
    assert tr.estimate("a").time_s == 0.0


def test_body_outside_the_volume_at_reset_is_lost():
    model, data = _scene(ax=3.0)
    tr = OptiTrack(model, ["a", "b"])
    tr.reset(data)
    est = tr.estimate("a")
    assert est.status == "lost" and est.reason == "never measured (outside capture volume)"
    assert np.all(np.isnan(est.pos))
    assert tr.estimate("b").status == "tracked"


def test_odometry_is_checked():
    model, _ = _scene()
    tr = OptiTrack(model, ["a"])
    with pytest.raises(InvalidState, match="odometry"):
        tr.set_odometry("a", (0.1, 0.0, 0.0))
    with pytest.raises(InvalidState, match="odometry"):
        tr.set_odometry("a", (math.nan,) * 6)
    with pytest.raises(UnknownNameError):
        tr.set_odometry("z", None)
    tr.set_odometry("a", None)


# ---------------------------------------------------------------------------------------------
# the tracker's shortcuts must not change what it reports

XML_CHAINS = """
<mujoco>
  <option timestep="0.002" gravity="0 0 0"/>
  <worldbody>
    <body name="a" pos="0 0 0.5"><freejoint name="ja"/>
      <geom size="0.1" mass="1" contype="0" conaffinity="0"/>
      <body name="a_ee" pos="0.3 0 0.1" euler="10 20 30"><joint type="hinge" axis="0 1 0"/>
        <geom size="0.05" mass="0.2" contype="0" conaffinity="0"/></body></body>
    <body name="base" pos="-0.5 0.2 0.1" euler="0 0 40">
      <joint type="slide" axis="1 0 0" ref="0.3"/><joint type="slide" axis="0 1 0"/>
      <joint type="hinge" axis="0.1 0.2 1" pos="0.05 0 0"/>
      <geom size="0.1" mass="1" contype="0" conaffinity="0"/>
      <body name="head" pos="0 0 0.3"><joint type="ball"/>
        <geom size="0.05" mass="0.2" contype="0" conaffinity="0"/></body></body>
    <body name="marker" mocap="true" pos="0 1 1"><geom size="0.05" contype="0" conaffinity="0"/>
    </body>
    <body name="other" pos="1 1 1"><freejoint/>
      <geom size="0.1" mass="1" contype="0" conaffinity="0"/></body>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize("bodies", [("a", "other"), ("a_ee", "a"), ("head", "marker", "base")])
def test_tracked_pose_is_the_kinematics_pose_bit_for_bit(bodies):
    # the tracker reads free bodies' poses from qpos (("a", "other")) and runs the kinematics
    # of the tracked chains alone otherwise: the poses must be mj_kinematics' of the whole
    # scene, bit for bit, not normalised quaternions included
    model = mujoco.MjModel.from_xml_string(XML_CHAINS)
    data, full = mujoco.MjData(model), mujoco.MjData(model)
    cfg = TrackerConfig(pos_noise_m=0.0, rot_noise_deg=0.0, latency_s=0.0,
                        volume=((-50.0, 50.0), (-50.0, 50.0), (-50.0, 50.0)))
    tr, gt = OptiTrack(model, bodies, cfg), GroundTruth(model, bodies)
    tr.reset(data)
    rng = np.random.default_rng(3)
    for k in range(1, 120):
        data.time = k / 120.0  # a frame at every call, delivered at once
        data.qpos[:] = rng.normal(size=model.nq) * 10.0 ** rng.uniform(-3.0, 1.0)
        data.mocap_pos[:] = rng.normal(size=3)
        data.mocap_quat[:] = rng.normal(size=4)
        tr.update(data)
        gt.update(data)
        full.qpos[:], full.mocap_pos[:], full.mocap_quat[:] = (data.qpos, data.mocap_pos,
                                                               data.mocap_quat)
        mujoco.mj_kinematics(model, full)
        for name in bodies:
            i = model.body(name).id
            for e in (tr.estimate(name), gt.estimate(name)):
                assert e.status == "tracked" and e.time_s == data.time
                assert e.pos.tobytes() == full.xpos[i].tobytes()
                assert e.quat.tobytes() == full.xquat[i].tobytes()


@pytest.mark.parametrize("chunks", [(1,), (2,), (3,), (1, 3)])
def test_updates_after_chunks_of_physics_steps_sample_at_the_call(chunks):
    # update() after chunks of physics steps (sizes cycling through `chunks`): a frame is the
    # state at the first call at or after a rate_hz grid point (one per call: grid points
    # passed in between are skipped, not caught up), delivered at the first call latency_s on
    dt = 0.005
    model, data = _scene(dt=dt)
    cfg = TrackerConfig(pos_noise_m=0.0, rot_noise_deg=0.0)  # 120 Hz, 5 ms
    tr = OptiTrack(model, ["a"], cfg)
    tr.reset(data)
    _set_vel(model, data, "ja", (0.4, 0.2, 0.0), (0.0, 0.0, 1.0))
    truth = {0.0: _true_pose(model, data, "ja")}
    frames, grid = [0.0], 1
    call_steps = set(np.cumsum(np.resize(chunks, 600)).tolist())
    for step in range(1, 601):  # 3 s
        mujoco.mj_step(model, data)
        if step not in call_steps:
            continue
        t = data.time
        truth[t] = _true_pose(model, data, "ja")
        if t >= grid / cfg.rate_hz - 1e-9:
            frames.append(t)
            while grid / cfg.rate_hz <= t + 1e-9:
                grid += 1
        tr.update(data)
        est = tr.estimate("a")
        newest = max(f for f in frames if f + cfg.latency_s <= t + 1e-9 or f == 0.0)
        assert est.status == "tracked" and est.time_s == newest
        assert est.age_s == pytest.approx(t - newest, abs=1e-12)
        p, q = truth[newest]
        mujoco.mju_normalize4(q)  # as the kinematics does
        assert np.array_equal(est.pos, p) and np.array_equal(est.quat, q)
    # one frame per call at most: 120 Hz when calls are 5 ms apart, one per call at 10, 15 ms
    if len(chunks) == 1:
        assert len(frames) - 1 == {1: 360, 2: 300, 3: 200}[chunks[0]]


def test_reading_rarely_reports_what_reading_every_step_does():
    # deliveries wait for the next read and estimates are cached: neither may change results
    model, data = _scene()
    cfg = TrackerConfig(dropouts=(Dropout("a", 0.5, 0.3), Dropout("b", 0.9, 1.3)))
    often, rarely = OptiTrack(model, ["a", "b"], cfg, seed=5), OptiTrack(model, ["a", "b"],
                                                                          cfg, seed=5)
    often.reset(data)
    rarely.reset(data)
    _set_vel(model, data, "ja", (0.2, -0.1, 0.0), (0.0, 0.0, 0.4))
    _set_vel(model, data, "jb", (-0.1, 0.0, 0.0))
    statuses = set()
    for step in range(1, 1501):
        mujoco.mj_step(model, data)
        often.update(data)
        rarely.update(data)
        for name in ("a", "b"):
            e = often.estimate(name)
            assert often.estimate(name) is e  # cached until the time moves
            assert not e.pos.flags.writeable and not e.quat.flags.writeable
            if step % 97 == 0:  # also longer apart than the tracker keeps undelivered frames
                r = rarely.estimate(name)
                statuses.add(e.status)
                assert (r.status, r.reason, r.time_s, r.age_s) == (e.status, e.reason,
                                                                   e.time_s, e.age_s)
                if e.status == "tracked":
                    assert np.array_equal(r.pos, e.pos) and np.array_equal(r.quat, e.quat)
                else:  # predicted to now in fewer steps: rounding apart
                    np.testing.assert_allclose(r.pos, e.pos, rtol=0, atol=1e-12)
                    np.testing.assert_allclose(r.quat, e.quat, rtol=0, atol=1e-12)
    assert statuses == {"tracked", "bridged", "lost"}


def test_random_frame_loss_hides_that_fraction_of_frames_and_keeps_the_noise_stream():
    model, data = _scene()
    model2, data2 = _scene()
    lossy = OptiTrack(model, ["a", "b"], TrackerConfig(frame_loss=0.05), seed=3)
    clean = OptiTrack(model2, ["a", "b"], TrackerConfig(), seed=3)
    lossy.reset(data)
    clean.reset(data2)
    seen: dict[str, dict[float, np.ndarray]] = {"a": {}, "b": {}}
    every: dict[str, dict[float, np.ndarray]] = {"a": {}, "b": {}}
    reasons = set()
    for _ in range(round(20.0 / model.opt.timestep)):  # 20 s: 2400 frames at 120 Hz
        for m, d in ((model, data), (model2, data2)):
            mujoco.mj_step(m, d)
        lossy.update(data)
        clean.update(data2)
        for name in seen:
            est, ref = lossy.estimate(name), clean.estimate(name)
            assert ref.status == "tracked"
            every[name][ref.time_s] = ref.pos
            if est.status == "tracked":
                seen[name][est.time_s] = est.pos
            else:
                assert est.status == "bridged"  # one frame lost is bridged, never lost
                reasons.add(est.reason)
    assert reasons == {"frame lost"}
    for name in seen:
        frames = len(every[name])
        assert frames == pytest.approx(2400, abs=2)
        assert 1.0 - len(seen[name]) / frames == pytest.approx(0.05, abs=0.015)
        # a frame that is seen carries the noise it carries without the loss, bit for bit
        assert all(np.array_equal(p, every[name][t]) for t, p in seen[name].items())
    for bad in (0.7, -0.1, float("nan")):
        with pytest.raises(ConfigError, match="frame_loss"):
            TrackerConfig(frame_loss=bad)


def test_the_reset_frame_is_never_lost_at_random():
    model, data = _scene()
    tr = OptiTrack(model, ["a", "b"], TrackerConfig(frame_loss=0.5))
    for seed in range(50):
        tr.reset(data, seed=seed)
        assert tr.estimate("a").status == tr.estimate("b").status == "tracked"
