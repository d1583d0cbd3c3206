"""Internal force of a grasped start, holding still, for 2 to 6 robots around one object.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/ring_force.py [SECONDS]`` (default 5 s; prints
a table, writes ``benchmarks/results/ring_force.json``; README's Limits sentence on large teams
is generated from it by ``coopmanip publish``).

Scenes: ``coopmanip.bench.ring_scene(n, 'ideal')`` (A1-class bases with the ``coop6`` arm; two
face each other across the bar, three or more stand around a disc), ``start='grasped'``, the
env's defaults otherwise (OptiTrack, 20 Hz control, the default grasp limits). The team holds
still: the cooperative mode over every arm (group 4) with zero axes and closed grippers, with
``Limits(stop_on_slip=False)`` so that a slip is recorded and the run goes on with the
remaining grasps.

Recorded per team size: the internal force at reset (from the reset's constraint forces), at
the first control step and its largest value over the run, and every slip with its time. The
internal force is the env's ``info["internal_force"]``: the largest of the samples the env takes
in each control step (see ``FORCE_SAMPLING``).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "ring_force.json"
#: how the env samples the internal force and the slip test (``CoopManipEnv.step``)
FORCE_SAMPLING = "every 5th physics step (25 ms): 2 of the 10 physics steps of a control step"


def hold(n: int, seconds: float, seed: int = 0) -> dict:
    from coopmanip.bench import ring_scene
    from coopmanip.envs.teleop_env import CoopManipEnv, Limits

    cfg = ring_scene(n, "ideal")
    env = CoopManipEnv(scene=cfg, base_fidelity="ideal", limits=Limits(stop_on_slip=False))
    try:
        mode = max((m for m in env.modes if m.group == 4), key=lambda m: len(m.arms))
        env.reset(seed=seed, options={"mode": mode.id})
        at_reset = env.grasp.internal_force(env.grasp.wrenches(env.data))
        action = {"mode": mode.id, "axes": np.zeros(6, np.float32),
                  "grip": np.ones(len(env.layout.robots), np.int8)}
        forces, slips, ended = [], [], ""
        t0 = time.perf_counter()
        for _ in range(int(round(seconds / env.control_dt))):
            _, _, terminated, _, info = env.step(action)
            forces.append(float(info["internal_force"]))
            slips += [{"robot": e.robot, "t_s": round(float(env.data.time), 4),
                       "reason": e.reason} for e in info["grasp_events"] if e.kind == "slipped"]
            if terminated:
                ended = info["termination"]
                break
        wall = time.perf_counter() - t0
        k = int(np.argmax(forces))
        return {
            "robots": n, "scene": cfg.name, "object": cfg.object.shape,
            "object_size_m": cfg.object.length, "fidelity": "ideal", "mode": mode.label,
            "seconds": len(forces) * env.control_dt, "seed": seed,
            "internal_force_at_reset_N": at_reset,
            "internal_force_first_step_N": forces[0],
            "internal_force_max_N": forces[k], "internal_force_max_at_s": (k + 1) * env.control_dt,
            "internal_force_end_N": forces[-1],
            "slips": slips, "first_slip_s": slips[0]["t_s"] if slips else None,
            "grasps_at_end": int(env.grasp.grasped(env.data).sum()),
            "force_limit_N": env.grasp.config.force_limit,
            "slip_after_s": env.grasp.config.slip_after_s,
            "termination": ended, "wall_s": wall,
        }
    finally:
        env.close()


def table(rows: list[dict]) -> str:
    """The rows as a Markdown table."""
    head = ["robots", "object", "internal force at reset [N]", "first control step [N]",
            "max [N] (at [s])", "slips (first at [s])", "grasps held at the end"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        slips = (f"{len(r['slips'])} ({r['first_slip_s']:.2f})" if r["slips"] else "0")
        lines.append(f"| {r['robots']} | {r['object']} {r['object_size_m']:.2f} m | "
                     f"{r['internal_force_at_reset_N']:.1f} | "
                     f"{r['internal_force_first_step_N']:.1f} | "
                     f"{r['internal_force_max_N']:.1f} ({r['internal_force_max_at_s']:.2f}) | "
                     f"{slips} | {r['grasps_at_end']} of {r['robots']} |")
    return "\n".join(lines)


def main(seconds: float = 5.0) -> dict:
    import mujoco

    rows = []
    for n in range(2, 7):
        rows.append(hold(n, seconds))
        r = rows[-1]
        print(f"  .. {n} robots: {r['internal_force_first_step_N']:.1f} N at the first step, "
              f"max {r['internal_force_max_N']:.1f} N, {len(r['slips'])} slip(s)",
              file=sys.stderr, flush=True)
    out = {"benchmark": "grasped start holding still, ideal bases, coopmanip.bench.ring_scene",
           "seconds": seconds, "force_sampling": FORCE_SAMPLING,
           "machine": {"cpus": os.cpu_count(), "mujoco": mujoco.__version__},
           "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "rows": rows}
    print(table(rows))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {OUT}")
    return out


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 5.0)
