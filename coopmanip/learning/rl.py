"""Train and evaluate high-level policies with stable-baselines3 (the ``rl`` extra).

An agent stands in for the human operator: it sees the estimated team state and sends the
same mode-and-axes command (see :mod:`coopmanip.policies.agents`). Two commands::

    coopmanip train --task carry --algo ppo --steps 300000 --n-envs 2 --base-fidelity ideal \
        --out runs/carry_ppo
    coopmanip eval runs/carry_ppo/model.zip --episodes 50 --base-fidelity gait

``coopmanip eval`` also scores the baselines by name: ``scripted`` (the hand-written rule of the
task, :mod:`coopmanip.policies.baselines`), ``random`` and, on Carry, ``linear`` (an untrained
linear rule on the learned policy's own observation and action), with ``--task``.

What ``train`` writes in ``--out``: ``model.zip`` (the final policy), ``best_model.zip`` (the
best periodic evaluation), ``checkpoints/step_<N>.zip``, ``evals/step_<N>.zip`` (the snapshots
the periodic evaluations ran on, in a process of their own while the training went on),
``episodes.csv`` (every training episode: steps, return, length, success), ``evals.json`` (the
periodic evaluations), ``train.json`` (the run's settings and timing) and ``logs/``
(stable-baselines3's logger: ``progress.csv``, and TensorBoard's event files when TensorBoard
is installed; ``coopmanip plot-training OUT`` draws the curves). Model files hold pickles:
never load one from a source you do not trust (:func:`~coopmanip.policies.agents.load_model`
rebuilds the pickled fields instead of unpickling them, and refuses anything that is not a
coopmanip model zip).

Nothing heavy is imported with this module: SB3 and torch load inside :func:`train` and when
a model is evaluated.
"""

from __future__ import annotations

import argparse
import csv
import functools
import importlib.util
import json
import math
import os
import shutil
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from coopmanip import ENV_IDS as _PACKAGE_ENV_IDS
from coopmanip.distributed import add_ray_options, ray_option
from coopmanip.envs.teleop_env import coop_env
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.models.config import BASE_FIDELITIES
from coopmanip.policies.agents import (
    ACTIONS,
    ALGOS,
    DEFAULT_ACTION,
    TASKS,
    AgentOperator,
    Operator,
    PolicySpec,
    PolicyWrapper,
    algo_class,
    check_model_file,
    make_spec,
    read_spec,
    save_model,
)
from coopmanip.validate import positive_int

#: task -> Gymnasium id, for the tasks this module trains or evaluates (from the package's table)
ENV_IDS = {task: env_id for env_id, (task, _) in _PACKAGE_ENV_IDS.items() if task != "teleop"}
#: the tasks ``eval`` scores: every task with a policy spec
#: (:data:`~coopmanip.policies.agents.TASKS`; each has a scripted baseline)
EVAL_TASKS = TASKS
#: the operators ``eval`` scores by name: the task's scripted rule, a random policy, and (Carry
#: only) :class:`~coopmanip.policies.baselines.LinearCarry`, an untrained linear rule on the
#: learned policy's own observation and action
BASELINES = ("scripted", "random", "linear")
VEC_ENVS = ("subproc", "dummy")
#: training episodes are cut at this many control steps (20 s at 20 Hz): long enough for
#: the scripted baseline (< 10 s), short enough that a wandering beginner resets often
TRAIN_EPISODE_STEPS = {"carry": 400, "reorient": 200, "transport": 1200}

#: hyperparameters by algorithm (override with ``train(hyper=...)``)
DEFAULT_HYPER: dict[str, dict[str, Any]] = {
    "ppo": {"n_steps": 512, "batch_size": 128, "n_epochs": 10, "learning_rate": 5e-4,
            "gamma": 0.99, "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0,
            "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -0.5}},
    "sac": {"learning_starts": 2000, "buffer_size": 300_000, "batch_size": 256,
            "learning_rate": 3e-4, "gamma": 0.99, "tau": 0.005, "train_freq": 1,
            "gradient_steps": 1, "policy_kwargs": {"net_arch": [128, 128]}},
}


def make_env(task: str, base_fidelity: str = "ideal", max_episode_steps: int | None = None,
             render_mode: str | None = None, scene: Any = "paper-real") -> gym.Env:
    """The task's registered env (``coopmanip/Carry-v0`` or ``coopmanip/Reorient-v0``).

    Args:
        task: ``'carry'`` or ``'reorient'``.
        base_fidelity: ``'ideal'`` or ``'gait'``.
        max_episode_steps: truncation [control steps] (default: the id's, 1200 / 400).
        render_mode: ``None`` or ``'rgb_array'``.
        scene: the team (a preset's name, a scene file or a ``SceneConfig``).
    """
    from coopmanip.envs.session import Session

    if task not in ENV_IDS:
        raise UnknownNameError("task", task, EVAL_TASKS)
    if base_fidelity not in BASE_FIDELITIES:
        raise UnknownNameError("base_fidelity", base_fidelity, BASE_FIDELITIES)
    return Session(scene=scene, task=task, base_fidelity=base_fidelity,
                   max_episode_steps=max_episode_steps,
                   render_mode=render_mode).make_env(wrap=True)


# ---------------------------------------------------------------------------------- evaluation


@dataclass(frozen=True)
class EpisodeRecord:
    """One evaluation episode.

    Attributes:
        seed: the reset seed (the same seeds give every operator the same goals).
        success: the task's success test held at the end.
        steps: control steps taken; time_s: the same in seconds [s].
        ret: the summed reward.
        peak_force: the largest internal force between the hands [N].
        termination: the env's reason (``''``: success or time limit).
        modes: control steps per phase and mode: ``{phase: {mode label: steps}}``, the phase
            being ``info['phase']`` at the step (``'all'`` for a task without phases) and the
            mode the one the team ran in after the step.
    """

    seed: int
    success: bool
    steps: int
    time_s: float
    ret: float
    peak_force: float
    termination: str
    modes: dict[str, dict[str, int]] = field(default_factory=dict)

    @property
    def fell(self) -> bool:
        return self.termination.startswith("fall")


@dataclass(frozen=True)
class EvalResult:
    """Episodes of one operator on one task and base fidelity, and their summary.

    Attributes:
        operator: a name (``'scripted'``, ``'random'``, a model path).
        task, base_fidelity: where it ran.
        episodes: the records.
    """

    operator: str
    task: str
    base_fidelity: str
    episodes: tuple[EpisodeRecord, ...] = field(default_factory=tuple)

    @property
    def success_rate(self) -> float:
        return sum(e.success for e in self.episodes) / max(1, len(self.episodes))

    @property
    def time_to_goal(self) -> tuple[float, float]:
        """Mean and standard deviation of the successful episodes' durations [s] (nan: none)."""
        t = [e.time_s for e in self.episodes if e.success]
        if not t:
            return math.nan, math.nan
        return statistics.fmean(t), (statistics.stdev(t) if len(t) > 1 else 0.0)

    @property
    def peak_force(self) -> tuple[float, float]:
        """Mean over episodes of the peak internal force, and the largest peak [N]."""
        f = [e.peak_force for e in self.episodes]
        return (statistics.fmean(f), max(f)) if f else (math.nan, math.nan)

    @property
    def falls(self) -> int:
        return sum(e.fell for e in self.episodes)

    @property
    def drops(self) -> int:
        return sum(e.termination.startswith("drop") for e in self.episodes)

    def mode_histogram(self) -> dict[str, dict[str, int]]:
        """Control steps per phase and mode, summed over the episodes."""
        out: dict[str, dict[str, int]] = {}
        for e in self.episodes:
            for phase, per in e.modes.items():
                acc = out.setdefault(phase, {})
                for label, k in per.items():
                    acc[label] = acc.get(label, 0) + int(k)
        return out

    def terminations(self) -> dict[str, int]:
        """Episodes by how they ended: success, time limit, or the termination's kind."""
        out: dict[str, int] = {}
        for e in self.episodes:
            key = ("success" if e.success else
                   e.termination.split(":")[0] if e.termination else "time limit")
            out[key] = out.get(key, 0) + 1
        return out

    def summary(self) -> dict[str, Any]:
        ttg, ttg_sd = self.time_to_goal
        pf, pf_max = self.peak_force
        return {"operator": self.operator, "task": self.task,
                "base_fidelity": self.base_fidelity, "episodes": len(self.episodes),
                "success_rate": self.success_rate, "time_to_goal_s": ttg,
                "time_to_goal_sd_s": ttg_sd, "peak_force_mean_N": pf, "peak_force_max_N": pf_max,
                "falls": self.falls, "drops": self.drops, "outcomes": self.terminations(),
                "modes": self.mode_histogram()}

    def to_dict(self) -> dict[str, Any]:
        """The summary and the records, as strict JSON allows (no success: time ``None``)."""
        return json_safe({**self.summary(), "records": [asdict(e) for e in self.episodes]})


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None`` (strict JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def _seconds(t: float) -> str:
    """A time to goal for people: ``'7.0 s'``, or ``'- (no success)'`` when none succeeded."""
    return "- (no success)" if math.isnan(t) else f"{t:.1f} s"


def summary_cells(s: dict[str, Any]) -> tuple[str, str]:
    """The time-to-goal cell (mean ± sd [s], ``-`` without a success) and the outcomes cell
    (``kind count`` by kind) of a summary's table row (:meth:`EvalResult.summary`)."""
    ttg = ("-" if math.isnan(s["time_to_goal_s"])
           else f"{s['time_to_goal_s']:.1f} ± {s['time_to_goal_sd_s']:.1f}")
    return ttg, ", ".join(f"{k} {v}" for k, v in sorted(s["outcomes"].items()))


def format_table(results: list[EvalResult]) -> str:
    """A Markdown table of evaluation summaries."""
    head = ("| operator | task | base | episodes | success | time to goal [s] | "
            "peak internal force mean / max [N] | falls | outcomes |")
    rows = [head, "|" + "---|" * 9]
    for r in results:
        s = r.summary()
        ttg, outcomes = summary_cells(s)
        rows.append(f"| {r.operator} | {r.task} | {r.base_fidelity} | {s['episodes']} | "
                    f"{100 * s['success_rate']:.0f}% | {ttg} | {s['peak_force_mean_N']:.0f} / "
                    f"{s['peak_force_max_N']:.0f} | {s['falls']} | {outcomes} |")
    return "\n".join(rows)


def run_episodes(env: gym.Env, operator: Operator, episodes: int, seed: int = 0,
                 name: str = "operator", video: str | Path | None = None,
                 progress: Callable[[EpisodeRecord], None] | None = None) -> EvalResult:
    """Run ``operator`` on ``env`` for ``episodes`` episodes (reset seeds ``seed + i``).

    Args:
        env: a coopmanip task env (unwrapped Dict spaces; a TimeLimit is fine).
        operator: an :class:`~coopmanip.policies.operator.Operator` (``reset(obs, info)``,
            ``act(obs) -> Command``).
        video: an ``.mp4`` path: the first episode is rendered into it (``env`` must have
            ``render_mode='rgb_array'``).
        progress: called with each finished episode's record.
    """
    if episodes < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes!r}")
    base = coop_env(env)
    dt = float(base.control_dt)
    records = []
    frames: list[np.ndarray] = []
    from coopmanip.distributed import reseed

    for i in range(episodes):
        obs, info = env.reset(seed=int(seed) + i)
        reseed(operator, int(seed) + i)
        operator.reset(obs, info)
        record_video = video is not None and i == 0
        if record_video:
            frames.append(np.asarray(env.render()))
        ret, peak, steps = 0.0, 0.0, 0
        modes: dict[str, dict[str, int]] = {}
        while True:
            phase = str(info.get("phase", "all"))
            obs, r, term, trunc, info = env.step(operator.act(obs).action)
            label = str(info.get("mode_label", ""))
            per = modes.setdefault(phase, {})
            per[label] = per.get(label, 0) + 1
            ret += float(r)
            steps += 1
            peak = max(peak, float(info.get("internal_force", 0.0)))
            if record_video:
                frames.append(np.asarray(env.render()))
            if term or trunc:
                break
        rec = EpisodeRecord(seed=int(seed) + i, success=bool(info.get("is_success", False)),
                            steps=steps, time_s=steps * dt, ret=ret, peak_force=peak,
                            termination=str(info.get("termination", "")), modes=modes)
        records.append(rec)
        if progress is not None:
            progress(rec)
    if video is not None:
        from coopmanip.envs.video import write_mp4

        write_mp4(frames, video, fps=1.0 / dt)
    return EvalResult(name, base.task.name, base.cfg.base_fidelity, tuple(records))


def make_operator(which: str | Path, env: gym.Env, seed: int = 0,
                  deterministic: bool = True) -> Operator:
    """``'scripted'``, ``'random'``, ``'linear'`` (Carry) or a model zip path -> an operator
    for ``env``."""
    from coopmanip.policies.baselines import LinearCarry, RandomOperator, scripted_operator

    if str(which) == "scripted":
        return scripted_operator(env)
    if str(which) == "linear":
        return LinearCarry(env)
    if str(which) == "random":
        return RandomOperator(env, seed=seed)
    from coopmanip.learning import bc, rllib

    if bc.is_bc_model(which):
        return bc.BCOperator(which, env)
    if rllib.is_rllib_model(which):
        return rllib.RLlibOperator(which, env)
    return AgentOperator(which, env, deterministic=deterministic)


def evaluate(model: str | Path, task: str | None = None, episodes: int = 50,
             base_fidelity: str | None = None, seed: int = 0, video: str | Path | None = None,
             max_episode_steps: int | None = None, deterministic: bool = True,
             progress: bool = False, ray: bool | str = False,
             workers: int | None = None, scene: Any = None) -> EvalResult:
    """Evaluate a model zip, or a baseline by name, on its task.

    Args:
        model: a model zip written by :func:`train`, or a baseline of :data:`BASELINES`
            (``'scripted'``, ``'random'``, ``'linear'``: Carry only).
        task: the task (required for a baseline; a model's must match its own).
        episodes: how many episodes (reset seeds ``seed .. seed + episodes - 1``).
        base_fidelity: ``'ideal'`` or ``'gait'`` (default: a model's training fidelity, else
            ``'ideal'``); evaluating on another than the training one is sim-to-sim transfer.
        video: an ``.mp4`` path for the first episode.
        max_episode_steps: truncation (default: the task id's, 1200 for carry, 400 reorient).
        deterministic: the policy's mean action (default) or samples.
        progress: print one line per episode.
        ray: spread the episodes over Ray workers (:mod:`coopmanip.distributed`): ``True``
            (the cluster ``RAY_ADDRESS`` names, else a local instance) or a cluster address;
            the results are those of a run without Ray.
        workers: Ray workers (default: the cluster's CPUs).
        scene: the team the episodes run on (a preset's name, a scene file or a
            ``SceneConfig``; default: a trained model's own team, ``'paper-real'`` for a
            baseline or a BC model). A baseline drives any team; a trained model, a team whose
            observations and actions have the shapes of those it was trained on.

    Raises:
        ConfigError: not a model zip (see
            :func:`~coopmanip.policies.agents.check_model_file`), a task mismatch, a team the
            model cannot drive, bad values.
    """
    from coopmanip.learning import bc, rllib

    name = str(model)
    trained_on: PolicySpec | None = None  # a trained model's spec (its team)
    if name in BASELINES:
        if task is None:
            raise ConfigError(f"evaluating the {name!r} baseline needs a task; valid tasks: "
                              f"{', '.join(EVAL_TASKS)}")
        fid = base_fidelity or "ideal"
    elif bc.is_bc_model(model):
        bspec = bc.load_bc(model)[1]
        if task is not None and task != bspec.task:
            raise ConfigError(f"model {name!r} was trained on task {bspec.task!r}, not {task!r}")
        task = bspec.task
        fid = base_fidelity or "ideal"
        name = "bc"
    elif rllib.is_rllib_model(model):
        rspec = rllib.RLlibPolicy(model).spec
        if task is not None and task != rspec.task:
            raise ConfigError(f"model {name!r} was trained on task {rspec.task!r}, not {task!r}")
        task = rspec.task
        fid = base_fidelity or rspec.base_fidelity
        trained_on = rspec
    else:
        spec = read_spec(check_model_file(model))
        if task is not None and task != spec.task:
            raise ConfigError(f"model {name!r} was trained on task {spec.task!r}, not {task!r}")
        task = spec.task
        fid = base_fidelity or spec.base_fidelity
        trained_on = spec
    if task not in EVAL_TASKS:
        raise UnknownNameError("task", task, EVAL_TASKS)
    from coopmanip.models.config import scene_reference

    team: Any
    if scene is None:
        team = trained_team(trained_on) if trained_on is not None else "paper-real"
    else:
        team = scene_reference(scene)
        if name not in BASELINES:
            _check_model_team(name, task, fid, team,
                              "paper-real" if trained_on is None else trained_team(trained_on))

    def show(rec: EpisodeRecord) -> None:
        print(f"  episode seed {rec.seed}: {'success' if rec.success else 'fail'} in "
              f"{rec.time_s:.1f} s, peak force {rec.peak_force:.0f} N"
              f"{', ' + rec.termination if rec.termination else ''}", flush=True)

    if ray is not False:
        from coopmanip.distributed import pack_operator, run_episodes_on_ray

        if video is not None:
            raise ConfigError("video renders the first episode in this process: evaluate "
                              "without ray to record it")
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ConfigError(f"episodes must be an integer >= 1, got {episodes!r}")
        job = {"kind": "eval", "task": task, "base_fidelity": fid, "scene": team,
               "max_episode_steps": max_episode_steps, "operator": pack_operator(model),
               "seed": int(seed), "deterministic": bool(deterministic)}
        recs = run_episodes_on_ray(job, [int(seed) + i for i in range(episodes)], workers,
                                   address=None if ray is True else str(ray),
                                   progress=(lambda _k, r: show(r)) if progress else None)
        return EvalResult(name, task, fid, tuple(recs))
    env = make_env(task, fid, max_episode_steps,
                   render_mode="rgb_array" if video is not None else None, scene=team)
    try:
        op = make_operator(model, env, seed=seed, deterministic=deterministic)
        return run_episodes(env, op, episodes, seed=seed, name=name, video=video,
                            progress=show if progress else None)
    finally:
        env.close()


def _check_model_team(name: str, task: str, fidelity: str, scene: Any,
                      trained_on: Any = "paper-real") -> None:
    """Refuse a team whose observation or action spaces are not those of the training team
    ``trained_on`` (a trained model's input and output have those shapes)."""
    ours, theirs = make_env(task, fidelity, scene=trained_on), make_env(task, fidelity,
                                                                        scene=scene)
    try:
        for what in ("observation_space", "action_space"):
            a, b = getattr(ours, what), getattr(theirs, what)
            if gym.spaces.flatdim(a) != gym.spaces.flatdim(b):
                label = getattr(scene, "name", scene)
                raise ConfigError(
                    f"model {name!r} was trained on {scene_label(trained_on)}, whose {what} holds "
                    f"{gym.spaces.flatdim(a)} numbers; scene {label!r} gives "
                    f"{gym.spaces.flatdim(b)}: a trained model drives a team of the same "
                    "shape (the baselines scripted, random and linear drive any team)")
    finally:
        ours.close()
        theirs.close()


# ---------------------------------------------------------------------------------- training


@dataclass(frozen=True)
class TrainResult:
    """What a training run left behind.

    Attributes:
        out: the run's folder; model: the final model zip; best_model: the best periodic
            evaluation's zip (``None`` without evaluations).
        timesteps: env steps trained; wall_s: wall time [s].
        evals: the periodic evaluations (``timesteps``, ``success_rate``, ...).
        stopped_early: the time budget ended the run before ``steps``.
    """

    out: Path
    model: Path
    best_model: Path | None
    timesteps: int
    wall_s: float
    evals: tuple[dict[str, Any], ...]
    stopped_early: bool


def _train_env(task: str, base_fidelity: str, spec_json: str, max_steps: int,
               scene: Any = "paper-real") -> gym.Env:
    # module level so that SubprocVecEnv can pickle it to its workers
    env = make_env(task, base_fidelity, max_steps, scene=scene)
    return PolicyWrapper(env, PolicySpec.from_json(spec_json))


def scene_label(team: Any) -> str:
    """What a model's spec stores of the team it was trained on: a preset's name, a scene
    file's absolute path (:func:`~coopmanip.models.config.scene_reference`), or a
    :class:`~coopmanip.models.config.SceneConfig`'s name."""
    return team if isinstance(team, str) else str(team.name)


def trained_team(spec: PolicySpec) -> str:
    """The team a model was trained on, as :func:`make_env` takes it (``spec.scene``).

    Raises:
        ConfigError: the model was trained on a scene file that is not there (any more), or
            on a team built in Python (whose name is all its spec keeps).
    """
    from coopmanip.models.config import PRESETS, SCENE_FILE_SUFFIXES

    label = spec.scene
    if label.lower().endswith(SCENE_FILE_SUFFIXES):
        if not Path(label).is_file():
            raise ConfigError(f"the model was trained on the scene file {label!r}, which is not "
                              "there: pass the team (--scene / scene=) to evaluate it on")
        return label
    if label not in PRESETS:
        raise ConfigError(f"the model was trained on the team {label!r}, built in Python: pass "
                          "it (scene=) to evaluate the model on it")
    return label


def limit_threads() -> None:
    """One thread per process for torch and BLAS: with one env worker per core (the default
    2 on 2 cores), a threaded BLAS or torch only oversubscribes the cores (DESIGN.md, style 10)."""
    import torch

    torch.set_num_threads(1)
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl comes with scipy
        pass


#: the periodic-evaluation process's env, kept between evaluations: (key, env)
_EVAL_ENV: dict[str, gym.Env] = {}


def _eval_snapshot(path: str, task: str, base_fidelity: str, ep_steps: int, episodes: int,
                   seed: int, scene: Any = "paper-real") -> dict[str, Any]:
    """Evaluate a saved policy (in the evaluation process: module level, for pickling); its
    env is made once and kept."""
    key = f"{task}/{base_fidelity}/{ep_steps}/{scene_label(scene)}"
    env = _EVAL_ENV.get(key)
    if env is None:
        limit_threads()
        env = _EVAL_ENV[key] = make_env(task, base_fidelity, ep_steps, scene=scene)
    op = AgentOperator(path, env)
    return run_episodes(env, op, episodes, seed=seed).summary()


#: the periodic-evaluation process's CPU priority (``os.nice`` increment): the lowest, so that
#: on a machine whose cores the env workers fill it runs in their idle time (while the learner
#: computes the actions and updates the policy) instead of taking the cores from them
EVAL_NICE = 19


def _background_priority() -> None:
    """Lower this process's CPU priority to :data:`EVAL_NICE` (where the platform allows)."""
    try:
        os.nice(EVAL_NICE)
    except (AttributeError, OSError):  # pragma: no cover - no nice (Windows), or refused
        pass


class _Evaluator:
    """Periodic evaluations of snapshots of the policy: in a process of their own, while the
    training goes on (``background``), or here, the training waiting."""

    def __init__(self, task: str, base_fidelity: str, ep_steps: int, episodes: int, seed: int,
                 background: bool, scene: Any = "paper-real") -> None:
        self.args = (task, base_fidelity, ep_steps, episodes, seed, scene)
        self.pool = None
        if background:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=_background_priority)

    def submit(self, path: Path) -> Any:
        """The evaluation of the snapshot at ``path``, as a future (already done here)."""
        if self.pool is None:
            from concurrent.futures import Future

            done: Future = Future()
            done.set_result(_eval_snapshot(str(path), *self.args))
            return done
        return self.pool.submit(_eval_snapshot, str(path), *self.args)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)


def _callback(spec: PolicySpec, out: Path, evaluator: _Evaluator, eval_every: int,
              checkpoint_every: int, deadline: float | None, log: bool) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class Periodic(BaseCallback):
        """Training episodes to CSV; periodic evaluation, checkpoints and the time budget."""

        def __init__(self) -> None:
            super().__init__()
            self.evals: list[dict[str, Any]] = []
            self.best = -1.0
            self.best_path: Path | None = None
            self.stopped_early = False
            self._next_eval = eval_every
            self._next_ckpt = checkpoint_every
            self._csv = (out / "episodes.csv").open("w", newline="")
            self._writer = csv.writer(self._csv)
            self._writer.writerow(["timesteps", "return", "length", "success", "termination",
                                   "wall_s"])
            self._t0 = time.monotonic()
            # evaluations submitted and not yet taken in: (timesteps, wall_s, snapshot, job)
            self._pending: list[tuple[int, float, Path, Any]] = []

        def run_eval(self) -> None:
            """Evaluate a snapshot of the policy now (in the background if the evaluator is)."""
            n = int(self.num_timesteps)
            snap = save_model(self.model, spec, out / "evals" / f"step_{n}.zip")
            self._pending.append((n, round(time.monotonic() - self._t0, 1), snap,
                                  evaluator.submit(snap)))
            self.collect()

        def collect(self, wait: bool = False) -> None:
            """Take in the evaluations that have finished, in the order they were made."""
            while self._pending and (wait or self._pending[0][3].done()):
                n, wall, snap, job = self._pending.pop(0)
                s = job.result()
                s.update(timesteps=n, wall_s=wall,
                         done_wall_s=round(time.monotonic() - self._t0, 1))
                self.evals.append(s)
                (out / "evals.json").write_text(json.dumps(json_safe(self.evals), indent=1,
                                                                  allow_nan=False))
                self.logger.record("eval/success_rate", s["success_rate"])
                self.logger.record("eval/peak_force_N", s["peak_force_mean_N"])
                if s["success_rate"] > self.best:
                    self.best = s["success_rate"]
                    self.best_path = out / "best_model.zip"
                    shutil.copyfile(snap, self.best_path)
                if log:
                    print(f"[eval] {n} steps: success {100 * s['success_rate']:.0f}%, time to "
                          f"goal {_seconds(s['time_to_goal_s'])}, {wall / 60:.1f} min",
                          flush=True)

        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"]):
                ep = info.get("episode")
                if done and ep is not None:
                    self._writer.writerow([self.num_timesteps, round(float(ep["r"]), 4),
                                           int(ep["l"]), int(bool(info.get("is_success"))),
                                           info.get("termination", ""),
                                           round(time.monotonic() - self._t0, 1)])
                    self._csv.flush()  # a run cut short still leaves its curve
            if self._pending:
                self.collect()
            if eval_every and self.num_timesteps >= self._next_eval:
                self._next_eval += eval_every
                self.run_eval()
            if checkpoint_every and self.num_timesteps >= self._next_ckpt:
                self._next_ckpt += checkpoint_every
                save_model(self.model, spec, out / "checkpoints" / f"step_{self.num_timesteps}")
            if deadline is not None and time.monotonic() > deadline:
                self.stopped_early = True
                return False
            return True

        def _on_training_end(self) -> None:
            self._csv.close()

    return Periodic()


def train(task: str, algo: str = "ppo", steps: int = 100_000, n_envs: int = 2,
          base_fidelity: str = "ideal", out: str | Path = "runs/rl", seed: int = 0,
          action: str | None = None, eval_every: int = 25_000, eval_episodes: int = 10,
          checkpoint_every: int | None = None, max_minutes: float | None = None,
          episode_steps: int | None = None, vec_env: str = "subproc",
          hyper: dict[str, Any] | None = None, progress: bool = True,
          eval_background: bool = True, scene: Any = None) -> TrainResult:
    """Train a policy on a task with stable-baselines3.

    Args:
        task: ``'carry'`` or ``'reorient'``.
        algo: ``'ppo'`` or ``'sac'``.
        steps: env steps to train for (all envs together), rounded up to whole collections
            (a PPO rollout of ``n_steps`` per env, shortened for a short run; one step per env
            for SAC), with a printed note when rounded; ``TrainResult.timesteps`` is the count.
        n_envs: parallel envs.
        base_fidelity: ``'ideal'`` (fast) or ``'gait'``.
        out: the run's folder (see the module docstring for what it holds).
        seed: seeds the envs and the learner.
        action: the policy's action (:data:`~coopmanip.policies.agents.ACTIONS`; default the
            task's).
        eval_every: evaluate the deterministic policy every this many steps (0: never), on
            ``eval_episodes`` episodes with fixed seeds: a snapshot of the policy
            (``evals/step_<N>.zip``) is evaluated in a process of its own while the training
            goes on, and taken in when done (``eval_background=False``: here, the training
            waiting). The last one is waited for at the end.
        checkpoint_every: save a checkpoint every this many steps (default: ``eval_every``).
        max_minutes: stop when this much wall time has passed (the model is still saved).
        episode_steps: training and periodic-evaluation episodes are cut here (default
            :data:`TRAIN_EPISODE_STEPS`).
        vec_env: ``'subproc'`` (one process per env) or ``'dummy'`` (all in this process).
        hyper: overrides of the algorithm's keyword arguments (:data:`DEFAULT_HYPER`).
        progress: show a progress bar (tqdm + rich).
        eval_background: run the periodic evaluations in a process of their own (default).
        scene: the team to train on: a preset's name, a scene file or a ``SceneConfig``
            (default ``'paper-real'``). The model's spec keeps it (a scene file as its
            absolute path), and :func:`evaluate` runs the model on it unless told otherwise.

    Raises:
        ConfigError: a bad value (the message names it), or the ``rl`` extra is missing.
    """
    if task not in TASKS:
        raise UnknownNameError("task", task, TASKS)
    if algo not in ALGOS:
        raise UnknownNameError("algo", algo, ALGOS)
    if base_fidelity not in BASE_FIDELITIES:
        raise UnknownNameError("base_fidelity", base_fidelity, BASE_FIDELITIES)
    if action is not None and action not in ACTIONS:
        raise UnknownNameError("action", action, ACTIONS)
    if vec_env not in VEC_ENVS:
        raise UnknownNameError("vec_env", vec_env, VEC_ENVS)
    for name, v, lo in (("steps", steps, 1), ("n_envs", n_envs, 1), ("eval_every", eval_every, 0),
                        ("eval_episodes", eval_episodes, 1)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ConfigError(f"{name} must be an integer >= {lo}, got {v!r}")
    if max_minutes is not None and not max_minutes > 0:
        raise ConfigError(f"max_minutes must be > 0, got {max_minutes!r}")
    from coopmanip.models.config import scene_reference

    team = scene_reference("paper-real" if scene is None else scene)
    cls = algo_class(algo)  # raises ConfigError without the rl extra
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    limit_threads()
    t0 = time.monotonic()
    deadline = t0 + 60.0 * max_minutes if max_minutes is not None else None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("best_model.zip", "evals.json"):  # a previous run's, which would mislead
        (out / stale).unlink(missing_ok=True)
    ep_steps = int(episode_steps or TRAIN_EPISODE_STEPS[task])
    kw = json.loads(json.dumps(DEFAULT_HYPER[algo]))  # a deep copy
    for k, v in (hyper or {}).items():
        if k == "policy_kwargs":
            kw["policy_kwargs"].update(v)
        else:
            kw[k] = v
    if algo == "ppo":
        # PPO learns in whole rollouts (n_steps per env): a short run gets one rollout of at
        # most ceil(steps / n_envs) per env, and an update needs two samples
        per_env = -(-steps // n_envs)
        kw["n_steps"] = max(2 if n_envs == 1 else 1, min(int(kw["n_steps"]), per_env))
        kw["batch_size"] = max(2, min(int(kw["batch_size"]), kw["n_steps"] * n_envs))
        unit = kw["n_steps"] * n_envs
    else:
        unit = n_envs  # every env steps once per collection
    # stable-baselines3 only stops between whole collections: ask for what it will run, so the
    # progress bar and the result agree with what was trained
    total = -(-steps // unit) * unit
    if total != steps:
        print(f"training {total} steps, not {steps}: {algo} collects whole batches of {unit} "
              f"steps ({unit // n_envs} per env x {n_envs} envs)")
    net = tuple(int(h) for h in kw["policy_kwargs"].get("net_arch", (64, 64)))

    probe = make_env(task, base_fidelity, ep_steps, scene=team)
    spec = make_spec(probe, task, action, algo=algo, base_fidelity=base_fidelity, net_arch=net,
                     scene=scene_label(team))
    probe.close()
    factory = functools.partial(_train_env, task, base_fidelity, spec.to_json(), ep_steps,
                                team)
    vec_cls = SubprocVecEnv if vec_env == "subproc" and n_envs > 1 else DummyVecEnv
    venv = make_vec_env(factory, n_envs=n_envs, seed=seed, vec_env_cls=vec_cls)
    evaluator = _Evaluator(task, base_fidelity, ep_steps, eval_episodes, 10_000,
                           background=eval_background and bool(eval_every), scene=team)
    tb = str(out / "logs") if importlib.util.find_spec("tensorboard") is not None else None
    if progress and (importlib.util.find_spec("tqdm") is None
                     or importlib.util.find_spec("rich") is None):
        print("no progress bar: it needs tqdm and rich (pip install 'coopmanip[rl]')")
        progress = False
    settings = {"task": task, "algo": algo, "scene": spec.scene, "steps": steps,
                "steps_run": total, "n_envs": n_envs,
                "base_fidelity": base_fidelity, "seed": seed, "action": spec.action,
                "mode": spec.mode, "episode_steps": ep_steps, "eval_every": eval_every,
                "eval_episodes": eval_episodes, "max_minutes": max_minutes,
                "vec_env": vec_cls.__name__, "hyper": kw, "tensorboard": tb is not None}
    (out / "train.json").write_text(json.dumps({"settings": settings}, indent=1))
    cb = _callback(spec, out, evaluator, eval_every,
                   checkpoint_every if checkpoint_every is not None else eval_every, deadline,
                   log=progress)
    try:
        model = cls("MlpPolicy", venv, seed=seed, verbose=0, device="cpu", **kw)
        # stable-baselines3's own logger: logs/progress.csv, and TensorBoard's event files in
        # logs/ when TensorBoard is installed
        from stable_baselines3.common.logger import configure

        model.set_logger(configure(str(out / "logs"), ["csv"] + (["tensorboard"] if tb else [])))
        model.learn(total_timesteps=total, callback=cb, progress_bar=progress,
                    tb_log_name=f"{task}_{algo}")
        learn_wall = time.monotonic() - t0
        final = save_model(model, spec, out / "model.zip")
        evaluated = {e["timesteps"] for e in cb.evals} | {p[0] for p in cb._pending}
        if eval_every and model.num_timesteps not in evaluated:
            cb.run_eval()
        cb.collect(wait=True)
    finally:
        venv.close()
        evaluator.close()
    wall = time.monotonic() - t0
    (out / "train.json").write_text(json.dumps({
        "settings": settings, "timesteps": int(model.num_timesteps), "wall_s": round(wall, 1),
        "steps_per_s": round(model.num_timesteps / wall, 1),
        "learn_wall_s": round(learn_wall, 1),
        "learn_steps_per_s": round(model.num_timesteps / learn_wall, 1),
        "stopped_early": cb.stopped_early,
        "best_eval_success": cb.best if cb.evals else None}, indent=1))
    return TrainResult(out, final, cb.best_path, int(model.num_timesteps), wall,
                       tuple(cb.evals), cb.stopped_early)


# ---------------------------------------------------------------------------------- the CLI


def _cmd_train(args: argparse.Namespace) -> int:
    if args.backend == "rllib":
        return _cmd_train_rllib(args)
    if args.algo == "bc":
        return _cmd_train_bc(args)
    if args.task not in TASKS:
        raise UnknownNameError("task", args.task, TASKS)
    res = train(args.task, args.algo, steps=args.steps, n_envs=args.n_envs,
                base_fidelity=args.base_fidelity, out=args.out, seed=args.seed,
                action=args.action, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                max_minutes=args.max_minutes, episode_steps=args.episode_steps,
                progress=not args.no_progress, scene=args.scene)
    print(f"trained {res.timesteps} steps in {res.wall_s / 60:.1f} min"
          f"{' (time budget reached)' if res.stopped_early else ''}; saved {res.model}")
    if res.evals:
        last = res.evals[-1]
        print(f"last evaluation: success {100 * last['success_rate']:.0f}% over "
              f"{last['episodes']} episodes")
    return 0


def _cmd_train_rllib(args: argparse.Namespace) -> int:
    from coopmanip.learning.rllib import train_rllib

    if args.algo != "ppo":
        raise ConfigError(f"--backend rllib trains ppo, not {args.algo!r}")
    res = train_rllib(args.task, steps=args.steps, n_envs=args.n_envs,
                      base_fidelity=args.base_fidelity, out=args.out, seed=args.seed,
                      action=args.action, max_minutes=args.max_minutes,
                      episode_steps=args.episode_steps, address=args.ray or None,
                      scene=args.scene,
                      progress=not args.no_progress)
    print(f"trained {res.timesteps} steps in {res.wall_s / 60:.1f} min with RLlib "
          f"({res.iterations} iterations{', time budget reached' if res.stopped_early else ''})"
          f"; saved {res.model} (coopmanip eval {res.model})")
    return 0


def _cmd_train_bc(args: argparse.Namespace) -> int:
    from coopmanip.learning import bc
    from coopmanip.policies.baselines import scripted_operator

    if args.scene is not None:
        raise ConfigError("--algo bc learns from a dataset, on the team it was recorded on: "
                          "record the dataset on the team (coopmanip record --scene) instead "
                          "of giving --scene here")

    if args.dataset is None:
        raise ConfigError("--algo bc learns from demonstrations: give --dataset DIR (a dataset "
                          "folder written by coopmanip record)")
    env = make_env(args.task, args.base_fidelity, args.episode_steps)
    try:
        demos = bc.from_dataset(args.dataset, env, episodes=args.demos)
        print(f"demonstrations: {demos.episodes} episode(s), {len(demos)} steps", flush=True)
        steps = args.bc_steps
        res = bc.train_bc(demos, env, args.out, steps=steps, seed=args.seed)
        for k in range(1, args.dagger + 1):
            # DAgger: the learner drives, the scripted expert labels what it sees
            corr = bc.collect_corrections(env, scripted_operator(env),
                                          bc.BCOperator(args.out, env), args.dagger_episodes,
                                          seed=args.seed + 10_000 * k,
                                          beta=0.5 if k == 1 else 0.0)
            demos = bc.merge(demos, corr)
            print(f"dagger round {k}: the learner reached the goal in {corr.successes} of "
                  f"{corr.episodes}; {len(demos)} labelled steps", flush=True)
            res = bc.train_bc(demos, env, args.out, steps=steps, seed=args.seed)
    finally:
        env.close()
    print(f"trained BC in {res.wall_s:.0f} s: mode accuracy {100 * res.mode_accuracy:.1f}%, "
          f"grip {100 * res.grip_accuracy:.1f}%, axes RMSE {res.axes_rmse:.3f} on its data; "
          f"saved {res.out}")
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    res = evaluate(args.model, task=args.task, episodes=args.episodes,
                   base_fidelity=args.base_fidelity, seed=args.seed, video=args.video,
                   max_episode_steps=args.episode_steps, deterministic=not args.stochastic,
                   progress=args.verbose, ray=ray_option(args.ray), workers=args.workers,
                   scene=args.scene)
    print(format_table([res]))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res.to_dict(), indent=1))
        print(f"wrote {args.json}")
    if args.video:
        print(f"wrote {args.video}")
    return 0


def add_cli(subparsers: Any) -> None:
    """Register the ``train`` and ``eval`` sub-commands on an argparse subparsers object.

    Each sets ``func`` (``args -> exit code``); errors are :class:`CoopManipError` for the
    caller to report.
    """
    p = subparsers.add_parser("train", help="train a policy with stable-baselines3 (extra rl) or "
                                            "RLlib (--backend rllib, extra rllib)")
    p.add_argument("--task", choices=EVAL_TASKS, required=True,
                   help="the task (transport: ppo or sac with the hybrid action, or bc)")
    p.add_argument("--algo", choices=(*ALGOS, "bc"), default="ppo",
                   help="ppo, sac (stable-baselines3) or bc (behaviour cloning from --dataset)")
    p.add_argument("--dataset", default=None, metavar="DIR",
                   help="bc: a dataset folder written by coopmanip record")
    p.add_argument("--bc-steps", type=positive_int, default=10000,
                   help="bc: gradient steps per fit (default 10000)")
    p.add_argument("--demos", type=positive_int, default=None, metavar="N",
                   help="bc: learn from the dataset's first N episodes (default: all)")
    p.add_argument("--dagger", type=int, default=0, metavar="ROUNDS",
                   help="bc: DAgger rounds with the scripted expert as the teacher (default 0)")
    p.add_argument("--dagger-episodes", type=positive_int, default=8,
                   help="bc: learner episodes per DAgger round (default 8)")
    p.add_argument("--steps", type=positive_int, default=100_000, help="env steps (default 1e5)")
    p.add_argument("--n-envs", type=positive_int, default=2, help="parallel envs (default 2)")
    p.add_argument("--base-fidelity", choices=BASE_FIDELITIES, default="ideal")
    p.add_argument("--scene", default=None,
                   help="the team to train on: a preset or a scene file (.yaml); default "
                        "paper-real (the model keeps it, and eval runs the model on it)")
    p.add_argument("--out", required=True, help="folder for the model, checkpoints and logs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--action", choices=ACTIONS, default=None,
                   help="what the policy sends (default: "
                        + ", ".join(f"{a} for {t}" for t, a in DEFAULT_ACTION.items())
                        + "; discrete also chooses the mode)")
    p.add_argument("--eval-every", type=int, default=25_000,
                   help="evaluate every N steps (0: never; default 25000)")
    p.add_argument("--eval-episodes", type=positive_int, default=10)
    p.add_argument("--max-minutes", type=float, default=None,
                   help="stop after this much wall time (the model is still saved)")
    p.add_argument("--episode-steps", type=positive_int, default=None,
                   help="cut training episodes at N control steps (default: 400 carry, "
                        "200 reorient)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--backend", choices=("sb3", "rllib"), default="sb3",
                   help="sb3: stable-baselines3 in this process and --n-envs env processes "
                        "(default); rllib: RLlib's PPO with --n-envs Ray env runners (extra "
                        "rllib)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="--backend rllib: the Ray cluster (default: RAY_ADDRESS or a local "
                        "instance)")
    p.set_defaults(func=_cmd_train)

    e = subparsers.add_parser("eval", help="evaluate a model zip, or the scripted / random / "
                                           "linear baseline: success, time to goal, force, "
                                           "falls")
    e.add_argument("model", metavar="MODEL",
                   help="a model .zip written by `coopmanip train` (never one from a source "
                        "you do not trust: model files hold pickles), or scripted, random, or "
                        "linear (carry: an untrained linear rule in PPO's place)")
    e.add_argument("--episodes", type=positive_int, default=50)
    e.add_argument("--task", choices=EVAL_TASKS, default=None,
                   help="the task (required for scripted, random and linear)")
    e.add_argument("--base-fidelity", choices=BASE_FIDELITIES, default=None,
                   help="default: the model's training fidelity (ideal for the baselines)")
    e.add_argument("--seed", type=int, default=0, help="first reset seed (default 0)")
    e.add_argument("--scene", default=None,
                   help="the team: a preset or a scene file (.yaml); default: the team the "
                        "model was trained on, paper-real for the baselines (a model drives a "
                        "team of the same shape; the baselines drive any)")
    e.add_argument("--video", default=None, metavar="FILE", help="mp4 of the first episode")
    e.add_argument("--json", default=None, metavar="FILE", help="write every episode as JSON")
    e.add_argument("--episode-steps", type=positive_int, default=None,
                   help="time limit [control steps] (default: the env id's)")
    e.add_argument("--stochastic", action="store_true", help="sample the policy's actions")
    e.add_argument("--verbose", action="store_true", help="one line per episode")
    add_ray_options(e)
    e.set_defaults(func=_cmd_eval)


__all__ = [
    "BASELINES",
    "DEFAULT_HYPER",
    "ENV_IDS",
    "EVAL_TASKS",
    "EpisodeRecord",
    "EvalResult",
    "TRAIN_EPISODE_STEPS",
    "TrainResult",
    "add_cli",
    "evaluate",
    "format_table",
    "limit_threads",
    "make_env",
    "make_operator",
    "run_episodes",
    "summary_cells",
    "train",
]
