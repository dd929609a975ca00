"""robot_node in-process, both backends: trajectories, refusals, e-stop, ground truth."""
import json

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from cube_sorter_interfaces.msg import GripperCommand, RobotStatus, WorldState
from cube_sorter_interfaces.srv import WriteFinalState
from cube_sorter_robot.robot_node import RobotNode
from cube_sorter_robot.trajectory_ros import trajectory_to_msg
from cube_sorter_robot.trajectory import JOINT_NAMES, JointLimits, rest_to_rest

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)


def traj_msg(points, tag, names=JOINT_NAMES):
    return trajectory_to_msg(points, tag, names)


class Harness:
    def __init__(self, ctx, executor, spin_until, node):
        self.node, self.executor, self.spin_until = node, executor, spin_until
        self.probe = rclpy.create_node("probe", context=ctx)
        executor.add_node(node)
        executor.add_node(self.probe)
        self.status = []
        self.world = []
        self.clock = []
        self.probe.create_subscription(RobotStatus, "robot/status", self.status.append, LATCHED)
        self.probe.create_subscription(WorldState, "sim/world_state", self.world.append, 10)
        self.probe.create_subscription(Clock, "clock", self.clock.append, 10)
        self.traj_pub = self.probe.create_publisher(JointTrajectory, "robot/joint_trajectory", 10)
        self.grip_pub = self.probe.create_publisher(GripperCommand, "robot/gripper_command", 10)
        assert spin_until(executor, lambda: self.traj_pub.get_subscription_count() > 0 and self.status)

    def until(self, pred, timeout_s=20.0):
        return self.spin_until(self.executor, pred, timeout_s)

    def call(self, srv_type, name, request):
        client = self.probe.create_client(srv_type, name)
        assert self.until(client.service_is_ready, 5.0)
        fut = client.call_async(request)
        assert self.until(fut.done, 10.0)
        return fut.result()


@pytest.fixture
def sim(ros_context, executor, spin_until, repo_root):
    node = RobotNode(context=ros_context, parameter_overrides=[
        Parameter("backend", value="mujoco"),
        Parameter("scene_file", value=str(repo_root / "config/scenes/small.yaml")),
        Parameter("real_time_factor", value=0.0)])
    return Harness(ros_context, executor, spin_until, node)


def test_mujoco_trajectory_ends_on_its_last_point(sim):
    q0 = sim.node.backend.joint_positions()
    target = q0 + np.array([0.4, 0.2, -0.3, 0.5, 0.3, -0.6])
    pts = rest_to_rest(q0, target, JointLimits.a465())
    sim.traj_pub.publish(traj_msg(pts, "move-1"))
    assert sim.until(lambda: sim.status and sim.status[-1].last_finished_trajectory == "move-1")
    last = sim.status[-1]
    assert last.state == RobotStatus.STATE_IDLE and last.trajectories_finished == 1
    assert np.max(np.abs(sim.node.backend.joint_positions() - target)) < 1e-3
    # ground truth and sim time flow
    assert sim.until(lambda: len(sim.world) > 2 and len(sim.clock) > 2)
    ws = sim.world[-1]
    assert ws.header.frame_id == "base_link" and list(ws.joint_names) == list(JOINT_NAMES)
    assert len(ws.cubes) == len(sim.node.backend.scene.cubes) and len(ws.boxes) == 2
    t = [c.clock.sec + c.clock.nanosec * 1e-9 for c in sim.clock]
    assert t[-1] > t[0]


def test_a_trajectory_outside_the_limits_leaves_the_arm_still(sim):
    q0 = sim.node.backend.joint_positions()
    bad = q0.copy()
    bad[5] = 9.0
    pts = rest_to_rest(q0, q0 + 0.1, JointLimits.a465())
    msg = traj_msg(pts, "too-far")
    msg.points[-1].positions = [float(v) for v in bad]
    sim.traj_pub.publish(msg)
    assert sim.until(lambda: sim.status[-1].trajectories_refused == 1)
    st = sim.status[-1]
    assert st.state == RobotStatus.STATE_IDLE and "joint_6" in st.last_error and "outside" in st.last_error
    assert np.max(np.abs(sim.node.backend.joint_positions() - q0)) < 1e-3
    # unknown joint names and too-fast motion are refused too
    sim.traj_pub.publish(traj_msg(pts, "names", names=["a", "b", "c", "d", "e", "f"]))
    assert sim.until(lambda: sim.status[-1].trajectories_refused == 2)
    assert "unknown joint" in sim.status[-1].last_error
    fast = rest_to_rest(q0, q0 + 0.5, JointLimits.a465())
    fast_msg = traj_msg(fast, "fast")
    for p in fast_msg.points:
        p.time_from_start.nanosec //= 3
        p.time_from_start.sec //= 3
    sim.traj_pub.publish(fast_msg)
    assert sim.until(lambda: sim.status[-1].trajectories_refused == 3)
    assert "limit" in sim.status[-1].last_error


def test_estop_halts_and_refuses_until_reset(sim):
    q0 = sim.node.backend.joint_positions()
    pts = rest_to_rest(q0, q0 + np.array([1.0, 0, 0, 0, 0, 0]), JointLimits.a465())
    sim.traj_pub.publish(traj_msg(pts, "long"))
    assert sim.until(lambda: sim.status[-1].state == RobotStatus.STATE_MOVING)
    res = sim.call(Trigger, "robot/estop", Trigger.Request())
    assert res.success
    q_halt = sim.node.backend.joint_positions()
    assert sim.until(lambda: sim.status[-1].state == RobotStatus.STATE_ESTOP)
    assert abs(q_halt[0] - (q0[0] + 1.0)) > 0.05  # stopped before the end
    sim.traj_pub.publish(traj_msg(rest_to_rest(q_halt, q_halt + 0.05, JointLimits.a465()), "after"))
    assert sim.until(lambda: "e-stop" in sim.status[-1].last_error and sim.status[-1].trajectories_refused == 1)
    assert sim.call(Trigger, "robot/reset", Trigger.Request()).success
    assert sim.until(lambda: sim.status[-1].state == RobotStatus.STATE_IDLE)
    q_now = sim.node.backend.joint_positions()
    sim.traj_pub.publish(traj_msg(rest_to_rest(q_now, q_now + 0.05, JointLimits.a465()), "after-reset"))
    assert sim.until(lambda: sim.status[-1].last_finished_trajectory == "after-reset")


def test_gripper_and_final_state(sim, tmp_path):
    sim.grip_pub.publish(GripperCommand(opening_m=0.02))
    assert sim.until(lambda: abs(sim.status[-1].gripper_opening_m - 0.02) < 2e-3)
    sim.grip_pub.publish(GripperCommand(opening_m=0.5))
    assert sim.until(lambda: "outside" in sim.status[-1].last_error)
    req = WriteFinalState.Request(path=str(tmp_path / "final_state.json"), scene_name="")
    res = sim.call(WriteFinalState, "sim/write_final_state", req)
    assert res.success, res.message
    doc = json.loads((tmp_path / "final_state.json").read_text())
    assert doc["scene"] == sim.node.backend.scene.name and doc["sim_time"] > 0
    assert len(doc["cubes"]) == len(sim.node.backend.scene.cubes)
    c = doc["cubes"][0]
    assert set(c) == {"name", "marker_id", "position", "quaternion_wxyz"} and len(c["quaternion_wxyz"]) == 4
    assert set(doc["boxes"][0]) == {"marker_id", "position", "yaw", "inner_size"}
    bad = sim.call(WriteFinalState, "sim/write_final_state",
                   WriteFinalState.Request(path=str(tmp_path / "no/such/dir/f.json")))
    assert not bad.success and "does not exist" in bad.message


def test_crs97_backend_against_the_mars_emulator(ros_context, executor, spin_until):
    from cube_sorter_robot.mars_emulator import MarsEmulator

    emu = MarsEmulator(time_scale=50.0)
    try:
        node = RobotNode(context=ros_context, parameter_overrides=[
            Parameter("backend", value="crs97"), Parameter("tty_dev", value=emu.tty_path),
            Parameter("crs97_time_scale", value=50.0)])
        h = Harness(ros_context, executor, spin_until, node)
        assert h.status[-1].backend == "crs97"
        q0 = node.backend.joint_positions()
        target = q0 + np.array([0.3, -0.2, 0.2, 0.1, 0.2, -0.3])
        h.traj_pub.publish(traj_msg(rest_to_rest(q0, target, JointLimits.a465(), max_step_s=0.3), "real-1"))
        assert h.until(lambda: h.status[-1].last_finished_trajectory == "real-1", 30.0)
        assert np.max(np.abs(node.backend.joint_positions() - target)) < 2e-3
        # a fault of the controller becomes an error status, and commands wait for a reset
        emu.inject_fault("FAIL!")
        q1 = node.backend.joint_positions()
        h.traj_pub.publish(traj_msg(rest_to_rest(q1, q1 - 0.1, JointLimits.a465()), "real-2"))
        assert h.until(lambda: h.status[-1].state == RobotStatus.STATE_ERROR, 30.0)
        assert h.status[-1].last_error
    finally:
        emu.close()


def test_the_twin_world_under_the_crs97_backend(ros_context, executor, spin_until, repo_root, tmp_path):
    """twin_world_node and robot_node (crs97 over the emulator's pty, on the twin's sim time):
    one publisher each of /clock and /joint_states, and the MuJoCo arm and gripper follow the
    driver's commands."""
    from sensor_msgs.msg import JointState

    from cube_sorter_robot.twin_world_node import TwinWorldNode

    link = tmp_path / "mars_tty"
    twin = TwinWorldNode(context=ros_context, parameter_overrides=[
        Parameter("scene_file", value=str(repo_root / "config/scenes/small.yaml")),
        Parameter("tty_link", value=str(link)), Parameter("time_scale", value=20.0),
        Parameter("idle_time_scale", value=20.0)])
    executor.add_node(twin)
    node = RobotNode(context=ros_context, parameter_overrides=[
        Parameter("backend", value="crs97"), Parameter("tty_dev", value=str(link)),
        Parameter("home_on_start", value=False), Parameter("use_sim_time", value=True)])
    h = Harness(ros_context, executor, spin_until, node)
    joints = []
    h.probe.create_subscription(JointState, "joint_states", joints.append, 10)
    assert h.until(lambda: joints and h.world and h.clock)
    assert h.probe.count_publishers("/clock") == 1 and h.probe.count_publishers("/joint_states") == 1
    q0 = node.backend.joint_positions()
    target = q0 + np.array([0.3, -0.2, 0.2, 0.1, 0.2, -0.3])
    h.traj_pub.publish(traj_msg(rest_to_rest(q0, target, JointLimits.a465(), max_step_s=0.3), "twin-1"))
    assert h.until(lambda: h.status[-1].last_finished_trajectory == "twin-1", 30.0)
    assert h.until(lambda: np.max(np.abs(np.array(h.world[-1].joint_positions) - target)) < 2e-3, 5.0)
    stamp = h.status[-1].header.stamp
    assert stamp.sec + stamp.nanosec * 1e-9 > 1.0  # robot_node runs on the twin's clock
    h.grip_pub.publish(GripperCommand(opening_m=0.03, max_force_n=0.0))
    assert h.until(lambda: abs(h.world[-1].gripper_opening_m - 0.03) < 5e-4
                   and abs(joints[-1].position[-1] - 0.03) < 5e-4, 20.0)
    res = h.call(WriteFinalState, "sim/write_final_state",
                 WriteFinalState.Request(path=str(tmp_path / "final_state.json"), scene_name=""))
    assert res.success, res.message
    assert len(json.loads((tmp_path / "final_state.json").read_text())["cubes"]) == 5
    assert twin.sim.emulator.rejected_commands == []


def test_mujoco_stamps_are_simulation_time_from_the_first_status(sim):
    """robot/status and joint_states carry the simulation's time, before its first slice too:
    a status stamped with the wall clock there (1.8e9 s against a few simulated seconds) made
    calibrate_hand_eye ask for a frame stamped after it, which no frame could ever be."""
    def secs(stamp):
        return stamp.sec + 1e-9 * stamp.nanosec

    node = sim.node
    node.sim_publisher.last_snapshot = None      # as before the simulation's first slice
    t_sim = node.backend.sim.time_s
    assert abs(secs(node.stamp()) - t_sim) < 1.0
    assert sim.until(lambda: len(sim.world) > 2 and len(sim.status) > 1)
    latest_world = secs(sim.world[-1].header.stamp)
    assert all(secs(s.header.stamp) <= latest_world + 1.0 for s in sim.status), \
        [secs(s.header.stamp) for s in sim.status]
