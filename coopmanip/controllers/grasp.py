"""Grasping the shared object: attach / release, and the wrench each hand applies.

Two kinds of grasp (:attr:`GraspConfig.kind`):

``'weld'`` (the default)
    A grasp is a weld equality between a hand and the object, declared by the scene builder for
    every (robot, grasp site) pair and switched at run time through ``data.eq_active``. Closing
    a gripper attaches it only when its EE is within a tolerance of a grasp site; the weld then
    keeps the relative pose the hand had at that moment (no snap). The wrench a hand applies to
    the object is read from the weld's constraint force. A grasp whose force or torque exceeds
    its limit slips: the weld is released, as a real gripper's fingers would slide off.
``'contact'``
    The fingers hold the object by contact friction alone: no weld ever activates. The finger
    pads get torsional friction (``condim`` 4), the pad friction and the stiffer contact of
    :class:`GraspConfig`, and the scene's elliptic cones and high ``impratio`` reduce the
    creep of MuJoCo's soft contacts; the gripper squeezes at its actuator's force limit. Slip,
    in-hand rotation and drops are the physics'. Which site a hand holds and the object's pose
    in the hand once the fingers closed on it live in ``data.userdata`` (so they reset and copy
    with the simulation; the slip timers are the manager's, cleared by :meth:`reset`); the
    wrench a hand applies is the sum of its pads' contact forces; a
    grasp is reported as slipped when the object has slid or turned in the hand beyond
    :attr:`GraspConfig.slip_distance` / :attr:`GraspConfig.slip_angle_deg`, or when fewer than
    two pads press on it for :attr:`GraspConfig.slip_after_s`; the gripper then opens, as a
    slipped weld lets go.

Either way, :meth:`GraspManager.in_hand_motion` measures how far the object has moved in each
hand since the grasp closed: for a weld that is the weld's give, for contact the slide.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.geometry import mat_to_quat, quat_rows, rotation_angle
from coopmanip.models.config import SceneConfig
from coopmanip.models.scene import (
    GRASP_USERDATA,
    OBJECT_BODY,
    SceneLayout,
    finger_coupling,
    gripper_ends,
    scene_layout,
    set_fingers,
)
from coopmanip.validate import check_int, check_real, is_sequence

#: the kinds of grasp (:attr:`GraspConfig.kind`)
GRASPS = ("weld", "contact")


@dataclass(frozen=True)
class GraspConfig:
    """How the hands hold the object: the kind of grasp, attach tolerances and slip limits.

    Attributes:
        kind: ``'weld'`` (default: a weld equality per hand) or ``'contact'`` (contact
            friction of the finger pads only; see the module's docstring).
        max_distance: EE-to-grasp-site distance within which a closing gripper attaches [m].
        max_angle_deg: EE-to-grasp-site rotation within which it attaches [deg].
        force_limit: force a weld grasp can transmit before it slips [N] (a contact grasp's
            limit is its friction).
        torque_limit: torque a weld grasp can transmit before it slips [N m].
        slip_after_s: how long a limit must be exceeded before the grasp slips [s] (filters
            the transients of foot touch-downs while the team walks); for a contact grasp,
            how long fewer than two pads may press on the object.
        pad_friction: a contact grasp's finger pad friction: sliding (rubber-like pads on a
            dry surface), torsional [m] and rolling [m] coefficients.
        pad_solref: a contact grasp's pad contact (time constant [s], damping ratio).
        pad_solimp: its impedance (MuJoCo's ``solimp``: d0, d_width, width [m]).
        slip_distance: a contact grasp slips once the object has slid this far in the hand
            (at the EE) since the fingers closed on it [m].
        slip_angle_deg: ... or turned this far in the hand [deg].
        touch_force: the normal force at which a pad counts as pressing on the object [N].
        close_time_s: how long a contact grasp's fingers may take to close on the object [s].
        noslip_iterations: MuJoCo's no-slip solver iterations for a contact grasp (0: off,
            the default; the option is the whole model's, so it changes the feet's contacts
            too).

    The weld is a rigid grasp: the torque limit (15 N m) sits above what the arms' wrist servos
    can exert (4-10 N m), so in practice a grasp slips on force, or when the arms are forced
    apart; tighten it to model a weaker gripper.
    """

    kind: str = "weld"
    max_distance: float = 0.02
    max_angle_deg: float = 15.0
    force_limit: float = 60.0
    torque_limit: float = 15.0
    slip_after_s: float = 0.1
    pad_friction: tuple[float, float, float] = (1.5, 0.03, 0.0001)
    pad_solref: tuple[float, float] = (0.01, 1.0)
    pad_solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    slip_distance: float = 0.02
    slip_angle_deg: float = 15.0
    touch_force: float = 1.0
    close_time_s: float = 0.5
    noslip_iterations: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.kind, str) or self.kind not in GRASPS:
            raise UnknownNameError("grasp kind", self.kind, GRASPS)
        for name, unit in (("max_distance", "[m]"), ("max_angle_deg", "[deg]"),
                           ("force_limit", "[N]"), ("torque_limit", "[N m]"),
                           ("slip_distance", "[m]"), ("slip_angle_deg", "[deg]"),
                           ("touch_force", "[N]"), ("close_time_s", "[s]")):
            check_real("GraspConfig", name, getattr(self, name), 0.0, lo_open=True, unit=unit)
        check_real("GraspConfig", "slip_after_s", self.slip_after_s, 0.0, unit="[s]")
        _check_tuple("pad_friction", self.pad_friction, 3, (5.0, 0.1, 0.01), zero_from=1)
        _check_tuple("pad_solref", self.pad_solref, 2, (1.0, 10.0))
        check_int("GraspConfig", "noslip_iterations", self.noslip_iterations, 0, 100)
        _check_tuple("pad_solimp", self.pad_solimp, 3, (0.9999, 0.9999, 0.1))
        if self.pad_solimp[0] > self.pad_solimp[1]:
            raise ConfigError(f"GraspConfig.pad_solimp = {self.pad_solimp!r}: d0 must not exceed "
                              "d_width; allowed: 0 < d0 <= d_width < 1, 0 < width <= 0.1 [m]")


def _check_tuple(name: str, value: object, n: int, his: tuple[float, ...],
                 zero_from: int | None = None) -> None:
    """``value`` is ``n`` real numbers, entry k in (0, his[k]] (in [0, his[k]] from entry
    ``zero_from`` on)."""
    if not is_sequence(value, n):
        raise ConfigError(f"GraspConfig.{name} = {value!r} must be {n} numbers")
    for k, (v, hi) in enumerate(zip(value, his)):  # type: ignore[call-overload]
        check_real("GraspConfig", f"{name}[{k}]", v, 0.0, hi,
                   lo_open=zero_from is None or k < zero_from)


def check_grasp(value: object) -> GraspConfig:
    """The env's ``grasp`` option: ``'weld'``, ``'contact'`` or a :class:`GraspConfig`
    (``None``: the default weld).

    Raises:
        UnknownNameError: a name other than those of :data:`GRASPS`.
        ConfigError: another type.
    """
    if value is None:
        return GraspConfig()
    if isinstance(value, GraspConfig):
        return value
    if isinstance(value, str):
        if value not in GRASPS:
            raise UnknownNameError("grasp", value, GRASPS)
        return GraspConfig(kind=value)
    raise ConfigError(f"grasp = {value!r} must be one of {', '.join(map(repr, GRASPS))} or a "
                      "GraspConfig")


@dataclass(frozen=True)
class GraspEvent:
    """What happened to one robot's grasp.

    Attributes:
        robot: the robot's name.
        kind: ``'attached'``, ``'refused'``, ``'released'`` or ``'slipped'``.
        site: the grasp site concerned, if any.
        reason: a sentence for people (why it refused or slipped).
    """

    robot: str
    kind: str
    site: str | None
    reason: str


@dataclass
class Wrench:
    """Force [N] and torque [N m] (about the EE site) a hand applies to the object, world frame."""

    force: np.ndarray
    torque: np.ndarray


def _half_extents(model: mujoco.MjModel, geom: int) -> np.ndarray:
    """A primitive geom's half extents along its own x, y, z axes [m] (a mesh: its bounding
    box's). ``geom_size`` alone is not that: a cylinder's is (radius, half height, 0)."""
    t = int(model.geom_type[geom])
    s = model.geom_size[geom]
    if t == mujoco.mjtGeom.mjGEOM_SPHERE:
        return np.array([s[0], s[0], s[0]])
    if t == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return np.array([s[0], s[0], s[1]])
    if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return np.array([s[0], s[0], s[1] + s[0]])
    if t in (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
        return np.array(s[:3], dtype=float)
    return np.array(model.geom_aabb[geom][3:6], dtype=float)


class GraspManager:
    """Attaches and releases the robots' hands on the object and reads their wrenches.

    Args:
        model: the compiled scene (its ``eq_data`` is updated when a grasp attaches).
        cfg: the scene config (or preset name) that built ``model``.
        config: tolerances and limits.
    """

    def __init__(self, model: mujoco.MjModel, cfg: SceneConfig | str | SceneLayout,
                 config: GraspConfig | None = None) -> None:
        self.model = model
        self.layout = cfg if isinstance(cfg, SceneLayout) else scene_layout(cfg)
        self.config = config or GraspConfig()
        self._names = tuple(r.name for r in self.layout.robots)
        m = model
        self._object = m.body(OBJECT_BODY).id
        self._sites = [m.site(s).id for s in self.layout.grasp_sites]
        self._ee = {r.name: m.site(r.ee_site).id for r in self.layout.robots}
        self._eq = {r.name: [m.equality(w).id for w in self.layout.welds[i]]
                    for i, r in enumerate(self.layout.robots)}
        self._hand = {r.name: int(m.eq_obj1id[self._eq[r.name][0]]) for r in self.layout.robots}
        self._gripper = {r.name: (m.actuator(r.gripper_actuator).id if r.gripper_actuator
                                  else None) for r in self.layout.robots}
        #: each gripper's (open, closed) set-points: the ends of its actuator's control range
        self.grip_ctrl: dict[str, tuple[float, float]] = {}
        for r in self.layout.robots:
            ends = gripper_ends(m, r)
            if r.gripper_actuator and ends is None:
                raise ConfigError(f"gripper actuator {r.gripper_actuator!r} has no ctrlrange; "
                                  "open and closed are its range's two ends: give it one")
            self.grip_ctrl[r.name] = ends or (0.0, 1.0)
        # boolean masks over geom ids: the contact scan in wrenches() runs every physics step
        self._pad_mask: dict[str, np.ndarray] = {}
        for r in self.layout.robots:
            fingers = [int(m.joint(j).bodyid[0]) for j in r.finger_joints]
            self._pad_mask[r.name] = np.isin(m.geom_bodyid, fingers)
        self._object_mask = m.geom_bodyid == self._object
        #: a contact grasp (the pads' friction holds the object) rather than a weld
        self.contact = self.config.kind == "contact"
        n = len(self._names)
        if self.contact and m.nuserdata < GRASP_USERDATA * n:
            raise ConfigError(
                f"grasp='contact' keeps its state in data.userdata, and this model has "
                f"nuserdata={m.nuserdata} (needs {GRASP_USERDATA * n} for {n} robots): build "
                "the model with coopmanip.models.scene.build_scene")
        if self.contact:
            for r in self.layout.robots:
                fingers = [int(m.joint(j).bodyid[0]) for j in r.finger_joints]
                pads = int(np.isin(m.geom_bodyid, fingers).sum()) if fingers else 0
                if not r.gripper_actuator or pads < 2:
                    raise ConfigError(
                        f"grasp='contact' needs a gripper actuator and two or more finger pad "
                        f"geoms on every robot; {r.name!r} has "
                        f"{'no gripper actuator' if not r.gripper_actuator else f'{pads} pad(s)'}"
                        "; use grasp='weld' for this team")
        # The weld is the grasp. Pads that also grip by friction are a second grip that
        # disagrees with the weld by however far the object moved in the weld before they
        # touched, and the two fight for as long as the grasp lasts (fixed-pair held still
        # for 3 s: pads pushing the bar down 19 N against a 24 N weld pull, an 8.7 N m internal
        # moment; frictionless: 0.01 N). Frictionless pads (condim 1; they have contact
        # priority) still stop the closing fingers on the object and squeeze it, but carry no
        # load of their own.
        # A contact grasp: the pads are the grasp, with torsional friction (condim 4: a pad
        # resists the object turning about its normal), the configured friction and a stiffer
        # contact than the default; the pads have contact priority, so theirs are used.
        for mask in self._pad_mask.values():
            if self.contact:
                m.geom_condim[mask] = 4
                m.geom_friction[mask] = self.config.pad_friction
                m.geom_solref[mask] = self.config.pad_solref
                m.geom_solimp[mask, :3] = self.config.pad_solimp
                m.geom_priority[mask] = np.maximum(m.geom_priority[mask], 1)
            else:
                m.geom_condim[mask] = 1
        if self.contact and self.config.noslip_iterations:
            m.opt.noslip_iterations = self.config.noslip_iterations
        # While a weld holds, the pads need no contacts at all: the fingers are set to rest on
        # the object's faces (the gripper's hold set-point) and the pad contacts are switched
        # off, which takes 16 box-box contacts per pair of hands out of every physics step.
        self._pad_ids = {r: np.flatnonzero(mask) for r, mask in self._pad_mask.items()}
        self._pad_contype = m.geom_contype.copy()
        self._pad_conaffinity = m.geom_conaffinity.copy()
        holds = {r.name: self._hold_setpoint(r) for r in self.layout.robots}
        self._hold_ctrl = {r: (None if h is None else h[0]) for r, h in holds.items()}
        # the finger joints' positions at that set-point, in finger_joints order (a contact
        # grasp starts there; coupled fingers each where their equality puts them)
        self._hold_q = {r: (None if h is None else h[1]) for r, h in holds.items()}
        self._finger_qadr = {r.name: [int(m.joint(j).qposadr[0]) for j in r.finger_joints]
                             for r in self.layout.robots}
        self._finger_dof = {r.name: [int(m.joint(j).dofadr[0]) for j in r.finger_joints]
                            for r in self.layout.robots}
        if self.contact:
            for name in self._names:
                self._squeeze_at_force_limit(name)
        self._free_dof = int(m.jnt_dofadr[m.body_jntadr[self._object]])
        # wrenches() and grasped() run every few physics steps: per-robot lookups as plain
        # Python ints, and the pad-object geom pairs -> +(i + 1) when robot i's pad is geom1,
        # -(i + 1) when it is geom2 (the contact scan is a set test and dict look-ups)
        self._eq_of = [(r, self._ee[r], [int(e) for e in self._eq[r]]) for r in self._names]
        # who holds is a function of data.eq_active alone: memoised on its bytes
        self._holding: dict[bytes, tuple[np.ndarray, tuple[tuple[int, str, int, int], ...]]] = {}
        obj_geoms = np.flatnonzero(self._object_mask).tolist()
        self._object_geoms = frozenset(obj_geoms)
        self._pad_pair: dict[tuple[int, int], int] = {}
        for i, name in enumerate(self._names):
            for pad in self._pad_ids[name].tolist():
                for g in obj_geoms:
                    self._pad_pair[(pad, g)] = i + 1
                    self._pad_pair[(g, pad)] = -(i + 1)
        # per robot: can its pads touch the object (contype/conaffinity not all 0, or an
        # explicit contact pair)? Kept by _pads; while False the contact scan is skipped
        paired = set(m.pair_geom1.tolist()) | set(m.pair_geom2.tolist())
        self._pads_paired = [bool(paired.intersection(self._pad_ids[r].tolist()))
                             for r in self._names]
        self._pads_live = [self._pads_can_touch(i) for i in range(len(self._names))]
        self._qfrc = np.zeros(m.nv)
        # views of the fixed-size arrays of the last MjData seen (eq_active, xpos, xmat,
        # site_xpos): MjData allocates them once, so they stay valid while it lives
        self._views_of: weakref.ref | None = None
        self._views: tuple[np.ndarray, ...] = ()
        self._c6 = np.zeros(6)
        # the build-time weld data, restored on reset (attach rewrites it)
        self._eq_data0 = m.eq_data.copy()
        # a contact grasp: the grasp sites held at the start (the scene's start welds), and the
        # welds themselves off in the model, so that no reset can switch one on
        self._start_held: dict[str, int] = {}
        if self.contact:
            for name in self._names:
                for k, eq in enumerate(self._eq[name]):
                    if m.eq_active0[eq]:
                        self._start_held.setdefault(name, k)
                    m.eq_active0[eq] = 0
        self._over = dict.fromkeys(self._names, 0.0)
        # contact grasps: time since attach, time with fewer than two pads pressing [s], and
        # per robot index the normal force on each of its pad geoms at the last wrench reading
        self._since = dict.fromkeys(self._names, 0.0)
        self._lost = dict.fromkeys(self._names, 0.0)
        self._pressing: dict[int, dict[int, float]] = {}

    # ------------------------------------------------------------------ queries

    def _check(self, robot: str) -> None:
        if robot not in self._eq:
            raise UnknownNameError("robot", robot, self._names)

    def held_site(self, data: mujoco.MjData, robot: str) -> int | None:
        """Index of the grasp site ``robot`` holds, or ``None``."""
        eqs = self._eq.get(robot)
        if eqs is None:
            raise UnknownNameError("robot", robot, self._names)
        if self.contact:
            k = int(data.userdata[GRASP_USERDATA * self._names.index(robot)]) - 1
            return k if k >= 0 else None
        active = data.eq_active
        for k, eq in enumerate(eqs):
            if active[eq]:
                return k
        return None

    def grasped(self, data: mujoco.MjData) -> np.ndarray:
        """Per robot, whether its hand holds the object, (n,) bool."""
        return self._holding_now(data)[0].copy()

    def _holding_of(self, eq_active: np.ndarray, key: bytes
                    ) -> tuple[np.ndarray, tuple[tuple[int, str, int, int], ...]]:
        """Per robot whether it holds, (n,) bool, and (robot index, name, EE site, weld) of
        each robot that holds, for ``data.eq_active`` (memoised on its bytes, ``key``)."""
        active = eq_active.tolist()
        held = []
        for i, (r, ee, eqs) in enumerate(self._eq_of):
            for eq in eqs:
                if active[eq]:
                    held.append((i, r, ee, eq))
                    break
        mask = np.zeros(len(self._names), bool)
        mask[[h[0] for h in held]] = True
        mask.flags.writeable = False
        if len(self._holding) >= 256:  # only other equalities toggling could get it here
            self._holding.clear()
        out = self._holding[key] = (mask, tuple(held))
        return out

    def _squeeze_at_force_limit(self, robot: str) -> None:
        """A contact grasp's gripper squeezes the object with its actuator's force limit, as
        a gripper under force (current) control does: its position gain is raised, where it
        would fall short, so that the closed set-point saturates the force once the fingers
        are half-way from the object's faces to it. A weld's gripper keeps its own gains."""
        m = self.model
        act, hold = self._gripper[robot], self._hold_ctrl[robot]
        if act is None or hold is None or not m.actuator_forcelimited[act]:
            return
        if m.actuator_biastype[act] != mujoco.mjtBias.mjBIAS_AFFINE \
                or m.actuator_gainprm[act, 0] != -m.actuator_biasprm[act, 1]:
            return  # not a position servo: leave it as it is
        deficit = abs(self.grip_ctrl[robot][1] - hold)
        if deficit <= 0.0:
            return
        f_max = float(np.max(np.abs(m.actuator_forcerange[act])))
        kp = max(float(m.actuator_gainprm[act, 0]), f_max / (0.5 * deficit))
        m.actuator_gainprm[act, 0] = kp
        m.actuator_biasprm[act, 1] = -kp

    def _contact_holding(self, data: mujoco.MjData
                         ) -> tuple[np.ndarray, tuple[tuple[int, str, int, int], ...]]:
        """A contact grasp's :meth:`_holding_of`: from ``data.userdata`` (the weld entry of
        each holding robot is -1)."""
        n = len(self._names)
        flags = data.userdata[0:GRASP_USERDATA * n:GRASP_USERDATA].tolist()
        held = tuple((i, r, ee, -1) for i, ((r, ee, _), f) in enumerate(zip(self._eq_of, flags))
                     if f > 0)
        mask = np.array([f > 0 for f in flags], bool)
        return mask, held

    def _holding_now(self, data: mujoco.MjData, eq_active: np.ndarray | None = None
                     ) -> tuple[np.ndarray, tuple[tuple[int, str, int, int], ...]]:
        """Who holds now, as :meth:`_holding_of` gives it: from ``data.userdata`` for a contact
        grasp, else memoised on ``data.eq_active`` (``eq_active``: a view of it already at
        hand)."""
        if self.contact:
            return self._contact_holding(data)
        active = data.eq_active if eq_active is None else eq_active
        key = active.tobytes()
        return self._holding.get(key) or self._holding_of(active, key)

    def _held(self, data: mujoco.MjData) -> tuple[tuple[int, str, int, int], ...]:
        """(robot index, name, EE site, weld) of each robot that holds now."""
        return self._holding_now(data)[1]

    def _hold_setpoint(self, r) -> tuple[float, np.ndarray] | None:
        """The gripper set-point at which the pads rest on the object's faces (the object's
        width across the grasp site's y axis, plus 0.5 mm), from the gripper's kinematics, and
        the finger joints' positions there (in ``finger_joints`` order)."""
        m = self.model
        act = self._gripper[r.name]
        if act is None or not r.finger_joints or not len(self._pad_ids[r.name]):
            return None
        d = mujoco.MjData(m)
        site = m.site(self.layout.grasp_sites[self.layout.robots.index(r)]).id
        mujoco.mj_kinematics(m, d)
        r_site = d.site_xmat[site].reshape(3, 3)
        width = 0.0
        for g in np.flatnonzero(self._object_mask):
            rel = np.abs(r_site.T @ d.geom_xmat[g].reshape(3, 3))
            width = max(width, 2.0 * float(rel[1] @ _half_extents(m, int(g))))
        jnts = [m.joint(j) for j in r.finger_joints]
        ids = [int(j.id) for j in jnts]
        follow = finger_coupling(m, ids, act)
        if follow is None:  # every finger at the same position (one tendon over them)
            lo = max(float(j.range[0]) for j in jnts)
            hi = min(float(j.range[1]) for j in jnts)
        else:  # one finger driven, the others follow it through joint equalities
            lead = m.joint(follow[0])
            lo, hi = float(lead.range[0]), float(lead.range[1])
        tcp = self._ee[r.name]

        def gap(q: float) -> tuple[float, float]:
            set_fingers(m, d.qpos, ids, follow, q)
            mujoco.mj_fwdPosition(m, d)
            r_tcp = d.site_xmat[tcp].reshape(3, 3)
            ys, halves = [], []
            for g in self._pad_ids[r.name]:
                ys.append(float(r_tcp[:, 1] @ (d.geom_xpos[g] - d.site_xpos[tcp])))
                rel = np.abs(r_tcp.T @ d.geom_xmat[g].reshape(3, 3))
                halves.append(float(rel[1] @ _half_extents(m, int(g))))
            i, k = int(np.argmax(ys)), int(np.argmin(ys))
            return ys[i] - ys[k] - halves[i] - halves[k], float(d.actuator_length[act])

        target = width + 0.0005
        g_lo, _ = gap(lo)
        g_hi, _ = gap(hi)
        if not (min(g_lo, g_hi) <= target <= max(g_lo, g_hi)):
            return None  # this gripper cannot rest on the object's faces
        a, b = lo, hi
        for _ in range(40):  # bisection: the gap is monotonic in the finger travel
            mid = 0.5 * (a + b)
            g_mid, _ = gap(mid)
            if (g_mid - target) * (g_lo - target) > 0:
                a = mid
            else:
                b = mid
        q = 0.5 * (a + b)
        _, length = gap(q)
        lo_c, hi_c = m.actuator_ctrlrange[act]
        fingers = np.array([d.qpos[m.jnt_qposadr[j]] for j in ids])  # as gap(q) set them
        return float(np.clip(length, lo_c, hi_c)), fingers

    def _pads(self, data: mujoco.MjData, robot: str, held: bool) -> None:
        """Switch ``robot``'s pad contacts off while it holds (gripper at its hold set-point),
        back on when it lets go. A contact grasp keeps them on: they are its grasp."""
        if self.contact:
            return
        ids = self._pad_ids[robot]
        hold = self._hold_ctrl[robot]
        if held and hold is not None:
            self.model.geom_contype[ids] = 0
            self.model.geom_conaffinity[ids] = 0
            data.ctrl[self._gripper[robot]] = hold
        else:
            self.model.geom_contype[ids] = self._pad_contype[ids]
            self.model.geom_conaffinity[ids] = self._pad_conaffinity[ids]
        i = self._names.index(robot)
        self._pads_live[i] = self._pads_can_touch(i)

    def _pads_can_touch(self, i: int) -> bool:
        """Whether robot ``i``'s pads can make contacts in the model as it is now."""
        ids = self._pad_ids[self._names[i]]
        return (self._pads_paired[i] or bool(self.model.geom_contype[ids].any())
                or bool(self.model.geom_conaffinity[ids].any()))

    def hold_setpoint(self, robot: str) -> float | None:
        """The gripper set-point used while ``robot`` holds (``None``: pads keep contacts,
        as they always do in a contact grasp, whose gripper squeezes at its force limit)."""
        self._check(robot)
        return None if self.contact else self._hold_ctrl[robot]

    def reset(self, data: mujoco.MjData) -> None:
        """Restore the build-time weld data and slip timers (call after resetting ``data``);
        hands that start holding rest their fingers on the object."""
        self.model.eq_data[:] = self._eq_data0
        self._over = dict.fromkeys(self._names, 0.0)
        if self.contact:
            self._reset_contact(data)
            return
        for r in self._names:
            self._pads(data, r, self.held_site(data, r) is not None)

    def _reset_contact(self, data: mujoco.MjData) -> None:
        """A contact grasp's reset: the scene's start welds become contact grasps (the welds
        switched off, the fingers set on the object's faces, squeezing)."""
        self._since = dict.fromkeys(self._names, 0.0)
        self._lost = dict.fromkeys(self._names, 0.0)
        self._pressing = {}
        ud = data.userdata
        ud[:GRASP_USERDATA * len(self._names)] = 0.0
        for i, r in enumerate(self._names):
            for eq in self._eq[r]:
                data.eq_active[eq] = 0
            k = self._start_held.get(r)
            if k is None:
                continue
            ud[GRASP_USERDATA * i] = k + 1
            q = self._hold_q[r]
            if q is not None:
                data.qpos[self._finger_qadr[r]] = q
            if self._gripper[r] is not None:
                data.ctrl[self._gripper[r]] = self.grip_ctrl[r][1]

    # ------------------------------------------------------------------ commands

    def close(self, data: mujoco.MjData, robot: str) -> GraspEvent:
        """Close ``robot``'s gripper; attach it if its EE is on a free grasp site."""
        self._check(robot)
        if self._gripper[robot] is not None:
            data.ctrl[self._gripper[robot]] = self.grip_ctrl[robot][1]
        held = self.held_site(data, robot)
        if held is not None:
            return GraspEvent(robot, "attached", self.layout.grasp_sites[held], "already held")
        ee = self._ee[robot]
        p_e = data.site_xpos[ee]
        r_e = data.site_xmat[ee].reshape(3, 3)
        taken = {k for r in self._names if r != robot
                 for k in [self.held_site(data, r)] if k is not None}
        best, best_d, best_a = None, math.inf, math.inf
        for k, sid in enumerate(self._sites):
            d = float(np.linalg.norm(data.site_xpos[sid] - p_e))
            if d < best_d:
                best, best_d = k, d
                best_a = math.degrees(rotation_angle(r_e.T @ data.site_xmat[sid].reshape(3, 3)))
        assert best is not None
        site = self.layout.grasp_sites[best]
        if best in taken:
            return GraspEvent(robot, "refused", site, f"grasp site {site!r} is held by another "
                              "robot")
        if best_d > self.config.max_distance or best_a > self.config.max_angle_deg:
            return GraspEvent(
                robot, "refused", site,
                f"EE is {best_d * 100:.1f} cm and {best_a:.0f} deg from the nearest grasp site "
                f"{site!r}; attach needs <= {self.config.max_distance * 100:.0f} cm and "
                f"<= {self.config.max_angle_deg:.0f} deg")
        if self.contact:
            i = self._names.index(robot)
            data.userdata[GRASP_USERDATA * i:GRASP_USERDATA * (i + 1)] = 0.0
            data.userdata[GRASP_USERDATA * i] = best + 1
            self._since[robot] = self._lost[robot] = 0.0
            return GraspEvent(robot, "attached", site,
                              f"within {best_d * 100:.1f} cm, {best_a:.0f} deg; the fingers "
                              "close on it")
        eq = self._eq[robot][best]
        self._set_relpose(data, eq)
        data.eq_active[eq] = 1
        self._over[robot] = 0.0
        self._pads(data, robot, True)
        return GraspEvent(robot, "attached", site, f"within {best_d * 100:.1f} cm, {best_a:.0f} "
                          "deg")

    def open(self, data: mujoco.MjData, robot: str) -> GraspEvent | None:
        """Open ``robot``'s gripper and release any grasp."""
        self._check(robot)
        if self._gripper[robot] is not None:
            data.ctrl[self._gripper[robot]] = self.grip_ctrl[robot][0]
        held = self.held_site(data, robot)
        self._pads(data, robot, False)
        if held is None:
            return None
        if self.contact:
            b = GRASP_USERDATA * self._names.index(robot)
            data.userdata[b:b + GRASP_USERDATA] = 0.0
        else:
            data.eq_active[self._eq[robot][held]] = 0
        return GraspEvent(robot, "released", self.layout.grasp_sites[held], "gripper opened")

    def _set_relpose(self, data: mujoco.MjData, eq: int) -> None:
        """Make the weld keep the hand-object pose of this instant (anchor at the origin)."""
        hand = int(self.model.eq_obj1id[eq])
        obj = int(self.model.eq_obj2id[eq])
        r_h = data.xmat[hand].reshape(3, 3)
        rel_p = r_h.T @ (data.xpos[obj] - data.xpos[hand])
        rel_r = r_h.T @ data.xmat[obj].reshape(3, 3)
        self.model.eq_data[eq, 0:3] = 0.0
        self.model.eq_data[eq, 3:6] = rel_p
        self.model.eq_data[eq, 6:10] = mat_to_quat(rel_r)

    # ------------------------------------------------------------------ wrenches

    def wrenches(self, data: mujoco.MjData) -> dict[str, Wrench]:
        """The wrench each holding hand applies to the object (weld + finger pads), world frame.

        Force [N] and torque [N m] about the hand's EE site. Needs the constraint forces and
        contacts of the last ``mj_step`` / ``mj_forward``. The pad term counts the pads of hands
        whose pad contacts are on (a gripper without a hold set-point); while a hand holds at
        its set-point its pads' contacts are off (see ``_pads``, which owns their ``contype`` /
        ``conaffinity``).
        """
        out: dict[str, Wrench] = {}
        ref = self._views_of
        if ref is None or ref() is not data:
            self._views_of = weakref.ref(data)
            self._views = (data.eq_active, data.xpos, data.xmat, data.site_xpos)
        eq_active, xpos, xmat, site_xpos = self._views
        held = self._holding_now(data, eq_active)[1]
        if self.contact:
            self._pressing = {h[0]: {} for h in held}
        if not held:
            return out
        m = self.model
        ox, oy, oz = xpos[self._object].tolist()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = xmat[self._object].tolist()
        # the equality rows come first in the constraint arrays (data.ne of them), and the rows
        # of one equality are contiguous
        ne = data.ne
        ids = data.efc_id[:ne].tolist() if ne else []
        if ids:
            efc_force = data.efc_force
            nefc = len(efc_force)
        qfrc = self._qfrc
        dof = self._free_dof
        for _, r, ee, eq in held:
            fx = fy = fz = tx = ty = tz = 0.0
            if eq in ids:
                a = ids.index(eq)
                b = a + ids.count(eq)
                # generalized force of this weld alone; its part on the object's free joint is
                # the force (at the object origin) and torque the hand applies through the weld
                sel = np.zeros(nefc)
                sel[a:b] = efc_force[a:b]
                mujoco.mj_mulJacTVec(m, data, qfrc, sel)
                fx, fy, fz, ax, ay, az = qfrc[dof:dof + 6].tolist()
                # free-joint angular dofs are in the body frame; torque about the EE site is
                # that torque plus (p_obj - p_ee) x f
                ex, ey, ez = site_xpos[ee].tolist()
                dx, dy, dz = ox - ex, oy - ey, oz - ez
                tx = (r00 * ax + r01 * ay + r02 * az) + (dy * fz - dz * fy)
                ty = (r10 * ax + r11 * ay + r12 * az) + (dz * fx - dx * fz)
                tz = (r20 * ax + r21 * ay + r22 * az) + (dx * fy - dy * fx)
            w = np.array([fx, fy, fz, tx, ty, tz])
            out[r] = Wrench(w[0:3], w[3:6])
        # pad contacts: only for hands whose pads can collide (while a weld holds they are
        # switched off, see _pads; contacts a collision pass found before that are not counted)
        live = self._pads_live
        if any([live[h[0]] for h in held]) and data.ncon:
            geom = data.contact.geom.ravel().tolist()
            if not self._object_geoms.isdisjoint(geom):
                self._add_pad_contacts(data, geom, held, out)
        return out

    def _add_pad_contacts(self, data: mujoco.MjData, geom: list[int],
                          held: tuple[tuple[int, str, int, int], ...],
                          out: dict[str, Wrench]) -> None:
        """Add the forces and moments (about the EE) of the holding robots' pad contacts on the
        object to their wrenches in ``out``; ``geom`` is the contacts' geom pairs, flattened."""
        pairs = self._pad_pair
        m = self.model
        # robot index -> [force, torque, EE position] as floats, summed in the contacts' order
        acc = {i: (out[r].force.tolist() + out[r].torque.tolist()
                   + data.site_xpos[ee].tolist()) for i, r, ee, _ in held}
        pos = data.contact.pos
        frames = data.contact.frame
        c6 = self._c6
        pressing = self._pressing if self.contact else None
        for ci, key in enumerate(zip(geom[0::2], geom[1::2])):
            c = pairs.get(key)
            if c is None:
                continue
            w = acc.get(abs(c) - 1)
            if w is None:
                continue  # the pad's robot holds nothing
            mujoco.mj_contactForce(m, data, ci, c6)
            if pressing is not None:  # the normal force on each pad, summed over its contacts
                on = pressing[abs(c) - 1]
                pad = key[0] if c > 0 else key[1]
                on[pad] = on.get(pad, 0.0) + float(c6[0])
            # c6 is the force on geom2 in the contact frame (rows: normal, tangents); the
            # frame's rows are the contact axes, so the world vector is frame.T @ c6
            sign = 1.0 if c > 0 else -1.0
            f0, f1, f2, f3, f4, f5, f6, f7, f8 = frames[ci].tolist()
            n0, n1, n2, m0, m1, m2 = c6.tolist()
            gx = sign * (f0 * n0 + f3 * n1 + f6 * n2)
            gy = sign * (f1 * n0 + f4 * n1 + f7 * n2)
            gz = sign * (f2 * n0 + f5 * n1 + f8 * n2)
            px, py, pz = pos[ci].tolist()
            dx, dy, dz = px - w[6], py - w[7], pz - w[8]
            w[0] += gx
            w[1] += gy
            w[2] += gz
            w[3] += sign * (f0 * m0 + f3 * m1 + f6 * m2) + (dy * gz - dz * gy)
            w[4] += sign * (f1 * m0 + f4 * m1 + f7 * m2) + (dz * gx - dx * gz)
            w[5] += sign * (f2 * m0 + f5 * m1 + f8 * m2) + (dx * gy - dy * gx)
        for i, r, _, _ in held:
            w = acc[i]
            out[r].force[:] = w[0:3]
            out[r].torque[:] = w[3:6]

    def internal_force(self, wrenches: dict[str, Wrench]) -> float:
        """Magnitude of the internal (squeeze or stretch) force between the holding hands [N].

        Each hand's force minus its share of the resultant; for two hands this is the force they
        exert against each other. Zero with fewer than two holding hands.
        """
        n = len(wrenches)
        if n < 2:
            return 0.0
        forces = [np.asarray(w.force, dtype=float).tolist() for w in wrenches.values()]
        sx = sy = sz = 0.0
        for fx, fy, fz in forces:
            sx += fx
            sy += fy
            sz += fz
        mx, my, mz = sx / n, sy / n, sz / n
        peak = -1.0
        for fx, fy, fz in forces:
            dx, dy, dz = fx - mx, fy - my, fz - mz
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            if d > peak or d != d:  # a NaN wins, as in np.max
                peak = d
                if d != d:
                    break
        return peak

    def check_slip(self, data: mujoco.MjData, wrenches: dict[str, Wrench],
                   dt: float) -> list[GraspEvent]:
        """Release a grasp whose force or torque has exceeded its limit for ``slip_after_s``;
        returns the slip events.

        At most one grasp slips per check: the one over its limit the longest (then the most
        overloaded: largest ratio of force or torque to its limit). Letting go changes the load
        on the other hands, so whether they slip too is decided on the next check, from
        wrenches read after the release; their over-limit timers carry on meanwhile.

        A contact grasp has no force limit (its friction is one): it slips when the object has
        slid or turned in the hand beyond the configured bounds, or when fewer than two of the
        hand's pads have pressed on it (the pads read by the last :meth:`wrenches`) for
        ``slip_after_s`` once the fingers have had ``close_time_s`` to close."""
        if self.contact:
            return self._check_contact_slip(data, dt)
        cfg = self.config
        over = self._over
        worst: tuple[float, float, str, float, float] | None = None
        for r, w in wrenches.items():
            fx, fy, fz = np.asarray(w.force, dtype=float).tolist()
            tx, ty, tz = np.asarray(w.torque, dtype=float).tolist()
            fn = math.sqrt(fx * fx + fy * fy + fz * fz)
            tn = math.sqrt(tx * tx + ty * ty + tz * tz)
            if fn > cfg.force_limit or tn > cfg.torque_limit:
                over[r] += dt
            else:
                over[r] = 0.0
            if over[r] > cfg.slip_after_s:
                load = max(fn / cfg.force_limit, tn / cfg.torque_limit)
                if worst is None or (over[r], load) > worst[:2]:
                    worst = (over[r], load, r, fn, tn)
        if worst is None:
            return []
        _, _, r, fn, tn = worst
        k = self.held_site(data, r)
        assert k is not None
        data.eq_active[self._eq[r][k]] = 0
        self._pads(data, r, False)
        over[r] = 0.0
        return [GraspEvent(
            r, "slipped", self.layout.grasp_sites[k],
            f"grasp force {fn:.0f} N / torque {tn:.1f} N m exceeded the limit "
            f"{cfg.force_limit:.0f} N / {cfg.torque_limit:.1f} N m")]

    def _check_contact_slip(self, data: mujoco.MjData, dt: float) -> list[GraspEvent]:
        cfg = self.config
        events: list[GraspEvent] = []
        ud = data.userdata
        for i, r, _, _ in self._held(data):
            b = GRASP_USERDATA * i
            on = self._pressing.get(i, {})
            pinched = sum(1 for f in on.values() if f >= cfg.touch_force) >= 2
            self._since[r] += dt
            self._lost[r] = 0.0 if pinched else self._lost[r] + dt
            has_ref = ud[b + 4] != 0.0 or ud[b + 5] != 0.0 or ud[b + 6] != 0.0 \
                or ud[b + 7] != 0.0
            if pinched and not has_ref:
                # the fingers closed on the object: its pose in the hand from now on is the
                # reference of the slide (once the fingers have stopped, or closing took long)
                still = all(abs(v) < 0.01 for v in data.qvel[self._finger_dof[r]].tolist())
                if still or self._since[r] >= cfg.close_time_s:
                    hand = self._hand[r]
                    r_h = data.xmat[hand].reshape(3, 3)
                    ud[b + 1:b + 4] = r_h.T @ (data.xpos[self._object] - data.xpos[hand])
                    ud[b + 4:b + 8] = mat_to_quat(r_h.T @ data.xmat[self._object].reshape(3, 3))
                    has_ref = True
            reason = ""
            if has_ref:
                shift, turn = self._motion(data, i, r)
                if shift > cfg.slip_distance or math.degrees(turn) > cfg.slip_angle_deg:
                    reason = (f"the object slid {shift * 100:.1f} cm and turned "
                              f"{math.degrees(turn):.0f} deg in the fingers (slip at "
                              f"{cfg.slip_distance * 100:.1f} cm or {cfg.slip_angle_deg:.0f} deg)")
            if not reason and self._lost[r] > cfg.slip_after_s \
                    and (has_ref or self._since[r] > cfg.close_time_s):
                pressing = sorted(f for f in on.values() if f >= cfg.touch_force)
                reason = (f"the object slid out of the fingers: {len(pressing)} pad(s) pressing "
                          f"at >= {cfg.touch_force:g} N for {self._lost[r]:.2f} s" if has_ref
                          else f"the fingers closed without pinching the object within "
                          f"{cfg.close_time_s:g} s")
            if reason:
                k = int(ud[b]) - 1
                ud[b:b + GRASP_USERDATA] = 0.0
                self._lost[r] = 0.0
                # the hand lets go, as a slipped weld does: a grasp held on to while it slides
                # would keep pulling the object around with no one planning for it
                if self._gripper[r] is not None:
                    data.ctrl[self._gripper[r]] = 0.0
                events.append(GraspEvent(r, "slipped", self.layout.grasp_sites[k], reason))
        return events

    # ------------------------------------------------------------------ in-hand motion

    def _reference(self, data: mujoco.MjData, i: int, r: str
                   ) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        """The object's pose in robot ``i``'s hand when its grasp closed (position, rotation
        matrix row-major, as floats), or ``None`` (not holding, or a contact grasp whose
        fingers are closing)."""
        if self.contact:
            b = GRASP_USERDATA * i
            if data.userdata[b] <= 0:
                return None
            ref = data.userdata[b + 1:b + 8].tolist()
        else:
            k = self.held_site(data, r)
            if k is None:
                return None
            ref = self.model.eq_data[self._eq[r][k], 3:10].tolist()
        qw, qx, qy, qz = ref[3:7]
        nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if nq == 0.0:
            return None
        return tuple(ref[0:3]), quat_rows(qw / nq, qx / nq, qy / nq, qz / nq)

    def _motion(self, data: mujoco.MjData, i: int, r: str) -> tuple[float, float]:
        """How far the object has slid (at the EE) [m] and turned [rad] in robot ``i``'s hand
        since its reference; (0, 0) without one. In plain floats: it runs every control step
        for every holding hand."""
        ref = self._reference(data, i, r)
        if ref is None:
            return 0.0, 0.0
        (rx, ry, rz), f = ref
        hand = self._hand[r]
        h = data.xmat[hand].tolist()
        hx, hy, hz = data.xpos[hand].tolist()
        o = data.xmat[self._object].tolist()
        ox, oy, oz = data.xpos[self._object].tolist()
        sx, sy, sz = data.site_xpos[self._ee[r]].tolist()

        def in_hand(vx: float, vy: float, vz: float) -> tuple[float, float, float]:
            return (h[0] * vx + h[3] * vy + h[6] * vz, h[1] * vx + h[4] * vy + h[7] * vz,
                    h[2] * vx + h[5] * vy + h[8] * vz)

        px, py, pz = in_hand(ox - hx, oy - hy, oz - hz)  # the object in the hand now
        ex, ey, ez = in_hand(sx - hx, sy - hy, sz - hz)  # the EE in the hand
        # the object's rotation in the hand now, R_h^T R_o, row-major
        g = [h[0 + a] * o[0 + b] + h[3 + a] * o[3 + b] + h[6 + a] * o[6 + b]
             for a in range(3) for b in range(3)]
        # the object's point that was at the EE (in the object's frame): R_ref^T (e - p_ref)
        dx, dy, dz = ex - rx, ey - ry, ez - rz
        x0 = f[0] * dx + f[3] * dy + f[6] * dz
        x1 = f[1] * dx + f[4] * dy + f[7] * dz
        x2 = f[2] * dx + f[5] * dy + f[8] * dz
        vx = g[0] * x0 + g[1] * x1 + g[2] * x2 + px - ex
        vy = g[3] * x0 + g[4] * x1 + g[5] * x2 + py - ey
        vz = g[6] * x0 + g[7] * x1 + g[8] * x2 + pz - ez
        # the angle of R_ref^T R_rel from its trace (the sum of the two matrices' products)
        tr = sum(a * b for a, b in zip(f, g))
        turn = math.acos(max(-1.0, min(1.0, (tr - 1.0) / 2.0)))
        return math.sqrt(vx * vx + vy * vy + vz * vz), turn

    def in_hand_motion(self, data: mujoco.MjData) -> dict[str, tuple[float, float]]:
        """Per holding hand, how far the object has slid at the EE [m] and turned [deg] in the
        hand since the grasp closed (a weld: since it attached; its give under load)."""
        out = {}
        for i, r, _, _ in self._held(data):
            shift, turn = self._motion(data, i, r)
            out[r] = (shift, math.degrees(turn))
        return out
