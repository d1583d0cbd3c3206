"""The legged trunk's state estimator: the gait on the robot's own sensors, not the free joint.

Real physics throughout: the estimate is held against the simulator's state, and a run whose
free-joint readings are corrupted before the controllers see them must be the same run.
"""

from __future__ import annotations

import copy
import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import coopmanip  # noqa: F401
from coopmanip.controllers import bases
from coopmanip.controllers.estimation import (
    ESTIMATORS,
    EstimatorConfig,
    SensorNoise,
    TrunkEstimator,
    check_estimator,
)
from coopmanip.controllers.locomotion import LeggedController
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.geometry import yaw_of_mat
from coopmanip.localisation import Dropout, TrackerConfig


def _group5_full_stick(env) -> list[dict]:
    """Group 5 (the whole team with the object) at full stick: 2 s forward, 2 s full yaw, 2 s
    sideways and yaw together, 2 s back."""
    u = env.unwrapped
    mode = max((m for m in u.modes if m.group == 5), key=lambda m: len(m.bases))
    grip = np.ones(len(u.layout.robots), np.int8)
    out = []
    for axes in ([1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1], [0, 1, 0, 0, 0, -1],
                 [-1, 0, 0, 0, 0, 0]):
        out += [{"mode": mode.id, "axes": np.array(axes, np.float32), "grip": grip}] * 40
    return out


#: what the simulator derives from the bodies' poses and velocities: every body's, site's and
#: geom's pose, the centre-of-mass quantities, velocities, forces and bias torques
DERIVED = ("xpos", "xquat", "xmat", "xipos", "ximat", "xanchor", "xaxis", "site_xpos",
           "site_xmat", "geom_xpos", "geom_xmat", "subtree_com", "cinert", "cvel", "cdof",
           "cdof_dot", "cacc", "cfrc_int", "cfrc_ext", "qfrc_bias", "qacc", "subtree_linvel",
           "subtree_angmom")


def _shadow(data, free_q, free_v, keep_sensors: bool):
    """A copy of ``data`` whose free joints' ``qpos``/``qvel`` and everything derived from
    the state (:data:`DERIVED`) read NaN; the joint encoders' entries (the hinges' ``qpos`` and
    ``qvel``), the time and, with ``keep_sensors``, ``sensordata`` (the IMU) stay."""
    shadow = copy.copy(data)
    for q in free_q:
        shadow.qpos[q] = np.nan
    for v in free_v:
        shadow.qvel[v] = np.nan
    for name in DERIVED:
        getattr(shadow, name)[...] = np.nan
    if not keep_sensors:
        shadow.sensordata[:] = np.nan
    return shadow


def _run(estimator, corrupt: bool, seed: int = 3) -> tuple[np.ndarray, str]:
    """The trunks' and the object's poses at every step of the full-stick run, and how the
    episode ended. ``corrupt``: the legged gaits compute on copies of the simulation in which
    the free joints and everything derived from the state read NaN (they get the sensors'
    readings instead), and the trunk estimators update on such copies that keep the IMU's
    readings and the leg encoders (the sensors: the mount force/torque sensor and the tracker
    read the simulation itself)."""
    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", estimator=estimator,
                   disable_env_checker=True)
    u = env.unwrapped
    m = u.model
    free_q = [slice(int(m.jnt_qposadr[j]), int(m.jnt_qposadr[j]) + 7) for j in range(m.njnt)
              if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    free_v = [slice(int(m.jnt_dofadr[j]), int(m.jnt_dofadr[j]) + 6) for j in range(m.njnt)
              if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    orig_compute = LeggedController.compute
    orig_update = TrunkEstimator.update

    def compute(self, data, *args, **kwargs):
        shadow = _shadow(data, free_q, free_v, keep_sensors=False)
        out = orig_compute(self, shadow, *args, **kwargs)
        data.ctrl[:] = shadow.ctrl
        self._bound_data = None  # the shadow goes; bind again next time
        return out

    def update(self, data):
        return orig_update(self, _shadow(data, free_q, free_v, keep_sensors=True))

    env.reset(seed=seed)
    poses, end = [], ""
    try:
        if corrupt:
            LeggedController.compute = compute
            TrunkEstimator.update = update
        for a in _group5_full_stick(env):
            _, _, term, trunc, info = env.step(a)
            poses.append(np.concatenate([u.data.xpos[1:].ravel(), u.data.xquat[1:].ravel()]))
            if term or trunc:
                end = info["termination"]
                break
    finally:
        LeggedController.compute = orig_compute
        TrunkEstimator.update = orig_update
        env.close()
    return np.array(poses), end


def test_with_the_kalman_estimator_no_controller_reads_the_free_joints():
    clean, end = _run("kalman", corrupt=False)
    assert end == "" and len(clean) == 160
    dirty, end_dirty = _run("kalman", corrupt=True)
    # the same run, bit for bit: nothing the controllers computed came from the free joints
    # or from anything the simulator derives from them
    assert end_dirty == ""
    np.testing.assert_array_equal(dirty, clean)


def test_with_ground_truth_the_gait_reads_the_free_joints():
    # the corruption above is seen where the gait reads the free joint (the test can fail):
    # its torques go NaN (MuJoCo warns and resets the state) and the run is another one
    clean, _ = _run("ground-truth", corrupt=False)
    dirty, end = _run("ground-truth", corrupt=True)
    assert end != "" or dirty.shape != clean.shape or not np.array_equal(dirty, clean)


def test_the_estimator_option():
    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", disable_env_checker=True)
    u = env.unwrapped
    assert u.estimator == "kalman"  # the default
    legged = [d for d in u.drivers if isinstance(d, bases.LeggedDriver)]
    assert len(legged) == 2 and all(isinstance(d.estimator, TrunkEstimator) for d in legged)
    env.close()
    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", estimator="ground-truth",
                   disable_env_checker=True)
    assert env.unwrapped.estimator == "ground-truth"
    assert all(d.estimator is None for d in env.unwrapped.drivers
               if isinstance(d, bases.LeggedDriver))
    env.close()
    cfg = EstimatorConfig(use_tracker=False, noise=SensorNoise.exact())
    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", estimator=cfg,
                   disable_env_checker=True)
    assert env.unwrapped.estimator == "kalman"
    assert all(d.estimator.config is cfg for d in env.unwrapped.drivers
               if isinstance(d, bases.LeggedDriver))
    env.close()
    with pytest.raises(UnknownNameError, match="kalman"):
        gym.make("coopmanip/Teleop-v0", estimator="ekf", disable_env_checker=True)
    with pytest.raises(ConfigError, match="EstimatorConfig"):
        check_estimator(3)
    with pytest.raises(ConfigError, match="tracker_position_noise"):
        EstimatorConfig(tracker_position_noise=0.0)
    with pytest.raises(ConfigError, match="gyro_offset"):
        SensorNoise(gyro_offset=-1.0)
    assert ESTIMATORS == ("kalman", "ground-truth")


def _walk_errors(estimator, seconds: float = 8.0, localisation="optitrack"):
    """Per gait update of r1 while the team walks and turns at full stick: the estimate's
    error against the simulator (horizontal velocity norm [m/s], vertical velocity [m/s],
    height [m], tilt [deg], heading [deg]) and the run's end."""
    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", estimator=estimator,
                   localisation=localisation, disable_env_checker=True)
    u = env.unwrapped
    drv = next(d for d in u.drivers if d.robot == "r1")
    c = drv.controller
    errs = []
    orig = bases.LeggedDriver.apply

    def apply(self, data, state=None):
        due = self.controller.due(data.time)
        orig(self, data, state)
        if due and self is drv:
            s = self.estimator.state
            qa, va = c._root_q, c._root_v
            R = data.xmat[c.trunk].reshape(3, 3)
            Re = np.empty(9)
            mujoco.mju_quat2Mat(Re, s.quat)
            Re = Re.reshape(3, 3)
            tilt = math.degrees(math.acos(min(1.0, float(R[:, 2] @ Re[:, 2]))))
            head = math.degrees(abs((yaw_of_mat(Re) - yaw_of_mat(R) + math.pi)
                                    % (2 * math.pi) - math.pi))
            dv = s.lin_vel - data.qvel[va : va + 3]
            errs.append((float(np.linalg.norm(dv[:2])), abs(float(dv[2])),
                         abs(float(s.pos[2] - data.qpos[qa + 2])), tilt, head))

    env.reset(seed=5)
    end = ""
    bases.LeggedDriver.apply = apply
    try:
        steps = _group5_full_stick(env)
        for a in steps[: int(seconds * 20)]:
            _, _, term, trunc, info = env.step(a)
            if term or trunc:
                end = info["termination"]
                break
    finally:
        bases.LeggedDriver.apply = orig
        env.close()
    return np.array(errs), end


def test_the_estimate_follows_the_trunk_within_its_noise():
    e, end = _walk_errors("kalman")
    assert end == ""
    rms = np.sqrt((e ** 2).mean(0))
    assert rms[0] < 0.03, f"horizontal velocity error RMS {rms[0]:.4f} m/s"
    assert rms[1] < 0.03, f"vertical velocity error RMS {rms[1]:.4f} m/s"
    assert rms[2] < 0.005, f"height error RMS {rms[2]:.4f} m"
    assert rms[3] < 0.5, f"tilt error RMS {rms[3]:.3f} deg"
    assert rms[4] < 0.5, f"heading error RMS {rms[4]:.3f} deg"
    # and it is an estimate, with the sensors' noise in it, not the simulator's state
    assert rms[0] > 1e-3 and rms[3] > 1e-3


def test_the_estimator_carries_the_gait_through_a_tracking_loss():
    # r1's trunk unseen by the tracker for 2 s while the team walks and turns: the filter
    # goes on on the IMU and the legs. Horizontally the legs hold the velocity; vertically a
    # stance foot's contact gives under its changing load and the legs' reading is biased
    # (about 5 cm/s down, which the gait's height loop, relative to its stance feet, barely
    # feels); the tilt rests on the accelerometer, offset by up to its 20 mg (1.1 deg).
    loc = TrackerConfig(volume=((-6.0, 6.0), (-6.0, 6.0), (0.0, 2.5)),
                        dropouts=(Dropout("r1/trunk", 2.0, 2.0),), max_loss_s=3.0)
    e, end = _walk_errors("kalman", seconds=6.0, localisation=loc)
    assert end == ""
    lost, seen = e[200:400], e[:200]  # 2 s to 4 s: the updates at 100 Hz
    rms = np.sqrt((lost ** 2).mean(0))
    assert rms[0] < 0.04, f"horizontal velocity error RMS {rms[0]:.4f} m/s"
    assert rms[1] < 0.1, f"vertical velocity error RMS {rms[1]:.4f} m/s"
    assert lost[:, 3].max() < 2.5, "tilt [deg]"
    # the loss is felt: the estimate is worse than while the tracker sees the trunk
    assert rms[1] > 2 * np.sqrt((seen[:, 1] ** 2).mean())


def _standing_estimator(noise: SensorNoise, seed: int = 0):
    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", disable_env_checker=True)
    u = env.unwrapped
    env.reset(seed=0)
    drv = next(d for d in u.drivers if isinstance(d, bases.LeggedDriver))
    est = TrunkEstimator(u.model, drv.controller, EstimatorConfig(noise=noise), u.localiser,
                         drv.layout.base_body)
    est.reset(u.data, seed=seed)
    return env, est


def test_the_imu_noise_has_the_stated_density():
    noise = SensorNoise()
    env, est = _standing_estimator(noise)
    d = env.unwrapped.data
    g = est._gyro_adr
    true = d.sensordata[g : g + 3].copy()
    reads = []
    for _ in range(3000):  # 2 physics steps per reading, as between two gait updates
        est.sample(d)
        est.sample(d)
        gyro, acc, _ = est._imu(d, est._noise().tolist())
        reads.append(np.array(gyro) - true)
    env.close()
    r = np.array(reads)
    h = float(env.unwrapped.model.opt.timestep)
    expected = noise.gyro_noise_density / math.sqrt(h) / math.sqrt(2)
    assert r.std(0) == pytest.approx([expected] * 3, rel=0.1)
    # the mean is the turn-on offset, of the order of its 1 deg/s deviation
    assert np.all(np.abs(r.mean(0)) < 4 * noise.gyro_offset)
    assert np.all(np.abs(r.mean(0) - est._gyro_bias) < 4 * expected / math.sqrt(3000))


def test_the_encoders_are_quantised():
    noise = SensorNoise()
    env, est = _standing_estimator(noise)
    q, qd = est._read_encoders(env.unwrapped.data, est._noise().tolist())
    env.close()
    steps = np.array(q) / noise.encoder_resolution_rad
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
