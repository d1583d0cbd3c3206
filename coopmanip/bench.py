"""``coopmanip bench``: how fast and how good the simulator is, from one command.

Four sections, each printed as a table and written to one JSON document
(``benchmarks/results/bench.json``, or ``bench_quick.json`` with ``--quick``):

- **speed**: per preset and base fidelity, env control steps per second and the real-time
  factor (simulated / wall time), next to bare ``mj_step`` on the same model and state (its
  real-time factor, and the ratio of the two: what the controllers, the tracker and the env cost
  on top of the physics); the arm IK's time per control step and the legged controller's time
  per call (p50, p99), and the tracker's cost per control step.
- **scaling**: 1 to 6 A1-class robots with the ``coop6`` arm around one object: wall time per
  simulated second against robot count, for the env (2 to 6 robots: the env needs two
  manipulators, Equation 1) and for physics plus the low-level controllers alone (1 to 6).
- **quality**: the shipped experiment scripts replayed headless (``coopmanip replay``), with
  the EE-tracking, internal-force and formation figures and the scripts' own checks (their
  bounds: targets for groups 4 and 5).
- **peer**: robosuite's ``TwoArmLift`` (two fixed Pandas, default controller, 20 Hz) in the
  same run, as steps/s and real-time factor, when robosuite can be run (see :func:`peer`).

Workload of the speed rows: the command that moves the whole team with the object, held at
half stick, forward for 2 s then back for 2 s (0.3 m out and back: the team stays in the
tracker's volume and a fixed arm's reach):
group 5 (all bases as a formation) when the scene has two or more mobile bases, group 3 (the
base carries the object) with one, group 4 (the object moves: up/down and roll) with none. The
simulated OptiTrack localisation and the 20 Hz control rate are the env defaults.

Timing is wall time (``time.perf_counter``) on whatever else the machine is running: the load
average at the start and the end is recorded, and figures on a shared machine are noisy.
Run ``OPENBLAS_NUM_THREADS=1 coopmanip bench [--quick]``; ``--quick`` is a smoke test (short
runs, ideal bases in the formation replay) that finishes in under 2 minutes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

SECTIONS = ("speed", "scaling", "quality", "peer")
#: the presets the speed section times: those with a legged base at both fidelities (``gait``
#: and ``ideal`` differ only there), the others once
_PRESETS = ("fixed-pair", "fixed-mobile", "paper-real", "paper-sim", "trio")
_FULL_SCRIPTS = ("fig7_roll", "fig8_yaw", "fig13_following", "fig9_sequence",
                 "fig14_level_rotations", "fig15_rotated_rotations")
_QUICK_SCRIPTS = ("fig7_roll", "fig13_following")
ROBOSUITE_ENV_VAR = "COOPMANIP_ROBOSUITE_PYTHON"


# ------------------------------------------------------------------------------ helpers

def _pct(xs: Sequence[float], q: float) -> float | None:
    if not xs:
        return None
    import numpy as np

    return float(np.percentile(np.asarray(xs, dtype=float), q))


def _scaled(scale: float, xs: Sequence[float], q: float) -> float | None:
    """``scale`` times the ``q``-th percentile of ``xs``; ``None`` for an empty sample."""
    v = _pct(xs, q)
    return None if v is None else scale * v


def _mean(xs: Sequence[float]) -> float | None:
    return float(sum(xs) / len(xs)) if xs else None


class _Clock:
    """Accumulates the wall time of calls to one method of one object (wrapped in place)."""

    def __init__(self) -> None:
        self.calls: list[float] = []
        self.total = 0.0

    def wrap(self, obj: Any, name: str) -> bool:
        fn = getattr(obj, name, None)
        if fn is None:
            return False
        perf = time.perf_counter

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = perf()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = perf() - t0
                self.calls.append(dt)
                self.total += dt

        setattr(obj, name, timed)
        return True


def _fmt(v: float | None, spec: str = ".2f", scale: float = 1.0) -> str:
    return "-" if v is None else format(v * scale, spec)


def table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A Markdown table (also readable as plain text)."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _machine() -> dict[str, Any]:
    import mujoco
    import numpy as np

    return {"python": platform.python_version(), "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "mujoco": mujoco.__version__, "numpy": np.__version__,
            "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS")}


def _load() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover - not on Linux/macOS
        return None


# ------------------------------------------------------------------------------ workloads

def _workload(env: Any) -> tuple[int, Callable[[float], Any]]:
    """The mode that moves the whole team with the object, and its axes as a function of time."""
    import numpy as np

    mobile = [r.name for r in env.layout.robots if r.kind != "fixed"]
    modes = env.modes
    if len(mobile) >= 2:
        mode = max((m for m in modes if m.group == 5), key=lambda m: len(m.bases))
    elif len(mobile) == 1:
        mode = next(m for m in modes if m.group == 3)
    else:
        mode = max((m for m in modes if m.group == 4), key=lambda m: len(m.arms))

    def axes(t: float) -> np.ndarray:
        a = np.zeros(6, np.float32)
        sign = 1.0 if (t % 4.0) < 2.0 else -1.0
        if mode.group == 4:
            a[2] = 0.5 * sign  # z
            a[3] = 0.5 * sign  # roll
        else:
            a[0] = 0.5 * sign  # forward, then back
        return a

    return mode.id, axes


def ring_scene(n: int, fidelity: str) -> Any:
    """``n`` A1-class robots with the coop6 arm around one object (the scaling benchmark).

    One or two robots face each other across the default bar (as ``paper-real`` places an
    A1); three or more stand on a circle around a disc (three: the ``trio`` preset's layout;
    four to six: a 0.8 m disc so that the robots do not touch).
    """
    from coopmanip.geometry import wrap_angle
    from coopmanip.models.config import ObjectConfig, RobotConfig, SceneConfig

    if n <= 2:
        pair = (RobotConfig("r1", "a1", "coop6", pos=(-0.72, 0.0), yaw=0.0),
                RobotConfig("r2", "a1", "coop6", pos=(0.72, 0.0), yaw=math.pi))
        return SceneConfig(pair[:n], base_fidelity=fidelity, name=f"a1-ring-{n}")
    diameter = 0.5 if n == 3 else 0.8
    radius = diameter / 2 - 0.03 + 0.35  # grasp site radius plus the coop6's home reach [m]
    robots = []
    for i in range(n):
        ang = 2 * math.pi * i / n + math.pi
        robots.append(RobotConfig(f"r{i + 1}", "a1", "coop6",
                                  pos=(radius * math.cos(ang), radius * math.sin(ang)),
                                  yaw=wrap_angle(ang + math.pi)))
    return SceneConfig(tuple(robots), object=ObjectConfig(shape="disc", length=diameter,
                                                          height=0.03),
                       base_fidelity=fidelity, name=f"a1-ring-{n}")


#: the blocks a speed row's timed steps are measured in (each beside a block of bare physics)
SPEED_BLOCKS = 5


def _bare_mj_step(model: Any, data: Any, steps: int) -> float:
    """Mean wall time of ``mj_step`` [s] from a copy of ``data`` (controls as last written)."""
    import copy

    import mujoco

    d = copy.copy(data)
    mujoco.mj_step(model, d)  # first call allocates
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, d)
    return (time.perf_counter() - t0) / steps


# ------------------------------------------------------------------------------ speed

def speed_row(scene: Any, fidelity: str, steps: int, warmup: int, bare_steps: int,
              **env_kwargs: Any) -> dict[str, Any]:
    """One speed row: the env on ``scene`` at ``fidelity`` under the team workload.

    An episode that ends (its reason is kept in ``terminations``) is reset and timing goes on.
    The timed steps run in :data:`SPEED_BLOCKS` blocks, each followed by a block of bare
    ``mj_step`` calls on a copy of the simulation; the env's and the bare physics' rates are
    the medians over the blocks (the machine's speed drifts by 10% or more over seconds, and a
    median of side-by-side blocks is robust to that), and every block's rate is kept.
    """
    import numpy as np

    from coopmanip.envs.teleop_env import CoopManipEnv

    t_build = time.perf_counter()
    env = CoopManipEnv(scene=scene, base_fidelity=fidelity, **env_kwargs)
    build_s = time.perf_counter() - t_build
    try:
        env.reset(seed=0)
        mode, axes_of = _workload(env)
        n = len(env.layout.robots)
        grip = np.ones(n, np.int8)
        ik, loco, track_u, track_e = _Clock(), _Clock(), _Clock(), _Clock()
        est_clock = _Clock()
        ik.wrap(env.ik, "solve")
        n_legged = 0
        for drv in env.drivers:
            ctrl = getattr(drv, "controller", None)
            if ctrl is not None and loco.wrap(ctrl, "compute"):
                n_legged += 1
            est = getattr(drv, "estimator", None)
            if est is not None:
                est_clock.wrap(est, "update")
        track_u.wrap(env.localiser, "update")
        track_e.wrap(env.localiser, "estimate")
        step_s, ik_step, loco_step, track_step = [], [], [], []
        block_step: list[float] = []  # each block's mean env step [s]
        block_mj: list[float] = []  # each block's mean bare mj_step [s]
        per_block = max(1, steps // SPEED_BLOCKS)
        terminations: list[str] = []
        loco_first = 0  # the first timed call (the gait runs at a fraction of the physics rate)
        est_first = 0
        for k in range(warmup + steps):
            if k == warmup:
                loco_first = len(loco.calls)
                est_first = len(est_clock.calls)
            a = {"mode": mode, "axes": axes_of(env.data.time), "grip": grip}
            marks = (ik.total, loco.total, track_u.total + track_e.total)
            t0 = time.perf_counter()
            _, _, terminated, _, info = env.step(a)
            dt = time.perf_counter() - t0
            if k >= warmup:
                step_s.append(dt)
                ik_step.append(ik.total - marks[0])
                loco_step.append(loco.total - marks[1])
                track_step.append(track_u.total + track_e.total - marks[2])
            if terminated:
                terminations.append(info["termination"])
                env.reset(seed=k)
            if k >= warmup and (len(step_s) % per_block == 0 or k == warmup + steps - 1):
                block = step_s[len(block_step) * per_block:]
                if block:
                    block_step.append(sum(block) / len(block))
                    block_mj.append(_bare_mj_step(env.model, env.data,
                                                  max(1, bare_steps // SPEED_BLOCKS)))
        if k < warmup:  # pragma: no cover - steps >= 1
            raise AssertionError("no timed steps")
        mean_step = float(np.median(block_step)) if block_step else math.nan
        mj = float(np.median(block_mj)) if block_mj else math.nan
        rtf = env.control_dt / mean_step
        bare_rtf = env.model.opt.timestep / mj
        loco_calls = loco.calls[loco_first:]
        est_calls = est_clock.calls[est_first:]
        return {
            "scene": scene if isinstance(scene, str) else scene.name,
            "fidelity": fidelity, "robots": n, "legged_bases": n_legged,
            "mode": env.modes[mode].label,
            "localisation": env.localisation_kind, "estimator": env.estimator,
            "terrain": env.cfg.terrain.kind, "grasp": env.grasp_kind,
            "control_hz": 1.0 / env.control_dt,
            "physics_hz": 1.0 / env.model.opt.timestep, "steps": steps,
            "build_s": build_s,
            "env_steps_per_s": 1.0 / mean_step, "env_rtf": rtf,
            "env_rtf_blocks": [env.control_dt / b for b in block_step],
            "bare_rtf_blocks": [env.model.opt.timestep / b for b in block_mj],
            "env_step_ms_p50": 1e3 * (_pct(step_s, 50) or math.nan),
            "env_step_ms_p99": 1e3 * (_pct(step_s, 99) or math.nan),
            "mj_step_us": 1e6 * mj, "bare_rtf": bare_rtf, "bare_over_env": bare_rtf / rtf,
            "physics_share": env.n_sub * mj / mean_step,
            "ik_ms_p50": 1e3 * (_pct(ik_step, 50) or math.nan),
            "ik_ms_p99": 1e3 * (_pct(ik_step, 99) or math.nan),
            "locomotion_calls_per_step": len(loco_calls) / steps,
            "locomotion_us_per_call_p50": _scaled(1e6, loco_calls, 50),
            "locomotion_us_per_call_p99": _scaled(1e6, loco_calls, 99),
            "locomotion_ms_per_step_p50": _scaled(1e3, loco_step, 50) if n_legged else None,
            "locomotion_ms_per_step_p99": _scaled(1e3, loco_step, 99) if n_legged else None,
            "estimator_us_per_call_p50": _scaled(1e6, est_calls, 50),
            "estimator_us_per_call_p99": _scaled(1e6, est_calls, 99),
            "tracker_us_per_step_p50": 1e6 * (_pct(track_step, 50) or math.nan),
            "tracker_us_per_step_p99": 1e6 * (_pct(track_step, 99) or math.nan),
            "tracker_share": (_mean(track_step) or 0.0) / mean_step,
            "terminations": terminations,
        }
    finally:
        env.close()


def _speed_configs() -> list[tuple[str, str]]:
    from coopmanip.models.config import scene_preset

    out = []
    for p in _PRESETS:
        legged = any(r.kind == "legged" for r in scene_preset(p).robots)
        out += [(p, "gait"), (p, "ideal")] if legged else [(p, "gait")]
    return out


def speed(quick: bool) -> list[dict[str, Any]]:
    steps, warmup, bare = (20, 4, 250) if quick else (400, 20, 2000)
    rows = []
    # each preset at its fidelities with the defaults; then what the options cost on
    # paper-real's gait: the free joint instead of the trunk estimator, uneven ground, the
    # contact grasp (and on paper-sim, the paper's replays' scene), the tracker of cameras and
    # markers
    for preset, fid, kw in [(p, f, {}) for p, f in _speed_configs()] + [
            ("paper-real", "gait", {"estimator": "ground-truth"}),
            ("paper-real", "gait", {"terrain": "rough"}),
            ("paper-real", "gait", {"terrain": "slope"}),
            ("paper-real", "gait", {"grasp": "contact"}),
            ("paper-sim", "gait", {"grasp": "contact"}),
            ("paper-real", "gait", {"localisation": "optitrack-markers"})]:
        row = speed_row(preset, fid, steps, warmup, bare, **kw)
        from coopmanip.models.config import scene_preset

        if not any(r.kind == "legged" for r in scene_preset(preset).robots):
            row["fidelity"] = "any"  # no legged base: gait and ideal are the same scene
        rows.append(row)
        _progress(f"speed {preset} {row['fidelity']}: {row['env_steps_per_s']:.1f} steps/s")
    return rows


def _tracker(r: dict[str, Any]) -> str:
    """A row's localisation, as the tables name it (``box``: the capture-volume tracker)."""
    kind = r.get("localisation", "optitrack")
    return {"optitrack": "box", "optitrack-markers": "markers"}.get(kind, kind)


def _est(r: dict[str, Any]) -> str:
    """A row's trunk estimator, as the tables name it (``-`` without a legged gait)."""
    return str(r.get("estimator", "-")) if r.get("legged_bases") and r["fidelity"] == "gait" \
        else "-"


def speed_tables(rows: Sequence[dict[str, Any]]) -> str:
    a = table(
        ["scene", "fidelity", "estimator", "terrain", "grasp", "tracker", "robots",
         "env steps/s", "env RTF",
         "step p50 / p99 [ms]", "bare mj_step [us]", "bare RTF", "bare / env", "physics share"],
        [[r["scene"], r["fidelity"], _est(r), r.get("terrain", "flat"), r.get("grasp", "weld"),
          _tracker(r), r["robots"],
          _fmt(r["env_steps_per_s"], ".1f"),
          _fmt(r["env_rtf"], ".2f"),
          f"{_fmt(r['env_step_ms_p50'], '.1f')} / {_fmt(r['env_step_ms_p99'], '.1f')}",
          _fmt(r["mj_step_us"], ".0f"), _fmt(r["bare_rtf"], ".1f"),
          _fmt(r["bare_over_env"], ".1f"), _fmt(r["physics_share"], ".0%", 1.0)]
         for r in rows])
    b = table(
        ["scene", "fidelity", "estimator", "terrain", "grasp", "tracker",
         "IK per step p50 / p99 [ms]", "gait per call p50 / p99 [us]",
         "estimator per call p50 / p99 [us]", "gait per step p50 / p99 [ms]",
         "tracker per step p50 / p99 [us]", "tracker share"],
        [[r["scene"], r["fidelity"], _est(r), r.get("terrain", "flat"), r.get("grasp", "weld"),
          _tracker(r), f"{_fmt(r['ik_ms_p50'])} / {_fmt(r['ik_ms_p99'])}",
          f"{_fmt(r['locomotion_us_per_call_p50'], '.0f')} / "
          f"{_fmt(r['locomotion_us_per_call_p99'], '.0f')}",
          f"{_fmt(r.get('estimator_us_per_call_p50'), '.0f')} / "
          f"{_fmt(r.get('estimator_us_per_call_p99'), '.0f')}",
          f"{_fmt(r['locomotion_ms_per_step_p50'])} / {_fmt(r['locomotion_ms_per_step_p99'])}",
          f"{_fmt(r['tracker_us_per_step_p50'], '.0f')} / "
          f"{_fmt(r['tracker_us_per_step_p99'], '.0f')}",
          _fmt(r["tracker_share"], ".1%")]
         for r in rows])
    return a + "\n\n" + b


# ------------------------------------------------------------------------------ scaling

def _low_level_wall_per_sim_s(n: int, fidelity: str, seconds: float) -> dict[str, float]:
    """Physics + base drivers + arm servos (no env, no IK, no tracker), holding still."""
    import mujoco

    from coopmanip.controllers.arm_servo import ArmServo
    from coopmanip.controllers.bases import driver_base, make_driver
    from coopmanip.models.scene import build_scene, reset_to_start, scene_layout

    cfg = ring_scene(n, fidelity)
    model, layout = build_scene(cfg), scene_layout(cfg)
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    mujoco.mj_forward(model, data)
    drivers = [make_driver(model, rl, driver_base(rc))
               for rl, rc in zip(layout.robots, cfg.robots)]
    for d in drivers:
        d.reset(data)
    servo = ArmServo(model, layout)
    servo.reset(data)
    dt = model.opt.timestep
    steps = max(1, int(round(seconds / dt)))
    t0 = time.perf_counter()
    for _ in range(steps):
        servo.apply(data, dt)
        for d in drivers:
            d.apply(data)
        mujoco.mj_step(model, data)
    wall = time.perf_counter() - t0
    bare = _bare_mj_step(model, data, min(steps, 500))
    return {"low_level_wall_per_sim_s": wall / (steps * dt), "mj_step_wall_per_sim_s": bare / dt,
            "fell": any(d.is_fallen(data) for d in drivers), "nv": int(model.nv),
            "nbody": int(model.nbody)}


def scaling(quick: bool) -> dict[str, Any]:
    from coopmanip.controllers.grasp import GraspConfig

    steps, warmup = (8, 2) if quick else (200, 10)
    low_s = 0.3 if quick else 4.0
    # Cost, not quality: grasps that cannot slip, so that no run ends early (with the default
    # limits a large team's grasped start can slip: benchmarks/ring_force.py measures it).
    strong = GraspConfig(force_limit=1e4, torque_limit=1e4)
    rows = []
    for fid in ("ideal", "gait"):
        for n in range(1, 7):
            row: dict[str, Any] = {"robots": n, "fidelity": fid}
            row.update(_low_level_wall_per_sim_s(n, fid, low_s))
            if n >= 2:
                r = speed_row(ring_scene(n, fid), fid, steps, warmup, 200, grasp=strong)
                row.update({"env_wall_per_sim_s": 1.0 / r["env_rtf"], "env_mode": r["mode"],
                            "env_terminations": r["terminations"], "ik_ms_p50": r["ik_ms_p50"],
                            "build_s": r["build_s"]})
            else:
                row.update({"env_wall_per_sim_s": None,
                            "env_mode": "none: the env needs >= 2 manipulators (Equation 1)"})
            rows.append(row)
            _progress(f"scaling {fid} n={n}: env "
                      f"{_fmt(row['env_wall_per_sim_s'])} s/s, low-level "
                      f"{row['low_level_wall_per_sim_s']:.2f} s/s")
    return {"scene": "a1-ring-N (A1-class + coop6; N <= 2: bar, N >= 3: disc)",
            "workload": "env: group 5 with every base (formation) at half stick, forward then "
                        "back, grasps that cannot slip (GraspConfig(force_limit=1e4, "
                        "torque_limit=1e4)); low level: holding still",
            "rows": rows}


def scaling_table(res: dict[str, Any]) -> str:
    by = {(r["fidelity"], r["robots"]): r for r in res["rows"]}
    rows = []
    for n in range(1, 7):
        i, g = by.get(("ideal", n), {}), by.get(("gait", n), {})
        rows.append([n, _fmt(i.get("env_wall_per_sim_s")), _fmt(g.get("env_wall_per_sim_s")),
                     _fmt(i.get("low_level_wall_per_sim_s")),
                     _fmt(g.get("low_level_wall_per_sim_s")),
                     _fmt(g.get("mj_step_wall_per_sim_s"), ".3f")])
    return table(["robots", "env, ideal [s/s]", "env, gait [s/s]", "physics + low level, "
                  "ideal [s/s]", "physics + low level, gait [s/s]", "bare mj_step, gait [s/s]"],
                 rows)


# ------------------------------------------------------------------------------ quality

def quality(quick: bool) -> list[dict[str, Any]]:
    from coopmanip.experiments.replay import replay

    rows = []
    for name in (_QUICK_SCRIPTS if quick else _FULL_SCRIPTS):
        # quick: formation replay on ideal bases (a smoke test; the full run uses the gait)
        fid = "ideal" if quick and name == "fig13_following" else None
        res = replay(name, None, base_fidelity=fid, plots=False, progress=False)
        m = res.metrics
        rows.append({
            "script": name, "scene": m["scene"], "fidelity": m["base_fidelity"],
            "legged": m["legged"], "localisation": m["localisation"],
            "simulated_s": m["simulated_s"], "wall_s": m["wall_s"],
            "termination": m["termination"], "passed": m["passed"], "overall": m["overall"],
            "by_group": m["by_group"], "checks": m["checks"],
        })
        if res.script.plot == "ee_axes":  # Figures 14-15: the axes each reference moved
            from coopmanip.experiments.metrics import moved_axes

            rows[-1]["moved"] = moved_axes(res.trajectory, res.timeline)
        _progress(f"quality {name}: {'pass' if m['passed'] else 'FAIL'} "
                  f"({m['simulated_s']:.0f} s in {m['wall_s']:.0f} s)")
    return rows


def _checked(row: dict[str, Any], metric: str) -> float | None:
    """The value of ``metric`` in the first check that bounds it (the script's own window)."""
    for c in row["checks"]:
        if metric in c["values"]:
            return c["values"][metric]
    return None


def quality_table(rows: Sequence[dict[str, Any]]) -> str:
    def fid(r: dict[str, Any]) -> str:
        return r["fidelity"] if r["legged"] else "-"

    out = []
    for r in rows:
        o = r["overall"]
        out.append([
            r["script"], r["scene"], fid(r), r["localisation"],
            f"{_fmt(o['ee_tracking_rms_mm'])} / {_fmt(o['ee_tracking_max_mm'], '.1f')}",
            _fmt(_checked(r, "ee_tracking_rms_mm")),
            _fmt(o["internal_force_max_N"], ".1f"), _fmt(o["internal_force_mean_N"], ".1f"),
            f"{_fmt(o['formation_pos_rms_cm'])} / {_fmt(o['formation_pos_max_cm'])}",
            f"{_fmt(o['formation_yaw_rms_deg'])} / {_fmt(o['formation_yaw_max_deg'])}",
            _fmt(o["circle_error_max_mm"]),
            "pass" if r["passed"] else "FAIL" + (f" ({r['termination']})"
                                                 if r["termination"] else ""),
        ])
    return table(["script", "scene", "fidelity", "localisation",
                  "EE tracking RMS / max [mm]", "EE RMS in check window [mm]",
                  "internal force max [N]", "internal force mean [N]",
                  "formation pos RMS / max [cm]", "formation yaw RMS / max [deg]",
                  "circle error max [mm]", "checks"], out)


# ------------------------------------------------------------------------------ peer

#: the peer's measurement: a standalone script that robosuite's own interpreter runs as
#: ``python SCRIPT STEPS WARMUP``, printing one JSON line (robosuite lives in its own virtual
#: environment, without coopmanip)
PEER_SCRIPT = Path(__file__).resolve().parent / "peers" / "robosuite_twoarmlift.py"


def _peer_python(explicit: str | None) -> tuple[str | None, str]:
    if explicit:
        return explicit, "--robosuite-python"
    env = os.environ.get(ROBOSUITE_ENV_VAR)
    if env:
        return env, ROBOSUITE_ENV_VAR
    import importlib.util

    if importlib.util.find_spec("robosuite") is not None:
        return sys.executable, "this interpreter"
    return None, ""


#: blocks of the peer ratio: robosuite and ``fixed-pair`` timed in turn, this many times each
PEER_BLOCKS = 3


def _run_peer(py: str, steps: int, warmup: int, timeout_s: float) -> dict[str, Any]:
    """One run of :data:`PEER_SCRIPT` by ``py``: its JSON line, or ``{'reason': ...}``."""
    from coopmanip._gl import set_default_gl

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    set_default_gl(env)  # EGL on a headless Linux machine, the platform's default elsewhere
    try:
        out = subprocess.run([py, str(PEER_SCRIPT), str(steps), str(warmup)], env=env,
                             capture_output=True, text=True, timeout=timeout_s, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return {"reason": f"not measured ({type(exc).__name__}: {exc})"}
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if out.returncode != 0 or not lines:
        tail = (out.stderr.strip().splitlines() or ["no output"])[-1]
        return {"reason": f"not measured (robosuite run failed: {tail[:200]})"}
    return dict(json.loads(lines[-1]))


def _steps_per_s(env: Any, steps: int) -> float:
    """Env steps per second of ``env`` under the bench workload (reset where an episode
    ends), timed over ``steps`` steps after it has run before."""
    import numpy as np

    mode, axes_of = _workload(env)
    grip = np.ones(len(env.layout.robots), np.int8)
    total = 0.0
    for _ in range(steps):
        a = {"mode": mode, "axes": axes_of(env.data.time), "grip": grip}
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        total += time.perf_counter() - t0
        if terminated or truncated:
            env.reset(seed=0)
    return steps / total


def peer(quick: bool, python: str | None = None, timeout_s: float = 300.0) -> dict[str, Any]:
    """robosuite's TwoArmLift measured in a subprocess, or why it was not measured.

    The interpreter is ``python``, else ``$COOPMANIP_ROBOSUITE_PYTHON``, else this one when it
    can import robosuite. robosuite 1.5 pins ``mink==0.0.5`` (coopmanip needs mink >= 1) and
    fails on MuJoCo 4, so it lives in its own virtual environment (README "Performance").

    Then the ratio of the two, robust to the machine's drift: :data:`PEER_BLOCKS` times (once
    with ``quick``), a block of ``fixed-pair`` (the bench workload) and a robosuite run, in
    turn; ``ratio`` is the median of the blocks' ratios of env steps per second (``blocks``
    keeps each block's rates).
    """
    py, source = _peer_python(python)
    row: dict[str, Any] = {"label": "robosuite TwoArmLift (2 fixed Pandas, default "
                                    "controller, 20 Hz)"}
    if py is None:
        row.update(measured=False, reason="not measured (robosuite not importable; give "
                                          f"--robosuite-python or ${ROBOSUITE_ENV_VAR})")
        return row
    steps, warmup = (30, 10) if quick else (400, 20)
    first = _run_peer(py, steps, warmup, timeout_s)
    if "reason" in first:
        row.update(measured=False, python=py, reason=first["reason"])
        return row
    row.update(first)
    row.update(measured=True, python=py, python_source=source)
    import statistics

    from coopmanip.envs.teleop_env import CoopManipEnv

    env = CoopManipEnv(scene="fixed-pair")
    blocks = []
    try:
        env.reset(seed=0)
        _steps_per_s(env, warmup)
        for _ in range(1 if quick else PEER_BLOCKS):
            ours = _steps_per_s(env, steps)
            theirs = _run_peer(py, steps, warmup, timeout_s)
            if "reason" in theirs:
                row.update(blocks_reason=theirs["reason"])
                break
            blocks.append({"fixed_pair_steps_per_s": ours,
                           "robosuite_steps_per_s": theirs["env_steps_per_s"],
                           "ratio": ours / theirs["env_steps_per_s"]})
    finally:
        env.close()
    row["blocks"] = blocks
    row["ratio"] = statistics.median(b["ratio"] for b in blocks) if blocks else None
    return row


def peer_ratio_line(row: dict[str, Any]) -> str:
    """The peer ratio of the alternating blocks, in a sentence (``''``: none measured)."""
    blocks = row.get("blocks") or []
    if not row.get("measured") or not blocks:
        return ""
    each = ", ".join(f"{b['ratio']:.1f}x ({b['fixed_pair_steps_per_s']:.0f} against "
                     f"{b['robosuite_steps_per_s']:.1f} steps/s)" for b in blocks)
    return (f"Timed in turn, {len(blocks)} block{'s' if len(blocks) > 1 else ''} of each "
            f"({row['steps']} steps): `fixed-pair` runs {row['ratio']:.1f}x as many env steps "
            f"per second as robosuite's TwoArmLift (the median of {each}).")


def peer_table(row: dict[str, Any], ours: dict[str, Any] | None) -> str:
    rows = []
    if row.get("measured"):
        rows.append([row["label"], f"robosuite {row['robosuite']}, MuJoCo {row['mujoco']}",
                     _fmt(row["env_steps_per_s"], ".1f"), _fmt(row["env_rtf"], ".2f"),
                     _fmt(row["mj_step_us"], ".0f"), _fmt(row["bare_rtf"], ".1f")])
    else:
        rows.append([row["label"], row["reason"], "-", "-", "-", "-"])
    if ours is not None:
        rows.append([f"coopmanip {ours['scene']} ({ours['mode']}, 20 Hz)", "this run",
                     _fmt(ours["env_steps_per_s"], ".1f"), _fmt(ours["env_rtf"], ".2f"),
                     _fmt(ours["mj_step_us"], ".0f"), _fmt(ours["bare_rtf"], ".1f")])
    return table(["env", "version", "steps/s", "RTF", "bare mj_step [us]", "bare RTF"], rows)


# ------------------------------------------------------------------------------ targets

#: the one-core speed targets: (what, scene, fidelity, measure, target). ``rtf``: the env's
#: real-time factor on the row's scene and fidelity; ``env/bare``: that factor over bare
#: ``mj_step``'s on the same model in the same run; ``x robosuite``: env steps per second over
#: robosuite TwoArmLift's (the peer row, same run); ``of the envs' rate``: PPO's env steps per
#: second over the same env processes' own rate (``benchmarks/throughput.py``)
SPEED_TARGETS: tuple[tuple[str, str, str, str, float], ...] = (
    ("`paper-real` at `gait`", "paper-real", "gait", "rtf", 20.0),
    ("`paper-real` at `ideal`", "paper-real", "ideal", "rtf", 50.0),
    ("`trio` at `gait`", "trio", "gait", "rtf", 15.0),
    ("`paper-real` at `gait`", "paper-real", "gait", "env/bare", 0.3),
    ("`fixed-pair`", "fixed-pair", "any", "x robosuite", 15.0),
    ("PPO on Carry at `ideal`, 2 envs", "", "ideal", "of the envs' rate", 0.8),
)


def speed_target(scene: str, fidelity: str, measure: str) -> float:
    """The target of :data:`SPEED_TARGETS` for ``scene`` at ``fidelity`` and ``measure``."""
    return next(t[4] for t in SPEED_TARGETS if t[1:4] == (scene, fidelity, measure))


def default_speed_row(rows: Sequence[dict[str, Any]], scene: str, fidelity: str,
                      estimator: str = "kalman", grasp: str = "weld") -> dict[str, Any] | None:
    """The speed row of ``scene`` at ``fidelity`` (at ``gait``, with that trunk estimator) on
    flat ground with the box tracker and ``grasp``; ``None`` if the rows have none."""
    return next((r for r in rows
                 if r["scene"] == scene and r["fidelity"] == fidelity
                 and r.get("terrain", "flat") == "flat" and r.get("grasp", "weld") == grasp
                 and r.get("localisation", "optitrack") == "optitrack"
                 and (fidelity != "gait" or r.get("estimator", "kalman") == estimator)), None)


def speed_targets(result: dict[str, Any], throughput: dict[str, Any] | None = None
                  ) -> list[dict[str, Any]]:
    """Each of :data:`SPEED_TARGETS` against a bench ``result`` (its speed and peer sections)
    and ``throughput`` (``benchmarks/results/throughput.json``; ``None``: that row is not
    measured): the measured ``value``, whether it meets the target (``met``; ``None``: not
    measured) and ``factor``, how many times the measured figure has to grow to meet it.

    A row from the speed table also gets ``controllers_factor``: how many times faster the
    rest of the env step (everything but ``mj_step``: the controllers, tracker, checks and
    observation) would have to run for the target, with the physics as it is, from that row
    alone (its step time, and its physics share beside bare ``mj_step`` in the same run); or
    ``None`` where the physics alone leaves no time for the rest."""
    rows = result.get("speed", [])
    peer_row = result.get("peer") or {}
    out = []
    for label, scene, fidelity, measure, target in SPEED_TARGETS:
        value: float | None = None
        controllers: float | None = None
        source = "coopmanip bench"
        if measure == "of the envs' rate":
            source = "benchmarks/throughput.py"
            if throughput is not None:
                value = float(throughput["ppo_over_env"])
        else:
            row = default_speed_row(rows, scene, fidelity)
            if row is not None:
                step = 1.0 / row["env_steps_per_s"]  # [s]
                goal = None  # the step time [s] that meets the target
                dt = step * row["env_rtf"]  # the control period
                if measure == "rtf":
                    value = float(row["env_rtf"])
                    goal = dt / target
                elif measure == "env/bare":
                    value = float(row["env_rtf"] / row["bare_rtf"])
                    goal = dt / (target * row["bare_rtf"])
                elif peer_row.get("measured"):
                    # the alternating blocks' median ratio where the run has them (robust to
                    # the machine's drift), else the two rows'
                    value = float(peer_row.get("ratio") or (row["env_steps_per_s"]
                                                            / peer_row["env_steps_per_s"]))
                    goal = 1.0 / (target * row["env_steps_per_s"] / value)
                physics = row["physics_share"] * step
                if goal is not None and goal > physics:
                    controllers = max(1.0, (step - physics) / (goal - physics))
        out.append({"what": label, "scene": scene, "fidelity": fidelity, "measure": measure,
                    "target": target, "value": value,
                    "met": None if value is None else bool(value >= target),
                    "factor": None if not value else max(1.0, target / value),
                    "controllers_factor": controllers, "source": source})
    return out


def _target_value(v: float, measure: str) -> str:
    if measure == "of the envs' rate":
        return f"{100 * v:.0f}%"
    if measure == "env/bare":
        return f"{v:.2f}"
    return f"{v:.1f}x"


def targets_table(targets: Sequence[dict[str, Any]]) -> str:
    """:func:`speed_targets` as Markdown."""
    names = {"rtf": "real-time factor", "env/bare": "env RTF / bare mj_step RTF",
             "x robosuite": "env steps/s over robosuite TwoArmLift's",
             "of the envs' rate": "training steps/s over the envs' own"}
    rows = []
    for t in targets:
        m = t["measure"]
        verdict = ("not measured" if t["met"] is None else "met" if t["met"]
                   else f"not met ({t['factor']:.1f}x short)")
        cf = t.get("controllers_factor")
        need = ("-" if cf is None or t["met"] is not False else f"{cf:.1f}x faster")
        rows.append([t["what"], names[m], ">= " + _target_value(t["target"], m),
                     "-" if t["value"] is None else _target_value(t["value"], m), verdict,
                     need, f"`{t['source']}`"])
    return table(["what", "measure", "target", "measured", "verdict",
                  "the rest of the step beside mj_step would have to run", "from"], rows)


# ------------------------------------------------------------------------------ docs

def terrain_table(res: dict[str, Any]) -> str:
    """The table of ``benchmarks/terrain.py``'s results (``terrain.json``)."""
    lines = ["| terrain | episodes | falls | drops | formation RMS / max [cm] | climbed [cm] |",
             "|---|---|---|---|---|---|"]
    for c in res["cases"]:
        cf = c["config"]
        name = {"flat": "flat", "rough": f"rough, {100 * cf['amplitude_m']:.0f} cm",
                "slope": f"slope, {cf['slope_deg']:.0f} deg"}[c["terrain"]]
        lines.append(f"| {name} | {c['episodes']} x {c['seconds']:.0f} s | {c['falls']} | "
                     f"{c['drops']} | {100 * c['formation_rms_m']:.1f} / "
                     f"{100 * c['formation_max_m']:.1f} | {100 * c['climb_m_max']:.0f} |")
    return "\n".join(lines)


def grasp_tables(res: dict[str, Any]) -> str:
    """The tables of ``benchmarks/grasp.py``'s results (``grasp.json``): the paper's replays,
    the pull that slides the object out, and the carry episodes, weld beside contact."""
    def mm_deg(a: float | None, b: float | None) -> str:
        return "-" if a is None else f"{a:.1f} / {b:.2f}"

    a = table(
        ["replay (paper-sim)", "grasp", "checks", "in-hand slide / turn in the roll or yaw "
         "[mm / deg]", "... over the run", "EE tracking RMS / max [mm]",
         "internal force max [N]", "RTF"],
        [[r["script"], r["grasp"], "pass" if r["passed"] else "FAIL: " + "; ".join(r["failed"]),
          mm_deg(r["in_hand_shift_max_mm"], r["in_hand_turn_max_deg"]),
          mm_deg(r["in_hand_shift_run_max_mm"], r["in_hand_turn_run_max_deg"]),
          f"{_fmt(r['ee_tracking_rms_mm'])} / {_fmt(r['ee_tracking_max_mm'])}",
          _fmt(r["internal_force_max_N"], ".1f"), _fmt(r["rtf"], ".1f")]
         for r in res["replays"]])
    b = table(
        ["pull along the lifted bar", "grasp", "holds [N]", "slips at [N]",
         "Coulomb bound of both hands' pads [N]"],
        [[r["scene"], r["grasp"], f"{r['held_N']:.0f}",
          "-" if r["slipped_N"] is None else f"{r['slipped_N']:.0f}",
          (f"{r['coulomb_bound_N']:.0f} (mu {r['pad_mu']:g}, pad normal force "
           f"{r['pad_normal_N']:.0f} N, weight {r['weight_N']:.1f} N)"
           if "coulomb_bound_N" in r else "- (the weld's force limit)")]
         for r in res["pulls"]])
    c = table(
        ["carry, random stick", "grasp", "episodes", "slips", "drops", "falls",
         "in-hand slide / turn max [mm / deg]", "internal force max [N]", "RTF"],
        [[r["scene"], r["grasp"], f"{r['episodes']} x {r['seconds']:.0f} s", r["slips"],
          r["drops"], r["falls"], mm_deg(r["in_hand_shift_max_mm"], r["in_hand_turn_max_deg"]),
          _fmt(r["internal_force_max_N"], ".1f"), _fmt(r["rtf"], ".1f")]
         for r in res["carries"]])
    return "\n\n".join([a, b, c])


def markers_table(res: dict[str, Any]) -> str:
    """The table of ``benchmarks/markers.py``'s results (``markers.json``): per case and
    tracked body, the fraction of frames it was fitted in and its pose error."""
    rows = []
    for c in res["cases"]:
        for k, (b, r) in enumerate(c["bodies"].items()):
            rows.append([
                f"{c['case']} ({c['scene']}, {c['fidelity']})" if k == 0 else "",
                f"{c['simulated_s']:.0f} s" + (f", ended: {c['termination'].split(':')[0]}"
                                               if c["termination"] else "") if k == 0 else "",
                b, f"{100 * r['seen_fraction']:.1f}%",
                f"{_fmt(r['pos_err_rms_mm'])} / {_fmt(r['pos_err_max_mm'])}",
                _fmt(r["rot_err_rms_deg"], ".3f")])
    return table(["run", "simulated", "body", "frames with a pose",
                  "position error RMS / max [mm]", "rotation error RMS [deg]"], rows)


def ray_scaling_table(res: dict[str, Any]) -> str:
    """The table of ``benchmarks/ray_scaling.py`` (``ray_scaling.json``): episodes per second
    without Ray and on local Ray workers, and whether the episodes were the same."""
    base = res["runs"][0]["episodes_per_s"]
    rows = []
    for r in res["runs"]:
        k = r["workers"]
        rows.append([r["how"], f"{r['wall_s']:.1f}", f"{r['episodes_per_s']:.2f}",
                     f"{r['episodes_per_s'] / base:.2f}",
                     "-" if not k else ("yes" if res["same_as_without_ray"][str(k)] else "no")])
    return table(["run", "wall [s]", "episodes/s", "vs no Ray", "same episodes as no Ray"],
                 rows)


def soak_table(soak: dict[str, Any]) -> str:
    """The soak's runs (``benchmarks/results/soak.json``) as a Markdown table."""
    rows = []
    for r in soak.get("runs", []):
        if not r:
            continue
        t = r["terminations"]
        rows.append([r["preset"], r["fidelity"], f"{r['simulated_s'] / 3600:.2f}",
                     f"{r['wall_s'] / 3600:.2f}", r["episodes"], r["truncated"], t["fall"],
                     t["drop"], t["tracking lost"], t["force limit"],
                     r.get("by_cause", {}).get("force limit, group 1", 0), r["exceptions"],
                     r["nan_observations"], "yes" if r["done"] else "not yet"])
    return table(["preset", "fidelity", "simulated [h]", "wall [h]", "episodes",
                  "ran to 10 min", "falls", "drops", "tracking lost", "force limit",
                  "of which group 1", "exceptions", "NaN obs", "finished"], rows)


def _reruns(d: dict[str, Any]) -> str:
    """``'; the quality section from a rerun of DATE (N s, load average A to B)'`` for each
    section merged in from another run (``run(merge=True)``), else ``''``."""
    runs = d.get("section_runs") or {}
    later = [(s, r) for s, r in runs.items() if r["started"] != d["started"]]
    return "".join(f"; the {s} section from a rerun of {r['started'][:10]} ({r['wall_s']:.0f} s, "
                   f"load average {r['load_start'][0]} to {r['load_end'][0]})"
                   for s, r in later)


def performance_markdown(result: dict[str, Any], soak: dict[str, Any] | None = None) -> str:
    """README's "Performance" section: how to run, what each figure means, and the tables of
    ``result`` (a full run's JSON) and of ``soak`` (``soak.json``, optional)."""
    d, m = result, result["machine"]
    parts = [f"""## Performance

One command measures how fast and how good the simulator is, and how its cost grows with the
team:

```bash
OPENBLAS_NUM_THREADS=1 coopmanip bench          # full run: under 20 minutes
OPENBLAS_NUM_THREADS=1 coopmanip bench --quick  # smoke test: under 2 minutes (CI runs it)
```

It prints the tables below and writes `benchmarks/results/bench.json` (`bench_quick.json` with
`--quick`) and a Markdown copy beside it (`.md`); `--only speed,scaling,quality,peer` runs a
subset (`--merge` keeps the file's other sections), `--out FILE` writes elsewhere, and
`coopmanip publish` rewrites this page and README's figures from the JSON files (`coopmanip
publish --check` says whether they agree). The figures below are the run of
{d['started'][:10]} ({d['wall_s']:.0f} s) on the
project's machine ({m['cpus']} CPUs, {m['processor']}, Python {m['python']}, MuJoCo
{m['mujoco']}), which other jobs shared (load average {d['load_start'][0]} at the start,
{d['load_end'][0]} at the end){_reruns(d)}: wall times are noisy, and the p99s include the time
slices the scheduler gave to other processes. Rerun the command on your machine."""]
    if "speed" in d:
        ended = [r for r in d["speed"] if r["terminations"]]
        ended_line = "" if not ended else (
            " Episodes that ended during a speed run were reset and the timing went on: "
            + "; ".join(f"{r['scene']} {r['fidelity']}: {len(r['terminations'])} "
                        f"(`{r['terminations'][0].split(':')[0]}`)" for r in ended) + ".")
        parts += [f"""**Speed.** Per preset and legged-base fidelity (`any`: no legged base, so
`gait` and `ideal` are one scene), the env under its most demanding everyday command: the whole
team moving with the object at half stick, 2 s forward then 2 s back (group 5 with two or more
mobile bases, group 3 with one, group 4 with none), OptiTrack localisation, 20 Hz control,
200 Hz physics (5 ms), the gait updated at 100 Hz. *env steps/s*: control steps per wall second;
*RTF*: simulated seconds per wall second; *bare mj_step*: MuJoCo's step alone on the same model
from the same state; *bare / env*: how much faster the physics alone runs than the whole env;
*physics share*: the part of an env step spent in `mj_step`. The second table splits the
controllers' cost: the arm IK (mink + daqp, all arms) per control step, the legged controller
per update and per control step
(all legged bases), and the tracker (sampling, delivery, estimates) per control
step.{ended_line}""", speed_tables(d["speed"])]
    if "scaling" in d:
        parts += ["""**Scaling.** One to six A1-class robots with the `coop6` arm around one object
(`coopmanip.bench.ring_scene`: two face each other across the bar, three or more stand around a
disc): wall time per simulated second. *env*: the whole env, group 5 with every base walking as
a formation at half stick (2 to 6 robots: the env needs two manipulators, Equation 1);
*physics + low level*: `mj_step`, the base drivers (the gait) and the arm servos, holding still,
without IK, tracker or env (1 to 6). Grasps in this section cannot slip
(`GraspConfig(force_limit=1e4, torque_limit=1e4)`): it measures cost (with the default limits a
large team's grasped start can slip; `benchmarks/ring_force.py` measures when).""",
                  scaling_table(d["scaling"])]
    if "quality" in d:
        failed = [q for q in d["quality"] if not q["passed"]]
        verdict = ("Every check of every script passed." if not failed else "Missed: " + "; ".join(
            f"`{q['script']}` ({q['termination'] or 'its checks'})" for q in failed) + ".")
        parts += [f"""**Quality.** The shipped experiment scripts replayed headless, as `coopmanip
replay NAME` does (ground-truth poses for the metrics; the controllers see the localiser). EE
tracking is each arm's distance to the target its IK was given, and the internal force the
squeeze or stretch between the hands (the env samples it, and its slip test, on every fifth
physics step: two samples per 50 ms control step); the formation error is the follower's pose in
the leader's frame against the one it had at mode entry; the circle error is how far
the EEs leave the circles of Figures 7-8. *in check window*: over the script's own checked
interval (after its 3 s settle). {verdict}""", quality_table(d["quality"])]
    if "peer" in d:
        ours = next((r for r in d.get("speed", []) if r["scene"] == "fixed-pair"), None)
        line = peer_ratio_line(d["peer"])
        parts += ["""**Peer.** robosuite's `TwoArmLift` (two fixed Pandas, its default
controller: operational-space control, 20 Hz, 500 Hz physics, random actions), measured in the
same run, next to our `fixed-pair` row (two fixed arms, bimanual mode, 20 Hz). The physics
rates differ: robosuite steps at 500 Hz, coopmanip at 200 Hz (5 ms), so per simulated second
robosuite runs 2.5 times as many physics steps; the bare columns show each physics alone.""",
                  peer_table(d["peer"], ours) + (f"\n\n{line}" if line else ""),
                  f"""robosuite needs its own virtual environment
(1.5.2 pins `mink==0.0.5` where coopmanip needs mink >= 1, and on MuJoCo 4 its `TwoArmLift`
fails at reset):

```bash
python -m venv ~/.venvs/robosuite
~/.venvs/robosuite/bin/pip install robosuite==1.5.2 "mujoco>=3.3,<3.4"
OPENBLAS_NUM_THREADS=1 coopmanip bench --robosuite-python ~/.venvs/robosuite/bin/python
# or: export {ROBOSUITE_ENV_VAR}=~/.venvs/robosuite/bin/python
```

Without it (and without robosuite in coopmanip's own environment) the row reads "not measured
(robosuite not importable)", never a number."""]
    if "speed" in d:
        parts += ["""**Speed targets.** The one-core targets, from the rows above (and the peer
row) of this run. The second-to-last column is from the same row: the time left for everything
but the physics at the target, against what it takes now, the physics as it is
(`python benchmarks/profile_step.py` shows where that time goes). The training-throughput
target is `benchmarks/throughput.py`'s (README, "Performance").""",
                  targets_table(_bench_targets(d))]
    if soak and soak.get("runs"):
        parts += ["""**Soak.** `OPENBLAS_NUM_THREADS=1 nohup python benchmarks/soak.py &` (hours):
an hour of simulated time of random valid commands per preset (a new mode every 0.5-3 s, nine in
ten of them cooperative; random axes; now and then one gripper opens), episodes of up to
10 minutes, a 40 m x 40 m tracking volume. It writes `benchmarks/results/soak.json` after every
episode; every episode that ended is explained there (its last commands, the arm IK's residual,
the peak internal force). *of which group 1*: force-limit ends right after a group-1 mode drove
one robot alone (the controller holds such a command while another hand holds the object too,
so these are one-handed holds overloaded).""", soak_table(soak)]
    return "\n\n".join(parts) + "\n"


# ------------------------------------------------------------------------------ run

_QUIET = False


def _progress(msg: str) -> None:
    if not _QUIET:
        print(f"  .. {msg}", file=sys.stderr, flush=True)


def render(result: dict[str, Any]) -> str:
    """Every table of a bench result, as Markdown (what ``run`` prints)."""
    parts = [f"coopmanip bench{' --quick' if result['quick'] else ''}: "
             f"{result['machine']['cpus']} CPUs, load average {result['load_start']} at the "
             f"start, {result['load_end']} at the end; {result['wall_s']:.0f} s"]
    if "speed" in result:
        parts += ["### Speed (per preset and fidelity)", speed_tables(result["speed"])]
    if "scaling" in result:
        parts += ["### Scaling (wall time per simulated second)", scaling_table(result["scaling"])]
    if "quality" in result:
        parts += ["### Quality (shipped scripts, replayed)", quality_table(result["quality"])]
    if "peer" in result:
        ours = next((r for r in result.get("speed", []) if r["scene"] == "fixed-pair"), None)
        parts += ["### Peer", peer_table(result["peer"], ours)]
        line = peer_ratio_line(result["peer"])
        if line:
            parts.append(line)
    if "speed" in result:
        parts += ["### Speed targets", targets_table(_bench_targets(result))]
    return "\n\n".join(parts) + "\n"


def _bench_targets(result: dict[str, Any]) -> list[dict[str, Any]]:
    """The targets a bench run measures (the PPO row is ``benchmarks/throughput.py``'s)."""
    return [t for t in speed_targets(result) if t["source"] == "coopmanip bench"]


def run(quick: bool = False, out: str | Path | None = None, *,
        sections: Sequence[str] = SECTIONS, robosuite_python: str | None = None,
        quiet: bool = False, merge: bool = False) -> dict[str, Any]:
    """Run the benchmark, print its tables and write its JSON.

    Args:
        quick: the short smoke-test run (under 2 minutes).
        out: the JSON file (default ``benchmarks/results/bench.json``, or ``bench_quick.json``
            with ``quick``, relative to the current directory); a Markdown copy of the
            tables is written beside it (``.md``).
        sections: which of :data:`SECTIONS` to run.
        robosuite_python: an interpreter that can import robosuite (see :func:`peer`).
        quiet: no progress lines on stderr.
        merge: keep the sections of an existing ``out`` file that this run does not measure
            (a rerun of one section beside the others); the document then records each
            section's own run under ``section_runs`` (start, wall time, load, machine).

    Returns:
        The result document (what the JSON holds).
    """
    from coopmanip.errors import UnknownNameError

    global _QUIET
    for s in sections:
        if s not in SECTIONS:
            raise UnknownNameError("bench section", s, SECTIONS)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    _QUIET = quiet
    path = Path(out) if out is not None else _default_out(quick)
    t0 = time.perf_counter()
    result: dict[str, Any] = {"quick": quick, "machine": _machine(), "load_start": _load(),
                              "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                              "sections": list(sections)}
    if "speed" in sections:
        result["speed"] = speed(quick)
    if "scaling" in sections:
        result["scaling"] = scaling(quick)
    if "quality" in sections:
        result["quality"] = quality(quick)
    if "peer" in sections:
        result["peer"] = peer(quick, robosuite_python)
        _progress(f"peer: {'measured' if result['peer'].get('measured') else 'not measured'}")
    result["load_end"] = _load()
    result["wall_s"] = time.perf_counter() - t0
    if merge and path.is_file():
        result = _merged(json.loads(path.read_text()), result)
    if "speed" in result:
        result["targets"] = _bench_targets(result)
    text = render(result)
    print(text)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(_finite(result), indent=2, allow_nan=False) + "\n")
    os.replace(tmp, path)
    path.with_suffix(".md").write_text(text)
    print(f"wrote {path} and {path.with_suffix('.md')}")
    return result


def _merged(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """``old`` with the sections ``new`` measured replaced by ``new``'s, and where each section of
    the result was run (``section_runs``)."""
    if old.get("quick") != new["quick"]:
        from coopmanip.errors import ConfigError

        raise ConfigError("--merge joins runs of one kind: the file holds a "
                          f"{'quick' if old.get('quick') else 'full'} run, this is a "
                          f"{'quick' if new['quick'] else 'full'} one")
    run_of = {k: old[k] for k in ("started", "wall_s", "load_start", "load_end", "machine")}
    runs = old.get("section_runs") or {s: run_of for s in old.get("sections", []) if s in old}
    this = {k: new[k] for k in ("started", "wall_s", "load_start", "load_end", "machine")}
    out = dict(old)
    for s in new["sections"]:
        out[s] = new[s]
        runs[s] = this
    out["sections"] = [s for s in SECTIONS if s in out]
    out["section_runs"] = {s: runs[s] for s in out["sections"]}
    return out


def _finite(o: Any) -> Any:
    """``o`` with every non-finite float replaced by ``None`` (JSON has no NaN)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def _default_out(quick: bool) -> Path:
    return Path("benchmarks/results") / ("bench_quick.json" if quick else "bench.json")


def write_docs(md: str | Path, result: dict[str, Any],
               soak_json: str | Path = "benchmarks/results/soak.json") -> Path:
    """Write :func:`performance_markdown` of ``result`` (and the soak, if its JSON exists), as
    the ``performance`` block of ``coopmanip publish`` (its markers around the page)."""
    from coopmanip.publish import wrap

    soak_path = Path(soak_json)
    soak = json.loads(soak_path.read_text()) if soak_path.is_file() else None
    out = Path(md)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(wrap("performance", performance_markdown(result, soak)) + "\n")
    return out


def _cmd(args: argparse.Namespace) -> int:
    from coopmanip.errors import ConfigError

    if args.docs_only:
        if not args.docs:
            raise ConfigError("--docs-only needs --docs MD (the file to write)")
        src = Path(args.out) if args.out else _default_out(args.quick)
        if not src.is_file():
            raise ConfigError(f"--docs-only renders an earlier run's JSON, and {str(src)!r} "
                              "does not exist; run coopmanip bench first")
        print(f"wrote {write_docs(args.docs, json.loads(src.read_text()))}")
        return 0
    sections = tuple(s.strip() for s in args.only.split(",")) if args.only else SECTIONS
    result = run(args.quick, args.out, sections=sections,
                 robosuite_python=args.robosuite_python, quiet=args.quiet, merge=args.merge)
    if args.docs:
        print(f"wrote {write_docs(args.docs, _finite(result))}")
    return 0


def add_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``bench`` sub-command on the ``coopmanip`` parser's sub-parsers."""
    p = subparsers.add_parser(
        "bench", help="speed, scaling, quality and a peer row: tables + JSON",
        description="Measure speed (per preset and fidelity), scaling (1-6 robots), quality "
                    "(the shipped scripts' tracking, formation and internal-force figures) and "
                    "robosuite's TwoArmLift as a peer; print the tables and write JSON.")
    p.add_argument("--quick", action="store_true", help="short smoke-test run (< 2 min)")
    p.add_argument("--out", default=None, help="JSON file (default benchmarks/results/"
                                               "bench.json, bench_quick.json with --quick)")
    p.add_argument("--only", default=None, metavar="SECTIONS",
                   help=f"comma-separated subset of {','.join(SECTIONS)}")
    p.add_argument("--robosuite-python", default=None, metavar="PATH",
                   help="a Python that can import robosuite, for the peer row (default: "
                        f"${ROBOSUITE_ENV_VAR}, else this one if it has robosuite)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--merge", action="store_true",
                   help="with --only: keep the other sections of the existing --out file "
                        "(each section's run is recorded under 'section_runs')")
    p.add_argument("--docs", default=None, metavar="MD",
                   help="also write README's 'Performance' section (text and tables) to MD, "
                        "with the soak's table from benchmarks/results/soak.json if present")
    p.add_argument("--docs-only", action="store_true",
                   help="with --docs: do not run, render the JSON at --out (default the full "
                        "run's) instead")
    p.set_defaults(func=_cmd)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m coopmanip.bench`` (the same options as ``coopmanip bench``)."""
    parser = argparse.ArgumentParser(prog="coopmanip")
    add_cli(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["bench", *(sys.argv[1:] if argv is None else argv)])
    from coopmanip.errors import CoopManipError

    try:
        return int(args.func(args))
    except CoopManipError as exc:
        print(f"coopmanip bench: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


__all__ = ["ROBOSUITE_ENV_VAR", "SECTIONS", "SPEED_TARGETS", "add_cli", "peer",
           "performance_markdown", "render", "ring_scene", "run", "speed_row", "speed_target",
           "speed_targets", "targets_table", "write_docs"]
