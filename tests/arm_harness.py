"""A small closed loop for arm tests: object-frame targets -> mink IK -> servo -> physics.

It does what the environment's step does for the arms (group 4: each EE target is
``T_WO(t) @ T_OE_i``), with ground-truth poses, so the arm stack can be tested on its own.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from coopmanip.controllers.arm_ik import ArmIK, IKConfig
from coopmanip.controllers.arm_servo import ArmServo
from coopmanip.controllers.grasp import GraspConfig, GraspManager
from coopmanip.models.scene import build_scene, reset_to_start, scene_layout

CONTROL_DT = 0.05


def pose(pos: np.ndarray, mat: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = np.asarray(mat).reshape(3, 3)
    t[:3, 3] = pos
    return t


@dataclass
class Run:
    errors: dict[str, list[float]] = field(default_factory=dict)
    paths: dict[str, list[np.ndarray]] = field(default_factory=dict)
    internal: list[float] = field(default_factory=list)
    residual: dict[str, list[float]] = field(default_factory=dict)
    grasped: np.ndarray | None = None
    events: list = field(default_factory=list)


class ArmLoop:
    def __init__(self, scene: str = "fixed-pair", ik: IKConfig | None = None,
                 grasp: GraspConfig | None = None) -> None:
        self.model = build_scene(scene)
        self.data = mujoco.MjData(self.model)
        reset_to_start(self.model, self.data)
        self.layout = scene_layout(scene)
        self.ik = ArmIK(scene, ik)
        self.servo = ArmServo(self.model, self.layout)
        self.grasp = GraspManager(self.model, self.layout, grasp)
        self.servo.reset(self.data)
        self.nsub = int(round(CONTROL_DT / self.model.opt.timestep))
        self.settle(0.5)
        self.ik.set_bases(self.base_poses(), self.object_pose())
        self.ik.sync(self.model, self.data)
        t_wo = self.object_pose()
        self.t_oe = {r.name: np.linalg.inv(t_wo) @ self.ee_pose(r.name) for r in self.layout.robots}

    def base_poses(self) -> dict[str, np.ndarray]:
        d = self.data
        return {r.name: pose(d.body(r.base_body).xpos, d.body(r.base_body).xmat)
                for r in self.layout.robots}

    def object_pose(self) -> np.ndarray:
        b = self.data.body("object")
        return pose(b.xpos, b.xmat)

    def ee_pose(self, name: str) -> np.ndarray:
        s = self.data.site(self.layout.robot(name).ee_site)
        return pose(s.xpos, s.xmat)

    def settle(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.model.opt.timestep))):
            self.servo.apply(self.data, self.model.opt.timestep)
            mujoco.mj_step(self.model, self.data)

    def run(self, targets: Callable[[float], dict[str, np.ndarray]], duration: float) -> Run:
        """Track ``targets(t)`` (world EE poses) for ``duration`` [s] of simulated time."""
        out = Run()
        t = 0.0
        while t < duration - 1e-9:
            t += CONTROL_DT
            tg = targets(t)
            res = self.ik.solve(tg, CONTROL_DT)
            for n, r in res.pos_error.items():
                out.residual.setdefault(n, []).append(r)
            self.servo.set_targets(res.q, CONTROL_DT)
            for _ in range(self.nsub):
                self.servo.apply(self.data, self.model.opt.timestep)
                mujoco.mj_step(self.model, self.data)
                w = self.grasp.wrenches(self.data)
                out.events += self.grasp.check_slip(self.data, w, self.model.opt.timestep)
                for n in tg:
                    out.paths.setdefault(n, []).append(self.ee_pose(n)[:3, 3].copy())
            out.internal.append(self.grasp.internal_force(self.grasp.wrenches(self.data)))
            for n, T in tg.items():
                e = np.linalg.norm(self.ee_pose(n)[:3, 3] - T[:3, 3])
                out.errors.setdefault(n, []).append(float(e))
        out.grasped = self.grasp.grasped(self.data)
        return out

    def object_motion(self, motion: Callable[[float], np.ndarray]) -> Callable[[float],
                                                                               dict[str, np.ndarray]]:
        """Targets that move the object by ``motion(t)`` (a 4x4 applied in the world about the
        object's initial origin) with every EE fixed in the object frame."""
        t_wo0 = self.object_pose()

        def targets(t: float) -> dict[str, np.ndarray]:
            m = motion(t)
            t_wo = t_wo0.copy()
            t_wo[:3, :3] = m[:3, :3] @ t_wo0[:3, :3]
            t_wo[:3, 3] = t_wo0[:3, 3] + m[:3, 3]
            return {n: t_wo @ toe for n, toe in self.t_oe.items()}

        return targets
