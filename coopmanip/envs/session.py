"""One factory for the env of a session: a scene, a task and the options a run must state to be
reproduced. Teleoperation, replay, evaluation and training all build their env through it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from coopmanip.errors import ConfigError, UnknownNameError


@dataclass(frozen=True)
class Session:
    """The env settings of a session (what a recorded script or dataset states to replay it).

    Attributes:
        scene: a preset name or a :class:`~coopmanip.models.config.SceneConfig`.
        task: a registered task name (:data:`~coopmanip.envs.tasks.TASKS`).
        base_fidelity: ``'gait'`` or ``'ideal'``, or ``None`` (the scene's).
        localisation: ``'optitrack'``, ``'ground-truth'`` or a
            :class:`~coopmanip.localisation.TrackerConfig`.
        start: ``'grasped'`` or ``'free'``, or ``None`` (the scene's).
        seed: the reset seed.
        control_hz: the operator's command rate [Hz].
        rate_limits: a :class:`~coopmanip.controllers.coupling.RateLimits` or a dict of its
            fields (``None``: the defaults).
        max_episode_steps: truncation [control steps] (``None``: the task's registered limit
            with ``wrap=True``, none without).
        render_mode: ``None``, ``'rgb_array'`` or ``'human'``.
        width, height: render size [px].
        grasp: ``'weld'``, ``'contact'`` or a
            :class:`~coopmanip.controllers.grasp.GraspConfig` (``None``: the env's default,
            the weld).
    """

    scene: Any = "paper-real"
    task: str = "teleop"
    base_fidelity: str | None = None
    localisation: Any = "optitrack"
    start: str | None = None
    seed: int = 0
    control_hz: float = 20.0
    rate_limits: Any = None
    max_episode_steps: int | None = None
    render_mode: str | None = None
    width: int = 640
    height: int = 480
    grasp: Any = None

    def replace(self, **changes: Any) -> Session:
        return dataclasses.replace(self, **changes)

    def env_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of :class:`~coopmanip.envs.teleop_env.CoopManipEnv`."""
        from coopmanip.controllers.coupling import RateLimits

        limits = self.rate_limits
        if isinstance(limits, dict):
            try:
                limits = RateLimits(**limits)
            except TypeError as exc:
                raise ConfigError(f"rate_limits must hold RateLimits fields: {exc}") from None
        kw: dict[str, Any] = {
            "scene": self.scene, "task": self.task, "base_fidelity": self.base_fidelity,
            "localisation": self.localisation, "start": self.start,
            "control_hz": self.control_hz, "rate_limits": limits or RateLimits(),
            "render_mode": self.render_mode, "width": self.width, "height": self.height}
        if self.grasp is not None:
            kw["grasp"] = self.grasp
        return kw

    def make_env(self, *, wrap: bool = False) -> Any:
        """The env of this session.

        Args:
            wrap: ``False``: the :class:`~coopmanip.envs.teleop_env.CoopManipEnv` itself
                (truncated after ``max_episode_steps`` if given); ``True``: through
                ``gymnasium.make`` with the task's registered id (its time limit unless
                ``max_episode_steps`` is given, Gymnasium's checks), as a learner expects.
        """
        kw = self.env_kwargs()
        if wrap:
            import gymnasium as gym

            from coopmanip.envs.tasks import TASKS

            if self.task not in TASKS:
                raise UnknownNameError("task", self.task, TASKS)
            env_id = TASKS[self.task].env_id
            if env_id is None:
                raise ConfigError(f"task {self.task!r} has no Gymnasium id (register_task(..., "
                                  "env_id=...))")
            kw.pop("task")
            if self.max_episode_steps is not None:
                kw["max_episode_steps"] = int(self.max_episode_steps)
            return gym.make(env_id, **kw)
        from coopmanip.envs.teleop_env import CoopManipEnv

        if self.max_episode_steps is not None:
            kw["max_episode_seconds"] = int(self.max_episode_steps) / float(self.control_hz)
        return CoopManipEnv(**kw)


__all__ = ["Session"]
