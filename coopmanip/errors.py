"""One exception hierarchy for coopmanip.

Every error raised for a user's mistake is a subclass of :class:`CoopManipError` and says what
was wrong and what is allowed (mink's ``InvalidFrame`` style). Use :func:`choices` to format
the list of valid options consistently.
"""

from __future__ import annotations

from collections.abc import Iterable


def choices(valid: Iterable[object]) -> str:
    """Format valid options as ``'a', 'b', 'c'`` for error messages."""
    return ", ".join(repr(v) for v in valid)


class CoopManipError(Exception):
    """Base class of every error coopmanip raises on purpose."""


class ConfigError(CoopManipError, ValueError):
    """A configuration value is invalid (scene, robot, object, controller, localisation)."""


class UnknownNameError(ConfigError, KeyError):
    """A name (preset, part, mode label, joint, ...) is not one of the known names."""

    def __init__(self, what: str, name: object, valid: Iterable[object]) -> None:
        self.what = what
        self.name = name
        self.valid = tuple(valid)
        super().__init__(f"unknown {what} {name!r}; valid {what}s: {choices(self.valid)}")

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return str(self.args[0])


class InvalidAction(CoopManipError, ValueError):
    """An action sent to the environment is malformed; the message names the field."""


class InvalidState(CoopManipError, ValueError):
    """An estimated state handed to a controller is malformed (NaN, wrong shape, ...)."""


class ModeError(CoopManipError, ValueError):
    """A control mode is out of range or needs something the scene does not have."""


class ScriptError(CoopManipError, ValueError):
    """A teleoperation script file is malformed; the message names the step and the field."""


class TrackingLost(CoopManipError, RuntimeError):
    """A localised body has been lost for longer than the configured limit."""


__all__ = [
    "CoopManipError",
    "ConfigError",
    "UnknownNameError",
    "InvalidAction",
    "InvalidState",
    "ModeError",
    "ScriptError",
    "TrackingLost",
    "choices",
]
