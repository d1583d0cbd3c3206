"""coopmanip: teams of mobile and fixed manipulators holding one rigid object, in MuJoCo.

The public surface is ``__all__``. Importing the package is cheap: submodules load on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> module that defines it
_EXPORTS: dict[str, str] = {
    # errors
    "CoopManipError": "coopmanip.errors",
    "ConfigError": "coopmanip.errors",
    "UnknownNameError": "coopmanip.errors",
    "InvalidAction": "coopmanip.errors",
    "InvalidState": "coopmanip.errors",
    "ModeError": "coopmanip.errors",
    "ScriptError": "coopmanip.errors",
    "TrackingLost": "coopmanip.errors",
    # models
    "SceneConfig": "coopmanip.models.config",
    "RobotConfig": "coopmanip.models.config",
    "ObjectConfig": "coopmanip.models.config",
    "CustomRobot": "coopmanip.models.config",
    "scene_preset": "coopmanip.models.config",
    "PRESETS": "coopmanip.models.config",
    "build_scene": "coopmanip.models.scene",
    "build_spec": "coopmanip.models.scene",
    "scene_layout": "coopmanip.models.scene",
    "reset_to_start": "coopmanip.models.scene",
}

__all__ = sorted([*_EXPORTS, "__version__"])


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'coopmanip' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
