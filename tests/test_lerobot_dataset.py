"""Recording operators' episodes as LeRobot datasets (``record(..., fmt='lerobot')``, the
``datasets`` extra's pyarrow): what each frame keeps against the same episodes run directly,
the v3.0 layout's metadata, the CLI, and LeRobot's own ``LeRobotDataset`` loading the folder."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyarrow", reason="the datasets extra is not installed: "
                                      "pip install -e '.[datasets]'")

import pyarrow.compute as pc  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
from cli_harness import run_cli as _cli  # noqa: E402

from coopmanip.envs.session import Session  # noqa: E402
from coopmanip.envs.teleop_env import coop_env  # noqa: E402
from coopmanip.envs.transport import PHASES  # noqa: E402
from coopmanip.errors import ConfigError  # noqa: E402
from coopmanip.learning import datasets  # noqa: E402
from coopmanip.policies.baselines import scripted_operator  # noqa: E402

SEEDS = (0, 1)


def _run_directly(seeds: tuple[int, ...]) -> list[dict]:
    """The ground truth: the scripted operator on the env, episode by episode (the loop of
    ``coopmanip.learning.bc.collect``), keeping what it observed and sent and what the env
    returned."""
    env = Session(scene="paper-real", task="transport", base_fidelity="ideal").make_env(wrap=True)
    op = scripted_operator(env)
    out = []
    try:
        for s in seeds:
            obs, info = env.reset(seed=s)
            op.reset(obs, info)
            ep: dict = {"obs": [], "mode": [], "axes": [], "grip": [], "reward": [],
                        "term": [], "trunc": [], "phase": [], "mode_label": [], "success": []}
            while True:
                action = op.act(obs).action
                ep["obs"].append(obs)
                ep["phase"].append(info["phase"])
                ep["mode"].append(int(action["mode"]))
                ep["axes"].append(np.asarray(action["axes"], np.float32))
                ep["grip"].append(np.asarray(action["grip"]))
                obs, r, term, trunc, info = env.step(action)
                ep["reward"].append(float(r))
                ep["term"].append(bool(term))
                ep["trunc"].append(bool(trunc))
                ep["mode_label"].append(info["mode_label"])
                ep["success"].append(bool(info["is_success"]))
                if term or trunc:
                    break
            ep["termination"] = info["termination"]
            ep["control_dt"] = coop_env(env).control_dt
            ep["obs_keys"] = list(env.observation_space.spaces)
            out.append(ep)
    finally:
        op.close()
        env.close()
    return out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two scripted Transport episodes at ideal (reset seeds 0 and 1) as a LeRobot dataset."""
    out = tmp_path_factory.mktemp("lerobot")
    res = datasets.record("scripted", "transport", 2, out, fmt="lerobot")
    return res, out


def _episode(frames, k: int) -> dict:
    """Episode ``k``'s frames, column by column."""
    return frames.filter(pc.equal(frames["episode_index"], k)).to_pydict()


def test_frames_hold_what_the_same_episodes_give_run_directly(recorded):
    res, out = recorded
    assert res.dataset_id == "coopmanip/transport_scripted_ideal"
    assert res.path == out / res.dataset_id and res.out_dir == out
    assert res.episodes == 2 and res.seeds == SEEDS
    root = res.path
    for rel in ("meta/info.json", "meta/stats.json", "meta/tasks.parquet",
                "meta/episodes/chunk-000/file-000.parquet", "data/chunk-000/file-000.parquet"):
        assert (root / rel).is_file(), rel
    frames = pq.read_table(root / "data" / "chunk-000" / "file-000.parquet")
    truth = _run_directly(SEEDS)
    assert res.steps == frames.num_rows == sum(len(t["mode"]) for t in truth)
    assert res.successes == sum(t["success"][-1] for t in truth) == 2
    index = 0
    for k, t in enumerate(truth):
        ep = _episode(frames, k)
        n = len(t["mode"])
        assert 50 < n < 1200 and len(ep["frame_index"]) == n  # ~400 steps a scripted Transport
        # the command exactly as sent: its parts, and the one float32 vector
        assert ep["action.mode"] == t["mode"]
        assert np.array_equal(np.asarray(ep["action.axes"], np.float32), np.stack(t["axes"]))
        assert np.array_equal(ep["action.grip"], np.stack(t["grip"]))
        action = np.asarray(ep["action"], np.float32)
        assert action.shape == (n, 9)
        assert np.array_equal(action[:, 0], t["mode"])
        assert np.array_equal(action[:, 1:7], np.stack(t["axes"]))
        assert np.array_equal(action[:, 7:], np.stack(t["grip"]).astype(np.float32))
        # what the step returned, exactly (float64)
        assert ep["next.reward"] == t["reward"]
        assert ep["next.done"] == [a or b for a, b in zip(t["term"], t["trunc"])]
        assert ep["next.truncated"] == t["trunc"] and not any(t["trunc"])
        assert ep["next.success"] == t["success"] and ep["next.success"][-1]
        assert ep["next.termination"] == [""] * (n - 1) + [t["termination"]]
        assert ep["mode_label"] == t["mode_label"]
        assert "4 bimanual r1+r2" in ep["mode_label"]
        terms = [k for k in ep if k.startswith("next.reward_terms.")]
        assert {"next.reward_terms.reach", "next.reward_terms.success"} <= set(terms)
        assert np.allclose(np.sum([ep[k] for k in terms], axis=0), t["reward"])
        # the observation each action was chosen on: per key exactly, and flattened (float32)
        state = np.asarray(ep["observation.state"], np.float32)
        col = 0
        for key in t["obs_keys"]:  # the observation space's order
            want = np.stack([np.asarray(o[key]).reshape(-1) for o in t["obs"]])
            got = np.asarray(ep[f"observation.{key}"]).reshape(n, -1)
            assert np.array_equal(got, want), key
            assert np.array_equal(state[:, col:col + want.shape[1]], want.astype(np.float32))
            col += want.shape[1]
        assert col == state.shape[1]
        # the phase (Transport's info) at each frame's observation, and its index there
        assert ep["phase"] == t["phase"] and ep["phase"][0] == "reach"
        assert [PHASES[i] for i in ep["observation.phase"]] == ep["phase"]
        # LeRobot's bookkeeping columns
        assert ep["frame_index"] == list(range(n))
        assert ep["index"] == list(range(index, index + n))
        assert set(ep["task_index"]) == {0}
        assert np.allclose(ep["timestamp"], np.arange(n) * t["control_dt"], atol=1e-5)
        index += n


def test_metadata_counts_match_the_frames(recorded):
    res, _ = recorded
    files = datasets.load_lerobot(res.path)
    info = json.loads((res.path / "meta" / "info.json").read_text())
    assert files.info == info
    assert info["codebase_version"] == "v3.0"
    assert info["fps"] == 20  # 1 / control_dt
    assert info["total_episodes"] == 2 and info["total_frames"] == res.steps
    assert info["total_tasks"] == 1 and info["splits"] == {"train": "0:2"}
    assert info["video_path"] is None
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    feats = info["features"]
    assert set(feats) == set(files.frames.column_names)
    assert feats["action"] == {"dtype": "float32", "shape": [9], "names": [
        "mode", *(f"axes[{i}]" for i in range(6)), "grip[0]", "grip[1]"]}
    assert feats["action.mode"]["dtype"] == "int64" and feats["action.axes"]["shape"] == [6]
    assert feats["observation.state"]["shape"] == [len(feats["observation.state"]["names"])]
    assert feats["phase"]["dtype"] == "string" and feats["next.done"]["dtype"] == "bool"
    eps = files.episodes.to_pydict()
    assert eps["episode_index"] == [0, 1] and eps["seed"] == list(SEEDS)
    assert eps["success"] == [True, True]
    assert sum(eps["length"]) == res.steps
    assert eps["dataset_from_index"] == [0, eps["length"][0]]
    assert eps["dataset_to_index"] == [eps["length"][0], res.steps]
    assert eps["tasks"] == [[files.tasks[0]]] * 2 and files.tasks[0].startswith("transport")
    # stats: LeRobot's per feature (not for strings), over every frame
    assert files.stats["action"]["count"] == [res.steps]
    assert np.allclose(files.stats["action.axes"]["max"],
                       np.max(np.asarray(files.frames["action.axes"].to_pylist()), axis=0))
    assert "phase" not in files.stats and "q99" in files.stats["next.reward"]
    assert eps["stats/action/count"] == [[n] for n in eps["length"]]
    # the tasks table names its task strings as pandas' index (LeRobot reads it with pandas)
    schema = pq.read_schema(res.path / "meta" / "tasks.parquet")
    assert schema.pandas_metadata["index_columns"] == ["task"]


def test_tasks_read_back_with_pandas_indexed_by_task(recorded):
    pd = pytest.importorskip("pandas", reason="pandas is not installed (LeRobot reads "
                                              "meta/tasks.parquet with it)")
    res, _ = recorded
    tasks = pd.read_parquet(res.path / "meta" / "tasks.parquet")
    assert list(tasks.index) == list(datasets.load_lerobot(res.path).tasks)
    assert list(tasks["task_index"]) == [0] and tasks.iloc[0].name.startswith("transport")


_LEROBOT_CHECK = r"""
import json, sys
from lerobot.datasets.lerobot_dataset import LeRobotDataset
ds = LeRobotDataset(sys.argv[1], root=sys.argv[2])
item = ds[3]
print(json.dumps({"len": len(ds), "episodes": ds.num_episodes, "fps": ds.fps,
                  "features": sorted(ds.features), "task": item["task"],
                  "action": item["action"].tolist(), "phase": item["phase"],
                  "episode_index": int(item["episode_index"]), "index": int(item["index"])}))
"""


def test_lerobot_loads_it_with_its_own_loader(recorded):
    """LeRobot's ``LeRobotDataset`` in this interpreter, else in the one named by
    ``COOPMANIP_LEROBOT_PYTHON`` (LeRobot pins its own torch and numpy, so it usually lives in
    a venv of its own)."""
    res, _ = recorded
    other = os.environ.get("COOPMANIP_LEROBOT_PYTHON")
    if importlib.util.find_spec("lerobot") is not None:
        proc = subprocess.run([sys.executable, "-c", _LEROBOT_CHECK, res.dataset_id,
                               str(res.path)], capture_output=True, text=True, timeout=300)
    elif other:
        proc = subprocess.run([other, "-c", _LEROBOT_CHECK, res.dataset_id, str(res.path)],
                              capture_output=True, text=True, timeout=300,
                              env=dict(os.environ, HF_HUB_OFFLINE="1"))
    else:
        pytest.skip("lerobot is not installed: pip install lerobot (Python 3.12; LeRobot 0.4.x "
                    "on 3.10/3.11), or set COOPMANIP_LEROBOT_PYTHON to a Python that has it")
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    files = datasets.load_lerobot(res.path)
    assert got["len"] == res.steps and got["episodes"] == 2 and got["fps"] == 20
    assert got["features"] == sorted(files.info["features"])
    assert got["task"] == files.tasks[0]
    row = files.frames.slice(3, 1).to_pydict()
    assert np.allclose(got["action"], row["action"][0])
    assert got["phase"] == row["phase"][0] and (got["episode_index"], got["index"]) == (0, 3)


def test_record_cli_writes_lerobot_and_prints_the_id_and_path_last(tmp_path):
    out = tmp_path / "sets"
    proc = _cli("record", "--operator", "scripted", "--task", "transport", "--episodes", "2",
                "--episode-steps", "6", "--format", "lerobot", "--out", str(out), "--seed", "7")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    did, path = lines[-1].split(" ", 1)
    assert did == "coopmanip/transport_scripted_ideal"
    assert Path(path) == out.resolve() / did
    assert f"LeRobotDataset('{did}', root='{path}')" in lines[-2]
    files = datasets.load_lerobot(path)
    assert files.info["total_episodes"] == 2 and files.info["total_frames"] == 12
    assert files.episodes.column("seed").to_pylist() == [7, 8]
    frames = files.frames.to_pydict()
    # cut by --episode-steps: the last frame of each episode is truncated (and so done)
    assert frames["next.truncated"] == ([False] * 5 + [True]) * 2
    assert frames["next.done"] == frames["next.truncated"]
    assert frames["index"] == list(range(12)) and frames["episode_index"] == [0] * 6 + [1] * 6
    # the same command again gets the next free name, never overwriting the first
    again = _cli("record", "--operator", "scripted", "--task", "transport", "--episodes", "1",
                 "--episode-steps", "3", "--format", "lerobot", "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert again.stdout.strip().splitlines()[-1].split(" ", 1)[0] == did + "_v1"
    assert datasets.load_lerobot(path).info["total_frames"] == 12
    assert sorted(p.name for p in (out / "coopmanip").iterdir()) == [
        "transport_scripted_ideal", "transport_scripted_ideal_v1"]  # no partial folder left


def test_record_lerobot_refuses_bad_ids_before_running(tmp_path):
    with pytest.raises(ConfigError, match="malformed.*namespace/name"):
        datasets.record("scripted", "transport", 1, tmp_path, fmt="lerobot",
                        dataset_id="no-namespace")
    with pytest.raises(ConfigError, match="malformed"):
        datasets.record("scripted", "transport", 1, tmp_path, fmt="lerobot",
                        dataset_id="a/../b")
    assert list(tmp_path.iterdir()) == []  # nothing written
    (tmp_path / "me" / "mine").mkdir(parents=True)
    with pytest.raises(ConfigError, match="already exists"):
        datasets.record("scripted", "transport", 1, tmp_path, fmt="lerobot",
                        dataset_id="me/mine")
    assert list((tmp_path / "me" / "mine").iterdir()) == []


def test_load_lerobot_refuses_a_folder_that_is_not_one(tmp_path):
    with pytest.raises(ConfigError, match="not a LeRobot dataset folder"):
        datasets.load_lerobot(tmp_path)
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(json.dumps({"codebase_version": "v2.1"}))
    with pytest.raises(ConfigError, match="'v2.1'.*reads 'v3.0' only"):
        datasets.load_lerobot(tmp_path)


def test_a_task_without_phases_and_a_random_operator(tmp_path):
    res = datasets.record("random", "carry", 1, tmp_path, fmt="lerobot", max_episode_steps=4)
    assert res.dataset_id == "coopmanip/carry_random_ideal" and res.steps == 4
    files = datasets.load_lerobot(res.path)
    assert "phase" not in files.info["features"]  # Carry keeps no phase
    assert files.tasks[0].startswith("carry: ")
    assert files.frames.column("next.truncated").to_pylist() == [False] * 3 + [True]


def test_episodes_past_a_data_files_size_go_to_the_next_file(tmp_path, monkeypatch):
    monkeypatch.setattr(datasets, "_LEROBOT_FILE_MB", 1e-4)  # ~100 bytes: a file an episode
    res = datasets.record("scripted", "transport", 3, tmp_path, fmt="lerobot",
                          max_episode_steps=5)
    data = sorted(p.relative_to(res.path).as_posix() for p in res.path.glob("data/*/*"))
    assert data == [f"data/chunk-000/file-00{i}.parquet" for i in range(3)]
    files = datasets.load_lerobot(res.path)
    eps = files.episodes.to_pydict()
    assert eps["data/file_index"] == [0, 1, 2] and eps["data/chunk_index"] == [0, 0, 0]
    assert eps["dataset_from_index"] == [0, 5, 10]
    assert files.frames.column("index").to_pylist() == list(range(15))
