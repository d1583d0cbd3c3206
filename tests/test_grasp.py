"""Grasping the shared object on ``fixed-pair`` started free (the bar on its stand, the arms at
home with their open grippers around its ends): attach within 2 cm and 15 deg of a grasp site,
release, carry, the wrench each hand applies to the bar, the internal force, and slip.

The closed loop is ``tests/arm_harness.py`` (mink IK -> servo -> physics, ground-truth poses).
"""

from __future__ import annotations

import dataclasses
import math
import re

import mujoco
import numpy as np
import pytest
from arm_harness import ArmLoop, Run, Snapshot, rotation, translation_motion

from coopmanip.controllers.grasp import GraspConfig, GraspManager
from coopmanip.envs.teleop_env import CoopManipEnv
from coopmanip.errors import ConfigError, UnknownNameError
from coopmanip.models.config import scene_preset
from coopmanip.models.scene import OBJECT_BODY, build_scene

FREE = dataclasses.replace(scene_preset("fixed-pair"), start="free")
LIFT = 0.10  # [m]
APART = 0.002  # [m] each EE target moved outward along the bar


def still(loop: ArmLoop):
    return lambda t: dict.fromkeys(loop.names)


def pad_contacts(loop: ArmLoop, robot: str) -> dict[str, int]:
    """Number of contacts of each of ``robot``'s finger pads with the bar."""
    m, d = loop.model, loop.data
    obj = m.geom(f"{OBJECT_BODY}/geom").id
    out = {"left_pad": 0, "right_pad": 0}
    for i in range(d.ncon):
        g = set(d.contact.geom[i].tolist())
        for pad in out:
            if g == {obj, m.geom(f"{robot}/arm/{pad}").id}:
                out[pad] += 1
    return out


def finger_q(loop: ArmLoop, robot: str) -> np.ndarray:
    return np.array([loop.data.qpos[loop.model.joint(j).qposadr[0]]
                     for j in loop.layout.robot(robot).finger_joints])


def weld_active(loop: ArmLoop, robot: str) -> list[bool]:
    i = loop.names.index(robot)
    return [bool(loop.data.eq_active[loop.model.equality(w).id])
            for w in loop.layout.welds[i]]


@pytest.fixture(scope="module")
def free() -> ArmLoop:
    loop = ArmLoop(FREE, settle_s=0.5)
    loop.start = loop.snapshot()  # type: ignore[attr-defined]
    return loop


@pytest.fixture(scope="module")
def lifted(free: ArmLoop) -> tuple[Snapshot, Run, float]:
    """Both hands attached, fingers closed, the bar lifted 10 cm off its stand and held still
    for 1.5 s. Returns the snapshot at the end, the lift's run and the bar's start height."""
    loop = free
    loop.restore(loop.start)  # type: ignore[attr-defined]
    for r in loop.names:
        assert loop.grasp.close(loop.data, r).kind == "attached"
    loop.run(still(loop), 0.5)  # the fingers close on the bar
    loop.capture()
    z0 = float(loop.object_pose()[2, 3])
    motion, duration = translation_motion(2, LIFT, 0.1, ramp=0.1)
    up = duration / 2
    run = loop.run(loop.object_motion(lambda t: motion(min(t, up))), up + 1.5)
    return loop.snapshot(), run, z0


# ----------------------------------------------------------------------------- attach


def test_closing_on_the_grasp_site_attaches_and_the_fingers_close_on_the_bar(free):
    loop = free
    loop.restore(loop.start)
    m, d = loop.model, loop.data
    obj0 = loop.object_pose()
    for k, r in enumerate(loop.names):
        assert pad_contacts(loop, r) == {"left_pad": 0, "right_pad": 0}  # open around the bar
        ev = loop.grasp.close(d, r)
        assert (ev.robot, ev.kind, ev.site) == (r, "attached", loop.layout.grasp_sites[k])
        assert loop.grasp.held_site(d, r) == k
        assert weld_active(loop, r) == [i == k for i in range(len(loop.names))]
        # the weld keeps the hand-object pose of this instant (no snap)
        eq = m.equality(loop.layout.welds[k][k]).id
        hand = m.eq_obj1id[eq]
        r_h = d.xmat[hand].reshape(3, 3)
        np.testing.assert_allclose(m.eq_data[eq, 3:6], r_h.T @ (d.xpos[m.body("object").id]
                                                                 - d.xpos[hand]), atol=1e-12)
    assert loop.grasp.grasped(d).all()
    loop.run(still(loop), 0.6)
    bar_width = FREE.object.width
    for r in loop.names:
        # while the weld holds, the fingers rest on the bar's faces at the gripper's hold
        # set-point, their contacts switched off (the weld is the grasp), short of the
        # gripper's closed stop
        contacts = pad_contacts(loop, r)
        assert contacts == {"left_pad": 0, "right_pad": 0}, contacts
        assert loop.grasp.hold_setpoint(r) == pytest.approx(d.ctrl[m.actuator(
            loop.layout.robot(r).gripper_actuator).id])
        q = finger_q(loop, r)
        assert q[0] == pytest.approx(q[1], abs=1e-4)  # the fingers are coupled
        assert 0.015 < q[0] < 0.024  # closed stop (ctrl 1) is 25 mm a finger
        left = d.geom_xpos[m.geom(f"{r}/arm/left_pad").id]
        right = d.geom_xpos[m.geom(f"{r}/arm/right_pad").id]
        thickness = 2 * m.geom_size[m.geom(f"{r}/arm/left_pad").id][1]
        gap = float(np.linalg.norm(left - right)) - thickness
        assert gap == pytest.approx(bar_width, abs=1.5e-3), f"{r} finger gap {gap * 1e3:.1f} mm"
    # the bar did not move on its stand while the hands attached and squeezed it
    assert np.linalg.norm(loop.object_pose()[:3, 3] - obj0[:3, 3]) < 1e-3


def _moved_back(e: np.ndarray, dist: float) -> np.ndarray:
    t = e.copy()
    t[:3, 3] -= dist * e[:3, 0]  # x is the approach direction: back away from the bar's end
    return t


@pytest.mark.parametrize("offset, expect", [
    ("3 cm back", r"3\.0 cm"),
    ("20 deg about the approach axis", r"20 deg"),
])
def test_closing_off_the_grasp_site_refuses_and_says_why(free, offset, expect):
    loop = free
    loop.restore(loop.start)
    e = loop.ee_pose("r1")
    target = (_moved_back(e, 0.03) if offset.startswith("3")
              else e @ rotation([1, 0, 0], math.radians(20)))
    run = loop.run(lambda t: {"r1": target, "r2": None}, 1.0)
    assert run.residual["r1"][-1] < 1e-4  # the arm got there
    ev = loop.grasp.close(loop.data, "r1")
    assert ev.kind == "refused" and ev.site == "object/grasp_0"
    assert re.search(expect, ev.reason), ev.reason
    assert "<= 2 cm" in ev.reason and "<= 15 deg" in ev.reason
    assert loop.grasp.held_site(loop.data, "r1") is None
    assert not any(weld_active(loop, "r1"))
    loop.grasp.open(loop.data, "r1")


def test_closing_within_tolerance_attaches_where_the_hand_is(free):
    """1 cm back from the site: attached, and the bar is not pulled onto the site."""
    loop = free
    loop.restore(loop.start)
    target = _moved_back(loop.ee_pose("r1"), 0.01)
    loop.run(lambda t: {"r1": target, "r2": None}, 1.0)
    obj0 = loop.object_pose()[:3, 3].copy()
    ev = loop.grasp.close(loop.data, "r1")
    assert ev.kind == "attached" and "1.0 cm" in ev.reason
    loop.run(lambda t: {"r1": target, "r2": None}, 0.5)
    assert np.linalg.norm(loop.object_pose()[:3, 3] - obj0) < 1e-3


def test_opening_releases(free):
    loop = free
    loop.restore(loop.start)
    assert loop.grasp.close(loop.data, "r1").kind == "attached"
    loop.run(still(loop), 0.5)
    ev = loop.grasp.open(loop.data, "r1")
    assert ev is not None and (ev.kind, ev.site) == ("released", "object/grasp_0")
    assert loop.grasp.held_site(loop.data, "r1") is None and not any(weld_active(loop, "r1"))
    assert loop.grasp.open(loop.data, "r1") is None  # nothing held: nothing to release
    loop.run(still(loop), 0.6)
    assert finger_q(loop, "r1").max() < 2e-3  # open again
    assert pad_contacts(loop, "r1") == {"left_pad": 0, "right_pad": 0}


def test_reset_restores_the_build_time_weld_data(free):
    loop = free
    loop.restore(loop.start)
    built = build_scene(FREE).eq_data.copy()
    target = _moved_back(loop.ee_pose("r1"), 0.01)
    loop.run(lambda t: {"r1": target, "r2": None}, 1.0)
    assert loop.grasp.close(loop.data, "r1").kind == "attached"
    eq = loop.model.equality("grasp/r1/0").id
    assert np.abs(loop.model.eq_data[eq] - built[eq]).max() > 5e-3  # the 1 cm offset
    loop.grasp.reset(loop.data)
    np.testing.assert_array_equal(loop.model.eq_data, built)


# ----------------------------------------------------------------------------- carrying


def test_lifting_with_both_hands_carries_the_bar(free, lifted):
    loop = free
    snap, run, z0 = lifted
    loop.restore(snap)
    assert run.grasped.all() and not run.events
    obj = np.asarray(run.object_path)
    ee = 0.5 * (np.asarray(run.paths["r1"]) + np.asarray(run.paths["r2"]))
    # the bar moves with the hands and ends 10 cm up, off its stand. While the lift speeds up
    # the bar's centre lags the hands' midpoint by up to ~6 mm: the welds are compliant in
    # rotation (each hand pitches ~15 mrad against the bar, 0.37 m from its centre); at rest
    # the two agree again
    lag = np.linalg.norm((obj - obj[0]) - (ee - ee[0]), axis=1)
    assert lag.max() < 8e-3 and lag[-1] < 1e-3
    # held, the bar bobs by a few mm: this loop gives both holding arms the free arm's servo
    # integral (the team gives them the leaky holding one), and two integrators meet through
    # the compliant welds (measured 3.6 mm peak to peak; 1.1 mm with welds 4 times stiffer)
    held = obj[-100:, 2] - z0  # the last 0.5 s
    assert float(np.mean(held)) == pytest.approx(LIFT, abs=2e-3)
    assert float(np.ptp(held)) < 5e-3
    assert loop.object_pose()[2, 3] - z0 == pytest.approx(LIFT, abs=3e-3)
    stand = {g for g in range(loop.model.ngeom) if loop.model.geom(g).name.startswith("stand")}
    assert not any(set(loop.data.contact.geom[i].tolist()) & stand
                   for i in range(loop.data.ncon))


def test_wrenches_carry_the_weight_and_the_internal_force_is_small_when_held_still(free,
                                                                                    lifted):
    loop = free
    loop.restore(lifted[0])
    m, d = loop.model, loop.data
    loop.physics_step()
    w = loop.grasp.wrenches(d)
    assert set(w) == set(loop.names)
    obj = m.body(OBJECT_BODY).id
    mass = float(m.body_mass[obj])
    total = sum(x.force for x in w.values())
    weight = -mass * m.opt.gravity
    np.testing.assert_allclose(total, weight, rtol=0.02, atol=0.02 * np.linalg.norm(weight))
    # exactly Newton: the hands' forces are what accelerates the bar against gravity
    dof = m.jnt_dofadr[m.body_jntadr[obj]]
    np.testing.assert_allclose(total, mass * (d.qacc[dof:dof + 3] - m.opt.gravity), atol=1e-6)
    # and their moments about the bar's centre balance (torques are about each EE)
    c = d.xpos[obj]
    moment = sum(x.torque + np.cross(d.site_xpos[loop._ee[n]] - c, x.force)
                 for n, x in w.items())
    assert np.linalg.norm(moment) < 1e-3
    # each hand carries about half; the rest would be squeeze or stretch
    for x in w.values():
        assert x.force[2] == pytest.approx(weight[2] / 2, rel=0.05)
    assert loop.grasp.internal_force(w) < 1.0
    assert loop.grasp.internal_force({"r1": w["r1"]}) == 0.0


def test_the_wrenches_add_up_to_the_constraint_force_on_the_disc_held_by_three():
    """On ``trio`` every gripper pinches the disc's rim across its thickness and rests on its
    faces (a hold set-point each), so the welds alone hold it: every hand's wrench, moved to
    the object's origin, adds up to the constraint force on its free joint, and the hands
    share the disc's weight instead of fighting (their pads once closed on a chord of the
    whole disc, 2.5 cm inside it, and pushed ~190 N against the welds)."""
    env = CoopManipEnv(scene="trio", base_fidelity="ideal")
    env.reset(seed=0)
    m, d, grasp = env.model, env.data, env.grasp
    names = [r.name for r in env.layout.robots]
    assert all(grasp.hold_setpoint(r) is not None for r in names)
    obj = m.body(OBJECT_BODY).id
    dof = m.jnt_dofadr[m.body_jntadr[obj]]
    hold = {"mode": 0, "axes": np.zeros(6, np.float32), "grip": np.ones(len(names), np.int8)}
    weight = float(m.body_subtreemass[obj]) * 9.81
    for _ in range(3):
        env.step(hold)
        assert grasp.grasped(d).all()
        # the object touches nothing: the welds hold it
        touching = [i for i in range(d.ncon) if obj in m.geom_bodyid[d.contact.geom[i]]]
        assert not touching, touching
        w = grasp.wrenches(d)
        assert set(w) == set(names)
        c = d.xpos[obj]
        force = sum(x.force for x in w.values())
        moment = sum(x.torque + np.cross(d.site_xpos[m.site(env.layout.robot(r).ee_site).id]
                                         - c, x.force) for r, x in w.items())
        q = d.qfrc_constraint[dof:dof + 6]
        np.testing.assert_allclose(force, q[:3], atol=1e-9 * weight)
        # the free joint's angular dofs are in the object's frame
        np.testing.assert_allclose(d.xmat[obj].reshape(3, 3).T @ moment, q[3:],
                                   atol=1e-9 * weight)
        # each hand carries about its share of the weight, and no more than the weight
        assert max(float(np.linalg.norm(x.force)) for x in w.values()) < weight
        assert grasp.internal_force(w) < 5.0


def _pull_apart(loop: ArmLoop, dist: float):
    base = loop.object_motion(lambda t: np.eye(4))
    along = loop.object_pose()[:3, 0]  # the bar's axis, r1 at its -x end

    def targets(t: float) -> dict[str, np.ndarray]:
        tg = base(t)
        tg["r1"] = tg["r1"].copy()
        tg["r2"] = tg["r2"].copy()
        tg["r1"][:3, 3] -= dist * along
        tg["r2"][:3, 3] += dist * along
        return tg

    return targets, along


def test_internal_force_grows_when_the_ees_are_commanded_apart(free, lifted):
    loop = free
    loop.restore(lifted[0])
    loop.capture()
    loop.physics_step()
    before = loop.grasp.internal_force(loop.grasp.wrenches(loop.data))
    targets, along = _pull_apart(loop, APART)
    run = loop.run(targets, 1.0)
    assert run.grasped.all() and not run.events
    w = loop.grasp.wrenches(loop.data)
    after = loop.grasp.internal_force(w)
    assert before < 1.0 and after > before + 20.0, (before, after)
    # a stretch: each hand pulls the bar toward itself, along the bar
    assert np.dot(w["r1"].force, along) < -10.0 < 10.0 < np.dot(w["r2"].force, along)


def test_a_low_force_limit_makes_the_grasp_slip_under_a_pull_and_says_so(free, lifted):
    loop = free
    loop.restore(lifted[0])
    loop.capture()
    keep = loop.grasp
    loop.grasp = GraspManager(loop.model, loop.layout, GraspConfig(force_limit=15.0))
    try:
        targets, _ = _pull_apart(loop, APART)
        run = loop.run(targets, 1.0)
    finally:
        loop.grasp = keep
    slips = [e for e in run.events if e.kind == "slipped"]
    assert slips, run.events
    for ev in slips:
        assert "exceeded the limit 15 N" in ev.reason
        assert ev.site == loop.layout.grasp_sites[loop.names.index(ev.robot)]
        assert not any(weld_active(loop, ev.robot))
    # it slipped once the force had passed 15 N, not before
    assert max(max(f) for f in run.force.values()) > 15.0
    assert not run.grasped.all()


# ----------------------------------------------------------------------------- bad input


def test_unknown_robot_raises_unknown_name_error_listing_the_robots(free):
    loop = free
    for call in (loop.grasp.close, loop.grasp.open, loop.grasp.held_site):
        with pytest.raises(UnknownNameError, match=r"'r9'.*'r1', 'r2'"):
            call(loop.data, "r9")


@pytest.mark.parametrize("field, value", [
    ("max_distance", 0.0), ("max_distance", -0.01), ("max_angle_deg", math.nan),
    ("force_limit", 0.0), ("torque_limit", math.inf), ("slip_after_s", -0.1),
])
def test_bad_grasp_config_raises_config_error_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        GraspConfig(**{field: value})


def test_grasp_manager_makes_the_pads_frictionless_on_the_model_it_manages():
    """The weld is the grasp; pads that also gripped by friction fought it (see grasp.py).
    Their contacts with the bar are frictionless (condim 1 wins: the pads have priority)."""
    m = build_scene(FREE)
    pads = [m.geom(f"{r}/arm/{p}").id for r in ("r1", "r2") for p in ("left_pad", "right_pad")]
    GraspManager(m, FREE)
    assert all(m.geom_condim[g] == 1 for g in pads)
    assert m.geom_priority[pads[0]] > m.geom_priority[m.geom(f"{OBJECT_BODY}/geom").id]
    mujoco.mj_forward(m, mujoco.MjData(m))  # still a valid model


def test_a_held_object_gives_in_the_hand_like_padded_fingers():
    """A weld has the compliance of a padded fingertip hold: pulled along the bar with 10 N and
    then 20 N (``xfrc_applied`` on the object, ``fixed-pair`` holding still), each hand's weld
    gives linearly, about 28 N/mm (measured 27.3-28.5; a weld of 0.01 s was 4 times stiffer,
    and turned every millimetre by which two arms disagree into 40 N or more)."""
    env = CoopManipEnv(scene="fixed-pair", base_fidelity="ideal")
    env.reset(seed=0)
    m, d = env.model, env.data
    obj = m.body(OBJECT_BODY).id
    g4 = next(x.id for x in env.modes if x.group == 4)
    hold = {"mode": g4, "axes": np.zeros(6, np.float32), "grip": np.ones(2, np.int8)}

    def welds() -> dict[str, tuple[np.ndarray, np.ndarray]]:
        ids = d.efc_id[:d.ne]
        out = {}
        for eq in sorted(set(ids.tolist())):
            if m.eq(eq).name.startswith("grasp/"):
                rows = np.flatnonzero(ids == eq)[:3]  # the translational rows
                out[m.eq(eq).name] = (d.efc_pos[rows].copy(), d.efc_force[rows].copy())
        return out

    for _ in range(20):
        env.step(hold)
    rest = welds()
    assert len(rest) == 2
    give = {}
    for pull in (10.0, 20.0):
        d.xfrc_applied[obj, :3] = (pull, 0.0, 0.0)
        for _ in range(10):
            _, _, terminated, _, info = env.step(hold)
            assert not terminated, info["termination"]
        for name, (p, f) in welds().items():
            dp = float(np.linalg.norm(p - rest[name][0]))
            df = float(np.linalg.norm(f - rest[name][1]))
            assert 20.0e3 < df / dp < 40.0e3, (name, pull, df, dp)
            give[name, pull] = dp
    for name in rest:
        assert give[name, 20.0] == pytest.approx(2.0 * give[name, 10.0], rel=0.1)
