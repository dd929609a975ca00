"""Every layer of a 12-layer tower, picked and put into a box by the motion planner
(cube_sorter_robot.motion; issue 11, item 3). Plain pytest, no ROS.

A tower of 12 cubes (layers 0..11, its top face 0.48 m above the table) stands at a few radii
and azimuths within the reach of tool-down picks (r <= 0.50 m). From the top down every cube
is planned into one of three boxes, the cubes below it as obstacles, from the photo pose,
carried as the seed's rule asks (above the highest initial layer: the cube's centre at
0.53 m, higher than the arm reaches pointing down anywhere); with the planner's finger axis
first and the other axis of the cube's faces when no motion fits it on the way to the cube,
as the coordinator does (``cell_machine._plan_either_axis``). Each plan must be one robot_node
accepts, stay on one IK branch on its straight segments and pass the collision checks.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from cube_sorter_robot.limits import GRIPPER_OPENING_MAX_M
from cube_sorter_robot.motion import (MAX_JOINT_STEP_RAD, BoxObstacle, MotionPlanner, Obstacles,
                                      PickRequest, Unreachable, _obb_separated)
from cube_sorter_robot.motion.collision import arm_frames, check_move
from cube_sorter_robot.motion.obstacles import static_boxes, without_cube
from cube_sorter_robot.trajectory import JointLimits, Trajectory
from cube_sorter_robot.transforms import make_T, rot_z

FULL = JointLimits.a465()
HOME_Q = np.deg2rad((0.0, 0.0, -45.0, 0.0, -45.0, 0.0))
SIZE = 0.04
HALF = 0.5 * SIZE
LAYERS = 12
#: the seed's carry height: the cube's bottom 0.03 m above the top of the highest layer
CARRY_Z = LAYERS * SIZE + 0.03 + HALF
#: beside the towers, none behind one (that is the parking case, test_motion.py)
BOXES = (BoxObstacle((0.30, -0.36), -0.5 * math.pi), BoxObstacle((0.30, 0.36), 0.5 * math.pi),
         BoxObstacle((0.45, -0.42), -0.75))
#: the cube's centre when the fingers open over the box floor (above the walls, as the
#: coordinator's release_height_m gives for an empty slot)
RELEASE_Z = 0.08
PLACE_PHASES = ("transfer", "lower", "place", "retreat")
LABELS = ["approach", "open", "descend", "close", "lift", "transfer", "lower", "open", "retreat"]
TOWERS = [(0.36, -25.0), (0.42, 0.0), (0.46, 25.0), (0.50, -25.0)]   # radius [m], azimuth [deg]


def _plan_either_axis(planner, request, q, obstacles):
    try:
        return planner.plan_pick_and_place(request, q, obstacles), request
    except Unreachable as first:
        if first.phase in PLACE_PHASES:
            raise
        turned = replace(request, finger_yaw_rad=request.finger_yaw_rad + 0.5 * math.pi,
                         place_finger_yaw_rad=request.place_finger_yaw_rad + 0.5 * math.pi)
        try:
            return planner.plan_pick_and_place(turned, q, obstacles), turned
        except Unreachable:
            raise first from None


def _moves(segments, q_start):
    """(segment, its start) of every move with points."""
    q = q_start
    for seg in segments:
        if seg.kind == "move" and seg.points:
            yield seg, q
        q = seg.q_end


def _samples(seg, q_start, count=60):
    """Joint positions (count, 6) [rad] along the executed trajectory of a move."""
    traj = Trajectory.build(seg.points, q_start, FULL, tolerance=0.0)
    return np.array([traj.sample(t)[0] for t in np.linspace(0.0, traj.duration_s, count)])


def _check_plan(planner, segments, request, obstacles, q_start, below, yaw):
    """The checks of one plan; ``below``: the centres of the cubes under the picked one,
    ``yaw``: the tower's cubes' yaw [rad]."""
    kin = planner.kinematics
    assert [s.label for s in segments] == LABELS
    by_label = {s.label: s for s in segments if s.kind == "move"}
    # robot_node accepts every move; every point within the arm's joint limits
    for seg, q in _moves(segments, q_start):
        Trajectory.build(seg.points, q, FULL, tolerance=0.0)
        positions = np.array([p.positions_rad for p in seg.points])
        assert np.all(positions >= kin.q_min) and np.all(positions <= kin.q_max), seg.label
    # the straight segments stay on one IK branch (no joint jumps between waypoints), the wrist
    # keeps its sign from the grasp to the release (no flip, on the transfer neither)
    straight = ["descend", "lift", "lower", "retreat"]
    if "joint-space" not in by_label["transfer"].note:
        straight.append("transfer")
    starts = dict((seg.label, q) for seg, q in _moves(segments, q_start))
    for label in straight:
        qs = np.vstack((starts[label][None], [p.positions_rad for p in by_label[label].points]))
        assert np.max(np.abs(np.diff(qs, axis=0))) <= MAX_JOINT_STEP_RAD, label
    q5 = np.concatenate([_samples(by_label[label], starts[label])[:, 4]
                         for label in ("lift", "transfer", "lower")])
    assert np.all(np.sign(q5) == np.sign(q5[0]))
    # the lift goes straight up from the cube, at least approach_clearance_m; the lower
    # straight down to the place
    cube = np.array(request.cube_center_m)
    tcp = {label: arm_frames(kin, _samples(by_label[label], starts[label]))["tcp"]
           for label in ("lift", "transfer", "lower")}
    lift_tcp = tcp["lift"][:, :3, 3]
    assert np.max(np.linalg.norm(lift_tcp[:, :2] - cube[:2], axis=1)) < 0.002
    assert lift_tcp[-1, 2] - lift_tcp[0, 2] >= planner.config.approach_clearance_m - 1e-6
    lower_tcp = tcp["lower"][:, :3, 3]
    place_xy = np.array(request.place_center_m[:2])
    assert np.max(np.linalg.norm(lower_tcp[:, :2] - place_xy, axis=1)) < 0.03   # a tilt may shift it
    assert np.all(np.diff(lower_tcp[:, 2]) < 1e-5)
    # the carried cube (fixed in the fingers since the grasp) never enters a cube of the tower
    # below (1 mm smaller: it rests on the top one at the start) nor a box it is not put into
    T_grasp = kin.fk_tcp(by_label["descend"].q_end)
    T_tcp_cube = np.linalg.inv(T_grasp) @ make_T(rot_z(yaw), cube)
    solid = [(c, rot_z(yaw), (HALF,) * 3) for c in below]
    for box in obstacles.boxes:
        if not box.contains_xy(*request.place_center_m[:2]):
            h = box.wall_height_m
            solid.append((np.array((*box.center_xy_m, 0.5 * h)), rot_z(box.yaw_rad),
                          (0.5 * box.inner_size_m[0] + box.wall_thickness_m,
                           0.5 * box.inner_size_m[1] + box.wall_thickness_m, 0.5 * h)))
    shrunk = np.full(3, HALF - 0.001)
    for label in ("lift", "transfer", "lower"):
        T_cube = tcp[label] @ T_tcp_cube                                   # (S, 4, 4)
        for center, R, half in solid:
            n = T_cube.shape[0]
            apart = _obb_separated(T_cube[:, :3, 3], T_cube[:, :3, :3], np.tile(shrunk, (n, 1)),
                                   np.tile(center, (n, 1)), np.tile(R, (n, 1, 1)),
                                   np.tile(half, (n, 1)))
            assert np.all(apart), (label, center)
    # every move passes the planner's own collision model, checked again here on the segments
    # it returned: gripper, carried cube, forearm and wrist against the cubes (the one to pick
    # until it is grasped), the boxes and the table
    target_box = next(b for b in obstacles.boxes if b.contains_xy(*request.place_center_m[:2]))
    static = static_boxes(without_cube(obstacles, cube, HALF), target_box)
    with_cube = static.plus(static_boxes(Obstacles(cube[None], [yaw], SIZE), None))
    open_width = segments[1].opening_m
    carried = (T_tcp_cube, HALF)
    checks = {"approach": (with_cube, GRIPPER_OPENING_MAX_M, None),
              "descend": (with_cube, open_width, None), "lift": (static, SIZE, carried),
              "transfer": (static, SIZE, carried), "lower": (static, SIZE, carried),
              "retreat": (static, open_width, None)}
    for seg, q in _moves(segments, q_start):
        boxes, opening, carry = checks[seg.label]
        failure = check_move(kin, planner.validation_limits, seg.label, q, seg.points, boxes,
                             opening, carry, 0.0)
        assert failure is None, failure.message


@pytest.mark.parametrize("radius, azimuth_deg", TOWERS)
def test_every_layer_of_a_12_layer_tower_is_planned_into_a_box(radius, azimuth_deg):
    x = radius * math.cos(math.radians(azimuth_deg))
    y = radius * math.sin(math.radians(azimuth_deg))
    yaw = 0.3
    planner = MotionPlanner()
    q = planner.plan_photo(HOME_Q).q_end
    notes = set()
    for layer in range(LAYERS - 1, -1, -1):
        column = np.array([(x, y, HALF + SIZE * k) for k in range(layer + 1)])
        obstacles = Obstacles(column, np.full(layer + 1, yaw), SIZE, BOXES)
        box = BOXES[layer % len(BOXES)]
        request = PickRequest(tuple(column[-1]), yaw, (*box.center_xy_m, RELEASE_Z),
                              box.yaw_rad, CARRY_Z, SIZE)
        try:
            segments, used = _plan_either_axis(planner, request, q, obstacles)
        except Unreachable as error:
            pytest.fail(f"layer {layer} of the tower at r {radius} m, azimuth {azimuth_deg} deg: "
                        f"{error}")
        _check_plan(planner, segments, used, obstacles, q, column[:-1], yaw)
        notes |= {s.note for s in segments if s.note}
        q = planner.plan_photo(segments[-1].q_end).q_end
    # the carry height was out of reach: the transfers are joint-space moves
    assert any("joint-space transfer" in n for n in notes)
