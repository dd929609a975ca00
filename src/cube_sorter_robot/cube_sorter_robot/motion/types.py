"""What the motion planner is asked and answers: ``PickRequest`` (one cube to move),
``MotionConfig`` (how), ``Segment`` (one step of the answer), ``Unreachable`` (no answer) and
the gripper constants the segments use. No ROS.

Lengths [m], angles [rad], times [s], positions in ``base_link`` (module docstring of
``cube_sorter_robot.motion``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cube_sorter_robot.limits import GRIPPER_OPENING_MAX_M
from cube_sorter_robot.mjcf import PAD_WIDTH_M
from cube_sorter_robot.trajectory import TrajectoryPoint

#: The gripper closes to ``cube_size - CLOSE_SQUEEZE_M`` [m], so it squeezes the cube.
CLOSE_SQUEEZE_M = 0.01
#: An opening within this [m] of ``expected_grip_width_m`` means a cube is held.
GRIP_WIDTH_TOLERANCE_M = 0.004
#: A gripper segment's planned duration: ``GRIPPER_ESTIMATE_BASE_S + |change of opening| / GRIPPER_SPEED_M_S``
#: (an estimate for the timeline; when a command is done is robot_client.GRIPPER_SETTLE_S's rule).
GRIPPER_SPEED_M_S = 0.25
GRIPPER_ESTIMATE_BASE_S = 0.08
#: With ``MotionConfig.blend_carry``: a corner of the carry (lift to transfer, transfer to lower) is
#: rounded over at most this many waypoints on either side (``cartesian_step_m`` apart; fewer on a
#: short segment: at most half the lift's, the lower's or the transfer's).
BLEND_WAYPOINTS = 3

#: Path failures are reported by how far the candidate got.
_PHASE_ORDER = ("grasp", "lift", "transfer", "lower")


#: Unreachable.obstacle_kind of a collision with a cube, and with a box.
OBSTACLE_CUBE = "cube"
OBSTACLE_BOX = "box"


class Unreachable(ValueError):
    """No motion exists for a request; the message says which phase and why.

    Attributes:
        phase: ``"grasp"``, ``"descend"``, ``"lift"``, ``"place"``, ``"transfer"``,
            ``"lower"``, ``"retreat"``, ``"approach"``, ``"photo"`` or a move's label.
        part: for a collision, what of the gripper or arm would hit (e.g. ``"finger on TCP
            +x"``, ``"forearm"``); "" otherwise.
        obstacle: for a collision, what it would hit (e.g. ``"the cube at (x, y, z)"``,
            ``"the wall of the box at (x, y)"``); "" otherwise.
        obstacle_kind: for a collision, ``OBSTACLE_CUBE`` (a cube: seen, to pick or just
            placed) or ``OBSTACLE_BOX`` (a box, its floor or a wall); "" otherwise.
        out_of_reach: no joint configuration reaches a pose the motion needs (no IK solution).
    """

    def __init__(self, message: str, phase: str = "", part: str = "", obstacle: str = "",
                 obstacle_kind: str = "", out_of_reach: bool = False) -> None:
        super().__init__(message)
        self.phase = phase
        self.part = part
        self.obstacle = obstacle
        self.obstacle_kind = obstacle_kind
        self.out_of_reach = out_of_reach

    @property
    def blocked_by_cube(self) -> bool:
        """A collision with a cube: the motion may exist once that cube has moved."""
        return self.obstacle_kind == OBSTACLE_CUBE


@dataclass
class _Failure:
    """Why one candidate motion failed (a path that breaks off, a collision): the phase, the
    message and, for a collision, the part of the gripper or arm and what it would hit."""

    phase: str
    message: str
    part: str = ""
    obstacle: str = ""
    obstacle_kind: str = ""
    out_of_reach: bool = False

    def error(self, message: str | None = None) -> "Unreachable":
        """The Unreachable that reports this failure (with ``message`` instead of its own)."""
        return Unreachable(self.message if message is None else message, self.phase, self.part, self.obstacle,
                           self.obstacle_kind, self.out_of_reach)

    @property
    def rank(self) -> int:
        """How far along the pick-and-place (``_PHASE_ORDER``) the failure came."""
        return _PHASE_ORDER.index(self.phase) if self.phase in _PHASE_ORDER else len(_PHASE_ORDER)


def _finite(value) -> bool:
    """Whether ``value`` is a finite number."""
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _finite_floats(value, count: int | None = None) -> tuple[float, ...] | None:
    """``value`` (an iterable of numbers) as a tuple of finite floats, or None when it is not
    one, or has not ``count`` entries (given) or at least one (``count`` None)."""
    try:
        values = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        return None
    if not values or (count is not None and len(values) != count):
        return None
    return values if all(math.isfinite(v) for v in values) else None


#: How far [m] a pad may reach beyond the edge of a face at a grasp off the middle of the faces
#: (20 of a 22 mm pad on the face; the cube is held by friction on that).
PAD_OVERHANG_MAX_M = 0.002


def grasp_offset_limit_m(cube_size_m: float) -> float:
    """The largest ``PickRequest.grasp_offset_m`` [m] for a cube of ``cube_size_m`` [m]: the
    pads (``mjcf.PAD_WIDTH_M`` wide) on its faces but for ``PAD_OVERHANG_MAX_M`` (0 for a cube
    narrower than a pad)."""
    if cube_size_m <= PAD_WIDTH_M:
        return 0.0
    return 0.5 * (float(cube_size_m) - PAD_WIDTH_M) + PAD_OVERHANG_MAX_M


def grasp_point(request, height_offset_m: float) -> np.ndarray:
    """The TCP at the grasp of ``request`` [m], shape (3,): the cube's centre, ``height_offset_m``
    up and ``request.grasp_offset_m`` across the finger axis (toward finger yaw + pi/2)."""
    yaw = request.finger_yaw_rad
    d = request.grasp_offset_m
    return np.array(request.cube_center_m) + np.array((-d * math.sin(yaw), d * math.cos(yaw), height_offset_m))


def _xyz(p) -> str:
    """A position [m] for a message: ``"(0.450, 0.000, 0.020)"``."""
    return "(" + ", ".join(f"{float(v):.3f}" for v in p) + ")"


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
    blend_carry: the lift, the transfer and the lower as one move that does not stop at their
        corners (``"lift+transfer+lower"``: seven segments instead of nine), each corner rounded
        over ``BLEND_WAYPOINTS`` waypoints either side in joint space, collision-checked with the
        carried cube; where that collides, or is no faster, the three moves as planned. False: the
        three moves, each from rest to rest (the library's default; the coordinator turns it on).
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
    blend_carry: bool = False

    def __post_init__(self) -> None:
        for name in ("speed_scale", "approach_clearance_m", "grasp_height_offset_m",
                     "open_width_m", "place_release_height_m", "cartesian_step_m",
                     "max_tilt_rad"):
            if not _finite(getattr(self, name)):
                raise ValueError(f"MotionConfig.{name} must be a finite number, got "
                                 f"{getattr(self, name)!r}")
        if not isinstance(self.blend_carry, bool):
            raise ValueError(f"MotionConfig.blend_carry must be True or False, got {self.blend_carry!r}")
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
        photo = _finite_floats(self.photo_joint1_rad)
        if photo is None:
            raise ValueError("MotionConfig.photo_joint1_rad must be one or more finite joint 1 "
                             f"angles [rad], got {self.photo_joint1_rad!r}")
        object.__setattr__(self, "photo_joint1_rad", photo)
        if self.photo_tuck_rad is not None:
            tuck = _finite_floats(self.photo_tuck_rad, 3)
            if tuck is None:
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


def with_dwell(move: Segment, q_start_rad, dwell_s: float) -> Segment:
    """``move`` held at its start ``q_start_rad`` [rad] for ``dwell_s`` [s] first (a point at
    ``dwell_s`` where it starts, at rest), then as planned: e.g. the retreat that waits for the
    fingers to leave a released cube's faces while the gripper opens."""
    if move.kind != "move" or not move.points or dwell_s <= 0.0:
        raise ValueError(f"with_dwell needs a move with points and a dwell > 0, got {move.kind} {move.label!r}, "
                         f"{dwell_s} s")
    hold = TrajectoryPoint(dwell_s, np.array(q_start_rad, dtype=float), np.zeros(6))
    shifted = tuple(TrajectoryPoint(p.time_s + dwell_s, p.positions_rad, p.velocities_rad_s) for p in move.points)
    return Segment("move", move.label, (hold,) + shifted, duration_s=move.duration_s + dwell_s, q_end=move.q_end,
                   note=move.note)


def join_moves(first: Segment, second: Segment) -> Segment:
    """One move that runs ``first`` and then ``second``, as one trajectory: the same points, the
    second's times after the first's last point (where the arm is at rest, as the first ends), so
    the arm stops there exactly as before, but no command waits for a status in between.
    ``second`` may be empty (no points: it has nothing to do). Labels and notes are joined with
    "+" ("approach+descend")."""
    if first.kind != "move" or second.kind != "move":
        raise ValueError(f"join_moves joins moves, got {first.kind} {first.label!r} and {second.kind} {second.label!r}")
    if first.points and first.points[-1].velocities_rad_s is not None \
            and np.any(first.points[-1].velocities_rad_s != 0.0):
        raise ValueError(f"join_moves: {first.label!r} does not end at rest")
    shifted = tuple(TrajectoryPoint(p.time_s + first.duration_s, p.positions_rad, p.velocities_rad_s)
                    for p in second.points)
    note = "; ".join(n for n in (first.note, second.note) if n)
    return Segment("move", f"{first.label}+{second.label}", first.points + shifted,
                   duration_s=first.duration_s + second.duration_s, q_end=second.q_end, note=note)


@dataclass(frozen=True)
class PickRequest:
    """One cube to move. Positions [m] in base_link, yaws [rad] about base z.

    cube_center_m: centre of the cube to pick.
    finger_yaw_rad: direction the fingers close along at the pick (a cube face normal).
    place_center_m: where the cube centre ends, resting (z: on the box floor or the pile).
    place_finger_yaw_rad: direction the fingers close along at the place.
    transfer_center_z_m: z of the carried cube's centre during the horizontal transfer.
    cube_size_m: the cube edge.
    open_width_m: the finger opening for this motion (approach, descent, release), wider than
        the cube; ``None``: ``MotionConfig.open_width_m``, then its ``narrow_open_width_m``.
    grasp_tilt_rad: 0: the grasp points down where it can (tilted only where that is out of
        reach); t > 0: the grasp tilts t [rad] about the finger axis, either way (the pads stay
        flat on the faces), to lean the fingers or the palm away from an obstacle.
    grasp_offset_m: 0: the pads close on the middle of the faces; d != 0: the TCP stands d [m]
        from the cube's centre horizontally, across the finger axis (toward finger yaw + pi/2),
        the pads off the middle of the faces, to keep the fingers' outer corners away from a
        wall or a cube beside (the cube is carried so and set down in its place all the same).
        At most ``grasp_offset_limit_m``: the pads stay on the faces but for 2 mm.
    """

    cube_center_m: tuple[float, float, float]
    finger_yaw_rad: float
    place_center_m: tuple[float, float, float]
    place_finger_yaw_rad: float
    transfer_center_z_m: float
    cube_size_m: float = 0.04
    open_width_m: float | None = None
    grasp_tilt_rad: float = 0.0
    grasp_offset_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("cube_center_m", "place_center_m"):
            value = getattr(self, name)
            xyz = _finite_floats(value, 3)
            if xyz is None:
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
        if self.open_width_m is not None:
            if not (_finite(self.open_width_m)
                    and self.cube_size_m < float(self.open_width_m) <= GRIPPER_OPENING_MAX_M):
                raise ValueError(f"PickRequest.open_width_m must be None or in (cube_size_m = "
                                 f"{self.cube_size_m}, {GRIPPER_OPENING_MAX_M}] m, got "
                                 f"{self.open_width_m!r}")
            object.__setattr__(self, "open_width_m", float(self.open_width_m))
        if not (_finite(self.grasp_tilt_rad) and 0.0 <= float(self.grasp_tilt_rad) < 0.5 * math.pi):
            raise ValueError(f"PickRequest.grasp_tilt_rad must be in [0, pi/2) rad, got "
                             f"{self.grasp_tilt_rad!r}")
        object.__setattr__(self, "grasp_tilt_rad", float(self.grasp_tilt_rad))
        limit = grasp_offset_limit_m(self.cube_size_m)
        if not (_finite(self.grasp_offset_m) and abs(float(self.grasp_offset_m)) <= limit + 1e-9):
            raise ValueError(f"PickRequest.grasp_offset_m must be within +-{limit:.4f} m (the pads, "
                             f"{PAD_WIDTH_M * 1000:.0f} mm wide, on the {self.cube_size_m * 1000:.0f} mm faces but "
                             f"for {PAD_OVERHANG_MAX_M * 1000:.0f} mm), got {self.grasp_offset_m!r}")
        object.__setattr__(self, "grasp_offset_m", float(self.grasp_offset_m))
        lowest = max(self.cube_center_m[2], self.place_center_m[2])
        if self.transfer_center_z_m < lowest:
            raise ValueError(f"PickRequest.transfer_center_z_m = {self.transfer_center_z_m} m is "
                             f"below the cube or the place (z {lowest} m); the cube is carried "
                             "above both")
