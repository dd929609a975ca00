"""camera_node sim backend against a running simulation: frames rendered from /sim/world_state."""
import cv2
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from cube_sorter_robot.robot_node import RobotNode
from cube_sorter_vision.camera_node import CameraNode
from cube_sorter_vision.ros_image import msg_to_image


def test_sim_frames_show_the_scene_and_carry_sim_time(ros_context, executor, spin_until, repo_root, tmp_path):
    scene = str(repo_root / "config/scenes/small.yaml")
    truth_log = tmp_path / "camera_truth.jsonl"
    robot = RobotNode(context=ros_context, parameter_overrides=[
        Parameter("scene_file", value=scene), Parameter("real_time_factor", value=1.0)])
    cam = CameraNode(context=ros_context, parameter_overrides=[
        Parameter("backend", value="sim"), Parameter("scene_file", value=scene),
        Parameter("camera_info_file", value=str(repo_root / "config/camera_info/sim_default.yaml")),
        Parameter("rate_hz", value=0.0), Parameter("reliable", value=True),
        Parameter("truth_log", value=str(truth_log))])
    probe = rclpy.create_node("probe", context=ros_context)
    for n in (robot, cam, probe):
        executor.add_node(n)
    images = []
    # a 7 MB frame: RELIABLE, or it may be lost on a loaded machine (see camera_node's 'reliable')
    probe.create_subscription(Image, "camera/image_raw", images.append,
                              QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE))
    client = probe.create_client(Trigger, "camera/trigger")
    assert spin_until(executor, lambda: cam.source.world is not None and client.service_is_ready())
    fut = client.call_async(Trigger.Request())
    assert spin_until(executor, lambda: fut.done() and images, 20.0)
    assert fut.result().success
    img = images[-1]
    assert (img.width, img.height) == (1920, 1200)
    t_img = img.header.stamp.sec + img.header.stamp.nanosec * 1e-9
    assert t_img > 0.0  # sim time of the rendered state, not wall-clock time
    assert t_img < 1e6
    gray = cv2.cvtColor(msg_to_image(img), cv2.COLOR_BGR2GRAY)
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    _, ids, _ = det.detectMarkers(gray)
    from cube_sorter_robot.scene import load_scene

    s = load_scene(scene)
    seen = set(ids.ravel().tolist())
    assert {b.marker_id for b in s.boxes} <= seen
    assert seen & {c.marker_id for c in s.cubes}
    # the truth log has the frame: its stamp, the arm's joints and every cube where the simulator has it
    from cube_sorter_robot.files import read_json_lines

    (line,) = read_json_lines(truth_log)
    assert line["stamp"] == pytest.approx(t_img, abs=1e-9)
    assert len(line["joints"]) == 6
    assert sorted(c["name"] for c in line["cubes"]) == sorted(c.name for c in s.cubes)
    for c in line["cubes"]:
        spec = next(k for k in s.cubes if k.name == c["name"])
        assert c["marker_id"] == spec.marker_id
        assert c["position"] == pytest.approx(list(s.cube_center(spec)), abs=0.002)   # settled where placed


def test_truth_log_is_for_the_sim_backend_only(ros_context, repo_root, tmp_path):
    import numpy as np

    (tmp_path / "shots").mkdir()
    cv2.imwrite(str(tmp_path / "shots" / "a.png"), np.zeros((12, 16), np.uint8))
    with pytest.raises(ValueError, match="truth_log is for the sim backend"):
        CameraNode(context=ros_context, parameter_overrides=[
            Parameter("backend", value="files"), Parameter("files", value=str(tmp_path / "shots")),
            Parameter("camera_info_file", value=str(repo_root / "config/camera_info/sim_default.yaml")),
            Parameter("truth_log", value=str(tmp_path / "t.jsonl"))])


def test_sim_backend_refuses_mismatched_camera_info(ros_context, repo_root, tmp_path):
    from cube_sorter_vision.camera_info import pinhole_intrinsics, save_camera_info

    info = save_camera_info(pinhole_intrinsics(640, 480, 45.0), tmp_path / "c.yaml")
    with pytest.raises(ValueError, match="1920x1200"):
        CameraNode(context=ros_context, parameter_overrides=[
            Parameter("backend", value="sim"), Parameter("camera_info_file", value=str(info)),
            Parameter("scene_file", value=str(repo_root / "config/scenes/small.yaml"))])
