"""Legged locomotion: tracking, falls, disturbances and cost of ``LeggedController``.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/locomotion.py`` (prints tables, writes
``benchmarks/results/locomotion.json``; about 5-10 min on one core). ``--quick`` runs a
shortened version (fewer and shorter episodes) for a smoke test.

Targets, for a legged robot carrying its arm (A1 + coop6, Aliengo + vx300s):
- commands within |vx| <= 0.3 m/s, |vy| <= 0.15 m/s, |yaw rate| <= 0.4 rad/s: gait-cycle-averaged
  RMS tracking error <= 0.03 m/s and <= 0.05 rad/s;
- 0 falls in 20 random 30 s episodes (a fall: trunk below half its standing height, or tilted
  over 45 deg);
- walking at 0.2 m/s: a sustained 10 N lateral (20 N for the Aliengo) plus 15 N downward force
  at the end effector, and a 50 N, 0.1 s push on the trunk: no fall;
- a zero twist stands still (drift);
- controller cost per update well under 0.3 ms.

How it is measured:
- Scene: ``build_scene`` with one robot and its paper arm (``start='free'``); the object is moved
  6 m away and the stand's collisions are off, so they are not obstacles. The arm's position
  servos hold its home pose, or follow smooth random joint motions (random episodes).
- Cycle-averaged tracking error: over each whole gait cycle after the command has been constant
  for ``SETTLE`` s, the trunk's displacement expressed in its mid-cycle heading frame divided by
  the period, minus the commanded (vx, vy); and the heading change over the cycle divided by
  the period, minus the commanded yaw rate. RMS over those cycles (linear: of the vector norm).
- Forces at the end effector are applied at the ``tcp`` site through ``xfrc_applied`` (force
  plus the moment of moving it to the body's centre of mass), so the controller's mount
  force/torque reading sees them the way a real sensor would; the trunk push acts at the trunk's
  centre of mass.
- Cost: wall time of ``compute`` per call and of ``mj_step`` per step in the same runs
  (``time.perf_counter``), on one core with ``OPENBLAS_NUM_THREADS=1``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from coopmanip.controllers.estimation import EstimatorConfig, TrunkEstimator
from coopmanip.controllers.locomotion import GaitConfig, LeggedController, gait_config
from coopmanip.geometry import yaw_of_mat
from coopmanip.localisation import TrackerConfig, make_localiser
from coopmanip.models.config import RobotConfig, SceneConfig, scene_preset
from coopmanip.models.robots import base_spec
from coopmanip.models.scene import SceneLayout, build_scene, reset_to_start, scene_layout

OUT = Path(__file__).parent / "results" / "locomotion.json"
ARMS = {"a1": "coop6", "aliengo": "vx300s"}
LATERAL = {"a1": 10.0, "aliengo": 20.0}  # sustained EE force targets [N]
SETTLE = 2.0  # command held this long before its cycles count [s]
TRACK_CMDS = (
    (0.2, 0.0, 0.0), (0.3, 0.0, 0.0), (-0.3, 0.0, 0.0), (0.0, 0.15, 0.0), (0.0, -0.15, 0.0),
    (0.0, 0.0, 0.4), (0.0, 0.0, -0.4), (0.3, 0.15, 0.4), (-0.2, -0.15, -0.4), (0.1, -0.1, 0.2),
)
# beyond the targets' range, at the controller's command clip limits (for information)
LIMIT_CMDS = ((0.4, 0.3, 0.5), (0.4, -0.3, 0.5), (-0.4, 0.3, -0.5), (0.0, 0.3, 0.5))


@dataclass
class World:
    """One legged robot with its arm in a compiled scene, and its controller."""

    base: str
    model: mujoco.MjModel
    data: mujoco.MjData
    layout: SceneLayout
    ctrl: LeggedController
    arm_act: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    arm_home: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tcp: int = -1
    trunk: int = -1
    est: TrunkEstimator | None = None
    loc: object | None = None


#: the estimators a world can run: the free joint, or the Kalman filter on the robot's own
#: sensors with the optical tracker's pose (the env's default) or without it
ESTIMATORS = ("ground-truth", "kalman", "kalman-no-tracker")
#: a capture volume that holds every walk here
VOLUME = ((-30.0, 30.0), (-30.0, 30.0), (0.0, 3.0))


def make_world(base: str, config: GaitConfig | None = None,
               estimator: str = "ground-truth", seed: int = 0) -> World:
    cfg = SceneConfig((RobotConfig("r1", base, ARMS[base]),), start="free")
    model = build_scene(cfg)
    layout = scene_layout(cfg)
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    # the object and its stand are not part of a locomotion test: move / disable them
    oj = model.joint(layout.object_joint)
    data.qpos[oj.qposadr[0] : oj.qposadr[0] + 3] = [-6.0, -6.0, 0.05]
    if layout.stand_body is not None:
        stand = model.body(layout.stand_body).id
        for g in range(model.ngeom):
            if model.geom_bodyid[g] == stand:
                model.geom_contype[g] = model.geom_conaffinity[g] = 0
    mujoco.mj_forward(model, data)
    ctrl = LeggedController(model, "r1/", base_spec(base), config)
    rl = layout.robots[0]
    est = loc = None
    if estimator == "ground-truth":
        ctrl.reset(data)
    else:
        loc = make_localiser(TrackerConfig(volume=VOLUME), model, [rl.base_body], seed)
        loc.reset(data, seed)
        cfg_e = EstimatorConfig(use_tracker=estimator == "kalman")
        est = TrunkEstimator(model, ctrl, cfg_e, loc, rl.base_body)
        ctrl.reset(data, est.reset(data, seed=seed))
    return World(
        base, model, data, layout, ctrl,
        arm_act=np.array([model.actuator(a).id for a in rl.arm_actuators]),
        arm_home=np.array(rl.arm_home),
        tcp=model.site(rl.ee_site).id,
        trunk=model.body(rl.base_body).id,
        est=est, loc=loc,
    )


def ee_force(w: World, force: np.ndarray) -> None:
    """Add a world force [N] acting at the tcp point (xfrc_applied of the tcp's body)."""
    m, d = w.model, w.data
    b = m.site_bodyid[w.tcp]
    d.xfrc_applied[b, :3] += force
    d.xfrc_applied[b, 3:] += np.cross(d.site_xpos[w.tcp] - d.xipos[b], force)


@dataclass
class Episode:
    log: np.ndarray  # (n, 5): t, x, y, yaw, z
    cmd: np.ndarray  # (n, 3) command in force at each step
    fell_at: float | None
    ctrl_s: np.ndarray  # wall time per compute call that updated (not a hold) [s]
    step_s: np.ndarray  # wall time per mj_step [s]
    # per gait update with an estimator: its error against the simulator's state: velocity
    # norm [m/s], height [m], tilt [deg], heading [deg]; and its wall time [s]
    est_err: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    est_s: np.ndarray = field(default_factory=lambda: np.zeros(0))


def simulate(w: World, duration: float, command, arm=None, disturb=None) -> Episode:
    """Run ``duration`` s. ``command(t) -> (vx, vy, wz)``; ``arm(t) -> joint targets`` or None;
    ``disturb(w, t)`` adds forces to ``xfrc_applied``."""
    m, d, c = w.model, w.data, w.ctrl
    n = int(round(duration / m.opt.timestep))
    log = np.zeros((n, 5))
    cmds = np.zeros((n, 3))
    tc = np.full(n, np.nan)
    ts = np.zeros(n)
    fell = None
    lo = m.actuator_ctrlrange[w.arm_act, 0]
    hi = m.actuator_ctrlrange[w.arm_act, 1]
    k = 0
    est_err: list = []
    est_s: list = []
    for k in range(n):
        t = d.time
        cmd = command(t)
        c.set_command(*cmd)
        cmds[k] = c.command
        d.xfrc_applied[:] = 0.0
        if disturb is not None:
            disturb(w, t)
        if arm is not None:
            d.ctrl[w.arm_act] = np.clip(arm(t), lo, hi)
        update = c.due(d.time)  # else compute holds the last torques
        if w.est is None:
            t0 = time.perf_counter()
            c.compute(d)
            t1 = time.perf_counter()
        else:
            w.est.sample(d)
            if update:
                te = time.perf_counter()
                s_, enc = w.est.update(d)
                t0 = time.perf_counter()
                est_s.append(t0 - te)
                c.compute(d, s_, encoders=enc)
                t1 = time.perf_counter()
                w.est.after_update(c)
                est_err.append(_estimate_error(w, s_))
            else:
                t0 = t1 = time.perf_counter()
        mujoco.mj_step(m, d)
        t2 = time.perf_counter()
        if w.loc is not None:
            w.loc.update(d)
        ts[k] = t2 - t1
        if update:
            tc[k] = t1 - t0
        log[k] = (d.time, d.xpos[w.trunk, 0], d.xpos[w.trunk, 1], yaw_of_mat(d.xmat[w.trunk]),
                  d.xpos[w.trunk, 2])
        if c.is_fallen(d):
            fell = float(d.time)
            break
    k += 1
    return Episode(log[:k], cmds[:k], fell, tc[:k][np.isfinite(tc[:k])], ts[:k],
                   np.array(est_err).reshape(-1, 4), np.array(est_s))


def _estimate_error(w: World, s) -> tuple[float, float, float, float]:
    """The estimate ``s`` against the simulator's trunk: velocity error norm [m/s], height
    error [m], tilt error [deg] (the angle between the up axes), heading error [deg]."""
    d, c = w.data, w.ctrl
    qa, va = c._root_q, c._root_v
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, d.qpos[qa + 3 : qa + 7])
    Re = np.empty(9)
    mujoco.mju_quat2Mat(Re, s.quat)
    up = float(np.clip(R[[2, 5, 8]] @ Re[[2, 5, 8]], -1.0, 1.0))
    dyaw = (yaw_of_mat(Re) - yaw_of_mat(R) + math.pi) % (2 * math.pi) - math.pi
    return (float(np.linalg.norm(s.lin_vel - d.qvel[va : va + 3])),
            float(s.pos[2] - d.qpos[qa + 2]), math.degrees(math.acos(up)), math.degrees(dyaw))


def cycle_errors(ep: Episode, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Per gait cycle (whole cycles of constant command, ``SETTLE`` s after it changed): the
    linear velocity error norm [m/s] and the yaw-rate error [rad/s]."""
    log, cmd = ep.log, ep.cmd
    dt = log[1, 0] - log[0, 0]
    n = int(round(period / dt))
    settle = int(round(SETTLE / dt))
    changed = np.flatnonzero(np.any(np.diff(cmd, axis=0) != 0, axis=1)) + 1
    starts = np.concatenate([[0], changed, [len(cmd)]])
    lin, yaw = [], []
    for a, b in zip(starts[:-1], starts[1:]):
        for s in range(a + settle, b - n, n):
            e = s + n
            yw = np.unwrap(log[s : e + 1, 3])
            ym = 0.5 * (yw[0] + yw[-1])
            dx, dy = log[e, 1] - log[s, 1], log[e, 2] - log[s, 2]
            vx = (math.cos(ym) * dx + math.sin(ym) * dy) / period
            vy = (-math.sin(ym) * dx + math.cos(ym) * dy) / period
            wz = (yw[-1] - yw[0]) / period
            lin.append(math.hypot(vx - cmd[s, 0], vy - cmd[s, 1]))
            yaw.append(wz - cmd[s, 2])
    return np.array(lin), np.array(yaw)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def random_arm(rng: np.random.Generator, home: np.ndarray):
    """Smooth random arm motion: each joint home + A sin(2 pi f t + phi)."""
    amp = np.array([0.6, 0.4, 0.4, 0.4, 0.4, 0.6])[: home.size] * rng.uniform(0.3, 1.0, home.size)
    freq = rng.uniform(0.1, 0.4, home.size)
    phase = rng.uniform(0, 2 * math.pi, home.size)
    return lambda t: home + amp * np.sin(2 * math.pi * freq * t + phase)


def random_commands(rng: np.random.Generator, duration: float):
    """Piecewise-constant twists held 2-6 s, within the targets' ranges; 1 in 5 is zero."""
    times, cmds, t = [], [], 0.5
    while t < duration:
        if rng.random() < 0.2:
            c = (0.0, 0.0, 0.0)
        else:
            c = (rng.uniform(-0.3, 0.3), rng.uniform(-0.15, 0.15), rng.uniform(-0.4, 0.4))
        times.append(t)
        cmds.append(c)
        t += rng.uniform(2.0, 6.0)
    times_a = np.array(times)

    def command(t: float) -> tuple[float, float, float]:
        i = int(np.searchsorted(times_a, t, side="right")) - 1
        return cmds[i] if i >= 0 else (0.0, 0.0, 0.0)

    return command


# ----------------------------------------------------------------------------- cases


def stand_case(base: str, seconds: float) -> dict:
    w = make_world(base)
    ep = simulate(w, seconds, lambda t: (0.0, 0.0, 0.0))
    drift = float(np.hypot(*(ep.log[-1, 1:3] - ep.log[0, 1:3])))
    return {"seconds": seconds, "drift_m": drift, "fell": ep.fell_at is not None,
            "stepping_at_end": w.ctrl.walking}


def tracking_case(base: str, seconds: float, cmds=TRACK_CMDS,
                  estimator: str = "ground-truth") -> dict:
    rows = []
    lin_all, yaw_all, errs = [], [], []
    for j, cmd in enumerate(cmds):
        w = make_world(base, estimator=estimator, seed=j)
        ep = simulate(w, seconds, lambda t, c=cmd: c if t >= 0.5 else (0.0, 0.0, 0.0))
        lin, yaw = cycle_errors(ep, w.ctrl.config.period)
        lin, yaw = lin[1:], yaw[1:]  # the cycles of the zero command before 0.5 s drop out
        lin_all.append(lin)
        yaw_all.append(yaw)
        errs.append(ep.est_err)
        rows.append({"cmd": cmd, "lin_rms": rms(lin), "yaw_rms": rms(yaw), "cycles": len(lin),
                     "fell": ep.fell_at is not None})
    out = {"per_command": rows, "lin_rms": rms(np.concatenate(lin_all)),
           "yaw_rms": rms(np.concatenate(yaw_all))}
    if estimator != "ground-truth":
        out["estimate_error"] = estimate_error_stats(np.concatenate(errs))
    return out


def estimate_error_stats(e: np.ndarray) -> dict:
    """RMS and 99th percentile of the estimator's errors (rows of ``_estimate_error``)."""
    out = {}
    for j, name in enumerate(("velocity_m_s", "height_m", "tilt_deg", "heading_deg")):
        col = np.abs(e[:, j])
        out[name] = {"rms": rms(col), "p99": float(np.percentile(col, 99)),
                     "mean": float(np.mean(e[:, j]))}
    return out


def disturbance_case(base: str, seconds: float) -> list[dict]:
    lat = LATERAL[base]
    cases = []
    for sign in (1.0, -1.0):
        cases.append((f"EE {sign * lat:+.0f} N lateral + 15 N down",
                      lambda w, t, s=sign: ee_force(w, np.array([0.0, s * lat, -15.0]))
                      if t >= 2.0 else None))
    cases.append(("EE 15 N down", lambda w, t: ee_force(w, np.array([0.0, 0.0, -15.0]))
                  if t >= 2.0 else None))
    for name, vec in (("+y", (0, 50, 0)), ("-y", (0, -50, 0)), ("+x", (50, 0, 0)),
                      ("-x", (-50, 0, 0))):
        def push(w, t, v=vec):
            if 3.0 <= t < 3.1:
                w.data.xfrc_applied[w.trunk, :3] += v
        cases.append((f"trunk push 50 N 0.1 s {name}", push))

    def both(w, t, s=1.0):
        if t >= 2.0:
            ee_force(w, np.array([0.0, s * lat, -15.0]))
        if 4.0 <= t < 4.1:
            w.data.xfrc_applied[w.trunk, :3] += [0.0, 50.0, 0.0]
        if 6.0 <= t < 6.1:
            w.data.xfrc_applied[w.trunk, :3] += [0.0, -50.0, 0.0]
    cases.append((f"EE {lat:.0f} N lateral + 15 N down, then pushes +-y", both))
    out = []
    for name, fn in cases:
        w = make_world(base)
        ep = simulate(w, seconds, lambda t: (0.2, 0.0, 0.0) if t >= 0.5 else (0.0, 0.0, 0.0),
                      disturb=fn)
        lin, yaw = cycle_errors(ep, w.ctrl.config.period)
        out.append({"case": name, "fell": ep.fell_at is not None, "fell_at": ep.fell_at,
                    "lin_rms_under_disturbance": rms(lin[1:]),
                    "min_height": float(ep.log[:, 4].min())})
    return out


def margin_case(base: str, seconds: float, forces=(5, 10, 15, 20, 25, 30, 35, 40),
                config: GaitConfig | None = None) -> dict:
    """Largest sustained lateral EE force (with 15 N down) survived while walking 0.2 m/s."""
    survived = 0.0
    for f in forces:
        ok = True
        for sign in (1.0, -1.0):
            w = make_world(base, config)
            ep = simulate(w, seconds,
                          lambda t: (0.2, 0.0, 0.0) if t >= 0.5 else (0.0, 0.0, 0.0),
                          disturb=lambda w, t, s=sign, f=f: ee_force(
                              w, np.array([0.0, s * f, -15.0])) if t >= 2.0 else None)
            ok = ok and ep.fell_at is None
        if not ok:
            break
        survived = float(f)
    return {"max_lateral_survived_N": survived, "tried": list(forces)}


def random_case(base: str, episodes: int, seconds: float, seed: int,
                estimator: str = "ground-truth") -> dict:
    rng = np.random.default_rng(seed)
    falls, lin_all, yaw_all, tc, ts, errs, tes = [], [], [], [], [], [], []
    for j in range(episodes):
        w = make_world(base, estimator=estimator, seed=1000 * seed + j)
        ep = simulate(w, seconds, random_commands(rng, seconds),
                      arm=random_arm(rng, w.arm_home))
        falls.append(ep.fell_at)
        lin, yaw = cycle_errors(ep, w.ctrl.config.period)
        lin_all.append(lin)
        yaw_all.append(yaw)
        tc.append(ep.ctrl_s)
        ts.append(ep.step_s)
        errs.append(ep.est_err)
        tes.append(ep.est_s)
    tc_a, ts_a = np.concatenate(tc), np.concatenate(ts)
    extra: dict = {}
    if estimator != "ground-truth":
        te = np.concatenate(tes)
        extra = {"estimate_error": estimate_error_stats(np.concatenate(errs)),
                 "estimator_us_p50": float(np.percentile(te, 50) * 1e6),
                 "estimator_us_p99": float(np.percentile(te, 99) * 1e6)}
    return extra | {
        "episodes": episodes, "seconds": seconds, "falls": sum(f is not None for f in falls),
        "fell_at": [f for f in falls if f is not None],
        "lin_rms": rms(np.concatenate(lin_all)), "yaw_rms": rms(np.concatenate(yaw_all)),
        "ctrl_us_p50": float(np.percentile(tc_a, 50) * 1e6),
        "ctrl_us_p99": float(np.percentile(tc_a, 99) * 1e6),
        "mj_step_us_p50": float(np.percentile(ts_a, 50) * 1e6),
        "ctrl_over_step": float(np.median(tc_a) / np.median(ts_a)),
    }


def pair_case(seconds: float) -> dict:
    """paper-real, grasped: both legged robots hold the bar, stand, walk 0.1 m/s together along
    the bar (world +x; r2 faces -x so its body command is -0.1), stop. Open loop: no formation
    control, so whatever internal force builds up stays."""
    cfg = scene_preset("paper-real")
    model = build_scene(cfg)
    layout = scene_layout(cfg)
    data = mujoco.MjData(model)
    reset_to_start(model, data)
    ctrls = [LeggedController(model, r.prefix, base_spec(rc.base))
             for r, rc in zip(layout.robots, cfg.robots)]
    for c in ctrls:
        c.reset(data)
    n = int(round(seconds / model.opt.timestep))
    tc = ts = 0.0
    fell = None
    wmax = 0.0
    for _ in range(n):
        t = data.time
        v = 0.1 if 2.0 <= t < seconds - 3.0 else 0.0
        ctrls[0].set_command(v, 0.0, 0.0)
        ctrls[1].set_command(-v, 0.0, 0.0)
        t0 = time.perf_counter()
        for c in ctrls:
            c.compute(data)
        t1 = time.perf_counter()
        mujoco.mj_step(model, data)
        t2 = time.perf_counter()
        tc += t1 - t0
        ts += t2 - t1
        wmax = max(wmax, abs(ctrls[0].arm_wrench(data)[0]))
        if any(c.is_fallen(data) for c in ctrls):
            fell = float(data.time)
            break
    return {"seconds": seconds, "fell_at": fell, "max_arm_force_x_r1_N": wmax,
            "ctrl_us_per_step_both": tc / n * 1e6, "mj_step_us": ts / n * 1e6,
            "realtime_factor_gait_only": seconds / (tc + ts),
            "note": "legged controllers + physics only (no IK, tracker, env)"}


def rate_case(base: str, seconds: float) -> dict:
    """The same walk (0.2 m/s, 10/20 N lateral EE force, a push) with the controller updated
    at every physics step, every second and every fourth (200, 100 and 50 Hz at the default
    5 ms step): ``compute`` is called at every physics step and holds the last torques
    between updates. The env runs it at ``LeggedDriver.CONTROL_HZ``."""
    out = {}
    dt = SceneConfig((RobotConfig("r1", base, ARMS[base]),)).timestep
    for every in (1, 2, 4):
        w = make_world(base, replace(gait_config(base), control_dt=dt * every))
        m, d, c = w.model, w.data, w.ctrl
        fell = None
        tc = 0.0
        n = int(round(seconds / m.opt.timestep))
        for _ in range(n):
            t = d.time
            c.set_command(0.2 if t >= 0.5 else 0.0, 0.0, 0.0)
            d.xfrc_applied[:] = 0.0
            if t >= 2.0:
                ee_force(w, np.array([0.0, LATERAL[base], -15.0]))
            if 5.0 <= t < 5.1:
                d.xfrc_applied[w.trunk, :3] += [0.0, -50.0, 0.0]
            t0 = time.perf_counter()
            c.compute(d)
            tc += time.perf_counter() - t0
            mujoco.mj_step(m, d)
            if c.is_fallen(d):
                fell = float(d.time)
                break
        out[f"{round(1.0 / (dt * every))} Hz"] = {"fell_at": fell,
                                                  "ctrl_us_per_physics_step": tc / n * 1e6}
    return out


def estimator_cases(base: str, quick: bool) -> dict:
    """The gait on its estimator (with and without the tracker): stand, tracking, random."""
    n_ep, ep_s = (3, 10.0) if quick else (20, 30.0)
    out = {}
    for est in ESTIMATORS[1:]:
        t0 = time.perf_counter()
        w = make_world(base, estimator=est)
        ep = simulate(w, 5.0 if quick else 10.0, lambda t: (0.0, 0.0, 0.0))
        drift = float(np.hypot(*(ep.log[-1, 1:3] - ep.log[0, 1:3])))
        r = {"stand": {"drift_m": drift, "fell": ep.fell_at is not None},
             "tracking": tracking_case(base, 6.0 if quick else 10.0, estimator=est)}
        if est == "kalman" or not quick:
            r["random"] = random_case(base, n_ep, ep_s, seed=1 if base == "a1" else 2,
                                      estimator=est)
        r["wall_s"] = time.perf_counter() - t0
        out[est] = r
    return out


def main(quick: bool = False, only_estimators: bool = False) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    n_ep, ep_s = (3, 10.0) if quick else (20, 30.0)
    if only_estimators:  # the estimator cases, merged into the last full results
        res = json.loads(OUT.read_text())
        for base in ("a1", "aliengo"):
            res[base]["estimators"] = estimator_cases(base, quick)
        report(res)
        if not quick:
            OUT.write_text(json.dumps(res, indent=2, default=float))
        return res
    res: dict = {"quick": quick}
    for base in ("a1", "aliengo"):
        t0 = time.perf_counter()
        r = {
            "stand": stand_case(base, 5.0 if quick else 10.0),
            "tracking": tracking_case(base, 6.0 if quick else 10.0),
            "tracking_at_limits": tracking_case(base, 6.0 if quick else 10.0, LIMIT_CMDS),
            "disturbances": disturbance_case(base, 6.0 if quick else 10.0),
            "random": random_case(base, n_ep, ep_s, seed=1 if base == "a1" else 2),
        }
        if not quick:
            r["lateral_margin"] = margin_case(base, 6.0)
            # what the arm-wrench compensation is worth: the same search without the foothold
            # shift, and with no compensation at all
            cfg = gait_config(base)
            r["lateral_margin_no_foot_shift"] = margin_case(
                base, 6.0, config=replace(cfg, foot_shift=False))
            r["lateral_margin_no_arm_wrench"] = margin_case(
                base, 6.0, config=replace(cfg, use_arm_wrench=False))
            r["rates"] = rate_case(base, 8.0)
        r["estimators"] = estimator_cases(base, quick)
        r["wall_s"] = time.perf_counter() - t0
        res[base] = r
    res["pair_paper_real"] = pair_case(8.0 if quick else 14.0)
    report(res)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=2, default=float))
    return res


def report(res: dict) -> None:
    print("\nLegged locomotion (targets: lin <= 0.03 m/s, yaw <= 0.05 rad/s RMS; 0 falls)")
    for base in ("a1", "aliengo"):
        r = res[base]
        print(f"\n== {base} + {ARMS[base]}")
        s = r["stand"]
        print(f"stand still {s['seconds']:.0f} s: drift {s['drift_m'] * 100:.3f} cm, "
              f"fell {s['fell']}, stepping at end {s['stepping_at_end']}")
        print(f"{'command (vx, vy, wz)':28s} {'lin RMS':>9s} {'yaw RMS':>9s} {'cycles':>6s}")
        for row in r["tracking"]["per_command"]:
            cmd = "(" + ", ".join(f"{v:+.2f}" for v in row["cmd"]) + ")"
            print(f"{cmd:28s} {row['lin_rms']:9.4f} {row['yaw_rms']:9.4f} {row['cycles']:6d}"
                  + ("  FELL" if row["fell"] else ""))
        tr = r["tracking"]
        print(f"{'all':28s} {tr['lin_rms']:9.4f} {tr['yaw_rms']:9.4f}")
        print("at the command clip limits (beyond the targets' range):")
        for row in r["tracking_at_limits"]["per_command"]:
            cmd = "(" + ", ".join(f"{v:+.2f}" for v in row["cmd"]) + ")"
            print(f"{cmd:28s} {row['lin_rms']:9.4f} {row['yaw_rms']:9.4f} {row['cycles']:6d}"
                  + ("  FELL" if row["fell"] else ""))
        print(f"{'disturbance, walking 0.2 m/s':52s} {'fell':>5s} {'lin RMS':>8s} {'min z':>6s}")
        for row in r["disturbances"]:
            print(f"{row['case']:52s} {str(row['fell']):>5s} "
                  f"{row['lin_rms_under_disturbance']:8.4f} {row['min_height']:6.3f}")
        rr = r["random"]
        print(f"random episodes: {rr['falls']} falls in {rr['episodes']} x {rr['seconds']:.0f} s "
              f"(arm moving); lin RMS {rr['lin_rms']:.4f} m/s, yaw RMS {rr['yaw_rms']:.4f} rad/s")
        print(f"controller per update: p50 {rr['ctrl_us_p50']:.0f} us, "
              f"p99 {rr['ctrl_us_p99']:.0f} us; mj_step p50 {rr['mj_step_us_p50']:.0f} us; "
              f"ratio {rr['ctrl_over_step']:.1f}")
        if "lateral_margin" in r:
            print("largest sustained lateral EE force survived (+15 N down, both signs, 5 N "
                  "steps up to 40 N): "
                  f"{r['lateral_margin']['max_lateral_survived_N']:.0f} N; without the foothold "
                  f"shift {r['lateral_margin_no_foot_shift']['max_lateral_survived_N']:.0f} N; "
                  "without any arm-wrench compensation "
                  f"{r['lateral_margin_no_arm_wrench']['max_lateral_survived_N']:.0f} N")
        if "rates" in r:
            for k, v in r["rates"].items():
                print(f"control at {k}: fell_at {v['fell_at']}, "
                      f"{v['ctrl_us_per_physics_step']:.0f} us controller per physics step")
        for est, e in r.get("estimators", {}).items():
            label = ("Kalman estimator with the tracker (the env's default)" if est == "kalman"
                     else "Kalman estimator without the tracker")
            tr = e["tracking"]
            print(f"{label}: stand drift {e['stand']['drift_m'] * 100:.2f} cm; tracking lin RMS "
                  f"{tr['lin_rms']:.4f} m/s, yaw RMS {tr['yaw_rms']:.4f} rad/s"
                  + ("  FELL" if any(x["fell"] for x in tr["per_command"]) else ""))
            if "random" in e:
                rr = e["random"]
                print(f"  random episodes: {rr['falls']} falls in {rr['episodes']} x "
                      f"{rr['seconds']:.0f} s; lin RMS {rr['lin_rms']:.4f} m/s, yaw RMS "
                      f"{rr['yaw_rms']:.4f} rad/s; estimator p50 {rr['estimator_us_p50']:.0f} us")
                ee = rr["estimate_error"]
            else:
                ee = tr["estimate_error"]
            print(f"  estimate vs the simulator (RMS / p99): velocity "
                  f"{ee['velocity_m_s']['rms']:.4f} / {ee['velocity_m_s']['p99']:.4f} m/s, "
                  f"height {ee['height_m']['rms'] * 100:.2f} / {ee['height_m']['p99'] * 100:.2f}"
                  f" cm, tilt {ee['tilt_deg']['rms']:.2f} / {ee['tilt_deg']['p99']:.2f} deg, "
                  f"heading {ee['heading_deg']['rms']:.2f} / {ee['heading_deg']['p99']:.2f} deg")
    p = res["pair_paper_real"]
    print(f"\npaper-real, both legged robots holding the bar, {p['seconds']:.0f} s: fell_at "
          f"{p['fell_at']}; r1 arm force x up to {p['max_arm_force_x_r1_N']:.1f} N; "
          f"controllers {p['ctrl_us_per_step_both']:.0f} us + mj_step {p['mj_step_us']:.0f} us "
          f"per step: {p['realtime_factor_gait_only']:.1f}x real time ({p['note']})")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter, fewer episodes")
    ap.add_argument("--estimators", action="store_true",
                    help="only the estimator cases, merged into the last full results")
    a = ap.parse_args()
    main(a.quick, a.estimators)
