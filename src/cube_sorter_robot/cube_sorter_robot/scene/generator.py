"""Random valid scenes, the same for the same arguments (:func:`random_scene`). No ROS.

Positions in base_link, metres, rounded to 0.1 mm; yaws in radians, rounded to 1 mrad.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Final, Sequence

import numpy as np

from cube_sorter_robot.transforms import wrap_angle_incl_pi

from .geometry import Footprint, _rects_overlap, _region_problem, box_footprints
from .model import (TALL_LAYER, BoxSpec, CubeSpec, Scene, SceneError, default_cube_name,
                    scene_template)
from .validation import _check_dimensions, _is_int, aruco_dictionary_size, validate_scene
from .visibility import _box_marker_visibility_problem

RANDOM_CUBE_RADIUS_M: Final = (0.36, 0.58)
"""Random cubes: radius band of their centres (inside the nominal reach, with margin)."""
RANDOM_TALL_CUBE_MAX_RADIUS_M: Final = 0.50
"""Random cubes: stacks of more than ``TALL_LAYER`` layers stay within this radius."""
RANDOM_BOX_RADIUS_M: Final = (0.35, 0.55)
"""Random boxes: radius band of the box centres."""
RANDOM_MAX_AZIMUTH_DEG: Final = 55.0
"""Random cubes and boxes: azimuth band of their centres, either side of +x."""
RANDOM_BOX_CLEARANCE_M: Final = 0.03
"""Random scenes: free space between a box (or its tab) and any cube or other box."""
RANDOM_STACK_JITTER_M: Final = 0.003
"""Random stacks: largest xy offset of a stacked cube from the cube at the column's foot."""
RANDOM_STACK_YAW_JITTER_RAD: Final = 0.15
"""Random stacks: largest yaw difference of a stacked cube from the column's foot."""
RANDOM_FIRST_CUBE_ID: Final = 10
"""Random scenes take cube ids from here upwards (skipping box ids)."""

_RANDOM_SCENE_ATTEMPTS: Final = 40
_RANDOM_BOX_TRIES: Final = 400
_RANDOM_COLUMN_TRIES: Final = 400


def _check_generator_arguments(n_cubes: int, seed: int, max_layers: int, n_ids: int,
                               n_boxes: int, base: Scene) -> None:
    for label, value, low in (("n_cubes", n_cubes, 0), ("seed", seed, 0),
                              ("max_layers", max_layers, 1), ("n_ids", n_ids, 1),
                              ("n_boxes", n_boxes, 1)):
        if not _is_int(value) or value < low:
            raise SceneError(f"random_scene: {label} must be a whole number >= {low}, got "
                             f"{value!r}")
    if n_boxes > len(base.box_marker_ids):
        raise SceneError(f"random_scene: n_boxes {n_boxes} exceeds the {len(base.box_marker_ids)}"
                         f" box_marker_ids {list(base.box_marker_ids)}")


def _cube_ids(base: Scene, n_ids: int) -> list[int]:
    size = aruco_dictionary_size(base.dictionary)
    candidates = [i for i in range(size) if i not in base.box_marker_ids]
    ordered = ([i for i in candidates if i >= RANDOM_FIRST_CUBE_ID]
               + [i for i in candidates if i < RANDOM_FIRST_CUBE_ID])
    if n_ids > len(ordered):
        raise SceneError(f"random_scene: n_ids {n_ids} exceeds the {len(ordered)} cube ids "
                         f"{base.dictionary} has besides the box ids")
    return ordered[:n_ids]


def _polar(rng: np.random.Generator, radius_range: tuple[float, float]) -> tuple[float, float]:
    """A point uniformly distributed over the annular sector (area-uniform)."""
    r_low, r_high = radius_range
    radius = math.sqrt(rng.uniform(r_low ** 2, r_high ** 2))
    azimuth = math.radians(rng.uniform(-RANDOM_MAX_AZIMUTH_DEG, RANDOM_MAX_AZIMUTH_DEG))
    return round(radius * math.cos(azimuth), 4), round(radius * math.sin(azimuth), 4)


def _in_band(x: float, y: float, radius_range: tuple[float, float]) -> bool:
    radius = math.hypot(x, y)
    azimuth = abs(math.degrees(math.atan2(y, x)))
    return radius_range[0] <= radius <= radius_range[1] and azimuth <= RANDOM_MAX_AZIMUTH_DEG


def _place_boxes(rng: np.random.Generator, base: Scene, n_boxes: int) -> list[BoxSpec] | None:
    camera_x, camera_y = base.camera.position_m[0], base.camera.position_m[1]
    boxes: list[BoxSpec] = []
    for marker_id in base.box_marker_ids[:n_boxes]:
        for _ in range(_RANDOM_BOX_TRIES):
            x, y = _polar(rng, RANDOM_BOX_RADIUS_M)
            if math.hypot(x - camera_x, y - camera_y) > 1e-3:
                yaw = round(math.atan2(y - camera_y, x - camera_x), 3)
            else:
                yaw = round(rng.uniform(-math.pi, math.pi), 3)
            box = BoxSpec(marker_id=marker_id, x_m=x, y_m=y, yaw_rad=yaw)
            rects = box_footprints(base, box)
            if any(_region_problem(r) is not None for r in rects):
                continue
            if any(_rects_overlap(a.grown(RANDOM_BOX_CLEARANCE_M), b)
                   for other in boxes for a in box_footprints(base, other) for b in rects):
                continue
            trial = boxes + [box]
            if any(_box_marker_visibility_problem(base, b, trial, ()) is not None for b in trial):
                continue
            boxes.append(box)
            break
        else:
            return None
    return boxes


def _stack_heights(rng: np.random.Generator, n_cubes: int, max_layers: int) -> list[int]:
    """Column heights summing to n_cubes; the first is as tall as allowed (max_layers)."""
    heights: list[int] = []
    remaining = n_cubes
    while remaining > 0:
        top = min(max_layers, remaining)
        if not heights:
            height = top
        elif top == 1 or rng.random() < 0.4:
            height = 1
        else:
            height = int(rng.integers(2, top + 1))
        heights.append(height)
        remaining -= height
    return heights


def _place_cubes(rng: np.random.Generator, base: Scene, boxes: Sequence[BoxSpec],
                 heights: Sequence[int]) -> list[tuple[float, float, float, int]] | None:
    """Columns of cubes as (x, y, yaw, layer); None when some column finds no place."""
    size = base.cube_size_m
    half = size / 2.0
    box_rects = [r.grown(RANDOM_BOX_CLEARANCE_M) for b in boxes for r in box_footprints(base, b)]
    placed: list[tuple[float, float, float, int]] = []
    by_layer: dict[int, list[Footprint]] = {}
    for height in heights:
        band = ((RANDOM_CUBE_RADIUS_M[0], RANDOM_TALL_CUBE_MAX_RADIUS_M)
                if height > TALL_LAYER else RANDOM_CUBE_RADIUS_M)
        for _ in range(_RANDOM_COLUMN_TRIES):
            foot = [c for c in placed if c[3] == 0]
            if foot and rng.random() < 0.3:
                # a close neighbour, aligned, 0.5..12 mm apart: the grasp rule matters
                nx, ny, nyaw, _ = foot[int(rng.integers(len(foot)))]
                side = int(rng.integers(4)) * math.pi / 2.0 + nyaw
                gap = rng.uniform(0.0005, 0.012)
                x = round(nx + (size + gap) * math.cos(side), 4)
                y = round(ny + (size + gap) * math.sin(side), 4)
                yaw = nyaw
            else:
                x, y = _polar(rng, band)
                yaw = round(rng.uniform(-math.pi, math.pi), 3)
            column = [(x, y, yaw, 0)]
            for layer in range(1, height):
                jitter = rng.uniform(-RANDOM_STACK_JITTER_M, RANDOM_STACK_JITTER_M, 2)
                turn = rng.uniform(-RANDOM_STACK_YAW_JITTER_RAD, RANDOM_STACK_YAW_JITTER_RAD)
                column.append((round(x + jitter[0], 4), round(y + jitter[1], 4),
                               round(wrap_angle_incl_pi(yaw + turn), 3), layer))
            rects = [Footprint(cx, cy, half, half, cyaw) for cx, cy, cyaw, _ in column]
            if not all(_in_band(cx, cy, band) for cx, cy, _, _ in column):
                continue
            if any(_region_problem(r) is not None for r in rects):
                continue
            if any(_rects_overlap(r, b) for r in rects for b in box_rects):
                continue
            if any(_rects_overlap(r, other) for r, (_, _, _, layer) in zip(rects, column)
                   for other in by_layer.get(layer, ())):
                continue
            cubes = [(k, CubeSpec(f"c{k}", 0, cx, cy, cyaw, layer))
                     for k, (cx, cy, cyaw, layer) in enumerate(column)]
            if any(_box_marker_visibility_problem(base, b, (), cubes) is not None for b in boxes):
                continue
            placed.extend(column)
            for r, (_, _, _, layer) in zip(rects, column):
                by_layer.setdefault(layer, []).append(r)
            break
        else:
            return None
    return placed


def random_scene(n_cubes: int, seed: int, max_layers: int, n_ids: int = 3, n_boxes: int = 3,
                 base: Scene | None = None) -> Scene:
    """A random valid scene, the same for the same arguments.

    Cubes stand in columns whose foot lies in the radius band ``RANDOM_CUBE_RADIUS_M``
    (``RANDOM_TALL_CUBE_MAX_RADIUS_M`` for columns taller than ``TALL_LAYER``) and azimuth
    +-``RANDOM_MAX_AZIMUTH_DEG``; the first column is ``max_layers`` tall (when there are
    enough cubes), no cube is above layer ``max_layers - 1``; stacked cubes are offset and
    turned a little; some cubes stand 0.5..12 mm from a neighbour, aligned with it. Box
    centres lie in ``RANDOM_BOX_RADIUS_M``, each box's marker tab turned towards the camera,
    ``RANDOM_BOX_CLEARANCE_M`` away from cubes and other boxes, markers visible.

    Args:
        n_cubes: number of cubes (0 or more).
        seed: seed of ``numpy.random.default_rng`` (0 or more).
        max_layers: number of layers allowed (1 = everything on the table).
        n_ids: number of cube marker ids, taken from ``RANDOM_FIRST_CUBE_ID`` upwards
            skipping box ids; all of them occur when ``n_cubes >= n_ids``.
        n_boxes: number of boxes, using the first ``n_boxes`` of ``base.box_marker_ids``.
        base: dimensions, dictionary, box ids and camera to use (its boxes and cubes are
            ignored); ``scene_template()`` when None.

    Raises:
        SceneError: bad arguments, or no arrangement found (too many cubes or boxes for the
        reachable table area).
    """
    base = scene_template() if base is None else base
    _check_generator_arguments(n_cubes, seed, max_layers, n_ids, n_boxes, base)
    base = replace(base, boxes=(), cubes=())
    _check_dimensions(base)
    ids = _cube_ids(base, n_ids)
    columns_needed = -(-n_cubes // max_layers)
    band_area = (math.radians(2.0 * RANDOM_MAX_AZIMUTH_DEG) / 2.0
                 * (RANDOM_CUBE_RADIUS_M[1] ** 2 - RANDOM_CUBE_RADIUS_M[0] ** 2))
    # random placement never fills more than about half of the band with footprints
    if columns_needed * base.cube_size_m ** 2 > 0.5 * band_area:
        raise SceneError(f"random_scene: {n_cubes} cubes in stacks of up to {max_layers} need at "
                         f"least {columns_needed} footprints, more than the reachable table "
                         "holds; use fewer cubes or more layers")
    rng = np.random.default_rng(seed)
    name = f"random_n{n_cubes}_s{seed}_l{max_layers}"
    for _ in range(_RANDOM_SCENE_ATTEMPTS):
        boxes = _place_boxes(rng, base, n_boxes)
        if boxes is None:
            continue
        heights = _stack_heights(rng, n_cubes, max_layers)
        columns = _place_cubes(rng, base, boxes, heights)
        if columns is None:
            continue
        marker_ids = [ids[i % len(ids)] for i in range(n_cubes)]
        rng.shuffle(marker_ids)
        cubes = tuple(CubeSpec(name=default_cube_name(i, n_cubes), marker_id=int(marker_ids[i]),
                               x_m=x, y_m=y, yaw_rad=yaw, layer=layer)
                      for i, (x, y, yaw, layer) in enumerate(columns))
        scene = replace(base, name=name, boxes=tuple(boxes), cubes=cubes)
        validate_scene(scene)
        return scene
    raise SceneError(f"random_scene: found no room for {n_cubes} cubes in stacks of up to "
                     f"{max_layers} and {n_boxes} boxes after {_RANDOM_SCENE_ATTEMPTS} attempts;"
                     " use fewer cubes, more layers or fewer boxes")
