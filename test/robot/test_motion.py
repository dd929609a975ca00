"""The motion planner for one cube (cube_sorter_robot.motion): plain pytest, no ROS.

Frames: base_link, metres, radians. The standard case picks a cube lying on the table 0.45 m in
front of the arm and puts it into a box at (0.33, 0.33), starting from the photo pose, with a
neighbour cube and the box as obstacles. Every move is checked the way robot_node checks it:
``Trajectory.build(points, q_start, JointLimits.a465(), tolerance=0.0)``.
"""
import math
from pathlib import Path

import numpy as np
import pytest

from cube_sorter_robot.motion import (
    CLOSE_SQUEEZE_M,
    OBSTACLE_BOX,
    OBSTACLE_CUBE,
    FINGER_ROOT_Z_M,
    FINGER_THICKNESS_M,
    FINGER_TIP_Z_M,
    FINGER_WIDTH_M,
    MAX_JOINT_STEP_RAD,
    PALM_HALF_SIZE_M,
    BoxObstacle,
    MotionConfig,
    MotionPlanner,
    Obstacles,
    PickRequest,
    Segment,
    Unreachable,
    _obb_separated,
    time_parameterize,
)
from cube_sorter_robot.motion.collision import arm_frames
from cube_sorter_robot import mjcf
from cube_sorter_robot.kinematics import CrsKinematics
from cube_sorter_robot.scene import load_scene
from cube_sorter_robot.trajectory import (JointLimits, Trajectory, rest_to_rest,
                                          through_waypoints)

FULL = JointLimits.a465()
HOME_Q = np.deg2rad((0.0, 0.0, -45.0, 0.0, -45.0, 0.0))
SIZE = 0.04
HALF = 0.5 * SIZE
CUBE = (0.45, 0.0, HALF)
YAW = 0.3
BOX = BoxObstacle((0.33, 0.33), 1.5708)              # floor top at z = 0.005
PLACE = (0.33, 0.33, 0.005 + HALF)
TRANSFER_Z = 0.21
LABELS = ["approach", "open", "descend", "close", "lift", "transfer", "lower", "open", "retreat"]


def _request(**changes) -> PickRequest:
    fields = dict(cube_center_m=CUBE, finger_yaw_rad=YAW, place_center_m=PLACE,
                  place_finger_yaw_rad=YAW, transfer_center_z_m=TRANSFER_Z)
    fields.update(changes)
    return PickRequest(**fields)


def _obstacles(*extra_cubes, boxes=(BOX,)) -> Obstacles:
    cubes = [CUBE, (0.45, 0.09, HALF)] + list(extra_cubes)   # the cube itself is recognised
    return Obstacles(np.array(cubes), np.zeros(len(cubes)), SIZE, boxes)


@pytest.fixture(scope="module")
def planner() -> MotionPlanner:
    return MotionPlanner(obstacles=_obstacles())


@pytest.fixture(scope="module")
def photo_q(planner) -> np.ndarray:
    return planner.plan_photo(HOME_Q).q_end


@pytest.fixture(scope="module")
def segments(planner, photo_q) -> list[Segment]:
    return planner.plan_pick_and_place(_request(), photo_q)


def _by_label(segments, label) -> Segment:
    return next(s for s in segments if s.label == label)


def _start_of(segments, label, q_start) -> np.ndarray:
    q = q_start
    for s in segments:
        if s.label == label:
            return q
        q = s.q_end
    raise KeyError(label)


def _sampled_tcp(planner, segments, label, q_start, n=300):
    """TCP poses (n, 4, 4) along the executed Hermite trajectory of one move."""
    seg = _by_label(segments, label)
    traj = Trajectory.build(seg.points, _start_of(segments, label, q_start), FULL, tolerance=0.0)
    times = np.linspace(0.0, traj.duration_s, n)
    return np.array([planner.kinematics.fk_tcp(traj.sample(t)[0]) for t in times])


# ------------------------------------------------------------------ the standard pick-and-place
def test_segments_come_in_order_and_each_move_passes_robot_node_validation(segments, photo_q):
    assert [s.label for s in segments] == LABELS
    q = photo_q
    for seg in segments:
        if seg.kind == "move":
            assert seg.points and seg.points[0].time_s > 0.0        # the start is not a point
            traj = Trajectory.build(seg.points, q, FULL, tolerance=0.0)
            assert traj.duration_s == pytest.approx(seg.duration_s)
            assert np.array_equal(seg.points[-1].positions_rad, seg.q_end)
            assert np.allclose(seg.points[-1].velocities_rad_s, 0.0)
        else:
            assert np.array_equal(seg.q_end, q) and seg.duration_s > 0.0
        q = seg.q_end
    openings = [s.opening_m for s in segments if s.kind == "gripper"]
    assert openings == [0.065, pytest.approx(SIZE - CLOSE_SQUEEZE_M), 0.065]


def test_moves_end_where_they_should(planner, segments):
    fk = planner.kinematics.fk_tcp
    grasp = fk(_by_label(segments, "descend").q_end)
    assert np.allclose(grasp[:3, 3], CUBE, atol=1e-4)                # TCP at the cube centre
    assert np.allclose(grasp[:3, 2], (0.0, 0.0, -1.0), atol=1e-9)    # pointing down
    finger_axis = np.array((math.cos(YAW), math.sin(YAW), 0.0))
    assert abs(grasp[:3, 0] @ finger_axis) == pytest.approx(1.0)     # yaw or yaw + pi
    for label in ("approach", "lift"):
        above = fk(_by_label(segments, label).q_end)[:3, 3]
        assert np.allclose(above, (CUBE[0], CUBE[1], TRANSFER_Z), atol=1e-4)
    above_place = fk(_by_label(segments, "transfer").q_end)[:3, 3]
    assert np.allclose(above_place, (PLACE[0], PLACE[1], TRANSFER_Z), atol=1e-4)
    release = fk(_by_label(segments, "lower").q_end)
    # the cube's bottom 2 mm above its resting height (on the box floor at z = 0.005)
    assert np.allclose(release[:3, 3], (PLACE[0], PLACE[1], PLACE[2] + 0.002), atol=1e-4)
    assert np.allclose(release[:3, 2], (0.0, 0.0, -1.0), atol=1e-9)
    retreat = fk(_by_label(segments, "retreat").q_end)[:3, 3]
    assert np.allclose(retreat, (PLACE[0], PLACE[1], TRANSFER_Z), atol=1e-4)


@pytest.mark.parametrize("label, xy", [("descend", CUBE[:2]), ("lift", CUBE[:2]),
                                       ("lower", PLACE[:2]), ("retreat", PLACE[:2])])
def test_vertical_segments_are_straight_lines(planner, segments, photo_q, label, xy):
    tcp = _sampled_tcp(planner, segments, label, photo_q)
    deviation = np.linalg.norm(tcp[:, :2, 3] - np.array(xy), axis=1)
    assert np.max(deviation) < 0.002
    z = tcp[:, 2, 3]
    going_up = label in ("lift", "retreat")
    assert np.all(np.diff(z) > -1e-5) if going_up else np.all(np.diff(z) < 1e-5)
    assert np.max(np.abs(tcp[:, 2, 2] + 1.0)) < 1e-3                 # still pointing down


def test_transfer_stays_at_the_transfer_height(planner, segments, photo_q):
    tcp = _sampled_tcp(planner, segments, "transfer", photo_q)
    assert np.max(np.abs(tcp[:, 2, 3] - TRANSFER_Z)) < 0.005
    # the carried cube, fixed in the fingers since the grasp, never sinks below that height
    T_tcp_cube = np.linalg.inv(planner.kinematics.fk_tcp(_by_label(segments, "descend").q_end))
    T_tcp_cube = T_tcp_cube @ np.vstack((np.column_stack((np.eye(3), CUBE)), (0, 0, 0, 1)))
    cube_z = np.einsum("nij,j->ni", tcp, T_tcp_cube[:, 3])[:, 2]
    assert np.min(cube_z) > TRANSFER_Z - 0.001
    radius = np.linalg.norm(tcp[:, :2, 3], axis=1)                  # no shortcut past the base
    assert np.min(radius) >= min(math.hypot(*CUBE[:2]), math.hypot(*PLACE[:2])) - 0.002


def test_cartesian_segments_keep_their_branch_and_pass_through_waypoints(segments):
    for label in ("descend", "lift", "transfer", "lower", "retreat"):
        seg = _by_label(segments, label)
        q = np.array([p.positions_rad for p in seg.points])
        assert np.max(np.abs(np.diff(q, axis=0))) <= MAX_JOINT_STEP_RAD
        interior = [np.linalg.norm(p.velocities_rad_s) for p in seg.points[:-1]]
        assert min(interior) > 1e-3                        # the arm does not stop at waypoints
    # the wrist keeps its sign (no flip) from the grasp to the release
    q5 = [p.positions_rad[4] for label in ("lift", "transfer", "lower")
          for p in _by_label(segments, label).points]
    assert np.all(np.sign(q5) == np.sign(q5[0]))


def test_planning_is_deterministic(planner, photo_q, segments):
    again = planner.plan_pick_and_place(_request(), photo_q)
    for a, b in zip(segments, again):
        assert (a.kind, a.label, a.opening_m, a.duration_s) == (b.kind, b.label, b.opening_m,
                                                                b.duration_s)
        assert np.array_equal(a.q_end, b.q_end)
        for p, r in zip(a.points, b.points):
            assert p.time_s == r.time_s and np.array_equal(p.positions_rad, r.positions_rad)
            assert np.array_equal(p.velocities_rad_s, r.velocities_rad_s)


def test_a_cube_stacked_on_another_is_picked_with_the_fingertips_above_the_lower_cube():
    lower, upper = (0.5, -0.1, HALF), (0.5, -0.1, 3 * HALF)
    planner = MotionPlanner(obstacles=Obstacles(np.array([lower, upper]), np.zeros(2), SIZE))
    segs = planner.plan_pick_and_place(_request(cube_center_m=upper, finger_yaw_rad=0.0),
                                       HOME_Q)
    grasp = planner.kinematics.fk_tcp(_by_label(segs, "descend").q_end)
    assert np.allclose(grasp[:3, 3], upper, atol=1e-4)
    # A TCP 15 mm below the centre puts the fingertips 2.5 mm below the lower cube's top: the
    # open fingers pass beside it, the closed ones would squeeze it too (from the lift on).
    low = MotionPlanner(config=MotionConfig(grasp_height_offset_m=-0.015),
                        obstacles=planner.obstacles)
    with pytest.raises(Unreachable, match=r"lift: the finger .* the cube at \(0\.500, -0\.100, "
                                          r"0\.020\)") as info:
        low.plan_pick_and_place(_request(cube_center_m=upper, finger_yaw_rad=0.0), HOME_Q)
    assert info.value.phase == "lift"
    assert info.value.blocked_by_cube and info.value.obstacle_kind == OBSTACLE_CUBE
    assert not info.value.out_of_reach


def test_fingertips_below_the_table_are_refused(photo_q):
    # a TCP 10 mm below the centre of a cube on the table: the fingertips 2.5 mm under z = 0
    planner = MotionPlanner(config=MotionConfig(grasp_height_offset_m=-0.01))
    with pytest.raises(Unreachable, match=r"descend: the finger .* would touch the table") as info:
        planner.plan_pick_and_place(_request(), photo_q)
    assert info.value.phase == "descend"


# ------------------------------------------------------------------ reach, yaw, tilt
@pytest.mark.parametrize("x", [0.75, 0.2])
def test_a_cube_out_of_reach_is_reported_with_the_phase(planner, photo_q, x):
    with pytest.raises(Unreachable, match=rf"^grasp of the cube at \({x:.3f}, 0\.000, 0\.020\): "
                                          "no IK solution") as info:
        planner.plan_pick_and_place(_request(cube_center_m=(x, 0.0, HALF)), photo_q)
    assert info.value.phase == "grasp"
    assert isinstance(info.value, ValueError)
    assert info.value.out_of_reach and not info.value.blocked_by_cube


def test_a_place_out_of_reach_is_reported_with_the_phase(photo_q):
    planner = MotionPlanner()
    with pytest.raises(Unreachable, match=r"^place at \(0\.710, 0\.100, 0\.020\): no IK solution "
                                          r"pointing down or tilted within 0\.35 rad") as info:
        planner.plan_pick_and_place(_request(place_center_m=(0.71, 0.10, HALF)), photo_q)
    assert info.value.phase == "place"
    assert info.value.out_of_reach


def test_the_yaw_plus_pi_grip_is_used_when_the_yaw_needs_joint_6_beyond_its_limit():
    # A wrist that turns less: joint 4 within +-0.5 rad (no wrist flip), joint 6 within +-1.6.
    q_min, q_max = CrsKinematics().q_min.copy(), CrsKinematics().q_max.copy()
    q_min[3], q_max[3], q_min[5], q_max[5] = -0.5, 0.5, -1.6, 1.6
    kinematics = CrsKinematics(q_min_rad=q_min, q_max_rad=q_max)
    yaw = 0.3
    assert not kinematics.ik_down(*CUBE, yaw)                   # the yaw itself is out of range
    assert kinematics.ik_down(*CUBE, yaw + math.pi)
    planner = MotionPlanner(kinematics=kinematics)
    q_start = np.array((0.0, -0.5, -1.5, 0.0, -1.1, 0.0))
    segs = planner.plan_pick_and_place(_request(place_center_m=(0.4, 0.2, HALF)), q_start)
    grasp = kinematics.fk_tcp(_by_label(segs, "descend").q_end)
    assert np.allclose(grasp[:3, 0], -np.array((math.cos(yaw), math.sin(yaw), 0.0)), atol=1e-9)
    assert np.allclose(grasp[:3, 3], CUBE, atol=1e-4)
    q = q_start
    for seg in segs:
        if seg.kind == "move":
            Trajectory.build(seg.points, q, FULL, tolerance=0.0)
            assert all(q_min[5] <= p.positions_rad[5] <= q_max[5] for p in seg.points)
        q = seg.q_end


def _first_radius_out_of_down_reach(kinematics, y, z, yaws):
    for r in np.arange(0.58, 0.72, 0.005):
        if not any(kinematics.ik_down(r, y, z, yaw) for yaw in yaws):
            return float(r)
    raise AssertionError("the arm reaches everywhere pointing down?")


def test_a_place_beyond_the_down_reach_is_made_with_a_small_tilt(photo_q):
    planner = MotionPlanner()
    kinematics = planner.kinematics
    x = _first_radius_out_of_down_reach(kinematics, 0.1, HALF + 0.002, (YAW, YAW + math.pi)) + 0.01
    place = (x, 0.1, HALF)
    segs = planner.plan_pick_and_place(_request(place_center_m=place), photo_q)
    lower = _by_label(segs, "lower")
    assert "tilted" in lower.note and "place" in lower.note
    release = kinematics.fk_tcp(lower.q_end)
    tilt = math.acos(-release[2, 2])
    assert 0.0 < tilt <= 0.35 + 1e-9
    # the cube's centre above the place: the TCP is at the centre for a centred grasp
    assert np.allclose(release[:2, 3], place[:2], atol=1e-4)
    assert release[2, 3] > HALF                                 # dropped from a little higher
    q = photo_q
    for seg in segs:
        if seg.kind == "move":
            Trajectory.build(seg.points, q, FULL, tolerance=0.0)
        q = seg.q_end
    # the grasp itself still points down
    assert np.allclose(kinematics.fk_tcp(_by_label(segs, "descend").q_end)[:3, 2], (0, 0, -1))


def test_a_cube_beyond_the_down_reach_is_gripped_with_the_tool_tilted_about_the_finger_axis():
    planner = MotionPlanner()
    yaw = 0.5 * math.pi                               # fingers tangential: the tilt is radial
    x = _first_radius_out_of_down_reach(planner.kinematics, 0.0, HALF, (yaw, yaw + math.pi)) + 0.01
    segs = planner.plan_pick_and_place(_request(cube_center_m=(x, 0.0, HALF), finger_yaw_rad=yaw,
                                                place_center_m=(0.45, 0.1, HALF)), HOME_Q)
    descend = _by_label(segs, "descend")
    assert "tilted" in descend.note and "finger axis" in descend.note
    grasp = planner.kinematics.fk_tcp(descend.q_end)
    assert np.allclose(grasp[:3, 3], (x, 0.0, HALF), atol=1e-4)
    assert 0.0 < math.acos(-grasp[2, 2]) <= 0.35 + 1e-9
    assert abs(grasp[2, 0]) < 1e-9                   # the finger axis horizontal: pads vertical


# ------------------------------------------------------------------ collisions
def test_a_neighbour_beside_the_fingers_is_fine_but_a_stack_under_the_palm_is_not(photo_q):
    # One cube 45 mm across the finger axis (yaw 0): the fingers and the palm clear it.
    beside = [(0.45, 0.045, HALF)]
    planner = MotionPlanner(obstacles=_obstacles(*beside))
    planner.plan_pick_and_place(_request(finger_yaw_rad=0.0), photo_q)
    # Stacked three high there, the palm (60 mm above the TCP) comes down onto it.
    stack = beside + [(0.45, 0.045, 3 * HALF), (0.45, 0.045, 5 * HALF)]
    planner.obstacles = _obstacles(*stack)
    with pytest.raises(Unreachable, match=r"descend: the palm would hit the cube at \(0\.450, "
                                          r"0\.045, 0\.100\)") as info:
        planner.plan_pick_and_place(_request(finger_yaw_rad=0.0), photo_q)
    assert info.value.phase == "descend"


def test_the_fingers_must_not_go_through_the_target_box_wall():
    box = BoxObstacle((0.45, 0.2), 0.0)                         # inner 0.14 x 0.14
    near_wall = (0.45 + 0.05, 0.2, 0.005 + HALF)                # cube face on the +x wall
    planner = MotionPlanner(obstacles=Obstacles(boxes=(box,)))
    request = _request(cube_center_m=(0.45, -0.1, HALF), place_center_m=near_wall)
    # fingers along x: the outer finger would be inside the +x wall
    with pytest.raises(Unreachable, match=r"lower: the finger .* the wall of the box at "
                                          r"\(0\.450, 0\.200\)") as info:
        planner.plan_pick_and_place(
            PickRequest(**{**request.__dict__, "finger_yaw_rad": 0.0,
                           "place_finger_yaw_rad": 0.0}), HOME_Q)
    assert info.value.phase == "lower"
    assert info.value.obstacle_kind == OBSTACLE_BOX and not info.value.blocked_by_cube
    # fingers along y: they stay inside; the cube touches the wall but does not enter it
    segs = planner.plan_pick_and_place(
        PickRequest(**{**request.__dict__, "finger_yaw_rad": 0.5 * math.pi,
                       "place_finger_yaw_rad": 0.5 * math.pi}), HOME_Q)
    release = planner.kinematics.fk_tcp(_by_label(segs, "lower").q_end)
    assert np.allclose(release[:3, 3], (near_wall[0], near_wall[1], near_wall[2] + 0.002),
                       atol=1e-4)


def test_a_transfer_lower_than_another_box_hits_it():
    boxes = (BoxObstacle((0.45, 0.08), 0.0), BoxObstacle((0.45, 0.27), 0.0))
    planner = MotionPlanner(config=MotionConfig(approach_clearance_m=0.01),
                            obstacles=Obstacles(boxes=boxes))
    request = _request(cube_center_m=(0.45, -0.1, HALF), finger_yaw_rad=0.0,
                       place_center_m=(0.45, 0.27, 0.005 + HALF), place_finger_yaw_rad=0.0,
                       transfer_center_z_m=0.05)
    with pytest.raises(Unreachable, match=r"transfer: .* the box at \(0\.450, 0\.080\)") as info:
        planner.plan_pick_and_place(request, HOME_Q)
    assert info.value.phase == "transfer"
    # carried high enough it passes
    high = PickRequest(**{**request.__dict__, "transfer_center_z_m": 0.1})
    segs = planner.plan_pick_and_place(high, HOME_Q)
    assert [s.label for s in segs] == LABELS


def test_a_place_given_on_the_table_is_released_above_the_box_floor():
    # planner_node gives boxes at z = 0, so a place z of half a cube; the box floor is 5 mm
    planner = MotionPlanner(obstacles=Obstacles(boxes=(BOX,)))
    segs = planner.plan_pick_and_place(_request(place_center_m=(0.33, 0.33, HALF)), HOME_Q)
    release = planner.kinematics.fk_tcp(_by_label(segs, "lower").q_end)
    assert release[2, 3] == pytest.approx(BOX.floor_top_z_m + HALF + 0.002, abs=1e-4)


def test_separating_axis_test_of_oriented_boxes():
    def separated(cb, yaw_b=0.0):
        c, s = math.cos(yaw_b), math.sin(yaw_b)
        Rb = np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))
        return bool(_obb_separated(np.zeros((1, 3)), np.eye(3)[None], np.full((1, 3), 0.5),
                                   np.array([cb], float), Rb[None], np.full((1, 3), 0.5))[0])
    assert separated((1.01, 0.0, 0.0)) and not separated((0.99, 0.0, 0.0))
    assert not separated((1.2, 0.0, 0.0), math.pi / 4)             # a corner reaches 0.5
    assert separated((1.22, 0.0, 0.0), math.pi / 4)                 # 1.2071 - 0.5 = 0.7071
    assert separated((0.8, 0.8, 0.0), 0.0) is False and separated((1.01, 1.01, 0.0))


def test_the_gripper_model_matches_the_mujoco_gripper():
    assert FINGER_THICKNESS_M == pytest.approx(2 * mjcf._FINGER_HALF_THICKNESS_M
                                               + mjcf._PAD_THICKNESS_M)
    assert FINGER_WIDTH_M == pytest.approx(2 * mjcf._FINGER_HALF_WIDTH_M)
    assert FINGER_TIP_Z_M == pytest.approx(mjcf.PAD_HALF_HEIGHT_M)
    assert FINGER_ROOT_Z_M == pytest.approx(-(mjcf.TCP_OFFSET_M - mjcf._PALM_HEIGHT_M))
    assert PALM_HALF_SIZE_M[:2] == pytest.approx((mjcf._PALM_HALF_X_M, mjcf._PALM_HALF_Y_M))
    assert CrsKinematics().tool.T_flange_tcp[2, 3] == pytest.approx(mjcf.TCP_OFFSET_M)


def test_batched_forward_kinematics_matches_the_kinematics():
    planner = MotionPlanner()
    qs = np.random.default_rng(4).uniform(planner.limits.q_min_rad, planner.limits.q_max_rad,
                                          (20, 6))
    frames = arm_frames(planner.kinematics, qs)
    for q, T in zip(qs, frames["tcp"]):
        assert np.allclose(T, planner.kinematics.fk_tcp(q), atol=1e-12)
    for q, elbow, wrist in zip(qs, frames["elbow"], frames["wrist centre"]):
        all_frames = planner.kinematics.fk_all(q)
        assert np.allclose(elbow, all_frames[2][:3, 3]) and np.allclose(wrist, all_frames[4][:3, 3])


# ------------------------------------------------------------------ photo, joint moves, grip
@pytest.mark.parametrize("q1, expected", [(0.5, 2.9), (-0.5, -2.9), (2.95, 2.9)])
def test_photo_turns_joint_1_alone_to_the_nearer_photo_angle(q1, expected):
    planner = MotionPlanner()
    q_start = HOME_Q.copy()
    q_start[0] = q1
    seg = planner.plan_photo(q_start)
    assert seg.label == "photo" and seg.kind == "move"
    assert seg.q_end[0] == expected
    for point in seg.points:
        assert np.array_equal(point.positions_rad[1:], q_start[1:])
        assert np.all(point.velocities_rad_s[1:] == 0.0)
    Trajectory.build(seg.points, q_start, FULL, tolerance=0.0)
    assert planner.plan_photo(seg.q_end).points == ()           # already there: nothing to send


def test_joint_move_validates_its_goal():
    planner = MotionPlanner()
    seg = planner.plan_joint_move(HOME_Q, np.zeros(6), "home")
    assert seg.label == "home" and np.array_equal(seg.q_end, np.zeros(6))
    Trajectory.build(seg.points, HOME_Q, FULL, tolerance=0.0)
    with pytest.raises(ValueError, match="outside the joint limits"):
        planner.plan_joint_move(HOME_Q, np.full(6, 3.5), "home")
    with pytest.raises(ValueError, match="q_start"):
        planner.plan_joint_move(np.zeros(5), np.zeros(6), "home")


def test_expected_grip_width_is_the_cube_size():
    planner = MotionPlanner()
    assert planner.expected_grip_width_m(0.04) == 0.04
    with pytest.raises(ValueError):
        planner.expected_grip_width_m(0.0)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("changes, match", [
    (dict(cube_center_m=(0.45, float("nan"), 0.02)), "cube_center_m"),
    (dict(place_center_m=(0.3, 0.3)), "place_center_m"),
    (dict(finger_yaw_rad=float("inf")), "finger_yaw_rad"),
    (dict(cube_size_m=-0.04), "cube_size_m"),
    (dict(transfer_center_z_m=0.01), "transfer_center_z_m"),
])
def test_malformed_requests_are_refused_with_a_value_error(changes, match):
    with pytest.raises(ValueError, match=match) as info:
        _request(**changes)
    assert not isinstance(info.value, Unreachable)


@pytest.mark.parametrize("fields, match", [
    (dict(speed_scale=0.0), "speed_scale"),
    (dict(open_width_m=0.09), "open_width_m"),
    (dict(cartesian_step_m=0.0), "cartesian_step_m"),
    (dict(max_tilt_rad=-0.1), "max_tilt_rad"),
    (dict(photo_joint1_rad=()), "photo_joint1_rad"),
])
def test_bad_configurations_are_refused(fields, match):
    with pytest.raises(ValueError, match=match):
        MotionConfig(**fields)


def test_configurations_that_do_not_fit_the_cube_or_the_arm_are_refused():
    with pytest.raises(ValueError, match="photo_joint1_rad"):
        MotionPlanner(config=MotionConfig(photo_joint1_rad=(3.1,)))
    with pytest.raises(ValueError, match="grasp_height_offset_m"):
        MotionPlanner(config=MotionConfig(grasp_height_offset_m=0.02)).plan_pick_and_place(
            _request(), HOME_Q)
    with pytest.raises(ValueError, match="open_width_m"):
        MotionPlanner(config=MotionConfig(open_width_m=0.04)).plan_pick_and_place(
            _request(), HOME_Q)
    with pytest.raises(ValueError, match="cube yaws"):
        Obstacles(np.zeros((2, 3)), np.zeros(1))


# ------------------------------------------------------------------ time_parameterize
def _curved_path(rng, n):
    """A smooth joint path: a random line plus a random bend, n waypoints."""
    q0 = rng.uniform(-1.0, 1.0, 6)
    direction = rng.uniform(-0.8, 0.8, 6)
    bend = rng.uniform(-0.3, 0.3, 6)
    s = np.linspace(0.0, 1.0, n)
    return [q0 + direction * t + bend * math.sin(math.pi * t) for t in s]


def test_time_parameterize_stays_within_the_limits_and_does_not_stop_at_waypoints():
    rng = np.random.default_rng(11)
    lim = JointLimits.a465(0.95)
    for _ in range(40):
        n = int(rng.integers(3, 40))
        qs = _curved_path(rng, n)
        points = time_parameterize(qs, lim)
        assert len(points) == len(qs) - 1
        Trajectory.build(points, qs[0], FULL, tolerance=0.0)
        Trajectory.build(points, qs[0], lim, tolerance=0.0)   # within the scaled limits, too
        assert np.allclose(points[-1].velocities_rad_s, 0.0)
        assert all(np.linalg.norm(p.velocities_rad_s) > 0 for p in points[:-1])
        if n >= 12:     # finely sampled, as the planner's paths: faster than stopping at each
            assert points[-1].time_s < 0.8 * through_waypoints(qs, lim)[-1].time_s


def test_time_parameterize_of_a_straight_joint_line_is_near_the_time_optimal_move():
    lim = JointLimits.a465(0.95)
    for q1 in (np.full(6, 0.4), np.array((1.5, -0.2, 0.3, 0.0, 0.8, -2.0))):
        qs = [q1 * t for t in np.linspace(0.0, 1.0, 21)]
        best = rest_to_rest(qs[0], qs[-1], lim, margin=1.0)[-1].time_s
        assert best <= time_parameterize(qs, lim)[-1].time_s <= 1.2 * best


def test_time_parameterize_edge_cases():
    lim = JointLimits.a465()
    q = np.full(6, 0.1)
    assert time_parameterize([q], lim) == []
    assert time_parameterize([q, q.copy()], lim) == []
    single = time_parameterize([q, q + 0.2], lim)
    assert len(single) == 1
    Trajectory.build(single, q, lim, tolerance=0.0)
    with pytest.raises(ValueError):
        time_parameterize([q, np.full(6, np.nan)], lim)


# ------------------------------------------------------------------ the default scene
def test_obstacles_from_the_default_scene(repo_root):
    scene = load_scene(repo_root / "config" / "scenes" / "default.yaml")
    obstacles = Obstacles.from_scene(scene, exclude_cube_names=["cube_00"])
    assert obstacles.cube_centers_m.shape == (len(scene.cubes) - 1, 3)
    assert len(obstacles.boxes) == len(scene.boxes)
    box = obstacles.boxes[0]
    assert box.floor_top_z_m == pytest.approx(scene.box_wall_thickness_m)
    assert box.contains_xy(scene.boxes[0].x_m, scene.boxes[0].y_m)


def _arm_points_in_view(q) -> int:
    """How many points along the arm (between its DH frame origins, and the TCP) the default
    scene's camera sees inside its image; the column above the base (within 0.1 m of its axis),
    in view whatever the joints, does not count."""
    from cube_sorter_vision.camera_info import load_camera_info
    from cube_sorter_vision.hand_eye import load_hand_eye

    root = Path(__file__).resolve().parents[2]
    camera = load_camera_info(root / "config/camera_info/sim_default.yaml")
    T_camera_base = np.linalg.inv(load_hand_eye(root / "config/hand_eye/sim_default.yaml"))
    kin = CrsKinematics()
    origins = [T[:3, 3] for T in kin.fk_all(q)[1:]] + [kin.fk_tcp(q)[:3, 3]]
    seen = 0
    for a, b in zip(origins[:-1], origins[1:]):
        for t in np.linspace(0.0, 1.0, 11):
            point = a + t * (b - a)
            p = T_camera_base @ np.append(point, 1.0)
            if p[2] <= 0.0 or math.hypot(point[0], point[1]) < 0.1:
                continue
            u, v, w = camera.K @ p[:3]
            seen += 0 <= u / w < camera.width and 0 <= v / w < camera.height
    return seen


# where a place in a box far to the side leaves the arm: stretched out and low
STRETCHED_Q = np.array([-0.6, 0.543, 0.783, 0.037, 1.78, -0.384])


def test_photo_pose_folds_the_arm_out_of_the_cameras_view():
    """Turning joint 1 alone leaves a stretched arm reaching into the camera's view from behind
    the robot (a 10-layer stack was hidden so); the photo move folds it on the way."""
    folded = MotionPlanner(obstacles=_obstacles()).plan_photo(STRETCHED_Q)
    alone = MotionPlanner(config=MotionConfig(photo_tuck_rad=None), obstacles=_obstacles()).plan_photo(STRETCHED_Q)
    assert alone.q_end[0] == folded.q_end[0] == pytest.approx(-2.9)
    assert np.array_equal(alone.q_end[1:], STRETCHED_Q[1:])
    assert np.allclose(folded.q_end[[1, 2, 4]], MotionConfig().photo_tuck_rad)
    assert _arm_points_in_view(alone.q_end) > 0        # the check can see an arm in view
    assert _arm_points_in_view(folded.q_end) == 0
    Trajectory.build(folded.points, STRETCHED_Q, FULL, tolerance=0.0)   # robot_node accepts it


def test_photo_tuck_is_validated():
    with pytest.raises(ValueError, match="photo_tuck_rad"):
        MotionConfig(photo_tuck_rad=(0.0, 1.0))
    with pytest.raises(ValueError, match="photo_tuck_rad"):
        MotionConfig(photo_tuck_rad=(0.0, float("nan"), 0.0))


def test_a_cube_beside_a_box_wall_is_taken_with_the_narrow_opening():
    """Fingers closing along y on a cube 45 mm from a box wall: open 65 mm wide the outer finger
    hits the wall; the planner tries again with the fingers open 50 mm, which fits."""
    wall_box = BoxObstacle((0.55, 0.0), 0.0)
    cube = (0.48, -0.12, HALF)
    obstacles = Obstacles(np.array([cube, (0.44, -0.12, HALF)]), np.zeros(2), SIZE, (wall_box, BOX))
    request = _request(cube_center_m=cube, finger_yaw_rad=0.5 * math.pi, place_finger_yaw_rad=0.5 * math.pi)
    start = MotionPlanner(obstacles=obstacles).plan_photo(HOME_Q).q_end
    wide_only = MotionPlanner(config=MotionConfig(narrow_open_width_m=None), obstacles=obstacles)
    with pytest.raises(Unreachable, match="box at") as err:
        wide_only.plan_pick_and_place(request, start)
    assert "finger" in err.value.part and "box at" in err.value.obstacle
    planner = MotionPlanner(obstacles=obstacles)
    segs = planner.plan_pick_and_place(request, start)
    assert [s.opening_m for s in segs if s.kind == "gripper"] == [0.05, pytest.approx(SIZE - CLOSE_SQUEEZE_M), 0.05]
    assert planner.config.open_width_m == 0.065          # the planner's own setting is kept
    with pytest.raises(ValueError, match="narrow_open_width_m"):
        MotionConfig(narrow_open_width_m=0.07)


def test_the_forearm_is_checked_against_a_tower_in_front_of_the_box():
    """Lowering a cube into a box behind a 9-cube tower (seen from the base) brings the forearm
    through the tower's top: refused, naming the forearm (the gripper itself is clear of it)."""
    box = BoxObstacle((0.4635, -0.2667), -1.707)
    tower = np.array([(0.305, -0.213, HALF + SIZE * k) for k in range(9)])
    request = _request(cube_center_m=(0.3634, 0.1892, HALF + 9 * SIZE), finger_yaw_rad=3.013,
                       place_center_m=(0.4635, -0.2667, 0.08), place_finger_yaw_rad=3.013,
                       transfer_center_z_m=0.45)
    start = MotionPlanner(obstacles=Obstacles(tower, np.zeros(9), SIZE, (box,))).plan_photo(HOME_Q).q_end
    with pytest.raises(Unreachable, match="forearm would hit the cube") as err:
        MotionPlanner(obstacles=Obstacles(tower, np.zeros(9), SIZE, (box,))).plan_pick_and_place(request, start)
    assert err.value.phase == "lower"
    assert err.value.part == "forearm" and err.value.obstacle.startswith("the cube at")
    # three cubes high the tower is below the forearm's way: the same request is planned
    low = Obstacles(tower[:3], np.zeros(3), SIZE, (box,))
    segments = MotionPlanner(obstacles=low).plan_pick_and_place(request, start)
    assert [s.label for s in segments] == LABELS


def test_plan_rise_lifts_the_tcp_straight_up_keeping_its_rotation():
    planner = MotionPlanner()
    kin = planner.kinematics
    grasp = _by_label(planner.plan_pick_and_place(_request(), HOME_Q), "descend").q_end
    T0 = kin.fk_tcp(grasp)
    seg = planner.plan_rise(grasp, T0[2, 3] + 0.12)
    assert seg.kind == "move" and seg.label == "rise" and seg.points
    for p in seg.points:
        T = kin.fk_tcp(p.positions_rad)
        assert np.allclose(T[:2, 3], T0[:2, 3], atol=2e-3)      # on the vertical line
        assert np.allclose(T[:3, :3], T0[:3, :3], atol=1e-3)    # the same rotation
    assert kin.fk_tcp(seg.q_end)[2, 3] == pytest.approx(T0[2, 3] + 0.12, abs=1e-6)
    high = planner.plan_rise(seg.q_end, T0[2, 3])                 # already above: nothing to do
    assert high.points == () and np.allclose(high.q_end, seg.q_end)
    with pytest.raises(Unreachable) as info:
        planner.plan_rise(grasp, 2.0)                             # far above the arm's reach
    assert info.value.out_of_reach and info.value.phase == "rise"
