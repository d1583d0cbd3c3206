"""The ``coopmanip`` command line as a user's process: what the CLI tests run it with."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, cwd: Path = ROOT, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -m coopmanip.cli ARGS`` in ``cwd``, headless (EGL), one BLAS thread, and
    without a ``MINARI_DATASETS_PATH`` of the caller's (datasets go where ``--out`` says)."""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), OPENBLAS_NUM_THREADS="1")
    env.pop("MINARI_DATASETS_PATH", None)
    return subprocess.run([sys.executable, "-m", "coopmanip.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)
