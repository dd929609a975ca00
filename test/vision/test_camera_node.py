"""camera_node with the files backend, in-process: frames, camera_info, trigger, bad input."""
import numpy as np
import pytest
import yaml
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger

from cube_sorter_vision.camera_info import (CameraInfoError, load_camera_info, pinhole_intrinsics,
                                            save_camera_info)
from cube_sorter_vision.camera_node import CameraNode
from cube_sorter_vision.ros_image import msg_to_image


@pytest.fixture
def shots(tmp_path):
    import cv2

    folder = tmp_path / "shots"
    folder.mkdir()
    for i in range(3):
        img = np.full((48, 64, 3), 40 * i, np.uint8)
        img[10:20, 5:15] = (0, 0, 255)
        cv2.imwrite(str(folder / f"f{i}.png"), img)
    info = save_camera_info(pinhole_intrinsics(64, 48, 60.0, "test_cam"), tmp_path / "cam.yaml")
    return folder, info


def _node(ros_context, folder, info, **extra):
    params = [Parameter("backend", value="files"), Parameter("files", value=str(folder)),
              Parameter("camera_info_file", value=str(info)), Parameter("rate_hz", value=0.0)]
    params += [Parameter(k, value=v) for k, v in extra.items()]
    return CameraNode(context=ros_context, parameter_overrides=params)


def test_trigger_publishes_image_and_matching_camera_info(ros_context, executor, spin_until, shots):
    folder, info = shots
    node = _node(ros_context, folder, info)
    probe = __import__("rclpy").create_node("probe", context=ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    images, infos = [], []
    probe.create_subscription(Image, "camera/image_raw", images.append, qos_profile_sensor_data)
    probe.create_subscription(CameraInfo, "camera/camera_info", infos.append, qos_profile_sensor_data)
    client = probe.create_client(Trigger, "camera/trigger")
    assert spin_until(executor, lambda: client.service_is_ready() and node.image_pub.get_subscription_count() > 0)
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, lambda: future.done() and images and infos)
    assert future.result().success, future.result().message
    img, cam = images[0], infos[0]
    assert (img.width, img.height, img.encoding) == (64, 48, "bgr8")
    assert img.header.frame_id == "camera_optical_frame" == cam.header.frame_id
    assert img.header.stamp == cam.header.stamp
    pixels = msg_to_image(img)
    assert tuple(pixels[15, 10]) == (0, 0, 255)
    expected = load_camera_info(info)
    assert np.allclose(np.array(cam.k).reshape(3, 3), expected.K)
    assert cam.distortion_model == "plumb_bob" and len(cam.d) == 5


def test_rate_and_mono8(ros_context, executor, spin_until, shots):
    folder, info = shots
    node = _node(ros_context, folder, info, rate_hz=20.0, encoding="mono8")
    probe = __import__("rclpy").create_node("probe", context=ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    images = []
    probe.create_subscription(Image, "camera/image_raw", images.append, qos_profile_sensor_data)
    assert spin_until(executor, lambda: len(images) >= 4)
    assert all(m.encoding == "mono8" and m.step == 64 for m in images)
    # the folder has 3 frames with grey levels 0, 40, 80 and loops
    levels = [int(msg_to_image(m)[40, 60]) for m in images[:4]]
    assert len(set(levels)) >= 2


def test_frames_of_the_wrong_size_are_dropped(ros_context, shots, tmp_path):
    folder, _ = shots
    wrong = save_camera_info(pinhole_intrinsics(640, 480, 60.0), tmp_path / "wrong.yaml")
    node = _node(ros_context, folder, wrong)
    try:
        assert node._publish_frame() is False
        assert node.frames_published == 0
    finally:
        node.destroy_node()


def test_bad_configuration_is_refused(ros_context, shots, tmp_path):
    folder, info = shots
    with pytest.raises(CameraInfoError, match="does not exist"):
        _node(ros_context, folder, tmp_path / "missing.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text(yaml.safe_dump({"image_width": 64, "image_height": 48,
                                      "camera_matrix": {"rows": 3, "cols": 3, "data": [1, 2]},
                                      "distortion_coefficients": {"rows": 1, "cols": 5, "data": [0] * 5}}))
    with pytest.raises(CameraInfoError, match="camera_matrix.data"):
        _node(ros_context, folder, broken)
    with pytest.raises(ValueError, match="encoding"):
        _node(ros_context, folder, info, encoding="rgb16")
    with pytest.raises(Exception, match="no images"):
        _node(ros_context, tmp_path / "nothing_here", info)


def test_camera_info_round_trip(tmp_path):
    cam = pinhole_intrinsics(1920, 1200, 45.0, "cage")
    path = save_camera_info(cam, tmp_path / "sub" / "c.yaml", comment="test")
    back = load_camera_info(path)
    assert back.width == 1920 and back.height == 1200 and back.camera_name == "cage"
    assert np.allclose(back.K, cam.K) and np.allclose(back.D, 0)
    assert not list((tmp_path / "sub").glob("*.tmp"))


def test_frame_id_must_be_a_frame_name_at_start_and_at_run_time(ros_context, shots):
    from rclpy.parameter import Parameter

    folder, info = shots
    with pytest.raises(ValueError, match="frame_id='': it takes a non-empty frame name"):
        _node(ros_context, folder, info, frame_id="")
    node = _node(ros_context, folder, info)
    try:
        for bad in ("", "camera frame", "cam-1"):
            res = node.set_parameters([Parameter("frame_id", value=bad)])
            assert not res[0].successful and "frame_id" in res[0].reason
        assert node.get_parameter("frame_id").value == "camera_optical_frame"
        # a refused batch changes nothing, not even its good values
        res = node.set_parameters_atomically([Parameter("rate_hz", value=5.0), Parameter("frame_id", value="")])
        assert not res.successful and node._timer is None
        assert node.set_parameters([Parameter("frame_id", value="cage/camera_optical")])[0].successful
    finally:
        node.destroy_node()


def test_a_trigger_before_anything_subscribes_is_refused_not_lost(ros_context, executor, spin_until, shots):
    """Triggered before any subscription to camera/image_raw has matched (the coordinator's first
    photo right after camera_node started), the frame would go to nobody and the caller wait
    for it: the trigger fails with the reason, and the next one, once a subscriber is there,
    publishes."""
    folder, info = shots
    node = _node(ros_context, folder, info)
    probe = __import__("rclpy").create_node("probe", context=ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    client = probe.create_client(Trigger, "camera/trigger")
    assert spin_until(executor, client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, future.done)
    assert not future.result().success and "nothing subscribes" in future.result().message
    assert node.frames_published == 0
    images = []
    probe.create_subscription(Image, "camera/image_raw", images.append, qos_profile_sensor_data)
    assert spin_until(executor, lambda: node.image_pub.get_subscription_count() > 0)
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, lambda: future.done() and images)
    assert future.result().success and node.frames_published == 1
