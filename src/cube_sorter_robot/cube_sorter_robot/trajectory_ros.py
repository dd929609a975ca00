"""trajectory_msgs/JointTrajectory <-> TrajectoryPoint, the one conversion every node uses (no rclpy).

``trajectory_to_msg(points, trajectory_id)`` builds the message robot_node takes on
robot/joint_trajectory: joint_1..joint_6, positions [rad], velocities [rad/s] where given,
time_from_start from each point's time [s], and the id in ``header.frame_id`` (robot/status
reports it back as active / last finished). ``trajectory_from_msg`` reads one back in the
arm's joint order; ``trajectory_id`` is the id robot_node reports for a message.
"""
from __future__ import annotations

from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .trajectory import JOINT_NAMES, TrajectoryError, TrajectoryPoint, reorder


def trajectory_to_msg(points, trajectory_id: str, joint_names=JOINT_NAMES) -> JointTrajectory:
    """A JointTrajectory of ``points`` (TrajectoryPoint: time_s, positions_rad, velocities_rad_s
    or None), identified by ``trajectory_id``; ``joint_names`` name the points' columns."""
    msg = JointTrajectory()
    msg.header.frame_id = str(trajectory_id)
    msg.joint_names = list(joint_names)
    for p in points:
        pt = JointTrajectoryPoint()
        pt.positions = [float(v) for v in p.positions_rad]
        if p.velocities_rad_s is not None:
            pt.velocities = [float(v) for v in p.velocities_rad_s]
        ns = int(round(float(p.time_s) * 1e9))
        pt.time_from_start = Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        msg.points.append(pt)
    return msg


def trajectory_from_msg(msg: JointTrajectory) -> list[TrajectoryPoint]:
    """JointTrajectory -> points in the arm's joint order; TrajectoryError on malformed input."""
    if not msg.points:
        raise TrajectoryError("the trajectory has no points")
    positions = reorder(msg.joint_names, [p.positions for p in msg.points], "positions")
    points = []
    for k, (p, q) in enumerate(zip(msg.points, positions)):
        v = None
        if len(p.velocities):
            v = reorder(msg.joint_names, [p.velocities], f"point {k} velocities")[0]
        t = p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
        points.append(TrajectoryPoint(t, q, v))
    return points


def trajectory_id(msg: JointTrajectory) -> str:
    """The id robot/status reports for ``msg``: its frame_id, else its stamp as "sec.nanosec"."""
    if msg.header.frame_id:
        return msg.header.frame_id
    return f"{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"
