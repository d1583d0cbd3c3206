"""Recording operators' episodes as Minari datasets (the ``datasets`` extra): what each step
keeps, loading from a local folder, and the round trip through ``recover_environment``
(LeRobot datasets: test_lerobot_dataset.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("minari", reason="the datasets extra is not installed: "
                                     "pip install -e '.[datasets]'")
pytest.importorskip("h5py", reason="Minari's HDF5 storage needs h5py: "
                                   "pip install -e '.[datasets]'")

import minari  # noqa: E402
from cli_harness import run_cli as _cli  # noqa: E402

from coopmanip.envs.session import Session  # noqa: E402
from coopmanip.envs.transport import PHASES  # noqa: E402
from coopmanip.errors import ConfigError, UnknownNameError  # noqa: E402
from coopmanip.learning import datasets  # noqa: E402
from coopmanip.policies.baselines import scripted_operator  # noqa: E402
from coopmanip.policies.operator import Command  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


class Logged:
    """An operator that passes another's commands on and keeps a copy of each."""

    def __init__(self, inner):  # noqa: ANN001
        self.inner = inner
        self.sent: list[list[dict]] = []

    def reset(self, obs, info=None):  # noqa: ANN001, ANN201
        self.sent.append([])
        self.inner.reset(obs, info)

    def act(self, obs=None):  # noqa: ANN001, ANN201
        cmd = self.inner.act(obs)
        self.sent[-1].append({k: np.array(v, copy=True) for k, v in cmd.action.items()})
        return Command(cmd.action, cmd.events)

    def close(self):  # noqa: ANN201
        self.inner.close()


@pytest.fixture(scope="module")
def transport(tmp_path_factory):
    """Two scripted Transport episodes at ideal, recorded through an Operator instance."""
    out = tmp_path_factory.mktemp("datasets")
    probe = Session(task="transport", base_fidelity="ideal").make_env(wrap=True)
    op = Logged(scripted_operator(probe))
    res = datasets.record(op, "transport", 2, out, seed=3, base_fidelity="ideal")
    probe.close()
    return res, op, out


def test_record_writes_what_the_operator_sent_and_minari_loads_it(transport, monkeypatch):
    res, op, out = transport
    assert res.dataset_id == "coopmanip/transport/logged-ideal-v0"
    assert res.path == out / res.dataset_id and (res.path / "data").is_dir()
    assert res.episodes == 2 and res.seeds == (3, 4)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(out))
    ds = minari.load_dataset(res.dataset_id)
    assert ds.total_episodes == 2
    assert ds.total_steps == res.steps == sum(len(s) for s in op.sent)
    meta = list(ds.storage.get_episode_metadata([0, 1]))
    assert [m["seed"] for m in meta] == [3, 4]
    for ep, sent in zip(ds.iterate_episodes(), op.sent):
        n = len(sent)
        assert len(ep) == n and 50 < n < 1200  # a scripted Transport takes ~400 steps
        assert np.array_equal(ep.actions["mode"], [int(a["mode"]) for a in sent])
        assert np.array_equal(ep.actions["axes"], np.stack([a["axes"] for a in sent]))
        assert np.array_equal(ep.actions["grip"], np.stack([a["grip"] for a in sent]))
        assert ep.actions["axes"].dtype == np.float32
        # N steps, N + 1 observations and infos (the first from reset)
        assert ep.observations["object_pos"].shape == (n + 1, 3)
        assert len(ep.infos["mode_label"]) == n + 1
        assert bool(ep.terminations[-1]) and not ep.terminations[:-1].any()
        assert not ep.truncations.any()
        # the mode label, the phase, the termination reason and the reward terms per step
        phases = [p.decode() for p in ep.infos["phase"]]
        assert phases[0] == "reach" and phases[-1] == "done"
        assert [PHASES[int(i)] for i in ep.observations["phase"]] == phases
        labels = [s.decode() for s in ep.infos["mode_label"]]
        assert "4 bimanual r1+r2" in labels and "5 bases r1+r2 with object" in labels
        assert all(t == b"" for t in ep.infos["termination"])
        assert bool(ep.infos["is_success"][-1])
        terms = ep.infos["reward_terms"]
        assert {"reach", "carry", "success", "time"} <= set(terms)
        total = sum(np.asarray(v) for v in terms.values())
        assert np.allclose(total[1:], ep.rewards) and total[0] == 0.0


def test_recovered_env_replays_the_recorded_observations_bit_for_bit(transport):
    res, _, _ = transport
    ds = datasets.load(res.path)
    env = ds.recover_environment()
    try:
        assert env.spec.id == "coopmanip/Transport-v0"
        assert env.spec.kwargs["base_fidelity"] == "ideal"
        # reset with each episode's recorded seed (Minari's episode metadata)
        seeds = [m["seed"] for m in ds.storage.get_episode_metadata(range(ds.total_episodes))]
        assert seeds == list(res.seeds)
        for ep, s in zip(ds.iterate_episodes(), seeds):
            obs, _ = env.reset(seed=s)
            for k in obs:
                assert np.array_equal(obs[k], ep.observations[k][0]), k
            for t in range(len(ep)):
                obs, r, term, trunc, _ = env.step({k: ep.actions[k][t] for k in ep.actions})
                for k in obs:
                    assert np.array_equal(obs[k], ep.observations[k][t + 1]), (k, t)
                assert r == ep.rewards[t]
                assert (term, trunc) == (ep.terminations[t], ep.truncations[t])
    finally:
        env.close()


def test_record_refuses_what_it_cannot_write(tmp_path):
    with pytest.raises(UnknownNameError, match="format 'rlds'.*'minari', 'lerobot'"):
        datasets.record("scripted", "transport", 1, tmp_path, fmt="rlds")
    from coopmanip.models.config import scene_preset

    with pytest.raises(ConfigError, match="a preset's name or a scene file.*got a SceneConfig"):
        datasets.record("scripted", "transport", 1, tmp_path, scene=scene_preset("paper-real"))
    with pytest.raises(ConfigError, match="neither 'scripted', 'random', a model zip file "
                                          "nor a BC model folder"):
        datasets.record("scriptd", "transport", 1, tmp_path)
    with pytest.raises(ConfigError, match="teleop --device gamepad --task transport --dataset"):
        datasets.record("gamepad", "transport", 1, tmp_path)
    with pytest.raises(UnknownNameError, match="task"):
        datasets.record("scripted", "transprot", 1, tmp_path)
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_record_cli_prints_the_id_and_path_last(tmp_path):
    out = tmp_path / "sets"
    proc = _cli("record", "--operator", "scripted", "--task", "transport", "--episodes", "2",
                "--episode-steps", "15", "--format", "minari", "--out", str(out), "--seed", "7")
    assert proc.returncode == 0, proc.stderr
    did, path = proc.stdout.strip().splitlines()[-1].split(" ", 1)
    assert did == "coopmanip/transport/scripted-ideal-v0"
    assert Path(path) == out.resolve() / did
    ds = datasets.load(path)
    assert ds.total_episodes == 2 and ds.total_steps == 30
    for ep in ds.iterate_episodes():
        assert bool(ep.truncations[-1]) and len(ep) == 15  # cut by --episode-steps
    assert [m["seed"] for m in ds.storage.get_episode_metadata([0, 1])] == [7, 8]
    # the same command again gets the next free version, never overwriting the first
    again = _cli("record", "--operator", "scripted", "--task", "transport", "--episodes", "1",
                 "--episode-steps", "5", "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert again.stdout.strip().splitlines()[-1].split(" ", 1)[0].endswith("scripted-ideal-v1")
    assert datasets.load(path).total_steps == 30


def test_record_cli_refuses_an_unknown_format_with_exit_code_2(tmp_path):
    proc = _cli("record", "--operator", "scripted", "--task", "transport", "--episodes", "1",
                "--format", "rlds", "--out", str(tmp_path / "x"))
    assert proc.returncode == 2
    assert "invalid choice: 'rlds'" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x").exists()


def test_record_runs_a_model_zip_as_the_operator(tmp_path):
    pytest.importorskip("stable_baselines3", reason="the rl extra is not installed")
    model = ROOT / "benchmarks" / "results" / "rl_carry_ppo.zip"
    res = datasets.record(model, "carry", 1, tmp_path, max_episode_steps=12)
    assert res.dataset_id == "coopmanip/carry/rl_carry_ppo-ideal-v0"
    ep = datasets.load(res.path)[0]
    assert len(ep) == 12 and bool(ep.truncations[-1])
    # the learned policy drives the group-5 formation mode with moving sticks
    assert set(ep.actions["mode"]) == {9} and np.abs(ep.actions["axes"]).max() > 0.05


def test_a_dataset_recorded_on_a_scene_file_recovers_its_env_from_anywhere(tmp_path,
                                                                           monkeypatch):
    """The scene file is named relative to where record ran; the dataset keeps its absolute
    path, so recover_environment builds the same team from another working directory."""
    repo = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(repo)
    res = datasets.record("scripted", "carry", 1, tmp_path / "out",
                          scene="examples/menagerie_style/team.yaml")
    assert res.successes == 1
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "out"))
    ds = minari.load_dataset(res.dataset_id)
    assert ds.spec.env_spec.kwargs["scene"] == str(repo / "examples/menagerie_style/team.yaml")
    env = ds.recover_environment()
    env.reset(seed=0)
    assert env.unwrapped.cfg.name == "menagerie-pair"
    env.close()
    with pytest.raises(ConfigError, match="does not exist"):
        datasets.record("scripted", "carry", 1, tmp_path / "out", scene="no/such/team.yaml")
