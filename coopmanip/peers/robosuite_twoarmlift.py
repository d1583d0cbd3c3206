"""robosuite's TwoArmLift (two fixed Pandas, the default controller, 20 Hz) timed the way
``coopmanip bench`` times its own envs: env steps per second under random actions, and bare
``mj_step`` on the same model. Run by robosuite's interpreter as
``python robosuite_twoarmlift.py STEPS WARMUP``; prints one JSON line. Imports no coopmanip.
"""

import json
import logging
import sys
import time
import warnings

import mujoco
import numpy as np
import robosuite as suite

warnings.filterwarnings("ignore")
logging.disable(logging.WARNING)

steps, warmup = int(sys.argv[1]), int(sys.argv[2])
t0 = time.perf_counter()
env = suite.make("TwoArmLift", robots=["Panda", "Panda"], has_renderer=False,
                 has_offscreen_renderer=False, use_camera_obs=False, control_freq=20)
build_s = time.perf_counter() - t0
env.reset()
lo, hi = env.action_spec
rng = np.random.default_rng(0)
times, resets = [], 0
for k in range(warmup + steps):
    a = rng.uniform(lo, hi)
    t = time.perf_counter()
    _, _, done, _ = env.step(a)
    if k >= warmup:
        times.append(time.perf_counter() - t)
    if done:
        env.reset()
        resets += 1
mean = sum(times) / len(times)
model, data = env.sim.model._model, env.sim.data._data
n = 1000
t = time.perf_counter()
for _ in range(n):
    mujoco.mj_step(model, data)
mj = (time.perf_counter() - t) / n
ctrl = env.robots[0].composite_controller
parts = getattr(ctrl, "part_controllers", {})
print(json.dumps({
    "robosuite": suite.__version__, "mujoco": mujoco.__version__,
    "env": "TwoArmLift", "robots": ["Panda", "Panda"],
    "controller": type(ctrl).__name__ + ": " + ", ".join(
        f"{k}={type(v).__name__}" for k, v in parts.items()),
    "control_hz": float(env.control_freq), "physics_hz": 1.0 / float(model.opt.timestep),
    "build_s": build_s, "steps": steps, "resets": resets,
    "env_steps_per_s": 1.0 / mean, "env_rtf": float(env.control_timestep) / mean,
    "mj_step_us": 1e6 * mj, "bare_rtf": float(model.opt.timestep) / mj,
}))
