"""Offscreen rendering of scenes (``MUJOCO_GL=egl`` works on the CPU)."""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path

import mujoco
import numpy as np

from coopmanip.errors import UnknownNameError
from coopmanip.models.config import SceneConfig
from coopmanip.models.scene import build_scene, reset_to_start, scene_layout

# Python packages that carry their own copy of LLVM. Mesa's software GL (llvmpipe, behind
# MUJOCO_GL=egl or osmesa on a machine without a GPU driver) loads another; whichever of the two
# loads second crashes the process (SIGSEGV) when it is the Python package. torch's optimisers
# import torch._dynamo, which imports triton, so rendering a video and then training in one
# process would crash. Loading the package first is safe both ways.
_LLVM_PACKAGES = ("triton",)


def prepare_software_gl() -> tuple[str, ...]:
    """Load the installed Python packages that embed LLVM before the first software GL context.

    Called by every offscreen renderer coopmanip creates; call it yourself before creating a
    ``mujoco.Renderer`` of your own in a process that may later import torch's optimisers.
    Does nothing for a GLFW (display) backend. Returns the packages it loaded.
    """
    if os.environ.get("MUJOCO_GL", "").lower() not in ("egl", "osmesa"):
        return ()
    loaded = []
    for name in _LLVM_PACKAGES:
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


def offscreen_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A ``mujoco.Renderer`` of ``height`` x ``width`` pixels, safe beside torch (see
    :func:`prepare_software_gl`); the model's offscreen buffer is enlarged to fit."""
    prepare_software_gl()
    model.vis.global_.offwidth = max(width, model.vis.global_.offwidth)
    model.vis.global_.offheight = max(height, model.vis.global_.offheight)
    return mujoco.Renderer(model, height=height, width=width)


def hold_pose(model: mujoco.MjModel, data: mujoco.MjData, cfg: SceneConfig | str) -> None:
    """A plain joint PD hold of every leg at its standing pose (torque motors), for stills.

    Arms hold through their position servos (their ctrl is the start keyframe's).
    """
    layout = scene_layout(cfg)
    for rl in layout.robots:
        for jname, aname, q0 in zip(rl.leg_joints, rl.leg_actuators, rl.leg_home):
            j = model.joint(jname)
            q = data.qpos[j.qposadr[0]]
            dq = data.qvel[j.dofadr[0]]
            data.ctrl[model.actuator(aname).id] = 200.0 * (q0 - q) - 5.0 * dq


def render_still(cfg: SceneConfig | str, out: str | Path, width: int = 960, height: int = 720,
                 camera: str = "team", settle_s: float = 0.0) -> np.ndarray:
    """Render the scene's start state (optionally after ``settle_s`` of simulation) to a PNG.

    Returns the image, (height, width, 3) uint8.
    """
    model = build_scene(cfg)
    names = [model.camera(i).name for i in range(model.ncam)]
    if camera not in names:
        raise UnknownNameError("camera", camera, names)
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    for _ in range(int(round(settle_s / model.opt.timestep))):
        hold_pose(model, data, cfg)
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    with offscreen_renderer(model, height, width) as renderer:
        renderer.update_scene(data, camera=camera)
        img = renderer.render()
    write_png(out, img)
    return img


def write_png(path: str | Path, img: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 image to ``path`` as PNG."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path)
