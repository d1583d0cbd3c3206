"""Baseline operators for the Carry and Reorient tasks: hand-written rules and a random policy.

They follow the same :class:`~coopmanip.policies.operator.Operator` protocol as a trained agent
(``reset(obs, info)``, then ``act(obs) -> Command``) and read only what the agent reads (the
env's estimated observation), so `coopmanip eval` scores them side by side.

- :class:`ScriptedCarry`: select the group-5 formation mode (both bases carry the object, the
  leader is driven), then steer the leader so that the *object* moves straight to the goal
  while it turns to the goal yaw: a proportional rule on the goal offset, mapped through the
  rigid formation to the leader's twist (:func:`~coopmanip.policies.agents.leader_axes`, the
  same map the learned ``'object'`` action goes through).
- :class:`ScriptedReorient`: select the group-4 bimanual mode and drive its roll, pitch and yaw
  axes so that the object's measured orientation turns to the goal (a proportional rule on the
  rotation error, mapped through the mode's Euler-angle command).
- :class:`LinearCarry`: no learning, in PPO's place: a fixed linear rule with saturation,
  ``clip(10 dx, 10 dy, 5 dyaw)``, on the goal offset of the learned policy's own observation
  (:func:`~coopmanip.policies.agents.encode_observation`), sent through the learned policy's
  own ``'object'`` action (:func:`~coopmanip.policies.agents.decode_action`). It is the fair
  control for what training adds on Carry.
- :class:`RandomOperator`: uniform random actions in a policy's action space.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from coopmanip.envs.teleop_env import coop_env
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.geometry import rot_x, rot_z, rotation_error, wrap_angle, yaw_of_quat
from coopmanip.policies.agents import (
    TASKS,
    PolicySpec,
    bimanual_mode,
    check_env,
    decode_action,
    encode_observation,
    formation_mode,
    leader_axes,
    make_spec,
)
from coopmanip.policies.operator import PolicyOperator


def _mode(env: gym.Env, label: str):
    for m in coop_env(env).modes:
        if m.label == label:
            return m
    raise UnknownNameError("mode label", label, [m.label for m in coop_env(env).modes])


def _scaled(axes: np.ndarray) -> np.ndarray:
    """Scale all axes together so that the largest is at most full stick."""
    peak = float(np.max(np.abs(axes)))
    return (axes / peak if peak > 1.0 else axes).astype(np.float32)


class ScriptedCarry(PolicyOperator):
    """Carry the object with the formation: straight to the goal, turning on the way.

    Args:
        env: the Carry env it drives.
        gain: position gain [1/s]: the object's commanded speed is ``gain * distance``.
        yaw_gain: yaw gain [1/s].
    """

    def __init__(self, env: gym.Env, gain: float = 1.5, yaw_gain: float = 1.5) -> None:
        base = coop_env(env)
        if base.task.name != "carry":
            raise ConfigError(f"ScriptedCarry drives task 'carry', the env's is "
                              f"{base.task.name!r}")
        self.mode = _mode(env, formation_mode(env))
        self.leader = [r.name for r in base.layout.robots].index(self.mode.bases[0])
        self.limits = base.rate_limits
        self.n = base.n_robots
        self.gain, self.yaw_gain = float(gain), float(yaw_gain)

    def action(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The rule reads everything from the observation (nothing to reset)."""
        obj = np.asarray(obs["object_pos"], dtype=float)[:2]
        goal = np.asarray(obs["goal"], dtype=float)
        yaw_o = yaw_of_quat(np.asarray(obs["object_quat"], dtype=float))
        v = self.gain * (goal[:2] - obj)  # the object's velocity, world [m/s]
        w = self.yaw_gain * wrap_angle(goal[2] - yaw_o)  # [rad/s]
        lim = self.limits
        axes = np.zeros(6, np.float32)
        axes[[0, 1, 5]] = leader_axes(obs, self.leader, v, w,
                                      (lim.base_vx, lim.base_vy, lim.base_yaw_rate))
        return {"mode": self.mode.id, "axes": axes, "grip": np.ones(self.n, np.int8)}


class ScriptedReorient(PolicyOperator):
    """Turn the held object to the goal orientation with the bimanual mode.

    The mode commands the rates of Euler angles (yaw, roll, pitch) in its grasp frame G (see
    :mod:`coopmanip.controllers.coupling`); this rule keeps its own copy of the integrated
    angles, so that it can map the wanted world angular velocity onto them.

    Args:
        env: the Reorient env it drives.
        gain: rotation gain [1/s]: the commanded angular speed is ``gain * angle to goal``.
    """

    def __init__(self, env: gym.Env, gain: float = 1.5) -> None:
        base = coop_env(env)
        if base.task.name != "reorient":
            raise ConfigError(f"ScriptedReorient drives task 'reorient', the env's is "
                              f"{base.task.name!r}")
        self.mode = _mode(env, bimanual_mode(env))
        names = [r.name for r in base.layout.robots]
        self.arms = (names.index(self.mode.arms[0]), names.index(self.mode.arms[1]))
        self.rate = float(base.rate_limits.object_angular)
        self.dt = float(base.control_dt)
        self.n = base.n_robots
        self.gain = float(gain)
        self._R_WG: np.ndarray | None = None
        self._ang = np.zeros(3)

    def reset(self, obs: dict[str, Any], info: dict[str, Any] | None = None) -> None:
        self._R_WG = None

    def _enter(self, obs: dict[str, Any]) -> None:
        # the frame the mode captures on entry, from the same EE estimates
        ee = np.asarray(obs["ee_pos"], dtype=float)
        u = ee[self.arms[0]] - ee[self.arms[1]]
        horiz = math.hypot(u[0], u[1])
        yg = np.array([u[0] / horiz, u[1] / horiz, 0.0]) if horiz > 1e-9 else np.array(
            [0.0, 1.0, 0.0])
        zg = np.array([0.0, 0.0, 1.0])
        self._R_WG = np.column_stack([np.cross(yg, zg), yg, zg])
        self._ang = np.array([0.0, math.atan2(u[2], horiz), 0.0])  # yaw, roll, pitch

    def action(self, obs: dict[str, Any]) -> dict[str, Any]:
        if self._R_WG is None or int(obs["mode"]) != self.mode.id:
            self._enter(obs)
        assert self._R_WG is not None
        err = rotation_error(np.asarray(obs["object_quat"], dtype=float),
                             np.asarray(obs["goal_quat"], dtype=float))
        omega = self._R_WG.T @ (self.gain * err)  # wanted angular velocity, frame G
        a, b = self._ang[0], self._ang[1]
        # R_WS = R_WG Rz(yaw) Rx(roll) Ry(pitch): omega_G = J (yaw', roll', pitch')
        J = np.column_stack([[0.0, 0.0, 1.0], rot_z(a)[:, 0], (rot_z(a) @ rot_x(b))[:, 1]])
        rates = np.linalg.solve(J, omega)  # yaw, roll, pitch [rad/s]
        axes = np.zeros(6)
        axes[3], axes[4], axes[5] = rates[1], rates[2], rates[0]
        axes = _scaled(axes / max(self.rate, 1e-9))
        self._ang = self._ang + self.rate * np.array([axes[5], axes[3], axes[4]]) * self.dt
        return {"mode": self.mode.id, "axes": axes, "grip": np.ones(self.n, np.int8)}


class LinearCarry(PolicyOperator):
    """Carry with an untrained linear rule that sees and sends what the PPO policy does.

    The policy vector is the learned Carry policy's (``make_spec(env, 'carry', 'object')``,
    :func:`~coopmanip.policies.agents.encode_observation`): its first three entries are the
    goal offset in the object's heading frame, ``dx = goal_delta[0] / 2 m``,
    ``dy = goal_delta[1] / 2 m`` and ``dyaw`` [rad]. The rule's output is
    ``clip((10 dx, 10 dy, 5 dyaw), -1, 1)``, PPO's ``'object'`` action (forward, left and turn
    as fractions of the base rate limits), which
    :func:`~coopmanip.policies.agents.decode_action` sends as the group-5 formation mode's
    axes. Nothing is trained or tuned per episode; the rest of the observation is unused.

    Args:
        env: the Carry env it drives.
        gains: the gains on (dx, dy, dyaw) (default :attr:`GAINS`).
    """

    #: the gains on the encoded (dx, dy, dyaw)
    GAINS = (10.0, 10.0, 5.0)

    def __init__(self, env: gym.Env, gains: tuple[float, float, float] = GAINS) -> None:
        base = coop_env(env)
        if base.task.name != "carry":
            raise ConfigError(f"LinearCarry drives task 'carry', the env's is "
                              f"{base.task.name!r}")
        self.spec = make_spec(env, "carry", "object")
        self._mode = check_env(env, self.spec)
        self.gains = np.asarray(gains, dtype=np.float32)
        if self.gains.shape != (3,) or not np.all(np.isfinite(self.gains)):
            raise ConfigError(f"LinearCarry gains must be 3 finite numbers, got {gains!r}")

    def policy(self, x: np.ndarray) -> np.ndarray:
        """The rule on an encoded observation: the ``'object'`` action, shape (3,)."""
        return np.clip(self.gains * np.asarray(x, dtype=np.float32)[:3], -1.0, 1.0)

    def action(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The action dict for ``obs`` (feed-forward: nothing to reset)."""
        return decode_action(self.spec, self.policy(encode_observation(self.spec, obs)),
                             self._mode, obs)


class RandomOperator(PolicyOperator):
    """Uniform random actions in the action space of a policy spec (a learner's start).

    Args:
        env: the env it drives.
        spec: the policy spec whose action space it samples (default: the task's default,
            :func:`~coopmanip.policies.agents.make_spec`).
        seed: the sampler's seed until :meth:`reseed` (each episode's reset seed) replaces
            it.
    """

    def __init__(self, env: gym.Env, spec: PolicySpec | None = None, seed: int = 0) -> None:
        self.spec = spec or make_spec(env, coop_env(env).task.name)
        self._mode = check_env(env, self.spec)
        self.space = self.spec.action_space()
        self._seed = int(seed)
        self.space.seed(self._seed)

    def reseed(self, seed: int) -> None:
        """Draw an episode's actions from its reset seed alone (``run_episodes`` and ``record``
        call this at every reset): an episode is the same whatever ran before it, in this
        process or another."""
        self.space.seed(int(np.random.SeedSequence([int(seed), 1]).generate_state(1)[0]))

    def action(self, obs: dict[str, Any]) -> dict[str, Any]:
        return decode_action(self.spec, self.space.sample(), self._mode, obs)


def scripted_operator(env: gym.Env) -> PolicyOperator:
    """The scripted baseline of the env's task (Transport's is
    :class:`~coopmanip.policies.transport_expert.TransportExpert`)."""
    task = coop_env(env).task.name
    if task == "carry":
        return ScriptedCarry(env)
    if task == "reorient":
        return ScriptedReorient(env)
    if task == "transport":
        from coopmanip.policies.transport_expert import TransportExpert

        return TransportExpert(env)
    raise UnknownNameError("task", task, (*TASKS, "transport"))


__all__ = ["LinearCarry", "RandomOperator", "ScriptedCarry", "ScriptedReorient",
           "scripted_operator"]
