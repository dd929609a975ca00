"""``calibrate_hand_eye --sim``: the calibration on renders of the scene's MuJoCo world, against
the true camera pose (the tool's docstring, calibrate_hand_eye.py, says what it does)."""
from __future__ import annotations

import os
import sys
import time

import cv2
import numpy as np

from . import hand_eye_calibration as he
from .camera_info import CameraIntrinsics
from .hand_eye_marker import detect_marker, make_detector, marker_pose, tcp_cube_marker_pose
from .hand_eye_solve import SIM_MAX_ROTATION_DEG, SIM_MAX_TRANSLATION_MM, CliError, load_intrinsics, solve, \
    write_result
from .image_files import write_image_atomic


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
    width, height = args.resolution or (scene.camera.width_px, scene.camera.height_px)
    cube_size = args.cube_size or float(scene.cube_size_m)
    marker_size = args.marker_size or float(scene.cube_marker_size_m)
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
        camera = load_intrinsics(args.camera_info, (width, height)) if args.camera_info else truth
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
                write_image_atomic(os.path.join(args.save_images, f"pose_{i:03d}.png"), image)
            sample = _measure(i, pose.q_rad, cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), detector, marker_id,
                              marker_size, camera, kinematics)
            if sample is not None:
                samples.append(sample)
        print(f"rendered and measured {len(planned)} poses in {time.monotonic() - started:.1f} s")
    finally:
        renderer.close()

    T_base_camera, T_flange_marker, residuals, method = solve(samples, camera, marker_size, args)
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
    write_result(args.out, T_base_camera, T_flange_marker, residuals, samples, method, source,
                 {"dictionary": scene.dictionary, "id": int(marker_id), "size_m": float(marker_size)})
    return 0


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
