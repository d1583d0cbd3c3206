"""Human operators: gamepad and keyboard (through headless virtual devices), mapping files, the
viewer text, and recording a session that replays exactly."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
import yaml

from coopmanip.controllers.coupling import AXES
from coopmanip.controllers.modes import enumerate_modes
from coopmanip.envs.teleop_env import CoopManipEnv
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.experiments.replay import replay
from coopmanip.experiments.teleop import Session, run_teleop
from coopmanip.experiments.trajectory import max_difference, read_csv
from coopmanip.policies.devices import (
    GamepadOperator,
    KeyboardOperator,
    VirtualGamepad,
    axes_read,
    hud_text,
    key_code,
    load_gamepad_mapping,
    load_keyboard_mapping,
    load_virtual_input,
)
from coopmanip.policies.script import load_script

ROBOTS = ("r1", "r2")


def _pad_operator(scene: str = "paper-real", **kw):
    modes = enumerate_modes(scene)
    pad = VirtualGamepad()
    return GamepadOperator(modes, ROBOTS, pad, **kw), pad, modes


def _press(op, pad, button: str):
    """One press of a button: down for one poll, then released for one."""
    pad.tap(button)
    cmd = op.act()
    op.act()
    return cmd


def test_virtual_gamepad_cycles_all_11_modes_of_paper_real_in_the_papers_order():
    env = CoopManipEnv("paper-real", base_fidelity="ideal", localisation="ground-truth")
    modes = env.modes
    pad = VirtualGamepad()
    op = GamepadOperator(modes, ROBOTS, pad)
    env.reset(seed=0, options={"mode": op.mode.id})
    op.sync(env.grasp.grasped(env.data))
    # the button presses of docs/modes.md: target x3, group, target, group, target, group x3
    presses = ["b", "b", "b", "a", "b", "a", "b", "a", "a", "a"]
    seen = [env.step(op.act().action)[4]["mode_label"]]
    for b in presses:
        pad.tap(b)
        cmd = op.act()
        assert "mode" in cmd.events
        _, _, term, _, info = env.step(cmd.action)
        assert not term, info["termination"]
        assert not info["mode_refused"], info["mode_refused"]  # every mode is enterable
        seen.append(info["mode_label"])
        env.step(op.act().action)  # the button is released
    assert seen == [m.label for m in modes]
    assert [m.group for m in modes] == [1, 1, 1, 1, 2, 2, 3, 3, 4, 5, 6]
    env.close()


def test_sticks_and_triggers_give_the_axes_the_mode_reads():
    op, pad, modes = _pad_operator()
    assert op.mode.label == "1 base r1"
    pad.set("lefty", -1.0)  # stick up: forward
    pad.set("leftx", -0.5)  # half left
    pad.set("righty", -1.0)  # would be z, which a base mode does not read
    pad.set("righttrigger", 1.0)  # roll, not read either
    a = op.act().action["axes"]
    assert a.dtype == np.float32 and a.shape == (6,)
    dz = load_gamepad_mapping().deadzone
    assert a[AXES.index("x")] == pytest.approx(1.0)
    assert a[AXES.index("y")] == pytest.approx((0.5 - dz) / (1 - dz), abs=1e-6)
    assert a[AXES.index("z")] == 0.0 and a[AXES.index("roll")] == 0.0
    # in the bimanual mode every axis is read
    bimanual = [m for m in modes if m.group == 4][0]
    op2 = GamepadOperator(modes, ROBOTS, pad, mode=bimanual.id)
    a = op2.act().action["axes"]
    assert a[AXES.index("z")] == pytest.approx(1.0) and a[AXES.index("roll")] == pytest.approx(1)
    pad.set("lefttrigger", 1.0)  # both triggers: roll cancels
    pad.set("rightshoulder", 1.0)  # a button term: pitch +1
    a = op2.act().action["axes"]
    assert a[AXES.index("roll")] == 0.0 and a[AXES.index("pitch")] == 1.0


def test_deadzone_reads_zero_and_full_deflection_reads_one():
    op, pad, _ = _pad_operator()
    dz = op.mapping.deadzone
    pad.set("lefty", -0.9 * dz)
    assert op.act().action["axes"][0] == 0.0
    pad.set("lefty", -1.0)
    assert op.act().action["axes"][0] == pytest.approx(1.0)


def test_a_held_button_is_one_event_and_grip_toggles_the_modes_robots():
    op, pad, modes = _pad_operator()
    op.sync([1, 1])
    pad.set("b", 1.0)  # held across three polls: one target change
    events = [op.act().events for _ in range(3)]
    assert events == [("mode",), (), ()]
    assert op.mode.label == "1 base r2"
    pad.set("b", 0.0)
    op.act()
    cmd = _press(op, pad, "x")  # toggle grip: the mode names only r2
    assert "grip" in cmd.events and cmd.action["grip"].tolist() == [1, 0]
    assert _press(op, pad, "x").action["grip"].tolist() == [1, 1]
    # in a cooperative mode the toggle opens every arm of the mode at once
    coop = GamepadOperator(modes, ROBOTS, pad, mode=[m for m in modes if m.group == 4][0].id)
    coop.sync([1, 0])
    assert _press(coop, pad, "x").action["grip"].tolist() == [0, 0]
    assert _press(coop, pad, "x").action["grip"].tolist() == [1, 1]
    assert "reset" in _press(op, pad, "back").events
    assert "quit" in _press(op, pad, "start").events


def test_keyboard_latches_axes_stops_and_cycles_modes():
    modes = enumerate_modes("paper-real")
    op = KeyboardOperator(modes, ROBOTS)
    km = load_keyboard_mapping()
    up, _ = km.axes["x"]
    for _ in range(3):
        op.on_key(up)
    a = op.act().action["axes"]
    assert a[0] == 1.0  # three presses of 0.5, clipped
    assert op.act().action["axes"][0] == 1.0  # latched: no key, same command
    op.on_key(km.axes["x"][1])
    assert op.act().action["axes"][0] == 0.5
    op.on_key(km.stop[0])
    assert not op.act().action["axes"].any()
    op.on_key(km.axes["yaw"][0])
    op.on_key(km.buttons["next_group"])  # a mode change zeroes the latched axes
    cmd = op.act()
    assert cmd.events == ("mode",) and op.mode.group == 2
    assert not cmd.action["axes"].any()
    op.on_key(key_code("f10"))
    assert op.act().action["grip"].tolist() == [1, 0]
    op.on_key(km.buttons["reset"])
    assert op.act().events == ("reset",)


def test_viewer_text_names_mode_target_and_axes_read():
    modes = enumerate_modes("paper-real")
    m = [x for x in modes if x.label == "5 bases r1+r2 with object"][0]
    left, right = hud_text(m, np.array([0.5, 0, 0, 0, 0, -1.0]), [1, 0], ROBOTS,
                           {"real time": "1.5x"})
    assert left.splitlines()[:4] == ["mode", "target", "axes read", "grip"]
    rows = right.splitlines()
    assert "5 bases r1+r2 with object" in rows[0] and "bases with object" in rows[0]
    assert "leader r1" in rows[1]
    assert rows[2] == "x +0.50  y +0.00  yaw -1.00"
    assert rows[3] == "r1 closed, r2 open" and rows[4] == "1.5x"
    assert axes_read([x for x in modes if x.label == "1 arm r2"][0]) == ("x", "y", "z")
    assert axes_read([x for x in modes if x.group == 4][0]) == AXES


def test_mapping_files_are_editable_and_checked(tmp_path):
    shipped = resources.files("coopmanip.policies") / "mappings" / "gamepad.yaml"
    doc = yaml.safe_load(shipped.read_text())
    doc["buttons"]["next_group"] = "y"
    doc["axes"]["yaw"] = [{"input": "leftx", "scale": 1}]
    p = tmp_path / "pad.yaml"
    p.write_text(yaml.safe_dump(doc))
    m = load_gamepad_mapping(p)
    op = GamepadOperator(enumerate_modes("paper-real"), ROBOTS, VirtualGamepad(), mapping=m)
    assert "mode" in _press(op, op.backend, "y").events and op.mode.group == 2
    doc["axes"]["yaw"] = [{"input": "leftz"}]
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(UnknownNameError, match=r"leftz.*'leftx'"):
        load_gamepad_mapping(p)
    del doc["buttons"]["reset"]
    doc["axes"]["yaw"] = [{"input": "leftx"}]
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError, match="reset"):
        load_gamepad_mapping(p)
    k = tmp_path / "keys.yaml"
    k.write_text("axes: {x: [up, up]}\nstop: [enter]\nbuttons: {}\n")
    with pytest.raises(ConfigError, match="twice"):
        load_keyboard_mapping(k)
    k.write_text("axes: {x: [upp, down]}\n")
    with pytest.raises(UnknownNameError, match="upp"):
        load_keyboard_mapping(k)


def test_sdl_gamepad_without_a_controller_is_a_typed_error(monkeypatch):
    pytest.importorskip("pygame")
    from pygame._sdl2 import controller

    from coopmanip.policies.devices import SDLGamepad

    monkeypatch.setattr(controller, "get_count", lambda: 0)
    with pytest.raises(ConfigError, match="no game controller"):
        SDLGamepad()


def test_recorded_session_replays_to_its_trajectory(tmp_path):
    """A virtual-gamepad session with optical-tracker noise, recorded, then replayed: the same
    seed gives the same trajectory."""
    session = Session(scene="paper-real", base_fidelity="ideal", localisation="optitrack",
                      seed=5)
    events = [(2, {}, ["a"]), (4, {}, ["a"]), (6, {}, ["a"]),  # to group 4, the bimanual mode
              (8, {"righty": -0.6}, []), (20, {"righty": 0.0, "rightx": 0.7}, []),
              (30, {"rightx": 0.0}, ["a"]),  # group 5: the formation
              (32, {"lefty": -0.8}, []), (44, {"lefty": 0.0}, [])]
    pad = VirtualGamepad(events)
    record = tmp_path / "sess.yaml"
    res = run_teleop(session, lambda env: GamepadOperator(env.modes, ROBOTS, pad),
                     record=record, duration=2.5, realtime=False)
    assert res.steps == 50 and res.episodes == 1
    assert record.exists() and (tmp_path / "sess_trajectory.csv").exists()
    script = load_script(record)
    assert script.seed == 5 and script.localisation == "optitrack"
    labels = {s.mode for s in script.steps}
    assert {"4 bimanual r1+r2", "5 bases r1+r2 with object"} <= labels
    recorded = read_csv(tmp_path / "sess_trajectory.csv")
    assert np.ptp(recorded.object_pos[:, 2]) > 0.01  # the session moved the object
    out = replay(script, tmp_path / "out", progress=False, plots=False)
    replayed = read_csv(tmp_path / "out" / "sess_trajectory.csv")
    assert max_difference(recorded, replayed) <= 1e-9
    assert max_difference(recorded, out.trajectory) <= 1e-9
    # another seed draws other tracker noise: the check above can tell them apart
    other = replay(script, None, seed=6, progress=False)
    assert max_difference(recorded, other.trajectory) > 1e-6


def test_a_reset_ends_an_episode_and_each_episode_gets_its_own_script(tmp_path):
    session = Session(scene="fixed-pair", localisation="ground-truth", seed=0)
    pad = VirtualGamepad([(3, {"righty": -0.5}, []), (10, {}, ["back"]),
                          (14, {"righty": 0.5}, [])])
    modes = enumerate_modes("fixed-pair")
    bimanual = [m for m in modes if m.group == 4][0].id
    res = run_teleop(session, lambda env: GamepadOperator(env.modes, ROBOTS, pad,
                                                          mode=bimanual),
                     record=tmp_path / "s.yaml", duration=1.0, realtime=False)
    assert res.episodes == 2
    assert (tmp_path / "s.yaml").exists() and (tmp_path / "s-2.yaml").exists()
    first, second = load_script(tmp_path / "s.yaml"), load_script(tmp_path / "s-2.yaml")
    assert sum(s.duration for s in first.steps) == pytest.approx(0.5)
    assert second.initial_mode == "4 bimanual r1+r2"


def test_virtual_input_file_is_checked(tmp_path):
    p = tmp_path / "in.yaml"
    p.write_text("end: 1.0\nevents:\n  - {time: 0.5, tap: [a]}\n  - {time: 0.2, set: {leftx: 1}}\n")
    pad, end = load_virtual_input(p, 0.05)
    assert end == 1.0
    polls = [pad.poll() for _ in range(12)]
    assert polls[4].get("leftx") == 1.0 and polls[10].get("a") == 1.0 and "a" not in polls[11]
    p.write_text("end: 1.0\nevents:\n  - {time: 0.5, tap: [z]}\n")
    with pytest.raises(UnknownNameError, match="'a'"):
        load_virtual_input(p, 0.05)
