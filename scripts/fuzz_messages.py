"""Malformed messages for the fault suite's fuzz case (scripts/faults.py), one generator per subscribed topic.

Every message is of the topic's type and wrong in at least one way its receiver can tell: NaN or
infinite numbers, empty or huge arrays (a huge one ends with a bad element, so only a check of the
whole array finds it), wrong frame_ids, unknown joint names, bad ids, negative sizes, strings of
garbage, unknown enum values. A well-formed message with plausible values (a valid trajectory, a
robot status that says "idle") cannot be told from the real one by any receiver and would move the
arm or end a wait: it is not sent. ``/clock`` is not fuzzed either: under use_sim_time it is the
time itself for every node.

The topics (from the nodes' create_subscription calls):
    robot_node            robot/joint_trajectory, robot/gripper_command
    camera_node (sim)     sim/world_state
    marker_detector_node  camera/camera_info, camera/image_raw
    planner_node          vision/markers, coordinator/blocked_cubes
    coordinator_node      planner/pick_list, vision/markers, robot/status, joint_states, vision/debug_image
"""
from __future__ import annotations

import math
import random
import string

NAN, INF = math.nan, math.inf
BAD_FLOATS = (NAN, INF, -INF, 1e308, -1e308)
HUGE = 20000          # elements of a "huge" array
JOINTS = [f"joint_{k}" for k in range(1, 7)]


_HUGE_CACHE: dict = {}


def _huge(key: str, build):
    """A huge message is built once per topic and sent again (building 20000 elements takes seconds)."""
    if key not in _HUGE_CACHE:
        _HUGE_CACHE[key] = build()
    return _HUGE_CACHE[key]


def garbage(rng: random.Random, n: int | None = None) -> str:
    n = rng.randint(0, 40) if n is None else n
    return "".join(rng.choice(string.printable + "äöü€\u200b") for _ in range(n))


def _stamp(msg, rng: random.Random, now_s: float) -> None:
    """A stamp: zero, now, far in the future or far in the past."""
    t = rng.choice((0.0, now_s, now_s + 1e6, max(0.0, now_s - 1e6), now_s + 0.5))
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int((t % 1.0) * 1e9)


def _bad(rng: random.Random) -> float:
    return rng.choice(BAD_FLOATS)


def joint_trajectory(rng, k, now_s):
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory()
    msg.header.frame_id = "fuzz-" + garbage(rng, 8)
    kind = k % 9
    names = list(JOINTS)

    def point(t, q):
        p = JointTrajectoryPoint(positions=[float(v) for v in q])
        p.time_from_start = Duration(sec=int(t), nanosec=int((t % 1) * 1e9)) if t >= 0 else Duration(sec=-1)
        return p

    q = [rng.uniform(-0.5, 0.5) for _ in range(6)]
    if kind == 0:        # NaN / inf position
        q[rng.randrange(6)] = _bad(rng)
        msg.points = [point(1.0, q)]
    elif kind == 1:      # unknown joint names
        names = [garbage(rng, 6) for _ in range(6)]
        msg.points = [point(1.0, q)]
    elif kind == 2:      # no points
        msg.points = []
    elif kind == 3:      # huge, the last point out of the joint limits
        def build():
            m = JointTrajectory(joint_names=names)
            m.header.frame_id = "fuzz-huge"
            m.points = [point(1.0 + 0.001 * i, q) for i in range(HUGE // 10)]
            m.points[-1].positions[0] = 100.0
            return m
        return _huge("trajectory", build)
    elif kind == 4:      # names and positions of different lengths
        msg.points = [point(1.0, q[:rng.randint(0, 5)])]
    elif kind == 5:      # time going backwards
        msg.points = [point(2.0, q), point(1.0, q)]
    elif kind == 6:      # far outside the joint limits
        msg.points = [point(1.0, [rng.choice((-1, 1)) * rng.uniform(10, 1e6) for _ in range(6)])]
    elif kind == 7:      # duplicate joint names
        names = [JOINTS[0]] * 6
        msg.points = [point(1.0, q)]
    else:                # empty names
        names = []
        msg.points = [point(1.0, q)]
    msg.joint_names = names
    return msg


def gripper_command(rng, k, now_s):
    from cube_sorter_interfaces.msg import GripperCommand

    kind = k % 4
    if kind == 0:
        return GripperCommand(opening_m=_bad(rng), max_force_n=0.0)
    if kind == 1:
        return GripperCommand(opening_m=rng.uniform(1.0, 1e6), max_force_n=0.0)
    if kind == 2:
        return GripperCommand(opening_m=-rng.uniform(0.001, 1.0), max_force_n=0.0)
    return GripperCommand(opening_m=0.05, max_force_n=rng.choice((-1.0, -1e9, NAN, -INF)))


def _pose(msg_pose, xyz, q=(1.0, 0.0, 0.0, 0.0)):
    msg_pose.position.x, msg_pose.position.y, msg_pose.position.z = (float(v) for v in xyz)
    msg_pose.orientation.w, msg_pose.orientation.x, msg_pose.orientation.y, msg_pose.orientation.z = (float(v) for v in q)


def world_state(rng, k, now_s):
    from cube_sorter_interfaces.msg import CubeState, WorldState

    msg = WorldState()
    _stamp(msg, rng, now_s)
    msg.header.frame_id = "base_link"
    msg.joint_names = list(JOINTS)
    msg.joint_positions = [0.0] * 6
    msg.gripper_opening_m = 0.05
    kind = k % 6
    cube = CubeState(name=f"cube_{rng.randrange(20):02d}", marker_id=10)
    _pose(cube.pose, (0.45, 0.0, 0.02))
    msg.cubes = [cube]
    if kind == 0:
        cube.pose.position.x = _bad(rng)
    elif kind == 1:
        msg.joint_positions = [0.0] * rng.randint(0, 5)
    elif kind == 2:
        msg.joint_positions[rng.randrange(6)] = _bad(rng)
    elif kind == 3:
        cube.name = garbage(rng)
    elif kind == 4:
        bad = CubeState(name=cube.name, marker_id=10)
        _pose(bad.pose, (NAN, 0.0, 0.0))
        msg.cubes = _huge("world", lambda: [cube] * HUGE + [bad])
    else:
        msg.header.frame_id = garbage(rng, 6)
    return msg


def camera_info(rng, k, now_s):
    from sensor_msgs.msg import CameraInfo

    msg = CameraInfo()
    _stamp(msg, rng, now_s)
    msg.header.frame_id = "camera_optical_frame"
    msg.width, msg.height = 1920, 1200
    msg.k = [1000.0, 0.0, 960.0, 0.0, 1000.0, 600.0, 0.0, 0.0, 1.0]
    msg.d = [0.0] * 5
    msg.distortion_model = "plumb_bob"
    kind = k % 5
    if kind == 0:
        msg.k[rng.choice((0, 2, 4, 5))] = _bad(rng)
    elif kind == 1:
        msg.width, msg.height = 0, 0
    elif kind == 2:
        msg.k[0] = -rng.uniform(1, 1000)
    elif kind == 3:
        msg.d = [NAN] * rng.randint(1, 14)
    else:
        msg.k = [0.0] * 9
    return msg


def image(rng, k, now_s, debug: bool = False):
    from sensor_msgs.msg import Image

    msg = Image()
    _stamp(msg, rng, now_s)
    msg.header.frame_id = "camera_optical_frame"
    kind = k % 5
    if kind == 0:        # too little data for its size
        msg.width, msg.height, msg.encoding, msg.step = 1920, 1200, "mono8", 1920
        msg.data = bytes(rng.randrange(256) for _ in range(64))
    elif kind == 1:      # unknown encoding
        msg.width, msg.height, msg.encoding, msg.step = 8, 8, garbage(rng, 6), 8
        msg.data = bytes(64)
    elif kind == 2:      # step shorter than a row
        msg.width, msg.height, msg.encoding, msg.step = 16, 4, "bgr8", 3
        msg.data = bytes(192)
    elif kind == 3:      # huge sizes, empty data
        msg.width, msg.height, msg.encoding, msg.step = 2 ** 31, 2 ** 31, "mono8", 2 ** 31
    else:                # a small image of the wrong size (not the camera_info's)
        msg.width, msg.height, msg.encoding, msg.step = 32, 24, "mono8", 32
        msg.data = bytes(rng.randrange(256) for _ in range(32 * 24))
        msg.header.frame_id = garbage(rng, 5)
    return msg


def debug_image(rng, k, now_s):
    return image(rng, k, now_s, debug=True)


def _marker(rng, kind_value, xyz, marker_id, layer):
    from cube_sorter_interfaces.msg import Marker

    m = Marker(marker_id=int(marker_id), kind=int(kind_value), layer=int(layer), views=1)
    _pose(m.pose, xyz)
    return m


def markers(rng, k, now_s):
    from cube_sorter_interfaces.msg import MarkerArray

    msg = MarkerArray()
    _stamp(msg, rng, now_s)
    msg.header.frame_id = "base_link"
    kind = k % 7
    good = _marker(rng, 0, (0.45, 0.0, 0.02), 10, 0)
    msg.markers = [good]
    if kind == 0:
        good.pose.position.z = _bad(rng)
    elif kind == 1:
        msg.header.frame_id = rng.choice(("camera_optical_frame", "", garbage(rng, 8)))
    elif kind == 2:
        good.marker_id = rng.choice((-3, 999, 2 ** 31 - 1, -(2 ** 31)))
    elif kind == 3:
        good.layer = rng.choice((100, 7, 2 ** 20))
    elif kind == 4:
        good.kind = rng.choice((3, 7, 255))
    elif kind == 5:
        msg.markers = _huge("markers", lambda: [good] * HUGE + [_marker(rng, 0, (NAN, 0.0, 0.02), 11, 0)])
    else:
        good.pose.orientation.w = NAN
    return msg


def blocked_cubes(rng, k, now_s):
    from geometry_msgs.msg import Pose, PoseArray

    msg = PoseArray()
    _stamp(msg, rng, now_s)
    msg.header.frame_id = "base_link"
    kind = k % 3
    p = Pose()
    _pose(p, (0.45, 0.0, 0.02))
    if kind == 0:
        p.position.y = _bad(rng)
        msg.poses = [p]
    elif kind == 1:
        msg.header.frame_id = rng.choice(("camera_optical_frame", "", garbage(rng, 8)))
        msg.poses = [p]
    else:
        bad = Pose()
        _pose(bad, (0.45, NAN, 0.02))
        msg.poses = _huge("blocked", lambda: [p] * HUGE + [bad])
    return msg


def pick_list(rng, k, now_s):
    from cube_sorter_interfaces.msg import Pick, PickList

    msg = PickList()
    _stamp(msg, rng, now_s)
    msg.header.frame_id = "base_link"
    msg.working_layer = 0
    pick = Pick(cube_marker_id=10, layer=0, grasp_axis="x", box_marker_id=0, slot_index=-1)
    _pose(pick.cube_pose, (0.45, 0.0, 0.02))
    pick.place_position.x, pick.place_position.y, pick.place_position.z = 0.33, -0.33, 0.02
    pick.transfer_height_m = 0.2
    msg.picks = [pick]
    kind = k % 6
    if kind == 0:
        pick.cube_pose.position.x = _bad(rng)
    elif kind == 1:
        msg.header.frame_id = rng.choice(("camera_optical_frame", "", garbage(rng, 8)))
    elif kind == 2:
        pick.grasp_axis = garbage(rng, 3)
    elif kind == 3:
        pick.transfer_height_m = _bad(rng)
    elif kind == 4:
        bad = Pick(cube_marker_id=10, layer=0, grasp_axis="x", box_marker_id=0, slot_index=-1)
        _pose(bad.cube_pose, (NAN, 0.0, 0.02))
        msg.picks = _huge("picks", lambda: [pick] * (HUGE // 10) + [bad])
    else:
        pick.place_finger_yaw_rad = _bad(rng)
    return msg


def robot_status(rng, k, now_s):
    from cube_sorter_interfaces.msg import RobotStatus

    msg = RobotStatus()
    _stamp(msg, rng, now_s)
    msg.backend = "mujoco"
    kind = k % 3
    msg.state = 0
    msg.state_name = "idle"
    if kind == 0:
        msg.state = rng.randint(4, 255)
        msg.state_name = garbage(rng)
    elif kind == 1:
        msg.gripper_opening_m = _bad(rng)
        msg.gripper_target_m = _bad(rng)
        msg.state = rng.randint(4, 255)
    else:
        msg.state = rng.randint(4, 255)
        msg.last_error = garbage(rng, 2000)
        msg.last_finished_trajectory = garbage(rng, 30)
    return msg


def joint_states(rng, k, now_s):
    from sensor_msgs.msg import JointState

    msg = JointState()
    _stamp(msg, rng, now_s)
    names = JOINTS + ["gripper"]
    pos = [0.0] * 6 + [0.05]
    kind = k % 5
    if kind == 0:
        pos[rng.randrange(7)] = _bad(rng)
    elif kind == 1:
        names = [garbage(rng, 7) for _ in range(7)]
    elif kind == 2:
        pos = pos[:rng.randint(0, 6)]
    elif kind == 3:
        names, pos = [], []
    else:
        def build():
            m = JointState(name=names + [f"j{i}" for i in range(HUGE)], position=[0.0] * 6 + [NAN] + [0.0] * HUGE)
            return m
        return _huge("joints", build)
    msg.name, msg.position = names, [float(v) for v in pos]
    return msg


#: topic: (message type path, generator, QoS name)
TOPICS = {
    "robot/joint_trajectory": ("trajectory_msgs.msg.JointTrajectory", joint_trajectory, "reliable"),
    "robot/gripper_command": ("cube_sorter_interfaces.msg.GripperCommand", gripper_command, "reliable"),
    "sim/world_state": ("cube_sorter_interfaces.msg.WorldState", world_state, "reliable"),
    "camera/camera_info": ("sensor_msgs.msg.CameraInfo", camera_info, "reliable"),
    "camera/image_raw": ("sensor_msgs.msg.Image", image, "reliable"),
    "vision/markers": ("cube_sorter_interfaces.msg.MarkerArray", markers, "reliable"),
    "coordinator/blocked_cubes": ("geometry_msgs.msg.PoseArray", blocked_cubes, "latched"),
    "planner/pick_list": ("cube_sorter_interfaces.msg.PickList", pick_list, "latched"),
    "robot/status": ("cube_sorter_interfaces.msg.RobotStatus", robot_status, "latched"),
    "joint_states": ("sensor_msgs.msg.JointState", joint_states, "reliable"),
    "vision/debug_image": ("sensor_msgs.msg.Image", debug_image, "reliable"),
}
