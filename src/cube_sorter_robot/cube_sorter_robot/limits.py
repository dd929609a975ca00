"""Joint limits of the CRS A465 arm (CTU's "CRS97"), as plain data. No ROS.

Joint order is the arm's own, joint 1 (waist) to joint 6 (tool roll), the order of the
``q`` vectors that ``ctu_crs.CRS97`` uses. Every angle is in radians and every rate in
radians per second (per second squared): the names say which.

Position limits
    Taken from ``ctu_crs.CRS97(tty_dev=None)`` (``q_min``, ``q_max``), the controller's
    own encoder bounds converted to radians, so that this module, the kinematics and the
    real arm agree by construction. Joints 4 and 6 span a little more than 2*pi, so one
    flange pose can be reached with two values of those joints.

Velocity and acceleration limits
    From the CRS A465 arm's specification as quoted in the project's issue 3: about
    180 deg/s for joints 1-3 and 172 deg/s for joints 4-6, accelerations 720 deg/s^2 and
    1430 deg/s^2. ASSUMPTION: the A465 user guide itself could not be found here, so the
    split of the two accelerations between the joints is inferred, not read: 720 deg/s^2
    for the three large arm joints (1-3) and 1430 deg/s^2 for the three light wrist joints
    (4-6). That matches the pattern of the sister arm's manual (CRS A255 Robot Arm User
    Guide, UMI-33-255-A, "Default Acceleration Rates": waist/shoulder/elbow 498 deg/s^2,
    wrist joints several times more), where the wrist accelerates faster than the arm.
    Revise these numbers if the A465 guide says otherwise.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import ArrayLike

JOINT_COUNT: Final[int] = 6


def _read_only(values: ArrayLike) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


def _ctu_crs_position_limits_rad() -> tuple[np.ndarray, np.ndarray]:
    # Imported here, not at the top, so that a reader sees where the numbers come from;
    # CRS97(tty_dev=None) opens no serial line.
    from ctu_crs import CRS97

    robot = CRS97(tty_dev=None)
    return np.asarray(robot.q_min, dtype=float), np.asarray(robot.q_max, dtype=float)


_q_min, _q_max = _ctu_crs_position_limits_rad()

#: Lower joint position limits [rad], shape (6,), from ``ctu_crs.CRS97().q_min``.
q_min_rad: Final[np.ndarray] = _read_only(_q_min)
#: Upper joint position limits [rad], shape (6,), from ``ctu_crs.CRS97().q_max``.
q_max_rad: Final[np.ndarray] = _read_only(_q_max)

#: Velocity limits as specified [deg/s], joints 1..6 (see the module docstring).
JOINT_VELOCITY_LIMITS_DEG_S: Final[tuple[float, ...]] = (180.0, 180.0, 180.0, 172.0, 172.0, 172.0)
#: Acceleration limits as specified [deg/s^2], joints 1..6. The split 720 for joints 1-3,
#: 1430 for joints 4-6 is an assumption (see the module docstring).
JOINT_ACCELERATION_LIMITS_DEG_S2: Final[tuple[float, ...]] = (
    720.0, 720.0, 720.0, 1430.0, 1430.0, 1430.0,
)

#: Velocity limits [rad/s], shape (6,), symmetric: |dq_i/dt| <= limit_i.
joint_velocity_limits_rad_s: Final[np.ndarray] = _read_only(
    np.deg2rad(JOINT_VELOCITY_LIMITS_DEG_S)
)
#: Acceleration limits [rad/s^2], shape (6,), symmetric: |d2q_i/dt2| <= limit_i.
joint_acceleration_limits_rad_s2: Final[np.ndarray] = _read_only(
    np.deg2rad(JOINT_ACCELERATION_LIMITS_DEG_S2)
)

#: Largest gripper opening, the distance between the finger pads [m]: the 40 mm cube plus
#: 40 mm of margin. The MuJoCo gripper opens this far, and every backend takes openings in
#: 0 .. this (the crs97 backend maps it to the driver's open value, ADC 1001).
GRIPPER_OPENING_MAX_M: Final[float] = 0.08


def as_joint_vector(q_rad: ArrayLike, name: str = "q_rad") -> np.ndarray:
    """Return ``q_rad`` as a new float array of shape (6,), or raise ``ValueError``.

    Args:
        q_rad: array-like, shape (6,), joint positions [rad] (or any per-joint quantity).
        name: the argument's name, used in the error message.

    Raises:
        ValueError: wrong shape, not numeric, NaN or infinite entries.
    """
    try:
        q = np.array(q_rad, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be 6 numbers, got {q_rad!r}") from error
    if q.shape != (JOINT_COUNT,):
        raise ValueError(f"{name} must have shape ({JOINT_COUNT},), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"{name} must be finite, got {q.tolist()}")
    return q


def within_limits(
    q_rad: ArrayLike,
    tol_rad: float = 0.0,
    q_min: ArrayLike | None = None,
    q_max: ArrayLike | None = None,
) -> bool:
    """Whether every joint of ``q_rad`` lies in ``[q_min - tol_rad, q_max + tol_rad]``.

    Args:
        q_rad: array-like, shape (6,), joint positions [rad].
        tol_rad: non-negative slack [rad] added on both sides of every range.
        q_min, q_max: array-like, shape (6,), limits [rad]; default ``q_min_rad``/``q_max_rad``.

    Raises:
        ValueError: ``q_rad`` is not 6 finite numbers, or ``tol_rad`` is negative or NaN.
    """
    q = as_joint_vector(q_rad, "q_rad")
    if not tol_rad >= 0.0:
        raise ValueError(f"tol_rad must be >= 0, got {tol_rad!r}")
    lower = q_min_rad if q_min is None else as_joint_vector(q_min, "q_min")
    upper = q_max_rad if q_max is None else as_joint_vector(q_max, "q_max")
    return bool(np.all(q >= lower - tol_rad) and np.all(q <= upper + tol_rad))
