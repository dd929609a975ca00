"""marker_detector_node in-process: a rendered frame + camera_info in, MarkerArray out; frames
it cannot use are dropped without a crash; a bad hand-eye file stops it at start."""
import math
import subprocess
import sys

import cv2
import pytest
import rclpy
from builtin_interfaces.msg import Time
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image

from cube_sorter_interfaces.msg import Marker, MarkerArray
from cube_sorter_robot.scene import box_from_marker_pose, load_scene
from cube_sorter_vision.marker_detector_node import MarkerDetectorNode
from cube_sorter_vision.ros_image import image_to_msg, intrinsics_to_msg
from cube_sorter_vision.sim_camera import SimCamera

SIZE = (960, 600)
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope="module")
def frame():
    """The default scene rendered at 960x600 (arm out of view): (scene, bgr image, intrinsics)."""
    from pathlib import Path

    scene = load_scene(Path(__file__).resolve().parents[2] / "config" / "scenes" / "default.yaml")
    camera = SimCamera(scene, *SIZE)
    cubes = [(c.name, scene.cube_center(c), (math.cos(c.yaw_rad / 2), 0.0, 0.0, math.sin(c.yaw_rad / 2)))
             for c in scene.cubes]
    camera.set_state([1.2, 0.0, 0.0, 0.0, 0.0, 0.0], 0.05, cubes)
    image = camera.render()
    intrinsics = camera.intrinsics()
    camera.close()
    return scene, image, intrinsics


class Rig:
    """The node under test and a probe node publishing frames and collecting its output."""

    def __init__(self, ros_context, executor, spin_until, repo_root, **params):
        overrides = [Parameter("cell_file", value=str(repo_root / "config/cell.yaml")),
                     Parameter("hand_eye_file",
                               value=str(repo_root / "config/hand_eye/sim_default.yaml"))]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.node = MarkerDetectorNode(context=ros_context, parameter_overrides=overrides)
        self.probe = rclpy.create_node("probe", context=ros_context)
        executor.add_node(self.node)
        executor.add_node(self.probe)
        self.executor, self.spin_until = executor, spin_until
        self.image_pub = self.probe.create_publisher(Image, "camera/image_raw",
                                                     qos_profile_sensor_data)
        self.info_pub = self.probe.create_publisher(CameraInfo, "camera/camera_info",
                                                    qos_profile_sensor_data)
        self.markers, self.debug_images = [], []
        self.probe.create_subscription(MarkerArray, "vision/markers", self.markers.append, RELIABLE)
        self.probe.create_subscription(Image, "vision/debug_image", self.debug_images.append,
                                       qos_profile_sensor_data)
        assert spin_until(executor, lambda: self.image_pub.get_subscription_count() > 0
                          and self.info_pub.get_subscription_count() > 0
                          and self.node.markers_pub.get_subscription_count() > 0)

    def send_info(self, info_msg) -> None:
        self.info_pub.publish(info_msg)
        assert self.spin_until(self.executor, lambda: self.node._intrinsics_key is not None
                               or "refused" in self.node.camera_info_problem)

    def send_image(self, image_msg, expect: str = "markers", count: int = 1) -> None:
        before = (len(self.markers), self.node.frames_dropped)
        self.image_pub.publish(image_msg)
        if expect == "markers":
            assert self.spin_until(self.executor, lambda: len(self.markers) >= before[0] + count)
        else:
            assert self.spin_until(self.executor,
                                   lambda: self.node.frames_dropped >= before[1] + 1)


def _image_msg(image, sec=12, nanosec=345_000_000, encoding="bgr8"):
    msg = image_to_msg(image if encoding == "bgr8" else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY),
                       encoding)
    msg.header.stamp = Time(sec=sec, nanosec=nanosec)
    msg.header.frame_id = "camera_optical_frame"
    return msg


def test_a_frame_gives_markers_in_base_link(ros_context, executor, spin_until, repo_root, frame):
    scene, image, intrinsics = frame
    rig = Rig(ros_context, executor, spin_until, repo_root)
    rig.send_info(intrinsics_to_msg(intrinsics))
    assert rig.node.detector is not None
    rig.send_image(_image_msg(image))
    msg = rig.markers[-1]
    assert msg.header.stamp == Time(sec=12, nanosec=345_000_000)
    assert msg.header.frame_id == "base_link"
    boxes = {m.marker_id: m for m in msg.markers if m.kind == Marker.KIND_BOX}
    cubes = [m for m in msg.markers if m.kind == Marker.KIND_CUBE]
    assert set(boxes) == {0, 1, 2}
    for box in scene.boxes:
        m = boxes[box.marker_id]
        yaw = 2.0 * math.atan2(m.pose.orientation.z, m.pose.orientation.w)
        c, s = math.cos(yaw), math.sin(yaw)
        position = (m.pose.position.x, m.pose.position.y, m.pose.position.z)
        x, y, _ = box_from_marker_pose(scene, position, [[c, -s, 0], [s, c, 0], [0, 0, 1]])
        assert math.hypot(x - box.x_m, y - box.y_m) < 0.002 and m.layer == -1
    assert len(cubes) >= 6  # of 9 visible tops; at half resolution a few are refused, none wrong
    for m in cubes:
        truth = min(scene.cubes, key=lambda c: math.dist(scene.cube_center(c),
                                                         (m.pose.position.x, m.pose.position.y,
                                                          m.pose.position.z)))
        assert (truth.marker_id, truth.layer) == (m.marker_id, m.layer)
        assert math.hypot(truth.x_m - m.pose.position.x, truth.y_m - m.pose.position.y) < 0.0015
        assert m.pose.position.z == pytest.approx((truth.layer + 0.5) * scene.cube_size_m)
        assert m.pose.orientation.x == 0.0 and m.pose.orientation.y == 0.0
        assert len(m.image_corners) == 8 and m.views == 1
        assert 0.0 <= m.reprojection_error_px < 1.0
    # a mono8 frame works the same, and the debug image comes at half size, bgr8
    rig.send_image(_image_msg(image, sec=13, encoding="mono8"))
    assert rig.markers[-1].header.stamp.sec == 13
    assert len(rig.markers[-1].markers) == len(msg.markers)
    assert spin_until(executor, lambda: len(rig.debug_images) >= 1)
    debug = rig.debug_images[-1]
    assert (debug.width, debug.height, debug.encoding) == (480, 300, "bgr8")
    assert rig.node.frames_dropped == 0


def test_frames_before_camera_info_are_dropped(ros_context, executor, spin_until, repo_root, frame):
    """Before a usable camera_info only the last frame is kept (for the camera_info sent after
    it); every earlier one is dropped, with the reason."""
    _, image, intrinsics = frame
    rig = Rig(ros_context, executor, spin_until, repo_root)
    rig.image_pub.publish(_image_msg(image, sec=1))
    assert rig.spin_until(rig.executor, lambda: rig.node.frames_received >= 1)
    rig.send_image(_image_msg(image, sec=2), expect="drop")              # the first one goes
    assert "no camera_info" in rig.node.last_drop_reason
    assert rig.markers == []
    # an uncalibrated camera_info (all zeros) is refused too, frames still dropped
    rig.send_info(CameraInfo(width=SIZE[0], height=SIZE[1]))
    assert rig.node.detector is None and "camera_info refused" in rig.node.camera_info_problem
    rig.send_image(_image_msg(image, sec=3), expect="drop")
    assert "camera_info refused" in rig.node.last_drop_reason and rig.node.frames_dropped == 2
    # the node lives on: a valid camera_info, and the frame kept is processed, then the next one
    rig.send_info(intrinsics_to_msg(intrinsics))
    assert rig.spin_until(rig.executor, lambda: len(rig.markers) >= 1)
    assert rig.markers[0].header.stamp.sec == 3
    rig.markers.clear()
    rig.send_image(_image_msg(image))
    assert len(rig.markers) == 1 and rig.markers[0].markers
    # a malformed camera_info after a good one (a fuzzing publisher) does not stop the detector
    good = rig.node.detector
    rig.send_info(CameraInfo(width=SIZE[0], height=SIZE[1]))
    rig.spin_until(rig.executor, lambda: False, timeout_s=0.5)   # (nothing to see: it is dropped)
    assert rig.node.detector is good and rig.node.camera_info_problem == ""
    rig.send_image(_image_msg(image))
    assert len(rig.markers) == 2 and rig.markers[1].markers


def test_a_first_frame_before_its_camera_info_is_kept_and_detected_once_the_info_comes(
        ros_context, executor, spin_until, repo_root, frame):
    """camera_node sends a frame, then its camera_info: the first frame of a run may overtake it
    (a 7 MB image against a small message). It is kept (one frame) and detected once the
    camera_info comes, not dropped (a lost first photo cost the coordinator 5 s to ask again)."""
    _, image, intrinsics = frame
    rig = Rig(ros_context, executor, spin_until, repo_root)
    rig.image_pub.publish(_image_msg(image))
    assert rig.spin_until(rig.executor, lambda: rig.node.frames_received >= 1)
    assert rig.markers == [] and rig.node.frames_dropped == 0
    info = intrinsics_to_msg(intrinsics)
    info.header.stamp = Time(sec=12, nanosec=345_000_000)
    rig.info_pub.publish(info)
    assert rig.spin_until(rig.executor, lambda: len(rig.markers) >= 1)
    assert rig.markers[0].header.stamp == Time(sec=12, nanosec=345_000_000) and rig.markers[0].markers
    assert rig.node.frames_dropped == 0


def test_malformed_and_mismatched_images_are_dropped(ros_context, executor, spin_until, repo_root,
                                                     frame):
    _, image, intrinsics = frame
    rig = Rig(ros_context, executor, spin_until, repo_root)
    rig.send_info(intrinsics_to_msg(intrinsics))
    short = _image_msg(image)
    short.data = bytes(short.data[: len(short.data) // 2])
    rig.send_image(short, expect="drop")
    assert "malformed" in rig.node.last_drop_reason
    odd = _image_msg(image)
    odd.encoding = "yuv422"
    rig.send_image(odd, expect="drop")
    assert "yuv422" in rig.node.last_drop_reason
    small = _image_msg(cv2.resize(image, (480, 300)))
    rig.send_image(small, expect="drop")
    assert "480x300" in rig.node.last_drop_reason
    assert rig.markers == [] and rig.node.frames_dropped == 3
    rig.send_image(_image_msg(image))       # and still alive
    assert rig.markers[-1].markers


def test_frames_are_averaged(ros_context, executor, spin_until, repo_root, frame):
    _, image, intrinsics = frame
    rig = Rig(ros_context, executor, spin_until, repo_root, frames_to_average=3,
              publish_debug_image=False)
    rig.send_info(intrinsics_to_msg(intrinsics))
    for k in range(3):
        rig.image_pub.publish(_image_msg(image, sec=20 + k))
        assert spin_until(executor, lambda: rig.node.frames_processed == k + 1)
    assert spin_until(executor, lambda: len(rig.markers) == 1)
    msg = rig.markers[0]
    assert msg.header.stamp.sec == 22
    assert msg.markers and all(m.views == 3 for m in msg.markers)
    assert rig.debug_images == []


def test_bad_hand_eye_file_stops_the_node(ros_context, repo_root, tmp_path, ros_env):
    broken = tmp_path / "hand_eye.yaml"
    broken.write_text("translation: [0, 0]\nrotation: [1, 0, 0]\n")
    params = [Parameter("hand_eye_file", value=str(broken)),
              Parameter("cell_file", value=str(repo_root / "config/cell.yaml"))]
    with pytest.raises(ValueError, match="translation needs 3 numbers"):
        MarkerDetectorNode(context=ros_context, parameter_overrides=params)
    result = subprocess.run(
        [sys.executable, "-m", "cube_sorter_vision.marker_detector_node", "--ros-args", "-p",
         f"hand_eye_file:={tmp_path / 'missing.yaml'}"],
        env=ros_env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 1, result.stderr
    assert "missing.yaml" in result.stderr and "does not exist" in result.stderr
    assert "Traceback" not in result.stderr


def test_frame_log_records_every_processed_frame(ros_context, executor, spin_until, repo_root, frame,
                                                  tmp_path):
    """frame_log: one JSON line per processed frame, with the stamp, the times and the same
    cubes as the published message; a dropped frame writes nothing."""
    from cube_sorter_robot.files import read_json_lines

    scene, image, intrinsics = frame
    log = tmp_path / "logs" / "detections.jsonl"
    rig = Rig(ros_context, executor, spin_until, repo_root, frame_log=str(log))
    rig.send_info(intrinsics_to_msg(intrinsics))
    rig.send_image(_image_msg(image, sec=21, nanosec=500_000_000))
    bad = _image_msg(image)
    bad.data = bytes(bad.data[:-3])   # truncated: dropped
    rig.send_image(bad, expect="drop")
    rig.send_image(_image_msg(image, sec=22, nanosec=0, encoding="mono8"))
    lines = read_json_lines(log)
    assert [d["stamp"] for d in lines] == [21.5, 22.0]
    published = sorted((m.marker_id, m.layer) for m in rig.markers[0].markers if m.kind == Marker.KIND_CUBE)
    logged = sorted((d["id"], d["layer"]) for d in lines[0]["detections"] if d["kind"] == "cube")
    assert logged == published and logged
    assert 0.0 < lines[0]["detect_ms"] <= lines[0]["total_ms"]
    for d in lines[0]["detections"]:
        m = next(m for m in rig.markers[0].markers if m.marker_id == d["id"]
                 and math.isclose(m.pose.position.x, d["position"][0], abs_tol=1e-5))
        assert d["position"][2] == pytest.approx(m.pose.position.z, abs=1e-5)


def test_frame_log_that_cannot_be_written_stops_the_node(ros_context, repo_root, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(ValueError, match="frame_log"):
        MarkerDetectorNode(context=ros_context, parameter_overrides=[
            Parameter("cell_file", value=str(repo_root / "config/cell.yaml")),
            Parameter("hand_eye_file", value=str(repo_root / "config/hand_eye/sim_default.yaml")),
            Parameter("frame_log", value=str(blocker / "detections.jsonl"))])
