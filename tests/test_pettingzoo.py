"""One agent per robot: the team as a PettingZoo ParallelEnv, checked by PettingZoo's own API
test, with real physics underneath."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from coopmanip.errors import ConfigError  # noqa: E402
from coopmanip.pettingzoo import parallel_env  # noqa: E402


def test_pettingzoos_parallel_api_test_passes():
    from pettingzoo.test import parallel_api_test

    env = parallel_env("carry", scene="paper-sim", base_fidelity="ideal", max_episode_steps=30)
    parallel_api_test(env, num_cycles=40)
    env.close()


def test_transport_runs_as_agents_too():
    """Every registered task with a Gymnasium id is offered: Transport's phases run with one
    agent per robot, and PettingZoo's API test passes on it."""
    from pettingzoo.test import parallel_api_test

    from coopmanip.envs.tasks import env_ids

    assert {"carry", "reorient", "teleop", "transport"} <= set(env_ids())
    env = parallel_env("transport", base_fidelity="ideal", max_episode_steps=30)
    parallel_api_test(env, num_cycles=30)
    env.close()


def test_each_agent_drives_its_own_robot():
    """From a free start, agent r1 pushes its EE up and r2 sends nothing: r1's hand rises by
    the commanded rate, r2's stays; every agent sees the shared object and gets the team's
    reward."""
    import dataclasses

    from coopmanip.models.config import scene_preset

    # a free start: the hands do not hold the object, so each may move alone
    free = dataclasses.replace(scene_preset("fixed-pair"), start="free")
    env = parallel_env("teleop", scene=free, max_episode_steps=100)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"r1", "r2"} and obs["r1"]["agent"] == 0 and obs["r2"]["agent"] == 1
    assert np.array_equal(obs["r1"]["object_pos"], obs["r2"]["object_pos"])
    z0 = obs["r1"]["ee_pos"][:, 2].copy()
    up = {"base": np.zeros(3), "ee": np.array([0, 0, 1.0, 0, 0, 0]), "grip": 0}
    still = {"base": np.zeros(3), "ee": np.zeros(6), "grip": 0}
    for _ in range(20):  # 1 s at 0.1 m/s
        obs, rew, term, trunc, info = env.step({"r1": up, "r2": still})
        assert rew["r1"] == rew["r2"]
    dz = obs["r1"]["ee_pos"][:, 2] - z0
    assert 0.06 < dz[0] < 0.11, dz
    assert abs(dz[1]) < 0.01, dz
    env.close()


def test_bad_agent_actions_name_what_is_wrong():
    env = parallel_env("carry", scene="paper-sim", base_fidelity="ideal")
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="unknown agents"):
        env.step({"r9": {}})
    with pytest.raises(ConfigError, match="'base'"):
        env.step({"r1": {"base": np.zeros(3)}})
    with pytest.raises(ConfigError, match="unknown task 'fly'; valid: .*transport"):
        parallel_env("fly")
    env.close()


def test_the_example_runs_the_agents_to_the_episodes_end():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "pettingzoo_team.py"
    spec = importlib.util.spec_from_file_location("pettingzoo_team", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    res = mod.main(steps=20)
    assert 0 < res["steps"] <= 20 and np.isfinite(res["return"])
