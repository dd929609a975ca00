"""The coordinator's state machine's vocabulary: its states and transition table, the events it
takes and the commands it gives (no rclpy).

Events are what the node reads from messages (cube_sorter_planner.coordinator_io builds them);
commands are what it must send, call or write. Units are in the names: metres, radians,
seconds; stamps in nanoseconds (``*_ns``) where a stamp identifies a photo.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from cube_sorter_robot.robot_client import StatusView

from .workspace import BoxPlace, SeenCube


class State(enum.Enum):
    INIT = "INIT"
    PHOTO = "PHOTO"
    BOXES = "BOXES"
    LAYER = "LAYER"
    ORDER = "ORDER"
    SORT_CUBE = "SORT_CUBE"
    DONE = "DONE"
    ERROR = "ERROR"


class Trigger(enum.Enum):
    START = "start"
    HOME_REACHED = "home reached"
    PHOTO_LIMIT = "max_photos reached"
    FIRST_PHOTO = "first photo"
    BOXES_FIXED = "boxes fixed"
    PICK_LIST = "pick list"
    NOTHING_LEFT = "nothing left"
    ORDERED = "ordered"
    ORDER_DONE = "order done"
    CUBE_CHOSEN = "cube chosen"
    CUBE_PLACED = "cube placed"
    CUBE_SKIPPED = "cube skipped"
    CUBE_BLOCKED = "cube blocked"
    CUBE_PARKING = "cube parking"
    CUBE_PARKED = "cube parked"
    CUBE_PUSHING = "cube pushing"
    CUBE_PUSHED = "cube pushed"
    GRASP_FAILED = "grasp failed"
    PHOTO_RETAKE = "photo retaken"
    FAULT = "fault"
    ROBOT_BACK = "robot back"


_RUNNING = (State.INIT, State.PHOTO, State.BOXES, State.LAYER, State.ORDER, State.SORT_CUBE)
#: (state, trigger) -> next state: every transition the machine makes.
TRANSITIONS: dict[tuple[State | None, Trigger], State] = {
    (None, Trigger.START): State.INIT,
    (State.INIT, Trigger.HOME_REACHED): State.PHOTO,
    (State.PHOTO, Trigger.PHOTO_LIMIT): State.DONE,
    (State.PHOTO, Trigger.FIRST_PHOTO): State.BOXES,
    (State.BOXES, Trigger.BOXES_FIXED): State.LAYER,
    (State.PHOTO, Trigger.PICK_LIST): State.LAYER,
    (State.LAYER, Trigger.NOTHING_LEFT): State.DONE,
    (State.LAYER, Trigger.ORDERED): State.ORDER,
    (State.ORDER, Trigger.ORDER_DONE): State.PHOTO,
    (State.ORDER, Trigger.CUBE_CHOSEN): State.SORT_CUBE,
    (State.SORT_CUBE, Trigger.CUBE_PLACED): State.ORDER,
    (State.SORT_CUBE, Trigger.CUBE_SKIPPED): State.ORDER,
    (State.SORT_CUBE, Trigger.CUBE_BLOCKED): State.ORDER,
    (State.SORT_CUBE, Trigger.CUBE_PARKING): State.SORT_CUBE,
    (State.SORT_CUBE, Trigger.CUBE_PARKED): State.ORDER,
    (State.SORT_CUBE, Trigger.CUBE_PUSHING): State.SORT_CUBE,
    (State.SORT_CUBE, Trigger.CUBE_PUSHED): State.PHOTO,
    (State.SORT_CUBE, Trigger.GRASP_FAILED): State.PHOTO,
    (State.PHOTO, Trigger.PHOTO_RETAKE): State.PHOTO,
    (State.ERROR, Trigger.ROBOT_BACK): State.INIT,
    **{(s, Trigger.FAULT): State.ERROR for s in _RUNNING},
}


# -- events: what the node hands in -------------------------------------------------------------
@dataclass(frozen=True)
class Tick:
    """The timer: time passes. ``camera_ready``: camera/trigger has a server."""

    camera_ready: bool = True


@dataclass(frozen=True)
class RobotStatusEvent:
    status: StatusView


@dataclass(frozen=True)
class JointsEvent:
    stamp_s: float
    q_rad: np.ndarray | None          # joint_1..joint_6; None: the message lacked one
    gripper_m: float | None = None    # the measured opening, when joint_states carries it


@dataclass(frozen=True)
class PickView:
    marker_id: int
    layer: int
    center_m: tuple[float, float, float]
    yaw_rad: float
    finger_yaw_rad: float
    box_id: int
    place_center_m: tuple[float, float, float]
    place_finger_yaw_rad: float
    transfer_z_m: float


@dataclass(frozen=True)
class UnsolvableView:
    marker_id: int
    center_m: tuple[float, float, float]
    yaw_rad: float
    is_virtual: bool
    reason: str


@dataclass(frozen=True)
class PickListEvent:
    stamp_ns: int                      # of the markers it was planned from (robot time)
    working_layer: int
    picks: tuple[PickView, ...]
    unsolvable: tuple[UnsolvableView, ...]
    assignment: tuple[tuple[int, int], ...]   # (cube id, box id)
    sorted_count: int
    message: str
    refused: bool = False              # the planner refused the photo's markers


@dataclass(frozen=True)
class MarkersEvent:
    stamp_ns: int
    cubes: tuple[SeenCube, ...]
    boxes: tuple[BoxPlace, ...] = ()     # the boxes of the photo, from their markers


@dataclass(frozen=True)
class TriggerAnswer:
    ok: bool
    message: str = ""


Event = Tick | RobotStatusEvent | JointsEvent | PickListEvent | MarkersEvent | TriggerAnswer


# -- commands: what the node sends out ----------------------------------------------------------
@dataclass(frozen=True)
class SendTrajectory:
    trajectory_id: str
    points: tuple                      # trajectory.TrajectoryPoint, times from the start


@dataclass(frozen=True)
class SendGripper:
    opening_m: float


@dataclass(frozen=True)
class TriggerPhoto:
    pass


@dataclass(frozen=True)
class PublishBlocked:
    positions_m: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class PublishState:
    state: str
    previous_state: str
    message: str
    cubes_sorted: int
    cubes_skipped: int
    cubes_total: int
    current_cube_id: int


@dataclass(frozen=True)
class SaveImage:
    """Save the detector's debug image stamped at or after ``not_before_s`` as ``<name>.png``."""

    name: str
    not_before_s: float


@dataclass(frozen=True)
class Log:
    level: str                         # "info", "warning", "error"
    text: str


@dataclass(frozen=True)
class Finish:
    """The run is over: write the report (the recorder holds it), then exit with ``exit_code``."""

    exit_code: int
    summary: str


Command = SendTrajectory | SendGripper | TriggerPhoto | PublishBlocked | PublishState | SaveImage | Log | Finish
