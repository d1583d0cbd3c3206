"""The team's control pipeline: one operator command in, actuator set-points out.

:class:`TeamController` owns every controller of a team and runs them in the order the data
flows. Once per control step, :meth:`TeamController.command`:

1. grips: close (attach within tolerance) or open each gripper;
2. estimate: base poses from the localiser, EE poses from them and the arm encoders;
3. mode: on a change, :func:`~coopmanip.controllers.coupling.capture` what the mode holds
   fixed; a mode whose grasps do not exist, or any mode while a base is lost, is refused for
   this step (the team holds still) and the reason is returned, never raised;
4. coupling: base twists and EE targets (:func:`~coopmanip.controllers.coupling.couple`);
5. formations: closed-loop follower twists in groups 5 and 6
   (:class:`~coopmanip.controllers.formation.FormationController`);
6. base-motion prediction: each moving base's pose at the end of the control period (plus the
   tracker's latency), where the arm IK plans;
7. IK (:class:`~coopmanip.controllers.arm_ik.ArmIK`) and the servo's targets, each holding
   arm's target moved away from the sustained load at its wrist (grasp compliance);
8. drivers get their twists, and the localiser gets them as odometry.

At the physics rate, :meth:`TeamController.before_substep` writes the servo and driver
set-points and :meth:`TeamController.after_substep` feeds the tracker and samples the grasp
wrenches (internal force and slip). :meth:`TeamController.status` then reports what a task
needs to judge the step (:class:`TeamStatus`). The environment owns the physics loop itself.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from coopmanip.controllers.arm_ik import ArmIK, IKConfig, IKResult
from coopmanip.controllers.arm_servo import ArmServo, ServoConfig
from coopmanip.controllers.bases import LeggedDriver, driver_base, make_driver
from coopmanip.controllers.coupling import (
    Captured,
    RateLimits,
    TeamState,
    capture,
    couple,
    follower_twist,
)
from coopmanip.controllers.estimation import EstimatorConfig, TrunkEstimator, check_estimator
from coopmanip.controllers.formation import FormationController, FormationGains
from coopmanip.controllers.grasp import GraspConfig, GraspEvent, GraspManager
from coopmanip.controllers.modes import Mode
from coopmanip.errors import CoopManipError
from coopmanip.geometry import (
    advance_by_planar_twist,
    pose_from_estimate,
    quat_exp,
    quat_to_mat,
    yaw_of_mat,
)
from coopmanip.models.scene import CompiledScene, _hand_bodies, ground_height

#: the sideways feed-forward speed a skid-steer follower may be asked for [m/s]: what its
#: heading loop steers out (it cannot move sideways; a larger need scales the command down)
SKID_LATERAL_SLACK = 0.05
#: the fence slows a base heading for the capture volume's edge so that it covers what is left
#: to the margin in no less than this [s] (it stops at the margin)
FENCE_HORIZON_S = 1.0
#: the share of a follower's sideways rate limit its feed-forward may take (its slowest
#: direction); the rest is the formation loop's, to correct its error while it keeps up
FEEDFORWARD_SHARE = 0.8
#: an arm further than this from its IK target gets a note saying why [m], [rad]
UNREACHED_M = 0.01
UNREACHED_RAD = math.radians(5.0)
#: a command is held at an arm's reach when it would leave the arm further than this from its
#: target [m], [rad] and further than holding still would by more than the slack [m], [rad]
REACH_MARGIN_M = 0.01
REACH_MARGIN_RAD = math.radians(3.0)
#: the same for an arm that holds the object with others, or alone with the object pressed
#: against something: a rigid grasp turns every millimetre an arm falls short into internal
#: force, so it stops sooner [m], [rad]
REACH_MARGIN_HELD_M = 0.003
REACH_MARGIN_HELD_RAD = math.radians(1.5)
REACH_SLACK_M = 0.001
REACH_SLACK_RAD = math.radians(0.5)
#: a stretched arm whose target the command brings back is let through the reach test while
#: its error, once over the margin, grows by no more than this from step to step [m]
FOLD_BACK_GROWTH_M = REACH_SLACK_M
#: station keeping: a mobile base that no command moves holds the pose it stopped at; it
#: steps back when pushed further than HOLD_START_M / HOLD_START_RAD from it, until within
#: HOLD_STOP_M / HOLD_STOP_RAD, at HOLD_GAIN [1/s] times the error, at most HOLD_MAX_V [m/s]
#: and HOLD_MAX_W [rad/s]
HOLD_START_M = 0.015
HOLD_START_RAD = math.radians(2.0)
HOLD_STOP_M = 0.004
HOLD_STOP_RAD = math.radians(0.5)
HOLD_GAIN = 1.5
HOLD_MAX_V = 0.1
HOLD_MAX_W = 0.2
#: how far ahead a command that moves a base is tested for reach, per base driver [s]: about
#: the time the base runs on after its command stops (a planar base stops at once); and what
#: the look-ahead adds to the reach margins [m]
STOP_TIME_S = {"planar": 0.0, "fixed": 0.0, "wheels": 0.2, "gait": 0.3}
REACH_AHEAD_EXTRA_M = 0.002
#: an arm that holds the object with others, has fallen this far behind its joint targets
#: [rad] and has a motor at its torque limit cannot follow them: the command is held and the
#: arm planned again from where it is, if that leaves its EE this far from where the planned
#: joints put it [m]
FOLLOW_LIMIT_RAD = math.radians(3.0)
FOLLOW_LIMIT_M = 0.01
#: a co-holding arm short of its target beyond its margin: a command that would change its
#: error by this much more than it shrinks it [m] is held (the shortfall moved sideways
#: strains the object between the hands)
SHORTFALL_SHIFT_M = 0.003
#: after such a hold the command comes back to full over this long [s] (stopped and started
#: at once, the bases and arms jerked the grasps at every stop)
FOLLOW_RECOVER_S = 1.0
#: a contact of the held object with anything but the holding hands that carries more than
#: this [N] is one the object is pressed against, and a command that would move it further
#: into it than the slack [m] over a control period is held
PRESS_N = 5.0
PRESS_SLACK_M = 0.0005
#: a command that would slide the object over such a contact by more than this over a control
#: period [m], more than it lifts it off, is held too: the hands would drag it against its
#: friction (a bar's far end on the floor, pivoted by one hand's base)
DRAG_SLACK_M = 0.0005
#: grasp compliance: each arm that holds the object moves its EE target away from the load
#: its wrist measures beyond its share of the object's weight, from COMPLY_N [N] on, at
#: COMPLY_GAIN [m/(N s)] per newton over it, by at most COMPLY_MAX_M [m] from where the mode
#: puts it (the hands give where they disagree, as an admittance on the internal force)
COMPLY_N = 15.0
COMPLY_GAIN = 4e-4
COMPLY_MAX_M = 0.03
#: the load is low-passed over this long first [s]: the hands give way to a sustained load,
#: not to the to-and-fro of a base's start or a foot's touch-down
COMPLY_FILTER_S = 0.2
#: a command that would bring the held object closer than CLEAR_M [m] to a robot's base,
#: legs, wheels or shoulder (any part its arm joints do not move, or only the first), closing
#: by more than the press slack over a control period, is held: the object is not driven
#: into a robot's body
CLEAR_M = 0.01
#: the parts tested are those with at most this many arm joints above them (1: the shoulder)
CLEAR_ARM_JOINTS = 1
#: the parts tested are those within CLEAR_M plus this of the object [m]: more than a base
#: or the object moves in a control period at full stick, the tracker's latency made up
CLEAR_LOOKOUT_M = 0.05
#: the grasp wrenches (internal force, slip test) are sampled every this many physics steps
#: and at the last one of each control step
FORCE_SAMPLE_EVERY = 5
#: the longest tracker latency the arm plan makes up for [s]
MAX_LEAD_S = 0.1
_RANK = {"tracked": 0, "bridged": 1, "lost": 2}


@dataclass
class Estimate:
    """The team's estimated state at one instant.

    Attributes:
        state: bases, EEs, object and grasps (:class:`~coopmanip.controllers.coupling.TeamState`).
        bases: each base's estimated 4x4 pose (the same as ``state.base_poses``).
        tracking: the worst tracker status over the bases: ``'tracked'``, ``'bridged'`` or
            ``'lost'``.
        raw: each base's estimate as the localiser gave it (its ``status`` and ``age_s``).
    """

    state: TeamState
    bases: dict[str, np.ndarray]
    tracking: str
    raw: dict[str, Any]


@dataclass
class ControlStep:
    """What one :meth:`TeamController.command` decided.

    Attributes:
        mode: the mode in force.
        refused: why the mode was refused for this step (``''``: not refused).
        twists: each base's commanded planar twist (vx, vy, yaw rate) [m/s, rad/s], after
            formation feedback.
        targets: each arm's world EE target (4x4), ``None`` where the arm holds.
        formation_error: follower -> (position [m], yaw [rad]) error as measured by the tracker.
        ik: the IK's result (joint targets, residuals).
        grasp_events: grips closed, opened or attached this step.
        notes: why a command was changed (an arm held at its limits, a refused sideways speed).
    """

    mode: Mode
    refused: str
    twists: dict[str, np.ndarray]
    targets: dict[str, np.ndarray | None]
    formation_error: dict[str, tuple[float, float]]
    ik: IKResult
    grasp_events: list[GraspEvent] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class TeamStatus:
    """What a task needs to judge a control step; read from the physics where the claim is
    about the world (a fall, the object's height), from the estimate where it is about what the
    controllers know.

    Attributes:
        fallen: the robots that fell (legged bases at ``gait``).
        object_height: the object's true height [m].
        tracking: the worst tracker status over the bases.
        mobile: the team has a base that moves (a lost base stops the team).
        slips: the grasps that slipped during the step, in order.
        finite: the physics state is finite.
        internal_force: the largest internal force sampled in the step [N].
        in_hand: per holding hand at the end of the step, how far the object has slid [m] and
            turned [deg] in it since the grasp closed
            (:meth:`~coopmanip.controllers.grasp.GraspManager.in_hand_motion`).
        grasp: the kind of grasp (``'weld'`` or ``'contact'``).
    """

    fallen: tuple[str, ...]
    object_height: float
    tracking: str
    mobile: bool
    slips: tuple[GraspEvent, ...]
    finite: bool
    internal_force: float
    in_hand: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)
    grasp: str = "weld"



#: an arm whose target is further from its shoulder than this share of its longest reach is
#: stretched (near its singular, straight pose)
STRETCHED = 0.85


def _arm_reaches(model: mujoco.MjModel, layout: Any
                 ) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Each arm's shoulder (its first joint's body) in its base's frame [m], and its longest
    reach [m]: the largest shoulder-to-EE distance over its joint ranges (sampled; the
    straight pose included)."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    shoulders, reaches = {}, {}
    for rl in layout.robots:
        joints = [model.joint(j) for j in rl.arm_joints]
        adr = [int(j.qposadr[0]) for j in joints]
        lo = np.array([j.range[0] if model.jnt_limited[j.id] else -math.pi for j in joints])
        hi = np.array([j.range[1] if model.jnt_limited[j.id] else math.pi for j in joints])
        body = int(joints[0].bodyid[0])
        site = model.site(rl.ee_site).id
        best = 0.0
        samples = [np.clip(np.zeros(len(adr)), lo, hi)] + [rng.uniform(lo, hi)
                                                          for _ in range(300)]
        for q in samples:
            data.qpos[adr] = q
            mujoco.mj_kinematics(model, data)
            best = max(best, float(np.linalg.norm(data.site_xpos[site] - data.xpos[body])))
        mujoco.mj_kinematics(model, data)
        b = model.body(rl.base_body).id
        shoulders[rl.name] = data.xmat[b].reshape(3, 3).T @ (data.xpos[body] - data.xpos[b])
        reaches[rl.name] = best
    return shoulders, reaches


def _scale_base_axes(axes: np.ndarray, scale: float) -> np.ndarray:
    """A copy of ``axes`` with the three base axes (x, y, yaw) times ``scale``."""
    out = np.asarray(axes, dtype=np.float64).copy()
    out[[0, 1, 5]] *= scale
    return out

class TeamController:
    """The control pipeline of one team, from an operator command to actuator set-points.

    Args:
        scene: the compiled scene (every controller shares its model and layout).
        localiser: where base and object poses come from
            (:func:`~coopmanip.localisation.make_localiser`).
        modes: the scene's modes (:func:`~coopmanip.controllers.modes.enumerate_modes`).
        control_dt: the control period [s] (a whole number of physics steps).
        rate_limits, ik, servo, grasp, formation: controller configs (``None``: defaults).
        estimator: how the legged bases' gaits know their trunks: ``'kalman'`` (default; an
            :class:`~coopmanip.controllers.estimation.TrunkEstimator` on the robot's IMU,
            encoders and the localiser's pose), ``'ground-truth'`` (the free joint) or an
            :class:`~coopmanip.controllers.estimation.EstimatorConfig`.
    """

    def __init__(self, scene: CompiledScene, localiser, modes: tuple[Mode, ...],
                 control_dt: float, rate_limits: RateLimits | None = None,
                 ik: IKConfig | None = None, servo: ServoConfig | None = None,
                 grasp: GraspConfig | None = None,
                 formation: FormationGains | None = None,
                 estimator: str | EstimatorConfig = "kalman") -> None:
        model, layout = scene.model, scene.layout
        #: the estimator kind in use (``'kalman'`` or ``'ground-truth'``) and its config
        self.estimator, self.estimator_config = check_estimator(estimator)
        self.scene = scene
        self.layout = layout
        self.localiser = localiser
        self.modes = modes
        self.control_dt = float(control_dt)
        self.rate_limits = rate_limits or RateLimits()
        self.ik = ArmIK(scene, ik)
        self.servo = ArmServo(model, layout, servo)
        self.grasp = GraspManager(model, layout, grasp)
        self.drivers = [make_driver(model, rl, driver_base(rc))
                        for rl, rc in zip(layout.robots, scene.config.robots)]
        if scene.config.terrain.kind != "flat":  # the gaits walk on the ground they measure
            ground = functools.partial(ground_height, scene.config.terrain)
            for drv in self.drivers:
                if isinstance(drv, LeggedDriver):
                    drv.controller.config = dataclasses.replace(drv.controller.config,
                                                                terrain_adapt=True)
                    drv.controller.ground = ground  # a fall is judged above the ground
        if self.estimator_config is not None:
            for drv, rl in zip(self.drivers, layout.robots):
                if isinstance(drv, LeggedDriver):
                    drv.use_estimator(TrunkEstimator(model, drv.controller,
                                                     self.estimator_config, localiser,
                                                     rl.base_body))
        self.formation_gains = formation or FormationGains()
        self.names = tuple(r.name for r in layout.robots)
        self._timestep = float(model.opt.timestep)
        self._base_bodies = {rl.name: rl.base_body for rl in layout.robots}
        self._holonomic = {rl.name: rl.kind != "skid_steer" for rl in layout.robots}
        #: ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi)) of the capture volume and the margin
        #: [m] inside it that commands stop the bases at; ``None``: no fence (set by the env)
        self.fence: tuple[Any, float] | None = None
        self._arm_qadr = {rl.name: np.array([model.joint(j).qposadr[0] for j in rl.arm_joints])
                          for rl in layout.robots}
        self._arm_act = {rl.name: np.array([model.actuator(a).id for a in rl.arm_actuators])
                         for rl in layout.robots}
        #: each arm's joint targets as last planned (``None``: none since the reset)
        self._planned_q: dict[str, np.ndarray] | None = None
        #: each arm's IK position error at the end of the last step [m]
        self._last_pos_error: dict[str, float] = {}
        #: the share of the command taken while it comes back after an arm could not follow
        self._follow_scale = 1.0
        self._arm_ranges = {
            rl.name: ([float(model.joint(j).range[0]) for j in rl.arm_joints],
                      [float(model.joint(j).range[1]) for j in rl.arm_joints],
                      [j.rsplit("/", 1)[-1] for j in rl.arm_joints])
            for rl in layout.robots}
        self._object_id = model.body(layout.object_body).id
        #: the force that carries the object's weight [N] (world, up)
        self._object_weight = np.array(
            [0.0, 0.0, -float(model.body_subtreemass[self._object_id]) * model.opt.gravity[2]])
        self._model = model
        #: each geom: whether it is the object's; the geoms of every hand (the EE site's body
        #: and what hangs under it: fingers and pads)
        self._geom_on_object = model.geom_bodyid == self._object_id
        in_hand = np.zeros(model.nbody, bool)
        for rl in layout.robots:
            in_hand[_hand_bodies(model, rl)[1]] = True
        self._hand_geoms = frozenset(np.flatnonzero(in_hand[model.geom_bodyid]).tolist())
        #: each geom's robot (its index in the layout), -1 for the world and the object: the
        #: robot whose base hangs under the same body attached to the world
        root_of = model.body_rootid
        tops = {int(root_of[model.body(rl.base_body).id]): i
                for i, rl in enumerate(layout.robots)}
        self._geom_robot = np.array([tops.get(int(root_of[model.geom_bodyid[g]]), -1)
                                     for g in range(model.ngeom)])
        #: the object's colliding geoms, and the robots' geoms that can touch them and move
        #: with their base (no arm joint above them, or only the first: the shoulder, which
        #: turns about its mount), for the clearance test
        arm_joints_above = np.zeros(model.nbody, int)
        for rl in layout.robots:
            for j in rl.arm_joints:
                arm_joints_above[int(model.joint(j).bodyid[0])] += 1
        for b in range(1, model.nbody):
            arm_joints_above[b] += arm_joints_above[int(model.body_parentid[b])]
        ct, ca = model.geom_contype, model.geom_conaffinity
        self._obj_geoms = np.flatnonzero(self._geom_on_object & ((ct != 0) | (ca != 0)))
        self._body_geoms = np.array(
            [g for g in range(model.ngeom)
             if self._geom_robot[g] >= 0
             and arm_joints_above[model.geom_bodyid[g]] <= CLEAR_ARM_JOINTS
             and g not in self._hand_geoms
             and any((ct[g] & ca[o]) or (ct[o] & ca[g]) for o in self._obj_geoms.tolist())],
            dtype=int)
        self.mode_id = 0
        self._captured: Captured | None = None
        self._formation: dict[str, FormationController] = {}
        self._grip = np.zeros(len(self.names), np.int8)
        self._est_key: tuple | None = None
        self._est_val: Estimate | None = None
        self._internal_max = 0.0
        self._slips: list[GraspEvent] = []
        #: per holding arm: the sum of its load beyond its share of the object's weight over
        #: this control step's samples [N], the number of samples, and its EE target's
        #: compliance offset (world) [m]
        self._strain_sum: dict[str, np.ndarray] = {}
        self._strain_n = 0
        self._comply: dict[str, np.ndarray] = {}
        #: per holding arm: that load low-passed over COMPLY_FILTER_S [N]
        self._strain_filt: dict[str, np.ndarray] = {}
        #: station keeping: each resting mobile base's held planar pose (x, y, yaw), and
        #: whether it is stepping back to it
        self._anchor: dict[str, np.ndarray] = {}
        self._returning: set[str] = set()
        self._mobile = {drv.robot: drv.fidelity != "fixed" for drv in self.drivers}
        #: per resting base: [count, position sum, quaternion sum, reference quaternion]
        self._rest: dict[str, list] = {}
        #: per arm: where its shoulder (the first arm joint's body) sits in its base's frame
        #: [m], and its longest reach [m]
        self._shoulder_in_base, self._reach = _arm_reaches(model, layout)
        #: the arms that hold the object with others (tighter reach margins)
        self._holders: frozenset[str] = frozenset()
        #: the coupling's object target of this step (``None``: none, or the mode refused)
        self._object_target: np.ndarray | None = None
        self._driver = {drv.robot: drv for drv in self.drivers}
        cfg = getattr(localiser, "config", None)
        noise_p = float(getattr(cfg, "pos_noise_m", 0.0))
        noise_r = math.radians(float(getattr(cfg, "rot_noise_deg", 0.0)))
        #: how far a resting base's measurement may be from its mean [m], [rad]: the noise's
        #: 4 sigma (position: of its 3-D norm)
        self._rest_gate = (4.0 * math.sqrt(3.0) * noise_p, 4.0 * noise_r)

    @property
    def mode(self) -> Mode:
        return self.modes[self.mode_id]

    # ------------------------------------------------------------------ episode

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, mode_id: int,
              seed: int = 0) -> Estimate:
        """Start an episode from ``data`` (the localiser already reset): drivers, servo, IK and
        the mode state; returns the first estimate. ``seed`` draws the legged bases' sensor
        noise (each robot's from its own stream)."""
        self._est_key = None
        for i, drv in enumerate(self.drivers):
            if isinstance(drv, LeggedDriver):
                drv.reset(data, seed=int(np.random.SeedSequence([int(seed), i])
                                         .generate_state(1)[0]))
            else:
                drv.reset(data)
        self.servo.reset(data)
        self.ik.sync(model, data)
        self._set_holding(data)
        self.mode_id = int(mode_id)
        self._captured = None
        self._formation = {}
        self._grip = self.grasp.grasped(data).astype(np.int8)
        self._anchor = {}
        self._returning = set()
        self._rest = {}
        self._planned_q = None
        self._last_pos_error = {}
        self._follow_scale = 1.0
        self._strain_sum, self._strain_n, self._comply, self._strain_filt = {}, 0, {}, {}
        self._each_targets: dict[str, np.ndarray] = {}
        est = self.estimate(data)
        self.ik.set_bases(est.bases, est.state.object_pose)
        return est

    # ------------------------------------------------------------------ estimate

    def estimate(self, data: mujoco.MjData) -> Estimate:
        """The team's estimated state now.

        The estimate made at the end of a step is reused at the start of the next one while the
        simulation has not moved (same time, joint state and grasps); :meth:`reset` clears it."""
        key = (data.time, data.qpos.tobytes(), data.eq_active.tobytes(),
               data.userdata.tobytes())
        if key == self._est_key and self._est_val is not None:
            return self._est_val
        bases: dict[str, np.ndarray] = {}
        raw: dict[str, Any] = {}
        worst = "tracked"
        for name, body in self._base_bodies.items():
            est = raw[name] = self.localiser.estimate(body)
            if est.status == "tracked" and not np.any(self._driver[name].twist):
                bases[name] = self._rest_pose(name, est.pos, est.quat)
            else:
                self._rest.pop(name, None)
                bases[name] = pose_from_estimate(est.pos, est.quat)
            if _RANK[est.status] > _RANK[worst]:
                worst = est.status
        q = data.qpos
        ees = self.ik.forward(bases, {n: q[a] for n, a in self._arm_qadr.items()})
        obj = self.localiser.estimate(self.layout.object_body)
        grasped = self.grasp.grasped(data)
        # the poses come from our own estimator and kinematics: no need for the checks that
        # TeamState applies to user input
        state = TeamState._unchecked(bases, ees, pose_from_estimate(obj.pos, obj.quat),
                                     frozenset(n for n, g in zip(self.names, grasped) if g))
        out = Estimate(state, bases, worst, raw)
        self._est_key, self._est_val = key, out
        return out

    def _rest_pose(self, name: str, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
        """A resting base's pose (a fixed mount, or a mobile base with no twist): the mean of
        the tracker's measurements since it came to rest. Frame-to-frame tracker noise on a
        base that does not move would move its arm's EE and, on a held object, squeeze it; a
        mount is calibrated, not re-measured. A measurement further from the mean than the
        tracker's noise allows (the base was pushed, or sways on its legs) starts the mean
        again from it."""
        acc = self._rest.get(name)
        q = np.asarray(quat, dtype=float)
        p = np.asarray(pos, dtype=float)
        if acc is not None:
            if float(q @ acc[3]) < 0.0:  # the same rotation, one hemisphere
                q = -q
            mean_p = acc[1] / acc[0]
            mean_q = acc[2] / np.linalg.norm(acc[2])
            cos_half = min(1.0, abs(float(q @ mean_q)))
            if float(np.linalg.norm(p - mean_p)) > self._rest_gate[0] or \
                    2.0 * math.acos(cos_half) > self._rest_gate[1]:
                acc = None
        if acc is None:
            acc = self._rest[name] = [0, np.zeros(3), np.zeros(4), q.copy()]
        acc[0] += 1
        acc[1] += p
        acc[2] += q
        return pose_from_estimate(acc[1] / acc[0], acc[2] / np.linalg.norm(acc[2]))

    # ------------------------------------------------------------------ control step

    def command(self, model: mujoco.MjModel, data: mujoco.MjData, mode_id: int,
                axes: np.ndarray, grip: np.ndarray) -> ControlStep:
        """One control step's decisions for a checked command: ``mode_id`` (an index into
        :attr:`modes`), ``axes`` (6,) in [-1, 1] and ``grip`` (n,) of 0/1."""
        events = self._grips(data, grip)
        est = self.estimate(data)
        g = est.state.grasping
        # an arm holds the object with others, or with what the object is pressed against
        # (a bar's far end on the floor): either way it cannot move it alone
        self._holders = g if len(g) >= 2 or (g and self.pressing_contacts(data)) \
            else frozenset()
        refused = self._enter(model, data, mode_id, est)
        mode = self.mode
        follow_note = ""
        self._comply_step()
        if not refused and self._captured is not None:
            follow_note = self._hold_lagging(model, data, est)
            if follow_note:
                self._follow_scale = 0.0
            else:
                self._follow_scale = min(1.0, self._follow_scale
                                         + self.control_dt / FOLLOW_RECOVER_S)
            if self._follow_scale < 1.0:
                axes = np.asarray(axes, dtype=float) * self._follow_scale
        twists = {n: np.zeros(3) for n in self.names}
        targets: dict[str, np.ndarray | None] = dict.fromkeys(self.names)
        self._object_target = None
        formation_err: dict[str, tuple[float, float]] = {}
        if est.tracking == "lost":
            refused = refused or "tracking lost: the bases are stopped"
        scaled_note = fence_note = alone_note = reach_note = ""
        if not refused and self._captured is not None and mode.followers:
            axes, scaled_note = self._feasible_formation_axes(mode, axes)
        if not refused and self._captured is not None and self.fence is not None \
                and mode.bases and mode.group != 4:
            axes, fence_note = self._fenced_axes(mode, axes, est)
        if not refused and self._captured is not None and mode.group == 1:
            axes, alone_note = self._alone_axes(mode, axes, est)
        self._set_holding(data)
        before = self._captured
        if not refused and before is not None:
            saved = copy.deepcopy(self._formation) if mode.followers else self._formation
            snap = self.ik.snapshot()
            twists, targets, formation_err = self._couple(mode, axes, est, before)
            ik_res = self._plan_arms(est, twists, targets)
            ahead = press = ""
            if np.any(axes) and any(np.any(t) for t in twists.values()):
                ahead = self._out_of_reach_ahead(mode, axes, est, before, ik_res, twists)
            presses, contact_moves = "", []
            if np.any(axes):
                contact_moves = self._contact_moves(data, est, targets, twists)
                presses = self._presses(contact_moves)
                press = presses or self._runs_into(data, est, targets, twists)
            if ahead or press or (np.any(axes) and self._beyond_margin(ik_res)):
                # compare with this step held still: a command is held at the reach boundary
                # when it leaves an arm further from its target than holding would
                moved = (self._captured, self._formation, self.ik.snapshot(), twists,
                         targets, formation_err, ik_res)
                self._formation = copy.deepcopy(saved) if mode.followers else saved
                self.ik.restore(snap)
                twists, targets, formation_err = self._couple(mode, np.zeros(6), est, before)
                ik_res = self._plan_arms(est, twists, targets)
                planned = (self._planned_bases(est, moved[3]), self._planned_bases(est, twists))
                if presses:  # only what the command adds to holding still (a base's station)
                    press = (self._presses(contact_moves,
                                           self._contact_moves(data, est, targets, twists))
                             or self._runs_into(data, est, moved[4], moved[3]))
                reach_note = (press
                              or self._out_of_reach(moved[6], ik_res, moved[4], targets, planned)
                              or ahead)
                if not reach_note:  # the command is within reach: take it
                    (self._captured, self._formation, q, twists, targets, formation_err,
                     ik_res) = moved
                    self.ik.restore(q)
        else:
            if est.tracking != "lost":
                self._keep_stations(mode, est, twists)
            ik_res = self._plan_arms(est, twists, targets)
        notes = [n for n in (follow_note, scaled_note, fence_note, alone_note, reach_note) if n]
        return self._finish(data, est, mode, refused, twists, targets, formation_err, ik_res,
                            events, notes)

    def _finish(self, data: mujoco.MjData, est: Estimate, mode: Mode, refused: str,
                twists: dict[str, np.ndarray], targets: dict[str, np.ndarray | None],
                formation_err: dict[str, tuple[float, float]], ik_res: IKResult,
                events: list[GraspEvent], notes: list[str]) -> ControlStep:
        """The end of a control step, however it was commanded: the servos get the IK's joint
        targets and the drivers their twists; the notes gain the arms that fall short, the
        bumpers and the drivers' own."""
        self.servo.set_targets(ik_res.q, self.control_dt)
        self._planned_q = {n: np.array(q, dtype=float) for n, q in ik_res.q.items()}
        self._last_pos_error = dict(ik_res.pos_error)
        notes = notes + self._unreached_notes(ik_res)
        bump = self._bumpers(data, twists, est)
        if bump:
            notes.append(bump)
        notes += self._drive(twists)
        return ControlStep(mode, refused, twists, targets, formation_err, ik_res, events, notes)

    def command_each(self, model: mujoco.MjModel, data: mujoco.MjData,
                     base_axes: Mapping[str, np.ndarray], ee_axes: Mapping[str, np.ndarray],
                     grip: np.ndarray) -> ControlStep:
        """One control step in which every robot is commanded on its own, with no mode to
        couple them (one agent per robot, :mod:`coopmanip.pettingzoo`): ``base_axes[name]``
        (vx, vy, yaw) in [-1, 1] scaled by :attr:`rate_limits` (a fixed base ignores it),
        ``ee_axes[name]`` (vx, vy, vz, wx, wy, wz) in [-1, 1] the EE's linear rate
        (``ee_linear`` per axis) and angular rate (``object_angular``) in the robot's base
        frame, and ``grip`` (n,) of 0/1. Nothing keeps the robots that hold the object
        together: pulling it apart is theirs to avoid (the internal force and the slips say
        when they do). The team's mode is left as it was."""
        events = self._grips(data, grip)
        est = self.estimate(data)
        self._set_holding(data)
        self._captured = None  # a mode entered after this starts from the scene as it is
        rl, dt = self.rate_limits, self.control_dt
        twists = {n: np.zeros(3) for n in self.names}
        targets: dict[str, np.ndarray | None] = dict.fromkeys(self.names)
        each = self._each_targets
        for n in self.names:
            if self._mobile[n] and est.tracking != "lost":
                a = np.clip(np.asarray(base_axes.get(n, np.zeros(3)), dtype=float), -1.0, 1.0)
                twists[n] = rl.base_twist(np.array([a[0], a[1], 0.0, 0.0, 0.0, a[2]]))
            e = np.clip(np.asarray(ee_axes.get(n, np.zeros(6)), dtype=float), -1.0, 1.0)
            T = each.get(n)
            if T is None:
                T = np.array(est.state.ee_poses[n], dtype=float)
            R_base = est.bases[n][:3, :3]
            T = T.copy()
            T[:3, 3] += R_base @ (e[:3] * rl.ee_linear * dt)
            w = R_base @ (e[3:] * rl.object_angular * dt)
            if np.any(w):
                T[:3, :3] = quat_to_mat(quat_exp(w)) @ T[:3, :3]
            targets[n] = T
        self._keep_stations(self.mode, est, twists)
        ik_res = self._plan_arms(est, twists, targets)
        # the targets follow the arms where they fall short (a target run ahead of a stopped
        # arm would pull it on later)
        self._each_targets = {n: (T if ik_res.pos_error.get(n, 0.0) < 0.02
                                  else np.array(est.state.ee_poses[n], dtype=float))
                              for n, T in targets.items() if T is not None}
        return self._finish(data, est, self.mode, "", twists, targets, {}, ik_res, events, [])

    def _couple(self, mode: Mode, axes: np.ndarray, est: Estimate, captured: Captured
                ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray | None],
                           dict[str, tuple[float, float]]]:
        """The coupling of ``axes`` from ``captured`` (kept as the mode's new state), with the
        followers' closed-loop twists: base twists, EE targets and formation errors."""
        out = couple(mode, axes, self.control_dt, est.state, captured, self.rate_limits)
        self._captured = out.captured
        self._object_target = out.object_target
        twists = {n: np.asarray(v, dtype=float).copy() for n, v in out.base_twists.items()}
        targets: dict[str, np.ndarray | None] = dict(out.ee_targets)
        errors = self._formations(out.follower_targets, est, twists)
        self._keep_stations(mode, est, twists)
        if any(np.any(t) for t in twists.values()):
            # the EE targets where the bases will be when the arms get there: a target in a
            # moving base's frame (an object carried in it, a free arm) moves with it; the
            # twists and the followers' places stay those of the bases as they are now
            st = est.state
            ahead = TeamState._unchecked(self._planned_bases(est, twists), dict(st.ee_poses),
                                         st.object_pose, st.grasping)
            out = couple(mode, axes, self.control_dt, ahead, captured, self.rate_limits)
            targets = dict(out.ee_targets)
            self._object_target = out.object_target
        return twists, targets, errors

    def pressing_contacts(self, data: mujoco.MjData, at_least: float | None = None
                          ) -> list[tuple[int, int, bool]]:
        """The contacts of the last physics step in which the object is pressed against
        something (more than ``at_least`` [N] along the normal, :data:`PRESS_N` by default;
        the hands' own fingers do not count): (contact index, the other geom, whether the
        object is the contact's geom1)."""
        if at_least is None:
            at_least = PRESS_N
        if not data.ncon:
            return []
        geoms = data.contact.geom
        on_obj = self._geom_on_object[geoms]  # (ncon, 2)
        hit = np.flatnonzero(on_obj[:, 0] != on_obj[:, 1])
        out = []
        force = np.zeros(6)
        for i in hit.tolist():  # none, usually (a walking base's feet are the contacts)
            first = bool(on_obj[i, 0])
            other = int(geoms[i, 1] if first else geoms[i, 0])
            if other in self._hand_geoms:
                continue
            mujoco.mj_contactForce(self._model, data, i, force)
            if force[0] >= at_least:
                out.append((i, other, first))
        return out

    def _object_move(self, est: Estimate, targets: Mapping[str, np.ndarray | None],
                     planned: Mapping[str, np.ndarray]) -> np.ndarray:
        """How this step moves the held object (world, 4x4, applied on the left): with a hand
        that holds it, to that hand's EE target, or with its base (``planned``: the bases at
        the end of the period) when the arm holds its joints."""
        st = est.state
        hand = sorted(st.grasping)[0]
        ee_now = st.ee_poses[hand]
        nxt = targets.get(hand)
        if nxt is None:  # the arm holds its joints: the hand moves with its base
            nxt = planned[hand] @ np.linalg.inv(est.bases[hand]) @ ee_now
        return np.asarray(nxt, dtype=float) @ np.linalg.inv(ee_now)

    def _contact_moves(self, data: mujoco.MjData, est: Estimate,
                       targets: Mapping[str, np.ndarray | None],
                       twists: Mapping[str, np.ndarray]) -> list[tuple[int, int, float, float]]:
        """How this step moves each contact the object is pressed against
        (:meth:`pressing_contacts`): (contact index, the other geom, how far into the other
        body along the contact's normal, how far along it) [m]. The object moves as
        :meth:`_object_move` says, a robot's part with its base."""
        if not est.state.grasping:
            return []
        pressed = self.pressing_contacts(data)
        if not pressed:
            return []
        planned = self._planned_bases(est, twists)
        move = self._object_move(est, targets, planned)
        out = []
        for i, other, first in pressed:
            n = np.array(data.contact.frame[i, :3], dtype=float)  # from geom1 towards geom2
            if not first:
                n = -n  # from the object into the other body
            p = np.array(data.contact.pos[i], dtype=float)
            dp = move[:3, :3] @ p + move[:3, 3] - p
            k = int(self._geom_robot[other])
            if k >= 0:  # a robot's part moves with its base (relative to it, the object)
                robot = self.names[k]
                move_g = planned[robot] @ np.linalg.inv(est.bases[robot])
                dp -= move_g[:3, :3] @ p + move_g[:3, 3] - p
            d = float(dp @ n)
            out.append((i, other, d, float(np.linalg.norm(dp - d * n))))
        return out

    def _presses(self, moves: list[tuple[int, int, float, float]],
                 still: list[tuple[int, int, float, float]] | None = None) -> str:
        """Why this step's command would press the held object further into something it
        touches (``''``: it would not): the floor, a stand or a robot's body, a contact that
        carries more than :data:`PRESS_N` (:meth:`pressing_contacts`). The test, on the
        contacts' ``moves`` (:meth:`_contact_moves`): the step moves the contact point into
        the other body by more than :data:`PRESS_SLACK_M` over this period, or along the
        contact more than away from it by more than :data:`DRAG_SLACK_M` (the hands would drag
        the object over it against its friction); with ``still`` (the same contacts' moves
        with the step held still: a base keeping its station, a walking trunk's sway) by that
        much more than holding still would."""
        worst, depth, drag, slide = "", PRESS_SLACK_M, "", DRAG_SLACK_M
        base = {i: (d, t) for i, _, d, t in still or ()}
        for i, other, d, t in moves:
            d0, t0 = base.get(i, (0.0, 0.0))
            if d - max(d0, 0.0) > depth:
                worst, depth = self._geom_label(other), d - max(d0, 0.0)
            # along the contact more than away from it (a held object leaves a contact it is
            # lifted off)
            if d > -t and t - t0 > slide:
                drag, slide = self._geom_label(other), t - t0
        if worst:
            return (f"command held: it would press the object further into {worst} (a "
                    "contact the object is already pressed against); a command that moves it "
                    "away moves again")
        if drag:
            return (f"command held: it would drag the object along {drag} (a contact the "
                    "object is pressed against); lift it off first")
        return ""

    def _runs_into(self, data: mujoco.MjData, est: Estimate,
                   targets: Mapping[str, np.ndarray | None], twists: Mapping[str, np.ndarray]
                   ) -> str:
        """Why this step's command would drive the held object into a robot's body (``''``:
        it would not): a base, leg, wheel or shoulder geom within :data:`CLEAR_M` of the
        object whose gap the step closes by more than :data:`PRESS_SLACK_M` (the object moves
        as :meth:`_object_move` says, the robot's geom with its base)."""
        if not est.state.grasping or not self._body_geoms.size or not self._obj_geoms.size:
            return ""
        m = self._model
        xpos, rb = data.geom_xpos, m.geom_rbound
        reach = CLEAR_M + CLEAR_LOOKOUT_M
        near = []
        for o in self._obj_geoms.tolist():
            gap = (np.linalg.norm(xpos[self._body_geoms] - xpos[o], axis=1)
                   - rb[self._body_geoms] - rb[o])
            near += [(o, g) for g in self._body_geoms[gap < reach].tolist()]
        if not near:
            return ""
        planned = self._planned_bases(est, twists)
        move_obj = self._object_move(est, targets, planned)
        fromto = np.zeros(6)
        for o, g in near:
            d = mujoco.mj_geomDistance(m, data, o, g, reach, fromto)
            if d >= reach:
                continue
            p_o, p_g = fromto[:3].copy(), fromto[3:].copy()
            robot = self.names[int(self._geom_robot[g])]
            move_g = planned[robot] @ np.linalg.inv(est.bases[robot])
            q_o = move_obj[:3, :3] @ p_o + move_obj[:3, 3]
            q_g = move_g[:3, :3] @ p_g + move_g[:3, 3]
            n = p_g - p_o
            norm = float(np.linalg.norm(n))
            if norm < 1e-9:
                continue
            after = float((q_g - q_o) @ (n / norm))
            if after < CLEAR_M and after < d - PRESS_SLACK_M:
                return (f"command held: it would drive the object into {self._geom_label(g)} "
                        f"({1000 * max(d, 0.0):.0f} mm apart); a command that moves it away "
                        f"moves again")
        return ""

    def _geom_label(self, g: int) -> str:
        """A geom's name for a note: its own, else its body's, else 'the world'."""
        m = self._model
        name = m.geom(g).name or m.body(int(m.geom_bodyid[g])).name
        return name or "the world"

    def _bumpers(self, data: mujoco.MjData, twists: dict[str, np.ndarray], est: Estimate
                 ) -> str:
        """A base in contact with another robot (the physics' contacts, as a bumper feels
        them) does not drive further into it: the part of its planar velocity along each such
        contact's normal, into the other robot, is removed from its twist (written into
        ``twists``). Returns the note that says so (``''``: nothing touched)."""
        if not data.ncon:
            return ""
        pair = self._geom_robot[data.contact.geom]  # (ncon, 2): each side's robot
        hit = np.flatnonzero((pair[:, 0] >= 0) & (pair[:, 1] >= 0) & (pair[:, 0] != pair[:, 1]))
        if not hit.size:
            return ""
        into: dict[int, list[tuple[np.ndarray, int]]] = {}
        for i in hit.tolist():
            a, b = int(pair[i, 0]), int(pair[i, 1])
            n = np.array(data.contact.frame[i, :3], dtype=float)  # from geom1 towards geom2
            into.setdefault(a, []).append((n, b))
            into.setdefault(b, []).append((-n, a))
        touched = []
        for i, hits in into.items():
            name = self.names[i]
            tw = twists[name]
            if not np.any(tw[:2]):
                continue
            T = est.bases[name]
            c, s_ = T[0, 0], T[1, 0]
            v = np.array([c * tw[0] - s_ * tw[1], s_ * tw[0] + c * tw[1]])
            before = v.copy()
            for n, other in hits:
                h = n[:2]
                norm = float(np.linalg.norm(h))
                if norm < 1e-9:
                    continue
                h = h / norm
                push = float(v @ h)
                if push > 0.0:
                    v -= push * h
                    touched.append((name, self.names[other]))
            if not np.allclose(v, before):
                twists[name] = np.array([c * v[0] + s_ * v[1], -s_ * v[0] + c * v[1], tw[2]])
        if not touched:
            return ""
        pairs = sorted(set(touched))
        return ("base stopped against another robot (contact): " +
                ", ".join(f"{a} against {b}" for a, b in pairs))

    def _keep_stations(self, mode: Mode, est: Estimate, twists: dict[str, np.ndarray]) -> None:
        """Station keeping (written into ``twists``): a mobile base that the mode does not
        move (a zero twist, not a follower) holds the pose it came to rest at, so that the
        arms' loads do not push a standing robot away from what they hold; a skid-steer base
        corrects its heading and its distance along it only."""
        followers = set(mode.followers)
        for n in self.names:
            if not self._mobile[n] or n in followers or np.any(twists[n]):
                self._anchor.pop(n, None)
                self._returning.discard(n)
                continue
            T = est.bases[n]
            pose = np.array([T[0, 3], T[1, 3], yaw_of_mat(T)])
            anchor = self._anchor.get(n)
            if anchor is None or est.raw[n].status != "tracked":
                if anchor is None:
                    self._anchor[n] = pose
                self._returning.discard(n)
                continue
            c, s_ = math.cos(pose[2]), math.sin(pose[2])
            dx, dy = anchor[0] - pose[0], anchor[1] - pose[1]
            ex, ey = c * dx + s_ * dy, -s_ * dx + c * dy  # in the base's heading frame
            ew = math.remainder(anchor[2] - pose[2], math.tau)
            if not self._holonomic[n]:
                ey = 0.0
            dist = math.hypot(ex, ey)
            if n in self._returning:
                if dist < HOLD_STOP_M and abs(ew) < HOLD_STOP_RAD:
                    self._returning.discard(n)
                    continue
            elif dist > HOLD_START_M or abs(ew) > HOLD_START_RAD:
                self._returning.add(n)
            else:
                continue
            v = HOLD_GAIN * np.array([ex, ey])
            speed = float(np.linalg.norm(v))
            if speed > HOLD_MAX_V:
                v *= HOLD_MAX_V / speed
            w = max(-HOLD_MAX_W, min(HOLD_MAX_W, HOLD_GAIN * ew))
            twists[n] = np.array([v[0], v[1], w])

    def _margins(self, name: str) -> tuple[float, float]:
        """The reach margins of ``name``'s arm [m], [rad]: tighter while it holds the object
        with others (or alone, the object pressed against something)."""
        if name in self._holders:
            return REACH_MARGIN_HELD_M, REACH_MARGIN_HELD_RAD
        return REACH_MARGIN_M, REACH_MARGIN_RAD

    def _beyond_margin(self, res: IKResult) -> bool:
        """Whether an arm ends this step further than its reach margins from its target."""
        for n in self.names:
            mp, mr = self._margins(n)
            if res.pos_error.get(n, 0.0) > mp or res.rot_error.get(n, 0.0) > mr:
                return True
        return False

    def _folds_back(self, name: str, moved: np.ndarray | None, held: np.ndarray | None,
                    base_moved: np.ndarray, base_held: np.ndarray) -> bool:
        """Whether ``name``'s arm is stretched (its target further from its shoulder than
        :data:`STRETCHED` of its longest reach) and the command brings the target closer
        than holding would (``base_*``: the base poses the IK planned each on): near full
        stretch the IK needs a few steps to bend the elbow back, and such a command must not
        be held there."""
        if moved is None or held is None:
            return False
        off = self._shoulder_in_base[name]
        d_moved = float(np.linalg.norm(np.asarray(moved)[:3, 3] - base_moved[:3, :3] @ off
                                       - base_moved[:3, 3]))
        d_held = float(np.linalg.norm(np.asarray(held)[:3, 3] - base_held[:3, :3] @ off
                                      - base_held[:3, 3]))
        return d_held > STRETCHED * self._reach[name] and d_moved < d_held - 1e-4

    def _out_of_reach(self, moved: IKResult, held: IKResult,
                      targets: Mapping[str, np.ndarray | None],
                      held_targets: Mapping[str, np.ndarray | None],
                      planned: tuple[Mapping[str, np.ndarray], Mapping[str, np.ndarray]]
                      ) -> str:
        """Why the command (its IK result ``moved``) would take an arm out of its reach
        (``''``: it would not): it leaves the arm further than its margins
        (:data:`REACH_MARGIN_M`, or :data:`REACH_MARGIN_HELD_M` for an arm that holds the
        object with others) from its target, and further than holding still (``held``) would,
        by more than the slack; a command that brings a target back is always taken."""
        for n in self.names:
            if targets.get(n) is None:
                continue
            mp, mr = self._margins(n)
            p, r = moved.pos_error.get(n, 0.0), moved.rot_error.get(n, 0.0)
            p0, r0 = held.pos_error.get(n, 0.0), held.rot_error.get(n, 0.0)
            last = self._last_pos_error.get(n, 0.0)
            if (last <= mp or p <= last + FOLD_BACK_GROWTH_M) and self._folds_back(
                    n, targets.get(n), held_targets.get(n), planned[0][n], planned[1][n]):
                continue  # a stretched arm's target brought closer: the IK catches up (while
                # it does: an arm whose error grows from step to step is held)
            if (p > mp and p > p0 + REACH_SLACK_M) or (r > mr and r > r0 + REACH_SLACK_RAD):
                why = self._why_short(n, moved.q[n],
                                      "beyond its workspace or held back by a collision limit")
                return (f"command held at {n}'s reach: it would leave {n}'s EE "
                        f"{100 * p:.1f} cm / {math.degrees(r):.0f} deg from its target "
                        f"({why}); a command back into reach moves again")
        return self._shifts_shortfall(moved, held, targets, held_targets, planned)

    def _shifts_shortfall(self, moved: IKResult, held: IKResult,
                          targets: Mapping[str, np.ndarray | None],
                          held_targets: Mapping[str, np.ndarray | None],
                          planned: tuple[Mapping[str, np.ndarray], Mapping[str, np.ndarray]]
                          ) -> str:
        """Why the command would move a co-holding arm's shortfall sideways (``''``: it would
        not): an arm short of its target beyond its margin (at its joint limits, say) whose
        error, with the command, changes by more than it shrinks, by more than
        :data:`SHORTFALL_SHIFT_M`. Its hand then moves against the others' through the object
        (the grasps' give and the hands' compliance had taken the error as it was), even
        while its own error shrinks; a command that shrinks the error along itself, or
        brings a stretched arm's target closer to its shoulder, is taken."""
        short = [n for n in sorted(self._holders)
                 if targets.get(n) is not None and held_targets.get(n) is not None
                 and moved.pos_error.get(n, 0.0) > self._margins(n)[0]
                 # a stretched arm's target brought closer: the IK bends it back
                 and not self._folds_back(n, targets.get(n), held_targets.get(n),
                                          planned[0][n], planned[1][n])]
        if not short:
            return ""
        ach_m = self.ik.forward(dict(planned[0]), {n: moved.q[n] for n in short})
        ach_h = self.ik.forward(dict(planned[1]), {n: held.q[n] for n in short})
        for n in short:
            e_m = ach_m[n][:3, 3] - np.asarray(targets[n])[:3, 3]
            e_h = ach_h[n][:3, 3] - np.asarray(held_targets[n])[:3, 3]
            m, h = float(np.linalg.norm(e_m)), float(np.linalg.norm(e_h))
            shift = float(np.linalg.norm(e_m - e_h)) - max(h - m, 0.0)
            if shift > SHORTFALL_SHIFT_M:
                why = self._why_short(n, moved.q[n], "beyond its workspace or held back by a "
                                      "collision limit")
                return (f"command held at {n}'s reach: {n}'s EE is {100 * m:.1f} cm short of "
                        f"its target ({why}) and the command would move that shortfall "
                        f"{100 * shift:.1f} cm sideways, against the other hands; a command "
                        f"that brings it back moves again")
        return ""

    def _out_of_reach_ahead(self, mode: Mode, axes: np.ndarray, est: Estimate,
                            before: Captured, now: IKResult,
                            twists: Mapping[str, np.ndarray]) -> str:
        """Why the command, kept up while the moving bases would take to stop
        (:data:`STOP_TIME_S`), would take an arm out of its reach (``''``: it would not): a
        walking base runs on after its command stops, so it is stopped while there is room.
        The test: the IK for the targets and base poses that far ahead leaves an arm further
        than its margins plus :data:`REACH_AHEAD_EXTRA_M` from its target, and further than
        at the end of this step (``now``). Leaves the IK's configuration as it was."""
        h = max((STOP_TIME_S.get(self._driver[n].fidelity, 0.0)
                 for n, t in twists.items() if np.any(t)), default=0.0)
        if h <= 0.0:
            return ""
        out = couple(mode, axes, h, est.state, before, self.rate_limits)
        planned = {n: advance_by_planar_twist(est.bases[n], np.asarray(tw, dtype=float),
                                              h + self.control_dt) if np.any(tw)
                   else est.bases[n] for n, tw in out.base_twists.items()}
        # the targets where the bases will be (an object carried in a base's frame moves
        # with it)
        st = est.state
        ahead = TeamState._unchecked(planned, dict(st.ee_poses), st.object_pose, st.grasping)
        out = couple(mode, axes, h, ahead, before, self.rate_limits)
        targets: dict[str, np.ndarray | None] = dict(out.ee_targets)
        snap = self.ik.snapshot()
        # the object where it will be too: the IK keeps the arms' links off it
        obj = out.object_target if out.object_target is not None else st.object_pose
        self.ik.set_bases(planned, obj)
        res = self.ik.solve(targets, h, iterations=3)
        self.ik.restore(snap)
        for n in self.names:
            if targets.get(n) is None:
                continue
            mp, mr = self._margins(n)
            p, r = res.pos_error.get(n, 0.0), res.rot_error.get(n, 0.0)
            p0, r0 = now.pos_error.get(n, 0.0), now.rot_error.get(n, 0.0)
            if (p > mp + REACH_AHEAD_EXTRA_M and p > p0 + REACH_SLACK_M) or \
                    (r > mr and r > r0 + REACH_SLACK_RAD):
                return (f"command held at {n}'s reach: kept up for {h:g} s (what the bases "
                        f"take to stop) it would leave {n}'s EE {100 * p:.1f} cm / "
                        f"{math.degrees(r):.0f} deg from its target; a command back into "
                        "reach moves again")
        return ""

    def _alone_axes(self, mode: Mode, axes: np.ndarray, est: Estimate
                    ) -> tuple[np.ndarray, str]:
        """Group 1 drives one robot's arm or base alone: if that robot holds the object with
        others, moving it would pull the grasps apart, so the command is held (zero axes) and
        the note says so."""
        robot = (mode.arms or mode.bases)[0]
        holding = est.state.grasping
        others = sorted(n for n in holding if n != robot)
        if robot not in holding or not others or not np.any(axes):
            return axes, ""
        what = "arm" if mode.arms else "base"
        return np.zeros(6), (
            f"command held: {robot} holds the object with {', '.join(others)}, and moving its "
            f"{what} alone would pull the grasps apart; move the object in a cooperative mode "
            "(groups 2 to 6), or let go first")

    def _grips(self, data: mujoco.MjData, grip: np.ndarray) -> list[GraspEvent]:
        events: list[GraspEvent] = []
        for i, name in enumerate(self.names):
            if grip[i] and not self._grip[i]:
                events.append(self.grasp.close(data, name))
            elif not grip[i] and self._grip[i]:
                ev = self.grasp.open(data, name)
                if ev is not None:
                    events.append(ev)
            elif grip[i] and self.grasp.held_site(data, name) is None:
                # keep trying while the operator holds the button: attach once within reach
                ev = self.grasp.close(data, name)
                if ev.kind == "attached":
                    events.append(ev)
        self._grip = grip.copy()
        return events

    def _hold_lagging(self, model: mujoco.MjModel, data: mujoco.MjData, est: Estimate) -> str:
        """If an arm that holds the object with others (or alone, the object pressed against
        something: the floor, a stand, a robot's body) is more than
        :data:`FOLLOW_LIMIT_RAD` behind the joint targets planned for it (at the end of the
        period its servo had to reach them) with a motor at its torque limit, the command is
        held for this step and the IK is planned again from the measured joints: a command
        kept up while an arm cannot follow would move the other arms and the bases on without
        it and pull the grasps apart. Returns the note (``''``: no arm lags so)."""
        if self._planned_q is None or not self._holders:
            return ""
        lagging: dict[str, tuple[float, list[str]]] = {}
        for n in sorted(self._holders):
            q = self._planned_q.get(n)
            if q is None:
                continue
            e = float(np.max(np.abs(data.qpos[self._arm_qadr[n]] - q)))
            if e <= FOLLOW_LIMIT_RAD:
                continue
            act = self._arm_act[n]
            sat = (model.actuator_forcelimited[act].astype(bool)
                   & (np.abs(data.actuator_force[act])
                      >= 0.98 * np.abs(model.actuator_forcerange[act, 1])))
            if sat.any():
                lagging[n] = (e, [j for j, hit in zip(self._arm_ranges[n][2], sat.tolist())
                                  if hit])
        if not lagging:
            return ""
        # how far each such EE is from where its planned joints put it: an arm pushed about by
        # the others through the object (a swaying trunk, two wrist joints turning against
        # each other about one axis) lags in its joints but hardly at its EE; the grasps'
        # give takes that
        planned = self.ik.forward(est.bases, self._planned_q)
        worst, miss = "", FOLLOW_LIMIT_M
        for n in lagging:
            d = float(np.linalg.norm(planned[n][:3, 3] - est.state.ee_poses[n][:3, 3]))
            if d > miss:
                worst, miss = n, d
        if not worst:
            return ""
        lag, pinned = lagging[worst]
        why = f"motors at their torque limits: {', '.join(pinned)}"
        self.ik.sync(model, data)
        return (f"command held: {worst}'s arm is {math.degrees(lag):.0f} deg behind its "
                f"joint targets, its EE {1000 * miss:.0f} mm from where they put it ({why}); "
                f"it is planned again from where it is, and the command comes back over "
                f"{FOLLOW_RECOVER_S:g} s")

    def _comply_step(self) -> None:
        """Move each holding arm's compliance offset by this step's mean load at its wrist
        beyond its share of the object's weight, from :data:`COMPLY_N` on."""
        n, sums = self._strain_n, self._strain_sum
        self._strain_sum, self._strain_n = {}, 0
        if not n or self._captured is None or not self._captured.grasping:
            self._comply, self._strain_filt = {}, {}
            return
        for name in [k for k in self._strain_filt if k not in sums]:
            del self._strain_filt[name]
        a = self.control_dt / (COMPLY_FILTER_S + self.control_dt)
        filt = self._strain_filt
        for name, f_sum in sums.items():
            prev = filt.get(name)
            f = filt[name] = a * f_sum / n if prev is None else prev + a * (f_sum / n - prev)
            mag = float(np.linalg.norm(f))
            if mag <= COMPLY_N:
                continue
            off = self._comply.get(name, np.zeros(3)) \
                - (COMPLY_GAIN * self.control_dt * (mag - COMPLY_N) / mag) * f
            size = float(np.linalg.norm(off))
            if size > COMPLY_MAX_M:
                off *= COMPLY_MAX_M / size
            self._comply[name] = off

    def _enter(self, model: mujoco.MjModel, data: mujoco.MjData, mode_id: int,
               est: Estimate) -> str:
        """Enter ``mode_id`` if it changed (or the grasps did): capture what it holds fixed.
        Returns why it is refused (``''``: it is not)."""
        if mode_id != self.mode_id or self._captured is None \
                or self._captured.grasping != est.state.grasping:
            self.mode_id = int(mode_id)
            self._captured = None
            self._formation = {}
            self._comply = {}
            self.ik.sync(model, data)
        if self._captured is None:
            try:
                self._captured = capture(self.mode, est.state)
            except CoopManipError as exc:
                return str(exc)
        return ""

    def _fenced_axes(self, mode: Mode, axes: np.ndarray, est: Estimate
                     ) -> tuple[np.ndarray, str]:
        """The base axes scaled so that no driven base (the leader, and its followers' feed-
        forward) heads out of the capture volume faster than it can stop at the fence margin;
        the note that says so (``''``: unchanged)."""
        assert self.fence is not None and self._captured is not None
        (xl, xh), (yl, yh), _ = self.fence[0]
        margin = self.fence[1]
        lim = self.rate_limits
        vx, vy, w = lim.base_twist(np.asarray(axes, dtype=float)).tolist()
        if vx == 0.0 and vy == 0.0 and w == 0.0:
            return axes, ""
        lead = mode.bases[0]
        T_l = est.state.base_poses[lead]
        c, s = T_l[0, 0], T_l[1, 0]
        v_lead = np.array([c * vx - s * vy, s * vx + c * vy])
        p_lead = T_l[:2, 3]
        scale, why = 1.0, ""
        for name in (lead, *mode.followers):
            p = est.state.base_poses[name][:2, 3]
            r = p - p_lead
            v = v_lead + w * np.array([-r[1], r[0]])  # a follower moves rigidly with the leader
            for k, (lo, hi) in enumerate(((xl, xh), (yl, yh))):
                if v[k] > 1e-9:
                    room = hi - margin - p[k]
                elif v[k] < -1e-9:
                    room = p[k] - (lo + margin)
                else:
                    continue
                allowed = max(room, 0.0) / FENCE_HORIZON_S
                if abs(v[k]) > allowed and allowed / abs(v[k]) < scale:
                    scale = allowed / abs(v[k])
                    edge = hi if v[k] > 0 else lo
                    why = (f"{name} is {abs(edge - p[k]):.2f} m from the capture volume's "
                           f"{'xy'[k]} = {edge:+.2f} m edge")
        if scale >= 1.0:
            return axes, ""
        return _scale_base_axes(axes, scale), (
            f"base command scaled to {math.floor(100 * scale)}% at the tracking fence: {why}; "
            f"bases stop {margin:.2f} m inside it (Limits.fence_margin)")

    def _feasible_formation_axes(self, mode: Mode, axes: np.ndarray) -> tuple[np.ndarray, str]:
        """Groups 5 and 6: the leader's axes scaled so that every follower's feed-forward twist
        is within the bases' rate limits (a follower at distance r from the leader must move
        sideways at r times the turn rate; a skid-steer follower not at all), and the note
        that says so; the axes unchanged (and ``''``) when the command is feasible as sent.

        All three axes are scaled together, so the team keeps the path the stick asks for and
        goes as fast as its slowest member can follow."""
        assert self._captured is not None
        lim = self.rate_limits
        lead_twist = lim.base_twist(np.asarray(axes, dtype=float))
        vx, vy, w = lead_twist.tolist()
        if vx == 0.0 and vy == 0.0 and w == 0.0:
            return axes, ""
        scale, why = 1.0, ""
        rel = self._captured.relative_bases
        for f in mode.followers:
            need = follower_twist(lead_twist, rel[f]).tolist()
            holo = self._holonomic[f]
            caps = (lim.base_vx,
                    FEEDFORWARD_SHARE * lim.base_vy if holo else SKID_LATERAL_SLACK,
                    lim.base_yaw_rate)
            for k, (v, cap) in enumerate(zip(need, caps)):
                if abs(v) > cap + 1e-12 and abs(v) > 1e-9:
                    k_scale = cap / abs(v)
                    if k_scale < scale:
                        scale = k_scale
                        unit = "rad/s" if k == 2 else "m/s"
                        what = ("forward", "sideways", "turning")[k]
                        why = (f"{f} would need {abs(v):.2f} {unit} {what}, over its limit "
                               f"{cap:.2f} {unit}" + ("" if holo or k != 1 else
                                                      " (a skid-steer base)"))
        if scale >= 1.0:
            return axes, ""
        return _scale_base_axes(axes, scale), (
            f"formation command scaled to {math.floor(100 * scale)}%: {why}; the team moves as "
            "fast as its slowest member can follow")

    def _formations(self, follower_targets: Mapping[str, np.ndarray], est: Estimate,
                    twists: dict[str, np.ndarray]) -> dict[str, tuple[float, float]]:
        """Closed-loop follower twists (written into ``twists``); their measured errors."""
        errors: dict[str, tuple[float, float]] = {}
        for f, desired in follower_targets.items():
            ctrl = self._formation.get(f)
            if ctrl is None:
                gains = self.formation_gains
                if not self._holonomic[f]:
                    gains = dataclasses.replace(gains, holonomic=False)
                ctrl = self._formation[f] = FormationController(gains)
            T_f = est.state.base_poses[f]
            status = est.raw[f].status
            res = ctrl.track(np.asarray(desired, dtype=float),
                             np.array([T_f[0, 3], T_f[1, 3], yaw_of_mat(T_f)]), twists[f],
                             self.control_dt, status)
            twists[f] = res.twist
            errors[f] = (res.pos_error_m, res.yaw_error_rad)
        return errors

    def _set_holding(self, data: mujoco.MjData) -> None:
        holding = dict(zip(self.names, self.grasp.grasped(data).tolist()))
        self.ik.set_holding(holding)
        self.servo.set_holding(holding)

    def _planned_bases(self, est: Estimate, twists: Mapping[str, np.ndarray]
                       ) -> dict[str, np.ndarray]:
        """Where the bases will be at the end of this control period (making up the
        tracker's latency too), moved by their twists."""
        planned = {}
        for n in self.names:
            tw = twists[n]
            if not np.any(tw):
                planned[n] = est.bases[n]
                continue
            e = est.raw[n]
            # a tracked pose is the measurement of age_s ago; a bridged one is predicted to now
            age = e.age_s if e.status == "tracked" else 0.0
            planned[n] = advance_by_planar_twist(est.bases[n], tw,
                                                self.control_dt + min(age, MAX_LEAD_S))
        return planned

    def _plan_arms(self, est: Estimate, twists: dict[str, np.ndarray],
                   targets: dict[str, np.ndarray | None]) -> IKResult:
        """IK for where the bases will be at the end of this control period (and making up the
        tracker's latency): joint targets held over a period in which the base moves would drag
        the EEs along with it and load the grasps. The caller gives the servo the result."""
        planned = self._planned_bases(est, twists)
        # the object where the coupling puts it by then (the IK keeps the arms' links off it)
        obj = self._object_target if self._object_target is not None else est.state.object_pose
        self.ik.set_bases(planned, obj)
        if self._comply:
            targets = dict(targets)
            for n, off in self._comply.items():
                T = targets.get(n)
                if T is not None:
                    T = np.array(T, dtype=float)
                    T[:3, 3] += off
                    targets[n] = T
        return self.ik.solve(targets, self.control_dt)

    def _unreached_notes(self, res: IKResult) -> list[str]:
        notes = []
        for n, err in res.pos_error.items():
            rot = res.rot_error.get(n, 0.0)
            if err > UNREACHED_M or rot > UNREACHED_RAD:
                notes.append(self._unreached_note(n, err, rot, res.q[n]))
        return notes

    def _why_short(self, name: str, q: np.ndarray, otherwise: str) -> str:
        """Why ``name``'s arm at joint angles ``q`` falls short of its target: the joints at
        their limits, if any, else ``otherwise``."""
        lo, hi, joints = self._arm_ranges[name]
        pinned = [j for j, v, a, b in zip(joints, np.asarray(q).tolist(), lo, hi)
                  if v <= a + 0.01 or v >= b - 0.01]
        return f"joints at their limits: {', '.join(pinned)}" if pinned else otherwise

    def _unreached_note(self, name: str, err: float, rot: float, q: np.ndarray) -> str:
        """Why an arm does not reach its target: the joints at their limits, if any."""
        why = self._why_short(name, q, "out of its reach or held back by a collision limit")
        return (f"{name}: EE target not reached by {100 * err:.1f} cm / {math.degrees(rot):.0f} "
                f"deg ({why}); the arm holds the closest pose it can")

    def _drive(self, twists: dict[str, np.ndarray]) -> list[str]:
        """Give each driver its twist and the localiser the same twist as odometry."""
        notes = []
        for drv in self.drivers:
            drv.set_twist(twists[drv.robot])
            if drv.note:
                notes.append(drv.note)
            if drv.fidelity != "fixed":
                # dead reckoning on the commanded twist bridges a tracking loss: a walking
                # trunk sways, and a twist fitted to its last samples would extrapolate the sway
                vx, vy, wz = drv.twist.tolist()
                self.localiser.set_odometry(self._base_bodies[drv.robot],
                                            np.array([vx, vy, 0.0, 0.0, 0.0, wz]))
        return notes

    # ------------------------------------------------------------------ physics rate

    def before_substep(self, data: mujoco.MjData) -> None:
        """Write the arm servos' and base drivers' set-points for the next physics step."""
        self.servo.apply(data, self._timestep)
        for drv in self.drivers:
            drv.apply(data)

    def after_substep(self, data: mujoco.MjData, k: int, n_sub: int) -> None:
        """After physics step ``k`` of ``n_sub`` in this control step: tracker frames, and the
        grasp wrenches every :data:`FORCE_SAMPLE_EVERY` steps and at the last one."""
        if k == 0:
            self._internal_max = 0.0
            self._slips = []
        self.localiser.update(data)
        if (k + 1) % FORCE_SAMPLE_EVERY == 0 or k == n_sub - 1:
            w = self.grasp.wrenches(data)
            self._internal_max = max(self._internal_max, self.grasp.internal_force(w))
            if w:
                # each hand's force beyond its share of carrying the object's weight
                share = self._object_weight / len(w)
                for r, x in w.items():
                    f = x.force - share
                    acc = self._strain_sum.get(r)
                    self._strain_sum[r] = f if acc is None else acc + f
                self._strain_n += 1
            self._slips += self.grasp.check_slip(data, w, FORCE_SAMPLE_EVERY * self._timestep)

    # ------------------------------------------------------------------ after the step

    def status(self, data: mujoco.MjData, tracking: str) -> TeamStatus:
        """What the step did to the team, for the task to judge (``tracking``: the worst
        status of the end-of-step estimate)."""
        return TeamStatus(
            fallen=tuple(drv.robot for drv in self.drivers if drv.is_fallen(data)),
            object_height=float(data.xpos[self._object_id][2]),
            tracking=tracking,
            mobile=any(drv.fidelity != "fixed" for drv in self.drivers),
            slips=tuple(self._slips),
            finite=bool(np.all(np.isfinite(data.qpos))),
            internal_force=self._internal_max,
            in_hand=self.grasp.in_hand_motion(data), grasp=self.grasp.config.kind)
