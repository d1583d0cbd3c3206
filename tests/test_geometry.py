"""coopmanip.geometry against its references: MuJoCo's mju_* functions and mink.lie's SO3/SE3.

Where geometry writes a function out (for speed, or because the recorded episodes were computed
with that rounding), the test holds it equal to the mujoco or mink version: bit for bit where
they agree, to a few ulp where they round differently.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from mink.lie import SE3, SO3
from mink.lie import skew as mink_skew

from coopmanip import geometry as g
from coopmanip.errors import InvalidState

ULP = 4 * np.finfo(float).eps  # a few ulp of a unit-sized number
ANGLE = st.floats(-50.0, 50.0, allow_nan=False)
SMALL = st.floats(-3.0, 3.0, allow_nan=False)
VEC3 = st.tuples(SMALL, SMALL, SMALL).map(np.array)
QUAT = st.tuples(SMALL, SMALL, SMALL, SMALL).map(np.array).filter(
    lambda q: np.linalg.norm(q) > 1e-3)
UNIT = QUAT.map(lambda q: q / np.linalg.norm(q))
PLANAR = st.tuples(SMALL, SMALL, ANGLE).map(np.array)
fast = settings(max_examples=300, deadline=None)


def _same_rotation(a: np.ndarray, b: np.ndarray, tol: float = 1e-12) -> bool:
    """Quaternions a and b are one rotation (q and -q are), to ``tol``."""
    return min(np.abs(a - b).max(), np.abs(a + b).max()) <= tol


def _mod_2pi_close(a: float, b: float, tol: float = 1e-12) -> bool:
    d = (a - b) % (2 * math.pi)
    return min(d, 2 * math.pi - d) <= tol


# ------------------------------------------------------------------------------- angles


@fast
@given(ANGLE)
def test_wrap_angle_is_in_range_and_the_same_angle(a):
    w = g.wrap_angle(a)
    assert -math.pi <= w <= math.pi
    assert _mod_2pi_close(w, a)


@fast
@given(ANGLE)
def test_wrap_angle_is_idempotent_up_to_rounding(a):
    w = g.wrap_angle(a)
    assert _mod_2pi_close(g.wrap_angle(w), w, 1e-15)
    if -3.0 < w < 3.0:  # away from the seam the value itself is kept
        assert abs(g.wrap_angle(w) - w) <= 1e-15


def test_wrap_angle_on_an_array_is_the_float_version_elementwise():
    a = np.random.default_rng(0).uniform(-40.0, 40.0, 1000)
    assert np.array_equal(g.wrap_angle(a), [g.wrap_angle(v) for v in a.tolist()])
    assert g.wrap_angle(math.pi) == -math.pi  # [-pi, pi)


@fast
@given(ANGLE)
def test_the_atan2_wrap_agrees_except_at_the_seam(a):
    w, v = g.wrap_angle(a), g.wrap_angle_atan2(a)
    assert -math.pi < v <= math.pi
    assert _mod_2pi_close(w, v, 1e-14)
    if abs(w) < 3.14:
        assert abs(w - v) <= 1e-14


# ---------------------------------------------------------------------------------- yaw


@fast
@given(ANGLE)
def test_yaw_of_a_rotation_about_z_is_the_wrapped_angle(a):
    assert _mod_2pi_close(g.yaw_of_quat(g.quat_from_yaw(a)), g.wrap_angle(a), 1e-14)
    assert _mod_2pi_close(g.yaw_of_mat(g.rot_z(a)), g.wrap_angle(a), 1e-14)
    q = SO3.from_z_radians(a).wxyz
    assert _mod_2pi_close(g.yaw_of_quat(q), g.wrap_angle(a), 1e-14)


@fast
@given(UNIT)
def test_yaw_of_quat_matches_mink_and_the_matrix_form(q):
    y = g.yaw_of_quat(q)
    assert _mod_2pi_close(y, float(SO3(wxyz=q).compute_yaw_radians()), 1e-14)
    R = g.quat_to_mat(q)
    assume(math.hypot(R[0, 0], R[1, 0]) > 1e-6)  # the heading is defined
    assert _mod_2pi_close(y, g.yaw_of_mat(R), 1e-9)
    assert y == g.yaw_of_quat(list(q)) == g.yaw_of_quat(tuple(q))


def test_yaw_of_mat_reads_xmat_matrices_and_poses_alike():
    R = g.quat_to_mat(np.array([0.3, -0.2, 0.5, 0.9]) / np.linalg.norm([0.3, -0.2, 0.5, 0.9]))
    T = g.make_pose(R, np.array([1.0, 2.0, 3.0]))
    assert g.yaw_of_mat(R.ravel()) == g.yaw_of_mat(R) == g.yaw_of_mat(T) == \
        math.atan2(R[1, 0], R[0, 0])


# --------------------------------------------------------------------------------- SE(2)


@fast
@given(PLANAR, PLANAR)
def test_se2_relative_undoes_se2_compose(a, b):
    r = g.se2_relative(a, g.se2_compose(a, b))
    np.testing.assert_allclose(r[:2], b[:2], atol=1e-12)
    assert _mod_2pi_close(r[2], b[2], 1e-12)


@fast
@given(PLANAR, PLANAR)
def test_se2_compose_is_the_se3_product_of_planar_poses(a, b):
    want = g.planar_pose(g.pose_from_planar(a) @ g.pose_from_planar(b))
    got = g.se2_compose(a, b)
    np.testing.assert_allclose(got[:2], want[:2], atol=1e-12)
    assert _mod_2pi_close(got[2], want[2], 1e-12)
    assert -math.pi <= got[2] <= math.pi


def test_se2_relative_on_rows_is_the_pose_version_row_by_row():
    rng = np.random.default_rng(1)
    a = rng.uniform(-5.0, 5.0, (200, 3))
    b = rng.uniform(-5.0, 5.0, (200, 3))
    rows = g.se2_relative(a, b)
    assert rows.shape == (200, 3)
    assert np.array_equal(rows, [g.se2_relative(x, y) for x, y in zip(a, b)])


def test_se2_wrap_argument_picks_the_convention():
    a, b = np.array([0.0, 0.0, math.pi / 2]), np.array([0.0, 0.0, math.pi / 2])
    assert g.se2_compose(a, b)[2] == -math.pi
    assert g.se2_compose(a, b, wrap=g.wrap_angle_atan2)[2] == math.pi


# ------------------------------------------------------------------------ rotation matrices


@fast
@given(ANGLE)
def test_axis_rotations_match_mink(a):
    for ours, theirs in ((g.rot_x, SO3.from_x_radians), (g.rot_y, SO3.from_y_radians),
                         (g.rot_z, SO3.from_z_radians)):
        # (below 1e-15 rad mink's mju_normalize3 turns the axis to +x: the sign of a is lost)
        np.testing.assert_allclose(ours(a), theirs(a).as_matrix(), atol=ULP + 2e-15)


@fast
@given(VEC3, VEC3)
def test_skew_is_minks_and_the_cross_product(w, v):
    assert np.array_equal(g.skew(w), mink_skew(w))
    np.testing.assert_allclose(g.skew(w) @ v, np.cross(w, v), atol=1e-14)


@fast
@given(VEC3.filter(lambda v: np.linalg.norm(v) < 3.1))
def test_rotation_angle_of_a_rotation_vector_is_its_norm(v):
    assert abs(g.rotation_angle(g.quat_to_mat(g.quat_exp(v))) - np.linalg.norm(v)) < 1e-7


# ------------------------------------------------------------------------------ quaternions


@fast
@given(QUAT, QUAT)
def test_quat_mul_is_mujocos_product_to_a_few_ulp(a, b):
    ref = np.empty(4)
    mujoco.mju_mulQuat(ref, a, b)
    np.testing.assert_allclose(g.quat_mul(a, b), ref,
                               atol=ULP * np.linalg.norm(a) * np.linalg.norm(b))


def test_quat_mul_broadcasts_bit_for_bit():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(50, 4)), rng.normal(size=(50, 4))
    rows = g.quat_mul(a, b)
    assert np.array_equal(rows, [g.quat_mul(x, y) for x, y in zip(a, b)])
    assert np.array_equal(g.quat_mul(a[0][None, :], b), [g.quat_mul(a[0], y) for y in b])


@fast
@given(UNIT, UNIT)
def test_quat_right_matrix_multiplies_from_the_right(q, d):
    M = g.quat_right_matrix(d)
    assert np.array_equal(np.abs(M), np.abs(d)[g._RMUL_IDX])  # entries copy or negate d's
    np.testing.assert_allclose(M @ q, g.quat_mul(q, d), atol=ULP)
    out = np.empty((1, 4, 4))
    assert g.quat_right_matrix(d[None, :], out=out) is out
    assert np.array_equal(out[0], M)


@fast
@given(QUAT)
def test_quat_conj_is_mju_negquat(q):
    ref = np.empty(4)
    mujoco.mju_negQuat(ref, q)
    assert np.array_equal(g.quat_conj(q), ref)


@fast
@given(VEC3)
def test_quat_exp_matches_mink(v):
    np.testing.assert_allclose(g.quat_exp(v), SO3.exp(v).wxyz, atol=ULP)


@fast
@given(UNIT)
def test_quat_log_matches_mink_and_inverts_quat_exp(q):
    r = g.quat_log(q)
    assert np.linalg.norm(r) <= math.pi + 1e-12
    assert _same_rotation(g.quat_exp(r), q)
    if q[0] != 0.0:  # mink's log returns 0 for a half turn with w == 0 (np.sign(0) == 0)
        assert np.array_equal(g.quat_log(-q), r)
        # and 0 below its epsilon: a rotation of 2e-12 rad is 0 to mink
        np.testing.assert_allclose(r, SO3(wxyz=q).log(), atol=1e-9)


def test_quat_exp_and_log_are_vectorised_row_by_row():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(20, 3))
    q = g.quat_exp(v)
    assert np.array_equal(q, [g.quat_exp(x) for x in v])
    assert np.array_equal(g.quat_log(q), [g.quat_log(x) for x in q])
    assert np.array_equal(g.quat_exp(np.zeros(3)), [1.0, 0.0, 0.0, 0.0])


@fast
@given(QUAT, QUAT)
def test_rotation_error_is_minks_relative_rotation(q, goal):
    got = g.rotation_error(q, goal)
    qn, gn = q / np.linalg.norm(q), goal / np.linalg.norm(goal)
    want = SO3(wxyz=gn) @ SO3(wxyz=qn).inverse()
    assert _same_rotation(g.quat_exp(got), want.wxyz)  # (mink's own log fails at half turns)
    assert abs(g.quat_angle(qn, gn) - np.linalg.norm(got)) < 1e-7


@fast
@given(ANGLE)
def test_quat_from_yaw_is_mujocos_axis_angle_with_positive_zeros(a):
    ref = np.empty(4)
    mujoco.mju_axisAngle2Quat(ref, np.array([0.0, 0.0, 1.0]), a)
    q = g.quat_from_yaw(a)
    assert np.array_equal(q, ref)
    assert math.copysign(1.0, q[1]) == math.copysign(1.0, q[2]) == 1.0


@fast
@given(UNIT)
def test_matrix_conversions_are_mujocos_and_minks(q):
    R = g.quat_to_mat(q)
    assert np.array_equal(R, SO3(wxyz=q).as_matrix())
    back = g.mat_to_quat(R)
    assert _same_rotation(back, q)
    assert np.array_equal(g.mat_to_quat(R.ravel()), back)
    np.testing.assert_allclose(g.quat_from_axis_angle(np.array([0.0, 0.6, 0.8]), 0.4),
                               SO3.exp(0.4 * np.array([0.0, 0.6, 0.8])).wxyz, atol=ULP)


# ------------------------------------------------------------------------------------- SE(3)


@fast
@given(VEC3, QUAT)
def test_pose_from_pos_quat_is_minks_se3(p, q):
    T = g.pose_from_pos_quat(p, q)
    qn = q / np.linalg.norm(q)
    np.testing.assert_allclose(T, SE3(np.concatenate([qn, p])).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(g.inverse_pose(T) @ T, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(g.pose_from_estimate(p, qn), T, atol=1e-14)
    pos, quat = g.pose_to_pos_quat(T)
    assert np.array_equal(pos, p) and quat[0] >= 0
    assert _same_rotation(quat, qn)
    ref = np.empty(4)
    mujoco.mju_mat2Quat(ref, T[:3, :3].ravel())
    assert _same_rotation(quat, ref)


def test_pose_inputs_that_cannot_be_a_pose_are_refused():
    with pytest.raises(InvalidState, match="zero"):
        g.pose_from_pos_quat(np.zeros(3), np.zeros(4))
    with pytest.raises(InvalidState, match="shape"):
        g.pose_from_pos_quat(np.zeros(2), np.array([1.0, 0.0, 0.0, 0.0]))
    assert np.isnan(g.pose_from_estimate(np.full(3, np.nan), np.full(4, np.nan))).all(
        where=np.r_[np.ones((3, 4), bool), [[False] * 4]])


@fast
@given(PLANAR)
def test_planar_pose_undoes_pose_from_planar(p):
    back = g.planar_pose(g.pose_from_planar(p, 0.3))
    np.testing.assert_allclose(back[:2], p[:2], atol=1e-15)
    assert _mod_2pi_close(back[2], p[2], 1e-12)


@fast
@given(PLANAR, VEC3, st.floats(0.0, 0.5))
def test_advance_by_planar_twist_is_the_se3_exponential(p, twist, h):
    # below 1e-5 rad^2 mink's SE3.exp takes V = R, first-order only (off by 1e-7 m here)
    assume((twist[2] * h) ** 2 > 1e-5 or twist[2] * h == 0.0)
    T = g.pose_from_planar(p, 0.4)
    want = T @ SE3.exp(h * np.array([twist[0], twist[1], 0.0, 0.0, 0.0, twist[2]])).as_matrix()
    np.testing.assert_allclose(g.advance_by_planar_twist(T, twist, h), want, atol=1e-9)


@fast
@given(VEC3, UNIT, VEC3, VEC3, st.floats(0.0, 0.3))
def test_se3_integrate_is_minks_exponential(p, q, v, w, tau):
    theta2 = float(tau * tau * (w @ w))
    assume(theta2 > 1e-5 or theta2 == 0.0)  # mink's first-order branch, as above
    pos, quat = g.se3_integrate(p, q, v, w, tau)
    want = SE3(np.concatenate([q, p])) @ SE3.exp(tau * np.concatenate([v, w]))
    np.testing.assert_allclose(pos, want.translation(), atol=1e-9)
    assert _same_rotation(quat, want.rotation().wxyz, 1e-9)
