#!/usr/bin/env python3
"""The seed's calibration checks (report II.C), made repeatable in simulation, in-process.

    . scripts/env.sh && python scripts/verify_calibration.py [--scene config/scenes/small.yaml]
        [--camera-info FILE] [--hand-eye FILE] [--places 6] [--turn 0.3] [--out FILE]

The benchmark of the checks: no ROS, the MuJoCo physics and the renderer called directly. On
a running cell (the real one or the simulated one, through ROS) the same checks are
``ros2 run cube_sorter_vision verify_calibration --live``; both use
cube_sorter_vision.verify for the places, the error maths, the table and the report.

With a camera_info and a hand-eye file (by default the simulated camera's ground truth; pass the
files calibrate_camera / calibrate_hand_eye wrote to check those instead):
A. *Where the robot put it*: the simulated arm (MuJoCo physics, friction grasp) takes one cube
   and puts it down at ``--places`` free places of verify.DEFAULT_GRID, turned by +-turn; after
   each the camera frame is rendered and detected, and the cube's measured pose (xy, z from
   its marker's size, yaw) is compared with the commanded one.
B. *Known relative motion*: the displacements between consecutive places, measured against
   commanded.
C. *Known distances*: the distances between every pair of cubes the camera sees against the
   same distances in the simulator's ground truth (a check that needs no robot); every
   detected cube is also compared with the simulator's pose (simulation only).
Prints the table of mean / max errors (mm, deg). Exit 0 when every check ran, 1 when one
could not run.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def run_segments(sim, segments, lim, steps_per_check: int = 10) -> None:
    """Execute planned segments in the physics, as robot_node would (no ROS here)."""
    from cube_sorter_robot.trajectory import Trajectory

    for seg in segments:
        if seg.kind == "move":
            if seg.points:
                sim.start_trajectory(Trajectory.build(list(seg.points), sim.hold_q, lim))
                while sim.moving:
                    sim.step(steps_per_check)
        else:
            sim.set_gripper(seg.opening_m)
            sim.step(int(0.4 / sim.timestep_s))


def detect(sim, camera, detector):
    """The cube detections of a rendered frame of the simulation as it stands."""
    import cv2

    camera.set_state(sim.index.arm_q(sim.data), sim.index.gripper_opening(sim.data),
                     [(c.name, c.position_m, c.quaternion_wxyz) for c in sim.cube_poses()])
    return [d for d in detector.detect(cv2.cvtColor(camera.render(), cv2.COLOR_BGR2GRAY)) if d.kind == "cube"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(ROOT / "config/scenes/small.yaml"))
    ap.add_argument("--camera-info", default="", help="camera_info YAML (default: the sim's truth)")
    ap.add_argument("--hand-eye", default="", help="hand-eye YAML (default: the sim's truth)")
    ap.add_argument("--places", type=int, default=6)
    ap.add_argument("--turn", type=float, default=0.3, help="put the cube down turned by +-RAD (default 0.3)")
    ap.add_argument("--out", default="", help="also write the report (.json or .yaml)")
    args = ap.parse_args()
    if args.places < 2:
        ap.error("--places must be at least 2 (check B compares consecutive places)")

    from cube_sorter_robot.motion import MotionConfig, MotionPlanner, Obstacles, PickRequest, Unreachable
    from cube_sorter_robot.kinematics import CrsKinematics
    from cube_sorter_robot.mujoco_backend import MujocoSim
    from cube_sorter_robot.scene import SceneError, load_scene
    from cube_sorter_robot.trajectory import JointLimits
    from cube_sorter_robot.transforms import yaw_of_quat_wxyz
    from cube_sorter_vision import verify
    from cube_sorter_vision.camera_info import CameraInfoError, load_camera_info
    from cube_sorter_vision.detection import MarkerDetector
    from cube_sorter_vision.hand_eye import HandEyeError, load_hand_eye
    from cube_sorter_vision.sim_camera import SimCamera
    from cube_sorter_vision.verify import CubePose

    try:
        scene = load_scene(args.scene)
        camera = SimCamera(scene)
        intr = load_camera_info(args.camera_info) if args.camera_info else camera.intrinsics()
        T_base_camera = load_hand_eye(args.hand_eye) if args.hand_eye else camera.T_base_camera()
        if args.out:
            verify.report_format(args.out)
    except (SceneError, CameraInfoError, HandEyeError, ValueError) as exc:
        print(f"verify_calibration: {exc}", file=sys.stderr)
        return 1
    sim = MujocoSim(scene)
    detector = MarkerDetector.from_scene(scene, T_base_camera, intr)
    kin = CrsKinematics()
    lim = JointLimits.a465(0.95)
    planner = MotionPlanner(kin, MotionConfig())
    size = scene.cube_size_m
    out_of_view = sim.hold_q.copy()
    out_of_view[0] = 2.9

    def photo():
        run_segments(sim, [planner.plan_joint_move(sim.hold_q, out_of_view, "photo", check_collisions=False)], lim)
        seen = detect(sim, camera, detector)
        truth = [CubePose(c.marker_id, c.position_m, yaw_of_quat_wxyz(*c.quaternion_wxyz), c.name)
                 for c in sim.cube_poses()]
        return seen, [CubePose(d.marker_id, d.position_m, d.yaw_rad) for d in seen], truth

    def centre_z(d) -> float:
        top = verify.marker_top_height_m(d.corners_px, intr.K, intr.D, T_base_camera, scene.cube_marker_size_m)
        return top - 0.5 * size

    # C: the scene as it stands
    dets, seen, truth = photo()
    matched = verify.match_cubes(seen, truth, 0.5 * size)
    result = verify.Verification(places_wanted=args.places, distance_reference="the simulator",
                                 distances=verify.distance_checks(matched), sim_matches=list(matched),
                                 info={"tool": "scripts/verify_calibration.py", "scene_file": args.scene})
    print(f"ground truth: {len(matched)} of {len(seen)} detected cubes matched")

    # A and B: the cube to move, on the table with nothing near it
    free = [d for d in dets if d.layer == 0
            and all(np.linalg.norm(d.position_m[:2] - o.position_m[:2]) > 0.08 for o in dets if o is not d)]
    if not free:
        print("verify_calibration: no free cube on the table to move; use another --scene", file=sys.stderr)
        return 1
    start = CubePose(free[0].marker_id, free[0].position_m, free[0].yaw_rad)
    places = verify.free_places(verify.DEFAULT_GRID, [t.position_m[:2] for t in truth],
                                [(b.x_m, b.y_m) for b in scene.boxes], start.position_m[:2])
    here = start
    for x, y in places:
        if len(result.places) >= args.places:
            break
        k = len(result.places)
        req = PickRequest(cube_center_m=here.position_m, finger_yaw_rad=here.yaw_rad,
                          place_center_m=(x, y, size / 2),
                          place_finger_yaw_rad=verify.place_yaw_rad(start.yaw_rad, k, args.turn),
                          transfer_center_z_m=0.15, cube_size_m=size)
        planner.obstacles = Obstacles(cube_size_m=size)
        try:
            segs = planner.plan_pick_and_place(req, sim.hold_q)
        except Unreachable as exc:
            print(f"  place ({x:.2f}, {y:.2f}): skipped, {exc}")
            continue
        labels = [s.label for s in segs]
        yaw = verify.commanded_yaw_rad(here.yaw_rad, kin.fk_tcp(segs[labels.index("close")].q_end),
                                       kin.fk_tcp(segs[labels.index("lower")].q_end))
        commanded = CubePose(start.marker_id, (x, y, size / 2), yaw)
        run_segments(sim, segs, lim)
        dets, seen, truth = photo()
        result.sim_matches += verify.match_cubes(seen, truth, 0.5 * size)
        near = [d for d in dets if d.marker_id == start.marker_id and math.hypot(d.position_m[0] - x,
                                                                                 d.position_m[1] - y) < 0.03]
        landed = min((t for t in truth if t.marker_id == start.marker_id),
                     key=lambda t: math.hypot(t.position_m[0] - x, t.position_m[1] - y))
        if near:
            check = verify.PlaceCheck(k + 1, commanded, CubePose(near[0].marker_id, near[0].position_m,
                                                                 near[0].yaw_rad), centre_z(near[0]), landed)
            here = check.measured
            print(f"  place ({x:.3f}, {y:.3f}): error xy {check.error_xy_m * 1000:.2f} mm, z "
                  f"{check.error_z_m * 1000:+.2f} mm, yaw {math.degrees(check.error_yaw_rad):+.3f} deg")
        else:
            check = verify.PlaceCheck(k + 1, commanded, None, truth=landed, note="not seen within 30 mm")
            here = commanded
            print(f"  place ({x:.2f}, {y:.2f}): the cube is not seen there")
        result.places.append(check)
    print(result.table())
    if args.out:
        verify.write_report(args.out, result.to_dict())
    problems = result.check_problems() + ([] if len(matched) >= 2 else ["check C: fewer than two cubes matched"])
    if problems:
        print("verify_calibration: " + "; ".join(problems), file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
