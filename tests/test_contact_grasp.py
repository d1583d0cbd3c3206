"""The contact grasp (``grasp="contact"``): the finger pads hold the object by friction alone.

Everything here is judged on the simulation's ground truth: no weld is ever active, the pads'
contact forces carry the object's weight, a pull beyond the friction the squeeze allows slides
the object out of the fingers (and is reported as a slip), opening the grippers drops it, and the
paper's Figure 7, 8 and 9 replays pass their checks with the object moving in the hands by at
most 5 mm and 2 deg during the roll and the yaw.
"""

from __future__ import annotations

import math
import re

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import coopmanip  # noqa: F401 - registers the envs
from coopmanip.controllers.grasp import GRASPS, GraspConfig, check_grasp
from coopmanip.errors import ConfigError, ScriptError, UnknownNameError
from coopmanip.experiments.replay import replay
from coopmanip.experiments.trajectory import read_csv
from coopmanip.models.scene import OBJECT_BODY
from coopmanip.policies.script import load_script, parse_script


def _env(scene="fixed-pair", **kw):
    kw = {"localisation": "ground-truth", "base_fidelity": "ideal", "grasp": "contact", **kw}
    return gym.make("coopmanip/Teleop-v0", scene=scene, disable_env_checker=True, **kw)


def _bimanual(u, axes, grip=None):
    mode = [m.id for m in u.modes if m.group == 4][0]
    n = len(u.layout.robots)
    return {"mode": mode, "axes": np.asarray(axes, np.float32),
            "grip": np.ones(n, np.int8) if grip is None else np.asarray(grip, np.int8)}


def _lifted(scene="fixed-pair", **kw):
    """The bar lifted about 5 cm off its stand by the bimanual mode and held still for 1 s."""
    env = _env(scene, **kw)
    u = env.unwrapped
    env.reset(seed=0)
    for _ in range(20):
        env.step(_bimanual(u, [0, 0, 1, 0, 0, 0]))
    for _ in range(20):
        _, _, term, _, info = env.step(_bimanual(u, [0] * 6))
        assert not term, info["termination"]
    return env, u


def _grasp_point_shift(u, robot, before):
    """How far the object's material point that sat at ``robot``'s EE in ``before`` (the
    object's pose and the EE position then) has moved relative to the EE since [m]."""
    obj = u.model.body(OBJECT_BODY).id
    ee = u.model.site(u.layout.robot(robot).ee_site).id
    p0, r0, e0 = before
    local = r0.T @ (e0 - p0)
    d = u.data
    return float(np.linalg.norm(d.xpos[obj] + d.xmat[obj].reshape(3, 3) @ local
                                - d.site_xpos[ee]))


def _snapshot(u, robot):
    obj = u.model.body(OBJECT_BODY).id
    ee = u.model.site(u.layout.robot(robot).ee_site).id
    d = u.data
    return d.xpos[obj].copy(), d.xmat[obj].reshape(3, 3).copy(), d.site_xpos[ee].copy()


# ----------------------------------------------------------------------------- the option


def test_the_grasp_option_names_the_kind_and_refuses_what_is_not_one():
    assert GRASPS == ("weld", "contact")
    env = gym.make("coopmanip/Teleop-v0", scene="fixed-pair", disable_env_checker=True)
    _, info = env.reset(seed=0)
    assert env.unwrapped.grasp_kind == "weld" == info["grasp"]  # the default
    assert not env.unwrapped.grasp.contact
    env = _env()
    _, info = env.reset(seed=0)
    assert env.unwrapped.grasp_kind == "contact" == info["grasp"]
    assert set(info["in_hand_motion"]) == {"r1", "r2"}
    cfg = GraspConfig(kind="contact", pad_friction=(1.2, 0.02, 0.0001))
    assert _env(grasp=cfg).unwrapped.grasp.config is cfg
    assert check_grasp(None) == GraspConfig() and check_grasp("contact").kind == "contact"
    with pytest.raises(UnknownNameError, match="'weld', 'contact'"):
        _env(grasp="glue")
    with pytest.raises(ConfigError, match="grasp = 3 must be one of"):
        check_grasp(3)
    with pytest.raises(UnknownNameError, match="grasp kind"):
        GraspConfig(kind="suction")
    for bad in ({"pad_friction": (1.0, 0.01)}, {"pad_friction": (-1.0, 0.01, 0.0)},
                {"pad_solimp": (0.99, 0.9, 0.001)}, {"noslip_iterations": 1.5},
                {"slip_distance": 0.0}, {"pad_solref": "stiff"}):
        with pytest.raises(ConfigError, match="GraspConfig"):
            GraspConfig(kind="contact", **bad)


def test_a_contact_grasp_holds_by_its_pads_alone_with_torsional_friction():
    env, u = _lifted()
    m, d = u.model, u.data
    welds = [m.equality(w).id for ws in u.layout.welds for w in ws]
    assert not d.eq_active[welds].any()  # no weld, ever
    assert u.grasp.grasped(d).all()
    obj = m.body(OBJECT_BODY).id
    assert d.xpos[obj][2] > 0.45 + 0.04  # off the stand
    pads = {int(g) for ids in u.grasp._pad_ids.values() for g in ids}
    cfg = u.grasp.config
    for g in pads:  # the contact grasp's pad settings, not the arm files' own
        assert m.geom_condim[g] == 4 and m.geom_priority[g] >= 1
        np.testing.assert_array_equal(m.geom_friction[g], cfg.pad_friction)
        np.testing.assert_array_equal(m.geom_solref[g], cfg.pad_solref)
        np.testing.assert_array_equal(m.geom_solimp[g][:3], cfg.pad_solimp)
    weld = gym.make("coopmanip/Teleop-v0", scene="fixed-pair", disable_env_checker=True).unwrapped
    assert all(weld.model.geom_condim[g] == 1 for g in pads)  # the weld's pads: frictionless
    # the bar touches nothing but the pads: they carry its weight
    for i in range(d.ncon):
        g1, g2 = int(d.contact.geom1[i]), int(d.contact.geom2[i])
        if obj in (m.geom_bodyid[g1], m.geom_bodyid[g2]):
            assert {g1, g2} & pads, (m.geom(g1).name, m.geom(g2).name)
    w = u.grasp.wrenches(d)
    weight = float(m.body_subtreemass[obj]) * 9.81
    lift = sum(x.force[2] for x in w.values())
    assert lift == pytest.approx(weight, rel=0.05)
    assert u.grasp.internal_force(w) < 10.0  # the weld, in the same place: 4.7 N
    # each ViperX gripper squeezes at its force limit: 20 N per finger, on each of two pads
    for i in range(2):
        on = u.grasp._pressing[i]
        assert len(on) == 2 and sum(on.values()) == pytest.approx(40.0, rel=0.05), on
    for r in ("r1", "r2"):
        act = m.actuator(u.layout.robot(r).gripper_actuator).id
        assert d.ctrl[act] == 1.0 and abs(d.actuator_force[act]) == pytest.approx(1.0)
    for shift, turn in u.grasp.in_hand_motion(d).values():
        assert shift < 0.002 and turn < 1.0


def test_a_pull_beyond_the_friction_limit_slides_the_object_out_and_is_reported_as_a_slip():
    """The squeeze and pad friction bound what a hand can hold: a pull along the bar well
    under it leaves the bar in the fingers; one over it slides it out, by physics."""
    outcomes = {}
    for force in (20.0, 300.0):
        env, u = _lifted()
        obj = u.model.body(OBJECT_BODY).id
        before = {r: _snapshot(u, r) for r in ("r1", "r2")}
        along = u.data.xmat[obj].reshape(3, 3)[:, 0].copy()
        events, term = [], ""
        for _ in range(20):
            u.data.xfrc_applied[obj, :3] = force * along
            _, _, done, _, info = env.step(_bimanual(u, [0] * 6))
            events += [e for e in info["grasp_events"] if e.kind == "slipped"]
            if done:
                term = info["termination"]
                break
        shift = {r: _grasp_point_shift(u, r, before[r]) for r in before}
        outcomes[force] = (events, term, shift, u.grasp.grasped(u.data).copy())
    events, term, shift, held = outcomes[20.0]
    assert not events and not term and held.all()
    assert max(shift.values()) < 0.003, shift
    events, term, shift, held = outcomes[300.0]
    assert events and re.match(r"slip: the object slid \d+\.\d cm", term), term
    for ev in events:
        assert ev.site is not None and "in the fingers" in ev.reason
        assert shift[ev.robot] > 0.02, shift  # ground truth: it did slide that far
        assert not held[["r1", "r2"].index(ev.robot)]


def test_opening_the_grippers_drops_the_object_by_physics():
    env, u = _lifted()
    obj = u.model.body(OBJECT_BODY).id
    z0 = float(u.data.xpos[obj][2])
    released, term = [], ""
    for _ in range(20):
        _, _, done, _, info = env.step(_bimanual(u, [0] * 6, grip=[0, 0]))
        released += [e for e in info["grasp_events"] if e.kind == "released"]
        if done:
            term = info["termination"]
            break
    assert {e.robot for e in released} == {"r1", "r2"}
    assert not u.grasp.grasped(u.data).any()
    # the bar falls back onto its stand (or further): nothing holds it up any more
    assert float(u.data.xpos[obj][2]) < z0 - 0.03 or term.startswith("drop")


def test_closing_on_the_object_from_a_free_start_pinches_it_and_then_measures_the_slide():
    env = _env(start="free")
    u = env.unwrapped
    env.reset(seed=0)
    assert not u.grasp.grasped(u.data).any()
    arm = [m.id for m in u.modes if m.group == 1][0]
    events = []
    for _ in range(30):
        _, _, term, _, info = env.step({"mode": arm, "axes": np.zeros(6, np.float32),
                                        "grip": np.ones(2, np.int8)})
        events += info["grasp_events"]
        assert not term, info["termination"]
    assert {e.robot for e in events if e.kind == "attached"} == {"r1", "r2"}
    assert not [e for e in events if e.kind == "slipped"]
    assert u.grasp.grasped(u.data).all()
    # both pads of each hand press on the bar, and the reference of the slide is set
    for i, r in enumerate(u._names):
        assert sum(f >= 1.0 for f in u.grasp._pressing[i].values()) >= 2
        assert u.grasp._reference(u.data, i, r) is not None


def test_fingers_that_close_on_nothing_are_reported():
    env = _env(start="free")
    u = env.unwrapped
    env.reset(seed=0)
    d = u.data
    # the arms stay where they are, the bar is moved out from between the fingers
    obj_jnt = u.model.body_jntadr[u.model.body(OBJECT_BODY).id]
    d.qpos[u.model.jnt_qposadr[obj_jnt] + 2] += 0.3
    mujoco.mj_forward(u.model, d)
    ev = u.grasp.close(d, "r1")
    assert ev.kind == "refused"  # off the grasp site: nothing to close on
    d.qpos[u.model.jnt_qposadr[obj_jnt] + 2] -= 0.3
    mujoco.mj_forward(u.model, d)
    assert u.grasp.close(d, "r1").kind == "attached"
    d.qpos[u.model.jnt_qposadr[obj_jnt] + 1] += 2.0  # now the bar is gone, 2 m aside
    mujoco.mj_forward(u.model, d)
    slips = []
    for _ in range(300):
        mujoco.mj_step(u.model, d)
        if _ % 5 == 4:
            u.grasp.wrenches(d)
            slips += u.grasp.check_slip(d, {}, 5 * u.model.opt.timestep)
    assert [e.robot for e in slips] == ["r1"]
    assert "closed without pinching" in slips[0].reason


# ----------------------------------------------------------------------------- replays


@pytest.mark.parametrize("name", ["fig7_roll", "fig8_yaw", "fig9_sequence"])
def test_the_paper_replays_pass_with_the_contact_grasp(name, tmp_path):
    res = replay(name, tmp_path / name, grasp="contact", plots=False, progress=False)
    assert res.metrics["grasp"] == "contact"
    assert res.passed, res.summary()
    applied = [c for c in res.checks if c.metric.startswith("in_hand")]
    if name in ("fig7_roll", "fig8_yaw"):
        # the script's contact-only bound: <= 5 mm and <= 2 deg during the roll / the yaw
        assert {c.metric: c.bound for c in applied} == {"in_hand_shift_max_mm": 5.0,
                                                         "in_hand_turn_max_deg": 2.0}
        assert all(c.value is not None and c.value > 0 for c in applied)
    traj = read_csv(next((tmp_path / name).glob("*.csv")))
    assert traj.in_hand is not None
    held = res.trajectory.grasped.astype(bool)
    np.testing.assert_array_equal(np.isnan(traj.in_hand[..., 0]), ~held)


def test_a_weld_replay_leaves_out_the_contact_only_checks():
    res = replay("fig7_roll", None, plots=False, progress=False)
    assert res.metrics["grasp"] == "weld" and res.passed
    assert not [c for c in res.checks if c.metric.startswith("in_hand")]
    # the weld's own give is measured all the same
    assert res.metrics["overall"]["in_hand_shift_max_mm"] > 0


def test_a_check_can_name_the_grasps_it_applies_to():
    script = load_script("fig7_roll")
    check = [c for c in script.checks if c.grasps][0]
    assert check.grasps == ("contact",) and check.applies("contact")
    assert not check.applies("weld")
    assert "grasp contact" in check.describe()
    base = {"name": "x", "scene": "fixed-pair", "steps": [{"duration": 1.0}]}
    with pytest.raises(ScriptError, match="field 'grasp' must list grasp kinds"):
        parse_script({**base, "checks": [{"where": {"grasp": ["glue"]}, "max": {"slips": 0}}]})


def test_the_in_hand_turn_is_the_angle_between_the_poses():
    """A unit check of the measure itself: a weld whose reference is turned by a known angle
    about the EE reads that angle and no slide at the EE."""
    env = gym.make("coopmanip/Teleop-v0", scene="fixed-pair", base_fidelity="ideal",
                   localisation="ground-truth", disable_env_checker=True)
    u = env.unwrapped
    env.reset(seed=0)
    g = u.grasp
    motion0 = g.in_hand_motion(u.data)
    eq = g._eq["r1"][0]
    hand = g._hand["r1"]
    m, d = u.model, u.data
    # the reference: the object's pose now, in the hand, turned by 3 deg about the EE's y
    r_h = d.xmat[hand].reshape(3, 3)
    e = r_h.T @ (d.site_xpos[g._ee["r1"]] - d.xpos[hand])
    p_rel = r_h.T @ (d.xpos[g._object] - d.xpos[hand])
    r_rel = r_h.T @ d.xmat[g._object].reshape(3, 3)
    a = math.radians(3.0)
    turn = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    r_ref = turn @ r_rel
    p_ref = turn @ (p_rel - e) + e
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, r_ref.ravel())
    m.eq_data[eq, 3:6] = p_ref
    m.eq_data[eq, 6:10] = q
    shift, deg = g.in_hand_motion(d)["r1"]
    assert deg == pytest.approx(3.0, abs=1e-6) and shift < 1e-9
    assert motion0["r1"][1] < 3.0


def test_a_script_or_a_recorded_session_states_its_grasp_and_the_cli_chooses_one(tmp_path):
    from cli_harness import run_cli

    from coopmanip.envs.session import Session
    from coopmanip.experiments.teleop import Recorder
    from coopmanip.policies.script import dump_script

    # a teleop session with the contact grasp writes it into its script ...
    session = Session(scene="fixed-pair", base_fidelity="ideal", grasp="contact")
    env = session.make_env()
    rec = Recorder(session, env.modes, env._names)
    for _ in range(4):
        rec.add({"mode": 0, "axes": np.zeros(6), "grip": [1, 1]})
    doc = rec.document("contact_session")
    assert doc["grasp"] == "contact"
    path = tmp_path / "contact_session.yaml"
    path.write_text(dump_script(doc), encoding="utf-8")
    # ... which the replay uses, unless it is told otherwise
    assert replay(path, None, plots=False, progress=False).metrics["grasp"] == "contact"
    assert replay(path, None, plots=False, progress=False,
                  grasp="weld").metrics["grasp"] == "weld"
    proc = run_cli("replay", "fig7_roll", "--grasp", "contact", "--quiet", "--no-plots")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "in_hand_shift_max_mm" in proc.stdout and "grasp contact" in proc.stdout
    proc = run_cli("replay", "fig7_roll", "--grasp", "glue")
    assert proc.returncode == 2 and "invalid choice: 'glue'" in proc.stderr


def test_a_team_that_cannot_hold_by_contact_is_refused():
    import dataclasses

    from coopmanip.controllers.grasp import GraspManager
    from coopmanip.models.scene import compile_scene

    scene = compile_scene("fixed-pair")
    layout = scene.layout
    bare = dataclasses.replace(layout, robots=(dataclasses.replace(layout.robots[0],
                                                                   gripper_actuator=None),
                                               *layout.robots[1:]))
    with pytest.raises(ConfigError, match="'r1' has no gripper actuator; use grasp='weld'"):
        GraspManager(scene.model, bare, GraspConfig(kind="contact"))
    GraspManager(scene.model, bare, GraspConfig())  # the weld needs no fingers


def test_a_contact_slip_opens_the_gripper_and_a_reset_starts_clean():
    env, u = _lifted()
    obj = u.model.body(OBJECT_BODY).id
    along = u.data.xmat[obj].reshape(3, 3)[:, 0].copy()
    for _ in range(10):
        u.data.xfrc_applied[obj, :3] = 300.0 * along
        _, _, done, _, info = env.step(_bimanual(u, [0] * 6))
        if done:
            break
    assert info["termination"].startswith("slip: ")
    slipped = [e.robot for e in info["grasp_events"] if e.kind == "slipped"]
    for r in slipped:
        assert u.data.ctrl[u.model.actuator(u.layout.robot(r).gripper_actuator).id] == 0.0
    env.reset(seed=0)
    u.data.xfrc_applied[:] = 0.0
    welds = [u.model.equality(w).id for ws in u.layout.welds for w in ws]
    assert u.grasp.grasped(u.data).all() and not u.data.eq_active[welds].any()
    assert not u.model.eq_active0[welds].any()  # no reset of any kind turns a weld on
    assert all(v == (0.0, 0.0) for v in u.grasp.in_hand_motion(u.data).values())
