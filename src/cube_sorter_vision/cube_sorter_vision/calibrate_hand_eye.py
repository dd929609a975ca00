"""calibrate_hand_eye: the camera's pose in base_link from a marker the robot holds.

    ros2 run cube_sorter_vision calibrate_hand_eye --sim [--scene FILE] [--poses N] [--out FILE]
    ros2 run cube_sorter_vision calibrate_hand_eye --live [--pick X Y [--pick-yaw RAD]] [--no-prompt]
        [--put-back] [--poses N] [--hand-eye-guess FILE] [--camera-info FILE] [--out FILE]

Robot-world hand-eye calibration, camera fixed in the cell (spec Vision 2, seed II.B): the
gripper holds a marker cube with a constant transform X = T_flange_marker; the robot moves
through poses in view; each pose pairs A_i = T_base_flange (forward kinematics of the joint
angles) with B_i = T_camera_marker (ArUco detection with sub-pixel corners, solvePnP
IPPE_SQUARE); ``A_i X = Y B_i`` is solved with cv2.calibrateRobotWorldHandEye (Shah and Li,
the better by residual kept; samples that disagree with the rest, such as a marker pose
flipped by the plane ambiguity, are dropped and the solve repeated), then refined on the
corners' reprojection error (hand_eye_calibration.py); Y = T_base_camera is written with
save_hand_eye. The marker corners are the intersections of its border lines fitted to
sub-pixel edge points (``refine_marker_corners``), which removes the inward bias of
cornerSubPix on a blurred marker.

--sim: the scene's MuJoCo world is rendered from its cage camera. The calibration cube (the
scene's cube size and marker size, one marker of id --marker-id on the face along the TCP's
+y axis, the others blank) is drawn rigidly at the TCP, held between the fingers: this is
calibration imagery, not a grasp, so the renderer places it (a rendering-only body, no
physics). The robot poses are planned with CrsKinematics.ik (within joint limits, marker
facing the camera, diverse); the plan uses the scene's nominal camera pose, the solution
only the images and the joint angles. The result is compared with the true camera pose.
Samples whose marker is unseen or whose pose is ambiguous are skipped with a warning.

--live: the same calibration on a running cell, through the ROS graph only, so it works alike
on the real one (robot_node backend crs97, a real camera_node) and the simulated one
(robot_node backend mujoco, camera_node backend sim; there the cube is a scene cube, picked
and held by contact and friction). The ROS side is live_cell.py, the planning
hand_eye_live.py. In order:
1. Wait for robot/status and joint_states (--connect-timeout; not there: "is robot_node
   running?"), refuse a robot in error or e-stop, find the camera (camera/image_raw, its QoS
   matched; camera/trigger when offered). Intrinsics: --camera-info, else the camera_info
   sent with the frames.
2. The cube into the gripper. --pick X Y: a photo with the arm turned away (motion.py
   plan_photo) gives the yaw (unless --pick-yaw) and the id (unless --marker-id) of the
   marker facing up nearest X, Y (through the guessed camera pose); cube_sorter_robot's
   MotionPlanner plans approach, open, descend, close, lift (tool down, collision-checked);
   the fingers close --grip-squeeze narrower than the cube (a firmer grip did not change the
   slip below). Without --pick: the tool points down at LOAD_TCP_M with open fingers, the
   operator puts the cube between them and presses Enter (--no-prompt: no wait), the
   fingers close. Either way the grip is checked (robot/
   status gripper_opening within motion.GRIP_WIDTH_TOLERANCE_M of the cube size, after
   closing and after the lift): holding nothing is refused.
3. The poses: he.plan_poses with the guess (--hand-eye-guess, default the config's
   hand_eye/sim_default.yaml; to about 5 deg and 5 cm) and the nominal T_flange_marker of
   the face along the TCP's +y; the waist in front and the elbow as at home (q3 <= 0); the
   marker centre in hand_eye_live.CALIBRATION_REGION_M (0.15 m and more above the table);
   spares for skipped ones; visited in a short tour (hand_eye_live.order_poses).
4. Per pose: a joint-space move (trajectory.rest_to_rest at --speed-scale, checked by FK to
   keep the arm, the gripper and the cube --min-height above the table, else through the
   lifted waypoint above the pick, else the pose is skipped), --settle-s of robot time after
   robot/status reports the trajectory finished, a frame stamped after that (triggered), the
   joint state stamped nearest the frame (within --max-stamp-gap, the arm at rest). The
   same marker is on all six faces, so several may be in the image: the detection kept is
   the one whose normal and centre, through the guess, match the calibrated face (within
   30 deg and 150 mm; adjacent faces are 90 deg apart); none or two: skipped. One line per
   pose: "pose n/N: seen: ..." or "pose n/N: skipped: why".
5. The solve and the YAML as in --sim (source "calibrate_hand_eye --live, robot_node backend
   ..."). When /sim/world_state is published (the mujoco backend) and simulates --scene's
   cubes, the result is compared with that scene's true camera pose, and the tool prints
   how far the held cube moved in the grip over the samples (the model assumes it does not)
   and how well FK matches the simulated flange. No bounds are enforced in --live.
6. --put-back: the cube back where it was picked (the planner's lower, open, retreat), or,
   loaded by hand, the fingers open at the loading pose.
Measured in simulation (one cube, default settings, 15 poses, ~10 s of wall time): 0.9 to
1.8 mm and 0.05 to 0.09 deg from the true camera pose, short of issue 4's 0.5 mm / 0.05 deg:
in the MuJoCo model the grasped cube slides along the finger pads while the arm moves (about
proportionally to the speed: 1.1 to 1.8 mm over a run at the default 10 %, 4.5 mm at 50 %;
in a trial MuJoCo's noslip solver did not stop it), and the solve assumes a constant
T_flange_marker.
Not checked during --live moves: the arm against itself and the held cube, and anything on
the table (keep the region in front of the robot clear above --min-height). Ctrl-C stops the
tool, not a move robot_node is running (use robot/estop).

Output: per sample a line; the residuals of the solve (marker position [mm] and rotation
[deg] through the robot against through the camera, corner reprojection [px]); in --sim the
errors of T_base_camera against the truth (translation [mm], rotation [deg]); the YAML
(--out, default $CUBE_SORTER_CONFIG/hand_eye/calibrated.yaml) with T_base_camera,
T_flange_marker, the residuals and the samples.

Exit status: 0 ok; 1 refused or failed (reason on stderr: too few samples, poses not diverse,
outside the sim bounds, no robot_node or camera_node, robot in error or e-stop, a move
refused, a grasp holding nothing, timeouts); 2 bad arguments.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import replace
from typing import Sequence

import cv2
import numpy as np

from . import hand_eye_calibration as he
from .camera_info import CameraInfoError, CameraIntrinsics, load_camera_info
from .hand_eye import save_hand_eye
from .hand_eye_calibration import HandEyeCalibrationError
from .cli_types import fraction as _fraction
from .cli_types import non_negative_float as _non_negative_float, pair as _pair, positive_float as _positive_float, \
    positive_int as _positive_int

PROG = "calibrate_hand_eye"

#: Acceptance bounds of the simulated calibration against the true camera pose (issue 4).
SIM_MAX_TRANSLATION_MM = 0.5
SIM_MAX_ROTATION_DEG = 0.05
#: Samples needed, and the rotation spread (30 deg about at least two axes, issue 4).
MIN_SAMPLES = 15
MIN_SPREAD_DEG = 30.0
#: A marker pose is ambiguous when IPPE's second solution reprojects almost as well.
AMBIGUITY_RATIO = 2.0
#: A marker whose pose reprojects worse than this [px] is not trusted.
MAX_PNP_RMS_PX = 1.0


class CliError(Exception):
    """A failure to report in one line with exit status 1."""


def _config(*parts: str) -> str:
    return os.path.join(os.environ.get("CUBE_SORTER_CONFIG", "config"), *parts)


# =========================================================================== vision
def marker_corners_m(marker_size_m: float) -> np.ndarray:
    """The corners of a square marker in its own frame (x right, y up, z out of the face),
    in OpenCV's order (top-left, top-right, bottom-right, bottom-left), shape (4, 3) [m]."""
    h = 0.5 * float(marker_size_m)
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def make_detector(dictionary_name: str) -> cv2.aruco.ArucoDetector:
    """An ArucoDetector with sub-pixel corner refinement."""
    if not (dictionary_name.startswith("DICT_") and hasattr(cv2.aruco, dictionary_name)):
        raise ValueError(f"unknown cv2.aruco dictionary {dictionary_name!r}")
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementMaxIterations = 100
    params.cornerRefinementMinAccuracy = 0.001
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary_name))
    return cv2.aruco.ArucoDetector(dictionary, params)


def detect_marker(gray: np.ndarray, detector: cv2.aruco.ArucoDetector, marker_id: int) -> tuple[np.ndarray | None, str]:
    """The four corners (4, 2) [px] of marker ``marker_id`` (ArucoDetector, then
    ``refine_marker_corners``), or (None, why not)."""
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None:
        return None, "no marker seen"
    found = [c.reshape(4, 2) for c, i in zip(corners, ids.ravel()) if int(i) == int(marker_id)]
    if not found:
        return None, f"marker {marker_id} not seen (saw {sorted(int(i) for i in ids.ravel())})"
    if len(found) > 1:
        return None, f"marker {marker_id} seen {len(found)} times"
    refined = refine_marker_corners(gray, found[0], detector.getDictionary().markerSize + 2)
    if refined is None:
        return None, f"marker {marker_id}: its border edges could not be measured (too small or blurred)"
    return refined, ""


def refine_marker_corners(gray: np.ndarray, corners_px: np.ndarray, cells: int, samples: int = 24
                          ) -> np.ndarray | None:
    """Marker corners as intersections of the four border lines, each fitted to sub-pixel
    edge points (the 50 % grey level crossing across the edge).

    cornerSubPix puts the corner of a blurred dark square inside the square: on renders of the
    simulated cube its corners sat 0.18 px inwards on average (0.24 px RMS against the truth),
    which made the 30 mm marker look 1 % farther than it is. Straight edges stay where they
    are under a symmetric blur, so their lines meet at the true corner (measured: 0.00 px
    inwards, 0.08 px RMS). ``cells``: the marker's side in cells (bits + 2 border cells); the
    grey profile across each edge reaches 0.35 cell to either side, staying within the black
    border inside and the white margin outside (which must be at least that wide).

    Returns the refined corners (4, 2) [px], or None when an edge has too little contrast.
    """
    gray_f = np.asarray(gray, np.float32)
    c = np.asarray(corners_px, float).reshape(4, 2)
    centre = c.mean(axis=0)
    lines = []
    for k in range(4):
        p0, p1 = c[k], c[(k + 1) % 4]
        length = float(np.linalg.norm(p1 - p0))
        if length < 4.0:
            return None
        d = (p1 - p0) / length
        n = np.array([-d[1], d[0]])
        if n @ (0.5 * (p0 + p1) - centre) < 0.0:
            n = -n                                  # n points out of the marker
        half_width = float(np.clip(0.35 * length / cells, 1.0, 4.0))
        step = 0.25
        offsets = np.arange(-half_width, half_width + 1e-9, step)
        along = np.linspace(0.15, 0.85, samples) * length   # away from the corners
        points = p0 + along[:, None, None] * d + offsets[None, :, None] * n
        profiles = cv2.remap(gray_f, points[..., 0].astype(np.float32), points[..., 1].astype(np.float32),
                             cv2.INTER_LINEAR)
        edge = []
        for i, row in enumerate(profiles):
            dark, light = float(row[:3].mean()), float(row[-3:].mean())
            if light - dark < 20.0:
                continue
            level = 0.5 * (dark + light)
            above = np.nonzero(row >= level)[0]
            if len(above) == 0 or above[0] == 0:
                continue
            j = int(above[0])
            fraction = (level - row[j - 1]) / max(float(row[j] - row[j - 1]), 1e-6)
            edge.append(p0 + along[i] * d + (offsets[j - 1] + fraction * step) * n)
        if len(edge) < samples // 2:
            return None
        edge = np.array(edge)
        mean = edge.mean(axis=0)
        direction = np.linalg.svd(edge - mean)[2][0]
        lines.append((mean, direction))
    refined = []
    for k in range(4):   # corner k is where the sides k-1 and k meet
        (m1, d1), (m2, d2) = lines[k - 1], lines[k]
        try:
            s = np.linalg.solve(np.column_stack([d1, -d2]), m2 - m1)
        except np.linalg.LinAlgError:
            return None
        refined.append(m1 + s[0] * d1)
    refined = np.array(refined)
    if np.max(np.linalg.norm(refined - c, axis=1)) > 2.0:   # the lines do not agree with the detection
        return None
    return refined


def marker_pose(corners_px: np.ndarray, marker_size_m: float, K: np.ndarray, D: np.ndarray,
                allow_ambiguous: bool = False) -> tuple[np.ndarray | None, float, str]:
    """``T_camera_marker`` (4x4, m) from the corners by solvePnP IPPE_SQUARE.

    Returns ``(T, rms_px, "")``, or ``(None, rms_px, why)`` when the pose is ambiguous (the
    second IPPE solution reprojects within AMBIGUITY_RATIO of the first; with
    ``allow_ambiguous`` the better one is returned all the same: a marker seen squarely has
    a well-defined centre and in-plane rotation, only its tilt is uncertain) or poor.
    """
    obj = marker_corners_m(marker_size_m)
    count, rvecs, tvecs, errors = cv2.solvePnPGeneric(obj, corners_px.reshape(4, 1, 2), K, D,
                                                      flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if count < 1:
        return None, math.inf, "solvePnP found no pose"
    errors = np.asarray(errors, float).ravel()
    order = np.argsort(errors)
    best = int(order[0])
    rms = float(errors[best])
    if rms > MAX_PNP_RMS_PX:
        return None, rms, f"marker pose reprojects with {rms:.2f} px"
    if count > 1 and errors[int(order[1])] < AMBIGUITY_RATIO * rms + 1e-3 and not allow_ambiguous:
        return None, rms, (f"ambiguous marker pose (the two IPPE solutions reproject with "
                           f"{rms:.3f} and {errors[int(order[1])]:.3f} px); tilt the marker more")
    return he.make_T(np.asarray(rvecs[best]).ravel(), np.asarray(tvecs[best]).ravel()), rms, ""


# =========================================================================== simulation
def tcp_cube_marker_pose(cube_size_m: float, tcp_offset_m: float) -> np.ndarray:
    """``T_flange_marker`` of the simulated calibration cube: the cube's centre at the TCP
    (``tcp_offset_m`` along flange z), its marker on the face along flange +y; marker x is
    flange z (along the tool), marker y flange x, marker z (out of the face) flange y."""
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    T[:3, 3] = (0.0, 0.5 * float(cube_size_m), float(tcp_offset_m))
    return T


def _free_marker_id(scene) -> int:
    from cube_sorter_robot.scene import aruco_dictionary_size

    used = {int(c.marker_id) for c in scene.cubes} | {int(b) for b in scene.box_marker_ids} \
        | {int(b.marker_id) for b in scene.boxes}
    for marker_id in range(aruco_dictionary_size(scene.dictionary) - 1, -1, -1):
        if marker_id not in used:
            return marker_id
    raise CliError(f"every id of {scene.dictionary} is used by the scene; pass --marker-id")


def run_sim(args) -> int:
    from cube_sorter_robot import markers, mjcf
    from cube_sorter_robot.kinematics import CrsKinematics
    from cube_sorter_robot.scene import load_scene

    from .calibrate_camera import SimTargetRenderer

    scene = load_scene(args.scene)
    width, height = args.resolution or (scene.camera.width, scene.camera.height)
    cube_size = args.cube_size or float(scene.cube_size)
    marker_size = args.marker_size or float(scene.cube_marker_size)
    if not marker_size < cube_size:
        raise CliError(f"the marker ({marker_size} m) must be smaller than the cube face ({cube_size} m)")
    marker_id = _free_marker_id(scene) if args.marker_id is None else args.marker_id
    try:
        face = markers.marker_face_image(scene.dictionary, marker_id, cube_size, marker_size, min_face_px=512)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    kinematics = CrsKinematics()
    T_flange_marker_true = tcp_cube_marker_pose(cube_size, mjcf.TCP_OFFSET_M)

    renderer = SimTargetRenderer(scene, face, cube_size, cube_size, width, height)
    try:
        truth = renderer.intrinsics()
        T_base_camera_true = renderer.T_base_camera()
        camera = _load_intrinsics(args.camera_info, (width, height)) if args.camera_info else truth
        print(f"simulated camera {width}x{height}; intrinsics: "
              f"{args.camera_info or 'the true ones of the simulated camera'}")
        print(f"calibration cube {cube_size * 1000:g} mm at the TCP, marker {marker_id} of {scene.dictionary}, "
              f"{marker_size * 1000:g} mm, on the face along the TCP's +y axis")
        planned = he.plan_poses(kinematics, T_base_camera_true, truth.K, (width, height), T_flange_marker_true,
                                marker_size, args.poses, seed=args.seed)
        print(f"planned {len(planned)} poses (CrsKinematics.ik, within joint limits, marker facing the camera)")
        if len(planned) < args.poses:
            print(f"warning: only {len(planned)} of {args.poses} poses could be planned", file=sys.stderr)
        detector = make_detector(scene.dictionary)
        samples = []
        started = time.monotonic()
        for i, pose in enumerate(planned):
            renderer.set_arm(pose.q_rad)
            renderer.set_gripper(cube_size)
            # rendering only: the cube is drawn rigidly at the rendered flange, not grasped
            renderer.set_target(renderer.flange_pose() @ T_flange_marker_true)
            image = renderer.render()
            if args.save_images:
                os.makedirs(args.save_images, exist_ok=True)
                cv2.imwrite(os.path.join(args.save_images, f"pose_{i:03d}.png"), image)
            sample = _measure(i, pose.q_rad, cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), detector, marker_id,
                              marker_size, camera, kinematics)
            if sample is not None:
                samples.append(sample)
        print(f"rendered and measured {len(planned)} poses in {time.monotonic() - started:.1f} s")
    finally:
        renderer.close()

    T_base_camera, T_flange_marker, residuals, method = _solve(samples, camera, marker_size, args)
    t_err, r_err = he.pose_error(T_base_camera, T_base_camera_true)
    x_t_err, x_r_err = he.pose_error(T_flange_marker, T_flange_marker_true)
    print(f"T_base_camera against the true camera pose: translation error {t_err * 1000:.3f} mm, "
          f"rotation error {r_err:.4f} deg")
    print(f"T_flange_marker against the true cube mounting: translation error {x_t_err * 1000:.3f} mm, "
          f"rotation error {x_r_err:.4f} deg")
    bad = []
    if t_err * 1000.0 > SIM_MAX_TRANSLATION_MM:
        bad.append(f"translation error {t_err * 1000:.3f} mm > {SIM_MAX_TRANSLATION_MM} mm")
    if r_err > SIM_MAX_ROTATION_DEG:
        bad.append(f"rotation error {r_err:.4f} deg > {SIM_MAX_ROTATION_DEG} deg")
    if bad and not args.no_bounds:
        raise CliError("simulated calibration outside the bounds: " + "; ".join(bad) + " (nothing written)")
    source = (f"calibrate_hand_eye --sim, scene '{scene.name}', {len(samples)} samples, {method}; "
              f"error against the simulated truth {t_err * 1000:.3f} mm, {r_err:.4f} deg")
    _write(args.out, T_base_camera, T_flange_marker, residuals, samples, method, source,
           {"dictionary": scene.dictionary, "id": int(marker_id), "size_m": float(marker_size)})
    return 0


def _load_intrinsics(path: str, size: tuple[int, int]) -> CameraIntrinsics:
    camera = load_camera_info(path)
    if (camera.width, camera.height) != tuple(size):
        raise CliError(f"{path} describes a {camera.width}x{camera.height} camera, the images are "
                       f"{size[0]}x{size[1]}")
    return camera


def _measure(index: int, q_rad: np.ndarray, gray: np.ndarray, detector, marker_id: int, marker_size: float,
             camera: CameraIntrinsics, kinematics) -> dict | None:
    """One sample: A_i from the joints, B_i from the image; None (with a warning) when the
    marker is unseen or its pose ambiguous."""
    corners, why = detect_marker(gray, detector, marker_id)
    if corners is None:
        print(f"warning: pose {index}: {why}; sample skipped", file=sys.stderr)
        return None
    T_camera_marker, rms, why = marker_pose(corners, marker_size, camera.K, camera.D)
    if T_camera_marker is None:
        print(f"warning: pose {index}: {why}; sample skipped", file=sys.stderr)
        return None
    centre = corners.mean(axis=0)
    print(f"pose {index:3d}: q = [{', '.join(f'{v:7.2f}' for v in np.degrees(q_rad))}] deg, marker at "
          f"({centre[0]:6.1f}, {centre[1]:6.1f}) px, {np.linalg.norm(T_camera_marker[:3, 3]):.3f} m away, "
          f"PnP {rms:.3f} px")
    return {"index": index, "q_rad": np.asarray(q_rad, float), "T_base_flange": kinematics.fk(q_rad),
            "T_camera_marker": T_camera_marker, "corners_px": corners}


def _solve(samples: list[dict], camera: CameraIntrinsics, marker_size: float, args):
    if len(samples) < args.min_samples:
        raise CliError(f"too few samples: {len(samples)} usable, {args.min_samples} needed "
                       "(markers unseen or ambiguous: see the warnings)")
    A = [s["T_base_flange"] for s in samples]
    B = [s["T_camera_marker"] for s in samples]
    spread = he.rotation_spread_deg(A)
    print(f"flange rotation spread about the mean frame's x, y, z: "
          f"{spread[0]:.0f}, {spread[1]:.0f}, {spread[2]:.0f} deg")
    if np.sum(spread >= MIN_SPREAD_DEG) < 2:
        raise CliError(f"the poses are not diverse enough: the rotations span {spread.round(0).tolist()} deg, "
                       f"{MIN_SPREAD_DEG:g} deg or more about at least two axes is needed")
    candidates = {}
    for method in (["shah", "li"] if args.method == "best" else [args.method]):
        Y, X, res, kept = he.solve_rejecting_outliers(A, B, method)
        candidates[method] = (Y, X, res, kept)
        print(f"{method}: {res.summary()}")
    method = min(candidates, key=lambda m: candidates[m][2].rms_position_mm)
    Y, X, res, kept = candidates[method]
    print(f"kept: {method}")
    if len(kept) < len(samples):
        for i in sorted(set(range(len(samples))) - set(kept)):
            print(f"warning: pose {samples[i]['index']}: the marker pose disagrees with the robot's motion "
                  "(a flipped plane ambiguity?); sample skipped", file=sys.stderr)
        samples[:] = [samples[i] for i in kept]
        A, B = [A[i] for i in kept], [B[i] for i in kept]
        if len(samples) < args.min_samples:
            raise CliError(f"too few samples: {len(samples)} agree with each other, {args.min_samples} needed")
    if not args.no_refine:
        obj = [marker_corners_m(marker_size)] * len(samples)
        img = [s["corners_px"] for s in samples]
        Y, X, rms_px = he.refine_by_reprojection(A, obj, img, camera.K, camera.D, Y, X)
        res = he.residuals(A, B, Y, X)
        res = he.HandEyeResiduals(res.position_error_mm, res.rotation_error_deg, rms_px)
        method += " + reprojection refinement"
        print(f"refined: {res.summary()}")
    for i, (p, r) in enumerate(zip(res.position_error_mm, res.rotation_error_deg)):
        print(f"  sample {i:3d}: marker position residual {p:.3f} mm, rotation residual {r:.3f} deg")
    t = Y[:3, 3]
    rpy = np.degrees(_rpy(Y[:3, :3]))
    print(f"T_base_camera: translation [{t[0]:.5f}, {t[1]:.5f}, {t[2]:.5f}] m, "
          f"roll/pitch/yaw [{rpy[0]:.3f}, {rpy[1]:.3f}, {rpy[2]:.3f}] deg")
    return Y, X, res, method


def _rpy(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw [rad] with R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return np.array([math.atan2(R[2, 1], R[2, 2]), math.asin(max(-1.0, min(1.0, -R[2, 0]))),
                     math.atan2(R[1, 0], R[0, 0])])


def _write(out: str, T_base_camera, T_flange_marker, residuals, samples, method, source, marker) -> None:
    def transform(T):
        return {"translation": [float(v) for v in T[:3, 3]], "rotation": [float(v) for v in T[:3, :3].ravel()]}

    extra = {
        "rms_error_m": residuals.rms_position_mm / 1000.0,
        "method": method,
        "residuals": {"rms_position_mm": residuals.rms_position_mm, "max_position_mm": residuals.max_position_mm,
                      "rms_rotation_deg": residuals.rms_rotation_deg, "max_rotation_deg": residuals.max_rotation_deg,
                      "reprojection_rms_px": residuals.reprojection_rms_px},
        "flange_marker": {"parent_frame": "flange", "child_frame": "calibration_marker", **transform(T_flange_marker)},
        "marker": marker,
        "samples": [{"q_rad": [float(v) for v in s["q_rad"]],
                     "camera_marker": transform(s["T_camera_marker"]),
                     "corners_px": [[float(u), float(v)] for u, v in s["corners_px"]]} for s in samples],
    }
    try:
        path = save_hand_eye(T_base_camera, out, source, extra)
    except OSError as exc:
        raise CliError(f"cannot write {out}: {exc.strerror or exc}") from None
    print(f"wrote {path}")


# =========================================================================== live: the robot cell
def detect_markers(gray: np.ndarray, detector: cv2.aruco.ArucoDetector, marker_id: int | None = None
                   ) -> tuple[list[tuple[int, np.ndarray]], list[str]]:
    """Every detection of ``marker_id`` (of any id when None), corners refined by
    ``refine_marker_corners``: ``([(id, corners (4, 2) px)], [why a detection was dropped])``.
    A scene cube carries its marker on all six faces: one image may show several."""
    corners, ids, _ = detector.detectMarkers(gray)
    found, dropped = [], []
    if ids is None:
        return found, dropped
    cells = detector.getDictionary().markerSize + 2
    for c, i in zip(corners, ids.ravel()):
        if marker_id is not None and int(i) != int(marker_id):
            continue
        refined = refine_marker_corners(gray, c.reshape(4, 2), cells)
        if refined is None:
            dropped.append(f"marker {int(i)}: its border edges could not be measured (too small or blurred)")
            continue
        found.append((int(i), refined))
    return found, dropped


def _pose_matrix(pose) -> np.ndarray:
    """geometry_msgs/Pose -> 4x4."""
    w, x, y, z = pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = (pose.position.x, pose.position.y, pose.position.z)
    return T


class LiveCalibration:
    """``--live``: drives the cell through robot_node and camera_node (module docstring)."""

    def __init__(self, args, cell, scene):
        from cube_sorter_robot.motion import CLOSE_SQUEEZE_M, GRIP_WIDTH_TOLERANCE_M, MotionConfig, MotionPlanner
        from cube_sorter_robot.kinematics import CrsKinematics
        from cube_sorter_robot.trajectory import JointLimits

        from . import hand_eye_live as hl
        from .hand_eye import load_hand_eye

        self.args, self.cell, self.scene, self.hl = args, cell, scene, hl
        self.cube_size = args.cube_size or float(scene.cube_size)
        self.marker_size = args.marker_size or float(scene.cube_marker_size)
        if not self.marker_size < self.cube_size:
            raise CliError(f"the marker ({self.marker_size} m) must be smaller than the cube face ({self.cube_size} m)")
        self.marker_id = args.marker_id
        self.T_base_camera_guess = load_hand_eye(args.hand_eye_guess)
        self.kin = CrsKinematics()
        self.plan_kin = hl.calibration_kinematics(self.kin)
        self.limits = JointLimits.a465(args.speed_scale)
        self.motion = MotionPlanner(self.kin, MotionConfig(speed_scale=args.speed_scale))
        self.grip_tolerance_m = GRIP_WIDTH_TOLERANCE_M
        #: the close command: --grip-squeeze narrower than the cube (the pads stop on its faces)
        squeeze = CLOSE_SQUEEZE_M if args.grip_squeeze is None else args.grip_squeeze
        self.close_opening_m = max(0.0, self.cube_size - squeeze)
        self.T_flange_face = tcp_cube_marker_pose(self.cube_size, float(self.kin.tool.T_flange_tcp[2, 3]))
        self.detector = make_detector(scene.dictionary)
        self.camera: CameraIntrinsics | None = None
        self.q_ref: np.ndarray | None = None    # where the arm is held: the end of the last move
        self.hub_q: np.ndarray | None = None    # the lifted waypoint: tool down above the pick
        self.put_back_segments = []

    # -- motion -------------------------------------------------------------------------------
    def _timeout(self, duration_s: float) -> float:
        return 3.0 * duration_s + self.args.move_timeout

    def run_segment(self, seg) -> float | None:
        """Execute a motion.Segment (a move or a gripper command); the robot time a move ended."""
        if seg.kind == "gripper":
            self.cell.gripper(seg.opening_m)
            return None
        t_end = self.cell.execute(seg.points, seg.label, self._timeout(seg.duration_s)) if seg.points else None
        self.q_ref = np.array(seg.q_end, float)
        return t_end

    def move_to(self, q_goal: np.ndarray, label: str) -> float:
        """A joint-space move to ``q_goal``, through the lifted waypoint when the direct line
        dips below --min-height (hand_eye_live.plan_safe_move); the robot time it ended."""
        from cube_sorter_robot.trajectory import through_waypoints

        waypoints = self.hl.plan_safe_move(self.kin, self.q_ref, q_goal, self.hub_q, self.args.min_height)
        points = through_waypoints([self.q_ref, *waypoints], self.limits)
        if not points:
            return self.cell.robot_time_s()
        t_end = self.cell.execute(points, label, self._timeout(points[-1].time_s))
        self.q_ref = np.array(q_goal, float)
        return t_end

    def frame_after(self, t_end: float):
        """Wait --settle-s of robot time after a move ended, then a frame stamped after that."""
        t_ready = t_end + self.args.settle_s
        self.cell.wait_robot_time(t_ready, self.args.frame_timeout)
        image_msg, info_msg = self.cell.grab_frame(t_ready, self.args.frame_timeout)
        return image_msg, info_msg

    def _gray(self, image_msg) -> np.ndarray:
        from .ros_image import msg_to_image, to_gray

        return to_gray(msg_to_image(image_msg), image_msg.encoding)

    def _intrinsics_from(self, image_msg, info_msg) -> None:
        from .ros_image import msg_to_intrinsics

        size = (int(image_msg.width), int(image_msg.height))
        if self.args.camera_info:
            self.camera = _load_intrinsics(self.args.camera_info, size)
            print(f"camera {size[0]}x{size[1]}; intrinsics from {self.args.camera_info}")
            return
        if info_msg is None:
            raise CliError("the camera sent no camera/camera_info with its frame; pass --camera-info FILE")
        try:
            self.camera = msg_to_intrinsics(info_msg)
        except ValueError as exc:
            raise CliError(f"camera/camera_info: {exc}; pass --camera-info FILE") from None
        if (self.camera.width, self.camera.height) != size:
            raise CliError(f"camera/camera_info describes a {self.camera.width}x{self.camera.height} camera, "
                           f"the frames are {size[0]}x{size[1]}")
        print(f"camera {size[0]}x{size[1]}; intrinsics from camera/camera_info "
              f"(fx {self.camera.fx:.1f}, fy {self.camera.fy:.1f} px)")

    def _marker_poses(self, gray: np.ndarray, marker_id: int | None, allow_ambiguous: bool = False):
        """[(id, T_camera_marker, corners, rms)] of the detections whose pose is trusted, and
        why the others were dropped."""
        found, dropped = detect_markers(gray, self.detector, marker_id)
        box_ids = {int(b) for b in self.scene.box_marker_ids}
        poses = []
        for mid, corners in found:
            if marker_id is None and mid in box_ids:
                continue
            T, rms, why = marker_pose(corners, self.marker_size, self.camera.K, self.camera.D, allow_ambiguous)
            if T is None:
                dropped.append(f"marker {mid}: {why}")
                continue
            poses.append((mid, T, corners, rms))
        return poses, dropped

    # -- getting the cube into the gripper ----------------------------------------------------
    def grip_check(self, when: str) -> None:
        problem = self.hl.grip_problem(float(self.cell.status.gripper_opening), self.cube_size, self.grip_tolerance_m)
        if problem is not None:
            raise CliError(f"grip check {when}: {problem}; nothing calibrated")
        print(f"grip check {when}: the fingers hold {self.cell.status.gripper_opening * 1000:.1f} mm "
              f"(cube {self.cube_size * 1000:.0f} mm)")

    def pick(self) -> None:
        """--pick X Y: find the cube's yaw (and id) in a photo, then approach, open, descend,
        close, lift with cube_sorter_robot.motion; keep the rest for --put-back."""
        from cube_sorter_robot.motion import PickRequest, Unreachable

        x, y = self.args.pick
        yaw = self.args.pick_yaw
        if yaw is None or self.marker_id is None:
            seg = self.motion.plan_photo(self.q_ref)
            t_end = self.run_segment(seg)
            image_msg, info_msg = self.frame_after(t_end if t_end is not None else self.cell.robot_time_s())
            if self.camera is None:
                self._intrinsics_from(image_msg, info_msg)
            # the top face is seen almost squarely: its tilt is ambiguous, its yaw is not
            poses, _ = self._marker_poses(self._gray(image_msg), self.marker_id, allow_ambiguous=True)
            top = self.hl.find_cube_top([(m, T) for m, T, _, _ in poses],
                                        self.T_base_camera_guess, (x, y), marker_id=self.marker_id)
            p = top.T_base_marker[:3, 3]
            print(f"cube to pick: marker {top.marker_id} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m through the "
                  f"guessed camera pose, {top.distance_xy_m * 1000:.0f} mm from --pick, yaw "
                  f"{math.degrees(top.yaw_rad):.1f} deg")
            self.marker_id = top.marker_id if self.marker_id is None else self.marker_id
            yaw = top.yaw_rad if yaw is None else yaw
        half = 0.5 * self.cube_size
        request = PickRequest(cube_center_m=(x, y, half), finger_yaw_rad=yaw, place_center_m=(x, y, half),
                              place_finger_yaw_rad=yaw, transfer_center_z_m=self.args.lift_height,
                              cube_size_m=self.cube_size)
        try:
            segments = self.motion.plan_pick_and_place(request, self.q_ref)
        except Unreachable as exc:
            raise CliError(f"cannot pick the cube at ({x:.3f}, {y:.3f}) m: {exc}") from None
        labels = [s.label for s in segments]
        lift = labels.index("lift")
        close = labels.index("close")
        segments[close] = replace(segments[close], opening_m=self.close_opening_m)
        for seg in segments[:lift]:
            self.run_segment(seg)
            if seg.label == "close":
                try:
                    self.grip_check("after closing")
                except CliError:
                    self.cell.gripper(self.motion.config.open_width_m)
                    self.run_segment(segments[lift])    # up again, empty-handed
                    raise
        self.run_segment(segments[lift])
        self.grip_check("after the lift")
        self.hub_q = self.q_ref.copy()
        self.put_back_segments = segments[lift + 1:]

    def load_by_operator(self) -> None:
        """No --pick: the tool down above the table, fingers open, the operator puts the cube
        between them and presses Enter (unless --no-prompt), the fingers close."""
        from cube_sorter_robot.motion import Unreachable

        solutions = self.kin.ik_down(*LOAD_TCP_M, 0.0, self.q_ref)
        if not solutions:
            raise CliError(f"the loading pose (TCP at {LOAD_TCP_M} m, pointing down) has no IK solution")
        try:
            seg = self.motion.plan_joint_move(self.q_ref, solutions[0], "load")
        except Unreachable as exc:
            raise CliError(f"cannot move to the loading pose: {exc}") from None
        self.run_segment(seg)
        self.hub_q = self.q_ref.copy()
        self.cell.gripper(self.motion.config.open_width_m)
        if not self.args.no_prompt:
            print("hold a marker cube between the open fingers (centred, two faces flat against the pads) "
                  "and press Enter: the fingers close", flush=True)
            try:
                input()
            except EOFError:
                raise CliError("no operator input (stdin is closed); use --no-prompt for scripted runs") from None
        self.cell.gripper(self.close_opening_m)
        try:
            self.grip_check("after closing")
        except CliError:
            self.cell.gripper(self.motion.config.open_width_m)
            raise

    def put_back(self) -> None:
        """--put-back: the cube back where it was picked (or, loaded by hand, the fingers open
        at the loading pose)."""
        if self.put_back_segments:
            self.move_to(self.hub_q, "put_back")       # above the pick, where the lift ended
            for seg in self.put_back_segments:        # (transfer: none), lower, open, retreat
                self.run_segment(seg)
            print(f"put back: the cube is at ({self.args.pick[0]:.3f}, {self.args.pick[1]:.3f}) m again, "
                  "the fingers open")
        else:
            self.move_to(self.hub_q, "put_back")
            self.cell.gripper(self.motion.config.open_width_m)
            print("put back: the fingers are open at the loading pose; take the cube")

    # -- the calibration poses ----------------------------------------------------------------
    def plan(self, count: int):
        """The tour of calibration poses: ``count`` planned with the guessed camera pose plus
        spares (used when poses are skipped), each within --min-height above the table."""
        want = count + max(3, count // 2)
        planned = he.plan_poses(self.plan_kin, self.T_base_camera_guess, self.camera.K,
                                (self.camera.width, self.camera.height), self.T_flange_face, self.marker_size,
                                want, seed=self.args.seed, region_m=self.hl.CALIBRATION_REGION_M,
                                min_height_m=self.args.min_height)
        safe = [p for p in planned if self.hl.lowest_point(self.kin, p.q_rad)[0] >= self.args.min_height]
        if len(safe) < self.args.min_samples:
            raise CliError(f"only {len(safe)} calibration poses could be planned ({self.args.min_samples} needed): "
                           "is the hand-eye guess (--hand-eye-guess) roughly right and the camera looking at "
                           "the region in front of the robot?")
        main, spare = safe[:count], safe[count:]
        tour = self.hl.order_poses(self.plan_kin, main, self.q_ref, self.limits)
        print(f"planned {len(tour)} poses (+{len(spare)} spares) with the guessed camera pose "
              f"{self.args.hand_eye_guess}: the marker face along the TCP's +y turned to the camera")
        return tour, spare

    def measure(self, label: str, pose) -> tuple[dict | None, str]:
        """Move to a pose, wait, take a frame, pair it with the joint state of its stamp, find
        the calibrated face: (sample, "") or (None, why skipped)."""
        from .live_cell import stamp_s

        try:
            t_end = self.move_to(pose.q_rad, label)
        except self.hl.LivePlanError as exc:
            return None, str(exc)
        image_msg, info_msg = self.frame_after(t_end)
        t_image = stamp_s(image_msg.header.stamp)
        t_joints, q, dq, _ = self.cell.joint_state_near(t_image)
        if abs(t_joints - t_image) > self.args.max_stamp_gap:
            return None, (f"no joint state within {self.args.max_stamp_gap:g} s of the frame's stamp "
                          f"(nearest {t_joints - t_image:+.3f} s)")
        if np.max(np.abs(dq)) > 0.01:
            return None, f"the arm was moving when the frame was taken ({np.max(np.abs(dq)):.3f} rad/s)"
        poses, dropped = self._marker_poses(self._gray(image_msg), self.marker_id)
        T_base_flange = self.kin.fk(q)
        index, why, matches = self.hl.select_face([T for _, T, _, _ in poses], self.T_base_camera_guess,
                                                  T_base_flange @ self.T_flange_face)
        if index is None:
            return None, why + (f"; dropped: {'; '.join(dropped)}" if dropped else "")
        mid, T_camera_marker, corners, rms = poses[index]
        if self.marker_id is None:
            self.marker_id = mid
            print(f"calibration marker: id {mid} (the one on the face turned to the camera)")
        sample = {"index": label, "q_rad": q, "T_base_flange": T_base_flange, "T_camera_marker": T_camera_marker,
                  "corners_px": corners, "stamp_s": t_image}
        world = self.cell.world_state_near(t_image)
        if world is not None and abs(world[0] - t_image) < 1e-6:
            sample["world"] = world[1]
        centre = corners.mean(axis=0)
        others = len(poses) - 1
        return sample, (f"marker {mid} at ({centre[0]:6.1f}, {centre[1]:6.1f}) px, "
                        f"{np.linalg.norm(T_camera_marker[:3, 3]):.3f} m away, PnP {rms:.3f} px, normal "
                        f"{matches[index].normal_deg:.0f} deg from the planned"
                        + (f", {others} other face(s) seen and left out" if others else ""))

    def collect(self) -> list[dict]:
        tour, spare = self.plan(self.args.poses)
        samples: list[dict] = []
        total = len(tour)
        for n, pose in enumerate(tour, 1):
            sample, what = self.measure(f"pose_{n}", pose)
            self._report(f"pose {n}/{total}", sample, what, samples)
        extra = 0
        while len(samples) < self.args.poses and spare:
            pose = self.hl.order_poses(self.plan_kin, spare, self.q_ref, self.limits)[:1]
            if not pose:
                break
            spare = [p for p in spare if p is not pose[0].planned]
            extra += 1
            sample, what = self.measure(f"extra_{extra}", pose[0])
            self._report(f"extra pose {extra} (for a skipped one)", sample, what, samples)
        return samples

    @staticmethod
    def _report(label: str, sample, what: str, samples: list) -> None:
        if sample is None:
            print(f"{label}: skipped: {what}", flush=True)
            print(f"warning: {label}: {what}; sample skipped", file=sys.stderr, flush=True)
        else:
            samples.append(sample)
            print(f"{label}: seen: {what}", flush=True)

    # -- against the simulator's truth --------------------------------------------------------
    def truth_report(self, samples: list[dict], T_base_camera, T_flange_marker) -> str:
        """With /sim/world_state: the errors against the scene's true camera, the held cube's
        motion in the grip, FK against the simulator's flange; '' without a simulator."""
        worlds = [s["world"] for s in samples if "world" in s]
        if not worlds:
            return ""
        scene_cubes = sorted((c.name, int(c.marker_id)) for c in self.scene.cubes)
        sim_cubes = sorted((c.name, int(c.marker_id)) for c in worlds[0].cubes)
        if scene_cubes != sim_cubes:
            print(f"note: /sim/world_state does not simulate --scene {self.args.scene} (other cubes): "
                  "no comparison with the true camera pose")
            return ""
        T_true = self.scene.camera.T_base_optical()
        t_err, r_err = he.pose_error(T_base_camera, T_true)
        print(f"T_base_camera against the true camera pose of scene '{self.scene.name}': translation error "
              f"{t_err * 1000:.3f} mm, rotation error {r_err:.4f} deg (issue 4 bounds: "
              f"{SIM_MAX_TRANSLATION_MM} mm, {SIM_MAX_ROTATION_DEG} deg: "
              f"{'within' if t_err * 1000 <= SIM_MAX_TRANSLATION_MM and r_err <= SIM_MAX_ROTATION_DEG else 'OUTSIDE'})")
        T_tcp = self.kin.tool.T_flange_tcp
        in_grip, fk_err = [], []
        for s, w in zip(samples, worlds):
            T_flange_sim = _pose_matrix(w.flange_pose)
            fk_err.append(he.pose_error(s["T_base_flange"], T_flange_sim))
            tcp = (T_flange_sim @ T_tcp)[:3, 3]
            held = min(w.cubes, key=lambda c: math.dist(tcp, (c.pose.position.x, c.pose.position.y, c.pose.position.z)))
            in_grip.append(he.invert(T_flange_sim) @ _pose_matrix(held.pose))
        slip_t, slip_r = self.hl.drift(in_grip)
        print(f"the held cube in the gripper over the samples (simulator): moved up to {slip_t * 1000:.3f} mm, "
              f"turned up to {slip_r:.4f} deg")
        print(f"FK of the measured joints against the simulator's flange: up to "
              f"{max(e[0] for e in fk_err) * 1000:.4f} mm, {max(e[1] for e in fk_err):.5f} deg")
        T_cube_marker = he.invert(in_grip[0]) @ T_flange_marker
        p = T_cube_marker[:3, 3]
        axis = int(np.argmax(np.abs(p)))
        face = np.zeros(3)
        face[axis] = math.copysign(0.5 * self.cube_size, p[axis])
        normal_err = math.degrees(math.acos(min(1.0, abs(float(T_cube_marker[axis, 2])))))
        print(f"T_flange_marker against the held cube's true pose at the first sample: the marker centre "
              f"{np.linalg.norm(p - face) * 1000:.3f} mm from the face centre, its normal {normal_err:.4f} deg "
              "from the face normal")
        return f"; error against the simulated truth {t_err * 1000:.3f} mm, {r_err:.4f} deg"

    # -- the whole run ------------------------------------------------------------------------
    def run(self) -> int:
        started = time.monotonic()
        cell = self.cell
        cell.wait_for_robot(self.args.connect_timeout)
        print(f"robot_node: backend {cell.backend}, {cell.status.state_name}")
        cell.wait_idle(self.args.move_timeout)
        cell.connect_camera(self.args.connect_timeout)
        print(f"camera: {'RELIABLE' if cell.camera_reliable else 'best-effort'} frames, "
              f"{'triggered through camera/trigger' if cell.can_trigger else 'at the camera rate (no camera/trigger)'}")
        self.q_ref = cell.joint_positions()
        if self.args.camera_info:
            image_msg, info_msg = cell.grab_frame(cell.robot_time_s(), self.args.frame_timeout)
            self._intrinsics_from(image_msg, info_msg)
        if self.args.pick:
            self.pick()
        else:
            self.load_by_operator()
        if self.camera is None:
            image_msg, info_msg = self.frame_after(cell.robot_time_s())
            self._intrinsics_from(image_msg, info_msg)
        samples = self.collect()
        if self.marker_id is None:
            raise CliError("the calibration marker was never seen: is the cube in view and the hand-eye guess right?")
        print(f"measured {len(samples)} samples in {time.monotonic() - started:.1f} s")
        T_base_camera, T_flange_marker, residuals, method = _solve(samples, self.camera, self.marker_size, self.args)
        truth = self.truth_report(samples, T_base_camera, T_flange_marker)
        source = (f"calibrate_hand_eye --live, robot_node backend {cell.backend}, {len(samples)} samples, "
                  f"{method}{truth}")
        _write(self.args.out, T_base_camera, T_flange_marker, residuals, samples, method, source,
               {"dictionary": self.scene.dictionary, "id": int(self.marker_id), "size_m": float(self.marker_size)})
        if self.args.put_back:
            self.put_back()
        print(f"done in {time.monotonic() - started:.1f} s")
        return 0


#: Where the operator loads the cube by hand (no --pick): the TCP above the table [m], tool down.
LOAD_TCP_M = (0.40, 0.0, 0.30)


def run_live(args, ros_args: Sequence[str]) -> int:
    from cube_sorter_robot.scene import load_scene

    from .live_cell import CellError, LiveCell

    scene = load_scene(args.scene)
    cell = LiveCell(PROG, ros_args)
    try:
        return LiveCalibration(args, cell, scene).run()
    except CellError as exc:
        raise CliError(str(exc)) from None
    finally:
        cell.close()


# =========================================================================== the command line
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Robot-world hand-eye calibration: the fixed camera's pose in base_link "
        "from a marker cube held by the robot (A_i X = Y B_i).",
        epilog="Exit status: 0 ok, 1 refused or failed (reason on stderr), 2 bad arguments.")
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--sim", action="store_true", help="calibrate the simulated camera and compare with the truth")
    mode.add_argument("--live", action="store_true",
                      help="drive the cell through robot_node and camera_node (the real one or the simulated one)")
    parser.add_argument("--scene", default=None, help="scene YAML (default $CUBE_SORTER_CONFIG/scenes/default.yaml)")
    parser.add_argument("--poses", type=_positive_int, default=20, help="poses to plan (default %(default)s)")
    parser.add_argument("--min-samples", type=_positive_int, default=MIN_SAMPLES,
                        help="refuse with fewer usable samples (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the pose planner (default %(default)s)")
    parser.add_argument("--resolution", type=_pair, default=None, metavar="WxH",
                        help="render at this size, same field of view (default: the scene camera's)")
    parser.add_argument("--camera-info", metavar="FILE", help="camera_info YAML to measure the marker with "
                        "(default in --sim: the true intrinsics of the simulated camera)")
    parser.add_argument("--marker-id", type=int, default=None,
                        help="id of the calibration marker (default: the highest id the scene does not use)")
    parser.add_argument("--marker-size", type=_positive_float, default=None, metavar="M",
                        help="side of the marker [m] (default: the scene's cube marker)")
    parser.add_argument("--cube-size", type=_positive_float, default=None, metavar="M",
                        help="edge of the calibration cube [m] (default: the scene's cube)")
    parser.add_argument("--method", choices=["best", "shah", "li"], default="best",
                        help="cv2.calibrateRobotWorldHandEye method; best: both, the smaller residual kept")
    parser.add_argument("--no-refine", action="store_true", help="skip the reprojection refinement")
    parser.add_argument("--no-bounds", action="store_true",
                        help="--sim: write the result even when it misses the accuracy bounds")
    parser.add_argument("--out", default=None, metavar="FILE",
                        help="hand-eye YAML to write atomically (default $CUBE_SORTER_CONFIG/hand_eye/calibrated.yaml)")
    parser.add_argument("--save-images", metavar="DIR", help="--sim: also write the rendered images")
    live = parser.add_argument_group("--live")
    live.add_argument("--pick", type=float, nargs=2, metavar=("X", "Y"), default=None,
                      help="pick the cube lying on the table at X, Y [m, base_link] (layer 0) instead of "
                      "having the operator put one between the fingers")
    live.add_argument("--pick-yaw", type=float, default=None, metavar="RAD",
                      help="yaw [rad] of the cube to pick (default: measured in a photo)")
    live.add_argument("--no-prompt", action="store_true",
                      help="do not wait for Enter before closing the fingers on a cube put in by hand")
    live.add_argument("--put-back", action="store_true",
                      help="at the end put the cube back where it was picked (or open the fingers at the "
                      "loading pose)")
    live.add_argument("--hand-eye-guess", metavar="FILE", default=None,
                      help="rough camera pose to plan the poses with and to tell the cube's faces apart "
                      "(default $CUBE_SORTER_CONFIG/hand_eye/sim_default.yaml); the result uses only the images "
                      "and the joint states")
    live.add_argument("--speed-scale", type=_fraction, default=0.1,
                      help="fraction of the arm's velocity and acceleration limits (default %(default)s: in "
                      "simulation the held cube slides in the grip about in proportion to the speed)")
    live.add_argument("--settle-s", type=_non_negative_float, default=0.3, metavar="S",
                      help="robot-clock seconds to wait after a move before the frame (default %(default)s)")
    live.add_argument("--min-height", type=_non_negative_float, default=0.05, metavar="M",
                      help="the arm, the gripper and the held cube stay this far above the table (default "
                      "%(default)s m)")
    live.add_argument("--grip-squeeze", type=_non_negative_float, default=None, metavar="M",
                      help="close the fingers to this much less than the cube's size: the pads stop on its "
                      "faces and press (default: as the sorting job, cube_sorter_robot.motion.CLOSE_SQUEEZE_M)")
    live.add_argument("--lift-height", type=_positive_float, default=0.25, metavar="M",
                      help="--pick: z of the cube's centre after the lift (default %(default)s m)")
    live.add_argument("--connect-timeout", type=_positive_float, default=5.0, metavar="S",
                      help="wall seconds to wait for robot_node and camera_node (default %(default)s)")
    live.add_argument("--frame-timeout", type=_positive_float, default=20.0, metavar="S",
                      help="wall seconds to wait for a frame (default %(default)s)")
    live.add_argument("--move-timeout", type=_positive_float, default=30.0, metavar="S",
                      help="wall seconds a move may take beyond three times its duration (default %(default)s)")
    live.add_argument("--max-stamp-gap", type=_positive_float, default=0.05, metavar="S",
                      help="largest difference between a frame's stamp and its joint state's (default %(default)s)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    raw = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(remove_ros_args([PROG] + raw)[1:])
    if args.marker_id is not None and args.marker_id < 0:
        parser.error(f"--marker-id must be >= 0, got {args.marker_id}")
    if args.pick is not None and not all(math.isfinite(v) for v in args.pick):
        parser.error(f"--pick needs two finite numbers X Y [m], got {args.pick}")
    if args.pick_yaw is not None and (args.pick is None or not math.isfinite(args.pick_yaw)):
        parser.error("--pick-yaw needs --pick and a finite angle [rad]")
    if args.sim and (args.pick or args.put_back or args.hand_eye_guess):
        parser.error("--pick, --put-back and --hand-eye-guess are for --live")
    args.scene = args.scene or _config("scenes", "default.yaml")
    args.out = args.out or _config("hand_eye", "calibrated.yaml")
    args.hand_eye_guess = args.hand_eye_guess or _config("hand_eye", "sim_default.yaml")
    try:
        if args.live:
            return run_live(args, [PROG] + raw)
        return run_sim(args)
    except (CliError, HandEyeCalibrationError, CameraInfoError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr, flush=True)
        return 1
    except (ValueError, OSError) as exc:   # a bad scene file, an unwritable path ...
        print(f"{PROG}: {exc}", file=sys.stderr, flush=True)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr, flush=True)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
