"""Shared control: a policy drives, a person takes over at any moment and hands back, without a
jump (the EE targets move by the incoming command only), judged on ground-truth localisation
(the tracker's noise moves the targets by a millimetre or two every step, handed over or not)."""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.controllers.coupling import RateLimits
from coopmanip.envs.session import Session
from coopmanip.errors import ConfigError
from coopmanip.policies.baselines import scripted_operator
from coopmanip.policies.devices import GamepadOperator, VirtualGamepad
from coopmanip.policies.shared import SharedControl


def test_takeover_and_handback_move_the_targets_by_the_command_only():
    env = Session(task="transport", base_fidelity="ideal", localisation="ground-truth"
                  ).make_env()
    robots = tuple(r.name for r in env.layout.robots)
    # the right stick up for 10 polls from poll 60: the z axis at full stick
    pad = VirtualGamepad([(60, {"righty": -1.0}, []), (70, {"righty": 0.0}, [])])
    op = SharedControl(scripted_operator(env), GamepadOperator(env.modes, robots, pad),
                       release_steps=10)
    obs, info = env.reset(seed=0)
    op.reset(obs, info)
    dt, rate = env.control_dt, RateLimits().ee_linear
    prev, prev_mode, log = None, None, []
    for k in range(1200):
        cmd = op.act(obs)
        obs, _, term, trunc, info = env.step(cmd.action)
        targets = info["ee_targets"]
        log.append((k, op.driver, cmd.events, int(cmd.action["mode"]), cmd.action["axes"].copy(),
                    prev, targets, prev_mode))
        prev, prev_mode = targets, int(cmd.action["mode"])
        if term or trunc:
            break
    env.close()
    take = [e for e in log if "takeover" in e[2]]
    back = [e for e in log if "handback" in e[2]]
    assert [e[0] for e in take] == [60] and [e[0] for e in back] == [79]
    assert all(e[1] == "person" for e in log[60:79]) and log[59][1] == "policy"
    for k, _, _, mode, axes, before, after, mode_before in (take[0], back[0]):
        assert mode == mode_before  # the hand-over keeps the mode in force
        for name in robots:
            if before[name] is None or after[name] is None:
                continue
            moved = float(np.linalg.norm(after[name] - before[name]))
            allowed = float(np.linalg.norm(axes[:3])) * rate * dt  # the command's own motion
            assert moved <= allowed + 1e-3, (k, name, moved, allowed)
    # the takeover really moved the arm by the person's command, and the policy then finished
    assert np.linalg.norm(take[0][6]["r2"] - take[0][5]["r2"]) == pytest.approx(rate * dt,
                                                                               abs=1e-4)
    assert info["is_success"], info["termination"] or info["phase"]


def test_shared_control_needs_a_device_and_a_positive_release():
    env = Session(task="transport", base_fidelity="ideal").make_env()
    try:
        with pytest.raises(ConfigError, match="gamepad or keyboard"):
            SharedControl(scripted_operator(env), scripted_operator(env))
        pad = GamepadOperator(env.modes, ("r1", "r2"), VirtualGamepad())
        with pytest.raises(ConfigError, match="release_steps"):
            SharedControl(scripted_operator(env), pad, release_steps=0)
    finally:
        env.close()


def test_teleop_cli_with_a_driving_policy_and_a_person(tmp_path):
    """``coopmanip teleop --operator scripted --task transport`` as a process: the policy drives
    and the virtual pad's stick takes over for half a second."""
    import os
    import subprocess
    import sys

    events = tmp_path / "pad.yaml"
    events.write_text("end: 4.0\nevents:\n  - {time: 2.0, set: {righty: -1.0}}\n"
                      "  - {time: 2.5, set: {righty: 0.0}}\n")
    record = tmp_path / "s.yaml"
    proc = subprocess.run(
        [sys.executable, "-m", "coopmanip.cli", "teleop", "--device", "virtual", "--input",
         str(events), "--task", "transport", "--operator", "scripted", "--fidelity", "ideal",
         "--localisation", "ground-truth", "--record", str(record)],
        env=dict(os.environ, OPENBLAS_NUM_THREADS="1", MUJOCO_GL="egl"), capture_output=True,
        text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-1500:] + proc.stderr[-3000:]
    assert "80 control steps in 1 episode(s)" in proc.stdout
    import yaml

    steps = yaml.safe_load(record.read_text())["steps"]
    assert any(s.get("axes") == {"z": 1.0} for s in steps)  # the person's half second
    assert any(s.get("mode", "").startswith("1 arm") for s in steps)  # the policy's modes
    # the recorded session names its task and replays to the same trajectory
    from coopmanip.experiments.replay import replay
    from coopmanip.experiments.trajectory import max_difference, read_csv
    from coopmanip.policies.script import load_script

    script = load_script(record)
    assert script.task == "transport"
    out = replay(script, tmp_path / "out", progress=False, plots=False)
    recorded = read_csv(tmp_path / "s_trajectory.csv")
    assert max_difference(recorded, out.trajectory) <= 1e-9
