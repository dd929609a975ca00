#!/usr/bin/env python3
"""Write the cell part of a scene file as a cell file, or check a cell file.

    make_cell.py --scene FILE [--camera-info FILE] [--hand-eye FILE] --out FILE
    make_cell.py --check FILE

--scene takes the dictionary, cube and box sizes and box ids of a scene (none of its cubes,
boxes or camera pose) and writes them, with the calibration files given (default: the sim's,
config/camera_info/sim_default.yaml and config/hand_eye/sim_default.yaml), to --out
atomically; the calibration paths are written relative to the cell file's folder when they lie
in it. --check validates a cell file and prints it. Exit status 0 on success, 1 when the
scene or cell is not valid, 2 on bad arguments; errors are one line on stderr.

Works without the workspace being built or sourced (it puts src/cube_sorter_robot on sys.path).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "src" / "cube_sorter_robot"))

from cube_sorter_robot.cell import cell_of_scene, cell_to_dict, load_cell, save_cell  # noqa: E402
from cube_sorter_robot.scene import SceneError, load_scene  # noqa: E402

PROGRAM = "make_cell"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{PROGRAM}: error: {message} (see --help)\n")
        raise SystemExit(2)


def main(argv: list[str] | None = None) -> int:
    parser = _Parser(prog=PROGRAM, description=__doc__.split("\n\n")[0])
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--scene", metavar="FILE", help="scene file whose cell part to write")
    what.add_argument("--check", metavar="FILE", help="cell file to validate and print")
    parser.add_argument("--camera-info", metavar="FILE", help="camera_info YAML the cell names")
    parser.add_argument("--hand-eye", metavar="FILE", help="hand-eye YAML the cell names")
    parser.add_argument("--out", metavar="FILE", help="cell file to write (with --scene)")
    parser.add_argument("--present-boxes-only", action="store_true",
                        help="with --scene: box_marker_ids = the ids of the scene's boxes (the boxes this cell has; "
                        "the pre-flight wants every box id of a cell seen), not every id the scene reserves")
    args = parser.parse_args(argv)
    if args.scene and not args.out:
        parser.error("--scene needs --out FILE")
    try:
        if args.check:
            cell = load_cell(args.check)
            for key, value in cell_to_dict(cell).items():
                print(f"{key}: {value}")
            return 0
        scene = load_scene(args.scene)
        cell = cell_of_scene(scene, args.camera_info, args.hand_eye)
        if args.present_boxes_only:
            from dataclasses import replace

            cell = replace(cell, box_marker_ids=tuple(sorted(int(b.marker_id) for b in scene.boxes)))
        print(save_cell(cell, args.out))
        return 0
    except (SceneError, OSError) as exc:
        sys.stderr.write(f"{PROGRAM}: {exc}\n")
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
