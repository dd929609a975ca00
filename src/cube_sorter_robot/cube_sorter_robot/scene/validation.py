"""Scene validation: :func:`validate_scene` refuses a scene that cannot exist with a
:class:`SceneError` naming the first offending entry (the rules are in the package
docstring); the cv2.aruco dictionary sizes it checks marker ids against. No ROS.
"""

from __future__ import annotations

import math
from collections import Counter
from functools import lru_cache
from typing import Any

import numpy as np

from .geometry import _point_inside, _rects_overlap, _region_problem, box_footprints, cube_footprint
from .model import SUPPORT_MARGIN_M, BoxSpec, CameraSpec, CubeSpec, Scene, SceneError
from .visibility import _box_marker_visibility_problem


@lru_cache(maxsize=None)
def aruco_dictionary_size(name: str) -> int:
    """Number of markers in the cv2.aruco predefined dictionary ``name`` (e.g. 50 for
    DICT_4X4_50). Raises SceneError if ``name`` is no predefined dictionary."""
    import cv2  # local: only scenes need it, and it is slow to import

    if not (isinstance(name, str) and name.startswith("DICT_")
            and isinstance(getattr(cv2.aruco, name, None), int)):
        raise SceneError(f"dictionary: {name!r} is not a cv2.aruco predefined dictionary; use "
                         "one of " + ", ".join(available_dictionaries()))
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    return int(dictionary.bytesList.shape[0])


def available_dictionaries() -> list[str]:
    """Names of the cv2.aruco predefined dictionaries, such as DICT_4X4_50."""
    import cv2

    return sorted(n for n in dir(cv2.aruco)
                  if n.startswith("DICT_") and isinstance(getattr(cv2.aruco, n), int))


def _is_number(value: Any) -> bool:
    return (isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, bool) and math.isfinite(float(value)))


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _cube_label(index: int, cube: CubeSpec) -> str:
    return f"cubes[{index}] ({cube.name}, id {cube.marker_id})"


def _box_label(index: int, box: BoxSpec) -> str:
    return f"boxes[{index}] (id {box.marker_id})"


def _check_dimensions(scene: Scene) -> None:
    if not (isinstance(scene.name, str) and scene.name.strip()):
        raise SceneError("name: must be a non-empty string")
    dict_size = aruco_dictionary_size(scene.dictionary)
    if len(scene.box_inner_size_m) != 2:
        raise SceneError(f"box.inner_size: must be two sizes [x, y] in metres, got "
                         f"{scene.box_inner_size_m!r}")
    positive = (("cube.size", scene.cube_size_m), ("cube.marker_size", scene.cube_marker_size_m),
                ("cube.mass", scene.cube_mass_kg), ("box.wall_height", scene.box_wall_height_m),
                ("box.wall_thickness", scene.box_wall_thickness_m),
                ("box.marker_size", scene.box_marker_size_m),
                ("box.inner_size[0]", scene.box_inner_size_m[0]),
                ("box.inner_size[1]", scene.box_inner_size_m[1]))
    for key, value in positive:
        if not (_is_number(value) and value > 0.0):
            raise SceneError(f"{key}: must be a positive finite number, got {value!r}")
    if scene.cube_marker_size_m >= scene.cube_size_m:
        raise SceneError(f"cube.marker_size: {scene.cube_marker_size_m} m must be smaller than "
                         f"cube.size {scene.cube_size_m} m (the marker needs a white border)")
    smallest = min(scene.box_inner_size_m)
    if smallest <= scene.cube_size_m:
        raise SceneError(f"box.inner_size: {list(scene.box_inner_size_m)} m cannot hold a cube of "
                         f"{scene.cube_size_m} m; make the box larger")
    ids = scene.box_marker_ids
    if not ids:
        raise SceneError("box_marker_ids: list at least one box marker id")
    for i, marker_id in enumerate(ids):
        if not _is_int(marker_id) or not 0 <= marker_id < dict_size:
            raise SceneError(f"box_marker_ids[{i}]: {marker_id!r} is not a marker id of "
                             f"{scene.dictionary} (0..{dict_size - 1})")
    repeated = sorted(m for m, n in Counter(ids).items() if n > 1)
    if repeated:
        raise SceneError(f"box_marker_ids: id {repeated[0]} is listed twice; list each once")
    _check_camera(scene.camera)


def _check_camera(camera: CameraSpec) -> None:
    # (file key, field): the messages name the scene file's key
    for key, value in (("position", camera.position_m), ("look_at", camera.look_at_m)):
        if len(value) != 3 or not all(_is_number(v) for v in value):
            raise SceneError(f"camera.{key}: must be three finite numbers [x, y, z] in metres")
    for key, value in (("width", camera.width_px), ("height", camera.height_px)):
        if not (_is_int(value) and value > 0):
            raise SceneError(f"camera.{key}: must be a positive whole number of pixels, got "
                             f"{value!r}")
    if not (_is_number(camera.fovy_deg) and 0.0 < camera.fovy_deg < 180.0):
        raise SceneError(f"camera.fovy_deg: must lie between 0 and 180 deg, got "
                         f"{camera.fovy_deg!r}")
    distance = math.dist(camera.position_m, camera.look_at_m)
    if distance < 1e-3:
        raise SceneError("camera.look_at: must differ from camera.position by at least 1 mm")


def _check_boxes(scene: Scene) -> None:
    seen: dict[int, int] = {}
    for i, box in enumerate(scene.boxes):
        label = _box_label(i, box)
        if not _is_int(box.marker_id):
            raise SceneError(f"{label}: marker_id must be a whole number")
        if not all(_is_number(v) for v in (box.x_m, box.y_m, box.yaw_rad)):
            raise SceneError(f"{label}: x, y and yaw must be finite numbers")
        if box.marker_id not in scene.box_marker_ids:
            raise SceneError(f"{label}: marker id {box.marker_id} is not in box_marker_ids "
                             f"{list(scene.box_marker_ids)}; add it there or use one of those")
        if box.marker_id in seen:
            raise SceneError(f"{label}: marker id {box.marker_id} is already used by "
                             f"boxes[{seen[box.marker_id]}]; give each box its own id")
        seen[box.marker_id] = i
        walls, tab = box_footprints(scene, box)
        problem = _region_problem(walls)
        if problem is None:
            problem = _region_problem(tab)
            if problem is not None:
                problem = "its marker tab: " + problem
        if problem is not None:
            raise SceneError(f"{label}: {problem}")
    for i, box in enumerate(scene.boxes):
        for j in range(i):
            other = scene.boxes[j]
            if any(_rects_overlap(a, b) for a in box_footprints(scene, box)
                   for b in box_footprints(scene, other)):
                raise SceneError(f"{_box_label(i, box)}: overlaps {_box_label(j, other)} "
                                 "(walls or marker tabs); move one of them")


def _check_cubes(scene: Scene, dict_size: int) -> None:
    names: dict[str, int] = {}
    box_rects = [(j, box, rect) for j, box in enumerate(scene.boxes)
                 for rect in box_footprints(scene, box)]
    for i, cube in enumerate(scene.cubes):
        if not (isinstance(cube.name, str) and cube.name.strip()):
            raise SceneError(f"cubes[{i}]: name must be a non-empty string")
        label = _cube_label(i, cube)
        if cube.name in names:
            raise SceneError(f"{label}: name {cube.name!r} is already used by "
                             f"cubes[{names[cube.name]}]; names must be unique")
        names[cube.name] = i
        if not _is_int(cube.marker_id) or not 0 <= cube.marker_id < dict_size:
            raise SceneError(f"{label}: marker id {cube.marker_id!r} is not in "
                             f"{scene.dictionary} (0..{dict_size - 1})")
        if cube.marker_id in scene.box_marker_ids:
            raise SceneError(f"{label}: marker id {cube.marker_id} is a box id (box_marker_ids "
                             f"{list(scene.box_marker_ids)}); give the cube another id")
        if not all(_is_number(v) for v in (cube.x_m, cube.y_m, cube.yaw_rad)):
            raise SceneError(f"{label}: x, y and yaw must be finite numbers")
        if not (_is_int(cube.layer) and cube.layer >= 0):
            raise SceneError(f"{label}: layer must be a whole number >= 0, got {cube.layer!r}")
        footprint = cube_footprint(scene, cube)
        problem = _region_problem(footprint)
        if problem is not None:
            raise SceneError(f"{label}: {problem}")
        for j, box, rect in box_rects:
            if _rects_overlap(footprint, rect):
                raise SceneError(f"{label}: overlaps {_box_label(j, box)} (its walls, floor or "
                                 "marker tab); move the cube off the box")
    by_layer: dict[int, list[int]] = {}
    for i, cube in enumerate(scene.cubes):
        by_layer.setdefault(cube.layer, []).append(i)
    for i, cube in enumerate(scene.cubes):
        footprint = cube_footprint(scene, cube)
        for j in by_layer[cube.layer]:
            if j >= i:
                break
            if _rects_overlap(footprint, cube_footprint(scene, scene.cubes[j])):
                raise SceneError(f"{_cube_label(i, cube)}: overlaps "
                                 f"{_cube_label(j, scene.cubes[j])} in layer {cube.layer}; "
                                 "move one of them")
        if cube.layer > 0:
            supported = any(
                _point_inside(cube_footprint(scene, scene.cubes[j]), cube.x_m, cube.y_m,
                              SUPPORT_MARGIN_M)
                for j in by_layer.get(cube.layer - 1, ()))
            if not supported:
                raise SceneError(
                    f"{_cube_label(i, cube)}: nothing holds it up in layer {cube.layer}: no cube "
                    f"in layer {cube.layer - 1} has its centre ({cube.x_m:.4f}, {cube.y_m:.4f}) "
                    f"inside its footprint (by {SUPPORT_MARGIN_M * 1000:.0f} mm); put a cube "
                    "under it or lower its layer")


def validate_scene(scene: Scene) -> None:
    """Refuse a scene that cannot exist; return None when it is valid.

    Raises:
        SceneError: naming the first offending entry (``cubes[3] (cube_03, id 11): ...``)
        and what to do. The rules are listed in the package docstring.
    """
    _check_dimensions(scene)
    dict_size = aruco_dictionary_size(scene.dictionary)
    if scene.cubes and not scene.boxes:
        raise SceneError("boxes: the scene has cubes but no box to sort them into; add a box")
    _check_boxes(scene)
    _check_cubes(scene, dict_size)
    indexed_cubes = list(enumerate(scene.cubes))
    for i, box in enumerate(scene.boxes):
        problem = _box_marker_visibility_problem(scene, box, scene.boxes, indexed_cubes)
        if problem is not None:
            raise SceneError(f"{_box_label(i, box)}: {problem}")
