"""Whether the cage camera sees a box's marker: inside the image, not too oblique, and not
hidden by box walls or cubes (segments from the camera against vertical prisms). No ROS.

Everything in base_link, metres and radians; image margins in pixels.
"""

from __future__ import annotations

import math
from typing import Final, Iterable

import numpy as np

from .geometry import Footprint, box_footprints, box_marker_pose, cube_footprint
from .model import BoxSpec, CubeSpec, Scene

_IMAGE_MARGIN_PX: Final[float] = 4.0
_MAX_MARKER_VIEW_ANGLE_DEG: Final[float] = 70.0


def _segment_hits_prism(p0: np.ndarray, p1: np.ndarray, rect: Footprint, z_min: float,
                        z_max: float) -> bool:
    """True if the segment p0-p1 (base_link, m) passes through the vertical prism with
    footprint ``rect`` between heights ``z_min`` and ``z_max`` (slab test)."""
    ax, ay = rect.axes()
    centre = np.array([rect.cx, rect.cy, (z_min + z_max) / 2.0])
    axes = (np.array([ax[0], ax[1], 0.0]), np.array([ay[0], ay[1], 0.0]),
            np.array([0.0, 0.0, 1.0]))
    halves = (rect.hx, rect.hy, (z_max - z_min) / 2.0)
    start, direction = p0 - centre, p1 - p0
    t_low, t_high = 0.0, 1.0
    for axis, half in zip(axes, halves):
        origin, rate = float(start @ axis), float(direction @ axis)
        if abs(rate) < 1e-15:
            if abs(origin) >= half:
                return False
            continue
        t_a, t_b = (-half - origin) / rate, (half - origin) / rate
        t_low, t_high = max(t_low, min(t_a, t_b)), min(t_high, max(t_a, t_b))
        if t_low >= t_high:
            return False
    return True


def _box_marker_corners(scene: Scene, box: BoxSpec) -> np.ndarray:
    position, rotation = box_marker_pose(scene, box)
    half = scene.box_marker_size_m / 2.0
    return np.array([position + rotation @ np.array([sx * half, sy * half, 0.0])
                     for sx, sy in ((-1, 1), (1, 1), (1, -1), (-1, -1))])


def _box_marker_visibility_problem(scene: Scene, box: BoxSpec, boxes: Iterable[BoxSpec],
                                   cubes: Iterable[tuple[int, CubeSpec]]) -> str | None:
    """Why the camera cannot see ``box``'s marker given these boxes and (index, cube)s."""
    camera = scene.camera
    position, rotation = box_marker_pose(scene, box)
    corners = _box_marker_corners(scene, box)
    if not camera.sees(corners, _IMAGE_MARGIN_PX).all():
        return ("its marker is outside the camera's image; move the box into the camera's "
                "view")
    to_camera = np.asarray(camera.position_m, dtype=float) - position
    cos_angle = float(rotation[:, 2] @ to_camera) / float(np.linalg.norm(to_camera))
    if cos_angle < math.cos(math.radians(_MAX_MARKER_VIEW_ANGLE_DEG)):
        return (f"its marker is seen at more than {_MAX_MARKER_VIEW_ANGLE_DEG:.0f} deg from "
                "its normal; move the box closer to the camera")
    camera_point = np.asarray(camera.position_m, dtype=float)
    samples = np.vstack([corners, position[None, :]])
    for other in boxes:
        walls, _ = box_footprints(scene, other)
        for point in samples:
            if _segment_hits_prism(camera_point, point, walls, 0.0, scene.box_wall_height_m):
                whose = "its own walls" if other == box else f"box id {other.marker_id}"
                return (f"its marker is hidden from the camera by {whose}; turn the box so its "
                        "marker tab (local -x side) faces the camera, or move it")
    for index, cube in cubes:
        footprint = cube_footprint(scene, cube)
        z_low = cube.layer * scene.cube_size_m
        for point in samples:
            if _segment_hits_prism(camera_point, point, footprint, z_low,
                                   z_low + scene.cube_size_m):
                return (f"its marker is hidden from the camera by cubes[{index}] "
                        f"({cube.name}); move that cube or the box")
    return None
