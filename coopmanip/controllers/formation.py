"""Closed-loop formation control for mode groups 5 and 6: followers hold their pose relative to
the leader.

The paper (Eqs. 17-18) gives each follower a desired pose, the leader's pose composed with the
leader-to-follower relative pose captured when the mode was entered, and runs it open loop; on
real quadrupeds the bases then drift 0.3-0.5 m apart (its Figure 13). Here the desired pose's
motion is the feed-forward (:func:`feedforward_twist`) and a PI(D) loop on the *measured*
relative-pose error corrects what the base controller, the gait or the ground get wrong.

Pure maths: no MuJoCo. Poses are planar ``(x, y, yaw)`` [m, m, rad] in the world frame (the
bases move on the floor; roll and pitch of a base do not belong in a formation), shape (3,).
Twists are ``(vx, vy, yaw_rate)`` [m/s, m/s, rad/s] in a base's own frame, shape (3,).

Holonomic followers (legged, omnidirectional) correct x, y and yaw errors directly. A
non-holonomic (skid-steer) follower cannot move sideways: with ``holonomic=False`` its ``vy``
is always 0 and its lateral error is folded into a heading correction (it steers towards the
desired path, the unicycle tracking law of Kanayama et al. with integral action on the lateral
error). That needs the formation to be moving: below ``v_min`` it only aligns its heading, and
a lateral error it cannot steer out of stays. Such a follower can hold a formation only where the
formation's velocity at its position points along its heading (e.g. driving side by side, a
straight column); elsewhere the error grows until the heading correction absorbs it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from coopmanip.controllers.coupling import follower_twist
from coopmanip.errors import ConfigError, InvalidState, UnknownNameError
from coopmanip.geometry import Pose2, se2_compose, se2_relative, wrap_angle
from coopmanip.validate import check_bool, check_real

STATUSES = ("tracked", "bridged", "lost")  # as coopmanip.localisation.STATUSES
_RANK = {s: i for i, s in enumerate(STATUSES)}


# ------------------------------------------------------------------------------------------
# planar SE(2) helpers: coopmanip.geometry's, re-exported under this module's public names

compose = se2_compose
relative = se2_relative


def feedforward_twist(leader_twist: Pose2, desired_rel: Pose2) -> np.ndarray:
    """The follower twist that keeps it rigidly at ``desired_rel`` from a leader moving with
    ``leader_twist`` (the time derivative of Eqs. 17-18).

    Args:
        leader_twist: ``(vx, vy, yaw_rate)`` in the leader's frame [m/s, m/s, rad/s].
        desired_rel: the follower's pose in the leader's frame ``(x, y, yaw)`` [m, m, rad].

    Returns:
        ``(vx, vy, yaw_rate)`` in the follower's (desired) frame, shape (3,).

    The same map as :func:`coopmanip.controllers.coupling.follower_twist` (one formula, kept in
    the coupling module), on floats.
    """
    return follower_twist(np.asarray(leader_twist, dtype=float),
                          np.asarray(desired_rel, dtype=float))


def worst_status(*statuses: str) -> str:
    """The worst of several localisation statuses (``'lost'`` > ``'bridged'`` > ``'tracked'``)."""
    for s in statuses:
        if s not in _RANK:
            raise UnknownNameError("localisation status", s, STATUSES)
    return max(statuses, key=_RANK.__getitem__) if statuses else "tracked"


# ------------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class FormationGains:
    """Gains and limits of the formation loop. The integrators run on the error in the
    follower's frame, where locomotion errors (speed scale, side slip) are constant.

    Attributes:
        kp_lin: proportional gain on the x, y error [1/s].
        ki_lin: integral gain on the x, y error [1/s^2].
        kd_lin: derivative gain on the x, y error [-].
        kp_yaw: proportional gain on the yaw error [1/s].
        ki_yaw: integral gain on the yaw error [1/s^2] (holonomic only: a skid-steer follower
            must keep a heading error to crab against side slip).
        kd_yaw: derivative gain on the yaw error [-].
        i_limit_lin: bound on the integral term's share of vx and of vy [m/s] (anti-windup).
        i_limit_yaw: bound on the integral term's share of the yaw rate [rad/s].
        max_correction_lin: bound on the norm of the (vx, vy) correction added to the
            feed-forward [m/s].
        max_correction_yaw: bound on the yaw-rate correction [rad/s].
        d_filter_s: time constant of the derivative's low-pass filter [s] (0: unfiltered).
        holonomic: the follower can move sideways; ``False`` for skid-steer bases (``vy`` is
            then 0 and the lateral error steers the heading).
        k_lat: non-holonomic only: heading offset per lateral error, ``atan(k_lat * e_y)``
            [rad/m at small errors].
        ki_lat: non-holonomic only: integral gain of the lateral error into the heading offset
            [1/(m s)].
        v_min: non-holonomic only: below this desired forward speed the lateral error is not
            steered on (a unicycle cannot correct it standing still) [m/s].
    """

    kp_lin: float = 1.5
    ki_lin: float = 0.6
    kd_lin: float = 0.0
    kp_yaw: float = 1.5
    ki_yaw: float = 0.6
    kd_yaw: float = 0.0
    i_limit_lin: float = 0.1
    i_limit_yaw: float = 0.2
    max_correction_lin: float = 0.3
    max_correction_yaw: float = 0.6
    d_filter_s: float = 0.05
    holonomic: bool = True
    k_lat: float = 6.0
    ki_lat: float = 5.0
    v_min: float = 0.02

    def __post_init__(self) -> None:
        g = "FormationGains"
        for name, unit in (("kp_lin", "[1/s]"), ("ki_lin", "[1/s^2]"), ("kd_lin", "[-]"),
                           ("kp_yaw", "[1/s]"), ("ki_yaw", "[1/s^2]"), ("kd_yaw", "[-]"),
                           ("k_lat", "[rad/m]"), ("ki_lat", "[1/(m s)]")):
            check_real(g, name, getattr(self, name), 0.0, 1e3, unit=unit)
        check_real(g, "i_limit_lin", self.i_limit_lin, 0.0, 10.0, unit="[m/s]")
        check_real(g, "i_limit_yaw", self.i_limit_yaw, 0.0, 10.0, unit="[rad/s]")
        check_real(g, "max_correction_lin", self.max_correction_lin, 0.0, 10.0, lo_open=True,
                   unit="[m/s]")
        check_real(g, "max_correction_yaw", self.max_correction_yaw, 0.0, 10.0, lo_open=True,
                   unit="[rad/s]")
        check_real(g, "d_filter_s", self.d_filter_s, 0.0, 10.0, unit="[s]")
        check_real(g, "v_min", self.v_min, 0.0, 10.0, unit="[m/s]")
        check_bool(g, "holonomic", self.holonomic)


@dataclass(frozen=True)
class FormationOutput:
    """One step of the formation loop.

    Attributes:
        twist: commanded follower twist ``(vx, vy, yaw_rate)`` in its base frame
            [m/s, m/s, rad/s], shape (3,); zeros when a pose is lost.
        error: desired minus estimated follower pose in the follower's frame
            ``(e_x, e_y, e_yaw)`` [m, m, rad], shape (3,) (``nan`` if a pose is unknown).
        pos_error_m: ``hypot(e_x, e_y)`` [m].
        yaw_error_rad: ``|e_yaw|`` [rad].
        status: the worse of the two poses' localisation statuses.
        saturated: the correction hit ``max_correction_*`` this step.
        reason: why the twist is zero (empty otherwise).
    """

    twist: np.ndarray
    error: np.ndarray
    pos_error_m: float
    yaw_error_rad: float
    status: str
    saturated: bool = False
    reason: str = ""


def _pose(name: str, value: object, allow_nan: bool) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (3,):
        raise InvalidState(f"{name} must be a planar pose (x, y, yaw) [m, m, rad] of shape (3,), "
                           f"got shape {a.shape}")
    if not allow_nan and not np.all(np.isfinite(a)):
        raise InvalidState(f"{name} must be finite, got {a.tolist()}")
    return a


class FormationController:
    """PI(D) on the relative-pose error of one follower, on top of the feed-forward.

    Call :meth:`reset` when the formation mode is entered (after capturing ``desired_rel``), then
    :meth:`step` every control period.
    """

    def __init__(self, gains: FormationGains | None = None) -> None:
        g = FormationGains() if gains is None else gains
        if not isinstance(g, FormationGains):
            raise ConfigError(f"gains must be a FormationGains, got {g!r}")
        self.gains = g
        self.reset()

    def reset(self) -> None:
        """Clear the integrators and the derivative's memory."""
        self._i = np.zeros(3)  # integrals of (e_x, e_y, e_yaw) [m s, m s, rad s]
        self._i_lat = 0.0  # non-holonomic: integral of the steered lateral error [m s]
        self._e_prev: np.ndarray | None = None
        self._d = np.zeros(3)  # filtered error rate

    @property
    def integral(self) -> np.ndarray:
        """Integrator state ``(∫e_x, ∫e_y, ∫e_yaw)`` [m s, m s, rad s], shape (3,) (a copy)."""
        return self._i.copy()

    def step(self, leader_pose: Pose2, follower_pose: Pose2, desired_rel: Pose2,
             feedforward: Pose2, dt: float, status: str | Sequence[str] = "tracked"
             ) -> FormationOutput:
        """One control step, from the leader's pose and the relative pose held fixed.

        Args:
            leader_pose: estimated leader pose ``(x, y, yaw)`` in the world [m, m, rad].
            follower_pose: estimated follower pose, likewise.
            desired_rel: the follower's pose in the leader's frame captured at mode entry.
            feedforward: follower twist that holds the formation if everything is ideal
                (:func:`feedforward_twist`), in the follower's desired frame [m/s, m/s, rad/s].
            dt: time since the previous step [s], > 0.
            status: localisation status of the poses (``'tracked'``, ``'bridged'``,
                ``'lost'``), or one per pose; the worst counts. ``'bridged'`` freezes the
                integrators (a prediction must not wind them up); ``'lost'`` returns a zero
                twist and the reason (a lost pose may be ``nan``).

        Returns:
            The commanded twist and the error, see :class:`FormationOutput`.
        """
        st = worst_status(status) if isinstance(status, str) else worst_status(*status)
        lost = st == "lost"
        lead = _pose("leader_pose", leader_pose, allow_nan=lost)
        rel = _pose("desired_rel", desired_rel, allow_nan=False)
        return self.track(compose(lead, rel), follower_pose, feedforward, dt, st)

    def track(self, desired_pose: Pose2, follower_pose: Pose2, feedforward: Pose2, dt: float,
              status: str | Sequence[str] = "tracked") -> FormationOutput:
        """One control step towards a desired follower pose (``leader ∘ desired_rel``, e.g.
        the coupling's ``follower_targets``); arguments as in :meth:`step`."""
        st = worst_status(status) if isinstance(status, str) else worst_status(*status)
        lost = st == "lost"
        want = _pose("desired_pose", desired_pose, allow_nan=lost)
        foll = _pose("follower_pose", follower_pose, allow_nan=lost)
        ff = np.asarray(feedforward, dtype=float)
        if ff.shape != (3,) or not np.all(np.isfinite(ff)):
            raise InvalidState("feedforward must be a finite twist (vx, vy, yaw_rate) "
                               f"[m/s, m/s, rad/s] of shape (3,), got {feedforward!r}")
        if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) \
                or not math.isfinite(dt) or dt <= 0.0:
            raise InvalidState(f"dt must be a finite time step > 0 [s], got {dt!r}")

        if np.all(np.isfinite(want)) and np.all(np.isfinite(foll)):
            e = relative(foll, want)
        else:
            e = np.full(3, math.nan)
        pos_err = float(math.hypot(e[0], e[1]))
        yaw_err = float(abs(e[2]))
        if lost:
            self._e_prev = None  # no derivative kick when tracking comes back
            return FormationOutput(np.zeros(3), e, pos_err, yaw_err, st, False,
                                   "a formation pose is lost: the follower stops")
        g = self.gains
        integrate = st == "tracked"

        # derivative of the error, low-pass filtered (measurement noise is white at 120 Hz)
        if self._e_prev is None:
            self._d = np.zeros(3)
        else:
            d_raw = (e - self._e_prev) / dt
            d_raw[2] = wrap_angle(e[2] - self._e_prev[2]) / dt
            a = dt / (g.d_filter_s + dt)
            self._d = self._d + a * (d_raw - self._d)
        self._e_prev = e

        # the feed-forward is the desired frame's velocity; express it in the follower's frame
        c, s = math.cos(e[2]), math.sin(e[2])
        ff_x = c * ff[0] - s * ff[1]
        ff_y = s * ff[0] + c * ff[1]

        if g.holonomic:
            twist, saturated, i_new = self._holonomic(e, ff_x, ff_y, ff[2], dt, integrate)
        else:
            twist, saturated, i_new = self._skid_steer(e, ff_x, ff[0], ff[2], dt, integrate)
        if integrate and not saturated:  # conditional integration: no wind-up at the clamp
            self._i, self._i_lat = i_new
        return FormationOutput(twist, e, pos_err, yaw_err, st, saturated)

    # -- laws --------------------------------------------------------------------------------

    def _i_clamped(self, e: np.ndarray, dt: float, integrate: bool) -> np.ndarray:
        g = self.gains
        i = self._i + e * dt if integrate else self._i.copy()
        # bound each integral so that its term stays within i_limit
        for k, (ki, lim) in enumerate(((g.ki_lin, g.i_limit_lin), (g.ki_lin, g.i_limit_lin),
                                       (g.ki_yaw, g.i_limit_yaw))):
            if ki > 0.0:
                i[k] = min(max(i[k], -lim / ki), lim / ki)
        return i

    def _holonomic(self, e: np.ndarray, ff_x: float, ff_y: float, ff_w: float, dt: float,
                   integrate: bool) -> tuple[np.ndarray, bool, tuple[np.ndarray, float]]:
        g = self.gains
        i = self._i_clamped(e, dt, integrate)
        cx = g.kp_lin * e[0] + g.ki_lin * i[0] + g.kd_lin * self._d[0]
        cy = g.kp_lin * e[1] + g.ki_lin * i[1] + g.kd_lin * self._d[1]
        cw = g.kp_yaw * e[2] + g.ki_yaw * i[2] + g.kd_yaw * self._d[2]
        saturated = False
        n = math.hypot(cx, cy)
        if n > g.max_correction_lin:
            cx, cy = cx * g.max_correction_lin / n, cy * g.max_correction_lin / n
            saturated = True
        if abs(cw) > g.max_correction_yaw:
            cw = math.copysign(g.max_correction_yaw, cw)
            saturated = True
        return np.array([ff_x + cx, ff_y + cy, ff_w + cw]), saturated, (i, self._i_lat)

    def _skid_steer(self, e: np.ndarray, ff_x: float, v_ref: float, ff_w: float, dt: float,
                    integrate: bool) -> tuple[np.ndarray, bool, tuple[np.ndarray, float]]:
        g = self.gains
        i = self._i_clamped(np.array([e[0], 0.0, 0.0]), dt, integrate)
        # steer towards the desired path: a heading offset from the lateral error, signed by the
        # direction of travel (reversing, a left error needs a right turn)
        moving = abs(v_ref) >= g.v_min
        sign = math.copysign(1.0, v_ref) if moving else 0.0
        i_lat = self._i_lat + sign * e[1] * dt if (integrate and moving) else self._i_lat
        if g.ki_lat > 0.0:  # bound the heading offset the integral can hold to 60 deg
            lim = math.tan(math.radians(60.0)) / g.ki_lat
            i_lat = min(max(i_lat, -lim), lim)
        offset = math.atan(sign * g.k_lat * e[1] + g.ki_lat * i_lat) if moving else 0.0
        e_head = wrap_angle(e[2] + offset)
        cx = g.kp_lin * e[0] + g.ki_lin * i[0] + g.kd_lin * self._d[0]
        cw = g.kp_yaw * e_head + g.kd_yaw * self._d[2]
        saturated = False
        if abs(cx) > g.max_correction_lin:
            cx = math.copysign(g.max_correction_lin, cx)
            saturated = True
        if abs(cw) > g.max_correction_yaw:
            cw = math.copysign(g.max_correction_yaw, cw)
            saturated = True
        return np.array([ff_x + cx, 0.0, ff_w + cw]), saturated, (i, i_lat)


__all__ = [
    "STATUSES",
    "FormationGains",
    "FormationOutput",
    "FormationController",
    "compose",
    "relative",
    "feedforward_twist",
    "wrap_angle",
    "worst_status",
]
