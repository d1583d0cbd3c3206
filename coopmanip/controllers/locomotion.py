"""Legged locomotion: a base twist (vx, vy, yaw rate) -> leg torques for A1/Aliengo-class robots.

A model-based trotting controller with torque-driven legs on real foot contacts:

- gait scheduler: a trot (diagonal pairs half a period apart) with a duty factor above 0.5, so
  each step has a short four-foot phase; with a zero twist and the feet back under the hips the
  robot stops stepping and stands on four feet (and starts again when pushed);
- swing legs: Raibert foot placement (hip under the foot at mid-stance, plus velocity-error
  feedback and a shift for the arm's wrench, below) and a smooth swing curve tracked by a
  Cartesian PD through the leg Jacobian;
- stance legs: a force-distribution QP: ground forces whose wrench on the robot's centre
  of mass best matches a desired wrench (PD on the integrated desired pose and the commanded
  velocity, plus the arm's wrench, plus gravity), under friction pyramids and normal-force
  bounds (its unconstrained minimiser in closed form where that meets every constraint, else
  daqp); torques are ``-J^T f`` plus the leg's gravity/Coriolis terms ``qfrc_bias``.

Arm wrench. The arm is a subtree of the trunk; what it does to the trunk (its weight, its
inertial forces while it moves, and whatever the grasp does through it) is one wrench at the
mount. The controller reads it as a six-axis force/torque sensor at the mount would:
``-cfrc_int`` of the arm's root body (the interaction force between trunk and arm, computed by
``mj_rnePostConstraint``; the quadruped parts carry an accelerometer, so ``mj_step`` computes it
already). It enters twice:

1. in the QP's desired wrench, so the stance legs carry it;
2. in foot placement: a horizontal force at the end effector, or a weight ahead of the trunk,
   needs the centre of pressure away from under the centre of mass. In a trot only two feet are
   down, and no ground force can make a moment about the line through them, so the controller
   moves the footholds (all by the same shift) until that line passes under the needed centre of
   pressure. The shift follows the wrench low-passed over ``shift_filter`` (0.3 s): what lasts,
   not the to-and-fro of two robots trotting while they hold one object, which footholds
   chasing it turn into a rocking that tips a trunk over. Measured
   (``benchmarks/locomotion.py``, A1 + coop6 walking at 0.2 m/s with a sustained lateral force
   plus 15 N down at the end effector, 5 N steps): it stays up to 35 N with both, to 20 N
   with the QP term alone and to 10 N with neither.

No MPC: a convex MPC was the planned upgrade wherever this recipe fell short; with the
wrench-aware footholds it meets every locomotion target of ``benchmarks/locomotion.py`` with
margin, so the MPC was not needed (see the benchmark's figures).

Code. An update (:meth:`LeggedController.compute`) is a chain of named stages: state
estimate, leg states, arm load, reference tracking, contact schedule, desired wrench, stance
forces, swing forces, joint torques. They run on Python floats, unrolled, because on 3-vectors
a numpy call costs more than its arithmetic; ``LeggedController._compute_reference`` is the
same update in plain numpy, stage by stage, and the tests hold the two equal to round-off on
walking runs.

The ground is taken flat and level (its height from the stance feet), gravity along -z. The
controller reads joint positions and velocities from ``data`` (encoders) and the mount wrench
from the simulated sensor; the base pose and velocity come from a :class:`BaseState` (an
estimate) or, if none is given, from the trunk's free joint.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import daqp
import mujoco
import numpy as np

from coopmanip.errors import ConfigError, InvalidState, UnknownNameError
from coopmanip.geometry import quat_rows
from coopmanip.models.robots import LEG_NAMES, BaseSpec
from coopmanip.validate import check_int, check_real

__all__ = ["BaseState", "GaitConfig", "LegReading", "LeggedController", "derive_gait",
           "gait_config", "is_fallen"]

_G = 9.81
_COS45 = math.cos(math.radians(45.0))
_ZERO4 = [(0.0, 0.0, 0.0)] * 4
_PI = math.pi
_TWO_PI = 2.0 * math.pi
# diagonal pairs: FR+RL lift together, FL+RR half a period later
_TROT_OFFSETS = (0.0, 0.5, 0.5, 0.0)


@dataclass(frozen=True)
class BaseState:
    """An estimate of the trunk's pose and velocity.

    Attributes:
        pos: trunk origin in the world, shape (3,) [m].
        quat: trunk orientation, world from body, w x y z, shape (4,).
        lin_vel: trunk origin's linear velocity in the world frame, shape (3,) [m/s].
        ang_vel: angular velocity in the trunk (body) frame, shape (3,) [rad/s] (a gyro).
    """

    pos: np.ndarray
    quat: np.ndarray
    lin_vel: np.ndarray
    ang_vel: np.ndarray

    def __post_init__(self) -> None:
        for name, n in (("pos", 3), ("quat", 4), ("lin_vel", 3), ("ang_vel", 3)):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (n,):
                raise InvalidState(f"BaseState.{name} must have shape ({n},), got {v.shape}")
            if not np.all(np.isfinite(v)):
                raise InvalidState(f"BaseState.{name} has a non-finite value: {v}")
            object.__setattr__(self, name, v)
        norm = float(np.linalg.norm(self.quat))
        if not 0.5 < norm < 1.5:
            raise InvalidState(f"BaseState.quat {self.quat} is not a unit quaternion")
        object.__setattr__(self, "quat", self.quat / norm)

    @classmethod
    def trusted(cls, pos: np.ndarray, quat: np.ndarray, lin_vel: np.ndarray,
                ang_vel: np.ndarray) -> BaseState:
        """A state from arrays the caller vouches for (float, shapes (3,), (4,) unit, (3,),
        (3,), finite), made without the checks (an estimator's, at every gait update)."""
        self = object.__new__(cls)
        object.__setattr__(self, "pos", pos)
        object.__setattr__(self, "quat", quat)
        object.__setattr__(self, "lin_vel", lin_vel)
        object.__setattr__(self, "ang_vel", ang_vel)
        return self

    @classmethod
    def from_data(cls, model: mujoco.MjModel, data: mujoco.MjData, root_joint: str) -> BaseState:
        """The ground-truth state of the free joint ``root_joint`` (e.g. ``'r1/root'``)."""
        j = model.joint(root_joint)
        qa, va = int(j.qposadr[0]), int(j.dofadr[0])
        return cls(
            data.qpos[qa : qa + 3].copy(),
            data.qpos[qa + 3 : qa + 7].copy(),
            data.qvel[va : va + 3].copy(),
            data.qvel[va + 3 : va + 6].copy(),
        )

    @classmethod
    def from_imu(cls, model: mujoco.MjModel, data: mujoco.MjData, prefix: str,
                 pos: np.ndarray, quat: np.ndarray) -> BaseState:
        """A pose estimate (``pos`` (3,) [m], ``quat`` (4,) w x y z, e.g. from the tracker) with
        the velocities of the quadruped's IMU sensors ``<prefix>imu_vel`` (velocimeter) and
        ``<prefix>imu_gyro`` at the trunk origin; the velocimeter's body-frame reading is
        turned to the world with ``quat``. The sensors hold the values of the last
        ``mj_step``'s start (one physics step old)."""
        try:
            vel = model.sensor(prefix + "imu_vel")
            gyro = model.sensor(prefix + "imu_gyro")
        except KeyError:
            raise UnknownNameError(
                "sensor", prefix + "imu_vel",
                [model.sensor(i).name for i in range(model.nsensor)],
            ) from None
        q = np.asarray(quat, dtype=float)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, q / np.linalg.norm(q))
        v_b = data.sensordata[vel.adr[0] : vel.adr[0] + 3]
        w_b = data.sensordata[gyro.adr[0] : gyro.adr[0] + 3].copy()
        return cls(np.asarray(pos, dtype=float), q, R.reshape(3, 3) @ v_b, w_b)


@dataclass(frozen=True)
class LegReading:
    """What the gait reads of its legs when it does not read the simulator: the 12 joint
    angles [rad] and velocities [rad/s] (encoders) and the legs' bias torques [N m] (gravity,
    Coriolis and centrifugal, worked out from the readings and the trunk's estimated state),
    in ``spec.joints`` order, as Python lists."""

    q: list[float]
    qd: list[float]
    bias: list[float]
    #: the legs' kinematics at ``q`` (:meth:`LeggedController._leg_states`), when the reader
    #: has worked them out already (the gait then does not again)
    kin: list | None = None


@dataclass(frozen=True)
class GaitConfig:
    """Gait, gains and limits of :class:`LeggedController`.

    Attributes:
        period: gait cycle [s].
        duty: fraction of the cycle a foot is on the ground, in (0.5, 0.9).
        step_height: swing apex above the floor [m].
        control_dt: the controller's period [s] (default 10 ms, 100 Hz: what the env runs; the
            benchmark's rate case shows 100 Hz walks and rejects the benchmark's pushes as
            well as updating at every 5 ms physics step). A call less than this after
            the last update (by ``data.time``) re-applies the last torques without computing
            (a zero-order hold), so calling at every 5 ms physics step with the default runs
            the controller at 100 Hz. Updates integrate over the
            actual time elapsed; when the clock goes back or jumps, one nominal period is
            assumed.
        kp_pos, kd_pos: trunk position / velocity gains per world axis (x, y, z) [1/s^2, 1/s].
        kp_rot, kd_rot: trunk orientation / angular velocity gains (roll, pitch, yaw)
            [1/s^2, 1/s].
        max_pos_error: desired position runs at most this far ahead of the trunk [m].
        max_yaw_error: desired heading runs at most this far ahead [rad].
        qp_weights: weights of the six wrench components (force x y z, torque x y z) [1].
        qp_reg: weight of the force magnitude in the QP [1/N^2 relative].
        qp_smooth: weight of the change from the last forces.
        friction: friction coefficient the QP assumes (below the feet's 0.8, for margin).
        fz_min, fz_max: normal force bounds of a stance foot [N].
        swing_kp, swing_kd: Cartesian swing-foot gains [N/m, N s/m].
        raibert_k: foot placement gain on the velocity error [s].
        max_step: largest foothold offset from the hip's nominal point, x and y [m].
        max_vx, max_vy, max_yaw_rate: command limits [m/s, m/s, rad/s]; commands are clipped.
        max_acc, max_yaw_acc: how fast the reference follows a new command [m/s^2, rad/s^2].
        wrench_filter: time constant of the low-pass on the measured arm wrench [s].
        use_arm_wrench: compensate the arm's wrench at the mount (else treat it as unknown).
        foot_shift: move the footholds to where the arm's wrench needs the centre of pressure
            (off only to measure what it is worth).
        shift_filter: time constant of the low-pass on that foothold shift [s]. The shift is
            for sustained loads (a held weight, a steady pull); two robots holding one rigid
            object push each other to and fro at the gait's frequency, and footholds chasing
            that internal force rock the trunks until one falls. Slower than a gait cycle, the
            shift follows what lasts and not the sway.
        stand_when_idle: stop stepping when the twist is zero and the feet are home.
        terrain_adapt: estimate the ground as a plane through where the feet last stood (a
            least-squares fit of the last ``terrain_points`` stance footholds, its slope
            pulled towards level by ``terrain_ridge``) and walk on it: each swing foot lands
            at that plane's height under its foothold, and the stance force QP's friction
            pyramid is narrowed to the one that fits inside the tilted ground's friction cone.
            Off, the ground is taken flat at the stance feet's mean height (what the gait was
            tuned and measured on, ``benchmarks/locomotion.py``); the env turns it on for
            ``terrain='rough'`` and ``'slope'``.
            With it, the feet's contact sensors (``<leg>_touch``) decide what the schedule
            cannot know: a swing foot that touches the ground in the second half of its swing
            is in stance from then on (early touchdown), and a foot whose stance is due but
            that has not touched yet stays out of the stance QP and reaches down (by up to
            ``late_reach``) for the first ``late_window`` of its stance (late touchdown).
        terrain_points: how many stance footholds the plane is fitted to.
        terrain_ridge: the fit's pull of the slope towards level [m^2].
        touch_threshold: the contact sensor's force that counts as a touchdown [N].
        late_window: the fraction of a stance a late foot is waited for, at most.
        late_reach: how far a late foot reaches below its planned landing height [m].
    """

    period: float = 0.33
    duty: float = 0.6
    step_height: float = 0.07
    control_dt: float = 0.01
    kp_pos: tuple[float, float, float] = (40.0, 40.0, 150.0)
    kd_pos: tuple[float, float, float] = (12.0, 12.0, 20.0)
    kp_rot: tuple[float, float, float] = (250.0, 250.0, 80.0)
    kd_rot: tuple[float, float, float] = (25.0, 25.0, 15.0)
    max_pos_error: float = 0.1
    max_yaw_error: float = 0.3
    qp_weights: tuple[float, ...] = (1.0, 1.0, 1.0, 20.0, 20.0, 10.0)
    qp_reg: float = 1e-4
    qp_smooth: float = 1e-4
    friction: float = 0.6
    fz_min: float = 3.0
    fz_max: float = 200.0
    swing_kp: float = 500.0
    swing_kd: float = 12.0
    raibert_k: float = 0.05
    max_step: tuple[float, float] = (0.12, 0.08)
    max_vx: float = 0.4
    max_vy: float = 0.3
    max_yaw_rate: float = 0.5
    max_acc: float = 1.0
    max_yaw_acc: float = 2.0
    wrench_filter: float = 0.02
    use_arm_wrench: bool = True
    foot_shift: bool = True
    shift_filter: float = 0.3
    stand_when_idle: bool = True
    terrain_adapt: bool = False
    terrain_points: int = 8
    terrain_ridge: float = 0.01
    touch_threshold: float = 10.0
    late_window: float = 0.25
    late_reach: float = 0.03

    def __post_init__(self) -> None:
        pos = ("period", "step_height", "control_dt", "friction", "fz_max", "swing_kp",
               "max_vx", "max_vy", "max_yaw_rate", "max_acc", "max_yaw_acc", "shift_filter")
        for name in pos:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"GaitConfig.{name} must be a positive number, got {v!r}")
        if not 0.5 < self.duty < 0.9:
            raise ConfigError(f"GaitConfig.duty {self.duty!r} must be in (0.5, 0.9)")
        if not 0 <= self.fz_min < self.fz_max:
            raise ConfigError(
                f"GaitConfig.fz_min {self.fz_min!r} must be in [0, fz_max={self.fz_max!r})"
            )
        check_int("GaitConfig", "terrain_points", self.terrain_points, 3, 64)
        check_real("GaitConfig", "terrain_ridge", self.terrain_ridge, 0.0)
        if len(self.qp_weights) != 6 or min(self.qp_weights) <= 0:
            raise ConfigError("GaitConfig.qp_weights must be six positive numbers")
        if len(self.max_step) != 2 or min(self.max_step) <= 0:
            raise ConfigError("GaitConfig.max_step must be two positive numbers (x, y) [m]")
        for name in ("kp_pos", "kd_pos", "kp_rot", "kd_rot"):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f"GaitConfig.{name} must have three entries (x, y, z)")


_PRESETS: dict[str, GaitConfig] = {
    "a1": GaitConfig(),
    "aliengo": GaitConfig(step_height=0.08, fz_max=300.0, swing_kp=700.0,
                          swing_kd=15.0, max_step=(0.15, 0.1)),
}


def gait_config(base: str) -> GaitConfig:
    """The tuned :class:`GaitConfig` of the legged base ``base`` (``'a1'``, ``'aliengo'`` or
    one given to :func:`register_gait`)."""
    try:
        return _PRESETS[base]
    except KeyError:
        raise UnknownNameError("legged base", base, _PRESETS) from None


def register_gait(base: str, config: GaitConfig) -> GaitConfig:
    """The tuned gait of a legged base part registered as ``base``
    (:func:`~coopmanip.models.robots.register_base` refuses a legged part without one).

    Raises:
        ConfigError: ``config`` is not a :class:`GaitConfig`.
    """
    if not isinstance(config, GaitConfig):
        raise ConfigError(f"register_gait({base!r}, ...) takes a GaitConfig, got {config!r}")
    _PRESETS[base] = config
    return config


#: the two tuned presets' figures the derived gait is anchored on (A1, Aliengo): leg length
#: (thigh + calf) [m] and one leg's mass [kg]
_A1_LEG, _ALIENGO_LEG = 0.4, 0.5
_A1_LEG_MASS = 1.694


def derive_gait(controller: LeggedController, **overrides: object) -> GaitConfig:
    """A gait for a legged robot that has no tuned one, from its model (read by
    ``controller``), then ``overrides`` (GaitConfig fields).

    The rules reproduce our two tuned presets from their models (A1: legs 0.2 + 0.2 m,
    1.69 kg a leg; Aliengo: 0.25 + 0.25 m, 2.90 kg), so a robot between or near them gets
    what they would have:

    - swing height: 0.07 m at a 0.4 m leg, 0.08 m at 0.5 m, linear in the leg length;
    - largest foothold offset: 0.3 and 0.2 leg lengths (x, y);
    - stance force bound ``fz_max``: the vertical force a foot can push at the standing pose
      within the knee's (and thigh's) torque limits, ``tau / lever`` (A1: 223 N against its
      preset's 200 N; Aliengo: 261 N against 300 N);
    - swing stiffness: 500 N/m at the A1's leg mass, growing as mass^0.63 (700 N/m at the
      Aliengo's); damping 12 N s/m scaled by the square root of the stiffness.

    Everything else (period, duty, trunk gains, which are accelerations per kilogram) is the
    default :class:`GaitConfig`.

    Raises:
        ConfigError: an override is not a GaitConfig field or is out of range.
    """
    import dataclasses

    c = controller
    leg = float(np.mean([a + b for a, b in zip(c._l1, c._l2)]))
    m_leg = float(np.mean([sum(float(c.model.body_mass[b]) for b in bodies)
                           for bodies in c.leg_bodies]))
    caps = []
    for k in range(4):
        _, q1, q2 = c.home[k].tolist()
        l1, l2 = c._l1[k], c._l2[k]
        lever_knee = abs(l2 * math.sin(q1 + q2))
        lever_thigh = abs(l1 * math.sin(q1) + l2 * math.sin(q1 + q2))
        tau_thigh = min(abs(c._lo[3 * k + 1]), abs(c._hi[3 * k + 1]))
        tau_knee = min(abs(c._lo[3 * k + 2]), abs(c._hi[3 * k + 2]))
        caps.append(min(tau_knee / max(lever_knee, 1e-6), tau_thigh / max(lever_thigh, 1e-6)))
    step = 0.07 + (leg - _A1_LEG) * (0.08 - 0.07) / (_ALIENGO_LEG - _A1_LEG)
    kp = 500.0 * (m_leg / _A1_LEG_MASS) ** 0.63
    derived = GaitConfig(step_height=round(max(step, 0.02), 4),
                         max_step=(round(0.3 * leg, 4), round(0.2 * leg, 4)),
                         fz_max=round(max(min(caps), 4.0), 1), swing_kp=round(kp, 1),
                         swing_kd=round(12.0 * math.sqrt(kp / 500.0), 2))
    fields = {f.name for f in dataclasses.fields(GaitConfig)}
    bad = [k for k in overrides if k not in fields]
    if bad:
        raise ConfigError(f"gait override(s) {bad} are not GaitConfig fields; allowed: "
                          f"{', '.join(sorted(fields))}")
    try:
        return dataclasses.replace(derived, **overrides)  # type: ignore[arg-type]
    except TypeError as exc:
        raise ConfigError(f"gait overrides {overrides!r}: {exc}") from None


def is_fallen(model: mujoco.MjModel, data: mujoco.MjData, prefix: str, spec: BaseSpec,
              ground: Callable[[float, float], float] | None = None) -> bool:
    """Whether the legged robot ``prefix`` (e.g. ``'r1/'``) has fallen: its trunk below half its
    standing height above the ground (``ground(x, y)`` [m], the floor at z = 0 when ``None``),
    or tilted over 45 degrees."""
    b = model.body(prefix + spec.root_body).id
    x, y, z = data.xpos[b].tolist()
    g = 0.0 if ground is None else ground(x, y)
    return bool(z - g < 0.5 * spec.height or data.xmat[b, 8] < _COS45)


class LeggedController:
    """Trotting controller of one legged robot in a compiled scene.

    Args:
        model: the compiled scene.
        prefix: the robot's name prefix, e.g. ``'r1/'``.
        spec: the base part (``coopmanip.models.robots.base_spec('a1')``).
        config: gait and gains; :func:`gait_config` of ``spec.name`` when omitted.
        arm_root: the arm's root body under the prefix (``'arm/base_link'``), or ``None``; a
            missing body means no arm.

    Use: :meth:`reset` once after the state is set, :meth:`set_command` whenever the operator
    changes the twist, :meth:`compute` at every control step (it writes the 12 leg torques into
    ``data.ctrl``).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        prefix: str,
        spec: BaseSpec,
        config: GaitConfig | None = None,
        arm_root: str | None = "arm/base_link",
    ) -> None:
        if spec.kind != "legged":
            raise ConfigError(f"LeggedController needs a legged base, got {spec.name!r} "
                              f"(kind {spec.kind!r})")
        self.model = model
        self.prefix = prefix
        self.spec = spec
        self.config = config if config is not None else gait_config(spec.name)
        #: the ground's height under a point, ``ground(x, y)`` [m], for :meth:`is_fallen`
        #: (``None``: the floor at z = 0); the scene's terrain sets it
        self.ground: Callable[[float, float], float] | None = None
        self._lookup(model, prefix, spec, arm_root)
        self._inertial_model(model)
        self._allocate()
        self._cmd = [0.0, 0.0, 0.0]
        self._ref_cmd = [0.0, 0.0, 0.0]

    # ------------------------------------------------------------------ set-up

    def _id(self, objtype: mujoco.mjtObj, name: str, what: str) -> int:
        i = mujoco.mj_name2id(self.model, objtype, self.prefix + name)
        if i < 0:
            count = {mujoco.mjtObj.mjOBJ_BODY: self.model.nbody,
                     mujoco.mjtObj.mjOBJ_JOINT: self.model.njnt,
                     mujoco.mjtObj.mjOBJ_GEOM: self.model.ngeom,
                     mujoco.mjtObj.mjOBJ_SITE: self.model.nsite,
                     mujoco.mjtObj.mjOBJ_ACTUATOR: self.model.nu}[objtype]
            names = [mujoco.mj_id2name(self.model, objtype, k) for k in range(count)]
            raise UnknownNameError(what, self.prefix + name, [n for n in names if n][:24])
        return i

    def _lookup(self, model: mujoco.MjModel, prefix: str, spec: BaseSpec,
                arm_root: str | None) -> None:
        self.trunk = self._id(mujoco.mjtObj.mjOBJ_BODY, spec.root_body, "body")
        root = next((j for j in range(model.njnt) if model.jnt_bodyid[j] == self.trunk
                     and model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE), None)
        if root is None:
            raise ConfigError(f"{prefix}{spec.root_body} has no free joint; a legged base at "
                              "'gait' fidelity needs one")
        self._root_joint = model.joint(root).name
        self._root_q = int(model.jnt_qposadr[root])
        self._root_v = int(model.jnt_dofadr[root])
        jids = [self._id(mujoco.mjtObj.mjOBJ_JOINT, j, "joint") for j in spec.joints]
        acts = [self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, a, "actuator")
                for a in spec.joint_actuators]
        qadr = np.array([model.jnt_qposadr[j] for j in jids])
        vadr = np.array([model.jnt_dofadr[j] for j in jids])
        acts_a = np.array(acts)
        # contiguous blocks (the usual case) are read through views, without copies
        self._q_idx = _as_slice(qadr)
        self._v_idx = _as_slice(vadr)
        self._u_idx = _as_slice(acts_a)
        self._lo = model.actuator_ctrlrange[acts_a, 0].tolist()
        self._hi = model.actuator_ctrlrange[acts_a, 1].tolist()
        self.home = np.array(spec.home, dtype=float).reshape(4, 3)
        # leg geometry, read from the model: hip joint positions in the trunk frame, the thigh's
        # lateral offset, thigh and calf lengths, foot radius; each leg's bodies are those its
        # hip, thigh and calf joints move
        feet = spec.feet or tuple(f"{leg}_foot" for leg in LEG_NAMES)
        hips, yoff, l1, l2, rad, leg_bodies = [], [], [], [], [], []
        for k, leg in enumerate(LEG_NAMES):
            hip, thigh, calf = (int(model.jnt_bodyid[jids[3 * k + i]]) for i in range(3))
            foot = self._id(mujoco.mjtObj.mjOBJ_GEOM, feet[k], "geom")
            names = [model.joint(jids[3 * k + i]).name for i in range(3)]
            if model.body_parentid[hip] != self.trunk:
                raise ConfigError(f"{names[0]} (the {leg} hip) does not move a child body of "
                                  f"the trunk {prefix}{spec.root_body}")
            if model.body_parentid[thigh] != hip or model.body_parentid[calf] != thigh:
                raise ConfigError(f"{', '.join(names)}: a leg's hip, thigh and calf joints "
                                  "must move a chain of bodies, each the child of the last")
            if not all(np.allclose(model.body_quat[b], [1, 0, 0, 0]) for b in (hip, thigh, calf)):
                raise ConfigError(f"{prefix}{leg} leg bodies must not be rotated in their parents "
                                  "(the analytic leg kinematics assume it)")
            if model.geom_bodyid[foot] != calf:
                raise ConfigError(f"foot geom {model.geom(foot).name!r} is not on the calf "
                                  f"{model.body(calf).name!r} of leg {leg}")
            hx, hy = model.body_pos[hip][:2]
            if (hx > 0) != (leg[0] == "F") or (hy < 0) != (leg[1] == "R"):
                raise ConfigError(
                    f"leg joints {names} sit at ({hx:+.3f}, {hy:+.3f}) m from the trunk, not "
                    f"where the {leg} leg is; name the legs in the order FR, FL, RR, RL "
                    "(front right first; x forward, y left)")
            leg_bodies.append((hip, thigh, calf))
            hips.append(model.body_pos[hip].copy())
            yoff.append(model.body_pos[thigh][1])
            l1.append(-model.body_pos[calf][2])
            l2.append(-model.geom_pos[foot][2])
            rad.append(model.geom_size[foot][0])
            axes = [model.jnt_axis[jids[3 * k + i]] for i in range(3)]
            if not (np.allclose(axes[0], [1, 0, 0]) and np.allclose(axes[1], [0, 1, 0])
                    and np.allclose(axes[2], [0, 1, 0])):
                raise ConfigError(f"{prefix}{leg} joint axes must be x, y, y (Unitree layout)")
        #: each leg's hip, thigh and calf bodies
        self.leg_bodies = tuple(leg_bodies)
        self._hip_t = tuple(tuple(float(v) for v in h) for h in hips)
        self._yoff = [float(v) for v in yoff]
        self._l1 = [float(v) for v in l1]
        self._l2 = [float(v) for v in l2]
        self.foot_radius = float(rad[0])
        # per leg, for the inlined kinematics of compute: l1, l2, y0, hip x, y, z
        self._leg_geom = tuple((a, b, y) + h for a, b, y, h in
                               zip(self._l1, self._l2, self._yoff, self._hip_t))
        # where a foot sits under its hip at rest (trunk frame, x and y)
        self._nominal_t = tuple((h[0], h[1] + y) for h, y in zip(self._hip_t, self._yoff))
        self._arm = -1
        if arm_root is not None:
            self._arm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, prefix + arm_root)
        if self._arm >= 0 and model.body_rootid[self._arm] != model.body_rootid[self.trunk]:
            raise ConfigError(f"{prefix}{arm_root} is not carried by {prefix}{spec.root_body}")
        # mj_step fills cfrc_int only if some sensor needs it; otherwise we call it ourselves
        needs = {mujoco.mjtSensor.mjSENS_ACCELEROMETER, mujoco.mjtSensor.mjSENS_FORCE,
                 mujoco.mjtSensor.mjSENS_TORQUE, mujoco.mjtSensor.mjSENS_FRAMELINACC,
                 mujoco.mjtSensor.mjSENS_FRAMEANGACC}
        self._rne_in_step = any(int(t) in {int(n) for n in needs} for t in model.sensor_type)
        self._tree_root = int(model.body_rootid[self.trunk])
        self._mount = self._id(mujoco.mjtObj.mjOBJ_SITE, spec.mount_site, "site")
        if model.site_bodyid[self._mount] != self.trunk:
            raise ConfigError(f"{prefix}{spec.mount_site} must be a site of the trunk")
        # the feet's contact sensors (their sensordata addresses), if the model has them
        touch = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, f"{prefix}{leg}_touch")
                 for leg in LEG_NAMES]
        self._touch_adr = ([int(model.sensor_adr[t]) for t in touch] if min(touch) >= 0
                           else None)
        # the mount site in the trunk frame (a site's pos/quat are relative to its body)
        self._mount_b = tuple(float(v) for v in model.site_pos[self._mount])

    def _inertial_model(self, model: mujoco.MjModel) -> None:
        """Mass and composite inertia of the robot without its arm, at the home pose."""
        data = mujoco.MjData(model)
        data.qpos[self._root_q + 3 : self._root_q + 7] = [1, 0, 0, 0]
        data.qpos[self._q_idx] = self.home.ravel()
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        bodies = [b for b in range(model.nbody) if self._in_subtree(model, b, self.trunk)
                  and not (self._arm >= 0 and self._in_subtree(model, b, self._arm))]
        m = model.body_mass[bodies]
        self.mass = float(m.sum())
        self.arm_mass = float(model.body_subtreemass[self._arm]) if self._arm >= 0 else 0.0
        com = (m[:, None] * data.xipos[bodies]).sum(0) / self.mass
        inertia = np.zeros((3, 3))
        for b in bodies:
            rot = data.ximat[b].reshape(3, 3)
            d = data.xipos[b] - com
            inertia += rot @ np.diag(model.body_inertia[b]) @ rot.T
            inertia += model.body_mass[b] * (d @ d * np.eye(3) - np.outer(d, d))
        # trunk at identity orientation here, so these are in the trunk frame
        self._com_b = tuple((com - data.xpos[self.trunk]).tolist())
        self.inertia = inertia
        self._inertia_t = tuple(tuple(row) for row in inertia.tolist())

    @staticmethod
    def _in_subtree(model: mujoco.MjModel, b: int, root: int) -> bool:
        while b > 0:
            if b == root:
                return True
            b = int(model.body_parentid[b])
        return root == 0

    def _allocate(self) -> None:
        self._tau = [0.0] * 12
        self._derived_from: GaitConfig | None = None
        self._derive(self.config)
        self._bound_data: mujoco.MjData | None = None

    def _derive(self, c: GaitConfig) -> None:
        """The constants :meth:`compute` takes from the config ``c``; computed again when
        ``self.config`` is replaced."""
        self._use_arm = self._arm >= 0 and c.use_arm_wrench
        self._Sf = tuple(float(v) for v in c.qp_weights[:3])
        self._St = tuple(float(v) for v in c.qp_weights[3:])
        self._St_sqrt = tuple(math.sqrt(v) for v in self._St)
        # the QP's regularisation: H = A' S A + lam I, g = -(A' S w + smooth f_prev)
        lam = c.qp_reg + c.qp_smooth
        self._smooth = float(c.qp_smooth)
        self._lam = float(lam)
        self._lam_s = tuple(self._lam / v for v in self._Sf + self._St)
        self._kappa = self._smooth / self._lam
        # force part of the QP Hessian, T' S_f T with T = [I ... I], plus the regularisation
        self._H0 = {}
        for n in range(1, 5):
            T = np.tile(np.eye(3), (1, n))
            reg = lam * np.eye(3 * n)
            self._H0[n] = (T.T * np.array(self._Sf)) @ T + reg
        self._pyramids(c.friction)
        self._fz_lim = (float(c.fz_min), float(c.fz_max))
        # swing timing (the same expressions as per call, so the same floats)
        self._t_sw = (1.0 - c.duty) * c.period
        self._t_st = c.duty * c.period
        self._derived_from = c

    def _pyramids(self, mu: float) -> None:
        """The QP's friction pyramid rows and bounds for 1..4 stance feet (simple bounds
        first: daqp), for the friction coefficient ``mu``."""
        c = self.config
        self._qp_const = {}
        for n in range(1, 5):
            nv = 3 * n
            C = np.zeros((4 * n, nv))
            bu = np.full(nv + 4 * n, 1e30)
            bl = np.full(nv + 4 * n, -1e30)
            for i in range(n):
                for k, (ax, sgn) in enumerate(((0, -1), (0, 1), (1, -1), (1, 1))):
                    C[4 * i + k, 3 * i + ax] = 1.0
                    C[4 * i + k, 3 * i + 2] = sgn * mu
                    if sgn < 0:
                        bu[nv + 4 * i + k] = 0.0  # f_t - mu f_z <= 0
                    else:
                        bl[nv + 4 * i + k] = 0.0  # f_t + mu f_z >= 0
                bl[3 * i + 2] = c.fz_min
                bu[3 * i + 2] = c.fz_max
            self._qp_const[n] = (C, bu, bl, np.zeros(nv + 4 * n, dtype=np.int32))
        self._mu = float(mu)

    def _fit_ground(self) -> None:
        """The ground plane through the recent stance footholds (foot centres, world):
        ``self._plane = (x, y, z, slope_x, slope_y)`` (their centroid and the height's
        gradient); the QP's friction narrowed for its tilt."""
        pts = self._ground_pts
        n = len(pts)
        if n < 3:
            return
        mx = sum(p[0] for p in pts) / n
        my = sum(p[1] for p in pts) / n
        mz = sum(p[2] for p in pts) / n
        sxx = syy = sxy = sxz = syz = 0.0
        for x, y, z in pts:
            dx, dy, dz = x - mx, y - my, z - mz
            sxx += dx * dx
            syy += dy * dy
            sxy += dx * dy
            sxz += dx * dz
            syz += dy * dz
        lam = self.config.terrain_ridge
        a, b, d = sxx + lam, sxy, syy + lam
        det = a * d - b * b
        if det <= 1e-12:  # footholds on a line (or one point) and no ridge: keep the last plane
            return
        gx = (d * sxz - b * syz) / det
        gy = (a * syz - b * sxz) / det
        t = math.hypot(gx, gy)
        t_max = math.tan(math.radians(20.0))
        if t > t_max:
            gx, gy, t = gx * t_max / t, gy * t_max / t, t_max
        self._plane = (mx, my, mz, gx, gy)
        # the widest world-aligned pyramid inside a cone of friction mu tilted by atan(t)
        mu = self.config.friction
        mu_eff = max(0.1, (mu - t) / (1.0 + mu * t))
        if abs(mu_eff - self._mu) > 0.005:
            self._pyramids(mu_eff)

    def _ground_z(self, x: float, y: float) -> float:
        """The fitted ground's foot-centre height at ``(x, y)`` [m]."""
        mx, my, mz, gx, gy = self._plane
        return mz + gx * (x - mx) + gy * (y - my)

    def _bind(self, data: mujoco.MjData) -> None:
        """Views of the parts of ``data`` that :meth:`compute` reads and writes (an ``MjData``'s
        buffers never move, so they stay valid for as long as ``data`` lives)."""
        qa, va = self._root_q, self._root_v
        self._d_root_q = data.qpos[qa : qa + 7]
        self._d_root_v = data.qvel[va : va + 6]
        self._d_q = _View.of(data.qpos, self._q_idx)
        self._d_qd = _View.of(data.qvel, self._v_idx)
        self._d_bias = _View.of(data.qfrc_bias, self._v_idx)
        self._d_ctrl = _View.of(data.ctrl, self._u_idx)
        self._d_xmat = data.xmat[self.trunk]
        if self._arm >= 0:
            self._d_cfrc = data.cfrc_int[self._arm]
            self._d_com = data.subtree_com[self._tree_root]
            self._d_mount = data.site_xpos[self._mount]
        self._bound_data = data

    def __getstate__(self) -> dict:
        # the views are not pickled along (a copy's would not look into the copied data)
        state = self.__dict__.copy()
        state["_bound_data"] = None
        for k in [k for k in state if k.startswith("_d_")]:
            del state[k]
        return state

    # ------------------------------------------------------------------ public API

    def reset(self, data: mujoco.MjData, base_state: BaseState | None = None) -> None:
        """Start standing still at the current pose (call after setting the state)."""
        if base_state is None:
            base_state = BaseState.from_data(self.model, data, self._root_joint)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, base_state.quat)
        self._t_last = float(data.time)
        self._fresh = True
        self._phase = 0.0
        self._walking = False
        self._idle_time = 0.0
        self._yaw_d = math.atan2(R[3], R[0])
        self._pos_d = [float(base_state.pos[0]), float(base_state.pos[1])]
        self._cmd[:] = [0.0, 0.0, 0.0]
        self._ref_cmd[:] = [0.0, 0.0, 0.0]
        self._stance = [True] * 4
        self._swing_start = [(0.0, 0.0, 0.0)] * 4
        self._f_prev = [(0.0, 0.0, self.mass * _G / 4) for _ in range(4)]
        self._wrench = [0.0] * 6
        self._wrench_init = False
        self._shift = [0.0, 0.0]
        self._shift_init = False
        self._z_floor = float(base_state.pos[2]) - self.spec.height
        self._ground_pts: deque = deque(maxlen=self.config.terrain_points)
        zc = self._z_floor + self.foot_radius
        self._plane = (float(base_state.pos[0]), float(base_state.pos[1]), zc, 0.0, 0.0)
        if abs(self._mu - self.config.friction) > 1e-12:
            self._pyramids(self.config.friction)
        self._last_forces = [0.0] * 12
        self.last_qp_status = 1

    def set_command(self, vx: float, vy: float, yaw_rate: float) -> None:
        """The base twist in the trunk's heading frame [m/s, m/s, rad/s], clipped to the
        config's limits (``max_vx``, ``max_vy``, ``max_yaw_rate``)."""
        c = self.config
        vals = (float(vx), float(vy), float(yaw_rate))
        if not all(math.isfinite(v) for v in vals):
            raise InvalidState(f"twist command must be finite, got {vals}")
        self._cmd[0] = min(max(vals[0], -c.max_vx), c.max_vx)
        self._cmd[1] = min(max(vals[1], -c.max_vy), c.max_vy)
        self._cmd[2] = min(max(vals[2], -c.max_yaw_rate), c.max_yaw_rate)

    @property
    def command(self) -> np.ndarray:
        """The clipped command (vx, vy, yaw rate), shape (3,) [m/s, m/s, rad/s]."""
        return np.array(self._cmd)

    def due(self, time: float) -> bool:
        """Whether :meth:`compute` at ``time`` [s] updates the torques, rather than re-applying
        the last ones: the first call after :meth:`reset`, a call ``config.control_dt`` or more
        after the last update, or one whose clock went back."""
        if self._fresh:
            return True
        dt = time - self._t_last
        return not (0.0 <= dt < self.config.control_dt - 1e-9)

    @property
    def walking(self) -> bool:
        """Whether the gait is stepping (else the robot stands on four feet)."""
        return self._walking

    @property
    def last_forces(self) -> np.ndarray:
        """The ground forces of the last update, on each foot (world frame, zeros for swing
        feet), shape (4, 3) [N] (a new array at each read)."""
        return np.array(self._last_forces).reshape(4, 3)

    def arm_wrench(self, data: mujoco.MjData) -> np.ndarray:
        """What the arm does to the trunk: force [N] and torque about the mount point [N m],
        world frame, shape (6,) (force first); zeros without an arm.

        This is ``-cfrc_int`` of the arm's root body moved to the mount point: what a perfect
        six-axis force/torque sensor between trunk and arm reads (the arm's weight, its
        inertial forces, and every force on it, the grasp included).
        """
        out = np.zeros(6)
        if self._arm < 0:
            return out
        if not self._rne_in_step:
            mujoco.mj_rnePostConstraint(self.model, data)
        f = -data.cfrc_int[self._arm, 3:]
        # cfrc_int is about the subtree centre of mass of the tree's root body
        lever = data.subtree_com[self._tree_root] - data.site_xpos[self._mount]
        out[:3] = f
        out[3:] = -data.cfrc_int[self._arm, :3] + np.cross(lever, f)
        return out

    def compute(
        self,
        data: mujoco.MjData,
        base_state: BaseState | None = None,
        external_wrench: np.ndarray | None = None,
        encoders: LegReading | None = None,
    ) -> np.ndarray:
        """Leg torques for this instant, written into ``data.ctrl``; returns them, shape (12,)
        [N m], in ``spec.joints`` order. Call it at every physics step (or at least every
        ``config.control_dt``); between updates it holds the last torques.

        Args:
            data: the simulation state (joint encoders are read from it; so is the base unless
                ``base_state`` is given).
            base_state: an estimate of the trunk's pose and velocity; ``None`` reads the free
                joint (ground truth).
            external_wrench: what the arm (or anything on the mount) does to the trunk: force
                [N] and torque [N m] about the mount point, world frame, shape (6,); ``None``
                reads the mount force/torque sensor (:meth:`arm_wrench`) if the config says to
                compensate the arm, else zeros.
            encoders: the legs' joint readings and the bias torques worked out from them and
                ``base_state`` (:class:`LegReading`, e.g. a
                :class:`~coopmanip.controllers.estimation.TrunkEstimator`'s noisy encoders);
                ``None`` reads the joints and ``qfrc_bias`` from ``data`` (exact).
        """
        # An update is the stages below, in this order. They work on Python floats and tuples:
        # on 3-vectors and 3x3 matrices a numpy call costs more than the arithmetic it does.
        # :meth:`_compute_reference` is the same update in plain numpy, stage by stage: the
        # reference the tests hold these to. Constants derived from the config and views of
        # ``data``'s arrays are made once (again when either object changes).
        c = self.config
        if c is not self._derived_from:
            self._derive(c)
        if data is not self._bound_data:
            self._bind(data)
        t = float(data.time)
        if self._fresh:
            dt = 0.0
            self._fresh = False
        else:
            dt = t - self._t_last
            if 0.0 <= dt < c.control_dt - 1e-9:  # not due (:meth:`due`): hold the last torques
                self._d_ctrl[:] = self._tau
                return np.array(self._tau)
            if dt > 0.1 or dt < 0.0:  # the clock was reset or jumped: one nominal period
                dt = c.control_dt
        self._t_last = t

        pos, rot, vel, omega_b = self._state_estimate(base_state)
        yaw = math.atan2(rot[3], rot[0])
        if encoders is None:
            kin = self._leg_states(self._d_q.tolist())
            qd_l = bias_l = None
        else:
            qd_l, bias_l = encoders.qd, encoders.bias
            kin = encoders.kin if encoders.kin is not None else self._leg_states(encoders.q)
        com, arm_force, arm_torque = self._arm_load(data, external_wrench, pos, rot, dt)
        v_d, pos_err, yaw_err = self._track_reference(dt, pos, yaw)
        touch = (self._touched(data) if c.terrain_adapt and self._touch_adr is not None
                 else None)
        stance, phases, idx, rel = self._contact_schedule(dt, kin, pos, rot, com, vel, v_d,
                                                          touch)
        wrench = self._desired_wrench(pos, rot, vel, omega_b, v_d, pos_err, yaw_err,
                                      arm_force, arm_torque)
        forces_b = self._stance_forces(idx, rel, wrench, rot)
        shift = (self._filtered_shift(com[2], arm_force + arm_torque[:2], dt) if c.foot_shift
                 else (0.0, 0.0))
        if len(idx) < 4:
            self._swing_forces(forces_b, stance, phases, pos, rot, vel, omega_b, kin,
                               self._d_qd.tolist() if qd_l is None else qd_l, v_d, yaw, shift)
        out = self._joint_torques(kin, forces_b,
                                  self._d_bias.tolist() if bias_l is None else bias_l)
        self._tau = out
        tau = np.array(out)
        self._d_ctrl[:] = tau
        return tau

    # ------------------------------------------------------------------ update stages

    def _state_estimate(self, base_state: BaseState | None) -> tuple[tuple[float, ...], ...]:
        """The trunk's position (world) [m], rotation (world from trunk, 9 entries row-major),
        linear velocity (world) [m/s] and angular velocity (trunk frame) [rad/s]: from
        ``base_state``, or from the trunk's free joint when it is ``None``."""
        if base_state is None:
            px, py, pz, qw, qx, qy, qz = self._d_root_q.tolist()
            vx, vy, vz, wbx, wby, wbz = self._d_root_v.tolist()
        else:
            if not isinstance(base_state, BaseState):
                raise InvalidState(
                    f"base_state must be a BaseState or None, got {type(base_state).__name__}"
                )
            px, py, pz = base_state.pos.tolist()
            qw, qx, qy, qz = base_state.quat.tolist()
            vx, vy, vz = base_state.lin_vel.tolist()
            wbx, wby, wbz = base_state.ang_vel.tolist()
        rot = quat_rows(qw, qx, qy, qz)  # world from trunk
        return (px, py, pz), rot, (vx, vy, vz), (wbx, wby, wbz)

    def _leg_states(self, q: list[float]) -> list[tuple]:
        """Per leg: its foot centre in the trunk frame [m] and the foot's 3x3 Jacobian with
        respect to the leg's joints (row-major), ``(x, y, z, J)``, for the 12 joint angles
        ``q`` [rad]: :meth:`_leg` for the four legs, inlined."""
        sin, cos = math.sin, math.cos
        kin = []
        for (l1, l2, y0, hx, hy, hz), q1, q2, q3 in zip(self._leg_geom, q[0::3], q[1::3],
                                                        q[2::3]):
            s1, c1 = sin(q1), cos(q1)
            s2, c2 = sin(q2), cos(q2)
            s23, c23 = sin(q2 + q3), cos(q2 + q3)
            x = -l1 * s2 - l2 * s23
            z0 = -l1 * c2 - l2 * c23
            y = y0 * c1 - z0 * s1
            z = y0 * s1 + z0 * c1
            dz3 = l2 * s23
            j2, j3, j4, j5, j6, j7, j8 = -l2 * c23, -z, s1 * x, -s1 * dz3, y, -c1 * x, c1 * dz3
            kin.append((hx + x, hy + y, hz + z, (0.0, z0, j2, j3, j4, j5, j6, j7, j8)))
        return kin

    def _arm_load(self, data: mujoco.MjData, external_wrench: np.ndarray | None,
                  pos: tuple[float, ...], rot: tuple[float, ...], dt: float
                  ) -> tuple[tuple[float, ...], ...]:
        """The robot's centre of mass (world) [m], and the arm's wrench on the trunk, low-passed
        over ``dt`` [s]: its force (world) [N] and its torque about the centre of mass (world)
        [N m]. The wrench is ``external_wrench`` (about the mount point) or, when it is
        ``None``, the mount sensor's reading (:meth:`_sensed_wrench`)."""
        if external_wrench is None:
            w = self._sensed_wrench(data, rot)
        else:
            wa = np.asarray(external_wrench, dtype=float)
            if wa.shape != (6,) or not np.all(np.isfinite(wa)):
                raise InvalidState(
                    f"external_wrench must be 6 finite numbers (force, torque), got {wa!r}"
                )
            w = tuple(wa.tolist())
        wf = self._wrench
        if not self._wrench_init:
            wf[:] = w
            self._wrench_init = True
        else:
            a = dt / self.config.wrench_filter
            a = a if a < 1.0 else 1.0  # min(1, a) (a builtin call costs more)
            u0, u1, u2, u3, u4, u5 = wf
            wf[:] = (u0 + a * (w[0] - u0), u1 + a * (w[1] - u1), u2 + a * (w[2] - u2),
                     u3 + a * (w[3] - u3), u4 + a * (w[4] - u4), u5 + a * (w[5] - u5))
        fex, fey, fez, mex, mey, mez = wf
        px, py, pz = pos
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
        # the centre of mass and the mount point, from the (estimated) trunk pose
        cbx, cby, cbz = self._com_b
        cx = px + r00 * cbx + r01 * cby + r02 * cbz
        cy = py + r10 * cbx + r11 * cby + r12 * cbz
        cz = pz + r20 * cbx + r21 * cby + r22 * cbz
        mbx, mby, mbz = self._mount_b
        dox = r00 * (mbx - cbx) + r01 * (mby - cby) + r02 * (mbz - cbz)
        doy = r10 * (mbx - cbx) + r11 * (mby - cby) + r12 * (mbz - cbz)
        doz = r20 * (mbx - cbx) + r21 * (mby - cby) + r22 * (mbz - cbz)
        # the arm's torque about the centre of mass: M + (p_mount - c) x F
        return ((cx, cy, cz), (fex, fey, fez),
                (mex + doy * fez - doz * fey, mey + doz * fex - dox * fez,
                 mez + dox * fey - doy * fex))

    def _track_reference(self, dt: float, pos: tuple[float, ...], yaw: float
                         ) -> tuple[tuple[float, float], tuple[float, float], float]:
        """Advance the reference by ``dt`` [s]: the command, rate-limited, integrated into a
        desired planar pose that runs at most ``max_pos_error`` / ``max_yaw_error`` ahead of
        the trunk. Returns the desired velocity (world x, y) [m/s], the position error (world
        x, y) [m] and the heading error [rad] to the trunk at ``pos``, ``yaw``."""
        c = self.config
        ref = self._ref_cmd
        cmd = self._cmd
        lim_v, lim_w = c.max_acc * dt, c.max_yaw_acc * dt
        # ref += clip(cmd - ref, -lim, lim), spelt out (as min(max(.)) gives it, faster)
        e0, e1, e2 = cmd[0] - ref[0], cmd[1] - ref[1], cmd[2] - ref[2]
        ref[0] += -lim_v if -lim_v > e0 else (lim_v if lim_v < e0 else e0)
        ref[1] += -lim_v if -lim_v > e1 else (lim_v if lim_v < e1 else e1)
        ref[2] += -lim_w if -lim_w > e2 else (lim_w if lim_w < e2 else e2)
        yaw_d = (self._yaw_d + ref[2] * dt + _PI) % _TWO_PI - _PI  # _wrap, inlined
        cyd, syd = math.cos(yaw_d), math.sin(yaw_d)
        vdx = cyd * ref[0] - syd * ref[1]
        vdy = syd * ref[0] + cyd * ref[1]
        px, py = pos[0], pos[1]
        pd = self._pos_d
        pd[0] += vdx * dt
        pd[1] += vdy * dt
        ex, ey = pd[0] - px, pd[1] - py
        n = math.hypot(ex, ey)
        max_e = c.max_pos_error
        if n > max_e:  # do not chase a pose the trunk was pushed far away from
            pd[0] = px + ex * (max_e / n)
            pd[1] = py + ey * (max_e / n)
            ex, ey = pd[0] - px, pd[1] - py
        yaw_err = (yaw_d - yaw + _PI) % _TWO_PI - _PI
        if abs(yaw_err) > c.max_yaw_error:
            yaw_err = math.copysign(c.max_yaw_error, yaw_err)
            yaw_d = _wrap(yaw + yaw_err)
        self._yaw_d = yaw_d
        return (vdx, vdy), (ex, ey), yaw_err

    def _touched(self, data: mujoco.MjData) -> list[bool]:
        """Per foot, whether its contact sensor reads a touchdown (``touch_threshold``)."""
        sd, th = data.sensordata, self.config.touch_threshold
        return [float(sd[a]) > th for a in self._touch_adr or ()]

    def _touch_adjust(self, scheduled: list[bool], phases: list[float],
                      touch: list[bool] | None) -> list[bool]:
        """The schedule's stance flags corrected by the feet's contact sensors (see
        ``GaitConfig.terrain_adapt``): early touchdowns join the stance, late ones wait."""
        if touch is None or not self._walking:
            return scheduled
        c = self.config
        duty = c.duty
        out = []
        for i, (down, ph) in enumerate(zip(scheduled, phases)):
            if not down and touch[i] and (ph - duty) / (1.0 - duty) >= 0.5:
                down = True  # early touchdown
            elif (down and not touch[i] and ph < c.late_window * duty
                  and not self._stance[i]):
                down = False  # late touchdown: not on the ground yet
            out.append(down)
        return out

    def _contact_schedule(self, dt: float, kin: list, pos: tuple[float, ...],
                          rot: tuple[float, ...], com: tuple[float, ...],
                          vel: tuple[float, ...], v_d: tuple[float, float],
                          touch: list[bool] | None = None
                          ) -> tuple[list[bool], list[float], list[int], list[tuple]]:
        """Advance the gait by ``dt`` [s] and say which feet are down: per leg whether it is in
        stance and its gait phase in [0, 1), the stance legs' indices and their feet from the
        centre of mass ``com`` (world) [m]. Records where each lifting foot leaves the ground
        (the start of its swing) and the floor height under the stance feet."""
        vx, vy = vel[0], vel[1]
        self._update_gait(dt, kin, vx - v_d[0], vy - v_d[1], vx, vy)
        p = self._phase
        phases = [(p + o) % 1.0 for o in _TROT_OFFSETS]
        duty = self.config.duty
        walking = self._walking
        was, start = self._stance, self._swing_start
        px, py, pz = pos
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
        cx, cy, cz = com
        stance = []
        idx = []
        rel = []
        zs = 0.0
        fit = False
        sched = [(not walking) or phases[i] < duty for i in range(4)]
        if touch is not None:
            sched = self._touch_adjust(sched, phases, touch)
        for i in range(4):
            down = sched[i]
            stance.append(down)
            if down or was[i]:
                bx, by, bz, _ = kin[i]  # the foot in the world
                x = px + r00 * bx + r01 * by + r02 * bz
                y = py + r10 * bx + r11 * by + r12 * bz
                z = pz + r20 * bx + r21 * by + r22 * bz
                if down:
                    idx.append(i)
                    rel.append((x - cx, y - cy, z - cz))
                    zs += z
                else:  # lifts off now
                    start[i] = (x, y, z)
                    if self.config.terrain_adapt:
                        self._ground_pts.append((x, y, z))
                        fit = True
        self._stance = stance
        if fit:
            self._fit_ground()
        if idx:
            self._z_floor = zs / len(idx) - self.foot_radius
        return stance, phases, idx, rel

    def _desired_wrench(self, pos: tuple[float, ...], rot: tuple[float, ...],
                        vel: tuple[float, ...], omega_b: tuple[float, ...],
                        v_d: tuple[float, float], pos_err: tuple[float, float], yaw_err: float,
                        arm_force: tuple[float, ...], arm_torque: tuple[float, ...]
                        ) -> tuple[float, ...]:
        """The wrench the stance feet should put on the centre of mass (world frame): force [N]
        then torque [N m]. PD on the pose error (height above the floor, level trunk, heading)
        and the velocity error, times the mass and the inertia, plus gravity, minus the
        arm's wrench."""
        c = self.config
        kp, kd, m = c.kp_pos, c.kd_pos, self.mass
        vx, vy, vz = vel
        vdx, vdy = v_d
        ex, ey = pos_err
        fex, fey, fez = arm_force
        ez = self._z_floor + self.spec.height - pos[2]
        fdx = m * (kp[0] * ex + kd[0] * (vdx - vx)) - fex
        fdy = m * (kp[1] * ey + kd[1] * (vdy - vy)) - fey
        fdz = m * (kp[2] * ez + kd[2] * (0.0 - vz) + _G) - fez
        # orientation error (world, small-angle): z_trunk x e_z levels the trunk; yaw to target
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
        wbx, wby, wbz = omega_b
        wwx = r00 * wbx + r01 * wby + r02 * wbz
        wwy = r10 * wbx + r11 * wby + r12 * wbz
        wwz = r20 * wbx + r21 * wby + r22 * wbz
        kr, kw = c.kp_rot, c.kd_rot
        ax = kr[0] * r12 + kw[0] * (0.0 - wwx)
        ay = kr[1] * (-r02) + kw[1] * (0.0 - wwy)
        az = kr[2] * yaw_err + kw[2] * (self._ref_cmd[2] - wwz)
        # torque = R I R^T alpha - arm torque
        bx = r00 * ax + r10 * ay + r20 * az
        by = r01 * ax + r11 * ay + r21 * az
        bz = r02 * ax + r12 * ay + r22 * az
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = self._inertia_t
        jx = i00 * bx + i01 * by + i02 * bz
        jy = i10 * bx + i11 * by + i12 * bz
        jz = i20 * bx + i21 * by + i22 * bz
        tex, tey, tez = arm_torque
        return (fdx, fdy, fdz, r00 * jx + r01 * jy + r02 * jz - tex,
                r10 * jx + r11 * jy + r12 * jz - tey, r20 * jx + r21 * jy + r22 * jz - tez)

    def _stance_forces(self, idx: list[int], rel: list[tuple], wrench: tuple[float, ...],
                       rot: tuple[float, ...]) -> list[tuple[float, float, float]]:
        """Per leg, the force it pushes its foot with (trunk frame) [N]: for the stance legs
        ``idx`` (feet at ``rel`` from the centre of mass), minus the ground forces of
        :meth:`_solve_qp` for ``wrench``; zeros for the others. Records the ground forces
        (:attr:`last_forces`)."""
        forces_b = [(0.0, 0.0, 0.0)] * 4
        last = [0.0] * 12
        if idx:
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
            f = self._solve_qp(idx, rel, wrench)
            for k, i in enumerate(idx):
                gx, gy, gz = f[3 * k], f[3 * k + 1], f[3 * k + 2]
                last[3 * i], last[3 * i + 1], last[3 * i + 2] = gx, gy, gz
                # the leg pushes the ground with -f: in the trunk frame, -R^T f
                forces_b[i] = (-(r00 * gx + r10 * gy + r20 * gz),
                               -(r01 * gx + r11 * gy + r21 * gz),
                               -(r02 * gx + r12 * gy + r22 * gz))
        self._last_forces = last
        return forces_b

    def _joint_torques(self, kin: list, forces_b: list[tuple[float, float, float]],
                       bias: list[float]) -> list[float]:
        """The 12 leg torques [N m]: ``J^T F`` per leg (``forces_b``, trunk frame) plus the legs'
        gravity/Coriolis terms ``bias``, clipped to the motors' ranges."""
        raw: list[float] = []
        for (_, _, _, J), (fx, fy, fz), b0, b1, b2 in zip(
            kin, forces_b, bias[0::3], bias[1::3], bias[2::3]
        ):
            raw += (J[3] * fy + J[6] * fz + b0,
                    J[1] * fx + J[4] * fy + J[7] * fz + b1,
                    J[2] * fx + J[5] * fy + J[8] * fz + b2)
        # min(max(v, lo), hi), spelt out
        return [lo if lo > v else (hi if hi < v else v)
                for v, lo, hi in zip(raw, self._lo, self._hi)]

    def is_fallen(self, data: mujoco.MjData) -> bool:
        """Whether this robot has fallen: trunk below half its standing height above the
        ground under it (:attr:`ground`; the floor at z = 0 when ``None``), or tilted over 45
        degrees (ground truth from ``data``)."""
        b = self.trunk
        x, y, z = data.xpos[b].tolist()
        g = 0.0 if self.ground is None else self.ground(x, y)
        return bool(z - g < 0.5 * self.spec.height or data.xmat[b, 8] < _COS45)

    def mount_reading(self, data: mujoco.MjData, base_state: BaseState) -> np.ndarray:
        """The mount force/torque sensor's reading (:meth:`arm_wrench`, taken in the trunk
        frame as a sensor would) turned to the world with ``base_state``'s rotation: force
        [N] and torque about the mount point [N m], shape (6,); zeros without the arm's
        compensation. What :meth:`compute` reads itself when ``external_wrench`` is ``None``:
        this is the sensor's side of it, for a caller that keeps sensors and controller
        apart."""
        if data is not self._bound_data:
            self._bind(data)
        return np.array(self._sensed_wrench(data, quat_rows(*base_state.quat.tolist())))

    def leg_kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Foot centres in the trunk frame, shape (4, 3) [m], and their Jacobians with respect
        to each leg's three joints, shape (4, 3, 3), for leg joint angles ``q`` (12,) [rad]."""
        q = np.asarray(q, dtype=float).ravel()
        if q.shape != (12,):
            raise InvalidState(f"q must have 12 leg joint angles, got shape {q.shape}")
        kin = [self._leg(i, *q[3 * i : 3 * i + 3].tolist()) for i in range(4)]
        return (np.array([k[:3] for k in kin]), np.array([k[3] for k in kin]).reshape(4, 3, 3))

    # ------------------------------------------------------------------ pieces

    def _sensed_wrench(self, data: mujoco.MjData, rot: tuple[float, ...]) -> tuple[float, ...]:
        """The mount force/torque reading (see :meth:`arm_wrench`), taken in the trunk frame as a
        sensor would and turned to the world with the (estimated) trunk rotation ``rot``.
        ``data`` must be the one :meth:`_bind` made the views of."""
        if not self._use_arm:
            return (0.0,) * 6
        if not self._rne_in_step:
            mujoco.mj_rnePostConstraint(self.model, data)
        t0, t1, t2, f0, f1, f2 = self._d_cfrc.tolist()
        ox, oy, oz = self._d_com.tolist()
        sx, sy, sz = self._d_mount.tolist()
        lx, ly, lz = ox - sx, oy - sy, oz - sz
        fx, fy, fz = -f0, -f1, -f2
        mx = -t0 + ly * fz - lz * fy
        my = -t1 + lz * fx - lx * fz
        mz = -t2 + lx * fy - ly * fx
        # into the trunk frame with the simulator's rotation, out with the estimate's
        x0, x1, x2, x3, x4, x5, x6, x7, x8 = self._d_xmat.tolist()
        fbx = x0 * fx + x3 * fy + x6 * fz
        fby = x1 * fx + x4 * fy + x7 * fz
        fbz = x2 * fx + x5 * fy + x8 * fz
        mbx = x0 * mx + x3 * my + x6 * mz
        mby = x1 * mx + x4 * my + x7 * mz
        mbz = x2 * mx + x5 * my + x8 * mz
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
        return (r00 * fbx + r01 * fby + r02 * fbz, r10 * fbx + r11 * fby + r12 * fbz,
                r20 * fbx + r21 * fby + r22 * fbz, r00 * mbx + r01 * mby + r02 * mbz,
                r10 * mbx + r11 * mby + r12 * mbz, r20 * mbx + r21 * mby + r22 * mbz)

    def _leg(self, i: int, q1: float, q2: float, q3: float) -> tuple[
        float, float, float, tuple[float, ...]
    ]:
        """Foot centre of leg ``i`` in the trunk frame and its 3x3 Jacobian, row-major.

        Hip abduction about x, then thigh and calf about y, with the thigh's lateral offset
        between the hip and thigh joints (the Unitree layout)."""
        l1, l2, y0 = self._l1[i], self._l2[i], self._yoff[i]
        s1, c1 = math.sin(q1), math.cos(q1)
        s2, c2 = math.sin(q2), math.cos(q2)
        s23, c23 = math.sin(q2 + q3), math.cos(q2 + q3)
        x = -l1 * s2 - l2 * s23
        z0 = -l1 * c2 - l2 * c23
        y = y0 * c1 - z0 * s1
        z = y0 * s1 + z0 * c1
        hx, hy, hz = self._hip_t[i]
        dz3 = l2 * s23
        return (hx + x, hy + y, hz + z,
                (0.0, z0, -l2 * c23, -z, s1 * x, -s1 * dz3, y, -c1 * x, c1 * dz3))

    def _phases(self) -> list[float]:
        p = self._phase
        return [(p + o) % 1.0 for o in _TROT_OFFSETS]

    def _update_gait(self, dt: float, kin: list, evx: float, evy: float, vx: float,
                     vy: float) -> None:
        c = self.config
        cmd, ref = self._cmd, self._ref_cmd
        moving = (abs(cmd[0]) > 1e-3 or abs(cmd[1]) > 1e-3 or abs(cmd[2]) > 1e-3
                  or abs(ref[0]) > 1e-3 or abs(ref[1]) > 1e-3 or abs(ref[2]) > 1e-3)
        if not self._walking:
            off = self._foot_offset(kin)
            pushed = math.hypot(evx, evy) > 0.25 or off > 0.08
            if moving or pushed or not c.stand_when_idle:
                self._walking = True
                self._idle_time = 0.0
                # the pair FL+RR lifts first: start right at the end of the four-foot phase
                self._phase = c.duty - 0.5
            return
        self._phase = (self._phase + dt / c.period) % 1.0
        if not c.stand_when_idle:
            return
        self._idle_time = 0.0 if moving else self._idle_time + dt
        if self._idle_time > c.period:
            # stop only in a four-foot phase, with the feet home and the trunk still
            all_down = all(ph < c.duty for ph in self._phases())
            if all_down and math.hypot(vx, vy) < 0.05 and self._foot_offset(kin) < 0.03:
                self._walking = False

    def _foot_offset(self, kin: list) -> float:
        """Largest horizontal distance of a foot from its nominal point under the hip [m]."""
        return max(max(abs(k[0] - n[0]), abs(k[1] - n[1])) for k, n in zip(kin, self._nominal_t))

    def _solve_qp(self, idx: list[int], rel: list[tuple[float, float, float]],
                  wrench: tuple[float, ...]) -> list[float]:
        """Ground forces on the stance feet ``idx`` (world frame, 3 per foot) [N], at ``rel``
        from the centre of mass, whose wrench best matches ``wrench`` (force, torque).

        min (A f - w)' S (A f - w) + reg |f|^2 + smooth |f - f_prev|^2 under friction pyramids
        and normal-force bounds; A = [I ... I; [r_1]x ... [r_n]x].

        The cost is strictly convex, so where its unconstrained minimiser meets every
        constraint it is the solution (what daqp returns then, after one iteration: nearly
        every call while walking or standing). It is computed first, in plain floats
        (:meth:`_qp_two_feet`, :meth:`_qp_many_feet`); daqp solves the QP only where it
        breaks a constraint (or for one stance foot, or three or more nearly on a line)."""
        n = len(idx)
        fp = self._f_prev
        f = None
        if n == 2:
            f = self._qp_two_feet(rel, wrench, fp[idx[0]], fp[idx[1]])
        elif n > 2:
            f = self._qp_many_feet(rel, wrench, fp if n == 4 else [fp[i] for i in idx])
        if f is None:
            f = self._qp_daqp(idx, rel, wrench)
        else:
            self.last_qp_status = 1  # daqp's "optimal"
        fp[:] = _ZERO4
        for k, i in enumerate(idx):
            fp[i] = (f[3 * k], f[3 * k + 1], f[3 * k + 2])
        return f

    def _qp_daqp(self, idx: list[int], rel: list[tuple[float, float, float]],
                 wrench: tuple[float, ...]) -> list[float]:
        """The QP of :meth:`_solve_qp` solved by daqp (sets ``last_qp_status``)."""
        n = len(idx)
        # A = [T; K] with T = [I ... I] constant and K = [[r_1]x ... [r_n]x]. Then
        # H = T'S_f T + reg (precomputed) + K'S_t K, and since [r]x' v = v x r, the linear
        # term g = -(S_f F + smooth f_prev_i + (S_t tau) x r_i) per foot, in plain floats.
        w0, w1, w2 = self._St_sqrt
        a3: list[float] = []
        a4: list[float] = []
        a5: list[float] = []
        for rx, ry, rz in rel:
            a3 += (0.0, -w0 * rz, w0 * ry)
            a4 += (w1 * rz, 0.0, -w1 * rx)
            a5 += (-w2 * ry, w2 * rx, 0.0)
        Kw = np.array((a3, a4, a5))
        H = Kw.T @ Kw
        H += self._H0[n]
        fx, fy, fz, tx, ty, tz = wrench
        sfx, sfy, sfz = self._Sf
        stx, sty, stz = self._St
        fx, fy, fz = sfx * fx, sfy * fy, sfz * fz
        tx, ty, tz = stx * tx, sty * ty, stz * tz
        b = self._smooth
        fp = self._f_prev
        lin: list[float] = []
        for i, (rx, ry, rz) in zip(idx, rel):
            px_, py_, pz_ = fp[i]
            lin += (-(fx + b * px_ + ty * rz - tz * ry),
                    -(fy + b * py_ + tz * rx - tx * rz),
                    -(fz + b * pz_ + tx * ry - ty * rx))
        g = np.array(lin)
        C, bu, bl, sense = self._qp_const[n]
        x, _, status, _ = daqp.solve(H, g, C, bu, bl, sense)
        self.last_qp_status = int(status)
        if status < 0:  # infeasible or failed: share the weight evenly
            return [0.0, 0.0, max(wrench[2], 0.0) / n] * n
        return x.tolist()

    def _feasible(self, f: list[float]) -> bool:
        """Whether the forces ``f`` (3 per foot) meet the QP's friction pyramids and normal
        force bounds (the rows daqp gets, exactly; NaN fails)."""
        mu = self._mu
        lo, hi = self._fz_lim
        for gx, gy, gz in zip(f[0::3], f[1::3], f[2::3]):
            m = mu * gz
            if not (lo <= gz <= hi and gx - m <= 0.0 <= gx + m and gy - m <= 0.0 <= gy + m):
                return False
        return True

    def _qp_two_feet(self, rel: list[tuple[float, float, float]], wrench: tuple[float, ...],
                     fp1: tuple, fp2: tuple) -> list[float] | None:
        """The unconstrained minimiser of :meth:`_solve_qp`'s cost for two stance feet, or
        ``None`` where it breaks a constraint.

        H f = -g with H = [[H11, P], [P', H22]] (3x3 blocks H_ij = S_f + [r_i]x' S_t [r_j]x,
        plus (reg + smooth) I on the diagonal) by block elimination: the foot-1 block is well
        conditioned (S_f >= 1 on its diagonal), the Schur complement is solved by LDL'."""
        (x1, y1, z1), (x2, y2, z2) = rel
        sf0, sf1, sf2 = self._Sf
        s0, s1, s2 = self._St
        lam, b = self._lam, self._smooth
        fx, fy, fz, tx, ty, tz = wrench
        fx, fy, fz = sf0 * fx, sf1 * fy, sf2 * fz
        tx, ty, tz = s0 * tx, s1 * ty, s2 * tz
        # -g per foot: S_f F + smooth f_prev_i + (S_t tau) x r_i
        p1x, p1y, p1z = fp1
        p2x, p2y, p2z = fp2
        q1x = fx + b * p1x + ty * z1 - tz * y1
        q1y = fy + b * p1y + tz * x1 - tx * z1
        q1z = fz + b * p1z + tx * y1 - ty * x1
        q2x = fx + b * p2x + ty * z2 - tz * y2
        q2y = fy + b * p2y + tz * x2 - tx * z2
        q2z = fz + b * p2z + tx * y2 - ty * x2
        # ([r_i]x' S_t [r_j]x)_ab: 00 s1 zi zj + s2 yi yj, 01 -s2 yi xj, 02 -s1 zi xj,
        # 10 -s2 xi yj, 11 s0 zi zj + s2 xi xj, 12 -s0 zi yj, 20 -s1 xi zj, 21 -s0 yi zj,
        # 22 s0 yi yj + s1 xi xj
        m00, m01, m02, m11, m12, m22 = _inv_sym3(
            sf0 + lam + s1 * z1 * z1 + s2 * y1 * y1, -s2 * y1 * x1, -s1 * z1 * x1,
            sf1 + lam + s0 * z1 * z1 + s2 * x1 * x1, -s0 * z1 * y1,
            sf2 + lam + s0 * y1 * y1 + s1 * x1 * x1)
        p00 = sf0 + s1 * z1 * z2 + s2 * y1 * y2
        p01 = -s2 * y1 * x2
        p02 = -s1 * z1 * x2
        p10 = -s2 * x1 * y2
        p11 = sf1 + s0 * z1 * z2 + s2 * x1 * x2
        p12 = -s0 * z1 * y2
        p20 = -s1 * x1 * z2
        p21 = -s0 * y1 * z2
        p22 = sf2 + s0 * y1 * y2 + s1 * x1 * x2
        # X = H11^-1 P
        X00 = m00 * p00 + m01 * p10 + m02 * p20
        X01 = m00 * p01 + m01 * p11 + m02 * p21
        X02 = m00 * p02 + m01 * p12 + m02 * p22
        X10 = m01 * p00 + m11 * p10 + m12 * p20
        X11 = m01 * p01 + m11 * p11 + m12 * p21
        X12 = m01 * p02 + m11 * p12 + m12 * p22
        X20 = m02 * p00 + m12 * p10 + m22 * p20
        X21 = m02 * p01 + m12 * p11 + m22 * p21
        X22 = m02 * p02 + m12 * p12 + m22 * p22
        # y = H11^-1 q1; foot 2 from the Schur complement H22 - P' X, foot 1 back from it
        yx = m00 * q1x + m01 * q1y + m02 * q1z
        yy = m01 * q1x + m11 * q1y + m12 * q1z
        yz = m02 * q1x + m12 * q1y + m22 * q1z
        sol = _ldl_solve3(
            sf0 + lam + s1 * z2 * z2 + s2 * y2 * y2 - (p00 * X00 + p10 * X10 + p20 * X20),
            -s2 * y2 * x2 - (p00 * X01 + p10 * X11 + p20 * X21),
            -s1 * z2 * x2 - (p00 * X02 + p10 * X12 + p20 * X22),
            sf1 + lam + s0 * z2 * z2 + s2 * x2 * x2 - (p01 * X01 + p11 * X11 + p21 * X21),
            -s0 * z2 * y2 - (p01 * X02 + p11 * X12 + p21 * X22),
            sf2 + lam + s0 * y2 * y2 + s1 * x2 * x2 - (p02 * X02 + p12 * X12 + p22 * X22),
            q2x - (p00 * yx + p10 * yy + p20 * yz),
            q2y - (p01 * yx + p11 * yy + p21 * yz),
            q2z - (p02 * yx + p12 * yy + p22 * yz),
            0.0,
        )
        if sol is None:
            return None
        gx, gy, gz = sol
        f = [yx - (X00 * gx + X01 * gy + X02 * gz),
             yy - (X10 * gx + X11 * gy + X12 * gz),
             yz - (X20 * gx + X21 * gy + X22 * gz), gx, gy, gz]
        return f if self._feasible(f) else None

    def _qp_many_feet(self, rel: list[tuple[float, float, float]], wrench: tuple[float, ...],
                      fps: list[tuple]) -> list[float] | None:
        """The unconstrained minimiser of :meth:`_solve_qp`'s cost for three or more stance
        feet, or ``None`` where it breaks a constraint (or the feet are nearly collinear).

        With lam = reg + smooth and kappa = smooth / lam, f = A' a + kappa f_prev solves the
        normal equations (A'SA + lam I) f = A'S w + smooth f_prev when
        (A A' + lam S^-1) a = w - kappa A f_prev: a 6x6 system whatever the number of feet.
        A A' = [[n I, -[c]x], [[c]x, sum |r_i|^2 I - r_i r_i']] (c = sum r_i); the force part is
        diagonal, the torque part's Schur complement is the scatter of the feet about their
        centroid (plus lam S_t^-1), well conditioned unless the feet are nearly on a line."""
        n = len(rel)
        l0, l1, l2, l3, l4, l5 = self._lam_s
        kap = self._kappa
        cx = cy = cz = sxx = syy = szz = sxy = sxz = syz = 0.0
        pfx = pfy = pfz = ptx = pty = ptz = 0.0
        for (rx, ry, rz), (qx, qy, qz) in zip(rel, fps):
            cx += rx
            cy += ry
            cz += rz
            sxx += rx * rx
            syy += ry * ry
            szz += rz * rz
            sxy += rx * ry
            sxz += rx * rz
            syz += ry * rz
            pfx += qx
            pfy += qy
            pfz += qz
            ptx += ry * qz - rz * qy
            pty += rz * qx - rx * qz
            ptz += rx * qy - ry * qx
        u0, u1, u2 = 1.0 / (n + l0), 1.0 / (n + l1), 1.0 / (n + l2)
        fx, fy, fz, tx, ty, tz = wrench
        rfx, rfy, rfz = fx - kap * pfx, fy - kap * pfy, fz - kap * pfz
        vx, vy, vz = u0 * rfx, u1 * rfy, u2 * rfz
        a00 = syy + szz + l3 - (cz * cz * u1 + cy * cy * u2)
        a11 = sxx + szz + l4 - (cz * cz * u0 + cx * cx * u2)
        a22 = sxx + syy + l5 - (cy * cy * u0 + cx * cx * u1)
        sol = _ldl_solve3(
            a00, cx * cy * u2 - sxy, cx * cz * u1 - sxz, a11, cy * cz * u0 - syz, a22,
            tx - kap * ptx - (cy * vz - cz * vy),
            ty - kap * pty - (cz * vx - cx * vz),
            tz - kap * ptz - (cx * vy - cy * vx),
            1e-3 * ((a00 + a11 + a22) / 3.0) ** 3,
        )
        if sol is None:
            return None
        ax, ay, az = sol
        # force part of a: D^-1 (w_f - kappa sum f_prev + c x a_t); f_i = a_f + a_t x r_i + ...
        afx = u0 * (rfx + cy * az - cz * ay)
        afy = u1 * (rfy + cz * ax - cx * az)
        afz = u2 * (rfz + cx * ay - cy * ax)
        f: list[float] = []
        for (rx, ry, rz), (qx, qy, qz) in zip(rel, fps):
            f += (afx + (ay * rz - az * ry) + kap * qx,
                  afy + (az * rx - ax * rz) + kap * qy,
                  afz + (ax * ry - ay * rx) + kap * qz)
        return f if self._feasible(f) else None

    def _swing_forces(self, out: list, stance: list[bool], phases: list[float], pos: tuple,
                      rot: tuple, vel: tuple, omega_b: tuple, kin: list, qd: list[float],
                      v_d: tuple, yaw: float, shift: tuple[float, float]) -> None:
        """Cartesian PD forces on the swing feet (trunk frame) [N] toward their swing curves,
        written into ``out[i]`` for each leg ``i`` not in ``stance`` (``kin``: foot centres and
        Jacobians per leg, ``qd``: the 12 leg joint velocities)."""
        c = self.config
        duty = c.duty
        t_sw = self._t_sw
        half_st = 0.5 * self._t_st
        wz = self._ref_cmd[2]
        px, py, pz = pos
        vx, vy, vz = vel
        vdx, vdy = v_d
        shx, shy = shift
        k = c.raibert_k
        mx, my = c.max_step
        h = c.step_height
        kp, kd = c.swing_kp, c.swing_kd
        z_end = self._z_floor + self.foot_radius - 0.005  # aim slightly into the floor
        adapt = c.terrain_adapt
        cy, sy = math.cos(yaw), math.sin(yaw)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
        wx, wy, wzb = omega_b
        last_phase = None
        for i in range(4):
            if stance[i]:
                continue
            phase = phases[i]
            if phase < duty:  # a late touchdown: at the foothold, reaching down for the ground
                last_phase = None
                tr, blend, dblend, hbump, hdbump = 0.0, 1.0, 0.0, 0.0, 0.0
                ct, st = math.cos(yaw), math.sin(yaw)
                hbump = -c.late_reach * min(1.0, phase / (c.late_window * duty))
            elif phase != last_phase:  # the legs of a pair share these
                last_phase = phase
                s = (phase - duty) / (1.0 - duty)
                tr = (1.0 - s) * t_sw
                # nominal foothold: under the hip where the hip will be at touchdown
                yaw_td = yaw + wz * tr
                ct, st = math.cos(yaw_td), math.sin(yaw_td)
                blend = s * s * (3.0 - 2.0 * s)
                dblend = 6.0 * s * (1.0 - s) / t_sw
                u = s * (1.0 - s)
                hbump = h * (64.0 * u * u * u)
                hdbump = h * (192.0 * u * u * (1.0 - 2.0 * s) / t_sw)
            nx, ny = self._nominal_t[i]
            hx = px + vdx * tr + ct * nx - st * ny
            hy = py + vdy * tr + st * nx + ct * ny
            # the hip's velocity over the coming stance (translation plus the turn)
            vhx = vdx - wz * (st * nx + ct * ny)
            vhy = vdy + wz * (ct * nx - st * ny)
            dx = half_st * vhx + k * (vx - vdx) + shx
            dy = half_st * vhy + k * (vy - vdy) + shy
            # clip the foothold around the hip, in the heading frame
            lx = cy * dx + sy * dy
            ly = -sy * dx + cy * dy
            lx = -mx if -mx > lx else (mx if mx < lx else lx)  # min(max(lx, -mx), mx)
            ly = -my if -my > ly else (my if my < ly else ly)
            tx = hx + cy * lx - sy * ly
            ty = hy + sy * lx + cy * ly
            x0, y0, z0 = self._swing_start[i]
            if adapt:  # land on the fitted ground under the foothold
                z_end = self._ground_z(tx, ty) - 0.005
            pwx = x0 + (tx - x0) * blend - px
            pwy = y0 + (ty - y0) * blend - py
            pwz = z0 + (z_end - z0) * blend + hbump - pz
            vwx = (tx - x0) * dblend - vx
            vwy = (ty - y0) * dblend - vy
            vwz = (z_end - z0) * dblend + hdbump - vz
            # desired foot position and velocity relative to the trunk, in the trunk frame
            bx = r00 * pwx + r10 * pwy + r20 * pwz
            by = r01 * pwx + r11 * pwy + r21 * pwz
            bz = r02 * pwx + r12 * pwy + r22 * pwz
            ux = r00 * vwx + r10 * vwy + r20 * vwz - (wy * bz - wzb * by)
            uy = r01 * vwx + r11 * vwy + r21 * vwz - (wzb * bx - wx * bz)
            uz = r02 * vwx + r12 * vwy + r22 * vwz - (wx * by - wy * bx)
            # the foot's velocity relative to the trunk (trunk frame): J qd
            fbx, fby, fbz, J = kin[i]
            d1, d2, d3 = qd[3 * i], qd[3 * i + 1], qd[3 * i + 2]
            out[i] = (kp * (bx - fbx) + kd * (ux - (J[1] * d2 + J[2] * d3)),
                      kp * (by - fby) + kd * (uy - (J[3] * d1 + J[4] * d2 + J[5] * d3)),
                      kp * (bz - fbz) + kd * (uz - (J[6] * d1 + J[7] * d2 + J[8] * d3)))

    def _filtered_shift(self, cz: float, w: tuple[float, ...], dt: float
                        ) -> tuple[float, float]:
        """The foothold shift [m]: :meth:`_cop_shift` low-passed with the time constant
        ``config.shift_filter`` over ``dt`` [s] (the first update takes it as it is)."""
        dx, dy = self._cop_shift(cz, w)
        s = self._shift
        if not self._shift_init:
            s[0], s[1] = dx, dy
            self._shift_init = True
        else:
            a = dt / self.config.shift_filter
            a = a if a < 1.0 else 1.0
            s[0] += a * (dx - s[0])
            s[1] += a * (dy - s[1])
        return s[0], s[1]

    def _cop_shift(self, cz: float, w: tuple[float, ...]) -> tuple[float, float]:
        """Horizontal offset of the needed centre of pressure from under the centre of mass
        [m]: where the ground reaction must act so that gravity and the arm's wrench make no
        tipping moment, in statics.

        With the arm's force F and torque T about the centre of mass (at height h above the
        floor) and the load on the feet N = m g - F_z: d_x = (h F_x + T_y) / N,
        d_y = (h F_y - T_x) / N.
        """
        fx, fy, fz, tx, ty = w
        n = max(self.mass * _G - fz, 0.3 * self.mass * _G)
        h = cz - self._z_floor
        lim = self.config.max_step[1]
        dx = (h * fx + ty) / n
        dy = (h * fy - tx) / n
        return (-lim if -lim > dx else (lim if lim < dx else dx),  # min(max(dx, -lim), lim)
                -lim if -lim > dy else (lim if lim < dy else dy))

    # ------------------------------------------------------------------ plain reference

    def _compute_reference(
        self,
        data: mujoco.MjData,
        base_state: BaseState | None = None,
        external_wrench: np.ndarray | None = None,
        encoders: LegReading | None = None,
    ) -> np.ndarray:
        """One update of :meth:`compute` (as if it were due), written plainly in numpy, stage
        by stage: the reference the fast stages are held to (equal to round-off; the stance
        forces always come from daqp here). It reads and advances the controller's state
        exactly as :meth:`compute` does, writes ``data.ctrl`` and returns the torques, shape
        (12,) [N m]."""
        c = self.config
        if c is not self._derived_from:
            self._derive(c)
        if data is not self._bound_data:
            self._bind(data)
        t = float(data.time)
        dt = 0.0 if self._fresh else t - self._t_last
        self._fresh = False
        if dt > 0.1 or dt < 0.0:
            dt = c.control_dt
        self._t_last = t

        p, R, v, omega_b = self._plain_state_estimate(data, base_state)
        yaw = math.atan2(R[1, 0], R[0, 0])
        if encoders is None:
            q, qd_all, bias = (data.qpos[self._q_idx], data.qvel[self._v_idx],
                               data.qfrc_bias[self._v_idx])
        else:
            q, qd_all, bias = (np.array(encoders.q), np.array(encoders.qd),
                               np.array(encoders.bias))
        feet_b, J = self.leg_kinematics(q)  # (4, 3), (4, 3, 3)
        com, arm_force, arm_torque = self._plain_arm_load(data, external_wrench, p, R, dt)
        v_d, pos_err, yaw_err = self._plain_track_reference(dt, p[:2], yaw)
        touch = (self._touched(data) if c.terrain_adapt and self._touch_adr is not None
                 else None)
        stance, phases, feet_w = self._plain_contact_schedule(dt, feet_b, p, R, v, v_d, touch)
        wrench = self._plain_desired_wrench(p, R, v, omega_b, v_d, pos_err, yaw_err,
                                            arm_force, arm_torque)
        # stance forces: ground forces from the QP; the legs push with their opposite
        idx = np.flatnonzero(stance)
        ground = np.zeros((4, 3))
        if idx.size:
            ground[idx] = self._plain_stance_qp(idx, feet_w[idx] - com, wrench)
        self._last_forces = ground.ravel().tolist()
        forces_b = -ground @ R  # row i: -R^T f_i
        shift = (np.array(self._filtered_shift(com[2], (*arm_force, *arm_torque[:2]), dt))
                 if c.foot_shift else np.zeros(2))
        if idx.size < 4:
            qd = qd_all.reshape(4, 3)
            for i in np.flatnonzero(~stance):
                forces_b[i] = self._plain_swing_force(int(i), phases[i], p, R, v, omega_b,
                                                      feet_b[i], J[i] @ qd[i], v_d, yaw, shift)
        # joint torques: J^T F plus the legs' bias forces, clipped to the motors
        tau = np.einsum("lji,lj->li", J, forces_b).ravel() + bias
        tau = np.clip(tau, self._lo, self._hi)
        self._tau = tau.tolist()
        data.ctrl[self._u_idx] = tau
        return tau

    def _plain_state_estimate(self, data: mujoco.MjData, base_state: BaseState | None
                              ) -> tuple[np.ndarray, ...]:
        """:meth:`_state_estimate`, plainly: position (3,), rotation (3, 3), linear velocity
        (3,), angular velocity in the trunk frame (3,)."""
        if base_state is None:
            qa, va = self._root_q, self._root_v
            p, quat = data.qpos[qa : qa + 3], data.qpos[qa + 3 : qa + 7]
            v, omega_b = data.qvel[va : va + 3], data.qvel[va + 3 : va + 6]
        else:
            p, quat, v, omega_b = (base_state.pos, base_state.quat, base_state.lin_vel,
                                   base_state.ang_vel)
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, quat)
        return p, R.reshape(3, 3), v, omega_b

    def _plain_arm_load(self, data: mujoco.MjData, external_wrench: np.ndarray | None,
                        p: np.ndarray, R: np.ndarray, dt: float) -> tuple[np.ndarray, ...]:
        """:meth:`_arm_load`, plainly: the centre of mass (3,), the low-passed arm force (3,)
        and its torque about the centre of mass (3,), world frame."""
        if external_wrench is not None:
            w = np.asarray(external_wrench, dtype=float)
        elif self._use_arm:  # the sensor reads in the trunk frame; out with the estimate
            R_est_sim = R @ data.xmat[self.trunk].reshape(3, 3).T
            w = np.kron(np.eye(2), R_est_sim) @ self.arm_wrench(data)
        else:
            w = np.zeros(6)
        if self._wrench_init:
            w = np.array(self._wrench) + min(1.0, dt / self.config.wrench_filter) * (
                w - self._wrench)
        self._wrench[:] = w.tolist()
        self._wrench_init = True
        com_b = np.array(self._com_b)
        lever = R @ (np.array(self._mount_b) - com_b)  # centre of mass to mount point
        return p + R @ com_b, w[:3], w[3:] + np.cross(lever, w[:3])

    def _plain_contact_schedule(self, dt: float, feet_b: np.ndarray, p: np.ndarray,
                                R: np.ndarray, v: np.ndarray, v_d: np.ndarray,
                                touch: list[bool] | None = None
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_contact_schedule`, plainly: stance flags (4,), gait phases (4,) and the feet
        in the world (4, 3) [m]."""
        ev = v[:2] - v_d
        self._update_gait(dt, list(feet_b), ev[0], ev[1], v[0], v[1])
        phases = np.array(self._phases())
        stance = (phases < self.config.duty) | (not self._walking)
        if touch is not None:
            stance = np.array(self._touch_adjust(stance.tolist(), phases.tolist(), touch))
        feet_w = p + feet_b @ R.T
        lifting = np.flatnonzero(np.array(self._stance) & ~stance)
        for i in lifting:  # lifting off now
            self._swing_start[i] = tuple(feet_w[i].tolist())
            if self.config.terrain_adapt:
                self._ground_pts.append(tuple(feet_w[i].tolist()))
        if self.config.terrain_adapt and lifting.size:
            self._fit_ground()
        self._stance = stance.tolist()
        if stance.any():
            self._z_floor = float(feet_w[stance, 2].mean()) - self.foot_radius
        return stance, phases, feet_w

    def _plain_desired_wrench(self, p: np.ndarray, R: np.ndarray, v: np.ndarray,
                              omega_b: np.ndarray, v_d: np.ndarray, pos_err: np.ndarray,
                              yaw_err: float, arm_force: np.ndarray, arm_torque: np.ndarray
                              ) -> np.ndarray:
        """:meth:`_desired_wrench`, plainly: force then torque on the centre of mass (6,)."""
        c = self.config
        e = np.array([*pos_err, self._z_floor + self.spec.height - p[2]])
        v_des = np.array([*v_d, 0.0])
        force = self.mass * (np.array(c.kp_pos) * e + np.array(c.kd_pos) * (v_des - v)
                             + [0.0, 0.0, _G]) - arm_force
        rot_err = np.array([R[1, 2], -R[0, 2], yaw_err])  # z_trunk x e_z, heading
        w_des = np.array([0.0, 0.0, self._ref_cmd[2]])
        alpha = np.array(c.kp_rot) * rot_err + np.array(c.kd_rot) * (w_des - R @ omega_b)
        torque = R @ self.inertia @ R.T @ alpha - arm_torque
        return np.concatenate((force, torque))

    def _plain_track_reference(self, dt: float, p_xy: np.ndarray, yaw: float
                               ) -> tuple[np.ndarray, np.ndarray, float]:
        """:meth:`_track_reference`, plainly: the desired velocity (world x, y) [m/s], the
        position error [m] and the heading error [rad]."""
        c = self.config
        ref = np.array(self._ref_cmd)
        lim = np.array([c.max_acc, c.max_acc, c.max_yaw_acc]) * dt
        ref += np.clip(np.array(self._cmd) - ref, -lim, lim)
        yaw_d = _wrap(self._yaw_d + ref[2] * dt)
        v_d = _rot2(yaw_d) @ ref[:2]
        pos_d = np.array(self._pos_d) + v_d * dt
        err = pos_d - p_xy
        n = float(np.linalg.norm(err))
        if n > c.max_pos_error:  # runs at most max_pos_error ahead
            pos_d = p_xy + err * (c.max_pos_error / n)
            err = pos_d - p_xy
        yaw_err = _wrap(yaw_d - yaw)
        if abs(yaw_err) > c.max_yaw_error:
            yaw_err = math.copysign(c.max_yaw_error, yaw_err)
            yaw_d = _wrap(yaw + yaw_err)
        self._ref_cmd[:] = ref.tolist()
        self._pos_d[:] = pos_d.tolist()
        self._yaw_d = yaw_d
        return v_d, err, yaw_err

    def _plain_stance_qp(self, idx: np.ndarray, rel: np.ndarray, wrench: np.ndarray
                         ) -> np.ndarray:
        """:meth:`_solve_qp`, plainly, always by daqp: ground forces (n, 3) [N] on the stance
        feet ``idx`` at ``rel`` (n, 3) from the centre of mass, for ``wrench`` (6,)."""
        c = self.config
        n = idx.size
        A = np.zeros((6, 3 * n))  # wrench on the centre of mass = A f
        for k, r in enumerate(rel):
            A[:3, 3 * k : 3 * k + 3] = np.eye(3)
            A[3:, 3 * k : 3 * k + 3] = _skew(r)
        S = np.diag(c.qp_weights)
        f_prev = np.array(self._f_prev)[idx].ravel()
        # min (A f - w)' S (A f - w) + reg |f|^2 + smooth |f - f_prev|^2
        H = A.T @ S @ A + (c.qp_reg + c.qp_smooth) * np.eye(3 * n)
        g = -(A.T @ S @ wrench + c.qp_smooth * f_prev)
        C, bu, bl, sense = self._qp_const[n]  # friction pyramids, normal-force bounds
        x, _, status, _ = daqp.solve(H, g, C, bu, bl, sense)
        self.last_qp_status = int(status)
        f = (x if status >= 0 else np.tile([0.0, 0.0, max(wrench[2], 0.0) / n], n)
             ).reshape(n, 3)
        self._f_prev[:] = _ZERO4
        for k, i in enumerate(idx):
            self._f_prev[i] = tuple(f[k].tolist())
        return f

    def _plain_swing_force(self, i: int, phase: float, p: np.ndarray, R: np.ndarray,
                           v: np.ndarray, omega_b: np.ndarray, foot_b: np.ndarray,
                           foot_vel_b: np.ndarray, v_d: np.ndarray, yaw: float,
                           shift: np.ndarray) -> np.ndarray:
        """:meth:`_swing_forces` for swing leg ``i``, plainly: the Cartesian PD force on its
        foot (trunk frame) [N] toward its swing curve (``foot_vel_b``: the foot's velocity
        relative to the trunk, ``J qd``)."""
        c = self.config
        late = phase < c.duty  # a late touchdown: at the foothold, reaching down
        s = 1.0 if late else (phase - c.duty) / (1.0 - c.duty)  # swing progress in [0, 1)
        t_sw = self._t_sw
        t_left = (1.0 - s) * t_sw  # to touchdown [s]
        wz = self._ref_cmd[2]
        # the hip at touchdown, and its velocity over the coming stance (turn included)
        under_hip = _rot2(yaw + wz * t_left) @ self._nominal_t[i]
        hip = p[:2] + v_d * t_left + under_hip
        v_hip = v_d + wz * np.array([-under_hip[1], under_hip[0]])
        # Raibert foothold: half a stance ahead, velocity feedback, the arm's shift, clipped
        # around the hip in the heading frame
        R_h = _rot2(yaw)
        step = R_h.T @ (0.5 * self._t_st * v_hip + c.raibert_k * (v[:2] - v_d) + shift)
        target = hip + R_h @ np.clip(step, -np.array(c.max_step), c.max_step)
        end = np.array([*target, (self._ground_z(*target) if self.config.terrain_adapt
                                  else self._z_floor + self.foot_radius) - 0.005])
        start = np.array(self._swing_start[i])
        # a smoothstep from lift-off to the foothold, plus a bump of step_height
        blend, dblend = s * s * (3.0 - 2.0 * s), 6.0 * s * (1.0 - s) / t_sw
        u = s * (1.0 - s)
        bump = c.step_height * np.array([0.0, 0.0, 64.0 * u**3])
        dbump = c.step_height * np.array([0.0, 0.0, 192.0 * u * u * (1.0 - 2.0 * s) / t_sw])
        if late:
            dbump = 0.0 * dbump
            bump = np.array([0.0, 0.0, -c.late_reach * min(1.0, phase / (c.late_window
                                                                         * c.duty))])
        p_des = start + (end - start) * blend + bump
        v_des = (end - start) * dblend + dbump
        # relative to the trunk, in the trunk frame
        b = R.T @ (p_des - p)
        u_b = R.T @ (v_des - v) - np.cross(omega_b, b)
        return c.swing_kp * (b - foot_b) + c.swing_kd * (u_b - foot_vel_b)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _rot2(a: float) -> np.ndarray:
    """The 2x2 rotation by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def _skew(r: np.ndarray) -> np.ndarray:
    """``[r]x``, the 3x3 matrix of ``r x .``."""
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _inv_sym3(a: float, b: float, c: float, d: float, e: float,
              f: float) -> tuple[float, ...]:
    """Inverse of the symmetric [[a, b, c], [b, d, e], [c, e, f]] (nonsingular), as its upper
    entries 00 01 02 11 12 22 (adjugate over determinant)."""
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    r = 1.0 / (a * A + b * B + c * C)
    return (A * r, B * r, C * r, (a * f - c * c) * r, (b * c - a * e) * r, (a * d - b * b) * r)


def _ldl_solve3(a: float, b: float, c: float, d: float, e: float, f: float,
                r0: float, r1: float, r2: float, min_det: float) -> tuple[float, ...] | None:
    """x with [[a, b, c], [b, d, e], [c, e, f]] x = r by LDL', or ``None`` unless every pivot
    is positive and their product (the determinant) above ``min_det``."""
    if not a > 0.0:
        return None
    l1, l2 = b / a, c / a
    d1 = d - l1 * b
    if not d1 > 0.0:
        return None
    m = (e - l2 * b) / d1
    d2 = f - l2 * c - m * m * d1
    if not (d2 > 0.0 and a * d1 * d2 > min_det):
        return None
    z1 = r1 - l1 * r0
    x2 = (r2 - l2 * r0 - m * z1) / d2
    x1 = z1 / d1 - m * x2
    return (r0 / a - l1 * x1 - l2 * x2, x1, x2)


class _View:
    """``arr[idx]`` for an index array ``idx`` (not a view), read and written like one."""

    __slots__ = ("arr", "idx")

    def __init__(self, arr: np.ndarray, idx: np.ndarray) -> None:
        self.arr, self.idx = arr, idx

    @staticmethod
    def of(arr: np.ndarray, idx: slice | np.ndarray) -> np.ndarray | _View:
        """A view of ``arr[idx]`` where ``idx`` is a slice, else a :class:`_View`."""
        return arr[idx] if isinstance(idx, slice) else _View(arr, idx)

    def tolist(self) -> list[float]:
        return self.arr[self.idx].tolist()

    def __setitem__(self, key: slice, value) -> None:
        self.arr[self.idx] = value


def _as_slice(idx: np.ndarray) -> slice | np.ndarray:
    if idx.size and np.all(np.diff(idx) == 1):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx

