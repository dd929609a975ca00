"""planner_node: turns each set of detected markers into a pick list (the seed's algorithm).

    ros2 run cube_sorter_planner planner_node
    ros2 topic echo /planner/pick_list --once

Subscribes:
    vision/markers      cube_sorter_interfaces/MarkerArray   poses in base_link; one message = one photo
    coordinator/blocked_cubes  geometry_msgs/PoseArray       TRANSIENT_LOCAL; centres of cubes the
                        coordinator found no collision-free motion for: not graspable in the
                        next plans (unsolvable "motion_blocked") until it sends a new list
Publishes:
    planner/pick_list   cube_sorter_interfaces/PickList      TRANSIENT_LOCAL depth 1 (a late
                        subscriber gets the last plan)
Services:
    planner/reset       std_srvs/Trigger     forget boxes and assignment (a new run)
Parameters (the algorithm is planning.py's; the defaults are the seed's rules):
    cell_file (str, read-only)       the cell file: cube size, box ids and sizes, box marker
                                     placement, no positions (config/cell.yaml); the boxes are
                                     the ones the first photo shows
    sorted_distance_m (0.100), neighbour_distance_m (0.070), dot_threshold (0.70),
    transfer_clearance_m (0.03), allow_box_sharing (true)
    order_unsorted_only (false), order_metric ("row_sum" | "nearest_to_robot"),
    use_slots (false), collision_aware_transfer (false)     the seed authors' improvements
    slot_layers (1, 1..3)            with use_slots: levels of slots stacked in a box
    relax_when_stuck (false)         when no cube is graspable by the neighbour rule, plan the
                                     rest anyway (fingers along the axis with more room)
    per_stack (false)                plan the top cube of every stack, highest layer first,
                                     not only the highest layer's cubes
A message the planner refuses (NaN pose, duplicate cube, cube id among the box ids, cube under
the table, no boxes at the first photo) is dropped with a warning, and the pick list carries the
reason in ``message`` with no picks; the node never crashes on input.
"""
from __future__ import annotations

import math

from geometry_msgs.msg import Point, Pose, PoseArray
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from cube_sorter_interfaces.msg import BoxAssignment, Marker, MarkerArray, Pick, PickList, UnsolvableCube

from .planning import ORDER_METRICS, BoxDetection, CubeDetection, PlannerConfig, PlannerState, plan
from cube_sorter_robot.cell import default_cell_file, load_cell
from cube_sorter_robot.node_main import CheckedParameters, run_node
from cube_sorter_robot.transforms import matrix_from_quat_wxyz, quat_wxyz_of_yaw

#: a photo's MarkerArray is a few kB (about 110 bytes a marker; 40 cubes, 5 faces each: 22 kB)
MAX_MARKERS_BYTES = 512 * 1024

ALGORITHM_PARAMS = {
    # name: (default, description, range or None)
    "sorted_distance_m": (0.100, "a cube closer (xy) than this to its box is sorted [m]", (0.0, 1.0)),
    "neighbour_distance_m": (0.070, "neighbours for the grasp rule are closer than this [m]", (0.0, 0.5)),
    "dot_threshold": (0.70, "|u . x_marker| above this: the neighbour lies along x", (0.0, 1.0)),
    "transfer_clearance_m": (0.03, "gap under a carried cube during the transfer [m]", (0.0, 0.5)),
    "allow_box_sharing": (True, "several cube kinds may share a box when kinds > boxes", None),
    "order_unsorted_only": (False, "order by row sums of the unsorted cubes only", None),
    "order_metric": ("row_sum", "row_sum (seed) | nearest_to_robot", None),
    "use_slots": (False, "place cubes on a grid of slots inside each box", None),
    "slot_layers": (1, "with use_slots: levels of slots stacked in a box", (1, 3)),
    "relax_when_stuck": (False, "when every remaining cube has neighbours on both axes, plan them "
                         "anyway (the motion planner's finger check decides)", None),
    "collision_aware_transfer": (False, "carry just above what stands in the way", None),
    "per_stack": (False, "plan the top of every stack, highest layer first, not only the highest layer", None),
}


def yaw_pose(x: float, y: float, z: float, yaw_rad: float) -> Pose:
    """A Pose at (x, y, z) [m] turned by ``yaw_rad`` about base z."""
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = float(x), float(y), float(z)
    pose.orientation.w, _, _, pose.orientation.z = quat_wxyz_of_yaw(yaw_rad)
    return pose


def _point(p) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


class PlannerNode(CheckedParameters, Node):
    PARAMETER_CHECKS = {"order_metric": lambda v: None if v in ORDER_METRICS else
                        f"it takes one of {', '.join(ORDER_METRICS)}"}

    def __init__(self, **kwargs):
        super().__init__("planner_node", **kwargs)
        self.declare_parameter("cell_file", default_cell_file(), ParameterDescriptor(
            description="cell YAML: cube size, box ids and sizes (no positions)", read_only=True))
        for name, (default, text, rng) in ALGORITHM_PARAMS.items():
            desc = ParameterDescriptor(description=text)
            if rng is not None and isinstance(default, int) and not isinstance(default, bool):
                desc.integer_range = [IntegerRange(from_value=rng[0], to_value=rng[1], step=1)]
            elif rng is not None:
                desc.floating_point_range = [FloatingPointRange(from_value=rng[0], to_value=rng[1], step=0.0)]
            self.declare_parameter(name, default, desc)

        from cube_sorter_robot.scene import aruco_dictionary_size

        self.cell = load_cell(self.get_parameter("cell_file").value)
        self.dictionary_size = aruco_dictionary_size(self.cell.dictionary)
        self.config = self._make_config({})  # raises ValueError naming a bad parameter
        self.state = PlannerState()
        self.plans_published = 0
        self.plans_refused = 0
        self.markers_dropped = 0   # vision/markers messages too large to be a photo
        qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(PickList, "planner/pick_list", qos)
        self.create_subscription(MarkerArray, "vision/markers", self._on_markers_raw, 10, raw=True)
        self.motion_blocked: list[tuple[float, float, float]] = []
        self.create_subscription(PoseArray, "coordinator/blocked_cubes", self._on_blocked, qos)
        self.create_service(Trigger, "planner/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"planner_node: cell '{self.cell.name}' (cube {self.cell.cube_size_m} m, box ids "
            f"{list(self.cell.box_marker_ids)}), order {self.config.order_metric}, "
            f"slots {self.config.use_slots}")

    # -- configuration ---------------------------------------------------------------------
    def _make_config(self, overrides: dict) -> PlannerConfig:
        values = {name: self.get_parameter(name).value for name in ALGORITHM_PARAMS}
        values.update(overrides)
        return PlannerConfig(
            cube_size_m=self.cell.cube_size_m,
            box_marker_ids=tuple(self.cell.box_marker_ids),
            box_inner_size_m=tuple(self.cell.box_inner_size_m),
            box_wall_height_m=self.cell.box_wall_height_m,
            **values)

    def _on_set_parameters(self, params) -> SetParametersResult:
        overrides = {p.name: p.value for p in params if p.name in ALGORITHM_PARAMS}
        if not overrides:
            return SetParametersResult(successful=True)
        try:
            self.config = self._make_config(overrides)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_reset(self, request, response):
        self.state = PlannerState()
        response.success, response.message = True, "planner state cleared (boxes, assignment)"
        return response

    # -- planning --------------------------------------------------------------------------
    def detections_from_msg(self, msg: MarkerArray):
        """(cubes, boxes, refused cube positions) of one MarkerArray; ValueError names a bad entry."""
        from cube_sorter_robot.scene import box_from_marker_pose

        if msg.header.frame_id != "base_link":
            raise ValueError(f"markers are in frame '{msg.header.frame_id}', expected base_link "
                             "(marker_detector_node publishes them there)")
        size = self.cell.cube_size_m
        cubes, boxes, refused = [], [], []
        for k, m in enumerate(msg.markers):
            p = m.pose.position
            pos = (p.x, p.y, p.z)
            if not all(math.isfinite(v) for v in pos):
                raise ValueError(f"markers[{k}] (id {m.marker_id}): NaN or infinite position")
            if not 0 <= m.marker_id < self.dictionary_size:
                raise ValueError(f"markers[{k}]: id {m.marker_id} is not in {self.cell.dictionary} "
                                 f"(ids 0..{self.dictionary_size - 1})")
            if m.kind == Marker.KIND_CUBE and m.layer >= 0 and abs(p.z - (m.layer + 0.5) * size) > 0.5 * size:
                raise ValueError(f"markers[{k}] (id {m.marker_id}): layer {m.layer} does not match its height "
                                 f"z = {p.z:.3f} m (layer k has its centre at (k + 0.5) * {size} m)")
            if m.kind == Marker.KIND_REFUSED_CUBE:
                refused.append(pos)
                continue
            q = m.pose.orientation
            norm2 = q.w ** 2 + q.x ** 2 + q.y ** 2 + q.z ** 2
            if not math.isfinite(norm2) or abs(norm2 - 1) > 0.01:
                raise ValueError(f"markers[{k}] (id {m.marker_id}): orientation is not a unit quaternion")
            R = matrix_from_quat_wxyz(q.w, q.x, q.y, q.z)
            if m.kind == Marker.KIND_BOX:
                x, y, yaw = box_from_marker_pose(self.cell, pos, R)
                boxes.append(BoxDetection(int(m.marker_id), (x, y, 0.0), yaw))
            elif m.kind == Marker.KIND_CUBE:
                yaw = math.atan2(R[1, 0], R[0, 0])
                layer = int(m.layer) if m.layer >= 0 else None
                cubes.append(CubeDetection(int(m.marker_id), pos, yaw, layer))
            else:
                raise ValueError(f"markers[{k}] (id {m.marker_id}): unknown kind {m.kind}")
        return cubes, boxes, refused

    def _on_blocked(self, msg: PoseArray) -> None:
        points = [(p.position.x, p.position.y, p.position.z) for p in msg.poses]
        if msg.header.frame_id != "base_link":
            self.get_logger().warning(f"coordinator/blocked_cubes in frame '{msg.header.frame_id[:40]}', "
                                      "not base_link: dropped")
            return
        if not all(math.isfinite(v) and abs(v) <= 100.0 for xyz in points for v in xyz):
            self.get_logger().warning("coordinator/blocked_cubes with a position that is not finite or beyond "
                                      "100 m: dropped")
            return
        self.motion_blocked = points
        if points:
            self.get_logger().info(f"{len(points)} cube(s) blocked for now: " + ", ".join(
                f"({x:.3f}, {y:.3f}, {z:.3f})" for x, y, z in points))

    def _on_markers_raw(self, data: bytes) -> None:
        """The size is checked before the message is taken apart: a flood of huge ones would
        otherwise keep this node from the photos."""
        if len(data) > MAX_MARKERS_BYTES:
            self.markers_dropped += 1
            self.get_logger().warning(f"markers refused: a message of {len(data)} bytes, more than any photo "
                                      f"gives (at most {MAX_MARKERS_BYTES}): dropped", throttle_duration_sec=5.0)
            return
        self._on_markers(deserialize_message(data, MarkerArray))

    def _on_markers(self, msg: MarkerArray) -> None:
        out = PickList()
        out.header.stamp = msg.header.stamp      # a copy: msg.header's frame_id is checked below
        out.header.frame_id = "base_link"
        try:
            cubes, boxes, refused = self.detections_from_msg(msg)
            result = plan(cubes, boxes, self.config, self.state, motion_blocked_m=self.motion_blocked,
                          occupied_m=refused)
        except ValueError as exc:
            self.plans_refused += 1
            self.get_logger().warning(f"markers refused: {exc}")
            out.working_layer = -1
            out.message = f"refused: {exc}"
            out.refused = True
            out.assignment = self._assignment_msgs(self.state.assignment)
            self.pub.publish(out)
            return
        self.state = result.state
        self.pub.publish(self.plan_to_msg(result, cubes, out))
        self.plans_published += 1

    @staticmethod
    def _assignment_msgs(assignment) -> list[BoxAssignment]:
        return [BoxAssignment(cube_marker_id=int(c), box_marker_id=int(b))
                for c, b in sorted(assignment.items())]

    def plan_to_msg(self, result, cubes, out: PickList) -> PickList:
        out.working_layer = -1 if result.working_layer is None else int(result.working_layer)
        for p in result.picks:
            pick = Pick()
            pick.cube_marker_id = int(p.marker_id)
            pick.layer = int(p.layer)
            pick.cube_pose = yaw_pose(*p.position_m, p.yaw_rad)
            pick.grasp_axis = p.grasp_axis
            pick.finger_yaw_rad = float(p.finger_yaw_rad)
            pick.box_marker_id = int(p.box_marker_id)
            pick.slot_index = -1 if p.slot_index is None else int(p.slot_index)
            pick.place_position = _point(p.place_position_m)
            pick.place_finger_yaw_rad = float(p.place_finger_yaw_rad)
            pick.transfer_height_m = float(p.transfer_height_m)
            out.picks.append(pick)
        out.transfer_height_m = max((p.transfer_height_m for p in out.picks), default=0.0)
        for u in result.unsolvable:
            out.unsolvable.append(UnsolvableCube(
                cube_marker_id=int(u.marker_id), position=_point(u.position_m), layer=int(u.layer),
                yaw_rad=float(cubes[u.detection_index].yaw_rad), is_virtual=False, reason=f"{u.reason}: {u.detail}" if u.detail else u.reason))
        for v in result.virtual_cubes:
            src = cubes[v.source_index]
            out.unsolvable.append(UnsolvableCube(
                cube_marker_id=-1, position=_point(v.position_m), layer=int(v.layer), yaw_rad=float(v.yaw_rad),
                is_virtual=True,
                reason=f"virtual: hidden under the unsolvable cube id {src.marker_id}"))
        out.assignment = self._assignment_msgs(result.assignment)
        out.sorted_cube_ids = [int(cubes[i].marker_id) for i in result.sorted_cubes]
        out.full_boxes = [int(b) for b in result.full_boxes]
        if result.working_layer is None and len(result.sorted_cubes) < len(cubes):
            out.message = "no graspable cube in any layer"
        elif result.relaxed:
            out.message = ("neighbour rule relaxed: every remaining cube has neighbours along and "
                           "across its marker (relax_when_stuck)")
        return out


def main(args=None) -> int:
    return run_node(PlannerNode, "planner_node", args=args)

if __name__ == "__main__":
    raise SystemExit(main())
