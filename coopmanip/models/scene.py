"""Scene builder: :class:`SceneConfig` -> ``mujoco.MjSpec`` -> ``mujoco.MjModel``.

Each robot is a base part carrying an arm part. The arm is attached at the base's ``arm_mount``
site with the prefix ``arm/``, and the robot at a world frame with the robot's prefix, so the
names in a compiled scene are ``r1/trunk``, ``r1/FR_hip``, ``r1/arm/shoulder``, ``r1/arm/tcp``.
The shared object is the body ``object`` with grasp sites ``object/grasp_0`` ...; one weld
equality ``grasp/<robot>/<k>`` per (robot EE, grasp site) pair is declared (hand body to object
body, its relative pose putting the EE site on the grasp site), inactive unless the scene starts
grasped; :mod:`coopmanip.controllers.grasp` switches them at run time. The keyframe ``start``
holds the initial state (reset with :func:`reset_to_start`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.geometry import (
    mat_to_quat,
    quat_conj,
    quat_from_axis_angle,
    quat_from_yaw,
    quat_mul,
    quat_to_mat,
    wrap_angle,
)
from coopmanip.models.config import (
    PRESETS,
    CustomRobot,
    ObjectConfig,
    RobotConfig,
    SceneConfig,
    TerrainConfig,
    scene_preset,
)
from coopmanip.models.robots import arm_spec, base_spec

ARM_PREFIX = "arm/"
OBJECT_BODY = "object"
#: the goal stand's body (:attr:`ObjectConfig.goal_stand`)
GOAL_STAND_BODY = "goal_stand"
START_KEY = "start"
# clearance between the object's underside and the stand's top at build time [m]
_STAND_GAP = 0.0005
#: grasp welds: time constant [s] and damping ratio. A weld stands for fingers with padded
#: tips holding the object, and gives like such a hold: on ``fixed-pair`` a hand gives 0.36 mm
#: under 10 N (28 N/mm; MuJoCo's constraint stiffness scales with the inertia the weld moves
#: and with 1 / time constant squared; ``tests/test_grasp.py`` measures it). A weld of 0.01 s,
#: 4 times stiffer, turned every millimetre by which two arms disagree (a base lagging its
#: command, a trunk swaying) into 40 N or more of internal force; a softer one lets the EEs
#: wander further from their targets when a rotation of the held object reverses.
WELD_SOLREF = (0.02, 1.0)
#: ``data.userdata`` entries per robot for its contact grasp's state
GRASP_USERDATA = 8


@dataclass(frozen=True)
class RobotLayout:
    """The names of one robot's elements in a compiled scene (all prefixed).

    Attributes:
        name: the robot's name (its prefix without the slash).
        kind: ``'legged'``, ``'skid_steer'``, ``'omni'`` or ``'fixed'``.
        planar: whether the base moves on planar joints (``omni``, or ``legged`` at ``ideal``
            fidelity) rather than a free joint or not at all.
        base_body: the base's root body.
        mount_site: the site the arm is attached at.
        ee_site: the arm's tool-centre-point site.
        arm_joints / arm_actuators: the arm's joints and their position actuators.
        arm_home: home arm joint positions [rad].
        gripper_actuator: the gripper's position actuator, or ``None``.
        finger_joints: the gripper's finger joints.
        gripper_closed: the end of the gripper actuator's control range that closes it
            (``'high'`` or ``'low'``); the other end opens it. Our arms: 0 open, 1 closed.
        leg_joints / leg_actuators: legged bases at ``gait`` fidelity; else empty.
        leg_home: standing leg joint positions [rad].
        feet: foot geoms of a legged base.
        base_joints / base_actuators: planar ``x``, ``y``, ``yaw`` joints and velocity
            actuators (``planar`` bases), or the wheel joints and actuators (skid-steer).
        height: the base body's height above the floor at rest [m].
    """

    name: str
    kind: str
    planar: bool
    base_body: str
    mount_site: str
    ee_site: str
    arm_joints: tuple[str, ...]
    arm_actuators: tuple[str, ...]
    arm_home: tuple[float, ...]
    gripper_actuator: str | None
    finger_joints: tuple[str, ...]
    leg_joints: tuple[str, ...]
    leg_actuators: tuple[str, ...]
    leg_home: tuple[float, ...]
    feet: tuple[str, ...]
    base_joints: tuple[str, ...]
    base_actuators: tuple[str, ...]
    height: float
    gripper_closed: str = "high"

    @property
    def prefix(self) -> str:
        return f"{self.name}/"

    @property
    def mobile(self) -> bool:
        return self.kind != "fixed"


@dataclass(frozen=True)
class SceneLayout:
    """Names of everything in a compiled scene; derived from the config alone.

    Attributes:
        robots: one :class:`RobotLayout` per robot, in config order.
        object_body: the shared object's body.
        object_joint: its free joint.
        grasp_sites: one grasp site per robot, in robot order (robot i grasps site i).
        welds: ``welds[i][k]`` is the weld equality between robot i's EE and grasp site k.
        stand_body: the stand's body, or ``None`` when the scene starts grasped.
        camera: a world camera that frames the whole team.
    """

    robots: tuple[RobotLayout, ...]
    object_body: str
    object_joint: str
    grasp_sites: tuple[str, ...]
    welds: tuple[tuple[str, ...], ...]
    stand_body: str | None
    camera: str = "team"

    def robot(self, name: str) -> RobotLayout:
        for r in self.robots:
            if r.name == name:
                return r
        raise UnknownNameError("robot", name, [r.name for r in self.robots])


def _resolve(cfg: SceneConfig | str) -> SceneConfig:
    if isinstance(cfg, str):
        return scene_preset(cfg)
    if not isinstance(cfg, SceneConfig):
        raise ConfigError(
            f"expected a SceneConfig or a preset name ({', '.join(PRESETS)}), got "
            f"{type(cfg).__name__}"
        )
    return cfg


def _robot_layout(r: RobotConfig, fidelity: str) -> RobotLayout:
    p = f"{r.name}/"
    ap = p + ARM_PREFIX
    if r.custom is not None:
        c = r.custom
        ideal_legs = c.kind == "legged" and fidelity == "ideal"
        planar = c.kind == "omni" or ideal_legs
        base = custom_base_spec(c) if c.kind == "legged" else None
        legs = () if base is None or ideal_legs else base.joints
        cp = p + c.arm_prefix
        return RobotLayout(
            name=r.name,
            kind=c.kind,
            planar=planar,
            base_body=p + c.base_body,
            mount_site=p + base.mount_site if base is not None else "",
            ee_site=cp + c.ee_site,
            arm_joints=tuple(cp + j for j in c.arm_joints),
            arm_actuators=tuple(cp + c.actuator_of(j) for j in c.arm_joints),
            arm_home=custom_arm_home(c),
            gripper_actuator=(cp + c.gripper_actuator) if c.gripper_actuator else None,
            finger_joints=tuple(cp + j for j in c.finger_joints),
            leg_joints=tuple(p + j for j in legs),
            leg_actuators=tuple(p + c.actuator_of(j) for j in legs),
            leg_home=base.home if base is not None and legs else (),
            feet=tuple(p + f for f in base.feet) if base is not None and legs else (),
            # planar joints are added to a legged robot at ideal fidelity (a user's omni base
            # has none added: no driver moves it)
            base_joints=tuple(p + j for j in ("x", "y", "yaw")) if ideal_legs else (),
            base_actuators=tuple(p + j for j in ("x", "y", "yaw")) if ideal_legs else (),
            height=base.height if base is not None else c.height,
            gripper_closed=c.gripper_closed,
        )
    b = base_spec(r.base)
    a = arm_spec(r.arm)
    ideal_legs = b.kind == "legged" and fidelity == "ideal"
    planar = b.kind == "omni" or ideal_legs
    if b.kind == "legged" and not ideal_legs:
        legs = tuple(p + j for j in b.joints)
        leg_home = b.home
    else:
        legs, leg_home = (), ()
    if planar:
        base_joints = tuple(p + j for j in ("x", "y", "yaw"))
    elif b.kind == "skid_steer":
        base_joints = tuple(p + j for j in b.joints)
    else:
        base_joints = ()
    return RobotLayout(
        name=r.name,
        kind=b.kind,
        planar=planar,
        base_body=p + b.root_body,
        mount_site=p + b.mount_site,
        ee_site=ap + a.ee_site,
        arm_joints=tuple(ap + j for j in a.joints),
        arm_actuators=tuple(ap + j for j in a.joints),
        arm_home=a.home,
        gripper_actuator=ap + a.gripper_actuator,
        finger_joints=tuple(ap + j for j in a.finger_joints),
        leg_joints=legs,
        leg_actuators=legs,
        leg_home=leg_home,
        feet=tuple(p + f for f in b.feet) if not ideal_legs else (),
        base_joints=base_joints,
        base_actuators=base_joints,
        height=b.height,
    )


def scene_layout(cfg: SceneConfig | str) -> SceneLayout:
    """The names of every element coopmanip uses in the scene ``cfg`` builds."""
    cfg = _resolve(cfg)
    robots = tuple(_robot_layout(r, cfg.base_fidelity) for r in cfg.robots)
    n = len(robots)
    sites = tuple(f"{OBJECT_BODY}/grasp_{k}" for k in range(n))
    welds = tuple(tuple(f"grasp/{r.name}/{k}" for k in range(n)) for r in robots)
    return SceneLayout(
        robots=robots,
        object_body=OBJECT_BODY,
        object_joint=f"{OBJECT_BODY}/root",
        grasp_sites=sites,
        welds=welds,
        stand_body="stand" if cfg.start == "free" else None,
    )


# ----------------------------------------------------------------------------- robots


def _load(path: str | Path) -> mujoco.MjSpec:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"MJCF file {str(path)!r} does not exist")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with the parser's message
        raise ConfigError(f"cannot load MJCF file {str(path)!r}: {exc}") from exc


def _find_body(spec: mujoco.MjSpec, name: str, what: str) -> mujoco.MjsBody:
    body = spec.body(name)
    if body is None:
        raise UnknownNameError(f"{what} body", name, [b.name for b in spec.bodies if b.name])
    return body


#: the site added at a one-file legged robot's arm root when it names no ``mount_site``
ADDED_MOUNT_SITE = "coopmanip_arm_mount"
#: the site the IMU sensors added to a legged robot without ``imu_gyro``/``imu_acc`` sit on
ADDED_IMU_SITE = "coopmanip_imu"


#: the physics options a robot's file may set and a scene keeps its own of
_OPTIONS = ("timestep", "impratio", "cone", "integrator", "solver", "iterations", "tolerance",
            "ls_iterations", "ls_tolerance", "noslip_iterations", "noslip_tolerance", "jacobian",
            "gravity", "wind", "magnetic", "density", "viscosity", "o_margin", "o_solref",
            "o_solimp", "o_friction", "disableflags", "enableflags", "ccd_iterations",
            "ccd_tolerance")


def match_options(parent: mujoco.MjSpec, child: mujoco.MjSpec) -> None:
    """Give ``child`` the physics options of ``parent`` it is attached to: a file's own
    ``<option>`` (Menagerie's set ``impratio`` and ``cone``) gives way to the scene's, without
    MuJoCo's attach-conflict warning."""
    for name in _OPTIONS:
        if hasattr(parent.option, name):
            try:
                setattr(child.option, name, getattr(parent.option, name))
            except (TypeError, ValueError):  # a field this MuJoCo spells otherwise
                pass


def _first_body(spec: mujoco.MjSpec) -> mujoco.MjsBody:
    body = spec.worldbody.first_body()
    if body is None:
        raise ConfigError("the MJCF file has no body in its worldbody")
    return body


def _custom_parts(c: CustomRobot) -> mujoco.MjSpec:
    """The robot's spec as the user's files give it: the base file, with the arm file's root
    body attached at ``mount_site`` (prefix ``arm/``) when ``arm_path`` is set. Keyframes are
    dropped (the homes are read from them first, :func:`_custom_model`)."""
    spec = _load(c.path)
    if c.arm_path is not None:
        arm = _load(c.arm_path)
        for key in list(arm.keys):
            arm.delete(key)
        arm.nkey = 0  # (a file written by MjSpec.to_xml reserves its keys' count)
        mount = spec.site(c.mount_site)
        if mount is None:
            raise UnknownNameError(f"mount site in {str(c.path)!r}", c.mount_site,
                                   [st.name for st in spec.sites if st.name])
        root = (_find_body(arm, c.arm_root, "arm root") if c.arm_root
                else _first_body(arm))
        match_options(spec, arm)
        mount.attach_body(root, c.arm_prefix, "")
    for key in list(spec.keys):
        spec.delete(key)
    spec.nkey = 0
    return spec


def _mtimes(c: CustomRobot) -> tuple[int, ...]:
    """When the robot's files last changed (a cache key: an edited file is read again)."""
    out = []
    for path in (c.path, c.arm_path):
        try:
            out.append(Path(path).stat().st_mtime_ns if path is not None else 0)
        except OSError:
            out.append(-1)
    return tuple(out)


def _custom_model(c: CustomRobot) -> tuple[mujoco.MjModel, dict[str, float]]:
    """The robot alone, compiled, and the joint positions of its files' ``home`` keyframes
    (base file and arm file), by unprefixed joint name (arm joints with the arm's prefix)."""
    return _custom_model_of(c, _mtimes(c))


@functools.lru_cache(maxsize=64)
def _custom_model_of(c: CustomRobot, mtimes: tuple[int, ...]
                     ) -> tuple[mujoco.MjModel, dict[str, float]]:
    homes: dict[str, float] = {}
    for path, prefix in ((c.path, ""), (c.arm_path, c.arm_prefix)):
        if path is None:
            continue
        m = _load(path).compile()
        k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
        if k < 0:
            continue
        for j in range(m.njnt):
            if int(m.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE),
                                      int(mujoco.mjtJoint.mjJNT_SLIDE)):
                homes[prefix + m.joint(j).name] = float(m.key_qpos[k, m.jnt_qposadr[j]])
    return _custom_parts(c).compile(), homes


def custom_arm_home(c: CustomRobot) -> tuple[float, ...]:
    """A custom robot's arm home [rad]: ``home``, else the arm's file's keyframe ``home``,
    else zeros."""
    if c.home:
        return tuple(float(v) for v in c.home)
    homes = _custom_model(c)[1]
    return tuple(homes.get(c.arm_prefix + j, 0.0) for j in c.arm_joints)


def _geom_bottom(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> float:
    """The height of geom ``g``'s lowest point (spheres, capsules, cylinders and boxes exactly;
    other shapes: the centre less the bounding radius)."""
    t, size = int(model.geom_type[g]), model.geom_size[g]
    zrow = np.abs(data.geom_xmat[g].reshape(3, 3)[2])  # |z| of the geom's axes
    z = float(data.geom_xpos[g, 2])
    if t == int(mujoco.mjtGeom.mjGEOM_SPHERE):
        return z - float(size[0])
    if t == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
        return z - float(zrow[2] * size[1] + size[0])
    if t == int(mujoco.mjtGeom.mjGEOM_CYLINDER):
        return z - float(zrow[2] * size[1] + size[0] * math.sqrt(max(0.0, 1 - zrow[2] ** 2)))
    if t == int(mujoco.mjtGeom.mjGEOM_BOX):
        return z - float(zrow @ size)
    return z - float(model.geom_rbound[g])


def subtree_geoms(model: mujoco.MjModel, root: int) -> list[int]:
    """The colliding geoms (contype or conaffinity set) of body ``root`` and its subtree."""
    out = []
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        while b not in (0, root):
            b = int(model.body_parentid[b])
        if b == root and model.geom_contype[g] | model.geom_conaffinity[g]:
            out.append(g)
    return out


def arm_root_body(model: mujoco.MjModel, base: int, first_arm_joint: str) -> int:
    """The arm's root body: the child of body ``base`` that carries the joint
    ``first_arm_joint`` (-1: no such child, the arm is not on that base)."""
    b = int(model.jnt_bodyid[model.joint(first_arm_joint).id])
    while b > 0 and int(model.body_parentid[b]) != base:
        b = int(model.body_parentid[b])
    return b if b > 0 else -1


def _lowest_geom(model: mujoco.MjModel, data: mujoco.MjData, body: int) -> tuple[int, float]:
    """The colliding geom of ``body`` and its subtree that reaches lowest: its id and the
    height of its lowest point."""
    best, low = -1, math.inf
    for g in subtree_geoms(model, body):
        z = _geom_bottom(model, data, g)
        if z < low:
            best, low = g, z
    return best, low


def custom_base_spec(c: CustomRobot):  # noqa: ANN201 - a robots.BaseSpec
    """The base part a legged :class:`CustomRobot` stands for, read from its model: its leg
    joints, their motors and standing pose (``leg_home``, else the file's keyframe ``home``),
    its feet (``feet``, else the lowest geom of each calf at that pose), its standing height
    (``height``, else the trunk's height over the feet's lowest points) and its mount site.

    Raises:
        ConfigError: a name is missing, or the legs have no standing pose.
    """
    return _custom_base_spec_of(c, _mtimes(c))


@functools.lru_cache(maxsize=64)
def _custom_base_spec_of(c: CustomRobot, mtimes: tuple[int, ...]):  # noqa: ANN202
    from coopmanip.models.robots import BaseSpec

    model, homes = _custom_model(c)
    names = {model.joint(j).name for j in range(model.njnt)}
    for j in c.leg_joints:
        if j not in names:
            raise UnknownNameError("leg joint", j, sorted(n for n in names if n))
    if c.leg_home:
        leg_home = tuple(float(v) for v in c.leg_home)
    elif all(j in homes for j in c.leg_joints):
        leg_home = tuple(homes[j] for j in c.leg_joints)
    else:
        raise ConfigError(f"legged CustomRobot {str(c.path)!r} needs leg_home (its legs' "
                          "standing joint positions), or a keyframe 'home' in its file")
    data = mujoco.MjData(model)
    for j, q in zip(c.leg_joints, leg_home):
        data.qpos[model.joint(j).qposadr[0]] = q
    mujoco.mj_kinematics(model, data)
    trunk = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, c.base_body)
    if trunk < 0:
        raise UnknownNameError("base body", c.base_body,
                               [model.body(b).name for b in range(1, model.nbody)])
    feet, lows = [], []
    for leg in range(4):
        calf = int(model.joint(c.leg_joints[3 * leg + 2]).bodyid[0])
        if c.feet:
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, c.feet[leg])
            if g < 0:
                raise UnknownNameError("foot geom", c.feet[leg],
                                       [model.geom(k).name for k in range(model.ngeom)
                                        if model.geom(k).name])
            low = _geom_bottom(model, data, g)
        else:
            g, low = _lowest_geom(model, data, calf)
            if g < 0 or not model.geom(g).name:
                raise ConfigError(
                    f"legged CustomRobot {str(c.path)!r}: the calf of leg {leg} "
                    f"({c.leg_joints[3 * leg + 2]!r}) has no named colliding geom to take as "
                    "its foot; name the feet (CustomRobot.feet)")
        feet.append(model.geom(g).name)
        lows.append(low)
    height = c.height if c.height > 0 else float(data.xpos[trunk, 2] - min(lows))
    mount = c.mount_site or ADDED_MOUNT_SITE
    mass = float(model.body_subtreemass[trunk])
    if c.arm_joints and c.arm_prefix + c.arm_joints[0] in names:  # the bare base's mass
        arm = arm_root_body(model, trunk, c.arm_prefix + c.arm_joints[0])
        if arm > 0:
            mass -= float(model.body_subtreemass[arm])
    return BaseSpec(name=f"custom:{Path(c.path).stem}", kind="legged", asset=str(c.path),
                    root_body=c.base_body, mount_site=mount, joints=tuple(c.leg_joints),
                    home=leg_home, height=height, mass_range=(mass, mass),
                    source=f"bring-your-own ({c.path})", feet=tuple(feet),
                    actuators=tuple(c.actuator_of(j) for j in c.leg_joints))


def bake_joint(body: mujoco.MjsBody, joint: mujoco.MjsJoint, q: float) -> None:
    """Fold a hinge's angle [rad] or a slide's travel [m] into its body's frame (the joint
    itself is left for the caller to drop)."""
    if joint.type == mujoco.mjtJoint.mjJNT_SLIDE:
        axis = np.asarray(joint.axis, dtype=float)
        axis /= np.linalg.norm(axis)
        shift = np.zeros(3)
        q_body = np.asarray(body.quat, dtype=float)
        mujoco.mju_rotVecQuat(shift, axis * q, q_body / np.linalg.norm(q_body))
        body.pos = np.asarray(body.pos, dtype=float) + shift
    else:
        _bake_joint_angle(body, joint, q)


def _bake_joint_angle(body: mujoco.MjsBody, joint: mujoco.MjsJoint, angle: float) -> None:
    """Fold a hinge's angle into its body's frame, about the joint anchor, then drop the joint."""
    axis = np.asarray(joint.axis, dtype=float)
    axis /= np.linalg.norm(axis)
    q_rot = quat_from_axis_angle(axis, angle)
    q_body = np.asarray(body.quat, dtype=float)
    q_new = quat_mul(q_body, q_rot)
    # the anchor stays fixed: pos' = pos + R_body (anchor - R_rot anchor)
    anchor = np.asarray(joint.pos, dtype=float)
    rot_anchor = np.zeros(3)
    mujoco.mju_rotVecQuat(rot_anchor, anchor, q_rot)
    shift = np.zeros(3)
    mujoco.mju_rotVecQuat(shift, anchor - rot_anchor, q_body)
    body.pos = np.asarray(body.pos, dtype=float) + shift
    body.quat = q_new


def _make_planar(spec: mujoco.MjSpec, root: mujoco.MjsBody, r: RobotConfig, height: float,
                 kv: tuple[float, float, float], frc: tuple[float, float, float]) -> None:
    """Give ``root`` world-aligned planar joints x, y, yaw whose qpos is the world pose.

    The body is placed at its initial world pose and each joint's ``ref`` equals that pose, so
    qpos0 puts the robot where the config says and the joint values read as world x, y, yaw.
    """
    x0, y0 = (float(v) for v in r.pos)
    yaw0 = wrap_angle(float(r.yaw))
    root.pos = [x0, y0, height]
    root.quat = quat_from_yaw(yaw0)
    c, s = math.cos(yaw0), math.sin(yaw0)
    existing = {j.name: j for j in root.joints}
    for jname, jtype, axis, ref in (
        ("x", mujoco.mjtJoint.mjJNT_SLIDE, [c, -s, 0.0], x0),
        ("y", mujoco.mjtJoint.mjJNT_SLIDE, [s, c, 0.0], y0),
        ("yaw", mujoco.mjtJoint.mjJNT_HINGE, [0.0, 0.0, 1.0], yaw0),
    ):
        joint = existing.get(jname) or root.add_joint(name=jname)
        joint.type = jtype
        joint.axis = axis  # world axes expressed in the yawed body frame
        # hinge angles in a spec follow its compiler's unit (MJCF defaults to degrees)
        degrees = jtype == mujoco.mjtJoint.mjJNT_HINGE and spec.compiler.degree
        joint.ref = math.degrees(ref) if degrees else ref
        joint.pos = [0.0, 0.0, 0.0]
    acts = {a.name for a in spec.actuators}
    for jname, k, f in zip(("x", "y", "yaw"), kv, frc):
        if jname in acts:
            continue
        act = spec.add_actuator(name=jname, target=jname, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_velocity(kv=k)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-f, f]


def _idealise_legged(spec: mujoco.MjSpec, layout_spec, r: RobotConfig) -> None:
    """Turn a legged base into the ``ideal`` fidelity: planar joints, legs rigid in stance."""
    root = spec.body(layout_spec.root_body)
    home = dict(zip(layout_spec.joints, layout_spec.home))
    for joint in list(spec.joints):
        if joint.type == mujoco.mjtJoint.mjJNT_FREE:
            spec.delete(joint)
        elif joint.name in home:
            _bake_joint_angle(joint.parent, joint, home[joint.name])
            spec.delete(joint)
    for act in list(spec.actuators):
        if act.target in home:
            spec.delete(act)
    for sensor in list(spec.sensors):
        spec.delete(sensor)  # leg/IMU sensors refer to what no longer moves on its own
    for foot in layout_spec.feet:
        g = spec.geom(foot)
        if g is not None:  # the ideal base does not walk: feet never touch the floor
            g.contype = 0
            g.conaffinity = 0
    # the servos' gains per kilogram of base (our parts' figures: 12 kg and 22 kg)
    mass = {"a1": 12.0, "aliengo": 22.0}.get(layout_spec.name, layout_spec.mass_range[0])
    # stiff velocity servos: the ideal base tracks its twist even when the held object pushes
    _make_planar(spec, root, r, layout_spec.height, kv=(400 * mass, 400 * mass, 400.0),
                 frc=(50 * mass, 50 * mass, 300.0))


def _prepare_custom_legs(spec: mujoco.MjSpec, root: mujoco.MjsBody, c: CustomRobot) -> None:
    """What the gait needs of a legged custom robot and its file may lack: a name for the
    trunk's free joint, a mount site at the arm's root (one file), and an IMU (a gyro and an
    accelerometer at the trunk's origin, as our quadrupeds carry)."""
    for j in root.joints:
        if j.type == mujoco.mjtJoint.mjJNT_FREE and not j.name:
            j.name = "root"
    if not c.mount_site and spec.site(ADDED_MOUNT_SITE) is None:
        # the arm root's pose in the trunk's frame, as compiled (frames between them included)
        model = _custom_model(c)[0]
        b = arm_root_body(model, model.body(c.base_body).id, c.arm_prefix + c.arm_joints[0])
        if b < 0:
            raise ConfigError(f"CustomRobot {str(c.path)!r}: the arm is not carried by the "
                              f"base body {c.base_body!r}")
        root.add_site(name=ADDED_MOUNT_SITE, pos=model.body_pos[b].tolist(),
                      quat=model.body_quat[b].tolist(), group=4)
    have = {x.name for x in spec.sensors}
    if not {"imu_gyro", "imu_acc"} <= have:
        root.add_site(name=ADDED_IMU_SITE, group=4)
        if "imu_gyro" not in have:
            spec.add_sensor(name="imu_gyro", type=mujoco.mjtSensor.mjSENS_GYRO,
                            objtype=mujoco.mjtObj.mjOBJ_SITE, objname=ADDED_IMU_SITE)
        if "imu_acc" not in have:
            spec.add_sensor(name="imu_acc", type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                            objtype=mujoco.mjtObj.mjOBJ_SITE, objname=ADDED_IMU_SITE)


def _robot_spec(r: RobotConfig, fidelity: str) -> tuple[mujoco.MjSpec, mujoco.MjsBody, bool]:
    """The robot's spec (base with arm attached) and its root body; whether placed by joints."""
    if r.custom is not None:
        c: CustomRobot = r.custom
        spec = _custom_parts(c)
        root = _find_body(spec, c.base_body, "base")
        # the file's own placement of its root (Menagerie's Go2 stands it at z = 0.445) gives
        # way to the scene's: the robot's pose and height
        root.pos = [0.0, 0.0, 0.0]
        root.quat = [1.0, 0.0, 0.0, 0.0]
        pre = c.arm_prefix
        site = spec.site(pre + c.ee_site)
        if site is None:
            raise UnknownNameError("EE site", c.ee_site, [s.name for s in spec.sites if s.name])
        names = {j.name for j in spec.joints}
        for j in (*(pre + j for j in (*c.arm_joints, *c.finger_joints)), *c.leg_joints):
            if j not in names:
                raise UnknownNameError("joint", j, sorted(n for n in names if n))
        acts = {x.name for x in spec.actuators}
        for j, jp in (*((j, pre) for j in c.arm_joints), *((j, "") for j in c.leg_joints)):
            name = jp + c.actuator_of(j)
            if name not in acts:
                how = ("" if c.actuator_of(j) != j else
                       " (or map it to the actuator that drives it: CustomRobot.actuators)")
                raise ConfigError(
                    f"CustomRobot joint {jp + j!r} needs an actuator named {name!r}{how}; "
                    f"actuators in {str(c.path)!r}: {sorted(x for x in acts if x)}"
                )
        if c.gripper_actuator and pre + c.gripper_actuator not in acts:
            raise UnknownNameError("gripper actuator", pre + c.gripper_actuator, sorted(acts))
        planar = False
        if c.kind == "legged":
            _prepare_custom_legs(spec, root, c)
            if fidelity == "ideal":
                _idealise_legged(spec, custom_base_spec(c), r)
                planar = True
        return spec, root, planar
    b = base_spec(r.base)
    a = arm_spec(r.arm)
    spec = _load(b.path)
    arm = _load(a.path)
    root = _find_body(spec, b.root_body, "base")
    mount = spec.site(b.mount_site)
    if mount is None:
        raise UnknownNameError("mount site", b.mount_site, [s.name for s in spec.sites])
    mount.attach_body(_find_body(arm, a.root_body, "arm"), ARM_PREFIX, "")
    planar = False
    if b.kind == "legged" and fidelity == "ideal":
        _idealise_legged(spec, b, r)
        planar = True
    elif b.kind == "omni":
        _make_planar(spec, root, r, b.height, kv=(600.0, 600.0, 80.0), frc=(300.0, 300.0, 80.0))
        planar = True
    return spec, root, planar


# ----------------------------------------------------------------------------- world


def _add_world(spec: mujoco.MjSpec, cfg: SceneConfig) -> None:
    spec.modelname = f"coopmanip-{cfg.name}"
    opt = spec.option
    opt.timestep = cfg.timestep
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    # elliptic friction cones with a high impratio keep the feet from sliding: with impratio 1
    # a walking team holding the object (fig13_following) slips its grasps within 25 s
    opt.impratio = 10.0
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    spec.stat.extent = 2.0
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.55, 0.7, 0.85],
                     rgb2=[0.1, 0.12, 0.15], width=256, height=256)
    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.32, 0.34, 0.36],
                     rgb2=[0.26, 0.28, 0.3], width=512, height=512,
                     mark=mujoco.mjtMark.mjMARK_EDGE, markrgb=[0.45, 0.45, 0.45])
    mat = spec.add_material(name="floor", texrepeat=[8, 8], reflectance=0.1)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    terrain = cfg.terrain
    floor_z = -terrain.amplitude_m if terrain.kind == "rough" else 0.0
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[8, 8, 0.05],
                            pos=[0.0, 0.0, floor_z], material="floor",
                            friction=[1.0, 0.005, 0.0001], condim=3)
    if terrain.kind != "flat":  # the uneven ground, a warmer grey to tell it from the floor
        ground = spec.add_material(name="terrain", texrepeat=[8, 8], reflectance=0.05,
                                   rgba=[0.85, 0.72, 0.55, 1.0])
        ground.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    if terrain.kind == "rough":
        _add_rough_ground(spec, terrain)
    elif terrain.kind == "slope":
        _add_slope(spec, terrain)
    spec.worldbody.add_light(name="key", pos=[0, -1.5, 4.0], dir=[0, 0.35, -1],
                             diffuse=[0.7, 0.7, 0.7], castshadow=True)


#: the rough ground's extent (a square of this half-width about the origin) and cell [m]
ROUGH_HALF_M = 6.0
ROUGH_CELL_M = 0.04


@functools.lru_cache(maxsize=8)
def rough_heights(terrain: TerrainConfig) -> np.ndarray:
    """The rough ground's heights on its grid, (n, n) in [0, 1] (times ``amplitude_m``, less
    ``amplitude_m``, they are metres): white noise smoothed over ``wavelength_m``, spread to
    the whole range."""
    n = int(round(2 * ROUGH_HALF_M / ROUGH_CELL_M)) + 1
    rng = np.random.default_rng(terrain.seed)
    h = rng.standard_normal((n, n))
    # a Gaussian blur of sigma = wavelength / 4, separable, by FFT on the periodic grid
    sigma = terrain.wavelength_m / 4.0 / ROUGH_CELL_M
    f = np.fft.fftfreq(n)
    g = np.exp(-2.0 * (math.pi * sigma * f) ** 2)
    h = np.real(np.fft.ifft2(np.fft.fft2(h) * np.outer(g, g)))
    h -= h.min()
    h /= max(float(h.max()), 1e-12)
    h.setflags(write=False)  # cached: shared by every caller
    return h


def _add_rough_ground(spec: mujoco.MjSpec, terrain: TerrainConfig) -> None:
    h = rough_heights(terrain)
    n = h.shape[0]
    spec.add_hfield(name="rough", nrow=n, ncol=n,
                    size=[ROUGH_HALF_M, ROUGH_HALF_M, terrain.amplitude_m, 0.05],
                    userdata=h.ravel().tolist())
    spec.worldbody.add_geom(name="rough_ground", type=mujoco.mjtGeom.mjGEOM_HFIELD,
                            hfieldname="rough", pos=[0.0, 0.0, -terrain.amplitude_m],
                            material="terrain", friction=[1.0, 0.005, 0.0001], condim=3)


def _add_slope(spec: mujoco.MjSpec, terrain: TerrainConfig) -> None:
    """A box whose top face rises at ``slope_deg`` along +x from ``slope_start_m`` (its lower
    part below the floor)."""
    a = math.radians(terrain.slope_deg)
    length, thick = 8.0, 0.5
    # the top face's start edge at (x0, 0); the box centre half a length up the face and
    # half a thickness below it
    x0 = terrain.slope_start_m
    cx = x0 + 0.5 * length * math.cos(a) + 0.5 * thick * math.sin(a)
    cz = 0.5 * length * math.sin(a) - 0.5 * thick * math.cos(a)
    spec.worldbody.add_geom(name="slope", type=mujoco.mjtGeom.mjGEOM_BOX,
                            size=[0.5 * length, 8.0, 0.5 * thick], pos=[cx, 0.0, cz],
                            euler=[0.0, -terrain.slope_deg, 0.0], material="terrain",
                            friction=[1.0, 0.005, 0.0001], condim=3)


def ground_height(terrain: TerrainConfig, x: float, y: float) -> float:
    """The ground's height at ``(x, y)`` [m] (the floor's, the slope's or the rough ground's,
    bilinear between its grid points)."""
    if terrain.kind == "slope":
        return max(0.0, (x - terrain.slope_start_m) * math.tan(math.radians(terrain.slope_deg)))
    if terrain.kind == "rough":
        if abs(x) > ROUGH_HALF_M or abs(y) > ROUGH_HALF_M:
            return -terrain.amplitude_m
        h = rough_heights(terrain)
        fx = (x + ROUGH_HALF_M) / ROUGH_CELL_M
        fy = (y + ROUGH_HALF_M) / ROUGH_CELL_M
        i, j = min(int(fy), h.shape[0] - 2), min(int(fx), h.shape[1] - 2)
        ty, tx = fy - i, fx - j
        v = ((1 - ty) * ((1 - tx) * h[i, j] + tx * h[i, j + 1])
             + ty * ((1 - tx) * h[i + 1, j] + tx * h[i + 1, j + 1]))
        return float(v) * terrain.amplitude_m - terrain.amplitude_m
    return 0.0


def _add_team_camera(spec: mujoco.MjSpec, cfg: SceneConfig) -> None:
    pts = np.array([r.pos for r in cfg.robots], dtype=float)
    centre = pts.mean(axis=0)
    span = max(float(np.ptp(pts[:, 0])), float(np.ptp(pts[:, 1])), 1.0) + 1.2
    dist = 1.05 * span
    # look from the front-left, 35 degrees down
    az, el = math.radians(-60.0), math.radians(35.0)
    fwd = np.array([-math.cos(el) * math.cos(az), -math.cos(el) * math.sin(az), -math.sin(el)])
    target = np.array([centre[0], centre[1], 0.45])
    pos = target - dist * fwd
    x = np.cross(fwd, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, fwd)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([x, y, -fwd]).ravel())
    spec.worldbody.add_camera(name="team", pos=pos.tolist(), quat=quat.tolist(), fovy=45.0)
    # the same view, following the team: at a fixed offset from the centre of mass of
    # everything that moves (the world's subtree), so a walking team stays in frame
    spec.worldbody.add_camera(name=TRACK_CAMERA, pos=pos.tolist(), quat=quat.tolist(),
                              fovy=45.0, mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM)


#: the camera that follows the team (the env's renders and camera observations use it)
TRACK_CAMERA = "team_track"


def wrist_camera(robot: str) -> str:
    """The name of ``robot``'s wrist camera."""
    return f"{robot}/wrist"


def _add_wrist_cameras(spec: mujoco.MjSpec, layout: SceneLayout) -> None:
    """A camera on each hand, 16 cm behind the EE site along its approach axis (the site's z)
    and 5 cm off it along its x, looking along that axis at the fingers and what they hold."""
    for rl in layout.robots:
        site = spec.site(rl.ee_site)
        if site is None:
            continue
        body = site.parent
        q = np.array(site.quat, dtype=float)
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, q / np.linalg.norm(q))
        R = rot.reshape(3, 3)
        pos = np.array(site.pos, dtype=float) - 0.16 * R[:, 2] + 0.05 * R[:, 0]
        # a camera looks along its -z: turn the site's frame half a turn about its x
        cam = np.empty(4)
        mujoco.mju_mulQuat(cam, q / np.linalg.norm(q), np.array([0.0, 1.0, 0.0, 0.0]))
        body.add_camera(name=wrist_camera(rl.name), pos=pos.tolist(), quat=cam.tolist(),
                        fovy=70.0)


# ----------------------------------------------------------------------------- object


def _grasp_frames(ee_pos: np.ndarray, ocfg: ObjectConfig) -> tuple[np.ndarray, float,
                                                                     list[np.ndarray], list[float]]:
    """Object centre, object yaw, and each grasp site's position and yaw in the object frame."""
    n = len(ee_pos)
    centre = ee_pos.mean(axis=0)
    if ocfg.shape == "bar":
        if n == 1:
            d = np.array([1.0, 0.0])
            centre = ee_pos[0] + np.array([ocfg.length / 2 - ocfg.grasp_inset, 0.0, 0.0])
        else:
            d = ee_pos[1, :2] - ee_pos[0, :2]
            if np.linalg.norm(d) < 1e-6:
                raise ConfigError("robots r1 and r2 put their EEs at the same point; move them")
        yaw = math.atan2(d[1], d[0])
        half = ocfg.length / 2 - ocfg.grasp_inset
        sites = [np.array([-half, 0.0, 0.0]), np.array([half, 0.0, 0.0])][:n]
        # site x points into the object (the approach direction)
        site_yaws = [0.0, math.pi][:n]
        return centre, yaw, sites, site_yaws
    radius = ocfg.length / 2 - ocfg.grasp_inset
    sites, site_yaws = [], []
    for p in ee_pos:
        ang = math.atan2(p[1] - centre[1], p[0] - centre[0])
        sites.append(np.array([radius * math.cos(ang), radius * math.sin(ang), 0.0]))
        site_yaws.append(ang + math.pi)
    return centre, 0.0, sites, site_yaws


def _add_object(spec: mujoco.MjSpec, cfg: SceneConfig, centre: np.ndarray, yaw: float,
                sites: list[np.ndarray], site_yaws: list[float]) -> None:
    o = cfg.object
    body = spec.worldbody.add_body(name=OBJECT_BODY, pos=centre.tolist(), quat=quat_from_yaw(yaw))
    body.add_freejoint(name=f"{OBJECT_BODY}/root")
    common = dict(mass=o.mass, friction=[o.friction, 0.01, 0.001], condim=4,
                  rgba=[0.85, 0.35, 0.1, 1.0], group=2)
    if o.shape == "bar":
        body.add_geom(name=f"{OBJECT_BODY}/geom", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[o.length / 2, o.width / 2, o.height / 2], **common)
    else:
        body.add_geom(name=f"{OBJECT_BODY}/geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                      size=[o.length / 2, o.height / 2, 0], **common)
    for k, (p, sy) in enumerate(zip(sites, site_yaws)):
        body.add_site(name=f"{OBJECT_BODY}/grasp_{k}", pos=p.tolist(),
                      quat=_site_quat(o.shape, sy),
                      size=[0.012, 0, 0], rgba=[0.1, 0.8, 0.2, 0.6], group=3)
    if cfg.start == "free":
        top = centre[2] - o.height / 2 - _STAND_GAP
        half_h = top / 2
        stand = spec.worldbody.add_body(name="stand", pos=[centre[0], centre[1], 0.0],
                                        quat=quat_from_yaw(yaw))
        size = [0.06, 0.06] if o.shape == "bar" else [0.05, 0.05]
        stand.add_geom(name="stand/column", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=[*size, half_h], pos=[0, 0, half_h], rgba=[0.55, 0.5, 0.45, 1],
                       friction=[1.0, 0.01, 0.001], group=2)
    if o.goal_stand is not None:
        # the goal of a transport: a static column as high as the start stand, at an offset
        dx, dy, dyaw = o.goal_stand
        half_h = (centre[2] - o.height / 2 - _STAND_GAP) / 2
        goal = spec.worldbody.add_body(name=GOAL_STAND_BODY,
                                       pos=[centre[0] + dx, centre[1] + dy, 0.0],
                                       quat=quat_from_yaw(wrap_angle(yaw + dyaw)))
        size = [0.06, 0.06] if o.shape == "bar" else [0.05, 0.05]
        goal.add_geom(name=f"{GOAL_STAND_BODY}/column", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[*size, half_h], pos=[0, 0, half_h], rgba=[0.35, 0.55, 0.4, 1],
                      friction=[1.0, 0.01, 0.001], group=2)


def _hand_bodies(model: mujoco.MjModel, rl: RobotLayout) -> tuple[int, list[int], list[int]]:
    """The hand (the body carrying the EE site), its subtree, and the finger bodies in it."""
    hand = int(model.site_bodyid[model.site(rl.ee_site).id])
    subtree = []
    for b in range(model.nbody):
        a = b
        while a not in (0, hand):
            a = int(model.body_parentid[a])
        if a == hand:
            subtree.append(b)
    fingers = [int(model.joint(j).bodyid[0]) for j in rl.finger_joints]
    return hand, subtree, fingers


def _robots_collide(spec: mujoco.MjSpec, layout: SceneLayout) -> None:
    """Robots collide with each other (bases, legs, arms and grippers), each robot with a bit
    of its own: a geom of robot ``k`` gets contype bit ``k + 1`` and the conaffinity bits of
    every other robot, so two robots' geoms touch and one robot's own geoms still do not (its
    arm against its own base is kept apart by the arm IK's collision limit). Geoms that collide
    with nothing (visuals) stay so; the floor and the object still collide with every robot
    through bit 0."""
    n = len(layout.robots)
    if n > 30:
        raise ConfigError(f"a scene holds at most 30 robots (a contact bit each), got {n}")
    bits = [1 << (k + 1) for k in range(n)]
    every = sum(bits)
    for k, rl in enumerate(layout.robots):
        root = spec.body(rl.base_body)
        if root is None:
            continue
        for g in root.find_all(mujoco.mjtObj.mjOBJ_GEOM):
            if g.contype == 0 and g.conaffinity == 0:
                continue
            g.contype = int(g.contype) | bits[k]
            g.conaffinity = int(g.conaffinity) | (every & ~bits[k])


def _exclude_palm_contacts(spec: mujoco.MjSpec, model: mujoco.MjModel,
                           layout: SceneLayout) -> None:
    """No contacts between a hand's palm links and the object: a grasp is the weld.

    The finger pads keep their contacts, so a closing gripper visibly stops on the object; the
    grasp module adds their contact forces to the weld's when it reads the wrench on the object.
    """
    for rl in layout.robots:
        _, subtree, fingers = _hand_bodies(model, rl)
        for b in subtree:
            if b not in fingers:
                spec.add_exclude(bodyname1=model.body(b).name, bodyname2=OBJECT_BODY)


def _site_quat(shape: str, site_yaw: float) -> np.ndarray:
    """A grasp site's orientation in the object frame: x along the approach (into the
    object), y the axis the fingers close along. On a bar the fingers close across its width;
    on a disc's rim the site is rolled a quarter turn about the approach so that they pinch the
    disc's thickness (across the rim they would close on a chord of the whole disc)."""
    q = quat_from_yaw(site_yaw)
    if shape == "disc":
        q = quat_mul(q, np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]))
    return q


def _weld_data(model: mujoco.MjModel, rl: RobotLayout, site_pos: np.ndarray,
               site_quat: np.ndarray) -> list[float]:
    """Weld data that puts the EE site exactly on a grasp site (given in the object frame).

    Layout: anchor (the object's origin), the object's pose relative to the hand
    (position, quaternion wxyz), torque scale, and one unused slot.
    """
    sid = model.site(rl.ee_site).id
    t_h_e = np.eye(4)
    t_h_e[:3, 3] = model.site_pos[sid]
    t_h_e[:3, :3] = quat_to_mat(model.site_quat[sid])
    t_o_s = np.eye(4)
    t_o_s[:3, 3] = site_pos
    t_o_s[:3, :3] = quat_to_mat(site_quat)
    t_h_o = t_h_e @ np.linalg.inv(t_o_s)
    quat = mat_to_quat(t_h_o[:3, :3])
    return [0.0, 0.0, 0.0, *t_h_o[:3, 3].tolist(), *quat.tolist(), 1.0, 0.0]


# ----------------------------------------------------------------------------- state


def finger_coupling(model: mujoco.MjModel, joints: list[int], act: int
                     ) -> tuple[int, list[tuple[int, np.ndarray]]] | None:
    """How a gripper's fingers move together: ``None`` when one tendon drives them all (each
    finger at the same position); else the finger its actuator drives and, for each other one,
    the polynomial (lowest power first) of a joint equality that sets it from that finger."""
    if model.actuator_trntype[act] != mujoco.mjtTrn.mjTRN_JOINT:
        return None
    lead = int(model.actuator_trnid[act, 0])
    if lead not in joints:
        return None
    follow = []
    for j in joints:
        if j == lead:
            continue
        coef = None
        for e in range(model.neq):
            if model.eq_type[e] != mujoco.mjtEq.mjEQ_JOINT:
                continue
            poly = np.array(model.eq_data[e, :5], dtype=float)
            ends = (int(model.eq_obj1id[e]), int(model.eq_obj2id[e]))
            if ends == (j, lead):
                coef = poly
            elif ends == (lead, j) and poly[1] != 0.0 and not poly[2:].any():
                # lead - lead0 = a0 + a1 (j - j0), a linear coupling, inverted
                coef = np.array([-poly[0] / poly[1], 1.0 / poly[1], 0.0, 0.0, 0.0])
        if coef is None:
            return None
        follow.append((j, coef))
    return lead, follow


def set_fingers(model: mujoco.MjModel, qpos: np.ndarray, joints: list[int],
                follow: tuple[int, list[tuple[int, np.ndarray]]] | None, q: float) -> None:
    """Put a gripper's finger ``joints`` at the position ``q`` in ``qpos``: each of them, when
    one tendon drives them all (``follow`` is ``None``), else the driven finger, and the others
    where their joint equalities (:func:`finger_coupling`) set them: ``y - y0 = poly(x - x0)``
    about the joints' ``qpos0``."""
    if follow is None:
        for j in joints:
            qpos[model.jnt_qposadr[j]] = q
        return
    lead, others = follow
    x0 = float(model.qpos0[model.jnt_qposadr[lead]])
    qpos[model.jnt_qposadr[lead]] = q
    for j, coef in others:
        y0 = float(model.qpos0[model.jnt_qposadr[j]])
        qpos[model.jnt_qposadr[j]] = y0 + np.polyval(coef[::-1], q - x0)


def gripper_ends(model: mujoco.MjModel, rl: RobotLayout) -> tuple[float, float] | None:
    """The ``(open, closed)`` set-points of ``rl``'s gripper: the ends of its actuator's control
    range, the closed one at ``rl.gripper_closed`` (``'high'`` or ``'low'``); ``None`` without
    a gripper actuator or without a control range to map them onto."""
    if not rl.gripper_actuator:
        return None
    a = model.actuator(rl.gripper_actuator).id
    if not model.actuator_ctrllimited[a]:
        return None
    lo, hi = (float(v) for v in model.actuator_ctrlrange[a])
    return (lo, hi) if rl.gripper_closed == "high" else (hi, lo)


def _open_fingers(model: mujoco.MjModel, qpos: np.ndarray, rl: RobotLayout,
                  ctrl: float) -> None:
    """Put a gripper whose actuator drives one finger joint (the others coupled to it) at the
    set-point ``ctrl``: its fingers start where the servo holds them, inside their ranges (a
    Menagerie finger's range, 0.021 to 0.057 m, leaves out the zero a file starts at)."""
    if not rl.gripper_actuator or not rl.finger_joints:
        return
    act = model.actuator(rl.gripper_actuator).id
    joints = [model.joint(j).id for j in rl.finger_joints]
    follow = finger_coupling(model, joints, act)
    if follow is not None:
        set_fingers(model, qpos, joints, follow, ctrl)


def _set_home(model: mujoco.MjModel, data: mujoco.MjData, layout: SceneLayout) -> None:
    for rl in layout.robots:
        for jname, q in zip((*rl.arm_joints, *rl.leg_joints), (*rl.arm_home, *rl.leg_home)):
            data.qpos[model.joint(jname).qposadr[0]] = q


def _solve_arm(model: mujoco.MjModel, data: mujoco.MjData, rl: RobotLayout,
               target_pos: np.ndarray, target_mat: np.ndarray, iters: int = 200) -> float:
    """Damped least squares on one arm's joints, in place; returns the final position error [m]."""
    site = model.site(rl.ee_site).id
    jids = [model.joint(j).id for j in rl.arm_joints]
    qadr = np.array([model.jnt_qposadr[j] for j in jids])
    dadr = np.array([model.jnt_dofadr[j] for j in jids])
    lo = model.jnt_range[jids, 0]
    hi = model.jnt_range[jids, 1]
    limited = model.jnt_limited[jids].astype(bool)
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    err_rot = np.zeros(3)
    q_tgt = mat_to_quat(target_mat)
    pos_err = float("inf")
    for _ in range(iters):
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        e_p = target_pos - data.site_xpos[site]
        q_err = quat_mul(q_tgt, quat_conj(mat_to_quat(data.site_xmat[site])))
        mujoco.mju_quat2Vel(err_rot, q_err, 1.0)
        pos_err = float(np.linalg.norm(e_p))
        if pos_err < 1e-5 and np.linalg.norm(err_rot) < 1e-4:
            break
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        jac = np.vstack([jacp[:, dadr], 0.3 * jacr[:, dadr]])
        err = np.concatenate([e_p, 0.3 * err_rot])
        dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err)
        q = data.qpos[qadr] + np.clip(dq, -0.2, 0.2)
        q = np.where(limited, np.clip(q, lo, hi), q)
        data.qpos[qadr] = q
    return pos_err


def _start_key(model: mujoco.MjModel, cfg: SceneConfig, layout: SceneLayout,
               home_qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """qpos and ctrl of the start keyframe; in a grasped start each EE sits at its grasp site."""
    data = mujoco.MjData(model)
    data.qpos[:] = home_qpos
    mujoco.mj_kinematics(model, data)
    if cfg.start == "grasped":
        for k, rl in enumerate(layout.robots):
            site = model.site(layout.grasp_sites[k]).id
            target = data.site_xpos[site].copy()
            mat = data.site_xmat[site].reshape(3, 3).copy()
            err = _solve_arm(model, data, rl, target, mat)
            if err > 0.01:
                raise ConfigError(
                    f"robot {rl.name!r} cannot reach its grasp site {layout.grasp_sites[k]!r} "
                    f"at the start (residual {err * 100:.1f} cm); move it closer to the object"
                )
    ctrl = np.zeros(model.nu)
    for rl in layout.robots:
        for jname, aname in zip(rl.arm_joints, rl.arm_actuators):
            ctrl[model.actuator(aname).id] = data.qpos[model.joint(jname).qposadr[0]]
        if rl.gripper_actuator:
            opened, closed = gripper_ends(model, rl) or (0.0, 1.0)
            ctrl[model.actuator(rl.gripper_actuator).id] = (closed if cfg.start == "grasped"
                                                            else opened)
            _open_fingers(model, data.qpos, rl, opened)
    return data.qpos.copy(), ctrl


# ----------------------------------------------------------------------------- public


@dataclass(frozen=True)
class CompiledScene:
    """A scene resolved and compiled once: the one object every controller of a team receives.

    Attributes:
        config: the resolved :class:`SceneConfig`.
        layout: every name the controllers use (:class:`SceneLayout`).
        spec: the ``MjSpec`` the model was compiled from; copy it before editing
            (``spec.copy()``), as the arm IK does for its kinematic model.
        model: the compiled ``MjModel`` that the physics runs.
    """

    config: SceneConfig
    layout: SceneLayout
    spec: mujoco.MjSpec
    model: mujoco.MjModel


def compile_scene(cfg: SceneConfig | str | CompiledScene = "paper-real") -> CompiledScene:
    """Resolve and compile ``cfg`` (a :class:`SceneConfig` or a preset name) once; a
    :class:`CompiledScene` is returned as it is."""
    if isinstance(cfg, CompiledScene):
        return cfg
    return _build(_resolve(cfg))


def build_spec(cfg: SceneConfig | str = "paper-real") -> mujoco.MjSpec:
    """The scene ``cfg`` as an uncompiled ``mujoco.MjSpec`` (for users who want to edit it)."""
    return _build(_resolve(cfg)).spec


def build_scene(cfg: SceneConfig | str = "paper-real") -> mujoco.MjModel:
    """Compile the scene ``cfg`` (a :class:`SceneConfig` or a preset name) to an ``MjModel``."""
    return _build(_resolve(cfg)).model


def _build(cfg: SceneConfig) -> CompiledScene:
    layout = scene_layout(cfg)
    spec = mujoco.MjSpec()
    _add_world(spec, cfg)
    for r in cfg.robots:
        rspec, root, planar = _robot_spec(r, cfg.base_fidelity)
        rl = layout.robot(r.name)
        if planar:
            frame = spec.worldbody.add_frame()
        else:
            frame = spec.worldbody.add_frame(pos=[*map(float, r.pos), rl.height],
                                             quat=quat_from_yaw(wrap_angle(float(r.yaw))))
        match_options(spec, rspec)
        frame.attach_body(root, rl.prefix, "")
    _add_team_camera(spec, cfg)
    _add_wrist_cameras(spec, layout)
    _robots_collide(spec, layout)
    # first compile: where do the EEs sit at home?
    model = spec.compile()
    data = mujoco.MjData(model)
    _set_home(model, data, layout)
    mujoco.mj_kinematics(model, data)
    ee = np.array([data.site_xpos[model.site(rl.ee_site).id] for rl in layout.robots])
    centre, yaw, sites, site_yaws = _grasp_frames(ee, cfg.object)
    _add_object(spec, cfg, centre, yaw, sites, site_yaws)
    for i, rl in enumerate(layout.robots):
        for k, wname in enumerate(layout.welds[i]):
            hand = model.body(_hand_bodies(model, rl)[0]).name
            spec.add_equality(name=wname, type=mujoco.mjtEq.mjEQ_WELD,
                              objtype=mujoco.mjtObj.mjOBJ_BODY, name1=hand, name2=OBJECT_BODY,
                              active=(cfg.start == "grasped" and k == i),
                              solref=list(WELD_SOLREF),
                              data=_weld_data(model, rl, sites[k],
                                              _site_quat(cfg.object.shape, site_yaws[k])))
    _exclude_palm_contacts(spec, model, layout)
    # per robot, the contact grasp's state (coopmanip.controllers.grasp: the grasp site held
    # and the object's pose in the hand when the fingers closed on it), kept in the MjData so
    # that it resets and copies with the rest of the simulation
    spec.nuserdata = GRASP_USERDATA * len(layout.robots)
    # the start keyframe's values need the compiled scene (its arms solved onto the grasp
    # sites): the key is declared before this compile and filled in the model and the spec after
    key = spec.add_key(name=START_KEY)
    model = spec.compile()
    data = mujoco.MjData(model)
    _set_home(model, data, layout)
    qpos, ctrl = _start_key(model, cfg, layout, data.qpos.copy())
    kid = model.key(START_KEY).id
    model.key_qpos[kid] = qpos
    model.key_ctrl[kid] = ctrl
    key.qpos = qpos.tolist()
    key.ctrl = ctrl.tolist()
    return CompiledScene(cfg, layout, spec, model)


def reset_to_start(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Reset ``data`` to the scene's start keyframe and run forward kinematics."""
    mujoco.mj_resetDataKeyframe(model, data, model.key(START_KEY).id)
    mujoco.mj_forward(model, data)
