"""The state trajectory of a run: what the logger records every control step, and its CSV file.

Row 0 is the state after ``reset``; row k (k >= 1) is the state after control step k - 1, with
the command sent in that step. Poses are ground truth from the physics (the controllers only
saw the localiser's estimates, which are recorded too). The EE target of a row is the world
target the arm IK was given in that step; its distance to the EE after the step is the tracking
error that the scripts' group-4 checks bound (RMS <= 3 mm, max <= 8 mm).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.errors import ConfigError
from coopmanip.geometry import quat_to_mat, yaw_of_mat


def _target_position(T: object) -> np.ndarray | None:
    """The position (3,) of a target given as a 4x4 pose or a position; ``None`` stays."""
    if T is None:
        return None
    a = np.asarray(T, dtype=float)
    return a[:3, 3].copy() if a.shape == (4, 4) else a.reshape(3).copy()


class TargetProbe:
    """Records the world EE targets the env hands its arm IK each step.

    It wraps the env's ``ik.solve`` on that instance only and changes nothing it computes.
    :class:`TrajectoryLogger` records its targets for an env whose ``info`` has no
    ``ee_targets``; where ``info`` has them, they are recorded instead.
    """

    def __init__(self, env: Any) -> None:
        self.last: dict[str, np.ndarray | None] = {}
        ik = env.ik
        solve = ik.solve

        def probe(targets, dt, **kw):  # noqa: ANN001 - the IK's own signature
            if not kw:  # a look-ahead solve (its own iterations) is not a step's targets
                self.last = {n: (None if T is None else np.asarray(T, dtype=float)[:3, 3].copy())
                             for n, T in dict(targets).items()}
            return solve(targets, dt, **kw)

        ik.solve = probe


@dataclass
class Trajectory:
    """A run's samples, one row per control step plus the reset row.

    Arrays have ``N + 1`` rows (N control steps); ``n`` robots. Attributes:
        robots: robot names, length n.
        t: time [s], (N+1,).
        mode: mode id in force, (N+1,) (row 0: the mode at reset).
        mode_label: labels, length N+1.
        segment: the timeline segment of the step, (N+1,) (-1 for row 0 or without a timeline).
        axes: command axes, (N+1, 6) (row 0: zeros).
        grip: commanded grip, (N+1, n).
        grasped: arms holding the object, (N+1, n).
        base: ground-truth base ``(x, y, yaw)`` [m, m, rad], (N+1, n, 3).
        base_est: the localiser's estimate of the same, (N+1, n, 3).
        ee: ground-truth EE positions [m], (N+1, n, 3).
        ee_target: the IK's world EE targets [m], (N+1, n, 3); NaN where none.
        object_pos: [m], (N+1, 3); object_quat: wxyz, (N+1, 4).
        internal_force: [N], (N+1,).
        formation_pos: the formation controller's own position error (largest follower) [m],
            (N+1,); NaN outside groups 5, 6.
        formation_yaw: the same for yaw [rad].
        refused: the mode was refused in that step, (N+1,) bool.
        slips: number of grasps that slipped in that step, (N+1,).
        termination: why the run ended early ('' when it ran to the end).
        in_hand: how far the object has slid [mm] and turned [deg] in each hand since its
            grasp closed, (N+1, n, 2); NaN where the hand does not hold it (``None``: not
            recorded, as in files written before it was).
        ee_meas: each EE's position as the tracker of cameras and markers measured it (its
            hand's EE marker plate) [m], (N+1, n, 3); NaN where the hand was unseen (``None``:
            another localiser, which does not measure the hands).
    """

    robots: tuple[str, ...]
    t: np.ndarray
    mode: np.ndarray
    mode_label: list[str]
    segment: np.ndarray
    axes: np.ndarray
    grip: np.ndarray
    grasped: np.ndarray
    base: np.ndarray
    base_est: np.ndarray
    ee: np.ndarray
    ee_target: np.ndarray
    object_pos: np.ndarray
    object_quat: np.ndarray
    internal_force: np.ndarray
    formation_pos: np.ndarray
    formation_yaw: np.ndarray
    refused: np.ndarray
    slips: np.ndarray
    termination: str = ""
    in_hand: np.ndarray | None = None
    ee_meas: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    # ------------------------------------------------------------------ csv

    def columns(self) -> list[str]:
        cols = ["t", "mode", "mode_label", "segment"]
        cols += [f"axis_{a}" for a in ("x", "y", "z", "roll", "pitch", "yaw")]
        for r in self.robots:
            cols += [f"{r}_grip", f"{r}_grasped"]
            cols += [f"{r}_base_{c}" for c in ("x", "y", "yaw")]
            cols += [f"{r}_base_est_{c}" for c in ("x", "y", "yaw")]
            cols += [f"{r}_ee_{c}" for c in "xyz"]
            cols += [f"{r}_ee_target_{c}" for c in "xyz"]
        cols += [f"object_{c}" for c in "xyz"] + [f"object_q{c}" for c in "wxyz"]
        cols += ["internal_force", "formation_pos_err", "formation_yaw_err", "refused", "slips"]
        if self.in_hand is not None:
            for r in self.robots:
                cols += [f"{r}_in_hand_mm", f"{r}_in_hand_deg"]
        if self.ee_meas is not None:
            for r in self.robots:
                cols += [f"{r}_ee_meas_{c}" for c in "xyz"]
        return cols

    def write_csv(self, path: str | Path) -> Path:
        """Write the trajectory; floats at full precision (``repr``), so it reads back bit for
        bit."""
        path = Path(path)
        with path.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns())
            for k in range(len(self.t)):
                row: list[Any] = [repr(float(self.t[k])), int(self.mode[k]), self.mode_label[k],
                                  int(self.segment[k])]
                row += [repr(float(v)) for v in self.axes[k]]
                for i in range(len(self.robots)):
                    row += [int(self.grip[k, i]), int(self.grasped[k, i])]
                    row += [repr(float(v)) for v in self.base[k, i]]
                    row += [repr(float(v)) for v in self.base_est[k, i]]
                    row += [repr(float(v)) for v in self.ee[k, i]]
                    row += [repr(float(v)) for v in self.ee_target[k, i]]
                row += [repr(float(v)) for v in self.object_pos[k]]
                row += [repr(float(v)) for v in self.object_quat[k]]
                row += [repr(float(self.internal_force[k])), repr(float(self.formation_pos[k])),
                        repr(float(self.formation_yaw[k])), int(self.refused[k]),
                        int(self.slips[k])]
                if self.in_hand is not None:
                    row += [repr(float(v)) for v in self.in_hand[k].ravel()]
                if self.ee_meas is not None:
                    row += [repr(float(v)) for v in self.ee_meas[k].ravel()]
                w.writerow(row)
        return path


def read_csv(path: str | Path) -> Trajectory:
    """Read a trajectory written by :meth:`Trajectory.write_csv`."""
    path = Path(path)
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows or rows[0][:4] != ["t", "mode", "mode_label", "segment"]:
        raise ConfigError(f"{path} is not a coopmanip trajectory CSV (its header must start "
                          f"with t, mode, mode_label, segment)")
    head, body = rows[0], rows[1:]
    col = {c: i for i, c in enumerate(head)}
    robots = tuple(c[:-len("_grip")] for c in head if c.endswith("_grip"))

    def num(name: str) -> np.ndarray:
        return np.array([float(r[col[name]]) for r in body])

    def per_robot(fmt: str, comps: Sequence[str]) -> np.ndarray:
        return np.stack([np.stack([num(fmt.format(r=r, c=c)) for c in comps], axis=-1)
                         for r in robots], axis=1)

    return Trajectory(
        robots=robots, t=num("t"), mode=num("mode").astype(int),
        mode_label=[r[col["mode_label"]] for r in body], segment=num("segment").astype(int),
        axes=np.stack([num(f"axis_{a}") for a in ("x", "y", "z", "roll", "pitch", "yaw")], 1),
        grip=np.stack([num(f"{r}_grip") for r in robots], 1).astype(int),
        grasped=np.stack([num(f"{r}_grasped") for r in robots], 1).astype(int),
        base=per_robot("{r}_base_{c}", ("x", "y", "yaw")),
        base_est=per_robot("{r}_base_est_{c}", ("x", "y", "yaw")),
        ee=per_robot("{r}_ee_{c}", "xyz"), ee_target=per_robot("{r}_ee_target_{c}", "xyz"),
        object_pos=np.stack([num(f"object_{c}") for c in "xyz"], 1),
        object_quat=np.stack([num(f"object_q{c}") for c in "wxyz"], 1),
        internal_force=num("internal_force"), formation_pos=num("formation_pos_err"),
        formation_yaw=num("formation_yaw_err"), refused=num("refused").astype(bool),
        slips=num("slips").astype(int),
        in_hand=(per_robot("{r}_in_hand_{c}", ("mm", "deg"))
                 if robots and f"{robots[0]}_in_hand_mm" in col else None),
        ee_meas=(per_robot("{r}_ee_meas_{c}", "xyz")
                 if robots and f"{robots[0]}_ee_meas_x" in col else None),
    )


@dataclass
class TrajectoryLogger:
    """Records a :class:`Trajectory` from an env (a ``CoopManipEnv``, unwrapped).

    Call :meth:`reset` after ``env.reset`` and :meth:`step` after every ``env.step``.
    """

    env: Any
    _rows: dict[str, list] = field(default_factory=dict)

    def __post_init__(self) -> None:
        env = self.env
        m = env.model
        self.robots = tuple(r.name for r in env.layout.robots)
        self._base_ids = [m.body(r.base_body).id for r in env.layout.robots]
        self._base_bodies = [r.base_body for r in env.layout.robots]
        self._ee_ids = [m.site(r.ee_site).id for r in env.layout.robots]
        self._obj = m.body(env.layout.object_body).id
        self.probe = TargetProbe(env)
        self.termination = ""
        # the tracker of cameras and markers measures the hands: their EE sites, in the hands
        hands = getattr(env.localiser, "hands", ())
        self._hands = tuple(hands) if len(hands) == len(self.robots) else ()
        self._ee_in_hand = [m.site_pos[s].copy() for s in self._ee_ids]

    def _sample(self, mode: int, label: str, segment: int, axes: np.ndarray, grip: np.ndarray,
                internal: float, form: dict, refused: bool, slips: int,
                in_hand: dict | None = None) -> None:
        d = self.env.data
        n = len(self.robots)
        base = np.array([[d.xpos[b][0], d.xpos[b][1], yaw_of_mat(d.xmat[b])]
                         for b in self._base_ids])
        est = np.zeros((n, 3))
        for i, body in enumerate(self._base_bodies):
            e = self.env.localiser.estimate(body)
            # the estimate's heading from its matrix, as the truth's from xmat
            est[i] = (e.pos[0], e.pos[1], yaw_of_mat(quat_to_mat(e.quat)))
        tgt = np.full((n, 3), np.nan)
        for i, r in enumerate(self.robots):
            v = self.probe.last.get(r)
            if v is not None:
                tgt[i] = v
        fp = max((e[0] for e in form.values()), default=math.nan)
        fy = max((abs(e[1]) for e in form.values()), default=math.nan)
        row = {
            "t": float(d.time), "mode": mode, "mode_label": label, "segment": segment,
            "axes": np.asarray(axes, dtype=float).copy(), "grip": np.asarray(grip).copy(),
            "grasped": self.env.grasp.grasped(d).astype(int), "base": base, "base_est": est,
            "ee": np.array([d.site_xpos[s] for s in self._ee_ids]), "ee_target": tgt,
            "object_pos": d.xpos[self._obj].copy(), "object_quat": d.xquat[self._obj].copy(),
            "internal_force": float(internal), "formation_pos": float(fp),
            "formation_yaw": float(fy), "refused": bool(refused), "slips": int(slips),
            "in_hand": np.array([[1e3 * v[0], v[1]] if v is not None else [np.nan, np.nan]
                                 for v in ((in_hand or {}).get(r) for r in self.robots)],
                                dtype=float).reshape(n, 2),
        }
        if self._hands:
            meas = np.full((n, 3), np.nan)
            for i, hand in enumerate(self._hands):
                e = self.env.localiser.estimate(hand)
                if e.status == "tracked":
                    meas[i] = e.pos + quat_to_mat(e.quat) @ self._ee_in_hand[i]
            row["ee_meas"] = meas
        for k, v in row.items():
            self._rows.setdefault(k, []).append(v)

    def reset(self, info: dict) -> None:
        """Record the state after ``env.reset`` (row 0)."""
        self._rows = {}
        self.probe.last = {}
        self.termination = ""
        self._sample(self.env.mode.id, info.get("mode_label", self.env.mode.label), -1,
                     np.zeros(6), self.env.grasp.grasped(self.env.data).astype(int), 0.0, {},
                     False, 0, info.get("in_hand_motion"))

    def step(self, action: dict, info: dict, segment: int = -1) -> None:
        """Record the state after one ``env.step(action)`` that returned ``info``."""
        slips = sum(1 for e in info.get("grasp_events", []) if e.kind == "slipped")
        if "ee_targets" in info:  # the env's own report, if it gives one, wins over the probe
            self.probe.last = {n: _target_position(T) for n, T in info["ee_targets"].items()}
        self._sample(int(action["mode"]), info["mode_label"], segment, action["axes"],
                     action["grip"], info["internal_force"], info.get("formation_error", {}),
                     bool(info.get("mode_refused")), slips, info.get("in_hand_motion"))
        if info.get("termination"):
            self.termination = info["termination"]

    def trajectory(self) -> Trajectory:
        r = self._rows
        return Trajectory(
            robots=self.robots, t=np.array(r["t"]), mode=np.array(r["mode"], dtype=int),
            mode_label=list(r["mode_label"]), segment=np.array(r["segment"], dtype=int),
            axes=np.array(r["axes"]), grip=np.array(r["grip"], dtype=int),
            grasped=np.array(r["grasped"], dtype=int), base=np.array(r["base"]),
            base_est=np.array(r["base_est"]), ee=np.array(r["ee"]),
            ee_target=np.array(r["ee_target"]), object_pos=np.array(r["object_pos"]),
            object_quat=np.array(r["object_quat"]),
            internal_force=np.array(r["internal_force"]),
            formation_pos=np.array(r["formation_pos"]),
            formation_yaw=np.array(r["formation_yaw"]), refused=np.array(r["refused"]),
            slips=np.array(r["slips"], dtype=int), termination=self.termination,
            in_hand=np.array(r["in_hand"]),
            ee_meas=np.array(r["ee_meas"]) if "ee_meas" in r else None,
        )


def max_difference(a: Trajectory, b: Trajectory) -> float:
    """The largest absolute difference between two trajectories' numeric columns (NaN equal to
    NaN); ``inf`` if their shapes or discrete columns differ."""
    if a.robots != b.robots or len(a) != len(b):
        return math.inf
    if not (np.array_equal(a.mode, b.mode) and np.array_equal(a.grip, b.grip)
            and np.array_equal(a.grasped, b.grasped)):
        return math.inf
    worst = 0.0
    names = ["t", "axes", "base", "base_est", "ee", "ee_target", "object_pos", "object_quat",
             "internal_force", "formation_pos", "formation_yaw"]
    if (a.in_hand is None) != (b.in_hand is None):
        return math.inf
    if a.in_hand is not None:
        names.append("in_hand")
    if (a.ee_meas is None) != (b.ee_meas is None):
        return math.inf
    if a.ee_meas is not None:
        names.append("ee_meas")
    for name in names:
        x, y = getattr(a, name), getattr(b, name)
        nx, ny = np.isnan(x), np.isnan(y)
        if not np.array_equal(nx, ny):
            return math.inf
        if (~nx).any():
            worst = max(worst, float(np.max(np.abs(x[~nx] - y[~nx]))))
    return worst


__all__ = ["TargetProbe", "Trajectory", "TrajectoryLogger", "max_difference", "read_csv"]
