"""Geometry for every module: angles, planar poses, rotations, quaternions and 4x4 poses.

Conventions:

- angles are [rad]; :func:`wrap_angle` maps them into [-pi, pi), the package's one convention;
- quaternions are ``(w, x, y, z)``, MuJoCo's order, shape (4,) (or (..., 4) where a function
  says it is vectorised), unit unless said otherwise;
- rotation matrices are shape (3, 3), or MuJoCo's row-major ``xmat``, shape (9,), where said;
- a pose ``T_AB`` is a 4x4 homogeneous float64 matrix (frame B in frame A, ``W`` the world);
- a planar pose is ``(x, y, yaw)`` [m, m, rad] in the world, shape (3,); a planar twist is
  ``(vx, vy, yaw_rate)`` [m/s, m/s, rad/s] in a body's heading frame.

:func:`quat_to_mat`, :func:`mat_to_quat` and :func:`quat_from_axis_angle` call
``mujoco.mju_*``. The rest is written out on floats or numpy arrays, for three reasons: the env
step runs at hundreds of Hz and a ``mju_`` call on a 4-vector costs more than the dozen
multiplies it does; the recorded episode fingerprints (``tests/data/episode_hashes.json``)
depend on the written-out quaternion product, which rounds differently from ``mju_mulQuat`` in
most of its last bits (3 products in 4 on random input); and ``mink.lie`` (``SO3``, ``SE3``)
takes about 0.4 s to import and rounds differently again.
``tests/test_geometry.py`` holds every written-out function equal to its ``mujoco`` or
``mink.lie`` reference: bit for bit where they agree, to a few ulp where they do not.

MuJoCo is imported by the functions that call it, not with this module: the pure-maths modules
that import this one (the scene configs, formation) stay free of MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from coopmanip.errors import InvalidState

#: a planar pose or twist: three numbers
Pose2 = Sequence[float] | np.ndarray

_TWO_PI = 2.0 * math.pi


# ------------------------------------------------------------------------------------------
# angles


def wrap_angle(a):
    """``a`` wrapped into [-pi, pi) [rad]: a float, or an array elementwise.

    The package's one angle-wrap convention. In floats the sums round: the result differs from
    ``a`` by a multiple of 2 pi to about 1e-15 rad (even for an ``a`` already in range), and an
    ``a`` less than an ulp below an odd multiple of -pi gives +pi, so the range is [-pi, pi].
    """
    return (a + math.pi) % _TWO_PI - math.pi


def wrap_angle_atan2(a: float) -> float:
    """``a`` wrapped into (-pi, pi] [rad] as ``atan2(sin a, cos a)``.

    Not a second convention for new code: it agrees with :func:`wrap_angle` to a few ulp
    except that it maps -pi to pi. It is the wrap of the coupling module's planar products
    (there as a private copy): the recorded episode fingerprints
    (``tests/data/episode_hashes.json``) depend on its rounding, and :func:`wrap_angle` there
    changes the ``ideal`` fingerprints.
    """
    return math.atan2(math.sin(a), math.cos(a))


# ------------------------------------------------------------------------------------------
# yaw


def yaw_of_quat(q) -> float:
    """Yaw [rad] in [-pi, pi] of the rotation ``q``, a quaternion ``(w, x, y, z)`` of 4 numbers:
    the heading of the body x axis projected on the floor (``atan2(R[1, 0], R[0, 0])`` of its
    matrix, in the quaternion's terms)."""
    w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_of_mat(m: np.ndarray) -> float:
    """Yaw [rad] in [-pi, pi] of a rotation matrix, shape (3, 3), a 4x4 pose, or MuJoCo's
    row-major ``xmat``, shape (9,): ``atan2(R[1, 0], R[0, 0])``, the heading of the body x
    axis projected on the floor."""
    if m.ndim == 1:
        return math.atan2(float(m[3]), float(m[0]))
    return math.atan2(m[1, 0], m[0, 0])


# ------------------------------------------------------------------------------------------
# SE(2): planar poses (x, y, yaw)


def se2_compose(a: Pose2, b: Pose2, *, wrap: Callable[[float], float] = wrap_angle
                ) -> np.ndarray:
    """The planar pose ``a ∘ b`` (``b`` expressed in ``a``'s frame), shape (3,), its yaw
    wrapped by ``wrap``."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap(a[2] + b[2])])


def se2_relative(a, b, *, wrap: Callable[[float], float] = wrap_angle) -> np.ndarray:
    """The planar pose of ``b`` in ``a``'s frame, ``a⁻¹ ∘ b``, its yaw wrapped by ``wrap``.

    Args:
        a, b: planar poses, shape (3,), or rows of them, shape (k, 3) (then elementwise with
            numpy, and ``wrap`` must take arrays: :func:`wrap_angle` does).

    Returns:
        shape (3,), or (k, 3).
    """
    if getattr(a, "ndim", 1) == 2:
        c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
        dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
        return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap(b[:, 2] - a[:, 2])], axis=1)
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap(b[2] - a[2])])


# ------------------------------------------------------------------------------------------
# rotation matrices


def rot_x(a: float) -> np.ndarray:
    """The rotation by ``a`` [rad] about x, shape (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """The rotation by ``a`` [rad] about y, shape (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """The rotation by ``a`` [rad] about z, shape (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skew(w: np.ndarray) -> np.ndarray:
    """The cross-product matrix of ``w``, shape (3,) -> (3, 3): ``skew(w) @ v == cross(w, v)``
    (``mink.lie.skew``, without importing mink)."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def rotation_angle(r: np.ndarray) -> float:
    """The angle [rad] in [0, pi] of the rotation matrix ``r``, shape (3, 3), from its trace."""
    return math.acos(max(-1.0, min(1.0, (np.trace(r) - 1.0) / 2.0)))


# ------------------------------------------------------------------------------------------
# quaternions (w, x, y, z)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The Hamilton product ``a ⊗ b`` (rotate by ``b``, then by ``a``), vectorised over leading
    axes: shapes (..., 4) broadcast. ``mujoco.mju_mulQuat``'s product, to a few ulp."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


#: quat_right_matrix's layout: M(d)[r, c] = _RMUL_SIGN[r, c] * d[_RMUL_IDX[r, c]]
_RMUL_IDX = np.array([[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]])
_RMUL_SIGN = np.array([[1.0, -1.0, -1.0, -1.0], [1.0, 1.0, 1.0, -1.0], [1.0, -1.0, 1.0, 1.0],
                       [1.0, 1.0, -1.0, 1.0]])


def quat_right_matrix(d: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """The matrix ``M(d)`` with ``q ⊗ d == M(d) @ q`` for every quaternion ``q``, vectorised:
    shape (..., 4) -> (..., 4, 4). Exact (each entry copies or negates one of ``d``'s), so that
    many products by the same ``d`` are one matrix product.

    Args:
        out: where to write it, shape (..., 4, 4) (``None``: a new array).
    """
    idx = d[..., _RMUL_IDX]
    if out is None:
        return np.multiply(idx, _RMUL_SIGN)
    return np.multiply(idx, _RMUL_SIGN, out=out)


def quat_conj(q: np.ndarray) -> np.ndarray:
    """The conjugate ``(w, -x, -y, -z)``, the inverse of a unit quaternion; vectorised, shape
    (..., 4) (``mujoco.mju_negQuat``)."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_exp(rotvec: np.ndarray) -> np.ndarray:
    """The unit quaternion of a rotation vector (axis times angle [rad]), vectorised: shape
    (..., 3) -> (..., 4) (``mink.lie.SO3.exp``, to a few ulp)."""
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(a/2)/a -> 1/2 as a -> 0
    k = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([np.cos(half), k * rotvec], axis=-1)


def quat_log(q: np.ndarray) -> np.ndarray:
    """The rotation vector [rad] of a unit quaternion, angle in [0, pi] (the shorter way round:
    ``q`` and ``-q`` give the same), vectorised: shape (..., 4) -> (..., 3)
    (``mink.lie.SO3.log``, to a few ulp)."""
    q = np.where(q[..., :1] < 0.0, -q, q)  # shortest rotation
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return k * v


def rotation_error(q: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The world-frame rotation vector that takes orientation ``q`` to ``goal``:
    ``quat_log(goal ⊗ q⁻¹)`` of the normalised quaternions, shape (4,) each.

    Returns:
        shape (3,) [rad]: axis times angle, angle in [0, pi].
    """
    qn = q / max(float(np.linalg.norm(q)), 1e-12)
    gn = goal / max(float(np.linalg.norm(goal)), 1e-12)
    return quat_log(quat_mul(gn, quat_conj(qn)))


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """The angle [rad] in [0, pi] of the rotation between unit quaternions ``a`` and ``b``,
    shape (4,) each (``q`` and ``-q`` are one rotation)."""
    d = abs(float(np.dot(a, b)))
    return 2.0 * math.acos(min(1.0, d))


def quat_from_yaw(yaw: float) -> np.ndarray:
    """The quaternion of a rotation by ``yaw`` [rad] about z, shape (4,) (exactly
    ``mujoco.mju_axisAngle2Quat`` about ``(0, 0, 1)``, with +0.0 for its x and y)."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def quat_from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """The quaternion of a rotation by ``angle`` [rad] about the unit vector ``axis``, shape
    (3,) -> (4,) (``mujoco.mju_axisAngle2Quat``)."""
    import mujoco

    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, np.ascontiguousarray(axis, dtype=float), float(angle))
    return q


def quat_rows(qw: float, qx: float, qy: float, qz: float) -> tuple[float, ...]:
    """The rotation matrix of the unit quaternion ``(qw, qx, qy, qz)``, row-major, as nine
    Python floats (where a numpy call costs more than the arithmetic: the gait's and the
    trunk estimator's updates)."""
    return (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz),
            2.0 * (qx * qz + qw * qy), 2.0 * (qx * qy + qw * qz),
            1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
            2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx),
            1.0 - 2.0 * (qx * qx + qy * qy))


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion, shape (4,) -> (3, 3) (``mujoco.mju_quat2Mat``)."""
    import mujoco

    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.ascontiguousarray(q, dtype=float))
    return out.reshape(3, 3)


def mat_to_quat(r: np.ndarray) -> np.ndarray:
    """The unit quaternion of a rotation matrix, shape (3, 3) or row-major (9,) -> (4,)
    (``mujoco.mju_mat2Quat``)."""
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=float).ravel())
    return q


# ------------------------------------------------------------------------------------------
# SE(3): 4x4 poses

_I4 = np.eye(4)
_I4.setflags(write=False)


def make_pose(rotation: np.ndarray | None = None, translation: np.ndarray | None = None
              ) -> np.ndarray:
    """A 4x4 pose from a rotation matrix, shape (3, 3), and a translation, shape (3,) [m]."""
    T = _I4.copy()
    if rotation is not None:
        T[:3, :3] = rotation
    if translation is not None:
        T[:3, 3] = translation
    return T


def inverse_pose(T: np.ndarray) -> np.ndarray:
    """The inverse of a rigid transform, shape (4, 4)."""
    Rt = T[:3, :3].T
    out = _I4.copy()
    out[:3, :3] = Rt
    out[:3, 3] = -Rt @ T[:3, 3]
    return out


def pose_of_unit_quat(p: Sequence[float], w: float, x: float, y: float, z: float
                      ) -> np.ndarray:
    """The 4x4 pose of position ``p`` (3 floats [m]) and the unit quaternion ``w, x, y, z``,
    unchecked (NaN in, NaN out); :func:`pose_from_pos_quat` checks and normalises first."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y), p[0]],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x), p[1]],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y), p[2]],
        [0.0, 0.0, 0.0, 1.0],
    ])


def pose_from_pos_quat(pos: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """A 4x4 pose from a position, shape (3,) [m], and a quaternion ``wxyz``, shape (4,).

    The quaternion is normalised; a zero or non-finite one raises :class:`InvalidState`.
    """
    p = np.asarray(pos, dtype=float)
    q = np.asarray(quat_wxyz, dtype=float)
    if p.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(p))
                                                 and np.all(np.isfinite(q))):
        raise InvalidState(
            f"pos must be finite with shape (3,) and quat_wxyz finite with shape (4,), got "
            f"shapes {p.shape} and {q.shape}"
        )
    nq = float(np.linalg.norm(q))
    if nq < 1e-12:
        raise InvalidState("quat_wxyz is zero; a rotation needs a non-zero quaternion")
    w, x, y, z = (q / nq).tolist()
    return pose_of_unit_quat(p.tolist(), w, x, y, z)


def pose_from_estimate(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """A 4x4 pose from a position, shape (3,) [m], and a quaternion, shape (4,), without
    :func:`pose_from_pos_quat`'s checks (a lost estimate is NaN, and gives NaN); a quaternion
    that is not unit to 1e-14 is normalised first."""
    w, x, y, z = quat.tolist()
    n = w * w + x * x + y * y + z * z
    if abs(n - 1.0) > 1e-14:
        s = 1.0 / math.sqrt(n)
        w, x, y, z = w * s, x * s, y * s, z * s
    return pose_of_unit_quat(pos.tolist(), w, x, y, z)


def pose_to_pos_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position, shape (3,) [m], and unit quaternion ``wxyz`` with w >= 0, shape (4,), of a 4x4
    pose (Shepperd's method; ``mujoco.mju_mat2Quat`` up to sign, to a few ulp)."""
    R = np.asarray(T, dtype=float)[:3, :3]
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    # Shepperd's method: divide by the largest of the four candidates for stability
    if tr > max(R[0, 0], R[1, 1], R[2, 2]):
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    qa = np.array(q)
    qa /= np.linalg.norm(qa)
    if qa[0] < 0:
        qa = -qa
    return np.array(T, dtype=float)[:3, 3].copy(), qa


def planar_pose(T: np.ndarray) -> np.ndarray:
    """The ground-frame pose ``(x, y, yaw)`` of a 4x4 pose, shape (3,) [m, m, rad]: yaw is the
    heading of the body x axis projected on the floor."""
    return np.array([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])])


def pose_from_planar(g: Pose2, z: float = 0.0) -> np.ndarray:
    """The 4x4 pose of a planar pose ``(x, y, yaw)`` [m, m, rad] at height ``z`` [m]."""
    return make_pose(rot_z(float(g[2])), np.array([g[0], g[1], z]))


def advance_by_planar_twist(T: np.ndarray, twist: Pose2, h: float) -> np.ndarray:
    """The 4x4 pose ``T`` moved for ``h`` [s] by a planar body twist ``(vx, vy, yaw_rate)``
    [m/s, m/s, rad/s] in its heading frame, exactly (the SE(2) exponential); roll and pitch
    are carried along. Returns a new array, shape (4, 4)."""
    vx, vy, w = (float(v) for v in twist)
    yaw = math.atan2(T[1, 0], T[0, 0])
    th = w * h
    if abs(th) < 1e-9:
        dx, dy = vx * h, vy * h
    else:
        s, c = math.sin(th), math.cos(th)
        dx = (vx * s - vy * (1 - c)) / w
        dy = (vx * (1 - c) + vy * s) / w
    cy, sy = math.cos(yaw), math.sin(yaw)
    out = T.copy()
    out[0, 3] += cy * dx - sy * dy
    out[1, 3] += sy * dx + cy * dy
    out[:3, :3] = rot_z(th) @ T[:3, :3]
    return out


def se3_integrate(pos: np.ndarray, quat: np.ndarray, v_body: np.ndarray, w_body: np.ndarray,
                  tau: float) -> tuple[np.ndarray, np.ndarray]:
    """The pose ``(pos, quat)`` moved by a constant body twist for ``tau`` [s]: ``T exp(tau
    xi)``, the exact SE(3) exponential (``mink.lie.SE3.exp``, to a few ulp).

    Args:
        pos: position, shape (3,) [m]; quat: unit quaternion, shape (4,).
        v_body: linear velocity in the body frame, shape (3,) [m/s].
        w_body: angular velocity in the body frame, shape (3,) [rad/s].

    Returns:
        the new position, shape (3,), and unit quaternion, shape (4,).
    """
    phi = w_body * tau
    theta = float(np.linalg.norm(phi))
    rho = v_body * tau
    if theta < 1e-9:
        trans = rho + 0.5 * np.cross(phi, rho)
    else:
        a = (1.0 - math.cos(theta)) / theta**2
        b = (theta - math.sin(theta)) / theta**3
        h = skew(phi)
        trans = rho + a * (h @ rho) + b * (h @ (h @ rho))
    new_pos = pos + quat_to_mat(quat) @ trans
    new_quat = quat_mul(quat, quat_exp(phi))
    return new_pos, new_quat / np.linalg.norm(new_quat)


__all__ = [
    "Pose2",
    "advance_by_planar_twist",
    "inverse_pose",
    "make_pose",
    "mat_to_quat",
    "planar_pose",
    "pose_from_estimate",
    "pose_from_planar",
    "pose_from_pos_quat",
    "pose_of_unit_quat",
    "pose_to_pos_quat",
    "quat_angle",
    "quat_conj",
    "quat_exp",
    "quat_from_axis_angle",
    "quat_from_yaw",
    "quat_log",
    "quat_mul",
    "quat_right_matrix",
    "quat_to_mat",
    "rot_x",
    "rot_y",
    "rot_z",
    "rotation_angle",
    "rotation_error",
    "se2_compose",
    "se2_relative",
    "se3_integrate",
    "skew",
    "wrap_angle",
    "wrap_angle_atan2",
    "yaw_of_mat",
    "yaw_of_quat",
]
