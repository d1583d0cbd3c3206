"""Train stable-baselines3 PPO on coopmanip/Carry-v0 (the snippet in README).

Run: ``python examples/train_ppo.py --steps 2000`` (needs the ``rl`` extra).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import coopmanip  # noqa: F401  (registers the coopmanip/ ids)
from coopmanip import FlatObservation, SingleMode


def make_env():
    env = gym.make("coopmanip/Carry-v0", base_fidelity="ideal", max_episode_steps=400)
    # drive the formation (group 5: both bases carry the object together)
    return FlatObservation(SingleMode(env, mode="5 bases r1+r2 with object"))


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--out", default="ppo_carry")
    args = parser.parse_args()
    venv = make_vec_env(make_env, n_envs=2)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=128, verbose=0, seed=0)
    model.learn(total_timesteps=args.steps)
    model.save(args.out)
    print(f"saved {args.out}.zip after {args.steps} steps")
