#!/usr/bin/env python3
"""Benchmark of the MuJoCo simulation: speed and servo tracking with cubes in the scene.

Builds a random scene (``scene.random_scene``, 20 cubes by default), then drives the arm
through a pick-and-place-like tour in joint space: from the home pose to a point above each
of several cubes and on to a point above a box, every segment a rest-to-rest quintic as fast
as the A465's velocity and acceleration limits allow (95 %), the gripper opening and closing
on the way. The servo reference (angle and rate) is set before every physics step.

Prints (numbers, not a pass/fail test):
- simulated seconds per wall-clock second of the physics alone (mj_step), and per step;
- tracking error |q - q_ref| [rad]: max over the run per joint, RMS, and the final error
  after a settling time;
- how far the (untouched) cubes moved: a check that the scene rests quietly;
- optionally (--render) the time of one camera frame at the scene camera's resolution.

Run from anywhere: ``python scripts/bench_sim.py [--cubes 20] [--seed 1] [--layers 4]
[--render]``. MUJOCO_GL=egl is used for --render when MUJOCO_GL is unset.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "cube_sorter_robot"))
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from cube_sorter_robot import limits, mjcf  # noqa: E402
from cube_sorter_robot import scene as scene_module  # noqa: E402
from cube_sorter_robot.kinematics import CrsKinematics, Tool  # noqa: E402

SETTLE_S = 0.5
SPEED_FRACTION = 0.95


def quintic(q0: np.ndarray, q1: np.ndarray, duration_s: float, t_s: float):
    """Rest-to-rest quintic: reference angles [rad] and rates [rad/s] at ``t_s``."""
    u = min(max(t_s / duration_s, 0.0), 1.0)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    ds = (30 * u**2 - 60 * u**3 + 30 * u**4) / duration_s
    return q0 + (q1 - q0) * s, (q1 - q0) * ds


def quintic_duration(dq: np.ndarray) -> float:
    """Shortest duration [s] with peak rate 1.875 dq/T and acceleration 5.77 dq/T^2 within
    ``SPEED_FRACTION`` of the limits."""
    v = limits.joint_velocity_limits_rad_s * SPEED_FRACTION
    a = limits.joint_acceleration_limits_rad_s2 * SPEED_FRACTION
    return float(max(np.max(1.875 * np.abs(dq) / v), np.max(np.sqrt(5.7735 * np.abs(dq) / a)), 0.2))


def tour(scene, q_home: np.ndarray, n_visits: int) -> list[tuple[np.ndarray, float]]:
    """Joint waypoints with a gripper opening each: above cubes (closing) and boxes (opening)."""
    kinematics = CrsKinematics(tool=Tool.from_offset(mjcf.TCP_OFFSET_M))
    top = (max((c.layer for c in scene.cubes), default=0) + 1) * scene.cube_size_m
    z = top + 0.10
    waypoints, seed = [], q_home
    for i, cube in enumerate(scene.cubes[:n_visits]):
        box = scene.boxes[i % len(scene.boxes)]
        for (x, y, yaw), opening in (
                ((cube.x_m, cube.y_m, cube.yaw_rad), 0.0),
                ((box.x_m, box.y_m, box.yaw_rad), mjcf.GRIPPER_OPENING_MAX_M)):
            solutions = []
            for flip in (0.0, np.pi):
                solutions += kinematics.ik_down(x, y, z, yaw + flip, seed_q=seed)
            if not solutions:
                continue
            q = min(solutions, key=lambda s: float(np.linalg.norm(s - seed)))
            waypoints.append((q, opening))
            seed = q
    waypoints.append((q_home, mjcf.GRIPPER_OPENING_MAX_M))
    return waypoints


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cubes", type=int, default=20, help="number of cubes (default 20)")
    parser.add_argument("--seed", type=int, default=1, help="random scene seed (default 1)")
    parser.add_argument("--layers", type=int, default=4, help="max stack height (default 4)")
    parser.add_argument("--visits", type=int, default=6, help="cubes visited by the tour")
    parser.add_argument("--render", action="store_true", help="also time one camera frame")
    parser.add_argument("--no-sleep", action="store_true",
                        help="keep every cube awake (robot_node's simulation lets cubes at rest sleep)")
    args = parser.parse_args(argv)

    scene = scene_module.random_scene(args.cubes, args.seed, args.layers)
    t = time.perf_counter()
    model, data = mjcf.load_world(scene)
    if not args.no_sleep:   # as MujocoSim does
        mjcf.let_resting_bodies_sleep(model)
    build_s = time.perf_counter() - t
    index = mjcf.RobotIndex.from_model(model)
    q_home = index.arm_q(data)
    waypoints = tour(scene, q_home, args.visits)
    dt = model.opt.timestep
    cube_bodies = [model.body(cube.name).id for cube in scene.cubes]
    cubes_at_start = data.xpos[cube_bodies].copy()

    errors, step_wall_s, steps, contacts = [], 0.0, 0, 0
    q_from = q_home
    for q_to, opening in waypoints:
        duration = quintic_duration(q_to - q_from)
        t0 = data.time
        index.set_gripper_opening(data, opening)
        while data.time < t0 + duration:
            index.set_arm_command(data, *quintic(q_from, q_to, duration, data.time + dt - t0))
            w = time.perf_counter()
            mujoco.mj_step(model, data)
            step_wall_s += time.perf_counter() - w
            steps += 1
            contacts += data.ncon
            errors.append(index.arm_q(data) - quintic(q_from, q_to, duration, data.time - t0)[0])
        q_from = q_to
    motion_sim_s = data.time
    t_settle = data.time
    while data.time < t_settle + SETTLE_S:
        w = time.perf_counter()
        mujoco.mj_step(model, data)
        step_wall_s += time.perf_counter() - w
        steps += 1
    final_error = np.abs(index.arm_q(data) - q_from)
    errors = np.abs(np.array(errors))

    np.set_printoptions(precision=2, suppress=False)
    print(f"scene {scene.name}: {len(scene.cubes)} cubes, {len(scene.boxes)} boxes; "
          f"model nbody={model.nbody} ngeom={model.ngeom} nv={model.nv}; built in {build_s:.2f} s")
    integrator = mujoco.mjtIntegrator(model.opt.integrator).name
    print(f"physics: timestep {dt * 1e3:.1f} ms, {integrator}, "
          f"{steps} steps, mean {contacts / max(steps, 1):.1f} contacts during motion; cubes at rest "
          f"{'stay awake (--no-sleep)' if args.no_sleep else 'sleep'}")
    print(f"tour: {len(waypoints)} segments, {motion_sim_s:.2f} s simulated motion "
          f"+ {SETTLE_S} s settling")
    print(f"speed: {data.time / step_wall_s:.1f} simulated s per wall s "
          f"({step_wall_s / steps * 1e6:.0f} us per step)")
    print("tracking error max [rad] per joint: "
          + " ".join(f"{e:.2e}" for e in errors.max(axis=0)))
    print(f"tracking error RMS [rad]: {np.sqrt(np.mean(errors**2)):.2e}; "
          f"max {errors.max():.2e}")
    print("final error after settling [rad]: " + " ".join(f"{e:.1e}" for e in final_error))
    if cube_bodies:
        moved = np.linalg.norm(data.xpos[cube_bodies] - cubes_at_start, axis=1)
        print(f"cubes (untouched by the tour): largest displacement {moved.max() * 1e3:.3f} mm")
    if args.render:
        renderer = mujoco.Renderer(model, scene.camera.height_px, scene.camera.width_px)
        renderer.update_scene(data, camera=mjcf.CAMERA_NAME)
        renderer.render()  # warm-up
        w = time.perf_counter()
        renderer.update_scene(data, camera=mjcf.CAMERA_NAME)
        renderer.render()
        print(f"render {scene.camera.width_px}x{scene.camera.height_px}: "
              f"{(time.perf_counter() - w) * 1e3:.0f} ms per frame")
        renderer.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
