"""The grasp choice (cube_sorter_robot.motion.grasps): every grasp of a cube tried by the motion
planner's full collision model, the first that fits used. Plain pytest, no ROS.

The scenes: a box of the cell's size (inner 140 mm, walls 5 mm; its obstacle 1 mm wider on each
side, the pose margin the coordinator adds) whose +y wall has a cube standing 8 mm outside it, on the table or on another cube; the cube
goes into a second box. Frames: base_link, metres, radians.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from cube_sorter_robot.kinematics import CrsKinematics
from cube_sorter_robot.motion import (FINGER_ROOT_Z_M, FINGER_THICKNESS_M, FINGER_TIP_Z_M, FINGER_WIDTH_M,
                                      BoxObstacle, MotionConfig, MotionPlanner, Obstacles, PickRequest, Unreachable,
                                      plan_any_grasp)
from cube_sorter_robot.motion.grasps import GRASP_POSE_MARGIN_M, grasp_choices, openings, tightest_open_width_m
from cube_sorter_robot.transforms import make_T

SIZE = 0.04
HALF_OUTER = 0.5 * 0.14 + 0.005           # the real box's outer half size [m]
WALL_HEIGHT = 0.05
BOX_YAW = 0.7
BOX_XY = (0.45 * math.cos(0.3), 0.45 * math.sin(0.3))
TARGET = BoxObstacle((0.40, -0.30), 0.5, (0.138, 0.138), 0.007, WALL_HEIGHT, floor_thickness_m=0.005)
PLACE = (0.40, -0.30, 0.0775)


@pytest.fixture(scope="module")
def kinematics():
    return CrsKinematics()


def _beside_the_wall(gap_m, turn_rad, layer=0, along_m=0.02, neighbour_along_m=None):
    """(cube centre, cube yaw, wall box, obstacles): the cube (and the column under it) with its
    footprint ``gap_m`` outside the box's local +y wall, turned ``turn_rad`` from square to it,
    ``along_m`` along the wall from its middle; optionally a neighbour on the table beside it,
    ``neighbour_along_m`` further along the wall, square to it. The wall box is the obstacle
    as ``workspace.photo_obstacles`` gives it (1 mm wider on each side than the real box)."""
    c, s = math.cos(BOX_YAW), math.sin(BOX_YAW)
    extent = 0.5 * SIZE * (abs(math.cos(turn_rad)) + abs(math.sin(turn_rad)))
    ly = HALF_OUTER + extent + gap_m

    def at(lx, y):
        return BOX_XY[0] + c * lx - s * y, BOX_XY[1] + s * lx + c * y

    x, y = at(along_m, ly)
    centres = [(x, y, (k + 0.5) * SIZE) for k in range(layer + 1)]
    yaws = [BOX_YAW + turn_rad] * (layer + 1)
    if neighbour_along_m is not None:
        nx, ny = at(along_m + neighbour_along_m, HALF_OUTER + 0.5 * SIZE + gap_m)
        centres.append((nx, ny, 0.5 * SIZE))
        yaws.append(BOX_YAW)
    box = BoxObstacle(BOX_XY, BOX_YAW, (0.138, 0.138), 0.007, WALL_HEIGHT, floor_thickness_m=0.005)
    return centres[layer], BOX_YAW + turn_rad, box, Obstacles(np.array(centres), np.array(yaws), SIZE, (box, TARGET))


def _request(cube, yaw):
    return PickRequest(cube_center_m=cube, finger_yaw_rad=yaw, place_center_m=PLACE, place_finger_yaw_rad=0.5,
                       transfer_center_z_m=0.2)


def _the_old_way(planner, request, q):
    """What the coordinator did before motion.grasps: the planner's axis (with the planner's own
    narrow fallback), then the other axis; the first failure raised."""
    try:
        return planner.plan_pick_and_place(request, q)
    except Unreachable as first:
        turned = replace(request, finger_yaw_rad=request.finger_yaw_rad + 0.5 * math.pi,
                         place_finger_yaw_rad=request.place_finger_yaw_rad + 0.5 * math.pi)
        try:
            return planner.plan_pick_and_place(turned, q)
        except Unreachable:
            raise first from None


def _fingers_clear_of_the_wall(kinematics, segments, box):
    """Ground truth of the grasp, independent of the planner's collision code: at the end of the
    descent (the arm's joint positions through forward kinematics) every corner of both fingers
    (their true size, no clearance), open as the gripper was commanded, lies beyond the plane of
    the wall's outer face or above the wall: that plane separates fingers and wall."""
    descend = next(s for s in segments if s.label == "descend")
    opening = next(s for s in segments if s.kind == "gripper").opening_m
    T_tcp = kinematics.fk_tcp(descend.q_end)
    R_box = np.array([[math.cos(box.yaw_rad), -math.sin(box.yaw_rad)], [math.sin(box.yaw_rad), math.cos(box.yaw_rad)]])
    worst = math.inf
    for side in (1.0, -1.0):
        centre = (side * (0.5 * opening + 0.5 * FINGER_THICKNESS_M), 0.0, 0.5 * (FINGER_ROOT_Z_M + FINGER_TIP_Z_M))
        half = (0.5 * FINGER_THICKNESS_M, 0.5 * FINGER_WIDTH_M, 0.5 * (FINGER_TIP_Z_M - FINGER_ROOT_Z_M))
        T = T_tcp @ make_T(np.eye(3), centre)
        for corner in np.array([(a, b, d) for a in (-1, 1) for b in (-1, 1) for d in (-1, 1)]) * half:
            p = T[:3, :3] @ corner + T[:3, 3]
            local = R_box.T @ (p[:2] - np.array(box.center_xy_m))
            if p[2] <= WALL_HEIGHT:
                worst = min(worst, local[1] - HALF_OUTER)
    return opening, worst


def test_a_cube_8_mm_outside_a_box_wall_turned_to_it_is_picked_with_the_tightest_opening(kinematics):
    """Turned 34 deg to the wall, 8 mm from it: across either axis of its faces one finger's outer
    corner comes within the wall at 65 and at 50 mm (the old way fails: neither axis fits); open
    48 mm (the cube, the clearance and the pose margin) it fits."""
    cube, yaw, box, obstacles = _beside_the_wall(0.008, math.radians(34.0))
    planner = MotionPlanner(kinematics, MotionConfig(), obstacles)
    start = planner.plan_photo(kinematics.q_default_seed).q_end
    with pytest.raises(Unreachable, match="box") as old:
        _the_old_way(planner, _request(cube, yaw), start)
    assert "finger" in old.value.part and not old.value.blocked_by_cube
    plan = plan_any_grasp(planner, _request(cube, yaw), start)
    assert plan.choice.open_width_m == pytest.approx(tightest_open_width_m(SIZE)) == pytest.approx(0.048)
    assert plan.choice.tilt_rad == 0.0 and plan.tries > 1
    assert plan.description.startswith("the planner's finger axis, fingers open 48 mm (the first choice, ")
    assert [s.opening_m for s in plan.segments if s.kind == "gripper"][::2] == pytest.approx([0.048, 0.048])
    opening, clearance = _fingers_clear_of_the_wall(kinematics, plan.segments, box)
    assert opening == pytest.approx(0.048) and clearance > 0.0, clearance
    # the fingers still clear the cube itself by the clearance and the pose margin
    assert 0.5 * opening - 0.5 * SIZE == pytest.approx(0.003 + GRASP_POSE_MARGIN_M)


def test_a_stacked_cube_8_mm_outside_a_box_wall_is_picked_with_a_tilted_grasp(kinematics):
    """The same wall, the cube on another cube and turned 37 deg: no opening fits pointing down
    (the old way fails); the tool tilted about the finger axis leans the fingertips off the wall."""
    cube, yaw, box, obstacles = _beside_the_wall(0.008, math.radians(37.0), layer=1)
    planner = MotionPlanner(kinematics, MotionConfig(), obstacles)
    start = planner.plan_photo(kinematics.q_default_seed).q_end
    with pytest.raises(Unreachable, match="box"):
        _the_old_way(planner, _request(cube, yaw), start)
    plan = plan_any_grasp(planner, _request(cube, yaw), start)
    assert plan.choice.tilt_rad > 0.0
    assert "tilted" in plan.description and "to clear an obstacle" in plan.description
    descend = next(s for s in plan.segments if s.label == "descend")
    R = kinematics.fk_tcp(descend.q_end)[:3, :3]
    assert math.acos(min(1.0, -R[2, 2])) == pytest.approx(plan.choice.tilt_rad, abs=1e-6)   # tilted that much
    assert abs(R[2, 0]) < 1e-9                       # about the finger axis: the pads stay vertical
    # the cube, held as the grasp took it (level), is set down level: the tool tilted as at the
    # grasp (released tilted 0.30 rad a cube fell onto its side, stress seed 5101)
    T_cube_in_tcp = np.linalg.inv(kinematics.fk_tcp(descend.q_end)) @ make_T(np.eye(3), cube)
    lower = next(s for s in plan.segments if s.label == "lower")
    T_cube = kinematics.fk_tcp(lower.q_end) @ T_cube_in_tcp
    assert math.degrees(math.acos(min(1.0, T_cube[2, 2]))) < 1.0, T_cube[:3, :3]
    assert "as at the grasp (the cube set down level)" in plan.description
    assert _fingers_clear_of_the_wall(kinematics, plan.segments, box)[1] > 0.0


@pytest.mark.parametrize("gap_m, offset_m", [(0.007, 0.009), (0.005, 0.011)])
def test_a_cube_just_outside_a_wall_with_a_corner_to_it_is_picked_with_the_pads_off_the_middle(kinematics, gap_m,
                                                                                                offset_m):
    """Turned 44 deg to the wall, 7 (5) mm from it: at every opening and tilt one finger's outer
    corner comes within the wall (no centred grasp fits); with the pads 9 mm off the middle of the
    faces (their edge at the face's edge), or at 5 mm 11 mm (2 mm of pad beyond it), that corner
    moves along the wall, clear of it. The cube is carried off centre and set down with its centre
    on the place all the same."""
    cube, yaw, box, obstacles = _beside_the_wall(gap_m, math.radians(44.0), along_m=0.0)
    planner = MotionPlanner(kinematics, MotionConfig(), obstacles)
    start = planner.plan_photo(kinematics.q_default_seed).q_end
    choices = grasp_choices(planner.config, SIZE)
    for choice in choices:
        if choice.offset_m == 0.0:                      # no centred grasp fits: the wall
            with pytest.raises(Unreachable) as centred:
                planner.plan_pick_and_place(choice.request(_request(cube, yaw)), start)
            assert not centred.value.blocked_by_cube
    plan = plan_any_grasp(planner, _request(cube, yaw), start)
    assert abs(plan.choice.offset_m) == pytest.approx(offset_m) and plan.choice.tilt_rad == 0.0
    for choice in choices[:choices.index(plan.choice)]:  # every offset tried before it fails too
        if choice.offset_m and choice.axis_turn_rad == plan.choice.axis_turn_rad:
            with pytest.raises(Unreachable):
                planner.plan_pick_and_place(choice.request(_request(cube, yaw)), start)
    assert "mm off the middle of the faces" in plan.description
    opening, clearance = _fingers_clear_of_the_wall(kinematics, plan.segments, box)
    assert clearance > 0.003, clearance               # the collision model's clearance, at least
    # at the grasp the TCP stands 8 mm from the cube's centre, across the finger axis
    descend = next(s for s in plan.segments if s.label == "descend")
    T_grasp = kinematics.fk_tcp(descend.q_end)
    across = T_grasp[:2, 3] - np.array(cube[:2])
    assert np.linalg.norm(across) == pytest.approx(offset_m, abs=1e-4)
    assert abs(float(across @ T_grasp[:2, 0])) < 1e-4 * np.linalg.norm(T_grasp[:2, 0])  # not along the finger axis
    # at the release the cube's centre (held as at the grasp) is over the place
    T_cube_in_tcp = np.linalg.inv(T_grasp) @ make_T(np.eye(3), cube)
    lower = next(s for s in plan.segments if s.label == "lower")
    centre = (kinematics.fk_tcp(lower.q_end) @ T_cube_in_tcp)[:3, 3]
    assert centre[:2] == pytest.approx(PLACE[:2], abs=1e-4)


def test_a_cube_whose_other_axis_is_blocked_by_a_neighbour_is_blocked_not_ungraspable(kinematics):
    """Square to the wall and 8 mm from it, a neighbour 12 mm away along the wall: the fingers
    fit neither between the cube and the wall nor between the cube and the neighbour. The old way
    reported the wall (for good); now the neighbour, so the cube is tried again once that cube
    has gone, and then the fingers close along the wall."""
    cube, yaw, box, crowded = _beside_the_wall(0.008, 0.0, along_m=-0.03, neighbour_along_m=0.052)
    planner = MotionPlanner(kinematics, MotionConfig(), crowded)
    start = planner.plan_photo(kinematics.q_default_seed).q_end
    request = _request(cube, yaw + 0.5 * math.pi)         # the seed's rule: across the neighbour's direction
    with pytest.raises(Unreachable) as old:
        _the_old_way(planner, request, start)
    assert not old.value.blocked_by_cube                  # the wall: given up for good
    with pytest.raises(Unreachable, match="every grasp") as new:
        plan_any_grasp(planner, request, start)
    assert new.value.blocked_by_cube and "finger" in new.value.part
    alone = Obstacles(crowded.cube_centers_m[:1], crowded.cube_yaws_rad[:1], SIZE, crowded.boxes)
    plan = plan_any_grasp(planner, request, start, alone)
    assert plan.description.startswith("the other finger axis, fingers open 65 mm (the first choice, ")
    assert _fingers_clear_of_the_wall(kinematics, plan.segments, box)[1] > 0.0


def test_a_free_cube_takes_the_first_choice_in_one_try(kinematics):
    cube, yaw, _, obstacles = _beside_the_wall(0.20, 0.3)          # 20 cm from the wall
    planner = MotionPlanner(kinematics, MotionConfig(), obstacles)
    plan = plan_any_grasp(planner, _request(cube, yaw), planner.plan_photo(kinematics.q_default_seed).q_end)
    assert plan.tries == 1 and plan.description == "the planner's finger axis, fingers open 65 mm"
    assert plan.choice.open_width_m == 0.065


def test_a_cube_out_of_reach_ends_the_search_without_trying_every_grasp(kinematics):
    far = (0.78, 0.0, 0.5 * SIZE)
    planner = MotionPlanner(kinematics, MotionConfig(), Obstacles(np.array([far]), np.zeros(1), SIZE, (TARGET,)))
    with pytest.raises(Unreachable) as err:
        plan_any_grasp(planner, _request(far, 0.0), kinematics.q_default_seed)
    assert err.value.out_of_reach and "2 tried" in str(err.value)       # one per axis


def test_the_openings_tried_are_the_configured_ones_then_the_tightest():
    assert openings(MotionConfig(), SIZE) == pytest.approx((0.065, 0.05, 0.048))
    assert openings(MotionConfig(narrow_open_width_m=None), SIZE) == pytest.approx((0.065, 0.048))
    assert openings(MotionConfig(open_width_m=0.047, narrow_open_width_m=None), SIZE) == pytest.approx((0.048,))


@pytest.mark.parametrize("changes, match", [
    (dict(open_width_m=0.04), "open_width_m"),          # not wider than the cube
    (dict(open_width_m=0.2), "open_width_m"),           # beyond the stroke
    (dict(open_width_m=float("nan")), "open_width_m"),
    (dict(grasp_tilt_rad=-0.1), "grasp_tilt_rad"),
    (dict(grasp_tilt_rad=2.0), "grasp_tilt_rad"),
    (dict(grasp_offset_m=0.0115), "grasp_offset_m"),    # a pad more than 2 mm beyond a face
    (dict(grasp_offset_m=float("inf")), "grasp_offset_m"),
])
def test_a_bad_opening_tilt_or_offset_in_a_request_is_refused_naming_it(changes, match):
    with pytest.raises(ValueError, match=match):
        PickRequest(cube_center_m=(0.45, 0.0, 0.02), finger_yaw_rad=0.0, place_center_m=PLACE,
                    place_finger_yaw_rad=0.0, transfer_center_z_m=0.2, **changes)
