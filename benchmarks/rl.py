"""RL benchmark: PPO on Carry (ideal bases, 2 envs) for a wall-time budget, then evaluations.

Trains ``coopmanip train --task carry --algo ppo --n-envs 2 --base-fidelity ideal`` for
``--minutes`` (60 by default), then evaluates, each on the same ``--episodes`` reset seeds
(50 by default): the final policy on ``ideal`` and on ``gait`` (sim-to-sim transfer), the
scripted baseline and the random policy on both. Two evaluation processes run at once (the
machine has 2 cores). Writes ``benchmarks/results/rl.json``, ``benchmarks/results/rl_curve.png``
and copies the trained model to ``benchmarks/results/rl_carry_ppo.zip``; prints the table.

    OPENBLAS_NUM_THREADS=1 python benchmarks/rl.py                  # train + evaluate
    OPENBLAS_NUM_THREADS=1 python benchmarks/rl.py --phase eval     # evaluate an existing run
    OPENBLAS_NUM_THREADS=1 python benchmarks/rl.py --phase report   # re-plot and re-write
    OPENBLAS_NUM_THREADS=1 python benchmarks/rl.py --phase reevaluate --jobs 1
        # the shipped model, the untrained linear rule and the baselines on today's physics
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from run_info import git_head, machine  # noqa: E402  (this folder's)

from coopmanip.learning.rl import json_safe  # noqa: E402

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"


def _eval_job(job: tuple[str, str, str, int, int]) -> dict:
    from coopmanip.learning.rl import evaluate, limit_threads

    limit_threads()
    name, model, fid, episodes, seed = job
    t0 = time.monotonic()
    res = evaluate(model, task="carry", episodes=episodes, base_fidelity=fid, seed=seed)
    d = res.to_dict()
    d.update(row=name, wall_s=round(time.monotonic() - t0, 1))
    print(f"[{name} on {fid}] success {100 * res.success_rate:.0f}% "
          f"({d['wall_s'] / 60:.1f} min)", flush=True)
    return d


def run_train(run: Path, minutes: float, seed: int) -> None:
    from coopmanip.learning.rl import train

    res = train("carry", "ppo", steps=50_000_000, n_envs=2, base_fidelity="ideal", out=run,
                seed=seed, max_minutes=minutes, eval_every=30_000, eval_episodes=10,
                progress=True)
    print(f"trained {res.timesteps} steps in {res.wall_s / 60:.1f} min")


def run_eval(run: Path, episodes: int, seed: int, jobs: int) -> list[dict]:
    model = str(run / "model.zip")
    # the longest first (random episodes run to the 60 s limit; gait is the slower physics),
    # so that the two workers finish together
    todo = [("random", "random", "gait"), ("random", "random", "ideal"),
            ("ppo (trained on ideal)", model, "ideal"), ("ppo (trained on ideal)", model, "gait"),
            ("scripted", "scripted", "ideal"), ("scripted", "scripted", "gait")]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        out = list(pool.map(_eval_job, [(n, m, f, episodes, seed) for n, m, f in todo]))
    order = {("ppo (trained on ideal)", "ideal"): 0, ("ppo (trained on ideal)", "gait"): 1,
             ("scripted", "ideal"): 2, ("scripted", "gait"): 3, ("random", "ideal"): 4,
             ("random", "gait"): 5}
    out.sort(key=lambda d: order[(d["row"], d["base_fidelity"])])
    (run / "evaluations.json").write_text(json.dumps(json_safe(out), indent=1, allow_nan=False))
    return out


#: the re-evaluation's rows, in the order the tables list them: (row name, model or baseline,
#: base); ``linear`` (:class:`coopmanip.policies.baselines.LinearCarry`, an untrained linear
#: rule on PPO's own observation and action) has no row in the 2 ms evaluation
ROWS = (("ppo (trained on ideal)", "model", "ideal"), ("ppo (trained on ideal)", "model", "gait"),
        ("linear (untrained)", "linear", "ideal"), ("linear (untrained)", "linear", "gait"),
        ("scripted", "scripted", "ideal"), ("scripted", "scripted", "gait"),
        ("random", "random", "ideal"), ("random", "random", "gait"))


def _physics() -> dict:
    """The physics the evaluations run on (what a re-evaluation records next to its rows)."""
    from coopmanip.controllers.bases import LeggedDriver
    from coopmanip.models.config import SceneConfig

    return {"timestep_s": SceneConfig.timestep, "gait_hz": LeggedDriver.CONTROL_HZ}


def reevaluate(model: Path, episodes: int, seed: int, jobs: int,
               work: Path = Path("/tmp/coopmanip_rl_reeval")) -> dict:
    """Evaluate the shipped model and the baselines on the current physics, without training.

    Runs every row of :data:`ROWS` on the same reset seeds as the benchmark's evaluation and
    writes them into ``rl.json`` under ``"reevaluation"``, keeping the training run and its
    evaluation (``"results"``) as they were. Each finished row is also kept in ``work`` (a row
    already there from the same commit, physics, seeds and episodes is not run again), so an
    interrupted run resumes, and a new row is added without rerunning the others; a new commit
    runs every row again. Each row
    records the commit it ran on (``row_commits``; ``None`` for a row kept from before rows
    recorded it).
    """
    from coopmanip.learning.rl import EpisodeRecord, EvalResult, format_table

    physics, head = _physics(), git_head(ROOT)  # the commit the evaluation starts from
    work.mkdir(parents=True, exist_ok=True)
    todo, done = [], {}
    for name, what, fid in ROWS:
        key = f"{name} on {fid}"
        f = work / (key.replace(" ", "_").replace("(", "").replace(")", "") + ".json")
        if f.exists():
            d = json.loads(f.read_text())
            if (d.get("physics") == physics and d.get("episodes") == episodes
                    and d.get("seed") == seed and d.get("commit") == head):
                done[key] = d
                continue
        todo.append((f, (name, str(model) if what == "model" else what, fid, episodes, seed)))
    if todo:
        with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
            for (f, job), d in zip(todo, pool.map(_eval_job, [j for _, j in todo])):
                d.update(physics=physics, seed=seed, commit=head)
                f.write_text(json.dumps(json_safe(d), indent=1, allow_nan=False))
                done[f"{job[0]} on {job[2]}"] = d
    table = [done[f"{name} on {fid}"] for name, _, fid in ROWS]
    path = RESULTS / "rl.json"
    out = json.loads(path.read_text())
    before = out.get("reevaluation", {})
    for r in table:  # a row kept from a run before rows recorded their commit: that run's
        key = f"{r['row']} on {r['base_fidelity']}"
        if "commit" not in r and before.get("records", {}).get(key) == r["records"]:
            r["commit"] = before.get("commit")
    results = [EvalResult(r["row"], r["task"], r["base_fidelity"],
                          tuple(EpisodeRecord(**e) for e in r["records"])) for r in table]
    text = format_table(results)
    print(text)
    out["reevaluation"] = {
        "what": "the shipped model (rl_carry_ppo.zip, trained once, not retrained), the "
                "untrained linear rule on its observation and action (LinearCarry) and the "
                "baselines, evaluated on the current physics",
        "model": str(model.relative_to(ROOT.parent)) if model.is_relative_to(ROOT.parent)
        else str(model),
        "physics": physics, "seed": seed, "episodes_per_row": episodes,
        "commit": head, "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "row_commits": {f"{r['row']} on {r['base_fidelity']}": r.get("commit") for r in table},
        "machine": machine(),
        "results": [{k: v for k, v in r.items()
                     if k not in ("records", "physics", "seed", "commit")}
                    for r in table],
        "records": {f"{r['row']} on {r['base_fidelity']}": r["records"] for r in table},
        "table_markdown": text,
    }
    path.write_text(json.dumps(json_safe(out), indent=1, default=float, allow_nan=False))
    print(f"wrote {path} (reevaluation)")
    return out["reevaluation"]


def _curve(run: Path) -> tuple[dict, list[dict]]:
    rows = list(csv.DictReader((run / "episodes.csv").open()))
    steps = np.array([int(r["timesteps"]) for r in rows])
    success = np.array([int(r["success"]) for r in rows], dtype=float)
    ret = np.array([float(r["return"]) for r in rows])
    wall = np.array([float(r["wall_s"]) for r in rows])
    evals = json.loads((run / "evals.json").read_text()) if (run / "evals.json").exists() else []
    return {"timesteps": steps.tolist(), "success": success.tolist(), "return": ret.tolist(),
            "wall_s": wall.tolist()}, evals


def _rolling(x: np.ndarray, n: int) -> np.ndarray:
    c = np.cumsum(np.insert(x, 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(0, idx - n)
    return (c[idx] - c[lo]) / (idx - lo)


def plot(curve: dict, evals: list[dict], table: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array(curve["timesteps"])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax1.plot(steps, 100 * _rolling(np.array(curve["success"]), 100), color="tab:blue", lw=1.2,
             label="training episodes (stochastic, rolling 100)")
    if evals:
        ax1.plot([e["timesteps"] for e in evals], [100 * e["success_rate"] for e in evals], "o-",
                 color="tab:orange", ms=4, label=f"periodic eval ({evals[0]['episodes']} ep., "
                                                  "deterministic)")
    styles = {"scripted": ("tab:green", "--"), "random": ("tab:red", ":")}
    for r in table:
        if r["base_fidelity"] == "ideal" and r["row"] in styles:
            c, ls = styles[r["row"]]
            ax1.axhline(100 * r["success_rate"], color=c, ls=ls,
                        label=f"{r['row']} ({r['episodes']} ep.)")
    final = [r for r in table if r["row"].startswith("ppo")]
    for r in final:
        mark = "*" if r["base_fidelity"] == "ideal" else "P"
        ax1.plot(steps[-1] if len(steps) else 0, 100 * r["success_rate"], mark, ms=11,
                 color="black" if r["base_fidelity"] == "ideal" else "tab:purple",
                 label=f"final policy on {r['base_fidelity']} ({r['episodes']} ep.)")
    ax1.set_xlabel("env steps")
    ax1.set_ylabel("success [%]")
    ax1.set_ylim(-3, 103)
    ax1.set_title("PPO on coopmanip/Carry-v0, ideal bases, 2 envs")
    ax1.legend(fontsize=7, loc="center right")
    ax1.grid(alpha=0.3)
    ax2.plot(steps, _rolling(np.array(curve["return"]), 100), color="tab:blue", lw=1.2)
    ax2.set_xlabel("env steps")
    ax2.set_ylabel("episode return (rolling 100)")
    ax2.set_title("training return")
    ax2.grid(alpha=0.3)
    if len(steps):
        top = ax2.secondary_xaxis("top", functions=(
            lambda s: np.interp(s, steps, np.array(curve["wall_s"]) / 60),
            lambda m: np.interp(m, np.array(curve["wall_s"]) / 60, steps)))
        top.set_xlabel("wall time [min]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(run: Path) -> dict:
    from coopmanip.learning.rl import EpisodeRecord, EvalResult, format_table

    train_info = json.loads((run / "train.json").read_text())
    table = json.loads((run / "evaluations.json").read_text())
    curve, evals = _curve(run)
    results = []
    for r in table:
        recs = tuple(EpisodeRecord(**e) for e in r["records"])
        results.append(EvalResult(f"{r['row']}", r["task"], r["base_fidelity"], recs))
    text = format_table(results)
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    plot(curve, evals, table, RESULTS / "rl_curve.png")
    if (run / "model.zip").exists():
        shutil.copy(run / "model.zip", RESULTS / "rl_carry_ppo.zip")
    out = {
        "benchmark": "PPO on coopmanip/Carry-v0, ideal bases, 2 envs, wall-time budget",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "platform": platform.platform()},
        "train": train_info,
        "periodic_evals": evals,
        "results": [{k: v for k, v in r.items() if k != "records"} for r in table],
        "records": {f"{r['row']} on {r['base_fidelity']}": r["records"] for r in table},
        "curve": curve,
        "table_markdown": text,
    }
    previous = RESULTS / "rl.json"
    if previous.exists() and "reevaluation" in (old := json.loads(previous.read_text())):
        out["reevaluation"] = old["reevaluation"]  # a later physics' rows stay until rerun
    previous.write_text(json.dumps(json_safe(out), indent=1, default=float, allow_nan=False))
    print(f"wrote {RESULTS / 'rl.json'} and {RESULTS / 'rl_curve.png'}")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--phase", choices=("all", "train", "eval", "report", "reevaluate"),
                   default="all", help="reevaluate: the shipped model and the baselines on the "
                                       "current physics, into rl.json's 'reevaluation' (no "
                                       "training)")
    p.add_argument("--model", default=str(RESULTS / "rl_carry_ppo.zip"),
                   help="with --phase reevaluate: the model zip (default the shipped one)")
    p.add_argument("--run", default="/tmp/coopmanip_rl_bench", help="the training run's folder")
    p.add_argument("--minutes", type=float, default=60.0, help="training wall-time budget")
    p.add_argument("--episodes", type=int, default=50, help="episodes per evaluation row")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--eval-seed", type=int, default=0, help="first reset seed of evaluations")
    p.add_argument("--jobs", type=int, default=2, help="evaluation processes at once")
    p.add_argument("--work", default="/tmp/coopmanip_rl_reeval",
                   help="with --phase reevaluate: the folder of finished rows (resumed)")
    args = p.parse_args()
    run = Path(args.run)
    if args.phase == "reevaluate":
        reevaluate(Path(args.model).resolve(), args.episodes, args.eval_seed, args.jobs,
                   work=Path(args.work))
        return
    if args.phase in ("all", "train"):
        run_train(run, args.minutes, args.seed)
    if args.phase in ("all", "eval"):
        run_eval(run, args.episodes, args.eval_seed, args.jobs)
    if args.phase in ("all", "eval", "report"):
        report(run)


if __name__ == "__main__":
    main()
