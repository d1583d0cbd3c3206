"""The tracker of cameras and markers on the paper's runs: how often each body is seen, and how
far its fitted pose is from the simulator's.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/markers.py`` (prints a table, writes
``benchmarks/results/markers.json``; about 3 min). ``--quick``: the first 10 s of each run.

Its cost: ``paper-real`` at ``gait`` with the marker tracker beside the box tracker, the two
stepped in alternating blocks in one process (:func:`cost`), so that the machine's speed, which
drifts, weighs on both alike.

How it is measured: each case runs with ``localisation=MarkerConfig()`` (the paper's 11 cameras
around its 4.5 m x 3 m area at 2.5 m, four markers on each base and on the object, an EE
marker plate on each hand); for each
tracked body, the fraction of the tracker's frames in which three or more of its markers were
triangulated (so that it got a pose), and the distance between that fitted pose and the
simulator's at the frame's own time (position [mm]) and the angle between them [deg], over the
frames it got a pose in (``MarkerTracker.pose_errors``). Cases: ``fig9_sequence``
(``paper-sim``, every mode), ``fig13_following`` (``paper-real`` at ``gait``, the bases walking
in formation) and a Carry episode (``paper-real`` at ``gait``, the scripted operator carrying the
object to its goal, seed 0). The hands are measured by their EE marker plates.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import numpy as np  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "markers.json"


def _track(env, seconds_cap: float | None, step_fn) -> dict:
    """Run ``step_fn(k) -> (terminated, info)`` and return the tracker's figures."""
    u = env.unwrapped if hasattr(env, "unwrapped") else env
    loc = u.localiser
    loc.fit_all()  # the pose errors over every frame, not only those read
    k, end = 0, ""
    t0 = time.perf_counter()
    while True:
        terminated, info = step_fn(k)
        k += 1
        if terminated:
            end = info.get("termination", "")
            break
        if seconds_cap is not None and u.data.time >= seconds_cap:
            break
    return {"termination": end, "simulated_s": float(u.data.time),
            "wall_s": time.perf_counter() - t0, "frames": loc.frames,
            "bodies": loc.pose_errors()}


def replay_case(name: str, cap: float | None) -> dict:
    from coopmanip.experiments.replay import session_of
    from coopmanip.markers import MarkerConfig
    from coopmanip.policies.script import ScriptedOperator, compile_timeline, load_script

    script = load_script(name)
    timeline = compile_timeline(script, script.scene_config())
    env = session_of(script).replace(localisation=MarkerConfig()).make_env()
    op = ScriptedOperator(timeline)
    obs, info = env.reset(seed=script.seed, options={"mode": timeline.initial_mode})
    op.reset(obs, info)
    state = {"obs": obs}

    def step(k: int):
        if k >= len(op):
            return True, {}
        obs, _, term, trunc, info = env.step(op.act(state["obs"]).action)
        state["obs"] = obs
        return term or trunc, info

    out = _track(env, cap, step)
    out.update(case=name, scene=env.cfg.name, fidelity=env.cfg.base_fidelity)
    env.close()
    return out


def carry_case(cap: float | None) -> dict:
    import gymnasium as gym

    import coopmanip  # noqa: F401
    from coopmanip.markers import MarkerConfig
    from coopmanip.policies.baselines import ScriptedCarry

    env = gym.make("coopmanip/Carry-v0", scene="paper-real", localisation=MarkerConfig(),
                   disable_env_checker=True)
    op = ScriptedCarry(env)
    obs, _ = env.reset(seed=0)
    state = {"obs": obs}

    def step(k: int):
        obs, _, term, trunc, info = env.step(op.action(state["obs"]))
        state["obs"] = obs
        return term or trunc, info

    out = _track(env, cap, step)
    out.update(case="carry (scripted)", scene="paper-real", fidelity="gait")
    env.close()
    return out


def _timed(f, spent: list[float], depth: list[int]):  # noqa: ANN001, ANN202
    """``f`` adding its time to ``spent[0]``, unless it is called inside another such."""
    def timed(*args, **kw):  # noqa: ANN002, ANN003, ANN202
        if depth[0]:
            return f(*args, **kw)
        depth[0] += 1
        t = time.perf_counter()
        try:
            return f(*args, **kw)
        finally:
            spent[0] += time.perf_counter() - t
            depth[0] -= 1

    return timed


def cost(blocks: int, steps: int) -> dict:
    """The marker tracker's cost beside the box tracker's: ``paper-real`` at ``gait`` under the
    bench's workload, the two envs stepped in alternating blocks of ``steps`` control steps in
    this one process (so that a drift of the machine's speed affects both alike), a block of
    bare ``mj_step`` on the same model after each pair; the medians of the blocks' real-time
    factors, their ratio, and each tracker's own time per step."""
    from coopmanip.bench import _bare_mj_step, _load, _machine, _workload
    from coopmanip.envs.teleop_env import CoopManipEnv

    kinds = ("optitrack", "optitrack-markers")
    envs, acts, spent = {}, {}, {}
    for kind in kinds:
        env = envs[kind] = CoopManipEnv(scene="paper-real", base_fidelity="gait",
                                        localisation=kind)
        env.reset(seed=0)
        mode, axes_of = _workload(env)
        grip = np.ones(len(env.layout.robots), np.int8)
        acts[kind] = (lambda e=env, m=mode, a=axes_of, g=grip:
                      {"mode": m, "axes": a(e.data.time), "grip": g})
        loc = env.localiser
        spent[kind] = [0.0]
        # the tracker's own work: its updates and deliveries, and the marker tracker's ray casts
        # and fits, which wait for the frames to be delivered and read (each timed once where
        # they nest)
        names = ["update", "_deliver_due"]
        if kind == "optitrack-markers":
            names += ["_evaluate", "_fit"]
        depth = [0]
        for name in names:
            setattr(loc, name, _timed(getattr(loc, name), spent[kind], depth))
        for _ in range(20):  # warm up
            env.step(acts[kind]())
    load = _load()
    rtf: dict[str, list[float]] = {k: [] for k in kinds}
    tracker: dict[str, list[float]] = {k: [] for k in kinds}
    bare: list[float] = []  # bare mj_step on the same model, a block after each pair
    for b in range(blocks):
        for kind in (kinds if b % 2 == 0 else kinds[::-1]):
            env = envs[kind]
            spent[kind][0] = 0.0
            t0 = time.perf_counter()
            for _ in range(steps):
                _, _, term, _, _ = env.step(acts[kind]())
                if term:
                    env.reset(seed=b)
            wall = time.perf_counter() - t0
            rtf[kind].append(steps * env.control_dt / wall)
            tracker[kind].append(spent[kind][0] / steps)
        m = envs[kinds[0]].model
        bare.append(m.opt.timestep / _bare_mj_step(m, envs[kinds[0]].data, 400))
    for env in envs.values():
        env.close()
    med = {k: float(np.median(v)) for k, v in rtf.items()}
    return {"scene": "paper-real", "fidelity": "gait", "blocks": blocks, "steps": steps,
            "machine": _machine(), "load_before": load,
            "rtf": med, "rtf_blocks": rtf, "bare_rtf": float(np.median(bare)),
            "bare_rtf_blocks": bare,
            "tracker_ms_per_step": {k: 1e3 * float(np.median(v)) for k, v in tracker.items()},
            "markers_over_box": med["optitrack-markers"] / med["optitrack"]}


def main(quick: bool = False) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    cap = 10.0 if quick else None
    res = {"quick": quick, "cases": [replay_case("fig9_sequence", cap),
                                     replay_case("fig13_following", cap), carry_case(cap)],
           "cost": cost(2 if quick else 6, 40 if quick else 100)}
    print(table(res))
    if not quick:
        OUT.parent.mkdir(parents=True, exist_ok=True)
        OUT.write_text(json.dumps(res, indent=2) + "\n")
    return res


def table(res: dict) -> str:
    from coopmanip.bench import markers_table

    return markers_table(res)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="the first 10 s of each run")
    main(ap.parse_args().quick)
