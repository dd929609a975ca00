"""Rotations and rigid transforms, the one place for them (numpy only, no ROS).

Conventions (REP 103): right-handed, radians, metres. A transform ``T_a_b`` is a 4x4
homogeneous matrix that maps coordinates in frame ``b`` to frame ``a`` (the pose of ``b`` in
``a``); ``T_a_c = T_a_b @ T_b_c``. Quaternions are unit, ordered (w, x, y, z), with w >= 0 when
returned here. A *yaw* is the rotation about base z of a frame's x axis.
"""
from __future__ import annotations

import math

import numpy as np


def rot_x(angle_rad: float) -> np.ndarray:
    """Rotation about +x by ``angle_rad``, shape (3, 3)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array(((1.0, 0.0, 0.0), (0.0, c, -s), (0.0, s, c)))


def rot_y(angle_rad: float) -> np.ndarray:
    """Rotation about +y by ``angle_rad``, shape (3, 3)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array(((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c)))


def rot_z(angle_rad: float) -> np.ndarray:
    """Rotation about +z by ``angle_rad``, shape (3, 3)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))


def rotation_about(axis, angle_rad: float) -> np.ndarray:
    """Rotation by ``angle_rad`` about ``axis`` (any non-zero 3-vector), shape (3, 3) (Rodrigues)."""
    a = np.asarray(axis, dtype=float).reshape(3)
    x, y, z = a / np.linalg.norm(a)
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    k = np.array(((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0)))
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def rotation_from_vector(rotvec) -> np.ndarray:
    """Rotation of a rotation vector (axis * angle [rad], shape (3,)), shape (3, 3)."""
    v = np.asarray(rotvec, dtype=float).reshape(3)
    angle = float(np.linalg.norm(v))
    return np.eye(3) if angle < 1e-15 else rotation_about(v, angle)


def rotation_log(R) -> np.ndarray:
    """Rotation vector (axis * angle [rad], shape (3,)) of the rotation matrix R."""
    R = np.asarray(R, dtype=float)
    cos_angle = max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0)))
    angle = math.acos(cos_angle)
    if angle < 1e-9:
        return np.zeros(3)
    if angle > math.pi - 1e-6:
        # axis from the largest column of (R + I) / 2 = a a^T
        B = 0.5 * (R + np.eye(3))
        j = int(np.argmax(np.diag(B)))
        axis = B[:, j] / math.sqrt(max(B[j, j], 1e-300))
        return axis / np.linalg.norm(axis) * angle
    vee = np.array((R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]))
    return vee / (2.0 * math.sin(angle)) * angle


def rotation_angle_rad(R) -> float:
    """The angle [rad, 0..pi] of the rotation matrix R."""
    return float(np.linalg.norm(rotation_log(R)))


def make_T(R, t) -> np.ndarray:
    """A 4x4 transform from a rotation (3x3, or a rotation vector of 3) and a translation [m]."""
    R = np.asarray(R, dtype=float)
    if R.size == 3:
        R = rotation_from_vector(R)
    T = np.eye(4)
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = np.asarray(t, dtype=float).ravel()
    return T


def invert_T(T) -> np.ndarray:
    """The inverse of a rigid 4x4 transform (``T_b_a`` of ``T_a_b``)."""
    T = np.asarray(T, dtype=float)
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def quat_wxyz_from_matrix(R) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, dtype=float).reshape(3, 3)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array((0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s))
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array(((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s))
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array(((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s))
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array(((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s))
    q /= np.linalg.norm(q)
    return q if q[0] >= 0.0 else -q


def matrix_from_quat_wxyz(w: float, x: float, y: float, z: float) -> np.ndarray:
    """Rotation matrix of a quaternion (normalised here); ValueError when it is zero or not finite."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError("orientation quaternion is zero or not finite")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def yaw_of_quat_wxyz(w: float, x: float, y: float, z: float) -> float:
    """The yaw [rad] of a rotation's x axis about base z, from its unit quaternion (w, x, y, z).

    For a rotation about z alone this is ``2 atan2(z, w)`` wrapped to (-pi, pi]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_wxyz_of_yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    """The quaternion (w, x, y, z) of a rotation by ``yaw_rad`` about base z."""
    return (math.cos(yaw_rad / 2.0), 0.0, 0.0, math.sin(yaw_rad / 2.0))


def wrap_angle(angle_rad: float) -> float:
    """The angle mapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def wrap_angle_incl_pi(angle_rad: float) -> float:
    """The angle mapped to (-pi, pi] (``wrap_angle`` gives [-pi, pi)): the atan2 of its sine
    and cosine, -pi made pi. The vision package's yaws (detections, verification) use it."""
    wrapped = math.atan2(math.sin(angle_rad), math.cos(angle_rad))
    return math.pi if wrapped == -math.pi else wrapped
