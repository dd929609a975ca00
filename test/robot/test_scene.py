"""Tests of cube_sorter_robot.scene, cube_sorter_robot.markers and scripts/make_scene.py.

No ROS: plain pytest. Run with src/cube_sorter_robot on PYTHONPATH (or the workspace sourced).
"""

from __future__ import annotations

import copy
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from cube_sorter_robot import scene as scene_module
from cube_sorter_robot.markers import (aruco_dictionary, box_marker_image, cube_face_image,
                                       face_layout, marker_face_image)
from cube_sorter_robot.scene import (
    BOX_TAB_THICKNESS_M, DEFAULT_CAMERA, RANDOM_BOX_CLEARANCE_M, RANDOM_BOX_RADIUS_M,
    RANDOM_CUBE_RADIUS_M, RANDOM_MAX_AZIMUTH_DEG, RANDOM_TALL_CUBE_MAX_RADIUS_M,
    SECTOR_HALF_ANGLE_DEG, SECTOR_RADIUS_M, BoxSpec, CameraSpec, CubeSpec, Scene, SceneError,
    box_footprints, box_marker_pose, cube_footprint, cube_nominally_reachable,
    cube_top_marker_pose, describe_scene, load_scene, random_scene, save_scene,
    scene_from_dict, scene_template, scene_to_dict, scene_to_yaml, validate_scene)

REPO = Path(__file__).resolve().parents[2]
SCENES = REPO / "config" / "scenes"
MAKE_SCENE = REPO / "scripts" / "make_scene.py"
SCENE_FILES = sorted(SCENES.glob("*.yaml"))


def raw(name: str = "default") -> dict:
    """The parsed YAML of a shipped scene, to mutate."""
    return yaml.safe_load((SCENES / f"{name}.yaml").read_text())


def minimal() -> dict:
    """A small valid scene dict: two boxes, a 2-stack and a loose cube."""
    return {
        "name": "t",
        "dictionary": "DICT_4X4_50",
        "cube": {"size": 0.04, "marker_size": 0.03},
        "box": {"inner_size": [0.14, 0.14], "wall_height": 0.05, "marker_size": 0.05},
        "box_marker_ids": [0, 1, 2, 3],
        "boxes": [{"marker_id": 0, "x": 0.33, "y": -0.33, "yaw": -math.pi / 2},
                  {"marker_id": 1, "x": 0.33, "y": 0.33, "yaw": math.pi / 2}],
        "cubes": [{"marker_id": 10, "x": 0.45, "y": 0.0, "yaw": 0.0},
                  {"marker_id": 11, "x": 0.45, "y": 0.0, "yaw": 0.0, "layer": 1},
                  {"marker_id": 10, "x": 0.40, "y": 0.12, "yaw": 0.3}],
    }


def refused(d: dict, *fragments: str) -> str:
    with pytest.raises(SceneError) as caught:
        scene_from_dict(d, source="case.yaml")
    message = str(caught.value)
    assert message.startswith("case.yaml: "), message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


# ------------------------------------------------------------------------------------------
# Shipped scene files
# ------------------------------------------------------------------------------------------


def test_the_three_scene_files_exist():
    names = {p.stem for p in SCENE_FILES}
    assert {"default", "small", "tall_stack"} <= names


@pytest.mark.parametrize("path", SCENE_FILES, ids=[p.stem for p in SCENE_FILES])
def test_every_scene_file_loads_and_validates(path):
    scene = load_scene(path)
    validate_scene(scene)
    assert scene.name == path.stem
    assert all(cube_nominally_reachable(scene, c) for c in scene.cubes)


def _stack_heights(scene: Scene) -> list[int]:
    """Height of every column standing on a layer-0 cube (cubes whose centres lie over it)."""
    heights = []
    for foot in (c for c in scene.cubes if c.layer == 0):
        rect = cube_footprint(scene, foot)
        above = [c for c in scene.cubes if scene_module._point_inside(rect, c.x_m, c.y_m, 0.0)]
        heights.append(1 + max(c.layer for c in above))
    return heights


def test_default_scene_meets_the_issue():
    scene = load_scene(SCENES / "default.yaml")
    assert scene.dictionary == "DICT_4X4_50"
    assert (scene.cube_size_m, scene.cube_marker_size_m) == (0.04, 0.03)
    assert scene.box_inner_size_m == (0.14, 0.14) and scene.box_wall_height_m == 0.05
    assert scene.box_marker_size_m == 0.05 and scene.box_marker_ids == (0, 1, 2, 3)
    assert sorted(b.marker_id for b in scene.boxes) == [0, 1, 2]
    assert len(scene.cubes) >= 12
    assert len({c.marker_id for c in scene.cubes}) == 3
    assert max(_stack_heights(scene)) >= 3
    assert scene.cube_mass_kg == pytest.approx(0.05)
    # touching neighbours in layer 0: centres one cube apart, so the grasp rule matters
    feet = [c for c in scene.cubes if c.layer == 0]
    touching = [(a.name, b.name) for i, a in enumerate(feet) for b in feet[:i]
                if math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) == pytest.approx(0.04, abs=1e-9)]
    assert len(touching) >= 3


def test_small_scene_meets_its_purpose():
    scene = load_scene(SCENES / "small.yaml")
    assert 4 <= len(scene.cubes) <= 5
    assert len({c.marker_id for c in scene.cubes}) == 2
    assert len(scene.boxes) == 2
    assert 2 <= max(_stack_heights(scene)) <= 3


def test_tall_stack_scene_has_a_reachable_ten_layer_tower():
    scene = load_scene(SCENES / "tall_stack.yaml")
    assert max(c.layer for c in scene.cubes) == 9
    tower = [c for c in scene.cubes if c.layer == 9][0]
    assert math.hypot(tower.x_m, tower.y_m) <= 0.50
    assert len(scene.cubes) >= 13


# ------------------------------------------------------------------------------------------
# Round trips and defaults
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", SCENE_FILES, ids=[p.stem for p in SCENE_FILES])
def test_round_trip_dict_scene_dict(path):
    scene = load_scene(path)
    d = scene_to_dict(scene)
    again = scene_from_dict(copy.deepcopy(d))
    assert again == scene
    assert scene_to_dict(again) == d
    assert scene_from_dict(yaml.safe_load(scene_to_yaml(scene))) == scene


def test_save_and_load_round_trip_atomically(tmp_path):
    scene = random_scene(12, seed=5, max_layers=4)
    target = tmp_path / "r.yaml"
    target.write_text("old content\n")
    save_scene(scene, target)
    assert load_scene(target) == scene
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.yaml"]  # no temporary left


def test_save_refuses_an_invalid_scene_and_keeps_the_file(tmp_path):
    scene = load_scene(SCENES / "small.yaml")
    bad = replace(scene, cubes=scene.cubes + (replace(scene.cubes[0], name="extra"),))
    target = tmp_path / "s.yaml"
    target.write_text("keep\n")
    with pytest.raises(SceneError, match="overlaps"):
        save_scene(bad, target)
    assert target.read_text() == "keep\n"


def test_defaults_for_optional_keys():
    d = minimal()
    d["cube"] = {"size": 0.05, "marker_size": 0.04}
    d["cubes"][0].pop("yaw")
    scene = scene_from_dict(d)
    assert scene.cube_mass_kg == pytest.approx(0.05 * (0.05 / 0.04) ** 3)
    assert scene.box_wall_thickness_m == 0.005
    assert scene.camera == DEFAULT_CAMERA
    assert [c.name for c in scene.cubes] == ["cube_00", "cube_01", "cube_02"]
    assert [c.layer for c in scene.cubes] == [0, 1, 0]
    assert scene.cubes[0].yaw_rad == 0.0
    assert scene.box_outer_size_m == pytest.approx((0.15, 0.15))
    np.testing.assert_allclose(scene.cube_center(scene.cubes[1]), [0.45, 0.0, 0.075])


def test_optional_keys_are_read():
    d = minimal()
    d["cube"]["mass"] = 0.07
    d["box"]["wall_thickness"] = 0.004
    d["camera"] = {"position": [0.5, 0.1, 1.4], "fovy_deg": 50.0}
    d["cubes"][2]["name"] = "loose"
    scene = scene_from_dict(d)
    assert scene.cube_mass_kg == 0.07 and scene.box_wall_thickness_m == 0.004
    assert scene.camera.position_m == (0.5, 0.1, 1.4) and scene.camera.fovy_deg == 50.0
    assert scene.camera.look_at_m == DEFAULT_CAMERA.look_at_m
    assert scene.cube("loose").marker_id == 10
    assert scene_to_dict(scene)["cubes"][2]["name"] == "loose"
    assert "name" not in scene_to_dict(scene)["cubes"][0]


def test_name_defaults_to_the_file_stem(tmp_path):
    d = minimal()
    del d["name"]
    path = tmp_path / "my_scene.yaml"
    path.write_text(yaml.safe_dump(d))
    assert load_scene(path).name == "my_scene"


# ------------------------------------------------------------------------------------------
# Validation: each rule, with the entry named
# ------------------------------------------------------------------------------------------


def test_minimal_is_valid():
    scene_from_dict(minimal())


def test_unknown_keys_are_typos():
    d = minimal()
    d["cubez"] = []
    refused(d, "scene: unknown key 'cubez'")
    d = minimal()
    d["cubes"][2]["lyaer"] = 1
    refused(d, "cubes[2]: unknown key 'lyaer'")
    d = minimal()
    d["cube"]["marker"] = 0.03
    refused(d, "cube: unknown key 'marker'")
    d = minimal()
    d["camera"] = {"fov": 40}
    refused(d, "camera: unknown key 'fov'")
    d = minimal()
    d["boxes"][1]["z"] = 0.0
    refused(d, "boxes[1]: unknown key 'z'")


@pytest.mark.parametrize("path, key", [((), "dictionary"), ((), "cubes"), (("cube",), "size"),
                                       (("box",), "wall_height"), (("cubes", 1), "x"),
                                       (("boxes", 0), "marker_id")])
def test_missing_required_keys(path, key):
    d = minimal()
    target = d
    for step in path:
        target = target[step]
    del target[key]
    refused(d, f"missing required key {key!r}")


@pytest.mark.parametrize("mutate, fragments", [
    (lambda d: d["cubes"][1].update(x="abc"), ("cubes[1].x", "expected a number")),
    (lambda d: d["cubes"][1].update(x="4.5e-1"), ("cubes[1].x",)),
    (lambda d: d["cube"].update(size="4e-2"), ("cube.size", "write 4.0e-2")),
    (lambda d: d["cubes"][0].update(marker_id=10.5), ("cubes[0].marker_id", "whole number")),
    (lambda d: d["cubes"][0].update(layer=True), ("cubes[0].layer", "whole number")),
    (lambda d: d["cubes"][0].update(layer=-1), ("cubes[0].layer", ">= 0")),
    (lambda d: d["cubes"][2].update(yaw=float("nan")), ("cubes[2].yaw", "finite")),
    (lambda d: d.update(cubes={"marker_id": 10}), ("cubes: expected a list",)),
    (lambda d: d.update(box_marker_ids="0 1 2"), ("box_marker_ids: expected a list",)),
    (lambda d: d["box"].update(inner_size=[0.14]), ("box.inner_size", "2 numbers")),
    (lambda d: d.update(camera={"position": [0, 0]}), ("camera.position", "3 numbers")),
    (lambda d: d.update(camera={"width": 19.5}), ("camera.width", "whole number")),
    (lambda d: d.update(dictionary=4), ("dictionary", "DICT_4X4_50")),
    (lambda d: d.update(name=""), ("name",)),
])
def test_wrong_types(mutate, fragments):
    d = minimal()
    mutate(d)
    refused(d, *fragments)


def test_dictionary_must_be_predefined():
    d = minimal()
    d["dictionary"] = "DICT_4X4_51"
    refused(d, "dictionary: 'DICT_4X4_51' is not a cv2.aruco predefined dictionary",
            "DICT_4X4_50")
    d["dictionary"] = "getPredefinedDictionary"
    refused(d, "not a cv2.aruco predefined dictionary")


def test_a_larger_dictionary_allows_larger_ids():
    d = minimal()
    d["cubes"][2]["marker_id"] = 60
    refused(d, "cubes[2] (cube_02, id 60)", "DICT_4X4_50 (0..49)")
    d["dictionary"] = "DICT_5X5_100"
    scene_from_dict(d)


def test_box_ids_within_the_dictionary():
    d = minimal()
    d["box_marker_ids"] = [0, 1, 50]
    refused(d, "box_marker_ids[2]: 50 is not a marker id of DICT_4X4_50")


def test_cube_id_among_box_ids():
    d = minimal()
    d["cubes"][1]["marker_id"] = 3
    refused(d, "cubes[1] (cube_01, id 3): marker id 3 is a box id")


def test_box_id_not_in_box_marker_ids():
    d = minimal()
    d["boxes"][1]["marker_id"] = 7
    refused(d, "boxes[1] (id 7): marker id 7 is not in box_marker_ids [0, 1, 2, 3]")


def test_duplicate_box_ids():
    d = minimal()
    d["boxes"][1]["marker_id"] = 0
    refused(d, "boxes[1] (id 0): marker id 0 is already used by boxes[0]")
    d = minimal()
    d["box_marker_ids"] = [0, 1, 1]
    refused(d, "box_marker_ids: id 1 is listed twice")


def test_duplicate_cube_names():
    d = minimal()
    d["cubes"][2]["name"] = "cube_00"
    refused(d, "cubes[2] (cube_00, id 10): name 'cube_00' is already used by cubes[0]")


@pytest.mark.parametrize("key, value, fragment", [
    (("cube", "marker_size"), 0.04, "cube.marker_size: 0.04 m must be smaller than cube.size"),
    (("cube", "marker_size"), 0.05, "cube.marker_size"),
    (("cube", "size"), -0.04, "cube.size: must be a positive"),
    (("cube", "mass"), 0.0, "cube.mass: must be a positive"),
    (("box", "inner_size"), [0.14, 0.04], "box.inner_size: [0.14, 0.04] m cannot hold a cube"),
    (("box", "wall_height"), 0.0, "box.wall_height"),
])
def test_dimensions(key, value, fragment):
    d = minimal()
    d[key[0]][key[1]] = value
    refused(d, fragment)


def test_camera_values():
    for camera, fragment in (({"fovy_deg": 0.0}, "camera.fovy_deg"),
                             ({"fovy_deg": 180.0}, "camera.fovy_deg"),
                             ({"height": 0}, "camera.height"),
                             ({"position": [0.4, 0.0, 0.0]}, "camera.look_at")):
        d = minimal()
        d["camera"] = camera
        refused(d, fragment)


def test_overlapping_cubes_in_one_layer():
    d = minimal()
    d["cubes"].append({"marker_id": 12, "x": 0.42, "y": 0.13, "yaw": 0.0})
    refused(d, "cubes[3] (cube_03, id 12): overlaps cubes[2] (cube_02, id 10) in layer 0")


def test_overlap_uses_the_rotated_footprints():
    # side by side, 41 mm apart: free when aligned (bounding circles overlap, SAT separates)
    d = minimal()
    d["cubes"].append({"marker_id": 12, "x": 0.491, "y": 0.0, "yaw": 0.0})
    scene_from_dict(d)
    # touching exactly is allowed
    d["cubes"][3]["x"] = 0.49
    scene_from_dict(d)
    # turned by 45 deg, its corner reaches 28 mm towards the neighbour: overlap
    d["cubes"][3].update(x=0.491, yaw=math.pi / 4)
    refused(d, "cubes[3] (cube_03, id 12): overlaps cubes[0]")
    # turned, but far enough apart (20 mm + 28.3 mm < 48.5 mm)
    d["cubes"][3]["x"] = 0.4985
    scene_from_dict(d)


def test_cubes_in_different_layers_do_not_overlap():
    d = minimal()  # cubes[1] stands right on cubes[0]: same footprint, other layer
    scene_from_dict(d)


def test_stacked_cube_needs_a_cube_below():
    d = minimal()
    d["cubes"][2]["layer"] = 1
    refused(d, "cubes[2] (cube_02, id 10): nothing holds it up in layer 1")
    d = minimal()
    d["cubes"][1]["layer"] = 2  # a gap: layer 2 over a layer-0 cube
    refused(d, "cubes[1] (cube_01, id 11): nothing holds it up in layer 2")
    d = minimal()
    d["cubes"][1]["x"] = 0.45 + 0.0195  # centre 0.5 mm inside the edge: not within margin
    refused(d, "cubes[1] (cube_01, id 11): nothing holds it up")
    d["cubes"][1]["x"] = 0.45 + 0.018  # offset by 18 mm: still rests on it
    scene_from_dict(d)


def test_support_checks_the_rotated_footprint():
    d = minimal()
    d["cubes"][0]["yaw"] = math.pi / 4
    # (18, 18) mm off the centre: inside an aligned square, outside the one turned by 45 deg
    d["cubes"][1].update(x=0.45 + 0.018, y=0.018)
    refused(d, "cubes[1] (cube_01, id 11): nothing holds it up")
    d["cubes"][0]["yaw"] = 0.0
    scene_from_dict(d)


def test_cube_overlapping_a_box():
    d = minimal()
    d["cubes"][2].update(x=0.33, y=0.33)  # inside box 1
    refused(d, "cubes[2] (cube_02, id 10): overlaps boxes[1] (id 1)")
    d = minimal()
    d["cubes"][2].update(x=0.33 + 0.094, y=0.33)  # across box 1's +x wall
    refused(d, "cubes[2] (cube_02, id 10): overlaps boxes[1] (id 1)")
    d = minimal()
    d["cubes"][2].update(x=0.33, y=0.22)  # on box 1's marker tab
    refused(d, "overlaps boxes[1] (id 1)", "marker tab")


def test_boxes_overlapping():
    d = minimal()
    d["boxes"][1].update(x=0.33, y=-0.20)
    refused(d, "boxes[1] (id 1): overlaps boxes[0] (id 0)")


@pytest.mark.parametrize("x, y, fragment", [
    (0.78, 0.0, "outside the workspace sector"),        # corner at 0.80 + 0.02
    (0.25, 0.45, "outside the workspace sector"),       # azimuth 61 deg
    (-0.10, 0.40, "outside the workspace sector"),      # behind the robot
    (0.12, 0.0, "inside the robot's base"),
    (0.40, 0.83, "off the table"),
])
def test_cube_outside_the_workspace(x, y, fragment):
    d = minimal()
    d["cubes"][2].update(x=x, y=y)
    refused(d, "cubes[2] (cube_02, id 10): its corner" if "base" not in fragment
            else "cubes[2] (cube_02, id 10): it comes within", fragment)


def test_box_outside_the_workspace():
    d = minimal()
    d["boxes"][0].update(x=0.70, y=-0.30)
    refused(d, "boxes[0] (id 0):", "outside the workspace sector")


def test_out_of_reach_but_in_the_sector_is_allowed():
    d = minimal()
    d["cubes"][2].update(x=0.72, y=0.10)  # radius 0.73: beyond reach, inside the sector
    scene = scene_from_dict(d)
    assert not cube_nominally_reachable(scene, scene.cubes[2])
    assert "cube_02" in describe_scene(scene)


def test_box_marker_hidden_by_its_own_wall():
    d = minimal()
    d["boxes"][0]["yaw"] = math.pi / 2  # tab on the far side from the camera
    refused(d, "boxes[0] (id 0): its marker is hidden from the camera by its own walls")


def test_box_marker_hidden_by_a_tower():
    d = minimal()
    d["cubes"] = [{"marker_id": 10, "x": 0.345, "y": -0.16, "yaw": 0.0, "layer": k}
                  for k in range(10)]
    refused(d, "boxes[0] (id 0): its marker is hidden from the camera by cubes[")
    d["cubes"] = d["cubes"][:2]  # a low stack there hides nothing
    scene_from_dict(d)


def test_box_marker_out_of_view():
    d = minimal()
    d["camera"] = {"position": [0.4, 0.0, 1.3], "look_at": [0.4, 0.6, 1.0]}
    refused(d, "boxes[0] (id 0): its marker is outside the camera's image")


def test_cubes_need_a_box():
    d = minimal()
    d["boxes"] = []
    refused(d, "boxes: the scene has cubes but no box")
    d["cubes"] = []
    scene_from_dict(d)


def test_scene_built_from_dataclasses():
    scene = replace(scene_template("code"),
                    boxes=(BoxSpec(marker_id=1, x_m=0.33, y_m=0.33, yaw_rad=math.pi / 2),),
                    cubes=(CubeSpec("a", 10, 0.45, 0.0, 0.0, 0),
                           CubeSpec("b", 11, 0.45, 0.0, 0.1, 1)))
    validate_scene(scene)
    np.testing.assert_allclose(scene.cube_center(scene.cube("b")), [0.45, 0.0, 0.06])
    assert scene.box(1).y_m == 0.33
    with pytest.raises(KeyError):
        scene.box(0)
    assert scene_from_dict(scene_to_dict(scene)) == scene


def test_validate_scene_checks_dataclasses_built_in_code():
    scene = scene_from_dict(minimal())
    bad = replace(scene, cubes=(replace(scene.cubes[0], marker_id=1),) + scene.cubes[1:])
    with pytest.raises(SceneError, match=r"^cubes\[0\] \(cube_00, id 1\): marker id 1 is a box"):
        validate_scene(bad)
    with pytest.raises(SceneError, match="cube.size"):
        validate_scene(replace(scene, cube_size_m=float("inf")))
    assert isinstance(SceneError("x"), ValueError)


def test_file_errors(tmp_path):
    with pytest.raises(SceneError, match="cannot read the scene file"):
        load_scene(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ncubes: [\n")
    with pytest.raises(SceneError, match=r"bad\.yaml:\d+:\d+: not valid YAML"):
        load_scene(bad)
    bad.write_text("- just\n- a list\n")
    with pytest.raises(SceneError, match="must hold a mapping"):
        load_scene(bad)
    text = (SCENES / "small.yaml").read_text().replace("name: small",
                                                       "name: small\ndictionary: DICT_5X5_50")
    bad.write_text(text)
    with pytest.raises(SceneError, match="key 'dictionary' appears twice"):
        load_scene(bad)


# ------------------------------------------------------------------------------------------
# Poses and the camera
# ------------------------------------------------------------------------------------------


def test_box_marker_pose_is_on_the_tab_outside_the_box():
    scene = load_scene(SCENES / "default.yaml")
    for box in scene.boxes:
        position, rotation = box_marker_pose(scene, box)
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(rotation[:, 2], [0, 0, 1], atol=1e-12)
        np.testing.assert_allclose(rotation[:, 0],
                                   [math.cos(box.yaw_rad), math.sin(box.yaw_rad), 0])
        assert position[2] == pytest.approx(BOX_TAB_THICKNESS_M)
        local = rotation.T @ (position - np.array([box.x_m, box.y_m, 0.0]))
        # centre on the local -x side, beyond the outer wall by half a tab
        assert local[0] == pytest.approx(-(0.075 + scene.box_tab_size_m / 2))
        assert local[1] == pytest.approx(0.0, abs=1e-12)
        # the whole marker square lies outside the walls: no cube put into the box covers it
        walls, tab = box_footprints(scene, box)
        marker = scene_module.Footprint(position[0], position[1], scene.box_marker_size_m / 2,
                                    scene.box_marker_size_m / 2, box.yaw_rad)
        assert not scene_module._rects_overlap(marker, walls.grown(0.005))
        assert all(scene_module._point_inside(tab, cx, cy, 0.0) for cx, cy in marker.corners())


def test_cube_top_marker_pose():
    scene = load_scene(SCENES / "small.yaml")
    cube = scene.cubes[2]
    position, rotation = cube_top_marker_pose(scene, cube)
    np.testing.assert_allclose(position, [cube.x_m, cube.y_m, 0.12])
    np.testing.assert_allclose(rotation[:, 0], [math.cos(cube.yaw_rad), math.sin(cube.yaw_rad), 0])


def _sector_points(z: float, r_min: float = 0.0, r_max: float = SECTOR_RADIUS_M) -> np.ndarray:
    points = []
    limit = math.radians(SECTOR_HALF_ANGLE_DEG)
    for radius in np.linspace(r_min, r_max, 41):
        for azimuth in np.linspace(-limit, limit, 61):
            points.append((radius * math.cos(azimuth), radius * math.sin(azimuth), z))
    return np.array(points)


def test_default_camera_sees_the_whole_sector():
    camera = DEFAULT_CAMERA
    corners = np.array([(0, 0, 0),
                        (SECTOR_RADIUS_M * math.cos(math.radians(60)),
                         SECTOR_RADIUS_M * math.sin(math.radians(60)), 0),
                        (SECTOR_RADIUS_M * math.cos(math.radians(60)),
                         -SECTOR_RADIUS_M * math.sin(math.radians(60)), 0),
                        (SECTOR_RADIUS_M, 0, 0)], dtype=float)
    assert camera.sees(corners, margin_px=50).all()
    assert camera.sees(_sector_points(0.0), margin_px=50).all()
    # the top faces of 10-layer towers anywhere the arm reaches
    assert camera.sees(_sector_points(0.40, 0.33, 0.62), margin_px=10).all()


def test_camera_sees_little_outside_the_sector():
    """Not a wide-angle camera that would make markers tiny: 1.5 m of table is out of view."""
    assert not DEFAULT_CAMERA.sees(np.array([[1.5, 0.0, 0.0]])).any()
    assert not DEFAULT_CAMERA.sees(np.array([[0.4, 1.2, 0.0]])).any()


def test_pinhole_model_by_hand():
    camera = DEFAULT_CAMERA
    rotation = camera.R_base_optical()
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    view = np.subtract(camera.look_at_m, camera.position_m)
    np.testing.assert_allclose(rotation[:, 2], view / np.linalg.norm(view))
    uv, depth = camera.project(camera.look_at_m)
    np.testing.assert_allclose(uv[0], [959.5, 599.5])
    assert depth[0] == pytest.approx(np.linalg.norm(view))
    # a point 1 m to the robot's left at the look-at depth lands right of centre by f px
    focal = 600.0 / math.tan(math.radians(22.5))
    assert camera.focal_length_px() == pytest.approx(focal)
    side = np.array(camera.look_at_m) + rotation[:, 0] * 0.1
    uv, _ = camera.project(side)
    assert uv[0, 0] - 959.5 == pytest.approx(focal * 0.1 / np.linalg.norm(view))
    assert rotation[1, 0] == pytest.approx(1.0)  # image right is base +y


def test_straight_down_camera_has_base_x_up():
    camera = CameraSpec((0.4, 0.0, 1.3), (0.4, 0.0, 0.0), 640, 480, 60.0)
    rotation = camera.R_base_optical()
    np.testing.assert_allclose(rotation[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(rotation[:, 1], [-1, 0, 0], atol=1e-12)  # image down = -x
    np.testing.assert_allclose(rotation[:, 0], [0, -1, 0], atol=1e-12)


# ------------------------------------------------------------------------------------------
# Random scenes
# ------------------------------------------------------------------------------------------


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    t = min(max(float((p - a) @ (b - a)) / float((b - a) @ (b - a)), 0.0), 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def _polygon_gap(first: np.ndarray, second: np.ndarray) -> float:
    """Euclidean gap between two disjoint convex polygons (corner arrays, shape (4, 2))."""
    best = math.inf
    for points, polygon in ((first, second), (second, first)):
        for p in points:
            for i in range(len(polygon)):
                best = min(best, _point_segment_distance(p, polygon[i],
                                                         polygon[(i + 1) % len(polygon)]))
    return best


def _random_arguments(seed: int) -> dict:
    return {"n_cubes": 4 + seed % 17, "seed": seed, "max_layers": 1 + (seed * 7) % 10,
            "n_ids": 1 + seed % 4, "n_boxes": 1 + (seed // 3) % 3}


def _check_random(scene: Scene, args: dict) -> None:
    validate_scene(scene)
    n, layers = args["n_cubes"], args["max_layers"]
    assert len(scene.cubes) == n and len(scene.boxes) == args["n_boxes"]
    assert max(c.layer for c in scene.cubes) == min(layers, n) - 1
    assert len({c.marker_id for c in scene.cubes}) == min(args["n_ids"], n)
    assert not {c.marker_id for c in scene.cubes} & set(scene.box_marker_ids)
    tall = {(c.x_m, c.y_m) for c in scene.cubes if c.layer > 6}
    for cube in scene.cubes:
        radius = math.hypot(cube.x_m, cube.y_m)
        assert RANDOM_CUBE_RADIUS_M[0] <= radius <= RANDOM_CUBE_RADIUS_M[1]
        assert abs(math.degrees(math.atan2(cube.y_m, cube.x_m))) <= RANDOM_MAX_AZIMUTH_DEG
        assert cube_nominally_reachable(scene, cube)
        footprint = cube_footprint(scene, cube)
        for box in scene.boxes:
            for rect in box_footprints(scene, box):
                assert _polygon_gap(footprint.corners(), rect.corners()) \
                    >= RANDOM_BOX_CLEARANCE_M - 1e-4
    for x, y in tall:
        assert math.hypot(x, y) <= RANDOM_TALL_CUBE_MAX_RADIUS_M
    for box in scene.boxes:
        assert RANDOM_BOX_RADIUS_M[0] <= math.hypot(box.x_m, box.y_m) <= RANDOM_BOX_RADIUS_M[1]


def test_random_scenes_over_200_seeds_are_valid():
    for seed in range(200):
        args = _random_arguments(seed)
        _check_random(random_scene(**args), args)


def test_random_scene_is_deterministic():
    for seed in (0, 7, 123):
        assert random_scene(15, seed, 5) == random_scene(15, seed, 5)
    assert random_scene(15, 1, 5) != random_scene(15, 2, 5)


def test_random_scene_makes_tall_towers_and_neighbours():
    scene = random_scene(20, 11, 10)
    assert max(c.layer for c in scene.cubes) == 9
    close_pairs = 0
    for seed in range(10):
        feet = [c for c in random_scene(16, seed, 2).cubes if c.layer == 0]
        close_pairs += sum(1 for i, a in enumerate(feet) for b in feet[:i]
                           if math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) < 0.055)
    assert close_pairs >= 10, "random scenes should have close neighbours for the grasp rule"


def test_random_scene_uses_the_base(tmp_path):
    base = replace(scene_template(), dictionary="DICT_6X6_250", cube_size_m=0.05,
                   cube_marker_size_m=0.04, cube_mass_kg=0.1, box_marker_ids=(5, 6, 7))
    scene = random_scene(10, 3, 3, n_ids=2, n_boxes=2, base=base)
    assert scene.dictionary == "DICT_6X6_250" and scene.cube_size_m == 0.05
    assert sorted(b.marker_id for b in scene.boxes) == [5, 6]
    assert {c.marker_id for c in scene.cubes} == {10, 11}
    save_scene(scene, tmp_path / "b.yaml")
    assert load_scene(tmp_path / "b.yaml") == scene


def test_random_scene_with_no_cubes():
    scene = random_scene(0, 1, 1)
    assert scene.cubes == () and len(scene.boxes) == 3


@pytest.mark.parametrize("kwargs, fragment", [
    ({"n_cubes": 200, "seed": 1, "max_layers": 1}, "use fewer cubes"),
    ({"n_cubes": -1, "seed": 1, "max_layers": 1}, "n_cubes must be"),
    ({"n_cubes": 5, "seed": -1, "max_layers": 1}, "seed must be"),
    ({"n_cubes": 5, "seed": 1, "max_layers": 0}, "max_layers must be"),
    ({"n_cubes": 5, "seed": 1, "max_layers": 2.5}, "max_layers must be"),
    ({"n_cubes": 5, "seed": 1, "max_layers": 2, "n_boxes": 5}, "n_boxes 5 exceeds"),
    ({"n_cubes": 5, "seed": 1, "max_layers": 2, "n_ids": 47}, "n_ids 47 exceeds"),
])
def test_random_scene_refuses_the_impossible(kwargs, fragment):
    with pytest.raises(SceneError, match=fragment):
        random_scene(**kwargs)


# ------------------------------------------------------------------------------------------
# Marker textures
# ------------------------------------------------------------------------------------------


def _detect(image: np.ndarray, dictionary: str) -> tuple[list[int], list[np.ndarray]]:
    canvas = cv2.copyMakeBorder(image, 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255)
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(dictionary),
                                       cv2.aruco.DetectorParameters())
    corners, ids, _ = detector.detectMarkers(canvas)
    return ([] if ids is None else [int(i) for i in ids.ravel()]), list(corners)


@pytest.mark.parametrize("marker_id", [10, 11, 12, 49])
def test_cube_face_texture_is_detected_with_its_id(marker_id):
    scene = load_scene(SCENES / "default.yaml")
    image = cube_face_image(scene, marker_id)
    assert image.dtype == np.uint8 and image.ndim == 2 and image.shape[0] == image.shape[1]
    assert image.shape[0] >= 256
    ids, corners = _detect(image, scene.dictionary)
    assert ids == [marker_id]
    # the marker spans marker_size / face size of the side (within a pixel)
    span = corners[0][0][:, 0].max() - corners[0][0][:, 0].min() + 1
    assert span / image.shape[0] == pytest.approx(scene.cube_marker_size_m / scene.cube_size_m,
                                                  abs=1.5 / image.shape[0])
    # a white border all round
    assert image[0].min() == 255 and image[-1].min() == 255
    assert image[:, 0].min() == 255 and image[:, -1].min() == 255


@pytest.mark.parametrize("marker_id", [0, 1, 2, 3])
def test_box_marker_texture_is_detected_with_its_id(marker_id):
    scene = load_scene(SCENES / "default.yaml")
    image = box_marker_image(scene, marker_id)
    ids, _ = _detect(image, scene.dictionary)
    assert ids == [marker_id]
    marker_px, border_px = face_layout(scene.dictionary, scene.box_tab_size_m,
                                       scene.box_marker_size_m)
    assert image.shape == (marker_px + 2 * border_px,) * 2
    assert marker_px / image.shape[0] == pytest.approx(scene.box_marker_size_m
                                                       / scene.box_tab_size_m)


@pytest.mark.parametrize("dictionary, marker_id", [("DICT_6X6_250", 200),
                                                   ("DICT_APRILTAG_36h11", 7),
                                                   ("DICT_5X5_50", 0)])
def test_other_dictionaries(dictionary, marker_id):
    image = marker_face_image(dictionary, marker_id, 0.05, 0.035, min_face_px=300)
    assert image.shape[0] >= 300
    assert _detect(image, dictionary)[0] == [marker_id]


def test_face_layout_is_exact_when_possible():
    marker_px, border_px = face_layout("DICT_4X4_50", 0.04, 0.03)
    assert marker_px % 6 == 0
    assert marker_px / (marker_px + 2 * border_px) == 0.75


def test_marker_errors():
    with pytest.raises(ValueError, match="DICT_4X4_50 \\(0..49\\)"):
        marker_face_image("DICT_4X4_50", 50, 0.04, 0.03)
    with pytest.raises(ValueError, match="not a cv2.aruco predefined dictionary"):
        marker_face_image("DICT_9X9_1", 1, 0.04, 0.03)
    with pytest.raises(ValueError, match="marker_size_m"):
        marker_face_image("DICT_4X4_50", 1, 0.04, 0.04)


# ------------------------------------------------------------------------------------------
# scripts/make_scene.py as a user runs it
# ------------------------------------------------------------------------------------------


def run_make_scene(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([sys.executable, str(MAKE_SCENE), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_cli_random_then_check(tmp_path):
    out = tmp_path / "r.yaml"
    made = run_make_scene("--random", "9", "--seed", "4", "--layers", "3", "--ids", "2",
                          "--out", str(out), cwd=tmp_path)
    assert made.returncode == 0, made.stderr
    scene = load_scene(out)
    assert len(scene.cubes) == 9 and len({c.marker_id for c in scene.cubes}) == 2
    assert scene == random_scene(9, 4, 3, n_ids=2)
    checked = run_make_scene("--check", str(out), cwd=tmp_path)
    assert checked.returncode == 0, checked.stderr
    assert "valid" in checked.stdout and "cubes: 9" in checked.stdout


def test_cli_writes_yaml_to_stdout_deterministically(tmp_path):
    first = run_make_scene("--random", "6", "--seed", "2", cwd=tmp_path)
    second = run_make_scene("--random", "6", "--seed", "2", cwd=tmp_path)
    assert first.returncode == 0 and first.stdout == second.stdout
    assert scene_from_dict(yaml.safe_load(first.stdout)) == random_scene(6, 2, 3)


@pytest.mark.parametrize("args, fragment, code", [
    (("--random", "-2"), "--random", 2),
    (("--random", "five"), "--random", 2),
    ((), "required", 2),
    (("--check", "nowhere.yaml"), "cannot read", 1),
    (("--random", "300", "--layers", "1"), "use fewer cubes", 1),
    (("--random", "4", "--boxes", "9"), "n_boxes", 1),
    (("--random", "4", "--out", "no/such/dir/x.yaml"), "cannot write", 1),
])
def test_cli_bad_input_gives_one_line_and_no_traceback(tmp_path, args, fragment, code):
    result = run_make_scene(*args, cwd=tmp_path)
    assert result.returncode == code
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], result.stderr


def test_cli_check_names_the_bad_entry(tmp_path):
    d = minimal()
    d["cubes"][2]["layer"] = 1
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(d))
    result = run_make_scene("--check", str(path), cwd=tmp_path)
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "cubes[2] (cube_02, id 10): nothing holds it up" in result.stderr
