"""What a learned operator sees: a Dict observation flattened, with goal-relative features.

:func:`encode` is the one vector that the behaviour-cloned operators
(:mod:`coopmanip.learning.bc`) and the mode-choosing PPO agents of Transport
(:mod:`coopmanip.policies.agents`) read: the observation's entries in key order (a Discrete
entry one-hot), then the relative features of :func:`relative_features`. Everything comes from
the env's observation (estimates only), never from the physics state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from coopmanip.geometry import wrap_angle, yaw_of_quat


def _in_base_frames(base_pose: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """World vectors, one per robot (n, 3), in each robot's base heading frame (the frame the
    group-1 arm axes and the base axes are read in)."""
    yaw = base_pose[:, 2]
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = vectors[:, 0], vectors[:, 1]
    return np.stack([c * x + s * y, -s * x + c * y, vectors[:, 2]], axis=1)


#: the length scales [m] at which the relative features saturate: a coarse one for the far
#: approach and fine ones for the last centimetres, where the command changes fastest
FINE_SCALES = (0.01, 0.05)
#: the angle scale [rad] of the yaw error's saturating feature
YAW_SCALE = 0.05


def _saturating(v: np.ndarray) -> list[np.ndarray]:
    """``tanh(v / s)`` at each of :data:`FINE_SCALES`, and the vectors' norms the same way."""
    v = np.asarray(v, float)
    norms = np.linalg.norm(v, axis=-1, keepdims=True)
    flat = np.linalg.norm(v[..., :2], axis=-1, keepdims=True)
    return [np.tanh(np.concatenate([v, norms, flat], axis=-1) / s).ravel() for s in FINE_SCALES]


def relative_features(obs: dict[str, Any]) -> list[np.ndarray]:
    """Goal-relative features the task's observation allows (estimates only).

    - each arm's grasp site relative to its EE, in the world and in that robot's base frame
      (the frame its group-1 arm axes are read in), with saturating copies at fine scales;
    - the goal relative to the object, in the world, in each base frame and in the frame along
      the first two EEs (the frame a bimanual mode captures), with saturating copies;
    - the object's yaw error to the goal (wrapped), its sine, cosine and a saturating copy.
    """
    out = []
    base = np.asarray(obs["base_pose"], float) if "base_pose" in obs else None
    ee = np.asarray(obs["ee_pos"], float) if "ee_pos" in obs else None
    if "grasp_sites" in obs and ee is not None:
        rel = np.asarray(obs["grasp_sites"], float) - ee
        out.append(rel.ravel())
        if base is not None:
            rb = _in_base_frames(base, rel)
            out.append(rb.ravel())
            out += _saturating(rb)
    if "goal" in obs and "object_pos" in obs:
        g = np.asarray(obs["goal"], float).ravel()
        d = g[:3] - np.asarray(obs["object_pos"], float).ravel()[:3]
        out.append(d)
        out += _saturating(d[None])
        if base is not None:
            out.append(_in_base_frames(base, np.tile(d, (len(base), 1))).ravel())
        if ee is not None and len(ee) >= 2:
            u = ee[0] - ee[1]
            h = math.hypot(u[0], u[1])
            yaw = math.atan2(u[1], u[0]) - math.pi / 2 if h > 1e-9 else 0.0
            dg = _in_base_frames(np.array([[0.0, 0.0, yaw]]), d[None])
            out.append(dg.ravel())
            out += _saturating(dg)
        if len(g) >= 4 and "object_quat" in obs:
            ey = float(wrap_angle(g[3] - yaw_of_quat(np.asarray(obs["object_quat"], float))))
            out.append(np.array([ey, math.sin(ey), math.cos(ey), math.tanh(ey / YAW_SCALE)]))
    return out


def observation_layout(observation_space: Any) -> list[tuple[str, str, int]]:
    """``(key, kind, size)`` per observation entry, sorted by key: ``kind`` is ``'onehot'``
    (a Discrete entry) or ``'real'``."""
    import gymnasium as gym

    layout = []
    for k in sorted(observation_space.spaces):
        s = observation_space.spaces[k]
        if isinstance(s, gym.spaces.Discrete):
            layout.append((k, "onehot", int(s.n)))
        else:
            layout.append((k, "real", int(np.prod(s.shape or ()))))
    return layout


def encode(layout: Sequence[Sequence[Any]], obs: dict[str, Any]) -> np.ndarray:
    """The flat float32 vector of ``obs`` (the layout's entries, then the relative features)."""
    parts = []
    for key, kind, size in layout:
        if kind == "onehot":
            one = np.zeros(int(size), np.float32)
            one[int(obs[key])] = 1.0
            parts.append(one)
        else:
            parts.append(np.asarray(obs[key], np.float32).ravel())
    parts += [p.astype(np.float32) for p in relative_features(obs)]
    return np.concatenate(parts)


__all__ = ["FINE_SCALES", "YAW_SCALE", "encode", "observation_layout", "relative_features"]
