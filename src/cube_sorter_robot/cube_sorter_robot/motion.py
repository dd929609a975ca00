"""Motion for one cube: pick it from above, carry it, put it into its box. No ROS.

The coordinator node turns a :class:`Pick` of the sorting planner into a :class:`PickRequest`,
calls :meth:`MotionPlanner.plan_pick_and_place` and sends the returned :class:`Segment` list
to the robot one by one (a ``"move"`` as a joint trajectory, a ``"gripper"`` as a gripper
command). Nothing here talks to the robot.

Frames and units
    Metres, radians, seconds, everything in ``base_link`` (z up, the table top at z = 0).
    ``tcp`` is the kinematics' tool centre point, between the finger pads, 0.12 m along the
    flange z axis; "pointing down" means TCP z = -base z. The fingers close along TCP x; the
    *finger yaw* is the angle of TCP x about base z (``kinematics.grasp_pose_down``). A
    parallel gripper grips the same two faces at yaw and yaw + pi, so both are tried. Joint
    vectors are shape (6,), [rad], in ctu_crs order (joint 1 = waist).

The motion of one pick-and-place (``plan_pick_and_place``), one segment each
    approach   joint-space move (time-optimal rest-to-rest) from wherever the arm is to the
               TCP above the cube at the carry height (below), tool as at the grasp;
    open       gripper to ``open_width_m``;
    descend    straight down to the grasp pose (TCP ``grasp_height_offset_m`` above the
               cube centre); the exact reverse of the joint path of ``lift``;
    close      gripper to ``cube_size - CLOSE_SQUEEZE_M`` (the pads stop on the faces and
               squeeze; the opening then reads about ``expected_grip_width_m``);
    lift       straight up until the cube centre is at the carry height;
    transfer   at the carry height to above the place: the cube centre moves on a
               horizontal path interpolated in cylindrical coordinates about the base axis
               (radius and azimuth linear), which keeps out of the arm's inner reach limit
               and turns joint 1 almost uniformly; the tool turns (slerp) from the grasp
               orientation to the place orientation on the way;
    lower      straight down until the cube's lowest corner is ``place_release_height_m``
               above its resting height (the request's place z minus half a cube, or the
               floor of the box it lands in if that is higher);
    open       gripper to ``open_width_m``: the cube drops that little;
    retreat    straight up to the carry height; the exact reverse of ``lower``.
The carry height is ``transfer_center_z_m`` (z of the carried cube's centre), raised to
``approach_clearance_m`` above the cube and above the place when that is higher.

Configuration choice (IK)
    Tool pointing straight down first, at finger yaw and yaw + pi. Every IK solution of the
    grasp pose (all branches, 2*pi shifts of joints 4 and 6) starts a candidate; its
    straight-line segments are followed waypoint by waypoint (every ``cartesian_step_m``,
    at each waypoint the IK solution nearest the previous one), so a candidate keeps its
    branch (waist, elbow, wrist) through the whole pick-and-place; a joint that would jump
    more than ``MAX_JOINT_STEP_RAD`` between waypoints (a branch flip, a joint limit) ends
    the candidate. The candidates that reach the release are timed, and checked for
    collisions fastest first: the first without one wins. The fastest is also the one
    nearest (in time) to the current configuration for the approach; ties go to the earlier
    candidate in a fixed order, so the output is deterministic.

    Tilts (seed V.B) are searched only where pointing down gives no continuous joint path
    (out of reach), in steps of ``TILT_STEP_RAD`` up to ``max_tilt_rad``, the least tilt
    first; a collision is no reason to tilt. At the grasp the tool tilts only about the
    finger axis (the pads stay vertical, flat on the cube's faces; this helps where the
    finger axis is tangential to the base axis); at the place about ``PLACE_TILT_AXES``
    horizontal axes (the cube drops the last millimetres into a box, a small tilt does no
    harm; the release is raised until the tilted fingers clear the floor as well). The
    segments whose tool is tilted say so in their ``note``. (Whether the place is within
    reach at all is decided with the cube held as by a grasp pointing down.)

Time parameterisation
    Joint-space moves use ``trajectory.rest_to_rest`` (time-optimal trapezoid). Cartesian
    segments use :func:`time_parameterize`: the arm moves THROUGH the waypoints without
    stopping. Every segment is validated with ``Trajectory.build(points, q_start,
    JointLimits.a465(), tolerance=0.0)``, the check robot_node applies; the planner itself
    works within the limits times ``speed_scale``.

Collision checks (:class:`Obstacles`; simple, conservative, documented)
    Along every move the trajectory is sampled (the TCP travels at most about
    ``COLLISION_STEP_M`` between samples) and at each sample these oriented boxes are tested
    (separating-axis test) against the obstacles:
    - the gripper: two fingers (``FINGER_*``: 14 mm thick, 22 mm wide, from the palm down to
      12.5 mm beyond the TCP, their inner faces at +-opening/2 along TCP x) and the palm
      (``PALM_*``), every one grown by ``GRIPPER_CLEARANCE_M``; the opening is
      ``GRIPPER_OPENING_MAX_M`` during the approach (the gripper state is not known then),
      ``open_width_m`` on the descent and the retreat, the cube size while carrying;
    - the carried cube (lift, transfer, lower), shrunk by ``CARRIED_CUBE_SHRINK_M`` so that
      the neighbours it touches at the start do not count;
    - the arm's forearm (elbow to wrist centre) and wrist (wrist centre to flange), boxes of
      half width ``ARM_LINKS`` around the segment between those frames;
    against: the other cubes (oriented boxes from their centres and yaws), the cube to pick
    (until it is grasped) and the released cube (on the retreat); the box the place lies
    in as its floor and four walls (it may be entered from above); every other box as a
    solid block of its outer footprint up to its wall height (its contents are unknown);
    the table (z >= ``table_z_m``). The elbow and the wrist centre must stay
    ``ARM_TABLE_CLEARANCE_M`` above the table. The approach must not dip more than
    ``APPROACH_SAG_M`` below the lower of its two ends. Not checked: the upper arm and the
    shoulder (they stay above 0.3 m) and the arm against itself. A cube of the obstacle
    list within half a cube of the request's cube centre is taken to be the cube to pick.

Errors
    ``ValueError`` for malformed input (a NaN, a negative size, a wrong shape), and its
    subclass :class:`Unreachable` when no motion exists; its message names the phase
    (``Unreachable.phase``) and why, e.g. ``"place at (0.710, 0.100, 0.020): no IK solution
    pointing down or tilted within 0.35 rad"``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from cube_sorter_robot.kinematics import CrsKinematics, grasp_pose_down
from cube_sorter_robot.mjcf import GRIPPER_OPENING_MAX_M, PAD_HALF_HEIGHT_M
from cube_sorter_robot.trajectory import JointLimits, Trajectory, TrajectoryPoint, rest_to_rest

__all__ = [
    "MotionConfig",
    "Segment",
    "Unreachable",
    "PickRequest",
    "BoxObstacle",
    "Obstacles",
    "MotionPlanner",
    "time_parameterize",
]

# ---------------------------------------------------------------------------- constants
#: Largest change of any joint [rad] between consecutive Cartesian waypoints; more means the
#: nearest IK solution lies on another branch (or past a joint limit): the candidate fails.
MAX_JOINT_STEP_RAD = 0.3
#: Tilt search step [rad] (seed V.B), from one step up to ``MotionConfig.max_tilt_rad``.
TILT_STEP_RAD = 0.05
#: Number of horizontal tilt axes tried at the place, evenly spaced in azimuth starting with
#: the tangential direction (tilting towards or away from the base axis first).
PLACE_TILT_AXES = 8
#: The gripper closes to ``cube_size - CLOSE_SQUEEZE_M`` [m], so it squeezes the cube.
CLOSE_SQUEEZE_M = 0.01
#: An opening within this [m] of ``expected_grip_width_m`` means a cube is held.
GRIP_WIDTH_TOLERANCE_M = 0.004
#: Gripper duration estimate: ``GRIPPER_SETTLE_S + |change of opening| / GRIPPER_SPEED_M_S``.
GRIPPER_SPEED_M_S = 0.25
GRIPPER_SETTLE_S = 0.08

#: The gripper's shape in the TCP frame (mirrors ``mjcf``'s gripper model). TCP z points out
#: of the fingertips; the fingertips end ``PAD_HALF_HEIGHT_M`` beyond the TCP.
FINGER_THICKNESS_M = 0.014      # pad (4 mm) and finger (10 mm), along TCP x
FINGER_WIDTH_M = 0.022          # along TCP y
FINGER_ROOT_Z_M = -0.06         # the palm's lower face, TCP z
FINGER_TIP_Z_M = PAD_HALF_HEIGHT_M
PALM_HALF_SIZE_M = (0.065, 0.025, 0.03)
PALM_CENTER_Z_M = -0.09         # the palm spans TCP z -0.12 (flange) .. -0.06

#: Obstacles are kept this far [m] from the gripper (fingers and palm grown by it).
GRIPPER_CLEARANCE_M = 0.003
#: The carried cube is checked this much [m] smaller per side (touching neighbours are fine).
CARRIED_CUBE_SHRINK_M = 0.001
#: The elbow and the wrist centre stay this far [m] above the table.
ARM_TABLE_CLEARANCE_M = 0.05
#: The arm's links checked against the obstacles, as boxes around the segment between two of
#: the frames of ``_fk_frames``, with this half width [m] (the MJCF's link radii plus a margin):
#: the forearm (elbow to wrist centre, radius 0.042 m) and the wrist (wrist centre to flange,
#: radius 0.04 m). They pass over cubes between the base and the place (a tower in front of a box).
ARM_LINKS = (("elbow", "wrist centre", 0.05, "forearm"), ("wrist centre", "flange", 0.045, "wrist"))
#: A joint-space approach may dip this far [m] below the lower of its start and end TCP z.
APPROACH_SAG_M = 0.02
#: Collision samples: the TCP moves at most about this far [m] between two samples (joint
#: moves assume ``COLLISION_LEVER_ARM_M`` of lever arm per radian).
COLLISION_STEP_M = 0.005
COLLISION_LEVER_ARM_M = 0.8

#: ``time_parameterize``: share of the acceleration limits the speed cap at a bend leaves
#: to the bend (the rest is for speeding up and slowing down along the path).
_BEND_ACCEL_SHARE = 0.5
#: ``time_parameterize``: fix-up rounds before the final uniform slow-down.
_TIMING_ROUNDS = 40
_EPS = 1e-12

#: Path failures are reported by how far the candidate got.
_PHASE_ORDER = ("grasp", "lift", "transfer", "lower")


# ---------------------------------------------------------------------------- data
class Unreachable(ValueError):
    """No motion exists for a request; the message says which phase and why.

    Attributes:
        phase: ``"grasp"``, ``"descend"``, ``"lift"``, ``"place"``, ``"transfer"``,
            ``"lower"``, ``"retreat"``, ``"approach"``, ``"photo"`` or a move's label.
        part: for a collision, what of the gripper or arm would hit (e.g. ``"finger on TCP
            +x"``, ``"forearm"``); "" otherwise.
        obstacle: for a collision, what it would hit (e.g. ``"the cube at (x, y, z)"``,
            ``"the wall of the box at (x, y)"``); "" otherwise.
    """

    def __init__(self, message: str, phase: str = "", part: str = "", obstacle: str = "") -> None:
        super().__init__(message)
        self.phase = phase
        self.part = part
        self.obstacle = obstacle


def _finite(value) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class MotionConfig:
    """How the arm moves one cube. Lengths [m], angles [rad].

    speed_scale: fraction of the A465's velocity and acceleration limits used, (0, 1].
    approach_clearance_m: the TCP at least this far above the grasp (and the cube above the
        place) before the vertical segments; the carry height is raised to it if needed.
    grasp_height_offset_m: TCP z minus the cube centre z when closing (0: the pads grip the
        middle of the faces). The fingertips end 12.5 mm below the TCP: a negative offset
        brings them towards the cube below, which the collision check refuses.
    open_width_m: finger opening while approaching and releasing (cube 0.04 + margin); the
        sorting planner keeps neighbours at least 70 mm away along the finger axis.
    narrow_open_width_m: a second, narrower opening tried when every motion with
        ``open_width_m`` collides (a cube next to a box wall); ``None``: no second try.
    place_release_height_m: the cube's lowest corner this far above its resting height when
        the fingers open.
    cartesian_step_m: spacing of the waypoints of the straight-line segments.
    max_tilt_rad: largest tool tilt from pointing down that the search tries (seed V.B).
    photo_joint1_rad: joint 1 angles that put the arm out of the camera's view; the nearer
        one is used.
    photo_tuck_rad: joints 2, 3 and 5 [rad] at the photo pose, reached while joint 1 turns (the
        move takes as long as joint 1's turn alone): an arm stretched out behind the robot can
        still reach into the view of a camera above the table, folded it cannot. ``None``:
        joint 1 alone (the seed's way), as also when the folding move would collide.
    """

    speed_scale: float = 0.95
    approach_clearance_m: float = 0.05
    grasp_height_offset_m: float = 0.0
    open_width_m: float = 0.065
    narrow_open_width_m: float | None = 0.05
    place_release_height_m: float = 0.002
    cartesian_step_m: float = 0.02
    max_tilt_rad: float = 0.35
    photo_joint1_rad: tuple[float, float] = (2.9, -2.9)
    photo_tuck_rad: tuple[float, float, float] | None = (0.0, -0.25 * math.pi, -0.25 * math.pi)

    def __post_init__(self) -> None:
        for name in ("speed_scale", "approach_clearance_m", "grasp_height_offset_m",
                     "open_width_m", "place_release_height_m", "cartesian_step_m",
                     "max_tilt_rad"):
            if not _finite(getattr(self, name)):
                raise ValueError(f"MotionConfig.{name} must be a finite number, got "
                                 f"{getattr(self, name)!r}")
        if not 0.0 < self.speed_scale <= 1.0:
            raise ValueError(f"MotionConfig.speed_scale must be in (0, 1], got {self.speed_scale}")
        for name in ("approach_clearance_m", "place_release_height_m"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"MotionConfig.{name} must be >= 0 m, got {getattr(self, name)}")
        if not 0.0 < self.open_width_m <= GRIPPER_OPENING_MAX_M:
            raise ValueError(f"MotionConfig.open_width_m must be in (0, {GRIPPER_OPENING_MAX_M}]"
                             f" m, got {self.open_width_m}")
        if self.narrow_open_width_m is not None and not (
                _finite(self.narrow_open_width_m) and 0.0 < self.narrow_open_width_m <= self.open_width_m):
            raise ValueError(f"MotionConfig.narrow_open_width_m must be None or in (0, open_width_m = "
                             f"{self.open_width_m}] m, got {self.narrow_open_width_m!r}")
        if not 0.001 <= self.cartesian_step_m <= 0.2:
            raise ValueError("MotionConfig.cartesian_step_m must be in [0.001, 0.2] m, got "
                             f"{self.cartesian_step_m}")
        if not 0.0 <= self.max_tilt_rad < 0.5 * math.pi:
            raise ValueError(f"MotionConfig.max_tilt_rad must be in [0, pi/2) rad, got "
                             f"{self.max_tilt_rad}")
        try:
            photo = tuple(float(v) for v in self.photo_joint1_rad)
        except (TypeError, ValueError):
            photo = ()
        if not photo or not all(math.isfinite(v) for v in photo):
            raise ValueError("MotionConfig.photo_joint1_rad must be one or more finite joint 1 "
                             f"angles [rad], got {self.photo_joint1_rad!r}")
        object.__setattr__(self, "photo_joint1_rad", photo)
        if self.photo_tuck_rad is not None:
            try:
                tuck = tuple(float(v) for v in self.photo_tuck_rad)
            except (TypeError, ValueError):
                tuck = ()
            if len(tuck) != 3 or not all(math.isfinite(v) for v in tuck):
                raise ValueError("MotionConfig.photo_tuck_rad must be None or three finite angles "
                                 f"[rad] for joints 2, 3 and 5, got {self.photo_tuck_rad!r}")
            object.__setattr__(self, "photo_tuck_rad", tuck)


@dataclass(frozen=True)
class Segment:
    """One step of a motion, to be executed in order.

    kind: ``"move"`` (send ``points`` as a joint trajectory) or ``"gripper"`` (command
        ``opening_m``).
    label: approach, open, descend, close, lift, transfer, lower, retreat, photo, home, ...
    points: kind "move": times [s] from 0 at the segment start, positions [rad], velocities
        [rad/s] (zero at the last point). The first point is NOT the start: the start is
        where the arm is (the previous segment's ``q_end``), at rest. Empty when the move
        has nothing to do (send nothing then).
    opening_m: kind "gripper": the opening to command [m].
    duration_s: "move": the last point's time [s]; "gripper": an estimate [s].
    q_end: joint positions [rad] at the end, shape (6,), read-only.
    note: how the segment was chosen where it matters, e.g. a tilted tool.
    """

    kind: str
    label: str
    points: tuple[TrajectoryPoint, ...] = ()
    opening_m: float = 0.0
    duration_s: float = 0.0
    q_end: np.ndarray = field(kw_only=True)
    note: str = field(default="", kw_only=True)

    def __post_init__(self) -> None:
        if self.kind not in ("move", "gripper"):
            raise ValueError(f"Segment.kind must be 'move' or 'gripper', got {self.kind!r}")
        q_end = np.array(self.q_end, dtype=float)
        if q_end.shape != (6,) or not np.all(np.isfinite(q_end)):
            raise ValueError(f"Segment.q_end must be 6 finite joint positions, got {self.q_end!r}")
        q_end.setflags(write=False)
        object.__setattr__(self, "q_end", q_end)
        object.__setattr__(self, "points", tuple(self.points))


@dataclass(frozen=True)
class PickRequest:
    """One cube to move. Positions [m] in base_link, yaws [rad] about base z.

    cube_center_m: centre of the cube to pick.
    finger_yaw_rad: direction the fingers close along at the pick (a cube face normal).
    place_center_m: where the cube centre ends, resting (z: on the box floor or the pile).
    place_finger_yaw_rad: direction the fingers close along at the place.
    transfer_center_z_m: z of the carried cube's centre during the horizontal transfer.
    cube_size_m: the cube edge.
    """

    cube_center_m: tuple[float, float, float]
    finger_yaw_rad: float
    place_center_m: tuple[float, float, float]
    place_finger_yaw_rad: float
    transfer_center_z_m: float
    cube_size_m: float = 0.04

    def __post_init__(self) -> None:
        for name in ("cube_center_m", "place_center_m"):
            value = getattr(self, name)
            try:
                xyz = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                xyz = ()
            if len(xyz) != 3 or not all(math.isfinite(v) for v in xyz):
                raise ValueError(f"PickRequest.{name} must be three finite numbers (x, y, z) "
                                 f"[m], got {value!r}")
            object.__setattr__(self, name, xyz)
        for name in ("finger_yaw_rad", "place_finger_yaw_rad", "transfer_center_z_m",
                     "cube_size_m"):
            if not _finite(getattr(self, name)):
                raise ValueError(f"PickRequest.{name} must be a finite number, got "
                                 f"{getattr(self, name)!r}")
            object.__setattr__(self, name, float(getattr(self, name)))
        if not 0.0 < self.cube_size_m < GRIPPER_OPENING_MAX_M:
            raise ValueError(f"PickRequest.cube_size_m must be in (0, {GRIPPER_OPENING_MAX_M})"
                             f" m, got {self.cube_size_m}")
        lowest = max(self.cube_center_m[2], self.place_center_m[2])
        if self.transfer_center_z_m < lowest:
            raise ValueError(f"PickRequest.transfer_center_z_m = {self.transfer_center_z_m} m is "
                             f"below the cube or the place (z {lowest} m); the cube is carried "
                             "above both")


@dataclass(frozen=True)
class BoxObstacle:
    """A box on the table, as ``scene.py`` and ``mjcf.py`` build it: a floor of
    ``floor_thickness_m`` (default: the wall thickness) on the table and four walls of
    ``wall_thickness_m`` around ``inner_size_m`` (local x, y), ``wall_height_m`` high.

    center_xy_m: centre of the box floor [m], base_link; yaw_rad: its local x axis [rad].
    base_z_m: z of the box's underside [m] (the table top).
    """

    center_xy_m: tuple[float, float]
    yaw_rad: float = 0.0
    inner_size_m: tuple[float, float] = (0.14, 0.14)
    wall_thickness_m: float = 0.005
    wall_height_m: float = 0.05
    base_z_m: float = 0.0
    floor_thickness_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("center_xy_m", "inner_size_m"):
            try:
                pair = tuple(float(v) for v in getattr(self, name))
            except (TypeError, ValueError):
                pair = ()
            if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
                raise ValueError(f"BoxObstacle.{name} must be two finite numbers [m], got "
                                 f"{getattr(self, name)!r}")
            object.__setattr__(self, name, pair)
        if min(self.inner_size_m) <= 0.0:
            raise ValueError(f"BoxObstacle.inner_size_m must be > 0, got {self.inner_size_m}")
        if self.floor_thickness_m is None:
            object.__setattr__(self, "floor_thickness_m", float(self.wall_thickness_m))
        for name in ("yaw_rad", "wall_thickness_m", "wall_height_m", "base_z_m",
                     "floor_thickness_m"):
            if not _finite(getattr(self, name)):
                raise ValueError(f"BoxObstacle.{name} must be a finite number, got "
                                 f"{getattr(self, name)!r}")
        if self.wall_thickness_m < 0 or self.wall_height_m <= 0 or self.floor_thickness_m < 0:
            raise ValueError("BoxObstacle: wall_thickness_m and floor_thickness_m must be >= 0 "
                             "and wall_height_m > 0")

    @property
    def floor_top_z_m(self) -> float:
        """z [m] of the top of the box floor, where a cube put into the empty box rests."""
        return float(self.base_z_m + self.floor_thickness_m)

    def contains_xy(self, x_m: float, y_m: float) -> bool:
        """Whether (x_m, y_m) lies inside the inner rectangle (between the walls)."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        dx, dy = x_m - self.center_xy_m[0], y_m - self.center_xy_m[1]
        local_x, local_y = c * dx + s * dy, -s * dx + c * dy
        return (abs(local_x) < 0.5 * self.inner_size_m[0]
                and abs(local_y) < 0.5 * self.inner_size_m[1])


@dataclass(frozen=True)
class Obstacles:
    """What the gripper and the carried cube must not touch, in base_link.

    cube_centers_m: array-like, shape (N, 3): centres of the cubes on the table [m] (the cube
        being picked may be among them: it is recognised and handled, see the module
        docstring); cube_yaws_rad: shape (N,), each cube's yaw [rad] (its faces' directions);
    cube_size_m: their edge [m]; boxes: the boxes; table_z_m: the table top [m].
    """

    cube_centers_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    cube_yaws_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cube_size_m: float = 0.04
    boxes: tuple[BoxObstacle, ...] = ()
    table_z_m: float = 0.0

    def __post_init__(self) -> None:
        centers = np.array(self.cube_centers_m, dtype=float).reshape(-1, 3) \
            if np.size(self.cube_centers_m) else np.zeros((0, 3))
        yaws = np.array(self.cube_yaws_rad, dtype=float).reshape(-1)
        if centers.shape[0] != yaws.shape[0]:
            raise ValueError(f"Obstacles: {centers.shape[0]} cube centres but {yaws.shape[0]} "
                             "cube yaws; give one yaw per cube")
        if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(yaws))):
            raise ValueError("Obstacles: cube centres and yaws must be finite")
        if not _finite(self.cube_size_m) or self.cube_size_m <= 0:
            raise ValueError(f"Obstacles.cube_size_m must be > 0, got {self.cube_size_m!r}")
        if not _finite(self.table_z_m):
            raise ValueError(f"Obstacles.table_z_m must be finite, got {self.table_z_m!r}")
        boxes = tuple(self.boxes)
        if not all(isinstance(b, BoxObstacle) for b in boxes):
            raise ValueError("Obstacles.boxes must hold BoxObstacle objects")
        centers.setflags(write=False)
        yaws.setflags(write=False)
        object.__setattr__(self, "cube_centers_m", centers)
        object.__setattr__(self, "cube_yaws_rad", yaws)
        object.__setattr__(self, "boxes", boxes)

    @classmethod
    def from_scene(cls, scene, exclude_cube_names: Sequence[str] = ()) -> "Obstacles":
        """The cubes (except ``exclude_cube_names``) and boxes of a ``scene.Scene``."""
        cubes = [c for c in scene.cubes if c.name not in set(exclude_cube_names)]
        centers = np.array([scene.cube_center(c) for c in cubes]).reshape(-1, 3)
        boxes = tuple(BoxObstacle((b.x, b.y), b.yaw, tuple(scene.box_inner_size),
                                  scene.box_wall_thickness, scene.box_wall_height)
                      for b in scene.boxes)
        return cls(centers, np.array([c.yaw for c in cubes]), scene.cube_size, boxes)


# ---------------------------------------------------------------------------- timing
def _hermite_peaks(dq: np.ndarray, dt: np.ndarray, v0: np.ndarray, v1: np.ndarray):
    """Per segment and joint: peak |velocity| and peak |acceleration| of the cubic Hermite
    segments (positions dq apart, end velocities v0, v1, durations dt), as robot_node
    computes them (trajectory.Trajectory). Shapes (n, 6)."""
    dt_col = dt[:, None]
    a0 = (6.0 * dq - dt_col * (4.0 * v0 + 2.0 * v1)) / dt_col ** 2
    a1 = (-6.0 * dq + dt_col * (2.0 * v0 + 4.0 * v1)) / dt_col ** 2
    c2 = -6.0 * dq / dt_col + 3.0 * (v0 + v1)
    c1 = 6.0 * dq / dt_col - 2.0 * (2.0 * v0 + v1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_star = np.where(np.abs(c2) > 1e-12, -c1 / (2.0 * c2), 0.0)
    inside = (s_star > 0.0) & (s_star < 1.0)
    v_vertex = np.where(inside, v0 + c1 * s_star + c2 * s_star ** 2, 0.0)
    v_peak = np.maximum(np.maximum(np.abs(v0), np.abs(v1)), np.abs(v_vertex))
    a_peak = np.maximum(np.abs(a0), np.abs(a1))
    return v_peak, a_peak


def _vertex_velocities(dq: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Joint velocities at the waypoints, shape (n + 1, 6): zero at both ends; inside, the
    three-point finite difference on the non-uniform time grid (exact for a quadratic).

    A joint that turns at a waypoint gets the small velocity the formula gives, not zero:
    forcing zero there puts an acceleration spike into the turning joint that no slowing
    down of the rest removes; the overshoot it allows is of the order of the waypoints'
    rounding (the turn is smooth on these paths).
    """
    velocities = np.zeros((dq.shape[0] + 1, dq.shape[1]))
    if dq.shape[0] < 2:
        return velocities
    slopes = dq / dt[:, None]
    dt_left, dt_right = dt[:-1, None], dt[1:, None]
    velocities[1:-1] = (slopes[:-1] * dt_right + slopes[1:] * dt_left) / (dt_left + dt_right)
    return velocities


def _limit_ratios(dq, dt, lim: JointLimits):
    """Per segment, max over joints of peak velocity / limit and of peak acceleration /
    limit of the Hermite segments, and the vertex velocities used."""
    velocities = _vertex_velocities(dq, dt)
    v_peak, a_peak = _hermite_peaks(dq, dt, velocities[:-1], velocities[1:])
    ratio_v = np.max(v_peak / lim.v_max_rad_s, axis=1)
    ratio_a = np.max(a_peak / lim.a_max_rad_s2, axis=1)
    return ratio_v, ratio_a, velocities


def _profile_durations(dq, length, path_accel, speed_cap) -> np.ndarray:
    """Segment durations [s] of the path speed profile (see ``time_parameterize``)."""
    n = dq.shape[0]
    speed = np.array(speed_cap, dtype=float)
    speed[0] = speed[-1] = 0.0
    for k in range(n):
        speed[k + 1] = min(speed[k + 1], math.sqrt(speed[k] ** 2 + 2.0 * path_accel[k] * length[k]))
    for k in range(n - 1, -1, -1):
        speed[k] = min(speed[k], math.sqrt(speed[k + 1] ** 2 + 2.0 * path_accel[k] * length[k]))
    dt = np.empty(n)
    for k in range(n):
        if speed[k] + speed[k + 1] > 1e-9:
            dt[k] = 2.0 * length[k] / (speed[k] + speed[k + 1])
        else:   # one cubic from rest to rest: it peaks at 1.5 dq/dt and 6 dq/dt^2
            dt[k] = max(1.5 * length[k], math.sqrt(6.0 * length[k] / path_accel[k]))
    return np.maximum(dt, 1e-6)


def time_parameterize(qs: Sequence[np.ndarray], lim: JointLimits) -> list[TrajectoryPoint]:
    """Times and velocities for a joint path through waypoints, at rest at both ends only.

    The arm passes the interior waypoints without stopping: cubic Hermite segments between
    them (the spline robot_node executes), velocities at the waypoints from the
    finite-difference rule of ``_vertex_velocities``. Durations come from a speed profile
    along the path: path parameter s [s], each segment as long as its slowest joint needs
    at its velocity limit, so a path speed u = ds/dt <= 1 keeps every joint within its
    velocity limit on the straight pieces; at a waypoint where the path bends, u is capped
    so that the sideways acceleration takes at most half the limits; u ramps up from rest
    and down to rest with the path acceleration each segment's joints allow (a forward and
    a backward pass). Where a Hermite segment still exceeds a velocity or acceleration
    limit (the finite differences blend neighbours, the bend estimate is rough), that
    segment's path acceleration, or the speed cap at its ends, is lowered by the excess
    (its neighbours' path acceleration by the square root of it) and the profile is
    recomputed, for up to ``_TIMING_ROUNDS`` rounds; any excess left is removed by a uniform
    slow-down (by c: velocities / c, accelerations / c**2), so the result is always within
    ``lim``. On the planner's vertical lines this typically takes 15-20 % longer than the
    time-optimal rest-to-rest joint move between the two ends (which does not follow the
    line), more where the joint path bends much.

    Args:
        qs: waypoints, each array-like shape (6,) [rad]; ``qs[0]`` is the start (where the
            arm is, at rest). Repeated consecutive waypoints are dropped.
        lim: the limits to stay within (``v_max_rad_s``, ``a_max_rad_s2``).

    Returns:
        One ``TrajectoryPoint`` per remaining waypoint after the start: time [s] from the
        start, positions [rad], velocities [rad/s] (zero at the last point). ``[]`` when
        nothing moves.

    Raises:
        ValueError: waypoints that are not finite 6-vectors.
    """
    try:
        raw = [np.asarray(q, dtype=float) for q in qs]
    except (TypeError, ValueError):
        raise ValueError("time_parameterize needs waypoints of 6 joint positions [rad]") from None
    if any(q.shape != (6,) or not np.all(np.isfinite(q)) for q in raw):
        raise ValueError("time_parameterize needs finite waypoints of 6 joint positions [rad]")
    path = raw[:1]
    for q in raw[1:]:
        if np.max(np.abs(q - path[-1])) > _EPS:
            path.append(q)
    if len(path) < 2:
        return []
    q = np.array(path)
    dq = np.diff(q, axis=0)
    v_max, a_max = np.asarray(lim.v_max_rad_s, float), np.asarray(lim.a_max_rad_s2, float)
    n = dq.shape[0]
    length = np.max(np.abs(dq) / v_max, axis=1)
    with np.errstate(divide="ignore"):
        path_accel = np.min(np.where(np.abs(dq) > _EPS, a_max[None, :] * length[:, None]
                                     / np.maximum(np.abs(dq), _EPS), np.inf), axis=1)
    # Where the path bends, the joints accelerate sideways, u^2 times the change of direction
    # per unit of s: cap u at each waypoint so that this takes at most _BEND_ACCEL_SHARE of
    # the acceleration limits.
    speed_cap = np.ones(n + 1)
    if n >= 2:
        bend = np.abs(np.diff(dq / length[:, None], axis=0))                 # (n - 1, 6)
        mean_length = 0.5 * (length[:-1] + length[1:])
        allowed = _BEND_ACCEL_SHARE * a_max[None, :] * mean_length[:, None]
        cap = np.min(np.where(bend > _EPS, allowed / np.maximum(bend, _EPS), np.inf), axis=1)
        speed_cap[1:-1] = np.minimum(1.0, np.sqrt(cap))
    for _ in range(_TIMING_ROUNDS):
        dt = _profile_durations(dq, length, path_accel, speed_cap)
        ratio_v, ratio_a, velocities = _limit_ratios(dq, dt, lim)
        too_fast_a = ratio_a > 1.0
        too_fast_v = ratio_v > 1.0
        if not (np.any(too_fast_a) or np.any(too_fast_v)):
            break
        # The excess of a segment comes from its own path acceleration and from the speeds
        # its neighbours leave at its ends: lower its own by the excess, theirs by its root.
        lowered = path_accel.copy()
        for k in np.flatnonzero(too_fast_a):
            excess = ratio_a[k] * 1.03
            lo, hi = max(0, k - 1), min(n, k + 2)
            lowered[lo:hi] = np.minimum(lowered[lo:hi], path_accel[lo:hi] / math.sqrt(excess))
            lowered[k] = min(lowered[k], path_accel[k] / excess)
        path_accel = lowered
        for k in np.flatnonzero(too_fast_v):
            speed_cap[k:k + 2] = np.minimum(speed_cap[k:k + 2], 1.0 / (ratio_v[k] * 1.01))
    ratio_v, ratio_a, velocities = _limit_ratios(dq, dt, lim)
    worst = max(float(np.max(ratio_v)), math.sqrt(float(np.max(ratio_a))))
    if worst > 1.0:
        dt = dt * worst * (1.0 + 1e-9)
        _, _, velocities = _limit_ratios(dq, dt, lim)
    times = np.cumsum(dt)
    return [TrajectoryPoint(float(times[k]), q[k + 1].copy(), velocities[k + 1].copy())
            for k in range(n)]


# ---------------------------------------------------------------------------- geometry
def _sample_positions(trajectory: Trajectory, times_s: np.ndarray) -> np.ndarray:
    """Positions [rad], shape (S, 6), of a validated trajectory at times ``times_s`` (S,):
    the cubic Hermite segments of ``Trajectory.sample``, vectorised."""
    knots = trajectory.times_s
    t = np.clip(times_s, knots[0], knots[-1])
    k = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
    dt = (knots[k + 1] - knots[k])[:, None]
    s = (t[:, None] - knots[k][:, None]) / dt
    q0, q1 = trajectory.q_rad[k], trajectory.q_rad[k + 1]
    v0, v1 = trajectory.v_rad_s[k], trajectory.v_rad_s[k + 1]
    h00 = 2 * s ** 3 - 3 * s ** 2 + 1
    h10 = s ** 3 - 2 * s ** 2 + s
    h01 = -2 * s ** 3 + 3 * s ** 2
    h11 = s ** 3 - s ** 2
    return h00 * q0 + h10 * dt * v0 + h01 * q1 + h11 * dt * v1


def _rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation matrix, shape (3, 3), by ``angle_rad`` about the unit vector ``axis``."""
    x, y, z = axis / np.linalg.norm(axis)
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    k = np.array(((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0)))
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _rotation_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle [rad], shape (3,)) of the rotation matrix R."""
    cos_angle = max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0)))
    angle = math.acos(cos_angle)
    if angle < 1e-9:
        return np.zeros(3)
    if angle > math.pi - 1e-6:
        # axis from the largest column of (R + I) / 2 = a a^T
        B = 0.5 * (R + np.eye(3))
        j = int(np.argmax(np.diag(B)))
        axis = B[:, j] / math.sqrt(max(B[j, j], 1e-300))
        return axis / np.linalg.norm(axis) * angle
    vee = np.array((R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]))
    return vee / (2.0 * math.sin(angle)) * angle


def _rot_down(yaw_rad: float) -> np.ndarray:
    """The TCP rotation pointing down with finger yaw ``yaw_rad`` (kinematics.grasp_pose_down)."""
    return grasp_pose_down(0.0, 0.0, 0.0, yaw_rad)[:3, :3]


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _rot_z(yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))


def _tilt_angle(R: np.ndarray) -> float:
    """Angle [rad] between the TCP z axis of rotation R and straight down."""
    return math.acos(max(-1.0, min(1.0, -float(R[2, 2]))))


def _link_boxes(frames: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ARM_LINKS as oriented boxes per sample: centres (S, L, 3), rotations (S, L, 3, 3)
    (first axis along the link) and half sizes (L, 3)."""
    centers, rotations, halves = [], [], []
    for start, end, half_width, _ in ARM_LINKS:
        a, b = frames[start], frames[end]
        axis = b - a
        length = np.linalg.norm(axis, axis=1)
        u = axis / np.maximum(length, 1e-12)[:, None]
        # any two axes square to u: from the base z unless the link is vertical
        helper = np.where(np.abs(u[:, 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
        v = np.cross(u, helper)
        v /= np.linalg.norm(v, axis=1)[:, None]
        w = np.cross(u, v)
        centers.append(0.5 * (a + b))
        rotations.append(np.stack([u, v, w], axis=2))
        halves.append((0.5 * float(np.max(length)) + half_width, half_width, half_width))
    return (np.stack(centers, axis=1), np.stack(rotations, axis=1), np.array(halves, dtype=float))


def _obb_separated(ca, Ra, ha, cb, Rb, hb) -> np.ndarray:
    """Separating-axis test of oriented boxes, vectorised over N pairs.

    ca, cb: centres (N, 3); Ra, Rb: rotations (N, 3, 3), columns the box axes; ha, hb: half
    sizes (N, 3). Returns bool (N,): True where the pair does NOT overlap.
    """
    R = np.einsum("nki,nkj->nij", Ra, Rb)           # R[i, j] = a_i . b_j
    t = np.einsum("nki,nk->ni", Ra, cb - ca)        # B's centre in A's frame
    abs_r = np.abs(R) + 1e-9
    separated = np.zeros(ca.shape[0], dtype=bool)
    for i in range(3):
        separated |= np.abs(t[:, i]) > ha[:, i] + np.einsum("nj,nj->n", hb, abs_r[:, i, :])
    for j in range(3):
        separated |= (np.abs(np.einsum("ni,ni->n", t, R[:, :, j]))
                      > np.einsum("ni,ni->n", ha, abs_r[:, :, j]) + hb[:, j])
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            lhs = np.abs(t[:, i2] * R[:, i1, j] - t[:, i1] * R[:, i2, j])
            rhs = (ha[:, i1] * abs_r[:, i2, j] + ha[:, i2] * abs_r[:, i1, j]
                   + hb[:, j1] * abs_r[:, i, j2] + hb[:, j2] * abs_r[:, i, j1])
            separated |= lhs > rhs
    return separated


@dataclass
class _Boxes:
    """Oriented boxes: centres (K, 3), rotations (K, 3, 3), half sizes (K, 3), names."""

    centers: np.ndarray
    rotations: np.ndarray
    halves: np.ndarray
    names: list[str]

    @classmethod
    def empty(cls) -> "_Boxes":
        return cls(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)), [])

    def add(self, center, rotation, half, name: str) -> None:
        self.centers = np.vstack((self.centers, np.asarray(center, float)[None]))
        self.rotations = np.concatenate((self.rotations, np.asarray(rotation, float)[None]))
        self.halves = np.vstack((self.halves, np.asarray(half, float)[None]))
        self.names.append(name)

    def plus(self, other: "_Boxes") -> "_Boxes":
        return _Boxes(np.vstack((self.centers, other.centers)),
                      np.concatenate((self.rotations, other.rotations)),
                      np.vstack((self.halves, other.halves)), self.names + other.names)


def _gripper_parts(opening_m: float) -> list[tuple[np.ndarray, tuple, str]]:
    """The gripper as oriented boxes in the TCP frame, each grown by GRIPPER_CLEARANCE_M:
    [(T_tcp_part (4, 4), half sizes [m], name)] for the two fingers at ``opening_m`` [m]
    and the palm."""
    c = GRIPPER_CLEARANCE_M
    finger_z = 0.5 * (FINGER_ROOT_Z_M + FINGER_TIP_Z_M)
    finger_half = (0.5 * FINGER_THICKNESS_M + c, 0.5 * FINGER_WIDTH_M + c,
                   0.5 * (FINGER_TIP_Z_M - FINGER_ROOT_Z_M) + c)
    parts = []
    for sign, side in ((1.0, "finger on TCP +x"), (-1.0, "finger on TCP -x")):
        centre = (sign * (0.5 * opening_m + 0.5 * FINGER_THICKNESS_M), 0.0, finger_z)
        parts.append((_pose(np.eye(3), centre), finger_half, side))
    parts.append((_pose(np.eye(3), (0.0, 0.0, PALM_CENTER_Z_M)),
                  tuple(v + c for v in PALM_HALF_SIZE_M), "palm"))
    return parts


def _box_corners(T: np.ndarray, half) -> np.ndarray:
    """The 8 corners, shape (8, 3), of the box with pose T (4, 4) and half sizes ``half``."""
    signs = np.array([(sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return (signs * np.asarray(half, float)) @ T[:3, :3].T + T[:3, 3]


def _xyz(p) -> str:
    return "(" + ", ".join(f"{float(v):.3f}" for v in p) + ")"


@dataclass
class _Failure:
    phase: str
    message: str
    part: str = ""          # a collision: what of the gripper or arm, and what it would hit
    obstacle: str = ""

    @property
    def rank(self) -> int:
        return _PHASE_ORDER.index(self.phase) if self.phase in _PHASE_ORDER else len(_PHASE_ORDER)


class _PathFailure(Exception):
    def __init__(self, phase: str, message: str) -> None:
        super().__init__(message)
        self.failure = _Failure(phase, message)


@dataclass
class _Plan:
    """A candidate: joint paths of the Cartesian segments and the chosen orientations."""

    order: int
    lift_qs: list[np.ndarray]
    transfer_qs: list[np.ndarray]
    lower_qs: list[np.ndarray]
    R_grasp: np.ndarray
    R_place: np.ndarray
    T_tcp_cube: np.ndarray
    grasp_note: str
    place_note: str
    moves: dict = field(default_factory=dict)       # label -> points
    duration_s: float = 0.0


class _PosePath:
    """TCP poses along a straight-line segment and, computed once on demand, the IK branches
    of each (shared by every candidate that follows the same poses)."""

    def __init__(self, kinematics: CrsKinematics, poses: list[np.ndarray], phase: str) -> None:
        self.kinematics = kinematics
        self.poses = poses
        self.phase = phase
        self._branches: dict[int, np.ndarray] = {}

    def nearest(self, index: int, q_ref: np.ndarray) -> np.ndarray | None:
        """The IK solution (within limits) of pose ``index`` nearest ``q_ref``, or None: the
        nearest entry of ``kinematics.ik_tcp(pose)``, ties to the lexicographically smaller."""
        if index not in self._branches:
            self._branches[index] = self.kinematics.ik_tcp_branches(self.poses[index])
        return self.kinematics.nearest_solution(self._branches[index], q_ref)


# ---------------------------------------------------------------------------- planner
class MotionPlanner:
    """Plans the arm's motions for one cube, a photo and plain joint moves (module docstring).

    Args:
        kinematics: the arm's kinematics; default ``CrsKinematics()`` (TCP 0.12 m along the
            flange z axis). Its joint limits bound every configuration.
        config: ``MotionConfig()`` by default.
        obstacles: what to avoid (``Obstacles``); default nothing but the table at z = 0.
            Replace it between photos through the ``obstacles`` attribute, or pass
            ``obstacles=`` to ``plan_pick_and_place``.
    """

    def __init__(self, kinematics: CrsKinematics | None = None,
                 config: MotionConfig | None = None, obstacles: Obstacles | None = None) -> None:
        self.kinematics = CrsKinematics() if kinematics is None else kinematics
        self.config = MotionConfig() if config is None else config
        if not isinstance(self.kinematics, CrsKinematics):
            raise ValueError(f"kinematics must be a CrsKinematics, got {type(kinematics).__name__}")
        if not isinstance(self.config, MotionConfig):
            raise ValueError(f"config must be a MotionConfig, got {type(config).__name__}")
        self.obstacles = Obstacles() if obstacles is None else obstacles
        full = JointLimits.a465()
        #: the limits robot_node validates against (tolerance 0 here)
        self.validation_limits = JointLimits(
            np.maximum(full.q_min_rad, self.kinematics.q_min),
            np.minimum(full.q_max_rad, self.kinematics.q_max), full.v_max_rad_s, full.a_max_rad_s2)
        scaled = JointLimits.a465(self.config.speed_scale)
        #: the limits the planner moves within (speed_scale of the A465's)
        self.limits = JointLimits(self.validation_limits.q_min_rad,
                                  self.validation_limits.q_max_rad,
                                  scaled.v_max_rad_s, scaled.a_max_rad_s2)
        for angle in self.config.photo_joint1_rad:
            if not self.limits.q_min_rad[0] <= angle <= self.limits.q_max_rad[0]:
                raise ValueError(f"MotionConfig.photo_joint1_rad {angle} rad is outside joint 1's "
                                 f"limits [{self.limits.q_min_rad[0]:.4f}, "
                                 f"{self.limits.q_max_rad[0]:.4f}] rad")
        dh = self.kinematics.dh
        self._dh = (np.asarray(dh.d_m), np.asarray(dh.a_m), np.asarray(dh.alpha_rad),
                    np.asarray(dh.offset_rad))
        self._T_flange_tcp = np.asarray(self.kinematics.tool.T_flange_tcp)

    @property
    def obstacles(self) -> Obstacles:
        """What the motion avoids; assign a new ``Obstacles`` after every photo."""
        return self._obstacles

    @obstacles.setter
    def obstacles(self, value: Obstacles) -> None:
        if not isinstance(value, Obstacles):
            raise ValueError(f"obstacles must be an Obstacles, got {type(value).__name__}")
        self._obstacles = value

    # ------------------------------------------------------------------ public API
    def expected_grip_width_m(self, cube_size_m: float) -> float:
        """The opening [m] the fingers report while they hold a cube of edge ``cube_size_m``:
        the cube's size (the pads stop on its faces; the close command is
        ``CLOSE_SQUEEZE_M`` smaller). Within ``GRIP_WIDTH_TOLERANCE_M`` means held; closing
        on nothing ends near ``cube_size_m - CLOSE_SQUEEZE_M``."""
        if not _finite(cube_size_m) or cube_size_m <= 0:
            raise ValueError(f"cube_size_m must be > 0, got {cube_size_m!r}")
        return float(cube_size_m)

    def plan_joint_move(self, q_start, q_goal, label: str,
                        check_collisions: bool = True) -> Segment:
        """A time-optimal rest-to-rest joint-space move from ``q_start`` to ``q_goal`` [rad].

        With ``check_collisions`` the gripper (at its widest opening, holding nothing) is
        checked against ``self.obstacles`` along the way (module docstring).

        Raises:
            ValueError: a malformed joint vector, or ``q_goal`` outside the joint limits.
            Unreachable: (phase ``label``) the move would collide.
        """
        q0 = self._joint_vector(q_start, "q_start")
        q1 = self._joint_vector(q_goal, "q_goal")
        if np.any(q1 < self.limits.q_min_rad) or np.any(q1 > self.limits.q_max_rad):
            raise ValueError(f"q_goal {np.round(q1, 4).tolist()} rad is outside the joint limits")
        points = tuple(rest_to_rest(q0, q1, self.limits))
        segment = self._move(label, points, q0, q1)
        if check_collisions and points:
            failure = self._check_move(label, q0, points, self._static_boxes(self.obstacles, None),
                                       GRIPPER_OPENING_MAX_M, None, self.obstacles.table_z_m)
            if failure is not None:
                raise Unreachable(failure.message, failure.phase, failure.part, failure.obstacle)
        return segment

    def plan_photo(self, q_start) -> Segment:
        """Rotate joint 1 (rest to rest) to the nearer of ``photo_joint1_rad``, folding joints
        2, 3 and 5 to ``photo_tuck_rad`` on the way (see MotionConfig).

        Returns a ``"move"`` labelled ``"photo"``; it has no points when the arm is there.
        Raises ``Unreachable`` (phase ``"photo"``) if the sweep would hit an obstacle.
        """
        q0 = self._joint_vector(q_start, "q_start")
        angles = self.config.photo_joint1_rad
        target = min(angles, key=lambda a: (abs(a - q0[0]), a))
        q1 = q0.copy()
        q1[0] = target
        tuck = self.config.photo_tuck_rad
        if tuck is not None:
            q_tucked = q1.copy()
            q_tucked[[1, 2, 4]] = tuck
            q_tucked = np.clip(q_tucked, self.limits.q_min_rad, self.limits.q_max_rad)
            try:
                return self.plan_joint_move(q0, q_tucked, "photo")
            except Unreachable:
                pass  # joint 1 alone, below
        return self.plan_joint_move(q0, q1, "photo")

    def plan_pick_and_place(self, request: PickRequest, q_start,
                            obstacles: Obstacles | None = None) -> list[Segment]:
        """The segments that move ``request``'s cube into its box (module docstring).

        Args:
            request: the cube, the place and the carry height.
            q_start: where the arm is now [rad], shape (6,), at rest.
            obstacles: overrides ``self.obstacles`` for this call.

        Returns:
            approach, open, descend, close, lift, transfer, lower, open, retreat: nine
            segments; each move starts where the previous one ended. When every motion with
            the fingers open to ``open_width_m`` collides, the same is planned with
            ``narrow_open_width_m`` (the gripper segments then open that wide).

        Raises:
            ValueError: malformed input (see ``PickRequest``), or the configuration does not
                fit the cube (opening not wider than the cube, grasp offset beyond its faces).
            Unreachable: no collision-free motion; the message names the phase and why.
        """
        try:
            return self._plan_pick_and_place(request, q_start, obstacles)
        except Unreachable as wide_failure:
            wide = self.config
            narrow = wide.narrow_open_width_m
            size = getattr(request, "cube_size_m", None)
            if (narrow is None or narrow >= wide.open_width_m or size is None or narrow <= size
                    or "finger" not in wide_failure.part):
                raise   # a narrower opening only helps where a finger was in the way
            # the second try: the fingers open less (a cube beside a box wall)
            narrow_planner = MotionPlanner(self.kinematics, replace(wide, open_width_m=narrow),
                                           self.obstacles)
            try:
                return narrow_planner._plan_pick_and_place(request, q_start, obstacles)
            except Unreachable:
                raise wide_failure from None

    def _plan_pick_and_place(self, request: PickRequest, q_start,
                             obstacles: Obstacles | None) -> list[Segment]:
        if not isinstance(request, PickRequest):
            raise ValueError(f"request must be a PickRequest, got {type(request).__name__}")
        q0 = self._joint_vector(q_start, "q_start")
        obstacles = self.obstacles if obstacles is None else obstacles
        if not isinstance(obstacles, Obstacles):
            raise ValueError(f"obstacles must be an Obstacles, got {type(obstacles).__name__}")
        cfg = self.config
        size = request.cube_size_m
        half = 0.5 * size
        if cfg.open_width_m <= size:
            raise ValueError(f"MotionConfig.open_width_m = {cfg.open_width_m} m is not wider than "
                             f"the cube ({size} m)")
        if abs(cfg.grasp_height_offset_m) >= half:
            raise ValueError(f"MotionConfig.grasp_height_offset_m = {cfg.grasp_height_offset_m} m "
                             f"puts the TCP outside the cube (half size {half} m)")
        cube = np.array(request.cube_center_m)
        place = np.array(request.place_center_m)

        # The obstacles: the cube to pick and the target box are special.
        others = self._without_cube(obstacles, cube, half)
        target_box = next((b for b in obstacles.boxes if b.contains_xy(place[0], place[1])), None)
        static = self._static_boxes(others, target_box)
        target_cube = _Boxes.empty()
        target_cube.add(cube, _rot_z(request.finger_yaw_rad), (half, half, half),
                        "the cube to pick")
        rest_bottom_z = place[2] - half
        if target_box is not None:
            rest_bottom_z = max(rest_bottom_z, target_box.floor_top_z_m)
        placed_cube = _Boxes.empty()
        placed_cube.add((place[0], place[1], rest_bottom_z + half),
                        _rot_z(request.place_finger_yaw_rad), (half, half, half),
                        "the cube just placed")

        carry_z = max(request.transfer_center_z_m, cube[2] + cfg.approach_clearance_m,
                      rest_bottom_z + half + cfg.place_release_height_m + cfg.approach_clearance_m)

        grasp_levels = self._grasp_options(request.finger_yaw_rad)
        place_levels = self._place_options(request.place_finger_yaw_rad, place)
        failures: list[_Failure] = []
        grasp_tcp = cube + np.array((0.0, 0.0, cfg.grasp_height_offset_m))
        if not any(self.kinematics.ik_tcp(_pose(R, grasp_tcp))
                   for level in grasp_levels for R, _ in level):
            raise Unreachable(
                f"grasp of the cube at {_xyz(cube)}: no IK solution with the tool pointing down "
                f"or tilted up to {cfg.max_tilt_rad:.2f} rad about the finger axis "
                f"({math.hypot(cube[0], cube[1]):.3f} m from the base axis)", "grasp")
        # Reach of the place with the cube held as by a grasp pointing down (a tilted grasp
        # turns the cube a little in the fingers; that is ignored here).
        T_tcp_cube_down = np.linalg.inv(_pose(_rot_down(request.finger_yaw_rad), cube + np.array(
            (0.0, 0.0, cfg.grasp_height_offset_m)))) @ _pose(_rot_z(request.finger_yaw_rad), cube)
        place_reachable = any(
            self.kinematics.ik_tcp(self._place_poses(R, T_tcp_cube_down, place, rest_bottom_z,
                                                     carry_z, size)[0])
            for level in place_levels for R, _ in level)
        if not place_reachable:
            raise Unreachable(
                f"place at {_xyz(place)}: no IK solution pointing down or tilted within "
                f"{cfg.max_tilt_rad:.2f} rad ({math.hypot(place[0], place[1]):.3f} m from the "
                "base axis)", "place")
        # The grasp: the least tilt whose options give a continuous lift (tilts only where
        # pointing down is out of reach, or its straight line up is not continuous).
        lifts_by_option: list = []
        for level in grasp_levels:
            lifts_by_option = self._lift_candidates(level, cube, carry_z, q0, failures)
            if any(lifts for *_, lifts in lifts_by_option):
                break
        else:
            raise self._unreachable(failures, "no grasp configuration can lift the cube")
        # The place: the least tilt that gives complete joint paths for some lift.
        candidates: list[_Plan] = []
        for level in place_levels:
            for R_grasp, grasp_note, T_tcp_cube, lifts in lifts_by_option:
                if not lifts:
                    continue
                for R_place, place_note in level:
                    release, top = self._place_poses(R_place, T_tcp_cube, place, rest_bottom_z,
                                                     carry_z, size)
                    if not self.kinematics.ik_tcp(release):
                        continue
                    transfer = self._transfer_poses(R_grasp, R_place, T_tcp_cube, cube, place,
                                                    carry_z)
                    lower = self._line_poses(top, release, "lower")
                    for lift_qs in lifts:
                        try:
                            transfer_qs = self._follow(lift_qs[-1], transfer)
                            lower_qs = self._follow(transfer_qs[-1], lower)
                        except _PathFailure as error:
                            failures.append(error.failure)
                            continue
                        candidates.append(_Plan(len(candidates), lift_qs, transfer_qs, lower_qs,
                                                R_grasp, R_place, T_tcp_cube, grasp_note,
                                                place_note))
            if candidates:
                break
        else:
            raise self._unreachable(failures, "no configuration carries the cube to the place")
        # The fastest candidate without a collision.
        shared_timings: dict = {}
        for candidate in candidates:
            self._time_candidate(candidate, q0, shared_timings)
        candidates.sort(key=lambda c: (round(c.duration_s, 9), c.order))
        collisions = []
        pick_checks: dict = {}
        for candidate in candidates:
            failure = self._check_candidate(candidate, q0, static, target_cube, placed_cube,
                                            request, obstacles.table_z_m, pick_checks)
            if failure is None:
                return self._segments(candidate, q0, request)
            collisions.append(failure)
        first = collisions[0]
        raise Unreachable(f"{first.message} (the fastest of {len(candidates)} configurations; "
                          "every one collides)", first.phase, first.part, first.obstacle)

    @staticmethod
    def _unreachable(failures: list[_Failure], summary: str) -> Unreachable:
        """The Unreachable for path failures: the one that got furthest (the first such)."""
        if not failures:
            return Unreachable(f"grasp: {summary}", "grasp")
        best = max(failures, key=lambda f: f.rank)
        return Unreachable(f"{best.message} ({summary}; {len(failures)} configurations tried)",
                           best.phase)

    # ------------------------------------------------------------------ candidates
    def _grasp_options(self, yaw: float) -> list[list[tuple[np.ndarray, str]]]:
        """Grasp orientations by tilt level: [[(R_base_tcp, note), ...], ...]; level 0 points
        down (yaw, yaw + pi); level k tilts by k * TILT_STEP_RAD about the finger axis."""
        levels = [[(_rot_down(yaw), ""), (_rot_down(yaw + math.pi), "")]]
        for tilt in self._tilt_steps():
            level = []
            for finger_yaw in (yaw, yaw + math.pi):
                axis = np.array((math.cos(finger_yaw), math.sin(finger_yaw), 0.0))
                for sign in (1.0, -1.0):
                    note = (f"grasp with the tool tilted {tilt:.2f} rad about the finger axis "
                            "(pointing down is out of reach)")
                    level.append((_rotation_about(axis, sign * tilt) @ _rot_down(finger_yaw), note))
            levels.append(level)
        return levels

    def _place_options(self, yaw: float, place: np.ndarray) -> list[list[tuple[np.ndarray, str]]]:
        """Place orientations by tilt level, as ``_grasp_options``; tilts about
        ``PLACE_TILT_AXES`` horizontal axes, the first tangential to the base axis."""
        levels = [[(_rot_down(yaw), ""), (_rot_down(yaw + math.pi), "")]]
        azimuth = math.atan2(place[1], place[0])
        for tilt in self._tilt_steps():
            level = []
            for k in range(PLACE_TILT_AXES):
                angle = azimuth + 0.5 * math.pi + 2.0 * math.pi * k / PLACE_TILT_AXES
                axis = np.array((math.cos(angle), math.sin(angle), 0.0))
                for finger_yaw in (yaw, yaw + math.pi):
                    note = (f"place with the tool tilted {tilt:.2f} rad about the horizontal axis "
                            f"at azimuth {math.atan2(axis[1], axis[0]):.2f} rad (pointing down is "
                            "out of reach)")
                    level.append((_rotation_about(axis, tilt) @ _rot_down(finger_yaw), note))
            levels.append(level)
        return levels

    def _tilt_steps(self) -> list[float]:
        steps = int(math.floor(self.config.max_tilt_rad / TILT_STEP_RAD + 1e-9))
        return [TILT_STEP_RAD * (k + 1) for k in range(steps)]

    def _lift_candidates(self, options, cube, carry_z, q0, failures):
        """Per grasp orientation option: (R_base_tcp, note, T_tcp_cube, lift joint paths),
        one lift path per IK solution of the grasp pose (in the kinematics' order: nearest
        to ``q0`` first) whose straight line up to the carry height is continuous."""
        offset = self.config.grasp_height_offset_m
        result = []
        for R_grasp, note in options:
            T_grasp = _pose(R_grasp, cube + np.array((0.0, 0.0, offset)))
            finger_yaw = math.atan2(R_grasp[1, 0], R_grasp[0, 0])
            T_tcp_cube = np.linalg.inv(T_grasp) @ _pose(_rot_z(finger_yaw), cube)
            T_top = T_grasp.copy()
            T_top[2, 3] += carry_z - cube[2]
            line = self._line_poses(T_grasp, T_top, "lift")
            lifts = []
            for q_grasp in self.kinematics.ik_tcp(T_grasp, q0):
                try:
                    lifts.append(self._follow(q_grasp, line))
                except _PathFailure as error:
                    failures.append(error.failure)
            result.append((R_grasp, note, T_tcp_cube, lifts))
        return result

    def _place_poses(self, R_place, T_tcp_cube, place, rest_bottom_z, carry_z, size):
        """TCP poses at the release and above it at the carry height, for rotation R_place.

        At the release the cube's centre is above the place and the lowest point of the cube
        and of the gripper (closed, and open to ``open_width_m``, with its clearance) is
        ``place_release_height_m`` above ``rest_bottom_z``; pointing down the cube is the
        lowest, with a tilted tool the outer finger may be, and the cube drops a little more.
        """
        half = 0.5 * size
        points_tcp = [_box_corners(T_tcp_cube, (half, half, half))]
        for opening in (size, self.config.open_width_m):
            points_tcp += [_box_corners(T, h) for T, h, _ in _gripper_parts(opening)]
        drops = (np.vstack(points_tcp) - T_tcp_cube[:3, 3]) @ R_place.T   # from the cube centre
        lowest = float(np.min(drops[:, 2]))
        cube_release = np.array((place[0], place[1],
                                 rest_bottom_z + self.config.place_release_height_m - lowest))
        p_tc = T_tcp_cube[:3, 3]
        release = _pose(R_place, cube_release - R_place @ p_tc)
        top = release.copy()
        top[2, 3] += carry_z - cube_release[2]
        return release, top

    def _follow(self, q_first: np.ndarray, path: "_PosePath") -> list[np.ndarray]:
        """Joint path along ``path`` from ``q_first`` (at its first pose): at every further
        pose the IK solution nearest the previous one (Euclidean in joint space, ties to the
        lexicographically smaller). Raises _PathFailure where there is none or a joint would
        jump more than MAX_JOINT_STEP_RAD."""
        qs = [np.asarray(q_first, dtype=float)]
        for index in range(1, len(path.poses)):
            q = path.nearest(index, qs[-1])
            where = _xyz(path.poses[index][:3, 3])
            if q is None:
                raise _PathFailure(path.phase, f"{path.phase}: no IK solution for the TCP at "
                                               f"{where} (out of reach on the way)")
            jump = np.abs(q - qs[-1])
            if np.max(jump) > MAX_JOINT_STEP_RAD:
                j = int(np.argmax(jump))
                raise _PathFailure(path.phase, f"{path.phase}: joint {j + 1} would jump "
                                               f"{jump[j]:.2f} rad between waypoints near the "
                                               f"TCP at {where} (a configuration flip or a "
                                               "joint limit)")
            qs.append(q)
        return qs

    def _line_poses(self, T_from, T_to, phase) -> "_PosePath":
        """TCP poses on the straight line T_from -> T_to (same rotation), every
        ``cartesian_step_m`` or a little less."""
        delta = T_to[:3, 3] - T_from[:3, 3]
        n = max(1, int(math.ceil(np.linalg.norm(delta) / self.config.cartesian_step_m - 1e-9)))
        poses = []
        for k in range(n + 1):
            T = T_from.copy()
            T[:3, 3] = T_from[:3, 3] + delta * (k / n)
            poses.append(T)
        return _PosePath(self.kinematics, poses, phase)

    def _transfer_poses(self, R_grasp, R_place, T_tcp_cube, cube, place, carry_z) -> "_PosePath":
        """TCP poses that carry the cube's centre on a horizontal path at carry_z,
        interpolated in cylindrical coordinates about the base axis from above the cube to
        above the place, while the tool turns (slerp) from R_grasp to R_place; waypoints
        every ``cartesian_step_m`` of the centre's path and every half MAX_JOINT_STEP_RAD
        of the turn."""
        r0, r1 = math.hypot(cube[0], cube[1]), math.hypot(place[0], place[1])
        a0 = math.atan2(cube[1], cube[0])
        turn = math.atan2(place[1], place[0]) - a0
        da = math.atan2(math.sin(turn), math.cos(turn))
        rotation = _rotation_log(R_grasp.T @ R_place)
        angle = float(np.linalg.norm(rotation))
        length = math.hypot(r1 - r0, 0.5 * (r0 + r1) * da)
        n = max(1, int(math.ceil(length / self.config.cartesian_step_m - 1e-9)),
                int(math.ceil(angle / (0.5 * MAX_JOINT_STEP_RAD))))
        p_tc = T_tcp_cube[:3, 3]
        poses = []
        for k in range(n + 1):
            s = k / n
            r, a = r0 + (r1 - r0) * s, a0 + da * s
            R = R_grasp @ _rotation_about(rotation, s * angle) if angle > 1e-12 else R_grasp
            centre = np.array((r * math.cos(a), r * math.sin(a), carry_z))
            poses.append(_pose(R, centre - R @ p_tc))
        return _PosePath(self.kinematics, poses, "transfer")

    def _time_candidate(self, plan: _Plan, q0: np.ndarray, shared: dict) -> None:
        """Time the approach, lift, transfer and lower of a candidate, and its total motion
        duration: the descent and the retreat follow the lift's and the lower's joint paths
        backwards and take as long (gripper estimates are left out: they do not depend on
        the candidate). ``shared`` keeps the approach and lift timings per lift path."""
        lim = self.limits
        key = id(plan.lift_qs)
        if key not in shared:
            shared[key] = (tuple(rest_to_rest(q0, plan.lift_qs[-1], lim)),
                           tuple(time_parameterize(plan.lift_qs, lim)))
        approach, lift = shared[key]
        plan.moves = {"approach": approach, "lift": lift,
                      "transfer": tuple(time_parameterize(plan.transfer_qs, lim)),
                      "lower": tuple(time_parameterize(plan.lower_qs, lim))}

        def end(points):
            return points[-1].time_s if points else 0.0

        plan.duration_s = (end(approach) + 2.0 * end(lift) + end(plan.moves["transfer"])
                           + 2.0 * end(plan.moves["lower"]))

    def _complete_moves(self, plan: _Plan) -> None:
        """Add the descent and the retreat to ``plan.moves``."""
        if "descend" not in plan.moves:
            plan.moves["descend"] = tuple(time_parameterize(plan.lift_qs[::-1], self.limits))
            plan.moves["retreat"] = tuple(time_parameterize(plan.lower_qs[::-1], self.limits))

    def _check_candidate(self, plan: _Plan, q0, static: _Boxes, target_cube: _Boxes,
                         placed_cube: _Boxes, request: PickRequest, table_z: float,
                         pick_checks: dict) -> _Failure | None:
        """Collision checks of every move of a candidate; the first failure or None.

        The approach, the descent and the lift depend on the grasp configuration only: their
        results are kept in ``pick_checks`` (by lift path) for the candidates that share it.
        """
        cfg = self.config
        size = request.cube_size_m
        carried = (plan.T_tcp_cube, 0.5 * size)
        self._complete_moves(plan)
        starts = {"approach": q0, "descend": plan.lift_qs[-1], "lift": plan.lift_qs[0],
                  "transfer": plan.lift_qs[-1], "lower": plan.transfer_qs[-1],
                  "retreat": plan.lower_qs[-1]}
        checks = (("approach", static.plus(target_cube), GRIPPER_OPENING_MAX_M, None),
                  ("descend", static.plus(target_cube), cfg.open_width_m, None),
                  ("lift", static, size, carried),
                  ("transfer", static, size, carried),
                  ("lower", static, size, carried),
                  ("retreat", static.plus(placed_cube), cfg.open_width_m, None))
        for label, boxes, opening, carry in checks:
            points = plan.moves[label]
            if not points:
                continue
            key = (id(plan.lift_qs), label) if label in ("approach", "descend", "lift") else None
            if key is not None and key in pick_checks:
                failure = pick_checks[key]
            else:
                failure = self._check_move(label, starts[label], points, boxes, opening, carry,
                                           table_z)
                if key is not None:
                    pick_checks[key] = failure
            if failure is not None:
                return failure
        return None

    def _segments(self, plan: _Plan, q0, request: PickRequest) -> list[Segment]:
        cfg = self.config
        close_width = max(0.0, request.cube_size_m - CLOSE_SQUEEZE_M)
        ends = {"approach": plan.lift_qs[-1], "descend": plan.lift_qs[0],
                "lift": plan.lift_qs[-1], "transfer": plan.transfer_qs[-1],
                "lower": plan.lower_qs[-1], "retreat": plan.lower_qs[0]}
        starts = {"approach": q0, "descend": plan.lift_qs[-1], "lift": plan.lift_qs[0],
                  "transfer": plan.lift_qs[-1], "lower": plan.transfer_qs[-1],
                  "retreat": plan.lower_qs[-1]}
        notes = {"descend": plan.grasp_note, "lift": plan.grasp_note,
                 "transfer": "; ".join(n for n in (plan.grasp_note, plan.place_note) if n),
                 "lower": plan.place_note, "retreat": plan.place_note}

        def move(label):
            return self._move(label, plan.moves[label], starts[label], ends[label],
                              notes.get(label, ""))

        def gripper(label, opening, previous, q):
            duration = GRIPPER_SETTLE_S + abs(opening - previous) / GRIPPER_SPEED_M_S
            return Segment("gripper", label, opening_m=float(opening), duration_s=duration, q_end=q)

        return [move("approach"),
                gripper("open", cfg.open_width_m, GRIPPER_OPENING_MAX_M, ends["approach"]),
                move("descend"),
                gripper("close", close_width, cfg.open_width_m, ends["descend"]),
                move("lift"),
                move("transfer"),
                move("lower"),
                gripper("open", cfg.open_width_m, request.cube_size_m, ends["lower"]),
                move("retreat")]

    def _move(self, label, points, q_start, q_end, note: str = "") -> Segment:
        """A "move" Segment, validated the way robot_node validates (tolerance 0)."""
        points = tuple(points)
        if points:
            # Never fails for the planner's own output; a failure here is a bug in this module.
            Trajectory.build(points, q_start, self.validation_limits, tolerance=0.0)
        duration = points[-1].time_s if points else 0.0
        return Segment("move", label, points, duration_s=float(duration), q_end=q_end, note=note)

    # ------------------------------------------------------------------ collisions
    @staticmethod
    def _without_cube(obstacles: Obstacles, cube: np.ndarray, half: float) -> Obstacles:
        """The obstacles without any cube whose centre lies within half a cube of ``cube``."""
        centers = obstacles.cube_centers_m
        if centers.shape[0] == 0:
            return obstacles
        keep = np.linalg.norm(centers - cube, axis=1) >= half
        return Obstacles(centers[keep], obstacles.cube_yaws_rad[keep], obstacles.cube_size_m,
                         obstacles.boxes, obstacles.table_z_m)

    @staticmethod
    def _static_boxes(obstacles: Obstacles, target_box: BoxObstacle | None) -> _Boxes:
        """Oriented boxes of the obstacles: cubes; the target box as floor and walls, every
        other box solid up to its wall height."""
        boxes = _Boxes.empty()
        half = 0.5 * obstacles.cube_size_m
        for center, yaw in zip(obstacles.cube_centers_m, obstacles.cube_yaws_rad):
            boxes.add(center, _rot_z(float(yaw)), (half, half, half), f"the cube at {_xyz(center)}")
        for box in obstacles.boxes:
            R = _rot_z(box.yaw_rad)
            sx, sy = box.inner_size_m
            t, h = box.wall_thickness_m, box.wall_height_m
            base = np.array((box.center_xy_m[0], box.center_xy_m[1], box.base_z_m))
            where = _xyz(box.center_xy_m)
            if box is not target_box:
                boxes.add(base + (0.0, 0.0, 0.5 * h), R, (0.5 * sx + t, 0.5 * sy + t, 0.5 * h),
                          f"the box at {where}")
                continue
            parts = [((0.0, 0.0, 0.5 * box.floor_thickness_m),
                      (0.5 * sx + t, 0.5 * sy + t, 0.5 * box.floor_thickness_m), "floor")]
            for sign in (1.0, -1.0):
                parts.append(((sign * 0.5 * (sx + t), 0.0, 0.5 * h),
                              (0.5 * t, 0.5 * sy + t, 0.5 * h), "wall"))
                parts.append(((0.0, sign * 0.5 * (sy + t), 0.5 * h),
                              (0.5 * sx, 0.5 * t, 0.5 * h), "wall"))
            for local, half_size, what in parts:
                if min(half_size) <= 0.0:
                    continue
                boxes.add(base + R @ np.array(local), R, half_size,
                          f"the {what} of the box at {where}")
        return boxes

    def _sample_move(self, q_start, points) -> tuple[np.ndarray, np.ndarray]:
        """Times [s] and joint positions, shapes (S,) and (S, 6), along a move, the TCP
        travelling at most about COLLISION_STEP_M between samples."""
        trajectory = Trajectory.build(points, q_start, self.validation_limits, tolerance=0.0)
        times = [0.0]
        previous_t, previous_q = 0.0, np.asarray(q_start, float)
        for point in points:
            step = float(np.max(np.abs(point.positions_rad - previous_q)))
            n = max(1, int(math.ceil(step * COLLISION_LEVER_ARM_M / COLLISION_STEP_M)))
            times.extend(previous_t + (point.time_s - previous_t) * (k / n)
                         for k in range(1, n + 1))
            previous_t, previous_q = point.time_s, point.positions_rad
        times_arr = np.array(times)
        return times_arr, _sample_positions(trajectory, times_arr)

    def _check_move(self, label, q_start, points, boxes: _Boxes, opening_m: float,
                    carried, table_z: float) -> _Failure | None:
        """Collision checks of one move (module docstring); the first failure or None.

        boxes: the obstacles; opening_m: the gripper opening [m]; carried: None or
        (T_tcp_cube, half size [m]) of the cube in the fingers; table_z: the table top [m].
        """
        times, qs = self._sample_move(q_start, points)
        frames = self._fk_frames(qs)
        T_tcp = frames["tcp"]
        for name in ("elbow", "wrist centre"):
            low = frames[name][:, 2] < table_z + ARM_TABLE_CLEARANCE_M
            if np.any(low):
                k = int(np.argmax(low))
                return _Failure(label, f"{label}: the {name} would come within "
                                       f"{ARM_TABLE_CLEARANCE_M} m of the table at "
                                       f"{_xyz(frames[name][k])}, t = {times[k]:.2f} s")
        if label == "approach":
            floor = min(T_tcp[0, 2, 3], T_tcp[-1, 2, 3]) - APPROACH_SAG_M
            sag = T_tcp[:, 2, 3] < floor
            if np.any(sag):
                k = int(np.argmax(sag))
                return _Failure(label, f"approach: the TCP would dip to {T_tcp[k, 2, 3]:.3f} m at "
                                       f"{_xyz(T_tcp[k, :3, 3])} (t = {times[k]:.2f} s), more than "
                                       f"{APPROACH_SAG_M} m below its start and end")
        parts = _gripper_parts(opening_m)
        if carried is not None:
            T_tcp_cube, half = carried
            shrunk = half - CARRIED_CUBE_SHRINK_M
            parts.append((T_tcp_cube, (shrunk, shrunk, shrunk), "carried cube"))
        S, M, K = qs.shape[0], len(parts), len(boxes.names)
        part_T = np.array([p[0] for p in parts])                        # (M, 4, 4)
        part_half = np.array([p[1] for p in parts], dtype=float)        # (M, 3)
        world = np.einsum("sij,mjk->smik", T_tcp, part_T)               # (S, M, 4, 4)
        centers = world[:, :, :3, 3]
        rotations = world[:, :, :3, :3]
        # the table: the lowest corner of every part
        lowest = centers[:, :, 2] - np.einsum("smj,mj->sm", np.abs(rotations[:, :, 2, :]),
                                              part_half)
        under = lowest < table_z
        if np.any(under):
            s, m = np.unravel_index(int(np.argmax(under)), under.shape)
            return _Failure(label, f"{label}: the {parts[m][2]} would touch the table (lowest "
                                   f"point z = {lowest[s, m]:.4f} m) with the TCP at "
                                   f"{_xyz(T_tcp[s, :3, 3])}, t = {times[s]:.2f} s")
        if K == 0:
            return None
        link_centers, link_rotations, link_halves = _link_boxes(frames)
        names = [p[2] for p in parts] + [link[3] for link in ARM_LINKS]
        centers = np.concatenate([centers, link_centers], axis=1)
        rotations = np.concatenate([rotations, link_rotations], axis=1)
        part_half = np.concatenate([part_half, link_halves], axis=0)
        # broad phase: only pairs whose bounding spheres overlap go to the separating-axis test
        radius_a = np.linalg.norm(part_half, axis=1)
        radius_b = np.linalg.norm(boxes.halves, axis=1)
        distance = np.linalg.norm(centers[:, :, None, :] - boxes.centers[None, None], axis=3)
        near = distance < radius_a[None, :, None] + radius_b[None, None, :]
        s_i, m_i, k_i = np.nonzero(near)
        if s_i.size == 0:
            return None
        hit = ~_obb_separated(centers[s_i, m_i], rotations[s_i, m_i], part_half[m_i],
                              boxes.centers[k_i], boxes.rotations[k_i], boxes.halves[k_i])
        if not np.any(hit):
            return None
        first = int(np.argmax(hit))     # np.nonzero is in (s, m, k) order: the earliest sample
        s, m, k = int(s_i[first]), int(m_i[first]), int(k_i[first])
        return _Failure(label, f"{label}: the {names[m]} would hit {boxes.names[k]} with the "
                               f"TCP at {_xyz(T_tcp[s, :3, 3])}, t = {times[s]:.2f} s",
                        names[m], boxes.names[k])

    # ------------------------------------------------------------------ kinematics helpers
    def _fk_frames(self, qs: np.ndarray) -> dict[str, np.ndarray]:
        """Batched forward kinematics, qs shape (S, 6): {"tcp": (S, 4, 4), "elbow": (S, 3),
        "wrist centre": (S, 3), "flange": (S, 3)} in base_link (DH frames 2, 4 and 6 of the
        kinematics)."""
        d, a, alpha, offset = self._dh
        S = qs.shape[0]
        T = np.broadcast_to(np.eye(4), (S, 4, 4)).copy()
        origins = []
        for i in range(6):
            theta = qs[:, i] + offset[i]
            ct, st = np.cos(theta), np.sin(theta)
            ca, sa = math.cos(alpha[i]), math.sin(alpha[i])
            link = np.zeros((S, 4, 4))
            link[:, 0, 0], link[:, 0, 1], link[:, 0, 2] = ct, -st * ca, st * sa
            link[:, 1, 0], link[:, 1, 1], link[:, 1, 2] = st, ct * ca, -ct * sa
            link[:, 0, 3], link[:, 1, 3] = a[i] * ct, a[i] * st
            link[:, 2, 1], link[:, 2, 2], link[:, 2, 3] = sa, ca, d[i]
            link[:, 3, 3] = 1.0
            T = T @ link
            origins.append(T[:, :3, 3].copy())
        return {"tcp": T @ self._T_flange_tcp, "elbow": origins[1], "wrist centre": origins[3],
                "flange": origins[5]}

    def _joint_vector(self, q, name: str) -> np.ndarray:
        try:
            vector = np.array(q, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be 6 joint positions [rad], got {q!r}") from None
        if vector.shape != (6,) or not np.all(np.isfinite(vector)):
            raise ValueError(f"{name} must be 6 finite joint positions [rad], got {q!r}")
        return vector
