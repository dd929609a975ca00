"""verify_calibration: the seed's calibration checks on a running cell, through the ROS graph.

    ros2 run cube_sorter_vision verify_calibration --live (--cube-id ID | --pick X Y)
        [--places N] [--grid RMIN RMAX RSTEP AZMIN AZMAX AZSTEP] [--turn RAD] [--truth FILE]
        [--out FILE] [--no-put-back] [--scene FILE] [--hand-eye FILE] [--speed-scale S]

Checks a camera + hand-eye calibration the way the seed's authors did (spec Vision 3, seed
II.C), on the real CRS97 (robot_node backend crs97, a real camera_node) or the simulated
cell (robot_node backend mujoco, camera_node backend sim), through robot_node, camera_node
and marker_detector_node only: what is checked is what the cell's own pipeline publishes on
vision/markers, made with the calibration marker_detector_node was started with. The
maths, the grid and the report are verify.py (no ROS); the ROS side is live_cell.py; the
motions are cube_sorter_robot's MotionPlanner (collision-checked, tool down).

In order:
1. Connect (--connect-timeout): robot/status and joint_states ("is robot_node running?"),
   camera/image_raw and camera/trigger, vision/markers; a robot in error or e-stop is
   refused. marker_detector_node's parameters (cell_file, hand_eye_file) give the default sizes and --hand-eye.
2. Photo: the arm out of the camera's view (MotionPlanner.plan_photo), --settle-s of robot
   time after robot/status reports the move finished, a frame triggered, and the
   vision/markers message of that frame (stamped at or after that moment).
3. The cube: --cube-id ID (exactly one cube of that id seen) or the cube seen nearest
   --pick X Y (within --pick-radius). The other cubes, the refused (tilted) ones and the
   boxes (seen, else --scene's) are the motions' obstacles and keep the places free.
4. Check A: --places free places of --grid (verify.free_places: away from every cube seen,
   the moved one's start included, and from the boxes; spread out) are visited in turn: pick
   the cube where the camera saw it last (as the seed did, so landing errors do not add up;
   at the commanded place when it was not seen), put it down turned by +-turn, photo; the
   cube of that id nearest the place (within --search-radius) is compared with the
   commanded place: xy, z (from the marker's apparent size, verify.marker_top_height_m with
   the hand-eye file and the frame's camera_info; the published z is rounded to a layer)
   and yaw. The commanded yaw is the robot's: the finger yaw at the release (forward
   kinematics of the planned joints) plus the face the fingers hold (from the pick). A place
   the planner cannot reach is replaced by the next free one. The robot's place is the
   reference (the seed's check); what it cannot see is the part of a camera offset along
   the finger pads, which the grasp hides (the fingers centre the cube only in the direction
   they close); the turns (--turn) show some of it.
5. Check B: the displacement and turn between consecutive measured places, measured against
   commanded (verify.relative_checks).
6. Check C (optional): the distances between every pair of cubes of the first photo against
   --truth (a scene file or a YAML with its 'cubes' list), else against the simulator when
   sim/world_state is published (robot_node's mujoco backend); with the simulator every
   detected cube of every photo is also compared with the simulator's pose, and each place
   with where the cube truly landed (the table says "sim truth").
7. --put-back (default): the cube back where it was first seen, then a last photo.
Then the table of errors (mean and max of the absolute values, mm and deg) and the report
(--out, .json or .yaml, written atomically; verify.Verification.to_dict).

Measured on the simulated cell (test/test_verify_calibration_live.py: three cubes, the
simulator's true calibration, three places, ~6 s): place errors 0.7 mm mean / 1.1 mm max in
xy, 0.2 mm in height, 0.04 deg in yaw; moves 1.0 mm / 0.03 deg; distances 0.001 mm. The
detection is within 0.01 mm of the simulator: the place error is how the cube lands (it
slides a little in the grip; more at higher --speed-scale: 1.6 mm mean at 0.95). A marker
turned to a multiple of 90 deg in the image is measured worse by the detector (up to 0.3 deg
and 2 to 3 mm of height from its size).

Exit status: 0 every check ran; 1 a check could not run (reason on stderr; the report is
written when a photo was taken) or the cell failed (no robot_node, camera_node or
marker_detector_node, a robot error, a refused move, a grasp holding nothing, timeouts);
2 bad arguments.
Not checked by the tool: the arm's links against cubes and boxes (MotionPlanner does not).
Ctrl-C stops the tool, not a move robot_node is running (use robot/estop).
"""
from __future__ import annotations

import argparse
import datetime
import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from cube_sorter_robot.transforms import yaw_of_quat_wxyz

from . import verify
from .cli_types import fraction as _fraction, non_negative_float as _non_negative_float
from .cli_types import positive_float as _positive_float, positive_int as _positive_int
from .verify import CubePose

PROG = "verify_calibration"
DETECTOR_NODE = "marker_detector_node"


class CliError(Exception):
    """A failure to report in one line with exit status 1."""


@dataclass(frozen=True)
class SeenCube:
    """A cube marker of one photo: its pose, layer and image corners (4, 2) [px]."""

    pose: CubePose
    layer: int
    corners_px: np.ndarray


@dataclass
class Photo:
    """One photo's markers: cubes, refused (tilted) cube positions, boxes (id, x, y, yaw),
    the frame's intrinsics (K, D; None without camera_info), the simulator's cubes."""

    stamp_s: float
    cubes: list[SeenCube]
    refused_m: list[tuple[float, float, float]]
    boxes: list[tuple[int, float, float, float]]
    K_D: tuple[np.ndarray, np.ndarray] | None
    sim_cubes: list[CubePose] | None


class LiveVerification:
    """The run on a cell (module docstring); ``run()`` returns the exit status."""

    def __init__(self, args, cell):
        from cube_sorter_robot.motion import MotionConfig, MotionPlanner
        from cube_sorter_robot.kinematics import CrsKinematics

        self.args, self.cell = args, cell
        self.kin = CrsKinematics()
        self.motion = MotionPlanner(self.kin, MotionConfig(speed_scale=args.speed_scale))
        self.result = verify.Verification(places_wanted=args.places)
        self.scene = None                 # a Scene (--scene) or the detector's Cell: the sizes
        self.known_boxes: tuple = ()      # --scene's boxes, for those a photo misses
        self.T_base_camera = None
        self.q_ref: np.ndarray | None = None
        self.photos = 0

    # -- motion -------------------------------------------------------------------------------
    def run_segment(self, seg) -> float | None:
        """Execute a motion.Segment; the robot time a move ended (None for the gripper)."""
        if seg.kind == "gripper":
            self.cell.gripper(seg.opening_m)
            return None
        t_end = None
        if seg.points:
            t_end = self.cell.execute(seg.points, seg.label, 3.0 * seg.duration_s + self.args.move_timeout)
        self.q_ref = np.array(seg.q_end, float)
        return t_end

    def grip_check(self, when: str) -> None:
        from cube_sorter_robot.motion import GRIP_WIDTH_TOLERANCE_M

        from .hand_eye_live import grip_problem

        opening = float(self.cell.status.gripper_opening_m)
        problem = grip_problem(opening, self.scene.cube_size_m, GRIP_WIDTH_TOLERANCE_M)
        if problem is not None:
            raise CliError(f"grip check {when}: {problem}")

    def move_cube(self, cube: CubePose, place_xy: tuple[float, float], place_yaw_rad: float, photo: Photo,
                  label: str) -> CubePose | None:
        """Pick ``cube`` and put it down at ``place_xy`` turned to ``place_yaw_rad``; the
        commanded pose (the robot's: yaw from the planned joints), or None when the planner
        finds no motion (nothing moved)."""
        from cube_sorter_robot.motion import PickRequest, Unreachable

        size = self.scene.cube_size_m
        tallest = max([c.pose.position_m[2] for c in photo.cubes] + [cube.position_m[2]])
        request = PickRequest(cube_center_m=cube.position_m, finger_yaw_rad=cube.yaw_rad,
                              place_center_m=(place_xy[0], place_xy[1], 0.5 * size),
                              place_finger_yaw_rad=place_yaw_rad,
                              transfer_center_z_m=max(self.args.carry_height, tallest + size + 0.02), cube_size_m=size)
        self.motion.obstacles = self.obstacles(photo)
        try:
            segments = self.motion.plan_pick_and_place(request, self.q_ref)
        except Unreachable as exc:
            print(f"{label} ({place_xy[0]:.3f}, {place_xy[1]:.3f}): no motion ({exc})", flush=True)
            return None
        labels = [s.label for s in segments]
        q_grasp, q_release = segments[labels.index("close")].q_end, segments[labels.index("lower")].q_end
        lift = labels.index("lift")
        for k, seg in enumerate(segments):
            self.run_segment(seg)
            if seg.label == "close":
                try:
                    self.grip_check(f"at the pick ({cube.position_m[0]:.3f}, {cube.position_m[1]:.3f})")
                except CliError:
                    self.cell.gripper(self.motion.config.open_width_m)
                    self.run_segment(segments[lift])     # up again, empty-handed
                    raise
            elif k == lift:
                self.grip_check("after the lift")
        yaw = verify.commanded_yaw_rad(cube.yaw_rad, self.kin.fk_tcp(q_grasp), self.kin.fk_tcp(q_release))
        return CubePose(cube.marker_id, (place_xy[0], place_xy[1], 0.5 * size), yaw, cube.name)

    def obstacles(self, photo: Photo):
        """What the motions avoid: the photo's cubes (a stacked one with the column under it),
        its refused cubes, and the boxes (seen, else the --scene's)."""
        from cube_sorter_robot.motion import BoxObstacle, Obstacles

        size = self.scene.cube_size_m
        centres, yaws = [], []
        for c in photo.cubes:
            x, y, z = c.pose.position_m
            for k in range(max(c.layer, 0)):
                centres.append((x, y, (k + 0.5) * size))
                yaws.append(c.pose.yaw_rad)
            centres.append((x, y, z))
            yaws.append(c.pose.yaw_rad)
        centres += photo.refused_m
        yaws += [0.0] * len(photo.refused_m)
        sc = self.scene
        boxes = tuple(BoxObstacle(center_xy_m=(x, y), yaw_rad=yaw, inner_size_m=tuple(sc.box_inner_size_m),
                                  wall_thickness_m=sc.box_wall_thickness_m, wall_height_m=sc.box_wall_height_m)
                      for _, x, y, yaw in self.boxes(photo))
        return Obstacles(cube_centers_m=np.array(centres, float).reshape(-1, 3), cube_yaws_rad=np.array(yaws, float),
                         cube_size_m=size, boxes=boxes)

    def boxes(self, photo: Photo) -> list[tuple[int, float, float, float]]:
        seen = {b[0] for b in photo.boxes}
        return photo.boxes + [(b.marker_id, b.x_m, b.y_m, b.yaw_rad)
                              for b in self.known_boxes if b.marker_id not in seen]

    # -- photos -------------------------------------------------------------------------------
    def photo(self, label: str) -> Photo:
        """The arm out of view, then the markers of a frame taken after it stopped."""
        from cube_sorter_robot.motion import Unreachable
        from cube_sorter_robot.scene import box_from_marker_pose

        from cube_sorter_interfaces.msg import Marker

        from cube_sorter_robot.robot_client import stamp_s
        from .ros_image import msg_to_intrinsics, pose_to_matrix

        try:
            seg = self.motion.plan_photo(self.q_ref)
        except Unreachable as exc:
            raise CliError(f"cannot move the arm out of the camera's view: {exc}") from None
        t_end = self.run_segment(seg)
        t_ready = (t_end if t_end is not None else self.cell.robot_time_s()) + self.args.settle_s
        self.cell.wait_robot_time(t_ready, self.args.photo_timeout)
        markers, _image, info = self.cell.photo_markers(t_ready, self.args.photo_timeout)
        if markers.header.frame_id and markers.header.frame_id != "base_link":
            raise CliError(f"vision/markers are in frame '{markers.header.frame_id}', expected base_link")
        self.photos += 1
        t = stamp_s(markers.header.stamp)
        cubes, refused, boxes = [], [], []
        for m in markers.markers:
            p = m.pose.position
            if m.kind == Marker.KIND_REFUSED_CUBE:
                refused.append((p.x, p.y, p.z))
            elif m.kind == Marker.KIND_BOX:
                x, y, yaw = box_from_marker_pose(self.scene, (p.x, p.y, p.z), pose_to_matrix(m.pose)[:3, :3])
                boxes.append((int(m.marker_id), x, y, yaw))
            elif m.kind == Marker.KIND_CUBE:
                q = m.pose.orientation
                cubes.append(SeenCube(CubePose(m.marker_id, (p.x, p.y, p.z), yaw_of_quat_wxyz(q.w, q.x, q.y, q.z)),
                                      int(m.layer), np.array(m.image_corners, float).reshape(4, 2)))
        K_D = None
        if info is not None:
            try:
                intr = msg_to_intrinsics(info)
                K_D = (intr.K, intr.D)
            except ValueError:
                K_D = None
        sim = None
        world = self.cell.world_state_near(t)
        if world is not None and abs(world[0] - t) < 0.5:   # the scene is at rest: near enough
            sim = []
            for c in world[1].cubes:
                q, p = c.pose.orientation, c.pose.position
                sim.append(CubePose(c.marker_id, (p.x, p.y, p.z), yaw_of_quat_wxyz(q.w, q.x, q.y, q.z), c.name))
        print(f"photo {self.photos} ({label}): {len(cubes)} cubes, {len(refused)} refused, {len(boxes)} boxes seen "
              f"(frame at robot time {t:.2f} s)", flush=True)
        return Photo(t, cubes, refused, boxes, K_D, sim)

    def centre_z_from_size(self, photo: Photo, cube: SeenCube) -> float | None:
        if photo.K_D is None:
            return None
        try:
            top = verify.marker_top_height_m(cube.corners_px, photo.K_D[0], photo.K_D[1], self.T_base_camera,
                                             self.scene.cube_marker_size_m)
        except ValueError:
            return None
        return top - 0.5 * self.scene.cube_size_m

    def record_sim(self, photo: Photo) -> None:
        if photo.sim_cubes is None:
            return
        if self.result.sim_matches is None:
            self.result.sim_matches = []
        self.result.sim_matches += verify.match_cubes([c.pose for c in photo.cubes], photo.sim_cubes,
                                                      0.5 * self.scene.cube_size_m)

    # -- the steps ----------------------------------------------------------------------------
    def choose_cube(self, photo: Photo) -> SeenCube:
        seen = ", ".join(f"id {c.pose.marker_id} at ({c.pose.position_m[0]:.3f}, {c.pose.position_m[1]:.3f})"
                         for c in photo.cubes) or "no cube"
        if self.args.cube_id is not None:
            found = [c for c in photo.cubes if c.pose.marker_id == self.args.cube_id]
            if len(found) != 1:
                raise CliError(f"--cube-id {self.args.cube_id}: {len(found)} such cubes seen ({seen}); "
                               "name one cube seen once, or use --pick X Y")
            return found[0]
        x, y = self.args.pick
        if not photo.cubes:
            raise CliError(f"--pick {x} {y}: the camera sees no cube")
        best = min(photo.cubes, key=lambda c: math.hypot(c.pose.position_m[0] - x, c.pose.position_m[1] - y))
        d = math.hypot(best.pose.position_m[0] - x, best.pose.position_m[1] - y)
        if d > self.args.pick_radius:
            raise CliError(f"--pick {x} {y}: no cube within {self.args.pick_radius * 1000:.0f} mm (nearest "
                           f"{d * 1000:.0f} mm away; seen: {seen})")
        return best

    def check_distances(self, photo: Photo) -> None:
        """Check C on the first photo: against --truth, else against the simulator."""
        if self.args.truth:
            reference, what = verify.load_reference_cubes(self.args.truth, self.scene.cube_size_m), self.args.truth
        elif photo.sim_cubes is not None:
            reference, what = photo.sim_cubes, "the simulator"
        else:
            print("check C: not run (no --truth, no simulator)", flush=True)
            return
        matches = verify.match_cubes([c.pose for c in photo.cubes], reference, self.args.match_radius)
        self.result.distance_reference = os.path.basename(what) if self.args.truth else what
        self.result.distances = verify.distance_checks(matches)
        print(f"check C: {len(matches)} of {len(photo.cubes)} cubes seen matched in {what} (same id, within "
              f"{self.args.match_radius * 1000:.0f} mm), {len(self.result.distances)} pairs", flush=True)
        if len(matches) < 2:
            self.result.problems.append(f"check C: {len(matches)} cube(s) of the photo matched in {what}, two "
                                        "or more needed (is it the cell's truth? --match-radius?)")

    def measure_place(self, index: int, commanded: CubePose, photo: Photo) -> verify.PlaceCheck:
        near = [c for c in photo.cubes if c.pose.marker_id == commanded.marker_id]
        near.sort(key=lambda c: float(np.hypot(*(c.pose.xyz[:2] - commanded.xyz[:2]))))
        truth = None
        if photo.sim_cubes is not None:
            same = [c for c in photo.sim_cubes if c.marker_id == commanded.marker_id]
            if same:
                truth = min(same, key=lambda c: float(np.linalg.norm(c.xyz[:2] - commanded.xyz[:2])))
        if not near or np.hypot(*(near[0].pose.xyz[:2] - commanded.xyz[:2])) > self.args.search_radius:
            return verify.PlaceCheck(index, commanded, None, truth=truth,
                                     note=f"not seen within {self.args.search_radius * 1000:.0f} mm of the place")
        seen = near[0]
        return verify.PlaceCheck(index, commanded, seen.pose, self.centre_z_from_size(photo, seen), truth)

    def connect(self) -> None:
        from cube_sorter_robot.cell import load_cell
        from cube_sorter_robot.scene import load_scene

        from .hand_eye import load_hand_eye

        cell, args = self.cell, self.args
        cell.wait_for_robot(args.connect_timeout)
        print(f"robot_node: backend {cell.backend}, {cell.status.state_name}", flush=True)
        cell.wait_idle(args.move_timeout)
        cell.connect_camera(args.connect_timeout)
        cell.connect_detector(args.connect_timeout)
        detector = cell.remote_parameters(DETECTOR_NODE, ["cell_file", "hand_eye_file"], 3.0)
        cell_file = detector.get("cell_file")
        if not args.scene and not cell_file:
            raise CliError(f"{DETECTOR_NODE} did not tell its cell_file: pass --scene (or start it with "
                           "-p cell_file:=...)")
        # the sizes: the scene given (its boxes stand in for any a photo misses), else the detector's cell
        self.scene = load_scene(args.scene) if args.scene else load_cell(cell_file)
        self.known_boxes = tuple(self.scene.boxes) if args.scene else ()
        hand_eye = args.hand_eye or detector.get("hand_eye_file") or (None if args.scene else self.scene.hand_eye_file)
        if not hand_eye:
            raise CliError(f"{DETECTOR_NODE} did not tell its hand-eye file: pass --hand-eye")
        scene = args.scene or cell_file
        self.T_base_camera = load_hand_eye(hand_eye)
        print(f"checking the calibration of {DETECTOR_NODE}: hand-eye {hand_eye}; scene {scene}", flush=True)
        self.result.info.update({"tool": "verify_calibration --live", "robot_backend": cell.backend,
                                 "scene_file" if args.scene else "cell_file": str(scene),
                                 "hand_eye_file": str(hand_eye),
                                 "grid": args.grid.describe(), "places_wanted": args.places,
                                 "turn_deg": round(math.degrees(args.turn), 3), "speed_scale": args.speed_scale})
        self.q_ref = cell.joint_positions()

    def run(self) -> int:
        from .live_cell import CellError

        started = time.monotonic()
        self.result.info["started_utc"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        self.connect()
        try:
            self.measure(started)
        except (CliError, CellError, ValueError, OSError) as exc:
            if self.photos:
                self.result.problems.append(f"aborted: {exc}")
                self.write()
            raise
        problems = self.write()
        print(f"done in {time.monotonic() - started:.1f} s; report {self.args.out}", flush=True)
        if problems:
            print(f"{PROG}: " + "; ".join(problems), file=sys.stderr, flush=True)
            return 1
        return 0

    def write(self) -> list[str]:
        problems = self.result.check_problems()
        print(self.result.table(), flush=True)
        verify.write_report(self.args.out, self.result.to_dict())
        return problems

    def measure(self, started: float) -> None:
        args = self.args
        first = self.photo("the scene as it stands")
        self.record_sim(first)
        self.check_distances(first)
        seen = self.choose_cube(first)
        start = seen.pose
        self.result.info["cube"] = {"start": start.to_dict(), "layer": seen.layer}
        print(f"cube to move: id {start.marker_id} at ({start.position_m[0]:.3f}, {start.position_m[1]:.3f}, "
              f"{start.position_m[2]:.3f}) m, yaw {math.degrees(start.yaw_rad):.1f} deg", flush=True)
        occupied = [c.pose.position_m[:2] for c in first.cubes] + [p[:2] for p in first.refused_m]
        free = verify.free_places(args.grid, occupied, [b[1:3] for b in self.boxes(first)], start.position_m[:2],
                                  args.clearance, args.box_clearance)
        print(f"{len(free)} free places on the grid ({args.grid.describe()})", flush=True)
        here, photo = start, first
        for xy in free:
            if len(self.result.places) >= args.places:
                break
            k = len(self.result.places)
            yaw = verify.place_yaw_rad(start.yaw_rad, k, args.turn)
            commanded = self.move_cube(here, xy, yaw, photo, f"place {k + 1}/{args.places}")
            if commanded is None:
                continue                     # the next free place instead
            photo = self.photo(f"place {k + 1}")
            self.record_sim(photo)
            check = self.measure_place(k + 1, commanded, photo)
            # picked again where it is seen (the seed's way): a cube that landed off the place is
            # gripped centred again, so landing errors do not add up from place to place
            here = check.measured if check.measured is not None else commanded
            self.result.places.append(check)
            print(_place_line(check, args.places), flush=True)
        if len(self.result.places) < args.places:
            unreachable = len(free) - len(self.result.places)
            self.result.places_note = (f"the grid has {len(free)} free place(s), {unreachable} of them out of the "
                                       "planner's reach: widen --grid or lower --clearance / --box-clearance")
        if args.put_back and here is not start:
            back = self.move_cube(here, start.position_m[:2], start.yaw_rad, photo, "put back")
            if back is None:
                self.result.problems.append("put back: no motion back to where the cube was; it stays at "
                                            f"({here.position_m[0]:.3f}, {here.position_m[1]:.3f})")
            else:
                last = self.photo("put back")
                self.record_sim(last)
                again = self.measure_place(0, back, last)
                self.result.info["put_back"] = again.to_dict()
                what = (f"seen {again.error_xy_m * 1000:.1f} mm from where it was first seen"
                        if again.measured is not None else "not seen there")
                print(f"put back: the cube is at ({start.position_m[0]:.3f}, {start.position_m[1]:.3f}) m again, "
                      f"{what}", flush=True)
        self.result.info["wall_s"] = round(time.monotonic() - started, 2)
        self.result.info["photos"] = self.photos


def _place_line(check: verify.PlaceCheck, total: int) -> str:
    c = check.commanded
    head = (f"place {check.index}/{total} at ({c.position_m[0]:.3f}, {c.position_m[1]:.3f}) m, yaw "
            f"{math.degrees(c.yaw_rad):.1f} deg: ")
    if check.measured is None:
        return head + check.note
    m = check.measured
    z = f"{check.error_z_m * 1000:+.2f} mm" if check.error_z_m is not None else "n/a"
    line = (head + f"measured ({m.position_m[0]:.4f}, {m.position_m[1]:.4f}) m, yaw {math.degrees(m.yaw_rad):.2f} "
            f"deg; error xy {check.error_xy_m * 1000:.2f} mm, z {z}, yaw {math.degrees(check.error_yaw_rad):+.3f} deg")
    if check.truth is not None:
        line += (f" (simulator: landed {check.landing_error_xy_m * 1000:.2f} mm from the place, detected "
                 f"{check.truth_error_xy_m * 1000:.2f} mm from it)")
    return line


def run_live(args, ros_args: Sequence[str]) -> int:
    from .live_cell import CellError, LiveCell

    try:
        with LiveCell(PROG, ros_args) as cell:
            return LiveVerification(args, cell).run()
    except CellError as exc:
        raise CliError(str(exc)) from None


# =========================================================================== the command line
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="The seed's calibration checks on a running cell (robot_node, camera_node, "
        "marker_detector_node): the robot puts a cube at known places, the camera measures them.",
        epilog="Exit status: 0 every check ran, 1 one could not or the cell failed (reason on stderr), "
        "2 bad arguments. The in-process simulation benchmark is scripts/verify_calibration.py.")
    parser.add_argument("--live", action="store_true",
                        help="drive the cell through the ROS graph (required: the only mode of this tool)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--cube-id", type=int, default=None, metavar="ID",
                       help="move the cube with this marker id (seen exactly once)")
    which.add_argument("--pick", type=float, nargs=2, default=None, metavar=("X", "Y"),
                       help="move the cube seen nearest X, Y [m, base_link]")
    parser.add_argument("--pick-radius", type=_positive_float, default=0.05, metavar="M",
                        help="--pick: the cube within this distance (default %(default)s m)")
    parser.add_argument("--places", type=_positive_int, default=4,
                        help="places to put the cube down at, 2 or more (default %(default)s)")
    d = verify.DEFAULT_GRID
    parser.add_argument("--grid", type=float, nargs=6, default=None,
                        metavar=("RMIN", "RMAX", "RSTEP", "AZMIN", "AZMAX", "AZSTEP"),
                        help=f"candidate places: radii [m] and azimuths [deg] from the base axis (default "
                        f"{d.r_min_m} {d.r_max_m} {d.r_step_m} {d.az_min_deg:g} {d.az_max_deg:g} {d.az_step_deg:g})")
    parser.add_argument("--clearance", type=_positive_float, default=verify.CUBE_CLEARANCE_M, metavar="M",
                        help="a place this far from every cube seen (default %(default)s m)")
    parser.add_argument("--box-clearance", type=_positive_float, default=verify.BOX_CLEARANCE_M, metavar="M",
                        help="a place this far from every box centre (default %(default)s m)")
    parser.add_argument("--turn", type=float, default=0.3, metavar="RAD",
                        help="the cube is put down turned by +-RAD from its first yaw, alternately (default "
                        "%(default)s rad; 0: no turn)")
    parser.add_argument("--truth", metavar="FILE", default=None,
                        help="check C: the cubes' true positions (a scene file, or YAML with its 'cubes' list)")
    parser.add_argument("--match-radius", type=_positive_float, default=0.02, metavar="M",
                        help="check C: a cube seen matches a true one of its id within this (default %(default)s m)")
    parser.add_argument("--search-radius", type=_positive_float, default=0.05, metavar="M",
                        help="check A: the cube is looked for this far around the place (default %(default)s m)")
    parser.add_argument("--put-back", action=argparse.BooleanOptionalAction, default=True,
                        help="put the cube back where it was at the end (default: yes)")
    parser.add_argument("--out", default="verify_calibration.json", metavar="FILE",
                        help="the report, .json or .yaml, written atomically (default %(default)s)")
    parser.add_argument("--scene", default=None, metavar="FILE",
                        help=f"scene YAML: cube size, marker size, box geometry, and boxes for those a photo misses "
                        f"(default: {DETECTOR_NODE}'s cell_file: sizes only, boxes as seen)")
    parser.add_argument("--hand-eye", default=None, metavar="FILE",
                        help=f"the hand-eye YAML {DETECTOR_NODE} uses, for the height from the marker size "
                        f"(default: its hand_eye_file parameter)")
    parser.add_argument("--speed-scale", type=_fraction, default=0.5,
                        help="fraction of the arm's velocity and acceleration limits (default %(default)s)")
    parser.add_argument("--carry-height", type=_positive_float, default=0.15, metavar="M",
                        help="z of the carried cube's centre (default %(default)s m; raised above the tallest cube)")
    parser.add_argument("--settle-s", type=_non_negative_float, default=0.3, metavar="S",
                        help="robot-clock seconds after a move before the photo (default %(default)s)")
    parser.add_argument("--connect-timeout", type=_positive_float, default=5.0, metavar="S",
                        help="wall seconds to wait for robot_node, camera_node, marker_detector_node "
                        "(default %(default)s)")
    parser.add_argument("--move-timeout", type=_positive_float, default=30.0, metavar="S",
                        help="wall seconds a move may take beyond three times its planned duration (default "
                        "%(default)s)")
    parser.add_argument("--photo-timeout", type=_positive_float, default=20.0, metavar="S",
                        help="wall seconds to wait for a photo's markers (default %(default)s)")
    return parser


def _argument_problem(args) -> str:
    """What is wrong with the options beyond their types ("" when nothing); sets args.grid."""
    if not args.live:
        return ("--live is required: the tool drives a running cell (the in-process simulation check is "
                "scripts/verify_calibration.py)")
    if args.cube_id is None and args.pick is None:
        return "name the cube to move: --cube-id ID or --pick X Y"
    if args.pick is not None and not all(math.isfinite(v) for v in args.pick):
        return f"--pick needs two finite numbers X Y [m], got {args.pick}"
    if args.places < 2:
        return "--places must be 2 or more (check B compares consecutive places)"
    if not (math.isfinite(args.turn) and abs(args.turn) <= 0.5 * math.pi):
        return f"--turn must be within +-pi/2 rad, got {args.turn}"
    try:
        args.grid = verify.Grid(*args.grid) if args.grid is not None else verify.DEFAULT_GRID
        verify.report_format(args.out)
    except ValueError as exc:
        return str(exc)
    return ""


def main(argv: Sequence[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    ros_argv = [PROG, *(sys.argv[1:] if argv is None else argv)]   # rclpy gets the --ros-args
    parser = build_parser()
    args = parser.parse_args(remove_ros_args(ros_argv)[1:])
    problem = _argument_problem(args)
    if problem:
        parser.error(problem)
    try:
        return run_live(args, ros_argv)
    except (CliError, ValueError, OSError, KeyboardInterrupt) as exc:   # ValueError: a bad scene, hand-eye, truth file
        print(f"{PROG}: {exc or 'interrupted'}", file=sys.stderr, flush=True)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
