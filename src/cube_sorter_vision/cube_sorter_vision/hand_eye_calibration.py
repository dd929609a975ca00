"""Robot-world hand-eye calibration with the camera fixed in the cell ("eye to hand"). Pure:
numpy and cv2, no rclpy.

The gripper holds a marker with a constant transform; the robot moves through poses the camera
sees. For each pose i we record

    A_i = T_base_flange   (the robot: forward kinematics of its joint angles)
    B_i = T_camera_marker (vision: the marker's pose in camera_optical_frame)

and solve ``A_i X = Y B_i`` for the two constants

    X = T_flange_marker   (where the marker sits on the flange)
    Y = T_base_camera     (the camera in base_link: what the marker detector needs)

(seed section II.B, spec Vision 2). ``T_a_b`` is the pose of frame b in frame a (p_a =
T_a_b p_b), 4x4, metres.

OpenCV's ``cv2.calibrateRobotWorldHandEye`` solves ``cTw wTb = cTg gTb`` for wTb
("base2world") and cTg ("gripper2cam"), given cTw ("world2cam") and gTb ("base2gripper").
Term by term that is our equation with cTw = A_i, wTb = X, cTg = Y, gTb = B_i, so A_i goes in
as R/t_world2cam, B_i as R/t_base2gripper, and X comes out as R/t_base2world, Y as
R/t_gripper2cam; the names of OpenCV's frames mean nothing here. Both of its methods (Shah;
Li, Wang and Wu) are tried and the one with the smaller residual kept; ``refine_by_reprojection``
then adjusts X and Y to minimise the reprojection error of the marker corners over all images
(the measurement vision really makes), which is what removes the bias of the per-image marker
poses (their depth is the least certain part).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from cube_sorter_robot.transforms import invert_T, make_T

from .marker_corners import marker_corners_m

#: cv2 method constants by name.
METHODS = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}


class HandEyeCalibrationError(ValueError):
    """Too few or degenerate samples, or a solver failure; the message says which."""


# =========================================================================== small helpers
def rotation_angle_deg(R: np.ndarray) -> float:
    """The angle [deg] of a rotation matrix (0..180)."""
    cos = (float(np.trace(np.asarray(R, float)[:3, :3])) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


def pose_error(T_estimate: np.ndarray, T_truth: np.ndarray) -> tuple[float, float]:
    """(translation error [m], rotation error [deg]) between two poses of the same frame."""
    E = invert_T(T_truth) @ np.asarray(T_estimate, float)
    return float(np.linalg.norm(np.asarray(T_estimate)[:3, 3] - np.asarray(T_truth)[:3, 3])), rotation_angle_deg(E[:3, :3])


def _check_transforms(name: str, Ts: Sequence[np.ndarray]) -> list[np.ndarray]:
    out = []
    for i, T in enumerate(Ts):
        T = np.asarray(T, float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise HandEyeCalibrationError(f"{name}[{i}] must be a finite 4x4 transform, got shape {T.shape}")
        R = T[:3, :3]
        if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0.0:
            raise HandEyeCalibrationError(f"{name}[{i}] has a rotation part that is not a rotation matrix")
        out.append(T)
    return out


# =========================================================================== residuals
@dataclass(frozen=True)
class HandEyeResiduals:
    """How well ``A_i X = Y B_i`` holds: per sample, the marker pose through the robot
    (``A_i X``) against the marker pose through the camera (``Y B_i``), both in base_link.

    ``position_error_mm`` and ``rotation_error_deg``: shape (N,); ``reprojection_rms_px``:
    the RMS distance [px] between the detected marker corners and those predicted through
    the robot (NaN when no image points were given).
    """

    position_error_mm: np.ndarray
    rotation_error_deg: np.ndarray
    reprojection_rms_px: float = float("nan")

    @property
    def rms_position_mm(self) -> float:
        return float(np.sqrt(np.mean(self.position_error_mm ** 2)))

    @property
    def max_position_mm(self) -> float:
        return float(np.max(self.position_error_mm))

    @property
    def rms_rotation_deg(self) -> float:
        return float(np.sqrt(np.mean(self.rotation_error_deg ** 2)))

    @property
    def max_rotation_deg(self) -> float:
        return float(np.max(self.rotation_error_deg))

    def summary(self) -> str:
        text = (f"marker position residual RMS {self.rms_position_mm:.3f} mm (max {self.max_position_mm:.3f}), "
                f"rotation RMS {self.rms_rotation_deg:.3f} deg (max {self.max_rotation_deg:.3f})")
        if math.isfinite(self.reprojection_rms_px):
            text += f", corner reprojection RMS {self.reprojection_rms_px:.3f} px"
        return text


def residuals(T_base_flange_list: Sequence[np.ndarray], T_camera_marker_list: Sequence[np.ndarray],
              T_base_camera: np.ndarray, T_flange_marker: np.ndarray) -> HandEyeResiduals:
    """Per-sample disagreement of ``A_i X`` and ``Y B_i`` (see HandEyeResiduals)."""
    pos, rot = [], []
    for A, B in zip(T_base_flange_list, T_camera_marker_list):
        via_robot = np.asarray(A) @ T_flange_marker
        via_camera = T_base_camera @ np.asarray(B)
        t_err, r_err = pose_error(via_camera, via_robot)
        pos.append(1000.0 * t_err)
        rot.append(r_err)
    return HandEyeResiduals(np.array(pos), np.array(rot))


# =========================================================================== the closed-form solve
def solve_robot_world_hand_eye(T_base_flange_list: Sequence[np.ndarray], T_camera_marker_list: Sequence[np.ndarray],
                               method: str = "best") -> tuple[np.ndarray, np.ndarray, HandEyeResiduals]:
    """Solve ``A_i X = Y B_i`` with ``cv2.calibrateRobotWorldHandEye``.

    Args:
        T_base_flange_list: A_i, the flange in base_link (robot FK), each shape (4, 4) [m].
        T_camera_marker_list: B_i, the marker in camera_optical_frame (vision), same count.
        method: "shah", "li", or "best" (both; the one whose marker position residual RMS is
            smaller is kept).

    Returns:
        ``(T_base_camera, T_flange_marker, residuals)``: Y and X (4x4, m) and the residuals
        of the solution.

    Raises:
        HandEyeCalibrationError: fewer than 3 samples, lists of different lengths, a matrix
            that is not a rigid transform, an unknown method, or an OpenCV failure.
    """
    A = _check_transforms("T_base_flange_list", T_base_flange_list)
    B = _check_transforms("T_camera_marker_list", T_camera_marker_list)
    if len(A) != len(B):
        raise HandEyeCalibrationError(f"{len(A)} robot poses but {len(B)} marker poses; they must pair up")
    if len(A) < 3:
        raise HandEyeCalibrationError(f"robot-world hand-eye calibration needs at least 3 samples, got {len(A)}")
    if method not in (*METHODS, "best"):
        raise HandEyeCalibrationError(f"method must be one of {sorted(METHODS)} or 'best', got {method!r}")
    names = sorted(METHODS) if method == "best" else [method]
    best = None
    for name in names:
        try:
            R_x, t_x, R_y, t_y = cv2.calibrateRobotWorldHandEye(
                [a[:3, :3] for a in A], [a[:3, 3].reshape(3, 1) for a in A],
                [b[:3, :3] for b in B], [b[:3, 3].reshape(3, 1) for b in B], method=METHODS[name])
        except cv2.error as exc:
            raise HandEyeCalibrationError(f"cv2.calibrateRobotWorldHandEye ({name}) failed: "
                                          f"{str(exc).strip().splitlines()[-1]}") from None
        X, Y = make_T(R_x, t_x), make_T(R_y, t_y)
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
            continue
        res = residuals(A, B, Y, X)
        if best is None or res.rms_position_mm < best[2].rms_position_mm:
            best = (Y, X, res, name)
    if best is None:
        raise HandEyeCalibrationError("the hand-eye solve gave no finite solution; the poses are degenerate "
                                      "(rotate the marker about at least two different axes)")
    return best[0], best[1], best[2]


def solve_rejecting_outliers(T_base_flange_list: Sequence[np.ndarray], T_camera_marker_list: Sequence[np.ndarray],
                             method: str = "best", max_rotation_deg: float = 5.0, position_factor: float = 5.0,
                             min_position_mm: float = 10.0
                             ) -> tuple[np.ndarray, np.ndarray, HandEyeResiduals, list[int]]:
    """``solve_robot_world_hand_eye``, then once more without the samples that disagree.

    A sample disagrees when its rotation residual exceeds ``max_rotation_deg`` (typically a
    marker pose whose plane ambiguity PnP resolved the wrong way) or its position residual
    exceeds ``position_factor`` times the median and ``min_position_mm``.

    Returns ``(T_base_camera, T_flange_marker, residuals, kept)`` where ``kept`` lists the
    indices of the samples the final solution used (its residuals are theirs).

    Raises:
        HandEyeCalibrationError: as ``solve_robot_world_hand_eye``, or fewer than 3 samples left.
    """
    Y, X, res = solve_robot_world_hand_eye(T_base_flange_list, T_camera_marker_list, method)
    limit_mm = max(position_factor * float(np.median(res.position_error_mm)), min_position_mm)
    kept = [i for i in range(len(T_base_flange_list))
            if res.rotation_error_deg[i] <= max_rotation_deg and res.position_error_mm[i] <= limit_mm]
    if len(kept) == len(T_base_flange_list):
        return Y, X, res, kept
    if len(kept) < 3:
        raise HandEyeCalibrationError(f"only {len(kept)} of {len(T_base_flange_list)} samples agree with each other; "
                                      "check the marker size and the robot's joint readings")
    Y, X, res = solve_robot_world_hand_eye([T_base_flange_list[i] for i in kept],
                                           [T_camera_marker_list[i] for i in kept], method)
    return Y, X, res, kept


# =========================================================================== refinement
def _perturb(T: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """T moved by a small twist in its own frame: rotation vector delta[:3], translation delta[3:]."""
    return T @ make_T(delta[:3], delta[3:])


def project_points(T_camera_object: np.ndarray, object_points_m: np.ndarray, K: np.ndarray,
                   D: np.ndarray | None) -> np.ndarray:
    """Pixels (N, 2) of points (N, 3) given in an object frame at ``T_camera_object``."""
    rvec = cv2.Rodrigues(np.ascontiguousarray(T_camera_object[:3, :3]))[0]
    uv, _ = cv2.projectPoints(np.asarray(object_points_m, float).reshape(-1, 1, 3), rvec,
                              T_camera_object[:3, 3].reshape(3, 1), np.asarray(K, float),
                              None if D is None else np.asarray(D, float))
    return uv.reshape(-1, 2)


def reprojection_errors_px(T_base_flange_list, object_points_list, image_points_list, K, D,
                           T_base_camera: np.ndarray, T_flange_marker: np.ndarray) -> np.ndarray:
    """Distances [px] between detected points and points predicted through the robot
    (``Y^-1 A_i X``), all samples concatenated."""
    T_camera_base = invert_T(T_base_camera)
    errors = [np.linalg.norm(project_points(T_camera_base @ A @ T_flange_marker, obj, K, D) - np.asarray(img, float).reshape(-1, 2), axis=1)
              for A, obj, img in zip(T_base_flange_list, object_points_list, image_points_list)]
    return np.concatenate(errors) if errors else np.zeros(0)


def refine_by_reprojection(T_base_flange_list: Sequence[np.ndarray], object_points_list: Sequence[np.ndarray],
                           image_points_list: Sequence[np.ndarray], K: np.ndarray, D: np.ndarray | None,
                           T_base_camera: np.ndarray, T_flange_marker: np.ndarray, iterations: int = 30
                           ) -> tuple[np.ndarray, np.ndarray, float]:
    """Refine X and Y by Levenberg-Marquardt on the marker corners' reprojection error.

    Args:
        T_base_flange_list: A_i (4x4, m).
        object_points_list: per sample, the marker's points in the marker frame, (M_i, 3) [m]
            (for one square marker of side s: its four corners).
        image_points_list: per sample, the detected points, (M_i, 2) [px], same order.
        K, D: the camera's intrinsics (3x3) and distortion (OpenCV order, or None).
        T_base_camera, T_flange_marker: the starting point (the closed-form solution).
        iterations: the most LM steps.

    Returns:
        ``(T_base_camera, T_flange_marker, reprojection_rms_px)``.
    """
    A = list(T_base_flange_list)
    if not (len(A) == len(object_points_list) == len(image_points_list)) or len(A) < 3:
        raise HandEyeCalibrationError("refinement needs at least 3 samples with object and image points each")
    Y, X = np.asarray(T_base_camera, float), np.asarray(T_flange_marker, float)

    def residual_vector(Y_, X_):
        T_camera_base = invert_T(Y_)
        return np.concatenate([(project_points(T_camera_base @ a @ X_, obj, K, D) - np.asarray(img, float).reshape(-1, 2)).ravel()
                               for a, obj, img in zip(A, object_points_list, image_points_list)])

    r = residual_vector(Y, X)
    cost = float(r @ r)
    lam = 1e-3
    steps = np.array([1e-6] * 3 + [1e-6] * 3)
    for _ in range(int(iterations)):
        J = np.empty((r.size, 12))
        for k in range(12):
            delta = np.zeros(6)
            delta[k % 6] = steps[k % 6]
            if k < 6:
                J[:, k] = (residual_vector(_perturb(Y, delta), X) - r) / steps[k % 6]
            else:
                J[:, k] = (residual_vector(Y, _perturb(X, delta)) - r) / steps[k % 6]
        H = J.T @ J
        g = J.T @ r
        improved = converged = False
        for _ in range(10):
            try:
                step = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            Y_new, X_new = _perturb(Y, step[:6]), _perturb(X, step[6:])
            r_new = residual_vector(Y_new, X_new)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                converged = cost - cost_new < 1e-12 * max(cost, 1e-300) or np.max(np.abs(step)) < 1e-10
                Y, X, r, cost = Y_new, X_new, r_new, cost_new
                lam = max(lam / 10.0, 1e-9)
                improved = True
                break
            lam *= 10.0
        if not improved or converged:
            break
    rms = float(np.sqrt(np.mean(np.sum(r.reshape(-1, 2) ** 2, axis=1)))) if r.size else float("nan")
    return Y, X, rms


# =========================================================================== pose diversity
def mean_rotation(Rs: Sequence[np.ndarray]) -> np.ndarray:
    """The chordal L2 mean of rotation matrices (3x3)."""
    U, _, Vt = np.linalg.svd(np.sum([np.asarray(R, float)[:3, :3] for R in Rs], axis=0))
    M = U @ Vt
    if np.linalg.det(M) < 0.0:
        U[:, -1] *= -1.0
        M = U @ Vt
    return M


def rotation_spread_deg(T_list: Sequence[np.ndarray]) -> np.ndarray:
    """How far the orientations of poses range about each axis of their mean frame.

    Returns shape (3,): for x, y, z, the range (max - min) [deg] of the components of the
    rotation vectors ``log(R_mean^T R_i)``. The issue asks for 30 deg or more about at least
    two axes.
    """
    Rs = [np.asarray(T, float)[:3, :3] for T in T_list]
    if not Rs:
        return np.zeros(3)
    M = mean_rotation(Rs)
    vecs = np.array([cv2.Rodrigues(M.T @ R)[0].ravel() for R in Rs])
    return np.degrees(vecs.max(axis=0) - vecs.min(axis=0))


@dataclass(frozen=True)
class PlannedPose:
    """A calibration pose: joints ``q_rad`` (6,), the flange ``T_base_flange`` and the
    marker ``T_base_marker`` it puts in view (4x4, m), the marker's tilt from facing the
    camera [deg] and its centre in the image [px]."""

    q_rad: np.ndarray
    T_base_flange: np.ndarray
    T_base_marker: np.ndarray
    tilt_deg: float
    image_px: np.ndarray


def plan_poses(kinematics, T_base_camera: np.ndarray, K: np.ndarray, image_size: tuple[int, int],
               T_flange_marker: np.ndarray, marker_size_m: float, count: int, seed: int = 0,
               region_m: tuple[tuple[float, float], ...] = ((0.30, 0.58), (-0.25, 0.25), (0.12, 0.40)),
               min_tilt_deg: float = 15.0, max_tilt_deg: float = 40.0, margin_px: float = 40.0,
               min_height_m: float = 0.06, attempts: int = 4000) -> list[PlannedPose]:
    """Diverse reachable robot poses that show the marker to the camera.

    Each candidate puts the marker's centre at a random point of ``region_m`` ((x range),
    (y range), (z range) in base_link [m]) with its face turned towards the camera, rolled
    by a random angle about its normal and then tilted by up to ``max_tilt_deg`` about each
    of two axes in its plane; at least ``min_tilt_deg`` from facing the camera squarely in
    all (the pose of a marker seen squarely is ambiguous). It is kept when ``kinematics.ik`` finds joints within
    limits (the solution nearest the previous pose, so the arm moves little between poses),
    the marker's corners project at least ``margin_px`` inside the image, every joint frame
    and the marker stay ``min_height_m`` above the table, neither the wrist nor the flange is
    in the line of sight, and it differs from the poses kept so far (10 deg or 5 cm).

    Args:
        kinematics: a ``cube_sorter_robot.kinematics.CrsKinematics``.
        T_base_camera: the camera pose to plan with; a rough guess suffices (the solve does
            not use it).
        K, image_size: the camera matrix and (width, height) [px].
        T_flange_marker: the marker on the flange (4x4, m), z out of its face.
        marker_size_m: side of the marker [m].
        count: poses wanted; seed: of the random candidates.

    Returns:
        up to ``count`` poses (fewer when ``attempts`` candidates do not give enough).
    """
    rng = np.random.default_rng(seed)
    T_camera_base = invert_T(T_base_camera)
    camera_centre = np.asarray(T_base_camera, float)[:3, 3]
    corners_m = marker_corners_m(marker_size_m)
    T_marker_flange = invert_T(T_flange_marker)
    width, height = image_size
    seed_q = np.asarray(kinematics.q_default_seed, float)
    kept: list[PlannedPose] = []
    for _ in range(int(attempts)):
        if len(kept) >= count:
            break
        p = np.array([rng.uniform(*region_m[0]), rng.uniform(*region_m[1]), rng.uniform(*region_m[2])])
        z_axis = camera_centre - p
        z_axis /= np.linalg.norm(z_axis)
        helper = np.array([1.0, 0.0, 0.0]) if abs(z_axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x_axis = np.cross(helper, z_axis)
        x_axis /= np.linalg.norm(x_axis)
        R = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])
        tilt_x, tilt_y = np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
        roll = math.radians(rng.uniform(-180.0, 180.0))
        R = R @ cv2.Rodrigues(np.array([0.0, 0.0, roll]))[0]
        R = R @ cv2.Rodrigues(np.array([tilt_x, 0.0, 0.0]))[0] @ cv2.Rodrigues(np.array([0.0, tilt_y, 0.0]))[0]
        T_base_marker = make_T(R, p)
        tilt = math.degrees(math.acos(min(1.0, float(R[:, 2] @ z_axis))))
        if tilt < min_tilt_deg:   # a marker facing the camera squarely has an ambiguous pose
            continue
        T_base_flange = T_base_marker @ T_marker_flange
        solutions = kinematics.ik(T_base_flange, kept[-1].q_rad if kept else seed_q)
        if not solutions:
            continue
        q = solutions[0]
        frames = kinematics.fk_all(q)
        if np.min(frames[1:, 2, 3]) < min_height_m or np.min((T_base_marker @ np.c_[corners_m, np.ones(4)].T)[2]) < min_height_m:
            continue
        in_camera = (T_camera_base @ T_base_marker @ np.c_[corners_m, np.ones(4)].T)[:3]
        if np.any(in_camera[2] <= 0.05):
            continue
        uv = (K @ in_camera)[:2] / in_camera[2]
        if np.any(uv[0] < margin_px) or np.any(uv[0] > width - 1 - margin_px) or \
                np.any(uv[1] < margin_px) or np.any(uv[1] > height - 1 - margin_px):
            continue
        if _blocks_view(camera_centre, p, frames[4:, :3, 3], radius_m=0.07):
            continue
        if any(rotation_angle_deg(k.T_base_marker[:3, :3].T @ R) < 10.0 and
               np.linalg.norm(k.T_base_marker[:3, 3] - p) < 0.05 for k in kept):
            continue
        centre_uv = (K @ (T_camera_base @ np.r_[p, 1.0])[:3])
        kept.append(PlannedPose(q, T_base_flange, T_base_marker, tilt, centre_uv[:2] / centre_uv[2]))
    return kept


def _blocks_view(camera_m: np.ndarray, target_m: np.ndarray, points_m: np.ndarray, radius_m: float) -> bool:
    """Whether any point lies within ``radius_m`` of the segment camera -> target (and
    between them, not behind the target)."""
    d = target_m - camera_m
    length = float(np.linalg.norm(d))
    d = d / length
    for point in points_m:
        s = float((point - camera_m) @ d)
        if 0.0 < s < length - 0.02:
            if np.linalg.norm(point - camera_m - s * d) < radius_m:
                return True
    return False
