"""The coordinator's state machine (spec.md, "The state machine"), without ROS (no rclpy).

``CellMachine.step(event) -> list[Command]``: the node turns each message into an event and each
command into a message; everything the run decides happens here.

States (``State``), every transition one row of ``TRANSITIONS``:
    INIT       open the gripper, move to the soft-home pose (the crs97 backend homes at start);
               a restarted coordinator first waits for a running motion to end; camera_node
               may still be starting (the first photo waits for camera/trigger, not the arm)
    PHOTO      a frame stamped after the arm stopped, and the pick list planned from it; taken
               where the arm stands after a place, or after a short turn of joint 1, when from
               there the arm hides nothing the next plan needs (``photo_spot``, the cell's camera
               model: ``photo_where_clear``), otherwise after the photo move (joint 1 out of the
               camera's view, the arm folded)
    BOXES      first photo only: the planner fixed the boxes and the id-to-box assignment
    LAYER      the planner's working layer; nothing graspable left -> DONE
    ORDER      the planner's order of the working layer (cubes skipped before are left out)
    SORT_CUBE  approach, open, descend, close, lift, transfer, lower, open, retreat. A cube out
               of reach, or with no motion, is reported and skipped. A grasp that closes on
               nothing, or a cube still where it was at the next photo, is retried once, then
               reported and skipped. A cube whose every motion would hit other cubes is
               *blocked*: sent to the planner (``PublishBlocked``), which plans around it, and
               tried again after the next cube placed (at most ``MAX_BLOCKS`` times); blocked
               only where it would be put down, it is parked on a free spot of the table.
               A cube no grasp fits for want of room beside it (``pushing.should_push``) is first
               pushed by the closed fingers (``motion.push.plan_push``, at most ``MAX_PUSHES``
               times), then a fresh photo; when no push fits with the cubes of a photo taken
               before a cube was placed, it waits for the next photo instead of being blocked.
    DONE       every cube sorted or reported
    ERROR      a robot error or e-stop, a refused or timed-out motion, a photo that never came

Segments: a job's consecutive moves go to robot_node as one trajectory (``MachineConfig.join_moves``,
``_joined``), so the arm does not wait at each stop for the next command; a gripper command ends
the join unless it changes nothing.

Time: ``clock()`` gives (node clock [s], wall clock [s]); the node clock is sim time under the
mujoco backend. Motion deadlines run on the node clock, photo deadlines on the wall clock.
"""
from __future__ import annotations

import enum
import math
import re
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from cube_sorter_robot.motion import PickRequest, Segment, Unreachable, join_moves, plan_any_grasp, with_dwell
from cube_sorter_robot.motion.push import grasp_fits_where_it_stands, plan_push
from cube_sorter_robot.robot_client import (GRIPPER_ACK_M, FrameRequest, MoveResult, StatusView, TrajectoryWatch,
                                            gripper_acknowledged, gripper_settled, trajectory_id)

from .cell_events import (_RUNNING, TRANSITIONS, Finish, JointsEvent, Log, MarkersEvent, PickListEvent, PickView, PublishBlocked,
                          PublishState, RobotStatusEvent, SaveImage, SendGripper, SendTrajectory, Tick,
                          State, Trigger, TriggerAnswer, TriggerPhoto)
from .cube_ledger import MAX_ATTEMPTS, MAX_BLOCKS, SAME_CUBE_M, CubeLedger, CubeRecord, Outcome, Reason
from .photo_spot import Put, choose, watched
from .pushing import should_push, without_cubes
from .run_report import RunRecorder
from .workspace import PARK_TRIES, CellGeometry, SeenBoxes, park_spots, photo_obstacles, release_height_m

#: Phases of a pick-and-place after the grasp: blocked there, the cube is parked on the table.
PLACE_PHASES = ("transfer", "lower", "place", "retreat")
#: A grasp closed narrower than the expected width less this closed on nothing [m].
EMPTY_GRASP_MARGIN_M = 0.006
#: The arm stands more than this [rad, any joint] from where its last move should have ended:
#: stopped short by a contact (robot_node then validates a move from where the arm is measured).
STOPPED_SHORT_RAD = 0.01
#: A gripper command is left out of a join when joint_states' opening is this close to it [m].
GRIPPER_AT_TARGET_M = 0.001
#: Node-clock seconds without a gripper opening on joint_states before the run stops.
GRIPPER_TIMEOUT_S = 10.0
#: Wall seconds after the pick list to wait for the markers it was planned from.
#: (1 s was too short on a loaded machine: the tower_in_front system test once planned without them,
#: avoiding only the working layer, and went over the tower instead of parking.)
MARKERS_GRACE_S = 5.0
#: After a robot fault the TCP rises this far above the highest cube seen before homing [m].
RISE_CLEARANCE_M = 0.08
#: A step longer than this [s, wall] (motion planning) or a gap between ticks as long: the
#: machine was busy, robot/status messages wait in the queue; silence is counted from then.
BUSY_STEP_S = 0.5
#: Steps taken on one event at most (a chain of transitions that need no input).
MAX_CHAIN = 50
#: A photo taken where the arm stood: the joints measured then may differ from the planned ones
#: by this much [rad] at most (more: what it hides was judged elsewhere; taken again at the photo pose).
PHOTO_JOINTS_TOLERANCE_RAD = 0.01
#: A frame is asked for during the photo turn only when the arm hides nothing from at least this
#: long [s] before the turn's end, and once the joint states are this far [s] past that moment
#: (the camera renders the world state it has: published with the joints, it may come later).
MID_TURN_MIN_S = 0.06
MID_TURN_LEAD_S = 0.04
#: The stamp in camera_node's answer to camera/trigger ("published frame 3 stamped 12.500000000").
FRAME_STAMP = re.compile(r"stamped (\d+)\.(\d{9})\b")


class JobEnd(enum.Enum):
    """What a finished sequence of segments means."""

    HOMED = "homed"
    AT_PHOTO_POSE = "at photo pose"
    PLACED = "placed"
    PARKED = "parked"
    PUSHED = "pushed"
    ABANDONED = "abandoned"


@dataclass
class _Job:
    segments: list
    end: JobEnd
    cube: CubeRecord | None = None
    spot_m: tuple[float, float, float] | None = None     # where a parked cube is set down
    detail: str = ""                                     # why (a parked cube: why not into its box)
    segment: object = None                               # the running one
    started: tuple[float, float] = (0.0, 0.0)            # (node, wall) s when it started
    watch: TrajectoryWatch | None = None
    gripper_cmd_s: float = 0.0
    gripper_ack_s: float | None = None                   # robot time its status first showed the command taken
    gripper_refused: int = 0                             # robot_node's refusals before the command
    gripper_cmds: int = 0                                # gripper commands sent in this job
    pushed: object = None                                # a push job: its motion.push.PushPlan
    done_stamp_s: float | None = None                    # robot time the running move was first seen done
    running_since_s: float | None = None                 # robot time its status first showed the move running


@dataclass
class _PhotoWait:
    requested_after_s: float          # robot time the arm stopped: a fresh frame is not older
    pick_lists_before: int
    frame: FrameRequest
    pick_list_at_s: float | None = None
    frames_ns: set = field(default_factory=set)    # stamps of the frames the camera said it published


@dataclass(frozen=True)
class MachineConfig:
    photo_timeout_s: float = 30.0      # wall
    move_timeout_s: float = 60.0       # node clock, beyond a move's planned duration
    max_photos: int = 200
    trajectory_prefix: str = "coord"
    robot_silence_s: float = 2.0       # wall seconds without robot/status: robot_node is gone (0: never)
    recover_timeout_s: float = 0.0     # wall seconds to wait in ERROR for the robot to come back
                                       # (reset after an e-stop, restarted); 0: the run ends at once
    max_photo_retakes: int = 3         # a refused or empty photo is taken again this many times
    join_moves: bool = True            # consecutive moves of a job go as one trajectory (_joined)
    plan_ahead: bool = True            # the next pick of the order is planned (a thread) while one runs
    release_dwell_s: float = 0.1       # node clock: the retreat waits this long for the opening fingers
                                       # to leave the cube put down, instead of the gripper's settling (0: wait)
    photo_where_clear: bool = True     # after a place: the photo where the arm hides nothing needed
    blend_carry: bool = True           # lift, transfer and lower as one move through rounded corners


@dataclass(frozen=True)
class _Ahead:
    """A pick planned ahead: valid for ``pick`` only with the same request, start and obstacles."""
    pick: PickView
    request: PickRequest
    q_start: np.ndarray
    obstacles: object
    future: Future


@dataclass
class _Inputs:
    status: StatusView | None = None
    q_rad: np.ndarray | None = None
    gripper: list = field(default_factory=list)        # (stamp s, opening m), the last 200
    pick_list: PickListEvent | None = None
    pick_lists: int = 0
    markers: dict = field(default_factory=dict)        # stamp ns -> MarkersEvent, the last 8
    camera_ready: bool = False
    status_wall_s: float | None = None                 # wall time the last robot/status came
    tick_gap_s: float = 0.0                            # wall seconds between the last two ticks
    busy_until_s: float = -math.inf                    # wall time the last long step ended
    joints_wall_s: float | None = None                 # wall time the last joint_states came
    joints_stamp_s: float = -math.inf                  # robot time of the last joint_states
    last_tick_wall_s: float | None = None

    def joints_since_status(self) -> bool:
        """The last joint_states are stamped no earlier than the last robot/status: with a status
        that says the arm rests, they put the arm where it rests (ones from before may be mid-motion)."""
        return self.status is not None and self.joints_stamp_s >= self.status.stamp_s


def _throttled(last: dict, key: str, now_s: float, every_s: float = 5.0) -> bool:
    if now_s - last.get(key, -math.inf) < every_s:
        return True
    last[key] = now_s
    return False


class CellMachine:
    """The run. ``motion``: a cube_sorter_robot.motion.MotionPlanner; ``home_q_rad``: the soft
    home; ``geometry``: the cell's sizes (the boxes are only ever seen: ``boxes``, from the photos'
    box markers); ``clock``: () -> (node s, wall s)."""

    def __init__(self, motion, home_q_rad, geometry: CellGeometry, config: MachineConfig,
                 recorder: RunRecorder, clock: Callable[[], tuple[float, float]] | None = None, camera=None):
        self.motion = motion
        self.home_q_rad = np.asarray(home_q_rad, dtype=float)
        self.geometry = geometry
        self.boxes = SeenBoxes()                  # obstacles and park spots avoid them as last seen
        self.config = config
        self.recorder = recorder
        self.clock = clock or (lambda: (time.monotonic(), time.monotonic()))
        self.ledger = CubeLedger()
        self.inputs = _Inputs()
        self.state: State | None = None
        self.queue: list[PickView] = []
        self.current: CubeRecord | None = None
        self.job: _Job | None = None
        self.photo: _PhotoWait | None = None
        self.photo_count = 0
        self.first_photo_done = False
        self.q_ref: np.ndarray | None = None      # where the last move ended (the robot holds it)
        self.last_finish_stamp_s = 0.0            # robot time when the arm last stopped
        self.exit_code: int | None = None
        self.recovering_since_s: float | None = None  # wall time of a robot fault we wait out
        self.photo_retakes = 0
        self.camera_stamps = False                   # camera/trigger answers name the frame's stamp
        self.resuming = False                        # INIT after a robot fault: open, rise, home
        self._traj_count = 0
        self._photo_t0 = (0.0, 0.0)
        self._cube_t0 = (0.0, 0.0)
        self._placed_since_photo = False          # a cube was placed or parked since the last photo
        self._placed_from: list = []              # where the cubes placed since the last photo were picked
        self._grasp_first_xy = None               # after a push: where the cube stands that a grasp fits now
        self._throttle: dict = {}
        self._out: list = []
        self._ahead: _Ahead | None = None         # the next pick's plan, made while this one runs
        self._pool = ThreadPoolExecutor(1, "plan-ahead") if config.plan_ahead else None
        self.camera = camera                      # occlusion.CameraModel: photos where the arm hides nothing
        self._seen: list | None = None            # the cubes of the last photo (workspace.SeenCube)
        self._put: list[Put] = []                 # the cubes placed or parked since
        self._last_end: JobEnd | None = None      # how the last sequence of segments ended
        self._photo_choice = None                 # photo_spot.PhotoChoice of the photo under way (None: photo pose)
        self._photo_pose_next = False             # the next photo at the photo pose (joints not as planned)

    @classmethod
    def of_cell(cls, cell, config: MachineConfig, recorder: RunRecorder, speed_scale: float,
                clock: Callable[[], tuple[float, float]] | None = None) -> "CellMachine":
        """The machine of a cell (cube_sorter_robot.cell.Cell): the A465's kinematics and motion planner at
        ``speed_scale``, the cell's sizes, and with ``photo_where_clear`` its camera model (camera_info and
        hand-eye files; CameraInfoError, HandEyeError name a bad one)."""
        from cube_sorter_robot.kinematics import CrsKinematics
        from cube_sorter_robot.motion import MotionConfig, MotionPlanner

        from .occlusion import CameraModel

        kin = CrsKinematics()
        camera = CameraModel.of_files(cell.camera_info_file, cell.hand_eye_file) if config.photo_where_clear else None
        return cls(MotionPlanner(kin, MotionConfig(speed_scale=speed_scale, blend_carry=config.blend_carry)),
                   kin.q_default_seed,
                   CellGeometry.of_cell(cell), config, recorder, clock, camera)

    # -- the interface ------------------------------------------------------------------------
    def start(self) -> list:
        """The first commands: clear what an earlier coordinator published, enter INIT."""
        self._out = [PublishBlocked(())]
        self._go(Trigger.START, "starting")
        return self._take()

    def step(self, event) -> list:
        """Take one event; the commands it leads to, in order."""
        self._take_input(event)
        started_s = self.clock()[1]
        try:
            if isinstance(event, Tick) and self.state in _RUNNING and not self._robot_alive():
                silent = self.clock()[1] - self.inputs.status_wall_s
                self._fail(f"no robot/status for {silent:.1f} s (wall): robot_node died or hangs", robot_fault=True)
            for _ in range(MAX_CHAIN):
                if not self._advance():
                    break
        except Exception as exc:  # a bug must not end the run silently: report it and stop
            self._log("error", f"coordinator failure: {exc!r}")
            self._fail(f"internal error: {exc!r}")
        ended_s = self.clock()[1]
        if ended_s - started_s > BUSY_STEP_S:
            # a long step (motion planning): the statuses that came meanwhile wait in the queue
            self.inputs.busy_until_s = ended_s
        return self._take()

    @property
    def finished(self) -> bool:
        return self.exit_code is not None

    def interrupt(self, why: str) -> None:
        """The node is stopped before the run ended (SIGINT, SIGTERM): the recorder is closed
        as ``INTERRUPTED`` with what was done so far, so that the report says how it ended."""
        if self.finished:
            return
        self.exit_code = 2
        sim_s, wall_s = self.clock()
        self.recorder.transition("INTERRUPTED", sim_s, wall_s, why)
        self._close_recorder("INTERRUPTED")
        self.close()

    def _close_recorder(self, final_state: str) -> None:
        sim_s, wall_s = self.clock()
        self.recorder.cubes = self.ledger.cubes
        self.recorder.finished(final_state, sim_s, wall_s)

    # -- plumbing -------------------------------------------------------------------------------
    def _take(self) -> list:
        out, self._out = self._out, []
        return out

    def _emit(self, command) -> None:
        self._out.append(command)

    def _log(self, level: str, text: str, throttle_key: str | None = None) -> None:
        if throttle_key is not None and _throttled(self._throttle, throttle_key, self.clock()[1]):
            return
        self._emit(Log(level, text))

    def _go(self, trigger: Trigger, why: str) -> None:
        nxt = TRANSITIONS.get((self.state, trigger))
        if nxt is None:
            raise RuntimeError(f"no transition from {self.state} on {trigger.value}")
        prev = self.state
        self.state = nxt
        sim_s, wall_s = self.clock()
        self._log("info", f"[{nxt.value}] {why}")
        self.recorder.transition(nxt.value, sim_s, wall_s, why)
        self._publish_state(prev.value if prev else "", why)

    def _publish_state(self, previous: str, why: str) -> None:
        self._emit(PublishState(self.state.value, previous, why, self.ledger.count(Outcome.SORTED),
                                self.ledger.count(Outcome.SKIPPED, Outcome.FAILED), len(self.ledger.cubes),
                                self.current.marker_id if self.current is not None else -1))

    def _fail(self, why: str, robot_fault: bool = False) -> None:
        """The run cannot go on: ERROR. A fault of the robot (error, e-stop, robot_node gone) is
        waited out for ``recover_timeout_s`` (no command is sent meanwhile); anything else, or
        no recovery time, ends the run."""
        if self.state not in _RUNNING:
            return
        self._go(Trigger.FAULT, why)
        if robot_fault and self.config.recover_timeout_s > 0:
            self.recovering_since_s = self.clock()[1]
            self.job = self.photo = self.current = self.q_ref = None
            self.queue = []
            self._drop_ahead()
            self._log("warning", f"waiting up to {self.config.recover_timeout_s:g} s for the robot to come back "
                                 f"(reset it: ros2 service call /robot/reset std_srvs/srv/Trigger)")
            return
        self._finish()

    def _robot_alive(self) -> bool:
        """robot/status keeps coming (judged only when this machine itself was not starved)."""
        inp, limit = self.inputs, self.config.robot_silence_s
        if limit <= 0 or inp.status_wall_s is None or inp.tick_gap_s > BUSY_STEP_S:
            return True
        return self.clock()[1] - max(inp.status_wall_s, inp.busy_until_s) <= limit

    def _advance_error(self) -> bool:
        """In ERROR after a robot fault: back to INIT (home, then a fresh photo) once the robot
        answers again, idle and without a fault; the end of the run after recover_timeout_s."""
        if self.recovering_since_s is None:
            return False
        st, inp = self.inputs.status, self.inputs
        # the status and the joints from after the fault, the joints measured once the arm was idle
        # (a robot taken for gone while it moved ends its motion first: joints measured before the
        # end would start the way home where the arm no longer is)
        if st is not None and not st.faulted and not st.moving and self._robot_alive() and \
                inp.status_wall_s > self.recovering_since_s and \
                (inp.joints_wall_s or -math.inf) > self.recovering_since_s and inp.joints_since_status():
            self.recovering_since_s = None
            self.resuming = True
            self._go(Trigger.ROBOT_BACK, "the robot is back: soft home, then a fresh photo")
            return True
        if self.clock()[1] - self.recovering_since_s > self.config.recover_timeout_s:
            self.recovering_since_s = None
            self._log("error", f"the robot did not come back within recover_timeout_s "
                               f"({self.config.recover_timeout_s:g} s)")
            self._finish()
            return True
        return False

    def _finish(self) -> None:
        self.exit_code = 0 if self.state is State.DONE else 2
        self._close_recorder(self.state.value)
        summary = self.recorder.summary_line()
        self._publish_state(self.state.value, summary)
        self._emit(Finish(self.exit_code, summary))
        self.close()

    def _take_input(self, event) -> None:
        inp = self.inputs
        if isinstance(event, RobotStatusEvent):
            inp.status = event.status
            inp.status_wall_s = self.clock()[1]
        elif isinstance(event, JointsEvent):
            if event.q_rad is not None:
                inp.q_rad = np.asarray(event.q_rad, dtype=float)
                inp.joints_wall_s = self.clock()[1]
                inp.joints_stamp_s = event.stamp_s
            if event.gripper_m is not None:
                inp.gripper.append((event.stamp_s, float(event.gripper_m)))
                del inp.gripper[:-200]
        elif isinstance(event, PickListEvent):
            inp.pick_list = event
            inp.pick_lists += 1
        elif isinstance(event, MarkersEvent):
            inp.markers[event.stamp_ns] = event
            while len(inp.markers) > 8:
                inp.markers.pop(next(iter(inp.markers)))
        elif isinstance(event, TriggerAnswer):
            if self.photo is not None:
                self.photo.frame.answered(event.ok, event.message)
                m = FRAME_STAMP.search(event.message) if event.ok else None
                if m:
                    self.camera_stamps = True
                    stamp_ns = int(m.group(1)) * 1_000_000_000 + int(m.group(2))
                    self.photo.frames_ns.add(stamp_ns)
                    if stamp_ns * 1e-9 < self.photo.requested_after_s - 1e-9:
                        # rendered from a state before the one asked for (a frame asked for while the
                        # arm turns, its world state behind the joints): another one soon
                        self.photo.frame.answered(False, "the frame is older than asked for")
                if not event.ok:
                    self._log("warning", f"camera trigger failed ({event.message or 'no response'}): trying again",
                              throttle_key="trigger failed")
        elif isinstance(event, Tick):
            inp.camera_ready = event.camera_ready
            wall = self.clock()[1]
            inp.tick_gap_s = 0.0 if inp.last_tick_wall_s is None else wall - inp.last_tick_wall_s
            inp.last_tick_wall_s = wall

    def q_start(self) -> np.ndarray:
        """Where the next move starts: the end of the last move (the robot holds it there), or
        the measured joints before the first move (joint_states may lag a fast simulation)."""
        return self.q_ref.copy() if self.q_ref is not None else self.inputs.q_rad.copy()

    # -- one step -----------------------------------------------------------------------------
    def _advance(self) -> bool:
        """Do the next thing there is to do; False when the machine waits for input."""
        if self.state is State.ERROR and not self.finished:
            return self._advance_error()
        if self.state not in _RUNNING:
            return False
        st = self.inputs.status
        if st is not None and st.faulted:
            self._fail(f"robot {st.state_name}: {st.last_error}", robot_fault=True)
            return True
        if self.job is not None:
            return self._advance_job()
        if self.photo is not None:
            return self._advance_photo()
        return {State.INIT: self._do_init, State.PHOTO: self._do_photo, State.ORDER: self._do_order}.get(
            self.state, lambda: False)()

    # INIT -------------------------------------------------------------------------------------
    def _do_init(self) -> bool:
        inp = self.inputs
        if inp.status is None or inp.q_rad is None:
            self._log("info", "waiting for robot_node (robot/status, joint_states)", throttle_key="wait robot")
            return False
        if self.clock()[0] <= 0.0:
            # use_sim_time before the first /clock: time 0, and a move's deadline counted from it had
            # passed at once (the sim 97 s on after a calibration: "coord-1-home did not finish in time")
            self._log("info", "waiting for /clock (use_sim_time: the node clock has not started)",
                      throttle_key="wait clock")
            return False
        if inp.status.moving:
            # a restarted coordinator: the arm may still run the last trajectory it was sent
            self._log("info", "waiting for the arm to finish its motion", throttle_key="wait arm")
            return False
        if not inp.joints_since_status():
            # the first move starts where joint_states say the arm is: from one older than the status
            # that says it rests, a restarted coordinator planned home from the middle of the descent
            # it had sent (faults.sh kill_coordinator_node: "coord-1-home refused: segment from the
            # arm's position to point 0: joint_2 would accelerate at 26.71 rad/s^2")
            self._log("info", "waiting for joint_states from after the arm came to rest", throttle_key="wait joints")
            return False
        if not self.resuming:
            self._emit(SendGripper(self.motion.config.open_width_m))
            self._run([self.motion.plan_joint_move(self.q_start(), self.home_q_rad, "home")], JobEnd.HOMED)
            return True
        # after a robot fault the arm stands where it stopped: the fingers open there (a cube
        # they held drops where it was), then straight up clear of the cubes seen, then home
        q = self.q_start()
        rise = self.motion.plan_rise(q, self._clear_z_m())
        segments = [Segment("gripper", "open", opening_m=self.motion.config.open_width_m, duration_s=0.3, q_end=q),
                    rise]
        try:
            segments.append(self.motion.plan_joint_move(rise.q_end, self.home_q_rad, "home"))
        except Unreachable as exc:
            self._fail(f"no way home after the robot fault: {exc}")
            return True
        self.resuming = False
        self._run(segments, JobEnd.HOMED)
        return True

    def _clear_z_m(self) -> float:
        """A TCP height above every cube of the last photo, with room for the fingers."""
        obstacles = self.motion.obstacles
        tops = obstacles.cube_centers_m[:, 2] if obstacles is not None and len(obstacles.cube_centers_m) else [0.0]
        return float(max(tops)) + 0.5 * self.geometry.cube_size_m + RISE_CLEARANCE_M

    # PHOTO ------------------------------------------------------------------------------------
    def _do_photo(self) -> bool:
        if self.photo_count >= self.config.max_photos:
            self._go(Trigger.PHOTO_LIMIT, f"stopped after {self.photo_count} photos (max_photos)")
            self._finish()
            return True
        self.photo_count += 1
        self._photo_t0 = self.clock()
        self._photo_choice = choice = self._photo_where_clear()
        if choice is not None and choice.segment is None:
            self._start_photo()
            return True
        try:
            segments = [choice.segment] if choice is not None else self._photo_moves()
        except Unreachable as exc:
            self._fail(f"no way to the photo pose from where the arm stands: {exc}")
            return True
        self._run(segments, JobEnd.AT_PHOTO_POSE)
        return True

    def _photo_moves(self) -> list:
        """The move to the photo pose; where its sweep would hit a cube (a retreat ended low beside
        a tower: n30_ids6_l10 with collision_aware_transfer), first straight up clear of every
        cube of the last photo (or as high as the arm reaches there), else by way of the soft
        home, then the photo move from there. Unreachable when none of these is clear."""
        q = self.q_start()
        try:
            return [self.motion.plan_photo(q)]
        except Unreachable as exc:
            first = exc
        z_here = float(self.motion.kinematics.fk_tcp(q)[2, 3])
        # as high as the arm reaches there, up to clear of every cube; then by way of the soft home
        for z in np.arange(self._clear_z_m(), z_here + 0.02, -0.04):
            try:
                rise = self.motion.plan_rise(q, float(z))
                moves = [rise, self.motion.plan_photo(rise.q_end)]
            except Unreachable:
                continue
            self._log("info", f"the photo move from where the arm stands collides ({first}): up {z - z_here:.2f} m first")
            return moves
        home = self.motion.plan_joint_move(q, self.home_q_rad, "home")
        self._log("info", f"the photo move from where the arm stands collides ({first}): by way of the soft home")
        return [home, self.motion.plan_photo(home.q_end)]

    def _photo_where_clear(self):
        """After a place or park (the arm at rest over a box or the table): where the arm stands, or
        a short turn of joint 1, when from there it hides nothing the next plan needs; None: the
        photo pose (the first photo, a retake, after a push or a failed grasp, nothing clear, and
        a photo that may end the run: no cube known to be left, none come to light under one
        picked; it sees the whole table, a cube gone astray too, and makes a clear after.png)."""
        pending = {c.marker_id for c in self.ledger.left()}
        may_end = not pending and all(p.picked_from_m[2] < self.geometry.cube_size_m for p in self._put)
        if not (self.config.photo_where_clear and self.camera is not None and self._seen is not None
                and self._last_end in (JobEnd.PLACED, JobEnd.PARKED) and not self.photo_retakes
                and not self._photo_pose_next and not may_end):
            self._photo_pose_next = False
            return None
        items = watched(self.geometry, self._seen, list(self.boxes.places()), dict(self.recorder.assignment),
                        pending, self._put)
        choice = choose(self.motion, self.motion.kinematics, self.camera, self.q_start(), items)
        if choice is None:
            self._log("info", f"photo at the photo pose: the arm hides some of the {len(items)} cubes and columns "
                              "watched where it stands, and every turn of joint 1 tried hides some or collides")
        elif choice.hidden_here:
            self._log("info", f"photo with {choice.where}: where the arm stood, its {choice.hidden_here[0].part} "
                              f"hid the {choice.hidden_here[0].what}")
        return choice

    def _start_photo(self, after_s: float | None = None) -> None:
        """Trigger a frame stamped after the move (or after robot time ``after_s``); wait for the
        pick list planned from it."""
        self.photo = _PhotoWait(self.last_finish_stamp_s if after_s is None else after_s, self.inputs.pick_lists,
                                FrameRequest(self.clock()[1], self.config.photo_timeout_s))

    def _advance_photo(self) -> bool:
        wait, inp = self.photo, self.inputs
        now = self.clock()[1]
        if not inp.camera_ready and not wait.frame.calls:
            # the arm went home and to the photo while camera_node was still starting; its timeout
            # counts from when camera/trigger is there
            self._log("info", "waiting for camera_node (camera/trigger)", throttle_key="wait camera")
            wait.frame = FrameRequest(now, self.config.photo_timeout_s)
            return False
        if wait.frame.expired(now):
            self.photo = None
            self._fail(wait.frame.failure("pick list") + ("" if wait.frame.error else
                                                           ": is marker_detector_node running?"))
            return True
        pl = inp.pick_list
        # the pick list of a frame asked for: once the camera names its frames' stamps, of one of those
        # (a pick list of any other markers on vision/markers, say a malformed one refused, is not this photo's)
        if wait.frame.ok and inp.pick_lists > wait.pick_lists_before and \
                pl.stamp_ns * 1e-9 >= wait.requested_after_s - 1e-9 and \
                (not self.camera_stamps or pl.stamp_ns in wait.frames_ns):
            # the markers it was planned from (the motions' obstacles) come with it; the joints are
            # judged from joint_states taken after the move ended (a frame asked for during the turn:
            # its pick list may be there before them)
            if inp.joints_stamp_s < self.last_finish_stamp_s - 1e-9:
                return False
            if wait.pick_list_at_s is None:
                wait.pick_list_at_s = now
            if pl.stamp_ns in inp.markers or now - wait.pick_list_at_s > MARKERS_GRACE_S:
                self.photo = None
                self._photo_taken(pl, wait)
                return True
            return False
        if wait.frame.should_call(now):
            if wait.frame.calls and not wait.frame.error:
                self._log("warning", "no pick list for the frame yet: requesting another frame")
            wait.frame.sent(now)
            self._emit(TriggerPhoto())
        return False

    def _photo_taken(self, pl: PickListEvent, wait: _PhotoWait) -> None:
        sim0, wall0 = self._photo_t0
        sim_s, wall_s = self.clock()
        self.recorder.add_phase("perceive", sim_s - sim0, wall_s - wall0)
        choice, self._photo_choice = self._photo_choice, None
        if choice is not None and np.max(np.abs(self.inputs.q_rad - choice.q_rad)) > PHOTO_JOINTS_TOLERANCE_RAD:
            self._photo_pose_next = True
            self._go(Trigger.PHOTO_RETAKE, "the joints at the photo are not where the occlusion check put them "
                                           f"({np.round(self.inputs.q_rad, 3).tolist()}): again at the photo pose")
            return
        empty = not (pl.picks or pl.unsolvable or pl.sorted_count or self.ledger.cubes)
        if pl.refused or empty:
            what = f"the planner refused the photo: {pl.message}" if pl.refused else "the photo shows no cube"
            if self.photo_retakes < self.config.max_photo_retakes:
                self.photo_retakes += 1
                self._go(Trigger.PHOTO_RETAKE, f"{what}: taking it again ({self.photo_retakes}/"
                                               f"{self.config.max_photo_retakes})")
                return
            if pl.refused:
                self._fail(f"{what} ({self.photo_retakes} times retaken)")
                return
        if pl.stamp_ns not in self.inputs.markers and self.photo_retakes < self.config.max_photo_retakes:
            # (seen with the first photo on a loaded machine: the markers went out before the coordinator's
            # subscription matched) without them the motions would avoid neither the boxes nor most cubes
            self.photo_retakes += 1
            self._go(Trigger.PHOTO_RETAKE, f"no vision/markers message with the pick list's stamp in "
                                           f"{MARKERS_GRACE_S:g} s: taking the photo again ({self.photo_retakes}/"
                                           f"{self.config.max_photo_retakes})")
            return
        self.photo_retakes = 0
        self._placed_since_photo = False
        where = choice.where if choice is not None else "photo pose"
        if choice is not None and pl.stamp_ns * 1e-9 < self.last_finish_stamp_s - 1e-9:
            where += ", while turning"            # the frame from before the turn ended
        self.recorder.photo(pl.stamp_ns, where, sim_s)
        markers = self.inputs.markers.get(pl.stamp_ns)
        self._seen, self._put = (list(markers.cubes) if markers is not None else None), []
        self._placed_from = []
        real = [u for u in pl.unsolvable if not u.is_virtual]
        self.ledger.seen([(p.marker_id, p.center_m) for p in pl.picks] + [(u.marker_id, u.center_m) for u in real])
        self.recorder.sorted_seen = pl.sorted_count
        self.motion.obstacles = self._obstacles(pl)
        if not self.first_photo_done:
            self.first_photo_done = True
            self._emit(SaveImage("before", wait.requested_after_s))
            self._go(Trigger.FIRST_PHOTO, "boxes: " + ", ".join(f"id {c} -> box {b}" for c, b in pl.assignment))
        layer = (f"working layer {pl.working_layer}, {len(pl.picks)} picks, {len(pl.unsolvable)} unsolvable, "
                 f"{pl.sorted_count} sorted")
        self._go(Trigger.BOXES_FIXED if self.state is State.BOXES else Trigger.PICK_LIST, layer)
        self.recorder.assignment = {int(c): int(b) for c, b in pl.assignment}
        picks = [p for p in pl.picks if not self.ledger.excluded(p.marker_id, p.center_m)]
        if self._grasp_first_xy is not None:      # the cube the push made room for goes first
            gx, gy = self._grasp_first_xy
            picks.sort(key=lambda p: math.hypot(p.center_m[0] - gx, p.center_m[1] - gy) > 0.02)
            self._grasp_first_xy = None
        if picks:
            self.queue = picks
            self._go(Trigger.ORDERED, "order: " + ", ".join(str(p.marker_id) for p in picks))
            return
        left = self.ledger.left()
        if not left and not pl.picks and not pl.unsolvable:
            why = "every cube is sorted"
        else:
            why = (f"nothing left to pick: {len(pl.picks)} picks skipped before, {len(pl.unsolvable)} "
                   f"unsolvable, {len(left)} cubes never pickable")
        self.ledger.give_up_pending([(u.marker_id, u.center_m, u.reason) for u in real])
        self._go(Trigger.NOTHING_LEFT, why)
        self._finish()

    def _obstacles(self, pl: PickListEvent):
        markers = self.inputs.markers.get(pl.stamp_ns)
        if markers is None:
            self._log("warning", "no vision/markers message with the pick list's stamp: the motions avoid only "
                                 "the cubes of the working layer and the boxes as last seen",
                      throttle_key="no markers")
        else:
            new = [b for b in markers.boxes if b.marker_id not in self.boxes.by_id]
            missed = self.boxes.update(markers.boxes)
            if new:
                self._log("info", "boxes seen: " + ", ".join(f"id {b.marker_id} at ({b.x_m:.3f}, {b.y_m:.3f}), yaw "
                                                            f"{math.degrees(b.yaw_rad):.1f} deg" for b in new))
            if missed:
                self._log("warning", f"box id(s) {missed} not in this photo: kept where they were last seen",
                          throttle_key="box missed")
        if not self.boxes.by_id and pl.picks:
            self._log("warning", "no box seen yet: the motions avoid no box", throttle_key="no box")
        fallback = [(p.center_m, p.yaw_rad) for p in pl.picks] + [(u.center_m, u.yaw_rad) for u in pl.unsolvable]
        return photo_obstacles(self.geometry, self.boxes.places(),
                               list(markers.cubes) if markers is not None else None, fallback)

    # ORDER / SORT_CUBE --------------------------------------------------------------------------
    def _do_order(self) -> bool:
        if not self.queue:
            self._go(Trigger.ORDER_DONE, "the order is done: a fresh photo")
            return True
        pick = self.queue.pop(0)
        rec = self.ledger.get(pick.marker_id, pick.center_m)
        if rec.attempts >= MAX_ATTEMPTS:
            rec.mark(Outcome.FAILED, Reason.STILL_IN_PLACE, f"after {rec.attempts} attempts ({rec.reason_text})")
            self._publish_planned_around()
            self._log("warning", f"cube id {rec.marker_id} skipped: {rec.reason_text}")
            return True
        self.current = rec
        rec.attempts += 1
        rec.box = pick.box_id
        x, y, _ = pick.center_m
        self._go(Trigger.CUBE_CHOSEN, f"cube id {rec.marker_id} at ({x:.3f}, {y:.3f}) -> box {pick.box_id} "
                                      f"(attempt {rec.attempts})")
        self._sort_cube(pick, rec)
        return True

    def _request(self, pick: PickView) -> PickRequest:
        g = self.geometry
        release_z = release_height_m(pick.place_center_m[2], g.cube_size_m, g.box_wall_height_m,
                                     g.box_wall_thickness_m)
        # the planner's carry height clears what stands on the table; the cube is released above
        # the box walls (a second-level slot: higher still), so it is carried at least that high
        transfer_z = max(pick.transfer_z_m, release_z, pick.center_m[2])
        return PickRequest(cube_center_m=pick.center_m, finger_yaw_rad=pick.finger_yaw_rad,
                           place_center_m=(pick.place_center_m[0], pick.place_center_m[1], release_z),
                           place_finger_yaw_rad=pick.place_finger_yaw_rad,
                           transfer_center_z_m=transfer_z, cube_size_m=g.cube_size_m)

    def _sort_cube(self, pick: PickView, rec: CubeRecord) -> None:
        wall0 = self.clock()[1]
        req = self._request(pick)
        try:
            (segments, rec.grasp), ahead = self._planned(pick, req)
        except (Unreachable, ValueError) as exc:
            self._no_motion(pick, req, rec, exc, wall0)
            return
        plan_s = self.clock()[1] - wall0
        self.recorder.add_phase("plan", 0.0, plan_s)
        self._log("info", f"cube id {rec.marker_id}: motion {'planned ahead, waited' if ahead else 'planned in'} "
                          f"{plan_s:.2f} s ({len(segments)} segments, {sum(s.duration_s for s in segments):.1f} s "
                          "of motion)")
        self._cube_t0 = self.clock()
        self._run(segments, JobEnd.PLACED, cube=rec, spot_m=pick.place_center_m)
        self._plan_next(segments[-1].q_end)

    def _plan_next(self, q_after) -> None:
        """Plan the order's next pick in the planning thread while this one runs, from where it
        ends, among the same obstacles: what ``_sort_cube`` would plan then, made now."""
        self._drop_ahead()
        if self._pool is None or not self.queue:
            return
        pick, obstacles, q = self.queue[0], self.motion.obstacles, np.array(q_after, dtype=float)
        req = self._request(pick)
        self._ahead = _Ahead(pick, req, q, obstacles,
                             self._pool.submit(plan_any_grasp, self.motion, req, q.copy(), obstacles))

    def _planned(self, pick: PickView, req: PickRequest):
        """(segments, how), and whether they were planned ahead: the plan made while the last pick
        ran when nothing it depends on changed since (the pick, its request, the start, the
        obstacles of the same photo), else planned now."""
        ahead, self._ahead = self._ahead, None
        if (ahead is not None and ahead.pick is pick and ahead.request == req and ahead.obstacles is self.motion.obstacles
                and np.array_equal(ahead.q_start, self.q_start())):
            plan = ahead.future.result()         # (what the planning raised is raised here)
            return (plan.segments, plan.description), True
        if ahead is not None:
            ahead.future.cancel()
        return self._plan_either_axis(req), False

    def _drop_ahead(self) -> None:
        if self._ahead is not None:
            self._ahead.future.cancel()
            self._ahead = None

    def close(self) -> None:
        """Stop the planning thread (a plan under way is dropped)."""
        self._drop_ahead()
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)

    def _plan_either_axis(self, req: PickRequest) -> tuple[list[Segment], str]:
        """The pick and place with the first grasp that fits by the full collision model (either
        axis of the cube's faces, either finger direction, narrower openings, tilts:
        ``motion.grasps``); the failure of the most promising when none fits. Also says how."""
        plan = plan_any_grasp(self.motion, req, self.q_start())
        return plan.segments, plan.description

    def _no_motion(self, pick: PickView, req: PickRequest, rec: CubeRecord, exc: Exception, wall0: float) -> None:
        blocked = isinstance(exc, Unreachable) and exc.blocked_by_cube
        if blocked and rec.blocks < MAX_BLOCKS:
            # other cubes are in the way: plan around it now, try again once they have moved
            rec.blocks += 1
            rec.attempts -= 1
            # parked, a cube off a pile frees what is under it; one on the table would only stand
            # elsewhere, its box as blocked (a parked cube parked again: 5 s lost, n30_ids6_l10)
            on_table = pick.center_m[2] < self.geometry.cube_size_m
            if exc.phase in PLACE_PHASES and not on_table and self._park(pick, req, rec, exc, wall0):
                return
            if should_push(exc, rec) and self._push(pick, rec, exc, wall0):
                return
            if should_push(exc, rec) and self._placed_since_photo:
                # the photo's cubes are stale (one has gone since): push it after the next photo
                rec.mark(Outcome.PENDING, Reason.BLOCKED, f"to push after the next photo: {exc}")
                self.current = None
                self._go(Trigger.CUBE_BLOCKED, f"cube id {rec.marker_id}: no push with the cubes of the last "
                                               "photo; tried again after the next one")
                return
            self.ledger.block(rec, pick.center_m, str(exc))
            self._publish_planned_around()
            self._log("warning", f"cube id {rec.marker_id} blocked for now ({rec.blocks}/{MAX_BLOCKS}): {exc}")
            self.recorder.add_phase("plan", 0.0, self.clock()[1] - wall0)
            self.current = None
            self._go(Trigger.CUBE_BLOCKED, f"cube id {rec.marker_id} blocked by other cubes")
            return
        if isinstance(exc, Unreachable):
            reason = Reason.OUT_OF_REACH if exc.out_of_reach else Reason.NO_MOTION
            why = reason.value if reason is Reason.OUT_OF_REACH else f"no motion ({exc.phase or 'plan'})"
        else:
            reason, why = Reason.IMPOSSIBLE_REQUEST, Reason.IMPOSSIBLE_REQUEST.value
        rec.mark(Outcome.SKIPPED, reason, str(exc))
        self._publish_planned_around()
        self._log("warning", f"cube id {rec.marker_id} skipped: {exc}")
        self.recorder.add_phase("plan", 0.0, self.clock()[1] - wall0)
        self.current = None
        self._go(Trigger.CUBE_SKIPPED, f"cube id {rec.marker_id} skipped ({why})")

    def _park(self, pick: PickView, req: PickRequest, rec: CubeRecord, exc: Exception, wall0: float) -> bool:
        """The cube can be taken but not put into its box (cubes in the way of the arm there):
        set it down on a free spot of the table instead, to be sorted from there later."""
        obstacles = self.motion.obstacles
        cube_xy = obstacles.cube_centers_m[:, :2] if obstacles is not None else np.zeros((0, 2))
        # and the cubes parked since the photo (a second cube parked on the first's spot, stress seed 1031)
        cube_xy = np.vstack([cube_xy.reshape(-1, 2)] + [np.array([p.center_m[:2]]) for p in self._put if p.box_id < 0])
        boxes = [(b.x_m, b.y_m) for b in self.boxes.places()]
        half = 0.5 * self.geometry.cube_size_m
        spots = [spot for wide in (False, True) for spot in park_spots(cube_xy, boxes, req.cube_center_m[:2], wide)[:PARK_TRIES]]
        for x, y in spots:
            try:
                segments, rec.grasp = self._plan_either_axis(replace(req, place_center_m=(x, y, half)))
            except (Unreachable, ValueError):
                continue
            self.recorder.add_phase("plan", 0.0, self.clock()[1] - wall0)
            self._log("warning", f"cube id {rec.marker_id} cannot go into box {pick.box_id} now ({exc}); "
                                 f"parking it on the table at ({x:.3f}, {y:.3f})")
            self._go(Trigger.CUBE_PARKING, f"cube id {rec.marker_id} parked at ({x:.3f}, {y:.3f}) for later")
            self._run(segments, JobEnd.PARKED, cube=rec, spot_m=(x, y, half), detail=str(exc))
            return True
        return False

    def _push(self, pick: PickView, rec: CubeRecord, exc: Exception, wall0: float) -> bool:
        """No finger fits beside the cube: the closed fingers push it where a grasp fits
        (motion.push); the next photo says where it went. Not tried again among the same cubes.
        The photo's cubes less those picked and placed since: where they are what leaves no room
        for a grasp (the neighbour a chain push moved out has gone), no push; the next photo shows
        the room."""
        obstacles = without_cubes(self.motion.obstacles, self._placed_from, SAME_CUBE_M)
        if self._placed_from and grasp_fits_where_it_stands(self.motion, pick.center_m, pick.yaw_rad, obstacles) \
                and not grasp_fits_where_it_stands(self.motion, pick.center_m, pick.yaw_rad, self.motion.obstacles):
            self._log("info", f"cube id {rec.marker_id}: a grasp fits once the cubes placed since the photo "
                              "are gone: no push")
            return False
        seen = np.round(obstacles.cube_centers_m, 3).tobytes()
        if rec.no_push_among == seen:
            return False
        try:
            plan = plan_push(self.motion, pick.center_m, pick.yaw_rad, self.q_start(), obstacles)
        except (Unreachable, ValueError) as why:
            rec.no_push_among = seen
            self._log("warning", f"cube id {rec.marker_id}: no push either: {why}")
            return False
        self.recorder.add_phase("plan", 0.0, self.clock()[1] - wall0)
        x, y, _ = plan.cube_to_m
        self._log("warning", f"cube id {rec.marker_id}: no grasp fits ({exc}); {plan.note}")
        self._go(Trigger.CUBE_PUSHING, f"cube id {rec.marker_id} pushed towards ({x:.3f}, {y:.3f})")
        self._run(plan.segments, JobEnd.PUSHED, cube=rec, spot_m=plan.cube_to_m, detail=plan.note)
        self.job.pushed = plan
        return True

    # segments ---------------------------------------------------------------------------------
    def _run(self, segments, end: JobEnd, cube: CubeRecord | None = None, spot_m=None, detail: str = "") -> None:
        self.job = _Job(list(segments), end, cube, spot_m, detail)
        self._next_segment()

    def _next_segment(self) -> None:
        job = self.job
        if not job.segments:
            self.job = None
            self._job_done(job)
            return
        seg = job.segments.pop(0)
        if seg.kind == "move" and seg.label == "retreat" and self._stopped_short():
            seg = self._retreat_from_where_it_is(seg)
        elif self._releases_into_retreat(job, seg):
            # the fingers open while the retreat waits release_dwell_s, then it rises (no wait for the gripper)
            self._emit(SendGripper(seg.opening_m))
            job.gripper_cmds += 1
            retreat = job.segments.pop(0)
            seg = (self._retreat_from_where_it_is(retreat) if self._stopped_short()
                   else with_dwell(retreat, self.q_start(), self.config.release_dwell_s))
        if seg.kind == "move" and self.config.join_moves:
            seg = self._joined(job, seg)
        job.segment, job.started, job.watch = seg, self.clock(), None
        if seg.kind == "gripper":
            self._emit(SendGripper(seg.opening_m))
            st = self.inputs.status
            job.gripper_cmd_s, job.gripper_ack_s = job.started[0], None
            job.gripper_refused, job.gripper_cmds = (st.trajectories_refused if st else 0), job.gripper_cmds + 1
        elif seg.points:
            self._traj_count += 1
            tid = trajectory_id(self.config.trajectory_prefix, self._traj_count, seg.label)
            st = self.inputs.status
            job.watch = TrajectoryWatch(tid, st.trajectories_refused if st else 0,
                                        job.started[0] + seg.duration_s + self.config.move_timeout_s)
            self._emit(SendTrajectory(tid, tuple(seg.points)))

    def _stopped_short(self) -> bool:
        """joint_states (after a place: taken after it ended, ``_advance_job``) put the arm more than
        ``STOPPED_SHORT_RAD`` from where its last move should have ended: a contact stopped it (the
        lower met a cube in the box where none was seen). robot_node refuses a move planned from
        the planned end then (stress seed 1031 ended in ERROR so)."""
        inp = self.inputs
        if self.q_ref is None or inp.q_rad is None:
            return False
        return float(np.max(np.abs(inp.q_rad - self.q_ref))) > STOPPED_SHORT_RAD

    def _retreat_from_where_it_is(self, retreat):
        """The retreat straight up from where the arm stopped to the planned retreat's height
        (``plan_rise``); the next photo shows where the cube was let go."""
        off = float(np.max(np.abs(self.inputs.q_rad - self.q_ref)))
        self._log("warning", f"the arm stopped {off:.3f} rad short of the place (a contact): the retreat "
                             "goes straight up from where it is")
        self.q_ref = np.asarray(self.inputs.q_rad, dtype=float)
        try:
            return self.motion.plan_rise(self.q_ref, float(self.motion.kinematics.fk_tcp(retreat.q_end)[2, 3]),
                                         "retreat")
        except Unreachable:
            return retreat

    def _releases_into_retreat(self, job: _Job, seg) -> bool:
        """``seg`` opens the fingers on a cube put down, and the retreat follows: they overlap
        (``MachineConfig.release_dwell_s`` > 0)."""
        nxt = job.segments[0] if job.segments else None
        return (self.config.release_dwell_s > 0.0 and seg.kind == "gripper" and seg.label == "open"
                and nxt is not None and nxt.kind == "move" and nxt.label == "retreat" and bool(nxt.points))

    def _joined(self, job: _Job, seg):
        """``seg`` and the moves that follow it as one trajectory (motion.join_moves): the arm
        stops between them as planned, but does not wait there for the next command. A gripper
        command in between that changes nothing (the gripper is there already: the fingers open
        to the width they stayed open at since the last place) is left out; any other one ends
        the join, and so does a close (its grasp is checked before the lift is sent)."""
        while job.segments:
            nxt = job.segments[0]
            # (only before the job's first gripper command: the release after a close is always sent; a
            # close judged settled before it had begun once made a release look done, and the cube was
            # carried away: benchmark n05_ids2_l1)
            if nxt.kind == "gripper" and job.gripper_cmds == 0 and self._gripper_is_at(nxt.opening_m):
                job.segments.pop(0)
            elif nxt.kind == "move":
                seg = join_moves(seg, job.segments.pop(0))
            else:
                break
        return seg

    def _gripper_is_at(self, opening_m: float) -> bool:
        """robot_node's gripper target is ``opening_m`` and joint_states' last opening is there."""
        st = self.inputs.status
        if st is None or not self.inputs.gripper or abs(st.gripper_target_m - opening_m) > GRIPPER_ACK_M:
            return False
        return abs(self.inputs.gripper[-1][1] - opening_m) < GRIPPER_AT_TARGET_M

    def _advance_job(self) -> bool:
        job = self.job
        seg = job.segment
        now = self.clock()[0]
        if seg.kind == "gripper":
            if job.gripper_ack_s is None:
                # settled counts from when robot_node shows the command taken: samples from before it
                # arrived show the fingers still, where they were
                st = self.inputs.status
                if st is not None and gripper_acknowledged(st, seg.opening_m, job.gripper_refused):
                    job.gripper_ack_s = max(st.stamp_s, job.gripper_cmd_s)
                elif now - job.gripper_cmd_s > GRIPPER_TIMEOUT_S:
                    self._fail(f"robot_node did not take the gripper command ({seg.opening_m * 1000:.1f} mm) "
                               f"in {GRIPPER_TIMEOUT_S:g} s")
                    return True
                else:
                    return False
            settled = gripper_settled(self.inputs.gripper, job.gripper_ack_s)
            if not settled:
                if settled is None or now - job.gripper_cmd_s > GRIPPER_TIMEOUT_S:
                    self._fail("the gripper reports no opening on joint_states")
                    return True
                return False
        elif job.watch is not None:          # (no watch: an empty move, already there)
            outcome = job.watch.update(self.inputs.status, now)
            if outcome is None:
                return self._photo_while_turning(job)
            if outcome.result is MoveResult.REFUSED:
                other = self.inputs.status.active_trajectory
                if other and other != job.watch.trajectory_id:
                    # it runs another motion: one sent before it stopped answering (frozen, starved),
                    # delivered late; waited out as a robot fault, then home from where it ends
                    self._fail(f"robot refused {job.watch.trajectory_id}: it runs {other}", robot_fault=True)
                    return True
                self._fail(f"robot refused {job.watch.trajectory_id}: {outcome.detail}")
                return True
            if outcome.result is MoveResult.TIMEOUT:
                self._fail(f"{job.watch.trajectory_id} did not finish in time")
                return True
            if outcome.result is MoveResult.FAULT:
                self._fail(outcome.detail, robot_fault=True)
                return True
            if seg.label.split("+")[-1] == "lower":
                # the joint states of the stop first: did the place stop short of its end (_stopped_short)?
                job.done_stamp_s = outcome.stamp_s if job.done_stamp_s is None else job.done_stamp_s
                if self.inputs.joints_stamp_s < job.done_stamp_s - 1e-9:
                    return False
            self.last_finish_stamp_s = outcome.stamp_s    # robot time when the arm stopped
        self._segment_done(job, seg)
        return True

    def _photo_while_turning(self, job: _Job) -> bool:
        """The photo turn runs: once robot time is past the turn's start plus the time from which
        the arm hides nothing to its end (``PhotoChoice.clear_from_s``), the frame is asked for
        while the arm still turns; the pick list is taken once the turn has ended."""
        choice, st = self._photo_choice, self.inputs.status
        if self.photo is not None or choice is None or job.end is not JobEnd.AT_PHOTO_POSE or st is None or \
                choice.clear_from_s >= job.segment.duration_s - MID_TURN_MIN_S:
            return False
        if job.running_since_s is None:
            if st.active_trajectory != job.watch.trajectory_id:
                return False
            job.running_since_s = st.stamp_s      # an upper bound of its start: the arm is at least this far on
        clear_s = job.running_since_s + choice.clear_from_s
        if self.inputs.joints_stamp_s < clear_s + MID_TURN_LEAD_S:
            return False
        self._start_photo(clear_s)
        self.photo.frame.sent(self.clock()[1])
        self._emit(TriggerPhoto())
        return True

    def _segment_done(self, job: _Job, seg) -> None:
        if seg.kind == "move":
            self.q_ref = np.asarray(seg.q_end, dtype=float)
        sim0, wall0 = job.started
        sim_s, wall_s = self.clock()
        self.recorder.add_phase("grip" if seg.kind == "gripper" else "move", sim_s - sim0, wall_s - wall0, seg.label)
        if seg.kind == "gripper" and seg.label == "close" and job.cube is not None:
            self._check_grasp(job, seg)
        self._next_segment()

    def _check_grasp(self, job: _Job, seg) -> None:
        width = self.inputs.gripper[-1][1] if self.inputs.gripper else 0.0
        expected = self.motion.expected_grip_width_m(self.geometry.cube_size_m)
        rec = job.cube
        reason = Reason.EMPTY_GRASP
        if width >= expected - EMPTY_GRASP_MARGIN_M:
            if not self._stopped_short():
                return
            reason = Reason.STOPPED_SHORT
            # held, but not where planned: the descent met something (a cube out of place) and stopped
            # short; robot_node refuses the lift planned from the grasp (stress 1027: "joint_2 would
            # accelerate at 47.89 rad/s^2"), so let go and try again from a fresh photo
            off = float(np.max(np.abs(self.inputs.q_rad - self.q_ref)))
            self._log("warning", f"grasp of cube id {rec.marker_id}: the descent stopped {off:.3f} rad short of it")
        else:
            self._log("warning", f"grasp of cube id {rec.marker_id} closed on nothing (fingers at {width * 1000:.1f} mm)")
        self.recorder.retries += 1
        if rec.attempts >= MAX_ATTEMPTS:
            rec.mark(Outcome.FAILED, reason, "twice")
            self._publish_planned_around()
        else:
            rec.mark(Outcome.PENDING, reason, "retried after the next photo")
        # abandon this cube: open the fingers, straight up from where the arm IS, take a fresh photo (a
        # descent that met a cube out of place, knocked there by the pick before, stopped short of the
        # grasp: the planned lift from the grasp was refused, and the run ended in ERROR, stress seed 1027)
        where = self.inputs.q_rad if self.inputs.q_rad is not None else self.q_start()
        # what follows starts where the arm stands, not at the planned grasp (without a rise the
        # photo move was planned from there and refused, stress 9402: "coord-15-photo refused:
        # joint_2 would accelerate at 52.99 rad/s^2")
        self.q_ref = np.asarray(where, dtype=float)
        try:
            up = [self.motion.plan_rise(where, self._clear_z_m(), "lift")]
        except Unreachable:   # (the planned lift starts at the grasp: not where a descent that stopped short is)
            up = [] if reason is Reason.STOPPED_SHORT else [s for s in job.segments if s.label == "lift"][:1]
        job.segments = [replace(seg, kind="gripper", label="open", points=(), duration_s=0.3,
                                opening_m=self.motion.config.open_width_m)] + up
        job.end = JobEnd.ABANDONED

    def _job_done(self, job: _Job) -> None:
        self._last_end = job.end
        if job.cube is not None and job.end in (JobEnd.PLACED, JobEnd.PARKED):
            rec = job.cube
            self._put.append(Put(tuple(job.spot_m), (*rec.first_xy_m, rec.first_z_m),
                                 rec.box if job.end is JobEnd.PLACED else -1))
        if job.end is JobEnd.HOMED:
            self._go(Trigger.HOME_REACHED, "soft home reached")
        elif job.end is JobEnd.AT_PHOTO_POSE:
            if self.photo is None:          # (else asked for while the arm turned)
                self._start_photo()
        elif job.end is JobEnd.PLACED:
            rec = job.cube
            if rec.outcome is Outcome.PENDING:
                rec.mark(Outcome.SORTED)
            self._unblock()
            self._placed_since_photo = True
            self._placed_from.append((*rec.first_xy_m, rec.first_z_m))
            sim0, wall0 = self._cube_t0
            sim_s, wall_s = self.clock()
            self.recorder.cube_done(rec, sim_s - sim0, wall_s - wall0)
            self._log("info", f"cube id {rec.marker_id} placed in box {rec.box} "
                              f"({self.ledger.count(Outcome.SORTED)}/{len(self.ledger.cubes)})")
            self.current = None
            self._go(Trigger.CUBE_PLACED, f"cube id {rec.marker_id} placed")
        elif job.end is JobEnd.PARKED:
            rec, (x, y, z) = job.cube, job.spot_m
            rec.first_xy_m, rec.first_z_m = (x, y), z
            rec.mark(Outcome.PENDING, Reason.PARKED, f"at ({x:.3f}, {y:.3f}): {job.detail}")
            rec.parks += 1
            self._placed_since_photo = True
            self.current = None
            self._unblock()
            self._go(Trigger.CUBE_PARKED, f"cube id {rec.marker_id} parked")
        elif job.end is JobEnd.PUSHED:
            rec, (x, y, z) = job.cube, job.spot_m
            for was, now in job.pushed.moved[1:]:        # a neighbour it pushed on
                self.ledger.moved(was, now)
            rec.first_xy_m, rec.first_z_m = (x, y), z
            self._grasp_first_xy = job.pushed.grasp_center_m[:2]
            rec.pushes += 1
            rec.push = job.detail
            rec.mark(Outcome.PENDING, Reason.PUSHED, job.detail)
            self.current = None
            self.queue = []  # the cube moved: a fresh photo says where
            self._unblock()
            self._go(Trigger.CUBE_PUSHED, f"cube id {rec.marker_id} pushed: a fresh photo")
        else:  # ABANDONED
            self.current = None
            self.queue = []  # the scene changed under us: take a fresh photo
            self._go(Trigger.GRASP_FAILED, "grasp failed: a fresh photo")

    def _unblock(self) -> None:
        """A cube was placed: what blocked the others may have gone; they are tried again."""
        if self.ledger.unblock():
            self._publish_planned_around()

    def _publish_planned_around(self) -> None:
        """Tell the planner which cubes to plan around (blocked now, skipped or failed for good)."""
        self._emit(PublishBlocked(tuple(self.ledger.planned_around())))
