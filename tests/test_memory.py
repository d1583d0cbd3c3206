"""Memory stays flat: 1,000 resets of a fast env, and a six-robot scene run.

Two probes, after a warm-up (first calls allocate caches, MuJoCo buffers and numpy temporaries
that are then reused):

- live Python memory blocks (``sys.getallocatedblocks``, after a ``gc.collect``): every Python
  object, numpy array headers included, that is still alive at the end and was not at the
  start. It sees what a leak in our code would keep (a list that grows, an observation or an
  ``info`` dict kept per call) object by object, costs nothing while the code runs
  (``tracemalloc`` made a step 4 to 19 times slower), and ignores the allocator's pools.
- resident set size (``/proc/self/statm``): everything, MuJoCo's C buffers and numpy's data
  included, but in pages and with the allocator's arenas, so it moves in steps of a few MB
  without any leak (a 1,600-step six-robot run here: flat for 1,000 steps, then one 2.2 MB
  step).

Bounds, against what the smallest leak would add. Measured here: 8 to 35 blocks over 1,000
resets, 8 to 94 over 100 six-robot steps, RSS within 0.07 MB. An observation dict kept per
reset is 9 blocks (the dict and 8 arrays), 9,000 over 1,000 resets; the bound is 500. An
``info`` dict kept per step is over 20 blocks; over 200 six-robot steps the bound is 300. A
leaked ``MjData`` (192 KB for the six-robot scene, ~60 KB for fixed-pair) per reset or step
would grow RSS by >= 12 MB over 200 steps, 60 MB over 1,000 resets; the RSS bound is 8 MB
(one or two allocator steps). The block probe itself is checked: a deliberate leak is seen.
"""

from __future__ import annotations

import gc
import math
import resource
import sys

import numpy as np
import pytest

from coopmanip.envs.teleop_env import CoopManipEnv
from coopmanip.models.config import ObjectConfig, RobotConfig, SceneConfig

_PAGE = resource.getpagesize()


def rss_mb() -> float:
    """Current resident set size [MiB] (Linux ``/proc``; ``ru_maxrss`` is only the peak)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * _PAGE / 2**20


class Probe:
    """Growth of live Python blocks and of RSS between :meth:`start` and :meth:`stop`."""

    def start(self) -> None:
        gc.collect()
        self._blocks = sys.getallocatedblocks()
        self._rss = rss_mb()

    def stop(self) -> tuple[int, float]:
        """(live blocks added, RSS growth [MiB])."""
        gc.collect()
        return sys.getallocatedblocks() - self._blocks, rss_mb() - self._rss


def test_the_probe_sees_a_leak_of_the_size_it_bounds():
    probe = Probe()
    probe.start()
    kept = [{"obs": np.zeros(3)} for _ in range(500)]  # 500 small dicts of one array, kept
    blocks, _ = probe.stop()
    assert blocks >= 1000
    del kept


def test_a_thousand_resets_keep_memory_flat():
    env = CoopManipEnv(scene="fixed-pair", base_fidelity="ideal")
    action = {"mode": 0, "axes": np.zeros(6, np.float32), "grip": np.ones(2, np.int8)}
    for i in range(50):  # warm-up
        env.reset(seed=i)
        env.step(action)
    probe = Probe()
    probe.start()
    for i in range(1000):
        obs, info = env.reset(seed=i)
    del obs, info
    blocks, rss = probe.stop()
    assert blocks < 500, f"{blocks} Python blocks kept over 1,000 resets (find them with " \
                         "tracemalloc)"
    assert rss < 8.0, f"RSS grew {rss:.1f} MiB over 1,000 resets"
    env.close()


def six_robots() -> SceneConfig:
    """Every part kind at once (as ``benchmarks/build_scene.py``'s six-robot scene)."""
    kinds = [("a1", "coop6"), ("aliengo", "vx300s"), ("husky", "gen3"), ("dingo_o", "vx300s"),
             ("pedestal", "vx300s"), ("a1", "coop6")]
    robots = []
    for i, (base, arm) in enumerate(kinds):
        ang = 2 * math.pi * i / 6
        robots.append(RobotConfig(f"r{i + 1}", base, arm,
                                  pos=(1.6 * math.cos(ang), 1.6 * math.sin(ang)),
                                  yaw=ang + math.pi))
    return SceneConfig(tuple(robots), object=ObjectConfig(shape="disc", length=1.0),
                       start="free", name="six-mixed")


@pytest.mark.slow
def test_a_six_robot_scene_run_keeps_memory_flat():
    env = CoopManipEnv(scene=six_robots(), base_fidelity="gait")
    env.reset(seed=0)
    individual = [m.id for m in env.modes if m.group == 1]  # every base and every arm alone
    rng = np.random.default_rng(0)
    grip = np.zeros(6, np.int8)

    def run(steps: int) -> dict:
        obs = None
        for k in range(steps):
            if k % 10 == 0:  # a new target and command every 0.5 s
                mode = int(rng.choice(individual))
                axes = rng.choice([-0.5, 0.0, 0.5], 6).astype(np.float32)
            obs, _, terminated, _, info = env.step({"mode": mode, "axes": axes, "grip": grip})
            assert not terminated, info["termination"]
        return obs

    run(40)  # warm-up: every mode kind entered once
    probe = Probe()
    probe.start()
    obs = run(200)
    assert np.all(np.isfinite(obs["base_pose"]))
    del obs
    blocks, rss = probe.stop()
    assert blocks < 300, f"{blocks} Python blocks kept over 200 six-robot steps"
    assert rss < 8.0, f"RSS grew {rss:.1f} MiB over 200 six-robot steps"
    env.close()
