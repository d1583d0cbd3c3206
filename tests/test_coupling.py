"""Object-centric coupling: property tests over random team states and command sequences."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from itertools import combinations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from coopmanip.controllers.coupling import (
    AXES,
    Captured,
    RateLimits,
    Reference,
    TeamState,
    _couple_reference,
    capture,
    couple,
    inverse_pose,
    make_pose,
    planar_pose,
    pose_from_planar,
    pose_from_pos_quat,
    pose_to_pos_quat,
)
from coopmanip.controllers.modes import enumerate_modes, get_mode
from coopmanip.controllers.sphere_reference import (
    sphere_command,
    sphere_direction,
    sphere_ees,
    sphere_from_ees,
)
from coopmanip.errors import ConfigError, InvalidAction, InvalidState, ModeError
from coopmanip.models.config import ObjectConfig, RobotConfig, SceneConfig

TOL = 1e-9
NEED_MOBILE = {1: 0, 2: 1, 3: 1, 4: 0, 5: 2, 6: 2}

# ------------------------------------------------------------------ strategies and helpers

finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
unit = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
quats = st.lists(unit, min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.2)
points = st.lists(finite, min_size=3, max_size=3).map(np.array)
# Poses come from a seeded generator: one draw per pose keeps thousands of cases fast.
# Hypothesis favours seed 0, which gives the identity (an axis-aligned edge case).
seeds = st.integers(0, 2**32 - 1)


def _seeded_pose(seed):
    if seed == 0:
        return np.eye(4)
    rng = np.random.default_rng(seed)
    return pose_from_pos_quat(rng.uniform(-3, 3, 3), rng.normal(size=4))


poses = seeds.map(_seeded_pose)
axes_st = st.lists(unit, min_size=6, max_size=6).map(np.array)
dts = st.floats(1e-3, 0.1)
limits_st = st.builds(
    RateLimits,
    ee_linear=st.floats(0.0, 0.5),
    object_linear=st.floats(0.0, 0.5),
    object_angular=st.floats(0.0, 2.0),
    base_vx=st.floats(0.0, 1.0),
    base_vy=st.floats(0.0, 1.0),
    base_yaw_rate=st.floats(0.0, 2.0),
)


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _axis_angle(u, a):
    """Rodrigues: rotation by a [rad] about unit axis u."""
    k = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * k @ k


def _seeded_base(seed, tilt, z):
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-3, 3, 2)
    yaw = 0.0 if seed == 0 else rng.uniform(-math.pi, math.pi)
    height = rng.uniform(0.0, 0.6) if z is None else z
    R = _rz(yaw)
    if tilt:
        R = R @ _ry(rng.uniform(-0.3, 0.3)) @ _rx(rng.uniform(-0.3, 0.3))
    return make_pose(R, [x, y, height])


def base_poses(tilt=True, z=None):
    """Base poses: planar, or tilted as a walking trunk is (roll and pitch within 0.3 rad)."""
    return seeds.map(lambda s: _seeded_base(s, tilt, z))


def _scene(mobile):
    robots = tuple(
        RobotConfig(f"r{i + 1}", "a1" if mob else "pedestal", "coop6", pos=(float(i), 0.0))
        for i, mob in enumerate(mobile)
    )
    obj = ObjectConfig() if len(robots) <= 2 else ObjectConfig(shape="disc", length=0.5)
    return SceneConfig(robots, object=obj)


@st.composite
def teams(draw, group, tilt=True, max_n=4):
    """A mode of ``group`` in a random team and a state in which it can be entered."""
    n = draw(st.integers(2, max_n))
    mobile = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    for i in draw(st.permutations(range(n)))[: NEED_MOBILE[group]]:
        mobile[i] = True
    modes = enumerate_modes(_scene(mobile))
    mode = draw(st.sampled_from([m for m in modes if m.group == group]))
    names = [f"r{i + 1}" for i in range(n)]
    bases = {r: draw(base_poses(tilt=tilt)) for r in names}
    ees = {r: draw(poses) for r in names}
    others = draw(st.sets(st.sampled_from(names)))
    grasping = frozenset(mode.needs_grasp) | others
    obj = draw(st.one_of(st.none(), poses))
    if group == 4:
        p1, p2 = ees[mode.arms[0]][:3, 3], ees[mode.arms[1]][:3, 3]
        assume(np.linalg.norm(p1 - p2) > 0.05)
    return mode, TeamState(bases, ees, obj, grasping)


def _se2(g):
    c, s = math.cos(g[2]), math.sin(g[2])
    return np.array([[c, -s, g[0]], [s, c, g[1]], [0, 0, 1.0]])


def _se2_exp_step(g, twist, dt):
    """Exact pose after holding body twist (vx, vy, w) for dt, independent of the module."""
    vx, vy, w = twist
    th = w * dt
    if abs(th) < 1e-12:
        dx, dy = vx * dt, vy * dt
    else:
        dx = (math.sin(th) * vx - (1 - math.cos(th)) * vy) / w
        dy = ((1 - math.cos(th)) * vx + math.sin(th) * vy) / w
    m = _se2(g) @ _se2([dx, dy, th])
    return np.array([m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0])])


def _rel_se2(a, b):
    m = np.linalg.inv(_se2(a)) @ _se2(b)
    return np.array([m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0])])


def _same_planar(a, b, tol=TOL):
    assert abs(a[0] - b[0]) < tol and abs(a[1] - b[1]) < tol
    assert abs(math.remainder(a[2] - b[2], 2 * math.pi)) < tol


def _close(a, b, tol=TOL):
    np.testing.assert_allclose(a, b, atol=tol, rtol=0)


# ------------------------------------------------------------------ group 4: bimanual


@settings(max_examples=400, deadline=None)
@given(teams(4), st.lists(st.tuples(axes_st, dts), min_size=1, max_size=6), limits_st)
def test_group4_grasps_and_distances_are_invariant(team, steps, limits):
    mode, state = team
    cap = capture(mode, state)
    held = sorted(state.grasping)
    assert set(mode.arms) <= set(held)
    dist0 = {(a, b): np.linalg.norm(state.ee_poses[a][:3, 3] - state.ee_poses[b][:3, 3])
             for a, b in combinations(held, 2)}
    pos = cap.object_pose[:3, 3].copy()
    for axes, dt in steps:
        out = couple(mode, axes, dt, state, cap, limits)
        cap = out.captured
        T_WO = out.object_target
        for a in held:  # each EE's pose in the object frame is its grasp at entry
            _close(inverse_pose(T_WO) @ out.ee_targets[a], cap.grasps[a])
        for (a, b), d in dist0.items():
            assert abs(np.linalg.norm(out.ee_targets[a][:3, 3] - out.ee_targets[b][:3, 3])
                       - d) < TOL
        for r in state.robots:
            assert np.all(out.base_twists[r] == 0)
            if r not in state.grasping:
                _close(out.ee_targets_base[r], cap.ee_in_base[r])
        # translation integrates the command in the grasp frame G (Eq. 9)
        pos = pos + cap.command_frame @ (limits.object_linear * axes[:3]) * dt
        _close(T_WO[:3, 3], pos)
    assert cap.reference.elapsed == pytest.approx(sum(dt for _, dt in steps))


@st.composite
def sphere_cases(draw):
    """Two EEs on the paper's sphere, the object centred between them (tracked or not)."""
    x1 = draw(points)
    d = draw(st.floats(0.1, 2.0))
    yaw, roll = draw(st.floats(-math.pi, math.pi)), draw(st.floats(-1.4, 1.4))
    x2 = x1 - d * sphere_direction(yaw, roll)
    e1 = pose_from_pos_quat(x1, draw(quats))
    e2 = pose_from_pos_quat(x2, draw(quats))
    obj = draw(st.one_of(st.none(), quats.map(lambda q: pose_from_pos_quat((x1 + x2) / 2, q))))
    mobile = draw(st.lists(st.booleans(), min_size=2, max_size=2))
    modes = enumerate_modes(_scene(mobile))
    mode = get_mode(modes, "4 bimanual r1+r2")
    bases = {r: draw(base_poses()) for r in ("r1", "r2")}
    return mode, TeamState(bases, {"r1": e1, "r2": e2}, obj, frozenset({"r1", "r2"}))


@settings(max_examples=400, deadline=None)
@given(sphere_cases(), st.lists(st.tuples(axes_st, dts), min_size=1, max_size=8),
       st.booleans(), limits_st)
def test_group4_roll_and_yaw_match_the_corrected_sphere_equations(case, steps, move, limits):
    mode, state = case
    x1, x2 = state.ee_poses["r1"][:3, 3], state.ee_poses["r2"][:3, 3]
    sphere0 = sphere_from_ees(x1, x2)
    cap = capture(mode, state)
    d_yaw = d_roll = 0.0
    d_centre = np.zeros(3)
    for axes, dt in steps:
        a = axes.copy()
        a[4] = 0.0  # no pitch: the sphere equations carry roll and yaw
        if not move:
            a[:3] = 0.0
        out = couple(mode, a, dt, state, cap, limits)
        cap = out.captured
        d_roll += limits.object_angular * a[3] * dt
        d_yaw += limits.object_angular * a[5] * dt
        d_centre += cap.command_frame @ (limits.object_linear * a[:3]) * dt
        want1, want2 = sphere_ees(sphere_command(sphere0, d_centre, d_yaw, d_roll))
        got1, got2 = out.ee_targets["r1"][:3, 3], out.ee_targets["r2"][:3, 3]
        _close(got1, want1)
        _close(got2, want2)
        centre = out.object_target[:3, 3]
        _close((got1 + got2) / 2, centre)  # on a line through the centre, opposite
        _close(np.cross(got1 - centre, got2 - centre), np.zeros(3))
        assert abs(np.linalg.norm(got1 - got2) - sphere0.diameter) < TOL


@settings(max_examples=200, deadline=None)
@given(sphere_cases(), st.lists(st.tuples(unit, dts), min_size=1, max_size=6))
def test_group4_pitch_turns_the_ees_about_the_diameter_without_moving_them(case, steps):
    mode, state = case
    cap = capture(mode, state)
    e0 = {r: state.ee_poses[r] for r in ("r1", "r2")}
    u = e0["r1"][:3, 3] - e0["r2"][:3, 3]
    u /= np.linalg.norm(u)
    limits = RateLimits()
    pitch = 0.0
    for p, dt in steps:
        out = couple(mode, [0, 0, 0, 0, p, 0], dt, state, cap, limits)
        cap = out.captured
        pitch += limits.object_angular * p * dt
        for r in ("r1", "r2"):
            _close(out.ee_targets[r][:3, 3], e0[r][:3, 3])
            _close(out.ee_targets[r][:3, :3], _axis_angle(u, pitch) @ e0[r][:3, :3])


@settings(max_examples=200, deadline=None)
@given(teams(4), st.lists(st.tuples(unit, dts), min_size=1, max_size=5))
def test_group4_yaw_turns_the_object_about_the_world_vertical(team, steps):
    mode, state = team
    cap = capture(mode, state)
    R0 = cap.object_pose[:3, :3]
    yaw = 0.0
    for y, dt in steps:
        out = couple(mode, [0, 0, 0, 0, 0, y], dt, state, cap)
        cap = out.captured
        yaw += RateLimits().object_angular * y * dt
        _close(out.object_target[:3, :3], _rz(yaw) @ R0)
        _close(out.object_target[:3, 3], cap.object_pose[:3, 3])


# ------------------------------------------------------------------ groups 2, 3: one base


def _noisy_ees(data, robots):
    """EE estimates that targets must not depend on (they are noise for these modes)."""
    rng = np.random.default_rng(data.draw(seeds))
    return {r: pose_from_pos_quat(rng.uniform(-3, 3, 3), rng.normal(size=4)) for r in robots}


def _moved(state, movers, draw_pose, draw_ee):
    bases = dict(state.base_poses)
    for r in movers:
        bases[r] = draw_pose
    return replace(state, base_poses=bases, ee_poses=draw_ee)


@settings(max_examples=300, deadline=None)
@given(teams(2), st.data(), limits_st)
def test_group2_object_fixed_in_world_and_undriven_robots_keep_targets(team, data, limits):
    mode, state = team
    b = mode.bases[0]
    cap = capture(mode, state)
    T_WO0 = cap.object_pose.copy()
    first = couple(mode, np.zeros(6), 0.01, state, cap, limits)
    for _ in range(data.draw(st.integers(1, 4))):
        axes, dt = data.draw(axes_st), data.draw(dts)
        # the driven base moves anywhere; the EE estimates are noise the targets must ignore
        noisy = _noisy_ees(data, state.robots)
        state = _moved(state, [b], data.draw(base_poses()), noisy)
        out = couple(mode, axes, dt, state, cap, limits)
        cap = out.captured
        _close(out.object_target, T_WO0)
        for r in state.robots:
            if r in state.grasping:
                _close(out.ee_targets[r], first.ee_targets[r])
            if r != b:  # not driven: no twist, same target as at entry
                assert np.all(out.base_twists[r] == 0)
                _close(out.ee_targets[r], first.ee_targets[r])
        _close(out.base_twists[b], [limits.base_vx * axes[0], limits.base_vy * axes[1],
                                    limits.base_yaw_rate * axes[5]])


@settings(max_examples=300, deadline=None)
@given(teams(3, tilt=False), st.data(), limits_st)
def test_group3_object_fixed_in_the_driven_base_frame(team, data, limits):
    mode, state = team
    b = mode.bases[0]
    z = state.base_poses[b][2, 3]
    cap = capture(mode, state)
    obj_in_b = inverse_pose(state.base_poses[b]) @ cap.object_pose
    first = couple(mode, np.zeros(6), 0.01, state, cap, limits)
    untracked = capture(mode, replace(state, object_pose=None))
    for _ in range(data.draw(st.integers(1, 4))):
        axes, dt = data.draw(axes_st), data.draw(dts)
        noisy = _noisy_ees(data, state.robots)
        state = _moved(state, [b], data.draw(base_poses(tilt=False, z=z)), noisy)
        out = couple(mode, axes, dt, state, cap, limits)
        cap = out.captured
        _close(inverse_pose(state.base_poses[b]) @ out.object_target, obj_in_b)
        _close(out.ee_targets_base[b], first.ee_targets_base[b])  # b's arm is still
        for r in state.robots:
            if r in state.grasping:
                _close(out.ee_targets[r], out.object_target @ cap.grasps[r])
            if r != b:
                assert np.all(out.base_twists[r] == 0)
        # the EE targets do not depend on which object frame is used
        other = couple(mode, axes, dt, state, untracked, limits)
        untracked = other.captured
        for r in state.robots:
            _close(other.ee_targets[r], out.ee_targets[r], 1e-8)


@settings(max_examples=200, deadline=None)
@given(teams(3, tilt=True), st.data())
def test_group3_tilted_base_couples_the_object_to_its_ground_frame(team, data):
    mode, state = team
    b = mode.bases[0]
    cap = capture(mode, state)
    g0 = pose_from_planar(planar_pose(state.base_poses[b]))
    obj_in_ground = inverse_pose(g0) @ cap.object_pose
    for _ in range(data.draw(st.integers(1, 3))):
        state = _moved(state, [b], data.draw(base_poses(tilt=True)), dict(state.ee_poses))
        out = couple(mode, data.draw(axes_st), data.draw(dts), state, cap)
        cap = out.captured
        g = pose_from_planar(planar_pose(state.base_poses[b]))
        _close(inverse_pose(g) @ out.object_target, obj_in_ground)


# ------------------------------------------------------------------ groups 5, 6: formations


@pytest.mark.parametrize("group", [5, 6])
@settings(max_examples=250, deadline=None)
@given(data=st.data())
def test_formation_keeps_every_follower_relative_to_the_leader(group, data):
    mode, state = data.draw(teams(group, tilt=False))
    limits = data.draw(limits_st)
    lead = mode.leader
    cap = capture(mode, state)
    planar0 = {r: planar_pose(state.base_poses[r]) for r in state.robots}
    rel0 = {f: _rel_se2(planar0[lead], planar0[f]) for f in mode.followers}
    T_WO0 = cap.object_pose.copy()
    obj_in_lead = inverse_pose(pose_from_planar(planar0[lead])) @ T_WO0
    heights = {r: state.base_poses[r][2, 3] for r in state.robots}
    planar = dict(planar0)
    for _ in range(data.draw(st.integers(1, 6))):
        axes, dt = data.draw(axes_st), data.draw(dts)
        out = couple(mode, axes, dt, state, cap, limits)
        cap = out.captured
        lead_now = pose_from_planar(planar[lead])
        for f in mode.followers:
            _same_planar(_rel_se2(planar[lead], out.follower_targets[f]), rel0[f])
            _same_planar(out.follower_targets[f], planar[f])  # exact tracking so far
        if group == 5:
            _close(inverse_pose(lead_now) @ out.object_target, obj_in_lead)
        else:
            _close(out.object_target, T_WO0)
        for r in state.robots:
            if r in state.grasping:
                _close(out.ee_targets[r], out.object_target @ cap.grasps[r])
            if r not in mode.bases:
                assert np.all(out.base_twists[r] == 0)
        # every base moves exactly by its twist over dt (SE(2) exponential)
        planar = {r: _se2_exp_step(planar[r], out.base_twists[r], dt) for r in state.robots}
        for f in mode.followers:
            _same_planar(_rel_se2(planar[lead], planar[f]), rel0[f])
        state = replace(state, base_poses={
            r: pose_from_planar(planar[r], heights[r]) for r in state.robots})


# ------------------------------------------------------------------ group 1: individual


@settings(max_examples=200, deadline=None)
@given(teams(1), st.data(), limits_st)
def test_group1_drives_one_base_or_integrates_one_arm_in_its_base_frame(team, data, limits):
    mode, state = team
    cap = capture(mode, state)
    arm = mode.arms[0] if mode.arms else None
    start = cap.ee_in_base[arm].copy() if arm else None
    total = np.zeros(3)
    for _ in range(data.draw(st.integers(1, 5))):
        axes, dt = data.draw(axes_st), data.draw(dts)
        movers = list(mode.bases) or [data.draw(st.sampled_from(state.robots))]
        state = _moved(state, movers, data.draw(base_poses()),
                       _noisy_ees(data, state.robots))
        out = couple(mode, axes, dt, state, cap, limits)
        cap = out.captured
        assert out.object_target is None
        for r in state.robots:
            if mode.bases and r == mode.bases[0]:
                _close(out.base_twists[r], [limits.base_vx * axes[0], limits.base_vy * axes[1],
                                            limits.base_yaw_rate * axes[5]])
            else:
                assert np.all(out.base_twists[r] == 0)
            if r != arm:  # held in its base frame, whatever the base does
                _close(out.ee_targets_base[r], cap.ee_in_base[r])
            _close(out.ee_targets[r], state.base_poses[r] @ out.ee_targets_base[r])
        if arm:
            total += limits.ee_linear * axes[:3] * dt  # Eq. (2)
            _close(out.ee_targets_base[arm][:3, 3], start[:3, 3] + total)
            _close(out.ee_targets_base[arm][:3, :3], start[:3, :3])


def test_full_stick_reaches_the_documented_default_limits():
    modes = enumerate_modes("paper-real")
    eye = {r: make_pose(None, [i, 0, 0]) for i, r in enumerate(("r1", "r2"))}
    ees = {r: make_pose(None, [i, 0, 0.5]) for i, r in enumerate(("r1", "r2"))}
    state = TeamState(eye, ees, None, frozenset({"r1", "r2"}))
    out = couple(modes[0], np.ones(6), 0.1, state, capture(modes[0], state))
    _close(out.base_twists["r1"], [0.3, 0.15, 0.4])
    out = couple(modes[2], np.ones(6), 0.1, state, capture(modes[2], state))
    _close(out.ee_targets_base["r1"][:3, 3], [0.01, 0.01, 0.51])


# ------------------------------------------------------------------ helpers


@settings(max_examples=300, deadline=None)
@given(points, quats)
def test_pos_quat_round_trip_wxyz(p, q):
    T = pose_from_pos_quat(p, q)
    p2, q2 = pose_to_pos_quat(T)
    qn = np.asarray(q) / np.linalg.norm(q)
    _close(p2, p)
    assert min(np.abs(q2 - qn).max(), np.abs(q2 + qn).max()) < 1e-9
    assert q2[0] >= 0
    _close(pose_from_pos_quat(p2, q2), T)


def test_quaternion_convention_is_wxyz():
    T = pose_from_pos_quat([0, 0, 0], [math.cos(0.25), 0, 0, math.sin(0.25)])  # 0.5 rad about z
    _close(T[:3, :3], _rz(0.5), 1e-12)


# ------------------------------------------------------------------ input checks


def _paper_state(**kw):
    bases = {"r1": make_pose(None, [-0.8, 0, 0.3]), "r2": make_pose(_rz(math.pi), [0.8, 0, 0.3])}
    ees = {"r1": make_pose(None, [-0.4, 0, 0.5]), "r2": make_pose(_rz(math.pi), [0.4, 0, 0.5])}
    args = {"base_poses": bases, "ee_poses": ees, "object_pose": None,
            "grasping": frozenset({"r1", "r2"})}
    args.update(kw)
    return TeamState(**args)


@pytest.mark.parametrize(
    ("axes", "match"),
    [
        ([0, 0, 0, np.nan, 0, 0], r"axes\[3\] \(roll\)"),
        ([0, np.inf, 0, 0, 0, 0], r"axes\[1\] \(y\)"),
        ([0, 0, 0, 0, 0, 1.5], r"axes\[5\] \(yaw\) = 1.5 is outside \[-1, 1\]"),
        ([0, 0, 0, 0, 0], r"shape \(6,\)"),
        ([[0] * 6], r"shape \(6,\)"),
        ("fast", r"axes must"),
        (None, r"axes must"),
    ],
)
def test_bad_axes_raise_invalid_action_naming_the_axis(axes, match):
    mode = enumerate_modes("paper-real")[8]
    state = _paper_state()
    with pytest.raises(InvalidAction, match=match):
        couple(mode, axes, 0.01, state, capture(mode, state))


@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan, np.inf, 2.0, "x"])
def test_bad_dt_raises_config_error(dt):
    mode = enumerate_modes("paper-real")[8]
    state = _paper_state()
    with pytest.raises(ConfigError, match="dt"):
        couple(mode, np.zeros(6), dt, state, capture(mode, state))


def test_bad_states_raise_invalid_state_naming_the_field():
    good = _paper_state()
    nan = good.base_poses["r1"].copy()
    nan[0, 3] = np.nan
    with pytest.raises(InvalidState, match=r"base_poses\['r1'\] has NaN"):
        _paper_state(base_poses={"r1": nan, "r2": good.base_poses["r2"]})
    skew = good.ee_poses["r2"].copy()
    skew[0, 1] = 0.3
    with pytest.raises(InvalidState, match=r"ee_poses\['r2'\] rotation"):
        _paper_state(ee_poses={"r1": good.ee_poses["r1"], "r2": skew})
    mirror = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(InvalidState, match="object_pose rotation"):
        _paper_state(object_pose=mirror)
    with pytest.raises(InvalidState, match=r"shape \(4, 4\)"):
        _paper_state(object_pose=np.eye(3))
    with pytest.raises(InvalidState, match="last row"):
        bad = np.eye(4)
        bad[3, 0] = 1.0
        _paper_state(object_pose=bad)
    with pytest.raises(InvalidState, match="must equal base_poses names"):
        _paper_state(ee_poses={"r1": good.ee_poses["r1"]})
    with pytest.raises(InvalidState, match=r"unknown arm\(s\) \['r9'\]; valid names: 'r1', 'r2'"):
        _paper_state(grasping={"r1", "r9"})
    with pytest.raises(InvalidState, match="set of robot names"):
        _paper_state(grasping="r1")
    with pytest.raises(InvalidState, match="mapping"):
        _paper_state(base_poses=[np.eye(4)])
    with pytest.raises(InvalidState, match="quat_wxyz is zero"):
        pose_from_pos_quat([0, 0, 0], [0, 0, 0, 0])


def test_mode_errors_name_the_missing_grasp_and_the_wrong_mode():
    modes = enumerate_modes("paper-real")
    state = _paper_state(grasping=frozenset({"r1"}))
    with pytest.raises(ModeError, match=r"4 bimanual r1\+r2.*\['r2'\].*arms holding it: 'r1'"):
        capture(modes[8], state)
    with pytest.raises(ModeError, match=r"needs arm\(s\) \['r2'\].*holding it: 'r1'"):
        capture(modes[5], state)
    with pytest.raises(ModeError, match="holding it: none"):
        capture(modes[4], _paper_state(grasping=frozenset()))
    capture(modes[4], state)  # r1 holds: base r1 about fixed object is fine
    capture(modes[0], _paper_state(grasping=frozenset()))  # group 1 needs no grasp
    full = _paper_state()
    cap = capture(modes[8], full)
    with pytest.raises(ModeError, match="recorded for mode '4 bimanual r1\\+r2'"):
        couple(modes[9], np.zeros(6), 0.01, full, cap)
    with pytest.raises(ModeError, match="call capture\\(\\) again"):
        couple(modes[8], np.zeros(6), 0.01, state, cap)
    with pytest.raises(ModeError, match="Mode"):
        capture(8, full)  # type: ignore[arg-type]
    trio = enumerate_modes("trio")
    with pytest.raises(ModeError, match=r"\['r3'\] that the state lacks"):
        capture(trio[-1], full)
    coincide = _paper_state(ee_poses={"r1": make_pose(None, [0, 0, 0.5]),
                                      "r2": make_pose(None, [0, 0, 0.5])})
    with pytest.raises(InvalidState, match="coincide"):
        capture(modes[8], coincide)


def test_rate_limits_and_captured_checks():
    with pytest.raises(ConfigError, match="RateLimits.base_vx"):
        RateLimits(base_vx=-0.1)
    with pytest.raises(ConfigError, match="RateLimits.object_angular"):
        RateLimits(object_angular=float("nan"))
    mode = enumerate_modes("paper-real")[8]
    state = _paper_state()
    cap = capture(mode, state)
    assert isinstance(cap, Captured)
    with pytest.raises(ConfigError, match="limits"):
        couple(mode, np.zeros(6), 0.01, state, cap, limits={"ee_linear": 1})
    with pytest.raises(ModeError, match="capture"):
        couple(mode, np.zeros(6), 0.01, state, {"mode": mode})
    # captured and output arrays are read-only: nobody can corrupt the reference
    out = couple(mode, np.zeros(6), 0.01, state, cap)
    with pytest.raises(ValueError, match="read-only"):
        out.ee_targets["r1"][0, 3] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        cap.grasps["r1"][0, 0] = 1.0
    assert len(AXES) == 6


# ------------------------------------------------------------------ the plain formulas


def _bits(a, b, where):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape and a.tobytes() == b.tobytes(), (where, a, b)  # -0.0 too


def _same_record(a, b, where):
    """Two records of coupling's frozen classes: every field, arrays to the bit."""
    assert type(a) is type(b), where
    for k, va in a.__dict__.items():
        vb = b.__dict__[k]
        if isinstance(va, np.ndarray) or isinstance(vb, np.ndarray):
            assert va is not None and vb is not None, (where, k)
            _bits(va, vb, f"{where}.{k}")
        elif isinstance(va, Mapping):
            assert list(va) == list(vb), (where, k)
            for name in va:
                _bits(va[name], vb[name], f"{where}.{k}[{name!r}]")
        elif isinstance(va, Reference):
            _same_record(va, vb, f"{where}.{k}")
        else:
            assert va == vb, (where, k, va, vb)


@pytest.mark.parametrize("group", [1, 2, 3, 4, 5, 6])
@settings(max_examples=40, deadline=None)
@given(data=st.data(), limits=st.one_of(st.none(), limits_st))
def test_couple_equals_its_plain_reference_bit_for_bit(group, data, limits):
    """couple() inlines the SE(2)/SE(3) helpers and batches its per-robot products;
    ``_couple_reference`` is the same map written with the helpers, one 4x4 product per robot.
    In every mode group, over a few steps with new base and EE poses each, every output (twists,
    EE targets in the world and in the base frames, the object and follower targets, the
    integrated reference) must be the reference's to the last bit, and read-only."""
    mode, state = data.draw(teams(group))
    cap = capture(mode, state)
    for _ in range(data.draw(st.integers(1, 3))):
        axes, dt = data.draw(axes_st), data.draw(dts)
        bases = {r: data.draw(base_poses()) for r in state.robots}
        state = replace(state, base_poses=bases, ee_poses=_noisy_ees(data, state.robots))
        out = couple(mode, axes, dt, state, cap, limits)
        ref = _couple_reference(mode, axes, dt, state, cap, limits)
        for name in ("base_twists", "ee_targets", "ee_targets_base", "follower_targets"):
            got, want = getattr(out, name), getattr(ref, name)
            assert list(got) == list(want), name
            for r in want:
                _bits(got[r], want[r], f"{name}[{r!r}]")
        assert (out.object_target is None) == (group == 1)
        if out.object_target is not None:
            _bits(out.object_target, ref.object_target, "object target")
        assert list(out.follower_targets) == list(mode.followers)
        _same_record(out.captured, ref.captured, "captured")
        arrays = [out.object_target, *out.ee_targets.values(), *out.ee_targets_base.values(),
                  *out.base_twists.values(), *out.follower_targets.values(),
                  out.captured.reference.arm_target, out.captured.reference.object_position,
                  out.captured.reference.object_angles]
        for a in arrays:
            if a is not None:
                assert a.dtype == np.float64 and not a.flags.writeable
        assert out.captured.reference.elapsed == cap.reference.elapsed + dt
        cap = out.captured
