"""``coopmanip plot-training RUN``: a training run's curves as a PNG.

Reads what ``coopmanip train`` writes in its folder: ``episodes.csv`` (the training episodes'
returns, or with ``--backend rllib`` the mean return per iteration), ``evals.json`` (the
periodic evaluations' success rate) and ``logs/progress.csv`` (stable-baselines3's logger:
losses and the learning rate per update), whichever are there.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

from coopmanip.errors import ConfigError


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _floats(rows: list[dict[str, str]], key: str) -> list[float]:
    out = []
    for r in rows:
        v = r.get(key, "")
        out.append(float(v) if v not in ("", None) else float("nan"))
    return out


def plot_training(run: str | Path, out: str | Path | None = None, window: int = 50) -> Path:
    """Draw ``run``'s curves into ``out`` (default ``RUN/training.png``): the training return
    against env steps (each episode, and its running mean over ``window`` episodes), the
    periodic evaluations' success rate, and the losses of the updates. Returns the file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    run = Path(run)
    episodes, evals, progress = run / "episodes.csv", run / "evals.json", (
        run / "logs" / "progress.csv")
    if not run.is_dir() or not (episodes.is_file() or evals.is_file()):
        raise ConfigError(f"{str(run)!r} is not a training run's folder: it has neither "
                          "episodes.csv nor evals.json (written by coopmanip train --out)")
    panels: list[tuple[str, Any]] = []
    if episodes.is_file():
        rows = _rows(episodes)
        if rows and "return" in rows[0]:  # stable-baselines3: one row per episode
            x, y = _floats(rows, "timesteps"), _floats(rows, "return")
            label = "episode return"
        else:  # RLlib: the mean return of each training iteration
            x, y = _floats(rows, "timesteps"), _floats(rows, "return_mean")
            label = "mean episode return per iteration"
        panels.append(("return", (x, y, label)))
    if evals.is_file():
        ev = json.loads(evals.read_text())
        panels.append(("success", ([e["timesteps"] for e in ev],
                                   [100.0 * e["success_rate"] for e in ev])))
    losses = {}
    if progress.is_file():
        rows = _rows(progress)
        for key in ("train/policy_gradient_loss", "train/value_loss", "train/entropy_loss",
                    "train/loss"):
            if rows and key in rows[0]:
                losses[key.split("/")[1]] = (_floats(rows, "time/total_timesteps"),
                                             _floats(rows, key))
        if losses:
            panels.append(("losses", losses))
    if not panels:
        raise ConfigError(f"{str(run)!r} holds no rows to plot yet")
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 3.0 * len(panels)), sharex=True,
                             squeeze=False)
    for ax, (kind, data) in zip(axes[:, 0], panels):
        if kind == "return":
            x, y, label = data
            ax.plot(x, y, ".", ms=2, alpha=0.35, color="tab:blue", label=label)
            if len(y) >= 2:
                k = max(1, min(window, len(y)))
                mean = np.convolve(np.nan_to_num(y), np.ones(k) / k, mode="valid")
                ax.plot(x[k - 1:], mean, color="tab:blue", lw=2,
                        label=f"running mean of {k}")
            ax.set_ylabel("return")
        elif kind == "success":
            x, y = data
            ax.plot(x, y, "o-", color="tab:green")
            ax.set_ylim(-5, 105)
            ax.set_ylabel("evaluation success [%]")
        else:
            for name, (x, y) in data.items():
                ax.plot(x, y, ".-", label=name)
            ax.set_ylabel("loss")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("env steps")
    info = run / "train.json"
    title = run.name
    if info.is_file():
        t = json.loads(info.read_text())
        s = t.get("settings", t)
        title = (f"{s.get('task', '')} {s.get('algo', t.get('backend', ''))}, "
                 f"{s.get('base_fidelity', '')}, {s.get('n_envs', '')} envs: {run.name}")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(out) if out is not None else run / "training.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _cmd(args: argparse.Namespace) -> int:
    path = plot_training(args.run, args.out, window=args.window)
    print(f"wrote {path}")
    return 0


def add_cli(subparsers: Any) -> None:
    p = subparsers.add_parser("plot-training", help="draw a training run's curves (return, "
                                                    "evaluation success, losses) as a PNG")
    p.add_argument("run", help="the run's folder (coopmanip train --out)")
    p.add_argument("--out", default=None, help="the PNG (default: RUN/training.png)")
    p.add_argument("--window", type=int, default=50,
                   help="episodes in the running mean of the return")
    p.set_defaults(func=_cmd)


__all__ = ["add_cli", "plot_training"]
