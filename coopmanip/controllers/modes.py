"""Control modes of a team (Equation 1 of the paper) and the gamepad state machine.

Pure Python, no MuJoCo. A *mode* is one of the paper's six behaviours (its *group*) applied to
one *target*: a base, an arm, or a subset of them. :func:`enumerate_modes` lists every mode of a
scene; the position of a mode in that tuple is its id in the Gymnasium action.

Mode-group rule (the paper is inconsistent, see ``docs/modes.md``): a group is one of the six
behaviours of Table 1, whatever the team size, so a scene has at most six groups and a group
with no target in that scene (groups 2, 3 without a mobile base; 5, 6 with fewer than two) is
absent. The paper's sentence "mode groups = double the number of manipulators" gives 4 for its
own two-robot case, where Table 1 lists 6; the six behaviours do match Table 1 and the paper's
"six states representing the mode groups".

Order of the modes (the paper's: Section 3's list, Figure 9's run; bases before arms in group 1):

1. individual: every mobile base (robot order), then every arm (robot order);
2. base about fixed object: every mobile base;
3. base with object: every mobile base;
4. cooperative manipulation: every subset of >= 2 manipulators (by size, then robot order);
5. bases with object: every subset of >= 2 mobile bases (by size, then robot order);
6. bases about fixed object: the same subsets as group 5.

That gives ``(n + m) + m + m + (2^n - n - 1) + 2 (2^m - m - 1)`` modes, which is Equation (1).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from itertools import combinations

from coopmanip.errors import ModeError, UnknownNameError, choices
from coopmanip.models.config import SceneConfig, scene_preset

GROUPS: tuple[int, ...] = (1, 2, 3, 4, 5, 6)

GROUP_NAMES: dict[int, str] = {
    1: "individual",
    2: "base about fixed object",
    3: "base with object",
    4: "cooperative manipulation",
    5: "bases with object",
    6: "bases about fixed object",
}

# what the mode does with the held object
OBJECT_ROLES: tuple[str, ...] = ("none", "fixed", "coupled", "driven")
_GROUP_OBJECT: dict[int, str] = {1: "none", 2: "fixed", 3: "coupled", 4: "driven", 5: "coupled",
                                 6: "fixed"}


@dataclass(frozen=True)
class Mode:
    """One control mode of a scene.

    Attributes:
        id: position in :func:`enumerate_modes`'s tuple; the ``mode`` entry of the action.
        group: the paper's mode group, 1 to 6 (see :data:`GROUP_NAMES`).
        bases: robot names of the bases whose twist the operator drives (for groups 5 and 6
            the first is the leader, the others follow it).
        arms: robot names of the arms the mode is about: the arm the operator drives (group 1)
            or the arms that must hold the object (groups 2 to 6). Every arm that holds the
            object follows the object's target in groups 2 to 6, listed here or not.
        object: ``'none'`` (group 1 ignores the object), ``'fixed'`` (held fixed in the world:
            groups 2, 6), ``'coupled'`` (moves rigidly with the driven base, or the leader:
            groups 3, 5) or ``'driven'`` (its pose is the command: group 4).
        label: readable unique name, e.g. ``'4 bimanual r1+r2'``.
    """

    id: int
    group: int
    bases: tuple[str, ...]
    arms: tuple[str, ...]
    object: str
    label: str

    @property
    def group_name(self) -> str:
        return GROUP_NAMES[self.group]

    @property
    def needs_grasp(self) -> tuple[str, ...]:
        """Arms that must hold the object for this mode to be entered."""
        return () if self.group == 1 else self.arms

    @property
    def leader(self) -> str | None:
        """The commanded base of a formation mode (groups 5, 6), else ``None``."""
        return self.bases[0] if self.group in (5, 6) else None

    @property
    def followers(self) -> tuple[str, ...]:
        """The bases that keep their pose relative to the leader (groups 5, 6)."""
        return self.bases[1:] if self.group in (5, 6) else ()

    @property
    def robots(self) -> tuple[str, ...]:
        """Every robot name this mode refers to, in first-mention order."""
        return tuple(dict.fromkeys(self.bases + self.arms))


def _check_count_arg(name: str, value: object, low: int, high: int | None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ModeError(f"{name} must be an int, got {value!r} ({type(value).__name__})")
    top = "inf" if high is None else str(high)
    if value < low or (high is not None and value > high):
        raise ModeError(f"{name} = {value} is out of range; allowed: {low} to {top}")
    return value


def count_modes(n_manipulators: int, n_mobile_bases: int) -> int:
    """The number of control modes of a team, Equation (1) of the paper.

    ``T = sum_{k=2..n} C(n, k) + 2 sum_{k=1..m} C(m, k) + n + m``.

    Args:
        n_manipulators: n, every arm of the team, mobile or fixed; at least 2 (cooperation
            needs two).
        n_mobile_bases: m, the arms that sit on a mobile base; 0 to n.

    Raises:
        ModeError: naming the argument that is not an int in its range.
    """
    n = _check_count_arg("n_manipulators", n_manipulators, 2, None)
    m = _check_count_arg("n_mobile_bases", n_mobile_bases, 0, n)
    cooperative = sum(math.comb(n, k) for k in range(2, n + 1))
    base_subsets = sum(math.comb(m, k) for k in range(1, m + 1))
    return cooperative + 2 * base_subsets + n + m


def _subset_label(names: Sequence[str]) -> str:
    return "+".join(names)


def _modes_for(names: Sequence[str], mobile: Sequence[bool]) -> tuple[Mode, ...]:
    names = tuple(names)
    bases = tuple(n for n, mob in zip(names, mobile, strict=True) if mob)
    specs: list[tuple[int, tuple[str, ...], tuple[str, ...], str]] = []
    for b in bases:
        specs.append((1, (b,), (), f"1 base {b}"))
    for a in names:
        specs.append((1, (), (a,), f"1 arm {a}"))
    for b in bases:
        specs.append((2, (b,), (b,), f"2 base {b} about fixed object"))
    for b in bases:
        specs.append((3, (b,), (b,), f"3 base {b} with object"))
    for k in range(2, len(names) + 1):
        word = "bimanual" if k == 2 else "cooperative"
        for sub in combinations(names, k):
            specs.append((4, (), sub, f"4 {word} {_subset_label(sub)}"))
    formations = [sub for k in range(2, len(bases) + 1) for sub in combinations(bases, k)]
    for sub in formations:
        specs.append((5, sub, sub, f"5 bases {_subset_label(sub)} with object"))
    for sub in formations:
        specs.append((6, sub, sub, f"6 bases {_subset_label(sub)} about fixed object"))
    return tuple(
        Mode(id=i, group=g, bases=bs, arms=arms, object=_GROUP_OBJECT[g], label=label)
        for i, (g, bs, arms, label) in enumerate(specs)
    )


def enumerate_modes(scene: SceneConfig | str) -> tuple[Mode, ...]:
    """Every control mode of a scene, in the gamepad's order; a mode's position is its id.

    Args:
        scene: a :class:`~coopmanip.models.config.SceneConfig` or a preset name
            (``'paper-real'`` gives Table 1's 11 modes in 6 groups).

    Returns:
        ``count_modes(n, m)`` modes, n the robots (one arm each), m the mobile ones.

    Raises:
        ModeError: the scene has fewer than two manipulators (Equation (1) needs n >= 2).
        UnknownNameError: ``scene`` is a string that names no preset.
    """
    if isinstance(scene, str):
        scene = scene_preset(scene)
    if not isinstance(scene, SceneConfig):
        raise ModeError(
            f"scene must be a SceneConfig or a preset name, got {type(scene).__name__}"
        )
    if len(scene.robots) < 2:
        raise ModeError(
            f"scene {scene.name!r} has {len(scene.robots)} manipulator; control modes need at "
            "least 2 (Equation (1) holds for n >= 2)"
        )
    modes = _modes_for([r.name for r in scene.robots], [r.mobile for r in scene.robots])
    assert len(modes) == count_modes(len(scene.robots), sum(r.mobile for r in scene.robots))
    return modes


def mode_groups(modes: Sequence[Mode]) -> tuple[int, ...]:
    """The groups that have at least one mode, in cycling order (ascending)."""
    return tuple(sorted({m.group for m in modes}))


def get_mode(modes: Sequence[Mode], key: int | str | Mode) -> Mode:
    """The mode with this id (an int) or label (a str).

    Raises:
        ModeError: an id out of range (the message gives the valid range).
        UnknownNameError: a label that is not one of ``modes``' labels.
    """
    if isinstance(key, Mode):
        if key.id < len(modes) and modes[key.id] == key:
            return key
        raise ModeError(f"mode {key.label!r} (id {key.id}) is not a mode of this scene")
    if isinstance(key, str):
        for m in modes:
            if m.label == key:
                return m
        raise UnknownNameError("mode label", key, [m.label for m in modes])
    try:
        if isinstance(key, bool):
            raise TypeError
        key = operator.index(key)  # ints and numpy integers, not floats
    except TypeError:
        raise ModeError(
            f"mode must be an int id or a label, got {key!r} ({type(key).__name__})"
        ) from None
    if not 0 <= key < len(modes):
        raise ModeError(f"mode id {key} is out of range; valid ids: 0 to {len(modes) - 1}")
    return modes[key]


class ModeEvent(str, Enum):
    """Gamepad events of the mode state machine.

    ``NEXT_GROUP`` / ``PREV_GROUP``: the first target of the next / previous group that exists
    in the scene (cyclic). ``NEXT_TARGET`` / ``PREV_TARGET``: the next / previous target inside
    the current group (cyclic). ``NEXT``: the paper's single trigger, the next mode id (cyclic).
    """

    NEXT_GROUP = "next_group"
    PREV_GROUP = "prev_group"
    NEXT_TARGET = "next_target"
    PREV_TARGET = "prev_target"
    NEXT = "next"


def next_mode(modes: Sequence[Mode], current: Mode | int | str, event: ModeEvent | str) -> Mode:
    """The mode reached from ``current`` by one gamepad ``event``: a pure function.

    Entering a mode must be followed by :func:`coopmanip.controllers.coupling.capture` (the env
    does it), which records what the new mode holds fixed.

    Raises:
        ModeError: ``current`` is not a mode of ``modes``, or ``event`` is not a
            :class:`ModeEvent` (the message lists the events).
    """
    if not modes:
        raise ModeError("modes is empty; use enumerate_modes(scene)")
    mode = get_mode(modes, current)
    try:
        ev = ModeEvent(event)
    except ValueError:
        raise ModeError(
            f"unknown mode event {event!r}; valid events: {choices(e.value for e in ModeEvent)}"
        ) from None
    if ev is ModeEvent.NEXT:
        return modes[(mode.id + 1) % len(modes)]
    if ev in (ModeEvent.NEXT_TARGET, ModeEvent.PREV_TARGET):
        same = [m for m in modes if m.group == mode.group]
        i = same.index(mode)
        step = 1 if ev is ModeEvent.NEXT_TARGET else -1
        return same[(i + step) % len(same)]
    groups = mode_groups(modes)
    gi = groups.index(mode.group)
    step = 1 if ev is ModeEvent.NEXT_GROUP else -1
    target_group = groups[(gi + step) % len(groups)]
    return next(m for m in modes if m.group == target_group)


__all__ = [
    "GROUPS",
    "GROUP_NAMES",
    "OBJECT_ROLES",
    "Mode",
    "ModeEvent",
    "count_modes",
    "enumerate_modes",
    "get_mode",
    "mode_groups",
    "next_mode",
]
