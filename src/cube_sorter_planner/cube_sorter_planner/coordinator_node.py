"""coordinator_node: runs the state machine that sorts every cube (cube_sorter_planner.cell_machine).

    ros2 run cube_sorter_planner coordinator_node --ros-args --params-file config/params/coordinator_node.yaml

It only translates messages, service calls and files to the machine's events and back (coordinator_io).
Subscribes: planner/pick_list (PickList, TRANSIENT_LOCAL), vision/markers (MarkerArray: the cubes and boxes
    of a photo), robot/status (RobotStatus, TRANSIENT_LOCAL), joint_states, vision/debug_image (before/after.png)
Publishes: robot/joint_trajectory, robot/gripper_command, coordinator/state (CoordinatorState,
    TRANSIENT_LOCAL), coordinator/blocked_cubes (geometry_msgs/PoseArray, TRANSIENT_LOCAL)
Calls: camera/trigger (std_srvs/Trigger), sim/write_final_state (when it exists; 10 s wall for its answer)
Parameters: config/params/coordinator_node.yaml (units; ranges: the declarations); the cell file gives sizes only.
"""
from __future__ import annotations

import functools
import os
import threading
import time

from geometry_msgs.msg import PoseArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from cube_sorter_interfaces.msg import CoordinatorState, GripperCommand, MarkerArray, PickList, RobotStatus
from cube_sorter_interfaces.srv import WriteFinalState
from cube_sorter_robot.cell import default_cell_file, load_cell
from cube_sorter_robot.files import check_writable_dir
from cube_sorter_robot.node_main import CheckedParameters, declare_read_only, run_node
from cube_sorter_robot.robot_client import stamp_s
from cube_sorter_robot.trajectory_ros import trajectory_to_msg

from . import cell_events as ev
from . import cell_machine as cm
from . import coordinator_io as io
from .run_report import RunRecorder

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_10 = QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)


#: The state machine's parameters (cell_machine.MachineConfig): name -> (default, description, range).
MACHINE_PARAMETERS = {
    "photo_timeout_s": (30.0, "wall seconds to wait for a photo's pick list", (0.5, 3600.0)),
    "move_timeout_s": (60.0, "seconds (node clock) a move may take beyond its planned duration", (0.5, 3600.0)),
    "max_photos": (200, "stop (DONE with a warning) after this many photos", (1, 100000)),
    "robot_silence_s": (2.0, "wall seconds without robot/status: robot_node counts as gone (0: never)", (0.0, 60.0)),
    "recover_timeout_s": (0.0, "wall seconds to wait in ERROR for the robot to come back after a fault (0: the "
                               "run ends at once)", (0.0, 3600.0)),
    "max_photo_retakes": (3, "a refused or empty photo is taken again this often", (0, 100)),
    "join_moves": (True, "a job's consecutive moves go to robot_node as one trajectory", None),
    "plan_ahead": (True, "the order's next pick is planned (in a thread) while the last one runs", None),
    "photo_where_clear": (True, "after a place, the photo where the arm hides nothing the next plan needs (the cell's "
                                "camera model), or the photo pose", None),
    "release_dwell_s": (0.1, "seconds (node clock) the retreat waits for the fingers opening on a cube put "
                             "down, instead of the gripper's settling (0: wait for it)", (0.0, 2.0)),
    "blend_carry": (True, "lift, transfer and lower as one move through rounded corners (collision-checked)", None),
}


class CoordinatorNode(CheckedParameters, Node):
    def __init__(self, **kwargs):
        super().__init__("coordinator_node", **kwargs)
        p = functools.partial(declare_read_only, self)
        cell_file = p("cell_file", default_cell_file(), "cell YAML: cube and box sizes (no positions)")
        self.run_name = p("run_name", "", "name of the run in run_report.json and final_state.json; '' = the cell's")
        self.report_dir = p("report_dir", "", "directory for run_report.json, before/after images, timeline; '' = none")
        speed = p("speed_scale", 0.95, "fraction of the A465 velocity/acceleration limits used", (0.05, 1.0))
        config = cm.MachineConfig(**{name: p(name, default, description, bounds)
                                     for name, (default, description, bounds) in MACHINE_PARAMETERS.items()})
        self.exit_when_done = p("exit_when_done", False, "end the process after DONE (exit 0) or ERROR (exit 2)")
        if self.report_dir:
            check_writable_dir(self.report_dir, "report_dir")
        cell = load_cell(cell_file)
        self.machine = cm.CellMachine.of_cell(cell, config, RunRecorder(self.run_name or cell.name), speed,
                                              clock=lambda: (self.get_clock().now().nanoseconds * 1e-9, time.monotonic()))
        self._lock = threading.RLock()   # one step of the machine at a time
        self.finished = False            # the run is over and everything is written
        self.exit_code = 0
        self._debug_image: Image | None = None
        self._before_after_s: float | None = None   # save the next debug image from then as before.png
        self._trigger_future = None
        self.traj_pub = self.create_publisher(JointTrajectory, "robot/joint_trajectory", 10)
        self.grip_pub = self.create_publisher(GripperCommand, "robot/gripper_command", 10)
        self.state_pub = self.create_publisher(CoordinatorState, "coordinator/state", LATCHED)
        self.blocked_pub = self.create_publisher(PoseArray, "coordinator/blocked_cubes", LATCHED)
        self.trigger = self.create_client(Trigger, "camera/trigger")
        self.final_state_client = self.create_client(WriteFinalState, "sim/write_final_state")
        feed = functools.partial(io.checked, self._feed, self.get_logger())   # malformed: dropped, warned
        self.create_subscription(PickList, "planner/pick_list", feed(io.pick_list_event, "planner/pick_list"), LATCHED)
        self.create_subscription(MarkerArray, "vision/markers",
                                 feed(lambda m: io.markers_event(m, self.machine.geometry), "vision/markers"), RELIABLE)
        self.create_subscription(RobotStatus, "robot/status", feed(io.status_event, "robot/status"), LATCHED_10)
        self.create_subscription(JointState, "joint_states", self._on_joints, 10)
        self.create_subscription(Image, "vision/debug_image", self._on_debug_image,
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self._execute(self.machine.start())
        # wall-clock ticks: with robot_node dead, /clock (sim time) stops, and the heartbeat check with it
        self.create_timer(0.02, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _feed(self, event) -> None:
        with self._lock:
            self._execute(self.machine.step(event))

    def _on_joints(self, msg: JointState) -> None:
        event = io.joints_event(msg)
        if event.q_rad is None:
            self.get_logger().warning("joint_states without the six arm joints: dropped", throttle_duration_sec=5.0)
            return
        self._feed(event)

    def _on_timer(self) -> None:
        with self._lock:
            if not self.finished and time.monotonic() > getattr(self, "_final_state_by", float("inf")):
                self.get_logger().error("final_state.json not written: sim/write_final_state gave no answer in 10 s")
                self.finished = True   # (a dead robot_node's service can look ready for a while)
            answer = io.trigger_answer(self._trigger_future)   # None while the call is in flight
            if answer is not None:
                self._trigger_future = None
                self._feed(answer)
            self._feed(ev.Tick(camera_ready=self.trigger.service_is_ready()))

    def _on_debug_image(self, msg: Image) -> None:
        self._debug_image = msg
        if self._before_after_s is not None and stamp_s(msg.header.stamp) >= self._before_after_s - 1e-9:
            if self.machine.recorder.save_image("before", msg, self.report_dir):
                self._before_after_s = None

    def _execute(self, commands) -> None:
        stamp = self.get_clock().now().to_msg()
        for c in commands:
            if isinstance(c, ev.SendTrajectory):
                self.traj_pub.publish(trajectory_to_msg(c.points, c.trajectory_id))
            elif isinstance(c, ev.SendGripper):
                self.grip_pub.publish(io.gripper_msg(c.opening_m))
            elif isinstance(c, ev.TriggerPhoto):   # (a call still in flight is dropped)
                self._trigger_future = (self.trigger.call_async(Trigger.Request()) if self.trigger.service_is_ready()
                                        else "camera/trigger has no server: is camera_node running?")
            elif isinstance(c, ev.PublishBlocked):
                self.blocked_pub.publish(io.blocked_msg(c, stamp))
            elif isinstance(c, ev.PublishState):
                self.state_pub.publish(io.state_msg(c, stamp))
            elif isinstance(c, ev.SaveImage):
                self._before_after_s = c.not_before_s
                if self._debug_image is not None:
                    self._on_debug_image(self._debug_image)
            elif isinstance(c, ev.Log):
                io.log(self.get_logger(), c)
            elif isinstance(c, ev.Finish):
                self._finish(c)

    def destroy_node(self) -> None:
        """Stopped before the run ended: run_report.json still says how far it got."""
        with self._lock:
            if not self.machine.finished:
                self.machine.interrupt("the coordinator was stopped before the run ended")
                self._write_report("run stopped: partial run report")
        super().destroy_node()

    def _write_report(self, what: str) -> None:
        io.write_report(self.machine.recorder, self.report_dir, self.get_logger(), what)

    def _finish(self, c: ev.Finish) -> None:
        self.exit_code = c.exit_code
        self.machine.recorder.save_image("after", self._debug_image, self.report_dir)
        self._write_report("run report")
        self.get_logger().info(c.summary)
        if not (self.report_dir and self.final_state_client.service_is_ready()):
            self.finished = True
            return
        path = os.path.join(os.path.abspath(self.report_dir), "final_state.json")
        fut = self.final_state_client.call_async(WriteFinalState.Request(path=path, scene_name=self.run_name))
        self._final_state_by = time.monotonic() + 10.0

        def written(f) -> None:
            io.log_final_state(self.get_logger(), f.result())
            self.finished = True

        fut.add_done_callback(written)


def main(args=None) -> int:
    # one thread: every callback steps the machine under one lock anyway, and rclpy 7.1's
    # MultiThreadedExecutor offers a callback again while it waits in the pool (ros2/rclpy#1452):
    # with two threads the node spun most of a core (13.6 of 20 s wall on the default scene)
    return run_node(CoordinatorNode, "coordinator_node", threads=1,
                    keep_spinning=lambda node: not (node.exit_when_done and node.finished),
                    exit_code=lambda node: node.exit_code if node.exit_when_done else 0, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
