"""A push: the closed fingers slide one cube along the table (or along the top of the cube
below it) until a grasp fits it. No ROS.

When no grasp fits a cube (its neighbours stand 5 to 20 mm away on both face axes: no finger
goes down beside it), the coordinator asks :func:`plan_push` for a push and runs its segments;
the next photo says where the cube went. The cube moves only by contact and friction (the
physics simulates the push like any other motion).

The motion, one segment each (tool pointing down, fingers closed to ``PUSH_OPENING_M``)
    approach   joint-space move to above the start, at ``clear_z`` (above every cube near by);
    close      the fingers closed (they stay so: the pusher is the closed finger pair);
    descend    straight down beside the cube, the fingertips ``PUSH_TIP_ABOVE_BOTTOM_M`` above
               its bottom face, ``PUSH_STANDOFF_M`` from its face;
    push       straight and horizontal along the face normal, slowly (``PUSH_SPEED_SCALE``):
               the standoff, then the push distance;
    back       straight back ``PUSH_BACKOFF_M`` (the fingers leave the face);
    rise       straight up to ``clear_z``, or, where the photo move (``plan_photo``, which the
               coordinator runs next) would sweep into a cube from there, up above every cube.
    The Cartesian segments keep one IK branch (``paths.follow``); every IK solution of the
    pose at the bottom of the descent is tried, the nearest to the arm first.

What is pushed, how far (the physics behind the numbers)
    - A cube on the table (layer 0) up to ``PUSH_MAX_M``; the top of a 2-high stack (layer 1)
      up to ``PUSH_MAX_STACKED_M``, so that its centre stays 8 mm inside the face of the cube
      below (it rests on it; that cube stays: its friction on the table, 0.8 x 2 m g, is twice
      the push's 0.8 m g). Higher cubes are not pushed: the push's friction force on the cube
      below, at a height of 2 cubes or more above the next interface, tips the column
      (0.8 m g x 2 s > 3 m g x s/2): towers are unstacked first.
    - The fingertips touch the face from ``PUSH_TIP_ABOVE_BOTTOM_M`` above its bottom up (or
      from ``PUSH_TIP_HIGH_M``, when the palm would hit a 2-high neighbour otherwise): the contact
      spans 6 (14) to 40 mm, its middle about 23 (27) mm high, near s/(2 mu), the height above
      which a push tips a cube over instead of sliding it (20 mm on the table, mu 1.0; 25 mm on a
      cube, mu 0.8). In simulation (MuJoCo, scripted pushes of this module's motions) none tipped
      (none tilted by more than 1 deg, even with the tips 16 mm up): table cubes pushed 16 and
      8 mm moved 15.9 and 7.7 mm; the top of a 2-high stack pushed 8 mm moved 5 mm (the next
      photo sees the rest: a second push, or the shortfall below).
    - Only along a face normal (the finger face flat on the cube face), centred on the face or
      offset sideways by ``PUSH_LATERAL_OFFSETS_M`` (an offset push turns the cube a little;
      the photo after it sees by how much).
    - The closed finger pair (28 mm along TCP x, 22 mm along TCP y) is tried both ways round:
      TCP x along the push (deeper, narrower) and TCP y along it.
    - A chain push (``CHAIN_*``): a table cube pushed towards a lone table neighbour turned alike
      (face to face, within 6 deg) at most 20 mm ahead closes the gap and pushes it on; the pushed
      cube alone until they touch ("push"), then both ("push on"). Simulated: pushed 32 mm with a
      4.5 mm gap, the neighbour moved 27.2 mm (27.5 planned). A grasp must then fit either.
    - Two-row patches (a dense patch of two rows): every cube has at most two adjacent free faces,
      so no grasp fits any and a plain push from a free face goes into the patch. A chain push
      across the rows opens one: a corner cube (or any cube of a row whose outer face is free)
      pushed from its outer face closes the gap to the cube of the other row and pushes that one
      on, out of its row, until the fingers fit beside it (its row neighbours' faces 20 mm, a
      finger 11 mm and the clearance 3 mm from its centre: about 37 mm with the shortfall), so
      up to ``CHAIN_MAX_M`` for the pushed cube. That one is picked first (``grasp_center_m``);
      then the pushed cube, standing where it was, has its front and back faces free. Simulated
      (MuJoCo, this module's motions on stress scenes 2202, 2203, 2205): pushes of 40 to 52 mm
      with gaps of 3 to 13 mm; every cube ended within 0.3 to 0.9 mm of its planned place, turned
      at most 1.4 deg, none tilted. Only table cubes are chained, and only onto one that carries
      nothing (a short stack is unstacked first; a column of a 2-high stack: "Columns").
    - Columns (a dense patch of 2-high stacks, stress scenes 1002, 1006, 1037): where no push of the
      top itself fits (a 2x2 block of stacks 5 to 17 mm apart: each top has two adjacent free faces
      and may only move outwards), the column under it is pushed (``_column_push``): its bottom cube,
      from a free face, with the fingertips ``PUSH_TIP_HIGH_M`` up (the finger, 72.5 mm from tip to
      palm, covers the faces of both cubes; the palm, 86.5 mm up, 83.5 with the clearance, passes
      over the top at 80 mm: at ``PUSH_TIP_ABOVE_BOTTOM_M`` it would hit the top, which it overhangs
      by 17 to 53 mm), the top riding on it, alone (up to ``PUSH_MAX_M``) or chain-pushing the
      column (or table cube) ahead face to face (``CHAIN_*``, up to ``CHAIN_MAX_M``) out of its row,
      until a grasp fits a top (the partner's first). The collision model carries the top ahead of
      the fingers like the bottom (and the partner's top like the partner) and checks the palm
      against the top where the fingers meet the face. Simulated (MuJoCo, ``scripts/push_sim.py``
      on the block that stress scene 1037 leaves, every corner pushed, and once with two tops 3.4 and
      3.6 mm off their bottoms and turned 3 deg): pushes of 48 to 57 mm with gaps of 10 and
      16 mm; every cube within 0.3 to 1.7 mm of its planned place, each top 0.5 to 2.0 mm off where
      it stood on its bottom, turned at most 3.8 deg, none tilted by more than 0.05 deg; the other
      row untouched. Only 2-high columns (a taller one tips, as above).
    - Every cube a push moves ends where a tool-down grasp is within the joint limits
      (:func:`reachable`): a push never takes a cube out of reach (near the far edge of the reach
      it goes sideways instead of outwards).
    - Not tried: pressing the fingertips on the top face and dragging the cube by friction. In
      simulation it did not move the cube (0.3 to 0.5 mm of 8 with the tips 1 to 6 mm into the
      face): the metal fingers' friction (1.0) is no more than the cube's on the table (1.0) or on
      a cube (0.8) once the press adds to the load on both.

Checks (the collision model of ``cube_sorter_robot.motion``): first the closed gripper where the
descent ends and on the way down (:func:`_descent_blocked`, before any IK: in a dense patch most
candidates end there); the approach (the fingers as wide as
they may be; they close above the cube), the descent and the rise against every cube (the pushed
one where it stands before, and after the push) and box; the back-off (it starts touching the
pushed cube and leaves it) against the others; the push itself with the pushed cube carried ahead
of the fingers (the model's carried cube, but as large as the cube plus ``PUSH_PATH_CLEARANCE_M``),
so that its path keeps off every other cube and box (a chain push: both cubes). Afterwards a grasp
must fit the cube where it ends, and ``PUSH_SHORTFALL_M`` short of it (:func:`grasp_fits`: the
fingers at ``open_width_m`` or ``narrow_open_width_m`` and the palm, swept down to the grasp on
either face axis, and the fingers closed on the cube, touch no other cube or box). The least push
distance that passes wins; among equal ones the direction whose end is farthest from the other
cubes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cube_sorter_robot.motion.collision import (CARRIED_CUBE_SHRINK_M, FINGER_ROOT_Z_M, FINGER_THICKNESS_M,
                                                FINGER_TIP_Z_M, FINGER_WIDTH_M, GRIPPER_CLEARANCE_M, _gripper_parts,
                                                check_move, overlaps)
from cube_sorter_robot.motion.obstacles import Obstacles, _Boxes, static_boxes, without_cube
from cube_sorter_robot.motion.paths import _PathFailure, _rot_down, follow, line_poses
from cube_sorter_robot.motion.timing import reversed_timing, time_parameterize
from cube_sorter_robot.limits import GRIPPER_OPENING_MAX_M
from cube_sorter_robot.motion.types import OBSTACLE_CUBE, Segment, Unreachable, _Failure, _xyz
from cube_sorter_robot.trajectory import JointLimits, rest_to_rest
from cube_sorter_robot.transforms import make_T, rot_z

#: The finger opening while pushing [m]: closed, the two fingers side by side (the pads 2 mm apart:
#: pressed on each other they chatter, and the gripper never reads as settled).
PUSH_OPENING_M = 0.002
#: The fingertips this far above the pushed cube's bottom face [m] (below half its height), or,
#: where the palm would hit a taller neighbour so, PUSH_TIP_HIGH_M (the palm then clears a 2-high
#: neighbour of a table cube).
PUSH_TIP_ABOVE_BOTTOM_M = 0.006
PUSH_TIP_HIGH_M = 0.014
#: The fingers start this far from the face [m] before the push.
PUSH_STANDOFF_M = 0.005
#: After the push the fingers move back this far [m] before they rise.
PUSH_BACKOFF_M = 0.005
#: Push distances [m]: from PUSH_MIN_M in steps of PUSH_STEP_M up to the maximum for its layer.
PUSH_MIN_M = 0.008
PUSH_STEP_M = 0.004
PUSH_MAX_M = 0.036
PUSH_MAX_STACKED_M = 0.012
#: The highest layer pushed (0: on the table; 1: the top of a 2-high stack).
PUSH_MAX_LAYER = 1
#: Sideways offsets [m] of the fingers along the face, tried in this order.
PUSH_LATERAL_OFFSETS_M = (0.0, 0.006, -0.006, 0.010, -0.010)
#: The pushed cube's path keeps this far [m] from every other cube and box (the collision model
#: checks a carried cube CARRIED_CUBE_SHRINK_M smaller; a pushed one is checked this much larger
#: than itself). Negative: it may graze a corner by up to 0.5 mm (in simulation a graze like that,
#: in the chain push of test_push.py's triangle, nudged the other cube by 0.6 mm).
PUSH_PATH_CLEARANCE_M = -0.0005
#: A chain push: the pushed cube closes the gap to a neighbour ahead and pushes it on, when that
#: one stands alone on the table, turned like it (within CHAIN_YAW_TOL_RAD, face to face) and
#: at most CHAIN_GAP_MAX_M ahead, its centre at most CHAIN_LATERAL_MAX_M beside the push line (so
#: that the faces meet over most of their width and it slides without turning).
CHAIN_YAW_TOL_RAD = math.radians(6.0)
CHAIN_GAP_MAX_M = 0.02
CHAIN_LATERAL_MAX_M = 0.01
#: A chain push moves the pushed cube up to this far [m] (PUSH_MAX_M and less: as a plain push);
#: the partner it pushes on moves this less the gap. Far enough to push a cube of a two-row patch
#: out of its row (module docstring, "Two-row patches"): its row neighbours' faces 20 mm, a finger
#: 11 mm and the clearance 3 mm beside its centre, the shortfall too, with a 20 mm gap to close.
CHAIN_MAX_M = 0.060
#: A column (Columns, module docstring): a cube on another counts as standing on it within this [m] in xy.
COLUMN_ALIGN_M = 0.004
#: A column pushes on the column ahead when turned like it within this [rad] (its cubes and the pushed
#: column's top alike). Wider than CHAIN_YAW_TOL_RAD: a photo sees only the tops, and a hidden bottom
#: is given its top's yaw, so the model's yaws of the bottoms are the tops' (seen 8.5 deg apart on
#: columns whose bottoms stood square to each other: `--random 25 --seed 13 --layers 6`). Simulated
#: (scripts/push_sim.py on that run's last 2x2 block): the push found with this tolerance moved every
#: cube within 0.4-2.2 mm of plan, turned at most 11 deg, none tilted; with the partner's bottom
#: turned 10 deg in truth, within 3.5-4.3 mm, turned at most 7 deg, none tilted.
COLUMN_YAW_TOL_RAD = math.radians(12.0)
#: Share of the A465's speed and acceleration limits during the push (a slow, quasi-static slide).
PUSH_SPEED_SCALE = 0.08
#: A grasp must fit the cube this much [m] short of the planned push as well (the fingers and the
#: arm give a little: in simulation a cube pushed 8 mm moved about 7).
PUSH_SHORTFALL_M = 0.003
#: Heights [m] above the grasp at which ``grasp_fits`` checks the gripper (its way down).
GRASP_SWEEP_M = (0.0, 0.02, 0.04, 0.06, 0.09, 0.12)


@dataclass(frozen=True)
class PushPlan:
    """A planned push: its segments, and where the cube should end.

    direction_rad: azimuth of the push [rad]; distance_m: how far the cube moves [m];
    cube_from_m, cube_to_m: its centre before and (if it slides as planned) after [m];
    grasp_yaw_rad: a finger yaw that fits the cube there (or, after a chain push, the
    neighbour it pushed on); note: the same in words.
    """

    segments: list
    direction_rad: float
    distance_m: float
    cube_from_m: tuple
    cube_to_m: tuple
    grasp_yaw_rad: float
    note: str
    moved: tuple = ()          # ((from, to), ...) of every cube the push moves, the pushed one first
    grasp_center_m: tuple = ()  # the centre, afterwards, of the cube the grasp fits (grasp_yaw_rad)


def _cube_boxes(centers, yaws, half: float, name: str = "the pushed cube") -> _Boxes:
    boxes = _Boxes.empty()
    for c, yaw in zip(centers, yaws):
        boxes.add(c, rot_z(float(yaw)), (half, half, half), f"{name} at {_xyz(c)}", OBSTACLE_CUBE)
    return boxes


def grasp_fits(center_m, yaw_rad: float, others: _Boxes, openings_m, size_half: float,
               grasp_offset_m: float = 0.0):
    """A finger yaw [rad] (a face axis of the cube at ``center_m`` with yaw ``yaw_rad``, half size
    ``size_half`` [m]) at which the gripper, open to one of ``openings_m`` [m], goes down to the
    grasp (TCP at the centre plus ``grasp_offset_m``) and closes on the cube without touching
    ``others``, or None when no axis and opening fits."""
    center = np.asarray(center_m, dtype=float)
    for finger_yaw in (yaw_rad, yaw_rad + 0.5 * math.pi):
        R = _rot_down(finger_yaw)
        for opening in openings_m:
            parts = _gripper_parts(opening)
            world = []
            for dz in GRASP_SWEEP_M:
                T_tcp = make_T(R, center + (0.0, 0.0, grasp_offset_m + dz))
                world += [(T_tcp @ T, half) for T, half, _ in parts]
            # closed on the cube (the lift starts so)
            T_tcp = make_T(R, center + (0.0, 0.0, grasp_offset_m))
            world += [(T_tcp @ T, half) for T, half, _ in _gripper_parts(2.0 * size_half)]
            if not overlaps(world, others).any():
                return finger_yaw
    return None


def grasp_fits_where_it_stands(motion, cube_center_m, cube_yaw_rad: float, obstacles: Obstacles) -> bool:
    """Whether :func:`grasp_fits` (the gripper's parts, not the arm: a quick check) finds room for a
    grasp of the cube at ``cube_center_m`` (yaw ``cube_yaw_rad``) among ``obstacles`` without any push."""
    cfg = motion.config
    half = 0.5 * obstacles.cube_size_m
    cube = np.asarray(cube_center_m, dtype=float)
    others = static_boxes(without_cube(obstacles, cube, half), None)
    openings = [w for w in (cfg.open_width_m, cfg.narrow_open_width_m) if w is not None and w > 2.0 * half]
    return grasp_fits(cube, cube_yaw_rad, others, openings, half, cfg.grasp_height_offset_m) is not None


def _slow_limits(limits: JointLimits) -> JointLimits:
    return JointLimits(limits.q_min_rad, limits.q_max_rad, limits.v_max_rad_s * PUSH_SPEED_SCALE,
                       limits.a_max_rad_s2 * PUSH_SPEED_SCALE)


def push_layer(center_z_m: float, size_m: float, table_z_m: float = 0.0) -> int:
    """The layer of a cube whose centre is at ``center_z_m`` [m] (0: on the table)."""
    return int(round((center_z_m - table_z_m - 0.5 * size_m) / size_m))


def plan_push(motion, cube_center_m, cube_yaw_rad: float, q_start,
              obstacles: Obstacles | None = None) -> PushPlan:
    """The push that makes a grasp fit the cube at ``cube_center_m`` (yaw ``cube_yaw_rad``) [m,
    rad], from the arm at ``q_start`` [rad]; ``motion`` is the MotionPlanner (its kinematics,
    limits, config and, unless ``obstacles`` is given, its obstacles). Module docstring.

    Raises:
        Unreachable: (phase ``"push"``) no push passes; the message says the last reason.
    """
    obstacles = motion.obstacles if obstacles is None else obstacles
    cfg = motion.config
    size = obstacles.cube_size_m
    half = 0.5 * size
    cube = np.array(cube_center_m, dtype=float)
    q0 = np.asarray(q_start, dtype=float)
    layer = push_layer(cube[2], size, obstacles.table_z_m)
    if layer > PUSH_MAX_LAYER:
        raise Unreachable(f"push of the cube at {_xyz(cube)}: it is on layer {layer}; only cubes up to layer "
                          f"{PUSH_MAX_LAYER} are pushed (a push tips a taller column)", "push")
    max_m = PUSH_MAX_M if layer == 0 else PUSH_MAX_STACKED_M
    others_obst = without_cube(obstacles, cube, half)
    others = static_boxes(others_obst, None)
    pushed_here = _cube_boxes([cube], [cube_yaw_rad], half)
    openings = [w for w in (cfg.open_width_m, cfg.narrow_open_width_m) if w is not None and w > size]
    near = np.linalg.norm(obstacles.cube_centers_m[:, :2] - cube[:2], axis=1) < 0.15 \
        if len(obstacles.cube_centers_m) else np.zeros(0, dtype=bool)
    tops = obstacles.cube_centers_m[near, 2] + half if np.any(near) else np.array([cube[2] + half])
    box_top = max((b.base_z_m + b.wall_height_m for b in obstacles.boxes), default=0.0)
    clear_z = max(float(np.max(tops)), cube[2] + half) + cfg.approach_clearance_m + FINGER_TIP_Z_M
    clear_z = max(clear_z, box_top + cfg.approach_clearance_m + FINGER_TIP_Z_M)
    all_tops = obstacles.cube_centers_m[:, 2] + half if len(obstacles.cube_centers_m) else np.array([0.0])
    high_z = max(clear_z, float(np.max(all_tops)) + cfg.approach_clearance_m + FINGER_TIP_Z_M)
    tcp_zs = [cube[2] - half + tip + FINGER_TIP_Z_M for tip in (PUSH_TIP_ABOVE_BOTTOM_M, PUSH_TIP_HIGH_M)]
    # the closed pair: TCP x along the push (half depth 14 mm), or TCP y (11 mm)
    pusher = ((0.0, FINGER_THICKNESS_M + PUSH_OPENING_M * 0.5), (0.5 * math.pi, 0.5 * FINGER_WIDTH_M))

    def clearance(p):
        others_xy = others_obst.cube_centers_m[:, :2]
        return float(np.min(np.linalg.norm(others_xy - p[:2], axis=1))) if len(others_xy) else math.inf

    directions = [cube_yaw_rad + k * 0.5 * math.pi for k in range(4)]
    partners = [_chain_partner(others_obst, cube, cube_yaw_rad, azimuth, size) if layer == 0 else None
                for azimuth in directions]
    chain_max = CHAIN_MAX_M if any(p is not None for p in partners) else max_m
    distances = np.arange(PUSH_MIN_M, max(max_m, chain_max) + 1e-9, PUSH_STEP_M)
    slow = _slow_limits(motion.limits)
    dead: dict = {}                   # (direction, offset, pusher) -> the descent's failure
    last = "no direction leaves room for a grasp"
    tried = 0
    offset_z = cfg.grasp_height_offset_m
    for distance in distances:
        ends = []
        for k, azimuth in enumerate(directions):
            d = np.array((math.cos(azimuth), math.sin(azimuth), 0.0))
            end = cube + d * distance
            fit = None
            if distance <= max_m + 1e-9:
                fit = grasp_fits(end, cube_yaw_rad, others, openings, half, offset_z)
            if fit is not None and distance > PUSH_SHORTFALL_M + 1e-9:
                short = cube + d * (distance - PUSH_SHORTFALL_M)
                fit = grasp_fits(short, cube_yaw_rad, others, openings, half, offset_z)
            if fit is not None and reachable(motion.kinematics, end, cube_yaw_rad, offset_z):
                ends.append((-clearance(end), k, azimuth, d, end, (fit, end), None))
            chain = partners[k]
            if chain is not None:
                fit = _chain_fits(chain, others_obst, cube, cube_yaw_rad, d, distance, openings, half, offset_z)
                partner, partner_yaw, gap = chain
                if fit is not None and reachable(motion.kinematics, end, cube_yaw_rad, offset_z) \
                        and reachable(motion.kinematics, partner + d * (distance - gap), partner_yaw, offset_z):
                    ends.append((-clearance(end), k + 4, azimuth, d, end, fit, chain))
        for _, k, azimuth, d, end, (fit, target), chain in sorted(ends, key=lambda e: (e[0], e[1])):
            t = np.array((-d[1], d[0], 0.0))
            variants = [(z, o, p) for z in tcp_zs for o in PUSH_LATERAL_OFFSETS_M for p in pusher]
            for tcp_z, offset, (turn, depth_half) in variants:
                key = (k, offset, turn, tcp_z)
                if key in dead:
                    continue
                tried += 1
                result = _side_push(motion, q0, cube, cube_yaw_rad, d, t, azimuth, offset, turn, depth_half,
                                    distance, tcp_z, (clear_z, high_z), others, pushed_here, slow, half,
                                    chain, others_obst, obstacles)
                if isinstance(result, _Failure):
                    last = result.message
                    if result.phase in ("descend", "approach", "reach"):
                        dead[key] = result
                    continue
                moved = [(tuple(cube.tolist()), tuple(end.tolist()))]
                what = ""
                if chain is not None:
                    partner, _, gap = chain
                    moved.append((tuple(partner.tolist()), tuple((partner + d * (distance - gap)).tolist())))
                    what = (f", closing the {gap * 1000:.0f} mm gap to the cube at {_xyz(partner)} and pushing "
                            f"it on {(distance - gap) * 1000:.0f} mm")
                heading = math.degrees(math.remainder(azimuth, 2 * math.pi))
                high = "" if tcp_z == tcp_zs[0] else f", fingertips {PUSH_TIP_HIGH_M * 1000:.0f} mm up"
                note = (f"pushed {distance * 1000:.0f} mm along azimuth {heading:.0f} deg{high}"
                        f"{'' if offset == 0 else f', fingers {offset * 1000:+.0f} mm off the face centre'}"
                        f"{what}; a grasp fits at finger yaw {math.degrees(fit):.0f} deg afterwards")
                return PushPlan(result, float(azimuth), float(distance), tuple(cube.tolist()),
                                tuple(end.tolist()), float(fit), note, tuple(moved), tuple(target.tolist()))
    if layer == 1:
        column = _column_push(motion, q0, cube, cube_yaw_rad, obstacles, (clear_z, high_z), openings, pusher, slow)
        if isinstance(column, PushPlan):
            return column
        tried, last = tried + column[0], column[1] or last
    raise Unreachable(f"push of the cube at {_xyz(cube)}: no push fits ({tried} motions tried; last: {last})",
                      "push")


def _column_push(motion, q0, top, yaw: float, obstacles: Obstacles, rise_zs, openings, pusher, slow: JointLimits):
    """The push of the 2-high column the cube ``top`` (layer 1, yaw ``yaw``) stands on (module docstring,
    "Columns"): its bottom cube pushed with the top riding, alone or chain-pushing the column ahead.
    The PushPlan, or (motions tried, the last reason)."""
    cfg = motion.config
    size = obstacles.cube_size_m
    half = 0.5 * size
    centers = obstacles.cube_centers_m
    bottom = top - np.array((0.0, 0.0, size))
    under = (np.linalg.norm(centers[:, :2] - top[:2], axis=1) < COLUMN_ALIGN_M) \
        & (np.abs(centers[:, 2] - bottom[2]) < 0.25 * size) if len(centers) else np.zeros(0, bool)
    above = (np.linalg.norm(centers[:, :2] - top[:2], axis=1) < half) & (centers[:, 2] > top[2] + half) \
        if len(centers) else np.zeros(0, bool)
    if not np.any(under) or np.any(above):
        return 0, f"push of the column under the cube at {_xyz(top)}: it is no 2-high column"
    bottom = centers[int(np.argmax(under))].copy()
    bottom_yaw = float(obstacles.cube_yaws_rad[int(np.argmax(under))])
    rest_obst = without_cube(without_cube(obstacles, top, half), bottom, half)
    rest = static_boxes(rest_obst, None)
    column_here = _cube_boxes([bottom, top], [bottom_yaw, yaw], half)
    offset_z = cfg.grasp_height_offset_m
    table = obstacles.table_z_m
    # the fingertips low on the bottom cube, the palm (grown by the clearance) above the top: PUSH_TIP_HIGH_M
    # does (72.5 mm of finger: the palm's lower face 86.5 mm up, 83.5 with the clearance, over 80)
    tip = max(PUSH_TIP_HIGH_M, table + 2.0 * size + GRIPPER_CLEARANCE_M + 0.001
              - (FINGER_TIP_Z_M - FINGER_ROOT_Z_M) - table)
    tcp_z = table + tip + FINGER_TIP_Z_M
    directions = [yaw + k * 0.5 * math.pi for k in range(4)]
    partners = [_column_partner(rest_obst, bottom, bottom_yaw, azimuth, size) for azimuth in directions]
    max_m = max([PUSH_MAX_M] + [CHAIN_MAX_M for p in partners if isinstance(p, tuple)])
    dead: dict = {}
    last, tried = "", 0

    def clearance(p):
        xy = rest_obst.cube_centers_m[:, :2]
        return float(np.min(np.linalg.norm(xy - p[:2], axis=1))) if len(xy) else math.inf

    for distance in np.arange(PUSH_MIN_M, max_m + 1e-9, PUSH_STEP_M):
        ends = []
        for k, azimuth in enumerate(directions):
            d = np.array((math.cos(azimuth), math.sin(azimuth), 0.0))
            chain = partners[k]
            if chain is None and distance > PUSH_MAX_M + 1e-9:
                continue
            fit = _column_fits(chain, rest_obst, (bottom, bottom_yaw), (top, yaw), d, distance, openings, half,
                               offset_z)
            if fit is None:
                continue
            # the pushed top first, then from the front back (the coordinator moves its records of the
            # cubes in this order: the pushed bottom ends about where the partner's stood)
            moved, yaws = [(top, top + d * distance)], [yaw]
            if chain is not None:
                p_bottom, p_yaw, gap, p_riders = chain
                moved += [(c, c + d * (distance - gap)) for c, _ in [(p_bottom, p_yaw)] + list(p_riders)]
                yaws += [p_yaw] + [y for _, y in p_riders]
            moved.append((bottom, bottom + d * distance))
            yaws.append(bottom_yaw)
            if all(reachable(motion.kinematics, b, y, offset_z) for (_, b), y in zip(moved, yaws)):
                ends.append((-clearance(top + d * distance), k, azimuth, d, fit, chain, moved))
        for _, k, azimuth, d, (fit, target), chain, moved in sorted(ends, key=lambda e: (e[0], e[1])):
            t = np.array((-d[1], d[0], 0.0))
            for offset in PUSH_LATERAL_OFFSETS_M:
                for turn, depth_half in pusher:
                    key = (k, offset, turn)
                    if key in dead:
                        continue
                    tried += 1
                    result = _side_push(motion, q0, bottom, bottom_yaw, d, t, azimuth, offset, turn, depth_half,
                                        distance, tcp_z, rise_zs, rest, column_here,
                                        slow, half, chain, rest_obst, obstacles, riders=((top, yaw),))
                    if isinstance(result, _Failure):
                        last = result.message
                        if result.phase in ("descend", "approach", "reach", "palm"):
                            dead[key] = result
                        continue
                    heading = math.degrees(math.remainder(azimuth, 2 * math.pi))
                    what = ""
                    if chain is not None:
                        p_bottom, _, gap, p_riders = chain
                        what = (f", closing the {gap * 1000:.0f} mm gap to the {len(p_riders) + 1}-high column at "
                                f"{_xyz(p_bottom)} and pushing it on {(distance - gap) * 1000:.0f} mm")
                    note = (f"pushed the 2-high column under it {distance * 1000:.0f} mm along azimuth {heading:.0f} "
                            f"deg (fingertips {tip * 1000:.0f} mm up on its bottom cube, the palm above its top"
                            f"{'' if offset == 0 else f', fingers {offset * 1000:+.0f} mm off the face centre'})"
                            f"{what}; a grasp fits the cube at {_xyz(target)} at finger yaw "
                            f"{math.degrees(fit):.0f} deg afterwards")
                    moved_t = tuple((tuple(a.tolist()), tuple(b.tolist())) for a, b in moved)
                    return PushPlan(result, float(azimuth), float(distance), tuple(top.tolist()),
                                    tuple((top + d * distance).tolist()), float(fit), note, moved_t,
                                    tuple(target.tolist()))
    return tried, last


def _column_partner(others: Obstacles, bottom, yaw: float, azimuth: float, size: float):
    """What a push of the column on ``bottom`` along ``azimuth`` pushes on (Columns): (the bottom cube
    ahead, its yaw, the gap [m], ((centre, yaw) of the cube on it,) or ()), None when nothing is ahead
    within CHAIN_GAP_MAX_M (a column push alone); raises nothing, returns False when what is ahead cannot
    be pushed on (turned, off the line, 3 high or more)."""
    centers = others.cube_centers_m
    half = 0.5 * size
    if not len(centers):
        return None
    ahead, beside = _ahead_and_beside(centers, bottom, azimuth)
    low = np.abs(centers[:, 2] - bottom[2]) < 0.25 * size
    for i in np.argsort(ahead):
        if not low[i] or ahead[i] <= 0.0 or abs(beside[i]) >= size:
            continue
        if ahead[i] > size + CHAIN_GAP_MAX_M:
            return None
        turned = abs(math.remainder(float(others.cube_yaws_rad[i]) - yaw, 0.5 * math.pi))
        stacked = (np.linalg.norm(centers[:, :2] - centers[i, :2], axis=1) < half) & (centers[:, 2] > centers[i, 2] + half)
        if turned > COLUMN_YAW_TOL_RAD or abs(beside[i]) > CHAIN_LATERAL_MAX_M or np.sum(stacked) > 1:
            return False
        riders = [(centers[j].copy(), float(others.cube_yaws_rad[j])) for j in np.nonzero(stacked)[0]]
        if any(abs(math.remainder(y - yaw, 0.5 * math.pi)) > COLUMN_YAW_TOL_RAD
               or np.linalg.norm(c[:2] - centers[i, :2]) > COLUMN_ALIGN_M for c, y in riders):
            return False
        return centers[i].copy(), float(others.cube_yaws_rad[i]), float(ahead[i] - size), tuple(riders)
    return None


def _column_fits(chain, rest: Obstacles, bottom, top, d, distance: float, openings, half: float,
                 grasp_offset_m: float):
    """After a column push of ``distance`` [m] (``chain``: what it pushes on, None: alone): (a finger yaw,
    the centre) of a cube on top (the partner's first, then the pushed one) where a grasp fits it, the
    rest as obstacles (also PUSH_SHORTFALL_M short of the ends), or None."""
    if chain is False:
        return None
    (b, b_yaw), (a, a_yaw) = bottom, top
    if chain is None:
        groups = [[(a, a_yaw, 0.0), (b, b_yaw, 0.0)]]
    else:
        p_bottom, p_yaw, gap, p_riders = chain
        if distance <= gap + PUSH_MIN_M - 1e-9:
            return None
        groups = [[(c, y, gap) for c, y in list(p_riders) + [(p_bottom, p_yaw)]], [(a, a_yaw, 0.0), (b, b_yaw, 0.0)]]
    static = static_boxes(rest, None)
    for g, group in enumerate(groups):
        target_c, target_yaw, target_gap = group[0]
        fits = []
        for shortfall in (0.0, PUSH_SHORTFALL_M):
            move = lambda c, gp: c + d * (distance - gp - shortfall)       # noqa: E731
            others = [(move(c, gp), y) for grp in groups for c, y, gp in grp if c is not target_c]
            around = static.plus(_cube_boxes([c for c, _ in others], [y for _, y in others], half, "a moved cube"))
            fits.append(grasp_fits(move(target_c, target_gap), target_yaw, around, openings, half, grasp_offset_m))
        if all(f is not None for f in fits):
            return fits[0], target_c + d * (distance - target_gap)
    return None


def _palm_blocked(R, tcp, boxes: _Boxes) -> _Failure | None:
    """The palm (orientation ``R``, the TCP at ``tcp``) against ``boxes``: the _Failure, or None."""
    palm = [p for p in _gripper_parts(PUSH_OPENING_M) if p[2] == "palm"]
    T_tcp = make_T(R, np.asarray(tcp, dtype=float))
    hit = overlaps([(T_tcp @ T, h) for T, h, _ in palm], boxes)
    if hit.any():
        k = int(np.nonzero(hit)[1][0])
        return _Failure("palm", f"push: the palm would hit {boxes.names[k]} with the TCP at {_xyz(tcp)}", "palm",
                        boxes.names[k], boxes.kinds[k])
    return None


def reachable(kinematics, center_m, yaw_rad: float, grasp_offset_m: float = 0.0) -> bool:
    """Whether the arm reaches a grasp of the cube at ``center_m`` (yaw ``yaw_rad``) [m, rad] with
    the tool pointing down, the fingers across one of its face axes either way round (a push never
    moves a cube where no such grasp is within the joint limits)."""
    tcp = np.asarray(center_m, dtype=float) + (0.0, 0.0, grasp_offset_m)
    return any(kinematics.ik_tcp(make_T(_rot_down(yaw_rad + k * 0.5 * math.pi), tcp)) for k in range(4))


def _ahead_and_beside(centers: np.ndarray, origin, azimuth: float) -> tuple[np.ndarray, np.ndarray]:
    """How far [m] each of ``centers`` (N, 3) lies ahead of ``origin`` along ``azimuth`` [rad] and
    beside that line (to its left), in xy: two arrays (N,)."""
    d = np.array((math.cos(azimuth), math.sin(azimuth)))
    rel = centers[:, :2] - np.asarray(origin, dtype=float)[:2]
    return rel @ d, rel @ np.array((-d[1], d[0]))


def _chain_partner(others: Obstacles, cube, yaw: float, azimuth: float, size: float):
    """The neighbour a push along ``azimuth`` from ``cube`` would push on (CHAIN_*): (its centre,
    its yaw, the gap [m] before they touch), or None."""
    centers = others.cube_centers_m
    if not len(centers):
        return None
    ahead, beside = _ahead_and_beside(centers, cube, azimuth)
    for i in np.argsort(ahead):
        if ahead[i] <= 0.0 or abs(centers[i, 2] - cube[2]) > 0.25 * size:
            continue
        if ahead[i] > size + CHAIN_GAP_MAX_M or abs(beside[i]) >= size:
            if abs(beside[i]) < size and ahead[i] > 0:
                return None           # the first cube in the way is too far: a plain push meets it
            continue
        turned = abs(math.remainder(float(others.cube_yaws_rad[i]) - yaw, 0.5 * math.pi))
        on_top = np.any((np.linalg.norm(centers[:, :2] - centers[i, :2], axis=1) < 0.5 * size)
                        & (centers[:, 2] > centers[i, 2] + 0.5 * size))
        if turned > CHAIN_YAW_TOL_RAD or abs(beside[i]) > CHAIN_LATERAL_MAX_M or on_top:
            return None
        return centers[i].copy(), float(others.cube_yaws_rad[i]), float(ahead[i] - size)
    return None


def _chain_fits(chain, others: Obstacles, cube, yaw: float, d, distance: float, openings, half: float,
                grasp_offset_m: float):
    """After a chain push of ``distance`` [m]: (a finger yaw, the centre) of the partner or the pushed
    cube where a grasp fits it (the other as an obstacle; also PUSH_SHORTFALL_M short of the ends),
    or None."""
    partner, partner_yaw, gap = chain
    if distance <= gap + PUSH_MIN_M - 1e-9:
        return None
    rest = static_boxes(without_cube(others, partner, half), None)
    for which in (0, 1):
        fits = []
        for shortfall in (0.0, PUSH_SHORTFALL_M):
            a = cube + d * (distance - shortfall)
            b = partner + d * (distance - gap - shortfall)
            target, target_yaw, other, other_yaw = (b, partner_yaw, a, yaw) if which == 0 else (a, yaw, b, partner_yaw)
            fits.append(grasp_fits(target, target_yaw, rest.plus(_cube_boxes([other], [other_yaw], half)), openings,
                                   half, grasp_offset_m))
        if all(f is not None for f in fits):
            end = partner + d * (distance - gap) if which == 0 else cube + d * distance
            return fits[0], end
    return None


def _side_push(motion, q0, cube, cube_yaw, d, t, azimuth, offset, turn, depth_half, distance, tcp_z, rise_zs,
               others: _Boxes, pushed_here: _Boxes, slow: JointLimits, half: float, chain=None,
               others_obst: Obstacles | None = None, all_obstacles: Obstacles | None = None, riders=()):
    """The segments of one push from beside the cube (and, with ``chain``, of the neighbour it
    pushes on), or the _Failure that stops it. ``rise_zs``: (the TCP height of the approach, one
    above every cube) [m]: the rise goes to the first from which the photo move is free.
    ``riders``: ((centre, yaw), ...) of the cubes that move with the pushed one from the start (the
    top of a pushed column, "Columns"); ``chain`` may hold a fourth item, the partner's riders."""
    clear_z = rise_zs[0]
    R = _rot_down(azimuth + turn)
    contact = cube - d * (half + depth_half) + t * offset         # the finger face on the cube face
    contact[2] = tcp_z
    start = contact - d * PUSH_STANDOFF_M
    end = contact + d * distance
    back = end - d * PUSH_BACKOFF_M
    ahead = [(np.asarray(c, dtype=float), float(y)) for c, y in [(cube, cube_yaw)] + list(riders)]
    pushed_after = _cube_boxes([c + d * distance for c, _ in ahead], [y for _, y in ahead], half)
    # the pushed cube grown sideways by PUSH_PATH_CLEARANCE_M: a cube that much larger, raised so that
    # its bottom stays where the model's carried cube has it (CARRIED_CUBE_SHRINK_M above the support)
    grown = half + CARRIED_CUBE_SHRINK_M + PUSH_PATH_CLEARANCE_M
    lift = np.array((0.0, 0.0, PUSH_PATH_CLEARANCE_M + CARRIED_CUBE_SHRINK_M))
    T_start_inv = np.linalg.inv(make_T(R, start))
    carried = [(T_start_inv @ make_T(rot_z(y), c - d * PUSH_STANDOFF_M + lift), grown) for c, y in ahead]
    pushes = [("push", start, end, [(others, c) for c in carried], True)]
    if chain is not None:
        # until the two touch the pushed cube alone, then both ("push on")
        partner, partner_yaw, gap = chain[:3]
        partners = [(partner, partner_yaw)] + [(np.asarray(c, dtype=float), float(y)) for c, y in
                                               (chain[3] if len(chain) > 3 else ())]
        rest_obst = others_obst
        for c, _ in partners:
            rest_obst = without_cube(rest_obst, c, half)
        rest = static_boxes(rest_obst, None)
        touch = contact + d * gap
        T_touch_inv = np.linalg.inv(make_T(R, touch))
        carried_on = [(T_touch_inv @ make_T(rot_z(y), c + lift), grown) for c, y in partners]
        pushes = [("push", start, touch, [(rest, c) for c in carried], True),
                  ("push on", touch, end, [(rest, c) for c in carried + carried_on], True)]
        others = rest.plus(_cube_boxes([c + d * (distance - gap) for c, _ in partners], [y for _, y in partners],
                                       half))
    around = others.plus(pushed_here)
    blocked = _descent_blocked(R, start, clear_z, around)
    if blocked is not None:
        return blocked
    if riders:
        # the palm over the pushed column where the fingers meet its face (the riders ride so, ahead of
        # the fingers: the palm must clear them from above)
        blocked = _palm_blocked(R, contact, _cube_boxes([c for c, _ in ahead[1:]], [y for _, y in ahead[1:]], half,
                                                        "the cube riding on the pushed one"))
        if blocked is not None:
            return blocked
    result = None
    for rise_z in sorted(set(rise_zs)):
        legs = pushes + [
            # the back-off starts touching the pushed cube and leaves it: checked against the others
            ("back", end, back, [(others, None)], True),
            ("rise", back, (back[0], back[1], rise_z), [(others.plus(pushed_after), None)], False)]
        result = _contact_motion(motion, q0, R, start, clear_z, around, legs, slow)
        if isinstance(result, _Failure):
            return result
        failure = _photo_blocked(motion, result[-1].q_end, all_obstacles)
        if failure is None:
            return result
        result = failure
    return result


def _photo_blocked(motion, q_end, obstacles: Obstacles) -> _Failure | None:
    """The coordinator's next motion after a push, the photo move from ``q_end`` [rad]
    (``motion.plan_photo``), against the motion planner's obstacles (what the coordinator checks
    it against) and ``obstacles`` (the push's): the _Failure that stops it, or None."""
    saved = motion.obstacles
    try:
        for around in (saved, obstacles) if obstacles is not None and obstacles is not saved else (saved,):
            motion.obstacles = around
            motion.plan_photo(q_end)
    except Unreachable as exc:
        return _Failure("photo", f"the photo move after the push: {exc}", exc.part, exc.obstacle, exc.obstacle_kind)
    finally:
        motion.obstacles = saved
    return None


def _descent_blocked(R, bottom, top_z: float, around: _Boxes) -> _Failure | None:
    """The closed gripper (orientation ``R``) where the descent ends (``bottom``) and on the way
    down to it from ``top_z`` [m] (``GRASP_SWEEP_M`` above, up to there), against ``around``: the
    _Failure of the first part that overlaps an obstacle there, or None. Poses the straight descent
    passes through, so a pose that overlaps dooms the motion; checked before any IK or timing (a
    gap a finger does not fit is most of the candidates in a dense patch)."""
    parts = _gripper_parts(PUSH_OPENING_M)
    for dz in GRASP_SWEEP_M:
        if bottom[2] + dz > top_z:
            break
        T_tcp = make_T(R, np.asarray(bottom, dtype=float) + (0.0, 0.0, dz))
        hit = overlaps([(T_tcp @ T, half) for T, half, _ in parts], around)
        if hit.any():
            m, k = (int(i[0]) for i in np.nonzero(hit))
            return _Failure("descend", f"descend: the {parts[m][2]} would hit {around.names[k]} with the TCP at "
                                       f"{_xyz(T_tcp[:3, 3])}", parts[m][2], around.names[k], around.kinds[k])
    return None


def _contact_motion(motion, q0, R, first, clear_z, around: _Boxes, legs, slow: JointLimits):
    """close, approach (joint space, to above ``first``), descend (straight down to ``first``,
    checked against ``around``), then ``legs``: (label, from, to, [(boxes, carried), ...], slow?) straight
    lines in order, on the IK branch of the descent's end. The segments, or a _Failure."""
    kin = motion.kinematics
    step = motion.config.cartesian_step_m
    T_first = make_T(R, first)
    up_path = line_poses(kin, T_first, make_T(R, (first[0], first[1], clear_z)), "descend", step)
    paths = [line_poses(kin, make_T(R, a), make_T(R, b), label, 0.004 if is_slow else step)
             for label, a, b, _, is_slow in legs]
    solutions = kin.ik_tcp(T_first, q0)
    if not solutions:
        return _Failure("reach", f"push: no IK solution for the fingers at {_xyz(first)}", out_of_reach=True)
    lim = motion.limits
    failure = None
    for q_first in solutions:
        try:
            up = follow(q_first, up_path)
            joint_paths = []
            q = q_first
            for path in paths:
                joint_paths.append(follow(q, path))
                q = joint_paths[-1][-1]
        except _PathFailure as error:
            failure = error.failure
            continue
        up_points = tuple(time_parameterize(up, lim))
        moves = [("approach", q0, up[-1], tuple(rest_to_rest(q0, up[-1], lim)), [(around, None)]),
                 ("descend", up[-1], q_first, tuple(reversed_timing(up[0], up_points)), [(around, None)])]
        for (label, _, _, checks, is_slow), qs in zip(legs, joint_paths):
            moves.append((label, qs[0], qs[-1], tuple(time_parameterize(qs, slow if is_slow else lim)), checks))
        failure = None
        for label, qa, _, points, checks in moves:
            # the approach with the fingers as they may be (they close above the cube)
            opening = GRIPPER_OPENING_MAX_M if label == "approach" else PUSH_OPENING_M
            for boxes, carried in checks if points else ():
                failure = check_move(kin, motion.validation_limits, label, qa, points, boxes, opening,
                                     carried, motion.obstacles.table_z_m)
                if failure is not None:
                    break
            if failure is not None:
                break
        if failure is not None:
            continue
        segments = [motion._move(label, points, qa, qb, "push") for label, qa, qb, points, _ in moves]
        segments.insert(1, Segment("gripper", "close to push", opening_m=PUSH_OPENING_M, duration_s=0.3,
                                   q_end=up[-1]))
        return segments
    return failure
