"""hand_eye_live: the planning of calibrate_hand_eye --live, without ROS."""
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from cube_sorter_robot.kinematics import CrsKinematics
from cube_sorter_robot.scene import load_scene
from cube_sorter_robot.trajectory import JointLimits
from cube_sorter_robot.transforms import invert_T
from cube_sorter_vision import hand_eye_calibration as he
from cube_sorter_vision import hand_eye_live as hl
from cube_sorter_vision.hand_eye_marker import tcp_cube_marker_pose

CUBE_M = 0.04


@pytest.fixture(scope="module")
def kin():
    return CrsKinematics()


@pytest.fixture(scope="module")
def camera():
    scene = load_scene(Path(__file__).resolve().parents[2] / "config/scenes/default.yaml")
    return scene.camera.T_base_optical(), scene.camera.camera_matrix()


def _face_poses(T_base_tcp: np.ndarray) -> dict[str, np.ndarray]:
    """T_base_marker of the faces of a cube centred at the TCP: z out of each face."""
    faces = {}
    for name, normal, x_axis in (("+y", (0, 1, 0), (0, 0, 1)), ("-y", (0, -1, 0), (0, 0, 1)),
                                 ("+z", (0, 0, 1), (1, 0, 0)), ("+x", (1, 0, 0), (0, 1, 0))):
        n, x = np.array(normal, float), np.array(x_axis, float)
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, np.cross(n, x), n])
        T[:3, 3] = 0.5 * CUBE_M * n
        faces[name] = T_base_tcp @ T
    return faces


def test_calibration_kinematics_keeps_one_arm_branch(kin):
    plan = hl.calibration_kinematics(kin)
    assert np.all(plan.q_min >= kin.q_min) and np.all(plan.q_max <= kin.q_max)
    assert plan.q_max[0] <= math.radians(90.0) + 1e-12 and plan.q_max[2] <= 0.0
    assert plan.within_limits(plan.q_default_seed)


def test_select_face_keeps_the_face_along_tcp_y_and_skips_ambiguity(kin, camera):
    Y, _ = camera
    q = kin.ik_down(0.45, 0.0, 0.25, 0.0)[0]
    T_base_tcp = kin.fk_tcp(q)
    faces = _face_poses(T_base_tcp)
    expected = kin.fk(q) @ tcp_cube_marker_pose(CUBE_M, 0.12)
    seen = [invert_T(Y) @ faces[k] for k in ("+z", "+y", "+x")]          # as the camera measures them
    index, why, matches = hl.select_face(seen, Y, expected)
    assert index == 1 and why == "", why
    assert matches[1].normal_deg < 1e-6 and matches[0].normal_deg == pytest.approx(90.0)
    # a guess 4.7 deg and 3 cm off still tells the faces apart
    guess = Y.copy()
    guess[:3, :3] = cv2.Rodrigues(np.radians([3.0, -3.0, 2.0]))[0] @ guess[:3, :3]
    guess[:3, 3] += (0.02, -0.02, 0.01)
    assert hl.select_face(seen, guess, expected)[0] == 1
    # another cube of the id, its face turned the same way: 20 cm away it is left out ...
    elsewhere = faces["+y"].copy()
    elsewhere[:3, 3] -= (0.0, 0.0, 0.20)
    assert hl.select_face([invert_T(Y) @ elsewhere, seen[1]], Y, expected)[0] == 1
    # ... 3 cm away it makes the sample ambiguous
    near = faces["+y"].copy()
    near[:3, 3] += (0.03, 0.0, 0.0)
    index, why, _ = hl.select_face([seen[1], invert_T(Y) @ near], Y, expected)
    assert index is None and "ambiguous" in why
    # only the other faces: none matches, and the message says what was seen
    index, why, _ = hl.select_face([seen[0], seen[2]], Y, expected)
    assert index is None and "no detection matches" in why and "90 deg" in why


def test_find_cube_top_gives_id_and_yaw_and_names_what_it_saw(camera):
    Y, _ = camera
    yaw = 0.3
    top = np.eye(4)
    top[:3, :3] = cv2.Rodrigues(np.array([0.0, 0.0, yaw]))[0]
    top[:3, 3] = (0.45, 0.05, 0.04)
    other = top.copy()
    other[:3, 3] = (0.30, -0.20, 0.04)
    detections = [(11, invert_T(Y) @ other), (10, invert_T(Y) @ top)]
    found = hl.find_cube_top(detections, Y, (0.452, 0.048))
    assert found.marker_id == 10 and found.yaw_rad == pytest.approx(yaw)
    assert found.distance_xy_m == pytest.approx(math.hypot(0.002, 0.002))
    with pytest.raises(hl.LivePlanError, match=r"within 80 mm of \(0\.600, 0\.000\).*id 10 at \(0\.450"):
        hl.find_cube_top(detections, Y, (0.60, 0.0))
    with pytest.raises(hl.LivePlanError, match="no marker 12"):
        hl.find_cube_top(detections, Y, (0.45, 0.05), marker_id=12)


def _marker(xyz, yaw=0.0, side=False):
    T = np.eye(4)
    R = cv2.Rodrigues(np.array([0.0, 0.0, yaw]))[0]
    if side:                          # a side face: its normal along base x
        R = R @ cv2.Rodrigues(np.array([0.0, math.pi / 2, 0.0]))[0]
    T[:3, :3] = R
    T[:3, 3] = xyz
    return T


def test_seen_cube_tops_gives_stack_tops_within_reach_most_room_first_and_the_obstacles(camera):
    Y, _ = camera
    seen = [
        (10, _marker((0.46, 0.00, 0.04), 0.2)),           # alone, mid-reach
        (10, _marker((0.48, 0.02, 0.02), 0.2, True)),     # ... a side face of that same cube
        (11, _marker((0.40, 0.20, 0.04))),                # on the table, 60 mm from the stack
        (12, _marker((0.40, 0.26, 0.04))),                # covered by the cube on it
        (13, _marker((0.40, 0.26, 0.08), 0.1)),           # layer 1 on 12
        (14, _marker((0.70, -0.10, 0.04))),               # out of reach
        (0, _marker((0.30, -0.40, 0.0))),                 # a box's tab
    ]
    detections = [(mid, invert_T(Y) @ T) for mid, T in seen]
    found = hl.seen_cube_tops(detections, Y, CUBE_M, exclude_ids=(0, 1, 2, 3))
    assert [c.marker_id for c in found.candidates] == [10, 11, 13]
    assert found.candidates[0].yaw_rad == pytest.approx(0.2)
    assert found.candidates[0].T_base_marker[:3, 3] == pytest.approx((0.46, 0.0, 0.04))
    assert found.candidates[1].distance_xy_m == pytest.approx(0.06)
    text = "; ".join(found.rejected)
    assert "id 12 at (0.400, 0.260, 0.040): a cube stands on it" in text
    assert "id 14" in text and "outside 0.36..0.56 m" in text and "id 0 " not in text
    # obstacles: every cube (the box's tab not), a stacked one with the column under it: 10, 11,
    # 12, 13 and the cube under it (12 again: it was seen itself too), 14
    assert found.centres_m.shape == (6, 3) and found.yaws_rad.shape == (6,)
    assert any(np.allclose(c, (0.40, 0.26, 0.06)) for c in found.centres_m)
    assert any(np.allclose(c, (0.40, 0.26, 0.02)) for c in found.centres_m)


def test_grip_problem():
    assert hl.grip_problem(0.0398, CUBE_M, 0.004) is None
    assert "holds nothing" in hl.grip_problem(0.015, CUBE_M, 0.004)
    assert "wider than" in hl.grip_problem(0.065, CUBE_M, 0.004)
    assert "no opening" in hl.grip_problem(float("nan"), CUBE_M, 0.004)


def test_plan_safe_move_goes_through_the_lifted_waypoint_when_the_line_dips(kin):
    # a wrist flip at one low pose (waist behind): the gripper sweeps lower than at either end
    q_a = np.radians([139.4, 43.0, 87.0, 0.0, 50.1, -40.6])
    q_b = q_a + np.radians([0.0, 0.0, 0.0, 180.0, -100.2, 180.0])
    hub = kin.ik_down(0.45, 0.0, 0.30, 0.0)[0]
    end_z = min(hl.lowest_point(kin, q_a)[0], hl.lowest_point(kin, q_b)[0])
    line_z, what = hl.move_clearance(kin, q_a, q_b)
    assert line_z < end_z - 0.005 and what == "the gripper or the held cube"
    assert len(hl.plan_safe_move(kin, q_a, q_b, hub, line_z - 0.001)) == 1
    via = hl.plan_safe_move(kin, q_a, q_b, hub, 0.5 * (line_z + end_z))
    assert len(via) == 2 and np.allclose(via[0], hub) and np.allclose(via[1], q_b)
    with pytest.raises(hl.LivePlanError, match="no safe move"):
        hl.plan_safe_move(kin, q_a, q_b, hub, end_z + 0.01)


def test_order_poses_visits_every_pose_with_joints_that_reach_it(kin, camera):
    Y, K = camera
    plan_kin = hl.calibration_kinematics(kin)
    poses = he.plan_poses(plan_kin, Y, K, (1920, 1200), tcp_cube_marker_pose(CUBE_M, 0.12), 0.03, 10,
                          region_m=hl.CALIBRATION_REGION_M)
    start = kin.ik_down(0.45, 0.0, 0.25, 0.0)[0]
    tour = hl.order_poses(plan_kin, poses, start, JointLimits.a465(0.5))
    assert sorted(p.planned_index for p in tour) == list(range(len(poses)))
    for p in tour:
        assert plan_kin.within_limits(p.q_rad)
        t_err, r_err = he.pose_error(kin.fk(p.q_rad), p.planned.T_base_flange)
        assert t_err < 1e-9 and r_err < 1e-4   # acos of the trace: 1e-6 deg is its rounding
        assert hl.lowest_point(kin, p.q_rad)[0] > 0.0


def test_drift():
    T = np.eye(4)
    moved = T.copy()
    moved[:3, 3] = (0.0, 0.001, 0.0)
    assert hl.drift([T, T, moved])[0] == pytest.approx(0.001)
    assert hl.drift([]) == (0.0, 0.0)
