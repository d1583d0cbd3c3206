"""Run the team as PettingZoo agents, one per robot: each agent steers its own base and hand.

    python examples/pettingzoo_team.py

A hand-written rule per agent, no learning: every agent turns the Carry goal (the shared
object's goal offset, which every agent sees) into its own base's frame and drives towards it,
grip closed. Nothing coordinates them but the shared goal; the return and the peak internal
force between the hands show how well that holds the object they share.
"""

from __future__ import annotations

import numpy as np

from coopmanip.pettingzoo import parallel_env


def main(steps: int = 60) -> dict:
    env = parallel_env("carry", scene="paper-sim", base_fidelity="ideal",
                       max_episode_steps=steps)
    obs, _ = env.reset(seed=0)
    ret, peak, n = 0.0, 0.0, 0
    while env.agents:
        actions = {}
        for a in env.agents:
            o = obs[a]
            dx, dy, dyaw = o["goal_delta"]  # the goal in the object's heading frame
            w, _, _, z = o["object_quat"]
            yaw = 2.0 * np.arctan2(z, w)
            gx, gy = np.cos(yaw) * dx - np.sin(yaw) * dy, np.sin(yaw) * dx + np.cos(yaw) * dy
            th = o["base_pose"][o["agent"], 2]  # this agent's base heading
            vx, vy = np.cos(th) * gx + np.sin(th) * gy, -np.sin(th) * gx + np.cos(th) * gy
            actions[a] = {"base": np.clip([vx, vy, 0.0], -0.5, 0.5).astype(np.float32),
                          "ee": np.zeros(6, np.float32), "grip": 1}
        obs, rewards, terms, truncs, infos = env.step(actions)
        ret += rewards["r1"]
        peak = max(peak, float(infos["r1"]["internal_force"]))
        n += 1
    env.close()
    print(f"{n} steps, team return {ret:.2f}, peak internal force {peak:.0f} N")
    return {"steps": n, "return": ret, "peak_force": peak}


if __name__ == "__main__":
    main()
