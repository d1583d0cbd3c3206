"""Offscreen rendering of scenes (``MUJOCO_GL=egl`` works on the CPU)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from coopmanip.errors import UnknownNameError
from coopmanip.models.config import SceneConfig
from coopmanip.models.scene import build_scene, reset_to_start, scene_layout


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
    model.vis.global_.offwidth = max(width, model.vis.global_.offwidth)
    model.vis.global_.offheight = max(height, model.vis.global_.offheight)
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    for _ in range(int(round(settle_s / model.opt.timestep))):
        hold_pose(model, data, cfg)
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, height=height, width=width) as renderer:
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
