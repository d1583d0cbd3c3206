"""coopmanip: teams of mobile and fixed manipulators holding one rigid object, in MuJoCo.

The public surface is ``__all__``. Importing the package is cheap: submodules load on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

from coopmanip._gl import set_default_gl

# headless Linux: MuJoCo picks its GL backend when it is first imported; without a display,
# offscreen EGL is the one that works (only Linux has EGL: macOS and Windows keep MuJoCo's
# default; set MUJOCO_GL yourself to choose another)
set_default_gl()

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
    # modes and coupling
    "count_modes": "coopmanip.controllers.modes",
    "enumerate_modes": "coopmanip.controllers.modes",
    "next_mode": "coopmanip.controllers.modes",
    "Mode": "coopmanip.controllers.modes",
    "ModeEvent": "coopmanip.controllers.modes",
    "RateLimits": "coopmanip.controllers.coupling",
    "get_mode": "coopmanip.controllers.modes",
    "mode_groups": "coopmanip.controllers.modes",
    "TeamState": "coopmanip.controllers.coupling",
    "Captured": "coopmanip.controllers.coupling",
    "CouplingOutput": "coopmanip.controllers.coupling",
    "capture": "coopmanip.controllers.coupling",
    "couple": "coopmanip.controllers.coupling",
    # localisation and formation
    "TrackerConfig": "coopmanip.localisation",
    "Dropout": "coopmanip.localisation",
    "make_localiser": "coopmanip.localisation",
    "FormationGains": "coopmanip.controllers.formation",
    "FormationController": "coopmanip.controllers.formation",
    # environments
    "CoopManipEnv": "coopmanip.envs.teleop_env",
    "CarryParams": "coopmanip.envs.tasks",
    "ReorientParams": "coopmanip.envs.tasks",
    "SingleMode": "coopmanip.envs.wrappers",
    "DiscreteCommands": "coopmanip.envs.wrappers",
    "FlatObservation": "coopmanip.envs.wrappers",
    "write_mp4": "coopmanip.envs.video",
    # operators
    "replay": "coopmanip.experiments.replay",
    "load_script": "coopmanip.policies.script",
    "ScriptedOperator": "coopmanip.policies.script",
    "GamepadOperator": "coopmanip.policies.devices",
    "KeyboardOperator": "coopmanip.policies.devices",
    # registries: a new task or robot part is one class (or spec) and one call
    "register_task": "coopmanip.envs.tasks",
    "register_base": "coopmanip.models.robots",
    "register_arm": "coopmanip.models.robots",
    "BaseSpec": "coopmanip.models.robots",
    "ArmSpec": "coopmanip.models.robots",
    "Task": "coopmanip.envs.tasks",
    "VirtualGamepad": "coopmanip.policies.devices",
}

#: Gymnasium ids of the built-in tasks -> (task, max episode steps at the default 20 Hz);
#: registered here without importing the env (the tasks' own ``register_task`` says the same,
#: and a test holds the two equal)
ENV_IDS = {
    "coopmanip/Teleop-v0": ("teleop", None),
    "coopmanip/Carry-v0": ("carry", 1200),
    "coopmanip/Reorient-v0": ("reorient", 400),
    "coopmanip/Transport-v0": ("transport", 1200),
}

__all__ = sorted([*_EXPORTS, "__version__", "ENV_IDS"])


def _register() -> None:
    # registering is cheap: the env module is imported only by gymnasium.make
    from gymnasium.envs.registration import register, registry

    for env_id, (task, steps) in ENV_IDS.items():
        if env_id not in registry:
            # the task owns its tracking volume (Carry's hall: coopmanip.envs.tasks.CARRY_VOLUME)
            kwargs: dict[str, Any] = {"task": task}
            register(id=env_id, entry_point="coopmanip.envs.teleop_env:CoopManipEnv",
                     kwargs=kwargs, max_episode_steps=steps)


_register()


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'coopmanip' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
