"""What stands on the table and where a carried cube may go (no rclpy).

* ``CellGeometry``: the sizes of the cell (cube, box walls, box marker tab), from the cell file.
* ``SeenBoxes``: where the boxes are, as the photos showed them (never from a file).
* ``photo_obstacles``: the collision obstacles of the motions planned from one photo.
* ``park_spots``: free places on the table to set a cube down for later.
* ``release_height_m``: where the fingers open over a place in a box.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cube_sorter_robot.free_space import clear_points, polar_grid
from cube_sorter_robot.motion import BoxObstacle, Obstacles

#: The carried cube's bottom this far above the box walls when released [m].
RELEASE_ABOVE_WALL_M = 0.005
#: Park spots: on this grid of radii [m] and azimuths [deg], at least PARK_CLEARANCE_M (xy) from
#: every cube seen and PARK_BOX_CLEARANCE_M from every box centre; the nearest PARK_TRIES are planned.
PARK_RADII_M = (0.40, 0.44, 0.48, 0.52)
PARK_AZIMUTHS_DEG = tuple(range(-50, 51, 5))
PARK_CLEARANCE_M = 0.09
PARK_BOX_CLEARANCE_M = 0.16
PARK_TRIES = 8
#: Where none of those is free or none can be planned (a crowded table: stress seed 1031, four
#: boxes and nine stacks left no spot of that grid), the wider grid (also nearer the base and
#: further round; every spot of it in the camera's view in the cell's camera), its own spots
#: only, nearest first, PARK_TRIES of them.
PARK_WIDE_RADII_M = (0.30, 0.35, 0.40, 0.44, 0.48)
PARK_WIDE_AZIMUTHS_DEG = tuple(range(-85, 86, 5))
#: A box's pose from its marker is off by up to this much at its walls (xy) [m]: measured in the
#: simulated runs, at most 0.45 mm and 0.04 deg (0.04 deg moves a corner of a 0.15 m box 0.05 mm).
#: Box obstacles are this much wider on each side (walls thicker inward and outward; floor and
#: height as the cell says) and park spots keep it further from a box. 3 mm was too much: in the
#: benchmark's "touching" scene the end cube of a row 7 mm from a box corner lost its only grasp.
#: On a real cell with a worse calibration, measure the box error (verify_calibration) and raise it.
BOX_POSE_MARGIN_M = 0.001


@dataclass(frozen=True)
class BoxPlace:
    """A box on the table: the centre of its floor [m] and its yaw [rad] (base_link), its marker id."""

    x_m: float
    y_m: float
    yaw_rad: float
    marker_id: int = -1


@dataclass(frozen=True)
class CellGeometry:
    """The cell's sizes [m]; ``box_marker_offset_m``: from a box marker's centre to the box floor's
    centre, along the box's local +x (the tab lies outside its -x wall)."""

    cube_size_m: float
    box_inner_size_m: tuple[float, float]
    box_wall_thickness_m: float
    box_wall_height_m: float
    box_marker_offset_m: float

    @classmethod
    def of_cell(cls, cell) -> "CellGeometry":
        """From a cube_sorter_robot.cell.Cell (no box positions: a cell has none)."""
        return cls(cube_size_m=cell.cube_size_m, box_inner_size_m=tuple(cell.box_inner_size_m),
                   box_wall_thickness_m=cell.box_wall_thickness_m, box_wall_height_m=cell.box_wall_height_m,
                   box_marker_offset_m=cell.box_outer_size_m[0] / 2.0 + cell.box_tab_size_m / 2.0)

    def box_of_marker(self, marker_id: int, marker_xyz_m, yaw_rad: float) -> BoxPlace:
        """The box whose marker is seen at ``marker_xyz_m`` turned by ``yaw_rad`` (its local x)."""
        x, y = float(marker_xyz_m[0]), float(marker_xyz_m[1])
        d = self.box_marker_offset_m
        return BoxPlace(x + d * math.cos(yaw_rad), y + d * math.sin(yaw_rad), float(yaw_rad), int(marker_id))

    def box_obstacles(self, boxes) -> tuple[BoxObstacle, ...]:
        """The ``boxes`` (BoxPlace) as obstacles, BOX_POSE_MARGIN_M wider on each side."""
        m = BOX_POSE_MARGIN_M
        inner = tuple(v - 2.0 * m for v in self.box_inner_size_m)
        return tuple(BoxObstacle(center_xy_m=(b.x_m, b.y_m), yaw_rad=b.yaw_rad, inner_size_m=inner,
                                 wall_thickness_m=self.box_wall_thickness_m + 2.0 * m,
                                 wall_height_m=self.box_wall_height_m, floor_thickness_m=self.box_wall_thickness_m)
                     for b in boxes)


class SeenBoxes:
    """Where the boxes are, from the box markers of the photos: each photo's pose of a box
    replaces the one before; a box a photo misses (a passing arm, a glare) keeps the pose it
    was last seen at. Nothing here comes from a file."""

    def __init__(self):
        self.by_id: dict[int, BoxPlace] = {}

    def update(self, seen) -> list[int]:
        """Take one photo's boxes (BoxPlace); the ids of known boxes it missed (kept as they were)."""
        for box in seen:
            self.by_id[int(box.marker_id)] = box
        return sorted(set(self.by_id) - {int(b.marker_id) for b in seen})

    def places(self) -> tuple[BoxPlace, ...]:
        return tuple(self.by_id[i] for i in sorted(self.by_id))


@dataclass(frozen=True)
class SeenCube:
    """A cube in a photo: its centre [m] and yaw [rad] (base_link), layer, and whether it stands
    tilted (refused by the detector: it is there anyway, its yaw unknown)."""

    center_m: tuple[float, float, float]
    yaw_rad: float
    layer: int
    tilted: bool = False


def photo_obstacles(geometry: CellGeometry, boxes, seen: list[SeenCube] | None, fallback) -> Obstacles:
    """What stands on the table according to one photo and the ``boxes`` seen (BoxPlace): every cube ``seen`` in it,
    with the column of cubes a stacked one stands on, which the camera cannot see. Without the
    photo's cubes (``seen`` None): ``fallback``, the (centre, yaw) of the pick list's cubes."""
    size = geometry.cube_size_m
    centres, yaws = [], []
    if seen is None:
        for centre, yaw in fallback:
            centres.append(tuple(centre))
            yaws.append(yaw)
    else:
        for cube in seen:
            if cube.tilted:
                centres.append(tuple(cube.center_m))
                yaws.append(0.0)
                continue
            x, y, z = cube.center_m
            for k in range(max(int(cube.layer), 0) + 1):    # the cube and the column under it
                centres.append((x, y, z if k == cube.layer else (k + 0.5) * size))
                yaws.append(cube.yaw_rad)
    return Obstacles(cube_centers_m=np.array(centres, dtype=float).reshape(-1, 3),
                     cube_yaws_rad=np.array(yaws, dtype=float), cube_size_m=size,
                     boxes=geometry.box_obstacles(boxes))


def park_spots(cube_xy_m, box_xy_m, from_xy_m, wide: bool = False) -> list[tuple[float, float]]:
    """Free places on the table to set a cube down for later, nearest to ``from_xy_m`` first:
    the PARK grid (``wide``: the PARK_WIDE grid less the PARK grid's points) less what is within
    PARK_CLEARANCE_M of a cube or PARK_BOX_CLEARANCE_M (plus BOX_POSE_MARGIN_M) of a box."""
    grid = polar_grid(PARK_RADII_M, PARK_AZIMUTHS_DEG)
    if wide:
        narrow = {(round(float(x), 6), round(float(y), 6)) for x, y in grid}
        grid = np.array([p for p in polar_grid(PARK_WIDE_RADII_M, PARK_WIDE_AZIMUTHS_DEG)
                         if (round(float(p[0]), 6), round(float(p[1]), 6)) not in narrow])
    free = clear_points(grid, cube_xy_m, PARK_CLEARANCE_M, box_xy_m, PARK_BOX_CLEARANCE_M + BOX_POSE_MARGIN_M)
    spots = [(float(x), float(y)) for x, y in free]
    start = np.asarray(from_xy_m, dtype=float)
    return sorted(spots, key=lambda q: (math.hypot(q[0] - start[0], q[1] - start[1]), q))


def release_height_m(place_z_m: float, cube_size_m: float, wall_height_m: float,
                     floor_thickness_m: float) -> float:
    """Where the carried cube's centre is when the fingers open over its place in a box.

    The fingers open above the box walls and the cube drops the rest of the way, so open
    fingers never touch a wall or the cube in the next slot. A place on top of a cube (a
    second level of slots) may have cubes beside it on its own level, as high as the cube
    put there will be: the fingers then open above those (the cube's bottom clears the top of
    its own level), and the cube drops one cube size onto the one below."""
    release = max(place_z_m, floor_thickness_m + wall_height_m + RELEASE_ABOVE_WALL_M + cube_size_m / 2)
    on_a_cube = place_z_m - cube_size_m / 2 > floor_thickness_m + cube_size_m / 2
    if on_a_cube:
        release = max(release, place_z_m + cube_size_m + RELEASE_ABOVE_WALL_M)
    return release
