"""Transport benchmark: who can do the whole task, from grasp to retreat, and what learning adds.

Every row runs the same 50 held-out reset seeds (``--eval-seed`` on; the demonstrations use seeds
0..199, DAgger's learner episodes 50000 on) at ``ideal`` and at ``gait``, on ``paper-real`` with
the simulated OptiTrack (operators see estimates only):

- ``scripted``: :class:`~coopmanip.policies.transport_expert.TransportExpert`;
- ``bc-N``: behaviour cloning (:mod:`coopmanip.learning.bc`) of the first N of 200 expert
  episodes recorded at ``ideal`` as a Minari dataset (``coopmanip record``), then
  ``coopmanip train --algo bc --demos N``; it never saw the evaluation seeds, nor the gait;
- ``bc-200 (randomised tracker)``: BC of 200 expert episodes on the same seeds, 50 under each
  tracker of :data:`DEMO_TRACKERS` (noise injection);
- ``bc-200 + dagger``: the BC-200 policy, then DAgger rounds: the learner drives, the expert
  labels what it sees, the policy is refitted on all the labels;
- ``ppo``: PPO from scratch with the mode-choosing hybrid action, trained by ``coopmanip train
  --task transport --algo ppo --max-minutes M`` (``--ppo RUN`` gives the run folder);
- ``random``: uniformly random commands.

Then a tracker sweep: BC-200 and its randomised-tracker twin at ``ideal`` with more tracker
noise, more latency, lost frames and all three at once. Writes
``benchmarks/results/transport.json`` and ``benchmarks/results/transport_curves.png``, and the
learned models under ``benchmarks/results/transport_models/``; ``coopmanip publish`` writes the
tables into ``benchmarks/transport.md`` and README.

    OPENBLAS_NUM_THREADS=1 coopmanip train --task transport --algo ppo --n-envs 1 \\
        --max-minutes 60 --steps 50000000 --eval-every 0 --out runs/ppo_transport
    OPENBLAS_NUM_THREADS=1 python benchmarks/transport.py --ppo runs/ppo_transport
    OPENBLAS_NUM_THREADS=1 python benchmarks/transport.py --phase report   # re-plot, re-write
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from run_info import git_head, machine  # noqa: E402  (this folder's)

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"
MODELS = RESULTS / "transport_models"
WORK = Path("/tmp/coopmanip_transport_bench")
DEMOS = 200
DEMO_SIZES = (50, 100, 200)
EVAL_SEED = 100_000
DAGGER_SEED = 50_000
FIDELITIES = ("ideal", "gait")
#: tracker changes over the default OptiTrack (TrackerConfig fields), at the bounds the sweep
#: is held to
NOISE = {"pos_noise_m": 0.001, "rot_noise_deg": 1.0}
LATENCY = {"latency_s": 0.02}
LOSS = {"frame_loss": 0.05}
ALL_THREE = {**NOISE, **LATENCY, **LOSS}
#: the trackers the randomised demonstrations were recorded with, 50 episodes each
DEMO_TRACKERS = ({}, NOISE, {**LATENCY, **LOSS}, ALL_THREE)
RANDOMISED = "bc-200 (randomised tracker)"
#: the tracker sweep's conditions
SWEEP = (("optitrack (default)", {}), ("noise 1 mm / 1 deg", NOISE), ("latency 20 ms", LATENCY),
         ("5% of frames lost", LOSS), ("all three", ALL_THREE))


def _env(fid: str, tracker: dict[str, Any] | None = None) -> Any:
    from coopmanip.envs.session import Session

    kw: dict[str, Any] = {"task": "transport", "base_fidelity": fid}
    if tracker:
        kw["localisation"] = dict(tracker)
    return Session(**kw).make_env(wrap=True)


def _operator(which: str, env: Any) -> Any:
    from coopmanip.learning.rl import make_operator

    return make_operator(which, env, seed=EVAL_SEED)


def _eval_job(job: tuple[str, str, str, int, int, dict[str, Any]]) -> dict[str, Any]:
    from coopmanip.learning.rl import limit_threads, run_episodes

    limit_threads()
    row, which, fid, episodes, seed, tracker = job
    env = _env(fid, tracker)
    t0 = time.monotonic()
    try:
        res = run_episodes(env, _operator(which, env), episodes, seed=seed, name=row)
    finally:
        env.close()
    d = res.to_dict()
    d.update(row=row, model=which, tracker=tracker, wall_s=round(time.monotonic() - t0, 1))
    print(f"[{row} on {fid}{' ' + json.dumps(tracker) if tracker else ''}] success "
          f"{100 * res.success_rate:.0f}% ({d['wall_s'] / 60:.1f} min)", flush=True)
    return d


def _cached(jobs: list[tuple], workers: int, tag: str) -> list[dict[str, Any]]:
    """Run the evaluation jobs not already in WORK (an interrupted run resumes)."""
    WORK.mkdir(parents=True, exist_ok=True)
    out: dict[int, dict[str, Any]] = {}
    todo = []
    for i, job in enumerate(jobs):
        key = hashlib.sha1(json.dumps(job, sort_keys=True, default=str).encode()).hexdigest()
        f = WORK / f"{tag}_{key[:16]}.json"
        if f.exists():
            out[i] = json.loads(f.read_text())
        else:
            todo.append((i, f, job))
    if todo:
        with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
            for (i, f, _), d in zip(todo, pool.map(_eval_job, [j for _, _, j in todo])):
                f.write_text(json.dumps(d))
                out[i] = d
    return [out[i] for i in range(len(jobs))]


# ---------------------------------------------------------------------------------- phases


def record_demos() -> dict[str, Any]:
    from coopmanip.learning.datasets import record

    ds_dir = WORK / "datasets"
    if (WORK / "demos.json").exists():
        return json.loads((WORK / "demos.json").read_text())
    shutil.rmtree(ds_dir, ignore_errors=True)
    t0 = time.monotonic()
    res = record("scripted", "transport", DEMOS, ds_dir, seed=0, base_fidelity="ideal")
    d = {"command": f"coopmanip record --operator scripted --task transport --episodes {DEMOS} "
                    "--format minari --base-fidelity ideal --seed 0 --out DIR",
         "dataset_id": res.dataset_id, "path": str(res.path), "episodes": res.episodes,
         "successes": res.successes, "steps": res.steps, "wall_s": time.monotonic() - t0}
    (WORK / "demos.json").write_text(json.dumps(d))
    print(f"recorded {res.episodes} demonstrations ({res.successes} reached the goal, "
          f"{res.steps} steps) in {d['wall_s']:.0f} s", flush=True)
    return d


def train_models(demos: dict[str, Any], dagger_rounds: int, dagger_episodes: int,
                 steps: int) -> dict[str, Any]:
    from coopmanip.learning import bc
    from coopmanip.learning.rl import limit_threads
    from coopmanip.policies.baselines import scripted_operator

    limit_threads()
    done = WORK / "models.json"
    if done.exists():
        out = json.loads(done.read_text())
        if RANDOMISED not in out:
            out[RANDOMISED] = train_randomised(steps)
            done.write_text(json.dumps(out))
        return out
    out = {}
    env = _env("ideal")
    try:
        for n in DEMO_SIZES:
            dest = MODELS / f"bc{n}"
            curve: list[tuple[int, float]] = []
            d = bc.from_dataset(demos["path"], env, episodes=n)
            res = bc.train_bc(d, env, dest, steps=steps, seed=0,
                              progress=lambda k, loss, c=curve: c.append((k, loss)))
            out[f"bc-{n}"] = {"model": str(dest), "demo_episodes": d.episodes,
                              "demo_steps": len(d), "wall_s": res.wall_s,
                              "mode_accuracy": res.mode_accuracy,
                              "grip_accuracy": res.grip_accuracy, "axes_rmse": res.axes_rmse,
                              "loss_curve": curve,
                              "command": f"coopmanip train --task transport --algo bc "
                                         f"--dataset DIR --demos {n} --bc-steps {steps}"}
            print(f"bc-{n}: {len(d)} steps, fit in {res.wall_s:.0f} s, mode accuracy "
                  f"{100 * res.mode_accuracy:.1f}%", flush=True)
        dest = MODELS / "bc200_dagger"
        shutil.rmtree(dest, ignore_errors=True)
        shutil.copytree(MODELS / "bc200", dest)
        data = bc.from_dataset(demos["path"], env, episodes=200)
        rounds = []
        for k in range(dagger_rounds):
            corr = bc.collect_corrections(env, scripted_operator(env), bc.BCOperator(dest, env),
                                          dagger_episodes, seed=DAGGER_SEED + 1000 * k)
            data = bc.merge(data, corr)
            res = bc.train_bc(data, env, dest, steps=steps, seed=0)
            rounds.append({"round": k + 1, "learner_successes": corr.successes,
                           "learner_episodes": corr.episodes, "labelled_steps": len(data),
                           "wall_s": res.wall_s})
            print(f"dagger round {k + 1}: the learner reached the goal in {corr.successes} of "
                  f"{corr.episodes}; refit on {len(data)} steps", flush=True)
        out["bc-200 + dagger"] = {
            "model": str(dest), "rounds": rounds,
            "command": f"coopmanip train --task transport --algo bc --dataset DIR --demos 200 "
                       f"--bc-steps {steps} --dagger {dagger_rounds} "
                       f"--dagger-episodes {dagger_episodes}"}
    finally:
        env.close()
    out[RANDOMISED] = train_randomised(steps)
    done.write_text(json.dumps(out))
    return out


def train_randomised(steps: int) -> dict[str, Any]:
    """BC of 200 expert episodes, 50 under each of :data:`DEMO_TRACKERS` (reset seeds 0..199,
    the starts of the other BC rows): noise injection, so that the learner has seen the
    observations a noisier, slower or lossy tracker gives."""
    from coopmanip.learning import bc
    from coopmanip.policies.baselines import scripted_operator

    parts = []
    t0 = time.monotonic()
    for k, tracker in enumerate(DEMO_TRACKERS):
        env = _env("ideal", tracker)
        try:
            parts.append(bc.collect(env, scripted_operator(env), 50, seed=50 * k))
        finally:
            env.close()
    data = bc.merge(*parts)
    dest = MODELS / "bc200_randomised"
    env = _env("ideal")
    try:
        curve: list[tuple[int, float]] = []
        res = bc.train_bc(data, env, dest, steps=steps, seed=0,
                          progress=lambda k, loss: curve.append((k, loss)))
    finally:
        env.close()
    print(f"{RANDOMISED}: {data.successes} of {data.episodes} demonstrations reached the goal, "
          f"{len(data)} steps, fit in {res.wall_s:.0f} s", flush=True)
    return {"model": str(dest), "demo_episodes": data.episodes, "demo_steps": len(data),
            "demo_successes": data.successes, "trackers": list(DEMO_TRACKERS),
            "collect_wall_s": time.monotonic() - t0 - res.wall_s, "wall_s": res.wall_s,
            "mode_accuracy": res.mode_accuracy, "grip_accuracy": res.grip_accuracy,
            "axes_rmse": res.axes_rmse, "loss_curve": curve,
            "command": "bc.collect(env, TransportExpert, 50 episodes per tracker of "
                       "DEMO_TRACKERS), then bc.train_bc (benchmarks/transport.py)"}


def ppo_info(run: Path | None) -> dict[str, Any] | None:
    if run is None:
        return None
    model = run / "model.zip"
    if not model.exists():
        raise SystemExit(f"{model} does not exist: train PPO first (see this file's docstring)")
    shutil.copy(model, RESULTS / "transport_ppo.zip")
    info = json.loads((run / "train.json").read_text()) if (run / "train.json").exists() else {}
    curve = []
    if (run / "episodes.csv").exists():
        rows = list(csv.DictReader((run / "episodes.csv").open()))
        curve = [[int(r["timesteps"]), int(r["success"]), float(r["return"])] for r in rows]
    return {"model": str(RESULTS / "transport_ppo.zip"), "train": info, "episodes": curve}


def _rel(p: str) -> str:
    path = Path(p)
    return str(path.relative_to(ROOT.parent)) if path.is_relative_to(ROOT.parent) else p


def evaluate_rows(models: dict[str, Any], ppo: dict[str, Any] | None, episodes: int,
                  workers: int) -> list[dict[str, Any]]:
    rows = [("scripted", "scripted")]
    rows += [(name, m["model"]) for name, m in models.items()]
    if ppo is not None:
        rows.append((f"ppo ({ppo['train'].get('wall_s', 0) / 60:.0f} min)", ppo["model"]))
    rows.append(("random", "random"))
    jobs = [(name, which, fid, episodes, EVAL_SEED, {}) for fid in FIDELITIES
            for name, which in rows
            if not (fid == "gait" and name == "bc-100")]
    # the slowest (random runs every episode to the time limit; gait is the slower physics)
    # first, so that workers finish together
    jobs.sort(key=lambda j: (j[0] != "random", j[2] != "gait"))
    out = _cached(jobs, workers, "row")
    order = {(name, fid): i for i, (fid, (name, _)) in enumerate(
        (fid, r) for fid in FIDELITIES for r in rows)}
    out.sort(key=lambda d: order[(d["row"], d["base_fidelity"])])
    return out


def sweep(which: str, name: str, episodes: int, workers: int) -> list[dict[str, Any]]:
    jobs = [(name, which, "ideal", episodes, EVAL_SEED, tracker) for _, tracker in SWEEP]
    out = _cached(jobs, workers, "sweep")
    for (label, _), d in zip(SWEEP, out):
        d["condition"] = label
    return out


# ---------------------------------------------------------------------------------- report


def plot(data: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    for name, m in data["training"].items():
        if m.get("loss_curve"):
            k, loss = zip(*m["loss_curve"])
            ax.plot(k, loss, label=f"{name} ({m['demo_episodes']} demos)")
    ax.set_yscale("log")
    ax.set_xlabel("gradient step")
    ax.set_ylabel("training loss (mode CE + weighted axes MSE + grip BCE)")
    ax.set_title("behaviour cloning: fit")
    ax.legend(fontsize=8)
    ax = axes[1]
    by = {(r["row"], r["base_fidelity"]): r for r in data["rows"]}
    for fid, style in (("ideal", "o-"), ("gait", "s--")):
        xs = [n for n in DEMO_SIZES if (f"bc-{n}", fid) in by]
        ax.plot(xs, [100 * by[(f"bc-{n}", fid)]["success_rate"] for n in xs], style,
                label=f"bc, evaluated at {fid}")
        if ("scripted", fid) in by:
            ax.axhline(100 * by[("scripted", fid)]["success_rate"], ls=":", lw=1,
                       color="tab:green" if fid == "ideal" else "tab:olive",
                       label=f"scripted expert at {fid}")
        for name, marker in (("bc-200 + dagger", "*"), (RANDOMISED, "D")):
            if (name, fid) in by:
                ax.plot([200], [100 * by[(name, fid)]["success_rate"]], marker, ms=9,
                        label=f"{name} at {fid}")
    ax.set_xlabel("demonstrations (expert episodes at ideal)")
    ax.set_ylabel(f"success over {data['episodes_per_row']} held-out seeds [%]")
    ax.set_ylim(-3, 103)
    ax.set_title("success against demonstrations")
    ax.legend(fontsize=8)
    ax = axes[2]
    ppo = data.get("ppo")
    if ppo and ppo["episodes"]:
        ep = np.array(ppo["episodes"], dtype=float)
        n = min(50, len(ep))
        kern = np.ones(n) / n
        ax.plot(ep[n - 1:, 0] / 1e3, np.convolve(ep[:, 2], kern, "valid"), color="tab:red")
        ax.set_ylabel("training episode return (mean of 50)", color="tab:red")
        ax2 = ax.twinx()
        ax2.plot(ep[n - 1:, 0] / 1e3, 100 * np.convolve(ep[:, 1], kern, "valid"),
                 color="tab:blue")
        ax2.set_ylabel("training episode success (mean of 50) [%]", color="tab:blue")
        ax2.set_ylim(-3, 103)
    ax.set_xlabel("env steps [thousands]")
    ax.set_title("ppo from scratch (hybrid mode-choosing action)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--phase", choices=("all", "report"), default="all")
    ap.add_argument("--ppo", type=Path, default=None, help="PPO run folder (coopmanip train)")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--jobs", type=int, default=1, help="evaluation processes (default 1)")
    ap.add_argument("--bc-steps", type=int, default=10_000)
    ap.add_argument("--dagger", type=int, default=3)
    ap.add_argument("--dagger-episodes", type=int, default=10)
    a = ap.parse_args()
    path = RESULTS / "transport.json"
    if a.phase == "report":
        data = json.loads(path.read_text())
        plot(data, RESULTS / "transport_curves.png")
        print(f"wrote {RESULTS / 'transport_curves.png'}")
        return
    t0 = time.monotonic()
    head = git_head(ROOT)
    demos = record_demos()
    models = train_models(demos, a.dagger, a.dagger_episodes, a.bc_steps)
    ppo = ppo_info(a.ppo)
    rows = evaluate_rows(models, ppo, a.episodes, a.jobs)
    sw = []
    for name in ("bc-200", RANDOMISED):
        sw += sweep(models[name]["model"], name, a.episodes, a.jobs)
    for m in models.values():
        m["model"] = _rel(m["model"])
    if ppo is not None:
        ppo["model"] = _rel(ppo["model"])
    for r in rows + sw:
        if r["model"] not in ("scripted", "random"):
            r["model"] = _rel(r["model"])
    data = {
        "what": "coopmanip/Transport-v0 on paper-real with the simulated OptiTrack: the "
                "scripted expert, behaviour cloning from its demonstrations, DAgger, PPO from "
                "scratch and random, on the same held-out reset seeds",
        "commit": head, "date": time.strftime("%Y-%m-%d"),
        "machine": machine(),
        "episodes_per_row": a.episodes, "eval_seeds": [EVAL_SEED, EVAL_SEED + a.episodes - 1],
        "demo_seeds": [0, DEMOS - 1], "dagger_seed": DAGGER_SEED,
        "demos": {k: v for k, v in demos.items() if k != "path"},
        "training": models, "ppo": ppo, "rows": rows, "sweep": sw,
        "sweep_conditions": [[label, tracker] for label, tracker in SWEEP],
        "wall_s": time.monotonic() - t0,
        "command": "OPENBLAS_NUM_THREADS=1 python benchmarks/transport.py"
                   + (" --ppo RUN" if ppo else ""),
    }
    from coopmanip.learning.rl import json_safe

    path.write_text(json.dumps(json_safe(data), indent=1, allow_nan=False))
    plot(data, RESULTS / "transport_curves.png")
    print(f"wrote {path} and {RESULTS / 'transport_curves.png'} "
          f"({data['wall_s'] / 60:.0f} min)")


if __name__ == "__main__":
    main()
