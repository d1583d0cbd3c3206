"""Group 5 on ``paper-real`` in the env: the loop shared by ``tests/test_team.py`` and
``benchmarks/formation.py`` (which runs the full-length cases), and the ground truth of a
formation read from the physics (``TruePoses``, ``TrueFormation``, ``TruthRecorder``), which
``tests/test_faults.py`` uses too."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

import coopmanip  # noqa: F401  (registers the envs)
from coopmanip.localisation import TrackerConfig

# the paper's volume is 4.5 m x 3 m; a formation that walks 2 m needs a longer one
VOLUME = ((-3.5, 3.5), (-3.0, 3.0), (0.0, 2.5))


class TruePoses:
    """Ground truth for formation claims: the planar poses (x, y, yaw) of base bodies read from
    the physics, never from the tracker or the controllers.

    ``data.xpos`` after ``mj_step`` is the pose at the start of that step, so the poses are the
    forward kinematics of ``data.qpos`` now, on a scratch MjData (the env's is not touched).
    """

    def __init__(self, model: mujoco.MjModel, bodies: list[str] | tuple[str, ...]) -> None:
        self._model = model
        self._scratch = mujoco.MjData(model)
        self._ids = {b: model.body(b).id for b in bodies}

    def planar(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """Every body's (x, y, yaw) now [m, m, rad]."""
        self._scratch.qpos[:] = data.qpos
        mujoco.mj_kinematics(self._model, self._scratch)
        out = {}
        for b, i in self._ids.items():
            R = self._scratch.xmat[i].reshape(3, 3)
            out[b] = np.array([self._scratch.xpos[i, 0], self._scratch.xpos[i, 1],
                               math.atan2(R[1, 0], R[0, 0])])
        return out


def relative_planar(leader: np.ndarray, follower: np.ndarray) -> np.ndarray:
    """The follower's (x, y, yaw) in the leader's frame."""
    c, s = math.cos(leader[2]), math.sin(leader[2])
    dx, dy = follower[0] - leader[0], follower[1] - leader[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy,
                     math.remainder(follower[2] - leader[2], 2 * math.pi)])


class TrueFormation:
    """The follower's ground-truth formation error: its relative pose to the leader, from the
    physics, against that relative pose when :meth:`capture` was called (the mode's entry).

    The position error is the distance between where the follower is and where the captured
    relative pose puts it [m]; the yaw error the wrapped difference of headings [rad].
    """

    def __init__(self, env: Any, leader: str = "r1", follower: str = "r2") -> None:
        u = env.unwrapped
        self._lead = u.layout.robot(leader).base_body
        self._foll = u.layout.robot(follower).base_body
        self._poses = TruePoses(u.model, (self._lead, self._foll))
        self.entry: np.ndarray | None = None

    def relative(self, data: mujoco.MjData) -> np.ndarray:
        p = self._poses.planar(data)
        return relative_planar(p[self._lead], p[self._foll])

    def capture(self, data: mujoco.MjData) -> None:
        self.entry = self.relative(data)

    def error(self, data: mujoco.MjData) -> tuple[float, float]:
        """(position error [m], yaw error [rad]) now, against the captured relative pose."""
        assert self.entry is not None, "capture() at the mode's entry first"
        rel = self.relative(data)
        return (float(np.hypot(*(rel[:2] - self.entry[:2]))),
                abs(math.remainder(float(rel[2] - self.entry[2]), 2 * math.pi)))


class TruthRecorder:
    """An ``each_step`` for :func:`run_group5` that records ground truth after every step:
    ``t`` [s], ``err`` (k, 2) the follower's formation error [m, rad] against the relative pose
    of the bases after the reset (the formation the first group-5 step captures), and
    ``leader`` / ``follower`` (k, 3) the bases' planar poses [m, m, rad]."""

    def __init__(self, leader: str = "r1", follower: str = "r2") -> None:
        self._names = (leader, follower)
        self._truth: TrueFormation | None = None
        self._poses: TruePoses | None = None
        self._t: list[float] = []
        self._err: list[tuple[float, float]] = []
        self._pose: list[tuple[np.ndarray, np.ndarray]] = []

    def __call__(self, u: Any) -> None:
        if self._truth is None:
            self._truth = TrueFormation(u, *self._names)
            self._truth.capture(u.data)
            self._bodies = [u.layout.robot(n).base_body for n in self._names]
            self._poses = TruePoses(u.model, self._bodies)
            return
        assert self._poses is not None
        p = self._poses.planar(u.data)
        self._t.append(float(u.data.time))
        self._err.append(self._truth.error(u.data))
        self._pose.append((p[self._bodies[0]], p[self._bodies[1]]))

    @property
    def t(self) -> np.ndarray:
        return np.array(self._t)

    @property
    def err(self) -> np.ndarray:
        return np.array(self._err).reshape(-1, 2)

    @property
    def leader(self) -> np.ndarray:
        return np.array([a for a, _ in self._pose]).reshape(-1, 3)

    @property
    def follower(self) -> np.ndarray:
        return np.array([b for _, b in self._pose]).reshape(-1, 3)


def run_group5(fidelity: str, forward_s: float, turn_s: float, tracker: TrackerConfig,
               vx: float = 0.2, yaw_rate: float = 0.08,
               each_step: Callable[[Any], None] | None = None):
    """``forward_s`` of the leader walking at ``vx``, then ``turn_s`` at half that speed and
    ``yaw_rate``, the follower in formation (group 5), both holding the bar.

    The follower stands 1.54 m from the leader: turning at ``yaw_rate`` asks it to side-step
    at 1.54 * yaw_rate m/s, and the gait's lateral range is 0.15 m/s. ``each_step(env)`` is
    called with the unwrapped env after the reset and after every step (a
    :class:`TruthRecorder` there gives the ground truth). Returns the follower's formation
    errors as the controller measures them (k, 2) [m, rad] (``info['formation_error']``: from
    the tracker's estimates, so during a tracking loss they agree with the controller by
    construction: claims about the world need the ground truth), the infos, and the last
    observation; the episode stops at a termination.
    """
    env = gym.make("coopmanip/Teleop-v0", scene="paper-real", base_fidelity=fidelity,
                   localisation=tracker)
    env.reset(seed=0)
    u = env.unwrapped
    g5 = next(m.id for m in u.modes if m.group == 5)
    lim = u.rate_limits
    errs, infos = [], []
    steps = int(round((forward_s + turn_s) / u.control_dt))
    obs = None
    try:
        if each_step is not None:
            each_step(u)
        for k in range(steps):
            axes = np.zeros(6, np.float32)
            if k * u.control_dt < forward_s:
                axes[0] = vx / lim.base_vx
            else:
                axes[0] = 0.5 * vx / lim.base_vx
                axes[5] = yaw_rate / lim.base_yaw_rate
            obs, _, term, _, info = env.step({"mode": g5, "axes": axes,
                                              "grip": np.ones(2, np.int8)})
            infos.append(info)
            if info["formation_error"]:
                errs.append(info["formation_error"]["r2"])
            if each_step is not None:
                each_step(u)
            if term:
                break
    finally:
        env.close()
    return np.array(errs), infos, obs
