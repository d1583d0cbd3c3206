"""Replay a script headless: trajectory CSV, metrics JSON, plots (PNG) and an optional video.

:func:`replay` checks the whole script against its scene before it builds anything, runs the
env with a :class:`~coopmanip.policies.script.ScriptedOperator`, and writes its outputs into a
temporary folder next to ``out``; only when everything is written are the files moved into
``out``, so a failure never leaves half an output there. Files are named after the script:

- ``NAME_trajectory.csv`` (:class:`~coopmanip.experiments.trajectory.Trajectory` columns),
- ``NAME_metrics.json`` (:func:`~coopmanip.experiments.metrics.evaluate`),
- ``NAME.png`` (the script's experiment plot) and, for a ``circle`` or ``following`` plot,
  ``NAME_timeline.png`` (every EE against time with the mode intervals: a ``sequence`` plot
  is that plot already),
- ``NAME.yaml`` (the script as replayed), ``NAME.mp4`` with ``video=True``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coopmanip.envs.session import Session
from coopmanip.errors import ConfigError, ScriptError
from coopmanip.experiments.metrics import CheckResult, evaluate
from coopmanip.experiments.trajectory import Trajectory, TrajectoryLogger
from coopmanip.policies.script import (
    Script,
    ScriptedOperator,
    Timeline,
    compile_timeline,
    load_script,
)


class Progress:
    """A one-line progress bar on a stream (no dependency); silent when ``enabled`` is False.

    It redraws at most every ``every_s`` wall seconds, with simulated time and the real-time
    factor.
    """

    def __init__(self, total_s: float, label: str, enabled: bool = True,
                 stream: Any = None, every_s: float = 0.5) -> None:
        self.total = max(total_s, 1e-9)
        self.label = label
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.every = every_s
        self._t0 = time.perf_counter()
        self._last = -math.inf

    def update(self, sim_s: float, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < self.every:
            return
        self._last = now
        frac = min(1.0, sim_s / self.total)
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        wall = now - self._t0
        rtf = sim_s / wall if wall > 0 else 0.0
        self.stream.write(f"\r{self.label} [{bar}] {100 * frac:5.1f}% {sim_s:6.1f}/"
                          f"{self.total:.1f} s sim, {rtf:4.1f}x real time")
        self.stream.flush()

    def close(self, sim_s: float) -> None:
        if self.enabled:
            self.update(sim_s, force=True)
            self.stream.write("\n")
            self.stream.flush()


@dataclass
class ReplayResult:
    """What a replay produced.

    Attributes:
        script: the script replayed.
        timeline: its compiled timeline.
        trajectory: the recorded trajectory.
        metrics: the metrics document (as written to JSON).
        checks: every check bound's result.
        files: the files written into ``out`` (empty when ``out`` was ``None``).
        wall_s: wall time of the simulation [s].
    """

    script: Script
    timeline: Timeline
    trajectory: Trajectory
    metrics: dict[str, Any]
    checks: list[CheckResult]
    files: list[Path] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def passed(self) -> bool:
        return bool(self.metrics["passed"])

    def summary(self) -> str:
        """A few lines for people: overall figures and every check."""
        o = self.metrics["overall"]
        name = self.script.name

        def f(v: float | None, unit: str) -> str:
            return "n/a" if v is None else f"{v:.3g} {unit}"

        m = self.metrics
        bases = (f"legged bases {m['base_fidelity']}" if m["legged"]
                 else "/".join(m["base_kinds"]) + " bases")
        lines = [
            f"{name}: {self.timeline.duration:.1f} s simulated in {self.wall_s:.1f} s wall "
            f"on {m['scene']} ({bases}, localisation {m['localisation']})",
            f"  EE tracking RMS {f(o['ee_tracking_rms_mm'], 'mm')}, max "
            f"{f(o['ee_tracking_max_mm'], 'mm')}; internal force max "
            f"{f(o['internal_force_max_N'], 'N')}; formation RMS "
            f"{f(o['formation_pos_rms_cm'], 'cm')} / {f(o['formation_yaw_rms_deg'], 'deg')}",
        ]
        if self.trajectory.termination:
            lines.append(f"  ended early at {self.trajectory.t[-1]:.2f} s: "
                         f"{self.trajectory.termination}")
        lines += ["  " + r.line() for r in self.checks]
        return "\n".join(lines)


def make_env(script: Script, scene: str | None = None, base_fidelity: str | None = None,
             render: bool = False, grasp: Any = None) -> Any:
    """The env a script runs in (an unwrapped ``CoopManipEnv``), from its :class:`Session`."""
    return session_of(script, scene, base_fidelity, render, grasp).make_env()


def session_of(script: Script, scene: str | None = None, base_fidelity: str | None = None,
               render: bool = False, grasp: Any = None) -> Session:
    """The :class:`~coopmanip.envs.session.Session` a script states (scene, fidelity,
    localisation, rates, seed), with ``scene`` / ``base_fidelity`` overriding the script's
    and ``grasp`` (``'weld'``, ``'contact'``, a ``GraspConfig``; ``None``: the weld) chosen."""
    return Session(scene=script.scene_config(scene, base_fidelity), task=script.task,
                   localisation=script.localisation, control_hz=script.control_hz,
                   rate_limits=dict(script.rate_limits), seed=script.seed,
                   render_mode="rgb_array" if render else None,
                   grasp=grasp if grasp is not None else script.grasp)


def run_timeline(env: Any, timeline: Timeline, seed: int,
                 on_step: Callable[[int, float], None] | None = None,
                 frames: list | None = None) -> Trajectory:
    """Reset ``env`` with ``seed`` and play ``timeline``; stops early if the episode ends."""
    operator = ScriptedOperator(timeline)
    seg = timeline.segment_index()
    obs, info = env.reset(seed=seed, options={"mode": timeline.initial_mode})
    operator.reset(obs, info)
    log = TrajectoryLogger(env)
    log.reset(info)
    if frames is not None:
        frames.append(env.render())
    for k in range(len(operator)):
        action = operator.act(obs).action
        obs, _, terminated, truncated, info = env.step(action)
        log.step(action, info, int(seg[k]))
        if frames is not None:
            frames.append(env.render())
        if on_step is not None:
            on_step(k, float(env.data.time))
        if terminated or truncated:
            break
    return log.trajectory()


def _unique_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} exists and is not a folder")


def replay(script: Script | str | Path, out: str | Path | None = None, *,
           scene: str | None = None, base_fidelity: str | None = None,
           seed: int | None = None, video: bool = False, plots: bool = True,
           progress: bool | None = None, grasp: Any = None) -> ReplayResult:
    """Replay ``script`` headless and write its outputs into ``out``.

    Args:
        script: a :class:`Script`, a file path or a shipped script's name.
        out: the output folder (created); ``None`` writes nothing.
        scene / base_fidelity: override the script's.
        seed: override the script's seed.
        grasp: ``'weld'``, ``'contact'`` or a ``GraspConfig`` instead of the script's
            (``None``: the script's, by default the weld).
        video: also render an mp4 (needs EGL and the ``video`` extra).
        plots: draw the PNG plots.
        progress: show a progress bar on stderr (default: when stderr is a terminal).

    Raises:
        ScriptError: the script is malformed for its scene (nothing is built or written).
    """
    if not isinstance(script, Script):
        script = load_script(script)
    cfg = script.scene_config(scene, base_fidelity)
    timeline = compile_timeline(script, cfg)  # validates everything before anything runs
    out_dir = Path(out) if out is not None else None
    if out_dir is not None:
        _unique_out(out_dir)
    if video:
        from coopmanip._gl import set_default_gl

        set_default_gl()
    env = make_env(script, scene, base_fidelity, render=video, grasp=grasp)
    frames: list | None = [] if video else None
    bar = Progress(timeline.duration, script.name,
                   enabled=sys.stderr.isatty() if progress is None else progress)
    t0 = time.perf_counter()
    try:
        traj = run_timeline(env, timeline, script.seed if seed is None else seed,
                            on_step=lambda k, t: bar.update(t), frames=frames)
    finally:
        env.close()
    wall = time.perf_counter() - t0
    bar.close(float(traj.t[-1]))
    doc, results = evaluate(traj, timeline, script.checks, grasp=env.grasp_kind)
    doc = {
        "script": script.name, "source": script.source, "scene": cfg.name,
        "base_fidelity": cfg.base_fidelity, "localisation": script.localisation,
        "legged": any(r.kind == "legged" for r in cfg.robots),
        "base_kinds": sorted({r.kind for r in cfg.robots}),
        "seed": script.seed if seed is None else seed, "control_hz": script.control_hz,
        "grasp": env.grasp_kind,
        "duration_s": timeline.duration, "simulated_s": float(traj.t[-1]),
        "wall_s": wall, **doc,
    }
    res = ReplayResult(script, timeline, traj, doc, results, wall_s=wall)
    if out_dir is not None:
        res.files = _write_outputs(res, out_dir, plots=plots, frames=frames)
    return res


def _write_outputs(res: ReplayResult, out: Path, plots: bool, frames: list | None
                   ) -> list[Path]:
    name = res.script.name
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-partial-", dir=out.parent))
    try:
        res.trajectory.write_csv(tmp / f"{name}_trajectory.csv")
        (tmp / f"{name}_metrics.json").write_text(json.dumps(res.metrics, indent=2,
                                                             allow_nan=False) + "\n")
        if res.script.source != "<string>" and Path(res.script.source).is_file():
            shutil.copyfile(res.script.source, tmp / f"{name}.yaml")
        else:
            from coopmanip.policies.script import shipped_scripts

            src = shipped_scripts().get(name)
            if src is not None:
                shutil.copyfile(src, tmp / f"{name}.yaml")
        if plots:
            from coopmanip.experiments import plots as P

            P.plot_experiment(res, tmp / f"{name}.png")
            if res.script.plot != "sequence":
                P.plot_timeline(res, tmp / f"{name}_timeline.png")
        if frames is not None:
            from coopmanip.envs.video import write_mp4

            write_mp4(frames, tmp / f"{name}.mp4", fps=1.0 / res.timeline.control_dt)
        out.mkdir(parents=True, exist_ok=True)
        moved = []
        for f in sorted(tmp.iterdir()):
            dest = out / f.name
            os.replace(f, dest)
            moved.append(dest)
        return moved
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def check_script(script: str | Path, scene: str | None = None) -> Timeline:
    """Parse and compile a script without running it (what ``replay`` checks first)."""
    s = load_script(script)
    return compile_timeline(s, s.scene_config(scene))


__all__ = ["Progress", "ReplayResult", "ScriptError", "check_script", "make_env", "replay",
           "run_timeline"]
