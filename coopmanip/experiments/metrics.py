"""Metrics of a run, per timeline segment and overall, and the checks a script states.

All metrics come from ground truth (the :class:`~coopmanip.experiments.trajectory.Trajectory`):

- ``ee_tracking_rms_mm`` / ``ee_tracking_max_mm``: distance of each EE, after a control step,
  to the world target its IK was given in that step (the figure the group-4 checks bound),
  over every arm with a target; steps whose mode was refused have no target.
- ``circle_error_max_mm``, ``radial_error_max_mm`` (pure rotations in group 4 only, Figures 7
  and 8): each EE should move on the circle about the rotation axis through the grasp centre
  (the EEs' midpoint where the rotation started), of the EE's initial distance to that axis.
  Consecutive rotations of one kind in one mode (holds between them allowed) share the circle
  of the first one's start. Roll alone turns about the horizontal axis normal to the grasp
  diameter, yaw alone about the vertical; both at once: on the sphere of the initial EE
  distance. The radial error is the
  in-plane distance to the circle (signed: outside > 0), the circle error also counts the
  distance out of the circle's plane.
- ``internal_force_max_N``: the env's internal force, over steps where >= 2 arms hold the
  object. The env samples it (and its slip test) on every fifth physics step, two samples per
  50 ms control step at the default rates, and reports the larger.
- ``formation_pos_*_cm``, ``formation_yaw_*_deg`` (groups 5, 6): each follower's true planar
  pose in the leader's frame against the one it had when the mode was entered (the relative
  base pose error the group-5 checks bound); the largest follower each step.
- ``object_motion_max_mm`` (groups 2, 6, where the object should stay fixed in the world): how
  far the object moved from where it was when the mode was entered.
- ``in_hand_shift_max_mm``, ``in_hand_turn_max_deg``: how far the object has slid (at the EE)
  and turned in any hand since that hand's grasp closed (a weld's give; a contact grasp's slide
  on its pads), the largest over the holding hands.
- ``drops``, ``falls``: 1 if the run ended that way within the samples; ``slips``: grasps that
  slipped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from coopmanip.controllers.modes import Mode
from coopmanip.experiments.trajectory import Trajectory
from coopmanip.geometry import se2_relative, wrap_angle
from coopmanip.policies.script import Check, Timeline


@dataclass
class Samples:
    """Per-row error arrays of a run (row 0, the reset state, is NaN everywhere).

    Attributes:
        tracking: (N+1, n) EE distance to target [m].
        circle: (N+1, n) distance to the rotation circle [m].
        radial: (N+1, n) signed in-plane distance to the circle [m].
        formation_pos / formation_yaw: (N+1,) [m], [rad] (absolute).
        object_motion: (N+1,) [m].
        holding: (N+1,) bool, >= 2 arms hold the object.
        circles: segment index -> (centre (3,), axis (3,) or None for a sphere, radii (n,)).
    """

    tracking: np.ndarray
    circle: np.ndarray
    radial: np.ndarray
    formation_pos: np.ndarray
    formation_yaw: np.ndarray
    object_motion: np.ndarray
    holding: np.ndarray
    circles: dict[int, tuple[np.ndarray, np.ndarray | None, np.ndarray]]


def mode_runs(traj: Trajectory) -> list[tuple[int, int, int]]:
    """Maximal runs of one mode: ``(first row, last row + 1, mode id)`` over rows 1..N.

    The state the mode was entered from is row ``first - 1``.
    """
    out = []
    k = 1
    n = len(traj)
    while k < n:
        j = k
        while j + 1 < n and traj.mode[j + 1] == traj.mode[k]:
            j += 1
        out.append((k, j + 1, int(traj.mode[k])))
        k = j + 1
    return out


def rotation_circle(mode: Mode, axes: Sequence[float], ee0: np.ndarray, robots: Sequence[str]
                    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray] | None:
    """The circle a pure rotation of the held object moves each EE on, or ``None``.

    Args:
        mode: a group-4 mode.
        axes: the command (x, y, z, roll, pitch, yaw).
        ee0: EE positions at the start of the rotation, (n, 3) [m].
        robots: robot names in ``ee0`` order.

    Returns:
        ``(centre, axis, radii)``: centre (3,), the unit axis (3,) (``None``: sphere), each EE's
        radius (n,) [m]; ``None`` if the command is not a pure roll and/or yaw.
    """
    if mode.group != 4 or any(abs(v) > 0 for v in axes[:3]) or abs(axes[4]) > 0:
        return None
    roll, yaw = abs(axes[3]) > 0, abs(axes[5]) > 0
    if not (roll or yaw):
        return None
    idx = [robots.index(a) for a in mode.arms]
    centre = ee0[idx].mean(axis=0)
    d = ee0[idx[0]] - ee0[idx[1]]
    if roll and yaw:
        return centre, None, np.linalg.norm(ee0 - centre, axis=1)
    if yaw:
        axis = np.array([0.0, 0.0, 1.0])
    else:
        axis = np.cross(d, [0.0, 0.0, 1.0])
        axis /= max(np.linalg.norm(axis), 1e-12)
    rel = ee0 - centre
    radii = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
    return centre, axis, radii


def circle_errors(path: np.ndarray, centre: np.ndarray, axis: np.ndarray | None,
                  radius: float, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(total, signed radial) distance [m] of points ``path`` (k, 3) to the circle through
    ``start`` about ``axis`` through ``centre`` (sphere when ``axis`` is None)."""
    rel = path - centre
    if axis is None:
        r = np.linalg.norm(rel, axis=1) - radius
        return np.abs(r), r
    # the circle's own centre lies on the axis, level with the start point
    c_off = float((start - centre) @ axis)
    off = rel @ axis - c_off
    in_plane = rel - np.outer(rel @ axis, axis)
    r = np.linalg.norm(in_plane, axis=1) - radius
    return np.hypot(r, off), r


def _rotation_kind(axes: Sequence[float]) -> str:
    """``'hold'`` (no command), ``'roll'``, ``'yaw'``, ``'both'`` or ``'other'``."""
    if not any(axes):
        return "hold"
    if any(axes[:3]) or axes[4]:
        return "other"
    return {(True, False): "roll", (False, True): "yaw", (True, True): "both"}[
        (bool(axes[3]), bool(axes[5]))]


def samples(traj: Trajectory, timeline: Timeline | None, modes: Sequence[Mode]) -> Samples:
    """The per-row error arrays of ``traj`` (see :class:`Samples`)."""
    N1, n = len(traj), len(traj.robots)
    track = np.linalg.norm(traj.ee - traj.ee_target, axis=2)
    track[traj.refused] = np.nan
    track[0] = np.nan
    circle = np.full((N1, n), np.nan)
    radial = np.full((N1, n), np.nan)
    circles: dict[int, tuple[np.ndarray, np.ndarray | None, np.ndarray]] = {}
    if timeline is not None:
        # a run of rotations of one kind (roll, yaw, or both) in one mode, with only holds
        # between them, keeps the circle of its first rotation's start (the paper's circle of
        # the initial EE distance)
        anchor: tuple[int, str, tuple, int] | None = None  # (mode, kind, circle, start row)
        for i, seg in enumerate(timeline.segments):
            lo, hi = seg.start, min(seg.stop, N1 - 1)  # rows lo+1..hi; row lo: the start
            if lo + 1 > hi:
                continue
            kind = _rotation_kind(seg.axes)
            c = rotation_circle(modes[seg.mode], seg.axes, traj.ee[lo], traj.robots)
            if c is None:
                if kind != "hold" or (anchor is not None and anchor[0] != seg.mode):
                    anchor = None
                continue
            if anchor is None or anchor[0] != seg.mode or anchor[1] != kind:
                anchor = (seg.mode, kind, c, lo)
            _, _, c, row0 = anchor
            circles[i] = c
            centre, axis, radii = c
            for a in range(n):
                if traj.robots[a] in modes[seg.mode].arms:
                    tot, rad = circle_errors(traj.ee[lo + 1:hi + 1, a], centre, axis,
                                             float(radii[a]), traj.ee[row0, a])
                    circle[lo + 1:hi + 1, a] = tot
                    radial[lo + 1:hi + 1, a] = rad
    fpos = np.full(N1, np.nan)
    fyaw = np.full(N1, np.nan)
    omot = np.full(N1, np.nan)
    for first, stop, mid in mode_runs(traj):
        mode = modes[mid]
        entry = first - 1
        if mode.group in (5, 6):
            li = traj.robots.index(mode.bases[0])
            for f in mode.followers:
                fi = traj.robots.index(f)
                rel = se2_relative(traj.base[:, li], traj.base[:, fi])
                dp = np.linalg.norm(rel[first:stop, :2] - rel[entry, :2], axis=1)
                dy = np.abs(wrap_angle(rel[first:stop, 2] - rel[entry, 2]))
                fpos[first:stop] = np.fmax(fpos[first:stop], dp)
                fyaw[first:stop] = np.fmax(fyaw[first:stop], dy)
        if mode.group in (2, 6):
            omot[first:stop] = np.linalg.norm(traj.object_pos[first:stop]
                                              - traj.object_pos[entry], axis=1)
    fpos[traj.refused] = np.nan
    fyaw[traj.refused] = np.nan
    holding = traj.grasped.sum(axis=1) >= 2
    return Samples(track, circle, radial, fpos, fyaw, omot, holding, circles)


def _rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.size else None


def _max(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.max(x)) if x.size else None


def _scaled(v: float | None, k: float) -> float | None:
    return None if v is None else v * k


def metrics_of(traj: Trajectory, s: Samples, rows: np.ndarray) -> dict[str, Any]:
    """The metrics over the rows selected by the bool mask ``rows`` (N+1,)."""
    rows = rows.copy()
    rows[0] = False
    out: dict[str, Any] = {
        "samples": int(rows.sum()),
        "duration_s": float(rows.sum() * (traj.t[1] - traj.t[0])) if len(traj) > 1 else 0.0,
    }
    tr = s.tracking[rows]
    out["ee_tracking_rms_mm"] = _scaled(_rms(tr.ravel()), 1e3)
    out["ee_tracking_max_mm"] = _scaled(_max(tr.ravel()), 1e3)
    out["ee_tracking_by_arm_rms_mm"] = {r: _scaled(_rms(tr[:, i]), 1e3)
                                       for i, r in enumerate(traj.robots)}
    out["circle_error_max_mm"] = _scaled(_max(s.circle[rows].ravel()), 1e3)
    out["radial_error_max_mm"] = _scaled(_max(np.abs(s.radial[rows]).ravel()), 1e3)
    hold = rows & s.holding
    out["internal_force_max_N"] = _max(traj.internal_force[hold])
    out["internal_force_mean_N"] = (float(np.mean(traj.internal_force[hold])) if hold.any()
                                    else None)
    out["formation_pos_rms_cm"] = _scaled(_rms(s.formation_pos[rows]), 100.0)
    out["formation_pos_max_cm"] = _scaled(_max(s.formation_pos[rows]), 100.0)
    out["formation_yaw_rms_deg"] = _scaled(_rms(s.formation_yaw[rows]), 180.0 / math.pi)
    out["formation_yaw_max_deg"] = _scaled(_max(s.formation_yaw[rows]), 180.0 / math.pi)
    out["formation_controller_pos_rms_cm"] = _scaled(_rms(traj.formation_pos[rows]), 100.0)
    out["object_motion_max_mm"] = _scaled(_max(s.object_motion[rows]), 1e3)
    ih = traj.in_hand
    out["in_hand_shift_max_mm"] = None if ih is None else _max(ih[rows, :, 0].ravel())
    out["in_hand_turn_max_deg"] = None if ih is None else _max(ih[rows, :, 1].ravel())
    last = len(traj) - 1
    ended_here = bool(traj.termination) and bool(rows[last])
    out["falls"] = int(ended_here and traj.termination.startswith("fall"))
    out["drops"] = int(ended_here and traj.termination.startswith("drop"))
    out["slips"] = int(traj.slips[rows].sum())
    out["refused_steps"] = int(traj.refused[rows].sum())
    return out


#: an EE that moved further than this along an axis during a commanded step moved along it [m]
MOVED_M = 0.003


def moved_axes(traj: Trajectory, timeline: Timeline, robot: int = 0) -> list[dict[str, Any]]:
    """Per commanded step of the timeline: its label, the stick axes commanded, how far robot
    ``robot``'s EE moved along world x, y, z during it (the largest change from where it was
    when the step began) [m], and the axes it moved along (further than :data:`MOVED_M`)."""
    out = []
    for i, seg in enumerate(timeline.segments):
        rows = np.flatnonzero(traj.segment == i)
        if not rows.size or not any(v != 0 for v in seg.axes):
            continue
        start = traj.ee[rows[0] - 1, robot]
        d = np.abs(traj.ee[rows, robot] - start).max(axis=0)
        out.append({"segment": i, "label": seg.label,
                    "axes": [a for a, v in zip(("x", "y", "z", "roll", "pitch", "yaw"),
                                               seg.axes) if v != 0],
                    "moved_m": [float(v) for v in d],
                    "moved_axes": [c for c, v in zip("xyz", d) if v > MOVED_M]})
    return out


def segment_rows(traj: Trajectory, timeline: Timeline, i: int) -> np.ndarray:
    """The bool row mask (N+1,) of timeline segment ``i``."""
    return traj.segment == i


def check_rows(traj: Trajectory, timeline: Timeline, modes: Sequence[Mode], check: Check
               ) -> np.ndarray:
    """The rows a check's ``where`` selects."""
    rows = traj.segment >= 0
    if check.groups:
        rows &= np.isin([modes[m].group for m in traj.mode], check.groups)
    if check.labels:
        ok = [i for i, s in enumerate(timeline.segments) if s.label in check.labels]
        rows &= np.isin(traj.segment, ok)
    rows &= (traj.t > check.t_from + 1e-9) & (traj.t <= check.t_until + 1e-9)
    return rows


@dataclass(frozen=True)
class CheckResult:
    """One bound of one check: ``value <= bound`` (``None`` value: nothing to measure)."""

    check: int
    where: str
    metric: str
    value: float | None
    bound: float

    @property
    def passed(self) -> bool:
        return self.value is not None and self.value <= self.bound

    def line(self) -> str:
        v = "no samples" if self.value is None else f"{self.value:.4g}"
        mark = "ok  " if self.passed else "FAIL"
        return f"{mark} check {self.check} [{self.where}]: {self.metric} = {v} (<= {self.bound:g})"


def evaluate(traj: Trajectory, timeline: Timeline, checks: Sequence[Check],
             grasp: str = "weld") -> tuple[dict[str, Any], list[CheckResult]]:
    """Metrics JSON (overall, per segment, per mode group present, per check: every metric over
    the check's rows, and the bounded ones as ``values``) and every check's result, for a run
    whose hands held by ``grasp`` (checks for another grasp kind are left out)."""
    modes = timeline.modes
    s = samples(traj, timeline, modes)
    overall = metrics_of(traj, s, traj.segment >= 0)
    segs = []
    for i, seg in enumerate(timeline.segments):
        rows = segment_rows(traj, timeline, i)
        if not rows.any():
            continue
        m = modes[seg.mode]
        entry = {
            "index": i, "label": seg.label, "step": seg.step, "mode": seg.mode,
            "mode_label": m.label, "group": m.group,
            "t_start": seg.start * timeline.control_dt, "t_end": seg.stop * timeline.control_dt,
            "axes": list(seg.axes), "grip": list(seg.grip),
        }
        if i in s.circles:
            c, ax, radii = s.circles[i]
            entry["circle"] = {"centre": c.tolist(), "axis": None if ax is None else ax.tolist(),
                               "radii_m": radii.tolist()}
        entry.update(metrics_of(traj, s, rows))
        segs.append(entry)
    groups = np.array([modes[m].group for m in traj.mode])
    by_group = {str(g): metrics_of(traj, s, (traj.segment >= 0) & (groups == g))
                for g in sorted(set(groups[traj.segment >= 0].tolist()))}
    results: list[CheckResult] = []
    check_json = []
    for ch in checks:
        if not ch.applies(grasp):
            continue
        got = metrics_of(traj, s, check_rows(traj, timeline, modes, ch))
        for metric, bound in ch.max.items():
            results.append(CheckResult(ch.index, ch.describe(), metric, got[metric], bound))
        check_json.append({"index": ch.index, "where": ch.describe(), "max": dict(ch.max),
                           "values": {k: got[k] for k in ch.max}, "metrics": got,
                           "passed": all(r.passed for r in results if r.check == ch.index)})
    doc = {
        "termination": traj.termination,
        "completed": not traj.termination,
        "overall": overall,
        "segments": segs,
        "by_group": by_group,
        "checks": check_json,
        "passed": all(r.passed for r in results) and not traj.termination,
    }
    return doc, results


__all__ = ["CheckResult", "Samples", "circle_errors", "evaluate", "metrics_of", "mode_runs",
           "rotation_circle", "samples"]
