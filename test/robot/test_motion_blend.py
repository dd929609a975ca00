"""The carry through rounded corners (MotionConfig.blend_carry): the lift, the transfer and the lower
as one move that does not stop at their corners. Plain pytest, no ROS. Base_link, metres, radians."""
import numpy as np
import pytest

from cube_sorter_robot.kinematics import CrsKinematics
from cube_sorter_robot.motion import MotionConfig, MotionPlanner, PickRequest
from cube_sorter_robot.motion.planner import _round_corner
from cube_sorter_robot.trajectory import JointLimits, Trajectory

REQUEST = PickRequest((0.45, 0.10, 0.02), 0.3, (0.40, -0.30, 0.0775), 0.5, 0.2)


@pytest.fixture(scope="module")
def kinematics():
    return CrsKinematics()


def _plan(kinematics, blend):
    planner = MotionPlanner(kinematics, MotionConfig(blend_carry=blend))
    return planner.plan_pick_and_place(REQUEST, planner.plan_photo(kinematics.q_default_seed).q_end)


def test_the_carry_goes_through_its_corners_without_stopping_and_sooner(kinematics):
    separate, blended = _plan(kinematics, False), _plan(kinematics, True)
    assert [s.label for s in blended] == ["approach", "open", "descend", "close", "lift+transfer+lower", "open",
                                          "retreat"]
    carry = blended[4]
    three = {s.label: s for s in separate}
    # from the grasp to the release, as the three go, within the A465's limits (robot_node's check)
    assert np.allclose(carry.q_end, three["lower"].q_end) and np.allclose(blended[2].q_end, three["descend"].q_end)
    Trajectory.build(carry.points, blended[2].q_end, JointLimits.a465(), tolerance=0.0)
    # no stop on the way: every point but the last moves; the three stop at two corners
    assert all(np.abs(p.velocities_rad_s).max() > 0.05 for p in carry.points[:-1])
    assert np.allclose(three["lift"].points[-1].velocities_rad_s, 0.0)
    assert np.allclose(three["transfer"].points[-1].velocities_rad_s, 0.0)
    assert carry.duration_s < sum(three[k].duration_s for k in ("lift", "transfer", "lower")) - 0.03
    # the corners are cut by little: every TCP point of the carry lies within 15 mm of the three's path
    polyline = np.array([kinematics.fk_tcp(p.positions_rad)[:3, 3]
                         for k in ("lift", "transfer", "lower") for p in three[k].points])
    for p in carry.points:
        tcp = kinematics.fk_tcp(p.positions_rad)[:3, 3]
        assert np.min(np.linalg.norm(polyline - tcp, axis=1)) < 0.015
    # the rest is the same motion
    for label in ("approach", "descend", "retreat"):
        assert next(s for s in blended if s.label == label).duration_s == pytest.approx(three[label].duration_s)


def test_a_rounded_corner_keeps_the_ends_and_the_count_and_replaces_the_corner():
    a = [np.array([0.0, 0.0]), np.array([0.0, 1.0]), np.array([0.0, 2.0]), np.array([0.0, 3.0])]
    b = [np.array([0.0, 3.0]), np.array([1.0, 3.0]), np.array([2.0, 3.0]), np.array([3.0, 3.0])]
    path = _round_corner(a, b, 2)
    assert len(path) == len(a) + len(b) - 1
    assert np.allclose(path[0], a[0]) and np.allclose(path[-1], b[-1])
    assert np.allclose(path[1], a[1]) and np.allclose(path[-2], b[-2])          # outside the curve: as they were
    assert np.allclose(path[3], (0.5, 2.5))                                      # the corner (0, 3) cut
    assert _round_corner(a, b, 0) == a + b[1:]


def test_blend_carry_must_be_a_bool():
    with pytest.raises(ValueError, match="blend_carry"):
        MotionConfig(blend_carry="yes")
