"""The hand-eye calibration's marker: where it sits on the flange and how the camera measures it.

The marker corners are the intersections of its border lines fitted to sub-pixel edge points
(``refine_marker_corners``), which removes the inward bias of cornerSubPix on a blurred
marker; its pose is solvePnP IPPE_SQUARE, refused when the plane ambiguity leaves it unsure.
Used by both runs of calibrate_hand_eye (--sim, --live). No ROS.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from cube_sorter_robot.transforms import make_T

from .marker_corners import refine_corners_by_edges, side_lengths_px, solve_marker_pnp

#: A marker pose is ambiguous when IPPE's second solution reprojects almost as well.
AMBIGUITY_RATIO = 2.0
#: A marker whose pose reprojects worse than this [px] is not trusted.
MAX_PNP_RMS_PX = 1.0


def tcp_cube_marker_pose(cube_size_m: float, tcp_offset_m: float) -> np.ndarray:
    """``T_flange_marker`` of the calibration cube: the cube's centre at the TCP
    (``tcp_offset_m`` along flange z), its marker on the face along flange +y; marker x is
    flange z (along the tool), marker y flange x, marker z (out of the face) flange y."""
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    T[:3, 3] = (0.0, 0.5 * float(cube_size_m), float(tcp_offset_m))
    return T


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


def refine_marker_corners(gray: np.ndarray, corners_px: np.ndarray, cells: int, samples: int = 24
                          ) -> np.ndarray | None:
    """Marker corners as intersections of the four border lines, each fitted to sub-pixel
    edge points (the 50 % grey level crossing across the edge): ``refine_corners_by_edges``
    with the calibration's settings.

    cornerSubPix puts the corner of a blurred dark square inside the square: on renders of the
    simulated cube its corners sat 0.18 px inwards on average (0.24 px RMS against the truth),
    which made the 30 mm marker look 1 % farther than it is. Straight edges stay where they
    are under a symmetric blur, so their lines meet at the true corner (measured: 0.00 px
    inwards, 0.08 px RMS). ``cells``: the marker's side in cells (bits + 2 border cells); the
    grey profile across each edge reaches 0.35 cell to either side, staying within the black
    border inside and the white margin outside (which must be at least that wide).

    Returns the refined corners (4, 2) [px], or None when an edge has too little contrast.
    """
    corners = np.asarray(corners_px, float).reshape(4, 2)
    half_widths = np.clip(0.35 * side_lengths_px(corners) / cells, 1.0, 4.0)
    refined, ok = refine_corners_by_edges(np.asarray(gray, np.float32), corners, half_widths, samples,
                                          min_contrast=20.0, span=(0.15, 0.85), level="ends",
                                          min_edge_points=samples // 2, max_shift_px=2.0,
                                          border=cv2.BORDER_CONSTANT)
    return refined if ok else None


def _seen(gray: np.ndarray, detector: cv2.aruco.ArucoDetector, marker_id: int | None
          ) -> tuple[list[tuple[int, np.ndarray]], list[int]]:
    """The ArUco detections of ``marker_id`` (of any id when None) as (id, corners (4, 2)),
    and the ids of all detections."""
    corners, ids, _ = detector.detectMarkers(gray)
    all_ids = [] if ids is None else [int(i) for i in ids.ravel()]
    found = [(i, c.reshape(4, 2)) for c, i in zip(corners, all_ids) if marker_id is None or i == int(marker_id)]
    return found, all_ids


def _why_unrefined(marker_id: int) -> str:
    return f"marker {marker_id}: its border edges could not be measured (too small or blurred)"


def detect_marker(gray: np.ndarray, detector: cv2.aruco.ArucoDetector, marker_id: int) -> tuple[np.ndarray | None, str]:
    """The four corners (4, 2) [px] of marker ``marker_id`` (ArucoDetector, then
    ``refine_marker_corners``), or (None, why not)."""
    found, all_ids = _seen(gray, detector, marker_id)
    if not all_ids:
        return None, "no marker seen"
    if not found:
        return None, f"marker {marker_id} not seen (saw {sorted(all_ids)})"
    if len(found) > 1:
        return None, f"marker {marker_id} seen {len(found)} times"
    refined = refine_marker_corners(gray, found[0][1], detector.getDictionary().markerSize + 2)
    if refined is None:
        return None, _why_unrefined(marker_id)
    return refined, ""


def detect_markers(gray: np.ndarray, detector: cv2.aruco.ArucoDetector, marker_id: int | None = None
                   ) -> tuple[list[tuple[int, np.ndarray]], list[str]]:
    """Every detection of ``marker_id`` (of any id when None), corners refined by
    ``refine_marker_corners``: ``([(id, corners (4, 2) px)], [why a detection was dropped])``.
    A scene cube carries its marker on all six faces: one image may show several."""
    found, _ = _seen(gray, detector, marker_id)
    cells = detector.getDictionary().markerSize + 2
    kept, dropped = [], []
    for i, c in found:
        refined = refine_marker_corners(gray, c, cells)
        if refined is None:
            dropped.append(_why_unrefined(i))
        else:
            kept.append((i, refined))
    return kept, dropped


def marker_pose(corners_px: np.ndarray, marker_size_m: float, K: np.ndarray, D: np.ndarray,
                allow_ambiguous: bool = False) -> tuple[np.ndarray | None, float, str]:
    """``T_camera_marker`` (4x4, m) from the corners by solvePnP IPPE_SQUARE.

    Returns ``(T, rms_px, "")``, or ``(None, rms_px, why)`` when the pose is ambiguous (the
    second IPPE solution reprojects within AMBIGUITY_RATIO of the first; with
    ``allow_ambiguous`` the better one is returned all the same: a marker seen squarely has
    a well-defined centre and in-plane rotation, only its tilt is uncertain) or poor.
    """
    rvecs, tvecs, errors = solve_marker_pnp(corners_px, marker_size_m, K, D)
    if not rvecs:
        return None, math.inf, "solvePnP found no pose"
    order = np.argsort(errors)
    best = int(order[0])
    rms = float(errors[best])
    if rms > MAX_PNP_RMS_PX:
        return None, rms, f"marker pose reprojects with {rms:.2f} px"
    if len(rvecs) > 1 and errors[int(order[1])] < AMBIGUITY_RATIO * rms + 1e-3 and not allow_ambiguous:
        return None, rms, (f"ambiguous marker pose (the two IPPE solutions reproject with "
                           f"{rms:.3f} and {errors[int(order[1])]:.3f} px); tilt the marker more")
    return make_T(np.asarray(rvecs[best]).ravel(), np.asarray(tvecs[best]).ravel()), rms, ""
