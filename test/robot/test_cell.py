"""The cell file (cube_sorter_robot.cell): config/cell.yaml matches the default scene's cell, a
scene's cell part has no positions, files round-trip, and a bad file is one line naming the key."""
from __future__ import annotations

import dataclasses
import os

import pytest

from cube_sorter_robot.cell import Cell, CellError, cell_of_scene, load_cell, save_cell
from cube_sorter_robot.scene import load_scene

GOOD = """name: lab
dictionary: DICT_4X4_50
cube: {size: 0.04, marker_size: 0.03}
box: {inner_size: [0.14, 0.14], wall_height: 0.05, wall_thickness: 0.005, marker_size: 0.05}
box_marker_ids: [0, 1, 2, 3]
camera_info_file: calib/info.yaml
hand_eye_file: /abs/hand_eye.yaml
"""


def test_the_default_cell_is_the_default_scenes_cell_part(repo_root):
    cell = load_cell(repo_root / "config/cell.yaml")
    of_scene = cell_of_scene(load_scene(repo_root / "config/scenes/default.yaml"),
                             repo_root / "config/camera_info/sim_default.yaml",
                             repo_root / "config/hand_eye/sim_default.yaml")
    assert cell == of_scene
    assert os.path.isfile(cell.camera_info_file) and os.path.isfile(cell.hand_eye_file)
    assert not any(f.name in ("boxes", "cubes", "camera") for f in dataclasses.fields(Cell))


def test_relative_files_are_taken_from_the_cell_files_folder_and_save_round_trips(tmp_path):
    path = tmp_path / "cells" / "lab.yaml"
    path.parent.mkdir()
    path.write_text(GOOD)
    cell = load_cell(path)
    assert cell.camera_info_file == str(tmp_path / "cells" / "calib" / "info.yaml")
    assert cell.hand_eye_file == "/abs/hand_eye.yaml"
    assert cell.workspace_azimuth_deg == (-60.0, 60.0) and cell.gripper_stroke_m == pytest.approx(0.08)
    copy = tmp_path / "copy.yaml"
    save_cell(cell, copy)
    assert load_cell(copy) == cell
    save_cell(cell, path)                       # inside the cell file's folder: written relative
    assert "camera_info_file: calib/info.yaml" in path.read_text() and load_cell(path) == cell


@pytest.mark.parametrize("change, words", [
    (lambda t: t + "boxes: []\n", ["boxes:", "no box positions", "make_cell.py"]),
    (lambda t: t.replace("marker_size: 0.03}", "marker_size: 0.03, mass: 0.05}"), ["cube.mass:", "remove"]),
    (lambda t: t + "workspce: {radius: 0.8}\n", ["unknown key 'workspce'", "check the spelling"]),
    (lambda t: t.replace("hand_eye_file: /abs/hand_eye.yaml\n", ""), ["missing required key 'hand_eye_file'"]),
    (lambda t: t.replace("wall_height: 0.05", "wall_height: 5e-2"), ["box.wall_height", "4.0e-2"]),
    (lambda t: t.replace("marker_size: 0.03", "marker_size: 0.05"), ["cube.marker_size", "smaller than"]),
    (lambda t: t + "gripper: {stroke: 0.03}\n", ["gripper.stroke", "wider than cube.size"]),
    (lambda t: t + "workspace: {radius: 0.8, azimuth_deg: [60, -60]}\n", ["workspace.azimuth_deg"]),
    (lambda t: t + "name: again\n", ["'name' appears twice"]),
])
def test_a_bad_cell_file_is_one_line_naming_the_key(tmp_path, change, words):
    path = tmp_path / "cell.yaml"
    path.write_text(change(GOOD))
    with pytest.raises(CellError) as info:
        load_cell(path)
    text = str(info.value)
    assert "\n" not in text and text.startswith(str(path))
    for w in words:
        assert w in text, text


def test_a_scene_file_is_no_cell_file(repo_root):
    with pytest.raises(CellError, match="boxes: a cell file holds no box positions"):
        load_cell(repo_root / "config/scenes/small.yaml")
    with pytest.raises(CellError, match="cannot read the cell file"):
        load_cell(repo_root / "config/no-such-cell.yaml")
