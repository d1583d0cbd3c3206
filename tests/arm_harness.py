"""A closed loop for arm tests and benchmarks: EE targets -> mink IK -> servo -> physics.

It does for the arms what the environment's step does (group 4: each EE target is
``T_WO(t) @ T_OE_i``), with ground-truth poses for the bases and the object, so the arm stack can
be tested on its own. Every control period (``CONTROL_DT``) it hands the IK the estimated base and
object poses, solves, and gives the joint targets to the servo; the physics runs at its own step
in between, and the grasp manager reads the wrenches and checks slip at every physics step.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from coopmanip.controllers.arm_ik import ArmIK, IKConfig
from coopmanip.controllers.arm_servo import ArmServo, ServoConfig
from coopmanip.controllers.grasp import GraspConfig, GraspEvent, GraspManager
from coopmanip.models.config import SceneConfig
from coopmanip.models.scene import OBJECT_BODY, build_scene, reset_to_start, scene_layout

CONTROL_DT = 0.05  # [s]
# after the start keyframe the two arms' servo integrals and the stiff weld need ~3 s to agree
# (the internal force falls from ~2 N at 0.5 s to < 0.1 N at 3 s)
SETTLE_S = 3.0


def pose(pos: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a position (3,) and a rotation matrix (3, 3) or (9,)."""
    t = np.eye(4)
    t[:3, :3] = np.asarray(mat).reshape(3, 3)
    t[:3, 3] = pos
    return t


def rotation(axis: np.ndarray | list[float], angle: float) -> np.ndarray:
    """4x4 rotation by ``angle`` [rad] about the unit ``axis`` (3,), no translation."""
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, dtype=float), angle)
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return pose(np.zeros(3), m)


def out_and_back(amplitude: float, rate: float, ramp: float = 0.0) -> Callable[[float], float]:
    """A scalar profile that goes from 0 to ``amplitude`` at ``rate`` and back to 0 at ``-rate``.

    ``ramp`` [s] is the time to reach full rate from rest (constant acceleration ``rate / ramp``,
    also used to stop and reverse); 0 is the operator's stick flipped instantly. Each leg lasts
    ``amplitude / rate + ramp`` [s]; the value then stays 0.
    """
    leg_t = amplitude / rate + ramp

    def leg(t: float) -> float:
        if t <= 0.0:
            return 0.0
        if t >= leg_t:
            return amplitude
        if ramp == 0.0:
            return rate * t
        acc = rate / ramp
        if t < ramp:
            return 0.5 * acc * t * t
        if t > leg_t - ramp:
            return amplitude - 0.5 * acc * (leg_t - t) ** 2
        return 0.5 * acc * ramp * ramp + rate * (t - ramp)

    def profile(t: float) -> float:
        return leg(t) if t <= leg_t else amplitude - leg(t - leg_t)

    profile.duration = 2 * leg_t  # type: ignore[attr-defined]
    return profile


@dataclass
class Run:
    """What one closed-loop run recorded.

    Attributes:
        errors: per robot, EE position error to its target at each control step [m].
        paths: per robot, EE world position at each physics step, (3,) each [m].
        object_path: the object's world position at each physics step, (3,) each [m].
        internal: internal force at each physics step [N].
        force: per robot, norm of the wrench force on the object at each physics step [N].
        residual: per robot, the IK's own residual (its model's EE to the target) [m].
        rot_residual: per robot, the IK's rotation residual [rad].
        ik_qdot: per robot, the IK's joint velocities at each control step [rad/s].
        ik_seconds: wall time of each ``ArmIK.solve`` call [s] (for the benchmark only).
        solver_failed: every robot the QP failed for, one entry per failure.
        grasped: per robot, holding the object at the end.
        events: grasp events (slips).
    """

    errors: dict[str, list[float]] = field(default_factory=dict)
    paths: dict[str, list[np.ndarray]] = field(default_factory=dict)
    object_path: list[np.ndarray] = field(default_factory=list)
    internal: list[float] = field(default_factory=list)
    force: dict[str, list[float]] = field(default_factory=dict)
    residual: dict[str, list[float]] = field(default_factory=dict)
    rot_residual: dict[str, list[float]] = field(default_factory=dict)
    ik_qdot: dict[str, list[np.ndarray]] = field(default_factory=dict)
    ik_seconds: list[float] = field(default_factory=list)
    solver_failed: list[str] = field(default_factory=list)
    grasped: np.ndarray | None = None
    events: list[GraspEvent] = field(default_factory=list)

    def rms(self, name: str) -> float:
        e = np.asarray(self.errors[name])
        return float(np.sqrt(np.mean(e**2)))

    def max(self, name: str) -> float:
        return float(np.max(self.errors[name]))


@dataclass
class Snapshot:
    data: mujoco.MjData
    servo: ArmServo
    eq_data: np.ndarray
    ik_q: dict[str, np.ndarray]
    t_oe: dict[str, np.ndarray]


class ArmLoop:
    """The arm stack of one scene in closed loop with its physics.

    Args:
        scene: a preset name or a :class:`SceneConfig`.
        ik: IK gains and limits.
        grasp: grasp tolerances and limits.
        servo: arm servo gains.
        settle_s: simulated time to hold still after the start keyframe [s].
    """

    def __init__(self, scene: str | SceneConfig = "fixed-pair", ik: IKConfig | None = None,
                 grasp: GraspConfig | None = None, servo: ServoConfig | None = None,
                 settle_s: float = SETTLE_S) -> None:
        self.model = build_scene(scene)
        self.data = mujoco.MjData(self.model)
        reset_to_start(self.model, self.data)
        self.layout = scene_layout(scene)
        self.names = tuple(r.name for r in self.layout.robots)
        self.ik = ArmIK(scene, ik)
        self.servo = ArmServo(self.model, self.layout, servo)
        self.grasp = GraspManager(self.model, self.layout, grasp)
        self.servo.reset(self.data)
        self.dt = float(self.model.opt.timestep)
        self.nsub = int(round(CONTROL_DT / self.dt))
        self._obj = self.model.body(OBJECT_BODY).id
        self._ee = {r.name: self.model.site(r.ee_site).id for r in self.layout.robots}
        self._base = {r.name: self.model.body(r.base_body).id for r in self.layout.robots}
        self._arm_qadr = {r.name: np.array([self.model.joint(j).qposadr[0] for j in r.arm_joints])
                          for r in self.layout.robots}
        self._arm_dofadr = {r.name: np.array([self.model.joint(j).dofadr[0]
                                              for j in r.arm_joints])
                            for r in self.layout.robots}
        self.settle(settle_s)
        self.capture()

    # ------------------------------------------------------------------ state

    def base_poses(self) -> dict[str, np.ndarray]:
        d = self.data
        return {n: pose(d.xpos[b], d.xmat[b]) for n, b in self._base.items()}

    def object_pose(self) -> np.ndarray:
        return pose(self.data.xpos[self._obj], self.data.xmat[self._obj])

    def ee_pose(self, name: str) -> np.ndarray:
        sid = self._ee[name]
        return pose(self.data.site_xpos[sid], self.data.site_xmat[sid])

    def arm_q(self, name: str) -> np.ndarray:
        return self.data.qpos[self._arm_qadr[name]].copy()

    def arm_qvel(self, name: str) -> np.ndarray:
        return self.data.qvel[self._arm_dofadr[name]].copy()

    def capture(self) -> None:
        """Sync the IK to the measured arms and record each EE's pose in the object frame."""
        self.ik.set_bases(self.base_poses(), self.object_pose())
        self.ik.sync(self.model, self.data)
        t_ow = np.linalg.inv(self.object_pose())
        self.t_oe = {n: t_ow @ self.ee_pose(n) for n in self.names}

    def snapshot(self) -> Snapshot:
        return Snapshot(copy.copy(self.data), copy.deepcopy(self.servo),
                        self.model.eq_data.copy(), {n: self.ik.arm_q(n) for n in self.names},
                        {n: t.copy() for n, t in self.t_oe.items()})

    def restore(self, snap: Snapshot) -> None:
        """Put physics, servo, IK and grasps back to a snapshot (slip timers cleared).

        ``self.data`` stays the same object (its contents are overwritten).
        """
        mujoco.mj_copyData(self.data, self.model, snap.data)
        self.servo = copy.deepcopy(snap.servo)
        self.grasp.reset(self.data)
        self.model.eq_data[:] = snap.eq_data
        self.ik.set_bases(self.base_poses(), self.object_pose())
        self.ik.reset(snap.ik_q)
        self.t_oe = {n: t.copy() for n, t in snap.t_oe.items()}

    # ------------------------------------------------------------------ running

    def physics_step(self, out: Run | None = None) -> None:
        """One physics step: servo, mj_step, then wrenches and slip (recorded into ``out``)."""
        self.servo.apply(self.data, self.dt)
        mujoco.mj_step(self.model, self.data)
        w = self.grasp.wrenches(self.data)
        events = self.grasp.check_slip(self.data, w, self.dt)
        if out is not None:
            out.events += events
            out.internal.append(self.grasp.internal_force(w))
            for n, wr in w.items():
                out.force.setdefault(n, []).append(float(np.linalg.norm(wr.force)))
            for n in self.names:
                out.paths.setdefault(n, []).append(self.data.site_xpos[self._ee[n]].copy())
            out.object_path.append(self.data.xpos[self._obj].copy())

    def settle(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.dt))):
            self.physics_step()

    def run(self, targets: Callable[[float], dict[str, np.ndarray | None]],
            duration: float) -> Run:
        """Track ``targets(t)`` (world EE poses, 4x4) for ``duration`` [s] of simulated time."""
        out = Run()
        t = 0.0
        for _ in range(int(round(duration / CONTROL_DT))):
            t += CONTROL_DT
            tg = targets(t)
            # the estimated poses: ground truth here; the object moves with the held EEs
            self.ik.set_bases(self.base_poses(), self.object_pose())
            self.ik.set_holding(dict(zip(self.names, self.grasp.grasped(self.data).tolist())))
            t0 = time.perf_counter()
            res = self.ik.solve(tg, CONTROL_DT)
            out.ik_seconds.append(time.perf_counter() - t0)
            out.solver_failed += list(res.solver_failed)
            for n, target in tg.items():
                if target is None:
                    continue
                out.residual.setdefault(n, []).append(res.pos_error[n])
                out.rot_residual.setdefault(n, []).append(res.rot_error[n])
                out.ik_qdot.setdefault(n, []).append(res.qdot[n].copy())
            self.servo.set_targets(res.q, CONTROL_DT)
            for _ in range(self.nsub):
                self.physics_step(out)
            for n, target in tg.items():
                if target is None:
                    continue
                e = np.linalg.norm(self.data.site_xpos[self._ee[n]] - target[:3, 3])
                out.errors.setdefault(n, []).append(float(e))
        out.grasped = self.grasp.grasped(self.data)
        return out

    def object_motion(self, motion: Callable[[float], np.ndarray]
                      ) -> Callable[[float], dict[str, np.ndarray | None]]:
        """Targets that move the object by ``motion(t)`` (a 4x4: its rotation about the object's
        initial origin, then its translation, in the world) with every EE fixed in the object
        frame (``T_OE`` as captured)."""
        t_wo0 = self.object_pose()
        t_oe = {n: t.copy() for n, t in self.t_oe.items()}

        def targets(t: float) -> dict[str, np.ndarray | None]:
            m = motion(t)
            t_wo = t_wo0.copy()
            t_wo[:3, :3] = m[:3, :3] @ t_wo0[:3, :3]
            t_wo[:3, 3] = t_wo0[:3, 3] + m[:3, 3]
            return {n: t_wo @ toe for n, toe in t_oe.items()}

        return targets


def rotation_motion(axis: list[float], amplitude: float, rate: float,
                    ramp: float = 0.0) -> tuple[Callable[[float], np.ndarray], float]:
    """Object motion: rotate about ``axis`` by ``amplitude`` [rad] at ``rate`` [rad/s] and back;
    returns the motion and its duration [s]."""
    prof = out_and_back(amplitude, rate, ramp)
    return (lambda t: rotation(axis, prof(t))), prof.duration  # type: ignore[attr-defined]


def translation_motion(axis: int, amplitude: float, speed: float,
                       ramp: float = 0.0) -> tuple[Callable[[float], np.ndarray], float]:
    """Object motion: translate along world axis ``axis`` (0, 1, 2) by ``amplitude`` [m] at
    ``speed`` [m/s] and back; returns the motion and its duration [s]."""
    prof = out_and_back(amplitude, speed, ramp)

    def motion(t: float) -> np.ndarray:
        m = np.eye(4)
        m[axis, 3] = prof(t)
        return m

    return motion, prof.duration  # type: ignore[attr-defined]


def circle_deviation(path: np.ndarray, centre: np.ndarray, radius: float,
                     normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point of ``path`` (k, 3) from the circle of ``radius`` [m] about
    ``centre`` in the plane of unit ``normal``: (radial deviation, out-of-plane deviation) [m],
    each (k,). The radial part is measured in the plane."""
    rel = path - centre
    off = rel @ normal
    in_plane = rel - np.outer(off, normal)
    return np.abs(np.linalg.norm(in_plane, axis=1) - radius), np.abs(off)

