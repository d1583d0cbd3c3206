"""Scene configuration: frozen dataclasses and the named presets. No MuJoCo in here.

A scene is a team of robots (each a base carrying one arm, or a pedestal carrying one) around
one shared rigid object. :func:`coopmanip.build_scene` turns a :class:`SceneConfig` into a
compiled ``mujoco.MjModel``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from coopmanip.errors import ConfigError, UnknownNameError, choices
from coopmanip.geometry import wrap_angle
from coopmanip.models.robots import ARMS, BASES, base_spec
from coopmanip.validate import check_int, check_real, is_sequence

BASE_FIDELITIES = ("gait", "ideal")


def _name(owner: str, name: str, value: object) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{owner}.{name} must be a string, got {value!r}")
    return value
OBJECT_STARTS = ("grasped", "free")
OBJECT_SHAPES = ("bar", "disc")


def _as_pairs(value: object) -> list:
    """A mapping's items, or a sequence of pairs as a list (``None``: none)."""
    return list(value.items()) if isinstance(value, dict) else list(value or ())  # type: ignore[call-overload]


def _gait_fields() -> list[str]:
    import dataclasses

    from coopmanip.controllers.locomotion import GaitConfig  # (imports MuJoCo: only when asked)

    return [f.name for f in dataclasses.fields(GaitConfig)]


@dataclass(frozen=True)
class CustomRobot:
    """Bring-your-own robot: a user's MJCF file (or a base file and an arm file) plus the names
    coopmanip needs.

    The file's root body is attached like one of our parts; every name is the *unprefixed*
    name in its file. With ``arm_path`` the robot is composed as a user combines a MuJoCo
    Menagerie quadruped with a Menagerie arm: the arm file's root body is attached at the base
    file's ``mount_site`` (with the prefix ``arm/``, as our own arms are), and the arm's names
    (``arm_joints``, ``ee_site``, ``gripper_actuator``, ``finger_joints`` and the arm joints'
    entries of ``actuators``) are those of the arm file.

    A ``'legged'`` robot gets the model-based gait of
    :mod:`coopmanip.controllers.locomotion`: its 12 ``leg_joints`` are hip (about x), thigh
    and calf (about y) of each leg in the order FR, FL, RR, RL (Unitree's and Menagerie's
    order), each driven by a torque motor; the gait's parameters are derived from the model
    (:func:`~coopmanip.controllers.locomotion.derive_gait`: leg lengths, masses, torque
    limits) and ``gait`` overrides any of them.

    Attributes:
        path: the MJCF file [path] (the base file when ``arm_path`` is given).
        base_body: the body attached to the world (carries the free joint, if any).
        ee_site: the tool-centre-point site (x approach, y finger closing, z up at home).
        arm_joints: the arm's joints in chain order; each needs a position actuator.
        leg_joints: a legged robot's leg joints (torque motors), else empty.
        home: home positions of ``arm_joints`` [rad]; zeros when empty.
        leg_home: standing positions of ``leg_joints`` [rad]; when empty, a legged robot's are
            read from the file's keyframe ``home`` (as Menagerie files have one).
        gripper_actuator: the gripper's position actuator, or ``None``.
        gripper_closed: which end of the gripper actuator's control range closes the gripper,
            ``'high'`` or ``'low'`` (Menagerie's ViperX drives its finger from 0.021 m, closed,
            to 0.057 m, open: ``'low'``); the other end opens it.
        finger_joints: the gripper's finger joints (their geoms are the pads that touch the
            object; a position actuator on one of them, with the others coupled to it by joint
            equalities, or on a tendon over them).
        height: the base body's height above the floor at rest [m]; 0 for a legged robot: from
            its legs at ``leg_home`` (the feet's lowest points on the floor).
        kind: ``'legged'``, ``'skid_steer'``, ``'omni'`` or ``'fixed'``.
        actuators: the actuator of each arm or leg joint whose actuator is not named after it,
            ``{joint: actuator}`` (as MuJoCo Menagerie's Go2 drives ``FR_hip_joint`` with
            ``FR_hip``); a mapping or ``(joint, actuator)`` pairs, kept as sorted pairs.
        arm_path: an arm MJCF file attached at ``mount_site`` [path], or ``None``.
        arm_root: the arm file's root body (``None``: the first body of its worldbody).
        mount_site: the site of the base file where the arm is attached (needed with
            ``arm_path``); for a legged robot in one file, the point the gait reads the arm's
            wrench at (``None``: the arm's root body's origin).
        feet: a legged robot's foot geoms, one per leg in leg order (``()``: in each calf,
            the geom lowest at ``leg_home``).
        gait: :class:`~coopmanip.controllers.locomotion.GaitConfig` fields that override the
            derived gait, a mapping or ``(field, value)`` pairs (kept as sorted pairs).
    """

    path: str | Path
    base_body: str
    ee_site: str
    arm_joints: tuple[str, ...]
    leg_joints: tuple[str, ...] = ()
    home: tuple[float, ...] = ()
    leg_home: tuple[float, ...] = ()
    gripper_actuator: str | None = None
    height: float = 0.0
    kind: str = "fixed"
    actuators: tuple[tuple[str, str], ...] = ()
    gripper_closed: str = "high"
    finger_joints: tuple[str, ...] = ()
    arm_path: str | Path | None = None
    arm_root: str | None = None
    mount_site: str | None = None
    feet: tuple[str, ...] = ()
    gait: tuple[tuple[str, object], ...] = ()

    def __post_init__(self) -> None:
        acts = self.actuators
        pairs = _as_pairs(acts)
        if not all(is_sequence(p, 2) and all(isinstance(x, str) and x for x in p)
                   for p in pairs):
            raise ConfigError(f"CustomRobot.actuators must map joint names to actuator names, "
                              f"got {acts!r}")
        object.__setattr__(self, "actuators", tuple(sorted((str(j), str(a)) for j, a in pairs)))
        for fname in ("arm_joints", "leg_joints", "finger_joints", "feet"):
            v = getattr(self, fname)
            if isinstance(v, str) or not all(isinstance(x, str) and x for x in tuple(v)):
                raise ConfigError(f"CustomRobot.{fname} must be a list of names, got {v!r}")
            object.__setattr__(self, fname, tuple(v))
        if self.gripper_closed not in ("high", "low"):
            raise ConfigError(f"CustomRobot.gripper_closed {self.gripper_closed!r} is not "
                              "allowed; valid: 'high', 'low' (the end of the gripper "
                              "actuator's control range that closes it)")
        if self.arm_path is not None and not self.mount_site:
            raise ConfigError("CustomRobot.arm_path needs mount_site: the site of the base file "
                              f"{str(self.path)!r} where the arm is attached")
        g = self.gait
        gpairs = _as_pairs(g)
        if not all(is_sequence(p, 2) and isinstance(p[0], str) for p in gpairs):
            raise ConfigError(f"CustomRobot.gait must map GaitConfig fields to values, got {g!r}")
        names = _gait_fields() if gpairs else []
        unknown = [k for k, _ in gpairs if k not in names]
        if unknown:
            raise ConfigError(f"CustomRobot.gait: unknown field(s) {unknown}; allowed: "
                              f"{', '.join(names)}")
        gpairs = [(k, tuple(v) if isinstance(v, list) else v) for k, v in gpairs]
        object.__setattr__(self, "gait", tuple(sorted(gpairs)))
        if self.gait and self.kind != "legged":
            raise ConfigError("CustomRobot.gait is for a legged robot; this one's kind is "
                              f"{self.kind!r}")
        if self.kind == "legged" and len(self.leg_joints) != 12:
            raise ConfigError(
                f"a legged CustomRobot needs 12 leg_joints (hip, thigh, calf of FR, FL, RR, RL), "
                f"got {len(self.leg_joints)}")
        if self.feet and len(self.feet) != 4:
            raise ConfigError(f"CustomRobot.feet names {len(self.feet)} geoms; a legged robot "
                              "has 4 feet (FR, FL, RR, RL)")
        unknown = [j for j, _ in self.actuators
                   if j not in (*self.arm_joints, *self.leg_joints)]
        if unknown:
            raise ConfigError(f"CustomRobot.actuators names joint(s) {unknown} that are not in "
                              f"arm_joints or leg_joints")
        if self.kind not in ("legged", "skid_steer", "omni", "fixed"):
            raise ConfigError(
                f"CustomRobot.kind {self.kind!r} is not allowed; valid kinds: "
                f"{choices(('legged', 'skid_steer', 'omni', 'fixed'))}"
            )
        if not self.arm_joints:
            raise ConfigError("CustomRobot.arm_joints is empty; name at least one arm joint")
        if self.home and len(self.home) != len(self.arm_joints):
            raise ConfigError(
                f"CustomRobot.home has {len(self.home)} values; arm_joints has "
                f"{len(self.arm_joints)}"
            )
        if self.leg_home and len(self.leg_home) != len(self.leg_joints):
            raise ConfigError(
                f"CustomRobot.leg_home has {len(self.leg_home)} values; leg_joints has "
                f"{len(self.leg_joints)}"
            )

    def actuator_of(self, joint: str) -> str:
        """The actuator that drives ``joint``: the mapped one, else the one named after it."""
        return dict(self.actuators).get(joint, joint)

    @property
    def arm_prefix(self) -> str:
        """The prefix of the arm's names inside the robot (``'arm/'`` when composed)."""
        return "arm/" if self.arm_path is not None else ""


@dataclass(frozen=True)
class RobotConfig:
    """One robot of the team: a base carrying an arm.

    Attributes:
        name: prefix of every element of this robot (``'r1'`` gives ``r1/trunk``, ``r1/arm/tcp``).
        base: a base part name (``'a1'``, ``'aliengo'``, ``'husky'``, ``'dingo_o'``,
            ``'pedestal'``), ignored when ``custom`` is given.
        arm: an arm part name (``'vx300s'``, ``'coop6'``, ``'gen3'``), ignored with ``custom``.
        pos: initial base position in the world, x and y [m].
        yaw: initial base heading [rad].
        custom: a user's own MJCF robot instead of our parts.
    """

    name: str
    base: str = "a1"
    arm: str = "coop6"
    pos: tuple[float, float] = (0.0, 0.0)
    yaw: float = 0.0
    custom: CustomRobot | None = None

    def __post_init__(self) -> None:
        _name("RobotConfig", "name", self.name)
        if not self.name or "/" in self.name:
            raise ConfigError(f"RobotConfig.name {self.name!r} must be non-empty without '/'")
        if self.custom is not None and not isinstance(self.custom, CustomRobot):
            raise ConfigError(f"RobotConfig.custom must be a CustomRobot or None, got "
                              f"{self.custom!r}")
        if self.custom is None:
            if not isinstance(self.base, str) or self.base not in BASES:
                raise UnknownNameError("base", self.base, BASES)
            if not isinstance(self.arm, str) or self.arm not in ARMS:
                raise UnknownNameError("arm", self.arm, ARMS)
        if not is_sequence(self.pos, 2):
            raise ConfigError(f"RobotConfig.pos {self.pos!r} must be two finite numbers [m]")
        pos = tuple(check_real("RobotConfig", f"pos[{i}]", v, -100.0, 100.0, unit="[m]")
                    for i, v in enumerate(self.pos))
        object.__setattr__(self, "pos", pos)
        check_real("RobotConfig", "yaw", self.yaw, unit="[rad]")

    @property
    def kind(self) -> str:
        """``'legged'``, ``'skid_steer'``, ``'omni'`` or ``'fixed'``."""
        return self.custom.kind if self.custom is not None else base_spec(self.base).kind

    @property
    def mobile(self) -> bool:
        """Whether this robot's base moves (fixed arms count as manipulators, not bases)."""
        return self.kind != "fixed"


@dataclass(frozen=True)
class ObjectConfig:
    """The shared rigid object and the stand it rests on.

    A ``'bar'`` is a box with a grasp site at each end (two robots); a ``'disc'`` is a flat
    cylinder of diameter ``length`` with one grasp site on its rim facing each robot (any
    number of robots). Grasp sites have x pointing into the object (the approach direction).

    Attributes:
        shape: ``'bar'`` or ``'disc'``.
        length: along the bar, between its ends; the disc's diameter [m].
        width: across the bar [m].
        height: vertical thickness [m].
        mass: [kg].
        grasp_inset: how far inside each end the grasp site lies [m].
        stand_height: height of the stand's top surface [m].
        friction: sliding friction of the object's surface.
        goal_stand: a second stand, the goal of a transport, as ``(dx, dy, dyaw)`` from the
            object's start pose (world axes [m, m, rad]); its top is as high as the start
            stand's. ``None`` (default): no goal stand.
    """

    shape: str = "bar"
    length: float = 0.8
    width: float = 0.04
    height: float = 0.04
    mass: float = 1.0
    grasp_inset: float = 0.03
    stand_height: float = 0.45
    friction: float = 1.0
    goal_stand: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.shape, str) or self.shape not in OBJECT_SHAPES:
            raise UnknownNameError("object shape", self.shape, OBJECT_SHAPES)
        # bounds a pair of arms can hold: a gripper opens to 80 mm, the arms reach ~1 m
        for fname, lo, hi, unit in (("length", 0.1, 3.0, "[m]"), ("width", 0.01, 0.07, "[m]"),
                                    ("height", 0.01, 0.3, "[m]"), ("mass", 1e-3, 20.0, "[kg]"),
                                    ("stand_height", 0.01, 2.0, "[m]"),
                                    ("friction", 1e-3, 5.0, "")):
            check_real("ObjectConfig", fname, getattr(self, fname), lo, hi, unit=unit)
        check_real("ObjectConfig", "grasp_inset", self.grasp_inset, 0.0, self.length / 2,
                   hi_open=True, unit="[m] (below length / 2)")
        if self.goal_stand is not None:
            g = self.goal_stand
            if not is_sequence(g, 3):
                raise ConfigError(f"ObjectConfig.goal_stand = {g!r} must be None or (dx [m], "
                                  "dy [m], dyaw [rad])")
            goal = (check_real("ObjectConfig", "goal_stand[0]", g[0], -10.0, 10.0, unit="[m]"),
                    check_real("ObjectConfig", "goal_stand[1]", g[1], -10.0, 10.0, unit="[m]"),
                    check_real("ObjectConfig", "goal_stand[2]", g[2], -math.pi, math.pi,
                               unit="[rad]"))
            if math.hypot(goal[0], goal[1]) < 0.3:
                raise ConfigError(f"ObjectConfig.goal_stand = {g!r} is within 0.3 m of the "
                                  "start stand; allowed: a horizontal offset of 0.3 m or more")
            object.__setattr__(self, "goal_stand", tuple(float(v) for v in goal))


#: the ground a scene can have
TERRAINS = ("flat", "rough", "slope")


@dataclass(frozen=True)
class TerrainConfig:
    """The ground the robots stand and walk on.

    Attributes:
        kind: ``'flat'`` (a level rigid floor), ``'rough'`` (a height field of random bumps
            between ``-amplitude_m`` and 0, a few foot widths across) or ``'slope'`` (level
            where the team starts, then a plane rising at ``slope_deg`` along +x from
            ``slope_start_m``).
        amplitude_m: the rough ground's height range [m], in (0, 0.1].
        wavelength_m: the size of its bumps [m], in [0.05, 2].
        slope_deg: the slope's angle [deg], in (0, 20].
        slope_start_m: where along x the slope starts [m].
        seed: the rough ground's random heights.
    """

    kind: str = "flat"
    amplitude_m: float = 0.02
    wavelength_m: float = 0.25
    slope_deg: float = 5.0
    slope_start_m: float = 1.2
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in TERRAINS:
            raise UnknownNameError("terrain", self.kind, TERRAINS)
        check_real("TerrainConfig", "amplitude_m", self.amplitude_m, 0.0, 0.1, lo_open=True,
                   unit="[m]")
        check_real("TerrainConfig", "wavelength_m", self.wavelength_m, 0.05, 2.0, unit="[m]")
        check_real("TerrainConfig", "slope_deg", self.slope_deg, 0.0, 20.0, lo_open=True,
                   unit="[deg]")
        check_real("TerrainConfig", "slope_start_m", self.slope_start_m, -8.0, 8.0, unit="[m]")
        check_int("TerrainConfig", "seed", self.seed, 0)


@dataclass(frozen=True)
class SceneConfig:
    """A whole scene.

    Attributes:
        robots: 1 to 6 robots, names unique.
        object: the shared object.
        start: ``'grasped'`` (the EEs hold the object at its grasp sites) or ``'free'``
            (the object rests on its stand, arms at home).
        base_fidelity: ``'gait'`` (torque-driven legs on real contacts) or ``'ideal'`` (legged
            bases on planar joints that track the commanded twist, legs held in stance).
        timestep: physics step [s] (default 5 ms, 200 Hz: the step of legged_gym and close to
            MuJoCo Playground's 4 ms; the grasp welds' time constant of 10 ms needs at most
            5 ms, and ``benchmarks/locomotion.py`` checks the gait at it).
        name: a label for the scene.
    """

    robots: tuple[RobotConfig, ...]
    object: ObjectConfig = field(default_factory=ObjectConfig)
    start: str = "grasped"
    base_fidelity: str = "gait"
    timestep: float = 0.005
    name: str = "custom"
    terrain: TerrainConfig = field(default_factory=TerrainConfig)

    def __post_init__(self) -> None:
        if isinstance(self.robots, (str, bytes)) or not hasattr(self.robots, "__iter__"):
            raise ConfigError(f"SceneConfig.robots must be a tuple of RobotConfig, got "
                              f"{self.robots!r}")
        robots = tuple(self.robots)
        for r in robots:
            if not isinstance(r, RobotConfig):
                raise ConfigError(f"SceneConfig.robots must hold RobotConfig entries, got {r!r}")
        if not isinstance(self.object, ObjectConfig):
            raise ConfigError(f"SceneConfig.object must be an ObjectConfig, got {self.object!r}")
        if not isinstance(self.terrain, TerrainConfig):
            raise ConfigError(f"SceneConfig.terrain must be a TerrainConfig, got "
                              f"{self.terrain!r}")
        check_real("SceneConfig", "timestep", self.timestep, 0.0, 0.01, lo_open=True,
                   unit="[s]")
        object.__setattr__(self, "robots", robots)
        if not 1 <= len(robots) <= 6:
            raise ConfigError(f"SceneConfig.robots has {len(robots)} robots; allowed: 1 to 6")
        names = [r.name for r in robots]
        if len(set(names)) != len(names):
            raise ConfigError(f"SceneConfig.robots names must be unique, got {names}")
        if self.start not in OBJECT_STARTS:
            raise UnknownNameError("start", self.start, OBJECT_STARTS)
        if self.base_fidelity not in BASE_FIDELITIES:
            raise UnknownNameError("base_fidelity", self.base_fidelity, BASE_FIDELITIES)
        if self.object.shape == "bar" and len(robots) > 2:
            raise ConfigError(
                f"a 'bar' object has two grasp sites but the scene has {len(robots)} robots; "
                "use ObjectConfig(shape='disc') for three or more"
            )

    @property
    def n_manipulators(self) -> int:
        return len(self.robots)

    @property
    def n_mobile_bases(self) -> int:
        return sum(r.mobile for r in self.robots)


def _facing_pair(base1: str, arm1: str, gap1: float, base2: str, arm2: str,
                 gap2: float) -> tuple[RobotConfig, RobotConfig]:
    # r1 on -x facing +x, r2 on +x facing -x: the object lies between them along x. Each gap is
    # the default bar's grasp half-distance (0.37 m) plus the arm's home reach on its base, so
    # the home EEs meet the grasp sites.
    return (
        RobotConfig("r1", base1, arm1, pos=(-gap1, 0.0), yaw=0.0),
        RobotConfig("r2", base2, arm2, pos=(gap2, 0.0), yaw=math.pi),
    )


def _trio() -> tuple[RobotConfig, ...]:
    # three A1s on a circle around the object, each facing the centre
    out = []
    for i in range(3):
        ang = 2 * math.pi * i / 3 + math.pi
        out.append(
            RobotConfig(
                f"r{i + 1}",
                "a1",
                "coop6",
                pos=(0.57 * math.cos(ang), 0.57 * math.sin(ang)),
                yaw=wrap_angle(ang + math.pi),
            )
        )
    return tuple(out)


PRESETS: dict[str, SceneConfig] = {
    "paper-real": SceneConfig(_facing_pair("a1", "coop6", 0.72, "aliengo", "vx300s", 0.82),
                              name="paper-real"),
    "paper-sim": SceneConfig(_facing_pair("husky", "gen3", 1.07, "dingo_o", "vx300s", 0.92),
                             name="paper-sim"),
    "fixed-pair": SceneConfig(_facing_pair("pedestal", "vx300s", 0.82, "pedestal", "vx300s", 0.82),
                              name="fixed-pair"),
    "fixed-mobile": SceneConfig(_facing_pair("pedestal", "vx300s", 0.82, "a1", "coop6", 0.72),
                                name="fixed-mobile"),
    "trio": SceneConfig(_trio(), object=ObjectConfig(shape="disc", length=0.5, height=0.03),
                        name="trio"),
}


SCENE_FILE_SUFFIXES = (".yaml", ".yml")


def scene_preset(name: str = "paper-real") -> SceneConfig:
    """The named preset scene, or the scene of a YAML file (a name ending in ``.yaml`` or
    ``.yml``: :func:`load_scene_file`); :class:`UnknownNameError` lists the valid names."""
    if isinstance(name, (str, Path)) and str(name).lower().endswith(SCENE_FILE_SUFFIXES):
        return load_scene_file(name)
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise UnknownNameError("preset", name, PRESETS) from None


def scene_reference(scene: str | Path | SceneConfig) -> str | SceneConfig:
    """``scene`` as it can be stored or sent to another process: a scene file as its absolute
    path (read once here, so a missing or bad file is refused now with what is wrong), a
    preset's name or a :class:`SceneConfig` as it is.

    Raises:
        ConfigError: a scene file that is missing or not a valid scene.
    """
    if isinstance(scene, (str, Path)) and str(scene).lower().endswith(SCENE_FILE_SUFFIXES):
        load_scene_file(scene)
        return str(Path(scene).resolve())
    return str(scene) if isinstance(scene, Path) else scene


def _fields(what: str, d: object, cls: type, paths: tuple[str, ...] = (),
            root: Path | None = None) -> dict:
    """``d`` (a mapping) as keyword arguments of the dataclass ``cls``, checked against its
    fields (``paths``: fields that are file paths, relative to ``root``)."""
    import dataclasses

    if not isinstance(d, dict):
        raise ConfigError(f"{what} must be a mapping of {cls.__name__}'s fields, got {d!r}")
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in d if k not in names]
    if unknown:
        raise ConfigError(f"{what}: unknown field(s) {unknown}; allowed: {', '.join(names)}")
    out = {}
    for k, v in d.items():
        if isinstance(v, list):
            v = tuple(tuple(x) if isinstance(x, list) else x for x in v)
        if k in paths and root is not None and v is not None and not Path(v).is_absolute():
            v = str(root / v)
        out[k] = v
    return out


def load_scene_file(path: str | Path) -> SceneConfig:
    """A scene from a YAML file: the fields of :class:`SceneConfig`, with ``robots`` a list of
    :class:`RobotConfig` mappings (a ``custom`` entry is a :class:`CustomRobot`, its ``path``
    relative to the YAML file), ``object`` an :class:`ObjectConfig` and ``terrain`` a
    :class:`TerrainConfig` mapping; ``name`` defaults to the file's stem. For example::

        name: my-pair
        base_fidelity: gait
        robots:
          - {name: r1, base: a1, arm: coop6, pos: [-0.72, 0.0], yaw: 0.0}
          - {name: r2, base: aliengo, arm: vx300s, pos: [0.82, 0.0], yaw: 3.14159}
        object: {shape: bar, mass: 0.5}

    Raises:
        ConfigError: the file is missing or not YAML, or a field is unknown or out of range
            (the message names it and what is allowed).
    """
    import yaml

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"scene file {str(p)!r} does not exist")
    p = p.resolve()  # the robots' files are named from its folder, wherever one runs from
    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"scene file {str(p)!r} is not valid YAML: {exc}") from None
    what = f"scene file {p.name}"
    kw = _fields(what, doc, SceneConfig)
    robots = doc.get("robots") if isinstance(doc, dict) else None
    if not isinstance(robots, list) or not robots:
        raise ConfigError(f"{what}: 'robots' must be a list of one or more robots")
    built = []
    for k, r in enumerate(robots):
        rk = _fields(f"{what}: robots[{k}]", r, RobotConfig)
        if rk.get("custom") is not None:
            rk["custom"] = CustomRobot(**_fields(f"{what}: robots[{k}].custom", r["custom"],
                                                 CustomRobot, ("path", "arm_path"), p.parent))
        built.append(RobotConfig(**rk))
    kw["robots"] = tuple(built)
    if "object" in kw:
        kw["object"] = ObjectConfig(**_fields(f"{what}: object", doc["object"], ObjectConfig))
    if "terrain" in kw:
        kw["terrain"] = TerrainConfig(**_fields(f"{what}: terrain", doc["terrain"],
                                                TerrainConfig))
    kw.setdefault("name", p.stem)
    try:
        return SceneConfig(**kw)
    except TypeError as exc:
        raise ConfigError(f"{what}: {exc}") from None
