"""When the coordinator pushes (cube_sorter_planner.pushing): only for want of room beside the cube."""
from cube_sorter_planner.cube_ledger import MAX_PUSHES, CubeRecord
from cube_sorter_planner.pushing import lacks_finger_room, should_push
from cube_sorter_robot.motion import OBSTACLE_BOX, OBSTACLE_CUBE, Unreachable


def _exc(phase, part, kind):
    return Unreachable("x", phase, part, "the cube at (0.4, 0.0, 0.02)", kind)


def test_a_finger_or_the_palm_beside_the_cube_asks_for_a_push():
    assert lacks_finger_room(_exc("descend", "finger on TCP +x", OBSTACLE_CUBE))
    assert lacks_finger_room(_exc("descend", "palm", OBSTACLE_CUBE))


def test_other_failures_do_not():
    assert not lacks_finger_room(_exc("descend", "finger on TCP +x", OBSTACLE_BOX))     # a box wall
    assert not lacks_finger_room(_exc("transfer", "carried cube", OBSTACLE_CUBE))       # the way to the box
    assert not lacks_finger_room(_exc("lower", "finger on TCP -x", OBSTACLE_CUBE))      # the place
    assert not lacks_finger_room(_exc("descend", "forearm", OBSTACLE_CUBE))             # a tower under the arm
    assert not lacks_finger_room(ValueError("bad request"))


def test_pushes_per_cube_are_bounded():
    rec = CubeRecord(10, (0.4, 0.0))
    exc = _exc("descend", "finger on TCP +x", OBSTACLE_CUBE)
    assert should_push(exc, rec)
    rec.pushes = MAX_PUSHES
    assert not should_push(exc, rec)


def test_the_cubes_taken_away_since_the_photo_are_left_out_and_only_they():
    import numpy as np

    from cube_sorter_planner.pushing import without_cubes
    from cube_sorter_robot.motion import Obstacles
    seen = Obstacles(np.array([(0.40, 0.0, 0.02), (0.40, 0.0, 0.06), (0.445, 0.0, 0.02), (0.50, 0.0, 0.02)]),
                     np.zeros(4), 0.04)
    # the top of the stack and the cube at 0.50 were placed (picked 2 mm and 5 mm from where the photo saw them)
    left = without_cubes(seen, [(0.402, 0.0, 0.06), (0.505, 0.0, 0.02)], 0.02)
    assert np.allclose(left.cube_centers_m, [(0.40, 0.0, 0.02), (0.445, 0.0, 0.02)])
