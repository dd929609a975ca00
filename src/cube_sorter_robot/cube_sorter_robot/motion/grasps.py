"""Which grasp of a cube to use: every grasp the gripper has, checked by the motion planner's
full collision model, the first that fits (:func:`plan_any_grasp`). No ROS.

A parallel gripper can take a cube by either pair of opposite faces (the *axis*: the request's
finger yaw, or a quarter turn from it; the place turns with it, so the cube lands as square in
its box), from either side (finger yaw and yaw + pi: the planner tries both itself), with the
fingers open more or less wide, and with the tool pointing down or tilted about the finger
axis. A cube 5 to 15 mm outside a box wall leaves no room for a finger between it and the
wall: it is taken across the other axis (the fingers along the wall), and where it stands
turned to the wall, the fingers' outer corners come nearer the wall the wider they open, so a
narrower opening fits where the wide one does not; and where no opening or tilt fits, the pads
can close off the middle of the faces (``grasp_offset_m``, either way across the finger axis, as
far as the pads stay on the faces but for 2 mm), which moves the fingers' corners that far along the
wall or away from a cube beside.

The order (the first collision-free motion wins; each try is one
``MotionPlanner.plan_pick_and_place``, which checks approach, descent, lift, transfer, lower and
retreat against the cubes, the boxes' walls and floors, the refused cubes and the table):
    for each tilt of ``(0,) + CLEARING_TILTS_RAD`` (0: pointing down wherever reachable),
    for each opening of :func:`openings` (``open_width_m``, ``narrow_open_width_m``, then
    :func:`tightest_open_width_m`), widest first,
    for each axis, the request's first;
then, pointing down, for each opening, for each axis, the pads off the middle by
:func:`grasp_offsets` (the pads whole on the faces, then 2 mm beyond; +d, then -d each).
A try is left out when an earlier one says it cannot help: for an axis whose grasp is out of
reach, nothing else on that axis (a place out of reach, or the forearm or the wrist in the
way, ends the search: no other grasp changes those); a narrower opening only after a finger was in the way; a tilt
only after the gripper itself (a finger or the palm) was in the way on the way to the cube; an
offset only on an axis where a finger was in the way. A cube is ungraspable only when no try
fits.

Lengths [m], angles [rad] (module docstring of ``cube_sorter_robot.motion``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cube_sorter_robot.motion.collision import ARM_LINKS, GRIPPER_CLEARANCE_M, _gripper_parts, overlaps
from cube_sorter_robot.motion.obstacles import static_boxes, without_cube
from cube_sorter_robot.motion.paths import grasp_options, grasp_tilt_level
from cube_sorter_robot.motion.types import (MotionConfig, PickRequest, Segment, Unreachable, _xyz,
                                            PAD_OVERHANG_MAX_M, grasp_offset_limit_m, grasp_point)
from cube_sorter_robot.transforms import make_T

#: The detector's pose error allowed for at the tightest opening, per side [m], on top of the
#: collision model's ``GRIPPER_CLEARANCE_M`` (measured in simulation: xy error p95 0.09 mm, see
#: the README's detector figures; on a real cell with a worse calibration raise it).
GRASP_POSE_MARGIN_M = 0.001
#: Tilts [rad] about the finger axis tried when no grasp pointing down fits (the pads stay flat
#: on the faces; the fingers and the palm lean away from what is beside the cube).
CLEARING_TILTS_RAD = (0.15, 0.30)
#: The phases of a pick-and-place on the way to the cube: a tilted grasp can change those.
PICK_PHASES = ("approach", "descend", "grasp", "lift")
#: The arm's links (``collision.ARM_LINKS``): the tool pointing down, their way does not depend
#: on the finger yaw or the opening (the wrist centre stands above the TCP), so a collision of
#: theirs ends the search.
ARM_PARTS = tuple(link[3] for link in ARM_LINKS)
#: The quarter turn to the other axis of the cube's faces [rad].
OTHER_AXIS_RAD = 0.5 * math.pi


@dataclass(frozen=True)
class GraspChoice:
    """One grasp: ``axis_turn_rad`` (0: the request's finger axis; OTHER_AXIS_RAD: the other),
    the opening ``open_width_m`` [m], the tilt about the finger axis ``tilt_rad`` [rad] and the
    pads' offset from the middle of the faces ``offset_m`` [m] (``PickRequest.grasp_offset_m``)."""

    axis_turn_rad: float
    open_width_m: float
    tilt_rad: float = 0.0
    offset_m: float = 0.0

    def describe(self) -> str:
        """E.g. ``"the other finger axis, fingers open 50 mm, tilted 0.15 rad"``."""
        axis = "the planner's finger axis" if self.axis_turn_rad == 0.0 else "the other finger axis"
        tilt = f", tilted {self.tilt_rad:.2f} rad about the finger axis" if self.tilt_rad else ""
        offset = (f", the pads {self.offset_m * 1000:+.0f} mm off the middle of the faces"
                  if self.offset_m else "")
        return f"{axis}, fingers open {self.open_width_m * 1000:.0f} mm{tilt}{offset}"

    def request(self, request: PickRequest) -> PickRequest:
        """``request`` with this grasp (finger and place yaw turned, opening, tilt)."""
        return replace(request, finger_yaw_rad=request.finger_yaw_rad + self.axis_turn_rad,
                       place_finger_yaw_rad=request.place_finger_yaw_rad + self.axis_turn_rad,
                       open_width_m=self.open_width_m, grasp_tilt_rad=self.tilt_rad,
                       grasp_offset_m=self.offset_m)


@dataclass(frozen=True)
class GraspPlan:
    """The motion found (``segments``), the grasp it uses, and ``description`` for the report:
    the grasp, why the first choice was not used (if it was not), and the segments' notes."""

    segments: list[Segment]
    choice: GraspChoice
    description: str
    tries: int


def tightest_open_width_m(cube_size_m: float) -> float:
    """The narrowest opening tried [m]: the cube, the collision model's clearance and the pose
    margin on each side (``cube + 2 * (GRIPPER_CLEARANCE_M + GRASP_POSE_MARGIN_M)``)."""
    return float(cube_size_m) + 2.0 * (GRIPPER_CLEARANCE_M + GRASP_POSE_MARGIN_M)


def openings(config: MotionConfig, cube_size_m: float) -> tuple[float, ...]:
    """The openings [m] tried, widest first: ``config.open_width_m``, its
    ``narrow_open_width_m`` and :func:`tightest_open_width_m`, each narrower than the one
    before and none narrower than the tightest."""
    tightest = tightest_open_width_m(cube_size_m)
    result: list[float] = []
    for width in (config.open_width_m, config.narrow_open_width_m, tightest):
        if width is None or width < tightest - 1e-9:
            continue
        if not result or width < result[-1] - 1e-9:
            result.append(float(width))
    return tuple(result)


def grasp_offsets(cube_size_m: float) -> tuple[float, ...]:
    """The pads' offsets [m] from the middle of the faces tried after every centred grasp: the
    pads whole on the faces (d = half the cube less half a pad), then as far as
    ``grasp_offset_limit_m``, each ``+d, -d`` (the least that fits keeps the most pad on the
    face; the farther one where the nearer leaves a corner on the wall). None for a cube not
    wider than a pad."""
    limit = grasp_offset_limit_m(cube_size_m)
    whole = max(0.0, limit - PAD_OVERHANG_MAX_M)
    result: list[float] = []
    for d in (whole, limit):
        if d > 1e-4 and d not in result:
            result += [d, -d]
    return tuple(result)


def grasp_choices(config: MotionConfig, cube_size_m: float) -> list[GraspChoice]:
    """Every grasp in the order tried (module docstring)."""
    widths = openings(config, cube_size_m)
    centred = [GraspChoice(turn, width, tilt)
               for tilt in (0.0,) + CLEARING_TILTS_RAD
               for width in widths
               for turn in (0.0, OTHER_AXIS_RAD)]
    return centred + [GraspChoice(turn, width, 0.0, offset)
                      for width in widths
                      for turn in (0.0, OTHER_AXIS_RAD)
                      for offset in grasp_offsets(cube_size_m)]


def gripper_in_the_way(error: Unreachable) -> bool:
    """The motion failed because a finger or the palm (not an arm link, not the carried cube) hit something."""
    return "finger" in error.part or "palm" in error.part


def plan_any_grasp(planner, request: PickRequest, q_start, obstacles=None) -> GraspPlan:
    """The pick-and-place of ``request`` with the first grasp that fits (module docstring).

    Args:
        planner: a ``MotionPlanner``; request: the cube and its place, with the first choice of
            finger axis; q_start [rad]: where the arm is; obstacles: overrides the planner's.

    Raises:
        ValueError: a malformed request (from the planner).
        Unreachable: no grasp fits. A try blocked by a cube is raised before the others (the
            motion may exist once that cube has moved; one blocked only at the place first:
            the cube can be taken and set down elsewhere), otherwise the first try's failure;
            the message says how many grasps were tried.
    """
    if not isinstance(request, PickRequest):
        raise ValueError(f"request must be a PickRequest, got {type(request).__name__}")
    choices = grasp_choices(planner.config, request.cube_size_m)
    failures: list[tuple[GraspChoice, Unreachable]] = []
    dead_axes: set[float] = set()
    no_narrower: set[tuple[float, float]] = set()     # (axis, tilt): a narrower opening cannot help
    no_tilt: set[float] = set()                       # axes a tilt cannot help
    finger_hit: set[float] = set()                    # axes where a finger was in the way
    for choice in choices:
        turn = choice.axis_turn_rad
        if choice.offset_m:
            if turn in dead_axes or turn not in finger_hit:
                continue
        elif turn in dead_axes or (turn, choice.tilt_rad) in no_narrower:
            continue
        if choice.tilt_rad and turn in no_tilt:
            continue
        try:
            hit = _hit_at_the_grasp(planner, choice.request(request), obstacles)
            if hit is not None:
                raise hit
            extra = () if obstacles is None else (obstacles,)
            segments = planner.plan_pick_and_place(choice.request(request), q_start, *extra)
        except Unreachable as error:
            failures.append((choice, error))
            if (error.out_of_reach and error.phase == "place") or error.part in ARM_PARTS:
                break                   # no other grasp brings the cube there, or moves the arm
            if error.out_of_reach and error.phase == "grasp":
                dead_axes.add(turn)
            if "finger" not in error.part:
                no_narrower.add((turn, choice.tilt_rad))
            elif choice.tilt_rad == 0.0:
                finger_hit.add(turn)
            if choice.tilt_rad == 0.0 and not (error.phase in PICK_PHASES and gripper_in_the_way(error)):
                no_tilt.add(turn)
            continue
        description = choice.describe()
        if failures:
            first_choice, first_error = failures[0]
            description += f" (the first choice, {first_choice.describe()}: {first_error})"
        notes = sorted({s.note for s in segments if s.note})
        return GraspPlan(segments, choice, "; ".join([description, *notes]), len(failures) + 1)
    raise _the_failure(failures)


def _the_failure(failures: list[tuple[GraspChoice, Unreachable]]) -> Unreachable:
    """The failure to report when no grasp fits (``plan_any_grasp``'s Raises)."""
    if not failures:
        return Unreachable("grasp: no grasp to try", "grasp")
    blocked = [f for f in failures if f[1].blocked_by_cube]
    at_place = [f for f in blocked if f[1].phase not in PICK_PHASES]
    choice, error = (at_place or blocked or failures)[0]
    message = (f"{error} (with {choice.describe()}; every grasp collides or is out of reach: "
               f"{len(failures)} tried)")
    return Unreachable(message, error.phase, error.part, error.obstacle, error.obstacle_kind,
                       error.out_of_reach)


def _hit_at_the_grasp(planner, request: PickRequest, obstacles) -> Unreachable | None:
    """The descent's failure when the gripper, open to ``request.open_width_m``, collides at
    the grasp pose itself with every orientation the planner would try for ``request``
    (pointing down and the tilts for reach; or the request's tilt): then no configuration of
    the arm can help, and the planner need not be asked. The same obstacles and gripper boxes
    as the planner's descent check; None when some orientation is clear."""
    cfg = planner.config
    obstacles = planner.obstacles if obstacles is None else obstacles
    cube = np.array(request.cube_center_m)
    place = request.place_center_m
    target_box = next((b for b in obstacles.boxes if b.contains_xy(place[0], place[1])), None)
    boxes = static_boxes(without_cube(obstacles, cube, 0.5 * request.cube_size_m), target_box)
    if not boxes.names:
        return None
    if request.grasp_tilt_rad:
        rotations = [R for R, _ in grasp_tilt_level(request.finger_yaw_rad, request.grasp_tilt_rad)]
    else:
        rotations = [R for level in grasp_options(request.finger_yaw_rad, cfg.max_tilt_rad) for R, _ in level]
    tcp = grasp_point(request, cfg.grasp_height_offset_m)
    parts = _gripper_parts(request.open_width_m)
    first = None
    for R in rotations:
        T_tcp = make_T(R, tcp)
        hits = overlaps([(T_tcp @ T_part, half) for T_part, half, _ in parts], boxes)
        parts_hit = np.flatnonzero(hits.any(axis=1))
        if parts_hit.size == 0:
            return None
        i = int(parts_hit[0])
        boxes_hit = np.flatnonzero(hits[i])                # a wall rather than the floor under it
        k = int(next((j for j in boxes_hit if "floor" not in boxes.names[j]), boxes_hit[0]))
        first = first or (parts[i][2], boxes.names[k], boxes.kinds[k])
    name, obstacle, kind = first
    return Unreachable(f"descend: the {name} would hit {obstacle} at the grasp (the TCP at {_xyz(tcp)}), "
                       "with every orientation tried", "descend", name, obstacle, kind)
