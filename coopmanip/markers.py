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

It costs more than the box tracker (every frame casts rays and fits poses, where the box tracker
defers unread frames), so it is an option: ``localisation="optitrack-markers"`` or a
:class:`MarkerConfig`.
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


class MarkerTracker(OptiTrack):
    """The tracker of cameras and markers (see the module docstring).

    Args:
        model: the scene's model.
        bodies: names of the tracked bodies; each gets a :func:`marker_set`.
        config: the cameras and markers; ``MarkerConfig()`` by default.
        seed: noise seed; ``None`` uses ``config.tracker.seed``.
        hands: hand bodies (one per robot, in robot order) to track too, each with an EE
            :func:`plate_set` (:attr:`MarkerConfig.ee_plates`); :attr:`hands` names them.

    After each frame, :attr:`last_frame` holds, per body, the markers each camera saw and the
    markers triangulated; :attr:`frames_seen` and :attr:`frames` count the frames each body was
    fitted in, and :meth:`pose_errors` gives each body's fitted pose against the simulator's at
    the frames' own times (since the last :meth:`reset`).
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
        super().__init__(model, [*bodies, *self.hands], inner, seed)
        self.markers = cfg
        self._unseen_reason = (f"fewer than {cfg.min_markers} of its markers seen by "
                               f"{cfg.min_cameras} or more cameras")
        self._model = model
        ids = [model.body(b).id for b in self.bodies]
        self._body_ids = ids
        n_main = len(self.bodies) - len(self.hands)
        self._sets = [marker_set(model, b, cfg.marker_height_m) for b in ids[:n_main]]
        self._sets += [plate_set(cfg.ee_plates[min(k, len(cfg.ee_plates) - 1)],
                                 cfg.ee_plate_height_m) for k in range(len(self.hands))]
        self._nm = [len(s) for s in self._sets]
        cams = cfg.cameras
        self._cam_pos = np.array([c.pos for c in cams], dtype=float)
        axis = np.array([c.look_at for c in cams], dtype=float) - self._cam_pos
        self._cam_axis = axis / np.linalg.norm(axis, axis=1, keepdims=True)
        self._cam_cos = np.cos(np.radians([c.fov_deg / 2.0 for c in cams]))
        self._cam_range = np.array([c.range_m for c in cams])
        self._cam_noise = np.radians([c.noise_deg for c in cams])
        n_all = sum(self._nm)
        self._local = np.array(self._sets)  # (bodies, 4, 3): every body carries four markers
        self._gid = np.zeros((len(cams), n_all), np.int32)
        self._hit = np.zeros((len(cams), n_all))
        self._ray_rng = np.random.default_rng([self._seed, 2])
        self.frames = 0
        self.frames_seen = [0] * self._n
        self.last_frame: list[dict] = []
        # per body: sum of squared position errors [m^2], the largest [m], sum of squared
        # rotation errors [rad^2], over its fitted frames
        self._err = np.zeros((self._n, 3))

    def reset(self, data: mujoco.MjData, seed: int | None = None) -> None:
        if seed is not None:
            self._ray_rng = np.random.default_rng([int(seed), 2])
        self.frames = 0
        self.frames_seen = [0] * self._n
        self._err = np.zeros((self._n, 3))
        super().reset(data, seed)

    def pose_errors(self) -> dict[str, dict[str, float | None]]:
        """Per body: the fraction of frames it got a pose in, and that pose's position error
        RMS and max [mm] and rotation error RMS [deg] against the simulator's pose at the
        frame's time."""
        out: dict[str, dict[str, float | None]] = {}
        for i, b in enumerate(self.bodies):
            k = self.frames_seen[i]
            e = self._err[i]
            out[b] = {"seen_fraction": k / max(self.frames, 1),
                      "pos_err_rms_mm": 1e3 * math.sqrt(e[0] / k) if k else None,
                      "pos_err_max_mm": 1e3 * e[1] if k else None,
                      "rot_err_rms_deg": math.degrees(math.sqrt(e[2] / k)) if k else None}
        return out

    def _sample(self, data: mujoco.MjData, t: float, lose: bool = True) -> None:
        kin = self._kin
        if self._free:
            pos, quat = kin.free_poses(kin.snapshot(data))
        else:
            pos, quat = kin.poses(data)
        meas_pos, meas_quat, fitted, frame = self._measure(data, pos, quat)
        vis, dropped = self._hidden(tuple(fitted), t, lose)
        if all(vis):
            vis = self._all
        self.frames += 1
        for i, v in enumerate(vis):
            if v:
                self.frames_seen[i] += 1
                dp = float(np.linalg.norm(meas_pos[i] - pos[i]))
                dq = min(1.0, abs(float(meas_quat[i] @ quat[i])))
                err = self._err[i]
                err[0] += dp * dp
                err[1] = max(err[1], dp)
                err[2] += (2.0 * math.acos(dq)) ** 2
        self.last_frame = frame
        self._queue.append(_Sample(t + self._latency, t, vis, dropped, None, kin, meas_pos,
                                   meas_quat, None))

    def _measure(self, data: mujoco.MjData, pos: np.ndarray, quat: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, list[bool], list[dict]]:
        """Per body: the measured position and orientation (the true pose where it is not
        fitted: unseen, it is never delivered), whether it was fitted, and what was seen.
        Vectorised over cameras, markers and bodies: it runs at the tracker's frame rate."""
        n, cfg = self._n, self.markers
        flat = np.empty((n, 9))
        for i in range(n):
            mujoco.mju_quat2Mat(flat[i], quat[i])
        rot = flat.reshape(n, 3, 3)
        local = self._local  # (bodies, markers per body, 3)
        world = (pos[:, None, :] + np.einsum("bij,bmj->bmi", rot, local)).reshape(-1, 3)
        nm = len(world)
        cam = self._cam_pos
        v = world[None, :, :] - cam[:, None, :]  # (cameras, markers, 3)
        dist = np.sqrt(np.einsum("cmi,cmi->cm", v, v))
        dirs = v / dist[..., None]
        inside = (np.einsum("cmi,ci->cm", dirs, self._cam_axis) >= self._cam_cos[:, None]) \
            & (dist <= self._cam_range[:, None])
        hit = self._hit
        gid = self._gid
        hit.fill(-1.0)
        gid.fill(-1)
        for c in np.flatnonzero(inside.any(axis=1)).tolist():
            mujoco.mj_multiRay(self._model, data, cam[c], dirs[c].ravel(), None, 1, -1, gid[c],
                               hit[c], None, nm, float(self._cam_range[c]))
        seen_by = inside & ((gid < 0) | (hit < 0) | (hit >= dist - cfg.clearance_m))
        # triangulate every marker two or more cameras see, each ray turned by its noise: the
        # point nearest the rays, sum_c (I - d d') x = sum_c (I - d d') p_c, all markers at once
        counts = seen_by.sum(axis=0)
        tri = np.full((nm, 3), np.nan)
        ok = counts >= cfg.min_cameras
        if ok.any():
            d = dirs[:, ok]
            noise = self._cam_noise
            if np.any(noise > 0.0):
                d = d + self._ray_rng.normal(size=d.shape) * noise[:, None, None]
                d /= np.linalg.norm(d, axis=2, keepdims=True)
            proj = np.eye(3) - d[..., :, None] * d[..., None, :]  # (cameras, markers, 3, 3)
            proj *= seen_by[:, ok].astype(float)[..., None, None]
            a = proj.sum(axis=0)
            b = np.einsum("cmij,cj->mi", proj, cam)
            # rays too close to parallel (their normal matrix near singular: a marker nearly in
            # line with the cameras that see it) fix no point: the marker is not triangulated
            good = np.linalg.eigvalsh(a)[:, 0] > 1e-4
            idx = np.flatnonzero(ok)[good]
            if idx.size:
                tri[idx] = np.linalg.solve(a[good], b[good][..., None])[..., 0]
        # a rigid-body fit (Kabsch) of every body with enough triangulated markers, batched
        k = self._nm[0]
        tri3 = tri.reshape(n, k, 3)
        w = np.isfinite(tri3[..., 0])
        fitted = (w.sum(axis=1) >= cfg.min_markers).tolist()
        out_pos, out_quat = pos.copy(), quat.copy()
        if any(fitted):
            wf = w.astype(float)
            tz = np.where(w[..., None], tri3, 0.0)
            cnt = np.maximum(wf.sum(axis=1), 1.0)[:, None]
            cl = (local * wf[..., None]).sum(axis=1) / cnt
            cw = (tz * wf[..., None]).sum(axis=1) / cnt
            h = np.einsum("bm,bmi,bmj->bij", wf, local - cl[:, None], tz - cw[:, None])
            u, _, vt = np.linalg.svd(h)
            det = np.linalg.det(np.matmul(vt.transpose(0, 2, 1), u.transpose(0, 2, 1)))
            fix = np.ones((n, 3))
            fix[:, 2] = np.where(det >= 0.0, 1.0, -1.0)
            r = np.matmul(vt.transpose(0, 2, 1) * fix[:, None, :], u.transpose(0, 2, 1))
            tvec = cw - np.einsum("bij,bj->bi", r, cl)
            q = np.empty(4)
            for i in range(n):
                if not fitted[i]:
                    continue
                out_pos[i] = tvec[i]
                mujoco.mju_mat2Quat(q, r[i].ravel())
                out_quat[i] = -q if q @ quat[i] < 0.0 else q
        frame = [{"body": self.bodies[i], "cameras_per_marker": counts[i * k:(i + 1) * k].tolist(),
                  "triangulated": int(w[i].sum())} for i in range(n)]
        return out_pos, out_quat, fitted, frame


__all__ = ["Camera", "MarkerConfig", "MarkerTracker", "marker_set", "paper_cameras"]
