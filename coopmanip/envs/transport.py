"""Transport: a multi-phase task that needs mode switching.

The object starts on its stand, the arms at home with their grippers open and the mobile bases
jittered. The team must reach and grip with every hand (group 1 arm modes), lift the object
together (group 4), carry it to the goal (group 5, or 2, 3 and 6 where they help), lower it onto
the goal stand (group 4), open every gripper and back the arms off (group 1).

The object is heavier than one arm can lift (:attr:`TransportParams.mass`), so no robot can do it
alone. Everything the task reports (``info['phase']``, the reward terms, success) is judged from
the controllers' estimates: the localised object pose, the EEs from the localised bases and the
arms' encoders, and the grasp state.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

from coopmanip.controllers.team import TeamStatus
from coopmanip.envs.tasks import (
    CARRY_VOLUME,
    Evaluation,
    Limits,
    StepView,
    Task,
    register_task,
)
from coopmanip.errors import ConfigError
from coopmanip.geometry import quat_to_mat, wrap_angle
from coopmanip.models.config import SceneConfig
from coopmanip.validate import check_real, is_sequence

if TYPE_CHECKING:
    from coopmanip.models.scene import CompiledScene

#: the phases of a transport, in order (``info['phase']``; ``observation['phase']`` is the index)
PHASES = ("reach", "grasp", "lift", "carry", "lower", "release", "retreat", "done")


@dataclass(frozen=True)
class TransportParams:
    """Transport: what is carried, where to, and when it counts as done.

    Attributes:
        mass: the object's mass [kg]; the default is more than one arm of the presets can lift
            (``tests/test_transport.py`` shows a lone robot failing) and what two or three
            hold well inside the grasp force limit.
        goal: the goal stand's offset from the object's start, (dx, dy, dyaw) in world axes
            [m, m, rad]. The default is 1 m to the side of the presets' teams (across the line
            of a facing pair), so that no base starts on the goal stand or walks through it.
        base_jitter: the reset's default ``base_jitter`` (dxy [m], dyaw [rad]); a caller's
            ``options['base_jitter']`` replaces it.
        lift_height: how far above its rest height the object counts as lifted [m].
        pos_tolerance: success radius, horizontal [m]; height_tolerance: from the rest height
            on the goal stand [m]; yaw_tolerance: [rad].
        rest_speed: the object is at rest below this speed [m/s].
        backoff: each EE must be farther than this from its grasp site at the end [m].
        reach_tolerance: EEs within this of their grasp sites are in the ``grasp`` phase [m].
        phase_bonus: reward for entering the next phase (paid back on falling back).
        shaping_weight: reward per metre of progress inside a phase.
        force_weight / force_free: internal force penalty per newton above ``force_free`` [N].
        time_penalty: per control step; success_bonus: once, on success.
    """

    mass: float = 2.5
    goal: tuple[float, float, float] = (0.0, 1.0, 0.2)
    base_jitter: tuple[float, float] = (0.04, 0.08)
    lift_height: float = 0.10
    pos_tolerance: float = 0.05
    height_tolerance: float = 0.02
    yaw_tolerance: float = 0.1
    rest_speed: float = 0.03
    backoff: float = 0.08
    reach_tolerance: float = 0.03
    phase_bonus: float = 1.0
    shaping_weight: float = 5.0
    force_weight: float = 0.01
    force_free: float = 30.0
    time_penalty: float = 0.01
    success_bonus: float = 10.0

    def __post_init__(self) -> None:
        check_real("TransportParams", "mass", self.mass, 1e-3, 20.0, unit="[kg]")
        g = self.goal
        if not is_sequence(g, 3):
            raise ConfigError(f"TransportParams.goal = {g!r} must be (dx [m], dy [m], dyaw "
                              "[rad])")
        j = self.base_jitter
        if not is_sequence(j, 2):
            raise ConfigError(f"TransportParams.base_jitter = {j!r} must be (dxy [m], dyaw "
                              "[rad])")
        check_real("TransportParams", "base_jitter[0]", j[0], 0.0, 0.5, unit="[m]")
        check_real("TransportParams", "base_jitter[1]", j[1], 0.0, 0.5, unit="[rad]")
        for name, unit in (("lift_height", "[m]"), ("pos_tolerance", "[m]"),
                           ("height_tolerance", "[m]"), ("yaw_tolerance", "[rad]"),
                           ("rest_speed", "[m/s]"), ("backoff", "[m]"),
                           ("reach_tolerance", "[m]")):
            check_real("TransportParams", name, getattr(self, name), 0.0, 2.0, lo_open=True,
                       unit=unit)


@register_task("transport", env_id="coopmanip/Transport-v0", max_episode_steps=1200)
class Transport(Task):
    """Grasp, lift, carry, lower, release and back off: a task of every mode group."""

    name = "transport"
    params_type = TransportParams
    ends_on_success = True
    info_keys = ("phase",)
    #: the team walks 1 m and more beside its start: tracked in Carry's 8 m x 8 m hall
    tracker_volume = CARRY_VOLUME

    def __init__(self, params: TransportParams | None = None) -> None:
        self.params = params or TransportParams()
        self.goal = np.zeros(4)  # x, y, z (the object's rest height on the goal stand), yaw
        self._sites_local = np.zeros((0, 3))
        self._phase = 0
        self._prev_pos: np.ndarray | None = None
        self._speed = 0.0
        self._prev_progress = 0.0

    # -------------------------------------------------------------- scene

    def configure_scene(self, cfg: SceneConfig, start: str | None) -> SceneConfig:
        """A free start, the heavy object and the goal stand; the preset is otherwise kept."""
        if start == "grasped":
            raise ConfigError("task 'transport' starts with the object on its stand: start must "
                              "be 'free' or left out, got 'grasped'")
        dx, dy, dyaw = self.params.goal
        obj = dataclasses.replace(cfg.object, mass=self.params.mass,
                                  goal_stand=(float(dx), float(dy), float(dyaw)))
        return dataclasses.replace(cfg, start="free", object=obj)

    def bind(self, scene: CompiledScene) -> None:
        # grasp site k faces robot k (models/scene.py); their positions in the object frame
        m = scene.model
        self._sites_local = np.array([m.site(s).pos.copy() for s in scene.layout.grasp_sites])

    def default_options(self) -> dict:
        return {"base_jitter": tuple(self.params.base_jitter)}

    # -------------------------------------------------------------- state

    def _sites(self, view: StepView) -> np.ndarray:
        R = quat_to_mat(view.object_quat)
        return view.object_pos + self._sites_local @ R.T

    def _errors(self, view: StepView) -> tuple[float, float, float]:
        """Horizontal distance [m], height above rest [m] and yaw error [rad] to the goal."""
        dxy = float(np.linalg.norm(view.object_pos[:2] - self.goal[:2]))
        dz = float(view.object_pos[2] - self.goal[2])
        dyaw = abs(wrap_angle(view.object_yaw - self.goal[3]))
        return dxy, dz, dyaw

    def _ee_site_dist(self, view: StepView) -> np.ndarray:
        if view.ee_pos is None:
            raise ConfigError("task 'transport' needs the EE estimates (StepView.ee_pos)")
        n = len(view.ee_pos)
        return np.linalg.norm(view.ee_pos - self._sites(view)[:n], axis=1)

    def _phase_of(self, view: StepView) -> int:
        p = self.params
        dxy, dz, dyaw = self._errors(view)
        rest_z = float(view.object_start_pos[2])
        held = np.asarray(view.grasped, dtype=bool)
        dist = self._ee_site_dist(view)
        at_goal = dxy <= p.pos_tolerance and dyaw <= p.yaw_tolerance
        if not at_goal:
            if not held.all():
                return PHASES.index("grasp" if (dist <= p.reach_tolerance).all() else "reach")
            lifted = view.object_pos[2] - rest_z >= 0.8 * p.lift_height
            return PHASES.index("carry" if lifted else "lift")
        if held.any():
            return PHASES.index("lower" if dz > p.height_tolerance else "release")
        if (dist <= p.backoff).any():
            return PHASES.index("retreat")
        return PHASES.index("done")

    def _progress(self, view: StepView, phase: int) -> float:
        """How far the current phase still has to go [m] (0 at its end)."""
        p = self.params
        dxy, dz, dyaw = self._errors(view)
        name = PHASES[phase]
        dist = self._ee_site_dist(view)
        if name in ("reach", "grasp"):
            return float(dist.mean())
        if name == "lift":
            rest_z = float(view.object_start_pos[2])
            return max(0.0, p.lift_height - (float(view.object_pos[2]) - rest_z))
        if name == "carry":
            return dxy + 0.5 * dyaw
        if name == "lower":
            return max(0.0, dz)
        if name == "release":
            return 0.1 * float(np.sum(view.grasped))
        if name == "retreat":
            return float(np.sum(np.maximum(0.0, p.backoff - dist)))
        return 0.0

    # -------------------------------------------------------------- Task API

    def observation_space(self) -> dict[str, gym.Space]:
        w = 50.0
        lo = np.array([-w, -w, -w, -math.pi])
        n = len(self._sites_local) or 1
        return {"goal": gym.spaces.Box(lo, -lo, (4,), np.float64),
                "grasp_sites": gym.spaces.Box(-w, w, (n, 3), np.float64),
                "phase": gym.spaces.Discrete(len(PHASES))}

    def reset(self, view: StepView, rng: np.random.Generator, options: dict) -> None:
        dx, dy, dyaw = self.params.goal
        s = view.object_start_pos
        self.goal = np.array([s[0] + dx, s[1] + dy, s[2], wrap_angle(view.object_yaw + dyaw)])
        self._prev_pos = view.object_pos.copy()
        self._speed = 0.0
        self._phase = self._phase_of(view)
        self._prev_progress = self._progress(view, self._phase)

    def observe(self, view: StepView) -> dict[str, np.ndarray]:
        return {"goal": self.goal.copy(),
                "grasp_sites": np.clip(self._sites(view), -50.0, 50.0),
                "phase": np.int64(self._phase)}

    def info(self, view: StepView) -> dict:
        return {"phase": PHASES[self._phase]}

    def reward_terms(self, view: StepView) -> dict[str, float]:
        p = self.params
        if self._prev_pos is not None:
            self._speed = float(np.linalg.norm(view.object_pos - self._prev_pos)) / view.dt
        self._prev_pos = view.object_pos.copy()
        phase = self._phase_of(view)
        progress = self._progress(view, phase)
        terms = dict.fromkeys(PHASES[:-1], 0.0)
        if phase == self._phase and PHASES[phase] in terms:
            terms[PHASES[phase]] = p.shaping_weight * (self._prev_progress - progress)
        terms["phase"] = p.phase_bonus * (phase - self._phase)
        terms["internal_force"] = -p.force_weight * max(0.0, view.internal_force - p.force_free)
        terms["time"] = -p.time_penalty
        self._phase, self._prev_progress = phase, progress
        terms["success"] = p.success_bonus if self.success(view) else 0.0
        return terms

    def success(self, view: StepView) -> bool:
        """At the goal on its stand, at rest, released, every arm backed off."""
        p = self.params
        dxy, dz, dyaw = self._errors(view)
        return bool(dxy <= p.pos_tolerance and abs(dz) <= p.height_tolerance
                    and dyaw <= p.yaw_tolerance and self._speed <= p.rest_speed
                    and not np.any(view.grasped)
                    and (self._ee_site_dist(view) > p.backoff).all())

    def evaluate(self, view: StepView, status: TeamStatus, limits: Limits) -> Evaluation:
        ev = super().evaluate(view, status, limits)
        # a success needs a clean episode: no drop, fall, slip or lost tracking now
        return dataclasses.replace(ev, success=ev.success and not ev.termination)


__all__ = ["PHASES", "Transport", "TransportParams"]
