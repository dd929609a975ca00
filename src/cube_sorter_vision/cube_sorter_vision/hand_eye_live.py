"""The robot side of ``calibrate_hand_eye --live``: poses, their order, the moves between them,
and which face of the held cube an image shows. Pure: numpy and cv2, no rclpy.

The held cube is a scene cube: the same marker on all six faces (spec "Scene files"), so one
image may show two or three of its faces, each with its own T_flange_marker. The samples are
made consistent by calibrating ONE face: the face along the TCP's +y axis (the fingers close
along TCP x, so the faces at +-y are free, as in ``--sim``). The poses are planned to turn that
face to the camera (``plan_poses`` with the nominal ``T_flange_marker`` of that face), and in
every image the detection kept is the one whose normal and centre, seen through the guessed
camera pose, match that face's (``select_face``); where none or more than one match, the
image is skipped.

Moves (``plan_safe_move``): straight joint-space lines, time-optimal rest to rest
(``trajectory.rest_to_rest``), checked by forward kinematics at steps of at most
``CHECK_STEP_RAD`` of any joint: the arm's joint frames 2..6 and a hull of the gripper and
the held cube (``GRIPPER_HULL_TCP_M``) must stay ``min_height_m`` above the table (z = 0).
A line that dips lower is replaced by two through a lifted waypoint (the tool pointing down
above the pick, ``hub_q``); when that dips too the pose is dropped. Not checked: the arm's
links against each other or the held cube, and anything standing on the table (keep the
calibration region, x 0.30..0.58 m, |y| <= 0.25 m, clear above ``min_height_m``).

Units: metres, radians, base_link; ``T_a_b`` is frame b in frame a (4x4).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from cube_sorter_robot.kinematics import CrsKinematics
from cube_sorter_robot.trajectory import JointLimits, minimum_time_s

from . import hand_eye_calibration as he

#: Joint ranges [deg] of the calibration poses, intersected with the arm's limits: the waist
#: in front of the robot and the elbow on one side (q3 <= 0, as at home), so that consecutive
#: poses share the arm's IK branch and a joint-space line between them keeps its shape (no
#: swing of the forearm through the table). Both wrist flips are allowed: the tour takes the
#: quicker one.
CALIBRATION_BRANCH_DEG = ((-90.0, 90.0), (-90.0, 90.0), (-180.0, 0.0), (-360.0, 360.0),
                          (-180.0, 180.0), (-360.0, 360.0))
#: Where the held cube's marker centre may be put: x, y, z ranges [m] in base_link (the
#: region in front of the robot the cage camera sees; 0.15 m and more above the table).
CALIBRATION_REGION_M = ((0.30, 0.58), (-0.25, 0.25), (0.15, 0.40))
#: The largest joint step [rad] between two configurations checked along a move.
CHECK_STEP_RAD = 0.02
#: Points of a hull around the gripper and a held cube, in the TCP frame [m] (TCP z along
#: the tool, the fingers close along x): the palm (130 x 50 mm, from the flange at z -0.12 to
#: the finger roots at -0.06), the fingers (14 mm thick beyond the pads, 22 mm wide, their
#: tips 12.5 mm past the TCP) and a cube of up to 50 mm centred near the TCP.
GRIPPER_HULL_TCP_M = np.array([(sx * x, sy * y, z)
                               for x, y, zs in ((0.065, 0.025, (-0.12, -0.06)), (0.045, 0.03, (-0.06, 0.03)))
                               for z in zs for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)])


class LivePlanError(ValueError):
    """No usable plan: too few poses, no safe move; the message says what to change."""


def calibration_kinematics(kinematics: CrsKinematics | None = None) -> CrsKinematics:
    """A CrsKinematics with the same tool and DH whose limits keep ``CALIBRATION_BRANCH_DEG``."""
    base = CrsKinematics() if kinematics is None else kinematics
    lo = np.maximum(base.q_min, np.radians([r[0] for r in CALIBRATION_BRANCH_DEG]))
    hi = np.minimum(base.q_max, np.radians([r[1] for r in CALIBRATION_BRANCH_DEG]))
    return CrsKinematics(tool=base.tool, dh=base.dh, q_min_rad=lo, q_max_rad=hi,
                         q_default_seed_rad=np.clip(base.q_default_seed, lo, hi))


# =========================================================================== pose order
@dataclass(frozen=True)
class OrderedPose:
    """A planned pose with the joint solution chosen for the tour: ``q_rad`` (6,), the pose
    it came from (``he.PlannedPose``) and its place in ``plan_poses``' output."""

    q_rad: np.ndarray
    planned: he.PlannedPose
    planned_index: int


def order_poses(kinematics: CrsKinematics, poses: Sequence[he.PlannedPose], q_start: np.ndarray,
                limits: JointLimits) -> list[OrderedPose]:
    """The poses in a short tour from ``q_start``: greedily the pose whose nearest IK
    solution (within ``kinematics``' limits) is quickest to reach from the previous one
    (``trajectory.minimum_time_s``). A pose without solution is left out."""
    left = list(range(len(poses)))
    q = np.asarray(q_start, float)
    tour: list[OrderedPose] = []
    while left:
        best = None
        for i in left:
            for sol in kinematics.ik(poses[i].T_base_flange, q)[:4]:
                t = minimum_time_s(q, sol, limits)
                if best is None or t < best[0]:
                    best = (t, i, sol)
        if best is None:
            break
        _, i, sol = best
        tour.append(OrderedPose(np.asarray(sol, float), poses[i], i))
        left.remove(i)
        q = sol
    return tour


# =========================================================================== moves
def lowest_point(kinematics: CrsKinematics, q_rad: np.ndarray) -> tuple[float, str]:
    """(z [m], what) of the lowest of the joint frames 2..6 and the gripper hull at ``q_rad``."""
    frames = kinematics.fk_all(q_rad)
    T_tcp = frames[6] @ kinematics.tool.T_flange_tcp
    hull = T_tcp[:3, :3] @ GRIPPER_HULL_TCP_M.T + T_tcp[:3, 3:4]
    z_joints = frames[2:, 2, 3]
    j = int(np.argmin(z_joints))
    if float(np.min(hull[2])) < float(z_joints[j]):
        return float(np.min(hull[2])), "the gripper or the held cube"
    return float(z_joints[j]), f"the frame of joint {j + 2}"


def move_clearance(kinematics: CrsKinematics, q_from: np.ndarray, q_to: np.ndarray) -> tuple[float, str]:
    """The lowest point (z [m], what) along the straight joint-space line q_from -> q_to."""
    q0, q1 = np.asarray(q_from, float), np.asarray(q_to, float)
    n = max(2, int(math.ceil(float(np.max(np.abs(q1 - q0))) / CHECK_STEP_RAD)) + 1)
    lowest = (math.inf, "")
    for s in np.linspace(0.0, 1.0, n):
        z, what = lowest_point(kinematics, q0 + s * (q1 - q0))
        if z < lowest[0]:
            lowest = (z, what)
    return lowest


def plan_safe_move(kinematics: CrsKinematics, q_from: np.ndarray, q_to: np.ndarray, hub_q: np.ndarray,
                   min_height_m: float) -> list[np.ndarray]:
    """Waypoints after ``q_from`` (``[q_to]`` or ``[hub_q, q_to]``) whose straight joint lines
    keep everything checked ``min_height_m`` above the table (module docstring).

    Raises:
        LivePlanError: neither the direct line nor the one through ``hub_q`` is clear.
    """
    z, what = move_clearance(kinematics, q_from, q_to)
    if z >= min_height_m:
        return [np.asarray(q_to, float)]
    z1, what1 = move_clearance(kinematics, q_from, hub_q)
    z2, what2 = move_clearance(kinematics, hub_q, q_to)
    if min(z1, z2) >= min_height_m:
        return [np.asarray(hub_q, float), np.asarray(q_to, float)]
    low, where = (z1, what1) if z1 < z2 else (z2, what2)
    raise LivePlanError(f"no safe move: {what} would come down to z = {min(z, low):.3f} m directly "
                        f"and {low:.3f} m ({where}) through the lifted waypoint "
                        f"(at least {min_height_m:.3f} m wanted)")


# =========================================================================== which face
@dataclass(frozen=True)
class FaceMatch:
    """One detected marker compared with the face expected: the angle [deg] between its
    normal and the expected normal, and the distance [m] between its centre and the
    expected centre, both through the guessed camera pose."""

    index: int
    normal_deg: float
    distance_m: float


def select_face(T_camera_marker_list: Sequence[np.ndarray], T_base_camera_guess: np.ndarray,
                T_base_marker_expected: np.ndarray, max_normal_deg: float = 30.0,
                max_distance_m: float = 0.15, min_separation_m: float = 0.05
                ) -> tuple[int | None, str, list[FaceMatch]]:
    """Which detection (if any) is the calibrated face.

    Args:
        T_camera_marker_list: the poses of every detection of the marker id in one image.
        T_base_camera_guess: the camera pose to compare through (the hand-eye guess).
        T_base_marker_expected: where the face should be (FK of the measured joints times the
            nominal T_flange_marker).
        max_normal_deg: the largest angle between a detection's normal and the expected one.
            Adjacent faces of a cube are 90 deg apart, so a guess good to 30 deg suffices.
        max_distance_m: the largest distance between a detection's centre and the expected
            one: the guess's position error plus about 1 m times its angle error, plus the
            cube's offset in the grip (0.15 m: a guess to 5 deg and 5 cm).
        min_separation_m: of several detections with the right normal (another cube of the
            same id, lying on the table with its top face turned like the calibrated face),
            the nearest is kept when the next is this much farther.

    Returns:
        ``(index, "", matches)`` for the calibrated face, else ``(None, why, matches)``: no
        detection matches, or two match about as well (ambiguous; the sample is skipped).
    """
    Y = np.asarray(T_base_camera_guess, float)
    expected = np.asarray(T_base_marker_expected, float)
    matches = []
    for i, T in enumerate(T_camera_marker_list):
        T_base_marker = Y @ np.asarray(T, float)
        cos = float(np.clip(T_base_marker[:3, 2] @ expected[:3, 2], -1.0, 1.0))
        matches.append(FaceMatch(i, math.degrees(math.acos(cos)),
                                 float(np.linalg.norm(T_base_marker[:3, 3] - expected[:3, 3]))))
    good = sorted((m for m in matches if m.normal_deg <= max_normal_deg and m.distance_m <= max_distance_m),
                  key=lambda m: m.distance_m)
    seen = ", ".join(f"{m.normal_deg:.0f} deg / {m.distance_m * 1000:.0f} mm" for m in matches)
    if not good:
        return None, (f"no detection matches the calibrated face (normal within {max_normal_deg:g} deg and "
                      f"centre within {max_distance_m * 1000:.0f} mm of the expected; seen: {seen or 'none'})"), matches
    if len(good) > 1 and good[1].distance_m - good[0].distance_m < min_separation_m:
        return None, f"{len(good)} detections match the calibrated face ({seen}): ambiguous", matches
    return good[0].index, "", matches


# =========================================================================== the cube to pick
@dataclass(frozen=True)
class CubeTop:
    """The top marker of a cube on the table, seen through the guessed camera pose."""

    marker_id: int
    yaw_rad: float
    T_base_marker: np.ndarray
    distance_xy_m: float


def find_cube_top(detections: Sequence[tuple[int, np.ndarray]], T_base_camera_guess: np.ndarray,
                  xy_m: tuple[float, float], max_distance_m: float = 0.08, max_tilt_deg: float = 20.0,
                  marker_id: int | None = None) -> CubeTop:
    """The top face of the cube at ``xy_m``: of the detections ``(marker_id, T_camera_marker)``
    whose normal points up (within ``max_tilt_deg``), the one nearest ``xy_m`` in the table
    plane, within ``max_distance_m`` (room for a rough guess: 2 deg is 4.5 cm on the table);
    ``marker_id`` limits the ids considered.

    Raises:
        LivePlanError: no such marker (the message lists what was seen).
    """
    Y = np.asarray(T_base_camera_guess, float)
    best = None
    seen = []
    for mid, T in detections:
        T_base_marker = Y @ np.asarray(T, float)
        p = T_base_marker[:3, 3]
        tilt = math.degrees(math.acos(float(np.clip(T_base_marker[2, 2], -1.0, 1.0))))
        d = math.hypot(p[0] - xy_m[0], p[1] - xy_m[1])
        seen.append(f"id {mid} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) tilted {tilt:.0f} deg")
        if tilt > max_tilt_deg or d > max_distance_m or (marker_id is not None and mid != marker_id):
            continue
        if best is None or d < best.distance_xy_m:
            yaw = math.atan2(T_base_marker[1, 0], T_base_marker[0, 0])
            best = CubeTop(int(mid), yaw, T_base_marker, d)
    if best is None:
        which = "cube marker" if marker_id is None else f"marker {marker_id}"
        raise LivePlanError(f"no {which} facing up within {max_distance_m * 1000:.0f} mm of "
                            f"({xy_m[0]:.3f}, {xy_m[1]:.3f}) m; seen: {'; '.join(seen) or 'no marker'} "
                            "(check --pick X Y, or give --pick-yaw and --marker-id)")
    return best


#: --pick-free: a cube's centre this far from the base axis [m] (inside the tool-down reach,
#: spec.md); candidates with more room around them first.
FREE_CUBE_REACH_M = (0.36, 0.56)


@dataclass(frozen=True)
class SeenTops:
    """The cubes of one photo, from their top markers seen through the guessed camera pose:
    ``candidates`` (tops of stacks within reach, not box ids, most room around first) and
    ``centres_m`` / ``yaws_rad`` of every cube seen with the column under it (the obstacles)."""

    candidates: tuple[CubeTop, ...]
    centres_m: np.ndarray
    yaws_rad: np.ndarray
    rejected: tuple[str, ...]


def seen_cube_tops(detections: Sequence[tuple[int, np.ndarray]], T_base_camera_guess: np.ndarray,
                   cube_size_m: float, exclude_ids: Sequence[int] = (), max_tilt_deg: float = 20.0,
                   reach_m: tuple[float, float] = FREE_CUBE_REACH_M) -> SeenTops:
    """Cubes to pick without being told where (``--pick-free``), and what stands around them.

    Of the detections ``(marker_id, T_camera_marker)`` the top faces (normal up within
    ``max_tilt_deg``) of ids not in ``exclude_ids`` (the boxes) are cubes; a cube's layer is
    its top's height in cube sizes. A candidate is a cube with no other top within a cube size
    above it, ``reach_m`` from the base axis; ``distance_xy_m`` is its clearance (xy) to the
    nearest other cube. Whether a grasp fits is for the motion planner to say, with
    ``centres_m`` as the obstacles.
    """
    Y = np.asarray(T_base_camera_guess, float)
    tops = []
    for mid, T in detections:
        T_base_marker = Y @ np.asarray(T, float)
        tilt = math.degrees(math.acos(float(np.clip(T_base_marker[2, 2], -1.0, 1.0))))
        if tilt <= max_tilt_deg and int(mid) not in exclude_ids:
            tops.append((int(mid), T_base_marker))
    centres, yaws, candidates, rejected = [], [], [], []
    xy = np.array([T[:2, 3] for _, T in tops]).reshape(-1, 2)
    for k, (mid, T) in enumerate(tops):
        p = T[:3, 3]
        yaw = math.atan2(T[1, 0], T[0, 0])
        layer = max(int(round(p[2] / cube_size_m)) - 1, 0)
        for j in range(layer + 1):                        # the cube and the column under it
            centres.append((p[0], p[1], p[2] - 0.5 * cube_size_m if j == layer else (j + 0.5) * cube_size_m))
            yaws.append(yaw)
        label = f"id {mid} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})"
        gaps = np.hypot(*(xy - p[:2]).T)
        gaps[k] = math.inf
        covered = any(gaps[j] < 0.75 * cube_size_m and tops[j][1][2, 3] > p[2] + 0.5 * cube_size_m
                      for j in range(len(tops)))
        radius = math.hypot(p[0], p[1])
        if covered:
            rejected.append(f"{label}: a cube stands on it")
        elif not reach_m[0] <= radius <= reach_m[1]:
            rejected.append(f"{label}: {radius:.3f} m from the base axis, outside {reach_m[0]}..{reach_m[1]} m")
        else:
            candidates.append(CubeTop(mid, yaw, T, float(gaps.min(initial=math.inf))))
    candidates.sort(key=lambda c: -c.distance_xy_m)
    return SeenTops(tuple(candidates), np.array(centres, float).reshape(-1, 3), np.array(yaws, float),
                    tuple(rejected))


# =========================================================================== checks
def grip_problem(opening_m: float, cube_size_m: float, tolerance_m: float) -> str | None:
    """Why a closed gripper at ``opening_m`` does not hold a cube of ``cube_size_m``, or None."""
    if not math.isfinite(opening_m):
        return "the gripper reports no opening"
    if opening_m < cube_size_m - tolerance_m:
        return (f"the fingers closed to {opening_m * 1000:.1f} mm, less than the {cube_size_m * 1000:.0f} mm "
                "cube: the gripper holds nothing")
    if opening_m > cube_size_m + tolerance_m:
        return (f"the fingers stopped at {opening_m * 1000:.1f} mm, wider than the {cube_size_m * 1000:.0f} mm "
                "cube: something else is between them, or the cube is held across a corner")
    return None


def drift(T_list: Sequence[np.ndarray]) -> tuple[float, float]:
    """The largest deviation (translation [m], rotation [deg]) of the transforms from the first."""
    if not T_list:
        return 0.0, 0.0
    first = np.asarray(T_list[0], float)
    errors = [he.pose_error(T, first) for T in T_list]
    return max(e[0] for e in errors), max(e[1] for e in errors)
