"""The pre-flight checks of the real cell that need no ROS (``preflight`` runs them). No rclpy.

Each check returns the problems it found, each one line that names what is wrong and what to
do about it; an empty list means the part is ready.

* ``calibration_problems``: the cell file's camera_info and hand-eye files exist, load, and are
  not older than the cell file (a cell file changed after the calibration may describe another
  camera mount).
* ``controller_problem``: the MARS control unit answers on its serial line (the crs97 backend's
  probe: nothing is set up, nothing moves).
* ``marker_problems``: what one photo's markers say about the cell: a box marker is seen, every
  box id of the cell file is seen, no cube id is seen outside the cell's dictionary.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

#: Where the README walks through the calibration of a real cell.
HOW_TO_CALIBRATE = "README, 'On the real cell'"


def calibration_problems(cell, cell_path: str | os.PathLike) -> list[str]:
    """The calibration files of ``cell`` (a cube_sorter_robot.cell.Cell read from ``cell_path``)."""
    from cube_sorter_vision.camera_info import CameraInfoError, load_camera_info
    from cube_sorter_vision.hand_eye import HandEyeError, load_hand_eye

    problems = []
    cell_mtime = Path(cell_path).stat().st_mtime
    for what, path, load, error, tool in (
            ("camera_info", cell.camera_info_file, load_camera_info, CameraInfoError,
             "ros2 run cube_sorter_vision calibrate_camera --live --out " + str(cell.camera_info_file)),
            ("hand-eye", cell.hand_eye_file, load_hand_eye, HandEyeError,
             "ros2 run cube_sorter_vision calibrate_hand_eye --live --out " + str(cell.hand_eye_file))):
        p = Path(path)
        if not p.is_file():
            problems.append(f"the {what} file {p} (the cell file's {what.replace('-', '_')}_file) is missing: "
                            f"calibrate first ({tool}; {HOW_TO_CALIBRATE})")
            continue
        try:
            load(p)
        except (error, OSError, ValueError) as exc:
            problems.append(f"the {what} file {p} cannot be used: {exc}")
            continue
        if p.stat().st_mtime < cell_mtime:
            problems.append(f"the {what} file {p} is older than the cell file {cell_path}: calibrate again "
                            f"({tool}), or, if the change of the cell file does not concern the camera, "
                            f"touch {p}")
    return problems


def controller_problem(tty_dev: str, timeout_s: float = 5.0) -> str | None:
    """None when the MARS unit on ``tty_dev`` answers (the crs97 backend's ``STAMP`` probe: no
    connection set up, no homing, nothing moves), else one line saying what to check."""
    from cube_sorter_robot.crs97_arm import Crs97Arm

    if not os.path.exists(tty_dev):
        return (f"the controller's serial device {tty_dev} does not exist: is the MARS unit's USB cable in "
                "(ls /dev/ttyUSB*)? Or give --tty")
    arm = Crs97Arm(tty_dev, io_timeout_s=timeout_s)
    try:
        why = arm.probe()
    finally:
        arm.close()
    if why is not None:
        return f"the controller on {tty_dev} does not answer ({why}): is the MARS unit switched on?"
    return None


def marker_problems(box_ids: Sequence[int], seen_box_ids: Sequence[int], seen_cube_ids: Sequence[int],
                    dictionary_size: int | None = None) -> list[str]:
    """One photo's markers against the cell: ``box_ids`` of the cell file, the ids seen on boxes
    and on cubes (vision/markers), the number of ids of the cell's dictionary."""
    problems = []
    seen = set(int(i) for i in seen_box_ids)
    if not seen:
        return ["no box marker is visible: put the boxes on the table with their markers to the camera, and "
                "keep the arm out of the view (or check the hand-eye file)"]
    for box_id in box_ids:
        if int(box_id) not in seen:
            problems.append(f"box id {box_id} of the cell file is seen on nothing: put that box in view, or "
                            "remove the id from box_marker_ids")
    if dictionary_size is not None:
        outside = sorted({int(i) for i in seen_cube_ids if not 0 <= int(i) < dictionary_size})
        if outside:
            problems.append(f"cube ids {outside} are outside the cell's dictionary ({dictionary_size} ids): "
                            "check the cell file's dictionary")
    return problems
