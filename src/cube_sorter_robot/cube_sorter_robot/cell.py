"""The cell file: what a lab writes once for its cell, with no position of a cube or a box. No ROS.

``config/cell.yaml`` (schema: README, "The cell file"; spec.md, "The cell and the world") holds
the dictionary, the cube and marker sizes, the box ids and box geometry, the camera_info and
hand-eye files, the workspace region and the gripper stroke. Every node but the simulator
(robot_node's mujoco backend, camera_node's sim backend) reads only this; where cubes and boxes
stand is only ever seen. A scene file is a cell plus a world: :func:`cell_of_scene` takes its
cell part.

Reading refuses unknown and missing keys, wrong types, repeated keys, the world's keys
(``boxes``, ``cubes``, ``camera``, ``cube.mass``) and every dimension rule of a scene, with one
line ``"<path>: <key>: <problem and what to do>"``. Relative file paths are resolved against the
cell file's folder. :func:`save_cell` writes atomically.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import yaml

from .files import config_path, write_text_atomic
from .limits import GRIPPER_OPENING_MAX_M
from .scene import (DEFAULT_CAMERA, SECTOR_HALF_ANGLE_DEG, SECTOR_RADIUS_M, BoxSizes, Scene,
                    SceneError, default_cube_mass, validate_scene)
from .scene.yaml_io import _check_keys, _integer, _number, _vector, read_yaml_mapping

_TOP_KEYS: Final = {"name": False, "dictionary": True, "cube": True, "box": True, "box_marker_ids": True,
                    "camera_info_file": True, "hand_eye_file": True, "workspace": False, "gripper": False}
_CUBE_KEYS: Final = {"size": True, "marker_size": True}
_BOX_KEYS: Final = {"inner_size": True, "wall_height": True, "wall_thickness": True, "marker_size": True}
_WORKSPACE_KEYS: Final = {"radius": True, "azimuth_deg": True}
_GRIPPER_KEYS: Final = {"stroke": True}
#: Keys of a scene file that say where things stand: never in a cell file.
_WORLD_KEYS: Final = {"boxes": "box positions", "cubes": "cube positions",
                      "camera": "true camera pose (the cell names its hand_eye_file)"}


class CellError(SceneError):
    """A cell file or cell that cannot be used; the message names the key and the fix."""


@dataclass(frozen=True)
class Cell(BoxSizes):
    """A cell, in metres, degrees where named. Its size fields have the names of
    ``cube_sorter_robot.scene.Scene``'s, so the vision and planning code that needs sizes only
    takes either. ``camera_info_file`` and ``hand_eye_file`` are absolute paths;
    ``workspace_radius_m`` and ``workspace_azimuth_deg`` (min, max about base +x) bound where
    cubes and boxes may stand; ``gripper_stroke_m`` is the fingers' full opening."""

    name: str
    dictionary: str
    cube_size_m: float
    cube_marker_size_m: float
    box_inner_size_m: tuple[float, float]
    box_wall_height_m: float
    box_wall_thickness_m: float
    box_marker_size_m: float
    box_marker_ids: tuple[int, ...]
    camera_info_file: str
    hand_eye_file: str
    workspace_radius_m: float = SECTOR_RADIUS_M
    workspace_azimuth_deg: tuple[float, float] = (-SECTOR_HALF_ANGLE_DEG, SECTOR_HALF_ANGLE_DEG)
    gripper_stroke_m: float = GRIPPER_OPENING_MAX_M


def default_cell_file() -> str:
    """The cell the nodes use when none is given: ``config/cell.yaml``."""
    return config_path("cell.yaml")


def validate_cell(cell: Cell) -> None:
    """Refuse a cell that cannot exist (CellError naming the key); None when it is valid."""
    probe = Scene(name=cell.name, dictionary=cell.dictionary, cube_size_m=cell.cube_size_m,
                  cube_marker_size_m=cell.cube_marker_size_m, cube_mass_kg=default_cube_mass(cell.cube_size_m),
                  box_inner_size_m=cell.box_inner_size_m, box_wall_height_m=cell.box_wall_height_m,
                  box_wall_thickness_m=cell.box_wall_thickness_m, box_marker_size_m=cell.box_marker_size_m,
                  box_marker_ids=cell.box_marker_ids, boxes=(), cubes=(), camera=DEFAULT_CAMERA)
    try:
        validate_scene(probe)   # the dimension, dictionary and box id rules of a scene
    except CellError:
        raise
    except SceneError as error:
        raise CellError(str(error)) from None
    for key, value in (("camera_info_file", cell.camera_info_file), ("hand_eye_file", cell.hand_eye_file)):
        if not isinstance(value, str) or not value.strip():
            raise CellError(f"{key}: must name a file (a path, relative to the cell file's folder)")
    if not cell.workspace_radius_m > 0.0:
        raise CellError(f"workspace.radius: must be > 0 m, got {cell.workspace_radius_m}")
    lo, hi = cell.workspace_azimuth_deg
    if not -180.0 <= lo < hi <= 180.0:
        raise CellError(f"workspace.azimuth_deg: must be [min, max] with -180 <= min < max <= 180, "
                        f"got {[lo, hi]}")
    if not cell.cube_size_m < cell.gripper_stroke_m <= 1.0:
        raise CellError(f"gripper.stroke: {cell.gripper_stroke_m} m must be wider than cube.size "
                        f"{cell.cube_size_m} m (and at most 1 m): the fingers must open around a cube")


def cell_of_scene(scene: Scene, camera_info_file: str | os.PathLike | None = None,
                  hand_eye_file: str | os.PathLike | None = None) -> Cell:
    """The cell part of a scene (no boxes, no cubes, no camera pose), with these calibration
    files (default: the sim's, ``config/camera_info/sim_default.yaml`` and
    ``config/hand_eye/sim_default.yaml``); the workspace and gripper a scene has no keys for
    take their defaults (the scene's workspace sector, the A465 gripper's stroke)."""
    info = camera_info_file if camera_info_file is not None else config_path("camera_info", "sim_default.yaml")
    hand_eye = hand_eye_file if hand_eye_file is not None else config_path("hand_eye", "sim_default.yaml")
    cell = Cell(name=scene.name, dictionary=scene.dictionary, cube_size_m=scene.cube_size_m,
                cube_marker_size_m=scene.cube_marker_size_m, box_inner_size_m=tuple(scene.box_inner_size_m),
                box_wall_height_m=scene.box_wall_height_m, box_wall_thickness_m=scene.box_wall_thickness_m,
                box_marker_size_m=scene.box_marker_size_m, box_marker_ids=tuple(scene.box_marker_ids),
                camera_info_file=os.path.abspath(info), hand_eye_file=os.path.abspath(hand_eye))
    validate_cell(cell)
    return cell


def cell_from_dict(d: Any, source: str = "<dict>", folder: str | os.PathLike = ".") -> Cell:
    """Build and validate a Cell from the parsed file; relative file paths are taken from
    ``folder``. CellError ``"<source>: <key>: <problem>"``."""
    try:
        return _cell_from_dict(d, source, Path(folder))
    except SceneError as error:
        raise CellError(f"{source}: {error}") from None


def _file(where: str, value: Any, folder: Path) -> str:
    if not isinstance(value, str) or not value.strip():
        raise CellError(f"{where}: expected a file path (absolute, or relative to the cell file's folder), "
                        f"got {value!r}")
    return os.path.abspath(folder / os.path.expanduser(value))


def _cell_from_dict(d: Any, source: str, folder: Path) -> Cell:
    if isinstance(d, dict):
        for key, what in _WORLD_KEYS.items():
            if key in d:
                raise CellError(f"{key}: a cell file holds no {what}: that is a scene file's world, for the "
                                "simulator only (the nodes see it in the photo); remove the key, or write "
                                "the cell part of a scene with scripts/make_cell.py --scene")
        if isinstance(d.get("cube"), dict) and "mass" in d["cube"]:
            raise CellError("cube.mass: the cubes' mass is the simulator's (a scene file's), not the cell's: "
                            "remove it")
    _check_keys("cell", d, _TOP_KEYS)
    name = d.get("name", Path(source).stem if not source.startswith("<") else "cell")
    if not isinstance(name, str) or not name.strip():
        raise CellError(f"name: must be a non-empty string, got {name!r}")
    dictionary = d["dictionary"]
    if not isinstance(dictionary, str):
        raise CellError(f"dictionary: expected a name like DICT_4X4_50, got {dictionary!r}")
    cube = _check_keys("cube", d["cube"], _CUBE_KEYS)
    box = _check_keys("box", d["box"], _BOX_KEYS)
    inner = _vector("box.inner_size", box["inner_size"], 2)
    ids = d["box_marker_ids"]
    if not isinstance(ids, list):
        raise CellError(f"box_marker_ids: expected a list of marker ids, got {ids!r}")
    workspace = _check_keys("workspace", d.get("workspace", {"radius": SECTOR_RADIUS_M, "azimuth_deg": [
        -SECTOR_HALF_ANGLE_DEG, SECTOR_HALF_ANGLE_DEG]}), _WORKSPACE_KEYS)
    azimuth = _vector("workspace.azimuth_deg", workspace["azimuth_deg"], 2)
    gripper = _check_keys("gripper", d.get("gripper", {"stroke": GRIPPER_OPENING_MAX_M}), _GRIPPER_KEYS)
    cell = Cell(name=name, dictionary=dictionary, cube_size_m=_number("cube.size", cube["size"]),
                cube_marker_size_m=_number("cube.marker_size", cube["marker_size"]),
                box_inner_size_m=(inner[0], inner[1]),
                box_wall_height_m=_number("box.wall_height", box["wall_height"]),
                box_wall_thickness_m=_number("box.wall_thickness", box["wall_thickness"]),
                box_marker_size_m=_number("box.marker_size", box["marker_size"]),
                box_marker_ids=tuple(_integer(f"box_marker_ids[{i}]", v) for i, v in enumerate(ids)),
                camera_info_file=_file("camera_info_file", d["camera_info_file"], folder),
                hand_eye_file=_file("hand_eye_file", d["hand_eye_file"], folder),
                workspace_radius_m=_number("workspace.radius", workspace["radius"]),
                workspace_azimuth_deg=(azimuth[0], azimuth[1]),
                gripper_stroke_m=_number("gripper.stroke", gripper["stroke"]))
    validate_cell(cell)
    return cell


def load_cell(path: str | os.PathLike) -> Cell:
    """Read and validate a cell file. CellError (one line, starting with the path) when it
    cannot be read, is not YAML, or is no valid cell."""
    path = Path(path)
    data = read_yaml_mapping(path, CellError, "cell file", ", ".join(_TOP_KEYS),
                             " (give the cell file, e.g. -p cell_file:=config/cell.yaml)")
    return cell_from_dict(data, source=str(path), folder=path.resolve().parent)


def cell_to_dict(cell: Cell, folder: str | os.PathLike | None = None) -> dict:
    """The cell in the file schema; file paths relative to ``folder`` when they lie inside it."""
    def rel(p: str) -> str:
        if folder is None:
            return p
        base = os.path.abspath(folder)
        return os.path.relpath(p, base) if os.path.commonpath([base, os.path.abspath(p)]) == base else p

    return {"name": cell.name, "dictionary": cell.dictionary,
            "cube": {"size": float(cell.cube_size_m), "marker_size": float(cell.cube_marker_size_m)},
            "box": {"inner_size": [float(v) for v in cell.box_inner_size_m],
                    "wall_height": float(cell.box_wall_height_m),
                    "wall_thickness": float(cell.box_wall_thickness_m),
                    "marker_size": float(cell.box_marker_size_m)},
            "box_marker_ids": [int(v) for v in cell.box_marker_ids],
            "camera_info_file": rel(cell.camera_info_file), "hand_eye_file": rel(cell.hand_eye_file),
            "workspace": {"radius": float(cell.workspace_radius_m),
                          "azimuth_deg": [float(v) for v in cell.workspace_azimuth_deg]},
            "gripper": {"stroke": float(cell.gripper_stroke_m)}}


def save_cell(cell: Cell, path: str | os.PathLike) -> Path:
    """Validate ``cell`` and write it to ``path`` atomically; load_cell reads back an equal Cell."""
    validate_cell(cell)
    path = Path(path)
    text = ("# cube_sorter cell (schema: README, \"The cell file\"); metres; no cube or box positions\n"
            + yaml.safe_dump(cell_to_dict(cell, path.resolve().parent), sort_keys=False, width=100,
                             default_flow_style=None))
    return write_text_atomic(path, text, make_parents=False)
