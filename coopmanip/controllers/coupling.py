"""Object-centric coupling: command axes + estimated team state -> base twists and EE targets.

Pure SE(3) maths with numpy, no MuJoCo. Poses are 4x4 homogeneous float64 matrices ``T_AB``
(frame B in frame A; ``W`` is the world); quaternions at the boundary are ``wxyz`` (MuJoCo's).

Use, once per control period::

    captured = capture(mode, state)            # on mode entry, and again whenever grasps change
    out = couple(mode, axes, dt, state, captured, limits)
    captured = out.captured                    # carries the integrated reference forward

Every arm that holds the object follows the object's target (``T_WO @ T_OE_i``, with ``T_OE_i``
recorded at entry) in groups 2 to 6, so the arms never fight one rigid body; every other arm
keeps its EE pose in its own base frame, except the arm that group 1 drives. Group by group:

1. a base takes the commanded twist (Eq. 3); or an arm's EE target, in its base frame,
   integrates the commanded rate (Eq. 2).
2. one base takes the twist; the object is fixed in the world (Eq. 15).
3. one base takes the twist; the object is fixed in that base's ground frame (Eq. 16).
4. the object pose is the command (Eqs. 4-14 done exactly in SE(3)): translation in the grasp
   frame G, rotation as the paper's Euler angles in G (yaw about the vertical, roll the
   elevation of the grasp diameter, pitch about the diameter).
5. the leader base takes the twist; each follower's desired pose is the leader's pose composed
   with their relative pose at entry (Eqs. 17-18), with the feed-forward twist that keeps it;
   the object is fixed in the leader's ground frame.
6. as 5, with the object fixed in the world (Eq. 19).

A base's *ground frame* is its planar pose (x, y, yaw) at z = 0: coupling to it ignores trunk
roll, pitch and heave, which the arms then absorb (the object stays level on a walking base).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TypeVar, cast

import numpy as np
import numpy.typing as npt

from coopmanip.controllers.modes import Mode
from coopmanip.errors import ConfigError, InvalidAction, InvalidState, ModeError, choices
from coopmanip.geometry import (
    inverse_pose,
    make_pose,
    planar_pose,
    pose_from_planar,
    pose_from_pos_quat,
    pose_of_unit_quat,
    pose_to_pos_quat,
    rot_x,
    rot_y,
    rot_z,
    wrap_angle_atan2,
)

AXES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
"""Names of the six command axes, in the order of the action's ``axes`` array."""

_ROT_TOL = 1e-6  # how far R^T R may be from I in an estimated pose
_MAX_DT = 1.0  # [s]; a larger control period is a units mistake


# --------------------------------------------------------------------------------------------
# small SE(3) / SE(2) helpers


def _ro(a: npt.ArrayLike) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False  # captured and output arrays are shared; nobody may edit them
    return a


def _frozen(a: np.ndarray) -> np.ndarray:
    """``a``, made read-only in place: for float arrays this module has just computed and
    holds no other reference to (the copy that :func:`_ro` makes would be wasted)."""
    a.setflags(write=False)
    return a


_D = TypeVar("_D")


def _build(cls: type[_D], fields: dict[str, object]) -> _D:
    """An instance of the frozen record ``cls`` with ``fields`` (every field, in declaration
    order), without its ``__init__``: for values this module has just made itself."""
    new = object.__new__(cls)
    object.__setattr__(new, "__dict__", fields)
    return new


def _evolve(obj: _D, changes: dict[str, object]) -> _D:
    """``dataclasses.replace(obj, **changes)`` for the frozen records here (none of which has
    a ``__post_init__``), without re-running ``__init__``."""
    fields = obj.__dict__.copy()
    fields.update(changes)
    return _build(type(obj), fields)


_I4 = np.eye(4)
_I4.setflags(write=False)
_ZERO_TWIST = (0.0, 0.0, 0.0)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_LAST_ROW.setflags(write=False)
_NO_GRASPS: Mapping[str, np.ndarray] = MappingProxyType({})


# the SE(3) helpers live in coopmanip.geometry; the private names are this module's hot-path
# spellings of the same functions
_rot_x, _rot_y, _rot_z = rot_x, rot_y, rot_z
_wrap = wrap_angle_atan2  # (-pi, pi]: the episode fingerprints depend on this wrap's rounding
_pose_of_unit = pose_of_unit_quat


def compose_planar(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """SE(2) product ``a * b`` of planar poses ``(x, y, yaw)``, yaw wrapped to (-pi, pi]."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], _wrap(a[2] + b[2])])


def relative_planar(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """SE(2) ``inv(a) * b``: planar pose b seen from planar pose a."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, _wrap(b[2] - a[2])])


# --------------------------------------------------------------------------------------------
# input checks


def _check_pose(value: object, field: str) -> np.ndarray:
    try:
        T = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidState(f"{field} must be a 4x4 array of floats, got {value!r}") from None
    if T.shape != (4, 4):
        raise InvalidState(f"{field} must have shape (4, 4), got shape {T.shape}")
    # plain Python on 16 floats: several times faster than numpy calls on a 4x4
    rows = T.tolist()
    if not all(math.isfinite(v) for row in rows for v in row):
        raise InvalidState(f"{field} has NaN or inf entries; every entry must be finite")
    if max(abs(rows[3][0]), abs(rows[3][1]), abs(rows[3][2]), abs(rows[3][3] - 1.0)) > 1e-9:
        raise InvalidState(f"{field} last row must be [0, 0, 0, 1], got {rows[3]}")
    (a, b, c, _), (d, e, f, _), (g, h, i, _) = rows[:3]
    err = max(
        abs(a * a + d * d + g * g - 1.0), abs(b * b + e * e + h * h - 1.0),
        abs(c * c + f * f + i * i - 1.0), abs(a * b + d * e + g * h),
        abs(a * c + d * f + g * i), abs(b * c + e * f + h * i),
    )
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if err > _ROT_TOL or det <= 0:
        raise InvalidState(
            f"{field} rotation block is not a rotation (R^T R = I and det R = +1, "
            f"within {_ROT_TOL})"
        )
    return _ro(T)


def _check_pose_map(value: object, field: str) -> dict[str, np.ndarray]:
    if not isinstance(value, Mapping):
        raise InvalidState(f"{field} must be a mapping robot name -> 4x4 pose, got "
                           f"{type(value).__name__}")
    out: dict[str, np.ndarray] = {}
    for name, T in value.items():
        if not isinstance(name, str):
            raise InvalidState(f"{field} keys must be robot names (str), got {name!r}")
        out[name] = _check_pose(T, f"{field}[{name!r}]")
    return out


def _axes(axes: object) -> list[float]:
    """The six values of :func:`check_axes` as Python floats (the same checks and errors)."""
    if type(axes) is np.ndarray and axes.shape == (6,) and axes.dtype.char in "fd":
        vals = axes.tolist()  # float32 or float64: what np.array(axes, dtype=float) holds
    else:
        try:
            a = np.array(axes, dtype=float)
        except (TypeError, ValueError):
            raise InvalidAction(
                f"axes must be 6 numbers ({', '.join(AXES)}) in [-1, 1], got {axes!r}"
            ) from None
        if a.shape != (6,):
            raise InvalidAction(
                f"axes must have shape (6,) ({', '.join(AXES)}), got shape {a.shape}"
            )
        vals = a.tolist()
    x, y, z, roll, pitch, yaw = vals
    # one chained comparison per axis (NaN fails it too); the loop below names the culprit
    if not (-1.0 <= x <= 1.0 and -1.0 <= y <= 1.0 and -1.0 <= z <= 1.0
            and -1.0 <= roll <= 1.0 and -1.0 <= pitch <= 1.0 and -1.0 <= yaw <= 1.0):
        for i, (name, v) in enumerate(zip(AXES, vals, strict=True)):
            if not math.isfinite(v):
                raise InvalidAction(f"axes[{i}] ({name}) is {v}; allowed: finite in [-1, 1]")
            if abs(v) > 1.0:
                raise InvalidAction(f"axes[{i}] ({name}) = {v} is outside [-1, 1]")
    return vals


def check_axes(axes: object) -> np.ndarray:
    """The command axes as float64, shape (6,), each in [-1, 1]; else :class:`InvalidAction`."""
    return np.array(_axes(axes))


def _check_dt(dt: object) -> float:
    try:
        v = float(dt)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError(f"dt must be a number in (0, {_MAX_DT}] s, got {dt!r}") from None
    if not (math.isfinite(v) and 0.0 < v <= _MAX_DT):
        raise ConfigError(f"dt = {dt!r} is outside (0, {_MAX_DT}] s")
    return v


# --------------------------------------------------------------------------------------------
# public records


@dataclass(frozen=True)
class RateLimits:
    """Rates reached at full stick (|axis| = 1); each axis is scaled on its own.

    Attributes:
        ee_linear: an arm's EE in group 1, per axis [m/s].
        object_linear: the object in group 4, per axis [m/s].
        object_angular: the object in group 4, roll, pitch and yaw rates [rad/s].
        base_vx: a base's forward speed, groups 1, 2, 3, 5, 6 (the leader) [m/s].
        base_vy: a base's lateral speed [m/s] (a skid-steer base cannot follow it).
        base_yaw_rate: a base's turn rate [rad/s].
    """

    ee_linear: float = 0.1
    object_linear: float = 0.1
    object_angular: float = 0.3
    base_vx: float = 0.3
    base_vy: float = 0.15
    base_yaw_rate: float = 0.4

    def __post_init__(self) -> None:
        for name in ("ee_linear", "object_linear", "object_angular", "base_vx", "base_vy",
                     "base_yaw_rate"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and v >= 0
            ):
                raise ConfigError(f"RateLimits.{name} must be a finite number >= 0, got {v!r}")

    def base_twist(self, axes: np.ndarray) -> np.ndarray:
        """The base twist ``(vx, vy, yaw_rate)`` [m/s, m/s, rad/s] that axes x, y, yaw give."""
        return np.array([axes[0] * self.base_vx, axes[1] * self.base_vy,
                         axes[5] * self.base_yaw_rate])


_DEFAULT_LIMITS = RateLimits()  # frozen: one shared instance serves every couple(limits=None)


@dataclass(frozen=True, eq=False)
class TeamState:
    """The estimated state of the team, world frame.

    Attributes:
        base_poses: robot name -> base pose ``T_WB``, shape (4, 4), for every robot (fixed
            pedestals too). The arm's base frame is this frame.
        ee_poses: robot name -> EE (tool-centre point) pose ``T_WE``, shape (4, 4); the same
            names as ``base_poses`` (every robot carries one arm).
        object_pose: the object's pose ``T_WO``, shape (4, 4), or ``None`` when it is not
            tracked: then a virtual object is used, the paper's sphere through the grasping
            EEs (centre at their centroid).
        grasping: names of the arms that hold the object.

    The arrays are copied, checked (finite, rigid) and made read-only.
    """

    base_poses: Mapping[str, np.ndarray]
    ee_poses: Mapping[str, np.ndarray]
    object_pose: np.ndarray | None = None
    grasping: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        bases = _check_pose_map(self.base_poses, "TeamState.base_poses")
        ees = _check_pose_map(self.ee_poses, "TeamState.ee_poses")
        if not bases:
            raise InvalidState("TeamState.base_poses is empty; give every robot's base pose")
        if set(bases) != set(ees):
            raise InvalidState(
                f"TeamState.ee_poses names {sorted(ees)} must equal base_poses names "
                f"{sorted(bases)} (every robot carries one arm)"
            )
        obj = None if self.object_pose is None else _check_pose(self.object_pose,
                                                                "TeamState.object_pose")
        g = self.grasping
        if isinstance(g, str) or not isinstance(g, Iterable):
            raise InvalidState(
                f"TeamState.grasping must be a set of robot names, got {g!r}; valid names: "
                f"{choices(bases)}"
            )
        grasping = frozenset(g)
        unknown = sorted(str(x) for x in grasping - set(bases))
        if unknown:
            raise InvalidState(
                f"TeamState.grasping names unknown arm(s) {unknown}; valid names: "
                f"{choices(bases)}"
            )
        object.__setattr__(self, "base_poses", MappingProxyType(bases))
        object.__setattr__(self, "ee_poses", MappingProxyType({n: ees[n] for n in bases}))
        object.__setattr__(self, "object_pose", obj)
        object.__setattr__(self, "grasping", grasping)

    @classmethod
    def _unchecked(cls, base_poses: dict[str, np.ndarray], ee_poses: dict[str, np.ndarray],
                   object_pose: np.ndarray | None, grasping: frozenset[str]) -> TeamState:
        """A state built without the checks, from poses the caller made itself from its own
        estimates (4x4 float rigid transforms, the same names in both maps): the env does this
        twice per control step, where the checks cost more than the rest of the estimate.
        Read-only views are stored, as the checked constructor stores read-only copies."""
        def ro(a: np.ndarray) -> np.ndarray:
            v = a.view()
            v.flags.writeable = False
            return v

        self = object.__new__(cls)
        object.__setattr__(self, "base_poses",
                           MappingProxyType({n: ro(T) for n, T in base_poses.items()}))
        object.__setattr__(self, "ee_poses",
                           MappingProxyType({n: ro(ee_poses[n]) for n in base_poses}))
        object.__setattr__(self, "object_pose", None if object_pose is None else ro(object_pose))
        object.__setattr__(self, "grasping", grasping)
        return self

    @property
    def robots(self) -> tuple[str, ...]:
        """Robot names, in ``base_poses`` order."""
        return tuple(self.base_poses)


@dataclass(frozen=True, eq=False)
class Reference:
    """What a mode integrates from the command, carried from one step to the next.

    Attributes:
        arm_target: group 1 arm: the driven EE's target in its base frame, shape (4, 4).
        object_position: group 4: the commanded object origin, world, shape (3,) [m].
        object_angles: group 4: the paper's Euler angles ``(yaw, roll, pitch)`` of the sphere
            in the grasp frame G, shape (3,) [rad] (roll starts at the diameter's elevation).
        elapsed: time integrated since the mode was entered [s].
    """

    arm_target: np.ndarray | None = None
    object_position: np.ndarray | None = None
    object_angles: np.ndarray | None = None
    elapsed: float = 0.0


@dataclass(frozen=True, eq=False)
class Captured:
    """What :func:`capture` recorded on mode entry, plus the integrated :class:`Reference`.

    Attributes:
        mode: the mode it was captured for.
        robots: robot names of the state at entry.
        grasping: the arms that held the object at entry.
        object_pose: ``T_WO`` at entry, shape (4, 4) (the virtual object when not tracked),
            or ``None`` when nothing holds it and it is not tracked.
        object_virtual: whether ``object_pose`` is the virtual (sphere) object.
        grasps: grasping arm -> ``T_OE_i = inv(T_WO) @ T_WE_i``, shape (4, 4) (groups 2-6).
        ee_in_base: arm -> ``T_BE_i = inv(T_WB_i) @ T_WE_i`` at entry, shape (4, 4).
        base_planar: robot -> ground-frame pose ``(x, y, yaw)`` at entry, shape (3,).
        object_in_anchor: the object in the ground frame of the driven base (group 3) or of
            the leader (group 5), shape (4, 4); else ``None``.
        relative_bases: follower -> its planar pose in the leader's ground frame
            (``T_leader^-1 T_follower``), shape (3,) (groups 5, 6).
        command_frame: ``R_WG`` of the grasp frame G, shape (3, 3) (group 4): z up, y along the
            horizontal projection of the diameter from the mode's second arm's EE to its first,
            x = y cross z; world axes when that diameter is vertical.
        sphere_to_object: ``R_SO``, the object's orientation in the sphere frame at entry,
            shape (3, 3) (group 4).
        reference: the integrated command; :func:`couple` returns its successor.
    """

    mode: Mode
    robots: tuple[str, ...]
    grasping: frozenset[str]
    object_pose: np.ndarray | None
    object_virtual: bool
    grasps: Mapping[str, np.ndarray]
    ee_in_base: Mapping[str, np.ndarray]
    base_planar: Mapping[str, np.ndarray]
    object_in_anchor: np.ndarray | None
    relative_bases: Mapping[str, np.ndarray]
    command_frame: np.ndarray | None
    sphere_to_object: np.ndarray | None
    reference: Reference


@dataclass(frozen=True, eq=False)
class CouplingOutput:
    """Targets for one control period.

    Attributes:
        base_twists: robot -> base twist ``(vx, vy, yaw_rate)`` in its base frame, shape (3,)
            [m/s, m/s, rad/s]; zeros where the mode drives no base (fixed bases always zero).
            For formation followers this is the feed-forward twist only.
        ee_targets: robot -> EE target ``T_WE``, world, shape (4, 4).
        ee_targets_base: the same targets in each robot's base frame of the given state,
            ``inv(T_WB) @ T_WE``, shape (4, 4), what an arm's IK tracks.
        object_target: the object's target pose ``T_WO``, shape (4, 4); ``None`` in group 1.
        follower_targets: follower -> desired ground-frame pose ``(x, y, yaw)``, world,
            shape (3,), for the formation controller (groups 5, 6).
        captured: pass it to the next :func:`couple` call (it carries the reference).

    Every array is read-only (the per-robot ones are rows of one array per field).
    """

    base_twists: Mapping[str, np.ndarray]
    ee_targets: Mapping[str, np.ndarray]
    ee_targets_base: Mapping[str, np.ndarray]
    object_target: np.ndarray | None
    follower_targets: Mapping[str, np.ndarray]
    captured: Captured


# --------------------------------------------------------------------------------------------
# capture


def _grasp_frame(p1: np.ndarray, p2: np.ndarray, field: str) -> tuple[np.ndarray, float]:
    """``R_WG`` and the diameter's elevation [rad] for EE positions p1 (first) and p2."""
    u = p1 - p2
    dist = float(np.linalg.norm(u))
    if dist < 1e-6:
        raise InvalidState(f"{field}: the two EEs coincide; cooperative control needs their "
                           "positions at least 1e-6 m apart")
    horiz = math.hypot(u[0], u[1])
    yg = np.array([u[0], u[1], 0.0]) / horiz if horiz > 1e-9 * dist else np.array([0, 1.0, 0])
    zg = np.array([0.0, 0.0, 1.0])
    R = np.column_stack([np.cross(yg, zg), yg, zg])
    return R, math.atan2(u[2], horiz)


def capture(mode: Mode, state: TeamState) -> Captured:
    """Record what ``mode`` holds fixed, from the state at entry.

    Call it whenever the mode changes and whenever the set of grasping arms changes.

    Raises:
        ModeError: the mode names a robot the state lacks, or needs an arm to hold the object
            that does not (the message lists the arms that do).
        InvalidState: a malformed state (see :class:`TeamState`).
    """
    if not isinstance(mode, Mode):
        raise ModeError(f"mode must be a Mode from enumerate_modes(), got {type(mode).__name__}")
    if not isinstance(state, TeamState):
        raise InvalidState(f"state must be a TeamState, got {type(state).__name__}")
    robots = state.robots
    missing = [r for r in mode.robots if r not in state.base_poses]
    if missing:
        raise ModeError(f"mode {mode.label!r} drives robot(s) {missing} that the state lacks; "
                        f"robots in the state: {choices(robots)}")
    lacking = [a for a in mode.needs_grasp if a not in state.grasping]
    if lacking:
        holding = choices(sorted(state.grasping)) if state.grasping else "none"
        raise ModeError(f"mode {mode.label!r} needs arm(s) {lacking} to hold the object; "
                        f"arms holding it: {holding}")
    T_WB, T_WE = state.base_poses, state.ee_poses
    ee_in_base = {r: _ro(inverse_pose(T_WB[r]) @ T_WE[r]) for r in robots}
    base_planar = {r: _ro(planar_pose(T_WB[r])) for r in robots}
    grasping = state.grasping
    held = [r for r in robots if r in grasping]  # robot order: deterministic

    command_frame = sphere_to_object = None
    reference = Reference()
    T_WO = state.object_pose
    virtual = False
    if mode.group == 4:
        a1, a2 = mode.arms[0], mode.arms[1]
        R_WG, elev = _grasp_frame(T_WE[a1][:3, 3], T_WE[a2][:3, 3],
                                  f"mode {mode.label!r} arms {a1!r}, {a2!r}")
        R_WS = R_WG @ _rot_x(elev)  # the sphere frame: y along the diameter
        if T_WO is None:
            centre = np.mean([T_WE[a][:3, 3] for a in mode.arms], axis=0)
            T_WO, virtual = make_pose(R_WS, centre), True
        command_frame = _ro(R_WG)
        sphere_to_object = _ro(R_WS.T @ T_WO[:3, :3])
        reference = Reference(object_position=_ro(T_WO[:3, 3]),
                              object_angles=_ro([0.0, elev, 0.0]))
    elif mode.group == 1:
        if mode.arms:
            reference = Reference(arm_target=ee_in_base[mode.arms[0]])
    elif T_WO is None:
        # any object frame gives the same EE targets in groups 2, 3, 5, 6
        centre = np.mean([T_WE[a][:3, 3] for a in held], axis=0)
        T_WO, virtual = make_pose(None, centre), True

    grasps: dict[str, np.ndarray] = {}
    object_in_anchor = None
    relative: dict[str, np.ndarray] = {}
    if mode.group != 1:
        assert T_WO is not None
        T_OW = inverse_pose(T_WO)
        grasps = {a: _ro(T_OW @ T_WE[a]) for a in held}
        anchor = mode.bases[0] if mode.group in (3, 5) else None
        if anchor is not None:
            object_in_anchor = _ro(inverse_pose(pose_from_planar(base_planar[anchor])) @ T_WO)
        if mode.group in (5, 6):
            lead = base_planar[mode.bases[0]]
            relative = {f: _ro(relative_planar(lead, base_planar[f])) for f in mode.followers}

    return Captured(
        mode=mode,
        robots=robots,
        grasping=grasping,
        object_pose=None if T_WO is None else _ro(T_WO),
        object_virtual=virtual,
        grasps=MappingProxyType(grasps),
        ee_in_base=MappingProxyType(ee_in_base),
        base_planar=MappingProxyType(base_planar),
        object_in_anchor=object_in_anchor,
        relative_bases=MappingProxyType(relative),
        command_frame=command_frame,
        sphere_to_object=sphere_to_object,
        reference=reference,
    )


# --------------------------------------------------------------------------------------------
# couple


def follower_twist(leader_twist: np.ndarray, relative: np.ndarray) -> np.ndarray:
    """The follower's base twist that keeps its planar pose relative to the leader.

    ``v_f = R_lf^T (v_l + w_l x p_lf)``, ``w_f = w_l`` (the SE(2) adjoint of ``inv(T_lf)``).

    Args:
        leader_twist: ``(vx, vy, yaw_rate)`` in the leader frame [m/s, m/s, rad/s].
        relative: the follower's planar pose in the leader frame ``(x, y, yaw)``.
    """
    vx, vy, w = leader_twist
    x, y, yaw = relative
    ux, uy = vx - w * y, vy + w * x  # follower's origin velocity, leader frame
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * ux + s * uy, -s * ux + c * uy, w])


def couple(
    mode: Mode,
    axes: np.ndarray,
    dt: float,
    state: TeamState,
    captured: Captured,
    limits: RateLimits | None = None,
) -> CouplingOutput:
    """Base twists and EE targets for one control period of ``mode``.

    Args:
        mode: the current mode (the one ``captured`` was recorded for).
        axes: ``(x, y, z, roll, pitch, yaw)`` in [-1, 1], shape (6,); scaled by ``limits``.
        dt: the control period [s], in (0, 1].
        state: the estimated state now.
        captured: from :func:`capture` on entry, or the previous output's ``captured``.
        limits: rate limits; :class:`RateLimits` defaults when ``None``.

    Raises:
        InvalidAction: malformed axes (the message names the axis).
        ConfigError: a dt outside (0, 1] s, or limits that are not a :class:`RateLimits`.
        ModeError: ``captured`` belongs to another mode, or the grasps changed since it was
            captured (capture again).
        InvalidState: a malformed state, or one whose robots differ from those at entry.
    """
    a = _axes(axes)
    dt = _check_dt(dt)
    limits, robots = _check_couple_inputs(mode, state, captured, limits)
    # The stages below inline the module's helpers on Python floats, and batch the per-robot
    # 4x4 products: :func:`_couple_reference` is the same map written with the helpers, one
    # product per robot, and the tests hold the two equal bit for bit. Every array is computed
    # here and made read-only in place (no defensive copies).
    T_WB = state.base_poses
    ref = captured.reference
    changes: dict[str, object] = {"elapsed": ref.elapsed + dt}  # to the reference
    g = mode.group
    bases = mode.bases
    twists: dict[str, tuple[float, float, float]] = {}
    lead_twist = _ZERO_TWIST
    if bases and g != 4:  # the driven base (the leader in groups 5, 6)
        twists[bases[0]] = lead_twist = (a[0] * limits.base_vx, a[1] * limits.base_vy,
                                         a[5] * limits.base_yaw_rate)
    if g == 3 or g == 5 or g == 6:
        # planar_pose(T_WB[bases[0]]): the driven base's (the leader's) ground frame
        (r00, _, _, gx), (r10, _, _, gy) = T_WB[bases[0]][:2].tolist()
        gyaw = math.atan2(r10, r00)
        gc, gs = math.cos(gyaw), math.sin(gyaw)
    T_WO: np.ndarray | None = None
    arm_target: np.ndarray | None = None
    if g == 1:
        if mode.arms:
            changes["arm_target"] = arm_target = _integrated_arm_target(ref, a, dt, limits)
    elif g == 2 or g == 6:  # Eqs. (15), (19): the object fixed in the world
        if captured.object_pose is not None:
            T_WO = _frozen(captured.object_pose.copy())
    elif g == 3 or g == 5:  # Eq. (16); group 5: fixed in the leader's ground frame
        # pose_from_planar(that ground frame) @ object_in_anchor
        anchor = np.array([gc, -gs, 0.0, gx, gs, gc, 0.0, gy,
                           0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]).reshape(4, 4)
        T_WO = _frozen(anchor @ captured.object_in_anchor)
    else:  # group 4: the commanded object
        T_WO, changes["object_position"], changes["object_angles"] = _commanded_object(
            a, dt, captured, ref, limits)
    followers = mode.followers
    follower_rows: list[tuple[float, float, float]] = []
    if followers:  # groups 5, 6 (Eqs. 17-18), in the leader's ground frame above
        vx, vy, w = lead_twist
        relative = captured.relative_bases
        for f in followers:
            x, y, yaw = relative[f].tolist()
            # follower_twist(lead_twist, relative[f]): the feed-forward twist
            ux, uy = vx - w * y, vy + w * x
            c, s = math.cos(yaw), math.sin(yaw)
            twists[f] = (c * ux + s * uy, -s * ux + c * uy, w)
            # compose_planar(ground frame, relative[f]): the desired ground-frame pose
            follower_rows.append((gx + gc * x - gs * y, gy + gs * x + gc * y,
                                  _wrap(gyaw + yaw)))
    ee_all, ee_base_all = _ee_targets(robots, T_WB, captured, T_WO,
                                      mode.arms[0] if arm_target is not None else None,
                                      arm_target)
    # the outputs, per robot rows of one read-only array each: the twists (zeros for the
    # robots without one) and the follower targets share one
    rows = [twists.get(r, _ZERO_TWIST) for r in robots]
    rows += follower_rows
    planar_all = np.array(rows)
    planar_all.setflags(write=False)
    n = len(robots)
    ee: dict[str, np.ndarray] = {}
    ee_base: dict[str, np.ndarray] = {}
    base_twists: dict[str, np.ndarray] = {}
    for i, r in enumerate(robots):
        ee[r] = ee_all[i]
        ee_base[r] = ee_base_all[i]
        base_twists[r] = planar_all[i]
    return _build(CouplingOutput, {
        "base_twists": MappingProxyType(base_twists),
        "ee_targets": MappingProxyType(ee),
        "ee_targets_base": MappingProxyType(ee_base),
        "object_target": T_WO,
        "follower_targets": MappingProxyType(
            {f: planar_all[i] for i, f in enumerate(followers, n)}),
        "captured": _evolve(captured, {"reference": _evolve(ref, changes)}),
    })


# the stages of couple


def _check_couple_inputs(mode: Mode, state: TeamState, captured: Captured,
                         limits: RateLimits | None) -> tuple[RateLimits, tuple[str, ...]]:
    """The rate limits to use and the state's robots, after the checks of :func:`couple` (its
    Raises)."""
    if limits is None:
        limits = _DEFAULT_LIMITS
    elif not isinstance(limits, RateLimits):
        raise ConfigError(f"limits must be a RateLimits, got {type(limits).__name__}")
    if not isinstance(state, TeamState):
        raise InvalidState(f"state must be a TeamState, got {type(state).__name__}")
    if not isinstance(captured, Captured):
        raise ModeError(f"captured must come from capture(), got {type(captured).__name__}")
    if captured.mode is not mode and captured.mode != mode:
        raise ModeError(f"captured was recorded for mode {captured.mode.label!r}, not "
                        f"{getattr(mode, 'label', mode)!r}; call capture() on mode entry")
    robots = state.robots
    if robots != captured.robots and set(robots) != set(captured.robots):
        raise InvalidState(f"state robots {list(robots)} differ from those at capture "
                           f"{list(captured.robots)}")
    if state.grasping is not captured.grasping and state.grasping != captured.grasping:
        raise ModeError(f"the grasping arms changed from {sorted(captured.grasping)} to "
                        f"{sorted(state.grasping)} since capture; call capture() again")
    return limits, robots


def _integrated_arm_target(ref: Reference, a: list[float], dt: float,
                           limits: RateLimits) -> np.ndarray:
    """Eq. (2), group 1: the driven arm's target in its base frame, its translation moved by
    ``ee_linear * a[:3] * dt`` [m]."""
    target = np.array(ref.arm_target)
    el = limits.ee_linear
    tx, ty, tz = target[:3, 3].tolist()
    target[:3, 3] = (tx + el * a[0] * dt, ty + el * a[1] * dt, tz + el * a[2] * dt)
    return _frozen(target)


def _commanded_object(a: list[float], dt: float, captured: Captured, ref: Reference,
                      limits: RateLimits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Group 4 (Eqs. 4-14): the object's target pose ``T_WO``, and the reference's integrated
    position [m] (Eq. 9: along the grasp frame's axes) and Euler angles ``(yaw, roll, pitch)``
    [rad] of the sphere in the grasp frame G."""
    R_WG = captured.command_frame
    assert R_WG is not None and captured.sphere_to_object is not None
    assert ref.object_position is not None and ref.object_angles is not None
    ol, oa = limits.object_linear, limits.object_angular
    # object_position + R_WG @ (object_linear * a[:3]) * dt
    pos = ref.object_position + R_WG @ np.array([ol * a[0], ol * a[1], ol * a[2]]) * dt
    # object_angles + (object_angular * (a[5], a[3], a[4])) * dt
    y0, r0, p0 = ref.object_angles.tolist()
    yaw, roll, pitch = y0 + oa * a[5] * dt, r0 + oa * a[3] * dt, p0 + oa * a[4] * dt
    cy, sy = math.cos(yaw), math.sin(yaw)
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    R3 = np.array([  # _rot_z(yaw), _rot_x(roll), _rot_y(pitch)
        cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0,
        1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr,
        cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp,
    ]).reshape(3, 3, 3)
    R_WS = R_WG @ R3[0] @ R3[1] @ R3[2]
    T_WO = _frozen(make_pose(R_WS @ captured.sphere_to_object, pos))
    return T_WO, _frozen(pos), _frozen(np.array([yaw, roll, pitch]))


def _ee_targets(robots: tuple[str, ...], T_WB: Mapping[str, np.ndarray], captured: Captured,
                T_WO: np.ndarray | None, driven_arm: str | None, arm_target: np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Every robot's EE target, world and in its base frame, shape (n, 4, 4) each, in robot
    order: ``T_WO @ T_OE`` for the arms that hold the object, ``T_WB @ T_BE`` for the others
    (``arm_target`` for ``driven_arm``, the arm that group 1 drives), then
    ``inverse_pose(T_WB) @ T_WE``.
    One batched product each, laid out so that every robot's result is its own product's, to
    the bit."""
    held = captured.grasps if T_WO is not None else _NO_GRASPS
    ee_in_base = captured.ee_in_base
    base_list = [T_WB[r] for r in robots]
    T_WB_all = np.array(base_list)  # (n, 4, 4)
    rights: list[np.ndarray] = []
    n_held = 0
    for r in robots:
        if r in held:
            rights.append(held[r])
            n_held += 1
        elif r == driven_arm:
            rights.append(cast(np.ndarray, arm_target))
        else:
            rights.append(ee_in_base[r])
    if n_held == len(robots):
        lefts = T_WO
    elif n_held == 0:
        lefts = T_WB_all
    else:
        lefts = np.array([T_WO if r in held else T for r, T in zip(robots, base_list)])
    ee_all = lefts @ np.array(rights)  # one 4x4 product per robot, as ``T_WO @ T_OE``
    # inverse_pose(T_WB) for every robot: [[R^T, -R^T @ p], [0, 1]]. Each -R^T is laid out
    # as inverse_pose's -R.T (column-major 3x3), and p strided as T[:3, 3]: the same BLAS
    # matrix-vector product, robot by robot
    Rt_all = T_WB_all.transpose(0, 2, 1)
    T_BW = Rt_all.copy()
    T_BW[:, :3, 3:] = -Rt_all[:, :3, :3] @ T_WB_all[:, :3, 3:]
    T_BW[:, 3] = _LAST_ROW
    ee_base_all = T_BW @ ee_all
    ee_all.setflags(write=False)  # its rows (views) are read-only, and cannot be unlocked
    ee_base_all.setflags(write=False)
    return ee_all, ee_base_all


def _couple_reference(
    mode: Mode,
    axes: np.ndarray,
    dt: float,
    state: TeamState,
    captured: Captured,
    limits: RateLimits | None = None,
) -> CouplingOutput:
    """:func:`couple` written plainly with this module's helpers, one formula per result and
    one 4x4 product per robot: the reference that :func:`couple`'s inlined, batched stages
    are held to, bit for bit. Same arguments, checks and result."""
    a = check_axes(axes)
    dt = _check_dt(dt)
    limits, _ = _check_couple_inputs(mode, state, captured, limits)
    T_WB, g, ref = state.base_poses, mode.group, captured.reference
    driven = mode.bases[0] if mode.bases and g != 4 else None
    lead_twist = limits.base_twist(a)
    T_WO = None
    if g == 1 and mode.arms:  # Eq. (2), in the arm's base frame
        target = np.array(ref.arm_target)
        target[:3, 3] += limits.ee_linear * a[:3] * dt
        ref = _evolve(ref, {"arm_target": _ro(target)})
    elif g in (2, 6):  # Eqs. (15), (19)
        T_WO = captured.object_pose
    elif g in (3, 5):  # Eq. (16), and the leader's ground frame in group 5
        T_WO = pose_from_planar(planar_pose(T_WB[mode.bases[0]])) @ captured.object_in_anchor
    elif g == 4:  # Eqs. (4)-(14)
        R_WG = captured.command_frame
        assert R_WG is not None and ref.object_position is not None
        assert ref.object_angles is not None
        pos = ref.object_position + R_WG @ (limits.object_linear * a[:3]) * dt
        ang = ref.object_angles + limits.object_angular * a[[5, 3, 4]] * dt  # yaw, roll, pitch
        R_WS = R_WG @ _rot_z(ang[0]) @ _rot_x(ang[1]) @ _rot_y(ang[2])
        T_WO = make_pose(R_WS @ captured.sphere_to_object, pos)
        ref = _evolve(ref, {"object_position": _ro(pos), "object_angles": _ro(ang)})
    twists = {r: _ro(lead_twist if r == driven else np.zeros(3)) for r in state.robots}
    followers = {}
    for f in mode.followers:  # Eqs. (17)-(18)
        rel = captured.relative_bases[f]
        twists[f] = _ro(follower_twist(lead_twist, rel))
        followers[f] = _ro(compose_planar(planar_pose(T_WB[mode.bases[0]]), rel))
    ee, ee_base = {}, {}
    for r in state.robots:
        if T_WO is not None and r in captured.grasps:
            T_WE = T_WO @ captured.grasps[r]
        elif g == 1 and mode.arms and r == mode.arms[0]:
            T_WE = T_WB[r] @ ref.arm_target
        else:
            T_WE = T_WB[r] @ captured.ee_in_base[r]
        ee[r], ee_base[r] = _ro(T_WE), _ro(inverse_pose(T_WB[r]) @ T_WE)
    ref = _evolve(ref, {"elapsed": ref.elapsed + dt})
    return CouplingOutput(
        base_twists=MappingProxyType(twists), ee_targets=MappingProxyType(ee),
        ee_targets_base=MappingProxyType(ee_base),
        object_target=None if T_WO is None else _ro(T_WO),
        follower_targets=MappingProxyType(followers),
        captured=_evolve(captured, {"reference": ref}))


__all__ = [
    "AXES",
    "Captured",
    "CouplingOutput",
    "RateLimits",
    "Reference",
    "TeamState",
    "capture",
    "check_axes",
    "compose_planar",
    "couple",
    "follower_twist",
    "inverse_pose",
    "make_pose",
    "planar_pose",
    "pose_from_planar",
    "pose_from_pos_quat",
    "pose_to_pos_quat",
    "relative_planar",
]
