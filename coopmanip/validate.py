"""Field checks for the config dataclasses: one message format for every config.

Each check returns the value (as a float, int or bool) or raises
:class:`~coopmanip.errors.ConfigError` naming the field as ``Owner.field``, the value given and
what is allowed::

    TrackerConfig.rate_hz = 0.0 is out of range; allowed: 0 < rate_hz <= 2000 [Hz]
    GraspConfig.force_limit = True is not a real number; allowed: force_limit > 0 [N]
    FormationGains.ki_yaw = nan is not finite; allowed: 0 <= ki_yaw <= 1000 [1/s^2]

Configs call them from ``__post_init__``. This module imports nothing from coopmanip but
:mod:`coopmanip.errors`, so that every config (models, controllers, localisation, tasks,
policies) can use it without an import cycle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from numbers import Integral, Real
from typing import cast

from coopmanip.errors import ConfigError


def allowed(name: str, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
            hi_open: bool = False, unit: str = "") -> str:
    """The allowed range of field ``name`` in words, e.g. ``'0 < rate_hz <= 2000 [Hz]'``."""
    has_lo, has_hi = math.isfinite(lo), math.isfinite(hi)
    if has_lo and has_hi:
        text = (f"{lo:g} {'<' if lo_open else '<='} {name} "
                f"{'<' if hi_open else '<='} {hi:g}")
    elif has_lo:
        text = f"{name} {'>' if lo_open else '>='} {lo:g}"
    elif has_hi:
        text = f"{name} {'<' if hi_open else '<='} {hi:g}"
    else:
        text = "a finite number"
    return f"{text} {unit}".rstrip()


def _is_real(value: object) -> bool:
    # bool is an int to Python, never a quantity here; numpy's floats and ints are Reals (and
    # numpy's bool is not)
    return isinstance(value, Real) and not isinstance(value, bool)


def check_real(owner: str, name: str, value: object, lo: float = -math.inf,
               hi: float = math.inf, *, lo_open: bool = False, hi_open: bool = False,
               unit: str = "") -> float:
    """``value`` as a finite float in the range ``lo .. hi``.

    Args:
        owner: the config's class name (the message says ``owner.name``).
        name: the field's name.
        value: what was given.
        lo, hi: the bounds (``-inf``, ``inf``: none; a finite value is required either way).
        lo_open, hi_open: the bound itself is not allowed.
        unit: appended to the allowed range, e.g. ``'[m]'``.

    Raises:
        ConfigError: not a real number (``bool`` is not one), not finite, or out of range.
    """
    rng = allowed(name, lo, hi, lo_open=lo_open, hi_open=hi_open, unit=unit)
    if not _is_real(value):
        raise ConfigError(f"{owner}.{name} = {value!r} is not a real number; allowed: {rng}")
    v = float(value)  # type: ignore[arg-type]
    if not math.isfinite(v):
        raise ConfigError(f"{owner}.{name} = {value!r} is not finite; allowed: {rng}")
    if not ((v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)):
        raise ConfigError(f"{owner}.{name} = {value!r} is out of range; allowed: {rng}")
    return v


def check_int(owner: str, name: str, value: object, lo: float = -math.inf,
              hi: float = math.inf) -> int:
    """``value`` as an int in ``lo .. hi`` (inclusive); ``bool`` and floats are refused.

    Raises:
        ConfigError: naming ``owner.name``, the value and the allowed range.
    """
    rng = allowed(name, lo, hi)
    if not isinstance(value, Integral) or isinstance(value, bool):
        raise ConfigError(f"{owner}.{name} = {value!r} is not an integer; allowed: {rng}")
    v = int(value)
    if not lo <= v <= hi:
        raise ConfigError(f"{owner}.{name} = {value!r} is out of range; allowed: {rng}")
    return v


def check_bool(owner: str, name: str, value: object) -> bool:
    """``value`` if it is ``True`` or ``False`` (not 0, 1 or a string).

    Raises:
        ConfigError: naming ``owner.name`` and the value.
    """
    if not isinstance(value, bool):
        raise ConfigError(f"{owner}.{name} must be True or False, got {value!r}")
    return value


def is_sequence(value: object, n: int) -> bool:
    """Whether ``value`` is a sized, indexable sequence of ``n`` entries (a tuple, a list, a
    numpy array) and not a string."""
    return (not isinstance(value, (str, bytes)) and hasattr(value, "__len__")
            and hasattr(value, "__getitem__") and len(value) == n)  # type: ignore[arg-type]


def check_interval(owner: str, name: str, value: object, lo: float = -math.inf,
                   hi: float = math.inf, *, unit: str = "") -> tuple[float, float]:
    """``value`` as a ``(min, max)`` pair of finite floats with ``lo <= min <= max <= hi``.

    Raises:
        ConfigError: not a pair, an entry that is not a finite real number, ``min > max``, or
            an entry out of range; the message names ``owner.name`` and the value.
    """
    bounds = "min <= max"
    if math.isfinite(lo):
        bounds = f"{lo:g} <= {bounds}"
    if math.isfinite(hi):
        bounds = f"{bounds} <= {hi:g}"
    rng = f"(min, max) with {bounds} {unit}".rstrip()
    # any sized, indexable pair (a tuple, a list, a numpy array), not a string
    if not is_sequence(value, 2):
        raise ConfigError(f"{owner}.{name} = {value!r} is not a pair; allowed: {rng}")
    pair = cast(Sequence[object], value)
    a = check_real(owner, f"{name}[0]", pair[0], lo, hi, unit=unit)
    b = check_real(owner, f"{name}[1]", pair[1], lo, hi, unit=unit)
    if a > b:
        raise ConfigError(f"{owner}.{name} = {value!r} has min > max; allowed: {rng}")
    return a, b


__all__ = ["allowed", "check_bool", "check_int", "check_interval", "check_real", "is_sequence",
           "positive_int"]


def positive_int(text: str) -> int:
    """An ``argparse`` type: ``text`` as an integer >= 1 (the CLI's counts: steps, episodes)."""
    import argparse

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return v
