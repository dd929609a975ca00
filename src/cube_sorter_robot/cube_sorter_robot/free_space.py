"""Free places on the table (no rclpy): candidate points on a polar grid around the base axis,
less those too close to a cube or a box. The coordinator parks blocked cubes on them and
verify_calibration puts its cube down on them; each orders them its own way."""
from __future__ import annotations

import math
from typing import Iterable

import numpy as np


def polar_grid(radii_m: Iterable[float], azimuths_deg: Iterable[float]) -> np.ndarray:
    """Points (r cos a, r sin a), shape (N, 2) [m], radius by radius, azimuths in the given order
    (x forward, base_link)."""
    azimuths = [math.radians(a) for a in azimuths_deg]
    return np.array([(r * math.cos(a), r * math.sin(a)) for r in radii_m for a in azimuths],
                    dtype=float).reshape(-1, 2)


def clear_points(points_m, cube_xy_m, cube_clearance_m: float, box_xy_m, box_clearance_m: float) -> np.ndarray:
    """The ``points_m`` (shape (N, 2)) at least ``cube_clearance_m`` (xy) from every cube centre
    and ``box_clearance_m`` from every box centre, in their order; the inputs may be empty."""
    points = np.asarray(points_m, dtype=float).reshape(-1, 2)
    keep = np.ones(len(points), dtype=bool)
    for centres, clearance in ((cube_xy_m, cube_clearance_m), (box_xy_m, box_clearance_m)):
        for c in np.asarray(centres, dtype=float).reshape(-1, 2):
            keep &= np.hypot(*(points - c).T) >= clearance
    return points[keep]
