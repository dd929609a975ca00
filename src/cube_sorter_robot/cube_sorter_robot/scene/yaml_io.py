"""Scene files: the parsed YAML schema (spec.md, "Scene files") to a validated Scene and
back, reading and writing files. No ROS.

Reading refuses unknown and missing keys, wrong types, repeated keys and every rule of
:func:`validate_scene`, with messages ``"<source>: <entry>: <problem>"``. Writing puts one
line per box and per cube, like spec.md, and replaces the file atomically.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Final, Iterator

import yaml

from ..files import write_text_atomic
from .model import (DEFAULT_BOX_WALL_THICKNESS_M, DEFAULT_CAMERA, BoxSpec, CameraSpec, CubeSpec,
                    Scene, SceneError, default_cube_mass, default_cube_name)
from .validation import _is_int, _is_number, aruco_dictionary_size, validate_scene

# ==========================================================================================
# Dict
# ==========================================================================================

_TOP_KEYS: Final = {"name": False, "dictionary": True, "cube": True, "box": True,
                    "box_marker_ids": True, "boxes": True, "cubes": True, "camera": False}
_CUBE_KEYS: Final = {"size": True, "marker_size": True, "mass": False}
_BOX_KEYS: Final = {"inner_size": True, "wall_height": True, "marker_size": True,
                    "wall_thickness": False}
_CAMERA_KEYS: Final = {"position": False, "look_at": False, "width": False, "height": False,
                       "fovy_deg": False}
_CUBE_ENTRY_KEYS: Final = {"marker_id": True, "x": True, "y": True, "yaw": False,
                           "layer": False, "name": False}
_BOX_ENTRY_KEYS: Final = {"marker_id": True, "x": True, "y": True, "yaw": False}


def _check_keys(where: str, mapping: Any, keys: dict[str, bool]) -> dict:
    if not isinstance(mapping, dict):
        raise SceneError(f"{where}: must be a mapping with keys {', '.join(keys)}, got "
                         f"{type(mapping).__name__}")
    unknown = [k for k in mapping if k not in keys]
    if unknown:
        raise SceneError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(keys)}); "
                         "check the spelling")
    missing = [k for k, required in keys.items() if required and k not in mapping]
    if missing:
        raise SceneError(f"{where}: missing required key {missing[0]!r}")
    return mapping


def _number(where: str, value: Any) -> float:
    if isinstance(value, str):
        hint = ""
        try:
            float(value)
            hint = " (YAML reads exponents without a dot as text: write 4.0e-2, not 4e-2)"
        except ValueError:
            pass
        raise SceneError(f"{where}: expected a number, got the text {value!r}{hint}")
    if not _is_number(value):
        raise SceneError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _integer(where: str, value: Any) -> int:
    if not _is_int(value):
        raise SceneError(f"{where}: expected a whole number, got {value!r}")
    return int(value)


def _vector(where: str, value: Any, length: int) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise SceneError(f"{where}: expected a list of {length} numbers, got {value!r}")
    return tuple(_number(f"{where}[{i}]", v) for i, v in enumerate(value))


def _entries(d: dict, key: str, keys: dict[str, bool],
             fields: str) -> Iterator[tuple[int, str, dict]]:
    """``(index, where, entry)`` for each entry of the list ``d[key]``; an entry's keys are
    checked when it is reached, so the first error in file order is the one reported."""
    raw = d[key]
    if not isinstance(raw, list):
        raise SceneError(f"{key}: expected a list of {{{fields}}} entries")
    for i, entry in enumerate(raw):
        where = f"{key}[{i}]"
        yield i, where, _check_keys(where, entry, keys)


def _id_and_pose(where: str, entry: dict) -> dict[str, Any]:
    """``marker_id``, ``x``, ``y`` and ``yaw`` (0 when absent) of a box or cube entry, checked
    in that order, as keyword arguments of BoxSpec / CubeSpec (``marker_id``, ``x_m``,
    ``y_m``, ``yaw_rad``)."""
    return dict(marker_id=_integer(f"{where}.marker_id", entry["marker_id"]),
                x_m=_number(f"{where}.x", entry["x"]), y_m=_number(f"{where}.y", entry["y"]),
                yaw_rad=_number(f"{where}.yaw", entry.get("yaw", 0.0)))


def scene_from_dict(d: dict, source: str = "<dict>") -> Scene:
    """Build and validate a Scene from the parsed YAML schema (spec.md, "Scene files").

    Args:
        d: the mapping read from a scene file.
        source: where it came from, used as the prefix of error messages and, when ``d``
            has no ``name``, for the scene name (the file's stem).

    Raises:
        SceneError: unknown or missing keys, wrong types, or any rule of
        :func:`validate_scene`, as ``"<source>: <entry>: <problem>"``.
    """
    try:
        return _scene_from_dict(d, source)
    except SceneError as error:
        raise SceneError(f"{source}: {error}") from None


def _scene_from_dict(d: dict, source: str) -> Scene:
    _check_keys("scene", d, _TOP_KEYS)
    if "name" in d:
        name = d["name"]
        if not isinstance(name, str) or not name.strip():
            raise SceneError(f"name: must be a non-empty string, got {name!r}")
    else:
        name = Path(source).stem if not source.startswith("<") else "scene"
    dictionary = d["dictionary"]
    if not isinstance(dictionary, str):
        raise SceneError(f"dictionary: expected a name like DICT_4X4_50, got {dictionary!r}")
    aruco_dictionary_size(dictionary)  # refuse an unknown dictionary before anything else

    cube = _check_keys("cube", d["cube"], _CUBE_KEYS)
    cube_size = _number("cube.size", cube["size"])
    cube_marker_size = _number("cube.marker_size", cube["marker_size"])
    cube_mass = (_number("cube.mass", cube["mass"]) if "mass" in cube
                 else default_cube_mass(cube_size))

    box = _check_keys("box", d["box"], _BOX_KEYS)
    inner = _vector("box.inner_size", box["inner_size"], 2)
    wall_height = _number("box.wall_height", box["wall_height"])
    box_marker_size = _number("box.marker_size", box["marker_size"])
    wall_thickness = (_number("box.wall_thickness", box["wall_thickness"])
                      if "wall_thickness" in box else DEFAULT_BOX_WALL_THICKNESS_M)

    raw_ids = d["box_marker_ids"]
    if not isinstance(raw_ids, list):
        raise SceneError(f"box_marker_ids: expected a list of marker ids, got {raw_ids!r}")
    box_ids = tuple(_integer(f"box_marker_ids[{i}]", v) for i, v in enumerate(raw_ids))

    camera = _camera_from_dict(d.get("camera", {}))

    boxes = [BoxSpec(**_id_and_pose(where, entry))
             for _, where, entry in _entries(d, "boxes", _BOX_ENTRY_KEYS, "marker_id, x, y, yaw")]

    cubes = []
    for i, where, entry in _entries(d, "cubes", _CUBE_ENTRY_KEYS, "marker_id, x, y, yaw, layer"):
        cube_name = entry.get("name", default_cube_name(i, len(d["cubes"])))
        if not isinstance(cube_name, str) or not cube_name.strip():
            raise SceneError(f"{where}.name: must be a non-empty string, got {cube_name!r}")
        layer = _integer(f"{where}.layer", entry.get("layer", 0))
        if layer < 0:
            raise SceneError(f"{where}.layer: must be >= 0 (0 is on the table), got {layer}")
        cubes.append(CubeSpec(name=cube_name, layer=layer, **_id_and_pose(where, entry)))

    scene = Scene(name=name, dictionary=dictionary, cube_size_m=cube_size,
                  cube_marker_size_m=cube_marker_size, cube_mass_kg=cube_mass,
                  box_inner_size_m=(inner[0], inner[1]), box_wall_height_m=wall_height,
                  box_wall_thickness_m=wall_thickness, box_marker_size_m=box_marker_size,
                  box_marker_ids=box_ids, boxes=tuple(boxes), cubes=tuple(cubes),
                  camera=camera)
    validate_scene(scene)
    return scene


def _camera_from_dict(raw: Any) -> CameraSpec:
    _check_keys("camera", raw, _CAMERA_KEYS)
    default = DEFAULT_CAMERA
    position = (_vector("camera.position", raw["position"], 3) if "position" in raw
                else default.position_m)
    look_at = (_vector("camera.look_at", raw["look_at"], 3) if "look_at" in raw
               else default.look_at_m)
    width = _integer("camera.width", raw["width"]) if "width" in raw else default.width_px
    height = _integer("camera.height", raw["height"]) if "height" in raw else default.height_px
    fovy = _number("camera.fovy_deg", raw["fovy_deg"]) if "fovy_deg" in raw else default.fovy_deg
    return CameraSpec(position_m=(position[0], position[1], position[2]),
                      look_at_m=(look_at[0], look_at[1], look_at[2]), width_px=width,
                      height_px=height, fovy_deg=fovy)


def scene_to_dict(scene: Scene) -> dict:
    """The scene as a plain dict in the file schema, every optional key written out (cube
    ``name`` only when it differs from the default); ``scene_from_dict`` reads it back to
    an equal Scene."""
    count = len(scene.cubes)
    cubes = []
    for i, cube in enumerate(scene.cubes):
        entry: dict[str, Any] = {}
        if cube.name != default_cube_name(i, count):
            entry["name"] = cube.name
        entry.update(marker_id=int(cube.marker_id), x=float(cube.x_m), y=float(cube.y_m),
                     yaw=float(cube.yaw_rad), layer=int(cube.layer))
        cubes.append(entry)
    camera = scene.camera
    return {
        "name": scene.name,
        "dictionary": scene.dictionary,
        "cube": {"size": float(scene.cube_size_m), "marker_size": float(scene.cube_marker_size_m),
                 "mass": float(scene.cube_mass_kg)},
        "box": {"inner_size": [float(v) for v in scene.box_inner_size_m],
                "wall_height": float(scene.box_wall_height_m),
                "wall_thickness": float(scene.box_wall_thickness_m),
                "marker_size": float(scene.box_marker_size_m)},
        "box_marker_ids": [int(v) for v in scene.box_marker_ids],
        "camera": {"position": [float(v) for v in camera.position_m],
                   "look_at": [float(v) for v in camera.look_at_m],
                   "width": int(camera.width_px), "height": int(camera.height_px),
                   "fovy_deg": float(camera.fovy_deg)},
        "boxes": [{"marker_id": int(b.marker_id), "x": float(b.x_m), "y": float(b.y_m),
                   "yaw": float(b.yaw_rad)} for b in scene.boxes],
        "cubes": cubes,
    }


# ==========================================================================================
# YAML
# ==========================================================================================


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a mapping with the same key twice (PyYAML keeps the last)."""


def _construct_unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode,
                              deep: bool = False) -> dict:
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            mark = key_node.start_mark
            raise SceneError(f"line {mark.line + 1}: key {key!r} appears twice in one mapping")
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                                 _construct_unique_mapping)


class _Flow(dict):
    """A mapping written in YAML flow style, one line per cube or box, like spec.md."""


class _FlowList(list):
    """A short list written in YAML flow style: [0.14, 0.14]."""


class _SceneDumper(yaml.SafeDumper):
    pass


_SceneDumper.add_representer(
    _Flow, lambda dumper, data: dumper.represent_mapping("tag:yaml.org,2002:map", data.items(),
                                                          flow_style=True))
_SceneDumper.add_representer(
    _FlowList, lambda dumper, data: dumper.represent_sequence("tag:yaml.org,2002:seq", data,
                                                              flow_style=True))


def scene_to_yaml(scene: Scene) -> str:
    """The scene as YAML text in the layout of spec.md (one line per box and per cube)."""
    d = scene_to_dict(scene)
    d["cube"] = _Flow(d["cube"])
    d["box"] = _Flow({k: (_FlowList(v) if isinstance(v, list) else v)
                      for k, v in d["box"].items()})
    d["box_marker_ids"] = _FlowList(d["box_marker_ids"])
    d["camera"] = _Flow({k: (_FlowList(v) if isinstance(v, list) else v)
                         for k, v in d["camera"].items()})
    d["boxes"] = [_Flow(b) for b in d["boxes"]]
    d["cubes"] = [_Flow(c) for c in d["cubes"]]
    header = ("# cube_sorter scene (schema: shared/spec.md, \"Scene files\"); base_link, metres,"
              " radians\n")
    return header + yaml.dump(d, Dumper=_SceneDumper, sort_keys=False, width=100)


def read_yaml_mapping(path: Path, error: type[SceneError], what: str, keys: str, read_hint: str = "") -> dict:
    """The mapping in the YAML file ``path`` (a repeated key refused), for a ``what`` ("scene
    file", "cell file") whose top keys are ``keys``; otherwise ``error`` with one line that
    starts with the path (and line:column for a YAML syntax error). ``read_hint`` follows the
    message of a file that cannot be read."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read the {what}: {exc.strerror or exc}{read_hint}") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except SceneError as exc:
        raise error(f"{path}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f":{mark.line + 1}:{mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise error(f"{path}{where}: not valid YAML: {problem}") from None
    if not isinstance(data, dict):
        raise error(f"{path}: a {what} must hold a mapping ({keys})")
    return data


def load_scene(path: str | os.PathLike) -> Scene:
    """Read and validate a scene file.

    Raises:
        SceneError: the file cannot be read, is not YAML, or is no valid scene; the message
        starts with the path.
    """
    path = Path(path)
    data = read_yaml_mapping(path, SceneError, "scene file",
                             "name, dictionary, cube, box, box_marker_ids, boxes, cubes")
    return scene_from_dict(data, source=str(path))


def save_scene(scene: Scene, path: str | os.PathLike) -> None:
    """Validate ``scene`` and write it to ``path`` atomically (temporary file in the same
    directory, then ``os.replace``), so a reader never sees a half-written file."""
    validate_scene(scene)
    path = Path(path)
    text = scene_to_yaml(scene)
    write_text_atomic(path, text, make_parents=False)
