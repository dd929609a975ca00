#!/usr/bin/env python3
"""Benchmark of the motion planner for one cube (cube_sorter_robot.motion): planning time per
pick and the simulated execution time of the planned motion.

    scripts/bench_motion.py [--scene FILE] [--repeats N]

For every cube of the scene (default ``config/scenes/default.yaml``), as if it were graspable,
a pick-and-place into the centre of its assigned box (the sorting planner's assignment, its
carry height: in the in-order pass the main job's, collision-aware when config/params/
planner_node.yaml's collision_aware_transfer is on, else the seed's above the highest layer) is planned, each starting where the previous one ended (the first from the photo
pose). Two passes:

- **alone**: only the boxes and the table are obstacles (the cubes around are ignored), each
  cube into its empty box; this measures reach and the motion itself;
- **in order**: highest layer first, the cubes not yet moved are obstacles, the moved ones lie
  in their boxes' piles (the next one is put on top); the finger direction is the cube's x
  axis or, if that fails, its y axis (what the grasp rule would choose between); a cube that
  cannot be moved yet is retried after the others, as at the next photo.

Per cube it prints the planning time [ms] (the best of ``--repeats`` runs; wall clock and, in
brackets, this process's CPU time, which a machine loaded by other processes inflates less:
the planner runs on one core), the seconds of
motion (sum of the move segments' durations: what the arm needs in simulated time), the
gripper estimates, and for an unreachable cube the planner's reason; then a summary with the
cubes per simulated minute of motion and gripping (no perception) and the median, mean and
maximum planning times. Benchmarks measure;
nothing here passes or fails.

``motion_bound(scene)`` is the in-order pass as a function (no printing, one repeat):
scripts/benchmark.py's motion-only bound of each scene.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
for package in ("cube_sorter_robot", "cube_sorter_planner"):
    sys.path.insert(0, str(ROOT / "src" / package))

import numpy as np  # noqa: E402

from cube_sorter_robot.motion import (  # noqa: E402
    MotionConfig, MotionPlanner, Obstacles, PickRequest, Unreachable)
from cube_sorter_planner.planning import (  # noqa: E402
    BoxDetection, CubeDetection, PlannerConfig, _highest_in_corridor_m, plan)
from cube_sorter_robot.scene import load_scene  # noqa: E402

HOME_Q = np.deg2rad((0.0, 0.0, -45.0, 0.0, -45.0, 0.0))   # ctu_crs q_home (soft home)
#: The motion the main job plans (coordinator_node: speed_scale 0.95, blend_carry true).
MAIN_JOB_MOTION = MotionConfig(speed_scale=0.95, blend_carry=True)


def _main_job_carries_collision_aware() -> bool:
    """planner_node's collision_aware_transfer in the main job's parameters (config/params)."""
    import yaml

    params = yaml.safe_load((ROOT / "config" / "params" / "planner_node.yaml").read_text())
    return bool(params["planner_node"]["ros__parameters"].get("collision_aware_transfer", False))


def collision_aware_carry_z(scene, where: dict, name: str, place, box_tops: dict) -> float:
    """The carry height (cube centre z [m]) the main job's planner gives the cube ``name``
    (planning's collision_aware_transfer): its bottom ``transfer_clearance_m`` above the highest
    of its own top, every other cube (``where``: name -> (centre, yaw)) whose centre lies within
    sqrt(2) x size + margin of the straight pick-to-place segment, and every box near it (its
    wall top, or the top of what was put into it: ``box_tops``, marker id -> z)."""
    config = PlannerConfig(cube_size_m=scene.cube_size_m)
    half = 0.5 * scene.cube_size_m
    start = np.array([where[name][0][:2]], dtype=float)
    end = np.array([place[:2]], dtype=float)
    carried_radius = half * math.sqrt(2.0)
    top = where[name][0][2] + half
    others = [n for n in sorted(where) if n != name]
    if others:
        xy = np.array([where[n][0][:2] for n in others], dtype=float)
        tops = np.array([where[n][0][2] + half for n in others])
        top = max(top, float(_highest_in_corridor_m(xy, tops, start, end,
                                                    2.0 * carried_radius + config.corridor_margin_m)[0]))
    boxes = list(scene.boxes)
    box_xy = np.array([(b.x_m, b.y_m) for b in boxes], dtype=float)
    box_top = np.array([box_tops[b.marker_id] for b in boxes])
    box_radius = 0.5 * math.hypot(*scene.box_inner_size_m)
    top = max(top, float(_highest_in_corridor_m(box_xy, box_top, start, end,
                                                box_radius + carried_radius + config.corridor_margin_m)[0]))
    return top + config.transfer_clearance_m + half


def assignment_and_carry_height(scene) -> tuple[dict[int, int], float]:
    """The sorting planner's id -> box assignment and carry height (cube centre z) for the
    scene's first photo (ground-truth detections)."""
    cubes = [CubeDetection(c.marker_id, tuple(scene.cube_center(c)), c.yaw_rad)
             for c in scene.cubes]
    boxes = [BoxDetection(b.marker_id, (b.x_m, b.y_m, 0.0), b.yaw_rad) for b in scene.boxes]
    first = plan(cubes, boxes)
    highest = first.state.highest_initial_layer
    config = PlannerConfig()
    carry_z = ((highest + 1) * scene.cube_size_m + config.transfer_clearance_m
               + 0.5 * scene.cube_size_m)
    return dict(first.assignment), carry_z


def timed_plan(planner, request, q_start, obstacles, repeats):
    """(segments, (best wall time, best CPU time) of the planning [ms]); raises Unreachable
    like the planner."""
    best_wall = best_cpu = math.inf
    segments = None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        segments = planner.plan_pick_and_place(request, q_start, obstacles=obstacles)
        best_cpu = min(best_cpu, 1000.0 * (time.process_time() - c0))
        best_wall = min(best_wall, 1000.0 * (time.perf_counter() - t0))
    return segments, (best_wall, best_cpu)


def describe(name, layer, segments, plan_ms) -> tuple[float, float, str]:
    moves = sum(s.duration_s for s in segments if s.kind == "move")
    grip = sum(s.duration_s for s in segments if s.kind == "gripper")
    parts = " ".join(f"{s.label} {s.duration_s:.2f}" for s in segments if s.kind == "move")
    notes = "; ".join(sorted({s.note for s in segments if s.note}))
    line = (f"  {name:8s} L{layer}  plan {plan_ms[0]:6.1f} ms (cpu {plan_ms[1]:6.1f})  "
            f"motion {moves:5.2f} s  "
            f"gripper {grip:4.2f} s  ({parts})" + (f"  [{notes}]" if notes else ""))
    return moves, grip, line


def summary(label, plan_ms, motion_s, grip_s, unreachable, total) -> None:
    done = len(motion_s)
    print(f"  {label}: {done} of {total} planned, {unreachable} unreachable")
    if done:
        per_cube = np.array(motion_s) + np.array(grip_s)
        wall, cpu = np.array(plan_ms).T
        print(f"    planning: median {np.median(wall):.1f} ms, mean {np.mean(wall):.1f} ms, "
              f"max {np.max(wall):.1f} ms (cpu: median {np.median(cpu):.1f} ms, mean "
              f"{np.mean(cpu):.1f} ms, max {np.max(cpu):.1f} ms)")
        print(f"    motion per cube: mean {np.mean(motion_s):.2f} s, max {np.max(motion_s):.2f} s;"
              f" with gripper estimates mean {np.mean(per_cube):.2f} s -> "
              f"{60.0 / np.mean(per_cube):.1f} cubes per simulated minute (no perception)")


def run_alone(scene, planner, assignment, carry_z, photo_q, repeats) -> None:
    print("alone (boxes and table only; each box empty):")
    obstacles = Obstacles.from_scene(scene, exclude_cube_names=[c.name for c in scene.cubes])
    q = photo_q
    plan_ms, motion_s, grip_s, unreachable = [], [], [], 0
    half = 0.5 * scene.cube_size_m
    for cube in scene.cubes:
        box = scene.box(assignment[cube.marker_id])
        place = (box.x_m, box.y_m, scene.box_wall_thickness_m + half)
        request = PickRequest(tuple(scene.cube_center(cube)), cube.yaw_rad, place, cube.yaw_rad,
                              max(carry_z, place[2]), scene.cube_size_m)
        try:
            segments, ms = timed_plan(planner, request, q, obstacles, repeats)
        except Unreachable as error:
            unreachable += 1
            print(f"  {cube.name:8s} L{cube.layer}  UNREACHABLE ({error.phase}): {error}")
            continue
        moves, grip, line = describe(cube.name, cube.layer, segments, ms)
        print(line)
        plan_ms.append(ms)
        motion_s.append(moves)
        grip_s.append(grip)
        q = segments[-1].q_end
    summary("alone", plan_ms, motion_s, grip_s, unreachable, len(scene.cubes))


def in_order_pass(scene, planner, assignment, carry_z, photo_q, repeats, show=None) -> dict:
    """The **in order** pass (see the module docstring), on the scene's truth. ``show`` gets a
    line per cube planned and per cube left unreachable (nothing printed without it). Returns
    ``plan_ms`` (per cube planned: (best wall, best CPU) ms), ``motion_s`` and ``grip_s`` (per
    cube planned, in the order planned) and ``unreachable`` (cube name -> the planner's last
    reason) for the cubes that no retry could plan."""
    half = 0.5 * scene.cube_size_m
    where = {c.name: (scene.cube_center(c), c.yaw_rad) for c in scene.cubes}
    pile = {b.marker_id: 0 for b in scene.boxes}
    boxes = Obstacles.from_scene(scene).boxes

    def pile_top_of(box):
        return scene.box_wall_thickness_m + pile[box.marker_id] * scene.cube_size_m

    pending = sorted(scene.cubes, key=lambda c: (-c.layer, c.name))
    aware = _main_job_carries_collision_aware()
    q = photo_q
    plan_ms, motion_s, grip_s = [], [], []
    reasons: dict[str, str] = {}
    while pending:
        left = []
        for cube in pending:
            box = scene.box(assignment[cube.marker_id])
            pile_top = scene.box_wall_thickness_m + pile[box.marker_id] * scene.cube_size_m
            place = (box.x_m, box.y_m, pile_top + half)
            names = sorted(where)
            obstacles = Obstacles(np.array([where[n][0] for n in names]),
                                  np.array([where[n][1] for n in names]), scene.cube_size_m, boxes)
            centre = tuple(where[cube.name][0])
            segments = None
            if aware:       # as the main job's planner_node (collision_aware_transfer)
                tops = {b.marker_id: max(scene.box_wall_height_m, pile_top_of(b)) for b in scene.boxes}
                carry = collision_aware_carry_z(scene, where, cube.name, place, tops)
            else:
                carry = max(carry_z, place[2] + scene.cube_size_m + 0.03)
            for yaw in (cube.yaw_rad, cube.yaw_rad + 0.5 * math.pi):
                request = PickRequest(centre, yaw, place, yaw, carry, scene.cube_size_m)
                try:
                    segments, ms = timed_plan(planner, request, q, obstacles, repeats)
                    break
                except Unreachable as error:
                    reasons[cube.name] = f"({error.phase}) {error}"
            if segments is None:
                left.append(cube)
                continue
            moves, grip, line = describe(cube.name, cube.layer, segments, ms)
            if show:
                show(line)
            plan_ms.append(ms)
            motion_s.append(moves)
            grip_s.append(grip)
            q = segments[-1].q_end
            where[cube.name] = (np.array(place), yaw)
            pile[box.marker_id] += 1
        if len(left) == len(pending):
            break
        pending = left
    for cube in pending:
        if show:
            show(f"  {cube.name:8s} L{cube.layer}  UNREACHABLE {reasons[cube.name]}")
    return {"plan_ms": plan_ms, "motion_s": motion_s, "grip_s": grip_s,
            "unreachable": {c.name: reasons[c.name] for c in pending}}


def run_in_order(scene, planner, assignment, carry_z, photo_q, repeats) -> None:
    print("in order (highest layer first; the cubes not yet moved are obstacles; piles grow):")
    done = in_order_pass(scene, planner, assignment, carry_z, photo_q, repeats, show=print)
    summary("in order", done["plan_ms"], done["motion_s"], done["grip_s"], len(done["unreachable"]),
            len(scene.cubes))


def motion_bound(scene) -> dict:
    """The motion-only bound of a scene: the **in order** pass from the photo pose (each cube
    planned once), as what the arm alone would need: ``cubes_per_sim_min`` = 60 x cubes planned
    / (their motion + gripper seconds); no perception, no photo moves, no settling. Also
    ``cubes`` (in the scene), ``planned``, ``unreachable`` (names), ``motion_s``, ``grip_s``
    (sums) and ``compute_s`` (wall seconds this took, the planner built and the photo move
    planned included)."""
    t0 = time.perf_counter()
    planner = MotionPlanner(config=MAIN_JOB_MOTION)
    assignment, carry_z = assignment_and_carry_height(scene)
    photo = planner.plan_photo(HOME_Q)
    done = in_order_pass(scene, planner, assignment, carry_z, photo.q_end, repeats=1)
    motion, grip = float(sum(done["motion_s"])), float(sum(done["grip_s"]))
    planned = len(done["motion_s"])
    return {"cubes": len(scene.cubes), "planned": planned, "unreachable": sorted(done["unreachable"]),
            "motion_s": motion, "grip_s": grip,
            "cubes_per_sim_min": 60.0 * planned / (motion + grip) if planned and motion + grip > 0 else None,
            "compute_s": time.perf_counter() - t0}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", type=Path, default=ROOT / "config" / "scenes" / "default.yaml")
    parser.add_argument("--repeats", type=int, default=3,
                        help="plan each pick this many times and report the fastest (default 3)")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    scene = load_scene(args.scene)
    planner = MotionPlanner(config=MAIN_JOB_MOTION)
    assignment, carry_z = assignment_and_carry_height(scene)
    print(f"scene {scene.name!r}: {len(scene.cubes)} cubes, {len(scene.boxes)} boxes, "
          f"assignment {assignment}, carry height {carry_z:.3f} m (cube centre)")
    t0 = time.perf_counter()
    photo = planner.plan_photo(HOME_Q)
    print(f"photo move from soft home: {photo.duration_s:.2f} s of motion, planned in "
          f"{1000.0 * (time.perf_counter() - t0):.1f} ms")
    run_alone(scene, planner, assignment, carry_z, photo.q_end, args.repeats)
    run_in_order(scene, planner, assignment, carry_z, photo.q_end, args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
