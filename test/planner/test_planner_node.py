"""planner_node in-process: markers in, pick list out (TRANSIENT_LOCAL), bad input refused."""
import math

import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from cube_sorter_interfaces.msg import Marker, MarkerArray, PickList
from cube_sorter_planner.planner_node import MAX_MARKERS_BYTES, PlannerNode, yaw_pose
from cube_sorter_robot.scene import BoxSpec, box_marker_pose, load_scene

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)


def _marker(kind, marker_id, x, y, z, yaw=0.0, layer=-1):
    m = Marker(marker_id=marker_id, kind=kind, layer=layer)
    m.pose = yaw_pose(x, y, z, yaw)
    return m


@pytest.fixture
def scene_file(repo_root):
    """The test's world (where it puts markers); the node reads only the cell file."""
    return str(repo_root / "config" / "scenes" / "small.yaml")


@pytest.fixture
def cell_file(repo_root):
    return str(repo_root / "config" / "cell.yaml")


def _box_marker(scene, marker_id, x, y, yaw=0.0):
    p, _ = box_marker_pose(scene, BoxSpec(marker_id=marker_id, x_m=x, y_m=y, yaw_rad=yaw))
    return _marker(Marker.KIND_BOX, marker_id, p[0], p[1], p[2], yaw)


def _photo(scene, cubes):
    msg = MarkerArray()
    msg.header.frame_id = "base_link"
    msg.markers = [_box_marker(scene, 0, 0.30, -0.40), _box_marker(scene, 1, 0.30, 0.40)]
    msg.markers += [_marker(Marker.KIND_CUBE, i, x, y, 0.02, yaw) for i, x, y, yaw in cubes]
    return msg


def test_markers_become_a_latched_pick_list(ros_context, executor, spin_until, scene_file, cell_file):
    scene = load_scene(scene_file)
    node = PlannerNode(context=ros_context, parameter_overrides=[Parameter("cell_file", value=cell_file)])
    pub_node = rclpy.create_node("test_markers", context=ros_context)
    executor.add_node(node)
    executor.add_node(pub_node)
    pub = pub_node.create_publisher(MarkerArray, "vision/markers", 10)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 0)
    # two cubes side by side along the marker x axis (40 mm apart): fingers close along y
    pub.publish(_photo(scene, [(10, 0.45, 0.0, 0.0), (10, 0.49, 0.0, 0.0), (11, 0.50, 0.2, 0.3)]))
    assert spin_until(executor, lambda: node.plans_published == 1)
    # a subscriber that comes late still gets the plan
    got = []
    late = rclpy.create_node("late", context=ros_context)
    executor.add_node(late)
    late.create_subscription(PickList, "planner/pick_list", got.append, LATCHED)
    assert spin_until(executor, lambda: bool(got))
    plan = got[0]
    assert plan.header.frame_id == "base_link" and plan.working_layer == 0
    assert {(a.cube_marker_id, a.box_marker_id) for a in plan.assignment} == {(10, 0), (11, 1)}
    by_id = {}
    for p in plan.picks:
        by_id.setdefault(p.cube_marker_id, []).append(p)
    assert len(plan.picks) == 3
    for p in by_id[10]:
        assert p.grasp_axis == "y" and p.box_marker_id == 0
        assert math.isclose(abs(math.cos(p.finger_yaw_rad)), 0.0, abs_tol=1e-9)  # along base y
    box0 = (0.30, -0.40)
    assert math.hypot(by_id[10][0].place_position.x - box0[0], by_id[10][0].place_position.y - box0[1]) < 1e-6
    assert plan.transfer_height_m > 0.04


def test_bad_markers_are_refused_without_crashing(ros_context, executor, spin_until, scene_file, cell_file):
    scene = load_scene(scene_file)
    node = PlannerNode(context=ros_context, parameter_overrides=[Parameter("cell_file", value=cell_file)])
    probe = rclpy.create_node("probe", context=ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    got = []
    probe.create_subscription(PickList, "planner/pick_list", got.append, LATCHED)
    pub = probe.create_publisher(MarkerArray, "vision/markers", 10)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 0)
    bad = _photo(scene, [(10, float("nan"), 0.0, 0.0)])
    pub.publish(bad)
    assert spin_until(executor, lambda: node.plans_refused == 1 and got)
    assert got[-1].message.startswith("refused:") and "NaN" in got[-1].message and not got[-1].picks
    no_boxes = MarkerArray()
    no_boxes.header.frame_id = "base_link"
    no_boxes.markers = [_marker(Marker.KIND_CUBE, 10, 0.45, 0.0, 0.02)]
    pub.publish(no_boxes)
    assert spin_until(executor, lambda: node.plans_refused == 2 and len(got) >= 2)
    assert "box" in got[-1].message
    # markers in another frame (the check once read the header after it was overwritten)
    in_camera = _photo(scene, [(10, 0.45, 0.0, 0.0)])
    in_camera.header.frame_id = "camera"
    pub.publish(in_camera)
    assert spin_until(executor, lambda: node.plans_refused == 3 and len(got) >= 3)
    assert got[-1].refused and "frame 'camera'" in got[-1].message and got[-1].header.frame_id == "base_link"
    # ids outside DICT_4X4_50 (0..49), and a layer that does not match the height
    for n, cubes in enumerate(([(999, 0.45, 0.0, 0.0)], [(-3, 0.45, 0.0, 0.0)]), start=4):
        pub.publish(_photo(scene, cubes))
        assert spin_until(executor, lambda: node.plans_refused == n and len(got) >= n)
        assert got[-1].refused and f"id {cubes[0][0]} is not in DICT_4X4_50" in got[-1].message
    high = _photo(scene, [])
    high.markers.append(_marker(Marker.KIND_CUBE, 10, 0.45, 0.0, 0.02, layer=100))
    pub.publish(high)
    assert spin_until(executor, lambda: node.plans_refused == 6 and len(got) >= 6)
    assert got[-1].refused and "layer 100 does not match its height" in got[-1].message
    # larger than any photo: dropped before it is deserialised, never planned, no pick list
    huge = _photo(scene, [(10, 0.45, 0.0, 0.0)])
    huge.markers = list(huge.markers) * (MAX_MARKERS_BYTES // 100)
    pub.publish(huge)
    assert spin_until(executor, lambda: node.markers_dropped == 1)
    assert not spin_until(executor, lambda: len(got) > 6, timeout_s=0.5) and node.plans_refused == 6
    assert all(not pl.assignment or {a.cube_marker_id for a in pl.assignment} <= {10, 11} for pl in got)
    # a good photo still plans afterwards; 49 is a valid id of DICT_4X4_50
    pub.publish(_photo(scene, [(10, 0.45, 0.0, 0.0), (49, 0.50, 0.2, 0.0)]))
    assert spin_until(executor, lambda: node.plans_published == 1 and len(got) >= 7)
    assert not got[-1].refused and 49 in {a.cube_marker_id for a in got[-1].assignment}


def test_parameters_are_validated(ros_context, cell_file):
    node = PlannerNode(context=ros_context, parameter_overrides=[Parameter("cell_file", value=cell_file)])
    try:
        res = node.set_parameters([Parameter("order_metric", value="alphabetical")])
        assert not res[0].successful and "order_metric" in res[0].reason
        res = node.set_parameters([Parameter("use_slots", value=True)])
        assert res[0].successful and node.config.use_slots
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match="order_metric"):
        PlannerNode(context=ros_context, parameter_overrides=[
            Parameter("cell_file", value=cell_file), Parameter("order_metric", value="random")])


def test_cubes_the_coordinator_reports_blocked_are_planned_around(ros_context, executor, spin_until, scene_file,
                                                                  cell_file):
    from geometry_msgs.msg import Pose, PoseArray

    scene = load_scene(scene_file)
    node = PlannerNode(context=ros_context, parameter_overrides=[Parameter("cell_file", value=cell_file)])
    other = rclpy.create_node("test_blocked", context=ros_context)
    executor.add_node(node)
    executor.add_node(other)
    markers = other.create_publisher(MarkerArray, "vision/markers", 10)
    blocked = other.create_publisher(PoseArray, "coordinator/blocked_cubes", LATCHED)
    got = []
    other.create_subscription(PickList, "planner/pick_list", got.append, LATCHED)
    assert spin_until(executor, lambda: markers.get_subscription_count() > 0 and blocked.get_subscription_count() > 0)
    msg = PoseArray()
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = 0.45, 0.0, 0.02
    msg.poses.append(pose)
    msg.header.frame_id = "camera_optical_frame"           # not in base_link: dropped
    blocked.publish(msg)
    assert not spin_until(executor, lambda: len(node.motion_blocked) == 1, timeout_s=1.0)
    msg.header.frame_id = "base_link"
    pose.position.y = 1e308                                # finite, but no cube is there: dropped
    blocked.publish(msg)
    assert not spin_until(executor, lambda: len(node.motion_blocked) == 1, timeout_s=1.0)
    msg.poses[0].position.y = 0.0
    blocked.publish(msg)
    assert spin_until(executor, lambda: len(node.motion_blocked) == 1)
    markers.publish(_photo(scene, [(10, 0.45, 0.0, 0.0), (11, 0.50, 0.2, 0.3)]))
    assert spin_until(executor, lambda: bool(got) and got[-1].picks)
    plan = got[-1]
    assert [p.cube_marker_id for p in plan.picks] == [11]
    assert [(u.cube_marker_id, u.reason.split(":")[0]) for u in plan.unsolvable] == [(10, "motion_blocked")]
    lift = PoseArray()
    lift.header.frame_id = "base_link"
    blocked.publish(lift)                              # the coordinator lifts the block
    assert spin_until(executor, lambda: node.motion_blocked == [])
    markers.publish(_photo(scene, [(10, 0.45, 0.0, 0.0), (11, 0.50, 0.2, 0.3)]))
    assert spin_until(executor, lambda: node.plans_published == 2)
    assert spin_until(executor, lambda: len(got[-1].picks) == 2)

