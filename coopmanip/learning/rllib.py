"""Train with RLlib's PPO on Ray env runners: ``coopmanip train --backend rllib`` (extra
``rllib``).

The envs are the ones stable-baselines3 trains on (:class:`~coopmanip.policies.agents.
PolicyWrapper` over the task's env: the same observation vector and action), each
``--n-envs`` env runner a Ray actor with its own env; the learner runs in this process. PPO's
settings are those of :data:`~coopmanip.learning.rl.DEFAULT_HYPER` where RLlib has them
(learning rate, discount, GAE lambda, clip, epochs, minibatch, rollout per env, the 64 x 64
tanh MLP).

What it writes in ``--out``: ``model/`` (the final policy: ``policy.json``, the spec and the
layers, and ``weights.npz``, plain arrays that load without unpickling; ``coopmanip eval
OUT/model`` evaluates it), ``episodes.csv`` (per training iteration: env steps, episodes, mean
return), ``train.json`` (the settings and timing) and ``rllib_checkpoint/`` (RLlib's own, to
resume with RLlib; it holds pickles).
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from coopmanip.errors import ConfigError
from coopmanip.policies.agents import PolicySpec, check_env, decode_action, encode_observation
from coopmanip.policies.operator import PolicyOperator

POLICY_FILE = "policy.json"
WEIGHTS_FILE = "weights.npz"
FORMAT = "coopmanip-rllib-policy-v1"
_ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0), "linear": lambda x: x}


def import_rllib() -> Any:
    """RLlib's PPO config class, or a ConfigError saying how to install it."""
    try:
        from ray.rllib.algorithms.ppo import PPOConfig
    except ImportError:
        raise ConfigError("--backend rllib needs RLlib: pip install 'coopmanip[rllib]' (or pip "
                          "install 'ray[rllib]' torch)") from None
    return PPOConfig


def is_rllib_model(path: str | Path) -> bool:
    p = Path(path)
    return p.is_dir() and (p / POLICY_FILE).is_file()


@dataclass(frozen=True)
class RLlibTrainResult:
    out: Path
    model: Path
    timesteps: int
    wall_s: float
    iterations: int
    stopped_early: bool


def _env_creator(config: dict[str, Any]) -> gym.Env:
    # module level: the env runners import it
    from coopmanip.learning.rl import _train_env

    return _train_env(config["task"], config["base_fidelity"], config["spec"],
                      int(config["episode_steps"]), config.get("scene", "paper-real"))


def _mlp_layers(state: dict[str, Any], prefix: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (weight, bias) pairs of the Linear layers under ``prefix`` in a torch state dict,
    in order."""
    keys = sorted({k[: -len(".weight")] for k in state if k.startswith(prefix)
                   and k.endswith(".weight")},
                  key=lambda k: [int(t) if t.isdigit() else t for t in k.split(".")])
    return [(np.asarray(state[k + ".weight"].detach().cpu().numpy(), dtype=np.float64),
             np.asarray(state[k + ".bias"].detach().cpu().numpy(), dtype=np.float64))
            for k in keys]


def export_policy(module: Any, spec: PolicySpec, out: Path, activation: str) -> Path:
    """The deterministic policy of RLlib's default PPO module (the actor's encoder, then its
    action head; the action is the mean of the Gaussian it outputs) as plain arrays."""
    state = module.state_dict()
    enc = [k for k in state if "encoder" in k and "critic" not in k and k.endswith(".weight")]
    prefix = "encoder.actor_encoder." if any("actor_encoder" in k for k in enc) else "encoder."
    layers = _mlp_layers(state, prefix) + _mlp_layers(state, "pi.")
    if not layers:
        raise ConfigError(f"the RLlib module has no layers under {prefix!r} and 'pi.': "
                          f"{sorted(state)[:8]}")
    n_act = int(np.prod(spec.action_space().shape or (1,)))
    out.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    for i, (w, b) in enumerate(layers):
        arrays[f"w{i}"], arrays[f"b{i}"] = w, b
    np.savez(out / WEIGHTS_FILE, **arrays)  # type: ignore[arg-type]
    (out / POLICY_FILE).write_text(json.dumps({
        "format": FORMAT, "spec": json.loads(spec.to_json()), "layers": len(layers),
        "activation": activation, "hidden_layers": len(layers) - 1, "action_size": n_act,
        "output": "the first action_size outputs are the Gaussian's mean; clipped to [-1, 1]"},
        indent=1))
    return out


class RLlibPolicy:
    """An exported RLlib policy (``policy.json`` + ``weights.npz``): ``act(x)`` for an encoded
    observation."""

    def __init__(self, path: str | Path) -> None:
        p = Path(path)
        if not is_rllib_model(p) or not (p / WEIGHTS_FILE).is_file():
            raise ConfigError(f"{str(p)!r} is not an exported RLlib policy: a folder with "
                              f"{POLICY_FILE} and {WEIGHTS_FILE} (written by coopmanip train "
                              "--backend rllib)")
        meta = json.loads((p / POLICY_FILE).read_text())
        if meta.get("format") != FORMAT:
            raise ConfigError(f"{str(p)!r}: format {meta.get('format')!r}, not {FORMAT!r}")
        self.spec = PolicySpec.from_json(json.dumps(meta["spec"]))
        with np.load(p / WEIGHTS_FILE, allow_pickle=False) as z:
            self.layers = [(z[f"w{i}"], z[f"b{i}"]) for i in range(int(meta["layers"]))]
        self.act_fn = _ACTIVATIONS[meta["activation"]]
        self.n_act = int(meta["action_size"])

    def act(self, x: np.ndarray) -> np.ndarray:
        h = np.asarray(x, dtype=np.float64)
        for i, (w, b) in enumerate(self.layers):
            h = h @ w.T + b
            if i < len(self.layers) - 1:
                h = self.act_fn(h)
        return np.clip(h[..., : self.n_act], -1.0, 1.0).astype(np.float32)


class RLlibOperator(PolicyOperator):
    """An exported RLlib policy as an operator (deterministic: the Gaussian's mean)."""

    def __init__(self, path: str | Path, env: gym.Env) -> None:
        self.policy = RLlibPolicy(path)
        self.spec = self.policy.spec
        self._mode = check_env(env, self.spec)

    def action(self, obs: dict[str, Any]) -> dict[str, Any]:
        return decode_action(self.spec, self.policy.act(encode_observation(self.spec, obs)),
                             self._mode, obs)


def train_rllib(task: str, steps: int = 100_000, n_envs: int = 2,
                base_fidelity: str = "ideal", out: str | Path = "runs/rllib", seed: int = 0,
                action: str | None = None, max_minutes: float | None = None,
                episode_steps: int | None = None, address: str | None = None,
                progress: bool = True, scene: Any = None) -> RLlibTrainResult:
    """Train RLlib's PPO on ``task`` with ``n_envs`` env runners (Ray actors, one env each).

    Args:
        task, steps, n_envs, base_fidelity, out, seed, action, max_minutes, episode_steps: as
            :func:`~coopmanip.learning.rl.train` (PPO only; ``steps`` rounded up to whole
            training batches).
        address: the Ray cluster (``None``: ``RAY_ADDRESS`` or a local instance).
        progress: one line per training iteration.
        scene: the team to train on (as :func:`~coopmanip.learning.rl.train`'s).
    """
    from coopmanip.distributed import connect
    from coopmanip.learning.rl import DEFAULT_HYPER, TRAIN_EPISODE_STEPS, make_env, scene_label
    from coopmanip.models.config import scene_reference
    from coopmanip.policies.agents import TASKS, make_spec

    if task not in TASKS or task == "transport":
        raise ConfigError(f"--backend rllib trains carry or reorient, not {task!r}")
    for name, v in (("steps", steps), ("n_envs", n_envs)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ConfigError(f"{name} must be an integer >= 1, got {v!r}")
    if max_minutes is not None and not max_minutes > 0:
        raise ConfigError(f"max_minutes must be > 0, got {max_minutes!r}")
    from coopmanip._gl import check_llvm_order

    check_llvm_order()
    PPOConfig = import_rllib()
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.tune.registry import register_env

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    hyper = DEFAULT_HYPER["ppo"]
    net = [int(h) for h in hyper["policy_kwargs"]["net_arch"]]
    ep_steps = int(episode_steps or TRAIN_EPISODE_STEPS[task])
    team = scene_reference("paper-real" if scene is None else scene)
    probe = make_env(task, base_fidelity, ep_steps, scene=team)
    spec = make_spec(probe, task, action, algo="ppo", base_fidelity=base_fidelity,
                     net_arch=tuple(net), scene=scene_label(team))
    probe.close()
    connect(address)
    register_env("coopmanip-train", _env_creator)
    batch = int(hyper["n_steps"]) * n_envs
    config = (
        PPOConfig()
        .environment("coopmanip-train", env_config={
            "task": task, "base_fidelity": base_fidelity, "spec": spec.to_json(),
            "episode_steps": ep_steps, "scene": team})
        .env_runners(num_env_runners=n_envs, num_envs_per_env_runner=1,
                     rollout_fragment_length=int(hyper["n_steps"]), num_cpus_per_env_runner=1)
        .learners(num_learners=0)
        .training(lr=float(hyper["learning_rate"]), gamma=float(hyper["gamma"]),
                  lambda_=float(hyper["gae_lambda"]), clip_param=float(hyper["clip_range"]),
                  num_epochs=int(hyper["n_epochs"]), minibatch_size=int(hyper["batch_size"]),
                  train_batch_size_per_learner=batch, entropy_coeff=float(hyper["ent_coef"]))
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=net, fcnet_activation="tanh",
                                                   vf_share_layers=False))
        .debugging(seed=int(seed), log_level="ERROR")
    )
    t0 = time.monotonic()
    deadline = t0 + 60.0 * max_minutes if max_minutes is not None else None
    algo = config.build_algo()
    rows, sampled, it, stopped = [], 0, 0, False
    try:
        with (out / "episodes.csv").open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["iteration", "timesteps", "episodes", "return_mean", "wall_s"])
            while sampled < steps:
                r = algo.train()
                it += 1
                er = r.get("env_runners", {})
                sampled = int(er.get("num_env_steps_sampled_lifetime", sampled + batch))
                ret = er.get("episode_return_mean")
                row = [it, sampled, int(er.get("num_episodes_lifetime", 0)),
                       None if ret is None or not np.isfinite(ret) else round(float(ret), 4),
                       round(time.monotonic() - t0, 1)]
                w.writerow(row)
                f.flush()
                rows.append(row)
                if progress:
                    print(f"[rllib] iteration {it}: {sampled} steps, return "
                          f"{'-' if row[3] is None else f'{row[3]:.2f}'}, {row[4]:.0f} s",
                          flush=True)
                if deadline is not None and time.monotonic() > deadline:
                    stopped = True
                    break
        module = algo.get_module()
        model = export_policy(module, spec, out / "model", "tanh")
        algo.save_to_path(str((out / "rllib_checkpoint").resolve()))
    finally:
        algo.stop()
    wall = time.monotonic() - t0
    (out / "train.json").write_text(json.dumps({
        "backend": "rllib", "task": task, "scene": spec.scene, "base_fidelity": base_fidelity,
        "n_envs": n_envs,
        "seed": seed, "action": spec.action, "episode_steps": ep_steps, "steps": steps,
        "timesteps": sampled, "iterations": it, "wall_s": round(wall, 1),
        "steps_per_s": round(sampled / wall, 1), "stopped_early": stopped,
        "hyper": {k: v for k, v in hyper.items() if k != "policy_kwargs"} | {"net_arch": net},
        "pid": os.getpid()}, indent=1))
    return RLlibTrainResult(out, model, sampled, wall, it, stopped)


__all__ = ["FORMAT", "RLlibOperator", "RLlibPolicy", "RLlibTrainResult", "export_policy",
           "import_rllib", "is_rllib_model", "train_rllib"]
