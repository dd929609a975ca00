"""What both runs of calibrate_hand_eye (--sim, --live) share: the intrinsics check, the solve
of the collected samples (with its printed report) and the hand-eye YAML.

A sample is a dict: ``index`` (a label), ``q_rad`` (6,), ``T_base_flange`` (A_i) and
``T_camera_marker`` (B_i) (4x4, m), ``corners_px`` (4, 2) of the marker in its image.
"""
from __future__ import annotations

import math
import sys

import numpy as np

from . import hand_eye_calibration as he
from .camera_info import CameraIntrinsics, load_camera_info
from .hand_eye import save_hand_eye
from .marker_corners import marker_corners_m

#: Acceptance bounds of the simulated calibration against the true camera pose (issue 4).
SIM_MAX_TRANSLATION_MM = 0.5
SIM_MAX_ROTATION_DEG = 0.05
#: Samples needed, and the rotation spread (30 deg about at least two axes, issue 4).
MIN_SAMPLES = 15
MIN_SPREAD_DEG = 30.0


class CliError(Exception):
    """A failure to report in one line with exit status 1."""


def load_intrinsics(path: str, size: tuple[int, int]) -> CameraIntrinsics:
    """The camera_info file ``path``, refused unless it is for images of ``size`` (w, h)."""
    camera = load_camera_info(path)
    if (camera.width, camera.height) != tuple(size):
        raise CliError(f"{path} describes a {camera.width}x{camera.height} camera, the images are "
                       f"{size[0]}x{size[1]}")
    return camera


def solve(samples: list[dict], camera: CameraIntrinsics, marker_size: float, args):
    """``(T_base_camera, T_flange_marker, residuals, method)`` from the samples: the rotation
    spread checked, cv2's solve (--method) with disagreeing samples dropped (from ``samples``
    too), the reprojection refinement (unless --no-refine); each step printed."""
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


def write_result(out: str, T_base_camera, T_flange_marker, residuals, samples, method, source, marker) -> None:
    """The hand-eye YAML ``out`` (save_hand_eye, atomic): T_base_camera, and as extras the
    residuals, T_flange_marker, the marker (dict) and the samples."""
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
