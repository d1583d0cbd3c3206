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
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from coopmanip._gl import set_default_gl, window_problem
from coopmanip.controllers.arm_ik import IKConfig
from coopmanip.controllers.arm_servo import ServoConfig
from coopmanip.controllers.bases import check_drivable
from coopmanip.controllers.coupling import RateLimits, TeamState
from coopmanip.controllers.estimation import EstimatorConfig, check_estimator
from coopmanip.controllers.formation import FormationGains
from coopmanip.controllers.grasp import GraspConfig, check_grasp
from coopmanip.controllers.modes import Mode, enumerate_modes
from coopmanip.controllers.team import (
    UNREACHED_M,
    UNREACHED_RAD,
    ControlStep,
    TeamController,
    TeamStatus,
)
from coopmanip.envs.tasks import Evaluation, Limits, StepView, Task, make_task
from coopmanip.errors import (
    ConfigError,
    CoopManipError,
    InvalidAction,
    TrackingLost,
    UnknownNameError,
)
from coopmanip.geometry import yaw_of_mat
from coopmanip.localisation import TrackerConfig, make_localiser
from coopmanip.markers import MarkerConfig
from coopmanip.models.config import (
    BASE_FIDELITIES,
    OBJECT_STARTS,
    TERRAINS,
    SceneConfig,
    TerrainConfig,
    scene_preset,
)
from coopmanip.models.scene import TRACK_CAMERA, compile_scene, reset_to_start, wrist_camera

__all__ = ["CoopManipEnv", "INFO_KEYS", "Limits", "LOCALISATIONS", "UNREACHED_M",
           "UNREACHED_RAD"]

LOCALISATIONS = ("optitrack", "ground-truth", "optitrack-markers")
#: half-size of the world the observation spaces cover [m]; positions are clipped to it
WORLD = 50.0
#: the largest rate a RateLimits field may ask for [m/s or rad/s]
MAX_RATE = 5.0


#: the keys of ``info``, the same at reset and at every step (empty or neutral when there is
#: nothing to report: ``mode_refused`` ``''`` unless a mode is refused, ``termination`` ``''``
#: while running; at reset no physics has run: ``internal_force`` 0, ``reward_terms``,
#: ``tracking_residual`` and ``formation_error`` empty, no ``ee_targets``)
INFO_KEYS = ("grasp_events", "notes", "mode_refused", "mode_label", "internal_force",
             "formation_error", "tracking_residual", "ee_targets", "tracking_status",
             "reward_terms", "is_success", "termination", "fidelity", "localisation",
             "estimator", "grasp", "in_hand_motion")
#: a task adds its own keys after these (:attr:`~coopmanip.envs.tasks.Task.info_keys`, e.g.
#: Transport's ``phase``), present at reset and at every step as well

#: how many times a base jitter is drawn again when it puts a robot into the object
JITTER_TRIES = 20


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
        estimator: how a legged base's gait knows its trunk: ``'kalman'`` (default; a
            Kalman filter on the robot's simulated IMU, encoders and the tracker's pose,
            :mod:`coopmanip.controllers.estimation`), ``'ground-truth'`` (the trunk's free
            joint, labelled ideal) or an :class:`~coopmanip.controllers.estimation.
            EstimatorConfig`; :attr:`estimator` names the one in use.
        start: ``'grasped'`` (default) or ``'free'``; overrides the scene's.
        control_hz: operator command rate [Hz] (default 20); must divide the physics rate.
        render_mode: ``None``, ``'rgb_array'`` or ``'human'`` (needs a window: without a
            display, or with ``MUJOCO_GL`` egl/osmesa, it raises :class:`ConfigError`, and
            ``metadata['render_modes']`` leaves it out).
        task: ``'teleop'`` (default), ``'carry'``, ``'reorient'`` or a :class:`Task`.
        task_params: the task's parameter dataclass (``CarryParams``, ``ReorientParams``).
        grasp: ``'weld'`` (default: each hand welded to the object while it holds),
            ``'contact'`` (the finger pads hold it by contact friction alone, so it can slide,
            turn in the hand and drop by physics) or a
            :class:`~coopmanip.controllers.grasp.GraspConfig`; :attr:`grasp_kind` names it.
        rate_limits, ik, servo, formation, limits: controller configs.
        max_episode_seconds: truncation time [s] (``None``: never truncates).
        width, height: render size [px].
        render_camera: the camera ``render()`` shows in ``rgb_array`` mode (default
            ``'team_track'``, which follows the team; ``'team'`` stays where it is).
        obs_mode: ``'state'`` (default), ``'rgb'`` (also an image from each camera of
            ``obs_cameras``: ``rgb_<camera>``, (H, W, 3) uint8) or ``'rgbd'`` (and its depth:
            ``depth_<camera>``, (H, W, 1) float32 [m]), rendered offscreen on the CPU
            (camera names with ``/`` as ``_``).
        obs_cameras: the cameras of the images (default: every robot's wrist camera,
            ``'<robot>/wrist'``, and ``'team_track'``).
        obs_width, obs_height: the images' size [px] (default 128 x 96).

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
        estimator: str | EstimatorConfig = "kalman",
        terrain: str | TerrainConfig | None = None,
        start: str | None = None,
        control_hz: float = 20.0,
        render_mode: str | None = None,
        task: str | Task = "teleop",
        task_params: object | None = None,
        rate_limits: RateLimits | None = None,
        ik: IKConfig | None = None,
        servo: ServoConfig | None = None,
        grasp: str | GraspConfig | None = None,
        formation: FormationGains | None = None,
        limits: Limits | None = None,
        max_episode_seconds: float | None = None,
        width: int = 640,
        height: int = 480,
        render_camera: str = TRACK_CAMERA,
        obs_mode: str = "state",
        obs_cameras: tuple[str, ...] | list[str] | None = None,
        obs_width: int = 128,
        obs_height: int = 96,
    ) -> None:
        task_obj = make_task(task, task_params)
        #: the trunk estimator of the legged bases at gait fidelity: 'kalman' or 'ground-truth'
        self.estimator, estimator_cfg = check_estimator(estimator)
        grasp = check_grasp(grasp)
        #: how the hands hold the object: 'weld' or 'contact'
        self.grasp_kind = grasp.kind
        cfg, localisation, n_sub = self._check_options(
            scene, base_fidelity, terrain, start, render_mode, task_obj, localisation, control_hz,
            {"rate_limits": rate_limits, "ik": ik, "servo": servo, "grasp": grasp,
             "formation": formation, "limits": limits}, max_episode_seconds)
        self.scene = compile_scene(cfg)
        self.cfg = cfg
        self.layout = self.scene.layout
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.n_sub = int(round(n_sub))
        self.control_dt = self.n_sub * cfg.timestep
        # the render modes this process can use: without a window, 'human' is left out
        # (so gymnasium's check_env, which tries every listed mode, stays offscreen)
        modes = [r for r in type(self).metadata["render_modes"]
                 if r != "human" or not window_problem()]
        self.metadata = dict(self.metadata, render_fps=int(round(control_hz)),
                             render_modes=modes)
        self.render_mode = render_mode
        self.modes: tuple[Mode, ...] = enumerate_modes(cfg)
        self.limits = limits or Limits()
        self.max_episode_seconds = max_episode_seconds
        self._names = tuple(r.name for r in self.layout.robots)
        n = len(self._names)
        self.localisation_kind = ("optitrack-markers" if isinstance(localisation, MarkerConfig)
                                  else "optitrack" if isinstance(localisation, TrackerConfig)
                                  else localisation)
        self._tracked = [rl.base_body for rl in self.layout.robots] + [self.layout.object_body]
        hands = [self.model.body(int(self.model.site_bodyid[self.model.site(r.ee_site).id])
                                 ).name for r in self.layout.robots]
        localiser = make_localiser(localisation, self.model, self._tracked, 0, hands=hands)
        self.team = TeamController(self.scene, localiser, self.modes, self.control_dt,
                                   rate_limits=rate_limits, ik=ik, servo=servo, grasp=grasp,
                                   formation=formation,
                                   estimator=estimator_cfg or "ground-truth")
        volume = getattr(getattr(localiser, "config", None), "volume", None)
        if volume is not None and self.limits.fence_margin is not None:
            self.team.fence = (volume, float(self.limits.fence_margin))
        self.task = task_obj
        self.task.bind(self.scene)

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
        self.obs_mode, self.obs_cameras, self._obs_size = self._check_camera_options(
            obs_mode, obs_cameras, obs_width, obs_height, render_camera)
        h, w = self._obs_size
        for cam in self.obs_cameras:
            key = cam.replace("/", "_")
            obs[f"rgb_{key}"] = gym.spaces.Box(0, 255, (h, w, 3), np.uint8)
            if self.obs_mode == "rgbd":
                obs[f"depth_{key}"] = gym.spaces.Box(0.0, np.inf, (h, w, 1), np.float32)
        self.observation_space = gym.spaces.Dict(obs)
        self.render_camera = render_camera
        self._renderer: mujoco.Renderer | None = None
        self._cam_renderer: mujoco.Renderer | None = None
        self._viewer: Any = None
        self._width, self._height = int(width), int(height)
        self._reset_done = False

    def _check_camera_options(self, obs_mode: str, cams: Any, width: Any, height: Any,
                              render_camera: str) -> tuple[str, tuple[str, ...],
                                                           tuple[int, int]]:
        from coopmanip.validate import check_int

        modes = ("state", "rgb", "rgbd")
        if obs_mode not in modes:
            raise UnknownNameError("obs_mode", obs_mode, modes)
        names = [self.model.camera(i).name for i in range(self.model.ncam)]
        for cam in (render_camera, *(cams or ())):
            if cam not in names:
                raise UnknownNameError("camera", cam, names)
        w = check_int("CoopManipEnv", "obs_width", width, 8, 2048)
        h = check_int("CoopManipEnv", "obs_height", height, 8, 2048)
        if obs_mode == "state":
            return obs_mode, (), (h, w)
        if cams is None:
            cams = [wrist_camera(r.name) for r in self.layout.robots] + [TRACK_CAMERA]
        cams = tuple(cams)
        if not cams or len(set(cams)) < len(cams):
            raise ConfigError(f"obs_cameras must name one or more cameras, each once; got "
                              f"{list(cams)} (cameras: {', '.join(names)})")
        return obs_mode, cams, (h, w)

    def _images(self) -> dict[str, np.ndarray]:
        """The camera observations of the scene as it is now."""
        r = self._cam_renderer
        if r is None:
            set_default_gl()
            from coopmanip.render import offscreen_renderer

            h, w = self._obs_size
            r = self._cam_renderer = offscreen_renderer(self.model, h, w)
        out: dict[str, np.ndarray] = {}
        for cam in self.obs_cameras:
            key = cam.replace("/", "_")
            r.update_scene(self.data, camera=cam)
            out[f"rgb_{key}"] = r.render().copy()
            if self.obs_mode == "rgbd":
                r.enable_depth_rendering()
                depth = r.render()
                r.disable_depth_rendering()
                out[f"depth_{key}"] = np.asarray(depth, np.float32)[..., None].copy()
        return out

    def _check_options(self, scene: SceneConfig | str, base_fidelity: str | None,
                       terrain: str | TerrainConfig | None,
                       start: str | None, render_mode: str | None, task_obj: Task,
                       localisation: Any, control_hz: float, configs: dict[str, Any],
                       max_episode_seconds: float | None) -> tuple[SceneConfig, Any, float]:
        """Check every constructor option before anything is built; returns the resolved scene
        config, the localisation (a name or a :class:`TrackerConfig`, with the task's tracking
        volume) and the physics steps per control step."""
        cfg = scene_preset(scene) if isinstance(scene, str) else scene
        if not isinstance(cfg, SceneConfig):
            raise ConfigError(f"scene must be a preset name or a SceneConfig, got {scene!r}")
        if base_fidelity is not None:
            if base_fidelity not in BASE_FIDELITIES:
                raise UnknownNameError("base_fidelity", base_fidelity, BASE_FIDELITIES)
            cfg = _replace(cfg, base_fidelity=base_fidelity)
        if terrain is not None:
            if isinstance(terrain, str):
                terrain = TerrainConfig(kind=terrain)  # refuses an unknown kind, naming them
            if not isinstance(terrain, TerrainConfig):
                raise ConfigError(f"terrain must be one of {', '.join(TERRAINS)} or a "
                                  f"TerrainConfig, got {terrain!r}")
            cfg = _replace(cfg, terrain=terrain)
        if start is not None:
            if start not in OBJECT_STARTS:
                raise UnknownNameError("start", start, OBJECT_STARTS)
            cfg = _replace(cfg, start=start)
        if render_mode is not None and render_mode not in type(self).metadata["render_modes"]:
            raise UnknownNameError("render_mode", render_mode, type(self).metadata["render_modes"])
        if render_mode == "human":
            # checked now: opening MuJoCo's viewer without a display kills the process (GLFW)
            why = window_problem()
            if why:
                raise ConfigError(f"render_mode='human' opens MuJoCo's viewer window, but {why}; "
                                  "use render_mode='rgb_array' (offscreen frames) or "
                                  "render_mode=None, or run where DISPLAY is set")
        # a task may need more of the scene than a preset has (Transport: a free start, a
        # heavier object, a goal stand); the other tasks keep the scene as it is
        cfg = task_obj.configure_scene(cfg, start)
        if not isinstance(cfg, SceneConfig):
            raise ConfigError(f"{type(task_obj).__name__}.configure_scene must return a "
                              f"SceneConfig, got {cfg!r}")
        check_drivable(cfg.robots)
        if cfg.terrain.kind != "flat":
            planar = [r.name for r in cfg.robots if r.kind == "omni"
                      or (r.kind == "legged" and cfg.base_fidelity == "ideal")]
            if planar:
                raise ConfigError(
                    f"terrain={cfg.terrain.kind!r} needs bases that stand on the ground, but "
                    f"{', '.join(planar)} move on planar joints at a fixed height (an omni "
                    "base, or a legged base at base_fidelity='ideal'); allowed: legged bases "
                    "at 'gait', skid-steer and fixed bases, or terrain='flat'")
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
        if not isinstance(localisation, (TrackerConfig, MarkerConfig)) \
                and localisation not in LOCALISATIONS:
            raise UnknownNameError("localisation", localisation, LOCALISATIONS)
        if localisation == "optitrack" and volume is not None:
            localisation = TrackerConfig(volume=volume)
        for opt, cls in (("rate_limits", RateLimits), ("ik", IKConfig), ("servo", ServoConfig),
                         ("grasp", GraspConfig), ("formation", FormationGains),
                         ("limits", Limits)):
            value = configs[opt]
            if value is not None and not isinstance(value, cls):
                raise ConfigError(f"{opt} must be a {cls.__name__} or None, got {value!r}")
        rate_limits = configs["rate_limits"]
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
        return cfg, localisation, n_sub

    # ------------------------------------------------------------------ helpers

    # the team's parts, for users and tests that look inside
    @property
    def n_robots(self) -> int:
        """How many robots (arms) the team has: the length of ``grip`` and of the per-robot
        observation rows."""
        return len(self._names)

    @property
    def mode(self) -> Mode:
        """The mode in force."""
        return self.team.mode

    @property
    def localiser(self) -> Any:
        return self.team.localiser

    @property
    def ik(self) -> Any:
        return self.team.ik

    @property
    def servo(self) -> Any:
        return self.team.servo

    @property
    def grasp(self) -> Any:
        return self.team.grasp

    @property
    def drivers(self) -> list:
        return self.team.drivers

    @property
    def rate_limits(self) -> RateLimits:
        return self.team.rate_limits

    def _view(self, state: TeamState, internal: float) -> StepView:
        T_o = state.object_pose
        assert T_o is not None
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, T_o[:3, :3].ravel())
        planar = np.array([[T[0, 3], T[1, 3], yaw_of_mat(T)] for T in state.base_poses.values()])
        return StepView(
            object_pos=T_o[:3, 3].copy(), object_quat=q, object_yaw=yaw_of_mat(T_o),
            object_start_pos=self._object_start[0], object_start_quat=self._object_start[1],
            base_planar=planar, base_start_planar=self._base_start, internal_force=internal,
            grasped=self.grasp.grasped(self.data), dt=self.control_dt,
            ee_pos=np.array([state.ee_poses[n][:3, 3] for n in self._names]))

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
            "mode": np.int64(self.team.mode_id),
        }
        obs.update(self.task.observe(view))
        if self.obs_cameras:
            obs.update(self._images())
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
        # the task's default options (Transport: jittered bases), overridden by the caller's
        options = {**self.task.default_options(), **dict(options or {})}
        m, d = self.model, self.data
        reset_to_start(m, d)
        self.grasp.reset(d)
        self._randomise(options)
        mujoco.mj_forward(m, d)
        tracker_seed = int(self.np_random.integers(0, 2**31 - 1))
        self.localiser.reset(d, tracker_seed)
        for body in self._tracked:
            est = self.localiser.estimate(body)
            if est.status == "lost":  # never measured: there is no pose to start from
                markers = getattr(self.localiser, "markers", None)
                if markers is not None:
                    where = (f"start it where {markers.min_markers} or more of its markers are "
                             f"seen by {markers.min_cameras} or more cameras "
                             "(MarkerConfig.cameras)")
                else:
                    vol = getattr(getattr(self.localiser, "config", None), "volume", None)
                    where = f"start it inside the capture volume {vol} (TrackerConfig.volume)"
                raise TrackingLost(
                    f"{body!r} is not seen by the tracker at reset ({est.reason or 'unseen'}); "
                    f"{where} and outside any dropout at t = 0")
        mode = options.get("mode", 0)
        if not (isinstance(mode, (int, np.integer)) and 0 <= int(mode) < len(self.modes)):
            raise ConfigError(f"options['mode'] must be a mode id in 0..{len(self.modes) - 1}")
        est = self.team.reset(m, d, int(mode), seed=tracker_seed)
        state, worst = est.state, est.tracking
        obj = state.object_pose
        assert obj is not None
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, obj[:3, :3].ravel())
        self._object_start = (obj[:3, 3].copy(), q)
        self._base_start = np.array([[T[0, 3], T[1, 3], yaw_of_mat(T)]
                                     for T in state.base_poses.values()])
        view = self._view(state, 0.0)
        self.task.reset(view, self.np_random, options)
        self._steps = 0
        self._reset_done = True
        # every key of a step's info (INFO_KEYS), with nothing to report yet
        info: dict[str, Any] = {"grasp_events": [], "notes": [], "mode_refused": "",
                "mode_label": self.mode.label, "internal_force": 0.0, "formation_error": {},
                "tracking_residual": {}, "ee_targets": dict.fromkeys(self._names),
                "tracking_status": worst, "reward_terms": {},
                "is_success": bool(self.task.success(view)), "termination": "",
                "fidelity": self.cfg.base_fidelity, "localisation": self.localisation_kind,
                "estimator": self.estimator, "grasp": self.grasp_kind,
                "in_hand_motion": {r: (0.0, 0.0) for r, g in
                                   zip(self._names, self.grasp.grasped(self.data)) if g}}
        info.update(self._task_info(view))
        return self._obs(state, view), info

    def _task_info(self, view: StepView) -> dict[str, Any]:
        """The task's extra info entries (:attr:`Task.info_keys`), at reset and every step."""
        if not self.task.info_keys:
            return {}
        extra = self.task.info(view)
        if tuple(extra) != tuple(self.task.info_keys):
            raise CoopManipError(f"{type(self.task).__name__}.info gave keys {tuple(extra)}; "
                                 f"its info_keys are {tuple(self.task.info_keys)}")
        return extra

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
        d = self.data
        start = d.qpos.copy()
        # a draw that puts a robot into the object or its stand (an open finger beside the
        # bar's end, say) is no start: it is drawn again (up to JITTER_TRIES times)
        for _ in range(JITTER_TRIES):
            d.qpos[:] = start
            self._jitter_bases(dxy, dyaw)
            if not self._start_overlaps():
                break

    def _start_overlaps(self) -> bool:
        """Whether a robot's geom reaches more than 1 mm into the object or its stand."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        obj = m.body(self.layout.object_body).id
        stand = (m.body(self.layout.stand_body).id if self.layout.stand_body is not None
                 else -2)
        for i in range(d.ncon):
            c = d.contact[i]
            if c.dist >= -1e-3:
                continue
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            for a, b in ((b1, b2), (b2, b1)):
                if a in (obj, stand) and int(m.body_rootid[b]) not in (0, obj, stand):
                    return True
        return False

    def _jitter_bases(self, dxy: float, dyaw: float) -> None:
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
        return self._run(self.team.command(self.model, self.data, mode_i, axes, grip))

    def step_robots(self, base: Any, ee: Any, grip: Any):
        """A step in which every robot is commanded on its own, with no mode coupling them
        (one agent per robot: :mod:`coopmanip.pettingzoo`): ``base`` (n, 3) the bases'
        (vx, vy, yaw) and ``ee`` (n, 6) the EEs' linear and angular rates in each robot's base
        frame, all in [-1, 1] of the rate limits, and ``grip`` (n,) of 0/1, in robot order.
        Returns what :meth:`step` does."""
        if not self._reset_done:
            raise CoopManipError("call reset() before step_robots()")
        n = len(self._names)
        arrays = []
        for name, v, shape in (("base", base, (n, 3)), ("ee", ee, (n, 6)), ("grip", grip, (n,))):
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                raise InvalidAction(f"step_robots: {name} must be numbers of shape {shape}, "
                                    f"got {v!r}") from None
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise InvalidAction(f"step_robots: {name} must be finite numbers of shape "
                                    f"{shape} (robot order {list(self._names)}), got shape "
                                    f"{a.shape}")
            arrays.append(a)
        b, e, g = arrays
        if np.any((g != 0) & (g != 1)):
            raise InvalidAction(f"step_robots: grip must be 0 or 1 per robot, got {g.tolist()}")
        names = self._names
        control = self.team.command_each(
            self.model, self.data, {r: b[i] for i, r in enumerate(names)},
            {r: e[i] for i, r in enumerate(names)}, g.astype(np.int8))
        return self._run(control)

    def _run(self, control: ControlStep):
        """The physics of a control step after its command, and what the step returns."""
        m, d = self.model, self.data
        for k in range(self.n_sub):
            self.team.before_substep(d)
            mujoco.mj_step(m, d)
            self.team.after_substep(d, k, self.n_sub)
        self._steps += 1
        est = self.team.estimate(d)
        status = self.team.status(d, est.tracking)
        view = self._view(est.state, status.internal_force)
        judged = self.task.evaluate(view, status, self.limits)
        truncated = (self.max_episode_seconds is not None
                     and self._steps * self.control_dt >= self.max_episode_seconds - 1e-9
                     and not judged.terminated)
        info = self._info(control, status, est.tracking, judged)
        info.update(self._task_info(view))
        obs = self._obs(est.state, view)
        if self.render_mode == "human":
            self.render()
        return obs, judged.reward, judged.terminated, bool(truncated), info

    def _info(self, control: ControlStep, status: TeamStatus, tracking: str,
              judged: Evaluation) -> dict[str, Any]:
        """A step's ``info``: the keys of :data:`INFO_KEYS`, in that order."""
        return {
            "grasp_events": control.grasp_events + list(status.slips),
            "notes": control.notes,
            "mode_refused": control.refused,
            "mode_label": control.mode.label,
            "internal_force": status.internal_force,
            "formation_error": control.formation_error,
            "tracking_residual": dict(control.ik.pos_error),
            "ee_targets": {n: (None if T is None else np.asarray(T)[:3, 3].copy())
                           for n, T in control.targets.items()},
            "tracking_status": tracking,
            "reward_terms": judged.reward_terms,
            "is_success": judged.success,
            "termination": judged.termination,
            "fidelity": self.cfg.base_fidelity,
            "localisation": self.localisation_kind,
            "estimator": self.estimator,
            "grasp": self.grasp_kind,
            "in_hand_motion": status.in_hand,
        }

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
            self._renderer.update_scene(self.data, camera=self.render_camera)
            return self._renderer.render()
        if self._viewer is None:
            from mujoco import viewer as mj_viewer

            self._viewer = mj_viewer.launch_passive(self.model, self.data)
            frame_team(self._viewer.cam, self.model, self.data)
        self._viewer.sync()
        return None

    def close(self) -> None:
        for attr in ("_renderer", "_cam_renderer"):
            r = getattr(self, attr, None)
            if r is not None:
                r.close()
                setattr(self, attr, None)
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def frame_team(cam: Any, model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Point a viewer's free camera at the team as the ``team`` camera sees it (from the front
    left, 35 degrees down, the whole team in view), instead of the viewer's default close
    top view; the user can still move it."""
    cid = model.camera(TRACK_CAMERA).id
    pos = data.cam_xpos[cid]
    fwd = -data.cam_xmat[cid].reshape(3, 3)[:, 2]  # a camera looks along its -z
    look = pos + fwd * (max(0.1, (pos[2] - 0.45)) / max(1e-6, -fwd[2]))
    cam.lookat[:] = look
    cam.distance = float(np.linalg.norm(look - pos))
    cam.azimuth = math.degrees(math.atan2(fwd[1], fwd[0]))
    cam.elevation = math.degrees(math.asin(max(-1.0, min(1.0, fwd[2]))))


def _replace(obj, **changes):
    import dataclasses

    return dataclasses.replace(obj, **changes)


def coop_env(env: gym.Env) -> CoopManipEnv:
    """The :class:`CoopManipEnv` under any Gymnasium wrappers (``env.unwrapped``, typed).

    Raises:
        ConfigError: ``env`` is not a coopmanip env.
    """
    base = env.unwrapped
    if not isinstance(base, CoopManipEnv):
        raise ConfigError(f"expected a coopmanip env (CoopManipEnv), got {type(base).__name__}")
    return base
