"""Where to take a photo: where the arm stands, or after a short turn of joint 1, when from there
the arm hides nothing the next plan needs; the seed's photo pose otherwise (no rclpy).

Issue 13, item 1. What the next plan needs to see (``watched``): every cube of the last photo
that is not in a box, with the column under it (a cube picked since: the column only); every cube
placed or parked since, where it was put; and the cubes in each box that will take more cubes
(``use_slots``: the planner finds a box's free slots from the cubes it sees there). A box takes
more cubes when a cube still to sort has an id assigned to it, and every box does when a cube
of an unknown id may come to light (a stacked cube was picked: the one under it is seen next).
The box markers are not watched: the planner fixes the boxes at the first photo (always taken at
the photo pose) and the coordinator keeps a box a photo misses where it was last seen.

The candidates (``choose``): the arm where it stands, then joint 1 turned by ``TURN_STEP_RAD``,
twice that, ... up to ``MAX_TURN_RAD`` either way (the smaller turn first), each one taken only
when ``occlusion.hidden`` finds nothing covered there and the turn is collision-free
(``MotionPlanner.plan_joint_move``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cube_sorter_robot.motion import Unreachable

from .occlusion import CameraModel, Hidden, Watched, hidden, outlines
from .workspace import BoxPlace, CellGeometry, SeenCube

#: Joint 1 turns tried [rad]: multiples of the step, up to the largest (beyond it the seed's photo
#: pose is about as near).
TURN_STEP_RAD = math.radians(10.0)
MAX_TURN_RAD = math.radians(60.0)
#: A cube's centre within the box's inner half size plus this [m] (walls, a cube leaning) is in it.
IN_BOX_MARGIN_M = 0.01
#: Two centres closer than this [m] (xy, and in z) are the same cube.
SAME_PLACE_M = 0.02
#: The turn's poses checked for a frame taken while it runs, this far apart [s].
CLEAR_STEP_S = 0.02


@dataclass(frozen=True)
class Put:
    """A cube placed or parked since the last photo: its centre where it was put, where it was
    picked from, and the box it went into (-1: parked on the table)."""

    center_m: tuple[float, float, float]
    picked_from_m: tuple[float, float, float]
    box_id: int = -1


@dataclass(frozen=True)
class PhotoChoice:
    """``q_rad``: where the photo is taken; ``turn_rad``: joint 1's turn to get there (0: in place);
    ``segment``: the move there (None: in place); ``hidden_here``: what the arm hid where it stood;
    ``clear_from_s``: the time into the turn [s] from which the arm hides nothing to its end (a
    frame may be taken from then on, while it still turns; the turn's duration: only at its end)."""

    q_rad: np.ndarray
    turn_rad: float
    segment: object
    hidden_here: tuple[Hidden, ...]
    clear_from_s: float = 0.0

    @property
    def where(self) -> str:
        return "in place" if self.segment is None else f"joint 1 turned {math.degrees(self.turn_rad):+.0f} deg"


def clear_from(camera: CameraModel, kinematics, q_start, segment, seen, step_s: float = CLEAR_STEP_S) -> float:
    """The earliest time [s from the start of ``segment``, a move from ``q_start``] from which the
    arm, following the move's points (joint positions between them interpolated linearly, every
    ``step_s``), hides none of ``seen`` (Watched items or their outlines) up to its end; the
    move's duration when some pose just before the end hides one."""
    t = np.array([0.0] + [p.time_s for p in segment.points])
    q = np.vstack([np.asarray(q_start, dtype=float)] + [np.asarray(p.positions_rad, dtype=float)
                                                         for p in segment.points])
    earliest = float(t[-1])
    for ts in np.arange(t[-1] - step_s, -1e-9, -step_s):          # from the end backwards
        qs = np.array([np.interp(ts, t, q[:, j]) for j in range(q.shape[1])])
        if hidden(camera, kinematics, qs, seen):
            break
        earliest = float(ts)
    return max(0.0, earliest)


def in_box(geometry: CellGeometry, box: BoxPlace, xyz_m) -> bool:
    """Whether a cube centre lies inside ``box`` (its inner square, IN_BOX_MARGIN_M wider)."""
    dx, dy = xyz_m[0] - box.x_m, xyz_m[1] - box.y_m
    c, s = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
    u, v = c * dx + s * dy, -s * dx + c * dy
    hx, hy = (0.5 * geometry.box_inner_size_m[0] + IN_BOX_MARGIN_M, 0.5 * geometry.box_inner_size_m[1] + IN_BOX_MARGIN_M)
    return abs(u) <= hx and abs(v) <= hy


def _near(a, b) -> bool:
    return math.hypot(a[0] - b[0], a[1] - b[1]) < SAME_PLACE_M and abs(a[2] - b[2]) < SAME_PLACE_M


def watched(geometry: CellGeometry, seen: list[SeenCube], boxes: list[BoxPlace], assignment: dict,
            pending_ids: set, put: list[Put]) -> list[Watched]:
    """What the next plan needs to see (module docstring). ``seen``: the cubes of the last photo;
    ``boxes``: where the boxes are; ``assignment``: cube id -> box id; ``pending_ids``: the ids of
    the cubes still to sort; ``put``: the cubes placed or parked since the photo."""
    size = geometry.cube_size_m
    half = 0.5 * size
    uncovered = any(p.picked_from_m[2] > size for p in put)   # a cube under a picked one comes to light
    if uncovered or any(i not in assignment for i in pending_ids):
        needed = {b.marker_id for b in boxes}
    else:
        needed = {assignment[i] for i in pending_ids}
    out = []
    for cube in seen:
        x, y, z = cube.center_m
        box = next((b for b in boxes if in_box(geometry, b, cube.center_m)), None)
        if box is not None and box.marker_id not in needed:
            continue
        floor = 0.0 if box is None else z - half - max(int(cube.layer), 0) * size
        top = z + half
        if any(_near(p.picked_from_m, cube.center_m) for p in put):
            top = z - half                                      # picked since: the column under it
            if top - floor < 0.5 * size:
                continue
        width = size * math.sqrt(2.0) if cube.tilted else size   # a tilted cube: any yaw, a bit higher
        label = f"cube at ({x:.3f}, {y:.3f}, {z:.3f})" + (f" in box {box.marker_id}" if box is not None else "")
        out.append(Watched((x, y), cube.yaw_rad, width, floor, top + (half if cube.tilted else 0.0), label))
    for p in put:
        if p.box_id >= 0 and p.box_id not in needed:
            continue
        x, y, z = p.center_m
        where = f"in box {p.box_id}" if p.box_id >= 0 else "parked"
        out.append(Watched((x, y), 0.0, size * math.sqrt(2.0), z - half, z + half,
                           f"cube put at ({x:.3f}, {y:.3f}, {z:.3f}) {where}"))
    return out


def turns(step_rad: float | None = None, max_rad: float | None = None) -> list[float]:
    """0, then +-step, +-2 step, ... up to ``max_rad`` [rad] (default TURN_STEP_RAD, MAX_TURN_RAD):
    the joint 1 turns to try, in order."""
    step_rad = TURN_STEP_RAD if step_rad is None else step_rad
    max_rad = MAX_TURN_RAD if max_rad is None else max_rad
    out = [0.0]
    k = 1
    while k * step_rad <= max_rad + 1e-9:
        out += [k * step_rad, -k * step_rad]
        k += 1
    return out


def choose(motion, kinematics, camera: CameraModel, q_now, items: list[Watched],
           candidates: list[float] | None = None) -> PhotoChoice | None:
    """The first of ``candidates`` (joint 1 turns [rad], default ``turns()``) from which the arm
    hides none of ``items`` and whose turn is collision-free; None when there is none (the
    caller takes the seed's photo pose)."""
    q0 = np.asarray(q_now, dtype=float)
    seen = outlines(camera, items)                      # projected once for every candidate
    here = tuple(hidden(camera, kinematics, q0, seen))
    lo, hi = motion.limits.q_min_rad[0], motion.limits.q_max_rad[0]
    for turn in (turns() if candidates is None else candidates):
        q = q0.copy()
        q[0] += turn
        if not lo <= q[0] <= hi:
            continue
        if turn == 0.0:
            if not here:
                return PhotoChoice(q, 0.0, None, here)
            continue
        if hidden(camera, kinematics, q, seen):
            continue
        try:
            segment = motion.plan_joint_move(q0, q, "photo")
        except (Unreachable, ValueError):
            continue
        return PhotoChoice(q, turn, segment, here, clear_from(camera, kinematics, q0, segment, seen))
    return None
