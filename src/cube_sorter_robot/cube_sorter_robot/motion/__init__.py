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
    lift       straight up until the cube centre is at the carry height or, where the
               configuration's IK branch ends below it (joint 5 at its limit: pointing down
               the arm reaches the TCP up to about 0.50 m at 0.30 m from its axis, 0.44 m at
               0.50 m), as far as the branch goes, at least ``approach_clearance_m``;
    transfer   at the carry height to above the place: the cube centre moves on a
               horizontal path interpolated in cylindrical coordinates about the base axis
               (radius and azimuth linear), which keeps out of the arm's inner reach limit
               and turns joint 1 almost uniformly; the tool turns (slerp) from the grasp
               orientation to the place orientation on the way. Where the lift ended below
               the carry height, or that path breaks off on the configuration's branch (out
               of reach on the way or above the place, a joint limit), or every such
               candidate collides: a joint-space move (rest to rest, the straight line in
               joint space) from the end of the lift to the top of a lower on the same IK
               branch, as high above the place as that branch goes (at most the carry
               height, at least ``approach_clearance_m``); checked for collisions like the
               straight one, and it may dip at most ``APPROACH_SAG_M`` below the lower of
               its two ends. Its ``note`` says so;
    lower      straight down until the cube's lowest corner is ``place_release_height_m``
               above its resting height (the request's place z minus half a cube, or the
               floor of the box it lands in if that is higher);
    open       gripper to ``open_width_m``: the cube drops that little;
    retreat    straight up to where the lower began; the exact reverse of ``lower``.
The carry height is ``transfer_center_z_m`` (z of the carried cube's centre), raised to
``approach_clearance_m`` above the cube and above the place when that is higher; a
configuration that does not reach it carries the cube lower (lift and transfer above), and
the collision checks decide whether that is clear of everything.

Configuration choice (IK)
    Tool pointing straight down first, at finger yaw and yaw + pi. Every IK solution of the
    grasp pose (all branches, 2*pi shifts of joints 4 and 6) starts a candidate; its
    straight-line segments are followed waypoint by waypoint (every ``cartesian_step_m``,
    at each waypoint the IK solution nearest the previous one), so a candidate keeps its
    branch (waist, elbow, wrist) through the whole pick-and-place; a joint that would jump
    more than ``MAX_JOINT_STEP_RAD`` between waypoints (a branch flip, a joint limit) ends
    the candidate (or, on the lift, the lift: see above). The configuration is chosen for
    the whole pick-and-place: a grasp tilt level none of whose lifts reaches a place gives
    way to the next. The candidates with a straight transfer come first; the candidates
    that reach the release are timed, and checked for collisions fastest first: the first
    without one wins (a candidate is timed only once a
    lower bound of its duration says its turn may have come; the order is the same). The
    fastest is also the one nearest (in time) to the current configuration for the
    approach; ties go to the earlier candidate in a fixed order, so the output is
    deterministic.

    Tilts (seed V.B) are searched only where pointing down gives no continuous joint path
    (out of reach), in steps of ``TILT_STEP_RAD`` up to ``max_tilt_rad``, the least tilt
    first; a collision is no reason to tilt. At the grasp the tool tilts only about the
    finger axis (the pads stay vertical, flat on the cube's faces; this helps where the
    finger axis is tangential to the base axis); at the place about ``PLACE_TILT_AXES``
    horizontal axes (the cube drops the last millimetres into a box, a small tilt does no
    harm; the release is raised until the tilted fingers clear the floor as well). The
    segments whose tool is tilted say so in their ``note``. (Whether the place is within
    reach at all is decided with the cube held as by a grasp pointing down.) A request with
    ``grasp_tilt_rad`` t > 0 is grasped tilted by t about the finger axis only (either way):
    ``grasps.plan_any_grasp`` asks for that when no grasp pointing down misses what stands
    beside the cube; a request with ``open_width_m`` opens the fingers that wide instead of
    ``open_width_m`` (and its ``narrow_open_width_m`` second try).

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

Modules (one idea each; import from this package, the names below are re-exported here)
    ``types``       PickRequest, MotionConfig, Segment, Unreachable, the gripper constants;
    ``obstacles``   BoxObstacle, Obstacles, and the same as oriented boxes;
    ``collision``   the gripper, carried cube and arm links as oriented boxes, the
                    separating-axis test, the checks along one move;
    ``paths``       tool orientations (down, tilted), the straight and the transfer poses,
                    the joint path along them (IK solution by IK solution);
    ``timing``      :func:`time_parameterize`;
    ``planner``     :class:`MotionPlanner`, which puts these together;
    ``grasps``      :func:`plan_any_grasp`: the first grasp of a cube that fits (either axis
                    of its faces, narrower openings, tilts), through the planner.
    ``push``        ``plan_push``: the closed fingers slide a cube no grasp fits until one does
                    (imported from ``cube_sorter_robot.motion.push``).
    Names with a leading underscore are shared between these modules and are not for callers
    (``_obb_separated`` is re-exported for the tests).
"""
from __future__ import annotations

from cube_sorter_robot.motion.collision import (
    APPROACH_SAG_M,
    ARM_LINKS,
    ARM_TABLE_CLEARANCE_M,
    CARRIED_CUBE_SHRINK_M,
    COLLISION_LEVER_ARM_M,
    COLLISION_STEP_M,
    FINGER_ROOT_Z_M,
    FINGER_THICKNESS_M,
    FINGER_TIP_Z_M,
    FINGER_WIDTH_M,
    GRIPPER_CLEARANCE_M,
    PALM_CENTER_Z_M,
    PALM_HALF_SIZE_M,
)
from cube_sorter_robot.motion.collision import _obb_separated  # noqa: F401  (tests import it here)
from cube_sorter_robot.motion.grasps import GraspChoice, GraspPlan, plan_any_grasp
from cube_sorter_robot.motion.obstacles import BoxObstacle, Obstacles
from cube_sorter_robot.motion.paths import MAX_JOINT_STEP_RAD, PLACE_TILT_AXES, TILT_STEP_RAD
from cube_sorter_robot.motion.planner import MotionPlanner
from cube_sorter_robot.motion.timing import time_parameterize
from cube_sorter_robot.motion.types import (
    CLOSE_SQUEEZE_M,
    GRIP_WIDTH_TOLERANCE_M,
    GRIPPER_ESTIMATE_BASE_S,
    GRIPPER_SPEED_M_S,
    OBSTACLE_BOX,
    OBSTACLE_CUBE,
    MotionConfig,
    PickRequest,
    Segment,
    Unreachable,
    join_moves,
    with_dwell,
)

__all__ = [
    "MotionConfig",
    "Segment",
    "Unreachable",
    "join_moves",
    "with_dwell",
    "OBSTACLE_BOX",
    "OBSTACLE_CUBE",
    "PickRequest",
    "BoxObstacle",
    "Obstacles",
    "MotionPlanner",
    "GraspChoice",
    "GraspPlan",
    "plan_any_grasp",
    "time_parameterize",
    # constants [m, rad, s]: the gripper's shape, clearances, steps (their modules say more)
    "APPROACH_SAG_M",
    "ARM_LINKS",
    "ARM_TABLE_CLEARANCE_M",
    "CARRIED_CUBE_SHRINK_M",
    "CLOSE_SQUEEZE_M",
    "COLLISION_LEVER_ARM_M",
    "COLLISION_STEP_M",
    "FINGER_ROOT_Z_M",
    "FINGER_THICKNESS_M",
    "FINGER_TIP_Z_M",
    "FINGER_WIDTH_M",
    "GRIP_WIDTH_TOLERANCE_M",
    "GRIPPER_CLEARANCE_M",
    "GRIPPER_ESTIMATE_BASE_S",
    "GRIPPER_SPEED_M_S",
    "MAX_JOINT_STEP_RAD",
    "PALM_CENTER_Z_M",
    "PALM_HALF_SIZE_M",
    "PLACE_TILT_AXES",
    "TILT_STEP_RAD",
]
