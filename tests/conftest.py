"""Test-wide setup: headless rendering and single-threaded BLAS, before anything imports MuJoCo;
and the packages that embed LLVM (torch's triton) loaded before anything makes a software GL
context (a renderer, dm_control's import, RLlib's), as coopmanip's own renderers do: the other
order crashes the process."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from coopmanip._gl import load_llvm_packages  # noqa: E402

load_llvm_packages()
