"""Offscreen rendering of scenes (``MUJOCO_GL=egl`` works on the CPU)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from coopmanip._gl import load_llvm_packages
from coopmanip.errors import UnknownNameError
from coopmanip.models.config import SceneConfig
from coopmanip.models.scene import build_scene, reset_to_start, scene_layout


def prepare_software_gl() -> tuple[str, ...]:
    """Load the installed Python packages that embed LLVM before the first software GL context.

    Mesa's software GL (llvmpipe, behind ``MUJOCO_GL=egl`` or ``osmesa`` on a machine without a
    GPU driver) loads its own LLVM; whichever of the two loads second crashes the process
    (SIGSEGV) when it is the Python package. torch's optimisers import ``torch._dynamo``, which
    imports triton, so rendering a video and then training in one process would crash; loading
    the package first is safe both ways. Called by every offscreen renderer coopmanip creates;
    call it yourself before creating a ``mujoco.Renderer`` of your own in a process that may
    later import torch's optimisers. Does nothing for a GLFW (display) backend. Returns the
    packages it loaded (:func:`coopmanip._gl.load_llvm_packages`).
    """
    return load_llvm_packages()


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


_BASE_CANDIDATES = ((0.5, 0, 0, 0, 0, 0), (-0.5, 0, 0, 0, 0, 0), (0, 0.5, 0, 0, 0, 0),
                    (0, 0, 0, 0, 0, 0.5))
#: the stick commands a mode group's panel of :func:`render_modes` tries, in order, each held
#: for its ``seconds``: the first that moves an EE or a base by :data:`PANEL_MOVED_M` is drawn
#: (a command the team holds at an arm's reach would show nothing). Group 1 drives one arm
#: from the free start, the object on its stand and the grippers open (a hand that holds the
#: object with others is held still).
MODE_PANEL_AXES = {1: ((1.0, 0, 0, 0, 0, 0), (0, 0, 1.0, 0, 0, 0), (0, 1.0, 0, 0, 0, 0)),
                   2: _BASE_CANDIDATES, 3: _BASE_CANDIDATES,
                   4: ((0, 0, 0, 1.0, 0, 0), (0, 0, 0, -1.0, 0, 0), (0, 0, 0, 0, 0, 1.0)),
                   5: _BASE_CANDIDATES, 6: _BASE_CANDIDATES}
#: how far an EE or a base must move for a panel's command to be drawn [m]
PANEL_MOVED_M = 0.02
#: the start pose's opacity in a :func:`render_modes` panel
START_ALPHA = 0.3


def render_over(renderer: mujoco.Renderer, model: mujoco.MjModel, data: mujoco.MjData,
                before: mujoco.MjData, camera: str, alpha: float,
                opt: mujoco.MjvOption | None = None,
                pert: mujoco.MjvPerturb | None = None) -> np.ndarray:
    """The scene of ``data`` with the moving bodies of ``before`` drawn over it at opacity
    ``alpha`` (0: not drawn), from ``camera``; (H, W, 3) uint8."""
    renderer.update_scene(data, camera=camera)
    scene = renderer.scene
    first = scene.ngeom
    mujoco.mjv_addGeoms(model, before, opt or mujoco.MjvOption(), pert or mujoco.MjvPerturb(),
                        mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
    for i in range(first, scene.ngeom):
        scene.geoms[i].rgba[3] *= alpha
    return renderer.render().copy()


def _panel_mode(modes: tuple, group: int):  # noqa: ANN202 - a Mode
    """The mode a group's panel shows: an arm mode for group 1 (the arm moves visibly), the mode
    with the most bases for 5 and 6, else the group's first."""
    of = [m for m in modes if m.group == group]
    if group == 1:
        arm = [m for m in of if m.arms and not m.bases]
        return arm[0] if arm else of[0]
    if group in (5, 6):
        return max(of, key=lambda m: len(m.bases))
    return of[0]


def render_modes(cfg: SceneConfig | str, out: str | Path, *, width: int = 480,
                 height: int = 360, seconds: float = 1.5, camera: str = "team",
                 base_fidelity: str = "ideal") -> list[dict]:
    """The paper's Figure 3 for a scene: one panel per mode group the scene has, each showing
    the team at the start (translucent) and after ``seconds`` of one command in a mode of that
    group (solid), composed into one PNG at ``out``.

    Each panel runs the env from its grasped start (ground-truth poses, ``base_fidelity``) with
    the first of :data:`MODE_PANEL_AXES` of its group that moves the team. Returns, per panel,
    the group, the mode's label, the command and how far each robot's EE and base moved [m].

    Raises:
        UnknownNameError: an unknown camera.
        ConfigError: a bad scene, size or duration.
    """
    from coopmanip.controllers.modes import GROUP_NAMES
    from coopmanip.envs.teleop_env import CoopManipEnv
    from coopmanip.errors import ConfigError
    from coopmanip.validate import check_int, check_real

    check_int("render_modes", "width", width, 16, 4096)
    check_int("render_modes", "height", height, 16, 4096)
    check_real("render_modes", "seconds", seconds, 0.0, 60.0, lo_open=True, unit="[s]")
    env = CoopManipEnv(scene=cfg, base_fidelity=base_fidelity, localisation="ground-truth")
    free = CoopManipEnv(scene=cfg, base_fidelity=base_fidelity, localisation="ground-truth",
                        start="free")
    try:
        m = env.model
        names = [m.camera(i).name for i in range(m.ncam)]
        if camera not in names:
            raise UnknownNameError("camera", camera, names)
        groups = sorted({md.group for md in env.modes})
        if not groups:  # pragma: no cover - every scene has group 1
            raise ConfigError("the scene has no modes to draw")
        steps = max(1, int(round(seconds / env.control_dt)))
        n = len(env.layout.robots)
        ee = [m.site(r.ee_site).id for r in env.layout.robots]
        bases = [m.body(r.base_body).id for r in env.layout.robots]
        panels, info = [], []
        opt, pert = mujoco.MjvOption(), mujoco.MjvPerturb()
        with offscreen_renderer(m, height, width) as renderer:
            for g in groups:
                mode = _panel_mode(env.modes, g)
                run = free if g == 1 else env
                grip = np.zeros(n, np.int8) if g == 1 else np.ones(n, np.int8)
                for cand in MODE_PANEL_AXES[g]:
                    run.reset(seed=0, options={"mode": mode.id})
                    start = mujoco.MjData(run.model)
                    start.qpos[:] = run.data.qpos
                    mujoco.mj_forward(run.model, start)
                    axes = np.asarray(cand, np.float32)
                    action = {"mode": mode.id, "axes": axes, "grip": grip}
                    end = ""
                    for _ in range(steps):
                        _, _, terminated, _, step_info = run.step(action)
                        if terminated:
                            end = step_info["termination"]
                            break
                    ee_moved = [float(np.linalg.norm(run.data.site_xpos[s]
                                                     - start.site_xpos[s])) for s in ee]
                    base_moved = [float(np.linalg.norm(run.data.xpos[b][:2]
                                                       - start.xpos[b][:2])) for b in bases]
                    if max(ee_moved + base_moved) >= PANEL_MOVED_M:
                        break
                panels.append(render_over(renderer, run.model, run.data, start, camera,
                                          START_ALPHA, opt, pert))
                info.append({
                    "group": g, "group_name": GROUP_NAMES[g], "mode": mode.label,
                    "axes": axes.tolist(), "grippers": "open" if g == 1 else "closed",
                    "seconds": steps * env.control_dt, "termination": end,
                    "ee_moved_m": ee_moved, "base_moved_m": base_moved})
    finally:
        env.close()
        free.close()
    _compose_panels(panels, info, out, env.cfg.name)
    return info


def _compose_panels(panels: list[np.ndarray], info: list[dict], out: str | Path,
                    scene: str) -> None:
    """The panels in a grid of up to three columns, each titled with its group and command."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = min(3, len(panels))
    rows = (len(panels) + cols - 1) // cols
    h, w = panels[0].shape[:2]
    # each panel at its own resolution, with room for its two-line title
    fig = Figure(figsize=(cols * (w + 16) / 110, rows * (h + 48) / 110 + 0.4), dpi=110,
                 layout="constrained")
    FigureCanvasAgg(fig)
    axs = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    names = ("x", "y", "z", "roll", "pitch", "yaw")
    for ax, img, d in zip(axs, panels, info):
        ax.imshow(img)
        cmd = ", ".join(f"{a} {v:+g}" for a, v in zip(names, d["axes"]) if v)
        grip = ", free start" if d["grippers"] == "open" else ""
        ax.set_title(f"group {d['group']}: {d['group_name']}\n{d['mode']}; {cmd} for "
                     f"{d['seconds']:g} s{grip}", fontsize=8)
        ax.axis("off")
    for ax in axs[len(panels):]:
        ax.axis("off")
    fig.suptitle(f"{scene}: one panel per mode group; translucent: the start, solid: after the "
                 "command", fontsize=9)
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
