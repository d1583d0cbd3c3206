"""Arm IK: time per control step, and how well the closed arm loop tracks group-4 motions.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/arm_ik.py`` (prints two tables, writes
``benchmarks/results/arm_ik.json``).

- Timing: one control step of the IK is ``ArmIK.set_bases`` + ``ArmIK.solve`` (both arms, their
  estimated bases and the object pose given, collision avoidance on), on a stream of targets
  that rolls the held object 30 deg at 0.3 rad/s and back (and 10 deg on ``paper-real``,
  whose coop6 arm cannot follow 30 deg). Scenes: ``fixed-pair`` and ``paper-real`` (A1 +
  coop6, Aliengo + ViperX). Both IK iteration counts are timed (the
  default is 2: one Newton step leaves ~0.4 mm of residual a step). Target: p99 < 1 ms.
- Tracking: the closed loop of ``tests/arm_harness.py`` on ``fixed-pair`` holding the bar
  (IK -> servo -> physics, ground-truth poses): roll and yaw 30 deg at 0.3 rad/s and back,
  translations of 10 cm at 0.1 m/s and back along x, y, z; the rate ramps in 0.1 s (and, for
  the rotations, also with an instantaneous reversal). Per EE: tracking RMS / max, distance off
  the circle (rotations) or the line (translations); internal force max; IK residual max.

Timings are wall-clock on whatever machine runs this, and this process's CPU time per call
(``time.process_time``), which other processes on a shared machine cannot inflate by
preempting it (they still share caches).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from arm_harness import (  # noqa: E402
    CONTROL_DT,
    ArmLoop,
    circle_deviation,
    pose,
    rotation_motion,
    translation_motion,
)

from coopmanip.controllers.arm_ik import ArmIK, IKConfig  # noqa: E402
from coopmanip.models.scene import build_scene, reset_to_start, scene_layout  # noqa: E402

OUT = HERE / "results" / "arm_ik.json"
TARGET_P99_MS = 1.0


def _roll_stream(scene: str, degrees: float
                 ) -> tuple[dict, np.ndarray, list[dict[str, np.ndarray]]]:
    """Base poses, object pose and a roll's EE targets for ``scene`` from its start keyframe:
    ``degrees`` at 0.3 rad/s and back."""
    m = build_scene(scene)
    d = mujoco.MjData(m)
    reset_to_start(m, d)
    layout = scene_layout(scene)
    bases = {r.name: pose(d.body(r.base_body).xpos, d.body(r.base_body).xmat)
             for r in layout.robots}
    obj = pose(d.body("object").xpos, d.body("object").xmat)
    ee = {r.name: pose(d.site(r.ee_site).xpos, d.site(r.ee_site).xmat) for r in layout.robots}
    t_oe = {n: np.linalg.inv(obj) @ e for n, e in ee.items()}
    diameter = ee[layout.robots[1].name][:3, 3] - ee[layout.robots[0].name][:3, 3]
    axis = np.cross([0.0, 0.0, 1.0], diameter)
    motion, duration = rotation_motion(axis / np.linalg.norm(axis), math.radians(degrees), 0.3,
                                       0.1)
    stream = []
    for k in range(1, int(round(duration / CONTROL_DT)) + 1):
        mo = motion(k * CONTROL_DT)
        t_wo = obj.copy()
        t_wo[:3, :3] = mo[:3, :3] @ obj[:3, :3]
        stream.append({n: t_wo @ t for n, t in t_oe.items()})
    return bases, obj, stream


def time_ik(scene: str, degrees: float, iterations: int, repeats: int = 8) -> dict:
    bases, obj, stream = _roll_stream(scene, degrees)
    m = build_scene(scene)
    d = mujoco.MjData(m)
    reset_to_start(m, d)
    ik = ArmIK(scene, IKConfig(iterations=iterations))
    times, cpu, residual = [], [], 0.0
    for rep in range(repeats):
        ik.set_bases(bases, obj)
        ik.sync(m, d)
        for targets in stream:
            t0, c0 = time.perf_counter(), time.process_time()
            ik.set_bases(bases, obj)
            res = ik.solve(targets, CONTROL_DT)
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            if rep > 0:  # the first pass warms caches and the QP solver
                times.append(dt)
                cpu.append(dc)
                residual = max(residual, *res.pos_error.values())
    ms = np.asarray(times) * 1e3
    cpu_ms = np.asarray(cpu) * 1e3  # this process's CPU time: what other processes cannot add
    return {"scene": scene, "roll_deg": degrees, "iterations": iterations,
            "calls": int(ms.size),
            "p50_ms": float(np.percentile(ms, 50)), "p90_ms": float(np.percentile(ms, 90)),
            "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max()),
            "cpu_p50_ms": float(np.percentile(cpu_ms, 50)),
            "cpu_p99_ms": float(np.percentile(cpu_ms, 99)),
            "ik_residual_max_mm": residual * 1e3,
            "collision_pairs": int(sum(len(lim.geom_id_pairs) for lim in ik.limits
                                       if hasattr(lim, "geom_id_pairs")))}


def track(loop: ArmLoop, start, kind: str, ramp: float) -> dict:
    loop.restore(start)
    ee0 = {n: loop.ee_pose(n)[:3, 3].copy() for n in loop.names}
    centre = 0.5 * (ee0["r1"] + ee0["r2"])
    radius = 0.5 * float(np.linalg.norm(ee0["r2"] - ee0["r1"]))
    if kind in ("roll", "yaw"):
        up = np.array([0.0, 0.0, 1.0])
        axis = up if kind == "yaw" else np.cross(up, ee0["r2"] - ee0["r1"])
        axis = axis / np.linalg.norm(axis)
        motion, duration = rotation_motion(axis, math.radians(30), 0.3, ramp)
    else:
        axis = np.eye(3)["xyz".index(kind)]
        motion, duration = translation_motion("xyz".index(kind), 0.1, 0.1, ramp)
    run = loop.run(loop.object_motion(motion), duration + 0.5)
    row = {"motion": kind, "ramp_s": ramp, "grasped": bool(run.grasped.all()),
           "events": [f"{e.robot} {e.kind}: {e.reason}" for e in run.events],
           "internal_max_N": float(max(run.internal)),
           "ik_residual_max_mm": 1e3 * max(max(v) for v in run.residual.values()),
           "loop_ik_p50_ms": float(np.percentile(run.ik_seconds, 50) * 1e3),
           "loop_ik_p99_ms": float(np.percentile(run.ik_seconds, 99) * 1e3), "ee": {}}
    for n in loop.names:
        path = np.asarray(run.paths[n])
        if kind in ("roll", "yaw"):
            radial, off = circle_deviation(path, centre, radius, axis)
            path_dev = float(np.hypot(radial, off).max())
        else:
            rel = path - ee0[n]
            path_dev = float(np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1).max())
        row["ee"][n] = {"rms_mm": 1e3 * run.rms(n), "max_mm": 1e3 * run.max(n),
                        "path_dev_mm": 1e3 * path_dev}
    return row


def main() -> dict:
    # paper-real's coop6 arm cannot follow a 30 deg roll (~0.1 m residual at the top): 10 deg
    # is inside both arms' workspaces
    timing = [time_ik(scene, deg, it) for scene, deg in
              (("fixed-pair", 30.0), ("paper-real", 30.0), ("paper-real", 10.0)) for it in (2, 1)]
    print(f"{'scene':<12}{'roll':>5}{'iter':>5}{'calls':>7}{'p50 ms':>9}{'p90 ms':>9}"
          f"{'p99 ms':>9}{'max ms':>9}{'cpu p50':>9}{'cpu p99':>9}{'res mm':>8}{'pairs':>7}")
    for r in timing:
        print(f"{r['scene']:<12}{r['roll_deg']:>5.0f}{r['iterations']:>5}{r['calls']:>7}"
              f"{r['p50_ms']:>9.3f}{r['p90_ms']:>9.3f}{r['p99_ms']:>9.3f}{r['max_ms']:>9.2f}"
              f"{r['cpu_p50_ms']:>9.3f}{r['cpu_p99_ms']:>9.3f}"
              f"{r['ik_residual_max_mm']:>8.3f}{r['collision_pairs']:>7}")

    loop = ArmLoop("fixed-pair")
    start = loop.snapshot()
    runs = [track(loop, start, k, 0.1) for k in ("roll", "yaw", "x", "y", "z")]
    runs += [track(loop, start, k, 0.0) for k in ("roll", "yaw")]
    print()
    print(f"{'motion':<7}{'ramp':>6}{'rms1':>7}{'max1':>7}{'path1':>7}{'rms2':>7}{'max2':>7}"
          f"{'path2':>7}{'F_int N':>9}{'ik res':>8}{'held':>6}   (mm unless stated)")
    for r in runs:
        e1, e2 = r["ee"]["r1"], r["ee"]["r2"]
        print(f"{r['motion']:<7}{r['ramp_s']:>6.1f}{e1['rms_mm']:>7.2f}{e1['max_mm']:>7.2f}"
              f"{e1['path_dev_mm']:>7.2f}{e2['rms_mm']:>7.2f}{e2['max_mm']:>7.2f}"
              f"{e2['path_dev_mm']:>7.2f}{r['internal_max_N']:>9.1f}"
              f"{r['ik_residual_max_mm']:>8.3f}{str(r['grasped']):>6}")
    default = [r for r in timing if r["iterations"] == IKConfig().iterations
               and (r["scene"], r["roll_deg"]) != ("paper-real", 30.0)]
    result = {
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
                    "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")},
        "target_p99_ms": TARGET_P99_MS,
        "default_iterations": IKConfig().iterations,
        "p99_ok": {r["scene"]: r["p99_ms"] < TARGET_P99_MS for r in default},
        "cpu_p99_ok": {r["scene"]: r["cpu_p99_ms"] < TARGET_P99_MS for r in default},
        "timing": timing,
        "tracking_fixed_pair": runs,
        "bounds": {"rms_mm": 3.0, "max_mm": 8.0, "path_dev_mm": 3.0, "internal_N": 20.0},
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2))
    print(f"\np99 < {TARGET_P99_MS} ms at the default {IKConfig().iterations} iterations: "
          f"wall {result['p99_ok']}, CPU {result['cpu_p99_ok']}")
    print(f"(load average {result['machine']['load_avg_1min']:.2f} on {os.cpu_count()} cores; "
          f"wrote {OUT})")
    return result


if __name__ == "__main__":
    main()
