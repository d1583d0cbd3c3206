"""The Gymnasium environment: a mode-and-axes command in, the team's estimated state out.

Orchestration only; each job lives in its module. One ``step``:

1. check the action (:class:`~coopmanip.errors.InvalidAction` names the bad field);
2. grip: close (attach within tolerance) or open each gripper;
3. mode: on a change, :func:`~coopmanip.controllers.coupling.capture` what it holds fixed; a
   mode whose grasps do not exist is refused for this step (the team holds still and
   ``info['mode_refused']`` says why), never an exception mid-episode;
4. estimate the team's state from the localiser (bases) and the arms' joint encoders (EEs);
5. coupling -> base twists and EE targets; formation feedback on followers (groups 5, 6);
6. mink IK -> arm joint targets; base drivers get their twists;
7. physics for one control period, low-level loops at the physics rate (arm servo, gait);
8. the task: observation, reward terms (summing to the reward), termination and its reason.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from coopmanip._gl import set_default_gl, window_problem
from coopmanip.controllers.arm_ik import ArmIK, IKConfig
from coopmanip.controllers.arm_servo import ArmServo, ServoConfig
from coopmanip.controllers.bases import check_drivable, make_driver
from coopmanip.controllers.coupling import (
    Captured,
    RateLimits,
    TeamState,
    _pose_of_unit,
    capture,
    couple,
)
from coopmanip.controllers.formation import FormationController, FormationGains
from coopmanip.controllers.grasp import GraspConfig, GraspManager
from coopmanip.controllers.modes import Mode, enumerate_modes
from coopmanip.envs.tasks import StepView, Task, make_task
from coopmanip.errors import (
    ConfigError,
    CoopManipError,
    InvalidAction,
    TrackingLost,
    UnknownNameError,
)
from coopmanip.localisation import TrackerConfig, make_localiser
from coopmanip.models.config import BASE_FIDELITIES, OBJECT_STARTS, SceneConfig, scene_preset
from coopmanip.models.scene import build_scene, reset_to_start, scene_layout

LOCALISATIONS = ("optitrack", "ground-truth")
#: half-size of the world the observation spaces cover [m]; positions are clipped to it
WORLD = 50.0
#: the largest rate a RateLimits field may ask for [m/s or rad/s]
MAX_RATE = 5.0


@dataclass(frozen=True)
class Limits:
    """Episode limits that end an episode, with the reason in ``info['termination']``.

    Attributes:
        drop_height: the object below this height [m] is dropped.
        stop_on_slip: a grasp slipping over its force limit ends the episode.

    A fall is not a field here: a legged base at ``gait`` fidelity has fallen when its trunk is
    below half its standing height or tilted over 45 degrees (the gait controller's own test,
    :meth:`~coopmanip.controllers.locomotion.LeggedController.is_fallen`); wheeled, planar and
    ``ideal`` bases cannot fall.
    """

    drop_height: float = 0.15
    stop_on_slip: bool = True


#: the keys of ``info``, the same at reset and at every step (empty or neutral when there is
#: nothing to report: ``mode_refused`` ``''`` unless a mode is refused, ``termination`` ``''``
#: while running; at reset no physics has run: ``internal_force`` 0, ``reward_terms``,
#: ``tracking_residual`` and ``formation_error`` empty, no ``ee_targets``)
INFO_KEYS = ("grasp_events", "notes", "mode_refused", "mode_label", "internal_force",
             "formation_error", "tracking_residual", "ee_targets", "tracking_status",
             "reward_terms", "is_success", "termination", "fidelity", "localisation")

#: an arm further than this from its IK target gets a note in ``info["notes"]`` saying why
UNREACHED_M = 0.01
UNREACHED_RAD = math.radians(5.0)


def _pose(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """4x4 pose from an estimate's position and quaternion (w x y z), without the checks of
    :func:`~coopmanip.controllers.coupling.pose_from_pos_quat` (a lost pose is NaN). A
    quaternion that is not unit (the estimates are) is normalised first."""
    w, x, y, z = quat.tolist()
    n = w * w + x * x + y * y + z * z
    if abs(n - 1.0) > 1e-14:
        s = 1.0 / math.sqrt(n)
        w, x, y, z = w * s, x * s, y * s, z * s
    return _pose_of_unit(pos.tolist(), w, x, y, z)


def _yaw_of(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def _advance(T: np.ndarray, twist: np.ndarray, h: float) -> np.ndarray:
    """Pose ``T`` moved for ``h`` [s] by a planar body twist (vx, vy, yaw rate), exactly (SE(2)
    exponential in the heading frame); roll and pitch are carried along."""
    vx, vy, w = (float(v) for v in twist)
    yaw = _yaw_of(T)
    th = w * h
    if abs(th) < 1e-9:
        dx, dy = vx * h, vy * h
    else:
        s, c = math.sin(th), math.cos(th)
        dx = (vx * s - vy * (1 - c)) / w
        dy = (vx * (1 - c) + vy * s) / w
    cy, sy = math.cos(yaw), math.sin(yaw)
    out = T.copy()
    out[0, 3] += cy * dx - sy * dy
    out[1, 3] += sy * dx + cy * dy
    cr, sr = math.cos(th), math.sin(th)
    rz = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    out[:3, :3] = rz @ T[:3, :3]
    return out


class CoopManipEnv(gym.Env):
    """A team of manipulators holding one object, driven by mode-and-axes commands.

    Args:
        scene: a preset name or a :class:`SceneConfig` (default ``'paper-real'``).
        base_fidelity: ``'gait'`` (default) or ``'ideal'``; overrides the scene's.
        localisation: ``'optitrack'`` (default), ``'ground-truth'``, a
            :class:`~coopmanip.localisation.TrackerConfig` or a dict of its fields. With
            ``'optitrack'`` (or a dict without ``volume``) the task's own capture volume is
            used if it has one (:attr:`Task.tracker_volume`: Carry's 8 m x 8 m hall); a
            ``TrackerConfig`` is used as given.
        start: ``'grasped'`` (default) or ``'free'``; overrides the scene's.
        control_hz: operator command rate [Hz] (default 20); must divide the physics rate.
        render_mode: ``None``, ``'rgb_array'`` or ``'human'`` (needs a window: without a
            display, or with ``MUJOCO_GL`` egl/osmesa, it raises :class:`ConfigError`, and
            ``metadata['render_modes']`` leaves it out).
        task: ``'teleop'`` (default), ``'carry'``, ``'reorient'`` or a :class:`Task`.
        task_params: the task's parameter dataclass (``CarryParams``, ``ReorientParams``).
        rate_limits, ik, servo, grasp, formation, limits: controller configs.
        max_episode_seconds: truncation time [s] (``None``: never truncates).
        width, height: render size [px].

    Raises:
        ConfigError: a bad option (the message names it and what is allowed), ``'human'``
            rendering without a window, or a bring-your-own mobile base, which has no driver
            (:func:`~coopmanip.controllers.bases.check_drivable`).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(
        self,
        scene: SceneConfig | str = "paper-real",
        base_fidelity: str | None = None,
        localisation: str | TrackerConfig = "optitrack",
        start: str | None = None,
        control_hz: float = 20.0,
        render_mode: str | None = None,
        task: str | Task = "teleop",
        task_params: object | None = None,
        rate_limits: RateLimits | None = None,
        ik: IKConfig | None = None,
        servo: ServoConfig | None = None,
        grasp: GraspConfig | None = None,
        formation: FormationGains | None = None,
        limits: Limits | None = None,
        max_episode_seconds: float | None = None,
        width: int = 640,
        height: int = 480,
    ) -> None:
        cfg = scene_preset(scene) if isinstance(scene, str) else scene
        if not isinstance(cfg, SceneConfig):
            raise ConfigError(f"scene must be a preset name or a SceneConfig, got {scene!r}")
        if base_fidelity is not None:
            if base_fidelity not in BASE_FIDELITIES:
                raise UnknownNameError("base_fidelity", base_fidelity, BASE_FIDELITIES)
            cfg = _replace(cfg, base_fidelity=base_fidelity)
        if start is not None:
            if start not in OBJECT_STARTS:
                raise UnknownNameError("start", start, OBJECT_STARTS)
            cfg = _replace(cfg, start=start)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise UnknownNameError("render_mode", render_mode, self.metadata["render_modes"])
        if render_mode == "human":
            # checked now: opening MuJoCo's viewer without a display kills the process (GLFW)
            why = window_problem()
            if why:
                raise ConfigError(f"render_mode='human' opens MuJoCo's viewer window, but {why}; "
                                  "use render_mode='rgb_array' (offscreen frames) or "
                                  "render_mode=None, or run where DISPLAY is set")
        check_drivable(cfg.robots)
        task_obj = make_task(task, task_params)
        # the task owns its tracking volume (Carry's hall): applied to 'optitrack' and to a
        # dict of TrackerConfig fields without a volume; a TrackerConfig is used as given
        volume = task_obj.tracker_volume
        if isinstance(localisation, dict):  # TrackerConfig fields, e.g. {"volume": ...}
            fields = dict(localisation)
            if volume is not None:
                fields.setdefault("volume", volume)
            try:
                localisation = TrackerConfig(**fields)
            except TypeError as exc:
                raise ConfigError(f"localisation dict must hold TrackerConfig fields: {exc}"
                                  ) from None
        if not isinstance(localisation, TrackerConfig) and localisation not in LOCALISATIONS:
            raise UnknownNameError("localisation", localisation, LOCALISATIONS)
        if localisation == "optitrack" and volume is not None:
            localisation = TrackerConfig(volume=volume)
        for opt, value, cls in (("rate_limits", rate_limits, RateLimits), ("ik", ik, IKConfig),
                                ("servo", servo, ServoConfig), ("grasp", grasp, GraspConfig),
                                ("formation", formation, FormationGains),
                                ("limits", limits, Limits)):
            if value is not None and not isinstance(value, cls):
                raise ConfigError(f"{opt} must be a {cls.__name__} or None, got {value!r}")
        if rate_limits is not None:
            for f in dataclasses.fields(RateLimits):
                v = getattr(rate_limits, f.name)
                if v > MAX_RATE:
                    raise ConfigError(f"rate_limits.{f.name} = {v!r} exceeds {MAX_RATE} (m/s or "
                                      "rad/s): no base or arm here moves that fast")
        if max_episode_seconds is not None and (
                isinstance(max_episode_seconds, bool)
                or not isinstance(max_episode_seconds, (int, float))
                or not (math.isfinite(max_episode_seconds) and max_episode_seconds > 0)):
            raise ConfigError(f"max_episode_seconds must be a positive number of seconds or "
                              f"None, got {max_episode_seconds!r}")
        physics_hz = 1.0 / cfg.timestep
        n_sub = physics_hz / float(control_hz) if control_hz > 0 else 0
        if not (control_hz > 0 and abs(n_sub - round(n_sub)) < 1e-6 and round(n_sub) >= 1):
            raise ConfigError(f"control_hz {control_hz!r} must divide the physics rate "
                              f"{physics_hz:g} Hz (e.g. 10, 20, 25, 50, 100)")
        self.cfg = cfg
        self.layout = scene_layout(cfg)
        self.model = build_scene(cfg)
        self.data = mujoco.MjData(self.model)
        self.n_sub = int(round(n_sub))
        self.control_dt = self.n_sub * cfg.timestep
        # the render modes that work on this machine: without a window, 'human' is left out
        # (so gymnasium's check_env, which tries every listed mode, stays offscreen)
        modes = [r for r in type(self).metadata["render_modes"]
                 if r != "human" or not window_problem()]
        self.metadata = dict(self.metadata, render_fps=int(round(control_hz)),
                             render_modes=modes)
        self.render_mode = render_mode
        self.modes: tuple[Mode, ...] = enumerate_modes(cfg)
        self.rate_limits = rate_limits or RateLimits()
        self.limits = limits or Limits()
        self.max_episode_seconds = max_episode_seconds
        self._names = tuple(r.name for r in self.layout.robots)
        n = len(self._names)
        self.ik = ArmIK(cfg, ik)
        self.servo = ArmServo(self.model, self.layout, servo)
        self.grasp = GraspManager(self.model, self.layout, grasp)
        self.drivers = [make_driver(self.model, rl, rc.base if rc.custom is None else None)
                        for rl, rc in zip(self.layout.robots, cfg.robots)]
        self._formation_gains = formation or FormationGains()
        self._formation: dict[str, FormationController] = {}
        self.localisation_kind = ("optitrack" if isinstance(localisation, TrackerConfig)
                                  else localisation)
        self._tracked = [rl.base_body for rl in self.layout.robots] + [self.layout.object_body]
        self.localiser = make_localiser(localisation, self.model, self._tracked, 0)
        self.task = task_obj
        self._arm_qadr = {rl.name: np.array([self.model.joint(j).qposadr[0]
                                             for j in rl.arm_joints]) for rl in self.layout.robots}
        self._object_id = self.model.body(self.layout.object_body).id
        self._arm_ranges = {
            rl.name: ([float(self.model.joint(j).range[0]) for j in rl.arm_joints],
                      [float(self.model.joint(j).range[1]) for j in rl.arm_joints],
                      [j.rsplit("/", 1)[-1] for j in rl.arm_joints])
            for rl in self.layout.robots}
        self._ee_sites = [self.model.site(rl.ee_site).id for rl in self.layout.robots]

        T = len(self.modes)
        self.action_space = gym.spaces.Dict({
            "mode": gym.spaces.Discrete(T),
            "axes": gym.spaces.Box(-1.0, 1.0, (6,), np.float32),
            "grip": gym.spaces.MultiBinary(n),
        })
        pose_lo = np.tile([-WORLD, -WORLD, -math.pi], (n, 1))
        obs = {
            "base_pose": gym.spaces.Box(pose_lo, -pose_lo, (n, 3), np.float64),
            "ee_pos": gym.spaces.Box(-WORLD, WORLD, (n, 3), np.float64),
            "ee_quat": gym.spaces.Box(-1.0, 1.0, (n, 4), np.float64),
            "object_pos": gym.spaces.Box(-WORLD, WORLD, (3,), np.float64),
            "object_quat": gym.spaces.Box(-1.0, 1.0, (4,), np.float64),
            "grasped": gym.spaces.MultiBinary(n),
            "mode": gym.spaces.Discrete(T),
        }
        obs.update(self.task.observation_space())
        self.observation_space = gym.spaces.Dict(obs)
        self._renderer: mujoco.Renderer | None = None
        self._viewer: Any = None
        self._width, self._height = int(width), int(height)
        self._mode_id = 0
        self._captured: Captured | None = None
        self._reset_done = False
        self._est_key: tuple | None = None
        self._est_val: Any = None

    # ------------------------------------------------------------------ helpers

    @property
    def mode(self) -> Mode:
        return self.modes[self._mode_id]

    def _estimate(self) -> tuple[TeamState, dict[str, np.ndarray], str]:
        """The team's estimated state, the estimates of base poses, and the worst status.

        The estimate made at the end of a step is reused at the start of the next one while the
        simulation has not moved (same time, joint state and grasps); reset() clears it."""
        d = self.data
        key = (d.time, d.qpos.tobytes(), d.eq_active.tobytes())
        if key == self._est_key:
            return self._est_val
        out = self._estimate_now()
        self._est_key, self._est_val = key, out
        return out

    def _estimate_now(self) -> tuple[TeamState, dict[str, np.ndarray], str]:
        bases: dict[str, np.ndarray] = {}
        worst = "tracked"
        rank = {"tracked": 0, "bridged": 1, "lost": 2}
        for rl in self.layout.robots:
            est = self.localiser.estimate(rl.base_body)
            bases[rl.name] = _pose(est.pos, est.quat)
            if rank[est.status] > rank[worst]:
                worst = est.status
        q = self.data.qpos
        arm_q = {n: q[a] for n, a in self._arm_qadr.items()}
        ees = self.ik.forward(bases, arm_q)
        obj = self.localiser.estimate(self.layout.object_body)
        grasped = self.grasp.grasped(self.data)
        # the poses come from our own estimator and kinematics: no need for the checks that
        # TeamState applies to user input
        state = TeamState._unchecked(bases, ees, _pose(obj.pos, obj.quat),
                                     frozenset(n for n, g in zip(self._names, grasped) if g))
        return state, bases, worst

    def _unreached_note(self, name: str, err: float, rot: float, q: np.ndarray) -> str:
        """Why an arm does not reach its target: the joints at their limits, if any."""
        lo, hi, joints = self._arm_ranges[name]
        pinned = [j for j, v, a, b in zip(joints, np.asarray(q).tolist(), lo, hi)
                  if v <= a + 0.01 or v >= b - 0.01]
        why = (f"joints at their limits: {', '.join(pinned)}" if pinned
               else "out of its reach or held back by a collision limit")
        return (f"{name}: EE target not reached by {100 * err:.1f} cm / {math.degrees(rot):.0f} "
                f"deg ({why}); the arm holds the closest pose it can")

    def _view(self, state: TeamState, internal: float) -> StepView:
        T_o = state.object_pose
        assert T_o is not None
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, T_o[:3, :3].ravel())
        planar = np.array([[T[0, 3], T[1, 3], _yaw_of(T)] for T in state.base_poses.values()])
        return StepView(
            object_pos=T_o[:3, 3].copy(), object_quat=q, object_yaw=_yaw_of(T_o),
            object_start_pos=self._object_start[0], object_start_quat=self._object_start[1],
            base_planar=planar, base_start_planar=self._base_start, internal_force=internal,
            grasped=self.grasp.grasped(self.data), dt=self.control_dt)

    def _obs(self, state: TeamState, view: StepView) -> dict[str, np.ndarray]:
        n = len(self._names)
        ee_pos = np.zeros((n, 3))
        ee_quat = np.zeros((n, 4))
        for i, name in enumerate(self._names):
            T = state.ee_poses[name]
            ee_pos[i] = T[:3, 3]
            mujoco.mju_mat2Quat(ee_quat[i], T[:3, :3].ravel())
        base = view.base_planar.copy()
        base[:, :2] = np.clip(base[:, :2], -WORLD, WORLD)
        obs = {
            "base_pose": base,
            "ee_pos": np.clip(ee_pos, -WORLD, WORLD),
            "ee_quat": ee_quat,
            "object_pos": np.clip(view.object_pos, -WORLD, WORLD),
            "object_quat": view.object_quat.copy(),
            "grasped": self.grasp.grasped(self.data).astype(np.int8),
            "mode": np.int64(self._mode_id),
        }
        obs.update(self.task.observe(view))
        return obs

    def _check_action(self, action: Any) -> tuple[int, np.ndarray, np.ndarray]:
        if not isinstance(action, dict):
            raise InvalidAction(f"action must be a dict with keys 'mode', 'axes', 'grip', got "
                                f"{type(action).__name__}")
        missing = [k for k in ("mode", "axes", "grip") if k not in action]
        extra = [k for k in action if k not in ("mode", "axes", "grip")]
        if missing or extra:
            raise InvalidAction(f"action keys must be 'mode', 'axes', 'grip'; missing {missing}, "
                                f"unexpected {extra}")
        mode = action["mode"]
        try:
            mode_i = int(mode)
            integral = np.ndim(mode) == 0 and not isinstance(mode, bool) and mode_i == mode
        except (TypeError, ValueError, OverflowError):
            raise InvalidAction(f"action['mode'] must be an integer id in 0..{len(self.modes) - 1}"
                                f", got {mode!r}") from None
        if not integral or not 0 <= mode_i < len(self.modes):
            raise InvalidAction(f"action['mode'] = {mode!r} is out of range; valid ids: 0.."
                                f"{len(self.modes) - 1} (see coopmanip.enumerate_modes)")
        try:
            raw = np.asarray(action["axes"])
            if raw.dtype.kind not in "biuf":
                raise TypeError(raw.dtype)
            axes = raw.astype(float)
        except (TypeError, ValueError):
            raise InvalidAction(f"action['axes'] must be 6 real numbers (x, y, z, roll, pitch, "
                                f"yaw) in [-1, 1], got {action['axes']!r}") from None
        if axes.shape != (6,):
            raise InvalidAction(f"action['axes'] must have shape (6,) (x, y, z, roll, pitch, "
                                f"yaw), got {axes.shape}")
        # six floats: plain Python checks cost less than numpy calls here
        vals = axes.tolist()
        if not all(math.isfinite(v) for v in vals):
            raise InvalidAction(f"action['axes'] must be finite, got {vals}")
        if max(vals) > 1.0 + 1e-6 or min(vals) < -1.0 - 1e-6:
            raise InvalidAction(f"action['axes'] must lie in [-1, 1], got {vals}")
        try:
            grip = np.asarray(action["grip"])
            if grip.dtype.kind not in "biuf":
                raise TypeError(grip.dtype)
        except (TypeError, ValueError):
            raise InvalidAction(f"action['grip'] must be 0/1 per arm, got {action['grip']!r}"
                                ) from None
        n = len(self._names)
        if grip.shape != (n,):
            raise InvalidAction(f"action['grip'] must have shape ({n},) (one per arm: "
                                f"{', '.join(self._names)}), got {grip.shape}")
        gl = grip.tolist()
        if not all(g == 0 or g == 1 for g in gl):
            raise InvalidAction(f"action['grip'] must hold 0 (open) or 1 (close), got {gl}")
        np.minimum(axes, 1.0, out=axes)
        np.maximum(axes, -1.0, out=axes)
        return mode_i, axes, np.array(gl, dtype=np.int8)

    # ------------------------------------------------------------------ gym API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        m, d = self.model, self.data
        self._est_key = None
        reset_to_start(m, d)
        self.grasp.reset(d)
        self._randomise(options)
        mujoco.mj_forward(m, d)
        tracker_seed = int(self.np_random.integers(0, 2**31 - 1))
        self.localiser.reset(d, tracker_seed)
        for body in self._tracked:
            est = self.localiser.estimate(body)
            if est.status == "lost":  # never measured: there is no pose to start from
                vol = getattr(getattr(self.localiser, "config", None), "volume", None)
                raise TrackingLost(
                    f"{body!r} is not seen by the tracker at reset ({est.reason or 'unseen'}); "
                    f"start it inside the capture volume {vol} (TrackerConfig.volume) and "
                    "outside any dropout at t = 0")
        for drv in self.drivers:
            drv.reset(d)
        self.servo.reset(d)
        self.ik.sync(m, d)
        holding = dict(zip(self._names, self.grasp.grasped(d).tolist()))
        self.ik.set_holding(holding)
        self.servo.set_holding(holding)
        mode = options.get("mode", 0)
        if not (isinstance(mode, (int, np.integer)) and 0 <= int(mode) < len(self.modes)):
            raise ConfigError(f"options['mode'] must be a mode id in 0..{len(self.modes) - 1}")
        self._mode_id = int(mode)
        self._captured = None
        self._formation = {}
        self._grip = self.grasp.grasped(d).astype(np.int8)
        state, bases, worst = self._estimate()
        self.ik.set_bases(bases, state.object_pose)
        obj = state.object_pose
        assert obj is not None
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, obj[:3, :3].ravel())
        self._object_start = (obj[:3, 3].copy(), q)
        self._base_start = np.array([[T[0, 3], T[1, 3], _yaw_of(T)]
                                     for T in state.base_poses.values()])
        view = self._view(state, 0.0)
        self.task.reset(view, self.np_random, options)
        self._steps = 0
        self._reset_done = True
        # every key of a step's info (INFO_KEYS), with nothing to report yet
        info = {"grasp_events": [], "notes": [], "mode_refused": "",
                "mode_label": self.mode.label, "internal_force": 0.0, "formation_error": {},
                "tracking_residual": {}, "ee_targets": dict.fromkeys(self._names),
                "tracking_status": worst, "reward_terms": {},
                "is_success": bool(self.task.success(view)), "termination": "",
                "fidelity": self.cfg.base_fidelity, "localisation": self.localisation_kind}
        return self._obs(state, view), info

    def _randomise(self, options: dict) -> None:
        """Optional start randomisation: ``options['base_jitter']`` = (dx_dy [m], dyaw [rad])
        moves each mobile base's start pose uniformly within +-those bounds (free start only,
        where nothing is held)."""
        jitter = options.get("base_jitter")
        if jitter is None:
            return
        try:
            dxy, dyaw = (float(v) for v in jitter)
        except (TypeError, ValueError):
            raise ConfigError("options['base_jitter'] must be (dxy [m], dyaw [rad])") from None
        if not (0 <= dxy <= 0.5 and 0 <= dyaw <= 0.5):
            raise ConfigError("options['base_jitter'] bounds must be in [0, 0.5]")
        if self.cfg.start != "free":
            raise ConfigError("options['base_jitter'] needs start='free' (a held object would "
                              "tear the grasps)")
        m, d = self.model, self.data
        for rl in self.layout.robots:
            if not rl.mobile:
                continue
            ex, ey, eyaw = self.np_random.uniform(-1, 1, 3) * np.array([dxy, dxy, dyaw])
            if rl.planar:
                for j, e in zip(rl.base_joints, (ex, ey, eyaw)):
                    d.qpos[m.joint(j).qposadr[0]] += e
            else:
                jid = int(m.body(rl.base_body).jntadr[0])
                qa = int(m.jnt_qposadr[jid])
                d.qpos[qa] += ex
                d.qpos[qa + 1] += ey
                q = d.qpos[qa + 3:qa + 7].copy()
                dq = np.array([math.cos(eyaw / 2), 0.0, 0.0, math.sin(eyaw / 2)])
                out = np.zeros(4)
                mujoco.mju_mulQuat(out, dq, q)
                d.qpos[qa + 3:qa + 7] = out

    def step(self, action: dict):
        if not self._reset_done:
            raise CoopManipError("call reset() before step()")
        mode_i, axes, grip = self._check_action(action)
        m, d = self.model, self.data
        info: dict[str, Any] = {"grasp_events": [], "notes": [], "mode_refused": ""}
        # 2. grip
        for i, name in enumerate(self._names):
            if grip[i] and not self._grip[i]:
                ev = self.grasp.close(d, name)
                info["grasp_events"].append(ev)
            elif not grip[i] and self._grip[i]:
                ev = self.grasp.open(d, name)
                if ev is not None:
                    info["grasp_events"].append(ev)
            elif grip[i] and self.grasp.held_site(d, name) is None:
                # keep trying while the operator holds the button: attach once within reach
                ev = self.grasp.close(d, name)
                if ev.kind == "attached":
                    info["grasp_events"].append(ev)
        self._grip = grip.copy()
        state, bases, worst = self._estimate()
        # 3. mode
        if mode_i != self._mode_id or self._captured is None \
                or self._captured.grasping != state.grasping:
            self._mode_id = mode_i
            self._captured = None
            self._formation = {}
            self.ik.sync(m, d)
        mode = self.mode
        refused = ""
        if self._captured is None:
            try:
                self._captured = capture(mode, state)
            except CoopManipError as exc:
                refused = str(exc)
        # 5. coupling and formation
        twists = {n: np.zeros(3) for n in self._names}
        targets: dict[str, np.ndarray | None] = dict.fromkeys(self._names)
        formation_err: dict[str, tuple[float, float]] = {}
        lost = worst == "lost"
        if lost:
            refused = refused or "tracking lost: the bases are stopped"
        if not refused and self._captured is not None:
            out = couple(mode, axes, self.control_dt, state, self._captured, self.rate_limits)
            self._captured = out.captured
            twists = {n: np.asarray(v, dtype=float).copy() for n, v in out.base_twists.items()}
            targets = dict(out.ee_targets)
            for f, desired in out.follower_targets.items():
                ctrl = self._formation.get(f)
                if ctrl is None:
                    holonomic = self.layout.robot(f).kind != "skid_steer"
                    gains = self._formation_gains
                    if not holonomic:
                        gains = _replace(gains, holonomic=False)
                    ctrl = self._formation[f] = FormationController(gains)
                T_f = state.base_poses[f]
                est = self.localiser.estimate(self.layout.robot(f).base_body)
                res = ctrl.track(np.asarray(desired, dtype=float),
                                 np.array([T_f[0, 3], T_f[1, 3], _yaw_of(T_f)]), twists[f],
                                 self.control_dt, est.status)
                twists[f] = res.twist
                formation_err[f] = (res.pos_error_m, res.yaw_error_rad)
        info["mode_refused"] = refused
        # 6. IK and drivers
        holding = dict(zip(self._names, self.grasp.grasped(d).tolist()))
        self.ik.set_holding(holding)
        self.servo.set_holding(holding)
        # plan the arms for where the bases will be at the end of this control period (and
        # make up the tracker's latency): joint targets held over a period in which the base
        # moves would drag the EEs along with it and load the grasps
        planned = {}
        for n in self._names:
            tw = twists[n]
            if not np.any(tw):
                planned[n] = bases[n]
                continue
            est = self.localiser.estimate(self.layout.robot(n).base_body)
            # a tracked pose is the measurement of age_s ago; a bridged one is predicted to now
            age = est.age_s if est.status == "tracked" else 0.0
            planned[n] = _advance(bases[n], tw, self.control_dt + min(age, 0.1))
        self.ik.set_bases(planned, state.object_pose)
        ik_res = self.ik.solve(targets, self.control_dt)
        self.servo.set_targets(ik_res.q, self.control_dt)
        for n, err in ik_res.pos_error.items():
            rot = ik_res.rot_error.get(n, 0.0)
            if err > UNREACHED_M or rot > UNREACHED_RAD:
                info["notes"].append(self._unreached_note(n, err, rot, ik_res.q[n]))
        for drv in self.drivers:
            drv.set_twist(twists[drv.robot])
            if drv.note:
                info["notes"].append(drv.note)
            if drv.fidelity != "fixed":
                # dead reckoning on the commanded twist bridges a tracking loss: a walking
                # trunk sways, and a twist fitted to its last samples would extrapolate the sway
                vx, vy, wz = drv.twist.tolist()
                self.localiser.set_odometry(self.layout.robot(drv.robot).base_body,
                                            np.array([vx, vy, 0.0, 0.0, 0.0, wz]))
        # 7. physics
        slip_events = []
        internal_max = 0.0
        for k in range(self.n_sub):
            self.servo.apply(d, m.opt.timestep)
            for drv in self.drivers:
                drv.apply(d)
            mujoco.mj_step(m, d)
            self.localiser.update(d)
            if k % 5 == 4 or k == self.n_sub - 1:
                w = self.grasp.wrenches(d)
                internal_max = max(internal_max, self.grasp.internal_force(w))
                slip_events += self.grasp.check_slip(d, w, 5 * m.opt.timestep)
        info["grasp_events"] += slip_events
        self._steps += 1
        # 8. task
        state, _, worst = self._estimate()
        view = self._view(state, internal_max)
        terms = self.task.reward_terms(view)
        reward = float(sum(terms.values()))
        termination = ""
        fallen = [drv.robot for drv in self.drivers if drv.is_fallen(d)]
        if fallen:
            termination = f"fall: {', '.join(fallen)} fell"
        elif d.xpos[self._object_id][2] < self.limits.drop_height:
            termination = (f"drop: the object fell to {d.xpos[self._object_id][2]:.2f} m "
                           f"(below {self.limits.drop_height} m)")
        elif worst == "lost" and any(drv.fidelity != "fixed" for drv in self.drivers):
            termination = "tracking lost: a base was unseen longer than max_loss_s; bases stopped"
        elif slip_events and self.limits.stop_on_slip:
            termination = "force limit: " + slip_events[0].reason
        elif not np.all(np.isfinite(d.qpos)):
            termination = "physics diverged (non-finite state)"
        success = self.task.success(view)
        terminated = bool(termination) or (success and self.task.name != "teleop")
        truncated = (self.max_episode_seconds is not None
                     and self._steps * self.control_dt >= self.max_episode_seconds - 1e-9
                     and not terminated)
        info.update({
            "mode_label": mode.label,
            "internal_force": internal_max,
            "formation_error": formation_err,
            "tracking_residual": dict(ik_res.pos_error),
            "ee_targets": {n: (None if T is None else np.asarray(T)[:3, 3].copy())
                           for n, T in targets.items()},
            "tracking_status": worst,
            "reward_terms": terms,
            "is_success": bool(success),
            "termination": termination,
            "fidelity": self.cfg.base_fidelity,
            "localisation": self.localisation_kind,
        })
        obs = self._obs(state, view)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, bool(truncated), info

    # ------------------------------------------------------------------ render

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to make()")
            return None
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                set_default_gl()
                from coopmanip.render import offscreen_renderer

                self._renderer = offscreen_renderer(self.model, self._height, self._width)
            self._renderer.update_scene(self.data, camera=self.layout.camera)
            return self._renderer.render()
        if self._viewer is None:
            from mujoco import viewer as mj_viewer

            self._viewer = mj_viewer.launch_passive(self.model, self.data)
        self._viewer.sync()
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def _replace(obj, **changes):
    import dataclasses

    return dataclasses.replace(obj, **changes)
