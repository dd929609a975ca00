"""ArUco marker detection with poses in base_link, using what the cell's geometry gives. No ROS.

Input: a grey image of the fixed cage camera, its intrinsics (``CameraIntrinsics``) and its pose
``T_base_camera`` (hand-eye result: camera_optical_frame in base_link). Output: one
:class:`Detection` per marker, poses in base_link (metres, radians; base z up, the table top at
z = 0).

Pipeline for every marker
    1. ``cv2.aruco.ArucoDetector`` with ``CORNER_REFINE_SUBPIX`` (parameters tuned for markers
       of ~15-60 px), then the corners are refined once more by fitting straight lines to
       sub-pixel edge points of the four sides of the black square and intersecting them
       (:func:`refine_corners_by_edges`, every marker of a frame at once); on rendered
       1920x1200 frames this halves the corner error (mean 0.17 -> 0.09 px) and removes the
       size bias of ``cornerSubPix`` at small marker sizes.
    2. Marker size by id: ids in ``box_marker_ids`` are box markers (``box_marker_size_m``),
       every other id (or those in ``cube_marker_ids`` when given) a cube marker.
    3. ``cv2.solvePnPGeneric(..., SOLVEPNP_IPPE_SQUARE)`` gives both solutions of the planar
       ambiguity; :func:`choose_plane_solution` keeps the one whose normal is closest to a
       face a resting cube can show: up (a top face, or a box tab) or horizontal (a side
       face). A marker more than ``max_tilt_deg`` from both is refused (tilted cube).
    4. Top faces and box tabs: the geometry decides, PnP's depth is not used. Cubes rest flat
       and their top faces lie at whole layers, ``z = base + (k + 1) * cube_size``; box
       markers lie at ``z = box_marker_height_m``. The camera rays through the (undistorted)
       corners meet a horizontal plane at depth ``D = c_z - z`` below the camera centre in
       ``c_xy + D * q_i``, so the four points on *any* horizontal plane are one fixed
       quadrilateral ``q_i`` scaled by ``D``: a single closed-form square fit (2-D Procrustes
       with scale) to ``q_i`` gives the yaw, the centre direction and the scale ``sigma``
       (marker side per metre of depth). The known marker size then gives the height
       ``z_size = c_z - size / sigma`` (continuous), the layer is the nearest whole layer
       ``k = round((z_size - base) / cube_size - 1)``, and x, y are re-evaluated exactly on
       that layer's plane. ``layer_offset`` = ``(z_size - z_k) / cube_size`` says how well the
       size fits the chosen layer. Adjacent layers differ by 3 % (table) to 4.6 % (layer 11)
       in apparent size; on rendered 1920x1200 frames the size is measured to ~0.04 %
       (``|layer_offset|`` p95 0.013, max 0.17 layers over 460 markers; with cornerSubPix
       corners alone it is biased by -0.18 layers), at 960x600 (~16 px markers) its standard
       deviation is 0.09 layers. A marker whose size fits no layer (``|layer_offset| >
       max_layer_offset``, half that for a three-corner fit) or lies below the table / above
       ``max_layers`` is refused rather than given a wrong layer.
       Partial occlusion (a taller neighbour hiding an edge of the marker) bends the square:
       when the square fit leaves more than ``max_square_error_px``, the fit is repeated on
       each subset of three corners and the best is kept if it fits within half that;
       otherwise the marker is refused (it is seen again once its neighbour is gone).
       When ``box_geometry`` is given, a cube whose centre lies inside the floor of a box seen
       in the same frame is measured from that box's floor (``wall_thickness_m`` above the
       table) instead of the table.
    5. Side faces (the camera looks almost straight down, so they are seen at grazing angles,
       a few to ~15 px wide): their pose comes from PnP only (the normal made horizontal, the
       layer from the centre's z), which is poor; those narrower than ``min_side_face_px`` or
       whose cube would float or sink are refused. They are never used for a top face's pose.
       A side face of the same id whose cube centre lies within one cube of a top-face
       detection at the same layer only *confirms* it (``side_views`` + 1, the side detection
       is dropped); the others (e.g. faces of lower cubes of a stack) stay in the list as
       ``face="side"`` detections for the caller to use or ignore (marker_detector_node does
       not publish them).

Every refused marker is listed with its reason in :attr:`FrameResult.rejected`.
:class:`MultiFrameAverager` averages the detections of several frames of a static scene;
:func:`draw_detections` draws a frame's markers, axes, ids and layers.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Collection, Iterable, Sequence

import cv2
import numpy as np

from cube_sorter_robot.transforms import rot_z, wrap_angle_incl_pi

from .marker_corners import (UNIT_SQUARE, refine_corners_by_edges, refine_many_corners_by_edges,
                             marker_corners_m, side_lengths_px, solve_marker_pnp, unit_depth_points,
                             unit_depth_points_many)

KIND_CUBE = "cube"
KIND_BOX = "box"
FACE_TOP = "top"
FACE_SIDE = "side"

#: "not given" for an argument that may be None
_UNSET = object()

BOX_MARKER_HEIGHT_M = 0.002
"""Height of a box marker above the table: the top of the flat tab it is printed on."""

# ==========================================================================================
# Data
# ==========================================================================================


@dataclass(frozen=True)
class BoxGeometry:
    """What the detector needs to know of a box to recognise cubes lying in it.

    ``inner_size_m`` (local x, local y): the floor inside the walls; ``wall_thickness_m``:
    the walls' and the floor's thickness (a cube in a box stands that high); ``marker_offset_m``:
    distance from the box centre to its marker centre along the box's local -x axis.
    """

    inner_size_m: tuple[float, float]
    wall_thickness_m: float
    marker_offset_m: float


@dataclass(frozen=True)
class Detection:
    """One marker seen in one frame (or averaged over ``views`` frames), base_link.

    Attributes:
        marker_id: ArUco id.
        kind: ``"cube"`` or ``"box"``.
        face: ``"top"`` (top face of a cube, or a box tab) or ``"side"`` (a cube's side face).
        position_m: shape (3,), metres. A cube: the cube's centre; a box: the marker centre.
        yaw_rad: rotation about base +z of the marker's x axis (top faces, boxes), in
            (-pi, pi]; for a side face the direction of its horizontal outward normal (a cube
            axis: the cube's yaw modulo pi/2).
        T_base_marker: shape (4, 4), the marker's pose (OpenCV marker frame: x right, y up, z
            out of the face) in base_link.
        layer: cubes: 0 = on the table (or a box floor), k = bottom face at k cube sizes;
            -1 for boxes.
        corners_px: shape (4, 2), the refined image corners, ArUco order (top-left, top-right,
            bottom-right, bottom-left of the marker), pixels.
        reprojection_error_px: RMS distance between the detected corners and those of the
            final pose projected into the image, pixels.
        layer_offset: (height from the marker's size - height of the chosen layer) in cube
            sizes; near 0 when the size fits the layer well (top faces; 0 for side faces).
        corners_used: corners the pose rests on (4, or 3 when one was occluded).
        side_views: side-face markers of the same cube that confirmed this detection.
        views: frames averaged into this detection (1 = a single frame).
        pnp_position_m: shape (3,), the marker centre PnP alone gives (before the geometry),
            for diagnostics.
    """

    marker_id: int
    kind: str
    face: str
    position_m: np.ndarray
    yaw_rad: float
    T_base_marker: np.ndarray
    layer: int
    corners_px: np.ndarray
    reprojection_error_px: float
    layer_offset: float = 0.0
    corners_used: int = 4
    side_views: int = 0
    views: int = 1
    pnp_position_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))


@dataclass(frozen=True)
class Rejection:
    """A marker found in the image but refused; ``reason`` says why. ``position_m``: where its
    marker is in base_link (solvePnP alone, roughly) when that is known, e.g. for a tilted
    cube: nothing to pick, but something stands there."""

    marker_id: int
    corners_px: np.ndarray
    reason: str
    position_m: np.ndarray | None = None


@dataclass
class FrameResult:
    """What :meth:`MarkerDetector.detect_frame` found in one image."""

    detections: list[Detection]
    rejected: list[Rejection]
    detect_time_s: float
    """Wall time of ``ArucoDetector.detectMarkers`` alone, seconds."""
    total_time_s: float
    """Wall time of the whole :meth:`MarkerDetector.detect_frame`, seconds."""


# ==========================================================================================
# Geometry helpers
# ==========================================================================================


def fit_square(points: np.ndarray, model: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """Least-squares 2-D similarity fit ``points ~ centre + scale * R(theta) @ model``.

    Args:
        points: shape (N, 2), N >= 2, the observed corners (any unit).
        model: shape (N, 2), the same corners of the model (e.g. rows of a unit square).

    Returns:
        ``(offset, scale, theta_rad, rms)``: ``offset`` shape (2,) is where the model's origin
        lands, ``rms`` the RMS residual in the unit of ``points``.
    """
    p_mean, m_mean = points.mean(axis=0), model.mean(axis=0)
    p, m = points - p_mean, model - m_mean
    dot = float(np.sum(m * p))
    cross = float(np.sum(m[:, 0] * p[:, 1] - m[:, 1] * p[:, 0]))
    theta = math.atan2(cross, dot)
    scale = math.hypot(dot, cross) / float(np.sum(m * m))
    c, s = math.cos(theta), math.sin(theta)
    rotation = np.array([[c, -s], [s, c]])
    offset = p_mean - scale * rotation @ m_mean
    fitted = offset + scale * model @ rotation.T
    rms = float(np.sqrt(np.mean(np.sum((points - fitted) ** 2, axis=1))))
    return offset, scale, theta, rms


def fit_squares(points: np.ndarray, model: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``fit_square`` of many point sets at once: ``points`` shape (M, N, 2), one ``model``
    (N, 2); returns ``(offset (M, 2), scale (M,), theta_rad (M,), rms (M,))``."""
    p_mean, m_mean = points.mean(axis=1), model.mean(axis=0)
    p, m = points - p_mean[:, None, :], model - m_mean
    dot = np.sum(m * p, axis=(1, 2))
    cross = np.sum(m[:, 0] * p[..., 1] - m[:, 1] * p[..., 0], axis=1)
    theta = np.arctan2(cross, dot)
    scale = np.hypot(dot, cross) / float(np.sum(m * m))
    c, s = np.cos(theta), np.sin(theta)
    rotation = np.stack([np.stack([c, -s], axis=1), np.stack([s, c], axis=1)], axis=1)
    offset = p_mean - scale[:, None] * np.einsum("mij,j->mi", rotation, m_mean)
    fitted = offset[:, None, :] + scale[:, None, None] * np.einsum("nj,mij->mni", model, rotation)
    rms = np.sqrt(np.mean(np.sum((points - fitted) ** 2, axis=2), axis=1))
    return offset, scale, theta, rms


def choose_plane_solution(R_base_camera: np.ndarray, rvecs: Sequence[np.ndarray]
                          ) -> tuple[int, str, float]:
    """Resolve the IPPE planar ambiguity with what a resting cube can show.

    Args:
        R_base_camera: shape (3, 3), camera_optical_frame's axes in base_link.
        rvecs: the rotation vectors of ``solvePnPGeneric``'s solutions (marker in camera).

    Returns:
        ``(index, face, deviation_deg)``: the solution whose marker normal (+z of the marker
        frame) in base_link is closest to up (``"top"``) or to horizontal (``"side"``), and
        how far (degrees) it is from that ideal.
    """
    best: tuple[float, int, str] | None = None
    for index, rvec in enumerate(rvecs):
        R_camera_marker, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))
        normal = R_base_camera @ R_camera_marker[:, 2]
        tilt_deg = math.degrees(math.acos(max(-1.0, min(1.0, float(normal[2])))))
        for face, deviation in ((FACE_TOP, tilt_deg), (FACE_SIDE, abs(90.0 - tilt_deg))):
            if best is None or deviation < best[0]:
                best = (deviation, index, face)
    if best is None:
        raise ValueError("choose_plane_solution: no PnP solution given")
    return best[1], best[2], best[0]


def _check_transform(T: np.ndarray, name: str) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{name} must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if np.max(np.abs(R @ R.T - np.eye(3))) > 1e-4 or np.linalg.det(R) < 0.0:
        raise ValueError(f"{name}: its rotation part is not a proper rotation")
    if np.max(np.abs(T[3] - [0.0, 0.0, 0.0, 1.0])) > 1e-9:
        raise ValueError(f"{name}: the last row must be [0, 0, 0, 1]")
    return T


# ==========================================================================================
# The detector
# ==========================================================================================


class MarkerDetector:
    """Detects the cell's ArUco markers in grey images and gives their poses in base_link.

    Args:
        dictionary_name: a cv2.aruco predefined dictionary, e.g. ``"DICT_4X4_50"``.
        cube_marker_size_m: side of a cube marker's black square, metres.
        box_marker_size_m: side of a box marker's black square, metres.
        box_marker_ids: ids that mark boxes (all others mark cubes).
        cube_size_m: cube edge, metres (the layer height).
        T_base_camera: shape (4, 4), camera_optical_frame in base_link.
        intrinsics: ``CameraIntrinsics`` (width, height, K, D) of the images to come.
        max_layers: layers a cube may be found in (0 .. max_layers - 1).
        cube_marker_ids: when given, the only ids accepted on cubes; another id that is not a
            box id is refused as unknown. None: every id not in ``box_marker_ids``.
        box_marker_height_m: height of the box markers above the table, metres.
        box_geometry: when given, cubes inside a box seen in the same frame are measured from
            its floor.
        max_tilt_deg: a marker further than this from both a top and a side face is refused.
        max_layer_offset: a top face whose size misses every layer plane by more than this
            fraction of a layer is refused.
        max_square_error_px: RMS residual of the square fit (pixels) above which a corner is
            taken as occluded. Clean rendered markers stay below 0.22 px; raise it for a
            noisier camera (about 1.5 x its corner noise).
        max_box_height_error_m: a box-id marker whose size puts it further than this from the
            tab height is refused (not a box tab: a cube carrying a box id, or a wrong size).
        min_side_face_px: a side face whose narrowest side in the image is shorter (pixels)
            is refused: seen that obliquely, PnP gives no usable pose.
        refine_edges: refine ArUco's corners by line fits to the edges (recommended).

    Raises:
        ValueError: a bad argument, with what is wrong.
    """

    def __init__(self, dictionary_name: str, cube_marker_size_m: float, box_marker_size_m: float,
                 box_marker_ids: Iterable[int], cube_size_m: float, T_base_camera: np.ndarray,
                 intrinsics, *, max_layers: int = 16,
                 cube_marker_ids: Collection[int] | None = None,
                 box_marker_height_m: float = BOX_MARKER_HEIGHT_M,
                 box_geometry: BoxGeometry | None = None, max_tilt_deg: float = 25.0,
                 max_layer_offset: float = 0.3, max_square_error_px: float = 0.3,
                 max_box_height_error_m: float = 0.02, min_side_face_px: float = 8.0,
                 refine_edges: bool = True):
        dictionary_id = getattr(cv2.aruco, str(dictionary_name), None) \
            if str(dictionary_name).startswith("DICT_") else None
        if not isinstance(dictionary_id, int):
            raise ValueError(f"dictionary_name {dictionary_name!r} is not a cv2.aruco predefined "
                             "dictionary such as 'DICT_4X4_50'")
        for label, value in (("cube_marker_size_m", cube_marker_size_m),
                             ("box_marker_size_m", box_marker_size_m),
                             ("cube_size_m", cube_size_m), ("max_tilt_deg", max_tilt_deg),
                             ("max_layer_offset", max_layer_offset),
                             ("max_square_error_px", max_square_error_px),
                             ("max_box_height_error_m", max_box_height_error_m),
                             ("min_side_face_px", min_side_face_px)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a positive finite number, got {value!r}")
        if cube_marker_size_m >= cube_size_m:
            raise ValueError(f"cube_marker_size_m {cube_marker_size_m} must be smaller than "
                             f"cube_size_m {cube_size_m}")
        if not 0.0 < max_layer_offset <= 0.5:
            raise ValueError(f"max_layer_offset must lie in (0, 0.5], got {max_layer_offset}")
        if isinstance(max_layers, bool) or not isinstance(max_layers, int) or max_layers < 1:
            raise ValueError(f"max_layers must be a whole number >= 1, got {max_layers!r}")
        self.dictionary = cv2.aruco.getPredefinedDictionary(dictionary_id)
        self.dictionary_name = str(dictionary_name)
        n_ids = int(self.dictionary.bytesList.shape[0])
        self.box_marker_ids = frozenset(int(i) for i in box_marker_ids)
        self.cube_marker_ids = None if cube_marker_ids is None else frozenset(
            int(i) for i in cube_marker_ids)
        for i in self.box_marker_ids | (self.cube_marker_ids or frozenset()):
            if not 0 <= i < n_ids:
                raise ValueError(f"marker id {i} is not in {dictionary_name} (0..{n_ids - 1})")
        if self.cube_marker_ids and self.cube_marker_ids & self.box_marker_ids:
            raise ValueError(f"cube_marker_ids and box_marker_ids share ids "
                             f"{sorted(self.cube_marker_ids & self.box_marker_ids)}")
        self.cube_marker_size_m = float(cube_marker_size_m)
        self.box_marker_size_m = float(box_marker_size_m)
        self.cube_size_m = float(cube_size_m)
        self.max_layers = max_layers
        self.box_marker_height_m = float(box_marker_height_m)
        self.box_geometry = box_geometry
        self.max_tilt_deg = float(max_tilt_deg)
        self.max_layer_offset = float(max_layer_offset)
        self.max_square_error_px = float(max_square_error_px)
        self.max_box_height_error_m = float(max_box_height_error_m)
        self.min_side_face_px = float(min_side_face_px)
        self.refine_edges = bool(refine_edges)
        self.T_base_camera = _check_transform(T_base_camera, "T_base_camera")
        self.R_base_camera = self.T_base_camera[:3, :3]
        self.camera_position_m = self.T_base_camera[:3, 3]
        self.T_camera_base = np.linalg.inv(self.T_base_camera)
        K = np.asarray(intrinsics.K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError("intrinsics.K must be a finite 3x3 camera matrix with fx, fy > 0")
        self.K = K
        self.D = np.asarray(intrinsics.D, dtype=float).ravel()
        self.image_size = (int(intrinsics.width), int(intrinsics.height))
        self.focal_px = float(math.sqrt(K[0, 0] * K[1, 1]))
        self._aruco = cv2.aruco.ArucoDetector(self.dictionary, self._aruco_parameters())
        #: marker side in cells: the bits and the black border
        self._cells = self.dictionary.markerSize + 2

    @classmethod
    def from_scene(cls, scene, T_base_camera: np.ndarray, intrinsics,
                   **options) -> "MarkerDetector":
        """A detector for the dictionary, sizes, box ids and box geometry of a
        ``cube_sorter_robot.scene.Scene``; ``options`` as for the constructor."""
        from cube_sorter_robot.scene import BOX_TAB_THICKNESS_M

        options.setdefault("box_marker_height_m", BOX_TAB_THICKNESS_M)
        options.setdefault("box_geometry", BoxGeometry(
            inner_size_m=tuple(scene.box_inner_size_m), wall_thickness_m=scene.box_wall_thickness_m,
            marker_offset_m=scene.box_outer_size_m[0] / 2.0 + scene.box_tab_size_m / 2.0))
        return cls(scene.dictionary, scene.cube_marker_size_m, scene.box_marker_size_m,
                   scene.box_marker_ids, scene.cube_size_m, T_base_camera, intrinsics, **options)

    def _aruco_parameters(self) -> "cv2.aruco.DetectorParameters":
        """Detector parameters for small markers (15-60 px) in a sharp, evenly lit image."""
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        # window ~half a marker cell: large enough to average, small enough to stay off the
        # white margin's outer edge and the first inner bit (one cell away)
        params.relativeCornerRefinmentWinSize = 0.5
        params.cornerRefinementWinSize = 5
        params.cornerRefinementMaxIterations = 50
        params.cornerRefinementMinAccuracy = 0.01
        # accept markers down to ~10 px a side, whatever the image size
        params.minMarkerPerimeterRate = 40.0 / max(self.image_size)
        params.adaptiveThreshWinSizeMin = 3
        params.adaptiveThreshWinSizeMax = 23
        params.adaptiveThreshWinSizeStep = 10
        params.polygonalApproxAccuracyRate = 0.05
        # neighbouring cubes' markers can be closer than the default allows (touching cubes)
        params.minMarkerDistanceRate = 0.05
        # fewer corrected bits: a misread id is worse than a missed marker
        params.errorCorrectionRate = 0.3
        return params

    # -- public -------------------------------------------------------------------------------
    def marker_size_m(self, marker_id: int) -> float:
        """Side of the black square of marker ``marker_id``, metres."""
        if marker_id in self.box_marker_ids:
            return self.box_marker_size_m
        return self.cube_marker_size_m

    def detect(self, gray_image: np.ndarray) -> list[Detection]:
        """Detections in ``gray_image`` (2-D uint8, the intrinsics' size); see
        :meth:`detect_frame`."""
        return self.detect_frame(gray_image).detections

    def detect_frame(self, gray_image: np.ndarray) -> FrameResult:
        """Detect every marker in one grey image and estimate its pose in base_link.

        Raises:
            ValueError: the image is not a non-empty 2-D uint8 array of the intrinsics' size.
        """
        start = time.perf_counter()
        gray = self._check_image(gray_image)
        t0 = time.perf_counter()
        corners_list, ids, _ = self._aruco.detectMarkers(gray)
        detect_time = time.perf_counter() - t0
        detections: list[Detection] = []
        rejected: list[Rejection] = []
        if ids is None:
            return FrameResult([], [], detect_time, time.perf_counter() - start)
        corners_all = np.asarray(corners_list, dtype=float).reshape(-1, 4, 2)
        if self.refine_edges:   # every marker's edges at once (refine_corners_by_edges each)
            corners_all, _ = refine_many_corners_by_edges(gray, corners_all,
                                                          self._search_px_many(corners_all))
        # where every corner's ray meets the plane one metre below the camera, in one go
        unit_depth = unit_depth_points_many(corners_all, self.K, self.D, self.R_base_camera)
        # and the square fit of the four corners there (``_flat_fit``), every marker at once
        down = [k for k, q in enumerate(unit_depth) if q is not None]
        fits: list = [None] * len(unit_depth)
        if down:
            offset, sigma, yaw, rms = fit_squares(np.array([unit_depth[k] for k in down]),
                                                  UNIT_SQUARE)
            for row, k in enumerate(down):
                fits[k] = (unit_depth[k], (offset[row], float(sigma[row]), float(yaw[row]),
                                           float(rms[row])))
        candidates = [(int(marker_id), corners, fit)
                      for marker_id, corners, fit in zip(ids.ravel(), corners_all, fits)]
        boxes = []
        for marker_id, corners, q in candidates:
            if marker_id in self.box_marker_ids:
                result = self._box(marker_id, corners, q)
                (boxes if isinstance(result, Detection) else rejected).append(result)
        floors = self._box_floors(boxes)
        cubes, sides = [], []
        for marker_id, corners, q in candidates:
            if marker_id in self.box_marker_ids:
                continue
            if self.cube_marker_ids is not None and marker_id not in self.cube_marker_ids:
                rejected.append(Rejection(marker_id, corners, f"unknown id {marker_id}: neither a "
                                          f"box id {sorted(self.box_marker_ids)} nor a cube id "
                                          f"{sorted(self.cube_marker_ids)}"))
                continue
            result = self._cube(marker_id, corners, floors, q)
            if isinstance(result, Rejection):
                rejected.append(result)
            else:
                (cubes if result.face == FACE_TOP else sides).append(result)
        cubes, sides = self._merge_side_views(cubes, sides)
        detections = boxes + cubes + sides
        return FrameResult(detections, rejected, detect_time, time.perf_counter() - start)

    # -- steps ----------------------------------------------------------------------------------
    def _check_image(self, gray_image) -> np.ndarray:
        if not isinstance(gray_image, np.ndarray):
            raise ValueError(f"the image must be a numpy array, got {type(gray_image).__name__}")
        if gray_image.size == 0:
            raise ValueError("the image is empty")
        if gray_image.ndim != 2:
            raise ValueError(f"the image must be grey (2-D), got shape {gray_image.shape}; convert "
                             "it with cv2.cvtColor first")
        if gray_image.dtype != np.uint8:
            raise ValueError(f"the image must be uint8, got {gray_image.dtype}")
        height, width = gray_image.shape
        if (width, height) != self.image_size:
            raise ValueError(f"the image is {width}x{height} but the intrinsics are for "
                             f"{self.image_size[0]}x{self.image_size[1]}")
        return np.ascontiguousarray(gray_image)

    def _search_px(self, corners: np.ndarray) -> float:
        """Edge search half-width: 0.8 marker cells (the white margin and the first inner bit
        are one cell away), 1..3 px."""
        cells = self.dictionary.markerSize + 2
        side = float(np.mean(side_lengths_px(corners)))
        return float(np.clip(0.8 * side / cells, 1.0, 3.0))

    def _search_px_many(self, corners: np.ndarray) -> np.ndarray:
        """``_search_px`` of many markers, corners shape (N, 4, 2): shape (N,)."""
        edges = corners[:, [1, 2, 3, 0]] - corners
        sides = np.sqrt(np.sum(edges * edges, axis=2))
        return np.clip(0.8 * np.mean(sides, axis=1) / self._cells, 1.0, 3.0)

    def _pnp(self, marker_id: int, corners: np.ndarray, size_m: float):
        """Both IPPE solutions; returns (rvec, face, deviation_deg, marker centre in base_link)
        of the chosen one, or a Rejection when there is none."""
        rvecs, tvecs, _ = solve_marker_pnp(corners, size_m, self.K, self.D)
        if not rvecs:
            return Rejection(marker_id, corners, "solvePnP found no pose")
        index, face, deviation = choose_plane_solution(self.R_base_camera, rvecs)
        position = self.R_base_camera @ tvecs[index].reshape(3) + self.camera_position_m
        return rvecs[index].reshape(3), face, deviation, position

    def _project(self, points_base: np.ndarray) -> np.ndarray:
        in_camera = points_base @ self.T_camera_base[:3, :3].T + self.T_camera_base[:3, 3]
        uv, _ = cv2.projectPoints(in_camera.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                  self.K, self.D)
        return uv.reshape(-1, 2)

    def _flat_fit(self, corners: np.ndarray, q=_UNSET):
        """Square fit of a horizontal marker on the unit-depth plane. ``q``: what
        ``detect_frame`` computed for every marker at once, ``(q_i, fit_square(q_i,
        UNIT_SQUARE))`` or None (a ray above the horizon); computed here when not given.

        Returns:
            ``(fit, used, rms_px)``: ``fit`` = (offset (2,), sigma [1/m], yaw [rad]) or None
            when no set of corners forms a square; ``used`` the indices of the corners it
            rests on; ``rms_px`` the fit's RMS residual, in pixels (unit-depth lengths times
            the focal length: exact for a camera looking straight down, within ~20 % for rays
            up to 25 deg off the vertical, which is all a threshold needs).
        """
        if q is _UNSET:   # detect_frame gives (q_i, the four-corner fit), or None
            q = unit_depth_points(corners, self.K, self.D, self.R_base_camera)
            q = None if q is None else (q, fit_square(q, UNIT_SQUARE))
        if q is None:
            return None, (), math.inf
        q, (offset, sigma, yaw, rms) = q
        rms_px = rms * self.focal_px
        if rms_px <= self.max_square_error_px and sigma > 0:
            return (offset, sigma, yaw), (0, 1, 2, 3), rms_px
        best = None
        for drop in range(4):
            keep = [i for i in range(4) if i != drop]
            sub_offset, sub_sigma, sub_yaw, sub_rms = fit_square(q[keep], UNIT_SQUARE[keep])
            if best is None or sub_rms * self.focal_px < best[2]:
                best = ((sub_offset, sub_sigma, sub_yaw), tuple(keep), sub_rms * self.focal_px)
        # three corners leave two degrees of freedom to check the fit with: ask for more
        if best is not None and best[2] <= self.max_square_error_px / 2.0 and best[0][1] > 0:
            return best
        return None, (), rms_px

    def _box(self, marker_id: int, corners: np.ndarray, q=_UNSET) -> Detection | Rejection:
        size = self.box_marker_size_m
        pnp = self._pnp(marker_id, corners, size)
        if isinstance(pnp, Rejection):
            return pnp
        rvec, face, deviation, pnp_position = pnp
        if face != FACE_TOP or deviation > self.max_tilt_deg:
            return Rejection(marker_id, corners, f"box id {marker_id} is not lying flat (its "
                             f"normal is {deviation:.0f} deg from a {face} face): a cube carrying "
                             "a box id?")
        fit, used, fit_px = self._flat_fit(corners, q)
        if fit is None:
            return Rejection(marker_id, corners, f"box id {marker_id}: its corners do not form a "
                             f"square (fit error {fit_px:.2f} px): partly hidden, or a ray "
                             "above the horizon?")
        offset, sigma, yaw = fit
        height_from_size = self.camera_position_m[2] - size / sigma
        if abs(height_from_size - self.box_marker_height_m) > self.max_box_height_error_m:
            return Rejection(marker_id, corners, f"box id {marker_id}: its size puts it at z = "
                             f"{height_from_size:.3f} m, not on the table: a cube carrying a box "
                             "id, or a wrong box marker size?")
        z = self.box_marker_height_m
        xy = self.camera_position_m[:2] + (self.camera_position_m[2] - z) * offset
        position = np.array([xy[0], xy[1], z])
        T = np.eye(4)
        T[:3, :3] = rot_z(yaw)
        T[:3, 3] = position
        return Detection(marker_id=marker_id, kind=KIND_BOX, face=FACE_TOP, position_m=position,
                         yaw_rad=wrap_angle_incl_pi(yaw), T_base_marker=T, layer=-1, corners_px=corners,
                         reprojection_error_px=self._reprojection_error(T, size, corners),
                         layer_offset=(height_from_size - z) / self.cube_size_m,
                         corners_used=len(used), pnp_position_m=pnp_position)

    def _box_floors(self, boxes: Sequence[Detection]) -> list[tuple[np.ndarray, float]]:
        """(centre xy, yaw) of each detected box, when the box geometry is known."""
        if self.box_geometry is None:
            return []
        floors = []
        for box in boxes:
            direction = np.array([math.cos(box.yaw_rad), math.sin(box.yaw_rad)])
            floors.append((box.position_m[:2] + self.box_geometry.marker_offset_m * direction,
                           box.yaw_rad))
        return floors

    def _floor_height(self, xy: np.ndarray, floors) -> float:
        """Height a cube at ``xy`` stands on: a detected box's floor, or the table (0)."""
        if self.box_geometry is None:
            return 0.0
        half_x, half_y = (s / 2.0 for s in self.box_geometry.inner_size_m)
        for centre, yaw in floors:
            c, s = math.cos(yaw), math.sin(yaw)
            dx, dy = xy - centre
            if abs(c * dx + s * dy) <= half_x and abs(-s * dx + c * dy) <= half_y:
                return self.box_geometry.wall_thickness_m
        return 0.0

    def _cube(self, marker_id: int, corners: np.ndarray, floors, q=_UNSET) -> Detection | Rejection:
        size = self.cube_marker_size_m
        pnp = self._pnp(marker_id, corners, size)
        if isinstance(pnp, Rejection):
            return pnp
        rvec, face, deviation, pnp_position = pnp
        if deviation > self.max_tilt_deg:
            return Rejection(marker_id, corners, f"cube id {marker_id}: its face is tilted "
                             f"{deviation:.0f} deg from a resting cube's {face} face", pnp_position)
        if face == FACE_SIDE:
            return self._side(marker_id, corners, rvec, pnp_position)
        fit, used, fit_px = self._flat_fit(corners, q)
        if fit is None:
            return Rejection(marker_id, corners, f"cube id {marker_id}: its corners do not form "
                             f"a square (fit error {fit_px:.2f} px): partly hidden by a "
                             "neighbour, or a ray above the horizon?")
        offset, sigma, yaw = fit
        camera_z = self.camera_position_m[2]
        height_from_size = camera_z - size / sigma
        # where the cube would stand with its top at the size's height: inside a box or not
        xy_rough = self.camera_position_m[:2] + (camera_z - height_from_size) * offset
        base = self._floor_height(xy_rough, floors)
        layer_float = (height_from_size - base) / self.cube_size_m - 1.0
        layer = int(round(layer_float))
        # three corners (one hidden) check the size less well: ask for a closer fit
        allowed_offset = self.max_layer_offset * (1.0 if len(used) == 4 else 0.5)
        if not 0 <= layer < self.max_layers or abs(layer_float - layer) > allowed_offset:
            return Rejection(marker_id, corners, f"cube id {marker_id}: its size puts its top at "
                             f"z = {height_from_size:.3f} m ({layer_float:+.2f} layers), which "
                             f"fits no layer 0..{self.max_layers - 1} within "
                             f"{allowed_offset:.2f} layers ({len(used)} corners used; a wrong "
                             "marker size, a cube not resting flat, or partly hidden?)")
        top_z = base + (layer + 1) * self.cube_size_m
        xy = self.camera_position_m[:2] + (camera_z - top_z) * offset
        T = np.eye(4)
        T[:3, :3] = rot_z(yaw)
        T[:3, 3] = [xy[0], xy[1], top_z]
        centre = np.array([xy[0], xy[1], top_z - self.cube_size_m / 2.0])
        return Detection(marker_id=marker_id, kind=KIND_CUBE, face=FACE_TOP, position_m=centre,
                         yaw_rad=wrap_angle_incl_pi(yaw), T_base_marker=T, layer=layer,
                         corners_px=corners,
                         reprojection_error_px=self._reprojection_error(T, size, corners),
                         layer_offset=layer_float - layer, corners_used=len(used),
                         pnp_position_m=pnp_position)

    def _side(self, marker_id: int, corners: np.ndarray, rvec: np.ndarray,
              pnp_position: np.ndarray) -> Detection | Rejection:
        """A side face from PnP: the normal made horizontal, the layer from the centre's z.

        Refused when seen too obliquely (its narrowest side shorter than
        ``min_side_face_px``: PnP is then meaningless) or when its cube would not stand on
        the table or a whole layer."""
        narrowest = float(np.min(side_lengths_px(corners)))
        if narrowest < self.min_side_face_px:
            return Rejection(marker_id, corners, f"cube id {marker_id}: side face seen too "
                             f"obliquely ({narrowest:.1f} px wide) for a pose")
        R_camera_marker, _ = cv2.Rodrigues(rvec.reshape(3, 1))
        R = self.R_base_camera @ R_camera_marker
        normal = np.array([R[0, 2], R[1, 2], 0.0])
        normal /= np.linalg.norm(normal)
        centre = pnp_position - normal * self.cube_size_m / 2.0
        layer_float = centre[2] / self.cube_size_m - 0.5
        layer = int(round(layer_float))
        if not 0 <= layer < self.max_layers or abs(layer_float - layer) > 0.5 * 0.9:
            return Rejection(marker_id, corners, f"cube id {marker_id}: side face whose cube "
                             f"centre would be at z = {centre[2]:.3f} m, on no layer")
        # the marker's x axis: PnP's, made perpendicular to the horizontal normal; y = z x x
        x_axis = R[:, 0] - (R[:, 0] @ normal) * normal
        x_axis /= np.linalg.norm(x_axis)
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x_axis, np.cross(normal, x_axis), normal])
        T[:3, 3] = pnp_position
        return Detection(marker_id=marker_id, kind=KIND_CUBE, face=FACE_SIDE, position_m=centre,
                         yaw_rad=wrap_angle_incl_pi(math.atan2(normal[1], normal[0])), T_base_marker=T,
                         layer=layer, corners_px=corners,
                         reprojection_error_px=self._reprojection_error(
                             T, self.cube_marker_size_m, corners),
                         pnp_position_m=pnp_position)

    def _merge_side_views(self, tops: list[Detection], sides: list[Detection]
                          ) -> tuple[list[Detection], list[Detection]]:
        """Side faces of a cube already seen from the top confirm it instead of repeating it."""
        remaining = []
        tops = list(tops)
        for side in sides:
            match = None
            for i, top in enumerate(tops):
                if (top.marker_id == side.marker_id and top.layer == side.layer
                        and np.linalg.norm(top.position_m[:2] - side.position_m[:2])
                        < self.cube_size_m):
                    match = i
                    break
            if match is None:
                remaining.append(side)
            else:
                tops[match] = replace(tops[match], side_views=tops[match].side_views + 1)
        return tops, remaining

    def _reprojection_error(self, T_base_marker: np.ndarray, size_m: float,
                            corners: np.ndarray) -> float:
        model = marker_corners_m(size_m)          # (4, 3), cached per size
        points = model @ T_base_marker[:3, :3].T + T_base_marker[:3, 3]
        projected = self._project(points)
        return float(np.sqrt(np.mean(np.sum((projected - corners) ** 2, axis=1))))

    def camera_pose_of(self, T_base_marker: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(rvec, tvec)`` of a marker pose given in base_link, in the camera frame (for
        ``cv2.drawFrameAxes``)."""
        T = self.T_camera_base @ np.asarray(T_base_marker, dtype=float)
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        return rvec.reshape(3), T[:3, 3].copy()


# ==========================================================================================
# Averaging frames of a static scene
# ==========================================================================================


class MultiFrameAverager:
    """Averages the detections of several frames of a scene that does not move.

    Detections of the same id, kind and face whose positions lie within ``radius_m`` (xy)
    are one object. Its average: the most frequent layer (ties: the lower), and over the
    detections of that layer the mean position, the circular mean of the yaws, the mean
    corners and reprojection error; ``views`` = number of frames that saw it.

    Args:
        radius_m: xy distance within which two detections are the same object, metres
            (half a cube is a good value: two cubes cannot be closer in one layer).
        min_views: objects seen in fewer frames are left out of :meth:`result`.
    """

    def __init__(self, radius_m: float = 0.02, min_views: int = 1):
        if not (math.isfinite(radius_m) and radius_m > 0):
            raise ValueError(f"radius_m must be a positive number, got {radius_m!r}")
        if isinstance(min_views, bool) or not isinstance(min_views, int) or min_views < 1:
            raise ValueError(f"min_views must be a whole number >= 1, got {min_views!r}")
        self.radius_m = float(radius_m)
        self.min_views = min_views
        self.frames = 0
        self._clusters: list[list[Detection]] = []

    def add(self, detections: Iterable[Detection]) -> None:
        """Add the detections of one frame."""
        self.frames += 1
        for detection in detections:
            for cluster in self._clusters:
                head = cluster[0]
                if (head.marker_id == detection.marker_id and head.kind == detection.kind
                        and head.face == detection.face
                        and np.linalg.norm(np.mean([d.position_m[:2] for d in cluster], axis=0)
                                           - detection.position_m[:2]) < self.radius_m):
                    cluster.append(detection)
                    break
            else:
                self._clusters.append([detection])

    def reset(self) -> None:
        """Forget every frame."""
        self.frames = 0
        self._clusters = []

    def result(self) -> list[Detection]:
        """One averaged detection per object seen in at least ``min_views`` frames."""
        out = []
        for cluster in self._clusters:
            if len(cluster) < self.min_views:
                continue
            layers = [d.layer for d in cluster]
            layer = max(set(layers), key=lambda k: (layers.count(k), -k))
            members = [d for d in cluster if d.layer == layer]
            position = np.mean([d.position_m for d in members], axis=0)
            yaw = math.atan2(float(np.mean([math.sin(d.yaw_rad) for d in members])),
                             float(np.mean([math.cos(d.yaw_rad) for d in members])))
            T = np.mean([d.T_base_marker for d in members], axis=0)
            if members[0].face == FACE_TOP:
                T[:3, :3] = rot_z(yaw)
            else:
                T[:3, :3] = members[-1].T_base_marker[:3, :3]
            T[3] = [0.0, 0.0, 0.0, 1.0]
            out.append(replace(
                members[-1], position_m=position, yaw_rad=wrap_angle_incl_pi(yaw), T_base_marker=T,
                layer=layer, corners_px=np.mean([d.corners_px for d in members], axis=0),
                reprojection_error_px=float(np.mean([d.reprojection_error_px for d in members])),
                layer_offset=float(np.mean([d.layer_offset for d in members])),
                side_views=max(d.side_views for d in members), views=len(cluster),
                pnp_position_m=np.mean([d.pnp_position_m for d in members], axis=0)))
        return out


# ==========================================================================================
# Drawing
# ==========================================================================================

_COLOURS_BGR = {KIND_BOX: (255, 140, 0), FACE_TOP: (0, 200, 0), FACE_SIDE: (0, 210, 230),
                "rejected": (0, 0, 255)}


def draw_detections(image: np.ndarray, frame: FrameResult, detector: MarkerDetector,
                    scale: float = 1.0) -> np.ndarray:
    """A BGR copy of ``image`` with the markers of ``frame`` drawn, resized by ``scale``.

    Cube top faces green with their axes and ``id Lk`` (layer), boxes orange (``box id``),
    side faces yellow (``id s``), refused markers red (``id ?``). Lines and text are drawn at
    full size, thick enough to stay legible after the resize.

    Args:
        image: the frame, 2-D (grey) or BGR uint8, the detector's image size.
        frame: what :meth:`MarkerDetector.detect_frame` found in it.
        detector: the detector (camera model, for the axes).
        scale: output size / input size, in (0, 1].
    """
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"scale must lie in (0, 1], got {scale}")
    canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    thickness = max(1, int(round(1.5 / scale)))
    font_scale = 0.45 / scale
    for detection in frame.detections:
        if detection.kind == KIND_BOX:
            colour, label = _COLOURS_BGR[KIND_BOX], f"box {detection.marker_id}"
        elif detection.face == FACE_TOP:
            colour, label = _COLOURS_BGR[FACE_TOP], f"{detection.marker_id} L{detection.layer}"
        else:
            colour, label = _COLOURS_BGR[FACE_SIDE], f"{detection.marker_id} s"
        polygon = np.round(detection.corners_px).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(canvas, [polygon], True, colour, thickness, cv2.LINE_AA)
        size = detector.marker_size_m(detection.marker_id)
        rvec, tvec = detector.camera_pose_of(detection.T_base_marker)
        cv2.drawFrameAxes(canvas, detector.K, detector.D, rvec, tvec, 0.6 * size, thickness)
        _put_label(canvas, label, detection.corners_px, colour, font_scale, thickness)
    for rejection in frame.rejected:
        polygon = np.round(rejection.corners_px).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(canvas, [polygon], True, _COLOURS_BGR["rejected"], thickness, cv2.LINE_AA)
        _put_label(canvas, f"{rejection.marker_id} ?", rejection.corners_px,
                   _COLOURS_BGR["rejected"], font_scale, thickness)
    if scale != 1.0:
        canvas = cv2.resize(canvas, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return canvas


def _put_label(canvas: np.ndarray, text: str, corners_px: np.ndarray, colour, font_scale: float,
               thickness: int) -> None:
    corners = np.asarray(corners_px, dtype=float).reshape(4, 2)
    x = int(round(corners[:, 0].max())) + 3 * thickness
    y = int(round(corners[:, 1].min())) + int(12 * font_scale)
    cv2.putText(canvas, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, font_scale, (0, 0, 0),
                thickness + 2, cv2.LINE_AA)
    cv2.putText(canvas, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, font_scale, colour, thickness,
                cv2.LINE_AA)
