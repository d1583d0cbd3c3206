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
from collections import deque
from dataclasses import dataclass, field

import mujoco
import numpy as np

from coopmanip.errors import ConfigError
from coopmanip.localisation import _EPS_T, OptiTrack, TrackerConfig, _Sample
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


#: frames of ray noise drawn at a time
_FRAME_BATCH = 32
_R1 = np.array([1, 2, 0])  # (i + 1) mod 3
_R2 = np.array([2, 0, 1])  # (i + 2) mod 3


def _cofactors(a: np.ndarray) -> np.ndarray:
    """The cofactor matrices of a stack of 3 x 3 matrices (..., 3, 3), by four gathers: the
    transposed inverse times the determinant."""
    r1, r2 = _R1[:, None], _R2[:, None]
    c1, c2 = _R1[None, :], _R2[None, :]
    return a[..., r1, c1] * a[..., r2, c2] - a[..., r1, c2] * a[..., r2, c1]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (..., 3) arrays (numpy's cross costs more for small ones)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _best_rotations(h: np.ndarray) -> np.ndarray:
    """The rotations R (k, 3, 3) that maximise trace(R h) for a stack of correlation matrices
    h = sum_m w_m l_m t_m' (k, 3, 3) (Kabsch: R maps the centred marker set l onto the
    centred measured points t best in least squares). With h = U S V', R = V U' made proper
    from the two largest singular pairs alone: R maps u1 to v1, u2 to v2 and u1 x u2 to
    v1 x v2. That is the optimum whatever the sign of det h, and it holds for planar marker
    sets too (h of rank 2). The u's are the eigenvectors of h h' (MuJoCo's symmetric 3 x 3
    eigensolver), v_k = h' u_k normalised."""
    hh = h @ h.transpose(0, 2, 1)
    flat = np.empty((len(h), 9))
    ev, quat = np.empty(3), np.empty(4)
    for j, m in enumerate(hh.reshape(-1, 9)):
        mujoco.mju_eig3(ev, flat[j], quat, m)  # eigenvalues in decreasing order
    u = flat.reshape(-1, 3, 3)
    u1, u2 = u[..., 0], u[..., 1]  # the eigenvectors are the columns
    ht = h.transpose(0, 2, 1)
    v1 = (ht @ u1[..., None])[..., 0]
    v1 /= np.sqrt((v1 * v1).sum(axis=-1, keepdims=True))
    v2 = (ht @ u2[..., None])[..., 0]
    v2 -= (v2 * v1).sum(axis=-1, keepdims=True) * v1
    v2 /= np.sqrt((v2 * v2).sum(axis=-1, keepdims=True))
    vm = np.stack([v1, v2, _cross(v1, v2)], axis=-1)
    um = np.stack([u1, u2, _cross(u1, u2)], axis=-1)
    return vm @ um.transpose(0, 2, 1)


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


class _Snapshot:
    """The state a frame's true poses are computed from, kept when the frame is taken."""

    __slots__ = ("qpos", "mocap_pos", "mocap_quat")

    def __init__(self, data: mujoco.MjData, mocap: bool) -> None:
        self.qpos = data.qpos.copy()
        self.mocap_pos = data.mocap_pos.copy() if mocap else None
        self.mocap_quat = data.mocap_quat.copy() if mocap else None


class _MarkerFrame(_Sample):
    """One frame of the marker tracker. When it is taken, it keeps the scene as it then was
    (every geom's pose, the joint positions) and its random draws (its frame loss, its ray
    noise); nothing else. Its rays are cast against that scene, and it is decided which bodies
    it sees, only when the tracker needs to know (:meth:`MarkerTracker._evaluate`): for the
    newest frame due at a delivery, and for older ones only where the newest does not see a
    body (the last frame that did, the frames a bridge is fitted to). Its triangulation and
    fits wait until it is read (:meth:`measured`). Results do not depend on when (or whether)
    that happens."""

    __slots__ = ("_owner", "lost", "scene", "geoms", "rays", "counts", "true_pos",
                 "true_quat", "noise")

    def __init__(self, owner: MarkerTracker, due: float, t: float, lost: list[bool] | None,
                 scene: _Snapshot | list[float], geoms: tuple[np.ndarray, np.ndarray],
                 noise: tuple[np.ndarray, int] | None) -> None:
        super().__init__(due, t, None, owner._none, None, owner._kin, None, None, None)  # type: ignore[arg-type]
        self._owner = owner
        self.lost = lost  # its random frame loss, drawn when it was taken
        self.scene = scene  # what its true poses are computed from
        self.geoms: tuple[np.ndarray, np.ndarray] | None = geoms  # geom_xpos, geom_xmat
        # once evaluated: directions (C, m, 3), seen (C, m) and can be triangulated (m,)
        self.rays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.counts: np.ndarray | None = None  # once evaluated: the cameras seeing each marker
        self.true_pos: np.ndarray | None = None  # once evaluated: the simulator's poses at t
        self.true_quat: np.ndarray | None = None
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

    A frame keeps the scene it was taken in; its rays are cast and its poses fitted only when
    the tracker needs them (see :class:`_MarkerFrame`): what it delivers is what evaluating
    every frame would deliver. :attr:`last_frame` holds, for the newest frame, per body the
    cameras that saw each marker and the markers that can be triangulated. :attr:`frames`
    counts the frames taken, :attr:`frames_evaluated` those evaluated and :attr:`frames_seen`
    per body those of them that saw it; :meth:`pose_errors` gives each body's fitted pose
    against the simulator's at the frames' own times, over the frames read (since the last
    :meth:`reset`). :meth:`fit_all` evaluates and fits every frame, for statistics over all
    of them.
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
        self._fit_all = False
        super().__init__(model, [*bodies, *self.hands], inner, seed)
        self.markers = cfg
        self._unseen_reason = (f"fewer than {cfg.min_markers} of its markers seen by "
                               f"{cfg.min_cameras} or more cameras")
        self._model = model
        # the rays are cast against a frame's own scene: its geoms' poses put into this
        self._scene = mujoco.MjData(model)
        self._scene_xpos = self._scene.geom_xpos
        self._scene_xmat = self._scene.geom_xmat
        self._mocap = model.nmocap > 0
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
        # one frame's ray noise: (cameras, markers, 3)
        self._ray_shape = (len(cams), self._local[..., 0].size, 3)
        self._eye = np.eye(3)
        self._ray_rng = np.random.default_rng([self._seed, 2])
        self._ray_k = _FRAME_BATCH
        self._ray_batch = np.zeros((0,))
        self._newest_frame: _MarkerFrame | None = None
        self.frames = 0
        self.frames_evaluated = 0
        self._frames_seen = [0] * self._n
        # per body: sum of squared position errors [m^2], the largest [m], sum of squared
        # rotation errors [rad^2], and the number of frames they are over (frames read that
        # saw the body)
        self._err = np.zeros((self._n, 4))

    def reset(self, data: mujoco.MjData, seed: int | None = None) -> None:
        if seed is not None:
            self._ray_rng = np.random.default_rng([int(seed), 2])
            self._ray_k = _FRAME_BATCH  # drop ray noise drawn from the old stream
        self.frames = 0
        self.frames_evaluated = 0
        self._frames_seen = [0] * self._n
        self._err = np.zeros((self._n, 4))
        super().reset(data, seed)

    def fit_all(self, on: bool = True) -> None:
        """Evaluate and fit every frame as it is delivered, read or not, so that
        :attr:`frames_seen` and :meth:`pose_errors` are over every frame (it costs a ray cast
        and a fit per frame; the poses delivered do not change)."""
        self._fit_all = bool(on)

    @property
    def frames_seen(self) -> list[int]:
        """Per body, the frames evaluated that saw it (since the last :meth:`reset`)."""
        return list(self._frames_seen)

    @property
    def last_frame(self) -> list[dict]:
        """Per body, in the newest frame: the number of cameras that saw each of its markers
        (``cameras_per_marker``) and how many of its markers can be triangulated."""
        f = self._newest_frame
        if f is None:
            return []
        self._evaluate(f)
        assert f.counts is not None and f.rays is not None
        counts, good = f.counts, f.rays[2]
        k = self._per_body
        return [{"body": b, "cameras_per_marker": counts[i * k:(i + 1) * k].tolist(),
                 "triangulated": int(good[i * k:(i + 1) * k].sum())}
                for i, b in enumerate(self.bodies)]

    def pose_errors(self) -> dict[str, dict[str, float | None]]:
        """Per body: the fraction of the frames evaluated in which it got a pose
        (``seen_fraction``; of every frame after :meth:`fit_all`), and over the frames read
        that saw it (``frames_measured``) that pose's position error RMS and max [mm] and
        rotation error RMS [deg] against the simulator's pose at the frame's time."""
        out: dict[str, dict[str, float | None]] = {}
        for i, b in enumerate(self.bodies):
            e = self._err[i]
            k = int(e[3])
            out[b] = {"seen_fraction": self._frames_seen[i] / max(self.frames_evaluated, 1),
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
        noise = None
        if self._ray_noisy:
            noise = (np.random.default_rng().normal(size=(1, *self._ray_shape)), 0)
        frame = self._take(data, float(data.time), None, noise)
        self._evaluate(frame, stats=False)
        assert frame.rays is not None
        good = frame.rays[2].reshape(self._n, -1)
        fitted = (good.sum(axis=1) >= self.markers.min_markers).tolist()
        self._fit(frame, stats=False)
        assert frame._pos is not None and frame._quat is not None
        return frame._pos, frame._quat, fitted

    # -- internals ---------------------------------------------------------------------------

    def _take(self, data: mujoco.MjData, t: float, lost: list[bool] | None,
              noise: tuple[np.ndarray, int] | None) -> _MarkerFrame:
        scene = self._kin.snapshot(data) if self._free else _Snapshot(data, self._mocap)
        return _MarkerFrame(self, t + self._latency, t, lost, scene,
                            (data.geom_xpos.copy(), data.geom_xmat.copy()), noise)

    def _sample(self, data: mujoco.MjData, t: float, lose: bool = True) -> None:
        noise = None
        if self._ray_noisy:
            # drawn for every camera and marker in every frame, so that the stream does not
            # depend on what is seen or which frames are evaluated
            if self._ray_k >= _FRAME_BATCH:
                self._ray_batch = self._ray_rng.normal(size=(_FRAME_BATCH, *self._ray_shape))
                self._ray_k = 0
            noise = (self._ray_batch, self._ray_k)
            self._ray_k += 1
        self.frames += 1
        frame = self._take(data, t, self._draw_loss(lose), noise)
        self._newest_frame = frame
        self._queue.append(frame)

    def _deliver(self, item: _Sample) -> None:
        self._evaluate(item)  # type: ignore[arg-type]
        super()._deliver(item)

    def _deliver_due(self) -> None:
        """Deliver the frames whose delivery time has passed, as the box tracker does, but
        evaluating only the frames that decide the result: the newest, and where it does not
        see a body, the frames before it back to the last that did (each body's estimate
        depends on its newest frame that saw it, and on whether the newest frame did)."""
        q = self._queue
        lim = self._now + _EPS_T
        if not q or q[0].due > lim:
            return
        due: list[_MarkerFrame] = []
        while q and q[0].due <= lim:
            due.append(q.popleft())  # type: ignore[arg-type]
        if self._fit_all:
            for f in due:
                self._evaluate(f)
                self._fit(f, stats=True)
        newest = due[-1]
        self._evaluate(newest)
        vis = newest.vis
        hist = self._hist
        if not (vis is self._all and self._seen is self._all):
            before = list(hist)  # the history as the first due frame found it
            for i in range(self._n):
                if vis[i]:
                    self._bridge[i] = None
                    self._last[i] = newest
                    continue
                j = next((k for k in range(len(due) - 2, -1, -1)
                          if self._evaluate(due[k]).vis[i]), None)
                if j is not None:
                    # seen last in due frame j: the bridge starts from it, fitted to the
                    # history as frame j + 1 found it
                    self._last[i] = due[j]
                    self._bridge_from(i, before + due[:j + 1])
                elif self._seen[i]:
                    self._bridge_from(i, before)  # lost at the first due frame
                # else: unseen before and in every due frame: its bridge goes on
            self._seen = vis
        else:
            self._last = [newest] * self._n
        self._latest = newest
        hist.extend(due)
        self._cache.clear()

    def _bridge_from(self, i: int, rows: list[_Sample]) -> None:
        """Start body i's bridge as the box tracker would with ``rows`` as its history."""
        hist = self._hist
        self._hist = deque(rows, maxlen=hist.maxlen)
        try:
            self._start_bridge(i)
        finally:
            self._hist = hist

    def _start_bridge(self, i: int) -> None:
        last = self._last[i]
        assert last is not None
        lo = last.t - self.config.velocity_window_s - _EPS_T
        for s in self._hist:
            if s.t >= lo:
                self._evaluate(s)  # type: ignore[arg-type]
        super()._start_bridge(i)

    def _evaluate(self, frame: _MarkerFrame, stats: bool = True) -> _MarkerFrame:
        """Cast ``frame``'s rays against its scene and decide which camera saw which marker
        (inside its cone and range, its ray not hit nearer than the marker less its clearance),
        which markers can be triangulated (seen by enough cameras, from rays not too close to
        parallel) and which bodies the frame sees (enough such markers, less the tracker's
        dropouts and the frame's random loss; with ``stats``, counted). Does nothing if it was
        evaluated before. Returns the frame."""
        if frame.geoms is None:
            return frame
        cfg, n = self.markers, self._n
        kin = self._kin
        if self._free:
            pos, quat = kin.free_poses(frame.scene)  # type: ignore[arg-type]
        else:
            pos, quat = kin.poses(frame.scene)  # type: ignore[arg-type]
        frame.true_pos, frame.true_quat = pos, quat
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
        xpos, xmat = frame.geoms
        frame.geoms = None
        self._scene_xpos[:] = xpos
        self._scene_xmat[:] = xmat
        model, scene = self._model, self._scene
        for c, (p, reach) in enumerate(self._cam_list):
            mujoco.mj_multiRay(model, scene, p, dirs[c].ravel(), None, 1, -1, gid[c], hit[c],
                               None, nm, reach)
        seen = ((dirs @ self._cam_axis[:, :, None])[..., 0] >= self._cam_cos) \
            & (dist <= self._cam_range) & ((hit < 0) | (hit >= dist - cfg.clearance_m))
        counts = seen.sum(axis=0)  # (m,)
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
        frame.rays = (dirs, seen, good)
        frame.counts = counts
        fitted = (good.reshape(n, -1).sum(axis=1) >= cfg.min_markers).tolist()
        vis, frame.dropped = self._apply_hidden(self._all if all(fitted) else tuple(fitted),
                                                frame.t, frame.lost)
        frame.vis = self._all if all(vis) else vis
        if stats:
            self.frames_evaluated += 1
            fs = self._frames_seen
            for i, seen_i in enumerate(vis):
                if seen_i:
                    fs[i] += 1
        return frame

    def _normal_matrix(self, dirs: np.ndarray, seen: np.ndarray, counts: np.ndarray
                       ) -> np.ndarray:
        """Per marker, sum_c (I - d d') over the cameras c that see it, (m, 3, 3)."""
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
        self._evaluate(frame)
        assert frame.rays is not None and frame.true_pos is not None and frame.counts is not None
        d, seen, good = frame.rays
        cfg, n, k = self.markers, self._n, self._per_body
        true_pos, true_quat = frame.true_pos, frame.true_quat
        assert true_quat is not None
        out_pos, out_quat = true_pos.copy(), true_quat.copy()
        if good.any():
            if frame.noise is not None:
                blk, j = frame.noise
                d = d + blk[j] * self._cam_noise[:, None, None]
                d /= np.sqrt(np.einsum("cmi,cmi->cm", d, d))[..., None]
            a = self._normal_matrix(d, seen, frame.counts)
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
                r = _best_rotations(h)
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
