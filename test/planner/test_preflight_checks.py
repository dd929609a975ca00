"""preflight_checks: the real cell's pre-flight checks that need no ROS, each on a case that
must fail and one that must pass; the controller's against the MARS emulator on a pty."""
import os
import shutil
import time
from pathlib import Path

import pytest

from cube_sorter_planner.preflight_checks import calibration_problems, controller_problem, marker_problems
from cube_sorter_robot.cell import load_cell
from cube_sorter_robot.mars_emulator import MarsEmulator

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def cell_dir(tmp_path):
    """config/cell.yaml and its calibration files, copied; the calibration newer than the cell."""
    for sub in ("camera_info", "hand_eye"):
        (tmp_path / sub).mkdir()
        shutil.copy(ROOT / "config" / sub / "sim_default.yaml", tmp_path / sub / "sim_default.yaml")
    shutil.copy(ROOT / "config/cell.yaml", tmp_path / "cell.yaml")
    old = time.time() - 100
    os.utime(tmp_path / "cell.yaml", (old, old))
    return tmp_path


def test_calibration_files_present_and_newer_than_the_cell_pass(cell_dir):
    assert calibration_problems(load_cell(cell_dir / "cell.yaml"), cell_dir / "cell.yaml") == []


def test_a_missing_an_older_and_a_broken_calibration_file_are_named_with_the_fix(cell_dir):
    cell_file = cell_dir / "cell.yaml"
    cell = load_cell(cell_file)
    (cell_dir / "hand_eye" / "sim_default.yaml").unlink()
    [problem] = calibration_problems(cell, cell_file)
    assert "hand-eye file" in problem and "is missing" in problem and "calibrate_hand_eye --live" in problem
    shutil.copy(ROOT / "config/hand_eye/sim_default.yaml", cell_dir / "hand_eye" / "sim_default.yaml")
    older = time.time() - 1000
    os.utime(cell_dir / "camera_info" / "sim_default.yaml", (older, older))
    [problem] = calibration_problems(cell, cell_file)
    assert "camera_info file" in problem and "older than the cell file" in problem
    (cell_dir / "camera_info" / "sim_default.yaml").write_text("image_width: [not, a, number]\n")
    [problem] = calibration_problems(cell, cell_file)
    assert "camera_info file" in problem and "cannot be used" in problem


def test_markers_every_box_of_the_cell_must_be_seen():
    assert marker_problems([0, 1], [1, 0], [10, 11], 50) == []
    [problem] = marker_problems([0, 1, 2], [0, 1], [10], 50)
    assert problem.startswith("box id 2 of the cell file is seen on nothing")
    [problem] = marker_problems([0, 1], [], [10], 50)
    assert problem.startswith("no box marker is visible")
    [problem] = marker_problems([0], [0], [10, 77], 50)
    assert "cube ids [77] are outside the cell's dictionary (50 ids)" in problem


def test_the_controller_check_answers_without_moving_and_names_a_silent_or_missing_unit(tmp_path):
    assert "does not exist" in controller_problem(str(tmp_path / "ttyUSB9"))
    with MarsEmulator(time_scale=20.0) as emulator:
        before = emulator.snapshot()
        assert controller_problem(emulator.tty_path) is None
        # the probe's handshake only: nothing set, nothing moved, no homing
        assert [c.split(":")[0] for c in emulator.command_log] == ["STAMP"], emulator.command_log
        after = emulator.snapshot()
        assert (after.q_irc == before.q_irc).all() and after.homed == before.homed
        emulator.inject_fault("silent")
        problem = controller_problem(emulator.tty_path, timeout_s=0.5)
    assert problem is not None and "does not answer" in problem and "switched on" in problem
