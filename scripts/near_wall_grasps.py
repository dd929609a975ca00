#!/usr/bin/env python3
"""For every cube on top of its stack standing within 16 mm outside a box wall in scene files:
the grasp motion.grasps.plan_any_grasp finds (or why none fits), with the scene's cubes and
boxes as the obstacles the coordinator would build from a perfect photo; prints one line per
cube and a total. A snapshot: the cubes around stay where the scene puts them (in a run, the
blocked ones are tried again once their neighbours have gone). No ROS.

    python scripts/near_wall_grasps.py SCENE.yaml [SCENE.yaml ...]
    python scripts/make_scene.py --random 10 --seed 3 --layers 2 --near-walls 5 --out /tmp/w.yaml
"""
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for package in ("cube_sorter_robot", "cube_sorter_planner"):
    sys.path.insert(0, str(ROOT / "src" / package))

from cube_sorter_planner.workspace import (BoxPlace, CellGeometry, SeenCube,  # noqa: E402
                                           photo_obstacles, release_height_m)
from cube_sorter_robot.kinematics import CrsKinematics  # noqa: E402
from cube_sorter_robot.motion import MotionConfig, MotionPlanner, PickRequest, Unreachable, plan_any_grasp  # noqa: E402
from cube_sorter_robot.scene import SceneError, load_scene  # noqa: E402
from cube_sorter_robot.scene.generator import wall_gap_m  # noqa: E402

#: A cube counts as beside a wall when its footprint is this close to the wall's outer face [m].
NEAR_M = 0.016


def main(paths: list[str]) -> int:
    if not paths:
        print("usage: near_wall_grasps.py SCENE.yaml [SCENE.yaml ...]", file=sys.stderr)
        return 2
    kinematics = CrsKinematics()
    total = found = blocked = 0
    for path in paths:
        try:
            scene = load_scene(path)
        except (OSError, SceneError) as error:
            print(f"near_wall_grasps: {error}", file=sys.stderr)
            return 2
        geometry = CellGeometry(scene.cube_size_m, tuple(scene.box_inner_size_m), scene.box_wall_thickness_m,
                                scene.box_wall_height_m, 0.0)
        boxes = [BoxPlace(b.x_m, b.y_m, b.yaw_rad, b.marker_id) for b in scene.boxes]
        tops: dict = {}
        for cube in scene.cubes:
            key = (round(cube.x_m, 2), round(cube.y_m, 2))
            if key not in tops or cube.layer > tops[key].layer:
                tops[key] = cube
        seen = [SeenCube(tuple(scene.cube_center(c)), c.yaw_rad, c.layer) for c in tops.values()]
        planner = MotionPlanner(kinematics, MotionConfig(), photo_obstacles(geometry, boxes, seen, []))
        release_z = release_height_m(scene.box_wall_thickness_m + 0.5 * scene.cube_size_m, scene.cube_size_m,
                                     scene.box_wall_height_m, scene.box_wall_thickness_m)
        for cube in tops.values():
            near = [(b, wall_gap_m(scene, b, cube.x_m, cube.y_m, cube.yaw_rad)) for b in scene.boxes]
            near = [(b, gap) for b, gap in near if gap is not None and gap < NEAR_M]
            if not near:
                continue
            wall_box, gap = near[0]
            place_box = max(scene.boxes, key=lambda b: math.hypot(b.x_m - cube.x_m, b.y_m - cube.y_m))
            request = PickRequest(scene.cube_center(cube), cube.yaw_rad, (place_box.x_m, place_box.y_m, release_z),
                                  place_box.yaw_rad, max(0.2, release_z), cube_size_m=scene.cube_size_m)
            turn = math.degrees((cube.yaw_rad - wall_box.yaw_rad + math.pi / 4) % (math.pi / 2) - math.pi / 4)
            t0 = time.perf_counter()
            try:
                plan = plan_any_grasp(planner, request, kinematics.q_default_seed)
                what = f"{plan.choice.describe()} ({plan.tries} tries)"
                found += 1
            except Unreachable as error:
                kind = "blocked by a cube" if error.blocked_by_cube else "no grasp"
                blocked += error.blocked_by_cube
                what = f"{kind}: {error.part} / {error.obstacle}"
            total += 1
            print(f"{Path(path).name} {cube.name} layer {cube.layer}: {gap * 1000:.1f} mm from box "
                  f"{wall_box.marker_id}'s wall, turned {turn:+.0f} deg: {what} [{time.perf_counter() - t0:.2f} s]",
                  flush=True)
    print(f"cubes beside a wall: {total}; a grasp fits: {found}; blocked by a cube: {blocked}; "
          f"no grasp: {total - found - blocked}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
