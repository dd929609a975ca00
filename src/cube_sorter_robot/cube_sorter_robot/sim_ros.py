"""ROS side of a simulation (the mujoco backend, the twin's world): /clock, /sim/world_state,
final_state.json, and through the node's callbacks /joint_states and robot/status.

Called from the simulation thread after every slice of physics (``on_sim_tick``); rclpy
publishers may be used from any thread.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock

from cube_sorter_interfaces.msg import BoxState, CubeState, WorldState
from cube_sorter_interfaces.srv import WriteFinalState

from .mujoco_backend import BodyPose, SimRunner, SimSnapshot, write_json_atomic
from .trajectory import JOINT_NAMES


def sim_time_msg(t_s: float) -> Time:
    ns = int(round(t_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def pose_from(position, quaternion_wxyz) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    w, x, y, z = (float(v) for v in quaternion_wxyz)
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = w, x, y, z
    return pose


def pose_from_matrix(T: np.ndarray) -> Pose:
    from .mujoco_backend import _quat_wxyz

    return pose_from(T[:3, 3], _quat_wxyz(T[:3, :3]))


class SimPublisher:
    """Publishes what ``backend`` (a SimRunner) simulates, through ``node``'s publishers.

    ``joint_states(stamp)`` is called with every slice's sim time (robot_node publishes
    /joint_states from its backend there; None: the node publishes none, the twin's world);
    ``motion_ended()`` when a trajectory has just ended (robot_node's status, at once)."""

    def __init__(self, node, backend: SimRunner, joint_states: Callable[[Time], None] | None = None,
                 motion_ended: Callable[[], None] | None = None):
        self.node = node
        self.backend = backend
        self._joint_states = joint_states
        self._motion_ended = motion_ended
        self.clock_pub = node.create_publisher(Clock, "clock", QoSProfile(depth=10))
        self.world_pub = node.create_publisher(WorldState, "sim/world_state", 10)
        node.create_service(WriteFinalState, "sim/write_final_state", self._on_write_final_state)
        self.last_snapshot: SimSnapshot | None = None
        self._boxes_msgs = None
        self._told_problem: str | None = None

    def _box_msgs(self, boxes: tuple[BodyPose, ...]) -> list[BoxState]:
        if self._boxes_msgs is None:
            size = [float(v) for v in self.backend.scene.box_inner_size_m]
            self._boxes_msgs = [BoxState(marker_id=int(b.marker_id),
                                         pose=pose_from(b.position_m, b.quaternion_wxyz), inner_size_m=size)
                                for b in boxes]
        return self._boxes_msgs

    def on_sim_tick(self, snap: SimSnapshot) -> None:
        problem = getattr(self.backend, "checkpoint_problem", None)
        if problem and problem != self._told_problem:
            self._told_problem = problem
            self.node.get_logger().warning(f"{problem} (a restarted robot_node would start from an older state)")
        try:
            self._publish(snap)
        except Exception as exc:  # the context is shut down while the node stops: end quietly
            if "context" not in str(exc):
                raise
            self.backend.stop_soon()

    def _publish(self, snap: SimSnapshot) -> None:
        was_moving = self.last_snapshot.moving if self.last_snapshot is not None else False
        self.last_snapshot = snap
        stamp = sim_time_msg(snap.sim_time_s)
        self.clock_pub.publish(Clock(clock=stamp))
        if self._joint_states is not None:
            self._joint_states(stamp)
        ws = WorldState()
        ws.header.stamp = stamp
        ws.header.frame_id = "base_link"
        ws.joint_names = list(JOINT_NAMES)
        ws.joint_positions = [float(v) for v in snap.q_rad]
        ws.flange_pose = pose_from_matrix(snap.T_base_flange)
        ws.gripper_opening_m = float(snap.gripper_opening_m)
        ws.cubes = [CubeState(name=c.name, marker_id=int(c.marker_id),
                              pose=pose_from(c.position_m, c.quaternion_wxyz)) for c in snap.cubes]
        ws.boxes = self._box_msgs(snap.boxes)
        self.world_pub.publish(ws)
        if was_moving and not snap.moving and self._motion_ended is not None:  # say so at once
            self._motion_ended()

    def _on_write_final_state(self, request, response):
        try:
            path = write_json_atomic(self.backend.final_state(request.scene_name), request.path)
        except OSError as exc:
            response.success, response.message = False, f"could not write {request.path}: {exc}"
            return response
        response.success, response.message = True, str(path)
        return response
