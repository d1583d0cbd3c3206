"""Learned operators: a stable-baselines3 policy that sends the same command as a gamepad.

A trained agent reads the environment's Dict observation and returns the action dict
``{"mode": int, "axes": float32 (6,), "grip": int8 (n,)}``, the same as every other operator
(:class:`~coopmanip.policies.script.ScriptedOperator`, the scripted baselines of
:mod:`coopmanip.policies.baselines`, a gamepad). What the network sees and sends is fixed by a
:class:`PolicySpec`:

- observation ``'goal'``: a short, goal-relative float32 vector (see :func:`encode_observation`);
- action ``'object'``: the object's planar velocity (forward, left, turn, in its heading frame,
  as fractions of the base rate limits), sent as the group-5 formation mode's axes (the leader's
  twist that gives the object that velocity; the formation carries it rigidly);
  ``'formation'``: the same mode's three axes (x, y, yaw of the leader) raw; ``'bimanual'``:
  three axes (roll, pitch, yaw) of the group-4 mode in which every arm moves the object;
  ``'axes'``: all six axes of one mode;
  ``'discrete'``: the agent also chooses the mode, ``MultiDiscrete([T, 7, 2])`` = (mode, axis
  or none, sign), like a d-pad;
  ``'hybrid'``: the whole command in one box, ``T + 6 + n`` numbers in [-1, 1]: the mode is the
  largest of the first ``T`` (its logits), then the six axes, then one number per gripper
  (closed above 0). It is the mode-choosing action of Transport, where the agent must also
  grip and release.

Transport's observation (``'features'``) is :func:`coopmanip.policies.features.encode`'s vector:
the whole Dict observation flattened, with the goal-relative features the behaviour-cloned
operators read.

Model files. A model is the zip that stable-baselines3 writes, with one more entry,
``coopmanip.json``, that holds the spec. stable-baselines3 stores some fields as *pickles*, and
unpickling a file can run any code in it: never load a model from a source you do not trust.
:func:`load_model` does what it can: it refuses anything that is not a zip holding SB3's ``data``
entry and coopmanip's spec (:class:`~coopmanip.errors.ConfigError`), it rebuilds every pickled
field from the spec instead of unpickling it (and refuses a file with a pickled field it does not
know), and the weights are read with ``torch.load(weights_only=True)`` by stable-baselines3.
"""

from __future__ import annotations

import dataclasses
import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from coopmanip.envs.teleop_env import coop_env
from coopmanip.errors import ConfigError, UnknownNameError, choices
from coopmanip.geometry import rotation_error, se2_relative, wrap_angle, yaw_of_quat
from coopmanip.policies.features import encode as encode_features
from coopmanip.policies.features import observation_layout
from coopmanip.policies.operator import Operator, PolicyOperator
from coopmanip.validate import check_int, check_real

TASKS = ("carry", "reorient", "transport")
ALGOS = ("ppo", "sac")
ACTIONS = ("object", "formation", "bimanual", "axes", "discrete", "hybrid")
OBSERVATIONS = ("goal", "features")
#: the action each task trains with unless told otherwise
DEFAULT_ACTION = {"carry": "object", "reorient": "bimanual", "transport": "hybrid"}
#: the observation each task's policies read
TASK_OBSERVATION = {"carry": "goal", "reorient": "goal", "transport": "features"}
SPEC_ENTRY = "coopmanip.json"
SPEC_VERSION = 1
#: training state that SB3 pickles into a model file; a policy needs none of it
_TRAINING_STATE = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer",
                   "ep_success_buffer")
_CARRY_SCALE = 2.0  # [m]: goal offsets are divided by it (goals lie 1-2 m away)


# ---------------------------------------------------------------------------------- the spec


@dataclass(frozen=True)
class PolicySpec:
    """What a policy sees and sends, and what it was trained on (stored in the model zip).

    Attributes:
        task: one of :data:`TASKS`.
        action: one of :data:`ACTIONS`.
        mode: the mode label that ``object``/``formation``/``bimanual``/``axes`` drive
            (``''`` for ``discrete``).
        n_robots: robots in the scene (grip and per-robot observation entries).
        n_modes: modes in the scene (``discrete``'s first dimension).
        algo: ``'ppo'`` or ``'sac'``.
        base_fidelity: the fidelity it was trained on (``'ideal'`` or ``'gait'``).
        scene: the team it was trained on: a preset's name, a scene file's absolute path,
            or the name of a ``SceneConfig`` built in Python.
        observation: one of :data:`OBSERVATIONS` (the task's, :data:`TASK_OBSERVATION`).
        net_arch: hidden layer sizes of the networks.
        leader: ``object``: the index of the formation's leader in the robot order.
        base_limits: ``object``: the base rate limits (vx [m/s], vy [m/s], yaw rate [rad/s])
            that full stick gives (the env's :class:`~coopmanip.RateLimits`).
        version: the spec format.
    """

    task: str
    action: str
    mode: str
    n_robots: int
    n_modes: int
    algo: str = "ppo"
    base_fidelity: str = "ideal"
    scene: str = "paper-real"
    observation: str = "goal"
    net_arch: tuple[int, ...] = (64, 64)
    leader: int = -1
    base_limits: tuple[float, float, float] = (0.3, 0.15, 0.4)
    version: int = SPEC_VERSION

    def __post_init__(self) -> None:
        for name, valid in (("task", TASKS), ("action", ACTIONS), ("algo", ALGOS),
                            ("observation", OBSERVATIONS)):
            if getattr(self, name) not in valid:
                raise UnknownNameError(name, getattr(self, name), valid)
        check_int("PolicySpec", "n_robots", self.n_robots, 1)
        check_int("PolicySpec", "n_modes", self.n_modes, 1)
        if self.version != SPEC_VERSION:
            raise ConfigError(f"PolicySpec.version {self.version!r} is not supported; this "
                              f"coopmanip reads version {SPEC_VERSION}")
        if self.observation != TASK_OBSERVATION[self.task]:
            raise ConfigError(f"PolicySpec.observation {self.observation!r} is not task "
                              f"{self.task!r}'s; allowed: {TASK_OBSERVATION[self.task]!r}")
        if self.task == "transport" and self.action != "hybrid":
            raise ConfigError(f"a transport policy chooses modes and grips: action 'hybrid', "
                              f"not {self.action!r}")
        if self.action == "object" and not 0 <= self.leader < self.n_robots:
            raise ConfigError(f"PolicySpec.leader must index a robot (0..{self.n_robots - 1}) "
                              f"for the 'object' action, got {self.leader!r}")
        if len(self.base_limits) != 3:
            raise ConfigError(f"PolicySpec.base_limits must be 3 rates > 0 (vx, vy [m/s], yaw "
                              f"rate [rad/s]), got {self.base_limits!r}")
        for i, v in enumerate(self.base_limits):
            check_real("PolicySpec", f"base_limits[{i}]", v, 0.0, lo_open=True)
        if not all(isinstance(h, int) and h > 0 for h in self.net_arch):
            raise ConfigError(f"PolicySpec.net_arch must list positive layer sizes, got "
                              f"{self.net_arch!r}")

    @property
    def obs_size(self) -> int:
        """Length of the encoded observation."""
        n = self.n_robots
        if self.task == "transport":
            return len(encode_features(transport_layout(n, self.n_modes),
                                       _zero_observation(n, self.n_modes)))
        size = 3 + 5 * n if self.task == "carry" else 7 + 4 * n
        return size + (self.n_modes if self.action in ("discrete", "hybrid") else 0)

    def observation_space(self) -> gym.spaces.Box:
        return gym.spaces.Box(-np.inf, np.inf, (self.obs_size,), np.float32)

    def action_space(self) -> gym.spaces.Space:
        if self.action == "discrete":
            return gym.spaces.MultiDiscrete([self.n_modes, 7, 2])
        if self.action == "hybrid":
            return gym.spaces.Box(-1.0, 1.0, (self.n_modes + 6 + self.n_robots,), np.float32)
        return gym.spaces.Box(-1.0, 1.0, (6 if self.action == "axes" else 3,), np.float32)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=1)

    @classmethod
    def from_json(cls, text: str) -> PolicySpec:
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{SPEC_ENTRY} is not valid JSON: {exc}") from None
        fields = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(raw, dict) or set(raw) - fields:
            raise ConfigError(f"{SPEC_ENTRY} must map PolicySpec fields ({choices(fields)})")
        for k in ("net_arch", "base_limits"):
            if isinstance(raw.get(k), list):
                raw[k] = tuple(raw[k])
        try:
            return cls(**raw)
        except TypeError as exc:
            raise ConfigError(f"{SPEC_ENTRY}: {exc}") from None


def transport_layout(n_robots: int, n_modes: int) -> list[tuple[str, str, int]]:
    """The observation layout (:func:`coopmanip.policies.features.observation_layout`) of a
    Transport env with ``n_robots`` robots and ``n_modes`` modes."""
    from coopmanip.envs.transport import PHASES

    n = int(n_robots)
    return [("base_pose", "real", 3 * n), ("ee_pos", "real", 3 * n), ("ee_quat", "real", 4 * n),
            ("goal", "real", 4), ("grasp_sites", "real", 3 * n), ("grasped", "real", n),
            ("mode", "onehot", int(n_modes)), ("object_pos", "real", 3),
            ("object_quat", "real", 4), ("phase", "onehot", len(PHASES))]


def _zero_observation(n_robots: int, n_modes: int) -> dict[str, Any]:
    n = int(n_robots)
    return {"base_pose": np.zeros((n, 3)), "ee_pos": np.zeros((n, 3)),
            "ee_quat": np.tile([1.0, 0, 0, 0], (n, 1)), "goal": np.zeros(4),
            "grasp_sites": np.zeros((n, 3)), "grasped": np.zeros(n), "mode": 0,
            "object_pos": np.zeros(3), "object_quat": np.array([1.0, 0, 0, 0]), "phase": 0}


def _modes(env: gym.Env) -> tuple:
    return coop_env(env).modes


def formation_mode(env: gym.Env) -> str:
    """The label of the group-5 mode that moves every mobile base with the object."""
    cands = [m for m in _modes(env) if m.group == 5]
    if not cands:
        raise ConfigError("this scene has no group-5 mode (it needs two mobile bases) for the "
                          "'formation' action; choose action 'axes' or 'discrete'")
    return max(cands, key=lambda m: len(m.bases)).label


def bimanual_mode(env: gym.Env) -> str:
    """The label of the group-4 mode in which every arm moves the object."""
    cands = [m for m in _modes(env) if m.group == 4]
    if not cands:
        raise ConfigError("this scene has no group-4 mode for the 'bimanual' action")
    return max(cands, key=lambda m: len(m.arms)).label


def make_spec(env: gym.Env, task: str, action: str | None = None, mode: str | None = None,
              **fields: Any) -> PolicySpec:
    """The spec of a policy for ``env`` (a coopmanip env, wrapped or not).

    Args:
        task: ``'carry'`` or ``'reorient'``.
        action: one of :data:`ACTIONS` (default: the task's, :data:`DEFAULT_ACTION`).
        mode: the mode label for ``'axes'`` (default: the formation mode for carry, the
            bimanual mode for reorient).
        fields: other :class:`PolicySpec` fields (algo, net_arch; scene and base_fidelity
            default to the env's).
    """
    if task not in TASKS:
        raise UnknownNameError("task", task, TASKS)
    action = action or DEFAULT_ACTION[task]
    if action not in ACTIONS:
        raise UnknownNameError("action", action, ACTIONS)
    base = coop_env(env)
    if action in ("object", "formation"):
        label = formation_mode(env)
    elif action == "bimanual":
        label = bimanual_mode(env)
    elif action == "axes":
        label = mode or (formation_mode(env) if task == "carry" else bimanual_mode(env))
    else:
        label = ""
    if label and label not in [m.label for m in base.modes]:
        raise UnknownNameError("mode label", label, [m.label for m in base.modes])
    extra: dict[str, Any] = {}
    fields.setdefault("scene", base.cfg.name)
    fields.setdefault("observation", TASK_OBSERVATION[task])
    fields.setdefault("base_fidelity", base.cfg.base_fidelity)
    if action == "object":
        mode_ = next(m for m in base.modes if m.label == label)
        lim = base.rate_limits
        extra = {"leader": [r.name for r in base.layout.robots].index(mode_.bases[0]),
                 "base_limits": (float(lim.base_vx), float(lim.base_vy),
                                 float(lim.base_yaw_rate))}
    return PolicySpec(task=task, action=action, mode=label,
                      n_robots=base.n_robots, n_modes=len(base.modes),
                      **extra, **fields)


# ---------------------------------------------------------------------------------- encoding


def encode_observation(spec: PolicySpec, obs: dict[str, Any]) -> np.ndarray:
    """The float32 vector a policy of ``spec`` sees, from the env's Dict observation.

    carry, shape (3 + 5 n,): the goal offset in the object's heading frame (``goal_delta``:
    x, y divided by 2 m, yaw [rad]); for every base its planar pose in the object's heading
    frame (x, y [m], sin and cos of the relative yaw); every arm's grasp flag.
    reorient, shape (7 + 4 n,): the rotation vector to the goal (world [rad]); the object's
    quaternion (w >= 0); every EE's position relative to the object [m]; the grasp flags.
    ``discrete`` appends the one-hot current mode.
    transport: :func:`coopmanip.policies.features.encode` of the whole observation.
    """
    try:
        if spec.task == "transport":
            out = encode_features(transport_layout(spec.n_robots, spec.n_modes), obs)
            return np.clip(out, -10.0, 10.0)
        if spec.task == "carry":
            q = np.asarray(obs["object_quat"], dtype=float)
            gd = np.asarray(obs["goal_delta"], dtype=float)
            parts = [np.array([gd[0] / _CARRY_SCALE, gd[1] / _CARRY_SCALE, wrap_angle(gd[2])])]
            obj = np.asarray(obs["object_pos"], dtype=float)
            heading = (obj[0], obj[1], yaw_of_quat(q))  # the object's heading frame
            for base in np.asarray(obs["base_pose"], dtype=float):
                x, y, rel = se2_relative(heading, base)
                parts.append(np.array([x, y, math.sin(rel), math.cos(rel)]))
        else:
            q = np.asarray(obs["object_quat"], dtype=float)
            qn = q if q[0] >= 0 else -q
            parts = [rotation_error(q, np.asarray(obs["goal_quat"], dtype=float)), qn]
            obj = np.asarray(obs["object_pos"], dtype=float)
            parts.append((np.asarray(obs["ee_pos"], dtype=float) - obj).ravel())
        parts.append(np.asarray(obs["grasped"], dtype=float).ravel())
        if spec.action in ("discrete", "hybrid"):
            one = np.zeros(spec.n_modes)
            one[int(obs["mode"])] = 1.0
            parts.append(one)
    except KeyError as exc:
        raise ConfigError(f"a {spec.task} policy needs observation key {exc.args[0]!r}; is "
                          f"the env's task {spec.task!r}?") from None
    out = np.concatenate(parts).astype(np.float32)
    if out.shape != (spec.obs_size,):
        raise ConfigError(f"the observation encodes to shape {out.shape}, the policy expects "
                          f"({spec.obs_size},): is the scene {spec.scene!r} with "
                          f"{spec.n_robots} robots?")
    return np.clip(out, -10.0, 10.0)


def leader_axes(obs: dict[str, Any], leader: int, v_obj: np.ndarray, w: float,
                limits: tuple[float, float, float]) -> np.ndarray:
    """Formation axes (x, y, yaw of the leader) that move the object with a planar velocity.

    In the formation mode the object is rigid in the leader's ground frame, so the object's
    velocity is ``v_leader + w x r`` with ``r`` the object seen from the leader. All three axes
    are scaled together so that none exceeds full stick (the object's path keeps its direction).

    Args:
        obs: the env's Dict observation (``base_pose``, ``object_pos``).
        leader: the leader's index in the robot order.
        v_obj: the object's velocity, world frame, shape (2,) [m/s].
        w: the yaw rate [rad/s].
        limits: the base rate limits at full stick (vx, vy [m/s], yaw rate [rad/s]).

    Returns:
        axes, shape (3,), in [-1, 1].
    """
    obj = np.asarray(obs["object_pos"], dtype=float)[:2]
    lx, ly, lyaw = np.asarray(obs["base_pose"], dtype=float)[leader]
    r = obj - np.array([lx, ly])
    vl = np.asarray(v_obj, dtype=float) - w * np.array([-r[1], r[0]])
    c, s = math.cos(lyaw), math.sin(lyaw)
    axes = np.array([(c * vl[0] + s * vl[1]) / limits[0], (-s * vl[0] + c * vl[1]) / limits[1],
                     w / limits[2]])
    peak = float(np.max(np.abs(axes)))
    return axes / peak if peak > 1.0 else axes


def decode_action(spec: PolicySpec, action: np.ndarray, mode_id: int,
                  obs: dict[str, Any] | None = None) -> dict[str, Any]:
    """The env's action dict from a policy output.

    Args:
        spec: the policy's spec.
        action: the policy's output (:meth:`PolicySpec.action_space`).
        mode_id: the id of ``spec.mode`` in the env.
        obs: the env's Dict observation the action answers (needed by ``'object'``).
    """
    a = np.asarray(action)
    axes = np.zeros(6, np.float32)
    if spec.action == "discrete":
        a = a.astype(int).ravel()
        if a.shape != (3,) or not (0 <= a[0] < spec.n_modes and 0 <= a[1] < 7
                                   and 0 <= a[2] < 2):
            raise ConfigError(f"a discrete action must be (mode, axis, sign) within "
                              f"[{spec.n_modes}, 7, 2], got {action!r}")
        if a[1] < 6:
            axes[a[1]] = 1.0 if a[2] == 1 else -1.0
        mode = int(a[0])
    elif spec.action == "hybrid":
        a = np.clip(np.asarray(a, dtype=np.float32).ravel(), -1.0, 1.0)
        T, n = spec.n_modes, spec.n_robots
        if a.shape != (T + 6 + n,):
            raise ConfigError(f"a hybrid action must have shape ({T + 6 + n},): {T} mode "
                              f"logits, 6 axes, {n} grips; got {a.shape}")
        return {"mode": int(np.argmax(a[:T])), "axes": a[T:T + 6].copy(),
                "grip": (a[T + 6:] > 0.0).astype(np.int8)}
    else:
        a = np.clip(a.astype(np.float32).ravel(), -1.0, 1.0)
        n = 6 if spec.action == "axes" else 3
        if a.shape != (n,):
            raise ConfigError(f"a {spec.action!r} action must have shape ({n},), got {a.shape}")
        if spec.action == "object":
            if obs is None:
                raise ConfigError("the 'object' action needs the observation it answers")
            yaw = yaw_of_quat(np.asarray(obs["object_quat"], dtype=float))
            c, s = math.cos(yaw), math.sin(yaw)
            fwd, left = a[0] * spec.base_limits[0], a[1] * spec.base_limits[1]
            v = np.array([c * fwd - s * left, s * fwd + c * left])  # object frame -> world
            axes[[0, 1, 5]] = leader_axes(obs, spec.leader, v, a[2] * spec.base_limits[2],
                                          spec.base_limits)
        elif spec.action == "formation":
            axes[[0, 1, 5]] = a  # leader x, y, yaw
        elif spec.action == "bimanual":
            axes[3:] = a  # object roll, pitch, yaw
        else:
            axes[:] = a
        mode = mode_id
    return {"mode": mode, "axes": axes, "grip": np.ones(spec.n_robots, np.int8)}


def _mode_id(env: gym.Env, spec: PolicySpec) -> int:
    if spec.action in ("discrete", "hybrid"):
        return 0
    labels = [m.label for m in _modes(env)]
    if spec.mode not in labels:
        raise UnknownNameError("mode label", spec.mode, labels)
    return labels.index(spec.mode)


def check_env(env: gym.Env, spec: PolicySpec) -> int:
    """Check that ``env`` fits ``spec`` (robots, modes, task); the id of ``spec.mode``."""
    base = coop_env(env)
    n = base.n_robots
    if n != spec.n_robots or len(base.modes) != spec.n_modes:
        raise ConfigError(f"the policy was trained for {spec.n_robots} robots and "
                          f"{spec.n_modes} modes (scene {spec.scene!r}); this env has {n} robots "
                          f"and {len(base.modes)} modes")
    if base.task.name != spec.task:
        raise ConfigError(f"the policy was trained on task {spec.task!r}; this env's task is "
                          f"{base.task.name!r}")
    if spec.task == "transport":
        want = transport_layout(spec.n_robots, spec.n_modes)
        have = observation_layout(base.observation_space)
        if [tuple(x) for x in have] != want:
            raise ConfigError(f"the policy reads a Transport observation laid out as {want}; "
                              f"this env's is {have}")
    return _mode_id(env, spec)


class PolicyWrapper(gym.Wrapper):
    """A coopmanip env seen through a :class:`PolicySpec`: what RL libraries train on.

    The observation is :func:`encode_observation`'s vector and the action is the spec's
    (:func:`decode_action`); rewards, termination and ``info`` are the env's.
    """

    def __init__(self, env: gym.Env, spec: PolicySpec) -> None:
        super().__init__(env)
        self.spec_ = spec
        self._mode = check_env(env, spec)
        self.observation_space = spec.observation_space()
        self.action_space = spec.action_space()
        self._last: dict[str, Any] | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._last = obs
        return encode_observation(self.spec_, obs), info

    def step(self, action: Any):
        act = decode_action(self.spec_, action, self._mode, self._last)
        obs, r, term, trunc, info = self.env.step(act)
        self._last = obs
        return encode_observation(self.spec_, obs), r, term, trunc, info


# ---------------------------------------------------------------------------------- model files


def check_model_file(path: str | Path) -> Path:
    """Refuse anything that is not a model zip (SB3's ``data`` entry plus coopmanip's spec).

    Raises:
        ConfigError: the path is missing, not a zip file, or a zip without those entries.
    """
    p = Path(path)
    hint = "MODEL must be a .zip written by `coopmanip train`"
    if not p.is_file():
        raise ConfigError(f"model {str(p)!r}: no such file; {hint}")
    if not zipfile.is_zipfile(p):
        raise ConfigError(f"model {str(p)!r} is not a zip file; {hint} (model files hold "
                          f"pickles: never load one from a source you do not trust)")
    try:
        with zipfile.ZipFile(p) as z:
            names = set(z.namelist())
    except (zipfile.BadZipFile, OSError) as exc:
        raise ConfigError(f"model {str(p)!r} cannot be read as a zip: {exc}; {hint}") from None
    if "data" not in names:
        raise ConfigError(f"model {str(p)!r} is a zip without stable-baselines3's 'data' "
                          f"entry, so it is not a model; {hint}")
    if SPEC_ENTRY not in names:
        raise ConfigError(f"model {str(p)!r} has no {SPEC_ENTRY!r} entry: it was not written "
                          f"by `coopmanip train`, and coopmanip loads only its own models")
    return p


def read_spec(path: str | Path) -> PolicySpec:
    """The :class:`PolicySpec` stored in a model zip (checked by :func:`check_model_file`)."""
    p = check_model_file(path)
    with zipfile.ZipFile(p) as z:
        return PolicySpec.from_json(z.read(SPEC_ENTRY).decode("utf-8"))


def save_model(model: Any, spec: PolicySpec, path: str | Path) -> Path:
    """Save an SB3 ``model`` to ``path`` (``.zip`` added) with ``spec`` inside."""
    p = Path(path)
    if p.suffix != ".zip":
        p = p.with_name(p.name + ".zip")
    p.parent.mkdir(parents=True, exist_ok=True)
    model.save(p, exclude=list(_TRAINING_STATE))
    with zipfile.ZipFile(p, "a") as z:
        z.writestr(SPEC_ENTRY, spec.to_json())
    return p


def _sb3() -> Any:
    try:
        import stable_baselines3
    except ImportError:
        raise ConfigError("stable-baselines3 is not installed; install the rl extra: "
                          "pip install 'coopmanip[rl]'") from None
    return stable_baselines3


def algo_class(algo: str) -> Any:
    """The SB3 class of ``'ppo'`` or ``'sac'``."""
    sb3 = _sb3()
    if algo not in ALGOS:
        raise UnknownNameError("algo", algo, ALGOS)
    return sb3.PPO if algo == "ppo" else sb3.SAC


def _replacements(spec: PolicySpec) -> dict[str, Any]:
    """Every field SB3 pickles, rebuilt from the spec (so that nothing is unpickled)."""
    _sb3()
    from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
    from stable_baselines3.sac.policies import SACPolicy

    def constant(_progress: float) -> float:
        return 0.0  # schedules only matter for training; a loaded model is rebuilt for it

    out: dict[str, Any] = {
        "observation_space": spec.observation_space(),
        "action_space": spec.action_space(),
        "lr_schedule": constant,
        **dict.fromkeys(_TRAINING_STATE),
    }
    if spec.algo == "ppo":
        out.update(policy_class=ActorCriticPolicy, rollout_buffer_class=RolloutBuffer,
                   clip_range=0.2)
    else:
        out.update(policy_class=SACPolicy, replay_buffer_class=ReplayBuffer,
                   train_freq=TrainFreq(1, TrainFrequencyUnit.STEP))
    return out


def load_model(path: str | Path, device: str = "cpu") -> tuple[Any, PolicySpec]:
    """Load a model zip written by :func:`save_model` without unpickling anything in it.

    Every field that SB3 stores as a pickle is replaced by one rebuilt from the spec; a file
    with a pickled field this function does not know is refused. Model files can still be
    crafted to attack the zip or torch readers: never load one from a source you do not trust.

    Raises:
        ConfigError: not a model zip (see :func:`check_model_file`), a bad spec, an unknown
            pickled field, or the rl extra is missing.
    """
    p = check_model_file(path)
    spec = read_spec(p)
    repl = _replacements(spec)
    with zipfile.ZipFile(p) as z:
        try:
            data = json.loads(z.read("data").decode("utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"model {str(p)!r}: its 'data' entry is not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"model {str(p)!r}: its 'data' entry is not a JSON object")
    pickled = [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]
    unknown = sorted(set(pickled) - set(repl))
    if unknown:
        raise ConfigError(f"model {str(p)!r} holds pickled field(s) {unknown} that coopmanip "
                          f"does not rebuild; refusing to unpickle them")
    model = algo_class(spec.algo).load(p, device=device, custom_objects=repl,
                                       print_system_info=False)
    return model, spec


class AgentOperator(PolicyOperator):
    """A trained policy as an operator: ``act(obs)`` is the command for a Dict observation.

    Args:
        model: a model zip path (loaded with :func:`load_model`) or an SB3 model in memory.
        env: the coopmanip env it will drive (checked against the spec; the mode ids come from
            it).
        spec: the spec of an in-memory ``model`` (read from the zip for a path).
        deterministic: take the policy's mean action (default) rather than sampling it.
    """

    def __init__(self, model: Any, env: gym.Env, spec: PolicySpec | None = None,
                 deterministic: bool = True) -> None:
        if isinstance(model, (str, Path)):
            model, spec = load_model(model)
        elif spec is None:
            raise ConfigError("AgentOperator needs spec= for a model given in memory")
        self.model = model
        self.spec = spec
        self.deterministic = bool(deterministic)
        self._mode = check_env(env, spec)

    def reseed(self, seed: int) -> None:
        """Seed the sampling of a stochastic policy from an episode's reset seed (torch's
        generator, which SB3 samples from); a deterministic one draws nothing."""
        if not self.deterministic:
            import torch

            torch.manual_seed(int(np.random.SeedSequence([int(seed), 3]).generate_state(1)[0]))

    def action(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The action dict for ``obs`` (the policies are feed-forward: nothing to reset)."""
        x = encode_observation(self.spec, obs)
        a, _ = self.model.predict(x, deterministic=self.deterministic)
        return decode_action(self.spec, a, self._mode, obs)


__all__ = [
    "ACTIONS",
    "ALGOS",
    "AgentOperator",
    "DEFAULT_ACTION",
    "OBSERVATIONS",
    "Operator",
    "PolicySpec",
    "PolicyWrapper",
    "SPEC_ENTRY",
    "TASKS",
    "algo_class",
    "bimanual_mode",
    "check_env",
    "check_model_file",
    "decode_action",
    "encode_observation",
    "formation_mode",
    "leader_axes",
    "load_model",
    "make_spec",
    "read_spec",
    "rotation_error",
    "save_model",
]
