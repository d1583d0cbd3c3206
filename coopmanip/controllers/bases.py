"""One driver per base kind: base twist (vx, vy, yaw rate) -> actuator commands.

- legged at ``gait`` fidelity: :class:`~coopmanip.controllers.locomotion.LeggedController`
  (torque-driven legs on real foot contacts);
- planar (the Dingo-O-class omni base, and legged bases at ``ideal`` fidelity): the body twist
  rotated into the world-aligned planar joints' velocity servos; tracks exactly, labelled
  ``ideal``/``planar`` wherever it is reported;
- skid-steer (Husky-class): left/right wheel speeds on real wheel contacts, with a yaw-rate
  feedback loop on the gyro because skidding wheels turn the body less than the kinematic
  model says. **It cannot move sideways: a lateral command is refused** (vy is dropped and the
  driver says so in :attr:`BaseDriver.note`); the operator turns and drives instead;
- fixed: nothing to drive.

A bring-your-own robot (:class:`~coopmanip.models.config.CustomRobot`) gets a driver when its
kind is ``'fixed'`` or ``'legged'`` (the same gait, with parameters derived from its model:
:func:`~coopmanip.controllers.locomotion.derive_gait`, and its ``gait`` overrides; at ``ideal``
fidelity the planar driver). There is no wheel or planar driver for a user's wheeled base yet:
:func:`check_drivable` (called by the env before it builds anything) and :func:`make_driver`
refuse such a robot with a :class:`~coopmanip.errors.ConfigError` instead of leaving it
undriven. ``build_scene`` still builds its bare ``MjModel``, to render it or to drive it with a
controller of your own.

Twists are in the base's heading frame: x forward, y left [m/s], yaw rate [rad/s].
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable

import mujoco
import numpy as np

from coopmanip.controllers.estimation import TrunkEstimator
from coopmanip.controllers.locomotion import (
    BaseState,
    GaitConfig,
    LeggedController,
    derive_gait,
    gait_config,
)
from coopmanip.errors import ConfigError, InvalidState
from coopmanip.geometry import yaw_of_mat, yaw_of_quat
from coopmanip.models.config import CustomRobot, RobotConfig
from coopmanip.models.robots import base_spec
from coopmanip.models.scene import RobotLayout, arm_root_body, custom_base_spec


def _check_twist(twist: np.ndarray) -> np.ndarray:
    t = np.asarray(twist, dtype=float)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise InvalidState(f"base twist must be 3 finite numbers (vx, vy, yaw_rate), got {twist!r}")
    return t


class BaseDriver:
    """Common interface; :func:`make_driver` picks the implementation.

    Attributes:
        robot: the robot's name.
        fidelity: ``'gait'``, ``'planar'`` (exact twist tracking), ``'wheels'`` or ``'fixed'``.
        note: why the last command was changed (e.g. a refused lateral speed), or ``''``.
    """

    fidelity = "fixed"

    def __init__(self, model: mujoco.MjModel, robot: RobotLayout) -> None:
        self.model = model
        self.robot = robot.name
        self.layout = robot
        self.twist = np.zeros(3)
        self.note = ""
        self._root = model.body(robot.base_body).id

    def reset(self, data: mujoco.MjData) -> None:
        self.twist = np.zeros(3)
        self.note = ""

    def set_twist(self, twist: np.ndarray) -> None:
        self.twist = _check_twist(twist)
        self.note = ""

    def apply(self, data: mujoco.MjData, state: BaseState | None = None) -> None:
        """Write this base's actuator commands for the current physics step."""

    def is_fallen(self, data: mujoco.MjData) -> bool:
        return False

    def measured_twist(self, data: mujoco.MjData) -> np.ndarray:
        """Ground-truth body twist (vx, vy, yaw rate) in the heading frame, for metrics."""
        v = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, data, mujoco.mjtObj.mjOBJ_BODY, self._root, v, 0)
        yaw = yaw_of_mat(data.xmat[self._root])
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([c * v[3] + s * v[4], -s * v[3] + c * v[4], v[2]])


class PlanarDriver(BaseDriver):
    """Planar joints x, y (world-aligned) and yaw, each a velocity servo."""

    fidelity = "planar"

    def __init__(self, model: mujoco.MjModel, robot: RobotLayout) -> None:
        super().__init__(model, robot)
        self._act = np.array([model.actuator(a).id for a in robot.base_actuators])
        self._yaw_q = int(model.joint(robot.base_joints[2]).qposadr[0])
        a = self._act
        # x, y, yaw actuators are consecutive in every scene we build: write them as a slice
        self._ctrl_slice = (slice(int(a[0]), int(a[0]) + 3) if a.tolist() == list(
            range(int(a[0]), int(a[0]) + 3)) else None)

    def apply(self, data: mujoco.MjData, state: BaseState | None = None) -> None:
        if state is not None:
            yaw = yaw_of_quat(state.quat)
        else:
            yaw = data.qpos[self._yaw_q]
        c, s = math.cos(yaw), math.sin(yaw)
        vx, vy, wz = self.twist.tolist()
        u = (c * vx - s * vy, s * vx + c * vy, wz)
        if self._ctrl_slice is not None:
            data.ctrl[self._ctrl_slice] = u
        else:
            data.ctrl[self._act] = u


class SkidSteerDriver(BaseDriver):
    """Four wheels, the two on a side at one speed; yaw-rate feedback on the gyro."""

    fidelity = "wheels"
    #: proportional gain of the yaw-rate loop [(m/s) / (rad/s)] and its integral gain [1/s]
    KP_YAW = 1.0
    KI_YAW = 8.0

    def __init__(self, model: mujoco.MjModel, robot: RobotLayout) -> None:
        super().__init__(model, robot)
        acts = {a.rsplit("/", 1)[-1]: model.actuator(a).id for a in robot.base_actuators}
        self._left = np.array([acts["front_left_wheel"], acts["rear_left_wheel"]])
        self._right = np.array([acts["front_right_wheel"], acts["rear_right_wheel"]])
        fl = model.body(robot.base_body.rsplit("/", 1)[0] + "/front_left_wheel_link")
        fr = model.body(robot.base_body.rsplit("/", 1)[0] + "/front_right_wheel_link")
        self.track = float(abs(fl.pos[1] - fr.pos[1]))
        self.radius = float(model.geom(robot.base_body.rsplit("/", 1)[0]
                                       + "/front_left_wheel").size[0])
        self._i = 0.0

    def reset(self, data: mujoco.MjData) -> None:
        super().reset(data)
        self._i = 0.0

    def set_twist(self, twist: np.ndarray) -> None:
        t = _check_twist(twist)
        self.note = ""
        if abs(t[1]) > 1e-9:
            self.note = (f"{self.robot}: a skid-steer base cannot move sideways; lateral speed "
                         f"{t[1]:+.2f} m/s refused (turn and drive instead)")
            t = np.array([t[0], 0.0, t[2]])
        self.twist = t

    def apply(self, data: mujoco.MjData, state: BaseState | None = None) -> None:
        vx, _, wz = self.twist
        measured = state.ang_vel[2] if state is not None else self.measured_twist(data)[2]
        err = wz - measured
        self._i = float(np.clip(self._i + self.KI_YAW * err * self.model.opt.timestep,
                                -1.5, 1.5))
        w_cmd = wz + self.KP_YAW * err / max(self.track, 1e-6) + self._i
        half = 0.5 * self.track * w_cmd
        data.ctrl[self._left] = (vx - half) / self.radius
        data.ctrl[self._right] = (vx + half) / self.radius


class LeggedDriver(BaseDriver):
    """The model-based gait of :mod:`coopmanip.controllers.locomotion`, updated at
    ``CONTROL_HZ`` (it holds its torques between updates; 100 Hz walks and rejects the
    benchmark's pushes as well as 200 Hz, see ``benchmarks/locomotion.py``'s rate case, at half
    the cost).

    With an :attr:`estimator` (:meth:`use_estimator`; the env's ``estimator='kalman'``) the
    gait computes on the estimator's trunk state and noisy encoders; without one it reads the
    trunk's free joint and exact encoders (``estimator='ground-truth'``)."""

    fidelity = "gait"
    CONTROL_HZ = 1.0 / GaitConfig.control_dt

    def __init__(self, model: mujoco.MjModel, robot: RobotLayout,
                 base: str | CustomRobot) -> None:
        super().__init__(model, robot)
        arm_root = _arm_root(model, robot)
        dt = 1.0 / self.CONTROL_HZ
        if isinstance(base, CustomRobot):
            # a bring-your-own robot: its gait derived from the model the controller read,
            # then its overrides
            self.spec = custom_base_spec(base)
            self.controller = LeggedController(model, robot.prefix, self.spec, GaitConfig(),
                                               arm_root)
            self.controller.config = dataclasses.replace(
                derive_gait(self.controller, **dict(base.gait)), control_dt=dt)
        else:
            self.spec = base_spec(base)
            config = dataclasses.replace(gait_config(base), control_dt=dt)
            self.controller = LeggedController(model, robot.prefix, self.spec, config, arm_root)
        #: the trunk state estimator the gait computes on (``None``: ground truth)
        self.estimator: TrunkEstimator | None = None
        self._seed = 0

    def use_estimator(self, estimator: TrunkEstimator | None) -> None:
        """Compute the gait on ``estimator``'s state (``None``: on the free joint)."""
        self.estimator = estimator

    def reset(self, data: mujoco.MjData, seed: int = 0) -> None:
        """Start standing still; ``seed`` draws the sensors' offsets and noise."""
        super().reset(data)
        if self.estimator is None:
            self.controller.reset(data)
        else:
            self.controller.reset(data, self.estimator.reset(data, seed=seed))

    def set_twist(self, twist: np.ndarray) -> None:
        super().set_twist(twist)
        self.controller.set_command(*self.twist)

    def apply(self, data: mujoco.MjData, state: BaseState | None = None) -> None:
        # between updates the torques written last stay in data.ctrl (the controller's own
        # zero-order hold, without the call)
        est = self.estimator
        if est is not None and state is None:
            est.sample(data)
            if self.controller.due(data.time):
                s, enc = est.update(data)
                # the sensors read the simulation; the gait computes on what they read
                w = self.controller.mount_reading(data, s)
                self.controller.compute(data, s, external_wrench=w, encoders=enc)
                est.after_update(self.controller)
            return
        if self.controller.due(data.time):
            self.controller.compute(data, state)

    def is_fallen(self, data: mujoco.MjData) -> bool:
        return bool(self.controller.is_fallen(data))


def _arm_root(model: mujoco.MjModel, robot: RobotLayout) -> str | None:
    """The arm's root body, below the robot's prefix: the child of the base body that carries
    the arm's first joint (``None``: no arm)."""
    if not robot.arm_joints:
        return None
    b = arm_root_body(model, model.body(robot.base_body).id, robot.arm_joints[0])
    return model.body(b).name[len(robot.prefix):] if b > 0 else None


#: what a bring-your-own base of each mobile kind lacks, and the built-in parts to use instead
_CUSTOM_MISSING = {
    "skid_steer": ("has no wheel driver yet (its wheels would get no speed commands)",
                   "'husky'"),
    "omni": ("has no planar base driver yet (no planar joints or servos are added to a custom "
             "file)", "'dingo_o'"),
}


def _custom_refusal(name: str, kind: str) -> str:
    missing, builtin = _CUSTOM_MISSING[kind]
    return (f"robot {name!r}: a bring-your-own {kind} robot (CustomRobot(kind={kind!r})) "
            f"{missing}, so an env cannot drive its base. Allowed instead: CustomRobot("
            f"kind='fixed') (your arm on a fixed mount), a built-in base (RobotConfig(base="
            f"{builtin}, arm='coop6', 'vx300s' or 'gen3') or CustomRobot(kind='legged'). "
            "build_scene() still builds the bare MjModel (to render it, or to drive it "
            "with your own controller)")


def check_drivable(robots: Iterable[RobotConfig]) -> None:
    """Refuse a team with a bring-your-own mobile base, which no driver here can move.

    Raises:
        ConfigError: naming the robot, what is missing and what is allowed instead.
    """
    for r in robots:
        if r.custom is not None and r.custom.kind in _CUSTOM_MISSING:
            raise ConfigError(_custom_refusal(r.name, r.custom.kind))


#: drivers by what they drive: ``'planar'`` (an omni base, or a legged base at ``ideal``
#: fidelity: planar joints with velocity servos), or a base kind (``'legged'`` at ``gait``,
#: ``'skid_steer'``, ``'fixed'``); each is built as ``cls(model, robot, base)``
DRIVERS: dict[str, Callable[[mujoco.MjModel, RobotLayout, str | CustomRobot | None],
                             BaseDriver]] = {
    "planar": lambda model, robot, base: PlanarDriver(model, robot),
    "legged": lambda model, robot, base: LeggedDriver(model, robot, base or ""),
    "skid_steer": lambda model, robot, base: SkidSteerDriver(model, robot),
    "fixed": lambda model, robot, base: BaseDriver(model, robot),
}


def register_driver(kind: str, factory: Callable[[mujoco.MjModel, RobotLayout,
                                                   str | CustomRobot | None], BaseDriver]
                    ) -> None:
    """Drive bases of ``kind`` (or ``'planar'``) with ``factory(model, robot_layout, base)``."""
    DRIVERS[kind] = factory


def driver_base(robot: RobotConfig) -> str | CustomRobot:
    """What :func:`make_driver` builds ``robot``'s driver on: its base part's name, or its
    :class:`~coopmanip.models.config.CustomRobot`."""
    return robot.custom if robot.custom is not None else robot.base


def make_driver(model: mujoco.MjModel, robot: RobotLayout,
                base: str | CustomRobot | None) -> BaseDriver:
    """The driver for ``robot`` (its layout) built on ``base`` (a part's name, a
    :class:`~coopmanip.models.config.CustomRobot`, or ``None`` for a custom fixed robot;
    :func:`driver_base`), from :data:`DRIVERS`.

    Raises:
        ConfigError: a custom robot of a kind no driver here moves (see
            :func:`check_drivable`), or a kind no driver is registered for.
    """
    custom = base is None or isinstance(base, CustomRobot)
    if custom and robot.kind in _CUSTOM_MISSING:
        raise ConfigError(_custom_refusal(robot.name, robot.kind))
    if base is None and robot.kind == "legged" and not robot.planar:
        raise ConfigError(f"robot {robot.name!r}: a bring-your-own legged robot's driver needs "
                          "its CustomRobot (make_driver(model, layout, robot_config.custom))")
    key = "planar" if robot.planar else robot.kind
    if key not in DRIVERS:
        raise ConfigError(f"robot {robot.name!r}: no driver for base kind {key!r}; drivers: "
                          f"{', '.join(sorted(DRIVERS))}")
    return DRIVERS[key](model, robot, base)
