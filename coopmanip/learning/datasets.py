"""Record operators' episodes as datasets in the format Gymnasium users read (the ``datasets``
extra: Minari, HDF5 storage).

One command::

    coopmanip record --operator scripted --task transport --episodes 20 --format minari \
        --out datasets/

runs an operator (``scripted``, ``random``, a model zip, or any
:class:`~coopmanip.policies.operator.Operator` from Python) on the task's env, built through
the one factory (:class:`~coopmanip.envs.session.Session`), and writes a Minari dataset under
``out`` (Minari's local folder layout: ``out/<dataset id>/data/``). Nothing is downloaded:
Minari reads and writes that folder only.

What each episode holds (Minari's layout: ``N`` steps, ``N + 1`` observations and infos, the
first from ``reset``):

- ``actions``: the command the operator sent, exactly as the env received it:
  ``{"mode": int64, "axes": float32 (6,), "grip": int8 (n,)}``;
- ``observations``: the env's observation dict (estimates, the task's goal, the phase index
  where the task has one);
- ``rewards``, ``terminations``, ``truncations``;
- ``infos``: ``mode_label``, ``mode_refused``, ``termination`` (the reason, ``""`` while
  running), ``phase`` (tasks with phases, e.g. Transport), ``events`` (the command's events,
  comma-separated), ``notes`` (``"; "``-joined), ``is_success``, ``internal_force`` [N] and
  ``reward_terms`` (one array per term; they sum to the reward; 0 at reset). HDF5 holds the
  strings; they load back as ``bytes`` (``.decode()``).
- the episode's reset seed is Minari's episode metadata
  (``dataset.storage.get_episode_metadata([i])``).

The env is recoverable: the dataset stores the env's Gymnasium spec (the id and its keyword
arguments as JSON: the scene as a preset name), so ``dataset.recover_environment()`` builds the
same env, and resetting it with an episode's seed and stepping the recorded actions reproduces
the recorded observations bit for bit (same coopmanip and MuJoCo versions, which the dataset's
``requirements`` name).

Loading::

    import os, minari
    os.environ["MINARI_DATASETS_PATH"] = "datasets"     # the --out folder
    ds = minari.load_dataset("coopmanip/transport/scripted-ideal-v0")
    # or without the variable: coopmanip.learning.datasets.load("datasets/coopmanip/...")

Only Minari is written yet; ``fmt='lerobot'`` is refused with a :class:`ConfigError`.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import re
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.validate import positive_int

#: the dataset formats ``record`` knows; only ``'minari'`` is written yet
FORMATS = ("minari", "lerobot")
#: what ``record`` writes
IMPLEMENTED_FORMATS = ("minari",)
#: the info keys every step keeps (besides ``reward_terms`` and a task's own string keys)
INFO_STRINGS = ("mode_label", "mode_refused", "termination")


@dataclass(frozen=True)
class RecordResult:
    """What :func:`record` wrote.

    Attributes:
        dataset_id: the Minari id (``minari.load_dataset(dataset_id)`` with
            ``MINARI_DATASETS_PATH`` set to ``out_dir``).
        path: the dataset's folder (``out_dir / dataset_id``).
        out_dir: the datasets folder it lies in.
        episodes: episodes written; steps: their control steps together.
        successes: episodes that ended in the task's success.
        seeds: each episode's reset seed.
    """

    dataset_id: str
    path: Path
    out_dir: Path
    episodes: int
    steps: int
    successes: int
    seeds: tuple[int, ...]


@contextlib.contextmanager
def _datasets_path(folder: Path) -> Iterator[None]:
    """Minari's local folder set to ``folder`` for the block (restored after)."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(folder)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _import_minari() -> Any:
    try:
        import h5py  # noqa: F401  (Minari's HDF5 storage)
        import minari
    except ImportError as exc:
        raise ConfigError(f"recording a Minari dataset needs the 'datasets' extra ({exc}): "
                          "pip install 'coopmanip[datasets]'") from None
    return minari


def _label(operator: Any) -> str:
    """A dataset-name part for an operator: ``scripted``, ``random``, a model's file stem, or
    the operator's class name."""
    if isinstance(operator, (str, Path)):
        text = str(operator) if str(operator) in ("scripted", "random") else Path(operator).stem
    else:
        text = type(operator).__name__
    text = re.sub(r"[^a-z0-9_]+", "_", text.lower()).strip("_")
    return text or "operator"


def _json_spec(env: Any) -> Any:
    """The env's Gymnasium spec with keyword arguments that JSON holds, so that Minari can store
    it and ``recover_environment`` rebuild the env.

    The one factory passes the default :class:`~coopmanip.controllers.coupling.RateLimits` as an
    object: left out here (the env's default is the same).
    """
    from coopmanip.controllers.coupling import RateLimits

    spec = env.spec
    if spec is None:
        raise ConfigError("the env has no Gymnasium spec: record builds it with gymnasium.make")
    kwargs = dict(spec.kwargs)
    if kwargs.get("rate_limits") == RateLimits():
        kwargs.pop("rate_limits")
    for key, value in kwargs.items():
        try:
            json.dumps(value)
        except TypeError:
            raise ConfigError(f"the env's keyword argument {key}={value!r} cannot be stored as "
                              "JSON in the dataset's env spec; record takes the scene as a "
                              "preset name and the defaults of the other settings") from None
    return dataclasses.replace(spec, kwargs=kwargs)


def _action(space: Any, action: dict[str, Any]) -> dict[str, Any]:
    """The command's action in the action space's dtypes (what is both sent and stored)."""
    return {"mode": np.int64(int(np.asarray(action["mode"]).reshape(()))),
            "axes": np.asarray(action["axes"], dtype=np.float32).reshape(6).copy(),
            "grip": np.asarray(action["grip"], dtype=space["grip"].dtype).reshape(-1).copy()}


def _info_row(info: dict[str, Any], task_keys: tuple[str, ...], events: tuple[str, ...],
              ) -> dict[str, Any]:
    row: dict[str, Any] = {k: str(info.get(k, "")) for k in INFO_STRINGS}
    for k in task_keys:
        row[k] = str(info.get(k, ""))
    row["events"] = ",".join(events)
    row["notes"] = "; ".join(str(n) for n in info.get("notes", ()))
    row["is_success"] = bool(info.get("is_success", False))
    row["internal_force"] = float(info.get("internal_force", 0.0))
    return row


def _columns(rows: list[dict[str, Any]], terms: list[dict[str, float]]) -> dict[str, Any]:
    """Per-step info rows -> Minari's dict of lists (reward terms: one list per term, 0 where a
    step has none, as at reset)."""
    out: dict[str, Any] = {k: [r[k] for r in rows] for k in rows[0]}
    names = sorted({k for t in terms for k in t})
    out["reward_terms"] = {k: [float(t.get(k, 0.0)) for t in terms] for k in names}
    if not names:
        out.pop("reward_terms")
    return out


def _stack_obs(obs_list: list[dict[str, Any]]) -> dict[str, Any]:
    return {k: [np.asarray(o[k]) for o in obs_list] for k in obs_list[0]}


def _dataset_id(task: str, label: str, base_fidelity: str, out_dir: Path,
                dataset_id: str | None) -> str:
    from minari.dataset.minari_dataset import parse_dataset_id

    if dataset_id is not None:
        try:
            parse_dataset_id(dataset_id)
        except ValueError:
            raise ConfigError(f"dataset id {dataset_id!r} is malformed: Minari ids read "
                              "[namespace/]name-vN, e.g. 'coopmanip/transport/mine-v0'") from None
        if (out_dir / dataset_id).exists():
            raise ConfigError(f"a dataset {dataset_id!r} already exists in {out_dir} (Minari "
                              "never overwrites one): choose another id or --out folder")
        return dataset_id
    stem = f"coopmanip/{task}/{label}-{base_fidelity}"
    version = 0
    while (out_dir / f"{stem}-v{version}").exists():
        version += 1
    return f"{stem}-v{version}"


def record(operator: Any, task: str, episodes: int, out_dir: str | Path, seed: int = 0,
           base_fidelity: str = "ideal", fmt: str = "minari", scene: str | None = None, *,
           dataset_id: str | None = None, max_episode_steps: int | None = None,
           deterministic: bool = True, author: str | None = None,
           progress: Callable[[int, int, bool, str], None] | None = None) -> RecordResult:
    """Run an operator on a task and write its episodes as a dataset.

    Args:
        operator: ``'scripted'`` (the task's scripted policy), ``'random'``, a model zip path
            (:func:`~coopmanip.learning.rl.make_operator`; model files hold pickles: never one
            from a source you do not trust) or an :class:`~coopmanip.policies.operator.Operator`
            (``reset(obs, info)``, ``act(obs) -> Command``; left open: its owner closes it).
        task: a registered task with a Gymnasium id (``transport``, ``carry``, ``reorient``,
            ``teleop``, or your own).
        episodes: how many episodes (reset seeds ``seed .. seed + episodes - 1``).
        out_dir: the datasets folder (Minari's local folder; created).
        seed: the first reset seed (also the random operator's).
        base_fidelity: ``'ideal'`` (default) or ``'gait'``.
        fmt: ``'minari'``; ``'lerobot'`` is not implemented yet and raises :class:`ConfigError`.
        scene: a preset name (default: the task's, ``paper-real``); a ``SceneConfig`` is refused
            because the dataset's env spec must hold it as JSON.
        dataset_id: the Minari id (default ``coopmanip/<task>/<operator>-<fidelity>-v<k>``, the
            first free k in ``out_dir``).
        max_episode_steps: truncation [control steps] (default: the task id's).
        deterministic: a model's mean action (default) or samples.
        author: stored in the dataset's metadata.
        progress: called after each episode with (index, steps, success, termination).

    Raises:
        ConfigError: a bad value (the message names it and what is allowed), the ``datasets``
            extra missing, an explicit ``dataset_id`` that already exists in ``out_dir``.
    """
    from coopmanip.envs.session import Session
    from coopmanip.envs.tasks import TASKS
    from coopmanip.models.config import BASE_FIDELITIES, SceneConfig

    if fmt == "lerobot":
        raise ConfigError("format 'lerobot' is not implemented yet; implemented: "
                          + ", ".join(repr(f) for f in IMPLEMENTED_FORMATS))
    if fmt not in FORMATS:
        raise UnknownNameError("format", fmt, IMPLEMENTED_FORMATS)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"episodes must be an integer >= 1, got {episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
    if task not in TASKS:
        raise UnknownNameError("task", task, sorted(TASKS))
    if base_fidelity not in BASE_FIDELITIES:
        raise UnknownNameError("base_fidelity", base_fidelity, BASE_FIDELITIES)
    if isinstance(scene, SceneConfig):
        raise ConfigError("record takes the scene as a preset name (the dataset stores the "
                          "env's keyword arguments as JSON for recover_environment), got a "
                          "SceneConfig; register it as a preset or use one by name")
    if scene is not None and not isinstance(scene, str):
        raise ConfigError(f"scene must be a preset name, got {scene!r}")
    if isinstance(operator, (str, Path)):
        name = str(operator)
        if name not in ("scripted", "random") and not Path(name).is_file():
            raise ConfigError(f"operator {name!r} is neither 'scripted', 'random' nor a model "
                              "zip file")
    elif not (callable(getattr(operator, "act", None))
              and callable(getattr(operator, "reset", None))):
        raise ConfigError(f"operator must be 'scripted', 'random', a model zip path or an "
                          f"Operator (reset(obs, info), act(obs) -> Command), got {operator!r}")
    minari = _import_minari()

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    did = _dataset_id(task, _label(operator), base_fidelity, out, dataset_id)
    session = Session(scene=scene or "paper-real", task=task, base_fidelity=base_fidelity,
                      seed=int(seed), max_episode_steps=max_episode_steps)
    env = session.make_env(wrap=True)
    own_op = isinstance(operator, (str, Path))
    try:
        from minari.data_collector import EpisodeBuffer

        spec = _json_spec(env)
        from coopmanip.envs.teleop_env import coop_env

        task_keys = tuple(k for k in getattr(coop_env(env).task, "info_keys", ()) or ()
                          if k not in INFO_STRINGS)
        if own_op:
            from coopmanip.learning.rl import make_operator

            op = make_operator(operator, env, seed=int(seed), deterministic=deterministic)
        else:
            op = operator
        buffers: list[Any] = []
        seeds: list[int] = []
        steps_all, successes = 0, 0
        quit_ = False
        for i in range(episodes):
            s = int(seed) + i
            obs, info = env.reset(seed=s)
            op.reset(obs, info)
            obs_list = [obs]
            rows = [_info_row(info, task_keys, ())]
            terms: list[dict[str, float]] = [dict(info.get("reward_terms") or {})]
            acts: list[dict[str, Any]] = []
            rewards: list[float] = []
            terms_flags: list[bool] = []
            truncs: list[bool] = []
            while True:
                cmd = op.act(obs)
                if "quit" in cmd.events:
                    quit_ = True
                    break
                action = _action(env.action_space, cmd.action)
                obs, r, term, trunc, info = env.step(action)
                acts.append(action)
                obs_list.append(obs)
                rows.append(_info_row(info, task_keys, tuple(cmd.events)))
                terms.append(dict(info.get("reward_terms") or {}))
                rewards.append(float(r))
                terms_flags.append(bool(term))
                truncs.append(bool(trunc))
                if term or trunc:
                    break
            if not acts:
                break
            if not (terms_flags[-1] or truncs[-1]):
                truncs[-1] = True  # a person quit mid-episode
            buffers.append(EpisodeBuffer(
                id=len(buffers), seed=s, observations=_stack_obs(obs_list),
                actions={k: [a[k] for a in acts] for k in ("mode", "axes", "grip")},
                rewards=rewards, terminations=terms_flags, truncations=truncs,
                infos=_columns(rows, terms)))
            seeds.append(s)
            steps_all += len(acts)
            ok = bool(rows[-1]["is_success"])
            successes += ok
            if progress is not None:
                progress(i, len(acts), ok, rows[-1]["termination"])
            if quit_:
                break
        if not buffers:
            raise ConfigError("the operator quit before the first step: nothing to record")
        import mujoco

        import coopmanip

        description = (f"coopmanip {task} ({spec.id}), scene {scene or 'paper-real'}, "
                       f"base fidelity {base_fidelity}, operator {_label(operator)}, "
                       f"{len(buffers)} episode(s) from reset seed {seed}. Actions are the "
                       "operator's commands (mode id, axes, grips); infos hold the mode label, "
                       "termination reason, phase and reward terms.")
        with _datasets_path(out), warnings.catch_warnings():
            # Minari warns about every metadata field left unset (author, code link, ...)
            warnings.filterwarnings("ignore", message=r".*is set to None.*")
            existed = (out / did).exists()
            try:
                ds = minari.create_dataset_from_buffers(
                    dataset_id=did, buffer=buffers, env=spec,
                    observation_space=env.observation_space, action_space=env.action_space,
                    algorithm_name=_label(operator), author=author, description=description,
                    requirements=[f"coopmanip=={coopmanip.__version__}",
                                  f"mujoco=={mujoco.__version__}"],
                    data_format="hdf5")
            except BaseException as exc:
                if not existed:  # no half-written dataset left behind to block the id
                    import shutil

                    shutil.rmtree(out / did, ignore_errors=True)
                if isinstance(exc, ValueError):  # Minari's own checks
                    raise ConfigError(f"Minari refused dataset {did!r}: {exc}") from None
                raise
        del ds
    finally:
        if own_op and "op" in locals():
            op.close()
        env.close()
    return RecordResult(did, out / did, out, len(buffers), steps_all, successes, tuple(seeds))


def load(path: str | Path) -> Any:
    """The Minari dataset in folder ``path`` (``out_dir / dataset_id``), without
    ``MINARI_DATASETS_PATH``: a ``minari.MinariDataset``."""
    minari = _import_minari()
    data = Path(path) / "data"
    if not data.is_dir():
        raise ConfigError(f"{str(path)!r} is not a Minari dataset folder (no data/ in it); "
                          "record writes OUT/<dataset id>/data")
    return minari.MinariDataset(data)


# ---------------------------------------------------------------------------------- the CLI


def _cmd_record(args: argparse.Namespace) -> int:
    def show(i: int, steps: int, ok: bool, term: str) -> None:
        print(f"  episode {i}: {steps} steps, {'success' if ok else 'no success'}"
              f"{', ' + term if term else ''}", flush=True)

    res = record(args.operator, args.task, args.episodes, args.out, seed=args.seed,
                 base_fidelity=args.base_fidelity, fmt=args.format, scene=args.scene,
                 dataset_id=args.dataset_id, max_episode_steps=args.episode_steps,
                 progress=show)
    print(f"recorded {res.episodes} episode(s), {res.steps} steps, {res.successes} "
          f"successful; load: MINARI_DATASETS_PATH={res.out_dir} then "
          f"minari.load_dataset('{res.dataset_id}')")
    print(f"{res.dataset_id} {res.path}")
    return 0


def add_cli(subparsers: Any) -> None:
    """Register the ``record`` sub-command (``func``: args -> exit code)."""
    p = subparsers.add_parser(
        "record", help="record an operator's episodes as a dataset (Minari; extra datasets)",
        description="Run an operator on a task and write a Minari dataset under --out. The "
                    "last line printed is the dataset's id and its folder, separated by a "
                    "space.")
    p.add_argument("--operator", required=True,
                   help="scripted, random, or a model .zip written by `coopmanip train` (never "
                        "one from a source you do not trust: model files hold pickles)")
    p.add_argument("--task", required=True, help="transport, carry, reorient (a registered "
                                                 "task with a Gymnasium id)")
    p.add_argument("--episodes", type=positive_int, required=True)
    p.add_argument("--format", choices=FORMATS, default="minari",
                   help="minari (default; HDF5). lerobot is not implemented yet: it is "
                        "refused with an error")
    p.add_argument("--out", required=True, help="the datasets folder (Minari's local folder)")
    p.add_argument("--seed", type=int, default=0, help="first reset seed (default 0)")
    p.add_argument("--base-fidelity", choices=("ideal", "gait"), default="ideal")
    p.add_argument("--scene", default=None, help="preset scene (default: paper-real)")
    p.add_argument("--dataset-id", default=None,
                   help="Minari id (default coopmanip/TASK/OPERATOR-FIDELITY-vK, the first "
                        "free K)")
    p.add_argument("--episode-steps", type=positive_int, default=None,
                   help="time limit [control steps] (default: the task id's)")
    p.set_defaults(func=_cmd_record)


__all__ = ["FORMATS", "IMPLEMENTED_FORMATS", "RecordResult", "add_cli", "load", "record"]
