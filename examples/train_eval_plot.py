"""Train, evaluate and plot the learning curve: PPO on Carry (stable-baselines3), then the
model beside the scripted baseline, then the curves.

    python examples/train_eval_plot.py [--steps 20000] [--out runs/example]

Needs the ``rl`` extra. The same three steps on the command line: ``coopmanip train``,
``coopmanip eval`` and ``coopmanip plot-training``.
"""

from __future__ import annotations

import argparse

from coopmanip.learning.plot_training import plot_training
from coopmanip.learning.rl import evaluate, format_table, train


def main(steps: int = 20_000, out: str = "runs/example", episodes: int = 10,
         episode_steps: int = 400) -> dict:
    run = train("carry", "ppo", steps=steps, n_envs=2, base_fidelity="ideal", out=out,
                eval_every=max(steps // 4, 1), eval_episodes=3, episode_steps=episode_steps,
                progress=False)
    print(f"trained {run.timesteps} steps in {run.wall_s:.0f} s; saved {run.model}")
    ours = evaluate(run.model, episodes=episodes, max_episode_steps=episode_steps)
    base = evaluate("scripted", task="carry", episodes=episodes,
                    max_episode_steps=episode_steps)
    print(format_table([ours, base]))
    png = plot_training(out)
    print(f"wrote {png}")
    return {"timesteps": run.timesteps, "success": ours.success_rate,
            "scripted_success": base.success_rate, "plot": png}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--out", default="runs/example")
    a = ap.parse_args()
    main(a.steps, a.out)
