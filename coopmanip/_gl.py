"""Which OpenGL backend MuJoCo gets, and whether a window can open: one place for both.

MuJoCo picks its GL backend from ``MUJOCO_GL`` when it is first imported. Only Linux has EGL;
macOS (CGL via GLFW) and Windows (WGL via GLFW) render offscreen with their default backend, and
setting ``MUJOCO_GL=egl`` there breaks MuJoCo's rendering. So the default is set on Linux only,
and only when no display is there (with one, GLFW works and also opens the viewer).

No heavy imports here: :mod:`coopmanip` calls :func:`set_default_gl` at import time.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping

#: MuJoCo backends that render offscreen only (no window, so no ``render_mode='human'``)
OFFSCREEN_BACKENDS = ("egl", "osmesa")


def has_display(environ: MutableMapping[str, str] | None = None,
                platform: str | None = None) -> bool:
    """Whether a window can open: always on macOS and Windows; on Linux (and other X11/Wayland
    systems) when ``DISPLAY`` or ``WAYLAND_DISPLAY`` is set."""
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if plat == "darwin" or plat.startswith(("win", "cygwin")):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def set_default_gl(environ: MutableMapping[str, str] | None = None,
                   platform: str | None = None) -> str | None:
    """Set ``MUJOCO_GL=egl`` on a Linux machine without a display, unless ``MUJOCO_GL`` is set.

    Returns the value it set, or ``None`` when it left the environment alone (another platform,
    a display, or a ``MUJOCO_GL`` of the user's own).
    """
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if "MUJOCO_GL" in env or not plat.startswith("linux") or has_display(env, plat):
        return None
    env["MUJOCO_GL"] = "egl"
    return "egl"


def window_problem(environ: MutableMapping[str, str] | None = None,
                   platform: str | None = None) -> str:
    """Why MuJoCo's viewer window cannot open here, or ``''`` when it can."""
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if not has_display(env, plat):
        return "there is no display (DISPLAY and WAYLAND_DISPLAY are unset)"
    backend = env.get("MUJOCO_GL", "").lower()
    if backend in OFFSCREEN_BACKENDS:
        return (f"MUJOCO_GL={backend} renders offscreen only and cannot open a window (unset "
                f"MUJOCO_GL, or set it to glfw, before coopmanip or mujoco is imported)")
    return ""


__all__ = ["OFFSCREEN_BACKENDS", "has_display", "set_default_gl", "window_problem"]
