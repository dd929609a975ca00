"""A blocking client of robot_node, camera_node and marker_detector_node for command-line tools
(calibrate_hand_eye --live, verify_calibration --live): send a trajectory and wait for its end,
command the gripper and wait until it stops, grab a frame taken after a given robot time (and
the markers detected in it). Thin: messages in and out, no planning.

Subscribes:
    robot/status          cube_sorter_interfaces/RobotStatus   TRANSIENT_LOCAL, RELIABLE
    joint_states          sensor_msgs/JointState   joint_1..joint_6 [rad], "gripper" [m]
    camera/image_raw, camera/camera_info   QoS matched to the publisher: RELIABLE when
                          camera_node runs with reliable:=true, else best effort
    sim/world_state       cube_sorter_interfaces/WorldState    optional ground truth (mujoco)
    vision/markers        cube_sorter_interfaces/MarkerArray   RELIABLE, after connect_detector()
                          (verify_calibration: the markers of a triggered frame)
Publishes:
    robot/joint_trajectory   trajectory_msgs/JointTrajectory   id in header.frame_id
    robot/gripper_command    cube_sorter_interfaces/GripperCommand   opening_m [m], max_force_n [N]
Calls:
    camera/trigger        std_srvs/Trigger   a frame on demand (without it: the next frame of
                          a camera publishing at a rate)
    <node>/get_parameters   rcl_interfaces/GetParameters   another node's parameters
                          (verify_calibration: marker_detector_node's scene and hand-eye files)

"Robot time" is the stamp of robot/status and joint_states: sim time under the mujoco
backend, the node clock under crs97. camera_node's sim backend stamps a frame with the sim
time of the state it renders, so frames and joint states share that clock.

The node spins on a SingleThreadedExecutor in a thread of its own; its callbacks only store
messages and notify a condition, on which the caller's thread waits with deadlines. Every
failure is a ``CellError`` whose message says what is wrong and what to do.
"""
from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from typing import Callable, Sequence

import numpy as np

from cube_sorter_robot.robot_client import (GRIPPER_SETTLE_S, RESET_HINT, RETRIGGER_S, ROBOT_HINT, MoveResult,
                                            StatusView, TrajectoryWatch, gripper_acknowledged, gripper_settled,
                                            stamp_s, trajectory_id)
from cube_sorter_robot.trajectory import JOINT_NAMES

CAMERA_HINT = ("is camera_node running? ros2 run cube_sorter_vision camera_node "
               "(in simulation: --ros-args -p backend:=sim -p reliable:=true)")
DETECTOR_HINT = ("is marker_detector_node running? ros2 run cube_sorter_vision marker_detector_node "
                 "(in simulation: --ros-args -p reliable_images:=true)")


class CellError(Exception):
    """The robot or the camera cannot do what was asked; the message says why."""


class LiveCell:
    """The client. ``close()`` it (or use it as a context manager)."""

    def __init__(self, node_name: str = "calibrate_hand_eye", ros_args: Sequence[str] | None = None):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        from cube_sorter_interfaces.msg import GripperCommand, RobotStatus, WorldState

        self._rclpy = rclpy
        self.context = Context()
        # Ctrl-C stays a KeyboardInterrupt of the caller's thread, which then closes the cell
        rclpy.init(args=list(ros_args) if ros_args else None, context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(node_name, context=self.context)
        self._cond = threading.Condition()
        self.status = None
        self._joints: deque = deque(maxlen=3000)     # (t, q (6,), dq (6,), gripper opening)
        self._images: deque = deque(maxlen=4)
        self._infos: deque = deque(maxlen=8)
        self._worlds: deque = deque(maxlen=400)
        self._markers: deque = deque(maxlen=8)
        self._traj_count = 0
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(RobotStatus, "robot/status", self._on_status, latched)
        self.node.create_subscription(JointState, "joint_states", self._on_joints, 50)
        self.node.create_subscription(WorldState, "sim/world_state", self._on_world, 20)
        self.traj_pub = self.node.create_publisher(JointTrajectory, "robot/joint_trajectory", 10)
        self.grip_pub = self.node.create_publisher(GripperCommand, "robot/gripper_command", 10)
        self._GripperCommand = GripperCommand
        self._RobotStatus = RobotStatus
        self._trigger = None
        self.camera_reliable = None
        # one thread runs the callbacks (they only store): when it stops, none is in flight
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="live_cell", daemon=True)
        self._thread.start()

    # -- plumbing ---------------------------------------------------------------------------
    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            while not self._stop.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass

    def close(self) -> None:
        """Stop spinning, then destroy the node and shut the context down."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "LiveCell":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _wait(self, predicate: Callable[[], object], timeout_s: float) -> object:
        """Wait (caller's thread) until ``predicate()`` (called with the lock held) is truthy;
        its value, or None at the deadline."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                value = predicate()
                if value:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.05))

    def _notify(self) -> None:
        with self._cond:
            self._cond.notify_all()

    # -- callbacks (store and notify only) --------------------------------------------------
    def _on_status(self, msg) -> None:
        with self._cond:
            self.status = msg
            self._cond.notify_all()

    def _on_joints(self, msg) -> None:
        names = list(msg.name)
        if not all(n in names for n in JOINT_NAMES):
            return
        idx = [names.index(n) for n in JOINT_NAMES]
        q = np.array([msg.position[i] for i in idx], float)
        dq = np.array([msg.velocity[i] for i in idx], float) if len(msg.velocity) == len(names) else np.zeros(6)
        gripper = float(msg.position[names.index("gripper")]) if "gripper" in names else math.nan
        with self._cond:
            self._joints.append((stamp_s(msg.header.stamp), q, dq, gripper))
            self._cond.notify_all()

    def _on_world(self, msg) -> None:
        with self._cond:
            self._worlds.append((stamp_s(msg.header.stamp), msg))
            self._cond.notify_all()

    def _on_image(self, msg) -> None:
        with self._cond:
            self._images.append(msg)
            self._cond.notify_all()

    def _on_markers(self, msg) -> None:
        with self._cond:
            self._markers.append(msg)
            self._cond.notify_all()

    def _on_info(self, msg) -> None:
        with self._cond:
            self._infos.append(msg)
            self._cond.notify_all()

    # -- the robot --------------------------------------------------------------------------
    def wait_for_robot(self, timeout_s: float) -> None:
        """Until robot/status and joint_states arrive and robot_node listens to our commands."""
        if not self._wait(lambda: self.status is not None, timeout_s):
            raise CellError(f"no robot status (/robot/status) within {timeout_s:g} s: {ROBOT_HINT}")
        if not self._wait(lambda: len(self._joints) > 0, timeout_s):
            raise CellError(f"robot_node publishes /robot/status but no /joint_states within {timeout_s:g} s: "
                            "is it the cube_sorter robot_node?")
        deadline = time.monotonic() + timeout_s
        while self.traj_pub.get_subscription_count() < 1 or self.grip_pub.get_subscription_count() < 1:
            if time.monotonic() > deadline:
                raise CellError(f"nothing subscribes to /robot/joint_trajectory and /robot/gripper_command "
                                f"within {timeout_s:g} s: {ROBOT_HINT}")
            time.sleep(0.05)
        self.check_robot()

    def check_robot(self) -> None:
        """CellError when robot_node reports an error or an e-stop."""
        st = self.status
        if st is None:
            raise CellError(f"no robot status: {ROBOT_HINT}")
        if st.state in (self._RobotStatus.STATE_ERROR, self._RobotStatus.STATE_ESTOP):
            raise CellError(f"robot_node is in {st.state_name} ({st.last_error or 'no reason given'}); "
                            f"clear it, then reset: {RESET_HINT}")

    @property
    def backend(self) -> str:
        return self.status.backend if self.status is not None else ""

    def robot_time_s(self) -> float:
        with self._cond:
            t = [stamp_s(self.status.header.stamp)] if self.status is not None else []
            if self._joints:
                t.append(self._joints[-1][0])
        return max(t) if t else 0.0

    def joint_positions(self) -> np.ndarray:
        with self._cond:
            if not self._joints:
                raise CellError(f"no /joint_states: {ROBOT_HINT}")
            return self._joints[-1][1].copy()

    def is_moving(self) -> bool:
        st = self.status
        return st is not None and st.state == self._RobotStatus.STATE_MOVING

    def wait_idle(self, timeout_s: float) -> None:
        if not self._wait(lambda: self.status is not None and self.status.state != self._RobotStatus.STATE_MOVING,
                          timeout_s):
            raise CellError(f"the arm is still moving ({self.status.active_trajectory}) after {timeout_s:g} s")
        self.check_robot()

    def execute(self, points, label: str, timeout_s: float) -> float:
        """Send ``points`` (trajectory.TrajectoryPoint, after the start, times from it) as one
        JointTrajectory and wait until robot_node reports it finished; returns the robot time
        of that report. CellError when it is refused (with robot_node's reason), the robot
        goes into error or e-stop, or it does not finish within ``timeout_s`` wall seconds."""
        from cube_sorter_robot.trajectory_ros import trajectory_to_msg

        if not points:
            return self.robot_time_s()
        self.check_robot()
        self._traj_count += 1
        tid = trajectory_id(f"{self.node.get_name()}-{os.getpid()}", self._traj_count, label)
        watch = TrajectoryWatch(tid, self.status.trajectories_refused)
        self.traj_pub.publish(trajectory_to_msg(points, tid))
        outcome = self._wait(lambda: watch.update(StatusView.of(self.status)), timeout_s)
        if outcome is None:
            st = self.status
            raise CellError(f"the {label} move did not finish within {timeout_s:g} s (robot_node: "
                            f"{st.state_name}, running '{st.active_trajectory}'); {ROBOT_HINT}")
        if outcome.result is MoveResult.REFUSED:
            raise CellError(f"robot_node refused the {label} move: {outcome.detail}")
        if outcome.result is MoveResult.FAULT:
            raise CellError(f"during the {label} move {outcome.detail}; {RESET_HINT}")
        return outcome.stamp_s

    def gripper(self, opening_m: float, max_force_n: float = 0.0, settle_s: float = GRIPPER_SETTLE_S,
                timeout_s: float = 10.0) -> float:
        """Command the opening [m] and wait until the measured opening (joint_states
        "gripper") stays within 0.3 mm for ``settle_s`` of robot time; returns the opening
        robot/status reports after that."""
        self.check_robot()
        refused_before = self.status.trajectories_refused
        self.grip_pub.publish(self._GripperCommand(opening_m=float(opening_m), max_force_n=float(max_force_n)))
        # robot_node publishes its status on every gripper command: its target is the ack
        # (within 0.5 mm: the crs97 backend rounds to its ADC steps)
        ack = self._wait(lambda: self.status if gripper_acknowledged(StatusView.of(self.status), opening_m,
                                                                     refused_before) else None, timeout_s)
        if ack is None:
            raise CellError(f"robot_node did not take the gripper command ({opening_m * 1000:.0f} mm) within "
                            f"{timeout_s:g} s: {ROBOT_HINT}")
        if ack.trajectories_refused > refused_before and "gripper command refused" in ack.last_error:
            raise CellError(f"robot_node refused the gripper command: {ack.last_error}")
        t_cmd = stamp_s(ack.header.stamp)

        def settled():
            # a little more than settle_s after the command: the ack's stamp may lead the samples
            samples = [(t, g) for t, _, _, g in self._joints if t >= t_cmd]
            if not samples or samples[-1][0] - t_cmd < settle_s + 0.02:
                return None
            done = gripper_settled(samples, t_cmd, settle_s)
            if done is None:
                return ("error", "joint_states carries no 'gripper' opening")
            return ("done", samples[-1][0]) if done else None

        result = self._wait(settled, timeout_s)
        if result is None:
            raise CellError(f"the gripper did not settle within {timeout_s:g} s after the command to "
                            f"{opening_m * 1000:.0f} mm")
        kind, value = result
        if kind != "done":
            raise CellError(f"gripper: {value}")
        t_done = value
        st = self._wait(lambda: self.status if stamp_s(self.status.header.stamp) >= t_done else None, 5.0)
        if st is None:
            raise CellError(f"no robot status after the gripper stopped: {ROBOT_HINT}")
        return float(st.gripper_opening_m)

    def wait_robot_time(self, t_s: float, timeout_s: float) -> float:
        """Until joint_states are stamped at or after ``t_s``; returns that stamp."""
        value = self._wait(lambda: self._joints[-1][0] if self._joints and self._joints[-1][0] >= t_s else None,
                           timeout_s)
        if value is None:
            raise CellError(f"the robot clock did not reach {t_s:.2f} s within {timeout_s:g} s: {ROBOT_HINT}")
        return value

    def joint_state_near(self, t_s: float) -> tuple[float, np.ndarray, np.ndarray, float]:
        """The joint state stamped nearest ``t_s``: (stamp, q, dq, gripper opening)."""
        with self._cond:
            if not self._joints:
                raise CellError(f"no /joint_states: {ROBOT_HINT}")
            return min(self._joints, key=lambda j: abs(j[0] - t_s))

    # -- ground truth (simulation only) -----------------------------------------------------
    def has_world_state(self, timeout_s: float = 0.0) -> bool:
        return bool(self._wait(lambda: len(self._worlds) > 0, timeout_s)) if timeout_s > 0 else len(self._worlds) > 0

    def world_state_near(self, t_s: float):
        """(stamp, WorldState) nearest ``t_s``, or None without a simulator."""
        with self._cond:
            if not self._worlds:
                return None
            return min(self._worlds, key=lambda w: abs(w[0] - t_s))

    # -- the camera -------------------------------------------------------------------------
    def connect_camera(self, timeout_s: float) -> None:
        """Subscribe to the camera with its publisher's reliability; find camera/trigger."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, Image
        from std_srvs.srv import Trigger

        topic = self.node.resolve_topic_name("camera/image_raw")
        deadline = time.monotonic() + timeout_s
        while True:
            infos = self.node.get_publishers_info_by_topic(topic)
            if infos:
                break
            if time.monotonic() > deadline:
                raise CellError(f"nothing publishes {topic} within {timeout_s:g} s: {CAMERA_HINT}")
            time.sleep(0.05)
        self.camera_reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        qos = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE if self.camera_reliable
                         else ReliabilityPolicy.BEST_EFFORT)
        image_sub = self.node.create_subscription(Image, "camera/image_raw", self._on_image, qos)
        self.node.create_subscription(CameraInfo, "camera/camera_info", self._on_info, qos)
        self._Trigger = Trigger
        client = self.node.create_client(Trigger, "camera/trigger")
        if client.wait_for_service(timeout_sec=min(3.0, timeout_s)):
            self._trigger = client
        # matched before the first trigger, or its frame goes to nobody
        while image_sub.get_publisher_count() < 1 and time.monotonic() < deadline + 5.0:
            time.sleep(0.05)

    @property
    def can_trigger(self) -> bool:
        return self._trigger is not None

    def grab_frame(self, not_before_s: float, timeout_s: float, retrigger_s: float = RETRIGGER_S):
        """A frame stamped at or after ``not_before_s`` (robot time) and the camera_info
        sent with it (None when none came): triggered through camera/trigger when the
        camera offers it (again every ``retrigger_s`` while none arrives: a best-effort
        frame may be lost), else the next frame of a camera publishing at a rate."""
        deadline = time.monotonic() + timeout_s
        requests = stale = 0
        newest = None
        failed = ""
        while time.monotonic() < deadline:
            with self._cond:
                self._images.clear()
            if self._trigger is not None:
                future = self._trigger.call_async(self._Trigger.Request())
                future.add_done_callback(lambda _f: self._notify())
                requests += 1
                if not self._wait(future.done, min(retrigger_s, max(0.0, deadline - time.monotonic()))):
                    continue
                response = future.result()
                if response is None or not response.success:
                    # e.g. a sim camera that has no world state yet: ask again until the deadline
                    failed = response.message if response is not None else "no answer"
                    time.sleep(0.2)
                    continue
                failed = ""
            wait_s = min(retrigger_s, max(0.0, deadline - time.monotonic()))
            image = self._wait(lambda: self._images[-1] if self._images else None, wait_s)
            if image is None:
                continue                      # lost (best effort) or not sent yet: ask again
            t = stamp_s(image.header.stamp)
            if t < not_before_s - 1e-9:
                stale += 1                    # rendered from a state older than asked: again
                newest = t if newest is None else max(newest, t)
                continue
            # camera_node sends the camera_info after the image, with the same stamp
            info = self._wait(lambda: next((m for m in reversed(self._infos)
                                            if abs(stamp_s(m.header.stamp) - t) < 1e-6), None), 1.0)
            return image, info
        if failed:
            raise CellError(f"camera/trigger failed for {timeout_s:g} s: {failed} (camera_node's log says why; "
                            "its sim backend needs robot_node's /sim/world_state)")
        how = f"{requests} triggered frames" if self._trigger is not None else "the camera's frames"
        how += f", {stale} of them older, the newest stamped {newest:.2f} s" if stale else ""
        raise CellError(f"no camera frame taken after robot time {not_before_s:.2f} s within {timeout_s:g} s "
                        f"({how}); {CAMERA_HINT}")

    # -- the marker detector ----------------------------------------------------------------
    def connect_detector(self, timeout_s: float) -> None:
        """Subscribe to vision/markers (RELIABLE, as marker_detector_node publishes it) once
        something publishes it."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from cube_sorter_interfaces.msg import MarkerArray

        topic = self.node.resolve_topic_name("vision/markers")
        deadline = time.monotonic() + timeout_s
        while not self.node.get_publishers_info_by_topic(topic):
            if time.monotonic() > deadline:
                raise CellError(f"nothing publishes {topic} within {timeout_s:g} s: {DETECTOR_HINT}")
            time.sleep(0.05)
        sub = self.node.create_subscription(MarkerArray, "vision/markers", self._on_markers,
                                            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        while sub.get_publisher_count() < 1 and time.monotonic() < deadline + 5.0:
            time.sleep(0.05)

    def photo_markers(self, not_before_s: float, timeout_s: float):
        """The vision/markers of a frame stamped at or after ``not_before_s`` (robot time):
        a frame is grabbed (``grab_frame``), then the MarkerArray with its stamp awaited;
        when none comes within 5 s (the detector dropped the frame) another is grabbed.
        Returns (MarkerArray, Image, CameraInfo or None)."""
        deadline = time.monotonic() + timeout_s
        frames = 0
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise CellError(f"no vision/markers for {frames} frame(s) taken after robot time "
                                f"{not_before_s:.2f} s within {timeout_s:g} s: {DETECTOR_HINT}")
            with self._cond:
                self._markers.clear()
            image, info = self.grab_frame(not_before_s, left)
            frames += 1
            t = stamp_s(image.header.stamp)
            markers = self._wait(lambda: next((m for m in self._markers if abs(stamp_s(m.header.stamp) - t) < 1e-6),
                                              None), min(5.0, max(0.0, deadline - time.monotonic())))
            if markers is not None:
                return markers, image, info

    # -- other nodes' parameters ------------------------------------------------------------
    def remote_parameters(self, node_name: str, names: Sequence[str], timeout_s: float) -> dict:
        """``{name: value}`` of parameters of the node ``node_name`` (its get_parameters
        service); {} when the node does not answer within ``timeout_s``."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        client = self.node.create_client(GetParameters, f"{node_name.rstrip('/')}/get_parameters")
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                return {}
            future = client.call_async(GetParameters.Request(names=list(names)))
            future.add_done_callback(lambda _f: self._notify())
            if not self._wait(future.done, timeout_s) or future.result() is None:
                return {}
            return {n: parameter_value_to_python(v) for n, v in zip(names, future.result().values)}
        finally:
            self.node.destroy_client(client)
