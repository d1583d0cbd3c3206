"""How long does building a scene take? Target: a 6-robot scene in under 2 s.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/build_scene.py`` (prints a table, writes
``benchmarks/results/build_scene.json``).
"""

from __future__ import annotations

import json
import math
import statistics
import time
from pathlib import Path

from coopmanip.models.config import PRESETS, ObjectConfig, RobotConfig, SceneConfig
from coopmanip.models.scene import build_scene

OUT = Path(__file__).parent / "results" / "build_scene.json"


def six_robots() -> SceneConfig:
    kinds = [("a1", "coop6"), ("aliengo", "vx300s"), ("husky", "gen3"),
             ("dingo_o", "vx300s"), ("pedestal", "vx300s"), ("a1", "coop6")]
    robots = []
    for i, (b, a) in enumerate(kinds):
        ang = 2 * math.pi * i / 6
        robots.append(RobotConfig(f"r{i + 1}", b, a, pos=(1.6 * math.cos(ang), 1.6 * math.sin(ang)),
                                  yaw=ang + math.pi))
    return SceneConfig(tuple(robots), object=ObjectConfig(shape="disc", length=1.0), start="free",
                       name="six-mixed")


def main(repeats: int = 5) -> dict:
    scenes = {name: cfg for name, cfg in PRESETS.items()}
    scenes["six-mixed"] = six_robots()
    rows = {}
    for name, cfg in scenes.items():
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            model = build_scene(cfg)
            times.append(time.perf_counter() - t0)
        rows[name] = {"robots": len(cfg.robots), "median_s": statistics.median(times),
                      "max_s": max(times), "nbody": model.nbody, "nv": model.nv}
    print(f"{'scene':<14}{'robots':>7}{'median s':>10}{'max s':>8}{'bodies':>8}{'dofs':>6}")
    for name, r in rows.items():
        print(f"{name:<14}{r['robots']:>7}{r['median_s']:>10.3f}{r['max_s']:>8.3f}"
              f"{r['nbody']:>8}{r['nv']:>6}")
    result = {"target_six_robots_s": 2.0, "scenes": rows,
              "six_robots_ok": rows["six-mixed"]["max_s"] < 2.0}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2))
    print(f"six robots under 2 s: {result['six_robots_ok']}  (wrote {OUT})")
    return result


if __name__ == "__main__":
    main()
