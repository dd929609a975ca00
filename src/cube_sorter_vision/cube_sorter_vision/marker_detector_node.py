"""marker_detector_node: ArUco markers of cubes and boxes, with poses in base_link.

    ros2 run cube_sorter_vision marker_detector_node
    ros2 topic echo /vision/markers --once

A thin node around :class:`cube_sorter_vision.detection.MarkerDetector` (the geometry, layers
and accuracy are documented there): image + camera_info in, markers in base_link out.

Subscribes (sensor-data QoS):
    camera/image_raw     sensor_msgs/Image        mono8, bgr8, rgb8, bgra8 or rgba8
    camera/camera_info   sensor_msgs/CameraInfo   the latest one is used for every image
Publishes:
    vision/markers       cube_sorter_interfaces/MarkerArray   RELIABLE, depth 10; one message
                         per processed frame (or per ``frames_to_average`` frames), stamped
                         with the (last) image's stamp, frame_id base_link; poses in metres:
                         a cube's centre with its yaw about base z, a box's marker centre with
                         the marker's orientation (box_from_marker_pose gives the box);
                         reprojection error in pixels. Side-face sightings are not published
                         (they only confirm top faces; see detection.py). A cube marker refused
                         as tilted comes as KIND_REFUSED_CUBE with its rough position: nothing
                         to pick, but the planner keeps places and motions clear of it.
    vision/debug_image   sensor_msgs/Image bgr8   RELIABLE, depth 2; the frame with the markers
                         outlined, their axes, ids and layers drawn (refused ones in red),
                         scaled by ``debug_image_scale``; only while someone subscribes
Parameters:
    cell_file (str, read-only)           the cell file: dictionary, cube and marker sizes in
                                         metres, box ids and geometry, hand-eye file; no
                                         positions (default $CUBE_SORTER_CONFIG/cell.yaml)
    hand_eye_file (str, read-only)       T_base_camera YAML (calibrate_hand_eye's output) to use
                                         instead of the cell's ("" = the cell's hand_eye_file)
    max_layers (int, read-only, 1..64)   cubes are looked for in layers 0 .. max_layers - 1 (16)
    frames_to_average (int, 1..100)      average this many frames of a static scene into one
                                         message (1: every frame on its own)
    publish_debug_image (bool)           publish vision/debug_image (true)
    debug_image_scale (float, 0.1..1)    size of the debug image relative to the frame (0.5)
    frame_log (str, read-only)           a JSON-lines file that gets one line per processed
                                         frame: stamp, detection time [ms], detections and
                                         refusals ("" = off; sort_cubes.sh writes detections.jsonl)
A marker refused by the geometry checks (tilted, between layers, ...) is logged at info the
first time for each id and kind of reason, at debug after that.
A frame is refused with a warning (at most one every 5 s per kind of problem), never a crash:
before any valid camera_info, with a camera_info that describes no camera, of another size
than the camera_info, or malformed (unknown encoding, wrong data length). A missing or
malformed cell or hand-eye file stops the node at start with exit status 1 and the reason.
"""
from __future__ import annotations

import re

import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image

from cube_sorter_interfaces.msg import Marker, MarkerArray

from .detection import (FACE_TOP, KIND_BOX, FrameResult, MarkerDetector, MultiFrameAverager,
                        draw_detections)
from .hand_eye import load_hand_eye
from .ros_image import ImageEncodingError, image_to_msg, msg_to_image, msg_to_intrinsics, to_gray
from cube_sorter_robot.cell import default_cell_file, load_cell
from cube_sorter_robot.node_main import CheckedParameters, run_node
from cube_sorter_robot.transforms import quat_wxyz_of_yaw

THROTTLE_S = 5.0


def detections_to_msg(detections, header, rejected=()) -> MarkerArray:
    """MarkerArray of the top faces and boxes among ``detections`` (side faces left out), and
    of the refused cube markers in ``rejected`` whose position is known (KIND_REFUSED_CUBE)."""
    out = MarkerArray()
    out.header.stamp = header.stamp
    out.header.frame_id = "base_link"
    for d in detections:
        if d.kind != KIND_BOX and d.face != FACE_TOP:
            continue
        m = Marker()
        m.marker_id = int(d.marker_id)
        m.kind = Marker.KIND_BOX if d.kind == KIND_BOX else Marker.KIND_CUBE
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in d.position_m)
        m.pose.orientation.w, _, _, m.pose.orientation.z = quat_wxyz_of_yaw(d.yaw_rad)
        m.layer = -1 if d.kind == KIND_BOX else int(d.layer)
        m.image_corners = [float(v) for v in np.asarray(d.corners_px, dtype=float).ravel()]
        m.reprojection_error_px = float(d.reprojection_error_px)
        m.views = int(d.views)
        out.markers.append(m)
    for r in rejected:
        if r.position_m is None:
            continue
        m = Marker(marker_id=int(r.marker_id), kind=Marker.KIND_REFUSED_CUBE, layer=-1, views=1)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in r.position_m)
        m.pose.orientation.w = 1.0
        m.image_corners = [float(v) for v in np.asarray(r.corners_px, dtype=float).ravel()]
        out.markers.append(m)
    return out


class MarkerDetectorNode(CheckedParameters, Node):
    def __init__(self, **kwargs):
        super().__init__("marker_detector_node", **kwargs)
        self.declare_parameter("cell_file", default_cell_file(),
                               ParameterDescriptor(description="cell YAML: dictionary, cube and "
                                                   "marker sizes [m], box ids and geometry, "
                                                   "hand-eye file (no positions)", read_only=True))
        self.declare_parameter("hand_eye_file", "",
                               ParameterDescriptor(description="hand-eye YAML with T_base_camera "
                                                   "(camera_optical_frame in base_link); \"\" = "
                                                   "the cell file's hand_eye_file", read_only=True))
        self.declare_parameter("max_layers", 16, ParameterDescriptor(
            description="cubes are looked for in layers 0 .. max_layers - 1", read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=64, step=1)]))
        self.declare_parameter("frames_to_average", 1, ParameterDescriptor(
            description="frames of a static scene averaged into one vision/markers message",
            integer_range=[IntegerRange(from_value=1, to_value=100, step=1)]))
        self.declare_parameter("reliable_images", False, ParameterDescriptor(
            description="subscribe camera/image_raw RELIABLE (needs camera_node reliable:=true); "
                        "full frames on best-effort QoS can be lost under load", read_only=True))
        self.declare_parameter("publish_debug_image", True, ParameterDescriptor(
            description="publish vision/debug_image (markers, axes, ids, layers drawn)"))
        self.declare_parameter("debug_image_scale", 0.5, ParameterDescriptor(
            description="debug image size relative to the camera frame",
            floating_point_range=[FloatingPointRange(from_value=0.1, to_value=1.0, step=0.0)]))
        self.declare_parameter("frame_log", "", ParameterDescriptor(
            description="JSON-lines file: per processed frame its stamp, detection time and every "
                        "detection and refusal (\"\" = none; the benchmark reads it)", read_only=True))

        from cube_sorter_robot.files import JsonLinesLog
        self.cell = load_cell(self.get_parameter("cell_file").value)      # CellError: exit 1
        hand_eye_file = self.get_parameter("hand_eye_file").value or self.cell.hand_eye_file
        self.T_base_camera = load_hand_eye(hand_eye_file)                 # HandEyeError: exit 1
        self.max_layers = int(self.get_parameter("max_layers").value)
        self.detector: MarkerDetector | None = None
        self.camera_info_problem, self._early_image = "no camera_info received yet on camera/camera_info", None
        self._intrinsics_key = None
        self.averager = MultiFrameAverager(radius_m=self.cell.cube_size_m / 2.0)
        self.frames_received = 0
        self.frames_processed = 0
        self.frames_dropped = 0
        self.last_drop_reason = ""
        self.last_frame: FrameResult | None = None
        self._rejected_seen: set[tuple[int, str]] = set()
        log_path = self.get_parameter("frame_log").value
        try:
            self.frame_log = JsonLinesLog(log_path, warn=self.get_logger().error) if log_path else None
        except OSError as exc:
            raise ValueError(f"parameter frame_log='{log_path}' cannot be written: {exc}") from None

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.markers_pub = self.create_publisher(MarkerArray, "vision/markers", reliable)
        # RELIABLE: matches both reliable and best-effort subscribers (before.png, viewers)
        debug_qos = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
        self.debug_pub = self.create_publisher(Image, "vision/debug_image", debug_qos)
        image_qos = qos_profile_sensor_data
        if self.get_parameter("reliable_images").value:
            image_qos = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(CameraInfo, "camera/camera_info", self._on_camera_info, image_qos)
        self.create_subscription(Image, "camera/image_raw", self._on_image, image_qos)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"marker_detector_node: cell '{self.cell.name}' ({self.cell.dictionary}, cube "
            f"{self.cell.cube_size_m} m with {self.cell.cube_marker_size_m} m markers, box ids "
            f"{list(self.cell.box_marker_ids)} with {self.cell.box_marker_size_m} m markers), "
            f"camera pose from {hand_eye_file}; waiting for camera/camera_info")

    # -- configuration ---------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        for param in params:
            if param.name == "frames_to_average":
                self.averager.reset()  # a new count starts with the next frame
        return SetParametersResult(successful=True)

    def _on_camera_info(self, msg: CameraInfo) -> None:
        key = (msg.width, msg.height, tuple(msg.k), tuple(msg.d))
        if key == self._intrinsics_key:
            return
        try:
            intrinsics = msg_to_intrinsics(msg)
            self.detector = MarkerDetector.from_scene(self.cell, self.T_base_camera, intrinsics,
                                                      max_layers=self.max_layers)
        except ValueError as exc:   # a malformed one never replaces a good one: the detector stays
            problem = f"camera_info refused: {exc}"
            self.camera_info_problem = self.camera_info_problem if self.detector else problem
            self.get_logger().warning(problem + (" (the last good one kept)" if self.detector else ""),
                                      throttle_duration_sec=THROTTLE_S)
            return
        self._intrinsics_key = key
        self.camera_info_problem = ""
        self.averager.reset()
        self.get_logger().info(f"camera: {intrinsics.width}x{intrinsics.height}, fx "
                               f"{intrinsics.fx:.1f} px, fy {intrinsics.fy:.1f} px")
        early, self._early_image = self._early_image, None   # the frame this camera_info was sent with
        if early is not None:
            self._on_image(early)

    # -- frames ----------------------------------------------------------------------------
    def _drop(self, reason: str) -> None:
        self.frames_dropped += 1
        self.last_drop_reason = reason
        self.get_logger().warning(f"frame dropped: {reason}", throttle_duration_sec=THROTTLE_S)

    def _on_image(self, msg: Image) -> None:
        self.frames_received += 1
        detector = self.detector
        if detector is None:   # the first frame may come before the camera_info sent after it: kept
            if self._early_image is not None:
                self._drop(self.camera_info_problem)
            self._early_image = msg
            return
        try:
            image = msg_to_image(msg)
            gray = to_gray(image, msg.encoding)
        except (ImageEncodingError, ValueError) as exc:
            self._drop(f"malformed image: {exc}")
            return
        if (msg.width, msg.height) != detector.image_size:
            self._drop(f"the image is {msg.width}x{msg.height} but camera_info says "
                       f"{detector.image_size[0]}x{detector.image_size[1]}")
            return
        try:
            frame = detector.detect_frame(gray)
        except ValueError as exc:
            self._drop(str(exc))
            return
        self.frames_processed += 1
        self.last_frame = frame
        self._report_rejections(frame)
        if self.frame_log is not None:
            self.frame_log.write(frame_record(msg.header.stamp, frame))
        frames_to_average = int(self.get_parameter("frames_to_average").value)
        detections = frame.detections
        if frames_to_average > 1:
            self.averager.add(detections)
            if self.averager.frames < frames_to_average:
                detections = None
            else:
                detections = self.averager.result()
                self.averager.reset()
        if detections is not None:
            self.markers_pub.publish(detections_to_msg(detections, msg.header, frame.rejected))
        if (self.get_parameter("publish_debug_image").value
                and self.debug_pub.get_subscription_count() > 0):
            scale = float(self.get_parameter("debug_image_scale").value)
            source = image if msg.encoding in ("mono8", "bgr8") else to_bgr(image, msg.encoding)
            drawn = draw_detections(source, frame, detector, scale)
            self.debug_pub.publish(image_to_msg(drawn, "bgr8", header=msg.header))


    def _report_rejections(self, frame: FrameResult) -> None:
        """A refused marker is logged at info the first time its id is refused for a reason
        (a cube the coordinator never hears of is otherwise invisible), then at debug."""
        for rejection in frame.rejected:
            # the kind of reason: its words, the numbers in it left out
            key = (int(rejection.marker_id), re.sub(r"[-+]?\d[\d.]*", "#", rejection.reason))
            text = f"marker id {rejection.marker_id} refused: {rejection.reason}"
            if key in self._rejected_seen:
                self.get_logger().debug(text)
            else:
                self._rejected_seen.add(key)
                self.get_logger().info(text)

    def destroy_node(self):
        if self.frame_log is not None:
            self.frame_log.close()
        super().destroy_node()


def frame_record(stamp, frame: FrameResult) -> dict:
    """One line of the frame log: the frame's stamp [s], the detector's times [ms], every
    detection (id, kind, layer, centre [m], yaw [rad], reprojection [px], views) and refusal."""
    return {
        "stamp": stamp.sec + 1e-9 * stamp.nanosec,
        "detect_ms": round(1000.0 * frame.detect_time_s, 3),
        "total_ms": round(1000.0 * frame.total_time_s, 3),
        "detections": [{"id": int(d.marker_id), "kind": d.kind, "layer": int(d.layer),
                        "position": [round(float(v), 6) for v in d.position_m],
                        "yaw": round(float(d.yaw_rad), 6),
                        "reprojection_px": round(float(d.reprojection_error_px), 4),
                        "views": int(d.views)} for d in frame.detections],
        "rejected": [{"id": int(r.marker_id), "reason": r.reason,
                      **({"position": [round(float(v), 6) for v in r.position_m]}
                         if r.position_m is not None else {})} for r in frame.rejected],
    }


def to_bgr(image: np.ndarray, encoding: str) -> np.ndarray:
    """BGR copy of a colour image of ``encoding`` (rgb8, bgra8, rgba8)."""
    import cv2

    codes = {"rgb8": cv2.COLOR_RGB2BGR, "bgra8": cv2.COLOR_BGRA2BGR, "rgba8": cv2.COLOR_RGBA2BGR}
    return cv2.cvtColor(image, codes[encoding])


def main(args=None) -> int:
    return run_node(MarkerDetectorNode, "marker_detector_node", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
