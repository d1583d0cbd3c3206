"""A Gymnasium loop that writes an mp4: the scripted operator carries the object on Carry.

    MUJOCO_GL=egl python examples/gym_loop_video.py [--steps 200] [--out carry.mp4]

Needs the ``video`` extra (imageio-ffmpeg) and offscreen rendering (EGL on Linux).
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import coopmanip  # noqa: F401  (registers the coopmanip/ ids)
from coopmanip import write_mp4
from coopmanip.policies.baselines import scripted_operator


def main(steps: int = 200, out: str = "carry.mp4", width: int = 480, height: int = 360) -> dict:
    env = gym.make("coopmanip/Carry-v0", base_fidelity="ideal", render_mode="rgb_array",
                   width=width, height=height, max_episode_steps=steps)
    op = scripted_operator(env)  # any operator: a gamepad, a script, a trained policy
    obs, info = env.reset(seed=0)
    op.reset(obs, info)
    frames = [env.render()]
    total, n = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(op.act(obs).action)
        frames.append(env.render())
        total += float(reward)
        n += 1
        if terminated or truncated:
            break
    env.close()
    path = write_mp4(frames, out, fps=1.0 / env.unwrapped.control_dt)
    print(f"{n} steps, return {total:.2f}, success {info['is_success']}; wrote {path}")
    return {"steps": n, "return": total, "success": bool(info["is_success"]), "path": path,
            "frames": len(frames)}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--out", default="carry.mp4")
    a = ap.parse_args()
    main(a.steps, a.out)
