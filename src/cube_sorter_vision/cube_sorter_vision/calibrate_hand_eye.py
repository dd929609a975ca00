"""calibrate_hand_eye: the camera's pose in base_link from a marker the robot holds.

    ros2 run cube_sorter_vision calibrate_hand_eye --sim [--scene FILE] [--poses N] [--out FILE]
    ros2 run cube_sorter_vision calibrate_hand_eye --live [--pick X Y [--pick-yaw RAD] | --pick-free] [--no-prompt]
        [--put-back] [--poses N] [--hand-eye-guess FILE] [--camera-info FILE] [--out FILE]

Robot-world hand-eye calibration, camera fixed in the cell (spec Vision 2, seed II.B): the
gripper holds a marker cube with a constant transform X = T_flange_marker; the robot moves
through poses in view; each pose pairs A_i = T_base_flange (forward kinematics of the joint
angles) with B_i = T_camera_marker (ArUco detection with sub-pixel corners, solvePnP
IPPE_SQUARE); ``A_i X = Y B_i`` is solved with cv2.calibrateRobotWorldHandEye (Shah and Li,
the better by residual kept; samples that disagree with the rest, such as a marker pose
flipped by the plane ambiguity, are dropped and the solve repeated), then refined on the
corners' reprojection error (hand_eye_calibration.py); Y = T_base_camera is written with
save_hand_eye. The marker corners are the intersections of its border lines fitted to
sub-pixel edge points (``refine_marker_corners``), which removes the inward bias of
cornerSubPix on a blurred marker.

--sim: the scene's MuJoCo world is rendered from its cage camera. The calibration cube (the
scene's cube size and marker size, one marker of id --marker-id on the face along the TCP's
+y axis, the others blank) is drawn rigidly at the TCP, held between the fingers: this is
calibration imagery, not a grasp, so the renderer places it (a rendering-only body, no
physics). The robot poses are planned with CrsKinematics.ik (within joint limits, marker
facing the camera, diverse); the plan uses the scene's nominal camera pose, the solution
only the images and the joint angles. The result is compared with the true camera pose.
Samples whose marker is unseen or whose pose is ambiguous are skipped with a warning.

--live: the same calibration on a running cell, through the ROS graph only, so it works alike
on the real one (robot_node backend crs97, a real camera_node) and the simulated one
(robot_node backend mujoco, camera_node backend sim; there the cube is a scene cube, picked
and held by contact and friction). The ROS side is live_cell.py, the planning
hand_eye_live.py. In order:
1. Wait for robot/status and joint_states (--connect-timeout; not there: "is robot_node
   running?"), refuse a robot in error or e-stop, find the camera (camera/image_raw, its QoS
   matched; camera/trigger when offered). Intrinsics: --camera-info, else the camera_info
   sent with the frames.
2. The cube into the gripper. --pick X Y: a photo with the arm turned away (MotionPlanner
   plan_photo) gives the yaw (unless --pick-yaw) and the id (unless --marker-id) of the
   marker facing up nearest X, Y (through the guessed camera pose); cube_sorter_robot's
   MotionPlanner plans approach, open, descend, close, lift (tool down, collision-checked);
   the fingers close --grip-squeeze narrower than the cube (a firmer grip did not change the
   slip below). --pick-free: the same with the cube chosen in that photo: of the tops of
   stacks 0.36 to 0.56 m from the base axis (hand_eye_live.seen_cube_tops, through the guessed
   camera pose; box ids left out), the one with the most room around it whose pick and
   put-back the MotionPlanner fits, either finger axis, collision-checked against every cube
   seen (scripts/sort_cubes.sh --calibrate uses it). Without --pick: the tool points down at LOAD_TCP_M with open fingers, the
   operator puts the cube between them and presses Enter (--no-prompt: no wait), the
   fingers close. Either way the grip is checked (robot/
   status gripper_opening_m within motion.GRIP_WIDTH_TOLERANCE_M of the cube size, after
   closing and after the lift): holding nothing is refused.
3. The poses: he.plan_poses with the guess (--hand-eye-guess, default the config's
   hand_eye/sim_default.yaml; to about 5 deg and 5 cm) and the nominal T_flange_marker of
   the face along the TCP's +y; the waist in front and the elbow as at home (q3 <= 0); the
   marker centre in hand_eye_live.CALIBRATION_REGION_M (0.15 m and more above the table);
   spares for skipped ones; visited in a short tour (hand_eye_live.order_poses).
4. Per pose: a joint-space move (trajectory.rest_to_rest at --speed-scale, checked by FK to
   keep the arm, the gripper and the cube --min-height above the table, else through the
   lifted waypoint above the pick, else the pose is skipped), --settle-s of robot time after
   robot/status reports the trajectory finished, a frame stamped after that (triggered), the
   joint state stamped nearest the frame (within --max-stamp-gap, the arm at rest). The
   same marker is on all six faces, so several may be in the image: the detection kept is
   the one whose normal and centre, through the guess, match the calibrated face (within
   30 deg and 150 mm; adjacent faces are 90 deg apart); none or two: skipped. One line per
   pose: "pose n/N: seen: ..." or "pose n/N: skipped: why".
5. The solve and the YAML as in --sim (source "calibrate_hand_eye --live, robot_node backend
   ..."). When /sim/world_state is published (the mujoco backend) and simulates --scene's
   cubes, the result is compared with that scene's true camera pose, and the tool prints
   how far the held cube moved in the grip over the samples (the model assumes it does not)
   and how well FK matches the simulated flange. No bounds are enforced in --live.
6. --put-back: the cube back where it was picked (the planner's lower, open, retreat), or,
   loaded by hand, the fingers open at the loading pose.
Measured in simulation (one cube, default settings, 15 poses, ~10 s of wall time): 0.9 to
1.8 mm and 0.05 to 0.09 deg from the true camera pose, short of issue 4's 0.5 mm / 0.05 deg:
in the MuJoCo model the grasped cube slides along the finger pads while the arm moves (about
proportionally to the speed: 1.1 to 1.8 mm over a run at the default 10 %, 4.5 mm at 50 %;
in a trial MuJoCo's noslip solver did not stop it), and the solve assumes a constant
T_flange_marker.
Not checked during --live moves: the arm against itself and the held cube, and anything on
the table (keep the region in front of the robot clear above --min-height). Ctrl-C stops the
tool, not a move robot_node is running (use robot/estop).

Output: per sample a line; the residuals of the solve (marker position [mm] and rotation
[deg] through the robot against through the camera, corner reprojection [px]); in --sim the
errors of T_base_camera against the truth (translation [mm], rotation [deg]); the YAML
(--out, default $CUBE_SORTER_CONFIG/hand_eye/calibrated.yaml) with T_base_camera,
T_flange_marker, the residuals and the samples.

Exit status: 0 ok; 1 refused or failed (reason on stderr: too few samples, poses not diverse,
outside the sim bounds, no robot_node or camera_node, robot in error or e-stop, a move
refused, a grasp holding nothing, timeouts); 2 bad arguments.

The code: this file is the command line; hand_eye_run_sim.py and hand_eye_run_live.py are the
two runs, hand_eye_marker.py the marker in the images, hand_eye_solve.py the solve of the
samples and the YAML, hand_eye_calibration.py the maths.
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import Sequence

from cube_sorter_robot.files import config_path, default_scene_file

from .camera_info import CameraInfoError
from .cli_types import fraction as _fraction, run_command
from .cli_types import non_negative_float as _non_negative_float, pair as _pair, positive_float as _positive_float, \
    positive_int as _positive_int
from .hand_eye_calibration import HandEyeCalibrationError
from .hand_eye_run_live import run_live
from .hand_eye_run_sim import run_sim
from .hand_eye_solve import MIN_SAMPLES, CliError

PROG = "calibrate_hand_eye"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Robot-world hand-eye calibration: the fixed camera's pose in base_link "
        "from a marker cube held by the robot (A_i X = Y B_i).",
        epilog="Exit status: 0 ok, 1 refused or failed (reason on stderr), 2 bad arguments.")
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--sim", action="store_true", help="calibrate the simulated camera and compare with the truth")
    mode.add_argument("--live", action="store_true",
                      help="drive the cell through robot_node and camera_node (the real one or the simulated one)")
    parser.add_argument("--scene", default=None, help="scene YAML (default $CUBE_SORTER_CONFIG/scenes/default.yaml)")
    parser.add_argument("--poses", type=_positive_int, default=20, help="poses to plan (default %(default)s)")
    parser.add_argument("--min-samples", type=_positive_int, default=MIN_SAMPLES,
                        help="refuse with fewer usable samples (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the pose planner (default %(default)s)")
    parser.add_argument("--resolution", type=_pair, default=None, metavar="WxH",
                        help="render at this size, same field of view (default: the scene camera's)")
    parser.add_argument("--camera-info", metavar="FILE", help="camera_info YAML to measure the marker with "
                        "(default in --sim: the true intrinsics of the simulated camera)")
    parser.add_argument("--marker-id", type=int, default=None,
                        help="id of the calibration marker (default: the highest id the scene does not use)")
    parser.add_argument("--marker-size", type=_positive_float, default=None, metavar="M",
                        help="side of the marker [m] (default: the scene's cube marker)")
    parser.add_argument("--cube-size", type=_positive_float, default=None, metavar="M",
                        help="edge of the calibration cube [m] (default: the scene's cube)")
    parser.add_argument("--method", choices=["best", "shah", "li"], default="best",
                        help="cv2.calibrateRobotWorldHandEye method; best: both, the smaller residual kept")
    parser.add_argument("--no-refine", action="store_true", help="skip the reprojection refinement")
    parser.add_argument("--no-bounds", action="store_true",
                        help="--sim: write the result even when it misses the accuracy bounds")
    parser.add_argument("--out", default=None, metavar="FILE",
                        help="hand-eye YAML to write atomically (default $CUBE_SORTER_CONFIG/hand_eye/calibrated.yaml)")
    parser.add_argument("--save-images", metavar="DIR", help="--sim: also write the rendered images")
    live = parser.add_argument_group("--live")
    live.add_argument("--pick", type=float, nargs=2, metavar=("X", "Y"), default=None,
                      help="pick the cube lying on the table at X, Y [m, base_link] (layer 0) instead of "
                      "having the operator put one between the fingers")
    live.add_argument("--pick-free", action="store_true",
                      help="pick a cube chosen in a photo through the guessed camera pose: the top of a stack "
                      "within reach that a collision-free pick fits (instead of --pick X Y)")
    live.add_argument("--pick-yaw", type=float, default=None, metavar="RAD",
                      help="yaw [rad] of the cube to pick (default: measured in a photo)")
    live.add_argument("--no-prompt", action="store_true",
                      help="do not wait for Enter before closing the fingers on a cube put in by hand")
    live.add_argument("--put-back", action="store_true",
                      help="at the end put the cube back where it was picked (or open the fingers at the "
                      "loading pose)")
    live.add_argument("--hand-eye-guess", metavar="FILE", default=None,
                      help="rough camera pose to plan the poses with and to tell the cube's faces apart "
                      "(default $CUBE_SORTER_CONFIG/hand_eye/sim_default.yaml); the result uses only the images "
                      "and the joint states")
    live.add_argument("--speed-scale", type=_fraction, default=0.1,
                      help="fraction of the arm's velocity and acceleration limits (default %(default)s: in "
                      "simulation the held cube slides in the grip about in proportion to the speed)")
    live.add_argument("--settle-s", type=_non_negative_float, default=0.3, metavar="S",
                      help="robot-clock seconds to wait after a move before the frame (default %(default)s)")
    live.add_argument("--min-height", type=_non_negative_float, default=0.05, metavar="M",
                      help="the arm, the gripper and the held cube stay this far above the table (default "
                      "%(default)s m)")
    live.add_argument("--grip-squeeze", type=_non_negative_float, default=None, metavar="M",
                      help="close the fingers to this much less than the cube's size: the pads stop on its "
                      "faces and press (default: as the sorting job, cube_sorter_robot.motion.CLOSE_SQUEEZE_M)")
    live.add_argument("--lift-height", type=_positive_float, default=0.25, metavar="M",
                      help="--pick: z of the cube's centre after the lift (default %(default)s m)")
    live.add_argument("--connect-timeout", type=_positive_float, default=5.0, metavar="S",
                      help="wall seconds to wait for robot_node and camera_node (default %(default)s)")
    live.add_argument("--frame-timeout", type=_positive_float, default=20.0, metavar="S",
                      help="wall seconds to wait for a frame (default %(default)s)")
    live.add_argument("--move-timeout", type=_positive_float, default=30.0, metavar="S",
                      help="wall seconds a move may take beyond three times its duration (default %(default)s)")
    live.add_argument("--max-stamp-gap", type=_positive_float, default=0.05, metavar="S",
                      help="largest difference between a frame's stamp and its joint state's (default %(default)s)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    raw = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(remove_ros_args([PROG] + raw)[1:])
    if args.marker_id is not None and args.marker_id < 0:
        parser.error(f"--marker-id must be >= 0, got {args.marker_id}")
    if args.pick is not None and not all(math.isfinite(v) for v in args.pick):
        parser.error(f"--pick needs two finite numbers X Y [m], got {args.pick}")
    if args.pick_yaw is not None and (args.pick is None or not math.isfinite(args.pick_yaw)):
        parser.error("--pick-yaw needs --pick and a finite angle [rad]")
    if args.pick_free and args.pick is not None:
        parser.error("give --pick X Y or --pick-free, not both")
    if args.sim and (args.pick or args.pick_free or args.put_back or args.hand_eye_guess):
        parser.error("--pick, --pick-free, --put-back and --hand-eye-guess are for --live")
    args.scene = args.scene or default_scene_file()
    args.out = args.out or config_path("hand_eye", "calibrated.yaml")
    args.hand_eye_guess = args.hand_eye_guess or config_path("hand_eye", "sim_default.yaml")
    # ValueError, OSError: a bad scene file, an unwritable path ...
    return run_command(PROG, lambda: run_live(args, [PROG] + raw, PROG) if args.live else run_sim(args),
                       (CliError, HandEyeCalibrationError, CameraInfoError, ValueError, OSError))


if __name__ == "__main__":
    raise SystemExit(main())
