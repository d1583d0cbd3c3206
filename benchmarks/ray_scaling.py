"""Episodes per second of ``coopmanip eval scripted --task carry`` without Ray and on 1 and 2
local Ray workers, whether the same seeds give the same episodes, and what a worker costs.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/ray_scaling.py`` (prints a table, writes
``benchmarks/results/ray_scaling.json``; about 5 min). ``--episodes N`` (default 96).

How it is measured: Carry at ``ideal``, the scripted operator, reset seeds 0 to N - 1, the
default time limit. Without Ray: ``evaluate(...)`` in this process (one env, made once). With
Ray: ``evaluate(..., ray=True, workers=k)`` on a local Ray instance of 2 CPUs started first
(its start-up is not counted; each run's actors are, as they are part of every ``--ray`` run):
the wall time of the whole call. Each way runs twice, in the order none, 1, 2, 2, 1, none (the
machine's speed drifts), and the mean of the two is given. A worker's cost: the time from
asking for it to its env and operator being ready, and its resident memory then
(``/proc/<pid>/status``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

OUT = Path(__file__).resolve().parent / "results" / "ray_scaling.json"


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def worker_cost(job: dict) -> dict:
    import ray

    from coopmanip.distributed import EpisodeWorker

    actor = ray.remote(num_cpus=1)(EpisodeWorker)
    t0 = time.perf_counter()
    a = actor.remote(job)
    pid = ray.get(a.pid.remote())
    ready = time.perf_counter() - t0
    rss = _rss_mb(pid)
    ray.kill(a)
    return {"start_s": ready, "rss_mb": rss}


def main(episodes: int) -> dict:
    import ray

    from coopmanip.bench import _load, _machine
    from coopmanip.distributed import connect, pack_operator
    from coopmanip.learning.rl import evaluate

    kw = dict(task="carry", episodes=episodes, seed=0, base_fidelity="ideal")
    load = _load()
    connect(num_cpus=2)
    # each way twice, in the order 0 1 2 2 1 0 (0: no Ray), so that a drift of the machine's
    # speed weighs on each alike; the mean of its two
    walls: dict[int, list[float]] = {0: [], 1: [], 2: []}
    same: dict[int, bool] = {}
    serial = None
    for k in (0, 1, 2, 2, 1, 0):
        t0 = time.perf_counter()
        res = evaluate("scripted", **kw) if k == 0 else evaluate("scripted", ray=True,
                                                                 workers=k, **kw)
        walls[k].append(time.perf_counter() - t0)
        if serial is None:  # the first run is without Ray
            serial = res
        same[k] = same.get(k, True) and res.to_dict() == serial.to_dict()
    assert serial is not None
    same.pop(0)
    runs = [{"how": "no Ray (this process)" if k == 0 else
             f"Ray, {k} worker{'s' if k > 1 else ''}", "workers": k,
             "wall_s": sum(w) / len(w), "wall_s_runs": w} for k, w in walls.items()]
    job = {"kind": "eval", "task": "carry", "base_fidelity": "ideal", "max_episode_steps": None,
           "operator": pack_operator("scripted"), "seed": 0, "deterministic": True}
    cost = worker_cost(job)
    ray.shutdown()
    for r in runs:
        r["episodes_per_s"] = episodes / r["wall_s"]
    steps = sum(e.steps for e in serial.episodes)
    res = {"episodes": episodes, "task": "carry", "operator": "scripted",
           "base_fidelity": "ideal", "control_steps": steps,
           "simulated_s": sum(e.time_s for e in serial.episodes), "runs": runs,
           "same_as_without_ray": {str(k): v for k, v in same.items()}, "worker": cost,
           "machine": _machine(), "load_before": load}
    print(table(res))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=2) + "\n")
    return res


def table(res: dict) -> str:
    from coopmanip.bench import ray_scaling_table

    return ray_scaling_table(res)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=96)
    main(ap.parse_args().episodes)
