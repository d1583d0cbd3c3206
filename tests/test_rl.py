"""RL: policy specs, baselines, a short end-to-end training run, safe model loading, the CLI."""

from __future__ import annotations

import argparse
import base64
import dataclasses
import json
import math
import pickle
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from team_harness import TruePoses

pytest.importorskip("stable_baselines3")

import coopmanip.learning.rl  # noqa: E402
from coopmanip.errors import ConfigError, CoopManipError  # noqa: E402
from coopmanip.learning.rl import add_cli, evaluate, make_env, run_episodes, train  # noqa: E402
from coopmanip.policies.agents import (  # noqa: E402
    SPEC_ENTRY,
    AgentOperator,
    PolicySpec,
    check_model_file,
    decode_action,
    encode_observation,
    load_model,
    make_spec,
    read_spec,
    rotation_error,
)
from coopmanip.policies.baselines import (  # noqa: E402
    LinearCarry,
    RandomOperator,
    ScriptedCarry,
    ScriptedReorient,
)

#: the PPO model README's RL table evaluates (100% on 50 Carry episodes, ideal and gait)
SHIPPED = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "rl_carry_ppo.zip"


@pytest.fixture(scope="module")
def carry_env():
    env = make_env("carry", "ideal", max_episode_steps=400)
    yield env
    env.close()


class _TrueEnd(gym.Wrapper):
    """Records how each episode ended, on the ground truth: the object's planar pose read from
    MjData against the episode's goal, beside what the env said."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.ends: list[dict] = []
        u = env.unwrapped
        self._body = u.layout.object_body
        self._poses = TruePoses(u.model, [self._body])
        self._goal = np.zeros(3)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._goal = np.array(obs["goal"], dtype=float)
        return obs, info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        if term or trunc:
            p = self._poses.planar(self.env.unwrapped.data)[self._body]
            self.ends.append({"dist": float(np.hypot(*(p[:2] - self._goal[:2]))),
                              "yaw": abs(math.remainder(p[2] - self._goal[2], 2 * math.pi)),
                              "success": bool(info["is_success"]),
                              "termination": info["termination"],
                              "fidelity": info["fidelity"]})
        return obs, r, term, trunc, info


def _evaluate_with_truth(model, **kwargs):
    """``coopmanip.learning.rl.evaluate`` (what ``coopmanip eval MODEL`` runs: the model file's
    check, its spec, ``load_model``, ``AgentOperator``, ``run_episodes``), with the env it makes
    wrapped in :class:`_TrueEnd`. Returns the result and the episodes' true ends."""
    made: list[_TrueEnd] = []
    real = coopmanip.learning.rl.make_env

    def make_env_with_truth(*a, **k):
        made.append(_TrueEnd(real(*a, **k)))
        return made[-1]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(coopmanip.learning.rl, "make_env", make_env_with_truth)
        res = evaluate(model, **kwargs)
    assert len(made) == 1
    return res, made[0].ends


@pytest.fixture(scope="module")
def shipped_ideal():
    """The shipped PPO model on 5 seeded Carry episodes at ``ideal`` (the seeds README's table
    starts with)."""
    return _evaluate_with_truth(SHIPPED, episodes=5, base_fidelity="ideal", seed=0)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A short PPO run on Carry: 2 envs, a few thousand steps, evaluations and checkpoints."""
    out = tmp_path_factory.mktemp("ppo")
    res = train("carry", "ppo", steps=2048, n_envs=2, out=out, eval_every=1024,
                eval_episodes=1, episode_steps=60, vec_env="dummy", progress=False, seed=3)
    return res


# ---------------------------------------------------------------------------------- specs


def _carry_obs(obj_xy, obj_yaw, goal, bases):
    q = np.array([math.cos(obj_yaw / 2), 0.0, 0.0, math.sin(obj_yaw / 2)])
    c, s = math.cos(obj_yaw), math.sin(obj_yaw)
    dx, dy = goal[0] - obj_xy[0], goal[1] - obj_xy[1]
    dyaw = (goal[2] - obj_yaw + math.pi) % (2 * math.pi) - math.pi
    return {"object_pos": np.array([*obj_xy, 0.64]), "object_quat": q,
            "goal_delta": np.array([c * dx + s * dy, -s * dx + c * dy, dyaw]),
            "base_pose": np.asarray(bases, dtype=float), "grasped": np.ones(2, np.int8),
            "mode": 9}


def test_carry_encoding_is_invariant_to_moving_the_whole_scene(carry_env):
    spec = make_spec(carry_env, "carry")
    bases = [[-0.72, 0.0, 0.0], [0.82, 0.0, math.pi]]
    a = encode_observation(spec, _carry_obs((0.0, 0.0), 0.0, (1.2, -0.5, 0.3), bases))
    # the same situation, rotated by 1 rad about the world origin and shifted
    th, t = 1.0, np.array([2.0, -1.0])
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])

    def move(x, y, yaw):
        p = R @ np.array([x, y]) + t
        return [p[0], p[1], yaw + th]

    b = encode_observation(spec, _carry_obs(move(0, 0, 0)[:2], th, move(1.2, -0.5, 0.3),
                                            [move(*p) for p in bases]))
    assert a.shape == (spec.obs_size,) == (13,)
    assert np.allclose(a, b, atol=1e-5)
    assert np.allclose(a[:3], [1.2 / 2, -0.5 / 2, 0.3], atol=1e-6)  # goal offset first


def test_decode_maps_each_action_kind_to_its_axes(carry_env):
    spec = make_spec(carry_env, "carry", action="formation")
    act = decode_action(spec, np.array([0.5, -0.25, 2.0]), mode_id=9)
    assert act["mode"] == 9
    assert np.allclose(act["axes"], [0.5, -0.25, 0, 0, 0, 1.0])  # clipped to full stick
    assert carry_env.action_space.contains(act)
    bim = make_spec(carry_env, "carry", action="bimanual")
    assert np.allclose(decode_action(bim, np.array([0.1, 0.2, 0.3]), 8)["axes"],
                       [0, 0, 0, 0.1, 0.2, 0.3])
    disc = make_spec(carry_env, "carry", action="discrete")
    d = decode_action(disc, np.array([4, 2, 0]), 0)
    assert d["mode"] == 4 and np.allclose(d["axes"], [0, 0, -1, 0, 0, 0])
    assert disc.obs_size == 13 + 11  # the current mode, one-hot
    with pytest.raises(ConfigError, match="shape"):
        decode_action(spec, np.zeros(6), 9)


def test_object_action_moves_the_leader_so_the_object_gets_the_velocity(carry_env):
    spec = make_spec(carry_env, "carry")
    assert (spec.action, spec.leader, spec.base_limits) == ("object", 0, (0.3, 0.15, 0.4))
    # the leader 0.72 m behind the object, both heading along world x
    obs = _carry_obs((0.0, 0.0), 0.0, (1.0, 0.0, 0.0), [[-0.72, 0, 0], [0.82, 0, math.pi]])
    assert np.allclose(decode_action(spec, np.array([1.0, 0, 0]), 9, obs)["axes"],
                       [1, 0, 0, 0, 0, 0])
    # turning the object in place: the leader must slide right at 0.72 m x the yaw rate,
    # beyond its 0.15 m/s limit, so all axes are scaled down together
    turn = decode_action(spec, np.array([0, 0, 1.0]), 9, obs)["axes"]
    w = 0.4 / (0.72 * 0.4 / 0.15)
    assert np.allclose(turn, [0, -1, 0, 0, 0, w / 0.4], atol=1e-6)
    # the same command for an object turned by 90 degrees: the object's forward is world y
    obs90 = _carry_obs((0.0, 0.0), math.pi / 2, (0, 1, 0), [[0, -0.72, math.pi / 2],
                                                           [0, 0.82, -math.pi / 2]])
    assert np.allclose(decode_action(spec, np.array([1.0, 0, 0]), 9, obs90)["axes"],
                       [1, 0, 0, 0, 0, 0], atol=1e-6)
    with pytest.raises(ConfigError, match="needs the observation"):
        decode_action(spec, np.zeros(3), 9)


def test_spec_round_trips_through_json_and_rejects_bad_fields(carry_env):
    spec = make_spec(carry_env, "carry", algo="sac", net_arch=(32, 16))
    assert PolicySpec.from_json(spec.to_json()) == spec
    with pytest.raises(ConfigError, match="PolicySpec fields"):
        PolicySpec.from_json(json.dumps({**json.loads(spec.to_json()), "evil": 1}))
    with pytest.raises(ConfigError, match="valid actions"):
        make_spec(carry_env, "carry", action="joystick")


def test_rotation_error_is_the_rotation_between_the_quaternions():
    q0 = np.array([1.0, 0, 0, 0])
    ang = 0.4
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    g = np.array([math.cos(ang / 2), *(math.sin(ang / 2) * axis)])
    assert np.allclose(rotation_error(q0, g), ang * axis)
    assert np.allclose(rotation_error(g, g), 0.0)
    assert np.allclose(rotation_error(q0, -g), ang * axis)  # q and -q are one rotation


# ---------------------------------------------------------------------------------- baselines


def test_scripted_carry_reaches_the_goal_without_overloading_the_grasps(carry_env):
    res = run_episodes(carry_env, ScriptedCarry(carry_env), episodes=3, seed=11)
    assert res.success_rate == 1.0, res.terminations()
    assert res.falls == 0
    assert res.peak_force[1] < 60.0  # below the grasps' slip limit
    for e in res.episodes:
        assert e.time_s < 20.0


def test_scripted_reorient_turns_the_object_to_the_goal():
    env = make_env("reorient", "ideal")
    try:
        res = run_episodes(env, ScriptedReorient(env), episodes=3, seed=5)
    finally:
        env.close()
    assert res.success_rate == 1.0, res.terminations()


def test_random_operator_sends_valid_actions_reproducibly(carry_env):
    obs, _ = carry_env.reset(seed=0)
    a = [RandomOperator(carry_env, seed=7).act(obs).action for _ in range(2)]
    assert carry_env.action_space.contains(a[0])
    assert np.array_equal(a[0]["axes"], a[1]["axes"])
    assert not np.allclose(a[0]["axes"][[0, 1, 5]], 0.0)
    assert np.allclose(a[0]["axes"][[2, 3, 4]], 0.0)  # the formation mode's unused axes


def test_linear_carry_is_its_formula_on_ppos_observation_and_action(carry_env):
    """The untrained linear rule: clip(10 dx, 10 dy, 5 dyaw) of the encoded goal offset, sent
    as PPO's 'object' action; it reaches the goal of a seeded episode."""
    from coopmanip.geometry import wrap_angle
    from coopmanip.learning.rl import make_operator

    op = make_operator("linear", carry_env)
    assert isinstance(op, LinearCarry)
    spec = make_spec(carry_env, "carry", "object")
    mode = [m.label for m in carry_env.unwrapped.modes].index(spec.mode)
    obs, info = carry_env.reset(seed=4)
    op.reset(obs, info)
    unsaturated = 0
    while True:
        gd = np.asarray(obs["goal_delta"], dtype=float)
        a = np.clip([10 * gd[0] / 2.0, 10 * gd[1] / 2.0, 5 * wrap_angle(gd[2])], -1.0, 1.0)
        unsaturated += bool(np.all(np.abs(a) < 1.0))
        want = decode_action(spec, a, mode, obs)
        got = op.act(obs).action
        assert got["mode"] == mode == want["mode"]
        assert np.allclose(got["axes"], want["axes"], atol=1e-5)
        assert np.allclose(got["axes"][[2, 3, 4]], 0.0) and np.all(got["grip"] == 1)
        obs, _, term, trunc, info = carry_env.step(got)
        if term or trunc:
            break
    assert info["is_success"], info["termination"]
    assert unsaturated > 0  # the linear part was exercised, not only the clip


def test_the_baselines_need_a_task():
    with pytest.raises(ConfigError, match="needs a task"):
        evaluate("scripted", episodes=1)


# ---------------------------------------------------------------------------------- training


def test_short_training_run_saves_a_model_that_loads_back(trained, carry_env):
    out = trained.out
    assert trained.model == out / "model.zip" and trained.model.is_file()
    assert trained.timesteps >= 2048
    spec = read_spec(trained.model)
    assert (spec.task, spec.algo, spec.action) == ("carry", "ppo", "object")
    # the periodic evaluations ran, and their best policy and checkpoints were saved
    assert [e["timesteps"] for e in trained.evals][:2] == [1024, 2048]
    assert (out / "best_model.zip").is_file()
    assert sorted(p.name for p in (out / "checkpoints").glob("*.zip")) == [
        "step_1024.zip", "step_2048.zip"]
    rows = (out / "episodes.csv").read_text().splitlines()
    assert rows[0].startswith("timesteps,return,length,success")
    assert len(rows) - 1 >= 2048 // 60 - 2  # episodes of 60 steps, 2 envs
    settings = json.loads((out / "train.json").read_text())
    assert settings["timesteps"] == trained.timesteps and settings["steps_per_s"] > 0

    # coopmanip's loader (no unpickling) gives the same policy as SB3's own loader
    from stable_baselines3 import PPO

    ours, _ = load_model(trained.model)
    theirs = PPO.load(trained.model, device="cpu")
    x = np.random.default_rng(0).normal(size=(5, spec.obs_size)).astype(np.float32)
    assert np.allclose(ours.predict(x, deterministic=True)[0],
                       theirs.predict(x, deterministic=True)[0])


def test_a_trained_agent_plugs_in_as_an_operator(trained, carry_env):
    from stable_baselines3 import PPO

    op = AgentOperator(trained.model, carry_env)
    theirs = PPO.load(trained.model, device="cpu")
    obs, _ = carry_env.reset(seed=1)
    for _ in range(5):
        act = op.act(obs).action
        assert carry_env.action_space.contains(act)
        assert act["mode"] == 9  # the formation mode
        # the operator's command is the policy's action on this observation (SB3's own
        # loader), through the spec's encoding and decoding
        a, _ = theirs.predict(encode_observation(op.spec, obs), deterministic=True)
        np.testing.assert_allclose(act["axes"], decode_action(op.spec, a, 9, obs)["axes"],
                                   atol=1e-6)
        obs, *_ = carry_env.step(act)


def test_the_shipped_model_carries_the_object_to_the_goal(shipped_ideal):
    # README: 100% of 50 episodes at ideal; measured here 5 of 5 (seeds 0-4), 3.6-8.8 s each,
    # peak internal force 11-21 N
    res, ends = shipped_ideal
    assert len(res.episodes) == len(ends) == 5
    assert all(e["fidelity"] == "ideal" for e in ends)
    reached = [e for e in ends if e["success"]]
    assert len(reached) >= 4, res.terminations()
    # the env's success is the world's: the object's true pose is within the task's
    # tolerances of the goal (0.15 m, 0.2 rad; the task judges the tracker's estimate, so 5 mm
    # for its noise and latency; measured 0.140-0.149 m, under 0.03 rad)
    for e in reached:
        assert e["dist"] < 0.155 and e["yaw"] < 0.2, e
    assert res.falls == 0 and not any(e.termination for e in res.episodes), res.terminations()
    assert all(e.time_s < 20.0 for e in res.episodes if e.success)
    assert res.peak_force[1] < 40.0  # well below the grasps' 60 N slip limit


def test_the_shipped_model_transfers_to_the_gait_bases(shipped_ideal):
    # README: 100% at gait, the policy never saw it; seed 0 measured 8.55 s (7.65 s at ideal),
    # peak internal force 13.2 N (13.8 N at ideal; 21.3 N at gait with welds 4 times stiffer,
    # 34.5 N before the formation commands were scaled to what the follower can follow)
    res, ends = _evaluate_with_truth(SHIPPED, episodes=1, base_fidelity="gait", seed=0)
    assert ends[0]["fidelity"] == "gait"
    assert ends[0]["success"] and ends[0]["dist"] < 0.155 and ends[0]["yaw"] < 0.2, ends
    assert res.falls == 0
    ideal = shipped_ideal[0].episodes[0]
    assert res.episodes[0].peak_force < 20.0 and ideal.peak_force < 20.0, (res.episodes[0],
                                                                          ideal)


def test_evaluate_refuses_a_model_on_another_task(trained):
    with pytest.raises(ConfigError, match="trained on task 'carry'"):
        evaluate(trained.model, task="reorient", episodes=1)


def test_sac_on_reorient_trains_and_loads(tmp_path):
    res = train("reorient", "sac", steps=300, n_envs=1, out=tmp_path, eval_every=0,
                episode_steps=50, vec_env="dummy", progress=False,
                hyper={"learning_starts": 100, "batch_size": 32})
    model, spec = load_model(res.model)
    assert (spec.task, spec.algo, spec.action) == ("reorient", "sac", "bimanual")
    env = make_env("reorient", "ideal")
    try:
        obs, _ = env.reset(seed=0)
        act = AgentOperator(model, env, spec=spec).act(obs).action
    finally:
        env.close()
    assert env.action_space.contains(act) and np.allclose(act["axes"][:3], 0.0)


def test_train_rejects_bad_values_by_name(tmp_path):
    with pytest.raises(ConfigError, match="valid algos"):
        train("carry", "dqn", out=tmp_path)
    with pytest.raises(ConfigError, match="steps must be an integer"):
        train("carry", steps=0, out=tmp_path)
    with pytest.raises(ConfigError, match="valid base_fidelitys"):
        train("carry", base_fidelity="real", out=tmp_path)


# ---------------------------------------------------------------------------------- model files


class _Payload:
    """Unpickling this creates a file: proof that a pickle ran."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self):
        return (Path.touch, (Path(self.path),))


def _rewrite(src: Path, dst: Path, data: dict | None = None, drop: str | None = None) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            if name == drop:
                continue
            body = zin.read(name)
            if name == "data" and data is not None:
                body = json.dumps(data).encode()
            zout.writestr(name, body)


def test_model_paths_that_are_not_model_zips_are_refused(tmp_path, trained):
    with pytest.raises(ConfigError, match="no such file"):
        check_model_file(tmp_path / "missing.zip")
    text = tmp_path / "model.zip"
    text.write_text("not a zip")
    with pytest.raises(ConfigError, match="not a zip file"):
        check_model_file(text)
    other = tmp_path / "other.zip"
    with zipfile.ZipFile(other, "w") as z:
        z.writestr("readme.txt", "hello")
    with pytest.raises(ConfigError, match="without stable-baselines3's 'data'"):
        check_model_file(other)
    plain = tmp_path / "plain_sb3.zip"
    _rewrite(trained.model, plain, drop=SPEC_ENTRY)
    with pytest.raises(ConfigError, match="not written by `coopmanip train`"):
        load_model(plain)


def test_a_pickled_field_coopmanip_does_not_know_is_never_unpickled(tmp_path, trained):
    marker = tmp_path / "pwned"
    with zipfile.ZipFile(trained.model) as z:
        data = json.loads(z.read("data"))
    payload = base64.b64encode(pickle.dumps(_Payload(str(marker)))).decode()
    evil = tmp_path / "evil.zip"
    _rewrite(trained.model, evil, data={**data, "surprise": {":serialized:": payload}})
    with pytest.raises(ConfigError, match="refusing to unpickle"):
        load_model(evil)
    # a known pickled field is replaced, not unpickled, so a payload there cannot run either
    sneaky = tmp_path / "sneaky.zip"
    _rewrite(trained.model, sneaky, data={**data, "lr_schedule": {":serialized:": payload}})
    model, _ = load_model(sneaky)
    assert model is not None
    assert not marker.exists()


def _cli(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="coopmanip")
    add_cli(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(list(argv))
    return args.func(args)


def test_cli_eval_refuses_a_file_that_is_not_a_model(tmp_path):
    bad = tmp_path / "weights.pkl"
    bad.write_bytes(pickle.dumps({"a": 1}))
    with pytest.raises(CoopManipError, match="not a zip file.*never load one"):
        _cli("eval", str(bad), "--episodes", "1")


def test_cli_eval_prints_the_table_and_writes_json(tmp_path, capsys, trained):
    out = tmp_path / "eval.json"
    assert _cli("eval", str(trained.model), "--episodes", "1", "--episode-steps", "20",
                "--json", str(out)) == 0
    text = capsys.readouterr().out
    assert "| success |" in text and "model.zip | carry | ideal | 1 |" in text
    rec = json.loads(out.read_text())
    # the CLI wrote what the evaluation measured: the same episode, evaluated again, gives
    # the same record (seeded and deterministic), and the table shows its success rate
    again = evaluate(trained.model, episodes=1, max_episode_steps=20)
    assert rec["records"] == [dataclasses.asdict(e) for e in again.episodes]
    assert rec["success_rate"] == again.success_rate
    assert f"| {100 * again.success_rate:.0f}% |" in text


def test_a_scripted_policy_drives_the_teleop_loop_like_a_person():
    """One operator interface: the teleop loop a gamepad uses runs a scripted policy as it is,
    and the recorded session replays to the same trajectory."""
    from coopmanip.envs.session import Session
    from coopmanip.experiments.teleop import run_teleop
    from coopmanip.policies.operator import Command, Operator

    session = Session(scene="paper-real", task="carry", base_fidelity="ideal", seed=4)
    seen: list = []

    def make(env):
        op = ScriptedCarry(env)
        assert isinstance(op, Operator)
        act = op.act

        def watched(obs=None):
            cmd = act(obs)
            assert isinstance(cmd, Command)
            seen.append(cmd.action["mode"])
            return cmd

        op.act = watched
        return op

    res = run_teleop(session, make, duration=30.0, realtime=False)
    assert set(seen) == {9}  # the formation mode, chosen by the policy
    assert res.episodes >= 2  # the goal was reached: the episode ended and a new one began
    assert len(res.trajectories[0].t) - 1 < 600  # well inside the 30 s


def test_cli_eval_of_the_scripted_baseline_writes_a_video(tmp_path, capsys):
    video = tmp_path / "carry.mp4"
    try:
        code = _cli("eval", "scripted", "--task", "carry", "--episodes", "1",
                    "--episode-steps", "6", "--video", str(video))
    except Exception as exc:  # no offscreen GL on this machine
        if "EGL" in str(exc) or "OpenGL" in str(exc) or "gl" in type(exc).__name__.lower():
            pytest.skip(f"no offscreen rendering here: {exc}")
        raise
    assert code == 0
    assert video.is_file() and video.stat().st_size > 1000
    assert "| scripted | carry | ideal | 1 |" in capsys.readouterr().out
