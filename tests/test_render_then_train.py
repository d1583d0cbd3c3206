"""Rendering offscreen and then training in one process.

Mesa's software GL (behind ``MUJOCO_GL=egl`` without a GPU driver) and triton (imported by
torch's optimisers through torch._dynamo) each load their own LLVM; the one loaded second used to
crash the process. The sequence runs in a child process so that a crash is a failed test, not a
dead test run.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("stable_baselines3")

SCRIPT = textwrap.dedent("""
    import sys
    import gymnasium as gym
    import numpy as np
    import coopmanip  # noqa: F401  (registers the ids)
    from coopmanip.learning.rl import train

    env = gym.make("coopmanip/Carry-v0", base_fidelity="ideal", render_mode="rgb_array",
                   width=96, height=64)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 96, 3), frame.shape
    assert frame.std() > 1.0, "blank frame"
    assert "torch" not in sys.modules or "triton" in sys.modules
    res = train("carry", "ppo", steps=64, n_envs=1, out=sys.argv[1], eval_every=0,
                vec_env="dummy", hyper={"n_steps": 32, "batch_size": 32}, progress=False)
    frame2 = env.render()
    assert frame2.shape == frame.shape
    env.close()
    print("OK", res.timesteps)
""")


def test_render_then_train_in_one_process(tmp_path):
    env = dict(os.environ, MUJOCO_GL="egl", OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path / "run")], env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, (
        f"exit {proc.returncode} (a negative exit is the signal that killed it)\n"
        f"{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    assert "OK" in proc.stdout
    assert (tmp_path / "run" / "model.zip").is_file()


def test_prepare_software_gl_loads_triton_first():
    """With triton installed, the offscreen renderer loads it before its first GL context."""
    pytest.importorskip("triton")
    code = ("import os; os.environ['MUJOCO_GL']='egl'; import sys; "
            "from coopmanip.render import prepare_software_gl; "
            "print(prepare_software_gl(), 'triton' in sys.modules, prepare_software_gl())")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["('triton',)", "True", "()"]
