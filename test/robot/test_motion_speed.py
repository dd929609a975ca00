"""The motion planner's fast paths against their references (cube_sorter_robot.motion): the
vectorised path following against the waypoint-by-waypoint one, the lazily timed candidates
against timing them all, the duration bound, the collision samples. Plain pytest, no ROS."""
import math

import numpy as np
import pytest

from cube_sorter_robot.kinematics import CrsKinematics, grasp_pose_down
from cube_sorter_robot.motion import (COLLISION_LEVER_ARM_M, COLLISION_STEP_M, BoxObstacle,
                                      MotionPlanner, Obstacles, PickRequest, Unreachable,
                                      time_parameterize)
from cube_sorter_robot.motion.collision import sample_move
from cube_sorter_robot.motion.paths import (_PathFailure, follow, follow_stepwise, line_poses,
                                            transfer_poses, _rot_down)
from cube_sorter_robot.motion.timing import path_time_lower_bound
from cube_sorter_robot.trajectory import JointLimits

SIZE = 0.04
HALF = 0.5 * SIZE
HOME_Q = np.deg2rad((0.0, 0.0, -45.0, 0.0, -45.0, 0.0))
LIMITS = JointLimits.a465(0.95)


def _outcome(function, q_first, path):
    try:
        return "ok", np.array(function(q_first, path))
    except _PathFailure as error:
        return "fail", (error.failure.phase, error.failure.message, error.failure.out_of_reach)


def _paths(kin, rng, count):
    """Straight vertical lines and transfers at random places, some leaving the reach."""
    for _ in range(count):
        radius = rng.uniform(0.2, 0.75)
        azimuth = rng.uniform(-2.5, 2.5)
        yaw = rng.uniform(-math.pi, math.pi)
        xyz = (radius * math.cos(azimuth), radius * math.sin(azimuth), rng.uniform(0.02, 0.3))
        T_from = grasp_pose_down(*xyz, yaw)
        T_to = T_from.copy()
        T_to[2, 3] += rng.uniform(0.05, 0.6)
        yield line_poses(kin, T_from, T_to, "lift", 0.02)
        place = np.array((rng.uniform(-0.5, 0.5), rng.uniform(-0.6, 0.6), 0.1))
        T_tcp_cube = np.eye(4)
        yield transfer_poses(kin, _rot_down(yaw), _rot_down(yaw + rng.uniform(-2, 2)),
                             T_tcp_cube, np.array(xyz), place, rng.uniform(0.1, 0.4), 0.02)


def test_follow_is_the_stepwise_follow():
    """From every IK solution of the first pose, the vectorised follow gives the stepwise
    joint path (to rounding), or the same failure (phase, message, out of reach); with
    ``partial`` the same path up to where the branch ends."""
    kin = CrsKinematics()
    rng = np.random.default_rng(3)
    kinds = {"ok": 0, "fail": 0, "out_of_reach": 0}
    for path in _paths(kin, rng, 60):
        for q_first in kin.ik_tcp(path.poses[0]):
            a = _outcome(follow_stepwise, q_first, path)
            b = _outcome(follow, q_first, path)
            assert a[0] == b[0]
            kinds[a[0]] += 1
            if a[0] == "ok":
                assert a[1].shape == b[1].shape
                assert np.max(np.abs(a[1] - b[1])) < 1e-9
            else:
                assert a[1] == b[1]
                kinds["out_of_reach"] += a[1][2]
            # partial: as far as the branch goes (all of it when it goes all the way)
            c = np.array(follow_stepwise(q_first, path, partial=True))
            d = np.array(follow(q_first, path, partial=True))
            assert c.shape == d.shape and np.max(np.abs(c - d)) < 1e-9
            assert (len(c) == len(path.poses)) == (a[0] == "ok") and len(c) >= 1
    # both outcomes, and both kinds of failure, occurred
    assert kinds["ok"] >= 100 and kinds["fail"] - kinds["out_of_reach"] >= 10
    assert kinds["out_of_reach"] >= 10


def _random_path(rng, max_points: int) -> list:
    """A smooth random joint path of 2 .. max_points - 1 waypoints, from rng."""
    n = int(rng.integers(2, max_points))
    s = np.linspace(0.0, 1.0, n)[:, None]
    c = rng.normal(size=(3, 6)) * rng.uniform(0.02, 2.0)
    return list(c[0] * s + c[1] * s ** 2 + 0.2 * c[2] * np.sin(3.0 * s))


def test_the_duration_bound_is_below_the_timed_duration():
    rng = np.random.default_rng(4)
    for _ in range(200):
        qs = _random_path(rng, 50)
        points = time_parameterize(qs, LIMITS)
        assert path_time_lower_bound(qs, LIMITS) <= points[-1].time_s
        assert path_time_lower_bound(qs, LIMITS) > 0.0
    assert path_time_lower_bound([np.zeros(6)], LIMITS) == 0.0


def _scenes():
    """(request, obstacles, fewest collision checks): a tower in front of the box (three
    cubes high: planned), a cube 45 mm from a box wall (the wide opening collides in every
    configuration, the narrow one is planned), a cube inside a box that is not the target
    (every configuration collides: Unreachable)."""
    box = BoxObstacle((0.4635, -0.2667), -1.707)
    tower = np.array([(0.305, -0.213, HALF + SIZE * k) for k in range(3)])
    yield (PickRequest((0.3634, 0.1892, HALF + 9 * SIZE), 3.013, (0.4635, -0.2667, 0.08), 3.013,
                       0.45), Obstacles(tower, np.zeros(3), SIZE, (box,)), 1)
    target = BoxObstacle((0.33, 0.33), 1.5708)
    cube = (0.48, -0.12, HALF)
    yield (PickRequest(cube, 0.5 * math.pi, (0.33, 0.33, 0.005 + HALF), 0.5 * math.pi, 0.21),
           Obstacles(np.array([cube, (0.44, -0.12, HALF)]), np.zeros(2), SIZE,
                     (BoxObstacle((0.55, 0.0), 0.0), target)), 2)
    wall_box = BoxObstacle((0.4, 0.3), 0.0)
    yield (PickRequest((0.4 + 0.07 - HALF - 0.006, 0.3, 0.005 + HALF), 0.0, (0.45, 0.0, HALF),
                       0.0, 0.2), Obstacles(np.zeros((0, 3)), np.zeros(0), SIZE, (wall_box,)), 2)


@pytest.mark.parametrize("scene", list(range(3)))
def test_lazy_timing_chooses_what_timing_every_candidate_chooses(scene, monkeypatch):
    """Timing the candidates only when their turn may have come (under a lower bound of their
    duration) checks them in the order sorting them all by duration gives: the same motion
    as with a bound of zero (every candidate timed before the first check), and the same
    collisions counted."""
    request, obstacles, fewest_checks = list(_scenes())[scene]
    planner = MotionPlanner()
    start = planner.plan_photo(HOME_Q).q_end
    checks = []
    original_check = MotionPlanner._check_candidate

    def counting(self, plan, *args):
        checks.append(plan.order)
        return original_check(self, plan, *args)

    monkeypatch.setattr(MotionPlanner, "_check_candidate", counting)

    def plan():
        checks.clear()
        try:
            return planner.plan_pick_and_place(request, start, obstacles=obstacles), list(checks)
        except Unreachable as error:
            return str(error), list(checks)

    lazy, lazy_checks = plan()
    monkeypatch.setattr(MotionPlanner, "_duration_bound", lambda self, *args: 0.0)
    eager, eager_checks = plan()
    assert lazy_checks == eager_checks and len(lazy_checks) >= fewest_checks
    assert type(lazy) is type(eager)
    if isinstance(lazy, str):
        assert lazy == eager                          # the same collision reported
        return
    for a, b in zip(lazy, eager):
        assert a.label == b.label and a.duration_s == b.duration_s
        assert all(np.array_equal(p.positions_rad, q.positions_rad)
                   for p, q in zip(a.points, b.points))


def test_collision_samples_are_as_dense_as_the_step_asks():
    """sample_move: per point, ceil(largest joint step * lever arm / COLLISION_STEP_M)
    samples evenly in time up to it (the resolution the checks rely on)."""
    planner = MotionPlanner()
    segment = planner.plan_joint_move(HOME_Q, HOME_Q + np.array([1.0, 0.3, -0.2, 0.5, 0.4, 2.0]),
                                      "move", check_collisions=False)
    times, qs = sample_move(HOME_Q, segment.points, planner.validation_limits)
    expected = [0.0]
    previous_t, previous_q = 0.0, HOME_Q
    for point in segment.points:
        n = max(1, math.ceil(np.max(np.abs(point.positions_rad - previous_q))
                             * COLLISION_LEVER_ARM_M / COLLISION_STEP_M))
        expected += [previous_t + (point.time_s - previous_t) * (k / n) for k in range(1, n + 1)]
        previous_t, previous_q = point.time_s, point.positions_rad
    assert np.array_equal(times, np.array(expected))
    assert np.allclose(qs[0], HOME_Q) and np.allclose(qs[-1], segment.q_end)
    tcp = np.array([planner.kinematics.fk_tcp(q)[:3, 3] for q in qs])
    assert np.max(np.linalg.norm(np.diff(tcp, axis=0), axis=1)) < 2.0 * COLLISION_STEP_M


def test_a_timed_path_run_backwards_is_the_reversed_path_timed():
    """reversed_timing: from the last waypoint back to the first, within the limits robot_node
    validates against (tolerance 0), through the same waypoints, and as long as
    time_parameterize of the reversed waypoints (to its own rounding sensitivity)."""
    from cube_sorter_robot.motion.timing import reversed_timing
    from cube_sorter_robot.trajectory import Trajectory

    rng = np.random.default_rng(8)
    wide = JointLimits(np.full(6, -50.0), np.full(6, 50.0), LIMITS.v_max_rad_s, LIMITS.a_max_rad_s2)
    for _ in range(100):
        qs = _random_path(rng, 40)
        forward = time_parameterize(qs, LIMITS)
        backward = reversed_timing(qs[0], forward)
        Trajectory.build(backward, qs[-1], wide, tolerance=0.0)
        assert np.array_equal(backward[-1].positions_rad, qs[0])
        assert np.allclose([p.positions_rad for p in backward], qs[-2::-1], atol=0.0)
        assert np.all(backward[-1].velocities_rad_s == 0.0)
        again = time_parameterize(qs[::-1], LIMITS)
        assert backward[-1].time_s == pytest.approx(again[-1].time_s, rel=0.01)
        assert backward[-1].time_s == pytest.approx(forward[-1].time_s, rel=1e-12)
    assert reversed_timing(np.zeros(6), []) == []
