"""Behaviour cloning of the mode-choosing operator: demonstrations, the hybrid policy, model
files that load without unpickling, and the record -> train -> eval loop as processes."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("torch")

from coopmanip.envs.session import Session  # noqa: E402
from coopmanip.errors import ConfigError  # noqa: E402
from coopmanip.learning import bc  # noqa: E402
from coopmanip.policies.baselines import scripted_operator  # noqa: E402


@pytest.fixture(scope="module")
def env():
    e = Session(task="transport", base_fidelity="ideal").make_env(wrap=True)
    yield e
    e.close()


@pytest.fixture(scope="module")
def demos(env):
    return bc.collect(env, scripted_operator(env), 2, seed=100)


def test_demonstrations_hold_what_the_expert_saw_and_sent(env, demos):
    assert demos.episodes == 2 and demos.successes == 2
    assert len(demos) > 600 and demos.obs.shape[0] == len(demos)
    # the expert switches modes as a person would: arms one by one, then the team
    labels = [env.unwrapped.modes[m].label for m in np.unique(demos.mode)]
    assert {"4 bimanual r1+r2", "5 bases r1+r2 with object"} <= set(labels)
    assert any(lb.startswith("1 arm") for lb in labels)
    assert set(np.unique(demos.grip)) == {0.0, 1.0}


def test_the_hybrid_policy_learns_the_expert_commands_and_saves_without_pickles(env, demos,
                                                                                 tmp_path):
    res = bc.train_bc(demos, env, tmp_path / "m", steps=1500, seed=0)
    assert res.mode_accuracy > 0.95 and res.grip_accuracy > 0.95 and res.axes_rmse < 0.2
    # the weights are a plain tensor dict (torch.load(weights_only=True) reads them)
    import torch

    state = torch.load(tmp_path / "m" / bc.WEIGHTS_FILE, weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    spec = json.loads((tmp_path / "m" / bc.SPEC_FILE).read_text())
    assert spec["task"] == "transport" and len(spec["mode_labels"]) == len(env.unwrapped.modes)
    # the operator sends the policy's most likely command on the expert's own observations
    op = bc.BCOperator(tmp_path / "m", env)
    obs, info = env.reset(seed=100)
    expert = scripted_operator(env)
    expert.reset(obs, info)
    agree = 0
    for _ in range(60):
        a, b = op.act(obs).action, expert.act(obs).action
        agree += int(a["mode"] == b["mode"] and np.array_equal(a["grip"], b["grip"]))
        assert env.action_space.contains(a)
        obs, *_ = env.step(b)
    assert agree >= 57


def test_a_model_that_is_not_ours_is_refused(env, demos, tmp_path):
    with pytest.raises(ConfigError, match="not a coopmanip BC model"):
        bc.load_bc(tmp_path)
    bc.train_bc(demos, env, tmp_path / "m", steps=10)
    spec = json.loads((tmp_path / "m" / bc.SPEC_FILE).read_text())
    (tmp_path / "m" / bc.SPEC_FILE).write_text(json.dumps({**spec, "format": "other"}))
    with pytest.raises(ConfigError, match="is not a coopmanip-bc"):
        bc.load_bc(tmp_path / "m")
    (tmp_path / "m" / bc.SPEC_FILE).write_text(json.dumps(spec))

    class Boom:  # a pickle that would run code when loaded
        def __reduce__(self):
            return (os.system, ("echo pwned > " + str(tmp_path / "pwned"),))

    (tmp_path / "m" / bc.WEIGHTS_FILE).write_bytes(pickle.dumps({"x": Boom()}))
    with pytest.raises(ConfigError, match="does not hold this policy's weights"):
        bc.load_bc(tmp_path / "m")
    assert not (tmp_path / "pwned").exists()


def test_dagger_labels_the_learners_own_states(env, demos, tmp_path):
    bc.train_bc(demos, env, tmp_path / "m", steps=200)
    corr = bc.collect_corrections(env, scripted_operator(env), bc.BCOperator(tmp_path / "m", env),
                                  1, seed=7, beta=0.0)
    assert len(corr) > 0 and corr.obs.shape[1] == demos.obs.shape[1]
    both = bc.merge(demos, corr)
    assert len(both) == len(demos) + len(corr) and both.episodes == demos.episodes + 1


def test_record_train_eval_loop_as_processes(tmp_path):
    pytest.importorskip("minari")
    envv = dict(os.environ, OPENBLAS_NUM_THREADS="1", MUJOCO_GL="egl")

    def cli(*args):
        proc = subprocess.run([sys.executable, "-m", "coopmanip.cli", *args], env=envv,
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
        return proc.stdout.strip().splitlines()

    last = cli("record", "--operator", "scripted", "--task", "transport", "--episodes", "2",
               "--format", "minari", "--out", str(tmp_path / "ds"))[-1]
    dataset = last.split()[-1]
    # the dataset reloads to what collecting the same episodes gives
    env = Session(task="transport", base_fidelity="ideal").make_env(wrap=True)
    try:
        direct = bc.collect(env, scripted_operator(env), 2, seed=0)
        loaded = bc.from_dataset(dataset, env)
        one = bc.from_dataset(dataset, env, episodes=1)
    finally:
        env.close()
    assert np.array_equal(direct.obs, loaded.obs) and np.array_equal(direct.mode, loaded.mode)
    assert np.array_equal(direct.axes, loaded.axes) and np.array_equal(direct.grip, loaded.grip)
    out = cli("train", "--task", "transport", "--algo", "bc", "--dataset", dataset,
              "--out", str(tmp_path / "run"), "--bc-steps", "300", "--demos", "1")
    assert out[-1].startswith("trained BC") and "mode accuracy" in out[-1]
    first = next(ln for ln in out if ln.startswith("demonstrations:"))
    assert first == f"demonstrations: 1 episode(s), {len(one)} steps" and len(one) < len(loaded)
    # the trained model records as an operator, like any other
    rec = cli("record", "--operator", str(tmp_path / "run"), "--task", "transport",
              "--episodes", "1", "--episode-steps", "20", "--out", str(tmp_path / "ds2"))
    assert rec[-1].split()[0] == "coopmanip/transport/run-ideal-v0"
    table = "\n".join(cli("eval", str(tmp_path / "run"), "--episodes", "1",
                          "--episode-steps", "40"))
    assert "| bc | transport | ideal | 1 |" in table
