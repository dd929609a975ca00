#!/usr/bin/env python3
"""A push planned by motion.push on a scene's ground truth, run in MuJoCo (no ROS): where every cube
ended against the plan, how far each cube on another moved relative to the one under it, and the tilt.

    python scripts/push_sim.py --scene FILE --cube X Y [--layer L] [--json OUT]

The obstacles are the scene's cubes where the physics settled them (their column as the photo model
has it: each cube as it stands) and its boxes; the push is the coordinator's for the cube nearest to
(X, Y) on layer L (default 1). Used to measure the column push (motion.push, "Columns").
"""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from cube_sorter_robot.motion import BoxObstacle, MotionPlanner, Obstacles
from cube_sorter_robot.motion.push import plan_push
from cube_sorter_robot.mujoco_backend import MujocoSim
from cube_sorter_robot.scene import load_scene
from cube_sorter_robot.trajectory import JointLimits


def _yaw_tilt(q_wxyz):
    w, x, y, z = q_wxyz
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    # the cube face whose normal is nearest to world z gives the tilt; the yaw from a horizontal face axis
    up = int(np.argmax(np.abs(R[2, :])))
    tilt = math.degrees(math.acos(min(1.0, abs(R[2, up]))))
    side = (up + 1) % 3
    return math.atan2(R[1, side], R[0, side]), tilt


def _settle(sim, seconds):
    sim.step(int(round(seconds / sim.timestep_s)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", required=True)
    ap.add_argument("--cube", nargs=2, type=float, required=True, metavar=("X", "Y"))
    ap.add_argument("--layer", type=int, default=1)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    scene = load_scene(args.scene)
    sim = MujocoSim(scene)
    _settle(sim, 1.0)
    size = scene.cube_size_m
    before = {p.name: (np.array(p.position_m), *_yaw_tilt(p.quaternion_wxyz)) for p in sim.cube_poses()}
    names = list(before)
    centers = np.array([before[n][0] for n in names])
    yaws = np.array([before[n][1] for n in names])
    boxes = tuple(BoxObstacle((b.x_m, b.y_m), b.yaw_rad) for b in scene.boxes)
    obstacles = Obstacles(centers, yaws, size, boxes)
    layer_z = (args.layer + 0.5) * size
    on_layer = [i for i, c in enumerate(centers) if abs(c[2] - layer_z) < 0.25 * size]
    i = min(on_layer, key=lambda j: math.hypot(centers[j, 0] - args.cube[0], centers[j, 1] - args.cube[1]))
    planner = MotionPlanner()
    q0 = sim.index.arm_q(sim.data)
    plan = plan_push(planner, centers[i], yaws[i], q0, obstacles)
    print(f"push of {names[i]} at {np.round(centers[i], 4)}: {plan.note}")
    sim.play(plan.segments, JointLimits.a465())
    _settle(sim, 1.0)
    after = {p.name: (np.array(p.position_m), *_yaw_tilt(p.quaternion_wxyz)) for p in sim.cube_poses()}
    planned = {}
    for a, b in plan.moved:
        j = int(np.argmin(np.linalg.norm(centers - np.array(a), axis=1)))
        planned[names[j]] = np.array(b)
    rows = []
    for n in names:
        p0, y0, _ = before[n]
        p1, y1, tilt = after[n]
        row = {"cube": n, "from": p0.round(4).tolist(), "to": p1.round(4).tolist(),
               "moved_mm": round(1000 * float(np.linalg.norm((p1 - p0)[:2])), 2),
               "turned_deg": round(math.degrees(abs(math.remainder(y1 - y0, 0.5 * math.pi))), 2),
               "tilt_deg": round(tilt, 2)}
        if n in planned:
            row["off_plan_mm"] = round(1000 * float(np.linalg.norm((p1 - planned[n])[:2])), 2)
        # relative to the cube under it (before): how far it slid on it
        below = [m for m in names if np.linalg.norm((before[m][0] - p0)[:2]) < 0.5 * size
                 and abs(before[m][0][2] - (p0[2] - size)) < 0.25 * size]
        if below:
            m = below[0]
            rel0 = (p0 - before[m][0])[:2]
            rel1 = (p1 - after[m][0])[:2]
            row["slid_on_" + m + "_mm"] = round(1000 * float(np.linalg.norm(rel1 - rel0)), 2)
        rows.append(row)
        print(json.dumps(row))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"note": plan.note, "cubes": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
