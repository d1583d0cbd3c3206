"""Episodes over Ray workers: the same seeds give the same episodes as a run without Ray.

A real local Ray instance (2 CPUs), real envs in the worker processes, real datasets on disk.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from coopmanip.distributed import connect, pack_operator, unpack_operator  # noqa: E402
from coopmanip.errors import ConfigError  # noqa: E402
from coopmanip.learning.rl import evaluate  # noqa: E402


@pytest.fixture(scope="module")
def local_ray():
    if ray.is_initialized():
        ray.shutdown()
    connect(num_cpus=2)
    yield ray
    ray.shutdown()


@pytest.mark.parametrize("operator", ["scripted", "random"])
def test_eval_on_two_ray_workers_gives_the_episodes_of_a_run_without_ray(local_ray, operator):
    """Carry at ideal, four episodes: scripted (deterministic) and random (reseeded from each
    episode's seed) give the same records, step counts, returns and forces, in seed order."""
    kw = dict(task="carry", episodes=4, seed=7, max_episode_steps=60)
    serial = evaluate(operator, **kw)
    spread = evaluate(operator, ray=True, workers=2, **kw)
    assert [e.seed for e in spread.episodes] == [7, 8, 9, 10]
    assert spread.to_dict() == serial.to_dict()
    assert len({e.ret for e in serial.episodes}) > 1  # the seeds give different episodes


def test_an_episode_depends_on_its_seed_alone(local_ray):
    """The random operator's episode 9 is the same run alone as after episodes 7 and 8: what a
    worker ran before does not change it."""
    kw = dict(task="carry", max_episode_steps=40)
    alone = evaluate("random", episodes=1, seed=9, **kw).episodes[0]
    third = evaluate("random", episodes=3, seed=7, **kw).episodes[2]
    assert alone == third


def test_record_on_ray_writes_the_dataset_a_run_without_ray_writes(local_ray, tmp_path):
    from coopmanip.learning.datasets import load_lerobot, record

    kw = dict(episodes=3, seed=2, base_fidelity="ideal", fmt="lerobot", max_episode_steps=30)
    a = record("random", "carry", out_dir=tmp_path / "serial", **kw)
    b = record("random", "carry", out_dir=tmp_path / "ray", ray=True, workers=2, **kw)
    fa, fb = load_lerobot(a.path).frames, load_lerobot(b.path).frames
    assert fa.num_rows == fb.num_rows == a.steps == b.steps
    for col in ("action.axes", "action.mode", "observation.state", "next.reward",
                "episode_index"):
        if col in fa.column_names:
            assert fa.column(col).to_pylist() == fb.column(col).to_pylist(), col


def test_ray_options_refused_where_they_cannot_work(local_ray, tmp_path):
    with pytest.raises(ConfigError, match="without ray"):
        evaluate("scripted", task="carry", episodes=1, video=tmp_path / "v.mp4", ray=True)
    with pytest.raises(ConfigError, match="workers"):
        evaluate("scripted", task="carry", episodes=1, ray=True, workers=0)
    from coopmanip.learning.datasets import record
    from coopmanip.policies.baselines import ScriptedCarry

    with pytest.raises(ConfigError, match="with ray, the operator"):
        record(ScriptedCarry, "carry", 1, tmp_path, ray=True)


def test_a_model_file_travels_with_the_job(tmp_path):
    model = tmp_path / "m.zip"
    model.write_bytes(b"PK\x03\x04 not really")
    folder = tmp_path / "bc"
    (folder / "sub").mkdir(parents=True)
    (folder / "bc.json").write_text("{}")
    (folder / "sub" / "w.bin").write_bytes(b"\x00\x01")
    where = tmp_path / "worker"
    where.mkdir()
    assert pack_operator("scripted") == "scripted"
    got = unpack_operator(pack_operator(model), where)
    assert open(got, "rb").read() == model.read_bytes() and got != str(model)
    root = unpack_operator(pack_operator(folder), where)
    assert (where / "bc" / "sub" / "w.bin").read_bytes() == b"\x00\x01"
    assert json.loads((where / "bc" / "bc.json").read_text()) == {} and root.endswith("bc")


def test_the_cli_eval_with_ray_prints_the_same_table(tmp_path):
    """``coopmanip eval scripted --task carry --ray --workers 2`` in a process of its own (it
    starts and stops its own local Ray instance): the same JSON as without ``--ray``."""
    out = {}
    for name, extra in (("serial", []), ("ray", ["--ray", "--workers", "2"])):
        path = tmp_path / f"{name}.json"
        r = subprocess.run([sys.executable, "-m", "coopmanip.cli", "eval", "scripted",
                            "--task", "carry", "--episodes", "3", "--episode-steps", "40",
                            "--json", str(path), *extra], capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        out[name] = json.loads(path.read_text())
    assert out["ray"] == out["serial"]
    assert np.isclose(out["serial"]["peak_force_max_N"],
                      max(e["peak_force"] for e in out["serial"]["records"]))


def test_the_soak_on_ray_runs_what_it_runs_without(tmp_path):
    """``benchmarks/soak.py --ray --workers 2`` (two presets at once, in a process of its own
    with its own local Ray instance): every run's row is the one without Ray, but for its
    wall time."""
    from pathlib import Path

    soak = Path(__file__).resolve().parents[1] / "benchmarks" / "soak.py"
    rows = {}
    for name, extra in (("serial", []), ("ray", ["--ray", "--workers", "2"])):
        out = tmp_path / f"{name}.json"
        r = subprocess.run([sys.executable, str(soak), "--sim-seconds", "4",
                            "--episode-seconds", "2", "--presets", "fixed-pair,paper-sim",
                            "--fidelities", "ideal", "--out", str(out), *extra],
                           capture_output=True, text=True, timeout=300, cwd=soak.parent)
        assert r.returncode == 0, r.stderr[-2000:]
        rows[name] = [{k: v for k, v in row.items() if k not in ("wall_s", "rtf")}
                      for row in json.loads(out.read_text())["runs"]]
    assert [r["preset"] for r in rows["ray"]] == ["fixed-pair", "paper-sim"]
    assert rows["ray"] == rows["serial"] and all(r["steps"] == 80 for r in rows["ray"])
