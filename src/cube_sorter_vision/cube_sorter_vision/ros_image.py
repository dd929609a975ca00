"""numpy <-> sensor_msgs/Image, CameraIntrinsics <-> sensor_msgs/CameraInfo (no cv_bridge on PyPI),
geometry_msgs/Pose -> 4x4.

Messages only, no rclpy: usable from nodes and tests alike.
"""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import CameraInfo, Image

from cube_sorter_robot.transforms import make_T, matrix_from_quat_wxyz

from .camera_info import CameraIntrinsics

_CHANNELS = {"mono8": 1, "bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4}


class ImageEncodingError(ValueError):
    """An image message this package cannot read (unknown encoding, wrong size)."""


def image_to_msg(image: np.ndarray, encoding: str, header=None) -> Image:
    """Pack an 8-bit image (H x W for mono8, H x W x C otherwise) into a sensor_msgs/Image."""
    if encoding not in _CHANNELS:
        raise ImageEncodingError(f"encoding '{encoding}' is not one of {sorted(_CHANNELS)}")
    img = np.ascontiguousarray(image, dtype=np.uint8)
    channels = _CHANNELS[encoding]
    if (channels == 1 and img.ndim != 2) or (channels > 1 and (img.ndim != 3 or img.shape[2] != channels)):
        raise ImageEncodingError(f"an image of shape {img.shape} cannot be '{encoding}'")
    msg = Image()
    if header is not None:
        msg.header = header
    msg.height, msg.width = int(img.shape[0]), int(img.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(img.shape[1] * channels)
    msg.data = img.tobytes()
    return msg


def msg_to_image(msg: Image) -> np.ndarray:
    """Unpack a sensor_msgs/Image of an 8-bit encoding into a numpy array (a copy)."""
    if msg.encoding not in _CHANNELS:
        raise ImageEncodingError(f"image encoding '{msg.encoding}' is not supported "
                                 f"(use one of {sorted(_CHANNELS)})")
    channels = _CHANNELS[msg.encoding]
    row = msg.width * channels
    if msg.step < row or len(msg.data) < msg.step * msg.height:
        raise ImageEncodingError(f"image data of {len(msg.data)} bytes does not fit "
                                 f"{msg.width}x{msg.height} {msg.encoding} with step {msg.step}")
    try:    # the message's own buffer (rclpy gives an array.array): no copy before the one below
        buf = np.frombuffer(msg.data, dtype=np.uint8)
    except TypeError:   # a list of numbers
        buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    buf = buf[: msg.step * msg.height]
    arr = buf.reshape(msg.height, msg.step)[:, :row]
    if channels == 1:
        return arr.copy()
    return arr.reshape(msg.height, msg.width, channels).copy()


def to_gray(image: np.ndarray, encoding: str) -> np.ndarray:
    """Grey levels of an image of the given encoding."""
    import cv2

    if encoding == "mono8":
        return image
    codes = {"bgr8": cv2.COLOR_BGR2GRAY, "rgb8": cv2.COLOR_RGB2GRAY,
             "bgra8": cv2.COLOR_BGRA2GRAY, "rgba8": cv2.COLOR_RGBA2GRAY}
    return cv2.cvtColor(image, codes[encoding])


def intrinsics_to_msg(cam: CameraIntrinsics, header=None) -> CameraInfo:
    msg = CameraInfo()
    if header is not None:
        msg.header = header
    msg.width, msg.height = int(cam.width), int(cam.height)
    msg.distortion_model = cam.distortion_model
    msg.d = [float(v) for v in cam.D]
    msg.k = [float(v) for v in np.asarray(cam.K).ravel()]
    msg.r = [float(v) for v in np.asarray(cam.R).ravel()]
    msg.p = [float(v) for v in np.asarray(cam.projection).ravel()]
    return msg


#: no lens gives a focal length this long in pixels (a 1920 px wide image would see 0.1 deg)
MAX_FOCAL_PX = 1e6


def msg_to_intrinsics(msg: CameraInfo) -> CameraIntrinsics:
    """CameraInfo -> CameraIntrinsics; ValueError when it cannot describe a camera (all zeros, a
    focal length not in (0, MAX_FOCAL_PX), a principal point outside the image, distortion
    coefficients OpenCV cannot take or not finite)."""
    K = np.array(msg.k, dtype=float).reshape(3, 3)
    if msg.width <= 0 or msg.height <= 0 or not np.all(np.isfinite(K)) or \
            not (0 < K[0, 0] < MAX_FOCAL_PX and 0 < K[1, 1] < MAX_FOCAL_PX):
        raise ValueError(f"camera_info is not calibrated (size {msg.width}x{msg.height}, "
                         f"fx {K[0, 0]}, fy {K[1, 1]})")
    if not (0 <= K[0, 2] <= msg.width and 0 <= K[1, 2] <= msg.height):
        raise ValueError(f"camera_info: principal point ({K[0, 2]:.6g}, {K[1, 2]:.6g}) px is outside the "
                         f"{msg.width}x{msg.height} image")
    if len(msg.d) not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(msg.d)):
        raise ValueError(f"camera_info: {len(msg.d)} distortion coefficients, not 0, 4, 5, 8, 12 or 14 finite ones")
    return CameraIntrinsics(width=int(msg.width), height=int(msg.height), K=K,
                            D=np.array(msg.d, dtype=float), distortion_model=msg.distortion_model or "plumb_bob",
                            R=np.array(msg.r, dtype=float).reshape(3, 3), P=np.array(msg.p, dtype=float).reshape(3, 4))


def pose_to_matrix(pose) -> np.ndarray:
    """A geometry_msgs/Pose as a 4x4 transform (its quaternion normalised); ValueError when the
    quaternion is zero or not finite."""
    q, p = pose.orientation, pose.position
    return make_T(matrix_from_quat_wxyz(q.w, q.x, q.y, q.z), (p.x, p.y, p.z))
