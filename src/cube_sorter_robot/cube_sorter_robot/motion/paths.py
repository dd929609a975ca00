"""Cartesian paths and how the arm follows them: the tool orientations tried at the grasp and
the place (pointing down, then tilted), the TCP poses of the straight and the transfer
segments, and the joint path along them, IK solution by IK solution. No ROS.

The rules (configuration choice, tilts, the transfer's cylindrical interpolation) are in the
docstring of ``cube_sorter_robot.motion``. Positions [m] and rotations in ``base_link``,
angles [rad]; a pose is ``T_base_tcp``, shape (4, 4).
"""
from __future__ import annotations

import math

import numpy as np

from cube_sorter_robot.kinematics import CrsKinematics, grasp_pose_down
from cube_sorter_robot.motion.collision import _box_corners, _gripper_parts
from cube_sorter_robot.motion.types import _Failure, _xyz
from cube_sorter_robot.transforms import make_T, rotation_about, rotation_log

#: Largest change of any joint [rad] between consecutive Cartesian waypoints; more means the
#: nearest IK solution lies on another branch (or past a joint limit): the candidate fails.
MAX_JOINT_STEP_RAD = 0.3
#: Tilt search step [rad] (seed V.B), from one step up to ``MotionConfig.max_tilt_rad``.
TILT_STEP_RAD = 0.05
#: Number of horizontal tilt axes tried at the place, evenly spaced in azimuth starting with
#: the tangential direction (tilting towards or away from the base axis first).
PLACE_TILT_AXES = 8


class _PathFailure(Exception):
    """A joint path that breaks off (no IK solution on the way, a jump); ``failure`` says
    where and why."""

    def __init__(self, phase: str, message: str, out_of_reach: bool = False) -> None:
        super().__init__(message)
        self.failure = _Failure(phase, message, out_of_reach=out_of_reach)


class _PosePath:
    """TCP poses along a straight-line segment and, computed once on demand, the IK branches
    of each (shared by every candidate that follows the same poses)."""

    def __init__(self, kinematics: CrsKinematics, poses: list[np.ndarray], phase: str) -> None:
        self.kinematics = kinematics
        self.poses = poses
        self.phase = phase
        self._branches: dict[int, np.ndarray] = {}
        self._all_branches: np.ndarray | None = None
        self._bounds: tuple = ()

    def nearest(self, index: int, q_ref: np.ndarray) -> np.ndarray | None:
        """The IK solution (within limits) of pose ``index`` nearest ``q_ref``, or None: the
        nearest entry of ``kinematics.ik_tcp(pose)``, ties to the lexicographically smaller."""
        if index not in self._branches:
            self._branches[index] = self.kinematics.ik_tcp_branches(self.poses[index])
        return self.kinematics.nearest_solution(self._branches[index], q_ref)

    def all_branches(self) -> np.ndarray:
        """The IK branches of every pose, shape (N, 8, 6), NaN where a pose has fewer
        (``CrsKinematics.ik_tcp_branches_batch``)."""
        if self._all_branches is None:
            self._all_branches = self.kinematics.ik_tcp_branches_batch(np.array(self.poses))
            self._bounds = self.kinematics.shift_bounds(self._all_branches)
        return self._all_branches

    def bounds(self, start: int, stop: int | None = None) -> tuple:
        """``CrsKinematics.shift_bounds`` of the branches of poses ``start:stop``."""
        self.all_branches()
        return tuple(b[start:stop] for b in self._bounds)


def _rot_down(yaw_rad: float) -> np.ndarray:
    """The TCP rotation pointing down with finger yaw ``yaw_rad`` (kinematics.grasp_pose_down)."""
    return grasp_pose_down(0.0, 0.0, 0.0, yaw_rad)[:3, :3]


def tilt_steps(max_tilt_rad: float) -> list[float]:
    """The tilts [rad] tried after pointing down: every ``TILT_STEP_RAD`` up to
    ``max_tilt_rad``, the least first."""
    steps = int(math.floor(max_tilt_rad / TILT_STEP_RAD + 1e-9))
    return [TILT_STEP_RAD * (k + 1) for k in range(steps)]


class _Levels:
    """Orientation levels (``grasp_options``, ``place_options``) built when first used:
    ``build(k)`` gives level k of ``count``; the planner rarely needs more than the first."""

    def __init__(self, count: int, build) -> None:
        self._build = build
        self._levels: list = [None] * count

    def __len__(self) -> int:
        return len(self._levels)

    def __getitem__(self, k: int) -> list[tuple[np.ndarray, str]]:
        if self._levels[k] is None:
            self._levels[k] = self._build(k)
        return self._levels[k]

    def __iter__(self):
        return (self[k] for k in range(len(self)))


def grasp_options(yaw: float, max_tilt_rad: float) -> list[list[tuple[np.ndarray, str]]]:
    """Grasp orientations by tilt level: [[(R_base_tcp, note), ...], ...]; level 0 points
    down (finger yaw ``yaw`` and yaw + pi [rad]); level k tilts by k * TILT_STEP_RAD about
    the finger axis, up to ``max_tilt_rad``."""
    return list(grasp_option_levels(yaw, max_tilt_rad))


def grasp_option_levels(yaw: float, max_tilt_rad: float) -> _Levels:
    """``grasp_options``, each level built when first used."""
    tilts = [0.0] + tilt_steps(max_tilt_rad)

    def build(k: int) -> list[tuple[np.ndarray, str]]:
        if k == 0:
            return [(_rot_down(yaw), ""), (_rot_down(yaw + math.pi), "")]
        tilt = tilts[k]
        level = []
        for finger_yaw in (yaw, yaw + math.pi):
            axis = np.array((math.cos(finger_yaw), math.sin(finger_yaw), 0.0))
            for sign in (1.0, -1.0):
                note = (f"grasp with the tool tilted {tilt:.2f} rad about the finger axis "
                        "(pointing down is out of reach)")
                level.append((rotation_about(axis, sign * tilt) @ _rot_down(finger_yaw), note))
        return level

    return _Levels(len(tilts), build)


def grasp_tilt_level(yaw: float, tilt_rad: float) -> list[tuple[np.ndarray, str]]:
    """One level of grasp orientations tilted ``tilt_rad`` [rad] about the finger axis, either
    way, at finger yaw ``yaw`` and yaw + pi: a grasp that leans the fingers and the palm away
    from an obstacle beside the cube (the pads stay vertical, flat on its faces)."""
    level = []
    for finger_yaw in (yaw, yaw + math.pi):
        axis = np.array((math.cos(finger_yaw), math.sin(finger_yaw), 0.0))
        for sign in (1.0, -1.0):
            note = f"grasp with the tool tilted {tilt_rad:.2f} rad about the finger axis (to clear an obstacle)"
            level.append((rotation_about(axis, sign * tilt_rad) @ _rot_down(finger_yaw), note))
    return level


def place_options(yaw: float, place: np.ndarray,
                  max_tilt_rad: float) -> list[list[tuple[np.ndarray, str]]]:
    """Place orientations by tilt level, as ``grasp_options``; tilts about
    ``PLACE_TILT_AXES`` horizontal axes, the first tangential to the base axis at ``place``."""
    return list(place_option_levels(yaw, place, max_tilt_rad))


def place_option_levels(yaw: float, place: np.ndarray, max_tilt_rad: float) -> _Levels:
    """``place_options``, each level built when first used."""
    tilts = [0.0] + tilt_steps(max_tilt_rad)
    azimuth = math.atan2(place[1], place[0])

    def build(k: int) -> list[tuple[np.ndarray, str]]:
        if k == 0:
            return [(_rot_down(yaw), ""), (_rot_down(yaw + math.pi), "")]
        tilt = tilts[k]
        level = []
        for j in range(PLACE_TILT_AXES):
            angle = azimuth + 0.5 * math.pi + 2.0 * math.pi * j / PLACE_TILT_AXES
            axis = np.array((math.cos(angle), math.sin(angle), 0.0))
            for finger_yaw in (yaw, yaw + math.pi):
                note = (f"place with the tool tilted {tilt:.2f} rad about the horizontal axis "
                        f"at azimuth {math.atan2(axis[1], axis[0]):.2f} rad (pointing down is "
                        "out of reach)")
                level.append((rotation_about(axis, tilt) @ _rot_down(finger_yaw), note))
        return level

    return _Levels(len(tilts), build)


def place_poses(R_place, T_tcp_cube, place, rest_bottom_z, carry_z, size, open_width_m,
                release_height_m):
    """TCP poses at the release and above it at the carry height ``carry_z`` [m], for the
    rotation R_place, the cube (edge ``size`` [m]) held at ``T_tcp_cube``.

    At the release the cube's centre is above ``place`` and the lowest point of the cube and
    of the gripper (closed, and open to ``open_width_m``, with its clearance) is
    ``release_height_m`` above ``rest_bottom_z``; pointing down the cube is the lowest, with
    a tilted tool the outer finger may be, and the cube drops a little more.
    """
    half = 0.5 * size
    points_tcp = [_box_corners(T_tcp_cube, (half, half, half))]
    for opening in (size, open_width_m):
        points_tcp += [_box_corners(T, h) for T, h, _ in _gripper_parts(opening)]
    drops = (np.vstack(points_tcp) - T_tcp_cube[:3, 3]) @ R_place.T   # from the cube centre
    lowest = float(np.min(drops[:, 2]))
    cube_release = np.array((place[0], place[1], rest_bottom_z + release_height_m - lowest))
    p_tc = T_tcp_cube[:3, 3]
    release = make_T(R_place, cube_release - R_place @ p_tc)
    top = release.copy()
    top[2, 3] += carry_z - cube_release[2]
    return release, top


def follow(q_first: np.ndarray, path: _PosePath, partial: bool = False) -> list[np.ndarray]:
    """Joint path along ``path`` from ``q_first`` [rad] (at its first pose): at every further
    pose the IK solution nearest the previous one (Euclidean in joint space, ties to the
    lexicographically smaller). Raises _PathFailure where there is none or a joint would
    jump more than MAX_JOINT_STEP_RAD; with ``partial`` it returns the path up to the pose
    before that instead (at least ``[q_first]``): as far as one IK branch goes.

    The same path as ``follow_stepwise`` (waypoint by waypoint), found with whole-path array
    operations: the branch chosen at one waypoint is continued over all the following ones
    (each waypoint's solution on that branch, shifted by 2*pi to the nearest of its
    predecessor), then every waypoint's exact choice given its predecessor is computed at
    once; up to the first waypoint where the two differ (another branch is nearer, a joint
    limit clips, no solution) the continued path is the stepwise one, and from there on the
    same is repeated. A path that keeps its branch takes one round."""
    qs, failure = _follow_one(q_first, path)
    if failure is not None and not partial:
        raise failure
    return qs


def follow_many(starts, path: _PosePath) -> list[tuple[list[np.ndarray], "_PathFailure | None"]]:
    """``follow`` of the same path from several configurations at once: per start ``(path as
    far as its branch goes, None)`` where ``follow`` returns that whole path, or ``(the path
    follow(..., partial=True) gives, the _PathFailure follow raises)``. The first round of
    ``follow`` (the branch chosen at the first waypoint, continued over the rest, checked
    against every waypoint's exact choice) runs for all starts in one set of array
    operations, with the same numbers as start by start; a start whose path leaves its
    branch on the way is followed alone."""
    starts = [np.asarray(q, dtype=float) for q in starts]
    if len(starts) < 2 or len(path.poses) < 2:
        return [_follow_one(q, path) for q in starts]
    kinematics = path.kinematics
    branches = path.all_branches()[1:]                                   # (M, 8, 6)
    count = branches.shape[0]
    q0 = np.array(starts)                                                # (P, 6)
    P = q0.shape[0]
    first_bounds = tuple(np.broadcast_to(b, (P,) + b.shape[1:]) for b in path.bounds(1, 2))
    first, index = kinematics.nearest_solutions(np.broadcast_to(branches[0:1], (P,) + branches.shape[1:]),
                                                q0, first_bounds)
    results: list = [None] * P
    if count > 1:
        k_low, k_high, fits = path.bounds(2)
        chosen = np.maximum(index, 0)
        guess = _continue_branch(kinematics, np.swapaxes(branches[1:, chosen], 0, 1), first,
                                 np.swapaxes(k_low[:, chosen], 0, 1), np.swapaxes(k_high[:, chosen], 0, 1))
        refs = np.concatenate((first[:, None], guess[:, :-1]), axis=1)   # (P, M - 1, 6)
        rows = (P, count - 1)
        exact, _ = kinematics.nearest_solutions(
            np.broadcast_to(branches[1:], rows + branches.shape[1:]).reshape((-1,) + branches.shape[1:]),
            refs.reshape(-1, 6),
            tuple(np.broadcast_to(b, rows + b.shape[1:]).reshape((-1,) + b.shape[1:])
                  for b in (k_low, k_high, fits)))
        agree = np.all(exact.reshape(guess.shape) == guess, axis=(1, 2))
    else:
        guess = np.empty((P, 0, 6))
        agree = np.ones(P, dtype=bool)
    for p in range(P):
        if index[p] < 0 or not agree[p]:
            results[p] = _follow_one(starts[p], path)
            continue
        qs = np.concatenate((first[p:p + 1], guess[p]))
        results[p] = _finish(starts[p], qs, count, path)
    return results


def _follow_one(q_first: np.ndarray, path: _PosePath) -> tuple[list[np.ndarray], "_PathFailure | None"]:
    """``follow`` from one start: (the path as far as its branch goes, None when that is all
    of it, otherwise the _PathFailure ``follow`` raises)."""
    kinematics = path.kinematics
    branches = path.all_branches()[1:]                                   # (M, 8, 6)
    count = branches.shape[0]
    q0 = np.asarray(q_first, dtype=float)
    qs = np.empty((count, q0.shape[0]))
    known = 0
    pending = None      # (q, branch) of waypoint ``known``, already chosen exactly
    while known < count:
        if pending is None:
            q, index = kinematics.nearest_solutions(branches[known:known + 1],
                                                    (qs[known - 1] if known else q0)[None],
                                                    path.bounds(known + 1, known + 2))
            pending = (q[0], int(index[0]))
        q, branch = pending
        if branch < 0:
            break               # no IK solution at waypoint ``known``
        qs[known] = q
        known += 1
        if known == count:
            break
        bounds = path.bounds(known + 1)
        guess = _continue_branch(kinematics, branches[known:, branch], qs[known - 1],
                                 bounds[0][:, branch], bounds[1][:, branch])
        refs = np.concatenate((qs[known - 1][None], guess[:-1]))
        exact, index = kinematics.nearest_solutions(branches[known:], refs, bounds)
        differ = np.flatnonzero(~np.all(exact == guess, axis=1))
        agree = int(differ[0]) if differ.size else guess.shape[0]
        qs[known:known + agree] = guess[:agree]
        known += agree
        pending = (exact[agree], int(index[agree])) if agree < guess.shape[0] else None
    return _finish(q0, qs[:known], count, path)


def _finish(q0: np.ndarray, qs: np.ndarray, count: int, path: _PosePath):
    """The outcome of ``_follow_one`` from the joint positions ``qs`` chosen at the first
    waypoints after the start (all ``count`` of them, or up to one without a solution)."""
    known = qs.shape[0]
    jumps = np.abs(np.diff(np.concatenate((q0[None], qs)), axis=0))
    too_far = np.flatnonzero(jumps.max(axis=1) > MAX_JOINT_STEP_RAD) if known else []
    head = [q0] + list(qs[:int(too_far[0]) if len(too_far) else known])
    if len(too_far):
        k = int(too_far[0])
        j = int(np.argmax(jumps[k]))
        return head, _PathFailure(path.phase, f"{path.phase}: joint {j + 1} would jump "
                                              f"{jumps[k, j]:.2f} rad between waypoints near the "
                                              f"TCP at {_xyz(path.poses[k + 1][:3, 3])} (a "
                                              "configuration flip or a joint limit)")
    if known < count:
        return head, _PathFailure(path.phase, f"{path.phase}: no IK solution for the TCP at "
                                              f"{_xyz(path.poses[known + 1][:3, 3])} (out of reach on "
                                              "the way)", out_of_reach=True)
    return head, None


def _continue_branch(kinematics: CrsKinematics, branch: np.ndarray, q_prev: np.ndarray,
                     k_low: np.ndarray, k_high: np.ndarray) -> np.ndarray:
    """One IK branch over consecutive waypoints, ``branch`` (L, 6) [rad] (NaN where it does
    not exist), each shifted by 2*pi to the nearest of the one before (the first to the
    nearest of ``q_prev``) and into the joint limits as ``CrsKinematics.nearest_solutions``
    does (``k_low``, ``k_high``: its shift bounds, ``CrsKinematics.shift_bounds``), shape
    (L, 6); or the same for P starts at once: ``branch``, ``k_low``, ``k_high`` (P, L, 6),
    ``q_prev`` (P, 6), result (P, L, 6)."""
    two_pi = 2.0 * math.pi
    axis = branch.ndim - 2
    steps = np.diff(np.concatenate((q_prev[..., None, :], branch), axis=axis), axis=axis)
    unwrapped = q_prev[..., None, :] + np.cumsum((steps + math.pi) % two_pi - math.pi, axis=axis)
    with np.errstate(invalid="ignore"):
        k = np.minimum(np.maximum(np.rint((unwrapped - branch) / two_pi), k_low), k_high)
        return np.minimum(np.maximum(branch + two_pi * k, kinematics.q_min), kinematics.q_max)


def follow_stepwise(q_first: np.ndarray, path: _PosePath,
                    partial: bool = False) -> list[np.ndarray]:
    """``follow`` waypoint by waypoint with the scalar IK (``_PosePath.nearest``): the
    reference the vectorised ``follow`` is tested against."""
    qs = [np.asarray(q_first, dtype=float)]
    for index in range(1, len(path.poses)):
        q = path.nearest(index, qs[-1])
        where = _xyz(path.poses[index][:3, 3])
        if partial and (q is None or np.max(np.abs(q - qs[-1])) > MAX_JOINT_STEP_RAD):
            return qs
        if q is None:
            raise _PathFailure(path.phase, f"{path.phase}: no IK solution for the TCP at "
                                           f"{where} (out of reach on the way)", out_of_reach=True)
        jump = np.abs(q - qs[-1])
        if np.max(jump) > MAX_JOINT_STEP_RAD:
            j = int(np.argmax(jump))
            raise _PathFailure(path.phase, f"{path.phase}: joint {j + 1} would jump "
                                           f"{jump[j]:.2f} rad between waypoints near the "
                                           f"TCP at {where} (a configuration flip or a "
                                           "joint limit)")
        qs.append(q)
    return qs


def line_poses(kinematics: CrsKinematics, T_from, T_to, phase: str, step_m: float) -> _PosePath:
    """TCP poses on the straight line T_from -> T_to (same rotation), every ``step_m`` [m]
    or a little less."""
    delta = T_to[:3, 3] - T_from[:3, 3]
    n = max(1, int(math.ceil(np.linalg.norm(delta) / step_m - 1e-9)))
    poses = []
    for k in range(n + 1):
        T = T_from.copy()
        T[:3, 3] = T_from[:3, 3] + delta * (k / n)
        poses.append(T)
    return _PosePath(kinematics, poses, phase)


def rise_poses(kinematics: CrsKinematics, T_from, least_m: float, to_z_m: float, phase: str,
               step_m: float) -> _PosePath:
    """TCP poses straight up from ``T_from`` (its rotation kept) to TCP z ``to_z_m`` [m], every
    ``step_m`` or a little less, with a waypoint exactly ``least_m`` [m] above ``T_from`` (the
    least rise a path cut short by ``follow(..., partial=True)`` may end at)."""
    T_least, T_to = T_from.copy(), T_from.copy()
    T_least[2, 3] += least_m
    T_to[2, 3] = to_z_m
    if to_z_m - T_least[2, 3] < 1e-9:
        return line_poses(kinematics, T_from, T_to, phase, step_m)
    first = line_poses(kinematics, T_from, T_least, phase, step_m).poses
    return _PosePath(kinematics, first + line_poses(kinematics, T_least, T_to, phase,
                                                    step_m).poses[1:], phase)


def branch_index(kinematics: CrsKinematics, q: np.ndarray) -> int | None:
    """Which closed-form IK branch (``CrsKinematics.ik_tcp_branches_batch`` order: waist,
    elbow, wrist) the configuration ``q`` [rad] is on, or None where none matches it (a
    singularity)."""
    branches = kinematics.ik_tcp_branches_batch(kinematics.fk_tcp(q)[None])[0]
    with np.errstate(invalid="ignore"):
        offsets = np.abs((branches - q + math.pi) % (2.0 * math.pi) - math.pi).max(axis=1)
    match = np.flatnonzero(offsets < 1e-6)
    return int(match[0]) if match.size else None


def transfer_poses(kinematics: CrsKinematics, R_grasp, R_place, T_tcp_cube, cube, place,
                   carry_z, step_m: float) -> _PosePath:
    """TCP poses that carry the cube's centre on a horizontal path at ``carry_z`` [m],
    interpolated in cylindrical coordinates about the base axis from above ``cube`` to
    above ``place``, while the tool turns (slerp) from R_grasp to R_place; waypoints every
    ``step_m`` [m] of the centre's path and every half MAX_JOINT_STEP_RAD of the turn."""
    r0, r1 = math.hypot(cube[0], cube[1]), math.hypot(place[0], place[1])
    a0 = math.atan2(cube[1], cube[0])
    turn = math.atan2(place[1], place[0]) - a0
    da = math.atan2(math.sin(turn), math.cos(turn))
    rotation = rotation_log(R_grasp.T @ R_place)
    angle = float(np.linalg.norm(rotation))
    length = math.hypot(r1 - r0, 0.5 * (r0 + r1) * da)
    n = max(1, int(math.ceil(length / step_m - 1e-9)),
            int(math.ceil(angle / (0.5 * MAX_JOINT_STEP_RAD))))
    p_tc = T_tcp_cube[:3, 3]
    poses = []
    for k in range(n + 1):
        s = k / n
        r, a = r0 + (r1 - r0) * s, a0 + da * s
        R = R_grasp @ rotation_about(rotation, s * angle) if angle > 1e-12 else R_grasp
        centre = np.array((r * math.cos(a), r * math.sin(a), carry_z))
        poses.append(make_T(R, centre - R @ p_tc))
    return _PosePath(kinematics, poses, "transfer")
