"""coordinator_io: a message that cannot be true is dropped with a warning, never fed to the machine."""
import math

import pytest

from cube_sorter_interfaces.msg import Marker, MarkerArray, Pick, PickList, RobotStatus
from cube_sorter_planner import coordinator_io as io
from cube_sorter_planner.workspace import CellGeometry

#: the cell's sizes, as coordinator_node passes them to markers_event (box poses from their markers)
GEOMETRY = CellGeometry(cube_size_m=0.04, box_inner_size_m=(0.14, 0.14), box_wall_thickness_m=0.005,
                        box_wall_height_m=0.05, box_marker_offset_m=0.11)


def markers_event(msg):
    return io.markers_event(msg, GEOMETRY)
from sensor_msgs.msg import JointState


class _Logger:
    def __init__(self):
        self.lines = []

    def warning(self, text, **_):
        self.lines.append(text)


def _pick_list(frame="base_link", x=0.45):
    msg = PickList()
    msg.header.frame_id = frame
    pick = Pick(cube_marker_id=10, grasp_axis="x")
    pick.cube_pose.position.x, pick.cube_pose.orientation.w = x, 1.0
    msg.picks = [pick]
    return msg


def _markers(frame="base_link", w=1.0):
    msg = MarkerArray()
    msg.header.frame_id = frame
    m = Marker(marker_id=10, kind=Marker.KIND_CUBE)
    m.pose.position.z, m.pose.orientation.w = 0.02, w
    msg.markers = [m]
    return msg


@pytest.mark.parametrize("to_event, msg, why", [
    (io.pick_list_event, _pick_list(x=math.nan), "picks[0] is not finite"),
    (io.pick_list_event, _pick_list(frame="camera_optical_frame"), "not base_link"),
    (markers_event, _markers(w=math.inf), "markers[0] is not finite"),
    (io.pick_list_event, _pick_list(x=-1e308), "picks[0] is not finite"),
    (markers_event, _markers(frame=""), "not base_link"),
    (io.status_event, RobotStatus(state=7), "unknown robot state 7"),
])
def test_a_malformed_message_is_dropped_with_a_warning(to_event, msg, why):
    fed, log = [], _Logger()
    io.checked(fed.append, log, to_event, "the/topic")(msg)
    assert fed == [] and len(log.lines) == 1 and why in log.lines[0] and "the/topic" in log.lines[0], log.lines


def test_a_good_message_is_fed():
    fed, log = [], _Logger()
    io.checked(fed.append, log, io.pick_list_event, "planner/pick_list")(_pick_list())
    io.checked(fed.append, log, markers_event, "vision/markers")(_markers())
    assert len(fed) == 2 and not log.lines


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e308])
def test_joints_that_are_no_joint_position_are_none(bad):
    """(1e308 rad had been planned from after a recovery: a motion of infinite duration, an OverflowError)"""
    msg = JointState(name=[f"joint_{k}" for k in range(1, 7)] + ["gripper"], position=[0.0] * 5 + [bad, bad])
    event = io.joints_event(msg)
    assert event.q_rad is None and event.gripper_m is None
