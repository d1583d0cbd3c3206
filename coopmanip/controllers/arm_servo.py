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
from coopmanip.validate import check_real


@dataclass(frozen=True)
class ServoConfig:
    """Attributes:
    ki: integral gain [1/s] on the joint error (set-point correction per second per rad).
    i_limit: bound on the integral correction [rad].
    holding_ki / holding_i_limit / holding_leak: the same for an arm that holds the shared
        object, whose integral leaks at ``holding_leak`` [1/s]. Two stiff arms on one rigid
        object must not integrate away each other's small errors: a 0.5 mm mismatch between
        their EE targets would otherwise wind up tens of newtons of internal force.
    feedforward: whether to add velocity feed-forward.
    gravity_feedforward: whether to add the model's gravity (and Coriolis) torque at the arm
        joints, ``qfrc_bias`` of the last step, as a set-point offset ``tau / kp`` (a
        model-based gravity compensation, as arm controllers do; loads such as the held object
        are left to the integral).
    """

    ki: float = 8.0
    i_limit: float = 0.08
    holding_ki: float = 2.0
    holding_i_limit: float = 0.03
    holding_leak: float = 1.0
    feedforward: bool = True
    gravity_feedforward: bool = True

    def __post_init__(self) -> None:
        for name, unit in (("ki", "[1/s]"), ("i_limit", "[rad]"), ("holding_ki", "[1/s]"),
                           ("holding_i_limit", "[rad]"), ("holding_leak", "[1/s]")):
            check_real("ServoConfig", name, getattr(self, name), 0.0, unit=unit)


class ArmServo:
    """Writes every arm's position-actuator set-points each physics step.

    All arms live in one flat vector (arm after arm, in layout order) so a physics step costs a
    handful of numpy operations whatever the team size.

    Args:
        model: the compiled scene.
        layout: its :class:`SceneLayout`.
        config: servo gains.
    """

    def __init__(self, model: mujoco.MjModel, layout: SceneLayout,
                 config: ServoConfig | None = None) -> None:
        self.config = config or ServoConfig()
        self._names = tuple(r.name for r in layout.robots)
        acts, qadr, dofs, kps, ff, lo, hi = [], [], [], [], [], [], []
        self._slices: dict[str, slice] = {}
        i = 0
        for r in layout.robots:
            act = np.array([model.actuator(a).id for a in r.arm_actuators])
            jnt = [model.joint(j) for j in r.arm_joints]
            kp = model.actuator_gainprm[act, 0]
            kv = -model.actuator_biasprm[act, 2]
            damping = np.array([model.dof_damping[j.dofadr[0]] for j in jnt])
            rng = model.actuator_ctrlrange[act]
            limited = model.actuator_ctrllimited[act].astype(bool)
            acts.append(act)
            qadr.append([j.qposadr[0] for j in jnt])
            dofs.append([j.dofadr[0] for j in jnt])
            kps.append(np.maximum(kp, 1e-9))
            ff.append((kv + damping) / np.maximum(kp, 1e-9))
            lo.append(np.where(limited, rng[:, 0], -np.inf))
            hi.append(np.where(limited, rng[:, 1], np.inf))
            self._slices[r.name] = slice(i, i + len(act))
            i += len(act)
        self._act = np.concatenate(acts)
        self._qadr = np.concatenate(qadr).astype(int)
        self._dof = np.concatenate(dofs).astype(int)
        self._inv_kp = 1.0 / np.concatenate(kps)
        self._ff = np.concatenate(ff)
        self._lo = np.concatenate(lo)
        self._hi = np.concatenate(hi)
        n = len(self._act)
        self._start = np.zeros(n)
        self._goal = np.zeros(n)
        self._qdot = np.zeros(n)
        self._integral = np.zeros(n)
        self._ki = np.full(n, self.config.ki)
        self._ilim = np.full(n, self.config.i_limit)
        self._leak = np.zeros(n)
        self._t = 0.0
        self._period = 1.0
        self._sp = np.zeros(n)
        self._tmp = np.zeros(n)
        self._delta = np.zeros(n)
        self._ffq = np.zeros(n)
        self._nilim = -self._ilim

    def set_holding(self, holding: dict[str, bool]) -> None:
        """Which arms hold the object (their integral action is softened, see ServoConfig)."""
        c = self.config
        for name, held in holding.items():
            sl = self._slices.get(name)
            if sl is None:
                raise UnknownNameError("robot", name, self._names)
            self._ki[sl] = c.holding_ki if held else c.ki
            self._ilim[sl] = c.holding_i_limit if held else c.i_limit
            self._leak[sl] = c.holding_leak if held else 0.0
        np.negative(self._ilim, out=self._nilim)

    def reset(self, data: mujoco.MjData) -> None:
        """Hold every arm where it is, integral cleared."""
        self._start[:] = data.qpos[self._qadr]
        self._goal[:] = self._start
        self._qdot[:] = 0.0
        self._delta[:] = 0.0
        self._ffq[:] = 0.0
        self._integral[:] = 0.0
        self._t = 0.0
        self._period = 1.0

    def _current(self) -> np.ndarray:
        frac = min(self._t / self._period, 1.0)
        return self._start + frac * (self._goal - self._start)

    def set_targets(self, q: dict[str, np.ndarray], period: float) -> None:
        """New joint targets, reached at the end of ``period`` [s]; unnamed arms keep theirs."""
        if not (math.isfinite(period) and period > 0):
            raise ConfigError(f"period must be a positive time [s], got {period!r}")
        current = self._current()
        goal = current.copy()
        for n, target in q.items():
            sl = self._slices.get(n)
            if sl is None:
                raise UnknownNameError("robot", n, self._names)
            goal[sl] = target
        self._start = current
        self._goal = goal
        self._delta = goal - current
        self._qdot = self._delta / period
        self._ffq = self._ff * self._qdot
        self._t = 0.0
        self._period = period

    def setpoint(self, name: str) -> np.ndarray:
        """The interpolated joint set-point of ``name`` now [rad] (before feed-forward)."""
        return self._current()[self._slices[name]]

    def apply(self, data: mujoco.MjData, dt: float) -> None:
        """Advance by one physics step of ``dt`` [s] and write the arm actuators' ctrl."""
        # a handful of whole-vector numpy operations with preallocated buffers: this runs at
        # every physics step
        self._t += dt
        cfg = self.config
        sp = self._sp
        np.multiply(self._delta, min(self._t / self._period, 1.0), out=sp)
        sp += self._start
        integ, tmp = self._integral, self._tmp
        np.subtract(sp, data.qpos[self._qadr], out=tmp)
        tmp *= self._ki
        tmp -= self._leak * integ
        tmp *= dt
        integ += tmp
        np.minimum(integ, self._ilim, out=integ)
        np.maximum(integ, self._nilim, out=integ)
        u = tmp
        np.add(sp, integ, out=u)
        if cfg.feedforward and self._t <= self._period:
            u += self._ffq
        if cfg.gravity_feedforward:
            u += data.qfrc_bias[self._dof] * self._inv_kp
        np.minimum(u, self._hi, out=u)
        np.maximum(u, self._lo, out=u)
        data.ctrl[self._act] = u
