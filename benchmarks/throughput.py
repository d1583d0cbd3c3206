"""Training throughput: PPO's env steps per second against the envs' own rate.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/throughput.py`` (30 minutes of training and
2 minutes of env stepping; prints a summary, writes ``benchmarks/results/throughput.json``).
``--minutes M`` trains for M minutes instead.

How it is measured, on Carry at ``ideal`` with 2 envs (one process each, as ``coopmanip train``
makes them, with the policy's wrapper):

1. The envs' own rate: the same two env processes stepped with random actions in the policy's
   action space (a reset where an episode ends), for 60 s: env steps per second, both envs
   together. Measured before the training and again after it (the machine's speed drifts), and
   the mean of the two is the rate.
2. PPO: ``train("carry", "ppo", n_envs=2, base_fidelity="ideal", max_minutes=M,
   eval_every=30000)``, the default hyperparameters, the periodic evaluations in a process of
   their own (10 episodes each). Its rate: env steps per second over the learning (rollouts
   and updates, ``train.json``'s ``learn_steps_per_s``).

The ratio of the two is what training keeps of the envs' rate; the target is 80%.

3. The learner's own cost (:func:`learner_profile`): a short PPO run of 6 rollouts on the same
   env processes, its pieces timed, and from them the most the ratio can be while the envs
   wait for the learner's actions and updates.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

OUT = Path(__file__).resolve().parent / "results" / "throughput.json"


def _training_venv(n_envs: int):  # noqa: ANN202 - a stable-baselines3 SubprocVecEnv
    """``n_envs`` Carry training envs at ``ideal`` in their own processes, as ``coopmanip
    train`` makes them (with the policy's wrapper)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from coopmanip.learning.rl import TRAIN_EPISODE_STEPS, _train_env, make_env
    from coopmanip.policies.agents import make_spec

    probe = make_env("carry", "ideal", TRAIN_EPISODE_STEPS["carry"])
    spec = make_spec(probe, "carry", None, algo="ppo", base_fidelity="ideal")
    probe.close()
    factory = functools.partial(_train_env, "carry", "ideal", spec.to_json(),
                                TRAIN_EPISODE_STEPS["carry"])
    return make_vec_env(factory, n_envs=n_envs, seed=0, vec_env_cls=SubprocVecEnv)


def env_rate(seconds: float, n_envs: int = 2) -> dict:
    """Steps per second of ``n_envs`` Carry training envs in their own processes, random
    actions."""
    venv = _training_venv(n_envs)
    try:
        venv.action_space.seed(0)
        venv.reset()
        for _ in range(20):  # warm up
            venv.step([venv.action_space.sample() for _ in range(n_envs)])
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            venv.step([venv.action_space.sample() for _ in range(n_envs)])
            steps += n_envs
        wall = time.perf_counter() - t0
    finally:
        venv.close()
    return {"steps": steps, "wall_s": wall, "steps_per_s": steps / wall}


def learner_profile(rollouts: int = 6, n_envs: int = 2) -> dict:
    """Where the learner's time goes: PPO with the default hyperparameters on the same env
    processes for ``rollouts`` rollouts (no periodic evaluation), each piece of the learner's
    loop timed in wall and CPU time (this process's), per vector step (one step of every env):
    the policy between the env steps (``forward``), the pipes to the env processes (``send``,
    ``receive``: pickling, waiting), the rest of stable-baselines3's collection (the rollout
    buffer, the callbacks) and the updates (amortised over the rollout's steps)."""
    import collections

    from stable_baselines3 import PPO

    from coopmanip.learning.rl import DEFAULT_HYPER, limit_threads

    limit_threads()
    venv = _training_venv(n_envs)
    wall: dict[str, float] = collections.defaultdict(float)
    cpu: dict[str, float] = collections.defaultdict(float)

    def timed(obj: object, name: str, label: str) -> None:
        fn = getattr(obj, name)

        def w(*a: object, **k: object) -> object:
            t, c = time.perf_counter(), time.process_time()
            r = fn(*a, **k)
            wall[label] += time.perf_counter() - t
            cpu[label] += time.process_time() - c
            return r

        setattr(obj, name, w)

    try:
        timed(venv, "step_async", "send")
        timed(venv, "step_wait", "receive")
        model = PPO("MlpPolicy", venv, seed=0, verbose=0, device="cpu", **DEFAULT_HYPER["ppo"])
        timed(model.policy, "forward", "forward")
        timed(model, "collect_rollouts", "collect")
        timed(model, "train", "update")
        per_rollout = int(model.n_steps) * n_envs
        model.learn(total_timesteps=rollouts * per_rollout)
        steps = int(model.num_timesteps)
    finally:
        venv.close()
    vec = steps / n_envs
    for d in (wall, cpu):
        d["rest of the collection"] = (d.pop("collect") - d["forward"] - d["send"]
                                       - d["receive"])
    return {"rollouts": rollouts, "steps": steps,
            "steps_per_s": steps / (wall["forward"] + wall["send"] + wall["receive"]
                                    + wall["rest of the collection"] + wall["update"]),
            "wall_ms_per_vec_step": {k: 1e3 * v / vec for k, v in wall.items()},
            "cpu_ms_per_vec_step": {k: 1e3 * v / vec for k, v in cpu.items()}}


def main(minutes: float) -> dict:
    from coopmanip.bench import _load, _machine
    from coopmanip.learning.rl import EVAL_NICE, train

    load = _load()
    before = env_rate(60.0)
    print(f"envs' own rate before: {before['steps_per_s']:.1f} steps/s", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        res = train("carry", "ppo", steps=10**9, n_envs=2, base_fidelity="ideal", out=tmp,
                    eval_every=30_000, eval_episodes=10, max_minutes=minutes, progress=False)
        info = json.loads((Path(tmp) / "train.json").read_text())
    after = env_rate(60.0)
    print(f"envs' own rate after: {after['steps_per_s']:.1f} steps/s", flush=True)
    rate = (before["steps_per_s"] + after["steps_per_s"]) / 2.0
    prof = learner_profile()
    env_ms = 1e3 * 2 / rate  # one step of both envs, at their own rate
    c = prof["cpu_ms_per_vec_step"]
    serial = c["forward"] + c["rest of the collection"] + c["update"]
    prof["env_ms_per_vec_step"] = env_ms
    # the envs wait while the learner computes the actions and updates the policy
    prof["bound"] = env_ms / (env_ms + serial)
    print(f"learner, per step of both envs: {c['forward']:.2f} ms policy, "
          f"{c['rest of the collection']:.2f} ms rest of the collection, {c['update']:.2f} ms "
          f"updates (CPU), against the envs' {env_ms:.2f} ms: at most "
          f"{100 * prof['bound']:.0f}% of the envs' rate", flush=True)
    out = {"task": "carry", "base_fidelity": "ideal", "n_envs": 2, "minutes": minutes,
           "env_rate_before": before, "env_rate_after": after, "env_steps_per_s": rate,
           "ppo_timesteps": info["timesteps"], "ppo_learn_wall_s": info["learn_wall_s"],
           "ppo_learn_steps_per_s": info["learn_steps_per_s"],
           "ppo_wall_s": info["wall_s"], "ppo_steps_per_s": info["steps_per_s"],
           "evaluations": len(res.evals),
           "eval_overlap_s": [round(e["done_wall_s"] - e["wall_s"], 1) for e in res.evals],
           "ppo_over_env": info["learn_steps_per_s"] / rate, "target": 0.8,
           "hyper": info["settings"]["hyper"], "eval_nice": EVAL_NICE, "learner": prof,
           "machine": _machine(),
           "load_before": load}
    print(f"PPO: {out['ppo_learn_steps_per_s']:.1f} steps/s over the learning, "
          f"{100 * out['ppo_over_env']:.0f}% of the envs' own {rate:.1f} steps/s "
          f"({out['evaluations']} evaluations in the background)")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=2) + "\n")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    main(ap.parse_args().minutes)
