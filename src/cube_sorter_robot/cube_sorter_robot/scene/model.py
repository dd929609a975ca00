"""The scene's data: the workspace constants, SceneError, CubeSpec, BoxSpec, CameraSpec, Scene
and the defaults for optional keys. No ROS.

Everything is in ``base_link``, metres, radians, kilograms (the package docstring has the
frames, the cube and box conventions and the box marker placement).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from ..transforms import make_T

# --- the workspace (shared/spec.md, "The workspace region") ---------------------------------
TABLE_X_RANGE_M: Final[tuple[float, float]] = (-0.20, 0.90)
"""Extent of the table top along base x, metres. The base axis stands at x = y = 0."""
TABLE_Y_RANGE_M: Final[tuple[float, float]] = (-0.80, 0.80)
"""Extent of the table top along base y, metres."""
SECTOR_RADIUS_M: Final[float] = 0.80
"""Workspace sector: every footprint lies within this distance of the base axis."""
SECTOR_HALF_ANGLE_DEG: Final[float] = 60.0
"""Workspace sector: every footprint lies within this azimuth of +x, either side."""
BASE_KEEPOUT_RADIUS_M: Final[float] = 0.15
"""Nothing may lie closer than this to the base axis: the arm's base column stands there."""
GEOMETRY_TOLERANCE_M: Final[float] = 1e-6
"""Overlaps and boundary violations smaller than this are ignored (touching is allowed)."""
SUPPORT_MARGIN_M: Final[float] = 0.001
"""A stacked cube's centre must lie at least this far inside a supporting footprint."""

NOMINAL_REACH_M: Final[tuple[float, float]] = (0.33, 0.62)
"""Radii at which the arm reaches the table with the tool down (spec.md); for summaries only."""
NOMINAL_TALL_REACH_M: Final[float] = 0.50
"""Radius out to which towers of 10 layers are reachable (spec.md); for summaries only."""
TALL_LAYER: Final[int] = 6
"""Cubes in this layer and above count as "tall" for the nominal-reach summary and generator."""

# --- box marker tab ----------------------------------------------------------------------
BOX_TAB_THICKNESS_M: Final[float] = 0.002
"""Thickness of the flat tab that carries a box's marker; the marker lies on its top."""
BOX_TAB_BORDER_RATIO: Final[float] = 0.2
"""White border of the tab on each side of the marker, as a fraction of the marker size."""

# --- defaults for optional keys ----------------------------------------------------------
REFERENCE_CUBE_SIZE_M: Final[float] = 0.04
REFERENCE_CUBE_MASS_KG: Final[float] = 0.05
"""A cube weighs 50 g at 40 mm; without ``cube.mass`` the mass scales with size**3."""
DEFAULT_BOX_WALL_THICKNESS_M: Final[float] = 0.005


class SceneError(ValueError):
    """A scene file or scene that cannot be used; the message names the entry and the fix."""


@dataclass(frozen=True)
class CubeSpec:
    """One cube. ``x_m, y_m`` (base_link): footprint centre; ``yaw_rad`` about +z;
    ``layer``: its bottom face at ``layer * cube_size_m``; ``name`` unique, like ``cube_00``.
    (A scene file names them ``x``, ``y``, ``yaw``.)"""

    name: str
    marker_id: int
    x_m: float
    y_m: float
    yaw_rad: float
    layer: int


@dataclass(frozen=True)
class BoxSpec:
    """One box. ``x_m, y_m`` (base_link): centre of the box floor, on the table; ``yaw_rad``
    about +z. Its marker lies on a tab outside its local -x wall (package docstring). (A scene
    file names them ``x``, ``y``, ``yaw``.)"""

    marker_id: int
    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True)
class CameraSpec:
    """The camera fixed on the cage (ground truth). ``position_m`` and ``look_at_m`` in
    base_link; ``width_px``, ``height_px`` the image size; ``fovy_deg`` the vertical field of
    view. (A scene file names them ``position``, ``look_at``, ``width``, ``height``.)"""

    position_m: tuple[float, float, float]
    look_at_m: tuple[float, float, float]
    width_px: int
    height_px: int
    fovy_deg: float

    def R_base_optical(self) -> np.ndarray:
        """Rotation of camera_optical_frame (z forward, x right, y down) in base_link.

        Returns:
            array, shape (3, 3): columns are the optical x, y, z axes in base_link. Image
            "up" (-y) is world +z projected onto the image plane; when the camera looks
            (almost) straight down or up, it is base +x instead. A MuJoCo camera (looking
            along its -z with y up) in this pose has ``xyaxes`` = column 0 and minus column 1.
        """
        position = np.asarray(self.position_m, dtype=float)
        forward = np.asarray(self.look_at_m, dtype=float) - position
        norm = float(np.linalg.norm(forward))
        if not norm > 0.0:
            raise SceneError("camera: look_at equals position; the camera needs a direction")
        z_axis = forward / norm
        up_hint = np.array([0.0, 0.0, 1.0])
        if abs(float(z_axis @ up_hint)) > 1.0 - 1e-9:
            up_hint = np.array([1.0, 0.0, 0.0])
        up = up_hint - (up_hint @ z_axis) * z_axis
        y_axis = -up / np.linalg.norm(up)
        x_axis = np.cross(y_axis, z_axis)
        return np.column_stack([x_axis, y_axis, z_axis])

    def T_base_optical(self) -> np.ndarray:
        """Pose of camera_optical_frame in base_link, array shape (4, 4)."""
        return make_T(self.R_base_optical(), self.position_m)

    def focal_length_px(self) -> float:
        """Focal length in pixels, equal for x and y (square pixels): h / (2 tan(fovy/2))."""
        return 0.5 * self.height_px / math.tan(math.radians(self.fovy_deg) / 2.0)

    def camera_matrix(self) -> np.ndarray:
        """OpenCV camera matrix K, shape (3, 3), of the distortion-free pinhole camera.

        Pixel centres at integer coordinates (OpenCV), so the principal point is the image
        centre ``((width_px - 1) / 2, (height_px - 1) / 2)``.
        """
        focal = self.focal_length_px()
        return np.array([[focal, 0.0, (self.width_px - 1) / 2.0],
                         [0.0, focal, (self.height_px - 1) / 2.0],
                         [0.0, 0.0, 1.0]])

    def project(self, points_base: Any) -> tuple[np.ndarray, np.ndarray]:
        """Project points given in base_link into the image.

        Args:
            points_base: array-like, shape (N, 3) or (3,), metres in base_link.

        Returns:
            ``(uv, depth)``: pixel coordinates, shape (N, 2), and depth along the optical
            axis in metres, shape (N,); points behind the camera have depth <= 0 and
            meaningless uv.
        """
        points = np.atleast_2d(np.asarray(points_base, dtype=float))
        in_camera = (points - np.asarray(self.position_m, dtype=float)) @ self.R_base_optical()
        depth = in_camera[:, 2]
        safe = np.where(np.abs(depth) > 1e-12, depth, 1e-12)
        k = self.camera_matrix()
        uv = np.column_stack([k[0, 0] * in_camera[:, 0] / safe + k[0, 2],
                              k[1, 1] * in_camera[:, 1] / safe + k[1, 2]])
        return uv, depth

    def sees(self, points_base: Any, margin_px: float = 0.0) -> np.ndarray:
        """Whether each point (shape (N, 3), base_link) is in front of the camera and
        projects at least ``margin_px`` inside the image; bool array shape (N,)."""
        uv, depth = self.project(points_base)
        return ((depth > 0.0)
                & (uv[:, 0] >= -0.5 + margin_px) & (uv[:, 0] <= self.width_px - 0.5 - margin_px)
                & (uv[:, 1] >= -0.5 + margin_px) & (uv[:, 1] <= self.height_px - 0.5 - margin_px))


DEFAULT_CAMERA: Final[CameraSpec] = CameraSpec(
    position_m=(0.50, 0.0, 1.35), look_at_m=(0.40, 0.0, 0.0), width_px=1920, height_px=1200,
    fovy_deg=45.0)
"""Default cage camera: 1.35 m above the table, 0.5 m in front of the base axis, looking
down and 4.2 deg back towards the robot (the robot is at the top of the image, base +y to the
image's right). At the table the image covers about x -0.18..0.95 m and y +-0.87..0.93 m, so
it sees the whole workspace sector with some 180 px to spare, and the tops of 10-layer towers
anywhere within reach."""


class BoxSizes:
    """What follows from a box's sizes: a mixin of the dataclasses that describe a cell (Scene,
    cube_sorter_robot.cell.Cell), which have ``box_inner_size_m``, ``box_wall_thickness_m`` and
    ``box_marker_size_m``."""

    @property
    def box_outer_size_m(self) -> tuple[float, float]:
        """Outer footprint of a box including its walls (local x, local y), metres."""
        return (self.box_inner_size_m[0] + 2.0 * self.box_wall_thickness_m,
                self.box_inner_size_m[1] + 2.0 * self.box_wall_thickness_m)

    @property
    def box_tab_size_m(self) -> float:
        """Side of the square tab that carries a box's marker, metres."""
        return self.box_marker_size_m * (1.0 + 2.0 * BOX_TAB_BORDER_RATIO)


@dataclass(frozen=True)
class Scene(BoxSizes):
    """A whole scene, everything in base_link, metres, radians, kilograms.

    ``cube_size_m`` is the cube edge, ``cube_marker_size_m`` the marker's black square on
    each face; ``box_inner_size_m`` the floor inside the walls (local x, local y);
    ``box_marker_size_m`` the marker on the box's tab; ``box_marker_ids`` the ids known in
    advance to mark boxes (never used by cubes); ``dictionary`` a cv2.aruco predefined
    dictionary name such as ``DICT_4X4_50``. A scene file keeps these under ``cube:`` and
    ``box:`` without the prefix and unit (``cube.size``, ``box.inner_size``, ...).
    """

    name: str
    dictionary: str
    cube_size_m: float
    cube_marker_size_m: float
    cube_mass_kg: float
    box_inner_size_m: tuple[float, float]
    box_wall_height_m: float
    box_wall_thickness_m: float
    box_marker_size_m: float
    box_marker_ids: tuple[int, ...]
    boxes: tuple[BoxSpec, ...]
    cubes: tuple[CubeSpec, ...]
    camera: CameraSpec

    def cube_center(self, cube: CubeSpec) -> np.ndarray:
        """Centre of ``cube`` in base_link, metres, shape (3,)."""
        return np.array([cube.x_m, cube.y_m, (cube.layer + 0.5) * self.cube_size_m])

    def cube(self, name: str) -> CubeSpec:
        """The cube called ``name``; KeyError if there is none."""
        for cube in self.cubes:
            if cube.name == name:
                return cube
        raise KeyError(f"scene {self.name!r} has no cube called {name!r}")

    def box(self, marker_id: int) -> BoxSpec:
        """The box with ``marker_id``; KeyError if there is none."""
        for box in self.boxes:
            if box.marker_id == marker_id:
                return box
        raise KeyError(f"scene {self.name!r} has no box with marker id {marker_id}")


def default_cube_mass(cube_size_m: float) -> float:
    """Mass in kg of a cube of edge ``cube_size_m``: 50 g at 40 mm, scaled with size**3."""
    return REFERENCE_CUBE_MASS_KG * (cube_size_m / REFERENCE_CUBE_SIZE_M) ** 3


def default_cube_name(index: int, count: int) -> str:
    """Name of the ``index``-th of ``count`` cubes when the file gives none: ``cube_07``."""
    width = max(2, len(str(max(count - 1, 0))))
    return f"cube_{index:0{width}d}"


def scene_template(name: str = "template") -> Scene:
    """The default dimensions, dictionary, box ids and camera, with no boxes and no cubes."""
    return Scene(name=name, dictionary="DICT_4X4_50", cube_size_m=0.04, cube_marker_size_m=0.03,
                 cube_mass_kg=default_cube_mass(0.04), box_inner_size_m=(0.14, 0.14),
                 box_wall_height_m=0.05, box_wall_thickness_m=DEFAULT_BOX_WALL_THICKNESS_M,
                 box_marker_size_m=0.05, box_marker_ids=(0, 1, 2, 3), boxes=(), cubes=(),
                 camera=DEFAULT_CAMERA)
