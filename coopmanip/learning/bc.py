"""Behaviour cloning of a mode-choosing operator: demonstrations in, a policy that sends the whole
high-level command (mode, six axes, grips) out.

The policy has one trunk and a hybrid head: a categorical distribution over the scene's modes,
the six axes (tanh-bounded means, trained by squared error) and a Bernoulli grip per arm. It
reads the same Dict observation every operator gets (estimates only), flattened, with the
goal-relative features a task offers (each arm's grasp site relative to its EE; the goal
relative to the object), standardised by the demonstrations' mean and spread.

A model is a folder: ``bc.json`` (the spec: observation layout, sizes, normalisation, the
scene's mode labels, training settings) and ``policy.pt`` (the weights, a plain tensor dict
read back with ``torch.load(weights_only=True)``: nothing is unpickled). :func:`load_bc`
refuses a folder that is not such a model. Needs torch (the ``rl`` extra).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.envs.teleop_env import coop_env
from coopmanip.errors import ConfigError
from coopmanip.policies.features import encode, observation_layout
from coopmanip.policies.operator import PolicyOperator

SPEC_FILE = "bc.json"
WEIGHTS_FILE = "policy.pt"
FORMAT = "coopmanip-bc"
FORMAT_VERSION = 2


# ------------------------------------------------------------------------------- data


@dataclass
class Demonstrations:
    """Demonstrated steps, as arrays.

    Attributes:
        obs: the encoded observations, (N, D) float32.
        mode: the mode ids sent, (N,) int64.
        axes: the axes sent, (N, 6) float32.
        grip: the grips sent, (N, n) float32 (0 or 1).
        episodes: how many episodes the steps come from; successes: how many succeeded.
    """

    obs: np.ndarray
    mode: np.ndarray
    axes: np.ndarray
    grip: np.ndarray
    episodes: int = 0
    successes: int = 0

    def __len__(self) -> int:
        return int(self.obs.shape[0])


def collect(env: Any, operator: Any, episodes: int, seed: int = 0,
            layout: Sequence[Sequence[Any]] | None = None,
            only_successes: bool = True) -> Demonstrations:
    """Run ``operator`` (any :class:`~coopmanip.policies.operator.Operator`) on ``env`` for
    ``episodes`` episodes (reset seeds ``seed + i``) and keep what it observed and sent.

    Args:
        only_successes: keep only the episodes that reached the task's goal.
    """
    if episodes < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes!r}")
    lay = layout or observation_layout(coop_env(env).observation_space)
    X: list[np.ndarray] = []
    M: list[int] = []
    A: list[np.ndarray] = []
    G: list[np.ndarray] = []
    kept = 0
    for i in range(episodes):
        obs, info = env.reset(seed=int(seed) + i)
        operator.reset(obs, info)
        ex, em, ea, eg = [], [], [], []
        while True:
            action = operator.act(obs).action
            ex.append(encode(lay, obs))
            em.append(int(action["mode"]))
            ea.append(np.asarray(action["axes"], np.float32))
            eg.append(np.asarray(action["grip"], np.float32))
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        if info.get("is_success") or not only_successes:
            X += ex
            M += em
            A += ea
            G += eg
            kept += int(bool(info.get("is_success")))
    if not X:
        raise ConfigError(f"none of the {episodes} demonstrations reached the goal; nothing to "
                          "learn from (only_successes=False keeps them all)")
    return Demonstrations(np.stack(X), np.asarray(M, np.int64), np.stack(A), np.stack(G),
                          episodes, kept)


def from_dataset(path: str | Path, env: Any, only_successes: bool = True,
                 episodes: int | None = None) -> Demonstrations:
    """Demonstrations from a Minari dataset folder written by ``coopmanip record`` (every step's
    observation and the command sent; the episodes that reached the goal unless
    ``only_successes`` is off). ``env`` is the task's env (its observation layout).

    Args:
        episodes: read only the dataset's first ``episodes`` episodes (default: all).
    """
    if episodes is not None and (isinstance(episodes, bool) or not isinstance(episodes, int)
                                 or episodes < 1):
        raise ConfigError(f"episodes must be an integer >= 1 or None, got {episodes!r}")
    from coopmanip.learning.datasets import load

    ds = load(path)
    lay = observation_layout(coop_env(env).observation_space)
    X: list[np.ndarray] = []
    M: list[np.ndarray] = []
    A: list[np.ndarray] = []
    G: list[np.ndarray] = []
    n_ep = ok = 0
    for ep in ds.iterate_episodes():
        if episodes is not None and n_ep >= episodes:
            break
        n_ep += 1
        success = bool(np.asarray(ep.infos["is_success"])[-1])
        if only_successes and not success:
            continue
        ok += int(success)
        steps = len(ep.rewards)
        obs = ep.observations
        for t in range(steps):
            X.append(encode(lay, {k: np.asarray(v)[t] for k, v in obs.items()}))
        M.append(np.asarray(ep.actions["mode"], np.int64).reshape(steps))
        A.append(np.asarray(ep.actions["axes"], np.float32).reshape(steps, 6))
        G.append(np.asarray(ep.actions["grip"], np.float32).reshape(steps, -1))
    if not X:
        raise ConfigError(f"{str(path)!r} holds no {'successful ' if only_successes else ''}"
                          "episodes to learn from")
    return Demonstrations(np.stack(X), np.concatenate(M), np.concatenate(A), np.concatenate(G),
                          n_ep, ok)


def collect_corrections(env: Any, expert: Any, learner: Any, episodes: int, seed: int = 0,
                        beta: float = 0.0,
                        layout: Sequence[Sequence[Any]] | None = None) -> Demonstrations:
    """DAgger's data: the ``learner`` drives (the ``expert`` with probability ``beta`` each
    step) while the ``expert``, shown every observation, labels each one with its own command.
    The expert must read only the observation (any :class:`~coopmanip.policies.operator.
    Operator` of that kind, such as the scripted experts); every step is kept."""
    if episodes < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes!r}")
    lay = layout or observation_layout(coop_env(env).observation_space)
    rng = np.random.default_rng(int(seed))
    X: list[np.ndarray] = []
    M: list[int] = []
    A: list[np.ndarray] = []
    G: list[np.ndarray] = []
    ok = 0
    for i in range(episodes):
        obs, info = env.reset(seed=int(seed) + i)
        expert.reset(obs, info)
        learner.reset(obs, info)
        while True:
            label = expert.act(obs).action
            own = learner.act(obs).action
            X.append(encode(lay, obs))
            M.append(int(label["mode"]))
            A.append(np.asarray(label["axes"], np.float32))
            G.append(np.asarray(label["grip"], np.float32))
            obs, _, term, trunc, info = env.step(label if rng.random() < beta else own)
            if term or trunc:
                break
        ok += int(bool(info.get("is_success")))
    return Demonstrations(np.stack(X), np.asarray(M, np.int64), np.stack(A), np.stack(G),
                          episodes, ok)


def merge(*parts: Demonstrations) -> Demonstrations:
    """One set of demonstrations from several."""
    return Demonstrations(np.concatenate([p.obs for p in parts]),
                          np.concatenate([p.mode for p in parts]),
                          np.concatenate([p.axes for p in parts]),
                          np.concatenate([p.grip for p in parts]),
                          sum(p.episodes for p in parts), sum(p.successes for p in parts))


# ------------------------------------------------------------------------------- model


@dataclass
class BCSpec:
    """What a BC model reads and sends (written as ``bc.json``)."""

    task: str
    scene: str
    mode_labels: list[str]
    n_robots: int
    layout: list[list[Any]]
    obs_mean: list[float]
    obs_std: list[float]
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    train: dict[str, Any] = field(default_factory=dict)
    format: str = FORMAT
    version: int = FORMAT_VERSION

    @property
    def obs_dim(self) -> int:
        return len(self.obs_mean)


def _network(spec: BCSpec) -> Any:
    import torch
    from torch import nn

    class HybridPolicy(nn.Module):
        """Trunk, then mode logits (T), axes means (6, tanh) and grip logits (n)."""

        def __init__(self) -> None:
            super().__init__()
            layers: list[nn.Module] = []
            d = spec.obs_dim
            for h in spec.hidden:
                layers += [nn.Linear(d, h), nn.ReLU()]
                d = h
            self.trunk = nn.Sequential(*layers)
            self.mode = nn.Linear(d, len(spec.mode_labels))
            self.axes = nn.Linear(d, 6)
            self.grip = nn.Linear(d, spec.n_robots)

        def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
            z = self.trunk(x)
            return self.mode(z), torch.tanh(self.axes(z)), self.grip(z)

    return HybridPolicy()


@dataclass
class BCResult:
    """A training run: the model folder, the final losses and its accuracy on the data."""

    out: Path
    steps: int
    wall_s: float
    loss: dict[str, float]
    mode_accuracy: float
    grip_accuracy: float
    axes_rmse: float


def train_bc(demos: Demonstrations, env: Any, out: str | Path, *, steps: int = 10000,
             batch_size: int = 256, lr: float = 1e-3, hidden: Sequence[int] = (256, 256),
             seed: int = 0, axes_weight: float = 10.0,
             progress: Callable[[int, float], None] | None = None) -> BCResult:
    """Fit a hybrid policy to ``demos`` (from :func:`collect`) and write it to ``out``.

    The loss is the mode's cross-entropy, plus ``axes_weight`` times the axes' squared error,
    plus each grip's binary cross-entropy. The axes' weight is large because the commands that
    matter most are small ones: the last centimetres of an approach are driven at a tenth of
    full stick, and an unweighted squared error leaves them at zero (the arm stalls short).
    """
    import torch

    if len(demos) == 0:
        raise ConfigError("no demonstrated steps to learn from")
    for name, v, lo in (("steps", steps, 1), ("batch_size", batch_size, 1)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ConfigError(f"{name} must be an integer >= {lo}, got {v!r}")
    base = coop_env(env)
    torch.manual_seed(int(seed))
    rng = np.random.default_rng(int(seed))
    mean = demos.obs.mean(axis=0)
    std = demos.obs.std(axis=0)
    std = np.where(std < 1e-6, 1.0, std)
    scene = base.cfg.name
    spec = BCSpec(task=base.task.name, scene=scene, mode_labels=[m.label for m in base.modes],
                  n_robots=base.n_robots,
                  layout=[list(x) for x in observation_layout(base.observation_space)],
                  obs_mean=mean.astype(float).tolist(), obs_std=std.astype(float).tolist(),
                  hidden=[int(h) for h in hidden])
    net = _network(spec)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    X = torch.as_tensor((demos.obs - mean) / std, dtype=torch.float32)
    M = torch.as_tensor(demos.mode)
    A = torch.as_tensor(demos.axes)
    G = torch.as_tensor(demos.grip)
    ce = torch.nn.CrossEntropyLoss()
    bce = torch.nn.BCEWithLogitsLoss()
    t0 = time.perf_counter()
    losses: dict[str, float] = {}
    n = len(demos)
    for k in range(steps):
        idx = torch.as_tensor(rng.integers(0, n, min(batch_size, n)))
        logits, axes, grip = net(X[idx])
        lm, la, lg = ce(logits, M[idx]), ((axes - A[idx]) ** 2).mean(), bce(grip, G[idx])
        loss = lm + float(axes_weight) * la + lg
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses = {"mode": lm.item(), "axes": la.item(), "grip": lg.item(), "total": loss.item()}
        if progress is not None and (k + 1) % max(1, steps // 20) == 0:
            progress(k + 1, losses["total"])
    wall = time.perf_counter() - t0
    with torch.no_grad():
        logits, axes, grip = net(X)
        mode_acc = float((logits.argmax(1) == M).float().mean())
        grip_acc = float(((grip > 0).float() == G).float().mean())
        rmse = float(torch.sqrt(((axes - A) ** 2).mean()))
    spec.train = {"steps": steps, "batch_size": batch_size, "lr": lr, "seed": seed,
                  "axes_weight": float(axes_weight),
                  "demo_steps": n, "demo_episodes": demos.episodes,
                  "demo_successes": demos.successes, "wall_s": wall, "final_loss": losses,
                  "mode_accuracy": mode_acc, "grip_accuracy": grip_acc, "axes_rmse": rmse}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.save({k: v.detach().cpu() for k, v in net.state_dict().items()}, out / WEIGHTS_FILE)
    (out / SPEC_FILE).write_text(json.dumps(asdict(spec), indent=1, allow_nan=False))
    return BCResult(out, steps, wall, losses, mode_acc, grip_acc, rmse)


def is_bc_model(path: str | Path) -> bool:
    p = Path(path)
    return p.is_dir() and (p / SPEC_FILE).is_file()


def load_bc(path: str | Path) -> tuple[Any, BCSpec]:
    """A BC model folder -> (network in eval mode, spec).

    Raises:
        ConfigError: not a coopmanip BC model folder (missing files, another format or
            version, weights that do not fit the spec).
    """
    import torch

    p = Path(path)
    if not is_bc_model(p) or not (p / WEIGHTS_FILE).is_file():
        raise ConfigError(f"{str(p)!r} is not a coopmanip BC model: a folder with {SPEC_FILE} "
                          f"and {WEIGHTS_FILE} (written by coopmanip train --algo bc)")
    try:
        raw = json.loads((p / SPEC_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{str(p / SPEC_FILE)!r} is not readable JSON: {exc}") from None
    if not isinstance(raw, dict) or raw.get("format") != FORMAT \
            or raw.get("version") != FORMAT_VERSION:
        raise ConfigError(f"{str(p / SPEC_FILE)!r} is not a {FORMAT} v{FORMAT_VERSION} spec")
    try:
        spec = BCSpec(**raw)
    except TypeError as exc:
        raise ConfigError(f"{str(p / SPEC_FILE)!r}: {exc}") from None
    net = _network(spec)
    try:
        state = torch.load(p / WEIGHTS_FILE, map_location="cpu", weights_only=True)
        net.load_state_dict(state)
    except Exception as exc:  # torch raises many kinds for a foreign or broken file
        raise ConfigError(f"{str(p / WEIGHTS_FILE)!r} does not hold this policy's weights: "
                          f"{type(exc).__name__}: {str(exc)[:200]}") from None
    net.eval()
    return net, spec


class BCOperator(PolicyOperator):
    """A behaviour-cloned policy as an operator: the most likely mode, the axes means, each grip
    closed when its probability is over one half.

    Args:
        model: a model folder (:func:`train_bc`'s ``out``).
        env: the env it drives (its modes must be the model's).
    """

    def __init__(self, model: str | Path, env: Any) -> None:
        import torch

        self.net, self.spec = load_bc(model)
        base = coop_env(env)
        labels = [m.label for m in base.modes]
        if labels != self.spec.mode_labels:
            raise ConfigError(f"the BC model was trained on the modes of scene "
                              f"{self.spec.scene!r} ({len(self.spec.mode_labels)} modes); this "
                              f"env has {len(labels)}: {labels[:3]}...")
        if base.task.name != self.spec.task:
            raise ConfigError(f"the BC model drives task {self.spec.task!r}, the env's is "
                              f"{base.task.name!r}")
        self._torch = torch
        self._mean = np.asarray(self.spec.obs_mean, np.float32)
        self._std = np.asarray(self.spec.obs_std, np.float32)

    def action(self, obs: dict[str, Any]) -> dict[str, Any]:
        x = (encode(self.spec.layout, obs) - self._mean) / self._std
        with self._torch.no_grad():
            logits, axes, grip = self.net(self._torch.as_tensor(x[None], dtype=
                                                               self._torch.float32))
        return {"mode": int(logits[0].argmax()),
                "axes": np.clip(axes[0].numpy().astype(np.float32), -1.0, 1.0),
                "grip": (grip[0].numpy() > 0.0).astype(np.int8)}


__all__ = ["BCOperator", "BCResult", "BCSpec", "Demonstrations", "collect",
           "collect_corrections", "encode", "from_dataset", "merge",
           "is_bc_model", "load_bc", "observation_layout", "train_bc"]


