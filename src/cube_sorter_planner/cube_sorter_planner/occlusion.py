"""What the arm hides from the cage camera (issue 13, item 1), without ROS (no rclpy).

The arm's links, the gripper and a carried cube are boxes fixed to the arm's DH frames
(``ARM_PARTS``, each enclosing the A465's link shapes with ``PART_MARGIN_M`` to spare); at joint
positions q the robot's own kinematics (``CrsKinematics.fk_all``) places them, and the cell's
camera model (its camera_info and hand-eye files: intrinsics and T_base_camera, never the
simulator's truth) projects their corners. A box projects to the convex hull of its corners, so
the union of those hulls covers every pixel the arm can cover. What must stay in view
(``Watched``) projects the same way: a cube and the column under it as a prism from its support
to its top face. A watched item is *hidden* when its hull, grown by ``margin_px``, meets the
arm's.

Lengths in metres, base_link; pixels in the camera's image.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from cube_sorter_robot.kinematics import CrsKinematics

#: Every part below is grown by this on each side [m] (the links' shapes, rounded up).
PART_MARGIN_M = 0.01
#: A watched cube's hull is grown by this many pixels before the test (about 0.8 mm per pixel
#: at the table for the cage camera: the marker's white border and the hand-eye error).
OCCLUSION_MARGIN_PX = 12
#: A corner nearer to the camera than this [m] (or behind it): the part covers the whole image.
NEAR_M = 0.05

#: The arm as boxes: (name, frame, centre and half sizes in that frame [m]). Frame k = 1..6:
#: link k's body frame (DH frame k - 1 of ``fk_all`` turned about its z by joint k's angle);
#: 0: base_link (the fixed base); 7: the flange (DH frame 6). They enclose the A465's shapes (the waist column and
#: shoulder housing, the upper arm and elbow housing, the forearm, the wrist, the flange plate)
#: and the gripper with its fingers at any opening (the palm 130 x 50 x 60 mm, the fingers
#: 72.5 mm long below it, never wider apart than the palm).
ARM_PARTS = (
    ("base", 0, (0.0, 0.0, 0.085), (0.10, 0.10, 0.085)),
    ("waist", 1, (0.0, 0.0, 0.2125), (0.08, 0.08, 0.0425)),
    ("shoulder", 1, (0.0, 0.0, 0.3052), (0.075, 0.085, 0.075)),
    ("upper arm", 2, (0.1524, 0.0, 0.0), (0.1524, 0.05, 0.045)),
    ("elbow", 2, (0.3048, 0.0, 0.0), (0.06, 0.06, 0.065)),
    ("elbow root", 3, (0.0, 0.016, 0.0), (0.058, 0.074, 0.06)),
    ("forearm", 4, (0.0, 0.0, 0.1851), (0.042, 0.042, 0.1371)),
    ("wrist", 5, (0.0, 0.0, 0.0), (0.04, 0.04, 0.045)),
    ("flange", 6, (0.0, 0.0, 0.0531), (0.032, 0.032, 0.0231)),
    ("gripper", 7, (0.0, 0.0, 0.06625), (0.065, 0.025, 0.06625)),
)
#: The TCP in the flange frame [m] along flange z (where a carried cube's centre is).
TCP_IN_FLANGE_M = 0.12

_SIGNS = np.array([(sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


@dataclass(frozen=True)
class CameraModel:
    """The cage camera as the cell knows it: ``K`` (3, 3), distortion ``D`` (OpenCV order),
    the image size [px], and ``T_base_camera`` (4, 4), camera_optical_frame in base_link."""

    K: np.ndarray
    D: np.ndarray
    width: int
    height: int
    T_base_camera: np.ndarray

    @classmethod
    def of_files(cls, camera_info_file: str, hand_eye_file: str) -> "CameraModel":
        """From a cell's camera_info and hand-eye YAML files (CameraInfoError, HandEyeError)."""
        from cube_sorter_vision.camera_info import load_camera_info
        from cube_sorter_vision.hand_eye import load_hand_eye

        info = load_camera_info(camera_info_file)
        return cls(np.asarray(info.K, float), np.asarray(info.D, float), int(info.width), int(info.height),
                   np.asarray(load_hand_eye(hand_eye_file), float))

    @cached_property
    def _T_camera_base(self) -> np.ndarray:
        return np.linalg.inv(self.T_base_camera)

    def pixels(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) of base_link points (N, 3) and their depths (N,) [m] along the optical
        axis (a pixel is meaningless where the depth is below NEAR_M)."""
        T = self._T_camera_base
        pc = np.asarray(points_m, float).reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
        depth = pc[:, 2].copy()
        pc[:, 2] = np.maximum(pc[:, 2], NEAR_M)
        px, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.D)
        return px.reshape(-1, 2), depth

    def project(self, points_m: np.ndarray) -> np.ndarray | None:
        """Pixels (N, 2) of base_link points (N, 3); None when one is behind or at the camera."""
        px, depth = self.pixels(points_m)
        return None if np.any(depth < NEAR_M) else px


@dataclass(frozen=True)
class Watched:
    """Something the next plan needs to see: a prism of square section ``size_m`` turned by
    ``yaw_rad``, from ``bottom_z_m`` to ``top_z_m`` at ``xy_m``; ``label`` names it."""

    xy_m: tuple[float, float]
    yaw_rad: float
    size_m: float
    bottom_z_m: float
    top_z_m: float
    label: str

    def corners(self) -> np.ndarray:
        h = 0.5 * self.size_m
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        out = []
        for dx, dy in ((-h, -h), (h, -h), (h, h), (-h, h)):
            x, y = self.xy_m[0] + c * dx - s * dy, self.xy_m[1] + s * dx + c * dy
            out += [(x, y, self.bottom_z_m), (x, y, self.top_z_m)]
        return np.array(out, dtype=float)


def _rot_z(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    T = np.eye(4)
    T[:2, :2] = ((c, -s), (s, c))
    return T


def arm_boxes(kinematics: CrsKinematics, q_rad, carried_cube_m: float | None = None) -> list[tuple[str, np.ndarray]]:
    """The arm's parts at joint positions ``q_rad`` (6,) as (name, corners (8, 3) in base_link);
    with ``carried_cube_m`` also a cube of that edge held at the TCP."""
    q = np.asarray(q_rad, dtype=float)
    frames = kinematics.fk_all(q)
    theta = q + np.asarray(kinematics.dh.offset_rad, dtype=float)
    out = []
    for name, index, centre, half in ARM_PARTS:
        if index == 0:
            T = np.eye(4)
        elif index == 7:                               # the gripper: fixed to the flange
            T = frames[6]
        else:                                          # link k's body frame
            T = frames[index - 1] @ _rot_z(theta[index - 1])
        grown = np.asarray(half, float) + PART_MARGIN_M
        local = _SIGNS * grown + np.asarray(centre, float)
        out.append((name, local @ T[:3, :3].T + T[:3, 3]))
    if carried_cube_m is not None:
        h = 0.5 * carried_cube_m + PART_MARGIN_M
        local = _SIGNS * h + np.array([0.0, 0.0, TCP_IN_FLANGE_M])
        out.append(("carried cube", local @ frames[6][:3, :3].T + frames[6][:3, 3]))
    return out


@dataclass(frozen=True)
class Hidden:
    """A watched item the arm covers (``what``: its label) and the part that covers it."""

    what: str
    part: str


@dataclass(frozen=True)
class Outlines:
    """Watched items as the camera sees them, projected once for many arm poses: their labels,
    convex hulls [px] and pixel bounds (lo, hi: (N, 2)). Items not in front of the camera are left
    out (they cannot be seen anyway)."""

    labels: tuple[str, ...]
    hulls: tuple[np.ndarray, ...]
    lo: np.ndarray
    hi: np.ndarray


def outlines(camera: CameraModel, watched) -> Outlines:
    """The ``watched`` items (Watched) projected into ``camera``'s image."""
    watched = list(watched)
    if not watched:
        return Outlines((), (), np.zeros((0, 2)), np.zeros((0, 2)))
    px, depth = camera.pixels(np.concatenate([w.corners() for w in watched]))
    px, depth = px.reshape(len(watched), 8, 2), depth.reshape(len(watched), 8)
    keep = [k for k in range(len(watched)) if np.all(depth[k] >= NEAR_M)]
    return Outlines(tuple(watched[k].label for k in keep),
                    tuple(cv2.convexHull(px[k].astype(np.float32)).reshape(-1, 2) for k in keep),
                    px[keep].min(axis=1) if keep else np.zeros((0, 2)), px[keep].max(axis=1) if keep else np.zeros((0, 2)))


def hidden(camera: CameraModel, kinematics: CrsKinematics, q_rad, watched, carried_cube_m: float | None = None,
           margin_px: float = OCCLUSION_MARGIN_PX) -> list[Hidden]:
    """The ``watched`` items (Watched, or their ``outlines``) the arm at ``q_rad`` hides in the
    camera's image (empty: none), each with the first part of ``ARM_PARTS`` that covers it."""
    seen = watched if isinstance(watched, Outlines) else outlines(camera, watched)
    if not seen.labels:
        return []
    parts = arm_boxes(kinematics, q_rad, carried_cube_m)
    px, depth = camera.pixels(np.concatenate([c for _, c in parts]))
    if np.any(depth < NEAR_M):                         # a part at or behind the camera: it may cover anything
        name = parts[int(np.argmax(depth < NEAR_M)) // 8][0]
        return [Hidden(label, name) for label in seen.labels]
    px = px.reshape(len(parts), 8, 2)
    lo, hi = px.min(axis=1), px.max(axis=1)
    # pixel bounds first: most items are far from most parts
    near = np.all((seen.lo[:, None, :] - margin_px < hi[None]) & (lo[None] < seen.hi[:, None, :] + margin_px), axis=2)
    part_hulls: dict[int, np.ndarray] = {}
    out = []
    for n in np.flatnonzero(near.any(axis=1)):
        for p in np.flatnonzero(near[n]):
            if p not in part_hulls:
                part_hulls[p] = cv2.convexHull(px[p].astype(np.float32)).reshape(-1, 2)
            if _convex_within(seen.hulls[n], part_hulls[p], margin_px):
                out.append(Hidden(seen.labels[n], parts[p][0]))
                break
    return out


def _convex_within(a: np.ndarray, b: np.ndarray, gap_px: float) -> bool:
    """Whether convex polygons ``a`` and ``b`` (N, 2) come closer than ``gap_px``: no normal of
    their edges separates them by at least that (the separating-axis test of convex polygons;
    where a corner faces a corner the true gap can be a little wider: it errs towards hidden)."""
    axes = np.concatenate([_edge_normals(a), _edge_normals(b)])
    pa, pb = a @ axes.T, b @ axes.T
    return not np.any((pa.min(axis=0) - pb.max(axis=0) >= gap_px) | (pb.min(axis=0) - pa.max(axis=0) >= gap_px))


def _edge_normals(poly: np.ndarray) -> np.ndarray:
    """Unit normals (K, 2) of a polygon's edges (degenerate edges left out)."""
    edges = np.concatenate([poly[1:], poly[:1]]) - poly
    normals = np.column_stack([-edges[:, 1], edges[:, 0]])
    lengths = np.sqrt((normals * normals).sum(axis=1))
    keep = lengths > 1e-9
    return normals[keep] / lengths[keep, None]
