"""ArUco marker textures for the simulated cubes and box tabs, drawn with cv2.aruco. No ROS.

A face image is square, grayscale (uint8, 0 black, 255 white): the marker (its black
border and bits, ``marker_size`` wide, the length OpenCV's pose estimation expects) centred
on a white square that stands for the whole face (``face_size`` wide). The pixel sizes are
chosen so that the marker covers exactly ``marker_size / face_size`` of the image side
whenever whole pixels allow it (otherwise within half a pixel per side, see
:func:`marker_face_image`), and the marker cells are whole pixels.

Orientation: row 0 of the image is the marker's +y side ("up"), column 0 its -x side, the
way ``cv2.aruco.generateImageMarker`` draws it. A texture mapped so that image right is the
face's local +x and image up its local +y makes OpenCV's marker frame (x right, y up, z out
of the face) equal to the face frame; cube_sorter_robot.scene defines the face frames
(``cube_top_marker_pose``, ``box_marker_pose``).
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from cube_sorter_robot.scene import Scene, aruco_dictionary_size

DEFAULT_MIN_FACE_PX: int = 256
"""Smallest side in pixels of a face image unless asked otherwise."""

_MAX_EXTRA_CELL_PX: int = 64


@lru_cache(maxsize=None)
def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """The cv2.aruco predefined dictionary called ``name`` (e.g. ``DICT_4X4_50``).

    Raises:
        SceneError (a ValueError): ``name`` is not a predefined dictionary.
    """
    aruco_dictionary_size(name)  # raises SceneError with the list of valid names
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def _check_marker_id(dictionary_name: str, marker_id: int) -> None:
    size = aruco_dictionary_size(dictionary_name)
    if isinstance(marker_id, bool) or not isinstance(marker_id, (int, np.integer)) \
            or not 0 <= marker_id < size:
        raise ValueError(f"marker id {marker_id!r} is not in {dictionary_name} (0..{size - 1})")


def marker_image(dictionary_name: str, marker_id: int, side_px: int) -> np.ndarray:
    """The bare marker (black border and bits, no white margin), ``side_px`` square, uint8.

    Raises:
        ValueError: unknown dictionary, id outside it, or ``side_px`` smaller than the
        marker's cell count (bits + 2).
    """
    dictionary = aruco_dictionary(dictionary_name)
    _check_marker_id(dictionary_name, marker_id)
    cells = dictionary.markerSize + 2
    if isinstance(side_px, bool) or not isinstance(side_px, (int, np.integer)) \
            or side_px < cells:
        raise ValueError(f"side_px must be a whole number >= {cells} for {dictionary_name}, "
                         f"got {side_px!r}")
    return cv2.aruco.generateImageMarker(dictionary, int(marker_id), int(side_px))


def face_layout(dictionary_name: str, face_size_m: float, marker_size_m: float,
                min_face_px: int = DEFAULT_MIN_FACE_PX) -> tuple[int, int]:
    """Pixel sizes ``(marker_px, border_px)`` of a face image: the face image is
    ``marker_px + 2 * border_px`` wide, at least ``min_face_px``.

    ``marker_px`` is a whole number of pixels per cell; among the smallest few such sizes
    the one whose white border best matches the ratio of the sizes in metres is taken
    (exact when some size allows it).

    Raises:
        ValueError: sizes not positive, or the marker not smaller than the face.
    """
    if not (face_size_m > 0.0 and 0.0 < marker_size_m < face_size_m):
        raise ValueError(f"need 0 < marker_size_m ({marker_size_m}) < face_size_m "
                         f"({face_size_m})")
    if isinstance(min_face_px, bool) or not isinstance(min_face_px, (int, np.integer)) \
            or min_face_px < 1:
        raise ValueError(f"min_face_px must be a positive whole number, got {min_face_px!r}")
    cells = aruco_dictionary(dictionary_name).markerSize + 2
    ratio = marker_size_m / face_size_m
    first = max(1, math.ceil(min_face_px * ratio / cells))
    best: tuple[float, int, int] | None = None
    for cell_px in range(first, first + _MAX_EXTRA_CELL_PX):
        marker_px = cell_px * cells
        border_exact = marker_px * (1.0 / ratio - 1.0) / 2.0
        border_px = max(1, round(border_exact))
        if marker_px + 2 * border_px < min_face_px:
            continue
        error = abs(marker_px / (marker_px + 2 * border_px) - ratio)
        if best is None or error < best[0] - 1e-12:
            best = (error, marker_px, border_px)
        if error < 1e-9:
            break
    if best is None:
        raise ValueError(f"no face layout of at least {min_face_px} px found for a marker of "
                         f"{marker_size_m} m on a face of {face_size_m} m")
    return best[1], best[2]


def marker_face_image(dictionary_name: str, marker_id: int, face_size_m: float,
                      marker_size_m: float, min_face_px: int = DEFAULT_MIN_FACE_PX
                      ) -> np.ndarray:
    """One face: marker ``marker_id`` of ``dictionary_name`` centred on a white square.

    Args:
        dictionary_name: a cv2.aruco predefined dictionary, e.g. ``DICT_4X4_50``.
        marker_id: the marker to draw.
        face_size_m: side of the face the image covers, metres.
        marker_size_m: side of the marker's black square on that face, metres.
        min_face_px: smallest side of the image in pixels.

    Returns:
        uint8 array, shape (n, n), n >= ``min_face_px``; the marker spans
        ``marker_size_m / face_size_m`` of the side (see :func:`face_layout`).
    """
    marker_px, border_px = face_layout(dictionary_name, face_size_m, marker_size_m,
                                       min_face_px)
    marker = marker_image(dictionary_name, marker_id, marker_px)
    return cv2.copyMakeBorder(marker, border_px, border_px, border_px, border_px,
                              cv2.BORDER_CONSTANT, value=255)


def cube_face_image(scene: Scene, marker_id: int, min_face_px: int = DEFAULT_MIN_FACE_PX
                    ) -> np.ndarray:
    """Texture of one cube face (all six faces carry it): ``scene.cube_marker_size_m`` of
    marker on a ``scene.cube_size_m`` face, uint8 grayscale square."""
    return marker_face_image(scene.dictionary, marker_id, scene.cube_size_m,
                             scene.cube_marker_size_m, min_face_px)


def box_marker_image(scene: Scene, marker_id: int, min_face_px: int = DEFAULT_MIN_FACE_PX
                     ) -> np.ndarray:
    """Texture of the top of a box's marker tab: ``scene.box_marker_size_m`` of marker on the
    ``scene.box_tab_size_m`` square tab, uint8 grayscale square."""
    return marker_face_image(scene.dictionary, marker_id, scene.box_tab_size_m,
                             scene.box_marker_size_m, min_face_px)
