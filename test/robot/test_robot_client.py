"""The client protocol of robot_node and camera_node (cube_sorter_robot.robot_client), on plain values."""
import math

from cube_sorter_robot.robot_client import (GRIPPER_SETTLE_S, RETRIGGER_S, STATE_ERROR, STATE_IDLE, STATE_MOVING,
                                            TRIGGER_RETRY_S, FrameRequest, MoveResult, StatusView,
                                            TrajectoryWatch, gripper_acknowledged, gripper_settled)


def _status(**kw) -> StatusView:
    return StatusView(**{"stamp_s": 1.0, "state": STATE_MOVING, **kw})


def test_a_trajectory_is_done_when_robot_status_names_it_finished():
    watch = TrajectoryWatch("coord-3-lift", refused_before=2, deadline_s=10.0)
    assert watch.update(_status(last_finished_trajectory="coord-2-close"), 1.0) is None
    out = watch.update(_status(last_finished_trajectory="coord-3-lift", stamp_s=4.5, state=STATE_IDLE), 4.6)
    assert out.result is MoveResult.DONE and out.stamp_s == 4.5


def test_a_refusal_counts_only_when_it_names_this_trajectory():
    watch = TrajectoryWatch("coord-3-lift", refused_before=2)
    # another client's trajectory was refused: not ours
    assert watch.update(_status(trajectories_refused=3, last_error="coord-9-x refused")) is None
    out = watch.update(_status(trajectories_refused=3, last_error="trajectory coord-3-lift refused: joint 2 limit"))
    assert out.result is MoveResult.REFUSED and "joint 2 limit" in out.detail


def test_a_fault_and_a_deadline_end_the_wait():
    watch = TrajectoryWatch("t", refused_before=0, deadline_s=5.0)
    out = watch.update(_status(state=STATE_ERROR, state_name="error", last_error="following error"), 1.0)
    assert out.result is MoveResult.FAULT and "following error" in out.detail
    assert watch.update(_status(), 5.1).result is MoveResult.TIMEOUT
    assert watch.update(None, 4.9) is None


def test_the_gripper_is_settled_after_it_stayed_still_for_the_settle_time():
    t_cmd = 10.0
    moving = [(t_cmd + 0.01 * k, 0.065 - 0.001 * k) for k in range(30)]
    assert gripper_settled(moving, t_cmd) is False                 # still closing
    still = moving + [(moving[-1][0] + 0.01 * k, 0.04) for k in range(1, 40)]
    assert gripper_settled(still, t_cmd) is True
    # samples from before the command do not count
    assert gripper_settled([(t_cmd - 1.0 + 0.01 * k, 0.04) for k in range(100)], t_cmd) is False
    short = [(t_cmd + 0.01 * k, 0.04) for k in range(int(GRIPPER_SETTLE_S * 100) - 2)]
    assert gripper_settled(short, t_cmd) is False
    assert gripper_settled([(t_cmd + 0.01 * k, math.nan) for k in range(40)], t_cmd) is None


def test_a_gripper_command_is_acknowledged_by_its_target_or_a_refusal():
    st = _status(gripper_target_m=0.0652, trajectories_refused=1)
    assert gripper_acknowledged(st, 0.065, refused_before=1)
    assert not gripper_acknowledged(st, 0.04, refused_before=1)
    assert gripper_acknowledged(st, 0.04, refused_before=0)


def test_frames_are_asked_again_after_a_failure_or_when_nothing_came():
    req = FrameRequest(now_s=0.0, timeout_s=30.0)
    assert req.should_call(0.0)
    req.sent(0.0)
    assert not req.should_call(RETRIGGER_S - 0.01)                # waiting for the answer
    req.answered(False, "no world state yet")
    assert not req.should_call(TRIGGER_RETRY_S - 0.01) and req.should_call(TRIGGER_RETRY_S)
    req.sent(1.0)
    req.answered(True, "")
    assert req.ok and req.error == ""
    assert not req.should_call(1.0 + RETRIGGER_S - 0.01) and req.should_call(1.0 + RETRIGGER_S)
    assert not req.expired(30.0) and req.expired(30.01)
    assert "frames requested" in req.failure("pick list")
    req.answered(False, "camera busy")
    assert "camera busy" in req.failure("pick list")


def test_a_trigger_call_that_never_answers_counts_as_failed_and_is_repeated():
    req = FrameRequest(now_s=0.0, timeout_s=30.0)
    req.sent(0.0)                                                 # the camera dies with it in flight
    assert not req.should_call(RETRIGGER_S - 0.01)
    assert req.should_call(RETRIGGER_S) and "did not answer" in req.error and not req.pending
    req.sent(RETRIGGER_S)
    assert req.calls == 2 and "did not answer" in req.failure("pick list")

