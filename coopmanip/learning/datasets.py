"""Record operators' episodes as datasets in the formats offline-RL and imitation users read (the
``datasets`` extra): Minari (HDF5 storage) or LeRobot (Parquet files, LeRobot's v3.0 layout).

One command::

    coopmanip record --operator scripted --task transport --episodes 20 --format minari \
        --out datasets/

runs an operator (``scripted``, ``random``, a model zip, or any
:class:`~coopmanip.policies.operator.Operator` from Python) on the task's env, built through
the one factory (:class:`~coopmanip.envs.session.Session`), and writes a dataset under ``out``.
Both formats share the recording loop; only the writer differs. Nothing is downloaded.

Minari (``--format minari``, the default) uses Minari's local folder layout,
``out/<dataset id>/data/``; Minari reads and writes that folder only.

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

LeRobot (``--format lerobot``) writes the folder ``out/<repo id>/`` (repo id
``coopmanip/<task>_<operator>_<fidelity>`` by default) in the layout LeRobot's
``LeRobotDataset`` loads (codebase version ``v3.0``: LeRobot 0.4 and later), with pyarrow
only (LeRobot itself is not needed to write it)::

    meta/info.json  meta/stats.json  meta/tasks.parquet  meta/episodes/chunk-000/file-000.parquet
    data/chunk-000/file-000.parquet

One frame per control step (``N`` frames an episode, at ``fps = 1 / control_dt``, 20), LeRobot's
convention: the frame's observation, the action sent on it, and what the step returned
(``next.*``); the observation after the last step has no frame (Minari keeps it). The types
below are the Parquet files'; LeRobot's ``LeRobotDataset`` hands numbers back as torch tensors
(float64 columns become torch's default float32):

- ``observation.state``: the observation dict flattened, float32 (keys in the observation
  space's order, each row-major; ``names`` says which entry is which), and
  ``observation.<key>`` each key as recorded (float64 estimates, int8 ``grasped``, int64
  ``mode`` and ``phase``), flattened;
- ``action``: the command as one float32 vector ``[mode, axes (6), grip (n)]``, and
  ``action.mode`` (int64), ``action.axes`` (float32, 6) and ``action.grip`` (the grip space's
  int8, n), exactly as sent;
- ``mode_label`` (the mode the step ran in), ``mode_refused``, ``events`` (the command's,
  comma-separated), ``notes``, and the task's own keys at the frame's observation (``phase``
  for Transport), as strings;
- ``next.reward`` (float64), ``next.reward_terms.<term>``, ``next.done`` (terminated or
  truncated), ``next.truncated``, ``next.success``, ``next.termination`` (the reason, ``""``
  while running), ``next.internal_force`` [N];
- LeRobot's ``timestamp`` (``frame_index / fps``), ``frame_index``, ``episode_index``,
  ``index`` and ``task_index`` (one task: the task's description).

The episodes' metadata (``meta/episodes``) also holds each episode's reset ``seed``,
``success`` and ``termination``. Loading::

    from lerobot.datasets.lerobot_dataset import LeRobotDataset   # pip install lerobot
    ds = LeRobotDataset("coopmanip/transport_scripted_ideal",
                        root="datasets/coopmanip/transport_scripted_ideal")
    # or without LeRobot: coopmanip.learning.datasets.load_lerobot(<that folder>)
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import re
import shutil
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.distributed import add_ray_options, ray_option
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.validate import positive_int

#: the dataset formats ``record`` writes
FORMATS = ("minari", "lerobot")
#: the devices a person drives with (recorded by ``coopmanip teleop --dataset``)
DEVICES = ("gamepad", "keyboard", "virtual")
#: what ``record`` writes (every format it knows)
IMPLEMENTED_FORMATS = FORMATS
#: the LeRobot dataset layout written (LeRobot's ``CODEBASE_VERSION``; LeRobot 0.4 and later)
LEROBOT_CODEBASE_VERSION = "v3.0"
#: the info keys every step keeps (besides ``reward_terms`` and a task's own string keys)
INFO_STRINGS = ("mode_label", "mode_refused", "termination")


@dataclass(frozen=True)
class RecordResult:
    """What :func:`record` wrote.

    Attributes:
        dataset_id: the Minari id (``minari.load_dataset(dataset_id)`` with
            ``MINARI_DATASETS_PATH`` set to ``out_dir``) or the LeRobot repo id
            (``LeRobotDataset(dataset_id, root=path)``).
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
                              "preset's name or a scene file and the defaults of the other "
                              "settings") from None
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


# ------------------------------------------------------------------------------- LeRobot

#: LeRobot's storage settings (its defaults: files per chunk folder, a data file's size [MB])
_LEROBOT_CHUNKS_SIZE = 1000
_LEROBOT_FILE_MB = 100
_LEROBOT_VIDEO_FILE_MB = 200
_LEROBOT_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
_LEROBOT_EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
#: the statistics LeRobot keeps per feature (its quantiles: 1, 10, 50, 90 and 99 %)
_LEROBOT_QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
_REPO_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,95}/[A-Za-z0-9][A-Za-z0-9_.-]{0,95}")


def _import_pyarrow() -> Any:
    try:
        import pyarrow
        import pyarrow.parquet  # noqa: F401
    except ImportError as exc:
        raise ConfigError(f"recording a LeRobot dataset needs pyarrow, in the 'datasets' extra "
                          f"({exc}): pip install 'coopmanip[datasets]'") from None
    return pyarrow


def _lerobot_repo_id(task: str, label: str, base_fidelity: str, out_dir: Path,
                     dataset_id: str | None) -> str:
    if dataset_id is not None:
        if not isinstance(dataset_id, str) or not _REPO_ID.fullmatch(dataset_id) \
                or ".." in dataset_id:
            raise ConfigError(f"dataset id {dataset_id!r} is malformed: LeRobot repo ids read "
                              "namespace/name (letters, digits, '_', '-', '.'), e.g. "
                              "'coopmanip/transport_mine'")
        if (out_dir / dataset_id).exists():
            raise ConfigError(f"a dataset {dataset_id!r} already exists in {out_dir} (record "
                              "never overwrites one): choose another id or --out folder")
        return dataset_id
    stem = f"coopmanip/{task}_{label}_{base_fidelity}"
    did, version = stem, 0
    while (out_dir / did).exists():
        version += 1
        did = f"{stem}_v{version}"
    return did


def _lerobot_fps(control_dt: float) -> int:
    """LeRobot's frame rate (an integer) for one frame per control step."""
    fps = 1.0 / control_dt
    if not np.isfinite(fps) or round(fps) < 1 or abs(fps - round(fps)) > 1e-6 * fps:
        raise ConfigError(f"a LeRobot dataset needs an integer frame rate; the env's control "
                          f"step control_dt={control_dt!r} s gives 1 / control_dt = {fps!r} "
                          "frames per second (choose a control step of 1 / k s)")
    return int(round(fps))


def _task_text(task: str) -> str:
    """LeRobot's task string: the registered task's description (its docstring's first
    sentence), else its name."""
    from coopmanip.envs.tasks import TASKS

    doc = (TASKS[task].__doc__ or "").strip().split("\n\n")[0]
    text = " ".join(doc.split())
    first = re.split(r"(?<=[.;:])\s", text, maxsplit=1)[0].rstrip(".;: ")
    return f"{task}: {first}" if first else task


def _names(key: str, shape: tuple[int, ...]) -> list[str]:
    """Per-entry names of a flattened value (row-major): ``key`` or ``key[i]``, ``key[i,j]``."""
    if not shape or int(np.prod(shape)) == 1:
        return [key]
    return [f"{key}[{','.join(str(i) for i in idx)}]" for idx in np.ndindex(*shape)]


def _obs_layout(space: Any) -> list[tuple[str, tuple[int, ...]]]:
    """The observation keys (the Dict space's order) and their shapes."""
    return [(k, tuple(int(d) for d in (sub.shape or ()))) for k, sub in space.spaces.items()]


def _lerobot_frames(ep: _Episode, k: int, offset: int, fps: int,
                    layout: list[tuple[str, tuple[int, ...]]], task_keys: tuple[str, ...],
                    term_names: list[str]) -> dict[str, Any]:
    """Episode ``ep`` (index ``k``, its first frame at dataset index ``offset``) as LeRobot's
    columns: one frame per step (the observation it acted on, the action, what it returned)."""
    n = len(ep.actions)
    obs, before, after = ep.observations[:n], ep.rows[:n], ep.rows[1:]
    per_key = {key: np.stack([np.asarray(o[key]).reshape(-1) for o in obs]) for key, _ in layout}
    mode = np.asarray([int(a["mode"]) for a in ep.actions], dtype=np.int64)
    axes = np.stack([a["axes"] for a in ep.actions]).astype(np.float32, copy=False)
    grip = np.stack([a["grip"] for a in ep.actions])
    cols: dict[str, Any] = {
        "observation.state": np.concatenate([per_key[key].astype(np.float32)
                                             for key, _ in layout], axis=1)}
    for key, _ in layout:
        cols[f"observation.{key}"] = per_key[key]
    cols["action"] = np.concatenate([mode[:, None].astype(np.float32), axes,
                                     grip.astype(np.float32)], axis=1)
    cols["action.mode"] = mode
    cols["action.axes"] = axes
    cols["action.grip"] = grip
    for name in ("mode_label", "mode_refused", "events", "notes"):
        cols[name] = [str(r[name]) for r in after]
    for name in task_keys:
        cols[name] = [str(r[name]) for r in before]
    cols["next.reward"] = np.asarray(ep.rewards, dtype=np.float64)
    for name in term_names:
        cols[f"next.reward_terms.{name}"] = np.asarray(
            [float(t.get(name, 0.0)) for t in ep.reward_terms[1:]], dtype=np.float64)
    truncated = np.asarray(ep.truncations, dtype=bool)
    cols["next.done"] = np.asarray(ep.terminations, dtype=bool) | truncated
    cols["next.truncated"] = truncated
    cols["next.success"] = np.asarray([bool(r["is_success"]) for r in after], dtype=bool)
    cols["next.termination"] = [str(r["termination"]) for r in after]
    cols["next.internal_force"] = np.asarray([float(r["internal_force"]) for r in after],
                                             dtype=np.float64)
    frame = np.arange(n, dtype=np.int64)
    cols["timestamp"] = (frame / fps).astype(np.float32)
    cols["frame_index"] = frame
    cols["episode_index"] = np.full(n, k, dtype=np.int64)
    cols["index"] = frame + offset
    cols["task_index"] = np.zeros(n, dtype=np.int64)
    # a feature of one entry is a scalar column (LeRobot's shape (1,))
    return {key: (v[:, 0] if isinstance(v, np.ndarray) and v.ndim == 2 and v.shape[1] == 1
                  else v) for key, v in cols.items()}


def _lerobot_features(cols: dict[str, Any], layout: list[tuple[str, tuple[int, ...]]],
                      n_grip: int) -> dict[str, dict[str, Any]]:
    """LeRobot's ``features`` (dtype, shape, names) of the frame columns."""
    names: dict[str, list[str] | None] = {
        "observation.state": [nm for key, shape in layout for nm in _names(key, shape)],
        "action": (["mode"] + _names("axes", (6,)) + _names("grip", (n_grip,))),
        "action.axes": _names("axes", (6,)), "action.grip": _names("grip", (n_grip,))}
    for key, shape in layout:
        names[f"observation.{key}"] = _names(key, shape)
    out: dict[str, dict[str, Any]] = {}
    for key, v in cols.items():
        dims: list[int]
        if isinstance(v, list):
            dtype, dims = "string", [1]
        else:
            dtype, dims = str(v.dtype), [1] if v.ndim == 1 else [int(v.shape[1])]
        nm = names.get(key)
        out[key] = {"dtype": dtype, "shape": dims,
                    "names": nm if nm is not None and dims != [1] else None}
    return out


def _arrow_column(pa: Any, v: Any) -> Any:
    if isinstance(v, list):
        return pa.array(v, type=pa.string())
    arr = np.ascontiguousarray(v)
    if arr.ndim == 1:
        return pa.array(arr)
    return pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), int(arr.shape[1]))


def _stats(v: np.ndarray) -> dict[str, np.ndarray]:
    """LeRobot's statistics of a numeric column over its frames: per entry min, max, mean,
    std, the quantiles ``q01`` .. ``q99`` (exact), and ``count`` (frames)."""
    x = np.asarray(v, dtype=np.float64)
    x = x.reshape(len(x), -1)
    out = {"min": x.min(axis=0), "max": x.max(axis=0), "mean": x.mean(axis=0),
           "std": x.std(axis=0)}
    for q, val in zip(_LEROBOT_QUANTILES, np.quantile(x, _LEROBOT_QUANTILES, axis=0)):
        out[f"q{int(round(q * 100)):02d}"] = val
    out["count"] = np.asarray([len(x)], dtype=np.int64)
    return out


def _numeric(cols: dict[str, Any]) -> list[str]:
    return [key for key, v in cols.items() if not isinstance(v, list)]


def _pandas_index_metadata(index: str, column: str) -> bytes:
    """pandas' schema metadata for a table of one int64 ``column`` indexed by the string
    column ``index`` (what ``pandas.read_parquet`` restores the index from)."""
    import pyarrow

    meta = {"index_columns": [index],
            "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                                "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": [{"name": column, "field_name": column, "pandas_type": "int64",
                         "numpy_type": "int64", "metadata": None},
                        {"name": index, "field_name": index, "pandas_type": "unicode",
                         "numpy_type": "object", "metadata": None}],
            "creator": {"library": "pyarrow", "version": pyarrow.__version__},
            "pandas_version": "2.2.0"}
    return json.dumps(meta).encode()


def _write_lerobot(path: Path, eps: list[_Episode], obs_space: Any, control_dt: float,
                   task_text: str, task_keys: tuple[str, ...], robot_type: str) -> None:
    """The LeRobot dataset (v3.0 layout) of the recorded episodes in folder ``path`` (made
    whole in a sibling folder first, then moved into place: never half-written)."""
    import tempfile

    pa = _import_pyarrow()
    import pyarrow.parquet as pq

    fps = _lerobot_fps(control_dt)
    layout = _obs_layout(obs_space)
    term_names = sorted({name for ep in eps for t in ep.reward_terms for name in t})
    n_grip = int(np.asarray(eps[0].actions[0]["grip"]).size)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent))
    writer: Any = None
    try:
        features: dict[str, dict[str, Any]] | None = None
        all_cols: list[dict[str, Any]] = []
        rows: list[dict[str, Any]] = []
        chunk, file, file_bytes, offset = 0, 0, 0, 0
        limit = _LEROBOT_FILE_MB * 1024 ** 2
        for k, ep in enumerate(eps):
            cols = _lerobot_frames(ep, k, offset, fps, layout, task_keys, term_names)
            if features is None:
                features = _lerobot_features(cols, layout, n_grip)
            table = pa.table({key: _arrow_column(pa, v) for key, v in cols.items()})
            if writer is not None and file_bytes + table.nbytes >= limit:
                writer.close()  # LeRobot's rule: a new file when this one would pass the limit
                writer, file_bytes = None, 0
                file += 1
                if file == _LEROBOT_CHUNKS_SIZE:
                    chunk, file = chunk + 1, 0
            if writer is None:
                data = tmp / _LEROBOT_DATA_PATH.format(chunk_index=chunk, file_index=file)
                data.parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(str(data), table.schema, compression="snappy")
            writer.write_table(table)  # one row group per episode
            file_bytes += table.nbytes
            n = len(ep.actions)
            row: dict[str, Any] = {
                "episode_index": k, "tasks": [task_text], "length": n,
                "data/chunk_index": chunk, "data/file_index": file,
                "dataset_from_index": offset, "dataset_to_index": offset + n,
                "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                "seed": ep.seed, "success": bool(ep.rows[-1]["is_success"]),
                "termination": str(ep.rows[-1]["termination"])}
            for key in _numeric(cols):
                for stat, val in _stats(cols[key]).items():
                    row[f"stats/{key}/{stat}"] = val.tolist()
            rows.append(row)
            all_cols.append({key: cols[key] for key in _numeric(cols)})
            offset += n
        writer.close()
        writer = None
        assert features is not None
        episodes = tmp / _LEROBOT_EPISODES_PATH.format(chunk_index=0, file_index=0)
        episodes.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(rows), str(episodes), compression="snappy")
        tasks = pa.table({"task_index": pa.array([0], type=pa.int64()),
                          "task": pa.array([task_text], type=pa.string())})
        tasks = tasks.replace_schema_metadata(
            {b"pandas": _pandas_index_metadata("task", "task_index")})
        pq.write_table(tasks, str(tmp / "meta" / "tasks.parquet"))
        stats = {key: {stat: val.tolist() for stat, val in _stats(
            np.concatenate([c[key] for c in all_cols])).items()} for key in all_cols[0]}
        (tmp / "meta" / "stats.json").write_text(json.dumps(stats, indent=4))
        info = {"codebase_version": LEROBOT_CODEBASE_VERSION, "robot_type": robot_type,
                "total_episodes": len(eps), "total_frames": offset, "total_tasks": 1,
                "chunks_size": _LEROBOT_CHUNKS_SIZE, "data_files_size_in_mb": _LEROBOT_FILE_MB,
                "video_files_size_in_mb": _LEROBOT_VIDEO_FILE_MB, "fps": fps,
                "splits": {"train": f"0:{len(eps)}"}, "data_path": _LEROBOT_DATA_PATH,
                "video_path": None, "features": features}
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=4))
        if path.exists():
            raise ConfigError(f"{path} appeared while recording (record never overwrites a "
                              "dataset): choose another id or --out folder")
        os.replace(tmp, path)
    except BaseException:
        if writer is not None:
            writer.close()
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@dataclass(frozen=True)
class LeRobotFiles:
    """A LeRobot dataset folder as tables (:func:`load_lerobot`; no LeRobot needed).

    Attributes:
        info: ``meta/info.json`` (fps, counts, features).
        tasks: the task strings, by task index.
        episodes: ``meta/episodes`` (one row an episode: length, frame range, seed, success,
            termination, per-episode stats), a ``pyarrow.Table``.
        frames: every data file's frames in order, a ``pyarrow.Table``.
        stats: ``meta/stats.json``.
    """

    info: dict[str, Any]
    tasks: tuple[str, ...]
    episodes: Any
    frames: Any
    stats: dict[str, Any]


def load_lerobot(path: str | Path) -> LeRobotFiles:
    """The LeRobot dataset (v3.0 layout) in folder ``path`` read with pyarrow (what
    ``record(..., fmt='lerobot')`` writes; LeRobot's own loader is ``LeRobotDataset(repo_id,
    root=path)``)."""
    pa = _import_pyarrow()
    import pyarrow.parquet as pq

    root = Path(path)
    info_file = root / "meta" / "info.json"
    if not info_file.is_file():
        raise ConfigError(f"{str(path)!r} is not a LeRobot dataset folder (no meta/info.json "
                          "in it); record --format lerobot writes OUT/<repo id>/meta/info.json")
    info = json.loads(info_file.read_text())
    if info.get("codebase_version") != LEROBOT_CODEBASE_VERSION:
        raise ConfigError(f"{str(path)!r} is a LeRobot dataset of codebase version "
                          f"{info.get('codebase_version')!r}; load_lerobot reads "
                          f"{LEROBOT_CODEBASE_VERSION!r} only")
    data = sorted((root / "data").glob("*/*.parquet"))
    metas = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not data or not metas:
        raise ConfigError(f"{str(path)!r} holds no data or episode files (data/chunk-*/"
                          "file-*.parquet, meta/episodes/chunk-*/file-*.parquet)")
    tasks = pq.read_table(str(root / "meta" / "tasks.parquet")).to_pylist()
    stats_file = root / "meta" / "stats.json"
    return LeRobotFiles(
        info=info,
        tasks=tuple(r["task"] for r in sorted(tasks, key=lambda r: r["task_index"])),
        episodes=pa.concat_tables([pq.read_table(str(f)) for f in metas]),
        frames=pa.concat_tables([pq.read_table(str(f)) for f in data]),
        stats=json.loads(stats_file.read_text()) if stats_file.is_file() else {})


@dataclass
class _Episode:
    """One recorded episode, as the recording loop collects it (``N`` steps)."""

    seed: int
    observations: list[dict[str, Any]]  # N + 1, the first from reset
    actions: list[dict[str, Any]]  # N, in the action space's dtypes
    rewards: list[float]
    terminations: list[bool]
    truncations: list[bool]
    rows: list[dict[str, Any]]  # N + 1 info rows (_info_row), the first from reset
    reward_terms: list[dict[str, float]]  # N + 1, {} at reset


def _task_keys(env: Any) -> tuple[str, ...]:
    """The task's own info keys that a dataset keeps as strings (``phase`` for Transport)."""
    from coopmanip.envs.teleop_env import coop_env

    return tuple(k for k in getattr(coop_env(env).task, "info_keys", ()) or ()
                 if k not in INFO_STRINGS)


class EpisodeRecorder:
    """Collects one episode step by step, as a dataset keeps it: what ``record`` and a teleop
    session with ``--dataset`` both use.

    ``start(obs, info, seed)`` at the reset, ``step(action, obs, reward, terminated, truncated,
    info, events)`` after every ``env.step``, and :meth:`finish` for the episode (``None`` when
    it has no step).
    """

    def __init__(self, env: Any) -> None:

        self.space = env.action_space
        self.task_keys = _task_keys(env)
        self._ep: _Episode | None = None

    def start(self, obs: dict[str, Any], info: dict[str, Any], seed: int) -> None:
        self._ep = _Episode(int(seed), [obs], [], [], [], [],
                            [_info_row(info, self.task_keys, ())],
                            [dict(info.get("reward_terms") or {})])

    def step(self, action: dict[str, Any], obs: dict[str, Any], reward: float,
             terminated: bool, truncated: bool, info: dict[str, Any],
             events: tuple[str, ...] = ()) -> None:
        ep = self._ep
        if ep is None:
            raise ConfigError("EpisodeRecorder.step before start(obs, info, seed)")
        ep.actions.append(_action(self.space, action))
        ep.observations.append(obs)
        ep.rows.append(_info_row(info, self.task_keys, tuple(events)))
        ep.reward_terms.append(dict(info.get("reward_terms") or {}))
        ep.rewards.append(float(reward))
        ep.terminations.append(bool(terminated))
        ep.truncations.append(bool(truncated))

    def finish(self) -> _Episode | None:
        """The episode so far (an unfinished one is marked truncated), or ``None`` if it has no
        step; the recorder is then empty."""
        ep, self._ep = self._ep, None
        if ep is None or not ep.actions:
            return None
        if not (ep.terminations[-1] or ep.truncations[-1]):
            ep.truncations[-1] = True  # a person quit mid-episode
        return ep


def _run_episodes(env: Any, op: Any, episodes: int, seed: int,
                  progress: Callable[[int, int, bool, str], None] | None) -> list[_Episode]:
    """Run ``op`` on ``env`` for up to ``episodes`` episodes (reset seeds ``seed + i``); stops
    early when the operator quits (a person's ``quit`` event); an episode quit mid-way is kept,
    truncated, one quit before its first step is not."""
    from coopmanip.distributed import reseed

    out: list[_Episode] = []
    rec = EpisodeRecorder(env)
    for i in range(episodes):
        s = int(seed) + i
        obs, info = env.reset(seed=s)
        reseed(op, s)
        op.reset(obs, info)
        rec.start(obs, info, s)
        quit_ = False
        while True:
            cmd = op.act(obs)
            if "quit" in cmd.events:
                quit_ = True
                break
            action = _action(env.action_space, cmd.action)
            obs, r, term, trunc, info = env.step(action)
            rec.step(action, obs, r, term, trunc, info, tuple(cmd.events))
            if term or trunc:
                break
        ep = rec.finish()
        if ep is None:
            break
        out.append(ep)
        if progress is not None:
            progress(i, len(ep.actions), bool(ep.rows[-1]["is_success"]),
                     ep.rows[-1]["termination"])
        if quit_:
            break
    return out


def _write_minari(minari: Any, out: Path, did: str, eps: list[_Episode], env: Any, spec: Any,
                  description: str, label: str, author: str | None,
                  requirements: list[str]) -> None:
    """Minari's dataset ``did`` in ``out`` from the recorded episodes (HDF5 storage)."""
    from minari.data_collector import EpisodeBuffer

    buffers = [EpisodeBuffer(
        id=k, seed=ep.seed, observations=_stack_obs(ep.observations),
        actions={n: [a[n] for a in ep.actions] for n in ("mode", "axes", "grip")},
        rewards=ep.rewards, terminations=ep.terminations, truncations=ep.truncations,
        infos=_columns(ep.rows, ep.reward_terms)) for k, ep in enumerate(eps)]
    with _datasets_path(out), warnings.catch_warnings():
        # Minari warns about every metadata field left unset (author, code link, ...)
        warnings.filterwarnings("ignore", message=r".*is set to None.*")
        existed = (out / did).exists()
        try:
            ds = minari.create_dataset_from_buffers(
                dataset_id=did, buffer=buffers, env=spec,
                observation_space=env.observation_space, action_space=env.action_space,
                algorithm_name=label, author=author, description=description,
                requirements=requirements, data_format="hdf5")
        except BaseException as exc:
            if not existed:  # no half-written dataset left behind to block the id
                shutil.rmtree(out / did, ignore_errors=True)
            if isinstance(exc, ValueError):  # Minari's own checks
                raise ConfigError(f"Minari refused dataset {did!r}: {exc}") from None
            raise
    del ds


def record(operator: Any, task: str, episodes: int, out_dir: str | Path, seed: int = 0,
           base_fidelity: str = "ideal", fmt: str = "minari", scene: str | None = None, *,
           dataset_id: str | None = None, max_episode_steps: int | None = None,
           deterministic: bool = True, author: str | None = None,
           progress: Callable[[int, int, bool, str], None] | None = None,
           ray: bool | str = False, workers: int | None = None) -> RecordResult:
    """Run an operator on a task and write its episodes as a dataset.

    Args:
        operator: ``'scripted'`` (the task's scripted policy), ``'random'``, a model zip path
            (:func:`~coopmanip.learning.rl.make_operator`; model files hold pickles: never one
            from a source you do not trust) or an :class:`~coopmanip.policies.operator.Operator`
            (``reset(obs, info)``, ``act(obs) -> Command``; left open: its owner closes it).
        task: a registered task with a Gymnasium id (``transport``, ``carry``, ``reorient``,
            ``teleop``, or your own).
        episodes: how many episodes (reset seeds ``seed .. seed + episodes - 1``).
        out_dir: the datasets folder (created): Minari's local folder, or the folder the
            LeRobot dataset's folder ``out_dir / dataset_id`` is made in.
        seed: the first reset seed (the random operator draws each episode's actions from
            that episode's seed).
        base_fidelity: ``'ideal'`` (default) or ``'gait'``.
        fmt: ``'minari'`` (default; HDF5) or ``'lerobot'`` (LeRobot's v3.0 layout: Parquet
            files and JSON; needs pyarrow).
        scene: a preset's name or a scene file (default: the task's, ``paper-real``; a file is
            stored by its absolute path, so ``recover_environment`` finds it from any working
            directory); a ``SceneConfig`` is refused because the dataset's env spec must hold
            it as JSON.
        dataset_id: the Minari id (default ``coopmanip/<task>/<operator>-<fidelity>-v<k>``, the
            first free k in ``out_dir``) or the LeRobot repo id (default
            ``coopmanip/<task>_<operator>_<fidelity>``, then ``..._v<k>`` with the first free
            k >= 1 while that folder exists).
        max_episode_steps: truncation [control steps] (default: the task id's).
        deterministic: a model's mean action (default) or samples.
        author: stored in the dataset's metadata (Minari).
        progress: called after each episode with (index, steps, success, termination).
        ray: run the episodes on Ray workers (:mod:`coopmanip.distributed`; an operator given
            by name or model path only): ``True`` (the cluster ``RAY_ADDRESS`` names, else a
            local instance) or a cluster address; the dataset is the one a run without Ray
            writes. The dataset is written here.
        workers: Ray workers (default: the cluster's CPUs).

    Raises:
        ConfigError: a bad value (the message names it and what is allowed), the ``datasets``
            extra missing, an explicit ``dataset_id`` that already exists in ``out_dir``.
    """
    from coopmanip.envs.session import Session
    from coopmanip.envs.tasks import TASKS
    from coopmanip.models.config import BASE_FIDELITIES, SceneConfig, scene_reference

    if fmt not in FORMATS:
        raise UnknownNameError("format", fmt, FORMATS)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"episodes must be an integer >= 1, got {episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
    if task not in TASKS:
        raise UnknownNameError("task", task, sorted(TASKS))
    if base_fidelity not in BASE_FIDELITIES:
        raise UnknownNameError("base_fidelity", base_fidelity, BASE_FIDELITIES)
    if isinstance(scene, SceneConfig):
        raise ConfigError("record takes the scene as a preset's name or a scene file (the "
                          "dataset stores the env's keyword arguments as JSON for "
                          "recover_environment), got a SceneConfig; write it as a scene file "
                          "(YAML) or use a preset by name")
    if scene is not None and not isinstance(scene, (str, Path)):
        raise ConfigError(f"scene must be a preset's name or a scene file, got {scene!r}")
    if scene is not None:  # a scene file as its absolute path, checked here
        scene = str(scene_reference(scene))
    if ray is not False and not isinstance(operator, (str, Path)):
        raise ConfigError("with ray, the operator must be 'scripted', 'random' or a model path "
                          "(the workers build it), not an object")
    if isinstance(operator, (str, Path)):
        name = str(operator)
        if name in DEVICES:
            raise ConfigError(f"operator {name!r} is a person's device: record a person's "
                              f"session with coopmanip teleop --device {name} --task {task} "
                              f"--dataset DIR --format {fmt}")
        if name not in ("scripted", "random") and not Path(name).is_file() \
                and not (Path(name) / "bc.json").is_file():
            raise ConfigError(f"operator {name!r} is neither 'scripted', 'random', a model "
                              "zip file nor a BC model folder")
    elif not (callable(getattr(operator, "act", None))
              and callable(getattr(operator, "reset", None))):
        raise ConfigError(f"operator must be 'scripted', 'random', a model zip path or an "
                          f"Operator (reset(obs, info), act(obs) -> Command), got {operator!r}")
    target = DatasetTarget(out_dir, fmt, task, _label(operator), base_fidelity, dataset_id)
    session = Session(scene=scene or "paper-real", task=task, base_fidelity=base_fidelity,
                      seed=int(seed), max_episode_steps=max_episode_steps)
    env = session.make_env(wrap=True)
    own_op = isinstance(operator, (str, Path))
    try:
        target.check_env(env)  # refused before any episode is run
        if own_op:
            from coopmanip.learning.rl import make_operator

            op = make_operator(operator, env, seed=int(seed), deterministic=deterministic)
        else:
            op = operator
        if ray is not False:
            from coopmanip.distributed import pack_operator, run_episodes_on_ray

            job = {"kind": "record", "task": task, "scene": scene or "paper-real",
                   "base_fidelity": base_fidelity, "max_episode_steps": max_episode_steps,
                   "operator": pack_operator(operator), "seed": int(seed),
                   "deterministic": bool(deterministic)}

            def shown(k: int, ep: _Episode) -> None:
                if progress is not None:
                    progress(k, len(ep.actions), bool(ep.rows[-1]["is_success"]),
                             ep.rows[-1]["termination"])

            eps = run_episodes_on_ray(job, [int(seed) + i for i in range(episodes)],
                                      workers, address=None if ray is True else str(ray),
                                      progress=shown)
        else:
            eps = _run_episodes(env, op, episodes, int(seed), progress)
        if not eps:
            raise ConfigError("the operator quit before the first step: nothing to record")
        desc = (f"{len(eps)} episode(s) from reset seed {seed}")
        res = target.write(eps, env, scene or "paper-real", author=author, what=desc)
    finally:
        if own_op and "op" in locals():
            op.close()
        env.close()
    return res


class DatasetTarget:
    """Where and how a dataset is written (``record`` and a teleop session with
    ``--dataset``): checked when made, so that nothing is run (and no person's session is
    driven) into a dataset that cannot be written.

    Args:
        out_dir: the datasets folder (created).
        fmt: ``'minari'`` or ``'lerobot'``.
        task, label, base_fidelity: name the default dataset id.
        dataset_id: an explicit id (refused if malformed or taken).

    Raises:
        ConfigError: an unknown format, the format's package missing, a malformed or taken id.
    """

    def __init__(self, out_dir: str | Path, fmt: str, task: str, label: str,
                 base_fidelity: str, dataset_id: str | None = None) -> None:
        if fmt not in FORMATS:
            raise UnknownNameError("format", fmt, FORMATS)
        self.fmt = fmt
        self.minari = _import_minari() if fmt == "minari" else None
        if fmt == "lerobot":
            _import_pyarrow()
        self.out = Path(out_dir).resolve()
        self.out.mkdir(parents=True, exist_ok=True)
        self.task, self.label, self.base_fidelity = task, label, base_fidelity
        self.spec: Any = None
        if fmt == "minari":
            self.did = _dataset_id(task, label, base_fidelity, self.out, dataset_id)
        else:
            self.did = _lerobot_repo_id(task, label, base_fidelity, self.out, dataset_id)

    def check_env(self, env: Any) -> None:
        """Refuse an env whose episodes this target cannot store (an env spec that JSON does
        not hold, a control rate LeRobot cannot name); keep its spec for :meth:`write`.
        ``env`` is the registered (wrapped) env: the dataset stores its Gymnasium spec."""
        from coopmanip.envs.teleop_env import coop_env

        self.spec = _json_spec(env)
        if self.fmt == "lerobot":
            _lerobot_fps(float(coop_env(env).control_dt))

    def write(self, eps: list[_Episode], env: Any, scene: str, *, author: str | None = None,
              what: str = "") -> RecordResult:
        """Write the episodes; ``env`` is the env they ran in, wrapped or not (its spaces and
        task; the spec is the one :meth:`check_env` kept, or ``env``'s)."""
        import mujoco

        import coopmanip
        from coopmanip.envs.teleop_env import coop_env

        if not eps:
            raise ConfigError("no episode with a step to write")
        if self.spec is None:
            self.check_env(env)
        spec = self.spec
        base = coop_env(env)
        task_keys = _task_keys(env)
        description = (f"coopmanip {self.task} ({spec.id}), scene {scene}, base fidelity "
                       f"{self.base_fidelity}, operator {self.label}, {what}. Actions are the "
                       "operator's commands (mode id, axes, grips); infos hold the mode label, "
                       "termination reason, phase and reward terms.")
        requirements = [f"coopmanip=={coopmanip.__version__}", f"mujoco=={mujoco.__version__}"]
        if self.fmt == "minari":
            _write_minari(self.minari, self.out, self.did, eps, env, spec, description,
                          self.label, author, requirements)
        else:
            _write_lerobot(self.out / self.did, eps, env.observation_space,
                           float(base.control_dt), _task_text(self.task), task_keys,
                           f"coopmanip {scene}")
        successes = sum(bool(ep.rows[-1]["is_success"]) for ep in eps)
        return RecordResult(self.did, self.out / self.did, self.out, len(eps),
                            sum(len(ep.actions) for ep in eps), successes,
                            tuple(ep.seed for ep in eps))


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
                 progress=show, ray=ray_option(args.ray), workers=args.workers)
    if args.format == "lerobot":
        how = f"LeRobotDataset('{res.dataset_id}', root='{res.path}')"
    else:
        how = f"MINARI_DATASETS_PATH={res.out_dir} then minari.load_dataset('{res.dataset_id}')"
    print(f"recorded {res.episodes} episode(s), {res.steps} steps, {res.successes} "
          f"successful; load: {how}")
    print(f"{res.dataset_id} {res.path}")
    return 0


def add_cli(subparsers: Any) -> None:
    """Register the ``record`` sub-command (``func``: args -> exit code)."""
    p = subparsers.add_parser(
        "record", help="record an operator's episodes as a dataset (Minari or LeRobot; extra "
                       "datasets)",
        description="Run an operator on a task and write a Minari or LeRobot dataset under "
                    "--out. The last line printed is the dataset's id and its folder, "
                    "separated by a space.")
    p.add_argument("--operator", required=True,
                   help="scripted, random, or a model .zip written by `coopmanip train` (never "
                        "one from a source you do not trust: model files hold pickles)")
    p.add_argument("--task", required=True, help="transport, carry, reorient (a registered "
                                                 "task with a Gymnasium id)")
    p.add_argument("--episodes", type=positive_int, required=True)
    p.add_argument("--format", choices=FORMATS, default="minari",
                   help="minari (default; HDF5, OUT/ID/data) or lerobot (LeRobot's v3.0 "
                        "layout, Parquet: OUT/ID/meta and OUT/ID/data; load it with "
                        "LeRobotDataset(ID, root=OUT/ID))")
    p.add_argument("--out", required=True,
                   help="the datasets folder (Minari's local folder; the LeRobot dataset's "
                        "folder is OUT/ID)")
    p.add_argument("--seed", type=int, default=0, help="first reset seed (default 0)")
    p.add_argument("--base-fidelity", choices=("ideal", "gait"), default="ideal")
    p.add_argument("--scene", default=None,
                   help="a preset or a scene file (.yaml) (default: paper-real)")
    p.add_argument("--dataset-id", default=None,
                   help="Minari id (default coopmanip/TASK/OPERATOR-FIDELITY-vK, the first "
                        "free K) or LeRobot repo id (default coopmanip/TASK_OPERATOR_FIDELITY, "
                        "then ..._vK, the first free K)")
    p.add_argument("--episode-steps", type=positive_int, default=None,
                   help="time limit [control steps] (default: the task id's)")
    add_ray_options(p)
    p.set_defaults(func=_cmd_record)


__all__ = ["DEVICES", "FORMATS", "IMPLEMENTED_FORMATS", "LEROBOT_CODEBASE_VERSION",
           "DatasetTarget", "EpisodeRecorder", "LeRobotFiles", "RecordResult", "add_cli", "load",
           "load_lerobot", "record"]
