"""Where an env step's time goes: wall time per control step of each piece, on one preset.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/profile_step.py [PRESET] [FIDELITY] [STEPS]``
(defaults ``paper-real gait 300``; prints a table, writes nothing), or ``... profile_step.py
--write [FILE]``: ``paper-real`` at ``gait`` and ``ideal`` and ``trio`` at ``gait``, each beside
bare ``mj_step`` on its model, into ``benchmarks/results/profile_step.json`` (docs/scale.md).
The env runs the bench workload (``coopmanip.bench``: the whole team moving with the object
at half stick). Each piece (``mj_step``, the base drivers, their gaits and trunk estimators,
the IK, the servo, the tracker, the team's command / estimate / per-physics-step work, the
coupling, the grasp wrenches, the observation...) is wrapped with a ``perf_counter`` timer, so
the whole step is a little slower than in ``coopmanip bench``; the pieces' shares are what
this is for. Nested pieces (``ArmIK.forward`` inside the estimate) are also counted in their
caller.
"""

from __future__ import annotations

import collections
import os
import sys
import time
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import coopmanip.envs.teleop_env as te  # noqa: E402
from coopmanip.bench import _workload  # noqa: E402
from coopmanip.envs.teleop_env import CoopManipEnv  # noqa: E402


def profile(preset: str = "paper-real", fidelity: str = "gait", steps: int = 300) -> dict:
    env = CoopManipEnv(scene=preset, base_fidelity=fidelity)
    env.reset(seed=0)
    mode, axes_of = _workload(env)
    grip = np.ones(len(env.layout.robots), np.int8)
    total: dict[str, float] = collections.defaultdict(float)
    calls: dict[str, int] = collections.defaultdict(int)

    def timed(label: str, fn: Any) -> Any:
        def w(*a: Any, **k: Any) -> Any:
            t = time.perf_counter()
            r = fn(*a, **k)
            total[label] += time.perf_counter() - t
            calls[label] += 1
            return r
        return w

    def wrap(obj: Any, name: str, label: str | None = None) -> None:
        setattr(obj, name, timed(label or f"{type(obj).__name__}.{name}", getattr(obj, name)))

    for name in ("solve", "forward"):
        wrap(env.ik, name)
    for name in ("apply", "set_targets"):
        wrap(env.servo, name)
    for name in ("update", "estimate"):
        wrap(env.localiser, name)
    for name in ("wrenches", "check_slip", "internal_force", "grasped"):
        wrap(env.grasp, name)
    for drv in env.drivers:
        wrap(drv, "apply", f"{type(drv).__name__}.apply")
        ctrl = getattr(drv, "controller", None)
        if ctrl is not None:
            wrap(ctrl, "compute", f"{type(ctrl).__name__}.compute")
        est = getattr(drv, "estimator", None)
        if est is not None:
            for name in ("sample", "update"):
                wrap(est, name, f"{type(est).__name__}.{name}")
    for name in ("command", "estimate", "status", "before_substep", "after_substep"):
        wrap(env.team, name, f"team.{name}")
    for name in ("_obs", "_view", "_check_action"):
        wrap(env, name)
    wrap(env, "step", "step")
    # the env module's own references to mujoco.mj_step and couple
    real_mujoco = te.mujoco

    class _Mujoco:
        mj_step = staticmethod(timed("mj_step", mujoco.mj_step))

        def __getattr__(self, name: str) -> Any:
            return getattr(real_mujoco, name)

    te.mujoco = _Mujoco()  # type: ignore[assignment]
    team_module = sys.modules[type(env.team).__module__]
    real_couple = team_module.couple  # type: ignore[attr-defined]
    team_module.couple = timed("couple", real_couple)  # type: ignore[attr-defined]
    try:
        def run(n: int) -> None:
            for k in range(n):
                a = {"mode": mode, "axes": axes_of(env.data.time), "grip": grip}
                *_, terminated, _, _ = env.step(a)
                if terminated:
                    env.reset(seed=k)

        run(20)  # warm up
        total.clear()
        calls.clear()
        run(steps)
    finally:
        te.mujoco = real_mujoco  # type: ignore[assignment]
        team_module.couple = real_couple  # type: ignore[attr-defined]
        env.close()
    step = total.pop("step") / steps
    calls.pop("step")
    print(f"{preset} {fidelity}: {1e3 * step:.2f} ms per {1e3 * env.control_dt:.0f} ms control "
          f"step (RTF {env.control_dt / step:.1f} with the timers on)")
    print(f"{'piece':28s} {'ms / step':>9s} {'calls / step':>12s} {'us / call':>9s}")
    for label, t in sorted(total.items(), key=lambda kv: -kv[1]):
        print(f"{label:28s} {1e3 * t / steps:9.3f} {calls[label] / steps:12.1f} "
              f"{1e6 * t / max(calls[label], 1):9.1f}")
    return {"step_s": step, "control_dt": env.control_dt,
            "pieces_s": {k: v / steps for k, v in total.items()},
            "calls_per_step": {k: calls[k] / steps for k in total}}


def _bare_rate(preset: str, fidelity: str, steps: int = 2000) -> float:
    """Real-time factor of bare ``mj_step`` on the preset's model from its start pose."""
    env = CoopManipEnv(scene=preset, base_fidelity=fidelity)
    env.reset(seed=0)
    m, d = env.model, env.data
    t = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    rate = steps * m.opt.timestep / (time.perf_counter() - t)
    env.close()
    return rate


def write(path: str) -> dict:
    """Profiles of ``paper-real`` at ``gait`` and ``ideal`` and ``trio`` at ``gait``, each
    beside bare ``mj_step`` on its model, as JSON (docs/scale.md's tables)."""
    import json

    from coopmanip.bench import _load, _machine

    out: dict[str, Any] = {"machine": _machine(), "load_before": _load(), "cases": []}
    for preset, fidelity in (("paper-real", "gait"), ("paper-real", "ideal"),
                             ("trio", "gait")):
        bare = _bare_rate(preset, fidelity)
        res = profile(preset, fidelity, 300)
        bare = (bare + _bare_rate(preset, fidelity)) / 2.0  # before and after: the drift
        out["cases"].append({"preset": preset, "fidelity": fidelity, "bare_rtf": bare, **res})
    with open(path, "w") as f:
        json.dump(out, f, indent=2)
        f.write("\n")
    print(f"wrote {path}")
    return out


if __name__ == "__main__":
    args = sys.argv[1:]
    if args and args[0] == "--write":
        write(args[1] if len(args) > 1 else os.path.join(
            os.path.dirname(os.path.abspath(__file__)), "results", "profile_step.json"))
    else:
        profile(args[0] if args else "paper-real", args[1] if len(args) > 1 else "gait",
                int(args[2]) if len(args) > 2 else 300)
