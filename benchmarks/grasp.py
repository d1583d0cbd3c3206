"""The contact grasp beside the weld: the paper's replays, the pull that slides the object out
of the fingers, and random-stick episodes of the team carrying the object.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/grasp.py`` (prints the tables, writes
``benchmarks/results/grasp.json``; about 6 min). ``--quick``: 2 episodes of 5 s each and a
coarse pull search. ``tests/test_contact_grasp.py`` runs short versions of each part.

Targets (the bounds this benchmark checks), with ``grasp="contact"``:

- Figures 7 and 8 replayed on ``paper-sim``: the object slides at most 5 mm and turns at most
  2 deg in any hand during the roll and the yaw (the scripts' contact checks), and every other
  check of theirs passes; Figure 9 passes all of its checks.
- A pull on the lifted bar along its length beyond what the pads' friction can hold slides the
  object out of the fingers, reported as a slip.

How it is measured:

- Replays: ``coopmanip replay NAME --grasp G``; the in-hand motion is the object's pose in each
  hand against the one it had when the grasp closed (the weld: its relative pose), at the EE.
- Pull: the bar lifted 5 cm by the bimanual mode at ``ideal`` with ground-truth poses, held 1 s,
  then pulled along its axis by a constant external force for 1 s; the smallest force (bisection
  to 2 N) at which a grasp slips. The friction bound beside it is what Coulomb's law allows the
  pads' measured normal forces N_i with the pad friction mu, with the bar's weight W on the same
  cones: sqrt((mu sum N_i)^2 - W^2). A weld slips at its force limit (a rule, not friction).
- Carry episodes: each scene at its default fidelity, estimator and tracker, 20 s per episode;
  every 2 s the stick picks group 4 (object axes) or group 5 (the team walks, where the scene
  has bases that can) and two random axes in [-1, 1]. Counted: slips, drops, the largest in-hand
  slide and turn, and the internal force.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "results" / "grasp.json"
GRASPS = ("weld", "contact")
REPLAYS = ("fig7_roll", "fig8_yaw", "fig9_sequence")
#: the labels of the roll / yaw segments the scripts' contact checks bound
MOTION_LABELS = {"fig7_roll": ("roll up", "hold", "roll back"),
                 "fig8_yaw": ("yaw left", "yaw right", "yaw back")}
TARGET_SHIFT_MM = 5.0
TARGET_TURN_DEG = 2.0


def replays() -> list[dict]:
    from coopmanip.experiments.replay import replay

    rows = []
    for name in REPLAYS:
        for g in GRASPS:
            t0 = time.perf_counter()
            res = replay(name, None, grasp=g, plots=False, progress=False)
            wall = time.perf_counter() - t0
            ov = res.metrics["overall"]
            labels = MOTION_LABELS.get(name)
            segs = [s for s in res.metrics["segments"] if labels and s["label"] in labels]
            shifts = [s["in_hand_shift_max_mm"] for s in segs
                      if s["in_hand_shift_max_mm"] is not None]
            turns = [s["in_hand_turn_max_deg"] for s in segs
                     if s["in_hand_turn_max_deg"] is not None]
            shift = max(shifts) if shifts else None
            turn = max(turns) if turns else None
            rows.append({
                "script": name, "grasp": g, "passed": res.passed,
                "failed": [c.line() for c in res.checks if not c.passed],
                "in_hand_shift_max_mm": shift, "in_hand_turn_max_deg": turn,
                "in_hand_shift_run_max_mm": ov["in_hand_shift_max_mm"],
                "in_hand_turn_run_max_deg": ov["in_hand_turn_max_deg"],
                "ee_tracking_rms_mm": ov["ee_tracking_rms_mm"],
                "ee_tracking_max_mm": ov["ee_tracking_max_mm"],
                "internal_force_max_N": ov["internal_force_max_N"], "slips": ov["slips"],
                "simulated_s": res.metrics["simulated_s"], "wall_s": wall,
                "rtf": res.metrics["simulated_s"] / wall})
            _progress(f"replay {name} {g}: passed {res.passed}, in-hand {shift} mm {turn} deg")
    return rows


def _lift(scene: str, grasp: str):
    import gymnasium as gym

    import coopmanip  # noqa: F401

    env = gym.make("coopmanip/Teleop-v0", scene=scene, grasp=grasp, base_fidelity="ideal",
                   localisation="ground-truth", disable_env_checker=True)
    u = env.unwrapped
    env.reset(seed=0)
    mode = [m.id for m in u.modes if m.group == 4][0]
    n = len(u.layout.robots)

    def act(z: float) -> dict:
        return {"mode": mode, "axes": np.array([0, 0, z, 0, 0, 0], np.float32),
                "grip": np.ones(n, np.int8)}

    for _ in range(20):
        env.step(act(1.0))
    for _ in range(20):
        env.step(act(0.0))
    return env, u, act


def _pull(scene: str, grasp: str, force: float) -> tuple[bool, dict]:
    """Whether a pull of ``force`` [N] along the lifted bar makes a grasp slip within 1 s."""
    from coopmanip.models.scene import OBJECT_BODY

    env, u, act = _lift(scene, grasp)
    obj = u.model.body(OBJECT_BODY).id
    along = u.data.xmat[obj].reshape(3, 3)[:, 0].copy()
    info_out: dict = {}
    if grasp == "contact":
        u.grasp.wrenches(u.data)
        info_out["pad_normal_N"] = float(sum(sum(v.values()) for v in u.grasp._pressing.values()))
        info_out["weight_N"] = float(u.model.body_subtreemass[obj] * 9.81)
        info_out["pad_mu"] = float(u.grasp.config.pad_friction[0])
    slipped = False
    for _ in range(20):
        u.data.xfrc_applied[obj, :3] = force * along
        _, _, term, _, info = env.step(act(0.0))
        if any(e.kind == "slipped" for e in info["grasp_events"]):
            slipped = True
            info_out["reason"] = next(e.reason for e in info["grasp_events"]
                                      if e.kind == "slipped")
            break
        if term:
            break
    env.close()
    return slipped, info_out


def pulls(quick: bool) -> list[dict]:
    rows = []
    tol = 10.0 if quick else 2.0
    for scene in ("fixed-pair", "paper-sim"):
        for g in GRASPS:
            lo, hi = 0.0, 400.0
            slipped0, first = _pull(scene, g, 0.0)
            assert not slipped0, (scene, g, first)
            slips_at_hi, reason = _pull(scene, g, hi)
            while slips_at_hi and hi - lo > tol:
                mid = 0.5 * (lo + hi)
                s, r = _pull(scene, g, mid)
                if s:
                    hi, reason = mid, r
                else:
                    lo = mid
            # without a slip at 400 N there is no bound from above: held_N is then 400
            row = {"scene": scene, "grasp": g, "held_N": lo if slips_at_hi else hi,
                   "slipped_N": hi if slips_at_hi else None,
                   "slips_at_400N": slips_at_hi, "reason": reason.get("reason", "")}
            if g == "contact":
                mu, n, w = first["pad_mu"], first["pad_normal_N"], first["weight_N"]
                row.update(pad_normal_N=n, weight_N=w, pad_mu=mu,
                           coulomb_bound_N=math.sqrt(max((mu * n) ** 2 - w ** 2, 0.0)))
            rows.append(row)
            _progress(f"pull {scene} {g}: holds {lo:.0f} N, slips at {hi:.0f} N")
    return rows


def carry_episode(scene: str, grasp: str, seed: int, seconds: float) -> dict:
    import gymnasium as gym

    import coopmanip  # noqa: F401

    env = gym.make("coopmanip/Teleop-v0", scene=scene, grasp=grasp,
                   localisation={"volume": ((-10.0, 10.0), (-10.0, 10.0), (-0.5, 3.0))},
                   disable_env_checker=True)
    u = env.unwrapped
    env.reset(seed=seed)
    g4 = [m.id for m in u.modes if m.group == 4][0]
    g5 = [m.id for m in u.modes if m.group == 5]
    g5 = max(g5, key=lambda i: len(u.modes[i].bases)) if g5 else None
    rng = np.random.default_rng(seed)
    n = len(u.layout.robots)
    grip = np.ones(n, np.int8)
    mode, axes = g4, np.zeros(6, np.float32)
    shift = turn = force = 0.0
    slips, end = 0, ""
    t0 = time.perf_counter()
    steps = int(round(seconds * 20))
    k = 0
    for k in range(steps):
        if k % 40 == 0:
            mode = g5 if (g5 is not None and rng.random() < 0.5) else g4
            axes = np.zeros(6, np.float32)
            for a in rng.choice(6, size=2, replace=False):
                axes[a] = rng.uniform(-1.0, 1.0)
        _, _, term, _, info = env.step({"mode": mode, "axes": axes, "grip": grip})
        slips += sum(e.kind == "slipped" for e in info["grasp_events"])
        for s, t in info["in_hand_motion"].values():
            shift, turn = max(shift, s), max(turn, t)
        force = max(force, info["internal_force"])
        if term:
            end = info["termination"]
            break
    wall = time.perf_counter() - t0
    env.close()
    return {"seed": seed, "termination": end, "seconds": (k + 1) / 20.0, "wall_s": wall,
            "slips": slips, "in_hand_shift_max_mm": 1e3 * shift, "in_hand_turn_max_deg": turn,
            "internal_force_max_N": force}


def carries(quick: bool) -> list[dict]:
    n, secs = (2, 5.0) if quick else (8, 20.0)
    rows = []
    for scene in ("paper-sim", "paper-real"):
        for g in GRASPS:
            eps = [carry_episode(scene, g, seed, secs) for seed in range(n)]
            ends = [e["termination"] for e in eps]
            sim = sum(e["seconds"] for e in eps)
            rows.append({
                "scene": scene, "grasp": g, "episodes": n, "seconds": secs,
                "slips": sum(e["slips"] for e in eps),
                "drops": sum(t.startswith("drop") for t in ends),
                "falls": sum(t.startswith("fall") for t in ends),
                "ended": [t for t in ends if t],
                "in_hand_shift_max_mm": max(e["in_hand_shift_max_mm"] for e in eps),
                "in_hand_turn_max_deg": max(e["in_hand_turn_max_deg"] for e in eps),
                "internal_force_max_N": max(e["internal_force_max_N"] for e in eps),
                "rtf": sim / sum(e["wall_s"] for e in eps), "episodes_detail": eps})
            _progress(f"carry {scene} {g}: {rows[-1]['slips']} slips, ended {rows[-1]['ended']}")
    return rows


def _progress(msg: str) -> None:
    print(msg, flush=True)


def main(quick: bool = False) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from coopmanip.bench import _load, _machine

    res = {"quick": quick, "machine": _machine(), "load_before": _load(),
           "target_in_hand_shift_mm": TARGET_SHIFT_MM, "target_in_hand_turn_deg": TARGET_TURN_DEG,
           "replays": replays(), "pulls": pulls(quick), "carries": carries(quick)}
    print(tables(res))
    if not quick:
        OUT.parent.mkdir(parents=True, exist_ok=True)
        OUT.write_text(json.dumps(res, indent=2) + "\n")
    return res


def tables(res: dict) -> str:
    from coopmanip.bench import grasp_tables

    return grasp_tables(res)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="2 short episodes, a coarse pull search")
    main(ap.parse_args().quick)
