"""Camera calibration (ChArUco) and robot-world hand-eye calibration: synthetic and simulated.

The simulated tests render the default scene's cage camera with MuJoCo (MUJOCO_GL=egl) and
compare the results with the simulator's ground truth; the CLI tests run the executables'
``main`` as a user would, in a subprocess.
"""
import math
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from cube_sorter_robot.transforms import invert_T, make_T
from cube_sorter_vision import calibrate_camera as cc
from cube_sorter_vision import calibrate_hand_eye as che
from cube_sorter_vision import charuco
from cube_sorter_vision import hand_eye_calibration as he
from cube_sorter_vision import hand_eye_marker as hem
from cube_sorter_vision.marker_corners import marker_corners_m
from cube_sorter_vision.camera_info import load_camera_info, save_camera_info
from cube_sorter_vision.charuco import BoardView, CalibrationRefused, CharucoBoardSpec
from cube_sorter_vision.hand_eye import load_hand_eye

BOARD = CharucoBoardSpec()          # 7x5, 40 mm squares, 30 mm markers, DICT_5X5_100
SIM_SIZE = (960, 600)               # half the cage camera's resolution, same field of view


@pytest.fixture(scope="module")
def scene(repo_root_module):
    from cube_sorter_robot.scene import load_scene

    return load_scene(repo_root_module / "config" / "scenes" / "default.yaml")


@pytest.fixture(scope="module")
def repo_root_module():
    from pathlib import Path

    return Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def board_rig(scene):
    """The simulated camera at SIM_SIZE with the board on a rendering-only plate."""
    renderer, T_target_board = cc.sim_board_renderer(scene, BOARD, *SIM_SIZE)
    renderer.set_arm(np.zeros(6))
    yield renderer, T_target_board
    renderer.close()


@pytest.fixture(scope="module")
def sim_views(board_rig):
    """25 rendered views of the board (images and detections)."""
    renderer, _ = board_rig
    images, views = [], []
    for i, T_base_target in enumerate(cc.sim_board_poses(renderer, BOARD, 25, seed=3)):
        renderer.set_target(T_base_target)
        image = renderer.render()
        images.append(image)
        views.append(charuco.detect_view(image, BOARD, f"pose {i}"))
    return images, views


def _run(module, *args, env, timeout=120):
    return subprocess.run([sys.executable, "-m", f"cube_sorter_vision.{module}", *args], env=env,
                          capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


# =========================================================================== the board
def test_board_spec_refuses_impossible_boards():
    with pytest.raises(ValueError, match="smaller than the square"):
        CharucoBoardSpec(7, 5, 0.04, 0.04)
    with pytest.raises(ValueError, match="unknown dictionary"):
        CharucoBoardSpec(dictionary="DICT_9X9_1")
    with pytest.raises(ValueError, match="needs 55 markers"):
        CharucoBoardSpec(11, 10, 0.04, 0.03, "DICT_4X4_50")
    with pytest.raises(ValueError, match="7x5"):
        CharucoBoardSpec.from_strings("7by5", 0.04, 0.03, "DICT_5X5_100")
    assert CharucoBoardSpec.from_strings("9x6", 0.03, 0.02, "DICT_4X4_50").corner_count == 40


def test_detect_board_on_the_printable_image():
    image = charuco.board_image(BOARD, pixels_per_square=60)
    obj, img, ids = charuco.detect_board(image, BOARD)
    assert len(ids) == BOARD.corner_count == 24
    # 60 px per 40 mm square, a 30 px white margin: image = obj * 1500 + 30 (pixel centres)
    expected = obj[:, :2] * (60 / 0.04) + 30 - 0.5
    assert np.max(np.abs(img - expected)) < 0.1
    empty = charuco.detect_board(np.full((200, 300), 255, np.uint8), BOARD)
    assert [len(a) for a in empty] == [0, 0, 0]


def test_detect_board_on_a_rendered_board_matches_the_ground_truth(board_rig):
    renderer, T_target_board = board_rig
    T_camera_target = np.eye(4)
    T_camera_target[:3, :3] = cv2.Rodrigues(np.array([0.5, 0.2, 0.0]))[0] @ np.diag([1.0, -1.0, -1.0])
    T_camera_target[:3, 3] = (0.05, -0.02, 0.5)
    T_base_target = renderer.T_base_camera() @ T_camera_target
    renderer.set_target(T_base_target)
    image = renderer.render()
    obj, img, ids = charuco.detect_board(image, BOARD)
    assert len(ids) == 24
    T_camera_board = T_camera_target @ T_target_board
    points = (T_camera_board[:3, :3] @ obj.T.astype(float)).T + T_camera_board[:3, 3]
    uv = (renderer.intrinsics().K @ points.T).T
    uv = uv[:, :2] / uv[:, 2:]
    errors = np.linalg.norm(uv - img, axis=1)
    assert np.sqrt(np.mean(errors ** 2)) < 0.1 and errors.max() < 0.25, errors


# =========================================================================== the gates
def _synthetic_views(K, size, centres_px, tilt_deg=0.0, depth_m=0.6, count=None):
    """Board views projected exactly with K (no renderer): board centre at each pixel."""
    views = []
    width_m, height_m = BOARD.size_m
    obj = BOARD.cv_board().getChessboardCorners().astype(np.float64)
    ids = np.arange(len(obj))
    for i, (u, v) in enumerate(centres_px):
        axis = np.array([math.cos(i), math.sin(i), 0.0])
        R = cv2.Rodrigues(axis * math.radians(tilt_deg))[0]
        centre = depth_m * np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0])
        t = centre - R @ np.array([width_m / 2, height_m / 2, 0.0])
        p = (R @ obj.T).T + t
        uv = (K @ p.T).T
        uv = uv[:, :2] / uv[:, 2:]
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < size[0]) & (uv[:, 1] >= 0) & (uv[:, 1] < size[1])
        views.append(BoardView(obj[inside].astype(np.float32), uv[inside].astype(np.float32), ids[inside], f"v{i}"))
    return views


def _K(size=(960, 600)):
    f = 0.5 * size[1] / math.tan(math.radians(22.5))
    return np.array([[f, 0, (size[0] - 1) / 2], [0, f, (size[1] - 1) / 2], [0, 0, 1]])


def test_too_few_views_are_refused_with_a_clear_message():
    K = _K()
    views = _synthetic_views(K, (960, 600), [(200, 150), (700, 450), (480, 300), (250, 450)], tilt_deg=30)
    with pytest.raises(CalibrationRefused, match=r"too few usable views: 4 of 4 .* 10 are needed"):
        charuco.calibrate(views, (960, 600), BOARD)


def test_poor_coverage_is_refused_and_names_the_empty_regions():
    K = _K()
    centres = [(480 + 20 * math.cos(a), 300 + 20 * math.sin(a)) for a in np.linspace(0, 6, 12)]
    views = _synthetic_views(K, (960, 600), centres, tilt_deg=25, depth_m=1.2)
    with pytest.raises(CalibrationRefused) as refused:
        charuco.calibrate(views, (960, 600), BOARD)
    message = str(refused.value)
    assert "cover the image poorly" in message and "60% needed" in message
    assert "top-left corner" in message and "\n" not in message


def test_views_without_tilt_are_refused():
    K = _K()
    centres = [(u, v) for v in (120, 300, 480) for u in (150, 480, 810)] + [(300, 200), (650, 420)]
    views = _synthetic_views(K, (960, 600), centres, tilt_deg=0.0, depth_m=0.5)
    with pytest.raises(CalibrationRefused, match="tilted"):
        charuco.calibrate(views, (960, 600), BOARD, distortion_model="none")
    # the same layout with tilted boards passes and recovers the exact K
    tilted = _synthetic_views(K, (960, 600), centres, tilt_deg=30.0, depth_m=0.5)
    result = charuco.calibrate(tilted, (960, 600), BOARD, distortion_model="none")
    assert result.rms_px < 1e-3 and np.allclose(result.K, K, atol=1e-3)


# =========================================================================== simulated calibration
def test_sim_calibration_recovers_the_true_intrinsics(board_rig, sim_views, tmp_path):
    renderer, _ = board_rig
    _, views = sim_views
    result = charuco.calibrate(views, SIM_SIZE, BOARD)
    truth = renderer.intrinsics()
    figures, bad = cc.compare_with_truth(result, truth)
    assert not bad, bad
    assert result.rms_px <= 0.1
    assert abs(figures["fx_error_rel"]) <= 1e-3 and abs(figures["fy_error_rel"]) <= 1e-3
    assert abs(figures["cx_error_px"]) <= 1.0 and abs(figures["cy_error_px"]) <= 1.0
    assert len(result.per_view_rms_px) == len(result.view_names) >= 20
    path = save_camera_info(result.intrinsics("sim_cage_camera"), tmp_path / "cam.yaml", "test")
    loaded = load_camera_info(path)
    assert (loaded.width, loaded.height) == SIM_SIZE and loaded.camera_name == "sim_cage_camera"
    assert np.allclose(loaded.K, result.K) and np.allclose(loaded.D, result.D)


def test_outlier_views_are_dropped(board_rig, sim_views):
    _, views = sim_views
    spoiled = list(views)
    bad = spoiled[4]
    noise = np.random.default_rng(0).normal(0.0, 2.0, bad.img_points_px.shape).astype(np.float32)
    spoiled[4] = BoardView(bad.obj_points_m, bad.img_points_px + noise, bad.ids, "spoiled")
    result = charuco.calibrate(spoiled, SIM_SIZE, BOARD)
    assert any(name.startswith("spoiled") for name in result.dropped_views)
    assert "spoiled" not in result.view_names and result.rms_px <= 0.1


# =========================================================================== hand-eye, synthetic
def _random_T(rng, rotation_scale=1.0, translation_scale_m=0.5):
    return make_T(rng.normal(size=3) * rotation_scale, rng.normal(size=3) * translation_scale_m)


@pytest.mark.parametrize("method", ["shah", "li", "best"])
def test_hand_eye_recovers_x_and_y_from_noiseless_data(method):
    rng = np.random.default_rng(7)
    X, Y = _random_T(rng), _random_T(rng)            # T_flange_marker, T_base_camera
    A = [_random_T(rng) for _ in range(12)]           # T_base_flange
    B = [invert_T(Y) @ a @ X for a in A]             # T_camera_marker
    Y_est, X_est, res = he.solve_robot_world_hand_eye(A, B, method)
    assert np.max(np.abs(Y_est - Y)) < 1e-6 and np.max(np.abs(X_est - X)) < 1e-6
    assert res.max_position_mm < 1e-6 and res.max_rotation_deg < 1e-4


def test_hand_eye_refuses_bad_input():
    rng = np.random.default_rng(1)
    A = [_random_T(rng) for _ in range(4)]
    with pytest.raises(he.HandEyeCalibrationError, match="4 robot poses but 3 marker poses"):
        he.solve_robot_world_hand_eye(A, A[:3])
    with pytest.raises(he.HandEyeCalibrationError, match="at least 3 samples"):
        he.solve_robot_world_hand_eye(A[:2], A[:2])
    broken = A[0].copy()
    broken[:3, :3] *= 2.0
    with pytest.raises(he.HandEyeCalibrationError, match=r"T_camera_marker_list\[1\]"):
        he.solve_robot_world_hand_eye(A[:3], [A[0], broken, A[2]])


def test_outlier_rejection_and_reprojection_refinement_on_synthetic_corners():
    rng = np.random.default_rng(3)
    K = _K((1920, 1200))
    Y = make_T(cv2.Rodrigues(np.array([math.pi, 0.0, 0.0]))[0], (0.5, 0.0, 1.35))
    X = hem.tcp_cube_marker_pose(0.04, 0.12)
    corners = marker_corners_m(0.03)
    A, B, images = [], [], []
    for _ in range(15):
        T_camera_marker = make_T(np.array([math.pi, 0, 0]) + rng.normal(size=3) * 0.4,
                                    (rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.9, 1.2)))
        A.append(Y @ T_camera_marker @ invert_T(X))
        B.append(T_camera_marker)
        images.append(he.project_points(T_camera_marker, corners, K, None))
    flipped = list(B)
    flipped[5] = B[5] @ make_T(np.array([0.5, 0.0, 0.0]), (0.0, 0.0, 0.0))   # a wrong marker pose
    Y_est, X_est, res, kept = he.solve_rejecting_outliers(A, flipped)
    assert 5 not in kept and len(kept) == 14
    assert he.pose_error(Y_est, Y)[0] < 1e-6
    start_Y = Y @ make_T(np.array([0.01, -0.01, 0.02]), (0.005, -0.003, 0.004))
    start_X = X @ make_T(np.array([-0.02, 0.01, 0.0]), (0.002, 0.001, -0.003))
    Y_ref, X_ref, rms_px = he.refine_by_reprojection(A, [corners] * len(A), images, K, None, start_Y, start_X)
    assert rms_px < 1e-6
    assert he.pose_error(Y_ref, Y)[0] < 1e-7 and he.pose_error(Y_ref, Y)[1] < 1e-5
    assert he.pose_error(X_ref, X)[0] < 1e-7


def test_planned_poses_are_reachable_diverse_and_in_view(scene):
    from cube_sorter_robot.kinematics import CrsKinematics

    kinematics = CrsKinematics()
    T_base_camera = np.array(scene.camera.T_base_optical())
    K = np.array(scene.camera.camera_matrix())
    X = hem.tcp_cube_marker_pose(scene.cube_size_m, 0.12)
    poses = he.plan_poses(kinematics, T_base_camera, K, (1920, 1200), X, 0.03, 20, seed=0)
    assert len(poses) == 20
    camera = T_base_camera[:3, 3]
    for pose in poses:
        assert kinematics.within_limits(pose.q_rad)
        assert np.allclose(kinematics.fk(pose.q_rad) @ X, pose.T_base_marker, atol=1e-9)
        to_camera = camera - pose.T_base_marker[:3, 3]
        facing = pose.T_base_marker[:3, 2] @ to_camera / np.linalg.norm(to_camera)
        assert facing > math.cos(math.radians(60)) and 15.0 <= pose.tilt_deg
        assert 0 < pose.image_px[0] < 1920 and 0 < pose.image_px[1] < 1200
    spread = he.rotation_spread_deg([p.T_base_flange for p in poses])
    assert np.sum(spread >= 30.0) >= 2, spread


# =========================================================================== hand-eye, simulated
@pytest.mark.slow
def test_sim_hand_eye_recovers_the_camera_pose(scene, tmp_path, capsys):
    out = tmp_path / "hand_eye.yaml"
    started = time.monotonic()
    rc = che.main(["--sim", "--poses", "20", "--out", str(out),
                   "--scene", str(Path(__file__).resolve().parents[2] / "config" / "scenes" / "default.yaml")])
    printed = capsys.readouterr()
    assert rc == 0, printed.err
    T_base_camera = load_hand_eye(out)
    t_err_m, r_err_deg = he.pose_error(T_base_camera, np.array(scene.camera.T_base_optical()))
    assert t_err_m < 0.5e-3 and r_err_deg < 0.05, (t_err_m, r_err_deg)   # issue 4's bounds
    assert "translation error" in printed.out and "rotation error" in printed.out
    import yaml

    doc = yaml.safe_load(out.read_text())
    assert len(doc["samples"]) >= 15 and "flange_marker" in doc and doc["residuals"]["reprojection_rms_px"] < 0.2
    assert time.monotonic() - started < 60


def test_hand_eye_marker_corners_are_unbiased_on_renders(scene):
    """The edge-line corner refinement against the true corners of the rendered cube."""
    from cube_sorter_robot import markers
    from cube_sorter_robot.kinematics import CrsKinematics

    face = markers.marker_face_image(scene.dictionary, 49, 0.04, 0.03, min_face_px=512)
    renderer = cc.SimTargetRenderer(scene, face, 0.04, 0.04)
    try:
        kinematics = CrsKinematics()
        X = hem.tcp_cube_marker_pose(0.04, 0.12)
        K = renderer.intrinsics().K
        poses = he.plan_poses(kinematics, renderer.T_base_camera(), K, (1920, 1200), X, 0.03, 6, seed=1)
        detector = hem.make_detector(scene.dictionary)
        errors, inward_px = [], []
        for pose in poses:
            renderer.set_arm(pose.q_rad)
            renderer.set_target(renderer.flange_pose() @ X)
            gray = cv2.cvtColor(renderer.render(), cv2.COLOR_BGR2GRAY)
            corners, why = hem.detect_marker(gray, detector, 49)
            assert corners is not None, why
            truth = he.project_points(invert_T(renderer.T_base_camera()) @ kinematics.fk(pose.q_rad) @ X,
                                      marker_corners_m(0.03), K, None)
            inwards = truth.mean(axis=0) - truth
            inwards /= np.linalg.norm(inwards, axis=1, keepdims=True)
            errors.append(corners - truth)
            inward_px.append(np.sum((corners - truth) * inwards, axis=1))
    finally:
        renderer.close()
    errors = np.concatenate(errors)
    # cornerSubPix alone: 0.24 px RMS, its corners 0.18 px inwards on average (the marker
    # looks 1 % too far away)
    assert np.sqrt(np.mean(np.sum(errors ** 2, axis=1))) < 0.15
    assert abs(np.mean(np.concatenate(inward_px))) < 0.05


# =========================================================================== the command lines
@pytest.mark.parametrize("args", [[], ["--images", "a", "--sim"], ["--sim", "--squares", "7y5"],
                                  ["--sim", "--marker-size", "0.05"], ["--sim", "--views", "0"],
                                  ["--sim", "--dictionary", "DICT_NOPE"]])
def test_calibrate_camera_bad_arguments_exit_2_without_traceback(args, ros_env):
    result = _run("calibrate_camera", *args, env=ros_env)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "usage:" in result.stderr


def test_calibrate_camera_with_an_empty_folder_exits_1_with_one_line(tmp_path, ros_env):
    result = _run("calibrate_camera", "--images", str(tmp_path), env=ros_env)
    assert result.returncode == 1
    assert result.stderr.strip().count("\n") == 0 and "no images found" in result.stderr
    assert "Traceback" not in result.stderr


def test_calibrate_camera_from_images_writes_a_camera_info(board_rig, sim_views, tmp_path, ros_env):
    renderer, _ = board_rig
    images, _ = sim_views
    folder = tmp_path / "shots"
    folder.mkdir()
    for i, image in enumerate(images):
        cv2.imwrite(str(folder / f"shot_{i:02d}.png"), image)
    (folder / "notes.txt").write_text("not an image")
    out = tmp_path / "calibrated" / "cam.yaml"
    result = _run("calibrate_camera", "--images", str(folder), "--out", str(out), env=ros_env)
    assert result.returncode == 0, result.stderr
    assert "RMS reprojection error" in result.stdout and "shot_00.png" in result.stdout
    cam = load_camera_info(out)
    assert (cam.width, cam.height) == SIM_SIZE
    assert abs(cam.fx / renderer.intrinsics().fx - 1.0) < 1e-3


def test_calibrate_camera_refusal_is_one_line(tmp_path, sim_views, ros_env):
    images, _ = sim_views
    for i, image in enumerate(images[:6]):
        cv2.imwrite(str(tmp_path / f"shot_{i}.png"), image)
    result = _run("calibrate_camera", "--images", str(tmp_path), env=ros_env)
    assert result.returncode == 1
    assert result.stderr.strip().count("\n") == 0 and "too few usable views" in result.stderr


def test_print_board_writes_a_detectable_board(tmp_path, ros_env):
    out = tmp_path / "board.png"
    result = _run("calibrate_camera", "--print-board", str(out), "--pixels-per-square", "80", env=ros_env)
    assert result.returncode == 0, result.stderr
    assert "dpi" in result.stdout
    image = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert image.shape == (5 * 80 + 80, 7 * 80 + 80)
    assert len(charuco.detect_board(image, BOARD)[2]) == 24


@pytest.mark.slow
def test_calibrate_camera_live_collects_views_from_the_topic(ros_context, executor, spin_until, sim_views,
                                                             tmp_path, ros_env):
    """calibrate_camera --live in a subprocess, fed rendered frames on camera/image_raw."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image

    from cube_sorter_vision.ros_image import image_to_msg

    images, _ = sim_views
    node = rclpy.create_node("fake_camera", context=ros_context)
    executor.add_node(node)
    publisher = node.create_publisher(Image, "camera/image_raw", qos_profile_sensor_data)
    frame = {"i": 0}

    def publish():
        # each image twice in a row, so that the board "holds still" between two frames
        publisher.publish(image_to_msg(images[(frame["i"] // 2) % len(images)], "bgr8"))
        frame["i"] += 1

    node.create_timer(0.05, publish)
    out = tmp_path / "live.yaml"
    process = subprocess.Popen(
        [sys.executable, "-m", "cube_sorter_vision.calibrate_camera", "--live", "--views", "15",
         "--min-motion-px", "5", "--timeout", "60", "--out", str(out)],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        assert spin_until(executor, lambda: process.poll() is not None, timeout_s=90.0)
        stdout, stderr = process.communicate(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 0, stderr
    assert "view 15/15 kept" in stdout
    assert load_camera_info(out).width == SIM_SIZE[0]


@pytest.mark.parametrize("args", [[], ["--sim", "--live"], ["--sim", "--poses", "-3"],
                                  ["--sim", "--resolution", "big"]])
def test_calibrate_hand_eye_bad_arguments_exit_2_without_traceback(args, ros_env):
    result = _run("calibrate_hand_eye", *args, env=ros_env)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "usage:" in result.stderr


def test_calibrate_hand_eye_with_a_missing_scene_exits_1(tmp_path, ros_env):
    result = _run("calibrate_hand_eye", "--sim", "--scene", str(tmp_path / "nope.yaml"),
                  "--out", str(tmp_path / "he.yaml"), env=ros_env)
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "nope.yaml" in result.stderr and not (tmp_path / "he.yaml").exists()
