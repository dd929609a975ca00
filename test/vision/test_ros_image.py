"""ros_image.msg_to_intrinsics refuses a camera_info no camera has (a fuzzed one had crashed the detector)."""
import math

import pytest
from sensor_msgs.msg import CameraInfo

from cube_sorter_vision.ros_image import msg_to_intrinsics


def _info(**change):
    msg = CameraInfo(width=1920, height=1200, distortion_model="plumb_bob")
    msg.k = [1000.0, 0.0, 960.0, 0.0, 1000.0, 600.0, 0.0, 0.0, 1.0]
    msg.d = [0.0] * 5
    for name, value in change.items():
        setattr(msg, name, value)
    return msg


def test_a_good_camera_info_is_taken():
    assert msg_to_intrinsics(_info()).width == 1920


@pytest.mark.parametrize("change, why", [
    ({"d": [math.nan] * 5}, "distortion coefficients"),
    ({"d": [0.0] * 3}, "3 distortion coefficients"),
    ({"k": [1000.0, 0.0, 1e308, 0.0, 1000.0, 600.0, 0.0, 0.0, 1.0]}, "principal point"),
    ({"k": [0.0] * 9}, "not calibrated"),
    ({"k": [1000.0, 0.0, 960.0, 0.0, 1e308, 600.0, 0.0, 0.0, 1.0]}, "not calibrated"),
    ({"k": [-1000.0, 0.0, 960.0, 0.0, 1000.0, 600.0, 0.0, 0.0, 1.0]}, "not calibrated"),
])
def test_a_camera_info_no_camera_has_is_refused(change, why):
    with pytest.raises(ValueError, match=why):
        msg_to_intrinsics(_info(**change))
