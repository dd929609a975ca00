"""coordinator_node: the seed's state machine that sorts every cube (spec.md, "The state machine").

    ros2 run cube_sorter_planner coordinator_node --ros-args -p use_sim_time:=true

States (published on coordinator/state with progress, every transition logged):
    INIT       open the gripper, move to the soft-home pose (the crs97 backend homes at start)
    PHOTO      rotate joint 1 out of the camera's view (folding the arm on the way), wait
               until the arm has stopped,
               trigger a frame (stamped after the move), wait for its markers' pick list
    BOXES      first photo only: the planner fixes the boxes and the id-to-box assignment
    LAYER      the planner's working layer; nothing graspable left -> DONE
    ORDER      the planner's order of the working layer (cubes skipped before are left out)
    SORT_CUBE  approach, open, descend, close, lift, transfer, lower, open, retreat; a cube out
               of reach is reported and skipped; a grasp that closes on nothing, or a cube still
               where it was at the next photo, is retried once, then reported and skipped; a
               cube whose every motion would hit other cubes (the forearm over a tower in front
               of its box) is *blocked*: sent to the planner on coordinator/blocked_cubes, which
               then plans around it, and retried after the next cube placed (at most
               ``MAX_BLOCKS`` times)
    DONE       every cube sorted or reported; writes the report when report_dir is set
    ERROR      a robot error or e-stop: motion stops, the reason is published
Driven by a timer and callbacks; nothing blocks inside a callback.

Subscribes: planner/pick_list (PickList, TRANSIENT_LOCAL), robot/status (RobotStatus),
    joint_states (JointState), vision/debug_image (Image, for before.png / after.png)
Publishes: robot/joint_trajectory, robot/gripper_command, coordinator/state (CoordinatorState,
    TRANSIENT_LOCAL), coordinator/blocked_cubes (geometry_msgs/PoseArray, TRANSIENT_LOCAL)
Calls: camera/trigger (std_srvs/Trigger), sim/write_final_state (when it exists)
Parameters: scene_file (geometry), report_dir ("" = no report), speed_scale (0.95),
    photo_timeout_s (wall, 30), move_timeout_s (sim, 30), max_photos (200)
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field, replace

import numpy as np
from geometry_msgs.msg import Pose, PoseArray
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from cube_sorter_interfaces.msg import CoordinatorState, GripperCommand, Marker, MarkerArray, PickList, RobotStatus

from .run_report import RunRecorder
from cube_sorter_robot.free_space import clear_points, polar_grid
from cube_sorter_robot.node_main import run_node
from cube_sorter_robot.trajectory_ros import trajectory_to_msg

JOINTS = tuple(f"joint_{i}" for i in range(1, 7))
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
SAME_CUBE_M = 0.02       # a cube of the same id within this xy distance is the same cube
GRIPPER_SETTLE_S = 0.15  # sim seconds the opening must stay put to count as settled
RELEASE_ABOVE_WALL_M = 0.005  # the carried cube's bottom this far above the box walls when released


def _default_scene() -> str:
    return os.path.join(os.environ.get("CUBE_SORTER_CONFIG", "config"), "scenes", "default.yaml")


def _t(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


#: A cube blocked by others this many times (with cubes placed in between) is skipped for good.
MAX_BLOCKS = 10
#: Phases of a pick-and-place after the grasp: blocked there, the cube is parked on the table.
PLACE_PHASES = ("transfer", "lower", "place", "retreat")
#: Park spots: on this grid of radii [m] and azimuths [deg], at least PARK_CLEARANCE_M (xy) from
#: every cube seen and PARK_BOX_CLEARANCE_M from every box centre; the nearest few are planned.
PARK_RADII_M = (0.40, 0.44, 0.48, 0.52)
PARK_AZIMUTHS_DEG = tuple(range(-50, 51, 5))
PARK_CLEARANCE_M = 0.09
PARK_BOX_CLEARANCE_M = 0.16
PARK_TRIES = 8


def park_spots(cube_xy_m, box_xy_m, from_xy_m) -> list[tuple[float, float]]:
    """Free places on the table to set a cube down for later, nearest to ``from_xy_m`` first:
    the PARK grid less what is within PARK_CLEARANCE_M of a cube or PARK_BOX_CLEARANCE_M of a box."""
    free = clear_points(polar_grid(PARK_RADII_M, PARK_AZIMUTHS_DEG), cube_xy_m, PARK_CLEARANCE_M,
                        box_xy_m, PARK_BOX_CLEARANCE_M)
    spots = [(float(x), float(y)) for x, y in free]
    start = np.asarray(from_xy_m, dtype=float)
    return sorted(spots, key=lambda q: (math.hypot(q[0] - start[0], q[1] - start[1]), q))


def release_height_m(place_z_m: float, cube_size_m: float, wall_height_m: float,
                     floor_thickness_m: float) -> float:
    """Where the carried cube's centre is when the fingers open over its place in a box.

    The fingers open above the box walls and the cube drops the rest of the way, so open
    fingers never touch a wall or the cube in the next slot. A place on top of a cube (a
    second level of slots) may have cubes beside it on its own level, as high as the cube
    put there will be: the fingers then open above those (the cube's bottom clears the top of
    its own level), and the cube drops one cube size onto the one below."""
    release = max(place_z_m, floor_thickness_m + wall_height_m + RELEASE_ABOVE_WALL_M + cube_size_m / 2)
    on_a_cube = place_z_m - cube_size_m / 2 > floor_thickness_m + cube_size_m / 2
    if on_a_cube:
        release = max(release, place_z_m + cube_size_m + RELEASE_ABOVE_WALL_M)
    return release


@dataclass
class CubeRecord:
    """What happened to one physical cube (identified by id and where it was first seen)."""

    marker_id: int
    first_xy: tuple[float, float]
    first_z: float = 0.0
    attempts: int = 0
    outcome: str = "pending"          # sorted | skipped | failed | pending | blocked
    blocks: int = 0                   # times its motion was found blocked by other cubes
    parks: int = 0                    # times it was set down on the table for later
    reason: str = ""
    box: int = -1
    times: dict = field(default_factory=dict)   # phase -> [sim s, wall s]

    def matches(self, marker_id: int, xyz) -> bool:
        """The same physical cube: same id, same place (a stack holds cubes of one id at one xy)."""
        return (marker_id == self.marker_id and abs(xyz[2] - self.first_z) < SAME_CUBE_M
                and math.hypot(xyz[0] - self.first_xy[0], xyz[1] - self.first_xy[1]) < SAME_CUBE_M)


class CoordinatorNode(Node):
    def __init__(self, **kwargs):
        super().__init__("coordinator_node", **kwargs)
        self.declare_parameter("scene_file", _default_scene(), ParameterDescriptor(
            description="scene YAML giving the cell's geometry", read_only=True))
        self.declare_parameter("report_dir", "", ParameterDescriptor(
            description="directory for run_report.json, before/after images, timeline; '' = none",
            read_only=True))
        self.declare_parameter("speed_scale", 0.95, ParameterDescriptor(
            description="fraction of the A465 velocity/acceleration limits used",
            floating_point_range=[FloatingPointRange(from_value=0.05, to_value=1.0, step=0.0)], read_only=True))
        self.declare_parameter("photo_timeout_s", 30.0, ParameterDescriptor(
            description="wall seconds to wait for a photo's pick list", read_only=True))
        self.declare_parameter("move_timeout_s", 60.0, ParameterDescriptor(
            description="seconds (node clock) a move may take beyond its planned duration", read_only=True))
        self.declare_parameter("exit_when_done", False, ParameterDescriptor(
            description="end the process after DONE (exit 0) or ERROR (exit 2), once the report is written",
            read_only=True))
        self.declare_parameter("max_photos", 200, ParameterDescriptor(
            description="stop (DONE with a warning) after this many photos",
            integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)], read_only=True))

        from cube_sorter_robot.kinematics import CrsKinematics
        from cube_sorter_robot.scene import load_scene

        from cube_sorter_robot.motion import MotionConfig, MotionPlanner, Obstacles

        self.scene = load_scene(self.get_parameter("scene_file").value)
        self.kin = CrsKinematics()
        self._Obstacles = Obstacles
        self.motion = MotionPlanner(self.kin, MotionConfig(speed_scale=self.get_parameter("speed_scale").value))
        self.report_dir = self.get_parameter("report_dir").value
        self.recorder = RunRecorder(self.scene.name)

        group = ReentrantCallbackGroup()
        # the state machine and the inputs that advance it share one mutually exclusive group:
        # never two steps at once, and a step runs as soon as robot/status or joint_states arrive
        self._machine = MutuallyExclusiveCallbackGroup()
        self.traj_pub = self.create_publisher(JointTrajectory, "robot/joint_trajectory", 10)
        self.grip_pub = self.create_publisher(GripperCommand, "robot/gripper_command", 10)
        self.state_pub = self.create_publisher(CoordinatorState, "coordinator/state", LATCHED)
        self.blocked_pub = self.create_publisher(PoseArray, "coordinator/blocked_cubes", LATCHED)
        self.blocked: list[tuple[CubeRecord, tuple[float, float, float]]] = []
        self._publish_blocked()   # a restarted coordinator clears what an earlier one sent
        self.create_subscription(PickList, "planner/pick_list", self._on_pick_list, LATCHED, callback_group=group)
        # every cube of a photo, not only the working layer's: the obstacles of its motions
        self._markers: dict[tuple[int, int], MarkerArray] = {}
        self.create_subscription(MarkerArray, "vision/markers", self._on_markers,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
                                 callback_group=group)
        self.create_subscription(RobotStatus, "robot/status", self._on_status, LATCHED, callback_group=self._machine)
        self.create_subscription(JointState, "joint_states", self._on_joints, 10, callback_group=self._machine)
        self.create_subscription(Image, "vision/debug_image", self._on_debug_image,
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
                                 callback_group=group)
        self.trigger = self.create_client(Trigger, "camera/trigger", callback_group=group)
        from cube_sorter_interfaces.srv import WriteFinalState

        self._WriteFinalState = WriteFinalState
        self.final_state_client = self.create_client(WriteFinalState, "sim/write_final_state", callback_group=group)
        self.finished = False          # the run is over and everything is written
        self.exit_code = 0

        self.status: RobotStatus | None = None
        self.q: np.ndarray | None = None
        self.gripper_samples: list[tuple[float, float]] = []
        self.pick_list: PickList | None = None
        self.debug_image: Image | None = None
        self.cubes: list[CubeRecord] = []
        self.queue = []
        self.segments = []
        self.current = None
        self.photo_count = 0
        self.first_photo_done = False
        self._before_saved = False
        self.state = ""
        self._enter("INIT", "starting")
        self._q_ref = None           # joint positions at the end of the last move
        self._wait = None            # the condition the state machine waits for ...
        self._cont = None            # ... and what it does then
        self._then = None
        self._rec = None
        self._traj_count = 0
        self.create_timer(0.02, self._tick, callback_group=self._machine)

    # -- inputs ----------------------------------------------------------------------------
    def _on_status(self, msg: RobotStatus) -> None:
        self.status = msg
        self._tick()

    def _on_joints(self, msg: JointState) -> None:
        try:
            pos = dict(zip(msg.name, msg.position))
            self.q = np.array([pos[j] for j in JOINTS])
        except KeyError:
            self.get_logger().warning("joint_states without the six arm joints: dropped", throttle_duration_sec=5.0)
            return
        if "gripper" in pos:
            self.gripper_samples.append((_t(msg.header.stamp), pos["gripper"]))
            del self.gripper_samples[:-200]
        if self._wait is not None:
            self._tick()

    def _on_pick_list(self, msg: PickList) -> None:
        self.pick_list = msg

    def _on_debug_image(self, msg: Image) -> None:
        self.debug_image = msg
        if self.first_photo_done and not self._before_saved:
            # the first photo's detections, drawn: the scene before anything moved
            self._before_saved = bool(self.recorder.save_image("before", msg, self.report_dir))

    # -- state machine ---------------------------------------------------------------------
    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _enter(self, state: str, why: str) -> None:
        prev = self.state
        self.state = state
        self.get_logger().info(f"[{state}] {why}")
        self.recorder.transition(state, self.now_s(), time.monotonic(), why)
        self._publish_state(prev, why)

    def _publish_state(self, prev: str = "", why: str = "") -> None:
        msg = CoordinatorState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.state = self.state
        msg.previous_state = prev
        msg.cubes_sorted = sum(c.outcome == "sorted" for c in self.cubes)
        msg.cubes_skipped = sum(c.outcome in ("skipped", "failed") for c in self.cubes)
        msg.cubes_total = len(self.cubes)
        msg.current_cube_id = self.current.marker_id if self.current is not None else -1
        msg.message = why
        self.state_pub.publish(msg)

    def _fail(self, why: str) -> None:
        if self.state not in ("ERROR", "DONE"):
            self._enter("ERROR", why)
            self._finish()

    def _tick(self) -> None:
        try:
            self._step()
        except Exception as exc:  # a bug must not kill the node silently: report and stop
            self.get_logger().error(f"coordinator failure: {exc!r}")
            self._fail(f"internal error: {exc!r}")

    def _after(self, predicate, then) -> None:
        """Run ``then`` once ``predicate()`` holds (checked on every tick)."""
        self._wait = predicate
        self._cont = then

    def _step(self) -> None:
        if self.state in ("DONE", "ERROR"):
            return
        st = self.status
        if st is not None and st.state in (RobotStatus.STATE_ERROR, RobotStatus.STATE_ESTOP):
            self._fail(f"robot {st.state_name}: {st.last_error}")
            return
        if self._wait is not None:
            if not self._wait() or self.state in ("DONE", "ERROR"):
                return
            fn, self._wait, self._cont = self._cont, None, None
            fn()
            return
        handler = getattr(self, f"_do_{self.state.lower()}", None)
        if handler is not None:
            handler()

    # INIT -----------------------------------------------------------------------------------
    def _do_init(self) -> None:
        if self.status is None or self.q is None:
            self.get_logger().info("waiting for robot_node (robot/status, joint_states)", throttle_duration_sec=5.0)
            return
        if not self.trigger.service_is_ready():
            self.get_logger().info("waiting for camera_node (camera/trigger)", throttle_duration_sec=5.0)
            return
        if self.status.state == RobotStatus.STATE_MOVING:
            # a restarted coordinator: the arm may still run the last trajectory it was sent
            self.get_logger().info("waiting for the arm to finish its motion", throttle_duration_sec=5.0)
            return
        self._gripper(self.motion.config.open_width_m)
        seg = self.motion.plan_joint_move(self.q_start(), self.kin.q_default_seed, "home")
        self.segments = [seg]
        self._run_segments(then=lambda: self._enter("PHOTO", "soft home reached"))

    # PHOTO ----------------------------------------------------------------------------------
    def _do_photo(self) -> None:
        if self.photo_count >= self.get_parameter("max_photos").value:
            self._enter("DONE", f"stopped after {self.photo_count} photos (max_photos)")
            self._finish()
            return
        self.photo_count += 1
        self._photo_t0 = (self.now_s(), time.monotonic())
        self.segments = [self.motion.plan_photo(self.q_start())]
        self._run_segments(then=self._take_photo)

    def _take_photo(self) -> None:
        """Trigger a frame stamped after the move; wait for the pick list planned from it.

        A camera frame is large and travels best-effort (sensor-data QoS): when no pick list
        comes within ``retrigger_s`` wall seconds the frame is requested again.
        """
        # a frame is fresh when the state it shows is not older than the moment the arm stopped
        self._photo_requested_at = getattr(self, "_last_finish_stamp", 0.0)
        self.pick_list_before = self.pick_list
        deadline = time.monotonic() + self.get_parameter("photo_timeout_s").value
        retrigger_s = 5.0
        attempt = {"future": self.trigger.call_async(Trigger.Request()), "sent": time.monotonic(), "n": 1}

        def photo_ready() -> bool:
            now = time.monotonic()
            if now > deadline:
                if attempt.get("error"):
                    self._fail(f"camera trigger failed for photo_timeout_s ({attempt['n']} tries): "
                               f"{attempt['error']}; is camera_node getting sim/world_state?")
                else:
                    self._fail(f"no pick list for the photo within photo_timeout_s ({attempt['n']} frames "
                               "requested): is marker_detector_node running?")
                return False
            fut = attempt["future"]
            if fut.done():
                res = fut.result()
                if res is None or not res.success:
                    # the camera may not have its first world state / frame yet: ask again
                    # (after 0.5 s) until photo_timeout_s
                    why = res.message if res else "no response"
                    attempt["error"] = why
                    if now - attempt["sent"] < 0.5:
                        return False
                    self.get_logger().warning(f"camera trigger failed ({why}): trying again",
                                              throttle_duration_sec=5.0)
                    attempt.update(future=self.trigger.call_async(Trigger.Request()), sent=now, n=attempt["n"] + 1)
                    return False
                attempt["error"] = ""
                pl = self.pick_list
                if (pl is not None and pl is not self.pick_list_before
                        and _t(pl.header.stamp) >= self._photo_requested_at - 1e-9):
                    # the markers it was planned from (the motions' obstacles) come with it
                    attempt.setdefault("pick_list_at", now)
                    key = (pl.header.stamp.sec, pl.header.stamp.nanosec)
                    return key in self._markers or now - attempt["pick_list_at"] > 1.0
                if now - attempt["sent"] > retrigger_s:
                    self.get_logger().warning("no pick list for the frame yet: requesting another frame")
                    attempt.update(future=self.trigger.call_async(Trigger.Request()), sent=now, n=attempt["n"] + 1)
            return False

        self._after(photo_ready, self._photo_taken)

    def _photo_taken(self) -> None:
        sim, wall = self._photo_t0
        self.recorder.add_phase("perceive", self.now_s() - sim, time.monotonic() - wall)
        pl = self.pick_list
        if pl.message.startswith("refused"):
            self._fail(f"the planner refused the photo: {pl.message}")
            return
        self._update_cube_records(pl)
        self.motion.obstacles = self._obstacles(pl)
        if not self.first_photo_done:
            self.first_photo_done = True
            img = self.debug_image
            if img is not None and _t(img.header.stamp) >= self._photo_requested_at - 1e-9:
                self._before_saved = bool(self.recorder.save_image("before", img, self.report_dir))
            self._enter("BOXES", "boxes: " + ", ".join(
                f"id {a.cube_marker_id} -> box {a.box_marker_id}" for a in pl.assignment))
        self.recorder.assignment = {int(a.cube_marker_id): int(a.box_marker_id) for a in pl.assignment}
        self._enter("LAYER", f"working layer {pl.working_layer}, {len(pl.picks)} picks, "
                             f"{len(pl.unsolvable)} unsolvable, {len(pl.sorted_cube_ids)} sorted")
        picks = [p for p in pl.picks if not self._skipped(p)]
        if not picks:
            left = [c for c in self.cubes if c.outcome in ("pending", "blocked")]
            skipped = len(pl.picks)
            if not left and not skipped and not pl.unsolvable:
                why = "every cube is sorted"
            else:
                why = (f"nothing left to pick: {skipped} picks skipped before, {len(pl.unsolvable)} "
                       f"unsolvable, {len(left)} cubes never pickable")
            for c in left:
                why_not = next((u.reason for u in pl.unsolvable if not u.is_virtual and c.matches(
                    u.cube_marker_id, (u.position.x, u.position.y, u.position.z))), "")
                c.outcome = "skipped"
                c.reason = (f"never pickable: {why_not}" if why_not else
                            c.reason or "never pickable (not in the last pick list)")
            self._enter("DONE", why)
            self._finish()
            return
        self.queue = picks
        self._enter("ORDER", "order: " + ", ".join(str(p.cube_marker_id) for p in picks))

    def _update_cube_records(self, pl: PickList) -> None:
        seen = [(p.cube_marker_id, (p.cube_pose.position.x, p.cube_pose.position.y, p.cube_pose.position.z))
                for p in pl.picks]
        seen += [(u.cube_marker_id, (u.position.x, u.position.y, u.position.z))
                 for u in pl.unsolvable if not u.is_virtual]
        for marker_id, xyz in seen:
            rec = next((c for c in self.cubes if c.matches(marker_id, xyz)), None)
            if rec is None:
                self.cubes.append(CubeRecord(int(marker_id), (float(xyz[0]), float(xyz[1])), float(xyz[2])))
            elif rec.outcome == "sorted":
                # still where we picked it: the last attempt did not move it
                rec.outcome = "pending"
                rec.reason = "was still in place at the next photo"
        sorted_count = len(pl.sorted_cube_ids)
        self.recorder.sorted_seen = sorted_count

    def _on_markers(self, msg: MarkerArray) -> None:
        self._markers[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg
        while len(self._markers) > 8:
            self._markers.pop(next(iter(self._markers)))

    def _obstacles(self, pl: PickList):
        """What stands on the table according to this photo and the boxes: every cube detected
        in the photo the pick list was planned from, with the column of cubes a stacked one
        stands on, which the camera cannot see (the picks, the unsolvable cubes and the virtual
        ones are among those). Without that photo's markers: the pick list's cubes only."""
        from cube_sorter_robot.motion import BoxObstacle

        centres, yaws = [], []
        size = self.scene.cube_size
        markers = self._markers.get((pl.header.stamp.sec, pl.header.stamp.nanosec))
        if markers is None:
            self.get_logger().warning("no vision/markers message with the pick list's stamp: the motions "
                                      "avoid only the cubes of the working layer", throttle_duration_sec=10.0)
        for m in (markers.markers if markers is not None else []):
            if m.kind == Marker.KIND_REFUSED_CUBE:      # a tilted cube: it stands there anyway
                centres.append((m.pose.position.x, m.pose.position.y, m.pose.position.z))
                yaws.append(0.0)
                continue
            if m.kind != Marker.KIND_CUBE:
                continue
            q = m.pose.orientation
            yaw = 2.0 * math.atan2(q.z, q.w)
            x, y = m.pose.position.x, m.pose.position.y
            for k in range(max(int(m.layer), 0) + 1):   # the cube and the column under it
                z = m.pose.position.z if k == m.layer else (k + 0.5) * size
                centres.append((x, y, z))
                yaws.append(yaw)
        if markers is None:
            for p in pl.picks:
                q = p.cube_pose.orientation
                centres.append((p.cube_pose.position.x, p.cube_pose.position.y, p.cube_pose.position.z))
                yaws.append(2.0 * math.atan2(q.z, q.w))
            for u in pl.unsolvable:
                centres.append((u.position.x, u.position.y, u.position.z))
                yaws.append(u.yaw)
        sc = self.scene
        boxes = tuple(BoxObstacle(center_xy_m=(b.x, b.y), yaw_rad=b.yaw, inner_size_m=tuple(sc.box_inner_size),
                                  wall_thickness_m=sc.box_wall_thickness, wall_height_m=sc.box_wall_height)
                      for b in sc.boxes)
        return self._Obstacles(cube_centers_m=np.array(centres, dtype=float).reshape(-1, 3),
                               cube_yaws_rad=np.array(yaws, dtype=float), cube_size_m=sc.cube_size, boxes=boxes)

    def _park(self, pick, req, rec: CubeRecord, exc, t_plan: float) -> bool:
        """The cube can be taken but not put into its box (cubes in the way of the arm there):
        set it down on a free spot of the table instead, to be sorted from there later."""
        from cube_sorter_robot.motion import Unreachable

        obstacles = self.motion.obstacles
        cube_xy = obstacles.cube_centers_m[:, :2] if obstacles is not None else np.zeros((0, 2))
        boxes = [(b.x, b.y) for b in self.scene.boxes]
        size = self.scene.cube_size
        for x, y in park_spots(cube_xy, boxes, req.cube_center_m[:2])[:PARK_TRIES]:
            park = replace(req, place_center_m=(x, y, 0.5 * size))
            try:
                segments = self.motion.plan_pick_and_place(park, self.q_start())
            except (Unreachable, ValueError):
                continue
            self.recorder.add_phase("plan", 0.0, time.monotonic() - t_plan)
            self.segments = segments
            self.get_logger().warning(f"cube id {rec.marker_id} cannot go into box {pick.box_marker_id} now "
                                      f"({exc}); parking it on the table at ({x:.3f}, {y:.3f})")
            self._enter("SORT_CUBE", f"cube id {rec.marker_id} parked at ({x:.3f}, {y:.3f}) for later")

            def parked() -> None:
                rec.first_xy, rec.first_z = (x, y), 0.5 * size
                rec.outcome, rec.reason = "pending", f"parked at ({x:.3f}, {y:.3f}): {exc}"
                rec.parks += 1
                self.current = None
                self._unblock()
                self._enter("ORDER", f"cube id {rec.marker_id} parked")

            self._run_segments(then=parked, rec=rec)
            return True
        return False

    def _publish_blocked(self) -> None:
        msg = PoseArray()
        msg.header.frame_id = "base_link"
        msg.header.stamp = self.get_clock().now().to_msg()
        for _, (x, y, z) in self.blocked:
            pose = Pose()
            pose.position.x, pose.position.y, pose.position.z = float(x), float(y), float(z)
            pose.orientation.w = 1.0
            msg.poses.append(pose)
        self.blocked_pub.publish(msg)

    def _unblock(self) -> None:
        """A cube was placed: what blocked the others may have gone; they are tried again."""
        if not self.blocked:
            return
        for rec, _ in self.blocked:
            if rec.outcome == "blocked":
                rec.outcome = "pending"
        self.blocked = []
        self._publish_blocked()

    def _skipped(self, pick) -> bool:
        p = pick.cube_pose.position
        rec = next((c for c in self.cubes if c.matches(pick.cube_marker_id, (p.x, p.y, p.z))), None)
        return rec is not None and rec.outcome in ("skipped", "failed", "blocked")

    # ORDER / SORT_CUBE ------------------------------------------------------------------------
    def _do_order(self) -> None:
        if not self.queue:
            self._enter("PHOTO", "the order is done: a fresh photo")
            return
        pick = self.queue.pop(0)
        p = pick.cube_pose.position
        xy = (p.x, p.y)
        rec = next((c for c in self.cubes if c.matches(pick.cube_marker_id, (p.x, p.y, p.z))), None)
        if rec is None:
            rec = CubeRecord(int(pick.cube_marker_id), xy, p.z)
            self.cubes.append(rec)
        if rec.attempts >= 2:
            rec.outcome = "failed"
            rec.reason = f"still in place after {rec.attempts} attempts ({rec.reason})"
            self.get_logger().warning(f"cube id {rec.marker_id} skipped: {rec.reason}")
            return  # next tick: the next cube of the order
        self.current = rec
        rec.attempts += 1
        rec.box = int(pick.box_marker_id)
        self._enter("SORT_CUBE", f"cube id {rec.marker_id} at ({xy[0]:.3f}, {xy[1]:.3f}) -> box "
                                 f"{pick.box_marker_id} (attempt {rec.attempts})")
        self._sort_cube(pick, rec)

    def _sort_cube(self, pick, rec: CubeRecord) -> None:
        from cube_sorter_robot.motion import PickRequest, Unreachable

        t_plan = time.monotonic()
        p = pick.cube_pose.position
        sc = self.scene
        release_z = release_height_m(pick.place_position.z, sc.cube_size, sc.box_wall_height,
                                     sc.box_wall_thickness)
        req = PickRequest(cube_center_m=(p.x, p.y, p.z), finger_yaw_rad=pick.finger_yaw,
                          place_center_m=(pick.place_position.x, pick.place_position.y, release_z),
                          place_finger_yaw_rad=pick.place_finger_yaw,
                          transfer_center_z_m=pick.transfer_height, cube_size_m=self.scene.cube_size)
        try:
            self.segments = self.motion.plan_pick_and_place(req, self.q_start())
        except (Unreachable, ValueError) as exc:
            if isinstance(exc, Unreachable) and exc.obstacle.startswith("the cube") and rec.blocks < MAX_BLOCKS:
                # other cubes are in the way: plan around it now, try again once they have moved
                rec.blocks += 1
                rec.attempts -= 1
                if exc.phase in PLACE_PHASES and self._park(pick, req, rec, exc, t_plan):
                    return
                rec.outcome, rec.reason = "blocked", f"blocked by other cubes: {exc}"
                self.blocked.append((rec, (p.x, p.y, p.z)))
                self._publish_blocked()
                self.get_logger().warning(f"cube id {rec.marker_id} blocked for now ({rec.blocks}/{MAX_BLOCKS}): {exc}")
                self.recorder.add_phase("plan", 0.0, time.monotonic() - t_plan)
                self.current = None
                self._enter("ORDER", f"cube id {rec.marker_id} blocked by other cubes")
                return
            if isinstance(exc, Unreachable):
                why = "out of reach" if "IK" in str(exc) or "reach" in str(exc) else f"no motion ({exc.phase or 'plan'})"
            else:
                why = "impossible request"
            rec.outcome, rec.reason = "skipped", f"{why}: {exc}"
            self.get_logger().warning(f"cube id {rec.marker_id} skipped: {exc}")
            self.recorder.add_phase("plan", 0.0, time.monotonic() - t_plan)
            self.current = None
            self._enter("ORDER", f"cube id {rec.marker_id} skipped ({why})")
            return
        plan_s = time.monotonic() - t_plan
        self.recorder.add_phase("plan", 0.0, plan_s)
        motion_s = sum(seg.duration_s for seg in self.segments)
        self.get_logger().info(f"cube id {rec.marker_id}: motion planned in {plan_s:.2f} s "
                               f"({len(self.segments)} segments, {motion_s:.1f} s of motion)")
        self._cube_t0 = (self.now_s(), time.monotonic())

        def done() -> None:
            if rec.outcome == "pending":
                rec.outcome = "sorted"
                rec.reason = ""
            self._unblock()
            self.recorder.cube_done(rec, self.now_s() - self._cube_t0[0], time.monotonic() - self._cube_t0[1])
            self.get_logger().info(f"cube id {rec.marker_id} placed in box {rec.box} "
                                   f"({sum(c.outcome == 'sorted' for c in self.cubes)}/{len(self.cubes)})")
            self.current = None
            self._enter("ORDER", f"cube id {rec.marker_id} placed")

        self._run_segments(then=done, rec=rec)

    # segment execution --------------------------------------------------------------------
    def _run_segments(self, then, rec: CubeRecord | None = None) -> None:
        self._then = then
        self._rec = rec
        self._next_segment()

    def _next_segment(self) -> None:
        if not self.segments:
            then, self._then = self._then, None
            then()
            return
        seg = self.segments.pop(0)
        self._seg_t0 = (self.now_s(), time.monotonic(), seg)
        if seg.kind == "move":
            self._send_trajectory(seg)
        else:
            self._gripper(seg.opening_m)
            t_cmd = self.now_s()
            self._after(lambda: self._gripper_settled(t_cmd), self._segment_done)

    def q_start(self) -> np.ndarray:
        """Where the next move starts: the end of the last move (the robot holds it there), or
        the measured joints before the first move (joint_states may lag a fast simulation)."""
        return self._q_ref.copy() if self._q_ref is not None else self.q.copy()

    def _segment_done(self) -> None:
        sim0, wall0, seg = self._seg_t0
        if seg.kind == "move":
            self._q_ref = np.asarray(seg.q_end, dtype=float)
        phase = "grip" if seg.kind == "gripper" else "move"
        self.recorder.add_phase(phase, self.now_s() - sim0, time.monotonic() - wall0, seg.label)
        if seg.kind == "gripper" and seg.label == "close" and self._rec is not None:
            width = self.gripper_samples[-1][1] if self.gripper_samples else 0.0
            expected = self.motion.expected_grip_width_m(self.scene.cube_size)
            if width < expected - 0.006:
                rec = self._rec
                self.get_logger().warning(f"grasp of cube id {rec.marker_id} closed on nothing "
                                          f"(fingers at {width * 1000:.1f} mm)")
                self.recorder.retries += 1
                if rec.attempts >= 2:
                    rec.outcome, rec.reason = "failed", "the grasp closed on nothing twice"
                else:
                    rec.reason = "the grasp closed on nothing; retried after the next photo"
                    rec.outcome = "pending_retry"
                # abandon this cube: open the fingers, lift straight up, take a fresh photo
                lift = [s for s in self.segments if s.label == "lift"][:1]
                self.segments = [replace(seg, kind="gripper", label="open", points=(), duration_s=0.3,
                                         opening_m=self.motion.config.open_width_m)] + lift
                self._then = self._abandon_cube
        self._next_segment()

    def _abandon_cube(self) -> None:
        rec = self.current
        if rec is not None and rec.outcome == "pending_retry":
            rec.outcome = "pending"
        self.current = None
        self.queue = []  # the scene changed under us: take a fresh photo
        self._enter("PHOTO", "grasp failed: a fresh photo")

    def _send_trajectory(self, seg) -> None:
        self._traj_count += 1
        tid = f"coord-{self._traj_count}-{seg.label}"
        msg = trajectory_to_msg(seg.points, tid, JOINTS)
        refused_before = self.status.trajectories_refused if self.status else 0
        deadline = self.now_s() + seg.duration_s + self.get_parameter("move_timeout_s").value
        if not msg.points:  # already there
            self._after(lambda: True, self._segment_done)
            return
        self.traj_pub.publish(msg)

        def finished() -> bool:
            st = self.status
            if st is None:
                return False
            if st.trajectories_refused > refused_before and tid in st.last_error:
                self._fail(f"robot refused {tid}: {st.last_error}")
                return False
            if self.now_s() > deadline:
                self._fail(f"{tid} did not finish in time")
                return False
            if st.last_finished_trajectory == tid:
                self._last_finish_stamp = _t(st.header.stamp)  # robot time when the arm stopped
                return True
            return False

        self._after(finished, self._segment_done)

    def _gripper(self, opening_m: float) -> None:
        self.grip_pub.publish(GripperCommand(opening=float(opening_m), max_force=0.0))

    def _gripper_settled(self, t_cmd: float) -> bool:
        samples = [w_t for w_t in self.gripper_samples if w_t[0] >= t_cmd]
        if not samples or samples[-1][0] - t_cmd < GRIPPER_SETTLE_S:
            if self.now_s() - t_cmd > 10.0:
                self._fail("the gripper reports no opening on joint_states")
            return False
        recent = [w for t, w in samples if t >= samples[-1][0] - GRIPPER_SETTLE_S]
        return max(recent) - min(recent) < 3e-4

    # DONE -----------------------------------------------------------------------------------
    def _finish(self) -> None:
        self.exit_code = 0 if self.state == "DONE" else 2
        self.recorder.save_image("after", self.debug_image, self.report_dir)
        self.recorder.cubes = self.cubes
        self.recorder.finished(self.state, self.now_s(), time.monotonic())
        if self.report_dir:
            path = self.recorder.write(self.report_dir)
            self.get_logger().info(f"run report written to {path}")
        self._publish_state(self.state, self.recorder.summary_line())
        self.get_logger().info(self.recorder.summary_line())
        if self.report_dir and self.final_state_client.service_is_ready():
            req = self._WriteFinalState.Request(path=os.path.join(os.path.abspath(self.report_dir), "final_state.json"),
                                                scene_name=self.scene.name)
            fut = self.final_state_client.call_async(req)

            def written(f) -> None:
                res = f.result()
                if res is None or not res.success:
                    self.get_logger().error(f"final_state.json not written: {res.message if res else 'no answer'}")
                else:
                    self.get_logger().info(f"ground truth written to {res.message}")
                self.finished = True

            fut.add_done_callback(written)
        else:
            self.finished = True


def main(args=None) -> int:
    def keep_spinning(node) -> bool:
        return not (node.get_parameter("exit_when_done").value and node.finished)

    return run_node(CoordinatorNode, "coordinator_node", threads=2, keep_spinning=keep_spinning,
                    exit_code=lambda node: node.exit_code if node.get_parameter("exit_when_done").value else 0,
                    args=args)

if __name__ == "__main__":
    raise SystemExit(main())
