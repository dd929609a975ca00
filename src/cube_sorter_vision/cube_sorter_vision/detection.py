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

The work beyond ``detectMarkers`` is done for every marker of a frame at once where it can be
(``_FrameMeasures``): one ``cv2.remap`` for all edge profiles, one ``cv2.undistortPoints``, the
square fits and the choice among the IPPE solutions as array operations, one
``cv2.projectPoints`` for all reprojection errors; only ``solvePnPGeneric`` runs marker by
marker, and the decisions of steps 2-5 are made marker by marker on Python numbers. On the
rendered 1920x1200 frames of ``scripts/bench_vision.py`` (~15 markers) that is ~1.8 ms of CPU
per frame (3.9 ms marker by marker).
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
                             marker_corners_m, side_lengths_px, unit_depth_points_many)

KIND_CUBE = "cube"
KIND_BOX = "box"
FACE_TOP = "top"
FACE_SIDE = "side"

#: UNIT_SQUARE on the marker plane z = 0, shape (4, 3); a zero rotation (or translation) vector
_UNIT_SQUARE_3D = np.column_stack([UNIT_SQUARE, np.zeros(4)])
_ZERO_3 = np.zeros(3)
_UNIT_SQUARE_3D.setflags(write=False)
_ZERO_3.setflags(write=False)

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
    points = np.asarray(points, dtype=float)
    model = np.asarray(model, dtype=float)
    n = points.shape[1]
    p_mean, m_mean = points.sum(axis=1) / n, model.sum(axis=0) / n   # (np.mean's values)
    p = points - p_mean[:, None, :]
    mx, my = model[:, 0] - m_mean[0], model[:, 1] - m_mean[1]
    px, py = p[..., 0], p[..., 1]
    dot = px @ mx + py @ my
    cross = py @ mx - px @ my
    theta = np.arctan2(cross, dot)
    scale = np.hypot(dot, cross) / float(mx @ mx + my @ my)
    c, s = np.cos(theta), np.sin(theta)
    offset = p_mean - scale[:, None] * np.stack([c * m_mean[0] - s * m_mean[1],
                                                 s * m_mean[0] + c * m_mean[1]], axis=1)
    # residuals: points - (offset + scale * R(theta) @ model)
    sc, ss = (scale * c)[:, None], (scale * s)[:, None]
    rx = points[..., 0] - offset[:, 0:1] - (sc * model[:, 0] - ss * model[:, 1])
    ry = points[..., 1] - offset[:, 1:2] - (ss * model[:, 0] + sc * model[:, 1])
    rms = np.sqrt(np.sum(rx * rx + ry * ry, axis=1) / n)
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
    if len(rvecs) == 0:
        raise ValueError("choose_plane_solution: no PnP solution given")
    rvecs = np.array([np.asarray(r, dtype=float).reshape(3) for r in rvecs])[None]
    index, side, deviation = choose_plane_solutions(R_base_camera, rvecs)
    return int(index[0]), FACE_SIDE if side[0] else FACE_TOP, float(deviation[0])


def choose_plane_solutions(R_base_camera: np.ndarray, rvecs: np.ndarray,
                           valid: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``choose_plane_solution`` of many markers at once.

    Args:
        R_base_camera: shape (3, 3).
        rvecs: shape (N, S, 3), each marker's S solutions (marker in camera).
        valid: shape (N, S), which solutions exist (default all); a marker needs at least one.

    Returns:
        ``(index (N,), side (N,) bool, deviation_deg (N,))``: the chosen solution, whether it
        is a side face (else a top face), and how far from the ideal. The first of equally
        good candidates (solution by solution, top before side) wins, as in
        ``choose_plane_solution``.
    """
    # the marker normal's base z: the bottom row g of R_base_camera times the third column of
    # each rotation; by Rodrigues' formula (r = theta k) that column is
    # cos(theta) e_z + (1 - cos(theta)) k_z k + sin(theta) k x e_z
    r = np.asarray(rvecs, dtype=float)
    g = np.asarray(R_base_camera, dtype=float)[2]
    theta = np.sqrt(np.sum(r * r, axis=-1))
    c = np.cos(theta)
    with np.errstate(divide="ignore", invalid="ignore"):
        normal_z = (c * g[2] + (1.0 - c) * (r[..., 2] * (r @ g)) / (theta * theta)
                    + np.sin(theta) * (r[..., 1] * g[0] - r[..., 0] * g[1]) / theta)
    normal_z = np.where(theta < np.finfo(float).eps, g[2], normal_z)   # the identity
    tilt = np.degrees(np.arccos(np.clip(normal_z, -1.0, 1.0)))                    # (N, S)
    if valid is not None:
        tilt = np.where(valid, tilt, np.inf)
    side = np.abs(90.0 - tilt)
    # candidates solution by solution, top before side; the first of equal ones wins
    flat = np.stack([tilt, side], axis=-1).reshape(tilt.shape[0], -1)
    best = np.argmin(flat, axis=1)
    return best // 2, best % 2 == 1, flat[np.arange(flat.shape[0]), best]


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
        self._camera_xyz = tuple(float(v) for v in self.camera_position_m)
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
        if ids is None or len(ids) == 0:
            return FrameResult([], [], detect_time, time.perf_counter() - start)
        corners_all = np.asarray(corners_list, dtype=float).reshape(-1, 4, 2)
        if self.refine_edges:   # every marker's edges at once (refine_corners_by_edges each)
            corners_all, _ = refine_many_corners_by_edges(gray, corners_all,
                                                          self._search_px_many(corners_all))
        frame = _FrameMeasures(self, ids.ravel().tolist(), corners_all)
        rejected: list[Rejection] = []
        boxes: list[dict] = []
        for k, marker_id in enumerate(frame.ids):
            if marker_id in self.box_marker_ids:
                result = self._box(frame, k)
                (rejected if isinstance(result, Rejection) else boxes).append(result)
        floors = self._box_floors(boxes)
        cubes: list[dict] = []
        sides: list[dict] = []
        for k, marker_id in enumerate(frame.ids):
            if marker_id in self.box_marker_ids:
                continue
            if self.cube_marker_ids is not None and marker_id not in self.cube_marker_ids:
                rejected.append(Rejection(marker_id, frame.corners[k], f"unknown id {marker_id}: "
                                          f"neither a box id {sorted(self.box_marker_ids)} nor a "
                                          f"cube id {sorted(self.cube_marker_ids)}"))
                continue
            result = self._cube(frame, k, floors)
            if isinstance(result, Rejection):
                rejected.append(result)
            else:
                (sides if result["face"] == FACE_SIDE else cubes).append(result)
        sides = self._merge_side_views(cubes, sides)
        detections = self._detections(boxes + cubes + sides)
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
        mean_side = np.sum(sides, axis=1) / 4.0                   # (np.mean's values)
        return np.minimum(np.maximum(0.8 * mean_side / self._cells, 1.0), 3.0)

    def _project(self, points_base: np.ndarray) -> np.ndarray:
        in_camera = points_base @ self.T_camera_base[:3, :3].T + self.T_camera_base[:3, 3]
        uv, _ = cv2.projectPoints(in_camera.reshape(-1, 1, 3), _ZERO_3, _ZERO_3, self.K, self.D)
        return uv.reshape(-1, 2)

    def _flat_fit(self, frame: "_FrameMeasures", k: int):
        """Square fit of marker ``k``'s corners, horizontal, on the unit-depth plane (the
        four-corner fit ``frame`` made for every marker at once; the three-corner fits here).

        Returns:
            ``(fit, used, rms_px)``: ``fit`` = (offset (x, y), sigma [1/m], yaw [rad]) or None
            when no set of corners forms a square; ``used`` the indices of the corners it
            rests on; ``rms_px`` the fit's RMS residual, in pixels (unit-depth lengths times
            the focal length: exact for a camera looking straight down, within ~20 % for rays
            up to 25 deg off the vertical, which is all a threshold needs).
        """
        if not frame.down[k]:   # a ray above the horizon
            return None, (), math.inf
        sigma, rms_px = frame.sigma[k], frame.rms_px[k]
        if rms_px <= self.max_square_error_px and sigma > 0:
            return (frame.offset[k], sigma, frame.yaw[k]), (0, 1, 2, 3), rms_px
        q = frame.unit_depth[k]
        best = None
        for drop in range(4):
            keep = [i for i in range(4) if i != drop]
            sub_offset, sub_sigma, sub_yaw, sub_rms = fit_square(q[keep], UNIT_SQUARE[keep])
            if best is None or sub_rms * self.focal_px < best[2]:
                best = (((float(sub_offset[0]), float(sub_offset[1])), sub_sigma, sub_yaw),
                        tuple(keep), sub_rms * self.focal_px)
        # three corners leave two degrees of freedom to check the fit with: ask for more
        if best is not None and best[2] <= self.max_square_error_px / 2.0 and best[0][1] > 0:
            return best
        return None, (), rms_px

    def _box(self, frame: "_FrameMeasures", k: int) -> dict | Rejection:
        """Marker ``k`` (a box id) as a box tab: its detection's fields (see ``_detections``)
        or why it is refused."""
        marker_id, corners = frame.ids[k], frame.corners[k]
        size = self.box_marker_size_m
        if not frame.found[k]:
            return Rejection(marker_id, corners, "solvePnP found no pose")
        deviation, face = frame.deviation[k], FACE_SIDE if frame.side[k] else FACE_TOP
        if face != FACE_TOP or deviation > self.max_tilt_deg:
            return Rejection(marker_id, corners, f"box id {marker_id} is not lying flat (its "
                             f"normal is {deviation:.0f} deg from a {face} face): a cube carrying "
                             "a box id?")
        fit, used, fit_px = self._flat_fit(frame, k)
        if fit is None:
            return Rejection(marker_id, corners, f"box id {marker_id}: its corners do not form a "
                             f"square (fit error {fit_px:.2f} px): partly hidden, or a ray "
                             "above the horizon?")
        (offset_x, offset_y), sigma, yaw = fit
        camera_x, camera_y, camera_z = self._camera_xyz
        height_from_size = camera_z - size / sigma
        if abs(height_from_size - self.box_marker_height_m) > self.max_box_height_error_m:
            return Rejection(marker_id, corners, f"box id {marker_id}: its size puts it at z = "
                             f"{height_from_size:.3f} m, not on the table: a cube carrying a box "
                             "id, or a wrong box marker size?")
        z = self.box_marker_height_m
        depth = camera_z - z
        x, y = camera_x + depth * offset_x, camera_y + depth * offset_y
        return dict(marker_id=marker_id, kind=KIND_BOX, face=FACE_TOP, position=(x, y, z),
                    yaw=yaw, origin=(x, y, z), layer=-1, corners_px=corners,
                    layer_offset=(height_from_size - z) / self.cube_size_m, corners_used=len(used),
                    pnp_position_m=frame.pnp_position[k], size=size)

    def _box_floors(self, boxes: Sequence[dict]) -> list[tuple[float, float, float, float]]:
        """(centre x, y, cos yaw, sin yaw) of each detected box, when the box geometry is known."""
        if self.box_geometry is None:
            return []
        floors = []
        offset = self.box_geometry.marker_offset_m
        for box in boxes:
            c, s = math.cos(box["yaw"]), math.sin(box["yaw"])
            x, y, _ = box["position"]
            floors.append((x + offset * c, y + offset * s, c, s))
        return floors

    def _floor_height(self, x: float, y: float, floors) -> float:
        """Height a cube at (x, y) stands on: a detected box's floor, or the table (0)."""
        if self.box_geometry is None:
            return 0.0
        half_x, half_y = (s / 2.0 for s in self.box_geometry.inner_size_m)
        for centre_x, centre_y, c, s in floors:
            dx, dy = x - centre_x, y - centre_y
            if abs(c * dx + s * dy) <= half_x and abs(-s * dx + c * dy) <= half_y:
                return self.box_geometry.wall_thickness_m
        return 0.0

    def _cube(self, frame: "_FrameMeasures", k: int, floors) -> dict | Rejection:
        """Marker ``k`` (a cube id) as a top or a side face: its detection's fields (see
        ``_detections``) or why it is refused."""
        marker_id, corners = frame.ids[k], frame.corners[k]
        size = self.cube_marker_size_m
        if not frame.found[k]:
            return Rejection(marker_id, corners, "solvePnP found no pose")
        deviation, face = frame.deviation[k], FACE_SIDE if frame.side[k] else FACE_TOP
        pnp_position = frame.pnp_position[k]
        if deviation > self.max_tilt_deg:
            return Rejection(marker_id, corners, f"cube id {marker_id}: its face is tilted "
                             f"{deviation:.0f} deg from a resting cube's {face} face", pnp_position)
        if face == FACE_SIDE:
            return self._side(frame, k)
        fit, used, fit_px = self._flat_fit(frame, k)
        if fit is None:
            return Rejection(marker_id, corners, f"cube id {marker_id}: its corners do not form "
                             f"a square (fit error {fit_px:.2f} px): partly hidden by a "
                             "neighbour, or a ray above the horizon?")
        (offset_x, offset_y), sigma, yaw = fit
        camera_x, camera_y, camera_z = self._camera_xyz
        height_from_size = camera_z - size / sigma
        # where the cube would stand with its top at the size's height: inside a box or not
        depth = camera_z - height_from_size
        base = self._floor_height(camera_x + depth * offset_x, camera_y + depth * offset_y,
                                  floors)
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
        depth = camera_z - top_z
        x, y = camera_x + depth * offset_x, camera_y + depth * offset_y
        return dict(marker_id=marker_id, kind=KIND_CUBE, face=FACE_TOP,
                    position=(x, y, top_z - self.cube_size_m / 2.0), yaw=yaw,
                    origin=(x, y, top_z), layer=layer, corners_px=corners,
                    layer_offset=layer_float - layer, corners_used=len(used),
                    pnp_position_m=pnp_position, size=size)

    def _side(self, frame: "_FrameMeasures", k: int) -> dict | Rejection:
        """A side face from PnP: the normal made horizontal, the layer from the centre's z.

        Refused when seen too obliquely (its narrowest side shorter than
        ``min_side_face_px``: PnP is then meaningless) or when its cube would not stand on
        the table or a whole layer."""
        marker_id, corners = frame.ids[k], frame.corners[k]
        narrowest = frame.narrowest_px[k]
        if narrowest < self.min_side_face_px:
            return Rejection(marker_id, corners, f"cube id {marker_id}: side face seen too "
                             f"obliquely ({narrowest:.1f} px wide) for a pose")
        R_camera_marker, _ = cv2.Rodrigues(frame.rvec[k].reshape(3, 1))
        R = self.R_base_camera @ R_camera_marker
        (r00, _, r02), (r10, _, r12), (r20, _, _) = R.tolist()
        pnp_position = frame.pnp_position[k]
        # the normal made horizontal
        length = math.hypot(r02, r12)
        nx, ny = r02 / length, r12 / length
        px, py, pz = pnp_position.tolist()
        half = self.cube_size_m / 2.0
        centre = (px - nx * half, py - ny * half, pz)
        layer_float = pz / self.cube_size_m - 0.5
        layer = int(round(layer_float))
        if not 0 <= layer < self.max_layers or abs(layer_float - layer) > 0.5 * 0.9:
            return Rejection(marker_id, corners, f"cube id {marker_id}: side face whose cube "
                             f"centre would be at z = {pz:.3f} m, on no layer")
        # the marker's x axis: PnP's, made perpendicular to the horizontal normal; y = z x x
        along = r00 * nx + r10 * ny
        ax, ay, az = r00 - along * nx, r10 - along * ny, r20
        length = math.sqrt(ax * ax + ay * ay + az * az)
        ax, ay, az = ax / length, ay / length, az / length
        rotation = ((ax, ny * az, nx), (ay, -nx * az, ny), (az, nx * ay - ny * ax, 0.0))
        return dict(marker_id=marker_id, kind=KIND_CUBE, face=FACE_SIDE, position=centre,
                    yaw=math.atan2(ny, nx), rotation=rotation, origin=pnp_position, layer=layer,
                    corners_px=corners, layer_offset=0.0, corners_used=4,
                    pnp_position_m=pnp_position, size=self.cube_marker_size_m)

    def _merge_side_views(self, tops: list[dict], sides: list[dict]) -> list[dict]:
        """Side faces of a cube already seen from the top confirm it (its ``side_views``)
        instead of repeating it; returns the other side faces."""
        remaining = []
        for side in sides:
            side_x, side_y = side["position"][0], side["position"][1]
            for top in tops:
                if (top["marker_id"] == side["marker_id"] and top["layer"] == side["layer"]
                        and math.hypot(top["position"][0] - side_x, top["position"][1] - side_y)
                        < self.cube_size_m):
                    top["side_views"] = top.get("side_views", 0) + 1
                    break
            else:
                remaining.append(side)
        return remaining

    def _detections(self, found: list[dict]) -> list[Detection]:
        """The detections of ``found`` (fields from ``_box``, ``_cube``, ``_side``): their
        poses as 4x4 matrices (a yaw about base z, or a side face's ``rotation``) and the
        reprojection errors of all of them, in one go."""
        count = len(found)
        if not count:
            return []
        rows = []
        for f in found:
            x, y, z = f["origin"]
            rotation = f.get("rotation")
            if rotation is None:   # rot_z(yaw)
                c, s = math.cos(f["yaw"]), math.sin(f["yaw"])
                rows.append((c, -s, 0.0, x, s, c, 0.0, y, 0.0, 0.0, 1.0, z, 0.0, 0.0, 0.0, 1.0))
            else:
                (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation
                rows.append((r00, r01, r02, x, r10, r11, r12, y, r20, r21, r22, z,
                             0.0, 0.0, 0.0, 1.0))
        T = np.array(rows).reshape(count, 4, 4)
        sizes = np.array([f["size"] for f in found])
        corners = np.array([f["corners_px"] for f in found])
        errors = self._reprojection_errors(T, sizes, corners).tolist()
        positions = np.array([f["position"] for f in found], dtype=float)
        return [Detection(marker_id=f["marker_id"], kind=f["kind"], face=f["face"],
                          position_m=position, yaw_rad=wrap_angle_incl_pi(f["yaw"]),
                          T_base_marker=T_k, layer=f["layer"], corners_px=f["corners_px"],
                          reprojection_error_px=error, layer_offset=f["layer_offset"],
                          corners_used=f["corners_used"], side_views=f.get("side_views", 0),
                          pnp_position_m=f["pnp_position_m"])
                for f, T_k, position, error in zip(found, T, positions, errors)]

    def _reprojection_errors(self, T_base_marker: np.ndarray, sizes_m: np.ndarray,
                             corners: np.ndarray) -> np.ndarray:
        """RMS distance [px] between each marker's corners (shape (N, 4, 2)) and those of its
        pose (T_base_marker (N, 4, 4), marker sides ``sizes_m`` (N,)) projected, shape (N,)."""
        model = _UNIT_SQUARE_3D[None] * sizes_m[:, None, None]
        points = (np.matmul(model, T_base_marker[:, :3, :3].transpose(0, 2, 1))
                  + T_base_marker[:, None, :3, 3])
        projected = self._project(points.reshape(-1, 3)).reshape(-1, 4, 2)
        return np.sqrt(np.sum((projected - corners) ** 2, axis=(1, 2)) / 4.0)

    def camera_pose_of(self, T_base_marker: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(rvec, tvec)`` of a marker pose given in base_link, in the camera frame (for
        ``cv2.drawFrameAxes``)."""
        T = self.T_camera_base @ np.asarray(T_base_marker, dtype=float)
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        return rvec.reshape(3), T[:3, 3].copy()


class _FrameMeasures:
    """What :meth:`MarkerDetector.detect_frame` measures of every marker of a frame at once,
    before deciding marker by marker: per marker ``k`` (lists of Python numbers, or rows of
    arrays) its id and corners; the unit-depth points (``unit_depth_points``) and their
    square fit (``fit_square``: offset, sigma, yaw, RMS in pixels; ``down`` False when a ray
    does not point down); the IPPE solution ``choose_plane_solution`` keeps (``found``,
    ``side``, ``deviation`` [deg], its rotation vector ``rvec`` and marker centre
    ``pnp_position`` in base_link); its narrowest side [px]."""

    def __init__(self, detector: "MarkerDetector", ids: list[int], corners: np.ndarray):
        count = len(ids)
        self.ids = [int(i) for i in ids]
        self.corners = corners
        sides = corners[:, [1, 2, 3, 0]] - corners
        self.narrowest_px = np.sqrt(np.sum(sides * sides, axis=2)).min(axis=1).tolist()
        # where every corner's ray meets the plane one metre below the camera, and the square
        # fit of the four corners there
        self.unit_depth, down = unit_depth_points_many(corners, detector.K, detector.D,
                                                       detector.R_base_camera)
        if down.all():
            offset, sigma, yaw, rms = fit_squares(self.unit_depth, UNIT_SQUARE)
        else:
            offset, sigma, yaw, rms = (np.full((count, 2), np.nan), np.full(count, np.nan),
                                       np.full(count, np.nan), np.full(count, np.nan))
            if down.any():
                offset[down], sigma[down], yaw[down], rms[down] = fit_squares(
                    self.unit_depth[down], UNIT_SQUARE)
        self.down = down.tolist()
        self.offset = [tuple(row) for row in offset.tolist()]
        self.sigma, self.yaw = sigma.tolist(), yaw.tolist()
        self.rms_px = (rms * detector.focal_px).tolist()
        # both IPPE solutions of every marker, and the one a resting cube can show
        rvecs, tvecs = np.zeros((count, 2, 3)), np.zeros((count, 2, 3))
        valid = np.zeros((count, 2), dtype=bool)
        models = {size: marker_corners_m(size) for size in
                  (detector.cube_marker_size_m, detector.box_marker_size_m)}
        box_ids, K, D = detector.box_marker_ids, detector.K, detector.D
        for k, marker_id in enumerate(self.ids):
            model = models[detector.box_marker_size_m if marker_id in box_ids
                           else detector.cube_marker_size_m]
            n, rv, tv, _ = cv2.solvePnPGeneric(model, corners[k].reshape(4, 1, 2), K, D,
                                               flags=cv2.SOLVEPNP_IPPE_SQUARE)
            for j in range(min(int(n), 2)):
                rvecs[k, j], tvecs[k, j] = rv[j][:, 0], tv[j][:, 0]
                valid[k, j] = True
        found = valid.any(axis=1)
        valid[~found] = True     # (any solution: the marker is refused)
        index, side, deviation = choose_plane_solutions(detector.R_base_camera, rvecs, valid)
        rows = np.arange(count)
        self.found, self.side, self.deviation = found.tolist(), side.tolist(), deviation.tolist()
        self.rvec = rvecs[rows, index]
        self.pnp_position = (tvecs[rows, index] @ detector.R_base_camera.T
                             + detector.camera_position_m)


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
