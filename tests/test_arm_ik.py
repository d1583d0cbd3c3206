"""The arm IK (mink + daqp) in closed loop with the physics on ``fixed-pair``.

Two ViperX 300 s-class arms on pedestals hold the 0.8 m bar between them along world x (r1 at
-x, r2 at +x). In group 4 every EE target is ``T_WO(t) @ T_OE_i`` (``tests/arm_harness.py``), the
IK solves on its own kinematic copy of the scene, the servo tracks its joint targets, and the
grasp welds carry the bar. The paper's bimanual experiments, quantified:

- roll (Figure 7): the held object turns about the horizontal axis perpendicular to the EE-EE
  diameter (world y here), so the EEs go up and down on a vertical circle in the x-z plane;
- yaw (Figure 8): it turns about the vertical axis (world z), the EEs on a horizontal circle;
- in both, each EE's world path is an arc of the circle whose diameter is the initial EE
  distance, about the initial centre, and the two EEs stay on a line through that centre.

Motions are "out at the rate and back": the commanded rate reaches its value, and reverses,
through a 0.1 s ramp (3 rad/s^2 for 0.3 rad/s), as a stick moved by a hand does. An instantaneous
reversal asks the shoulder servo for more than its 20 N m (it saturates); the benchmark
``benchmarks/arm_ik.py`` reports that case too.
"""

from __future__ import annotations

import dataclasses
import math

import mink
import mujoco
import numpy as np
import pytest
from arm_harness import (
    CONTROL_DT,
    ArmLoop,
    Run,
    circle_deviation,
    pose,
    rotation,
    rotation_motion,
    translation_motion,
)

from coopmanip.controllers.arm_ik import ArmIK, IKConfig, _CollisionLimit
from coopmanip.errors import ConfigError, InvalidState, UnknownNameError
from coopmanip.models.config import scene_preset

ROT_AMPLITUDE = math.radians(30.0)  # [rad]
ROT_RATE = 0.3  # [rad/s]
TRANS_AMPLITUDE = 0.10  # [m]
TRANS_SPEED = 0.10  # [m/s]
RAMP = 0.1  # [s] from rest to full rate, and to reverse
HOLD_AFTER = 0.5  # [s] of standing still recorded after each motion

# the bounds
TRACK_RMS = 3e-3  # [m]
TRACK_MAX = 8e-3  # [m]
PATH_TOL = 3e-3  # [m] off the circle (or line)
INTERNAL_MAX = 20.0  # [N]


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def held() -> ArmLoop:
    """fixed-pair holding the bar (start 'grasped'), settled; restored before every run."""
    loop = ArmLoop("fixed-pair")
    loop.start = loop.snapshot()  # type: ignore[attr-defined]
    return loop


@pytest.fixture(scope="module")
def ee0(held: ArmLoop) -> dict[str, np.ndarray]:
    held.restore(held.start)  # type: ignore[attr-defined]
    return {n: held.ee_pose(n)[:3, 3].copy() for n in held.names}


_RUNS: dict[str, Run] = {}


def motion_run(loop: ArmLoop, kind: str) -> Run:
    """One motion of the held bar from the settled start (each kind simulated once)."""
    if kind not in _RUNS:
        loop.restore(loop.start)  # type: ignore[attr-defined]
        if kind in ("roll", "yaw"):
            ee = {n: loop.ee_pose(n)[:3, 3] for n in loop.names}
            motion, duration = rotation_motion(rotation_axis(ee, kind), ROT_AMPLITUDE,
                                               ROT_RATE, RAMP)
        else:
            motion, duration = translation_motion("xyz".index(kind), TRANS_AMPLITUDE,
                                                  TRANS_SPEED, RAMP)
        _RUNS[kind] = loop.run(loop.object_motion(motion), duration + HOLD_AFTER)
    return _RUNS[kind]


def rotation_axis(ee: dict[str, np.ndarray], kind: str) -> np.ndarray:
    """Roll: horizontal, perpendicular to the EE-EE diameter; yaw: vertical (unit, world)."""
    diameter = ee["r2"] - ee["r1"]
    up = np.array([0.0, 0.0, 1.0])
    if kind == "yaw":
        return up
    axis = np.cross(up, diameter)
    return axis / np.linalg.norm(axis)


def assert_tracked_and_held(loop: ArmLoop, run: Run) -> None:
    for n in loop.names:
        assert run.rms(n) <= TRACK_RMS, f"{n} tracking RMS {run.rms(n) * 1e3:.2f} mm"
        assert run.max(n) <= TRACK_MAX, f"{n} tracking max {run.max(n) * 1e3:.2f} mm"
    assert run.grasped is not None and run.grasped.all(), "the bar came off"
    assert not run.events, f"grasp events: {run.events}"
    assert not run.solver_failed
    # every physics step, not just the control steps
    assert max(run.internal) < INTERNAL_MAX, f"internal force {max(run.internal):.1f} N"
    # the IK itself is accurate; the error above is the physical arms' (2 Newton steps a call)
    assert max(max(v) for v in run.residual.values()) < 1e-4


# ----------------------------------------------------------------------------- group 4


@pytest.mark.parametrize("kind", ["roll", "yaw"])
def test_rotation_keeps_each_ee_on_the_circle_of_the_initial_ee_distance(held, ee0, kind):
    """Roll (about world y: the EEs go up/down on a vertical circle, Figure 7) and yaw (about
    world z: a horizontal circle, Figure 8) of the held bar, 30 deg at 0.3 rad/s and back."""
    axis = rotation_axis(ee0, kind)
    if kind == "roll":  # the bar lies along x in fixed-pair, so roll is about y
        np.testing.assert_allclose(axis, [0.0, 1.0, 0.0], atol=1e-6)
    run = motion_run(held, kind)
    assert_tracked_and_held(held, run)
    centre = 0.5 * (ee0["r1"] + ee0["r2"])
    radius = 0.5 * float(np.linalg.norm(ee0["r2"] - ee0["r1"]))
    for n in held.names:
        path = np.asarray(run.paths[n])
        radial, off_plane = circle_deviation(path, centre, radius, axis)
        dev = np.hypot(radial, off_plane)
        assert dev.max() <= PATH_TOL, f"{n} {dev.max() * 1e3:.2f} mm off the circle"
        # it did turn 30 deg about the centre, and came back
        r0 = ee0[n] - centre
        ang = [math.atan2(float(np.dot(axis, np.cross(r0, p - centre))),
                          float(np.dot(r0, p - centre))) for p in path]
        assert max(np.abs(ang)) == pytest.approx(ROT_AMPLITUDE, abs=math.radians(1.0))
        assert np.linalg.norm(path[-1] - ee0[n]) < 1e-3
    # diametrically opposite throughout: the EE midpoint (the sphere's centre) stays on the
    # initial centre within the tracking bound; it moves most (~4 mm) at the roll's reversal,
    # while the arms decelerate the bar against gravity
    mid = 0.5 * (np.asarray(run.paths["r1"]) + np.asarray(run.paths["r2"]))
    assert np.linalg.norm(mid - centre, axis=1).max() <= TRACK_MAX


@pytest.mark.parametrize("kind", ["x", "y", "z"])
def test_translation_tracks_the_line_out_and_back(held, ee0, kind):
    """10 cm along a world axis at 0.1 m/s and back, both EEs following the bar."""
    run = motion_run(held, kind)
    assert_tracked_and_held(held, run)
    axis = np.eye(3)["xyz".index(kind)]
    for n in held.names:
        rel = np.asarray(run.paths[n]) - ee0[n]
        along = rel @ axis
        off = np.linalg.norm(rel - np.outer(along, axis), axis=1)
        assert off.max() <= PATH_TOL, f"{n} {off.max() * 1e3:.2f} mm off the line"
        assert along.max() == pytest.approx(TRANS_AMPLITUDE, abs=2e-3)
        assert np.linalg.norm(rel[-1]) < 1e-3


def test_ik_keeps_its_own_kinematic_data_and_never_writes_the_simulation(held):
    held.restore(held.start)
    ik, m, d = held.ik, held.model, held.data
    assert ik.model is not m and ik.configuration.data is not d
    assert ik.configuration.model is ik.model
    # its unknowns are the arm joints alone; bases and object are placed, not solved for
    arm_joints = {j for r in held.layout.robots for j in r.arm_joints}
    assert ik.model.nq == ik.model.nv == len(arm_joints) == 12
    assert {ik.model.joint(j).name for j in range(ik.model.njnt)} == arm_joints
    for body in [r.base_body for r in held.layout.robots] + ["object"]:
        assert ik.model.body_mocapid[ik.model.body(body).id] >= 0
    before = {f: getattr(d, f).copy() for f in ("qpos", "qvel", "ctrl", "act", "eq_active",
                                                   "mocap_pos", "xpos")}
    t0 = d.time
    targets = held.object_motion(lambda t: rotation([0, 1, 0], 0.2 * t))
    ik.set_bases(held.base_poses(), held.object_pose())
    ik.sync(m, d)
    for k in range(1, 6):
        ik.solve(targets(k * CONTROL_DT), CONTROL_DT)
    assert d.time == t0
    for f, arr in before.items():
        np.testing.assert_array_equal(getattr(d, f), arr, err_msg=f)
    # ... while its own configuration did move
    assert np.abs(ik.arm_q("r1") - held.arm_q("r1")).max() > 1e-3


def test_base_dofs_are_frozen_at_the_estimated_poses_in_ik_for_legged_bases():
    """paper-real: A1 and Aliengo legs and free joints are not IK unknowns; moving a base's
    estimate moves its arm rigidly."""
    ik = ArmIK("paper-real")
    names = {ik.model.joint(j).name for j in range(ik.model.njnt)}
    assert names == {j for r in ik.layout.robots for j in r.arm_joints}
    ee = ik.ee_pose("r1")
    base = {r.name: None for r in ik.layout.robots}
    d = ik.configuration.data
    for r in ik.layout.robots:
        mid = ik.model.body_mocapid[ik.model.body(r.base_body).id]
        q = d.mocap_quat[mid]
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, q)
        base[r.name] = pose(d.mocap_pos[mid].copy(), mat)
    shifted = dict(base)
    shifted["r1"] = base["r1"].copy()
    shifted["r1"][:3, 3] += [0.1, -0.05, 0.02]
    q1 = ik.arm_q("r1")
    ik.set_bases(shifted, None)
    np.testing.assert_allclose(ik.ee_pose("r1")[:3, 3], ee[:3, 3] + [0.1, -0.05, 0.02],
                               atol=1e-9)
    np.testing.assert_array_equal(ik.arm_q("r1"), q1)


# ----------------------------------------------------------------------------- infeasible


@pytest.fixture(scope="module")
def free_loop() -> ArmLoop:
    """fixed-pair with the bar on its stand and the arms free at home."""
    cfg = dataclasses.replace(scene_preset("fixed-pair"), start="free")
    return ArmLoop(cfg, settle_s=0.5)


def test_target_beyond_reach_settles_fully_stretched_with_the_residual_reported(free_loop):
    """r1 reaches sideways (+y, at shoulder height, gripper along the reach) for a point 0.2 m
    beyond its fully stretched length; r2 has no target.

    "At its limits" here is the workspace boundary: the arm settles straight (shoulder, elbow,
    wrist and TCP on one line pointing at the target, as far from the shoulder as the chain is
    long), the residual is the 0.2 m it cannot close, and no joint leaves its range. No joint
    range is what stops it: the ViperX elbow straightens well inside its range.
    """
    loop = free_loop
    ik, m = loop.ik, loop.ik.model
    rl = loop.layout.robot("r1")
    jid = [m.joint(j).id for j in rl.arm_joints]
    md = ik.configuration.data

    def anchors() -> list[np.ndarray]:
        return [md.xanchor[j].copy() for j in jid]

    a = anchors()
    shoulder, elbow, wrist = a[1], a[2], a[4]  # shoulder, elbow, wrist_angle axes
    chain = (np.linalg.norm(elbow - shoulder) + np.linalg.norm(wrist - elbow)
             + np.linalg.norm(ik.ee_pose("r1")[:3, 3] - wrist))
    assert chain == pytest.approx(0.783, abs=0.005)  # SPECS.md: 0.306 + 0.300 + 0.177 m
    target = rotation([0, 0, 1], math.pi / 2) @ ik.ee_pose("r1")
    target[:3, 3] = shoulder + np.array([0.0, 1.0, 0.0]) * (chain + 0.2)
    r2_q = ik.arm_q("r2")
    obj0 = loop.object_pose()[:3, 3].copy()

    run = loop.run(lambda t: {"r1": target, "r2": None}, 3.0)

    assert not run.solver_failed
    res = np.asarray(run.residual["r1"])
    assert np.isfinite(res).all() and np.isfinite(np.asarray(run.ik_qdot["r1"])).all()
    assert np.isfinite(loop.data.qpos).all() and np.isfinite(loop.data.qvel).all()
    assert res[-1] >= 0.15
    assert res[-1] == pytest.approx(0.2, abs=5e-3)
    # settled: IK joint velocities ~0 over the last 0.5 s, and the physical arm at rest on it
    assert np.abs(np.asarray(run.ik_qdot["r1"][-10:])).max() < 1e-3  # [rad/s]
    assert np.abs(loop.arm_qvel("r1")).max() < 1e-2
    assert np.linalg.norm(loop.ee_pose("r1")[:3, 3] - ik.ee_pose("r1")[:3, 3]) < 1e-3
    # fully stretched toward the target
    a = anchors()
    tcp = ik.ee_pose("r1")[:3, 3]

    def angle(u: np.ndarray, v: np.ndarray) -> float:
        c = float(np.dot(u, v) / np.linalg.norm(u) / np.linalg.norm(v))
        return math.degrees(math.acos(max(-1.0, min(1.0, c))))

    assert np.linalg.norm(tcp - a[1]) >= chain - 2e-3
    assert angle(a[2] - a[1], a[4] - a[2]) < 1.0  # elbow straight [deg]
    assert angle(a[4] - a[2], tcp - a[4]) < 1.0  # wrist straight
    assert angle(tcp - a[1], target[:3, 3] - a[1]) < 0.5  # pointing at the target
    q = ik.arm_q("r1")
    lo, hi = m.jnt_range[jid, 0], m.jnt_range[jid, 1]
    assert np.all(q >= lo) and np.all(q <= hi)
    # r2 had no target: it held. r1's open hand started around the bar's end and the IK kept
    # it 1 cm off the bar (it does not hold it), but the physical hand lags the IK in a swing
    # at the 3.1 rad/s joint speed limit and brushes the bar: it slides ~1 mm on its stand
    np.testing.assert_array_equal(ik.arm_q("r2"), r2_q)
    moved = loop.object_pose()[:3, 3] - obj0
    assert np.linalg.norm(moved) < 5e-3 and abs(moved[2]) < 1e-3


def _min_distance(ik: ArmIK, pairs: list[tuple[int, int]]) -> float:
    fromto = np.zeros(6)
    return min(mujoco.mj_geomDistance(ik.model, ik.configuration.data, g1, g2, 1.0, fromto)
               for g1, g2 in pairs)


@pytest.mark.parametrize("case", ["object", "other arm"])
def test_collision_limit_keeps_links_out_of_the_object_and_the_other_arm(held, case):
    """In the IK's own model:

    - object: r1's EE target slides 25 cm along the held bar, which would drive r1's wrist
      into the bar's end (the hand itself is allowed to touch the bar: it holds it);
    - other arm: with the bar out of the way and r2's pedestal estimated 0.57 m closer, r1's EE
      target is r2's gripper, which r2 holds still (no target).

    Without the collision limit both targets are reached through the body (negative distance);
    with it the arm stops at the limit's minimum distance and reports the residual.
    """
    held.restore(held.start)
    bases, obj = held.base_poses(), held.object_pose()
    if case == "other arm":
        obj = obj.copy()
        obj[2, 3] = -3.0
        bases = dict(bases)
        bases["r2"] = bases["r2"].copy()
        bases["r2"][0, 3] = 0.25
    outcomes = {}
    for collision in (False, True):
        ik = ArmIK("fixed-pair", IKConfig(collision=collision))
        ik.set_bases(bases, obj)
        ik.reset()
        m = ik.model
        r1 = {g for g in range(m.ngeom) if m.geom(g).name.startswith("r1/arm/")}
        if case == "object":
            hand = {"r1/arm/gripper_servo", "r1/arm/palm", "r1/arm/left_pad", "r1/arm/right_pad"}
            group1 = {g for g in r1 if m.geom(g).name not in hand}
            group2 = {m.geom("object/geom").id}
            target = ik.ee_pose("r1")
            target[0, 3] += 0.25
        else:
            group1 = r1
            group2 = {g for g in range(m.ngeom) if m.geom(g).name.startswith("r2/arm/")}
            target = ik.ee_pose("r1")
            target[:3, 3] = ik.configuration.data.xpos[m.body("r2/arm/gripper_link").id]
        pairs = [(a, b) for a in group1 for b in group2
                 if m.geom_contype[a] | m.geom_conaffinity[a]]
        r2_q = ik.arm_q("r2")
        start = _min_distance(ik, pairs)
        dists = []
        for _ in range(60):
            res = ik.solve({"r1": target, "r2": None}, CONTROL_DT)
            assert not res.solver_failed
            assert np.isfinite(res.q["r1"]).all()
            dists.append(_min_distance(ik, pairs))
        np.testing.assert_array_equal(ik.arm_q("r2"), r2_q)
        outcomes[collision] = (start, min(dists), res.pos_error["r1"])
    start, crossed, residual_free = outcomes[False]
    assert start > 0.05
    assert crossed < 0.0 and residual_free < 1e-3  # the target is through the body
    start, kept, residual = outcomes[True]
    d_min = IKConfig().collision_min_distance
    assert kept > 0.9 * d_min, f"min distance {kept * 1e3:.2f} mm"
    assert residual > 0.1  # reported: the arm stopped well short of the target


# ----------------------------------------------------------------------------- bad input


@pytest.fixture(scope="module")
def ik_only(held) -> tuple[ArmIK, dict[str, np.ndarray]]:
    held.restore(held.start)
    ik = ArmIK("fixed-pair")
    ik.set_bases(held.base_poses(), held.object_pose())
    ik.sync(held.model, held.data)
    return ik, {n: ik.ee_pose(n) for n in held.names}


def _bad_pose(kind: str) -> object:
    t = np.eye(4)
    t[:3, 3] = [0.0, 0.0, 0.8]
    if kind == "nan":
        t[0, 3] = np.nan
    elif kind == "inf":
        t[1, 1] = np.inf
    elif kind == "shape":
        return np.eye(3)
    elif kind == "scaled":
        t[:3, :3] *= 1.01
    elif kind == "sheared":
        t[0, 1] = 0.1
    elif kind == "reflection":
        t[2, 2] = -1.0
    elif kind == "bottom row":
        t[3, 0] = 0.5
    return t


BAD_POSES = ["nan", "inf", "shape", "scaled", "sheared", "reflection", "bottom row"]


@pytest.mark.parametrize("kind", BAD_POSES)
def test_invalid_ee_target_raises_invalid_state_naming_the_field(ik_only, kind):
    ik, targets = ik_only
    q = ik.configuration.q.copy()
    with pytest.raises(InvalidState, match=r"ee_targets\['r2'\]"):
        ik.solve({"r1": targets["r1"], "r2": _bad_pose(kind)}, CONTROL_DT)
    np.testing.assert_array_equal(ik.configuration.q, q)  # nothing moved


@pytest.mark.parametrize("kind", ["nan", "shape", "reflection"])
def test_invalid_base_or_object_pose_raises_invalid_state(ik_only, kind):
    ik, _ = ik_only
    with pytest.raises(InvalidState, match=r"base_poses\['r1'\]"):
        ik.set_bases({"r1": _bad_pose(kind)}, None)
    with pytest.raises(InvalidState, match="object_pose"):
        ik.set_bases({}, _bad_pose(kind))


def test_invalid_dt_and_joint_vectors_raise_invalid_state(ik_only):
    ik, targets = ik_only
    for dt in (0.0, -0.05, math.nan, math.inf):
        with pytest.raises(InvalidState, match="dt"):
            ik.solve(targets, dt)
    with pytest.raises(InvalidState, match=r"arm_q\['r1'\].*6"):
        ik.reset({"r1": np.zeros(5)})
    with pytest.raises(InvalidState, match=r"arm_q\['r1'\]"):
        ik.reset({"r1": np.full(6, np.nan)})


def test_unknown_robot_raises_unknown_name_error_listing_the_robots(ik_only):
    ik, targets = ik_only
    calls = [
        lambda: ik.solve({"r3": targets["r1"]}, CONTROL_DT),
        lambda: ik.set_bases({"r3": np.eye(4)}, None),
        lambda: ik.reset({"r3": np.zeros(6)}),
        lambda: ik.arm_q("r3"),
        lambda: ik.ee_pose("r3"),
    ]
    for call in calls:
        with pytest.raises(UnknownNameError, match=r"'r3'.*'r1', 'r2'"):
            call()


@pytest.mark.parametrize("field, value, message", [
    ("position_cost", -1.0, "position_cost"),
    ("orientation_cost", math.nan, "orientation_cost"),
    ("posture_cost", math.inf, "posture_cost"),
    ("max_joint_speed", -0.1, "max_joint_speed"),
    ("iterations", 0, "iterations.*1..50"),
    ("iterations", 1.5, "iterations"),
    ("collision", "yes", "collision must be True or False"),
    ("collision_min_distance", -0.01, "collision_min_distance"),
    ("collision_detection_distance", 0.005, "collision_detection_distance.*>= "
                                            "collision_min_distance"),
    ("solver", "quadprog-that-is-not-here", "solver.*'daqp'"),
])
def test_bad_ik_config_raises_config_error_naming_the_field(field, value, message):
    with pytest.raises(ConfigError, match=message):
        IKConfig(**{field: value})


def test_collision_limit_is_built_and_arm_pairs_are_in_it():
    """Every arm is checked against the other arm, every base, and the object (but its hand)."""
    ik = ArmIK("fixed-pair")
    limits = [lim for lim in ik.limits if isinstance(lim, _CollisionLimit)]
    assert len(limits) == 1 and isinstance(limits[0], mink.Limit)
    # mink's pair filter and order: those of mink's own limit on the same geom groups
    assert limits[0].geom_id_pairs == limits[0].reference.geom_id_pairs
    m = ik.model
    names = {(m.geom(a).name, m.geom(b).name) for a, b in limits[0].geom_id_pairs}
    names |= {(b, a) for a, b in names}
    assert ("r1/arm/palm", "r2/arm/palm") in names
    assert ("r1/arm/wrist", "object/geom") in names
    assert ("r1/arm/palm", "object/geom") not in names  # the hand holds the object
    assert ("r1/arm/lower_forearm", "r1/top") in names  # its own pedestal
    assert not [lim for lim in ArmIK("fixed-pair", IKConfig(collision=False)).limits
                if isinstance(lim, _CollisionLimit)]


def test_ik_qp_is_minks_qp_with_only_the_collision_rows_in_range(held):
    """The IK assembles mink's QP itself (its own posture task and joint limits: mink's
    residual and rows computed faster; its own collision limit: the rows of mink's
    ``CollisionAvoidanceLimit`` in range only, in the QP's units) and calls daqp directly. The
    collision rows must be mink's on the same pairs; the QP, bit for bit, ``mink.build_ik``'s on
    mink's own ``PostureTask``, ``ConfigurationLimit`` and ``VelocityLimit`` (and these
    collision limits); the step ``mink.solve_ik``'s.

    State: r1's wrist driven into the held bar's end (arm-object rows active), r2 held still
    with its hand told it does not hold the bar (its hand limit active too).
    """
    held.restore(held.start)
    ik = ArmIK("fixed-pair")
    ik.set_bases(held.base_poses(), held.object_pose())
    ik.sync(held.model, held.data)
    ik.set_holding({"r2": False})
    target = ik.ee_pose("r1")
    target[0, 3] += 0.25
    for _ in range(20):
        ik.solve({"r1": target, "r2": None}, CONTROL_DT)
    cfg, dt = ik.configuration, CONTROL_DT
    coll = [lim for lim in ik.limits if isinstance(lim, _CollisionLimit)]
    hand = ik._hand_limits["r2"]
    active = 0
    for lim in coll + [hand]:
        ref = lim.reference.compute_qp_inequalities(cfg, dt)
        rows = np.isfinite(ref.h)
        active += int(rows.sum())
        lim.recover = False
        try:
            ours = lim.compute_qp_inequalities(cfg, dt)
        finally:
            lim.recover = True
        if not rows.any():
            assert ours.inactive
            continue
        np.testing.assert_array_equal(ours.G, ref.G[rows])
        np.testing.assert_array_equal(ours.h, ref.h[rows] * dt)
        # with recover on, the pairs inside d_min are asked to leave it: a negative bound
        inside = ref.h[rows] == 0.0
        pushed = lim.compute_qp_inequalities(cfg, dt).h
        assert np.all(pushed[inside] < 0.0)
        np.testing.assert_array_equal(pushed[~inside], ours.h[~inside])
    assert active >= 3  # the wrist and r2's fingers against the bar
    # a target the arm can move toward (up, along the bar's end) from there
    up = target.copy()
    up[2, 3] += 0.05
    ik.frame_tasks["r1"].set_target(mink.SE3.from_matrix(up))
    freeze = mink.DofFreezingTask(ik.model, [int(i) for i in ik._vadr["r2"]])
    posture = mink.PostureTask(ik.model, cost=ik.config.posture_cost)
    posture.set_target(ik.posture.target_q)
    tasks = [posture, ik.frame_tasks["r1"]]
    joints = ik._joint_limits
    limits = [joints.position, joints.velocity, *coll, hand]
    problem = mink.build_ik(cfg, tasks, dt, damping=ik.config.damping, limits=limits,
                            constraints=[freeze])
    ours_limits = ik.limits + [hand]
    assert ours_limits == [joints, *coll, hand]
    H, c = ik._qp_objective(["r1"])
    G, h = ik._qp_inequalities(ours_limits, dt)
    for name, a, b in (("H", H, problem.P), ("c", c, problem.q), ("G", G, problem.G),
                       ("h", h, problem.h)):
        np.testing.assert_array_equal(a, b, err_msg=name)
    ref = mink.solve_ik(cfg, tasks, dt, "daqp", damping=ik.config.damping, limits=limits,
                        constraints=[freeze])
    ours = ik._solve_qp(["r1"], dt, ours_limits, [freeze])
    assert np.abs(ref).max() > 1e-3  # it moves
    np.testing.assert_allclose(ours, ref, rtol=0.0, atol=1e-12)


_TWO_JOINTS = """<mujoco><worldbody><body name="a"><joint name="h1" type="hinge" range="-1 1"/>
  <geom size="0.1"/><body name="b" pos="0 0 0.3"><joint name="{kind}" type="{kind}" {rng}/>
  <geom size="0.1"/></body></body></worldbody></mujoco>"""


@pytest.mark.parametrize("kind", ["hinge", "ball"])
def test_ik_posture_and_joint_limits_are_minks_on_any_model(kind):
    """The IK's posture task and joint limits compute mink's residual and rows in place on
    hinge/slide models and fall back to mink's own code on others (a ball joint here): both
    must give what ``mink.PostureTask``, ``mink.ConfigurationLimit`` and ``mink.VelocityLimit``
    give, bit for bit, at a configuration near the limits."""
    from coopmanip.controllers.arm_ik import _JointLimits, _PostureTask

    rng = 'range="-1 1"' if kind == "hinge" else 'range="0 0.8"'
    m = mujoco.MjModel.from_xml_string(_TWO_JOINTS.format(kind=kind, rng=rng))
    cfg = mink.Configuration(m)
    q = cfg.q
    q[0] = 0.93
    if kind == "ball":
        q[1:] = [math.cos(0.35), 0.0, math.sin(0.35), 0.0]  # 0.7 rad about y
    else:
        q[1] = -0.97
    cfg.update(q)
    target = m.qpos0.copy()
    target[0] = -0.4
    gains = {"cost": 0.3, "gain": 0.7, "lm_damping": 0.2}
    ours, theirs = _PostureTask(m, **gains), mink.PostureTask(m, **gains)
    for task in (ours, theirs):
        task.set_target(target)
    for a, b in zip(ours.compute_qp_residual(cfg), theirs.compute_qp_residual(cfg),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    speeds = {"h1": 2.0} if kind == "ball" else {"h1": 2.0, "hinge": 3.0}
    position, velocity = mink.ConfigurationLimit(m), mink.VelocityLimit(m, speeds)
    joint = _JointLimits(m, position, velocity)
    fast = kind == "hinge"
    assert (joint._G is not None) == fast and ours._in_place == fast  # the path under test
    for dt in (0.01, 0.025, 0.01):
        got = joint.compute_qp_inequalities(cfg, dt)
        want = mink.build_ik(cfg, [theirs], dt, limits=[position, velocity])
        np.testing.assert_array_equal(got.G, want.G)
        np.testing.assert_array_equal(got.h, want.h)
