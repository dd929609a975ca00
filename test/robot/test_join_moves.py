"""motion.join_moves: two moves as one trajectory that stops where the first ended."""
import numpy as np
import pytest

from cube_sorter_robot.kinematics import CrsKinematics
from cube_sorter_robot.motion import Segment, join_moves
from cube_sorter_robot.trajectory import JointLimits, Trajectory, TrajectoryPoint


def _move(label, q_from, q_to, duration):
    mid = 0.5 * (np.asarray(q_from) + np.asarray(q_to))
    points = (TrajectoryPoint(0.5 * duration, mid, None), TrajectoryPoint(duration, np.asarray(q_to), np.zeros(6)))
    return Segment("move", label, points, duration_s=duration, q_end=q_to)


def test_the_joined_move_passes_the_first_end_at_rest_and_ends_where_the_second_does():
    q0 = CrsKinematics().q_default_seed
    q1, q2 = q0 + 0.1, q0 + np.array([0.2, 0.1, -0.1, 0.0, 0.1, 0.0])
    a, b = _move("lift", q0, q1, 1.0), _move("transfer", q1, q2, 2.0)
    j = join_moves(a, b)
    assert j.label == "lift+transfer" and j.duration_s == 3.0 and np.array_equal(j.q_end, q2)
    assert [p.time_s for p in j.points] == [0.5, 1.0, 2.0, 3.0]
    traj = Trajectory.build(j.points, q0, JointLimits.a465())
    q, dq = traj.sample(1.0)
    assert np.allclose(q, q1) and np.allclose(dq, 0.0)       # at rest where the lift ended
    assert np.allclose(traj.sample(3.0)[0], q2)


def test_an_empty_second_move_adds_nothing_and_other_segments_are_refused():
    q0 = CrsKinematics().q_default_seed
    a = _move("approach", q0, q0 + 0.1, 1.0)
    empty = Segment("move", "descend", (), duration_s=0.0, q_end=q0 + 0.1)
    assert join_moves(a, empty).points == a.points
    with pytest.raises(ValueError, match="joins moves"):
        join_moves(a, Segment("gripper", "open", opening_m=0.06, duration_s=0.3, q_end=q0))
    moving = Segment("move", "x", (TrajectoryPoint(1.0, q0, np.full(6, 0.1)),), duration_s=1.0, q_end=q0)
    with pytest.raises(ValueError, match="does not end at rest"):
        join_moves(moving, a)


def test_with_dwell_holds_the_start_first_then_runs_the_move_as_planned():
    from cube_sorter_robot.motion import with_dwell
    q0 = CrsKinematics().q_default_seed
    retreat = _move("retreat", q0, q0 + 0.05, 0.4)
    held = with_dwell(retreat, q0, 0.1)
    assert held.label == "retreat" and abs(held.duration_s - 0.5) < 1e-12
    traj = Trajectory.build(held.points, q0, JointLimits.a465())
    for t in (0.0, 0.05, 0.1):
        q, dq = traj.sample(t)
        assert np.allclose(q, q0) and np.allclose(dq, 0.0)       # still while the fingers open
    assert np.allclose(traj.sample(0.5)[0], q0 + 0.05)
    with pytest.raises(ValueError, match="dwell > 0"):
        with_dwell(retreat, q0, 0.0)
