"""calibrate_camera: camera matrix and distortion from views of a ChArUco board.

    ros2 run cube_sorter_vision calibrate_camera --images shots/ --out config/camera_info/cage.yaml
    ros2 run cube_sorter_vision calibrate_camera --live --views 20 --out cage.yaml
    ros2 run cube_sorter_vision calibrate_camera --sim [--scene FILE] [--views N] [--out FILE]
    ros2 run cube_sorter_vision calibrate_camera --print-board board.png

Modes (exactly one):
    --images DIR_OR_GLOB   every image of a folder, or of a glob pattern ("shots/*.png").
    --live                 subscribes to camera/image_raw (sensor_msgs/Image, sensor-data QoS)
                           and keeps a frame when the board is seen, held still (it moved less
                           than --still-px since the previous frame) and placed somewhere new
                           (it moved more than --min-motion-px from every kept view); prints a
                           line per kept view and stops at --views views, at --timeout, or on
                           Ctrl-C (then it calibrates from the views it has).
    --sim                  automatic: renders the MuJoCo world of --scene from its cage camera
                           with a ChArUco board on a rendering-only body at --views poses
                           (default 30; 0.3-0.65 m from the camera, tilted 15-45 deg, spread
                           over the image),
                           calibrates, and compares with the true intrinsics of the simulated
                           camera (refuses unless RMS <= 0.1 px and fx, fy within 0.1 %).
    --print-board FILE     writes the board as an image for printing and exits.

Board: --squares 7x5 (columns x rows of squares), --square-size 0.04 and --marker-size 0.03
(metres, as printed), --dictionary DICT_5X5_100, --legacy-pattern for boards from OpenCV < 4.6
or calib.io with an even number of rows.

Output: the RMS reprojection error [px], fx, fy, cx, cy [px] with their one-sigma
uncertainty, the distortion coefficients and one line per view (RMS [px], corners, tilt
[deg]); with --out, the camera_info YAML (ROS camera_calibration format, written atomically).

Exit status: 0 success; 1 refused or failed (one line on stderr saying why: too few views,
poor coverage, no tilted views, no images, outside the sim bounds...); 2 bad arguments.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from typing import Sequence

import cv2
import numpy as np

from cube_sorter_robot.files import default_scene_file
from cube_sorter_robot.transforms import quat_wxyz_from_matrix, rot_z, rotation_about

from . import charuco
from .camera_info import CameraInfoError, CameraIntrinsics, save_camera_info
from .charuco import BoardView, CalibrationRefused, CalibrationResult, CharucoBoardSpec
from .cli_types import non_negative_float as _non_negative_float, pair as _pair
from .cli_types import positive_float as _positive_float, positive_int as _positive_int, run_command
from .image_files import write_image_atomic

PROG = "calibrate_camera"

#: Acceptance bounds of the simulated calibration against the true intrinsics (issue 4).
SIM_MAX_RMS_PX = 0.1
SIM_MAX_FOCAL_ERROR = 1e-3         # relative
SIM_MAX_PRINCIPAL_ERROR_PX = 1.0


class CliError(Exception):
    """A failure to report in one line with exit status 1."""


# =========================================================================== the simulated rig
class SimTargetRenderer:
    """The simulated cage camera's view of the scene's world plus one calibration target.

    Rendering only, no physics: the world is ``cube_sorter_robot.mjcf.world_mjcf(scene)``;
    the target is an extra mocap body (a box that touches nothing) whose +z face carries
    ``face_image`` (a square uint8 image, ``face_size_m`` wide; image right is the body's +x,
    image up its +y); the other faces are white. The body frame is the centre of that face,
    z out of it. ``set_target`` places it, ``set_arm`` sets the arm joints, ``render`` draws
    the view (BGR). calibrate_hand_eye uses the same renderer with a marker cube.

    Args:
        scene: a cube_sorter_robot Scene.
        face_image: the target's texture.
        face_size_m: side of the textured face [m].
        depth_m: the box's extent behind the face [m] (a thin plate, or a cube's edge).
        width, height: image size [px]; default the scene camera's; another size must keep
            its aspect ratio (the vertical field of view stays).
    """

    def __init__(self, scene, face_image: np.ndarray, face_size_m: float, depth_m: float,
                 width: int | None = None, height: int | None = None):
        import mujoco

        from cube_sorter_robot import mjcf

        os.environ.setdefault("MUJOCO_GL", "egl")
        self._mujoco = mujoco
        self.scene = scene
        cam = scene.camera
        self.width = int(width or cam.width_px)
        self.height = int(height or cam.height_px)
        if abs(self.width * cam.height_px - self.height * cam.width_px) > max(cam.width_px, cam.height_px):
            raise ValueError(f"{self.width}x{self.height} does not keep the camera's aspect ratio "
                             f"{cam.width_px}x{cam.height_px}")
        face = np.asarray(face_image, np.uint8)
        if face.ndim != 2 or face.shape[0] != face.shape[1]:
            raise ValueError(f"face_image must be a square grayscale image, got shape {face.shape}")
        with tempfile.TemporaryDirectory(prefix="cube_sorter_calib_") as asset_dir:
            xml = mjcf.world_mjcf(scene, asset_dir)
            files = []
            blank = np.full_like(face, 255)
            for attr in ("fileright", "fileleft", "fileup", "filedown", "filefront", "fileback"):
                path = os.path.join(asset_dir, f"calib_target_{attr[4:]}.png")
                # +Z is MuJoCo's "front" face of a cube texture (shared/ros-wheels.md)
                if not cv2.imwrite(path, face if attr == "filefront" else blank):
                    raise OSError(f"could not write texture {path}")
                files.append(f'{attr}="{path}"')
            half, half_depth = 0.5 * float(face_size_m), 0.5 * float(depth_m)
            asset = (f'<texture name="calib_target" type="cube" {" ".join(files)}/>'
                     '<material name="calib_target" texture="calib_target" specular="0" shininess="0"/>')
            body = ('<body name="calib_target" mocap="true" pos="0 0 -5">'
                    f'<geom name="calib_target" type="box" size="{half!r} {half!r} {half_depth!r}" '
                    f'pos="0 0 {-half_depth!r}" material="calib_target" contype="0" conaffinity="0"/>'
                    "</body>")
            xml = xml.replace("</asset>", asset + "</asset>", 1).replace("</worldbody>", body + "</worldbody>", 1)
            self.model = mujoco.MjModel.from_xml_string(xml)
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, self.width)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, self.height)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key(mjcf.HOME_KEYFRAME_NAME).id)
        self.index = mjcf.RobotIndex.from_model(self.model)
        self.camera_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, mjcf.CAMERA_NAME)
        body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "calib_target")
        self._mocap = int(self.model.body_mocapid[body_id])
        self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
        self._update()

    def _update(self) -> None:
        # mj_kinematics places the bodies (mocap ones included); mj_camlight the camera
        self._mujoco.mj_kinematics(self.model, self.data)
        self._mujoco.mj_camlight(self.model, self.data)

    def intrinsics(self) -> CameraIntrinsics:
        """The true pinhole intrinsics at this resolution (no distortion)."""
        f = 0.5 * self.height / math.tan(math.radians(self.scene.camera.fovy_deg) / 2.0)
        K = np.array([[f, 0.0, (self.width - 1) / 2.0], [0.0, f, (self.height - 1) / 2.0], [0.0, 0.0, 1.0]])
        return CameraIntrinsics(self.width, self.height, K, np.zeros(5), camera_name="sim_cage_camera")

    def T_base_camera(self) -> np.ndarray:
        """True pose of camera_optical_frame in base_link, shape (4, 4)."""
        return np.array(self.scene.camera.T_base_optical(), float)

    def set_arm(self, q_rad: Sequence[float]) -> None:
        """Arm joint positions [rad] (ctu_crs order)."""
        self.data.qpos[self.index.arm_qpos] = np.asarray(q_rad, float)
        self._update()

    def set_gripper(self, opening_m: float) -> None:
        """Finger opening [m] (each finger joint is half of it, see cube_sorter_robot.mjcf)."""
        self.data.qpos[self.index.finger_qpos] = 0.5 * float(opening_m)
        self._update()

    def flange_pose(self) -> np.ndarray:
        """``T_base_flange`` of the rendered arm, shape (4, 4)."""
        return self.index.flange_pose(self.data)

    def set_target(self, T_base_target: np.ndarray) -> None:
        """Place the target: its face centre frame in base_link, shape (4, 4)."""
        T = np.asarray(T_base_target, float)
        self.data.mocap_pos[self._mocap] = T[:3, 3]
        self.data.mocap_quat[self._mocap] = quat_wxyz_from_matrix(T[:3, :3])
        self._update()

    def render(self) -> np.ndarray:
        """The camera's view, BGR uint8, shape (height, width, 3)."""
        self._renderer.update_scene(self.data, camera=self.camera_id)
        return np.ascontiguousarray(self._renderer.render()[:, :, ::-1])

    def close(self) -> None:
        self._renderer.close()


#: Pixels per board square of the board texture in simulation.
SIM_PIXELS_PER_SQUARE = 160


def sim_board_renderer(scene, board: CharucoBoardSpec, width: int | None = None, height: int | None = None
                       ) -> tuple[SimTargetRenderer, np.ndarray]:
    """A renderer whose target is ``board`` on a square white plate; also returns
    ``T_target_board`` (4x4): the board frame (charuco module docstring) in the plate's face
    frame (x right, y up, z out)."""
    pps = SIM_PIXELS_PER_SQUARE
    image = charuco.board_image(board, pps, margin_px=pps // 2)
    side = max(image.shape)
    pad_y, pad_x = side - image.shape[0], side - image.shape[1]
    image = cv2.copyMakeBorder(image, pad_y // 2, pad_y - pad_y // 2, pad_x // 2, pad_x - pad_x // 2,
                               cv2.BORDER_CONSTANT, value=255)
    metres_per_px = board.square_size_m / pps
    renderer = SimTargetRenderer(scene, image, side * metres_per_px, 0.004, width, height)
    width_m, height_m = board.size_m
    T_target_board = np.eye(4)
    T_target_board[:3, :3] = np.diag([1.0, -1.0, -1.0])    # board y down, z into the board
    T_target_board[:3, 3] = (-0.5 * width_m, 0.5 * height_m, 0.0)
    return renderer, T_target_board


def sim_board_poses(renderer: SimTargetRenderer, board: CharucoBoardSpec, count: int, seed: int = 0,
                    depth_range_m: tuple[float, float] = (0.3, 0.65), min_tilt_deg: float = 15.0,
                    max_tilt_deg: float = 45.0
                    ) -> list[np.ndarray]:
    """``count`` poses ``T_base_target`` of the board plate in front of the camera.

    The board centre is aimed at points spread over the image (a 3x3 pattern of targets
    with jitter, the centre repeated), at a depth in ``depth_range_m`` [m] along the optical
    axis; the face looks back at the camera, tilted by ``min_tilt_deg`` to ``max_tilt_deg``
    about an axis in its plane (the axes of successive poses a golden angle apart) and turned
    by up to 30 deg about its normal.
    """
    rng = np.random.default_rng(seed)
    K = renderer.intrinsics().K
    T_base_camera = renderer.T_base_camera()
    targets = [(u, v) for v in (0.2, 0.5, 0.8) for u in (0.18, 0.5, 0.82)]
    width_m, height_m = board.size_m
    poses = []
    for i in range(int(count)):
        u_rel, v_rel = targets[i % len(targets)]
        u = (u_rel + rng.uniform(-0.06, 0.06)) * renderer.width
        v = (v_rel + rng.uniform(-0.06, 0.06)) * renderer.height
        depth = rng.uniform(*depth_range_m)
        centre = depth * np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0])
        # face frame looking back at the camera: z towards the camera, y up in the image
        R = np.column_stack([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
        # tilt directions spread evenly (golden angle steps), the tilt itself random
        phi = math.radians(137.508 * i) + rng.uniform(-0.3, 0.3)
        tilt = math.radians(rng.uniform(min_tilt_deg, max_tilt_deg))
        R = rotation_about((math.cos(phi), math.sin(phi), 0.0), tilt) @ R
        R = R @ rot_z(math.radians(rng.uniform(-30.0, 30.0)))
        T_camera_target = np.eye(4)
        T_camera_target[:3, :3] = R
        T_camera_target[:3, 3] = centre
        poses.append(T_base_camera @ T_camera_target)
    return poses


# =========================================================================== reporting
def _print_result(result: CalibrationResult, out=sys.stdout) -> None:
    K, std = result.K, result.std_fx_fy_cx_cy_px
    print(f"views used: {len(result.per_view_rms_px)}, corners: {result.point_count}, "
          f"coverage: {result.coverage_fraction:.0%} of the image grid", file=out)
    for i, (name, rms, tilt) in enumerate(zip(result.view_names, result.per_view_rms_px, result.tilt_deg)):
        print(f"  view {i:3d}  rms {rms:.4f} px  tilt {tilt:5.1f} deg  {name}", file=out)
    for name in result.dropped_views:
        print(f"  dropped as an outlier: {name}", file=out)
    print(f"RMS reprojection error: {result.rms_px:.4f} px", file=out)
    for label, value, sigma in (("fx", K[0, 0], std[0]), ("fy", K[1, 1], std[1]),
                                ("cx", K[0, 2], std[2]), ("cy", K[1, 2], std[3])):
        print(f"{label} = {value:.3f} px  (+- {sigma:.3f})", file=out)
    print(f"distortion ({result.distortion_model}): " + " ".join(f"{d:+.6f}" for d in result.D), file=out)


def compare_with_truth(result: CalibrationResult, truth: CameraIntrinsics) -> tuple[dict, list[str]]:
    """Errors of a calibration against the true intrinsics; returns (figures, violations).

    figures: ``fx_error_rel``, ``fy_error_rel`` (relative), ``cx_error_px``, ``cy_error_px``,
    ``rms_px``; violations: the bounds SIM_* that do not hold, as text.
    """
    K, T = result.K, truth.K
    figures = {"fx_error_rel": K[0, 0] / T[0, 0] - 1.0, "fy_error_rel": K[1, 1] / T[1, 1] - 1.0,
               "cx_error_px": K[0, 2] - T[0, 2], "cy_error_px": K[1, 2] - T[1, 2], "rms_px": result.rms_px}
    bad = []
    if result.rms_px > SIM_MAX_RMS_PX:
        bad.append(f"RMS {result.rms_px:.4f} px > {SIM_MAX_RMS_PX} px")
    for key in ("fx_error_rel", "fy_error_rel"):
        if abs(figures[key]) > SIM_MAX_FOCAL_ERROR:
            bad.append(f"{key[:2]} off by {figures[key]:+.4%} (bound {SIM_MAX_FOCAL_ERROR:.1%})")
    for key in ("cx_error_px", "cy_error_px"):
        if abs(figures[key]) > SIM_MAX_PRINCIPAL_ERROR_PX:
            bad.append(f"{key[:2]} off by {figures[key]:+.3f} px (bound {SIM_MAX_PRINCIPAL_ERROR_PX} px)")
    return figures, bad


# =========================================================================== the modes
def _calibrate(views: list[BoardView], size: tuple[int, int], board: CharucoBoardSpec,
               args) -> CalibrationResult:
    touched = charuco.coverage([v for v in views if v.corner_count], size, tuple(args.grid))
    print(f"coverage of the {args.grid[0]}x{args.grid[1]} image grid ('#' corners seen):")
    print(charuco.coverage_map(touched))
    return charuco.calibrate(views, size, board, distortion_model=args.distortion, min_views=args.min_views,
                             min_corners=args.min_corners, grid=tuple(args.grid),
                             min_coverage=args.min_coverage, min_tilt_deg=args.min_tilt)


def _save_view(folder: str | None, index: int, image: np.ndarray) -> str:
    """--save-views: the view written (atomically) into ``folder``; its path ("" without one)."""
    if not folder:
        return ""
    path = os.path.join(folder, f"view_{index:03d}.png")
    write_image_atomic(path, image)
    return path


def run_images(args, board: CharucoBoardSpec) -> tuple[CalibrationResult, None]:
    names = charuco.list_images(args.images)
    if not names:
        raise CliError(f"no images found in '{args.images}' (a folder or a glob of "
                       f"{', '.join(charuco.IMAGE_EXTENSIONS)} files)")
    views, size = [], None
    for name in names:
        image = cv2.imread(name, cv2.IMREAD_GRAYSCALE)
        if image is None:
            print(f"warning: {name}: not a readable image, skipped", file=sys.stderr)
            continue
        this_size = (image.shape[1], image.shape[0])
        if size is None:
            size = this_size
        elif this_size != size:
            raise CliError(f"{name} is {this_size[0]}x{this_size[1]} but the first image is "
                           f"{size[0]}x{size[1]}; calibrate one camera and resolution at a time")
        view = charuco.detect_view(image, board, os.path.basename(name))
        usable = charuco.view_is_usable(view, board, args.min_corners)
        print(f"{os.path.basename(name)}: {view.corner_count} corners" + ("" if usable else " (not used)"))
        views.append(view)
    if size is None:
        raise CliError(f"none of the {len(names)} files in '{args.images}' is a readable image")
    return _calibrate(views, size, board, args), None


def run_sim(args, board: CharucoBoardSpec) -> tuple[CalibrationResult, CameraIntrinsics]:
    from cube_sorter_robot.scene import load_scene

    scene = load_scene(args.scene)
    width, height = args.resolution or (scene.camera.width_px, scene.camera.height_px)
    renderer, T_target_board = sim_board_renderer(scene, board, width, height)
    try:
        from cube_sorter_robot.kinematics import CrsKinematics

        # The arm points straight up, out of the way of the board (rendering only).
        kinematics = CrsKinematics()
        renderer.set_arm(np.clip(np.zeros(6), kinematics.q_min, kinematics.q_max))
        truth = renderer.intrinsics()
        print(f"simulated camera {width}x{height}, board {board.describe()}, {args.views} poses")
        views = []
        started = time.monotonic()
        for i, T_base_target in enumerate(sim_board_poses(renderer, board, args.views, args.seed)):
            renderer.set_target(T_base_target)
            image = renderer.render()
            saved = _save_view(args.save_views, i, image)
            view = charuco.detect_view(image, board, saved or f"sim pose {i}")
            print(f"pose {i:3d}: {view.corner_count} corners")
            views.append(view)
        print(f"rendered and detected {len(views)} views in {time.monotonic() - started:.1f} s")
    finally:
        renderer.close()
    return _calibrate(views, (width, height), board, args), truth


def run_live(args, board: CharucoBoardSpec) -> tuple[CalibrationResult, None]:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image

    from .ros_image import ImageEncodingError, msg_to_image

    class _Frames(Node):
        """Keeps the newest camera/image_raw frame; nothing else happens in the callback."""

        def __init__(self):
            super().__init__("calibrate_camera")
            self.latest = None
            self.create_subscription(Image, "camera/image_raw", self._on_image, qos_profile_sensor_data)

        def _on_image(self, msg) -> None:
            self.latest = msg

    rclpy.init(args=args.ros_args)
    node = _Frames()
    views: list[BoardView] = []
    size = None
    previous: BoardView | None = None
    started = last_note = time.monotonic()
    print(f"waiting for camera/image_raw; collecting {args.views} views of the board {board.describe()} "
          f"(Ctrl-C calibrates from the views so far)", flush=True)
    try:
        while len(views) < args.views:
            if time.monotonic() - started > args.timeout:
                print(f"timeout after {args.timeout:g} s with {len(views)} views", flush=True)
                break
            rclpy.spin_once(node, timeout_sec=0.1)
            msg, node.latest = node.latest, None
            if msg is None:
                if time.monotonic() - last_note > 5.0:
                    print(f"... {len(views)}/{args.views} views; no new frame", flush=True)
                    last_note = time.monotonic()
                continue
            try:
                image = msg_to_image(msg)
            except ImageEncodingError as exc:
                raise CliError(f"camera/image_raw: {exc}") from None
            this_size = (image.shape[1], image.shape[0])
            if size is None:
                size = this_size
            elif this_size != size:
                raise CliError(f"camera/image_raw changed size from {size[0]}x{size[1]} to "
                               f"{this_size[0]}x{this_size[1]}")
            view = charuco.detect_view(image, board, f"live frame {msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}")
            verdict = _live_verdict(view, previous, views, board, args)
            previous = view
            if verdict is None:
                index = len(views)
                saved = _save_view(args.save_views, index, image)
                views.append(BoardView(view.obj_points_m, view.img_points_px, view.ids, saved or view.name))
                touched = charuco.coverage(views, size, tuple(args.grid))
                print(f"view {index + 1}/{args.views} kept: {view.corner_count} corners, "
                      f"coverage {touched.mean():.0%} of the image grid", flush=True)
                last_note = time.monotonic()
            elif time.monotonic() - last_note > 5.0:
                print(f"... {len(views)}/{args.views} views; {verdict}", flush=True)
                last_note = time.monotonic()
    except (KeyboardInterrupt, ExternalShutdownException):
        print(f"\nstopped with {len(views)} views", flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if size is None:
        raise CliError("no frame arrived on camera/image_raw; is camera_node running (same ROS_DOMAIN_ID)?")
    return _calibrate(views, size, board, args), None


def _mean_motion_px(a: BoardView, b: BoardView) -> tuple[float, int]:
    """Mean image displacement [px] of the corners two views share, and how many they share."""
    common, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    if len(common) == 0:
        return math.inf, 0
    return float(np.mean(np.linalg.norm(a.img_points_px[ia] - b.img_points_px[ib], axis=1))), len(common)


def _live_verdict(view: BoardView, previous: BoardView | None, kept: list[BoardView],
                  board: CharucoBoardSpec, args) -> str | None:
    """None when a live view is to be kept, else why not (for the progress line)."""
    if not charuco.view_is_usable(view, board, args.min_corners):
        return f"board not seen well enough ({view.corner_count} corners)"
    if args.still_px > 0.0:
        if previous is None:
            return "waiting for the board to hold still"
        motion, _ = _mean_motion_px(view, previous)
        if motion > args.still_px:
            return "the board is moving; hold it still"
    for other in kept:
        motion, shared = _mean_motion_px(view, other)
        if shared >= 0.5 * view.corner_count and motion < args.min_motion_px:
            return "the board is where it was in a kept view; move it elsewhere or tilt it"
    return None


# =========================================================================== the command line
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Calibrate a camera (matrix and distortion) from views of a ChArUco board.",
        epilog="Exit status: 0 ok, 1 refused or failed (reason on stderr), 2 bad arguments.")
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--images", metavar="DIR_OR_GLOB", help="calibrate from the images of a folder or glob")
    mode.add_argument("--live", action="store_true", help="collect views from camera/image_raw")
    mode.add_argument("--sim", action="store_true", help="render the board in the simulated scene and "
                      "compare the result with the true intrinsics")
    mode.add_argument("--print-board", metavar="PNG", help="write the board image for printing and exit")
    board = parser.add_argument_group("board")
    board.add_argument("--squares", default="%dx%d" % charuco.DEFAULT_SQUARES,
                       help="columns x rows of squares (default %(default)s)")
    board.add_argument("--square-size", type=_positive_float, default=charuco.DEFAULT_SQUARE_SIZE_M,
                       metavar="M", help="side of a square in metres (default %(default)s)")
    board.add_argument("--marker-size", type=_positive_float, default=charuco.DEFAULT_MARKER_SIZE_M,
                       metavar="M", help="side of a marker in metres (default %(default)s)")
    board.add_argument("--dictionary", default=charuco.DEFAULT_DICTIONARY,
                       help="cv2.aruco dictionary (default %(default)s)")
    board.add_argument("--legacy-pattern", action="store_true",
                       help="board made by OpenCV < 4.6 or calib.io with an even number of rows")
    board.add_argument("--pixels-per-square", type=_positive_int, default=200,
                       help="--print-board: resolution of the image (default %(default)s)")
    calib = parser.add_argument_group("calibration")
    calib.add_argument("--distortion", choices=sorted(charuco.DISTORTION_FLAGS), default="plumb_bob",
                       help="distortion model to fit (default %(default)s)")
    calib.add_argument("--min-views", type=_positive_int, default=charuco.DEFAULT_MIN_VIEWS,
                       help="refuse with fewer usable views (default %(default)s)")
    calib.add_argument("--min-corners", type=_positive_int, default=charuco.DEFAULT_MIN_CORNERS,
                       help="corners a view needs to be used (default %(default)s)")
    calib.add_argument("--grid", type=_pair, default=charuco.DEFAULT_GRID, metavar="COLSxROWS",
                       help="coverage grid over the image (default 8x5)")
    calib.add_argument("--min-coverage", type=_non_negative_float, default=charuco.DEFAULT_MIN_COVERAGE,
                       metavar="FRACTION", help="share of grid cells the corners must touch (default %(default)s)")
    calib.add_argument("--min-tilt", type=_non_negative_float, default=charuco.DEFAULT_MIN_TILT_DEG,
                       metavar="DEG", help="some views must tilt the board this much about each image "
                       "axis; 0 switches the check off (default %(default)s)")
    out = parser.add_argument_group("output")
    out.add_argument("--out", metavar="FILE", help="write the camera_info YAML here (atomically)")
    out.add_argument("--camera-name", default=None, help="camera_name in the YAML (default: camera; "
                     "sim_cage_camera with --sim)")
    out.add_argument("--save-views", metavar="DIR", help="--live/--sim: also write the views used as PNG")
    live = parser.add_argument_group("--live (and --views for --sim)")
    live.add_argument("--views", type=_positive_int, default=None,
                      help="--live/--sim: views to collect or render (default 20 live, 30 sim)")
    live.add_argument("--timeout", type=_positive_float, default=600.0, metavar="S",
                      help="stop collecting after this many seconds (default %(default)s)")
    live.add_argument("--still-px", type=_non_negative_float, default=2.0,
                      help="keep a frame only if the board moved less than this since the previous "
                      "frame; 0: no such check (default %(default)s)")
    live.add_argument("--min-motion-px", type=_non_negative_float, default=40.0,
                      help="a kept view must differ from every other by this mean corner motion "
                      "(default %(default)s)")
    sim = parser.add_argument_group("--sim")
    sim.add_argument("--scene", default=None, help="scene YAML (default $CUBE_SORTER_CONFIG/scenes/default.yaml)")
    sim.add_argument("--resolution", type=_pair, default=None, metavar="WxH",
                     help="render at this size, same field of view (default: the scene camera's)")
    sim.add_argument("--seed", type=int, default=0, help="seed of the board poses (default %(default)s)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    raw = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(remove_ros_args([PROG] + raw)[1:])
    args.ros_args = [PROG] + raw
    try:
        board = CharucoBoardSpec.from_strings(args.squares, args.square_size, args.marker_size,
                                              args.dictionary, args.legacy_pattern)
    except ValueError as exc:
        parser.error(str(exc))
    if args.min_coverage > 1.0:
        parser.error(f"--min-coverage must be within 0..1, got {args.min_coverage}")
    if args.scene is None:
        args.scene = default_scene_file()
    if args.views is None:
        args.views = 30 if args.sim else 20
    return run_command(PROG, lambda: _run(args, board, raw),
                       (CalibrationRefused, CliError, CameraInfoError, ValueError, OSError),  # OSError: a bad path
                       refused=(CalibrationRefused,))


def _run(args, board: CharucoBoardSpec, raw: list[str]) -> int:
    """The command's work once its arguments are checked."""
    if args.print_board:
        image = charuco.board_image(board, args.pixels_per_square)
        path = write_image_atomic(args.print_board, image)
        dpi = args.pixels_per_square / (board.square_size_m / 0.0254)
        print(f"wrote {path} ({image.shape[1]}x{image.shape[0]} px): {board.describe()}; print it at "
              f"{dpi:.1f} dpi so that a square measures {board.square_size_m * 1000:g} mm, and measure it")
        return 0
    if args.sim:
        result, truth = run_sim(args, board)
    elif args.live:
        result, truth = run_live(args, board)
    else:
        result, truth = run_images(args, board)
    _print_result(result)
    if truth is not None:
        figures, bad = compare_with_truth(result, truth)
        print(f"against the true intrinsics: fx {figures['fx_error_rel']:+.4%}, fy {figures['fy_error_rel']:+.4%}, "
              f"cx {figures['cx_error_px']:+.3f} px, cy {figures['cy_error_px']:+.3f} px, "
              f"RMS {figures['rms_px']:.4f} px")
        if bad:
            raise CliError("simulated calibration outside the bounds: " + "; ".join(bad))
    if args.out:
        name = args.camera_name or ("sim_cage_camera" if args.sim else "camera")
        comment = (f"calibrate_camera {' '.join(raw)}\nboard: {board.describe()}\n"
                   f"RMS {result.rms_px:.4f} px over {len(result.per_view_rms_px)} views")
        try:
            path = save_camera_info(result.intrinsics(name), args.out, comment)
        except OSError as exc:
            raise CliError(f"cannot write {args.out}: {exc.strerror or exc}") from None
        print(f"wrote {path}")
    else:
        print("no --out given: nothing written")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
