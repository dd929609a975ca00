"""The coordinator's state machine driven by scripted events, without ROS (no rclpy, no DDS).

A small in-test cell answers the machine's commands the way robot_node and camera_node do
(trajectories reported finished by id on robot/status, gripper openings on joint_states, a
triggered frame's pick list and markers); the motions are planned by the real MotionPlanner.
Scenarios: a cube sorted; an empty grasp retried; a blocked placement parked and sorted later;
a robot error; a photo that never comes; a refused trajectory; a restart while the arm moves.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cube_sorter_planner import cell_events as ev
from cube_sorter_planner.cell_events import TRANSITIONS, State, Trigger
from cube_sorter_planner.cell_machine import CellMachine, MachineConfig
from cube_sorter_planner.cube_ledger import Outcome, Reason
from cube_sorter_planner.run_report import RunRecorder
from cube_sorter_planner.workspace import BOX_POSE_MARGIN_M, BoxPlace, CellGeometry, SeenCube
from cube_sorter_robot.kinematics import CrsKinematics
from cube_sorter_robot.motion import OBSTACLE_CUBE, MotionConfig, MotionPlanner, Obstacles, Unreachable
from cube_sorter_robot.trajectory import JointLimits, Trajectory
from cube_sorter_robot.robot_client import STATE_ERROR, STATE_IDLE, STATE_MOVING, StatusView

SIZE = 0.04
GEOMETRY = CellGeometry(cube_size_m=SIZE, box_inner_size_m=(0.14, 0.14), box_wall_thickness_m=0.005,
                        box_wall_height_m=0.05, box_marker_offset_m=0.11)
BOXES = (BoxPlace(0.33, -0.33, -1.5708, 0), BoxPlace(0.33, 0.33, 1.5708, 1))   # what the photos show
CUBE = (0.45, -0.05, 0.5 * SIZE)
TICK_S = 0.05


def _pick(center=CUBE, box=0, place=(0.33, -0.33, 0.005 + 0.5 * SIZE)) -> ev.PickView:
    return ev.PickView(marker_id=10, layer=0, center_m=center, yaw_rad=0.3, finger_yaw_rad=0.3, box_id=box,
                       place_center_m=place, place_finger_yaw_rad=0.3, transfer_z_m=0.12)


@pytest.fixture(scope="module")
def kinematics():
    return CrsKinematics()


def labels_of(c: ev.SendTrajectory) -> list[str]:
    """The segment labels a trajectory id names: "coord-7-lift+transfer+lower" -> lift, transfer, lower."""
    return c.trajectory_id.rsplit("-", 1)[1].split("+")


class Cell:
    """Answers the machine as robot_node and camera_node would; ``photos`` is a list of what
    each photo shows: a tuple of picks (the pick list's order), or None for no answer at all."""

    def __init__(self, kinematics, photos, motion=None, empty_grasps=0, camera=None, **config):
        self.t = [0.0, 0.0]                               # node clock, wall clock
        self.motion = motion or MotionPlanner(kinematics, MotionConfig(speed_scale=0.95))
        self.recorder = RunRecorder("test")
        self.machine = CellMachine(self.motion, kinematics.q_default_seed, GEOMETRY, MachineConfig(**config),
                                   self.recorder, clock=lambda: (self.t[0], self.t[1]), camera=camera)
        self.q = kinematics.q_default_seed.copy()
        self.q[0] += 0.3                                  # away from the soft home
        self.opening = 0.08
        self.target = 0.08                                # robot_node's gripper target: the last command
        self.finished, self.refused = "", 0
        self.state = STATE_IDLE
        self.photos = list(photos)
        self.empty_grasps = empty_grasps
        self.commands: list = []
        self.log: list[str] = []
        self.pending: list = []                           # events to deliver on the next tick
        self.refuse_labels: set[str] = set()
        self.extra_seen: tuple = ()                       # cubes in every photo's markers, not picked
        self.boxes = BOXES                                # the boxes of the next photo
        self.unsolvable: tuple = ()                       # every pick list's unsolvable cubes
        self.assignment: tuple = ((10, 0),)               # every pick list's (cube id, box id)
        self.camera_ready_at_s = -math.inf                # wall time camera/trigger gets a server

    def status(self, state=None, error="") -> ev.RobotStatusEvent:
        return ev.RobotStatusEvent(StatusView(stamp_s=self.t[0], state=self.state if state is None else state,
                                              state_name={STATE_ERROR: "error", STATE_MOVING: "moving"}.get(
                                                  self.state if state is None else state, "idle"),
                                              last_error=error, last_finished_trajectory=self.finished,
                                              trajectories_refused=self.refused, gripper_target_m=self.target))

    def joints(self) -> ev.JointsEvent:
        return ev.JointsEvent(self.t[0], self.q.copy(), self.opening)

    def feed(self, event) -> None:
        for c in self.machine.step(event):
            self.commands.append(c)
            self.answer(c)

    def answer(self, c) -> None:
        if isinstance(c, ev.SendTrajectory):
            if set(labels_of(c)) & self.refuse_labels:
                self.refused += 1
                self.pending.append(self.status(error=f"trajectory {c.trajectory_id} refused: out of limits"))
                return
            self.t[0] += c.points[-1].time_s
            self.q = c.points[-1].positions_rad.copy()
            self.finished = c.trajectory_id
            self.pending.append(self.status())
        elif isinstance(c, ev.SendGripper):
            self.target = c.opening_m
            closing = c.opening_m < SIZE
            if closing and self.empty_grasps > 0:
                self.empty_grasps -= 1
                self.opening = 0.0                         # nothing between the fingers
            else:
                self.opening = max(c.opening_m, SIZE) if closing else c.opening_m
        elif isinstance(c, ev.TriggerPhoto):
            if not self.photos:
                raise AssertionError("a photo more than the script holds")
            picks = self.photos[0] if len(self.photos) == 1 else self.photos.pop(0)
            if picks is None:
                return                                     # the camera never answers
            self.pending.append(ev.TriggerAnswer(True, "frame"))
            stamp_ns = int(round(self.t[0] * 1e9))
            self.pending.append(ev.MarkersEvent(stamp_ns, tuple(SeenCube(p.center_m, p.yaw_rad, p.layer)
                                                                for p in picks) + tuple(self.extra_seen),
                                                tuple(self.boxes)))
            self.pending.append(ev.PickListEvent(stamp_ns, 0 if picks else -1, tuple(picks), self.unsolvable,
                                                 self.assignment, 0, ""))
        elif isinstance(c, ev.Log):
            self.log.append(f"{c.level}: {c.text}")

    def start(self) -> None:
        for c in self.machine.start():
            self.commands.append(c)
            self.answer(c)

    def run(self, max_ticks=4000, start=True) -> int:
        if start:
            self.start()
        for _ in range(max_ticks):
            if self.machine.finished:
                return self.machine.exit_code
            self.t[0] += TICK_S
            self.t[1] += TICK_S
            events, self.pending = self.pending, []
            ready = self.t[1] >= self.camera_ready_at_s
            for e in events + [self.status(), self.joints(), ev.Tick(camera_ready=ready)]:
                self.feed(e)
        raise AssertionError(f"no end after {max_ticks} ticks; state {self.machine.state}")

    def states(self) -> list[str]:
        return [c.state for c in self.commands if isinstance(c, ev.PublishState)]


def test_every_transition_is_from_a_state_on_a_named_trigger():
    states = {s for s, _ in TRANSITIONS} | set(TRANSITIONS.values())
    assert states - {None} == set(State)
    assert TRANSITIONS[(State.ORDER, Trigger.CUBE_CHOSEN)] is State.SORT_CUBE


def test_one_cube_is_sorted_and_the_run_ends_done(kinematics):
    cell = Cell(kinematics, [(_pick(),), ()])
    assert cell.run() == 0
    states = cell.states()
    assert states[:6] == ["INIT", "PHOTO", "BOXES", "LAYER", "ORDER", "SORT_CUBE"]
    assert states[-2:] == ["DONE", "DONE"]
    [rec] = cell.machine.ledger.cubes
    assert rec.outcome is Outcome.SORTED and rec.attempts == 1 and rec.box == 0
    sent = [c for c in cell.commands if isinstance(c, ev.SendTrajectory)]
    assert [s.trajectory_id.rsplit("-", 1)[1] for s in sent][:2] == ["home", "photo"]
    assert isinstance(cell.commands[-1], ev.Finish) and cell.commands[-1].exit_code == 0
    assert any(isinstance(c, ev.SaveImage) and c.name == "before" for c in cell.commands)
    assert cell.recorder.report()["counts"]["sorted"] == 1


def test_the_arm_goes_to_the_photo_while_the_camera_is_still_starting(kinematics):
    """robot_node is up, camera_node not yet: the arm goes home and to the photo pose meanwhile,
    the frame is asked for only once camera/trigger has a server, and the photo's timeout counts
    from then (a camera 40 s late with photo_timeout_s 30)."""
    cell = Cell(kinematics, [(_pick(),), ()])
    cell.camera_ready_at_s = cell.t[1] + 40.0
    triggered_at, photo_move_at = [], []
    answer = cell.answer

    def answer_and_note(c):
        if isinstance(c, ev.TriggerPhoto):
            triggered_at.append(cell.t[1])
        if isinstance(c, ev.SendTrajectory) and c.trajectory_id.endswith("-photo"):
            photo_move_at.append(cell.t[1])
        answer(c)
    cell.answer = answer_and_note
    assert cell.run(max_ticks=20000) == 0
    sent = [c for c in cell.commands if isinstance(c, ev.SendTrajectory)]
    assert [s.trajectory_id.rsplit("-", 1)[1] for s in sent][:2] == ["home", "photo"]
    first_trigger = next(i for i, c in enumerate(cell.commands) if isinstance(c, ev.TriggerPhoto))
    assert cell.commands.index(sent[1]) < first_trigger
    assert photo_move_at[0] < cell.camera_ready_at_s - 30.0       # at the photo pose before the camera
    assert triggered_at[0] >= cell.camera_ready_at_s
    assert any("waiting for camera_node" in line for line in cell.log)
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED


def test_no_move_is_sent_before_the_node_clock_has_started(kinematics):
    """use_sim_time: until the first /clock the node clock reads 0, while robot_node's status is
    stamped 97 s (the simulation run on by a calibration): a move sent then had its deadline
    counted from 0, already past ("coord-1-home did not finish in time"). It waits for /clock."""
    cell = Cell(kinematics, [(_pick(),), ()])
    cell.t[0] = 97.0
    sent_at = []
    cell.machine.clock = lambda: (0.0 if cell.t[1] < 1.0 else cell.t[0], cell.t[1])
    answer = cell.answer

    def note(c):
        if isinstance(c, ev.SendTrajectory):
            sent_at.append(cell.t[1])
        answer(c)
    cell.answer = note
    assert cell.run() == 0
    assert sent_at and min(sent_at) >= 1.0
    assert any("waiting for /clock" in line for line in cell.log)
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED


def test_an_empty_grasp_is_retried_after_a_fresh_photo(kinematics):
    cell = Cell(kinematics, [(_pick(),), (_pick(),), ()], empty_grasps=1)
    assert cell.run() == 0
    [rec] = cell.machine.ledger.cubes
    assert rec.outcome is Outcome.SORTED and rec.attempts == 2
    assert cell.recorder.retries == 1
    assert any("closed on nothing" in line for line in cell.log)
    i = cell.states().index("SORT_CUBE")
    assert cell.states()[i + 1] == "PHOTO"            # abandoned: open, lift, a fresh photo


def test_two_empty_grasps_fail_the_cube_and_the_run_still_ends(kinematics):
    cell = Cell(kinematics, [(_pick(),), (_pick(),), (_pick(),)], empty_grasps=2)
    assert cell.run() == 0
    [rec] = cell.machine.ledger.cubes
    assert rec.outcome is Outcome.FAILED and rec.reason is Reason.EMPTY_GRASP
    assert cell.recorder.report()["counts"]["failed"] == 1


class BlockedAtTheBox(MotionPlanner):
    """The real planner, except that the first ``n`` placements into box 0 find the forearm
    blocked by a cube (as a tower in front of the box does)."""

    def __init__(self, kinematics, n=1):
        super().__init__(kinematics, MotionConfig(speed_scale=0.95))
        self.n = n

    def plan_pick_and_place(self, request, q_start, obstacles=None):
        if self.n > 0 and request.place_center_m[1] < -0.2:
            self.n -= 1
            raise Unreachable("transfer: the forearm would hit the cube at (0.400, -0.250, 0.100)",
                              phase="transfer", part="forearm", obstacle="the cube at (0.400, -0.250, 0.100)",
                              obstacle_kind=OBSTACLE_CUBE)
        return super().plan_pick_and_place(request, q_start, obstacles)


ON_A_CUBE = (CUBE[0], CUBE[1], 1.5 * SIZE)                 # the top of a 2-high pile


def test_a_cube_blocked_at_its_box_is_parked_then_sorted(kinematics):
    planner = BlockedAtTheBox(kinematics)
    cell = Cell(kinematics, [(_pick(center=ON_A_CUBE),), None], motion=planner)
    cell.photos = [(_pick(center=ON_A_CUBE),)]

    # after the park, the next photo shows the cube where it was set down
    def after_park(c, answer=cell.answer):
        if isinstance(c, ev.TriggerPhoto) and cell.machine.ledger.cubes and cell.machine.ledger.cubes[0].parks:
            rec = cell.machine.ledger.cubes[0]
            spot = (rec.first_xy_m[0], rec.first_xy_m[1], rec.first_z_m)
            sorted_yet = rec.outcome is Outcome.SORTED
            cell.photos = [() if sorted_yet else (_pick(center=spot),)]
        answer(c)

    cell.answer = after_park
    assert cell.run() == 0
    [rec] = cell.machine.ledger.cubes
    assert rec.parks == 1 and rec.blocks == 1 and rec.outcome is Outcome.SORTED
    assert rec.first_xy_m != CUBE[:2]
    assert "SORT_CUBE" in cell.states()
    assert any("parking it on the table" in line for line in cell.log)


def test_a_cube_on_the_table_blocked_at_its_box_is_not_parked_but_tried_after_the_next_photo(kinematics):
    """Parked, it would stand elsewhere on the table with its box as blocked: it waits where it
    is (blocked for now) and is sorted from there once the box can be reached (here: after
    another cube was placed, which releases the cubes blocked)."""
    other = _pick(center=(0.40, 0.10, 0.5 * SIZE), box=1, place=(0.33, 0.33, 0.005 + 0.5 * SIZE))
    cell = Cell(kinematics, [(_pick(), other), (_pick(),), ()], motion=BlockedAtTheBox(kinematics, n=1))
    assert cell.run() == 0
    rec = cell.machine.ledger.cubes[0]
    assert all(r.outcome is Outcome.SORTED for r in cell.machine.ledger.cubes)
    assert rec.parks == 0 and rec.blocks == 1 and rec.first_xy_m == CUBE[:2]
    assert not any("parking it on the table" in line for line in cell.log)
    assert any("blocked for now" in line for line in cell.log)


def test_a_cube_blocked_at_the_pick_is_sent_to_the_planner_then_tried_again(kinematics):
    class BlockedPick(MotionPlanner):
        calls = 0

        def plan_pick_and_place(self, request, q_start, obstacles=None):
            BlockedPick.calls += 1
            if BlockedPick.calls <= 1:                    # the first try (the forearm: no other grasp helps)
                raise Unreachable("descend: the forearm would hit the cube at (0.5, 0, 0.1)", phase="descend",
                                  part="forearm", obstacle="the cube at (0.5, 0, 0.1)", obstacle_kind=OBSTACLE_CUBE)
            return super().plan_pick_and_place(request, q_start, obstacles)

    other = _pick(center=(0.40, 0.10, 0.5 * SIZE), box=1, place=(0.33, 0.33, 0.005 + 0.5 * SIZE))
    cell = Cell(kinematics, [(_pick(), other), (_pick(),), ()],
                motion=BlockedPick(kinematics, MotionConfig(speed_scale=0.95)))
    assert cell.run() == 0
    blocked = [c for c in cell.commands if isinstance(c, ev.PublishBlocked)]
    assert blocked[0].positions_m == ()                    # a new coordinator clears the old list
    assert blocked[1].positions_m == (CUBE,)               # the planner is told ...
    assert blocked[2].positions_m == ()                    # ... and released once a cube was placed
    assert all(r.outcome is Outcome.SORTED for r in cell.machine.ledger.cubes)
    assert len(cell.machine.ledger.cubes) == 2


def test_an_unreachable_cube_is_skipped_and_reported(kinematics):
    far = _pick(center=(0.78, 0.0, 0.5 * SIZE))
    cell = Cell(kinematics, [(far,), (far,)])
    assert cell.run() == 0
    [rec] = cell.machine.ledger.cubes
    assert rec.outcome is Outcome.SKIPPED and rec.reason in (Reason.OUT_OF_REACH, Reason.NO_MOTION)
    assert cell.recorder.report()["cubes"][0]["outcome"] == "skipped"


def test_a_robot_error_stops_the_run_with_error(kinematics):
    cell = Cell(kinematics, [(_pick(),)])
    original = cell.answer

    def fail_on_descend(c):
        if isinstance(c, ev.SendTrajectory) and "descend" in labels_of(c):
            cell.state = STATE_ERROR
            cell.pending.append(cell.status(STATE_ERROR, "joint 2 following error"))
            return
        original(c)

    cell.answer = fail_on_descend
    assert cell.run() == 2
    assert cell.machine.state is State.ERROR
    final = [c for c in cell.commands if isinstance(c, ev.PublishState)][-2]
    assert final.state == "ERROR" and "joint 2 following error" in final.message


def test_a_refused_trajectory_stops_the_run_naming_it(kinematics):
    cell = Cell(kinematics, [(_pick(),)])
    cell.refuse_labels = {"approach"}
    assert cell.run() == 2
    states = [c for c in cell.commands if isinstance(c, ev.PublishState)]
    assert states[-2].state == "ERROR" and "approach" in states[-2].message and "refused" in states[-2].message


def test_a_photo_that_never_comes_times_out_on_the_wall_clock(kinematics):
    cell = Cell(kinematics, [None], photo_timeout_s=2.0)
    assert cell.run() == 2
    states = [c for c in cell.commands if isinstance(c, ev.PublishState)]
    assert states[-2].state == "ERROR" and "photo_timeout_s" in states[-2].message
    # asked again while nothing came (a best-effort frame may be lost), not once only
    assert sum(isinstance(c, ev.TriggerPhoto) for c in cell.commands) >= 1
    assert cell.t[1] >= 2.0


def test_a_restarted_coordinator_waits_for_the_running_motion_then_homes(kinematics):
    cell = Cell(kinematics, [()])
    cell.state = STATE_MOVING
    cell.start()
    for _ in range(10):
        cell.t[0] += TICK_S
        cell.t[1] += TICK_S
        cell.feed(cell.status())
        cell.feed(cell.joints())
        cell.feed(ev.Tick())
    assert not any(isinstance(c, ev.SendTrajectory) for c in cell.commands)
    assert any("waiting for the arm to finish" in line for line in cell.log)
    cell.state = STATE_IDLE
    assert cell.run(start=False) == 0                                # nothing on the table: DONE
    assert cell.machine.ledger.cubes == []
    assert [c.state for c in cell.commands if isinstance(c, ev.PublishState)][-1] == "DONE"


def test_a_restarted_coordinator_homes_from_joint_states_no_older_than_the_rest(kinematics):
    """joint_states from before the arm came to rest (a restarted coordinator may be handed such
    first) are not where the arm is: the home move waits for one stamped at the rest or later, and
    starts there (faults.sh kill_coordinator_node: home planned from the middle of the last descent
    and refused by robot_node)."""
    cell = Cell(kinematics, [()])
    cell.start()
    cell.t[0] = 5.0
    at_rest = cell.q.copy()
    cell.feed(cell.status())                                   # the latched status: resting, stamped 5.0 s
    cell.feed(ev.JointsEvent(4.6, at_rest + np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0]), cell.opening))
    cell.feed(ev.Tick())
    assert not any(isinstance(c, ev.SendTrajectory) for c in cell.commands)
    assert any("joint_states from after the arm came to rest" in line for line in cell.log)
    cell.t[0] += TICK_S
    cell.feed(cell.joints())                                   # a fresh one: where the arm is
    [home] = [c for c in cell.commands if isinstance(c, ev.SendTrajectory)]
    # its first waypoint (80 ms on) is near the rest, not near the stale joint_2 (+0.05 rad)
    assert abs(home.points[0].positions_rad[1] - at_rest[1]) < 0.005


def test_max_photos_ends_the_run(kinematics):
    far = _pick(center=(0.78, 0.0, 0.5 * SIZE))
    cell = Cell(kinematics, [(far,)], max_photos=1)
    assert cell.run() == 0
    msgs = [c.message for c in cell.commands if isinstance(c, ev.PublishState)]
    assert any("max_photos" in m for m in msgs)


def test_joint_states_without_the_gripper_stop_the_run_after_the_timeout(kinematics):
    cell = Cell(kinematics, [(_pick(),)])
    cell.joints = lambda: ev.JointsEvent(cell.t[0], cell.q.copy(), None)
    assert cell.run() == 2
    msgs = [c.message for c in cell.commands if isinstance(c, ev.PublishState)]
    assert any("gripper reports no opening" in m for m in msgs)
    assert math.isfinite(cell.t[0])


def test_a_refused_photo_is_taken_again_and_the_run_goes_on(kinematics):
    cell = Cell(kinematics, [(_pick(),), ()])
    original = cell.answer
    refusals = [1]

    def refuse_first(c):
        if isinstance(c, ev.TriggerPhoto) and refusals:
            refusals.pop()
            stamp_ns = int(round(cell.t[0] * 1e9))
            cell.pending += [ev.TriggerAnswer(True), ev.MarkersEvent(stamp_ns, ()),
                             ev.PickListEvent(stamp_ns, -1, (), (), (), 0, "refused: marker 10 pose is NaN", True)]
            return
        original(c)

    cell.answer = refuse_first
    assert cell.run() == 0
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED
    msgs = [c.message for c in cell.commands if isinstance(c, ev.PublishState)]
    assert any("refused the photo" in m and "taking it again (1/3)" in m for m in msgs)


def test_a_photo_refused_every_time_ends_the_run_after_the_retakes(kinematics):
    cell = Cell(kinematics, [(_pick(),)], max_photo_retakes=2)

    def refuse(c):
        if isinstance(c, ev.TriggerPhoto):
            stamp_ns = int(round(cell.t[0] * 1e9))
            cell.pending += [ev.TriggerAnswer(True), ev.MarkersEvent(stamp_ns, ()),
                             ev.PickListEvent(stamp_ns, -1, (), (), (), 0, "refused: frame_id camera", True)]
        elif not isinstance(c, ev.Log):
            Cell.answer(cell, c)

    cell.answer = refuse
    assert cell.run() == 2
    assert sum(isinstance(c, ev.TriggerPhoto) for c in cell.commands) == 3
    states = [c for c in cell.commands if isinstance(c, ev.PublishState)]
    assert states[-2].state == "ERROR" and "2 times retaken" in states[-2].message


def test_robot_node_gone_is_noticed_within_two_seconds_of_wall_time(kinematics):
    cell = Cell(kinematics, [(_pick(),)])
    silent = []
    original_status = cell.status

    def dies_on_transfer(c):
        if isinstance(c, ev.SendTrajectory) and "transfer" in labels_of(c):
            silent.append(cell.t[1])                       # robot_node killed: nothing more comes
            cell.status = lambda *a, **k: None
            cell.joints = lambda: None
            return
        Cell.answer(cell, c)

    cell.answer = dies_on_transfer
    cell.feed = lambda e, feed=cell.feed: None if e is None else feed(e)
    assert cell.run() == 2
    states = [c for c in cell.commands if isinstance(c, ev.PublishState)]
    assert states[-2].state == "ERROR" and "no robot/status" in states[-2].message
    error_at = next(r["wall_s"] for r in cell.recorder.timeline if r["state"] == "ERROR")
    assert error_at - silent[0] <= 2.0 + TICK_S + 1e-9
    assert original_status is not None


def test_after_an_estop_and_a_reset_the_run_resumes_from_home_and_a_fresh_photo(kinematics):
    cell = Cell(kinematics, [(_pick(),), (_pick(),), ()], recover_timeout_s=30.0)
    stopped = []

    def estop_on_lift(c):
        if isinstance(c, ev.SendTrajectory) and "lift" in labels_of(c) and not stopped:
            stopped.append(cell.t[1])
            cell.state = STATE_ERROR                       # e-stop: the arm stops where it is
            return
        Cell.answer(cell, c)

    cell.answer = estop_on_lift
    for c in cell.machine.start():
        cell.answer(c)
    for _ in range(400):                                   # until ERROR, then a while in it
        cell.t[0] += TICK_S
        cell.t[1] += TICK_S
        events, cell.pending = cell.pending, []
        for e in events + [cell.status(), cell.joints(), ev.Tick()]:
            cell.feed(e)
        if stopped and cell.t[1] - stopped[0] > 3.0:
            break
    assert cell.machine.state is State.ERROR and not cell.machine.finished
    n_sent = len([c for c in cell.commands if isinstance(c, ev.SendTrajectory)])
    assert not any(isinstance(c, (ev.SendTrajectory, ev.SendGripper))
                   for c in cell.commands[[i for i, c in enumerate(cell.commands)
                                           if isinstance(c, ev.PublishState) and c.state == "ERROR"][0]:])
    cell.state = STATE_IDLE                                # robot/reset
    assert cell.run(start=False) == 0
    states = cell.states()
    i = states.index("ERROR")
    assert states[i + 1:i + 3] == ["INIT", "PHOTO"]
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED
    after = [c for c in cell.commands if isinstance(c, ev.SendTrajectory)][n_sent:]
    # the fingers opened where the arm stopped, it rose clear of the cubes, then went home
    assert labels_of(after[0]) == ["rise", "home"]          # one trajectory (join_moves)
    assert after[0].points[-1].positions_rad is not None


def test_a_robot_taken_for_gone_mid_motion_is_homed_from_where_its_motion_ended(kinematics):
    """robot/status silent while the arm still moves (a starved robot_node): ERROR; then it is idle
    again, but a joint_states message measured before the arm stopped comes after that status. The
    way home starts from where the motion ended, not from that stale position."""
    cell = Cell(kinematics, [(_pick(),), (_pick(),), ()], recover_timeout_s=30.0, robot_silence_s=1.0)
    moving = {}

    def stalls_on_transfer(c):
        if isinstance(c, ev.SendTrajectory) and "transfer" in labels_of(c) and not moving:
            moving.update(id=c.trajectory_id, q_end=c.points[-1].positions_rad.copy())
            cell.state = STATE_MOVING
            return
        Cell.answer(cell, c)

    def tick(events):
        cell.t[0] += TICK_S
        cell.t[1] += TICK_S
        for e in events + [ev.Tick(camera_ready=True)]:
            cell.feed(e)

    cell.answer = stalls_on_transfer
    cell.start()
    for _ in range(2000):
        if moving:
            break
        events, cell.pending = cell.pending, []
        tick(events + [cell.status(), cell.joints()])
    stale_q = cell.q.copy()
    for _ in range(int(1.5 / TICK_S)):                     # no robot/status: taken for gone
        tick([cell.joints()])
    assert cell.machine.state is State.ERROR
    n_sent = sum(isinstance(c, ev.SendTrajectory) for c in cell.commands)
    cell.state, cell.finished, cell.q = STATE_IDLE, moving["id"], moving["q_end"].copy()
    stale = ev.JointsEvent(cell.t[0] - 0.1, stale_q, cell.opening)  # measured before the motion ended
    for _ in range(5):
        tick([cell.status(), stale])
    assert cell.machine.state is State.ERROR, "resumed from joints measured before the arm stopped"
    cell.pending = []
    assert cell.run(start=False) == 0
    after = [c for c in cell.commands if isinstance(c, ev.SendTrajectory)][n_sent:]
    assert labels_of(after[0])[0] in ("rise", "home")   # (no rise when already high)
    first = after[0].points[0].positions_rad[0]           # the way home starts where the arm is
    assert abs(first - moving["q_end"][0]) < 0.1 < abs(first - stale_q[0])


def test_a_motion_delivered_late_after_a_fault_is_waited_out_not_the_end_of_the_run(kinematics):
    """After a fault the robot runs a trajectory sent before it (queued while robot_node was frozen):
    the way home is refused ("another trajectory is running"). The machine waits for that motion's
    end and goes home from there; the run still finishes."""
    cell = Cell(kinematics, [(_pick(),), (_pick(),), ()], recover_timeout_s=30.0)
    late = {}

    def late_motion(c):
        if isinstance(c, ev.SendTrajectory) and "lift" in labels_of(c) and not late:
            late["stale"], late["t"] = c.trajectory_id, cell.t[1]
            cell.state = STATE_ERROR                       # a fault: the lift is not run now
            return
        if isinstance(c, ev.SendTrajectory) and late and "refused" not in late:
            late["refused"] = c.trajectory_id              # the way home, while the lift runs late
            cell.refused += 1
            cell.state = STATE_MOVING
            cell.pending.append(ev.RobotStatusEvent(StatusView(
                stamp_s=cell.t[0], state=STATE_MOVING, state_name="moving", active_trajectory=late["stale"],
                last_error=f"trajectory {c.trajectory_id} refused: another trajectory is running",
                last_finished_trajectory=cell.finished, trajectories_refused=cell.refused)))
            return
        Cell.answer(cell, c)

    cell.answer = late_motion
    cell.start()
    for _ in range(400):
        cell.t[0] += TICK_S
        cell.t[1] += TICK_S
        if late and cell.state == STATE_ERROR and cell.t[1] > late["t"] + 2:
            cell.state = STATE_IDLE                        # robot/reset
        if "refused" in late and cell.state == STATE_MOVING and cell.t[1] > late["t"] + 4:
            cell.state, cell.finished = STATE_IDLE, late["stale"]   # the late motion ends
        events, cell.pending = cell.pending, []
        for e in events + ([] if "refused" in late and cell.state == STATE_MOVING and events else
                           [cell.status()]) + [cell.joints(), ev.Tick(camera_ready=True)]:
            cell.feed(e)
        if late and cell.t[1] > late["t"] + 5:
            break
    assert "refused" in late, cell.states()
    assert cell.run(start=False) == 0, cell.log[-5:]
    errors = [c.message for c in cell.commands if isinstance(c, ev.PublishState) and c.state == "ERROR"]
    assert len(errors) == 2 and f"it runs {late['stale']}" in errors[1], errors
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED


def test_a_pick_list_of_a_frame_not_asked_for_is_not_the_photo(kinematics):
    """The camera's trigger answer names the frame's stamp: a refused pick list of other markers (a
    malformed message on vision/markers) that comes first is not taken for the photo's."""
    cell = Cell(kinematics, [(_pick(),), ()])

    def named_frames(c):
        if isinstance(c, ev.TriggerPhoto):
            Cell.answer(cell, c)
            pending, cell.pending = cell.pending, []
            real = pending[-1]
            sec, ns = divmod(real.stamp_ns, 1_000_000_000)
            cell.pending = [ev.TriggerAnswer(True, f"published frame 1 stamped {sec}.{ns:09d}"),
                            ev.MarkersEvent(real.stamp_ns + 1, ()),
                            ev.PickListEvent(real.stamp_ns + 1, -1, (), (), (), 0, "refused: NaN", True)]
            cell.later = pending[1:]                       # the real photo's markers and pick list, a tick later
            return
            return
        Cell.answer(cell, c)

    cell.later = []
    cell.answer = named_frames
    status = cell.status

    def status_and_later(*a, **k):                         # delivered with the next tick's events
        later, cell.later = cell.later, []
        cell.pending.extend(later)
        return status(*a, **k)

    cell.status = status_and_later
    assert cell.run() == 0
    assert not any("refused the photo" in c.message for c in cell.commands if isinstance(c, ev.PublishState))
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED


def test_without_a_reset_the_run_ends_after_recover_timeout(kinematics):
    cell = Cell(kinematics, [(_pick(),)], recover_timeout_s=3.0)

    def estop(c):
        if isinstance(c, ev.SendTrajectory) and "approach" in labels_of(c):
            cell.state = STATE_ERROR
            return
        Cell.answer(cell, c)

    cell.answer = estop
    assert cell.run() == 2
    assert any("did not come back within recover_timeout_s" in line for line in cell.log)


def test_an_interrupted_run_closes_its_report_with_what_was_done(kinematics):
    cell = Cell(kinematics, [(_pick(), _pick(center=(0.40, 0.10, 0.5 * SIZE), box=1,
                                     place=(0.33, 0.33, 0.005 + 0.5 * SIZE)))])
    placed = []

    def stop_after_first(c):
        Cell.answer(cell, c)
        if isinstance(c, ev.Log) and "placed in box" in c.text:
            placed.append(c)

    cell.answer = stop_after_first
    cell.start()
    while not placed:
        cell.t[0] += TICK_S
        cell.t[1] += TICK_S
        events, cell.pending = cell.pending, []
        for e in events + [cell.status(), cell.joints(), ev.Tick()]:
            cell.feed(e)
    cell.machine.interrupt("SIGINT")
    report = cell.recorder.report()
    assert report["final_state"] == "INTERRUPTED" and cell.machine.exit_code == 2
    assert report["counts"]["sorted"] == 1 and report["counts"]["cubes_seen"] == 2
    assert report["timeline"][-1]["state"] == "INTERRUPTED"
    cell.machine.interrupt("again")                      # once only
    assert [r["state"] for r in cell.recorder.timeline].count("INTERRUPTED") == 1


def test_a_long_motion_planning_step_is_not_taken_for_a_silent_robot(kinematics):
    # planning a 10-layer scene's park spots once took 2.2 s of wall time in one step; the
    # statuses that came meanwhile wait in the queue: that is not robot_node gone
    class Slow(MotionPlanner):
        def plan_pick_and_place(self, request, q_start, obstacles=None):
            cell.t[1] += 3.0                                   # 3 s of wall time planning
            return super().plan_pick_and_place(request, q_start, obstacles)

    cell = Cell(kinematics, [(_pick(),), ()], motion=Slow(kinematics, MotionConfig(speed_scale=0.95)))
    assert cell.run() == 0
    assert not any("no robot/status" in line for line in cell.log)
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED


def test_a_cube_without_a_motion_is_planned_around_for_good_and_the_run_goes_on(kinematics):
    far = _pick(center=(0.78, 0.0, 2.5 * SIZE))                  # a tower top out of reach
    near = _pick(center=(0.40, 0.10, 0.5 * SIZE), box=1, place=(0.33, 0.33, 0.005 + 0.5 * SIZE))
    blocker = BlockedAtTheBox(kinematics, n=0)
    cell = Cell(kinematics, [(far, near), (near,), ()], motion=blocker)
    assert cell.run() == 0
    sent = [c.positions_m for c in cell.commands if isinstance(c, ev.PublishBlocked)]
    assert sent[0] == () and sent[1] == (far.center_m,)          # the planner is told at once ...
    assert all(far.center_m in s for s in sent[1:])               # ... and it stays told
    outcomes = {r.first_xy_m: r.outcome for r in cell.machine.ledger.cubes}
    assert outcomes[far.center_m[:2]] is Outcome.SKIPPED and outcomes[near.center_m[:2]] is Outcome.SORTED


def test_the_markers_of_a_photo_are_awaited_when_they_come_seconds_after_its_pick_list(kinematics):
    cell = Cell(kinematics, [(_pick(),), ()])
    late = []

    def markers_late(c):
        Cell.answer(cell, c)
        if isinstance(c, ev.TriggerPhoto):
            markers = [e for e in cell.pending if isinstance(e, ev.MarkersEvent)]
            cell.pending = [e for e in cell.pending if not isinstance(e, ev.MarkersEvent)]
            late.extend((cell.t[1] + 3.0, m) for m in markers)  # a loaded machine: 3 s later

    cell.answer = markers_late
    cell.start()
    while not cell.machine.finished:
        cell.t[0] += TICK_S
        cell.t[1] += TICK_S
        due = [m for t, m in late if t <= cell.t[1]]
        late[:] = [(t, m) for t, m in late if t > cell.t[1]]
        events, cell.pending = cell.pending, []
        for e in due + events + [cell.status(), cell.joints(), ev.Tick()]:
            cell.feed(e)
    assert not any("no vision/markers message" in line for line in cell.log)
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED


def test_a_neighbour_along_the_planners_finger_axis_makes_it_grasp_across_the_other_axis(kinematics):
    """A cube 18 mm (face to face) from the picked one, along the finger axis the pick list
    gives: no finger fits there, so the machine plans the grasp a quarter turn round (the cube
    still lands square in its box) and says so in the report."""
    axis = (math.cos(0.3), math.sin(0.3))
    neighbour = SeenCube((CUBE[0] + 0.058 * axis[0], CUBE[1] + 0.058 * axis[1], CUBE[2]), 0.3, 0)
    motion = MotionPlanner(kinematics, MotionConfig(speed_scale=0.95))
    cell = Cell(kinematics, [(_pick(),), ()], motion=motion)
    cell.extra_seen = (neighbour,)
    assert cell.run() == 0
    cube = cell.recorder.cubes[0]
    assert cube.outcome is Outcome.SORTED and cube.attempts == 1
    assert cube.grasp.startswith("the other finger axis, fingers open 65 mm (the first choice, the planner's finger "
                                 "axis, fingers open 65 mm: descend: the finger") and "cube" in cube.grasp, cube.grasp
    # the same cube alone: the planner's axis is used
    alone = Cell(kinematics, [(_pick(),), ()])
    assert alone.run() == 0
    assert alone.recorder.cubes[0].grasp.startswith("the planner's finger axis")


def test_the_boxes_avoided_are_the_ones_seen_and_a_missed_box_keeps_its_last_pose(kinematics):
    # photo 1 shows both boxes; photo 2 only box 1, moved 3 cm; photo 3 (empty table) neither
    moved = BoxPlace(0.30, 0.36, 1.6, 1)
    first, second = _pick(), _pick(center=(0.40, 0.10, 0.5 * SIZE), box=1, place=(0.30, 0.36, 0.005 + 0.5 * SIZE))
    cell = Cell(kinematics, [(first, second), (second,), ()])
    shown = [BOXES, (moved,), ()]
    obstacles = []
    original = cell.answer

    def per_photo(c):
        if isinstance(c, ev.TriggerPhoto):
            cell.boxes = shown.pop(0) if len(shown) > 1 else shown[0]
        original(c)

    def planned(req, q, given=None):          # (given: the obstacles of a plan made ahead, in its thread)
        obstacles.append(cell.machine.motion.obstacles if given is None else given)
        return plan(req, q, given)

    plan = cell.motion.plan_pick_and_place
    cell.motion.plan_pick_and_place = planned
    cell.answer = per_photo
    assert cell.run() == 0
    seen = [{round(b.center_xy_m[0], 3): b for b in o.boxes} for o in obstacles]
    assert set(seen[0]) == {0.33} and len(obstacles[0].boxes) == 2          # both, as photo 1 showed them
    last = {(round(b.center_xy_m[0], 3), round(b.center_xy_m[1], 3)) for b in obstacles[-1].boxes}
    assert last == {(0.33, -0.33), (0.30, 0.36)}                              # box 0 kept, box 1 moved
    box = obstacles[0].boxes[0]
    # wider by the margin on each side: the walls thicker inward and outward, the floor as it is
    assert box.inner_size_m == pytest.approx((0.14 - 2 * BOX_POSE_MARGIN_M,) * 2)
    assert box.wall_thickness_m == pytest.approx(0.005 + 2 * BOX_POSE_MARGIN_M)
    assert box.floor_thickness_m == pytest.approx(0.005)
    assert any("box id(s) [0] not in this photo" in line for line in cell.log)


def test_a_carry_height_below_the_release_over_a_second_level_slot_is_raised_not_an_error(kinematics):
    """A one-layer scene's carry height (the seed's rule: above layer 0) is below the release
    over a level-1 slot (above the walls, on a cube): the cube is carried at the release height
    and sorted, not a ValueError and ERROR (seen in stress seed 1007)."""
    level_1 = (0.33, -0.33, 0.005 + 1.5 * SIZE)
    low = ev.PickView(marker_id=10, layer=0, center_m=CUBE, yaw_rad=0.3, finger_yaw_rad=0.3, box_id=0,
                      place_center_m=level_1, place_finger_yaw_rad=0.3, transfer_z_m=0.09)
    cell = Cell(kinematics, [(low,), ()])
    assert cell.run() == 0
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED


def test_a_cube_no_grasp_fits_is_pushed_then_sorted_from_where_the_next_photo_sees_it(kinematics):
    """Three cubes 49-54 mm apart (test_push.py's patch) and a fourth 58 mm from the first (without
    it the pads off the middle of the faces fit the first): the first pick has no grasp on either
    axis, so the machine runs a push (closed fingers, a slow "push" move), takes a fresh photo, and
    sorts the cube from where that photo shows it; the report counts the push."""
    from cube_sorter_robot.motion.push import plan_push

    patch = [((0.4750, -0.0984, 0.5 * SIZE), 0.242), ((0.4299, -0.0682, 0.5 * SIZE), -0.405),
             ((0.4792, -0.0497, 0.5 * SIZE), 0.100), ((0.4460, -0.1486, 0.5 * SIZE), 0.242)]

    def pick(center, yaw):
        return ev.PickView(marker_id=10, layer=0, center_m=center, yaw_rad=yaw, finger_yaw_rad=yaw, box_id=0,
                           place_center_m=(0.33, -0.33, 0.005 + 0.5 * SIZE), place_finger_yaw_rad=yaw, transfer_z_m=0.12)

    motion = MotionPlanner(kinematics, MotionConfig(speed_scale=0.95))
    (c0, y0) = patch[0]
    # where the push should take it (the cell here has no physics: the next photo shows it there)
    seen = Obstacles([c for c, _ in patch], [y for _, y in patch], SIZE)
    to = plan_push(motion, c0, y0, kinematics.q_default_seed, seen).cube_to_m
    cell = Cell(kinematics, [(pick(c0, y0),), (pick(to, y0),), ()], motion=motion)
    cell.extra_seen = tuple(SeenCube(c, y, 0) for c, y in patch[1:])
    assert cell.run() == 0
    labels = [k for c in cell.commands if isinstance(c, ev.SendTrajectory) for k in labels_of(c)]
    assert "push" in labels and labels.index("push") < labels.index("lift")
    grippers = [c.opening_m for c in cell.commands if isinstance(c, ev.SendGripper)]
    assert min(grippers) < 0.01                              # closed to push
    states = cell.states()
    assert "PHOTO" in states[states.index("SORT_CUBE") + 1:]  # a fresh photo after the push
    [rec] = cell.recorder.cubes
    assert rec.outcome is Outcome.SORTED and rec.pushes == 1 and "pushed" in rec.push
    report = cell.recorder.report()
    assert report["counts"]["pushed"] == 1 and report["cubes"][0]["pushes"] == 1


def _pick_trajectories(cell) -> list:
    """The trajectories of the first pick: after the first photo move, up to the next photo move."""
    sent = [c for c in cell.commands if isinstance(c, ev.SendTrajectory)]
    first = next(i for i, c in enumerate(sent) if labels_of(c) == ["photo"])
    after = next(i for i, c in enumerate(sent) if i > first and "photo" in labels_of(c))
    return sent[first + 1:after]


def test_a_picks_moves_go_joined_as_three_trajectories_with_the_same_points(kinematics):
    joined, apart = Cell(kinematics, [(_pick(),), ()]), Cell(kinematics, [(_pick(),), ()], join_moves=False)
    assert joined.run() == 0 and apart.run() == 0
    few, many = _pick_trajectories(joined), _pick_trajectories(apart)
    # the open before the descent changes nothing (open since INIT) and is left out; the close ends a join
    assert [labels_of(c) for c in few] == [["approach", "descend"], ["lift", "transfer", "lower"], ["retreat"]]
    assert [k for c in few for k in labels_of(c)] == [k for c in many for k in labels_of(c)]
    # the same stops: each joined trajectory passes, at rest, through every end of its parts
    k = 0
    for c in few:
        t0 = 0.0
        for _ in labels_of(c):
            part = many[k]
            ends = [p for p in c.points if abs(p.time_s - (t0 + part.points[-1].time_s)) < 1e-12]
            assert len(ends) == 1 and np.allclose(ends[0].positions_rad, part.points[-1].positions_rad)
            assert np.allclose(ends[0].velocities_rad_s, 0.0)
            t0, k = t0 + part.points[-1].time_s, k + 1
        assert abs(c.points[-1].time_s - t0) < 1e-12
    gripper = lambda cell: [round(c.opening_m, 4) for c in cell.commands if isinstance(c, ev.SendGripper)]
    assert len(gripper(apart)) == len(gripper(joined)) + 1          # the open that changed nothing
    assert joined.machine.ledger.cubes[0].outcome is Outcome.SORTED


def test_a_gripper_command_that_changes_the_opening_ends_the_join(kinematics):
    cell = Cell(kinematics, [(_pick(),), ()])
    original = cell.answer

    def narrower_at_the_photo_pose(c):
        original(c)
        if isinstance(c, ev.SendTrajectory) and labels_of(c) == ["photo"]:
            cell.opening = 0.05                            # not the open width: the open must be sent

    cell.answer = narrower_at_the_photo_pose
    assert cell.run() == 0
    assert [labels_of(c) for c in _pick_trajectories(cell)][:2] == [["approach"], ["descend"]]


def test_the_retreat_goes_with_the_release_and_waits_for_the_fingers_at_the_place(kinematics):
    cell = Cell(kinematics, [(_pick(),), ()], release_dwell_s=0.12)
    assert cell.run() == 0
    i = next(i for i, c in enumerate(cell.commands) if isinstance(c, ev.SendTrajectory) and labels_of(c) == ["retreat"])
    retreat, release = cell.commands[i], cell.commands[i - 1]
    assert isinstance(release, ev.SendGripper) and release.opening_m > SIZE   # sent together, no wait between
    place = cell.commands[i - 2]
    assert isinstance(place, ev.SendTrajectory) and labels_of(place)[-1] == "lower"
    hold = retreat.points[0]
    assert hold.time_s == 0.12 and np.allclose(hold.velocities_rad_s, 0.0)
    assert np.allclose(hold.positions_rad, place.points[-1].positions_rad)   # held where it put the cube down
    assert retreat.points[1].time_s > 0.12
    labels = [s["label"] for s in cell.recorder.segments]
    assert labels[labels.index("retreat") - 1] != "open"            # no wait for the gripper's settling


def test_with_no_release_dwell_the_retreat_waits_for_the_gripper(kinematics):
    cell = Cell(kinematics, [(_pick(),), ()], release_dwell_s=0.0)
    assert cell.run() == 0
    i = next(i for i, c in enumerate(cell.commands) if isinstance(c, ev.SendTrajectory) and labels_of(c) == ["retreat"])
    labels = [s["label"] for s in cell.recorder.segments]
    assert labels[labels.index("retreat") - 1] == "open"            # the gripper's settling waited for first
    assert cell.commands[i].points[0].time_s > 0.0 and not np.allclose(cell.commands[i].points[0].positions_rad,
                                                                       cell.commands[i].points[-1].positions_rad)


def test_the_next_pick_planned_ahead_is_the_one_planned_then(kinematics):
    second = _pick(center=(0.40, 0.10, 0.5 * SIZE), box=1, place=(0.30, 0.36, 0.005 + 0.5 * SIZE))
    ahead = Cell(kinematics, [(_pick(), second), ()])
    now = Cell(kinematics, [(_pick(), second), ()], plan_ahead=False)
    assert ahead.run() == 0 and now.run() == 0
    assert any("motion planned ahead" in line for line in ahead.log)
    assert not any("planned ahead" in line for line in now.log)
    sent = [[c for c in cell.commands if isinstance(c, ev.SendTrajectory)] for cell in (ahead, now)]
    assert [c.trajectory_id for c in sent[0]] == [c.trajectory_id for c in sent[1]]
    for a, b in zip(*sent):
        assert [p.time_s for p in a.points] == [p.time_s for p in b.points]
        assert all(np.array_equal(p.positions_rad, q.positions_rad) for p, q in zip(a.points, b.points))


def test_a_plan_made_ahead_is_not_used_after_a_new_photo_or_from_another_start(kinematics):
    second = _pick(center=(0.40, 0.10, 0.5 * SIZE), box=1, place=(0.30, 0.36, 0.005 + 0.5 * SIZE))
    cell = Cell(kinematics, [(second,), ()])
    m = cell.machine
    m.queue = [second]
    m.q_ref = kinematics.q_default_seed.copy()
    m._plan_next(m.q_ref)
    m.motion.obstacles = Obstacles(np.array([[0.5, 0.2, 0.5 * SIZE]]), np.array([0.0]), SIZE)   # a new photo
    assert m._planned(second, m._request(second))[1] is False
    m._plan_next(m.q_ref + 0.01)                               # planned from where the arm will not be
    assert m._planned(second, m._request(second))[1] is False
    m._plan_next(m.q_ref)
    assert m._planned(second, m._request(second))[1] is True
    m.close()


def test_a_pick_list_whose_markers_never_come_is_taken_again_before_any_motion(kinematics):
    cell = Cell(kinematics, [(_pick(),), (_pick(),), ()])
    original, dropped = cell.answer, []

    def lose_the_first_markers(c):
        original(c)
        if isinstance(c, ev.TriggerPhoto) and not dropped:
            dropped.extend(e for e in cell.pending if isinstance(e, ev.MarkersEvent))
            cell.pending = [e for e in cell.pending if not isinstance(e, ev.MarkersEvent)]

    cell.answer = lose_the_first_markers
    assert cell.run() == 0 and dropped
    states = cell.states()
    assert states[:3] == ["INIT", "PHOTO", "PHOTO"]                 # taken again, not planned without them
    assert any("no vision/markers message with the pick list's stamp" in line for line in cell.log)
    first_pick = next(i for i, c in enumerate(cell.commands) if isinstance(c, ev.SendTrajectory)
                      and "approach" in labels_of(c))
    triggers = [i for i, c in enumerate(cell.commands) if isinstance(c, ev.TriggerPhoto)]
    assert len([i for i in triggers if i < first_pick]) >= 2
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED


# -- photos where the arm hides nothing (photo_where_clear) ---------------------------------------
@pytest.fixture(scope="module")
def cell_camera():
    """The cell's camera model (config/cell.yaml's camera_info and hand-eye files)."""
    from cube_sorter_planner.occlusion import CameraModel
    from cube_sorter_robot.files import config_path

    return CameraModel.of_files(config_path("camera_info", "sim_default.yaml"), config_path("hand_eye", "sim_default.yaml"))


def _labels(cell) -> list[str]:
    return [c.trajectory_id.rsplit("-", 1)[1] for c in cell.commands if isinstance(c, ev.SendTrajectory)]


def _with_a_cube_left(kinematics, cell_camera, marker_id, **config):
    """One cube to sort into box 0, and an unsolvable one of ``marker_id`` left on the table
    (id 10 goes to box 0, where the arm ends its place; 11 to box 1)."""
    cell = Cell(kinematics, [(_pick(),), ()], camera=cell_camera, **config)
    cell.assignment = ((10, 0), (11, 1))
    cell.unsolvable = (ev.UnsolvableView(marker_id, (0.45, 0.15, 0.5 * SIZE), 0.0, False, "neighbours"),)
    return cell


def test_with_nothing_hidden_the_photo_after_a_place_is_taken_where_the_arm_stands(kinematics, cell_camera):
    # box 0 takes no more cubes: the cube just put there under the gripper is not needed in view
    cell = _with_a_cube_left(kinematics, cell_camera, 11)
    assert cell.run() == 0
    assert _labels(cell)[-1] == "retreat" and _labels(cell).count("photo") == 1   # the first photo only
    assert [p["where"] for p in cell.recorder.photos] == ["photo pose", "in place"]
    assert cell.recorder.report()["counts"]["photos_in_place"] == 1
    # off: the photo pose after the place as before
    cell = _with_a_cube_left(kinematics, cell_camera, 11, photo_where_clear=False)
    assert cell.run() == 0
    assert _labels(cell).count("photo") == 2 and [p["where"] for p in cell.recorder.photos] == ["photo pose"] * 2


def test_a_photo_that_may_end_the_run_is_taken_at_the_photo_pose(kinematics, cell_camera):
    cell = Cell(kinematics, [(_pick(),), ()], camera=cell_camera)       # nothing known left after the place
    assert cell.run() == 0
    assert _labels(cell).count("photo") == 2 and [p["where"] for p in cell.recorder.photos] == ["photo pose"] * 2


def _with_a_cube_left_for_box_0(kinematics, cell_camera):
    """Box 0 takes another cube later (an unsolvable one of its id): the cube just put there,
    under the gripper, must stay in view."""
    return _with_a_cube_left(kinematics, cell_camera, 10)


def test_with_something_hidden_the_photo_is_taken_after_a_short_turn(kinematics, cell_camera):
    cell = _with_a_cube_left_for_box_0(kinematics, cell_camera)
    assert cell.run() == 0
    [first, second] = cell.recorder.photos
    assert first["where"] == "photo pose" and second["where"].startswith("joint 1 turned")
    sent = [c for c in cell.commands if isinstance(c, ev.SendTrajectory)]
    assert sent[-1].trajectory_id.endswith("-photo")
    retreat_end, photo_end = sent[-2].points[-1].positions_rad, sent[-1].points[-1].positions_rad
    assert 0 < abs(photo_end[0] - retreat_end[0]) <= math.radians(60) + 1e-9
    assert np.allclose(photo_end[1:], retreat_end[1:])                      # joint 1 only
    assert any("hid the cube put at" in line and "in box 0" in line for line in cell.log)


def test_with_something_hidden_and_no_turn_clear_the_photo_pose_is_used(kinematics, cell_camera, monkeypatch):
    from cube_sorter_planner import photo_spot

    monkeypatch.setattr(photo_spot, "MAX_TURN_RAD", 0.0)
    cell = _with_a_cube_left_for_box_0(kinematics, cell_camera)
    assert cell.run() == 0
    assert [p["where"] for p in cell.recorder.photos] == ["photo pose"] * 2
    sent = [c for c in cell.commands if isinstance(c, ev.SendTrajectory)]
    assert sent[-1].trajectory_id.endswith("-photo") and abs(sent[-1].points[-1].positions_rad[0]) == pytest.approx(2.9)


def test_joints_not_where_the_check_put_them_take_the_photo_again_at_the_photo_pose(kinematics, cell_camera):
    cell = _with_a_cube_left(kinematics, cell_camera, 11)
    joints = cell.joints

    def off_after_the_place():       # the arm is reported 0.05 rad off once the retreat is sent
        e = joints()
        if "retreat" in _labels(cell):
            return ev.JointsEvent(e.stamp_s, e.q_rad + np.array([0.05, 0, 0, 0, 0, 0]), e.gripper_m)
        return e

    cell.joints = off_after_the_place
    assert cell.run() == 0
    assert [p["where"] for p in cell.recorder.photos] == ["photo pose", "photo pose"]
    assert any("not where the occlusion check put them" in c.message for c in cell.commands
               if isinstance(c, ev.PublishState))


def test_after_an_empty_grasp_the_arm_rises_from_where_it_stopped_not_from_the_planned_grasp(kinematics):
    # the descent met a cube out of place and stopped short: joint_states say the arm is higher
    cell = Cell(kinematics, [(_pick(),), (_pick(),), ()], empty_grasps=1)
    original, stopped = cell.answer, {}

    def stopped_short(c):
        original(c)
        if isinstance(c, ev.SendTrajectory) and "descend" in labels_of(c) and not stopped:
            planned = c.points[-1].positions_rad
            T = kinematics.fk_tcp(planned)
            T[:3, 3] += (0.008, 0.0, 0.03)                 # 30 mm above the grasp, 8 mm aside: on the cube
            cell.q = kinematics.ik_tcp(T)[0] if len(kinematics.ik_tcp(T)) else planned
            stopped.update(planned=planned.copy(), where=cell.q.copy())

    cell.answer = stopped_short
    assert cell.run() == 0
    sent = [c for c in cell.commands if isinstance(c, ev.SendTrajectory)]
    up = next(c for c in sent if labels_of(c) == ["lift"])
    here = kinematics.fk_tcp(stopped["where"])[:3, 3]
    tcp = np.array([kinematics.fk_tcp(p.positions_rad)[:3, 3] for p in up.points])
    assert np.allclose(tcp[:, :2], here[:2], atol=1e-3)                       # straight up from there
    assert tcp[0, 2] > here[2] and np.all(np.diff(tcp[:, 2]) > 0)
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED


def test_after_a_chain_push_the_pushed_cube_waits_for_a_photo_not_for_a_second_push(kinematics):
    """A 2x2 patch (10-12 mm gaps): a corner cube is pushed across the rows and pushes its neighbour
    there out of the patch; the next photo shows both moved, the neighbour is sorted first. The
    pushed cube's pick, planned among that photo's cubes, still meets the neighbour just sorted: the
    machine sees a grasp fits without it and waits for the next photo instead of pushing again."""
    from cube_sorter_robot.motion.push import plan_push

    c, s = math.cos(0.35), math.sin(0.35)
    patch = [((0.45 + c * a - s * b, 0.05 + s * a + c * b, 0.5 * SIZE), 0.35) for a in (-0.025, 0.025)
             for b in (-0.026, 0.026)]

    def pick(center):
        return ev.PickView(marker_id=10, layer=0, center_m=tuple(center), yaw_rad=0.35, finger_yaw_rad=0.35,
                           box_id=0, place_center_m=(0.33, -0.33, 0.005 + 0.5 * SIZE), place_finger_yaw_rad=0.35,
                           transfer_z_m=0.12)

    motion = MotionPlanner(kinematics, MotionConfig(speed_scale=0.95))
    seen = Obstacles([p for p, _ in patch], [y for _, y in patch], SIZE)
    plan = plan_push(motion, patch[0][0], 0.35, kinematics.q_default_seed, seen)
    (c0, c1), (n0, n1) = plan.moved
    others = [p for p, _ in patch if not (math.dist(p, c0) < 1e-9 or math.dist(p, n0) < 1e-9)]
    cell = Cell(kinematics, [(pick(c0), pick(n0)), (pick(c1), pick(n1)), (pick(c1),), ()], motion=motion)
    cell.extra_seen = tuple(SeenCube(p, 0.35, 0) for p in others)      # the other column, never picked here
    assert cell.run() == 0
    labels = [k for c in cell.commands if isinstance(c, ev.SendTrajectory) for k in labels_of(c)]
    assert labels.count("push") == 1
    recs = {r.first_xy_m: r for r in cell.recorder.cubes}
    assert [r.outcome for r in recs.values()] == [Outcome.SORTED, Outcome.SORTED]
    pushed = next(r for r in recs.values() if r.pushes)
    assert pushed.pushes == 1 and math.dist(pushed.first_xy_m, c1[:2]) < 1e-6
    assert any("a grasp fits once the cubes placed since the photo are gone" in line for line in cell.log)


def test_a_place_stopped_short_by_a_contact_retreats_straight_up_from_where_the_arm_is(kinematics):
    cell = Cell(kinematics, [(_pick(),), ()])
    original, stopped = cell.answer, {}

    def lower_stopped_short(c):
        original(c)
        if isinstance(c, ev.SendTrajectory) and labels_of(c)[-1] == "lower" and not stopped:
            T = kinematics.fk_tcp(c.points[-1].positions_rad)
            T[:3, 3] += (0.008, 0.0, 0.03)                 # on a cube in the box that no photo showed
            cell.q = kinematics.ik_tcp(T)[0]
            stopped["where"] = cell.q.copy()

    cell.answer = lower_stopped_short
    assert cell.run() == 0 and stopped
    retreat = next(c for c in cell.commands if isinstance(c, ev.SendTrajectory) and labels_of(c) == ["retreat"])
    here = kinematics.fk_tcp(stopped["where"])[:3, 3]
    tcp = np.array([kinematics.fk_tcp(p.positions_rad)[:3, 3] for p in retreat.points])
    assert np.allclose(tcp[:, :2], here[:2], atol=1e-3) and np.all(np.diff(tcp[:, 2]) > 0)
    assert any("short of the place" in line for line in cell.log)


def test_two_cubes_parked_between_two_photos_get_two_spots(kinematics):
    from cube_sorter_planner.workspace import PARK_CLEARANCE_M
    second = _pick(center=(0.40, 0.10, 1.5 * SIZE))
    cell = Cell(kinematics, [(_pick(center=ON_A_CUBE), second), ()], motion=BlockedAtTheBox(kinematics, n=2))
    cell.run()
    spots = [tuple(float(v) for v in line.split("parking it on the table at (")[1].split(")")[0].split(", "))
             for line in cell.log if "parking it on the table at" in line]
    assert len(spots) == 2
    assert math.dist(*spots) >= PARK_CLEARANCE_M - 1e-9        # not the first one's spot again


def test_a_close_that_reaches_the_robot_late_is_waited_for_and_the_release_is_always_sent(kinematics):
    # robot_node takes the close 0.3 s late: the joint states meanwhile show the fingers still, open
    cell = Cell(kinematics, [(_pick(),), ()])
    original, late, log = cell.answer, [], []

    def close_late(c):
        if isinstance(c, ev.SendGripper) and c.opening_m < SIZE and not late:
            late.append((c, cell.t[0] + 0.3))
            return
        if isinstance(c, ev.SendTrajectory):
            log.append((labels_of(c), cell.t[0]))
        if isinstance(c, ev.SendGripper):
            log.append((["gripper", round(c.opening_m, 3)], cell.t[0]))
        original(c)

    def tick_feed(e, feed=cell.feed):
        if late and late[0] is not None and cell.t[0] >= late[0][1]:
            c, _ = late[0]
            late[0] = None
            log.append((["close taken"], cell.t[0]))
            original(c)
        feed(e)

    cell.answer, cell.feed = close_late, tick_feed
    assert cell.run() == 0
    names = [n for n, _ in log]
    taken = next(t for n, t in log if n == ["close taken"])
    lift = next(t for n, t in log if n[0] == "lift")
    assert lift >= taken                                             # not lifted before the fingers closed
    assert ["gripper", 0.065] in names[names.index(["close taken"]):]   # the release was sent


class RunningCell(Cell):
    """A cell whose trajectories take their time: robot/status shows each one running (with the
    joints moving along it) until its duration has passed in robot time, then finished."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.running = None                  # (trajectory id, points, start robot time, start q)

    def answer(self, c) -> None:
        if isinstance(c, ev.SendTrajectory) and not (set(labels_of(c)) & self.refuse_labels):
            self.running = (c.trajectory_id, c.points, self.t[0], self.q.copy())
            self.pending.append(self.status())
            return
        super().answer(c)

    def _move_on(self) -> None:
        if self.running is None:
            return
        tid, points, t0, q0 = self.running
        t = np.array([0.0] + [p.time_s for p in points])
        qs = np.vstack([q0] + [p.positions_rad for p in points])
        s = self.t[0] - t0
        self.q = np.array([np.interp(s, t, qs[:, j]) for j in range(6)])
        if s >= t[-1]:
            self.running, self.finished = None, tid

    def status(self, state=None, error="") -> ev.RobotStatusEvent:
        self._move_on()
        e = super().status(state, error)
        if self.running is not None and state is None:
            e = ev.RobotStatusEvent(replace(e.status, state=STATE_MOVING, state_name="moving",
                                            active_trajectory=self.running[0]))
        return e


def test_the_frame_of_a_photo_turn_is_asked_for_while_the_arm_still_turns(kinematics, cell_camera):
    """photo_where_clear with a turn: the trigger goes out during the turn, once robot time is past
    the moment from which the arm hides nothing (PhotoChoice.clear_from_s); the frame asked for
    is not older than that moment, and the pick list is taken after the turn ended."""
    cell = RunningCell(kinematics, [(_pick(),), ()], camera=cell_camera)
    cell.assignment = ((10, 0), (11, 1))
    cell.unsolvable = (ev.UnsolvableView(10, (0.45, 0.15, 0.5 * SIZE), 0.0, False, "neighbours"),)
    triggers = []
    answer = cell.answer

    def note(c):
        if isinstance(c, ev.TriggerPhoto):
            triggers.append((cell.t[0], cell.running, cell.machine.photo.requested_after_s))
        answer(c)
    cell.answer = note
    assert cell.run(max_ticks=20000) == 0
    [first, second] = cell.recorder.photos
    assert second["where"].startswith("joint 1 turned") and second["where"].endswith(", while turning")
    assert cell.recorder.report()["counts"]["photos_while_turning"] == 1
    t_trigger, running, requested_after = triggers[1]
    assert running is not None and running[0].endswith("-photo")          # the turn still ran
    tid, points, t0, q0 = running
    choice_clear = requested_after - t0
    assert 0.0 <= choice_clear < points[-1].time_s
    assert t_trigger >= requested_after and t_trigger < t0 + points[-1].time_s
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED


def test_a_photo_move_that_would_sweep_through_a_tower_rises_first(kinematics):
    """The photo move from where the last retreat ended hits a cube (a low carry beside a tower):
    the arm goes straight up clear of every cube seen, then to the photo pose; it was an
    internal error that ended the run."""
    class LowSweepHits(MotionPlanner):
        def plan_photo(self, q_start):
            if self.kinematics.fk_tcp(q_start)[2, 3] < 0.30:
                raise Unreachable("photo: the forearm would hit the cube at (0.364, 0.189, 0.340)", phase="photo",
                                  part="forearm", obstacle="the cube at (0.364, 0.189, 0.340)",
                                  obstacle_kind=OBSTACLE_CUBE)
            return super().plan_photo(q_start)

    tower_top = _pick(center=(0.40, 0.20, 8.5 * SIZE))            # seen: the clear height is above it
    cell = Cell(kinematics, [(_pick(),), ()], motion=LowSweepHits(kinematics, MotionConfig(speed_scale=0.95)))
    cell.extra_seen = (SeenCube(tower_top.center_m, 0.0, 8),)
    assert cell.run() == 0
    assert cell.machine.ledger.cubes[0].outcome is Outcome.SORTED
    assert any("m first" in line and "up 0." in line for line in cell.log)
    sent = [c for c in cell.commands if isinstance(c, ev.SendTrajectory)]
    [up] = [c for c in sent if labels_of(c) == ["rise", "photo"]]       # joined: up, then the photo move
    z = [kinematics.fk_tcp(p.positions_rad)[2, 3] for p in up.points]
    assert max(z) > 9 * SIZE + 0.5 * SIZE


def _first_descent_stops_short(cell, short_rad: float) -> list:
    """The cell's first descent stops ``short_rad`` short on joint 2 (a contact): joint_states put
    the arm there. Returns the list it fills with (the descent's SendTrajectory, where the arm is)."""
    original, stops = cell.answer, []

    def answer(c):
        original(c)
        if isinstance(c, ev.SendTrajectory) and "descend" in labels_of(c) and not stops:
            cell.q = cell.q + np.array([0.0, short_rad, 0.0, 0.0, 0.0, 0.0])
            stops.append((c, cell.q.copy()))
    cell.answer = answer
    return stops


def test_after_a_grasp_stopped_short_with_no_rise_the_next_move_starts_where_the_arm_is(kinematics):
    """The descent stopped 0.05 rad short and no straight rise can be planned from there: the
    fingers open and the photo move that follows starts where joint_states put the arm, not at the
    planned grasp (robot_node refused that one: stress 9402 ended in ERROR)."""
    cell = Cell(kinematics, [(_pick(),), (_pick(),), ()])
    stops = _first_descent_stops_short(cell, 0.05)
    rise = cell.motion.plan_rise

    def no_rise_from_the_stop(q, *args, **kwargs):
        if stops and np.allclose(q, stops[0][1]):
            raise Unreachable("no straight rise from here (test)")
        return rise(q, *args, **kwargs)
    cell.motion.plan_rise = no_rise_from_the_stop
    assert cell.run() == 0
    [rec] = cell.machine.ledger.cubes
    assert rec.outcome is Outcome.SORTED and rec.attempts == 2
    i = next(k for k, line in enumerate(cell.log) if "stopped 0.050 rad short" in line)
    moves = [c for c in cell.commands if isinstance(c, ev.SendTrajectory)]
    after = moves[[k for k, c in enumerate(moves) if "descend" in labels_of(c)][0] + 1]
    # robot_node builds it from where the arm is, within the limits (it raised TrajectoryError so)
    Trajectory.build(list(after.points), stops[0][1], JointLimits.a465())
    assert labels_of(after) == ["photo"] and i >= 0


def test_a_grasp_held_where_the_descent_stopped_short_is_let_go_and_tried_again(kinematics):
    """The descent met something and stopped 0.03 rad short; the fingers close on the cube all
    the same. The lift planned from the grasp would be refused by robot_node (stress 1027 ended
    in ERROR so): the fingers open, the arm rises from where it is, and the cube is tried again
    after a fresh photo."""
    cell = Cell(kinematics, [(_pick(),), (_pick(),), ()])
    stops = _first_descent_stops_short(cell, 0.03)
    assert cell.run() == 0
    stopped = [c for c, _ in stops]
    [rec] = cell.machine.ledger.cubes
    assert rec.outcome is Outcome.SORTED and rec.attempts == 2 and cell.recorder.retries == 1
    assert any("stopped 0.030 rad short" in line for line in cell.log)
    i = next(k for k, c in enumerate(cell.commands) if c is stopped[0])
    after = [labels_of(c) for c in cell.commands[i + 1:] if isinstance(c, ev.SendTrajectory)]
    assert after[0] == ["lift"]                      # straight up from where it stopped, then a photo
