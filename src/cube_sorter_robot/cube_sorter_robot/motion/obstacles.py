"""What the motion must not touch: the cubes and boxes on the table (``Obstacles``,
``BoxObstacle``), and the same as oriented boxes for the collision test (``_Boxes``,
``static_boxes``). No ROS.

Positions [m] in ``base_link`` (z up, the table top at z = 0), yaws [rad] about base z.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from cube_sorter_robot.motion.types import OBSTACLE_BOX, OBSTACLE_CUBE, _finite, _finite_floats, _xyz
from cube_sorter_robot.transforms import rot_z


@dataclass(frozen=True)
class BoxObstacle:
    """A box on the table, as ``cube_sorter_robot.scene`` and ``mjcf.py`` build it: a floor of
    ``floor_thickness_m`` (default: the wall thickness) on the table and four walls of
    ``wall_thickness_m`` around ``inner_size_m`` (local x, y), ``wall_height_m`` high.

    center_xy_m: centre of the box floor [m], base_link; yaw_rad: its local x axis [rad].
    base_z_m: z of the box's underside [m] (the table top).
    """

    center_xy_m: tuple[float, float]
    yaw_rad: float = 0.0
    inner_size_m: tuple[float, float] = (0.14, 0.14)
    wall_thickness_m: float = 0.005
    wall_height_m: float = 0.05
    base_z_m: float = 0.0
    floor_thickness_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("center_xy_m", "inner_size_m"):
            pair = _finite_floats(getattr(self, name), 2)
            if pair is None:
                raise ValueError(f"BoxObstacle.{name} must be two finite numbers [m], got "
                                 f"{getattr(self, name)!r}")
            object.__setattr__(self, name, pair)
        if min(self.inner_size_m) <= 0.0:
            raise ValueError(f"BoxObstacle.inner_size_m must be > 0, got {self.inner_size_m}")
        if self.floor_thickness_m is None:
            object.__setattr__(self, "floor_thickness_m", float(self.wall_thickness_m))
        for name in ("yaw_rad", "wall_thickness_m", "wall_height_m", "base_z_m",
                     "floor_thickness_m"):
            if not _finite(getattr(self, name)):
                raise ValueError(f"BoxObstacle.{name} must be a finite number, got "
                                 f"{getattr(self, name)!r}")
        if self.wall_thickness_m < 0 or self.wall_height_m <= 0 or self.floor_thickness_m < 0:
            raise ValueError("BoxObstacle: wall_thickness_m and floor_thickness_m must be >= 0 "
                             "and wall_height_m > 0")

    @property
    def floor_top_z_m(self) -> float:
        """z [m] of the top of the box floor, where a cube put into the empty box rests."""
        return float(self.base_z_m + self.floor_thickness_m)

    def contains_xy(self, x_m: float, y_m: float) -> bool:
        """Whether (x_m, y_m) lies inside the inner rectangle (between the walls)."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        dx, dy = x_m - self.center_xy_m[0], y_m - self.center_xy_m[1]
        local_x, local_y = c * dx + s * dy, -s * dx + c * dy
        return (abs(local_x) < 0.5 * self.inner_size_m[0]
                and abs(local_y) < 0.5 * self.inner_size_m[1])


@dataclass(frozen=True)
class Obstacles:
    """What the gripper and the carried cube must not touch, in base_link.

    cube_centers_m: array-like, shape (N, 3): centres of the cubes on the table [m] (the cube
        being picked may be among them: it is recognised and handled, see the docstring of
        ``cube_sorter_robot.motion``); cube_yaws_rad: shape (N,), each cube's yaw [rad] (its
        faces' directions); cube_size_m: their edge [m]; boxes: the boxes; table_z_m: the
        table top [m].
    """

    cube_centers_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    cube_yaws_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cube_size_m: float = 0.04
    boxes: tuple[BoxObstacle, ...] = ()
    table_z_m: float = 0.0

    def __post_init__(self) -> None:
        centers = np.array(self.cube_centers_m, dtype=float).reshape(-1, 3) \
            if np.size(self.cube_centers_m) else np.zeros((0, 3))
        yaws = np.array(self.cube_yaws_rad, dtype=float).reshape(-1)
        if centers.shape[0] != yaws.shape[0]:
            raise ValueError(f"Obstacles: {centers.shape[0]} cube centres but {yaws.shape[0]} "
                             "cube yaws; give one yaw per cube")
        if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(yaws))):
            raise ValueError("Obstacles: cube centres and yaws must be finite")
        if not _finite(self.cube_size_m) or self.cube_size_m <= 0:
            raise ValueError(f"Obstacles.cube_size_m must be > 0, got {self.cube_size_m!r}")
        if not _finite(self.table_z_m):
            raise ValueError(f"Obstacles.table_z_m must be finite, got {self.table_z_m!r}")
        boxes = tuple(self.boxes)
        if not all(isinstance(b, BoxObstacle) for b in boxes):
            raise ValueError("Obstacles.boxes must hold BoxObstacle objects")
        centers.setflags(write=False)
        yaws.setflags(write=False)
        object.__setattr__(self, "cube_centers_m", centers)
        object.__setattr__(self, "cube_yaws_rad", yaws)
        object.__setattr__(self, "boxes", boxes)

    @classmethod
    def from_scene(cls, scene, exclude_cube_names: Sequence[str] = ()) -> "Obstacles":
        """The cubes (except ``exclude_cube_names``) and boxes of a ``scene.Scene``."""
        cubes = [c for c in scene.cubes if c.name not in set(exclude_cube_names)]
        centers = np.array([scene.cube_center(c) for c in cubes]).reshape(-1, 3)
        boxes = tuple(BoxObstacle((b.x_m, b.y_m), b.yaw_rad, tuple(scene.box_inner_size_m),
                                  scene.box_wall_thickness_m, scene.box_wall_height_m)
                      for b in scene.boxes)
        return cls(centers, np.array([c.yaw_rad for c in cubes]), scene.cube_size_m, boxes)


@dataclass
class _Boxes:
    """Oriented boxes: centres (K, 3) [m], rotations (K, 3, 3) (columns the box axes), half
    sizes (K, 3) [m], and a name each for the messages."""

    centers: np.ndarray
    rotations: np.ndarray
    halves: np.ndarray
    names: list[str]
    kinds: list[str]          # OBSTACLE_CUBE or OBSTACLE_BOX, one per box

    @classmethod
    def empty(cls) -> "_Boxes":
        return cls(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)), [], [])

    def add(self, center, rotation, half, name: str, kind: str) -> None:
        self.centers = np.vstack((self.centers, np.asarray(center, float)[None]))
        self.rotations = np.concatenate((self.rotations, np.asarray(rotation, float)[None]))
        self.halves = np.vstack((self.halves, np.asarray(half, float)[None]))
        self.names.append(name)
        self.kinds.append(kind)

    def plus(self, other: "_Boxes") -> "_Boxes":
        return _Boxes(np.vstack((self.centers, other.centers)),
                      np.concatenate((self.rotations, other.rotations)),
                      np.vstack((self.halves, other.halves)), self.names + other.names,
                      self.kinds + other.kinds)


def without_cube(obstacles: Obstacles, cube: np.ndarray, half: float) -> Obstacles:
    """The obstacles without any cube whose centre lies within ``half`` [m] of ``cube``."""
    centers = obstacles.cube_centers_m
    if centers.shape[0] == 0:
        return obstacles
    keep = np.linalg.norm(centers - cube, axis=1) >= half
    return Obstacles(centers[keep], obstacles.cube_yaws_rad[keep], obstacles.cube_size_m,
                     obstacles.boxes, obstacles.table_z_m)


def static_boxes(obstacles: Obstacles, target_box: BoxObstacle | None) -> _Boxes:
    """Oriented boxes of the obstacles: cubes; ``target_box`` (the box the place lies in) as
    floor and walls, every other box solid up to its wall height."""
    boxes = _Boxes.empty()
    half = 0.5 * obstacles.cube_size_m
    for center, yaw in zip(obstacles.cube_centers_m, obstacles.cube_yaws_rad):
        boxes.add(center, rot_z(float(yaw)), (half, half, half), f"the cube at {_xyz(center)}", OBSTACLE_CUBE)
    for box in obstacles.boxes:
        R = rot_z(box.yaw_rad)
        sx, sy = box.inner_size_m
        t, h = box.wall_thickness_m, box.wall_height_m
        base = np.array((box.center_xy_m[0], box.center_xy_m[1], box.base_z_m))
        where = _xyz(box.center_xy_m)
        if box is not target_box:
            boxes.add(base + (0.0, 0.0, 0.5 * h), R, (0.5 * sx + t, 0.5 * sy + t, 0.5 * h),
                      f"the box at {where}", OBSTACLE_BOX)
            continue
        parts = [((0.0, 0.0, 0.5 * box.floor_thickness_m),
                  (0.5 * sx + t, 0.5 * sy + t, 0.5 * box.floor_thickness_m), "floor")]
        for sign in (1.0, -1.0):
            parts.append(((sign * 0.5 * (sx + t), 0.0, 0.5 * h),
                          (0.5 * t, 0.5 * sy + t, 0.5 * h), "wall"))
            parts.append(((0.0, sign * 0.5 * (sy + t), 0.5 * h),
                          (0.5 * sx, 0.5 * t, 0.5 * h), "wall"))
        for local, half_size, what in parts:
            if min(half_size) <= 0.0:
                continue
            boxes.add(base + R @ np.array(local), R, half_size,
                      f"the {what} of the box at {where}", OBSTACLE_BOX)
    return boxes
