"""``MotionPlanner``: the arm's motions for one cube (pick, carry, place), a photo and plain
joint moves, as ``Segment`` lists to send to the robot. No ROS.

How a pick-and-place is put together (its nine segments, the configuration choice, the tilt
search, the timing and the collision checks): the docstring of ``cube_sorter_robot.motion``.
Joint vectors shape (6,) [rad]; lengths [m] in ``base_link``; times [s].
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field, replace

import numpy as np

from cube_sorter_robot.kinematics import CrsKinematics
from cube_sorter_robot.limits import GRIPPER_OPENING_MAX_M
from cube_sorter_robot.motion.collision import check_move
from cube_sorter_robot.motion.obstacles import Obstacles, _Boxes, static_boxes, without_cube
from cube_sorter_robot.motion.paths import (
    _PathFailure, _PosePath, _rot_down, branch_index, follow, follow_many, grasp_option_levels,
    grasp_tilt_level, line_poses, place_option_levels, place_poses, rise_poses, transfer_poses)
from cube_sorter_robot.motion.timing import (path_time_lower_bound, reversed_timing,
                                             time_parameterize, time_parameterize_many)
from cube_sorter_robot.motion.types import (
    BLEND_WAYPOINTS, CLOSE_SQUEEZE_M, GRIPPER_ESTIMATE_BASE_S, GRIPPER_SPEED_M_S, OBSTACLE_CUBE, MotionConfig,
    PickRequest, Segment,
    Unreachable, _Failure, _finite, _xyz, grasp_point)
from cube_sorter_robot.trajectory import JointLimits, Trajectory, rest_to_rest
from cube_sorter_robot.transforms import make_T, rot_z


@dataclass
class _Plan:
    """A candidate: joint paths of the Cartesian segments and the chosen orientations; with
    ``joint_transfer`` the transfer is a joint-space move, ``transfer_qs`` its two ends."""

    order: int
    lift_qs: list[np.ndarray]
    transfer_qs: list[np.ndarray]
    lower_qs: list[np.ndarray]
    R_grasp: np.ndarray
    R_place: np.ndarray
    T_tcp_cube: np.ndarray
    grasp_note: str
    place_note: str
    joint_transfer: bool = False
    transfer_note: str = ""
    moves: dict = field(default_factory=dict)       # label -> points
    duration_s: float = 0.0


#: A cube held tilted by more than this [rad] (a tilted grasp) is set down with the tool tilted
#: as at the grasp first (``LEVEL_PLACE``): released tilted 0.30 rad it fell 50 mm onto its side and
#: the next cube into that box landed on it (stress seed 5101).
CUBE_LEVEL_TOL_RAD = 0.05
#: The place "level" of ``_place_candidates``: per grasp, ``_level_places``.
LEVEL_PLACE = "level"


def _tilt_rad(R: np.ndarray) -> float:
    """The tool's tilt [rad] from pointing down (TCP z = -base z)."""
    return math.acos(max(-1.0, min(1.0, -float(R[2, 2]))))


def _level_places(R_grasp: np.ndarray, place_finger_yaw: float) -> list[tuple[np.ndarray, str]]:
    """The place orientations that set a cube grasped with ``R_grasp`` down as level as it stood:
    the grasp orientation turned about base z so that the fingers close along
    ``place_finger_yaw`` (either way); none for a grasp pointing down (the usual levels do)."""
    tilt = _tilt_rad(R_grasp)
    if tilt <= CUBE_LEVEL_TOL_RAD:
        return []
    finger_yaw = math.atan2(R_grasp[1, 0], R_grasp[0, 0])
    note = (f"place with the tool tilted {tilt:.2f} rad as at the grasp (the cube set down level)")
    return [(rot_z(place_finger_yaw + k * math.pi - finger_yaw) @ R_grasp, note) for k in (0, 1)]


def _round_corner(a: list, b: list, k: int) -> list:
    """Joint path ``a`` then ``b`` (``b`` starts where ``a`` ends), the corner between them replaced
    by a quadratic Bezier curve from ``a[-1 - k]`` over the corner to ``b[k]`` through 2 k + 1
    waypoints (as many as it replaces); ``k`` < 1: the two joined as they are."""
    if k < 1:
        return a + b[1:]
    p0, p1, p2 = np.asarray(a[-1 - k]), np.asarray(a[-1]), np.asarray(b[k])
    t = np.linspace(0.0, 1.0, 2 * k + 1)[:, None]
    curve = (1.0 - t) ** 2 * p0 + 2.0 * (1.0 - t) * t * p1 + t ** 2 * p2
    return a[:-1 - k] + list(curve) + b[k + 1:]


class MotionPlanner:
    """Plans the arm's motions for one cube, a photo and plain joint moves (docstring of
    ``cube_sorter_robot.motion``).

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
        checked against ``self.obstacles`` along the way (docstring of
        ``cube_sorter_robot.motion``).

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
            failure = self._check_move(label, q0, points, static_boxes(self.obstacles, None),
                                       GRIPPER_OPENING_MAX_M, None, self.obstacles.table_z_m)
            if failure is not None:
                raise failure.error()
        return segment

    def plan_rise(self, q_start, to_z_m: float, label: str = "rise") -> Segment:
        """The TCP straight up from where the arm is (its rotation kept) to height ``to_z_m``
        [m]: the way out after the arm stopped somewhere unplanned (an e-stop mid-motion), so
        that the fingers leave the cubes around them vertically. An empty move when the TCP is
        that high already. Not collision-checked: it goes where nothing can stand, away from
        whatever the fingers were near.

        Raises:
            Unreachable: (phase ``label``, ``out_of_reach``) the line leaves the arm's reach.
        """
        q0 = self._joint_vector(q_start, "q_start")
        T_from = self.kinematics.fk_tcp(q0)
        if T_from[2, 3] >= to_z_m:
            return self._move(label, (), q0, q0)
        T_to = T_from.copy()
        T_to[2, 3] = to_z_m
        try:
            qs = follow(q0, line_poses(self.kinematics, T_from, T_to, label, self.config.cartesian_step_m))
        except _PathFailure as error:
            raise error.failure.error() from None
        return self._move(label, tuple(time_parameterize(qs, self.limits)), q0, qs[-1])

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
        """The segments that move ``request``'s cube into its box (docstring of
        ``cube_sorter_robot.motion``).

        Args:
            request: the cube, the place and the carry height.
            q_start: where the arm is now [rad], shape (6,), at rest.
            obstacles: overrides ``self.obstacles`` for this call.

        Returns:
            approach, open, descend, close, lift, transfer, lower, open, retreat: nine
            segments; each move starts where the previous one ended. The fingers open to
            ``request.open_width_m`` when it is given; otherwise to ``open_width_m`` and, when
            every motion with that collides, the same is planned with ``narrow_open_width_m``
            (the gripper segments then open that wide).

        Raises:
            ValueError: malformed input (see ``PickRequest``), or the configuration does not
                fit the cube (opening not wider than the cube, grasp offset beyond its faces).
            Unreachable: no collision-free motion; the message names the phase and why.
        """
        opening = getattr(request, "open_width_m", None)
        if opening is not None:     # the caller chose the opening (motion.grasps)
            planner = self if opening == self.config.open_width_m else MotionPlanner(
                self.kinematics, replace(self.config, open_width_m=opening, narrow_open_width_m=None), self.obstacles)
            return planner._plan_pick_and_place(request, q_start, obstacles)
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
        others = without_cube(obstacles, cube, half)
        target_box = next((b for b in obstacles.boxes if b.contains_xy(place[0], place[1])), None)
        static = static_boxes(others, target_box)
        target_cube = _Boxes.empty()
        target_cube.add(cube, rot_z(request.finger_yaw_rad), (half, half, half),
                        "the cube to pick", OBSTACLE_CUBE)
        rest_bottom_z = place[2] - half
        if target_box is not None:
            rest_bottom_z = max(rest_bottom_z, target_box.floor_top_z_m)
        placed_cube = _Boxes.empty()
        placed_cube.add((place[0], place[1], rest_bottom_z + half),
                        rot_z(request.place_finger_yaw_rad), (half, half, half),
                        "the cube just placed", OBSTACLE_CUBE)

        carry_z = max(request.transfer_center_z_m, cube[2] + cfg.approach_clearance_m,
                      rest_bottom_z + half + cfg.place_release_height_m + cfg.approach_clearance_m)

        grasp_levels = (grasp_option_levels(request.finger_yaw_rad, cfg.max_tilt_rad) if request.grasp_tilt_rad == 0.0
                        else [grasp_tilt_level(request.finger_yaw_rad, request.grasp_tilt_rad)])
        place_levels = place_option_levels(request.place_finger_yaw_rad, place, cfg.max_tilt_rad)
        failures: list[_Failure] = []
        grasp_tcp = grasp_point(request, cfg.grasp_height_offset_m)
        if not any(self.kinematics.reachable_tcp(make_T(R, grasp_tcp))
                   for level in grasp_levels for R, _ in level):
            raise Unreachable(
                f"grasp of the cube at {_xyz(cube)}: no IK solution with the tool pointing down "
                f"or tilted up to {cfg.max_tilt_rad:.2f} rad about the finger axis "
                f"({math.hypot(cube[0], cube[1]):.3f} m from the base axis)", "grasp", out_of_reach=True)
        # Reach of the place with the cube held as by a grasp pointing down (a tilted grasp
        # turns the cube a little in the fingers; that is ignored here).
        T_tcp_cube_down = np.linalg.inv(make_T(_rot_down(request.finger_yaw_rad), grasp_tcp)) @ make_T(
            rot_z(request.finger_yaw_rad), cube)
        memo: dict = {}     # per lift or pose: its TCP, IK branch, reachability (_place_candidates)
        place_reachable = any(
            self._reachable(self._place_poses(R, T_tcp_cube_down, place, rest_bottom_z, carry_z,
                                              size)[0], memo)
            for level in place_levels for R, _ in level)
        if not place_reachable:
            raise Unreachable(
                f"place at {_xyz(place)}: no IK solution pointing down or tilted within "
                f"{cfg.max_tilt_rad:.2f} rad ({math.hypot(place[0], place[1]):.3f} m from the "
                "base axis)", "place", out_of_reach=True)
        # The configuration for the whole pick-and-place: the least grasp tilt that lifts the
        # cube and, with it, the least place tilt that gives complete joint paths (tilts only
        # where pointing down is out of reach or gives no continuous path); a grasp tilt whose
        # lifts reach no place gives way to the next. At that place tilt the candidates with
        # a straight transfer at the carry height come first; only when none exists or every
        # one collides, those with a joint-space transfer (``_place_candidates``). A
        # collision is no reason to tilt.
        lifted = False
        tried = 0
        collisions: list[_Failure] = []
        shared: tuple = ({}, {})        # timings and pick checks kept per lift path
        for grasp_level in grasp_levels:
            lifts_by_option = self._lift_candidates(grasp_level, cube, grasp_tcp, carry_z, q0, failures)
            if not any(lifts for *_, lifts in lifts_by_option):
                continue
            lifted = True
            # a grasp tilted (for reach, or to clear what stands beside the cube) holds the cube
            # tilted in the fingers: the place with the tool tilted as at the grasp sets it down
            # level; first, where such a grasp is among the options (LEVEL_PLACE)
            tilted = any(_tilt_rad(R) > CUBE_LEVEL_TOL_RAD for R, *_ in lifts_by_option)
            for level in ([LEVEL_PLACE] if tilted else []) + list(place_levels):
                for joint in (False, True):
                    candidates = self._place_candidates(level, lifts_by_option, cube, place,
                                                        rest_bottom_z, carry_z, size, failures,
                                                        joint, memo, request.place_finger_yaw_rad)
                    tried += len(candidates)
                    segments = self._fastest_free(candidates, q0, static, target_cube,
                                                  placed_cube, request, obstacles.table_z_m,
                                                  shared, collisions)
                    if segments is not None:
                        return segments
                if tried and level is not LEVEL_PLACE:
                    break
            if tried:
                break
        if collisions:
            first = collisions[0]
            raise first.error(f"{first.message} (the fastest of {tried} configurations; every "
                              "one collides)")
        raise self._unreachable(failures, "no configuration carries the cube to the place"
                                if lifted else "no grasp configuration can lift the cube")

    def _fastest_free(self, candidates: list[_Plan], q0, static, target_cube, placed_cube,
                      request, table_z, shared: tuple, collisions: list) -> list | None:
        """The segments of the fastest candidate without a collision, or None (each
        collision added to ``collisions``): the candidates in the order of their durations,
        fastest first (ties to the earlier), each checked for collisions until one has
        none. A candidate is timed only when its turn may have come: until then it waits
        under a lower bound of its duration (``_duration_bound``), so that the order is the
        one sorting every timed candidate would give."""
        shared_timings, pick_checks = shared
        self._time_lifts(candidates, shared_timings)
        queue = []
        for candidate in candidates:
            bound = self._duration_bound(candidate, q0, shared_timings)
            heapq.heappush(queue, (round(bound, 9), candidate.order, False, candidate))
        while queue:
            _, order, timed, candidate = heapq.heappop(queue)
            if not timed:
                self._time_candidate(candidate, q0, shared_timings)
                heapq.heappush(queue, (round(candidate.duration_s, 9), order, True, candidate))
                continue
            failure = self._check_candidate(candidate, q0, static, target_cube, placed_cube,
                                            request, table_z, pick_checks)
            if failure is None:
                carry = (self._blended_carry(candidate, static, request.cube_size_m, table_z)
                         if self.config.blend_carry else None)
                return self._segments(candidate, q0, request, carry)
            collisions.append(failure)
        return None

    def _blended_carry(self, plan: _Plan, static, size: float, table_z: float) -> tuple | None:
        """The lift, the transfer and the lower of a checked candidate as one timed path that does
        not stop at their two corners (``MotionConfig.blend_carry``), or None where it collides
        (the carried cube and the gripper, as the three are checked) or is no faster, or the
        transfer is a joint-space move. Each corner is a quadratic Bezier curve in joint space from
        ``k`` waypoints before it to ``k`` after it (``_round_corner``): the same IK branch, between
        configurations of the straight segments, within the joint limits."""
        if plan.joint_transfer or not plan.moves:
            return None
        k_lift = min(BLEND_WAYPOINTS, (len(plan.lift_qs) - 1) // 2, (len(plan.transfer_qs) - 1) // 2)
        k_lower = min(BLEND_WAYPOINTS, (len(plan.lower_qs) - 1) // 2, (len(plan.transfer_qs) - 1) // 2)
        if k_lift < 1 and k_lower < 1:
            return None
        path = _round_corner(list(plan.lift_qs), list(plan.transfer_qs), k_lift)
        path = _round_corner(path, list(plan.lower_qs), k_lower)
        points = tuple(time_parameterize(path, self.limits))
        separate = sum(plan.moves[label][-1].time_s for label in ("lift", "transfer", "lower") if plan.moves[label])
        if not points or points[-1].time_s >= separate - 1e-6:
            return None
        if self._check_move("transfer", plan.lift_qs[0], points, static, size, (plan.T_tcp_cube, 0.5 * size),
                            table_z, sag=False) is not None:
            return None
        return points

    @staticmethod
    def _unreachable(failures: list[_Failure], summary: str) -> Unreachable:
        """The Unreachable for path failures: the one that got furthest (the first such)."""
        if not failures:
            return Unreachable(f"grasp: {summary}", "grasp")
        best = max(failures, key=lambda f: f.rank)
        return best.error(f"{best.message} ({summary}; {len(failures)} configurations tried)")

    # ------------------------------------------------------------------ candidates
    def _rise_many(self, starts, path: _PosePath, least_m: float, failures) -> list:
        """Per start (in order), the joint path from it up ``path`` (``rise_poses``, its
        waypoint ``least_m`` [m] up included): all of it, or as far as its IK branch goes
        when that is at least ``least_m`` (the carry height lowered to what this
        configuration reaches); None when not even that (the failure is added to
        ``failures``). ``follow_many``: the same paths and failures as start by start."""
        result = []
        for qs, failure in follow_many(starts, path):
            if failure is not None:
                failures.append(failure.failure)
                reached = path.poses[len(qs) - 1][2, 3] - path.poses[0][2, 3]
                qs = qs if reached >= least_m - 1e-9 else None
            result.append(qs)
        return result

    def _lift_candidates(self, options, cube, grasp_tcp, carry_z, q0, failures):
        """Per grasp orientation option: (R_base_tcp, note, T_tcp_cube, lift joint paths),
        one lift path per IK solution of the grasp pose (the TCP at ``grasp_tcp``; in the
        kinematics' order: nearest to ``q0`` first) whose straight line up is continuous to
        the carry height or, where its branch ends below that, at least
        ``approach_clearance_m`` (``_rise_many``)."""
        cfg = self.config
        result = []
        for R_grasp, note in options:
            T_grasp = make_T(R_grasp, grasp_tcp)
            finger_yaw = math.atan2(R_grasp[1, 0], R_grasp[0, 0])
            T_tcp_cube = np.linalg.inv(T_grasp) @ make_T(rot_z(finger_yaw), cube)
            line = rise_poses(self.kinematics, T_grasp, cfg.approach_clearance_m,
                              T_grasp[2, 3] + carry_z - cube[2], "lift", cfg.cartesian_step_m)
            lifts = [lift for lift in self._rise_many(self.kinematics.ik_tcp(T_grasp, q0), line,
                                                      cfg.approach_clearance_m, failures)
                     if lift is not None]
            result.append((R_grasp, note, T_tcp_cube, lifts))
        return result

    def _place_candidates(self, level, lifts_by_option, cube, place, rest_bottom_z, carry_z,
                          size, failures, joint: bool, memo: dict | None = None,
                          place_finger_yaw: float = 0.0) -> list[_Plan]:
        """The complete candidates of one place tilt level for the lifts found, per lift and
        place orientation. ``joint`` False: the lifts that reach the carry height, the
        transfer at that height and the lower following it, all on the lift's IK branch.
        True: a joint-space transfer from the end of the lift (wherever its branch ended it)
        to the top of a lower on the same IK branch (``_release_on_branch``, then up from
        there as far as that branch goes, reversed): where the carry
        height is out of reach on the way, above the place or at the cube, or a straight
        transfer collides. ``memo`` keeps what depends on a lift or a pose alone (its TCP,
        its IK branch, reachability) for the next call of the same plan."""
        cfg = self.config
        memo = {} if memo is None else memo
        candidates: list[_Plan] = []
        for R_grasp, grasp_note, T_tcp_cube, lifts in lifts_by_option:
            places = _level_places(R_grasp, place_finger_yaw) if level is LEVEL_PLACE else level
            for R_place, place_note in places:
                if not lifts:
                    break
                release, top = self._place_poses(R_place, T_tcp_cube, place, rest_bottom_z,
                                                 carry_z, size)
                if not self._reachable(release, memo):
                    continue
                fields = (R_grasp, R_place, T_tcp_cube, grasp_note, place_note)
                if not joint:
                    transfer = transfer_poses(self.kinematics, R_grasp, R_place, T_tcp_cube,
                                              cube, place, carry_z, cfg.cartesian_step_m)
                    lower = line_poses(self.kinematics, top, release, "lower",
                                       cfg.cartesian_step_m)
                    # the lift's branch must end at the carry height
                    high = [lift_qs for lift_qs in lifts
                            if (self._tcp(lift_qs[-1], memo) @ T_tcp_cube)[2, 3] >= carry_z - 1e-6]
                    transfers = follow_many([lift_qs[-1] for lift_qs in high], transfer)
                    moved = [qs[-1] for qs, failure in transfers if failure is None]
                    lowers = iter(follow_many(moved, lower))
                    for lift_qs, (transfer_qs, failure) in zip(high, transfers):
                        if failure is None:
                            lower_qs, failure = next(lowers)
                        if failure is not None:
                            failures.append(failure.failure)
                            continue
                        candidates.append(_Plan(len(candidates), lift_qs, transfer_qs, lower_qs,
                                                *fields))
                    continue
                rise = rise_poses(self.kinematics, release, cfg.approach_clearance_m,
                                  top[2, 3], "lower", cfg.cartesian_step_m)
                releases = [(lift_qs, self._release_on_branch(lift_qs, rise, memo))
                            for lift_qs in lifts]
                releases = [(lift_qs, q) for lift_qs, q in releases if q is not None]
                rises = self._rise_many([q for _, q in releases], rise, cfg.approach_clearance_m,
                                        failures)
                for (lift_qs, _), qs in zip(releases, rises):
                    if qs is None:
                        continue
                    lower_qs = qs[::-1]
                    z_from = self._tcp(lift_qs[-1], memo)[2, 3]
                    z_to = self._tcp(lower_qs[0], memo)[2, 3]
                    note = (f"a joint-space transfer, the TCP from z {z_from:.3f} to {z_to:.3f} m "
                            f"(no straight transfer at the carry height {carry_z:.3f} m without a "
                            "collision on this configuration's IK branch)")
                    candidates.append(_Plan(len(candidates), lift_qs, [lift_qs[-1], lower_qs[0]],
                                            lower_qs, *fields, joint_transfer=True,
                                            transfer_note=note))
        return candidates

    def _tcp(self, q: np.ndarray, memo: dict) -> np.ndarray:
        """``kinematics.fk_tcp(q)``, kept in ``memo`` by the joint values."""
        key = ("tcp", q.tobytes())
        if key not in memo:
            memo[key] = self.kinematics.fk_tcp(q)
        return memo[key]

    def _reachable(self, T: np.ndarray, memo: dict) -> bool:
        """``kinematics.reachable_tcp(T)``, kept in ``memo`` by the pose."""
        key = ("reach", T.tobytes())
        if key not in memo:
            memo[key] = self.kinematics.reachable_tcp(T)
        return memo[key]

    def _release_on_branch(self, lift_qs, rise: _PosePath, memo: dict) -> np.ndarray | None:
        """The release of ``rise`` on the IK branch of the lift's end (that branch's solution
        nearest it), or None where there is none (a singularity, out of reach)."""
        q_lifted = lift_qs[-1]
        key = ("branch", q_lifted.tobytes())
        if key not in memo:
            memo[key] = branch_index(self.kinematics, q_lifted)
        branch = memo[key]
        if branch is None:
            return None
        return self.kinematics.nearest_solution(rise.all_branches()[0][branch:branch + 1],
                                                q_lifted)

    def _place_poses(self, R_place, T_tcp_cube, place, rest_bottom_z, carry_z, size):
        """``paths.place_poses`` with this planner's opening and release height."""
        return place_poses(R_place, T_tcp_cube, place, rest_bottom_z, carry_z, size,
                           self.config.open_width_m, self.config.place_release_height_m)

    def _approach(self, plan: _Plan, q0: np.ndarray, shared: dict) -> tuple:
        """The approach of a candidate, timed (rest to rest); kept in ``shared`` per lift path."""
        key = ("approach", id(plan.lift_qs))
        if key not in shared:
            shared[key] = tuple(rest_to_rest(q0, plan.lift_qs[-1], self.limits))
        return shared[key]

    def _time_pick(self, plan: _Plan, q0: np.ndarray, shared: dict) -> tuple:
        """The approach and the lift of a candidate, timed; ``shared`` keeps them per lift
        path (the candidates that share it share them)."""
        key = ("lift", id(plan.lift_qs))
        if key not in shared:
            shared[key] = tuple(time_parameterize(plan.lift_qs, self.limits))
        return self._approach(plan, q0, shared), shared[key]

    def _time_lifts(self, candidates: list[_Plan], shared: dict) -> None:
        """Time the lifts of the candidates not timed yet, all at once (the same points as
        one by one, ``time_parameterize_many``), into ``shared`` as ``_time_pick`` keeps them."""
        todo = {}
        for plan in candidates:
            key = ("lift", id(plan.lift_qs))
            if key not in shared:
                todo[key] = plan.lift_qs
        for key, points in zip(todo, time_parameterize_many(list(todo.values()), self.limits)):
            shared[key] = tuple(points)

    def _duration_bound(self, plan: _Plan, q0: np.ndarray, shared: dict) -> float:
        """A lower bound [s] of the duration ``_time_candidate`` gives: the approach and the
        lift timed (they are shared by the candidates of one lift path), the transfer and the
        lower at least ``path_time_lower_bound``."""
        approach, lift = self._time_pick(plan, q0, shared)
        return ((approach[-1].time_s if approach else 0.0)
                + 2.0 * (lift[-1].time_s if lift else 0.0)
                + path_time_lower_bound(plan.transfer_qs, self.limits)
                + 2.0 * path_time_lower_bound(plan.lower_qs, self.limits))

    def _time_candidate(self, plan: _Plan, q0: np.ndarray, shared: dict) -> None:
        """Time the approach, lift, transfer and lower of a candidate, and its total motion
        duration: the descent and the retreat follow the lift's and the lower's joint paths
        backwards and take as long (gripper estimates are left out: they do not depend on
        the candidate). ``shared`` keeps the approach and lift timings per lift path, and
        the timings of the transfers and lowers by their waypoints (candidates of other
        lifts often share a lower)."""
        lim = self.limits
        approach, lift = self._time_pick(plan, q0, shared)
        paths = {"lower": plan.lower_qs}
        if not plan.joint_transfer:
            paths["transfer"] = plan.transfer_qs
        keys = {label: ("path", np.array(qs).tobytes()) for label, qs in paths.items()}
        todo = [label for label in paths if keys[label] not in shared]
        for label, points in zip(todo, time_parameterize_many([paths[k] for k in todo], lim)):
            shared[keys[label]] = tuple(points)
        transfer = (shared[keys["transfer"]] if "transfer" in keys
                    else tuple(rest_to_rest(plan.transfer_qs[0], plan.transfer_qs[-1], lim)))
        plan.moves = {"approach": approach, "lift": lift, "transfer": transfer,
                      "lower": shared[keys["lower"]]}

        def end(points):
            return points[-1].time_s if points else 0.0

        plan.duration_s = (end(approach) + 2.0 * end(lift) + end(plan.moves["transfer"])
                           + 2.0 * end(plan.moves["lower"]))

    def _complete_moves(self, plan: _Plan) -> None:
        """Add the descent and the retreat to ``plan.moves``: the lift and the lower run
        backwards (``reversed_timing``)."""
        if "descend" not in plan.moves:
            plan.moves["descend"] = tuple(reversed_timing(plan.lift_qs[0], plan.moves["lift"]))
            plan.moves["retreat"] = tuple(reversed_timing(plan.lower_qs[0],
                                                          plan.moves["lower"]))

    def _check_candidate(self, plan: _Plan, q0, static: _Boxes, target_cube: _Boxes,
                         placed_cube: _Boxes, request: PickRequest, table_z: float,
                         pick_checks: dict) -> _Failure | None:
        """Collision checks of every move of a candidate; the first failure or None.

        The approach, the descent and the lift depend on the grasp configuration only: their
        results are kept in ``pick_checks`` (by lift path) for the candidates that share it;
        a transfer, a lower or a retreat by its timed points (shared by the candidates whose
        joint paths are the same, ``_time_candidate``) and the cube's place in the fingers.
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
            if label in ("approach", "descend", "lift"):
                key = (id(plan.lift_qs), label)
            elif label == "retreat":            # the lower's points run backwards
                key = (id(plan.moves["lower"]), label)
            else:                               # timings are kept per path (_time_candidate)
                key = (id(points), label, plan.T_tcp_cube.tobytes(), plan.joint_transfer)
            if key in pick_checks:
                failure = pick_checks[key]
            else:
                failure = self._check_move(label, starts[label], points, boxes, opening, carry,
                                           table_z, sag=label == "approach" or (
                                               label == "transfer" and plan.joint_transfer))
                pick_checks[key] = failure
            if failure is not None:
                return failure
        return None

    def _check_move(self, label, q_start, points, boxes: _Boxes, opening_m: float,
                    carried, table_z: float, sag: bool | None = None) -> _Failure | None:
        """``collision.check_move`` with this planner's arm and validation limits (``sag``:
        as there; None: for the ``"approach"`` only)."""
        return check_move(self.kinematics, self.validation_limits, label, q_start, points, boxes,
                          opening_m, carried, table_z, sag)

    # ------------------------------------------------------------------ segments
    def _segments(self, plan: _Plan, q0, request: PickRequest, carry: tuple | None = None) -> list[Segment]:
        cfg = self.config
        close_width = max(0.0, request.cube_size_m - CLOSE_SQUEEZE_M)
        ends = {"approach": plan.lift_qs[-1], "descend": plan.lift_qs[0],
                "lift": plan.lift_qs[-1], "transfer": plan.transfer_qs[-1],
                "lower": plan.lower_qs[-1], "retreat": plan.lower_qs[0]}
        starts = {"approach": q0, "descend": plan.lift_qs[-1], "lift": plan.lift_qs[0],
                  "transfer": plan.lift_qs[-1], "lower": plan.transfer_qs[-1],
                  "retreat": plan.lower_qs[-1]}
        notes = {"descend": plan.grasp_note, "lift": plan.grasp_note,
                 "transfer": "; ".join(n for n in (plan.grasp_note, plan.place_note,
                                                   plan.transfer_note) if n),
                 "lower": plan.place_note, "retreat": plan.place_note}

        def move(label):
            return self._move(label, plan.moves[label], starts[label], ends[label],
                              notes.get(label, ""))

        def gripper(label, opening, previous, q):
            duration = GRIPPER_ESTIMATE_BASE_S + abs(opening - previous) / GRIPPER_SPEED_M_S
            return Segment("gripper", label, opening_m=float(opening), duration_s=duration, q_end=q)

        if carry is None:
            moves = [move("lift"), move("transfer"), move("lower")]
        else:                       # one move through the corners (MotionConfig.blend_carry)
            note = "; ".join(dict.fromkeys(n for n in (notes["lift"], notes["transfer"], notes["lower"]) if n))
            moves = [self._move("lift+transfer+lower", carry, starts["lift"], ends["lower"], note)]
        return [move("approach"),
                gripper("open", cfg.open_width_m, GRIPPER_OPENING_MAX_M, ends["approach"]),
                move("descend"),
                gripper("close", close_width, cfg.open_width_m, ends["descend"]),
                *moves,
                gripper("open", cfg.open_width_m, request.cube_size_m, ends["lower"]),
                move("retreat")]

    def _move(self, label, points, q_start, q_end, note: str = "") -> Segment:
        """A "move" Segment, validated the way robot_node validates (tolerance 0)."""
        points = tuple(points)
        if points:
            # Never fails for the planner's own output; a failure here is a bug in this package.
            Trajectory.build(points, q_start, self.validation_limits, tolerance=0.0)
        duration = points[-1].time_s if points else 0.0
        return Segment("move", label, points, duration_s=float(duration), q_end=q_end, note=note)

    def _joint_vector(self, q, name: str) -> np.ndarray:
        try:
            vector = np.array(q, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be 6 joint positions [rad], got {q!r}") from None
        if vector.shape != (6,) or not np.all(np.isfinite(vector)):
            raise ValueError(f"{name} must be 6 finite joint positions [rad], got {q!r}")
        return vector
