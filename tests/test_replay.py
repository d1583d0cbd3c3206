"""Scripts: the YAML format, its errors, the timeline, replay outputs, determinism, metrics, and
the shipped experiments replayed in full against issues 4 and 5's figures."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from coopmanip.cli import main
from coopmanip.controllers.modes import enumerate_modes
from coopmanip.errors import ScriptError
from coopmanip.experiments import plots
from coopmanip.experiments.metrics import circle_errors, rotation_circle
from coopmanip.experiments.replay import Progress, replay
from coopmanip.experiments.trajectory import max_difference, read_csv
from coopmanip.policies.script import (
    ScriptedOperator,
    compile_timeline,
    load_script,
    loads_script,
    shipped_scripts,
)

SHORT = """
name: short
scene: fixed-pair
localisation: ground-truth
seed: 0
initial_mode: 4 bimanual r1+r2
steps:
  - {duration: 0.5, label: settle}
  - {duration: 0.5, mode: 4 bimanual r1+r2, axes: {z: 0.5}, label: up}
  - {time: 1.2, duration: 0.3, mode: [4, 0], axes: [0, 0, 0, 0, 0, -0.5], label: yaw}
checks:
  - where: {labels: [up]}
    max: {internal_force_max_N: 60}
"""


# ------------------------------------------------------------------------ the format


def test_timeline_times_durations_gaps_and_persistence():
    s = loads_script("""
scene: paper-real
steps:
  - {duration: 1.0, mode: 1 base r2, axes: {x: 0.5}}
  - {time: 2.0, duration: 0.5, mode: [1, 2], axes: [0, 0, 1, 0, 0, 0], grip: {r1: 0}}
  - {duration: 0.25, axes: {yaw: -1}, label: turn}
  - {time: 3.0, grip: [1, 1]}
end: 4.0
""", name="t")
    tl = compile_timeline(s)
    modes = enumerate_modes("paper-real")
    got = [(sg.start, sg.stop, modes[sg.mode].label, sg.axes, sg.grip, sg.label)
           for sg in tl.segments]
    assert got == [
        (0, 20, "1 base r2", (0.5, 0, 0, 0, 0, 0), (1, 1), "1 base r2: x +0.5"),
        (20, 40, "1 base r2", (0,) * 6, (1, 1), "hold"),  # a gap: zero axes, last mode
        (40, 50, "1 arm r1", (0, 0, 1.0, 0, 0, 0), (0, 1), "1 arm r1: z +1"),
        (50, 55, "1 arm r1", (0, 0, 0, 0, 0, -1.0), (0, 1), "turn"),  # mode and grip persist
        (55, 60, "1 arm r1", (0,) * 6, (0, 1), "hold"),
        (60, 80, "1 arm r1", (0,) * 6, (1, 1), "1 arm r1"),  # lasts until 'end'
    ]
    assert tl.duration == pytest.approx(4.0) and tl.initial_mode == modes[1].id
    op = ScriptedOperator(tl)
    a = op.action_at(45)
    assert a["mode"] == 2 and a["axes"].dtype == np.float32 and a["axes"][2] == 1.0
    assert a["grip"].tolist() == [0, 1] and a["grip"].dtype == np.int8
    with pytest.raises(ScriptError, match="outside"):
        op.action_at(80)


@pytest.mark.parametrize("body,where,field", [
    ("  - {duration: 1.0}\n  - {duration: -1.0}\n", "step 2", "'duration'"),
    ("  - {duration: 1.0}\n  - {duration: 1.0, mode: 4 bimanul r1+r2}\n", "step 2", "'mode'"),
    ("  - {duration: 1.0, axes: {yawn: 1}}\n", "step 1", "'axes'"),
    ("  - {duration: 1.0, axes: {x: 1.5}}\n", "step 1", "'axes'"),
    ("  - {duration: 1.0, axes: [0, 0, 0]}\n", "step 1", "'axes'"),
    ("  - {duration: 1.0}\n  - {time: 0.5, duration: 1.0}\n", "step 2", "'time'"),
    ("  - {duration: 1.03}\n", "step 1", "'duration'"),
    ("  - {duration: 1.0, grip: {r3: 1}}\n", "step 1", "'grip'"),
    ("  - {duration: 1.0, grip: [1, 2]}\n", "step 1", "'grip'"),
    ("  - {duration: 1.0, mode: [5, 0]}\n", "step 1", "'mode'"),
    ("  - {duration: 1.0, mode: [4, 1]}\n", "step 1", "'mode'"),
    ("  - {duration: 1.0, speed: 2}\n", "step 1", "'speed'"),
    ("  - {mode: 4 bimanual r1+r2}\n", "step 1", "'duration'"),
    ("  - {time: 1.0}\n", "step 1", "'duration'"),
])
def test_malformed_scripts_name_the_step_and_the_field(body, where, field):
    text = "scene: fixed-pair\nsteps:\n" + body
    with pytest.raises(ScriptError) as err:
        compile_timeline(loads_script(text, "bad.yaml", "bad"))
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("bad.yaml: ")
    assert where in msg and field in msg, msg


@pytest.mark.parametrize("text,field", [
    ("scene: fixed-pair\nsteps:\n  - {duration: 1.0\n", "line 4"),
    ("scene: fixed-pear\nsteps:\n  - {duration: 1.0}\n", "'scene'"),
    ("scene: fixed-pair\nstesp:\n  - {duration: 1.0}\n", "'stesp'"),
    ("scene: fixed-pair\nsteps: []\n", "'steps'"),
    ("scene: fixed-pair\nlocalisation: gps\nsteps:\n  - {duration: 1}\n", "'localisation'"),
    ("scene: fixed-pair\nsteps:\n  - {duration: 1}\nchecks:\n  - max: {rms: 1}\n", "'rms'"),
])
def test_malformed_script_files(text, field):
    with pytest.raises(ScriptError, match=field) as err:
        s = loads_script(text, "bad.yaml", "bad")
        compile_timeline(s)
    assert "\n" not in str(err.value)


def test_the_cli_rejects_a_malformed_script_with_code_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    bad = tmp_path / "bad.yaml"
    for body in ("  - {duration: 1.0}\n  - {duration: 1.0, axes: {yawn: 1}}\n",
                 "  - {duration: -2}\n", "  - {duration: 1, mode: nope}\n", "  - {duration: 1\n"):
        bad.write_text("scene: fixed-pair\nsteps:\n" + body)
        assert main(["replay", str(bad), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "bad.yaml" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml", "out"]
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert main(["replay", "fig99", "--out", str(out)]) == 2
    assert "fig9_sequence" in capsys.readouterr().err


def test_a_failure_while_writing_leaves_nothing_half_done(tmp_path, monkeypatch):
    def broken(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(plots, "plot_experiment", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        replay(loads_script(SHORT, "short.yaml", "short"), tmp_path / "out", progress=False)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------ replaying


def test_replay_writes_csv_json_png_and_is_deterministic(tmp_path):
    script = loads_script(SHORT, "short.yaml", "short")
    a = replay(script, tmp_path / "a", progress=False)
    b = replay(script, tmp_path / "b", progress=False, plots=False)
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["short.png", "short_metrics.json", "short_trajectory.csv"]
    csv_a = (tmp_path / "a" / "short_trajectory.csv").read_bytes()
    assert csv_a == (tmp_path / "b" / "short_trajectory.csv").read_bytes()
    traj = read_csv(tmp_path / "a" / "short_trajectory.csv")
    assert max_difference(traj, a.trajectory) == 0.0
    assert len(traj) == a.timeline.n_steps + 1 == 31
    assert traj.mode_label[-1] == "4 bimanual r1+r2" and traj.segment[-1] == 3
    # the 'up' step moved the object up at 0.05 m/s for 0.5 s
    up = (traj.t > 0.5 + 1e-9) & (traj.t <= 1.0 + 1e-9)
    dz = traj.object_pos[up][-1, 2] - traj.object_pos[up][0, 2]
    assert 0.015 < dz < 0.03
    m = json.loads((tmp_path / "a" / "short_metrics.json").read_text())
    assert m["completed"] and m["checks"][0]["passed"] and m["passed"]
    assert [s["label"] for s in m["segments"]] == ["settle", "up", "hold", "yaw"]
    assert m["segments"][3]["circle"]["axis"] == pytest.approx([0, 0, 1])
    assert m["overall"]["ee_tracking_rms_mm"] > 0
    png = (tmp_path / "a" / "short.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert b.metrics["overall"] == a.metrics["overall"]


def test_the_seed_and_the_scene_can_be_overridden(tmp_path):
    script = loads_script(SHORT.replace("ground-truth", "optitrack"), "short.yaml", "short")
    a = replay(script, None, progress=False)
    b = replay(script, None, seed=1, progress=False)
    assert max_difference(a.trajectory, b.trajectory) > 0  # other tracker noise
    c = replay(script, None, scene="paper-sim", progress=False)
    assert c.metrics["scene"] == "paper-sim" and c.trajectory.robots == ("r1", "r2")
    with pytest.raises(ScriptError, match="'scene'"):
        replay(script, None, scene="papersim")


def test_progress_bar_draws_on_a_stream():
    import io

    s = io.StringIO()
    p = Progress(10.0, "x", enabled=True, stream=s, every_s=0.0)
    p.update(5.0)
    p.close(10.0)
    text = s.getvalue()
    assert " 50.0%" in text and "100.0%" in text and text.endswith("\n")
    quiet = io.StringIO()
    Progress(10.0, "x", enabled=False, stream=quiet).update(5.0)
    assert quiet.getvalue() == ""


def test_circle_metric_is_zero_on_the_circle_and_counts_mm_off_it():
    modes = enumerate_modes("fixed-pair")
    bimanual = [m for m in modes if m.group == 4][0]
    ee0 = np.array([[-0.37, 0.0, 0.6], [0.37, 0.0, 0.6]])
    roll = rotation_circle(bimanual, (0, 0, 0, 1.0, 0, 0), ee0, ("r1", "r2"))
    centre, axis, radii = roll
    assert centre == pytest.approx([0, 0, 0.6]) and radii == pytest.approx([0.37, 0.37])
    assert abs(axis @ [1, 0, 0]) < 1e-12 and abs(axis @ [0, 0, 1]) < 1e-12  # horizontal, ⟂ x
    ang = np.linspace(0, 0.5, 20)
    path = np.stack([-0.37 * np.cos(ang), 0 * ang, 0.6 + 0.37 * np.sin(ang)], 1)
    tot, rad = circle_errors(path, centre, axis, 0.37, ee0[0])
    assert np.max(tot) < 1e-12
    tot, rad = circle_errors(path * [1, 1, 1] + [0, 0.002, 0], centre, axis, 0.37, ee0[0])
    assert np.max(tot) == pytest.approx(0.002) and np.max(np.abs(rad)) < 1e-12  # out of plane
    outward = centre + (path - centre) * (0.371 / 0.37)
    tot, rad = circle_errors(outward, centre, axis, 0.37, ee0[0])
    assert rad == pytest.approx(np.full(20, 0.001))
    assert rotation_circle(bimanual, (0.1, 0, 0, 1.0, 0, 0), ee0, ("r1", "r2")) is None
    both = rotation_circle(bimanual, (0, 0, 0, 1.0, 0, 1.0), ee0, ("r1", "r2"))
    assert both[1] is None  # roll and yaw together: the sphere


# ------------------------------------------------------------------------ the experiments


def test_shipped_scripts_are_the_papers_experiments():
    names = sorted(shipped_scripts())
    assert names == ["fig13_following", "fig14_level_rotations", "fig15_rotated_rotations",
                     "fig7_roll", "fig8_yaw", "fig9_sequence"]
    for n in names:
        s = load_script(n)
        tl = compile_timeline(s)  # valid for its scene
        assert s.checks, n
        assert tl.duration > 10
    fig9 = compile_timeline(load_script("fig9_sequence"))
    assert {fig9.modes[sg.mode].label for sg in fig9.segments} == {m.label for m in fig9.modes}
    fig13 = load_script("fig13_following")
    assert (fig13.scene, fig13.base_fidelity, fig13.localisation) == ("paper-real", "gait",
                                                                       "optitrack")


# What the shipped scripts measure over their checks' windows, and the bounds the tests hold
# them to: the scripts' own checks are the targets (EE tracking RMS <= 3 mm, max <= 8
# mm, circle <= 3 mm, internal force < 20 N, formation RMS <= 3 cm / 2 deg); these bounds sit
# about 1.5-2.5x over what the replay measures (never above the target), so a regression that
# stays inside the targets still shows. Measured: fig7 EE RMS 1.92 mm, max 3.11 mm, force
# 6.8 N, circle 0.17 mm; fig8 1.02 mm, 1.50 mm, 4.1 N, 0.44 mm; fig9 group 4 1.70 mm, 6.05 mm,
# 13.0 N, group 5 0.09 cm / 0.035 deg; fig13 group 5 from 3 s 0.68 cm / 0.19 deg.
MEASURED_BOUNDS = {
    "fig7_roll": {"ee_tracking_rms_mm": 3.0, "ee_tracking_max_mm": 5.0,
                  "internal_force_max_N": 12.0, "circle_error_max_mm": 0.5},
    "fig8_yaw": {"ee_tracking_rms_mm": 2.0, "ee_tracking_max_mm": 3.0,
                 "internal_force_max_N": 8.0, "circle_error_max_mm": 1.0},
    "fig9_sequence": {"ee_tracking_rms_mm": 2.5, "ee_tracking_max_mm": 8.0,
                      "internal_force_max_N": 18.0, "formation_pos_rms_cm": 0.3,
                      "formation_yaw_rms_deg": 0.1},
    "fig13_following": {"formation_pos_rms_cm": 1.5, "formation_yaw_rms_deg": 0.5},
}


def _check_run(res, name):
    failed = [r.line() for r in res.checks if not r.passed]
    assert not res.trajectory.termination, res.trajectory.termination
    assert not failed, "\n".join(failed)
    assert res.passed
    bounds = MEASURED_BOUNDS[name]
    seen = set()
    for r in res.checks:
        if r.metric in bounds:
            assert r.value is not None and r.value <= bounds[r.metric], r.line()
            seen.add(r.metric)
    assert seen == set(bounds), seen
    overall = res.metrics["overall"]
    assert overall["drops"] == overall["falls"] == overall["slips"] == 0, overall


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fig7_roll", "fig8_yaw"])
def test_fig7_fig8_rotations_keep_the_ees_on_the_circle(name, tmp_path):
    res = replay(name, tmp_path, progress=False)
    _check_run(res, name)
    segs = [s for s in res.metrics["segments"] if "circle" in s]
    # every rotation segment on its circle (measured max 0.17 mm fig7, 0.44 mm fig8)
    assert segs and all(s["circle_error_max_mm"] <= 1.0 for s in segs)
    # the run really rotated: each EE swept an arc of >= 20 degrees on its circle (24, 26)
    c = segs[0]["circle"]
    p0 = res.trajectory.ee[int(round(segs[0]["t_start"] / 0.05))]
    far = res.trajectory.ee[int(round(segs[0]["t_end"] / 0.05))]
    v0, v1 = p0[0] - np.array(c["centre"]), far[0] - np.array(c["centre"])
    ang = math.degrees(math.acos(v0 @ v1 / np.linalg.norm(v0) / np.linalg.norm(v1)))
    assert ang >= 20
    assert (tmp_path / f"{name}.png").stat().st_size > 20_000
    assert (tmp_path / f"{name}_timeline.png").stat().st_size > 20_000


@pytest.mark.slow
def test_fig9_sequence_runs_every_mode_from_the_readme_command(tmp_path, capsys):
    assert main(["replay", "fig9_sequence", "--out", str(tmp_path), "--quiet"]) == 0, \
        capsys.readouterr()
    m = json.loads((tmp_path / "fig9_sequence_metrics.json").read_text())
    assert m["passed"] and m["completed"]
    assert all(c["passed"] for c in m["checks"]), m["checks"]
    bounds = MEASURED_BOUNDS["fig9_sequence"]
    got = {k: v for c in m["checks"] for k, v in c["values"].items() if k in bounds}
    assert set(got) == set(bounds) and all(got[k] <= bounds[k] for k in bounds), got
    assert m["overall"]["slips"] == 0 and m["overall"]["refused_steps"] == 0
    traj = read_csv(tmp_path / "fig9_sequence_trajectory.csv")
    assert set(traj.mode_label) == {md.label for md in enumerate_modes("paper-sim")}
    assert traj.grasped[-1].tolist() == [1, 1]  # grasped at 36 s and still held at the end
    # base 2 moved and turned in group 1; the formation moved both bases in group 5
    assert np.ptp(traj.base[:, 1, 2]) > 1.0
    g5 = np.array([lbl.startswith("5 ") for lbl in traj.mode_label])
    assert np.ptp(traj.base[g5, 0, 0]) > 0.1 and np.ptp(traj.base[g5, 1, 0]) > 0.1
    assert (tmp_path / "fig9_sequence.png").stat().st_size > 50_000


@pytest.mark.slow
def test_fig13_following_on_the_real_team_with_optitrack(tmp_path):
    res = replay("fig13_following", tmp_path, progress=False)
    _check_run(res, "fig13_following")
    tr = res.trajectory
    # the leader walked 0.75 m forward and 0.3 m left and came back; the follower followed
    assert np.ptp(tr.base[:, 0, 0]) > 0.6 and np.ptp(tr.base[:, 1, 0]) > 0.6
    assert np.ptp(tr.base[:, 0, 1]) > 0.2 and np.ptp(tr.base[:, 1, 1]) > 0.2
    # within the capture volume all the way
    assert np.all(np.abs(tr.base[:, :, 0]) < 2.25) and np.all(np.abs(tr.base[:, :, 1]) < 1.5)
    # the formation on the ground truth over the whole run: the formation targets (RMS <= 3 cm
    # and <= 2 deg) and a max with a margin over the measured 2.2 cm / 0.63 deg (the paper's open
    # loop drifted 30-50 cm)
    overall = res.metrics["overall"]
    assert overall["formation_pos_rms_cm"] <= 3.0 and overall["formation_yaw_rms_deg"] <= 2.0
    assert overall["formation_pos_max_cm"] <= 4.0, overall["formation_pos_max_cm"]
    assert overall["formation_yaw_max_deg"] <= 1.5, overall["formation_yaw_max_deg"]
    assert (tmp_path / "fig13_following.png").stat().st_size > 50_000


@pytest.mark.slow
def test_fig14_fig15_rotation_references_move_the_ee_on_the_grasp_sphere(tmp_path):
    """Figures 14-15 on the real team: every check passes; from level arms a roll moves the EE
    down and along the bar, a yaw sideways and along the bar, a pitch not at all; from a yawed
    bar the roll's along-bar part is split between x and y. Ground truth from the
    trajectory."""
    from coopmanip.experiments.metrics import moved_axes

    moved = {}
    for name in ("fig14_level_rotations", "fig15_rotated_rotations"):
        res = replay(name, tmp_path / name, progress=False)
        failed = [r.line() for r in res.checks if not r.passed]
        assert res.passed and not failed, failed
        assert res.metrics["overall"]["slips"] == 0
        moved[name] = {m["label"]: m for m in moved_axes(res.trajectory, res.timeline)}
        assert (tmp_path / name / f"{name}.png").stat().st_size > 50_000
        # the EEs as the tracker's EE marker plates measured them, as the paper recorded them
        tr = res.trajectory
        assert res.metrics["localisation"] == "optitrack-markers" and tr.ee_meas is not None
        err = np.linalg.norm(tr.ee_meas - tr.ee, axis=2)
        assert np.isfinite(err).mean() > 0.95 and np.nanmax(err) < 0.003, np.nanmax(err)
        back = read_csv(tmp_path / name / f"{name}_trajectory.csv")
        np.testing.assert_array_equal(back.ee_meas, tr.ee_meas)
    level = moved["fig14_level_rotations"]
    assert level["roll down"]["moved_axes"] == ["x", "z"]
    assert level["yaw left"]["moved_axes"] == ["x", "y"]
    assert level["pitch up"]["moved_axes"] == []
    for m in level.values():  # the references were undone: each moved the EE by centimetres
        assert max(m["moved_m"]) > 0.05 or "pitch" in m["axes"]
    turned = moved["fig15_rotated_rotations"]
    # from the yawed bar the roll's along-bar part has a y component it has not when level
    assert turned["roll down"]["moved_axes"] == ["x", "y", "z"]
    assert turned["roll down"]["moved_m"][1] > 2.0 * level["roll down"]["moved_m"][1]
    assert turned["pitch up"]["moved_axes"] == []
