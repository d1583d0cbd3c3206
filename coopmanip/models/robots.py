"""Per-part constants: where each MJCF part lives and the names of its bodies, sites and joints.

Every part file under ``assets/`` uses *unprefixed* names; the scene builder attaches each robot
with a prefix (``r1/``) and the arm under it with a second one (``r1/arm/``). Code looks ids up
by these names once, never by literal index.

Conventions every part follows:
- base parts: the root body carries the base's own joints (a free joint named ``root`` for
  legged and skid-steer bases, planar joints ``x``, ``y``, ``yaw`` for the omnidirectional
  base, none for the pedestal) and a site ``arm_mount`` where the arm's ``base_link`` is
  attached, x forward, z up;
- arm parts: root body ``base_link`` (no joint), revolute joints in chain order, one position
  actuator per joint with the joint's name, a parallel gripper (slide joints ``left_finger`` and
  ``right_finger``, one position actuator ``gripper``: 0 open, 1 closed), and a site ``tcp`` at
  the tool centre point between the fingertips with x the approach direction, y the finger
  closing direction and z up when the arm is at home pointing forward.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from coopmanip.errors import UnknownNameError

ASSETS = Path(str(resources.files("coopmanip") / "models" / "assets"))

LEG_NAMES = ("FR", "FL", "RR", "RL")
LEG_JOINTS = tuple(f"{leg}_{j}" for leg in LEG_NAMES for j in ("hip", "thigh", "calf"))
FOOT_GEOMS = tuple(f"{leg}_foot" for leg in LEG_NAMES)


@dataclass(frozen=True)
class BaseSpec:
    """A mobile (or fixed) base part.

    Attributes:
        name: registry name (``'a1'``).
        kind: ``'legged'``, ``'skid_steer'``, ``'omni'`` or ``'fixed'``.
        asset: MJCF path relative to ``assets/``.
        root_body: the body that is attached to the world.
        mount_site: site where the arm is attached.
        joints: the base's own actuated joints (legs; wheels; planar x, y, yaw).
        home: joint positions at rest, one per entry of ``joints`` [rad or m].
        height: nominal height of the root body above the floor at rest [m].
        mass_range: published total mass range of the bare base [kg].
        source: where the figures come from (also in the MJCF header).
        feet: a legged base's foot geoms, one per leg (FR, FL, RR, RL).
        actuators: the actuator of each entry of ``joints`` (``()``: named like the joints).
    """

    name: str
    kind: str
    asset: str
    root_body: str
    mount_site: str
    joints: tuple[str, ...]
    home: tuple[float, ...]
    height: float
    mass_range: tuple[float, float]
    source: str
    feet: tuple[str, ...] = ()
    actuators: tuple[str, ...] = ()

    @property
    def path(self) -> Path:
        return ASSETS / self.asset

    @property
    def joint_actuators(self) -> tuple[str, ...]:
        """The actuator of each joint of ``joints``."""
        return self.actuators or self.joints

    @property
    def mobile(self) -> bool:
        return self.kind != "fixed"


@dataclass(frozen=True)
class ArmSpec:
    """An arm part with its gripper.

    Attributes:
        name: registry name (``'vx300s'``).
        asset: MJCF path relative to ``assets/``.
        joints: arm joints in chain order (position actuators carry the same names).
        home: home joint positions [rad], one per joint.
        reach: published reach from the mount [m].
        mass_range: published mass range of the bare arm [kg].
        dof: number of arm joints.
    """

    name: str
    asset: str
    joints: tuple[str, ...]
    home: tuple[float, ...]
    reach: float
    mass_range: tuple[float, float]
    source: str
    root_body: str = "base_link"
    ee_site: str = "tcp"
    finger_joints: tuple[str, ...] = ("left_finger", "right_finger")
    gripper_actuator: str = "gripper"

    @property
    def path(self) -> Path:
        return ASSETS / self.asset

    @property
    def dof(self) -> int:
        return len(self.joints)


_SIX_DOF = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")

#: registered base parts: name -> spec (:func:`register_base`)
BASES: dict[str, BaseSpec] = {}
#: registered arm parts: name -> spec (:func:`register_arm`)
ARMS: dict[str, ArmSpec] = {}


def register_base(spec: BaseSpec, gait=None) -> BaseSpec:  # noqa: ANN001
    """Register a base part under ``spec.name`` (then ``RobotConfig(base=spec.name)`` builds
    it). Its kind must be one a driver exists for (``'legged'``, ``'skid_steer'``, ``'omni'``,
    ``'fixed'``); a legged part needs its tuned gait, ``gait`` (a
    :class:`~coopmanip.controllers.locomotion.GaitConfig`), unless one is registered already.
    Returns ``spec``.

    Raises:
        ConfigError: the name is taken by another spec, the kind is unknown, or a legged part
            has no gait.
    """
    if isinstance(spec, BaseSpec) and spec.kind == "legged":
        from coopmanip.controllers import locomotion
        from coopmanip.errors import ConfigError

        if gait is not None:
            locomotion.register_gait(spec.name, gait)
        try:
            locomotion.gait_config(spec.name)
        except UnknownNameError:
            raise ConfigError(f"legged base {spec.name!r} needs a tuned gait: "
                              "register_base(spec, gait=GaitConfig(...))") from None
    return _register(BASES, "base", spec)


def register_arm(spec: ArmSpec) -> ArmSpec:
    """Register an arm part under ``spec.name`` (then ``RobotConfig(arm=spec.name)`` builds
    it). Returns ``spec``.

    Raises:
        ConfigError: the name is taken by another spec.
    """
    return _register(ARMS, "arm", spec)


BASE_KINDS = ("legged", "skid_steer", "omni", "fixed")


def _register(table: dict, what: str, spec: Any) -> Any:
    from coopmanip.errors import ConfigError

    if not isinstance(spec, BaseSpec if what == "base" else ArmSpec):
        raise ConfigError(f"register_{what} takes a {'BaseSpec' if what == 'base' else 'ArmSpec'}"
                          f", got {spec!r}")
    if isinstance(spec, BaseSpec) and spec.kind not in BASE_KINDS:
        raise ConfigError(f"base {spec.name!r}: kind {spec.kind!r} has no driver; kinds: "
                          f"{', '.join(BASE_KINDS)}")
    if spec.name in table and table[spec.name] != spec:
        raise ConfigError(f"{what} {spec.name!r} is already registered; registered: "
                          f"{', '.join(sorted(table))}")
    table[spec.name] = spec
    return spec


for _spec in (
    BaseSpec(
        name="a1",
        kind="legged",
        asset="quadrupeds/a1.xml",
        root_body="trunk",
        mount_site="arm_mount",
        joints=LEG_JOINTS,
        home=(0.0, 0.85, -1.7) * 4,
        height=0.284,
        mass_range=(12.5, 13.9),
        source="Unitree A1 public description (SPECS.md)",
        feet=FOOT_GEOMS,
    ),
    BaseSpec(
        name="aliengo",
        kind="legged",
        asset="quadrupeds/aliengo.xml",
        root_body="trunk",
        mount_site="arm_mount",
        joints=LEG_JOINTS,
        home=(0.0, 0.75, -1.5) * 4,
        height=0.392,
        mass_range=(21.0, 22.0),
        source="Unitree Aliengo public description (SPECS.md)",
        feet=FOOT_GEOMS,
    ),
    BaseSpec(
        name="husky",
        kind="skid_steer",
        asset="wheeled/husky.xml",
        root_body="base",
        mount_site="arm_mount",
        joints=(
            "front_left_wheel",
            "front_right_wheel",
            "rear_left_wheel",
            "rear_right_wheel",
        ),
        home=(0.0, 0.0, 0.0, 0.0),
        height=0.165,
        mass_range=(50.0, 50.0),
        source="Clearpath Husky A200 datasheet (SPECS.md)",
    ),
    BaseSpec(
        name="dingo_o",
        kind="omni",
        asset="wheeled/dingo_o.xml",
        root_body="base",
        mount_site="arm_mount",
        joints=("x", "y", "yaw"),
        home=(0.0, 0.0, 0.0),
        height=0.0,
        mass_range=(13.0, 16.0),
        source="Clearpath Dingo-O datasheet (SPECS.md); planar-joint model of a mecanum base",
    ),
    BaseSpec(
        name="pedestal",
        kind="fixed",
        asset="fixed/pedestal.xml",
        root_body="pedestal",
        mount_site="arm_mount",
        joints=(),
        home=(),
        height=0.0,
        mass_range=(0.0, float("inf")),
        source="a rigid table-height pedestal",
    ),
):
    # the built-in legged parts' gaits are the gait module's own presets
    _register(BASES, "base", _spec)

for _arm in (
    ArmSpec(
        name="vx300s",
        asset="arms/vx300s.xml",
        joints=_SIX_DOF,
        home=(0.0, -0.1827697, 0.6416251, 0.0, -0.4588554, 0.0),
        reach=0.75,
        mass_range=(3.6, 3.7),
        source="Trossen ViperX 300 s datasheet and public description (SPECS.md)",
    ),
    ArmSpec(
        name="coop6",
        asset="arms/coop6.xml",
        joints=_SIX_DOF,
        home=(0.0, 0.1533837, 0.4453311, 0.0, -0.5987148, 0.0),
        reach=0.55,
        mass_range=(1.8, 2.2),
        source="our stand-in for the paper's unpublished bespoke 6-DoF arm on the A1",
    ),
    ArmSpec(
        name="gen3",
        asset="arms/gen3.xml",
        joints=tuple(f"joint_{i}" for i in range(1, 8)),
        home=(0.0064589, 0.0111566, 3.1406912, -2.2722905, 0.0084998, 0.7126686, -0.0064211),
        reach=0.902,
        mass_range=(7.8, 8.6),
        source="Kinova Gen3 7-DoF user guide and published kinematics (SPECS.md)",
    ),
):
    register_arm(_arm)


def base_spec(name: str) -> BaseSpec:
    """The base part called ``name``; :class:`UnknownNameError` lists the valid ones."""
    try:
        return BASES[name]
    except KeyError:
        raise UnknownNameError("base", name, BASES) from None


def arm_spec(name: str) -> ArmSpec:
    """The arm part called ``name``; :class:`UnknownNameError` lists the valid ones."""
    try:
        return ARMS[name]
    except KeyError:
        raise UnknownNameError("arm", name, ARMS) from None
