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


#: installed Python packages that embed their own LLVM: loaded after a software GL context
#: (Mesa's llvmpipe, which has its own LLVM), they crash the process
LLVM_PACKAGES = ("triton",)


def load_llvm_packages() -> tuple[str, ...]:
    """Load :data:`LLVM_PACKAGES` that are installed, if ``MUJOCO_GL`` is a software backend
    (``egl``, ``osmesa``); nothing for a GLFW (display) backend. Returns those it loaded."""
    import importlib
    import importlib.util
    import sys

    if os.environ.get("MUJOCO_GL", "").lower() not in OFFSCREEN_BACKENDS:
        return ()
    loaded = []
    for name in LLVM_PACKAGES:
        if name in sys.modules:
            continue
        try:
            if importlib.util.find_spec(name) is None:
                continue
            importlib.import_module(name)
        except Exception:  # a broken optional package must not stop rendering
            continue
        loaded.append(name)
    return tuple(loaded)


def _mesa_llvm_loaded() -> bool:
    """Whether this process has loaded Mesa's software GL with its LLVM (Linux: from the
    process's memory map; elsewhere: not known, taken as no)."""
    try:
        with open("/proc/self/maps") as f:
            maps = f.read()
    except OSError:
        return False
    return "libLLVM" in maps or "swrast_dri" in maps or "libgallium" in maps


def check_llvm_order() -> None:
    """Before RLlib: its torch loads triton, which embeds LLVM, and a software GL context
    (``MUJOCO_GL=egl`` or ``osmesa`` on the CPU) loads Mesa's; triton second crashes the
    process. Loads triton now if Mesa's GL is not loaded yet; if it is, raises
    :class:`ConfigError` saying how to order things, instead of the process crashing."""
    import importlib.util
    import sys

    if os.environ.get("MUJOCO_GL", "").lower() not in OFFSCREEN_BACKENDS:
        return
    if not any(name not in sys.modules and importlib.util.find_spec(name) is not None
               for name in LLVM_PACKAGES):
        return
    if _mesa_llvm_loaded():
        from coopmanip.errors import ConfigError

        raise ConfigError("RLlib's torch loads triton, which crashes a process that has "
                          "already made a software GL context (MUJOCO_GL=egl/osmesa): call "
                          "coopmanip.render.prepare_software_gl() before the first render, or "
                          "run coopmanip train --backend rllib in a process of its own")
    load_llvm_packages()
