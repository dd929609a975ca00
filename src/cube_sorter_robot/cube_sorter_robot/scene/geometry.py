"""Scene geometry: marker poses of boxes and cubes, footprints on the table plane and their
overlap and workspace tests. No ROS.

Everything in base_link, metres and radians. A footprint is a rotated rectangle on the
table plane (z = 0); two footprints overlap when their interiors overlap by more than
``GEOMETRY_TOLERANCE_M`` (touching is allowed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..transforms import rot_z
from .model import (BASE_KEEPOUT_RADIUS_M, BOX_TAB_THICKNESS_M, GEOMETRY_TOLERANCE_M,
                    SECTOR_HALF_ANGLE_DEG, SECTOR_RADIUS_M, TABLE_X_RANGE_M, TABLE_Y_RANGE_M,
                    BoxSpec, CubeSpec, Scene)

# ==========================================================================================
# Poses
# ==========================================================================================


def box_marker_pose(scene: Scene, box: BoxSpec) -> tuple[np.ndarray, np.ndarray]:
    """Where ``box``'s marker is: centre of the marker on top of its tab, in base_link.

    Returns:
        ``(position, rotation)``: position shape (3,) in metres; rotation shape (3, 3) whose
        columns are the marker's x, y, z axes (OpenCV marker frame) in base_link: box local
        x, box local y, +z.
    """
    rotation = rot_z(box.yaw_rad)
    offset = scene.box_outer_size_m[0] / 2.0 + scene.box_tab_size_m / 2.0
    position = (np.array([box.x_m, box.y_m, BOX_TAB_THICKNESS_M])
                + rotation @ np.array([-offset, 0.0, 0.0]))
    return position, rotation


def box_from_marker_pose(scene: Scene, marker_position_m, marker_rotation) -> tuple[float, float, float]:
    """Inverse of :func:`box_marker_pose`: ``(x, y, yaw)`` of the box floor centre from its marker.

    ``marker_rotation`` (3x3, columns = marker axes in base_link) may be tilted by estimation
    noise; the yaw is taken from the marker's x axis projected on the table.
    """
    R = np.asarray(marker_rotation, dtype=float)
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    offset = scene.box_outer_size_m[0] / 2.0 + scene.box_tab_size_m / 2.0
    p = np.asarray(marker_position_m, dtype=float)
    centre = p[:2] + rot_z(yaw)[:2, :2] @ np.array([offset, 0.0])
    return float(centre[0]), float(centre[1]), yaw


def cube_top_marker_pose(scene: Scene, cube: CubeSpec) -> tuple[np.ndarray, np.ndarray]:
    """Pose of the marker on ``cube``'s top face, in base_link.

    Returns:
        ``(position, rotation)``: the centre of the top face, shape (3,), metres; rotation
        shape (3, 3) with columns the marker's x, y, z axes: cube local x, local y, +z.
    """
    position = np.array([cube.x_m, cube.y_m, (cube.layer + 1) * scene.cube_size_m])
    return position, rot_z(cube.yaw_rad)


# ==========================================================================================
# Footprint geometry (2-D, table plane)
# ==========================================================================================


@dataclass(frozen=True)
class Footprint:
    """A rotated rectangle on the table plane (base_link): centre ``cx, cy`` (m), half
    extents ``hx, hy`` along its local x and y (m), ``yaw`` (rad) of its local x axis."""

    cx: float
    cy: float
    hx: float
    hy: float
    yaw: float

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit vectors of the local x and y axes, each shape (2,)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([c, s]), np.array([-s, c])

    def corners(self) -> np.ndarray:
        """The four corners, shape (4, 2), metres, counter-clockwise from (+hx, +hy)."""
        ax, ay = self.axes()
        centre = np.array([self.cx, self.cy])
        return np.array([centre + sx * self.hx * ax + sy * self.hy * ay
                         for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))])

    def grown(self, margin_m: float) -> "Footprint":
        """The same rectangle with ``margin_m`` added on every side."""
        return Footprint(self.cx, self.cy, self.hx + margin_m, self.hy + margin_m, self.yaw)

    def bounding_radius(self) -> float:
        """Radius of the circle about the centre through the corners, metres."""
        return math.hypot(self.hx, self.hy)


def _rects_overlap(a: Footprint, b: Footprint, tolerance_m: float = GEOMETRY_TOLERANCE_M) -> bool:
    """Separating-axis test: True if the rectangles' interiors overlap by more than the
    tolerance along every one of the four edge normals (touching is not an overlap)."""
    if math.hypot(a.cx - b.cx, a.cy - b.cy) >= a.bounding_radius() + b.bounding_radius():
        return False
    corners_a, corners_b = a.corners(), b.corners()
    for axis in (*a.axes(), *b.axes()):
        proj_a, proj_b = corners_a @ axis, corners_b @ axis
        depth = min(proj_a.max(), proj_b.max()) - max(proj_a.min(), proj_b.min())
        if depth <= tolerance_m:
            return False
    return True


def _point_inside(rect: Footprint, x: float, y: float, margin_m: float) -> bool:
    """True if (x, y) lies at least ``margin_m`` inside ``rect``."""
    ax, ay = rect.axes()
    delta = np.array([x - rect.cx, y - rect.cy])
    return (abs(float(delta @ ax)) <= rect.hx - margin_m
            and abs(float(delta @ ay)) <= rect.hy - margin_m)


def _distance_origin_to_rect(rect: Footprint) -> float:
    """Distance in the table plane from the base axis (origin) to the rectangle, metres."""
    if _point_inside(rect, 0.0, 0.0, 0.0):
        return 0.0
    corners = rect.corners()
    best = math.inf
    for i in range(4):
        p, q = corners[i], corners[(i + 1) % 4]
        edge = q - p
        t = min(max(float(-p @ edge) / float(edge @ edge), 0.0), 1.0)
        best = min(best, float(np.linalg.norm(p + t * edge)))
    return best


def _region_problem(rect: Footprint) -> str | None:
    """Why a footprint is not on the table / in the sector / clear of the base, or None.

    The sector (radius and azimuth) is convex, so a rectangle lies inside it exactly when
    its four corners do.
    """
    corners = rect.corners()
    tol = GEOMETRY_TOLERANCE_M
    for cx, cy in corners:
        if not (TABLE_X_RANGE_M[0] - tol <= cx <= TABLE_X_RANGE_M[1] + tol
                and TABLE_Y_RANGE_M[0] - tol <= cy <= TABLE_Y_RANGE_M[1] + tol):
            return (f"its corner ({cx:.3f}, {cy:.3f}) m is off the table (x {TABLE_X_RANGE_M[0]}"
                    f"..{TABLE_X_RANGE_M[1]} m, y {TABLE_Y_RANGE_M[0]}..{TABLE_Y_RANGE_M[1]} m)")
    for cx, cy in corners:
        radius = math.hypot(cx, cy)
        azimuth = math.degrees(math.atan2(cy, cx))
        if radius > SECTOR_RADIUS_M + tol or abs(azimuth) > SECTOR_HALF_ANGLE_DEG + 1e-7:
            return (f"its corner ({cx:.3f}, {cy:.3f}) m (radius {radius:.3f} m, azimuth "
                    f"{azimuth:.1f} deg) is outside the workspace sector (radius "
                    f"{SECTOR_RADIUS_M:.2f} m, azimuth -{SECTOR_HALF_ANGLE_DEG:.0f}.."
                    f"+{SECTOR_HALF_ANGLE_DEG:.0f} deg); move it towards the front of the robot")
    clearance = _distance_origin_to_rect(rect)
    if clearance < BASE_KEEPOUT_RADIUS_M - tol:
        return (f"it comes within {clearance:.3f} m of the base axis, inside the robot's base "
                f"(keep {BASE_KEEPOUT_RADIUS_M:.2f} m clear); move it away from the robot")
    return None


def cube_footprint(scene: Scene, cube: CubeSpec) -> Footprint:
    """Footprint of ``cube`` on the table plane: a square of side ``cube_size_m``."""
    half = scene.cube_size_m / 2.0
    return Footprint(cube.x_m, cube.y_m, half, half, cube.yaw_rad)


def box_footprints(scene: Scene, box: BoxSpec) -> tuple[Footprint, Footprint]:
    """Footprints of ``box``: its walls (the outer rectangle, ``box_outer_size_m``) and its
    marker tab (a ``box_tab_size_m`` square against the outer face of the local -x wall)."""
    outer_x, outer_y = scene.box_outer_size_m
    walls = Footprint(box.x_m, box.y_m, outer_x / 2.0, outer_y / 2.0, box.yaw_rad)
    ax, _ = walls.axes()
    offset = outer_x / 2.0 + scene.box_tab_size_m / 2.0
    half_tab = scene.box_tab_size_m / 2.0
    tab = Footprint(box.x_m - offset * ax[0], box.y_m - offset * ax[1], half_tab, half_tab, box.yaw_rad)
    return walls, tab
