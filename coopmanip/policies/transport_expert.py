"""A scripted expert for Transport: switches modes as a person with a gamepad would.

It reads only the env's observation (the estimates: bases, EEs, object, grasp sites, grasp
flags, goal) and sends only the env's action. Its stages:

1. ``reach``: each arm in turn in its group-1 arm mode, first level with its grasp site from
   where it is (horizontal move), then onto it (vertical move), so the open fingers come to the
   object from above or below rather than through it; then it closes that gripper.
2. ``lift``: the group-4 mode of every arm, straight up by the task's lift height.
3. ``carry``: the group-5 formation of every base, the object driven to the goal position and
   yaw (the same map through the leader as :class:`~coopmanip.policies.baselines.ScriptedCarry`).
4. ``place``: group 4 again, the remaining horizontal and yaw error taken out, then down onto
   the goal stand.
5. ``release``: every gripper opened (in a group-1 arm mode: group 4 needs the grasps).
6. ``retreat``: each arm in turn in its group-1 mode, back toward its own base and up.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from coopmanip.envs.teleop_env import coop_env
from coopmanip.errors import ConfigError
from coopmanip.geometry import wrap_angle, yaw_of_quat
from coopmanip.policies.agents import bimanual_mode, formation_mode, leader_axes
from coopmanip.policies.operator import PolicyOperator

STAGES = ("reach", "lift", "carry", "place", "release", "retreat", "wait")


class TransportExpert(PolicyOperator):
    """The scripted expert of ``coopmanip/Transport-v0``.

    Args:
        env: the Transport env it drives (wrapped or not; only its spaces, mode table, rate
            limits and control period are read, never its physics state).
        gain: proportional gain of every position loop [1/s].
        yaw_gain: of the yaw loops [1/s].
        carry_stick: the largest stick deflection of the carry (group 5), in (0, 1].
    """

    def __init__(self, env: gym.Env, gain: float = 2.0, yaw_gain: float = 1.5,
                 carry_stick: float = 0.7) -> None:
        base = coop_env(env)
        if base.task.name != "transport":
            raise ConfigError(f"TransportExpert drives task 'transport', the env's is "
                              f"{base.task.name!r}")
        self.names = [r.name for r in base.layout.robots]
        self.n = len(self.names)
        labels = {m.label: m for m in base.modes}
        self.arm_mode = [labels[f"1 arm {r}"].id for r in self.names]
        self.bimanual = labels[bimanual_mode(env)]
        self.formation = labels[formation_mode(env)]
        self.leader = self.names.index(self.formation.bases[0])
        self.limits = base.rate_limits
        self.dt = float(base.control_dt)
        p = getattr(base.task, "params", None)
        self.lift_height = float(getattr(p, "lift_height", 0.1))
        self.backoff = float(getattr(p, "backoff", 0.08))
        self.gain, self.yaw_gain = float(gain), float(yaw_gain)
        if not 0.0 < float(carry_stick) <= 1.0:
            raise ConfigError(f"TransportExpert carry_stick = {carry_stick!r} is out of range; "
                              "allowed: (0, 1]")
        self.carry_stick = float(carry_stick)
        self.reset({})

    # -------------------------------------------------------------- helpers

    def reset(self, obs: dict[str, Any], info: dict[str, Any] | None = None) -> None:
        self.stage = "reach"
        self.arm = 0
        self.grip = np.zeros(self.n, np.int8)
        self.count = 0
        self._G: np.ndarray | None = None

    def _act(self, mode: int, axes: np.ndarray | None = None) -> dict[str, Any]:
        a = np.zeros(6, np.float32) if axes is None else np.clip(axes, -1, 1).astype(np.float32)
        return {"mode": int(mode), "axes": a, "grip": self.grip.copy()}

    def _arm_axes(self, obs: dict[str, Any], k: int, delta_world: np.ndarray) -> np.ndarray:
        """Group-1 arm axes that move EE ``k`` by ``delta_world`` (a rate toward it)."""
        yaw = float(obs["base_pose"][k][2])
        c, s = math.cos(yaw), math.sin(yaw)
        v = self.gain * np.asarray(delta_world, dtype=float)
        vb = np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])
        axes = np.zeros(6)
        axes[:3] = vb / self.limits.ee_linear
        peak = float(np.max(np.abs(axes[:3])))
        if peak > 1.0:
            axes[:3] /= peak
        return axes

    def _enter_bimanual(self, obs: dict[str, Any]) -> None:
        # the grasp frame G the mode captures on entry (world-fixed): y along the first two
        # arms' EEs, z up (coopmanip.controllers.coupling)
        ee = np.asarray(obs["ee_pos"], dtype=float)
        i, j = (self.names.index(a) for a in self.bimanual.arms[:2])
        u = ee[i] - ee[j]
        h = math.hypot(u[0], u[1])
        yg = np.array([u[0] / h, u[1] / h, 0.0]) if h > 1e-9 else np.array([0.0, 1.0, 0.0])
        self._G = np.column_stack([np.cross(yg, [0.0, 0.0, 1.0]), yg, [0.0, 0.0, 1.0]])

    def _bimanual_axes(self, obs: dict[str, Any], v_world: np.ndarray, w: float) -> np.ndarray:
        assert self._G is not None
        axes = np.zeros(6)
        axes[:3] = (self._G.T @ v_world) / self.limits.object_linear
        axes[5] = w / self.limits.object_angular
        peak = float(np.max(np.abs(axes)))
        return axes / peak if peak > 1.0 else axes

    # -------------------------------------------------------------- the rule

    def action(self, obs: dict[str, Any]) -> dict[str, Any]:
        ee = np.asarray(obs["ee_pos"], dtype=float)
        sites = np.asarray(obs["grasp_sites"], dtype=float)
        held = np.asarray(obs["grasped"], dtype=bool)
        obj = np.asarray(obs["object_pos"], dtype=float)
        goal = np.asarray(obs["goal"], dtype=float)
        yaw_o = yaw_of_quat(np.asarray(obs["object_quat"], dtype=float))
        self.count += 1

        if self.stage == "reach":
            k = self.arm
            if held[k]:
                self.arm += 1
                self.count = 0
                if self.arm < self.n:
                    return self.action(obs)
                self.stage, self.count = "lift", 0
                self._enter_bimanual(obs)
                return self._act(self.bimanual.id)
            d = sites[k] - ee[k]
            if self.grip[k]:
                if self.count < 20:  # closed: the next observations say whether it holds
                    return self._act(self.arm_mode[k])
                self.grip[k] = 0  # it did not: open and come closer
            if np.linalg.norm(d) <= 0.006:
                self.grip[k], self.count = 1, 0
                return self._act(self.arm_mode[k])
            # level first (a horizontal move at the EE's own height), then onto the site
            step = d.copy()
            if np.linalg.norm(d[:2]) > 0.008:
                step[2] = 0.0
            else:
                step[:2] = d[:2]
            return self._act(self.arm_mode[k], self._arm_axes(obs, k, step))

        if self.stage == "lift":
            if int(obs["mode"]) != self.bimanual.id:
                self._enter_bimanual(obs)
            dz = goal[2] + self.lift_height - obj[2]
            if dz <= 0.005:
                self.stage, self.count = "carry", 0
                return self._act(self.formation.id)
            v = np.array([0.0, 0.0, self.gain * dz + 0.02])
            return self._act(self.bimanual.id, self._bimanual_axes(obs, v, 0.0))

        if self.stage == "carry":
            e = goal[:2] - obj[:2]
            ey = wrap_angle(goal[3] - yaw_o)
            if np.linalg.norm(e) < 0.02 and abs(ey) < 0.03:
                # there: the arms take out what the bases leave (a walking team sways on
                # stopping; the place stage's correction absorbs it)
                self.stage, self.count = "place", 0
                self._enter_bimanual(obs)
                return self._act(self.bimanual.id)
            v = self.gain * 0.75 * e
            w = self.yaw_gain * ey
            lim = self.limits
            axes = np.zeros(6)
            axes[[0, 1, 5]] = self.carry_stick * leader_axes(
                obs, self.leader, v, w, (lim.base_vx, lim.base_vy, lim.base_yaw_rate))
            return self._act(self.formation.id, axes)

        if self.stage == "place":
            if int(obs["mode"]) != self.bimanual.id:
                self._enter_bimanual(obs)
            e = goal[:2] - obj[:2]
            ey = wrap_angle(goal[3] - yaw_o)
            dz = goal[2] + 0.004 - obj[2]
            # the arms move the object only a few centimetres from where the bases hold it:
            # a gentle correction with a dead band (a swaying gait base would make a stiff
            # one ring), then down
            v = np.zeros(3)
            if np.linalg.norm(e) > 0.015:
                v[:2] = 0.25 * self.gain * e
            w = 0.5 * self.yaw_gain * ey if abs(ey) > 0.02 else 0.0
            if np.linalg.norm(e) < 0.035 and abs(ey) < 0.06:
                # close enough over the stand (success allows 5 cm, 0.1 rad): down, still
                # taking out what is left of the error
                v[2] = max(-0.08, self.gain * dz)
                if dz > -0.002:
                    self.stage, self.count = "release", 0
                    self.grip[:] = 0
                    return self._act(self.arm_mode[0])
            return self._act(self.bimanual.id, self._bimanual_axes(obs, v, w))

        if self.stage == "release":
            self.grip[:] = 0
            if not held.any():
                self.stage, self.count, self.arm = "retreat", 0, 0
            return self._act(self.arm_mode[0])

        if self.stage == "retreat":
            k = self.arm
            if k >= self.n:
                self.stage = "wait"
                return self._act(self.arm_mode[0])
            if np.linalg.norm(ee[k] - sites[k]) > self.backoff + 0.03:
                self.arm += 1
                return self.action(obs)
            base = np.asarray(obs["base_pose"][k], dtype=float)
            away = np.array([base[0], base[1], ee[k][2]]) - ee[k]
            h = np.linalg.norm(away[:2])
            step = np.array([away[0] / h, away[1] / h, 0.5]) * 0.1 if h > 1e-6 else np.array(
                [0.0, 0.0, 0.1])
            return self._act(self.arm_mode[k], self._arm_axes(obs, k, step * 5.0))

        return self._act(self.arm_mode[0])


__all__ = ["STAGES", "TransportExpert"]
