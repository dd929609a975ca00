"""Collision checks of one move: the gripper, the carried cube and the arm's forearm and wrist
as oriented boxes, sampled along the trajectory, against the obstacles' boxes (separating-axis
test) and the table. No ROS.

What is checked and how conservatively: the docstring of ``cube_sorter_robot.motion``
("Collision checks"). Lengths [m] and positions in ``base_link``; the gripper's shape in the
TCP frame (TCP z points out of the fingertips, the fingers close along TCP x).
"""
from __future__ import annotations

import numpy as np

from cube_sorter_robot.kinematics import CrsKinematics
from cube_sorter_robot.mjcf import PAD_HALF_HEIGHT_M, PAD_WIDTH_M
from cube_sorter_robot.motion.obstacles import _Boxes
from cube_sorter_robot.motion.types import _Failure, _xyz
from cube_sorter_robot.trajectory import JointLimits, Trajectory
from cube_sorter_robot.transforms import make_T

#: The gripper's shape in the TCP frame (mirrors ``mjcf``'s gripper model). TCP z points out
#: of the fingertips; the fingertips end ``PAD_HALF_HEIGHT_M`` beyond the TCP.
FINGER_THICKNESS_M = 0.014      # pad (4 mm) and finger (10 mm), along TCP x
FINGER_WIDTH_M = PAD_WIDTH_M     # along TCP y
FINGER_ROOT_Z_M = -0.06         # the palm's lower face, TCP z
FINGER_TIP_Z_M = PAD_HALF_HEIGHT_M
PALM_HALF_SIZE_M = (0.065, 0.025, 0.03)
PALM_CENTER_Z_M = -0.09         # the palm spans TCP z -0.12 (flange) .. -0.06

#: Obstacles are kept this far [m] from the gripper (fingers and palm grown by it).
GRIPPER_CLEARANCE_M = 0.003
#: The carried cube is checked this much [m] smaller per side (touching neighbours are fine).
CARRIED_CUBE_SHRINK_M = 0.001
#: The elbow and the wrist centre stay this far [m] above the table.
ARM_TABLE_CLEARANCE_M = 0.05
#: The arm's links checked against the obstacles, as boxes around the segment between two of
#: the frames of ``arm_frames``, with this half width [m] (the MJCF's link radii plus a margin):
#: the forearm (elbow to wrist centre, radius 0.042 m) and the wrist (wrist centre to flange,
#: radius 0.04 m). They pass over cubes between the base and the place (a tower in front of a box).
ARM_LINKS = (("elbow", "wrist centre", 0.05, "forearm"), ("wrist centre", "flange", 0.045, "wrist"))
#: A joint-space approach may dip this far [m] below the lower of its start and end TCP z.
APPROACH_SAG_M = 0.02
#: Collision samples: the TCP moves at most about this far [m] between two samples (joint
#: moves assume ``COLLISION_LEVER_ARM_M`` of lever arm per radian).
COLLISION_STEP_M = 0.005
COLLISION_LEVER_ARM_M = 0.8

#: The arm's points of ``arm_frames``: their index in ``CrsKinematics.fk_all`` (DH frames).
_ARM_FRAME_INDEX = {"elbow": 2, "wrist centre": 4, "flange": 6}


def arm_frames(kinematics: CrsKinematics, qs: np.ndarray) -> dict[str, np.ndarray]:
    """The arm's frames for joint positions ``qs`` [rad], shape (S, 6), in base_link:
    {"tcp": T_base_tcp (S, 4, 4), "elbow": (S, 3), "wrist centre": (S, 3), "flange": (S, 3)}
    [m] (the origins of DH frames 2, 4 and 6 of ``kinematics.fk_all_batch``)."""
    frames = kinematics.fk_all_batch(qs)
    points = {name: frames[:, index, :3, 3] for name, index in _ARM_FRAME_INDEX.items()}
    return {"tcp": frames[:, -1] @ kinematics.tool.T_flange_tcp, **points}


def _link_boxes(frames: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ARM_LINKS as oriented boxes per sample: centres (S, L, 3), rotations (S, L, 3, 3)
    (first axis along the link) and half sizes (L, 3). All links at once."""
    a = np.stack([frames[start] for start, *_ in ARM_LINKS], axis=1)          # (S, L, 3)
    b = np.stack([frames[end] for _, end, *_ in ARM_LINKS], axis=1)
    half_width = np.array([link[2] for link in ARM_LINKS], dtype=float)
    axis = b - a
    length = _norm(axis)
    u = axis / np.maximum(length, 1e-12)[..., None]
    # any two axes square to u: from the base z unless the link is vertical
    helper = np.where(np.abs(u[..., 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    v = _cross(u, helper)
    v /= _norm(v)[..., None]
    w = _cross(u, v)
    halves = np.empty((len(ARM_LINKS), 3))
    halves[:, 0] = 0.5 * length.max(axis=0) + half_width
    halves[:, 1] = halves[:, 2] = half_width
    return 0.5 * (a + b), np.stack([u, v, w], axis=-1), halves


def _norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norms over the last axis (np.linalg.norm's formula, without its overhead)."""
    return np.sqrt(np.add.reduce(x * x, axis=-1))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products over the last axis of (..., 3) arrays (np.cross's formula, without its
    overhead)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _obb_separated(ca, Ra, ha, cb, Rb, hb) -> np.ndarray:
    """Separating-axis test of oriented boxes, vectorised over N pairs.

    ca, cb: centres (N, 3); Ra, Rb: rotations (N, 3, 3), columns the box axes; ha, hb: half
    sizes (N, 3). Returns bool (N,): True where the pair does NOT overlap.
    """
    R = np.einsum("nki,nkj->nij", Ra, Rb)           # R[i, j] = a_i . b_j
    t = np.einsum("nki,nk->ni", Ra, cb - ca)        # B's centre in A's frame
    abs_r = np.abs(R) + 1e-9
    separated = np.zeros(ca.shape[0], dtype=bool)
    for i in range(3):
        separated |= np.abs(t[:, i]) > ha[:, i] + np.einsum("nj,nj->n", hb, abs_r[:, i, :])
    for j in range(3):
        separated |= (np.abs(np.einsum("ni,ni->n", t, R[:, :, j]))
                      > np.einsum("ni,ni->n", ha, abs_r[:, :, j]) + hb[:, j])
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            lhs = np.abs(t[:, i2] * R[:, i1, j] - t[:, i1] * R[:, i2, j])
            rhs = (ha[:, i1] * abs_r[:, i2, j] + ha[:, i2] * abs_r[:, i1, j]
                   + hb[:, j1] * abs_r[:, i, j2] + hb[:, j2] * abs_r[:, i, j1])
            separated |= lhs > rhs
    return separated


def overlaps(parts_world, boxes) -> np.ndarray:
    """Bool (len(parts_world), len(boxes.names)): whether oriented box i of ``parts_world``
    [(T (4, 4), half sizes)] overlaps obstacle box k of ``boxes`` (an ``obstacles._Boxes``)."""
    n, k = len(parts_world), len(boxes.names)
    if not n or not k:
        return np.zeros((n, k), dtype=bool)
    ca = np.repeat(np.array([T[:3, 3] for T, _ in parts_world]), k, axis=0)
    Ra = np.repeat(np.array([T[:3, :3] for T, _ in parts_world]), k, axis=0)
    ha = np.repeat(np.array([h for _, h in parts_world], dtype=float), k, axis=0)
    cb, Rb, hb = (np.tile(a, (n,) + (1,) * (a.ndim - 1)) for a in (boxes.centers, boxes.rotations, boxes.halves))
    return ~_obb_separated(ca, Ra, ha, cb, Rb, hb).reshape(n, k)


def _gripper_parts(opening_m: float) -> list[tuple[np.ndarray, tuple, str]]:
    """The gripper as oriented boxes in the TCP frame, each grown by GRIPPER_CLEARANCE_M:
    [(T_tcp_part (4, 4), half sizes [m], name)] for the two fingers at ``opening_m`` [m]
    and the palm."""
    c = GRIPPER_CLEARANCE_M
    finger_z = 0.5 * (FINGER_ROOT_Z_M + FINGER_TIP_Z_M)
    finger_half = (0.5 * FINGER_THICKNESS_M + c, 0.5 * FINGER_WIDTH_M + c,
                   0.5 * (FINGER_TIP_Z_M - FINGER_ROOT_Z_M) + c)
    parts = []
    for sign, side in ((1.0, "finger on TCP +x"), (-1.0, "finger on TCP -x")):
        centre = (sign * (0.5 * opening_m + 0.5 * FINGER_THICKNESS_M), 0.0, finger_z)
        parts.append((make_T(np.eye(3), centre), finger_half, side))
    parts.append((make_T(np.eye(3), (0.0, 0.0, PALM_CENTER_Z_M)),
                  tuple(v + c for v in PALM_HALF_SIZE_M), "palm"))
    return parts


def _box_corners(T: np.ndarray, half) -> np.ndarray:
    """The 8 corners, shape (8, 3), of the box with pose T (4, 4) and half sizes ``half``."""
    signs = np.array([(sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return (signs * np.asarray(half, float)) @ T[:3, :3].T + T[:3, 3]


def _sample_positions(trajectory: Trajectory, times_s: np.ndarray) -> np.ndarray:
    """Positions [rad], shape (S, 6), of a validated trajectory at times ``times_s`` (S,):
    the cubic Hermite segments of ``Trajectory.sample``, vectorised."""
    knots = trajectory.times_s
    t = np.clip(times_s, knots[0], knots[-1])
    k = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
    dt = (knots[k + 1] - knots[k])[:, None]
    s = (t[:, None] - knots[k][:, None]) / dt
    q0, q1 = trajectory.q_rad[k], trajectory.q_rad[k + 1]
    v0, v1 = trajectory.v_rad_s[k], trajectory.v_rad_s[k + 1]
    h00 = 2 * s ** 3 - 3 * s ** 2 + 1
    h10 = s ** 3 - 2 * s ** 2 + s
    h01 = -2 * s ** 3 + 3 * s ** 2
    h11 = s ** 3 - s ** 2
    return h00 * q0 + h10 * dt * v0 + h01 * q1 + h11 * dt * v1


def _spline(q_start, points, limits: JointLimits) -> Trajectory:
    """The spline robot_node executes for a move from ``q_start`` (at rest) through
    ``points``: ``Trajectory.build``'s, made directly when every point has its velocities and
    a time > 0 (the planner's moves), without repeating the validation against ``limits``
    that ``MotionPlanner._move`` applies to every move the planner returns; otherwise
    ``Trajectory.build`` (tolerance 0)."""
    if points and points[0].time_s > 0.0 and all(p.velocities_rad_s is not None for p in points):
        times = np.array([0.0] + [p.time_s for p in points])
        q = np.array([np.asarray(q_start, float)] + [p.positions_rad for p in points])
        v = np.array([np.zeros(q.shape[1])] + [p.velocities_rad_s for p in points])
        return Trajectory(times, q, v)
    return Trajectory.build(points, q_start, limits, tolerance=0.0)


def sample_move(q_start, points, limits: JointLimits) -> tuple[np.ndarray, np.ndarray]:
    """Times [s] and joint positions [rad], shapes (S,) and (S, 6), along a move from
    ``q_start`` through ``points`` (the spline of ``_spline``), the TCP travelling at most
    about COLLISION_STEP_M between samples."""
    trajectory = _spline(q_start, points, limits)
    # per point, n samples up to it: n = ceil(largest joint step * lever arm / step)
    knots_t, knots_q = trajectory.times_s, trajectory.q_rad
    step = np.max(np.abs(np.diff(knots_q, axis=0)), axis=1)
    counts = np.maximum(1, np.ceil(step * COLLISION_LEVER_ARM_M / COLLISION_STEP_M)).astype(int)
    segment = np.repeat(np.arange(counts.size), counts)
    k = np.arange(segment.size) - np.repeat(np.cumsum(counts) - counts, counts) + 1
    previous_t = knots_t[segment]
    times_arr = np.concatenate(([0.0], previous_t + (knots_t[segment + 1] - previous_t)
                                * (k / counts[segment])))
    return times_arr, _sample_positions(trajectory, times_arr)


def check_move(kinematics: CrsKinematics, limits: JointLimits, label: str, q_start, points,
               boxes: _Boxes, opening_m: float, carried, table_z: float,
               sag: bool | None = None) -> _Failure | None:
    """Collision checks of one move (docstring of ``cube_sorter_robot.motion``); the first
    failure or None.

    kinematics: the arm; limits: what the move is validated against (``sample_move``);
    label: the move's name for the messages; q_start [rad] and points: the move; boxes: the
    obstacles; opening_m: the gripper opening [m]; carried: None or (T_tcp_cube, half size
    [m]) of the cube in the fingers; table_z: the table top [m]; sag: whether the TCP may
    dip at most ``APPROACH_SAG_M`` below the lower of its start and end (a joint-space move
    towards or among obstacles; None: for the ``"approach"`` only).
    """
    times, qs = sample_move(q_start, points, limits)
    frames = arm_frames(kinematics, qs)
    T_tcp = frames["tcp"]
    for name in ("elbow", "wrist centre"):
        low = frames[name][:, 2] < table_z + ARM_TABLE_CLEARANCE_M
        if np.any(low):
            k = int(np.argmax(low))
            return _Failure(label, f"{label}: the {name} would come within "
                                   f"{ARM_TABLE_CLEARANCE_M} m of the table at "
                                   f"{_xyz(frames[name][k])}, t = {times[k]:.2f} s")
    if label == "approach" if sag is None else sag:
        floor = min(T_tcp[0, 2, 3], T_tcp[-1, 2, 3]) - APPROACH_SAG_M
        dips = T_tcp[:, 2, 3] < floor
        if np.any(dips):
            k = int(np.argmax(dips))
            return _Failure(label, f"{label}: the TCP would dip to {T_tcp[k, 2, 3]:.3f} m at "
                                   f"{_xyz(T_tcp[k, :3, 3])} (t = {times[k]:.2f} s), more than "
                                   f"{APPROACH_SAG_M} m below its start and end")
    parts = _gripper_parts(opening_m)
    if carried is not None:
        T_tcp_cube, half = carried
        shrunk = half - CARRIED_CUBE_SHRINK_M
        parts.append((T_tcp_cube, (shrunk, shrunk, shrunk), "carried cube"))
    K = len(boxes.names)
    part_T = np.array([p[0] for p in parts])                        # (M, 4, 4)
    part_half = np.array([p[1] for p in parts], dtype=float)        # (M, 3)
    # the parts in base_link (S, M, 3, 4): T_tcp @ part_T, rows 0-2, summed in the order of
    # np.einsum's product (the same numbers, faster than it for these shapes)
    world = T_tcp[:, None, :3, 0:1] * part_T[None, :, 0:1, :]
    for j in range(1, 4):
        world = world + T_tcp[:, None, :3, j:j + 1] * part_T[None, :, j:j + 1, :]
    centers = world[:, :, :, 3]
    rotations = world[:, :, :, :3]
    # the table: the lowest corner of every part
    lowest = centers[:, :, 2] - np.einsum("smj,mj->sm", np.abs(rotations[:, :, 2, :]),
                                          part_half)
    under = lowest < table_z
    if np.any(under):
        s, m = np.unravel_index(int(np.argmax(under)), under.shape)
        return _Failure(label, f"{label}: the {parts[m][2]} would touch the table (lowest "
                               f"point z = {lowest[s, m]:.4f} m) with the TCP at "
                               f"{_xyz(T_tcp[s, :3, 3])}, t = {times[s]:.2f} s")
    if K == 0:
        return None
    link_centers, link_rotations, link_halves = _link_boxes(frames)
    names = [p[2] for p in parts] + [link[3] for link in ARM_LINKS]
    centers = np.concatenate([centers, link_centers], axis=1)
    rotations = np.concatenate([rotations, link_rotations], axis=1)
    part_half = np.concatenate([part_half, link_halves], axis=0)
    # broad phase: only pairs whose bounding spheres overlap go to the separating-axis test
    # (squared distances against the squared sums of the radii, with 1e-9 m to spare: a pair
    # the rounding might put either way goes to the exact test)
    radius_a = np.linalg.norm(part_half, axis=1)
    radius_b = np.linalg.norm(boxes.halves, axis=1)
    reach = radius_a[:, None] + radius_b[None, :] + 1e-9                     # (M, K)
    # first the boxes that come near some part's sweep at all: within reach of the box
    # around that part's centres over the whole move (a box near a centre is near its box)
    low, high = centers.min(axis=0), centers.max(axis=0)                       # (M, 3)
    outside = (np.maximum(low[:, None, :] - boxes.centers[None], 0.0)
               + np.maximum(boxes.centers[None] - high[:, None, :], 0.0))      # (M, K, 3)
    candidates = np.flatnonzero(np.any(np.sum(outside * outside, axis=2) < reach ** 2,
                                       axis=0))
    if candidates.size == 0:
        return None
    offsets = centers[:, :, None, :] - boxes.centers[candidates][None, None]
    squared = np.einsum("smkj,smkj->smk", offsets, offsets)
    near = squared < np.square(reach[:, candidates])[None]
    s_i, m_i, k_near = np.nonzero(near)
    k_i = candidates[k_near]
    if s_i.size == 0:
        return None
    hit = ~_obb_separated(centers[s_i, m_i], rotations[s_i, m_i], part_half[m_i],
                          boxes.centers[k_i], boxes.rotations[k_i], boxes.halves[k_i])
    if not np.any(hit):
        return None
    first = int(np.argmax(hit))     # np.nonzero is in (s, m, k) order: the earliest sample
    s, m, k = int(s_i[first]), int(m_i[first]), int(k_i[first])
    return _Failure(label, f"{label}: the {names[m]} would hit {boxes.names[k]} with the "
                           f"TCP at {_xyz(T_tcp[s, :3, 3])}, t = {times[s]:.2f} s",
                    names[m], boxes.names[k], boxes.kinds[k])
