"""The motion planner's batched paths against simple references (cube_sorter_robot.motion):
several joint paths timed at once against the plain one-path timing, one Cartesian path
followed from several starts at once against ``follow`` start by start, the collision check of
a move against a sample-by-sample, part-by-part, box-by-box separating-axis test, and a whole
pick-and-place against the same plan made with the one-by-one references. Plain pytest, no ROS.
"""
import math

import numpy as np
import pytest

from cube_sorter_robot.kinematics import CrsKinematics, grasp_pose_down
from cube_sorter_robot.motion import (ARM_TABLE_CLEARANCE_M, BoxObstacle, MotionPlanner,
                                      Obstacles, PickRequest, Unreachable, time_parameterize)
from cube_sorter_robot.motion import planner as planner_module
from cube_sorter_robot.motion.collision import (ARM_LINKS, CARRIED_CUBE_SHRINK_M, _gripper_parts,
                                                check_move, sample_move)
from cube_sorter_robot.motion.collision import APPROACH_SAG_M
from cube_sorter_robot.motion.obstacles import static_boxes
from cube_sorter_robot.motion.types import _xyz
from cube_sorter_robot.motion.paths import (_PathFailure, follow, follow_many,
                                            place_option_levels, place_options, rise_poses,
                                            transfer_poses, _rot_down)
from cube_sorter_robot.motion.timing import time_parameterize_many
from cube_sorter_robot.trajectory import JointLimits, TrajectoryPoint, rest_to_rest

LIMITS = JointLimits.a465(0.95)
SIZE = 0.04
HALF = 0.5 * SIZE
HOME_Q = np.deg2rad((0.0, 0.0, -45.0, 0.0, -45.0, 0.0))


# ------------------------------------------------------------------------------------------
# timing: the one-path algorithm, written out plainly (one path, 1-D arrays, explicit rounds)
# ------------------------------------------------------------------------------------------

def _reference_timing(qs, lim):
    """time_parameterize's algorithm for one path (its module docstring), written out plainly."""
    path = [np.asarray(qs[0], float)]
    for q in qs[1:]:
        if np.max(np.abs(np.asarray(q, float) - path[-1])) > 1e-12:
            path.append(np.asarray(q, float))
    if len(path) < 2:
        return []
    q = np.array(path)
    dq = np.diff(q, axis=0)
    v_max, a_max = lim.v_max_rad_s, lim.a_max_rad_s2
    n = dq.shape[0]
    length = np.max(np.abs(dq) / v_max, axis=1)
    with np.errstate(divide="ignore"):
        accel = np.min(np.where(np.abs(dq) > 1e-12, a_max[None, :] * length[:, None]
                                / np.maximum(np.abs(dq), 1e-12), np.inf), axis=1)
    cap = np.ones(n + 1)
    if n >= 2:
        bend = np.abs(np.diff(dq / length[:, None], axis=0))
        allowed = 0.5 * a_max[None, :] * (0.5 * (length[:-1] + length[1:]))[:, None]
        bend_cap = np.min(np.where(bend > 1e-12, allowed / np.maximum(bend, 1e-12), np.inf), axis=1)
        cap[1:-1] = np.minimum(1.0, np.sqrt(bend_cap))

    def durations():
        squared = np.square(cap)
        squared[0] = squared[-1] = 0.0
        gain = np.concatenate(([0.0], np.cumsum(2.0 * accel * length)))
        forward = gain + np.minimum.accumulate(squared - gain)
        backward = np.minimum.accumulate((forward + gain)[::-1])[::-1] - gain
        speed = np.sqrt(np.maximum(backward, 0.0))
        speed[0] = speed[-1] = 0.0
        total = speed[:-1] + speed[1:]
        dt = np.empty(n)
        for k in range(n):
            if total[k] > 1e-9:
                dt[k] = 2.0 * length[k] / total[k]
            else:
                dt[k] = max(1.5 * length[k], math.sqrt(6.0 * length[k] / accel[k]))
        return np.maximum(dt, 1e-6)

    def ratios(dt):
        v = np.zeros((n + 1, 6))
        if n >= 2:
            slopes = dq / dt[:, None]
            left, right = dt[:-1, None], dt[1:, None]
            v[1:-1] = (slopes[:-1] * right + slopes[1:] * left) / (left + right)
        v0, v1, col = v[:-1], v[1:], dt[:, None]
        a0 = (6.0 * dq - col * (4.0 * v0 + 2.0 * v1)) / col ** 2
        a1 = (-6.0 * dq + col * (2.0 * v0 + 4.0 * v1)) / col ** 2
        c2 = -6.0 * dq / col + 3.0 * (v0 + v1)
        c1 = 6.0 * dq / col - 2.0 * (2.0 * v0 + v1)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(np.abs(c2) > 1e-12, -c1 / (2.0 * c2), 0.0)
        inside = (s > 0.0) & (s < 1.0)
        extreme = np.where(inside, v0 + c1 * s + c2 * s ** 2, 0.0)
        peak = np.maximum(np.maximum(np.abs(v0), np.abs(v1)), np.abs(extreme))
        return (np.max(peak / v_max, axis=1),
                np.max(np.maximum(np.abs(a0), np.abs(a1)) / a_max, axis=1), v)

    for _ in range(40):
        dt = durations()
        ratio_v, ratio_a, v = ratios(dt)
        if not (np.any(ratio_a > 1.0) or np.any(ratio_v > 1.0)):
            break
        excess = np.where(ratio_a > 1.0, ratio_a * 1.03, 1.0)
        divisor = excess.copy()
        divisor[1:] = np.maximum(divisor[1:], np.sqrt(excess[:-1]))
        divisor[:-1] = np.maximum(divisor[:-1], np.sqrt(excess[1:]))
        accel = accel / divisor
        slow = np.where(ratio_v > 1.0, 1.0 / (ratio_v * 1.01), np.inf)
        cap[:-1] = np.minimum(cap[:-1], slow)
        cap[1:] = np.minimum(cap[1:], slow)
    ratio_v, ratio_a, v = ratios(dt)
    worst = max(float(np.max(ratio_v)), math.sqrt(float(np.max(ratio_a))))
    if worst > 1.0:
        dt = dt * worst * (1.0 + 1e-9)
        v = ratios(dt)[2]
    times = np.cumsum(dt)
    return [TrajectoryPoint(float(times[k]), q[k + 1], v[k + 1]) for k in range(n)]


def _random_path(rng, max_points: int) -> list:
    """A smooth random joint path of 2 .. max_points - 1 waypoints (some repeated, some with
    sharp bends that need the fix-up rounds or the final slow-down)."""
    n = int(rng.integers(2, max_points))
    s = np.linspace(0.0, 1.0, n)[:, None]
    c = rng.normal(size=(4, 6)) * rng.uniform(0.02, 2.0)
    qs = list(c[0] * s + c[1] * s ** 2 + 0.2 * c[2] * np.sin(3.0 * s)
              + rng.uniform(0.0, 0.3) * c[3] * np.sign(np.sin(9.0 * s)))
    if n > 3 and rng.uniform() < 0.2:
        qs.insert(2, qs[1].copy())          # a repeated waypoint, dropped
    return qs


def _same_points(a, b) -> bool:
    return len(a) == len(b) and all(
        p.time_s == q.time_s and np.array_equal(p.positions_rad, q.positions_rad)
        and np.array_equal(p.velocities_rad_s, q.velocities_rad_s) for p, q in zip(a, b))


def test_paths_timed_together_are_each_timed_as_alone():
    """time_parameterize_many: every path the same numbers (bitwise) as the plain one-path
    algorithm, whatever the other paths of the batch (longer, shorter, one segment, not
    moving at all); time_parameterize the same."""
    rng = np.random.default_rng(11)
    paths = [_random_path(rng, 40) for _ in range(120)]
    paths += [[np.zeros(6), np.full(6, 0.3)], [np.ones(6), np.ones(6)]]   # one segment; no move
    reference = [_reference_timing(qs, LIMITS) for qs in paths]
    assert sum(len(r) == 0 for r in reference) == 1
    for start in range(0, len(paths), 7):
        batch = paths[start:start + int(rng.integers(1, 13))]
        for got, want in zip(time_parameterize_many(batch, LIMITS), reference[start:]):
            assert _same_points(got, want)
    for qs, want in zip(paths[:30], reference):
        assert _same_points(time_parameterize(qs, LIMITS), want)
    # the rounds and the slow-down both happened somewhere in the set
    slowed = [r for r, qs in zip(reference, paths) if r and r[-1].time_s > 1.5 * sum(
        np.max(np.abs(np.diff(np.array(qs), axis=0)) / LIMITS.v_max_rad_s, axis=1))]
    assert slowed
    with pytest.raises(ValueError, match="finite waypoints"):
        time_parameterize_many([[np.zeros(6), np.full(6, np.nan)]], LIMITS)


# ------------------------------------------------------------------------------------------
# following one path from several starts
# ------------------------------------------------------------------------------------------

def _paths(kin, rng, count):
    """Vertical lines (some out of reach at the top) and transfers at random places."""
    for _ in range(count):
        radius, azimuth = rng.uniform(0.2, 0.75), rng.uniform(-2.5, 2.5)
        yaw = rng.uniform(-math.pi, math.pi)
        xyz = (radius * math.cos(azimuth), radius * math.sin(azimuth), rng.uniform(0.02, 0.3))
        T_from = grasp_pose_down(*xyz, yaw)
        yield rise_poses(kin, T_from, 0.03, T_from[2, 3] + rng.uniform(0.05, 0.6), "lift", 0.005)
        place = np.array((rng.uniform(-0.5, 0.5), rng.uniform(-0.6, 0.6), 0.1))
        yield transfer_poses(kin, _rot_down(yaw), _rot_down(yaw + rng.uniform(-2, 2)), np.eye(4),
                             np.array(xyz), place, rng.uniform(0.1, 0.4), 0.005)


def test_a_path_followed_from_several_starts_is_followed_as_from_each_alone():
    """follow_many: per start, the whole path (bitwise) where follow returns one, or the
    partial path and the failure (phase, message, out of reach) follow gives; from every IK
    solution of the first pose (2*pi shifts included) and from points off the path."""
    kin = CrsKinematics()
    rng = np.random.default_rng(5)
    outcomes = {"whole": 0, "jump": 0, "out of reach": 0}
    for path in _paths(kin, rng, 40):
        starts = kin.ik_tcp(path.poses[0])
        starts += [q + rng.normal(0.0, 0.2, 6) for q in starts[:2]]
        for q, (qs, failure) in zip(starts, follow_many(starts, path)):
            partial = follow(q, path, partial=True)
            assert len(qs) == len(partial) and all(np.array_equal(a, b) for a, b in zip(qs, partial))
            try:
                whole = follow(q, path)
            except _PathFailure as error:
                assert failure is not None and str(failure) == str(error)
                assert (failure.failure.phase, failure.failure.out_of_reach) == (
                    error.failure.phase, error.failure.out_of_reach)
                outcomes["out of reach" if error.failure.out_of_reach else "jump"] += 1
                continue
            assert failure is None and len(whole) == len(path.poses)
            assert all(np.array_equal(a, b) for a, b in zip(qs, whole))
            outcomes["whole"] += 1
    assert min(outcomes.values()) >= 10, outcomes
    assert follow_many([], path) == []


# ------------------------------------------------------------------------------------------
# the collision check of a move against a plain separating-axis test
# ------------------------------------------------------------------------------------------

def _separated(ca, Ra, ha, cb, Rb, hb) -> bool:
    """The 15 separating axes of two oriented boxes, one by one (with 1e-9 added to |R|)."""
    R, t = Ra.T @ Rb, Ra.T @ (cb - ca)
    abs_r = np.abs(R) + 1e-9
    axes = [(t[i], ha[i] + hb @ abs_r[i, :]) for i in range(3)]
    axes += [(t @ R[:, j], ha @ abs_r[:, j] + hb[j]) for j in range(3)]
    for i in range(3):
        for j in range(3):
            i1, i2, j1, j2 = (i + 1) % 3, (i + 2) % 3, (j + 1) % 3, (j + 2) % 3
            axes.append((t[i2] * R[i1, j] - t[i1] * R[i2, j],
                         ha[i1] * abs_r[i2, j] + ha[i2] * abs_r[i1, j]
                         + hb[j1] * abs_r[i, j2] + hb[j2] * abs_r[i, j1]))
    return any(abs(distance) > radius for distance, radius in axes)


def _reference_check(kin, label, q_start, points, boxes, opening, carried, table_z, sag):
    """check_move's rules (module docstring of cube_sorter_robot.motion), sample by sample,
    part by part, box by box: the message of the first failure, or None."""
    times, qs = sample_move(q_start, points, LIMITS)
    frames = [kin.fk_all(q) for q in qs]
    at = [{"elbow": f[2, :3, 3], "wrist centre": f[4, :3, 3], "flange": f[6, :3, 3]} for f in frames]
    T_tcp = [f[6] @ kin.tool.T_flange_tcp for f in frames]
    for name in ("elbow", "wrist centre"):
        for s in range(len(qs)):
            if at[s][name][2] < table_z + ARM_TABLE_CLEARANCE_M:
                return (f"{label}: the {name} would come within {ARM_TABLE_CLEARANCE_M} m of the "
                        f"table at {_xyz(at[s][name])}, t = {times[s]:.2f} s")
    floor = min(T_tcp[0][2, 3], T_tcp[-1][2, 3]) - APPROACH_SAG_M
    for s in range(len(qs)):
        if sag and T_tcp[s][2, 3] < floor:
            return (f"{label}: the TCP would dip to {T_tcp[s][2, 3]:.3f} m at "
                    f"{_xyz(T_tcp[s][:3, 3])} (t = {times[s]:.2f} s), more than "
                    f"{APPROACH_SAG_M} m below its start and end")
    parts = [(T, np.array(h, float), name) for T, h, name in _gripper_parts(opening)]
    if carried is not None:
        parts.append((carried[0], np.full(3, carried[1] - CARRIED_CUBE_SHRINK_M), "carried cube"))
    for s in range(len(qs)):
        for T, h, name in parts:
            world = T_tcp[s] @ T
            lowest = world[2, 3] - np.abs(world[2, :3]) @ h
            if lowest < table_z:
                return (f"{label}: the {name} would touch the table (lowest point z = "
                        f"{lowest:.4f} m) with the TCP at {_xyz(T_tcp[s][:3, 3])}, "
                        f"t = {times[s]:.2f} s")
    if not boxes.names:
        return None
    longest = [max(np.linalg.norm(a[end] - a[start]) for a in at) for start, end, *_ in ARM_LINKS]
    for s in range(len(qs)):
        here = [(T_tcp[s] @ T, h, name) for T, h, name in parts]
        here = [(W[:3, 3], W[:3, :3], h, name) for W, h, name in here]
        for (start, end, width, name), length in zip(ARM_LINKS, longest):
            u = at[s][end] - at[s][start]
            u = u / np.linalg.norm(u)
            v = np.cross(u, (0.0, 0.0, 1.0) if abs(u[2]) < 0.9 else (1.0, 0.0, 0.0))
            v /= np.linalg.norm(v)
            here.append((0.5 * (at[s][start] + at[s][end]), np.column_stack([u, v, np.cross(u, v)]),
                         np.array((0.5 * length + width, width, width)), name))
        for c, R, h, name in here:
            for k in range(len(boxes.names)):
                # boxes whose bounding spheres are apart cannot overlap (skipped for speed)
                if np.linalg.norm(c - boxes.centers[k]) > np.linalg.norm(h) + np.linalg.norm(boxes.halves[k]) + 1e-6:
                    continue
                if not _separated(c, R, h, boxes.centers[k], boxes.rotations[k], boxes.halves[k]):
                    return (f"{label}: the {name} would hit {boxes.names[k]} with the TCP at "
                            f"{_xyz(T_tcp[s][:3, 3])}, t = {times[s]:.2f} s")
    return None


def test_the_collision_check_of_a_move_is_the_plain_test_sample_by_sample():
    """check_move (samples, parts, links and boxes at once, broad phases) reports what the
    plain test finds first: the elbow or wrist near the table, the dip, a part under the
    table, the earliest sample, part and box that overlap, or nothing; on random joint moves
    among random cubes and boxes (open and target boxes, with and without a carried cube);
    every kind of outcome occurs."""
    kin = CrsKinematics()
    rng = np.random.default_rng(9)
    q_down = kin.ik_tcp(grasp_pose_down(0.45, 0.0, 0.15, 0.0), HOME_Q)[0]
    swing = np.array((0.0, 0.0, 0.0, 0.0, 1.0, 0.0))       # the tool swings through pointing down
    low = next(q for q in rng.uniform(LIMITS.q_min_rad, LIMITS.q_max_rad, (4000, 6))
               if 0.0 < kin.fk_all(q)[4, 2, 3] < 0.04)      # the wrist centre near the table
    seen = set()
    for trial in range(42):
        n = 6
        cubes = np.column_stack([rng.uniform(0.25, 0.6, n), rng.uniform(-0.35, 0.35, n),
                                 HALF + SIZE * rng.integers(0, 4, n)])
        box = BoxObstacle(tuple(rng.uniform((0.25, -0.35), (0.6, 0.35))), float(rng.uniform(-3, 3)))
        obstacles = Obstacles(cubes, rng.uniform(-3, 3, n), SIZE, (box,))
        boxes = static_boxes(obstacles, box if trial % 2 else None)
        ends = [kin.ik_tcp(grasp_pose_down(*rng.uniform((0.25, -0.35, -0.01), (0.6, 0.35, 0.2)),
                                           rng.uniform(-3, 3)), HOME_Q) for _ in range(2)]
        if trial == 40:
            ends = [[q_down - swing], [q_down + swing]]
        if trial == 41:
            ends = [[q_down], [low]]
        if not ends[0] or not ends[1]:
            continue
        q_a, q_b = ends[0][0], ends[1][0]
        points = tuple(rest_to_rest(q_a, q_b, LIMITS))
        carried = (np.eye(4), HALF) if trial % 3 == 0 else None
        sag = trial % 4 == 0
        failure = check_move(kin, LIMITS, "move", q_a, points, boxes, 0.06, carried, 0.0, sag)
        want = _reference_check(kin, "move", q_a, points, boxes, 0.06, carried, 0.0, sag)
        assert (None if failure is None else failure.message) == want, trial
        seen.add(None if want is None else next(w for w in ("come within", "dip", "touch the table", "hit")
                                                 if w in want))
    assert seen == {None, "come within", "dip", "touch the table", "hit"}, seen


# ------------------------------------------------------------------------------------------
# whole plans: the batched planner against the one-by-one references
# ------------------------------------------------------------------------------------------

def _requests():
    """A cube beside others into a box (planned), one beside a box wall (the narrow opening),
    one inside a box that is not the target (every configuration collides), one out of reach."""
    box = BoxObstacle((0.33, 0.33), 1.5708)
    cubes = np.array([(0.45, 0.0, HALF), (0.45, 0.05, HALF), (0.5, -0.04, HALF), (0.45, 0.0, 3 * HALF)])
    yield PickRequest((0.45, 0.0, 3 * HALF), 0.3, (0.33, 0.33, 0.005 + HALF), 0.3, 0.21), \
        Obstacles(cubes, np.zeros(4), SIZE, (box,))
    cube = (0.48, -0.12, HALF)
    yield PickRequest(cube, 0.5 * math.pi, (0.33, 0.33, 0.005 + HALF), 0.5 * math.pi, 0.21), \
        Obstacles(np.array([cube, (0.44, -0.12, HALF)]), np.zeros(2), SIZE,
                  (BoxObstacle((0.55, 0.0), 0.0), box))
    yield PickRequest((0.33, 0.33, 0.005 + HALF), 0.0, (0.45, -0.2, HALF), 0.0, 0.2), \
        Obstacles(np.zeros((0, 3)), np.zeros(0), SIZE, (box,))
    yield PickRequest((0.9, 0.0, HALF), 0.0, (0.33, 0.33, 0.005 + HALF), 0.0, 0.2), \
        Obstacles(np.zeros((0, 3)), np.zeros(0), SIZE, (box,))


def _plan(planner, request, obstacles, q0):
    try:
        return planner.plan_pick_and_place(request, q0, obstacles=obstacles)
    except Unreachable as error:
        return str(error)


def test_a_plan_is_the_plan_of_the_one_by_one_references(monkeypatch):
    """plan_pick_and_place with the batched following and timing gives the segments (labels,
    notes, points bitwise) and the Unreachable messages it gives when every path is followed
    start by start and timed alone by the plain one-path algorithm."""
    planner = MotionPlanner()
    q0 = planner.plan_photo(HOME_Q).q_end
    cases = list(_requests())
    batched = [_plan(planner, request, obstacles, q0) for request, obstacles in cases]
    monkeypatch.setattr(planner_module, "follow_many",
                        lambda starts, path: [_follow_alone(q, path) for q in starts])
    monkeypatch.setattr(planner_module, "time_parameterize_many",
                        lambda paths, lim: [_reference_timing(qs, lim) for qs in paths])
    alone = [_plan(planner, request, obstacles, q0) for request, obstacles in cases]
    assert [type(a) for a in batched] == [list, list, str, str]
    for a, b in zip(batched, alone):
        if isinstance(a, str):
            assert a == b
            continue
        assert [(s.kind, s.label, s.note, s.duration_s) for s in a] == \
            [(s.kind, s.label, s.note, s.duration_s) for s in b]
        assert all(_same_points(s.points, t.points) for s, t in zip(a, b))


def _follow_alone(q, path):
    try:
        return follow(q, path), None
    except _PathFailure as error:
        return follow(q, path, partial=True), error


def test_orientation_levels_built_on_use_are_the_listed_ones():
    """place_option_levels gives level by level what place_options lists (the same matrices
    and notes), in any order of use."""
    rng = np.random.default_rng(2)
    for _ in range(10):
        yaw, place, tilt = rng.uniform(-4, 4), rng.uniform(-0.6, 0.6, 3), rng.uniform(0.0, 0.8)
        listed, levels = place_options(yaw, place, tilt), place_option_levels(yaw, place, tilt)
        assert len(levels) == len(listed)
        for k in rng.permutation(len(listed)):
            assert [n for _, n in levels[k]] == [n for _, n in listed[k]]
            assert all(np.array_equal(a, b) for (a, _), (b, _) in zip(levels[k], listed[k]))
