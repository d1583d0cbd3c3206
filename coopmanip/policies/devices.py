"""Human operators: a gamepad (SDL2 game controller through pygame) and a keyboard (the MuJoCo
viewer's key callback), their editable mapping files, and a virtual gamepad for headless runs.

Both operators give the env's action, ``{"mode": int, "axes": float32 (6,), "grip": int8 (n,)}``
and keep the mode state machine (:func:`~coopmanip.controllers.modes.next_mode`): one button
cycles the mode groups, one cycles the targets inside a group, one toggles the grip, one
resets. Axes that the current mode does not read (:func:`axes_read`) are sent as 0.

The grip button toggles the grippers of the robots the current mode names (the driven arm, the
driven base's arm, or every arm of a cooperative or formation mode): it opens them all if any is
closed, else closes them all.

Mapping files are YAML; the defaults ship in ``coopmanip/policies/mappings/`` and
:func:`load_gamepad_mapping` / :func:`load_keyboard_mapping` read a user's copy.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from coopmanip.controllers.coupling import AXES
from coopmanip.controllers.modes import GROUP_NAMES, Mode, ModeEvent, next_mode
from coopmanip.errors import ConfigError, UnknownNameError, choices
from coopmanip.policies.operator import Command
from coopmanip.validate import check_real

#: analogue inputs of an SDL2 game controller (sticks in [-1, 1], triggers in [0, 1])
ANALOG_INPUTS: tuple[str, ...] = ("leftx", "lefty", "rightx", "righty", "lefttrigger",
                                  "righttrigger")
#: buttons of an SDL2 game controller
BUTTON_INPUTS: tuple[str, ...] = ("a", "b", "x", "y", "back", "guide", "start", "leftstick",
                                  "rightstick", "leftshoulder", "rightshoulder", "dpup",
                                  "dpdown", "dpleft", "dpright")
#: what a button (or a key) can do
ACTIONS: tuple[str, ...] = ("next_group", "prev_group", "next_target", "prev_target",
                            "toggle_grip", "reset", "quit")
_MODE_EVENTS = {"next_group": ModeEvent.NEXT_GROUP, "prev_group": ModeEvent.PREV_GROUP,
                "next_target": ModeEvent.NEXT_TARGET, "prev_target": ModeEvent.PREV_TARGET}


def axes_read(mode: Mode) -> tuple[str, ...]:
    """The command axes ``mode`` reads (``docs/modes.md``, "Axes per group")."""
    if mode.group == 4:
        return AXES
    if mode.group == 1 and mode.arms:
        return ("x", "y", "z")
    return ("x", "y", "yaw")


def target_text(mode: Mode) -> str:
    """What the mode drives, in words (``'base r2'``, ``'arms r1+r2'``, ...)."""
    if mode.group == 1:
        return f"base {mode.bases[0]}" if mode.bases else f"arm {mode.arms[0]}"
    if mode.group in (2, 3):
        return f"base {mode.bases[0]} (its arm holds the object)"
    if mode.group == 4:
        return "arms " + "+".join(mode.arms)
    return "bases " + "+".join(mode.bases) + f" (leader {mode.bases[0]})"


def hud_text(mode: Mode, axes: np.ndarray, grip: Sequence[int], robots: Sequence[str],
             extra: Mapping[str, str] | None = None) -> tuple[str, str]:
    """The viewer overlay: (left column, right column), one line per row.

    Rows: the mode and its group, its target, the axes it reads with their values, the grip,
    then ``extra`` rows (e.g. the real-time factor, the recording file).
    """
    read = axes_read(mode)
    vals = "  ".join(f"{a} {float(axes[AXES.index(a)]):+.2f}" for a in read)
    rows = [
        ("mode", f"{mode.label}   [group {mode.group}: {GROUP_NAMES[mode.group]}]"),
        ("target", target_text(mode)),
        ("axes read", vals),
        ("grip", ", ".join(f"{r} {'closed' if g else 'open'}" for r, g in zip(robots, grip))),
    ]
    rows += list((extra or {}).items())
    return "\n".join(k for k, _ in rows), "\n".join(v for _, v in rows)


# ------------------------------------------------------------------------------ mappings


@dataclass(frozen=True)
class AxisTerm:
    """One input's contribution to a command axis: ``scale * value(input)``."""

    input: str
    scale: float = 1.0


@dataclass(frozen=True)
class GamepadMapping:
    """Which controller inputs make each command axis, and what each button does.

    Attributes:
        axes: command axis -> terms summed (then clipped to [-1, 1]); inputs may be analogue
            or buttons (a pressed button is 1).
        buttons: action (:data:`ACTIONS`) -> button name.
        deadzone: analogue values with ``|v| < deadzone`` read 0; the rest is rescaled so
            full deflection still gives 1.
    """

    axes: Mapping[str, tuple[AxisTerm, ...]]
    buttons: Mapping[str, str]
    deadzone: float = 0.1

    def __post_init__(self) -> None:
        for a, terms in self.axes.items():
            if a not in AXES:
                raise UnknownNameError("command axis", a, AXES)
            for t in terms:
                if t.input not in ANALOG_INPUTS + BUTTON_INPUTS:
                    raise UnknownNameError("controller input", t.input,
                                           ANALOG_INPUTS + BUTTON_INPUTS)
                if not math.isfinite(t.scale):
                    raise ConfigError(f"axes.{a}: scale must be finite, got {t.scale!r}")
        for act, b in self.buttons.items():
            if act not in ACTIONS:
                raise UnknownNameError("button action", act, ACTIONS)
            if b not in BUTTON_INPUTS:
                raise UnknownNameError("button", b, BUTTON_INPUTS)
        needed = ("next_group", "next_target", "toggle_grip", "reset")
        for need in needed:
            if need not in self.buttons:
                raise ConfigError(f"buttons.{need} is missing; the mapping needs buttons for "
                                  f"{choices(needed)}")
        check_real("GamepadMapping", "deadzone", self.deadzone, 0.0, 1.0, hi_open=True)


def _mapping_file(kind: str) -> Path:
    return Path(str(resources.files("coopmanip.policies") / "mappings" / f"{kind}.yaml"))


def _read_yaml(path: Path, what: str) -> Any:
    import yaml

    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{what} mapping file {str(path)!r} does not exist") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}:{where}: not valid YAML ({getattr(exc, 'problem', exc)})"
                          ) from None


def load_gamepad_mapping(path: str | Path | None = None) -> GamepadMapping:
    """The gamepad mapping in ``path`` (default: the shipped ``mappings/gamepad.yaml``).

    Raises:
        ConfigError: an unreadable file, or a mapping that names an unknown axis, input,
            button or action (the message lists the valid ones).
    """
    p = Path(path) if path is not None else _mapping_file("gamepad")
    doc = _read_yaml(p, "gamepad")
    if not isinstance(doc, Mapping) or set(doc) - {"axes", "buttons", "deadzone"}:
        raise ConfigError(f"{p}: a gamepad mapping is a mapping with fields 'axes', 'buttons' "
                          f"and 'deadzone'")
    axes: dict[str, tuple[AxisTerm, ...]] = {}
    for a, terms in (doc.get("axes") or {}).items():
        if not isinstance(terms, list):
            terms = [terms]
        out = []
        for t in terms:
            if isinstance(t, str):
                t = {"input": t}
            if not isinstance(t, Mapping) or "input" not in t or set(t) - {"input", "scale"}:
                raise ConfigError(f"{p}: axes.{a}: each term is {{input: NAME, scale: NUMBER}}"
                                  f", got {t!r}")
            out.append(AxisTerm(str(t["input"]), float(t.get("scale", 1.0))))
        axes[str(a)] = tuple(out)
    try:
        return GamepadMapping(axes, dict(doc.get("buttons") or {}),
                              float(doc.get("deadzone", 0.1)))
    except ConfigError as exc:
        exc.args = (f"{p}: {exc}",)  # the file's name in front; the type stays
        raise


#: GLFW key codes of the named non-printable keys (printable keys are their ASCII upper case)
GLFW_KEYS: dict[str, int] = {
    "space": 32, "escape": 256, "enter": 257, "tab": 258, "backspace": 259, "insert": 260,
    "delete": 261, "right": 262, "left": 263, "down": 264, "up": 265, "page_up": 266,
    "page_down": 267, "home": 268, "end": 269, "kp_enter": 335,
    **{f"f{i}": 289 + i for i in range(1, 13)},
    **{f"kp_{i}": 320 + i for i in range(10)},
}


def key_code(name: str) -> int:
    """The GLFW key code of a key name (``'up'``, ``'f8'``, ``'7'``, ``'k'``)."""
    n = str(name).lower()
    if n in GLFW_KEYS:
        return GLFW_KEYS[n]
    if len(n) == 1 and n.isprintable():
        return ord(n.upper())
    raise UnknownNameError("key", name, [*GLFW_KEYS, "a single printable character"])


@dataclass(frozen=True)
class KeyboardMapping:
    """Keys of the keyboard operator.

    The MuJoCo viewer reports key presses only (no releases), so axes are *latched*: each press
    of an axis key moves that axis by ``step`` (clipped to [-1, 1]) and it stays there; the stop
    keys zero every axis, and so does a mode change.

    Attributes:
        axes: command axis -> (key that increases it, key that decreases it), as key codes.
        stop: keys that zero every axis.
        buttons: action -> key code.
        step: axis change per press.
    """

    axes: Mapping[str, tuple[int, int]]
    stop: tuple[int, ...]
    buttons: Mapping[str, int]
    step: float = 0.5

    def __post_init__(self) -> None:
        for a in self.axes:
            if a not in AXES:
                raise UnknownNameError("command axis", a, AXES)
        for act in self.buttons:
            if act not in ACTIONS:
                raise UnknownNameError("key action", act, ACTIONS)
        codes = [c for pair in self.axes.values() for c in pair] + list(self.stop) + list(
            self.buttons.values())
        dup = sorted({c for c in codes if codes.count(c) > 1})
        if dup:
            raise ConfigError(f"keyboard mapping binds key code(s) {dup} twice")
        check_real("KeyboardMapping", "step", self.step, 0.0, 1.0, lo_open=True)


def load_keyboard_mapping(path: str | Path | None = None) -> KeyboardMapping:
    """The keyboard mapping in ``path`` (default: the shipped ``mappings/keyboard.yaml``)."""
    p = Path(path) if path is not None else _mapping_file("keyboard")
    doc = _read_yaml(p, "keyboard")
    if not isinstance(doc, Mapping) or set(doc) - {"axes", "stop", "buttons", "step"}:
        raise ConfigError(f"{p}: a keyboard mapping is a mapping with fields 'axes', 'stop', "
                          f"'buttons' and 'step'")
    try:
        axes = {}
        for a, keys in (doc.get("axes") or {}).items():
            if not (isinstance(keys, list) and len(keys) == 2):
                raise ConfigError(f"axes.{a} must be [increase key, decrease key], got {keys!r}")
            axes[str(a)] = (key_code(keys[0]), key_code(keys[1]))
        stop = tuple(key_code(k) for k in (doc.get("stop") or []))
        buttons = {str(k): key_code(v) for k, v in (doc.get("buttons") or {}).items()}
        return KeyboardMapping(axes, stop, buttons, float(doc.get("step", 0.5)))
    except ConfigError as exc:
        exc.args = (f"{p}: {exc}",)  # the file's name in front; the type stays
        raise


# ------------------------------------------------------------------------------ backends


class GamepadBackend(Protocol):
    """Something that reads a controller: every input's value now (missing inputs read 0)."""

    def poll(self) -> Mapping[str, float]: ...

    def close(self) -> None: ...


class SDLGamepad:
    """The first SDL2 game controller, through pygame (extra ``teleop``).

    Raises:
        ConfigError: pygame is missing, or no game controller is connected.
    """

    def __init__(self, index: int = 0) -> None:
        import os

        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # no window of our own
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        try:
            import pygame
            from pygame._sdl2 import controller
        except ImportError as exc:
            raise ConfigError("the gamepad needs pygame: pip install 'coopmanip[teleop]'"
                              ) from exc
        pygame.display.init()
        controller.init()
        if controller.get_count() <= index:
            raise ConfigError(f"no game controller found (SDL2 sees {controller.get_count()}); "
                              f"connect one, or use --device keyboard")
        self._pg = pygame
        self._c = controller.Controller(index)
        self._axes = {n: getattr(pygame, f"CONTROLLER_AXIS_{c}") for n, c in (
            ("leftx", "LEFTX"), ("lefty", "LEFTY"), ("rightx", "RIGHTX"), ("righty", "RIGHTY"),
            ("lefttrigger", "TRIGGERLEFT"), ("righttrigger", "TRIGGERRIGHT"))}
        self._buttons = {n: getattr(pygame, f"CONTROLLER_BUTTON_{n.upper()}")
                         for n in BUTTON_INPUTS if not n.startswith("dp")}
        self._buttons.update({n: getattr(pygame, f"CONTROLLER_BUTTON_DPAD_{n[2:].upper()}")
                              for n in BUTTON_INPUTS if n.startswith("dp")})
        self.name = self._c.name

    def poll(self) -> dict[str, float]:
        self._pg.event.pump()
        # SDL sticks: -32768..32767 (y down positive); triggers: 0..32767
        out = {n: max(-1.0, self._c.get_axis(a) / 32767.0) for n, a in self._axes.items()}
        out.update({n: float(bool(self._c.get_button(b))) for n, b in self._buttons.items()})
        return out

    def close(self) -> None:
        self._c.quit()


@dataclass
class VirtualGamepad:
    """A headless game controller for tests and scripted sessions.

    ``set(input, value)`` holds a value until changed; ``tap(button)`` presses a button for
    exactly one poll. ``events`` (optional) schedules both by poll count: a list of
    ``(poll index, {input: value}, [buttons to tap])``.
    """

    events: Sequence[tuple[int, Mapping[str, float], Sequence[str]]] = ()
    _held: dict[str, float] = field(default_factory=dict)
    _taps: collections.deque = field(default_factory=collections.deque)
    _polls: int = 0

    def set(self, name: str, value: float) -> None:
        if name not in ANALOG_INPUTS + BUTTON_INPUTS:
            raise UnknownNameError("controller input", name, ANALOG_INPUTS + BUTTON_INPUTS)
        self._held[name] = float(value)

    def tap(self, *buttons: str) -> None:
        for b in buttons:
            if b not in BUTTON_INPUTS:
                raise UnknownNameError("button", b, BUTTON_INPUTS)
        self._taps.append(tuple(buttons))

    def poll(self) -> dict[str, float]:
        for k, values, taps in self.events:
            if k == self._polls:
                for n, v in values.items():
                    self.set(n, v)
                if taps:
                    self.tap(*taps)
        self._polls += 1
        out = dict(self._held)
        if self._taps:
            for b in self._taps.popleft():
                out[b] = 1.0
        return out

    def close(self) -> None:
        pass


def load_virtual_input(path: str | Path, control_dt: float) -> tuple[VirtualGamepad, float]:
    """A :class:`VirtualGamepad` from an input file, and the session's end [s].

    The file::

        end: 6.0                     # [s]
        events:
          - {time: 0.0, set: {lefty: -0.5}}
          - {time: 1.0, tap: [b]}    # a button pressed for one control step
    """
    p = Path(path)
    doc = _read_yaml(p, "virtual input")
    if not isinstance(doc, Mapping) or "end" not in doc or set(doc) - {"end", "events"}:
        raise ConfigError(f"{p}: a virtual input file has fields 'end' [s] and 'events'")
    events = []
    for i, ev in enumerate(doc.get("events") or []):
        if not isinstance(ev, Mapping) or "time" not in ev or set(ev) - {"time", "set", "tap"}:
            raise ConfigError(f"{p}: events[{i}] must have 'time' and 'set' and/or 'tap', got "
                              f"{ev!r}")
        k = int(round(float(ev["time"]) / control_dt))
        events.append((k, dict(ev.get("set") or {}), list(ev.get("tap") or [])))
    pad = VirtualGamepad(events)
    for _, values, taps in events:  # check names now, not mid-session
        for n in values:
            if n not in ANALOG_INPUTS + BUTTON_INPUTS:
                raise UnknownNameError("controller input", n, ANALOG_INPUTS + BUTTON_INPUTS)
        for b in taps:
            if b not in BUTTON_INPUTS:
                raise UnknownNameError("button", b, BUTTON_INPUTS)
    return pad, float(doc["end"])


# ------------------------------------------------------------------------------ operators


class _ModeGripState:
    """The mode state machine and the grip shared by both operators."""

    def __init__(self, modes: Sequence[Mode], robots: Sequence[str], mode: int = 0) -> None:
        self.modes = tuple(modes)
        self.robots = tuple(robots)
        self.mode = self.modes[mode]
        self.grip = np.zeros(len(self.robots), dtype=np.int8)

    def sync(self, grasped: Sequence[int]) -> None:
        """Take the grip from the env (after a reset)."""
        self.grip = np.asarray(grasped, dtype=np.int8).copy()

    def apply(self, action: str) -> str | None:
        if action in _MODE_EVENTS:
            new = next_mode(self.modes, self.mode, _MODE_EVENTS[action])
            changed = new.id != self.mode.id
            self.mode = new
            return "mode" if changed else None
        if action == "toggle_grip":
            idx = [self.robots.index(r) for r in self.mode.robots]
            close = not any(self.grip[i] for i in idx)
            for i in idx:
                self.grip[i] = 1 if close else 0
            return "grip"
        return action  # reset, quit

    def action(self, axes: np.ndarray) -> dict[str, Any]:
        read = axes_read(self.mode)
        a = np.array([axes[i] if name in read else 0.0 for i, name in enumerate(AXES)],
                     dtype=np.float32)
        return {"mode": self.mode.id, "axes": np.clip(a, -1.0, 1.0),
                "grip": self.grip.copy()}


class _DeviceOperator:
    """What the gamepad and keyboard operators share: the mode and grip they hold, and the
    :class:`~coopmanip.policies.operator.Operator` interface (the observation is not read: a
    person looks at the scene)."""

    state: _ModeGripState

    @property
    def mode(self) -> Mode:
        return self.state.mode

    @property
    def grip(self) -> np.ndarray:
        return self.state.grip

    def reset(self, obs: Mapping[str, Any], info: Mapping[str, Any] | None = None) -> None:
        """A new episode: take the grip from the observation's ``grasped``."""
        self.sync(obs["grasped"])

    def sync(self, grasped: Sequence[int]) -> None:
        self.state.sync(grasped)


class GamepadOperator(_DeviceOperator):
    """Sticks and triggers give the six axes of the current mode; buttons cycle mode groups and
    targets, toggle the grip and reset (edges: one press, one event).

    Args:
        modes: the scene's modes (``env.modes``).
        robots: robot names in grip order.
        backend: :class:`SDLGamepad`, :class:`VirtualGamepad` or anything with ``poll()``.
        mapping: default: the shipped mapping.
        mode: the starting mode id.
    """

    def __init__(self, modes: Sequence[Mode], robots: Sequence[str], backend: GamepadBackend,
                 mapping: GamepadMapping | None = None, mode: int = 0) -> None:
        self.state = _ModeGripState(modes, robots, mode)
        self.backend = backend
        self.mapping = mapping or load_gamepad_mapping()
        self._down: set[str] = set()
        self.axes = np.zeros(6)

    def _value(self, values: Mapping[str, float], name: str) -> float:
        v = float(values.get(name, 0.0))
        if name in ANALOG_INPUTS:
            dz = self.mapping.deadzone
            mag = abs(v)
            v = 0.0 if mag < dz else math.copysign((mag - dz) / (1.0 - dz), v)
        return v

    def act(self, obs: Mapping[str, Any] | None = None) -> Command:
        values = self.backend.poll()
        axes = np.zeros(6)
        for a, terms in self.mapping.axes.items():
            axes[AXES.index(a)] = sum(t.scale * self._value(values, t.input) for t in terms)
        self.axes = np.clip(axes, -1.0, 1.0)
        pressed = {b for b in BUTTON_INPUTS if values.get(b, 0.0) > 0.5}
        edges = pressed - self._down
        self._down = pressed
        events = []
        for act in ACTIONS:  # a fixed order: simultaneous presses resolve the same way
            b = self.mapping.buttons.get(act)
            if b is not None and b in edges:
                ev = self.state.apply(act)
                if ev:
                    events.append(ev)
        return Command(self.state.action(self.axes), tuple(events))

    def close(self) -> None:
        self.backend.close()


class KeyboardOperator(_DeviceOperator):
    """Keys of the MuJoCo viewer drive the six axes (latched, see :class:`KeyboardMapping`) and
    the mode, grip and reset buttons.

    Pass :meth:`on_key` as ``key_callback`` to ``mujoco.viewer.launch_passive``; it may be
    called from the viewer's thread (it only queues the key). Tests call it directly.
    """

    def __init__(self, modes: Sequence[Mode], robots: Sequence[str],
                 mapping: KeyboardMapping | None = None, mode: int = 0) -> None:
        self.state = _ModeGripState(modes, robots, mode)
        self.mapping = mapping or load_keyboard_mapping()
        self._keys: collections.deque[int] = collections.deque()
        self.axes = np.zeros(6)
        self._axis_of = {}
        for a, (up, down) in self.mapping.axes.items():
            self._axis_of[up] = (AXES.index(a), +1.0)
            self._axis_of[down] = (AXES.index(a), -1.0)
        self._button_of = {code: act for act, code in self.mapping.buttons.items()}

    def sync(self, grasped: Sequence[int]) -> None:
        self.state.sync(grasped)
        self.axes = np.zeros(6)

    def on_key(self, keycode: int) -> None:
        self._keys.append(int(keycode))

    def act(self, obs: Mapping[str, Any] | None = None) -> Command:
        events = []
        while self._keys:
            code = self._keys.popleft()
            if code in self._axis_of:
                i, sign = self._axis_of[code]
                self.axes[i] = float(np.clip(self.axes[i] + sign * self.mapping.step, -1, 1))
            elif code in self.mapping.stop:
                self.axes[:] = 0.0
            elif code in self._button_of:
                ev = self.state.apply(self._button_of[code])
                if ev == "mode":
                    self.axes[:] = 0.0  # a latched command must not carry into a new mode
                if ev:
                    events.append(ev)
        return Command(self.state.action(self.axes), tuple(events))

    def close(self) -> None:
        pass


Operator = GamepadOperator | KeyboardOperator
OperatorFactory = Callable[[Sequence[Mode], Sequence[str]], Operator]

__all__ = [
    "ACTIONS",
    "ANALOG_INPUTS",
    "BUTTON_INPUTS",
    "AxisTerm",
    "Command",
    "GLFW_KEYS",
    "GamepadBackend",
    "GamepadMapping",
    "GamepadOperator",
    "KeyboardMapping",
    "KeyboardOperator",
    "SDLGamepad",
    "VirtualGamepad",
    "axes_read",
    "hud_text",
    "key_code",
    "load_gamepad_mapping",
    "load_keyboard_mapping",
    "load_virtual_input",
    "target_text",
]
