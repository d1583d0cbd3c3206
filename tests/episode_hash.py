"""Fingerprints of whole episodes: a SHA-256 over every step's observation, reward, flags and
``qpos``, for every preset at ``gait`` and ``ideal``, with a tracker dropout and with a grasp
slip. A refactor that must not change behaviour keeps them bit for bit.

    python tests/episode_hash.py --record   # rewrite tests/data/episode_hashes.json

The fingerprints depend on the floating-point stack, so the file records the versions of the
packages an episode computes with (:data:`PACKAGES`) and the machine they were taken on;
elsewhere the test is skipped with that reason.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "data" / "episode_hashes.json"
STEPS = 200
PRESETS = ("paper-real", "paper-sim", "fixed-pair", "fixed-mobile", "trio")
FIDELITIES = ("gait", "ideal")
AXES = np.array([0.6, -0.4, 0.5, 0.3, -0.3, 0.8], np.float32)


#: the packages whose arithmetic an episode goes through (physics, IK and its QP solver)
PACKAGES = ("mujoco", "numpy", "mink", "qpsolvers", "daqp", "scipy")


def stack() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "absent"
    return {**out, "machine": platform.machine(), "python": platform.python_version()}


def _feed(h: hashlib._Hash, obs: dict, reward: float, terminated: bool, truncated: bool,
          qpos: np.ndarray) -> None:
    for k in sorted(obs):
        h.update(k.encode())
        h.update(np.ascontiguousarray(obs[k]).tobytes())
    h.update(np.float64(reward).tobytes())
    h.update(bytes([terminated, truncated]))
    h.update(qpos.tobytes())


def commands(env) -> list[dict]:
    """Every mode group the scene has, in order, each for STEPS / groups steps at a fixed
    mixed stick, grips closed; the stick changes sign halfway through each group."""
    modes = env.unwrapped.modes
    groups = sorted({m.group for m in modes})
    first = [next(m for m in modes if m.group == g) for g in groups]
    n = len(env.unwrapped.layout.robots)
    per = STEPS // len(first)
    out = []
    for k in range(STEPS):
        mode = first[min(k // per, len(first) - 1)]
        sign = 1.0 if (k % per) < per // 2 else -1.0
        out.append({"mode": mode.id, "axes": sign * AXES, "grip": np.ones(n, np.int8)})
    return out


def run_case(name: str) -> str:
    import gymnasium as gym

    import coopmanip  # noqa: F401
    from coopmanip.controllers.grasp import GraspConfig
    from coopmanip.envs.teleop_env import Limits
    from coopmanip.localisation import Dropout, TrackerConfig

    kw: dict = {"limits": Limits(stop_on_slip=False)}
    if name == "dropout":
        preset, fid = "paper-real", "gait"
        kw["localisation"] = TrackerConfig(
            volume=((-4.0, 4.0), (-4.0, 4.0), (0.0, 2.5)),
            dropouts=(Dropout("r2/trunk", 1.0, 0.5),))
        cmds = [{"mode": 9, "axes": np.array([0.5, 0, 0, 0, 0, 0.2], np.float32),
                 "grip": np.ones(2, np.int8)} for _ in range(STEPS)]
    elif name == "slip":
        # the bar lifted at full stick with grasps that hold 4 N: each hand carries ~5 N
        preset, fid = "fixed-pair", "gait"
        kw["grasp"] = GraspConfig(force_limit=4.0)
        cmds = [{"mode": 2, "axes": np.array([0, 0, 1.0, 0, 0, 0], np.float32),
                 "grip": np.ones(2, np.int8)} for _ in range(STEPS)]
    else:
        preset, fid = name.split(":")
        cmds = None
    env = gym.make("coopmanip/Teleop-v0", scene=preset, base_fidelity=fid,
                   disable_env_checker=True, **kw)
    h = hashlib.sha256()
    obs, _ = env.reset(seed=7)
    _feed(h, obs, 0.0, False, False, env.unwrapped.data.qpos)
    slipped = 0
    for a in cmds or commands(env):
        obs, r, term, trunc, info = env.step(a)
        slipped += sum(e.kind == "slipped" for e in info["grasp_events"])
        _feed(h, obs, r, term, trunc, env.unwrapped.data.qpos)
    env.close()
    if name == "slip":
        assert slipped > 0, "the slip case no longer slips"
    return h.hexdigest()


def cases() -> list[str]:
    return [f"{p}:{f}" for p in PRESETS for f in FIDELITIES] + ["dropout", "slip"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--record", action="store_true", help=f"write {RESULTS.name}")
    args = ap.parse_args(argv)
    got = {c: run_case(c) for c in cases()}
    for c, v in got.items():
        print(f"{c:24s} {v}")
    if args.record:
        RESULTS.parent.mkdir(exist_ok=True)
        RESULTS.write_text(json.dumps({"stack": stack(), "steps": STEPS, "hashes": got},
                                      indent=1) + "\n")
        print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
