"""Messages <-> the state machine's events and commands, for coordinator_node (no rclpy).

Each ``*_event`` reads one message into a cell_machine event (the message types' fields are
documented in cube_sorter_interfaces/msg); each ``*_msg`` builds the message of a command. A message
that cannot be true (a pose not in base_link, a number that is not finite, an unknown robot state)
raises ValueError; ``checked`` makes a subscription callback that drops it with a warning.
"""
from __future__ import annotations

import math

from geometry_msgs.msg import Pose, PoseArray
from sensor_msgs.msg import JointState

from cube_sorter_interfaces.msg import CoordinatorState, GripperCommand, Marker, MarkerArray, PickList
from cube_sorter_robot.robot_client import StatusView, stamp_s
from cube_sorter_robot.trajectory import JOINT_NAMES
from cube_sorter_robot.transforms import matrix_from_quat_wxyz

from .cell_events import (JointsEvent, Log, MarkersEvent, PickListEvent, PickView, PublishBlocked, PublishState,
                          RobotStatusEvent, TriggerAnswer, UnsolvableView)
from .workspace import CellGeometry, SeenCube

def checked(feed, logger, to_event, topic: str):
    """A subscription callback: ``feed(to_event(msg))``, or a warning (throttled) when the message is malformed."""
    def callback(msg) -> None:
        try:
            event = to_event(msg)
        except ValueError as exc:
            logger.warning(f"{topic}: message dropped: {exc}", throttle_duration_sec=5.0)
            return
        feed(event)
    return callback


#: No coordinate [m], angle [rad] or joint position [rad] of the cell is larger than this.
PLAUSIBLE_MAX = 100.0


def _plausible(v: float) -> bool:
    return math.isfinite(v) and abs(v) <= PLAUSIBLE_MAX


def _finite(what: str, *values) -> None:
    if not all(map(_plausible, values)):
        raise ValueError(f"{what} is not finite (or beyond {PLAUSIBLE_MAX:g})")


def _in_base_link(header, what: str) -> None:
    if header.frame_id != "base_link":
        raise ValueError(f"{what} in frame '{header.frame_id[:40]}', not base_link")


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _xyz(p) -> tuple[float, float, float]:
    return (float(p.x), float(p.y), float(p.z))


def _yaw(q) -> float:
    """The yaw [rad] of a geometry_msgs/Quaternion that turns about base z (a flat cube's marker)."""
    return 2.0 * math.atan2(q.z, q.w)


def status_event(msg) -> RobotStatusEvent:
    if msg.state > 3:
        raise ValueError(f"unknown robot state {msg.state}")
    return RobotStatusEvent(StatusView.of(msg))


def joints_event(msg: JointState) -> JointsEvent:
    """None positions when the message lacks one of the six arm joints."""
    pos = dict(zip(msg.name, msg.position))
    q = [pos.get(j) for j in JOINT_NAMES]
    gripper = pos.get("gripper")
    return JointsEvent(stamp_s(msg.header.stamp), None if None in q or not all(map(_plausible, q)) else q,
                       float(gripper) if gripper is not None and _plausible(gripper) else None)


def pick_list_event(msg: PickList) -> PickListEvent:
    _in_base_link(msg.header, "pick list")
    for k, p in enumerate(msg.picks):
        _finite(f"picks[{k}]", *_xyz(p.cube_pose.position), p.cube_pose.orientation.w, p.cube_pose.orientation.z,
                p.finger_yaw_rad, *_xyz(p.place_position), p.place_finger_yaw_rad, p.transfer_height_m)
    for k, u in enumerate(msg.unsolvable):
        _finite(f"unsolvable[{k}]", *_xyz(u.position), u.yaw_rad)
    picks = tuple(PickView(marker_id=int(p.cube_marker_id), layer=int(p.layer), center_m=_xyz(p.cube_pose.position),
                           yaw_rad=_yaw(p.cube_pose.orientation), finger_yaw_rad=float(p.finger_yaw_rad),
                           box_id=int(p.box_marker_id), place_center_m=_xyz(p.place_position),
                           place_finger_yaw_rad=float(p.place_finger_yaw_rad), transfer_z_m=float(p.transfer_height_m))
                  for p in msg.picks)
    unsolvable = tuple(UnsolvableView(int(u.cube_marker_id), _xyz(u.position), float(u.yaw_rad), bool(u.is_virtual),
                                      u.reason) for u in msg.unsolvable)
    return PickListEvent(stamp_ns=stamp_ns(msg.header.stamp), working_layer=int(msg.working_layer), picks=picks,
                         unsolvable=unsolvable,
                         assignment=tuple((int(a.cube_marker_id), int(a.box_marker_id)) for a in msg.assignment),
                         sorted_count=len(msg.sorted_cube_ids), message=msg.message,
                         refused=bool(msg.refused))


def markers_event(msg: MarkerArray, geometry: CellGeometry) -> MarkersEvent:
    """The cubes of one photo (flat ones with their layer, tilted ones refused by the detector) and
    its boxes (their floor's centre from the marker, ``geometry`` giving the tab's offset)."""
    _in_base_link(msg.header, "markers")
    cubes, boxes = [], []
    for k, m in enumerate(msg.markers):
        if m.kind == Marker.KIND_BOX:
            q = m.pose.orientation
            _finite(f"markers[{k}]", *_xyz(m.pose.position), q.w, q.x, q.y, q.z)
            R = matrix_from_quat_wxyz(q.w, q.x, q.y, q.z)   # its x axis on the table, as the planner takes it
            boxes.append(geometry.box_of_marker(int(m.marker_id), _xyz(m.pose.position), math.atan2(R[1, 0], R[0, 0])))
            continue
        if m.kind not in (Marker.KIND_CUBE, Marker.KIND_REFUSED_CUBE):
            continue
        _finite(f"markers[{k}]", *_xyz(m.pose.position), m.pose.orientation.w, m.pose.orientation.z)
        tilted = m.kind == Marker.KIND_REFUSED_CUBE
        cubes.append(SeenCube(_xyz(m.pose.position), 0.0 if tilted else _yaw(m.pose.orientation), int(m.layer),
                              tilted))
    return MarkersEvent(stamp_ns(msg.header.stamp), tuple(cubes), tuple(boxes))


def log(logger, cmd: Log) -> None:
    """A Log command on the node's logger (one call per severity: rclpy refuses a second
    severity from one call site)."""
    if cmd.level == "error":
        logger.error(cmd.text)
    elif cmd.level == "warning":
        logger.warning(cmd.text)
    else:
        logger.info(cmd.text)


def write_report(recorder, report_dir: str, logger, what: str) -> None:
    """run_report.json (``recorder``) into ``report_dir`` ('' = none); a failure is one error line."""
    if report_dir:
        try:
            logger.info(f"{what} written to {recorder.write(report_dir)}")
        except OSError as exc:
            logger.error(f"{what} not written: {exc}")


def trigger_answer(call) -> TriggerAnswer | None:
    """The event of a camera/trigger ``call``: its future (None while it is in flight), or the
    text of why it could not be made (a str: a failed answer at once); None for no call."""
    if isinstance(call, str):
        return TriggerAnswer(False, call)
    if call is None or not call.done():
        return None
    res = call.result()
    return TriggerAnswer(res is not None and res.success, res.message if res else "no response")


def log_final_state(logger, result) -> None:
    """The answer of sim/write_final_state (None: no answer) on one line."""
    if result is not None and result.success:
        logger.info(f"ground truth written to {result.message}")
    else:
        logger.error(f"final_state.json not written: {result.message if result else 'no answer'}")


def gripper_msg(opening_m: float) -> GripperCommand:
    return GripperCommand(opening_m=float(opening_m), max_force_n=0.0)


def blocked_msg(cmd: PublishBlocked, stamp) -> PoseArray:
    msg = PoseArray()
    msg.header.frame_id = "base_link"
    msg.header.stamp = stamp
    for x, y, z in cmd.positions_m:
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = float(x), float(y), float(z)
        pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def state_msg(cmd: PublishState, stamp) -> CoordinatorState:
    msg = CoordinatorState(state=cmd.state, previous_state=cmd.previous_state, message=cmd.message,
                           cubes_sorted=cmd.cubes_sorted, cubes_skipped=cmd.cubes_skipped,
                           cubes_total=cmd.cubes_total, current_cube_id=cmd.current_cube_id)
    msg.header.stamp = stamp
    return msg
