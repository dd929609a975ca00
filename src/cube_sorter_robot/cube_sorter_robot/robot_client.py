"""How a client talks to robot_node and camera_node: the protocol, without ROS (no rclpy).

One place for the rules that the coordinator (cube_sorter_planner.cell_machine) and the
blocking command-line client (cube_sorter_vision.live_cell) follow, so that both read
robot_node's answers the same way:

* **Trajectories.** A trajectory is sent with an id in ``header.frame_id``; robot/status then
  reports it as ``last_finished_trajectory`` when it ran to its end, or counts it in
  ``trajectories_refused`` with the id in ``last_error`` when it was refused. An error or e-stop
  of the robot ends the wait too. ``TrajectoryWatch`` turns successive statuses into one
  ``MoveOutcome``.
* **The gripper.** A gripper command has no id: it is done when the measured opening
  (joint_states "gripper") stays within ``GRIPPER_STILL_M`` for ``GRIPPER_SETTLE_S`` of robot
  time. ``gripper_settled`` decides that from (stamp, opening) samples.
* **Frames.** camera/trigger asks for a frame on demand; a frame travels best effort and may be
  lost, so the request is repeated every ``RETRIGGER_S`` wall seconds while nothing comes, and
  a failed trigger (a sim camera without its first world state) is repeated after
  ``TRIGGER_RETRY_S``. ``FrameRequest`` keeps that bookkeeping.

``StatusView`` is the part of cube_sorter_interfaces/RobotStatus the protocol reads, so that the
rules run (and are tested) on plain values.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

#: Robot seconds the measured gripper opening must stay put for a gripper command to be done.
GRIPPER_SETTLE_S = 0.15
#: The opening [m] counts as still while it moves less than this within GRIPPER_SETTLE_S.
GRIPPER_STILL_M = 3e-4
#: robot_node's ack of a gripper command: its status' gripper_target within this of the command [m]
#: (the crs97 backend rounds to its ADC steps).
GRIPPER_ACK_M = 5e-4
#: Wall seconds without the frame (or its markers) before camera/trigger is called again.
RETRIGGER_S = 5.0
#: Wall seconds before a failed camera/trigger call is repeated.
TRIGGER_RETRY_S = 0.5

#: RobotStatus.state values (cube_sorter_interfaces/msg/RobotStatus.msg).
STATE_IDLE, STATE_MOVING, STATE_ERROR, STATE_ESTOP = 0, 1, 2, 3

ROBOT_HINT = "is robot_node running? ros2 run cube_sorter_robot robot_node"
RESET_HINT = "ros2 service call /robot/reset std_srvs/srv/Trigger"


def stamp_s(stamp) -> float:
    """Seconds of a builtin_interfaces/Time (anything with ``sec`` and ``nanosec``)."""
    return stamp.sec + stamp.nanosec * 1e-9


@dataclass(frozen=True)
class StatusView:
    """What the protocol reads of one robot/status message."""

    stamp_s: float                 # robot time of the status (sim time under the mujoco backend)
    state: int                     # STATE_*
    state_name: str = ""
    last_error: str = ""
    last_finished_trajectory: str = ""
    trajectories_refused: int = 0
    active_trajectory: str = ""
    gripper_target_m: float = math.nan

    @classmethod
    def of(cls, msg) -> "StatusView":
        """From a cube_sorter_interfaces/RobotStatus message."""
        return cls(stamp_s=stamp_s(msg.header.stamp), state=int(msg.state), state_name=msg.state_name,
                   last_error=msg.last_error, last_finished_trajectory=msg.last_finished_trajectory,
                   trajectories_refused=int(msg.trajectories_refused),
                   active_trajectory=msg.active_trajectory, gripper_target_m=float(msg.gripper_target_m))

    @property
    def faulted(self) -> bool:
        """In error or e-stop: the robot takes no motion until it is reset."""
        return self.state in (STATE_ERROR, STATE_ESTOP)

    @property
    def moving(self) -> bool:
        return self.state == STATE_MOVING


class MoveResult(enum.Enum):
    DONE = "done"            # ran to its end
    REFUSED = "refused"      # robot_node refused it (malformed, out of limits, not from here)
    FAULT = "fault"          # the robot went into error or e-stop
    TIMEOUT = "timeout"      # not done by the deadline


@dataclass(frozen=True)
class MoveOutcome:
    result: MoveResult
    detail: str = ""          # robot_node's reason (refused, fault)
    stamp_s: float = math.nan  # robot time of the status that reported it done


def trajectory_id(prefix: str, count: int, label: str) -> str:
    """The id a client gives its ``count``-th trajectory: ``<prefix>-<count>-<label>``."""
    return f"{prefix}-{count}-{label}"


class TrajectoryWatch:
    """Waits for one sent trajectory: ``update(status, now_s)`` is None while it runs.

    ``refused_before``: the status' ``trajectories_refused`` when it was sent;
    ``deadline_s``: on the clock ``now_s`` is given in (None: no deadline)."""

    def __init__(self, trajectory_id: str, refused_before: int, deadline_s: float | None = None):
        self.trajectory_id = trajectory_id
        self.refused_before = int(refused_before)
        self.deadline_s = deadline_s

    def update(self, status: StatusView | None, now_s: float | None = None) -> MoveOutcome | None:
        if status is not None:
            if status.last_finished_trajectory == self.trajectory_id:
                return MoveOutcome(MoveResult.DONE, stamp_s=status.stamp_s)
            if status.trajectories_refused > self.refused_before and self.trajectory_id in status.last_error:
                return MoveOutcome(MoveResult.REFUSED, status.last_error)
            if status.faulted:
                return MoveOutcome(MoveResult.FAULT, f"robot_node went into {status.state_name} "
                                                     f"({status.last_error or 'no reason given'})")
        if self.deadline_s is not None and now_s is not None and now_s > self.deadline_s:
            return MoveOutcome(MoveResult.TIMEOUT)
        return None


def gripper_settled(samples, t_cmd_s: float, settle_s: float = GRIPPER_SETTLE_S) -> bool | None:
    """Whether a gripper commanded at robot time ``t_cmd_s`` has stopped, from ``samples``
    ((stamp [s], opening [m]) of joint_states, oldest first).

    True: it has stayed within GRIPPER_STILL_M for the last ``settle_s`` after the command;
    False: not yet (too few samples after the command, or still moving); None: the samples
    after the command carry no opening (NaN: joint_states without a "gripper" entry)."""
    recent = [(t, w) for t, w in samples if t >= t_cmd_s]
    if not recent or recent[-1][0] - t_cmd_s < settle_s:
        return False
    window = [w for t, w in recent if t >= recent[-1][0] - settle_s]
    if not all(math.isfinite(w) for w in window):
        return None
    return max(window) - min(window) < GRIPPER_STILL_M


def gripper_acknowledged(status: StatusView, opening_m: float, refused_before: int) -> bool:
    """robot_node took the gripper command (its target is the commanded opening) or refused one."""
    return abs(status.gripper_target_m - opening_m) < GRIPPER_ACK_M or status.trajectories_refused > refused_before


class FrameRequest:
    """The bookkeeping of asking camera/trigger for one fresh frame (wall clock).

    ``sent(now)`` after each call; ``answered(ok, message, now)`` with the call's answer;
    ``should_call(now)`` says when to call again: after a failed answer TRIGGER_RETRY_S later,
    after a good one RETRIGGER_S later if the frame's result has not come by then, and after a
    call that got no answer for RETRIGGER_S (then counted as failed)."""

    def __init__(self, now_s: float, timeout_s: float):
        self.deadline_s = now_s + timeout_s
        self.calls = 0
        self.last_sent_s = -math.inf
        self.pending = False          # a call without its answer yet
        self.error = ""               # the last failed answer's message ("" after a good one)
        self.ok = False               # a call has succeeded (a frame is on its way)

    def sent(self, now_s: float) -> None:
        self.calls += 1
        self.last_sent_s = now_s
        self.pending = True

    def answered(self, ok: bool, message: str) -> None:
        self.pending = False
        self.ok = self.ok or ok
        self.error = "" if ok else (message or "no response")

    def expired(self, now_s: float) -> bool:
        return now_s > self.deadline_s

    def should_call(self, now_s: float) -> bool:
        if self.calls == 0:
            return True
        if self.pending:
            if now_s - self.last_sent_s < RETRIGGER_S:
                return False
            # no answer at all (the camera died with the call in flight): a failed call
            self.answered(False, f"camera/trigger did not answer within {RETRIGGER_S:g} s")
        wait = TRIGGER_RETRY_S if self.error else RETRIGGER_S
        return now_s - self.last_sent_s >= wait

    def failure(self, what: str) -> str:
        """The line that says why the photo failed, at the deadline."""
        if self.error:
            return (f"camera trigger failed for photo_timeout_s ({self.calls} tries): {self.error}; "
                    "is camera_node getting sim/world_state?")
        return f"no {what} for the photo within photo_timeout_s ({self.calls} frames requested)"
