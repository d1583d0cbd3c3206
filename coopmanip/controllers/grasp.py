"""Grasping the shared object: weld attach / release, and the wrench each hand applies.

A grasp is a weld equality between a hand and the object, declared by the scene builder for every
(robot, grasp site) pair and switched at run time through ``data.eq_active``. Closing a gripper
attaches it only when its EE is within a tolerance of a grasp site; the weld then keeps the
relative pose the hand had at that moment (no snap). The wrench a hand applies to the object is
read from the weld's constraint force plus the contact forces of its finger pads on the object.
A grasp whose force or torque exceeds its limit slips: the weld is released, as a real gripper's
fingers would slide off.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from coopmanip.errors import UnknownNameError
from coopmanip.geometry import mat_to_quat, rotation_angle
from coopmanip.models.config import SceneConfig
from coopmanip.models.scene import OBJECT_BODY, SceneLayout, scene_layout
from coopmanip.validate import check_real


@dataclass(frozen=True)
class GraspConfig:
    """Attach tolerances and slip limits.

    Attributes:
        max_distance: EE-to-grasp-site distance within which a closing gripper attaches [m].
        max_angle_deg: EE-to-grasp-site rotation within which it attaches [deg].
        force_limit: force a grasp can transmit before it slips [N].
        torque_limit: torque a grasp can transmit before it slips [N m].
        slip_after_s: how long a limit must be exceeded before the grasp slips [s] (filters
            the transients of foot touch-downs while the team walks).

    The weld is a rigid grasp: the torque limit (15 N m) sits above what the arms' wrist servos
    can exert (4-10 N m), so in practice a grasp slips on force, or when the arms are forced
    apart; tighten it to model a weaker gripper.
    """

    max_distance: float = 0.02
    max_angle_deg: float = 15.0
    force_limit: float = 60.0
    torque_limit: float = 15.0
    slip_after_s: float = 0.1

    def __post_init__(self) -> None:
        for name, unit in (("max_distance", "[m]"), ("max_angle_deg", "[deg]"),
                           ("force_limit", "[N]"), ("torque_limit", "[N m]")):
            check_real("GraspConfig", name, getattr(self, name), 0.0, lo_open=True, unit=unit)
        check_real("GraspConfig", "slip_after_s", self.slip_after_s, 0.0, unit="[s]")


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
        # boolean masks over geom ids: the contact scan in wrenches() runs every physics step
        self._pad_mask: dict[str, np.ndarray] = {}
        for r in self.layout.robots:
            fingers = [int(m.joint(j).bodyid[0]) for j in r.finger_joints]
            self._pad_mask[r.name] = np.isin(m.geom_bodyid, fingers)
        self._object_mask = m.geom_bodyid == self._object
        # The weld is the grasp. Pads that also grip by friction are a second grip that
        # disagrees with the weld by however far the object moved in the weld before they
        # touched, and the two fight for as long as the grasp lasts (fixed-pair held still
        # for 3 s: pads pushing the bar down 19 N against a 24 N weld pull, an 8.7 N m internal
        # moment; frictionless: 0.01 N). Frictionless pads (condim 1; they have contact
        # priority) still stop the closing fingers on the object and squeeze it, but carry no
        # load of their own.
        for mask in self._pad_mask.values():
            m.geom_condim[mask] = 1
        # While a weld holds, the pads need no contacts at all: the fingers are set to rest on
        # the object's faces (the gripper's hold set-point) and the pad contacts are switched
        # off, which takes 16 box-box contacts per pair of hands out of every physics step.
        self._pad_ids = {r: np.flatnonzero(mask) for r, mask in self._pad_mask.items()}
        self._pad_contype = m.geom_contype.copy()
        self._pad_conaffinity = m.geom_conaffinity.copy()
        self._hold_ctrl = {r.name: self._hold_setpoint(r) for r in self.layout.robots}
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
        self._over = dict.fromkeys(self._names, 0.0)

    # ------------------------------------------------------------------ queries

    def _check(self, robot: str) -> None:
        if robot not in self._eq:
            raise UnknownNameError("robot", robot, self._names)

    def held_site(self, data: mujoco.MjData, robot: str) -> int | None:
        """Index of the grasp site ``robot`` holds, or ``None``."""
        eqs = self._eq.get(robot)
        if eqs is None:
            raise UnknownNameError("robot", robot, self._names)
        active = data.eq_active
        for k, eq in enumerate(eqs):
            if active[eq]:
                return k
        return None

    def grasped(self, data: mujoco.MjData) -> np.ndarray:
        """Per robot, whether its hand holds the object, (n,) bool."""
        active = data.eq_active
        key = active.tobytes()
        hit = self._holding.get(key)
        if hit is None:
            hit = self._holding_of(active, key)
        return hit[0].copy()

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

    def _hold_setpoint(self, r) -> float | None:
        """The gripper set-point at which the pads rest on the object's faces (the object's
        width across the grasp site's y axis, plus 0.5 mm), from the gripper's kinematics."""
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
        lo = max(float(j.range[0]) for j in jnts)
        hi = min(float(j.range[1]) for j in jnts)
        tcp = self._ee[r.name]

        def gap(q: float) -> tuple[float, float]:
            for j in jnts:
                d.qpos[j.qposadr[0]] = q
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
        _, length = gap(0.5 * (a + b))
        lo_c, hi_c = m.actuator_ctrlrange[act]
        return float(np.clip(length, lo_c, hi_c))

    def _pads(self, data: mujoco.MjData, robot: str, held: bool) -> None:
        """Switch ``robot``'s pad contacts off while it holds (gripper at its hold set-point),
        back on when it lets go."""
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
        """The gripper set-point used while ``robot`` holds (``None``: pads keep contacts)."""
        self._check(robot)
        return self._hold_ctrl[robot]

    def reset(self, data: mujoco.MjData) -> None:
        """Restore the build-time weld data and slip timers (call after resetting ``data``);
        hands that start holding rest their fingers on the object."""
        self.model.eq_data[:] = self._eq_data0
        self._over = dict.fromkeys(self._names, 0.0)
        for r in self._names:
            self._pads(data, r, self.held_site(data, r) is not None)

    # ------------------------------------------------------------------ commands

    def close(self, data: mujoco.MjData, robot: str) -> GraspEvent:
        """Close ``robot``'s gripper; attach it if its EE is on a free grasp site."""
        self._check(robot)
        if self._gripper[robot] is not None:
            data.ctrl[self._gripper[robot]] = 1.0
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
            data.ctrl[self._gripper[robot]] = 0.0
        held = self.held_site(data, robot)
        self._pads(data, robot, False)
        if held is None:
            return None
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
        key = eq_active.tobytes()
        hit = self._holding.get(key)
        held = (hit or self._holding_of(eq_active, key))[1]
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
        for ci, key in enumerate(zip(geom[0::2], geom[1::2])):
            c = pairs.get(key)
            if c is None:
                continue
            w = acc.get(abs(c) - 1)
            if w is None:
                continue  # the pad's robot holds nothing
            mujoco.mj_contactForce(m, data, ci, c6)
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
        wrenches read after the release; their over-limit timers carry on meanwhile."""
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
