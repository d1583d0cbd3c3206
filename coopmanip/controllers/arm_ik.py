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

The QP is ``mink.build_ik``'s, assembled from mink's public pieces (each ``Task``'s weighted
residual, each ``Limit``'s rows). Three of the pieces are this module's, as mink subclasses:
``_PostureTask`` and ``_JointLimits`` compute mink's residual and rows (the joint range and
speed limits together) in place, to the bit; ``_CollisionLimit`` keeps mink's pairs and rows
but bounds them in the QP's units and returns only the rows in range (its docstring says why).
The tests hold each to mink's own.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass, field

import daqp
import mink
import mujoco
import numpy as np
import qpsolvers

from coopmanip.errors import ConfigError, InvalidState, UnknownNameError, choices
from coopmanip.models.config import SceneConfig
from coopmanip.models.scene import (
    OBJECT_BODY,
    START_KEY,
    CompiledScene,
    SceneLayout,
    bake_joint,
    compile_scene,
    subtree_geoms,
)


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
    iterations: int = 2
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


# --------------------------------------------------------------------------------------------
# the IK's own limits and posture task: mink's rows and residuals, computed faster, to the bit

# mink's CollisionAvoidanceLimit default gain, and its pair count below which the broadphase
# is skipped (every pair is asked; the rows are the same either way)
_COLLISION_GAIN = 0.85
_BROADPHASE_MIN_PAIRS = 16


def _scalar_joints(model: mujoco.MjModel) -> bool:
    """Whether every joint is a hinge or a slide with equal qpos and qvel addresses: then ``q``
    and its tangent space are one vector and ``mj_differentiatePos`` is a subtraction."""
    return (model.nq == model.nv and bool(np.all(
        (model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
        | (model.jnt_type == mujoco.mjtJoint.mjJNT_SLIDE)))
        and bool(np.all(model.jnt_qposadr == model.jnt_dofadr)))


def _contact_normal_jacobian(model: mujoco.MjModel, data: mujoco.MjData, g1: int, g2: int,
                             fromto: np.ndarray, normal: np.ndarray, jac1: np.ndarray,
                             jac2: np.ndarray) -> np.ndarray:
    """The rate of change of the distance between geoms ``g1`` and ``g2`` along their
    witness points ``fromto`` (from ``mj_geomDistance``: g1's point, then g2's) per unit
    joint velocity, shape (nv,); ``normal``, ``jac1``, ``jac2`` are scratch buffers. mink's
    row, by the same operations."""
    normal[:] = fromto[3:] - fromto[:3]
    mujoco.mju_normalize3(normal)
    mujoco.mj_jac(model, data, jac2, None, fromto[3:], model.geom_bodyid[g2])
    mujoco.mj_jac(model, data, jac1, None, fromto[:3], model.geom_bodyid[g1])
    jac2 -= jac1
    return normal @ jac2


class _CollisionLimit(mink.Limit):
    """Collision avoidance between groups of geoms: the rows of ``mink.CollisionAvoidanceLimit``
    on the same geom pairs, with its bound in the QP's units and a way back out.

    Two changes to mink's bound on each active pair's approach over one solve:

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

    And two that change no row of the constraint, only its cost:

    - the constraint has the rows of the pairs within ``collision_detection_distance`` only, in
      pair order; mink returns one row per pair, ``0 <= inf`` for all the others (1052 rows on
      paper-real, which the QP solver then carried through its factorisation);
    - the broadphase (mink's bounding-sphere test, which only skips pairs its distance query
      would drop) gathers the geom centres as 1-D entries of ``geom_xpos``: the same test on
      the same numbers, in a fraction of the time of 2-D gathers.

    Attributes:
        reference: mink's own limit on the same pairs, with the same parameters: its pair
            filter (no pair within one body or weld, or across a parent-child joint, or that
            contype/conaffinity exclude) and pair order are this limit's, and its rows are
            what this one's are tested against.
        geom_id_pairs: the geom-id pairs checked, ``reference``'s.
        recover: push pairs inside ``d_min`` back out (else mink's bound there, 0).
    """

    def __init__(self, model: mujoco.MjModel, geom_pairs: list[tuple[list[int], list[int]]],
                 minimum_distance_from_collisions: float, collision_detection_distance: float,
                 gain: float = _COLLISION_GAIN, bound_relaxation: float = 0.0) -> None:
        self.model = model
        self.gain = gain
        self.minimum_distance_from_collisions = minimum_distance_from_collisions
        self.collision_detection_distance = collision_detection_distance
        self.bound_relaxation = bound_relaxation
        self.recover = True
        self.reference = mink.CollisionAvoidanceLimit(
            model, geom_pairs, gain=gain,
            minimum_distance_from_collisions=minimum_distance_from_collisions,
            collision_detection_distance=collision_detection_distance,
            bound_relaxation=bound_relaxation)
        self.geom_id_pairs: list[tuple[int, int]] = self.reference.geom_id_pairs
        self._fromto = np.empty(6)
        self._normal = np.empty(3)
        self._jac1 = np.empty((3, model.nv))
        self._jac2 = np.empty((3, model.nv))
        pairs = np.array(self.geom_id_pairs, dtype=np.intp).reshape(-1, 2)
        g1, g2 = pairs[:, 0], pairs[:, 1]
        rbound = model.geom_rbound
        bounded = (rbound[g1] > 0.0) & (rbound[g2] > 0.0)
        self._all = np.arange(len(pairs), dtype=np.intp)
        # pairs with a geom that has no bounding sphere (a plane, ...) are always asked
        self._always = np.flatnonzero(~bounded)
        ss = np.flatnonzero(bounded)
        self._ss_index = ss
        if len(pairs) < _BROADPHASE_MIN_PAIRS:
            self._ss_index = ss[:0]
        # their geoms' coordinates as entries of the flat geom_xpos (1-D gathers are cheap)
        xyz = np.arange(3, dtype=np.intp)
        self._ss_xyz1 = (3 * g1[ss, None] + xyz).ravel()
        self._ss_xyz2 = (3 * g2[ss, None] + xyz).ravel()
        self._ss_rsum = rbound[g1[ss]] + rbound[g2[ss]]

    def _survivors(self, data: mujoco.MjData) -> np.ndarray:
        """Indices into ``geom_id_pairs`` of the pairs that may be within detection distance,
        ascending (mink's broadphase test, to the bit, on the same pairs)."""
        if not self._ss_index.size:
            return self._all  # few pairs are all asked, as mink does
        xpos = data.geom_xpos.ravel()
        diff = xpos.take(self._ss_xyz1)
        diff -= xpos.take(self._ss_xyz2)
        diff = diff.reshape(-1, 3)
        bound = self._ss_rsum + self.collision_detection_distance
        idx = self._ss_index[(np.einsum("ij,ij->i", diff, diff) <= bound * bound).nonzero()[0]]
        if self._always.size:
            idx = np.concatenate((self._always, idx))
            idx.sort()
        return idx

    def compute_qp_inequalities(self, configuration: mink.Configuration,
                                dt: float) -> mink.Constraint:
        """Rows ``G dq <= h`` of the pairs within detection distance (none: inactive)."""
        model, data = self.model, configuration.data
        distmax = self.collision_detection_distance
        min_dist = self.minimum_distance_from_collisions
        gain, relaxation, recover = self.gain, self.bound_relaxation, self.recover
        fromto, normal, jac1, jac2 = self._fromto, self._normal, self._jac1, self._jac2
        pairs = self.geom_id_pairs
        rows: list[np.ndarray] = []
        bounds: list[float] = []
        for idx in self._survivors(data).tolist():
            g1, g2 = pairs[idx]
            dist = mujoco.mj_geomDistance(model, data, g1, g2, distmax, fromto)
            if abs(dist - distmax) < 1e-12:
                continue  # farther than the detection distance: no row (as in mink)
            row = _contact_normal_jacobian(model, data, g1, g2, fromto, normal, jac1, jac2)
            # mink's bound (per unit time), brought to the QP's units
            h = ((gain * (dist - min_dist) / dt) + relaxation if dist > min_dist
                 else relaxation) * dt
            if recover and h == 0.0:
                # mink's bound is exactly 0 (no relaxation here) for the pairs inside d_min
                h = gain * (dist - min_dist)
            rows.append(-row if dist >= 0 else row)
            bounds.append(h)
        if not rows:
            return mink.Constraint()
        return mink.Constraint(G=np.array(rows), h=np.array(bounds))


class _JointLimits(mink.Limit):
    """``mink.ConfigurationLimit`` then ``mink.VelocityLimit``, as one limit: their rows,
    stacked in that order, to the bit.

    With scalar joints (:func:`_scalar_joints`), every one of them limited in range and speed,
    ``G = [I; -I; I; -I]`` is constant and made once, and only the bounds are computed per
    call: ``[gain (q_max - q), gain (q - q_min), dt v_max, dt v_max]`` (mink's
    ``mj_differentiatePos`` is a subtraction there). Otherwise the two limits' own rows.

    Attributes:
        position: the joint range limit.
        velocity: the joint speed limit.
    """

    def __init__(self, model: mujoco.MjModel, position: mink.ConfigurationLimit,
                 velocity: mink.VelocityLimit) -> None:
        self.position = position
        self.velocity = velocity
        every = np.arange(model.nv)
        self._G: np.ndarray | None = None
        if (_scalar_joints(model) and position.projection_matrix is not None
                and velocity.projection_matrix is not None
                and np.array_equal(position.indices, every)
                and np.array_equal(velocity.indices, every)):
            eye = np.eye(model.nv)
            self._G = np.vstack([eye, -eye, eye, -eye])
        self._speed_h: tuple[float, np.ndarray] | None = None  # (dt, its bounds)

    def compute_qp_inequalities(self, configuration: mink.Configuration,
                                dt: float) -> mink.Constraint:
        if self._G is None:
            parts = [lim.compute_qp_inequalities(configuration, dt)
                     for lim in (self.position, self.velocity)]
            Gs = [p.G for p in parts if p.G is not None]
            hs = [p.h for p in parts if p.h is not None]
            if not Gs:
                return mink.Constraint()
            return mink.Constraint(G=np.vstack(Gs), h=np.hstack(hs))
        pos, q = self.position, configuration.data.qpos
        speed = self._speed_h
        if speed is None or speed[0] != dt:
            vh = dt * self.velocity.limit
            speed = self._speed_h = (dt, np.concatenate((vh, vh)))
        h = np.concatenate((pos.upper - q, q - pos.lower, speed[1]))
        h[: 2 * q.size] *= pos.gain
        return mink.Constraint(G=self._G, h=h)


class _PostureTask(mink.PostureTask):
    """``mink.PostureTask`` over every DoF, with its weighted residual computed in place for
    scalar joints (:func:`_scalar_joints`): error ``q - q_target``, Jacobian ``I``, and so the
    weighted Jacobian ``cost * I``, made once while the cost holds. mink's residual, to the
    bit; any other model takes mink's own code."""

    def __init__(self, model: mujoco.MjModel, cost: float, gain: float = 1.0,
                 lm_damping: float = 0.0) -> None:
        super().__init__(model, cost=cost, gain=gain, lm_damping=lm_damping)
        self._in_place = _scalar_joints(model)
        self._identity = np.eye(model.nv)
        self._weighted_identity: tuple[bytes, np.ndarray] | None = None  # (cost, cost * I)

    def compute_qp_residual(self, configuration: mink.Configuration
                            ) -> tuple[np.ndarray, np.ndarray, float]:
        if not self._in_place or self.target_q is None:
            return super().compute_qp_residual(configuration)
        cost = self.cost
        we = cost * (-self.gain * (configuration.data.qpos - self.target_q))
        key = cost.tobytes()
        wi = self._weighted_identity
        if wi is None or wi[0] != key:
            wi = self._weighted_identity = (key, cost[:, None] * self._identity)
        mu = self.lm_damping * float(we @ we) if self.lm_damping else 0.0
        return wi[1], we, mu


def _check_pose(name: str, T: np.ndarray) -> np.ndarray:
    """``T`` as a float 4x4 array, or :class:`InvalidState` naming ``name`` and the fault."""
    return _pose_values(name, T)[0]


def _pose_values(name: str, T: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """:func:`_check_pose`, and the pose's 16 entries (row-major) as floats.

    Every target and base pose of every control step passes here: on 4x4 blocks plain floats
    are several times faster than numpy calls.
    """
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise InvalidState(f"{name} must be a 4x4 homogeneous transform, got shape {T.shape}")
    v = T.ravel().tolist()
    # a sum of finite entries is finite but for an overflow: then ask each entry
    if not math.isfinite(sum(v)) and not all(map(math.isfinite, v)):
        raise InvalidState(f"{name} contains NaN or inf")
    if v[12] != 0.0 or v[13] != 0.0 or v[14] != 0.0 or v[15] != 1.0:
        raise InvalidState(f"{name} bottom row must be [0, 0, 0, 1], got {v[12:]}")
    r00, r01, r02, _, r10, r11, r12, _, r20, r21, r22 = v[:11]
    # R^T R = I: the rotation's columns are orthonormal
    tol = 1e-6
    if (abs(r00 * r00 + r10 * r10 + r20 * r20 - 1.0) > tol
            or abs(r01 * r01 + r11 * r11 + r21 * r21 - 1.0) > tol
            or abs(r02 * r02 + r12 * r12 + r22 * r22 - 1.0) > tol
            or abs(r00 * r01 + r10 * r11 + r20 * r21) > tol
            or abs(r00 * r02 + r10 * r12 + r20 * r22) > tol
            or abs(r01 * r02 + r11 * r12 + r21 * r22) > tol):
        raise InvalidState(f"{name} rotation block is not orthonormal (R^T R != I)")
    # an orthonormal matrix with determinant -1 is a reflection, not a rotation
    det = (r00 * (r11 * r22 - r21 * r12) - r10 * (r01 * r22 - r21 * r02)
           + r20 * (r01 * r12 - r11 * r02))
    if det < 0:
        raise InvalidState(f"{name} rotation block is a reflection (determinant -1), not a "
                           "rotation")
    return T, v


def build_ik_model(cfg: SceneConfig | str | CompiledScene) -> tuple[mujoco.MjModel, SceneLayout]:
    """The IK's kinematic model of a scene: bases and object become mocap bodies.

    Every joint that is not an arm joint is removed (free, planar, leg, wheel, finger joints),
    as are actuators, sensors, equalities and keyframes: only the arms move. A
    :class:`~coopmanip.models.scene.CompiledScene` lends a copy of its spec (nothing is built
    again); a config or preset name is compiled first.
    """
    scene = compile_scene(cfg)
    layout = scene.layout
    spec = scene.spec.copy()
    arm_joints = {j for rl in layout.robots for j in rl.arm_joints}
    for elements in (spec.keys, spec.equalities, spec.actuators, spec.sensors, spec.tendons,
                     spec.excludes):
        for element in list(elements):
            spec.delete(element)
    # the fingers stay where the scene starts them (open), not at their joints' zero, which a
    # gripper's range may leave out (Menagerie's ViperX fingers travel 0.021 to 0.057 m)
    m0 = scene.model
    key = m0.key(START_KEY).id
    for rl in layout.robots:
        for j in rl.finger_joints:
            adr = int(m0.joint(j).qposadr[0])
            q = float(m0.key_qpos[key, adr] - m0.qpos0[adr])
            joint = spec.joint(j)
            if q and joint is not None:
                bake_joint(joint.parent, joint, q)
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
        cfg: the scene: a :class:`~coopmanip.models.scene.CompiledScene` (its spec is
            copied, not rebuilt), a :class:`SceneConfig` or a preset name.
        config: gains and limits.
    """

    def __init__(self, cfg: SceneConfig | str | CompiledScene,
                 config: IKConfig | None = None) -> None:
        self.config = config or IKConfig()
        self.model, self.layout = build_ik_model(cfg)
        m = self.model
        self.configuration = mink.Configuration(m)
        self._fk_data = mujoco.MjData(m)
        self._jac = np.zeros((6, m.nv))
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
        # the same addresses as slices where they run on (views, not gathers)
        self._qsel = {n: _as_slice(a) for n, a in self._qadr.items()}
        self._vsel = {n: _as_slice(a) for n, a in self._vadr.items()}
        self._mocap = {rl.name: int(m.body_mocapid[m.body(rl.base_body).id])
                       for rl in self.layout.robots}
        self._object_mocap = int(m.body_mocapid[m.body(OBJECT_BODY).id])
        self._sites = {rl.name: m.site(rl.ee_site).id for rl in self.layout.robots}
        self._site_ids = np.array([self._sites[n] for n in self._names])
        self.frame_tasks = {
            rl.name: mink.FrameTask(rl.ee_site, "site",
                                    position_cost=self.config.position_cost,
                                    orientation_cost=self.config.orientation_cost,
                                    lm_damping=self.config.lm_damping)
            for rl in self.layout.robots
        }
        self.posture = _PostureTask(m, cost=self.config.posture_cost)
        q_home = m.qpos0.copy()
        for rl in self.layout.robots:
            q_home[self._qadr[rl.name]] = rl.arm_home
        self._q_home = q_home
        self.posture.set_target(q_home)
        self._joint_limits = _JointLimits(m, mink.ConfigurationLimit(m), mink.VelocityLimit(
            m, {j: self.config.max_joint_speed for rl in self.layout.robots
                for j in rl.arm_joints}))
        self.limits: list[mink.Limit] = [self._joint_limits]
        pairs = self._collision_pairs()
        if self.config.collision and pairs:
            self.limits.append(_CollisionLimit(
                m, pairs,
                minimum_distance_from_collisions=self.config.collision_min_distance,
                collision_detection_distance=self.config.collision_detection_distance))
        # a hand that does not hold the object keeps its distance from it too
        self._hand_limits: dict[str, _CollisionLimit] = {}
        obj = subtree_geoms(m, m.body(OBJECT_BODY).id)
        for rl in self.layout.robots:
            hand = subtree_geoms(m, int(m.site_bodyid[m.site(rl.ee_site).id]))
            if self.config.collision and hand and obj:
                self._hand_limits[rl.name] = _CollisionLimit(
                    m, [(hand, obj)],
                    minimum_distance_from_collisions=self.config.collision_min_distance,
                    collision_detection_distance=self.config.collision_detection_distance)
        # as the scene starts: the object on its stand (free) or in every hand (grasped)
        self._holding = dict.fromkeys(self._names, self.layout.stand_body is None)
        # per set of arms without a target: the equality that pins their joints in the QP
        self._freeze: dict[tuple[str, ...], mink.DofFreezingTask] = {}
        self._setup_qp()
        self.reset()

    # ------------------------------------------------------------------ setup

    def _setup_qp(self) -> None:
        """Views of the IK's data (``MjData`` never reallocates them) and the solver's
        constant vectors, shared by every call."""
        d = self.configuration.data
        self._qpos = d.qpos  # views: MjData never reallocates them
        self._site_xpos = d.site_xpos
        self._site_xmat = d.site_xmat
        self._fk_mocap_pos = self._fk_data.mocap_pos
        self._fk_mocap_quat = self._fk_data.mocap_quat
        self._fk_qpos = self._fk_data.qpos
        self._fk_site_xpos = self._fk_data.site_xpos
        self._fk_site_xmat = self._fk_data.site_xmat
        self._refine_eye = self.config.refine_damping * np.eye(6)
        self._blower: dict[int, np.ndarray] = {}
        self._sense: dict[tuple[int, int], np.ndarray] = {}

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
            arms[rl.name] = set(subtree_geoms(m, first))
            hands[rl.name] = set(subtree_geoms(m, int(m.site_bodyid[m.site(rl.ee_site).id])))
            bases[rl.name] = set(subtree_geoms(m, m.body(rl.base_body).id)) - arms[rl.name]
            first_links[rl.name] = {g for g in arms[rl.name] if m.geom_bodyid[g] == first}
        obj = subtree_geoms(m, m.body(OBJECT_BODY).id)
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

    def snapshot(self) -> np.ndarray:
        """The IK's configuration (every joint of its model), for :meth:`restore`."""
        return self.configuration.q.copy()

    def restore(self, q: np.ndarray) -> None:
        """Go back to a configuration from :meth:`snapshot` (a solve that is not used)."""
        self.configuration.update(np.asarray(q, dtype=float))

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
        mocap_pos, mocap_quat = d.mocap_pos, d.mocap_quat
        for name, T in base_poses.items():
            mid = self._mocap.get(name)
            if mid is None:
                raise UnknownNameError("robot", name, self._names)
            T = _check_pose(f"base_poses[{name!r}]", T)
            mocap_pos[mid] = T[:3, 3]
            mujoco.mju_mat2Quat(mocap_quat[mid], T[:3, :3].ravel())
        if object_pose is not None:
            T = _check_pose("object_pose", object_pose)
            mid = self._object_mocap
            mocap_pos[mid] = T[:3, 3]
            mujoco.mju_mat2Quat(mocap_quat[mid], T[:3, :3].ravel())
        self.configuration.update()

    def forward(self, base_poses: dict[str, np.ndarray], arm_q: dict[str, np.ndarray]
                ) -> dict[str, np.ndarray]:
        """EE world poses (4x4) from base poses and measured arm joint angles.

        Uses a scratch copy of the kinematic data, so the IK's own configuration is untouched.
        """
        mocap_pos, mocap_quat = self._fk_mocap_pos, self._fk_mocap_quat
        for name, T in base_poses.items():
            mid = self._mocap.get(name)
            if mid is None:
                raise UnknownNameError("robot", name, self._names)
            mocap_pos[mid] = T[:3, 3]
            mujoco.mju_mat2Quat(mocap_quat[mid], T[:3, :3].ravel())
        qpos = self._fk_qpos
        for name, q in arm_q.items():
            sel = self._qsel.get(name)
            if sel is None:
                raise UnknownNameError("robot", name, self._names)
            qpos[sel] = q
        mujoco.mj_kinematics(self.model, self._fk_data)
        sids = self._site_ids
        out = np.zeros((len(sids), 4, 4))
        out[:, :3, :3] = self._fk_site_xmat[sids].reshape(-1, 3, 3)
        out[:, :3, 3] = self._fk_site_xpos[sids]
        out[:, 3, 3] = 1.0
        return dict(zip(self._names, out))

    # ------------------------------------------------------------------ solve

    def _qp_objective(self, frame_names: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """``mink.build_ik``'s objective ``(H, c)`` on the posture task and the named frame
        tasks: their weighted residuals ``(W_i, e_i, mu_i)`` (``Task.compute_qp_residual``)
        stacked, ``H = W'W`` plus the damping and the tasks' ``mu_i`` on its diagonal,
        ``c = -e'W``."""
        cfg = self.configuration
        wjs: list[np.ndarray] = []
        wes: list[np.ndarray] = []
        mu_total = 0.0
        for task in (self.posture, *[self.frame_tasks[n] for n in frame_names]):
            residual = task.compute_qp_residual(cfg)
            assert residual is not None  # every Task has one
            wj, we, mu = residual
            wjs.append(wj)
            wes.append(we)
            mu_total += mu
        W = np.concatenate(wjs)
        H = W.T @ W
        c = -(np.concatenate(wes) @ W)
        diag = H.reshape(-1)[:: self.model.nv + 1]  # a view
        diag += self.config.damping + mu_total
        return H, c

    def _qp_inequalities(self, limits: list[mink.Limit], dt: float
                         ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``mink.build_ik``'s inequalities ``G dq <= h`` over ``dt`` [s]: each limit's
        ``compute_qp_inequalities``, the active ones stacked in order."""
        cfg = self.configuration
        Gs: list[np.ndarray] = []
        hs: list[np.ndarray] = []
        for lim in limits:
            c = lim.compute_qp_inequalities(cfg, dt)
            if c.G is not None and c.h is not None:  # not inactive
                Gs.append(c.G)
                hs.append(c.h)
        if not Gs:
            return None, None
        if len(Gs) == 1:
            return Gs[0], hs[0]
        return np.concatenate(Gs), np.concatenate(hs)

    def _solve_qp(self, frame_names: list[str], dt: float, limits: list[mink.Limit],
                  constraints: list[mink.Task]) -> np.ndarray:
        """One QP, its solution as the velocity ``dq / dt``; if pushing every pair out of
        ``d_min`` makes it infeasible, one more without.

        The QP is ``mink.build_ik``'s (the tests hold it to mink's, bit for bit): it is
        assembled here from the same public pieces, each task's residual and each limit's and
        constraint's rows, in mink's order, without its per-call stacking copies. Raises
        ``mink.NoSolutionFound`` as ``mink.solve_ik`` does (whose configuration-limit check,
        which logs and never acts with ``safety_break`` off, is left out). With daqp the QP
        goes to ``daqp.solve`` as qpsolvers would hand it over.
        """
        H, c = self._qp_objective(frame_names)
        A = b = None
        if constraints:  # as mink: rows J dq = -gain e
            cfg = self.configuration
            As = [task.compute_jacobian(cfg) for task in constraints]
            bs = [-task.gain * task.compute_error(cfg) for task in constraints]
            A, b = (As[0], bs[0]) if len(As) == 1 else (np.concatenate(As), np.concatenate(bs))
        G, h = self._qp_inequalities(limits, dt)
        x = self._qp(H, c, G, h, A, b)
        if x is None:
            coll = [lim for lim in limits if isinstance(lim, _CollisionLimit)]
            if not coll:
                raise mink.NoSolutionFound(self.config.solver)
            for lim in coll:
                lim.recover = False
            try:
                G, h = self._qp_inequalities(limits, dt)
            finally:
                for lim in coll:
                    lim.recover = True
            x = self._qp(H, c, G, h, A, b)
            if x is None:
                raise mink.NoSolutionFound(self.config.solver)
        return x / dt

    def _qp(self, H: np.ndarray, c: np.ndarray, G: np.ndarray | None, h: np.ndarray | None,
            A: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
        """The QP's solution, or None when the solver finds none."""
        if self.config.solver != "daqp":
            # G and A may be arrays a limit or a task keeps: the solver gets copies
            problem = qpsolvers.Problem(H, c, None if G is None else G.copy(), h,
                                        None if A is None else A.copy(), b)
            result = qpsolvers.solve_problem(problem, solver=self.config.solver)
            return result.x if result.found else None
        # qpsolvers' daqp interface (4.x), without its Problem and Solution objects
        mineq = 0 if G is None else G.shape[0]
        meq = 0 if A is None else A.shape[0]
        mtot = mineq + meq
        Atot: np.ndarray
        bupper: np.ndarray
        if G is not None and h is not None and A is not None and b is not None:
            Atot = np.concatenate((G, A))
            bupper = np.concatenate((h, b))
        elif G is not None and h is not None:
            Atot, bupper = G, h
        elif A is not None and b is not None:
            Atot, bupper = A, b
        else:
            Atot, bupper = np.zeros((0, c.size)), np.zeros(0)
        blower = self._blower.get(mtot)
        if blower is None:
            blower = self._blower[mtot] = np.full(mtot, -1e30)
        sense = self._sense.get((mineq, meq))
        if sense is None:
            sense = self._sense[(mineq, meq)] = np.zeros(mtot, dtype=ctypes.c_int)
            sense[mineq:] = 5
        x, _, exitflag, _ = daqp.solve(H, c, Atot, bupper, blower, sense, primal_start=None)
        return x if exitflag > 0 else None

    def _refine(self, targets: dict[str, list[float]]) -> None:
        """One damped Gauss-Newton step per arm on what the QP step left (its linearisation
        error, a fraction of a millimetre), within joint limits.

        ``targets``: per robot, its target's 16 entries, row-major. The QP already respected
        the velocity and collision limits; this correction is bounded to ``refine_max_step``
        per joint and only taken when the residual is below ``refine_below`` (a reachable
        target), so it cannot undo them in any meaningful way.
        """
        cfg = self.configuration
        d = cfg.data
        m = self.model
        xpos, xmat = self._site_xpos, self._site_xmat
        below = self.config.refine_below
        damping_eye = self._refine_eye  # refine_damping * I
        step = self.config.refine_max_step
        jac = self._jac
        q = None
        for name, v in targets.items():
            sid = self._sites[name]
            px, py, pz = xpos[sid].tolist()
            ex, ey, ez = v[3] - px, v[7] - py, v[11] - pz
            if math.sqrt(ex * ex + ey * ey + ez * ez) > below:
                continue
            # world-frame rotation error R_T R_E^T, its skew part
            c0, c1, c2, c3, c4, c5, c6, c7, c8 = xmat[sid].tolist()
            t0, t1, t2, _, t4, t5, t6, _, t8, t9, t10 = v[:11]
            err = np.array((
                ex, ey, ez,
                0.5 * ((t8 * c3 + t9 * c4 + t10 * c5) - (t4 * c6 + t5 * c7 + t6 * c8)),
                0.5 * ((t0 * c6 + t1 * c7 + t2 * c8) - (t8 * c0 + t9 * c1 + t10 * c2)),
                0.5 * ((t4 * c0 + t5 * c1 + t6 * c2) - (t0 * c3 + t1 * c4 + t2 * c5)),
            ))
            mujoco.mj_jacSite(m, d, jac[:3], jac[3:], sid)
            J = jac[:, self._vsel[name]]
            JJ = J @ J.T
            JJ += damping_eye
            sol = np.empty(6)
            if mujoco.mju_cholFactor(JJ, mujoco.mjMINVAL) == 6:
                mujoco.mju_cholSolve(sol, JJ, err)
            else:  # not positive definite (no damping, singular arm): as np.linalg does
                sol = np.linalg.solve(J @ J.T + damping_eye, err)
            dq = J.T @ sol
            if q is None:
                q = self._qpos.copy()
            q[self._qsel[name]] += np.minimum(np.maximum(dq, -step), step)
        if q is not None:
            np.minimum(np.maximum(q, self._q_lo, out=q), self._q_hi, out=q)
            cfg.update(q)

    def solve(self, ee_targets: dict[str, np.ndarray | None], dt: float,
              iterations: int | None = None) -> IKResult:
        """Move the IK's arms toward the world-frame EE targets (4x4) over ``dt`` [s].

        Robots missing from ``ee_targets`` (or mapped to ``None``) hold their joints. Returns
        the new joint targets and the residual error of each arm. ``iterations``: QP solves
        for this call (``None``: ``IKConfig.iterations``).
        """
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidState(f"dt must be a positive finite time [s], got {dt!r}")
        for name in ee_targets:
            if name not in self._qadr:
                raise UnknownNameError("robot", name, self._names)
        cfg = self.configuration
        targets: dict[str, list[float]] = {}  # per robot: its target, 16 floats row-major
        for name in self._names:
            T = ee_targets.get(name)
            if T is None:
                continue
            v = targets[name] = _pose_values(f"ee_targets[{name!r}]", T)[1]
            # FrameTask.set_target(SE3.from_rotation_and_translation(SO3.from_matrix(R), p)),
            # without the copies: the same numbers in a new SE3 of the task's own
            wxyz_xyz = np.array((0.0, 0.0, 0.0, 0.0, v[3], v[7], v[11]))
            mujoco.mju_mat2Quat(wxyz_xyz[:4], np.array(
                (v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10])))
            self.frame_tasks[name].transform_target_to_world = mink.SE3(wxyz_xyz=wxyz_xyz)
        q_before = self._qpos.copy()
        # Arms with no target hold still, pinned inside the QP: zeroing their joints after the
        # solve would break the other limits (the QP may have kept a collision constraint by
        # moving the held arm away).
        held = tuple(n for n in self._names if n not in targets)
        constraints: list[mink.Task] = []
        if held:
            if held not in self._freeze:
                self._freeze[held] = mink.DofFreezingTask(
                    self.model, [int(i) for n in held for i in self._vadr[n]])
            constraints.append(self._freeze[held])
        limits = self.limits
        if self._hand_limits:
            limits = limits + [lim for n, lim in self._hand_limits.items()
                               if not self._holding[n]]
        failed: list[str] = []
        if targets:
            names = list(targets)
            its = self.config.iterations if iterations is None else max(1, int(iterations))
            sub_dt = dt / its
            for _ in range(its):
                try:
                    vel = self._solve_qp(names, sub_dt, limits, constraints)
                except (mink.NoSolutionFound, ValueError):
                    failed = names
                    break
                if not np.isfinite(vel).all():
                    failed = names
                    break
                for n in held:
                    vel[self._vsel[n]] = 0.0  # exactly, whatever the QP's tolerance
                cfg.integrate_inplace(vel, sub_dt)
            if self.config.refine and not failed:
                self._refine(targets)
        q_after = self._qpos.copy()
        qdot_all = (q_after - q_before) / dt
        xpos, xmat = self._site_xpos, self._site_xmat
        out_q, out_qd, pos_err, rot_err = {}, {}, {}, {}
        for name in self._names:
            sel = self._qsel[name]
            out_q[name] = q_after[sel]
            out_qd[name] = qdot_all[sel]
            t = targets.get(name)
            if t is None:
                pos_err[name], rot_err[name] = 0.0, 0.0
                continue
            v = t
            sid = self._sites[name]
            px, py, pz = xpos[sid].tolist()
            ex, ey, ez = px - v[3], py - v[7], pz - v[11]
            pos_err[name] = math.sqrt(ex * ex + ey * ey + ez * ez)
            # trace(R_E^T R_T) = sum of the elementwise product of the two rotations
            c0, c1, c2, c3, c4, c5, c6, c7, c8 = xmat[sid].tolist()
            tr = (c0 * v[0] + c1 * v[1] + c2 * v[2] + c3 * v[4] + c4 * v[5] + c5 * v[6]
                  + c6 * v[8] + c7 * v[9] + c8 * v[10])
            rot_err[name] = math.acos(max(-1.0, min(1.0, (tr - 1.0) / 2.0)))
        return IKResult(out_q, out_qd, pos_err, rot_err, tuple(failed))


def _as_slice(adr: np.ndarray) -> slice | np.ndarray:
    """``adr`` as a slice when it is a run of consecutive addresses, else ``adr`` itself."""
    if adr.size and np.array_equal(adr, np.arange(adr[0], adr[0] + adr.size)):
        return slice(int(adr[0]), int(adr[0]) + adr.size)
    return adr
