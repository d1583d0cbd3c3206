"""``coopmanip train --backend rllib``: RLlib's PPO on Ray env runners, on the same envs as
stable-baselines3, exported as plain arrays that ``coopmanip eval`` runs.

Real RLlib and a real local Ray instance of 2 CPUs, in a process of its own (torch's triton
and MuJoCo's software GL must load in that order: ``coopmanip._gl.check_llvm_order``); the
exported policy is then evaluated here, with numpy alone.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("ray.rllib", exc_type=ImportError)
pytest.importorskip("torch")

from coopmanip.errors import ConfigError  # noqa: E402
from coopmanip.learning.rllib import RLlibPolicy, train_rllib  # noqa: E402

# run in the training process: the exported policy against RLlib's own module, on 8 inputs
_COMPARE = """
import json, sys
import numpy as np, torch
from ray.rllib.core.rl_module.rl_module import RLModule
from coopmanip.learning.rllib import RLlibPolicy
out = sys.argv[1]
module = RLModule.from_checkpoint(out + "/rllib_checkpoint/learner_group/learner/rl_module"
                                  "/default_policy")
pol = RLlibPolicy(out + "/model")
x = np.random.default_rng(0).normal(size=(8, pol.spec.obs_size)).astype(np.float32)
with torch.no_grad():
    dist = module.forward_inference({"obs": torch.from_numpy(x)})["action_dist_inputs"]
mean = np.clip(dist.numpy()[:, : pol.n_act], -1.0, 1.0)
print(json.dumps({"max_diff": float(np.abs(pol.act(x) - mean).max())}))
"""


@pytest.fixture(scope="module")
def rllib_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rllib")
    # on the three-robot team: the env runners build the team the command names
    r = subprocess.run([sys.executable, "-m", "coopmanip", "train", "--backend", "rllib",
                        "--task", "carry", "--scene", "trio", "--steps", "2048", "--n-envs", "2",
                        "--out", str(out), "--episode-steps", "60", "--no-progress"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return out, r.stdout


def test_rllib_trains_on_two_env_runners_and_writes_an_unpickled_policy(rllib_run):
    out, stdout = rllib_run
    assert "with RLlib" in stdout and "coopmanip eval" in stdout
    info = json.loads((out / "train.json").read_text())
    assert info["backend"] == "rllib" and info["n_envs"] == 2 and info["timesteps"] >= 2048
    assert info["scene"] == "trio"
    assert info["iterations"] >= 2 and info["steps_per_s"] > 0
    rows = (out / "episodes.csv").read_text().splitlines()
    assert rows[0] == "iteration,timesteps,episodes,return_mean,wall_s" and len(rows) > 2
    with np.load(out / "model" / "weights.npz", allow_pickle=False) as z:
        shapes = [z[f"w{i}"].shape for i in range(3)]
    pol = RLlibPolicy(out / "model")
    assert (pol.spec.scene, pol.spec.n_robots) == ("trio", 3)
    assert shapes[0] == (64, pol.spec.obs_size) and shapes[1] == (64, 64)
    assert shapes[2][0] >= pol.n_act == 3
    assert (out / "rllib_checkpoint").is_dir()


def test_the_exported_policy_is_rllibs_own_deterministic_action(rllib_run):
    """The numpy forward pass gives the mean RLlib's module computes for the same inputs."""
    out, _ = rllib_run
    r = subprocess.run([sys.executable, "-c",
                        "from coopmanip._gl import check_llvm_order; check_llvm_order()\n"
                        + _COMPARE, str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout.strip().splitlines()[-1])["max_diff"] < 1e-5


def test_coopmanip_eval_runs_the_rllib_policy(rllib_run):
    """On the team it was trained on, by default (its three robots would not fit
    paper-real's two)."""
    from coopmanip.learning.rl import evaluate

    out, _ = rllib_run
    res = evaluate(out / "model", episodes=2, max_episode_steps=40)
    assert res.task == "carry" and len(res.episodes) == 2
    assert all(e.steps == 40 or e.termination for e in res.episodes)
    with pytest.raises(ConfigError, match="trained on trio"):
        evaluate(out / "model", episodes=1, scene="paper-real")


def test_rllib_refuses_what_it_does_not_train(tmp_path):
    with pytest.raises(ConfigError, match="carry or reorient"):
        train_rllib("transport", steps=10, out=tmp_path)
    with pytest.raises(ConfigError, match="n_envs"):
        train_rllib("carry", steps=10, n_envs=0, out=tmp_path)
    with pytest.raises(ConfigError, match="not an exported RLlib policy"):
        RLlibPolicy(tmp_path)
