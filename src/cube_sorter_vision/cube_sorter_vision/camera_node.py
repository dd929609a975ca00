"""camera_node: publishes camera frames and the camera's intrinsics.

    ros2 run cube_sorter_vision camera_node --ros-args -p backend:=files -p files:=shots/ \
        -p camera_info_file:=config/camera_info/sim_default.yaml

Publishes (sensor-data QoS, frame ``frame_id``, stamped with the node's clock, sim time under
``use_sim_time``):
    camera/image_raw      sensor_msgs/Image        bgr8 or mono8 (parameter ``encoding``)
    camera/camera_info    sensor_msgs/CameraInfo   from ``camera_info_file``, one per image
Services:
    camera/trigger        std_srvs/Trigger         grab one frame now and publish it
Parameters:
    backend (str, read-only)   files | device | basler | sim
    camera_info_file (str)     camera_calibration YAML; required (a clear error at start if bad)
    rate_hz (float >= 0)       frames per second; 0 = only on trigger
    encoding (str)             bgr8 | mono8
    frame_id (str)             camera_optical_frame
    reliable (bool)            RELIABLE instead of best effort (a full 1920x1200 frame is ~7 MB:
                               on best effort, under load, frames get lost)
    files (str), loop (bool)   files backend: a folder or a glob; start over at the end
    device (str)               device backend: a cv2.VideoCapture index ("0") or URL
    basler_name, basler_ip (str), exposure_us, gain (float)   basler backend
    scene_file (str)           sim backend: the scene YAML the robot node simulates
    truth_log (str)            sim backend: JSON-lines file, per published frame its stamp, the
                               arm's joints, the gripper opening and the simulator's pose of
                               every cube ("" = off; for benchmarks and for re-rendering a frame)
The sim backend renders the MuJoCo world of ``scene_file`` with every body placed from the
latest sim/world_state, stamps the frame with that state's sim time, and renders only when a
frame is wanted (timer or trigger), never at every physics step.
"""
from __future__ import annotations

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger

from .camera_info import CameraInfoError, load_camera_info
from .image_sources import BaslerSource, DeviceSource, FileSource, SourceError
from .ros_image import image_to_msg, intrinsics_to_msg, to_gray
from cube_sorter_robot.files import config_path, default_scene_file
from cube_sorter_robot.node_main import CheckedParameters, run_node

BACKENDS = ("files", "device", "basler", "sim")
ENCODINGS = ("bgr8", "mono8")


def frame_id_problem(frame_id: str) -> str | None:
    if not frame_id or not all(ch.isalnum() or ch in "_/" for ch in frame_id):
        return "it takes a non-empty frame name (letters, digits, _ and /)"
    return None


class SimSource:
    """Renders the simulated cage camera at the latest sim/world_state (only when asked)."""

    def __init__(self, node: Node, scene_file: str, intrinsics):
        from cube_sorter_interfaces.msg import WorldState
        from cube_sorter_robot.scene import load_scene

        from .sim_camera import SimCamera

        scene = load_scene(scene_file)
        if (scene.camera.width_px, scene.camera.height_px) != (intrinsics.width, intrinsics.height):
            raise ValueError(f"the scene's camera is {scene.camera.width_px}x"
                             f"{scene.camera.height_px} but the camera_info file says "
                             f"{intrinsics.width}x{intrinsics.height}")
        self.camera = SimCamera(scene)
        self.world = None
        self.stamp = None
        self.rendered = None   # the WorldState of the last frame grabbed
        self._logger = node.get_logger()
        node.create_subscription(WorldState, "sim/world_state", self._on_world, 10)

    def _on_world(self, msg) -> None:
        poses = [v for c in msg.cubes for v in (c.pose.position.x, c.pose.position.y, c.pose.position.z,
                                                c.pose.orientation.w, c.pose.orientation.z)]
        values = [*msg.joint_positions, msg.gripper_opening_m, *poses]
        if len(msg.joint_positions) != 6 or not np.all(np.abs(values) <= 100):
            self._logger.warning("sim/world_state without six joints or with a value not finite or beyond 100: "
                                 "dropped", throttle_duration_sec=5.0)
            return
        self.world = msg

    def grab(self):
        ws = self.world
        if ws is None:
            return None
        cubes = [(c.name, (c.pose.position.x, c.pose.position.y, c.pose.position.z),
                  (c.pose.orientation.w, c.pose.orientation.x, c.pose.orientation.y, c.pose.orientation.z))
                 for c in ws.cubes]
        self.camera.set_state(list(ws.joint_positions), ws.gripper_opening_m, cubes)
        self.rendered = ws
        self.stamp = ws.header.stamp
        return self.camera.render()

    def truth_record(self) -> dict:
        """The truth-log line of the last frame grabbed: its stamp [s], the arm's joints [rad],
        the gripper opening [m] and every cube's simulated pose (centre [m], wxyz)."""
        ws = self.rendered
        return {"stamp": ws.header.stamp.sec + 1e-9 * ws.header.stamp.nanosec,
                "joints": [round(float(v), 6) for v in ws.joint_positions],
                "gripper": round(float(ws.gripper_opening_m), 6),
                "cubes": [{"name": c.name, "marker_id": int(c.marker_id),
                           "position": [round(float(v), 6) for v in
                                        (c.pose.position.x, c.pose.position.y, c.pose.position.z)],
                           "quaternion_wxyz": [round(float(v), 6) for v in
                                               (c.pose.orientation.w, c.pose.orientation.x,
                                                c.pose.orientation.y, c.pose.orientation.z)]}
                          for c in ws.cubes]}

    def close(self) -> None:
        self.camera.close()


class CameraNode(CheckedParameters, Node):
    PARAMETER_CHECKS = {"encoding": lambda v: None if v in ENCODINGS else f"it takes one of {', '.join(ENCODINGS)}",
                        "frame_id": frame_id_problem}

    def __init__(self, **kwargs):
        super().__init__("camera_node", **kwargs)
        self.declare_parameter("backend", "files", ParameterDescriptor(
            description="Frame source: " + " | ".join(BACKENDS), read_only=True))
        self.declare_parameter("camera_info_file", config_path("camera_info", "sim_default.yaml"),
                               ParameterDescriptor(description="camera_calibration YAML with the intrinsics",
                                                   read_only=True))
        self.declare_parameter("rate_hz", 1.0, ParameterDescriptor(
            description="Frames per second; 0 = only when camera/trigger is called",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=60.0, step=0.0)]))
        self.declare_parameter("encoding", "bgr8", ParameterDescriptor(
            description="Image encoding: bgr8 | mono8"))
        self.declare_parameter("reliable", False, ParameterDescriptor(
            description="publish RELIABLE instead of sensor-data best effort (serves both kinds of "
                        "subscriber; full frames on best effort can be lost under load)", read_only=True))
        self.declare_parameter("frame_id", "camera_optical_frame", ParameterDescriptor(
            description="frame_id of the images (REP 103 optical frame)"))
        self.declare_parameter("files", "", ParameterDescriptor(
            description="files backend: a folder of images or a glob", read_only=True))
        self.declare_parameter("loop", True, ParameterDescriptor(
            description="files backend: start over after the last image", read_only=True))
        self.declare_parameter("device", "0", ParameterDescriptor(
            description="device backend: cv2.VideoCapture index or URL", read_only=True))
        self.declare_parameter("scene_file", default_scene_file(), ParameterDescriptor(
            description="sim backend: the scene YAML the robot node simulates", read_only=True))
        self.declare_parameter("truth_log", "", ParameterDescriptor(
            description="sim backend: JSON-lines file that gets, per published frame, its stamp and "
                        "the simulator's pose of every cube in it (\"\" = none; for benchmarks)",
            read_only=True))
        self.declare_parameter("basler_name", "", ParameterDescriptor(read_only=True))
        self.declare_parameter("basler_ip", "", ParameterDescriptor(read_only=True))
        self.declare_parameter("exposure_us", 0.0, ParameterDescriptor(
            description="basler backend: exposure time in microseconds, 0 = auto", read_only=True))
        self.declare_parameter("gain", 0.0, ParameterDescriptor(
            description="basler backend: gain, 0 = auto", read_only=True))

        backend = self.get_parameter("backend").value
        if backend not in BACKENDS:
            raise ValueError(f"parameter backend='{backend}' is not one of {', '.join(BACKENDS)}")
        self._check_encoding(self.get_parameter("encoding").value)
        path = self.get_parameter("camera_info_file").value
        self.intrinsics = load_camera_info(path)  # raises CameraInfoError with the reason
        self.source = self._make_source(backend)
        self.backend = backend
        self.truth_log = None
        truth_path = self.get_parameter("truth_log").value
        if truth_path:
            if backend != "sim":
                raise ValueError(f"parameter truth_log is for the sim backend only (backend is '{backend}')")
            from cube_sorter_robot.files import JsonLinesLog
            try:
                self.truth_log = JsonLinesLog(truth_path, warn=self.get_logger().error)
            except OSError as exc:
                raise ValueError(f"parameter truth_log='{truth_path}' cannot be written: {exc}") from None

        qos = qos_profile_sensor_data
        if self.get_parameter("reliable").value:
            qos = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
        self.image_pub = self.create_publisher(Image, "camera/image_raw", qos)
        self.info_pub = self.create_publisher(CameraInfo, "camera/camera_info", qos)
        self.create_service(Trigger, "camera/trigger", self._on_trigger)
        self.frames_published = 0
        self._timer = None
        self._set_rate(self.get_parameter("rate_hz").value)
        frame_id = self.get_parameter("frame_id").value
        if frame_id_problem(frame_id):
            raise ValueError(f"parameter frame_id={frame_id!r}: {frame_id_problem(frame_id)}")
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"camera_node: backend {backend}, {self.intrinsics.width}x{self.intrinsics.height} "
            f"from {path}, {self.get_parameter('rate_hz').value} Hz")

    # -- configuration ---------------------------------------------------------------------
    @staticmethod
    def _check_encoding(encoding: str) -> None:
        if encoding not in ENCODINGS:
            raise ValueError(f"parameter encoding='{encoding}' is not one of {', '.join(ENCODINGS)}")

    def _make_source(self, backend: str):
        p = self.get_parameter
        if backend == "files":
            if not p("files").value:
                raise ValueError("backend 'files' needs the parameter files (a folder or a glob)")
            return FileSource(p("files").value, loop=p("loop").value)
        if backend == "device":
            return DeviceSource(p("device").value, self.intrinsics.width, self.intrinsics.height)
        if backend == "basler":
            return BaslerSource(p("basler_name").value, p("basler_ip").value,
                                p("exposure_us").value, p("gain").value)
        return SimSource(self, p("scene_file").value, self.intrinsics)

    def _set_rate(self, rate_hz: float) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        if rate_hz > 0:
            self._timer = self.create_timer(1.0 / rate_hz, self._publish_frame)

    def _on_set_parameters(self, params) -> SetParametersResult:
        for param in params:      # checked before, whole (CheckedParameters, PARAMETER_CHECKS)
            if param.name == "rate_hz":
                self._set_rate(float(param.value))
        return SetParametersResult(successful=True)

    # -- frames ----------------------------------------------------------------------------
    def _publish_frame(self) -> bool:
        try:
            frame = self.source.grab()
        except SourceError as exc:
            self.get_logger().error(str(exc), throttle_duration_sec=5.0)
            return False
        if frame is None:
            what = "no sim/world_state received yet" if self.backend == "sim" else "no frame from the source"
            self.get_logger().warning(what, throttle_duration_sec=5.0)
            return False
        h, w = frame.shape[:2]
        if (w, h) != (self.intrinsics.width, self.intrinsics.height):
            self.get_logger().warning(
                f"frame is {w}x{h} but the camera_info is {self.intrinsics.width}x"
                f"{self.intrinsics.height}: dropped (use the camera_info of this camera)",
                throttle_duration_sec=5.0)
            return False
        encoding = self.get_parameter("encoding").value
        image = to_gray(frame, "bgr8") if encoding == "mono8" else frame
        # sim: the stamp of the world state rendered (sim time), so a frame is provably fresh
        stamp = getattr(self.source, "stamp", None) or self.get_clock().now().to_msg()
        img_msg = image_to_msg(image, encoding)
        img_msg.header.stamp = stamp
        img_msg.header.frame_id = self.get_parameter("frame_id").value
        info_msg = intrinsics_to_msg(self.intrinsics, img_msg.header)
        self.image_pub.publish(img_msg)
        self.info_pub.publish(info_msg)
        self.frames_published += 1
        self._last_stamp = stamp
        if self.truth_log is not None:
            self.truth_log.write(self.source.truth_record())
        return True

    def _on_trigger(self, request, response):
        if self.image_pub.get_subscription_count() == 0:   # (just started: not matched yet) it would be lost
            response.success, response.message = False, "nothing subscribes to camera/image_raw yet: ask again"
            return response
        response.success = self._publish_frame()
        if response.success:
            s = self._last_stamp
            response.message = f"published frame {self.frames_published} stamped {s.sec}.{s.nanosec:09d}"
        else:
            response.message = "no frame could be published (see the node's log)"
        return response

    def destroy_node(self):
        if self.truth_log is not None:
            self.truth_log.close()
        try:
            self.source.close()
        finally:
            super().destroy_node()


def main(args=None) -> int:
    return run_node(CameraNode, "camera_node", (ValueError, CameraInfoError, SourceError), args=args)

if __name__ == "__main__":
    raise SystemExit(main())
