"""``calibrate_hand_eye --live``: the calibration on a running cell, through the ROS graph only
(robot_node and camera_node, real or simulated). The tool's docstring (calibrate_hand_eye.py)
gives the steps; the ROS side is live_cell.py, the planning hand_eye_live.py."""
from __future__ import annotations

import math
import sys
import time
from dataclasses import replace
from typing import Sequence

import numpy as np

from cube_sorter_robot.transforms import invert_T

from . import hand_eye_calibration as he
from .camera_info import CameraIntrinsics
from .hand_eye_marker import detect_markers, make_detector, marker_pose, tcp_cube_marker_pose
from .hand_eye_solve import SIM_MAX_ROTATION_DEG, SIM_MAX_TRANSLATION_MM, CliError, load_intrinsics, solve, \
    write_result

#: Where the operator loads the cube by hand (no --pick): the TCP above the table [m], tool down.
LOAD_TCP_M = (0.40, 0.0, 0.30)


class LiveCalibration:
    """``--live``: drives the cell through robot_node and camera_node (module docstring)."""

    def __init__(self, args, cell, scene):
        from cube_sorter_robot.motion import CLOSE_SQUEEZE_M, GRIP_WIDTH_TOLERANCE_M, MotionConfig, MotionPlanner
        from cube_sorter_robot.kinematics import CrsKinematics
        from cube_sorter_robot.trajectory import JointLimits

        from . import hand_eye_live as hl
        from .hand_eye import load_hand_eye

        self.args, self.cell, self.scene, self.hl = args, cell, scene, hl
        self.cube_size = args.cube_size or float(scene.cube_size_m)
        self.marker_size = args.marker_size or float(scene.cube_marker_size_m)
        if not self.marker_size < self.cube_size:
            raise CliError(f"the marker ({self.marker_size} m) must be smaller than the cube face ({self.cube_size} m)")
        self.marker_id = args.marker_id
        self.T_base_camera_guess = load_hand_eye(args.hand_eye_guess)
        self.kin = CrsKinematics()
        self.plan_kin = hl.calibration_kinematics(self.kin)
        self.limits = JointLimits.a465(args.speed_scale)
        self.motion = MotionPlanner(self.kin, MotionConfig(speed_scale=args.speed_scale))
        self.grip_tolerance_m = GRIP_WIDTH_TOLERANCE_M
        #: the close command: --grip-squeeze narrower than the cube (the pads stop on its faces)
        squeeze = CLOSE_SQUEEZE_M if args.grip_squeeze is None else args.grip_squeeze
        self.close_opening_m = max(0.0, self.cube_size - squeeze)
        self.T_flange_face = tcp_cube_marker_pose(self.cube_size, float(self.kin.tool.T_flange_tcp[2, 3]))
        self.detector = make_detector(scene.dictionary)
        self.camera: CameraIntrinsics | None = None
        self.q_ref: np.ndarray | None = None    # where the arm is held: the end of the last move
        self.hub_q: np.ndarray | None = None    # the lifted waypoint: tool down above the pick
        self.put_back_segments = []

    # -- motion -------------------------------------------------------------------------------
    def _timeout(self, duration_s: float) -> float:
        return 3.0 * duration_s + self.args.move_timeout

    def run_segment(self, seg) -> float | None:
        """Execute a motion.Segment (a move or a gripper command); the robot time a move ended."""
        if seg.kind == "gripper":
            self.cell.gripper(seg.opening_m)
            return None
        t_end = self.cell.execute(seg.points, seg.label, self._timeout(seg.duration_s)) if seg.points else None
        self.q_ref = np.array(seg.q_end, float)
        return t_end

    def move_to(self, q_goal: np.ndarray, label: str) -> float:
        """A joint-space move to ``q_goal``, through the lifted waypoint when the direct line
        dips below --min-height (hand_eye_live.plan_safe_move); the robot time it ended."""
        from cube_sorter_robot.trajectory import through_waypoints

        waypoints = self.hl.plan_safe_move(self.kin, self.q_ref, q_goal, self.hub_q, self.args.min_height)
        points = through_waypoints([self.q_ref, *waypoints], self.limits)
        if not points:
            return self.cell.robot_time_s()
        t_end = self.cell.execute(points, label, self._timeout(points[-1].time_s))
        self.q_ref = np.array(q_goal, float)
        return t_end

    def frame_after(self, t_end: float):
        """Wait --settle-s of robot time after a move ended, then a frame stamped after that."""
        t_ready = t_end + self.args.settle_s
        self.cell.wait_robot_time(t_ready, self.args.frame_timeout)
        image_msg, info_msg = self.cell.grab_frame(t_ready, self.args.frame_timeout)
        return image_msg, info_msg

    def _gray(self, image_msg) -> np.ndarray:
        from .ros_image import msg_to_image, to_gray

        return to_gray(msg_to_image(image_msg), image_msg.encoding)

    def _intrinsics_from(self, image_msg, info_msg) -> None:
        from .ros_image import msg_to_intrinsics

        size = (int(image_msg.width), int(image_msg.height))
        if self.args.camera_info:
            self.camera = load_intrinsics(self.args.camera_info, size)
            print(f"camera {size[0]}x{size[1]}; intrinsics from {self.args.camera_info}")
            return
        if info_msg is None:
            raise CliError("the camera sent no camera/camera_info with its frame; pass --camera-info FILE")
        try:
            self.camera = msg_to_intrinsics(info_msg)
        except ValueError as exc:
            raise CliError(f"camera/camera_info: {exc}; pass --camera-info FILE") from None
        if (self.camera.width, self.camera.height) != size:
            raise CliError(f"camera/camera_info describes a {self.camera.width}x{self.camera.height} camera, "
                           f"the frames are {size[0]}x{size[1]}")
        print(f"camera {size[0]}x{size[1]}; intrinsics from camera/camera_info "
              f"(fx {self.camera.fx:.1f}, fy {self.camera.fy:.1f} px)")

    def _marker_poses(self, gray: np.ndarray, marker_id: int | None, allow_ambiguous: bool = False):
        """[(id, T_camera_marker, corners, rms)] of the detections whose pose is trusted, and
        why the others were dropped."""
        found, dropped = detect_markers(gray, self.detector, marker_id)
        box_ids = {int(b) for b in self.scene.box_marker_ids}
        poses = []
        for mid, corners in found:
            if marker_id is None and mid in box_ids:
                continue
            T, rms, why = marker_pose(corners, self.marker_size, self.camera.K, self.camera.D, allow_ambiguous)
            if T is None:
                dropped.append(f"marker {mid}: {why}")
                continue
            poses.append((mid, T, corners, rms))
        return poses, dropped

    # -- getting the cube into the gripper ----------------------------------------------------
    def grip_check(self, when: str) -> None:
        problem = self.hl.grip_problem(float(self.cell.status.gripper_opening_m), self.cube_size, self.grip_tolerance_m)
        if problem is not None:
            raise CliError(f"grip check {when}: {problem}; nothing calibrated")
        print(f"grip check {when}: the fingers hold {self.cell.status.gripper_opening_m * 1000:.1f} mm "
              f"(cube {self.cube_size * 1000:.0f} mm)")

    def pick(self) -> None:
        """--pick X Y: find the cube's yaw (and id) in a photo, then approach, open, descend,
        close, lift with cube_sorter_robot.motion; keep the rest for --put-back."""
        from cube_sorter_robot.motion import PickRequest, Unreachable

        x, y = self.args.pick or (math.nan, math.nan)
        yaw = self.args.pick_yaw
        if self.args.pick_free:
            segments = self._plan_free_pick()
        else:
            if yaw is None or self.marker_id is None:
                top = self.hl.find_cube_top(self._photo_tops(self.marker_id), self.T_base_camera_guess, (x, y),
                                            marker_id=self.marker_id)
                p = top.T_base_marker[:3, 3]
                print(f"cube to pick: marker {top.marker_id} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m through the "
                      f"guessed camera pose, {top.distance_xy_m * 1000:.0f} mm from --pick, yaw "
                      f"{math.degrees(top.yaw_rad):.1f} deg")
                self.marker_id = top.marker_id if self.marker_id is None else self.marker_id
                yaw = top.yaw_rad if yaw is None else yaw
            self.pick_xy = (x, y)
            half = 0.5 * self.cube_size
            request = PickRequest(cube_center_m=(x, y, half), finger_yaw_rad=yaw, place_center_m=(x, y, half),
                                  place_finger_yaw_rad=yaw, transfer_center_z_m=self.args.lift_height,
                                  cube_size_m=self.cube_size)
            try:
                segments = self.motion.plan_pick_and_place(request, self.q_ref)
            except Unreachable as exc:
                raise CliError(f"cannot pick the cube at ({x:.3f}, {y:.3f}) m: {exc}") from None
        labels = [s.label for s in segments]
        lift = labels.index("lift")
        close = labels.index("close")
        segments[close] = replace(segments[close], opening_m=self.close_opening_m)
        for seg in segments[:lift]:
            self.run_segment(seg)
            if seg.label == "close":
                try:
                    self.grip_check("after closing")
                except CliError:
                    self.cell.gripper(self.motion.config.open_width_m)
                    self.run_segment(segments[lift])    # up again, empty-handed
                    raise
        self.run_segment(segments[lift])
        self.grip_check("after the lift")
        self.hub_q = self.q_ref.copy()
        self.put_back_segments = segments[lift + 1:]

    def _photo_tops(self, marker_id: int | None) -> list:
        """A photo with the arm turned away: the (marker id, T_camera_marker) of every marker seen
        (of ``marker_id`` only, unless None; a top face is seen almost squarely: its tilt is
        ambiguous, its yaw is not)."""
        seg = self.motion.plan_photo(self.q_ref)
        t_end = self.run_segment(seg)
        image_msg, info_msg = self.frame_after(t_end if t_end is not None else self.cell.robot_time_s())
        if self.camera is None:
            self._intrinsics_from(image_msg, info_msg)
        poses, _ = self._marker_poses(self._gray(image_msg), marker_id, allow_ambiguous=True)
        return [(m, T) for m, T, _, _ in poses]

    def _plan_free_pick(self) -> list:
        """--pick-free: of the cubes seen, the first (most room around it first) that a pick
        and put-back fits, either finger axis, collision-checked against every cube seen."""
        from cube_sorter_robot.motion import Obstacles, PickRequest, Unreachable

        seen = self.hl.seen_cube_tops(self._photo_tops(None), self.T_base_camera_guess, self.cube_size,
                                      exclude_ids=tuple(self.scene.box_marker_ids))
        obstacles = Obstacles(cube_centers_m=seen.centres_m, cube_yaws_rad=seen.yaws_rad, cube_size_m=self.cube_size)
        why = list(seen.rejected)
        for top in seen.candidates:
            if self.marker_id is not None and top.marker_id != self.marker_id:
                continue
            x, y, z_top = (float(v) for v in top.T_base_marker[:3, 3])
            centre = (x, y, z_top - 0.5 * self.cube_size)
            for turn in (0.0, 0.5 * math.pi):
                request = PickRequest(cube_center_m=centre, finger_yaw_rad=top.yaw_rad + turn, place_center_m=centre,
                                      place_finger_yaw_rad=top.yaw_rad + turn,
                                      transfer_center_z_m=max(self.args.lift_height, z_top + self.cube_size),
                                      cube_size_m=self.cube_size)
                try:
                    segments = self.motion.plan_pick_and_place(request, self.q_ref, obstacles)
                except Unreachable as exc:
                    why.append(f"id {top.marker_id} at ({x:.3f}, {y:.3f}, {z_top:.3f}), fingers "
                               f"{math.degrees(top.yaw_rad + turn):.0f} deg: {exc}")
                    continue
                print(f"cube to pick (--pick-free): marker {top.marker_id} at ({x:.3f}, {y:.3f}, {z_top:.3f}) m "
                      f"through the guessed camera pose, {top.distance_xy_m * 1000:.0f} mm from the nearest other "
                      f"cube, fingers at {math.degrees(top.yaw_rad + turn):.1f} deg")
                self.marker_id = top.marker_id if self.marker_id is None else self.marker_id
                self.pick_xy = (x, y)
                return segments
        raise CliError("--pick-free: no cube seen can be picked: " + ("; ".join(why) or "no cube marker facing up")
                       + "; put one alone on the table within reach, or give --pick X Y")

    def load_by_operator(self) -> None:
        """No --pick: the tool down above the table, fingers open, the operator puts the cube
        between them and presses Enter (unless --no-prompt), the fingers close."""
        from cube_sorter_robot.motion import Unreachable

        solutions = self.kin.ik_down(*LOAD_TCP_M, 0.0, self.q_ref)
        if not solutions:
            raise CliError(f"the loading pose (TCP at {LOAD_TCP_M} m, pointing down) has no IK solution")
        try:
            seg = self.motion.plan_joint_move(self.q_ref, solutions[0], "load")
        except Unreachable as exc:
            raise CliError(f"cannot move to the loading pose: {exc}") from None
        self.run_segment(seg)
        self.hub_q = self.q_ref.copy()
        self.cell.gripper(self.motion.config.open_width_m)
        if not self.args.no_prompt:
            print("hold a marker cube between the open fingers (centred, two faces flat against the pads) "
                  "and press Enter: the fingers close", flush=True)
            try:
                input()
            except EOFError:
                raise CliError("no operator input (stdin is closed); use --no-prompt for scripted runs") from None
        self.cell.gripper(self.close_opening_m)
        try:
            self.grip_check("after closing")
        except CliError:
            self.cell.gripper(self.motion.config.open_width_m)
            raise

    def put_back(self) -> None:
        """--put-back: the cube back where it was picked (or, loaded by hand, the fingers open
        at the loading pose)."""
        if self.put_back_segments:
            self.move_to(self.hub_q, "put_back")       # above the pick, where the lift ended
            for seg in self.put_back_segments:        # (transfer: none), lower, open, retreat
                self.run_segment(seg)
            print(f"put back: the cube is at ({self.pick_xy[0]:.3f}, {self.pick_xy[1]:.3f}) m again, "
                  "the fingers open")
        else:
            self.move_to(self.hub_q, "put_back")
            self.cell.gripper(self.motion.config.open_width_m)
            print("put back: the fingers are open at the loading pose; take the cube")

    # -- the calibration poses ----------------------------------------------------------------
    def plan(self, count: int):
        """The tour of calibration poses: ``count`` planned with the guessed camera pose plus
        spares (used when poses are skipped), each within --min-height above the table."""
        want = count + max(3, count // 2)
        planned = he.plan_poses(self.plan_kin, self.T_base_camera_guess, self.camera.K,
                                (self.camera.width, self.camera.height), self.T_flange_face, self.marker_size,
                                want, seed=self.args.seed, region_m=self.hl.CALIBRATION_REGION_M,
                                min_height_m=self.args.min_height)
        safe = [p for p in planned if self.hl.lowest_point(self.kin, p.q_rad)[0] >= self.args.min_height]
        if len(safe) < self.args.min_samples:
            raise CliError(f"only {len(safe)} calibration poses could be planned ({self.args.min_samples} needed): "
                           "is the hand-eye guess (--hand-eye-guess) roughly right and the camera looking at "
                           "the region in front of the robot?")
        main, spare = safe[:count], safe[count:]
        tour = self.hl.order_poses(self.plan_kin, main, self.q_ref, self.limits)
        print(f"planned {len(tour)} poses (+{len(spare)} spares) with the guessed camera pose "
              f"{self.args.hand_eye_guess}: the marker face along the TCP's +y turned to the camera")
        return tour, spare

    def measure(self, label: str, pose) -> tuple[dict | None, str]:
        """Move to a pose, wait, take a frame, pair it with the joint state of its stamp, find
        the calibrated face: (sample, "") or (None, why skipped)."""
        from cube_sorter_robot.robot_client import stamp_s

        try:
            t_end = self.move_to(pose.q_rad, label)
        except self.hl.LivePlanError as exc:
            return None, str(exc)
        image_msg, info_msg = self.frame_after(t_end)
        t_image = stamp_s(image_msg.header.stamp)
        t_joints, q, dq, _ = self.cell.joint_state_near(t_image)
        if abs(t_joints - t_image) > self.args.max_stamp_gap:
            return None, (f"no joint state within {self.args.max_stamp_gap:g} s of the frame's stamp "
                          f"(nearest {t_joints - t_image:+.3f} s)")
        if np.max(np.abs(dq)) > 0.01:
            return None, f"the arm was moving when the frame was taken ({np.max(np.abs(dq)):.3f} rad/s)"
        poses, dropped = self._marker_poses(self._gray(image_msg), self.marker_id)
        T_base_flange = self.kin.fk(q)
        index, why, matches = self.hl.select_face([T for _, T, _, _ in poses], self.T_base_camera_guess,
                                                  T_base_flange @ self.T_flange_face)
        if index is None:
            return None, why + (f"; dropped: {'; '.join(dropped)}" if dropped else "")
        mid, T_camera_marker, corners, rms = poses[index]
        if self.marker_id is None:
            self.marker_id = mid
            print(f"calibration marker: id {mid} (the one on the face turned to the camera)")
        sample = {"index": label, "q_rad": q, "T_base_flange": T_base_flange, "T_camera_marker": T_camera_marker,
                  "corners_px": corners, "stamp_s": t_image}
        world = self.cell.world_state_near(t_image)
        if world is not None and abs(world[0] - t_image) < 1e-6:
            sample["world"] = world[1]
        centre = corners.mean(axis=0)
        others = len(poses) - 1
        return sample, (f"marker {mid} at ({centre[0]:6.1f}, {centre[1]:6.1f}) px, "
                        f"{np.linalg.norm(T_camera_marker[:3, 3]):.3f} m away, PnP {rms:.3f} px, normal "
                        f"{matches[index].normal_deg:.0f} deg from the planned"
                        + (f", {others} other face(s) seen and left out" if others else ""))

    def collect(self) -> list[dict]:
        tour, spare = self.plan(self.args.poses)
        samples: list[dict] = []
        total = len(tour)
        for n, pose in enumerate(tour, 1):
            sample, what = self.measure(f"pose_{n}", pose)
            self._report(f"pose {n}/{total}", sample, what, samples)
        extra = 0
        while len(samples) < self.args.poses and spare:
            pose = self.hl.order_poses(self.plan_kin, spare, self.q_ref, self.limits)[:1]
            if not pose:
                break
            spare = [p for p in spare if p is not pose[0].planned]
            extra += 1
            sample, what = self.measure(f"extra_{extra}", pose[0])
            self._report(f"extra pose {extra} (for a skipped one)", sample, what, samples)
        return samples

    @staticmethod
    def _report(label: str, sample, what: str, samples: list) -> None:
        if sample is None:
            print(f"{label}: skipped: {what}", flush=True)
            print(f"warning: {label}: {what}; sample skipped", file=sys.stderr, flush=True)
        else:
            samples.append(sample)
            print(f"{label}: seen: {what}", flush=True)

    # -- against the simulator's truth --------------------------------------------------------
    def truth_report(self, samples: list[dict], T_base_camera, T_flange_marker) -> str:
        """With /sim/world_state: the errors against the scene's true camera, the held cube's
        motion in the grip, FK against the simulator's flange; '' without a simulator."""
        from .ros_image import pose_to_matrix

        worlds = [s["world"] for s in samples if "world" in s]
        if not worlds:
            return ""
        scene_cubes = sorted((c.name, int(c.marker_id)) for c in self.scene.cubes)
        sim_cubes = sorted((c.name, int(c.marker_id)) for c in worlds[0].cubes)
        if scene_cubes != sim_cubes:
            print(f"note: /sim/world_state does not simulate --scene {self.args.scene} (other cubes): "
                  "no comparison with the true camera pose")
            return ""
        T_true = self.scene.camera.T_base_optical()
        t_err, r_err = he.pose_error(T_base_camera, T_true)
        print(f"T_base_camera against the true camera pose of scene '{self.scene.name}': translation error "
              f"{t_err * 1000:.3f} mm, rotation error {r_err:.4f} deg (issue 4 bounds: "
              f"{SIM_MAX_TRANSLATION_MM} mm, {SIM_MAX_ROTATION_DEG} deg: "
              f"{'within' if t_err * 1000 <= SIM_MAX_TRANSLATION_MM and r_err <= SIM_MAX_ROTATION_DEG else 'OUTSIDE'})")
        T_tcp = self.kin.tool.T_flange_tcp
        in_grip, fk_err = [], []
        for s, w in zip(samples, worlds):
            T_flange_sim = pose_to_matrix(w.flange_pose)
            fk_err.append(he.pose_error(s["T_base_flange"], T_flange_sim))
            tcp = (T_flange_sim @ T_tcp)[:3, 3]
            held = min(w.cubes, key=lambda c: math.dist(tcp, (c.pose.position.x, c.pose.position.y, c.pose.position.z)))
            in_grip.append(invert_T(T_flange_sim) @ pose_to_matrix(held.pose))
        slip_t, slip_r = self.hl.drift(in_grip)
        print(f"the held cube in the gripper over the samples (simulator): moved up to {slip_t * 1000:.3f} mm, "
              f"turned up to {slip_r:.4f} deg")
        print(f"FK of the measured joints against the simulator's flange: up to "
              f"{max(e[0] for e in fk_err) * 1000:.4f} mm, {max(e[1] for e in fk_err):.5f} deg")
        T_cube_marker = invert_T(in_grip[0]) @ T_flange_marker
        p = T_cube_marker[:3, 3]
        axis = int(np.argmax(np.abs(p)))
        face = np.zeros(3)
        face[axis] = math.copysign(0.5 * self.cube_size, p[axis])
        normal_err = math.degrees(math.acos(min(1.0, abs(float(T_cube_marker[axis, 2])))))
        print(f"T_flange_marker against the held cube's true pose at the first sample: the marker centre "
              f"{np.linalg.norm(p - face) * 1000:.3f} mm from the face centre, its normal {normal_err:.4f} deg "
              "from the face normal")
        return f"; error against the simulated truth {t_err * 1000:.3f} mm, {r_err:.4f} deg"

    # -- the whole run ------------------------------------------------------------------------
    def run(self) -> int:
        started = time.monotonic()
        cell = self.cell
        cell.wait_for_robot(self.args.connect_timeout)
        print(f"robot_node: backend {cell.backend}, {cell.status.state_name}")
        cell.wait_idle(self.args.move_timeout)
        cell.connect_camera(self.args.connect_timeout)
        print(f"camera: {'RELIABLE' if cell.camera_reliable else 'best-effort'} frames, "
              f"{'triggered through camera/trigger' if cell.can_trigger else 'at the camera rate (no camera/trigger)'}")
        self.q_ref = cell.joint_positions()
        if self.args.camera_info:
            image_msg, info_msg = cell.grab_frame(cell.robot_time_s(), self.args.frame_timeout)
            self._intrinsics_from(image_msg, info_msg)
        if self.args.pick or self.args.pick_free:
            self.pick()
        else:
            self.load_by_operator()
        if self.camera is None:
            image_msg, info_msg = self.frame_after(cell.robot_time_s())
            self._intrinsics_from(image_msg, info_msg)
        samples = self.collect()
        if self.marker_id is None:
            raise CliError("the calibration marker was never seen: is the cube in view and the hand-eye guess right?")
        print(f"measured {len(samples)} samples in {time.monotonic() - started:.1f} s")
        T_base_camera, T_flange_marker, residuals, method = solve(samples, self.camera, self.marker_size, self.args)
        truth = self.truth_report(samples, T_base_camera, T_flange_marker)
        source = (f"calibrate_hand_eye --live, robot_node backend {cell.backend}, {len(samples)} samples, "
                  f"{method}{truth}")
        marker = {"dictionary": self.scene.dictionary, "id": int(self.marker_id), "size_m": float(self.marker_size)}
        write_result(self.args.out, T_base_camera, T_flange_marker, residuals, samples, method, source, marker)
        if self.args.put_back:
            self.put_back()
        print(f"done in {time.monotonic() - started:.1f} s")
        return 0



def run_live(args, ros_args: Sequence[str], node_name: str) -> int:
    """The whole --live run with a LiveCell named ``node_name``; its failures become CliError."""
    from cube_sorter_robot.scene import load_scene

    from .live_cell import CellError, LiveCell

    scene = load_scene(args.scene)
    cell = LiveCell(node_name, ros_args)
    try:
        return LiveCalibration(args, cell, scene).run()
    except CellError as exc:
        raise CliError(str(exc)) from None
    finally:
        cell.close()
