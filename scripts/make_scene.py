#!/usr/bin/env python3
"""Make a random valid scene file, or check one.

    make_scene.py --random N [--seed S] [--layers L | --max-layers L] [--ids K] [--boxes B]
                  [--near-walls [W]] [--dense [P]] [--odd-box-yaws] [--base FILE]
                  [--name NAME] [--out FILE]
    make_scene.py --stress SEED [--base FILE] [--name NAME] [--out FILE]
    make_scene.py --check FILE

--random writes a random valid scene of N cubes (stacks of up to L layers, K cube ids, B
boxes) as YAML to FILE (atomically) or to stdout; the same arguments give the same scene.
Options for hard scenes: --near-walls W puts W stacks 5..15 mm outside a box wall (2 when W is
left out), --dense P makes P patches of 3..6 short stacks 45..60 mm apart (1 when left out),
--odd-box-yaws turns every box 20..70 deg from facing the camera.
--stress writes stress scene SEED of scripts/benchmark.sh --stress (a mix of all of these).
--base takes dimensions, dictionary, box ids and camera from another scene file.
--check validates FILE and prints a summary. Exit status: 0 on success, 1 when the scene is
invalid or cannot be made, 2 on bad arguments; errors are one line on stderr.

Works without the workspace being built or sourced: it puts src/cube_sorter_robot (next to
this script's directory) on sys.path itself. Needs numpy, PyYAML and OpenCV.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "src" / "cube_sorter_robot"))

from cube_sorter_robot.scene import (  # noqa: E402  (needs the sys.path entry above)
    SceneError, describe_scene, load_scene, random_scene, save_scene, scene_to_yaml,
    stress_scene, validate_scene)

_RANDOM_ONLY = ("seed", "layers", "ids", "boxes", "near_walls", "dense", "odd_box_yaws")

PROGRAM = "make_scene"


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line (no usage dump) with exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{PROGRAM}: error: {message} (see --help)\n")
        raise SystemExit(2)


def _non_negative(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {value}")
    return value


def _positive(text: str) -> int:
    value = _non_negative(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {value}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="make_scene.py", description=__doc__.split("\n\n")[0],
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--random", type=_non_negative, metavar="N",
                      help="make a random scene of N cubes")
    mode.add_argument("--stress", type=_non_negative, metavar="SEED",
                      help="make stress scene SEED (as scripts/benchmark.sh --stress does)")
    mode.add_argument("--check", metavar="FILE", help="validate a scene file, print a summary")
    parser.add_argument("--seed", type=_non_negative, default=None,
                        help="random seed (default 0)")
    parser.add_argument("--layers", "--max-layers", dest="layers", type=_positive, default=None,
                        help="layers allowed, 1 = all on the table (default 3); the first "
                        "stack is this tall")
    parser.add_argument("--ids", type=_positive, default=None,
                        help="number of cube marker ids (default 3)")
    parser.add_argument("--boxes", type=_positive, default=None,
                        help="number of boxes (default 3)")
    parser.add_argument("--near-walls", type=_non_negative, nargs="?", const=2, default=None,
                        metavar="W", help="W stacks stand 5..15 mm outside a box wall (W: 2)")
    parser.add_argument("--dense", type=_non_negative, nargs="?", const=1, default=None,
                        metavar="P", help="P patches of stacks 45..60 mm apart (P: 1)")
    parser.add_argument("--odd-box-yaws", action="store_true", default=None,
                        help="turn every box 20..70 deg away from facing the camera")
    parser.add_argument("--base", metavar="FILE",
                        help="take dimensions, dictionary, box ids and camera from this scene")
    parser.add_argument("--name", help="scene name (default random_n<N>_s<S>_l<L>)")
    parser.add_argument("--out", metavar="FILE", help="write here instead of stdout")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        if args.check is not None:
            for option in ("base", "name", "out") + _RANDOM_ONLY:
                if getattr(args, option) is not None:
                    parser.error(f"--{option.replace('_', '-')} does not go with --check")
            scene = load_scene(args.check)
            print(f"{args.check}: valid")
            print(describe_scene(scene))
            return 0
        if args.stress is not None:
            for option in _RANDOM_ONLY:
                if getattr(args, option) is not None:
                    parser.error(f"--{option.replace('_', '-')} does not go with --stress "
                                 "(the stress profile draws it)")
        base = load_scene(args.base) if args.base is not None else None
        if args.stress is not None:
            scene = stress_scene(args.stress, base=base)
        else:
            def given(value, default):
                return default if value is None else value
            scene = random_scene(args.random, seed=given(args.seed, 0),
                                 max_layers=given(args.layers, 3), n_ids=given(args.ids, 3),
                                 n_boxes=given(args.boxes, 3), base=base,
                                 near_walls=given(args.near_walls, 0),
                                 dense=given(args.dense, 0),
                                 odd_box_yaws=bool(args.odd_box_yaws))
        if args.name is not None:
            scene = replace(scene, name=args.name)
            validate_scene(scene)
        if args.out is None:
            sys.stdout.write(scene_to_yaml(scene))
        else:
            try:
                save_scene(scene, args.out)
            except OSError as error:
                raise SceneError(f"cannot write {args.out}: {error.strerror or error}") from None
            print(f"wrote {args.out}")
            print(describe_scene(scene))
        return 0
    except SceneError as error:
        sys.stderr.write(f"{PROGRAM}: error: {error}\n")
        return 1
    except OSError as error:
        sys.stderr.write(f"{PROGRAM}: error: {error.filename or ''}: "
                         f"{error.strerror or error}\n")
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
