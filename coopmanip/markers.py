"""An optical tracker made of cameras and markers: a marker is seen where a camera can see it.

:class:`MarkerTracker` is the :class:`~coopmanip.localisation.OptiTrack` tracker (the same
rate, latency, delivery, bridging and loss) with its box-shaped capture volume and its Gaussian
pose noise replaced by a model of the cameras and the marker sets:

- Cameras (:class:`Camera`): a pose (position and the point it aims at), a field of view (a
  cone) and a range. The default (:func:`paper_cameras`) is the paper's set-up: 11 cameras
  evenly spaced on the perimeter of its 4.5 m x 3 m area at 2.5 m height, aimed inwards.
  The rays are cast against the scene as the last physics step left it (MuJoCo's geometry
  poses, one 5 ms step behind the markers' own poses: under 1 mm at walking speed, inside the
  markers' 5 mm clearance).
- Markers: each tracked base and the object carry a set of four markers 1.5 cm above their
  top, on the corners of a quadrilateral spanning 60 to 80% of their footprint
  (:func:`marker_set`); each hand carries a plate of four markers the size of the paper's EE
  marker polygons (its Figure 11: 8.5 cm x 17.5 cm on the first arm, 6.5 cm x 9.5 cm on the
  others), 4 cm above it (:func:`plate_set`). The hands' poses are measured for the record
  (the EE positions of a replay's trajectory); the controllers do not read them.
- A camera sees a marker when it lies inside its cone and range and the ray between them is
  free of other geometry: one batched MuJoCo ray cast (``mj_multiRay``) per camera per frame,
  over every marker. The robots, their arms and the object all occlude, and so does the body
  that carries the marker (a marker on the far side of it).
- Each marker seen by two or more cameras is triangulated (the least-squares point nearest the
  rays, each ray turned by its camera's angular noise), and a body with three or more
  triangulated markers gets a rigid-body fit (Kabsch) of its marker set: that is its measured
  pose. A body with fewer is unseen in that frame and goes through the tracker's bridged and
  lost statuses.

Every frame casts its rays when it is taken (what a frame sees depends on the scene at that
moment); the rest of its work (visibility, triangulation, fits) waits until the tracker next
delivers or reads a frame, as the box tracker's unread frames wait, and is then done in one
batch for every frame still waiting. It is an option:
``localisation="optitrack-markers"`` or a :class:`MarkerConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from coopmanip.errors import ConfigError
from coopmanip.localisation import OptiTrack, TrackerConfig, _Sample
from coopmanip.validate import check_int, check_real, is_sequence


@dataclass(frozen=True)
class Camera:
    """One tracking camera.

    Attributes:
        pos: its position, world frame [m].
        look_at: the point its optical axis passes through [m].
        fov_deg: the full angle of its field of view, taken as a cone [deg] (an OptiTrack
            Prime 13's is 56 deg across).
        range_m: how far it sees a marker [m].
        noise_deg: the standard deviation of the angle by which a marker's ray is off [deg]
            (0.005 deg: 0.26 mm at 3 m, within OptiTrack's stated sub-millimetre accuracy; our
            assumption).
    """

    pos: tuple[float, float, float]
    look_at: tuple[float, float, float] = (0.0, 0.0, 0.3)
    fov_deg: float = 56.0
    range_m: float = 12.0
    noise_deg: float = 0.005

    def __post_init__(self) -> None:
        for name in ("pos", "look_at"):
            v = getattr(self, name)
            if not is_sequence(v, 3):
                raise ConfigError(f"Camera.{name} = {v!r} must be (x, y, z) [m]")
            for k, x in enumerate(v):
                check_real("Camera", f"{name}[{k}]", x, -1e3, 1e3, unit="[m]")
        if math.dist(self.pos, self.look_at) < 1e-6:
            raise ConfigError(f"Camera.look_at = {self.look_at!r} is the camera's own "
                              "position: it must aim somewhere")
        check_real("Camera", "fov_deg", self.fov_deg, 0.0, 180.0, lo_open=True, hi_open=True,
                   unit="[deg]")
        check_real("Camera", "range_m", self.range_m, 0.0, 1e3, lo_open=True, unit="[m]")
        check_real("Camera", "noise_deg", self.noise_deg, 0.0, 1.0, unit="[deg]")


def paper_cameras(n: int = 11, size_m: tuple[float, float] = (4.5, 3.0), height_m: float = 2.5,
                  aim: tuple[float, float, float] = (0.0, 0.0, 0.3)) -> tuple[Camera, ...]:
    """``n`` cameras evenly spaced on the perimeter of a ``size_m`` (x, y) rectangle centred on
    the world origin, at ``height_m``, each aimed at ``aim``: the paper's 11 cameras around its
    4.5 m x 3 m area at 2.5 m by default (the long side along x, as the preset scenes place their
    robots)."""
    check_int("paper_cameras", "n", n, 1, 64)
    if not is_sequence(size_m, 2):
        raise ConfigError(f"paper_cameras: size_m = {size_m!r} must be (x, y) [m]")
    a, b = (check_real("paper_cameras", f"size_m[{k}]", v, 0.0, 1e3, lo_open=True,
                       unit="[m]") / 2.0 for k, v in enumerate(size_m))
    check_real("paper_cameras", "height_m", height_m, 0.0, 1e3, lo_open=True, unit="[m]")
    perimeter = 4.0 * (a + b)
    out = []
    for k in range(n):
        s = (k + 0.5) * perimeter / n  # along the perimeter from (-a, -b), counter-clockwise
        if s < 2 * a:
            x, y = -a + s, -b
        elif s < 2 * a + 2 * b:
            x, y = a, -b + (s - 2 * a)
        elif s < 4 * a + 2 * b:
            x, y = a - (s - 2 * a - 2 * b), b
        else:
            x, y = -a, b - (s - 4 * a - 2 * b)
        out.append(Camera((x, y, float(height_m)), aim))
    return tuple(out)


@dataclass(frozen=True)
class MarkerConfig:
    """The marker-and-camera tracker.

    Attributes:
        cameras: the cameras (default :func:`paper_cameras`).
        tracker: the tracker's timing and loss handling (rate, latency, dropouts, bridging:
            :class:`~coopmanip.localisation.TrackerConfig`; its volume and pose noise are not
            used, the cameras decide what is seen and the triangulation adds the noise).
        min_cameras: the cameras that must see a marker for it to be triangulated.
        min_markers: the triangulated markers a body needs for its pose.
        clearance_m: geometry this close in front of a marker along a ray does not hide it (the
            marker's own size) [m].
        marker_height_m: how far above the top of its body a marker sits [m].
        ee_plates: the EE marker plates, (width, length) [m] each: the first robot's hand gets
            the first, every other robot's the second (the paper's Figure 11).
        ee_plate_height_m: how far above the hand's origin an EE plate sits [m].
    """

    cameras: tuple[Camera, ...] = field(default_factory=paper_cameras)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    min_cameras: int = 2
    min_markers: int = 3
    clearance_m: float = 0.005
    marker_height_m: float = 0.015
    ee_plates: tuple[tuple[float, float], ...] = ((0.085, 0.175), (0.065, 0.095))
    ee_plate_height_m: float = 0.04

    def __post_init__(self) -> None:
        if not isinstance(self.cameras, tuple) or not self.cameras or not all(
                isinstance(c, Camera) for c in self.cameras):
            raise ConfigError(f"MarkerConfig.cameras must be a non-empty tuple of Camera, got "
                              f"{self.cameras!r}")
        if not isinstance(self.tracker, TrackerConfig):
            raise ConfigError(f"MarkerConfig.tracker must be a TrackerConfig, got "
                              f"{self.tracker!r}")
        check_int("MarkerConfig", "min_cameras", self.min_cameras, 2, len(self.cameras))
        spots = [tuple(round(v, 6) for v in c.pos) for c in self.cameras]
        if len(set(spots)) < len(spots):
            raise ConfigError("MarkerConfig.cameras: two cameras stand at the same position, "
                              "from which they cannot triangulate; allowed: cameras at "
                              "distinct positions")
        check_int("MarkerConfig", "min_markers", self.min_markers, 3, 4)
        check_real("MarkerConfig", "clearance_m", self.clearance_m, 0.0, 0.05, unit="[m]")
        check_real("MarkerConfig", "marker_height_m", self.marker_height_m, 0.0, 0.2,
                   lo_open=True, unit="[m]")
        check_real("MarkerConfig", "ee_plate_height_m", self.ee_plate_height_m, 0.0, 0.3,
                   unit="[m]")
        if not isinstance(self.ee_plates, tuple) or not self.ee_plates:
            raise ConfigError(f"MarkerConfig.ee_plates must be a non-empty tuple of (width, "
                              f"length) [m], got {self.ee_plates!r}")
        for k, plate in enumerate(self.ee_plates):
            if not is_sequence(plate, 2):
                raise ConfigError(f"MarkerConfig.ee_plates[{k}] = {plate!r} must be (width, "
                                  "length) [m]")
            for j, v in enumerate(plate):
                check_real("MarkerConfig", f"ee_plates[{k}][{j}]", v, 0.01, 0.5, unit="[m]")


def marker_set(model: mujoco.MjModel, body: int, height_m: float = 0.015) -> np.ndarray:
    """The four markers of ``body``, (4, 3) in its frame [m]: ``height_m`` above the top of the
    body's own geoms, on an irregular quadrilateral spanning 60 to 80% of their footprint (no
    two marker pairs at the same distance, as a rigid-body marker set needs)."""
    ids = np.flatnonzero(model.geom_bodyid == body)
    if not ids.size:
        raise ConfigError(f"body {model.body(body).name!r} has no geometry to carry markers")
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in ids.tolist():
        c, h = model.geom_aabb[g][:3], model.geom_aabb[g][3:]
        flat = np.empty(9)
        mujoco.mju_quat2Mat(flat, model.geom_quat[g])
        rot = flat.reshape(3, 3)
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    p = model.geom_pos[g] + rot @ (c + h * np.array([sx, sy, sz]))
                    lo, hi = np.minimum(lo, p), np.maximum(hi, p)
    mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    top = hi[2] + height_m
    pattern = ((0.8, 0.7), (-0.8, 0.6), (-0.6, -0.8), (0.4, -0.7))
    return np.array([(mid[0] + fx * half[0], mid[1] + fy * half[1], top)
                     for fx, fy in pattern])


def plate_set(size: tuple[float, float], height_m: float = 0.04) -> np.ndarray:
    """Four markers on a plate of ``size`` (width along y, length along x) [m] centred
    ``height_m`` above the origin of the body that carries it, (4, 3): three corners and a
    point two fifths of the way in from the fourth (a marker set with no symmetry)."""
    w, ln = (float(v) / 2.0 for v in size)
    return np.array([(ln, w, height_m), (-ln, w, height_m), (-ln, -w, height_m),
                     (0.6 * ln, -0.6 * w, height_m)])


#: frames of ray noise drawn at a time, and the most frames that wait to be worked out
_FRAME_BATCH = 32
_R1 = np.array([1, 2, 0])  # (i + 1) mod 3
_R2 = np.array([2, 0, 1])  # (i + 2) mod 3


def _cofactors(a: np.ndarray) -> np.ndarray:
    """The cofactor matrices of a stack of 3 x 3 matrices (..., 3, 3), by four gathers: the
    transposed inverse times the determinant."""
    r1, r2 = _R1[:, None], _R2[:, None]
    c1, c2 = _R1[None, :], _R2[None, :]
    return a[..., r1, c1] * a[..., r2, c2] - a[..., r1, c2] * a[..., r2, c1]


def _solve3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x = b`` for a stack of 3 x 3 matrices (k, 3, 3) and right-hand sides (k, 3), by
    Cramer's rule: a handful of array operations, where LAPACK's batched solve costs more for
    the few dozen systems of a frame."""
    c = _cofactors(a)
    det = (a[..., 0, :] * c[..., 0, :]).sum(axis=-1)
    return (c * b[..., :, None]).sum(axis=-2) / det[..., None]


#: the smallest eigenvalue of a marker's triangulation normal matrix below which its rays count
#: as parallel (1 - cos of the angle between two rays: 0.8 deg)
_PARALLEL = 1e-4


class _MarkerFrame(_Sample):
    """One frame of the marker tracker. The rays are cast when the frame is taken, against
    the scene as it then was, and what they found is stored (each camera's direction and
    distance to each marker, and where its ray hit something). Which camera saw which marker,
    and so which bodies the frame sees, waits until the tracker next delivers a frame, and is
    then worked out for every waiting frame in one batch, in the order they were taken
    (:meth:`MarkerTracker._visibility`). The triangulation and the fits wait until the frame
    is read (:meth:`measured`; most frames never are). Neither depends on when it is done: the
    frame's noise was fixed when it was taken."""

    __slots__ = ("_owner", "lose", "rays", "worked", "true_pos", "true_quat", "noise")

    def __init__(self, owner: MarkerTracker, due: float, t: float, lose: bool,
                 rays: tuple[np.ndarray, np.ndarray, np.ndarray],
                 true_pos: np.ndarray, true_quat: np.ndarray,
                 noise: tuple[np.ndarray, int] | None) -> None:
        super().__init__(due, t, owner._all, owner._none, None, owner._kin, None, None, None)
        self._owner = owner
        self.lose = lose  # the frame's random loss applies
        # directions (C, m, 3), distances (C, m) and hits (C, m); once its visibility is worked
        # out, directions, seen (C, m) and can be triangulated (m,)
        self.rays = rays
        self.worked = False
        self.true_pos = true_pos  # (bodies, 3), the simulator's poses at t
        self.true_quat = true_quat  # (bodies, 4)
        self.noise = noise  # (ray-noise batch, index) or None

    def measured(self) -> tuple[np.ndarray, np.ndarray]:
        if self._pos is None:
            self._owner._fit(self, stats=True)
        assert self._pos is not None and self._quat is not None
        return self._pos, self._quat


class MarkerTracker(OptiTrack):
    """The tracker of cameras and markers (see the module docstring).

    Args:
        model: the scene's model.
        bodies: names of the tracked bodies; each gets a :func:`marker_set`.
        config: the cameras and markers; ``MarkerConfig()`` by default.
        seed: noise seed; ``None`` uses ``config.tracker.seed``.
        hands: hand bodies (one per robot, in robot order) to track too, each with an EE
            :func:`plate_set` (:attr:`MarkerConfig.ee_plates`); :attr:`hands` names them.

    Each frame casts its rays when it is taken; which bodies it sees is worked out when frames
    are next delivered, and its poses are fitted when it is first read (see
    :class:`_MarkerFrame`). :attr:`last_frame` holds, for the newest frame, per body the
    cameras that saw each marker and the markers that can be triangulated; :attr:`frames_seen`
    and :attr:`frames` count the frames each body got a pose in, and :meth:`pose_errors` gives
    each body's fitted pose against the simulator's at the frames' own times, over the frames
    that were read (those the controllers and the record used; since the last
    :meth:`reset`). :meth:`fit_all` makes every frame read, for statistics over all of them.
    """

    kind = "optitrack-markers"

    def __init__(self, model: mujoco.MjModel, bodies: tuple[str, ...] | list[str],
                 config: MarkerConfig | None = None, seed: int | None = None,
                 hands: tuple[str, ...] | list[str] = ()) -> None:
        cfg = MarkerConfig() if config is None else config
        if not isinstance(cfg, MarkerConfig):
            raise ConfigError(f"config must be a MarkerConfig, got {cfg!r}")
        import dataclasses

        #: the tracked hand bodies, in robot order
        self.hands = tuple(hands)
        # the cameras decide visibility and the triangulation adds the noise
        inner = dataclasses.replace(cfg.tracker, pos_noise_m=0.0, rot_noise_deg=0.0)
        self._pending: list[_MarkerFrame] = []
        super().__init__(model, [*bodies, *self.hands], inner, seed)
        self.markers = cfg
        self._unseen_reason = (f"fewer than {cfg.min_markers} of its markers seen by "
                               f"{cfg.min_cameras} or more cameras")
        self._model = model
        n_main = len(self.bodies) - len(self.hands)
        ids = [model.body(b).id for b in self.bodies]
        sets = [marker_set(model, b, cfg.marker_height_m) for b in ids[:n_main]]
        sets += [plate_set(cfg.ee_plates[min(k, len(cfg.ee_plates) - 1)],
                           cfg.ee_plate_height_m) for k in range(len(self.hands))]
        self._local = np.array(sets)  # (bodies, 4, 3): every body carries four markers
        self._per_body = self._local.shape[1]
        cams = cfg.cameras
        self._cam_pos = np.array([c.pos for c in cams], dtype=float)
        axis = np.array([c.look_at for c in cams], dtype=float) - self._cam_pos
        self._cam_axis = axis / np.linalg.norm(axis, axis=1, keepdims=True)
        self._cam_cos = np.cos(np.radians([c.fov_deg / 2.0 for c in cams]))[:, None]
        self._cam_range = np.array([c.range_m for c in cams])[:, None]
        self._cam_list = [(self._cam_pos[c], float(cams[c].range_m)) for c in range(len(cams))]
        self._cam_noise = np.radians([c.noise_deg for c in cams])
        self._ray_noisy = bool(np.any(self._cam_noise > 0.0))
        self._eye = np.eye(3)
        self._ray_rng = np.random.default_rng([self._seed, 2])
        self._ray_k = _FRAME_BATCH
        self._ray_batch = np.zeros((0,))
        self.frames = 0
        self._frames_seen = [0] * self._n
        self._newest: tuple[np.ndarray, np.ndarray] | None = None  # counts, triangulated
        # per body: sum of squared position errors [m^2], the largest [m], sum of squared
        # rotation errors [rad^2], and the number of frames they are over (frames read that
        # saw the body)
        self._err = np.zeros((self._n, 4))
        self._fit_all = False

    def reset(self, data: mujoco.MjData, seed: int | None = None) -> None:
        if seed is not None:
            self._ray_rng = np.random.default_rng([int(seed), 2])
            self._ray_k = _FRAME_BATCH  # drop ray noise drawn from the old stream
        self._pending = []
        self.frames = 0
        self._frames_seen = [0] * self._n
        self._err = np.zeros((self._n, 4))
        self._newest = None
        super().reset(data, seed)

    def fit_all(self, on: bool = True) -> None:
        """Fit every frame as it is worked out, read or not, so that :meth:`pose_errors` is over
        every frame (it costs a fit per frame; the poses delivered do not change)."""
        self._fit_all = bool(on)

    @property
    def frames_seen(self) -> list[int]:
        """Per body, the frames it got a pose in (since the last :meth:`reset`)."""
        self._work_out()
        return list(self._frames_seen)

    @property
    def last_frame(self) -> list[dict]:
        """Per body, in the newest frame: the number of cameras that saw each of its markers
        (``cameras_per_marker``) and how many of its markers were triangulated."""
        self._work_out()
        if self._newest is None:
            return []
        counts, good = self._newest
        k = self._per_body
        return [{"body": b, "cameras_per_marker": counts[i * k:(i + 1) * k].tolist(),
                 "triangulated": int(good[i * k:(i + 1) * k].sum())}
                for i, b in enumerate(self.bodies)]

    def pose_errors(self) -> dict[str, dict[str, float | None]]:
        """Per body: the fraction of frames it got a pose in (``seen_fraction``), and over the
        frames read that saw it (``frames_measured``; every such frame after :meth:`fit_all`)
        that pose's position error RMS and max [mm] and rotation error RMS [deg] against the
        simulator's pose at the frame's time."""
        self._work_out()
        out: dict[str, dict[str, float | None]] = {}
        for i, b in enumerate(self.bodies):
            e = self._err[i]
            k = int(e[3])
            out[b] = {"seen_fraction": self._frames_seen[i] / max(self.frames, 1),
                      "frames_measured": k,
                      "pos_err_rms_mm": 1e3 * math.sqrt(e[0] / k) if k else None,
                      "pos_err_max_mm": 1e3 * e[1] if k else None,
                      "rot_err_rms_deg": math.degrees(math.sqrt(e[2] / k)) if k else None}
        return out

    def measure(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, list[bool]]:
        """What the cameras would measure of the scene as ``data`` holds it now, outside the
        tracker's stream (no frame is queued or counted, no frame loss applies, and the noise
        comes from a generator of its own): the bodies' fitted positions (n, 3) [m] and
        orientations (n, 4), the simulator's where a body is not fitted, and whether each
        was."""
        kin = self._kin
        pos, quat = kin.free_poses(kin.snapshot(data)) if self._free else kin.poses(data)
        rays = self._cast(data, pos, quat)
        noise = None
        if self._ray_noisy:
            noise = (np.random.default_rng().normal(size=(1, *rays[1].shape, 3)), 0)
        frame = _MarkerFrame(self, 0.0, float(data.time), False, rays, pos, quat, noise)
        fitted = self._visibility([frame], stream=False)
        self._fit(frame, stats=False)
        assert frame._pos is not None and frame._quat is not None
        return frame._pos, frame._quat, fitted[0].tolist()

    # -- internals ---------------------------------------------------------------------------

    def _sample(self, data: mujoco.MjData, t: float, lose: bool = True) -> None:
        kin = self._kin
        pos, quat = kin.free_poses(kin.snapshot(data)) if self._free else kin.poses(data)
        noise = None
        if self._ray_noisy:
            # drawn for every camera and marker in every frame, so that the stream does not
            # depend on what is seen or which frames are read
            if self._ray_k >= _FRAME_BATCH:
                self._ray_batch = self._ray_rng.normal(
                    size=(_FRAME_BATCH, len(self._cam_pos), self._local[..., 0].size, 3))
                self._ray_k = 0
            noise = (self._ray_batch, self._ray_k)
            self._ray_k += 1
        self.frames += 1
        pending = self._pending
        pending.append(_MarkerFrame(self, t + self._latency, t, lose,
                                    self._cast(data, pos, quat), pos, quat, noise))
        self._queue.append(pending[-1])
        if len(pending) >= _FRAME_BATCH:
            self._work_out()  # nobody reads: keep the waiting frames few

    def _deliver_due(self) -> None:
        self._work_out()
        super()._deliver_due()

    def _deliver(self, item: _Sample) -> None:
        self._work_out()
        super()._deliver(item)

    def _cast(self, data: mujoco.MjData, pos: np.ndarray, quat: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rays of one frame to the markers where they are: each camera's unit direction
        (C, m, 3) and distance (C, m) to each marker, and how far along each ray it hit
        other geometry (C, m; -1: nothing within the camera's range). One batched ray cast per
        camera, against the scene as ``data`` holds it."""
        n = self._n
        flat = np.empty((n, 9))
        for i in range(n):
            mujoco.mju_quat2Mat(flat[i], quat[i])
        world = (pos[:, :, None] + np.matmul(flat.reshape(n, 3, 3),
                                                    self._local.transpose(0, 2, 1))
                 ).transpose(0, 2, 1).reshape(-1, 3)
        v = world[None, :, :] - self._cam_pos[:, None, :]  # (cameras, markers, 3)
        dist = np.sqrt(np.einsum("cmi,cmi->cm", v, v))
        dirs = v / dist[..., None]
        nm = len(world)
        hit = np.empty(dist.shape)
        gid = np.empty(dist.shape, np.int32)
        model = self._model
        for c, (p, reach) in enumerate(self._cam_list):
            mujoco.mj_multiRay(model, data, p, dirs[c].ravel(), None, 1, -1, gid[c], hit[c],
                               None, nm, reach)
        return dirs, dist, hit

    def _work_out(self) -> None:
        """Work out which bodies every waiting frame sees (see :class:`_MarkerFrame`)."""
        frames = self._pending
        if frames:
            self._pending = []
            self._visibility(frames, stream=True)
            if self._fit_all:
                for f in frames:
                    self._fit(f, stats=True)

    def _visibility(self, frames: list[_MarkerFrame], stream: bool) -> np.ndarray:
        """For ``frames`` at once: which camera saw which marker (inside its cone and range,
        its ray not hit nearer than the marker less its clearance), the markers that can be
        triangulated (seen by enough cameras, from rays not too close to parallel) and the
        bodies that can be fitted (with enough such markers; returned, (frames, bodies)). Each
        frame keeps what its fit needs; with ``stream``, each frame's visibility is set (less
        the tracker's dropouts and, in frame order, its random frame losses) and counted."""
        cfg, n, k = self.markers, self._n, self._per_body
        rays = [f.rays for f in frames]
        dirs = np.array([r[0] for r in rays])  # (F, C, m, 3)
        dist = np.array([r[1] for r in rays])  # (F, C, m)
        hit = np.array([r[2] for r in rays])
        seen = ((dirs @ self._cam_axis[:, :, None])[..., 0] >= self._cam_cos) \
            & (dist <= self._cam_range) & ((hit < 0) | (hit >= dist - cfg.clearance_m))
        counts = seen.sum(axis=1)  # (F, m)
        good = counts >= cfg.min_cameras
        if good.any():
            # rays too close to parallel (the normal matrix of the triangulation near singular:
            # a marker nearly in line with the cameras that see it) fix no point: such a
            # marker is not triangulated. The test is on the matrix's smallest eigenvalue,
            # bounded below by 4 det / tr^2 (the other two are at most tr / 2 each), which is
            # nearly exact when that eigenvalue is small; the few markers the bound leaves in
            # doubt get the eigenvalues
            a = self._normal_matrix(dirs, seen, counts)
            r = a[..., 1:, :]  # the cofactors of the first row, its determinant
            det = (a[..., 0, :] * (r[..., 0, _R1] * r[..., 1, _R2]
                                   - r[..., 0, _R2] * r[..., 1, _R1])).sum(axis=-1)
            tr = 2.0 * counts  # tr sum_c (I - d d') = 2 per camera
            doubt = good & (4.0 * det <= _PARALLEL * tr * tr)
            if doubt.any():
                good[doubt] = np.linalg.eigvalsh(a[doubt])[:, 0] > _PARALLEL
        fitted = good.reshape(len(frames), n, k).sum(axis=2) >= cfg.min_markers  # (F, n)
        for f, d, s, g in zip(frames, dirs, seen, good):
            f.rays = (d, s, g)
            f.worked = True
        if stream:
            fs, all_seen = self._frames_seen, self._all
            for f, fit in zip(frames, fitted.tolist()):
                vis, f.dropped = self._hidden(all_seen if all(fit) else tuple(fit), f.t, f.lose)
                f.vis = all_seen if all(vis) else vis
                for i, v in enumerate(vis):
                    if v:
                        fs[i] += 1
            self._newest = (counts[-1], good[-1])
        return fitted

    def _normal_matrix(self, dirs: np.ndarray, seen: np.ndarray, counts: np.ndarray
                       ) -> np.ndarray:
        """Per marker, sum_c (I - d d') over the cameras c that see it, (..., m, 3, 3)."""
        sd = dirs * seen[..., None]
        return counts[..., None, None] * self._eye - np.swapaxes(sd, -3, -2).swapaxes(
            -2, -1) @ np.swapaxes(dirs, -3, -2)

    def _fit(self, frame: _MarkerFrame, stats: bool) -> None:
        """Measure ``frame``'s poses: each marker that can be triangulated at the point nearest
        its rays, each ray turned by its camera's noise (sum_c (I - d d') x = sum_c (I - d d')
        p_c), and each body with enough of them fitted to its marker set (Kabsch); the
        simulator's pose where a body is not fitted (it is never delivered). With ``stats``,
        the errors of the bodies the frame sees are counted."""
        if frame._pos is not None:
            return
        if not frame.worked:
            self._work_out()
        d, seen, good = frame.rays
        cfg, n, k = self.markers, self._n, self._per_body
        true_pos, true_quat = frame.true_pos, frame.true_quat
        out_pos, out_quat = true_pos.copy(), true_quat.copy()
        if good.any():
            if frame.noise is not None:
                blk, j = frame.noise
                d = d + blk[j] * self._cam_noise[:, None, None]
                d /= np.sqrt(np.einsum("cmi,cmi->cm", d, d))[..., None]
            counts = seen.sum(axis=0)
            a = self._normal_matrix(d, seen, counts)
            sd = d * seen[..., None]
            b = seen.T.astype(float) @ self._cam_pos - (
                sd * (d @ self._cam_pos[:, :, None])).sum(axis=0)
            tri = np.zeros((len(good), 3))
            tri[good] = _solve3(a[good], b[good])
            w = good.reshape(n, k)
            fit = np.flatnonzero(w.sum(axis=1) >= cfg.min_markers)
            if fit.size:
                local = self._local[fit]
                tz = tri.reshape(n, k, 3)[fit]
                wf = w[fit].astype(float)
                cnt = wf.sum(axis=1)[:, None]
                cl = (local * wf[..., None]).sum(axis=1) / cnt
                cw = (tz * wf[..., None]).sum(axis=1) / cnt
                h = ((local - cl[:, None]) * wf[..., None]).transpose(0, 2, 1) \
                    @ (tz - cw[:, None])
                u, _, vt = np.linalg.svd(h)
                vtt, ut = vt.transpose(0, 2, 1), u.transpose(0, 2, 1)
                fix = np.ones((len(h), 3))
                fix[:, 2] = np.where(np.linalg.det(np.matmul(vtt, ut)) >= 0.0, 1.0, -1.0)
                r = np.matmul(vtt * fix[:, None, :], ut)
                out_pos[fit] = cw - (r @ cl[..., None])[..., 0]
                q = np.empty(4)
                for i, rot in zip(fit.tolist(), r.reshape(-1, 9)):
                    mujoco.mju_mat2Quat(q, rot)
                    out_quat[i] = -q if q @ out_quat[i] < 0.0 else q
        frame._pos, frame._quat = out_pos, out_quat
        frame.rays = frame.noise = None  # type: ignore[assignment]
        if stats:
            vis = np.array(frame.vis, dtype=float)
            e = out_pos - true_pos
            dp2 = (e * e).sum(axis=1)
            ang = 2.0 * np.arccos(np.minimum(1.0, np.abs((out_quat * true_quat).sum(axis=1))))
            err = self._err
            err[:, 0] += vis * dp2
            err[:, 1] = np.maximum(err[:, 1], vis * np.sqrt(dp2))
            err[:, 2] += vis * ang * ang
            err[:, 3] += vis


__all__ = ["Camera", "MarkerConfig", "MarkerTracker", "marker_set", "paper_cameras"]
