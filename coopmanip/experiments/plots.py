"""The plots of a replay (matplotlib, Agg canvas: no display and no pyplot state).

- :func:`plot_circle`: Figures 7 and 8 of the paper, each EE's world path in the plane of the
  rotation with the circle of the initial EE distance (dashed), and the radial error.
- :func:`plot_sequence`: Figure 9, X/Y/Z of every EE against time with the mode intervals
  shaded and labelled.
- :func:`plot_following`: Figure 13, both bases' positions and their difference against time,
  with our relative-pose error stated next to the paper's 0.3-0.5 m.
- :func:`plot_ee_axes`: Figures 14 and 15, one EE's Cartesian position against time under the
  bimanual mode's rotation references, above the references themselves, each commanded step
  labelled with the axes it moved the EE along.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from coopmanip.experiments.metrics import MOVED_M, mode_runs, moved_axes, samples

if TYPE_CHECKING:  # pragma: no cover
    from coopmanip.experiments.replay import ReplayResult

GROUP_COLOURS = {1: "#4c72b0", 2: "#dd8452", 3: "#55a868", 4: "#c44e52", 5: "#8172b3",
                 6: "#937860"}
# r1 red, r2 blue: the paper's Figures 7-8 (Kinova red, ViperX blue)
ROBOT_COLOURS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf"]
PAPER_FOLLOWING_M = (0.3, 0.5)  # the paper's Figure 13 drift between the real bases [m]


def _figure(w: float, h: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: str | Path) -> Path:
    path = Path(path)
    fig.savefig(path)
    return path


def _fidelity_note(res: ReplayResult) -> str:
    m = res.metrics
    bases = (f"legged bases {m['base_fidelity']}" if m["legged"]
             else "/".join(m["base_kinds"]) + " bases")
    return f"scene {m['scene']}, {bases}, localisation {m['localisation']}"


def _shade_modes(ax: Any, res: ReplayResult, label: bool) -> None:
    traj, modes = res.trajectory, res.timeline.modes
    for first, stop, mid in mode_runs(traj):
        t0, t1 = traj.t[first - 1], traj.t[stop - 1]
        g = modes[mid].group
        ax.axvspan(t0, t1, color=GROUP_COLOURS[g], alpha=0.12, lw=0)
        ax.axvline(t0, color="0.6", lw=0.5)
        if label:
            ax.text((t0 + t1) / 2, 1.02, modes[mid].label.replace(" about fixed object",
                                                                  " (obj fixed)"),
                    transform=ax.get_xaxis_transform(), rotation=90, ha="center", va="bottom",
                    fontsize=7, color=GROUP_COLOURS[g])
    # the commanded intervals: a darker strip along the bottom
    for seg in res.timeline.segments:
        if any(v != 0 for v in seg.axes):
            t0, t1 = seg.start * res.timeline.control_dt, seg.stop * res.timeline.control_dt
            ax.axvspan(t0, t1, ymin=0, ymax=0.03, color=GROUP_COLOURS[modes[seg.mode].group],
                       alpha=0.9, lw=0)


def plot_sequence(res: ReplayResult, path: str | Path, title: str | None = None) -> Path:
    """X, Y, Z of every EE [m] against time [s], the mode intervals shaded and labelled."""
    traj = res.trajectory
    fig = _figure(11, 7.5)
    axs = fig.subplots(3, 1, sharex=True)
    for c, ax in enumerate(axs):
        for i, r in enumerate(traj.robots):
            ax.plot(traj.t, traj.ee[:, i, c], color=ROBOT_COLOURS[i % 6], lw=1.4,
                    label=f"EE {r}")
        ax.set_ylabel(f"EE {'XYZ'[c]} (world) [m]")
        ax.grid(alpha=0.3)
        _shade_modes(ax, res, label=(c == 0))
    # grip changes: where the commanded grip differs from the previous step's
    changes = np.nonzero(np.any(np.diff(traj.grip, axis=0) != 0, axis=1))[0] + 1
    for k in changes:
        t_c = traj.t[k - 1]
        closed = [r for i, r in enumerate(traj.robots) if traj.grip[k, i]]
        for ax in axs:
            ax.axvline(t_c, color="k", lw=1.0, ls="--")
        axs[-1].text(t_c, 0.97, " grip: " + ("+".join(closed) + " closed" if closed else
                                             "all open"),
                     transform=axs[-1].get_xaxis_transform(), fontsize=7, va="top")
    axs[-1].set_xlabel("time [s]")
    axs[-1].set_xlim(traj.t[0], traj.t[-1])
    from matplotlib.patches import Patch

    from coopmanip.controllers.modes import GROUP_NAMES

    present = sorted({res.timeline.modes[m].group for m in traj.mode})
    handles, _ = axs[0].get_legend_handles_labels()
    handles += [Patch(color=GROUP_COLOURS[g], alpha=0.35, label=f"group {g}: {GROUP_NAMES[g]}")
                for g in present]
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=8)
    fig.suptitle(title or f"{res.script.name}: EE positions through the mode sequence "
                          f"(shaded: mode in force; bottom strip: stick commanded)\n"
                          f"{_fidelity_note(res)}", fontsize=10)
    return _save(fig, path)


def _rotation_segments(res: ReplayResult) -> list[int]:
    s = samples(res.trajectory, res.timeline, res.timeline.modes)
    return sorted(s.circles)


def plot_circle(res: ReplayResult, path: str | Path, title: str | None = None) -> Path:
    """Figures 7-8: each EE's path in the rotation plane with the dashed circle of the initial
    EE distance, and the radial error against time."""
    traj, tl = res.trajectory, res.timeline
    s = samples(traj, tl, tl.modes)
    segs = sorted(s.circles)
    if not segs:
        return plot_sequence(res, path, title)
    first = tl.segments[segs[0]]
    centre, axis, radii = s.circles[segs[0]]
    mode = tl.modes[first.mode]
    idx = [traj.robots.index(a) for a in mode.arms]
    row0 = first.start
    # in-plane coordinates: yaw -> top view (x, y); roll -> (along the diameter, z)
    yaw_plot = axis is not None and abs(axis[2]) > 0.9
    if yaw_plot:
        u, v = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
        names = ("world x [m]", "world y [m]")
    else:
        d = traj.ee[row0, idx[0]] - traj.ee[row0, idx[1]]
        d[2] = 0
        u = d / max(np.linalg.norm(d), 1e-12)
        v = np.array([0, 0, 1.0])
        names = (f"along the initial grasp diameter ({mode.arms[1]} -> {mode.arms[0]}) [m]",
                 "world z [m]")
    last = tl.segments[segs[-1]].stop
    rows = slice(row0, min(last, len(traj) - 1) + 1)
    fig = _figure(11, 5.2)
    a0, a1 = fig.subplots(1, 2, width_ratios=[1.1, 1])
    D = float(np.linalg.norm(traj.ee[row0, idx[0]] - traj.ee[row0, idx[1]]))
    ang = np.linspace(0, 2 * math.pi, 361)
    cu, cv = float(centre @ u), float(centre @ v)
    a0.plot(cu + D / 2 * np.cos(ang), cv + D / 2 * np.sin(ang), "k--", lw=1,
            label=f"circle of the initial EE distance (D = {D:.3f} m)")
    for j, i in enumerate(idx):
        p = traj.ee[rows, i]
        a0.plot(p @ u, p @ v, color=ROBOT_COLOURS[i % 6], lw=2.0, label=f"EE {traj.robots[i]}")
        a0.plot(p[0] @ u, p[0] @ v, "o", color=ROBOT_COLOURS[i % 6], ms=6)
        del j
    a0.plot(cu, cv, "k+", ms=10, label="grasp centre")
    a0.set_aspect("equal", adjustable="datalim")
    a0.set_xlabel(names[0])
    a0.set_ylabel(names[1])
    a0.grid(alpha=0.3)
    a0.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    a0.set_title(("top view: yaw of the held object" if yaw_plot else
                  "vertical plane of the diameter: roll of the held object"), fontsize=9)
    t = traj.t
    for i in idx:
        a1.plot(t[rows], 1e3 * s.radial[rows, i], color=ROBOT_COLOURS[i % 6],
                label=f"EE {traj.robots[i]} radial error")
        a1.plot(t[rows], 1e3 * s.circle[rows, i], color=ROBOT_COLOURS[i % 6], ls=":",
                label=f"EE {traj.robots[i]} distance to the circle")
    for k in segs:
        sg = tl.segments[k]
        a1.axvspan(sg.start * tl.control_dt, sg.stop * tl.control_dt, color="0.85", lw=0)
        a1.text((sg.start + sg.stop) / 2 * tl.control_dt, 0.98, sg.label, rotation=90,
                transform=a1.get_xaxis_transform(), ha="center", va="top", fontsize=7)
    a1.axhline(3, color="k", lw=0.8, ls="--")
    a1.axhline(-3, color="k", lw=0.8, ls="--", label="target (max): 3 mm")
    cmax = np.nanmax(s.circle[rows][:, idx]) * 1e3
    a1.set_title(f"distance to the circle: max {cmax:.2f} mm", fontsize=9)
    a1.set_xlabel("time [s]")
    a1.set_ylabel("error [mm]")
    a1.grid(alpha=0.3)
    a1.legend(fontsize=7, loc="lower left")
    fig.suptitle(title or f"{res.script.name}: EE world paths during the rotations "
                          f"({_fidelity_note(res)})", fontsize=10)
    return _save(fig, path)


def _shade_steps(ax: Any, res: ReplayResult, label: bool) -> None:
    """Shade the commanded steps (grey) and label them with the step labels."""
    tl = res.timeline
    for seg in tl.segments:
        if not any(v != 0 for v in seg.axes):
            continue
        t0, t1 = seg.start * tl.control_dt, seg.stop * tl.control_dt
        ax.axvspan(t0, t1, color="0.5", alpha=0.12, lw=0)
        if label:
            ax.text((t0 + t1) / 2, 0.97, seg.label, transform=ax.get_xaxis_transform(),
                    ha="center", va="top", fontsize=8)


def plot_following(res: ReplayResult, path: str | Path, title: str | None = None) -> Path:
    """Figure 13: both bases' x, y against time, the change of their difference, and the
    formation error."""
    traj, tl = res.trajectory, res.timeline
    s = samples(traj, tl, tl.modes)
    fig = _figure(11, 8)
    axs = fig.subplots(3, 1, sharex=True)
    t = traj.t
    for i, r in enumerate(traj.robots):
        for c, ls in ((0, "-"), (1, "--")):
            axs[0].plot(t, traj.base[:, i, c], color=ROBOT_COLOURS[i % 6], ls=ls,
                        label=f"base {r} {'xy'[c]}")
    axs[0].set_ylabel("base position (world) [m]")
    axs[0].legend(fontsize=8, ncol=4, loc="lower left")
    runs = [(a, b, m) for a, b, m in mode_runs(traj) if tl.modes[m].group in (5, 6)]
    li, fi, entry = 0, 1, 0
    if runs:
        mode = tl.modes[runs[0][2]]
        li, fi = traj.robots.index(mode.bases[0]), traj.robots.index(mode.followers[0])
        entry = runs[0][0] - 1
    diff = traj.base[:, fi, :2] - traj.base[:, li, :2]
    d0 = diff[entry]
    for c, ls in ((0, "-"), (1, "--")):
        axs[1].plot(t, 100 * (diff[:, c] - d0[c]), color="k", ls=ls,
                    label=f"{'xy'[c]} of {traj.robots[fi]} - {traj.robots[li]}, minus its "
                          f"value at entry ({d0[c]:.2f} m)")
    axs[1].set_ylabel("change of the bases'\ndifference [cm]")
    axs[1].legend(fontsize=8, loc="upper left", ncol=2, framealpha=0.9)
    axs[2].plot(t, 100 * s.formation_pos, color="#8172b3",
                label="relative position error [cm] (ground truth, leader frame)")
    axs[2].plot(t, np.degrees(s.formation_yaw), color="#55a868",
                label="relative heading error [deg]")
    axs[2].axhline(3, color="k", lw=0.8, ls="--", label="target (RMS): 3 cm, 2 deg")
    axs[2].axhline(2, color="k", lw=0.6, ls=":")
    # our figure over the commanded part (after the first stick command)
    moving = [sg.start for sg in tl.segments if any(v != 0 for v in sg.axes)]
    rows = np.isfinite(s.formation_pos) & (t > (moving[0] * tl.control_dt if moving else 0))
    err = s.formation_pos[rows]
    text = ("ours (closed loop): " + (f"RMS {100 * np.sqrt(np.mean(err ** 2)):.1f} cm, "
                                      f"max {100 * err.max():.1f} cm" if err.size else "n/a")
            + f"\npaper (open loop, real A1 + Aliengo): {100 * PAPER_FOLLOWING_M[0]:.0f}-"
            f"{100 * PAPER_FOLLOWING_M[1]:.0f} cm")
    axs[2].text(0.99, 0.95, text, transform=axs[2].transAxes, ha="right", va="top",
                fontsize=9, bbox={"fc": "white", "ec": "0.7"})
    axs[2].set_ylabel("formation error")
    axs[2].set_xlabel("time [s]")
    axs[2].legend(fontsize=8, loc="upper left")
    for ax in axs:
        ax.grid(alpha=0.3)
        _shade_steps(ax, res, label=(ax is axs[0]))
    axs[-1].set_xlim(t[0], t[-1])
    mode_txt = tl.modes[runs[0][2]].label if runs else "no formation mode"
    fig.suptitle(title or f"{res.script.name}: {mode_txt}, leader {traj.robots[li]}, "
                          f"follower {traj.robots[fi]} ({_fidelity_note(res)})", fontsize=10)
    return _save(fig, path)


def plot_ee_axes(res: ReplayResult, path: str | Path, title: str | None = None,
                 robot: int = 0) -> Path:
    """Figures 14-15: robot ``robot``'s EE x, y, z [cm] from where it started against time,
    and the rotation references (the roll, pitch, yaw sticks) below; each commanded step is
    shaded and labelled with the axes it moved the EE along (over :data:`MOVED_M`)."""
    traj, tl = res.trajectory, res.timeline
    fig = _figure(11, 7)
    ax, ax_in = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1.2))
    t = traj.t
    moving = [sg.start for sg in tl.segments if any(v != 0 for v in sg.axes)]
    k0 = moving[0] if moving else 0  # the row of the state before the first command
    for c, colour in enumerate(("#d62728", "#2ca02c", "#1f77b4")):
        ax.plot(t, 100 * (traj.ee[:, robot, c] - traj.ee[k0, robot, c]), color=colour,
                lw=1.5, label=f"EE {'xyz'[c]} (world)")
        if traj.ee_meas is not None:  # as the tracker's EE markers measured it
            ax.plot(t, 100 * (traj.ee_meas[:, robot, c] - traj.ee[k0, robot, c]),
                    color=colour, lw=0.8, ls=":",
                    label=f"EE {'xyz'[c]}, measured by the EE markers")
    ax.set_ylabel(f"EE {traj.robots[robot]} position,\nfrom where it started [cm]")
    ax.legend(fontsize=8, loc="lower left", ncol=3)
    for entry in moved_axes(traj, tl, robot):
        step = tl.segments[entry["segment"]]
        t0, t1 = step.start * tl.control_dt, step.stop * tl.control_dt
        ax.axvspan(t0, t1, color="0.5", alpha=0.12, lw=0)
        ax.text((t0 + t1) / 2, 0.98, f"{step.label}\nmoves {', '.join(entry['moved_axes']) or '-'}",
                transform=ax.get_xaxis_transform(), ha="center", va="top", fontsize=7)
    for a, name, colour in ((3, "roll", "#8172b3"), (4, "pitch", "#937860"),
                            (5, "yaw", "#dd8452")):
        ax_in.step(t, traj.axes[:, a], where="pre", color=colour, lw=1.3, label=name)
    ax_in.set_ylabel("reference\n(stick)")
    ax_in.set_ylim(-1.05, 1.05)
    ax_in.legend(fontsize=8, loc="lower left", ncol=3)
    ax_in.set_xlabel("time [s]")
    for a in (ax, ax_in):
        a.grid(alpha=0.3)
    ax_in.set_xlim(t[0], t[-1])
    fig.suptitle(title or f"{res.script.name}: EE {traj.robots[robot]}'s Cartesian position "
                          f"under rotation references, bimanual mode ({_fidelity_note(res)})",
                 fontsize=10)
    return _save(fig, path)


def plot_experiment(res: ReplayResult, path: str | Path) -> Path:
    """The script's own plot (its ``plot`` field)."""
    kind = res.script.plot
    if kind == "ee_axes":
        return plot_ee_axes(res, path)
    if kind == "circle":
        return plot_circle(res, path)
    if kind == "following":
        return plot_following(res, path)
    return plot_sequence(res, path)


def plot_timeline(res: ReplayResult, path: str | Path) -> Path:
    """The generic timeline plot, :func:`plot_sequence`, for scripts whose own plot is another."""
    return plot_sequence(res, path)


__all__ = ["MOVED_M", "plot_circle", "plot_ee_axes", "plot_experiment",
           "plot_following", "plot_sequence", "plot_timeline"]
