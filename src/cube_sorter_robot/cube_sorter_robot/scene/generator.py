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

NEAR_WALL_GAP_M: Final = (0.005, 0.015)
"""near_walls: gap between a near-wall cube's footprint and the outer face of a box wall."""
DENSE_PITCH_M: Final = (0.045, 0.060)
"""dense: centre distance of neighbouring stacks in a patch (40 mm cubes, turned alike to within
2 * CAREFUL_STACK_YAW_JITTER_RAD: gaps of about 4..20 mm, too narrow for a finger)."""
DENSE_PATCH_COLUMNS: Final = (3, 6)
"""dense: stacks per patch (in two rows from 4 up)."""
DENSE_MAX_LAYERS: Final = 3
"""dense: a patch's stacks are at most this tall (short stacks, as a push could move)."""
CAREFUL_STACK_JITTER_M: Final = 0.001
"""near_walls and dense: largest xy offset of a stacked cube (the gaps stay what was drawn)."""
CAREFUL_STACK_YAW_JITTER_RAD: Final = 0.03
"""near_walls and dense: largest yaw difference of a stacked cube from the column's foot."""
ODD_BOX_YAW_DEG: Final = (20.0, 70.0)
"""odd_box_yaws: a box is turned by this much (either way) from facing the camera."""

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


def _place_boxes(rng: np.random.Generator, base: Scene, n_boxes: int,
                 odd_yaws: bool = False) -> list[BoxSpec] | None:
    camera_x, camera_y = base.camera.position_m[0], base.camera.position_m[1]
    boxes: list[BoxSpec] = []
    for marker_id in base.box_marker_ids[:n_boxes]:
        for _ in range(_RANDOM_BOX_TRIES):
            x, y = _polar(rng, RANDOM_BOX_RADIUS_M)
            if math.hypot(x - camera_x, y - camera_y) > 1e-3:
                yaw = round(math.atan2(y - camera_y, x - camera_x), 3)
            else:
                yaw = round(rng.uniform(-math.pi, math.pi), 3)
            if odd_yaws:
                turn = math.radians(rng.uniform(*ODD_BOX_YAW_DEG)) * (1 if rng.random() < 0.5 else -1)
                yaw = round(wrap_angle_incl_pi(yaw + turn), 3)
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


def _stack_heights(rng: np.random.Generator, n_cubes: int, max_layers: int,
                   first_tallest: bool = True) -> list[int]:
    """Column heights summing to n_cubes; the first is as tall as allowed (max_layers) when
    ``first_tallest``."""
    heights: list[int] = []
    remaining = n_cubes
    while remaining > 0:
        top = min(max_layers, remaining)
        if not heights and first_tallest:
            height = top
        elif top == 1 or rng.random() < 0.4:
            height = 1
        else:
            height = int(rng.integers(2, top + 1))
        heights.append(height)
        remaining -= height
    return heights


def _column(rng: np.random.Generator, x: float, y: float, yaw: float, height: int,
            jitter_m: float, yaw_jitter_rad: float) -> list[tuple[float, float, float, int]]:
    """A stack standing at (x, y, yaw): each cube above offset and turned a little."""
    column = [(x, y, yaw, 0)]
    for layer in range(1, height):
        jitter = rng.uniform(-jitter_m, jitter_m, 2)
        turn = rng.uniform(-yaw_jitter_rad, yaw_jitter_rad)
        column.append((round(x + jitter[0], 4), round(y + jitter[1], 4),
                       round(wrap_angle_incl_pi(yaw + turn), 3), layer))
    return column


def _column_jobs(rng: np.random.Generator, n_cubes: int, max_layers: int, near_walls: int,
                 dense: int) -> list[tuple[str, object]]:
    """What to place, in order: ("free", height), ("patch", [heights]), ("wall", height).

    Without options, the columns of :func:`_stack_heights` (all free). Otherwise the first
    column is as tall as allowed, then ``dense`` patches of DENSE_PATCH_COLUMNS stacks of up to
    DENSE_MAX_LAYERS, ``near_walls`` stacks of up to DENSE_MAX_LAYERS beside box walls, and
    the cubes left as free columns."""
    if not near_walls and not dense:
        return [("free", h) for h in _stack_heights(rng, n_cubes, max_layers)]
    tall = min(max_layers, n_cubes)
    if n_cubes - tall < 3 * dense + near_walls:
        raise SceneError(f"random_scene: {n_cubes} cubes are too few for a {tall}-layer tower, "
                         f"{dense} dense patches (3 cubes each at least) and {near_walls} cubes "
                         "beside box walls; use more cubes, fewer layers or fewer options")
    jobs: list[tuple[str, object]] = [("free", tall)]
    remaining = n_cubes - tall
    short = min(DENSE_MAX_LAYERS, max_layers)
    for p in range(dense):
        later = 3 * (dense - p - 1) + near_walls            # cubes the later jobs need at least
        m = min(int(rng.integers(DENSE_PATCH_COLUMNS[0], DENSE_PATCH_COLUMNS[1] + 1)),
                remaining - later)
        heights = []
        for k in range(m):
            spare = remaining - later - (m - k - 1)
            heights.append(int(rng.integers(1, min(short, spare) + 1)))
            remaining -= heights[-1]
        jobs.append(("patch", heights))
    for w in range(near_walls):
        spare = remaining - (near_walls - w - 1)
        height = int(rng.integers(1, min(short, spare) + 1))
        jobs.append(("wall", height))
        remaining -= height
    jobs += [("free", h) for h in _stack_heights(rng, remaining, max_layers, first_tallest=False)]
    return jobs


def _patch_columns(rng: np.random.Generator, heights: Sequence[int]):
    """A patch: stacks on a grid of one or two rows, neighbours DENSE_PITCH_M apart (centres),
    every foot turned like the patch to within CAREFUL_STACK_YAW_JITTER_RAD."""
    m = len(heights)
    rows = 2 if m >= 4 else 1
    cols = -(-m // rows)
    xs = np.concatenate([[0.0], np.cumsum(rng.uniform(*DENSE_PITCH_M, cols - 1))])
    ys = np.concatenate([[0.0], np.cumsum(rng.uniform(*DENSE_PITCH_M, rows - 1))])
    xs, ys = xs - xs.mean(), ys - ys.mean()
    cx, cy = _polar(rng, RANDOM_CUBE_RADIUS_M)
    patch_yaw = rng.uniform(-math.pi, math.pi)
    c, s = math.cos(patch_yaw), math.sin(patch_yaw)
    columns = []
    for k, height in enumerate(heights):
        lx, ly = xs[k % cols], ys[k // cols]
        x, y = round(cx + c * lx - s * ly, 4), round(cy + s * lx + c * ly, 4)
        yaw = round(wrap_angle_incl_pi(patch_yaw + rng.uniform(-CAREFUL_STACK_YAW_JITTER_RAD,
                                                               CAREFUL_STACK_YAW_JITTER_RAD)), 3)
        columns.append(_column(rng, x, y, yaw, height, CAREFUL_STACK_JITTER_M,
                               CAREFUL_STACK_YAW_JITTER_RAD))
    return columns


def wall_gap_m(scene: Scene, box: BoxSpec, x: float, y: float, yaw: float) -> float | None:
    """Gap between a cube footprint at (x, y, yaw) and the outer face of the one wall of ``box``
    it stands beside, outside the box, metres; None when it is not beside a single wall (inside,
    past a corner, or overlapping)."""
    outer = np.array(scene.box_outer_size_m) / 2.0
    c, s = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
    corners = Footprint(x, y, scene.cube_size_m / 2.0, scene.cube_size_m / 2.0, yaw).corners()
    rel = corners - np.array([box.x_m, box.y_m])
    local = np.column_stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]])
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            normal = sign * local[:, axis]
            along = local[:, 1 - axis]
            if normal.min() > outer[axis] and np.abs(along).max() <= outer[1 - axis]:
                return float(normal.min() - outer[axis])
    return None


def _wall_column(rng: np.random.Generator, base: Scene, boxes: Sequence[BoxSpec], height: int):
    """A stack whose foot stands NEAR_WALL_GAP_M from the +x, +y or -y wall of a box (not the
    marker tab's side), square to the box or turned up to 45 deg; None when the rounded foot is
    not beside one wall within the gap band."""
    box = boxes[int(rng.integers(len(boxes)))]
    side = int(rng.integers(3))
    outer_x, outer_y = base.box_outer_size_m
    half = base.cube_size_m / 2.0
    if side == 0:
        normal, tangent, half_n, half_t = (1.0, 0.0), (0.0, 1.0), outer_x / 2.0, outer_y / 2.0
    else:
        sign = 1.0 if side == 1 else -1.0
        normal, tangent, half_n, half_t = (0.0, sign), (1.0, 0.0), outer_y / 2.0, outer_x / 2.0
    turn = rng.uniform(-0.1, 0.1) if rng.random() < 0.5 else rng.uniform(-math.pi / 4, math.pi / 4)
    extent = half * (abs(math.cos(turn)) + abs(math.sin(turn)))
    gap = rng.uniform(*NEAR_WALL_GAP_M)
    t = rng.uniform(-(half_t - extent), half_t - extent)
    lx = normal[0] * (half_n + extent + gap) + tangent[0] * t
    ly = normal[1] * (half_n + extent + gap) + tangent[1] * t
    c, s = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
    x, y = round(box.x_m + c * lx - s * ly, 4), round(box.y_m + s * lx + c * ly, 4)
    yaw = round(wrap_angle_incl_pi(box.yaw_rad + turn), 3)
    actual = wall_gap_m(base, box, x, y, yaw)
    if actual is None or not NEAR_WALL_GAP_M[0] <= actual <= NEAR_WALL_GAP_M[1]:
        return None, box
    return _column(rng, x, y, yaw, height, CAREFUL_STACK_JITTER_M,
                   CAREFUL_STACK_YAW_JITTER_RAD), box


def _free_column(rng: np.random.Generator, size: float, band, placed, height: int):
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
    return _column(rng, x, y, yaw, height, RANDOM_STACK_JITTER_M, RANDOM_STACK_YAW_JITTER_RAD)


def _place_cubes(rng: np.random.Generator, base: Scene, boxes: Sequence[BoxSpec],
                 jobs: Sequence[tuple[str, object]]) -> list[tuple[float, float, float, int]] | None:
    """Columns of cubes as (x, y, yaw, layer); None when some job finds no place."""
    size = base.cube_size_m
    half = size / 2.0
    grown = {id(b): [r.grown(RANDOM_BOX_CLEARANCE_M) for r in box_footprints(base, b)]
             for b in boxes}
    placed: list[tuple[float, float, float, int]] = []
    by_layer: dict[int, list[Footprint]] = {}

    def fits(columns, band, beside=None) -> bool:
        cubes = [cube for column in columns for cube in column]
        rects = [Footprint(cx, cy, half, half, cyaw) for cx, cy, cyaw, _ in cubes]
        if not all(_in_band(cx, cy, band) for cx, cy, _, _ in cubes):
            return False
        if any(_region_problem(r) is not None for r in rects):
            return False
        box_rects = [r for b in boxes for r in (box_footprints(base, b) if b is beside
                                                else grown[id(b)])]
        if any(_rects_overlap(r, b) for r in rects for b in box_rects):
            return False
        mine: dict[int, list[Footprint]] = {}
        for r, (_, _, _, layer) in zip(rects, cubes):
            if any(_rects_overlap(r, other) for other in by_layer.get(layer, ())):
                return False
            if any(_rects_overlap(r, other) for other in mine.get(layer, ())):
                return False
            mine.setdefault(layer, []).append(r)
        specs = [(k, CubeSpec(f"c{k}", 0, cx, cy, cyaw, layer))
                 for k, (cx, cy, cyaw, layer) in enumerate(cubes)]
        if any(_box_marker_visibility_problem(base, b, (), specs) is not None for b in boxes):
            return False
        for r, cube in zip(rects, cubes):
            placed.append(cube)
            by_layer.setdefault(cube[3], []).append(r)
        return True

    for kind, what in jobs:
        for _ in range(_RANDOM_COLUMN_TRIES):
            if kind == "patch":
                if fits(_patch_columns(rng, what), RANDOM_CUBE_RADIUS_M):
                    break
                continue
            height = int(what)
            band = ((RANDOM_CUBE_RADIUS_M[0], RANDOM_TALL_CUBE_MAX_RADIUS_M)
                    if height > TALL_LAYER else RANDOM_CUBE_RADIUS_M)
            if kind == "wall":
                column, box = _wall_column(rng, base, boxes, height)
                if column is not None and fits([column], band, beside=box):
                    break
                continue
            if fits([_free_column(rng, size, band, placed, height)], band):
                break
        else:
            return None
    return placed


def random_scene(n_cubes: int, seed: int, max_layers: int, n_ids: int = 3, n_boxes: int = 3,
                 base: Scene | None = None, *, near_walls: int = 0, dense: int = 0,
                 odd_box_yaws: bool = False) -> Scene:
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
        near_walls: this many stacks (of up to ``DENSE_MAX_LAYERS``) stand with their foot
            ``NEAR_WALL_GAP_M`` (5..15 mm) outside the +x, +y or -y wall of a box, square to
            it or turned up to 45 deg (:func:`wall_gap_m` measures it).
        dense: this many patches of ``DENSE_PATCH_COLUMNS`` stacks (of up to
            ``DENSE_MAX_LAYERS``), in one row or two, neighbours ``DENSE_PITCH_M`` (45..60 mm)
            apart centre to centre and turned alike, so no finger fits between them.
        odd_box_yaws: each box is turned ``ODD_BOX_YAW_DEG`` (20..70 deg, either way) from
            facing the camera (its marker must still be seen).

    With ``near_walls`` or ``dense`` the first column is still the tall one; the patches and
    near-wall stacks come next and the cubes left stand as usual. Without them (and without
    ``odd_box_yaws``) the scene is the same as before these options existed.

    Raises:
        SceneError: bad arguments, or no arrangement found (too many cubes or boxes for the
        reachable table area).
    """
    base = scene_template() if base is None else base
    _check_generator_arguments(n_cubes, seed, max_layers, n_ids, n_boxes, base)
    for label, value in (("near_walls", near_walls), ("dense", dense)):
        if not _is_int(value) or value < 0:
            raise SceneError(f"random_scene: {label} must be a whole number >= 0, got {value!r}")
    if not isinstance(odd_box_yaws, (bool, np.bool_)):
        raise SceneError(f"random_scene: odd_box_yaws must be True or False, got {odd_box_yaws!r}")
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
    name = (f"random_n{n_cubes}_s{seed}_l{max_layers}" + (f"_w{near_walls}" if near_walls else "")
            + (f"_d{dense}" if dense else "") + ("_y" if odd_box_yaws else ""))
    for _ in range(_RANDOM_SCENE_ATTEMPTS):
        boxes = _place_boxes(rng, base, n_boxes, bool(odd_box_yaws))
        if boxes is None:
            continue
        jobs = _column_jobs(rng, n_cubes, max_layers, near_walls, dense)
        columns = _place_cubes(rng, base, boxes, jobs)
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
                     " use fewer cubes, more layers, fewer boxes or fewer options")


# ------------------------------------------------------------------------------------------
# The stress profile (scripts/benchmark.sh --stress)
# ------------------------------------------------------------------------------------------
STRESS_CUBES: Final = (5, 40)
"""Stress profile: number of cubes, both ends included."""
STRESS_IDS: Final = (2, 6)
"""Stress profile: number of cube ids, both ends included (at most the number of cubes)."""
STRESS_MAX_LAYERS: Final = 12
"""Stress profile: the tallest tower drawn (1..this many layers)."""
STRESS_BOXES: Final = (2, 4)
"""Stress profile: number of boxes, both ends included."""
STRESS_BOX_LOAD: Final = 18
"""Stress profile: no box is given more cubes than this (the main job's 3 x 3 slots on two
levels): ids go to boxes in turn, as the planner assigns them."""
_STRESS_DRAWS: Final = 20


def _box_loads(n_cubes: int, n_ids: int, n_boxes: int) -> list[int]:
    """Cubes per box when ids are dealt to the cubes in turn (as random_scene does) and to the
    boxes in turn (the planner: fewest kinds first, ties to the lower box)."""
    loads = [0] * n_boxes
    for j in range(n_ids):
        loads[j % n_boxes] += n_cubes // n_ids + (1 if j < n_cubes % n_ids else 0)
    return loads


def stress_arguments(seed: int, base: Scene | None = None) -> dict:
    """The arguments of :func:`random_scene` for stress scene ``seed``: a mix of wide ranges.

    Drawn from ``numpy.random.default_rng(seed)``: the tallest tower 1..``STRESS_MAX_LAYERS``
    layers, ``STRESS_BOXES`` boxes, ``STRESS_IDS`` ids; with probability 1/2 each,
    ``near_walls`` 1..3, ``dense`` 1 (2 with probability 1/4 of those) and ``odd_box_yaws``;
    then ``STRESS_CUBES`` cubes, at least as many as the options need and few enough that no
    box gets more than ``STRESS_BOX_LOAD``. A draw that cannot be built (no room) is replaced by
    the next draw of the same generator, so the result depends on the seed only. The returned
    dict holds ``seed`` (random_scene's seed) and ``draw`` (how many draws were refused).

    Raises:
        SceneError: bad seed, or no buildable draw in _STRESS_DRAWS (not seen in practice).
    """
    if not _is_int(seed) or seed < 0:
        raise SceneError(f"stress_arguments: seed must be a whole number >= 0, got {seed!r}")
    rng = np.random.default_rng(seed)
    for draw in range(_STRESS_DRAWS):
        max_layers = int(rng.integers(1, STRESS_MAX_LAYERS + 1))
        n_boxes = int(rng.integers(STRESS_BOXES[0], STRESS_BOXES[1] + 1))
        n_ids = int(rng.integers(STRESS_IDS[0], STRESS_IDS[1] + 1))
        near_walls = int(rng.integers(1, 4)) if rng.random() < 0.5 else 0
        dense = (2 if rng.random() < 0.25 else 1) if rng.random() < 0.5 else 0
        odd = bool(rng.random() < 0.5)
        low = max(STRESS_CUBES[0], n_ids, max_layers + 3 * dense + near_walls)
        high = max((n for n in range(low, STRESS_CUBES[1] + 1)
                    if max(_box_loads(n, n_ids, n_boxes)) <= STRESS_BOX_LOAD), default=None)
        if high is None:
            continue
        n_cubes = int(rng.integers(low, high + 1))
        args = dict(n_cubes=n_cubes, seed=int(seed), max_layers=max_layers, n_ids=n_ids,
                    n_boxes=n_boxes, near_walls=near_walls, dense=dense, odd_box_yaws=odd)
        try:
            random_scene(**args, base=base)
        except SceneError:
            continue
        return dict(args, draw=draw)
    raise SceneError(f"stress_arguments: no buildable stress scene for seed {seed} in "
                     f"{_STRESS_DRAWS} draws")


def stress_scene(seed: int, base: Scene | None = None) -> Scene:
    """Stress scene ``seed`` (:func:`stress_arguments`), named ``stress_s<seed>``."""
    args = stress_arguments(seed, base)
    args.pop("draw")
    return replace(random_scene(**args, base=base), name=f"stress_s{seed}")
