"""Joint-level arm servo between IK updates, run at the physics rate.

The IK gives new joint targets once per control period. Between them this servo ramps the
position actuators' set-points linearly from the last target to the new one, adds velocity
feed-forward (the actuator's own damping would otherwise make the joint lag a moving set-point by
``damping * qdot / kp``) and a bounded integral term (the load of the shared object and gravity
would otherwise leave a steady sag), as a smart servo's PID does. The set-points stay inside the
actuators' control ranges.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.models.scene import SceneLayout


@dataclass(frozen=True)
class ServoConfig:
    """Attributes:
    ki: integral gain [1/s] on the joint error (set-point correction per second per rad).
    i_limit: bound on the integral correction [rad].
    feedforward: whether to add velocity feed-forward.
    """

    ki: float = 8.0
    i_limit: float = 0.08
    feedforward: bool = True

    def __post_init__(self) -> None:
        for name in ("ki", "i_limit"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"ServoConfig.{name} must be a finite number >= 0, got {v!r}")


class ArmServo:
    """Writes every arm's position-actuator set-points each physics step.

    Args:
        model: the compiled scene.
        layout: its :class:`SceneLayout`.
        config: servo gains.
    """

    def __init__(self, model: mujoco.MjModel, layout: SceneLayout,
                 config: ServoConfig | None = None) -> None:
        self.config = config or ServoConfig()
        self._names = tuple(r.name for r in layout.robots)
        self._act: dict[str, np.ndarray] = {}
        self._qadr: dict[str, np.ndarray] = {}
        self._ff: dict[str, np.ndarray] = {}
        self._lo: dict[str, np.ndarray] = {}
        self._hi: dict[str, np.ndarray] = {}
        for r in layout.robots:
            act = np.array([model.actuator(a).id for a in r.arm_actuators])
            jnt = [model.joint(j) for j in r.arm_joints]
            self._act[r.name] = act
            self._qadr[r.name] = np.array([j.qposadr[0] for j in jnt])
            kp = model.actuator_gainprm[act, 0]
            kv = -model.actuator_biasprm[act, 2]
            damping = np.array([model.dof_damping[j.dofadr[0]] for j in jnt])
            self._ff[r.name] = (kv + damping) / np.maximum(kp, 1e-9)
            rng = model.actuator_ctrlrange[act]
            limited = model.actuator_ctrllimited[act].astype(bool)
            self._lo[r.name] = np.where(limited, rng[:, 0], -np.inf)
            self._hi[r.name] = np.where(limited, rng[:, 1], np.inf)
        self._start: dict[str, np.ndarray] = {}
        self._goal: dict[str, np.ndarray] = {}
        self._qdot: dict[str, np.ndarray] = {}
        self._integral: dict[str, np.ndarray] = {}
        self._t = 0.0
        self._period = 1.0

    def reset(self, data: mujoco.MjData) -> None:
        """Hold every arm where it is, integral cleared."""
        for n in self._names:
            q = data.qpos[self._qadr[n]].copy()
            self._start[n] = q
            self._goal[n] = q.copy()
            self._qdot[n] = np.zeros_like(q)
            self._integral[n] = np.zeros_like(q)
        self._t = 0.0
        self._period = 1.0

    def set_targets(self, q: dict[str, np.ndarray], period: float) -> None:
        """New joint targets, reached at the end of ``period`` [s]; unnamed arms keep theirs."""
        if not (math.isfinite(period) and period > 0):
            raise ConfigError(f"period must be a positive time [s], got {period!r}")
        frac = min(self._t / self._period, 1.0)
        for n, goal in q.items():
            if n not in self._goal:
                raise UnknownNameError("robot", n, self._names)
            current = self._start[n] + frac * (self._goal[n] - self._start[n])
            self._start[n] = current
            self._goal[n] = np.asarray(goal, dtype=float).copy()
            self._qdot[n] = (self._goal[n] - current) / period
        for n in self._names:
            if n not in q:
                current = self._start[n] + frac * (self._goal[n] - self._start[n])
                self._start[n] = current
                self._goal[n] = current.copy()
                self._qdot[n] = np.zeros_like(current)
        self._t = 0.0
        self._period = period

    def setpoint(self, name: str) -> np.ndarray:
        """The interpolated joint set-point of ``name`` now [rad] (before feed-forward)."""
        frac = min(self._t / self._period, 1.0)
        return self._start[name] + frac * (self._goal[name] - self._start[name])

    def apply(self, data: mujoco.MjData, dt: float) -> None:
        """Advance by one physics step of ``dt`` [s] and write the arm actuators' ctrl."""
        self._t += dt
        moving = self._t <= self._period
        cfg = self.config
        for n in self._names:
            sp = self.setpoint(n)
            err = sp - data.qpos[self._qadr[n]]
            integ = self._integral[n]
            integ += cfg.ki * err * dt
            np.clip(integ, -cfg.i_limit, cfg.i_limit, out=integ)
            u = sp + integ
            if cfg.feedforward and moving:
                u = u + self._ff[n] * self._qdot[n]
            data.ctrl[self._act[n]] = np.clip(u, self._lo[n], self._hi[n])
