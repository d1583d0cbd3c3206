"""State estimation of a legged trunk: simulated IMU and encoders, and a Kalman filter.

With ``estimator='kalman'`` (the env's default) the gait of a legged base
(:class:`~coopmanip.controllers.locomotion.LeggedController`) no longer reads its trunk's
free joint. It reads what the robot's own sensors give, through :class:`TrunkEstimator`:

Sensors (:class:`SensorNoise`), sampled at every physics step from the simulator's sensors
(``<prefix>imu_gyro`` and ``<prefix>imu_acc`` at the trunk origin, the leg joints):

- gyro: white noise of density 0.014 deg/s/sqrt(Hz), and a turn-on zero-rate offset of
  1 deg/s (standard deviation per axis) that drifts as a random walk of 1e-5 rad/s/sqrt(s);
  before an episode the robot stands still for ``calibration_s`` (2 s) and the estimator takes
  the mean gyro reading as its offset, so what is left is that mean's noise;
- accelerometer: white noise of 175 ug/sqrt(Hz), and a turn-on zero-g offset of 20 mg per
  axis (not calibrated);
- encoders: the angle rounded to ``encoder_resolution_rad`` (1e-4 rad) plus white noise
  of 5e-5 rad, the joint velocity with white noise of 0.02 rad/s.

The IMU figures are the Bosch BMI088's data-sheet values (a 6-axis MEMS IMU of the class in
A1/Aliengo-size robots): gyro noise density 0.014 deg/s/sqrt(Hz), typical zero-rate offset
+-1 deg/s; accelerometer noise density 175 ug/sqrt(Hz), typical zero-g offset +-20 mg. The
encoder figures are our assumption for a rotor encoder behind the joint reduction (a 15-bit
encoder behind a 9:1 gear resolves 2.1e-5 rad; we round five times coarser).
Discrete white noise at the sample period ``h`` has the standard deviation
``density / sqrt(h)``.

Estimator (:class:`TrunkEstimator`), at every gait update (100 Hz):

1. attitude: the gyro (less its estimated offset) integrated; its tilt corrected towards the
   accelerometer's gravity direction (the trunk's own acceleration, from the velocity
   estimate, taken out first), slowly (``tilt_gain``); and, where the optical tracker sees the
   trunk, the whole attitude corrected towards the tracker's (delayed by its age, ``tracker_gain``
   with an integral term on the gyro offset);
2. position and velocity: a linear Kalman filter fusing the accelerometer with leg
   kinematics, as the open MIT Cheetah / Unitree controllers do, here without their feet's
   positions in the state (they cost more than the gait update itself in Python, and the
   gait's height and footholds are relative to its stance feet anyway). State: the trunk's
   position and velocity in the world and the accelerometer's offset, per axis; one 3 x 3
   covariance for x and y (their noise is the same), one for z. Prediction by the
   accelerometer (turned to the world with the
   attitude, gravity added); measurements: the trunk velocity that keeps each stance foot
   (by the gait's contact schedule) still, from the leg's kinematics and encoders, weighted
   by how far the foot is through its stance (``trust_window``), as one weighted mean; and
   the tracker's position where it sees the trunk (``p - age * v``: its measurement is
   ``age`` old). Without the tracker the position is the integrated velocity and drifts.

The gait gets a :class:`~coopmanip.controllers.locomotion.BaseState` and a
:class:`~coopmanip.controllers.locomotion.LegReading` (the noisy encoders, and the legs' bias
torques worked out from them and the estimate in a private ``MjData``), and never the free
joint's ``qpos``/``qvel``. The mount force/torque sensor is simulated from the physics state
(as the IMU is) and read in the trunk frame.

``estimator='ground-truth'`` keeps the gait on the free joint and exact encoders (the
labelled ideal). Only legged bases at ``'gait'`` fidelity have an estimator; planar
(``'ideal'``) and wheeled bases are driven as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from coopmanip.controllers.locomotion import BaseState, LeggedController, LegReading
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.geometry import quat_rows
from coopmanip.validate import check_int, check_real

__all__ = ["ESTIMATORS", "EstimatorConfig", "SensorNoise", "TrunkEstimator",
           "check_estimator"]

#: the estimator kinds an env takes
ESTIMATORS = ("kalman", "ground-truth")

_G = 9.81


@dataclass(frozen=True)
class SensorNoise:
    """The legged robot's sensors (see the module docstring for the figures' sources).

    Attributes:
        gyro_noise_density: gyro white noise [rad/s/sqrt(Hz)].
        gyro_offset: standard deviation of the gyro's turn-on offset, per axis [rad/s].
        gyro_walk: random walk of the offset [rad/s/sqrt(s)].
        calibration_s: standing-still time over which the offset is measured before an
            episode [s] (0: not calibrated, the estimator starts from a zero offset).
        accel_noise_density: accelerometer white noise [m/s^2/sqrt(Hz)].
        accel_offset: standard deviation of the accelerometer's offset, per axis [m/s^2].
        encoder_resolution_rad: joint angle quantum [rad] (0: none).
        encoder_noise_rad: joint angle white noise [rad].
        encoder_velocity_noise: joint velocity white noise [rad/s].
    """

    gyro_noise_density: float = math.radians(0.014)
    gyro_offset: float = math.radians(1.0)
    gyro_walk: float = 1e-5
    calibration_s: float = 2.0
    accel_noise_density: float = 175e-6 * _G
    accel_offset: float = 0.020 * _G
    encoder_resolution_rad: float = 1e-4
    encoder_noise_rad: float = 5e-5
    encoder_velocity_noise: float = 0.02

    def __post_init__(self) -> None:
        for name in ("gyro_noise_density", "gyro_offset", "gyro_walk", "calibration_s",
                     "accel_noise_density", "accel_offset", "encoder_resolution_rad",
                     "encoder_noise_rad", "encoder_velocity_noise"):
            check_real("SensorNoise", name, getattr(self, name), 0.0, 1e3)

    @classmethod
    def exact(cls) -> SensorNoise:
        """Noiseless sensors (no offsets, no quantum): to see the estimator's own error."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class EstimatorConfig:
    """:class:`TrunkEstimator`'s sensors and filter settings.

    Attributes:
        noise: the sensors.
        use_tracker: fuse the optical tracker's trunk pose (where it sees the trunk).
        tilt_gain: how fast the tilt follows the accelerometer [1/s].
        tracker_gain: how fast the attitude follows the tracker [1/s]; the gyro offset's
            integral gain is a quarter of its square (a critically damped loop).
        tracker_rate_hz: how often the tracker's pose is fused, at most [Hz] (its frames come
            at 120 Hz; a read at the env's 20 Hz control steps is the one the team's
            controllers make anyway, a read between them costs about as much as the filter's
            own update).
        bias_every: the legs' bias torques are worked out at every this many updates (2: at
            50 Hz; in 10 ms a swinging leg's gravity torque changes by about 2%) and held in
            between.
        accel_process: the velocity's process noise [m/s^2/sqrt(Hz)] (the accelerometer's
            error in the world, the filter's model error).
        position_process: the position's process noise [m/sqrt(s)].
        offset_process: the accelerometer offset's random walk in the world [m/s^2/sqrt(s)]
            (it turns with the trunk).
        offset_start: the offset's standard deviation at the start [m/s^2].
        foot_velocity_noise: the error of the trunk velocity from a stance foot [m/s].
        vertical_velocity_factor: how much larger that error is vertically (a foot's rubber
            and the contact give under a changing load).
        tracker_position_noise: the tracker position's error [m].
        trust_window: the fraction of a stance phase, at its start and at its end, over which
            a foot's velocity is trusted less (a landing foot still moves, a lifting one
            unloads): its noise variance is ``1 + suspect * (1 - trust)`` times the nominal,
            ``trust`` rising linearly from 0 to 1 over the window (as the MIT Cheetah
            filter weighs its feet).
        suspect: that variance factor's largest extra (at ``trust = 0``).
        ground_after_s: how long the tracker must have been silent before the height is held
            to the ground level instead [s].
        ground_height_noise: the error of that height [m] (uneven ground, the feet's give).
        ground_filter_s: how slowly the ground level follows the tracker's height [s].
        ground_correlation_s: how long that height's error lasts [s] (its variance counts
            once over this time).
        velocity_gate: the legs' velocity further than this many standard deviations from
            the prediction counts as if it were at that distance (a slipping or bouncing
            foot); 0: no gate.
    """

    noise: SensorNoise = SensorNoise()
    use_tracker: bool = True
    tilt_gain: float = 0.5
    tracker_gain: float = 4.0
    tracker_rate_hz: float = 20.0
    bias_every: int = 2
    accel_process: float = 0.1
    position_process: float = 0.002
    offset_process: float = 0.01
    offset_start: float = 0.3
    foot_velocity_noise: float = 0.05
    vertical_velocity_factor: float = 4.0
    tracker_position_noise: float = 0.002
    trust_window: float = 0.2
    suspect: float = 100.0
    velocity_gate: float = 3.0
    ground_after_s: float = 0.1
    ground_height_noise: float = 0.02
    ground_filter_s: float = 1.0
    ground_correlation_s: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.noise, SensorNoise):
            raise ConfigError(f"EstimatorConfig.noise must be a SensorNoise, got {self.noise!r}")
        check_int("EstimatorConfig", "bias_every", self.bias_every, 1, 10)
        for name in ("tilt_gain", "tracker_gain", "tracker_rate_hz", "accel_process",
                     "position_process", "offset_process", "offset_start", "foot_velocity_noise",
                     "vertical_velocity_factor",
                     "tracker_position_noise", "trust_window", "suspect", "velocity_gate",
                     "ground_after_s", "ground_height_noise", "ground_filter_s",
                     "ground_correlation_s"):
            check_real("EstimatorConfig", name, getattr(self, name), 0.0, 1e4)
        for name in ("tracker_rate_hz", "foot_velocity_noise", "tracker_position_noise",
                     "ground_height_noise",
                     "ground_filter_s"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"EstimatorConfig.{name} must be > 0 (a measurement noise)")


def check_estimator(value: object) -> tuple[str, EstimatorConfig | None]:
    """The estimator kind and config of an env's ``estimator`` option: ``'kalman'``,
    ``'ground-truth'`` or an :class:`EstimatorConfig` (a Kalman filter with those settings).

    Raises:
        ConfigError: anything else (naming what is allowed).
    """
    if isinstance(value, EstimatorConfig):
        return "kalman", value
    if isinstance(value, str) and value in ESTIMATORS:
        return value, (EstimatorConfig() if value == "kalman" else None)
    if isinstance(value, str):
        raise UnknownNameError("estimator", value, ESTIMATORS)
    raise ConfigError(f"estimator must be one of {', '.join(ESTIMATORS)} or an "
                      f"EstimatorConfig, got {value!r}")


class TrunkEstimator:
    """The trunk state of one legged robot from its own sensors (module docstring).

    Args:
        model: the compiled scene.
        controller: the robot's gait (its leg kinematics, contact schedule and names).
        config: sensors and filter settings.
        localiser: the team's localiser, for the tracker's trunk pose (``None``: none).
        body: the trunk's body name in the localiser.

    Use: :meth:`reset` at the start of an episode, :meth:`sample` at every physics step,
    :meth:`update` when the gait is due (it returns the state and leg reading to compute
    with), :meth:`after_update` with the gait after its update (its stance feet).
    """

    name = "kalman"

    def __init__(self, model: mujoco.MjModel, controller: LeggedController,
                 config: EstimatorConfig | None = None, localiser=None,
                 body: str | None = None) -> None:
        self.model = model
        self.controller = controller
        self.config = config or EstimatorConfig()
        self.localiser = localiser if self.config.use_tracker else None
        self._start_localiser = localiser
        self.body = body
        prefix = controller.prefix
        try:
            gyro = model.sensor(prefix + "imu_gyro")
            acc = model.sensor(prefix + "imu_acc")
        except KeyError:
            raise UnknownNameError(
                "sensor", prefix + "imu_gyro / imu_acc",
                [model.sensor(i).name for i in range(model.nsensor)]) from None
        self._gyro_adr = int(gyro.adr[0])
        self._acc_adr = int(acc.adr[0])
        # one slice of sensordata holds both readings; sample() sums it
        self._s0 = min(self._gyro_adr, self._acc_adr)
        self._s1 = max(self._gyro_adr, self._acc_adr) + 3
        self._g_off = self._gyro_adr - self._s0
        self._a_off = self._acc_adr - self._s0
        self._sum = np.zeros(self._s1 - self._s0)
        self._past = np.zeros(4)
        self._e = np.zeros(3)
        self._omega = np.zeros(3)
        self._h = float(model.opt.timestep)
        c = controller
        # the legs' joints: slices where they are contiguous (the usual case), else indices
        self._q_idx = c._q_idx
        self._v_idx = c._v_idx
        self._root_q, self._root_v = c._root_q, c._root_v
        # a private MjData for the legs' bias torques at the estimated state
        self._priv = mujoco.MjData(model)
        self._bias_out = np.zeros(model.nv)
        self._rng = np.random.default_rng(0)
        self.state: BaseState | None = None
        self.encoders: LegReading | None = None

    # ------------------------------------------------------------------ episode

    def reset(self, data: mujoco.MjData, pos: np.ndarray | None = None,
              quat: np.ndarray | None = None, seed: int = 0) -> BaseState:
        """Start an episode standing still at the pose ``pos`` (3,) [m], ``quat`` (4,) (the
        known start pose; ``None``: the localiser's pose of the trunk now); draws the sensors'
        offsets from ``seed``."""
        if pos is None or quat is None:
            if self._start_localiser is None or self.body is None:
                raise ConfigError("TrunkEstimator.reset needs the start pose (pos, quat) when "
                                  "it has no localiser to take it from")
            est = self._start_localiser.estimate(self.body)
            pos, quat = est.pos, est.quat
        n = self.config.noise
        self._rng = np.random.default_rng(seed)
        rng = self._rng
        self._gyro_bias = (rng.normal(0.0, n.gyro_offset, 3) if n.gyro_offset > 0
                           else np.zeros(3)).tolist()
        self._acc_bias = (rng.normal(0.0, n.accel_offset, 3) if n.accel_offset > 0
                          else np.zeros(3)).tolist()
        # the standing-still calibration: the mean of calibration_s of gyro readings
        if n.calibration_s > 0:
            resid = n.gyro_noise_density / math.sqrt(n.calibration_s)
            self._bias_est = np.array(self._gyro_bias) + rng.normal(0.0, resid, 3)
        else:
            self._bias_est = np.zeros(3)
        self._block = self._rng.standard_normal((512, 36))
        self._k = 0
        cf = self.config
        qproc = (cf.position_process ** 2, cf.accel_process ** 2, cf.offset_process ** 2)
        self._z_vel_factor = cf.vertical_velocity_factor ** 2
        self._sig_gyro = n.gyro_noise_density / math.sqrt(self._h)
        self._sig_acc = n.accel_noise_density / math.sqrt(self._h)
        self._sig_walk = n.gyro_walk * math.sqrt(self._h)
        q = np.asarray(quat, dtype=float)
        self._quat = q / np.linalg.norm(q)
        # the filter: position, velocity and accelerometer offset per axis (x and y share a
        # covariance, z has its own)
        p0 = (1e-6, 1e-4, cf.offset_start ** 2)
        self._xy = _AxisFilter([float(pos[0]), float(pos[1])], p0, qproc)
        self._z = _AxisFilter([float(pos[2])], p0, qproc)
        self._sum[:] = 0.0
        self._n_sum = 0
        self._t_last = float(data.time)
        self._stance = [True] * 4
        self._noise_gain = [1.0] * 4
        self._v_prev = (0.0, 0.0, 0.0)
        self._quat = self._quat.copy()
        self._a_world = (0.0, 0.0, 0.0)
        self._trk_time = -math.inf
        self._trk_last_used = -math.inf
        self._bias_last: list[float] | None = None
        self._n_upd = 0
        r = _mat(self._quat)
        self._yaw_prev = math.atan2(r[3], r[0])
        self._trk_period = 1.0 / cf.tracker_rate_hz
        # the level of the feet's centres at the start (the trunk stands on them)
        feet_b, _ = self.controller.leg_kinematics(data.qpos[self._q_idx])
        self._ground = float(pos[2]) + float(np.mean(feet_b @ np.array(r[6:9])))
        self.state = BaseState(np.array(pos, dtype=float), self._quat.copy(), np.zeros(3),
                               np.zeros(3))
        self.encoders = None
        return self.state

    # ------------------------------------------------------------------ sensors

    def sample(self, data: mujoco.MjData) -> None:
        """Take the IMU's reading of the last physics step (call once per physics step). The
        raw readings are summed; the noise of their mean is drawn at :meth:`update` (the mean
        of ``n`` white samples is white with ``1/sqrt(n)`` of their deviation)."""
        self._sum += data.sensordata[self._s0 : self._s1]
        self._n_sum += 1

    def _noise(self) -> np.ndarray:
        """The next row of standard normal draws (36: 12 + 12 encoders, 12 IMU), drawn in
        blocks (a generator call per update costs more than the arithmetic)."""
        k = self._k
        if k >= len(self._block):
            self._block = self._rng.standard_normal((512, 36))
            k = 0
        self._k = k + 1
        return self._block[k]

    def _read_encoders(self, data: mujoco.MjData, e: list[float]
                       ) -> tuple[list[float], list[float]]:
        """The legs' encoder readings (angles, velocities), 12 each, with noise ``e[:12]``,
        ``e[12:24]`` (standard normal draws) and the angle quantum."""
        n = self.config.noise
        q = data.qpos[self._q_idx].tolist()
        qd = data.qvel[self._v_idx].tolist()
        sq, res, sv = n.encoder_noise_rad, n.encoder_resolution_rad, n.encoder_velocity_noise
        if sq > 0:
            q = [v + sq * x for v, x in zip(q, e)]
        if res > 0:
            inv = 1.0 / res
            q = [round(v * inv) * res for v in q]
        if sv > 0:
            qd = [v + sv * x for v, x in zip(qd, e[12:24])]
        return q, qd

    def _imu(self, data: mujoco.MjData, e: list[float]) -> tuple[list, list | None, list]:
        """The mean gyro and accelerometer readings since the last update (``None`` for the
        accelerometer when there was no physics step) and the newest gyro reading, with their
        noise (``e[24:36]``, standard normal draws) and offsets, as lists."""
        n = self._n_sum
        g = self._gyro_adr
        bias = self._gyro_bias
        if self._sig_walk > 0 and n:
            k = self._sig_walk * math.sqrt(n)
            bias[0] += k * e[33]
            bias[1] += k * e[34]
            bias[2] += k * e[35]
        b0, b1, b2 = bias
        sg = self._sig_gyro
        raw = data.sensordata[g : g + 3].tolist()
        l0, l1, l2 = raw[0] + sg * e[24], raw[1] + sg * e[25], raw[2] + sg * e[26]
        last = [l0 + b0, l1 + b1, l2 + b2]
        if not n:
            return last, None, last
        ss = self._sum.tolist()
        # the newest sample is one of the n: its noise is e[24:27], the others' sum is drawn
        k = sg * math.sqrt(n - 1)
        go, ao = self._g_off, self._a_off
        inv = 1.0 / n
        gyro = [(ss[go] - raw[0] + k * e[27] + l0) * inv + b0,
                (ss[go + 1] - raw[1] + k * e[28] + l1) * inv + b1,
                (ss[go + 2] - raw[2] + k * e[29] + l2) * inv + b2]
        sa = self._sig_acc * math.sqrt(inv)
        ab = self._acc_bias
        acc = [ss[ao] * inv + ab[0] + sa * e[30], ss[ao + 1] * inv + ab[1] + sa * e[31],
               ss[ao + 2] * inv + ab[2] + sa * e[32]]
        self._sum[:] = 0.0
        self._n_sum = 0
        return gyro, acc, last

    # ------------------------------------------------------------------ update

    def update(self, data: mujoco.MjData) -> tuple[BaseState, LegReading]:
        """The trunk's state and the legs' reading now, from the samples since the last
        update, the encoders, the stance feet and the tracker."""
        c = self.config
        t = float(data.time)
        dt = t - self._t_last
        if not 0.0 <= dt <= 0.1:
            dt = 0.0
        self._t_last = t
        e_all = self._noise().tolist()
        gyro_m, acc_m, gyro_last = self._imu(data, e_all)
        be0, be1, be2 = self._bias_est.tolist()
        w0, w1, w2 = gyro_m[0] - be0, gyro_m[1] - be1, gyro_m[2] - be2
        quat = self._quat
        # 1. attitude: gyro, tilt from the accelerometer, the tracker
        c0 = c1 = c2 = 0.0
        aw0, aw1, aw2 = self._a_world
        if dt > 0 and acc_m is not None and c.tilt_gain > 0:
            r = _mat(quat)
            # the specific force less the trunk's own acceleration (turned into the trunk)
            s0 = acc_m[0] - (r[0] * aw0 + r[3] * aw1 + r[6] * aw2)
            s1 = acc_m[1] - (r[1] * aw0 + r[4] * aw1 + r[7] * aw2)
            s2 = acc_m[2] - (r[2] * aw0 + r[5] * aw1 + r[8] * aw2)
            ns = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
            if 0.7 * _G < ns < 1.3 * _G:
                k = c.tilt_gain / ns
                e0, e1, e2 = r[6], r[7], r[8]  # R^T e_z: the estimate's up, in the trunk
                c0 += k * (s1 * e2 - s2 * e1)
                c1 += k * (s2 * e0 - s0 * e2)
                c2 += k * (s0 * e1 - s1 * e0)
        trk = self._tracker(t)
        if trk is not None and c.tracker_gain > 0:
            _, quat_m, age, span = trk
            past = self._past
            past[:] = quat
            om = self._omega
            om[:] = (w0, w1, w2)
            mujoco.mju_quatIntegrate(past, om, -age)
            e = self._e
            mujoco.mju_subQuat(e, quat_m, past)
            kp = c.tracker_gain
            self._bias_est -= (0.25 * kp * kp * span) * e
            if dt > 0:
                k = min(1.0, kp * span) / dt
                x0, x1, x2 = e.tolist()
                c0 += k * x0
                c1 += k * x1
                c2 += k * x2
            else:
                mujoco.mju_quatIntegrate(quat, e, min(1.0, kp * span))
        if dt > 0:
            om = self._omega
            om[:] = (w0 + c0, w1 + c1, w2 + c2)
            mujoco.mju_quatIntegrate(quat, om, dt)
            mujoco.mju_normalize4(quat)
        r = _mat(quat)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
        # 2. position, velocity and feet
        q_l, qd_l = self._read_encoders(data, e_all)
        kin = self.controller._leg_states(q_l)
        stance = self._stance
        fv = c.foot_velocity_noise ** 2
        rad = self.controller.foot_radius
        iv = vz0 = vz1 = vz2 = 0.0
        n_st = 0
        drop = 0.0  # the stance feet's centres below the trunk origin, summed [m]
        for i, (bx, by, bz, J) in enumerate(kin):
            if stance[i]:
                n_st += 1
                drop -= r20 * bx + r21 * by + r22 * bz
                # the trunk velocity that keeps this foot's contact point still: the foot
                # centre moves with -R (w x r + J qd), and the foot rolls on the ground with
                # the calf's angular velocity wc: v = -R (w x r + J qd) + rad (wc_y, -wc_x, 0)
                a0, a1, a2 = qd_l[3 * i : 3 * i + 3]
                ux = w1 * bz - w2 * by + J[0] * a0 + J[1] * a1 + J[2] * a2
                uy = w2 * bx - w0 * bz + J[3] * a0 + J[4] * a1 + J[5] * a2
                uz = w0 * by - w1 * bx + J[6] * a0 + J[7] * a1 + J[8] * a2
                q1 = q_l[3 * i]
                k2 = a1 + a2  # thigh and calf, about the hip-rotated y axis
                cx, cy, cz = w0 + a0, w1 + k2 * math.cos(q1), w2 + k2 * math.sin(q1)
                wcx = r00 * cx + r01 * cy + r02 * cz
                wcy = r10 * cx + r11 * cy + r12 * cz
                wt = 1.0 / (fv * self._noise_gain[i])
                iv += wt
                vz0 += wt * (rad * wcy - (r00 * ux + r01 * uy + r02 * uz))
                vz1 -= wt * (rad * wcx + (r10 * ux + r11 * uy + r12 * uz))
                vz2 -= wt * (r20 * ux + r21 * uy + r22 * uz)
        # the Kalman filter: per axis (position, velocity, accelerometer offset), one 3 x 3
        # covariance for x and y, one for z
        xy, zf = self._xy, self._z
        yaw = math.atan2(r10, r00)
        if dt > 0 and acc_m is not None:  # predict, the accelerometer as the input
            # the accelerometer's offset is the trunk's: its world estimate turns with the
            # heading (the covariance, the same on x and y, does not change)
            dy = yaw - self._yaw_prev
            if dy:
                cd, sd = math.cos(dy), math.sin(dy)
                (_, _, bx), (_, _, by) = xy.x
                xy.x[0][2], xy.x[1][2] = cd * bx - sd * by, sd * bx + cd * by
            a0, a1, a2 = acc_m
            xy.predict((r00 * a0 + r01 * a1 + r02 * a2, r10 * a0 + r11 * a1 + r12 * a2), dt)
            zf.predict((r20 * a0 + r21 * a1 + r22 * a2 - _G,), dt)
        if iv > 0:  # the stance feet's velocities, as one measurement (their weighted mean)
            inv = 1.0 / iv
            xy.update(_H_VEL, (vz0 * inv, vz1 * inv), inv, c.velocity_gate)
            zf.update(_H_VEL, (vz2 * inv,), inv * self._z_vel_factor, c.velocity_gate)
        if trk is not None:  # the tracker's position, age seconds old: p - age v
            h = (1.0, -trk[2], 0.0)
            t0, t1, t2 = trk[0].tolist()
            var = c.tracker_position_noise ** 2
            xy.update(h, (t0, t1), var)
            zf.update(h, (t2,), var)
        if n_st:
            h_rel = drop / n_st  # the trunk's height above its stance feet's centres
            if trk is None and t - self._trk_last_used > c.ground_after_s:
                # unseen by the tracker: the height above the start's ground level (the
                # flat-ground assumption the MIT Cheetah's filter makes for its feet)
                # its error lasts (a bump, the feet's give): counted once per
                # ground_correlation_s, not as fresh noise at every update
                var = c.ground_height_noise ** 2 * max(1.0, c.ground_correlation_s
                                                       / max(dt, 1e-3))
                zf.update(_H_POS, (self._ground + h_rel,), var)
            elif trk is not None:  # seen: the ground level under the stance feet, followed
                g = zf.x[0][0] - h_rel
                self._ground += min(1.0, trk[3] / c.ground_filter_s) * (g - self._ground)
        self._yaw_prev = yaw
        (p0, v0, _), (p1, v1, _) = xy.x
        ((p2, v2, _),) = zf.x
        if dt > 0:
            pv = self._v_prev
            a = min(1.0, dt / 0.05) / dt
            self._a_world = (aw0 + a * (v0 - pv[0] - dt * aw0), aw1 + a * (v1 - pv[1] - dt * aw1),
                             aw2 + a * (v2 - pv[2] - dt * aw2))
        self._v_prev = (v0, v1, v2)
        # the state the gait gets (the newest gyro reading, less the offset)
        self.state = BaseState.trusted(
            np.array((p0, p1, p2)), quat.copy(), np.array((v0, v1, v2)),
            np.array((gyro_last[0] - be0, gyro_last[1] - be1, gyro_last[2] - be2)))
        self._n_upd += 1
        if self._bias_last is None or self._n_upd >= c.bias_every:
            self._bias_last = self._bias(q_l, qd_l, self.state)
            self._n_upd = 0
        self.encoders = LegReading(q_l, qd_l, self._bias_last, kin)
        return self.state, self.encoders

    def after_update(self, controller: LeggedController) -> None:
        """Take the gait's stance feet after its update (they are measured at the next) and
        how far each is through its stance (the trust in its velocity)."""
        self._stance = list(controller._stance)
        c = self.config
        if not controller.walking or c.trust_window <= 0:
            self._noise_gain = [1.0] * 4
            return
        duty = controller.config.duty
        gain = []
        for ph in controller._phases():
            f = ph / duty  # through the stance, in [0, 1) for a stance foot
            trust = min(1.0, f / c.trust_window, (1.0 - f) / c.trust_window) if f < 1 else 0.0
            gain.append(1.0 + c.suspect * (1.0 - max(trust, 0.0)))
        self._noise_gain = gain

    def _tracker(self, t: float) -> tuple[np.ndarray, np.ndarray, float, float] | None:
        """The tracker's newest trunk pose if it is new since the last update: position,
        quaternion, its age [s] and the time since the last one used [s]."""
        if self.localiser is None or self.body is None:
            return None
        if t - self._trk_last_used < self._trk_period - 1e-9:
            return None
        est = self.localiser.estimate(self.body)
        if est.status != "tracked" or not est.time_s > self._trk_time:
            return None
        self._trk_time = float(est.time_s)
        span = min(t - self._trk_last_used, 0.1) if math.isfinite(self._trk_last_used) else 0.0
        self._trk_last_used = t
        return (np.asarray(est.pos, dtype=float), np.asarray(est.quat, dtype=float),
                max(0.0, float(est.age_s)), max(span, 0.0))

    def _bias(self, q: list[float], qd: list[float], s: BaseState) -> list[float]:
        """The legs' gravity and velocity-product torques at the estimated trunk state and the
        encoder readings (``mj_rne`` in the private ``MjData``)."""
        d, m = self._priv, self.model
        qa, va = self._root_q, self._root_v
        d.qpos[qa : qa + 3] = s.pos
        d.qpos[qa + 3 : qa + 7] = s.quat
        d.qvel[va : va + 3] = s.lin_vel
        d.qvel[va + 3 : va + 6] = s.ang_vel
        d.qpos[self._q_idx] = q
        d.qvel[self._v_idx] = qd
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, self._bias_out)
        return self._bias_out[self._v_idx].tolist()


#: the velocity and position measurements' rows of the (position, velocity, offset) state
_H_VEL = (0.0, 1.0, 0.0)
_H_POS = (1.0, 0.0, 0.0)


class _AxisFilter:
    """A Kalman filter of (position, velocity, accelerometer offset) on each of one or more
    axes that share one covariance (their models and noises are the same), in plain floats.

    The model: ``p' = p + v dt + (a + b) dt^2 / 2``, ``v' = v + (a + b) dt``, ``b' = b``,
    with ``a`` the measured acceleration and ``b`` its offset (what is to be added)."""

    def __init__(self, pos: list[float], var0: tuple[float, float, float],
                 q: tuple[float, float, float]) -> None:
        self.x = [[p, 0.0, 0.0] for p in pos]
        self.P = [[var0[0], 0.0, 0.0], [0.0, var0[1], 0.0], [0.0, 0.0, var0[2]]]
        self.q = q

    def predict(self, acc: tuple[float, ...], dt: float) -> None:
        h2 = 0.5 * dt * dt
        for xa, a in zip(self.x, acc):
            p, v, b = xa
            xa[0] = p + v * dt + h2 * (a + b)
            xa[1] = v + (a + b) * dt
        # P <- F P F' + Q dt, F = [[1, dt, h2], [0, 1, dt], [0, 0, 1]]
        (a, b, c), (_, d, e), (_, _, f) = self.P
        fa = a + dt * b + h2 * c
        fb = b + dt * d + h2 * e
        fc = c + dt * e + h2 * f
        fd = d + dt * e
        fe = e + dt * f
        p00 = fa + dt * fb + h2 * fc
        p01 = fb + dt * fc
        p11 = fd + dt * fe
        qp, qv, qb = self.q
        self.P = [[p00 + qp * dt, p01, fc], [p01, p11 + qv * dt, fe], [fc, fe, f + qb * dt]]

    def update(self, h: tuple[float, float, float], z: tuple[float, ...], r: float,
               gate: float = 0.0) -> None:
        """Measure ``h . x = z`` on each axis, noise variance ``r``. With a ``gate`` (in
        standard deviations), a measurement further than that from the prediction on some
        axis counts with its variance raised to put it at the gate (a slipping foot)."""
        P = self.P
        h0, h1, h2 = h
        ph = [row[0] * h0 + row[1] * h1 + row[2] * h2 for row in P]
        s = h0 * ph[0] + h1 * ph[1] + h2 * ph[2] + r
        if gate > 0:
            y2 = max((zi - (h0 * xa[0] + h1 * xa[1] + h2 * xa[2])) ** 2
                     for xa, zi in zip(self.x, z))
            if y2 > gate * gate * s:
                s = y2 / (gate * gate)
        k0, k1, k2 = ph[0] / s, ph[1] / s, ph[2] / s
        for xa, zi in zip(self.x, z):
            y = zi - (h0 * xa[0] + h1 * xa[1] + h2 * xa[2])
            xa[0] += k0 * y
            xa[1] += k1 * y
            xa[2] += k2 * y
        g0, g1, g2 = ph
        self.P = [[P[0][0] - k0 * g0, P[0][1] - k0 * g1, P[0][2] - k0 * g2],
                  [P[1][0] - k1 * g0, P[1][1] - k1 * g1, P[1][2] - k1 * g2],
                  [P[2][0] - k2 * g0, P[2][1] - k2 * g1, P[2][2] - k2 * g2]]


def _mat(q: np.ndarray) -> tuple[float, ...]:
    """World from trunk, row-major, of the unit quaternion ``q`` (w, x, y, z)."""
    return quat_rows(*q.tolist())
