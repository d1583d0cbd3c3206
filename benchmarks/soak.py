"""Soak: an hour of simulated time of random valid commands per preset, without an exception or
a NaN; every episode that ends is counted and explained.

Run: ``OPENBLAS_NUM_THREADS=1 nohup python benchmarks/soak.py > soak.log 2>&1 &`` (prints a
table, writes ``benchmarks/results/soak.json`` after every episode, so a run that is stopped
keeps what it did; with ``--ray [ADDRESS]``, the runs go to Ray workers at once and each is
written when it ends). Options: ``--sim-seconds`` per preset (default 3600), ``--presets``,
``--fidelities`` (``ideal`` first, then ``gait`` where a preset has legged bases),
``--episode-seconds`` (default 600), ``--seed``, ``--out``. It takes hours: at the speeds of
``coopmanip bench`` an hour simulated is 10-40 minutes of wall time per preset and fidelity.

The operator is random but valid (the action space's rules, README "Action"): every
``U(0.5, 3)`` s a new mode, with probability 0.9 one of the cooperative modes (groups 2 to 6,
which keep every holding arm on the object) and else any mode of the scene (group 1 drives one
arm or base alone: on a robot that holds the object with others the controller holds such a
command, and says so); each of the six axes zero with probability 1/2, else
uniform in [-1, 1]; grippers stay closed, except that with probability 0.02 per command one
gripper opens for that command (a real operator's slip of the finger; a held object may then
drop). Modes that need a grasp the team lacks are refused by
the env (counted). The tracker is the default OptiTrack model with a 40 m x 40 m volume: a
random walk leaves the paper's 4.5 m x 3 m within minutes, and a soak is about the dynamics.

An episode ends at a termination (fall, drop, tracking lost, force limit) or after
``--episode-seconds``; then the env is reset with the next seed. Every termination is kept
with its explanation: the command of the last segments, whether a gripper had been opened, the
peak internal force and the slips before it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.envs.teleop_env import CoopManipEnv
from coopmanip.localisation import TrackerConfig
from coopmanip.models.config import PRESETS, scene_preset

OUT = Path(__file__).parent / "results" / "soak.json"
VOLUME = ((-20.0, 20.0), (-20.0, 20.0), (0.0, 2.5))
CATEGORIES = ("fall", "drop", "tracking lost", "force limit", "physics diverged", "other")


def _category(termination: str) -> str:
    for c in CATEGORIES[:-1]:
        if termination.startswith(c):
            return c
    return "other"


class RandomOperator:
    """Random valid commands: a new (mode, axes, grip) every ``U(0.5, 3)`` s.

    Args:
        groups: the mode group of each mode id (``enumerate_modes`` order).
        n_arms: grippers.
        rng: the generator.
    """

    def __init__(self, groups: list[int], n_arms: int, rng: np.random.Generator) -> None:
        self.n_modes, self.n_arms, self.rng = len(groups), n_arms, rng
        self.coop = [i for i, g in enumerate(groups) if g >= 2] or list(range(len(groups)))
        self.until = -1.0
        self.segment: dict[str, Any] = {}
        self.history: list[dict[str, Any]] = []

    def act(self, t: float) -> dict[str, Any]:
        if t >= self.until - 1e-9:
            r = self.rng
            axes = np.where(r.random(6) < 0.5, 0.0, r.uniform(-1.0, 1.0, 6)).astype(np.float32)
            grip = np.ones(self.n_arms, np.int8)
            if r.random() < 0.02:
                grip[r.integers(self.n_arms)] = 0
            mode = (int(r.choice(self.coop)) if r.random() < 0.9
                    else int(r.integers(self.n_modes)))
            self.segment = {"t": round(t, 3), "mode": mode,
                            "axes": axes, "grip": grip}
            self.until = t + float(r.uniform(0.5, 3.0))
            self.history.append(self.segment)
            del self.history[:-4]
        return {"mode": self.segment["mode"], "axes": self.segment["axes"],
                "grip": self.segment["grip"]}


def _describe(seg: dict[str, Any], labels: list[str]) -> str:
    ax = ", ".join(f"{n}={v:+.2f}" for n, v in zip(("x", "y", "z", "roll", "pitch", "yaw"),
                                                    seg["axes"].tolist()) if v)
    opened = [i for i, g in enumerate(seg["grip"].tolist()) if not g]
    grip = f"; gripper {', '.join(f'r{i + 1}' for i in opened)} open" if opened else ""
    return f"t={seg['t']:.1f} s '{labels[seg['mode']]}' ({ax or 'no axes'}){grip}"


def _pressed_against(env: CoopManipEnv) -> list[str]:
    """What the object is pressed against at the end of the step (the team's own test,
    :meth:`~coopmanip.controllers.team.TeamController.pressing_contacts`), by geom (or body)
    name; ground truth from the physics."""
    out: list[str] = []
    for _, other, _ in env.team.pressing_contacts(env.data):
        label = env.team._geom_label(other)
        if label not in out:
            out.append(label)
    return out


def _explain(termination: str, op: RandomOperator, labels: list[str], groups: list[int],
             peak_force: float, slips: list[str], since_open: float, residual: float,
             holding: list[str], touching: list[str] | None = None) -> str:
    """Why an episode ended, from what led to it.

    Args:
        since_open: time since an operator last opened a gripper in this episode [s] (inf).
        residual: the largest arm-IK residual over the last second [m].
        holding: the robots still holding the object at the end.
        touching: what the object was pressed against at the end (``_pressed_against``).
    """
    cat = _category(termination)
    cmds = "; ".join(_describe(s, labels) for s in op.history[-3:])
    alone = [s for s in op.history[-2:] if groups[s["mode"]] == 1]
    if cat == "force limit" and touching:
        cmds = f"the object was pressed against {', '.join(touching)}; " + cmds
    if cat == "drop" and holding:
        when = (f"; a gripper had been opened {since_open:.0f} s before"
                if math.isfinite(since_open) else "")
        why = (f"lowered below the drop height while {', '.join(holding)} still held it "
               f"(a one-handed hold swings down{when})" if len(holding) == 1 else
               f"carried below the drop height by {', '.join(holding)}")
    elif cat == "drop" and since_open < 3.0:
        why = f"an operator-opened gripper released it {since_open:.1f} s before"
    elif cat == "drop":
        why = ("no hand held it: " + (slips[-1] if slips else "released") +
               (f"; a gripper had been opened {since_open:.0f} s before"
                if math.isfinite(since_open) else ""))
    elif cat == "force limit" and alone:
        why = (f"expected: group-1 mode '{labels[alone[-1]['mode']]}' drove one robot alone "
               f"while the object was held (peak {peak_force:.0f} N)")
    elif cat == "force limit" and residual > 0.005:
        why = (f"the held object's target left the arms' reach (IK residual up to "
               f"{residual * 1e3:.0f} mm in the last second): the arms pulled it apart "
               f"(peak {peak_force:.0f} N)")
    elif cat == "force limit":
        why = (f"a cooperative mode over-stressed the grasp within reach (IK residual "
               f"<= {residual * 1e3:.1f} mm; peak {peak_force:.0f} N)")
    elif cat == "fall":
        why = f"a base fell under the commanded motion (peak internal force {peak_force:.0f} N)"
    elif cat == "tracking lost":
        why = "a base left the capture volume or was occluded"
    else:
        why = "unexpected"
    return f"{why}; last commands: {cmds}"


def soak_one(preset: str, fidelity: str, sim_seconds: float, episode_seconds: float,
             seed: int, report: Any) -> dict[str, Any]:
    """Run one preset at one fidelity for ``sim_seconds``; ``report(row)`` after each episode.

    The force-limit explanation uses the arm IK's residual over the last second
    (``info['tracking_residual']``): above 5 mm the commanded object pose was out of reach.
    """
    tracker = TrackerConfig(volume=VOLUME)
    env = CoopManipEnv(scene=preset, base_fidelity=fidelity, localisation=tracker)
    labels = [m.label for m in env.modes]
    groups = [m.group for m in env.modes]
    n = len(env.layout.robots)
    rng = np.random.default_rng(seed)
    row: dict[str, Any] = {
        "preset": preset, "fidelity": fidelity, "target_sim_s": sim_seconds,
        "episode_seconds": episode_seconds, "seed": seed, "simulated_s": 0.0, "wall_s": 0.0,
        "steps": 0, "episodes": 0, "truncated": 0, "terminations": dict.fromkeys(CATEGORIES, 0),
        "by_cause": {},
        "explained": [], "exceptions": 0, "exception_examples": [], "nan_observations": 0,
        "nan_examples": [], "refused_steps": 0, "refusals": {}, "slips": 0,
        "max_internal_force_N": 0.0,
        "done": False,
    }
    t_wall = time.perf_counter()
    ep_seed = seed * 100_000
    try:
        while row["simulated_s"] < sim_seconds - 1e-9:
            ep_seed += 1
            obs, _ = env.reset(seed=ep_seed)
            op = RandomOperator(groups, n, rng)
            peak, slips, opened_at = 0.0, [], -math.inf
            recent_residual: list[float] = []
            t0 = env.data.time
            while True:
                a = op.act(env.data.time - t0)
                if not a["grip"].all():
                    opened_at = env.data.time
                try:
                    obs, _, terminated, _, info = env.step(a)
                except Exception as exc:  # the soak's job is to find these: keep going
                    row["exceptions"] += 1
                    if len(row["exception_examples"]) < 5:
                        row["exception_examples"].append({
                            "episode_seed": ep_seed, "t": env.data.time,
                            "command": _describe(op.segment, labels),
                            "error": f"{type(exc).__name__}: {exc}",
                            "traceback": traceback.format_exc(limit=6)})
                    break
                row["steps"] += 1
                row["simulated_s"] += env.control_dt
                if not all(np.all(np.isfinite(np.asarray(v, dtype=float)))
                           for v in obs.values()):
                    row["nan_observations"] += 1
                    if len(row["nan_examples"]) < 5:
                        row["nan_examples"].append({"episode_seed": ep_seed, "t": env.data.time,
                                                    "command": _describe(op.segment, labels)})
                    break
                if info.get("mode_refused"):
                    row["refused_steps"] += 1
                    why = info["mode_refused"].split(";")[0][:70]
                    row["refusals"][why] = row["refusals"].get(why, 0) + 1
                residual = max(info["tracking_residual"].values(), default=0.0)
                recent_residual.append(residual)
                del recent_residual[:-20]
                force = float(info["internal_force"])
                peak = max(peak, force)
                row["max_internal_force_N"] = max(row["max_internal_force_N"], force)
                for ev in info["grasp_events"]:
                    if ev.kind == "slipped":
                        row["slips"] += 1
                        slips.append(f"{ev.robot} slipped: {ev.reason}")
                if terminated:
                    term = info["termination"]
                    cat = _category(term)
                    row["terminations"][cat] += 1
                    alone = any(groups[s["mode"]] == 1 for s in op.history[-2:])
                    key = "force limit, group 1" if cat == "force limit" and alone else cat
                    row["by_cause"][key] = row["by_cause"].get(key, 0) + 1
                    if sum(1 for e in row["explained"] if e["category"] == cat) < 5:
                        row["explained"].append({
                            "category": cat, "termination": term, "episode_seed": ep_seed,
                            "t_in_episode": round(env.data.time - t0, 2),
                            "explanation": _explain(
                                term, op, labels, groups, peak, slips,
                                env.data.time - opened_at, max(recent_residual),
                                [r.name for r, g in zip(env.layout.robots, obs["grasped"])
                                 if g], _pressed_against(env))})
                    break
                if env.data.time - t0 >= episode_seconds - 1e-9:
                    row["truncated"] += 1
                    break
                if row["simulated_s"] >= sim_seconds - 1e-9:
                    break
            row["episodes"] += 1
            row["wall_s"] = time.perf_counter() - t_wall
            report(row)
        row["done"] = True
    finally:
        row["wall_s"] = time.perf_counter() - t_wall
        row["rtf"] = row["simulated_s"] / row["wall_s"] if row["wall_s"] > 0 else None
        env.close()
    report(row)
    return row


def _plan(presets: list[str], fidelities: list[str]) -> list[tuple[str, str]]:
    plan = []
    for fid in fidelities:  # every preset at ideal before any at gait
        for p in presets:
            legged = any(r.kind == "legged" for r in scene_preset(p).robots)
            if fid == "gait" and not legged and "ideal" in fidelities:
                continue  # no legged base: gait is the same scene as ideal
            plan.append((p, fid))
    return plan


def print_table(rows: list[dict[str, Any]]) -> None:
    print(f"{'preset':<13}{'fidelity':<9}{'sim h':>7}{'wall h':>8}{'RTF':>6}{'episodes':>9}"
          f"{'falls':>6}{'drops':>6}{'lost':>5}{'force':>6}{'exc':>5}{'NaN':>5}  done")
    for r in rows:
        t = r["terminations"]
        print(f"{r['preset']:<13}{r['fidelity']:<9}{r['simulated_s'] / 3600:>7.2f}"
              f"{r['wall_s'] / 3600:>8.2f}{(r.get('rtf') or 0):>6.1f}{r['episodes']:>9}"
              f"{t['fall']:>6}{t['drop']:>6}{t['tracking lost']:>5}{t['force limit']:>6}"
              f"{r['exceptions']:>5}{r['nan_observations']:>5}  {r['done']}")


def _soak_on_ray(plan: list[tuple[str, str]], args: argparse.Namespace, doc: dict[str, Any],
                 write: Any) -> None:
    """Each (preset, fidelity) run of ``plan`` as a Ray task of one CPU, with the seed it has
    without Ray; each run's row is put in ``doc`` (in plan order) and written as it ends."""
    from coopmanip.distributed import connect

    ray = connect(args.ray or None)
    cap = args.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    task = ray.remote(num_cpus=1)(
        lambda p, f, sim, ep, seed: soak_one(p, f, sim, ep, seed, lambda row: None))
    slots: list[dict[str, Any]] = [{} for _ in plan]
    doc["runs"].extend(slots)
    todo = list(enumerate(plan))
    running: dict[Any, int] = {}
    while todo or running:
        while todo and len(running) < cap:
            i, (preset, fid) = todo.pop(0)
            running[task.remote(preset, fid, args.sim_seconds, args.episode_seconds,
                                args.seed + i)] = i
        done, _ = ray.wait(list(running), num_returns=1)
        i = running.pop(done[0])
        slots[i].update(json.loads(json.dumps(ray.get(done[0]), default=str)))
        write()
        print_table([slots[i]])
        sys.stdout.flush()


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sim-seconds", type=float, default=3600.0)
    ap.add_argument("--episode-seconds", type=float, default=600.0)
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--fidelities", default="ideal,gait")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                    help="run the presets and fidelities on Ray workers at once (extra ray): "
                         "alone, the cluster RAY_ADDRESS names or a local instance; or a "
                         "cluster's address. Each run is the one it would be without Ray; the "
                         "file is written as each run ends")
    ap.add_argument("--workers", type=int, default=None,
                    help="with --ray: at most this many runs at once (default: the CPUs)")
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    out = Path(args.out)
    from run_info import git_head, machine

    doc: dict[str, Any] = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                           "commit": git_head(Path(__file__).resolve().parent),
                           "machine": machine(),
                           "volume": VOLUME, "runs": []}
    if out.is_file():  # keep finished runs of an earlier invocation with other presets
        try:
            old = json.loads(out.read_text())
            doc["runs"] = [r for r in old.get("runs", []) if r.get("done")]
        except (ValueError, OSError):
            pass
    plan = _plan([p.strip() for p in args.presets.split(",")],
                 [f.strip() for f in args.fidelities.split(",")])
    doc["runs"] = [r for r in doc["runs"]
                   if (r["preset"], r["fidelity"]) not in plan]

    def write() -> None:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(doc, indent=2, allow_nan=False, default=str) + "\n")
        os.replace(tmp, out)

    if args.ray is not None:
        _soak_on_ray(plan, args, doc, write)
        print_table(doc["runs"])
        print(f"wrote {out}")
        return doc
    for i, (preset, fid) in enumerate(plan):
        current: dict[str, Any] = {}
        doc["runs"].append(current)

        def report(row: dict[str, Any], current: dict[str, Any] = current) -> None:
            current.clear()
            current.update(json.loads(json.dumps(row, default=str)))
            write()

        row = soak_one(preset, fid, args.sim_seconds, args.episode_seconds, args.seed + i,
                       report)
        print_table([row])
        sys.stdout.flush()
    print_table(doc["runs"])
    print(f"wrote {out}")
    return doc


if __name__ == "__main__":
    main()
