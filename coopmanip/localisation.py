"""Localisation: ground truth, or a simulated optical tracker (OptiTrack-like).

The controllers read base (and EE) poses only from a :class:`Localiser`, never from the physics
state, unless the scene chooses ``'ground-truth'``. Two implementations:

- :class:`GroundTruth`: the body's exact pose now; always ``'tracked'``.
- :class:`OptiTrack`: marker-body poses sampled at ``rate_hz`` (default 120 Hz, as in the
  paper), delivered ``latency_s`` later, with Gaussian position and rotation noise, lost
  outside a capture volume (default 4.5 m x 3 m x 2.5 m centred on the world origin) and during
  scripted dropouts. While a body is unseen, an estimator bridges the gap by a constant body
  twist (fitted to the last samples, or odometry when given) and flags the pose ``'bridged'``;
  after ``max_loss_s`` without a measurement the pose is ``'lost'``.

Statuses: ``'tracked'`` (the newest delivered measurement saw the body), ``'bridged'`` (a
prediction, ``age_s <= max_loss_s``), ``'lost'`` (no measurement for longer than
``max_loss_s``, or never measured). Losing a body never raises mid-episode: the env reads
``status`` and stops safely; :meth:`Localiser.require` raises :class:`TrackingLost` for callers
that want an exception.

Cost: :meth:`OptiTrack.update` is called every physics step and returns after two float
comparisons unless a sample is due (that is, it only works at ``rate_hz``); deliveries are made
by the next read. It never writes to the caller's ``MjData``: poses at ``data.time`` are
computed from ``data.qpos`` in a private ``MjData`` (after ``mj_step``, ``data.xpos`` still
holds the pose of the previous step, which would add one physics step of unreported latency).
Bodies moved by a free joint alone need no kinematics: their poses are read from ``qpos``, as
``mj_kinematics`` computes them, and only for the frames that are read. :meth:`OptiTrack.estimate`
is cached until the time moves or the state changes.

Quaternions are ``(w, x, y, z)``, MuJoCo's order; positions and times are world-frame [m], [s].
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import mujoco
import numpy as np

from coopmanip.errors import ConfigError, InvalidState, TrackingLost, UnknownNameError, choices
from coopmanip.geometry import (
    quat_conj,
    quat_exp,
    quat_log,
    quat_mul,
    quat_right_matrix,
    quat_to_mat,
    se3_integrate,
    yaw_of_quat,
)
from coopmanip.validate import check_int, check_real

KINDS = ("ground-truth", "optitrack", "optitrack-markers")
STATUSES = ("tracked", "bridged", "lost")

# tolerance on time comparisons: data.time accumulates float steps [s]
_EPS_T = 1e-9


# ------------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class Dropout:
    """A scripted tracking loss: ``body`` is not seen for ``start_s <= t < start_s + duration_s``.

    Attributes:
        body: tracked body name (must be one of the localiser's bodies).
        start_s: simulation time at which the loss starts [s], >= 0.
        duration_s: length of the loss [s], > 0.
    """

    body: str
    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        if not isinstance(self.body, str) or not self.body:
            raise ConfigError(f"Dropout.body must be a non-empty body name, got {self.body!r}")
        check_real("Dropout", "start_s", self.start_s, 0.0, 1e9, unit="[s]")
        check_real("Dropout", "duration_s", self.duration_s, 0.0, 1e9, lo_open=True, unit="[s]")

    @property
    def end_s(self) -> float:
        """End of the loss [s] (exclusive)."""
        return self.start_s + self.duration_s


@dataclass(frozen=True)
class TrackerConfig:
    """The simulated optical tracker. Defaults follow the paper's OptiTrack set-up.

    Attributes:
        rate_hz: sample rate [Hz], in (0, 2000].
        latency_s: delay from sampling to delivery [s], in [0, 1].
        pos_noise_m: standard deviation of the position noise, per axis [m], in [0, 0.1].
        rot_noise_deg: standard deviation of the rotation-noise angle (about a uniformly random
            axis) [deg], in [0, 10].
        volume: capture volume as world ``((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi))`` [m]; a
            body whose origin is outside it is not seen. The default is the paper's 3 m x 4.5 m
            floor area, 2.5 m high, centred on the world origin, its long side along x (the line
            on which the preset scenes place their robots).
        dropouts: scripted losses, :class:`Dropout` each.
        frame_loss: the fraction of frames in which each body is not seen, each body and frame
            drawn independently (a marker occluded for a frame), in [0, 0.5]; drawn from a
            stream of its own, so that the noise stays the same at any loss rate.
        max_loss_s: how long a body may go unseen before its pose is ``'lost'`` (before that it
            is ``'bridged'``) [s], in (0, 60].
        velocity_window_s: span of the newest samples fitted for the bridging twist [s], at
            least two sample periods, at most 2 s.
        seed: default seed of the noise generator (a localiser's ``seed`` argument overrides).
    """

    rate_hz: float = 120.0
    latency_s: float = 0.005
    pos_noise_m: float = 0.0003
    rot_noise_deg: float = 0.1
    volume: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
        (-2.25, 2.25), (-1.5, 1.5), (0.0, 2.5))
    dropouts: tuple[Dropout, ...] = ()
    frame_loss: float = 0.0
    max_loss_s: float = 1.0
    velocity_window_s: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        o = "TrackerConfig"
        check_real(o, "rate_hz", self.rate_hz, 0.0, 2000.0, lo_open=True, unit="[Hz]")
        check_real(o, "latency_s", self.latency_s, 0.0, 1.0, unit="[s]")
        check_real(o, "pos_noise_m", self.pos_noise_m, 0.0, 0.1, unit="[m]")
        check_real(o, "rot_noise_deg", self.rot_noise_deg, 0.0, 10.0, unit="[deg]")
        check_real(o, "max_loss_s", self.max_loss_s, 0.0, 60.0, lo_open=True, unit="[s]")
        check_real(o, "frame_loss", self.frame_loss, 0.0, 0.5, unit="(fraction of frames)")
        period = 1.0 / float(self.rate_hz)
        check_real(o, "velocity_window_s", self.velocity_window_s, 2 * period, 2.0,
                     unit="[s] (2 sample periods .. 2 s)")
        vol = self.volume
        if not (isinstance(vol, tuple) and len(vol) == 3
                and all(isinstance(p, tuple) and len(p) == 2 for p in vol)):
            raise ConfigError(f"{o}.volume must be ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi)) "
                              f"[m] as tuples, got {vol!r}")
        for axis, (lo, hi) in zip("xyz", vol, strict=True):
            lo_v = check_real(o, f"volume[{axis}]", lo, unit="[m]")
            hi_v = check_real(o, f"volume[{axis}]", hi, unit="[m]")
            if not lo_v < hi_v:
                raise ConfigError(f"{o}.volume[{axis}] = {(lo, hi)!r}: allowed lo < hi [m]")
        if not isinstance(self.dropouts, tuple) or not all(
                isinstance(d, Dropout) for d in self.dropouts):
            raise ConfigError(f"{o}.dropouts must be a tuple of Dropout, got {self.dropouts!r}")
        check_int(o, "seed", self.seed, 0)


# ------------------------------------------------------------------------------------------
# estimates


@dataclass(frozen=True)
class PoseEstimate:
    """One body's estimated pose.

    Attributes:
        pos: position, world frame [m], shape (3,).
        quat: orientation ``(w, x, y, z)``, shape (4,).
        yaw: heading about world z [rad], in (-pi, pi].
        time_s: simulation time of the newest measurement behind the estimate [s]
            (``nan`` if never measured).
        age_s: now minus ``time_s`` [s] (includes the latency when tracked).
        status: ``'tracked'`` (``pos``/``quat`` are that measurement, i.e. the pose at
            ``time_s``), ``'bridged'`` (predicted to now) or ``'lost'`` (the prediction held
            at ``time_s + max_loss_s``; ``nan`` if the body was never measured).
        reason: why the body is unseen (``'outside capture volume'``, ``'scripted dropout'``,
            ``'frame lost'`` (:attr:`TrackerConfig.frame_loss`),
            ``'never measured'`` with one of those); empty while tracked.
    """

    pos: np.ndarray
    quat: np.ndarray
    yaw: float
    time_s: float
    age_s: float
    status: str
    reason: str = ""

    @property
    def planar(self) -> np.ndarray:
        """``(x, y, yaw)`` [m, m, rad], shape (3,): the pose the base controllers use."""
        return np.array([self.pos[0], self.pos[1], self.yaw])

    @property
    def ok(self) -> bool:
        """True unless the pose is ``'lost'``."""
        return self.status != "lost"


def _make_estimate(pos: np.ndarray, quat: np.ndarray, time_s: float, age_s: float,
                   status: str, reason: str = "") -> PoseEstimate:
    p = np.array(pos, dtype=float)
    q = np.array(quat, dtype=float)
    p.setflags(write=False)
    q.setflags(write=False)
    return PoseEstimate(p, q, yaw_of_quat(q), float(time_s), float(age_s), status, reason)


@runtime_checkable
class Localiser(Protocol):
    """What the env and controllers see of localisation."""

    kind: str
    bodies: tuple[str, ...]

    def update(self, data: mujoco.MjData) -> None:
        """Advance to ``data.time``; call after every physics step, or every few (cheap)."""

    def estimate(self, name: str) -> PoseEstimate:
        """The current estimate of body ``name``."""

    def require(self, name: str) -> PoseEstimate:
        """As :meth:`estimate`, but raise :class:`TrackingLost` if the body is lost."""

    def reset(self, data: mujoco.MjData, seed: int | None = None) -> None:
        """Start over at ``data.time`` (episode start)."""

    def set_odometry(self, name: str, twist: np.ndarray | None) -> None:
        """Body twist to bridge losses with, or ``None`` to fit one from the samples."""


# ------------------------------------------------------------------------------------------
# implementations


def _body_ids(model: mujoco.MjModel, bodies: object) -> tuple[tuple[str, ...], np.ndarray]:
    if isinstance(bodies, str) or not hasattr(bodies, "__iter__"):
        raise ConfigError(f"bodies must be a sequence of body names, got {bodies!r}")
    names = tuple(bodies)
    if not names:
        raise ConfigError("bodies must name at least one body to track")
    if len(set(names)) != len(names):
        raise ConfigError(f"bodies must be distinct, got {names!r}")
    valid = [model.body(i).name for i in range(model.nbody)]
    ids = []
    for n in names:
        if not isinstance(n, str) or n not in valid:
            raise UnknownNameError("body", n, [v for v in valid if v])
        ids.append(model.body(n).id)
    return names, np.array(ids, dtype=int)


def _check_twist(twist: object) -> np.ndarray | None:
    if twist is None:
        return None
    t = np.asarray(twist, dtype=float)
    if t.shape != (6,) or not np.all(np.isfinite(t)):
        raise InvalidState("odometry twist must be 6 finite numbers (vx, vy, vz, wx, wy, wz) "
                           f"in the body frame [m/s, rad/s], got {twist!r}")
    return t


def _chain_model(model: mujoco.MjModel, ids: np.ndarray
                 ) -> tuple[mujoco.MjModel, np.ndarray, np.ndarray, np.ndarray] | None:
    """A model of only the kinematic chains from the world to bodies ``ids``: the same body
    frames, joints and mocap bodies, so that its ``mj_kinematics`` gives those bodies' poses
    bit for bit (checked here), for a fraction of the whole scene's cost. Returns it with the
    qpos and mocap indices (into the full model's) to fill its qpos / mocap from, and the
    bodies' ids in it; None if it cannot be built or does not match."""
    keep: set[int] = set()
    for b in ids.tolist():
        while b != 0:
            keep.add(b)
            b = int(model.body_parentid[b])
    try:
        spec = mujoco.MjSpec()
        spec.compiler.degree = False
        made = {0: spec.worldbody}
        for b in sorted(keep):  # a parent's id is smaller than its children's
            body = made[int(model.body_parentid[b])].add_body(
                name=f"b{b}", pos=model.body_pos[b], quat=model.body_quat[b])
            body.mocap = bool(model.body_mocapid[b] >= 0)
            body.mass, body.inertia, body.explicitinertial = 1.0, [1.0, 1.0, 1.0], True
            for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
                joint = body.add_joint(name=f"j{j}", type=mujoco.mjtJoint(model.jnt_type[j]),
                                       axis=model.jnt_axis[j], pos=model.jnt_pos[j])
                joint.ref = float(model.qpos0[model.jnt_qposadr[j]])
            made[b] = body
        chain = spec.compile()
    except Exception:  # an unusual model: keep the whole scene's kinematics
        return None
    size = {mujoco.mjtJoint.mjJNT_FREE: 7, mujoco.mjtJoint.mjJNT_BALL: 4}
    qsrc = np.zeros(chain.nq, dtype=np.intp)
    for j in range(chain.njnt):
        k = int(chain.joint(j).name[1:])  # "j<id in model>"
        n = size.get(mujoco.mjtJoint(model.jnt_type[k]), 1)
        a, a0 = int(chain.jnt_qposadr[j]), int(model.jnt_qposadr[k])
        qsrc[a:a + n] = np.arange(a0, a0 + n)
    msrc = np.zeros(chain.nmocap, dtype=np.intp)
    for b in range(1, chain.nbody):
        if chain.body_mocapid[b] >= 0:
            msrc[chain.body_mocapid[b]] = model.body_mocapid[int(chain.body(b).name[1:])]
    cids = np.array([chain.body(f"b{b}").id if b else 0 for b in ids.tolist()], dtype=int)
    # same poses, bit for bit, on random states (quaternions not normalised included)
    full, part = mujoco.MjData(model), mujoco.MjData(chain)
    rng = np.random.default_rng(0)
    for _ in range(8):
        full.qpos[:] = rng.normal(size=model.nq)
        full.mocap_pos[:] = rng.normal(size=full.mocap_pos.shape)
        full.mocap_quat[:] = rng.normal(size=full.mocap_quat.shape)
        part.qpos[:] = full.qpos[qsrc]
        part.mocap_pos[:] = full.mocap_pos[msrc]
        part.mocap_quat[:] = full.mocap_quat[msrc]
        mujoco.mj_kinematics(model, full)
        mujoco.mj_kinematics(chain, part)
        if (full.xpos[ids].tobytes() != part.xpos[cids].tobytes()
                or full.xquat[ids].tobytes() != part.xquat[cids].tobytes()):
            return None
    return chain, qsrc, msrc, cids


class _PrivateKinematics:
    """Poses at ``data.time`` from ``data.qpos``, without touching the caller's MjData: by
    the kinematics of the tracked bodies' chains alone (:func:`_chain_model`), and for free
    bodies (``free_pos_adr`` not None) also straight from a copy of ``qpos``."""

    def __init__(self, model: mujoco.MjModel, ids: np.ndarray) -> None:
        self._full = model
        chain = _chain_model(model, ids)
        if chain is None:
            chain = (model, np.arange(model.nq), np.arange(model.nmocap), ids)
        self._model, self._qsrc, self._msrc, self._ids = chain
        self._data = mujoco.MjData(self._model)
        # array views into MjData memory stay valid while the MjData lives; caching them saves
        # the binding's property lookups, which cost more than the kinematics of a small scene
        self._qpos = self._data.qpos
        self._xpos = self._data.xpos
        self._xquat = self._data.xquat
        self._mocap_pos = self._data.mocap_pos
        self._mocap_quat = self._data.mocap_quat
        self._mocap = self._model.nmocap > 0
        self._src: tuple[mujoco.MjData, np.ndarray] | None = None
        # qpos addresses of the bodies' positions (n, 3) and quaternions (n, 4), if every body is
        # moved by a free joint alone: mj_kinematics copies such a body's pose from qpos after
        # normalising the quaternions in qpos, so the kinematics is not needed
        free = mujoco.mjtJoint.mjJNT_FREE
        adr = []
        for b in ids.tolist():
            j = int(model.body_jntadr[b])
            if model.body_jntnum[b] != 1 or model.jnt_type[j] != free:
                break
            adr.append(int(model.jnt_qposadr[j]))
        else:
            q0 = np.array(adr, dtype=np.intp)[:, None]
            self.free_pos_adr: np.ndarray | None = q0 + np.arange(3)
            self.free_quat_adr: np.ndarray | None = q0 + np.arange(3, 7)
            self.free_qpos0 = tuple(adr)  # where each body's (x, y, z) starts in qpos
            return
        self.free_pos_adr = self.free_quat_adr = None
        self.free_qpos0 = ()

    def _qpos_of(self, data: mujoco.MjData) -> np.ndarray:
        src = self._src
        if src is None or src[0] is not data:
            src = self._src = (data, data.qpos)
        return src[1]

    def poses(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 3) [m] and orientations (n, 4) wxyz of the bodies, fresh copies."""
        self._qpos_of(data).take(self._qsrc, out=self._qpos)
        if self._mocap:
            data.mocap_pos.take(self._msrc, axis=0, out=self._mocap_pos)
            data.mocap_quat.take(self._msrc, axis=0, out=self._mocap_quat)
        mujoco.mj_kinematics(self._model, self._data)
        return self._xpos.take(self._ids, axis=0), self._xquat.take(self._ids, axis=0)

    def snapshot(self, data: mujoco.MjData) -> list[float]:
        """``data.qpos`` as a list (for :meth:`free_poses`): with free bodies, body i's world
        position ``(x, y, z)`` [m] starts at ``free_qpos0[i]``."""
        return self._qpos_of(data).tolist()

    def free_poses(self, qpos: list[float]) -> tuple[np.ndarray, np.ndarray]:
        """Free bodies only: as :meth:`poses`, from a :meth:`snapshot`, bit for bit as
        ``mj_kinematics`` computes them: it normalises the quaternions in qpos
        (``mj_normalizeQuat``), copies free bodies' poses from there and normalises the copied
        quaternion again, which leaves a normalised quaternion unchanged."""
        assert self.free_pos_adr is not None and self.free_quat_adr is not None
        q = np.array(qpos, dtype=np.float64)
        mujoco.mj_normalizeQuat(self._full, q)
        return q.take(self.free_pos_adr), q.take(self.free_quat_adr)


class GroundTruth:
    """Exact poses now, always ``'tracked'`` with ``age_s = 0``.

    Args:
        model: the scene's model.
        bodies: names of the bodies to localise.
    """

    kind = "ground-truth"

    def __init__(self, model: mujoco.MjModel, bodies: tuple[str, ...] | list[str]) -> None:
        self.bodies, ids = _body_ids(model, bodies)
        self._index = {n: i for i, n in enumerate(self.bodies)}
        self._kin = _PrivateKinematics(model, ids)
        self._data: mujoco.MjData | None = None
        self._cache_t = math.nan
        self._pos = np.full((len(ids), 3), math.nan)
        self._quat = np.full((len(ids), 4), math.nan)

    def update(self, data: mujoco.MjData) -> None:
        self._data = data
        self._cache_t = math.nan  # the state may have changed even if the time did not

    def reset(self, data: mujoco.MjData, seed: int | None = None) -> None:
        self._data = data
        self._cache_t = math.nan

    def set_odometry(self, name: str, twist: np.ndarray | None) -> None:
        self._idx(name)
        _check_twist(twist)  # accepted and ignored: ground truth needs no bridging

    def _idx(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise UnknownNameError("tracked body", name, self.bodies) from None

    def estimate(self, name: str) -> PoseEstimate:
        i = self._idx(name)
        data = self._data
        if data is None:
            return _make_estimate(np.full(3, math.nan), np.full(4, math.nan), math.nan, math.nan,
                                  "lost", "never measured")
        if data.time != self._cache_t:  # kinematics once per instant, however many bodies
            self._pos, self._quat = self._kin.poses(data)
            self._cache_t = data.time
        return _make_estimate(self._pos[i], self._quat[i], data.time, 0.0, "tracked")

    def require(self, name: str) -> PoseEstimate:
        est = self.estimate(name)
        if est.status == "lost":
            raise TrackingLost(f"body {name!r} has no pose: update(data) was never called")
        return est


@dataclass
class _Bridge:
    """Per-body state of a prediction through a gap."""

    pos: np.ndarray
    quat: np.ndarray
    t: float  # time the prediction is valid at [s]
    v_body: np.ndarray = field(default_factory=lambda: np.zeros(3))
    w_body: np.ndarray = field(default_factory=lambda: np.zeros(3))


class _Sample:
    """One tracker frame: every body's measured pose at time ``t``.

    The work of a frame that nobody reads is put off until it is read (:meth:`measured`): most
    frames are never read by a controller. The noise is added on first read, fixed at sampling
    time by its index in the drawn stream, so the result does not depend on when (or whether)
    it is read. For free bodies the poses wait too: the frame keeps ``qpos``.
    """

    __slots__ = ("due", "t", "vis", "dropped", "_qpos", "_kin", "_pos", "_quat", "_noise",
                 "_views")

    def __init__(self, due: float, t: float, vis: tuple[bool, ...], dropped: tuple[int, ...],
                 qpos: list[float] | None, kin: _PrivateKinematics,
                 pos: np.ndarray | None, quat: np.ndarray | None,
                 noise: tuple[np.ndarray, np.ndarray, int] | None) -> None:
        self.due = due  # delivery time [s]
        self.t = t  # measurement time [s]
        self.vis = vis  # body seen
        self.dropped = dropped  # body hidden by a dropout: 1 scripted, 2 a random frame loss
        self._qpos = qpos  # free bodies: qpos at t, until measured() reads the poses from it
        self._kin = kin
        self._pos = pos  # (n, 3) [m], true until measured() adds the noise (a copy of our own)
        self._quat = quat  # (n, 4) wxyz, likewise
        self._noise = noise  # (position noise batch, rotation noise batch, index) or None
        self._views: list[tuple[np.ndarray, np.ndarray, float]] | None = None

    def measured(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured positions (n, 3) [m] and orientations (n, 4) wxyz."""
        if self._qpos is not None:
            self._pos, self._quat = self._kin.free_poses(self._qpos)
            self._qpos = None
        assert self._pos is not None and self._quat is not None
        if self._noise is not None:
            npos, nrot, k = self._noise
            self._pos += npos[k]
            self._quat = (nrot[k] @ self._quat[:, :, None])[:, :, 0]
            self._noise = None
        return self._pos, self._quat

    def views(self) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """Per body: measured position (3,) [m], orientation (4,) and yaw [rad], read-only."""
        views = self._views
        if views is None:
            pos, quat = self.measured()
            # frozen from now on: the views are shared by every estimate made from this frame
            pos.setflags(write=False)
            quat.setflags(write=False)
            yaws = [yaw_of_quat(q) for q in quat.tolist()]
            views = self._views = list(zip(pos, quat, yaws))
        return views


# PoseEstimate(...) without the frozen dataclass's __init__ (one object.__setattr__ per field
# costs as much as the rest of an estimate): _new(PoseEstimate), then _setattr(est, "__dict__",
# {every field})
_new = object.__new__
_setattr = object.__setattr__


# noise is drawn for this many frames at a time: one numpy call per frame costs more than the
# rest of a frame's work
_NOISE_BATCH = 128

class OptiTrack:
    """A simulated optical tracker with a gap-bridging estimator.

    Args:
        model: the scene's model.
        bodies: names of the marker bodies (bases, EEs).
        config: the tracker; ``TrackerConfig()`` by default.
        seed: noise seed; ``None`` uses ``config.seed``.

    Call :meth:`reset` at the episode start (a first :meth:`update` does it if you did not),
    :meth:`update` after every physics step (or every few), :meth:`estimate` whenever a
    controller needs a pose.
    """

    kind = "optitrack"

    def __init__(self, model: mujoco.MjModel, bodies: tuple[str, ...] | list[str],
                 config: TrackerConfig | None = None, seed: int | None = None) -> None:
        cfg = TrackerConfig() if config is None else config
        if not isinstance(cfg, TrackerConfig):
            raise ConfigError(f"config must be a TrackerConfig, got {cfg!r}")
        self.config = cfg
        self.bodies, ids = _body_ids(model, bodies)
        self._index = {n: i for i, n in enumerate(self.bodies)}
        for d in cfg.dropouts:
            if d.body not in self._index:
                raise ConfigError(f"Dropout.body = {d.body!r} is not a tracked body; valid: "
                                  f"{choices(self.bodies)}")
        self._n = len(self.bodies)
        self._kin = _PrivateKinematics(model, ids)
        self._free = self._kin.free_pos_adr is not None
        self._period = 1.0 / cfg.rate_hz
        self._latency = cfg.latency_s
        self._rot_sigma = math.radians(cfg.rot_noise_deg)
        self._noisy = cfg.pos_noise_m > 0.0 or self._rot_sigma > 0.0
        self._volume = tuple((float(lo), float(hi)) for lo, hi in cfg.volume)
        self._bounds = tuple(v for lo_hi in self._volume for v in lo_hi)  # x_lo, x_hi, y_lo, ...
        self._pos_starts = tuple(range(0, 3 * self._n, 3))
        self._dropouts = tuple((self._index[d.body], d.start_s, d.end_s) for d in cfg.dropouts)
        self._none = (False,) * self._n
        self._all = (True,) * self._n
        hist = int(math.ceil(cfg.velocity_window_s * cfg.rate_hz)) + 2
        self._hist: deque[_Sample] = deque(maxlen=hist)
        self._queue: deque[_Sample] = deque()  # sampled, not delivered yet
        self._queue_max = hist + int(math.ceil(cfg.latency_s * cfg.rate_hz)) + 2
        self._seed = int(cfg.seed if seed is None else seed)
        self._rng = np.random.default_rng(self._seed)
        self._loss = float(cfg.frame_loss)
        self._loss_rng = np.random.default_rng([self._seed, 1])
        self._noise_k = _NOISE_BATCH
        self._odometry: list[np.ndarray | None] = [None] * self._n
        self._bridge: list[_Bridge | None] = [None] * self._n
        self._last: list[_Sample | None] = [None] * self._n
        self._seen: tuple[bool, ...] = self._none
        self._latest: _Sample | None = None
        # body name -> (self._now, estimate); emptied whenever anything but the time changes
        self._cache: dict[str, tuple[float, PoseEstimate]] = {}
        self._ready = False
        #: why a body the volume (or, for a subclass, the cameras) left out is unseen
        self._unseen_reason = "outside capture volume"
        self._now = -math.inf
        self._next_sample = math.inf
        self._next_event = -math.inf

    # -- public ------------------------------------------------------------------------------

    def reset(self, data: mujoco.MjData, seed: int | None = None) -> None:
        """Empty the queue and history; reseed if ``seed`` is given (``None`` keeps the stream,
        as Gymnasium's ``reset`` does). A first measurement at ``data.time`` is delivered at
        once, as if the tracker had been running before the episode began."""
        if seed is not None:
            self._seed = int(seed)
            self._rng = np.random.default_rng(self._seed)
            self._loss_rng = np.random.default_rng([self._seed, 1])
            self._noise_k = _NOISE_BATCH  # drop noise drawn from the old stream
        n = self._n
        t = float(data.time)
        self._queue.clear()
        self._hist.clear()
        self._cache.clear()
        self._last = [None] * n
        self._seen = self._none
        self._bridge = [None] * n
        self._odometry = [None] * n
        self._now = t
        self._ready = True
        # the reset frame stands for the tracker having run before the episode: never lost at
        # random (a scripted dropout or the volume may still hide a body there)
        self._sample(data, t, lose=False)
        self._deliver(self._queue.popleft())
        # next sample on the nominal grid k / rate_hz strictly after t
        self._next_sample = (math.floor(t / self._period + _EPS_T) + 1) * self._period
        self._next_event = self._next_sample - _EPS_T

    def update(self, data: mujoco.MjData) -> None:
        """Advance to ``data.time``: take a sample if one is due; those whose latency has
        passed are delivered (in order, by the next read: :meth:`estimate`, :meth:`require`,
        :meth:`set_odometry`). Returns at once otherwise.

        Meant to be called after every physics step; it may be called less often (e.g. after
        a chunk of steps). A sample is then taken of the state at the call, time-stamped
        ``data.time``, if a sample time on the ``rate_hz`` grid has passed since the previous
        call (one per call: further grid points in the gap are skipped, as the states at them
        are gone)."""
        t = data.time
        if self._now <= t < self._next_event:
            self._now = t
            return
        self._advance(data, t)

    def estimate(self, name: str) -> PoseEstimate:
        """The current estimate of body ``name``: the same object until the time moves or a
        delivery, :meth:`reset` or :meth:`set_odometry` changes it (controllers read each pose
        several times per control step)."""
        now = self._now
        q = self._queue
        if q and q[0].due <= now + _EPS_T:
            self._deliver_due()
        hit = self._cache.get(name)
        if hit is not None and hit[0] == now:
            return hit[1]
        i = self._index.get(name)
        if i is None:
            raise UnknownNameError("tracked body", name, self.bodies)
        last = self._last[i]
        if last is not None and self._seen[i]:
            pos, quat, yaw = (last._views or last.views())[i]
            t_last = last.t
            est = _new(PoseEstimate)
            _setattr(est, "__dict__", {"pos": pos, "quat": quat, "yaw": yaw, "time_s": t_last,
                                       "age_s": now - t_last, "status": "tracked",
                                       "reason": ""})
        else:
            est = self._unseen_estimate(i)
        self._cache[name] = (now, est)
        return est

    def require(self, name: str) -> PoseEstimate:
        est = self.estimate(name)
        if est.status == "lost":
            raise TrackingLost(
                f"tracked body {name!r} is lost ({est.reason}): no measurement for "
                f"{est.age_s:.3f} s > max_loss_s = {self.config.max_loss_s:g} s")
        return est

    def set_odometry(self, name: str, twist: np.ndarray | None) -> None:
        """Bridge losses of ``name`` with this body twist ``(vx, vy, vz, wx, wy, wz)`` in the
        body frame [m/s, rad/s], shape (6,), from now on (e.g. the commanded base twist);
        ``None`` goes back to the twist fitted to the last samples. Piecewise-constant twists
        are integrated exactly if set when they change; setting the twist already in force
        changes nothing (callers may set it at every control step)."""
        i = self._idx(name)
        tw = _check_twist(twist)
        old = self._odometry[i]
        same = old is None if tw is None else (old is not None and np.array_equal(tw, old))
        if same:  # the twist already in force: nothing to switch, the estimates stay valid
            return
        self._deliver_due()
        last = self._last[i]
        if self._bridge[i] is not None and not self._seen[i] and last is not None:
            # integrate the old twist up to now before switching
            self._advance_bridge(i, min(self._now, last.t + self.config.max_loss_s))
        self._odometry[i] = tw
        self._cache.clear()

    # -- internals ---------------------------------------------------------------------------

    def _idx(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise UnknownNameError("tracked body", name, self.bodies) from None

    def _unseen_estimate(self, i: int) -> PoseEstimate:
        """The estimate of body i while the newest delivered frame did not see it."""
        last, latest = self._last[i], self._latest
        reason = ""
        if latest is not None and not latest.vis[i]:
            reason = ("frame lost" if latest.dropped[i] == 2 else "scripted dropout"
                      if latest.dropped[i] else self._unseen_reason)
        if last is None:
            return _make_estimate(np.full(3, math.nan), np.full(4, math.nan), math.nan, math.nan,
                                  "lost", f"never measured ({reason})" if reason else
                                  "never measured")
        t_last = last.t
        age = self._now - t_last
        lost = age > self.config.max_loss_s + _EPS_T
        br = self._advance_bridge(i, min(self._now, t_last + self.config.max_loss_s))
        return _make_estimate(br.pos, br.quat, t_last, age, "lost" if lost else "bridged",
                              reason)

    def _advance(self, data: mujoco.MjData, t: float) -> None:
        if not self._ready:
            self.reset(data)
            return
        if t < self._now - _EPS_T:
            raise InvalidState(f"data.time went backwards ({t:g} s < {self._now:g} s); call "
                               "reset(data) when the simulation restarts")
        self._now = t
        if t >= self._next_sample - _EPS_T:
            self._sample(data, t)
            # one sample per call: a physics step longer than the period skips grid points
            self._next_sample = (math.floor(t / self._period + _EPS_T) + 1) * self._period
            self._next_event = self._next_sample - _EPS_T
            if len(self._queue) > self._queue_max:
                self._deliver_due()  # nobody reads: keep the queue short

    def _deliver_due(self) -> None:
        """Deliver the samples whose delivery time has passed, in order. Deliveries wait for
        the next read (they do not depend on when they are made): a reader sees the same as
        if each had been made in the update() at which it fell due."""
        q = self._queue
        lim = self._now + _EPS_T
        if not q or q[0].due > lim:
            return
        all_seen, hist = self._all, self._hist
        newest = None  # the newest of a run of frames that saw every body, as every body did
        while q and q[0].due <= lim:
            item = q.popleft()
            if item.vis is all_seen and self._seen is all_seen:
                # what _deliver does, once per run for _last / _latest
                hist.append(item)
                newest = item
                continue
            if newest is not None:
                self._last, self._latest, newest = [newest] * self._n, newest, None
            self._deliver(item)
        if newest is not None:
            self._last, self._latest = [newest] * self._n, newest
        self._cache.clear()

    def _draw_noise(self) -> None:
        cfg, n, b = self.config, self._n, _NOISE_BATCH
        self._npos = self._rng.normal(0.0, cfg.pos_noise_m, (b, n, 3))
        axis = self._rng.normal(size=(b, n, 3))
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        angle = self._rng.normal(0.0, self._rot_sigma, (b, n, 1))
        # q (x) dq = M(dq) q, so a frame's rotation noise is one batched matmul (of C-ordered
        # matrices, as numpy's matmul computes them through BLAS)
        self._nrot = quat_right_matrix(quat_exp(axis * angle), out=np.empty((b, n, 4, 4)))
        self._noise_k = 0

    def _sample(self, data: mujoco.MjData, t: float, lose: bool = True) -> None:
        """Take the frame at ``t`` into the queue (``lose``: its random frame loss applies)."""
        kin = self._kin
        if self._free:
            # free bodies: positions straight from qpos, orientations when (if) the frame is read
            qpos = p = kin.snapshot(data)
            pos = quat = None
            starts = kin.free_qpos0
        else:
            pos, quat = kin.poses(data)
            p = pos.ravel().tolist()
            qpos = None
            starts = self._pos_starts
        xl, xh, yl, yh, zl, zh = self._bounds
        seen = []
        for k in starts:
            seen.append(xl <= p[k] <= xh and yl <= p[k + 1] <= yh and zl <= p[k + 2] <= zh)
        vis, dropped = self._hidden(self._all if all(seen) else tuple(seen), t, lose)
        noise = None
        if self._noisy:
            if self._noise_k >= _NOISE_BATCH:
                self._draw_noise()
            # drawn for every body every frame, so that the stream does not depend on which
            # bodies are visible or which frames are read
            noise = (self._npos, self._nrot, self._noise_k)
            self._noise_k += 1
        self._queue.append(_Sample(t + self._latency, t, vis, dropped, qpos, kin, pos, quat,
                                   noise))

    def _hidden(self, vis: tuple[bool, ...], t: float, lose: bool
                ) -> tuple[tuple[bool, ...], tuple[int, ...]]:
        """``vis`` (per body, seen by the tracker's sensors at ``t``) less the bodies a
        scripted dropout hides and, with ``lose``, those lost at random in this frame; and per
        body why it is hidden (1 / True: a dropout, 2: lost at random, False: not hidden)."""
        return self._apply_hidden(vis, t, self._draw_loss(lose))

    def _draw_loss(self, lose: bool) -> list[bool] | None:
        """A frame's random losses, per body (drawn, in frame order, if ``lose`` and the
        tracker loses frames; ``None``: none lost)."""
        if lose and self._loss > 0.0:
            lost = (self._loss_rng.random(self._n) < self._loss).tolist()
            if any(lost):
                return lost
        return None

    def _apply_hidden(self, vis: tuple[bool, ...], t: float, lost: list[bool] | None
                      ) -> tuple[tuple[bool, ...], tuple[int, ...]]:
        """:meth:`_hidden` with the frame's random losses ``lost`` already drawn."""
        dropped: tuple[int, ...] = self._none
        if self._dropouts:
            drop = [False] * self._n
            for i, start, end in self._dropouts:
                if start <= t + _EPS_T < end:
                    drop[i] = True
            if any(drop):
                dropped = tuple(drop)
                vis = tuple([a and not b for a, b in zip(vis, dropped, strict=True)])
        if lost is not None:
            # 2: lost at random (1, True: a scripted dropout)
            dropped = tuple([a or (2 if b else False) for a, b in zip(dropped, lost, strict=True)])
            vis = tuple([a and not b for a, b in zip(vis, lost, strict=True)])
        return vis, dropped

    def _deliver(self, item: _Sample) -> None:
        vis = item.vis
        seen = self._seen
        if vis is not seen and vis != seen:
            for i in range(self._n):
                if seen[i] and not vis[i]:
                    self._start_bridge(i)
                elif vis[i] and not seen[i]:
                    self._bridge[i] = None
            self._seen = vis
        if vis is self._all:
            self._last = [item] * self._n
        else:
            for i in range(self._n):
                if vis[i]:
                    self._last[i] = item
        self._latest = item
        self._hist.append(item)

    def _start_bridge(self, i: int) -> None:
        """Fit a constant body twist to body i's samples in the velocity window."""
        last = self._last[i]
        assert last is not None
        t_last = last.t
        p_meas, q_meas = last.measured()
        q_last = q_meas[i].copy()
        br = _Bridge(p_meas[i].copy(), q_last, t_last)
        lo = t_last - self.config.velocity_window_s - _EPS_T
        rows = [s for s in self._hist if s.t >= lo and s.vis[i]]
        if len(rows) >= 2:
            ts = np.array([s.t for s in rows]) - t_last
            meas = [s.measured() for s in rows]
            ps = np.array([p[i] for p, _ in meas])
            qs = np.array([q[i] for _, q in meas])
            # orientations relative to the newest sample, as body-frame rotation vectors
            rs = quat_log(quat_mul(quat_conj(q_last)[None, :], qs))
            tm = ts.mean()
            dt = ts - tm
            denom = float(dt @ dt)
            if denom > 0.0:
                v_world = (dt @ (ps - ps.mean(axis=0))) / denom
                w_body = (dt @ (rs - rs.mean(axis=0))) / denom
                # the fitted lines evaluated at t_last smooth the anchor pose
                br.pos = ps.mean(axis=0) - v_world * tm
                r0 = rs.mean(axis=0) - w_body * tm
                quat = quat_mul(q_last, quat_exp(r0))
                br.quat = quat / np.linalg.norm(quat)
                # the slope is the velocity at the window's mid-time tm < 0, where the body
                # frame was R_mid = R_last exp(w tm): v_body = exp(-w tm) R_last^T v_world, so
                # that arcs are predicted as arcs
                br.v_body = quat_to_mat(quat_exp(-w_body * tm)) @ (quat_to_mat(br.quat).T @ v_world)
                br.w_body = w_body
        self._bridge[i] = br

    def _advance_bridge(self, i: int, t: float) -> _Bridge:
        br = self._bridge[i]
        assert br is not None, "a body unseen after being seen always has a bridge"
        tau = t - br.t
        if tau > 0.0:
            odo = self._odometry[i]
            v, w = (br.v_body, br.w_body) if odo is None else (odo[:3], odo[3:])
            br.pos, br.quat = se3_integrate(br.pos, br.quat, v, w, tau)
            br.t = t
        return br


def make_localiser(kind_or_config: object, model: mujoco.MjModel,
                   bodies: tuple[str, ...] | list[str], seed: int | None = None,
                   hands: tuple[str, ...] | list[str] = ()) -> GroundTruth | OptiTrack:
    """Build a localiser.

    Args:
        kind_or_config: ``'ground-truth'``, ``'optitrack'`` (default :class:`TrackerConfig`),
            a :class:`TrackerConfig`, ``'optitrack-markers'`` (the cameras and markers of
            :mod:`coopmanip.markers`, default :class:`~coopmanip.markers.MarkerConfig`) or a
            ``MarkerConfig``.
        model: the scene's model.
        bodies: body names to localise.
        seed: noise seed (optitrack only); ``None`` uses the config's.
        hands: the robots' hand bodies, which the marker tracker also measures (by their EE
            marker plates) for the record; the other localisers leave them out.
    """
    if isinstance(kind_or_config, TrackerConfig):
        return OptiTrack(model, bodies, kind_or_config, seed)
    from coopmanip.markers import MarkerConfig, MarkerTracker

    if isinstance(kind_or_config, MarkerConfig):
        return MarkerTracker(model, bodies, kind_or_config, seed, hands)
    if kind_or_config == "optitrack-markers":
        return MarkerTracker(model, bodies, MarkerConfig(), seed, hands)
    if kind_or_config == "ground-truth":
        return GroundTruth(model, bodies)
    if kind_or_config == "optitrack":
        return OptiTrack(model, bodies, TrackerConfig(), seed)
    raise UnknownNameError("localisation", kind_or_config, KINDS)


__all__ = [
    "KINDS",
    "STATUSES",
    "Dropout",
    "TrackerConfig",
    "PoseEstimate",
    "Localiser",
    "GroundTruth",
    "OptiTrack",
    "make_localiser",
]
