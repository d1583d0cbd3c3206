"""Group 5 on ``paper-real``: the formation on the simulated tracker, and tracking losses.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/formation.py`` (prints a table, writes
``benchmarks/results/formation.json``; about 1 min). ``tests/test_team.py`` runs a short version
of each case.

Targets (the bounds this benchmark checks):
- group 5 on ``paper-real`` with the object held, OptiTrack localisation, 10 s forward at
  0.2 m/s then 10 s turning: relative base pose error RMS <= 3 cm and <= 2 deg, object not
  dropped, no fall;
- a 0.5 s tracking loss of one base during group 5: no fall, no drop, error <= 5 cm;
- a loss longer than the configured limit stops the bases safely and says why.

How it is measured: ``coopmanip/Teleop-v0`` at 20 Hz, the leader ``r1`` commanded through the
group-5 axes; the follower's error is ``info["formation_error"]["r2"]`` (its planar pose in the
leader's frame against the one at mode entry, from the tracker's estimates). Turning is 0.08
rad/s with 0.1 m/s forward: the follower 1.54 m away must side-step at 1.54 * yaw rate, and the
gait's lateral range is 0.15 m/s. The tracking volume is 7 m x 6 m (the paper's 4.5 m x 3 m
cannot hold a 2 m walk). Errors are also taken from ground truth (the simulator's trunk poses)
so that tracker noise is not mistaken for formation error.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from coopmanip.geometry import se2_relative, wrap_angle, yaw_of_mat
from coopmanip.localisation import Dropout, TrackerConfig

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
from team_harness import VOLUME  # noqa: E402  (the loop test_team.py runs, full length here)
from team_harness import run_group5 as run_group5_env  # noqa: E402

OUT = HERE / "results" / "formation.json"


def _planar_truth(u, body: str) -> np.ndarray:
    b = u.model.body(body).id
    return np.array([u.data.xpos[b, 0], u.data.xpos[b, 1], yaw_of_mat(u.data.xmat[b])])


def run_group5(fidelity: str, forward_s: float, turn_s: float, tracker: TrackerConfig,
               vx: float = 0.2, yaw_rate: float = 0.08) -> dict:
    truth: list[tuple[float, float]] = []
    rel0: list[np.ndarray] = []
    sim = [0.0]

    used: list[str] = []

    def each_step(u) -> None:
        if not used:
            used.append(u.estimator)
        bodies = [r.base_body for r in u.layout.robots]
        rel = se2_relative(_planar_truth(u, bodies[0]), _planar_truth(u, bodies[1]))
        if not rel0:  # after the reset: the formation held from mode entry on
            rel0.append(rel)
            return
        d = rel - rel0[0]
        truth.append((float(np.hypot(d[0], d[1])),
                      abs(wrap_angle(d[2]))))
        sim[0] = float(u.data.time)

    t0 = time.perf_counter()
    errs, infos, obs = run_group5_env(fidelity, forward_s, turn_s, tracker, vx, yaw_rate,
                                      each_step)
    info = infos[-1]
    statuses = [i["tracking_status"] for i in infos]
    est = list(errs)
    wall = time.perf_counter() - t0
    moved = float(np.linalg.norm(obs["base_pose"][0, :2] - np.array([-0.72, 0.0])))
    e = np.array(est) if est else np.zeros((0, 2))
    g = np.array(truth)

    def rms(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(a ** 2))) if a.size else 0.0

    return {
        "fidelity": fidelity, "estimator": used[0] if used else "", "seconds": sim[0],
        "wall_s": wall,
        "termination": info.get("termination", ""),
        "held": bool(obs["grasped"].all()), "leader_moved_m": moved,
        "bridged_steps": statuses.count("bridged"), "lost_steps": statuses.count("lost"),
        "est_pos_rms_m": rms(e[:, 0]), "est_pos_max_m": float(e[:, 0].max()) if e.size else 0.0,
        "est_yaw_rms_deg": math.degrees(rms(e[:, 1])),
        "est_yaw_max_deg": math.degrees(float(e[:, 1].max())) if e.size else 0.0,
        "true_pos_rms_m": rms(g[:, 0]), "true_pos_max_m": float(g[:, 0].max()),
        "true_yaw_rms_deg": math.degrees(rms(g[:, 1])),
        "true_yaw_max_deg": math.degrees(float(g[:, 1].max())),
    }


def main(quick: bool = False) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    fwd, turn = (4.0, 4.0) if quick else (10.0, 10.0)
    res: dict = {"quick": quick}
    res["group5_gait"] = run_group5("gait", fwd, turn, TrackerConfig(volume=VOLUME))
    res["group5_ideal"] = run_group5("ideal", fwd, turn, TrackerConfig(volume=VOLUME))
    short = TrackerConfig(volume=VOLUME, dropouts=(Dropout("r2/trunk", 3.0, 0.5),))
    res["loss_0.5s_gait"] = run_group5("gait", fwd, turn, short)
    long_ = TrackerConfig(volume=VOLUME, max_loss_s=0.5, dropouts=(Dropout("r2/trunk", 3.0, 3.0),))
    res["loss_3s_gait"] = run_group5("gait", fwd, turn, long_)
    report(res)
    if not quick:
        OUT.parent.mkdir(parents=True, exist_ok=True)
        OUT.write_text(json.dumps(res, indent=2))
    return res


def report(res: dict) -> None:
    print("\nGroup 5 on paper-real (targets: RMS <= 3 cm and <= 2 deg; a 0.5 s loss <= 5 cm)")
    print(f"{'case':16s} {'sim s':>6s} {'est RMS/max [cm]':>17s} {'est yaw RMS [deg]':>17s} "
          f"{'true RMS/max [cm]':>18s} {'held':>5s} {'bridged':>7s} termination")
    for k, r in res.items():
        if k == "quick":
            continue
        print(f"{k:16s} {r['seconds']:6.1f} "
              f"{100 * r['est_pos_rms_m']:8.2f}/{100 * r['est_pos_max_m']:<8.2f} "
              f"{r['est_yaw_rms_deg']:17.3f} "
              f"{100 * r['true_pos_rms_m']:9.2f}/{100 * r['true_pos_max_m']:<8.2f} "
              f"{str(r['held']):>5s} {r['bridged_steps']:7d} {r['termination'] or '-'}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="4 s + 4 s, no JSON written")
    main(ap.parse_args().quick)
