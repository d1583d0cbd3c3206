"""Differential IK for every arm of a scene with mink (QP solved by daqp).

The IK keeps its own kinematic model, never the simulation's MjData: a copy of the scene in
which each robot's base and the shared object are *mocap* bodies placed at their estimated
poses, so base and leg DoFs are frozen at the estimate by construction (locomotion moves the
bases, not IK), and the QP's unknowns are the arm joints alone. Tasks: one ``FrameTask`` per EE
(the coupling's world-frame targets) and a ``PostureTask`` toward the arms' home poses; limits:
``ConfigurationLimit``, ``VelocityLimit`` and ``CollisionAvoidanceLimit`` between each arm and
the other arms, every base and the object's body (a holding arm's gripper links are left out
against the object: they hold it; see :meth:`ArmIK.set_holding`).

An infeasible target never raises and never yields NaN: the QP returns the best motion within
the limits and the residual (position [m], rotation [rad]) is reported per arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mink
import mujoco
import numpy as np
import qpsolvers

from coopmanip.errors import ConfigError, InvalidState, UnknownNameError, choices
from coopmanip.models.config import SceneConfig
from coopmanip.models.scene import OBJECT_BODY, SceneLayout, build_spec, scene_layout


@dataclass(frozen=True)
class IKConfig:
    """Gains and limits of the arm IK.

    Attributes:
        position_cost: FrameTask position cost [1/m].
        orientation_cost: FrameTask orientation cost [1/rad].
        posture_cost: PostureTask cost toward home (keeps redundant arms comfortable).
        lm_damping: Levenberg-Marquardt damping of the frame tasks, scaled by the squared task
            error, so it acts on unreachable targets and not on tracking: with 1e-4 an arm
            stretched toward a target beyond reach spun its forearm roll and wrist rotate
            (collinear there) at up to 2.8 rad/s; with 1.0 it settles straight.
        damping: global QP damping.
        iterations: QP solves per call (each integrates the solution over ``dt / iterations``).
            Each solve is one Newton step toward the target; one leaves the arm's nonlinearity
            over a control step as residual (fixed-pair, 0.3 rad/s yaw: 0.4 mm and 2 mrad per
            arm, which the rigid grasp turns into ~17 N of internal force); two leave 0.02 mm.
        refine: after the QP, one damped Gauss-Newton step per arm on the residual (cheap:
            one 6x6 solve); with it one QP solve per call is as accurate as two without.
        refine_below: only refine residuals under this [m] (reachable targets; an unreachable
            one is the QP's business).
        refine_damping: damping of the refinement's least squares.
        refine_max_step: bound on the refinement per joint [rad].
        max_joint_speed: joint speed limit [rad/s] (also bounded by each joint's own range).
        collision: whether to add collision avoidance.
        collision_min_distance: distance kept between geoms [m].
        collision_detection_distance: distance at which a pair becomes active [m].
        solver: qpsolvers backend.
    """

    position_cost: float = 1.0
    orientation_cost: float = 0.5
    posture_cost: float = 1e-3
    lm_damping: float = 1.0
    damping: float = 1e-5
    iterations: int = 1
    refine: bool = True
    refine_below: float = 0.005
    refine_damping: float = 1e-6
    refine_max_step: float = 0.02
    max_joint_speed: float = math.pi
    collision: bool = True
    collision_min_distance: float = 0.01
    collision_detection_distance: float = 0.05
    solver: str = "daqp"

    def __post_init__(self) -> None:
        for name in ("position_cost", "orientation_cost", "posture_cost", "lm_damping",
                     "damping", "max_joint_speed", "collision_min_distance",
                     "collision_detection_distance", "refine_below", "refine_damping",
                     "refine_max_step"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"IKConfig.{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.iterations, int) and 1 <= self.iterations <= 50):
            raise ConfigError(f"IKConfig.iterations must be an int in 1..50, got "
                              f"{self.iterations!r}")
        if not isinstance(self.collision, bool):
            raise ConfigError(f"IKConfig.collision must be True or False, got "
                              f"{self.collision!r}")
        if self.collision_detection_distance < self.collision_min_distance:
            raise ConfigError(
                f"IKConfig.collision_detection_distance ({self.collision_detection_distance!r})"
                f" must be >= collision_min_distance ({self.collision_min_distance!r}) [m]")
        if self.solver not in qpsolvers.available_solvers:
            raise ConfigError(f"IKConfig.solver {self.solver!r} is not installed; installed "
                              f"solvers: {choices(qpsolvers.available_solvers)}")


@dataclass
class IKResult:
    """One IK call's outcome.

    Attributes:
        q: arm joint targets per robot [rad], in the arm's joint order.
        qdot: the joint velocities that produced them [rad/s].
        pos_error: per robot, distance from the EE (at ``q``) to its target [m].
        rot_error: per robot, rotation angle between the EE and its target [rad].
        solver_failed: robots for which the QP found no solution this call (held still).
    """

    q: dict[str, np.ndarray]
    qdot: dict[str, np.ndarray]
    pos_error: dict[str, float]
    rot_error: dict[str, float]
    solver_failed: tuple[str, ...] = field(default_factory=tuple)


class _CollisionLimit(mink.CollisionAvoidanceLimit):
    """mink's collision avoidance with its bound in the QP's units, and a way back out.

    Two changes to mink 1.3's bound on each active pair's approach over one solve:

    - mink uses ``gain * (d - d_min) / dt``, but the QP's unknown is the displacement ``dq``
      over ``dt`` (mink's own velocity limit bounds it by ``dt * v_max``): at a 25 ms sub-step
      a pair could close 34 times its gap in one solve, so the limit acted only once a pair was
      inside ``d_min`` (fixed-pair, r1's wrist driven into the bar's end: 0.9 mm left of the
      10 mm asked for). Here the bound is ``gain * (d - d_min)``.
    - inside ``d_min`` mink only forbids further approach, and the linearisation lets a pair
      creep on (r1's fingers sliding along r2's: 0.25 mm a solve, into penetration). Here the
      bound stays ``gain * (d - d_min)``, negative, which pushes the pair back out. Pairs that
      cannot all be pushed out at once (a hand with the object between its fingers) make the QP
      infeasible: :meth:`ArmIK.solve` then solves again with ``recover`` off (mink's bound).
    """

    recover = True

    def compute_qp_inequalities(self, configuration: mink.Configuration,
                                dt: float) -> mink.Constraint:
        c = super().compute_qp_inequalities(configuration, dt)
        if c.h is None:
            return c
        h = c.h * dt
        if not self.recover:
            return mink.Constraint(G=c.G, h=h)
        # mink's bound is exactly 0 (no relaxation here) for the pairs inside d_min: those are
        # few, so their distance is asked again
        fromto = np.zeros(6)
        for idx in np.flatnonzero(h == 0.0):
            g1, g2 = self.geom_id_pairs[idx]
            dist = mujoco.mj_geomDistance(self.model, configuration.data, g1, g2,
                                          self.collision_detection_distance, fromto)
            h[idx] = self.gain * (dist - self.minimum_distance_from_collisions)
        return mink.Constraint(G=c.G, h=h)


def _pose_to_se3(T: np.ndarray) -> mink.SE3:
    return mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(T[:3, :3]), T[:3, 3])


def _check_pose(name: str, T: np.ndarray) -> np.ndarray:
    """``T`` as a float 4x4 array, or :class:`InvalidState` naming ``name`` and the fault."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise InvalidState(f"{name} must be a 4x4 homogeneous transform, got shape {T.shape}")
    # every target and base pose of every control step passes here: on 3x3 blocks plain
    # floats are several times faster than numpy calls
    rows = T.tolist()
    if not all(math.isfinite(v) for row in rows for v in row):
        raise InvalidState(f"{name} contains NaN or inf")
    if rows[3] != [0.0, 0.0, 0.0, 1.0]:
        raise InvalidState(f"{name} bottom row must be [0, 0, 0, 1], got {rows[3]}")
    c0, c1, c2 = zip(*(row[:3] for row in rows[:3]))  # the rotation's columns
    for i, a in enumerate((c0, c1, c2)):
        for j, b in enumerate((c0, c1, c2)):
            if abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] - (i == j)) > 1e-6:
                raise InvalidState(f"{name} rotation block is not orthonormal (R^T R != I)")
    # an orthonormal matrix with determinant -1 is a reflection, not a rotation
    det = (c0[0] * (c1[1] * c2[2] - c1[2] * c2[1]) - c0[1] * (c1[0] * c2[2] - c1[2] * c2[0])
           + c0[2] * (c1[0] * c2[1] - c1[1] * c2[0]))
    if det < 0:
        raise InvalidState(f"{name} rotation block is a reflection (determinant -1), not a "
                           "rotation")
    return T


def build_ik_model(cfg: SceneConfig | str) -> tuple[mujoco.MjModel, SceneLayout]:
    """The IK's kinematic model of a scene: bases and object become mocap bodies.

    Every joint that is not an arm joint is removed (free, planar, leg, wheel, finger joints),
    as are actuators, sensors, equalities and keyframes: only the arms move.
    """
    layout = scene_layout(cfg)
    spec = build_spec(cfg)
    arm_joints = {j for rl in layout.robots for j in rl.arm_joints}
    for elements in (spec.keys, spec.equalities, spec.actuators, spec.sensors, spec.tendons,
                     spec.excludes):
        for element in list(elements):
            spec.delete(element)
    for joint in list(spec.joints):
        if joint.name not in arm_joints:
            spec.delete(joint)
    for rl in layout.robots:
        spec.body(rl.base_body).mocap = True
    spec.body(OBJECT_BODY).mocap = True
    if layout.stand_body is not None:
        spec.delete(spec.body(layout.stand_body))
    model = spec.compile()
    # The model only answers distance queries; which geom pairs are checked is the explicit list
    # ArmIK builds. mink drops every pair whose contype/conaffinity could not collide in MuJoCo,
    # and the arm parts use contype 1 / conaffinity 0 (no arm-arm contacts in the physics), which
    # silently dropped every arm-vs-arm pair: make each collidable geom collide with every other.
    collidable = (model.geom_contype | model.geom_conaffinity) != 0
    model.geom_contype[collidable] = 1
    model.geom_conaffinity[collidable] = 1
    return model, layout


class ArmIK:
    """mink IK for every arm of a scene.

    Args:
        cfg: the scene (a :class:`SceneConfig` or a preset name).
        config: gains and limits.
    """

    def __init__(self, cfg: SceneConfig | str, config: IKConfig | None = None) -> None:
        self.config = config or IKConfig()
        self.model, self.layout = build_ik_model(cfg)
        m = self.model
        self.configuration = mink.Configuration(m)
        self._fk_data = mujoco.MjData(m)
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        limited = m.jnt_limited.astype(bool)
        self._q_lo = np.full(m.nq, -np.inf)
        self._q_hi = np.full(m.nq, np.inf)
        for j in range(m.njnt):
            if limited[j]:
                self._q_lo[m.jnt_qposadr[j]] = m.jnt_range[j, 0]
                self._q_hi[m.jnt_qposadr[j]] = m.jnt_range[j, 1]
        self._names = tuple(rl.name for rl in self.layout.robots)
        self._qadr = {
            rl.name: np.array([m.joint(j).qposadr[0] for j in rl.arm_joints])
            for rl in self.layout.robots
        }
        self._vadr = {
            rl.name: np.array([m.joint(j).dofadr[0] for j in rl.arm_joints])
            for rl in self.layout.robots
        }
        self._mocap = {rl.name: int(m.body_mocapid[m.body(rl.base_body).id])
                       for rl in self.layout.robots}
        self._object_mocap = int(m.body_mocapid[m.body(OBJECT_BODY).id])
        self._sites = {rl.name: m.site(rl.ee_site).id for rl in self.layout.robots}
        self.frame_tasks = {
            rl.name: mink.FrameTask(rl.ee_site, "site",
                                    position_cost=self.config.position_cost,
                                    orientation_cost=self.config.orientation_cost,
                                    lm_damping=self.config.lm_damping)
            for rl in self.layout.robots
        }
        self.posture = mink.PostureTask(m, cost=self.config.posture_cost)
        q_home = m.qpos0.copy()
        for rl in self.layout.robots:
            q_home[self._qadr[rl.name]] = rl.arm_home
        self._q_home = q_home
        self.posture.set_target(q_home)
        self.limits: list[mink.Limit] = [
            mink.ConfigurationLimit(m),
            mink.VelocityLimit(m, {j: self.config.max_joint_speed
                                   for rl in self.layout.robots for j in rl.arm_joints}),
        ]
        pairs = self._collision_pairs()
        if self.config.collision and pairs:
            self.limits.append(_CollisionLimit(
                m, pairs,
                minimum_distance_from_collisions=self.config.collision_min_distance,
                collision_detection_distance=self.config.collision_detection_distance))
        # a hand that does not hold the object keeps its distance from it too
        self._hand_limits: dict[str, _CollisionLimit] = {}
        obj = self._subtree_geoms(m.body(OBJECT_BODY).id)
        for rl in self.layout.robots:
            hand = self._subtree_geoms(int(m.site_bodyid[m.site(rl.ee_site).id]))
            if self.config.collision and hand and obj:
                self._hand_limits[rl.name] = _CollisionLimit(
                    m, [(hand, obj)],
                    minimum_distance_from_collisions=self.config.collision_min_distance,
                    collision_detection_distance=self.config.collision_detection_distance)
        # as the scene starts: the object on its stand (free) or in every hand (grasped)
        self._holding = dict.fromkeys(self._names, self.layout.stand_body is None)
        # per set of arms without a target: the equality that pins their joints in the QP
        self._freeze: dict[tuple[str, ...], mink.DofFreezingTask] = {}
        self.reset()

    # ------------------------------------------------------------------ setup

    def _subtree_geoms(self, root: int) -> list[int]:
        m = self.model
        out = []
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            while b not in (0, root):
                b = int(m.body_parentid[b])
            if b == root and m.geom_contype[g] | m.geom_conaffinity[g]:
                out.append(g)
        return out

    def _collision_pairs(self) -> list[tuple[list[int], list[int]]]:
        """Geom-id pairs for collision avoidance (mink also drops welded and parent-child pairs).

        Each arm against: every other robot's base, the arms after it (each pair once), its own
        base (all but its first link, which sits on the mount), and the object (all but its
        gripper, which may hold the object; a non-holding gripper has its own limit).
        """
        m = self.model
        arms, hands, bases, first_links = {}, {}, {}, {}
        for rl in self.layout.robots:
            first = int(m.joint(rl.arm_joints[0]).bodyid[0])
            arms[rl.name] = set(self._subtree_geoms(first))
            hands[rl.name] = set(self._subtree_geoms(int(m.site_bodyid[m.site(rl.ee_site).id])))
            bases[rl.name] = set(self._subtree_geoms(m.body(rl.base_body).id)) - arms[rl.name]
            first_links[rl.name] = {g for g in arms[rl.name] if m.geom_bodyid[g] == first}
        obj = self._subtree_geoms(m.body(OBJECT_BODY).id)
        pairs: list[tuple[list[int], list[int]]] = []
        for i, a in enumerate(self._names):
            others: set[int] = set()
            for j, b in enumerate(self._names):
                if b != a:
                    others |= bases[b]
                    if j > i:
                        others |= arms[b]
            if others:
                pairs.append((sorted(arms[a]), sorted(others)))
            distal = arms[a] - first_links[a]
            if distal and bases[a]:
                pairs.append((sorted(distal), sorted(bases[a])))
            non_hand = arms[a] - hands[a]
            if obj and non_hand:
                pairs.append((sorted(non_hand), obj))
        return pairs

    # ------------------------------------------------------------------ state

    def reset(self, arm_q: dict[str, np.ndarray] | None = None) -> None:
        """Reset the IK's arm configuration (default: home)."""
        q = self._q_home.copy()
        if arm_q:
            for name, values in arm_q.items():
                if name not in self._qadr:
                    raise UnknownNameError("robot", name, self._names)
                values = np.asarray(values, dtype=float)
                if values.shape != self._qadr[name].shape or not np.all(np.isfinite(values)):
                    raise InvalidState(
                        f"arm_q[{name!r}] must be {self._qadr[name].size} finite joint angles"
                    )
                q[self._qadr[name]] = values
        self.configuration.update(q)

    def sync(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Reset the IK's arm joints from a simulation's measured joint angles."""
        arm_q = {}
        for rl in self.layout.robots:
            arm_q[rl.name] = np.array([data.qpos[model.joint(j).qposadr[0]]
                                       for j in rl.arm_joints])
        self.reset(arm_q)

    def set_holding(self, holding: dict[str, bool]) -> None:
        """Say which robots hold the object (call on every attach, release and slip).

        A holding robot's hand may touch the object; every other hand keeps the collision
        distance from it, like the rest of the arms. Unnamed robots keep their state; the
        default is the scene's start (all holding when it starts grasped, none when free).
        """
        for name, value in holding.items():
            self._check_robot(name)
            self._holding[name] = bool(value)

    def holding(self) -> dict[str, bool]:
        """Which robots the IK treats as holding the object."""
        return dict(self._holding)

    def _check_robot(self, name: str) -> None:
        if name not in self._qadr:
            raise UnknownNameError("robot", name, self._names)

    def arm_q(self, name: str) -> np.ndarray:
        """Robot ``name``'s arm joints in the IK's configuration [rad], in the arm's order."""
        self._check_robot(name)
        return self.configuration.q[self._qadr[name]].copy()

    def ee_pose(self, name: str) -> np.ndarray:
        """World pose of robot ``name``'s EE in the IK's model, 4x4."""
        self._check_robot(name)
        d = self.configuration.data
        sid = self._sites[name]
        T = np.eye(4)
        T[:3, :3] = d.site_xmat[sid].reshape(3, 3)
        T[:3, 3] = d.site_xpos[sid]
        return T

    def set_bases(self, base_poses: dict[str, np.ndarray], object_pose: np.ndarray | None) -> None:
        """Place the mocap bases (and the object) at their estimated world poses (4x4)."""
        d = self.configuration.data
        quat = np.zeros(4)
        for name, T in base_poses.items():
            if name not in self._mocap:
                raise UnknownNameError("robot", name, self._names)
            T = _check_pose(f"base_poses[{name!r}]", T)
            mid = self._mocap[name]
            d.mocap_pos[mid] = T[:3, 3]
            mujoco.mju_mat2Quat(quat, T[:3, :3].ravel())
            d.mocap_quat[mid] = quat
        if object_pose is not None:
            T = _check_pose("object_pose", object_pose)
            d.mocap_pos[self._object_mocap] = T[:3, 3]
            mujoco.mju_mat2Quat(quat, T[:3, :3].ravel())
            d.mocap_quat[self._object_mocap] = quat
        self.configuration.update()

    def forward(self, base_poses: dict[str, np.ndarray], arm_q: dict[str, np.ndarray]
                ) -> dict[str, np.ndarray]:
        """EE world poses (4x4) from base poses and measured arm joint angles.

        Uses a scratch copy of the kinematic data, so the IK's own configuration is untouched.
        """
        m = self.model
        d = self._fk_data
        quat = np.zeros(4)
        for name, T in base_poses.items():
            self._check_robot(name)
            mid = self._mocap[name]
            d.mocap_pos[mid] = T[:3, 3]
            mujoco.mju_mat2Quat(quat, T[:3, :3].ravel())
            d.mocap_quat[mid] = quat
        for name, q in arm_q.items():
            self._check_robot(name)
            d.qpos[self._qadr[name]] = q
        mujoco.mj_kinematics(m, d)
        out = {}
        for name, sid in self._sites.items():
            T = np.eye(4)
            T[:3, :3] = d.site_xmat[sid].reshape(3, 3)
            T[:3, 3] = d.site_xpos[sid]
            out[name] = T
        return out

    # ------------------------------------------------------------------ solve

    def _solve_qp(self, tasks: list[mink.Task], dt: float, limits: list[mink.Limit],
                  constraints: list[mink.Task]) -> np.ndarray:
        """One mink QP; if pushing every pair out of ``d_min`` is infeasible, one more without."""
        kw = dict(damping=self.config.damping, limits=limits, constraints=constraints)
        try:
            return mink.solve_ik(self.configuration, tasks, dt, self.config.solver, **kw)
        except mink.NoSolutionFound:
            coll = [lim for lim in limits if isinstance(lim, _CollisionLimit)]
            if not coll:
                raise
            for lim in coll:
                lim.recover = False
            try:
                return mink.solve_ik(self.configuration, tasks, dt, self.config.solver, **kw)
            finally:
                for lim in coll:
                    lim.recover = True

    def _refine(self, targets: dict[str, np.ndarray]) -> None:
        """One damped Gauss-Newton step per arm on what the QP step left (its linearisation
        error, a fraction of a millimetre), within joint limits.

        The QP already respected the velocity and collision limits; this correction is bounded
        to ``refine_max_step`` per joint and only taken when the residual is below
        ``refine_below`` (a reachable target), so it cannot undo them in any meaningful way.
        """
        cfg = self.configuration
        d = cfg.data
        m = self.model
        q = cfg.q.copy()
        moved = False
        for name, T in targets.items():
            sid = self._sites[name]
            e_p = T[:3, 3] - d.site_xpos[sid]
            if float(np.linalg.norm(e_p)) > self.config.refine_below:
                continue
            r_cur = d.site_xmat[sid].reshape(3, 3)
            r_err = T[:3, :3] @ r_cur.T  # world-frame rotation error
            e_r = 0.5 * np.array([r_err[2, 1] - r_err[1, 2], r_err[0, 2] - r_err[2, 0],
                                  r_err[1, 0] - r_err[0, 1]])
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, sid)
            vadr = self._vadr[name]
            jac = np.vstack([self._jacp[:, vadr], self._jacr[:, vadr]])
            err = np.concatenate([e_p, e_r])
            dq = jac.T @ np.linalg.solve(jac @ jac.T + self.config.refine_damping * np.eye(6),
                                         err)
            step = self.config.refine_max_step
            qa = self._qadr[name]
            q[qa] += np.clip(dq, -step, step)
            moved = True
        if moved:
            lo, hi = self._q_lo, self._q_hi
            np.clip(q, lo, hi, out=q)
            cfg.update(q)

    def solve(self, ee_targets: dict[str, np.ndarray | None], dt: float) -> IKResult:
        """Move the IK's arms toward the world-frame EE targets (4x4) over ``dt`` [s].

        Robots missing from ``ee_targets`` (or mapped to ``None``) hold their joints. Returns
        the new joint targets and the residual error of each arm.
        """
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidState(f"dt must be a positive finite time [s], got {dt!r}")
        for name in ee_targets:
            if name not in self._qadr:
                raise UnknownNameError("robot", name, self._names)
        cfg = self.configuration
        tasks: list[mink.Task] = [self.posture]
        targets: dict[str, np.ndarray] = {}
        for name in self._names:
            T = ee_targets.get(name)
            if T is None:
                continue
            T = targets[name] = _check_pose(f"ee_targets[{name!r}]", T)
            self.frame_tasks[name].set_target(_pose_to_se3(T))
            tasks.append(self.frame_tasks[name])
        q_before = cfg.q.copy()
        # Arms with no target hold still, pinned inside the QP: zeroing their joints after the
        # solve would break the other limits (the QP may have kept a collision constraint by
        # moving the held arm away).
        held = tuple(n for n in self._names if n not in targets)
        hold = [self._vadr[n] for n in held]
        constraints: list[mink.Task] = []
        if held:
            if held not in self._freeze:
                self._freeze[held] = mink.DofFreezingTask(
                    self.model, [int(i) for i in np.concatenate(hold)])
            constraints.append(self._freeze[held])
        limits = self.limits + [lim for n, lim in self._hand_limits.items()
                                if not self._holding[n]]
        failed: list[str] = []
        if targets:
            sub_dt = dt / self.config.iterations
            for _ in range(self.config.iterations):
                try:
                    vel = self._solve_qp(tasks, sub_dt, limits, constraints)
                except (mink.NoSolutionFound, ValueError):
                    failed = list(targets)
                    break
                if not np.isfinite(vel).all():
                    failed = list(targets)
                    break
                for adr in hold:
                    vel[adr] = 0.0  # exactly, whatever the QP's tolerance
                cfg.integrate_inplace(vel, sub_dt)
            if self.config.refine and not failed:
                self._refine(targets)
        q_after = cfg.q
        qdot_all = (q_after - q_before) / dt
        d = cfg.data
        out_q, out_qd, pos_err, rot_err = {}, {}, {}, {}
        for name in self._names:
            qa = self._qadr[name]
            out_q[name] = q_after[qa]
            out_qd[name] = qdot_all[qa]
            T = targets.get(name)
            if T is None:
                pos_err[name], rot_err[name] = 0.0, 0.0
                continue
            sid = self._sites[name]
            pos_err[name] = float(np.linalg.norm(d.site_xpos[sid] - T[:3, 3]))
            # trace(R_E^T R_T) = sum of the elementwise product of the two rotations
            tr = float(np.vdot(d.site_xmat[sid], T[:3, :3].ravel()))
            rot_err[name] = math.acos(max(-1.0, min(1.0, (tr - 1.0) / 2.0)))
        return IKResult(out_q, out_qd, pos_err, rot_err, tuple(failed))
