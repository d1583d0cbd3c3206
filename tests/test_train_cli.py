"""`coopmanip train` / `eval` as people see them: the steps run, the defaults named, the log."""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import pytest

pytest.importorskip("stable_baselines3")

from coopmanip.cli import _build_parser  # noqa: E402
from coopmanip.learning.rl import train  # noqa: E402
from coopmanip.policies.agents import DEFAULT_ACTION, make_spec  # noqa: E402


def _short(tmp_path, steps, n_envs=2, **kw):
    kw = {"eval_every": 0, "episode_steps": 5, "vec_env": "dummy", "progress": False, **kw}
    return train("carry", "ppo", steps=steps, n_envs=n_envs, out=tmp_path, **kw)


def test_a_short_run_trains_the_steps_asked_not_a_whole_default_rollout(tmp_path, capsys):
    assert _short(tmp_path / "a", 10).timesteps == 10  # was 32: two rollouts of 16
    assert _short(tmp_path / "b", 7, n_envs=1).timesteps == 7
    # what cannot be split into whole rollouts is rounded up, and said
    res = _short(tmp_path / "c", 11)
    assert res.timesteps == 12
    assert "training 12 steps, not 11" in capsys.readouterr().out


def test_periodic_evaluation_without_a_success_prints_no_nan(tmp_path, capsys):
    res = _short(tmp_path, 4, eval_every=2, eval_episodes=1, episode_steps=3, progress=True)
    assert res.evals and all(e["success_rate"] == 0 for e in res.evals)
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if line.startswith("[eval]")]
    assert lines and all("time to goal - (no success)" in line for line in lines), out
    assert "nan" not in out.lower()


def _help_of(parser: argparse.ArgumentParser, command: str, option: str) -> str:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return next(a.help for a in sub.choices[command]._actions if option in a.option_strings)


def test_train_action_help_names_the_default_each_task_really_uses():
    text = " ".join(_help_of(_build_parser(), "train", "--action").split())
    env = gym.make("coopmanip/Carry-v0", scene="paper-real", base_fidelity="ideal")
    try:
        used = make_spec(env, "carry").action
    finally:
        env.close()
    assert used == DEFAULT_ACTION["carry"]
    for task, action in DEFAULT_ACTION.items():
        assert f"{action} for {task}" in text, text


def test_periodic_evaluation_runs_while_the_training_goes_on(tmp_path):
    """The evaluations run in a process of their own: training episodes finish between an
    evaluation's start and its end, at more steps than it was made at; each evaluation's
    snapshot is kept, and the best one is the best model."""
    import csv

    from coopmanip.learning.rl import train

    res = train("carry", "ppo", steps=1024, n_envs=2, out=tmp_path, eval_every=256,
                eval_episodes=2, episode_steps=40, vec_env="dummy", progress=False, seed=1)
    assert [e["timesteps"] for e in res.evals] == [256, 512, 768, 1024]
    rows = list(csv.DictReader((tmp_path / "episodes.csv").open()))
    overlapped = [e for e in res.evals
                  if any(e["wall_s"] < float(r["wall_s"]) < e["done_wall_s"]
                         and int(r["timesteps"]) > e["timesteps"] for r in rows)]
    assert overlapped, (res.evals, rows[:5])
    assert sorted(p.name for p in (tmp_path / "evals").glob("*.zip")) == [
        "step_1024.zip", "step_256.zip", "step_512.zip", "step_768.zip"]
    best = max(res.evals, key=lambda e: e["success_rate"])
    assert (tmp_path / "best_model.zip").read_bytes() == (
        tmp_path / "evals" / f"step_{best['timesteps']}.zip").read_bytes()
    info = json.loads((tmp_path / "train.json").read_text())
    assert info["learn_steps_per_s"] >= info["steps_per_s"] > 0


def test_training_logs_through_sb3s_logger_and_plot_training_draws_them(tmp_path):
    import csv

    from cli_harness import run_cli

    res = _short(tmp_path, 2048, eval_every=1024, eval_episodes=1, episode_steps=20)
    rows = list(csv.DictReader((tmp_path / "logs" / "progress.csv").open()))
    # a row per rollout; an update's losses are in the next rollout's row
    assert len(rows) == 2 and [int(float(r["time/total_timesteps"])) for r in rows] == [
        1024, res.timesteps]
    assert float(rows[-1]["train/value_loss"]) > 0
    proc = run_cli("plot-training", str(tmp_path), "--out", str(tmp_path / "curves.png"))
    assert proc.returncode == 0, proc.stderr
    png = tmp_path / "curves.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    proc = run_cli("plot-training", str(tmp_path / "nothing"))
    assert proc.returncode == 2 and "not a training run" in proc.stderr


def test_the_periodic_evaluation_process_runs_at_the_lowest_cpu_priority():
    """A real evaluation process: its niceness is the lowest priority there is (19), so that it
    runs in the env workers' idle time rather than taking their cores."""
    import os

    from coopmanip.learning.rl import EVAL_NICE, _Evaluator

    mine = os.nice(0)
    ev = _Evaluator("carry", "ideal", 5, 1, 0, background=True)
    try:
        assert ev.pool.submit(os.nice, 0).result(timeout=120) == min(19, mine + EVAL_NICE) == 19
    finally:
        ev.close()
    assert os.nice(0) == mine  # the training process keeps its own priority


def test_a_model_trained_on_another_team_keeps_it_and_is_evaluated_there(tmp_path):
    """``train(scene=...)``: the model's spec names the team, ``evaluate`` runs the model on it
    by default (the three-robot policy cannot run on paper-real's two), and refuses a team of
    another shape by name."""
    from coopmanip.errors import ConfigError
    from coopmanip.learning.rl import evaluate
    from coopmanip.policies.agents import read_spec

    res = _short(tmp_path, 8, n_envs=1, scene="trio")
    spec = read_spec(res.model)
    assert (spec.scene, spec.n_robots) == ("trio", 3)
    assert json.loads((tmp_path / "train.json").read_text())["settings"]["scene"] == "trio"
    out = evaluate(res.model, episodes=1, max_episode_steps=3)
    assert len(out.episodes) == 1 and out.episodes[0].steps == 3
    with pytest.raises(ConfigError, match="trained on trio.*scene 'paper-real'"):
        evaluate(res.model, episodes=1, max_episode_steps=3, scene="paper-real")


def test_train_and_eval_on_a_scene_file_from_the_command_line(tmp_path):
    """``coopmanip train --scene FILE`` as a real process: the model keeps the file's absolute
    path, so ``coopmanip eval`` from another folder runs it on that team; a moved file is
    named; ``--algo bc`` refuses ``--scene`` (its team is its dataset's)."""
    import shutil

    from cli_harness import ROOT, run_cli

    team = tmp_path / "team"
    shutil.copytree(ROOT / "examples" / "menagerie_style", team)
    proc = run_cli("train", "--task", "carry", "--scene", "team/team.yaml", "--steps", "8",
                   "--n-envs", "1", "--eval-every", "0", "--episode-steps", "4",
                   "--no-progress", "--out", "run", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    from coopmanip.policies.agents import read_spec

    spec = read_spec(tmp_path / "run" / "model.zip")
    assert spec.scene == str((team / "team.yaml").resolve())
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    proc = run_cli("eval", str(tmp_path / "run" / "model.zip"), "--episodes", "1",
                   "--episode-steps", "3", cwd=elsewhere)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "| carry | ideal | 1 |" in proc.stdout and "time limit 1" in proc.stdout, proc.stdout
    shutil.move(str(team), str(tmp_path / "moved"))
    proc = run_cli("eval", str(tmp_path / "run" / "model.zip"), "--episodes", "1", cwd=elsewhere)
    assert proc.returncode == 2 and "which is not there" in proc.stderr, proc.stderr[-500:]
    proc = run_cli("train", "--task", "carry", "--algo", "bc", "--scene", "trio", "--out",
                   "bc", cwd=tmp_path)
    assert proc.returncode == 2 and "record the dataset on the team" in proc.stderr
