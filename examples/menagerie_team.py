"""Bring your own robots, MuJoCo Menagerie style: a quadruped file and an arm file, composed.

``examples/menagerie_style/`` holds a Go2-like quadruped (``go2_like.xml``) and a ViperX-like
arm (``vx300s_like.xml``) written in Menagerie's naming conventions, and ``team.yaml``, a scene
of two such robots around one bar. Nothing in the files is named for coopmanip: the scene file
tells it which joints are the legs and the arm, that Menagerie's motors are named ``FR_hip``
for the joint ``FR_hip_joint``, that the arm sits on the site ``arm_mount``, and that the
gripper's actuator closes at the low end of its range (0.021 m) and opens at the high end
(0.057 m). The gait's parameters are derived from the quadruped's model.

The example then does what a team of them is for:

1. grasp: the bar on its stand, both grippers close on it (the fingers stop on its faces);
2. walk and carry: the group-5 formation carries the held bar to a goal 1-2 m away, with the
   scripted operator, the legs on the model-based gait.

Run: ``python examples/menagerie_team.py`` (a few seconds).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np

import coopmanip  # noqa: F401 - registers the envs
from coopmanip.models.config import load_scene_file
from coopmanip.policies.baselines import scripted_operator

SCENE = Path(__file__).resolve().parent / "menagerie_style" / "team.yaml"


def grasp(scene: Path = SCENE) -> dict:
    """The bar on its stand, the arms at home over its grasp sites: close both grippers."""
    cfg = dataclasses.replace(load_scene_file(scene), start="free")
    env = gym.make("coopmanip/Teleop-v0", scene=cfg, disable_env_checker=True)
    env.reset(seed=0)
    u = env.unwrapped
    events, obs = [], {}
    for _ in range(10):  # 0.5 s: close, and hold
        obs, *_, info = env.step({"mode": 0, "axes": np.zeros(6, np.float32),
                                  "grip": np.ones(u.n_robots, np.int8)})
        events += [(e.robot, e.kind) for e in info["grasp_events"]]
    m, d = u.model, u.data
    fingers = {r.name: [float(d.qpos[m.joint(j).qposadr[0]]) for j in r.finger_joints]
               for r in u.layout.robots}
    gripper = {r.name: float(d.ctrl[m.actuator(r.gripper_actuator).id])
               for r in u.layout.robots}
    out = {"events": events, "grasped": [bool(g) for g in obs["grasped"]],
           "fingers": fingers, "gripper_ctrl": gripper,
           "open_closed": {r: u.grasp.grip_ctrl[r] for r in fingers}}
    env.close()
    return out


def carry(scene: Path = SCENE, seed: int = 0, base_fidelity: str = "gait") -> dict:
    """Carry the held bar to the Carry task's goal with the group-5 formation."""
    env = gym.make("coopmanip/Carry-v0", scene=str(scene), base_fidelity=base_fidelity,
                   disable_env_checker=True)
    obs, info = env.reset(seed=seed)
    u = env.unwrapped
    op = scripted_operator(env)
    m, d = u.model, u.data
    trunks = [m.body(r.base_body).id for r in u.layout.robots]
    start = d.xpos[trunks, :2].copy()
    steps, peak, lowest = 0, 0.0, np.inf
    while True:
        obs, _, terminated, truncated, info = env.step(op.action(obs))
        steps += 1
        peak = max(peak, float(info["internal_force"]))
        lowest = min(lowest, float(d.xpos[trunks, 2].min()))
        if terminated or truncated:
            break
    out = {"success": bool(info["is_success"]), "termination": info["termination"],
           "mode": info["mode_label"], "seconds": steps * u.control_dt,
           "walked_m": [float(v) for v in np.linalg.norm(d.xpos[trunks, :2] - start, axis=1)],
           "peak_internal_force_N": peak, "lowest_trunk_m": lowest,
           "gait": u.team.drivers[0].controller.config if base_fidelity == "gait" else None}
    env.close()
    return out


def main(seed: int = 0) -> dict:
    g = grasp()
    c = carry(seed=seed)
    print("grasp:", g["events"], "fingers", {r: [round(q, 4) for q in v]
                                              for r, v in g["fingers"].items()})
    print(f"carry: success={c['success']} in {c['seconds']:.1f} s, walked "
          f"{', '.join(f'{w:.2f} m' for w in c['walked_m'])}, peak internal force "
          f"{c['peak_internal_force_N']:.1f} N ({c['mode']})")
    return {"grasp": g, "carry": c}


if __name__ == "__main__":
    main()
