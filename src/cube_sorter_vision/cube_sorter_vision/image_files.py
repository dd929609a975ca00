"""Images written to disk atomically: a reader never sees half a file. No ROS."""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from cube_sorter_robot.files import write_bytes_atomic


class ImageWriteError(OSError):
    """An image that could not be encoded or written; the message names the file and why."""


def write_image_atomic(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Encode ``image`` in the format of the file name's extension (``cv2.imencode``: .png,
    .jpg, ...) and write it atomically (``write_bytes_atomic``; missing folders are made).

    Raises:
        ImageWriteError: OpenCV cannot encode the image so (an unknown extension, say), or the
            file cannot be written.
    """
    target = Path(path)
    try:
        ok, data = cv2.imencode(target.suffix, image)
        why = "cv2.imencode failed"
    except cv2.error as exc:
        ok, why = False, f"OpenCV: {exc.err}"
    if not ok:
        raise ImageWriteError(f"could not write {target}: an image of shape {np.shape(image)} cannot be "
                              f"encoded as '{target.suffix}' ({why}; use a .png file name)")
    try:
        return write_bytes_atomic(target, data.tobytes())
    except OSError as exc:
        raise ImageWriteError(f"could not write {target}: {exc.strerror or exc}") from None
