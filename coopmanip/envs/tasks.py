"""Tasks: what an episode asks for. Observation extras, reward terms, success and termination.

A task never touches MuJoCo directly: it reads the :class:`StepView` the environment gives it
(the estimated state) and the :class:`~coopmanip.controllers.team.TeamStatus` the team reports
(falls, the object's true height, slips); :meth:`Task.evaluate` judges each control step.
Reward terms are reported in ``info['reward_terms']`` and sum exactly to the reward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

from coopmanip.controllers.team import TeamStatus
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.geometry import quat_angle, quat_from_axis_angle, quat_mul, se2_relative, wrap_angle
from coopmanip.models.config import SceneConfig
from coopmanip.validate import check_interval, check_real

if TYPE_CHECKING:
    from coopmanip.models.scene import CompiledScene


@dataclass
class StepView:
    """What a task sees after a step (all world frame, as the environment estimates it).

    Attributes:
        object_pos: (3,) [m]; object_quat: (4,) wxyz; object_yaw: [rad].
        object_start_pos / object_start_quat: at reset.
        base_planar: (n, 3) x, y, yaw of every base [m, m, rad].
        base_start_planar: the same at reset.
        internal_force: the internal force between the holding hands [N].
        grasped: (n,) bool.
        dt: control period [s].
        ee_pos: (n, 3) every EE's estimated position [m] (the localised base composed with
            the arm's encoders), or ``None`` where a caller does not give it.
    """

    object_pos: np.ndarray
    object_quat: np.ndarray
    object_yaw: float
    object_start_pos: np.ndarray
    object_start_quat: np.ndarray
    base_planar: np.ndarray
    base_start_planar: np.ndarray
    internal_force: float
    grasped: np.ndarray
    dt: float
    ee_pos: np.ndarray | None = None


@dataclass(frozen=True)
class Limits:
    """Episode limits that end an episode, with the reason in ``info['termination']``.

    Attributes:
        drop_height: the object below this height [m] is dropped.
        stop_on_slip: a grasp slipping ends the episode (``'force limit: ...'`` for a weld
            over its force limit, ``'slip: ...'`` for a contact grasp's object sliding out).
        fence_margin: with the optical tracker, base commands are scaled so that no tracked
            base comes closer than this to the edge of the capture volume [m] (its origin; it
            slows down over the last metre and stops there), so a person at full stick stops
            inside the volume instead of losing tracking; ``None`` turns the fence off.

    A fall is not a field here: a legged base at ``gait`` fidelity has fallen when its trunk is
    below half its standing height or tilted over 45 degrees (the gait controller's own test,
    :meth:`~coopmanip.controllers.locomotion.LeggedController.is_fallen`); wheeled, planar and
    ``ideal`` bases cannot fall.
    """

    drop_height: float = 0.15
    stop_on_slip: bool = True
    fence_margin: float | None = 0.3

    def __post_init__(self) -> None:
        if self.fence_margin is not None:
            check_real("Limits", "fence_margin", self.fence_margin, 0.0, 5.0, unit="[m]")


@dataclass(frozen=True)
class Evaluation:
    """A task's judgement of one control step.

    Attributes:
        reward_terms: the reward's terms; they sum to ``reward``.
        termination: why the episode ends now (``''`` while it runs).
        success: the task's goal is met.
        terminated: the episode ends (a termination, or a success in a task that ends on it).
    """

    reward_terms: dict[str, float]
    termination: str
    success: bool
    terminated: bool

    @property
    def reward(self) -> float:
        return float(sum(self.reward_terms.values()))


def _fell(s: TeamStatus, limits: Limits) -> str:
    return f"fall: {', '.join(s.fallen)} fell" if s.fallen else ""


def _dropped(s: TeamStatus, limits: Limits) -> str:
    if s.object_height < limits.drop_height:
        return (f"drop: the object fell to {s.object_height:.2f} m "
                f"(below {limits.drop_height} m)")
    return ""


def _tracking_lost(s: TeamStatus, limits: Limits) -> str:
    if s.tracking == "lost" and s.mobile:
        return "tracking lost: a base was unseen longer than max_loss_s; bases stopped"
    return ""


def _force_limit(s: TeamStatus, limits: Limits) -> str:
    if not (s.slips and limits.stop_on_slip):
        return ""
    # a weld lets go past its force limit; a contact grasp's object slides in the fingers
    return ("force limit: " if s.grasp == "weld" else "slip: ") + s.slips[0].reason


def _diverged(s: TeamStatus, limits: Limits) -> str:
    return "" if s.finite else "physics diverged (non-finite state)"


#: the team's faults that end any episode, checked in this order (the first one is the reason)
FAULTS = (_fell, _dropped, _tracking_lost, _force_limit, _diverged)


#: a tracker capture volume, ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi)) [m]
Volume = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]


#: registered tasks: name -> Task subclass (:func:`register_task`)
TASKS: dict[str, type[Task]] = {}


def register_task(name: str, *, env_id: str | None = None,
                  max_episode_steps: int | None = None):
    """Class decorator: register a :class:`Task` subclass as ``name`` (``task=name`` in the
    env) and, with ``env_id``, as a Gymnasium id (``gymnasium.make(env_id, ...)``).

    A new task is one class and this decorator::

        @register_task("lift", env_id="mylab/Lift-v0", max_episode_steps=600)
        class Lift(Task): ...

    Raises:
        ConfigError: ``name`` (or ``env_id``) is already taken by another task.
    """

    def deco(cls: type[Task]) -> type[Task]:
        if not (isinstance(cls, type) and issubclass(cls, Task)):
            raise ConfigError(f"register_task({name!r}) decorates a Task subclass, got {cls!r}")
        if name in TASKS and TASKS[name] is not cls:
            raise ConfigError(f"task {name!r} is already registered ({TASKS[name].__name__}); "
                              f"registered: {', '.join(sorted(TASKS))}")
        cls.name = name
        cls.env_id = env_id
        TASKS[name] = cls
        if env_id is not None:
            from gymnasium.envs.registration import register, registry

            if env_id in registry:
                if registry[env_id].kwargs.get("task") != name:
                    raise ConfigError(f"Gymnasium id {env_id!r} is already registered for "
                                      "another env")
            else:
                register(id=env_id, entry_point="coopmanip.envs.teleop_env:CoopManipEnv",
                         kwargs={"task": name}, max_episode_steps=max_episode_steps)
        return cls

    return deco


def env_ids() -> dict[str, str]:
    """The Gymnasium id of every registered task that has one (:func:`register_task`'s
    ``env_id``), by task name: the built-in tasks and any a user has registered since."""
    return {name: cls.env_id for name, cls in TASKS.items() if cls.env_id is not None}


def task_env_id(task: str) -> str:
    """The Gymnasium id of the registered task ``task``.

    Raises:
        ConfigError: no task of that name has a Gymnasium id (the message lists those that do).
    """
    ids = env_ids()
    if task not in ids:
        raise ConfigError(f"unknown task {task!r}; valid: {', '.join(ids)} (a task of your own "
                          "is offered once registered with an env_id: register_task)")
    return ids[task]


class Task:
    """The base task: no reward, never succeeds (teleoperation and replay).

    Attributes:
        name: the task's name.
        tracker_volume: the capture volume this task needs the optical tracker to cover
            (``((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi))`` [m]), or ``None`` for the default
            :class:`~coopmanip.localisation.TrackerConfig` volume. The env applies it whenever
            the localisation is the string ``'optitrack'`` (or a dict without ``volume``); a
            ``TrackerConfig`` the user passes is used as given.
    """

    name = "teleop"
    #: the Gymnasium id :func:`register_task` gave the task (``None``: none)
    env_id: str | None = None
    #: the dataclass of this task's ``task_params`` (``None``: the task takes none)
    params_type: type | None = None
    tracker_volume: Volume | None = None
    #: a success ends the episode (teleoperation goes on)
    ends_on_success = False
    #: the keys this task adds to ``info``, at reset and at every step (:meth:`info`)
    info_keys: tuple[str, ...] = ()

    def configure_scene(self, cfg: SceneConfig, start: str | None) -> SceneConfig:
        """The scene this task runs in, from the one asked for (``start``: the env's
        ``start`` argument, ``None`` when not given). The base task keeps it as it is."""
        return cfg

    def bind(self, scene: CompiledScene) -> None:
        """Read what the task needs of the compiled scene's fixed geometry, once."""

    def default_options(self) -> dict:
        """Reset options this task uses unless the caller gives them (none here)."""
        return {}

    def info(self, view: StepView) -> dict:
        """The task's extra ``info`` entries: exactly :attr:`info_keys`."""
        return {}

    def observation_space(self) -> dict[str, gym.Space]:
        return {}

    def reset(self, view: StepView, rng: np.random.Generator, options: dict) -> None:
        """Pick the episode's goal (if any)."""

    def observe(self, view: StepView) -> dict[str, np.ndarray]:
        return {}

    def reward_terms(self, view: StepView) -> dict[str, float]:
        return {}

    def success(self, view: StepView) -> bool:
        return False

    def termination(self, status: TeamStatus, limits: Limits) -> str:
        """Why the episode ends now (``''`` while it runs): the first of :data:`FAULTS`."""
        for fault in FAULTS:
            why = fault(status, limits)
            if why:
                return why
        return ""

    def evaluate(self, view: StepView, status: TeamStatus, limits: Limits) -> Evaluation:
        """Judge a control step: reward terms, termination and success, in that order (the
        reward terms may keep state from one step to the next)."""
        terms = self.reward_terms(view)
        termination = self.termination(status, limits)
        success = bool(self.success(view))
        return Evaluation(terms, termination, success,
                          bool(termination) or (success and self.ends_on_success))


@dataclass(frozen=True)
class CarryParams:
    """Carry: bring the held object to a goal position and yaw a few metres away.

    Attributes:
        goal_distance: (min, max) distance of the goal from the object's start [m].
        goal_yaw: (min, max) goal yaw change [rad].
        pos_tolerance: success radius [m]; yaw_tolerance: [rad].
        progress_weight / yaw_weight / force_weight / time_penalty: reward weights.
        success_bonus: added once the goal is reached.
        force_free: internal force below which no penalty is paid [N].
    """

    goal_distance: tuple[float, float] = (1.0, 2.0)
    goal_yaw: tuple[float, float] = (-0.5, 0.5)
    pos_tolerance: float = 0.15
    yaw_tolerance: float = 0.2
    progress_weight: float = 10.0
    yaw_weight: float = 5.0  # 1 rad of yaw is worth 0.5 m of progress (benchmarks/rl.md)
    force_weight: float = 0.01
    force_free: float = 20.0
    time_penalty: float = 0.01
    success_bonus: float = 10.0

    def __post_init__(self) -> None:
        check_interval("CarryParams", "goal_distance", self.goal_distance, 0.0, unit="[m]")
        check_interval("CarryParams", "goal_yaw", self.goal_yaw, unit="[rad]")


#: Carry's tracking volume: the paper's 4.5 m x 3 m cannot hold a team carrying an object 1-2 m
#: in any direction, so Carry tracks in a larger 8 m x 8 m hall (same rate, noise, latency)
CARRY_VOLUME = ((-4.0, 4.0), (-4.0, 4.0), (0.0, 2.5))


@register_task("carry", env_id="coopmanip/Carry-v0", max_episode_steps=1200)
class Carry(Task):
    """Carry the held object to a goal position and yaw (the bases walk, the arms hold); tracked
    in :data:`CARRY_VOLUME`."""

    name = "carry"
    params_type = CarryParams
    tracker_volume = CARRY_VOLUME
    ends_on_success = True

    def __init__(self, params: CarryParams | None = None) -> None:
        self.params = params or CarryParams()
        self.goal = np.zeros(3)  # x, y, yaw
        self._prev_dist = 0.0
        self._prev_yaw_err = 0.0

    def observation_space(self) -> dict[str, gym.Space]:
        w = 50.0
        lim = np.array([w, w, math.pi])
        return {"goal": gym.spaces.Box(-lim, lim, (3,), np.float64),
                "goal_delta": gym.spaces.Box(-2 * lim, 2 * lim, (3,), np.float64)}

    def reset(self, view: StepView, rng: np.random.Generator, options: dict) -> None:
        goal = options.get("goal")
        if goal is not None:
            g = np.asarray(goal, dtype=float)
            if g.shape != (3,) or not np.all(np.isfinite(g)):
                raise ConfigError(f"options['goal'] must be (x, y, yaw) finite, got {goal!r}")
            self.goal = g
        else:
            p = self.params
            d = rng.uniform(*p.goal_distance)
            ang = rng.uniform(-math.pi, math.pi)
            self.goal = np.array([view.object_start_pos[0] + d * math.cos(ang),
                                  view.object_start_pos[1] + d * math.sin(ang),
                                  wrap_angle(view.object_yaw + rng.uniform(*p.goal_yaw))])
        self._prev_dist, self._prev_yaw_err = self._errors(view)

    def _errors(self, view: StepView) -> tuple[float, float]:
        dist = float(np.linalg.norm(view.object_pos[:2] - self.goal[:2]))
        yaw_err = abs(wrap_angle(view.object_yaw - self.goal[2]))
        return dist, yaw_err

    def _delta(self, view: StepView) -> np.ndarray:
        # goal relative to the object, in the object's heading frame
        return se2_relative((view.object_pos[0], view.object_pos[1], view.object_yaw), self.goal)

    def observe(self, view: StepView) -> dict[str, np.ndarray]:
        return {"goal": self.goal.copy(), "goal_delta": self._delta(view)}

    def reward_terms(self, view: StepView) -> dict[str, float]:
        p = self.params
        dist, yaw_err = self._errors(view)
        terms = {
            "progress": p.progress_weight * (self._prev_dist - dist),
            "yaw_progress": p.yaw_weight * (self._prev_yaw_err - yaw_err),
            "internal_force": -p.force_weight * max(0.0, view.internal_force - p.force_free),
            "time": -p.time_penalty,
            "success": p.success_bonus if self.success(view) else 0.0,
        }
        self._prev_dist, self._prev_yaw_err = dist, yaw_err
        return terms

    def success(self, view: StepView) -> bool:
        dist, yaw_err = self._errors(view)
        return dist <= self.params.pos_tolerance and yaw_err <= self.params.yaw_tolerance


@dataclass(frozen=True)
class ReorientParams:
    """Reorient: bring the held object to a goal orientation without moving the bases.

    Attributes:
        goal_angle: (min, max) rotation of the goal from the start orientation [rad].
        tolerance: success angle [rad].
        progress_weight / base_weight / force_weight / time_penalty / success_bonus: weights.
        force_free: internal force below which no penalty is paid [N].
    """

    goal_angle: tuple[float, float] = (0.2, 0.5)
    tolerance: float = 0.08
    progress_weight: float = 10.0
    base_weight: float = 5.0
    force_weight: float = 0.01
    force_free: float = 20.0
    time_penalty: float = 0.01
    success_bonus: float = 10.0


@register_task("reorient", env_id="coopmanip/Reorient-v0", max_episode_steps=400)
class Reorient(Task):
    """Rotate the held object to a goal orientation; moving the bases is penalised."""

    name = "reorient"
    params_type = ReorientParams
    ends_on_success = True

    def __init__(self, params: ReorientParams | None = None) -> None:
        self.params = params or ReorientParams()
        self.goal = np.array([1.0, 0.0, 0.0, 0.0])
        self._prev = 0.0

    def observation_space(self) -> dict[str, gym.Space]:
        return {"goal_quat": gym.spaces.Box(-1.0, 1.0, (4,), np.float64),
                "angle_to_goal": gym.spaces.Box(0.0, math.pi, (1,), np.float64)}

    def reset(self, view: StepView, rng: np.random.Generator, options: dict) -> None:
        goal = options.get("goal_quat")
        if goal is not None:
            g = np.asarray(goal, dtype=float)
            if g.shape != (4,) or not np.all(np.isfinite(g)) or np.linalg.norm(g) < 1e-6:
                raise ConfigError("options['goal_quat'] must be a finite wxyz quaternion")
            self.goal = g / np.linalg.norm(g)
        else:
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            ang = rng.uniform(*self.params.goal_angle)
            dq = quat_from_axis_angle(axis, ang)
            # a world-frame rotation of the start orientation
            self.goal = quat_mul(dq, view.object_start_quat)
        self._prev = quat_angle(view.object_quat, self.goal)

    def observe(self, view: StepView) -> dict[str, np.ndarray]:
        return {"goal_quat": self.goal.copy(),
                "angle_to_goal": np.array([quat_angle(view.object_quat, self.goal)])}

    def reward_terms(self, view: StepView) -> dict[str, float]:
        p = self.params
        ang = quat_angle(view.object_quat, self.goal)
        base_move = float(np.linalg.norm(view.base_planar[:, :2] - view.base_start_planar[:, :2],
                                         axis=1).sum())
        terms = {
            "progress": p.progress_weight * (self._prev - ang),
            "base_motion": -p.base_weight * base_move * view.dt,
            "internal_force": -p.force_weight * max(0.0, view.internal_force - p.force_free),
            "time": -p.time_penalty,
            "success": p.success_bonus if ang <= p.tolerance else 0.0,
        }
        self._prev = ang
        return terms

    def success(self, view: StepView) -> bool:
        return quat_angle(view.object_quat, self.goal) <= self.params.tolerance


register_task("teleop", env_id="coopmanip/Teleop-v0")(Task)


def make_task(task: str | Task, params: object | None = None) -> Task:
    """A task instance: ``task`` is a registered name (:data:`TASKS`) or a :class:`Task`;
    ``params`` its ``params_type`` instance (``None``: defaults)."""
    if isinstance(task, Task):
        return task
    if not isinstance(task, str) or task not in TASKS:
        raise UnknownNameError("task", task, TASKS)
    cls = TASKS[task]
    if params is None:
        return cls()
    expected = cls.params_type
    if expected is None or not isinstance(params, expected):
        allowed = (expected.__name__ if expected
                   else f"none (the {task} task has no parameters)")
        raise ConfigError(f"task_params for task {task!r} must be a {allowed}, got {params!r}")
    return cls(params)  # type: ignore[call-arg]


# tasks in their own modules register themselves on import (after the names above exist)
import coopmanip.envs.transport  # noqa: E402,F401
