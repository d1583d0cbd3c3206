"""The team on uneven ground: group 5 carrying the object on ``paper-real`` over rough ground
and up a slope.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/terrain.py`` (prints a table, writes
``benchmarks/results/terrain.json``; about 5 min). ``--quick``: 3 episodes of 10 s each.
``tests/test_terrain.py`` runs a short version.

Targets (the bounds this benchmark checks): group 5 with the object held, at ``gait`` with the
default estimator and tracker, over ``terrain='rough'`` (2 cm of random bumps) and
``terrain='slope'`` (5 deg, rising from x = 1.2 m): 0 falls in 20 episodes each, no drop,
formation RMS <= 5 cm (the true relative base pose against the one at the start).

How it is measured: ``coopmanip/Teleop-v0`` at 20 Hz; the leader ``r1`` is driven through the
group-5 axes by a random stick held 2 s at a time: forward (the slope's way up) at 0.5 to 1
three times in four, else back, and half the time a sideways and a yaw part in [-1, 1]; 20 s
per episode. The tracking volume is 20 m x 20 m. The formation error is the followers' true
planar pose in the leader's frame against its value at the start (the simulator's trunk
poses); the climb is the highest a trunk rose above its start.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "results" / "terrain.json"
VOLUME = ((-10.0, 10.0), (-10.0, 10.0), (-0.5, 3.0))
TARGET_RMS_M = 0.05


def episode(terrain, seed: int, seconds: float) -> dict:
    import gymnasium as gym

    import coopmanip  # noqa: F401
    from coopmanip.geometry import se2_relative, yaw_of_mat

    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", terrain=terrain,
                   localisation={"volume": VOLUME}, disable_env_checker=True)
    u = env.unwrapped
    env.reset(seed=seed)
    g5 = max((m for m in u.modes if m.group == 5), key=lambda m: len(m.bases)).id
    rng = np.random.default_rng(seed)
    bodies = [u.model.body(r.base_body).id for r in u.layout.robots]

    def planar(b: int) -> np.ndarray:
        return np.array([u.data.xpos[b][0], u.data.xpos[b][1], yaw_of_mat(u.data.xmat[b])])

    rel0 = [se2_relative(planar(bodies[0]), planar(b)) for b in bodies[1:]]
    z0 = [float(u.data.xpos[b][2]) for b in bodies]
    errs, climb, end = [], 0.0, ""
    grip = np.ones(len(bodies), np.int8)
    axes = np.zeros(6, np.float32)
    t0 = time.perf_counter()
    steps = int(round(seconds * 20))
    for k in range(steps):
        if k % 40 == 0:
            axes = np.zeros(6, np.float32)
            axes[0] = rng.uniform(0.5, 1.0) * (1.0 if rng.random() < 0.75 else -1.0)
            if rng.random() < 0.5:
                axes[1] = rng.uniform(-1.0, 1.0)
            if rng.random() < 0.5:
                axes[5] = rng.uniform(-1.0, 1.0)
        _, _, term, _, info = env.step({"mode": g5, "axes": axes, "grip": grip})
        for b, r0 in zip(bodies[1:], rel0):
            d = se2_relative(planar(bodies[0]), planar(b)) - r0
            errs.append(math.hypot(d[0], d[1]))
        climb = max(climb, max(float(u.data.xpos[b][2]) - z for b, z in zip(bodies, z0)))
        if term:
            end = info["termination"]
            break
    wall = time.perf_counter() - t0
    env.close()
    e = np.array(errs)
    return {"seed": seed, "termination": end, "seconds": (k + 1) / 20.0, "wall_s": wall,
            "formation_rms_m": float(np.sqrt(np.mean(e ** 2))), "formation_max_m": float(e.max()),
            "climb_m": climb}


def case(terrain, episodes: int, seconds: float) -> dict:
    rows = [episode(terrain, seed, seconds) for seed in range(episodes)]
    ends = [r["termination"] for r in rows]
    return {
        "terrain": terrain if isinstance(terrain, str) else terrain.kind,
        "episodes": episodes, "seconds": seconds,
        "falls": sum(t.startswith("fall") for t in ends),
        "drops": sum(t.startswith("drop") for t in ends),
        "other_ends": [t for t in ends if t and not t.startswith(("fall", "drop"))],
        "formation_rms_m": float(np.sqrt(np.mean([r["formation_rms_m"] ** 2 for r in rows]))),
        "formation_max_m": max(r["formation_max_m"] for r in rows),
        "climb_m_max": max(r["climb_m"] for r in rows),
        "episodes_detail": rows,
    }


def main(quick: bool = False) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from coopmanip.models.config import TerrainConfig

    n, secs = (3, 10.0) if quick else (20, 20.0)
    res = {"quick": quick, "target_formation_rms_m": TARGET_RMS_M, "cases": []}
    for t in (TerrainConfig("flat"), TerrainConfig("rough", amplitude_m=0.02),
              TerrainConfig("slope", slope_deg=5.0)):
        c = case(t, n, secs)
        c["config"] = {"kind": t.kind, "amplitude_m": t.amplitude_m,
                       "wavelength_m": t.wavelength_m, "slope_deg": t.slope_deg,
                       "slope_start_m": t.slope_start_m}
        res["cases"].append(c)
    print(table(res))
    if not quick:
        OUT.parent.mkdir(parents=True, exist_ok=True)
        OUT.write_text(json.dumps(res, indent=2) + "\n")
    return res


def table(res: dict) -> str:
    from coopmanip.bench import terrain_table

    return terrain_table(res)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 episodes of 10 s each")
    main(ap.parse_args().quick)
