"""robot_node: drives the arm (MuJoCo simulation or the real CRS97) behind one set of topics.

    ros2 run cube_sorter_robot robot_node                                  # simulated default scene
    ros2 run cube_sorter_robot robot_node --ros-args -p backend:=crs97 -p tty_dev:=/dev/ttyUSB0

Subscribes:
    robot/joint_trajectory   trajectory_msgs/JointTrajectory   joint_1..joint_6, positions [rad],
                             optional velocities [rad/s]; a trajectory with any point outside the
                             joint, velocity or acceleration limits, unknown joint names or NaN is
                             refused as a whole (no motion) and the reason goes to robot/status
    robot/gripper_command    cube_sorter_interfaces/GripperCommand   opening_m [m], max_force_n [N]
Publishes:
    joint_states             sensor_msgs/JointState     (arm joints; gripper opening as "gripper")
    robot/status             cube_sorter_interfaces/RobotStatus   TRANSIENT_LOCAL, on every change
                             and at ``status_rate_hz``
    clock                    rosgraph_msgs/Clock        mujoco backend: sim time
    sim/world_state          cube_sorter_interfaces/WorldState    mujoco backend: ground truth
Services:
    robot/estop              std_srvs/Trigger   halt at once; refuse commands until reset
    robot/reset              std_srvs/Trigger   leave e-stop or error
    sim/write_final_state    cube_sorter_interfaces/WriteFinalState   mujoco: final_state.json
Parameters: config/params/robot_node.yaml has each with its unit and meaning (backend mujoco |
    crs97, scene_file, checkpoint_file, real_time_factor, idle_real_time_factor, publish_rate_hz,
    status_rate_hz, speed_scale, viewer, tty_dev, home_on_start, crs97_time_scale); PARAMETERS below
    gives defaults and ranges.
"""
from __future__ import annotations

import math
import threading

from builtin_interfaces.msg import Time
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from cube_sorter_interfaces.msg import GripperCommand, RobotStatus

from .backend import BackendError, RobotBackend
from .files import default_scene_file
from .trajectory import JOINT_NAMES, JointLimits, Trajectory, TrajectoryError
from .trajectory_ros import trajectory_from_msg, trajectory_id
from .node_main import CheckedParameters, run_node

BACKENDS = ("mujoco", "crs97")
#: name: (default, description, (low, high) or None, read_only)
PARAMETERS = {
    "backend": ("mujoco", "mujoco | crs97", None, True),
    "scene_file": (default_scene_file(), "mujoco: scene YAML (config/scenes/*.yaml)", None, True),
    "checkpoint_file": ("", "mujoco: the world's state is written here (atomically) each time the arm "
                            "rests with the gripper open; a file there when the node starts is resumed "
                            "from instead of the scene's start ('' = none)", None, True),
    "real_time_factor": (1.0, "mujoco: sim seconds per wall second; 0 = as fast as possible", (0.0, 100.0), False),
    "idle_real_time_factor": (1.0, "mujoco, with real_time_factor 0: pace while nothing moves (1 = real "
                                   "time, so waiting for perception costs sim time; 0 = as fast as possible)",
                              (0.0, 100.0), True),
    "publish_rate_hz": (50.0, "joint_states, world_state and clock rate [Hz]", (1.0, 500.0), True),
    "status_rate_hz": (5.0, "robot/status heartbeat [Hz]", (0.1, 100.0), True),
    "speed_scale": (1.0, "fraction of the A465 velocity and acceleration limits allowed", (0.01, 1.0), False),
    "viewer": (False, "mujoco: open the MuJoCo viewer (needs a display)", None, True),
    "tty_dev": ("/dev/ttyUSB0", "crs97: serial device of the MARS control unit", None, True),
    "home_on_start": (True, "crs97: hard home and soft home at start", None, True),
    "crs97_time_scale": (1.0, "crs97: how much faster than real the controller runs (1 for the real arm; "
                              "the MARS emulator's --time-scale in tests)", (1.0, 1000.0), True),
}

HOLD_TOLERANCE_RAD = 0.01
STATE_NAMES = {RobotStatus.STATE_IDLE: "idle", RobotStatus.STATE_MOVING: "moving",
               RobotStatus.STATE_ERROR: "error", RobotStatus.STATE_ESTOP: "estop"}


class RobotNode(CheckedParameters, Node):
    def __init__(self, **kwargs):
        super().__init__("robot_node", **kwargs)
        for name, (default, description, bounds, read_only) in PARAMETERS.items():
            desc = ParameterDescriptor(description=description, read_only=read_only)
            if bounds is not None:
                desc.floating_point_range = [FloatingPointRange(from_value=bounds[0], to_value=bounds[1], step=0.0)]
            self.declare_parameter(name, default, desc)

        name = self.get_parameter("backend").value
        if name not in BACKENDS:
            raise ValueError(f"parameter backend='{name}' is not one of {', '.join(BACKENDS)}")
        self.limits = JointLimits.a465(self.get_parameter("speed_scale").value)
        self._lock = threading.RLock()
        self._estop = False
        self._error = ""
        self._fault = ""
        self._active_id = ""
        self._last_finished = ""
        self._finished = 0
        self._refused = 0

        status_qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                reliability=ReliabilityPolicy.RELIABLE)
        self.status_pub = self.create_publisher(RobotStatus, "robot/status", status_qos)
        self.joint_pub = self.create_publisher(JointState, "joint_states", 10)
        self.backend: RobotBackend = self._make_backend(name)
        if name == "mujoco":  # physics starts once the node is complete (it publishes through it)
            self.backend.start(self.sim_publisher.on_sim_tick, viewer=self.get_parameter("viewer").value)
        self.create_subscription(JointTrajectory, "robot/joint_trajectory", self._on_trajectory, 10)
        self.create_subscription(GripperCommand, "robot/gripper_command", self._on_gripper, 10)
        self.create_service(Trigger, "robot/estop", self._on_estop)
        self.create_service(Trigger, "robot/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(1.0 / self.get_parameter("status_rate_hz").value, self._on_status_timer,
                          callback_group=MutuallyExclusiveCallbackGroup())   # the heartbeat: never behind a command
        if name == "crs97":
            self.create_timer(1.0 / self.get_parameter("publish_rate_hz").value, self.publish_joint_states)
        self.publish_status()
        self.get_logger().info(f"robot_node: backend {name} ready")

    # -- backends --------------------------------------------------------------------------
    def _make_backend(self, name: str) -> RobotBackend:
        if name == "mujoco":
            from .mujoco_backend import MujocoBackend
            from .sim_ros import SimPublisher

            backend = MujocoBackend.from_scene_file(
                self.get_parameter("scene_file").value,
                real_time_factor=self.get_parameter("real_time_factor").value,
                idle_real_time_factor=self.get_parameter("idle_real_time_factor").value,
                publish_period_s=1.0 / self.get_parameter("publish_rate_hz").value,
                checkpoint_path=self.get_parameter("checkpoint_file").value or None)
            if backend.resumed_from is not None:
                self.get_logger().warning(f"resumed the simulation from {backend.resumed_from} "
                                          f"(sim time {backend.sim.time_s:.2f} s), not from the scene's start")
            self.sim_publisher = SimPublisher(self, backend, self.publish_joint_states, self.publish_status)
            return backend
        from .crs97_robot import Crs97RobotBackend

        return Crs97RobotBackend(self.get_parameter("tty_dev").value,
                                 home=self.get_parameter("home_on_start").value,
                                 expected_speedup=self.get_parameter("crs97_time_scale").value)

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name == "real_time_factor" and hasattr(self.backend, "set_real_time_factor"):
                self.backend.set_real_time_factor(float(p.value))
            if p.name == "speed_scale":
                self.limits = JointLimits.a465(float(p.value))
        return SetParametersResult(successful=True)

    # -- commands --------------------------------------------------------------------------
    def _refuse(self, what: str, reason: str) -> None:
        with self._lock:
            self._refused += 1
            self._error = f"{what} refused: {reason}"
        self.get_logger().warning(self._error)
        self.publish_status()

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        tid = trajectory_id(msg)
        if self._estop:
            self._refuse(f"trajectory {tid}", "e-stop is active; call robot/reset first")
            return
        if self._fault:
            self._refuse(f"trajectory {tid}", f"the controller reported an error ({self._fault}); "
                         "call robot/reset first")
            return
        try:
            if self.backend.is_moving():
                raise TrajectoryError("another trajectory is running; wait for robot/status idle")
            points = trajectory_from_msg(msg)
            traj = self._build(points)
        except TrajectoryError as exc:
            self._refuse(f"trajectory {tid}", str(exc))
            return
        with self._lock:   # together: a status in between would take it for finished at once
            self.backend.execute(traj)
            self._active_id = tid
            self._error = ""
        self.get_logger().info(f"trajectory {tid}: {len(points)} points, {traj.duration_s:.2f} s")
        self.publish_status()

    def _build(self, points) -> Trajectory:
        """Validate from where the arm is held (the servo reference: planners that chain moves
        plan from it) or, failing that, from where it is measured (a user who read
        joint_states); the two differ by tracking error only, else the measured one counts."""
        measured = self.backend.joint_positions()
        held = self.backend.commanded_positions()
        starts = [held, measured] if np.max(np.abs(held - measured)) < HOLD_TOLERANCE_RAD else [measured]
        first_error = None
        for start in starts:
            try:
                return Trajectory.build(points, start, self.limits)
            except TrajectoryError as exc:
                first_error = first_error or exc
        raise first_error

    def _on_gripper(self, msg: GripperCommand) -> None:
        if self._estop:
            self._refuse("gripper command", "e-stop is active; call robot/reset first")
            return
        if not (math.isfinite(msg.opening_m) and math.isfinite(msg.max_force_n)):
            self._refuse("gripper command", f"opening_m {msg.opening_m} and max_force_n {msg.max_force_n} "
                                            "must be finite")
            return
        if not 0.0 <= msg.opening_m <= self.backend.gripper_max_opening_m + 1e-9:
            self._refuse("gripper command", f"opening_m {msg.opening_m} m is outside "
                         f"[0, {self.backend.gripper_max_opening_m}] m")
            return
        if msg.max_force_n < 0:
            self._refuse("gripper command", f"max_force_n {msg.max_force_n} N is negative (0 = the backend's "
                                            "default force)")
            return
        self.backend.set_gripper(msg.opening_m, msg.max_force_n)
        self.publish_status()

    def _on_estop(self, request, response):
        self.backend.halt()
        with self._lock:
            self._estop = True
            if self._active_id:
                self._error = f"e-stop during trajectory {self._active_id}"
            self._active_id = ""
        self.get_logger().warning("E-STOP: motion halted; commands refused until robot/reset")
        self.publish_status()
        response.success, response.message = True, "halted; call robot/reset to accept commands"
        return response

    def _on_reset(self, request, response):
        done = self.backend.reset()
        with self._lock:
            self._estop = False
            self._error = ""
            self._fault = ""
        self.publish_status()
        response.success, response.message = True, f"accepting commands ({done})"
        return response

    # -- status ----------------------------------------------------------------------------
    def _on_status_timer(self) -> None:
        self.publish_status()

    def stamp(self) -> Time:
        sim = getattr(self, "sim_publisher", None)
        if sim is not None:  # mujoco: the simulation's time, before its first slice too (never the wall's)
            from .sim_ros import sim_time_msg

            return sim_time_msg(sim.last_snapshot.sim_time_s if sim.last_snapshot else sim.backend.sim.time_s)
        return self.get_clock().now().to_msg()

    def publish_status(self) -> None:
        err = self.backend.take_error() if hasattr(self, "backend") else None
        with self._lock:
            if err:
                self._fault = err
                self._error = err
                self._active_id = ""
                self.get_logger().error(f"controller error: {err}")
            if self._active_id and not self.backend.is_moving():
                self._last_finished = self._active_id
                self._finished += 1
                self._active_id = ""
            msg = RobotStatus()
            msg.header.stamp = self.stamp()
            if self._estop:
                msg.state = RobotStatus.STATE_ESTOP
            elif self._fault:
                msg.state = RobotStatus.STATE_ERROR
            elif self._active_id:
                msg.state = RobotStatus.STATE_MOVING
            else:
                msg.state = RobotStatus.STATE_IDLE
            msg.state_name = STATE_NAMES[msg.state]
            msg.backend = self.backend.name
            msg.last_error = self._error
            msg.active_trajectory = self._active_id
            msg.last_finished_trajectory = self._last_finished
            msg.trajectories_finished = self._finished
            msg.trajectories_refused = self._refused
            msg.gripper_opening_m = float(self.backend.gripper_opening())
            msg.gripper_target_m = float(self.backend.gripper_target())
        self.status_pub.publish(msg)

    def publish_joint_states(self, stamp: Time | None = None) -> None:
        msg = JointState()
        msg.header.stamp = stamp if stamp is not None else self.stamp()
        msg.name = list(JOINT_NAMES) + ["gripper"]
        msg.position = [float(v) for v in self.backend.joint_positions()] + [float(self.backend.gripper_opening())]
        msg.velocity = [float(v) for v in self.backend.joint_velocities()] + [0.0]
        self.joint_pub.publish(msg)

    def destroy_node(self):
        if hasattr(self, "backend"):
            self.backend.close()
        super().destroy_node()


def main(args=None) -> int:
    return run_node(RobotNode, "robot_node", (ValueError, BackendError), threads=2, args=args)

if __name__ == "__main__":
    raise SystemExit(main())
